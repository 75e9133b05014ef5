fabflow: 1
name: sculpt-relief
description: >
  RobotSculptor styles on the relief (bas-relief slab, base on z = 0): the carved top is
  decomposed from strokes into patches, every patch gets Laplace-field toolpaths and loop-tool
  frames (ToolPoses, one per patch, in the object frame of `target`). Three styles on the same
  shape: (a) parallel: one patch, paths along its long axis; (b) crossing: five strokes make
  five patches whose paths cross between neighbours (long axis on even, short axis on odd
  patches); (c) dense: two patches, a 10 mm tool at 50% overlap, constant cut direction. Frames
  re-align along the nose crest and the eye rims (curvature_threshold). Style (d) eye: the five
  strokes of (b) plus one in the right eye hollow, which becomes a patch of its own.
  RobotSculptor II runs on style (d): sculpt.select picks `plan_patches` (default all six: the eye,
  the nose, then the outer strokes, in that order) and thins them by `plan_stride` (default 3); sculpt.plan_sequence plans them in that order
  against a clay blank (sculpt.stock shape auto: the relief grown by `stock_margin`, a block would
  leave up to 33 mm of clay over the low rim), carving the
  blank after each patch; sculpt.join chains the trajectories into one program (sculpt.urscript)
  and one carved preview (sculpt.simulate: deviation heat map); sculpt.report gives one report
  per planned patch (clearance per link pair, joint margins, time, iterations, coverage and
  deviation within the patch's cut region from sculpt.patch_deviation, the whole model's
  prefixed model_). Unreachable or unresolved toolpaths are listed in those reports (checks
  no_unreachable_paths / no_excluded_paths) and left out of the program. eye_check: the eye
  patch's toolpaths as drawn (IK-initialised) vs the planned ones, clearance per collision pair:
  on the box blank (`stock_shape: box`) the drawn ones collide - the tool handle, tilted along
  the normals of the hollow's walls, enters the blank - and the planned ones do not; the offset
  blank (the default) keeps 3 mm off the walls and the drawn ones clear it too. Any other style can be planned by connecting its
  *_poses to `plan_poses` (or `plan_patches` indices into (d)).
  Between two cut samples sculpt.densify inserts movej targets where the arm's joint-linear
  motion would take the loop more than densify_tol off the planned tool path (the export
  verifies the inserted targets like every other).
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: relief}}}
  unit_scale: {type: float, default: 1.0, description: "mesh units -> metres (0.001 for mm)"}
  tool_width: {type: float, default: 0.02, description: "loop tool width, metres"}
  max_tilt: {type: float, default: 60.0, description: "faces leaning more than this from +z are not carved"}
  curvature_threshold: {type: float, default: 45.0, description: "1/m; frames re-align above it (nose crest, eye rims)"}
  rings: {type: int, default: 6, description: "patch overlap in triangle rings"}
  plan_patches:
    type: list
    default: {value: [5, 0, 1, 2, 3, 4]}
    description: "style (d) patches to plan, in planning order (default every patch: 5 = right eye, 0 = nose, then the four outer strokes; 0..5)"
  plan_stride: {type: int, default: 3, description: "plan every n-th sample of each toolpath (3: the whole relief plans in about 9 min on 2 cores)"}
  plan_iters: {type: int, default: 25, description: "planner stage-1 iterations (stage 2: 10 per fade round)"}
  stock_shape: {type: str, default: auto, description: "auto (a block when it leaves at most the loop depth of clay over the target, else offset; here: offset) | box (bounding-box block) | offset (target grown by stock_margin)"}
  stock_margin: {type: float, default: 0.003, description: "clay blank beyond the target, metres"}
  densify_tol: {type: float, default: 0.0005, description: "largest distance of the loop's cutting profile from the planned tool path between two movej targets (sculpt.densify inserts targets), metres"}
  sim_voxel: {type: float, default: 0.001, description: "voxel of the carved preview, metres"}
nodes:
  # --- style (a): one patch, parallel paths ------------------------------------------------
  parallel_patches:
    type: sculpt.decompose
    in: {mesh: $surface}
    params: {unit_scale: $unit_scale, max_tilt: $max_tilt, rings: $rings}
  parallel_paths:
    type: sculpt.toolpaths
    in: {patch: parallel_patches.patches}
    params: {tool_width: $tool_width, overlap: 0.3, axis: long, direction: alternating}
  parallel_poses:
    type: sculpt.tool_frames
    in: {patch: parallel_patches.patches, paths: parallel_paths.paths,
         target: parallel_patches.target}
    params: {tool_width: $tool_width, curvature_threshold: $curvature_threshold}
  # --- style (b): strokes -> five patches, crossing directions -----------------------------
  crossing_patches:
    type: sculpt.decompose
    in:
      mesh: $surface
      strokes:
        value:
          - [[0.0, -0.03, 0.0398], [0.0, -0.01, 0.0492], [0.0, 0.01, 0.0476], [0.0, 0.03, 0.0357]]
          - [[-0.07, 0.055, 0.0242], [-0.0233, 0.055, 0.0279], [0.0233, 0.055, 0.0279], [0.07, 0.055, 0.0242]]
          - [[-0.07, -0.045, 0.0259], [-0.0233, -0.045, 0.0309], [0.0233, -0.045, 0.0309], [0.07, -0.045, 0.0259]]
          - [[-0.065, -0.025, 0.0292], [-0.065, 0.0025, 0.0304], [-0.065, 0.03, 0.0285]]
          - [[0.065, -0.025, 0.0292], [0.065, 0.0025, 0.0304], [0.065, 0.03, 0.0285]]
    params: {unit_scale: $unit_scale, max_tilt: $max_tilt, rings: $rings}
  crossing_paths:
    type: sculpt.toolpaths
    in: {patch: crossing_patches.patches}
    params: {tool_width: $tool_width, overlap: 0.3, axis: alternate, direction: alternating}
  crossing_poses:
    type: sculpt.tool_frames
    in: {patch: crossing_patches.patches, paths: crossing_paths.paths,
         target: crossing_patches.target}
    params: {tool_width: $tool_width, curvature_threshold: $curvature_threshold}
  # --- style (c): two patches, dense constant-direction paths ------------------------------
  dense_patches:
    type: sculpt.decompose
    in:
      mesh: $surface
      strokes:
        value:
          - [[-0.06, -0.04, 0.0282], [-0.06, 0.0, 0.0315], [-0.06, 0.04, 0.0282]]
          - [[0.06, -0.04, 0.0282], [0.06, 0.0, 0.0315], [0.06, 0.04, 0.0282]]
    params: {unit_scale: $unit_scale, max_tilt: $max_tilt, rings: $rings}
  dense_paths:
    type: sculpt.toolpaths
    in: {patch: dense_patches.patches}
    params: {tool_width: 0.01, overlap: 0.5, axis: short, direction: constant, step: 0.0015}
  dense_poses:
    type: sculpt.tool_frames
    in: {patch: dense_patches.patches, paths: dense_paths.paths, target: dense_patches.target}
    params: {tool_width: 0.01, curvature_threshold: $curvature_threshold}
  # --- style (d): (b) plus the right eye hollow as a patch of its own (planned below) -------
  eye_patches:
    type: sculpt.decompose
    in:
      mesh: $surface
      strokes:
        value:
          - [[0.0, -0.03, 0.0398], [0.0, -0.01, 0.0492], [0.0, 0.01, 0.0476], [0.0, 0.03, 0.0357]]
          - [[-0.07, 0.055, 0.0242], [-0.0233, 0.055, 0.0279], [0.0233, 0.055, 0.0279], [0.07, 0.055, 0.0242]]
          - [[-0.07, -0.045, 0.0259], [-0.0233, -0.045, 0.0309], [0.0233, -0.045, 0.0309], [0.07, -0.045, 0.0259]]
          - [[-0.065, -0.025, 0.0292], [-0.065, 0.0025, 0.0304], [-0.065, 0.03, 0.0285]]
          - [[0.065, -0.025, 0.0292], [0.065, 0.0025, 0.0304], [0.065, 0.03, 0.0285]]
          - [[0.030, 0.021, 0.0280], [0.046, 0.021, 0.0280]]
    params: {unit_scale: $unit_scale, max_tilt: $max_tilt, rings: $rings}
  eye_paths:
    type: sculpt.toolpaths
    in: {patch: eye_patches.patches}
    params: {tool_width: $tool_width, overlap: 0.3, axis: long, direction: alternating}
  eye_poses:
    type: sculpt.tool_frames
    in: {patch: eye_patches.patches, paths: eye_paths.paths, target: eye_patches.target}
    params: {tool_width: $tool_width, curvature_threshold: $curvature_threshold}
  # --- RobotSculptor II: plan, program, carved preview, reports ----------------------------
  tool:
    type: sculpt.tool
    params: {profile: semicircular, width: $tool_width, depth: 0.01}
  robot:
    type: sculpt.robot
    in: {tool: tool}
  stock:
    type: sculpt.stock
    in: {target: eye_patches.target}
    params: {shape: $stock_shape, margin: $stock_margin}
  plan_poses:
    type: sculpt.select
    in: {poses: eye_poses}
    params: {patches: $plan_patches, stride: $plan_stride}
  plan:
    type: sculpt.plan_sequence
    in: {robot: robot, patches: plan_poses, target: eye_patches.target, stock: stock}
    params: {margin: 0.01, voxel: 0.002, iters_stage1: $plan_iters, iters_stage2: 10}
  trajectory:
    type: sculpt.join
    in: {trajectories: plan.trajectories}
    params: {name: sculpt_relief}
  dense:
    type: sculpt.densify
    in: {robot: robot, trajectory: trajectory}
    params: {tol: $densify_tol}
  program:
    type: sculpt.urscript
    in: {trajectory: dense.trajectory, robot: robot, stock: stock}
    params: {name: sculpt_relief, cut_speed: 0.05}
  carved:
    type: sculpt.simulate
    in: {robot: robot, trajectory: dense.trajectory, stock: stock, target: eye_patches.target,
         program: program}
    params: {voxel: $sim_voxel}
  patch_deviation:
    type: sculpt.patch_deviation
    in: {carved: carved.carved, target: eye_patches.target, poses: plan_poses,
         sim_report: carved.report}
    params: {coverage_tol: 0.001}
  report:
    type: sculpt.report
    in: {robot: robot, trajectory: plan.trajectories, plan_report: plan.reports,
         sim_report: patch_deviation, workpiece: stock}
    params: {margin: 0.01}
  eye_check:
    type: sculpt.initial_check
    in: {robot: robot, poses: plan_poses, trajectories: plan.trajectories,
         target: eye_patches.target, workpiece: stock}
    params: {patch: 0, margin: 0.01}
  # --- one picture per style ---------------------------------------------------------------
  parallel_preview:
    type: sculpt.preview
    in: {poses: parallel_poses, layout: parallel_patches.layout}
    params: {title: "style (a) parallel: one patch"}
  crossing_preview:
    type: sculpt.preview
    in: {poses: crossing_poses, layout: crossing_patches.layout}
    params: {title: "style (b) crossing: five patches, alternating axes"}
  dense_preview:
    type: sculpt.preview
    in: {poses: dense_poses, layout: dense_patches.layout}
    params: {title: "style (c) dense: two patches, 10 mm tool, 50% overlap", every: 40,
             axis_length: 0.004}
  eye_preview:
    type: sculpt.preview
    in: {poses: eye_poses, layout: eye_patches.layout}
    params: {title: "style (d) eye: (b) plus the right eye hollow as its own patch"}
outputs:
  target: parallel_patches.target
  parallel_layout: parallel_patches.layout
  parallel_paths: parallel_paths.paths
  parallel_field: parallel_paths.field
  parallel_report: parallel_paths.report
  parallel_poses: parallel_poses
  crossing_layout: crossing_patches.layout
  crossing_paths: crossing_paths.paths
  crossing_field: crossing_paths.field
  crossing_report: crossing_paths.report
  crossing_poses: crossing_poses
  dense_layout: dense_patches.layout
  dense_paths: dense_paths.paths
  dense_report: dense_paths.report
  dense_poses: dense_poses
  parallel_preview: parallel_preview
  crossing_preview: crossing_preview
  dense_preview: dense_preview
  eye_layout: eye_patches.layout
  eye_poses: eye_poses
  eye_preview: eye_preview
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
  eye_check: eye_check
