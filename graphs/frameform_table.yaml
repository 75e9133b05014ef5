fabflow: 1
name: frameform-table
description: >
  FrameForm I on the table: shell FEM under 1500 N on the top rim (fixed foot rim), continuous
  bars along sigma2 (the meridional compression down the stem), three units cut along the
  continuous-bar stripes from three seeds on the stem, parameterizations with branching
  continuous bars where the meridians fan out into the foot and the top, checked frames
  (B500A 4.5 mm) and fabrication sequences.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: table}}}
  seeds:
    type: list
    default: [[0.05, 0.0, 0.375], [-0.025, 0.0433, 0.375], [-0.025, -0.0433, 0.375]]
  unit_load: {type: list, default: [0.0, 0.0, -500.0]}  # per unit (1500 N / 3 units), on its highest nodes
nodes:
  supports:
    type: fem.supports
    in: {mesh: $surface}
    params: {preset: stool}
  loads:
    type: fem.loads
    in: {mesh: $surface}
    params: {preset: stool}
  fem:
    type: fem.shell
    in: {mesh: $surface, supports: supports, loads: loads}
    params: {thickness: 0.005}
  stripes:
    type: frame.stripes
    in: {mesh: $surface, tensors: fem.stress_tensors, stress: fem.von_mises}
    params: {principal: second}
  decompose:
    type: frame.decompose
    in: {stripes: stripes.stripes}
    params: {seeds: $seeds, families: [continuous, continuous, continuous]}
  parameterize:
    type: frame.parameterize
    in: {unit: decompose.units}
  initialize:
    type: frame.initialize
    in: {param: parameterize}
    params: {load: $unit_load, diameter: 0.0045, grade: B500A}
  check:
    type: frame.check
    in: {frame: initialize}
  sequence:
    type: frame.sequence
    in: {frame: initialize}
  ff2:  # FrameForm II: unit loads, IPOPT per unit (mapped), collapse loads, reports
    type: frameform_optimize.yaml
    in: {frames: initialize, target: $surface}
    # topology by the optimizer (thesis, Table 4.1: w_sparse 2.5-4.4, gamma 3): free straight-bar
    # areas, staged (IPOPT on the areas, then on the shape of the kept bars), the rows scaled so
    # that the whole keeps 1.5 (whole_target); frame.prune afterwards removes what the whole
    # still does not need
    params: {prune: true, fixed_topology: false, w_sparse: 3.0, whole_target: 1.5,
             keep_collapse: false}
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
  initial: ff2.initial
  optimized: ff2.optimized
  history: ff2.history
  report: ff2.report
  optimization: ff2.optimization
  optimized_checks: ff2.check
  collapse_before: ff2.collapse_before
  collapse_after: ff2.collapse_after
  whole_optimized: ff2.whole_optimized
  collapse_whole_before: ff2.collapse_whole_before
  collapse_whole_after: ff2.collapse_whole_after
  sizing: ff2.sizing
  pruning: ff2.pruning
