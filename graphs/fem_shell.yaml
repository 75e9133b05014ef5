fabflow: 1
name: fem-shell
description: >
  Shell FEM of one demo surface under the thesis's load case (stool and table: 1500 N down on
  the top ring, fixed lowest ring; wall: 300 N down on its top edge). Pick the shape and preset
  with --set surface.shape=table --set fem.loads_preset=table --set fem.supports_preset=table.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: stool}}}
nodes:
  fem:
    type: fem.shell
    in: {mesh: $surface}
    params: {thickness: 0.005, supports_preset: stool, loads_preset: stool}
outputs:
  result: fem.result
  von_mises: fem.von_mises
  principal_directions: fem.principal_directions
  report: fem.report
