fabflow: 1
name: sculpt-bust
description: >
  RobotSculptor style on the bust (closed head on a neck, base on z = 0, face towards -y): eight
  strokes (nose, both eyes, crown, back of the head, both sides, front of the neck) divide the
  head into eight patches (the flat base stays uncarved); every patch gets Laplace-field
  toolpaths along its long axis and loop-tool frames (ToolPoses, one per patch, in the object
  frame of `target`). The same graph runs on a scanned bust: set `surface` (mesh.load or
  --input), `unit_scale` (0.001 for mm; 0.0007 puts the Nefertiti scan's face at the demo bust's
  face height), `recenter: true` and `snap: radial` so that these strokes project onto it.
  RobotSculptor II: sculpt.select picks `plan_patches` (default auto: all eight in the planner's
  order, crown, eyes, nose, sides, back, neck) thinned by `plan_stride` (default every third
  sample, at most `plan_max_samples` per patch); sculpt.plan_sequence plans them against a clay
  blank (sculpt.stock: the bust grown by `stock_margin` along its normals, a roughed blank),
  carving it after each patch; sculpt.join chains the trajectories into one URScript program and
  one carved preview (sculpt.simulate: deviation heat map); sculpt.report gives one report per
  planned patch (coverage and deviation within the patch's cut region: sculpt.patch_deviation;
  the whole model's prefixed model_). Unreachable or unresolved toolpaths are listed there
  (no_unreachable_paths / no_excluded_paths) and left out of the program. first_check: the first
  planned patch's toolpaths as drawn (IK-initialised) vs planned, clearance per pair. Other
  patches in the designer's order: e.g. --set plan_patches=[3,0,1,2] (minutes per patch). A
  toolpath the planner cannot make safe (after its fallbacks) is refused with its reason; a
  patch with no safe toolpath leaves the robot at rest (nothing cut) and the program holds the
  safe patches.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: bust}}}
  unit_scale: {type: float, default: 1.0, description: "mesh units -> metres (0.001 for mm)"}
  recenter: {type: bool, default: false, description: "base on z = 0, centred on the z axis"}
  snap_tolerance: {type: float, default: 0.0, description: "metres; 0 = 2% of the diagonal"}
  snap: {type: str, default: closest, description: "closest | radial (strokes of the demo bust onto a scan)"}
  tool_width: {type: float, default: 0.02, description: "loop tool width, metres"}
  rings: {type: int, default: 4, description: "patch overlap in triangle rings"}
  plan_patches:
    type: Any
    default: {value: auto}
    description: "auto (every patch, in the planner's order: top down, then the least turntable travel) or a list of patches in planning order (0 nose, 1/2 eyes, 3 crown, 4 back, 5/6 sides, 7 neck)"
  plan_stride: {type: int, default: 3, description: "plan every n-th sample of each toolpath"}
  plan_max_samples: {type: int, default: 350, description: "per patch, thin further to about this many samples (0: off)"}
  plan_iters: {type: int, default: 25, description: "planner stage-1 iterations (stage 2: 10 per fade round)"}
  stock_shape: {type: str, default: auto, description: "auto (a block when it leaves at most the loop depth of clay over the target, else offset; here: offset) | offset (target grown by stock_margin) | box"}
  stock_margin: {type: float, default: 0.003, description: "clay blank beyond the target, metres"}
  sim_voxel: {type: float, default: 0.0015, description: "voxel of the carved preview, metres"}
  strokes:
    type: list
    description: "strokes on the surface, [[x, y, z], ...] each, metres in the target frame (after unit_scale/recenter)"
    default:
      value:
        - [[0.0, -0.069, 0.1891], [0.0, -0.0783, 0.1728], [0.0, -0.0889, 0.1472]]
        - [[0.0182, -0.0608, 0.1832], [0.0307, -0.0558, 0.1817]]
        - [[-0.0183, -0.061, 0.1833], [-0.0306, -0.0557, 0.1817]]
        - [[-0.0366, 0.0, 0.2381], [0.0, 0.0, 0.25], [0.0366, 0.0, 0.2381]]
        - [[0.0, 0.0662, 0.1981], [0.0, 0.072, 0.165], [0.0, 0.0682, 0.1377]]
        - [[0.067, 0.0134, 0.1918], [0.0671, 0.0201, 0.1449]]
        - [[-0.067, 0.0134, 0.1918], [-0.0671, 0.0201, 0.1449]]
        - [[0.0175, -0.0291, 0.05], [0.0, -0.0339, 0.05], [-0.0175, -0.0291, 0.05]]
  stroke_styles: {type: list, default: null, description: "one per stroke: long | short (its patch's toolpaths along the patch's long or short axis) or null (long); the editor's per-stroke style"}
nodes:
  patches:
    type: sculpt.decompose
    in: {mesh: $surface, strokes: $strokes}
    params: {styles: $stroke_styles, unit_scale: $unit_scale, recenter: $recenter, snap_tolerance: $snap_tolerance,
             snap: $snap, stroke_units: target, max_tilt: 150.0, rings: $rings}
  paths:
    type: sculpt.toolpaths
    in: {patch: patches.patches}
    params: {tool_width: $tool_width, overlap: 0.3, axis: stroke, direction: alternating}
  poses:
    type: sculpt.tool_frames
    in: {patch: patches.patches, paths: paths.paths, target: patches.target}
    params: {tool_width: $tool_width, r_near: 0.01, curvature_threshold: 60.0}
  preview:
    type: sculpt.preview
    in: {poses: poses, layout: patches.layout}
    params: {title: "bust: eight stroke patches, paths along each patch's long axis",
             elevation: 10.0, azimuth: -80.0}
  # --- RobotSculptor II: plan, program, carved preview, reports ----------------------------
  tool:
    type: sculpt.tool
    params: {profile: semicircular, width: $tool_width, depth: 0.01}
  robot:
    type: sculpt.robot
    in: {tool: tool}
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
    params: {margin: 0.01, voxel: 0.002, iters_stage1: $plan_iters, iters_stage2: 10}
  # sculpt.densify (relief, eye, face graphs) is not wired here: on the torso its inserted targets
  # made the export refuse 3 of 5 patches (2026-12-24: self-collision 1.4 mm < 4 mm, obstacles
  # 7.9 < 9 mm, arm-workpiece 8.5 < 9 mm); the bust and the Moebius ring were not run with it
  trajectory:
    type: sculpt.join
    in: {trajectories: plan.trajectories}
    params: {name: sculpt_bust}
  program:
    type: sculpt.urscript
    in: {trajectory: trajectory, robot: robot, stock: stock}
    params: {name: sculpt_bust, cut_speed: 0.05}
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
  first_check:
    type: sculpt.initial_check
    in: {robot: robot, poses: plan_poses, trajectories: plan.trajectories,
         target: patches.target, workpiece: stock}
    params: {patch: 0, margin: 0.01}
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
  first_check: first_check
