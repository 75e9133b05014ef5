"""Vertex selectors, support specifications and the rigid-body (insufficient supports) check.

A *selector* is a dict naming a set of vertices (shared by supports and loads):

``{"select": "lowest", "axis": "z", "tol": 1e-3}``   vertices within ``tol`` (m) of the minimum
    along ``axis`` (``"highest"`` for the maximum; ``tol`` defaults to 1e-6 of the bounding-box
    diagonal)
``{"select": "boundary", "loop": "lowest", "axis": "z"}``   one boundary loop: an index into the
    loops sorted longest first, ``"lowest"`` / ``"highest"`` (by mean coordinate along ``axis``)
    or ``"all"``
``{"select": "box", "box": [[x0, y0, z0], [x1, y1, z1]]}``   vertices inside the box
``{"select": "ids", "ids": [...]}``   explicit vertex ids
``{"select": "points", "points": [[x, y, z], ...], "tol": 0.01}``   the vertex nearest each
    point (error when farther than ``tol``, if given)
``{"select": "all"}``

Without ``select``, a spec holding ``ids``, ``points`` or ``box`` selects by that key.

A support spec is a selector plus ``"kind"``: ``fixed`` (6 DOF), ``pinned`` (translations),
``roller`` (the translation along ``axis`` only), ``symmetry`` (plane normal to ``axis``:
that translation and the two rotations about the in-plane axes), or ``"dofs"``: a list of DOF
names (``ux uy uz rx ry rz``) or a 6-entry 0/1 mask.
"""

from __future__ import annotations

import numpy as np

from fabflow.nodes.errors import KernelError
from fabflow.nodes.geometry.operators import boundary_loops

__all__ = ["select_vertices", "support_mask", "rigid_body_problems", "DOF_NAMES",
           "SUPPORT_PRESETS"]

DOF_NAMES = ("ux", "uy", "uz", "rx", "ry", "rz")
_AXES = {"x": 0, "y": 1, "z": 2}

#: named support presets (lists of support specs) for the demo shapes
SUPPORT_PRESETS: dict[str, list[dict]] = {
    "lowest_ring_fixed": [{"select": "lowest", "axis": "z", "kind": "fixed"}],
    "lowest_ring_pinned": [{"select": "lowest", "axis": "z", "kind": "pinned"}],
    # stool / table / wall stand on their lowest vertices
    "stool": [{"select": "lowest", "axis": "z", "kind": "fixed"}],
    "table": [{"select": "lowest", "axis": "z", "kind": "fixed"}],
    "wall": [{"select": "lowest", "axis": "z", "kind": "fixed"}],
    # wall as a cantilever: clamped along its x-minimum side
    "wall_cantilever": [{"select": "lowest", "axis": "x", "kind": "fixed"}],
}


def _axis(spec: dict, default: str = "z") -> int:
    a = str(spec.get("axis", default)).lower()
    if a not in _AXES:
        raise KernelError(f"selector {spec!r}: axis must be x, y or z, got {a!r}")
    return _AXES[a]


def select_vertices(V: np.ndarray, F: np.ndarray, spec: dict) -> np.ndarray:
    """Vertex ids (sorted, unique) chosen by a selector dict (see the module docstring)."""
    if not isinstance(spec, dict):
        raise KernelError(f"a selector must be a mapping like {{select: lowest, axis: z}}, "
                          f"got {spec!r}")
    V = np.asarray(V, float)
    n = V.shape[0]
    default = next((k for k in ("ids", "points", "box") if spec.get(k) is not None), "lowest")
    kind = str(spec.get("select", default)).lower()
    diag = float(np.linalg.norm(V.max(0) - V.min(0))) if n else 1.0
    tol = spec.get("tol")
    if kind in ("lowest", "min", "highest", "max"):
        ax = _axis(spec)
        tol = 1e-6 * diag if tol is None else float(tol)
        c = V[:, ax]
        used = np.zeros(n, bool)
        used[np.asarray(F).ravel()] = True
        c = np.where(used, c, np.nan)
        if kind in ("lowest", "min"):
            ids = np.nonzero(c <= np.nanmin(c) + tol)[0]
        else:
            ids = np.nonzero(c >= np.nanmax(c) - tol)[0]
    elif kind == "boundary":
        loops = boundary_loops(F)
        if not loops:
            raise KernelError("selector 'boundary': the mesh is closed (no boundary loop)")
        which = spec.get("loop", 0)
        if which == "all":
            ids = np.concatenate(loops)
        elif which in ("lowest", "highest"):
            ax = _axis(spec)
            means = [V[lp, ax].mean() for lp in loops]
            ids = loops[int(np.argmin(means) if which == "lowest" else np.argmax(means))]
        else:
            try:
                ids = loops[int(which)]
            except (IndexError, ValueError, TypeError):
                raise KernelError(f"selector 'boundary': loop {which!r} does not exist "
                                  f"(the mesh has {len(loops)} boundary loops)") from None
    elif kind == "box":
        box = np.asarray(spec.get("box"), float)
        if box.shape != (2, 3):
            raise KernelError("selector 'box' needs box: [[xmin, ymin, zmin], [xmax, ymax, "
                              f"zmax]], got {spec.get('box')!r}")
        lo, hi = box.min(0), box.max(0)
        ids = np.nonzero(np.all((V >= lo) & (V <= hi), axis=1))[0]
    elif kind == "ids":
        ids = np.asarray(spec.get("ids", []), dtype=np.int64).ravel()
        if ids.size and (ids.min() < 0 or ids.max() >= n):
            raise KernelError(f"selector 'ids': ids must lie in [0, {n}), got "
                              f"{ids[(ids < 0) | (ids >= n)][:5].tolist()}")
    elif kind == "points":
        P = np.asarray(spec.get("points", []), float).reshape(-1, 3)
        from scipy.spatial import cKDTree

        d, ids = cKDTree(V).query(P)
        if tol is not None and np.any(d > float(tol)):
            far = P[d > float(tol)][0].tolist()
            raise KernelError(f"selector 'points': point {far} is {d.max():.3g} m from the mesh, "
                              f"more than tol {tol}")
    elif kind == "all":
        ids = np.arange(n)
    else:
        raise KernelError(f"unknown selector {kind!r}: use lowest, highest, boundary, box, ids, "
                          "points or all")
    ids = np.unique(np.asarray(ids, dtype=np.int64))
    if ids.size == 0:
        raise KernelError(f"selector {spec!r} chose no vertex; widen tol or the box")
    return ids


def _dof_mask(spec: dict) -> np.ndarray:
    if "dofs" in spec and spec["dofs"] is not None:
        d = spec["dofs"]
        if isinstance(d, str):
            d = d.replace(",", " ").split()
        d = list(d)
        if len(d) == 6 and all(isinstance(x, (bool, int)) and x in (0, 1) for x in d):
            return np.asarray(d, bool)
        m = np.zeros(6, bool)
        for name in d:
            if name not in DOF_NAMES:
                raise KernelError(f"support dofs: unknown DOF {name!r}; use {', '.join(DOF_NAMES)}")
            m[DOF_NAMES.index(name)] = True
        return m
    kind = str(spec.get("kind", "fixed")).lower()
    m = np.zeros(6, bool)
    if kind in ("fixed", "clamped"):
        m[:] = True
    elif kind == "pinned":
        m[:3] = True
    elif kind == "roller":
        m[_axis(spec)] = True
    elif kind == "symmetry":
        ax = _axis(spec)
        m[ax] = True
        m[3 + (ax + 1) % 3] = True
        m[3 + (ax + 2) % 3] = True
    else:
        raise KernelError(f"unknown support kind {kind!r}: use fixed, pinned, roller, symmetry, "
                          "or give dofs")
    return m


def support_mask(V: np.ndarray, F: np.ndarray, specs: list[dict]) -> tuple[np.ndarray, list]:
    """(n, 6) bool mask of fixed DOFs from support specs, and the vertex ids of each spec."""
    mask = np.zeros((np.asarray(V).shape[0], 6), bool)
    sets = []
    for spec in specs:
        ids = select_vertices(V, F, spec)
        mask[ids] |= _dof_mask(spec)[None, :]
        sets.append(ids)
    return mask, sets


def _axis_name(d: np.ndarray) -> str:
    d = d / np.linalg.norm(d)
    for k, name in enumerate("xyz"):
        if abs(abs(d[k]) - 1.0) < 1e-6:
            return name
    return "(" + ", ".join(f"{x:.3g}" for x in d) + ")"


def rigid_body_problems(V: np.ndarray, fixed: np.ndarray, vertex_ids: np.ndarray,
                        tol: float = 1e-8) -> list[str]:
    """Rigid motions of the vertex set ``vertex_ids`` that the fixed DOFs do not prevent.

    Builds the 6 rigid modes (3 translations, 3 rotations about the centroid, scaled by the
    size so both kinds weigh alike), restricts them to the fixed DOFs and returns one phrase per
    null-space direction ("translate along x", "rotate about z through (…)"); empty when the
    supports stop every rigid motion.
    """
    X = V[vertex_ids]
    c = X.mean(0)
    L = max(float(np.linalg.norm(X - c, axis=1).max()), 1e-300)
    k = len(vertex_ids)
    modes = np.zeros((k, 6, 6))  # vertex, dof, mode
    for a in range(3):
        modes[:, a, a] = 1.0
        e = np.zeros(3)
        e[a] = 1.0
        modes[:, :3, 3 + a] = np.cross(e, X - c) / L
        modes[:, 3 + a, 3 + a] = 1.0 / L
    Rm = modes[fixed[vertex_ids]]  # (n_fixed, 6)
    if Rm.shape[0] < 6:  # pad so that the SVD returns all 6 right singular vectors
        Rm = np.concatenate([Rm, np.zeros((6 - Rm.shape[0], 6))])
    _, s, Vt = np.linalg.svd(Rm, full_matrices=False)
    smax = max(float(s.max()), 1e-300)
    null = Vt[s <= tol * smax]
    if null.shape[0] == 0:
        return []
    # reduced row echelon form with the rotation columns first: each row is then a rotation
    # about a coordinate axis (when possible) or a translation, as simple as the null space allows
    A = np.concatenate([null[:, 3:], null[:, :3]], axis=1)
    rows, piv_row = A.copy(), 0
    for col in range(6):
        if piv_row >= rows.shape[0]:
            break
        p = piv_row + int(np.argmax(np.abs(rows[piv_row:, col])))
        if abs(rows[p, col]) < 1e-9:
            continue
        rows[[piv_row, p]] = rows[[p, piv_row]]
        rows[piv_row] /= rows[piv_row, col]
        for r in range(rows.shape[0]):
            if r != piv_row:
                rows[r] -= rows[r, col] * rows[piv_row]
        piv_row += 1
    rows[np.abs(rows) < 1e-9] = 0.0
    out = []
    for q in rows[:piv_row]:
        w, v = q[:3] / L, q[3:]
        if np.linalg.norm(w) * L < 1e-9:
            out.append(f"translate along {_axis_name(v)}")
            continue
        p = c + np.cross(w, v) / (w @ w)
        along = _axis_name(w)
        if np.linalg.norm(v) < 1e-9 and len(along) == 1:
            out.append(f"rotate about {along}")
        else:
            out.append(f"rotate about an axis along {along} through "
                       f"({p[0]:.3g}, {p[1]:.3g}, {p[2]:.3g})")
    return out
