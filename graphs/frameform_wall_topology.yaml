fabflow: 1
name: frameform-wall-topology
description: >
  Shape AND topology optimization of the bulged wall (frameform_wall.yaml, one unit, B500B 6 mm)
  under 300 N down on its top edge: the straight bars' areas are design variables in [0, a_max]
  with the approximate-L0 sparsity term, bars below 10 % of a_max are removed afterwards (never
  cutting a piece of the frame loose: frame.optimize puts the thickest removed bars back until
  every part holds a support) and the rest set to a_max; keep_collapse holds the collapse load.
  Under this load the vertical continuous bars carry it and most horizontal straight bars can
  go (measured: 645 -> 239 straight bars, 17.75 -> 12.45 kg, collapse 101.6 -> 131.8 kN). Under
  the shear and cantilever loads of frameform_wall_loadcases.yaml the straight bars carry load
  and none is removed, so that graph keeps the topology fixed.
  Since 2026-12-24 the topology is decided by frame.topology on the whole (as the stool):
  IPOPT on the 645 straight-bar areas with the nodes fixed (w_sparse 3, every straight bar's
  own vanishing rows at the safety factor 1.5), three passes, each removal checked on the
  collapse factor; then the shape of the kept bars (fixed topology) and frame.prune. Measured
  (one run, load 3.4-6.5, 7.7 min in all, frame.topology 401 s: its three passes at the
  80-iteration cap, primal infeasibility 1e-3..1e-2, every removal checked): 451 + 118 + 22 bars
  by frame.topology, none by frame.prune, 645 -> 54 straight bars, 17.75 -> 10.15 kg, collapse
  factor 19.1 -> 2.39 (global buckling, >= 1.5), frame.check passes. The per-unit free topology
  this graph ran before (fixed_topology false) ended at the iteration cap after 12 min with all
  645 straight bars kept (README, not re-run this session).
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall, resolution: 90}}}
  max_iter: {type: int, default: 150}
nodes:
  wall:
    type: frameform_wall.yaml
    in: {surface: $surface}
  ff2:
    type: frameform_optimize.yaml
    in: {frames: wall.frames, target: $surface}
    params: {force: [0.0, 0.0, -300.0], whole_topology: true, fixed_topology: true,
             w_sparse: 3.0, prune: true, reach_box: [2.0, 2.0, 2.0], max_iter: $max_iter}
outputs:
  initial: ff2.initial
  optimized: ff2.optimized
  history: ff2.history
  report: ff2.report
  check: ff2.check
  collapse_before: ff2.collapse_before
  collapse_after: ff2.collapse_after
  sizing: ff2.sizing
  topology: ff2.topology
  pruning: ff2.pruning
