fabflow: 1
name: sculpt-mobius
description: >
  RobotSculptor's Moebius ring (thesis Table 5.1: 8 patches; Figure 5.21: the outer patches cut
  with the loop's bottom blade, the inner ones with its side blade): a procedural thick Moebius
  ring sized for the UR5 turntable cell (mesh.primitive shape mobius: centre radius 0.12 m,
  stadium section 0.056 x 0.024 m turning half a turn, outer radius 0.148 m so it sits on the
  0.2 m drum within 0.6 m of the robot's base; its lowest point on z = 0). Eight strokes, four
  arcs along the outside and four along the inside of the ring (45, 135, 225, 315 deg), give
  eight patches (faces leaning more than max_tilt from +z, the underside, stay uncarved). Every
  patch gets Laplace-field toolpaths and loop-tool frames with the blade `blades` gives it
  (sculpt.tool_frames blades): the bottom blade on the four outer patches, the side blade (the
  loop turned by side_angle, 60 deg, about its facing, the handle leaning up out of the ring)
  on the four inner ones; the choice rides in the ToolPoses into planning and the report
  (figure blade). `blades: [auto, ...]` lets sculpt.tool_frames choose by the tool axis's
  clearance (measured here: it keeps the bottom blade everywhere, clear at 54-78 % of the
  poses against 50-76 % for the side blade, at about 30 s per patch).
  sculpt.select picks `plan_patches` (default every patch) thinned by `plan_stride` and
  `plan_max_samples`; sculpt.plan_sequence plans them one after another against a clay blank
  (sculpt.stock auto), with turntable turns between patches and the planner's fallbacks
  (turntable, reorient, other blade, split) before a toolpath is refused; sculpt.join +
  sculpt.urscript write the program of the safe trajectories only; sculpt.simulate carves the
  blank as that program would (PNG + PLY of the signed deviation); sculpt.report gives one
  report per patch (clearances, joint margins, coverage and deviation in the patch, refused
  paths with their reasons).
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: mobius}}}
  unit_scale: {type: float, default: 1.0, description: "mesh units -> metres (0.001 for mm)"}
  tool_width: {type: float, default: 0.02, description: "loop tool width, metres"}
  max_tilt: {type: float, default: 150.0, description: "faces leaning more than this from +z are not carved (degrees)"}
  rings: {type: int, default: 4, description: "patch overlap in triangle rings"}
  blade: {type: str, default: bottom, description: "bottom | side | auto: the blade of patches that `blades` does not name"}
  blades:
    type: list
    default: {value: [bottom, bottom, bottom, bottom, side, side, side, side]}
    description: "the blade per patch (sculpt.tool_frames blades): bottom outside, side inside (thesis Figure 5.21); auto lets sculpt.tool_frames choose"
  plan_patches:
    type: list
    default: {value: [0, 1, 2, 3, 4, 5, 6, 7]}
    description: "patches to plan, in planning order (0-3 outer at 45/135/225/315 deg, 4-7 inner at the same angles)"
  plan_stride: {type: int, default: 3, description: "plan every n-th sample of each toolpath"}
  plan_max_samples: {type: int, default: 250, description: "per patch, thin further to about this many samples (0: off)"}
  plan_iters: {type: int, default: 25, description: "planner stage-1 iterations (stage 2: 10 per fade round)"}
  stock_shape: {type: str, default: auto, description: "auto (a block when it leaves at most the loop depth of clay over the target, else offset) | offset (target grown by stock_margin) | box"}
  stock_margin: {type: float, default: 0.003, description: "clay blank beyond the target, metres"}
  sim_voxel: {type: float, default: 0.0015, description: "voxel of the carved preview, metres"}
  strokes:
    type: list
    description: "strokes on the ring, [[x, y, z], ...] each, metres in the target frame (4 outer, 4 inner)"
    default:
      value:
        - [[0.1422, 0.0401, 0.0321], [0.1339, 0.0618, 0.0296], [0.1191, 0.0865, 0.0323], [0.1038, 0.1038, 0.0344], [0.0859, 0.1183, 0.0365], [0.0608, 0.1319, 0.0344], [0.0393, 0.1393, 0.0364]]  # outer patch around 45 deg
        - [[-0.0384, 0.1362, 0.0428], [-0.0588, 0.1276, 0.0398], [-0.0819, 0.1127, 0.0418], [-0.0977, 0.0977, 0.0432], [-0.1107, 0.0804, 0.0446], [-0.1228, 0.0566, 0.0416], [-0.1291, 0.0364, 0.0427]]  # outer patch around 135 deg
        - [[-0.1290, -0.0364, 0.0138], [-0.1228, -0.0566, 0.0103], [-0.1108, -0.0805, 0.0119], [-0.0977, -0.0977, 0.0133], [-0.0818, -0.1126, 0.0147], [-0.0588, -0.1275, 0.0167], [-0.0384, -0.1362, 0.0137]]  # outer patch around 225 deg
        - [[0.0393, -0.1392, 0.0201], [0.0608, -0.1320, 0.0175], [0.0860, -0.1183, 0.0200], [0.1038, -0.1038, 0.0221], [0.1191, -0.0865, 0.0242], [0.1339, -0.0617, 0.0269], [0.1422, -0.0401, 0.0244]]  # outer patch around 315 deg
        - [[0.0888, 0.0251, 0.0239], [0.0840, 0.0387, 0.0264], [0.0751, 0.0545, 0.0237], [0.0659, 0.0659, 0.0215], [0.0551, 0.0759, 0.0195], [0.0397, 0.0860, 0.0216], [0.0259, 0.0917, 0.0196]]  # inner patch around 45 deg
        - [[-0.0267, 0.0948, 0.0132], [-0.0417, 0.0903, 0.0162], [-0.0592, 0.0815, 0.0142], [-0.0720, 0.0720, 0.0128], [-0.0834, 0.0606, 0.0114], [-0.0951, 0.0439, 0.0144], [-0.1019, 0.0287, 0.0133]]  # inner patch around 135 deg
        - [[-0.1019, -0.0288, 0.0422], [-0.0951, -0.0439, 0.0457], [-0.0834, -0.0606, 0.0441], [-0.0720, -0.0720, 0.0427], [-0.0592, -0.0815, 0.0412], [-0.0417, -0.0904, 0.0393], [-0.0267, -0.0947, 0.0423]]  # inner patch around 225 deg
        - [[0.0259, -0.0918, 0.0359], [0.0396, -0.0860, 0.0385], [0.0551, -0.0759, 0.0360], [0.0659, -0.0659, 0.0339], [0.0751, -0.0546, 0.0318], [0.0841, -0.0388, 0.0291], [0.0888, -0.0250, 0.0316]]  # inner patch around 315 deg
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
    params: {tool_width: $tool_width, r_near: 0.01, curvature_threshold: 60.0, blade: $blade,
             blades: $blades}
  preview:
    type: sculpt.preview
    in: {poses: poses, layout: patches.layout}
    params: {title: "Moebius ring: four outer and four inner stroke patches",
             elevation: 40.0, azimuth: -60.0}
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
  # sculpt.densify (relief, eye, face graphs) is not wired here: on the torso its inserted targets
  # made the export refuse 3 of 5 patches (2026-12-24: self-collision 1.4 mm < 4 mm, obstacles
  # 7.9 < 9 mm, arm-workpiece 8.5 < 9 mm); the bust and the Moebius ring were not run with it
  trajectory:
    type: sculpt.join
    in: {trajectories: plan.trajectories}
    params: {name: sculpt_mobius}
  program:
    type: sculpt.urscript
    in: {trajectory: trajectory, robot: robot, stock: stock}
    params: {name: sculpt_mobius, cut_speed: 0.05}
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
