"""Benchmark models of the shell literature, as plain (mesh, supports, loads) builders.

Used by the tests and ``bench/bench_shell.py``; each returns ``(V, F, support_specs,
load_cases, material, probe)`` where ``probe`` is the vertex id whose displacement is checked.
"""

from __future__ import annotations

import numpy as np

__all__ = ["grid", "square_plate", "scordelis_lo", "pinched_cylinder", "kirsch_plate",
           "revolution_surface", "kirsch_stress", "stool_surface", "hypar_patch",
           "spherical_cap", "opensees_solve"]


def grid(nx: int, ny: int, pattern: str = "alternate") -> tuple[np.ndarray, np.ndarray]:
    """Unit-square grid (u, v) ∈ [0, 1]², (nx+1)(ny+1) points, 2·nx·ny triangles (CCW in uv).

    ``pattern``: ``"right"`` (all diagonals one way) or ``"alternate"`` (checkerboard diagonals).
    """
    u, v = np.meshgrid(np.linspace(0, 1, nx + 1), np.linspace(0, 1, ny + 1), indexing="ij")
    uv = np.stack([u.ravel(), v.ravel()], 1)
    idx = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    a = idx[:-1, :-1].ravel()
    b = idx[1:, :-1].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[:-1, 1:].ravel()
    if pattern == "right":
        flip = np.zeros(a.size, bool)
    else:
        i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        flip = ((i + j) % 2 == 1).ravel()
    t1 = np.where(flip[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    t2 = np.where(flip[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
    return uv, np.concatenate([t1, t2]).astype(np.int64)


def square_plate(n: int, support: str = "simply", a: float = 1.0, t: float = 0.01,
                 E: float = 1e9, nu: float = 0.3, q: float = 1.0):
    """Full square plate a×a in the xy-plane under uniform pressure q (downward, −z).

    Reference (Timoshenko): w_max = 0.00406 q a⁴/D simply supported, 0.00126 clamped.
    """
    uv, F = grid(n, n, "alternate")
    V = np.column_stack([uv * a, np.zeros(len(uv))])
    tol = 1e-9 * a
    specs = []
    for ax in ("x", "y"):
        for which in ("lowest", "highest"):
            specs.append({"select": which, "axis": ax, "tol": tol,
                          "kind": "pinned" if support == "simply" else "fixed"})
    # in-plane rigid motions are stopped by the pinned edges as well
    cases = [{"name": "pressure", "loads": [{"type": "area_load", "q": [0.0, 0.0, -q]}]}]
    D = E * t ** 3 / (12 * (1 - nu * nu))
    centre = int(np.argmin(np.linalg.norm(V[:, :2] - a / 2, axis=1)))
    ref = (0.00406 if support == "simply" else 0.00126) * q * a ** 4 / D
    return V, F, specs, cases, {"E": E, "nu": nu, "t": t}, centre, ref


def scordelis_lo(nx: int, ny: int, pattern: str = "alternate"):
    """Quarter Scordelis-Lo roof: axis along x, x ∈ [0, L/2], angle φ ∈ [0, 40°] from the crown.

    Diaphragm at x = 0 (uy = uz = 0), symmetry at x = L/2 and at the crown (φ = 0); free edge
    at φ = 40°. Gravity 90 per unit area along −z. Probe: free-edge midpoint (x = L/2, φ = 40°),
    reference |uz| = 0.3024.
    """
    R, L, ang = 25.0, 50.0, np.radians(40.0)
    uv, F = grid(nx, ny, pattern)
    x = uv[:, 0] * L / 2
    phi = uv[:, 1] * ang
    V = np.column_stack([x, R * np.sin(phi), R * np.cos(phi)])
    tol = 1e-6
    specs = [
        {"select": "lowest", "axis": "x", "tol": tol, "dofs": ["uy", "uz"]},       # diaphragm
        {"select": "highest", "axis": "x", "tol": tol, "dofs": ["ux", "ry", "rz"]},  # x = L/2
        {"select": "lowest", "axis": "y", "tol": tol, "dofs": ["uy", "rx", "rz"]},  # crown
    ]
    cases = [{"name": "gravity", "loads": [{"type": "area_load", "q": [0.0, 0.0, -90.0]}]}]
    probe = int(np.argmin(np.abs(x - L / 2) + np.abs(phi - ang)))
    return V, F, specs, cases, {"E": 4.32e8, "nu": 0.0, "t": 0.25}, probe, 0.3024


def pinched_cylinder(nx: int, ny: int, pattern: str = "alternate"):
    """Octant of the pinched cylinder with rigid end diaphragms.

    Axis along x, x ∈ [0, L/2] (x = 0 the diaphragm: uy = uz = 0, rx = 0; x = L/2 symmetry),
    angle φ ∈ [0, 90°] from +z to +y (symmetry planes y = 0 and z = 0). P/4 = 0.25 pulls
    inward (−z) at (L/2, 0, R). Reference radial displacement under the load 1.8248e-5.
    """
    R, L = 300.0, 600.0
    uv, F = grid(nx, ny, pattern)
    x = uv[:, 0] * L / 2
    phi = uv[:, 1] * np.pi / 2
    V = np.column_stack([x, R * np.sin(phi), R * np.cos(phi)])
    tol = 1e-6
    specs = [
        {"select": "lowest", "axis": "x", "tol": tol, "dofs": ["uy", "uz", "rx"]},  # diaphragm
        {"select": "highest", "axis": "x", "tol": tol, "dofs": ["ux", "ry", "rz"]},  # x = L/2
        {"select": "lowest", "axis": "y", "tol": tol, "dofs": ["uy", "rx", "rz"]},   # y = 0
        {"select": "lowest", "axis": "z", "tol": tol, "dofs": ["uz", "rx", "ry"]},   # z = 0
    ]
    probe = int(np.argmin(np.abs(x - L / 2) + np.abs(phi)))
    cases = [{"name": "pinch", "loads": [{"type": "point", "ids": [probe],
                                          "force": [0.0, 0.0, -0.25]}]}]
    return V, F, specs, cases, {"E": 3e6, "nu": 0.3, "t": 3.0}, probe, 1.8248e-5


def kirsch_stress(X: np.ndarray, a: float, S: float) -> np.ndarray:
    """Kirsch field (σxx, σyy, σxy) (k, 3) for uniaxial S along x around a hole of radius a."""
    r = np.hypot(X[:, 0], X[:, 1])
    th = np.arctan2(X[:, 1], X[:, 0])
    a2, a4 = (a / r) ** 2, (a / r) ** 4
    srr = S / 2 * (1 - a2) + S / 2 * (1 - 4 * a2 + 3 * a4) * np.cos(2 * th)
    stt = S / 2 * (1 + a2) - S / 2 * (1 + 3 * a4) * np.cos(2 * th)
    srt = -S / 2 * (1 + 2 * a2 - 3 * a4) * np.sin(2 * th)
    c, s = np.cos(th), np.sin(th)
    sxx = srr * c * c + stt * s * s - 2 * srt * s * c
    syy = srr * s * s + stt * c * c + 2 * srt * s * c
    sxy = (srr - stt) * s * c + srt * (c * c - s * s)
    return np.column_stack([sxx, syy, sxy])


def kirsch_plate(nr: int, nth: int, a: float = 1.0, ratio: float = 5.0, S: float = 1.0,
                 grading: float = 1.5):
    """Quarter annulus a ≤ r ≤ ratio·a, 0 ≤ θ ≤ 90°, symmetry on both axes, Kirsch traction on
    the outer arc as nodal forces (trapezoidal per edge). Returns (V, F, specs, cases, mat)."""
    uv, F = grid(nr, nth, "alternate")
    r = a + (ratio * a - a) * uv[:, 0] ** grading
    th = uv[:, 1] * np.pi / 2
    V = np.column_stack([r * np.cos(th), r * np.sin(th), np.zeros(len(r))])
    # outer arc: traction t = σ·n_r, edges between consecutive outer nodes
    outer = np.nonzero(np.isclose(uv[:, 0], 1.0))[0]
    outer = outer[np.argsort(th[outer])]
    nodal = np.zeros((len(V), 6))
    Pm = V[outer]
    for i in range(len(outer) - 1):
        p0, p1 = Pm[i], Pm[i + 1]
        ell = np.linalg.norm(p1 - p0)
        # 2-point Gauss on the straight edge (the model's boundary), linear shape functions
        for g in (0.5 - 0.5 / np.sqrt(3), 0.5 + 0.5 / np.sqrt(3)):
            X = (1 - g) * p0 + g * p1
            nrm = X[:2] / np.linalg.norm(X[:2])
            s = kirsch_stress(X[None], a, S)[0]
            tr = np.array([s[0] * nrm[0] + s[2] * nrm[1], s[2] * nrm[0] + s[1] * nrm[1]])
            nodal[outer[i], :2] += 0.5 * ell * (1 - g) * tr
            nodal[outer[i + 1], :2] += 0.5 * ell * g * tr
    tol = 1e-9
    specs = [{"select": "lowest", "axis": "y", "tol": tol, "dofs": ["uy"]},   # θ = 0 line
             {"select": "lowest", "axis": "x", "tol": tol, "dofs": ["ux"]},   # θ = 90° line
             {"select": "all", "dofs": ["uz", "rx", "ry"]}]                   # pure membrane
    ids = np.nonzero(np.abs(nodal).sum(1) > 0)[0]
    cases = [{"name": "kirsch", "loads": [{"type": "nodal", "ids": ids.tolist(),
                                           "values": nodal[ids].tolist()}]}]
    return V, F, specs, cases, {"E": 1.0e3, "nu": 0.3, "t": 1.0}


def revolution_surface(profile_r, profile_z, n_around: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Open surface of revolution about z from a profile (r_k, z_k), k = 0..K-1 (rings)."""
    r = np.asarray(profile_r, float)
    z = np.asarray(profile_z, float)
    K = len(r)
    th = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    V = np.column_stack([(r[:, None] * np.cos(th)).ravel(), (r[:, None] * np.sin(th)).ravel(),
                         np.repeat(z, n_around)])
    i, j = np.meshgrid(np.arange(K - 1), np.arange(n_around), indexing="ij")
    a = (i * n_around + j).ravel()
    b = (i * n_around + (j + 1) % n_around).ravel()
    c = ((i + 1) * n_around + (j + 1) % n_around).ravel()
    d = ((i + 1) * n_around + j).ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int64)
    return V, F


def stool_surface(n_rings: int = 24, n_around: int = 64, height: float = 0.45,
                  r_bottom: float = 0.2, r_waist: float = 0.12, r_top: float = 0.17):
    """A stool-like hyperboloid-ish surface of revolution (metres), bottom ring at z = 0."""
    s = np.linspace(0, 1, n_rings + 1)
    z = height * s
    r = r_bottom * (1 - s) + r_top * s - (r_bottom + r_top - 2 * r_waist) * 2 * s * (1 - s)
    return revolution_surface(r, z, n_around)


def hypar_patch(n: int, c: float = 0.3, size: float = 2.0):
    """Hyperbolic paraboloid z = c(x² − y²) over a size×size square (checkerboard grid)."""
    uv, F = grid(n, n, "alternate")
    x = size * (uv[:, 0] - 0.5)
    y = size * (uv[:, 1] - 0.5)
    return np.column_stack([x, y, c * (x * x - y * y)]), F


def spherical_cap(n_rings: int, n_around: int, R: float = 1.0, half_angle_deg: float = 40.0):
    """Doubly curved spherical cap (open, pole cut off by a tiny ring), about z."""
    ang = np.radians(half_angle_deg)
    a = np.linspace(0.05 * ang, ang, n_rings + 1)
    return revolution_surface(R * np.sin(a), R * np.cos(a), n_around)


def opensees_solve(V: np.ndarray, F: np.ndarray, E: float, nu: float, t: float,
                   fixed: np.ndarray, nodal: np.ndarray, element: str = "ShellDKGT"):
    """Solve the same linear model with openseespy (peer check; imports it lazily).

    Returns (U (n, 6), seconds for the whole model build + analysis, seconds of analyze()).
    """
    import time

    import openseespy.opensees as ops

    t0 = time.perf_counter()
    ops.wipe()
    ops.model("basic", "-ndm", 3, "-ndf", 6)
    for i, p in enumerate(np.asarray(V, float)):
        ops.node(i + 1, *map(float, p))
    ops.section("ElasticMembranePlateSection", 1, float(E), float(nu), float(t), 0.0)
    for k, f in enumerate(np.asarray(F)):
        ops.element(element, k + 1, *[int(i) + 1 for i in f], 1)
    for i in np.nonzero(np.asarray(fixed).any(1))[0]:
        ops.fix(int(i) + 1, *[int(b) for b in fixed[i]])
    ops.timeSeries("Linear", 1)
    ops.pattern("Plain", 1, 1)
    for i in np.nonzero(np.abs(nodal).sum(1))[0]:
        ops.load(int(i) + 1, *map(float, nodal[i]))
    ops.system("UmfPack")
    ops.numberer("RCM")
    ops.constraints("Plain")
    ops.integrator("LoadControl", 1.0)
    ops.algorithm("Linear")
    ops.analysis("Static")
    t1 = time.perf_counter()
    ok = ops.analyze(1)
    t2 = time.perf_counter()
    if ok != 0:
        raise RuntimeError(f"openseespy analyze failed ({ok})")
    U = np.array([ops.nodeDisp(i + 1) for i in range(len(V))])
    ops.wipe()
    return U, t2 - t0, t2 - t1
