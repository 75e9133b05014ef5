"""The letter by topology (issue #13, "letters a person sees"): with a density-mode letter
and free topology, frame.optimize's sparsity term removes straight bars outside the letter and
keeps those inside it (per bar 1 − 2 s, :func:`optimize._letter_sparsity`); and the density
target counting every bar (``art_bars: all``, what a person sees of the rebar)."""

import numpy as np
import pytest

from fabflow.nodes.errors import KernelError
from fabflow.nodes.frame.optimize import FrameProblem, OptParams, _letter_sparsity
from tests.nodes.frame.test_letter_density import _wall_grid, _wall_plane


def _stroke(f, tgt):
    """A vertical stroke 10 cm wide in the wall grid's middle (1 within ±5 cm, 0 beyond ±7)."""
    V = np.asarray(tgt.vertices)
    xc = 0.5 * f.nodes[:, 0].max()
    return np.clip((0.07 - np.abs(V[:, 0] - xc)) / 0.04, 0, 1), xc


def _mids(f):
    b = f.bars[f.straight]
    return 0.5 * (f.nodes[b[:, 0]] + f.nodes[b[:, 1]])


def test_letter_sparsity_weights():
    f = _wall_grid(13, 6)
    tgt = _wall_plane(f.nodes)
    s, xc = _stroke(f, tgt)
    s_idx = np.flatnonzero(f.straight)
    w = _letter_sparsity(f, s_idx, tgt, s)
    d = np.abs(_mids(f)[:, 0] - xc)
    assert len(w) == len(s_idx)
    # the midpoints lie on the target's 1 cm vertex grid: w = 1 − 2 s there exactly
    assert np.allclose(w, 1.0 - 2.0 * np.clip((0.07 - d) / 0.04, 0, 1), atol=1e-9)
    assert w.min() == -1.0 and w.max() == 1.0
    assert np.all((w >= -1) & (w <= 1))
    # only with free topology and the density mode; fixed topology or attract: all ones
    for kw in ({"fixed_topology": True, "art_mode": "density"},
               {"fixed_topology": False, "art_mode": "attract"}):
        pr = FrameProblem(f, OptParams(w_art=1.0, max_iter=1, **kw), tgt, s)
        assert np.all(pr.sparse_w == 1.0), kw
    pr = FrameProblem(f, OptParams(w_art=1.0, art_mode="density", fixed_topology=False,
                                   max_iter=1), tgt, s)
    assert np.array_equal(pr.sparse_w, w)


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


def test_letter_topology_removes_bars_outside_the_stroke():
    """A 0.48 m × 0.25 m wall grid (6 continuous bars, 33 straight bars) and a vertical stroke
    10 cm wide: with w_sparse 3 the area stage removes straight bars outside the stroke (measured
    26 -> 16) and keeps every one inside it (7); the frame stays fabricable and holds 1.5 x its
    load (measured 48.7 x); the straight-bar density ratio inside / outside rises (1.38)."""
    from fabflow.nodes.frame.collapse import collapse_load
    from fabflow.nodes.frame.density import letter_density_metrics
    from fabflow.nodes.frame.fabrication import FabParams, check_report
    from fabflow.nodes.frame.optimize import optimize_frame

    f = _wall_grid(13, 6)
    tgt = _wall_plane(f.nodes)
    s, xc = _stroke(f, tgt)
    fab = FabParams(reach_box=None)
    prm = OptParams(w_art=1.0, art_mode="density", art_sigma=0.05, move_limit=0.05,
                    surface_tol=0.002, fixed_topology=False, w_sparse=3.0, load_factor=1.5,
                    keep_collapse=False, max_iter=40, fab=fab)
    res = optimize_frame(f, prm, tgt, s)
    d0, d1 = np.abs(_mids(f)[:, 0] - xc), np.abs(_mids(res.frame)[:, 0] - xc)
    assert (d1 < 0.05).sum() >= (d0 < 0.05).sum()  # none inside removed
    assert (d1 >= 0.05).sum() <= 0.75 * (d0 >= 0.05).sum()  # a quarter outside gone at least
    V = np.asarray(tgt.vertices)
    m = letter_density_metrics(V, s, f, res.frame)
    assert m["contrast"] > 1.2 and m["ratio_outside"] < 0.9, m
    chk = check_report(res.frame, fab, stress=True)
    assert chk.figures["fabricable"], [n for n, c in chk.checks.items() if not c["passed"]]
    assert collapse_load(res.frame).factor >= 1.5
