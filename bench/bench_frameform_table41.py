"""FrameForm against the thesis's Table 4.1 (issue #13): for the stool and the table, with the
current dense grids and with the thesis's grids (and the letter walls S and I when their graphs
exist), run the whole example graph (FrameForm I, frame.size_rebar, frame.topology where the
graph uses it, frame.unit_loads, frame.optimize per unit, frame.prune, collapse loads) and print

- grid per unit (continuous bars x straight bars),
- weight: initial (4.5 mm B500A) -> sized -> optimized and pruned (kg),
- straight bars removed (by frame.topology on the whole, by frame.optimize per unit, by
  frame.prune) and the weight they saved,
- the whole structure's collapse load factors on the design load by criterion (combined first
  yield, member buckling, global buckling, governing, and the thesis's axial-only one): initial
  -> final,
- IPOPT status, iterations and time per unit (and the KKT error at the stop),

beside the thesis's row (Ma's dissertation, Table 4.1, as cited in issue #13: stool 5 x 10,
table 4 x 17 plus branches, S 15 x 19, I 15 x 21; w_sparse 2.5-4.4; 2-19 min per unit).

Plain script: ``.venv/bin/python -m bench.bench_frameform_table41 [names...]`` (default: all
of stool, stool_thesis, table, table_thesis, S, I; ``crossing`` adds the crossing-KS ratio);
exit 0, misses printed. The machine is shared: the load average is printed with the times.
At the end one markdown row per case (the README's table).

``crossing``: the letter wall S's frame (FrameForm I only, the graph's 5 cm move limit) as an
optimization problem twice in one process: the crossing candidates farther than
2√3·crossing_near from touching in one KS row (the default, crossing_near 1 cm) against a
row each (crossing_near = the move limit); printed: rows, the time of one constraint and
Jacobian evaluation and of an IPOPT run with max_iter 1 (set-up, start point and one iteration,
the KKT factorizations included) and their ratios.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from fabflow.engine.graph import load_graph, parse_graph
from fabflow.engine.registry import default_registry
from fabflow.engine.run import Engine
from fabflow.nodes.frame.collapse import collapse_load
from fabflow.nodes.frame.optimize import FrameProblem, OptParams, blas_threads
from fabflow.nodes.frame.unit_loads import unit_loads

GRAPHS = Path(__file__).resolve().parents[1] / "graphs"
#: name -> (graph, design force (N), thesis row as cited in issue #13)
CASES = {
    "stool": ("frameform_stool.yaml", [0.0, 0.0, -1500.0], "thesis: 5 x 10 per unit, 2-19 min"),
    "stool_thesis": ("frameform_stool_thesis.yaml", [0.0, 0.0, -1500.0],
                     "thesis: 5 x 10 per unit, 2-19 min"),
    "table": ("frameform_table.yaml", [0.0, 0.0, -1500.0],
              "thesis: 4 x 17 + branches per unit, 2-19 min"),
    "table_thesis": ("frameform_table_thesis.yaml", [0.0, 0.0, -1500.0],
                     "thesis: 4 x 17 + branches per unit, 2-19 min"),
    "S": ("frameform_wall_letter_S.yaml", [0.0, 0.0, -300.0], "thesis: 15 x 19, 67-119 min"),
    "I": ("frameform_wall_letter_I.yaml", [0.0, 0.0, -300.0], "thesis: 15 x 21, 67-119 min"),
}
CRITERIA = (("factor_yield", "yield"), ("factor_member_buckling", "member buckling"),
            ("factor_global_buckling", "global buckling"), ("factor", "governing"),
            ("factor_axial", "axial (thesis)"))



def load() -> str:
    a = os.getloadavg()
    return f"load {a[0]:.1f}/{a[1]:.1f} on {os.cpu_count()} cores"


def _f(c, key) -> str:
    v = getattr(c, key, float("nan"))
    return "inf" if v == float("inf") else f"{v:.3g}"


ROWS: list[str] = []  # markdown rows of the cases run


def run_case(name: str, executor: str) -> list[str]:
    graph, force, thesis = CASES[name]
    path = GRAPHS / graph
    if not path.exists():
        return [f"{name}: {graph} not found (skipped)"]
    reg = default_registry()
    g = load_graph(path, reg)
    t0 = time.perf_counter()
    res = Engine(reg).run(g, executor=executor, workers=3)
    dt = time.perf_counter() - t0
    if not res.ok:
        return [f"{name}: FAILED {({k: s.error for k, s in res.status.items() if s.error})}"]
    out = res.outputs
    frames = out["frames"]
    grid = ", ".join(f"{len(f.chains)} x {int(f.straight.sum())}" for f in frames)
    w0 = sum(f.weight() for f in frames)
    c0 = collapse_load(unit_loads(frames, force).whole)
    c1 = collapse_load(out["whole_optimized"])
    sz = out.get("sizing")
    pr = out.get("pruning")
    tp = out.get("topology")
    sf = sz.figures if sz is not None else {}
    pf = pr.figures if pr is not None else {}
    tf = tp.figures if tp is not None and tp.figures.get("enabled") else {}
    w1 = sum(f.weight() for f in out["optimized"])
    by_opt = [int(r.figures.get("removed_bars", 0) or 0) for r in out["report"]]
    by_whole = int(tf.get("removed_bars", 0))
    lines = [f"{name} ({graph}, {dt:.0f} s in all, {load()}); {thesis}",
             f"  grid per unit (continuous x straight): {grid}",
             f"  rebar: {sf.get('diameters_mm', '?')} mm ({sf.get('message', '')})",
             f"  weight: {w0:.3f} kg initial -> {sf.get('weight_after_kg', w0):.3f} kg sized -> "
             f"{w1:.3f} kg optimized and pruned",
             f"  straight bars removed by the optimization (sparsity term, areas below "
             f"area_threshold): {sum(by_opt)} (per unit {by_opt})",
             f"  straight bars removed by frame.topology (IPOPT on the whole's areas): "
             f"{tf.get('removed_bars', 0)} of {tf.get('candidates', '-')} (per unit "
             f"{tf.get('removed_per_unit', [])}, per pass {tf.get('removed_per_pass', [])}), "
             f"{tf.get('weight_before_kg', 0.0):.3f} -> {tf.get('weight_after_kg', 0.0):.3f} kg, "
             f"whole factor {tf.get('factor_before', float('nan')):.3g} -> "
             f"{tf.get('factor_after', float('nan')):.3g}; IPOPT status "
             f"{tf.get('ipopt_status', [])} after {tf.get('ipopt_iterations', [])} iterations, "
             f"{tf.get('time_s', 0.0):.1f} s",
             f"  straight bars removed by frame.prune afterwards: {pf.get('removed_bars', 0)} "
             f"(per unit {pf.get('removed_per_unit', [])}, of {pf.get('candidates', '?')}), "
             f"weight saved {pf.get('weight_saved_kg', 0.0):.3f} kg"]
    lines.append("  whole collapse factor on the design load, initial -> final: " + "; ".join(
        f"{lab} {_f(c0, k)} -> {_f(c1, k)}" for k, lab in CRITERIA)
        + f" (governing mode {c0.mode} -> {c1.mode})")
    ipopt = []
    for i, r in enumerate(out["report"]):
        f = r.figures
        o = out["optimization"][i].figures if "optimization" in out else {}
        stages = ""
        if o.get("staged"):
            stages = " = " + " + ".join(
                f"{st} {o.get(st + '_ipopt_iterations')} it ({o.get(st + '_ipopt_status')}, "
                f"{o.get(st + '_time_s', float('nan')):.1f} s, dual inf "
                f"{o.get(st + '_kkt_dual_inf', float('nan')):.2g})" for st in ("areas", "shape"))
        lines.append(f"  unit {i}: IPOPT status {f.get('ipopt_status')} "
                     f"({f.get('ipopt_message', '')}) after "
                     f"{f.get('ipopt_iterations')} iterations{stages}, "
                     f"{f.get('time_s', float('nan')):.1f}"
                     f" s ({f.get('time_s', float('nan')) / 60:.2f} min; thesis 2-19 min); KKT "
                     f"at the stop: dual inf {o.get('kkt_dual_inf', float('nan')):.2g}, "
                     f"constraint viol {o.get('kkt_constr_viol', float('nan')):.2g}")
        ipopt.append(f"{f.get('ipopt_status')}/{f.get('ipopt_iterations')} it/"
                     f"{f.get('time_s', float('nan')):.0f} s")
    checks = out.get("optimized_checks") or []
    ok = all(all(c["passed"] for c in ch.checks.values()) for ch in checks)
    lines.append(f"  frame.check of every optimized unit: {'passed' if ok else 'FAILED'}; holds "
                 f"1.5 x the design load: {'yes' if c1.factor >= 1.5 else 'NO'}")
    factors = "; ".join(f"{_f(c0, k)} → {_f(c1, k)}" for k, _ in CRITERIA)
    ROWS.append(f"| `{graph}` | {grid} | {w0:.3f} → {sf.get('weight_after_kg', w0):.3f} → "
                f"{w1:.3f} | {by_whole + sum(by_opt)} by the optimizer "
                f"({by_whole} on the whole, {sum(by_opt)} per unit) + "
                f"{pf.get('removed_bars', 0)} by "
                f"frame.prune ({pf.get('weight_saved_kg', 0.0):.3f} kg) | {factors} | "
                f"{', '.join(ipopt)} (status/iterations/time per unit) | "
                f"{'passes' if ok else 'FAILS'} | {dt:.0f} s, {load()} | {thesis} |")
    return lines


def crossing_ratio(letter: str = "S") -> list[str]:
    """The far crossing pairs in one KS row against a row each, on the letter wall's frame."""
    path = GRAPHS / f"frameform_wall_letter_{letter}.yaml"
    if not path.exists():
        return [f"crossing: {path.name} not found (skipped)"]
    doc = yaml.safe_load(path.read_text())
    keep = ("supports", "loads", "fem", "stripes", "decompose", "parameterize", "initialize")
    doc["nodes"] = {k: v for k, v in doc["nodes"].items() if k in keep}
    doc["outputs"] = {"frames": "initialize"}
    reg = default_registry()
    res = Engine(reg).run(parse_graph(yaml.safe_dump(doc), str(path), GRAPHS, reg),
                          executor="serial")
    if not res.ok:
        return [f"crossing: FAILED {({k: s.error for k, s in res.status.items() if s.error})}"]
    frame = unit_loads(res.outputs["frames"], [0.0, 0.0, -300.0]).units[0]
    move = float(doc["inputs"]["move_limit"]["default"])
    out, times = [], {}
    for label, near in (("one KS row", 0.01), ("a row each", move)):
        prm = OptParams(move_limit=move, crossing_near=near, fixed_topology=True,
                        load_factor=1.5, max_iter=1)
        t = time.perf_counter()
        pr = FrameProblem(frame, prm)
        t_setup = time.perf_counter() - t
        z = pr.z0 + 1e-3 * np.random.default_rng(0).uniform(-1, 1, pr.n) * (pr.ub > pr.lb)
        t = time.perf_counter()
        pr.constraints(z)
        pr.jacobian(z)
        t_eval = time.perf_counter() - t
        t = time.perf_counter()
        pr.solve()  # max_iter 1: IPOPT's set-up, the start point and one iteration
        t_iter = time.perf_counter() - t
        n_cross = pr.fab.slices["crossing"].stop - pr.fab.slices["crossing"].start
        times[label] = (t_eval, t_iter)
        out.append(f"  {label}: {n_cross} crossing rows (+{pr.m_xks} KS), {pr.m} rows in all; "
                   f"set-up {t_setup:.1f} s, constraints + Jacobian {t_eval:.2f} s, IPOPT with "
                   f"max_iter 1 {t_iter:.1f} s")
    (e1, i1), (e0, i0) = times["one KS row"], times["a row each"]
    return ([f"crossing KS row on wall {letter} ({frame.n_nodes} nodes, {frame.n_bars} bars, "
             f"move limit {move} m; {load()}):"] + out
            + [f"  ratio a row each / one KS row: constraints + Jacobian {e0 / e1:.1f}x, "
               f"IPOPT with max_iter 1 {i0 / i1:.1f}x"])


def main() -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    names = [n for n in sys.argv[1:] if n != "--only"] or list(CASES)
    executor = os.environ.get("FABFLOW_BENCH_EXECUTOR", "process")
    with blas_threads(1):
        for n in names:
            if n == "crossing":
                print("\n".join(crossing_ratio()), flush=True)
                continue
            if n not in CASES:
                print(f"unknown case {n}: one of {', '.join(CASES)}, crossing")
                continue
            print("\n".join(run_case(n, executor)), flush=True)
    if ROWS:
        print("\n| graph | grid per unit | weight (kg) initial → sized → final | straight bars "
              "removed | whole collapse factors initial → final: " + "; ".join(
                  lab for _, lab in CRITERIA) + " | IPOPT per unit | frame.check | run | "
              "thesis (Table 4.1) |")
        print("| --- " * 9 + "|")
        print("\n".join(ROWS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
