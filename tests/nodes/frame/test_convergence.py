"""IPOPT convergence of frame.optimize (issue #13, item 5): an acceptable-level stop at
frame.check's row tolerance instead of the iteration cap, with the KKT error reported."""

from __future__ import annotations

import numpy as np

from fabflow.nodes.frame.optimize import OptParams, optimize_frame
from fabflow.nodes.frame.types import stool_unit


def test_small_stool_unit_converges_before_the_cap():
    # before issue #13's settings this unit ran to the cap (acceptable test at 1e-7 violation,
    # 8 iterations in a row, 6 L-BFGS pairs); now IPOPT stops by itself (73 iterations here)
    f = stool_unit(3, 5)
    res = optimize_frame(f, OptParams(max_iter=150, keep_collapse=True, fixed_topology=True))
    fig = res.report.figures
    assert res.status in (0, 1), res.message
    assert fig["ipopt_iterations"] < 150
    assert fig["fabricable"], [n for n, c in res.report.checks.items() if not c["passed"]]
    assert np.isfinite(fig["kkt_dual_inf"]) and np.isfinite(fig["kkt_constr_viol"])
    assert fig["kkt_dual_inf"] < 1e-2  # the acceptable level (scaled NLP error <= 1e-3 ...)
    assert not fig["last_feasible_used"]
