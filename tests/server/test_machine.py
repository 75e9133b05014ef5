"""The bridge's session logic without sockets: the sans-I/O machine driven directly.

Malformed messages and frames, the hello phase, tokens, resume and replay, backpressure, the
run lifecycle (queueing, cancel, the grace period and release), and what inline graphs may
open. Deterministic: time moves only when a test fires a timer, runs end when a test ends them.
"""

from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest

from fabflow.engine.run import Event, EventKind
from fabflow.server import protocol as P
from fabflow.server.machine import (
    Bridge,
    CancelRun,
    CancelTimer,
    Close,
    Conn,
    Offload,
    SetTimer,
    StartRun,
    Transmit,
    encode_result,
)
from tests.open_audit import never_opened

from .conftest import config, make_registry

REG = make_registry()


class Harness:
    """Performs the machine's actions the way the websockets adapter does, synchronously."""

    def __init__(self, **cfg) -> None:
        self.m = Bridge(config(**cfg), REG, server_name="test")
        self.inbox: dict[Conn, list[tuple[dict, list]]] = {}
        self.closed: dict[Conn, tuple[int, str]] = {}
        self.timers: dict = {}
        self.starts: list[StartRun] = []
        self.cancels: list[CancelRun] = []
        self.reading: set[Conn] = set()  # connections whose client reads its messages

    def perform(self, actions) -> None:
        for a in actions:
            if isinstance(a, Transmit):
                self.drain(a.conn)
            elif isinstance(a, Offload):
                try:
                    result = a.job()
                except Exception as exc:  # noqa: BLE001
                    self.perform(self.m.offload_done(a, error=exc))
                else:
                    self.perform(self.m.offload_done(a, result))
            elif isinstance(a, Close):
                if a.flush:
                    self.drain(a.conn, force=True)
                self.closed[a.conn] = (a.code, a.reason)
                self.perform(self.m.disconnected(a.conn))
            elif isinstance(a, SetTimer):
                self.timers[a.key] = a.delay
            elif isinstance(a, CancelTimer):
                self.timers.pop(a.key, None)
            elif isinstance(a, StartRun):
                self.starts.append(a)
            elif isinstance(a, CancelRun):
                self.cancels.append(a)
            else:
                raise AssertionError(a)

    def drain(self, conn: Conn, force: bool = False) -> None:
        if conn not in self.reading and not force:
            return
        while conn.out:
            payload = conn.out[0][0]
            data = b"".join(bytes(p) for p in payload) if isinstance(payload, list) else payload
            msg, arrays = P.decode_frame(data)
            assert P.check_server_message(msg) == [], msg
            self.inbox.setdefault(conn, []).append((msg, arrays))
            self.perform(self.m.sent(conn, payload))

    def open(self, hello: dict | None = None, read: bool = True) -> tuple[Conn, dict | None]:
        conn, actions = self.m.connect()
        if read:
            self.reading.add(conn)
        self.perform(actions)
        if hello is None:
            return conn, None
        msgs = self.send(conn, {"type": "hello", "version": P.PROTOCOL_VERSION, **hello})
        return conn, msgs[0] if msgs else None

    def send(self, conn: Conn, payload) -> list[dict]:
        """Send a message (dict, text or bytes); the messages the client got meanwhile."""
        n = len(self.inbox.get(conn, []))
        if isinstance(payload, dict):
            payload = json.dumps(payload)
        self.perform(self.m.receive(conn, payload))
        return [m for m, _ in self.inbox.get(conn, [])[n:]]

    def fire(self, key) -> None:
        assert key in self.timers, (key, self.timers)
        del self.timers[key]
        self.perform(self.m.timer(key))

    def run_next(self) -> None:
        """Run the oldest started run to its end on the serial executor."""
        a = self.starts.pop(0)
        run = a.run
        res = a.engine.run(run.graph, inputs=run.inputs, overrides=run.overrides,
                           executor="serial", cancel=run.cancel, allowed_roots=a.allowed_roots,
                           on_event=lambda ev: self.perform(self.m.engine_event(run, ev)),
                           run_id=run.run_id, outputs=run.outputs or None)
        outcome = ("cancelled", res) if res.cancelled else ("done", res, encode_result(run, res))
        self.perform(self.m.run_done(run, outcome))

    def types(self, conn: Conn) -> list[str]:
        return [m["type"] for m, _ in self.inbox.get(conn, [])]


def frame(header, *bufs: bytes, magic=P.MAGIC, hlen=None) -> bytes:
    h = json.dumps(header).encode()
    out = struct.pack("<4sI", magic, len(h) if hlen is None else hlen) + h
    out += b"\0" * ((-len(out)) % 8)
    for b in bufs:
        out += b + b"\0" * ((-len(b)) % 8)
    return out


def expect_error(h: Harness, conn: Conn, payload, code: str, path: str | None = None) -> dict:
    msgs = h.send(conn, payload)
    assert len(msgs) == 1 and msgs[0]["type"] == "error", msgs
    assert msgs[0]["code"] == code, msgs[0]
    if path is not None:
        assert msgs[0].get("path") == path, msgs[0]
    return msgs[0]


def test_malformed_messages_get_structured_errors():
    h = Harness()
    ws, hello = h.open({})
    assert hello["type"] == "hello"
    for payload, code, path in [
            ("{not json", "bad_json", None), ("", "bad_json", None),
            ("[1, 2, 3]", "bad_message", None), ('"hello"', "bad_message", None),
            ("{}", "bad_message", "/type"), ('{"type": 7}', "bad_message", "/type"),
            ('{"type": "explode", "id": 3}', "unknown_type", "/type"),
            ('{"type": "describe_graph", "graph": 5}', "invalid_field", "/graph"),
            ('{"type": "run", "graph": "identity", "grpah": 1}', "invalid_field", "/grpah"),
            ('{"type": "run"}', "invalid_field", "/graph"),
            ('{"type": "run", "graph": "a", "yaml": "b"}', "invalid_field", "/yaml"),
            ('{"type": "run", "graph": "identity", "run_id": "a b/c"}', "invalid_field",
             "/run_id"),
            ('{"type": "run", "graph": "identity", "inputs": {"x": 3}}', "invalid_field",
             "/inputs/x"),
            ('{"type": "run", "graph": "identity", "inputs": {"x": {"value": {"$array": 0}}}}',
             "bad_input", "/inputs/x/value/$array"),
            ('{"type": "cancel", "run_id": 5}', "invalid_field", "/run_id"),
            ('{"type": "cancel", "run_id": "nope"}', "unknown_run", "/run_id"),
            ('{"type": "ping", "id": [1]}', "invalid_field", "/id"),
            ('{"type": "hello", "version": "1.0"}', "bad_message", "/type"),
            ("[" * 100000 + "]" * 100000, "too_deep", "/0" * 64),
            ('{"type": "run", "graph": "identity", "buffers": []}', "bad_frame", "/buffers"),
            ('{"type": "run", "graph": "no-such-graph"}', "unknown_graph", "/graph")]:
        expect_error(h, ws, payload, code, path)
    m = expect_error(h, ws, '{"type": "describe_graph", "id": "q"}', "invalid_field", "/graph")
    assert m["re"] == "q"
    assert h.send(ws, {"type": "ping", "id": "alive"})[0]["re"] == "alive"
    assert h.m.stats["internal"] == 0 and not h.closed


def test_broken_binary_frames():
    v = np.arange(12, dtype="<f8").tobytes()
    run = {"type": "run", "graph": "identity",
           "inputs": {"x": {"value": {"$array": 0, "dtype": "<f8", "shape": [4, 3]}}}}
    spec = {**run, "buffers": [{"dtype": "<f8", "shape": [4, 3]}]}
    h = Harness()
    ws, _ = h.open({})
    for payload, code, path in [
            (b"", "bad_frame", None), (b"\x00\x01\x02", "bad_frame", None),
            (os.urandom(64), "bad_frame", None), (b'{"type": "ping"}', "bad_frame", None),
            (frame({"type": "ping"}, magic=b"XXXX"), "bad_frame", None),
            (frame({"type": "ping"}, hlen=10**6), "bad_frame", None),
            (struct.pack("<4sI", P.MAGIC, 4) + b"{{{{", "bad_json", None),
            (frame([1, 2]), "bad_message", None),
            (frame(spec, v[:40]), "bad_frame", "/buffers/0"),
            (frame(spec, v + b"\0" * 16), "bad_frame", None),
            (frame({**run, "buffers": [{"dtype": "|O", "shape": [1]}]}, v), "bad_frame",
             "/buffers/0/dtype"),
            (frame({**run, "buffers": [{"dtype": "<f8", "shape": [-1]}]}, v), "bad_frame",
             "/buffers/0/shape"),
            (frame({**run, "buffers": [{"dtype": "<f8"}]}, v), "bad_frame", "/buffers/0"),
            (frame({**run, "buffers": "x"}, v), "bad_frame", "/buffers"),
            (frame({**spec, "inputs": {"x": {"value": {"$array": 1}}}}, v), "bad_input",
             "/inputs/x/value/$array"),
            (frame({**spec, "inputs": {"x": {"value": {"$array": 0, "dtype": "<f8",
                                                       "shape": [5, 3]}}}}, v),
             "bad_input", "/inputs/x")]:
        expect_error(h, ws, payload, code, path)
    # a correct frame works on the same connection
    msgs = h.send(ws, frame({**spec, "id": "ok"}, v))
    assert msgs[0]["type"] == "accepted" and msgs[0]["re"] == "ok"
    h.run_next()
    result = next((m, a) for m, a in h.inbox[ws] if m["type"] == "result")
    out = P.unpack_values(result[0]["outputs"], result[1])["out"]
    np.testing.assert_array_equal(out, np.arange(12.0).reshape(4, 3))
    assert h.types(ws)[-1] == "run_finished" and h.inbox[ws][-1][0]["ok"]
    assert h.m.stats["internal"] == 0


def test_hello_phase():
    h = Harness(hello_timeout=0.5)
    ws, _ = h.open()
    assert h.timers[("hello", ws)] == 0.5
    expect_error(h, ws, '{"type": "ping"}', "hello_required", "/type")
    expect_error(h, ws, "garbage", "bad_json")
    m = h.send(ws, {"type": "hello", "version": "2.0"})[0]
    assert m["code"] == "version_mismatch" and m["details"]["server_version"] == "1.1"
    assert h.closed[ws][0] == P.CloseCode.VERSION_MISMATCH
    assert h.send(ws, {"type": "ping"}) == []  # nothing more on a closing connection
    # a v2 hello with fields this server does not know: still told and closed
    ws, _ = h.open()
    m = h.send(ws, {"type": "hello", "version": "2.1", "id": 1, "features": ["x"],
                    "auth": {"k": 1}})[0]
    assert m["code"] == "version_mismatch" and m["re"] == 1
    assert h.closed[ws][0] == P.CloseCode.VERSION_MISMATCH
    # another minor version is fine, and the hello timer goes
    ws, hello = h.open({"version": "1.7"})
    assert hello["type"] == "hello" and ("hello", ws) not in h.timers
    # silence: closed when the hello timer fires
    ws, _ = h.open()
    h.fire(("hello", ws))
    assert h.closed[ws][0] == P.CloseCode.HELLO_TIMEOUT


def test_token():
    h = Harness(token="s3cret-token")
    for tok, what in ((None, "missing token"), ("wrong", "wrong token"),
                      ("s3cret-token-but-longer", "wrong token"), ("nope", "wrong token")):
        ws, m = h.open({} if tok is None else {"token": tok})
        assert m["code"] == "unauthorized" and m["message"] == what and m["path"] == "/token"
        assert h.closed[ws][0] == P.CloseCode.UNAUTHORIZED
    assert h.m.stats["unauthorized"] == 4 and not h.m.sessions
    ws, m = h.open({"token": "s3cret-token"})
    assert m["type"] == "hello"


def _run(h: Harness, ws: Conn, **msg) -> str:
    msgs = h.send(ws, {"type": "run", **msg})
    acc = [m for m in msgs if m["type"] == "accepted"]
    assert acc, msgs
    return acc[0]["run_id"]


def test_run_lifecycle_queue_and_cancel():
    h = Harness(max_concurrent_runs=1)
    a, _ = h.open({})
    b, _ = h.open({})
    ra = _run(h, a, graph="trivial", inputs={"x": {"value": 1.0}})
    assert h.inbox[a][-1][0]["queued"] is False and len(h.starts) == 1
    rb = _run(h, b, graph="trivial", inputs={"x": {"value": 2.0}})
    assert h.inbox[b][-1][0]["queued"] is True and len(h.starts) == 1  # one slot
    rb2 = _run(h, b, graph="trivial", inputs={"x": {"value": 3.0}})
    # a queued run cancelled: cancelled and finished at once, never started
    msgs = h.send(b, {"type": "cancel", "run_id": rb2, "id": 7})
    assert [m["type"] for m in msgs] == ["ack", "cancelled", "run_finished"]
    assert msgs[2]["cancelled"] and not h.cancels
    h.run_next()  # a's run ends, b's first starts
    assert h.types(a)[-1] == "run_finished" and h.inbox[a][-1][0]["ok"]
    assert len(h.starts) == 1 and h.starts[0].run.run_id == rb
    # cancelling a started run asks the adapter to stop it
    h.send(b, {"type": "cancel", "run_id": rb})
    assert h.cancels and h.cancels[0].run.run_id == rb
    h.run_next()
    fin = h.inbox[b][-1][0]
    assert fin["type"] == "run_finished" and fin["cancelled"]
    assert h.m.running == 0 and not h.m.waiting
    assert h.m.stats["runs_ok"] == 1 and h.m.stats["runs_cancelled"] == 2
    expect_error(h, a, {"type": "run", "graph": "trivial", "run_id": ra}, "duplicate_run_id",
                 "/run_id")


def test_runs_per_session_and_inline_limits():
    h = Harness(max_runs_per_session=1, allow_inline=False)
    ws, hello = h.open({})
    assert "inline_yaml" not in hello["capabilities"]
    m = expect_error(h, ws, {"type": "run", "yaml": "fabflow: 1\nnodes: {}\n"},
                     "inline_not_allowed", "/yaml")
    assert "--allow-inline" in m["message"]
    _run(h, ws, graph="sleep")
    expect_error(h, ws, {"type": "run", "graph": "sleep"}, "too_many_runs")


def test_disconnect_cancels_after_the_grace_period_and_releases():
    h = Harness(grace=0.3)
    ws, hello = h.open({})
    sid = hello["session"]
    _run(h, ws, graph="sleep")
    _run(h, ws, graph="trivial", inputs={"x": {"value": 1.0}})  # queued behind it
    start = h.starts[0]
    h.perform(h.m.disconnected(ws))
    assert h.timers[("grace", sid)] == 0.3 and sid in h.m.sessions
    h.fire(("grace", sid))
    assert sid not in h.m.sessions
    sess_engine = start.engine
    assert h.cancels and h.cancels[0].run is start.run and start.run.cancel.cancelled
    assert h.m.stats["runs_cancelled"] == 1  # the queued one: finished at once
    h.starts.pop(0)
    h.perform(h.m.run_done(start.run, ("cancelled", None)))
    assert h.m.stats["runs_cancelled"] == 2 and h.m.running == 0 and not h.m.owner
    assert sess_engine is not None and not h.m.sessions


def test_resume_replays_missed_events_and_takes_over():
    h = Harness(grace=5.0)
    a, hello = h.open({})
    sid = hello["session"]
    _run(h, a, graph="trivial", inputs={"x": {"value": 1.0}})
    h.perform(h.m.disconnected(a))  # dropped mid-run
    seen = h.inbox[a][-1][0]["seq"]
    h.run_next()  # the run finishes while the client is away
    b, hello = h.open({"session": sid, "last_seq": seen})
    assert hello["resumed"] and hello["session"] == sid and ("grace", sid) not in h.timers
    replay = [m for m, _ in h.inbox[b][1:]]
    assert hello["replayed"] == len(replay) > 0 and hello["lost"] == 0
    assert [m["seq"] for m in replay] == list(range(seen + 1, seen + 1 + len(replay)))
    assert replay[-1]["type"] == "run_finished" and replay[-1]["ok"]
    # a second connection resuming the live session takes it over
    c, hello = h.open({"session": sid, "last_seq": 0})
    assert hello["resumed"] and hello["replayed"] >= 4
    assert h.closed[b] == (1000, "session resumed by another connection")
    assert h.m.sessions[sid].conn is c
    # an unknown session: a new one
    d, hello = h.open({"session": "not-a-session", "last_seq": 10})
    assert not hello["resumed"] and hello["session"] != "not-a-session"


def test_slow_client_is_closed_and_can_resume():
    h = Harness(send_queue_items=50, send_queue_bytes=2**20, event_log_items=80, grace=5.0)
    ws, hello = h.open({}, read=False)
    sid = hello["session"] if hello else None
    assert sid is None  # the client does not read: its hello is still queued
    sess = next(iter(h.m.sessions.values()))
    h.send(ws, {"type": "run", "graph": "sleep"})
    run = h.starts[0].run
    for i in range(200):  # the engine reports faster than the client reads
        h.perform(h.m.engine_event(run, Event(EventKind.NODE_PROGRESS, run.run_id, "nap",
                                              {"fraction": i / 200})))
        assert ws.live_items <= 51
        if ws in h.closed:
            break
    assert h.closed[ws][0] == P.CloseCode.SLOW_CLIENT and sess.conn is None
    assert ("grace", sess.id) in h.timers and sess.log.last_seq >= 50
    for _ in range(100):  # more events while away: the log keeps the newest 80
        h.perform(h.m.engine_event(run, Event(EventKind.NODE_PROGRESS, run.run_id, "nap",
                                              {"fraction": 0.5})))
    assert len(sess.log.entries) == 80
    c, hello = h.open({"session": sess.id, "last_seq": 1})
    assert hello["resumed"] and hello["lost"] > 0 and hello["replayed"] == 80


# ---------------------------------------------------------------------------------------------
@pytest.fixture
def canary(tmp_path):
    root = tmp_path / "graphs"
    secret = tmp_path / "secret"
    root.mkdir()
    secret.mkdir()
    (root / "ok.yaml").write_text("fabflow: 1\nname: ok\nnodes: {}\n")
    (secret / "sub.yaml").write_text("canary_7c1_key: 1\nfabflow: 1\nnodes: {}\n")
    (secret / "data.txt").write_text("canary 7c1 content\n")
    (root / "link.yaml").symlink_to(secret / "sub.yaml")
    with never_opened([secret / "sub.yaml", secret / "data.txt"]):
        yield root, secret


def test_inline_graphs_open_nothing_outside_the_roots(canary):
    root, secret = canary
    h = Harness(graphs=[str(root)])
    ws, _ = h.open({})
    sub = secret / "sub.yaml"
    rel = os.path.relpath(sub, root)
    replies = []
    for t in (str(sub), rel, "link.yaml", str(secret / "missing.yaml"),
              os.path.relpath(secret / "missing.yaml", root)):
        for text in (f"fabflow: 1\nnodes:\n  s: {{type: {json.dumps(t)}}}\n",
                     f"fabflow: 1\ninputs:\n  x: {{type: Any, default: {{node: {json.dumps(t)}"
                     "}}\nnodes: {}\n"):
            m = expect_error(h, ws, {"type": "run", "yaml": text}, "graph_invalid", "/yaml")
            assert "outside the folders" in m["message"] and "canary" not in json.dumps(m)
            replies.append(json.dumps(m).replace(json.dumps(t)[1:-1], "T"))
    # the same answer whether the refused file exists or not
    assert replies[0] == replies[6] and replies[2] == replies[8]
    # a declared input file (mesh.load's path) outside: refused when the node runs
    for p in (str(secret / "data.txt"), os.path.relpath(secret / "data.txt", root)):
        _run(h, ws, yaml=f"fabflow: 1\nnodes:\n  m: {{type: mesh.load, params: {{path: "
                         f"{json.dumps(p)}}}}}\noutputs:\n  mesh: m\n")
        h.run_next()
        fin = h.inbox[ws][-1][0]
        assert fin["type"] == "run_finished" and not fin["ok"]
        err = fin["nodes"]["m"]["error"]
        assert "outside the folders" in err and "canary" not in err, err
    assert h.m.stats["internal"] == 0


# ---------------------------------------------------------------------------------------------
# protocol 1.1 (the editor): refusals are decided before any file is touched
def _one_graph(tmp_path):
    """A folder with the graph ``one``: y = bt.add(x = 1)."""
    g = tmp_path / "g"
    g.mkdir()
    (g / "one.yaml").write_text("fabflow: 1\nname: one\ninputs:\n  x: {type: float, default: 1}"
                                "\nnodes:\n  a: {type: bt.add, in: {a: $x}}\noutputs:\n  y: a\n")
    return g


def test_editor_messages_refused_without_allow_edit(tmp_path):
    g = _one_graph(tmp_path)
    h = Harness(graphs=[str(g)], allow_edit=False, allow_inline=False)
    ws, hello = h.open({})
    assert hello["version"] == "1.1" and hello["allow_edit"] is False
    assert "edit" not in hello["capabilities"] and "graph_source" in hello["capabilities"]
    model = {"nodes": {"a": {"type": "bt.add", "params": {"b": 2}}}}
    with never_opened([g / "one.yaml"]):
        [m] = h.send(ws, {"type": "save_graph", "id": 1, "graph": "one", "model": model})
        assert m["code"] == "edit_not_allowed" and m["re"] == 1
        [m] = h.send(ws, {"type": "run", "id": 2, "graph": "one", "model": model})
        assert m["code"] == "edit_not_allowed" and m["path"] == "/model"
    assert h.starts == []
    # reading is allowed: the source, the model and the ports
    [m] = h.send(ws, {"type": "get_graph", "id": 3, "graph": "one"})
    assert m["type"] == "graph_source" and m["re"] == 3 and m["editable"] is False
    assert m["ports"]["a"] == {"inputs": {"a": "float"}, "outputs": {"out": "float"},
                               "mapped": False}
    [m] = h.send(ws, {"type": "validate_graph", "id": 4, "graph": "one", "model": model})
    assert m["type"] == "validation" and m["ok"] is False
    assert {(p["node"], p["field"]) for p in m["problems"]} == {("a", "a")}


def test_editor_run_with_model_and_node_outputs(tmp_path):
    g = _one_graph(tmp_path)
    h = Harness(graphs=[str(g)], allow_edit=True, allow_inline=False)
    ws, hello = h.open({})
    assert hello["allow_edit"] is True and "edit" in hello["capabilities"]
    model = {"fabflow": 1, "name": "one", "inputs": {"x": {"type": "float", "default": 1}},
             "nodes": {"a": {"type": "bt.add", "in": {"a": "$x"}, "params": {"b": 5.0}}},
             "outputs": {"y": "a"}}
    [acc] = h.send(ws, {"type": "run", "id": 1, "graph": "one", "model": model,
                        "outputs": ["a.out", "$x", "y"]})
    assert acc["type"] == "accepted"
    h.run_next()
    [res] = [m for m, _ in h.inbox[ws] if m["type"] == "result"]
    assert {k: v["value"] for k, v in res["outputs"].items()} == {"a.out": 6.0, "$x": 1,
                                                                  "y": 6.0}
    [m] = h.send(ws, {"type": "run", "id": 2, "graph": "one", "outputs": ["a.nope"]})
    assert m["code"] == "invalid_field" and m["path"] == "/outputs/0"


def test_editor_mapped_items_and_render_graph(tmp_path):
    g = tmp_path / "g"
    g.mkdir()
    text = ("fabflow: 1\nname: many  # mapped\ninputs:\n"
            "  xs: {type: list, default: [1.0, 2.0, 3.0]}\nnodes:\n"
            "  each: {type: bt.add, in: {a: $xs}, params: {b: 1.0}}\n"
            "outputs:\n  ys: each\n")
    (g / "many.yaml").write_text(text)
    h = Harness(graphs=[str(g)], allow_edit=False, allow_inline=False)
    ws, _ = h.open({})
    [src] = h.send(ws, {"type": "get_graph", "graph": "many"})
    assert src["ports"]["each"]["mapped"] is True
    h.send(ws, {"type": "run", "graph": "many"})
    h.run_next()
    msgs = [m for m, _ in h.inbox[ws]]
    [fin] = [m for m in msgs if m["type"] == "node_finished"]
    assert fin["items"] == 3 and fin["items_cached"] == 0
    [done] = [m for m in msgs if m["type"] == "run_finished"]
    assert done["nodes"]["each"]["items"] == 3
    # render_graph: the text a save would write, allowed without --allow-edit, nothing written
    model = src["model"]
    model["nodes"]["each"]["params"]["b"] = 2.5
    with never_opened([]):
        [r] = h.send(ws, {"type": "render_graph", "id": 9, "graph": "many", "model": model})
    assert r["type"] == "rendered" and r["re"] == 9 and r["changed"] is True
    assert r["yaml"] == text.replace("b: 1.0", "b: 2.5") and r["problems"] == []
    assert (g / "many.yaml").read_text() == text
    model["nodes"]["each"]["params"]["q"] = 1
    [r] = h.send(ws, {"type": "render_graph", "graph": "many", "model": model})
    assert [(p["node"], p["field"]) for p in r["problems"]] == [("each", "q")]
    assert "q: 1" in r["yaml"]
