fabflow: 1
name: mesh-identity
description: Returns its mesh unchanged.
inputs:
  mesh: {type: Mesh}
nodes:
  same: {type: bt.mesh_identity, in: {mesh: $mesh}}
outputs:
  mesh: same
