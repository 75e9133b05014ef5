"""Node wrappers of the frame domain (registered through the fabflow.nodes entry point
``frame = "fabflow.nodes.frame.nodes"``).

FrameForm I pipeline (frame.stripes, frame.decompose, frame.parameterize, frame.initialize,
frame.sequence) and FrameForm II analysis, fabrication checks, optimization, collapse load,
global-to-local unit loads and report. The kernels are plain functions in the sibling modules;
these wrappers convert port types and turn kernel failures into NodeErrors (same messages).
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Literal

import numpy as np

from fabflow.engine import Context, NodeError, Range, Report, node
from fabflow.nodes.field.types import StripePattern
from fabflow.nodes.nodekit import kernel_errors
from fabflow.nodes.types import Mesh, Patch, Polylines, ScalarField

from . import analysis as _analysis
from . import decompose as dk
from . import density as _density
from . import initialize as ik
from . import parameterize as pk
from . import sequence as sk
from . import strength as _strength
from . import stripes as stk
from . import types as T
from . import unit_loads as _ul
from .collapse import Collapse
from .collapse import collapse_load as _collapse
from .fabrication import CheckResult, FabParams, check_report
from .optimize import OptParams, optimize_frame
from .report import frame_report
from .types import (
    Decomposition,
    FabSequence,
    Frame,
    FrameStripes,
    OptHistory,
    UnitParameterization,
    default_material,
)

__all__ = ["analyze", "check", "fab_params", "optimize", "collapse_load", "report", "example",
           "unit_loads", "assemble", "topology", "stripes", "decompose", "parameterize",
           "initialize", "sequence"]

#: rebar grades (diameter in metres; the graphs pick B500B 6 mm for the walls)
GRADES = {"B500A": {"sigma_yield": 500e6}, "B500B": {"sigma_yield": 500e6}}

#: the fabrication bounds' defaults, one definition (FabParams) for frame.check and
#: frame.optimize; the node params below take their defaults from it
FAB = FabParams()
_Degrees = Annotated[float, Range(0.0, 180.0)]
_PlaneDegrees = Annotated[float, Range(0.0, 90.0)]
_NonNegative = Annotated[float, Range(0.0, None)]
_KBuckling = Annotated[float, Range(0.1, None)]


def _report(r: CheckResult) -> Report:
    """A kernel's CheckResult as the engine's Report (same fields)."""
    return Report(title=r.title, figures=r.figures, checks=r.checks, table=r.table)


def fab_params(alpha_bend=FAB.alpha_bend, eps_plane=FAB.eps_plane,
               straight_min=FAB.straight_min, straight_max=FAB.straight_max,
               cont_min=FAB.cont_min, alpha_back=FAB.alpha_back, alpha_forw=FAB.alpha_forw,
               crossing_factor=FAB.crossing_factor, reach_box=FAB.reach_box,
               K_buckling=FAB.K_buckling, tol=FAB.tol) -> FabParams:
    """FabParams from node params (degrees, metres); ``reach_box`` empty/None disables it."""
    rb = None if reach_box is None or len(reach_box) == 0 else tuple(float(x) for x in reach_box)
    if rb is not None and (len(rb) != 3 or min(rb) <= 0):
        raise NodeError(f"reach_box must be three positive sizes in metres, got {reach_box!r}")
    if straight_min >= straight_max:
        raise NodeError(f"straight_min ({straight_min}) must be below straight_max "
                        f"({straight_max})")
    return FabParams(float(alpha_bend), float(eps_plane), float(straight_min),
                     float(straight_max), float(cont_min), float(alpha_back), float(alpha_forw),
                     float(crossing_factor), rb, float(K_buckling), float(tol))


@node("frame.analyze", version=1)
def analyze(frame: Frame, *, ctx: Context | None = None) -> _analysis.FrameAnalysis:
    """Linear 3D frame analysis (Euler-Bernoulli, 6 DOF per node, welded joints).

    frame: the frame with its supports and loads (N, N·m at nodes)
    """
    ctx = ctx or Context()
    if frame.loads is None:
        ctx.warn("frame.analyze: the frame has no loads; every result is zero")
    with kernel_errors():
        return _analysis.analyze(frame)


@node("frame.check", version=4)
def check(frame: Frame, *,
          alpha_bend: _Degrees = FAB.alpha_bend,
          eps_plane: _PlaneDegrees = FAB.eps_plane,
          straight_min: _NonNegative = FAB.straight_min,
          straight_max: _NonNegative = FAB.straight_max,
          cont_min: _NonNegative = FAB.cont_min,
          alpha_back: _Degrees = FAB.alpha_back,
          alpha_forw: _Degrees = FAB.alpha_forw,
          crossing_factor: _NonNegative = FAB.crossing_factor,
          reach_box: list = FAB.reach_box,
          stress: bool = True,
          a_max: Annotated[float, Range(0.0, None)] = 0.0,
          K_buckling: _KBuckling = FAB.K_buckling,
          strength: Literal["combined", "axial"] = "combined",
          safety_factor: Annotated[float, Range(1.0, None)] = 1.0,
          ctx: Context | None = None) -> Report:
    """FrameForm fabrication rules (the optimizer's constraints, same implementation).

    alpha_bend: max bending angle between consecutive continuous-bar segments (deg)
    eps_plane: min angle between the planes (e_ij, e_il) and (e_ij, e_ik) at a bend (deg)
    straight_min: min straight-bar length (m)
    straight_max: max straight-bar length (m)
    cont_min: min continuous-bar segment length (m)
    alpha_back: max insertion angle against the previous continuous segment (deg)
    alpha_forw: max insertion angle against the next continuous segment (deg)
    crossing_factor: non-adjacent bars must be farther apart than this times the diameter sum
    reach_box: robot reach box size per axis (m); [] disables the rule
    stress: also check the strength rules when the frame has loads (yield, member buckling,
        global buckling; see strength)
    a_max: straight-bar area the buckling limit uses (m²); 0: the largest bar area
    K_buckling: effective-length factor of the buckling limit
    strength: combined = von Mises at both bar ends (axial + bending amplified in compression
        members, torsion) + Euler member buckling + global elastic buckling; axial = the
        thesis's |σ_axial| < σ_yield and Euler buckling only
    safety_factor: the strength rules hold at this multiple of the design load (1: at the
        design load; 1.5: passes exactly when frame.collapse_load is at least 1.5)
    """
    ctx = ctx or Context()
    prm = fab_params(alpha_bend, eps_plane, straight_min, straight_max, cont_min, alpha_back,
                     alpha_forw, crossing_factor, reach_box, K_buckling)
    with kernel_errors():
        rep = check_report(frame, prm, stress=stress, a_max=a_max or None, strength=strength,
                           safety_factor=safety_factor)
    if not rep.figures["fabricable"]:
        ctx.warn("frame.check: not fabricable: " + rep.violated())
    return _report(rep)




@dataclasses.dataclass
class Optimized:
    """frame: the optimized, cleaned-up frame (small straight bars removed, the rest at a_max,
    coloured by stress ratio, removed bars in ``attrs['removed_bars']``); initial: the input
    frame coloured by stress ratio; report: fabricability and figures (``figures['fabricable']``
    False when constraints remain violated); history: objective and violation per iteration."""

    frame: Frame
    initial: Frame
    report: Report
    history: OptHistory


@node("frame.optimize", version=10)
def optimize(frame: Frame, target: Mesh = None, art_field: ScalarField = None, *,
             w_s_to_w: Annotated[float, Range(0.0, None)] = 1.0,
             alpha: Annotated[float, Range(0.0, None)] = 1.0,
             w_sparse: Annotated[float, Range(0.0, None)] = 0.1,
             gamma: Annotated[float, Range(1.0, None)] = 3.0,
             w_target: Annotated[float, Range(0.0, None)] = 1.0,
             w_reg_length: Annotated[float, Range(0.0, None)] = 1.0,
             w_reg_sine: Annotated[float, Range(0.0, None)] = 3.0,
             w_reg_cosine: Annotated[float, Range(0.0, None)] = 1.0,
             tau: Annotated[float, Range(1.0, None)] = 5.0,
             w_art: Annotated[float, Range(0.0, None)] = 0.0,
             art_sigma: Annotated[float, Range(0.0, None)] = 0.0,
             art_mode: Literal["attract", "density"] = "attract",
             art_gain: Annotated[float, Range(0.0, None)] = 0.5,
             art_bars: Literal["straight", "all"] = "straight",
             letter_keep_density: Annotated[float, Range(0.0, 1.0)] = 0.15,
             a_max: Annotated[float, Range(0.0, None)] = 0.0,
             move_limit: Annotated[float, Range(1e-6, None)] = 0.01,
             surface_tol: Annotated[float, Range(0.0, None)] = 0.0,
             area_threshold: Annotated[float, Range(0.0, 1.0)] = 0.1,
             fixed_topology: bool = False,
             stress: bool = True,
             strength: Literal["combined", "axial"] = "combined",
             global_buckling: bool = True,
             stress_screen: Annotated[float, Range(0.0, None)] = 0.5,
             load_factor: Annotated[float, Range(0.0, None)] = 1.0,
             keep_collapse: bool = False,
             vanishing: bool = True,
             whole_target: Annotated[float, Range(0.0, None)] = 0.0,
             interface_tol: Annotated[float, Range(0.0, None)] = 0.01,
             crossing_near: Annotated[float, Range(0.0, None)] = 0.01,
             crossing_repartition: Annotated[int, Range(0, 100)] = 8,
             crossing_lbfgs_min: Annotated[float, Range(0.0, None)] = 0.1,
             max_iter: Annotated[int, Range(1, None)] = 150,
             tol: Annotated[float, Range(0.0, None)] = 1e-6,
             outer_iterations: Annotated[int, Range(1, 20)] = 1,
             alpha_bend: _Degrees = FAB.alpha_bend,
             eps_plane: _PlaneDegrees = FAB.eps_plane,
             straight_min: _NonNegative = FAB.straight_min,
             straight_max: _NonNegative = FAB.straight_max,
             cont_min: _NonNegative = FAB.cont_min,
             alpha_back: _Degrees = FAB.alpha_back,
             alpha_forw: _Degrees = FAB.alpha_forw,
             crossing_factor: _NonNegative = FAB.crossing_factor,
             reach_box: list = FAB.reach_box,
             K_buckling: _KBuckling = FAB.K_buckling,
             ctx: Context | None = None) -> Optimized:
    """Fabrication-aware shape and topology optimization with IPOPT (FrameForm II).

    frame: initial frame with supports and loads
    target: target surface (target-matching term and the artistic field's mesh)
    art_field: per-vertex scalar s on the target mesh (artistic target, with w_art > 0)
    w_s_to_w: weight of volume/V0 + alpha compliance/C0
    alpha: compliance weight inside the strength-to-weight term
    w_sparse: weight of the approximate-L0 sparsity term on straight-bar areas
    gamma: sparsity exponent ((a²)^(1/gamma))
    w_target: weight of the squared distance of nodes to the target's tangent planes
    w_reg_length: weight of ½((|e| − |e0|)/|e0|)² over bars
    w_reg_sine: weight of sin²(β − β0) along continuous bars
    w_reg_cosine: weight of (1 + cos β')^tau along continuous bars
    tau: exponent of the cosine regularity term
    w_art: weight of the artistic attraction term (nodes rewarded for sitting where the
        art field, smoothed by a Gaussian art_sigma wide, is high)
    art_sigma: width of the artistic field's smoothing kernel (m); 0: the mean bar length
    art_mode: attract: nodes rewarded for sitting where the smoothed field is high; density:
        the straight-bar density (length per area, Gaussian art_sigma wide) asked to reach
        (1 + art_gain × field) × the initial density, so the letter gathers straight bars and
        the rest of the frame keeps its density (frame.letter_density measures it)
    art_gain: density mode: the density asked for where the field is 1, over the initial, − 1
    art_bars: density mode: the bars the density counts: straight (what frame.letter_density
        measures) or all (every bar, continuous and straight: what a person sees of the rebar)
    letter_keep_density: density mode with free topology: after the shape, straight bars
        outside the letter (field < 0.05) are removed while the frame stays connected, holds
        1.02 x load_factor and keeps this fraction of the straight-bar density at every
        candidate (0: as many as the strength allows)
    a_max: largest straight-bar area (m²); 0: the largest straight-bar area of the input
    move_limit: max node displacement per coordinate (m)
    surface_tol: with a target: max distance of every free node from the target's tangent
        plane at its nearest point (m), so nodes slide along the surface; 0: off
    area_threshold: straight bars below this fraction of a_max are removed afterwards
    fixed_topology: keep every straight bar (shape only); free topology runs IPOPT on the
        straight-bar areas at the initial geometry first, then on the shape of the kept bars
    stress: constrain the strength (see strength) at load_factor × the design load
    strength: combined = von Mises at both bar ends (axial + bending amplified in compression
        members, torsion) and Euler member buckling; axial = the thesis's |σ_axial| < σ_yield
        and Euler buckling
    global_buckling: combined: also keep the global elastic buckling factor ≥ load_factor
    stress_screen: per-bar stress rows for bars above this initial ratio (all bars are also
        covered by one KS aggregate row)
    load_factor: the stress bounds hold at this multiple of the design load
    keep_collapse: also keep the collapse load at least at the initial frame's (+2%)
    vanishing: free topology: a straight bar's stress rows are (a/a_max)·g ≤ 0, so a bar on
        its way out need not meet them (without it no straight bar can be thinned away)
    whole_target: units of a decomposed structure (from frame.size_rebar): the rows hold at
        the unit's initial factor × whole_target / the whole's factor, so that the whole keeps
        about whole_target (e.g. the safety factor) while bars go; 0: off
    interface_tol: units from frame.unit_loads: the force the neighbours answer a change of
        the cut nodes' displacements with stays below this fraction of the largest interface
        force (0: off; frozen interface forces alone let the reassembled structure's collapse
        load fall)
    crossing_near: crossing candidates whose initial gap is below 2√3·min(move_limit, this)
        (m) get a row each, the farther ones share one KS row (cheap with large move limits)
    crossing_repartition: with far pairs in the KS row: at most this many times per IPOPT run,
        when one of them comes within half the near gap, the rows are chosen again at that
        iterate and IPOPT continues warm (0: the rows chosen at the start hold for the run)
    crossing_lbfgs_min: with far pairs in the KS row (move_limit above crossing_near): the
        least initial curvature of IPOPT's L-BFGS in the scaled variables (0: IPOPT's 1e-8),
        which keeps its steps from spanning several cm of the move box
    max_iter: IPOPT iteration limit (per stage with free topology)
    tol: IPOPT convergence tolerance
    outer_iterations: IPOPT runs, recomputing the target tangent planes in between
    alpha_bend: max bending angle (deg), as frame.check
    eps_plane: min angle between the planes at a bend (deg), as frame.check
    straight_min: min straight-bar length (m), as frame.check
    straight_max: max straight-bar length (m), as frame.check
    cont_min: min continuous-bar segment length (m), as frame.check
    alpha_back: max insertion angle, previous segment (deg), as frame.check
    alpha_forw: max insertion angle, next segment (deg), as frame.check
    crossing_factor: crossing clearance factor on the diameter sum, as frame.check
    reach_box: robot reach box size per axis (m), as frame.check
    K_buckling: effective-length factor of the buckling limit
    """
    ctx = ctx or Context()
    prm = fab_params(alpha_bend, eps_plane, straight_min, straight_max, cont_min, alpha_back,
                     alpha_forw, crossing_factor, reach_box, K_buckling)
    op = OptParams(w_s_to_w=w_s_to_w, alpha=alpha, w_sparse=w_sparse, gamma=gamma,
                   w_target=w_target, w_reg_length=w_reg_length, w_reg_sine=w_reg_sine,
                   w_reg_cosine=w_reg_cosine, tau=tau, w_art=w_art, art_sigma=art_sigma,
                   art_mode=art_mode, art_gain=art_gain, art_bars=art_bars,
                   letter_keep_density=letter_keep_density,
                   a_max=a_max or None, move_limit=move_limit, surface_tol=surface_tol,
                   area_threshold=area_threshold,
                   fixed_topology=fixed_topology, stress=stress, strength=strength,
                   global_buckling=global_buckling, stress_screen=stress_screen,
                   load_factor=load_factor, keep_collapse=keep_collapse,
                   vanishing=vanishing, whole_target=whole_target,
                   interface_tol=interface_tol, crossing_near=crossing_near,
                   crossing_repartition=int(crossing_repartition),
                   crossing_lbfgs_min=crossing_lbfgs_min,
                   max_iter=int(max_iter), tol=tol,
                   outer_iterations=int(outer_iterations), fab=prm)
    field = None if art_field is None else np.asarray(art_field.values, float)
    if field is not None and art_field.location != "vertex":
        raise NodeError("art_field must be a per-vertex scalar field on the target mesh")
    ctx.progress(0.0, "optimizing")
    with kernel_errors():
        res = optimize_frame(frame, op, target, field, cancel=ctx.cancelled,
                             progress=lambda t: ctx.progress(t, "optimizing"))
    ctx.check_cancelled()  # IPOPT stops at the next iteration when the run is cancelled
    rep = res.report
    if res.status not in (0, 1):
        ctx.warn(f"frame.optimize: IPOPT stopped: {res.message} (status {res.status}); the "
                 f"{'last feasible' if rep.figures.get('last_feasible_used') else 'final'} "
                 f"design is kept")
    if not rep.figures.get("fabricable", False):
        ctx.warn("frame.optimize: the optimized frame is NOT fabricable; violated: "
                 + rep.violated())
    with kernel_errors():
        init = _strength.coloured(frame)
    return Optimized(res.frame, init, _report(rep),
                     OptHistory.from_records(res.history, frame.name))


@node("frame.collapse_load", version=2)
def collapse_load(frame: Frame, *, a_max: Annotated[float, Range(0.0, None)] = 0.0,
                  K_buckling: _KBuckling = FAB.K_buckling,
                  criterion: Literal["combined", "axial"] = "combined",
                  ctx: Context | None = None) -> Collapse:
    """Load at which the frame first fails, by criterion (linear analysis, scaled loads):
    combined = the first of von Mises yield at a bar end (axial + bending with the compression
    members' moments amplified, + torsion), Euler member buckling and global elastic buckling
    (K + λ K_g); axial = the thesis's axial stress alone. Both are reported (factor_axial,
    load_axial beside factor_yield, factor_member_buckling, factor_global_buckling).

    a_max: straight-bar area of the buckling limit (m²); 0: the largest bar area
    K_buckling: effective-length factor
    criterion: which criterion load, factor, mode and bar_factors are (combined or axial)
    """
    with kernel_errors():
        return _collapse(frame, a_max or None, K_buckling, criterion)


@dataclasses.dataclass
class LetterDensity:
    """report: the density ratio optimized/initial inside and outside the letter, their
    quotient and the correlation of the texture with log(ratio); ratio: that ratio per vertex
    of the field's mesh (1 where the initial frame has no straight bars nearby)."""

    report: Report
    ratio: ScalarField


@node("frame.letter_density", version=2)
def letter_density(initial: Frame, optimized: Frame, field: ScalarField, *,
                   sigma: Annotated[float, Range(1e-4, None)] = 0.05,
                   inside: Annotated[float, Range(0.0, 1.0)] = 0.5,
                   outside: Annotated[float, Range(0.0, 1.0)] = 0.05,
                   ctx: Context | None = None) -> LetterDensity:
    """How a letter shows in the optimized frame's straight-bar density (the issue's measure:
    the ratio optimized / initial inside the letter over outside, ``contrast``, and
    ``pearson_log_ratio``), and as built (``built_contrast``, ``built_pearson``: the share of
    the wall every bar covers at its real diameter, inside over outside, as a person sees it).

    initial: the frame before optimization (lists map over units)
    optimized: the optimized frame
    field: the letter as a per-vertex field on the surface (field.texture)
    sigma: width of the Gaussian density kernel (m), about one bar spacing
    inside: texture above this counts as inside the letter
    outside: texture below this counts as outside
    """
    if field.location != "vertex" or field.mesh is None:
        raise NodeError("frame.letter_density: field must be a per-vertex field with its mesh "
                        "(field.texture's output)")
    V = np.asarray(field.mesh.vertices, float)
    with kernel_errors():
        m = _density.letter_density_metrics(V, field.values, initial, optimized, sigma=sigma,
                                            inside=inside, outside=outside)
        m.update(_density.built_metrics(V, field.mesh.faces, field.values, initial, optimized,
                                        sigma=sigma, inside=inside, outside=outside))
        ratio = _density.density_ratio(V, initial, optimized, sigma)[0]
    ok = np.isfinite(ratio)
    rep = Report(title=f"frame.letter_density ({field.name or 'field'})", figures=m,
                 checks={"contrast_1.3": {"passed": m["contrast"] >= 1.3,
                                          "value": m["contrast"]},
                         "pearson_0.5": {"passed": m["pearson_log_ratio"] >= 0.5,
                                         "value": m["pearson_log_ratio"]}})
    return LetterDensity(rep, ScalarField(np.where(ok, ratio, 1.0), "vertex", field.mesh,
                                          "straight-bar density optimized / initial"))


@node("frame.report", version=3)
def report(initial: Frame, optimized: Frame = None, optimization: Report = None, *,
           a_max: Annotated[float, Range(0.0, None)] = 0.0,
           reach_box: list = FAB.reach_box,
           ctx: Context | None = None) -> Report:
    """Weight, bar counts, max stress ratio, compliance and collapse load before/after,
    constraint violations by kind, IPOPT iterations and time.

    initial: the frame before optimization
    optimized: the frame after optimization
    optimization: frame.optimize's report (IPOPT figures)
    a_max: straight-bar area of the buckling limit; 0: from the optimization or the frames
    reach_box: robot reach box size per axis (m), as frame.check; [] disables the rule
    """
    prm = fab_params(reach_box=reach_box)
    with kernel_errors():
        return _report(frame_report(initial, optimized,
                                    None if optimization is None else optimization.figures,
                                    prm, a_max or None))


@node("frame.example", version=1)
def example(*, shape: Literal["stool_unit", "grid", "cantilever", "l_frame", "portal"]
            = "stool_unit",
            n_cont: Annotated[int, Range(2, 50)] = 5,
            n_straight: Annotated[int, Range(1, 100)] = 10,
            load: Annotated[float, Range(0.0, None)] = 500.0,
            jitter: Annotated[float, Range(0.0, 0.01)] = 0.0,
            seed: int = 0,
            ctx: Context | None = None) -> Frame:
    """Generated test frames: a stool-like unit on a cylinder patch (n_cont continuous bars,
    n_straight straight bars per gap, staggered), a small grid, a cantilever, an L-frame, a
    fixed-base portal.

    shape: which frame
    n_cont: continuous bars (stool_unit; rows of the grid)
    n_straight: straight bars per gap (stool_unit; columns of the grid)
    load: total load (N)
    jitter: random node perturbation (m) to make the unit irregular
    """
    if shape == "stool_unit":
        return T.stool_unit(n_cont, n_straight, load=load, jitter=jitter, seed=seed)
    if shape == "grid":
        return T.grid_frame(n_straight, n_cont, load=load)
    if shape == "cantilever":
        return T.cantilever(tip_load=(0, 0, -load, 0, 0, 0))
    if shape == "l_frame":
        return T.l_frame(P=load)
    return T.portal(H=load)


# ---------------------------------------------------------------------------------------------
# global to local: frame.unit_loads, frame.assemble
@dataclasses.dataclass
class UnitLoads:
    """units: one frame per unit with its handed-over loads (user-load share plus the forces and
    moments of its neighbours at the cut nodes) and supports, ready for frame.optimize (lists
    map over units); whole: the assembled structure under the user's load, coloured by stress
    ratio; report: merged nodes, connectors, interface forces and the per-unit check that a unit
    alone reproduces the whole structure's bar forces."""

    units: list[Frame]
    whole: Frame
    report: Report


_Side = Literal["highest", "lowest"]
_Axis = Literal["x", "y", "z"]


@node("frame.unit_loads", version=3)
def unit_loads(units: list[Frame], *, force: list = (0.0, 0.0, -1500.0),
               load_at: _Side = "highest", load_axis: _Axis = "z",
               load_tol: Annotated[float, Range(0.0, None)] = 0.01,
               support: Literal["frame", "lowest", "highest"] = "frame",
               support_axis: _Axis = "z",
               support_tol: Annotated[float, Range(0.0, None)] = 0.03,
               merge_tol: Annotated[float, Range(0.0, None)] = 1e-3,
               zip_tol: Annotated[float, Range(0.0, None)] = 0.02,
               max_error: Annotated[float, Range(0.0, None)] = 1e-6,
               ctx: Context | None = None) -> UnitLoads:
    """Global to local: analyse the whole structure assembled from its units under the user's
    load and hand each unit the forces and moments its neighbours exert along the cuts
    (see fabflow.nodes.frame.unit_loads).

    units: the unit frames (frame.initialize mapped over units)
    force: total force [fx, fy, fz] (N), spread equally over the loaded nodes
    load_at: the loaded nodes are the highest or lowest along load_axis (within load_tol)
    load_axis: axis of the loaded side (z: the top ring; x: a wall's side)
    load_tol: loaded nodes lie within this distance of the extreme coordinate (m)
    support: frame (nodes supported in every unit containing them, within support_tol of the
        whole's lowest side along support_axis) or the lowest/highest nodes along support_axis
        within support_tol (e.g. a cantilever wall's side)
    support_axis: axis of the supported side (support lowest/highest)
    support_tol: supported nodes lie within this distance of the extreme coordinate (m)
    merge_tol: nodes of different units closer than this are one node (m)
    zip_tol: unmatched chain ends on a cut are joined by a connector bar to the nearest chain
        end of another unit within this distance (m)
    max_error: largest relative bar-force difference between a unit alone and the whole
        structure before the node fails
    """
    ctx = ctx or Context()
    units = list(units or [])
    if not units:
        raise NodeError("frame.unit_loads: no unit frames given (connect frame.initialize)")
    ctx.progress(0.0, "analysing the whole structure")
    with kernel_errors():
        res = _ul.unit_loads(units, force, load_at=load_at, load_axis=load_axis,
                             load_tol=load_tol, support=support, support_axis=support_axis,
                             support_tol=support_tol, merge_tol=merge_tol, zip_tol=zip_tol)
    fig = res.report.figures
    if fig["connectors"]:
        ctx.warn(f"frame.unit_loads: {fig['connectors']} chain ends on cuts had no partner "
                 f"within merge_tol; joined by connector bars (zip_tol {zip_tol} m)")
    if len(units) > 1 and fig["merged_nodes"] == 0 and fig["connectors"] == 0:
        ctx.warn("frame.unit_loads: the units share no nodes: every unit is analysed on its own "
                 "supports (raise merge_tol/zip_tol if they should touch)")
    if fig["max_bar_force_rel_error"] > max_error:
        raise NodeError(f"frame.unit_loads: a unit analysed alone differs from the whole "
                        f"structure by {fig['max_bar_force_rel_error']:.3g} (relative bar force,"
                        f" above max_error {max_error:g}); check the units' supports")
    ctx.progress(1.0)
    return UnitLoads(res.units, res.whole, _report(res.report))


@node("frame.assemble", version=2)
def assemble(units: list[Frame], *,
             merge_tol: Annotated[float, Range(0.0, None)] = 1e-3,
             zip_tol: Annotated[float, Range(0.0, None)] = 0.02,
             support: Literal["frame", "lowest", "highest"] = "frame",
             support_axis: _Axis = "z",
             support_tol: Annotated[float, Range(0.0, None)] = 0.03,
             ctx: Context | None = None) -> Frame:
    """The whole structure from (optimized) unit frames with the user's load of
    frame.unit_loads (attrs user_loads), e.g. for its collapse load after optimization.

    units: unit frames from frame.unit_loads or frame.optimize
    merge_tol: nodes of different units closer than this are one node (m)
    zip_tol: connector bars join unmatched chain ends within this distance (m)
    support: frame (supported in every unit containing the node) or lowest/highest nodes
    support_axis: axis of the supported side (support lowest/highest)
    support_tol: supported nodes within this distance of the extreme coordinate (m)
    """
    units = list(units or [])
    if not units:
        raise NodeError("frame.assemble: no unit frames given")
    with kernel_errors():
        W = _ul.reassemble(units, merge_tol=merge_tol, zip_tol=zip_tol, support=support,
                           support_axis=support_axis, support_tol=support_tol)
        return _strength.coloured(W)


@dataclasses.dataclass
class SizedUnits:
    """units: the unit frames with the chosen rebar diameters; report: the whole structure's
    governing collapse factor before/after, the diameters and whether the safety factor holds."""

    units: list[Frame]
    report: Report


def _dict_rows(records: list[dict]) -> list[list]:
    """A report table from records: a header row of their keys, then one row per record."""
    if not records:
        return []
    keys = list(records[0])
    return [keys] + [[r.get(k, "") for k in keys] for r in records]


@node("frame.size_rebar", version=2)
def size_rebar(units: list[Frame], *, force: list = (0.0, 0.0, -1500.0),
               safety_factor: Annotated[float, Range(0.0, None)] = 1.5,
               diameters: list = (0.006, 0.008, 0.010, 0.012, 0.014, 0.016),
               per_unit: bool = True,
               load_at: _Side = "highest", load_axis: _Axis = "z",
               support: Literal["frame", "lowest", "highest"] = "frame",
               support_axis: _Axis = "z",
               clearance_slack: Annotated[float, Range(0.0, None)] = 0.005,
               ctx: Context | None = None) -> SizedUnits:
    """Smallest available rebar diameter per unit so that the whole structure's governing
    collapse load factor (frame.collapse_load's default criterion) reaches the safety factor
    (see fabflow.nodes.frame.sizing: uniform bisection over the list, then unit by unit one
    size down while the whole still holds; unchanged when the initial frame holds).

    units: the unit frames (frame.initialize mapped over units)
    force: total design force [fx, fy, fz] (N), as frame.unit_loads
    safety_factor: required collapse load / design load
    diameters: available rebar diameters (m), e.g. B500B 6-16 mm; only sizes at least the
        current one are used
    per_unit: after the uniform size, try one size down unit by unit
    load_at: loaded side, as frame.unit_loads
    load_axis: axis of the loaded side, as frame.unit_loads
    support: supports of the whole, as frame.unit_loads
    support_axis: axis of the supported side, as frame.unit_loads
    clearance_slack: a diameter is admissible for a unit only if its grid keeps the crossing
        rule's clearance c(d1 + d2) at it within this shortfall (m; the shape optimization
        restores a few mm): larger sizes are not used there
    """
    from . import sizing as _sz

    ctx = ctx or Context()
    units = list(units or [])
    if not units:
        raise NodeError("frame.size_rebar: no unit frames given (connect frame.initialize)")
    try:
        ds = [float(d) for d in diameters]
    except (TypeError, ValueError):
        raise NodeError(f"frame.size_rebar: diameters must be a list of metres, got "
                        f"{diameters!r}") from None
    if not ds or min(ds) <= 0 or max(ds) > 0.05:
        raise NodeError(f"frame.size_rebar: diameters must be positive metres below 0.05 (e.g."
                        f" [0.006, 0.008]), got {ds}")
    ctx.progress(0.0, "sizing rebar")
    with kernel_errors():
        s = _sz.choose_diameters(units, force, safety_factor=safety_factor, diameters=ds,
                                 per_unit=per_unit,
                                 unit_kwargs={"load_at": load_at, "load_axis": load_axis,
                                              "support": support,
                                              "support_axis": support_axis},
                                 clearance_slack=clearance_slack)
    if not s.holds:
        ctx.warn(f"frame.size_rebar: {s.message}")
    fig = {"safety_factor": s.safety_factor, "factor_before": s.factor_before,
           "mode_before": s.mode_before, "factor_after": s.factor_after,
           "mode_after": s.mode_after, "holds": s.holds,
           "diameters_mm": [round(d * 1e3, 3) for d in s.diameters],
           "weight_before_kg": float(sum(u.weight() for u in units)),
           "weight_after_kg": float(sum(u.weight() for u in s.units)),
           "evaluations": len(s.evaluations), "message": s.message,
           "clearance_cap_mm": [None if c is None else round(c * 1e3, 3)
                                for c in s.admissible_max],
           "clearance_shortfall_mm": s.clearance_deficit_mm}
    checks = {"safety_factor": {"passed": s.holds, "value": s.factor_after,
                                "limit": s.safety_factor}}
    return SizedUnits(s.units, _report(CheckResult("frame.size_rebar", fig, checks,
                                                   _dict_rows(s.evaluations))))


@dataclasses.dataclass
class PrunedUnits:
    """units: the unit frames without the straight bars the whole does not need; report:
    bars removed per unit, weight saved, the whole's collapse factor before/after."""

    units: list[Frame]
    report: Report


@node("frame.prune", version=1)
def prune(units: list[Frame], *, enabled: bool = True,
          safety_factor: Annotated[float, Range(0.0, None)] = 1.5,
          support: Literal["frame", "lowest", "highest"] = "frame",
          support_axis: _Axis = "z",
          ctx: Context | None = None) -> PrunedUnits:
    """Remove the least-used straight bars while the reassembled whole keeps a governing
    collapse factor of at least the safety factor (or its own, when already short) and every
    part stays held (see fabflow.nodes.frame.prune: bisection on the number removed).

    units: unit frames from frame.unit_loads or frame.optimize
    enabled: false: the units pass through unchanged
    safety_factor: required collapse load / design load of the whole
    support: supports of the whole, as frame.assemble
    support_axis: axis of the supported side, as frame.assemble
    """
    from . import prune as _pr

    units = list(units or [])
    if not units:
        raise NodeError("frame.prune: no unit frames given")
    if not enabled:
        fig = {"enabled": False, "removed_bars": 0, "removed_per_unit": [0] * len(units)}
        return PrunedUnits(units, _report(CheckResult("frame.prune", fig, {}, [])))
    with kernel_errors():
        p = _pr.prune_straight_bars(units, safety_factor=safety_factor,
                                    reassemble_kwargs={"support": support,
                                                       "support_axis": support_axis})
    fig = p.figures()
    checks = {"collapse_factor": {"passed": bool(p.factor_after >= p.required),
                                  "value": p.factor_after, "limit": p.required}}
    return PrunedUnits(p.units, _report(CheckResult("frame.prune", fig, checks,
                                                    _dict_rows(p.trials))))


@dataclasses.dataclass
class TopologyUnits:
    """units: the unit frames without the straight bars the optimization on the whole removed;
    report: bars removed per unit and per pass, weight saved, the whole's collapse factor
    before/after, IPOPT's figures per pass."""

    units: list[Frame]
    report: Report


@node("frame.topology", version=1)
def topology(units: list[Frame], *, enabled: bool = True,
             force: list = (0.0, 0.0, -1500.0),
             safety_factor: Annotated[float, Range(0.0, None)] = 1.5,
             w_sparse: Annotated[float, Range(0.0, None)] = 3.0,
             gamma: Annotated[float, Range(1.0, None)] = 3.0,
             passes: Annotated[int, Range(1, 20)] = 3,
             max_iter: Annotated[int, Range(1, None)] = 80,
             area_threshold: Annotated[float, Range(0.0, 1.0)] = 0.1,
             stress_screen: Annotated[float, Range(0.0, None)] = 0.97,
             load_at: _Side = "highest", load_axis: _Axis = "z",
             support: Literal["frame", "lowest", "highest"] = "frame",
             support_axis: _Axis = "z",
             ctx: Context | None = None) -> TopologyUnits:
    """Topology by the optimization on the whole structure: IPOPT on every unit's straight-bar
    areas at once on the reassembled whole (nodes fixed; the thesis's objective with w_sparse
    and gamma; the whole's combined stress rows at the safety factor, vanishing form), the bars
    below area_threshold removed and the fewest put back with which the whole's governing
    collapse factor holds; repeated on the kept bars (see fabflow.nodes.frame.topology). The
    units then go to frame.unit_loads and frame.optimize with fixed topology (shape).

    units: unit frames (frame.size_rebar or frame.initialize)
    enabled: false: the units pass through unchanged
    force: total design force [fx, fy, fz] (N), as frame.unit_loads
    safety_factor: required collapse load / design load of the whole (its own factor when
        already short)
    w_sparse: weight of the approximate L0 term (thesis, Table 4.1: 2.5-4.4)
    gamma: its exponent parameter (thesis: 3)
    passes: at most this many IPOPT runs, each on the bars the previous one kept
    max_iter: IPOPT iterations per pass
    area_threshold: bars below this fraction of their area are removed
    stress_screen: per-bar stress rows for bars above this initial ratio, a KS row for the rest
    load_at: loaded side, as frame.unit_loads
    load_axis: axis of the loaded side, as frame.unit_loads
    support: supports of the whole, as frame.unit_loads
    support_axis: axis of the supported side, as frame.unit_loads
    """
    from . import topology as _tp

    ctx = ctx or Context()
    units = list(units or [])
    if not units:
        raise NodeError("frame.topology: no unit frames given")
    if not enabled:
        fig = {"enabled": False, "removed_bars": 0, "removed_per_unit": [0] * len(units)}
        return TopologyUnits(units, _report(CheckResult("frame.topology", fig, {}, [])))
    prm = OptParams(w_sparse=float(w_sparse), gamma=float(gamma), max_iter=int(max_iter),
                    area_threshold=float(area_threshold), stress_screen=float(stress_screen))
    ctx.progress(0.0, "topology on the whole")
    with kernel_errors():
        r = _tp.whole_topology(units, force=force, load_at=load_at, load_axis=load_axis,
                               support=support, support_axis=support_axis,
                               safety_factor=safety_factor, params=prm, passes=int(passes),
                               cancel=ctx.cancelled,
                               progress=lambda t: ctx.progress(t, "topology on the whole"))
    ctx.check_cancelled()
    capped = [p["pass"] for p in r.passes if p["ipopt_status"] not in (0, 1)]
    if capped:
        ctx.warn(f"frame.topology: IPOPT did not converge in pass(es) {capped} (status "
                 f"{[p['ipopt_status'] for p in r.passes if p['pass'] in capped]}); their "
                 "removals are checked on the whole all the same")
    fig = {**r.figures(), "passes": len(r.passes),
           "ipopt_iterations": [p["ipopt_iterations"] for p in r.passes],
           "ipopt_status": [p["ipopt_status"] for p in r.passes],
           "removed_per_pass": [p["removed"] for p in r.passes], "time_s": r.time_s}
    checks = {"collapse_factor": {"passed": bool(r.factor_after >= r.required * (1 - 1e-9)),
                                  "value": r.factor_after, "limit": r.required}}
    rows = [{k: v for k, v in p.items() if k != "ipopt_message"} for p in r.passes]
    return TopologyUnits(r.units, _report(CheckResult("frame.topology", fig, checks,
                                                      _dict_rows(rows))))


# ---------------------------------------------------------------------------------------------
# FrameForm I pipeline: frame.stripes, frame.decompose, frame.parameterize, frame.initialize,
# frame.sequence
@dataclasses.dataclass
class StripesOut:
    """stripes: everything the later steps need (picture: both stripe families); continuous /
    straight: the two stripe patterns; density: continuous-bar stripes per metre."""

    stripes: FrameStripes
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
            ctx: Context | None = None) -> StripesOut:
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
    layout: Decomposition


@node("frame.decompose", version=1)
def decompose(stripes: FrameStripes, *, seeds: list = None, families: list = None,
              mode: Literal["seeds", "auto"] = "seeds",
              seed_tol: Annotated[float, Range(0.0, None)] = 0.02,
              reach_box: list = FAB.reach_box,
              head_angle: Annotated[float, Range(1.0, 90.0)] = 75.0,
              head_length: Annotated[float, Range(0.0, None)] = 0.15,
              head_clearance: Annotated[float, Range(0.0, None)] = 0.005,
              max_cuts: Annotated[int, Range(1, 32)] = 8,
              trace: Literal["streamline", "isoline"] = "streamline",
              ctx: Context | None = None) -> DecomposeOut:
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
    with kernel_errors():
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
                 ctx: Context | None = None) -> UnitParameterization:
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
    with kernel_errors():
        try:
            return pk.parameterize(unit, corners=corners or None, zipper=zipper,
                                   straight_min=straight_min, cont_min=cont_min, n_u=n_u, n_v=n_v,
                                   name=f"{unit.mesh.name or 'unit'}")
        except pk.ParameterizeError as e:
            raise NodeError(f"frame.parameterize: {e}") from None


@node("frame.initialize", version=2)
def initialize(param: UnitParameterization, *,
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
               ctx: Context | None = None) -> Frame:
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
def sequence(frame: Frame, *, ctx: Context | None = None) -> FabSequence:
    """Fabrication order of one unit as JSON: the first continuous bar pre-bent by hand, then
    each next bar attached through straight bars, bottom-most first, with the operations per
    node (move, align, bend, align_insertion, insert, clamp, cross_weld, cut, move_on).

    frame: an initialized (or optimized) frame of one unit (lists map over units)
    """
    try:
        return sk.fabrication_sequence(frame)
    except ValueError as e:
        raise NodeError(f"frame.sequence: {e}") from None
