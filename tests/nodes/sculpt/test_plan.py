"""Planner: penalty functions, every energy term's gradient against finite differences, and
a small real plan in which the IK-initialised path collides and the planned one does not."""

import numpy as np
import pytest

from fabflow.nodes.sculpt import plan as P
from fabflow.nodes.sculpt.distance import obstacle_grid
from fabflow.nodes.sculpt.penalties import assemble, one_sided, smooth_step
from fabflow.nodes.sculpt.robot import make_robot
from fabflow.nodes.sculpt.tool import make_loop_tool

from ._sculpt_scenes import bar_obstacle, concat, line_poses, slab


@pytest.fixture(scope="module")
def rb():
    return make_robot(make_loop_tool("semicircular", 0.02, 0.01))


def test_smooth_step_shape_and_derivative():
    tau = 0.004
    d = np.linspace(0, 0.01, 2001)
    r, dr = smooth_step(d, tau, 2.0)
    E = r ** 2
    # quadratic near zero: E ~ w * 2 (d / tau)^2, constant w beyond tau, C1 at tau
    np.testing.assert_allclose(E[1:20], 2.0 * 2 * (d[1:20] / tau) ** 2, rtol=1e-3)
    assert np.allclose(E[d >= tau], 2.0)
    assert np.all(np.diff(E) >= -1e-12)
    fd = np.gradient(r, d)
    inner = (d > 1e-4) & (np.abs(d - tau) > 1e-4)
    np.testing.assert_allclose(dr[inner], fd[inner], rtol=2e-3, atol=1e-3)
    r, dr = one_sided(np.array([-0.01, 0.0, 0.005, 0.02]), 0.01, 4.0)
    np.testing.assert_allclose(r ** 2, 4.0 * np.array([0.02 ** 2, 0.01 ** 2, 0.005 ** 2, 0]))
    np.testing.assert_allclose(dr, [2, 2, 2, 0])


def _fd_check(pr, X, names=None, h=1e-6, rtol=2e-4, seed=0):
    rng = np.random.default_rng(seed)
    var = pr.var_of_sample
    nv = int((var >= 0).sum())
    blocks = P.evaluate(pr, X)
    checked = set()
    for b in blocks:
        if len(b.r) == 0 or (names and b.name not in names):
            continue
        r, J = assemble([b], var, nv)
        g = 2 * (J.T @ r)
        for trial in range(2):
            d = rng.normal(size=(nv, 6))
            Xp, Xm = X.copy(), X.copy()
            Xp[~pr.fixed] += h * d
            Xm[~pr.fixed] -= h * d

            def E(Y, name=b.name):
                return sum(float(c.r @ c.r) for c in P.evaluate(pr, Y, jac=False)
                           if c.name == name)
            fd = (E(Xp) - E(Xm)) / (2 * h)
            an = float(g @ d.reshape(-1))
            assert abs(an - fd) <= rtol * max(abs(fd), abs(an)) + 1e-6, (b.name, trial, an, fd)
        checked.add(b.name)
    return checked


def test_gradients_all_terms_fd(rb):
    target = slab()
    tp = line_poses(target, n=8)
    st = P.PlanSettings(n_free=3, n_inter=2)
    obst = obstacle_grid(rb, extra=[bar_obstacle(rb)])
    pr = P.build_problem(rb, tp, target, settings=st, obstacles=obst)
    rng = np.random.default_rng(4)
    X = pr.q0 + rng.normal(0, 0.01, pr.q0.shape)
    X[pr.fixed] = pr.q0[pr.fixed]
    pr.w = P.stage_weights(st, 1.0, 1.0)
    # widen margins so that every constraint family is active somewhere
    st.self_margin, st.margin, st.joint_margin = 0.15, 0.12, 6.0
    st.tool_margin, st.interp_tol, st.interp_tol_free = 0.05, 1e-6, 1e-6
    pr.delta[:] = 1e-3
    smooth = {"match_pos", "match_axis0", "match_axis1", "facing", "smooth", "jsmooth",
              "interp", "step", "reg", "self", "joint_lo", "joint_hi", "prime"}
    got = _fd_check(pr, X, smooth)
    assert got == smooth  # every term was active and checked
    # distance-query terms: open3d works in float32, use a larger step
    dist_terms = {"spheres_obstacles", "spheres_workpiece", "tool_obstacles",
                  "free_workpiece", "penetration"}
    got = _fd_check(pr, X, dist_terms, h=1e-5, rtol=5e-3)
    assert got == dist_terms


def test_gn_step_is_descent_on_banded_system(rb):
    target = slab()
    pr = P.build_problem(rb, line_poses(target, n=10), target, settings=P.PlanSettings())
    var = pr.var_of_sample
    nv = int((var >= 0).sum())
    r, J = assemble(P.evaluate(pr, pr.q0), var, nv)
    H = (J.T @ J).tocsr()
    # banded in time: couplings only between samples at most 2 apart
    rows, cols = H.nonzero()
    assert np.abs(rows // 6 - cols // 6).max() <= 2
    X = P.optimize(pr, pr.q0.copy(), 3)
    assert P.total_energy(P.evaluate(pr, X)) <= P.total_energy(P.evaluate(pr, pr.q0))


def test_small_plan_resolves_collision_and_reports_unreachable(rb):
    """One short cut over a flat workpiece; a bar over the path makes the IK-initialised
    (vertical tool) trajectory collide; the planned one is collision-free. A second path
    far outside the robot's reach is reported and left out. (Fixed turntable: the search,
    seeing the bar's exact distances, would turn the path out from under it.)"""
    target = slab()
    tp = concat(line_poses(target, n=12, path=0),
                line_poses(target, x0=1.5, x1=1.6, n=5, path=1))
    st = P.PlanSettings(turntable="fixed")
    res = P.plan(rb, tp, target, settings=st, extra_obstacles=[bar_obstacle(rb)])
    init, fin = res.initial_check, res.final_check
    assert not init["ok"].all()
    assert init["spheres_obstacles"].min() < st.margin - 1e-3
    assert fin["ok"].all()
    assert fin["spheres_obstacles"].min() >= st.margin - 1e-3
    assert fin["self"].min() >= 0 and fin["joint_margin"].min() > 0
    tr = res.trajectory
    assert tr.safe.all()
    assert 1 in res.report["unreachable"] and res.report["unreachable"][1]["samples"]
    assert set(np.unique(tr.path_id)) == {-1, 0}
    # the cut still follows the input path closely
    cut = res.problem.labels == 2
    assert np.nanmax(fin["pos_err"][cut]) < 0.02
    for k in ("time_distance", "time_kinematics", "time_solve"):
        assert res.report[k] > 0
    # tool tilted away from the bar (towards -y) in the middle of the path
    mid = np.flatnonzero(cut)[len(np.flatnonzero(cut)) // 2]
    assert fin["tool_obstacles"][mid] > 0 and res.X[mid].shape == (6,)


def test_turntable_search_reaches_a_path_fixed_angle_cannot(rb):
    # a short path 0.45 m from the turntable axis on the far side from the robot
    target = slab()
    tp = line_poses(target, x0=0.45, x1=0.49, n=5)
    ix = tp.paths()[0]
    fixed = P.PlanSettings(turntable="fixed", turntable_angle=0.0)
    th, feas = P.choose_turntable(rb, tp.positions[ix], tp.frames[ix], fixed)
    assert th == 0.0 and not feas.all()
    th, feas = P.choose_turntable(rb, tp.positions[ix], tp.frames[ix], P.PlanSettings())
    assert feas.all() and th != 0.0
    steps = th / rb.turntable_step
    assert abs(steps - round(steps)) < 1e-9  # a whole number of 1.8 degree steps


@pytest.mark.slow
def test_eye_concavity_initial_collides_planned_does_not():
    from ._sculpt_scenes import eye_scene

    rb = make_robot(make_loop_tool("semicircular", 0.008, 0.004))
    target, tp = eye_scene()
    res = P.plan(rb, tp, target, settings=P.PlanSettings())
    st = res.problem.settings
    assert res.initial_check["tool_workpiece"].min() < 0  # handle inside the clay at first
    assert res.final_check["ok"].all() and res.trajectory.safe.all()
    assert res.final_check["tool_workpiece"].min() >= st.tool_margin - 1e-3
    cut = res.problem.labels == 2
    err = res.final_check["pos_err"][cut]
    assert np.median(err) < 0.01  # away from the pit walls the path is kept


@pytest.mark.slow
def test_unresolvable_path_is_excluded_and_reported(rb):
    import trimesh

    target = slab()
    # a low block on the workpiece covering all of path 1 (far from path 0): the loop cannot
    # cut path 1 without entering it or leaving the path by more than max_deviation
    post = trimesh.creation.box(extents=[0.16, 0.14, 0.03])
    c = rb.turntable_center
    post.apply_translation([c[0], c[1] - 0.12, c[2] + 0.04 + 0.015])
    tp = concat(line_poses(target, y=0.06, n=8, path=0),
                line_poses(target, y=-0.12, n=8, path=1))
    # fixed turntable: rotating it would carry path 1 out from under the (static) block
    res = P.plan(rb, tp, target, settings=P.PlanSettings(iters_stage2=4, turntable="fixed"),
                 extra_obstacles=[post])
    assert 1 in res.report["excluded"] and res.report["excluded"][1]["samples"]
    assert set(res.report["excluded"][1]["samples"]) <= set(range(8, 16))
    assert set(np.unique(res.trajectory.path_id)) == {-1, 0}
    assert res.trajectory.safe.all()


def test_ik_initialisation_of_alternating_paths_is_clean(rb):
    """Several parallel paths in alternating directions: every path initialises in a
    collision-free configuration without reconfiguring inside a path."""
    target = slab()
    tps = []
    for k, y in enumerate(np.linspace(-0.05, 0.05, 6)):
        x0, x1 = (-0.05, 0.05) if k % 2 == 0 else (0.05, -0.05)
        tps.append(line_poses(target, y=y, x0=x0, x1=x1, n=10, path=k))
    pr = P.build_problem(rb, concat(*tps), target)
    assert pr.labels.max() == 2 and len(np.unique(pr.path_id)) == 7
    init = P.check_trajectory(pr, pr.q0)
    assert init["ok"].all()
    for k in range(6):
        q = pr.q0[pr.path_id == k]
        assert np.abs(np.diff(q, axis=0)).max() < 0.3
        assert np.all(np.abs(q[:, 2]) < np.pi)


@pytest.mark.slow
def test_paths_all_around_a_ball_rotate_the_turntable(rb):
    from ._sculpt_scenes import ball_scene

    target, tp = ball_scene()
    # the planner's whole patch (its fallbacks included): a path whose free move in cannot be
    # made safe among the others is planned again (e.g. alone, from and back to rest)
    rs, log, refused = P.plan_patch(rb, tp, target, settings=P.PlanSettings())
    assert not refused, (refused, log)
    res = P.merge_results(rs)
    tr = res.trajectory
    assert set(np.unique(tr.path_id[tr.labels == 2])) == {0, 1, 2, 3}
    assert tr.safe.all()
    th = tr.q[:, 6]
    for p in range(4):  # turntable fixed during each toolpath
        assert np.ptp(th[tr.path_id == p]) == 0.0
    turns = np.diff(th)[np.abs(np.diff(th)) > 1e-12]
    assert len(turns) >= 1
    steps = turns / rb.turntable_step
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert np.all(tr.labels[1:][np.abs(np.diff(th)) > 1e-12] == 0)  # only in free transitions


def test_planned_safe_is_export_safe(rb):
    """The planner checks with the export's distances and margins (exact obstacle distances
    where a margin test is decided, the moves between samples certified): the small plan past
    the bar is safe by the planner and every one of its samples passes sculpt.urscript's
    verification (nothing refused, nothing cut out, no rest stop inserted)."""
    from fabflow.nodes.sculpt.verify import verify_trajectory

    target = slab()
    st = P.PlanSettings(iters_stage2=6, turntable="fixed")
    res = P.plan(rb, line_poses(target, n=12), target, settings=st,
                 extra_obstacles=[bar_obstacle(rb)])
    tr = res.trajectory
    assert tr.safe.all() and res.final_check["moves_ok"].all()
    assert res.report["export_check_reasons"] == []
    ver = verify_trajectory(rb, tr, target.vertices, target.faces,
                            extra_obstacles=[bar_obstacle(rb)])
    assert [v.passed for v in ver.verdicts] == [True], ver.verdicts[0].reasons
    assert ver.figures["samples_out"] == len(tr) and not ver.verdicts[0].figures["via_rest"]
    np.testing.assert_array_equal(ver.trajectory.q, tr.q)
    # the planner's final clearances are the verification's at the samples (same meshes)
    fig = ver.verdicts[0].figures
    assert fig["min_obstacles"] <= res.final_check["spheres_obstacles"].min() + 1e-6
    assert fig["min_obstacles"] >= st.margin - 1e-3


def test_move_check_finds_a_collision_between_safe_samples(rb):
    """Half the samples at the rest pose turned +0.8 rad about the base, half at -0.8 rad; a
    box where the tool passes at 0 rad: every sample is clear of it (the planner's sample
    check passes), the base joint's move between the halves drives the tool through it (the
    export's move check fails there, and only there)."""
    import trimesh

    q_a, q_b = rb.q_rest[:6].copy(), rb.q_rest[:6].copy()
    q_a[0] += 0.8
    q_b[0] -= 0.8
    box = trimesh.creation.box(extents=[0.06, 0.06, 0.06])
    box.apply_translation(rb.kin(rb.q_rest[None, :6]).tool[0, :3, 3])
    target = slab()
    pr = P.build_problem(rb, line_poses(target, n=8), target, settings=P.PlanSettings(),
                         obstacles=obstacle_grid(rb, extra=[box]))
    N = len(pr.q0)
    X = np.where(np.arange(N)[:, None] < N // 2, q_a, q_b)
    pr.labels = np.zeros(N, int)
    pr.path_id = np.full(N, -1)
    pr.theta = np.zeros(N)
    chk = P.check_trajectory(pr, X)
    assert chk["ok"].all() and chk["spheres_obstacles"].min() > 0.015
    assert chk["tool_obstacles"].min() > 0.015
    ok, reasons = P.move_check(pr, X)
    assert not ok.all() and set(np.flatnonzero(~ok)) <= {N // 2 - 1, N // 2}
    assert any(r.startswith(("obstacles", "tool_obstacles")) for r in reasons), reasons
    ok_same, _ = P.move_check(pr, np.tile(q_a, (N, 1)))  # standing still: nothing fails
    assert ok_same.all()


def test_a_refused_path_names_the_check_that_failed():
    """The reason given for a path left out for its free move names the failing check at those
    samples, and says 'a move between its samples' when every sample passes (the failure is
    then the export's: collision between samples, reach/singularity or speed) instead of
    always blaming a collision."""
    st = P.PlanSettings()
    n = 4
    c = {"self_min": np.full(n, 1.0), "obstacles": np.full(n, 1.0),
         "tool_obstacles": np.full(n, 1.0), "arm_workpiece": np.full(n, 1.0),
         "tool_workpiece": np.full(n, 1.0), "joint_margin": np.full(n, 0.1)}

    def fin():
        return {"failures": P.sample_failures(st, **c, tool_lam=np.full(n, st.margin),
                                              deviates=np.zeros(n, bool))}

    assert P.failed_checks(fin(), [0, 1]).startswith("a move between its samples")
    c["self_min"][1] = st.self_margin - 0.01
    c["joint_margin"][3] = -0.01
    assert P.failed_checks(fin(), [0, 1]) == "self-collision"
    assert P.failed_checks(fin(), [1, 3]) == "self-collision, joint limits"
    c["arm_workpiece"][2] = st.margin - 0.005
    assert P.failed_checks(fin(), [2]) == "arm-workpiece clearance"
    assert P.failed_checks(fin(), [3]) == "joint limits"


def test_a_tiny_fallback_time_budget_refuses_and_the_program_is_still_verified():
    """sculpt.plan_sequence with a fallback time budget of 1 ns: a path out of reach gets no
    fallback attempt and is refused with the time budget named in its reason; the reachable
    path is planned, and the program passes the export's verification (the patch accepted,
    only path 0 cut, nothing unsafe)."""
    import trimesh

    from fabflow.nodes.sculpt import nodes as RN
    from fabflow.nodes.types import Mesh

    cell = RN.robot(RN.tool(profile="semicircular", width=0.02, depth=0.01))
    target = slab(height=0.04)
    b = trimesh.creation.box(extents=[0.16, 0.16, 0.046])
    b.apply_translation([0, 0, 0.023])
    stock = Mesh(b.vertices, b.faces)
    tp = concat(line_poses(target, n=8, path=0), line_poses(target, x0=1.5, x1=1.6, n=4, path=1))
    out = RN.plan_sequence(cell, [tp], target, stock, iters_stage1=10, iters_stage2=4,
                           fallback_time=1e-9)
    rep = out.reports[0]
    f, ref = rep.figures, rep.checks["no_refused_paths"]
    assert f["fallback_attempts"] == 0 and f["fallback_seconds"] == 0.0
    assert f["fallback_time"] == 1e-9 and f["fallback_budget"] == 30
    assert not ref["passed"] and list(ref["paths"]) == ["1"]
    assert ref["paths"]["1"].startswith("unreachable; the patch's fallback time budget (1e-09 s")
    tr = out.trajectories[0]
    assert tr.safe.all() and set(np.unique(tr.path_id[tr.labels == 2])) == {0}
    assert rep.checks["all_samples_safe"]["passed"]
    prog = RN.urscript(RN.join([tr]), cell, stock, name="budget")
    assert prog.verification["accepted"] == 1 and not prog.verification["refused"]
    assert prog.programs[0].startswith("def budget():")
