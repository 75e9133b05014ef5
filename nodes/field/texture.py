"""Textures on meshes: a letter (or short text) or a greyscale image as a per-vertex field.

The picture is a 2D raster with values in [0, 1]: a letter is drawn with matplotlib's
``TextPath`` (DejaVu Sans Bold, shipped with matplotlib) and filled even-odd, so holes (A, B, O)
stay empty; an image is read with ``matplotlib.image.imread`` and turned into luminance. The
mesh's vertices are projected orthographically onto a plane -- along x, y or z, or onto their
best-fit (PCA) plane -- the picture is fitted to the projected bounds and sampled bilinearly
(outside the picture: 0).

Plane frames (u to the right, v up, n towards the viewer, u x v = n):

- ``z``: seen from +z, u = x, v = y;  ``y``: seen from -y (the bust's face), u = x, v = z;
- ``x``: seen from +x, u = y, v = z;
- ``fit``: n = the direction of least spread, v = the in-plane direction closest to +z (the
  second principal direction when the plane is horizontal); n's sign follows the faces of an
  open surface, and for closed meshes points towards the default picture view (front right,
  above), so the letter reads correctly in the pictures.

Smooth falloff: for letters, the value is a smoothstep of the signed distance to the outline
over a band ``falloff`` wide (a fraction of the picture height; 0 = a hard 0/1 mask); for images,
a Gaussian blur with sigma = ``falloff`` x height / 2.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from fabflow.nodes.geometry.operators import area_weighted_vertex_normals

__all__ = ["letter_raster", "image_raster", "projection_frame", "project", "sample_raster",
           "texture_values"]

Axis = Literal["fit", "x", "y", "z"]


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def letter_raster(text: str, *, resolution: int = 256, falloff: float = 0.05,
                  font: str = "DejaVu Sans", weight: str = "bold") -> np.ndarray:
    """Raster (rows from top, values in [0, 1]) of ``text`` filling its own bounding box plus a
    margin of 6 % (plus the falloff band), the longer side ``resolution`` pixels."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.path import Path as MplPath
    from matplotlib.textpath import TextPath
    from scipy.ndimage import distance_transform_edt

    if not text or not str(text).strip():
        raise ValueError("letter must be a non-empty string, e.g. 'S'")
    tp = TextPath((0, 0), str(text), size=1.0, prop=FontProperties(family=font, weight=weight))
    polys = [p for p in tp.to_polygons(closed_only=True) if len(p) >= 3]
    if not polys:
        raise ValueError(f"the font draws nothing for {text!r}")
    allp = np.vstack(polys)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    ext = hi - lo
    margin = 0.06 * ext.max() + 0.5 * falloff * ext[1]
    lo, hi = lo - margin, hi + margin
    ext = hi - lo
    res = int(resolution)
    if ext[0] >= ext[1]:
        W, H = res, max(8, int(round(res * ext[1] / ext[0])))
    else:
        W, H = max(8, int(round(res * ext[0] / ext[1]))), res
    xs = lo[0] + (np.arange(W) + 0.5) * ext[0] / W
    ys = hi[1] - (np.arange(H) + 0.5) * ext[1] / H  # rows from the top
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    inside = np.zeros(len(pts), bool)
    for p in polys:  # even-odd fill: holes of O, A, B stay empty
        inside ^= MplPath(p).contains_points(pts)
    inside = inside.reshape(H, W)
    if falloff <= 0:
        return inside.astype(np.float64)
    px = ext[1] / H  # pixel size in letter units (square pixels)
    d_in = distance_transform_edt(inside) * px
    d_out = distance_transform_edt(~inside) * px
    sd = np.where(inside, d_in - 0.5 * px, -(d_out - 0.5 * px))  # > 0 inside
    band = falloff * ext[1]
    return _smoothstep(0.5 + sd / max(band, 1e-12))


def image_raster(path: str, *, falloff: float = 0.0, invert: bool = False) -> np.ndarray:
    """Greyscale raster in [0, 1] (rows from top) of an image file (PNG; others via PIL)."""
    from matplotlib.image import imread
    from scipy.ndimage import gaussian_filter

    try:
        img = np.asarray(imread(path))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such image file") from None
    except Exception as e:  # unreadable, or a format that needs a missing library
        raise ValueError(f"{path}: cannot read the image ({type(e).__name__}: {e}); "
                         "save it as PNG") from None
    img = img.astype(np.float64)
    if img.size and img.max() > 1.0:  # integer images (JPEG through PIL)
        img = img / (65535.0 if img.max() > 255 else 255.0)
    if img.ndim == 3:
        rgb = img[..., :3] if img.shape[2] >= 3 else np.repeat(img[..., :1], 3, axis=2)
        grey = rgb @ np.array([0.2126, 0.7152, 0.0722])
        if img.shape[2] == 4:  # transparent pixels blend towards black (background 0)
            grey = grey * img[..., 3]
    elif img.ndim == 2:
        grey = img
    else:
        raise ValueError(f"{path}: unexpected image shape {img.shape}")
    grey = np.clip(grey, 0.0, 1.0)
    if invert:
        grey = 1.0 - grey
    if falloff > 0:
        grey = gaussian_filter(grey, sigma=max(falloff * grey.shape[0] / 2.0, 1e-3))
    return np.clip(grey, 0.0, 1.0)


def projection_frame(vertices: np.ndarray, faces: np.ndarray | None = None, axis: str = "fit",
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal (u, v, n) of the projection plane (see the module docstring)."""
    ez = np.array([0.0, 0.0, 1.0])
    if axis == "z":
        return np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), ez
    if axis == "y":
        return np.array([1.0, 0, 0]), ez, np.array([0, -1.0, 0])
    if axis == "x":
        return np.array([0, 1.0, 0]), ez, np.array([1.0, 0, 0])
    if axis != "fit":
        raise ValueError(f"axis must be fit, x, y or z, got {axis!r}")
    V = np.asarray(vertices, dtype=np.float64)
    c = V - V.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    n = vt[-1] / np.linalg.norm(vt[-1])
    # sign: towards the side the faces look at (open surfaces); closed meshes look both ways,
    # so they are seen from the side of the pictures' default view
    side = 0.0
    if faces is not None and len(faces):
        t = V[np.asarray(faces)]
        fn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        total = float(np.linalg.norm(fn, axis=1).sum())
        side = float(np.dot(fn.sum(axis=0), n))
        if abs(side) < 0.1 * total:
            side = 0.0
    if side == 0.0:
        e, a = np.radians(25.0), np.radians(-60.0)  # viz.render.DEFAULT_VIEW
        side = float(np.dot([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], n))
    if side < 0:
        n = -n
    up = ez - np.dot(ez, n) * n
    if np.linalg.norm(up) < 1e-6:  # horizontal plane: up = the second principal direction
        up = vt[1] - np.dot(vt[1], n) * n
        if np.dot(up, [0, 1.0, 0]) < 0:
            up = -up
    v = up / np.linalg.norm(up)
    u = np.cross(v, n)
    return u / np.linalg.norm(u), v, n


def project(vertices: np.ndarray, frame: tuple[np.ndarray, np.ndarray, np.ndarray],
            ) -> np.ndarray:
    """(n, 2) plane coordinates (u, v) of the vertices."""
    u, v, _ = frame
    V = np.asarray(vertices, dtype=np.float64)
    return np.column_stack([V @ u, V @ v])


def sample_raster(raster: np.ndarray, uv: np.ndarray, *, fit: str = "contain",
                  scale: float = 0.8, center: tuple[float, float] = (0.5, 0.5),
                  bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Bilinear samples of ``raster`` at plane points ``uv``, the raster fitted to ``bounds``.

    ``fit="contain"``: the raster keeps its aspect ratio and fits inside the bounds,
    ``"stretch"``: it fills them; both are then scaled by ``scale`` about ``center`` (a
    fraction of the bounds). Outside the raster the value is 0.
    """
    from scipy.ndimage import map_coordinates

    uv = np.asarray(uv, dtype=np.float64)
    lo, hi = (uv.min(axis=0), uv.max(axis=0)) if bounds is None else bounds
    ext = np.maximum(hi - lo, 1e-12)
    H, W = raster.shape
    if fit == "stretch":
        size = ext * scale
    elif fit == "contain":
        aspect = W / H
        s = min(ext[0] / aspect, ext[1])
        size = np.array([s * aspect, s]) * scale
    else:
        raise ValueError(f"fit must be contain or stretch, got {fit!r}")
    c = lo + ext * np.asarray(center, dtype=np.float64)
    x = (uv[:, 0] - (c[0] - size[0] / 2)) / size[0] * W - 0.5  # column
    y = ((c[1] + size[1] / 2) - uv[:, 1]) / size[1] * H - 0.5  # row (from the top)
    eps = 1e-9
    inside = (x >= -0.5 - eps) & (x <= W - 0.5 + eps) & (y >= -0.5 - eps) & (y <= H - 0.5 + eps)
    vals = map_coordinates(raster, np.vstack([y, x]), order=1, mode="nearest")
    return np.where(inside, np.clip(vals, 0.0, 1.0), 0.0)


def texture_values(vertices: np.ndarray, faces: np.ndarray, raster: np.ndarray, *,
                   axis: str = "fit", fit: str = "contain", scale: float = 0.8,
                   center: tuple[float, float] = (0.5, 0.5), front_only: bool = False,
                   ) -> tuple[np.ndarray, dict[str, Any]]:
    """Per-vertex values in [0, 1] of ``raster`` projected onto the mesh; also the frame.

    ``front_only``: vertices whose normal faces away from the viewer get 0 (a closed mesh is
    otherwise textured on its back too).
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    frame = projection_frame(V, F, axis)
    uv = project(V, frame)
    vals = sample_raster(raster, uv, fit=fit, scale=scale, center=center)
    if front_only and len(F):
        vals = np.where(area_weighted_vertex_normals(V, F) @ frame[2] > 0, vals, 0.0)
    return vals, {"u": frame[0], "v": frame[1], "n": frame[2]}
