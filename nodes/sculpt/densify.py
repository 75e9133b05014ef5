"""Densify the cutting moves of a trajectory so that the robot follows the planned tool path.

The URScript export makes every sample a ``movej`` target: between two samples the joints move
linearly, q(s) = (1 - s) q_i + s q_(i+1) (the turntable angle too), and the loop leaves the
motion the planner meant, the tool pose interpolated in the workpiece's object frame (position
linear, rotation slerp). On a cutting move (consecutive non-free samples of one toolpath, the
moves the carved preview sweeps) :func:`move_deviation` measures the largest distance between
the loop's profile points (:func:`~.plan._profile_points`, the cutting profile) under the two
motions; :func:`densify` inserts, where it exceeds ``tol``, the intended pose at the move's
middle by the analytic IK (:func:`~.kinematics.ik_ur`) on the branch of the joint-linear
midpoint (same elbow / wrist / shoulder side, nearest solution), recursively, until every
sub-move is within ``tol`` or ``max_depth`` halvings were made. Moves it cannot bring within
``tol`` (no IK solution on the branch, a solution far from the joint-linear motion, the depth
limit) are reported, not hidden.

Inserted samples take the neighbours' path id, the label of the nearer neighbour, a time
interpolated in s (the segment's speed: the intended position is linear in s) and ``safe``
False: they are not verified here. The export (:func:`~.verify.verify_trajectory`) trusts no
flag and checks every sample and every joint-linear move again, inserted ones included.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from .kinematics import ik_ur, wrap_near
from .types import Trajectory

__all__ = ["object_poses", "cutting_moves", "intended_poses", "move_deviation", "densify",
           "DensifyResult"]

FREE = 0


def object_poses(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool origins (n, 3) and frames (n, 3, 3) in the object frame of joint states q (n, 7)
    (the turntable angle q[:, 6] maps the world into the object frame), as the carved preview
    computes them."""
    from .simulate import _object_poses

    q = np.atleast_2d(np.asarray(q, float))
    if len(q) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3, 3))
    return _object_poses(robot, q)


def cutting_moves(traj: Trajectory) -> np.ndarray:
    """(T-1,) bool: moves i -> i+1 between two non-free samples of the same toolpath (the
    moves the carved preview sweeps with the loop)."""
    lab = np.asarray(traj.labels)
    pid = np.asarray(traj.path_id)
    return (lab[:-1] != FREE) & (lab[1:] != FREE) & (pid[:-1] == pid[1:]) & (pid[:-1] >= 0)


def intended_poses(oa, Fa, ob, Fb, s) -> tuple[np.ndarray, np.ndarray]:
    """Intended tool poses at parameters s (n,) between (oa, Fa) and (ob, Fb) (each (n, 3) /
    (n, 3, 3) or broadcastable): position linear, rotation slerp (object frame)."""
    s = np.asarray(s, float)
    oa, ob = np.broadcast_to(oa, s.shape + (3,)), np.broadcast_to(ob, s.shape + (3,))
    Fa, Fb = np.broadcast_to(Fa, s.shape + (3, 3)), np.broadcast_to(Fb, s.shape + (3, 3))
    o = (1 - s)[..., None] * oa + s[..., None] * ob
    rel = np.einsum("...ba,...bc->...ac", Fa, Fb).reshape(-1, 3, 3)
    rv = Rotation.from_matrix(rel).as_rotvec().reshape(s.shape + (3,))
    step = Rotation.from_rotvec((s[..., None] * rv).reshape(-1, 3)).as_matrix()
    F = Fa @ step.reshape(s.shape + (3, 3))
    return o, F


def _deviation_at(robot, pts, qa, qb, oa, Fa, ob, Fb, u, sa, sb):
    """Largest profile-point distance (n,) at local parameter u (n,) of sub-moves qa -> qb
    (joint-linear in u) whose intended poses are those of the whole moves (oa, Fa) -> (ob, Fb)
    at s = sa + u (sb - sa)."""
    q = qa + u[:, None] * (qb - qa)
    oj, Fj = object_poses(robot, q)
    oi, Fi = intended_poses(oa, Fa, ob, Fb, sa + u * (sb - sa))
    d = (oj - oi)[:, None, :] + np.einsum("nab,kb->nka", Fj - Fi, pts)
    return np.linalg.norm(d, axis=2).max(axis=1)


def move_deviation(robot, pts, qa, qb, oa, Fa, ob, Fb, sa=None, sb=None, grid: int = 17,
                   refine: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Largest distance (n,) between the points ``pts`` (k, 3, tool frame) under the
    joint-linear motion qa -> qb (n, 7) and under the intended motion (position linear,
    rotation slerp in the object frame) of the whole moves (oa, Fa) -> (ob, Fb) restricted to
    s in [sa, sb] (default the whole move), and the local parameter u (n,) where it occurs.

    Sampled on ``grid`` values of u, then the best bracket refined by golden-section search
    (``refine`` steps: the bracket shrinks to 0.618^refine of a grid step)."""
    qa, qb = np.atleast_2d(qa), np.atleast_2d(qb)
    n = len(qa)
    if n == 0:
        return np.zeros(0), np.zeros(0)
    sa = np.zeros(n) if sa is None else np.asarray(sa, float)
    sb = np.ones(n) if sb is None else np.asarray(sb, float)
    ug = np.linspace(0.0, 1.0, grid)
    rep = np.repeat(np.arange(n), grid)
    uu = np.tile(ug, n)
    d = _deviation_at(robot, pts, qa[rep], qb[rep], oa[rep], Fa[rep], ob[rep], Fb[rep], uu,
                      sa[rep], sb[rep]).reshape(n, grid)
    k = d.argmax(axis=1)
    best, ubest = d[np.arange(n), k], ug[k]
    lo = ug[np.maximum(k - 1, 0)]
    hi = ug[np.minimum(k + 1, grid - 1)]
    g = (np.sqrt(5.0) - 1.0) / 2.0
    args = (qa, qb, oa, Fa, ob, Fb)
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1 = _deviation_at(robot, pts, *args, x1, sa, sb)
    f2 = _deviation_at(robot, pts, *args, x2, sa, sb)
    for _ in range(refine):
        left = f1 > f2  # the maximum lies in [lo, x2], else in [x1, hi]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        xn = np.where(left, hi - g * (hi - lo), lo + g * (hi - lo))
        fn = _deviation_at(robot, pts, *args, xn, sa, sb)
        x1, x2, f1, f2 = (np.where(left, xn, x2), np.where(left, x1, xn),
                          np.where(left, fn, f2), np.where(left, f1, fn))
    for x, f in ((x1, f1), (x2, f2)):
        up = f > best
        best, ubest = np.where(up, f, best), np.where(up, x, ubest)
    return best, ubest


@dataclasses.dataclass
class DensifyResult:
    """The densified trajectory, the figures, the moves left above tol, the inserted mask.

    The trajectory's attrs gain ``densified`` (T',) bool, ``densify_source`` (T',) the input
    sample each output sample follows (itself, or the start of its move) and ``densify_s``
    (T',) its parameter s along that move (0 for the input's own samples); every other
    per-sample attr is carried over from the source sample (``tool_xyz`` computed again by
    forward kinematics)."""

    trajectory: Trajectory
    figures: dict
    left: list  # [{"sample": i, "deviation": d, "reason": ...}] moves still above tol
    inserted: np.ndarray  # (T',) bool: samples inserted here


def _ik_near(robot, o, F, theta, q_ref):
    """Joint vectors (n, 7) putting the tool at object-frame poses (o, F) with turntable
    angles theta, on the branch of q_ref (n, 7) (signs of the shoulder offset, sin q3 and sin
    q5) nearest to it; ok (n,) False where that branch has no solution."""
    from .kinematics import rot_axis

    R = rot_axis(robot.turntable_axis, theta)
    pw = np.einsum("nab,nb->na", R, o) + robot.turntable_center
    Fw = R @ F
    Q, ok = ik_ur(robot.tool0_targets(pw, Fw))
    Qw = wrap_near(Q, q_ref[:, None, :6])
    side = np.sign(np.sin(q_ref[:, [2, 4]]))
    ok = ok & (np.sign(np.sin(Qw[:, :, 2])) == side[:, None, 0]) & \
        (np.sign(np.sin(Qw[:, :, 4])) == side[:, None, 1])
    w = np.array([3, 3, 2, 1, 1, 0.5])
    cost = np.where(ok, (w * (Qw - q_ref[:, None, :6]) ** 2).sum(2), np.inf)
    b = cost.argmin(axis=1)
    q6 = Qw[np.arange(len(b)), b]
    out = np.column_stack([q6, theta])
    return out, ok[np.arange(len(b)), b]


def densify(robot, traj: Trajectory, tol: float = 5e-4, max_depth: int = 6,
            max_joint_step: float = 0.5, pts=None) -> DensifyResult:
    """Insert intended poses into the cutting moves whose joint-linear motion leaves the
    intended motion by more than ``tol`` (metres, any profile point), halving recursively up
    to ``max_depth`` times. An inserted solution further than ``max_joint_step`` (rad, any
    joint) from the joint-linear midpoint is not used (the branch flips there): that move is
    reported as left above tol."""
    from .plan import _profile_points

    pts = _profile_points(robot) if pts is None else np.asarray(pts, float)
    q = np.asarray(traj.q, float)
    T = len(q)
    times = np.asarray(traj.times, float)
    moves = np.flatnonzero(cutting_moves(traj)) if T > 1 else np.zeros(0, int)
    o, F = object_poses(robot, q)
    # pending sub-moves: move index, global s range, joint ends, depth
    mv = moves.copy()
    sa, sb = np.zeros(len(mv)), np.ones(len(mv))
    qa, qb = q[mv], q[mv + 1]
    depth = 0
    inserted = {int(i): [] for i in moves}   # move -> [(s, q)]
    before = np.zeros(len(moves))
    final_dev = []   # deviation of every accepted sub-move
    final_move = []
    left = []
    fk_err = 0.0
    while len(mv):
        d, _ = move_deviation(robot, pts, qa, qb, o[mv], F[mv], o[mv + 1], F[mv + 1], sa, sb)
        if depth == 0:
            before = d.copy()
        over = d > tol
        done = ~over | (depth >= max_depth)
        for j in np.flatnonzero(done):
            final_dev.append(d[j])
            final_move.append(mv[j])
            if over[j]:
                left.append({"sample": int(mv[j]), "s": [float(sa[j]), float(sb[j])],
                             "deviation": float(d[j]), "reason": f"depth limit {max_depth}"})
        todo = np.flatnonzero(~done)
        if len(todo) == 0:
            break
        m = mv[todo]
        sm = 0.5 * (sa[todo] + sb[todo])
        om, Fm = intended_poses(o[m], F[m], o[m + 1], F[m + 1], sm)
        qmid = 0.5 * (qa[todo] + qb[todo])
        qn, ok = _ik_near(robot, om, Fm, qmid[:, 6], qmid)
        jump = np.abs(qn[:, :6] - qmid[:, :6]).max(axis=1)
        good = ok & (jump <= max_joint_step)
        if good.any():
            oc, Fc = object_poses(robot, qn[good])
            fk_err = max(fk_err, float(np.abs(oc - om[good]).max()),
                         float(np.abs(Fc - Fm[good]).max()))
        nxt = []
        for t, j in enumerate(todo):
            if not good[t]:
                final_dev.append(d[j])
                final_move.append(mv[j])
                why = ("no IK solution on the branch" if not ok[t] else
                       f"the IK solution is {jump[t]:.2f} rad from the joint-linear motion")
                left.append({"sample": int(mv[j]), "s": [float(sa[j]), float(sb[j])],
                             "deviation": float(d[j]), "reason": why})
                continue
            inserted[int(mv[j])].append((float(sm[t]), qn[t]))
            nxt.append((mv[j], sa[j], sm[t], qa[j], qn[t]))
            nxt.append((mv[j], sm[t], sb[j], qn[t], qb[j]))
        if not nxt:
            break
        mv = np.array([x[0] for x in nxt], int)
        sa = np.array([x[1] for x in nxt])
        sb = np.array([x[2] for x in nxt])
        qa = np.array([x[3] for x in nxt])
        qb = np.array([x[4] for x in nxt])
        depth += 1
    # assemble the densified trajectory
    lab, pid = np.asarray(traj.labels), np.asarray(traj.path_id)
    safe = np.asarray(traj.safe, bool)
    rows, src, svals = [], [], []
    for i in range(T):
        rows.append(q[i])
        src.append(i)
        svals.append(0.0)
        for s, qi in sorted(inserted.get(i, []), key=lambda x: x[0]):
            rows.append(qi)
            src.append(i)
            svals.append(s)
    src = np.asarray(src, int)
    svals = np.asarray(svals)
    ins = svals > 0
    nxt_i = np.minimum(src + 1, T - 1)
    Q = np.asarray(rows)
    L = np.where(ins & (svals > 0.5), lab[nxt_i], lab[src])
    t_new = np.where(ins, (1 - svals) * times[src] + svals * times[nxt_i], times[src])
    S = np.where(ins, False, safe[src])
    attrs = {}
    for k, v in traj.attrs.items():
        if isinstance(v, (list, np.ndarray)) and np.ndim(v) >= 1 and len(v) == T and T > 1:
            attrs[k] = np.asarray(v)[src]
        else:
            attrs[k] = v
    if "tool_xyz" in attrs:
        attrs["tool_xyz"] = robot.kin(Q[:, :6]).tool[:, :3, 3]
    attrs["densified"] = ins
    attrs["densify_source"] = src
    attrs["densify_s"] = svals
    out = Trajectory(Q, L, pid[src], t_new, S, attrs)
    fd = np.asarray(final_dev) if final_dev else np.zeros(0)
    figs = {"tol": float(tol), "max_depth": int(max_depth),
            "moves_checked": int(len(moves)),
            "moves_above_tol_before": int((before > tol).sum()),
            "moves_densified": int(sum(1 for v in inserted.values() if v)),
            "samples_added": int(ins.sum()), "samples_in": int(T), "samples_out": int(len(Q)),
            "max_deviation_before": float(before.max()) if len(before) else 0.0,
            "p95_deviation_before": float(np.percentile(before, 95)) if len(before) else 0.0,
            "median_deviation_before": float(np.median(before)) if len(before) else 0.0,
            "max_deviation_after": float(fd.max()) if len(fd) else 0.0,
            "moves_left_above_tol": int(len({x["sample"] for x in left})),
            "ik_fk_error": fk_err}
    return DensifyResult(out, figs, left, ins)
