"""Crossing rows chosen again at the current iterate (frame.optimize with a move limit above
crossing_near: near candidates get a row each, the far ones one KS row). On the letter wall I
the zigzag brought pairs of the KS row into contact; the rows are re-chosen where that
happens and IPOPT continues warm."""

import dataclasses

import numpy as np
import pytest

from fabflow.nodes.frame.fabrication import FabParams, crossing_pairs, segment_distance
from fabflow.nodes.frame.optimize import FrameProblem, OptParams, _crossing_rounds
from fabflow.nodes.frame.types import stool_unit
from tests.nodes.frame.test_letter_density import _wall_grid, _wall_plane

ML = 0.05  # m, the letter walls' move limit


@pytest.fixture(scope="module")
def small():
    return stool_unit(3, 4, jitter=0.003, seed=1)


def _gaps(frame, P, pairs):
    b = frame.bars
    return (segment_distance(P[b[pairs[:, 0], 0]], P[b[pairs[:, 0], 1]],
                             P[b[pairs[:, 1], 0]], P[b[pairs[:, 1], 1]])
            - frame.diameter[pairs[:, 0]] - frame.diameter[pairs[:, 1]])


def _row_pairs(pr):
    return next(b for b in pr.fab.blocks if b.name == "crossing").data["pairs"]


def _closing_design(pr, frame):
    """A design inside the move box that brings one far pair within 2 mm of touching (one
    bar of the pair moved towards the other), with the pair's ids."""
    far = pr.cross_pairs[pr.cross_far]
    P0 = pr.P0
    gap0 = _gaps(frame, P0, far)
    free = pr.ub[:3 * pr.k].reshape(-1, 3) > pr.lb[:3 * pr.k].reshape(-1, 3)
    b = frame.bars
    for i in np.argsort(gap0):
        p, q = far[i]
        n = b[p]
        if not free[n].all():
            continue
        # move bar p's two nodes along the line between the two bars' midpoints
        d = P0[b[q]].mean(0) - P0[n].mean(0)
        d /= np.linalg.norm(d)
        for s in np.linspace(0, 2 * ML, 201):
            z = pr.z0.copy()
            step = np.clip(s * d / ML, -1, 1)
            z[(3 * n[:, None] + np.arange(3)).ravel()] = np.tile(step, 2)
            P, _ = pr.design(z)
            g = _gaps(frame, P, far[i:i + 1])[0]
            if 0.0 < g < 0.002:
                return z, (int(p), int(q))
    raise AssertionError("no far pair can be closed inside the move box")


def test_repartition_gives_pairs_that_came_near_a_row_of_their_own(small):
    """At a design where a pair of the KS row has come within 2 mm, the old partition is
    stale; re-chosen there, that pair has a row of its own, every pair still in the KS row is
    at least the near gap from touching, every candidate is in exactly one of the two, the
    other rows are unchanged (values and bounds) and the Jacobian's structure and values
    match the new rows (finite differences)."""
    prm = OptParams(move_limit=ML, stress=False, crossing_near=0.01)
    pr = FrameProblem(small, prm)
    allp = crossing_pairs(small, margin=2 * np.sqrt(3) * ML)
    assert len(pr.cross_pairs) == len(allp) and pr.m_xks == 1
    z, pair = _closing_design(pr, small)
    assert pr.crossing_stale(z) and not pr.crossing_stale(pr.z0)
    g_old = pr.constraints(z)
    cs_old = pr.fab.slices["crossing"]
    cl_old, cu_old, m_old = pr.cl.copy(), pr.cu.copy(), pr.m
    mp = pr.repartition_crossings(z)
    near = {tuple(p) for p in _row_pairs(pr)}
    far = {tuple(p) for p in pr.cross_pairs[pr.cross_far]}
    assert pair in near and pair not in far
    assert near | far == {tuple(p) for p in allp} and not near & far
    P, _ = pr.design(z)
    assert _gaps(small, P, pr.cross_pairs[pr.cross_far]).min() >= pr.cross_near
    assert not pr.crossing_stale(z)
    g = pr.constraints(z)
    assert len(g) == pr.m == len(pr.cl) == len(pr.cu)
    assert pr.m - m_old == mp["near_rows"] - (cs_old.stop - cs_old.start)
    # the rows present before and after (other fabrication rules, kept crossing rows, the
    # surface/stress rows behind) have the same values and bounds
    assert np.array_equal(g[mp["keep_new"]], g_old[mp["keep_old"]])
    assert np.array_equal(pr.cl[mp["keep_new"]], cl_old[mp["keep_old"]])
    assert np.array_equal(pr.cu[mp["keep_new"]], cu_old[mp["keep_old"]])
    # the pair's own row: 1 − dist/clear, just below 0 (within 2 mm of the clearance)
    i = next(k for k, p in enumerate(_row_pairs(pr)) if tuple(p) == pair)
    clear = small.diameter[pair[0]] + small.diameter[pair[1]]
    assert -0.002 / clear < g[pr.fab.slices["crossing"].start + i] < 0
    r, c = pr.jacobianstructure()
    assert len(r) == len(pr.jacobian(z))
    J = np.zeros((pr.m, pr.n))
    J[r, c] = pr.jacobian(z)
    rows = np.r_[np.arange(pr.fab.slices["crossing"].start, pr.m_fab)]
    h = 1e-6
    cols = np.unique(c[np.isin(r, rows)])
    for j in cols[:: max(1, len(cols) // 40)]:
        e = np.zeros(pr.n)
        e[j] = h
        fd = (pr.constraints(z + e)[rows] - pr.constraints(z - e)[rows]) / (2 * h)
        assert np.abs(J[rows, j] - fd).max() < 1e-5 * max(1.0, np.abs(fd).max())


def _stroke_wall():
    """The letter I's case in small (test_letter_density): 7 continuous bars 5 cm apart (the
    gap between neighbours, 3.8 cm, is above the 3.46 cm near gap), a stroke along them."""
    f = _wall_grid(25, 7)
    tgt = _wall_plane(f.nodes)
    V = np.asarray(tgt.vertices)
    xc, zc = 0.5 * f.nodes[:, 0].max(), 0.5 * f.nodes[:, 2].max()
    s = (np.clip((0.26 - np.abs(V[:, 0] - xc)) / 0.04, 0, 1)
         * np.clip((0.07 - np.abs(V[:, 2] - zc)) / 0.04, 0, 1))
    return f, tgt, s


def test_ipopt_continues_after_a_repartition():
    """On the small stroke wall the zigzag brings pairs of the KS row together within 30
    iterations (measured: 3 re-partitions). Each time the run stops, the rows are chosen again
    and IPOPT continues warm on the iterations left: the iteration budget holds over the
    rounds, the first iterate of a round is the last of the one before (objective equal; a
    cold restart pushes off the bounds and moves it) and the kept iterate has every candidate
    pair apart. With crossing_repartition 0 the rows of the start hold for the whole run."""
    f, tgt, s = _stroke_wall()
    fab = FabParams(reach_box=None)
    prm = OptParams(w_art=1.0, art_mode="density", art_sigma=0.05, art_gain=2.0,
                    move_limit=ML, surface_tol=0.002, fixed_topology=True, load_factor=1.5,
                    max_iter=30, fab=fab)
    pr = FrameProblem(f, prm, tgt, s)
    assert pr.cross_split and pr.m_xks == 1
    z, info, hist, rounds = _crossing_rounds(pr, pr.z0, prm, None)
    assert 1 <= len(rounds) <= prm.crossing_repartition
    assert {h["crossing_round"] for h in hist} == set(range(len(rounds) + 1))
    assert sum(1 for h in hist if h["iter"] > 0) <= prm.max_iter
    for r in range(1, len(rounds) + 1):
        a = [h for h in hist if h["crossing_round"] == r - 1][-1]
        b = [h for h in hist if h["crossing_round"] == r][0]
        assert b["iter"] == 0 and b["objective"] == pytest.approx(a["objective"], rel=1e-9)
    assert pr.extra_options["limited_memory_init_val_min"] == prm.crossing_lbfgs_min
    # the iterate the optimizer keeps (last feasible) has every candidate pair apart
    assert pr.last_feasible is not None
    P, _ = pr.design(pr.last_feasible)
    assert _gaps(f, P, pr.cross_pairs).min() > -1e-6
    off = dataclasses.replace(prm, crossing_repartition=0, max_iter=5)
    p0 = FrameProblem(f, off, tgt, s)
    _, _, h0, r0 = _crossing_rounds(p0, p0.z0, off, None)
    assert r0 == [] and {h["crossing_round"] for h in h0} == {0}
    # move limits up to crossing_near (stool, tables): one partition, IPOPT's own L-BFGS
    p1 = FrameProblem(f, dataclasses.replace(prm, move_limit=0.01, max_iter=2), tgt, s)
    assert not p1.cross_split and p1.m_xks == 0
    _crossing_rounds(p1, p1.z0, p1.prm, None)
    assert "limited_memory_init_val_min" not in p1.extra_options


def test_ks_rows_per_cell_have_the_finite_difference_jacobian(small):
    """With ``crossing_cell`` the far pairs are split into one KS row per cell of the wall:
    several rows, each the soft maximum of its own pairs (never below their largest row),
    and the sparse Jacobian (scaled by the move limit) matches central differences."""
    prm = OptParams(move_limit=ML, stress=False, crossing_near=0.01, crossing_cell=0.04)
    pr = FrameProblem(small, prm)
    assert pr.m_xks > 1
    P = pr.P0 + np.random.default_rng(3).normal(0, 0.002, pr.P0.shape)
    ks, V, g = pr._xks(P)
    gmax = np.full(pr.m_xks, -np.inf)
    np.maximum.at(gmax, pr.xks_group, g)
    assert np.all(ks >= gmax - 1e-12)
    J = np.zeros((pr.m_xks, P.size))
    np.add.at(J, (pr.xks_rows, pr.xks_cols), V)
    h = 1e-7
    for c in np.unique(pr.xks_cols)[::7]:
        Pp, Pm = P.copy(), P.copy()
        Pp.flat[c] += h
        Pm.flat[c] -= h
        fd = (pr._xks(Pp, grad=False)[0] - pr._xks(Pm, grad=False)[0]) / (2 * h) * pr.s_p
        assert np.allclose(J[:, c], fd, rtol=1e-5, atol=1e-6)
