"""Node wrappers of the sculpt domain (entry point ``sculpt = "fabflow.nodes.sculpt.nodes"``).

Style side (RobotSculptor I): ``sculpt.decompose``, ``sculpt.toolpaths``,
``sculpt.tool_frames``, ``sculpt.preview`` (kernels :mod:`.decompose`, :mod:`.toolpaths`,
:mod:`.frames`, :mod:`.preview`). Robot side (RobotSculptor II): ``sculpt.tool``,
``sculpt.robot``, ``sculpt.plan``, ``sculpt.simulate``, ``sculpt.urscript``, ``sculpt.report``,
``sculpt.plan_sequence`` (kernels :mod:`.tool`, :mod:`.robot`, :mod:`.plan`, :mod:`.simulate`,
:mod:`.urscript`, :mod:`.collision`). Stock and evidence: ``sculpt.stock``,
``sculpt.initial_check``, ``sculpt.select``, ``sculpt.join``, ``sculpt.patch_deviation``
(:mod:`.stock`, :mod:`.collision`, :mod:`.simulate`): the clay blank, the IK-initialised
trajectory of a patch (the toolpaths as drawn, before optimisation) checked with the planner's
own check beside the planned one (the evidence that the planner resolved a collision).

Data flow: ``sculpt.decompose`` gives ``list[Patch]``, so ``sculpt.toolpaths`` and
``sculpt.tool_frames`` map over the patches (one ToolPoses per patch, ready for the planner).
All geometry is in the workpiece's object frame (the decomposition's ``target`` mesh): metres,
z up, the base on z = 0 when ``recenter`` is on. Heavy kernels (the planner, pinocchio, the
voxel carver) are imported inside the nodes that use them, so that loading the node catalogue
stays fast.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Literal

import numpy as np

from fabflow.engine import Context, NodeError, Range, Report, node
from fabflow.engine.assets import register_asset
from fabflow.nodes.nodekit import kernel_errors
from fabflow.nodes.types import Mesh, Patch, Polylines, ScalarField

from .collision import clearance_summary, trajectory_clearances
from .decompose import PatchLayout
from .preview import StylePreview
from .robot import cell_model
from .stock import stock_mesh
from .types import DeviationField, LoopTool, RobotCell, ToolPoses, Trajectory, URScriptPrograms

__all__ = ["decompose", "toolpaths", "tool_frames", "DecomposeOutput", "ToolpathsOutput",
           "PatchLayout", "StylePreview", "preview", "PATH_ID_STRIDE", "tool", "robot", "plan",
           "simulate", "urscript", "report", "plan_sequence", "stock", "initial_check",
           "select", "join", "patch_deviation", "densify", "DensifyOutput"]

#: path ids are ``patch index * PATH_ID_STRIDE + k`` (unique over all patches of a model)
PATH_ID_STRIDE = 1000


@dataclasses.dataclass
class DecomposeOutput:
    patches: list[Patch]  # one per stroke group (+ leftover parts), overlap rings included
    target: Mesh  # the input mesh after unit_scale / recenter: the object frame of everything
    layout: PatchLayout  # labels per face + snapped strokes (PNG: patches in colours, strokes)
    strokes: Polylines  # the snapped strokes on the target


#: the styles a stroke can carry: the direction of its patch's toolpaths (sculpt.toolpaths axis)
STROKE_STYLES = ("long", "short")


@node("sculpt.decompose", version=2)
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
              styles: list = None,
              ctx: Context | None = None) -> DecomposeOutput:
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
    styles: one per stroke, the style the designer chose for it (the editor's per-stroke
        selector): long | short (the direction of its patch's toolpaths along the patch's long or
        short axis; sculpt.toolpaths follows it with axis: stroke) or null (no choice). Kept on
        each patch as attrs["style"]; a patch whose strokes disagree takes its first stroke's
        style, with a warning.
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
        with kernel_errors():
            res = dk.decompose(V, F, lines, rings=rings, max_tilt=np.radians(max_tilt),
                               touch=touch or None, snap_tolerance=snap_tolerance or None,
                               t_factor=t_factor, snap=snap, progress=ctx.progress)
    except dk.StrokeError as e:
        raise NodeError(f"sculpt.decompose: {e}") from None
    for nt in res.notes:
        ctx.warn(f"sculpt.decompose: {nt}")
    patches = _styled_patches(res.patches, styles, len(lines), ctx)
    snapped = res.strokes.points if res.strokes is not None else []
    ctx.log.info("sculpt.decompose: %d strokes, %d groups, %d patches", len(lines),
                 len([g for g in res.groups if g]), len(res.patches))
    layout = PatchLayout(target, res.labels, res.cover, list(snapped), res.groups)
    spl = Polylines(lines=list(snapped), closed=[False] * len(snapped),
                    faces=None if res.strokes is None else list(res.strokes.faces),
                    values=[float(i) for i in range(len(snapped))], mesh=target,
                    name="strokes")
    return DecomposeOutput(patches, target, layout, spl)


def _styled_patches(patches: list[Patch], styles: list | None, n_strokes: int,
                    ctx: Context) -> list[Patch]:
    """Each patch with attrs["style"]: the style of the strokes that made it (None if none)."""
    if styles is None:
        return list(patches)
    if not isinstance(styles, (list, tuple)) or len(styles) != n_strokes:
        raise NodeError(f"sculpt.decompose: styles must be a list with one entry per stroke "
                        f"({n_strokes}), got {styles!r}")
    for k, st in enumerate(styles):
        if st is not None and st not in STROKE_STYLES:
            raise NodeError(f"sculpt.decompose: styles[{k}] is {st!r}; a stroke's style is one "
                            f"of {', '.join(STROKE_STYLES)} or null")
    out = []
    for p in patches:
        own = [styles[k] for k in p.attrs.get("strokes", []) if styles[k] is not None]
        if len(set(own)) > 1:
            ctx.warn(f"sculpt.decompose: patch {p.index}'s strokes carry the styles "
                     f"{', '.join(own)}; its toolpaths follow the first ({own[0]})")
        out.append(dataclasses.replace(p, attrs={**p.attrs, "style": own[0] if own else None}))
    return out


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
              axis: Literal["long", "short", "alternate", "given", "stroke"] = "long",
              path_direction: list | dict = None,
              corners: list | dict = None,
              direction: Literal["alternating", "constant"] = "alternating",
              step: Annotated[float, Range(1e-4, 0.05)] = 0.002,
              min_length: Annotated[float, Range(-1.0, 10.0)] = -1.0,
              ctx: Context | None = None) -> ToolpathsOutput:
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
        directions between neighbours), given (path_direction), stroke (the style of the
        strokes that made the patch, sculpt.decompose's styles; long where they carry none)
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
    if ax == "stroke":
        ax = patch.attrs.get("style") or "long"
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
        with kernel_errors():
            dvec = tk.patch_axes(np.asarray(V), np.asarray(F))[1]
    try:
        with kernel_errors():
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
    figs, checks = tk.toolpath_summary(res, V, ids, tool_width=tool_width, overlap=overlap,
                                       count=count)
    figs = {"patch": idx, "paths": len(res.lines), "levels": len(set(res.levels)), **figs}
    field = ScalarField(res.field, "vertex", patch.mesh, f"laplace field patch {idx}")
    return ToolpathsOutput(paths, field, Report(f"toolpaths patch {idx}", figs, checks))


@node("sculpt.tool_frames", version=2)
def tool_frames(patch: Patch, paths: Polylines, target: Mesh = None, tool: LoopTool = None, *,
                r_near: Annotated[float, Range(1e-4, 0.2)] = 0.01,
                curvature_threshold: Annotated[float, Range(0.0, None)] = 100.0,
                realign: bool = True,
                tool_width: Annotated[float, Range(0.001, 0.2)] = 0.02,
                blade: Literal["bottom", "side", "auto"] = "bottom",
                side_angle: Annotated[float, Range(5.0, 90.0)] = 60.0,
                blades: list = None,
                ctx: Context | None = None) -> ToolPoses:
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
    tool: the loop tool (sculpt.tool): its cutting profile gives the side blade's contact point
        for `blade: auto` (default a semicircle of `tool_width`)
    blade: which part of the loop cuts this patch: bottom (the profile's deepest point, the
        handle along the surface normal), side (the tool turned by `side_angle` about the
        facing axis, the profile's side on the surface, the handle leaning over), auto (per
        patch: the side blade where it keeps the tool's axis clear of the model at clearly more
        poses than the bottom blade, e.g. the inside of a ring). The surface poses stay as
        they are; the choice goes into attrs (blade, blade_angle in degrees, blade_choice) and
        the planner turns the tool accordingly.
    side_angle: degrees
    blades: the blade per patch, by the patch's index (e.g. [bottom, bottom, side] for patches
        0, 1, 2): bottom | side | auto each, in place of `blade` for the patches it covers
        (patches beyond its end take `blade`)
    """
    from fabflow.nodes.field.curvature import principal_curvatures
    from fabflow.nodes.geometry import operators as op

    from . import frames as fk

    ctx = ctx or Context()
    if patch is None or paths is None:
        raise NodeError("sculpt.tool_frames: connect a patch and its toolpaths")
    if blades is not None:
        bad = [b for b in blades if b not in ("bottom", "side", "auto")]
        if bad or not isinstance(blades, (list, tuple)):
            raise NodeError(f"sculpt.tool_frames: blades={blades!r}: give a list of bottom | "
                            f"side | auto, one per patch index")
        if 0 <= int(patch.index) < len(blades):
            blade = blades[int(patch.index)]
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
        with kernel_errors():
            N = op.vertex_normals(target.vertices, target.faces)[pv]
    else:
        with kernel_errors():
            N = op.vertex_normals(Vs, Fs)
    curv = None
    if realign and n_lines:
        # on the whole target when given (cached on it: every patch of a model shares it),
        # so that samples at a patch border see the surface on both sides
        src = target if target is not None else patch.mesh
        curv = src.__dict__.get("_sculpt_curvature")
        if curv is None:
            with kernel_errors():
                r = principal_curvatures(src.vertices, src.faces)
            curv = (np.nan_to_num(r.k1), np.nan_to_num(r.k2), r.d1, r.d2,
                    np.asarray(src.vertices))
            object.__setattr__(src, "_sculpt_curvature", curv)
    try:
        with kernel_errors():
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
    blade_attrs = _blade_choice(fs.positions, fs.frames, tool, tool_width, blade, side_angle,
                                target if target is not None else patch.mesh)
    ctx.log.info("sculpt.tool_frames: patch %d: %s blade (%.0f deg)", patch.index,
                 blade_attrs["blade"], blade_attrs["blade_angle"])
    attrs = {**blade_attrs, "tool_width": tool_width, "arrow_length": 0.5 * tool_width,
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
            ctx: Context | None = None) -> StylePreview:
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
    with kernel_errors():
        return make_preview(poses, mesh, labels, every=every, axis_length=axis_length, title=title,
                            view=(elevation, azimuth))

# ---------------------------------------------------------------------------------------------
# robot side: tool, robot cell, planner, simulation, URScript, report
LINK_NAMES = ("base", "shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3", "tool")


@node("sculpt.tool", version=1)
def tool(*, profile: Literal["rectangular", "triangular", "semicircular"] = "semicircular",
         width: Annotated[float, Range(0.002, 0.2)] = 0.02,
         depth: Annotated[float, Range(0.001, 0.1)] = 0.01,
         wire_diameter: Annotated[float, Range(0.0002, 0.005)] = 0.001,
         handle_size: Annotated[float, Range(0.002, 0.05)] = 0.010,
         handle_length: Annotated[float, Range(0.02, 0.5)] = 0.12,
         mount_angle: Annotated[float, Range(-180.0, 180.0)] = 0.0,
         ctx: Context | None = None) -> LoopTool:
    """The wire loop tool: planar loop (profile, width, depth; 1 mm steel wire) on a square
    handle, as sample points (loop polygon, cutting profile, handle) and a picture mesh.

    mount_angle: rotation of the tool about the flange axis, degrees
    """
    from .tool import make_loop_tool

    with kernel_errors():
        return make_loop_tool(profile, width, depth, wire_diameter, handle_size, handle_length,
                              mount_angle=np.deg2rad(mount_angle))


@node("sculpt.robot", version=1)
def robot(tool: LoopTool = None, *, turntable_center: list = None,
          turntable_axis: list = None,
          turntable_radius: Annotated[float, Range(0.02, 1.0)] = 0.2,
          turntable_height: Annotated[float, Range(0.0, 1.0)] = 0.11,
          table_z: float = -0.05, ctx: Context | None = None) -> RobotCell:
    """UR5 (example-robot-data URDF via pinocchio) with the loop tool on its flange and a
    turntable as 7th joint carrying the workpiece.

    turntable_center: top centre of the turntable in the robot base frame, metres
        (default [0.45, 0, 0.06]); the workpiece's object frame sits there
    turntable_axis: rotation axis (default [0, 0, 1])
    table_z: height of the table surface in the base frame
    """
    from .robot import make_cell
    from .tool import make_loop_tool

    c = [0.45, 0.0, 0.06] if turntable_center is None else turntable_center
    a = [0.0, 0.0, 1.0] if turntable_axis is None else turntable_axis
    if len(c) != 3 or len(a) != 3 or np.linalg.norm(a) < 1e-9:
        raise NodeError("sculpt.robot: turntable_center and turntable_axis need 3 numbers, "
                        "the axis non-zero")
    try:
        with kernel_errors():
            return make_cell(tool or make_loop_tool(), turntable_center=c, turntable_axis=a,
                             turntable_radius=turntable_radius, turntable_height=turntable_height,
                             table_z=table_z)
    except FileNotFoundError as e:
        raise NodeError(f"sculpt.robot: {e}") from None


@dataclasses.dataclass
class PlanOutput:
    trajectory: Trajectory
    report: Report


def _blade_choice(positions, frames, tool, tool_width, blade, side_angle, surface) -> dict:
    """attrs of the blade of one patch (see sculpt.tool_frames)."""
    import trimesh

    from . import frames as fk
    from .tool import profile_curve

    prof = tool.centerline if tool is not None else \
        profile_curve("semicircular", tool_width, 0.5 * tool_width)
    # the handle's first collision sphere (above the loop and its legs)
    start = float(tool.handle[0, 0]) if tool is not None and len(tool.handle) else \
        2.25 * tool_width
    if blade == "bottom" or len(positions) == 0:
        return {"blade": "bottom", "blade_angle": 0.0}
    if blade == "side":
        return {"blade": "side", "blade_angle": float(side_angle)}
    pts = np.asarray(surface.vertices, float)
    if surface.n_faces:
        pts = np.vstack([trimesh.sample.sample_surface(surface.trimesh, 20000, seed=0)[0], pts])
    with kernel_errors():
        ch = fk.choose_blade(positions, frames, prof, np.deg2rad(side_angle), pts,
                             clearance=0.01, start=start,
                             floor_z=float(np.min(surface.vertices[:, 2])) - 1e-3)
    return {"blade": ch["blade"], "blade_angle": float(np.rad2deg(ch["angle"])),
            "blade_choice": {"clear_fraction": ch["clear_fraction"], "up": ch["up"]}}


def _plan_report(res, title="plan") -> Report:
    r = res.report
    fc = res.final_check
    figs = {k: r[k] for k in ("samples", "cut_samples", "iterations", "evaluations",
                              "time_total", "time_distance", "time_kinematics", "time_solve",
                              "time_assemble", "distance_queries", "initial_collisions")}
    figs.update({"min_self_clearance": float(fc["self"].min()),
                 "min_obstacle_clearance": float(fc["spheres_obstacles"].min()),
                 "min_arm_workpiece_clearance": float(fc["arm_workpiece"].min()),
                 "min_joint_limit_margin": float(fc["joint_margin"].min()),
                 "max_cut_position_error": float(np.nanmax(
                     np.where(res.problem.labels == 2, fc["pos_err"], np.nan)))
                 if (res.problem.labels == 2).any() else 0.0})
    figs["blade"] = r.get("blade", "bottom")
    figs["blade_angle_deg"] = r.get("blade_angle_deg", 0.0)
    # free transitions the optimiser left unsafe and the planner planned again with the
    # export's checks (retract, clearance pose, RRT-Connect): tried / found
    tr = r.get("transitions", [])
    figs["transitions_replanned"] = [int(sum(t["found"] for t in tr)), len(tr)]
    # scallop height / RMS of the loop's profile at the patch's measured path spacing: the
    # physical floor of the carved deviation (sculpt.plan_sequence)
    figs.update({k: float(v) for k, v in r.get("scallop", {}).items()})
    if "fallbacks" in r:
        figs["fallbacks"] = [f"{e['fallback']}: paths {e['paths']} -> recovered "
                             f"{e['recovered']}, failed {e['failed']} ({e['seconds']:.1f} s)"
                             for e in r["fallbacks"]]
        figs["recovered_paths"] = sorted({p for e in r["fallbacks"][1:] for p in e["recovered"]})
        # the planner's whole time on this patch: the first plan and every fallback attempt,
        # also those whose plan was not kept (time_total counts the kept plans only), s
        figs["time_with_fallbacks"] = float(sum(e["seconds"] for e in r["fallbacks"]))
        if "fallback_budget" in r:
            # attempts allowed after the first plan, and used
            figs["fallback_budget"] = int(r["fallback_budget"])
            figs["fallback_attempts"] = len(r["fallbacks"]) - 1
        if "fallback_time" in r:
            # wall-time budget of the fallbacks (0: none) and their wall time, s
            figs["fallback_time"] = float(r["fallback_time"])
            figs["fallback_seconds"] = float(r.get("fallback_seconds", 0.0))
    checks = {
        "all_samples_safe": {"passed": bool(res.trajectory.safe.all()),
                             "unsafe": r["unsafe_samples"][:50]},
        "no_unreachable_paths": {"passed": not r.get("unreachable"),
                                 "paths": {str(k): v for k, v in r.get("unreachable",
                                                                        {}).items()}},
        "no_excluded_paths": {"passed": not r.get("excluded"),
                              "paths": {str(k): v for k, v in r.get("excluded", {}).items()}},
    }
    if "refused" in r:
        checks["no_refused_paths"] = {"passed": not r["refused"],
                                      "paths": {str(k): v for k, v in r["refused"].items()}}
    return Report(title, figs, checks)


@node("sculpt.plan", version=5)
def plan(robot: RobotCell, poses: ToolPoses, target: Mesh = None, workpiece: Mesh = None,
         obstacles: Mesh = None, *,
         margin: Annotated[float, Range(0.0, 0.1)] = 0.01,
         tau: Annotated[float, Range(1e-4, 0.05)] = 0.004,
         turntable: Literal["fixed", "search"] = "search",
         turntable_angle: Annotated[float, Range(-360.0, 360.0)] = 0.0,
         iters_stage1: Annotated[int, Range(1, 500)] = 25,
         iters_stage2: Annotated[int, Range(0, 500)] = 10,
         fade_rounds: Annotated[int, Range(1, 20)] = 3,
         n_free: Annotated[int, Range(2, 200)] = 8,
         lift: Annotated[float, Range(0.0, 0.3)] = 0.03,
         ctx: Context | None = None) -> PlanOutput:
    """Joint-space trajectory optimisation of one patch (all its toolpaths together).

    poses: tool poses in the workpiece's object frame; target: the target surface (default
    poses.target); workpiece: the current stock for clearance (default the target);
    obstacles: extra static obstacles in the robot base frame (watertight mesh).
    turntable_angle: degrees; 'fixed' uses only it, 'search' (default) starts there and picks,
        per toolpath, the nearest multiple of 9 degrees (1.8-degree steps) at which every pose
        is reachable.
    Unreachable or unresolved toolpaths are reported and left out of the trajectory.
    """
    from .plan import PlanSettings
    from .plan import plan as run_plan

    ctx = ctx or Context()
    target = target if target is not None else poses.target
    if target is None:
        raise NodeError("sculpt.plan: no target surface (connect `target` or give ToolPoses "
                        "with a target mesh)")
    if len(poses) < 2:
        raise NodeError("sculpt.plan: need at least two tool poses")
    fr = poses.frames
    if not np.allclose(np.einsum("nab,nac->nbc", fr, fr), np.eye(3), atol=1e-4) or \
            np.any(np.linalg.det(fr) < 0):
        raise NodeError("sculpt.plan: tool frames must be orthonormal and right-handed "
                        "(columns inclining, facing, aligning = inclining x facing)")
    st = PlanSettings(margin=margin, tau=tau, turntable=turntable,
                      turntable_angle=np.deg2rad(turntable_angle), iters_stage1=iters_stage1,
                      iters_stage2=iters_stage2, fade_rounds=fade_rounds, n_free=n_free,
                      lift=lift)
    extra = None
    if obstacles is not None:
        extra = [obstacles.trimesh]
    with kernel_errors():
        res = run_plan(cell_model(robot), poses, target, workpiece, st, extra_obstacles=extra,
                       ctx=ctx)
    rep = _plan_report(res)
    for k, v in res.report.get("unreachable", {}).items():
        ctx.warn(f"sculpt.plan: toolpath {k} unreachable (samples {v['samples'][:10]})")
    for k, v in res.report.get("excluded", {}).items():
        ctx.warn(f"sculpt.plan: toolpath {k} left out: collisions unresolved at samples "
                 f"{v['samples'][:10]}")
    traj = res.trajectory
    attrs = dict(traj.attrs)
    attrs["report"] = {k: v for k, v in rep.figures.items()}
    attrs["tool_xyz"] = cell_model(robot).kin(traj.q[:, :6]).tool[:, :3, 3]
    traj = Trajectory(traj.q, traj.labels, traj.path_id, traj.times, traj.safe, attrs)
    return PlanOutput(traj, rep)


@dataclasses.dataclass
class SimulateOutput:
    carved: Mesh
    deviation: DeviationField
    report: Report


@node("sculpt.simulate", version=5)
def simulate(robot: RobotCell, trajectory: Trajectory, stock: Mesh, target: Mesh = None,
             program: URScriptPrograms = None, *,
             voxel: Annotated[float, Range(1e-4, 0.02)] = 0.001,
             coverage_tol: Annotated[float, Range(0.0, 0.02)] = 0.001,
             smooth: Annotated[float, Range(0.0, 3.0)] = 0.8,
             ctx: Context | None = None) -> SimulateOutput:
    """Material removal by the swept loop on a voxel model of the stock (object frame), the
    carved surface, and its deviation from the target (RMS, Hausdorff both ways, over-/under-
    cut, coverage). The deviation (a DeviationField on the carved surface) is written as the
    carved clay coloured by the signed deviation (diverging colours, symmetric range, legend in
    mm: red = clay left, blue = cut too deep) and as a PLY with those vertex colours.

    Pieces the loop cuts free (voxel components not connected to the base) fall off: they are
    removed and their volume reported (falls_off_volume). The carved surface is the marching
    cubes surface of the voxel occupancy smoothed by a Gaussian of `smooth` voxels; where the
    stock is untouched the occupancy is a sub-voxel ramp of the distance to the stock mesh, so
    the surface is the blank's own there (no voxel terraces). Where the loop cut, the stock
    records per voxel the signed distance to the loop polygon at its crossings, so the carved
    surface follows the swept loop below the voxel size. Between two samples the loop is swept
    along the arm's joint-linear motion (what movej does), in steps of at most one voxel of
    loop travel, not along the straight line between the samples' poses.

    program: sculpt.urscript's result for this trajectory: only the samples it exported are
        carved (what the robot really does; refused patches leave their clay)
    voxel: voxel size, metres
    """
    from .simulate import carve, deviation, remove_islands, stock_field, surface_mesh, voxelize

    ctx = ctx or Context()
    if program is not None and program.verification:
        keep = [int(i) for i in program.verification.get("exported_samples", []) if i >= 0]
        if program.verification.get("samples_in") != len(trajectory):
            raise NodeError("sculpt.simulate: `program` was exported from another trajectory "
                            f"({program.verification.get('samples_in')} samples, this one has "
                            f"{len(trajectory)}); connect the same trajectory to both")
        k = np.asarray(keep, int)
        trajectory = Trajectory(trajectory.q[k], trajectory.labels[k], trajectory.path_id[k],
                                trajectory.times[k], trajectory.safe[k], {})

    n_cells = np.prod((stock.vertices.max(0) - stock.vertices.min(0)) / voxel)
    if n_cells > 6e7:
        raise NodeError(f"sculpt.simulate: {n_cells:.3g} voxels; increase `voxel`")
    if not stock.trimesh.is_watertight:
        raise NodeError("sculpt.simulate: the stock mesh must be watertight")
    with kernel_errors():
        vs = voxelize(stock.vertices, stock.faces, voxel)
        base = stock_field(vs, stock.vertices, stock.faces)
        full = vs.copy()
        v0 = vs.volume
        carve(vs, cell_model(robot), trajectory, step=voxel)  # vs records its cut
        falls = remove_islands(vs)
        V, F = surface_mesh(vs, smooth, base)
        carved = Mesh(V, F, name="carved")
        figs = {"stock_volume": v0, "removed_volume": v0 - vs.volume, "voxel": voxel,
                "falls_off_volume": falls}
        if falls > 0:
            ctx.warn(f"sculpt.simulate: {falls * 1e6:.2f} cm^3 of clay is cut free and falls "
                     "off (not connected to the base)")
        values = np.zeros(len(V))
        if target is not None and len(F):
            m = deviation(V, F, target.vertices, target.faces, coverage_tol=coverage_tol)
            from .distance import MeshDistance

            values, _ = MeshDistance(target.vertices, target.faces).query(V)
            figs.update({k: v for k, v in m.items() if not isinstance(v, np.ndarray)})
            inside_t = MeshDistance(target.vertices, target.faces).inside(vs.centres())
            figs["undercut_volume"] = float((~inside_t).sum()) * voxel ** 3
            removed = full.occ & ~vs.occ
            rem_c = full.centres(np.argwhere(removed))
            figs["overcut_volume"] = float(MeshDistance(target.vertices, target.faces)
                                           .inside(rem_c).sum()) * voxel ** 3 \
                if len(rem_c) else 0.0
    dev = DeviationField(values, "vertex", carved, name="signed deviation (m)",
                         tolerance=coverage_tol)
    return SimulateOutput(carved, dev, Report("simulate", figs, {}))


@node("sculpt.urscript", version=2)
def urscript(trajectory: Trajectory, robot: RobotCell, stock: Mesh = None,
             obstacles: Mesh = None, *,
             name: str = "fabflow_sculpt",
             cut_speed: Annotated[float, Range(0.03, 0.08)] = 0.05,
             free_speed: Annotated[float, Range(0.01, 1.0)] = 1.0,
             max_targets: Annotated[int, Range(10, 2500)] = 1000,
             turntable_mode: Literal["function", "digital_output"] = "function",
             turntable_function: str = "rotate_turntable",
             step_pin: int = 0, dir_pin: int = 1,
             margin: Annotated[float, Range(0.0, 0.1)] = 0.01,
             self_margin: Annotated[float, Range(0.0, 0.1)] = 0.005,
             tool_margin: Annotated[float, Range(0.0, 0.05)] = 0.003,
             check_step: Annotated[float, Range(2e-4, 0.01)] = 0.001,
             voxel: Annotated[float, Range(5e-4, 0.02)] = 0.002,
             ctx: Context | None = None) -> URScriptPrograms:
    """URScript programs of the trajectory's safe patches only, verified at export.

    Every patch is checked again here, trusting no flag of the planner: self-collision,
    obstacles (table, turntable, `obstacles`) and the workpiece against their margins, joint
    limits, reach (singularities), joint speed and turntable steps, on every sample and on the
    moves between samples (interpolated in joint space so that no point moves more than
    check_step between checked configurations) and during turntable turns. The workpiece is
    the stock as the accepted patches before leave it (voxel carving): a refused patch's cuts
    are not made, and the patches after it are checked against that clay. A refused patch is
    left out with its reason (warning and `verification`); with no safe patch no program is
    written. Then: movej targets, cutting speed held by per-segment times, at most free_speed
    rad/s on the leading axis in transitions, blends below half the spacing, turntable turns
    between toolpaths, chunked beyond max_targets.

    stock: the clay blank the program starts from (sculpt.stock, object frame)
    obstacles: extra static obstacles given to the planner (base frame)
    cut_speed: m/s (3-8 cm/s)
    margin, self_margin, tool_margin: clearances in metres, as in the planner (each with its
        1 mm tolerance)
    check_step: largest motion of any robot point between two checked configurations, metres
    voxel: voxel size of the workpiece state between patches, metres
    """
    from fabflow.engine.types import jsonable

    from .urscript import TurntableProtocol, trajectory_programs
    from .verify import VerifySettings, verify_trajectory

    ctx = ctx or Context()
    if stock is None:
        raise NodeError("sculpt.urscript: connect `stock` (the clay blank the program starts "
                        "from, e.g. sculpt.stock): the arm's clearance to the workpiece is "
                        "verified before anything is exported")
    if not stock.trimesh.is_watertight:
        raise NodeError("sculpt.urscript: the stock mesh must be watertight")
    st = VerifySettings(margin=margin, self_margin=self_margin, tool_margin=tool_margin,
                        step=check_step, voxel=voxel, cut_speed=cut_speed,
                        free_speed=free_speed)
    extra = None if obstacles is None else [obstacles.trimesh]
    try:
        tt = TurntableProtocol(turntable_mode, turntable_function, step_pin, dir_pin)
        with kernel_errors():
            ver = verify_trajectory(cell_model(robot), trajectory, stock.vertices, stock.faces,
                                    st, extra_obstacles=extra)
        progs = trajectory_programs(ver, name, max_targets=max_targets, turntable=tt)
    except ValueError as e:
        raise NodeError(f"sculpt.urscript: {e}") from None
    for v in ver.verdicts:
        if not v.passed:
            ctx.warn(f"sculpt.urscript: patch {v.patch} refused, not in the program: "
                     + "; ".join(v.reasons))
    names = [p.splitlines()[0][4:].split("(")[0] for p in progs]
    info = dict(ver.figures)
    info["patches"] = [{"patch": v.patch, "passed": v.passed, "reasons": v.reasons,
                        "samples": [v.start, v.stop], **v.figures} for v in ver.verdicts]
    info["exported_samples"] = ver.trajectory.attrs["source_sample"]
    info["duration_s"] = float(ver.dt.sum())
    return URScriptPrograms(progs, names, jsonable(info))


@node("sculpt.report", version=1)
def report(robot: RobotCell, trajectory: Trajectory, plan_report: Report = None,
           sim_report: Report = None, workpiece: Mesh = None, obstacles: Mesh = None, *,
           margin: Annotated[float, Range(0.0, 0.1)] = 0.01,
           self_margin: Annotated[float, Range(0.0, 0.1)] = 0.005,
           ctx: Context | None = None) -> Report:
    """Per-patch report: trajectory points, minimum clearance per collision pair (>= margin),
    joint-limit margin, coverage, deviation, optimisation time and iterations.

    workpiece: the clay (object frame) for the arm clearance; obstacles: the extra obstacles
    given to the planner (base frame)."""
    from .collision import clearances
    from .distance import MeshDistance, obstacle_grid

    with kernel_errors():
        m = cell_model(robot)
        q = trajectory.q
        grid = obstacle_grid(m, extra=None if obstacles is None else [obstacles.trimesh])
        wp = None if workpiece is None else MeshDistance(workpiece.vertices, workpiece.faces)
        c = clearances(m, q[:, :6], q[:, 6], grid, wp)
    jl = np.minimum(q[:, :6] - m.q_lo[:6], m.q_hi[:6] - q[:, :6])
    figs = {"patch": trajectory.attrs.get("patch", 0), "trajectory_points": len(trajectory),
            "cut_points": int((trajectory.labels == 2).sum()),
            "duration_s": float(trajectory.times[-1]) if len(trajectory) else 0.0,
            "min_joint_limit_margin": float(jl.min()),
            "min_obstacle_clearance": float(c["obstacles"].min()),
            "min_arm_workpiece_clearance": float(c["workpiece"].min())}
    pairs = {f"{LINK_NAMES[a]}-{LINK_NAMES[b]}": v for (a, b), v in c["pairs"].items()}
    figs["min_clearance_per_pair"] = {k: round(v, 5) for k, v in sorted(pairs.items())}
    for src in (plan_report, sim_report):
        if src is not None:
            figs.update({k: v for k, v in src.figures.items() if k not in figs})
    checks = {
        "self_clearance": {"passed": bool(min(pairs.values()) >= self_margin - 1e-3),
                           "min": float(min(pairs.values())), "planner_margin": self_margin},
        "obstacle_clearance": {"passed": bool(c["obstacles"].min() >= margin - 1e-3),
                               "min": float(c["obstacles"].min()), "margin": margin},
        "joint_limits": {"passed": bool(jl.min() >= 0), "min_margin": float(jl.min())},
        "arm_workpiece_clearance": {"passed": bool(c["workpiece"].min() >= margin - 1e-3),
                                    "min": float(c["workpiece"].min())},
        "all_samples_safe": {"passed": bool(trajectory.safe.all())},
    }
    if plan_report is not None:
        checks.update({k: v for k, v in plan_report.checks.items() if k not in checks})
    return Report(f"sculpt patch {figs['patch']}", figs, checks)


@dataclasses.dataclass
class PlanSequenceOutput:
    trajectories: list[Trajectory]
    reports: list[Report]
    workpiece: Mesh


@node("sculpt.plan_sequence", version=9)
def plan_sequence(robot: RobotCell, patches: list[ToolPoses], target: Mesh, stock: Mesh,
                  obstacles: Mesh = None, *,
                  margin: Annotated[float, Range(0.0, 0.1)] = 0.01,
                  voxel: Annotated[float, Range(5e-4, 0.02)] = 0.002,
                  iters_stage1: Annotated[int, Range(1, 500)] = 25,
                  iters_stage2: Annotated[int, Range(0, 500)] = 10,
                  fallbacks: list = None,
                  reorient_tol: Annotated[float, Range(0.0, 45.0)] = 15.0,
                  fallback_attempts: Annotated[int, Range(0, 1000)] = 30,
                  fallback_time: Annotated[float, Range(0.0, 86400.0)] = 0.0,
                  ctx: Context | None = None) -> PlanSequenceOutput:
    """Plan the patches of one model in order, updating the workpiece after each patch by the
    material its safe trajectory removed (voxel carving), so later patches see the carved clay.
    Each patch is cut with the blade its ToolPoses carry (sculpt.tool_frames `blade`).
    Toolpaths that cannot be made safe are planned again with the fallbacks before they are
    refused, the cheap per-path ones first: each failing path alone (split), alone with the
    turntable search from the table's other side (turntable), with the loop turned by
    +-reorient_tol about its facing axis (reorient), with the other blade (blade), then in
    halves (split); only the paths still missing then, if two or more, are planned together
    with turntable, reorient and blade. At most fallback_attempts attempts per patch after its
    first plan (the report gives fallback_budget), and none started after fallback_time
    seconds of fallbacks (the report gives fallback_time and fallback_seconds). The patch's
    report lists every attempt (fallbacks), the recovered paths and the refused ones (check
    no_refused_paths). A patch none of whose toolpaths can be made safe is refused whole: its
    trajectory is the rest pose alone (nothing cut, the stock stays as the robot leaves it),
    its report keeps the reasons.

    voxel: voxel size of the stock model, metres
    fallbacks: which of turntable, reorient, blade, split to try (default all, in that order;
        [] = none)
    reorient_tol: degrees
    fallback_attempts: planner attempts per patch after its first plan; what is still
        missing then is refused (its reason says the budget was spent)
    fallback_time: wall-time budget of each patch's fallbacks, seconds (0 = none): no attempt
        starts once the patch's fallbacks have run this long (one under way finishes); what
        is still missing is refused, its reason naming the time budget
    """
    from .plan import PlanSettings
    from .plan import plan_sequence as run

    ctx = ctx or Context()
    if not stock.trimesh.is_watertight:
        raise NodeError("sculpt.plan_sequence: the stock mesh must be watertight")
    st = PlanSettings(margin=margin, iters_stage1=iters_stage1, iters_stage2=iters_stage2)
    extra = None if obstacles is None else [obstacles.trimesh]
    from .plan import FALLBACKS

    fbs = FALLBACKS if fallbacks is None else tuple(str(f) for f in fallbacks)
    unknown = [f for f in fbs if f not in FALLBACKS]
    if unknown:
        raise NodeError(f"sculpt.plan_sequence: unknown fallbacks {unknown}; use any of "
                        f"{list(FALLBACKS)} (in the order to try them)")
    with kernel_errors():
        results, vs = run(cell_model(robot), list(patches), target, stock, st, voxel, extra, ctx,
                          fallbacks=fbs, reorient_tol=np.deg2rad(reorient_tol),
                          max_attempts=fallback_attempts, max_time=fallback_time)
        from .simulate import boundary_mesh

        V, F = boundary_mesh(vs)
    trajs, reps = [], []
    for res in results:
        tr = res.trajectory
        attrs = dict(tr.attrs)
        attrs["tool_xyz"] = cell_model(robot).kin(tr.q[:, :6]).tool[:, :3, 3]
        trajs.append(Trajectory(tr.q, tr.labels, tr.path_id, tr.times, tr.safe, attrs))
        reps.append(_plan_report(res, f"plan patch {attrs.get('patch', 0)}"))
    return PlanSequenceOutput(trajs, reps, Mesh(V, F, name="carved stock"))

# ---------------------------------------------------------------------------------------------
# stock and initial-vs-planned evidence
@node("sculpt.stock", version=2)
def stock(target: Mesh, *, shape: Literal["auto", "offset", "box"] = "auto",
          margin: Annotated[float, Range(0.0, 0.1)] = 0.004,
          max_layer: Annotated[float, Range(0.001, 0.1)] = 0.01,
          floor: bool = True, ctx: Context | None = None) -> Mesh:
    """The clay blank around the target (object frame), for sculpt.plan_sequence /
    sculpt.simulate / sculpt.report.

    shape: offset (the target grown by `margin` along its vertex normals: a roughed blank from
        which one pass of the loop removes about `margin`), box (bounding-box block grown by
        `margin`: a loop tool cannot remove a thick slab in one pass, expect under-cut and
        excluded paths where the handle would enter it) or auto: the block when the thickest
        clay it leaves over the target (along the target's normals, floor excluded) is at most
        `max_layer`, else the offset blank; the blank's name says which and why
    margin: metres
    max_layer: metres; the clay one pass of the loop takes off (its depth), for shape=auto
    floor: keep the stock's bottom on the target's lowest point (the turntable top)
    """
    from .stock import choose_shape

    if target.n_faces == 0:
        raise NodeError("sculpt.stock: the target mesh has no faces")
    if not target.trimesh.is_watertight:
        raise NodeError("sculpt.stock: the target must be a closed (watertight) mesh so that "
                        "its stock is; repair it (e.g. mesh.remesh) or close its base")
    with kernel_errors():
        why = ""
        if shape == "auto":
            shape, layer = choose_shape(target.vertices, target.faces, margin, max_layer,
                                        floor)
            why = (f", auto: a block leaves up to {layer * 1000:.1f} mm "
                   f"{'<=' if shape == 'box' else '>'} {max_layer * 1000:.1f} mm")
        V, F = stock_mesh(target.vertices, target.faces, shape, margin, floor)
    return Mesh(V, F, name=f"stock ({shape}, {margin * 1000:.1f} mm{why})")


@node("sculpt.initial_check", version=2)
def initial_check(robot: RobotCell, poses: list[ToolPoses], trajectories: list[Trajectory],
                  target: Mesh = None, workpiece: Mesh = None, *,
                  patch: Annotated[int, Range(0, 1000)] = 0,
                  margin: Annotated[float, Range(0.0, 0.1)] = 0.01,
                  ctx: Context | None = None) -> Report:
    """The toolpaths as drawn (IK-initialised, not optimised: the planner's starting point)
    beside the planned `trajectory` of the same patch, both checked against the same
    workpiece with the planner's margins: initial and planned minimum clearance per collision
    pair (self, table/turntable, arm vs clay, tool handle vs clay), the loop's gouge into the
    target, joint-limit margin, and the number of colliding samples.

    poses, trajectories: the planned patches' ToolPoses (sculpt.select) and trajectories
        (sculpt.plan_sequence), in the same order
    patch: which item of the lists to compare
    workpiece: the clay that patch was planned against (default the target): the stock for the
        first patch of a sequence
    margin: arm/tool clearance of the planner (its `margin`)
    """
    from .distance import MeshDistance, obstacle_grid
    from .plan import PlanSettings, build_problem

    poses, trajectories = list(poses), list(trajectories)
    if not (patch < len(poses) and patch < len(trajectories)):
        raise NodeError(f"sculpt.initial_check: patch {patch} out of range ({len(poses)} "
                        f"ToolPoses, {len(trajectories)} trajectories)")
    poses, trajectory = poses[patch], trajectories[patch]
    target = target if target is not None else poses.target
    if target is None:
        raise NodeError("sculpt.initial_check: no target (connect `target`)")
    st = PlanSettings(margin=margin)
    rb = cell_model(robot)
    rep: dict = {}
    with kernel_errors():
        obst = obstacle_grid(rb)
        pr = build_problem(rb, poses, target, workpiece, st, obstacles=obst, report=rep)
        wp = workpiece if workpiece is not None else target
        wpd = MeshDistance(wp.vertices, wp.faces)
        tgd = MeshDistance(target.vertices, target.faces)
        args = (obst, wpd, tgd, pr.prof_local, st.tool_margin, st.margin, st.self_margin)
        ini = trajectory_clearances(rb, pr.q0, pr.theta, pr.labels, *args)
        q = trajectory.q
        fin = trajectory_clearances(rb, q[:, :6], q[:, 6], trajectory.labels, *args)
    si, sf = clearance_summary(ini), clearance_summary(fin)
    figs = {f"initial_{k}": v for k, v in si.items()}
    figs.update({f"planned_{k}": v for k, v in sf.items()})
    figs["initial_colliding_pose_indices"] = sorted(
        {int(i) for i in pr.pose_index[~ini["ok"]] if i >= 0})[:50]
    figs.update({"margin": st.margin, "tool_margin": st.tool_margin,
                 "self_margin": st.self_margin,
                 "unreachable_paths": sorted(int(p) for p in rep.get("unreachable", {}))})
    checks = {"initial_collides": {"passed": bool((~ini["ok"]).any()),
                                   "samples": si["colliding_samples"]},
              "planned_collision_free": {"passed": bool(fin["ok"].all()),
                                         "samples": sf["colliding_samples"]}}
    return Report(f"initial vs planned, patch {int(poses.patch_id[0])}", figs, checks)


def _thin_path(frames: np.ndarray, ix: np.ndarray, step: int, max_turn: float) -> np.ndarray:
    """Every step-th sample of one toolpath (indices ix, its first and last always), and more
    where the tool frame turns by more than max_turn degrees between two kept samples: from
    each kept sample the next is the one ``step`` on, or the last before the turn from the
    kept one exceeds max_turn (at least the next sample)."""
    ix = np.asarray(ix)
    if max_turn <= 0:
        k = ix[::step]
        return k if k[-1] == ix[-1] else np.append(k, ix[-1])
    F = np.asarray(frames, float)[ix]
    cmin = np.cos(np.deg2rad(max_turn))
    out = [0]
    i = 0
    while i < len(ix) - 1:
        hi = min(i + step, len(ix) - 1)
        c = (np.einsum("nij,ij->n", F[i + 1:hi + 1], F[i]) - 1) / 2  # cos of the turn
        over = np.flatnonzero(c < cmin)
        i = hi if not len(over) else i + max(int(over[0]), 1)
        out.append(i)
    return ix[np.asarray(out)]


@node("sculpt.select", version=3)
def select(poses: list[ToolPoses], *, patches: list | str = None,
           stride: Annotated[int, Range(1, 20)] = 1,
           max_samples: Annotated[int, Range(0, 100000)] = 0,
           max_turn: Annotated[float, Range(0.0, 180.0)] = 45.0,
           ctx: Context | None = None) -> list[ToolPoses]:
    """Pick the patches to plan (in the given order: the planning sequence) and thin their
    samples, to bound the planning time.

    patches: indices into `poses` in planning order (default all, in order; negative indices
        count from the end), or "auto": every patch in the planner's order (top down in 1 cm
        bands of the poses' centroid height, within a band the least turntable travel from
        the previous patch: sculpt.plan.order_patches)
    stride: keep every stride-th sample of each toolpath (its first and last always)
    max_samples: 0 = no cap; else a larger stride per patch where needed so that about this
        many samples remain (bounds the time on large scans)
    max_turn: degrees; where the tool frame turns faster, samples in between are kept too, so
        that the frame turns at most this much between two kept samples (where the input's
        own neighbours allow; 0 = off). The program moves joint-linearly between samples: a
        thinned cut that skips a quick turn of the frame sweeps the tool handle through the
        clay between its samples (the Nefertiti scan's crown, every 11th pose: up to 112 deg
        between kept samples and a 7.5 mm dip of the handle into the blank)
    """
    from .plan import order_patches

    items = list(poses)
    if not items:
        raise NodeError("sculpt.select: no ToolPoses given")
    if isinstance(patches, str):
        if patches.strip().lower() != "auto":
            raise NodeError(f"sculpt.select: patches={patches!r}: give a list of patch "
                            f"indices (0..{len(items) - 1}) or \"auto\" (the planner's order)")
        idx = order_patches(items)
    else:
        try:
            idx = list(range(len(items))) if patches is None else [int(i) for i in patches]
        except (TypeError, ValueError):
            raise NodeError(f"sculpt.select: patches={patches!r}: give a list of patch "
                            f"indices (0..{len(items) - 1}) or \"auto\"") from None
    bad = [i for i in idx if not -len(items) <= i < len(items)]
    if bad or not idx:
        raise NodeError(f"sculpt.select: patch indices {bad or idx} out of range for "
                        f"{len(items)} patches (0..{len(items) - 1})")
    out = []
    for i in idx:
        tp = items[i]
        step = stride
        if max_samples and len(tp) > max_samples * stride:
            step = int(np.ceil(len(tp) / max_samples))
        if step > 1:
            keep = [_thin_path(tp.frames, ix, step, max_turn) for ix in tp.paths()]
            keep = np.concatenate(keep)
            n = len(tp)
            tp = tp.subset(keep)
            attrs = {k: (np.asarray(v)[keep].tolist() if isinstance(v, (list, np.ndarray))
                         and len(v) == n else v) for k, v in tp.attrs.items()}
            attrs["stride"] = step
            tp = ToolPoses(tp.positions, tp.frames, tp.path_id, tp.patch_id, tp.target, attrs)
        out.append(tp)
    return out


@node("sculpt.join", version=1)
def join(trajectories: list[Trajectory], *, name: str = "fabflow_sculpt",
         ctx: Context | None = None) -> Trajectory:
    """The trajectories of a model's patches (sculpt.plan_sequence) one after another (each
    starts and ends at the rest pose): one trajectory for the carved preview and one program.

    name: program name (attrs)
    """
    ctx = ctx or Context()
    trs = list(trajectories)
    if not trs:
        raise NodeError("sculpt.join: no trajectories")
    for k, tr in enumerate(trs):
        left = tr.attrs.get("excluded_paths", [])
        if left:
            ctx.warn(f"sculpt.join: patch {tr.attrs.get('patch', k)}: toolpaths "
                     f"{sorted(int(p) for p in left)} are not in the program (unreachable or "
                     "collisions unresolved; see the patch's report)")
        if len(tr) and not tr.safe.all():
            ctx.warn(f"sculpt.join: patch {tr.attrs.get('patch', k)} has "
                     f"{int((~tr.safe).sum())} unsafe samples; the URScript export refuses them")
    q, lab, pid, t, safe, xyz, patch = [], [], [], [], [], [], []
    t0 = 0.0
    for k, tr in enumerate(trs):
        s = slice(1, None) if k else slice(None)  # the shared rest pose once
        q.append(tr.q[s])
        lab.append(tr.labels[s])
        pid.append(tr.path_id[s])
        tt = tr.times + t0
        t.append(tt[s])
        t0 = float(tt[-1]) if len(tt) else t0
        safe.append(tr.safe[s])
        patch.append(np.full(len(tr.q[s]), int(tr.attrs.get("patch", k))))
        x = tr.attrs.get("tool_xyz")
        xyz.append(None if x is None else np.asarray(x, float).reshape(-1, 3)[s])
    attrs = {"program": name, "patches": [int(tr.attrs.get("patch", k))
                                          for k, tr in enumerate(trs)],
             "patch_of_sample": np.concatenate(patch),
             "excluded_paths": sorted(int(p) for tr in trs
                                      for p in tr.attrs.get("excluded_paths", []))}
    if all(x is not None for x in xyz):
        attrs["tool_xyz"] = np.vstack(xyz)
    return Trajectory(np.vstack(q), np.concatenate(lab), np.concatenate(pid),
                      np.concatenate(t), np.concatenate(safe), attrs)


@dataclasses.dataclass
class DensifyOutput:
    trajectory: Trajectory
    report: Report


@node("sculpt.densify", version=1)
def densify(robot: RobotCell, trajectory: Trajectory, *,
            tol: Annotated[float, Range(1e-5, 0.01)] = 5e-4,
            max_depth: Annotated[int, Range(0, 12)] = 6,
            ctx: Context | None = None) -> DensifyOutput:
    """Insert samples into the cutting moves (consecutive non-free samples of one toolpath)
    whose joint-linear motion (what movej does between two targets) takes any point of the
    loop's cutting profile more than `tol` from the intended motion (tool position linear,
    rotation slerp, in the object frame): the intended pose at the move's middle by the
    analytic IK on the branch of the joint-linear midpoint, halved recursively up to
    `max_depth` times (kernel :mod:`.densify`). Inserted samples carry `safe` False
    (attrs `densified` marks them): sculpt.urscript verifies every sample and move again
    before anything is exported. The report gives the moves checked and densified, the
    samples added, the largest deviation before and after, and the moves left above tol with
    their reason.

    tol: metres
    max_depth: halvings per move at most
    """
    from .densify import densify as run

    ctx = ctx or Context()
    with kernel_errors():
        res = run(cell_model(robot), trajectory, tol=tol, max_depth=max_depth)
    figs = dict(res.figures)
    figs["left"] = res.left[:50]
    if res.left:
        worst = max(res.left, key=lambda x: x["deviation"])
        ctx.warn(f"sculpt.densify: {figs['moves_left_above_tol']} cutting moves stay above "
                 f"tol {tol * 1e3:.2f} mm (worst {worst['deviation'] * 1e3:.2f} mm at sample "
                 f"{worst['sample']}: {worst['reason']})")
    checks = {"within_tol": {"passed": not res.left, "moves_left": figs["moves_left_above_tol"],
                             "max_deviation_after": figs["max_deviation_after"], "tol": tol}}
    return DensifyOutput(res.trajectory, Report("densify", figs, checks))


@node("sculpt.patch_deviation", version=2)
def patch_deviation(carved: Mesh, target: Mesh, poses: list[ToolPoses],
                    sim_report: Report = None, *,
                    radius: Annotated[float, Range(0.0, 0.1)] = 0.0,
                    coverage_tol: Annotated[float, Range(0.0, 0.02)] = 0.001,
                    n_samples: Annotated[int, Range(1000, 500000)] = 40000,
                    ctx: Context | None = None) -> list[Report]:
    """Deviation of the carved surface from the target per planned patch: only surface
    samples within `radius` of the patch's tool poses count (its cut region). One Report per
    patch (same order as `poses`, ready to pair with sculpt.report's other inputs), with the
    whole model's figures of `sim_report` (sculpt.simulate) prefixed ``model_`` and the whole
    model's over its carvable surface (the target within a patch's radius of any of the given
    patches' poses: the flat base and the walls no patch covers are left out), prefixed
    ``carvable_``: coverage within 1 mm and 2 mm, RMS and p95 of |carved - target|.

    radius: metres; 0 = half the tool width recorded in the poses (else 1 cm)
    coverage_tol: a target sample is covered when the carved surface is this close
    """
    from .simulate import patch_deviations

    ctx = ctx or Context()
    items = list(poses)
    if carved.n_faces == 0:
        raise NodeError("sculpt.patch_deviation: the carved mesh is empty")
    radii = [radius or 0.5 * float(tp.attrs.get("tool_width", 0.02)) for tp in items]
    with kernel_errors():
        per_patch = patch_deviations(carved.vertices, carved.faces, target.vertices,
                                     target.faces, [tp.positions for tp in items], radii,
                                     coverage_tol=coverage_tol, n_samples=n_samples)
    model = {} if sim_report is None else {
        f"model_{k}": v for k, v in sim_report.figures.items() if np.isscalar(v)}
    out = []
    for tp, figs in zip(items, per_patch, strict=True):
        if "hausdorff" not in figs:
            ctx.warn(f"sculpt.patch_deviation: patch {int(tp.patch_id[0])}: no surface "
                     "samples near its poses")
        figs.update(model)
        out.append(Report(f"deviation, patch {int(tp.patch_id[0])}", figs, {}))
    return out


# ---------------------------------------------------------------------------------------------
# the editor's robot asset (served as /assets/robot/ur5.json, drawn by the 3D viewer)
def _ur5_asset(max_faces: int = 2500) -> bytes:
    """The UR5 for the browser: each link's collision mesh from example-robot-data (decimated to
    at most ``max_faces`` triangles, float32 vertices / uint32 faces in base64, in its joint's
    frame), the kinematic chain (joint placements in the parent joint's frame and rotation
    axes, as pinocchio reads the URDF), ``base`` = base_T_universe (the planner's world is the
    controller's ``base`` frame), tool0 in joint 6's frame, the default loop tool, and the
    default turntable and table of :func:`.robot.make_robot`. Row-major 4x4 matrices."""
    import base64
    import inspect
    import json

    import pinocchio as pin
    import trimesh

    from .robot import load_ur5, make_robot
    from .tool import make_loop_tool

    model, collision = load_ur5()

    def mat(M) -> list:
        return np.asarray(M, float).reshape(4, 4).ravel().tolist()

    def mesh_b64(V, F) -> dict:
        return {"vertices": base64.b64encode(np.asarray(V, "<f4").tobytes()).decode(),
                "faces": base64.b64encode(np.asarray(F, "<u4").tobytes()).decode(),
                "n_vertices": int(len(V)), "n_faces": int(len(F))}

    joints = []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        short = jm.shortname()
        if short[-1] in "XYZ" and short.startswith("JointModelR"):
            axis = np.eye(3)["XYZ".index(short[-1])]
        else:  # revolute about an arbitrary axis
            axis = np.asarray(jm.extract().axis, float)
        joints.append({"name": model.names[j], "parent": int(model.parents[j]),
                       "placement": mat(model.jointPlacements[j].homogeneous),
                       "axis": axis.tolist()})
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.zeros(model.nq))
    base = data.oMf[model.getFrameId("base")].inverse().homogeneous
    links = []
    for g in collision.geometryObjects:
        if not str(g.meshPath).lower().endswith(".stl"):
            continue
        tm = trimesh.load(g.meshPath, force="mesh", process=True)
        V = np.asarray(tm.vertices, float) * np.asarray(g.meshScale, float)
        F = np.asarray(tm.faces, np.int64)
        if len(F) > max_faces:
            import open3d as o3d

            om = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V),
                                           o3d.utility.Vector3iVector(F.astype(np.int32)))
            om = om.simplify_quadric_decimation(max_faces)
            V, F = np.asarray(om.vertices), np.asarray(om.triangles)
        links.append({"name": g.name, "joint": int(g.parentJoint),
                      "placement": mat(g.placement.homogeneous), "mesh": mesh_b64(V, F)})
    tool = make_loop_tool()
    tool0 = model.frames[model.getFrameId("tool0")]
    defaults = {k: p.default for k, p in inspect.signature(make_robot).parameters.items()
                if p.default is not inspect.Parameter.empty}
    cell = {"turntable_center": list(map(float, defaults["turntable_center"])),
            "turntable_axis": list(map(float, defaults["turntable_axis"])),
            "turntable_radius": float(defaults["turntable_radius"]),
            "turntable_height": float(defaults["turntable_height"]),
            "table_z": float(defaults["table_z"])}
    asset = {"format": "fabflow-robot/1", "name": "ur5", "units": "m, rad",
             "source": "example-robot-data ur_description/urdf/ur5_robot.urdf (collision STLs)",
             "joints": joints, "base": mat(base), "links": links,
             "tool0": mat(tool0.placement.homogeneous), "tool0_joint": int(tool0.parentJoint),
             "tool": {"offset": mat(tool.offset),
                      "mesh": mesh_b64(tool.mesh.vertices, tool.mesh.faces)},
             "cell": cell}
    return json.dumps(asset, separators=(",", ":")).encode()


register_asset("robot/ur5.json", "application/json", _ur5_asset)
