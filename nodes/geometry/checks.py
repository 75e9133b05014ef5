"""The mesh validation every kernel shares: what a kernel may assume about a mesh's arrays.

:func:`mesh_problem` says what is wrong (or None), :func:`check_mesh` raises it as a
:class:`~fabflow.nodes.errors.KernelError`. A valid mesh has ``vertices`` (n, 3) of finite
numbers and ``faces`` (m, 3) of integers in ``0..n-1``. Broken files are repaired (or refused)
when they are read (:func:`fabflow.nodes.mesh.io.clean_mesh`); this check is for every other way
a mesh reaches a kernel (a client's arrays over the bridge, a kernel's own output).
"""

from __future__ import annotations

import numpy as np

from fabflow.nodes.errors import KernelError

__all__ = ["mesh_problem", "check_mesh"]


def _ids(a: np.ndarray, n: int = 8) -> str:
    s = ", ".join(str(int(x)) for x in a[:n])
    return s + (f", ... ({len(a)} in all)" if len(a) > n else "")


def _n(k: int, one: str, many: str) -> str:
    return f"{k} {one if k == 1 else many}"


def mesh_problem(vertices: np.ndarray, faces: np.ndarray, what: str = "mesh",
                 need_faces: bool = False) -> str | None:
    """What makes ``(vertices, faces)`` unusable for a kernel, or None (O(n + m), no copies)."""
    V = np.asarray(vertices)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3:
        return f"{what}: vertices must have shape (n, 3), got {V.shape}"
    if F.size and (F.ndim != 2 or F.shape[1] != 3):
        return f"{what}: faces must have shape (m, 3), got {F.shape}"
    if V.dtype.kind not in "fiu":
        return f"{what}: vertex coordinates must be numbers, got dtype {V.dtype}"
    if F.size and F.dtype.kind not in "iu":
        return f"{what}: face indices must be integers, got dtype {F.dtype}"
    if V.dtype.kind == "f":
        bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
        if len(bad):
            return (f"{what}: {_n(len(bad), 'vertex', 'vertices')} with NaN or infinite "
                    f"coordinates (vertices {_ids(bad)}); fix or remove them (mesh.load "
                    "repairs files with repair on)")
    if need_faces and F.size == 0:
        return f"{what}: the mesh has no faces"
    if F.size:
        n = len(V)
        out = np.flatnonzero(((F < 0) | (F >= n)).any(axis=1))
        if len(out):
            return (f"{what}: {_n(len(out), 'face uses', 'faces use')} vertex indices outside "
                    f"0..{n - 1} (faces {_ids(out)})")
    return None


def check_mesh(vertices: np.ndarray, faces: np.ndarray, what: str = "mesh",
               need_faces: bool = False) -> None:
    """Raise :class:`KernelError` with :func:`mesh_problem`'s message for an unusable mesh."""
    problem = mesh_problem(vertices, faces, what, need_faces)
    if problem is not None:
        raise KernelError(problem)
