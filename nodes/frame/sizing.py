"""Discrete rebar sizing: the smallest available diameter per unit so that the whole structure
holds its design load times a safety factor (issue #13, "designs that hold").

The governing collapse load factor λ of the assembled structure (:func:`collapse.collapse_load`,
its default criterion: combined first yield, member and global buckling) is evaluated on the
whole structure, never on a unit alone (a unit on its own lacks its neighbours' stiffness: its
global buckling factor is far below the whole's). The choice:

1. every unit at the current diameter: if λ ≥ safety_factor, nothing changes;
2. otherwise the smallest diameter d of the list (only sizes at least the current one) with
   λ(all units at d) ≥ safety_factor, found by bisection over the sorted list (λ grows with d:
   bending and buckling resistances grow like d³ and d⁴, the forces of a statically
   indeterminate frame redistribute only mildly);
3. then, unit by unit (the unit whose bars are least stressed first), one size down while the
   whole still holds: a unit that carries little ends thinner than the others.

Clearance (issue #13: 10 mm bars on a grid laid out for 4.5 mm): a diameter is *admissible*
for a unit only if its grid keeps the crossing rule at that diameter — every pair of bars the
rule checks (:func:`fabrication.crossing_pairs`, centre-line distance ≥ c·(d₁ + d₂)) is at most
``clearance_slack`` (default 5 mm, half the optimizer's default 1 cm move limit: two bars
moving 2.5 mm apart each) short of it at the unit's current geometry, so that the shape
optimization can restore it; the other fabrication rules are angles and lengths, independent of
the diameter. Each unit's sizes are capped at its largest admissible one (the steps above choose
among admissible sizes only); the result lists the caps. If even the largest admissible diameters
do not hold, every unit takes its cap and the result says plainly that the safety factor is not
reached (then a coarser grid is needed, or more units). Every bar of a unit (continuous and
straight) takes the unit's diameter; the material (yield stress, E) stays the frame's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fabflow.nodes.errors import KernelError

from .collapse import collapse_load
from .fabrication import crossing_pairs, segment_distance
from .types import Frame, circle_area
from .unit_loads import unit_loads

__all__ = ["B500B_DIAMETERS", "Sizing", "choose_diameters", "clearance_deficit", "with_diameter"]

#: B500B rebar sizes (m) commonly stocked (EN 10080 series from 6 mm)
B500B_DIAMETERS = (0.006, 0.008, 0.010, 0.012, 0.014, 0.016)


@dataclasses.dataclass
class Sizing:
    """units: the unit frames with their chosen diameters; diameters: per unit (m);
    factor_before / factor_after: governing collapse load factor of the whole structure on the
    design load; mode_after: the governing criterion; holds: factor_after ≥ safety_factor;
    evaluations: (diameters per unit, λ, mode) for every structure analysed; message: one line
    for the report."""

    units: list[Frame]
    diameters: list[float]
    safety_factor: float
    factor_before: float
    mode_before: str
    factor_after: float
    mode_after: str
    holds: bool
    evaluations: list[dict]
    message: str
    admissible_max: list[float | None] = dataclasses.field(default_factory=list)
    clearance_deficit_mm: list[dict] = dataclasses.field(default_factory=list)


def with_diameter(frame: Frame, d: float) -> Frame:
    """The frame with every bar at diameter d (area πd²/4)."""
    dia = np.full(frame.n_bars, float(d))
    return frame.replace(diameter=dia, area=circle_area(dia))


def clearance_deficit(frame: Frame, d: float, factor: float = 1.0) -> float:
    """Largest shortfall (m) of the crossing rule's centre-line distance c·(d₁ + d₂) over the
    pairs it checks, with every bar of ``frame`` at diameter d (0 when the rule holds)."""
    f = with_diameter(frame, d)
    pairs = crossing_pairs(f, factor=factor)
    if len(pairs) == 0:
        return 0.0
    P, B = f.nodes, f.bars
    a, b = pairs[:, 0], pairs[:, 1]
    dist = segment_distance(P[B[a, 0]], P[B[a, 1]], P[B[b, 0]], P[B[b, 1]])
    return float(np.max(factor * (f.diameter[a] + f.diameter[b]) - dist))


def choose_diameters(units: list[Frame], force, *, safety_factor: float = 1.5,
                     diameters=B500B_DIAMETERS, per_unit: bool = True,
                     unit_kwargs: dict | None = None, clearance_slack: float | None = 0.005,
                     crossing_factor: float = 1.0) -> Sizing:
    """Smallest diameter per unit from ``diameters`` (m) such that the whole structure's
    governing collapse factor is at least ``safety_factor`` (see the module docstring).
    ``force`` and ``unit_kwargs`` are passed to :func:`unit_loads.unit_loads` (how the whole
    structure is assembled, loaded and supported)."""
    units = list(units)
    if not units:
        raise KernelError("rebar sizing needs at least one unit frame")
    if not safety_factor > 0:
        raise KernelError(f"safety_factor must be positive, got {safety_factor}")
    d0 = float(max(np.max(u.diameter) for u in units))
    sizes = sorted({float(d) for d in diameters if float(d) >= d0 - 1e-12})
    if any(not d > 0 for d in sizes):
        raise KernelError(f"diameters must be positive (m), got {list(diameters)}")
    if clearance_slack is not None and not clearance_slack >= 0:
        raise KernelError(f"clearance_slack must be >= 0 (m) or None, got {clearance_slack}")
    kw = dict(unit_kwargs or {})
    # clearance: each unit's largest admissible size (None: none above the current one fits)
    caps: list[float | None] = []
    deficits: list[dict] = []
    for u in units:
        cap = None
        defs = {}
        for d in sizes:
            if clearance_slack is None:
                cap = d
                continue
            short = clearance_deficit(u, d, crossing_factor)
            defs[f"{d * 1e3:g}"] = round(short * 1e3, 2)
            if short <= clearance_slack:
                cap = d
            else:
                break  # larger bars only need more room
        caps.append(cap)
        deficits.append(defs)

    def capped(d: float) -> tuple:
        return tuple(None if c is None else min(d, c) for c in caps)

    evals: list[dict] = []
    cache: dict[tuple, tuple[float, str]] = {}

    def factor(ds: tuple) -> tuple[float, str]:
        if ds not in cache:
            fr = [u if d is None else with_diameter(u, d) for u, d in zip(units, ds, strict=True)]
            whole = unit_loads(fr, force, **kw).whole
            c = collapse_load(whole)
            cache[ds] = (float(c.factor), str(c.mode))
            evals.append({"diameters_mm": [None if d is None else round(d * 1e3, 3)
                                           for d in ds],
                          "factor": float(c.factor), "mode": str(c.mode)})
        return cache[ds]

    n = len(units)
    lam0, mode0 = factor((None,) * n)
    if lam0 >= safety_factor:
        ds: tuple = (None,) * n
        msg = (f"the initial frame holds: governing collapse factor {lam0:.3g} ({mode0}) >= "
               f"safety factor {safety_factor:g}; diameters unchanged")
    elif not sizes or all(c is None for c in caps):
        ds = (None,) * n
        why = ("no available diameter is above the current " f"{d0 * 1e3:g} mm" if not sizes
               else "no larger available diameter keeps the bars' clearance on these grids")
        msg = (f"CANNOT reach the safety factor {safety_factor:g}: collapse factor {lam0:.3g} "
               f"({mode0}) and {why}")
    else:
        lo, hi = 0, len(sizes) - 1
        if factor(capped(sizes[hi]))[0] < safety_factor:
            ds = capped(sizes[hi])
        else:
            while lo < hi:  # smallest uniform size (within each unit's cap) that holds
                mid = (lo + hi) // 2
                if factor(capped(sizes[mid]))[0] >= safety_factor:
                    hi = mid
                else:
                    lo = mid + 1
            ds = capped(sizes[lo])
            if per_unit and n > 1:
                # the least stressed unit first (largest own stress margin at the uniform size)
                order = np.argsort([-_unit_margin(with_diameter(u, ds[i]))
                                    for i, u in enumerate(units)], kind="stable")
                for i in order:
                    while ds[i] is not None:
                        k = sizes.index(ds[i])
                        if k == 0:
                            break
                        trial = ds[:i] + (sizes[k - 1],) + ds[i + 1:]
                        if factor(trial)[0] >= safety_factor:
                            ds = trial
                        else:
                            break
        lam, mode = factor(ds)
        dmm = ", ".join(f"{(d0 if d is None else d) * 1e3:g}" for d in ds)
        if any(c is not None and c < sizes[-1] for c in caps) or None in caps:
            cmm = ", ".join("-" if c is None else f"{c * 1e3:g}" for c in caps)
            dmm += f" (clearance caps {cmm} mm)"
        if lam >= safety_factor:
            msg = (f"initial collapse factor {lam0:.3g} ({mode0}) < safety factor "
                   f"{safety_factor:g}: rebar per unit {dmm} mm gives {lam:.3g} ({mode})")
        else:
            msg = (f"CANNOT reach the safety factor {safety_factor:g}: even {dmm} mm per unit "
                   f"gives only {lam:.3g} ({mode}); larger rebar or another layout is needed")
    lam, mode = factor(ds)
    out = [u if d is None else with_diameter(u, d) for u, d in zip(units, ds, strict=True)]
    # the whole's governing factor, for frame.optimize's whole_target (units' own factors are
    # several times the whole's)
    out = [u.replace(attrs={**u.attrs, "whole_collapse_factor": float(lam)}) for u in out]
    dia = [float(np.max(u.diameter)) for u in out]
    return Sizing(out, dia, float(safety_factor), lam0, mode0, lam, mode,
                  bool(lam >= safety_factor), evals, msg, caps, deficits)


def _unit_margin(frame: Frame) -> float:
    """A unit's own smallest yield factor under its handed-over loads when it has them (a
    ranking only; inf without loads)."""
    if frame.loads is None or not np.any(frame.loads):
        return float("inf")
    try:
        return float(collapse_load(frame).factor_yield)
    except (KernelError, AttributeError):
        return float("inf")
