"""Pictures of meshes, fields and polylines: PNG through matplotlib (Agg) and coloured PLY.

Everything here is headless: figures are built as ``matplotlib.figure.Figure`` objects (no
pyplot state) and drawn on an explicit ``FigureCanvasAgg``, whatever the process's backend, so
rendering is safe in worker processes and threads.

- :func:`mesh_png` renders a triangle mesh (shaded, or coloured by vertex/face values) with
  optional polylines, arrows and points; 1000 x 800 px, orthographic 3/4 view. Faces, line
  ribbons and arrows share one depth-sorted ``Poly3DCollection``, so a surface hides the
  lines and arrows behind it (points are drawn on top).
- :func:`colored_ply` writes a binary PLY with per-vertex colours; :func:`lines_ply` a PLY with
  vertices and edge elements (MeshLab, Rhino and trimesh read both).
- :func:`field_pictures` and :func:`polyline_files` are what the port types' file codecs call
  (``fabflow.nodes.types``).
"""

from __future__ import annotations

import functools
import logging
import unicodedata
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize, to_rgba, to_rgba_array
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

__all__ = ["mesh_png", "colored_ply", "lines_ply", "field_pictures", "polyline_files",
           "DEFAULT_VIEW", "values_to_rgba"]

log = logging.getLogger(__name__)

#: (elevation, azimuth) in degrees: a 3/4 view from the front-right, slightly above.
DEFAULT_VIEW = (25.0, -60.0)
_SIZE_IN = (10.0, 8.0)
_DPI = 100
_BASE_GREY = np.array([0.78, 0.80, 0.84])
_NAN_GREY = np.array([0.55, 0.55, 0.55, 1.0])
_MAX_ARROWS = 1500
_MAX_LINE_POINTS = 200_000
_MAX_POINTS = 20_000
_ARROW_COLOR = "#c0392b"


# ---------------------------------------------------------------------------------------------
# helpers
def _as_points(a: Any) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, 3))
    a = a.reshape(-1, a.shape[-1]) if a.ndim >= 2 else a.reshape(1, -1)
    if a.shape[1] == 2:
        a = np.column_stack([a, np.zeros(len(a))])
    return a[:, :3]


def _clim(values: np.ndarray, clim: Sequence[float] | None) -> tuple[float, float]:
    """Colour limits: given ones, else the finite min/max; widened when constant."""
    if clim is not None:
        lo, hi = float(clim[0]), float(clim[1])
    else:
        finite = values[np.isfinite(values)]
        if finite.size == 0:
            lo, hi = 0.0, 1.0
        else:
            lo, hi = float(finite.min()), float(finite.max())
    if not (np.isfinite(lo) and np.isfinite(hi)):
        lo, hi = 0.0, 1.0
    if hi < lo:
        lo, hi = hi, lo
    if hi - lo <= 1e-12 * max(1.0, abs(lo), abs(hi)):
        pad = 0.5 if lo == 0 else 0.05 * abs(lo)
        lo, hi = lo - pad, hi + pad
    return lo, hi


def _real(values: Any) -> np.ndarray:
    v = np.asarray(values)
    if np.iscomplexobj(v):
        v = np.abs(v)
    if v.dtype == bool:
        v = v.astype(np.float64)
    return np.asarray(v, dtype=np.float64)


def values_to_rgba(values: Any, cmap: str = "viridis",
                   clim: Sequence[float] | None = None) -> tuple[np.ndarray, Normalize]:
    """Map scalar values to RGBA (n, 4) floats; NaN/inf become grey. Returns (rgba, norm)."""
    v = _real(values).ravel()
    lo, hi = _clim(v, clim)
    norm = Normalize(lo, hi, clip=True)
    cm = colormaps[cmap] if isinstance(cmap, str) else cmap
    rgba = np.asarray(cm(norm(np.where(np.isfinite(v), v, lo))), dtype=np.float64).reshape(-1, 4)
    rgba[~np.isfinite(v)] = _NAN_GREY
    return rgba, norm


def _view_dir(elev: float, azim: float) -> np.ndarray:
    e, a = np.radians(elev), np.radians(azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _shade(tri: np.ndarray, elev: float, azim: float) -> np.ndarray:
    """Lambert factor in [0, 1] per triangle, two-sided, light from above-left of the eye."""
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1)
    ok = ln > 0
    n[ok] /= ln[ok, None]
    light = _view_dir(elev + 30.0, azim - 35.0)
    s = np.abs(n @ light)
    s[~ok] = 0.5
    return s


def _bounds(*arrays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pts = [a[np.all(np.isfinite(a), axis=1)] for a in arrays if a is not None and len(a)]
    pts = [p for p in pts if len(p)]
    if not pts:
        return np.full(3, -1.0), np.full(3, 1.0)
    allp = np.vstack(pts)
    return allp.min(axis=0), allp.max(axis=0)


def _equal_axes(ax: Any, lo: np.ndarray, hi: np.ndarray) -> None:
    ext = hi - lo
    size = float(ext.max())
    if not np.isfinite(size) or size <= 0:
        size = 1.0
    pad = 0.03 * size
    ext = np.maximum(ext, 0.02 * size)
    mid = 0.5 * (lo + hi)
    ax.set_xlim(mid[0] - ext[0] / 2 - pad, mid[0] + ext[0] / 2 + pad)
    ax.set_ylim(mid[1] - ext[1] / 2 - pad, mid[1] + ext[1] / 2 + pad)
    ax.set_zlim(mid[2] - ext[2] / 2 - pad, mid[2] + ext[2] / 2 + pad)
    ax.set_box_aspect(tuple(ext + 2 * pad))


def _line_colors(line_colors: Any, n: int, cmap: str) -> list:
    if line_colors is None:
        return [colormaps["tab10"](i % 10) for i in range(n)]
    if isinstance(line_colors, str) or (
        isinstance(line_colors, tuple) and len(line_colors) in (3, 4)
        and all(isinstance(c, (int, float)) for c in line_colors)
    ):
        return [to_rgba(line_colors)] * n
    arr = np.asarray(line_colors, dtype=object)
    try:
        num = np.asarray(line_colors, dtype=np.float64)
    except (TypeError, ValueError):
        num = None
    if num is not None and num.ndim == 1 and len(num) == n:
        rgba, _ = values_to_rgba(num, cmap)
        return list(rgba)
    if num is not None and num.ndim == 2 and num.shape[1] in (3, 4) and len(num) >= n:
        return list(to_rgba_array(num[:n]))
    if arr.ndim == 1 and len(arr) >= n:
        return [to_rgba(c) for c in arr[:n]]
    return [colormaps["tab10"](i % 10) for i in range(n)]


def _perp(d: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Unit vectors perpendicular to ``d`` and to the view direction (the screen's normal)."""
    s = np.cross(d, eye)
    ln = np.linalg.norm(s, axis=1)
    bad = ln < 1e-12 * max(float(np.max(ln, initial=0.0)), 1e-300)
    if bad.any():  # segments along the view direction: any screen direction will do
        alt = np.cross(eye, [0.0, 0.0, 1.0] if abs(eye[2]) < 0.9 else [1.0, 0.0, 0.0])
        s[bad] = alt
        ln[bad] = np.linalg.norm(alt)
    return s / ln[:, None]


def _ribbons(segs: np.ndarray, half_width: float, eye: np.ndarray) -> np.ndarray:
    """Two triangles per segment (k, 2, 3): a ribbon facing the viewer."""
    a, b = segs[:, 0], segs[:, 1]
    s = _perp(b - a, eye) * half_width
    t1 = np.stack([a - s, b - s, b + s], axis=1)
    t2 = np.stack([a - s, b + s, a + s], axis=1)
    return np.stack([t1, t2], axis=1).reshape(-1, 3, 3)


def _arrow_triangles(O: np.ndarray, D: np.ndarray, half_width: float, eye: np.ndarray
                     ) -> np.ndarray:
    """Shaft ribbon (2 triangles) plus a head triangle per arrow, facing the viewer."""
    L = np.linalg.norm(D, axis=1)
    ok = L > 0
    O, D, L = O[ok], D[ok], L[ok]
    if not len(O):
        return np.zeros((0, 3, 3))
    s = _perp(D, eye)
    base = O + 0.7 * D
    shaft = _ribbons(np.stack([O, base], axis=1), half_width, eye)
    hw = np.maximum(0.12 * L, 2.5 * half_width)[:, None] * s
    head = np.stack([base - hw, O + D, base + hw], axis=1)
    return np.concatenate([shaft.reshape(-1, 2, 3, 3), head[:, None]], axis=1).reshape(-1, 3, 3)


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=_DPI, format="png")
    return path


def _faces(V: np.ndarray, faces: Any) -> tuple[np.ndarray, np.ndarray]:
    """Faces as (m, 3) int64 and the mask of those whose vertices all exist."""
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3) if np.size(faces) else \
        np.zeros((0, 3), np.int64)
    if len(F) and (F.min() < 0 or F.max() >= len(V)):
        keep = np.all((F >= 0) & (F < len(V)), axis=1)
        log.warning("mesh_png: %d faces index missing vertices; not drawn", int((~keep).sum()))
    else:
        keep = np.ones(len(F), bool)
    return F, keep


def _given_face_rgba(face_colors: Any, n_faces: int) -> np.ndarray | None:
    """(m, 4) RGBA from ``face_colors`` (one colour, one per face, or RGB(A) rows); None if
    their number does not match the faces."""
    fc = np.asarray(face_colors)
    if fc.ndim == 1 and fc.dtype.kind in "US" and len(fc) == n_faces and n_faces != 1:
        fc = np.asarray(to_rgba_array(list(fc)))  # one colour name per face
    if fc.ndim == 1 or (fc.ndim == 0):
        return np.tile(to_rgba(face_colors if fc.ndim == 0 or fc.dtype.kind in "US"
                               else tuple(fc)), (n_faces, 1))
    rgba = np.asarray(to_rgba_array(fc.reshape(len(fc), -1)[:, :4]), dtype=np.float64)
    if len(rgba) != n_faces:
        log.warning("mesh_png: %d face colours for %d faces; ignored", len(rgba), n_faces)
        return None
    return rgba


def _face_values(V: np.ndarray, F: np.ndarray, face_values: Any, vertex_values: Any,
                 clim: Sequence[float] | None
                 ) -> tuple[np.ndarray | None, Sequence[float] | None]:
    """One value per face (vertex values averaged per face) and the colour range to use;
    (None, clim) if the values do not match the mesh."""
    if face_values is not None:
        fv = _real(face_values).ravel()
        if len(fv) != len(F):
            log.warning("mesh_png: %d face values for %d faces; ignored", len(fv), len(F))
            return None, clim
        return fv, clim
    vv = _real(vertex_values).ravel()
    if len(vv) != len(V):
        log.warning("mesh_png: %d vertex values for %d vertices; ignored", len(vv), len(V))
        return None, clim
    fv = vv[np.clip(F, 0, max(len(V) - 1, 0))].mean(axis=1) if len(F) else np.zeros(0)
    if len(vv):
        # keep the colour range of the vertex values (averages shrink it)
        clim = clim if clim is not None else _clim(vv, None)
    return fv, clim


def _face_rgba(V: np.ndarray, F: np.ndarray, face_colors: Any, face_values: Any,
               vertex_values: Any, cmap: str, clim: Sequence[float] | None
               ) -> tuple[np.ndarray | None, ScalarMappable | None]:
    """The faces' colours (None: shaded grey) and the colour bar's mappable (None: no bar)."""
    if face_colors is not None:
        return _given_face_rgba(face_colors, len(F)), None
    if face_values is None and vertex_values is None:
        return None, None
    fv, clim = _face_values(V, F, face_values, vertex_values, clim)
    if fv is None:
        return None, None
    rgba, norm = values_to_rgba(fv, cmap, clim)
    return rgba, ScalarMappable(norm=norm, cmap=cmap)


def _surface(tri: np.ndarray, rgba: np.ndarray | None, elev: float, azim: float,
             ext: float, shading: float = 0.28) -> tuple[np.ndarray, np.ndarray, float]:
    """The finite faces' triangles, their shaded colours, and how far lines and arrows are
    nudged towards the viewer (a few edge lengths, at most 2% of the scene)."""
    finite = np.all(np.isfinite(tri), axis=(1, 2))
    shade = _shade(tri, elev, azim)
    if rgba is None:
        col = np.clip(_BASE_GREY[None, :] * (0.35 + 0.65 * shade[:, None]), 0, 1)
        col = np.column_stack([col, np.ones(len(col))])
    else:
        col = rgba.copy()
        col[:, :3] *= (1.0 - shading + shading * shade[:, None])
    tri, col = tri[finite], col[finite]
    nudge = 0.0
    if len(tri):
        edge = np.linalg.norm(tri[:, 1] - tri[:, 0], axis=1)
        nudge = min(2.5 * float(np.median(edge)), 0.02 * ext)
    return tri, col, nudge


def _line_ribbons(pls: list[np.ndarray], line_colors: Any, cmap: str, offset: np.ndarray,
                  ext: float, eye: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The polylines as ribbon triangles (moved by ``offset``) and their colours; lines
    beyond :data:`_MAX_LINE_POINTS` points in all are subsampled. None if nothing to draw."""
    lcols = _line_colors(line_colors, len(pls), cmap)
    total = sum(len(p) for p in pls)
    stride = max(1, int(np.ceil(total / _MAX_LINE_POINTS)))
    segs, scol = [], []
    for p, c in zip(pls, lcols, strict=False):
        if len(p) < 2:
            continue
        if stride > 1:
            idx = np.unique(np.r_[np.arange(0, len(p), stride), len(p) - 1])
            p = p[idx]
        sg = np.stack([p[:-1], p[1:]], axis=1)
        sg = sg[np.all(np.isfinite(sg), axis=(1, 2))]
        if len(sg):
            segs.append(sg)
            scol.append(np.tile(np.asarray(c, float)[None, :], (len(sg), 1)))
    if not segs:
        return None
    width = (0.0022 if total < 50_000 else 0.0012) * ext
    t = _ribbons(np.vstack(segs) + offset, width, eye)
    return t, np.repeat(np.vstack(scol), 2, axis=0)


def _arrow_mesh(arrows: tuple[Any, Any], diag: float, ext: float, offset: np.ndarray,
                eye: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]] | None:
    """The arrows as triangles, their colours and their end points (for the axes' bounds),
    scaled to the scene and subsampled to :data:`_MAX_ARROWS`. None if nothing to draw."""
    O = _as_points(arrows[0])
    D = _as_points(arrows[1])
    n = min(len(O), len(D))
    O, D = O[:n], D[:n]
    ok = np.all(np.isfinite(O), axis=1) & np.all(np.isfinite(D), axis=1)
    O, D = O[ok], D[ok]
    if len(O) > _MAX_ARROWS:
        idx = np.random.default_rng(0).choice(len(O), _MAX_ARROWS, replace=False)
        O, D = O[idx], D[idx]
    if not len(O):
        return None
    L = np.linalg.norm(D, axis=1)
    ref = float(np.percentile(L, 95)) if np.any(L > 0) else 0.0
    if ref <= 0:
        return None
    spacing = diag / max(np.sqrt(len(O)), 1.0)
    D = D * (min(0.8 * spacing, 0.08 * diag) / ref)
    t = _arrow_triangles(O + offset, D, 0.0012 * ext, eye)
    return t, np.tile(to_rgba(_ARROW_COLOR), (len(t), 1)), [O, O + D]


def _draw_triangles(ax: Any, tris: list[np.ndarray], cols: list[np.ndarray]) -> None:
    """All triangles as ONE depth-sorted Poly3DCollection."""
    allt = np.concatenate(tris)
    allc = np.concatenate(cols)
    big = len(allt) >= 20_000
    coll = Poly3DCollection(allt, facecolors=allc, edgecolors=allc,
                            linewidths=0.0 if big else 0.15, antialiased=not big)
    ax.add_collection3d(coll)


def _draw_points(ax: Any, P: np.ndarray) -> None:
    """The finite points on top, subsampled to :data:`_MAX_POINTS`."""
    Ps = P[np.all(np.isfinite(P), axis=1)]
    if len(Ps) > _MAX_POINTS:
        Ps = Ps[np.random.default_rng(0).choice(len(Ps), _MAX_POINTS, replace=False)]
    if len(Ps):
        ax.scatter(Ps[:, 0], Ps[:, 1], Ps[:, 2], s=12 if len(Ps) < 2000 else 3,
                   c="#e74c3c", depthshade=False)


_LABEL_MAX = 120  # characters of a title or label kept in a picture


def plain_label(text: Any) -> str:
    """``text`` as a picture can show it: characters the picture's font does not draw
    (control, unassigned and private-use code points, scripts DejaVu Sans lacks) become '?',
    long text ends in '…'. Render it with ``parse_math=False`` so a '$' in a user's name is
    not read as mathtext (a name such as ``$\\frac$`` made matplotlib raise)."""
    font = _label_font()
    s = "".join(c if c in "\n\t" or (not unicodedata.category(c).startswith("C")
                                     and font.get_char_index(ord(c)))
                else "?" for c in str(text)[:4 * _LABEL_MAX])
    return s if len(s) <= _LABEL_MAX else s[:_LABEL_MAX - 1] + "…"


@functools.cache
def _label_font() -> Any:
    """matplotlib's default font (the one titles are drawn in), to ask which glyphs it has."""
    from matplotlib import font_manager

    return font_manager.get_font(font_manager.findfont(font_manager.FontProperties()))


def _finish(fig: Figure, ax: Any, lo: np.ndarray, hi: np.ndarray,
            mappable: ScalarMappable | None, title: str | None,
            colorbar: Mapping[str, Any] | None = None) -> None:
    """Equal axes over [lo, hi], labels, colour bar (options: see :func:`mesh_png`) and
    title."""
    _equal_axes(ax, lo, hi)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.tick_params(labelsize=7)
    if mappable is not None:
        cb_opts = dict(colorbar or {})
        cb = fig.colorbar(mappable, ax=ax, shrink=0.7, pad=0.08,
                          extend=cb_opts.get("extend", "neither"))
        if "ticks" in cb_opts:
            cb.set_ticks(list(cb_opts["ticks"]))
            if "ticklabels" in cb_opts:
                cb.set_ticklabels([plain_label(t) for t in cb_opts["ticklabels"]],
                                  parse_math=False)
        if cb_opts.get("label"):
            cb.set_label(plain_label(cb_opts["label"]), parse_math=False)
        for y, text in zip((-0.09, 1.09), cb_opts.get("ends", ()), strict=False):
            cb.ax.text(0.5, y, plain_label(text), transform=cb.ax.transAxes, ha="center",
                       parse_math=False,
                       va="center", fontsize=9)
    if title:
        ax.set_title(plain_label(title), parse_math=False)
    fig.subplots_adjust(left=0.0, right=0.95, bottom=0.03, top=0.95)


# ---------------------------------------------------------------------------------------------
# PNG
def mesh_png(path: str | Path, vertices: Any, faces: Any, *, vertex_values: Any = None,
             face_values: Any = None, face_colors: Any = None, cmap: str = "viridis",
             lines: Sequence[Any] | None = None, line_colors: Any = None,
             arrows: tuple[Any, Any] | None = None, points: Any = None,
             title: str | None = None, view: tuple[float, float] | None = None,
             clim: Sequence[float] | None = None,
             colorbar: Mapping[str, Any] | None = None, shading: float = 0.28) -> Path:
    """Render a triangle mesh to a 1000 x 800 PNG and return its path.

    vertices (n, 3), faces (m, 3): the mesh (either may be empty: then only lines/points).
    vertex_values (n,) / face_values (m,): colour by value through ``cmap`` (vertex values are
    averaged per face), with a colour bar; ``clim`` = (lo, hi) fixes the colour range.
    face_colors: (m, 3|4) RGB(A) in [0, 1] or one colour for all faces.
    Without values or colours the mesh is grey, shaded by a light tied to the view.
    lines: list of (k, 3) polylines; line_colors: one colour, a colour per line, or one number
    per line (mapped through ``cmap``). arrows: (origins (k, 3), vectors (k, 3)); drawn with
    their relative lengths, scaled so that they read at the mesh's size; subsampled to
    ~1500. points: (k, 3), drawn on top. view: (elevation, azimuth) in degrees (default
    :data:`DEFAULT_VIEW`). Lines beyond 200k points are subsampled. colorbar: options of the
    colour bar: ``label``, ``ticks`` (values) with ``ticklabels``, ``extend`` ('both', 'min',
    'max': arrows for values beyond ``clim``), ``ends`` ((text below, text above) the bar).
    shading: how much the light darkens coloured faces (0: flat colours, 1: black where the
    light grazes them).
    """
    elev, azim = view if view is not None else DEFAULT_VIEW
    V = _as_points(vertices)
    F, keep = _faces(V, faces)
    fig = Figure(figsize=_SIZE_IN, dpi=_DPI)
    ax = fig.add_subplot(projection="3d")
    ax.view_init(elev=elev, azim=azim)
    ax.set_proj_type("ortho")
    rgba, mappable = _face_rgba(V, F, face_colors, face_values, vertex_values, cmap, clim)

    # scene size (mesh, lines, points; arrows are scaled to it)
    Fk = F[keep]
    pls = [_as_points(p) for p in lines] if lines is not None and len(lines) else []
    P = _as_points(points) if points is not None else np.zeros((0, 3))
    lo, hi = _bounds(V[np.unique(Fk)] if len(Fk) else V, *pls, P)
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    ext = float(np.max(hi - lo)) or diag
    eye = _view_dir(elev, azim)

    # Everything is drawn as triangles of ONE Poly3DCollection, which matplotlib depth-sorts
    # (painter's algorithm, far to near) at draw time: lines and arrows become thin ribbons
    # facing the viewer, nudged towards the viewer by a few edge lengths, so the near side of
    # a surface hides them and they show on top of the faces they lie on. The projection is
    # orthographic, so the nudge does not move them on screen.
    tris: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    nudge = 0.0
    if len(Fk):
        tri, col, nudge = _surface(V[Fk], None if rgba is None else rgba[keep], elev, azim, ext,
                                   shading)
        tris.append(tri)
        cols.append(col)
    ribbons = _line_ribbons(pls, line_colors, cmap, nudge * eye, ext, eye) if pls else None
    if ribbons is not None:
        tris.append(ribbons[0])
        cols.append(ribbons[1])
    drawn = _arrow_mesh(arrows, diag, ext, nudge * eye, eye) if arrows is not None else None
    arrow_pts: list[np.ndarray] = []
    if drawn is not None:
        tris.append(drawn[0])
        cols.append(drawn[1])
        arrow_pts = drawn[2]
    if tris:
        _draw_triangles(ax, tris, cols)
    if len(P):
        _draw_points(ax, P)
    if arrow_pts:
        lo2, hi2 = _bounds(*arrow_pts)
        lo, hi = np.minimum(lo, lo2), np.maximum(hi, hi2)
    _finish(fig, ax, lo, hi, mappable, title, colorbar)
    return _save(fig, Path(path))


# ---------------------------------------------------------------------------------------------
# PLY
def colored_ply(path: str | Path, vertices: Any, faces: Any, vertex_values: Any,
                cmap: str = "viridis", clim: Sequence[float] | None = None) -> Path:
    """Binary PLY of the mesh with per-vertex colours from ``vertex_values`` through ``cmap``.

    ``vertex_values`` may also be an (n, 3|4) array of RGB(A) colours in [0, 1].
    """
    import trimesh

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    V = _as_points(vertices)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    vals = np.asarray(vertex_values)
    if vals.ndim == 2 and vals.shape[1] in (3, 4) and len(vals) == len(V):
        rgba = np.asarray(to_rgba_array(vals), dtype=np.float64)
    else:
        rgba, _ = values_to_rgba(vals, cmap, clim)
        if len(rgba) != len(V):
            raise ValueError(f"colored_ply: {len(rgba)} values for {len(V)} vertices")
    colors = np.clip(np.round(rgba * 255), 0, 255).astype(np.uint8)
    tm = trimesh.Trimesh(V, F, vertex_colors=colors, process=False, validate=False)
    path.write_bytes(trimesh.exchange.ply.export_ply(tm, encoding="binary",
                                                     vertex_normal=False))
    return path


def _face_colored_ply(path: Path, V: np.ndarray, F: np.ndarray, face_rgba: np.ndarray) -> Path:
    import trimesh

    colors = np.clip(np.round(face_rgba * 255), 0, 255).astype(np.uint8)
    tm = trimesh.Trimesh(V, F, face_colors=colors, process=False, validate=False)
    path.write_bytes(trimesh.exchange.ply.export_ply(tm, encoding="binary",
                                                     vertex_normal=False))
    return path


def lines_ply(path: str | Path, lines: Sequence[Any], closed: Sequence[bool] | None = None,
              ) -> Path:
    """ASCII PLY with ``element vertex`` (x, y, z) and ``element edge`` (vertex1, vertex2).

    Each polyline (k, 3) becomes k vertices and k - 1 edges (k when ``closed[i]``). MeshLab,
    Rhino (``_Import``) and trimesh (as a Path3D) read it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    verts, edges = [], []
    off = 0
    for i, p in enumerate(lines or []):
        p = _as_points(p)
        p = np.where(np.isfinite(p), p, 0.0)
        k = len(p)
        if k == 0:
            continue
        verts.append(p)
        if k >= 2:
            a = np.arange(off, off + k - 1)
            e = [np.column_stack([a, a + 1])]
            if closed is not None and i < len(closed) and closed[i] and k >= 3:
                e.append(np.array([[off + k - 1, off]]))
            edges.append(np.vstack(e))
        off += k
    V = np.vstack(verts) if verts else np.zeros((0, 3))
    E = np.vstack(edges) if edges else np.zeros((0, 2), np.int64)
    header = ("ply\nformat ascii 1.0\ncomment fabflow polylines\n"
              f"element vertex {len(V)}\nproperty double x\nproperty double y\n"
              f"property double z\nelement edge {len(E)}\nproperty int vertex1\n"
              "property int vertex2\nend_header\n")
    with open(path, "w") as fh:
        fh.write(header)
        if len(V):
            np.savetxt(fh, V, fmt="%.9g")
        if len(E):
            np.savetxt(fh, E, fmt="%d")
    return path


# ---------------------------------------------------------------------------------------------
# codecs' pictures
def _mesh_arrays(mesh: Any) -> tuple[np.ndarray, np.ndarray]:
    return (np.asarray(mesh.vertices, dtype=np.float64),
            np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3))


def _front_facing(V: np.ndarray, F: np.ndarray, O: np.ndarray, D: np.ndarray,
                  at_faces: bool) -> tuple[np.ndarray, np.ndarray]:
    """Drop arrows on the far side of the mesh (matplotlib draws lines over all faces)."""
    if not len(F) or not len(O):
        return O, D
    tri = V[F]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if at_faces:
        n = fn
    else:
        n = np.zeros_like(V)
        for k in range(3):
            np.add.at(n, F[:, k], fn)
    # only closed meshes hide their far side; orientation from the signed volume
    e = np.sort(np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    if not np.all(counts == 2):
        return O, D
    vol = float(np.einsum("ij,ij->", tri[:, 0], fn))
    c = n @ _view_dir(*DEFAULT_VIEW) * (1.0 if vol >= 0 else -1.0)
    keep = c >= 0
    if keep.sum() < 0.2 * len(keep):
        return O, D
    return O[keep], D[keep]


def field_pictures(field: Any, stem: str | Path) -> list[Path]:
    """Pictures of a field on its mesh: ``stem.png`` and, for scalars, a coloured ``stem.ply``.

    ScalarField at vertices or faces (corner values are averaged to faces); VectorField as
    arrows (subsampled) on the mesh, which is coloured by the vectors' length. Returns the
    files written ([] when the field has no mesh or its values do not fit the mesh).
    """
    stem = Path(stem)
    mesh = getattr(field, "mesh", None)
    if mesh is None:
        return []
    V, F = _mesh_arrays(mesh)
    vals = np.asarray(field.values)
    loc = str(getattr(field, "location", "vertex") or "vertex")
    name = getattr(field, "name", "") or type(field).__name__
    png, ply = stem.with_suffix(".png"), stem.with_suffix(".ply")
    kind = type(field).__name__
    if kind == "VectorField" or (vals.ndim == 2 and vals.shape[1] in (2, 3)
                                 and kind != "ScalarField"):
        D = _as_points(np.real(vals)) if vals.size else np.zeros((0, 3))
        if loc == "face" and len(D) == len(F):
            O = V[F].mean(axis=1)
        elif len(D) == len(V):
            O = V
        else:
            log.warning("field_pictures: %d vectors fit neither %d vertices nor %d faces",
                        len(D), len(V), len(F))
            return []
        mag = np.linalg.norm(D, axis=1)
        O, Dv = _front_facing(V, F, O, D, loc == "face" and len(D) == len(F))
        kw = {"face_values": mag} if len(D) == len(F) and loc == "face" else \
            {"vertex_values": mag}
        mesh_png(png, V, F, arrows=(O, Dv), title=f"{name} ({loc}, colour = length)",
                 **kw)
        return [png]
    v = _real(vals)
    if loc == "corner":
        v = v.reshape(len(F), -1).mean(axis=1) if len(F) and v.size % len(F) == 0 else v
        loc = "face"
    v = v.ravel()
    if loc == "face" or (len(v) == len(F) and len(v) != len(V)):
        if len(v) != len(F):
            log.warning("field_pictures: %d face values for %d faces", len(v), len(F))
            return []
        mesh_png(png, V, F, face_values=v, title=f"{name} (per face)")
        rgba, _ = values_to_rgba(v)
        _face_colored_ply(ply, V, F, rgba)
        return [png, ply]
    if len(v) != len(V):
        log.warning("field_pictures: %d vertex values for %d vertices", len(v), len(V))
        return []
    mesh_png(png, V, F, vertex_values=v, title=f"{name} (per vertex)")
    colored_ply(ply, V, F, v)
    return [png, ply]


def polyline_files(polylines: Any, stem: str | Path) -> list[Path]:
    """``stem.ply`` (vertices + edges) and ``stem.png`` (over the mesh when it is set)."""
    stem = Path(stem)
    lines = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in (polylines.lines or [])]
    closed = list(getattr(polylines, "closed", None) or [])
    ply, png = stem.with_suffix(".ply"), stem.with_suffix(".png")
    files = [lines_ply(ply, lines, closed)]
    try:
        draw = [np.vstack([p, p[:1]]) if (i < len(closed) and closed[i] and len(p) > 2) else p
                for i, p in enumerate(lines)]
        values = getattr(polylines, "values", None)
        colors = None
        if values is not None and len(values) == len(lines) and len(lines):
            try:
                colors = np.asarray(values, dtype=np.float64)
            except (TypeError, ValueError):
                colors = None
        mesh = getattr(polylines, "mesh", None)
        if mesh is not None:
            V, F = _mesh_arrays(mesh)
        else:
            V, F = np.zeros((0, 3)), np.zeros((0, 3), np.int64)
        name = getattr(polylines, "name", "") or "polylines"
        mesh_png(png, V, F, lines=draw, line_colors=colors, cmap="plasma",
                 title=f"{name} ({len(lines)} lines)")
        files.append(png)
    except Exception:
        log.warning("polyline_files: could not draw %s", png, exc_info=True)
    return files
