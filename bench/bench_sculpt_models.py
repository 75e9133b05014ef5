"""Benchmark: whole sculptures of the example graphs, per model beside the thesis's Table 5.1.

Per model: patches planned / refused (the planner's fallbacks tried first), trajectory points
per patch, coverage within 1 mm / 2 mm of the carved surface (whole model), RMS and Hausdorff
deviation, planning time and fabrication time (the trajectory's time stamps), and the
thesis's row beside it (RobotSculptor, Table 5.1: 3-9 patches, 334-624 trajectory points per
patch, optimisation 1 h 21 min - 5 h 33 min per model on a 3.4 GHz i7-3770).

    .venv/bin/python -m bench.bench_sculpt_models [--models torso face6 eye mobius] [--stride 3]
    .venv/bin/python -m bench.bench_sculpt_models --quick   # relief, 2 patches, stride 3
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from pathlib import Path

import numpy as np

from fabflow.engine.graph import load_graph
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine

REPO = Path(__file__).resolve().parents[1]
MODULES = ("fabflow.nodes.mesh.nodes", "fabflow.nodes.field.nodes", "fabflow.nodes.sculpt.nodes")
#: graph, every patch in planning order (None: the graph's default, e.g. the relief's designer
#: order or the bust's "auto"), the thesis's patch count (Table 5.1; None: not a thesis
#: model), the bench's default stride (0: the graph's own, with its max_samples cap)
MODELS = {"relief": ("sculpt_relief.yaml", None, None, 0),
          "bust": ("sculpt_bust.yaml", None, None, 0),
          "torso": ("sculpt_torso.yaml", [0, 1, 2, 3, 4], 5, 0),
          "face6": ("sculpt_face.yaml", [0, 1, 2, 3, 4, 5], 6, 0),
          "face7": ("sculpt_face_7.yaml", [0, 1, 2, 3, 4, 5, 6], 7, 0),
          "face9": ("sculpt_face_9.yaml", [0, 1, 2, 3, 4, 5, 6, 7, 8], 9, 0),
          "eye": ("sculpt_eye.yaml", [0, 1, 2], 3, 0),
          "mobius": ("sculpt_mobius.yaml", [0, 1, 2, 3, 4, 5, 6, 7], 8, 0)}
THESIS = {"patches": "3-9", "points_per_patch": "334-624",
          "optimisation": "1 h 21 min - 5 h 33 min per model"}


def run_model(name: str, patches: list | None, stride: int | None, voxel: float | None,
              max_samples: int | None = None, keep: dict | None = None) -> dict:
    """Run the model's graph planning ``patches``; stride / max_samples None: the graph's
    defaults. ``keep``: a dict that receives the graph's outputs (for checks on the same run)."""
    graph = MODELS[name][0]
    reg = Registry()
    for m in MODULES:
        reg.add_module(m)
    inputs: dict = {} if patches is None else {"plan_patches": patches}
    if stride:
        inputs["plan_stride"] = stride
    if max_samples is not None:
        inputs["plan_max_samples"] = max_samples
    if voxel:
        inputs["sim_voxel"] = voxel
    t0 = time.perf_counter()
    res = Engine(reg).run(load_graph(str(REPO / "graphs" / graph), reg), inputs=inputs,
                          executor="serial",
                          outputs=["plan_reports", "report", "simulate_report", "trajectory",
                                   "carved", "target", "program", "patch_deviation",
                                   "plan_trajectories"])
    wall = time.perf_counter() - t0
    bad = {k: s.error for k, s in res.status.items() if s.state == "failed"}
    if not res.ok:
        raise SystemExit(f"{name}: failed: {bad}")
    out = res.outputs
    if keep is not None:
        keep.update(out)
    plans, sim, traj = out["plan_reports"], out["simulate_report"].figures, out["trajectory"]
    from fabflow.nodes.sculpt.simulate import deviation

    sim = dict(sim)
    cv, tg = out["carved"], out["target"]
    sim["coverage_2mm"] = deviation(cv.vertices, cv.faces, tg.vertices, tg.faces,
                                    coverage_tol=0.002)["coverage"]
    # the carvable surface (the target within half a tool width of the planned patches'
    # poses, refused toolpaths' included): sculpt.patch_deviation, the same for every patch
    pd = out["patch_deviation"][0].figures if len(out["patch_deviation"]) else {}
    sim.update({k: v for k, v in pd.items() if k.startswith("carvable_")})
    order = [int(t.attrs.get("patch", k)) for k, t in enumerate(out["plan_trajectories"])]
    refused = {order[k]: p.checks["no_refused_paths"]["paths"]
               for k, p in enumerate(plans) if not p.checks.get("no_refused_paths",
                                                                {"passed": True})["passed"]}
    ver = out["program"].verification
    export = {int(v["patch"]): ("exported" if v["passed"] else "refused: "
                                + "; ".join(v["reasons"])) for v in ver.get("patches", [])}
    return {"model": name, "graph": graph, "thesis_patches": MODELS[name][2], "order": order,
            "patches": len(plans),
            "patches_fully_planned": len(plans) - len(refused), "refused_paths": refused,
            "export": export, "patches_exported": sum(v == "exported" for v in export.values()),
            "cut_points_per_patch": [int(p.figures["cut_samples"]) for p in plans],
            "points_per_patch": [int(p.figures["samples"]) for p in plans],
            "blades": [p.figures.get("blade", "bottom") for p in plans],
            "scallop_mm": [1e3 * float(p.figures.get("scallop_height", np.nan)) for p in plans],
            "scallop_rms_mm": [1e3 * float(p.figures.get("scallop_rms", np.nan)) for p in plans],
            "path_spacing_mm": [1e3 * float(p.figures.get("path_spacing_median", np.nan))
                                for p in plans],
            "plan_s_per_patch": [float(p.figures["time_total"]) for p in plans],
            "plan_s": float(sum(p.figures["time_total"] for p in plans)), "wall_s": wall,
            "planner_s_per_patch": [float(p.figures.get("time_with_fallbacks",
                                                        p.figures["time_total"]))
                                    for p in plans],
            "fallbacks": [list(p.figures.get("fallbacks", [])) for p in plans],
            "fallback_attempts": [int(p.figures.get("fallback_attempts", 0)) for p in plans],
            "fallback_budget": max([int(p.figures.get("fallback_budget", 0)) for p in plans],
                                   default=0),
            "node_s": {k: round(s.seconds, 1) for k, s in res.status.items()
                       if s.seconds >= 1.0},
            "load_avg": [round(x, 1) for x in os.getloadavg()],
            "fabrication_s": float(ver.get("duration_s", traj.times[-1] if len(traj) else 0)),
            "unsafe_samples": int((~traj.safe).sum()),
            "sim": {k: sim[k] for k in sim if np.isscalar(sim[k])}}


def print_model(r: dict) -> None:
    s = r["sim"]
    tp = r["thesis_patches"]
    thesis = f"thesis: {tp} patches, " if tp else "not a thesis model; thesis: "
    print(f"\n{r['model']} ({r['graph']}): {r['patches']} patches ({thesis}"
          f"{THESIS['points_per_patch']} points per patch, {THESIS['optimisation']})")
    print(f"  patches in planning order {r['order']}; planned: "
          f"{r['patches_fully_planned']} fully, refused paths "
          f"{r['refused_paths'] or 'none'}; blades {r['blades']}")
    print(f"  export (sculpt.urscript re-verification): {r['patches_exported']} of "
          f"{len(r['export'])} patches in the program; "
          + "; ".join(f"patch {k} {v}" for k, v in r["export"].items() if v != "exported"))
    print(f"  trajectory points per patch {r['points_per_patch']} (cut "
          f"{r['cut_points_per_patch']}; thesis 334-624)")
    print(f"  planning {r['plan_s'] / 60:.1f} min (wall {r['wall_s'] / 60:.1f} min; thesis "
          f"81-333 min per model), fabrication {r['fabrication_s'] / 60:.1f} min (URScript "
          f"timing), unsafe samples {r['unsafe_samples']}")
    print("  carved surface: " + ", ".join(f"{k} {v:.4g}" for k, v in sorted(s.items())))
    print(f"  physical floor (scallops of the loop's profile at the measured path spacing "
          f"{np.round(r['path_spacing_mm'], 1).tolist()} mm): height "
          f"{np.round(r['scallop_mm'], 2).tolist()} mm, RMS "
          f"{np.round(r['scallop_rms_mm'], 2).tolist()} mm per patch")
    print(f"  planning per patch {np.round(r['plan_s_per_patch'], 0).tolist()} s (the kept "
          f"plans); with every fallback attempt "
          f"{np.round(r['planner_s_per_patch'], 0).tolist()} s, "
          f"{sum(r['planner_s_per_patch']) / 60:.1f} min in all; fallback attempts per patch "
          f"{r['fallback_attempts']} (budget {r['fallback_budget']})")
    print(f"  wall time per node (>= 1 s): {r['node_s']}; load average {r['load_avg']}")
    for k, fb in enumerate(r["fallbacks"]):
        print(f"  planner attempts, patch {r['order'][k]}: " + "; ".join(fb))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    ap.add_argument("--stride", type=int, default=None,
                    help="default: each graph's own (plan_stride, with its plan_max_samples cap)")
    ap.add_argument("--max-samples", type=int, default=None,
                    help="per patch sample cap (default: each graph's)")
    ap.add_argument("--voxel", type=float, default=None, help="carved-preview voxel, metres")
    ap.add_argument("--quick", action="store_true", help="relief, patches 5 and 0, stride 3")
    a = ap.parse_args()
    # the planner's attempts as they happen (stderr), so a long run can be followed
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    runs = [("relief", [5, 0], 3)] if a.quick else [
        (m, MODELS[m][1], MODELS[m][3] if a.stride is None else a.stride) for m in a.models]
    print(f"thesis Table 5.1: torso 5, face 6 / 7 / 9, eye 3, Moebius 8 patches; trajectory "
          f"points per patch {THESIS['points_per_patch']}, optimisation "
          f"{THESIS['optimisation']}")
    for name, patches, stride in runs:
        print_model(run_model(name, patches, stride, a.voxel, a.max_samples))


if __name__ == "__main__":
    main()
