fabflow: 1
name: sculpt-torso
description: >
  RobotSculptor's torso (thesis Table 5.1: 5 patches): a procedural torso 0.24 m tall standing
  on a stand on the turntable (sculpt.robot: 7 cm radius, its top 15 cm above the default
  drum's, so that the arm reaches the abdomen and, below the hips' undercut at the foot,
  clears the table; mesh.primitive shape torso: hips, waist, chest
  with pectorals, shoulders, a neck stub; chest towards -y). Five strokes (chest, abdomen, back, left and right flank with
  the shoulder) divide what the loop can reach (faces leaning up to max_tilt from +z; the flat
  base stays uncarved) into five patches; every patch gets Laplace-field toolpaths along its
  long axis and loop-tool frames with the bottom blade. RobotSculptor II: sculpt.select picks
  `plan_patches` (default every patch, in stroke order) thinned by `plan_stride` and
  `plan_max_samples`; sculpt.plan_sequence plans them one after another against a clay blank
  (sculpt.stock auto: the torso grown by `stock_margin`), with turntable turns between patches
  and the planner's fallbacks (turntable, reorient, other blade, split) before a toolpath is
  refused (at most 40 attempts and 600 s of fallbacks per patch: plan_fallback_time; with 30 the
  back kept 16 of its 19 paths);
  sculpt.join + sculpt.urscript write the program of the safe trajectories only;
  sculpt.simulate carves the blank as that program would (PNG + PLY of the signed deviation);
  sculpt.report gives one report per patch (clearances, joint margins, coverage and deviation
  in the patch, refused paths with their reasons).
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: torso}}}
  unit_scale: {type: float, default: 1.0, description: "mesh units -> metres (0.001 for mm)"}
  tool_width: {type: float, default: 0.02, description: "loop tool width, metres"}
  max_tilt: {type: float, default: 150.0, description: "faces leaning more than this from +z are not carved (degrees)"}
  rings: {type: int, default: 4, description: "patch overlap in triangle rings"}
  blade: {type: str, default: bottom, description: "bottom | side | auto (sculpt.tool_frames)"}
  plan_patches:
    type: list
    default: {value: [0, 1, 2, 3, 4]}
    description: "patches to plan, in planning order (0 chest, 1 abdomen, 2 back, 3 left, 4 right)"
  plan_stride: {type: int, default: 3, description: "plan every n-th sample of each toolpath"}
  plan_max_samples: {type: int, default: 300, description: "per patch, thin further to about this many samples (0: off)"}
  plan_iters: {type: int, default: 25, description: "planner stage-1 iterations (stage 2: 10 per fade round)"}
  plan_fallback_time:
    type: float
    default: 600.0
    description: "per patch, no fallback attempt starts after this many seconds of fallbacks (0: no limit; the paths still missing are refused, the reason naming the budget)"
  stock_shape: {type: str, default: auto, description: "auto (a block when it leaves at most the loop depth of clay over the target, else offset) | offset (target grown by stock_margin) | box"}
  stock_margin: {type: float, default: 0.003, description: "clay blank beyond the target, metres"}
  sim_voxel: {type: float, default: 0.0015, description: "voxel of the carved preview, metres"}
  strokes:
    type: list
    description: "strokes on the surface, [[x, y, z], ...] each, metres in the target frame"
    default:
      value:
        - [[-0.0391, -0.0558, 0.1500], [0.0000, -0.0559, 0.1550], [0.0391, -0.0558, 0.1500]]
        - [[-0.0300, -0.0520, 0.0600], [0.0000, -0.0580, 0.0600], [0.0300, -0.0519, 0.0600]]
        - [[0.0000, 0.0599, 0.0500], [0.0000, 0.0554, 0.1200], [0.0000, 0.0511, 0.1800]]
        - [[-0.0685, 0.0000, 0.0500], [-0.0810, 0.0000, 0.1100], [-0.1047, 0.0092, 0.1700]]
        - [[0.0685, 0.0000, 0.0500], [0.0810, 0.0000, 0.1100], [0.1047, 0.0092, 0.1700]]
  stroke_styles: {type: list, default: null, description: "one per stroke: long | short (its patch's toolpaths along the patch's long or short axis) or null (long); the editor's per-stroke style"}
nodes:
  patches:
    type: sculpt.decompose
    in: {mesh: $surface, strokes: $strokes}
    params: {styles: $stroke_styles, unit_scale: $unit_scale, stroke_units: target, max_tilt: $max_tilt, rings: $rings}
  paths:
    type: sculpt.toolpaths
    in: {patch: patches.patches}
    params: {tool_width: $tool_width, overlap: 0.3, axis: stroke, direction: alternating}
  tool:
    type: sculpt.tool
    params: {profile: semicircular, width: $tool_width, depth: 0.01}
  poses:
    type: sculpt.tool_frames
    in: {patch: patches.patches, paths: paths.paths, target: patches.target, tool: tool}
    params: {tool_width: $tool_width, r_near: 0.01, curvature_threshold: 60.0, blade: $blade}
  preview:
    type: sculpt.preview
    in: {poses: poses, layout: patches.layout}
    params: {title: "torso: five stroke patches, paths along each patch's long axis",
             elevation: 15.0, azimuth: -70.0}
  # --- RobotSculptor II: plan, program, carved preview, reports ----------------------------
  # the torso stands on a stand of its own base's size (radius 7 cm; the base is 6.7 cm) with
  # its top 15 cm above the default drum's (26 cm above the table): on the 0.2 m drum the arm
  # reaching the abdomen, 6 cm above the drum, hit the drum at every IK-initialised sample;
  # with the top 10 cm above it (21 cm above the table) the hips' undercut at the foot (the
  # surface 2 mm above the stand leans 37 deg below horizontal, so the loop cuts it from
  # below) put the wrist_2 link 17 cm below the cut, into the table's 10 mm margin (IK
  # initialisation: -11 to +10 mm at the lowest sample of 12 of the 19 back paths and 11 of
  # 15 per flank); 5 cm more leaves those samples 17-18 mm from the stand and the table
  robot:
    type: sculpt.robot
    in: {tool: tool}
    params: {turntable_center: [0.45, 0.0, 0.21], turntable_radius: 0.07,
             turntable_height: 0.26}
  stock:
    type: sculpt.stock
    in: {target: patches.target}
    params: {shape: $stock_shape, margin: $stock_margin}
  plan_poses:
    type: sculpt.select
    in: {poses: poses}
    params: {patches: $plan_patches, stride: $plan_stride, max_samples: $plan_max_samples}
  plan:
    type: sculpt.plan_sequence
    in: {robot: robot, patches: plan_poses, target: patches.target, stock: stock}
    params: {margin: 0.01, voxel: 0.002, iters_stage1: $plan_iters, iters_stage2: 10,
             fallback_time: $plan_fallback_time, fallback_attempts: 40}
  # sculpt.densify (relief, eye, face graphs) is not wired here: on the torso its inserted targets
  # made the export refuse 3 of 5 patches (2026-12-24: self-collision 1.4 mm < 4 mm, obstacles
  # 7.9 < 9 mm, arm-workpiece 8.5 < 9 mm); the bust and the Moebius ring were not run with it
  trajectory:
    type: sculpt.join
    in: {trajectories: plan.trajectories}
    params: {name: sculpt_torso}
  program:
    type: sculpt.urscript
    in: {trajectory: trajectory, robot: robot, stock: stock}
    params: {name: sculpt_torso, cut_speed: 0.05}
  carved:
    type: sculpt.simulate
    in: {robot: robot, trajectory: trajectory, stock: stock, target: patches.target,
         program: program}
    params: {voxel: $sim_voxel}
  patch_deviation:
    type: sculpt.patch_deviation
    in: {carved: carved.carved, target: patches.target, poses: plan_poses,
         sim_report: carved.report}
    params: {coverage_tol: 0.001}
  report:
    type: sculpt.report
    in: {robot: robot, trajectory: plan.trajectories, plan_report: plan.reports,
         sim_report: patch_deviation, workpiece: stock}
    params: {margin: 0.01}
outputs:
  target: patches.target
  layout: patches.layout
  strokes: patches.strokes
  paths: paths.paths
  field: paths.field
  paths_report: paths.report
  poses: poses
  preview: preview
  tool: tool
  stock: stock
  plan_trajectories: plan.trajectories
  plan_reports: plan.reports
  carved_workpiece: plan.workpiece
  trajectory: trajectory
  program: program
  carved: carved.carved
  deviation: carved.deviation
  simulate_report: carved.report
  patch_deviation: patch_deviation
  report: report
