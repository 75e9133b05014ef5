fabflow: 1
name: identity
description: Returns its input unchanged.
inputs:
  x: {type: Any, default: 0}
nodes:
  same: {type: bt.identity, in: {x: $x}}
outputs:
  out: same
