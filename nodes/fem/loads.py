"""Load items and load cases, resolved to nodal force/moment vectors (lumped).

A load case is ``{"name": str, "loads": [item, ...]}``; an item is a dict with ``type``:

``self_weight``  ``{"g": 9.81, "direction": [0, 0, -1]}``: density·t·g·area, lumped 1/3 per
    corner (density and thickness are fem.shell params, so it is resolved there)
``area_load``    ``{"q": [qx, qy, qz]}``: force per unit area (N/m², global axes), e.g. the
    Scordelis-Lo "gravity 90 per unit area"; optional selector: faces whose 3 vertices are chosen
``pressure``     ``{"p": 1000.0}``: N/m² along the face normals (positive along the winding's
    normal); optional selector as above
``total_force``  ``{"force": [fx, fy, fz], <selector>, "weight": "area" | "equal"}``: one total
    force spread over the chosen vertices, by their tributary (1/3 face) area or equally; the
    thesis's "uniformly distributed load of 1500 N at the top" is
    ``{"type": "total_force", "force": [0, 0, -1500], "select": "highest", "axis": "z"}``
``point``        ``{"force": [...], "moment": [...], <selector>}``: applied at *each* chosen vertex
``line``         ``{"q": [qx, qy, qz], <selector>}``: N/m along the mesh edges joining chosen
    vertices (boundary edges only when some exist), ℓ/2 to each end
``nodal``        ``{"ids": [...], "values": [[fx, fy, fz(, mx, my, mz)], ...]}``: explicit nodal
    forces (and moments), one row per id

Selectors are those of :mod:`.supports`.
"""

from __future__ import annotations

import numpy as np

from fabflow.nodes.errors import KernelError

from .supports import select_vertices

__all__ = ["resolve_case", "LOAD_PRESETS", "vertex_areas", "LOAD_TYPES"]

LOAD_TYPES = ("self_weight", "area_load", "pressure", "total_force", "point", "line", "nodal")

#: named load-case presets for the demo shapes (pair with the support presets of .supports)
LOAD_PRESETS: dict[str, list[dict]] = {
    # FrameForm thesis: 1500 N at the top, pointing with gravity; supports at the lowest ring
    "stool": [{"name": "top_1500N", "loads": [
        {"type": "total_force", "force": [0.0, 0.0, -1500.0], "select": "highest", "axis": "z"}]}],
    "table": [{"name": "top_1500N", "loads": [
        {"type": "total_force", "force": [0.0, 0.0, -1500.0], "select": "highest", "axis": "z"}]}],
    # wall (in the x-z plane, standing on its lowest edge): 300 N vertical on the top edge
    "wall": [{"name": "vertical_300N", "loads": [
        {"type": "total_force", "force": [0.0, 0.0, -300.0], "select": "highest", "axis": "z"}]}],
    "wall_shear": [{"name": "shear_300N", "loads": [
        {"type": "total_force", "force": [300.0, 0.0, 0.0], "select": "highest", "axis": "z"}]}],
    # cantilever: clamped at its x-minimum side (support preset wall_cantilever), 300 N down
    # on the free x-maximum side
    "wall_cantilever": [{"name": "cantilever_300N", "loads": [
        {"type": "total_force", "force": [0.0, 0.0, -300.0], "select": "highest", "axis": "x"}]}],
    # all three wall cases in one run (envelope over them)
    "wall_all": [
        {"name": "vertical_300N", "loads": [
            {"type": "total_force", "force": [0.0, 0.0, -300.0], "select": "highest",
             "axis": "z"}]},
        {"name": "shear_300N", "loads": [
            {"type": "total_force", "force": [300.0, 0.0, 0.0], "select": "highest",
             "axis": "z"}]},
    ],
    "self_weight": [{"name": "self_weight", "loads": [{"type": "self_weight"}]}],
}


def vertex_areas(V: np.ndarray, F: np.ndarray, area: np.ndarray) -> np.ndarray:
    """Tributary area per vertex (1/3 of each incident face)."""
    a = np.zeros(V.shape[0])
    np.add.at(a, F.ravel(), np.repeat(area / 3.0, 3))
    return a


def _vec3(item: dict, key: str, default=None) -> np.ndarray:
    v = item.get(key, default)
    if v is None:
        raise KernelError(f"load {item!r}: missing '{key}' (a 3-vector)")
    a = np.asarray(v, float).ravel()
    if a.shape != (3,) or not np.isfinite(a).all():
        raise KernelError(f"load {item!r}: '{key}' must be 3 finite numbers, got {v!r}")
    return a


def _has_selector(item: dict) -> bool:
    return any(k in item for k in ("select", "ids", "box", "points"))


def _face_subset(V, F, item) -> np.ndarray:
    if not _has_selector(item):
        return np.ones(F.shape[0], bool)
    chosen = np.zeros(V.shape[0], bool)
    chosen[select_vertices(V, F, item)] = True
    return chosen[F].all(axis=1)


def resolve_case(V: np.ndarray, F: np.ndarray, case: dict, area: np.ndarray,
                 normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nodal loads (n, 6) of one case (without self-weight) and its gravity vector (3,).

    Self-weight is returned as the acceleration vector ``g·direction`` (m/s²), multiplied by
    density·thickness·area by the solver.
    """
    n = V.shape[0]
    P = np.zeros((n, 6))
    grav = np.zeros(3)
    items = case.get("loads", [])
    if not isinstance(items, (list, tuple)):
        raise KernelError(f"load case {case.get('name')!r}: 'loads' must be a list of load items")
    for item in items:
        if not isinstance(item, dict) or "type" not in item:
            raise KernelError(f"load item {item!r} needs a 'type' ({', '.join(LOAD_TYPES)})")
        t = item["type"]
        if t == "self_weight":
            g = float(item.get("g", 9.81))
            d = _vec3(item, "direction", [0.0, 0.0, -1.0])
            grav += g * d / max(np.linalg.norm(d), 1e-300)
        elif t in ("area_load", "pressure"):
            sel = _face_subset(V, F, item)
            if t == "area_load":
                q = _vec3(item, "q")
                f = np.outer(area[sel] / 3.0, q)
            else:
                p = float(item.get("p", 0.0))
                f = (p * area[sel] / 3.0)[:, None] * normals[sel]
            for k in range(3):
                np.add.at(P[:, :3], F[sel, k], f)
        elif t == "total_force":
            ids = select_vertices(V, F, item)
            force = _vec3(item, "force")
            how = item.get("weight", "area")
            if how == "equal":
                w = np.ones(len(ids))
            elif how == "area":
                w = np.zeros(n)
                np.add.at(w, F.ravel(), np.repeat(area / 3.0, 3))
                w = w[ids]
                if w.sum() <= 0:
                    w = np.ones(len(ids))
            else:
                raise KernelError(f"load {item!r}: weight must be 'area' or 'equal'")
            w = w / w.sum()
            P[ids, :3] += np.outer(w, force)
            if "moment" in item:
                P[ids, 3:] += np.outer(w, _vec3(item, "moment"))
        elif t == "point":
            ids = select_vertices(V, F, item)
            P[ids, :3] += _vec3(item, "force", [0.0, 0.0, 0.0])
            P[ids, 3:] += _vec3(item, "moment", [0.0, 0.0, 0.0])
        elif t == "line":
            q = _vec3(item, "q")
            chosen = np.zeros(n, bool)
            chosen[select_vertices(V, F, item)] = True
            e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
            es = np.sort(e, axis=1)
            uniq, cnt = np.unique(es, axis=0, return_counts=True)
            inside = chosen[uniq].all(axis=1)
            boundary = inside & (cnt == 1)
            use = uniq[boundary] if boundary.any() else uniq[inside]
            if use.shape[0] == 0:
                raise KernelError(f"line load {item!r}: no mesh edge joins two chosen vertices")
            ell = np.linalg.norm(V[use[:, 1]] - V[use[:, 0]], axis=1)
            for k in range(2):
                np.add.at(P[:, :3], use[:, k], np.outer(ell / 2.0, q))
        elif t == "nodal":
            ids = np.asarray(item.get("ids", []), np.int64).ravel()
            vals = np.asarray(item.get("values", []), float)
            if vals.ndim != 2 or vals.shape[0] != ids.size or vals.shape[1] not in (3, 6):
                raise KernelError(f"nodal load: values must be one row of 3 or 6 numbers per id "
                                  f"({ids.size} ids, values shape {vals.shape})")
            if ids.size and (ids.min() < 0 or ids.max() >= n):
                raise KernelError(f"nodal load: ids must lie in [0, {n})")
            np.add.at(P[:, :vals.shape[1]], ids, vals)
        else:
            raise KernelError(f"unknown load type {t!r}: use {', '.join(LOAD_TYPES)}")
    return P, grav
