"""Benchmark: whole sculptures of the example graphs, per model beside the thesis's Table 5.1.

Per model: patches planned / refused (the planner's fallbacks tried first), trajectory points
per patch, coverage within 1 mm / 2 mm of the carved surface (whole model), RMS and Hausdorff
deviation, planning time and fabrication time (the trajectory's time stamps), and the
thesis's row beside it (RobotSculptor, Table 5.1: 3-9 patches, 334-624 trajectory points per
patch, optimisation 1 h 21 min - 5 h 33 min per model on a 3.4 GHz i7-3770).

    .venv/bin/python -m bench.bench_sculpt_models [--models relief bust] [--stride 1]
    .venv/bin/python -m bench.bench_sculpt_models --quick   # relief, 2 patches, stride 3
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from fabflow.engine.graph import load_graph
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine

REPO = Path(__file__).resolve().parents[1]
MODULES = ("fabflow.nodes.mesh.nodes", "fabflow.nodes.field.nodes", "fabflow.nodes.sculpt.nodes")
#: graph, every patch in planning order
MODELS = {"relief": ("sculpt_relief.yaml", [5, 0, 1, 2, 3, 4]),
          "bust": ("sculpt_bust.yaml", [3, 0, 1, 2, 4, 5, 6, 7])}
THESIS = {"patches": "3-9", "points_per_patch": "334-624",
          "optimisation": "1 h 21 min - 5 h 33 min per model"}


def run_model(name: str, patches: list, stride: int, voxel: float | None) -> dict:
    graph, _ = MODELS[name]
    reg = Registry()
    for m in MODULES:
        reg.add_module(m)
    inputs = {"plan_patches": patches, "plan_stride": stride}
    if voxel:
        inputs["sim_voxel"] = voxel
    t0 = time.perf_counter()
    res = Engine(reg).run(load_graph(str(REPO / "graphs" / graph), reg), inputs=inputs,
                          executor="serial",
                          outputs=["plan_reports", "report", "simulate_report", "trajectory",
                                   "carved", "target"])
    wall = time.perf_counter() - t0
    bad = {k: s.error for k, s in res.status.items() if s.state == "failed"}
    if not res.ok:
        raise SystemExit(f"{name}: failed: {bad}")
    out = res.outputs
    plans, sim, traj = out["plan_reports"], out["simulate_report"].figures, out["trajectory"]
    from fabflow.nodes.sculpt.simulate import deviation

    sim = dict(sim)
    cv, tg = out["carved"], out["target"]
    sim["coverage_2mm"] = deviation(cv.vertices, cv.faces, tg.vertices, tg.faces,
                                    coverage_tol=0.002)["coverage"]
    refused = {int(p.figures.get("patch", k)): p.checks["no_refused_paths"]["paths"]
               for k, p in enumerate(plans) if not p.checks.get("no_refused_paths",
                                                                {"passed": True})["passed"]}
    return {"model": name, "patches": len(patches),
            "patches_fully_planned": len(patches) - len(refused), "refused_paths": refused,
            "cut_points_per_patch": [int(p.figures["cut_samples"]) for p in plans],
            "points_per_patch": [int(p.figures["samples"]) for p in plans],
            "blades": [p.figures.get("blade", "bottom") for p in plans],
            "scallop_mm": [1e3 * float(p.figures.get("scallop_height", np.nan)) for p in plans],
            "scallop_rms_mm": [1e3 * float(p.figures.get("scallop_rms", np.nan)) for p in plans],
            "path_spacing_mm": [1e3 * float(p.figures.get("path_spacing_median", np.nan))
                                for p in plans],
            "plan_s_per_patch": [float(p.figures["time_total"]) for p in plans],
            "plan_s": float(sum(p.figures["time_total"] for p in plans)), "wall_s": wall,
            "fabrication_s": float(traj.times[-1]) if len(traj) else 0.0,
            "unsafe_samples": int((~traj.safe).sum()),
            "sim": {k: sim[k] for k in sim if np.isscalar(sim[k])}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    ap.add_argument("--stride", type=int, default=1)
    ap.add_argument("--voxel", type=float, default=None, help="carved-preview voxel, metres")
    ap.add_argument("--quick", action="store_true", help="relief, patches 5 and 0, stride 3")
    a = ap.parse_args()
    runs = [("relief", [5, 0], 3)] if a.quick else [(m, MODELS[m][1], a.stride)
                                                    for m in a.models]
    print(f"thesis Table 5.1: patches {THESIS['patches']}, trajectory points per patch "
          f"{THESIS['points_per_patch']}, optimisation {THESIS['optimisation']}")
    for name, patches, stride in runs:
        r = run_model(name, patches, stride, a.voxel)
        s = r["sim"]
        print(f"\n{name}: {r['patches']} patches, {r['patches_fully_planned']} fully planned, "
              f"refused paths {r['refused_paths'] or 'none'}; blades {r['blades']}")
        print(f"  trajectory points per patch {r['points_per_patch']} (cut "
              f"{r['cut_points_per_patch']}; thesis 334-624)")
        print(f"  planning {r['plan_s'] / 60:.1f} min (wall {r['wall_s'] / 60:.1f} min; thesis "
              f"81-333 min per model), fabrication {r['fabrication_s'] / 60:.1f} min, "
              f"unsafe samples {r['unsafe_samples']}")
        print("  carved surface: " + ", ".join(f"{k} {v:.4g}" for k, v in sorted(s.items())))
        print(f"  physical floor (scallops of the loop's profile at the measured path spacing "
              f"{np.round(r['path_spacing_mm'], 1).tolist()} mm): height "
              f"{np.round(r['scallop_mm'], 2).tolist()} mm, RMS "
              f"{np.round(r['scallop_rms_mm'], 2).tolist()} mm per patch")
        print(f"  planning per patch {np.round(r['plan_s_per_patch'], 0).tolist()} s")


if __name__ == "__main__":
    main()
