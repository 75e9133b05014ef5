"""Mesh checks and sparse global assembly of the facet shell (vectorized over faces)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from fabflow.nodes.errors import KernelError

from .element import element_stiffness_global

__all__ = ["check_mesh", "orientation_conflicts", "element_dofs", "assemble_stiffness",
           "connected_components"]


def _fmt_ids(ids, limit: int = 12) -> str:
    ids = [int(i) for i in np.asarray(ids).ravel()]
    s = ", ".join(str(i) for i in ids[:limit])
    return s + (f", … ({len(ids)} in all)" if len(ids) > limit else "")


def check_mesh(V: np.ndarray, F: np.ndarray, *, allow_nonmanifold: bool = False,
               rel_area_tol: float = 1e-10) -> np.ndarray:
    """Validate a triangle mesh for the shell solver; return the face areas.

    Raises KernelError naming the offending faces for: empty meshes, non-finite coordinates,
    out-of-range indices, faces that repeat a vertex, zero-area (degenerate) faces and — unless
    ``allow_nonmanifold`` — edges shared by more than two faces.
    """
    V = np.asarray(V, dtype=float)
    F = np.asarray(F, dtype=np.int64)
    if F.shape[0] == 0 or V.shape[0] < 3:
        raise KernelError("fem.shell: the mesh has no faces; give a triangle mesh of the surface")
    if not np.isfinite(V).all():
        bad = np.nonzero(~np.isfinite(V).all(axis=1))[0]
        raise KernelError(f"fem.shell: vertices {_fmt_ids(bad)} have non-finite coordinates")
    if F.min() < 0 or F.max() >= V.shape[0]:
        bad = np.nonzero((F < 0).any(1) | (F >= V.shape[0]).any(1))[0]
        raise KernelError(f"fem.shell: faces {_fmt_ids(bad)} refer to vertices that do not exist "
                          f"(the mesh has {V.shape[0]} vertices)")
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if rep.any():
        raise KernelError(f"fem.shell: faces {_fmt_ids(np.nonzero(rep)[0])} repeat a vertex "
                          "(degenerate); remove them, e.g. with a mesh clean-up node")
    P = V[F]
    area = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    lmax = np.max(np.linalg.norm(P - P[:, [1, 2, 0]], axis=2), axis=1)
    deg = area <= rel_area_tol * np.maximum(lmax, 1e-300) ** 2
    if deg.any():
        raise KernelError(f"fem.shell: faces {_fmt_ids(np.nonzero(deg)[0])} have (almost) zero "
                          "area (degenerate slivers); remesh or collapse them")
    if not allow_nonmanifold:
        e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        key = e[:, 0] * V.shape[0] + e[:, 1]
        _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
        nm = cnt[inv] > 2
        if nm.any():
            faces = np.unique(np.tile(np.arange(F.shape[0]), 3)[nm])
            raise KernelError(f"fem.shell: non-manifold edges (shared by more than two faces) "
                              f"in faces {_fmt_ids(faces)}; split the mesh there or set "
                              "allow_nonmanifold: true for intended shell junctions")
    return area


def orientation_conflicts(F: np.ndarray) -> np.ndarray:
    """Faces adjacent across an edge that both traverse in the same direction (ids, sorted).

    Shell results are orientation-independent except for the layers: "top" is the side of each
    face's normal, so inconsistently oriented faces mix top and bottom in vertex averages.
    """
    F = np.asarray(F, np.int64)
    m = F.shape[0]
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    face = np.repeat(np.arange(m), 3)
    key_dir = a * (int(F.max()) + 1) + b
    order = np.argsort(key_dir, kind="stable")
    k = key_dir[order]
    dup = np.flatnonzero(k[1:] == k[:-1])
    if dup.size == 0:
        return np.zeros(0, np.int64)
    return np.unique(np.concatenate([face[order][dup], face[order][dup + 1]]))


def element_dofs(F: np.ndarray) -> np.ndarray:
    """Global DOF numbers (m, 18) of each element (vertex-major, 6 per vertex)."""
    return (6 * np.asarray(F, dtype=np.int64)[:, :, None] + np.arange(6)).reshape(-1, 18)


def assemble_stiffness(V: np.ndarray, F: np.ndarray, E: float, nu: float, t,
                       drill: float = 1e-3, membrane: str = "cst"):
    """Global stiffness (6n × 6n CSR), element matrices (m, 18, 18), frames and areas.

    Assembled as 6×6 vertex blocks: the 9 blocks of every element are sorted by (row, column)
    vertex and summed with one ``np.add.reduceat`` into a BSR matrix (no Python loop over
    faces; faster than COO→CSR duplicate summation over 324 scalars per face).
    """
    Ke, R, area = element_stiffness_global(V, F, E, nu, t, drill, membrane)
    n = V.shape[0]
    m = F.shape[0]
    F = np.asarray(F, np.int64)
    blocks = Ke.reshape(m, 3, 6, 3, 6).transpose(0, 1, 3, 2, 4).reshape(9 * m, 6, 6)
    key = (F[:, :, None] * n + F[:, None, :]).ravel()
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.concatenate([[0], np.flatnonzero(ks[1:] != ks[:-1]) + 1])
    data = np.add.reduceat(blocks[order], starts, axis=0)
    brow = ks[starts] // n
    bcol = ks[starts] % n
    indptr = np.searchsorted(brow, np.arange(n + 1))
    K = sp.bsr_matrix((data, bcol, indptr), shape=(6 * n, 6 * n)).tocsr()
    return K, Ke, R, area


def connected_components(n: int, F: np.ndarray) -> tuple[int, np.ndarray]:
    """Number of face-connected components and a label per vertex (-1: in no face)."""
    from scipy.sparse.csgraph import connected_components as cc

    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]]])
    A = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    k, lab = cc(A, directed=False)
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    lab = lab.copy()
    lab[~used] = -1
    uniq = np.unique(lab[used])
    remap = -np.ones(lab.max() + 2, dtype=np.int64)
    remap[uniq] = np.arange(len(uniq))
    lab[used] = remap[lab[used]]
    return len(uniq), lab
