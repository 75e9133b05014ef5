"""Node wrappers of the frame domain (registered through the fabflow.nodes entry point).

Analysis, fabrication checks, optimization, collapse load and report of FrameForm frames
(FrameForm II). The FrameForm I pipeline nodes live in their own module.
"""

from __future__ import annotations

from typing import Annotated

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
