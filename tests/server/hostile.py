"""A generator of hostile bridge messages (our own, independent of the hypothesis strategies).

``hostile_messages(rng, secret)`` yields ``(label, payload)`` pairs: text or binary payloads an
attacker or a broken client might send. ``secret`` is a folder outside the allowed ones whose
files must never be opened (the tests watch them with an audit hook).
"""

from __future__ import annotations

import json
import os
import random
import struct
from collections.abc import Iterator

from fabflow.server import protocol as P


def binary(header: dict | bytes, *bufs: bytes, magic: bytes = P.MAGIC,
           hlen: int | None = None) -> bytes:
    h = header if isinstance(header, bytes) else json.dumps(header).encode()
    out = struct.pack("<4sI", magic, len(h) if hlen is None else hlen) + h
    out += b"\0" * ((-len(out)) % 8)
    for b in bufs:
        out += b + b"\0" * ((-len(b)) % 8)
    return out


def _nest(rng: random.Random, depth: int, leaf: str = "0") -> str:
    s = leaf
    for _ in range(depth):
        s = f"[{s}]" if rng.random() < 0.5 else f'{{"k": {s}}}'
    return s


def _yaml_escapes(secret: str, rng: random.Random) -> str:
    target = rng.choice([os.path.join(secret, "sub.yaml"), os.path.join(secret, "data.txt"),
                         os.path.join(secret, "missing.yaml"), "../secret/sub.yaml",
                         "../../" * rng.randint(1, 6) + secret.lstrip("/") + "/sub.yaml",
                         "link.yaml", "~/" + "x.yaml"])
    t = json.dumps(target)
    return rng.choice([
        f"fabflow: 1\nnodes:\n  s: {{type: {t}}}\n",
        f"fabflow: 1\ninputs:\n  x: {{type: Any, default: {{node: {t}}}}}\nnodes: {{}}\n",
        f"fabflow: 1\nnodes:\n  m: {{type: mesh.load, params: {{path: {t}}}}}\n"
        "outputs:\n  mesh: m\n",
        f"fabflow: 1\nnodes:\n  r: {{type: bt.read_text, params: {{path: {t}}}}}\n"
        "outputs:\n  t: r\n",
    ])


def _bomb(levels: int) -> str:
    lines = ["fabflow: 1", "a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    lines.append(f"description: *a{levels - 1}")
    lines.append("nodes: {}")
    return "\n".join(lines) + "\n"


def hostile_messages(rng: random.Random, secret: str) -> Iterator[tuple[str, str | bytes]]:
    """An endless stream of mixed hostile messages."""
    kinds = [
        "deep", "deep_inputs", "nan", "bigint", "bigfloat", "bigint_override", "bigint_input",
        "ctrl_yaml", "bomb_yaml", "deep_yaml", "escape_yaml", "bad_utf8", "random_bytes",
        "truncated_json", "bad_frame_shape", "bad_frame_dtype", "bad_frame_len", "bad_magic",
        "unknown_type", "bad_fields", "cancel_junk", "hello_again", "run_ok", "bad_array_ref",
        "inline_array_junk", "huge_string_key", "garbage_unicode",
    ]
    while True:
        k = rng.choice(kinds)
        if k == "deep":
            yield k, '{"type": "ping", "data": ' + _nest(rng, rng.randint(65, 5000)) + "}"
        elif k == "deep_inputs":
            yield k, ('{"type": "run", "graph": "identity", "inputs": {"x": {"value": '
                      + _nest(rng, rng.randint(60, 3000)) + "}}}")
        elif k == "nan":
            lit = rng.choice(["NaN", "Infinity", "-Infinity"])
            yield k, rng.choice([f'{{"type": "ping", "data": {lit}}}',
                                 f'{{"type": "run", "graph": "trivial", "inputs": {{"x": '
                                 f'{{"value": {lit}}}}}}}'])
        elif k == "bigint":
            yield k, '{"type": "ping", "data": ' + "9" * rng.randint(1001, 20000) + "}"
        elif k == "bigfloat":
            yield k, '{"type": "ping", "data": [1, 2e' + str(rng.randint(309, 99999)) + "]}"
        elif k == "bigint_override":
            n = "-" * rng.randint(0, 1) + "7" * rng.randint(310, 1000)
            yield k, ('{"type": "run", "graph": "trivial", "overrides": {"plus.b": ' + n + "}}")
        elif k == "bigint_input":
            yield k, ('{"type": "run", "graph": "trivial", "inputs": {"x": {"value": '
                      + "8" * rng.randint(310, 1000) + "}}}")
        elif k == "ctrl_yaml":
            c = chr(rng.choice([0, 1, 7, 8, 11, 12, 27, 127, 0xFFFE]))
            yield k, json.dumps({"type": "run", "yaml": f"fabflow: 1\nname: a{c}b\nnodes: {{}}\n"})
        elif k == "bomb_yaml":
            yield k, json.dumps({"type": "run", "yaml": _bomb(rng.randint(3, 12))})
        elif k == "deep_yaml":
            d = rng.randint(65, 3000)
            yield k, json.dumps({"type": "run", "yaml": "fabflow: 1\nnodes: {}\ndescription: "
                                 + "[" * d + "]" * d + "\n"})
        elif k == "escape_yaml":
            yield k, json.dumps({"type": "run", "yaml": _yaml_escapes(secret, rng)})
        elif k == "bad_utf8":
            yield k, binary(b'{"type": "ping", "data": "\xff\xfe"}')
        elif k == "random_bytes":
            yield k, bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 64)))
        elif k == "truncated_json":
            s = json.dumps({"type": "run", "graph": "trivial", "inputs": {"x": {"value": 1.5}}})
            yield k, s[:rng.randint(0, len(s) - 1)]
        elif k == "bad_frame_shape":
            shape = rng.choice([[0, 2**39, 2**39], [2**39, 2**39], [-1], [1.5], ["3"], [1] * 9,
                                [2**40], [0, 2**62]])
            yield k, binary({"type": rng.choice(["hello", "run", "ping"]), "version": "1.0",
                             "graph": "identity",
                             "buffers": [{"dtype": "<f8", "shape": shape}]})
        elif k == "bad_frame_dtype":
            yield k, binary({"type": "ping", "buffers": [
                {"dtype": rng.choice(["|O", ">f8", "V8", "<U4", 7, None]), "shape": [1]}]},
                b"\0" * 8)
        elif k == "bad_frame_len":
            yield k, binary({"type": "ping"}, hlen=rng.choice([0, 2**31, 2**32 - 1, 3]))
        elif k == "bad_magic":
            yield k, binary({"type": "ping"}, magic=bytes(rng.getrandbits(8) for _ in range(4)))
        elif k == "unknown_type":
            yield k, json.dumps({"type": rng.choice(["", "x" * 300, "__class__", "Run", "run "]),
                                 "id": rng.randint(-10**6, 10**6)})
        elif k == "bad_fields":
            yield k, json.dumps(rng.choice([
                {"type": "run"}, {"type": "run", "graph": 5}, {"type": "run", "graph": "a" * 10**5},
                {"type": "run", "graph": "../../etc/passwd"}, {"type": "run", "graph": "trivial",
                                                              "inputs": []},
                {"type": "describe_graph", "graph": os.path.join(secret, "sub")},
                {"type": "run", "graph": "trivial", "overrides": {"plus.b": "x"}},
                {"type": "run", "graph": "trivial", "overrides": {"nope.b": 1}},
                {"type": "run", "graph": "trivial", "outputs": ["nope"]},
                {"type": "run", "graph": "trivial", "run_id": "../x"}]))
        elif k == "cancel_junk":
            yield k, json.dumps({"type": "cancel", "run_id": rng.choice(["", "nope", "a" * 200])})
        elif k == "hello_again":
            yield k, json.dumps({"type": "hello", "version": rng.choice(["1.0", "2.0", "x", ""])})
        elif k == "run_ok":
            yield k, json.dumps({"type": "run", "graph": "trivial",
                                 "inputs": {"x": {"value": rng.uniform(-1e6, 1e6)}}})
        elif k == "bad_array_ref":
            yield k, json.dumps({"type": "run", "graph": "identity", "inputs": {"x": {
                "value": {"$array": rng.choice([0, -1, 10**30, "0", None, True])}}}})
        elif k == "inline_array_junk":
            yield k, json.dumps({"type": "run", "graph": "identity", "inputs": {"x": {"value": {
                "$data": rng.choice([[1, 2, 3], ["a"], [[1], 2], 5]),
                "dtype": rng.choice(["<f8", "|O", "<i1"]),
                "shape": rng.choice([[3], [2, 2], [-1], [10**12], None, "x"])}}}})
        elif k == "huge_string_key":
            yield k, json.dumps({"type": "ping", "k" * rng.randint(1, 10**5): 1})
        elif k == "garbage_unicode":
            yield k, "".join(chr(rng.choice([0, 0xD800, 0xFFFF, 0x202E, 0x7B, 0x22, 0x5B]))
                             for _ in range(rng.randint(1, 50)))
