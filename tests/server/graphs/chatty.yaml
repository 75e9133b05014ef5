fabflow: 1
name: chatty
description: Many progress events, fast (slow-client tests).
nodes:
  talk: {type: bt.chatty, params: {n: 1000, payload: 0}}
outputs:
  out: talk
