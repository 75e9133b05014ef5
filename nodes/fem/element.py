"""Flat triangular facet shell element, vectorized over all faces.

Element = constant-strain membrane (CST) + discrete Kirchhoff triangle plate bending (DKT,
Batoz, Bathe & Ho 1980, explicit form) + a small drilling stiffness, 6 DOF per node
``(ux, uy, uz, rx, ry, rz)``, linear isotropic elastic, small displacements.

Conventions
-----------
* Face-local frame per face (rows of ``R``): ``e1`` along edge 0→1, ``n`` the unit normal of the
  face's winding, ``e2 = n × e1``. Local node coordinates ``(x_i, y_i)`` with node 0 at the origin.
* Rotations are right-hand rotation vectors: ``θx = ∂w/∂y``, ``θy = -∂w/∂x`` in the local frame.
* Curvatures ``κ = (-w,xx, -w,yy, -2 w,xy)``; the strain at height ``z`` along ``n`` is
  ``ε_m + z κ``; moments ``M = D_b κ`` (N·m/m), so the stress on the top face (``z = +t/2``) is
  ``N/t + 6 M / t²``.
* Drilling: penalty ``k_d Σ_i (θz_i − ω)²`` with ``ω = (∂v/∂x − ∂u/∂y)/2`` the CST's rigid
  in-plane rotation and ``k_d = drill · E · t · A``; it leaves exactly 6 zero-energy modes of a
  free element (the rigid motions) and stops coplanar facets from being singular about ``n``.

Every function takes arrays with a leading face axis ``m``; there is no Python loop over faces.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "face_frames", "local_coordinates", "membrane_B", "dkt_B", "dkt_gauss_points",
    "membrane_D", "bending_D", "element_stiffness_local", "element_stiffness_global",
    "transformation", "LOCAL_MEMBRANE", "LOCAL_BENDING", "LOCAL_DRILL", "LOCAL_OPT",
    "membrane_opt", "opt_beta0",
]

# positions of the sub-element DOFs inside the 18 local element DOFs (node-major, 6 per node)
LOCAL_MEMBRANE = np.array([0, 1, 6, 7, 12, 13])          # u1 v1 u2 v2 u3 v3
LOCAL_BENDING = np.array([2, 3, 4, 8, 9, 10, 14, 15, 16])  # w1 θx1 θy1 ...
LOCAL_DRILL = np.array([5, 11, 17])                       # θz1 θz2 θz3


def face_frames(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-face rotation matrices ``R`` (m, 3, 3) (rows e1, e2, n) and areas (m,)."""
    P = V[F]
    a = P[:, 1] - P[:, 0]
    b = P[:, 2] - P[:, 0]
    c = np.cross(a, b)
    dbl = np.linalg.norm(c, axis=1)
    la = np.linalg.norm(a, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = c / dbl[:, None]
        e1 = a / la[:, None]
    e2 = np.cross(n, e1)
    R = np.stack([e1, e2, n], axis=1)
    return R, 0.5 * dbl


def local_coordinates(V: np.ndarray, F: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Local 2D node coordinates (m, 3, 2) with node 0 at the origin."""
    P = V[F] - V[F][:, :1]
    return np.einsum("mij,mkj->mki", R[:, :2], P)


def membrane_D(E: float, nu: float, t) -> np.ndarray:
    """Plane-stress membrane rigidity ``t·E/(1-ν²)[...]`` (3×3, or (m,3,3) for array t)."""
    t = np.asarray(t, dtype=float)
    C = E / (1.0 - nu * nu) * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0],
                                        [0.0, 0.0, 0.5 * (1.0 - nu)]])
    return t[..., None, None] * C


def bending_D(E: float, nu: float, t) -> np.ndarray:
    """Plate bending rigidity ``t³/12 · E/(1-ν²)[...]``."""
    t = np.asarray(t, dtype=float)
    return membrane_D(E, nu, t ** 3 / 12.0)


def membrane_B(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CST strain-displacement matrices (m, 3, 6), area (m,), rotation row (m, 6).

    ``ε = B u`` with ``u = (u1, v1, u2, v2, u3, v3)``; ``ω = b_ω · u`` is the in-plane rotation.
    """
    x, y = xy[..., 0], xy[..., 1]
    x1, x2, x3 = x[:, 0], x[:, 1], x[:, 2]
    y1, y2, y3 = y[:, 0], y[:, 1], y[:, 2]
    A2 = (x2 - x1) * (y3 - y1) - (x3 - x1) * (y2 - y1)
    # dN_i/dx = (y_j - y_k)/2A, dN_i/dy = (x_k - x_j)/2A, (i, j, k) cyclic
    bx = np.stack([y2 - y3, y3 - y1, y1 - y2], axis=1) / A2[:, None]
    by = np.stack([x3 - x2, x1 - x3, x2 - x1], axis=1) / A2[:, None]
    m = xy.shape[0]
    B = np.zeros((m, 3, 6))
    B[:, 0, 0::2] = bx
    B[:, 1, 1::2] = by
    B[:, 2, 0::2] = by
    B[:, 2, 1::2] = bx
    bw = np.zeros((m, 6))
    bw[:, 0::2] = -0.5 * by
    bw[:, 1::2] = 0.5 * bx
    return B, 0.5 * A2, bw


def _opt_data(xy: np.ndarray, nu: float):
    """Geometry terms of the ANDES OPT membrane (Felippa 2003), per element.

    Returns L (m, 9, 3) without the thickness factor, Te (m, 3, 3), Q1..Q3 (m, 3, 3),
    Tθu (m, 3, 9) and the signed area (m,). DOF order per element: (u1 v1 θ1 u2 v2 θ2 u3 v3 θ3).
    """
    x, y = xy[..., 0], xy[..., 1]
    x1, x2, x3 = x[:, 0], x[:, 1], x[:, 2]
    y1, y2, y3 = y[:, 0], y[:, 1], y[:, 2]
    x12, x21, x23, x32, x31, x13 = x1 - x2, x2 - x1, x2 - x3, x3 - x2, x3 - x1, x1 - x3
    y12, y21, y23, y32, y31, y13 = y1 - y2, y2 - y1, y2 - y3, y3 - y2, y3 - y1, y1 - y3
    A = 0.5 * (x21 * y31 - x31 * y21)
    ab = _OPT_ALPHA_B
    m = xy.shape[0]
    Lm = np.zeros((m, 9, 3))
    for r, (ya, xb, yk, yl, xk, xl, p1, q1, p2, q2) in enumerate([
            (y23, x32, y13, y21, x31, x12, x31, y13, x12, y21),
            (y31, x13, y21, y32, x12, x23, x12, y21, x23, y32),
            (y12, x21, y32, y13, x23, x31, x23, y32, x31, y13)]):
        Lm[:, 3 * r, 0] = ya
        Lm[:, 3 * r, 2] = xb
        Lm[:, 3 * r + 1, 1] = xb
        Lm[:, 3 * r + 1, 2] = ya
        Lm[:, 3 * r + 2, 0] = ab / 6.0 * ya * (yk - yl)
        Lm[:, 3 * r + 2, 1] = ab / 6.0 * xb * (xk - xl)
        Lm[:, 3 * r + 2, 2] = ab / 3.0 * (p1 * q1 - p2 * q2)
    Lm *= 0.5
    l21, l32, l13 = x21 ** 2 + y21 ** 2, x32 ** 2 + y32 ** 2, x13 ** 2 + y13 ** 2
    Te = np.stack([
        np.stack([y23 * y13 * l21, y31 * y21 * l32, y12 * y32 * l13], -1),
        np.stack([x23 * x13 * l21, x31 * x21 * l32, x12 * x32 * l13], -1),
        np.stack([(y23 * x31 + x32 * y13) * l21, (y31 * x12 + x13 * y21) * l32,
                  (y12 * x23 + x21 * y32) * l13], -1)], 1) / (4.0 * A * A)[:, None, None]
    b = _OPT_BETA
    inv = np.stack([1.0 / l21, 1.0 / l32, 1.0 / l13], -1)[:, :, None]  # rows scaled per side

    def Q(idx):
        return (2.0 * A / 3.0)[:, None, None] * inv * np.asarray(
            [[b[i] for i in row] for row in idx], float)[None]

    Q1 = Q([(1, 2, 3), (4, 5, 6), (7, 8, 9)])
    Q2 = Q([(9, 7, 8), (3, 1, 2), (6, 4, 5)])
    Q3 = Q([(5, 6, 4), (8, 9, 7), (2, 3, 1)])
    A4 = 4.0 * A
    T = np.zeros((m, 3, 9))
    for r in range(3):
        T[:, r, [0, 3, 6]] = np.stack([x32, x13, x21], -1)
        T[:, r, [1, 4, 7]] = np.stack([y32, y13, y21], -1)
        T[:, r, 3 * r + 2] = A4
    T /= A4[:, None, None]
    return Lm, Te, Q1, Q2, Q3, T, A


_OPT_ALPHA_B = 1.5
# β1..β9 of the OPT signature (index 0 unused)
_OPT_BETA = (None, 1.0, 2.0, 1.0, 0.0, 1.0, -1.0, -1.0, -1.0, -2.0)


def opt_beta0(nu: float) -> float:
    """β0 of the OPT element for an isotropic material: max((1 − 4ν²)/2, 0.01)."""
    return max(0.5 * (1.0 - 4.0 * nu * nu), 0.01)


def membrane_opt(xy: np.ndarray, E: float, nu: float, t) -> tuple[np.ndarray, np.ndarray]:
    """ANDES OPT membrane with corner drilling rotations (Felippa 2003), vectorized.

    Returns the stiffness (m, 9, 9) in DOF order (u1 v1 θ1 u2 v2 θ2 u3 v3 θ3) and the strain
    matrix at the centroid (m, 3, 9). ``K = K_basic + K_higher``: the basic part
    ``L C Lᵀ / (A t)`` (α_b = 3/2) passes the patch test; the higher-order part
    ``(3/4) β0 A t Tθuᵀ (Σ_mid Qᵀ Teᵀ C Te Q) Tθu`` stabilizes the three deviatoric rotation
    modes, with Q4..Q6 the mid-side averages of Q1..Q3.
    """
    m = xy.shape[0]
    t = np.broadcast_to(np.asarray(t, dtype=float), (m,))
    C = membrane_D(E, nu, 1.0)
    Lm, Te, Q1, Q2, Q3, T, A = _opt_data(xy, nu)
    L = Lm * t[:, None, None]
    V = A * t
    Kb = (L @ C @ L.transpose(0, 2, 1)) / V[:, None, None]
    Cn = Te.transpose(0, 2, 1) @ C @ Te
    Kr = np.zeros((m, 3, 3))
    for Qa, Qb in ((Q1, Q2), (Q2, Q3), (Q3, Q1)):
        Qm = 0.5 * (Qa + Qb)
        Kr += Qm.transpose(0, 2, 1) @ Cn @ Qm
    Kr *= (0.75 * opt_beta0(nu) * V)[:, None, None]
    Kh = T.transpose(0, 2, 1) @ Kr @ T
    Bc = Lm.transpose(0, 2, 1) / A[:, None, None] + 0.5 * (Te @ (Q1 + Q2 + Q3) @ T)
    return Kb + Kh, Bc


def dkt_gauss_points() -> tuple[np.ndarray, np.ndarray]:
    """Three-point (edge-midpoint) rule on the reference triangle: points (3, 2), weights (3,)."""
    pts = np.array([[0.5, 0.0], [0.5, 0.5], [0.0, 0.5]])
    return pts, np.full(3, 1.0 / 6.0)


def _quadratic_shape_derivatives(xi: float, eta: float) -> tuple[np.ndarray, np.ndarray]:
    """d/dξ and d/dη of the 6-node quadratic shape functions (corners 1-3, mid-sides 23, 31, 12)."""
    z = 1.0 - xi - eta
    dxi = np.array([
        -(4.0 * z - 1.0) * 1.0,        # N1 = z(2z-1)
        4.0 * xi - 1.0,                # N2 = ξ(2ξ-1)
        0.0,                           # N3 = η(2η-1)
        4.0 * eta,                     # N4 = 4ξη (side 23)
        -4.0 * eta,                    # N5 = 4ηz (side 31)
        4.0 * (z - xi),                # N6 = 4ξz (side 12)
    ])
    deta = np.array([
        -(4.0 * z - 1.0),
        0.0,
        4.0 * eta - 1.0,
        4.0 * xi,
        4.0 * (z - eta),
        -4.0 * xi,
    ])
    return dxi, deta


def _dkt_coefficients(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Matrices ``Cx, Cy`` (m, 9, 6) with ``Hx = Cx @ N``, ``Hy = Cy @ N`` (N the 6 quadratics)."""
    x, y = xy[..., 0], xy[..., 1]
    # sides k = 4, 5, 6 are (i, j) = (2, 3), (3, 1), (1, 2)  (1-based)
    xij = np.stack([x[:, 1] - x[:, 2], x[:, 2] - x[:, 0], x[:, 0] - x[:, 1]], axis=1)
    yij = np.stack([y[:, 1] - y[:, 2], y[:, 2] - y[:, 0], y[:, 0] - y[:, 1]], axis=1)
    l2 = xij ** 2 + yij ** 2
    a = -xij / l2
    b = 0.75 * xij * yij / l2
    c = (0.25 * xij ** 2 - 0.5 * yij ** 2) / l2
    d = -yij / l2
    e = (0.25 * yij ** 2 - 0.5 * xij ** 2) / l2
    m = xy.shape[0]
    Cx = np.zeros((m, 9, 6))
    Cy = np.zeros((m, 9, 6))
    # column index of N4, N5, N6 is 3, 4, 5; side index s: 0 ↔ k=4, 1 ↔ k=5, 2 ↔ k=6
    # node 1 uses sides 6 (s=2) and 5 (s=1); node 2 uses 4 (0) and 6 (2); node 3 uses 5 (1), 4 (0)
    for node, (sp, sm) in enumerate([(2, 1), (0, 2), (1, 0)]):
        r = 3 * node
        # Hx rows
        Cx[:, r, 3 + sp] = 1.5 * a[:, sp]
        Cx[:, r, 3 + sm] = -1.5 * a[:, sm]
        Cx[:, r + 1, 3 + sp] = b[:, sp]
        Cx[:, r + 1, 3 + sm] = b[:, sm]
        Cx[:, r + 2, node] = 1.0
        Cx[:, r + 2, 3 + sp] = -c[:, sp]
        Cx[:, r + 2, 3 + sm] = -c[:, sm]
        # Hy rows
        Cy[:, r, 3 + sp] = 1.5 * d[:, sp]
        Cy[:, r, 3 + sm] = -1.5 * d[:, sm]
        Cy[:, r + 1, node] = -1.0
        Cy[:, r + 1, 3 + sp] = e[:, sp]
        Cy[:, r + 1, 3 + sm] = e[:, sm]
        Cy[:, r + 2, 3 + sp] = -b[:, sp]
        Cy[:, r + 2, 3 + sm] = -b[:, sm]
    return Cx, Cy


def dkt_B(xy: np.ndarray, xi: float, eta: float, coefficients=None) -> np.ndarray:
    """DKT curvature matrix (m, 3, 9) at reference point (ξ, η): ``κ = B (w, θx, θy)_{1..3}``.

    ``coefficients``: the per-element ``(Cx, Cy)`` when already computed.
    """
    Cx, Cy = _dkt_coefficients(xy) if coefficients is None else coefficients
    dxi, deta = _quadratic_shape_derivatives(xi, eta)
    Hx_xi = Cx @ dxi
    Hx_eta = Cx @ deta
    Hy_xi = Cy @ dxi
    Hy_eta = Cy @ deta
    x, y = xy[..., 0], xy[..., 1]
    x31 = (x[:, 2] - x[:, 0])[:, None]
    x12 = (x[:, 0] - x[:, 1])[:, None]
    y31 = (y[:, 2] - y[:, 0])[:, None]
    y12 = (y[:, 0] - y[:, 1])[:, None]
    A2 = x31 * y12 - x12 * y31
    # ξ = ξ(x, y): ∂/∂x = (y31 ∂ξ + y12 ∂η)/2A, ∂/∂y = (-x31 ∂ξ - x12 ∂η)/2A
    B = np.stack([
        y31 * Hx_xi + y12 * Hx_eta,
        -x31 * Hy_xi - x12 * Hy_eta,
        -x31 * Hx_xi - x12 * Hx_eta + y31 * Hy_xi + y12 * Hy_eta,
    ], axis=1)
    return B / A2[:, :, None]


LOCAL_OPT = np.array([0, 1, 5, 6, 7, 11, 12, 13, 17])  # u v θz of the 3 nodes


def element_stiffness_local(xy: np.ndarray, E: float, nu: float, t,
                            drill: float = 1e-3, membrane: str = "cst") -> np.ndarray:
    """Local 18×18 stiffness (m, 18, 18) from local node coordinates (m, 3, 2).

    membrane: ``"cst"`` (constant strain + drilling penalty ``drill``) or ``"opt"`` (ANDES OPT
    with true drilling rotations; ``drill`` is then not used).
    """
    m = xy.shape[0]
    t = np.broadcast_to(np.asarray(t, dtype=float), (m,))
    K = np.zeros((m, 18, 18))
    if membrane == "opt":
        Kopt, _ = membrane_opt(xy, E, nu, t)
        K[:, LOCAL_OPT[:, None], LOCAL_OPT[None, :]] += Kopt
    elif membrane == "cst":
        Bm, A, bw = membrane_B(xy)
        Dm = membrane_D(E, nu, t)
        Km = A[:, None, None] * (Bm.transpose(0, 2, 1) @ (Dm @ Bm))
        K[:, LOCAL_MEMBRANE[:, None], LOCAL_MEMBRANE[None, :]] += Km
        if drill > 0:
            # g_i · u = θz_i − ω, over the 9 DOFs (u1 v1 u2 v2 u3 v3 θz1 θz2 θz3)
            kd = drill * E * t * A
            idx = np.concatenate([LOCAL_MEMBRANE, LOCAL_DRILL])
            G = np.zeros((m, 3, 9))
            G[:, :, :6] = -bw[:, None, :]
            G[:, [0, 1, 2], [6, 7, 8]] = 1.0
            Kd = kd[:, None, None] * (G.transpose(0, 2, 1) @ G)
            K[:, idx[:, None], idx[None, :]] += Kd
    else:
        raise ValueError(f"membrane must be 'cst' or 'opt', got {membrane!r}")
    _, A, _ = membrane_B(xy)
    Db = bending_D(E, nu, t)
    pts, wts = dkt_gauss_points()
    Kb = np.zeros((m, 9, 9))
    coef = _dkt_coefficients(xy)
    for (xi, eta), w in zip(pts, wts, strict=True):  # 3 quadrature points, not faces
        Bb = dkt_B(xy, xi, eta, coef)
        Kb += (w * 2.0 * A)[:, None, None] * (Bb.transpose(0, 2, 1) @ (Db @ Bb))
    K[:, LOCAL_BENDING[:, None], LOCAL_BENDING[None, :]] += Kb
    return K


def transformation(R: np.ndarray) -> np.ndarray:
    """Block-diagonal (m, 18, 18) map from global to local element DOFs."""
    m = R.shape[0]
    T = np.zeros((m, 18, 18))
    for b in range(6):
        T[:, 3 * b:3 * b + 3, 3 * b:3 * b + 3] = R
    return T


def element_stiffness_global(V: np.ndarray, F: np.ndarray, E: float, nu: float, t,
                             drill: float = 1e-3, membrane: str = "cst"
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Global element stiffness (m, 18, 18), frames R (m, 3, 3) and areas (m,)."""
    R, area = face_frames(V, F)
    xy = local_coordinates(V, F, R)
    Kl = element_stiffness_local(xy, E, nu, t, drill, membrane)
    # K_g = Tᵀ K_l T with T block-diagonal (six 3×3 blocks R): batched matmuls
    T = transformation(R)
    Kg = T.transpose(0, 2, 1) @ Kl @ T
    return 0.5 * (Kg + Kg.transpose(0, 2, 1)), R, area
