fabflow: 1
name: stuck
description: A node stuck in one long call (no progress, no cancellation points).
nodes:
  solver: {type: bt.stuck, params: {seconds: 60}}
outputs:
  out: solver
