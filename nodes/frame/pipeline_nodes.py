"""Node wrappers of the FrameForm I pipeline: frame.stripes, frame.decompose,
frame.parameterize, frame.initialize, frame.sequence (frame.check lives in :mod:`.nodes`).

Entry point: ``frame_pipeline = "fabflow.nodes.frame.pipeline_nodes"``. The kernels are plain
functions in :mod:`.stripes`, :mod:`.decompose`, :mod:`.parameterize`, :mod:`.initialize` and
:mod:`.sequence`; these wrappers convert port types and turn kernel failures into NodeErrors.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Literal

import numpy as np

from fabflow.engine import Context, NodeError, Range, node
from fabflow.nodes.field.stripe_types import StripePattern
from fabflow.nodes.types import Mesh, Patch, Polylines, ScalarField

from . import decompose as dk
from . import initialize as ik
from . import parameterize as pk
from . import sequence as sk
from . import stripes as stk
from .types import Frame, default_material

__all__ = ["stripes", "decompose", "parameterize", "initialize", "sequence"]

#: rebar grades (diameter in metres; the graphs pick B500B 6 mm for the walls)
GRADES = {"B500A": {"sigma_yield": 500e6}, "B500B": {"sigma_yield": 500e6}}


@dataclasses.dataclass
class StripesOut:
    """stripes: everything the later steps need (picture: both stripe families); continuous /
    straight: the two stripe patterns; density: continuous-bar stripes per metre."""

    stripes: stk.FrameStripes
    continuous: StripePattern
    straight: StripePattern
    density: ScalarField


@node("frame.stripes", version=1)
def stripes(mesh: Mesh, tensors: np.ndarray, stress: ScalarField = None, *,
            principal: Literal["first", "second", "max_abs"] = "first",
            alignment: Annotated[float, Range(0.0, 1.0)] = 0.5,
            straight_min: Annotated[float, Range(1e-4, None)] = 0.028,
            straight_max: Annotated[float, Range(1e-4, None)] = 0.105,
            cont_min: Annotated[float, Range(1e-4, None)] = 0.015,
            margin: Annotated[float, Range(0.0, 0.45)] = 0.15,
            stress_quantile: Annotated[float, Range(0.5, 1.0)] = 0.98,
            ctx: Context = None) -> StripesOut:
    """Stress-aligned continuous-bar direction field and two stripe patterns (FrameForm I).

    mesh: the loaded surface
    tensors: per-vertex stress tensors (n, 3, 3) world (fem.shell's stress_tensors)
    stress: per-vertex stress magnitude for the density (default: von Mises of the tensors);
        e.g. fem.shell's von_mises or envelope
    principal: the principal stress the continuous bars follow: first (σ1), second (σ2) or
        max_abs (the larger in magnitude)
    alignment: field.direction's trade-off, 0 smoothest ... 1 the guidance itself
    straight_min: shortest straight bar (m): the densest continuous-bar spacing
    straight_max: longest straight bar (m): the sparsest continuous-bar spacing
    cont_min: shortest continuous-bar segment (m): straight bars at least twice this apart
    margin: fraction kept inside the bounds for the spacing targets
    stress_quantile: stress quantile that counts as the peak (robust to singular points)
    """
    ctx = ctx or Context()
    T = np.asarray(getattr(tensors, "values", tensors), float)
    s = None if stress is None else np.asarray(stress.values, float).reshape(-1)
    if s is not None and s.size != mesh.n_vertices:
        raise NodeError(f"frame.stripes: stress has {s.size} values for {mesh.n_vertices} "
                        "vertices (connect a per-vertex field such as fem.shell.von_mises)")
    if straight_min >= straight_max:
        raise NodeError("frame.stripes: straight_min must be below straight_max")
    try:
        b = stk.spacing_bounds(straight_min, straight_max, cont_min, margin)
        ctx.progress(0.1, "direction field and stripes")
        out = stk.frame_stripes(mesh, T, s, principal=principal, alignment=alignment,
                                bounds=b, quantile=stress_quantile)
    except ValueError as e:
        raise NodeError(f"frame.stripes: {e}") from None
    ctx.progress(1.0)
    dens = ScalarField(out.density_cont, "vertex", mesh, "continuous-bar density (1/m)")
    return StripesOut(out, out.continuous, out.straight, dens)


@dataclasses.dataclass
class DecomposeOut:
    """units: one Patch per fabricable unit (attrs: stripe data, cut vertices, corners);
    cuts: the cut polylines; layout: the whole surface coloured by unit (picture)."""

    units: list[Patch]
    cuts: Polylines
    layout: dk.Decomposition


@node("frame.decompose", version=1)
def decompose(stripes: stk.FrameStripes, *, seeds: list = None, families: list = None,
              mode: Literal["seeds", "auto"] = "seeds",
              seed_tol: Annotated[float, Range(0.0, None)] = 0.02,
              reach_box: list = (1.0, 1.0, 1.0),
              head_angle: Annotated[float, Range(1.0, 90.0)] = 75.0,
              head_length: Annotated[float, Range(0.0, None)] = 0.15,
              head_clearance: Annotated[float, Range(0.0, None)] = 0.005,
              max_cuts: Annotated[int, Range(1, 32)] = 8,
              trace: Literal["streamline", "isoline"] = "streamline",
              ctx: Context = None) -> DecomposeOut:
    """Cut the surface into fabricable units along stripe isolines.

    stripes: frame.stripes' bundle
    seeds: 3D points [[x, y, z], ...]; from each a cut runs along the stripes both ways until
        the boundary or an earlier cut (in the order given); none: one unit (mode seeds)
    families: per seed, straight (cut along the straight bars, across the continuous ones;
        default) or continuous (along the continuous bars)
    mode: seeds (the given seeds) or auto (cuts until every unit fits reach_box and passes the
        simplified head-collision test; see fabflow.nodes.frame.decompose)
    seed_tol: largest distance of a seed from the surface (m)
    reach_box: robot reach box per unit, metres per axis (auto mode)
    head_angle: largest angle between a unit's normals and its approach direction (auto)
    head_length: length of the head along the approach direction (auto, ray test)
    head_clearance: ray start offset from the surface (auto)
    max_cuts: most cuts the auto mode tries
    trace: streamline (follow the stripes' direction face by face; never stops at a fork) or
        isoline (the stripe isoline nearest the seed, at phase 0 or 180°; a fork is an error)
    """
    ctx = ctx or Context()
    try:
        if mode == "auto":
            rb = None if not reach_box else [float(x) for x in reach_box]
            units, cuts, dec, _ = dk.auto_decompose(
                stripes, reach_box=rb, head_angle=head_angle, head_length=head_length,
                head_clearance=head_clearance, max_cuts=max_cuts)
        else:
            S = np.asarray(seeds if seeds else [], float)
            if S.size and (S.ndim != 2 or S.shape[1] != 3):
                raise NodeError("frame.decompose: seeds must be a list of [x, y, z] points "
                                f"(metres), got shape {S.shape}")
            units, cuts, dec = dk.decompose(stripes, S.reshape(-1, 3), families or None,
                                            seed_tol=seed_tol, method=trace)
    except dk.DecomposeError as e:
        raise NodeError(f"frame.decompose: {e}") from None
    for u in units:
        ext = np.ptp(u.mesh.vertices, axis=0)
        if reach_box and np.any(ext > np.asarray(reach_box, float)):
            ctx.warn(f"frame.decompose: unit {u.index} measures "
                     f"{np.round(ext, 3).tolist()} m, beyond the reach box {list(reach_box)}")
    ctx.progress(1.0)
    return DecomposeOut(units, dk.cuts_polylines(cuts, stripes.mesh), dec)


@node("frame.parameterize", version=1)
def parameterize(unit: Patch, *, corners: list = None, zipper: bool = True,
                 straight_min: Annotated[float, Range(1e-4, None)] = 0.028,
                 cont_min: Annotated[float, Range(1e-4, None)] = 0.015,
                 n_u: Annotated[int, Range(0, 1000)] = 0,
                 n_v: Annotated[int, Range(0, 1000)] = 0,
                 ctx: Context = None) -> pk.UnitParameterization:
    """Two Poisson parameterizations of one unit (u: continuous bars, v: straight bars).

    unit: a unit from frame.decompose (lists map over units)
    corners: four boundary points [[x, y, z] x4] splitting the boundary into segments
        (default: cut ends and sharp corners, else the four sharpest turns)
    zipper: Dirichlet values along cut segments shared with neighbouring units so that bars
        meet at the same points of the cut
    straight_min: process minimum spacing of continuous bars (m)
    cont_min: process minimum node distance along a bar (m); straight bars at least twice
    n_u: number of gaps between continuous bars (0: from the stripe density)
    n_v: number of straight-bar spacings along the bars (0: from the stripe density)
    """
    try:
        return pk.parameterize(unit, corners=corners or None, zipper=zipper,
                               straight_min=straight_min, cont_min=cont_min, n_u=n_u, n_v=n_v,
                               name=f"{unit.mesh.name or 'unit'}")
    except pk.ParameterizeError as e:
        raise NodeError(f"frame.parameterize: {e}") from None


@node("frame.initialize", version=1)
def initialize(param: pk.UnitParameterization, *,
               straight_min: Annotated[float, Range(1e-4, None)] = 0.028,
               straight_max: Annotated[float, Range(1e-4, None)] = 0.105,
               cont_min: Annotated[float, Range(1e-4, None)] = 0.015,
               branching: bool = True,
               branch_depth: Annotated[int, Range(0, 6)] = 3,
               max_segment: Annotated[float, Range(0.0, None)] = 0.06,
               support_tol: Annotated[float, Range(0.0, None)] = 0.03,
               grade: Literal["B500A", "B500B"] = "B500A",
               diameter: Annotated[float, Range(1e-4, 0.05)] = 4.5e-3,
               E: Annotated[float, Range(1.0, None)] = 210e9,
               nu: Annotated[float, Range(-0.99, 0.4999)] = 0.3,
               G: Annotated[float, Range(0.0, None)] = 0.0,
               sigma_yield: Annotated[float, Range(0.0, None)] = 500e6,
               density: Annotated[float, Range(0.0, None)] = 7850.0,
               load: list = None,
               ctx: Context = None) -> Frame:
    """Initial frame of one unit: continuous bars (with branches) and staggered straight bars.

    param: frame.parameterize's result (lists map over units)
    straight_min: shortest straight bar (m)
    straight_max: longest straight bar (m)
    cont_min: shortest continuous-bar segment (m)
    branching: add branching continuous bars where neighbouring bars drift apart
    branch_depth: how many times gaps may be halved by branches
    max_segment: longest continuous-bar segment before a bend node is added (m)
    support_tol: nodes within this height of the unit's lowest node are supports (m)
    grade: rebar grade (B500A default; the wall graphs use B500B, 6 mm)
    diameter: bar diameter (m)
    E: Young's modulus (Pa)
    nu: Poisson's ratio
    G: shear modulus (Pa); 0: E / (2 (1 + nu)) ≈ 81 GPa (the thesis's 150 GPa is inconsistent)
    sigma_yield: yield stress (Pa)
    density: steel density (kg/m³)
    load: optional total force [fx, fy, fz] (N) spread over the unit's highest nodes
    """
    ctx = ctx or Context()
    if straight_min >= straight_max:
        raise NodeError("frame.initialize: straight_min must be below straight_max")
    mat = default_material(E, nu, G or None, sigma_yield, density)
    mat["grade"] = grade
    prm = ik.InitParams(straight_min=straight_min, straight_max=straight_max,
                        cont_min=cont_min, branching=branching, branch_depth=branch_depth,
                        max_segment=max_segment or 1e9, support_tol=support_tol,
                        diameter=diameter)
    try:
        fr = ik.initialize(param, prm, material=mat, load=load or None)
    except ValueError as e:
        raise NodeError(f"frame.initialize: {e}") from None
    figs = fr.attrs.get("figures", {})
    if not figs.get("fabricable", True):
        ctx.warn(f"frame.initialize: {param.name}: {figs.get('violations')} fabrication-rule "
                 "violations in the initial frame (highlighted red in its picture)")
    return fr


@node("frame.sequence", version=1)
def sequence(frame: Frame, *, ctx: Context = None) -> sk.FabSequence:
    """Fabrication order of one unit as JSON: the first continuous bar pre-bent by hand, then
    each next bar attached through straight bars, bottom-most first, with the operations per
    node (move, align, bend, align_insertion, insert, clamp, cross_weld, cut, move_on).

    frame: an initialized (or optimized) frame of one unit (lists map over units)
    """
    try:
        return sk.fabrication_sequence(frame)
    except ValueError as e:
        raise NodeError(f"frame.sequence: {e}") from None
