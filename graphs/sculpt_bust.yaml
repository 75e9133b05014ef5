fabflow: 1
name: sculpt-bust
description: >
  RobotSculptor style on the bust (closed head on a neck, base on z = 0, face towards -y):
  eight strokes (nose, both eyes, crown, back of the head, both sides, front of the neck)
  divide the head into eight patches (the flat base stays uncarved); every patch gets
  Laplace-field toolpaths along its long axis and loop-tool frames (ToolPoses, one per patch,
  in the object frame of `target`). The same graph runs on a scanned bust: set `surface`
  (mesh.load or --input), `unit_scale` (0.001 for mm; 0.0007 puts the Nefertiti scan's face at
  the demo bust's face height), `recenter: true` and `snap: radial` so that these strokes
  project onto it. The planner (sculpt.plan and on)
  consumes `poses` (list[ToolPoses], one item per patch).
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: bust}}}
  unit_scale: {type: float, default: 1.0, description: "mesh units -> metres (0.001 for mm)"}
  recenter: {type: bool, default: false, description: "base on z = 0, centred on the z axis"}
  snap_tolerance: {type: float, default: 0.0, description: "metres; 0 = 2% of the diagonal"}
  snap: {type: str, default: closest, description: "closest | radial (strokes of the demo bust onto a scan)"}
  tool_width: {type: float, default: 0.02, description: "loop tool width, metres"}
  rings: {type: int, default: 4, description: "patch overlap in triangle rings"}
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
nodes:
  patches:
    type: sculpt.decompose
    in: {mesh: $surface, strokes: $strokes}
    params: {unit_scale: $unit_scale, recenter: $recenter, snap_tolerance: $snap_tolerance,
             snap: $snap, stroke_units: target, max_tilt: 150.0, rings: $rings}
  paths:
    type: sculpt.toolpaths
    in: {patch: patches.patches}
    params: {tool_width: $tool_width, overlap: 0.3, axis: long, direction: alternating}
  poses:
    type: sculpt.tool_frames
    in: {patch: patches.patches, paths: paths.paths, target: patches.target}
    params: {tool_width: $tool_width, r_near: 0.01, curvature_threshold: 60.0}
  preview:
    type: sculpt.preview
    in: {poses: poses, layout: patches.layout}
    params: {title: "bust: eight stroke patches, paths along each patch's long axis",
             elevation: 10.0, azimuth: -80.0}
outputs:
  target: patches.target
  layout: patches.layout
  strokes: patches.strokes
  paths: paths.paths
  field: paths.field
  paths_report: paths.report
  poses: poses
  preview: preview
