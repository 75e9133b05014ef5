"""Export-time verification (sculpt/verify.py): an unsafe patch is refused, never appears in the
program (parsed back to joint targets and re-checked with open3d and a brute-force point-triangle
distance), the rest stays consistent, and no safe patch means no program."""

import re

import numpy as np
import pytest
import trimesh

from fabflow.nodes.errors import KernelError
from fabflow.nodes.sculpt.distance import obstacle_meshes
from fabflow.nodes.sculpt.robot import make_robot
from fabflow.nodes.sculpt.tool import make_loop_tool
from fabflow.nodes.sculpt.types import Trajectory
from fabflow.nodes.sculpt.urscript import trajectory_programs
from fabflow.nodes.sculpt.verify import VerifySettings, verify_trajectory

from ._sculpt_scenes import line_poses, slab


@pytest.fixture(scope="module")
def robot():
    return make_robot(make_loop_tool())


def _trajectory(rb, target, depths, ys):
    """rest -> (free, cut path k, free back to rest) per patch k; the cut 3 mm below the top
    plus ``depths[k]`` (a deep one drives the tool handle into the clay)."""
    rows, lab, pid, pos = [np.append(rb.q_rest[:6], 0.0)], [0], [-1], [0]
    rest = rb.q_rest[:6]
    for k, (dep, y) in enumerate(zip(depths, ys, strict=True)):
        tp = line_poses(target, y=y, z=0.04 - 0.003 - dep, n=15, path=k, patch=k)
        q, feas = rb.ik_path(rb.to_world(tp.positions, 0.0), tp.frames, q_start=rest)
        assert feas.all()
        for s in np.linspace(0, 1, 12)[1:-1]:
            rows.append(np.append(rest + s * (q[0] - rest), 0.0))
            lab.append(0), pid.append(-1), pos.append(k)
        for qi in q:
            rows.append(np.append(qi, 0.0))
            lab.append(2), pid.append(k), pos.append(k)
        for s in np.linspace(0, 1, 12)[1:]:
            rows.append(np.append(q[-1] + s * (rest - q[-1]), 0.0))
            lab.append(0), pid.append(-1), pos.append(k)
    Q = np.array(rows)
    # every sample flagged safe: the export must not trust the flags
    return Trajectory(Q, lab, pid, np.arange(len(Q)) * 0.1, np.ones(len(Q), bool),
                      {"patch_of_sample": np.array(pos)})


def _targets(progs):
    out = []
    for p in progs:
        for m in re.findall(r"movej\(\[([^\]]*)\]", p):
            out.append([float(x) for x in m.split(",")])
    return np.array(out)


def _point_triangle(P, A, B, C):
    """Brute-force distance of points P (n, 3) to every triangle (A, B, C) (m, 3) (Ericson's
    closest-point regions), minimum over the triangles."""
    best = np.full(len(P), np.inf)
    for s in range(0, len(P), 64):
        p = P[s:s + 64, None, :]
        ab, ac, ap = B - A, C - A, p - A
        d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
        bp = p - B
        d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
        cp = p - C
        d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
        va = d3 * d6 - d5 * d4
        vb = d5 * d2 - d1 * d6
        vc = d1 * d4 - d3 * d2
        den = np.where(np.abs(va + vb + vc) > 0, va + vb + vc, 1.0)
        v, w = vb / den, vc / den
        X = A + v[..., None] * ab + w[..., None] * ac  # interior
        regions = [
            ((d1 <= 0) & (d2 <= 0), A + 0 * p),
            ((d3 >= 0) & (d4 <= d3), B + 0 * p),
            ((d6 >= 0) & (d5 <= d6), C + 0 * p),
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0),
             A + np.clip(d1 / np.where(d1 - d3 != 0, d1 - d3, 1), 0, 1)[..., None] * ab),
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0),
             A + np.clip(d2 / np.where(d2 - d6 != 0, d2 - d6, 1), 0, 1)[..., None] * ac),
            ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
             B + np.clip((d4 - d3) / np.where((d4 - d3) + (d5 - d6) != 0,
                                              (d4 - d3) + (d5 - d6), 1), 0, 1)[..., None]
             * (C - B)),
        ]
        for mask, Y in reversed(regions):
            X = np.where(mask[..., None], Y, X)
        best[s:s + 64] = np.linalg.norm(p - X, axis=-1).min(1)
    return best


def _arm_clearances(rb, Q, theta, mesh):
    """Arm (links 2-6) sphere clearance to a mesh in the object frame, three ways: open3d
    unsigned distance, the brute-force point-triangle distance (both minus the radii)."""
    import open3d as o3d

    from fabflow.nodes.sculpt.kinematics import rot_axis

    k = rb.kin(Q)
    Ps, _ = rb.points(k, rb.spheres_link, rb.spheres_c)
    ix = np.flatnonzero((rb.spheres_link >= 2) & (rb.spheres_link <= 6))
    R = rot_axis(rb.turntable_axis, -np.asarray(theta, float))
    Po = np.einsum("nab,nkb->nka", R, Ps[:, ix] - rb.turntable_center).reshape(-1, 3)
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                     o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    d_o3d = sc.compute_distance(o3d.core.Tensor(Po.astype(np.float32))).numpy()
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    d_bf = _point_triangle(Po, V[F[:, 0]], V[F[:, 1]], V[F[:, 2]])
    n = len(Q)
    return ((d_o3d.reshape(n, -1) - rb.spheres_r[ix]).min(1),
            (d_bf.reshape(n, -1) - rb.spheres_r[ix]).min(1))


def test_unsafe_patch_refused_and_never_exported(robot):
    target = slab()
    tr = _trajectory(robot, target, depths=(0.0, 0.03, 0.0), ys=(-0.04, 0.0, 0.04))
    ver = verify_trajectory(robot, tr, target.vertices, target.faces)
    passed = [v.passed for v in ver.verdicts]
    assert passed == [True, False, True]
    reasons = " ".join(ver.verdicts[1].reasons)
    assert "tool_workpiece" in reasons and "mm" in reasons
    progs = trajectory_programs(ver, "job")
    Q = _targets(progs)
    # every exported target comes from an accepted patch; none of patch 1's cut samples
    bad = tr.q[(tr.attrs["patch_of_sample"] == 1) & (tr.labels == 2), :6]
    dmin = np.abs(Q[:, None, :] - bad[None]).max(2).min()
    assert dmin > 1e-3
    assert len(Q) == len(ver.trajectory)
    # independent re-evaluation of the exported targets (open3d and brute force)
    exp = ver.trajectory
    np.testing.assert_allclose(Q, exp.q[:, :6], atol=1e-6)
    sample = np.unique(np.linspace(0, len(Q) - 1, 40).round().astype(int))
    d_o3d, d_bf = _arm_clearances(robot, Q[sample], exp.q[sample, 6], target)
    np.testing.assert_allclose(d_o3d, d_bf, atol=1e-5)  # open3d is float32
    assert d_bf.min() >= 0.01 - 1e-3
    # the exported program's joint speeds (parsed times) stay within the UR5's limits
    t = np.array([float(x) for p in progs for x in re.findall(r", t=([\d.]+)", p)])
    dq = np.abs(np.diff(Q, axis=0))
    assert (dq / t[:, None] <= robot.v_max[None, :6] + 1e-3).all()
    # obstacle clearance by brute force on the sampled targets (table + turntable drum)
    k = robot.kin(Q[sample])
    Ps, _ = robot.points(k, robot.spheres_link, robot.spheres_c)
    mov = np.flatnonzero(robot.spheres_link >= 2)
    P = Ps[:, mov].reshape(-1, 3)
    dob = np.full(len(P), np.inf)
    for m in obstacle_meshes(robot):
        V, F = np.asarray(m.vertices), np.asarray(m.faces)
        inside = trimesh.Trimesh(V, F).contains(P)
        d = _point_triangle(P, V[F[:, 0]], V[F[:, 1]], V[F[:, 2]])
        dob = np.minimum(dob, np.where(inside, -d, d))
    assert ((dob.reshape(len(sample), -1) - robot.spheres_r[mov]).min() >= 0.01 - 1e-3)


def test_verifier_minimum_matches_brute_force(robot):
    target = slab()
    tr = _trajectory(robot, target, depths=(0.0,), ys=(0.0,))
    ver = verify_trajectory(robot, tr, target.vertices, target.faces)
    (v,) = ver.verdicts
    assert v.passed
    d_o3d, d_bf = _arm_clearances(robot, tr.q[:, :6], tr.q[:, 6], target)
    # the verifier's minimum is over samples and interpolated moves: at most the samples' own
    assert v.figures["min_arm_workpiece"] <= d_bf.min() + 1e-5
    assert v.figures["min_arm_workpiece"] >= d_bf.min() - 0.01  # and close to it
    assert v.figures["checked_configurations"] >= len(tr)


def test_turntable_turn_along_a_path_and_speed_refused(robot):
    target = slab()
    tr = _trajectory(robot, target, depths=(0.0, 0.0), ys=(-0.03, 0.03))
    q = tr.q.copy()
    cut1 = np.flatnonzero((tr.attrs["patch_of_sample"] == 1) & (tr.labels == 2))
    q[cut1[5]:, 6] += np.deg2rad(1.0)  # turns along a toolpath, and not a 1.8 deg step
    tr2 = Trajectory(q, tr.labels, tr.path_id, tr.times, tr.safe, tr.attrs)
    ver = verify_trajectory(robot, tr2, target.vertices, target.faces)
    assert [v.passed for v in ver.verdicts] == [True, False]
    assert "turntable_steps" in " ".join(ver.verdicts[1].reasons)


def test_no_safe_patch_no_program(robot):
    target = slab()
    tr = _trajectory(robot, target, depths=(0.03,), ys=(0.0,))
    with pytest.raises(KernelError, match="no program"):
        verify_trajectory(robot, tr, target.vertices, target.faces)
    with pytest.raises(KernelError, match="3-8 cm/s"):
        verify_trajectory(robot, tr, target.vertices, target.faces,
                          VerifySettings(cut_speed=0.5))


def _layered_trajectory(rb, target, patches, turn_after_first, lift=0.06):
    """rest -> per path: above its start (``lift``), down, cut along x, up, rest; ``patches``:
    per patch a list of (y, depth below the top, x0, x1). After the first patch the turntable
    turns by ``turn_after_first`` with the arm at rest (and back into the next patch)."""
    rest = rb.q_rest[:6]
    top = float(np.asarray(target.vertices)[:, 2].max())
    rows, lab, pid, pos = [], [], [], []

    def add(q, label, path, patch, theta=0.0):
        rows.append(np.append(q, theta))
        lab.append(label), pid.append(path), pos.append(patch)

    add(rest, 0, -1, 0)
    path = 0
    for k, paths in enumerate(patches):
        for y, depth, x0, x1 in paths:
            tp = line_poses(target, y=y, z=top - depth, x0=x0, x1=x1, n=15, path=path, patch=k)
            up = np.array([0, 0, lift])
            P = np.vstack([tp.positions[:1] + up, tp.positions, tp.positions[-1:] + up])
            Fr = np.concatenate([tp.frames[:1], tp.frames, tp.frames[-1:]])
            q, feas = rb.ik_path(rb.to_world(P, 0.0), Fr, q_start=rest)
            assert feas.all()
            for s in np.linspace(0, 1, 8)[1:]:
                add(rest + s * (q[0] - rest), 0, -1, k)
            for s in np.linspace(0, 1, 6)[1:-1]:
                add(q[0] + s * (q[1] - q[0]), 0, -1, k)
            for qi in q[1:-1]:
                add(qi, 2, path, k)
            for s in np.linspace(0, 1, 6)[1:]:
                add(q[-2] + s * (q[-1] - q[-2]), 0, -1, k)
            for s in np.linspace(0, 1, 8)[1:]:
                add(q[-1] + s * (rest - q[-1]), 0, -1, k)
            path += 1
        if k == 0:
            add(rest, 0, -1, 0, turn_after_first)
    Q = np.array(rows)
    return Trajectory(Q, lab, pid, np.arange(len(Q)) * 0.1, np.ones(len(Q), bool),
                      {"patch_of_sample": np.array(pos)})


def test_refused_patch_leaves_its_clay_for_the_next_patches(robot):
    """Patch 0 lowers a band of the slab by 6 mm (five passes); patch 1 cuts deep in the middle
    of the band: its tool handle clears the clay only because patch 0 removed the band (alone
    on the blank it comes 6.8 mm close, below the 10 mm margin). When patch 0 is refused (a
    1 deg turntable turn, not a whole 1.8 deg step), its cuts are not made, so patch 1 must be
    refused too; a patch elsewhere (2) stays in the program."""
    target = slab(height=0.06)
    band = [(y, 0.006, -0.055, 0.055) for y in (-0.02, -0.01, 0.0, 0.01, 0.02)]
    deep = [(0.0, 0.032, -0.03, 0.03)]
    other = [(-0.055, 0.003, -0.03, 0.03)]
    ok = _layered_trajectory(robot, target, [band, deep, other], np.deg2rad(1.8))
    ver = verify_trajectory(robot, ok, target.vertices, target.faces)
    assert [v.passed for v in ver.verdicts] == [True, True, True]
    with_band = ver.verdicts[1].figures["min_tool_workpiece"]
    # the same deep patch on the uncut blank: too close
    alone = _layered_trajectory(robot, target, [deep, other], 0.0)
    v_alone = verify_trajectory(robot, alone, target.vertices, target.faces).verdicts
    assert [v.passed for v in v_alone] == [False, True]
    assert v_alone[0].figures["min_tool_workpiece"] < with_band - 0.003
    # patch 0 refused: patch 1 is checked against the blank as it really is
    bad = _layered_trajectory(robot, target, [band, deep, other], np.deg2rad(1.0))
    ver2 = verify_trajectory(robot, bad, target.vertices, target.faces)
    assert [v.passed for v in ver2.verdicts] == [False, False, True]
    assert "turntable_steps" in " ".join(ver2.verdicts[0].reasons)
    assert "tool_workpiece" in " ".join(ver2.verdicts[1].reasons)
    np.testing.assert_allclose(ver2.verdicts[1].figures["min_tool_workpiece"],
                               v_alone[0].figures["min_tool_workpiece"], atol=1e-9)
    # nothing of patches 0 and 1 is exported
    src = ver2.trajectory.attrs["source_sample"]
    pos = bad.attrs["patch_of_sample"]
    assert set(pos[src[src >= 0]]) <= {0, 2}
    assert not np.any((pos[src[src >= 0]] == 0) & (bad.labels[src[src >= 0]] != 0))


def test_move_between_two_accepted_patches_is_checked(robot):
    """The move from patch 0's last sample into patch 1's first belongs to neither patch's own
    samples; a 1 deg turntable turn there (not a whole step) refuses patch 1."""
    target = slab()
    tr = _trajectory(robot, target, depths=(0.0, 0.0), ys=(-0.03, 0.03))
    pos = tr.attrs["patch_of_sample"]
    q = tr.q.copy()
    q[np.flatnonzero(pos == 1)[0]:, 6] += np.deg2rad(1.0)
    ver = verify_trajectory(robot, Trajectory(q, tr.labels, tr.path_id, tr.times, tr.safe,
                                              tr.attrs), target.vertices, target.faces)
    assert [v.passed for v in ver.verdicts] == [True, False]
    assert "turntable_steps" in " ".join(ver.verdicts[1].reasons)
    q[np.flatnonzero(pos == 1)[0]:, 6] += np.deg2rad(0.8)  # 1.8 deg: a whole step, accepted
    ver = verify_trajectory(robot, Trajectory(q, tr.labels, tr.path_id, tr.times, tr.safe,
                                              tr.attrs), target.vertices, target.faces)
    assert [v.passed for v in ver.verdicts] == [True, True]


@pytest.mark.parametrize("where", ["workpiece", "obstacle"])
def test_a_move_between_two_safe_samples_through_a_solid_is_refused(robot, where):
    """The base joint turns the arm from +0.8 to -0.8 rad about its rest pose: both samples
    are far from a 15 mm ball placed where the tool handle passes at 0 rad (a workpiece: open3d
    distances behind the grid screen; an extra obstacle), the move between them drives the
    tool through it: refused (with the ball elsewhere, accepted)."""
    q_a, q_b = np.append(robot.q_rest[:6], 0.0), np.append(robot.q_rest[:6], 0.0)
    q_a[0] += 0.8
    q_b[0] -= 0.8
    tr = Trajectory(np.vstack([q_a, q_b]), [0, 0], [-1, -1], [0.0, 1.0], np.ones(2, bool))
    Ps, _ = robot.points(robot.kin(robot.q_rest[None, :6]), robot.spheres_link,
                         robot.spheres_c, jac=False)
    tool = Ps[0, np.flatnonzero(robot.spheres_link == 7)].mean(0)  # the tool handle
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.015)
    far = trimesh.creation.icosphere(subdivisions=3, radius=0.015)
    far.apply_translation([0.0, 0.0, -0.3])  # in the object frame: under the table top
    if where == "workpiece":  # object frame: the turntable at 0 rad
        ball.apply_translation(tool - robot.turntable_center)
        far = trimesh.creation.icosphere(subdivisions=3, radius=0.015)
        far.apply_translation([0.0, 0.0, 0.03])  # on the turntable, away from the tool
        args = [(ball.vertices, ball.faces, None), (far.vertices, far.faces, None)]
    else:
        ball.apply_translation(tool)
        stock = trimesh.creation.icosphere(subdivisions=2, radius=0.01)
        stock.apply_translation([0.0, 0.0, 0.03])
        args = [(stock.vertices, stock.faces, [ball]), (stock.vertices, stock.faces, [far])]
    for k, (V, F, extra) in enumerate(args):
        if k == 0:
            with pytest.raises(KernelError, match="no program"):
                verify_trajectory(robot, tr, V, F, extra_obstacles=extra)
        else:
            ver = verify_trajectory(robot, tr, V, F, extra_obstacles=extra)
            assert [v.passed for v in ver.verdicts] == [True]


def test_certificate_against_dense_brute_force_on_random_moves(robot):
    """Moves and turntable turns through and near six 15 mm clay balls (one workpiece: open3d
    distances behind the grid screen), each placed at the tool handle of a configuration c:
    c -+ delta (a dip between two safe configurations), random moves from c + delta, moves
    away from the ball, turns of the table with the arm at c. The conservative-advancement
    certificate agrees with a dense brute-force check (configurations every 1 mm of point
    motion, exact distances, no screen): a certified move never comes more than the
    documented interpolation bound below a margin, every move the brute force sees clearly
    below one is refused, every refusal is a real failure, and the certificate evaluates far
    fewer configurations."""
    from fabflow.nodes.sculpt.plan import _profile_points
    from fabflow.nodes.sculpt.verify import (
        _certify,
        _Dist,
        _element_slack,
        _layout,
        dense_configurations,
    )

    st = VerifySettings()
    prof = _profile_points(robot)
    lay = _layout(robot, prof)
    cutoff = st.margin + float(robot.spheres_r.max()) + 0.02
    rng = np.random.default_rng(3)
    C = []
    for y in (-0.07, 0.07):  # the balls 7 cm apart or more
        tp = line_poses(slab(), y=y, z=0.09, n=3, x0=-0.07, x1=0.07)
        q, feas = robot.ik_path(robot.to_world(tp.positions, 0.0), tp.frames,
                                q_start=robot.q_rest[:6])
        assert feas.all()
        C.append(q)
    C = np.column_stack([np.vstack(C), np.zeros(6)])
    hs = np.flatnonzero(robot.spheres_link == 7)
    Ps, _ = robot.points(robot.kin(C[:, :6]), robot.spheres_link, robot.spheres_c, jac=False)
    balls = []
    for i in range(len(C)):
        b = trimesh.creation.icosphere(subdivisions=2, radius=0.015)
        b.apply_translation(Ps[i, hs[len(hs) // 2]] - robot.turntable_center)  # theta = 0
        balls.append(b)
    wpm = trimesh.util.concatenate(balls)
    obst = _Dist(obstacle_meshes(robot), cutoff)
    wp = _Dist([wpm], cutoff)
    wp_exact = _Dist([wpm], cutoff, screen=0.0)

    def slack(X, lb):
        return _element_slack(robot, st, lay, X, np.full(len(X), lb), obst, wp_exact,
                              np.zeros(len(X), int), [], {})[0]

    A, B, lab = [], [], []
    for i in range(32):
        c = C[i % len(C)]
        d = np.zeros(7)
        d[rng.choice([0, 3, 4, 5])] = rng.choice([-1, 1]) * 0.1
        for _ in range(5):  # safe ends
            if (slack(np.vstack([c - d, c + d]), 0) >= 0).all():
                break
            d *= 1.4
        if i % 4 == 0:
            a, b = c - d, c + d
        elif i % 4 == 1:
            e = rng.normal(0, 1, 7)
            e[6] = 0.0
            a, b = c + d, c + d + e * rng.uniform(0.05, 0.3) / np.abs(e).sum()
        elif i % 4 == 2:  # away from the ball
            a, b = c + d, c + 2.5 * d
        else:
            a, b = c.copy(), c.copy()
            a[6], b[6] = robot.turntable_step * np.array([-1, 1]) * rng.integers(5, 30)
        A.append(a), B.append(b), lab.append(rng.integers(0, 3) * (i % 2))
    tol = np.full(lay.E, st.step / 2)
    tol[lay.groups["self_collision"]] = st.step
    r = lay.groups["reach"]
    tol[r.start:r.start + 2] = st.step / (2 * st.reach_radius)
    verdicts, dense_min, ends_safe, n_cert, n_dense = [], [], [], 0, 0
    for a, b, lb in zip(A, B, lab, strict=True):
        fails: list = []
        n_cert += _certify(robot, st, a[None], b[None], np.array([lb]), np.zeros(1, int),
                           obst, wp, prof, fails, {})
        verdicts.append(not fails)
        Q, _, _ = dense_configurations(np.vstack([a, b]), 0.001, 1.5)
        n_dense += len(Q)
        S = slack(Q, lb)
        dense_min.append(float((S / tol).min()))  # in units of the interpolation bound
        ends_safe.append(bool((S[[0, -1]] >= 0).all()))
    verdicts, dense_min, ends_safe = np.array(verdicts), np.array(dense_min), np.array(ends_safe)
    dips = ends_safe & (dense_min < -2.0)  # safe ends, a clear failure between them
    assert dips.sum() >= 6 and (ends_safe & (dense_min > 2.0)).sum() >= 5
    assert (dense_min[verdicts] >= -1.0 - 1e-9).all()  # certified: within the bound
    assert not verdicts[dense_min < -2.0].any()  # clearly failing: refused
    assert (dense_min[~verdicts] < 2.0).all()  # refused: a real failure (1 mm sampling)
    assert n_cert < n_dense / 10


def test_screened_workpiece_distance_is_exact_within_the_cutoff_and_a_lower_bound_beyond():
    """The verifier's workpiece distance behind its 12 mm grid screen, against the same
    distance queried exactly everywhere (open3d) on points around a bumpy block: equal
    wherever either is within the cutoff, a lower bound above it elsewhere."""
    from fabflow.nodes.sculpt.distance import MeshDistance
    from fabflow.nodes.sculpt.verify import _Dist

    from ._sculpt_scenes import heightfield_mesh

    m = heightfield_mesh(lambda x, y: 0.03 + 0.008 * np.sin(60 * x) * np.cos(45 * y), n=41)
    cutoff = 0.03
    scr = _Dist([m], cutoff)
    md = MeshDistance(m.vertices, m.faces)
    rng = np.random.default_rng(1)
    X = rng.uniform([-0.15, -0.15, -0.08], [0.15, 0.15, 0.15], (20000, 3))
    d = scr(X)
    ex = md._exact(X)[0]
    assert isinstance(scr.md[0], MeshDistance) and 0 < (ex < cutoff).mean() < 0.5
    within = (ex <= cutoff) | (d <= cutoff)
    np.testing.assert_allclose(d[within], ex[within], atol=1e-12)
    # open3d's closest points are float32: 1e-7 m is its rounding at these distances
    assert (d[~within] > cutoff).all() and (d[~within] <= ex[~within] + 1e-7).all()
    assert (d[~within] < ex[~within] - 1e-3).any()  # the screen answered these itself
