"""Measures and discrete differential operators on triangle meshes (vectorized numpy/scipy).

Face areas and normals, corner angles, vertex normals, cotangent Laplacian, mass matrix, face
gradient and divergence, unique edges and boundary loops: the geometry every domain shares.

Conventions (shared by every field kernel in fabflow):

* ``V`` (n, 3) float64 vertex positions, ``F`` (m, 3) int vertex ids per face.
* Corner ``k`` of face ``f`` is vertex ``F[f, k]``; the edge *opposite* corner ``k`` is
  ``(F[f, k+1], F[f, k+2])`` (indices mod 3). ``cotangents(V, F)[f, k]`` is the cotangent of the
  angle at corner ``k`` and therefore the weight of that opposite edge.
* :func:`cotan_laplacian` is **positive semidefinite**: ``L = -igl.cotmatrix(V, F)``, the same
  sign as potpourri3d, robust_laplacian and gpytoolbox. ``x @ L @ x = ∫|∇x|² >= 0``; the
  discrete Laplace–Beltrami operator is ``Δ ≈ -M⁻¹ L``.
* :func:`face_gradient` has libigl's row layout (``igl.grad``): rows ``[0, m)`` are the x
  components of all faces, ``[m, 2m)`` the y components, ``[2m, 3m)`` the z components.
* :func:`divergence` is the weak (integrated) divergence ``D = -Gᵀ T`` with ``T`` the face areas
  repeated three times, so that ``D @ G == -L`` exactly (up to round-off) and, for a per-face
  vector field ``X`` stacked as ``[X_x, X_y, X_z]``, ``(D X)_i = Σ_f A_f ∇φ_i · X_f`` with a sign
  such that ``D ∇u = Δu`` integrated over vertex cells.

Degenerate triangles: cotangents are clipped to ``[-clamp, clamp]`` (no NaN or inf ever leaves
this module); :func:`cotangents_with_count` returns how many entries were clipped so that nodes
can warn. Zero-area faces contribute zero gradients and zero normals.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = [
    "face_areas", "face_normals", "vertex_normals", "corner_angles", "cotangents",
    "cotangents_with_count", "cotan_laplacian", "mass_matrix", "face_gradient", "divergence",
    "laplacian_from_cotangents", "boundary_loops", "edges_unique", "mean_edge_length",
    "area_weighted_vertex_normals", "max_vertex_normals", "as_arrays",
]

_TINY = 1e-300


def as_arrays(V, F) -> tuple[np.ndarray, np.ndarray]:
    """``(V, F)`` as contiguous float64 (n, 3) and int64 (m, 3) arrays."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    if F.size == 0:
        F = F.reshape(0, 3)
    return V, F


def _edge_vectors(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m, 3, 3): ``E[:, k]`` = vector of the edge opposite corner k, from corner k+1 to k+2."""
    P = V[F]  # (m, 3, 3)
    return P[:, [2, 0, 1]] - P[:, [1, 2, 0]]


def _double_area_vectors(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    P = V[F]
    return np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])


def face_areas(V, F) -> np.ndarray:
    """Triangle areas, (m,)."""
    V, F = as_arrays(V, F)
    return 0.5 * np.linalg.norm(_double_area_vectors(V, F), axis=1)


def face_normals(V, F) -> np.ndarray:
    """Unit face normals (m, 3) following the face orientation; zero for zero-area faces."""
    V, F = as_arrays(V, F)
    N = _double_area_vectors(V, F)
    nrm = np.linalg.norm(N, axis=1)
    out = np.zeros_like(N)
    ok = nrm > _TINY
    out[ok] = N[ok] / nrm[ok, None]
    return out


def corner_angles(V, F) -> np.ndarray:
    """Interior angle (radians) at corner k of each face, (m, 3). Robust (atan2) form."""
    V, F = as_arrays(V, F)
    P = V[F]
    u = P[:, [1, 2, 0]] - P  # edge to the next corner
    w = P[:, [2, 0, 1]] - P  # edge to the previous corner
    cr = np.linalg.norm(np.cross(u, w), axis=2)
    dt = np.einsum("fkc,fkc->fk", u, w)
    return np.arctan2(cr, dt)


def vertex_normals(V, F) -> np.ndarray:
    """Angle-weighted unit vertex normals (n, 3) (Thürrner & Wüthrich).

    Vertices referenced by no (non-degenerate) face get the zero vector.
    """
    V, F = as_arrays(V, F)
    n = V.shape[0]
    Nf = face_normals(V, F)
    ang = corner_angles(V, F)
    N = np.zeros((n, 3))
    contrib = (ang[:, :, None] * Nf[:, None, :]).reshape(-1, 3)
    idx = F.reshape(-1)
    for c in range(3):
        N[:, c] = np.bincount(idx, weights=contrib[:, c], minlength=n)
    nrm = np.linalg.norm(N, axis=1)
    ok = nrm > _TINY
    N[ok] /= nrm[ok, None]
    N[~ok] = 0.0
    return N


def area_weighted_vertex_normals(V, F) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3): the sum of the incident faces' area vectors,
    normalized (the zero vector where that sum vanishes)."""
    V, F = as_arrays(V, F)
    fn = _double_area_vectors(V, F)
    n = np.zeros_like(V)
    for k in range(3):
        np.add.at(n, F[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]


def max_vertex_normals(V, F) -> np.ndarray:
    """Vertex normals with Max's (1999) weights ``(e1 × e2) / (|e1|² |e2|²)`` per corner.

    Exact for vertices whose one-ring lies on a sphere, hence the choice for curvature
    (angle-weighted normals bias the normal variation by O(h) on irregular meshes).
    Falls back to the angle-weighted normal where the sum vanishes.
    """
    V, F = as_arrays(V, F)
    n = V.shape[0]
    P = V[F]
    e1 = P[:, [1, 2, 0]] - P
    e2 = P[:, [2, 0, 1]] - P
    c = np.cross(e1, e2)
    den = np.einsum("fkc,fkc->fk", e1, e1) * np.einsum("fkc,fkc->fk", e2, e2)
    w = np.where(den > 0, 1.0 / np.where(den > 0, den, 1.0), 0.0)
    contrib = (c * w[..., None]).reshape(-1, 3)
    idx = F.reshape(-1)
    N = np.stack([np.bincount(idx, weights=contrib[:, j], minlength=n) for j in range(3)], 1)
    nrm = np.linalg.norm(N, axis=1)
    ok = nrm > 0
    N[ok] /= nrm[ok, None]
    if not ok.all():
        N[~ok] = vertex_normals(V, F)[~ok]
    return N


def cotangents_with_count(V, F, clamp: float = 1e6) -> tuple[np.ndarray, int]:
    """Cotangent of the angle at corner k of each face, (m, 3), and the number clipped.

    ``cot = (u·w) / |u×w|`` with u, w the two edges leaving corner k. Entries whose magnitude
    exceeds ``clamp`` (near-degenerate triangles) are clipped to ``±clamp``; a corner of a
    zero-area face with zero-length edges gets 0. The count includes both cases.
    """
    V, F = as_arrays(V, F)
    P0, P1, P2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e0, e1, e2 = P2 - P1, P0 - P2, P1 - P0  # edge opposite corner k
    dt = np.empty((F.shape[0], 3))
    dt[:, 0] = -np.einsum("ij,ij->i", e1, e2)
    dt[:, 1] = -np.einsum("ij,ij->i", e2, e0)
    dt[:, 2] = -np.einsum("ij,ij->i", e0, e1)
    # |u×w| is twice the face area for every corner
    c = np.cross(e1, e2)
    cr = np.sqrt(np.einsum("ij,ij->i", c, c))
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = dt / cr[:, None]
    bad = ~(np.abs(cot) < clamp)  # also catches cr == 0 (inf, nan)
    n_bad = int(np.count_nonzero(bad))
    if n_bad:
        cot = np.where(bad, np.sign(dt) * clamp, cot)
    return cot, n_bad


def cotangents(V, F, clamp: float = 1e6) -> np.ndarray:
    """Cotangent of the angle at corner k, (m, 3): the weight of the opposite edge (k+1, k+2).

    Clipped to ``[-clamp, clamp]`` for degenerate triangles; use :func:`cotangents_with_count`
    to learn how many were clipped.
    """
    return cotangents_with_count(V, F, clamp)[0]


def laplacian_from_cotangents(cot: np.ndarray, F: np.ndarray, n: int) -> sp.csr_matrix:
    """The (n, n) cotangent Laplacian of :func:`cotan_laplacian` from given corner cotangents."""
    i = F[:, [1, 2, 0]].reshape(-1)
    j = F[:, [2, 0, 1]].reshape(-1)
    w = 0.5 * cot.reshape(-1)
    # off-diagonal entries once per half-edge and direction; the diagonal from bincount
    diag = np.bincount(i, weights=w, minlength=n) + np.bincount(j, weights=w, minlength=n)
    ar = np.arange(n)
    rows = np.concatenate([i, j, ar])
    cols = np.concatenate([j, i, ar])
    vals = np.concatenate([-w, -w, diag])
    L = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    L.sum_duplicates()
    return L


def cotan_laplacian(V, F, clamp: float = 1e6) -> sp.csr_matrix:
    """Cotangent Laplacian, (n, n) csr, **positive semidefinite** (``= -igl.cotmatrix``).

    ``L_ij = -(cot α_ij + cot β_ij)/2`` for an edge ij, ``L_ii = -Σ_j L_ij``; rows sum to zero.
    The Laplace–Beltrami operator is ``-M⁻¹ L`` with ``M = mass_matrix(V, F)``.
    """
    V, F = as_arrays(V, F)
    cot = cotangents(V, F, clamp)
    return laplacian_from_cotangents(cot, F, V.shape[0])


def mass_matrix(V, F, kind: str = "voronoi") -> sp.dia_matrix:
    """Lumped (diagonal) mass matrix, (n, n), matching ``igl.massmatrix``.

    kind: ``"voronoi"`` (Meyer et al. 2003 mixed Voronoi areas: obtuse triangles give half
    their area to the obtuse corner and a quarter to each other corner; this is
    ``igl.MASSMATRIX_TYPE_VORONOI``) or ``"barycentric"`` (a third of each face area per corner,
    ``igl.MASSMATRIX_TYPE_BARYCENTRIC``).
    """
    V, F = as_arrays(V, F)
    n = V.shape[0]
    A = face_areas(V, F)
    if kind == "barycentric":
        corner = np.repeat(A[:, None] / 3.0, 3, axis=1)
    elif kind == "voronoi":
        E = _edge_vectors(V, F)
        l2 = np.einsum("fkc,fkc->fk", E, E)  # squared length of the edge opposite corner k
        cot = cotangents(V, F)
        # Voronoi area of corner k: (|e_{k+1}|² cot_{k+1} + |e_{k+2}|² cot_{k+2}) / 8, where
        # e_j is the edge opposite corner j (it touches corner k for j != k)
        lc = l2 * cot
        corner = (lc[:, [1, 2, 0]] + lc[:, [2, 0, 1]]) / 8.0
        # cosine sign of each angle (igl tests cos < 0 from squared lengths)
        cosnum = l2[:, [1, 2, 0]] + l2[:, [2, 0, 1]] - l2  # 2 |a||b| cos(angle k)
        obtuse = cosnum < 0
        anyob = obtuse.any(axis=1)
        if anyob.any():
            ob = np.where(obtuse[anyob], 0.5, 0.25) * A[anyob, None]
            corner[anyob] = ob
    else:
        raise ValueError(f"mass_matrix kind must be 'voronoi' or 'barycentric', got {kind!r}")
    d = np.bincount(F.reshape(-1), weights=corner.reshape(-1), minlength=n)
    return sp.diags(d, 0, shape=(n, n), format="dia")


def face_gradient(V, F) -> sp.csr_matrix:
    """Per-face gradient of piecewise-linear vertex functions, (3m, n) csr, ``igl.grad`` layout.

    ``(G @ u)`` stacked as ``[gx (m,), gy (m,), gz (m,)]``. The gradient of the hat function of
    corner k is ``N × e_k / (2A)`` with ``e_k`` the opposite edge (k+1 → k+2). Zero-area faces
    get zero rows.
    """
    V, F = as_arrays(V, F)
    m, n = F.shape[0], V.shape[0]
    E = _edge_vectors(V, F)  # (m, 3, 3)
    N2 = _double_area_vectors(V, F)  # N * 2A
    dblA2 = np.einsum("fc,fc->f", N2, N2)  # (2A)^2
    inv = np.zeros(m)
    ok = dblA2 > _TINY
    inv[ok] = 1.0 / dblA2[ok]
    # N × e / (2A) = (N2 × e) / (2A)^2
    g = np.cross(N2[:, None, :], E) * inv[:, None, None]  # (m, 3 corners, 3 coords)
    rows = (np.arange(3)[None, None, :] * m + np.arange(m)[:, None, None])  # (m, 1, 3)
    rows = np.broadcast_to(rows, (m, 3, 3))
    cols = np.broadcast_to(F[:, :, None], (m, 3, 3))
    G = sp.csr_matrix((g.reshape(-1), (rows.reshape(-1), cols.reshape(-1))), shape=(3 * m, n))
    G.sum_duplicates()
    return G


def divergence(V, F) -> sp.csr_matrix:
    """Weak divergence, (n, 3m) csr: ``D = -Gᵀ diag(A, A, A)``.

    Guarantees ``divergence(V, F) @ face_gradient(V, F) == -cotan_laplacian(V, F)`` (to
    round-off). ``(D X)_i = -Σ_f A_f ∇φ_i·X_f`` is the integrated divergence of a per-face
    field X over the dual cell of vertex i (the weak form, natural boundary conditions), so
    ``D G u = -L u`` is the integrated Laplacian of u (``Δu ≈ M⁻¹ D G u``). It equals the
    formula of Crane et al.'s heat method, ``∇·X = ½ Σ_f (cot θ1 (e1·X_f) + cot θ2 (e2·X_f))``.
    """
    V, F = as_arrays(V, F)
    A = face_areas(V, F)
    G = face_gradient(V, F)
    T = sp.diags(np.tile(A, 3))
    return (-(G.T @ T)).tocsr()


def edges_unique(F, return_inverse: bool = False):
    """Unique undirected edges ``(k, 2)`` with ``E[:, 0] < E[:, 1]``, lexicographically sorted.

    With ``return_inverse=True`` also returns ``FE`` (m, 3): ``FE[f, k]`` is the index of the
    edge opposite corner k of face f (vertices ``F[f, k+1], F[f, k+2]``).
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    a = F[:, [1, 2, 0]].reshape(-1)
    b = F[:, [2, 0, 1]].reshape(-1)
    e = np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)
    if e.shape[0] == 0:
        E = np.zeros((0, 2), np.int64)
        return (E, np.zeros((0, 3), np.int64)) if return_inverse else E
    nmax = int(e.max()) + 1
    key = e[:, 0] * nmax + e[:, 1]
    uk, inv = np.unique(key, return_inverse=True)
    E = np.stack([uk // nmax, uk % nmax], axis=1)
    if return_inverse:
        return E, inv.reshape(-1, 3)
    return E


def boundary_loops(F) -> list[np.ndarray]:
    """Ordered boundary loops, longest first; each an int64 array of vertex ids.

    A boundary edge belongs to exactly one face; loops follow that face's orientation (the
    mesh lies to the left). Non-manifold boundary vertices (several outgoing boundary edges)
    are handled by consuming edges greedily, so every boundary edge is in exactly one loop.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    if F.shape[0] == 0:
        return []
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    nmax = int(F.max()) + 1
    key = lo * nmax + hi
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    isb = cnt[inv] == 1
    src, dst = a[isb], b[isb]
    if src.size == 0:
        return []
    order = np.argsort(src, kind="stable")
    src, dst = src[order], dst[order]
    # outgoing boundary edges per vertex (usually exactly one)
    out: dict[int, list[int]] = {}
    for s, d in zip(src.tolist(), dst.tolist(), strict=True):
        out.setdefault(s, []).append(d)
    loops = []
    for start in src.tolist():
        if not out.get(start):
            continue
        loop = [start]
        cur = out[start].pop()
        while cur != start:
            nxt = out.get(cur)
            if not nxt:  # open chain (inconsistent orientation): stop here
                break
            loop.append(cur)
            cur = nxt.pop()
        loops.append(np.asarray(loop, dtype=np.int64))
    loops.sort(key=len, reverse=True)
    return loops


def mean_edge_length(V, F) -> float:
    """Mean length of the unique edges (0.0 for an empty mesh)."""
    V, F = as_arrays(V, F)
    E = edges_unique(F)
    if E.shape[0] == 0:
        return 0.0
    return float(np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1).mean())
