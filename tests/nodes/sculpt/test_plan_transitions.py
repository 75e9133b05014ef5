"""Planner: the export's singularity distance in the energy, and free transitions planned move by
move with the export's own checks (retract, clearance pose, RRT-Connect)."""

import numpy as np
import pytest
import trimesh

from fabflow.nodes.sculpt import plan as P
from fabflow.nodes.sculpt import transitions as T
from fabflow.nodes.sculpt.distance import obstacle_grid
from fabflow.nodes.sculpt.robot import make_robot
from fabflow.nodes.sculpt.tool import make_loop_tool

from ._sculpt_scenes import concat, line_poses, slab


@pytest.fixture(scope="module")
def rb():
    return make_robot(make_loop_tool("semicircular", 0.02, 0.01))


def test_reach_figures_are_the_exports_and_signed_towards_the_rest_side(rb):
    """reach_figures gives the export's singularity distances (|sin q3|, |sin q5|, the wrist
    centre's distance from the base axis: verify's own computation), the sines signed towards
    the rest pose's side; its Jacobian matches central differences."""
    from fabflow.nodes.sculpt.verify import VerifySettings, _config_elements, _Dist, _layout

    rng = np.random.default_rng(3)
    Q = rb.q_rest[:6] + rng.normal(0, 0.8, (40, 6))
    F, J = P.reach_figures(rb, Q)
    lay = _layout(rb, P._profile_points(rb))
    v, _, _ = _config_elements(rb, lay, Q, np.zeros(len(Q)), _Dist([], 1.0), None)
    np.testing.assert_allclose(np.abs(F), v[:, lay.groups["reach"]], atol=1e-12)
    side = np.sign(np.sin(rb.q_rest[[2, 4]]))
    np.testing.assert_allclose(F[:, :2], side * np.sin(Q[:, [2, 4]]))
    assert VerifySettings().singular == P.PlanSettings().singular
    h = 1e-6
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = h
        fd = (P.reach_figures(rb, Q + dq)[0] - P.reach_figures(rb, Q - dq)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, :, k], fd, atol=1e-6)


def _small_problem(rb, obstacles=None, **kw):
    target = slab()
    st = P.PlanSettings(n_free=3, n_inter=2, **kw)
    return P.build_problem(rb, line_poses(target, n=8), target, settings=st,
                           obstacles=obstacles)


def test_reach_penalty_gradient_and_the_other_wrist_branch_is_penalised(rb):
    """The reach term's gradient matches finite differences; a sample turned onto the other
    wrist branch (sin q5 of the other sign, |sin q5| far above the export's bound) is
    penalised, and one near the wrist singularity fails the planner's sample check as the
    export's reach check would (the former planner had neither)."""
    from .test_plan import _fd_check

    pr = _small_problem(rb)
    rng = np.random.default_rng(5)
    X = pr.q0 + rng.normal(0, 0.01, pr.q0.shape)
    X[pr.fixed] = pr.q0[pr.fixed]
    pr.settings.singular = 1.5  # every sample active
    assert _fd_check(pr, X, {"reach"}) == {"reach"}
    pr.settings.singular = 0.05
    i = int(np.flatnonzero(pr.labels == P.FREE)[1])
    Y = pr.q0.copy()
    assert "reach" not in P.energy_terms(pr, Y)
    Y[i, 4] = -Y[i, 4]  # the other wrist branch: |sin q5| unchanged
    assert P.energy_terms(pr, Y)["reach"] > 1e5
    Y = pr.q0.copy()
    Y[i, 4] = -0.02  # 0.02 from the wrist singularity, on the rest side
    chk = P.check_trajectory(pr, Y)
    assert not chk["ok"][i] and chk["failures"]["reach (singularity)"][i]
    assert P.failed_checks(chk, [i]) == "reach (singularity)"


def _box_scene(rb):
    """The rest pose's base joint turned +-0.8 rad, a box where the tool passes at 0 rad:
    both ends clear, the joint-linear move between them drives the tool through it."""
    q_a, q_b = rb.q_rest[:6].copy(), rb.q_rest[:6].copy()
    q_a[0] += 0.8
    q_b[0] -= 0.8
    box = trimesh.creation.box(extents=[0.06, 0.06, 0.06])
    box.apply_translation(rb.kin(rb.q_rest[None, :6]).tool[0, :3, 3])
    pr = _small_problem(rb, obstacles=obstacle_grid(rb, extra=[box]))
    return pr, np.append(q_a, 0.0), np.append(q_b, 0.0)


def test_plan_transition_finds_a_certified_way_where_joint_linear_fails(rb):
    """Between two clear configurations whose joint-linear move hits a box, plan_transition
    returns samples whose moves the export's checks pass (and says how), no joint moving more
    than free_joint_step between two; the joint-linear move itself fails those checks."""
    pr, qa, qb = _box_scene(rb)
    ck = P.export_checker(pr)
    z = np.zeros(2, int)
    direct = P._export_failures(rb, ck, np.vstack([qa, qb]), z, np.full(2, -1))
    assert any(f[0] in ("obstacles", "tool_obstacles") for f in direct)
    W, how = T.plan_transition(pr, ck, qa, qb)
    assert W is not None, how
    assert not how.startswith("joint-linear")
    seq = np.vstack([qa, W, qb])
    assert P._export_failures(rb, ck, seq, np.zeros(len(seq), int), np.full(len(seq), -1)) == []
    assert np.abs(np.diff(seq[:, :6], axis=0)).max() <= pr.settings.free_joint_step + 1e-12


def test_rrt_connect_edges_pass_the_exports_checks(rb):
    """RRT-Connect alone (no retract, no clearance pose) joins the two ends around the box;
    every edge of its shortcut path is certified by the export's check."""
    pr, qa, qb = _box_scene(rb)
    ck = P.export_checker(pr)
    path = T._rrt_connect(rb, ck, qa, qb, np.random.default_rng(1), iters=400)
    assert path is not None
    np.testing.assert_allclose(path[0], qa)
    np.testing.assert_allclose(path[-1], qb)
    assert len(path) >= 3  # the direct edge fails, so the path has a via configuration
    assert all(T._edge_ok(rb, ck, a, b) for a, b in zip(path[:-1], path[1:], strict=True))


def test_splice_transition_keeps_the_problem_consistent(rb):
    """Replacing a free run by more samples shifts the cut pairs and triples with the samples
    they index, keeps every per-sample array the same length, and the energy evaluates."""
    pr = _small_problem(rb)
    X = pr.q0.copy()
    first, stop = T._free_runs(pr.labels)[0]
    lo, hi = first + 1, stop
    m = hi - lo + 5
    W = np.column_stack([np.linspace(X[lo - 1], X[hi], m + 2)[1:-1], np.zeros(m)])
    pr2, X2 = T.splice_transition(pr, X, lo, hi, W)
    shift = len(W) - (hi - lo)
    N2 = len(X) + shift
    for a in (pr2.q0, pr2.theta, pr2.labels, pr2.path_id, pr2.fixed, pr2.match_pos,
              pr2.match_axes, pr2.pose_index, X2):
        assert len(a) == N2
    assert len(pr2.delta) == N2 - 1
    np.testing.assert_array_equal(pr2.cut_pairs, pr.cut_pairs + shift)
    np.testing.assert_array_equal(pr2.cut_triples, pr.cut_triples + shift)
    np.testing.assert_array_equal(pr2.labels[pr2.cut_pairs], pr.labels[pr.cut_pairs])
    np.testing.assert_allclose(X2[pr2.cut_pairs], X[pr.cut_pairs])
    assert np.all(pr2.labels[lo:lo + len(W)] == P.FREE)
    assert P.total_energy(P.evaluate(pr2, X2)) > 0


def test_bridge_leaves_a_path_out_and_keeps_the_others_samples(rb):
    """Two paths; leaving out the second bridges from the first's last sample to the final
    rest pose with one transition the export's checks pass; the first path's samples are
    kept as they were (no re-plan), and no sample of the second is left."""
    target = slab()
    tp = concat(line_poses(target, y=0.03, n=8, path=0),
                line_poses(target, y=-0.03, n=8, path=1))
    pr = P.build_problem(rb, tp, target, settings=P.PlanSettings(turntable="fixed"))
    X = pr.q0.copy()
    ck = P.export_checker(pr)
    rep: dict = {}
    got = T.bridge_paths(pr, X, [1], ck, rep)
    assert got is not None, rep
    pr2, X2 = got
    assert 1 not in set(pr2.path_id.tolist()) and 0 in set(pr2.path_id.tolist())
    np.testing.assert_allclose(X2[pr2.path_id == 0], X[pr.path_id == 0])
    np.testing.assert_array_equal(pr2.labels[pr2.path_id == 0], pr.labels[pr.path_id == 0])
    last0 = int(np.flatnonzero(pr2.path_id == 0)[-1])
    run = np.arange(last0, len(X2))
    q = np.column_stack([X2[run], pr2.theta[run]])
    assert P._export_failures(rb, ck, q, pr2.labels[run], pr2.path_id[run]) == []
    np.testing.assert_allclose(X2[-1], rb.q_rest[:6])
    assert rep["transitions"][0]["bridges_path"] == 1 and rep["transitions"][0]["found"]
    assert len(pr2.cut_pairs) == int((pr2.labels == P.CUT).sum()) - 1
