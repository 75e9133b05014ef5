"""Benchmark: plan one 400-point patch (parallel toolpaths over a relief-like height field).

Prints the planning time beside the RobotSculptor thesis's per-patch time (1h21m-5h33m per
model of 3-9 patches on a 3.4 GHz i7-3770, i.e. 9-111 min per patch) as ratios, the peak
resident memory, and the time spent in distance queries, kinematics and the linear solve.
Targets: <= 2 min and <= 3 GiB peak RSS.

    .venv/bin/python bench/bench_plan.py [--points 400] [--paths 8]
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
import trimesh

from fabflow.nodes.sculpt import plan as P
from fabflow.nodes.sculpt.robot import make_robot
from fabflow.nodes.sculpt.tool import make_loop_tool
from fabflow.nodes.sculpt.types import ToolPoses
from fabflow.nodes.types import Mesh


def height(x, y):
    return 0.04 + 0.006 * np.sin(40 * x) * np.cos(30 * y) + 0.004 * np.exp(
        -((x - 0.02) ** 2 + (y + 0.01) ** 2) / 0.0008)


def relief(size=0.16, n=80, offset=0.0):
    """Watertight relief block: height-field top (raised by ``offset``) over a square, flat
    bottom at z = 0."""
    g = np.linspace(-size / 2, size / 2, n)
    X, Y = np.meshgrid(g, g, indexing="ij")
    top = np.stack([X.ravel(), Y.ravel(), height(X, Y).ravel() + offset], 1)
    bot = top.copy()
    bot[:, 2] = 0.0
    V = np.vstack([top, bot])
    idx = np.arange(n * n).reshape(n, n)
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]
            F += [[a, b, c], [a, c, d]]
            o = n * n
            F += [[a + o, c + o, b + o], [a + o, d + o, c + o]]
    ring = np.concatenate([idx[:, 0], idx[-1, 1:], idx[-2::-1, -1], idx[0, -2:0:-1]])
    for k in range(len(ring)):
        a, b = ring[k], ring[(k + 1) % len(ring)]
        F += [[a, a + n * n, b], [b, a + n * n, b + n * n]]
    m = trimesh.Trimesh(V, np.array(F), process=True)
    trimesh.repair.fix_normals(m)
    return Mesh(m.vertices, m.faces, name="relief")


def relief_poses(target, n_points=400, n_paths=8, size=0.12):
    per = n_points // n_paths
    P_, F_, pid = [], [], []
    ys = np.linspace(-size / 2 * 0.8, size / 2 * 0.8, n_paths)
    h = 1e-5
    for k, y in enumerate(ys):
        x = np.linspace(-size / 2, size / 2, per)
        if k % 2:
            x = x[::-1]
        z = height(x, np.full_like(x, y))
        pos = np.stack([x, np.full_like(x, y), z], 1)
        gx = (height(x + h, y) - height(x - h, y)) / (2 * h)
        gy = (height(x, y + h) - height(x, y - h)) / (2 * h)
        nrm = np.stack([-gx, -gy, np.ones_like(x)], 1)
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        t = np.gradient(pos, axis=0)
        t -= (t * nrm).sum(1, keepdims=True) * nrm
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        a = np.cross(nrm, t)
        P_.append(pos)
        F_.append(np.stack([nrm, t, a], axis=2))
        pid.append(np.full(per, k))
    P_ = np.vstack(P_)
    return ToolPoses(P_, np.concatenate(F_), np.concatenate(pid), np.zeros(len(P_), int), target)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=400)
    ap.add_argument("--paths", type=int, default=8)
    ap.add_argument("--no-simulate", action="store_true", help="skip the carving preview")
    args = ap.parse_args()
    rb = make_robot(make_loop_tool("semicircular", 0.02, 0.01))
    target = relief()
    poses = relief_poses(target, args.points, args.paths)
    t0, c0 = time.perf_counter(), time.process_time()
    res = P.plan(rb, poses, target, settings=P.PlanSettings())
    t, cpu = time.perf_counter() - t0, time.process_time() - c0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2  # KiB -> GiB
    r = res.report
    lo, hi = 81 * 60 / 9, 333 * 60 / 3  # thesis per-patch time range, seconds
    print(f"patch: {len(poses)} tool poses, {args.paths} paths -> {r['samples']} trajectory "
          f"samples, {r['iterations']} iterations, {r['evaluations']} energy evaluations")
    print(f"plan time        {t:8.1f} s   (target <= 120 s); process CPU {cpu:.1f} s "
          f"(wall > CPU when the machine is shared)")
    print(f"thesis per patch {lo:8.0f}-{hi:.0f} s; ratio ours/thesis {t / lo:.4f} (vs 9 min) "
          f"... {t / hi:.5f} (vs 111 min)")
    print(f"  distance       {r['time_distance']:8.2f} s  ({r['distance_queries']} queries)")
    print(f"  kinematics     {r['time_kinematics']:8.2f} s")
    print(f"  linear solve   {r['time_solve']:8.2f} s  (+ assembly {r['time_assemble']:.2f} s)")
    print(f"peak RSS         {rss:8.2f} GiB (target <= 3 GiB)")
    fc = res.final_check
    print(f"safe samples     {int(res.trajectory.safe.sum())}/{len(res.trajectory)}; excluded "
          f"paths {sorted(r['excluded'])}, unreachable {sorted(r['unreachable'])}")
    print(f"min clearances   self {fc['self'].min():.4f} m, obstacles "
          f"{fc['spheres_obstacles'].min():.4f} m, arm-workpiece {fc['arm_workpiece'].min():.4f}"
          f" m, joint margin {fc['joint_margin'].min():.3f} rad")
    if not args.no_simulate:
        from fabflow.nodes.sculpt.simulate import boundary_mesh, carve, deviation, voxelize

        stock = relief(offset=0.004)
        t1 = time.perf_counter()
        vs = voxelize(stock.vertices, stock.faces, 0.001)
        v0 = vs.volume
        carve(vs, rb, res.trajectory)
        V, F = boundary_mesh(vs)
        lo = np.array([-0.06, -0.05, 0.0])
        m = deviation(V, F, target.vertices, target.faces, coverage_tol=0.0015,
                      region=(lo, np.array([0.06, 0.05, 0.2])))
        print(f"preview (1 mm voxels, stock 4 mm above the relief, {time.perf_counter() - t1:.1f}"
              f" s): removed {(v0 - vs.volume) * 1e6:.1f} cm^3; over the paths' region: RMS "
              f"carved->target {m['rms_carved_to_target'] * 1e3:.2f} mm, target->carved "
              f"{m['rms_target_to_carved'] * 1e3:.2f} mm, Hausdorff {m['hausdorff'] * 1e3:.2f} mm,"
              f" max over-cut {m['max_overcut'] * 1e3:.2f} mm, coverage (1.5 mm) "
              f"{m['coverage']:.2f}")


if __name__ == "__main__":
    main()
