fabflow: 1
name: failing
description: One branch fails, the other finishes.
inputs:
  x: {type: float, default: 1.0}
nodes:
  good: {type: bt.add, in: {a: $x}, params: {b: 2.0}}
  bad: {type: bt.fail, params: {message: "bad node: deliberately broken"}}
  after: {type: bt.identity, in: {x: bad}}
outputs:
  good: good
  after: after
