"""Bridge memory after a load test: does the server's resident memory return to its starting
level once the sessions' grace period is over? Plain script:
``python bench/bench_bridge_memory.py`` (exit 0; ``--clients``/``--runs``/``--triangles``).

The server runs in its own process (as in bench_bridge.py), once with the allocator tuning of
``fabflow.server.app._Malloc`` and once without (``FABFLOW_MALLOC_TUNING=0``), the baseline
measured in the same run. Each client opens a session, sends ``--runs`` meshes through
``mesh_identity`` (each result stays in the session's cache) and leaves; after the grace
period (1 s) every session is released. Printed: VmRSS at the start (after one warm-up
client), at the peak (VmHWM) and 3 s after the last client left.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_bridge import GRAPHS, ServerProcess, grid_mesh  # noqa: E402


async def client(url: str, runs: int, n_tri: int, seed: int) -> None:
    from fabflow.server.client import AsyncClient

    c = await AsyncClient.connect(url)
    for i in range(runs):
        m = grid_mesh(n_tri)
        m = type(m)(m.vertices + 1e-3 * (seed * runs + i), m.faces)  # a new cache entry each
        res = await c.run_and_wait("mesh_identity", inputs={"mesh": m}, timeout=600)
        assert res.ok, res
    await c.close()


async def load(url: str, clients: int, runs: int, n_tri: int) -> None:
    await asyncio.gather(*(client(url, runs, n_tri, k) for k in range(clients)))


def measure(tuning: bool, clients: int, runs: int, n_tri: int, graphs: Path) -> dict[str, float]:
    os.environ["FABFLOW_MALLOC_TUNING"] = "1" if tuning else "0"
    s = ServerProcess(graphs)
    try:
        asyncio.run(load(s.url, 1, 1, n_tri))
        time.sleep(3)
        start = s.status("VmRSS")
        asyncio.run(load(s.url, clients, runs, n_tri))
        peak = s.status("VmHWM")
        time.sleep(3)  # grace 1 s, then the release
        end = s.status("VmRSS")
    finally:
        s.stop()
        os.environ.pop("FABFLOW_MALLOC_TUNING", None)
    mib = 2**20
    return {"start": start / mib, "peak": peak / mib, "end": end / mib}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--triangles", type=int, default=200_000)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        graphs = Path(d)
        for name, text in GRAPHS.items():
            (graphs / name).write_text(text)
        print(f"{a.clients} clients x {a.runs} runs of a {a.triangles}-triangle mesh "
              "(each result cached in its session), grace 1 s")
        rows = {}
        for tuning in (False, True):
            r = rows[tuning] = measure(tuning, a.clients, a.runs, a.triangles, graphs)
            label = "with allocator tuning   " if tuning else "without (baseline)      "
            print(f"  {label} RSS start {r['start']:7.1f} MiB  peak {r['peak']:7.1f} MiB  "
                  f"end {r['end']:7.1f} MiB  (end - start {r['end'] - r['start']:+7.1f} MiB)")
        base = rows[False]["end"] - rows[False]["start"]
        tuned = rows[True]["end"] - rows[True]["start"]
        print(f"  memory kept after the release: {base:.1f} MiB -> {tuned:.1f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
