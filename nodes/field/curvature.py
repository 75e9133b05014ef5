"""Per-vertex principal curvatures and directions, mean and Gaussian curvature.

Method: per-face second fundamental form from normal variation (Rusinkiewicz 2004,
"Estimating curvatures and their derivatives on triangle meshes"), fully vectorized:

1. vertex normals ``n_i`` with Max's weights (exact on spheres);
2. per face, in an orthonormal face frame (u, v), the symmetric 2x2 tensor II minimizing
   ``Σ_edges |II [e·u, e·v] − [Δn·u, Δn·v]|²`` (six equations, three unknowns);
3. each face tensor is re-expressed in the vertex frames of its corners (the vertex frame is
   rotated into the face plane first) and averaged with Meyer's mixed-Voronoi corner areas;
4. eigen-decomposition of the 2x2 vertex tensors: ``κ1 ≥ κ2``, directions ``d1 ⟂ d2``.

Sign: curvature is positive where the surface bends away from its normal (a sphere with
outward normals has ``κ1 = κ2 = 1/r``). ``mean = (κ1 + κ2)/2``, ``gauss = κ1 κ2``.
:func:`angle_defect_gaussian` gives the Gauss–Bonnet-exact discrete Gaussian curvature
(Meyer 2003) as an alternative.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fabflow.nodes.geometry import operators as op
from fabflow.nodes.geometry.frames import vertex_tangent_frames

__all__ = ["CurvatureResult", "principal_curvatures", "angle_defect_gaussian",
           "mean_curvature_normal"]


@dataclasses.dataclass
class CurvatureResult:
    k1: np.ndarray  # (n,) maximal principal curvature, 1/m
    k2: np.ndarray  # (n,) minimal principal curvature
    d1: np.ndarray  # (n, 3) unit direction of k1
    d2: np.ndarray  # (n, 3) unit direction of k2
    mean: np.ndarray  # (n,)
    gauss: np.ndarray  # (n,)
    normals: np.ndarray  # (n, 3)


def _corner_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Meyer mixed-Voronoi area of each face corner, (m, 3) (sums to the face area)."""
    A = op.face_areas(V, F)
    P = V[F]
    E = P[:, [2, 0, 1]] - P[:, [1, 2, 0]]
    l2 = np.einsum("fkc,fkc->fk", E, E)
    cot = op.cotangents(V, F)
    lc = l2 * cot
    corner = (lc[:, [1, 2, 0]] + lc[:, [2, 0, 1]]) / 8.0
    obtuse = (l2[:, [1, 2, 0]] + l2[:, [2, 0, 1]] - l2) < 0
    anyob = obtuse.any(axis=1)
    corner[anyob] = np.where(obtuse[anyob], 0.5, 0.25) * A[anyob, None]
    return corner


def _rotate_frames(u: np.ndarray, v: np.ndarray, new_n: np.ndarray):
    """Rotate frames (u, v) (normal u×v) about the axis taking their normal onto ``new_n``."""
    old_n = np.cross(u, v)
    ndot = np.einsum("ij,ij->i", old_n, new_n)
    flip = ndot <= -1.0 + 1e-12
    perp = new_n - ndot[:, None] * old_n
    with np.errstate(divide="ignore", invalid="ignore"):
        dperp = (old_n + new_n) / (1.0 + ndot)[:, None]
    dperp[flip] = 0.0
    nu = u - dperp * np.einsum("ij,ij->i", perp, u)[:, None]
    nv = v - dperp * np.einsum("ij,ij->i", perp, v)[:, None]
    nu[flip], nv[flip] = -u[flip], -v[flip]
    return nu, nv


def principal_curvatures(V, F, normals: np.ndarray | None = None) -> CurvatureResult:
    """Principal curvatures and directions per vertex (see the module docstring).

    normals: optional (n, 3) unit vertex normals (default: Max's weights, see
    :func:`~fabflow.nodes.geometry.operators.max_vertex_normals`). Vertices without a
    non-degenerate incident face get zero curvature and an arbitrary tangent frame.
    """
    V, F = op.as_arrays(V, F)
    n, m = V.shape[0], F.shape[0]
    e1v, e2v, N = vertex_tangent_frames(V, F)
    if normals is None:
        normals = op.max_vertex_normals(V, F)
    N = np.asarray(normals, dtype=np.float64)
    N = N / np.maximum(np.linalg.norm(N, axis=1), 1e-300)[:, None]
    N[np.linalg.norm(N, axis=1) < 0.5] = (0.0, 0.0, 1.0)  # unreferenced vertices
    # re-orthogonalize the frames to the supplied normals
    e1v = e1v - np.einsum("ij,ij->i", e1v, N)[:, None] * N
    bad = np.linalg.norm(e1v, axis=1) < 1e-8
    e1v[bad] = np.cross(N[bad], np.eye(3)[np.argmin(np.abs(N[bad]), axis=1)])
    e1v /= np.linalg.norm(e1v, axis=1)[:, None]
    e2v = np.cross(N, e1v)
    P = V[F]
    Nf = op.face_normals(V, F)
    E = P[:, [2, 0, 1]] - P[:, [1, 2, 0]]  # edge opposite corner k: from k+1 to k+2
    dN = N[F][:, [2, 0, 1]] - N[F][:, [1, 2, 0]]
    # face frame
    uf = E[:, 2]
    ul = np.linalg.norm(uf, axis=1)
    ok = (ul > 0) & (np.linalg.norm(Nf, axis=1) > 0.5)
    uf = np.where(ok[:, None], uf / np.where(ul > 0, ul, 1.0)[:, None], 0.0)
    vf = np.cross(Nf, uf)
    eu = np.einsum("fkc,fc->fk", E, uf)
    ev = np.einsum("fkc,fc->fk", E, vf)
    nu = np.einsum("fkc,fc->fk", dN, uf)
    nv = np.einsum("fkc,fc->fk", dN, vf)
    # least squares for (e, f, g): rows [eu, ev, 0] -> nu, [0, eu, ev] -> nv
    AtA = np.zeros((m, 3, 3))
    Atb = np.zeros((m, 3))
    AtA[:, 0, 0] = (eu * eu).sum(1)
    AtA[:, 0, 1] = (eu * ev).sum(1)
    AtA[:, 1, 1] = (ev * ev + eu * eu).sum(1)
    AtA[:, 1, 2] = (eu * ev).sum(1)
    AtA[:, 2, 2] = (ev * ev).sum(1)
    AtA[:, 1, 0], AtA[:, 2, 1] = AtA[:, 0, 1], AtA[:, 1, 2]
    Atb[:, 0] = (eu * nu).sum(1)
    Atb[:, 1] = (ev * nu + eu * nv).sum(1)
    Atb[:, 2] = (ev * nv).sum(1)
    scale = np.maximum(np.trace(AtA, axis1=1, axis2=2), 1e-300)
    AtA[~ok] = np.eye(3)
    Atb[~ok] = 0.0
    reg = 1e-12 * scale[:, None, None] * np.eye(3)
    efg = np.linalg.solve(AtA + reg, Atb[..., None])[..., 0]
    efg[~ok] = 0.0
    # transfer to the vertex frames of each corner, weighted by corner areas
    w = _corner_areas(V, F) * ok[:, None]
    T = np.zeros((n, 3))
    wsum = np.bincount(F.reshape(-1), weights=w.reshape(-1), minlength=n)
    for k in range(3):
        vi = F[:, k]
        pu, pv = _rotate_frames(e1v[vi], e2v[vi], Nf)
        a, b = np.einsum("ij,ij->i", pu, uf), np.einsum("ij,ij->i", pu, vf)
        c, d = np.einsum("ij,ij->i", pv, uf), np.einsum("ij,ij->i", pv, vf)
        e, f, g = efg[:, 0], efg[:, 1], efg[:, 2]
        ep = a * a * e + 2 * a * b * f + b * b * g
        fp = a * c * e + (a * d + b * c) * f + b * d * g
        gp = c * c * e + 2 * c * d * f + d * d * g
        wk = w[:, k]
        for col, val in enumerate((ep, fp, gp)):
            T[:, col] += np.bincount(vi, weights=wk * val, minlength=n)
    has = wsum > 0
    T[has] /= wsum[has, None]
    T[~has] = 0.0
    e, f, g = T[:, 0], T[:, 1], T[:, 2]
    mean = 0.5 * (e + g)
    rad = np.sqrt(0.25 * (e - g) ** 2 + f * f)
    k1, k2 = mean + rad, mean - rad
    # eigenvector of k1 in (e1v, e2v) coordinates: angle θ with tan 2θ = 2f / (e − g)
    theta = 0.5 * np.arctan2(2 * f, e - g)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    d1 = c * e1v + s * e2v
    d2 = np.cross(N, d1)
    return CurvatureResult(k1=k1, k2=k2, d1=d1, d2=d2, mean=mean, gauss=k1 * k2, normals=N)


def angle_defect_gaussian(V, F) -> np.ndarray:
    """Pointwise discrete Gaussian curvature ``(2π − Σθ) / A_mixed`` (interior vertices);
    boundary vertices use ``π − Σθ`` (geodesic-curvature defect)."""
    V, F = op.as_arrays(V, F)
    n = V.shape[0]
    ang = op.corner_angles(V, F)
    s = np.bincount(F.reshape(-1), weights=ang.reshape(-1), minlength=n)
    area = np.bincount(F.reshape(-1), weights=_corner_areas(V, F).reshape(-1), minlength=n)
    full = np.full(n, 2 * np.pi)
    loops = op.boundary_loops(F)
    if loops:
        full[np.concatenate(loops)] = np.pi
    out = np.zeros(n)
    ok = area > 0
    out[ok] = (full[ok] - s[ok]) / area[ok]
    return out


def mean_curvature_normal(V, F) -> np.ndarray:
    """Meyer's mean-curvature normal ``H n = (L V) / (2 A_mixed)`` (n, 3) (sign: points along
    the outward normal for a convex closed surface with outward-oriented faces)."""
    V, F = op.as_arrays(V, F)
    n = V.shape[0]
    area = np.bincount(F.reshape(-1), weights=_corner_areas(V, F).reshape(-1), minlength=n)
    LV = op.cotan_laplacian(V, F) @ V
    out = np.zeros((n, 3))
    ok = area > 0
    out[ok] = LV[ok] / (2 * area[ok, None])
    return out
