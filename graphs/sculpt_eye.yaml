fabflow: 1
name: sculpt-eye
description: >
  RobotSculptor's eye (thesis Table 5.1: 3 patches): a procedural eye relief on a
  0.12 x 0.08 m slab lying on the turntable (mesh.primitive shape eye: an almond opening with
  the eyeball's cap between a rounded upper lid (+y) and lower lid (-y), the brow's crease).
  Three strokes (upper lid, eyeball, lower lid) divide the top into three patches; the slab's
  walls stay uncarved. Every patch gets Laplace-field toolpaths along its long axis and
  loop-tool frames (bottom blade).
  sculpt.select picks `plan_patches` (default every patch) thinned by `plan_stride` and
  `plan_max_samples`; sculpt.plan_sequence plans them one after another against a clay blank
  (sculpt.stock auto), with turntable turns between patches and the planner's fallbacks
  (turntable, reorient, other blade, split) before a toolpath is refused; sculpt.join +
  sculpt.urscript write the program of the safe trajectories only; sculpt.simulate carves the
  blank as that program would (PNG + PLY of the signed deviation); sculpt.report gives one
  report per patch (clearances, joint margins, coverage and deviation in the patch, refused
  paths with their reasons).
  Between two cut samples sculpt.densify inserts movej targets where the arm's joint-linear
  motion would take the loop more than densify_tol off the planned tool path (the export
  verifies the inserted targets like every other).
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: eye}}}
  unit_scale: {type: float, default: 1.0, description: "mesh units -> metres (0.001 for mm)"}
  tool_width: {type: float, default: 0.02, description: "loop tool width, metres"}
  max_tilt: {type: float, default: 60.0, description: "faces leaning more than this from +z are not carved (degrees)"}
  rings: {type: int, default: 6, description: "patch overlap in triangle rings"}
  blade: {type: str, default: bottom, description: "bottom | side | auto (sculpt.tool_frames)"}
  plan_patches:
    type: list
    default: {value: [0, 1, 2]}
    description: "patches to plan, in planning order (0 upper lid, 1 eyeball, 2 lower lid)"
  plan_stride: {type: int, default: 3, description: "plan every n-th sample of each toolpath"}
  plan_max_samples: {type: int, default: 250, description: "per patch, thin further to about this many samples (0: off)"}
  plan_iters: {type: int, default: 25, description: "planner stage-1 iterations (stage 2: 10 per fade round)"}
  stock_shape: {type: str, default: auto, description: "auto (a block when it leaves at most the loop depth of clay over the target, else offset) | offset (target grown by stock_margin) | box"}
  stock_margin: {type: float, default: 0.003, description: "clay blank beyond the target, metres"}
  densify_tol: {type: float, default: 0.0005, description: "largest distance of the loop's profile from the planned tool path between two movej targets (sculpt.densify inserts targets), metres"}
  sim_voxel: {type: float, default: 0.001, description: "voxel of the carved preview, metres"}
  strokes:
    type: list
    description: "strokes on the eye, [[x, y, z], ...] each, metres in the target frame"
    default:
      value:
        - [[-0.0250, 0.0120, 0.0260], [0.0000, 0.0210, 0.0253], [0.0250, 0.0120, 0.0260]]  # upper lid
        - [[-0.0120, 0.0020, 0.0294], [0.0000, 0.0020, 0.0300], [0.0120, 0.0020, 0.0294]]  # eyeball
        - [[-0.0250, -0.0100, 0.0260], [0.0000, -0.0160, 0.0263], [0.0250, -0.0100, 0.0260]]  # lower lid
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
    params: {title: "eye: three stroke patches (upper lid, eyeball, lower lid)",
             elevation: 55.0, azimuth: -80.0}
  # --- RobotSculptor II: plan, program, carved preview, reports ----------------------------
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
  trajectory:
    type: sculpt.join
    in: {trajectories: plan.trajectories}
    params: {name: sculpt_eye}
  dense:
    type: sculpt.densify
    in: {robot: robot, trajectory: trajectory}
    params: {tol: $densify_tol}
  program:
    type: sculpt.urscript
    in: {trajectory: dense.trajectory, robot: robot, stock: stock}
    params: {name: sculpt_eye, cut_speed: 0.05}
  carved:
    type: sculpt.simulate
    in: {robot: robot, trajectory: dense.trajectory, stock: stock, target: patches.target,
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
  trajectory: dense.trajectory
  densify_report: dense.report
  program: program
  carved: carved.carved
  deviation: carved.deviation
  simulate_report: carved.report
  patch_deviation: patch_deviation
  report: report
