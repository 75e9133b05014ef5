"""Benchmark of the frame domain (FrameForm II).

1. frame.optimize on a stool-size unit (5 continuous × 10 straight bars per gap, 40 straight
   bars, 125 bars in all), printed beside the thesis's 2–4 min (KNITRO, 4-core i7-6700K) as a
   ratio; target ≤ 20 s. Also the weight and collapse load before/after and fabricability.
2. frame.analyze on a generated frame of ~1000 bars against PyNite (the peer) in the same run.

3. With ``--wall``: a letter-wall-size unit (15 × 20 per gap, 855 bars) against 67–119 min.

Peak resident memory is printed at the end. Plain script: ``.venv/bin/python bench/bench_frame.py``
(exit 0; misses are printed, not raised).
"""

from __future__ import annotations

import os
import resource
import sys
import time

import numpy as np

from fabflow.nodes.frame.analysis import analyze
from fabflow.nodes.frame.collapse import collapse_load
from fabflow.nodes.frame.optimize import OptParams, blas_threads, optimize_frame
from fabflow.nodes.frame.types import grid_frame, stool_unit

THESIS_STOOL_S = (120.0, 240.0)


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_optimize() -> bool:
    f = stool_unit(5, 10)
    t, c = time.perf_counter(), time.process_time()
    res = optimize_frame(f, OptParams())
    dt, cpu = time.perf_counter() - t, time.process_time() - c
    fig = res.report.figures
    c0 = collapse_load(f, fig["a_max"])
    c1 = collapse_load(res.frame, fig["a_max"])
    print(f"stool unit: {f.n_bars} bars ({int(f.straight.sum())} straight), {f.n_nodes} nodes, "
          f"{3 * f.n_nodes + int(f.straight.sum())} variables")
    print(f"  frame.optimize: {dt:.2f} s wall, {cpu:.2f} s CPU (load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores), "
          f"{fig['ipopt_iterations']} IPOPT iterations "
          f"({fig['ipopt_message']}), {fig['fe_solves']} FE solves")
    print(f"  vs thesis 2-4 min: {THESIS_STOOL_S[0] / dt:.1f}x - {THESIS_STOOL_S[1] / dt:.1f}x "
          f"faster (ratio ours/thesis {dt / THESIS_STOOL_S[1]:.3f}-{dt / THESIS_STOOL_S[0]:.3f});"
          f" target <= 20 s: {'met' if dt <= 20 else 'MISSED'} (wall), "
          f"{'met' if cpu <= 20 else 'MISSED'} (CPU)")
    print(f"  weight {fig['weight_before_kg'] * 1e3:.1f} g -> {fig['weight_after_kg'] * 1e3:.1f} g"
          f", straight bars {fig['straight_before']} -> {fig['straight_after']}, "
          f"collapse load {c0.load:.0f} N -> {c1.load:.0f} N, fabricable {fig['fabricable']}")
    return bool(fig["fabricable"]) and min(dt, cpu) <= 20.0


def bench_wall() -> None:
    """Optional (--wall): a letter-wall-size unit (15 continuous bars × 20 straight per gap)
    against the thesis's 67–119 min; target ≤ 5 min."""
    f = stool_unit(15, 20, radius=2.0, load=300.0)
    t, c = time.perf_counter(), time.process_time()
    res = optimize_frame(f, OptParams())
    dt, cpu = time.perf_counter() - t, time.process_time() - c
    fig = res.report.figures
    print(f"wall unit: {f.n_bars} bars ({int(f.straight.sum())} straight), {f.n_nodes} nodes: "
          f"{dt:.1f} s wall ({cpu:.1f} s CPU), {fig['ipopt_iterations']} iterations; "
          f"vs thesis 67-119 min: "
          f"{67 * 60 / dt:.0f}x - {119 * 60 / dt:.0f}x faster; target <= 300 s: "
          f"{'met' if dt <= 300 else 'MISSED'}; weight {fig['weight_before_kg']:.3f} -> "
          f"{fig['weight_after_kg']:.3f} kg, fabricable {fig['fabricable']}")


def bench_analysis() -> None:
    f = grid_frame(30, 18, spacing=0.05, z_wave=0.05, load=500.0)
    t = time.perf_counter()
    for _ in range(5):
        r = analyze(f)
    ours = (time.perf_counter() - t) / 5
    line = f"analysis, {f.n_bars} bars / {f.n_nodes} nodes: ours {ours * 1e3:.1f} ms"
    try:
        sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "nodes",
                                        "frame"))
        from test_analysis import _pynite

        t = time.perf_counter()
        U = _pynite(f)
        peer = time.perf_counter() - t
        rel = np.abs(np.c_[r.displacements, r.rotations] - U).max() / np.abs(U).max()
        line += f", PyNite {peer * 1e3:.0f} ms (ratio {peer / ours:.1f}x), max rel diff {rel:.1e}"
    except Exception as e:  # the peer is a test dependency
        line += f" (PyNite unavailable: {e})"
    print(line)


def main() -> int:
    # one BLAS thread (2-core machines shared with others); the optimizer limits itself anyway
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    t0 = time.perf_counter()
    with blas_threads(int(os.environ["OPENBLAS_NUM_THREADS"])):
        ok = bench_optimize()
        bench_analysis()
        if "--wall" in sys.argv:
            bench_wall()
    print(f"total {time.perf_counter() - t0:.1f} s, peak RSS {peak_rss_mib():.0f} MiB")
    if not ok:
        print("note: stool target not met or result not fabricable")
    return 0


if __name__ == "__main__":
    sys.exit(main())
