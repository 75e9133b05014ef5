fabflow: 1
name: invalid
nodes:
  a: {type: bt.nosuchnode}
  b: {type: bt.add, in: {a: a}, params: {bb: 3}}
outputs:
  out: b
