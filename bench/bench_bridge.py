"""Bridge benchmarks: mesh round trips (binary frames vs JSON number lists), progress latency,
runs per second with 50 clients. Plain script: ``python bench/bench_bridge.py`` (exit 0).

The server runs in its own process (``fabflow.server.cli serve`` on 127.0.0.1, a free port),
with this module's tiny nodes registered through ``--nodes-module bench_bridge``; its peak
resident memory is read from /proc (VmHWM). Targets (from the issue): a 1M-triangle round trip
under 2 s on loopback, server peak RSS under 1 GiB. Ratios are against the JSON baseline
measured in the same run.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fabflow.engine import Context, node
from fabflow.nodes.types import Mesh

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


# -- nodes the bench server registers (this module, imported by the server process) ----------
@node("bench.mesh_identity", version=1)
def mesh_identity(mesh: Mesh) -> Mesh:
    return mesh


@node("bench.add", version=1)
def add(a: float, *, b: float = 1.0) -> float:
    return float(a) + float(b)


@node("bench.stamped_progress", version=1)
def stamped_progress(*, n: int = 50, gap: float = 0.02, ctx: Context = None) -> int:
    """Each progress message is the time.time() of the progress call."""
    ctx = ctx or Context()
    for i in range(n):
        ctx.progress(i / n, repr(time.time()))
        time.sleep(gap)
    return n


GRAPHS = {
    "mesh_identity.yaml": """fabflow: 1
name: mesh_identity
inputs:
  mesh: {type: Mesh}
nodes:
  same: {type: bench.mesh_identity, in: {mesh: $mesh}}
outputs:
  mesh: same
""",
    "trivial.yaml": """fabflow: 1
name: trivial
inputs:
  x: {type: float, default: 0.0}
nodes:
  plus: {type: bench.add, in: {a: $x}, params: {b: 1.0}}
outputs:
  y: plus
""",
    "latency.yaml": """fabflow: 1
name: latency
nodes:
  tick: {type: bench.stamped_progress, params: {n: 50, gap: 0.02}}
outputs:
  n: tick
""",
}


def grid_mesh(n_tri: int) -> Mesh:
    k = int(np.ceil(np.sqrt(n_tri / 2)))
    xs, ys = np.meshgrid(np.linspace(0, 1, k + 1), np.linspace(0, 1, k + 1))
    v = np.c_[xs.ravel(), ys.ravel(), 0.1 * np.sin(6 * xs.ravel()) * np.cos(5 * ys.ravel())]
    idx = np.arange((k + 1) ** 2).reshape(k + 1, k + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.r_[np.c_[a, b, c], np.c_[a, c, d]][:n_tri]
    return Mesh(v, f)


# -- server process ------------------------------------------------------------------------------
class ServerProcess:
    def __init__(self, graphs_dir: Path, workers: str = "serial") -> None:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT)])}
        env.pop("FABFLOW_TOKEN", None)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "fabflow.server.cli", "serve", "--host", "127.0.0.1",
             "--port", "0", "--graphs", str(graphs_dir), "--executor", workers,
             "--nodes-module", "bench_bridge", "--max-runs", "8", "--grace", "1",
             "--max-message-size", "1GiB", "--log-level", "WARNING"],
            cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
        t0 = time.time()
        self.url = None
        while time.time() - t0 < 60:
            line = self.proc.stderr.readline()
            m = re.search(r"listening on (ws://\S+)", line)
            if m:
                self.url = m.group(1)
                break
            if self.proc.poll() is not None:
                raise RuntimeError("server did not start: " + line + self.proc.stderr.read())
        if self.url is None:
            raise RuntimeError("server did not start in time")

    def status(self, key: str) -> int:
        """A /proc/<pid>/status field in bytes (VmRSS, VmHWM)."""
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
        return -1

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


# -- measurements --------------------------------------------------------------------------------
async def round_trip(url: str, mesh: Mesh, encoding: str) -> float:
    from fabflow.server.client import AsyncClient

    c = await AsyncClient.connect(url)  # a fresh session: nothing cached
    t0 = time.perf_counter()
    res = await c.run_and_wait("mesh_identity", inputs={"mesh": mesh},
                               array_encoding=encoding, timeout=600)
    dt = time.perf_counter() - t0
    await c.close()
    out = res.outputs["mesh"]
    assert res.ok and np.array_equal(out.vertices, mesh.vertices) and \
        np.array_equal(out.faces, mesh.faces), "round trip changed the mesh"
    return dt


async def latency(url: str) -> list[float]:
    from fabflow.server.client import AsyncClient

    lat: list[float] = []

    def on_event(m: dict) -> None:
        if m["type"] == "node_progress" and m.get("message"):
            lat.append(time.time() - float(m["message"]))

    c = await AsyncClient.connect(url)
    res = await c.run_and_wait("latency", on_event=on_event, timeout=60)
    assert res.ok
    await c.close()
    return lat


async def many_clients(url: str, n_clients: int, runs_each: int) -> float:
    from fabflow.server.client import AsyncClient

    async def one(i: int) -> int:
        c = await AsyncClient.connect(url)
        for r in range(runs_each):
            x = float(i * 1000 + r)
            res = await c.run_and_wait("trivial", inputs={"x": x}, timeout=120)
            assert res.ok and res.outputs == {"y": x + 1.0}
        await c.close()
        return runs_each

    t0 = time.perf_counter()
    n = sum(await asyncio.gather(*(one(i) for i in range(n_clients))))
    return n / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller meshes, fewer repetitions")
    args = ap.parse_args(argv)
    sizes = [10_000, 100_000] if args.quick else [100_000, 1_000_000]
    reps = 1 if args.quick else 3
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in GRAPHS.items():
            (Path(tmp) / name).write_text(text)
        server = ServerProcess(Path(tmp))
        try:
            rss0 = server.status("VmRSS")
            print(f"server {server.url}, RSS at start {rss0 / 2**20:.0f} MiB")
            print("\nmesh round trip through an identity graph (client -> server -> client):")
            print(f"{'triangles':>10} {'MB':>6} {'binary s':>9} {'json s':>8} {'ratio':>6}")
            results = {}
            meshes = {n: grid_mesh(n) for n in sizes}
            for n, mesh in meshes.items():  # binary first: the peak RSS is for binary frames
                results[n] = [min(asyncio.run(round_trip(server.url, mesh, "binary"))
                                  for _ in range(reps))]
            peak_binary = server.status("VmHWM")
            for n, mesh in meshes.items():
                results[n].append(asyncio.run(round_trip(server.url, mesh, "json")))
                b, j = results[n]
                mb = (mesh.vertices.nbytes + mesh.faces.nbytes) / 1e6
                print(f"{n:>10} {mb:>6.1f} {b:>9.3f} {j:>8.3f} {j / b:>5.1f}x")
            peak = server.status("VmHWM")
            lat = asyncio.run(latency(server.url))
            lat_ms = sorted(1000 * x for x in lat)
            print(f"\nprogress call -> client event latency over {len(lat)} events: median "
                  f"{statistics.median(lat_ms):.2f} ms, p95 {lat_ms[int(0.95 * len(lat_ms))]:.2f}"
                  f" ms, max {lat_ms[-1]:.2f} ms")
            rps = asyncio.run(many_clients(server.url, 50, 4))  # warm up
            rps = asyncio.run(many_clients(server.url, 50, 10 if not args.quick else 4))
            print(f"50 concurrent clients, trivial graph: {rps:.0f} runs/s")
            time.sleep(1.5)
            rss1 = server.status("VmRSS")
            peak = max(peak, server.status("VmHWM"))
            big = max(sizes)
            b, j = results[big]
            print(f"\nserver peak RSS with binary frames {peak_binary / 2**20:.0f} MiB (target "
                  f"< 1024 MiB: {'PASS' if peak_binary < 2**30 else 'FAIL'}); including the "
                  f"JSON baseline {peak / 2**20:.0f} MiB; RSS at the end {rss1 / 2**20:.0f} MiB")
            if big >= 1_000_000:
                print(f"1M triangles binary round trip {b:.3f} s (target < 2 s: "
                      f"{'PASS' if b < 2.0 else 'FAIL'}); JSON number lists {j / b:.1f}x slower")
            else:
                print(f"({big} triangles: binary {b:.3f} s, JSON {j / b:.1f}x slower)")
        finally:
            server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
