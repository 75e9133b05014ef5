"""The data of one picture of a sculpting style (:class:`~.types.StylePreview`): every patch's
toolpaths and the tool frames every few samples; :mod:`.codecs` draws it."""

from __future__ import annotations

import numpy as np

from fabflow.nodes.types import Mesh

from .types import StylePreview

__all__ = ["StylePreview", "make_preview", "carved_clay_png", "carved_figures"]

def make_preview(poses: list, mesh: Mesh, labels=None, every: int = 25,
                 axis_length: float = 0.006, title: str = "",
                 view=(50.0, -70.0)) -> StylePreview:
    paths, pp, O, Fr = [], [], [], []
    per_patch = {}
    for tp in poses:
        for ix in tp.paths():
            paths.append(tp.positions[ix])
            pp.append(int(tp.patch_id[ix[0]]))
            sel = ix[::max(1, int(every))]
            O.append(tp.positions[sel])
            Fr.append(tp.frames[sel])
        if len(tp):
            k = int(tp.patch_id[0])
            d = per_patch.setdefault(k, {"paths": 0, "samples": 0, "length": 0.0})
            for ix in tp.paths():
                d["paths"] += 1
                d["samples"] += len(ix)
                d["length"] += float(np.linalg.norm(np.diff(tp.positions[ix], axis=0),
                                                    axis=1).sum())
    summary = {"patches": len(per_patch), "paths": len(paths),
               "samples": int(sum(d["samples"] for d in per_patch.values())),
               "per_patch": {str(k): v for k, v in sorted(per_patch.items())}}
    title = title or f"{len(per_patch)} patches, {len(paths)} toolpaths"
    return StylePreview(mesh, np.asarray(labels if labels is not None else np.zeros(0)),
                        paths, pp, np.vstack(O) if O else np.zeros((0, 3)),
                        np.concatenate(Fr) if Fr else np.zeros((0, 3, 3)), axis_length,
                        title, tuple(view), summary)


# ---------------------------------------------------------------------------------------------
# the carved clay (sculpt.simulate's deviation picture)
_CLAY = np.array([0.80, 0.62, 0.47])     # terracotta clay
_WALL_GREY = np.array([0.72, 0.71, 0.69])


def _vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (unit; zero where undefined)."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    vn = np.zeros_like(V)
    for k in range(3):
        np.add.at(vn, F[:, k], fn)
    ln = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.divide(vn, ln, out=np.zeros_like(vn), where=ln > 0)


def _classes(V, F, d, tol_mm: float, steep: float = 60.0):
    """Per face: area, value (its vertices' mean), and the masks ``base`` (facing down at the
    model's lowest level: it stands on the turntable), ``blank`` (faces leaning more than
    ``steep`` degrees from +z with more than ``tol_mm`` of clay left, when those faces' area-
    median is clay left beyond tol_mm too: the sides of a blank the loop did not cut, their
    rounded foot and rim included; a model whose steep sides were cut has none) and
    ``surface`` (the rest)."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area = 0.5 * np.linalg.norm(fn, axis=1)
    nz = np.divide(fn[:, 2], 2 * area, out=np.zeros(len(F)), where=area > 0)
    fd = d[F].mean(axis=1)
    ok = np.isfinite(fd) & (area > 0)
    zf = V[F, 2].max(axis=1)
    base = ok & (nz < -0.9) & (zf <= V[:, 2].min() + 2e-3)
    steep_f = ok & ~base & (nz < np.cos(np.radians(steep)))
    median = np.nan
    blank = np.zeros(len(F), bool)
    if steep_f.any():
        o = np.argsort(fd[steep_f])
        c = np.cumsum(area[steep_f][o])
        median = float(fd[steep_f][o][np.searchsorted(c, 0.5 * c[-1])])
        if median > tol_mm:
            blank = steep_f & (fd > tol_mm)
    return area, fd, base, blank, ok & ~base & ~blank, median


def carved_figures(V, F, d_mm, tol_mm: float, steep: float = 60.0) -> dict:
    """Area-weighted figures of the signed deviation (mm, one value per vertex of the carved
    surface V, F; a face's value is its vertices' mean). The faces split into the base
    (facing down at the lowest level), the ``blank`` (steep sides, leaning more than ``steep``
    degrees from +z, with more than tol_mm of clay left, when the steep sides' median is clay
    left beyond tol_mm: the blank's sides the loop did not cut) and the ``surface`` (the rest:
    what was cut, or should have been). Over the surface: RMS, share within +-tol_mm, extremes;
    the blank's median; the shares of surface and blank in their sum; ``pieces``: how many
    separate pieces the mesh makes (1: nothing loose)."""
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    d = np.asarray(d_mm, float)
    area, fd, base, blank, surf, _ = _classes(V, F, d, tol_mm, steep)
    seen = area[surf].sum() + area[blank].sum()
    out = {"surface_area_share": float(area[surf].sum() / max(seen, 1e-300)),
           "blank_area_share": float(area[blank].sum() / max(seen, 1e-300))}
    if surf.any():
        w = area[surf] / area[surf].sum()
        out.update({"surface_rms": float(np.sqrt(np.sum(w * fd[surf] ** 2))),
                    "surface_within": float(np.sum(w[np.abs(fd[surf]) <= tol_mm])),
                    "surface_min": float(fd[surf].min()),
                    "surface_max": float(fd[surf].max())})
    if blank.any():
        o = np.argsort(fd[blank])
        c = np.cumsum(area[blank][o])
        out["blank_median"] = float(fd[blank][o][np.searchsorted(c, 0.5 * c[-1])])
    if len(F):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]]])
        g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(V), len(V)))
        _, lab = connected_components(g, directed=False)
        out["pieces"] = len(np.unique(lab[F[:, 0]]))
    return out


def carved_clay_png(path, V, F, d_mm, tol_mm: float, limit_mm: float,
                    cmap: str = "RdBu_r", steep: float = 60.0, colorbar=None):
    """Two views of the carved surface (V, F; metres) side by side, from the same camera:
    the clay as it is (terracotta, raking light from the upper left, smooth vertex normals:
    the shape reads as in a photograph) and the same clay coloured by the signed deviation
    ``d_mm`` (one value per vertex, mm) over the symmetric range +-limit_mm with its legend,
    shaded by the same light at half strength. Steep sides still wearing the blank's layer
    are grey in the deviation view, its thickness in the title; the title states the rest's
    RMS, share within +-tol_mm and extremes (:func:`carved_figures`).
    ``colorbar``: ticks / ticklabels / extend / ends / label as for
    :func:`fabflow.nodes.viz.render.mesh_png`. Returns the PNG's path."""
    from pathlib import Path

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from fabflow.nodes.viz.render import plain_label, values_to_rgba

    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    d = np.asarray(d_mm, float)
    figs = carved_figures(V, F, d, tol_mm, steep)
    lo, hi = V.min(0), V.max(0)
    ext = hi - lo
    flat = ext[2] < 0.5 * max(ext[0], ext[1])
    elev, azim = (58.0, -78.0) if flat else (22.0, -60.0)
    e, a = np.radians(elev), np.radians(azim)
    eye = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    # the key light from the picture's upper left: behind a flat model seen from above,
    # in front of a standing one
    le, la = np.radians(45.0), np.radians(azim + (210.0 if flat else -50.0))
    light = np.array([np.cos(le) * np.cos(la), np.cos(le) * np.sin(la), np.sin(le)])

    vn = _vertex_normals(V, F)
    fn_flat = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    front = fn_flat @ eye > 0          # a closed outward surface: the back faces are hidden
    Ff = F[front]
    n = vn[Ff].mean(axis=1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    # a key light from the upper left and a weaker fill from the camera (no wall goes black)
    lam = np.clip(0.75 * np.clip(n @ light, 0.0, 1.0) + 0.3 * np.clip(n @ eye, 0.0, 1.0),
                  0.0, 1.0)
    half = (light + eye) / np.linalg.norm(light + eye)
    spec = 0.10 * np.clip(n @ half, 0.0, 1.0) ** 24
    wall = _classes(V, F, d, tol_mm, steep)[3][front]
    tri = V[Ff]

    clay = np.clip(_CLAY[None] * (0.2 + 0.8 * lam[:, None]) + spec[:, None], 0, 1)
    fd = d[Ff].mean(axis=1)
    rgba, _ = values_to_rgba(fd, cmap, (-limit_mm, limit_mm))
    dev = rgba[:, :3].copy()
    dev[wall] = _WALL_GREY
    dev = np.clip(dev * (0.55 + 0.45 * lam[:, None]), 0, 1)

    fig = Figure(figsize=(14.0, 7.2), dpi=100)
    FigureCanvasAgg(fig)
    axes = [fig.add_axes([0.0, 0.0, 0.45, 0.82], projection="3d"),
            fig.add_axes([0.43, 0.0, 0.45, 0.82], projection="3d")]
    c = 0.5 * (lo + hi)
    r = 0.5 * float(ext.max()) * 1.02
    pieces = figs.get("pieces", 1)
    for ax, col, sub in zip(axes, (clay, dev), (
            f"the carved clay ({1000 * ext[0]:.0f} x {1000 * ext[1]:.0f} x "
            f"{1000 * ext[2]:.0f} mm), "
            + ("one piece" if pieces == 1 else f"{pieces} separate pieces"),
            "signed deviation from the target"), strict=True):
        ax.view_init(elev=elev, azim=azim)
        ax.set_proj_type("ortho")
        ax.add_collection3d(Poly3DCollection(tri, facecolors=col, edgecolors=col,
                                             linewidths=0.0, antialiased=False))
        ax.set_xlim(c[0] - r, c[0] + r)
        ax.set_ylim(c[1] - r, c[1] + r)
        ax.set_zlim(c[2] - r, c[2] + r)
        ax.set_box_aspect((1, 1, 1), zoom=1.45 if flat else 1.15)
        ax.set_axis_off()
        fig.text(ax.get_position().x0 + 0.225, 0.86, plain_label(sub), ha="center",
                 fontsize=11, parse_math=False)
    opts = dict(colorbar or {})
    cax = fig.add_axes([0.905, 0.14, 0.018, 0.62])
    cb = fig.colorbar(ScalarMappable(Normalize(-limit_mm, limit_mm), cmap), cax=cax,
                      extend=opts.get("extend", "neither"))
    if "ticks" in opts:
        cb.set_ticks(list(opts["ticks"]))
        if "ticklabels" in opts:
            cb.set_ticklabels([plain_label(t) for t in opts["ticklabels"]], parse_math=False)
    cb.set_label(plain_label(opts.get("label", "signed deviation (mm)")), parse_math=False)
    for y, text in zip((-0.1, 1.1), opts.get("ends", ()), strict=False):
        cb.ax.text(0.5, y, plain_label(text), transform=cb.ax.transAxes, ha="center",
                   va="center", fontsize=9, parse_math=False)

    def mm(x):
        return f"{x:+.1f}".replace("-", "\u2212")

    line1 = "carved clay vs target"
    if "surface_rms" in figs:
        line1 += (f" (all but the base and the grey sides): RMS {figs['surface_rms']:.2f} mm, "
                  f"{100 * figs['surface_within']:.0f} % within \u00b1{tol_mm:g} mm, "
                  f"{mm(figs['surface_min'])} .. {mm(figs['surface_max'])} mm")
    line2 = ""
    if "blank_median" in figs:
        line2 = (f"grey: the uncut blank, sides steeper than {steep:g}\u00b0 with over "
                 f"{tol_mm:g} mm of clay left ({mm(figs['blank_median'])} mm median, "
                 f"{100 * figs['blank_area_share']:.0f} % of the surface)")
    fig.text(0.02, 0.965, plain_label(line1), fontsize=12, parse_math=False)
    if line2:
        fig.text(0.02, 0.93, plain_label(line2), fontsize=10, color="0.3", parse_math=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, format="png")
    return path
