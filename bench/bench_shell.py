"""Benchmark: fem.shell on a 20k-triangle shell vs openseespy (ShellDKGT) on the same mesh.

Plain script: prints figures and ratios measured in this run, exits 0. Target: ≤ 10 s for
the whole fem.shell node (assembly, supports check, factorization, solve, stress recovery).

    .venv/bin/python bench/bench_shell.py [--rings 100 --around 100] [--no-peer]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rings", type=int, default=100)
    ap.add_argument("--around", type=int, default=100)
    ap.add_argument("--no-peer", action="store_true", help="skip openseespy")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--no-opt", action="store_true", help="skip the OPT-membrane timing")
    args = ap.parse_args(argv)

    from fabflow.engine import Context
    from fabflow.nodes.fem import benchmarks as B
    from fabflow.nodes.fem.nodes import loads, shell, supports
    from fabflow.nodes.types import Mesh

    V, F = B.stool_surface(n_rings=args.rings, n_around=args.around)
    mesh = Mesh(V, F, "stool")
    sup = supports(mesh, preset="stool")
    lds = loads(mesh, preset="stool")
    E, nu, t = 210e9, 0.3, 0.005
    print(f"mesh: {mesh.n_vertices} vertices, {mesh.n_faces} triangles, "
          f"{6 * mesh.n_vertices} DOFs; load: 1500 N on the top ring, lowest ring fixed")

    best = np.inf
    out = None
    for _ in range(max(1, args.repeat)):
        ctx = Context()
        t0 = time.perf_counter()
        out = shell(mesh, sup, lds, E=E, nu=nu, thickness=t, ctx=ctx)
        best = min(best, time.perf_counter() - t0)
    tim = out.result.figures["timings_s"]
    print(f"fem.shell total: {best:.2f} s (best of {args.repeat}); last run: assemble+checks "
          f"{tim['assemble']:.2f} s, factorize {tim.get('factorize', 0):.2f} s, "
          f"factorize+solve {tim['solve']:.2f} s, stresses {tim['stresses']:.2f} s")
    print(f"target <= 10 s: {'met' if best <= 10 else 'MISSED'}")
    if not args.no_opt:
        t0 = time.perf_counter()
        opt = shell(mesh, sup, lds, E=E, nu=nu, thickness=t, membrane="opt")
        t_opt = time.perf_counter() - t0
        d = np.linalg.norm(opt.result.displacements[0] - out.result.displacements[0]) / \
            np.linalg.norm(out.result.displacements[0])
        print(f"fem.shell membrane=opt: {t_opt:.2f} s (one run); displacement field differs "
              f"from CST by {100 * d:.2f} %")
    U = out.result.displacements[0]
    print(f"max |u| = {np.linalg.norm(U, axis=1).max():.4e} m, max von Mises = "
          f"{out.von_mises.values.max():.4e} Pa, equilibrium error = "
          f"{out.result.figures['top_1500N']['equilibrium_error']:.1e}")

    if not args.no_peer:
        try:
            import openseespy.opensees  # noqa: F401
        except ImportError:
            print("openseespy not installed: no peer ratio")
            return 0
        Uo, t_all, t_an = B.opensees_solve(V, F, E, nu, t, sup.fixed, lds.nodal[0], "ShellDKGT")
        diff = np.linalg.norm(U - Uo[:, :3]) / np.linalg.norm(Uo[:, :3])
        print(f"openseespy ShellDKGT (UmfPack, RCM): build+analyze {t_all:.2f} s, analyze "
              f"{t_an:.2f} s; displacement field difference {100 * diff:.2f} %")
        print(f"ratio fem.shell / openseespy: {best / t_all:.2f} (whole run), "
              f"{tim['solve'] / t_an:.2f} (factorize+solve vs analyze)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
