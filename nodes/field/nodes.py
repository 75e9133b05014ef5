"""Node wrappers of the field domain (registered through the fabflow.nodes entry point).

``field.laplace``, ``field.poisson``, ``field.geodesic``, ``field.curvature``,
``field.direction``, ``field.stripes``, ``field.isolines`` and ``field.texture``. The kernels
live in :mod:`.laplace`, :mod:`.geodesic`, :mod:`.curvature`, :mod:`.direction`,
:mod:`.stripes`, :mod:`.isolines`, :mod:`.texture` and the geometry core
(:mod:`fabflow.nodes.geometry`); these wrappers check inputs, convert port types and turn
kernel failures into :class:`NodeError` messages. This is the only field module that imports
the engine.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Any, Literal

import numpy as np
import scipy.sparse.csgraph as csgraph

from fabflow.engine import Context, NodeError, Range, node
from fabflow.nodes.geometry import halfedge as he
from fabflow.nodes.geometry import operators as op
from fabflow.nodes.nodekit import kernel_errors
from fabflow.nodes.types import Mesh, Polylines, ScalarField, VectorField

from . import curvature as ck
from . import direction as dk
from . import geodesic as gk
from . import isolines as ik
from . import laplace as lk
from . import stripes as sk
from . import texture as tex
from .types import DirectionField, StripePattern

__all__ = ["laplace", "poisson", "geodesic", "curvature", "GeodesicResult", "CurvatureFields",
           "direction", "stripes", "isolines", "texture"]


def mesh_arrays(mesh: Mesh | None, what: str) -> tuple[np.ndarray, np.ndarray]:
    """A node's mesh as (V, F) float64/int64 arrays, or a NodeError saying what is wrong."""
    with kernel_errors():
        return dk.checked_mesh(mesh, what)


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
def laplace(mesh: Mesh, constraints: list, *, ctx: Context | None = None) -> ScalarField:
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
            ctx: Context | None = None) -> ScalarField:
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
             ctx: Context | None = None) -> GeodesicResult:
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
def curvature(mesh: Mesh, *, ctx: Context | None = None) -> CurvatureFields:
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


# -- direction fields, stripe patterns, isolines ---------------------------------------------------
def _values(x: Any, what: str) -> np.ndarray:
    """An array from an ndarray, list or field-like object with ``.values``."""
    with kernel_errors():
        return dk.as_values(x, what)


@node("field.direction", version=1)
def direction(mesh: Mesh, vectors: VectorField = None, guidance: Any = None,
              weights: ScalarField = None, tensors: Any = None, *,
              n: Annotated[int, Range(1, 4)] = 2,
              alignment: Annotated[float, Range(0.0, 1.0)] = 0.5,
              lambda_t: float | None = None,
              tensor_weight: Literal["anisotropy", "squared", "none"] = "anisotropy",
              tensor_direction: Literal["first", "max_abs"] = "first",
              ctx: Context | None = None) -> DirectionField:
    """Smoothest or guided n-direction field (Knöppel et al. 2013), per vertex.

    Without guidance: the smoothest field, the eigenvector of the smallest eigenvalue of the
    connection Laplacian (``A u = λ M u``). With guidance (one of vectors, guidance, tensors):
    the solution of ``(A − λ_T M) u = M q̂``. Vectors are projected to the tangent planes and
    raised to the n-th power (per-face vectors in each corner's frame, area-averaged), so a
    line field's opposite vectors do not cancel. For tensors, ``q = (σxx − σyy) + 2iσxy`` (the
    first principal direction weighted by the anisotropy) for n = 2 and its square for n = 4.
    alignment a maps to the smoothing length ``ℓ = √area (1 − a)/a`` of the screened solve:
    ``λ_T = λ₁ − 1/ℓ²`` (0.5: ℓ = the mesh size; 0.9: a ninth of it; 0: the smoothest field
    turned to best match the guidance; 1: the normalised guidance itself).
    mesh: triangle mesh (oriented manifold, with or without boundary)
    vectors: guidance vectors per vertex or face (3D; weighted by length unless weights)
    guidance: per-vertex complex q = w Xⁿ in the vertex frames (array or field)
    weights: per-vertex (or per-face, matching vectors) guidance weights
    tensors: per-vertex stress tensors (nv, 3, 3) world or (nv, 3) (σxx, σyy, σxy) in frames
    n: 1 (vectors), 2 (lines) or 4 (crosses)
    alignment: 0 smoothest field ... 1 the guidance itself; λ_T = λ₁ − (a/((1 − a)√area))²
    lambda_t: explicit λ_T in 1/m² (must be below λ₁); overrides alignment
    tensor_weight: anisotropy (σ1 − σ2), squared (principal stress squared, as FrameForm) or none
    tensor_direction: first (σ1) or max_abs (principal stress of largest magnitude)
    """
    ctx = ctx or Context()
    with kernel_errors():
        return dk.direction_on_mesh(mesh, vectors, guidance, weights, tensors, n=n,
                                    alignment=alignment, lambda_t=lambda_t,
                                    tensor_weight=tensor_weight,
                                    tensor_direction=tensor_direction, warn=ctx.warn,
                                    progress=ctx.progress)


@node("field.stripes", version=1)
def stripes(field: DirectionField, frequency_field: ScalarField = None, mesh: Mesh = None, *,
            frequency: float | None = None, spacing: float | None = None,
            rotate: Annotated[float, Range(-180.0, 180.0)] = 0.0,
            ctx: Context | None = None) -> StripePattern:
    """Stripe pattern (Knöppel et al. 2015) of a line field: per-corner phase α, stripes α ≡ 0.

    With rotate = 0 the stripes run perpendicular to the line field X (the phase gradient is
    2πνX); with rotate = 90 they run along X. For bars along a direction d: feed d, rotate 90.
    field: the line field (DirectionField, n = 2; n = 1 is squared, n = 4 uses one family)
    frequency_field: per-vertex frequency in stripes per metre (overrides frequency/spacing)
    mesh: the mesh, when the field carries none
    frequency: constant frequency in stripes per metre (stripe spacing 1/frequency metres)
    spacing: constant stripe spacing in metres (frequency = 1/spacing)
    rotate: degrees by which the line field is turned before the stripes are computed
    """
    ctx = ctx or Context()
    with kernel_errors():
        return sk.stripes_on_mesh(field, frequency_field, mesh, frequency=frequency,
                                  spacing=spacing, rotate=rotate, warn=ctx.warn,
                                  progress=ctx.progress)


@node("field.isolines", version=1)
def isolines(field: ScalarField = None, stripes: StripePattern = None, mesh: Mesh = None, *,
             values: list | None = None, count: Annotated[int, Range(0, 100000)] = 0,
             spacing: float | None = None, offset: float = 0.0,
             phase: float = 0.0, ctx: Context | None = None) -> Polylines:
    """Isolines of a vertex ScalarField, or the stripes (α ≡ phase mod 360°) of a StripePattern.

    Ordered, connected polylines with the face and barycentric coordinates of every point.
    A value exactly equal to an isovalue counts as above it (symbolic perturbation): lines
    through vertices are not broken into degenerate pieces. Scalar isolines keep larger values
    on their left.
    field: per-vertex (or per-corner) scalar field
    stripes: stripe pattern (alternative to field)
    mesh: the mesh, when the field carries none
    values: explicit isovalues (field units)
    count: evenly spaced isovalues strictly inside the range (10 when nothing is given)
    spacing: isovalues offset + k·spacing inside the range
    offset: origin of the spacing levels
    phase: stripe phase of the isolines in degrees (0 = the stripes, 180 = midway between)
    """
    ctx = ctx or Context()
    if (field is None) == (stripes is None):
        raise NodeError("field.isolines: connect exactly one of field (ScalarField) and "
                        "stripes (StripePattern)")
    src = field if field is not None else stripes
    mesh = mesh if mesh is not None else getattr(src, "mesh", None)
    V, F = mesh_arrays(mesh, "field.isolines")
    try:
        conn = he.connectivity(F, V.shape[0])
    except he.MeshTopologyError as exc:
        raise NodeError(f"field.isolines: {exc}") from None
    if stripes is not None:
        alpha = np.asarray(stripes.alpha, dtype=np.float64)
        if alpha.shape != F.shape:
            raise NodeError(f"field.isolines: the stripe pattern has {alpha.shape[0]} faces, "
                            f"the mesh {F.shape[0]}")
        lines = ik.stripe_isolines(V, F, alpha, stripes.fork, stripes.alpha_end,
                                   offset=np.deg2rad(phase))
        ctx.progress(1.0)
        return ik.to_polylines(lines, mesh, "stripes")
    f = _values(field, "field").astype(np.float64)
    loc = getattr(field, "location", "vertex")
    if not np.all(np.isfinite(f)):
        raise NodeError("field.isolines: the field has non-finite values")
    if values is not None and spacing is not None:
        raise NodeError("field.isolines: give values or spacing, not both")
    try:
        if values is not None:
            lv = ik.levels_for(f, values=values)
        elif spacing is not None:
            if not spacing > 0:
                raise NodeError(f"field.isolines: spacing must be > 0, got {spacing}")
            lv = ik.levels_for(f, spacing=spacing, offset=offset)
        else:
            lv = ik.levels_for(f, count=count or 10)
    except ValueError as exc:
        raise NodeError(f"field.isolines: {exc}") from None
    if loc == "corner" or (f.ndim == 2 and f.shape == F.shape):
        fa = f.reshape(F.shape)
        lines = ik.isolines_from_halfedge_values(V, F, fa, fa[:, [1, 2, 0]], levels=lv,
                                                 conn=conn, orient=True)
    else:
        f = f.reshape(-1)
        if f.size != V.shape[0] or loc not in ("vertex", None):
            raise NodeError(f"field.isolines: needs a per-vertex (or per-corner) field; got "
                            f"{f.size} values at {loc!r} for {V.shape[0]} vertices")
        fa = f[F]
        lines = ik.isolines_from_halfedge_values(V, F, fa, fa[:, [1, 2, 0]], levels=lv,
                                                 conn=conn, orient=True)
    ctx.progress(1.0)
    return ik.to_polylines(lines, mesh, getattr(field, "name", "") or "isolines")


# -- textures --------------------------------------------------------------------------------------
@node("field.texture", version=1, reads=("image",))
def texture(mesh: Mesh, *, letter: str = "S", image: str = "",
            axis: Literal["fit", "x", "y", "z"] = "fit",
            fit: Literal["contain", "stretch"] = "contain",
            scale: Annotated[float, Range(0.01, 10.0)] = 0.8,
            center: list = None,
            falloff: Annotated[float, Range(0.0, 1.0)] = 0.05,
            invert: bool = False, front_only: bool = False,
            resolution: Annotated[int, Range(16, 4096)] = 256,
            ctx: Context | None = None) -> ScalarField:
    """A letter or a greyscale image projected onto the mesh: per-vertex values in [0, 1].

    mesh: the surface to texture
    letter: character(s) drawn with DejaVu Sans Bold (used when no image is given)
    image: greyscale/colour image file (PNG); its luminance is the value (white = 1)
    axis: projection direction: fit (best-fit plane), x, y (seen from -y) or z (from above)
    fit: contain (keep the picture's aspect ratio inside the mesh bounds) or stretch
    scale: size of the picture as a fraction of the projected mesh bounds
    center: [cu, cv] picture centre as fractions of the projected bounds (default [0.5, 0.5])
    falloff: width of the smooth edge as a fraction of the picture height (0: hard edge)
    invert: 1 - value for images (dark strokes on white paper become 1)
    front_only: zero on vertices facing away from the projection direction
    resolution: raster pixels along the letter's longer side
    """
    ctx = ctx or Context()
    try:
        if image:
            try:
                path = ctx.resolve_path(image)
            except PermissionError as e:
                raise NodeError(str(e)) from None
            raster = tex.image_raster(path, falloff=falloff, invert=invert)
            label = f"texture {image}"
        else:
            raster = tex.letter_raster(letter, resolution=resolution, falloff=falloff)
            label = f"texture {letter}"
        c = (0.5, 0.5) if center is None else tuple(float(x) for x in center)
        if len(c) != 2:
            raise ValueError(f"center must be [cu, cv], got {center!r}")
        ctx.progress(0.5, "sampling")
        values, frame = tex.texture_values(mesh.vertices, mesh.faces, raster, axis=axis,
                                           fit=fit, scale=scale, center=c,
                                           front_only=front_only)
    except ValueError as e:
        raise NodeError(f"field.texture: {e}") from None
    if values.max(initial=0.0) <= 0.0:
        ctx.warn("field.texture: the picture misses the mesh (all values 0); check axis, "
                 "scale and center")
    return ScalarField(values, "vertex", mesh, name=label)
