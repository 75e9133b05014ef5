fabflow: 1
name: frameform-wall-loadcases
description: >
  One initialized wall frame (frameform_wall.yaml, one unit, B500B 6 mm) optimized under the
  thesis's three 300 N load cases, to show how the result changes with the load: top (300 N
  down on the top edge, fixed bottom), shear (300 N along +x on the top edge, fixed bottom) and
  cantilever (clamped along the x-minimum side, 300 N down on the x-maximum side). Same
  optimizer settings for all three (frameform_optimize.yaml defaults, reach box opened to 2 m);
  compare the reports (weight, stress ratio, collapse load) and the stress-ratio pictures.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall, resolution: 90}}}
  max_iter: {type: int, default: 150}
nodes:
  wall:
    type: frameform_wall.yaml
    in: {surface: $surface}
  top:
    type: frameform_optimize.yaml
    in: {frames: wall.frames, target: $surface}
    params: {force: [0.0, 0.0, -300.0], reach_box: [2.0, 2.0, 2.0], max_iter: $max_iter}
  shear:
    type: frameform_optimize.yaml
    in: {frames: wall.frames, target: $surface}
    params: {force: [300.0, 0.0, 0.0], reach_box: [2.0, 2.0, 2.0], max_iter: $max_iter}
  cantilever:
    type: frameform_optimize.yaml
    in: {frames: wall.frames, target: $surface}
    params: {force: [0.0, 0.0, -300.0], load_at: highest, load_axis: x, support: lowest,
             support_axis: x, reach_box: [2.0, 2.0, 2.0], max_iter: $max_iter}
outputs:
  top_optimized: top.optimized
  top_report: top.report
  top_history: top.history
  shear_optimized: shear.optimized
  shear_report: shear.report
  shear_history: shear.history
  cantilever_optimized: cantilever.optimized
  cantilever_report: cantilever.report
  cantilever_history: cantilever.history
  initial_top: top.initial
  initial_shear: shear.initial
  initial_cantilever: cantilever.initial
