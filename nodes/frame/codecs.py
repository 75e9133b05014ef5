"""File codecs, pictures and example values of the frame domain's port types (:mod:`.types`).

Registered with :func:`fabflow.engine.types.register_codec` (and ``register_picture``,
``register_example``) when :mod:`fabflow.nodes.frame` is imported. Every codec is lossless:
reading a written file gives a value equal to the one written (the round-trip test checks it).

* ``Frame``: JSON (:meth:`~.types.Frame.to_json`); pictures: a PNG of the bars (coloured by kind
  or ``attrs['bar_values']``, violations red, removed bars grey) and the bars as tubes in an
  OBJ and a face-coloured PLY.
* ``OptHistory``: JSON; picture: objective and violation per IPOPT iteration (PNG).
* ``FabSequence``: JSON (:meth:`~.types.FabSequence.to_json`).
* ``Decomposition``: JSON (face units, cuts, seeds, figures, name) with the surface as a PLY
  beside it; picture: the units in colours, the cuts red (PNG).
* ``FrameStripes``, ``UnitParameterization``: ``.npz`` holding the value's wire encoding
  (header and arrays: every field, nested meshes included); pictures: both stripe families on
  the surface / the u and v parameterizations with their isolines (PNG).

Rhino interop (target ``"rhino"``, for the Hops endpoints): a ``Frame`` is Grasshopper
geometry in two branches: ``{0}`` its bars as ``PolylineCurve`` curves (one per continuous bar,
one per straight bar), ``{1}`` one mesh of tubes (the bars at their diameters).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from fabflow.engine.types import (
    EXAMPLES,
    InteropContext,
    from_wire,
    register_codec,
    register_example,
    register_interop,
    register_picture,
    to_wire,
)
from fabflow.nodes.codecs import read_mesh, rhino_mesh, rhino_polyline, write_mesh
from fabflow.nodes.field import isolines as ik
from fabflow.nodes.types import Mesh, Patch
from fabflow.nodes.viz import render

from .types import (
    Decomposition,
    FabSequence,
    Frame,
    FrameStripes,
    OptHistory,
    UnitParameterization,
    cantilever,
)

__all__ = ["write_wire_npz", "read_wire_npz"]

log = logging.getLogger(__name__)


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, dict):
        return {str(a): _jsonable(b) for a, b in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


# ---------------------------------------------------------------------------------------------
# any port value as its wire encoding in an .npz (lossless by construction)
def write_wire_npz(value: Any, path: Path) -> list[Path]:
    """``value``'s wire header (JSON) and arrays in one compressed ``.npz``."""
    header, arrays = to_wire(value)
    path = Path(path)
    with path.open("wb") as fh:
        np.savez_compressed(fh, header=np.array(json.dumps(header)),
                            **{f"a{i}": a for i, a in enumerate(arrays)})
    return [path]


def read_wire_npz(path: Path) -> Any:
    """Inverse of :func:`write_wire_npz`."""
    with np.load(Path(path), allow_pickle=False) as d:
        header = json.loads(str(d["header"]))
        arrays = [d[f"a{i}"] for i in range(len(d.files) - 1)]
    return from_wire(header, arrays)


# ---------------------------------------------------------------------------------------------
# Frame
def _colormap(vals: np.ndarray) -> np.ndarray:
    vals = np.asarray(vals, float)
    if vals.size == 0:
        return np.zeros((0, 4))
    lo, hi = np.nanmin(vals), np.nanmax(vals)
    t = np.zeros_like(vals) if hi - lo < 1e-300 else (vals - lo) / (hi - lo)
    return np.asarray(matplotlib.colormaps["viridis"](np.nan_to_num(t)), float)


def _write_obj(path: Path, V, F) -> Path:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in V]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_ply(path: Path, V, F, face_rgba) -> Path:
    rgb = np.clip(np.asarray(face_rgba)[:, :3] * 255, 0, 255).astype(int)
    head = ["ply", "format ascii 1.0", f"element vertex {len(V)}", "property float x",
            "property float y", "property float z", f"element face {len(F)}",
            "property list uchar int vertex_indices", "property uchar red",
            "property uchar green", "property uchar blue", "end_header"]
    body = [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in V]
    body += [f"3 {a} {b} {c} {r} {g} {bl}" for (a, b, c), (r, g, bl) in zip(F, rgb, strict=True)]
    path.write_text("\n".join(head + body) + "\n")
    return path


def _write_frame(frame: Frame, path: Path) -> list[Path]:
    path = Path(path)
    path.write_text(json.dumps(frame.to_json()))
    return [path]


def _read_frame(path: Path) -> Frame:
    return Frame.from_json(json.loads(Path(path).read_text()))


def _frame_tubes(frame: Frame, stem: Path) -> list[Path]:
    """The bars as tubes: an OBJ and a PLY with faces coloured like the PNG."""
    stem = Path(stem)
    V, F, fb = frame.tube_mesh()
    vals, _ = frame.bar_values()
    colors = _colormap(vals)[fb]
    return [_write_obj(stem.with_name(stem.name + "_tubes.obj"), V, F),
            _write_ply(stem.with_name(stem.name + "_tubes.ply"), V, F, colors)]


def frame_png(frame: Frame, path: Path, title: str | None = None) -> Path:
    """PNG: bars as lines coloured by kind or ``attrs['bar_values']``, violations red, removed
    bars grey, supported nodes as points."""
    vals, vname = frame.bar_values()
    cols = _colormap(vals)
    viol = np.asarray(frame.attrs.get("violations", []), dtype=np.int64).reshape(-1)
    viol = viol[(viol >= 0) & (viol < frame.n_bars)]
    cols[viol] = (1.0, 0.0, 0.0, 1.0)
    lines = [frame.nodes[[a, b]] for a, b in frame.bars]
    colors = [tuple(c) for c in cols]
    for a, b in frame.removed_bar_pairs():
        lines.append(frame.nodes[[a, b]])
        colors.append((0.7, 0.7, 0.7, 0.5))
    return render.mesh_png(Path(path), np.zeros((0, 3)), np.zeros((0, 3), np.int64),
                           lines=lines, line_colors=colors,
                           points=frame.nodes[frame.support_mask.any(axis=1)],
                           title=title or f"{frame.name or 'frame'} ({vname})")


def _frame_picture(frame: Frame, stem: Path) -> list[Path]:
    stem = Path(stem)
    return [frame_png(frame, stem.with_name(stem.name + ".png"))]


# ---------------------------------------------------------------------------------------------
# OptHistory
def _write_history(h: OptHistory, path: Path) -> list[Path]:
    path = Path(path)
    path.write_text(json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                for k, v in h._fields().items()}))
    return [path]


def _read_history(path: Path) -> OptHistory:
    d = json.loads(Path(path).read_text())
    return OptHistory(**{k: (np.asarray(v, float) if isinstance(v, list) else v)
                         for k, v in d.items()})


def _history_picture(h: OptHistory, stem: Path) -> list[Path]:
    fig = Figure(figsize=(6, 3.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(h.iteration, h.objective, "b-", label="objective")
    ax.set_xlabel("IPOPT iteration")
    ax.set_ylabel("objective", color="b")
    ax2 = ax.twinx()
    v = np.where(np.isfinite(h.violation), h.violation, np.nan)
    ax2.semilogy(h.iteration, np.maximum(v, 1e-12), "r-", label="violation")
    ax2.set_ylabel("max constraint violation", color="r")
    ax.set_title(render.plain_label(h.name or "optimization"), parse_math=False)
    fig.tight_layout()
    png = Path(stem).with_suffix(".png")
    fig.savefig(png)
    return [png]


# ---------------------------------------------------------------------------------------------
# FabSequence
def _write_sequence(seq: FabSequence, path: Path) -> list[Path]:
    path = Path(path)
    path.write_text(json.dumps(seq.to_json(), indent=1))
    return [path]


def _read_sequence(path: Path) -> FabSequence:
    d = json.loads(Path(path).read_text())
    return FabSequence(d["steps"], d.get("figures", {}), d.get("name", ""))


# ---------------------------------------------------------------------------------------------
# Decomposition
def _decomposition_mesh_path(path: Path) -> Path:
    return Path(path).with_name(Path(path).stem + "_mesh.ply")


def _write_decomposition(dec: Decomposition, path: Path) -> list[Path]:
    path = Path(path)
    path.write_text(json.dumps({
        "name": dec.name, "face_unit": np.asarray(dec.face_unit).tolist(),
        "cuts": [np.asarray(c).tolist() for c in dec.cuts],
        "cut_ends": [list(e) for e in dec.cut_ends],
        "seeds": np.asarray(dec.seeds).tolist(), "figures": _jsonable(dec.figures)},
        default=float))
    return [path, *write_mesh(dec.mesh, _decomposition_mesh_path(path))]


def _read_decomposition(path: Path) -> Decomposition:
    d = json.loads(Path(path).read_text())
    return Decomposition(read_mesh(_decomposition_mesh_path(path)),
                         np.asarray(d["face_unit"], np.int64),
                         [np.asarray(c, float).reshape(-1, 3) for c in d["cuts"]],
                         d["cut_ends"], np.asarray(d["seeds"], float).reshape(-1, 3),
                         d["figures"], d["name"])


def _decomposition_picture(dec: Decomposition, stem: Path) -> list[Path]:
    cm = matplotlib.colormaps["tab10"]
    fc = np.asarray([cm(int(u) % 10) for u in dec.face_unit])
    return [render.mesh_png(
        Path(stem).with_suffix(".png"), dec.mesh.vertices, dec.mesh.faces, face_colors=fc,
        lines=[np.asarray(c) for c in dec.cuts], line_colors="red",
        points=np.asarray(dec.seeds).reshape(-1, 3) if len(dec.seeds) else None,
        title=f"{dec.name}: {int(np.max(dec.face_unit)) + 1} units, "
              f"{len(dec.cuts)} cuts (red), seeds (points)")]


# ---------------------------------------------------------------------------------------------
# FrameStripes
def _stripes_picture(fs: FrameStripes, stem: Path) -> list[Path]:
    V, F = fs.mesh.vertices, fs.mesh.faces
    lines, cols = [], []
    for pat, col in ((fs.continuous, (0.1, 0.2, 0.9, 1.0)),
                     (fs.straight, (0.9, 0.4, 0.0, 1.0))):
        try:
            iso = ik.stripe_isolines(V, F, pat.alpha, pat.fork, pat.alpha_end)
        except Exception:  # a picture must never break writing the data
            log.warning("FrameStripes: no isolines of %s", pat.name, exc_info=True)
            continue
        for ln in iso:
            lines.append(ln.points)
            cols.append(col)
    stem = Path(stem)
    return [render.mesh_png(
        stem.with_name(stem.name + "_stripes.png"), V, F,
        vertex_values=1e3 / fs.density_cont, cmap="viridis_r", lines=lines,
        line_colors=cols,
        title=f"{fs.name}: continuous (blue) and straight (orange) stripes; colour = "
              "continuous-bar spacing (mm)")]


# ---------------------------------------------------------------------------------------------
# UnitParameterization
def _parameterization_pictures(par: UnitParameterization, stem: Path) -> list[Path]:
    stem = Path(stem)
    V, F = par.mesh.vertices, par.mesh.faces
    seg_lines = [V[par.segment_vertices(s)] for s in range(4)]
    files = []
    for name, f, nlev, key, pair in (("u", par.u, par.n_u, "continuous", (par.u0, par.u1)),
                                     ("v", par.v, par.n_v, "straight", (par.v0, par.v1))):
        lv = np.clip(np.arange(nlev + 1) / max(nlev, 1), 1e-6, 1 - 1e-6)
        if name == "v":  # the straight bars' levels (staggered: quarter offsets)
            lv = (np.arange(2 * nlev) + 0.5) / (2 * nlev)
        seg_cols = ["black" if s in pair else "grey" for s in range(4)]
        try:
            iso = ik.scalar_isolines(V, F, f, lv)
            lines = [ln.points for ln in iso] + seg_lines
            cols = ["white"] * len(iso) + seg_cols
            files.append(render.mesh_png(
                stem.with_name(stem.name + f"_{name}.png"), V, F, vertex_values=f,
                lines=lines, line_colors=cols, clim=(0.0, 1.0),
                title=f"{par.name or 'unit'}: {name} = 0/1 on the black segments; "
                      f"{key} bars along the white isolines ({nlev} gaps)"))
        except Exception:  # a picture must never break writing the data
            log.warning("UnitParameterization: could not draw %s (%s)", stem, name,
                        exc_info=True)
    return files


# ---------------------------------------------------------------------------------------------
# examples (small, typical values for the round-trip test)
def _example_mesh() -> Mesh:
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.2], [0, 1, 0.1]], float)
    return Mesh(V, np.array([[0, 1, 2], [0, 2, 3]]), "unit")


def _example_frame() -> Frame:
    f = cantilever(1.0, 2, tip_load=(0.0, 0.0, -100.0, 0.0, 0.0, 0.0))
    return f.replace(attrs={"bar_values": np.array([0.25, 0.5]), "bar_values_name": "ratio"},
                     name="cantilever")


def _example_history() -> OptHistory:
    return OptHistory.from_records([{"objective": 2.0, "violation": 0.5, "time": 0.1},
                                    {"objective": 1.5, "violation": None, "inf_pr": 1e-3,
                                     "inf_du": 2e-3, "time": 0.2}], "opt")


def _example_sequence() -> FabSequence:
    return FabSequence([{"step": 0, "bar": 0, "nodes": [0, 1, 2],
                         "operations": [{"op": "bend", "node": 1, "angle": 12.5}]}],
                       {"steps": 1}, "unit_sequence")


def _example_decomposition() -> Decomposition:
    return Decomposition(_example_mesh(), np.array([0, 1]),
                         [np.array([[0.0, 0, 0], [1, 1, 0.2]])], [["boundary", "boundary"]],
                         np.array([[0.5, 0.5, 0.1]]), {"units": 2, "cuts": 1}, "dec")


def _example_stripes() -> FrameStripes:
    sp = EXAMPLES["StripePattern"]()
    mesh = sp.mesh
    n = mesh.n_vertices
    return FrameStripes(mesh, EXAMPLES["DirectionField"](), sp, sp, np.full(n, 20.0),
                        np.full(n, 12.5), np.linspace(1e5, 4e5, n),
                        {"cont_min": 0.03, "cont_max": 0.09}, "first", "stripes")


def _example_parameterization() -> UnitParameterization:
    mesh = _example_mesh()
    unit = Patch(mesh, np.array([0, 1]), np.arange(4), 0, {"corners": [0, 1, 2, 3]})
    return UnitParameterization(unit, np.array([0.0, 0.0, 1.0, 1.0]),
                                np.array([0.0, 1.0, 1.0, 0.0]), 2, 3, np.arange(4),
                                np.arange(4), np.arange(4), 0, 2, 3, 1, [1],
                                np.tile([1.0, 0.0, 0.0], (4, 1)), np.full(4, 20.0),
                                np.full(4, 12.5), {"levels_u": 3}, "unit_0")


register_codec(Frame, ".json", _write_frame, _read_frame)
register_picture(Frame, _frame_tubes)
register_picture(Frame, _frame_picture)
register_codec(OptHistory, ".json", _write_history, _read_history)
register_picture(OptHistory, _history_picture)
register_codec(FabSequence, ".json", _write_sequence, _read_sequence)
register_codec(Decomposition, ".json", _write_decomposition, _read_decomposition)
register_picture(Decomposition, _decomposition_picture)
register_codec(FrameStripes, ".npz", write_wire_npz, read_wire_npz)
register_picture(FrameStripes, _stripes_picture)
register_codec(UnitParameterization, ".npz", write_wire_npz, read_wire_npz)
register_picture(UnitParameterization, _parameterization_pictures)
register_example(Frame, _example_frame)
register_example(OptHistory, _example_history)
register_example(FabSequence, _example_sequence)
register_example(Decomposition, _example_decomposition)
register_example(FrameStripes, _example_stripes)
register_example(UnitParameterization, _example_parameterization)


# ---------------------------------------------------------------------------------------------
# Rhino interop (Hops)
def frame_polylines(frame: Frame) -> list[np.ndarray]:
    """The frame's bars as polylines (metres): each continuous bar along its chain, each
    straight bar as a segment."""
    out = [frame.nodes[np.asarray(c, np.int64)] for c in frame.chains if len(c) >= 2]
    straight = np.asarray(frame.bar_kind) != 0
    out += [frame.nodes[[a, b]] for a, b in np.asarray(frame.bars)[straight]]
    return out


def _frame_to_rhino(frame: Frame, ctx: InteropContext) -> list[list[tuple[str, Any]]]:
    curves = [rhino_polyline(P, False, ctx.unit) for P in frame_polylines(frame)]
    V, F, _ = frame.tube_mesh()
    return [curves, [rhino_mesh(V, F, ctx.unit)]]


register_interop("rhino", Frame, "Geometry", _frame_to_rhino,
                 description="branch {0}: the bars as polylines, {1}: a mesh of tubes")
