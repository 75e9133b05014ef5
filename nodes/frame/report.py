"""The FrameForm summary report: weight, bars, stresses, compliance, collapse loads before and
after optimization, constraint violations by kind, IPOPT iterations and time.

Strength figures by the combined criteria (``max_stress_ratio``: von Mises with bending;
``collapse_load_N``: the governing of first yield, member and global buckling, each factor
reported) beside the thesis's axial-only ones (``max_stress_ratio_axial``,
``collapse_load_axial_N``)."""

from __future__ import annotations

import numpy as np

from fabflow.nodes.errors import KernelError

from .analysis import analyze
from .collapse import collapse_load
from .fabrication import CheckResult, FabParams, check_report
from .types import Frame

__all__ = ["frame_report"]


def _figures(frame: Frame, a_max, prm: FabParams) -> tuple[dict, dict]:
    fig = {"weight_kg": frame.weight(), "bars": frame.n_bars,
           "straight_bars": int(frame.straight.sum())}
    rep = check_report(frame, prm, stress=True, a_max=a_max)
    try:
        res = analyze(frame)
        c = collapse_load(frame, a_max, prm.K_buckling)
        fig.update({"max_stress_ratio": rep.figures.get("max_stress_ratio"),
                    "max_stress_ratio_axial": float(np.abs(res.axial_stress).max()
                                                    / frame.material["sigma_yield"]),
                    "compliance": res.compliance, "collapse_load_N": c.load,
                    "collapse_factor": c.factor, "collapse_mode": c.mode,
                    "collapse_bar": c.critical_bar,
                    "collapse_factor_yield": c.factor_yield,
                    "collapse_factor_member_buckling": c.factor_member_buckling,
                    "collapse_factor_global_buckling": c.factor_global_buckling,
                    "collapse_load_axial_N": c.load_axial,
                    "collapse_factor_axial": c.factor_axial,
                    "collapse_mode_axial": c.mode_axial})
    except KernelError as e:
        fig["analysis_error"] = str(e)
    fig["violations"] = {n: ch["count"] for n, ch in rep.checks.items()}
    fig["fabricable"] = rep.figures["fabricable"]
    return fig, rep.checks


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def frame_report(initial: Frame, optimized: Frame | None = None,
                 optimization: dict | None = None, prm: FabParams | None = None,
                 a_max: float | None = None) -> CheckResult:
    """The summary of `initial` (and `optimized`) frames; `optimization`: the figures of
    frame.optimize's report."""
    prm = prm or FabParams()
    if a_max is None and optimization is not None:
        a_max = optimization.get("a_max")
    before, _ = _figures(initial, a_max, prm)
    figures = {f"{k}_before": v for k, v in before.items()}
    checks = {}
    table = [["figure", "before", "after"]]
    if optimized is not None:
        after, checks = _figures(optimized, a_max, prm)
        figures.update({f"{k}_after": v for k, v in after.items()})
        for key in ("weight_kg", "bars", "straight_bars", "max_stress_ratio",
                    "max_stress_ratio_axial", "compliance", "collapse_load_N", "collapse_mode",
                    "collapse_load_axial_N"):
            table.append([key, _fmt(before.get(key)), _fmt(after.get(key))])
        vb, va = before["violations"], after["violations"]
        table.append(["violations (all kinds)", str(sum(vb.values())), str(sum(va.values()))])
        for kind in vb:
            if vb.get(kind) or va.get(kind):
                table.append([f"  {kind}", str(vb.get(kind, 0)), str(va.get(kind, 0))])
        # goals, not fabrication requirements: reported as figures
        if "collapse_load_N" in before and "collapse_load_N" in after:
            figures["collapse_load_ratio"] = after["collapse_load_N"] / before["collapse_load_N"]
            figures["collapse_load_raised"] = after["collapse_load_N"] >= before["collapse_load_N"]
        figures["weight_ratio"] = after["weight_kg"] / before["weight_kg"]
        figures["weight_reduced"] = after["weight_kg"] < before["weight_kg"]
    else:
        _, checks = _figures(initial, a_max, prm)
    if optimization is not None:
        for key in ("ipopt_iterations", "ipopt_status", "ipopt_message", "time_s", "fe_solves",
                    "removed_bars", "objective"):
            if key in optimization:
                figures[key] = optimization[key]
        if len(table) > 1 and "ipopt_iterations" in figures:
            table.append(["IPOPT iterations", "", str(figures["ipopt_iterations"])])
            table.append(["IPOPT time (s)", "", _fmt(float(figures.get("time_s", 0.0)))])
    fab = figures.get("fabricable_after", figures.get("fabricable_before"))
    figures["fabricable"] = bool(fab)
    if len(table) == 1:
        table = []
    return CheckResult(title="frame.report", figures=figures, checks=checks, table=table)
