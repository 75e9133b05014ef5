fabflow: 1
name: frameform-wall-2x2-opt
description: >
  The bulged wall under 300 N on its top edge, optimized two ways: decomposed into 2x2 units
  (frameform_wall_2x2.yaml; frame.unit_loads hands each unit its neighbours' forces, the four
  units optimize independently and in parallel) against one global optimization of the whole
  wall as a single unit (frameform_wall.yaml). Compare the reports (weight, max stress ratio,
  collapse load, IPOPT time) and the collapse loads of the reassembled 2x2 wall and of the
  global result. The single unit exceeds the 1 m reach box, so its box is opened to 2 m.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: wall, resolution: 90}}}
  max_iter: {type: int, default: 150}
nodes:
  units:
    type: frameform_wall_2x2.yaml
    in: {surface: $surface}
  whole:
    type: frameform_wall.yaml
    in: {surface: $surface}
  decomposed:
    type: frameform_optimize.yaml
    in: {frames: units.frames, target: $surface}
    params: {force: [0.0, 0.0, -300.0], max_iter: $max_iter}
  global:
    type: frameform_optimize.yaml
    in: {frames: whole.frames, target: $surface}
    params: {force: [0.0, 0.0, -300.0], reach_box: [2.0, 2.0, 2.0], max_iter: $max_iter}
outputs:
  decomposed_optimized: decomposed.optimized
  decomposed_report: decomposed.report
  decomposed_unit_loads: decomposed.unit_loads_report
  decomposed_whole_collapse_before: decomposed.collapse_whole_before
  decomposed_whole_collapse_after: decomposed.collapse_whole_after
  decomposed_whole_optimized: decomposed.whole_optimized
  global_optimized: global.optimized
  global_report: global.report
  global_collapse_before: global.collapse_before
  global_collapse_after: global.collapse_after
