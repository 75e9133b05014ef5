"""The letter by topology (issue #13, "letters a person sees"): with a density-mode letter
and free topology, frame.optimize optimizes the shape with every bar and then removes the
straight bars outside the letter that the structure does not need
(:func:`optimize.letter_topology`); and the density target counting every bar
(``art_bars: all``, what a person sees of the rebar)."""

import numpy as np
import pytest

from fabflow.nodes.errors import KernelError
from fabflow.nodes.frame.collapse import collapse_load
from fabflow.nodes.frame.fabrication import FabParams, check_report
from fabflow.nodes.frame.optimize import FrameProblem, OptParams, letter_topology, optimize_frame
from tests.nodes.frame.test_letter_density import _wall_grid, _wall_plane


def _stroke(f, tgt):
    """A vertical stroke 10 cm wide in the wall grid's middle (1 within ±3 cm, 0 beyond ±7)."""
    V = np.asarray(tgt.vertices)
    xc = 0.5 * f.nodes[:, 0].max()
    return np.clip((0.07 - np.abs(V[:, 0] - xc)) / 0.04, 0, 1), xc


def _mids(f):
    b = f.bars[f.straight]
    return 0.5 * (f.nodes[b[:, 0]] + f.nodes[b[:, 1]])


def test_letter_topology_on_the_real_frame():
    """Only bars outside the stroke go, the frame stays connected and holds the factor; with
    keep_density the removals spread out (fewer go); and the strength limits them: asked for
    more than the frame holds, none goes."""
    f = _wall_grid(13, 6)
    tgt = _wall_plane(f.nodes)
    s, xc = _stroke(f, tgt)
    d0 = np.abs(_mids(f)[:, 0] - xc)
    g, fig = letter_topology(f, tgt, s, 1.5)
    d1 = np.abs(_mids(g)[:, 0] - xc)
    outside = d0 > 0.07  # s < 0.05 at the midpoint
    assert fig["letter_candidates"] == outside.sum()
    assert (d1 <= 0.07).sum() == (d0 <= 0.07).sum()  # every bar in and near the stroke kept
    assert 0 < fig["letter_removed"] == f.n_bars - g.n_bars <= outside.sum()
    assert len(g.attrs["letter_removed_bars"]) == fig["letter_removed"]
    assert collapse_load(g).factor >= 1.5 * 1.02
    assert fig["letter_factor"] == pytest.approx(collapse_load(g).factor)
    chk = check_report(g, FabParams(reach_box=None), stress=True)
    assert chk.figures["fabricable"], [n for n, c in chk.checks.items() if not c["passed"]]
    g2, fig2 = letter_topology(f, tgt, s, 1.5, keep_density=0.5)
    assert 0 < fig2["letter_removed"] < fig["letter_removed"]
    f0 = collapse_load(f).factor
    g3, fig3 = letter_topology(f, tgt, s, f0)  # 1.02 x the frame's own factor: none can go
    assert fig3["letter_removed"] == 0 and g3.n_bars == f.n_bars


def test_density_target_of_every_bar():
    f = _wall_grid(13, 4)
    tgt = _wall_plane(f.nodes)
    s, _ = _stroke(f, tgt)
    base = {"w_art": 1.0, "art_mode": "density", "fixed_topology": True, "max_iter": 1}
    pr = FrameProblem(f, OptParams(**base), tgt, s)
    assert len(pr.art.ends) == int(f.straight.sum())
    pr = FrameProblem(f, OptParams(art_bars="all", **base), tgt, s)
    assert len(pr.art.ends) == f.n_bars
    with pytest.raises(KernelError, match="art_bars"):
        FrameProblem(f, OptParams(art_bars="continuous", **base), tgt, s)


def test_free_topology_letter_removes_bars_outside_the_stroke():
    """A 0.48 m × 0.25 m wall grid (6 continuous bars, 33 straight bars) and a vertical stroke:
    frame.optimize with free topology in density mode optimizes the shape (every bar), then
    removes straight bars outside the stroke and none inside; fabricable, ≥ 1.5 × the load,
    and the straight-bar density inside / outside rises against the fixed topology's."""
    from fabflow.nodes.frame.density import letter_density_metrics

    f = _wall_grid(13, 6)
    tgt = _wall_plane(f.nodes)
    s, xc = _stroke(f, tgt)
    V = np.asarray(tgt.vertices)
    fab = FabParams(reach_box=None)
    kw = {"w_art": 1.0, "art_mode": "density", "art_sigma": 0.05, "move_limit": 0.05,
          "surface_tol": 0.002, "load_factor": 1.5, "max_iter": 30, "fab": fab}
    fixed = optimize_frame(f, OptParams(fixed_topology=True, **kw), tgt, s)
    free = optimize_frame(f, OptParams(fixed_topology=False, **kw), tgt, s)
    fig = free.report.figures
    assert fig["letter_topology"] and not fixed.report.figures["letter_topology"]
    assert fig["letter_removed"] > 0 and fig["removed_bars"] == fig["letter_removed"]
    assert free.frame.n_bars == fixed.frame.n_bars - fig["letter_removed"]
    d = np.abs(_mids(free.frame)[:, 0] - xc)
    dfix = np.abs(_mids(fixed.frame)[:, 0] - xc)
    assert (d < 0.05).sum() == (dfix < 0.05).sum()  # the same shape, none inside removed
    m0 = letter_density_metrics(V, s, f, fixed.frame)
    m1 = letter_density_metrics(V, s, f, free.frame)
    assert m1["contrast"] > m0["contrast"] and m1["ratio_outside"] < m0["ratio_outside"]
    chk = check_report(free.frame, fab, stress=True)
    assert chk.figures["fabricable"], [n for n, c in chk.checks.items() if not c["passed"]]
    assert fig["fabricable"]
    assert collapse_load(free.frame).factor >= 1.5
