"""End to end over sockets: a malformed message, oversized messages, a disconnect mid-run,
inline-YAML security with real nodes, and a 50-client load test. Every case: a structured error
(or a clean close) for the offender, and the server keeps serving everyone else. The session
logic itself (every malformed message and frame, hello phase, tokens, resume, slow clients) is
tested without sockets in test_machine.py."""

from __future__ import annotations

import asyncio
import gc
import json
import time
import weakref

import numpy as np
import psutil
import pytest
import websockets
from websockets.asyncio.client import connect as ws_connect

from fabflow.server import protocol as P
from fabflow.server.client import AsyncClient, BridgeError

from .conftest import GRAPHS, ServerThread, arun, assert_schema_clean, config, connect


async def raw(server, hello: bool = True, **kw):
    ws = await ws_connect(server.url, max_size=None, **kw)
    if hello:
        await ws.send(json.dumps({"type": "hello", "version": P.PROTOCOL_VERSION}))
        h = json.loads(await ws.recv())
        assert h["type"] == "hello"
    return ws


async def recv_json(ws, timeout=5.0) -> dict:
    payload = await asyncio.wait_for(ws.recv(), timeout)
    msg, _ = P.decode_frame(payload)
    assert P.check_server_message(msg) == [], msg
    return msg


async def expect_error(ws, payload, code, path=None) -> dict:
    await ws.send(payload)
    msg = await recv_json(ws)
    assert msg["type"] == "error", msg
    assert msg["code"] == code, msg
    if path is not None:
        assert msg.get("path") == path, msg
    return msg


async def still_serving(server, ws=None):
    """The offender's connection (if given) and a fresh client both still work."""
    if ws is not None:
        await ws.send(json.dumps({"type": "ping", "id": "alive"}))
        m = await recv_json(ws)
        assert m["type"] == "pong" and m["re"] == "alive"
    c = await connect(server)
    assert (await c.run_and_wait("trivial", inputs={"x": 1.0}, timeout=10)).outputs == {"y": 2.0}
    assert_schema_clean(c)
    await c.close()


def test_malformed_messages_get_structured_errors(server):
    """End to end over a socket (every case is in test_machine.py)."""
    async def main():
        ws = await raw(server)
        await expect_error(ws, "{not json", "bad_json")
        await expect_error(ws, '{"type": "explode", "id": 3}', "unknown_type", "/type")
        await expect_error(ws, '{"type": "run", "graph": "identity", "inputs": {"x": 3}}',
                           "invalid_field", "/inputs/x")
        await expect_error(ws, b"\x00\x01\x02", "bad_frame")
        await still_serving(server, ws)
        await ws.close()
    arun(main())
    assert server.server.stats["internal"] == 0


def test_oversized_message():
    s = ServerThread(config(max_message_size=64 * 1024))
    try:
        async def main():
            c = await connect(s)
            assert c.server_hello["max_message_size"] == 65536
            # the client refuses locally, with the same error code
            with pytest.raises(BridgeError) as ei:
                await c.run("identity", inputs={"x": np.zeros(20000)})
            assert ei.value.code == "too_large"
            # a raw client sending it anyway: closed with 1009 without the server reading it
            ws = await raw(s)
            await ws.send(b"\0" * 200000)
            with pytest.raises(websockets.ConnectionClosed):
                await asyncio.wait_for(ws.recv(), 5)
            assert ws.close_code == 1009
            # just under the limit is fine
            res = await c.run_and_wait("identity", inputs={"x": np.zeros(7000)}, timeout=10)
            assert res.ok and res.outputs["out"].shape == (7000,)
            await still_serving(s)
            await c.close()
        arun(main())
    finally:
        s.stop()


def test_disconnect_mid_run_cancels_and_releases():
    from tests.server import nodes_for_tests as T

    s = ServerThread(config(grace=0.3))
    try:
        async def main():
            c = await connect(s)
            sid = c.session_id
            events = []
            await c.run("sleep", overrides={"nap.seconds": 30, "nap.steps": 300},
                        on_event=events.append)
            while not any(e["type"] == "node_progress" for e in events):
                await asyncio.sleep(0.01)
            sess = s.run_sync(lambda: s.server.sessions[sid])
            eng = weakref.ref(sess.engine)
            del sess
            c.ws.transport.abort()
            t0 = time.monotonic()
            while time.monotonic() - t0 < 5:
                gone = s.run_sync(lambda: sid not in s.server.sessions)
                if gone and s.server.stats["runs_cancelled"] >= 1:
                    break
                await asyncio.sleep(0.05)
            assert gone, "session not released after the grace period"
            assert s.server.stats["runs_cancelled"] == 1
            assert time.monotonic() - t0 < 3  # not the 30 s of the node
            for _ in range(50):
                gc.collect()
                if eng() is None:
                    break
                await asyncio.sleep(0.05)
            assert eng() is None, "the session's engine (and its cache) is still alive"
            await still_serving(s)
        n0 = T.CALLS.get("sleep", 0)
        arun(main())
        assert T.CALLS["sleep"] == n0 + 1
    finally:
        s.stop()


def test_inline_yaml_cannot_escape_or_run_code(server, tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("top secret")
    allowed = GRAPHS / "data" / "hello.txt"

    def read_graph(path: str, node="bt.read_text") -> str:
        return f"""
fabflow: 1
name: sneaky
nodes:
  r: {{type: {node}, params: {{path: {json.dumps(path)}}}}}
outputs:
  out: r
"""

    async def main():
        c = await connect(server)
        # allowed folder: fine (named graph with an override, and inline)
        res = await c.run_and_wait("read_allowed", overrides={"read.path": str(allowed)},
                                   timeout=10)
        assert res.ok and res.outputs["text"].startswith("hello")
        res = await c.run_and_wait(yaml=read_graph(str(allowed)), timeout=10)
        assert res.ok
        # outside: refused by Context.resolve_path with the server's allowed roots
        traversal = str(GRAPHS / ".." / ".." / ".." / ".." / "etc" / "passwd")
        for path in (str(secret), "/etc/passwd", traversal, "../../../../../../etc/passwd",
                     "~/.bashrc"):
            res = await c.run_and_wait(yaml=read_graph(path), timeout=10)
            assert not res.ok and "outside the folders" in res.nodes["r"]["error"], res
            assert "top secret" not in json.dumps(res.events)
            # same for a named graph whose path param is overridden
            res = await c.run_and_wait("read_allowed", overrides={"read.path": path},
                                       timeout=10)
            assert not res.ok and "outside the folders" in res.nodes["read"]["error"]
        # mesh.load (the real node) with path traversal
        for path in ("/etc/passwd", traversal, str(tmp_path / "x.ply")):
            res = await c.run_and_wait(yaml=f"""
fabflow: 1
name: load
nodes:
  m: {{type: mesh.load, params: {{path: {json.dumps(path)}}}}}
outputs:
  mesh: m
""", timeout=10)
            assert not res.ok and "outside the folders" in res.nodes["m"]["error"], res
        # a subgraph file outside the allowed folders
        (tmp_path / "sub.yaml").write_text("fabflow: 1\nnodes: {}\n")
        with pytest.raises(BridgeError) as ei:
            await c.run(yaml=f"""
fabflow: 1
nodes:
  s: {{type: {json.dumps(str(tmp_path / 'sub.yaml'))}}}
""")
        assert ei.value.code == "graph_invalid" and "outside" in ei.value.message
        # YAML tags that would run code are refused by the safe loader
        marker = tmp_path / "pwned"
        for evil in (f'!!python/object/apply:os.system ["touch {marker}"]',
                     "!!python/name:os.system", '!!python/object/new:os.system ["true"]'):
            with pytest.raises(BridgeError) as ei:
                await c.run(yaml=f"fabflow: 1\nname: evil\nx: {evil}\nnodes: {{}}\n")
            assert ei.value.code == "graph_invalid"
            with pytest.raises(BridgeError) as ei:
                await c.run(yaml=f"fabflow: 1\nnodes:\n  a: {{type: bt.add, params: "
                                 f"{{b: {evil}}}}}\n")
            assert ei.value.code == "graph_invalid"
        assert not marker.exists()
        # resource exhaustion through YAML: aliases ("billion laughs") and deep nesting
        laughs = "fabflow: 1\nl0: &l0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
            f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]\n" for i in range(1, 10)) + \
            "nodes:\n  a: {type: bt.add, params: {b: *l9}}\n"
        with pytest.raises(BridgeError) as ei:
            await c.run(yaml=laughs)
        assert ei.value.code == "graph_invalid" and "aliases" in ei.value.message
        with pytest.raises(BridgeError) as ei:
            await c.run(yaml="fabflow: 1\nnodes: {a: {type: bt.add, params: {b: "
                             + "[" * 5000 + "]" * 5000 + "}}}\n")
        assert ei.value.code == "graph_invalid"
        assert server.server.stats["internal"] == 0
        assert_schema_clean(c)
        await c.close()
    arun(main())


def test_load_50_clients():
    s = ServerThread(config(max_concurrent_runs=8))
    proc = psutil.Process()
    try:
        async def client(i: int, rounds: int) -> int:
            c = await connect(s)
            ok = 0
            for r in range(rounds):
                x = float(i * 1000 + r)
                res = await c.run_and_wait("trivial", inputs={"x": x}, timeout=30)
                assert res.ok and res.outputs == {"y": x + 1.0}, (i, r, res)
                ok += 1
            assert_schema_clean(c)
            await c.close()
            return ok

        async def wave(rounds: int) -> int:
            return sum(await asyncio.gather(*(client(i, rounds) for i in range(50))))

        async def main():
            assert await wave(2) == 100  # warm up
            await asyncio.sleep(0.7)
            gc.collect()
            rss0 = proc.memory_info().rss
            t0 = time.perf_counter()
            n = 0
            for _ in range(3):
                n += await wave(4)
            dt = time.perf_counter() - t0
            assert n == 600
            # sessions end after the grace period; memory back where it was
            for _ in range(40):
                if s.run_sync(lambda: len(s.server.sessions)) == 0:
                    break
                await asyncio.sleep(0.1)
            assert s.run_sync(lambda: len(s.server.sessions)) == 0
            gc.collect()
            rss1 = proc.memory_info().rss
            print(f"\n50 clients: {n / dt:.0f} runs/s; RSS {rss0 / 2**20:.0f} -> "
                  f"{rss1 / 2**20:.0f} MiB")
            assert rss1 - rss0 < 40 * 2**20
            assert s.server.stats["internal"] == 0
        arun(main(), timeout=120)
    finally:
        s.stop()


def test_refused_hello_gets_its_error_then_the_close():
    """The adapter sends the machine's last reply before it closes the socket."""
    s = ServerThread(config(token="s3cret-token", hello_timeout=0.5))
    try:
        async def main():
            for hello, code, close in (
                    ({"version": "1.0", "token": "nope"}, "unauthorized",
                     P.CloseCode.UNAUTHORIZED),
                    ({"version": "2.0"}, "version_mismatch", P.CloseCode.VERSION_MISMATCH)):
                ws = await raw(s, hello=False)
                await ws.send(json.dumps({"type": "hello", **hello}))
                assert (await recv_json(ws))["code"] == code
                with pytest.raises(websockets.ConnectionClosed):
                    await ws.recv()
                assert ws.close_code == close
            ws = await raw(s, hello=False)  # silence: closed after the hello timeout
            with pytest.raises(websockets.ConnectionClosed):
                await asyncio.wait_for(ws.recv(), 5)
            assert ws.close_code == P.CloseCode.HELLO_TIMEOUT
            with pytest.raises(BridgeError) as ei:
                await AsyncClient.connect(s.url, "wrong")
            assert ei.value.code == "unauthorized"
        arun(main())
    finally:
        s.stop()
