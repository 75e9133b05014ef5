"""Collapse load of a linearly analysed frame: the load factor at which the first bar reaches
yield or its Euler buckling limit, scaling the design load linearly.

``λ = min_b limit_b / |σ_b|`` with ``limit = σ_yield`` in tension and
``min(σ_yield, σ_cr)`` in compression, ``σ_cr = π² E I_ref / (a_ref (K l)²)`` (the optimizer's
buckling limit: ``a_ref = a_max`` for straight bars, the bar's area for continuous segments).
The collapse load is ``λ · |F|`` with ``|F|`` the magnitude of the resultant applied force (the
sum of nodal force magnitudes when the loads are self-balanced); a unit from ``frame.unit_loads``
carries ``attrs['design_load_N']``, the magnitude of the user's load on the whole structure, and
its collapse load is ``λ`` times that (the structure's load at which this unit's first bar
fails). Only axial stresses count, as in the optimizer's constraints (bending stress is
reported by ``frame.analyze`` as an extra); a frame without any axial stress gets an infinite
collapse load and mode "none".
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fabflow.nodes.errors import KernelError

from .analysis import analyze
from .fabrication import buckling_stress
from .types import Frame

__all__ = ["Collapse", "collapse_load"]


@dataclasses.dataclass
class Collapse:
    """load: collapse load (N); factor: λ; critical_bar: first bar to fail; mode: "yield" or
    "buckling"; bar_factors: (b,) λ per bar (inf for unstressed bars)."""

    load: float
    factor: float
    critical_bar: int
    mode: str
    bar_factors: np.ndarray


def collapse_load(frame: Frame, a_max: float | None = None, K: float = 1.2) -> Collapse:
    if frame.loads is None or not np.any(frame.loads):
        raise KernelError("the collapse load needs a design load: give the frame nodal loads")
    res = analyze(frame)
    sig = res.axial_stress
    sy = frame.material["sigma_yield"]
    amax = float(a_max) if a_max else float(frame.area.max())
    a_ref = np.where(frame.straight, amax, frame.area)
    scr = buckling_stress(frame, frame.nodes, a_ref, K)
    comp_lim = np.minimum(sy, scr)
    lim = np.where(sig >= 0, sy, comp_lim)
    with np.errstate(divide="ignore"):
        fac = np.where(np.abs(sig) > 0, lim / np.abs(sig), np.inf)
    b = int(np.argmin(fac))
    mode = "yield" if (sig[b] >= 0 or sy <= scr[b]) else "buckling"
    F = frame.load_vector[:, :3]
    mag = float(np.linalg.norm(F.sum(axis=0)))
    if mag < 1e-9 * max(np.abs(F).sum(), 1e-300):
        mag = float(np.linalg.norm(F, axis=1).sum())
    ref = frame.attrs.get("design_load_N")
    if ref is not None and float(ref) > 0:  # frame.unit_loads: the whole structure's load
        mag = float(ref)
    lam = float(fac[b])
    if not np.isfinite(lam):  # no axial stress anywhere (e.g. pure bending of one bar)
        return Collapse(float("inf"), lam, -1, "none", fac)
    return Collapse(lam * mag, lam, b, mode, fac)
