"""Node wrappers of the mesh domain (registered through the fabflow.nodes entry point).

Kernels live in :mod:`fabflow.nodes.mesh.io` (files, checks, statistics),
:mod:`fabflow.nodes.mesh.primitives` (procedural demo shapes) and
:mod:`fabflow.nodes.mesh.remesh` (isotropic remeshing, subdivision + decimation).
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Literal

import numpy as np

from fabflow.engine import Context, NodeError, Range, Report, node
from fabflow.nodes.mesh import io as mesh_io
from fabflow.nodes.mesh import primitives as prims
from fabflow.nodes.mesh import remesh as rk
from fabflow.nodes.nodekit import kernel_errors
from fabflow.nodes.types import Mesh

__all__ = ["load", "save", "info", "primitive", "remesh", "RemeshResult"]


@node("mesh.load", version=1, reads=("path",))
def load(*, path: str, repair: bool = True, ctx: Context | None = None) -> Mesh:
    """Read a triangle mesh from OBJ, PLY (polygons, triangle strips), STL, OFF or GLB.

    path: the mesh file (through the server's allowed folders)
    repair: drop degenerate/duplicate faces, unreferenced vertices and faces on NaN vertices
        (each with a warning); off: NaN coordinates are an error, the rest only warned about

    Materials and textures are ignored; a GLB scene is flattened into one mesh.
    """
    ctx = ctx or Context()
    try:
        real = ctx.resolve_path(path)
    except PermissionError as e:
        raise NodeError(str(e)) from None
    with kernel_errors():
        result = mesh_io.load_mesh(real, repair=repair)
    for w in result.warnings:
        ctx.warn(w)
    return result.mesh


@node("mesh.save", version=1, output="path")
def save(mesh: Mesh, *, path: str, ctx: Context | None = None) -> str:
    """Write a mesh; the format follows the extension (.ply binary, .obj, .stl, .off, .glb).

    mesh: the mesh to write
    path: output file (its folder is created)
    """
    ctx = ctx or Context()
    try:
        real = ctx.resolve_path(path)
    except PermissionError as e:
        raise NodeError(str(e)) from None
    with kernel_errors():
        return mesh_io.save_mesh(mesh, real)


@node("mesh.info", version=1)
def info(mesh: Mesh, *, require_watertight: bool = False, ctx: Context | None = None) -> Report:
    """Counts, bounds, area and topology checks of a mesh, as a Report.

    mesh: the mesh to inspect
    require_watertight: add a 'watertight' check (closed solids: signed distance, volume)

    Figures: vertex/face/edge counts, bounds, size, area, volume (closed meshes), boundary
    loops, components, Euler characteristic. Checks: edge_manifold, vertex_manifold,
    winding_consistent, no_degenerate_faces, no_duplicate_faces, no_unreferenced_vertices,
    finite_coordinates (and watertight when required).
    """
    with kernel_errors():
        s = mesh_io.mesh_stats(mesh.vertices, mesh.faces)
    checks = {
        "edge_manifold": {"passed": s["edge_manifold"],
                          "non_manifold_edges": s["non_manifold_edges"]},
        "vertex_manifold": {"passed": s["vertex_manifold"],
                            "non_manifold_vertices": s["non_manifold_vertices"]},
        "winding_consistent": {"passed": s["winding_consistent"]},
        "no_degenerate_faces": {"passed": s["degenerate_faces"] == 0,
                                "count": s["degenerate_faces"]},
        "no_duplicate_faces": {"passed": s["duplicate_faces"] == 0,
                               "count": s["duplicate_faces"]},
        "no_unreferenced_vertices": {"passed": s["unreferenced_vertices"] == 0,
                                     "count": s["unreferenced_vertices"]},
        "finite_coordinates": {"passed": s["nonfinite_vertices"] == 0,
                               "count": s["nonfinite_vertices"]},
    }
    if require_watertight:
        checks["watertight"] = {"passed": s["watertight"],
                                "boundary_loops": s["boundary_loops"]}
    table = [[k, v] for k, v in s.items() if not isinstance(v, list)]
    return Report(title=f"mesh {mesh.name or ''}".strip(), figures=s, checks=checks,
                  table=table)


@node("mesh.primitive", version=2)
def primitive(*, shape: Literal["stool", "table", "wall", "relief", "bust", "mobius", "sphere",
                                "cylinder", "grid", "torso", "face", "eye"] = "stool",
              resolution: Annotated[int, Range(0, 2000)] = 0,
              size: Annotated[float, Range(0.0, 1000.0)] = 0.0,
              ctx: Context | None = None) -> Mesh:
    """A procedural demo shape in metres (clean triangles).

    shape: stool (0.45 m surface of revolution, narrow waist, open), table (0.75 m, wide top,
        narrow stem, wider foot, open), wall (1.5 m curved panel with a central bulge, bottom
        edge on z=0, open), relief (0.2 m bas-relief slab with two eye hollows and a nose
        ridge, closed), bust (0.25 m head on a neck, closed), mobius (thick Moebius ring
        sized for the UR5 turntable cell: centre radius 0.12 m, lowest point on z=0, closed),
        sphere (radius 0.5, closed), cylinder (radius 0.5, height 1, axis z, open),
        grid (unit square in z=0), torso (0.24 m torso on a flat base, chest towards -y,
        closed), face (face mask on a 0.14 x 0.19 m slab looking up, closed), eye (eye
        relief on a 0.12 x 0.08 m slab: eyeball between the lids, closed)
    resolution: the shape's main subdivision count (0: the shape's default, 2k-10k vertices)
    size: overall scale factor on the default dimensions (0 or 1: as documented)
    """
    try:
        return prims.make_primitive(shape, resolution=resolution or None,
                                    scale=size if size > 0 else 1.0)
    except ValueError as e:
        raise NodeError(str(e)) from None


@dataclasses.dataclass
class RemeshResult:
    mesh: Mesh  # the remeshed surface
    report: Report  # achieved edge lengths (mean, min, max, std) against the target


@node("mesh.remesh", version=1)
def remesh(mesh: Mesh, *,
           target_edge_length: Annotated[float, Range(0.0, None)] = 0.0,
           relative_length: Annotated[float, Range(0.0, None)] = 1.0,
           method: Literal["isotropic", "subdivide_decimate"] = "isotropic",
           iterations: Annotated[int, Range(1, 50)] = 5,
           ctx: Context | None = None) -> RemeshResult:
    """Remesh to a target edge length (metres).

    mesh: the triangle mesh
    target_edge_length: the edge length to reach, metres; 0 means relative_length times the
        input's mean edge length
    relative_length: target as a multiple of the input mean edge length (when
        target_edge_length is 0)
    method: isotropic (split/collapse/flip/tangential relaxation, uniform triangles) or
        subdivide_decimate (trimesh subdivision + open3d quadric decimation, faster, less
        uniform)
    iterations: isotropic remeshing rounds

    The report gives the achieved mean/min/max/std edge length and a check that the mean is
    within 15% of the target.
    """
    ctx = ctx or Context()
    if mesh is None:
        raise NodeError("mesh.remesh: no mesh connected")
    V = np.asarray(mesh.vertices, float)
    F = np.asarray(mesh.faces, np.int64)
    if F.shape[0] == 0:
        raise NodeError("mesh.remesh: the mesh has no faces")
    if not np.isfinite(V).all():
        raise NodeError("mesh.remesh: the mesh has non-finite coordinates (mesh.load with "
                        "repair: true drops them)")
    before = rk.edge_length_stats(V, F)
    L = float(target_edge_length) if target_edge_length > 0 else relative_length * before["mean"]
    if not L > 0:
        raise NodeError("mesh.remesh: target edge length must be positive (set "
                        "target_edge_length or relative_length)")
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    est_faces = before["faces"] * (before["mean"] / L) ** 2
    if est_faces > 5e6:
        raise NodeError(f"mesh.remesh: target {L:.3g} m would give about {est_faces:.2g} faces "
                        f"(bounding diagonal {diag:.3g} m); choose a longer edge length")
    if method == "isotropic":
        V2, F2 = rk.isotropic_remesh(V, F, L, iterations=int(iterations), progress=ctx.progress)
    else:
        V2, F2 = rk.subdivide_decimate(V, F, L)
    after = rk.edge_length_stats(V2, F2)
    rel = abs(after["mean"] - L) / L
    if rel > 0.15:
        ctx.warn(f"mesh.remesh: achieved mean edge length {after['mean']:.4g} m is "
                 f"{100 * rel:.0f}% off the target {L:.4g} m")
    ctx.log.info("mesh.remesh: mean edge %.4g m (target %.4g m), %d faces", after["mean"], L,
                 after["faces"])
    report = Report(
        title="mesh.remesh",
        figures={"target_edge_length": L, "mean_edge_length": after["mean"],
                 "min_edge_length": after["min"], "max_edge_length": after["max"],
                 "std_edge_length": after["std"], "faces": after["faces"],
                 "vertices": after["vertices"], "input_mean_edge_length": before["mean"],
                 "method": method},
        checks={"mean_within_15_percent": {"passed": bool(rel <= 0.15),
                                           "relative_error": rel}},
    )
    return RemeshResult(mesh=Mesh(V2, F2, name=mesh.name), report=report)
