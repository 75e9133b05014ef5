"""Linear 3D frame analysis (Euler-Bernoulli beams, 6 DOF per node, welded joints).

Circular bars: ``I = a²/(4π)`` about both bending axes and ``J = a²/(2π)``, so an element
stiffness is ``K_e = a K1_e + a² K2_e`` (K1: axial, K2: bending and torsion per unit a²). With
Iy = Iz the element matrix does not depend on the choice of the local y axis, which makes the
element functions smooth in the node positions (the optimizer differentiates them by complex
step; everything here is complex-safe: no ``abs``, comparisons on real parts only).

DOF order per node: ux, uy, uz, rx, ry, rz. Global DOF of node n, component c: ``6 n + c``.

Axial stress. The brief's definition is the exact (large-displacement) engineering strain
``σ = E (|p_j + u_j − p_i − u_i| − l) / l``. A linear analysis is consistent with its
linearization ``σ_lin = E e·(u_j − u_i) / l`` (e the unit bar direction); ``analyze`` reports
both (``axial_stress`` is the linear one, used by the stress constraints and collapse load;
``axial_stress_exact`` the formula above). They agree to first order in |u|/l.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from fabflow.nodes.errors import KernelError

from .types import Frame

__all__ = [
    "element_matrices",
    "assemble",
    "check_mechanism",
    "FrameSolution",
    "solve_frame",
    "bar_frames",
    "AREA_FLOOR",
]

# stiffness floor used by the optimizer for straight bars whose area tends to 0
AREA_FLOOR = 1e-6


def _rsqrt(x):
    return np.sqrt(x)


def bar_frames(Pi, Pj):
    """Local axes of bars from end points (b, 3): returns lengths (b,) and R (b, 3, 3) whose rows
    are the local x (along the bar), y, z axes in global coordinates. Complex-safe."""
    d = Pj - Pi
    L = _rsqrt(np.sum(d * d, axis=1))
    ex = d / L[:, None]
    # reference: global z unless the bar is nearly vertical, then global x (real-part test)
    near_z = np.abs(ex[:, 2].real) > 0.9
    ref = np.zeros(Pi.shape, dtype=float)
    ref[~near_z, 2] = 1.0
    ref[near_z, 0] = 1.0
    ey = np.cross(ref, ex)
    ey = ey / _rsqrt(np.sum(ey * ey, axis=1))[:, None]
    ez = np.cross(ex, ey)
    R = np.stack([ex, ey, ez], axis=1)
    return L, R


def element_matrices(Pi, Pj, E: float, G: float):
    """Global element matrices ``K1`` (axial, per unit area) and ``K2`` (bending + torsion,
    per unit area²), each (b, 12, 12), for bars from Pi to Pj (b, 3). ``K_e = a K1 + a² K2``."""
    L, R = bar_frames(Pi, Pj)
    b = L.shape[0]
    dt = np.result_type(Pi.dtype, float)
    k1 = np.zeros((b, 12, 12), dtype=dt)
    k2 = np.zeros((b, 12, 12), dtype=dt)
    ea = E / L
    k1[:, 0, 0] = k1[:, 6, 6] = ea
    k1[:, 0, 6] = k1[:, 6, 0] = -ea
    I = 1.0 / (4.0 * np.pi)  # per a²
    J = 1.0 / (2.0 * np.pi)
    gj = G * J / L
    k2[:, 3, 3] = k2[:, 9, 9] = gj
    k2[:, 3, 9] = k2[:, 9, 3] = -gj
    c12 = 12 * E * I / L**3
    c6 = 6 * E * I / L**2
    c4 = 4 * E * I / L
    c2 = 2 * E * I / L
    # bending in the local xy plane (v, rz): dofs 1, 5, 7, 11
    for (r, c), v in {(1, 1): c12, (7, 7): c12, (1, 7): -c12, (1, 5): c6, (1, 11): c6,
                      (5, 7): -c6, (7, 11): -c6, (5, 5): c4, (11, 11): c4, (5, 11): c2,
                      # bending in the local xz plane (w, ry): dofs 2, 4, 8, 10
                      (2, 2): c12, (8, 8): c12, (2, 8): -c12, (2, 4): -c6, (2, 10): -c6,
                      (4, 8): c6, (8, 10): c6, (4, 4): c4, (10, 10): c4,
                      (4, 10): c2}.items():
        k2[:, r, c] = v
        k2[:, c, r] = v
    T = np.zeros((b, 12, 12), dtype=R.dtype)
    for blk in range(4):
        T[:, 3 * blk:3 * blk + 3, 3 * blk:3 * blk + 3] = R
    Tt = np.swapaxes(T, 1, 2)
    K1 = Tt @ k1 @ T
    K2 = Tt @ k2 @ T
    return K1, K2, L, T


def bar_dofs(bars: np.ndarray) -> np.ndarray:
    """(b, 12) global DOF indices of the bars' two end nodes."""
    c = np.arange(6)
    return np.concatenate([6 * bars[:, :1] + c, 6 * bars[:, 1:2] + c], axis=1)


def assemble(Ke: np.ndarray, bars: np.ndarray, n_nodes: int) -> sp.csr_matrix:
    """Sum element matrices (b, 12, 12) into the global (6k, 6k) CSR matrix."""
    dofs = bar_dofs(bars)
    rows = np.repeat(dofs, 12, axis=1).ravel()
    cols = np.tile(dofs, (1, 12)).ravel()
    n = 6 * n_nodes
    return sp.coo_matrix((Ke.ravel(), (rows, cols)), shape=(n, n)).tocsr()


# ---------------------------------------------------------------------------------------------
# mechanisms
def _fmt(v) -> str:
    v = np.asarray(v, float)
    v = np.where(np.abs(v) < 1e-9 * max(np.abs(v).max(), 1e-300), 0.0, v) + 0.0
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


def check_mechanism(frame: Frame, nodes: np.ndarray | None = None,
                    area: np.ndarray | None = None) -> None:
    """Raise KernelError naming the first mechanism found (before any solve).

    Detects: bars of zero length or without cross-section, nodes not connected to any bar (and
    not fully supported), and connected parts whose supports leave a rigid-body motion free
    (welded joints make every connected part rigid apart from such motions).
    """
    P = frame.nodes if nodes is None else nodes
    a = frame.area if area is None else area
    bars = frame.bars
    k = len(P)
    if frame.n_bars == 0:
        raise KernelError("the frame has no bars: add bars between its nodes")
    L = frame.lengths(P)
    scale = max(float(np.ptp(P, axis=0).max()), 1e-12)
    bad = np.flatnonzero(L <= 1e-9 * scale)
    if bad.size:
        i = int(bad[0])
        raise KernelError(f"bar {i} (nodes {bars[i, 0]}-{bars[i, 1]}) has zero length: merge "
                          f"its nodes or move them apart")
    bad = np.flatnonzero(~(np.asarray(a) > 0))
    if bad.size:
        i = int(bad[0])
        raise KernelError(f"bar {i} (nodes {bars[i, 0]}-{bars[i, 1]}) has no cross-section "
                          f"(area {a[i]:g}): give it a positive area or remove it")
    S = frame.support_mask
    deg = np.bincount(bars.ravel(), minlength=k)
    lonely = np.flatnonzero((deg == 0) & ~S.all(axis=1))
    if lonely.size:
        n = int(lonely[0])
        more = f" (and {lonely.size - 1} more)" if lonely.size > 1 else ""
        raise KernelError(f"node {n} is not connected to any bar{more}: remove it or connect it")
    g = sp.coo_matrix((np.ones(len(bars)), (bars[:, 0], bars[:, 1])), shape=(k, k))
    ncomp, lab = connected_components(g, directed=False)
    for comp in range(ncomp):
        ids = np.flatnonzero(lab == comp)
        if deg[ids].sum() == 0:
            continue
        X = P[ids]
        c = X.mean(axis=0)
        size = max(float(np.ptp(X, axis=0).max()), 1e-9)
        rows = []
        for n, x in zip(ids, X, strict=True):
            r = x - c
            # u = t + w x r, theta = w (w scaled by size for balance)
            Mu = np.hstack([np.eye(3), -_skew(r) / size])
            Mt = np.hstack([np.zeros((3, 3)), np.eye(3) / size])
            M = np.vstack([Mu, Mt])
            sel = S[n]
            if sel.any():
                rows.append(M[sel])
        where = (f"the part with nodes {ids[0]}..{ids[-1]} ({len(ids)} nodes)" if ncomp > 1
                 else "the frame")
        if not rows:
            raise KernelError(f"{where} has no supports: it can still translate and rotate "
                              f"freely; fix some nodes (supports)")
        A = np.vstack(rows)
        _, s, Vt = np.linalg.svd(A)
        s = np.r_[s, np.zeros(6 - len(s))]
        free = Vt[s <= 1e-9 * max(s.max(), 1.0)]
        if len(free):
            v = free[0]
            t, w = v[:3], v[3:] / size
            if np.linalg.norm(w) * size < 1e-9:
                raise KernelError(f"{where} can still translate along {_fmt(t / np.linalg.norm(t))}"
                                  f": add supports that fix that direction")
            wn = np.linalg.norm(w)
            q = c + np.cross(w, t) / wn**2
            raise KernelError(f"{where} can still rotate about the axis through {_fmt(q)} "
                              f"along {_fmt(w / wn)}: its supports are collinear or pinned; "
                              f"fix rotations or add supports off that axis")


def _skew(r):
    x, y, z = r
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])


# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class FrameSolution:
    """Everything a solve produces (kernel level; the optimizer reuses ``solve``)."""

    u: np.ndarray            # (6k,) full displacement vector
    f: np.ndarray            # (6k,) load vector
    free: np.ndarray         # (6k,) bool, free DOFs
    K: sp.csr_matrix         # full stiffness
    lu: object               # factorization of K_ff (scipy SuperLU)
    K1: np.ndarray           # (b, 12, 12)
    K2: np.ndarray
    T: np.ndarray            # (b, 12, 12) rotation
    lengths: np.ndarray
    area: np.ndarray

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve K x = rhs on the free DOFs (rhs (6k,) or (6k, m)); fixed DOFs get 0.

        Many right-hand sides (adjoints) go through the same SuperLU factors in one call: on a
        3,012-DOF wall unit 128 columns took 0.028 s, a dense Cholesky 0.18 s."""
        rhs = np.asarray(rhs, float)
        out = np.zeros_like(rhs)
        out[self.free] = self.lu.solve(np.ascontiguousarray(rhs[self.free]))
        return out

    @property
    def compliance(self) -> float:
        return float(self.f @ self.u)


def solve_frame(frame: Frame, nodes: np.ndarray | None = None, area: np.ndarray | None = None,
                loads: np.ndarray | None = None, *, check: bool = True) -> FrameSolution:
    """Assemble and solve ``K u = f`` (f from ``loads`` (k, 6) or the frame's loads)."""
    P = frame.nodes if nodes is None else np.asarray(nodes, float)
    a = frame.area if area is None else np.asarray(area, float)
    if check:
        check_mechanism(frame, P, a)
    E, G = frame.material["E"], frame.material["G"]
    bars = frame.bars
    K1, K2, L, T = element_matrices(P[bars[:, 0]], P[bars[:, 1]], E, G)
    Ke = a[:, None, None] * K1 + (a**2)[:, None, None] * K2
    k = len(P)
    K = assemble(Ke, bars, k)
    F = frame.load_vector if loads is None else np.asarray(loads, float)
    f = F.reshape(-1).copy()
    free = ~frame.support_mask.reshape(-1)
    f[~free] = 0.0
    Kff = K[free][:, free].tocsc()
    try:
        lu = spla.splu(Kff)
    except RuntimeError as e:  # pragma: no cover - check_mechanism catches the known cases
        raise KernelError(f"the frame's stiffness matrix is singular ({e}); check supports and "
                          f"connectivity") from None
    u = np.zeros(6 * k)
    u[free] = lu.solve(f[free])
    if not np.all(np.isfinite(u)):
        raise KernelError("the frame analysis produced non-finite displacements: the frame is "
                          "(nearly) a mechanism; check supports and connectivity")
    return FrameSolution(u, f, free, K, lu, K1, K2, T, L, a)


def axial_stress(P, bars, u, E):
    """Linearized axial stress (b,): E e·(u_j − u_i)/l, and the exact-strain version."""
    U = u.reshape(-1, 6)[:, :3]
    d = P[bars[:, 1]] - P[bars[:, 0]]
    du = U[bars[:, 1]] - U[bars[:, 0]]
    L = np.sqrt(np.sum(d * d, axis=1))
    lin = E * np.sum(d * du, axis=1) / L**2
    dd = d + du
    exact = E * (np.sqrt(np.sum(dd * dd, axis=1)) - L) / L
    return lin, exact


def end_forces(sol: FrameSolution, bars) -> np.ndarray:
    """Local end forces (b, 12): k_local · T · u_e."""
    dofs = bar_dofs(bars)
    ue = sol.u[dofs]
    a = sol.area
    Ke = a[:, None, None] * sol.K1 + (a**2)[:, None, None] * sol.K2
    fe = np.einsum("bij,bj->bi", Ke, ue)
    return np.einsum("bij,bj->bi", sol.T, fe)


@dataclasses.dataclass
class FrameAnalysis:
    """Results of ``frame.analyze`` (one output port per field).

    displacements: (k, 3) metres; rotations: (k, 3) radians
    axial_force: (b,) N, tension positive (linear)
    axial_stress: (b,) Pa, linearized E e·(u_j − u_i)/l (used by constraints)
    axial_stress_exact: (b,) Pa, E (|p_j + u_j − p_i − u_i| − l)/l
    bending_stress: (b,) Pa, max over both ends of |M| r / I at the outer fibre
    stress_ratio: (b,) max(|σ_axial| + σ_bending) / σ_yield (combined, informative)
    compliance: fᵀu (J)
    reactions: (k, 6) support reactions (N, N·m), zero on free DOFs
    frame: the input frame with ``attrs['bar_values']`` = axial stress ratio (for pictures)
    """

    displacements: np.ndarray
    rotations: np.ndarray
    axial_force: np.ndarray
    axial_stress: np.ndarray
    axial_stress_exact: np.ndarray
    bending_stress: np.ndarray
    stress_ratio: np.ndarray
    compliance: float
    reactions: np.ndarray
    frame: Frame


def analyze(frame: Frame, loads: np.ndarray | None = None) -> FrameAnalysis:
    """Linear static analysis of ``frame`` under its loads (or ``loads`` (k, 6))."""
    sol = solve_frame(frame, loads=loads)
    P, bars, E = frame.nodes, frame.bars, frame.material["E"]
    lin, exact = axial_stress(P, bars, sol.u, E)
    fl = end_forces(sol, bars)
    a = frame.area
    I = a**2 / (4 * np.pi)
    r = np.sqrt(a / np.pi)
    m1 = np.sqrt(fl[:, 4] ** 2 + fl[:, 5] ** 2)
    m2 = np.sqrt(fl[:, 10] ** 2 + fl[:, 11] ** 2)
    sb = np.maximum(m1, m2) * r / I
    k = frame.n_nodes
    R = (sol.K @ sol.u).reshape(k, 6)
    F = (frame.load_vector if loads is None else np.asarray(loads, float)).reshape(k, 6)
    R = np.where(frame.support_mask, R - F, 0.0)
    U = sol.u.reshape(k, 6)
    sy = frame.material["sigma_yield"]
    ratio = np.abs(lin) / sy
    out = frame.replace(attrs={**frame.attrs, "bar_values": ratio,
                               "bar_values_name": "axial stress ratio"})
    return FrameAnalysis(U[:, :3].copy(), U[:, 3:].copy(), lin * a, lin, exact, sb,
                         (np.abs(lin) + sb) / sy, sol.compliance, R, out)
