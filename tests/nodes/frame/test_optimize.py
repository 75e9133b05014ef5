import dataclasses

import numpy as np
import pytest

from fabflow.engine.types import write_value
from fabflow.nodes.frame.analysis import element_matrices
from fabflow.nodes.frame.optimize import FrameProblem, OptParams, optimize_frame
from fabflow.nodes.frame.types import stool_unit
from fabflow.nodes.types import Mesh

ALL_OFF = dict(w_s_to_w=0.0, w_sparse=0.0, w_target=0.0, w_reg_length=0.0, w_reg_sine=0.0,
               w_reg_cosine=0.0, w_art=0.0)


def cylinder_target(radius=0.2):
    import trimesh

    m = trimesh.creation.cylinder(radius=radius, height=0.4, sections=64)
    V = m.vertices + [0, 0, 0.1]
    return Mesh(V, m.faces)


@pytest.fixture(scope="module")
def small():
    return stool_unit(3, 4, jitter=0.003, seed=1)


def _random_design(pr, seed=0):
    rng = np.random.default_rng(seed)
    z = pr.z0.copy()
    free = pr.ub[:3 * pr.k] > pr.lb[:3 * pr.k]
    z[:3 * pr.k] += rng.uniform(-0.3, 0.3, 3 * pr.k) * free
    z[3 * pr.k:] = rng.uniform(0.2, 1.0, pr.ns)
    return z


def _fd(fun, z, h):
    out = []
    for i in range(len(z)):
        e = np.zeros_like(z)
        e[i] = h
        out.append((fun(z + e) - fun(z - e)) / (2 * h))
    return np.array(out).T


def test_element_matrix_derivative_complex_step_vs_fd():
    rng = np.random.default_rng(0)
    Pi, Pj = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    h = 1e-30
    Pc = Pi.astype(complex)
    Pc[:, 1] += 1j * h
    K1c, K2c, _, _ = element_matrices(Pc, Pj.astype(complex), 210e9, 80e9)
    d = 1e-6
    Pp, Pm = Pi.copy(), Pi.copy()
    Pp[:, 1] += d
    Pm[:, 1] -= d
    K2p = element_matrices(Pp, Pj, 210e9, 80e9)[1]
    K2m = element_matrices(Pm, Pj, 210e9, 80e9)[1]
    fd = (K2p - K2m) / (2 * d)
    assert np.abs(K2c.imag / h - fd).max() < 1e-6 * np.abs(fd).max()


TERMS = {
    "volume": dict(ALL_OFF, w_s_to_w=1.0, alpha=0.0),
    "compliance": dict(ALL_OFF, w_s_to_w=1.0, alpha=1.0),
    "sparsity": dict(ALL_OFF, w_sparse=1.0),
    "target": dict(ALL_OFF, w_target=1.0),
    "reg_length": dict(ALL_OFF, w_reg_length=1.0),
    "reg_sine": dict(ALL_OFF, w_reg_sine=1.0),
    "reg_cosine": dict(ALL_OFF, w_reg_cosine=100.0),
    "artistic": dict(ALL_OFF, w_art=1.0),
}


@pytest.mark.parametrize("term", list(TERMS))
def test_objective_term_gradients(small, term):
    tgt = cylinder_target()
    s = np.sin(10 * tgt.vertices[:, 2])
    pr = FrameProblem(small, OptParams(**TERMS[term], stress=False), tgt, s)
    z = _random_design(pr)
    assert pr.objective(z) != 0 or term == "volume"
    g = pr.gradient(z)
    fd = _fd(pr.objective, z, 1e-5 if term == "compliance" else 1e-6)
    err = np.abs(g - fd).max() / np.abs(fd).max()
    assert err < 1e-6, (term, err)


def test_constraint_jacobian_and_stress_sensitivities(small):
    pr = FrameProblem(small, OptParams(stress_screen=0.0, ks_rho=5.0))
    assert len(pr.crit) == small.n_bars  # per-bar rows for every bar
    z = _random_design(pr, 3)
    r, c = pr.jacobianstructure()
    J = np.zeros((pr.m, pr.n))
    J[r, c] = pr.jacobian(z)
    fd = _fd(pr.constraints, z, 1e-6)
    fab, st = slice(0, pr.m_fab), slice(pr.m_fab, pr.m)
    assert np.abs(J[fab] - fd[fab]).max() < 1e-6 * np.abs(fd[fab]).max()
    # per-bar stress rows and the KS aggregate: adjoint vs finite differences
    assert np.abs(J[st] - fd[st]).max() < 1e-6 * np.abs(fd[st]).max()


def test_segment_distance_gradient_in_closed_form():
    from fabflow.nodes.frame.fabrication import (
        complex_step_jacobian,
        segment_distance,
        segment_distance_grad,
    )

    rng = np.random.default_rng(4)
    X = rng.normal(size=(400, 4, 3))
    X[:100, 3] = X[:100, 2] + 0.7 * (X[:100, 1] - X[:100, 0])  # parallel pairs: clamped ends
    d, G = segment_distance_grad(*np.moveaxis(X, 1, 0))
    assert np.array_equal(d, segment_distance(*np.moveaxis(X, 1, 0)))
    Gc = complex_step_jacobian(lambda Y: segment_distance(*np.moveaxis(Y, 1, 0)), X)
    assert np.abs(G - Gc).max() < 1e-12


def test_far_crossing_pairs_share_one_ks_row(small):
    """With a move limit above crossing_near, candidate pairs farther than 2√3·crossing_near
    from touching get one KS row instead of a row each (the letter walls' 70,602 crossing rows
    made IPOPT's factorization ~60 s per iteration); the KS row bounds every far pair (KS ≥ max)
    and its closed-form gradient matches finite differences. At move_limit ≤ crossing_near
    every candidate keeps its own row, as before."""
    from fabflow.nodes.frame.fabrication import crossing_pairs, segment_distance

    prm = OptParams(move_limit=0.05, stress=False, crossing_near=0.01)
    pr = FrameProblem(small, prm)
    allp = crossing_pairs(small, margin=2 * np.sqrt(3) * 0.05)
    n_near = pr.fab.slices["crossing"].stop - pr.fab.slices["crossing"].start
    assert pr.m_xks == 1 and n_near > 0 and n_near + len(pr.xks_pts) == len(allp)
    assert pr.m_fab == pr.fab.m + 1 and pr.cu[pr.fab.m] == 0.0
    z = _random_design(pr, 5)
    g = pr.constraints(z)
    P, _ = pr.design(z)
    X = P[pr.xks_pts]
    rows = 1.0 - segment_distance(*np.moveaxis(X, 1, 0)) / pr.xks_clear
    assert rows.max() <= g[pr.fab.m] <= rows.max() + np.log(len(rows)) / pr.xks_rho
    assert g[pr.fab.m] < 0  # no far pair comes near at a random design inside 0.3 x the limit
    r, c = pr.jacobianstructure()
    J = np.zeros((pr.m, pr.n))
    J[r, c] = pr.jacobian(z)
    fd = _fd(pr.constraints, z, 1e-6)
    fab = slice(0, pr.m_fab)
    assert np.abs(fd[pr.fab.m]).max() > 0.1  # the KS row does depend on the design
    assert np.abs(J[fab] - fd[fab]).max() < 1e-6 * np.abs(fd[fab]).max()
    # the same frame at the default 1 cm move limit: every candidate its own row
    p1 = FrameProblem(small, OptParams(move_limit=0.01, stress=False))
    assert p1.m_xks == 0 and p1.fab.m == pr.fab.m - n_near + len(
        crossing_pairs(small, margin=2 * np.sqrt(3) * 0.01))


def test_stress_rows_match_analysis(small):
    from fabflow.nodes.frame.analysis import analyze

    pr = FrameProblem(small, OptParams(stress_screen=0.0, strength="axial"))
    z = pr.z0.copy()
    P, a = pr.design(z)
    sig = analyze(small.replace(area=pr._area_eff(a))).axial_stress
    rows = pr.constraints(z)[pr.m_fab:pr.m_fab + small.n_bars]
    assert np.allclose(rows * small.material["sigma_yield"], sig, rtol=1e-10, atol=1e-3)


def test_small_optimization_reduces_weight_and_passes_check():
    f = stool_unit(3, 5)
    res = optimize_frame(f, OptParams(max_iter=60))
    fig = res.report.figures
    assert fig["fabricable"], [n for n, c in res.report.checks.items() if not c["passed"]]
    assert fig["weight_after_kg"] < fig["weight_before_kg"]
    assert fig["ipopt_iterations"] > 0 and len(res.history) == fig["ipopt_iterations"]
    assert res.frame.validate() == []
    # kept straight bars are at a_max, removed ones are listed
    assert np.allclose(res.frame.area[res.frame.straight], fig["a_max"])
    assert len(res.frame.attrs["removed_bars"]) == fig["removed_bars"]
    assert fig["bars_after"] == fig["bars_before"] - fig["removed_bars"]


def test_iteration_limit_keeps_a_feasible_design():
    f = stool_unit(3, 4)
    res = optimize_frame(f, OptParams(max_iter=2))
    assert res.status == -1
    assert "Maximum" in res.message
    assert res.report.figures["fabricable"]


def test_unfabricable_result_is_reported():
    from fabflow.nodes.frame.fabrication import FabParams, check_report

    # straight bars of at least 20 cm: no move within 1 cm makes the stool unit's bars that long
    f = stool_unit(3, 4)
    res = optimize_frame(f, OptParams(max_iter=3, fab=FabParams(straight_min=0.2)))
    assert not res.report.figures["fabricable"]
    assert not res.report.checks["straight_min"]["passed"]
    assert res.report.checks["straight_min"]["count"] == int(res.frame.straight.sum())
    # a frame cut into a loose part is reported as not stable (frame.optimize itself never
    # removes bars that way, see test_bar_removal_never_cuts_a_part_loose)
    keep = f.continuous
    loose = f.replace(bars=f.bars[keep], bar_kind=f.bar_kind[keep], area=f.area[keep],
                      diameter=f.diameter[keep])
    rep = check_report(loose, FabParams(), stress=True)
    assert not rep.figures["fabricable"] and not rep.checks["stable"]["passed"]
    assert "no supports" in rep.checks["stable"]["description"]


def test_fixed_topology_keeps_bars():
    f = stool_unit(3, 4)
    res = optimize_frame(f, OptParams(max_iter=10, fixed_topology=True))
    assert res.frame.n_bars == f.n_bars
    assert res.report.figures["fabricable"]


def test_bar_removal_never_cuts_a_part_loose():
    from fabflow.nodes.frame.analysis import check_mechanism
    from fabflow.nodes.frame.optimize import keep_connected
    from fabflow.nodes.frame.types import grid_frame

    g = grid_frame(5, 4)  # row 0 clamped; rows joined only by straight bars
    a = np.random.default_rng(0).uniform(0.1, 1.0, g.n_bars)
    keep = g.continuous.copy()  # every straight bar "removed": rows 1-3 would float
    out = keep_connected(g, keep, a)
    restored = np.flatnonzero(out & ~keep)
    assert len(restored) == 3  # one bar per loose row, no more
    s = np.flatnonzero(g.straight)
    assert s[np.argmax(a[s])] in restored  # thickest first
    kept = g.replace(bars=g.bars[out], bar_kind=g.bar_kind[out], area=g.area[out],
                     diameter=g.diameter[out])
    check_mechanism(kept)  # no free part left
    assert np.array_equal(keep_connected(g, np.ones(g.n_bars, bool), a), np.ones(g.n_bars, bool))


def test_stool_unit_optimization():
    """The default optimization of a whole stool unit (free topology, staged: the areas at the
    initial geometry, then the shape of the kept bars; combined-stress rows at the design
    load) stops at IPOPT's acceptable level in both stages: fabricable, lighter, straight bars
    removed, stronger by the combined criterion. Measured 2026-12-22 with the node positions
    perturbed by 0, 1e-9 and 1e-7 m: 105-144 iterations in all, 0.4488-0.4499 kg of 0.574
    (-21.6 to -21.8 %), 14 bars removed, collapse factor 2.04 -> 2.86-2.88 (first yield).
    Before the staging and the area-weighted KS row, one joint run needed 360-500 iterations
    and ended at 0.501-0.518 kg with 7-9 bars removed depending on round-off. Bounds: the
    weight within 2 % of the measured, the bar count within 2, the factor 10 % below."""
    from fabflow.nodes.frame.collapse import collapse_load

    f = stool_unit()
    res = optimize_frame(f, OptParams())
    fig = res.report.figures
    assert fig["staged"]
    assert fig["areas_ipopt_status"] in (0, 1) and fig["shape_ipopt_status"] in (0, 1)
    assert res.status in (0, 1), res.status
    assert fig["fabricable"]
    assert 12 <= fig["removed_bars"] <= 16
    assert fig["weight_after_kg"] < 0.80 * fig["weight_before_kg"]
    before, after = collapse_load(f), collapse_load(res.frame, fig["a_max"])
    assert after.factor >= max(2.5, before.factor)


def test_ks_row_lets_straight_bars_vanish(small):
    """With vanishing factors t the KS row aggregates (1/ρ) log Σ t e^{ρ g}: a straight bar
    at t → 0 drops out of it, so with every other straight bar gone the row equals the KS
    over the kept bars' rows alone. KS over the products t·g (the former form) counts each
    vanished bar's three 0 rows as e^0 = 1 and sits about log(3 × removed)/ρ above it, an
    infeasible row for any frame with a removed bar: it kept the bars at a few per cent of
    a_max (stool unit: 7 bars removed instead of 14-21). A bar at t keeps its rows to within
    log(1/t)/ρ: one whose rows stay far violated (g ≫ 0) must vanish exponentially."""
    f = stool_unit()
    pr = FrameProblem(f, OptParams(ks_rho=50.0))
    z = pr.z0.copy()
    G0 = pr._combined_g(np.real(pr._combined_state(pr._solve(z), derivatives=False)[0]))
    pick = []  # least used straight bars first, each whose removal keeps the removed ones'
    for i in np.argsort(G0[pr.s_idx].max(axis=1)):  # rows below 0.5 (no weak spot)
        zi = z.copy()
        zi[3 * pr.k + np.r_[pick, i].astype(int)] = 1e-30
        Gi = pr._combined_g(np.real(pr._combined_state(pr._solve(zi), derivatives=False)[0]))
        if Gi[pr.s_idx[np.r_[pick, i].astype(int)]].max() < 0.5:
            pick.append(i)
            z = zi
    gone = pr.s_idx[pick]
    assert len(gone) >= 5
    ks = pr.constraints(z)[pr.m_fab + 3 * len(pr.crit)]
    st = pr._solve(z)
    G = pr._combined_g(np.real(pr._combined_state(st, derivatives=False)[0]))
    # (1/ρ) log(1e-30) = -1.38: the removed bars' terms are below e^-40 of the largest
    assert G.max() > -0.9
    kept = np.setdiff1d(np.arange(f.n_bars), gone)
    ks_kept = pr._ks_rows(G[kept])[0]
    assert abs(ks - ks_kept) < 1e-8
    old = pr._ks_rows(G * pr._vanish(st)[:, None])[0]
    assert old - ks_kept > 0.5 * np.log(3 * len(gone)) / 50.0


def test_staged_area_run_starts_from_an_unfabricable_geometry():
    """The staged area run keeps the nodes where they are, so a fabrication row the start
    violates is constant there: it gets its start value as bound instead of making the area
    problem infeasible (table unit at 14 mm: IPOPT status 2 on insert_back 3.6e-3, no shape
    run). Straight bars of 60 mm against a 59.5 mm bound: the shape run shortens them."""
    from fabflow.nodes.frame.fabrication import FabParams

    f = stool_unit(3, 4)
    res = optimize_frame(f, OptParams(max_iter=100, fab=FabParams(straight_max=0.0595)))
    fig = res.report.figures
    assert fig["areas_ipopt_status"] in (0, 1), fig["areas_ipopt_message"]
    assert not fig["initial_fabricable"] and fig["fabricable"]


def test_params_are_frozen():
    p = OptParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.alpha = 2.0


def test_keep_collapse_raises_collapse_load():
    from fabflow.nodes.frame.collapse import collapse_load

    f = stool_unit(3, 5)
    # fixed topology: the optimized design is the final one (with free areas the bars below
    # area_threshold are removed afterwards; a straight bar at 2-6 % of a_max still ties the
    # frame, and removing five of them cost the combined collapse factor 25 %)
    res = optimize_frame(f, OptParams(keep_collapse=True, max_iter=80, fixed_topology=True))
    fig = res.report.figures
    assert fig["fabricable"]
    assert fig["weight_after_kg"] <= fig["weight_before_kg"]
    assert collapse_load(res.frame, fig["a_max"]).load >= collapse_load(f).load


def test_infeasible_problem_is_reported():
    # straight bars are 60 mm, the bound 50 mm, and nodes may move 1 mm only
    from fabflow.nodes.frame.fabrication import FabParams

    f = stool_unit(3, 4)
    res = optimize_frame(f, OptParams(max_iter=30, move_limit=0.001,
                                      fab=FabParams(straight_max=0.05)))
    assert res.status not in (0, 1)
    assert not res.report.figures["fabricable"]
    assert not res.report.checks["straight_max"]["passed"]
    assert res.report.checks["straight_max"]["bars"]


def test_target_matching_keeps_nodes_on_surface():
    from fabflow.nodes.frame.optimize import _closest

    f = stool_unit(3, 5)
    tgt = cylinder_target()
    free = ~f.support_mask.any(1)
    d0 = _closest(tgt, f.nodes)[1][free].mean()
    without = optimize_frame(f, OptParams(max_iter=40, w_target=0.0))
    with_t = optimize_frame(f, OptParams(max_iter=40, w_target=50.0), target=tgt)
    d_without = _closest(tgt, without.frame.nodes)[1][free].mean()
    d_with = _closest(tgt, with_t.frame.nodes)[1][free].mean()
    assert d0 < 5e-4  # the cylinder is a 64-gon
    assert d_with < 0.5 * d_without
    assert with_t.report.figures["objective_terms"]["target"] >= 0


def test_results_pickle_and_write(tmp_path):
    import pickle

    from fabflow.nodes.frame import nodes as N

    out = N.optimize(stool_unit(3, 4), max_iter=5)
    pickle.loads(pickle.dumps(out))
    files = write_value(out.history, tmp_path, "h")
    assert any(p.suffix == ".png" for p in files)
    files = write_value(out.frame, tmp_path, "f")
    assert (tmp_path / "f_tubes.obj").exists()
    header, arrays = out.frame.to_wire()
    back = type(out.frame).from_wire(header, arrays)
    assert np.allclose(back.nodes, out.frame.nodes) and len(back.chains) == 3


def test_fe_solve_is_cached_per_design(small):
    pr = FrameProblem(small, OptParams())
    z = _random_design(pr, 5)
    pr.objective(z)
    pr.gradient(z)
    pr.constraints(z)
    pr.jacobian(z)
    assert pr.n_solves == 1  # one solve for z (the initial C0 solve is not counted)
    pr.objective(z.copy())
    assert pr.n_solves == 1
    pr.objective(z + 1e-3)
    assert pr.n_solves == 2


def test_ipopt_failure_keeps_last_feasible(monkeypatch):
    from fabflow.nodes.frame import optimize as O

    def failing_solve(self, z0=None, cancel=None):
        self.last_feasible = np.array(self.z0)
        self.history.append({"iter": 0, "objective": 1.0, "inf_pr": 0.0, "inf_du": 0.0,
                             "time": 0.0, "violation": 0.0})
        return np.full(self.n, np.nan), {"status": -13, "status_msg": b"Invalid number"}

    monkeypatch.setattr(O.FrameProblem, "solve", failing_solve)
    f = stool_unit(3, 4)
    res = O.optimize_frame(f, OptParams())
    assert res.status == -13 and res.message == "Invalid number"
    assert res.report.figures["last_feasible_used"]
    assert res.report.figures["fabricable"]
    assert np.allclose(res.frame.nodes, f.nodes)


def test_cancel_stops_ipopt():
    from fabflow.engine import Cancelled, Context
    from fabflow.nodes.frame import nodes as N

    calls = {"n": 0}

    def cancelled():
        calls["n"] += 1
        return calls["n"] > 3

    with pytest.raises(Cancelled):
        N.optimize(stool_unit(3, 4), max_iter=100, ctx=Context(cancelled=cancelled))
    assert calls["n"] < 20
