fabflow: 1
name: frameform-wall-letter-S
description: >
  The letter S on the bulged wall with the thesis's grid (15 continuous bars x 19 straight-bar
  levels, 1.5 m, 300 N on the top edge, B500B 6 mm; FrameForm I adds branching continuous bars
  where the gaps between the 15 bars exceed the 10.5 cm longest straight bar, else most gaps
  would get no straight bar). FrameForm II with the artistic term in density mode: the density
  of every bar, continuous and straight (art_bars all: what a person sees of the rebar; length
  per area with each bar's current length, Gaussian art_sigma = 5 cm), is asked to reach
  1 + art_gain times the initial density where field.texture's letter is 1 and to keep the
  initial density outside it (log-ratio least squares). The continuous bars bend into the S's
  spine and gather in its strokes, the straight bars slide into them; the nodes slide along
  the wall (surface_tol: at most 3 mm from its tangent planes) within a 5 cm move limit. The
  stress rows hold at 1.5 x the design load (load_factor; keep_collapse off: the initial
  wall's collapse factor, about 16 by global buckling, would otherwise hold every design at
  16 x the load). Free topology (fixed_topology false): with a density-mode letter
  frame.optimize optimizes the shape with every bar and then removes the straight bars outside
  the letter (texture < 0.05) that the structure does not need (letter_topology: one at a
  time, lowest texture first, each kept out only if no part comes loose, the governing
  collapse factor stays >= 1.02 x the 1.5 load factor, and the straight-bar density at every
  candidate stays >= 0.15 x the shaped frame's). frame.letter_density measures it: the
  straight-bar density optimized / initial inside the letter against outside (the issue's
  measure), and the share of the wall every bar covers as built. Measured (2026-12-24, load
  2.0, 3.8 min, acceptable stop after 273 iterations): straight-bar contrast 4.09, Pearson
  0.79; as built 1.01 -> 1.76, Pearson 0.92 (bench_letters's raster); 16.31 -> 13.69 kg;
  collapse factor 3.19 (global buckling). Counting the straight bars alone (art_bars
  straight, art_gain 2, 8 cm) gave 4.45 / 0.79 but as built only 1.39 / 0.66: rungs of
  straight bars between plain continuous bars, not an S. With 8 cm and art_gain 1 the S was
  a little crisper (1.85 / 0.92) but IPOPT stopped at 397 iterations in one run and at the
  500 cap in the next; with art_gain 0.5 the reloaded frame held only 1.32 x.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall, resolution: 90}}}
  letter: {type: str, default: S}
  w_art: {type: float, default: 1.0}
  art_sigma: {type: float, default: 0.05}
  art_mode: {type: str, default: density}
  art_gain: {type: float, default: 1.0}
  art_bars: {type: str, default: all}
  move_limit: {type: float, default: 0.05}
  surface_tol: {type: float, default: 0.003}
  max_iter: {type: int, default: 500}  # acceptable stop after 273 (art_bars all, art_gain 1, 5 cm)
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
    params: {n_u: 14, n_v: 19}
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
             move_limit: $move_limit, surface_tol: $surface_tol, fixed_topology: false,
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
