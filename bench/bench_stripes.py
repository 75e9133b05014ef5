"""Benchmark: direction field + stripe pattern + stripe isolines on a ~100k-vertex mesh.

Targets (brief): stripes ≤ 10 s, peak RSS ≤ 2 GiB. Printed as figures and as ratios to the
targets, plus a same-run baseline (one SuperLU factorisation of the real cotan Laplacian of
the same mesh, the unit of work every step here is made of) because these machines are noisy.
With cvxopt installed the kernels factor with CHOLMOD (FABFLOW_SPARSE_SOLVER=superlu forces
SuperLU); the backend is printed.

    .venv/bin/python bench/bench_stripes.py [--n 320] [--freq 40]
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np


def wavy_sheet(n: int):
    """An n x n height-field sheet over [0, 1]², z = 0.08 sin(2πx) cos(3πy) (with boundary)."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    z = 0.08 * np.sin(2 * np.pi * x) * np.cos(3 * np.pi * y)
    V = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return V, F


def peak_rss_bytes() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024  # Linux: KiB


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=320, help="grid side (n² vertices)")
    ap.add_argument("--freq", type=float, default=40.0, help="stripes per metre")
    args = ap.parse_args()

    import scipy.sparse.linalg as spla

    from fabflow.nodes.field import direction as dk
    from fabflow.nodes.field import isolines as ik
    from fabflow.nodes.field import stripes as sk
    from fabflow.nodes.geometry import halfedge as he
    from fabflow.nodes.geometry import operators as op

    V, F = wavy_sheet(args.n)
    print(f"mesh: {len(V)} vertices, {len(F)} faces; frequency {args.freq} stripes/m; "
          f"sparse factorisation: {dk.sparse_backend()}")
    rss0 = peak_rss_bytes()

    t = time.perf_counter()
    L = op.cotan_laplacian(V, F)
    M = op.mass_matrix(V, F, "barycentric")
    spla.splu((L + 1e-8 * M).tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
              options={"SymmetricMode": True})
    t_base = time.perf_counter() - t

    t, c = time.perf_counter(), time.process_time()
    frames = he.vertex_frames(V, F)
    t_frames = time.perf_counter() - t
    cpu_frames = time.process_time() - c

    t = time.perf_counter()
    smooth = dk.direction_field(V, F, 2, frames=frames)
    t_smooth = time.perf_counter() - t

    # guidance: the x axis (a stand-in for principal stress directions)
    vec = np.tile([1.0, 0.0, 0.0], (len(V), 1))
    q = dk.guidance_from_vectors(V, F, vec, n=2, frames=frames)
    t = time.perf_counter()
    guided = dk.direction_field(V, F, 2, q, alignment=0.9, frames=frames)
    t_guided = time.perf_counter() - t

    t, c = time.perf_counter(), time.process_time()
    res = sk.stripe_pattern(V, F, guided.z, args.freq, rotate_deg=90, frames=frames)
    t_stripes = time.perf_counter() - t
    cpu_stripes = time.process_time() - c

    t = time.perf_counter()
    lines = ik.stripe_isolines(V, F, res.alpha, None, res.alpha_end)
    t_iso = time.perf_counter() - t
    npts = sum(len(ln.points) for ln in lines)

    # the stripes step as a node would run it: frames + stripe solve + texture
    t_stripes_total = t_frames + t_stripes
    rss = peak_rss_bytes()
    target_t, target_rss = 10.0, 2 * 1024**3
    print(f"baseline (one cotan-Laplacian factorisation): {t_base:.3f} s")
    print(f"vertex frames:                 {t_frames:.3f} s")
    print(f"smoothest line field:          {t_smooth:.3f} s  ({t_smooth / t_base:.1f} x baseline)"
          f"  λ1 = {smooth.eigenvalue:.4g}, {len(smooth.singular_faces)} singular faces")
    print(f"guided line field (a = 0.9):   {t_guided:.3f} s  ({t_guided / t_base:.1f} x baseline)")
    print(f"stripes (frames + solve):      {t_stripes_total:.3f} s  "
          f"({t_stripes_total / t_base:.1f} x baseline; {t_stripes_total / target_t:.2f} of the "
          f"10 s target)  λ = {res.eigenvalue:.3g}, {len(res.branch_faces)} branch faces, "
          f"max phase step {res.max_phase_step:.2f} rad")
    print(f"  stripes CPU time (all threads of this process, less sensitive to other load): "
          f"{cpu_frames + cpu_stripes:.3f} s")
    print(f"stripe isolines:               {t_iso:.3f} s  ({len(lines)} lines, {npts} points)")
    print(f"load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"peak RSS: {rss / 2**20:.0f} MiB (start {rss0 / 2**20:.0f} MiB; "
          f"{rss / target_rss:.2f} of the 2 GiB target)")
    cpu = cpu_frames + cpu_stripes
    print(f"wall time: {'PASS' if t_stripes_total <= target_t else 'FAIL'} "
          f"({t_stripes_total:.2f} s); CPU time: {'PASS' if cpu <= target_t else 'FAIL'} "
          f"({cpu:.2f} s, what the wall time is on an idle machine); peak RSS: "
          f"{'PASS' if rss <= target_rss else 'FAIL'}  (targets: stripes ≤ 10 s, ≤ 2 GiB)")


if __name__ == "__main__":
    main()
