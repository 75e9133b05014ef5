"""Node wrappers of the frame domain (registered through the fabflow.nodes entry point).

Analysis, fabrication checks, optimization, collapse load and report of FrameForm frames
(FrameForm II). The FrameForm I pipeline nodes live in their own module.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fabflow.engine import Context, NodeError, Range, node
from fabflow.engine.types import Report
from fabflow.nodes.types import Mesh, ScalarField

from . import analysis as _analysis
from .fabrication import FabParams, check_report
from .types import Frame

__all__ = ["analyze", "check", "fab_params"]


def fab_params(alpha_bend=60.0, eps_plane=20.0, straight_min=0.028, straight_max=0.105,
               cont_min=0.015, alpha_back=98.0, alpha_forw=105.0, crossing_factor=1.0,
               reach_box=(1.0, 1.0, 1.0), K_buckling=1.2, tol=1e-6) -> FabParams:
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
def analyze(frame: Frame, *, ctx: Context = None) -> _analysis.FrameAnalysis:
    """Linear 3D frame analysis (Euler-Bernoulli, 6 DOF per node, welded joints).

    frame: the frame with its supports and loads (N, N·m at nodes)
    """
    ctx = ctx or Context()
    if frame.loads is None:
        ctx.warn("frame.analyze: the frame has no loads; every result is zero")
    return _analysis.analyze(frame)


@node("frame.check", version=1)
def check(frame: Frame, *,
          alpha_bend: Annotated[float, Range(0.0, 180.0)] = 60.0,
          eps_plane: Annotated[float, Range(0.0, 90.0)] = 20.0,
          straight_min: Annotated[float, Range(0.0, None)] = 0.028,
          straight_max: Annotated[float, Range(0.0, None)] = 0.105,
          cont_min: Annotated[float, Range(0.0, None)] = 0.015,
          alpha_back: Annotated[float, Range(0.0, 180.0)] = 98.0,
          alpha_forw: Annotated[float, Range(0.0, 180.0)] = 105.0,
          crossing_factor: Annotated[float, Range(0.0, None)] = 1.0,
          reach_box: list = (1.0, 1.0, 1.0),
          stress: bool = True,
          a_max: Annotated[float, Range(0.0, None)] = 0.0,
          K_buckling: Annotated[float, Range(0.1, None)] = 1.2,
          ctx: Context = None) -> Report:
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
    stress: also check |σ| < σ_yield and Euler buckling when the frame has loads
    a_max: straight-bar area the buckling limit uses (m²); 0: the largest bar area
    K_buckling: effective-length factor of the buckling limit
    """
    prm = fab_params(alpha_bend, eps_plane, straight_min, straight_max, cont_min, alpha_back,
                     alpha_forw, crossing_factor, reach_box, K_buckling)
    rep = check_report(frame, prm, stress=stress, a_max=a_max or None)
    ctx = ctx or Context()
    if not rep.figures["fabricable"]:
        bad = [f"{n} ({c['count']})" for n, c in rep.checks.items() if not c["passed"]]
        ctx.warn("frame.check: not fabricable: " + ", ".join(bad))
    return rep


# Mesh and ScalarField are used by the optimization nodes defined below.
_ = (Mesh, ScalarField)


# ---------------------------------------------------------------------------------------------
import dataclasses as _dc  # noqa: E402

import numpy as _np  # noqa: E402

from .collapse import Collapse  # noqa: E402
from .collapse import collapse_load as _collapse  # noqa: E402
from .types import OptHistory  # noqa: E402


@_dc.dataclass
class Optimized:
    """frame: the optimized, cleaned-up frame (small straight bars removed, the rest at a_max,
    coloured by stress ratio, removed bars in ``attrs['removed_bars']``); initial: the input
    frame coloured by stress ratio; report: fabricability and figures (``figures['fabricable']``
    False when constraints remain violated); history: objective and violation per iteration."""

    frame: Frame
    initial: Frame
    report: Report
    history: OptHistory


@node("frame.optimize", version=2)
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
             a_max: Annotated[float, Range(0.0, None)] = 0.0,
             move_limit: Annotated[float, Range(1e-6, None)] = 0.01,
             area_threshold: Annotated[float, Range(0.0, 1.0)] = 0.1,
             fixed_topology: bool = False,
             stress: bool = True,
             stress_screen: Annotated[float, Range(0.0, None)] = 0.5,
             load_factor: Annotated[float, Range(0.0, None)] = 1.0,
             keep_collapse: bool = False,
             interface_tol: Annotated[float, Range(0.0, None)] = 0.01,
             max_iter: Annotated[int, Range(1, None)] = 150,
             tol: Annotated[float, Range(0.0, None)] = 1e-6,
             outer_iterations: Annotated[int, Range(1, 20)] = 1,
             alpha_bend: Annotated[float, Range(0.0, 180.0)] = 60.0,
             eps_plane: Annotated[float, Range(0.0, 90.0)] = 20.0,
             straight_min: Annotated[float, Range(0.0, None)] = 0.028,
             straight_max: Annotated[float, Range(0.0, None)] = 0.105,
             cont_min: Annotated[float, Range(0.0, None)] = 0.015,
             alpha_back: Annotated[float, Range(0.0, 180.0)] = 98.0,
             alpha_forw: Annotated[float, Range(0.0, 180.0)] = 105.0,
             crossing_factor: Annotated[float, Range(0.0, None)] = 1.0,
             reach_box: list = (1.0, 1.0, 1.0),
             K_buckling: Annotated[float, Range(0.1, None)] = 1.2,
             ctx: Context = None) -> Optimized:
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
    w_art: weight of the artistic attraction term
    a_max: largest straight-bar area (m²); 0: the largest straight-bar area of the input
    move_limit: max node displacement per coordinate (m)
    area_threshold: straight bars below this fraction of a_max are removed afterwards
    fixed_topology: keep every straight bar (shape only)
    stress: constrain |σ| < σ_yield and Euler buckling
    stress_screen: per-bar stress rows for bars above this initial ratio (all bars are also
        covered by one KS aggregate row)
    load_factor: the stress bounds hold at this multiple of the design load
    keep_collapse: also keep the collapse load at least at the initial frame's (+2%)
    interface_tol: units from frame.unit_loads: the force the neighbours answer a change of
        the cut nodes' displacements with stays below this fraction of the largest interface
        force (0: off; frozen interface forces alone let the reassembled structure's collapse
        load fall)
    max_iter: IPOPT iteration limit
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
    from .optimize import OptParams, optimize_frame

    ctx = ctx or Context()
    prm = fab_params(alpha_bend, eps_plane, straight_min, straight_max, cont_min, alpha_back,
                     alpha_forw, crossing_factor, reach_box, K_buckling)
    op = OptParams(w_s_to_w=w_s_to_w, alpha=alpha, w_sparse=w_sparse, gamma=gamma,
                   w_target=w_target, w_reg_length=w_reg_length, w_reg_sine=w_reg_sine,
                   w_reg_cosine=w_reg_cosine, tau=tau, w_art=w_art, a_max=a_max or None,
                   move_limit=move_limit, area_threshold=area_threshold,
                   fixed_topology=fixed_topology, stress=stress, stress_screen=stress_screen,
                   load_factor=load_factor, keep_collapse=keep_collapse,
                   interface_tol=interface_tol, max_iter=int(max_iter), tol=tol,
                   outer_iterations=int(outer_iterations), fab=prm)
    field = None if art_field is None else _np.asarray(art_field.values, float)
    if field is not None and art_field.location != "vertex":
        raise NodeError("art_field must be a per-vertex scalar field on the target mesh")
    ctx.progress(0.0, "optimizing")
    res = optimize_frame(frame, op, target, field, cancel=ctx.cancelled,
                         progress=lambda t: ctx.progress(t, "optimizing"))
    ctx.check_cancelled()  # IPOPT stops at the next iteration when the run is cancelled
    rep = res.report
    if res.status not in (0, 1):
        ctx.warn(f"frame.optimize: IPOPT stopped: {res.message} (status {res.status}); the "
                 f"{'last feasible' if rep.figures.get('last_feasible_used') else 'final'} "
                 f"design is kept")
    if not rep.figures.get("fabricable", False):
        bad = [f"{n} ({c['count']})" for n, c in rep.checks.items() if not c["passed"]]
        ctx.warn("frame.optimize: the optimized frame is NOT fabricable; violated: "
                 + ", ".join(bad))
    try:
        init = _analysis.analyze(frame).frame
    except NodeError:
        init = frame
    return Optimized(res.frame, init, rep, OptHistory.from_records(res.history, frame.name))


@node("frame.collapse_load", version=1)
def collapse_load(frame: Frame, *, a_max: Annotated[float, Range(0.0, None)] = 0.0,
                  K_buckling: Annotated[float, Range(0.1, None)] = 1.2,
                  ctx: Context = None) -> Collapse:
    """Load at which the first bar reaches yield or its Euler buckling limit (linear scaling).

    a_max: straight-bar area of the buckling limit (m²); 0: the largest bar area
    K_buckling: effective-length factor
    """
    return _collapse(frame, a_max or None, K_buckling)


@node("frame.report", version=1)
def report(initial: Frame, optimized: Frame = None, optimization: Report = None, *,
           a_max: Annotated[float, Range(0.0, None)] = 0.0,
           reach_box: list = (1.0, 1.0, 1.0),
           ctx: Context = None) -> Report:
    """Weight, bar counts, max stress ratio, compliance and collapse load before/after,
    constraint violations by kind, IPOPT iterations and time.

    initial: the frame before optimization
    optimized: the frame after optimization
    optimization: frame.optimize's report (IPOPT figures)
    a_max: straight-bar area of the buckling limit; 0: from the optimization or the frames
    reach_box: robot reach box size per axis (m), as frame.check; [] disables the rule
    """
    from .report import frame_report

    return frame_report(initial, optimized, optimization, fab_params(reach_box=reach_box),
                        a_max or None)


@node("frame.example", version=1)
def example(*, shape: Literal["stool_unit", "grid", "cantilever", "l_frame", "portal"]
            = "stool_unit",
            n_cont: Annotated[int, Range(2, 50)] = 5,
            n_straight: Annotated[int, Range(1, 100)] = 10,
            load: Annotated[float, Range(0.0, None)] = 500.0,
            jitter: Annotated[float, Range(0.0, 0.01)] = 0.0,
            seed: int = 0,
            ctx: Context = None) -> Frame:
    """Generated test frames: a stool-like unit on a cylinder patch (n_cont continuous bars,
    n_straight straight bars per gap, staggered), a small grid, a cantilever, an L-frame, a
    fixed-base portal.

    shape: which frame
    n_cont: continuous bars (stool_unit; rows of the grid)
    n_straight: straight bars per gap (stool_unit; columns of the grid)
    load: total load (N)
    jitter: random node perturbation (m) to make the unit irregular
    """
    from . import types as T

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
@_dc.dataclass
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


@node("frame.unit_loads", version=2)
def unit_loads(units: list[Frame], *, force: list = (0.0, 0.0, -1500.0),
               load_at: _Side = "highest", load_axis: _Axis = "z",
               load_tol: Annotated[float, Range(0.0, None)] = 0.01,
               support: Literal["frame", "lowest", "highest"] = "frame",
               support_axis: _Axis = "z",
               support_tol: Annotated[float, Range(0.0, None)] = 0.03,
               merge_tol: Annotated[float, Range(0.0, None)] = 1e-3,
               zip_tol: Annotated[float, Range(0.0, None)] = 0.02,
               max_error: Annotated[float, Range(0.0, None)] = 1e-6,
               ctx: Context = None) -> UnitLoads:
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
    from . import unit_loads as _ul

    ctx = ctx or Context()
    units = list(units or [])
    if not units:
        raise NodeError("frame.unit_loads: no unit frames given (connect frame.initialize)")
    ctx.progress(0.0, "analysing the whole structure")
    res = _ul.unit_loads(units, force, load_at=load_at, load_axis=load_axis, load_tol=load_tol,
                         support=support, support_axis=support_axis, support_tol=support_tol,
                         merge_tol=merge_tol, zip_tol=zip_tol)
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
    return UnitLoads(res.units, res.whole, res.report)


@node("frame.assemble", version=1)
def assemble(units: list[Frame], *,
             merge_tol: Annotated[float, Range(0.0, None)] = 1e-3,
             zip_tol: Annotated[float, Range(0.0, None)] = 0.02,
             support: Literal["frame", "lowest", "highest"] = "frame",
             support_axis: _Axis = "z",
             support_tol: Annotated[float, Range(0.0, None)] = 0.03,
             ctx: Context = None) -> Frame:
    """The whole structure from (optimized) unit frames with the user's load of
    frame.unit_loads (attrs user_loads), e.g. for its collapse load after optimization.

    units: unit frames from frame.unit_loads or frame.optimize
    merge_tol: nodes of different units closer than this are one node (m)
    zip_tol: connector bars join unmatched chain ends within this distance (m)
    support: frame (supported in every unit containing the node) or lowest/highest nodes
    support_axis: axis of the supported side (support lowest/highest)
    support_tol: supported nodes within this distance of the extreme coordinate (m)
    """
    from . import unit_loads as _ul

    units = list(units or [])
    if not units:
        raise NodeError("frame.assemble: no unit frames given")
    W = _ul.reassemble(units, merge_tol=merge_tol, zip_tol=zip_tol, support=support,
                       support_axis=support_axis, support_tol=support_tol)
    try:
        return _analysis.analyze(W).frame
    except NodeError:
        return W
