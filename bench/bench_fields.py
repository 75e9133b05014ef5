"""Field-kernel benchmarks; ratios against peers measured in the same run.

    python bench/bench_fields.py [--n 100000]

On a torus grid of about n vertices (closed, regular-ish triangles):

* cotangent Laplacian assembly vs ``igl.cotmatrix``               (target ratio <= 2)
* heat-geodesic query with prefactored matrices vs potpourri3d    (target ratio <= 2)
  (precomputation times are printed too)
* Poisson solve reusing its factorization                         (target <= 0.5 s)
* SuperLU as used (RCM pre-permutation + MMD_AT_PLUS_A, symmetric mode) vs the other solvers
  tried: SuperLU with COLAMD or MMD_AT_PLUS_A alone, and Jacobi-preconditioned conjugate
  gradients (scikit-sparse/CHOLMOD has no wheel here)              (ratios printed)

Timings are the best of a few repeats. Exit status 0 (targets are reported, not enforced).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fabflow.nodes.field.geodesic import HeatGeodesic
from fabflow.nodes.field.laplace import PoissonSolver, factorize_spd
from fabflow.nodes.geometry import operators as op


def torus(n_target: int, R: float = 1.0, r: float = 0.4):
    nb = int(round(np.sqrt(n_target * R / r)))
    ns = max(8, int(round(n_target / nb)))
    u = np.linspace(0, 2 * np.pi, nb, endpoint=False)
    v = np.linspace(0, 2 * np.pi, ns, endpoint=False)
    U, W = np.meshgrid(u, v, indexing="ij")
    # offset every other ring: near-equilateral triangles
    W = W + (np.arange(nb)[:, None] % 2) * (np.pi / ns)
    V = np.stack([(R + r * np.cos(W)) * np.cos(U), (R + r * np.cos(W)) * np.sin(U),
                  r * np.sin(W)], axis=-1).reshape(-1, 3)
    idx = np.arange(nb * ns).reshape(nb, ns)
    a, b = idx, np.roll(idx, -1, 0)
    c, d = np.roll(b, -1, 1), np.roll(a, -1, 1)
    F = np.concatenate([np.stack([a.ravel(), b.ravel(), c.ravel()], 1),
                        np.stack([a.ravel(), c.ravel(), d.ravel()], 1)])
    return V, F


def best(f, repeat: int = 3) -> tuple[float, object]:
    ts, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def line(name: str, ours: float, peer: float | None = None, target: str = "") -> None:
    if peer is None:
        print(f"  {name:<46} {ours * 1e3:9.1f} ms {target}")
    else:
        print(f"  {name:<46} {ours * 1e3:9.1f} ms vs {peer * 1e3:9.1f} ms  "
              f"ratio {ours / peer:5.2f} {target}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000, help="approximate vertex count")
    args = ap.parse_args()
    V, F = torus(args.n)
    print(f"fabflow field benchmarks: torus, {V.shape[0]} vertices, {F.shape[0]} faces")

    print("\n[1] cotangent Laplacian assembly")
    t_ours, L = best(lambda: op.cotan_laplacian(V, F))
    try:
        import igl

        t_igl, Li = best(lambda: igl.cotmatrix(V, F))
        err = abs(L + Li).max()
        line("cotan_laplacian vs igl.cotmatrix", t_ours, t_igl, "(target ratio <= 2)")
        print(f"  {'max |L - (-igl.cotmatrix)|':<46} {err:.2e}")
    except ImportError:
        line("cotan_laplacian (libigl not installed)", t_ours)
    t_m, _ = best(lambda: op.mass_matrix(V, F))
    t_g, _ = best(lambda: op.face_gradient(V, F))
    line("mass_matrix (voronoi)", t_m)
    line("face_gradient", t_g)

    print("\n[2] heat-method geodesics")
    t_pre, H = best(lambda: HeatGeodesic(V, F), repeat=1)
    src = 0
    t_q, d = best(lambda: H.distance([src]))
    try:
        import potpourri3d as pp3d

        # use_robust=False: the plain cotan heat method, the same algorithm as ours;
        # potpourri3d's default (use_robust=True) works on an intrinsic Delaunay mesh
        for robust in (False, True):
            t_ppre, S = best(lambda r=robust: pp3d.MeshHeatMethodDistanceSolver(
                V, F, use_robust=r), repeat=1)
            t_pq, dp = best(lambda S=S: S.compute_distance(src))
            tag = f"potpourri3d(use_robust={robust})"
            line(f"precompute vs {tag}", t_pre, t_ppre)
            line(f"query, one source vs {tag}", t_q, t_pq, "(target ratio <= 2)")
            print(f"  {'max |ours - peer| / max distance':<46} "
                  f"{np.abs(d - dp).max() / dp.max():.2e}")
    except ImportError:
        line("precompute", t_pre)
        line("query (potpourri3d not installed)", t_q)
    t_q8, _ = best(lambda: H.distances([[i] for i in range(0, V.shape[0], V.shape[0] // 8)][:8]),
                   repeat=1)
    line("query, 8 source sets at once (per set)", t_q8 / 8)

    print("\n[3] Poisson solve reusing its factorization")
    t_pf, P = best(lambda: PoissonSolver(V, F, [0]), repeat=1)
    g = (op.face_gradient(V, F) @ (V[:, 0] + np.sin(3 * V[:, 2]))).reshape(3, -1).T
    t_ps, s = best(lambda: P.solve(g, 0.0))
    line("PoissonSolver(V, F, fixed) (factor once)", t_pf)
    line("PoissonSolver.solve(g)", t_ps, None, f"(target <= 500 ms: "
         f"{'met' if t_ps <= 0.5 else 'NOT met'})")

    print("\n[4] linear solvers on the Poisson system (free block of L)")
    free = np.arange(1, V.shape[0])
    Lff = sp.csc_matrix(L[free][:, free])
    b = Lff @ np.random.default_rng(0).standard_normal(free.size)
    t_f1, solve1 = best(lambda: factorize_spd(Lff), repeat=1)
    t_s1, x1 = best(lambda: solve1(b))
    print(f"  SuperLU, RCM + MMD_AT_PLUS_A (used):  factor {t_f1 * 1e3:6.0f} ms, solve "
          f"{t_s1 * 1e3:6.1f} ms, fill {solve1.lu.L.nnz + solve1.lu.U.nnz:,}")
    for spec in ("COLAMD", "MMD_AT_PLUS_A"):
        t_f2, lu2 = best(lambda s=spec: spla.splu(Lff, permc_spec=s, diag_pivot_thresh=0.0,
                                                  options={"SymmetricMode": True}), repeat=1)
        t_s2, _ = best(lambda lu2=lu2: lu2.solve(b))
        print(f"  SuperLU, {spec:<13} (no RCM):     factor {t_f2 * 1e3:6.0f} ms, solve "
              f"{t_s2 * 1e3:6.1f} ms, fill {lu2.L.nnz + lu2.U.nnz:,}; ratio used/this: "
              f"factor {t_f1 / t_f2:.2f}, solve {t_s1 / t_s2:.2f}")
    dinv = sp.diags(1.0 / Lff.diagonal())
    t_cg, (xcg, info) = best(lambda: spla.cg(Lff, b, rtol=1e-8, M=dinv, maxiter=4000), repeat=1)
    rel = np.linalg.norm(Lff @ xcg - b) / np.linalg.norm(b)
    print(f"  CG + Jacobi (rtol 1e-8, <= 4000 it):   solve {t_cg * 1e3:6.0f} ms, residual "
          f"{rel:.1e} (info {info}); ratio SuperLU solve / CG {t_s1 / t_cg:.3f}, "
          f"(factor + solve) / CG {(t_f1 + t_s1) / t_cg:.2f}")
    try:
        import sksparse.cholmod  # noqa: F401

        print("  scikit-sparse CHOLMOD available (not benchmarked here)")
    except ImportError:
        print("  scikit-sparse CHOLMOD: not installed (no wheel for this platform; needs "
              "SuiteSparse headers to build)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
