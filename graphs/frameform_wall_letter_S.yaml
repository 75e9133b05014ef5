fabflow: 1
name: frameform-wall-letter-S
description: >
  The letter S on the bulged wall with the thesis's grid (15 continuous bars x 19 straight-bar
  levels, 1.5 m, 300 N on the top edge, B500B 6 mm; FrameForm I adds branching continuous bars
  where the gaps between the 15 bars exceed the 10.5 cm longest straight bar, else most gaps
  would get no straight bar). FrameForm II with the artistic term in density mode: the straight-bar
  density (length per area with each bar's current length, as letter_density measures it;
  Gaussian art_sigma = 5 cm) is asked to reach 1 + art_gain times the initial density where
  field.texture's letter is 1 and to keep the initial density outside it (log-ratio least
  squares), so straight bars slide along the continuous bars into the strokes and the continuous
  bars inside a stroke zigzag so that its straight bars run diagonally (longer bars per area).
  art_gain 2 (3 x the initial density asked for in the letter): the fabrication rules and the
  move limit let the letter reach far less than asked (measured inside / outside: S 1.58, I 1.64;
  I with art_gain 1: 1.48), so the ask is set high; the nodes slide along the wall (surface_tol: at most 3 mm from
  its tangent planes) within an 8 cm move limit (the S's strokes run across the continuous bars:
  with 5 cm, 226 IPOPT iterations, contrast 1.50, Pearson 0.86, the straight bars alone 1.75 x
  as dense inside the letter as outside; with 8 cm, 313 iterations, 1.58 / 0.88 / 1.85 and the
  bowls of the S fuller; 6.5 cm: 306, 1.56 / 0.88). The stress rows hold at 1.5 x the design load
  (load_factor; keep_collapse off: the initial wall's collapse factor, about 16 by global
  buckling, would otherwise hold every design at 16 x the load). letter_density
  measures it: the straight-bar density (length per area, Gaussian 5 cm) optimized / initial,
  inside the letter against outside. Free topology (fixed_topology false): with a density-mode
  letter frame.optimize optimizes the shape with every bar as above and then removes the
  straight bars outside the letter (texture < 0.05) that the structure does not need
  (letter_topology: one at a time, lowest texture first, each kept out only if no part comes
  loose, the governing collapse factor stays >= 1.02 x the 1.5 load factor, and the
  straight-bar density at every candidate stays >= 0.15 x the shaped frame's). With every
  bar kept, the S showed in the straight bars (1.58 / 0.88) but not as built: its continuous
  bars spread apart inside the letter so that its straight bars got longer, and with every
  bar at its real width the wall covered 0.206 of itself inside the letter against 0.186
  outside (1.11, Pearson 0.30; bench_letters's as-built measure). With the bars outside gone
  the S reads in the rungs as built. Measured (load 1.6, 4.5 min): 272 of 376 straight bars
  outside the letter removed, 16.31 -> 13.60 kg, straight-bar contrast 4.45 / Pearson 0.79, as
  built 1.39 / 0.66; collapse factor 1.62 under the load as frame.optimize is handed it and
  5.03 (global buckling) on the reloaded frame the graph outputs (frameform_optimize's reloads
  place the 300 N on the optimized frame's highest nodes again). The same on I was not taken:
  as built 1.34 -> 1.77, but its reloaded frame held only 1.2 x (global buckling), below 1.5.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall, resolution: 90}}}
  letter: {type: str, default: S}
  w_art: {type: float, default: 1.0}
  art_sigma: {type: float, default: 0.05}
  art_mode: {type: str, default: density}
  art_gain: {type: float, default: 2.0}
  move_limit: {type: float, default: 0.08}
  surface_tol: {type: float, default: 0.003}
  max_iter: {type: int, default: 400}  # acceptable stop after 313 (move_limit 0.08; 0.05: 226-251, frame.optimize v10; 292 with v9)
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
             art_mode: $art_mode, art_gain: $art_gain, keep_collapse: false, load_factor: 1.5,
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
