fabflow: 1
name: latency
description: Progress events stamped with the time of the progress call.
nodes:
  tick: {type: bt.timestamp_progress, params: {n: 20, gap: 0.01}}
outputs:
  out: tick
