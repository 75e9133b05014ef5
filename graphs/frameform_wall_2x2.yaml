fabflow: 1
name: frameform-wall-2x2
description: >
  The bulged wall of frameform_wall.yaml in a 2x2 decomposition: one cut along the continuous-bar
  stripes through the middle (bottom to top), then one cut along the straight-bar stripes on
  each side, from the boundary to the first cut. Four units of about 0.75 m x 0.75 m.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall, resolution: 90}}}
nodes:
  wall:
    type: frameform_wall.yaml
    in: {surface: $surface}
    params:
      seeds: [[0.0, -0.15, 0.75], [-0.375, 0.006, 0.75], [0.375, 0.006, 0.75]]
      families: [continuous, straight, straight]
      unit_load: [0.0, 0.0, -150.0]  # 300 N over the two columns of units
outputs:
  stripes: wall.stripes
  cuts: wall.cuts
  layout: wall.layout
  parameterizations: wall.parameterizations
  frames: wall.frames
  checks: wall.checks
  sequences: wall.sequences
