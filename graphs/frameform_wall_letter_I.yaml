fabflow: 1
name: frameform-wall-letter-I
description: >
  The letter I on the bulged wall with the thesis's grid (15 continuous bars x 21 straight-bar
  levels, 1.5 m, 300 N on the top edge, B500B 6 mm; FrameForm I adds branching continuous bars
  where the gaps between the 15 bars exceed the 10.5 cm longest straight bar, else most gaps
  would get no straight bar). FrameForm II with the artistic term in density mode: the density
  of every bar, continuous and straight (art_bars all: what a person sees of the rebar; length
  per area with each bar's current length, Gaussian art_sigma = 5 cm), is asked to reach
  1 + art_gain times the initial density where field.texture's letter is 1 and to keep the
  initial density outside it (log-ratio least squares). The continuous bars gather into the
  stroke and zigzag there, so its straight bars run diagonally; the nodes slide along the wall
  (surface_tol: at most 3 mm from its tangent planes) within a 5 cm move limit. The stress rows
  hold at 1.5 x the design load (load_factor; keep_collapse off: the initial wall's collapse
  factor, about 16 by global buckling, would otherwise hold every design at 16 x the load).
  frame.letter_density measures it: the straight-bar density (length per area, Gaussian 5 cm)
  optimized / initial, inside the letter against outside (the issue's measure), and the share
  of the wall every bar covers as built. Measured (2026-12-24, load 0.7, 4.0 min, acceptable
  stop after 290 iterations): straight-bar contrast 1.49, Pearson 0.73; as built 1.03 -> 1.49,
  Pearson 0.88; collapse factor 18.6 (global buckling). Counting the straight bars alone
  (art_bars straight, art_gain 2) gave 1.64 / 0.93 in the straight bars but 1.34 / 0.65 as
  built: a fainter I. Topology fixed (every bar kept): the S's letter_topology left this
  frame at 1.2 x the load, below 1.5.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall, resolution: 90}}}
  letter: {type: str, default: I}
  w_art: {type: float, default: 1.0}
  art_sigma: {type: float, default: 0.05}
  art_mode: {type: str, default: density}
  art_gain: {type: float, default: 1.0}
  art_bars: {type: str, default: all}
  move_limit: {type: float, default: 0.05}
  surface_tol: {type: float, default: 0.003}
  max_iter: {type: int, default: 400}  # art_bars all, art_gain 1: acceptable stop after 290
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
  parameterize:
    type: frame.parameterize
    in: {unit: decompose.units}
    params: {n_u: 14, n_v: 21}
  initialize:
    type: frame.initialize
    in: {param: parameterize}
    params: {load: [0.0, 0.0, -300.0], diameter: 0.006, grade: B500B}
  letter_field:
    type: field.texture
    in: {mesh: $surface}
    params: {letter: $letter}
  ff2:
    type: frameform_optimize.yaml
    in: {frames: initialize, target: $surface, art_field: letter_field}
    params: {force: [0.0, 0.0, -300.0], w_art: $w_art, art_sigma: $art_sigma,
             art_mode: $art_mode, art_gain: $art_gain, art_bars: $art_bars, keep_collapse: false,
             load_factor: 1.5,
             move_limit: $move_limit, surface_tol: $surface_tol, fixed_topology: true,
             reach_box: [2.0, 2.0, 2.0], max_iter: $max_iter}
  density:
    type: frame.letter_density
    in: {initial: ff2.initial, optimized: ff2.optimized, field: letter_field}
outputs:
  letter_field: letter_field
  initial: ff2.initial
  optimized: ff2.optimized
  history: ff2.history
  optimization: ff2.optimization
  report: ff2.report
  check: ff2.check
  collapse_before: ff2.collapse_before
  collapse_after: ff2.collapse_after
  density: density.report
  density_ratio: density.ratio
