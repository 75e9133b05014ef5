"""Hops benchmarks: what a Grasshopper Hops solve costs over running the same graph directly.

Plain script: ``python -m bench.bench_hops`` (exit 0; ``--stool`` adds the stool's first solve
and a slider change, about 1-2 min). The Hops listener runs in this process on 127.0.0.1 (a
free port, the serial executor); requests are built as McNeel's Hops component builds them
(``tests/server/hops_requests.py``: rhino3dm meshes in Rhino's JSON encoding).

For meshes of 20k to 1M triangles through ``graphs/mesh_info.yaml`` (mesh in, counts and the
mesh back out) it prints the round trip (request posted → answer parsed; the client's own
rhino3dm encoding before and decoding after are left out), the baseline measured in the same
run (``Engine.run`` of the same graph on the decoded Mesh, no HTTP, no JSON) and their ratio:
the price of the Hops route, most of it Rhino's base64 3dm encoding both ways. Figures people
quote from it (README, docs/grasshopper.md) say the load average they were measured at.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def grid(n: int):
    """A wavy n × n vertex grid as a Mesh: 2 (n − 1)² triangles over 1 m²."""
    from fabflow.nodes.types import Mesh

    g = np.linspace(0.0, 1.0, n)
    X, Y = np.meshgrid(g, g)
    V = np.c_[X.ravel(), Y.ravel(), 0.05 * np.sin(6 * X.ravel()) * np.cos(4 * Y.ravel())]
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    return Mesh(V, np.r_[np.c_[a, b, d], np.c_[a, d, c]])


def _post(url: str, body: bytes, timeout: float = 600.0) -> tuple[int, dict]:
    import http.client
    import urllib.parse

    u = urllib.parse.urlsplit(url)
    c = http.client.HTTPConnection(u.hostname, u.port, timeout=timeout)
    try:
        c.request("POST", u.path, body=body, headers={"Content-Type": "application/json"})
        r = c.getresponse()
        return r.status, json.loads(r.read())
    finally:
        c.close()


def _get(url: str) -> dict:
    import urllib.request

    with urllib.request.urlopen(url, timeout=60) as r:  # noqa: S310 - our own loopback server
        return json.loads(r.read())


def mesh_rows(base: str, sizes: list[int], repeat: int) -> list[dict]:
    """Round trip vs the direct engine run of mesh_info, per mesh size."""
    from fabflow.engine.graph import load_graph
    from fabflow.engine.registry import default_registry
    from fabflow.engine.run import Engine
    from tests.server import hops_requests as R

    desc = _get(f"{base}/mesh_info")
    reg = default_registry()
    graph = load_graph(ROOT / "graphs" / "mesh_info.yaml", reg)
    rows = []
    for n in sizes:
        m0 = grid(n)
        trips, direct = [], []
        for k in range(repeat):
            # a new mesh each time (one vertex moved 1 µm): the session's cache must miss,
            # as the direct run's fresh engine does
            V = m0.vertices.copy()
            V[0, 2] += 1e-6 * (k + 1)
            m = type(m0)(V, m0.faces)
            body = json.dumps(R.solve_body(
                desc, "mesh_info", {"surface": [R.item_mesh(m.vertices, m.faces)]})).encode()
            t0 = time.perf_counter()
            st, res = _post(f"{base}/solve", body)
            trips.append(time.perf_counter() - t0)
            if st != 200 or res.get("errors"):
                raise SystemExit(f"bench_hops: solve failed ({st}): {res.get('errors')}")
            t0 = time.perf_counter()
            out = Engine(reg).run(graph, inputs={"surface": m})
            direct.append(time.perf_counter() - t0)
            if not out.ok:
                raise SystemExit("bench_hops: the direct run failed")
        got = {v["ParamName"]: v["InnerTree"] for v in res["values"]}
        V, F = R.mesh_arrays(R.decode_tree(got["surface"])["{0}"][0][1])
        if not (np.allclose(V, m.vertices, rtol=0, atol=1e-12) and
                np.array_equal(F[:, :3], m.faces)):
            raise SystemExit("bench_hops: the mesh did not come back as sent")
        rows.append({"triangles": m.n_faces, "body_MB": len(body) / 1e6,
                     "answer_MB": len(json.dumps(res)) / 1e6,
                     "trip_s": statistics.median(trips), "direct_s": statistics.median(direct)})
    return rows


def stool_rows(base: str) -> list[str]:
    """The stool graph's first solve and a change of check.alpha_bend (one node recomputed)."""
    from tests.server import hops_requests as R

    desc = _get(f"{base}/frameform_stool")
    names = {i["Name"] for i in desc["Inputs"]}
    param = "check.alpha_bend"
    if param not in names:
        return [f"  stool: no {param} input in its description"]
    lines = []
    for label, val in (("first solve", None), (f"{param} 55 (slider)", 55.0)):
        values = {} if val is None else {param: [R.item_double(val)]}
        body = json.dumps(R.solve_body(desc, "frameform_stool", values)).encode()
        t0 = time.perf_counter()
        st, res = _post(f"{base}/solve", body)
        dt = time.perf_counter() - t0
        ff = res.get("fabflow", {}) if isinstance(res, dict) else {}
        lines.append(f"  stool {label}: {dt:.1f} s (status {st}, errors {res.get('errors')}, "
                     f"computed {len(ff.get('computed', []) or [])} nodes)")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", type=int, default=[101, 317, 708],
                    help="grid sizes n (2 (n-1)^2 triangles; default 20k, 200k, 1M)")
    ap.add_argument("--repeat", type=int, default=3, help="solves per size (median)")
    ap.add_argument("--stool", action="store_true", help="also the stool's first solve and a "
                    "slider change (1-2 min)")
    a = ap.parse_args()
    from fabflow.engine.registry import default_registry
    from fabflow.server.hops_http import HopsConfig, HopsHTTPServer

    srv = HopsHTTPServer(HopsConfig(port=0, graphs=[str(ROOT / "graphs")], executor="serial",
                                    deadline=600, max_body=1 << 30),
                         registry=default_registry()).start()
    try:
        la = os.getloadavg()[0]
        print(f"Hops solve of graphs/mesh_info.yaml vs Engine.run of it (load average {la:.1f}, "
              f"{os.cpu_count()} cores; medians of {a.repeat})")
        print("  triangles | request MB | answer MB | Hops round trip s | direct run s | ratio")
        for r in mesh_rows(srv.url, a.sizes, a.repeat):
            print(f"  {r['triangles']:>9} | {r['body_MB']:10.1f} | {r['answer_MB']:9.1f} | "
                  f"{r['trip_s']:17.3f} | {r['direct_s']:12.4f} | "
                  f"{r['trip_s'] / r['direct_s']:5.0f}x")
        if a.stool:
            for line in stool_rows(srv.url):
                print(line)
    finally:
        srv.close()


if __name__ == "__main__":
    main()
