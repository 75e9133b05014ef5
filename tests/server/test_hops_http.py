"""The Hops endpoints over real HTTP (fabflow.server.hops_http): graphs run through /solve with
Hops-shaped bodies (:mod:`.hops_requests`) equal the engine's own runs, a slider change
recomputes only downstream, long runs answer before Hops' timeout, hostile requests get
``errors`` and the server keeps serving, tokens travel the ways Hops can carry them."""

from __future__ import annotations

import http.client
import json
import time
import urllib.parse
from pathlib import Path

import numpy as np
import pytest

from fabflow.engine.graph import load_graph
from fabflow.engine.registry import default_registry
from fabflow.engine.run import Engine
from fabflow.engine.types import InteropContext, interop_for
from fabflow.server.hops_http import HopsConfig, HopsHTTPServer

from . import hops_requests as R
from .conftest import make_registry

ROOT = Path(__file__).resolve().parents[2]

PIPE = """\
fabflow: 1
name: pipe
description: scale a mesh, count its faces, add a number
inputs:
  mesh: {type: Mesh}
nodes:
  scaled: {type: bt.scale, in: {mesh: $mesh}, params: {k: 2.0}}
  faces: {type: bt.count_faces, in: {mesh: scaled}}
  plus: {type: bt.add, in: {a: faces}, params: {b: 1.0}}
outputs:
  scaled: scaled
  total: plus
"""
NAP = """\
fabflow: 1
name: nap
description: sleeps
inputs:
  x: {type: Any, default: 1}
nodes:
  nap: {type: bt.sleep, in: {x: $x}, params: {seconds: 1.5, steps: 30}}
outputs:
  out: nap
"""
QUAD_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.25], [0, 1, 0.1]], float)
QUAD_F = np.array([[0, 1, 2], [0, 2, 3]])


class Http:
    def __init__(self, url: str, timeout: float = 120.0) -> None:
        u = urllib.parse.urlsplit(url)
        self.host, self.port = u.hostname, u.port
        self.timeout = timeout

    def request(self, method: str, path: str, body: bytes | None = None,
                headers: dict | None = None) -> tuple[int, object]:
        c = http.client.HTTPConnection(self.host, self.port, timeout=self.timeout)
        try:
            c.request(method, path, body=body, headers=headers or {})
            r = c.getresponse()
            data = r.read()
            assert r.getheader("Content-Type", "").startswith("application/json")
            return r.status, json.loads(data) if data else None
        finally:
            c.close()

    def get(self, path: str, **kw) -> tuple[int, object]:
        return self.request("GET", path, **kw)

    def solve(self, body: dict, path: str = "/solve", headers: dict | None = None):
        return self.request("POST", path, json.dumps(body).encode(),
                            {"Content-Type": "application/json", **(headers or {})})


@pytest.fixture(scope="module")
def bt_server(tmp_path_factory):
    d = tmp_path_factory.mktemp("hops_graphs")
    (d / "pipe.yaml").write_text(PIPE)
    (d / "nap.yaml").write_text(NAP)
    srv = HopsHTTPServer(HopsConfig(port=0, graphs=[str(d)], executor="serial", deadline=0.5,
                                    max_body=1 << 20), registry=make_registry()).start()
    yield srv, Http(srv.url)
    srv.close()


@pytest.fixture(scope="module")
def repo_server():
    srv = HopsHTTPServer(HopsConfig(port=0, graphs=[str(ROOT / "graphs")], executor="serial",
                                    deadline=600), registry=default_registry()).start()
    yield srv, Http(srv.url)
    srv.close()


def _no_timings(lines: list) -> list:
    """Report lines without wall-clock figures (they differ from run to run)."""
    def clock(line: str) -> bool:
        key = line.split(" = ")[0]
        return "time" in key or "seconds" in key or key.endswith("_s")

    return [x for x in lines if not clock(str(x))]


def _values(res: dict) -> dict[str, dict]:
    return {v["ParamName"]: R.decode_tree(v["InnerTree"]) for v in res["values"]}


# ---- the engine's numbers through Hops --------------------------------------------------------
def test_fem_shell_through_solve_equals_the_engine_run(repo_server):
    srv, h = repo_server
    status, desc = h.get("/fem_shell")
    assert status == 200
    status, res = h.solve(R.solve_body(desc, "fem_shell"))
    assert status == 200, res
    assert res["errors"] == [] and res["fabflow"]["ok"]
    g = load_graph(ROOT / "graphs" / "fem_shell.yaml")
    direct = Engine().run(g)
    got = _values(res)
    vm = np.array([x for _, x in got["von_mises"]["{0}"]])
    assert np.array_equal(vm, np.asarray(direct.outputs["von_mises"].values))  # bit for bit
    rep_lines = [p for _, p in interop_for("rhino", type(direct.outputs["report"])).encode(
        direct.outputs["report"], InteropContext())[0]]
    assert _no_timings([x for _, x in got["report"]["{0}"]]) == _no_timings(rep_lines)
    assert len(_no_timings(rep_lines)) >= 5
    dirs = np.array([[d["X"], d["Y"], d["Z"]] for _, d in got["principal_directions"]["{0}"]])
    np.testing.assert_array_equal(dirs, direct.outputs["principal_directions"].values)


def test_fem_shell_with_a_millimetre_mesh_and_a_slider(repo_server):
    from fabflow.nodes.mesh.primitives import stool

    srv, h = repo_server
    _, desc = h.get("/fem_shell")
    m = stool(resolution=24)
    body = R.solve_body(desc, "fem_shell", {
        "surface": [R.item_mesh(m.vertices * 1000.0, m.faces)],  # the Rhino model is in mm
        "fem.thickness": [R.item_double(0.004)]}, modelunits="Millimeters")
    status, res = h.solve(body)
    assert status == 200 and res["errors"] == [], res["errors"]
    g = load_graph(ROOT / "graphs" / "fem_shell.yaml")
    direct = Engine().run(g, {"surface": m}, {"fem.thickness": 0.004})
    vm = np.array([x for _, x in _values(res)["von_mises"]["{0}"]])
    ref = np.asarray(direct.outputs["von_mises"].values)
    # the mesh crossed as millimetres (x 1000 / 1000: last-bit rounding of the coordinates)
    np.testing.assert_allclose(vm, ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())


def test_a_big_millimetre_mesh_in_and_out(repo_server):
    """A 2 MB mesh item (base64 text full of digit runs) in millimetres: read whole, in
    metres on our side, and back in millimetres, double precision both ways."""
    from fabflow.nodes.mesh.primitives import stool

    srv, h = repo_server
    _, desc = h.get("/mesh_info")
    m = stool(resolution=160)
    item = R.item_mesh(m.vertices * 1000.0, m.faces)
    assert len(item["data"]) > 1 << 20
    t0 = time.perf_counter()
    st, res = h.solve(R.solve_body(desc, "mesh_info", {"surface": [item]},
                                   modelunits="Millimeters"))
    seconds = time.perf_counter() - t0
    assert st == 200 and res["errors"] == [], res["errors"]
    got = _values(res)
    lines = [x for _, x in got["info"]["{0}"]]
    assert f"n_vertices = {m.n_vertices}" in lines and f"n_faces = {m.n_faces}" in lines
    assert "components = 1" in lines
    size = json.loads(next(x for x in lines if x.startswith("size = ")).split(" = ")[1])
    np.testing.assert_allclose(size, np.ptp(m.vertices, axis=0), rtol=1e-12)  # metres
    V, F = R.mesh_arrays(got["surface"]["{0}"][0][1])
    np.testing.assert_allclose(V, m.vertices * 1000.0, rtol=1e-15, atol=1e-12)
    assert np.array_equal(F[:, :3], m.faces)
    assert seconds < 60


@pytest.mark.slow
def test_stool_through_solve_equals_the_engine_run(repo_server):
    """The whole FrameForm stool (about 1.5 min at load 2 for each of the two runs)."""
    import rhino3dm

    from fabflow.nodes.frame.codecs import frame_polylines

    srv, _ = repo_server
    h = Http(srv.url, timeout=1200)
    _, desc = h.get("/frameform_stool")
    status, res = h.solve(R.solve_body(desc, "frameform_stool"))
    assert status == 200, res.get("errors")
    direct = Engine().run(load_graph(ROOT / "graphs" / "frameform_stool.yaml"))
    assert direct.ok and res["fabflow"]["ok"]
    got = _values(res)
    for name in ("collapse_before", "collapse_after"):  # list[float]: one branch, bit for bit
        assert [x for _, x in got[name]["{0}"]] == [float(x) for x in direct.outputs[name]]
    for name in ("checks", "optimized_checks", "report"):
        reps = direct.outputs[name]
        reps = reps if isinstance(reps, list) else [reps]
        lines = [[p for _, p in interop_for("rhino", type(r)).encode(r, InteropContext())[0]]
                 for r in reps]
        tree = got[name]
        got_lines = [_no_timings([x for _, x in tree[k]]) for k in sorted(tree, key=R_key)]
        want = [_no_timings(x) for x in lines]
        diff = [(a, b) for ga, wa in zip(got_lines, want, strict=True)
                for a, b in zip(ga, wa, strict=True) if a != b]
        assert not diff and len(got_lines) == len(want), (name, diff[:5])
    frames = direct.outputs["optimized"]
    for i, fr in enumerate(frames):
        curves = [c for _, c in got["optimized"][f"{{{i};0}}"]]
        assert all(isinstance(c, rhino3dm.PolylineCurve) for c in curves)
        pts = [np.array([[p.X, p.Y, p.Z] for p in (c.Point(j) for j in range(c.PointCount))])
               for c in curves]
        ref = frame_polylines(fr)
        assert len(pts) == len(ref)
        for a, b in zip(pts, ref, strict=True):
            np.testing.assert_array_equal(a, b)


def R_key(path: str) -> tuple:
    return tuple(int(x) for x in path.strip("{}").split(";"))


# ---- incremental: one session per graph and client ---------------------------------------------
def test_a_slider_change_recomputes_only_downstream(bt_server):
    srv, h = bt_server
    _, desc = h.get("/pipe")
    mesh = [R.item_mesh(QUAD_V, QUAD_F)]
    st, r1 = h.solve(R.solve_body(desc, "pipe", {"mesh": mesh}))
    assert st == 200 and r1["errors"] == []
    assert sorted(r1["fabflow"]["computed"]) == ["faces", "plus", "scaled"]
    assert _values(r1)["total"]["{0}"] == [("System.Double", 3.0)]
    # the slider of the last node: only it runs
    st, r2 = h.solve(R.solve_body(desc, "pipe", {"mesh": mesh, "plus.b": [R.item_double(5.0)]}))
    assert st == 200 and r2["fabflow"]["computed"] == ["plus"]
    assert sorted(r2["fabflow"]["cached"]) == ["faces", "scaled"]
    assert _values(r2)["total"]["{0}"] == [("System.Double", 7.0)]
    # the first node's slider: it and its consumer run; the face count did not change, so the
    # last node is an early-cutoff cache hit
    st, r3 = h.solve(R.solve_body(desc, "pipe", {"mesh": mesh, "plus.b": [R.item_double(5.0)],
                                                 "scaled.k": [R.item_double(3.0)]}))
    assert st == 200 and sorted(r3["fabflow"]["computed"]) == ["faces", "scaled"]
    assert r3["fabflow"]["cached"] == ["plus"]
    V, _ = R.mesh_arrays(_values(r3)["scaled"]["{0}"][0][1])
    np.testing.assert_array_equal(V, QUAD_V * 3.0)
    assert "2 of 3 nodes computed, 1 from the session cache" == r3["fabflow"]["cache"]
    # another client (its own session) starts from scratch
    st, r4 = h.solve(R.solve_body(desc, "pipe", {"mesh": mesh}),
                     headers={"X-Fabflow-Client": "other"})
    assert st == 200 and sorted(r4["fabflow"]["computed"]) == ["faces", "plus", "scaled"]


def test_concurrent_solves_of_one_session_each_get_their_own_answer(bt_server):
    """Grasshopper solving several Hops components (or iterations) of one graph at once: the
    session runs them one after the other, each request gets the result of its inputs."""
    import concurrent.futures

    srv, h = bt_server
    _, desc = h.get("/pipe")
    mesh = [R.item_mesh(QUAD_V, QUAD_F)]

    def one(b: float):
        return h.solve(R.solve_body(desc, "pipe", {"mesh": mesh, "plus.b": [R.item_double(b)]}),
                       headers={"X-Fabflow-Client": "concurrent"})

    bs = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
    with concurrent.futures.ThreadPoolExecutor(len(bs)) as pool:
        answers = list(pool.map(one, bs))
    for b, (st, r) in zip(bs, answers, strict=True):
        assert st == 200, r
        assert _values(r)["total"]["{0}"] == [("System.Double", 2.0 + b)]


# ---- long runs --------------------------------------------------------------------------------
def test_a_run_longer_than_the_deadline_answers_in_time_and_finishes(bt_server):
    srv, h = bt_server
    _, desc = h.get("/nap")
    body = R.solve_body(desc, "nap", {"nap.seconds": [R.item_double(1.5)]})
    t0 = time.perf_counter()
    st, r = h.solve(body)
    assert time.perf_counter() - t0 < 1.4  # the deadline (0.5 s), not the run (1.5 s)
    assert st == 202 and r["fabflow"]["provisional"]
    assert "still running" in r["warnings"][0] and r["errors"] == []
    assert [v["InnerTree"] for v in r["values"]] == [{}]  # nothing finished yet
    for _ in range(20):  # Hops re-solving with the same inputs (Recompute)
        st, r = h.solve(body)
        if st == 200:
            break
    assert st == 200 and _values(r)["out"]["{0}"] == [("System.Int32", 1)]
    # a different value: the answer before its end carries the last finished result
    body2 = R.solve_body(desc, "nap", {"nap.seconds": [R.item_double(1.2)],
                                       "x": [R.item_text("7")]})
    st, r = h.solve(body2)
    assert st == 202 and "last finished result" in r["warnings"][0]
    assert _values(r)["out"]["{0}"] == [("System.Int32", 1)]
    for _ in range(20):
        st, r = h.solve(body2)
        if st == 200:
            break
    assert st == 200 and _values(r)["out"]["{0}"] == [("System.Int32", 7)]


def test_a_run_nobody_waits_for_is_cancelled_by_a_newer_solve(bt_server):
    srv, h = bt_server
    _, desc = h.get("/nap")
    slow = R.solve_body(desc, "nap", {"nap.seconds": [R.item_double(20.0)],
                                      "x": [R.item_text("slow")]})
    st, r = h.solve(slow)
    assert st == 202  # Hops gave up waiting: nobody waits for that run any more
    quick = R.solve_body(desc, "nap", {"nap.seconds": [R.item_double(0.1)],
                                       "x": [R.item_text("quick")]})
    t0 = time.perf_counter()
    for _ in range(20):
        st, r = h.solve(quick)
        if st == 200:
            break
    assert st == 200 and _values(r)["out"]["{0}"] == [("System.String", "quick")]
    assert time.perf_counter() - t0 < 10  # not after the 20 s run: it was cancelled


# ---- hostile requests ---------------------------------------------------------------------------
def test_hostile_requests_get_errors_and_the_server_keeps_serving(bt_server):
    srv, h = bt_server
    _, desc = h.get("/pipe")
    cases = [
        (("POST", "/solve", b"{nope"), 400, "bad request JSON"),
        (("POST", "/solve", json.dumps({"pointer": "nosuch", "values": []}).encode()), 404,
         "no graph 'nosuch'"),
        (("POST", "/solve", json.dumps(R.solve_body(desc, "pipe", {
            "mesh": [{"type": "Rhino.Geometry.Mesh", "data": json.dumps(
                {"version": 10000, "archive3dm": 70, "opennurbs": 1, "data": "!!!!"})}]})
          ).encode()), 400, "mesh: cannot read the mesh"),
        (("POST", "/solve", json.dumps(R.solve_body(desc, "pipe", {
            "mesh": [R.item_mesh(QUAD_V, QUAD_F)], "plus.b": [R.item_text("lots")]})).encode()),
         400, "plus.b: expects a number"),
        (("POST", "/solve", b"x" * (2 << 20)), 413, "more than this server's limit"),
        (("GET", "/solve", None), 405, "POST"),
        (("PUT", "/pipe", b"{}"), 405, "not served"),
    ]
    for (method, path, body), status, text in cases:
        st, r = h.request(method, path, body, {"Content-Type": "application/json"})
        assert st == status, (path, st, r)
        assert text in " ".join(r["errors"]), (text, r)
        assert "Traceback" not in json.dumps(r)
    # a body without a Content-Length
    c = http.client.HTTPConnection(h.host, h.port, timeout=10)
    c.putrequest("POST", "/solve")
    c.putheader("Transfer-Encoding", "chunked")
    c.endheaders()
    c.send(b"0\r\n\r\n")
    r = c.getresponse()
    assert r.status == 411 and "Content-Length" in json.loads(r.read())["errors"][0]
    c.close()
    # a required input left empty: the engine's own message
    st, r = h.solve(R.solve_body(desc, "pipe"))
    assert st == 400 and any("mesh" in e for e in r["errors"]), r
    # an unknown graph's description: an empty component saying why
    st, d = h.get("/nosuch")
    assert st == 404 and d["Inputs"] == [] and "no graph" in d["Description"]
    st, lst = h.get("/")
    assert st == 200 and {e["Uri"] for e in lst} == {"/pipe", "/nap"}
    assert srv.service.stats["internal"] == 0


def test_token_travels_in_the_path_the_header_or_the_query(tmp_path):
    (tmp_path / "pipe.yaml").write_text(PIPE)
    srv = HopsHTTPServer(HopsConfig(port=0, graphs=[str(tmp_path)], executor="serial",
                                    token="s3cret"), registry=make_registry()).start()
    try:
        h = Http(srv.url)
        assert h.get("/")[0] == 401
        st, d = h.get("/pipe")
        assert st == 401 and d["Inputs"] == [] and "token" in d["Description"]
        assert h.get("/t/wrong/pipe")[0] == 401
        st, lst = h.get("/t/s3cret/")
        assert st == 200 and lst[0]["Uri"] == "/pipe"  # the menu: RootURL + Uri
        st, desc = h.get("/t/s3cret/pipe")
        assert st == 200 and desc["Inputs"][0]["Name"] == "mesh"
        assert h.get("/pipe?token=s3cret")[0] == 200
        # what Hops posts for the URL http://host:port/t/s3cret/pipe: pointer without "/"
        body = R.solve_body(desc, "t/s3cret/pipe", {"mesh": [R.item_mesh(QUAD_V, QUAD_F)]})
        st, r = h.solve(body)
        assert st == 200 and r["errors"] == [], r
        body["pointer"] = "pipe"
        assert h.solve(body)[0] == 401
        st, r = h.solve(body, headers={"RhinoComputeKey": "s3cret"})  # Hops' API Key
        assert st == 200
        assert h.solve(body, headers={"Authorization": "Bearer s3cret"})[0] == 200
        assert h.solve(body, headers={"RhinoComputeKey": "nope"})[0] == 401
    finally:
        srv.close()


def test_cli_offers_hops():
    from fabflow.cli import build_parser
    from fabflow.server.hops_cli import config_from_args, hops_main

    a = build_parser().parse_args(["hops", "--port", "0", "--graphs", str(ROOT / "graphs"),
                                   "--deadline", "30", "--token", "t"])
    assert a.func is hops_main
    cfg = config_from_args(a)
    assert (cfg.port, cfg.deadline, cfg.token, cfg.host) == (0, 30.0, "t", "127.0.0.1")
    a = build_parser().parse_args(["hops", "--host", "0.0.0.0"])
    assert hops_main(a) == 2  # refuses a non-loopback interface without --allow-remote


def test_an_oversized_body_gets_its_answer_not_a_broken_pipe(bt_server):
    """The 413 comes before the body is read; the server then drops what the client is still
    sending (lingering close), so the client reads the answer instead of a reset: this failed
    now and then under load before (BrokenPipeError in the client's sendall)."""
    _, h = bt_server
    for size in (2 << 20, 8 << 20, 8 << 20, 16 << 20):
        st, r = h.request("POST", "/solve", b"x" * size, {"Content-Type": "application/json"})
        assert st == 413 and "more than this server's limit" in " ".join(r["errors"]), (size, r)
    assert h.get("/")[0] == 200  # and it keeps serving
