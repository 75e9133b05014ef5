fabflow: 1
name: mesh-info
description: Load or generate a mesh and report its counts, bounds and topology checks.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: stool}}}
nodes:
  info:
    type: mesh.info
    in: {mesh: $surface}
outputs:
  info: info
  surface: $surface
