fabflow: 1
name: sculpt-relief
description: >
  RobotSculptor styles on the relief (bas-relief slab, base on z = 0): the carved top is
  decomposed from strokes into patches, every patch gets Laplace-field toolpaths and loop-tool
  frames (ToolPoses, one per patch, in the object frame of `target`). Three styles on the same
  shape: (a) parallel: one patch, paths along its long axis; (b) crossing: five strokes make
  five patches whose paths cross between neighbours (long axis on even, short axis on odd
  patches); (c) dense: two patches, a 10 mm tool at 50% overlap, constant cut direction.
  Frames re-align along the nose crest and the eye rims (curvature_threshold). The planner
  (sculpt.plan and on) consumes the *_poses outputs (list[ToolPoses], one item per patch).
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: relief}}}
  unit_scale: {type: float, default: 1.0, description: "mesh units -> metres (0.001 for mm)"}
  tool_width: {type: float, default: 0.02, description: "loop tool width, metres"}
  max_tilt: {type: float, default: 60.0, description: "faces leaning more than this from +z are not carved"}
  curvature_threshold: {type: float, default: 45.0, description: "1/m; frames re-align above it (nose crest, eye rims)"}
  rings: {type: int, default: 6, description: "patch overlap in triangle rings"}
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
