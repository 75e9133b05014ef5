fabflow: 1
name: sleep
description: Sleeps with progress (cancellation, disconnects).
inputs:
  x: {type: Any, default: 1}
nodes:
  nap: {type: bt.sleep, in: {x: $x}, params: {seconds: 3.0, steps: 60}}
outputs:
  out: nap
