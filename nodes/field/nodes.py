"""Node wrappers of the field domain (registered through the fabflow.nodes entry point).

``field.laplace``, ``field.poisson``, ``field.geodesic``, ``field.curvature``. The kernels live in
:mod:`.operators`, :mod:`.laplace`, :mod:`.geodesic` and :mod:`.curvature`; these wrappers check
inputs, convert port types and turn kernel failures into :class:`NodeError` messages. (The
direction/stripe/isoline nodes live in :mod:`.stripe_nodes`.)
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Literal

import numpy as np
import scipy.sparse.csgraph as csgraph

from fabflow.engine import Context, NodeError, Range, node
from fabflow.nodes.geometry import operators as op
from fabflow.nodes.types import Mesh, ScalarField, VectorField

from . import curvature as ck
from . import geodesic as gk
from . import laplace as lk

__all__ = ["laplace", "poisson", "geodesic", "curvature", "GeodesicResult", "CurvatureFields"]


def mesh_arrays(mesh: Mesh | None, what: str) -> tuple[np.ndarray, np.ndarray]:
    """A node's mesh as (V, F) float64/int64 arrays, or a NodeError saying what is wrong."""
    if mesh is None:
        raise NodeError(f"{what}: no mesh connected (connect a Mesh to the 'mesh' input, or a "
                        "field that carries its mesh)")
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    if F.shape[0] == 0:
        raise NodeError(f"{what}: the mesh has no faces; these kernels need a triangle mesh")
    if not np.all(np.isfinite(V)):
        raise NodeError(f"{what}: the mesh has non-finite vertex coordinates (run mesh.load "
                        f"with repair: true)")
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise NodeError(f"{what}: faces index vertices outside 0..{V.shape[0] - 1}")
    return V, F


def _warn_clamped(V, F, ctx: Context, what: str) -> None:
    _, n = op.cotangents_with_count(V, F)
    if n:
        ctx.warn(f"{what}: {n} cotangent weights of near-degenerate triangles were clamped to "
                 f"±1e6 (consider mesh.remesh or mesh.load with repair)")


def _constraints(V, F, constraints, what: str, ctx: Context):
    try:
        idx, vals, notes = lk.resolve_constraints(V, F, constraints)
    except ValueError as e:
        raise NodeError(f"{what}: {e}") from None
    for nt in notes:
        ctx.warn(f"{what}: {nt}")
    return idx, vals


def _warn_pinned(solver, what: str, ctx: Context) -> None:
    if solver.pinned.size:
        ctx.warn(f"{what}: {solver.pinned.size} connected component(s) have no constrained "
                 f"vertex; their values are fixed to 0 at one vertex (add constraints there)")


@node("field.laplace", version=1)
def laplace(mesh: Mesh, constraints: list, *, ctx: Context = None) -> ScalarField:
    """Harmonic scalar field (Δs = 0, cotangent Laplacian) with Dirichlet values.

    mesh: the triangle mesh
    constraints: list of {vertices: [ids] | points: [[x,y,z],...] | polyline: [[x,y,z],...] |
        boundary_segment: [p_start, p_end], value: v}; points and polylines snap to the nearest
        vertices, a boundary segment takes the boundary-loop vertices between the boundary
        vertices nearest its two points (optional direction: forward|backward|shortest)

    Output: per-vertex values (units of the given values), natural (zero-flux) conditions on
    unconstrained boundary.
    """
    ctx = ctx or Context()
    V, F = mesh_arrays(mesh, "field.laplace")
    idx, vals = _constraints(V, F, constraints, "field.laplace", ctx)
    _warn_clamped(V, F, ctx, "field.laplace")
    ctx.progress(0.1, "factoring the Laplacian")
    solver = lk.DirichletSolver(op.cotan_laplacian(V, F), idx)
    _warn_pinned(solver, "field.laplace", ctx)
    s = solver.solve(vals)
    ctx.progress(1.0)
    return ScalarField(s, "vertex", mesh, "laplace")


def _face_guidance(g: VectorField, V, F, what: str) -> np.ndarray:
    vals = np.asarray(g.values, dtype=np.float64)
    m, n = F.shape[0], V.shape[0]
    if vals.ndim != 2 or vals.shape[1] != 3:
        raise NodeError(f"{what}: guidance must hold 3D vectors, got shape {vals.shape}")
    if g.location == "face" or (vals.shape[0] == m and vals.shape[0] != n):
        if vals.shape[0] != m:
            raise NodeError(f"{what}: face guidance needs {m} vectors, got {vals.shape[0]}")
        out = vals
    elif g.location == "vertex":
        if vals.shape[0] != n:
            raise NodeError(f"{what}: vertex guidance needs {n} vectors, got {vals.shape[0]}")
        out = vals[F].mean(axis=1)
    else:
        raise NodeError(f"{what}: guidance location must be 'face' or 'vertex', "
                        f"got {g.location!r}")
    if not np.isfinite(out).all():
        raise NodeError(f"{what}: guidance has non-finite vectors")
    # only the tangential part has a meaning (the normal part is ignored by the gradient)
    Nf = op.face_normals(V, F)
    return out - np.einsum("ij,ij->i", out, Nf)[:, None] * Nf


@node("field.poisson", version=1)
def poisson(mesh: Mesh, guidance: VectorField, constraints: list = None, *,
            ctx: Context = None) -> ScalarField:
    """Scalar field s minimizing ∫|∇s − g|² (Δs = ∇·g), with optional Dirichlet values.

    mesh: the triangle mesh
    guidance: target gradient g, per face (m, 3) or per vertex (averaged to faces); its
        tangential part is used
    constraints: optional, as for field.laplace; without them s is defined up to a constant
        and returned with zero mean per connected component
    """
    ctx = ctx or Context()
    what = "field.poisson"
    V, F = mesh_arrays(mesh, what)
    if guidance is None:
        raise NodeError(f"{what}: no guidance field connected")
    g = _face_guidance(guidance, V, F, what)
    if constraints:
        idx, vals = _constraints(V, F, constraints, what, ctx)
    else:
        idx, vals = np.zeros(0, np.int64), np.zeros(0)
    _warn_clamped(V, F, ctx, what)
    ctx.progress(0.1, "factoring the Laplacian")
    solver = lk.PoissonSolver(V, F, idx)
    if idx.size:
        _warn_pinned(solver, what, ctx)
    s = solver.solve(g, vals)
    if idx.size == 0:
        ncomp, lab = csgraph.connected_components(solver.L, directed=False)
        s = s - (np.bincount(lab, weights=s, minlength=ncomp)
                 / np.bincount(lab, minlength=ncomp))[lab]
    ctx.progress(1.0)
    return ScalarField(s, "vertex", mesh, "poisson")


@dataclasses.dataclass
class GeodesicResult:
    distance: ScalarField  # distance to the nearest source set (m)
    nearest: ScalarField  # index of the nearest source set per vertex
    each: list[ScalarField]  # one distance field per source set


def _source_sets(V, F, sources, what: str, ctx: Context) -> list[np.ndarray]:
    if sources is None or (hasattr(sources, "__len__") and len(sources) == 0):
        raise NodeError(f"{what}: give at least one source set (vertex ids, or "
                        f"{{points|polyline|boundary_segment: ...}})")
    if isinstance(sources, dict) or (isinstance(sources, (list, tuple)) and sources
                                     and all(isinstance(s, (int, np.integer)) for s in sources)):
        sources = [sources]  # a single set
    sets = []
    for k, s in enumerate(sources):
        try:
            ids, notes = lk.select_vertices(V, F, s, f"sources[{k}]")
        except ValueError as e:
            raise NodeError(f"{what}: {e}") from None
        for nt in notes:
            ctx.warn(f"{what}: {nt}")
        if ids.size == 0:
            raise NodeError(f"{what}: sources[{k}] selects no vertex")
        sets.append(ids)
    return sets


@node("field.geodesic", version=1)
def geodesic(mesh: Mesh, sources: list, *,
             t_factor: Annotated[float, Range(0.01, 100.0)] = 1.0,
             boundary: Literal["average", "neumann", "dirichlet"] = "average",
             ctx: Context = None) -> GeodesicResult:
    """Heat-method geodesic distance (Crane, Weischedel, Wardetzky 2013), metres.

    mesh: the triangle mesh
    sources: source sets, each a list of vertex ids or a mapping {vertices|points|polyline|
        boundary_segment: ...} as in field.laplace; a flat list of ids is one set
    t_factor: heat time as a multiple of the mean edge length squared (larger: smoother)
    boundary: heat-step boundary conditions on meshes with boundary (average of Neumann and
        Dirichlet is the paper's recommendation)

    Outputs: distance (to the nearest set), nearest (index of the nearest set), each (one field
    per set). Factorizations are computed once and reused for every set.
    """
    ctx = ctx or Context()
    what = "field.geodesic"
    V, F = mesh_arrays(mesh, what)
    sets = _source_sets(V, F, sources, what, ctx)
    ctx.progress(0.05, "factoring heat and Poisson systems")
    solver = gk.HeatGeodesic(V, F, t_factor=t_factor, boundary=boundary)
    if solver.n_clamped:
        ctx.warn(f"{what}: {solver.n_clamped} cotangent weights of near-degenerate triangles "
                 f"were clamped to ±1e6")
    ncomp, lab = csgraph.connected_components(solver.L, directed=False)
    reached = np.zeros(ncomp, bool)
    reached[lab[np.concatenate(sets)]] = True
    ctx.progress(0.5, "solving")
    each, dist, near = solver.nearest(sets)
    n_flat = solver.last_flat_faces - int((~reached[lab[F[:, 0]]]).sum())
    if n_flat > 0:
        ctx.warn(f"{what}: the heat vanished (underflow) on {n_flat} faces far from a source; "
                 f"distances there are unreliable: increase t_factor")
    if not reached.all():
        far = ~reached[lab]
        ctx.warn(f"{what}: {int(far.sum())} vertices lie on components without a source; "
                 f"their distance is set to inf and nearest to -1")
        each = each.copy()
        each[far] = np.inf
        dist = np.where(far, np.inf, dist)
        near = np.where(far, -1, near)
    ctx.progress(1.0)
    return GeodesicResult(
        distance=ScalarField(dist, "vertex", mesh, "geodesic"),
        nearest=ScalarField(near.astype(np.int64), "vertex", mesh, "nearest_source"),
        each=[ScalarField(each[:, j], "vertex", mesh, f"geodesic_{j}")
              for j in range(each.shape[1])],
    )


@dataclasses.dataclass
class CurvatureFields:
    k1: ScalarField  # maximal principal curvature (1/m)
    k2: ScalarField  # minimal principal curvature (1/m)
    d1: VectorField  # unit direction of k1 (per vertex)
    d2: VectorField  # unit direction of k2 (per vertex)
    mean: ScalarField  # (k1 + k2) / 2
    gauss: ScalarField  # k1 k2


@node("field.curvature", version=1)
def curvature(mesh: Mesh, *, ctx: Context = None) -> CurvatureFields:
    """Principal curvatures κ1 ≥ κ2 and directions per vertex, mean and Gaussian curvature.

    mesh: the triangle mesh (curvature is positive where the surface bends away from its
        normals, e.g. 1/r on a sphere with outward normals)

    Method: per-face second fundamental form from normal variation (Rusinkiewicz 2004),
    averaged to vertices with mixed-Voronoi weights.
    """
    ctx = ctx or Context()
    what = "field.curvature"
    V, F = mesh_arrays(mesh, what)
    _warn_clamped(V, F, ctx, what)
    r = ck.principal_curvatures(V, F)
    bad = ~(np.isfinite(r.k1) & np.isfinite(r.k2))
    if bad.any():  # defensive: never hand NaN downstream
        ctx.warn(f"{what}: {int(bad.sum())} vertices had undefined curvature; set to 0")
        for a in (r.k1, r.k2, r.mean, r.gauss):
            a[bad] = 0.0
    return CurvatureFields(
        k1=ScalarField(r.k1, "vertex", mesh, "k1"),
        k2=ScalarField(r.k2, "vertex", mesh, "k2"),
        d1=VectorField(r.d1, "vertex", mesh, "d1"),
        d2=VectorField(r.d2, "vertex", mesh, "d2"),
        mean=ScalarField(r.mean, "vertex", mesh, "mean_curvature"),
        gauss=ScalarField(r.gauss, "vertex", mesh, "gaussian_curvature"),
    )
