"""Vertex tangent frames and direction vectors on triangle meshes (the geometry core).

The intrinsic halfedge frames (with transport and holonomy) are in :mod:`.halfedge`; here the
extrinsic frames built from the angle-weighted normal and a reference edge.
"""

from __future__ import annotations

import numpy as np

from .operators import as_arrays, vertex_normals

__all__ = ["field_vectors", "any_perpendicular", "vertex_tangent_frames"]

_TINY = 1e-300


def field_vectors(z: np.ndarray, n: int, e1: np.ndarray, e2: np.ndarray,
                  all_directions: bool = False) -> np.ndarray:
    """3D unit vectors of an n-direction field ``z = Xⁿ``: (nv, 3) representative
    ``X = e^{i arg(z)/n}``, or (nv, n, 3) all n directions ``X e^{2πik/n}``."""
    z = np.asarray(z, dtype=np.complex128)
    phi = np.angle(z) / n
    valid = (np.abs(z) > 0)[:, None]
    if not all_directions:
        x = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
        return np.where(valid, x, 0.0)
    k = np.arange(n) * (2 * np.pi / n)
    ph = phi[:, None] + k[None, :]
    x = np.cos(ph)[:, :, None] * e1[:, None, :] + np.sin(ph)[:, :, None] * e2[:, None, :]
    return np.where(valid[:, :, None], x, 0.0)


def any_perpendicular(N: np.ndarray) -> np.ndarray:
    """Vectors perpendicular to the rows of N: each crossed with its least-aligned axis."""
    axis = np.zeros_like(N)
    axis[np.arange(N.shape[0]), np.argmin(np.abs(N), axis=1)] = 1.0
    return np.cross(N, axis)


def vertex_tangent_frames(V, F) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal per-vertex frames ``(e1, e2, n)``, each (n, 3), right-handed (e1 × e2 = n).

    ``n`` is the angle-weighted normal (``(0, 0, 1)`` where undefined); ``e1`` is the first
    incident edge (in face order) projected to the tangent plane, or any unit vector
    perpendicular to ``n`` when that projection vanishes; ``e2 = n × e1``.
    """
    V, F = as_arrays(V, F)
    nv = V.shape[0]
    N = vertex_normals(V, F)
    bad = np.linalg.norm(N, axis=1) < 0.5
    N[bad] = (0.0, 0.0, 1.0)
    # reference edge: for every corner, the edge to the next corner; keep the first per vertex
    ref = np.zeros((nv, 3))
    if F.shape[0]:
        src = F.reshape(-1)
        dst = F[:, [1, 2, 0]].reshape(-1)
        first = np.full(nv, -1, dtype=np.int64)
        # reversed assignment so the first occurrence wins
        first[src[::-1]] = np.arange(src.size)[::-1]
        has = first >= 0
        ref[has] = V[dst[first[has]]] - V[has]
    e1 = ref - np.einsum("ij,ij->i", ref, N)[:, None] * N
    nrm = np.linalg.norm(e1, axis=1)
    scale = np.linalg.norm(ref, axis=1)
    weak = nrm <= 1e-8 * np.maximum(scale, _TINY)
    if weak.any():
        e1[weak] = any_perpendicular(N[weak])
        nrm[weak] = np.linalg.norm(e1[weak], axis=1)
    e1 /= nrm[:, None]
    e2 = np.cross(N, e1)
    return e1, e2, N
