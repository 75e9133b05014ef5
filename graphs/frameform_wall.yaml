fabflow: 1
name: frameform-wall
description: >
  FrameForm I on the bulged wall (1.5 m x 1.5 m): shell FEM under 300 N on the top edge (fixed
  bottom edge), continuous bars along sigma2 (the vertical compression), the whole wall as one unit (no seeds; it exceeds
  the 1 m reach box, which frame.check reports), parameterization, initialized and checked
  frame (B500B 6 mm) and its fabrication sequence. The 2x2 decomposition is
  frameform_wall_2x2.yaml (the same graph with seeds).
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall, resolution: 90}}}
  seeds: {type: list, default: []}
  families: {type: list, default: []}
  unit_load: {type: list, default: [0.0, 0.0, -300.0]}  # per unit (300 N), on its highest nodes
nodes:
  supports:
    type: fem.supports
    in: {mesh: $surface}
    params: {preset: wall}
  loads:
    type: fem.loads
    in: {mesh: $surface}
    params: {preset: wall}
  fem:
    type: fem.shell
    in: {mesh: $surface, supports: supports, loads: loads}
    params: {thickness: 0.006}
  stripes:
    type: frame.stripes
    in: {mesh: $surface, tensors: fem.stress_tensors, stress: fem.von_mises}
    params: {principal: second}
  decompose:
    type: frame.decompose
    in: {stripes: stripes.stripes}
    params: {seeds: $seeds, families: $families}
  parameterize:
    type: frame.parameterize
    in: {unit: decompose.units}
  initialize:
    type: frame.initialize
    in: {param: parameterize}
    params: {load: $unit_load, diameter: 0.006, grade: B500B}
  check:
    type: frame.check
    in: {frame: initialize}
  sequence:
    type: frame.sequence
    in: {frame: initialize}
outputs:
  stripes: stripes.stripes
  continuous_stripes: stripes.continuous
  straight_stripes: stripes.straight
  cuts: decompose.cuts
  layout: decompose.layout
  parameterizations: parameterize
  frames: initialize
  checks: check
  sequences: sequence
