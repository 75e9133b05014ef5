"""Collapse load of a linearly analysed frame: the load factor λ on the design load at which
the frame first fails, by criterion.

``criterion="combined"`` (default; :mod:`strength`, :mod:`buckling`), λ is the smallest of

- ``yield``: first yield by von Mises at the outer fibre of either end of any bar, axial plus
  bending stress with the compression members' moments amplified by 1/(1 − N_c/N_cr) (the
  amplification grows with the load, so λ solves the nonlinear condition; torsion counted);
- ``member_buckling``: Euler buckling of a bar, N_c = N_cr = π² E I/(K l)²;
- ``global_buckling``: the lowest positive eigenvalue of (K + λ K_g) φ = 0 (the whole frame).

``criterion="axial"`` is the thesis's (eq. 4.11-4.12) and fabflow's former value: axial stress
alone, ``λ = min_b limit_b/|σ_b|``, limit σ_yield in tension, min(σ_yield, σ_cr) in compression.
Both are always computed and reported (``factor_axial``, ``load_axial``); ``criterion`` picks
which one ``load``/``factor``/``mode``/``bar_factors`` are.

Member buckling uses ``σ_cr = π² E I_ref/(a_ref (K l)²)`` with ``a_ref = a_max`` for straight
bars and the bar's own area for continuous segments (the optimizer's buckling limit; equal to the
bar's own section once straight bars are at a_max). The collapse load is ``λ · |F|`` with ``|F|``
the magnitude of the resultant applied force (the sum of nodal force magnitudes when the loads
are self-balanced); a unit from ``frame.unit_loads`` carries ``attrs['design_load_N']``, the
magnitude of the user's load on the whole structure, and its collapse load is ``λ`` times that.
A criterion that cannot fail (no stress, no compression) has λ = inf; when every one is inf the
mode is "none".
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fabflow.nodes.errors import KernelError

from .analysis import analyze, solve_frame
from .buckling import GlobalBuckling, global_buckling
from .strength import StressState, combined_stress, member_buckling_factors, yield_factors
from .types import Frame

__all__ = ["Collapse", "collapse_load", "CRITERIA", "FrameStrength", "frame_strength"]

CRITERIA = ("combined", "axial")


@dataclasses.dataclass
class Collapse:
    """load: collapse load (N) by ``criterion``; factor: its λ; critical_bar: the first bar to
    fail (-1 for global buckling or none); mode: "yield", "member_buckling", "global_buckling"
    (criterion combined) or "yield", "buckling" (axial), "none"; bar_factors: (b,) λ per bar
    of the criterion (inf for bars that cannot fail); criterion: "combined" or "axial";
    factor_yield, factor_member_buckling, factor_global_buckling: λ of each combined criterion;
    factor_axial, load_axial, mode_axial: the axial-only (thesis) values, always reported."""

    load: float
    factor: float
    critical_bar: int
    mode: str
    bar_factors: np.ndarray
    criterion: str = "combined"
    factor_yield: float = float("inf")
    factor_member_buckling: float = float("inf")
    factor_global_buckling: float = float("inf")
    factor_axial: float = float("inf")
    load_axial: float = float("inf")
    mode_axial: str = "none"


def _magnitude(frame: Frame) -> float:
    F = frame.load_vector[:, :3]
    mag = float(np.linalg.norm(F.sum(axis=0)))
    if mag < 1e-9 * max(np.abs(F).sum(), 1e-300):
        mag = float(np.linalg.norm(F, axis=1).sum())
    ref = frame.attrs.get("design_load_N")
    if ref is not None and float(ref) > 0:  # frame.unit_loads: the whole structure's load
        mag = float(ref)
    return mag


@dataclasses.dataclass
class FrameStrength:
    """The combined criteria of a frame at its design load: ``stress`` (the bars' own sections,
    N_c/N_cr with the buckling section a_ref), ``buckling`` (the same with a_ref: σ_cr),
    ``yield_ratio`` (b,) max over both ends of σ_vm/σ_y, ``buckling_ratio`` (b,) N_c/N_cr,
    ``axial_stress`` (b,) N/A, ``glob`` the global buckling result."""

    stress: StressState
    buckling: StressState
    yield_ratio: np.ndarray
    buckling_ratio: np.ndarray
    axial_stress: np.ndarray
    glob: GlobalBuckling


def frame_strength(frame: Frame, a_ref: np.ndarray | None = None, K: float = 1.2,
                   sol=None, global_stability: bool = True) -> FrameStrength:
    """Solve ``frame`` (unless ``sol`` is given) and evaluate the combined criteria."""
    sol = solve_frame(frame) if sol is None else sol
    a_ref = frame.area if a_ref is None else np.asarray(a_ref, float)
    st = combined_stress(frame, sol, K=K)
    st_ref = combined_stress(frame, sol, a_ref=a_ref, K=K)
    st.sigma_cr, st.phi = st_ref.sigma_cr, st_ref.phi  # N_c/N_cr with the buckling section
    with np.errstate(divide="ignore", invalid="ignore"):
        st.amp = np.where(st.phi < 1, 1.0 / (1.0 - st.phi), np.inf)
    with np.errstate(invalid="ignore"):  # past N_cr: inf × 0 where a bar has no moment
        sig = np.abs(st.sigma_N)[:, None] + st.amp[:, None] * st.sigma_M
        st.sigma = np.where(np.isfinite(sig), sig, np.inf)
        st.von_mises = np.sqrt(st.sigma**2 + 3 * st.tau**2)
    gb = (global_buckling(frame, sol=sol) if global_stability else
          GlobalBuckling(float("nan"), float("nan"), np.zeros((frame.n_nodes, 6)), 0, "skipped"))
    return FrameStrength(st, st_ref, st.von_mises.max(axis=1) / frame.material["sigma_yield"],
                         st_ref.phi, st.sigma_N, gb)


def _axial(frame: Frame, scr: np.ndarray) -> tuple[np.ndarray, int, str]:
    sig = analyze(frame).axial_stress
    sy = frame.material["sigma_yield"]
    lim = np.where(sig >= 0, sy, np.minimum(sy, scr))
    with np.errstate(divide="ignore"):
        fac = np.where(np.abs(sig) > 0, lim / np.where(np.abs(sig) > 0, np.abs(sig), 1.0),
                       np.inf)
    b = int(np.argmin(fac))
    if not np.isfinite(fac[b]):  # no axial stress anywhere (e.g. pure bending of one bar)
        return fac, -1, "none"
    return fac, b, "yield" if (sig[b] >= 0 or sy <= scr[b]) else "buckling"


def collapse_load(frame: Frame, a_max: float | None = None, K: float = 1.2,
                  criterion: str = "combined") -> Collapse:
    """The collapse load of ``frame`` under its loads (see the module docstring)."""
    if criterion not in CRITERIA:
        raise KernelError(f"frame.collapse_load: unknown criterion {criterion!r}: use one of "
                          f"{', '.join(CRITERIA)}")
    if frame.loads is None or not np.any(frame.loads):
        raise KernelError("the collapse load needs a design load: give the frame nodal loads")
    amax = float(a_max) if a_max else float(frame.area.max())
    a_ref = np.where(frame.straight, amax, frame.area)
    mag = _magnitude(frame)
    fs = frame_strength(frame, a_ref, K)
    fac_ax, b_ax, mode_ax = _axial(frame, np.real(fs.buckling.sigma_cr))
    lam_ax = float(fac_ax[b_ax]) if b_ax >= 0 else float("inf")
    fy = yield_factors(fs.stress, frame.material["sigma_yield"]).min(axis=1)
    fm = member_buckling_factors(fs.buckling)
    gb = fs.glob
    per_bar = np.minimum(fy, fm)
    lam = {"yield": float(fy.min()) if len(fy) else np.inf,
           "member_buckling": float(fm.min()) if len(fm) else np.inf,
           "global_buckling": float(gb.factor)}
    extra = dict(factor_yield=lam["yield"], factor_member_buckling=lam["member_buckling"],
                 factor_global_buckling=lam["global_buckling"], factor_axial=lam_ax,
                 load_axial=lam_ax * mag, mode_axial=mode_ax)
    if criterion == "axial":
        return Collapse(lam_ax * mag, lam_ax, b_ax, mode_ax, fac_ax, "axial", **extra)
    mode = min(lam, key=lambda k: lam[k])
    lc = lam[mode]
    if not np.isfinite(lc):
        return Collapse(float("inf"), lc, -1, "none", per_bar, "combined", **extra)
    bar = -1 if mode == "global_buckling" else int(np.argmin(fy if mode == "yield" else fm))
    return Collapse(lc * mag, lc, bar, mode, per_bar, "combined", **extra)
