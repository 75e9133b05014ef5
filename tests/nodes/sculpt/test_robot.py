"""UR5 model: FK against independent standard-DH code, Jacobians and Hessians against finite
differences, closed-form IK round trips, collision spheres, turntable."""

import numpy as np
import pinocchio as pin
import pytest

from fabflow.nodes.sculpt.kinematics import ik_ur, rot_axis, select_branches
from fabflow.nodes.sculpt.robot import link_spheres, load_ur5, make_robot
from fabflow.nodes.sculpt.tool import make_loop_tool

# UR5 (CB3) nominal standard DH, written out here independently of the package
D = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]
A = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
ALPHA = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]


def dh_fk(q):
    T = np.eye(4)
    for i in range(6):
        ct, st = np.cos(q[i]), np.sin(q[i])
        ca, sa = np.cos(ALPHA[i]), np.sin(ALPHA[i])
        Ai = np.array([[ct, -st * ca, st * sa, A[i] * ct],
                       [st, ct * ca, -ct * sa, A[i] * st],
                       [0, sa, ca, D[i]],
                       [0, 0, 0, 1]])
        T = T @ Ai
    return T


@pytest.fixture(scope="module")
def rb():
    return make_robot(make_loop_tool("semicircular", 0.02, 0.01))


def test_fk_matches_dh_random(rb):
    rng = np.random.default_rng(0)
    Q = rng.uniform(-np.pi, np.pi, (50, 6))
    T = rb.fk_tool0(Q)
    for i in range(50):
        np.testing.assert_allclose(T[i], dh_fk(Q[i]), atol=1e-9)


def test_fk_reference_values(rb):
    T = rb.fk_tool0(np.zeros((1, 6)))[0]
    np.testing.assert_allclose(T[:3, 3], [-0.81725, -0.19145, -0.00549], atol=1e-5)
    np.testing.assert_allclose(T[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-9)
    T = rb.fk_tool0(np.array([[0, -np.pi / 2, 0, -np.pi / 2, 0, 0]]))[0]
    np.testing.assert_allclose(T[:3, 3], [0, -0.19145, 1.00106], atol=1e-5)


def test_limits_from_model(rb):
    model, _ = load_ur5()
    np.testing.assert_allclose(rb.q_lo[:6], model.lowerPositionLimit)
    np.testing.assert_allclose(rb.v_max[:6], model.velocityLimit)
    assert np.all(rb.v_max[:6] > 3.0)


def test_point_jacobian_vs_pinocchio_and_fd(rb):
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.uniform(-2, 2, 6)
        k = rb.kin(q[None])
        # tool0 origin is a point on link 6
        p0 = rb.T_j6_tool0[:3, 3]
        P, J = rb.points(k, np.array([6]), p0[None])
        Jp = rb.frame_jacobian(q, "tool0")
        np.testing.assert_allclose(J[0, 0], Jp[:3], atol=1e-10)
        np.testing.assert_allclose(k.w[0].T, Jp[3:], atol=1e-10)
        # finite differences of a tool point, and of the tool axes
        loc = np.array([[0.003, 0.01, -0.004]])
        _, Jt = rb.tool_points(k, loc)
        U, dU = rb.tool_axes(k)
        h = 1e-6
        for j in range(6):
            e = np.zeros(6)
            e[j] = h
            kp, km = rb.kin((q + e)[None]), rb.kin((q - e)[None])
            fd = (rb.tool_points(kp, loc)[0] - rb.tool_points(km, loc)[0])[0, 0] / (2 * h)
            np.testing.assert_allclose(Jt[0, 0, :, j], fd, atol=1e-8)
            fdU = (kp.tool[0, :3, :3] - km.tool[0, :3, :3]) / (2 * h)
            for c in range(3):
                np.testing.assert_allclose(dU[0, c, :, j], fdU[:, c], atol=1e-8)


def test_kinematic_hessian_layout_vs_fd(rb):
    """pin 4.1 returns a column-major buffer: the reshaped Hessian must match FD of J."""
    model, _ = load_ur5()
    data = model.createData()
    fid = model.getFrameId("tool0")
    rng = np.random.default_rng(2)
    q = rng.uniform(-2, 2, 6)
    H = rb.frame_hessian(q, "tool0")

    def J(qq):
        pin.computeJointJacobians(model, data, qq)
        pin.framesForwardKinematics(model, data, qq)
        return pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)

    h = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        dJ = (J(q + e) - J(q - e)) / (2 * h)  # d J[:, l] / d q_k
        # linear part: d^2 p / dq_k dq_l is symmetric; compare H[:3, k, l] (either order)
        np.testing.assert_allclose(H[:3, :, k], dJ[:3], atol=1e-6)
    # and against the closed form w_a x (w_b x (p - o_b)), a = min, b = max
    pin.forwardKinematics(model, data, q)
    pin.framesForwardKinematics(model, data, q)
    p = data.oMf[fid].translation
    w = [data.oMi[j + 1].rotation[:, 2 if j in (0, 4) else 1] for j in range(6)]
    o = [data.oMi[j + 1].translation for j in range(6)]
    for k in range(6):
        for m in range(6):
            a, b = min(k, m), max(k, m)
            np.testing.assert_allclose(H[:3, k, m], np.cross(w[a], np.cross(w[b], p - o[b])),
                                       atol=1e-9)


def test_ik_roundtrip_all_branches():
    rng = np.random.default_rng(3)
    Q = rng.uniform(-np.pi, np.pi, (100, 6))
    T = np.array([dh_fk(q) for q in Q])
    S, ok = ik_ur(T)
    assert ok.sum(axis=1).min() >= 2
    for i in range(100):
        found = False
        for b in range(8):
            if ok[i, b]:
                np.testing.assert_allclose(dh_fk(S[i, b]), T[i], atol=1e-9)
                d = (S[i, b] - Q[i] + np.pi) % (2 * np.pi) - np.pi
                found |= np.abs(d).max() < 1e-6
        assert found, "the generating joint vector is one of the branches"


def test_ik_unreachable_flagged():
    T = np.eye(4)
    T[:3, 3] = [2.0, 0, 0]
    _, ok = ik_ur(T)
    assert not ok.any()


def test_branch_dp_continuous():
    # a smooth joint path -> FK -> IK -> DP recovers a continuous path
    s = np.linspace(0, 1, 40)
    Q = np.stack([0.3 + s, -1.2 - 0.3 * s, 1.4 + 0 * s, -1.5 + s, -1.3 + 0 * s, 3.0 + 0.5 * s], 1)
    T = np.array([dh_fk(q) for q in Q])
    S, ok = ik_ur(T)
    q, feas = select_branches(S, ok, q_start=Q[0])
    assert feas.all()
    assert np.abs(np.diff(q, axis=0)).max() < 0.1
    np.testing.assert_allclose(q, Q, atol=1e-6)


def test_spheres_cover_collision_meshes():
    import trimesh

    c, r, link = link_spheres()
    _, coll = load_ur5()
    assert 40 <= len(r) <= 64
    for g in coll.geometryObjects:
        if not g.meshPath.endswith(".stl"):
            continue
        v = np.asarray(trimesh.load(g.meshPath, force="mesh").vertices)
        sel = link == g.parentJoint
        d = np.linalg.norm(v[:, None] - c[sel][None], axis=2) - r[sel][None]
        assert d.min(axis=1).max() <= 1e-9  # every vertex inside some sphere of its link
    # radii in the ranges REFERENCES gives (upper arm 61-103 mm etc., conservative)
    assert 0.05 < r[link == 2].max() < 0.11
    assert r[link == 6].max() < 0.05


def test_self_pairs_skip_adjacent(rb):
    la = rb.spheres_link[rb.pairs[:, 0]]
    lb = rb.spheres_link[rb.pairs[:, 1]]
    assert np.all(np.abs(la - lb) >= 2)
    # rest pose is free of self collision and far from limits
    from fabflow.nodes.sculpt.collision import clearances

    c = clearances(rb, rb.q_rest[None, :6], 0.0)
    assert c["self"][0] > 0.01


def test_turntable_frames(rb):
    x = np.array([[0.5, 0.1, 0.2], [0.3, -0.2, 0.1]])
    th = 0.7
    xo = rb.to_object(x, th)
    np.testing.assert_allclose(rb.to_world(xo, th), x, atol=1e-12)
    h = 1e-6
    fd = (rb.to_object(x, th + h) - rb.to_object(x, th - h)) / (2 * h)
    np.testing.assert_allclose(fd, -np.cross(rb.turntable_axis, xo), atol=1e-8)
    np.testing.assert_allclose(rot_axis([0, 0, 1], np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    assert abs(rb.quantize_turntable(np.deg2rad(4.0)) - np.deg2rad(3.6)) < 1e-12


def test_numpy_chain_equals_pinocchio_fk(rb):
    q = np.random.default_rng(5).uniform(-3, 3, (30, 6))
    a, b = rb.kin(q), rb.kin(q, use_pinocchio=True)
    for f in ("Rl", "pl", "o", "w", "tool"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), atol=1e-12)


def test_ik_path_keeps_the_rest_poses_elbow_and_wrist_side(rb):
    """ik_path uses only the IK branches with the rest pose's signs of sin q3 and sin q5 (a
    joint-linear move from another branch to rest crosses a singularity), also when started
    next to a configuration on the other wrist side, which the nearest-branch choice alone
    would follow."""
    c = rb.turntable_center
    P = c + np.array([[0.0, y, 0.06] for y in np.linspace(-0.03, 0.03, 5)])
    F = np.repeat(np.diag([1.0, -1.0, -1.0])[None], len(P), 0)  # tool pointing down
    Q, ok = ik_ur(rb.tool0_targets(P, F))
    s5 = np.sign(np.sin(Q[:, :, 4]))
    side = np.sign(np.sin(rb.q_rest[[2, 4]]))
    assert (ok & (s5 != side[1])).any(1).all()  # the other wrist side reaches every pose
    flipped = Q[0][np.flatnonzero(ok[0] & (s5[0] != side[1]))[0]]
    q, feas = rb.ik_path(P, F, q_start=flipped)
    assert feas.all()
    assert (np.sign(np.sin(q[:, 2])) == side[0]).all()
    assert (np.sign(np.sin(q[:, 4])) == side[1]).all()
