"""Node wrappers: ``field.direction``, ``field.stripes``, ``field.isolines``.

Registered through the entry point ``stripes = "fabflow.nodes.field.stripe_nodes"``. The kernels
live in :mod:`.direction`, :mod:`.stripes` and :mod:`.isolines`; these wrappers check the
input, convert port types and turn kernel failures into :class:`NodeError` messages.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np

from fabflow.engine import Context, NodeError, Range, node
from fabflow.nodes.geometry import halfedge as he
from fabflow.nodes.types import Mesh, Polylines, ScalarField, VectorField

from . import direction as dk
from . import isolines as ik
from . import stripes as sk
from .nodes import mesh_arrays
from .types import DirectionField, StripePattern

__all__ = ["direction", "stripes", "isolines"]


def _frames(V, F, what: str) -> he.VertexFrames:
    try:
        return he.vertex_frames(V, F)
    except he.MeshTopologyError as exc:
        raise NodeError(f"{what}: {exc}") from None


def _values(x: Any, what: str) -> np.ndarray:
    """An array from an ndarray, list or field-like object with ``.values``."""
    v = getattr(x, "values", x)
    try:
        return np.asarray(v)
    except Exception as exc:  # pragma: no cover - exotic inputs
        raise NodeError(f"{what}: cannot read it as an array ({exc})") from None


@node("field.direction", version=1)
def direction(mesh: Mesh, vectors: VectorField = None, guidance: Any = None,
              weights: ScalarField = None, tensors: Any = None, *,
              n: Annotated[int, Range(1, 4)] = 2,
              alignment: Annotated[float, Range(0.0, 1.0)] = 0.5,
              lambda_t: float | None = None,
              tensor_weight: Literal["anisotropy", "squared", "none"] = "anisotropy",
              tensor_direction: Literal["first", "max_abs"] = "first",
              ctx: Context = None) -> DirectionField:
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
    V, F = mesh_arrays(mesh, "field.direction")
    if n not in (1, 2, 4):
        raise NodeError(f"field.direction: n must be 1, 2 or 4, got {n}")
    given = [x is not None for x in (vectors, guidance, tensors)]
    if sum(given) > 1:
        raise NodeError("field.direction: give at most one of vectors, guidance and tensors")
    frames = _frames(V, F, "field.direction")
    if frames.nonmanifold:
        ctx.warn(f"field.direction: {frames.nonmanifold} non-manifold vertices; the field is "
                 "only consistent within each fan of faces around them")
    nv, m = V.shape[0], F.shape[0]
    w = None
    if weights is not None:
        w = _values(weights, "weights").astype(np.float64).reshape(-1)
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise NodeError("field.direction: weights must be finite and >= 0")
    q = None
    ctx.progress(0.05, "guidance")
    try:
        if vectors is not None:
            vals = _values(vectors, "vectors").astype(np.float64)
            loc = getattr(vectors, "location", None)
            if vals.ndim != 2 or vals.shape[1] != 3 or vals.shape[0] not in (nv, m):
                raise NodeError(f"field.direction: vectors must be ({nv}, 3) per vertex or "
                                f"({m}, 3) per face, got {vals.shape}")
            q = dk.guidance_from_vectors(V, F, vals, w, n, frames,
                                         loc if loc in ("vertex", "face") else None)
        elif guidance is not None:
            q = _values(guidance, "guidance").astype(np.complex128).reshape(-1)
            if q.size != nv:
                raise NodeError(f"field.direction: guidance must have one complex value per "
                                f"vertex ({nv}), got {q.size}")
            if w is not None:
                if w.size != nv:
                    raise NodeError(f"field.direction: weights must have {nv} values")
                mag = np.abs(q)
                q = np.where(mag > 0, q / np.where(mag > 0, mag, 1), 0) * w
        elif tensors is not None:
            T = _values(tensors, "tensors").astype(np.float64)
            q = dk.guidance_from_tensors(V, F, T, n, tensor_weight, tensor_direction, frames)
            if w is not None:
                if w.size != nv:
                    raise NodeError(f"field.direction: weights must have {nv} values")
                mag = np.abs(q)
                q = np.where(mag > 0, q / np.where(mag > 0, mag, 1), 0) * w
    except ValueError as exc:
        raise NodeError(f"field.direction: {exc}") from None
    if q is not None:
        if not np.all(np.isfinite(q)):
            raise NodeError("field.direction: the guidance has non-finite values")
        if not np.any(np.abs(q) > 0):
            raise NodeError("field.direction: the guidance is zero everywhere (zero vectors, "
                            "zero weights or isotropic tensors); remove it for the smoothest "
                            "field")
    ctx.progress(0.2, "solving")
    try:
        res = dk.direction_field(V, F, n, q, alignment=alignment, lambda_t=lambda_t,
                                 frames=frames)
    except ValueError as exc:
        raise NodeError(f"field.direction: {exc}") from None
    ctx.progress(1.0)
    return DirectionField(z=res.z, n=n, e1=frames.e1, normal=frames.normal,
                          singular_faces=res.singular_faces, singular_index=res.singular_index,
                          magnitude=res.magnitude, eigenvalue=res.eigenvalue,
                          lambda_t=res.lambda_t, mesh=mesh, name="direction")


def _line_field_in_frames(field: DirectionField, frames: he.VertexFrames,
                          ctx: Context) -> np.ndarray:
    """The field as a unit line field X² in ``frames`` (converted through 3D if needed)."""
    z = np.asarray(field.z, dtype=np.complex128).reshape(-1)
    nv = frames.e1.shape[0]
    if z.size != nv:
        raise NodeError(f"field.stripes: the direction field has {z.size} values for a mesh "
                        f"of {nv} vertices")
    if field.n not in (1, 2, 4):
        raise NodeError(f"field.stripes: unsupported direction field n = {field.n}")
    if field.n == 4:
        ctx.warn("field.stripes: a cross field (n = 4) was given; its representative direction "
                 "family is used as the line field")
    same = (np.shape(field.e1) == frames.e1.shape
            and np.allclose(field.e1, frames.e1, atol=1e-9))
    if same:
        return sk.line_field_from(z, field.n)
    X = field.to_vectors()
    c = he.frame_components(X, frames)
    mag = np.abs(c)
    return np.where(mag > 0, (c / np.where(mag > 0, mag, 1)) ** 2, 0)


@node("field.stripes", version=1)
def stripes(field: DirectionField, frequency_field: ScalarField = None, mesh: Mesh = None, *,
            frequency: float | None = None, spacing: float | None = None,
            rotate: Annotated[float, Range(-180.0, 180.0)] = 0.0,
            ctx: Context = None) -> StripePattern:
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
    if field is None:
        raise NodeError("field.stripes: connect a DirectionField")
    mesh = mesh if mesh is not None else field.mesh
    V, F = mesh_arrays(mesh, "field.stripes")
    nv = V.shape[0]
    if frequency_field is not None:
        freq = _values(frequency_field, "frequency_field").astype(np.float64).reshape(-1)
        if freq.size != nv:
            raise NodeError(f"field.stripes: frequency_field has {freq.size} values for {nv} "
                            "vertices (it must be a per-vertex field)")
    elif frequency is not None:
        freq = np.full(nv, float(frequency))
    elif spacing is not None:
        if not spacing > 0:
            raise NodeError(f"field.stripes: spacing must be > 0 metres, got {spacing}")
        freq = np.full(nv, 1.0 / float(spacing))
    else:
        raise NodeError("field.stripes: give a frequency (stripes per metre), a spacing "
                        "(metres) or a frequency_field")
    if not np.all(np.isfinite(freq)) or np.any(freq <= 0):
        raise NodeError("field.stripes: the frequency must be finite and > 0 everywhere "
                        f"(min {np.nanmin(freq):g} stripes per metre)")
    frames = _frames(V, F, "field.stripes")
    z2 = _line_field_in_frames(field, frames, ctx)
    if not np.any(np.abs(z2) > 0):
        raise NodeError("field.stripes: the line field is zero everywhere")
    ctx.progress(0.1, "stripe energy")
    try:
        res = sk.stripe_pattern(V, F, z2, freq, rotate_deg=rotate, frames=frames)
    except ValueError as exc:
        raise NodeError(f"field.stripes: {exc}") from None
    if res.max_phase_step > np.pi / 2:
        ctx.warn(f"field.stripes: the phase advances up to {res.max_phase_step:.2f} rad along "
                 "one edge (more than π/2, fewer than 4 edges per stripe): refine the mesh or "
                 "lower the frequency")
    fd = DirectionField(z=res.z2, n=2, e1=frames.e1, normal=frames.normal,
                        singular_faces=res.singular_faces,
                        singular_index=he.face_indices(res.z2, frames, 2)[res.singular_faces],
                        mesh=mesh, name="line field")
    fork = np.zeros(F.shape[0], np.int64)
    fork[res.branch_faces] = res.branch_index
    ctx.progress(1.0)
    return StripePattern(alpha=res.alpha, alpha_end=res.alpha_end, psi=res.psi, fork=fork,
                         branch_faces=res.branch_faces, singular_faces=res.singular_faces,
                         field=fd, frequency=res.frequency, rotate=float(rotate),
                         eigenvalue=res.eigenvalue, mesh=mesh, name="stripes")


@node("field.isolines", version=1)
def isolines(field: ScalarField = None, stripes: StripePattern = None, mesh: Mesh = None, *,
             values: list | None = None, count: Annotated[int, Range(0, 100000)] = 0,
             spacing: float | None = None, offset: float = 0.0,
             phase: float = 0.0, ctx: Context = None) -> Polylines:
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
