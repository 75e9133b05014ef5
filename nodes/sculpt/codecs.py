"""File codecs, pictures and example values of the sculpt domain's port types (:mod:`.types`).

Registered with :func:`fabflow.engine.types.register_codec` (and ``register_picture``,
``register_example``) when :mod:`fabflow.nodes.sculpt` is imported. Every codec is lossless:
reading a written file gives a value equal to the one written (the round-trip test checks it).

* ``ToolPoses``: JSON, the target mesh beside it (``<name>.target.ply``); picture: the poses'
  toolpaths and frames over the cropped target (PNG).
* ``LoopTool``: JSON, its mesh beside it (``<name>.ply``); picture: the tool (PNG).
* ``Trajectory``: JSON (labels by name); pictures: the tool path coloured by segment (PNG, when
  ``attrs['tool_xyz']`` is there). No program is written from a bare Trajectory: URScript
  comes only from sculpt.urscript, after its export-time verification.
* ``RobotCell``: JSON, the tool beside it (``<name>.tool.json`` with its mesh); picture: the tool.
* ``URScriptPrograms``: one program: the ``.script`` itself; several: each chunk as
  ``<name>_<program>.script`` and the ``.script`` holding all of them, each after a
  ``# fabflow-program <name>`` line; the export-time verification (verdict per patch) beside
  them as ``<name>.verification.json``.
* ``PatchLayout``: JSON (labels, cover, strokes, groups), the target mesh beside it
  (``<name>.mesh.ply``); pictures: patches in colours with the strokes (PNG) and a
  face-coloured PLY.
* ``StylePreview``: JSON summary, the full value beside it (``<name>.value.npz``, its wire
  encoding); picture: the style (PNG).
* ``DeviationField`` (sculpt.simulate's ``deviation``): ``.npz`` like a ScalarField plus its
  tolerance; pictures: the carved clay as it is beside the same clay coloured by the signed
  deviation in a diverging colour map over a symmetric range with a legend in mm (over-/
  under-cut labelled, uncarved walls grey; :func:`.preview.carved_clay_png`), and a PLY
  of the carved surface with the same vertex colours and the deviation (mm) as each vertex's
  ``quality`` (MeshLab, CloudCompare, Rhino read both).

Rhino interop (target ``"rhino"``, for the Hops endpoints): ``ToolPoses`` are planes (origin the
tool centre, X the facing direction, Y the aligning one, Z the surface normal), one branch per
toolpath; a ``Trajectory`` is its tool path (``attrs['tool_xyz']``) as polylines, one per run of
samples of one segment label; ``URScriptPrograms`` are text, one item per program; a
``LoopTool`` is its mesh in the tool frame; a ``StylePreview`` its paths as polylines; a
``PatchLayout`` one mesh per patch (faces by label).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from fabflow.engine.types import (
    InteropContext,
    from_wire,
    jsonable,
    register_codec,
    register_example,
    register_interop,
    register_picture,
    to_wire,
)
from fabflow.nodes.codecs import (
    array_text,
    mesh_arrays,
    mesh_from_arrays,
    read_mesh,
    rhino_mesh,
    rhino_plane,
    rhino_polyline,
    text_array,
    write_mesh,
)
from fabflow.nodes.types import Mesh
from fabflow.nodes.viz import render

from .decompose import _PALETTE, patch_colors
from .types import (
    SEGMENT_LABELS,
    DeviationField,
    LoopTool,
    PatchLayout,
    RobotCell,
    StylePreview,
    ToolPoses,
    Trajectory,
    URScriptPrograms,
)

__all__: list[str] = []

log = logging.getLogger(__name__)

_AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # inclining, facing, aligning
_PROGRAM_TAG = "# fabflow-program "


def _tolist(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, dict):
        return {k: _tolist(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_tolist(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def _side(path: Path, suffix: str) -> Path:
    return Path(path).with_suffix(suffix)


# ---------------------------------------------------------------------------------------------
# ToolPoses
def _write_poses(tp: ToolPoses, path: Path) -> list[Path]:
    path = Path(path)
    path.write_text(json.dumps({
        "positions": tp.positions.tolist(), "frames": tp.frames.tolist(),
        "path_id": tp.path_id.tolist(), "patch_id": tp.patch_id.tolist(),
        "attrs": _tolist(tp.attrs)}))
    files = [path]
    if tp.target is not None:
        files += write_mesh(tp.target, _side(path, ".target.ply"))
    return files


def _read_poses(path: Path) -> ToolPoses:
    d = json.loads(Path(path).read_text())
    tgt = _side(path, ".target.ply")
    target = read_mesh(tgt) if tgt.exists() else None
    return ToolPoses(np.asarray(d["positions"], float), np.asarray(d["frames"], float),
                     np.asarray(d["path_id"], int), np.asarray(d["patch_id"], int), target,
                     d.get("attrs", {}))


def _poses_picture(tp: ToolPoses, stem: Path) -> list[Path]:
    """The target cropped around the poses (pale), the toolpaths in colours, and the frames
    as three short axes every few samples: inclining red, facing green, aligning blue."""
    if len(tp) == 0:
        return []
    P = tp.positions
    lo, hi = P.min(0), P.max(0)
    ext = float(np.max(hi - lo)) if len(P) > 1 else 0.02
    pad = 0.1 * ext + 0.005
    V = np.zeros((0, 3))
    F = np.zeros((0, 3), int)
    if tp.target is not None and tp.target.n_faces:
        V, F0 = tp.target.vertices, tp.target.faces
        c = V[F0].mean(1)
        F = F0[np.all((c >= lo - pad) & (c <= hi + pad), axis=1)]
    paths = tp.paths()
    lines, colors = [], []
    pal = ("#444444", "#8c564b", "#9467bd", "#e377c2", "#7f7f7f", "#17becf")
    for k, ix in enumerate(paths):
        lines.append(P[ix])
        colors.append(pal[k % len(pal)])
    # about 100 frames over the whole set, at least the ends of every path
    step = max(1, len(tp) // 100)
    sel = np.unique(np.concatenate([np.concatenate([ix[::step], ix[-1:]]) for ix in paths]))
    L = float(tp.attrs.get("arrow_length", 0.0)) or 0.25 * float(
        tp.attrs.get("tool_width", 0.02))
    L = min(L, 0.06 * ext) if ext > 0 else L
    for j, col in enumerate(_AXIS_COLORS):
        for i in sel:
            lines.append(np.stack([P[i], P[i] + L * tp.frames[i, :, j]]))
            colors.append(col)
    rgba = np.tile([0.85, 0.85, 0.88, 1.0], (len(F), 1))
    n_p = len(np.unique(tp.patch_id))
    title = ((f"patch {int(tp.patch_id[0])}: " if n_p == 1 else f"{n_p} patches: ")
             + f"{len(tp)} tool poses, {len(paths)} paths; "
             + "inclining red, facing green, aligning blue")
    return [render.mesh_png(Path(stem).with_suffix(".png"), V, F,
                            face_colors=rgba if len(F) else None, lines=lines,
                            line_colors=colors, title=title)]


# ---------------------------------------------------------------------------------------------
# LoopTool
def _write_tool(t: LoopTool, path: Path) -> list[Path]:
    path = Path(path)
    path.write_text(json.dumps({
        "loop": t.loop.tolist(), "handle": t.handle.tolist(),
        "centerline": t.centerline.tolist(), "profile": t.profile,
        "width": t.width, "depth": t.depth, "wire_diameter": t.wire_diameter,
        "handle_size": t.handle_size, "handle_length": t.handle_length,
        "offset": t.offset.tolist()}))
    files = [path]
    if t.mesh is not None:
        files += write_mesh(t.mesh, _side(path, ".ply"))
    return files


def _read_tool(path: Path) -> LoopTool:
    d = json.loads(Path(path).read_text())
    ply = _side(path, ".ply")
    return LoopTool(mesh=read_mesh(ply) if ply.exists() else None, **d)


def _tool_picture(t: LoopTool, stem: Path) -> list[Path]:
    if t.mesh is None:
        return []
    return [render.mesh_png(Path(stem).with_suffix(".png"), t.mesh.vertices, t.mesh.faces,
                            title=f"loop tool ({t.profile})")]


# ---------------------------------------------------------------------------------------------
# Trajectory
def _tool_xyz(tr: Trajectory) -> np.ndarray | None:
    xyz = tr.attrs.get("tool_xyz")
    xyz = None if xyz is None else np.asarray(xyz, float).reshape(-1, 3)
    return xyz if xyz is not None and len(xyz) == len(tr) else None


def _write_trajectory(tr: Trajectory, path: Path) -> list[Path]:
    path = Path(path)
    path.write_text(json.dumps({
        "q": tr.q.tolist(), "labels": tr.label_names(), "path_id": tr.path_id.tolist(),
        "times": tr.times.tolist(), "safe": tr.safe.tolist(), "attrs": _tolist(tr.attrs)}))
    return [path]


def _read_trajectory(path: Path) -> Trajectory:
    d = json.loads(Path(path).read_text())
    labels = [SEGMENT_LABELS.index(x) if isinstance(x, str) else int(x) for x in d["labels"]]
    return Trajectory(np.asarray(d["q"], float), np.asarray(labels, int),
                      np.asarray(d["path_id"], int), np.asarray(d["times"], float),
                      np.asarray(d.get("safe", [True] * len(labels)), bool), d.get("attrs", {}))


def _trajectory_picture(tr: Trajectory, stem: Path) -> list[Path]:
    xyz = _tool_xyz(tr)
    if xyz is None:
        return []
    lines, colors = [], []
    cuts = np.flatnonzero(np.diff(tr.labels) != 0) + 1
    for seg in np.split(np.arange(len(tr)), cuts):
        lo = max(seg[0] - 1, 0)
        lines.append(xyz[lo:seg[-1] + 1])
        colors.append(float(tr.labels[seg[0]]))
    return [render.mesh_png(Path(stem).with_suffix(".png"), np.zeros((0, 3)),
                            np.zeros((0, 3), int), lines=lines, line_colors=colors,
                            cmap="viridis", title="tool path (free/inter/cut)")]


# ---------------------------------------------------------------------------------------------
# RobotCell
def _cell_tool_path(path: Path) -> Path:
    path = Path(path)
    return path.with_name(path.stem + ".tool.json")


def _write_cell(cell: RobotCell, path: Path) -> list[Path]:
    path = Path(path)
    d = {k: _tolist(v) for k, v in cell._fields().items() if k != "tool"}
    path.write_text(json.dumps(d))
    return [path, *_write_tool(cell.tool, _cell_tool_path(path))]


def _read_cell(path: Path) -> RobotCell:
    d = json.loads(Path(path).read_text())
    return RobotCell(tool=_read_tool(_cell_tool_path(path)),
                     **{k: (np.asarray(v) if isinstance(v, list) else v) for k, v in d.items()})


def _cell_picture(cell: RobotCell, stem: Path) -> list[Path]:
    return _tool_picture(cell.tool, _cell_tool_path(Path(stem).with_suffix(".json")))


# ---------------------------------------------------------------------------------------------
# URScriptPrograms
def _program_name(text: str) -> str:
    return text.splitlines()[0][4:].split("(")[0]


def _verification_path(path: Path) -> Path:
    path = Path(path)
    return path.with_name(path.stem + ".verification.json")


def _write_programs(up: URScriptPrograms, path: Path) -> list[Path]:
    path = Path(path)
    side = []
    if up.verification:
        vp = _verification_path(path)
        vp.write_text(json.dumps(jsonable(up.verification)))
        side = [vp]
    if len(up.programs) == 1 and up.names == [_program_name(up.programs[0])]:
        path.write_text(up.programs[0])
        return [path, *side]
    path.write_text("".join(f"{_PROGRAM_TAG}{n}\n{text}" for n, text
                            in zip(up.names, up.programs, strict=True)))
    out = [path]
    for n, text in zip(up.names, up.programs, strict=True):
        p = path.with_name(f"{path.stem}_{n}.script")
        p.write_text(text)
        out.append(p)
    return out


def _read_programs(path: Path) -> URScriptPrograms:
    text = Path(path).read_text()
    vp = _verification_path(path)
    ver = json.loads(vp.read_text()) if vp.is_file() else {}
    if not text.startswith(_PROGRAM_TAG):
        return URScriptPrograms([text], [_program_name(text)], ver)
    names, progs = [], []
    for chunk in text.split(_PROGRAM_TAG)[1:]:
        name, _, body = chunk.partition("\n")
        names.append(name)
        progs.append(body)
    return URScriptPrograms(progs, names, ver)


# ---------------------------------------------------------------------------------------------
# PatchLayout
def _write_layout(lay: PatchLayout, path: Path) -> list[Path]:
    path = Path(path)
    path.write_text(json.dumps({
        "labels": np.asarray(lay.labels).tolist(), "cover": np.asarray(lay.cover).tolist(),
        "strokes": [np.asarray(s).tolist() for s in lay.strokes],
        "groups": [list(map(int, g)) for g in lay.groups]}))
    return [path, *write_mesh(lay.mesh, _side(path, ".mesh.ply"))]


def _read_layout(path: Path) -> PatchLayout:
    d = json.loads(Path(path).read_text())
    return PatchLayout(read_mesh(_side(path, ".mesh.ply")), np.asarray(d["labels"], np.int64),
                       np.asarray(d["cover"], np.int64),
                       [np.asarray(s, float).reshape(-1, 3) for s in d["strokes"]],
                       d["groups"])


def _layout_pictures(lay: PatchLayout, stem: Path) -> list[Path]:
    stem = Path(stem)
    V, F = lay.mesh.vertices, lay.mesh.faces
    lab = np.asarray(lay.labels)
    rgba = patch_colors(lab)
    rgba[np.asarray(lay.cover) > 1, :3] *= 0.8  # overlap zones slightly darker
    n = int(lab.max()) + 1 if lab.size else 0
    return [render.mesh_png(
        stem.with_suffix(".png"), V, F, face_colors=rgba,
        lines=[np.asarray(s) for s in lay.strokes] or None, line_colors="black",
        title=f"{n} patches (overlap darker), {len(lay.strokes)} strokes"),
        render._face_colored_ply(stem.with_suffix(".ply"), V, F, rgba)]


# ---------------------------------------------------------------------------------------------
# StylePreview
def _write_preview(pv: StylePreview, path: Path) -> list[Path]:
    path = Path(path)
    path.write_text(json.dumps(pv.summary, indent=1))
    header, arrays = to_wire(pv)
    full = _side(path, ".value.npz")
    with full.open("wb") as fh:
        np.savez_compressed(fh, header=np.array(json.dumps(header)),
                            **{f"a{i}": a for i, a in enumerate(arrays)})
    return [path, full]


def _read_preview(path: Path) -> StylePreview:
    with np.load(_side(path, ".value.npz"), allow_pickle=False) as d:
        header = json.loads(str(d["header"]))
        arrays = [d[f"a{i}"] for i in range(len(d.files) - 1)]
    return from_wire(header, arrays)


def _preview_picture(pv: StylePreview, stem: Path) -> list[Path]:
    lab = np.asarray(pv.labels)
    V, F = pv.mesh.vertices, pv.mesh.faces
    if lab.size == len(F):
        rgba = patch_colors(lab)
        rgba[:, :3] = 0.55 * rgba[:, :3] + 0.45  # pale patch colours under the paths
    else:
        rgba = np.tile([0.8, 0.8, 0.82, 1.0], (len(F), 1))
    lines = [np.asarray(p) for p in pv.paths]
    colors = [tuple(0.6 * _PALETTE[int(k) % len(_PALETTE)]) for k in pv.path_patch]
    L = pv.axis_length
    for j in range(3):
        for o, fr in zip(pv.origins, pv.frames, strict=True):
            lines.append(np.stack([o, o + L * fr[:, j]]))
            colors.append(_AXIS_COLORS[j])
    return [render.mesh_png(Path(stem).with_suffix(".png"), V, F, face_colors=rgba,
                            lines=lines or None, line_colors=colors, title=pv.title,
                            view=pv.view)]


# ---------------------------------------------------------------------------------------------
# DeviationField
_NICE_MM = (0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 10.0, 20.0, 30.0, 50.0, 100.0, 200.0, 500.0)
_DEVIATION_CMAP = "RdBu_r"  # red: clay left (under-cut), white: on target, blue: over-cut


def _write_deviation(f: DeviationField, path: Path) -> list[Path]:
    np.savez(path, values=np.asarray(f.values, float), location=text_array(f.location),
             name=text_array(f.name), tolerance=np.float64(f.tolerance), **mesh_arrays(f.mesh))
    return [Path(path)]


def _read_deviation(path: Path) -> DeviationField:
    with np.load(path, allow_pickle=False) as d:
        return DeviationField(np.array(d["values"]), array_text(d["location"]),
                              mesh_from_arrays(d), array_text(d["name"]), float(d["tolerance"]))


def deviation_limit(d_mm: np.ndarray, tol_mm: float) -> float:
    """Half-range (mm) of the symmetric colour scale: the smallest of 0.5, 1, 2, 3, 4, 5, 10, ...
    mm covering 98 % of |deviation| (to a micron: a blank 3 mm off the target, measured
    3.0000024 mm, keeps the 3 mm scale) and at least twice the tolerance (beyond it the bar's
    arrows)."""
    a = np.abs(d_mm[np.isfinite(d_mm)])
    need = max(float(np.percentile(a, 98)) if a.size else 0.0, 2.0 * tol_mm, 0.5)
    return next((v for v in _NICE_MM if v >= need - 1e-3), float(np.ceil(need)))


def _deviation_pictures(f: DeviationField, stem: Path) -> list[Path]:
    """The carved surface coloured by the signed deviation (mm) over a symmetric range, with
    the legend; the PLY with the same vertex colours and the deviation as vertex quality."""
    import trimesh

    stem = Path(stem)
    if f.mesh is None or f.mesh.n_faces == 0:
        return []
    V, F = np.asarray(f.mesh.vertices, float), np.asarray(f.mesh.faces, np.int64)
    d = np.asarray(f.values, float).ravel() * 1000.0
    if len(d) != len(V):
        log.warning("DeviationField: %d values for %d vertices", len(d), len(V))
        return []
    tol = float(f.tolerance) * 1000.0
    L = deviation_limit(d, tol)
    ok = np.isfinite(d)
    ticks = sorted({-L, -L / 2, 0.0, L / 2, L} | ({-tol, tol} if 0 < tol < L / 2 else set()))
    bar = {"label": "signed deviation from the target (mm)", "ticks": ticks,
           "ticklabels": [f"{t:+g}".replace("-", "\u2212") if t else "0" for t in ticks],
           "extend": "both" if np.nanmax(np.abs(d)) > L else "neither",
           "ends": ("over-cut\n(cut into the target)", "under-cut\n(clay left)")}
    png, ply = stem.with_suffix(".png"), stem.with_suffix(".ply")
    out = []
    try:
        # the clay as it is beside the clay coloured by the deviation, one camera
        from .preview import carved_clay_png

        out.append(carved_clay_png(png, V, F, d, tol, L, _DEVIATION_CMAP, colorbar=bar))
    except Exception:  # a picture must never break writing the data
        log.warning("DeviationField: could not draw %s", png, exc_info=True)
    try:
        rgba, _ = render.values_to_rgba(d, _DEVIATION_CMAP, (-L, L))
        tm = trimesh.Trimesh(V, F, vertex_colors=np.clip(np.round(rgba * 255), 0, 255)
                             .astype(np.uint8), process=False, validate=False)
        tm.vertex_attributes["quality"] = np.where(ok, d, np.nan).astype(np.float32)
        ply.write_bytes(trimesh.exchange.ply.export_ply(tm, encoding="binary",
                                                        vertex_normal=False))
        out.append(ply)
    except Exception:  # a picture must never break writing the data
        log.warning("DeviationField: could not write %s", ply, exc_info=True)
    return out


# ---------------------------------------------------------------------------------------------
# examples (small, typical values for the round-trip test)
def _example_mesh() -> Mesh:
    V = np.array([[0, 0, 0], [0.02, 0, 0], [0.02, 0.02, 0.005], [0, 0.02, 0.002]], float)
    return Mesh(V, np.array([[0, 1, 2], [0, 2, 3]]), "target")


def _example_poses() -> ToolPoses:
    P = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.0, 0.01, 0]])
    return ToolPoses(P, np.tile(np.eye(3), (3, 1, 1)), [0, 0, 1], [2, 2, 2], _example_mesh(),
                     {"tool_width": 0.02, "realign_weight": np.array([0.0, 0.5, 1.0])})


def _example_tool() -> LoopTool:
    loop = np.array([[0.0, 0, 0], [0.01, 0, -0.01], [0.01, 0, 0.01]])
    return LoopTool(loop, np.array([[0.02, 0, 0], [0.1, 0, 0]]), loop[[1, 0, 2]],
                    "triangular", 0.02, 0.01, mesh=_example_mesh())


def _example_trajectory() -> Trajectory:
    q = np.linspace(0.0, 1.0, 21).reshape(3, 7)
    return Trajectory(q, [0, 2, 0], [-1, 4, -1], [0.0, 0.5, 1.25], [True, True, False],
                      {"patch": 2, "tool_xyz": np.arange(9.0).reshape(3, 3)})


def _example_cell() -> RobotCell:
    return RobotCell(_example_tool(), np.array([0.45, 0, 0.06]), np.array([0, 0, 1.0]), 0.2,
                     0.11, -0.05, np.zeros(7), np.zeros((2, 3)), np.array([0.05, 0.04]),
                     np.array([1, 7]), -np.full(7, 6.28), np.full(7, 6.28), np.full(7, 3.14))


def _example_programs() -> URScriptPrograms:
    return URScriptPrograms(["def part_00():\n  movej([0, 0, 0, 0, 0, 0])\nend\n",
                             "def part_01():\n  movej([0, 0.1, 0, 0, 0, 0])\nend\n"],
                            ["part_00", "part_01"],
                            {"accepted": 1, "refused": [3],
                             "patches": [{"patch": 3, "passed": False,
                                          "reasons": ["arm_workpiece: clearance 6.4 mm"]}]})


def _example_layout() -> PatchLayout:
    return PatchLayout(_example_mesh(), np.array([0, -1]), np.array([2, 0]),
                       [np.array([[0.0, 0, 0], [0.02, 0.02, 0.005]])], [[0]])


def _example_preview() -> StylePreview:
    return StylePreview(_example_mesh(), np.array([0, 1]), [np.array([[0.0, 0, 0],
                                                                       [0.01, 0, 0]])],
                        [0], np.zeros((1, 3)), np.eye(3)[None], 0.004, "style", (40.0, -60.0),
                        {"patches": 1, "paths": 1})


register_codec(ToolPoses, ".json", _write_poses, _read_poses)
register_picture(ToolPoses, _poses_picture)
register_codec(LoopTool, ".json", _write_tool, _read_tool)
register_picture(LoopTool, _tool_picture)
register_codec(Trajectory, ".json", _write_trajectory, _read_trajectory)
register_picture(Trajectory, _trajectory_picture)
register_codec(RobotCell, ".json", _write_cell, _read_cell)
register_picture(RobotCell, _cell_picture)
register_codec(URScriptPrograms, ".script", _write_programs, _read_programs)
register_codec(PatchLayout, ".json", _write_layout, _read_layout)
register_picture(PatchLayout, _layout_pictures)
register_codec(StylePreview, ".json", _write_preview, _read_preview)
register_picture(StylePreview, _preview_picture)
register_example(ToolPoses, _example_poses)
register_example(LoopTool, _example_tool)
register_example(Trajectory, _example_trajectory)
register_example(RobotCell, _example_cell)
register_example(URScriptPrograms, _example_programs)
register_example(PatchLayout, _example_layout)
register_example(StylePreview, _example_preview)
register_codec(DeviationField, ".npz", _write_deviation, _read_deviation)
register_picture(DeviationField, _deviation_pictures)
register_example(DeviationField, lambda: DeviationField(
    np.array([0.001, -0.002, 0.0, 0.0005]), "vertex", _example_mesh(), "signed deviation (m)",
    0.001))


# ---------------------------------------------------------------------------------------------
# Rhino interop (Hops)
Branches = list[list[tuple[str, Any]]]


def _poses_to_rhino(tp: ToolPoses, ctx: InteropContext) -> Branches:
    pid = np.asarray(tp.path_id).reshape(-1)
    out: Branches = []
    order = list(dict.fromkeys(pid.tolist()))
    for p in order:
        idx = np.flatnonzero(pid == p)
        out.append([rhino_plane(tp.positions[i], tp.frames[i][:, 1], tp.frames[i][:, 2],
                                ctx.unit) for i in idx])
    return out or [[]]


def _runs(labels: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of the runs of equal labels; neighbouring runs share their end sample."""
    if len(labels) == 0:
        return []
    cuts = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], cuts])
    stops = np.concatenate([cuts + 1, [len(labels)]])
    return [(int(a), int(min(b, len(labels)))) for a, b in zip(starts, stops, strict=True)]


def _trajectory_to_rhino(tr: Trajectory, ctx: InteropContext) -> Branches:
    xyz = _tool_xyz(tr)
    if xyz is None:
        if ctx.warn is not None:
            ctx.warn("trajectory without tool positions (attrs['tool_xyz']): no curve")
        return [[]]
    labels = np.asarray(tr.labels).reshape(-1)
    return [[rhino_polyline(xyz[a:b], False, ctx.unit) for a, b in _runs(labels) if b - a >= 2]]


def _programs_to_rhino(up: URScriptPrograms, ctx: InteropContext) -> Branches:
    return [[("System.String", str(t)) for t in up.programs]]


def _tool_to_rhino(t: LoopTool, ctx: InteropContext) -> Branches:
    if t.mesh is None:
        return [[]]
    return [[rhino_mesh(t.mesh.vertices, t.mesh.faces, ctx.unit)]]


def _preview_to_rhino(pv: StylePreview, ctx: InteropContext) -> Branches:
    return [[rhino_polyline(P, False, ctx.unit) for P in pv.paths if len(P) >= 2]]


def _layout_to_rhino(lay: PatchLayout, ctx: InteropContext) -> Branches:
    labels = np.asarray(lay.labels).reshape(-1)
    items = []
    for k in sorted(set(labels.tolist()) - {-1}):
        F = lay.mesh.faces[labels == k]
        used = np.unique(F)
        remap = np.full(lay.mesh.n_vertices, -1, np.int64)
        remap[used] = np.arange(len(used))
        items.append(rhino_mesh(lay.mesh.vertices[used], remap[F], ctx.unit))
    return [items]


register_interop("rhino", ToolPoses, "Plane", _poses_to_rhino,
                 description="tool frames as planes (X facing, Y aligning, Z the surface "
                             "normal), one branch per toolpath")
register_interop("rhino", Trajectory, "Curve", _trajectory_to_rhino,
                 description="the tool path, one polyline per segment (free, transition, cut)")
register_interop("rhino", URScriptPrograms, "Text", _programs_to_rhino,
                 description="the URScript programs, one text per program")
register_interop("rhino", LoopTool, "Mesh", _tool_to_rhino,
                 description="the loop tool's mesh in its tool frame")
register_interop("rhino", StylePreview, "Curve", _preview_to_rhino,
                 description="the toolpaths of every patch")
register_interop("rhino", PatchLayout, "Mesh", _layout_to_rhino,
                 description="one mesh per patch")
