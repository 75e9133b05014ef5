"""The clay blank around a sculpting target (object frame): a bounding-box slab or the target
offset outwards along its vertex normals (a roughed blank)."""

from __future__ import annotations

import numpy as np
import trimesh

__all__ = ["stock_mesh"]


def stock_mesh(vertices: np.ndarray, faces: np.ndarray, shape: str, margin: float,
               floor: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Stock (V, F) around a target: 'box' = its bounding box grown by ``margin`` (not below the
    target's lowest point when ``floor``), 'offset' = vertices moved ``margin`` along the
    area-weighted vertex normals (same topology: watertight when the target is)."""
    V = np.asarray(vertices, float)
    F = np.asarray(faces, np.int64)
    lo, hi = V.min(0), V.max(0)
    if shape == "box":
        lo2, hi2 = lo - margin, hi + margin
        if floor:
            lo2[2] = lo[2]
        b = trimesh.creation.box(extents=hi2 - lo2)
        b.apply_translation((hi2 + lo2) / 2)
        return np.asarray(b.vertices), np.asarray(b.faces)
    tm = trimesh.Trimesh(V, F, process=False)
    n = np.asarray(tm.vertex_normals)
    Vo = V + margin * n
    if floor:
        # keep the base on the turntable: nothing below the target's lowest point
        Vo[:, 2] = np.maximum(Vo[:, 2], lo[2])
    return Vo, F
