"""Benchmark of FrameForm II on real units (frame.unit_loads -> frame.optimize).

1. The three stool units (FrameForm I pipeline of graphs/frameform_stool.yaml, 1500 N on the
   top ring) optimized one after the other (serial executor) and in parallel (process executor,
   one worker per unit), in the same run; target speed-up >= 1.7x.
2. The letter wall (graphs/frameform_wall.yaml's single unit, 300 N, letter S as the artistic
   target, topology fixed): time against the thesis's 67-119 min (target <= 5 min), peak RSS
   (target < 2 GiB).
3. The 2x2 decomposition of the bulged wall (4 units in parallel) against one global
   optimization of the whole wall: runtime and final weight / max stress ratio / collapse load
   (the thesis: 10 min against 91 min).

The machine is shared (other engineers' test runs): wall time, CPU time (this process plus its
children) and the load average are printed together. Plain script:
``.venv/bin/python bench/bench_frame_units.py`` (exit 0; misses are printed, not raised).
Optimizer settings: those of graphs/frameform_optimize.yaml (keep_collapse, stress_screen 0.97,
fixed_topology, max_iter 150).
"""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from fabflow.engine.graph import load_graph
from fabflow.engine.registry import default_registry
from fabflow.engine.run import Engine
from fabflow.nodes.frame.collapse import collapse_load
from fabflow.nodes.frame.optimize import blas_threads
from fabflow.nodes.frame.unit_loads import reassemble, unit_loads

GRAPHS = Path(__file__).resolve().parents[1] / "graphs"
OPT = {"keep_collapse": True, "stress_screen": 0.97, "fixed_topology": True, "max_iter": 150}
GIB = 1024**3



def cpu_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def peak_rss() -> tuple[float, float]:
    """(this process, largest child) peak resident memory in bytes."""
    return (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0,
            resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024.0)


def load() -> str:
    a = os.getloadavg()
    return f"load average {a[0]:.1f}/{a[1]:.1f} on {os.cpu_count()} cores"


def run_graph(path, executor="serial", workers=None, **inputs):
    reg = default_registry()
    g = load_graph(path, reg)
    t, c = time.perf_counter(), cpu_s()
    res = Engine(reg).run(g, inputs=inputs, executor=executor, workers=workers)
    dt, dc = time.perf_counter() - t, cpu_s() - c
    if not res.ok:
        raise SystemExit({k: s.error for k, s in res.status.items() if s.error})
    return res.outputs, dt, dc


def opt_graph(tmp: Path, extra: dict | None = None, art: bool = False) -> Path:
    """frame.optimize mapped over a list of loaded unit frames (optional target/letter)."""
    params = {**OPT, **(extra or {})}
    nodes = {"opt": {"type": "frame.optimize", "in": {"frame": "$frames", "target": "$target"},
                     "params": params}}
    inputs = {"frames": {"type": "list"}, "target": {"type": "Mesh"}}
    if art:
        inputs["letter"] = {"type": "str", "default": "S"}
        nodes["letter_field"] = {"type": "field.texture", "in": {"mesh": "$target"},
                                 "params": {"letter": "$letter"}}
        nodes["opt"]["in"]["art_field"] = "letter_field"
    g = {"fabflow": 1, "name": "bench-opt", "inputs": inputs, "nodes": nodes,
         "outputs": {"frame": "opt.frame", "report": "opt.report"}}
    p = tmp / f"opt_{len(list(tmp.iterdir()))}.yaml"
    p.write_text(yaml.safe_dump(g))
    return p


def summary(units, opt_frames, reports) -> list[str]:
    rows = []
    for u, o, r in zip(units, opt_frames, reports, strict=True):
        f = r.figures
        c0, c1 = collapse_load(u), collapse_load(o)
        rows.append(f"    {u.name}: {u.n_bars} bars, weight {u.weight():.3f} -> {o.weight():.3f}"
                    f" kg, collapse {c0.load:.0f} -> {c1.load:.0f} N, max stress ratio "
                    f"{f.get('max_stress_ratio', float('nan')):.3g}, {f['ipopt_iterations']} "
                    f"it, {f['time_s']:.1f} s, fabricable {f['fabricable']}")
    return rows


def main() -> int:
    # one BLAS/OpenMP thread here and in the worker processes, which inherit the environment
    # (2-core machines shared with others)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    with blas_threads(int(os.environ["OPENBLAS_NUM_THREADS"])):
        return _main()


def _main() -> int:
    from fabflow.nodes.mesh.primitives import make_primitive

    tmp = Path(tempfile.mkdtemp(prefix="bench_units_"))
    ok = True
    print(f"start: {load()}")
    # 1. stool units: serial vs process executor
    out, dt, _ = run_graph(GRAPHS / "frameform_stool.yaml")
    ul = unit_loads(out["frames"], [0.0, 0.0, -1500.0])
    stool = make_primitive("stool", resolution=64)
    print(f"stool: FrameForm I {dt:.1f} s, {len(ul.units)} units "
          f"({', '.join(str(u.n_bars) for u in ul.units)} bars), unit_loads bar-force error "
          f"{ul.report.figures['max_bar_force_rel_error']:.1e}")
    g = opt_graph(tmp)
    # a process pool started (and its workers' imports done) before the timing: the pool is
    # the executor's fixed cost, not the units'; serial and parallel runs alternate twice and
    # the faster of each pair counts (the machine is shared)
    from fabflow.engine.executors import make_executor

    # one worker per unit: three CPU-bound workers share the 2 cores (makespan about the total
    # CPU time / 2), where 2 workers leave the third unit for a second round (at best 1.5x for
    # three equal units)
    pool = make_executor("process", len(ul.units))
    run_graph(g, pool, frames=ul.units[:2], target=stool)  # warm-up (also fills no cache:
    # every run below uses a fresh Engine)
    best_s = best_p = None
    for _ in range(2):
        o_s, t_s, c_s = run_graph(g, "serial", frames=ul.units, target=stool)
        print(f"  one after the other (serial): {t_s:.1f} s wall, {c_s:.1f} s CPU, {load()}")
        o_p, t_p, _ = run_graph(g, pool, frames=ul.units, target=stool)
        print(f"  in parallel (process executor, {len(ul.units)} workers): {t_p:.1f} s wall, "
              f"{load()}")
        if best_s is None or t_s < best_s[1]:
            best_s = (o_s, t_s)
        if best_p is None or t_p < best_p[1]:
            best_p = (o_p, t_p)
    pool.shutdown()
    (o_s, t_s), (o_p, t_p) = best_s, best_p
    print("  serial results:")
    print("\n".join(summary(ul.units, o_s["frame"], o_s["report"])))
    print("  parallel results (same IPOPT iterates; times are per unit inside a worker):")
    print("\n".join(summary(ul.units, o_p["frame"], o_p["report"])))
    sp = t_s / t_p
    times = [r.figures["time_s"] for r in o_s["report"]]
    per_unit = sum(times)
    ideal = per_unit / max(per_unit / (os.cpu_count() or 1), max(times))
    print(f"  speed-up (best of 2 each) {sp:.2f}x (target >= 1.7x: "
          f"{'met' if sp >= 1.7 else 'MISSED'}); best possible on {os.cpu_count()} free cores "
          f"with unit times {', '.join(f'{t:.1f}' for t in times)} s: {ideal:.2f}x")
    ok &= sp >= 1.7
    # 2. letter wall
    wall = make_primitive("wall", resolution=90)
    out, dt, _ = run_graph(GRAPHS / "frameform_wall.yaml", surface=wall)
    wl = unit_loads(out["frames"], [0.0, 0.0, -300.0])
    (wu,) = wl.units
    print(f"letter wall: FrameForm I {dt:.1f} s, one unit: {wu.n_bars} bars "
          f"({int(wu.straight.sum())} straight), {len(wu.chains)} continuous bars, "
          f"{wu.n_nodes} nodes")
    gl = opt_graph(tmp, {"w_art": 1.0, "reach_box": [2.0, 2.0, 2.0]}, art=True)
    o_l, t_l, c_l = run_graph(gl, "process", 1, frames=wl.units, target=wall, letter="S")
    rss = max(peak_rss())
    print(f"  letter S: {t_l:.1f} s wall ({t_l / 60:.2f} min), {c_l:.1f} s CPU, {load()}")
    print("\n".join(summary(wl.units, o_l["frame"], o_l["report"])))
    print(f"  vs thesis 67-119 min: ratio ours/thesis {t_l / (119 * 60):.4f}-"
          f"{t_l / (67 * 60):.4f} ({67 * 60 / t_l:.0f}x-{119 * 60 / t_l:.0f}x faster); target "
          f"<= 5 min: {'met' if t_l <= 300 else 'MISSED'}")
    print(f"  peak RSS {rss / GIB:.2f} GiB (largest of this process and its workers; target "
          f"< 2 GiB: {'met' if rss < 2 * GIB else 'MISSED'})")
    ok &= t_l <= 300 and rss < 2 * GIB
    # 3. 2x2 units against one global optimization
    out4, dt4, _ = run_graph(GRAPHS / "frameform_wall_2x2.yaml", surface=wall)
    u4 = unit_loads(out4["frames"], [0.0, 0.0, -300.0])
    print(f"2x2 wall: FrameForm I {dt4:.1f} s, {len(u4.units)} units "
          f"({', '.join(str(u.n_bars) for u in u4.units)} bars)")
    g4 = opt_graph(tmp)
    o4, t4, c4 = run_graph(g4, "process", len(u4.units), frames=u4.units, target=wall)
    print(f"  2x2 units in parallel: {t4:.1f} s wall, {c4:.1f} s CPU, {load()}")
    print("\n".join(summary(u4.units, o4["frame"], o4["report"])))
    w4 = reassemble(o4["frame"])
    w40 = u4.whole
    gg = opt_graph(tmp, {"reach_box": [2.0, 2.0, 2.0]})
    og, tg, cg = run_graph(gg, "process", 1, frames=wl.units, target=wall)
    print(f"  global (one unit): {tg:.1f} s wall, {cg:.1f} s CPU, {load()}")
    print("\n".join(summary(wl.units, og["frame"], og["report"])))
    from fabflow.nodes.frame.analysis import analyze

    def whole_fig(fr):
        r = analyze(fr)
        return (fr.weight(), float(np.abs(r.axial_stress).max() / fr.material["sigma_yield"]),
                collapse_load(fr).load)

    a0, a1 = whole_fig(w40), whole_fig(w4)
    b0, b1 = whole_fig(wl.whole), whole_fig(og["frame"][0])
    print(f"  2x2 reassembled: weight {a0[0]:.2f} -> {a1[0]:.2f} kg, max stress ratio "
          f"{a0[1]:.4f} -> {a1[1]:.4f}, collapse {a0[2]:.0f} -> {a1[2]:.0f} N")
    print(f"  global:          weight {b0[0]:.2f} -> {b1[0]:.2f} kg, max stress ratio "
          f"{b0[1]:.4f} -> {b1[1]:.4f}, collapse {b0[2]:.0f} -> {b1[2]:.0f} N")
    print(f"  runtime 2x2 / global = {t4 / tg:.2f} (thesis 10 / 91 min = {10 / 91:.2f})")
    rss = max(peak_rss())
    print(f"peak RSS {rss / GIB:.2f} GiB; end: {load()}")
    print("all targets met" if ok else "some targets MISSED (see above)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
