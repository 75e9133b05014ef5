"""The clay blank around a sculpting target (object frame): a block (the bounding box grown by
a margin) or the target offset outwards along its vertex normals (a roughed blank), and the
rule that chooses between them per model.

The choice (``shape='auto'``): a loop takes off at most its own depth of clay in one pass along
the surface. For every target vertex off the floor, :func:`box_layer` measures the clay a block
would leave over it: the distance from the vertex along its outward normal to where that ray
leaves the block. When the thickest such layer is at most ``max_layer`` (by default the loop's
depth, 10 mm) the block is the blank, as a designer would cut one from a clay bat for a nearly
prismatic model; otherwise (a relief whose top varies by centimetres, a bust, a ring) the block
would leave slabs the loop cannot take off and a ragged rim where no toolpath reaches, so the
blank is the target grown by ``margin``, as a designer roughs out the form by hand.
"""

from __future__ import annotations

import numpy as np
import trimesh

from fabflow.nodes.errors import KernelError

__all__ = ["stock_mesh", "box_layer", "choose_shape", "SHAPES"]

SHAPES = ("auto", "box", "offset")


def _box(V: np.ndarray, margin: float, floor: bool) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = V.min(0), V.max(0)
    lo2, hi2 = lo - margin, hi + margin
    if floor:
        lo2[2] = lo[2]
    return lo2, hi2


def box_layer(vertices: np.ndarray, faces: np.ndarray, margin: float,
              floor: bool = True) -> np.ndarray:
    """Per vertex, the thickness (m) of the clay a block blank (bounding box + ``margin``)
    leaves over the target: the distance along the vertex's outward (area-weighted) normal to
    the block's boundary. Vertices on the floor (the target's lowest level, standing on the
    turntable, when ``floor``) get 0."""
    V = np.asarray(vertices, float)
    F = np.asarray(faces, np.int64)
    lo2, hi2 = _box(V, margin, floor)
    n = np.asarray(trimesh.Trimesh(V, F, process=False).vertex_normals, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_hi = np.where(n > 1e-12, (hi2 - V) / n, np.inf)
        t_lo = np.where(n < -1e-12, (lo2 - V) / n, np.inf)
    t = np.minimum(t_hi, t_lo).min(1)
    t = np.where(np.isfinite(t), np.maximum(t, 0.0), 0.0)
    if floor:
        t[V[:, 2] <= V[:, 2].min() + 1e-9 * max(1.0, float(np.ptp(V)))] = 0.0
    return t


def choose_shape(vertices: np.ndarray, faces: np.ndarray, margin: float, max_layer: float,
                 floor: bool = True) -> tuple[str, float]:
    """The blank for ``shape='auto'``: ('box' or 'offset', the thickest layer a block leaves,
    m). 'box' when that layer is at most ``max_layer`` (one pass of the loop takes it off)."""
    layer = float(box_layer(vertices, faces, margin, floor).max(initial=0.0))
    return ("box" if layer <= max_layer else "offset"), layer


def stock_mesh(vertices: np.ndarray, faces: np.ndarray, shape: str, margin: float,
               floor: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Stock (V, F) around a target: 'box' = its bounding box grown by ``margin`` (not below the
    target's lowest point when ``floor``), 'offset' = vertices moved ``margin`` along the
    area-weighted vertex normals (same topology: watertight when the target is). ('auto' is
    decided by :func:`choose_shape` first.)"""
    if shape not in ("box", "offset"):
        raise KernelError(f"stock shape {shape!r}: use 'box' or 'offset' (or choose_shape)")
    V = np.asarray(vertices, float)
    F = np.asarray(faces, np.int64)
    lo = V.min(0)
    if shape == "box":
        lo2, hi2 = _box(V, margin, floor)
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
