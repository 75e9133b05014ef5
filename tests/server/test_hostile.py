"""Hostile input on the bridge's state machine: every case gets its exact error code and JSON
Pointer, nothing is opened outside the allowed folders (an audit hook watches canary files),
and a mixed stream of hostile messages over many connections produces no ``internal`` error
and no exception out of the machine. The socket version of the fuzz run is in the slow suite.
"""

from __future__ import annotations

import json
import os
import random

import pytest

from fabflow.engine.graph import GraphError
from fabflow.engine.registry import Registry
from fabflow.server import protocol as P
from fabflow.server.machine import encode_result
from tests.open_audit import never_opened

from . import nodes_for_tests
from .conftest import GRAPHS
from .hostile import binary, hostile_messages
from .test_machine import Harness, expect_error


@pytest.fixture
def secret(tmp_path):
    """Canary files outside the allowed folders; the test fails if any of them was opened."""
    d = tmp_path / "secret"
    d.mkdir()
    (d / "sub.yaml").write_text("canary_9f3_key: 1\nfabflow: 1\nnodes: {}\n")
    (d / "data.txt").write_text("canary 9f3 content\n")
    (d / "img.png").write_bytes(b"\x89PNG canary 9f3")
    with never_opened(list(d.iterdir())):
        yield d


def run_all(h: Harness) -> None:
    """Run every started run to its end the way the adapter does (graph errors included)."""
    while h.starts:
        a = h.starts.pop(0)
        run = a.run
        try:
            res = a.engine.run(run.graph, inputs=run.inputs, overrides=run.overrides,
                               executor="serial", cancel=run.cancel,
                               allowed_roots=a.allowed_roots, run_id=run.run_id,
                               on_event=lambda ev, run=run: h.perform(h.m.engine_event(run, ev)),
                               outputs=run.outputs or None)
            out = ("cancelled", res) if res.cancelled else ("done", res, encode_result(run, res))
        except GraphError as exc:
            out = ("graph_error", exc)
        except Exception as exc:  # noqa: BLE001 - what the adapter does
            out = ("error", exc)
        h.perform(h.m.run_done(run, out))


def test_parse_limits_with_json_pointers():
    h = Harness()
    ws, _ = h.open({})
    for lit in ("NaN", "Infinity", "-Infinity"):
        m = expect_error(h, ws, f'{{"type": "ping", "data": [1, {{"a": {lit}}}]}}', "bad_json",
                         "/data/1/a")
        assert f"{lit} is not JSON" in m["message"]
    deep = '{"type": "run", "graph": "identity", "inputs": {"x": {"value": ' + "[" * 900
    deep += "]" * 900 + "}}}"
    # level 1 is the message, 2 inputs, 3 x's object, 4.. the lists: the 65th level is the
    # 62nd list, inside 61 lists
    m = expect_error(h, ws, deep, "too_deep", "/inputs/x/value" + "/0" * 61)
    assert m["message"] == "objects and arrays are nested deeper than 64 levels"
    ok = '{"type": "ping", "data": ' + "[" * 63 + "]" * 63 + "}"  # 64 levels: accepted
    assert h.send(ws, ok)[0]["type"] == "pong"
    m = expect_error(h, ws, '{"type": "ping", "data": {"n/~": ' + "9" * 1001 + "}}",
                     "number_too_large", "/data/n~1~0")
    assert m["message"] == "not accepted: an integer of 1001 digits (at most 1000)"
    expect_error(h, ws, '{"type": "ping", "data": [0, 1e400]}', "number_too_large", "/data/1")
    assert h.send(ws, '{"type": "ping", "data": "' + "[{" * 200 + '"}')[0]["type"] == "pong"
    # the same limits in a binary frame's header
    expect_error(h, ws, binary(b'{"type": "ping", "data": NaN}'), "bad_json", "/data")
    assert h.m.stats["internal"] == 0 and not h.closed


def test_binary_frame_before_hello_with_an_absurd_shape():
    h = Harness()
    ws, _ = h.open()
    m = expect_error(h, ws, binary({"type": "hello", "version": "1.0", "buffers": [
        {"dtype": "<f8", "shape": [0, 2**39, 2**39]}]}), "bad_frame", "/buffers/0/shape")
    assert "too large" in m["message"]
    assert ws not in h.closed  # an error message, not a silent close; hello still possible
    assert h.send(ws, {"type": "hello", "version": P.PROTOCOL_VERSION})[0]["type"] == "hello"
    assert h.m.stats["internal"] == 0


def test_inline_yaml_control_characters_bombs_and_depth():
    h = Harness()
    ws, _ = h.open({})
    for ch, col in (("\x00", 8), ("\x07", 8), ("\x1b", 8)):
        m = expect_error(h, ws, {"type": "run", "yaml": f"fabflow: 1\nname: a{ch}b\nnodes: {{}}\n"},
                         "graph_invalid", "/yaml")
        p = m["details"]["problems"][0]
        assert (p["line"], p["col"]) == (2, col)
        assert f"U+{ord(ch):04X}" in p["message"] and "not allowed in a graph" in p["message"]
    bomb = ("fabflow: 1\na: &a [x, x, x]\nb: &b [*a, *a, *a]\nnodes: {}\n")
    m = expect_error(h, ws, {"type": "run", "yaml": bomb}, "graph_invalid", "/yaml")
    assert m["message"] == ("inline graphs may not use YAML aliases (line 3, *a); write the "
                            "values out")
    m = expect_error(h, ws, {"type": "run", "yaml": "fabflow: 1\nnodes: {}\ndescription: "
                             + "[" * 500 + "]" * 500 + "\n"}, "graph_invalid", "/yaml")
    assert "nest deeper than 64 levels" in m["message"] or "nesting depth" in m["message"]
    m = expect_error(h, ws, {"type": "run", "yaml": "fabflow: 1\nname: " + "9" * 5000
                             + "\nnodes: {}\n"}, "graph_invalid", "/yaml")
    assert "an integer of 5000 digits (at most 1000)" in m["message"]
    assert h.m.stats["internal"] == 0


def test_huge_integers_in_overrides_and_inputs():
    h = Harness()
    ws, _ = h.open({})
    big = "9" * 400
    msgs = h.send(ws, '{"type": "run", "graph": "trivial", "overrides": {"plus.b": ' + big + "}}")
    assert msgs[0]["type"] == "accepted"
    run_all(h)
    err = next(m for m, _ in h.inbox[ws] if m["type"] == "error")
    assert err["code"] == "graph_invalid" and err["path"] == "/overrides/plus.b", err
    assert "expects a number within the range of a double (about 1.8e308), got an integer " \
           "of 400 digits" in err["message"]
    assert big not in json.dumps(h.inbox[ws][-1][0])  # not echoed
    m = expect_error(h, ws, '{"type": "run", "graph": "trivial", "inputs": {"x": {"value": '
                     + big + "}}}", "bad_input", "/inputs/x/value")
    assert m["message"] == ("input 'x' expects a number within the range of a double (about "
                            "1.8e308), got an integer of 400 digits")
    assert h.m.stats["internal"] == 0


def test_field_texture_image_outside_is_refused_alike_whether_it_exists(tmp_path, secret):
    """No existence oracle: the same reply for an existing and a missing refused image."""
    import fabflow.nodes.field.nodes as field_nodes
    import fabflow.nodes.mesh.nodes as mesh_nodes

    reg = Registry()
    reg.add_module(nodes_for_tests)
    reg.add_module(mesh_nodes)
    reg.add_module(field_nodes)
    h = Harness(graphs=[str(GRAPHS)])
    h.m.registry = reg
    ws, _ = h.open({})
    finals = []
    for name in ("img.png", "missing.png"):
        for p in (str(secret / name), os.path.relpath(secret / name, GRAPHS)):
            msgs = h.send(ws, {"type": "run", "yaml": (
                "fabflow: 1\nnodes:\n  m: {type: mesh.primitive}\n"
                f"  t: {{type: field.texture, in: {{mesh: m}}, params: {{image: {json.dumps(p)}}}}}"
                "\noutputs:\n  f: t\n")})
            assert msgs[0]["type"] in ("accepted", "error"), msgs
            if msgs[0]["type"] == "error":
                finals.append(json.dumps(msgs[0]).replace(name, "N"))
                continue
            run_all(h)
            fin = h.inbox[ws][-1][0]
            assert fin["type"] == "run_finished" and not fin["ok"]
            err = fin["nodes"]["t"]["error"]
            assert "outside the folders" in err and "canary" not in err, err
            finals.append(err.replace(name, "N"))
    assert finals[0] == finals[2] and finals[1] == finals[3], finals
    assert h.m.stats["internal"] == 0


def _fuzz(n: int, seed: int, secret) -> Harness:
    rng = random.Random(seed)
    h = Harness(grace=0.1, max_runs_per_session=4)
    gen = hostile_messages(rng, str(secret))
    conns = []
    sent = 0
    while sent < n:
        hello = rng.random() < 0.85
        ws, _ = h.open({} if hello else None)
        conns.append(ws)
        for _ in range(rng.randint(1, 25)):
            label, payload = next(gen)
            if ws in h.closed:
                break
            h.perform(h.m.receive(ws, payload))  # must never raise
            sent += 1
        run_all(h)
        if rng.random() < 0.5:  # some clients just drop
            h.perform(h.m.disconnected(ws))
            for key in list(h.timers):
                h.fire(key)
    return h


def test_fuzz_300_hostile_messages_on_the_machine(secret):
    h = _fuzz(300, 17, secret)
    assert h.m.stats["internal"] == 0, h.m.stats
    assert h.m.stats["errors"] > 150  # most of them were refused, each with a reply
