fabflow: 1
name: crash
description: A node with a bug (ZeroDivisionError).
nodes:
  boom: {type: bt.crash}
outputs:
  out: boom
