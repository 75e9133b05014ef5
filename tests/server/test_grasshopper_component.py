"""The Grasshopper component's decisions (clients/grasshopper/fabflow_component.py) driven the
way Grasshopper drives the script: a fake component re-solves whenever the controller asks for
a solution (from its worker thread), with the inputs a user left on the canvas, against the
real server (tests/server/conftest.py)."""

from __future__ import annotations

import array
import ctypes
import importlib.util
import itertools
import math
import queue
import random
import socket
import struct
import sys
import threading
import time
import types
import uuid
from pathlib import Path

import numpy as np
import pytest

from fabflow.server import protocol as P

from .conftest import grace

GH = Path(__file__).resolve().parents[2] / "clients" / "grasshopper"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, GH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def fc():
    # as fabflow_gh.py does: the bridge first (fabflow_component finds it in sys.modules)
    saved = sys.modules.get("fabflow_bridge")
    sys.modules["fabflow_bridge"] = _load("fabflow_bridge")
    try:
        yield _load("fabflow_component")
    finally:
        if saved is None:
            sys.modules.pop("fabflow_bridge", None)
        else:
            sys.modules["fabflow_bridge"] = saved


class FakeComponent:
    """Grasshopper as the script sees it: the inputs stay as the user left them; every
    ``notify`` from the controller (any thread) schedules one more solution, which
    :meth:`pump` performs on the test's thread (Grasshopper's UI thread)."""

    def __init__(self, fc, **inputs):
        self.expired = threading.Event()
        self.ctrl = fc.Controller(notify=self.expired.set, progress_gap=0.05)
        self.inputs = dict(inputs)
        self.views = []

    def solve(self, **changes):
        self.inputs.update(changes)
        view = self.ctrl.solve(**self.inputs)
        self.views.append(view)
        return view

    def pump(self, until=lambda v: not v["running"], timeout=30.0):
        """Re-solve on every expiry request until ``until(view)``."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            if self.expired.wait(0.05):
                self.expired.clear()
                view = self.solve()
                if until(view):
                    return view
        raise AssertionError(f"timed out; last view {self.views[-1] if self.views else None}")

    def settle(self, n=5):
        """A few more solutions, as Grasshopper makes when anything else on the canvas moves."""
        for _ in range(n):
            view = self.solve()
        return view


def strip_mesh(fc, n=30):
    verts = [(float(i), float(i % 3), 0.0) for i in range(n)]
    faces = [(i, i + 1, i + 2) for i in range(n - 2)]
    return fc.MeshData.from_lists(verts, faces), verts, faces


def test_rising_edge(fc):
    e = fc.RisingEdge()
    assert [e.update(x) for x in [False, True, True, True, False, True, 1, 0, None]] == \
        [False, True, False, False, False, True, False, False, False]


def test_parse_params(fc):
    assert fc.parse_params(["fem.thickness=0.004", " a.b = true ", "c.d=text", "", None,
                            "no equals", 'e.f="quoted"', "g.h=[1, 2]"]) == {
        "fem.thickness": 0.004, "a.b": True, "c.d": "text", "e.f": "quoted", "g.h": [1, 2]}


def test_toggle_held_on_runs_once_and_results_stay(server, fc):
    mesh, verts, faces = strip_mesh(fc)
    gh = FakeComponent(fc, url=server.url, graph="pipeline", mesh=mesh, mesh_in="mesh",
                       params=["scaled.k=0.5"], run=True)
    view = gh.solve()  # the toggle is switched on
    assert view["running"] and view["runs_started"] == 1
    view = gh.pump()
    assert view["status"] == "ok", view
    # Grasshopper was asked for solutions from the worker thread, never more often than it
    # made them (a request waits for its solution)
    assert 1 <= gh.ctrl.notifications <= gh.ctrl.solutions
    # Grasshopper keeps re-solving (the run's own expiry, other components): the toggle is
    # still on, and nothing restarts; the result stays shown
    view = gh.settle(5)
    time.sleep(0.3)
    assert not gh.expired.is_set() or not gh.ctrl.busy()
    view = gh.solve()
    assert view["runs_started"] == 1 and not view["running"] and view["status"] == "ok"
    out = view["outputs"]
    (name, vb, fb16), = out["meshes"]
    v = array.array("d")
    v.frombytes(vb)
    np.testing.assert_allclose(np.reshape(v, (-1, 3)), 0.5 * np.array(verts))
    q = array.array("i")
    q.frombytes(fb16)
    q = np.reshape(q, (-1, 4))
    assert (q[:, :3] == np.array(faces)).all() and (q[:, 3] == q[:, 2]).all()
    assert ("total", [29.0]) in out["numbers"]
    assert "scaled: 1 mesh" in out["summary"] and "total: 29" in out["summary"]
    # switched off and on again: one more run, all from the session cache
    gh.solve(run=False)
    view = gh.solve(run=True)
    assert view["runs_started"] == 2
    view = gh.pump()
    assert view["status"] == "ok" and view["result"]["counts"] == {"cached": 3}


def test_button_press_while_running_the_same_inputs_does_not_restart(server, fc):
    gh = FakeComponent(fc, url=server.url, graph="sleep", params=["nap.seconds=0.5"])
    gh.solve(run=True)
    gh.solve(run=False)  # a Button is released
    view = gh.solve(run=True)  # and pressed again while the run goes
    assert view["runs_started"] == 1
    view = gh.solve(run=False, params=["nap.seconds=0.3"])
    view = gh.solve(run=True)  # pressed with other inputs: the running one is replaced
    assert view["runs_started"] == 2
    view = gh.pump()
    assert view["status"] == "ok" and view["result"]["run_id"].endswith("-2")
    assert any(line.startswith("superseded") for line in view["log"])


def test_auto_reruns_on_change_with_the_cache(server, fc):
    mesh, verts, faces = strip_mesh(fc)
    gh = FakeComponent(fc, url=server.url, graph="pipeline", mesh=lambda: mesh,
                       params=["scaled.k=0.5"], run=False, auto=True)
    gh.solve()
    view = gh.pump()
    assert view["status"] == "ok" and view["result"]["counts"] == {"computed": 3}
    view = gh.settle(4)  # nothing changed: no rerun
    assert view["runs_started"] == 1
    # a slider downstream moves: only `plus` recomputes, the mesh nodes come from the cache
    view = gh.solve(params=["scaled.k=0.5", "plus.b=3"])
    assert view["running"] and view["runs_started"] == 2
    view = gh.pump()
    assert view["result"]["counts"] == {"cached": 2, "computed": 1}
    assert ("total", [31.0]) in view["outputs"]["numbers"]
    # the same values in another object (a fresh MeshData of equal bytes): no rerun
    same = fc.MeshData.from_lists(verts, faces)
    view = gh.solve(mesh=same, params=["plus.b=3", "scaled.k=0.5"])
    assert view["runs_started"] == 2 and not view["running"]
    # the mesh moves: everything downstream of it reruns (the face count is unchanged, so the
    # engine's early cutoff keeps `plus`)
    moved = fc.MeshData.from_lists([(x, y, 1.0) for x, y, _ in verts], faces)
    view = gh.solve(mesh=moved)
    assert view["runs_started"] == 3
    assert view["stale"] and ("total", [31.0]) in view["outputs"]["numbers"]  # still shown
    view = gh.pump()
    assert not view["stale"]
    assert view["result"]["counts"] == {"computed": 2, "cached": 1}
    # auto off, params change: nothing runs
    view = gh.solve(auto=False, params=["plus.b=4"])
    assert view["runs_started"] == 3 and not view["running"]


def test_auto_change_while_running_cancels_and_restarts(server, fc):
    gh = FakeComponent(fc, url=server.url, graph="sleep", params=["nap.seconds=20"],
                       auto=True)
    t0 = time.time()
    gh.solve()
    gh.pump(until=lambda v: v["progress"].startswith("nap"))  # the slow run is going
    view = gh.solve(params=["nap.seconds=0.2"])
    assert view["running"] and view["runs_started"] == 2
    view = gh.pump()
    assert view["status"] == "ok" and time.time() - t0 < 10
    assert view["result"]["run_id"].endswith("-2")
    log = "\n".join(view["log"])
    assert "superseded" in log and "cancelled" in log
    # cancel (a Button) during a run: it stops, and auto does not restart the same inputs
    gh.solve(params=["nap.seconds=20"])
    gh.pump(until=lambda v: v["progress"].startswith("nap"))
    gh.solve(cancel=True)
    view = gh.pump()
    assert view["status"] == "cancelled"
    view = gh.settle(3)
    assert view["runs_started"] == 3 and not view["running"]


def _drop(client):
    """A network failure: the socket dies under the client (no close handshake)."""
    client._ws.socket.shutdown(socket.SHUT_RDWR)


def test_dropped_connection_mid_run_resumes_the_session(server, fc):
    with grace(server, 5.0):
        gh = FakeComponent(fc, url=server.url, graph="sleep",
                           params=["nap.seconds=1.0", "nap.steps=20"], run=True)
        gh.solve()
        gh.pump(until=lambda v: v["progress"].startswith("nap "))
        client = gh.ctrl._client
        session, seen = client.session, client.last_seq
        _drop(client)
        view = gh.pump()
        assert view["status"] == "ok", view
        assert view["result"]["reconnects"] == 1 and client.resumed == 1
        assert gh.ctrl._client is client and client.session == session
        assert client.last_seq > seen
        assert any("session resumed" in line for line in view["log"])
        assert view["outputs"]["numbers"] == [("out", [1.0])]
        # the resumed session keeps its cache: the same run again is all cached
        gh.solve(run=False)
        gh.solve(run=True)
        view = gh.pump()
        assert view["result"]["counts"] == {"cached": 1}


def test_bridge_client_resume_replays_without_duplicates(server, fc):
    fb = sys.modules["fabflow_bridge"]
    with grace(server, 5.0):
        with fb.BridgeClient(server.url) as c:
            events = []
            threading.Timer(0.25, _drop, args=(c,)).start()
            res = c.run("sleep", overrides={"nap.seconds": 0.8, "nap.steps": 16},
                        on_event=events.append)
            assert res["ok"] and res["outputs"] == {"out": 1} and res["reconnects"] == 1
            seqs = [e["seq"] for e in events if "seq" in e]
            assert seqs == sorted(set(seqs)), seqs  # nothing twice, nothing out of order
            assert seqs == list(range(seqs[0], seqs[-1] + 1))  # and nothing missing
            note, = [e for e in events if e["type"] == "reconnected"]
            assert note["resumed"] and note["lost"] == 0
            for e in events:
                if e["type"] not in ("result", "reconnected"):
                    assert P.check_server_message(e) == [], e


def test_a_silent_connection_counts_as_dropped(server, fc):
    # the server stops answering (its event loop is blocked for 1.2 s, as if the network had
    # gone without a FIN): two heartbeats without an answer, the client reconnects and resumes
    fb = sys.modules["fabflow_bridge"]
    with grace(server, 5.0):
        with fb.BridgeClient(server.url, heartbeat=0.2) as c:
            threading.Timer(0.15, server.loop.call_soon_threadsafe,
                            args=(time.sleep, 1.2)).start()
            t0 = time.time()
            res = c.run("sleep", overrides={"nap.seconds": 0.5, "nap.steps": 5})
            assert res["ok"] and res["outputs"] == {"out": 1}, res
            assert res["reconnects"] >= 1 and c.resumed >= 1 and time.time() - t0 < 10


def test_expired_session_sends_the_run_again(server, fc):
    fb = sys.modules["fabflow_bridge"]
    with fb.BridgeClient(server.url) as c:
        old = c.session
        c.session = "expired-session"  # what the server says after its grace period
        threading.Timer(0.2, _drop, args=(c,)).start()
        res = c.run("sleep", overrides={"nap.seconds": 0.6, "nap.steps": 6})
        assert res["ok"] and res["outputs"] == {"out": 1}
        assert c.session not in (old, "expired-session") and c.resumed == 0
        note, = [e for e in res["events"] if e["type"] == "reconnected"]
        assert not note["resumed"]


def test_cancel_while_disconnected_reaches_the_server(server, fc):
    fb = sys.modules["fabflow_bridge"]
    with grace(server, 5.0):
        with fb.BridgeClient(server.url) as c:
            def drop_then_cancel():
                _drop(c)
                c.cancel("gh-cancel-drop")  # the socket is dead: sent after the resume
            threading.Timer(0.3, drop_then_cancel).start()
            t0 = time.time()
            res = c.run("sleep", run_id="gh-cancel-drop", overrides={"nap.seconds": 20})
            assert res["cancelled"] and time.time() - t0 < 8


def test_unknown_graph_and_unreachable_server_show_errors(server, fc):
    gh = FakeComponent(fc, url=server.url, graph="no_such_graph", run=True)
    gh.solve()
    view = gh.pump()
    assert view["status"].startswith("error") and "unknown_graph" in view["status"]
    assert gh.ctrl._client is not None  # an answer of the server: the connection stays
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    dead = FakeComponent(fc, url=f"ws://127.0.0.1:{port}", graph="pipeline", run=True)
    dead.solve()
    view = dead.pump()
    assert view["status"].startswith("error") and dead.ctrl._client is None


def test_expiry_is_coalesced_while_a_solution_is_pending(fc):
    calls = []
    ctrl = fc.Controller(notify=lambda: calls.append(time.time()), progress_gap=0.05)
    for _ in range(50):
        ctrl._request_expire()
    assert len(calls) == 1  # Grasshopper has not solved yet: one request is enough
    ctrl.solve()  # the solution happens (no graph: nothing runs)
    time.sleep(0.06)
    ctrl._request_expire()
    assert len(calls) == 2
    ctrl.solve()
    ctrl._request_expire()  # too soon after the last one: a trailing call follows
    assert len(calls) == 2
    time.sleep(0.2)
    assert len(calls) == 3


# ---------------------------------------------------------------------------------------------
# weld
def brute_weld(points, faces, tol):
    kept, remap = [], []
    for p in points:
        for k, q in enumerate(kept):
            if math.dist(p, q) <= tol:
                remap.append(k)
                break
        else:
            remap.append(len(kept))
            kept.append(p)
    out = []
    for f in faces:
        g = [remap[i] for i in f]
        if len(set(g)) == 3:
            out.append(tuple(g))
    return kept, out


def test_weld_by_position_equals_brute_force(fc):
    rng = random.Random(7)
    tol = 1e-4
    centres = [(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)) for _ in range(120)]
    # clusters: copies within tol / 2 of their centre (seams), some near tol, some far
    pts = []
    for c in centres:
        for _ in range(rng.randint(1, 4)):
            r = rng.choice([0.0, 0.3 * tol, 0.49 * tol, 0.99 * tol / 2, 3 * tol])
            d = [rng.gauss(0, 1) for _ in range(3)]
            n = math.sqrt(sum(x * x for x in d))
            pts.append(tuple(c[i] + r * d[i] / n for i in range(3)))
    # pairs straddling cell boundaries of the 2 * tol grid
    for k in range(40):
        x = (k - 20) * 2 * tol
        pts += [(x - 0.4 * tol, 0.5, 0.5), (x + 0.4 * tol, 0.5, 0.5)]
    rng.shuffle(pts)
    faces = [tuple(rng.sample(range(len(pts)), 3)) for _ in range(400)]
    flat = array.array("d", itertools.chain.from_iterable(pts))
    v, f, info = fc.weld_by_position(flat, array.array("q", itertools.chain(*faces)), tol)
    kept, out = brute_weld(pts, faces, tol)
    assert info["vertices_after"] == len(kept) < len(pts)
    assert info["merged"] == len(pts) - len(kept) and info["faces_dropped"] == 400 - len(out)
    np.testing.assert_array_equal(np.reshape(v, (-1, 3)), np.array(kept))
    assert [tuple(f[i:i + 3]) for i in range(0, len(f), 3)] == out


def test_weld_joins_a_seam_and_leaves_the_rest(fc):
    # two triangles of a square meshed separately: the diagonal's two vertices come twice,
    # one copy 1e-7 off (a seam that does not meet exactly)
    verts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (1, 1, 1e-7), (0, 1, 0), (0, 0, 0)]
    faces = [(0, 1, 2), (3, 4, 5)]
    m = fc.MeshData.from_lists(verts, faces)
    v, f, info = fc.weld_by_position(m.vertices, m.faces, 1e-6)
    assert info == {"vertices_before": 6, "vertices_after": 4, "merged": 2, "faces_dropped": 0}
    assert list(f) == [0, 1, 2, 2, 3, 0]
    v, f, info = fc.weld_by_position(m.vertices, m.faces, 1e-8)  # the lifted copy stays
    assert info["vertices_after"] == 5 and list(f) == [0, 1, 2, 3, 4, 0]
    v, f, info = fc.weld_by_position(m.vertices, m.faces, 0.0)  # off
    assert info["merged"] == 0 and list(f) == [0, 1, 2, 3, 4, 5]
    # a sliver collapses: dropped; a NaN vertex is never merged (the server reports it)
    v, f, info = fc.weld_by_position(array.array("d", [0, 0, 0, 1e-9, 0, 0, 1, 0, 0,
                                                       math.nan, 0, 0, math.nan, 0, 0]),
                                     array.array("q", [0, 1, 2, 2, 3, 4]), 1e-6)
    assert info["faces_dropped"] == 1 and info["vertices_after"] == 4 and list(f) == [1, 2, 3]


def test_welded_mesh_reaches_the_server_connected(server, fc):
    # a 2 x 2 grid of quads, each quad its own patch (4 vertices each): 16 vertices, 9 apart
    verts, faces = [], []
    for i, j in itertools.product(range(2), range(2)):
        b = len(verts)
        verts += [(i, j, 0.0), (i + 1, j, 0.0), (i + 1, j + 1, 0.0), (i, j + 1, 0.0)]
        faces += [(b, b + 1, b + 2), (b, b + 2, b + 3)]
    gh = FakeComponent(fc, url=server.url, graph="mesh_identity", run=True,
                       mesh=fc.MeshData.from_lists(verts, faces), weld_tolerance=1e-6)
    gh.solve()
    view = gh.pump()
    assert view["status"] == "ok" and view["weld"]["vertices_after"] == 9
    (_, vb, fb16), = view["outputs"]["meshes"]
    assert len(vb) == 9 * 24 and len(fb16) == 8 * 16
    assert any(line.startswith("welded 7 vertices (16 -> 9)") for line in view["log"])


# ---------------------------------------------------------------------------------------------
# bulk arrays in and out
def test_bulk_arrays_keep_double_precision(server, fc):
    fb = sys.modules["fabflow_bridge"]
    verts = [(0.1 + 1e-12, 1234.5678901234, -7e-9), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
             (1.0, 1.0, 1e-13)]
    flat = array.array("d", itertools.chain.from_iterable(verts))
    faces32 = array.array("i", [0, 1, 2, 1, 3, 2])  # Mesh.Faces.ToIntArray(True)
    # bytes in machine order, as a pinned Point3d[] / int[] copied in one block
    m = fc.MeshData(flat.tobytes(), faces32.tobytes())
    assert m.faces.typecode == "i" and m.n_vertices == 4 and m.n_faces == 2
    b = fb.pack_mesh(verts, [(0, 1, 2), (1, 3, 2)])
    # int64 indices: the same wire value and buffers as the list route
    assert fb.pack_mesh_arrays(m.vertices, array.array("q", m.faces)) == b
    # int32 indices go out as they are ("<i4"); the server's Mesh is the same
    a = fb.pack_mesh_arrays(m.vertices, m.faces, face_typecode="i")
    assert a[1][1]["dtype"] == "<i4" and a[1][1]["data"] == faces32.tobytes()
    got = []
    for value in (a, b):
        msg, bufs = fb.run_message("mesh_identity", {"mesh": value})
        parsed = P.parse_message(fb.encode_message(msg, bufs))
        got.append(P.unpack_values(parsed.data["inputs"], parsed.arrays, path="/inputs")["mesh"])
    assert got[0].faces.dtype == np.int64
    np.testing.assert_array_equal(got[0].faces, got[1].faces)
    np.testing.assert_array_equal(got[0].vertices, got[1].vertices)
    with pytest.raises(ValueError, match="negative"):
        fb.pack_mesh_arrays(flat, array.array("i", [0, 1, -1]))
    with pytest.raises(ValueError, match="3n doubles"):
        fb.pack_mesh_arrays(flat[:-1], faces32)
    gh = FakeComponent(fc, url=server.url, graph="mesh_identity", run=True, mesh=m)
    gh.solve()
    view = gh.pump()
    (_, vb, fb16), = view["outputs"]["meshes"]
    got = array.array("d")
    got.frombytes(vb)
    assert list(got) == list(flat)  # bit for bit: float64 all the way
    q = array.array("i")
    q.frombytes(fb16)
    assert list(q) == [0, 1, 2, 2, 1, 3, 2, 2]
    # an index beyond the vertices: the server's message on the component
    bad = fc.MeshData(flat.tobytes(), array.array("i", [0, 1, 9]).tobytes())
    view = gh.solve(mesh=bad, run=False)
    view = gh.solve(run=True)
    view = gh.pump()
    assert view["status"].startswith("failed") and "outside 0..3" in "\n".join(view["log"])


def test_outputs_of_polylines_frames_patches_fields(fc):
    fb = sys.modules["fabflow_bridge"]
    from fabflow.nodes.frame.types import Frame
    from fabflow.nodes.types import Mesh, Patch, Polylines, ScalarField

    mesh = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]))
    frame = Frame.from_chains(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0.0]]),
                              [np.array([0, 1, 2])], straight=np.array([[1, 3]]))
    out, arrays = P.pack_values({
        "lines": Polylines([np.zeros((2, 3)), np.ones((3, 3))], [False, True]),
        "frame": frame,
        "patches": [Patch(mesh, np.array([0]), np.array([0, 1, 2])),
                    Patch(mesh, np.array([0]), np.array([0, 1, 2]), index=1)],
        "field": ScalarField(np.array([1.0, 2.0, 3.0]), "vertex", mesh),
        "name": "text"})
    msg, arr = fb.decode_message(P.encode_message({"type": "result", "outputs": out}, arrays))
    got = fc.grasshopper_outputs({k: fb.unpack_value(v, arr) for k, v in msg["outputs"].items()})
    assert [n for n, _, _ in got["meshes"]] == ["patches", "patches"]
    curves = [(n, len(p) // 24, c) for n, p, c in got["curves"]]
    assert curves == [("frame", 3, False), ("frame", 2, False), ("lines", 2, False),
                      ("lines", 3, True)]
    seg = array.array("d")
    seg.frombytes(got["curves"][1][1])
    assert list(seg) == [1, 0, 0, 1, 1, 0]  # the straight bar from node 1 to node 3
    assert got["numbers"] == [("field", [1.0, 2.0, 3.0])]
    assert got["summary"] == ["field: 1 2 3", "frame: 2 bar lines", "lines: 2 polylines",
                              "name: 'text'", "patches: 2 meshes"]


# ---------------------------------------------------------------------------------------------
# the Rhino script itself, on stand-ins for the RhinoCommon / .NET members it uses
#
# Rhino is not available here. These stand-ins behave like the members fabflow_gh.py calls, as
# RhinoCommon documents them: .NET arrays are blocks of memory (Point3d 24 bytes, MeshFace 16,
# int 4) that GCHandle pins and ctypes copies, a mesh without UseDoublePrecisionVertices keeps
# single-precision vertices, ToIntArray(True) splits quads, Weld(pi) merges coincident vertices,
# ExpireSolution must happen on the UI thread. So the script's glue (bulk copies, units, the
# UI-thread hop, the outputs) runs for real; what Rhino itself does is not tested.


class _NetType:
    def __init__(self, name, size):
        self.name, self.itemsize = name, size


class _NetArray:
    def __init__(self, net_type, n):
        self.type, self.Length = net_type, n
        self.buf = ctypes.create_string_buffer(max(1, net_type.itemsize * n))
        self.pinned = 0
        _NET_ARRAYS.append(self)

    def raw(self):
        return self.buf.raw[:self.type.itemsize * self.Length]


class _Handle:
    def __init__(self, arr):
        self.arr = arr
        arr.pinned += 1

    def AddrOfPinnedObject(self):  # noqa: N802 - .NET names
        return types.SimpleNamespace(ToInt64=lambda: ctypes.addressof(self.arr.buf))

    def Free(self):  # noqa: N802
        self.arr.pinned -= 1


_NET_ARRAYS = []
POINT3D, MESHFACE, INT32 = _NetType("Point3d", 24), _NetType("MeshFace", 16), _NetType("int", 4)


def _net_array_of(net_type, fmt, values):
    a = _NetArray(net_type, len(values) * struct.calcsize(fmt) // net_type.itemsize)
    ctypes.memmove(a.buf, struct.pack(f"<{len(values)}{fmt}", *values),
                   len(values) * struct.calcsize(fmt))
    return a


class _Vertices:
    def __init__(self):
        self.points, self.UseDoublePrecisionVertices = [], False

    def _store(self, p):
        if self.UseDoublePrecisionVertices:
            return tuple(p)
        return struct.unpack("<3f", struct.pack("<3f", *p))  # Point3f: what Rhino keeps

    def AddVertices(self, arr):  # noqa: N802
        assert arr.type is POINT3D
        flat = struct.unpack(f"<{3 * arr.Length}d", arr.raw())
        self.points += [self._store(flat[i:i + 3]) for i in range(0, len(flat), 3)]

    def ToPoint3dArray(self):  # noqa: N802
        return _net_array_of(POINT3D, "d", [c for p in self.points for c in p])


class _Faces:
    def __init__(self):
        self.faces = []  # (a, b, c, d), d == c for triangles

    def AddFaces(self, arr):  # noqa: N802
        assert arr.type is MESHFACE
        q = struct.unpack(f"<{4 * arr.Length}i", arr.raw())
        self.faces += [q[i:i + 4] for i in range(0, len(q), 4)]

    def ToIntArray(self, as_triangles):  # noqa: N802
        assert as_triangles
        out = []
        for a, b, c, d in self.faces:
            out += [a, b, c] if c == d else [a, b, c, a, c, d]
        return _net_array_of(INT32, "i", out)


class FakeRhinoMesh:
    def __init__(self, points=(), faces=(), double=False):  # rg.Mesh(): single precision
        self.Vertices, self.Faces = _Vertices(), _Faces()
        self.Vertices.UseDoublePrecisionVertices = double
        self.Vertices.points = [self.Vertices._store(p) for p in points]
        self.Faces.faces = [tuple(f) + ((f[2],) if len(f) == 3 else ()) for f in faces]
        self.Normals = types.SimpleNamespace(ComputeNormals=lambda: True)
        self.welded = False

    def DuplicateMesh(self):  # noqa: N802
        m = FakeRhinoMesh()
        m.Vertices.UseDoublePrecisionVertices = self.Vertices.UseDoublePrecisionVertices
        m.Vertices.points = list(self.Vertices.points)
        m.Faces.faces = list(self.Faces.faces)
        return m

    def Transform(self, xf):  # noqa: N802
        self.Vertices.points = [self.Vertices._store([c * xf.s for c in p])
                                for p in self.Vertices.points]

    def Weld(self, angle):  # noqa: N802
        assert angle >= math.pi - 1e-12  # every coincident vertex merged
        first, remap, pts = {}, [], []
        for p in self.Vertices.points:
            if p not in first:
                first[p] = len(pts)
                pts.append(p)
            remap.append(first[p])
        self.Vertices.points = pts
        self.Faces.faces = [tuple(remap[i] for i in f) for f in self.Faces.faces]
        self.welded = True

    def Compact(self):  # noqa: N802
        return True


class FakePolylineCurve:
    def __init__(self, arr):
        assert arr.type is POINT3D
        flat = struct.unpack(f"<{3 * arr.Length}d", arr.raw())
        self.points = [flat[i:i + 3] for i in range(0, len(flat), 3)]

    def Transform(self, xf):  # noqa: N802
        self.points = [tuple(c * xf.s for c in p) for p in self.points]


class FakeTree:
    def __init__(self):
        self.branches = {}

    def __class_getitem__(cls, item):
        return cls

    def AddRange(self, items, path):  # noqa: N802
        self.branches.setdefault(path, []).extend(items)


class _Event:
    """A .NET event as pythonnet shows it: ``+=`` subscribes."""

    def __init__(self):
        self.handlers = []

    def __iadd__(self, handler):
        self.handlers.append(handler)
        return self

    def fire(self, sender, args):
        for h in list(self.handlers):
            h(sender, args)


class FakeGrasshopper:
    """Grasshopper + Rhino as the script sees them, and the canvas the test plays on."""

    UNITS = {"Meters": 1.0, "Millimeters": 0.001}

    def __init__(self, monkeypatch, units="Meters"):
        self.ui = queue.Queue()
        self.main = threading.current_thread()
        self.expired = 0
        self.sticky = {}
        self.units = units
        comp = types.SimpleNamespace(InstanceGuid=uuid.uuid4(), Message="")
        doc = types.SimpleNamespace(SolutionState="Idle",
                                    ScheduleSolution=lambda ms, cb: cb(doc),
                                    ObjectsDeleted=_Event())
        self.doc = doc

        def expire(recompute):
            assert threading.current_thread() is self.main, "ExpireSolution off the UI thread"
            self.expired += 1
        comp.ExpireSolution = expire
        comp.OnPingDocument = lambda: doc
        self.component = comp
        m = {name: types.ModuleType(name) for name in [
            "Grasshopper", "Grasshopper.Kernel", "Grasshopper.Kernel.Data", "Rhino",
            "Rhino.Geometry", "scriptcontext", "System", "System.Runtime",
            "System.Runtime.InteropServices", "clr"]}
        m["Grasshopper"].Kernel = m["Grasshopper.Kernel"]
        m["Grasshopper"].DataTree = FakeTree
        m["Grasshopper.Kernel"].GH_ProcessStep = types.SimpleNamespace(Process="Process")
        m["Grasshopper.Kernel"].Data = m["Grasshopper.Kernel.Data"]
        m["Grasshopper.Kernel.Data"].GH_Path = lambda i: f"{{{i}}}"
        rg = m["Rhino.Geometry"]
        rg.Point3d = types.SimpleNamespace(_net=POINT3D, Origin=(0.0, 0.0, 0.0))
        rg.MeshFace = types.SimpleNamespace(_net=MESHFACE)
        rg.Mesh = FakeRhinoMesh
        rg.PolylineCurve = FakePolylineCurve
        rg.Transform = types.SimpleNamespace(
            Scale=lambda origin, s: types.SimpleNamespace(s=s))
        rh = m["Rhino"]
        rh.Geometry = rg
        rh.RhinoDoc = types.SimpleNamespace(
            ActiveDoc=types.SimpleNamespace(ModelUnitSystem=units))
        rh.UnitSystem = types.SimpleNamespace(Meters="Meters")
        rh.RhinoMath = types.SimpleNamespace(
            UnitScale=lambda a, b: self.UNITS[a] / self.UNITS[b])
        rh.RhinoApp = types.SimpleNamespace(InvokeOnUiThread=self.ui.put)
        m["scriptcontext"].sticky = self.sticky
        system = m["System"]
        system.Action = lambda fn: fn
        system.Array = types.SimpleNamespace(CreateInstance=_NetArray)
        system.Runtime = m["System.Runtime"]
        m["System.Runtime"].InteropServices = m["System.Runtime.InteropServices"]
        m["System.Runtime.InteropServices"].GCHandle = types.SimpleNamespace(
            Alloc=lambda arr, kind: (kind == "Pinned" or pytest.fail(kind)) and _Handle(arr))
        m["System.Runtime.InteropServices"].GCHandleType = types.SimpleNamespace(
            Pinned="Pinned")
        m["clr"].GetClrType = lambda t: t._net
        for name, mod in m.items():
            monkeypatch.setitem(sys.modules, name, mod)
        # the script loads its modules itself, from FABFLOW_GH_DIR
        monkeypatch.setenv("FABFLOW_GH_DIR", str(GH))
        for name in ("fabflow_bridge", "fabflow_component"):
            monkeypatch.delitem(sys.modules, name, raising=False)
        self.code = compile((GH / "fabflow_gh.py").read_text(), "fabflow_gh.py", "exec")

    def solve(self, **inputs):
        """One solution of the script component: its inputs as globals, its outputs back."""
        g = {"__name__": "__main__", "ghenv": types.SimpleNamespace(Component=self.component)}
        g.update(inputs)
        exec(self.code, g)
        return g

    def pump(self, until, timeout=30.0, **inputs):
        """Run the UI thread: the worker's InvokeOnUiThread calls, each followed by the
        solution Grasshopper then makes."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            try:
                action = self.ui.get(timeout=0.05)
            except queue.Empty:
                continue
            before = self.expired
            action()
            if self.expired > before:
                g = self.solve(**inputs)
                if until(g):
                    return g
        raise AssertionError("timed out")


def test_the_rhino_script_on_stand_ins(server, monkeypatch):
    gh = FakeGrasshopper(monkeypatch, units="Millimeters")
    # two triangles of a 1000 mm square, meshed apart (the diagonal's vertices twice) plus a
    # quad, with coordinates float32 would round
    pts = [(0.0, 0.0, 0.0), (1000.0, 0.0, 0.0), (1000.0, 1000.0, 0.1 + 1e-9),
           (1000.0, 1000.0, 0.1 + 1e-9), (0.0, 1000.0, 0.0), (0.0, 0.0, 0.0),
           (2000.0, 0.0, 0.0), (2000.0, 1000.0, 0.0)]
    rmesh = FakeRhinoMesh(pts, [(0, 1, 2), (3, 4, 5), (1, 6, 7, 2)], double=True)
    inputs = dict(url=server.url, graph="mesh_identity", mesh=rmesh, run=True)
    g = gh.solve(**inputs)
    assert g["status"] == "running"
    g = gh.pump(lambda g: g["status"] != "running", **inputs)
    assert g["status"] == "ok", g["status"]
    (out,) = g["meshes"]
    # welded (6 distinct points of 8), quads split, back in millimetres, float64 kept
    assert out.Vertices.UseDoublePrecisionVertices
    uniq = list(dict.fromkeys(pts))
    np.testing.assert_allclose(out.Vertices.points, uniq, rtol=0, atol=1e-9)
    assert out.Vertices.points[2][2] == pytest.approx(0.1 + 1e-9, abs=1e-12)
    assert [f[:3] for f in out.Faces.faces] == [(0, 1, 2), (2, 3, 0), (1, 4, 5), (1, 5, 2)]
    assert all(f[3] == f[2] for f in out.Faces.faces)
    assert g["outputs"] == ["mesh: 1 mesh"] and gh.component.Message.startswith("ok")
    # the server got metres: ask the controller what it sent
    ctrl = gh.sticky["fabflow_component_" + str(gh.component.InstanceGuid)]
    key, packed, _ = ctrl._weld_cache
    sent = array.array("d")
    sent.frombytes(packed[1][0]["data"])
    assert max(sent) == pytest.approx(2.0) and len(sent) == 18
    # the Toggle stays on; Grasshopper re-solves: nothing restarts, the same meshes are shown
    g2 = gh.solve(**inputs)
    assert g2["status"] == "ok" and g2["meshes"][0] is out and ctrl.runs_started == 1
    assert gh.expired >= 1  # every expiry went through InvokeOnUiThread (asserted there)


def test_the_rhino_script_auto_and_numbers(server, monkeypatch):
    gh = FakeGrasshopper(monkeypatch)
    verts = [(float(i), float(i % 3), 0.0) for i in range(6)]
    rmesh = FakeRhinoMesh(verts, [(i, i + 1, i + 2) for i in range(4)], double=True)
    inputs = dict(url=server.url, graph="pipeline", mesh=rmesh, auto=True,
                  params=["scaled.k=0.5"])
    gh.solve(**inputs)
    g = gh.pump(lambda g: g["status"] != "running", **inputs)
    assert g["status"] == "ok" and g["outputs"] == ["scaled: 1 mesh", "total: 5"]
    assert g["numbers"].branches == {"{1}": [5.0]}  # branch {i}: the i-th line of outputs
    # a slider moves (auto): a rerun, cached upstream
    inputs["params"] = ["scaled.k=0.5", "plus.b=2"]
    g = gh.solve(**inputs)
    g = gh.pump(lambda g: g["status"] != "running", **inputs)
    assert g["numbers"].branches == {"{1}": [6.0]}
    assert "cached 2 computed 1" in g["progress"]
    assert _NET_ARRAYS and all(a.pinned == 0 for a in _NET_ARRAYS)  # every handle freed


def test_the_rhino_script_cancels_when_the_component_is_deleted(server, monkeypatch):
    gh = FakeGrasshopper(monkeypatch)
    inputs = dict(url=server.url, graph="sleep", params=["nap.seconds=20"], run=True)
    gh.solve(**inputs)
    gh.pump(lambda g: g["progress"].startswith("nap"), **inputs)
    gh.solve(**inputs)
    assert len(gh.doc.ObjectsDeleted.handlers) == 1  # subscribed once, not per solution
    key = "fabflow_component_" + str(gh.component.InstanceGuid)
    ctrl = gh.sticky[key]
    client = ctrl._client
    other = types.SimpleNamespace(InstanceGuid=uuid.uuid4())
    gh.doc.ObjectsDeleted.fire(gh.doc, types.SimpleNamespace(Objects=[other]))
    assert ctrl.busy() and key in gh.sticky  # another object: nothing happens
    t0 = time.time()
    gh.doc.ObjectsDeleted.fire(gh.doc, types.SimpleNamespace(Objects=[gh.component]))
    assert key not in gh.sticky
    while ctrl.busy() and time.time() - t0 < 10:
        time.sleep(0.02)
    assert not ctrl.busy() and time.time() - t0 < 10 and ctrl._client is None
    assert client._ws is None  # the connection is closed
