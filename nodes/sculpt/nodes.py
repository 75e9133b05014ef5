"""Node wrappers of the sculpt domain, style side (RobotSculptor I): ``sculpt.decompose``,
``sculpt.toolpaths``, ``sculpt.tool_frames``. Kernels: :mod:`.decompose`, :mod:`.toolpaths`,
:mod:`.frames`. The robot side (tool, robot, plan, simulate, urscript, report) lives in
:mod:`.robot_nodes`.

Data flow: ``sculpt.decompose`` gives ``list[Patch]``, so ``sculpt.toolpaths`` and
``sculpt.tool_frames`` map over the patches (one ToolPoses per patch, ready for the planner).
All geometry is in the workpiece's object frame (the decomposition's ``target`` mesh): metres,
z up, the base on z = 0 when ``recenter`` is on.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Literal

import numpy as np

from fabflow.engine import Context, NodeError, Range, Report, node
from fabflow.nodes.types import Mesh, Patch, Polylines, ScalarField

from .decompose import PatchLayout
from .preview import StylePreview
from .types import ToolPoses

__all__ = ["decompose", "toolpaths", "tool_frames", "DecomposeOutput", "ToolpathsOutput",
           "PatchLayout", "StylePreview", "preview", "PATH_ID_STRIDE"]

#: path ids are ``patch index * PATH_ID_STRIDE + k`` (unique over all patches of a model)
PATH_ID_STRIDE = 1000


@dataclasses.dataclass
class DecomposeOutput:
    patches: list[Patch]  # one per stroke group (+ leftover parts), overlap rings included
    target: Mesh  # the input mesh after unit_scale / recenter: the object frame of everything
    layout: PatchLayout  # labels per face + snapped strokes (PNG: patches in colours, strokes)
    strokes: Polylines  # the snapped strokes on the target


@node("sculpt.decompose", version=1)
def decompose(mesh: Mesh, strokes: Polylines | list = None, *,
              rings: Annotated[int, Range(0, 200)] = 15,
              unit_scale: Annotated[float, Range(1e-6, 1e6)] = 1.0,
              recenter: bool = False,
              max_tilt: Annotated[float, Range(0.0, 180.0)] = 180.0,
              touch: Annotated[float, Range(0.0, None)] = 0.0,
              snap_tolerance: Annotated[float, Range(0.0, None)] = 0.0,
              snap: Literal["closest", "radial"] = "closest",
              stroke_units: Literal["mesh", "target"] = "mesh",
              t_factor: Annotated[float, Range(0.01, 100.0)] = 1.0,
              ctx: Context = None) -> DecomposeOutput:
    """Patches of a sculpting target from the designer's strokes.

    mesh: the target surface (any units; see unit_scale)
    strokes: polylines drawn on the surface (Polylines, or a list of [[x, y, z], ...] point
        lists), see stroke_units; none: the whole carved surface is one patch
    rings: overlap, in triangle rings (faces sharing a vertex) each patch grows across its
        borders (the thesis used 15)
    unit_scale: factor from the mesh's units to metres (0.001 for a mesh in mm)
    recenter: move the scaled mesh so its bounding box is centred on x = y = 0 with its lowest
        point on z = 0 (the workpiece on the turntable)
    max_tilt: faces whose outward normal leans more than this from +z (degrees) are not carved
        and belong to no patch (e.g. 150 leaves out the base standing on the turntable)
    touch: strokes closer than this (metres, after scaling) form one group; 0 = 1.5 mean edge
        lengths
    snap_tolerance: largest distance (metres, after scaling) of a stroke point from the
        surface; 0 = 2% of the bounding diagonal
    snap: closest (closest surface point, within snap_tolerance) or radial (along the ray from
        the bounding-box centre through each stroke point to the surface: strokes drawn for a
        similar shape, e.g. the demo bust's, land on a scanned one)
    stroke_units: mesh (strokes in the input mesh's units and frame, e.g. drawn on it in CAD:
        scaled and moved with it) or target (metres, in the target's frame after unit_scale and
        recenter, e.g. strokes written for the demo shapes)
    t_factor: heat-method time factor of the geodesic distances (field.geodesic)
    """
    from . import decompose as dk

    ctx = ctx or Context()
    if mesh is None or mesh.n_faces == 0:
        raise NodeError("sculpt.decompose: no mesh (or a mesh without faces) connected")
    V = np.asarray(mesh.vertices, float) * unit_scale
    F = np.asarray(mesh.faces, np.int64)
    if not np.isfinite(V).all():
        raise NodeError("sculpt.decompose: the mesh has non-finite coordinates (mesh.load with "
                        "repair: true drops them)")
    shift = np.zeros(3)
    if recenter:
        lo, hi = V.min(0), V.max(0)
        shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
        V = V + shift
    target = Mesh(V, F, name=mesh.name or "target")
    try:
        lines = dk.parse_strokes(strokes)
    except dk.StrokeError as e:
        raise NodeError(f"sculpt.decompose: {e}") from None
    if stroke_units == "mesh":
        lines = [s * unit_scale + shift for s in lines]
    try:
        res = dk.decompose(V, F, lines, rings=rings, max_tilt=np.radians(max_tilt),
                           touch=touch or None, snap_tolerance=snap_tolerance or None,
                           t_factor=t_factor, snap=snap, progress=ctx.progress)
    except dk.StrokeError as e:
        raise NodeError(f"sculpt.decompose: {e}") from None
    for nt in res.notes:
        ctx.warn(f"sculpt.decompose: {nt}")
    snapped = res.strokes.points if res.strokes is not None else []
    ctx.log.info("sculpt.decompose: %d strokes, %d groups, %d patches", len(lines),
                 len([g for g in res.groups if g]), len(res.patches))
    layout = PatchLayout(target, res.labels, res.cover, list(snapped), res.groups)
    spl = Polylines(lines=list(snapped), closed=[False] * len(snapped),
                    faces=None if res.strokes is None else list(res.strokes.faces),
                    values=[float(i) for i in range(len(snapped))], mesh=target,
                    name="strokes")
    return DecomposeOutput(res.patches, target, layout, spl)


@dataclasses.dataclass
class ToolpathsOutput:
    paths: Polylines  # toolpaths in cutting order; values = path ids; faces/bary on the patch
    field: ScalarField  # the quad's Laplace field on the patch (PNG)
    report: Report  # counts, levels, spacing, overlap, lengths, cutting points


def _per_patch(value, index: int, what: str):
    """A param given for all patches, or as a mapping {patch index: value}."""
    if isinstance(value, dict):
        for k, v in value.items():
            try:
                if int(k) == index:
                    return v
            except (TypeError, ValueError):
                raise NodeError(f"sculpt.toolpaths: {what} keys must be patch indices, got "
                                f"{k!r}") from None
        return None
    return value


@node("sculpt.toolpaths", version=1)
def toolpaths(patch: Patch, *,
              count: Annotated[int, Range(0, 500)] = 0,
              tool_width: Annotated[float, Range(0.001, 0.2)] = 0.02,
              overlap: Annotated[float, Range(0.3, 0.95)] = 0.3,
              distribution: Annotated[float, Range(0.2, 5.0)] = 1.0,
              axis: Literal["long", "short", "alternate", "given"] = "long",
              path_direction: list | dict = None,
              corners: list | dict = None,
              direction: Literal["alternating", "constant"] = "alternating",
              step: Annotated[float, Range(1e-4, 0.05)] = 0.002,
              min_length: Annotated[float, Range(-1.0, 10.0)] = -1.0,
              ctx: Context = None) -> ToolpathsOutput:
    """Toolpaths of one patch: isolines of a Laplace field on the patch seen as a quad.

    patch: one patch (a list of patches maps the node)
    count: number of paths (levels evenly spaced in the field); 0 = from tool_width and overlap
    tool_width: loop tool width, metres; with count = 0 the paths are spaced by
        tool_width * (1 - overlap) (Hausdorff distance between neighbours)
    overlap: least overlap of neighbouring paths as a fraction of the tool width (>= 0.3: the
        planner needs the room)
    distribution: exponent gamma of the values along the two side segments (1: even; > 1 packs
        the paths towards the 1-side, < 1 towards the 0-side)
    axis: direction of the paths for automatic cutting points: long (along the patch's long
        axis: long paths), short, alternate (long on even, short on odd patches: crossing
        directions between neighbours), given (path_direction)
    path_direction: [x, y, z] wanted path direction (axis: given), or {patch index: [x, y, z]}
    corners: four [x, y, z] cutting points on the boundary (s0 from the first to the second
        gets 0, the opposite segment 1), or {patch index: four points}; default: automatic at
        quarter lengths of the boundary loop
    direction: alternating (zig-zag, every other path reversed) or constant cut direction
    step: resampling step along the paths, metres
    min_length: paths shorter than this are dropped (metres); -1 = tool_width
    """
    from . import toolpaths as tk

    ctx = ctx or Context()
    if patch is None:
        raise NodeError("sculpt.toolpaths: no patch connected")
    V, F = patch.mesh.vertices, patch.mesh.faces
    idx = int(patch.index)
    cr = _per_patch(corners, idx, "corners")
    pdir = _per_patch(path_direction, idx, "path_direction")
    dvec = None
    ax = axis
    if ax == "alternate":
        ax = "long" if idx % 2 == 0 else "short"
    if ax == "given":
        if pdir is None:
            raise NodeError("sculpt.toolpaths: axis 'given' needs path_direction ([x, y, z] or "
                            "{patch index: [x, y, z]})")
        try:
            dvec = np.asarray(pdir, float).reshape(3)
        except (TypeError, ValueError):
            raise NodeError(f"sculpt.toolpaths: path_direction must be [x, y, z], got "
                            f"{pdir!r}") from None
    elif ax == "short":
        dvec = tk.patch_axes(np.asarray(V), np.asarray(F))[1]
    try:
        res = tk.plan_toolpaths(V, F, corners=cr, direction=dvec, distribution=distribution,
                                count=count, tool_width=tool_width, overlap=overlap,
                                alternate=direction == "alternating", step=step,
                                min_length=None if min_length < 0 else min_length)
    except tk.TinyPatch as e:
        ctx.warn(f"sculpt.toolpaths (patch {idx}): {e}; no toolpaths")
        empty = Polylines(lines=[], closed=[], faces=[], bary=[], values=[], mesh=patch.mesh,
                          name=f"toolpaths patch {idx}")
        return ToolpathsOutput(empty, ScalarField(np.zeros(len(V)), "vertex", patch.mesh,
                                                  f"laplace field patch {idx}"),
                               Report(f"toolpaths patch {idx}", {"patch": idx, "paths": 0},
                                      {}))
    except tk.ToolpathError as e:
        raise NodeError(f"sculpt.toolpaths (patch {idx}): {e}") from None
    for w in res.warnings:
        ctx.warn(f"sculpt.toolpaths (patch {idx}): {w}")
    if not res.lines:
        ctx.warn(f"sculpt.toolpaths (patch {idx}): no toolpath (patch narrower than the "
                 f"spacing, or every path shorter than min_length)")
    if len(res.lines) >= PATH_ID_STRIDE:
        raise NodeError(f"sculpt.toolpaths (patch {idx}): {len(res.lines)} paths; at most "
                        f"{PATH_ID_STRIDE - 1} per patch (raise tool_width or lower overlap)")
    ids = [idx * PATH_ID_STRIDE + k for k in range(len(res.lines))]
    paths = Polylines(lines=res.lines, closed=res.closed, faces=res.faces, bary=res.bary,
                      values=[float(i) for i in ids], mesh=patch.mesh,
                      name=f"toolpaths patch {idx}")
    lengths = [float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) for p in res.lines]
    figs = {"patch": idx, "paths": len(res.lines), "levels": len(set(res.levels)),
            "path_ids": ids, "isovalues": [round(v, 5) for v in res.levels],
            "spacing_target": res.spacing, "max_neighbour_gap": res.max_gap,
            "min_overlap_fraction": 1.0 - res.max_gap / tool_width if len(res.lines) > 1
            else None,
            "total_length": float(sum(lengths)),
            "mean_length": float(np.mean(lengths)) if lengths else 0.0,
            "samples": int(sum(len(p) for p in res.lines)),
            "cutting_points": V[res.quad.loop[res.quad.corners]].tolist()}
    checks = {}
    if count == 0 and len(res.lines) > 1:
        checks["overlap"] = {"passed": bool(res.max_gap <= res.spacing * (1 + 1e-6) + 1e-9),
                             "required": overlap,
                             "achieved": figs["min_overlap_fraction"]}
    field = ScalarField(res.field, "vertex", patch.mesh, f"laplace field patch {idx}")
    return ToolpathsOutput(paths, field, Report(f"toolpaths patch {idx}", figs, checks))


@node("sculpt.tool_frames", version=1)
def tool_frames(patch: Patch, paths: Polylines, target: Mesh = None, *,
                r_near: Annotated[float, Range(1e-4, 0.2)] = 0.01,
                curvature_threshold: Annotated[float, Range(0.0, None)] = 100.0,
                realign: bool = True,
                tool_width: Annotated[float, Range(0.001, 0.2)] = 0.02,
                ctx: Context = None) -> ToolPoses:
    """Loop-tool frames along the toolpaths of one patch (ToolPoses convention: columns
    [inclining = outward normal, facing = path tangent in the tangent plane, aligning =
    inclining x facing]).

    patch: the patch the paths lie on (faces/bary of the paths index its mesh)
    paths: its toolpaths (sculpt.toolpaths.paths; values = path ids)
    target: the whole target surface (sculpt.decompose.target): its vertex normals are used and
        it becomes the ToolPoses' target; default the patch mesh
    r_near: radius over which the surface's shape operator (principal curvatures and
        directions) is averaged, metres
    curvature_threshold: strongest averaged principal curvature (1/m) above which the facing
        turns perpendicular to its direction (fully at twice the threshold)
    realign: off: no curvature re-alignment
    tool_width: loop width, metres (recorded in attrs for the planner and the pictures)
    """
    from fabflow.nodes.field import operators as op
    from fabflow.nodes.field.curvature import principal_curvatures

    from . import frames as fk

    ctx = ctx or Context()
    if patch is None or paths is None:
        raise NodeError("sculpt.tool_frames: connect a patch and its toolpaths")
    Vs, Fs = np.asarray(patch.mesh.vertices), np.asarray(patch.mesh.faces)
    n_lines = len(paths.lines)
    if paths.faces is None or paths.bary is None:
        raise NodeError("sculpt.tool_frames: the paths carry no faces/barycentric coordinates "
                        "(connect sculpt.toolpaths.paths of the same patch)")
    for k, f in enumerate(paths.faces):
        f = np.asarray(f)
        if f.size and (f.min() < 0 or f.max() >= len(Fs)):
            raise NodeError(f"sculpt.tool_frames: path {k} refers to faces outside the patch "
                            f"mesh (patch {patch.index}); paths and patches must pair up")
    if target is not None:
        pv = np.asarray(patch.parent_vertices)
        if pv.size and pv.max() >= target.n_vertices:
            raise NodeError("sculpt.tool_frames: the patch does not belong to the target "
                            "mesh (parent vertex ids out of range)")
        N = op.vertex_normals(target.vertices, target.faces)[pv]
    else:
        N = op.vertex_normals(Vs, Fs)
    curv = None
    if realign and n_lines:
        # on the whole target when given (cached on it: every patch of a model shares it),
        # so that samples at a patch border see the surface on both sides
        src = target if target is not None else patch.mesh
        curv = src.__dict__.get("_sculpt_curvature")
        if curv is None:
            r = principal_curvatures(src.vertices, src.faces)
            curv = (np.nan_to_num(r.k1), np.nan_to_num(r.k2), r.d1, r.d2,
                    np.asarray(src.vertices))
            object.__setattr__(src, "_sculpt_curvature", curv)
    try:
        fs = fk.path_frames(Vs, Fs, paths.lines, paths.faces, paths.bary, paths.closed,
                            vertex_normals=N, curvature=curv, r_near=r_near,
                            threshold=curvature_threshold)
    except ValueError as e:
        raise NodeError(f"sculpt.tool_frames (patch {patch.index}): {e}") from None
    ids = np.asarray(paths.values if paths.values is not None else range(n_lines), float)
    path_id = ids.astype(np.int64)[fs.path_index] if len(fs.positions) else np.zeros(0, int)
    n_re = int((fs.weight > 0).sum())
    ctx.log.info("sculpt.tool_frames: patch %d, %d samples, %d re-aligned", patch.index,
                 len(fs.positions), n_re)
    attrs = {"tool_width": tool_width, "arrow_length": 0.5 * tool_width,
             "curvature_threshold": curvature_threshold, "r_near": r_near,
             "realign_weight": fs.weight, "curvature": fs.kbar, "n_realigned": n_re,
             "patch": int(patch.index)}
    return ToolPoses(fs.positions, fs.frames, path_id,
                     np.full(len(fs.positions), int(patch.index)),
                     target if target is not None else patch.mesh, attrs)


@node("sculpt.preview", version=1)
def preview(poses: list[ToolPoses], layout: PatchLayout = None, *,
            every: Annotated[int, Range(1, 1000)] = 25,
            axis_length: Annotated[float, Range(1e-4, 0.1)] = 0.006,
            title: str = "",
            elevation: Annotated[float, Range(-90.0, 90.0)] = 50.0,
            azimuth: Annotated[float, Range(-360.0, 360.0)] = -70.0,
            ctx: Context = None) -> StylePreview:
    """One picture of a style: patches in colours (from the layout), all toolpaths coloured by
    patch, tool frames as small axes every few samples (inclining red, facing green, aligning
    blue); the JSON lists patch, path and sample counts.

    poses: the ToolPoses of all patches (sculpt.tool_frames mapped over the patches)
    layout: sculpt.decompose.layout (target mesh and patch colours); default: the poses' target
    every: draw the frame of every n-th sample
    axis_length: drawn length of the frame axes, metres
    elevation, azimuth: view direction of the picture, degrees
    """
    from .preview import make_preview

    poses = [p for p in (poses or []) if p is not None]
    if not poses:
        raise NodeError("sculpt.preview: no tool poses connected")
    if layout is not None:
        mesh, labels = layout.mesh, layout.labels
    else:
        mesh, labels = poses[0].target, None
        if mesh is None:
            raise NodeError("sculpt.preview: connect the layout (the poses have no target)")
    return make_preview(poses, mesh, labels, every=every, axis_length=axis_length, title=title,
                        view=(elevation, azimuth))
