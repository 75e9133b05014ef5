fabflow: 1
name: frameform-stool
description: >
  FrameForm I on the stool: shell FEM under 1500 N on the top ring (fixed lowest ring),
  stress-aligned stripes (continuous bars along sigma1, the hoop direction), three units cut
  along the straight-bar stripes from three seeds at the waist, two Poisson parameterizations
  per unit, initialized and checked frames (B500A 4.5 mm) and their fabrication sequences.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: stool, resolution: 64}}}
  seeds:
    type: list
    default: [[0.12, 0.0, 0.225], [-0.06, 0.1039, 0.225], [-0.06, -0.1039, 0.225]]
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
    params: {principal: first}
  decompose:
    type: frame.decompose
    in: {stripes: stripes.stripes}
    params: {seeds: $seeds}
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
    # topology by the optimizer on the whole (thesis, Table 4.1: w_sparse 2.5-4.4, gamma 3):
    # IPOPT on all three units' straight-bar areas at once on the reassembled stool, then per
    # unit the shape of the kept bars (fixed topology, interface rows); frame.prune afterwards
    # removes what the whole still does not need. Per unit under the interface rows the area
    # stage removed no bar (the rows held every area at a_max). Three passes, each with every
    # straight bar's own vanishing rows; measured (2026-12-24, four runs, load 4.4-7.2, the
    # same bits but the global buckling figures' last digits): IPOPT stops by itself in every
    # pass (acceptable after 62 and 56 iterations, optimal after 45; before: passes 1-2 at the
    # 80 cap, infeasible), 18 + 8 + 2 of 77 straight bars by frame.topology (13-19 s) and
    # 4 by frame.prune: 45 straight bars, 2.427 kg, whole factor 1.727 (yield; member
    # buckling 24.5, global buckling 10.5), every unit passes frame.check; 55-93 s in all.
    params: {prune: true, whole_topology: true, w_sparse: 3.0}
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
  topology: ff2.topology
  pruning: ff2.pruning
