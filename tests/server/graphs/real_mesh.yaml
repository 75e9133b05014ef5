fabflow: 1
name: real-mesh
description: The library's own mesh nodes over the bridge.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {}}}
nodes:
  info: {type: mesh.info, in: {mesh: $surface}}
outputs:
  report: info
