fabflow: 1
name: frameform-wall-letter
description: >
  FrameForm II with an artistic target on the bulged wall (1.5 m, B500B 6 mm, one unit): the
  initialized frame of frameform_wall.yaml under 300 N down on its top edge, a letter projected
  onto the wall by field.texture as the attraction field s of the artistic term (w_art), the
  topology fixed (every straight bar kept), so the nodes are pulled towards the letter's strokes
  while weight, stresses and fabrication rules are optimized/constrained as usual. The letter is
  an input: run it for S, I and G (`--set letter=I`). The reach box is opened to 2 m: the thesis
  built the letter walls as one piece, and the 1.5 m wall exceeds the 1 m default box.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall, resolution: 90}}}
  letter: {type: str, default: S}
  w_art: {type: float, default: 1.0}
  move_limit: {type: float, default: 0.01}
  max_iter: {type: int, default: 150}
nodes:
  wall:
    type: frameform_wall.yaml
    in: {surface: $surface}
  letter_field:
    type: field.texture
    in: {mesh: $surface}
    params: {letter: $letter}
  ff2:
    type: frameform_optimize.yaml
    in: {frames: wall.frames, target: $surface, art_field: letter_field}
    params: {force: [0.0, 0.0, -300.0], w_art: $w_art, move_limit: $move_limit,
             fixed_topology: true,
             reach_box: [2.0, 2.0, 2.0], max_iter: $max_iter}
outputs:
  letter_field: letter_field
  initial: ff2.initial
  optimized: ff2.optimized
  history: ff2.history
  report: ff2.report
  check: ff2.check
  collapse_before: ff2.collapse_before
  collapse_after: ff2.collapse_after
