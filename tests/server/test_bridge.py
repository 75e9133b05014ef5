"""The bridge end to end: hello, listings, runs with binary meshes, events, incremental
re-runs, failures, cancellation, resume after reconnect."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from fabflow.nodes.types import Mesh
from fabflow.server import protocol as P
from fabflow.server.client import BridgeError, Client

from .conftest import arun, assert_schema_clean, connect, grace


def grid_mesh(n: int = 10) -> Mesh:
    xs, ys = np.meshgrid(np.arange(n + 1, dtype=float), np.arange(n + 1, dtype=float))
    v = np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)]
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    return Mesh(v, f)


def test_hello_listings_ping(server):
    async def main():
        c = await connect(server)
        h = c.server_hello
        assert h["version"] == P.PROTOCOL_VERSION and h["session"] and not h["resumed"]
        assert "binary_frames" in h["capabilities"] and "inline_yaml" in h["capabilities"]
        graphs = {g["name"]: g for g in await c.list_graphs()}
        assert {"identity", "pipeline", "sleep", "broken/invalid"} <= set(graphs)
        assert graphs["pipeline"]["title"] == "pipeline"
        assert "error" in graphs["broken/invalid"]
        d = await c.describe_graph("pipeline")
        assert [i["name"] for i in d["inputs"]] == ["mesh"]
        assert {(p["node"], p["name"]) for p in d["params"]} >= {("scaled", "k"), ("plus", "b")}
        k = next(p for p in d["params"] if p["name"] == "k")
        assert k["default"] == 2.0 and k["range"] == [-1000, 1000]
        assert {o["name"] for o in d["outputs"]} == {"scaled", "total"}
        # declared name works too
        assert (await c.describe_graph("mesh-identity"))["name"] == "mesh-identity"
        nodes = {n["name"]: n for n in await c.list_nodes()}
        assert "bt.sleep" in nodes and nodes["bt.sleep"]["params"][0]["name"] == "seconds"
        from tests.server.conftest import make_registry
        assert await c.list_nodes() == make_registry().catalogue()
        assert await c.ping() < 1.0
        reply = await c.request({"type": "ping", "data": {"echo": [1, 2]}})
        assert reply["data"] == {"echo": [1, 2]} and reply["re"] == reply["re"]
        with pytest.raises(BridgeError) as ei:
            await c.describe_graph("nope")
        assert ei.value.code == "unknown_graph" and ei.value.path == "/graph"
        with pytest.raises(BridgeError) as ei:
            await c.describe_graph("broken/invalid")
        assert ei.value.code == "graph_invalid"
        probs = ei.value.details["problems"]
        assert len(probs) >= 2 and all(p["line"] >= 1 for p in probs)
        assert any("bt.nosuchnode" in p["message"] for p in probs)
        assert_schema_clean(c)
        await c.close()
    arun(main())


def test_mesh_round_trip_binary_and_json(server):
    async def main():
        c = await connect(server)
        m = grid_mesh(20)
        for enc in ("binary", "json"):
            events = []
            h = await c.run("mesh_identity", inputs={"mesh": m}, array_encoding=enc,
                            on_event=events.append)
            res = await h.result(30)
            assert res.ok, res
            out = res.outputs["mesh"]
            assert isinstance(out, Mesh)
            np.testing.assert_array_equal(out.vertices, m.vertices)
            np.testing.assert_array_equal(out.faces, m.faces)
            assert out.faces.dtype == np.int64
            types = [e["type"] for e in events]
            assert types[0] == "accepted" and types[-1] == "run_finished"
            assert types.index("result") < types.index("run_finished")
            assert "node_started" in types and "node_finished" in types
            seqs = [e["seq"] for e in events]
            assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        assert_schema_clean(c)
        await c.close()
    arun(main())


def test_incremental_reruns_and_early_cutoff(server):
    async def main():
        c = await connect(server)
        m = grid_mesh(8)
        r1 = await c.run_and_wait("pipeline", inputs={"mesh": m}, timeout=30)
        assert r1.ok and sorted(r1.computed) == ["faces", "plus", "scaled"]
        assert r1.outputs["total"] == 2 * 64 + 1.0
        np.testing.assert_allclose(r1.outputs["scaled"].vertices, 2 * m.vertices)
        # same inputs again: all cached
        r2 = await c.run_and_wait("pipeline", inputs={"mesh": m}, timeout=30)
        assert r2.computed == [] and sorted(r2.cached) == ["faces", "plus", "scaled"]
        # one slider moves downstream: only that node recomputes
        r3 = await c.run_and_wait("pipeline", inputs={"mesh": m}, overrides={"plus.b": 5},
                                  timeout=30)
        assert r3.computed == ["plus"] and r3.outputs["total"] == 128 + 5.0
        # upstream param: scaled and faces recompute, face count unchanged -> plus cached
        r4 = await c.run_and_wait("pipeline", inputs={"mesh": m},
                                  overrides={"scaled.k": 3.0, "plus.b": 5}, timeout=30)
        assert sorted(r4.computed) == ["faces", "scaled"] and r4.cached == ["plus"]
        assert r4.counts == {"computed": 2, "cached": 1}
        # a second connection has its own session cache
        c2 = await connect(server)
        r5 = await c2.run_and_wait("pipeline", inputs={"mesh": m}, timeout=30)
        assert sorted(r5.computed) == ["faces", "plus", "scaled"]
        assert_schema_clean(c)
        assert_schema_clean(c2)
        await c.close()
        await c2.close()
    arun(main())


def test_failures_are_isolated_and_reported(server):
    async def main():
        c = await connect(server)
        events = []
        res = await c.run_and_wait("failing", on_event=events.append, timeout=30)
        assert not res.ok and not res.cancelled
        assert res.outputs == {"good": 3.0} and res.missing == ["after"]
        assert res.nodes["bad"]["state"] == "failed"
        assert "deliberately broken" in res.nodes["bad"]["error"]
        assert res.nodes["after"]["state"] == "skipped"
        failed = [e for e in events if e["type"] == "node_failed"]
        assert failed and failed[0]["node"] == "bad"
        assert any(e["type"] == "node_skipped" and e["node"] == "after" for e in events)
        res = await c.run_and_wait("crash", timeout=30)
        assert not res.ok and "ZeroDivisionError" in res.nodes["boom"]["error"]
        # the connection still works
        assert (await c.run_and_wait("identity", inputs={"x": 5}, timeout=30)).outputs == \
            {"out": 5}
        assert_schema_clean(c)
        await c.close()
    arun(main())


def test_run_errors(server):
    async def main():
        c = await connect(server)

        async def err(**kw):
            with pytest.raises(BridgeError) as ei:
                await c.run(**kw)
            return ei.value

        e = await err(graph="nope")
        assert e.code == "unknown_graph" and e.path == "/graph"
        e = await err(graph="broken/invalid")
        assert e.code == "graph_invalid" and len(e.details["problems"]) >= 2
        e = await err(graph="identity", inputs={"y": 1})
        assert e.code == "bad_input" and e.path == "/inputs/y"
        e = await err(graph="mesh_identity", inputs={"mesh": 3})
        assert e.code == "bad_input" and "Mesh" in e.message
        e = await err(graph="identity", outputs=["nope"])
        assert e.code == "invalid_field" and e.path == "/outputs/0"
        await c.run_and_wait("identity", run_id="same", timeout=30)
        e = await err(graph="identity", run_id="same")
        assert e.code == "duplicate_run_id"
        # bad override: accepted, then graph_invalid and a failed run_finished
        h = await c.run("pipeline", inputs={"mesh": grid_mesh(2)}, overrides={"scaled.kk": 1})
        res = await h.result(30)
        assert not res.ok and "scaled.kk" in res.error
        errs = [e for e in h.events if e["type"] == "error"]
        assert errs and errs[0]["code"] == "graph_invalid" and errs[0]["path"].startswith(
            "/overrides")
        # param out of its range
        h = await c.run("pipeline", inputs={"mesh": grid_mesh(2)}, overrides={"scaled.k": 1e6})
        res = await h.result(30)
        assert not res.ok
        # cancel an unknown run
        with pytest.raises(BridgeError) as ei:
            await c.request({"type": "cancel", "run_id": "ghost"})
        assert ei.value.code == "unknown_run"
        assert_schema_clean(c)
        await c.close()
    arun(main())


def test_cancel_really_stops(server):
    from tests.server import nodes_for_tests as T

    async def main():
        c = await connect(server)
        events = []
        h = await c.run("sleep", on_event=events.append)
        while not any(e["type"] == "node_progress" for e in events):
            await asyncio.sleep(0.01)
        t0 = asyncio.get_running_loop().time()
        await h.cancel()
        res = await h.result(10)
        took = asyncio.get_running_loop().time() - t0
        assert res.cancelled and not res.ok and took < 1.0
        types = [e["type"] for e in events]
        assert types[-2:] == ["cancelled", "run_finished"]
        assert "result" not in types
        # the server still answers
        assert await c.ping() < 1.0
        assert_schema_clean(c)
        await c.close()
    before = T.CALLS.get("sleep", 0)
    arun(main())
    assert T.CALLS["sleep"] == before + 1


def test_pings_and_lists_answered_while_a_run_is_busy(server):
    async def main():
        c = await connect(server)
        h = await c.run("sleep", overrides={"nap.seconds": 1.5})
        for _ in range(5):
            assert await c.ping() < 0.5
            assert await c.list_graphs()
        other = await connect(server)
        assert (await other.run_and_wait("trivial", inputs={"x": 1.0}, timeout=5)).outputs == \
            {"y": 2.0}
        res = await h.result(30)
        assert res.ok
        await c.close()
        await other.close()
    arun(main())


def test_reconnect_replays_missed_events(server):
    async def main():
        c = await connect(server)
        sid = c.session_id
        h = await c.run("sleep", overrides={"nap.seconds": 0.4, "nap.steps": 8})
        await asyncio.sleep(0.05)
        seen = c.last_seq
        # drop the connection abruptly (no close handshake), as a network failure would
        c.ws.transport.abort()
        await asyncio.sleep(0.6)  # the run finishes while the client is away (grace 0.5 s ...)
        hello = await c.reconnect()  # ... is counted from the disconnect, so be quick
        assert hello["resumed"] and hello["session"] == sid
        assert hello["replayed"] > 0 and hello["lost"] == 0
        res = await h.result(10)
        assert res.ok and res.outputs == {"out": 1}
        seqs = [e["seq"] for e in h.events]
        assert seqs == sorted(set(seqs))
        assert any(e["seq"] > seen for e in h.events)
        assert_schema_clean(c)
        await c.close()
    with grace(server, 2.0):
        arun(main())


def test_resume_unknown_session_gives_a_new_one(server):
    async def main():
        from fabflow.server.client import AsyncClient

        c = await AsyncClient.connect(server.url, session="not-a-session", last_seq=10,
                                      validate=True)
        assert not c.server_hello["resumed"] and c.session_id != "not-a-session"
        assert c.last_seq == 0
        await c.close()
    arun(main())


def test_sync_client(server):
    with Client(server.url, validate=True) as c:
        assert c.ping() < 1.0
        assert any(g["name"] == "trivial" for g in c.list_graphs())
        res = c.run("trivial", inputs={"x": 41.0}).result(30)
        assert res.ok and res.outputs == {"y": 42.0}
        r = c.run("sleep", overrides={"nap.seconds": 10})
        r.cancel()
        assert r.result(10).cancelled


def test_inline_yaml_runs(server):
    text = """
fabflow: 1
name: inline-add
inputs:
  x: {type: float, default: 1.0}
nodes:
  p: {type: bt.add, in: {a: $x}, params: {b: 10}}
outputs:
  y: p
"""

    async def main():
        c = await connect(server)
        res = await c.run_and_wait(yaml=text, inputs={"x": 2.0}, timeout=30)
        assert res.ok and res.outputs == {"y": 12.0}
        await c.close()
    arun(main())


def test_resume_takes_over_a_live_connection(server):
    async def main():
        from fabflow.server.client import AsyncClient

        a = await connect(server)
        r = await a.run_and_wait("trivial", inputs={"x": 1.0}, timeout=10)
        assert r.ok
        b = await AsyncClient.connect(server.url, session=a.session_id, last_seq=0,
                                      validate=True)
        assert b.server_hello["resumed"] and b.server_hello["replayed"] >= 4
        # the session cache came along: the same run is cached on the new connection
        r2 = await b.run_and_wait("trivial", inputs={"x": 1.0}, timeout=10)
        assert r2.cached == ["plus"]
        await asyncio.sleep(0.2)
        assert a.close_code == 1000  # the old connection was closed by the server
        assert_schema_clean(b)
        await b.close()
    arun(main())


def test_top_level_cli_wiring():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "fabflow.cli", "serve", "--help"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--allow-inline" in out.stdout
    out = subprocess.run([sys.executable, "-m", "fabflow.cli", "send", "--help"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--input" in out.stdout
