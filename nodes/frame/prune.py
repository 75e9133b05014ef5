"""Topology step (issue #13, "topology as in the thesis"): remove the straight bars the whole
structure does not need, keeping its governing collapse factor and every part held.

Why not only the L0 term: with the thesis's sparsity weights (w_sparse ≈ 3) and free areas, the
continuous relaxation drives straight-bar areas towards the analysis floor, where the frame is
close to a mechanism; the stress rows of the vanishing bars then explode (primal infeasibility
up to 1e3 on a 33-bar stool unit, IPOPT ends at the cap infeasible, no bar below the removal
threshold): the classic singular optimum of stress-constrained topology optimization. This
step decides on the real frames instead:

1. every straight bar of every unit is ranked by its utilization in its unit (largest combined
   outer-fibre von Mises stress over its two ends / σ_y, :func:`strength.combined_stress`, under
   the unit's handed-over loads); least used first;
2. the largest k such that removing the k least-used bars (bars whose removal would cut a part
   loose stay, :func:`optimize.keep_connected`) leaves the reassembled whole structure with a
   governing collapse factor (:func:`collapse.collapse_load`, default criterion) of at least
   ``required`` is found by bisection on k (each trial is one reassembly and one collapse
   analysis of the whole; a trial that is a mechanism fails);
3. the accepted set is re-checked on the whole (the result never holds less than
   ``required``: k = 0 is the fall-back).

``required`` is the user's safety factor when the whole holds it before pruning, else the
whole's factor before pruning (pruning never weakens a frame that is already short).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fabflow.nodes.errors import KernelError

from .analysis import solve_frame
from .collapse import collapse_load
from .optimize import keep_connected
from .strength import combined_stress
from .types import Frame
from .unit_loads import reassemble

__all__ = ["BarRemoval", "Pruned", "drop_bars", "prune_straight_bars"]


@dataclasses.dataclass
class BarRemoval:
    """What a step that removes straight bars from unit frames reports: units: the unit frames
    without them; removed: per unit; candidates: straight bars considered; required: the
    factor the whole keeps; factor/mode before and after: the whole's governing collapse
    factor; weights in kg."""

    units: list[Frame]
    removed: list[int]
    candidates: int
    required: float
    factor_before: float
    mode_before: str
    factor_after: float
    mode_after: str
    weight_before_kg: float
    weight_after_kg: float

    def figures(self) -> dict:
        """The report figures frame.prune and frame.topology share."""
        return {"enabled": True, "removed_bars": int(sum(self.removed)),
                "removed_per_unit": self.removed, "candidates": self.candidates,
                "required_factor": self.required,
                "factor_before": self.factor_before, "mode_before": self.mode_before,
                "factor_after": self.factor_after, "mode_after": self.mode_after,
                "weight_before_kg": self.weight_before_kg,
                "weight_after_kg": self.weight_after_kg,
                "weight_saved_kg": self.weight_before_kg - self.weight_after_kg}


@dataclasses.dataclass
class Pruned(BarRemoval):
    """frame.prune's result (attrs['pruned_bars'] of each unit: the removed bars' end nodes);
    trials: (k, factor, mode) per bisection step."""

    trials: list[dict]


def _utilization(u: Frame) -> np.ndarray:
    """(b,) combined von Mises stress / σ_y (max over the two ends) under the unit's loads."""
    sol = solve_frame(u, check=False)
    st = combined_stress(u, sol)
    return np.max(np.asarray(st.von_mises, float), axis=1) / float(u.material["sigma_yield"])


def drop_bars(u: Frame, drop: np.ndarray, key: str = "pruned_bars") -> Frame:
    """u without the bars ``drop`` (those whose removal would cut a part of u loose stay,
    :func:`optimize.keep_connected`); attrs[key]: the removed bars' end nodes."""
    keep = np.ones(u.n_bars, bool)
    keep[drop] = False
    keep = keep_connected(u, keep, np.where(keep, 1.0, 0.0) + 0.0)
    removed = u.bars[~keep]
    attrs = {k: v for k, v in u.attrs.items() if k not in ("bar_values", "violations")}
    attrs[key] = removed.tolist()
    return u.replace(bars=u.bars[keep], bar_kind=u.bar_kind[keep], area=u.area[keep],
                     diameter=u.diameter[keep], attrs=attrs)


def prune_straight_bars(units: list[Frame], *, safety_factor: float = 1.5,
                        reassemble_kwargs: dict | None = None) -> Pruned:
    """Remove the least-used straight bars while the whole keeps its governing collapse
    factor (see the module docstring). Units from frame.unit_loads or frame.optimize."""
    units = list(units)
    if not units:
        raise KernelError("pruning needs at least one unit frame")
    kw = dict(reassemble_kwargs or {})
    trials: list[dict] = []

    def whole_factor(us) -> tuple[float, str]:
        try:
            c = collapse_load(reassemble(us, **kw))
        except KernelError as e:  # a mechanism: not acceptable
            return -np.inf, f"unstable ({e})"
        return float(c.factor), str(c.mode)

    lam0, mode0 = whole_factor(units)
    if not np.isfinite(lam0) or lam0 <= 0:
        raise KernelError(f"the whole structure cannot be analysed before pruning ({mode0})")
    required = float(safety_factor) if lam0 >= safety_factor else lam0
    cand = []  # (utilization, unit, bar)
    for i, u in enumerate(units):
        ut = _utilization(u)
        for b in np.flatnonzero(u.straight):
            cand.append((float(ut[b]), i, int(b)))
    cand.sort()

    def pruned(k: int) -> list[Frame]:
        drop: dict[int, list[int]] = {}
        for _, i, b in cand[:k]:
            drop.setdefault(i, []).append(b)
        return [drop_bars(u, np.asarray(drop.get(i, []), np.int64)) for i, u in enumerate(units)]

    lo, hi = 0, len(cand)  # lo: known to hold
    best = (units, lam0, mode0)
    while lo < hi:
        k = (lo + hi + 1) // 2
        us = pruned(k)
        lam, mode = whole_factor(us)
        trials.append({"k": k, "factor": lam, "mode": mode})
        if lam >= required:
            lo, best = k, (us, lam, mode)
        else:
            hi = k - 1
    us, lam, mode = best
    if lo == 0:
        us = pruned(0)
    removed = [u.n_bars - p.n_bars for u, p in zip(units, us, strict=True)]
    return Pruned(us, removed, len(cand), required, lam0, mode0, lam, mode,
                  float(sum(u.weight() for u in units)), float(sum(u.weight() for u in us)),
                  trials)
