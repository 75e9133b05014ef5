fabflow: 1
name: trivial
description: x + b (load tests).
inputs:
  x: {type: float, default: 0.0}
nodes:
  plus: {type: bt.add, in: {a: $x}, params: {b: 1.0}}
outputs:
  y: plus
