"""The Grasshopper component's decisions (clients/grasshopper/fabflow_component.py) driven the
way Grasshopper drives the script: a fake component re-solves whenever the controller asks for
a solution (from its worker thread), with the inputs a user left on the canvas, against the
real server (tests/server/conftest.py)."""

from __future__ import annotations

import array
import importlib.util
import itertools
import math
import random
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fabflow.server import protocol as P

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
    server.server.config.grace = 5.0
    try:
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
    finally:
        server.server.config.grace = 0.5


def test_bridge_client_resume_replays_without_duplicates(server, fc):
    fb = sys.modules["fabflow_bridge"]
    server.server.config.grace = 5.0
    try:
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
    finally:
        server.server.config.grace = 0.5


def test_a_silent_connection_counts_as_dropped(server, fc):
    # the server stops answering (its event loop is blocked for 1.2 s, as if the network had
    # gone without a FIN): two heartbeats without an answer, the client reconnects and resumes
    fb = sys.modules["fabflow_bridge"]
    server.server.config.grace = 5.0
    try:
        with fb.BridgeClient(server.url, heartbeat=0.2) as c:
            threading.Timer(0.15, server.loop.call_soon_threadsafe,
                            args=(time.sleep, 1.2)).start()
            t0 = time.time()
            res = c.run("sleep", overrides={"nap.seconds": 0.5, "nap.steps": 5})
            assert res["ok"] and res["outputs"] == {"out": 1}, res
            assert res["reconnects"] >= 1 and c.resumed >= 1 and time.time() - t0 < 10
    finally:
        server.server.config.grace = 0.5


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
    server.server.config.grace = 5.0
    try:
        with fb.BridgeClient(server.url) as c:
            def drop_then_cancel():
                _drop(c)
                c.cancel("gh-cancel-drop")  # the socket is dead: sent after the resume
            threading.Timer(0.3, drop_then_cancel).start()
            t0 = time.time()
            res = c.run("sleep", run_id="gh-cancel-drop", overrides={"nap.seconds": 20})
            assert res["cancelled"] and time.time() - t0 < 8
    finally:
        server.server.config.grace = 0.5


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
    a = fb.pack_mesh_arrays(m.vertices, m.faces, face_typecode="i")
    b = fb.pack_mesh(verts, [(0, 1, 2), (1, 3, 2)])
    assert a == b  # the same wire value and buffers as the list route
    with pytest.raises(ValueError):
        fb.pack_mesh_arrays(flat, array.array("q", [0, 1, 4]))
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
