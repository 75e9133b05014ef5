"""sculpt.densify: the joint-linear motion between movej targets kept within tol of the planned
tool path (pose interpolated in the object frame)."""

import numpy as np
import pytest

from fabflow.nodes.sculpt.densify import (
    _deviation_at,
    densify,
    intended_poses,
    move_deviation,
    object_poses,
)
from fabflow.nodes.sculpt.kinematics import rot_axis
from fabflow.nodes.sculpt.plan import _profile_points
from fabflow.nodes.sculpt.robot import make_robot
from fabflow.nodes.sculpt.tool import make_loop_tool
from fabflow.nodes.sculpt.types import Trajectory


@pytest.fixture(scope="module")
def robot():
    return make_robot(make_loop_tool())


def _cut_trajectory(rb, tilts_deg, x0=-0.03, x1=0.03, theta=0.3, z=0.04):
    """rest -> free approach -> a cut along x whose tool tilts (about the facing axis) by
    ``tilts_deg`` at its samples -> free back to rest, turntable at ``theta``."""
    n = len(tilts_deg)
    x = np.linspace(x0, x1, n)
    pos = np.stack([x, np.zeros(n), np.full(n, z)], 1)
    nrm, fac = np.array([0, 0, 1.0]), np.array([1.0, 0, 0])
    F0 = np.stack([nrm, fac, np.cross(nrm, fac)], 1)
    F = np.array([rot_axis(fac, np.deg2rad(a)) @ F0 for a in tilts_deg])
    Rt = rot_axis(rb.turntable_axis, theta)
    q, feas = rb.ik_path(rb.to_world(pos, theta), Rt @ F, q_start=rb.q_rest[:6])
    assert feas.all()
    rest = np.append(rb.q_rest[:6], theta)
    cut = np.column_stack([q, np.full(n, theta)])
    mid_a = 0.5 * (rest + cut[0])
    mid_b = 0.5 * (rest + cut[-1])
    Q = np.vstack([rest, mid_a, cut, mid_b, rest])
    lab = np.array([0, 0] + [2] * n + [0, 0])
    pid = np.array([-1, -1] + [7] * n + [-1, -1])
    t = np.cumsum(np.r_[0.0, np.full(len(Q) - 1, 0.25)])
    xyz = rb.kin(Q[:, :6]).tool[:, :3, 3]
    return Trajectory(Q, lab, pid, t, np.ones(len(Q), bool),
                      {"tool_xyz": xyz, "patch_of_sample": np.zeros(len(Q), int), "program": "x"})


def _brute(rb, pts, qa, qb, oa, Fa, ob, Fb, n=4001):
    u = np.linspace(0, 1, n)
    r = np.ones(n, int)
    return _deviation_at(rb, pts, qa[None] * r[:, None], qb[None] * r[:, None], oa, Fa, ob, Fb,
                         u, np.zeros(n), np.ones(n)).max()


def _cut_moves(tr):
    lab, pid = tr.labels, tr.path_id
    return np.flatnonzero((lab[:-1] != 0) & (lab[1:] != 0) & (pid[:-1] == pid[1:]))


def test_deviation_matches_dense_brute_force(robot):
    tr = _cut_trajectory(robot, [0, 30, -10, 20, 20])
    pts = _profile_points(robot)
    m = _cut_moves(tr)
    o, F = object_poses(robot, tr.q)
    d, _ = move_deviation(robot, pts, tr.q[m], tr.q[m + 1], o[m], F[m], o[m + 1], F[m + 1])
    brute = np.array([_brute(robot, pts, tr.q[i], tr.q[i + 1], o[i], F[i], o[i + 1], F[i + 1])
                      for i in m])
    # a tilting wrist leaves the chord by millimetres, the constant-tilt move far less
    assert brute[:3].min() > 2e-3 and brute[3] < brute[:3].min()
    # golden-section refinement is at least as good as 4001 samples, never above the truth by
    # more than the brute force's own sampling error (a deviation of a few mm, curvature
    # bounded: 1e-7 m)
    assert np.all(d >= brute - 1e-9)
    np.testing.assert_allclose(d, brute, atol=1e-7)


def test_wrist_swing_densified_every_sub_move_within_tol(robot):
    tol = 5e-4
    tr = _cut_trajectory(robot, [0, 30, -10, 20, 20])
    res = densify(robot, tr, tol=tol)
    out = res.trajectory
    f = res.figures
    assert f["moves_checked"] == 4 and f["moves_above_tol_before"] >= 3
    assert f["moves_left_above_tol"] == 0 and res.left == []
    assert f["samples_added"] == int(res.inserted.sum()) > 0
    assert f["max_deviation_before"] > 2e-3 and f["max_deviation_after"] <= tol
    pts = _profile_points(robot)
    o, F = object_poses(robot, out.q)
    m = _cut_moves(out)
    brute = np.array([_brute(robot, pts, out.q[i], out.q[i + 1], o[i], F[i], o[i + 1], F[i + 1])
                      for i in m])
    assert brute.max() <= tol + 1e-7
    # inserted samples: on the intended motion of their original move (FK = the intended pose)
    src, s = out.attrs["densify_source"], out.attrs["densify_s"]
    o0, F0 = object_poses(robot, tr.q)
    ins = np.flatnonzero(res.inserted)
    oi, Fi = intended_poses(o0[src[ins]], F0[src[ins]], o0[src[ins] + 1], F0[src[ins] + 1],
                            s[ins])
    np.testing.assert_allclose(o[ins], oi, atol=1e-9)
    np.testing.assert_allclose(F[ins], Fi, atol=1e-9)
    # labels / path ids of the neighbours, unverified, times strictly increasing, the
    # turntable still, the per-sample attrs carried over, tool_xyz from forward kinematics
    assert np.all(out.labels[ins] == 2) and np.all(out.path_id[ins] == 7)
    assert not out.safe[ins].any() and out.safe[~res.inserted].all()
    assert np.all(np.diff(out.times) > 0)
    np.testing.assert_allclose(out.q[ins, 6], 0.3)
    assert len(out.attrs["patch_of_sample"]) == len(out)
    np.testing.assert_allclose(out.attrs["tool_xyz"], robot.kin(out.q[:, :6]).tool[:, :3, 3])
    # the input's own samples kept, in order
    np.testing.assert_array_equal(out.q[~res.inserted], tr.q)


def test_move_within_tol_untouched(robot):
    tr = _cut_trajectory(robot, [10] * 13)  # 5 mm steps, constant tilt
    res = densify(robot, tr, tol=5e-4)
    assert res.figures["max_deviation_before"] < 5e-4
    assert res.figures["samples_added"] == 0 and res.figures["moves_densified"] == 0
    np.testing.assert_array_equal(res.trajectory.q, tr.q)
    np.testing.assert_array_equal(res.trajectory.times, tr.times)
    # free moves are never densified, however far they leave any line
    assert res.figures["moves_checked"] == 12


def test_depth_limit_reported_not_hidden(robot):
    tr = _cut_trajectory(robot, [0, 30, -10])
    res = densify(robot, tr, tol=1e-5, max_depth=1)
    assert res.figures["moves_left_above_tol"] == 2
    assert {x["reason"] for x in res.left} == {"depth limit 1"}
    assert res.figures["max_deviation_after"] > 1e-5
    assert res.figures["samples_added"] == 2  # one halving per move


def test_inserted_samples_are_verified_and_exported(robot):
    """The export trusts no flag: the inserted samples (safe False) are checked with every
    other sample and move, and exported once they pass."""
    from fabflow.nodes.sculpt.verify import verify_trajectory

    from ._sculpt_scenes import slab

    tr = _cut_trajectory(robot, [0, 20, -10, 15], z=0.04 - 0.003)
    res = densify(robot, tr, tol=5e-4)
    assert res.figures["samples_added"] > 0
    blank = slab()
    ver = verify_trajectory(robot, res.trajectory, blank.vertices, blank.faces)
    assert all(v.passed for v in ver.verdicts)
    exported = np.asarray(ver.trajectory.attrs["source_sample"])
    assert set(np.flatnonzero(res.inserted)) <= set(exported[exported >= 0])
    assert ver.figures["samples_in"] == len(res.trajectory)


def test_far_ik_solution_refused_and_reported(robot):
    """An IK solution further from the joint-linear midpoint than max_joint_step (a branch
    flip) is not inserted: the move stays as it is and is reported with the reason."""
    tr = _cut_trajectory(robot, [0, 30, -10])
    res = densify(robot, tr, tol=5e-4, max_joint_step=1e-6)
    assert res.figures["samples_added"] == 0
    assert res.figures["moves_left_above_tol"] == 2
    assert all("rad from the joint-linear motion" in x["reason"] for x in res.left)
    np.testing.assert_array_equal(res.trajectory.q, tr.q)
    assert res.figures["max_deviation_after"] == res.figures["max_deviation_before"]
