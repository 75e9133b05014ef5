"""Node wrappers of the mesh domain (registered through the fabflow.nodes entry point).

Kernels live in :mod:`fabflow.nodes.mesh.io` (files, checks, statistics) and
:mod:`fabflow.nodes.mesh.primitives` (procedural demo shapes).
"""

from __future__ import annotations

from typing import Annotated, Literal

from fabflow.engine import Context, NodeError, Range, Report, node
from fabflow.nodes.mesh import io as mesh_io
from fabflow.nodes.mesh import primitives as prims
from fabflow.nodes.types import Mesh

__all__ = ["load", "save", "info", "primitive"]


@node("mesh.load", version=1, reads=("path",))
def load(*, path: str, repair: bool = True, ctx: Context = None) -> Mesh:
    """Read a triangle mesh from OBJ, PLY (polygons, triangle strips), STL, OFF or GLB.

    path: the mesh file (through the server's allowed folders)
    repair: drop degenerate/duplicate faces, unreferenced vertices and faces on NaN vertices
        (each with a warning); off: NaN coordinates are an error, the rest only warned about

    Materials and textures are ignored; a GLB scene is flattened into one mesh.
    """
    ctx = ctx or Context()
    try:
        result = mesh_io.load_mesh(path, repair=repair, ctx=ctx)
    except PermissionError as e:
        raise NodeError(str(e)) from None
    for w in result.warnings:
        ctx.warn(w)
    return result.mesh


@node("mesh.save", version=1, output="path")
def save(mesh: Mesh, *, path: str, ctx: Context = None) -> str:
    """Write a mesh; the format follows the extension (.ply binary, .obj, .stl, .off, .glb).

    mesh: the mesh to write
    path: output file (its folder is created)
    """
    ctx = ctx or Context()
    try:
        real = ctx.resolve_path(path)
    except PermissionError as e:
        raise NodeError(str(e)) from None
    return mesh_io.save_mesh(mesh, real)


@node("mesh.info", version=1)
def info(mesh: Mesh, *, require_watertight: bool = False, ctx: Context = None) -> Report:
    """Counts, bounds, area and topology checks of a mesh, as a Report.

    mesh: the mesh to inspect
    require_watertight: add a 'watertight' check (closed solids: signed distance, volume)

    Figures: vertex/face/edge counts, bounds, size, area, volume (closed meshes), boundary
    loops, components, Euler characteristic. Checks: edge_manifold, vertex_manifold,
    winding_consistent, no_degenerate_faces, no_duplicate_faces, no_unreferenced_vertices,
    finite_coordinates (and watertight when required).
    """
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


@node("mesh.primitive", version=1)
def primitive(*, shape: Literal["stool", "table", "wall", "relief", "bust", "mobius", "sphere",
                                "cylinder", "grid"] = "stool",
              resolution: Annotated[int, Range(0, 2000)] = 0,
              size: Annotated[float, Range(0.0, 1000.0)] = 0.0,
              ctx: Context = None) -> Mesh:
    """A procedural demo shape in metres (clean triangles).

    shape: stool (0.45 m surface of revolution, narrow waist, open), table (0.75 m, wide top,
        narrow stem, wider foot, open), wall (1.5 m curved panel with a central bulge, bottom
        edge on z=0, open), relief (0.2 m bas-relief slab with two eye hollows and a nose
        ridge, closed), bust (0.25 m head on a neck, closed), mobius (thick Moebius ring,
        closed), sphere (radius 0.5, closed), cylinder (radius 0.5, height 1, axis z, open),
        grid (unit square in z=0)
    resolution: the shape's main subdivision count (0: the shape's default, 2k-10k vertices)
    size: overall scale factor on the default dimensions (0 or 1: as documented)
    """
    try:
        return prims.make_primitive(shape, resolution=resolution or None,
                                    scale=size if size > 0 else 1.0)
    except ValueError as e:
        raise NodeError(str(e)) from None
