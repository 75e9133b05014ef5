fabflow: 1
name: frameform-optimize
description: >
  FrameForm II on initialized unit frames: frame.unit_loads assembles the whole structure
  (coincident bar ends on the cuts merged), analyses it under the user's load and hands every
  unit its neighbours' forces and moments along the cuts; frame.optimize then runs IPOPT on the
  units independently (list mapping: in parallel on the process/Dask executors), keeping the cut
  nodes in place so the units still meet; collapse loads before/after per unit and of the
  reassembled whole, frame.report per unit and frame.check of every optimized unit.
  Defaults: keep_collapse (the stress bounds hold at the initial collapse factor + 2 %, so the
  collapse load cannot fall) with stress_screen 0.97 (per-bar stress rows only for the near-
  critical bars, one KS row for the rest: about 5-15 s per stool unit), fixed_topology (shape
  optimization with every straight bar kept; the table graphs and
  frameform_wall_topology.yaml set it false: per unit, IPOPT first on the areas at the initial
  geometry, bars below area_threshold removed, then on the shape of the kept bars; with
  keep_collapse and free areas IPOPT used to thin the stool's straight bars to 0.5-0.97 a_max,
  none below the removal threshold), whole_topology false (true: frame.topology decides the
  topology on the whole before the units are handed their loads: IPOPT on every unit's
  straight-bar areas at once on the reassembled structure, nodes fixed, the whole's stress rows
  at safety_factor, w_sparse as given, up to topology_passes runs of topology_max_iter
  iterations, each removal checked on the whole's collapse factor; the units then run the
  shape stage with fixed topology. The stool graph uses it: per unit, under the interface rows,
  the area stage removed no bar, since any thinner bar changes the cut displacements the rows
  bound), max_iter 150 (per stage with free topology),
  interface_tol 0.01 (the force the neighbours would answer a change of a unit's cut-node
  displacements with stays below 1 % of the largest interface force: with the frozen forces
  alone the reassembled stool's collapse load fell from 29.6 to 28.9 kN, with the bound it
  rises to about 36.8 kN). Designs that hold (issue #13): frame.size_rebar first gives every
  unit the smallest rebar of `diameters` with which the whole structure's governing collapse
  factor reaches `safety_factor` (unchanged when the initial frame holds; the report says so
  plainly when even the largest does not); with `prune` true, frame.prune then removes the
  least-used straight bars of the optimized units while the reassembled whole keeps that
  factor (bisection on the number removed).
inputs:
  frames: {type: list, description: "initialized unit frames (frame.initialize mapped over units)"}
  target: {type: Mesh, description: "the target surface (target matching and the artistic field's mesh)"}
  art_field: {type: ScalarField, default: null, description: "per-vertex artistic field s on target (with w_art > 0)"}
  force: {type: list, default: [0.0, 0.0, -1500.0]}
  load_at: {type: str, default: highest}
  load_axis: {type: str, default: z}
  support: {type: str, default: frame}
  support_axis: {type: str, default: z}
  w_art: {type: float, default: 0.0}
  art_sigma: {type: float, default: 0.0}
  art_mode: {type: str, default: attract}  # density: the letter as a straight-bar density target
  art_gain: {type: float, default: 0.5}  # density mode: 1 + gain x the initial density inside
  art_bars: {type: str, default: straight}  # density mode: the bars counted (straight or all)
  w_sparse: {type: float, default: 0.1}
  fixed_topology: {type: bool, default: true}
  whole_topology: {type: bool, default: false}  # frame.topology: areas on the whole first
  topology_passes: {type: int, default: 3}
  topology_max_iter: {type: int, default: 80}
  keep_collapse: {type: bool, default: true}
  load_factor: {type: float, default: 1.0}  # stress rows at this multiple of the design load
  vanishing: {type: bool, default: true}  # free topology: stress rows (a/a_max) g <= 0
  whole_target: {type: float, default: 0.0}  # >0: unit rows scaled to this factor on the whole
  stress_screen: {type: float, default: 0.97}
  interface_tol: {type: float, default: 0.01}
  move_limit: {type: float, default: 0.01}
  surface_tol: {type: float, default: 0.0}
  max_iter: {type: int, default: 150}
  safety_factor: {type: float, default: 1.5}
  diameters: {type: list, default: [0.006, 0.008, 0.010, 0.012, 0.014, 0.016]}  # B500B, m
  prune: {type: bool, default: false}
  straight_max: {type: float, default: 0.105}
  reach_box: {type: list, default: [1.0, 1.0, 1.0]}
nodes:
  sizing:
    type: frame.size_rebar
    in: {units: $frames}
    params: {force: $force, safety_factor: $safety_factor, diameters: $diameters,
             load_at: $load_at, load_axis: $load_axis, support: $support,
             support_axis: $support_axis}
  topology:  # the straight bars the whole does not need, by IPOPT on all units' areas at once
    type: frame.topology
    in: {units: sizing.units}
    params: {enabled: $whole_topology, force: $force, safety_factor: $safety_factor,
             w_sparse: $w_sparse, passes: $topology_passes, max_iter: $topology_max_iter,
             stress_screen: $stress_screen, load_at: $load_at, load_axis: $load_axis,
             support: $support, support_axis: $support_axis}
  loads:
    type: frame.unit_loads
    in: {units: topology.units}
    params: {force: $force, load_at: $load_at, load_axis: $load_axis, support: $support,
             support_axis: $support_axis}
  optimize:
    type: frame.optimize
    in: {frame: loads.units, target: $target, art_field: $art_field}
    params: {w_art: $w_art, art_sigma: $art_sigma, art_mode: $art_mode, art_gain: $art_gain,
             art_bars: $art_bars,
             surface_tol: $surface_tol,
             w_sparse: $w_sparse, fixed_topology: $fixed_topology,
             keep_collapse: $keep_collapse, load_factor: $load_factor,
             vanishing: $vanishing, whole_target: $whole_target,
             stress_screen: $stress_screen,
             interface_tol: $interface_tol, move_limit: $move_limit,
             max_iter: $max_iter, reach_box: $reach_box,
             straight_max: $straight_max}
  prune:
    type: frame.prune
    in: {units: optimize.frame}
    params: {enabled: $prune, safety_factor: $safety_factor, support: $support,
             support_axis: $support_axis}
  reloads:  # the pruned units' handed-over loads again: forces redistribute when bars go
    type: frame.unit_loads
    in: {units: prune.units}
    params: {force: $force, load_at: $load_at, load_axis: $load_axis, support: $support,
             support_axis: $support_axis}
  collapse_before:
    type: frame.collapse_load
    in: {frame: loads.units}
  collapse_after:
    type: frame.collapse_load
    in: {frame: reloads.units}
  whole_after:
    type: frame.assemble
    in: {units: prune.units}
    params: {support: $support, support_axis: $support_axis}
  collapse_whole_before:
    type: frame.collapse_load
    in: {frame: loads.whole}
  collapse_whole_after:
    type: frame.collapse_load
    in: {frame: whole_after}
  report:
    type: frame.report
    in: {initial: loads.units, optimized: reloads.units, optimization: optimize.report}
    params: {reach_box: $reach_box}
  check:
    type: frame.check
    in: {frame: reloads.units}
    params: {reach_box: $reach_box, straight_max: $straight_max}
outputs:
  unit_frames: loads.units
  whole: loads.whole
  unit_loads_report: loads.report
  initial: optimize.initial
  optimized: reloads.units
  history: optimize.history
  optimization: optimize.report
  collapse_before: collapse_before.load
  collapse_after: collapse_after.load
  whole_optimized: whole_after
  collapse_whole_before: collapse_whole_before.load
  collapse_whole_after: collapse_whole_after.load
  report: report
  check: check
  sizing: sizing.report
  topology: topology.report
  pruning: prune.report
