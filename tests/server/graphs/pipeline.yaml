fabflow: 1
name: pipeline
description: Scale a mesh, count its faces, add a number (incremental re-runs, early cutoff).
inputs:
  mesh: {type: Mesh}
nodes:
  scaled: {type: bt.scale, in: {mesh: $mesh}, params: {k: 2.0}}
  faces: {type: bt.count_faces, in: {mesh: scaled}}
  plus: {type: bt.add, in: {a: faces}, params: {b: 1.0}}
outputs:
  scaled: scaled
  total: plus
