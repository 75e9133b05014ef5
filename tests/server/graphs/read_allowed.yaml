fabflow: 1
name: read-allowed
description: Reads a file inside the graphs folder.
nodes:
  read: {type: bt.read_text, params: {path: data/hello.txt}}
outputs:
  text: read
