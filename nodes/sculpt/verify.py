"""Export-time safety verification of a robot trajectory (RobotSculptor II).

Nothing the planner stored is trusted (not ``Trajectory.safe``, not its reports): every check
is evaluated again, independently of the planner's energy and its grids, on

* every sample of the trajectory,
* the motion between consecutive samples, interpolated linearly in joint space (what
  ``movej`` does) so densely that no collision sphere centre or tool point moves more than
  ``step`` between two checked configurations (bound: sum_k |dq_k| * ``reach_radius``),
* every turntable turn: the arm stands still at the previous sample while the workpiece turns
  under it, checked at angles dense enough that no workpiece point moves more than ``step``.

Distances are 1-Lipschitz in the points, so between checked configurations a clearance can be
at most ``step / 2`` (a sphere pair: ``step``) below the checked minimum; ``step`` defaults to
1 mm and the bound is reported as ``interpolation_bound``.

The checks (``margin`` etc. as in the planner's :class:`~.plan.PlanSettings`, each with the
planner's ``tolerance`` of 1 mm):

=====================  ===========================================================
self_collision         non-adjacent link-sphere pairs >= self_margin
obstacles              spheres of links >= 2 and the tool handle vs the table, the
                       turntable drum and extra obstacles (exact mesh distances:
                       closed form for prisms such as the table and the drum,
                       open3d RaycastingScene otherwise; not the planner's grid)
                       >= margin
tool_obstacles         the loop's cutting profile vs the same obstacles >= margin
arm_workpiece          spheres of links 2-6 vs the workpiece >= margin
tool_workpiece         tool-handle spheres vs the workpiece >= margin in free moves,
                       >= tool_margin while cutting (cut and interface samples)
joint_limits           every joint (and the turntable) within its limits
reach                  away from the UR5's workspace boundary and singularities:
                       elbow |sin q3| >= singular, wrist |sin q5| >= singular, wrist
                       centre >= singular metres off the base axis
joint_speed            |dq| / dt <= v_max per joint for the program's move times
turntable_steps        the turntable stands still along each toolpath; every turn is
                       a whole number of 1.8 degree steps
=====================  ===========================================================

The workpiece is the stock as the robot would really leave it: the trajectory is split into
its patches (``attrs['patch_of_sample']`` of ``sculpt.join``, else one patch); each patch is
checked against the stock carved by the *accepted* patches before it (a voxel model carved by
the same swept-loop removal as the preview), and only an accepted patch's cuts are carved. A
refused patch is cut out of the trajectory with its reason; the motion into every patch
(from the last accepted sample: the previous patch's last, or an earlier one across a refused
patch, or the start pose) is verified with that patch like every other move, with a stop at
the rest pose inserted when the direct move fails.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

from fabflow.nodes.errors import KernelError

from .distance import exact_mesh_distance, obstacle_meshes
from .kinematics import rot_axis
from .types import Trajectory

__all__ = ["VerifySettings", "PatchVerdict", "Verified", "verify_trajectory", "move_times",
           "trajectory_digest", "dense_configurations", "CHECKS"]

FREE = 0
CHECKS = ("self_collision", "obstacles", "tool_obstacles", "arm_workpiece", "tool_workpiece",
          "joint_limits", "reach", "joint_speed", "turntable_steps")


@dataclasses.dataclass(frozen=True)
class VerifySettings:
    margin: float = 0.01          # arm/tool vs workpiece and obstacles (m)
    self_margin: float = 0.005    # link spheres
    tool_margin: float = 0.003    # tool handle vs workpiece while cutting
    tolerance: float = 1e-3       # the planner's tolerance on every margin (m)
    step: float = 0.001           # largest point motion between checked configurations (m)
    reach_radius: float = 1.2     # bound on a point's distance from any joint axis (m)
    singular: float = 0.05        # reach: |sin q3|, |sin q5| and wrist-centre radius bound
    voxel: float = 0.002          # voxel size of the workpiece state between patches (m)
    cut_speed: float = 0.05       # program timing (see move_times)
    free_speed: float = 1.0
    joint_speed_limit: float = 3.0
    chunk: int = 20000            # configurations per batch


@dataclasses.dataclass
class PatchVerdict:
    """The verdict on one patch: its sample range in the input trajectory, whether it passed,
    its reasons when refused, and the smallest clearance/margin per check."""

    patch: int
    start: int
    stop: int
    passed: bool
    reasons: list
    figures: dict


@dataclasses.dataclass(frozen=True, eq=False)
class Verified:
    """A trajectory that passed :func:`verify_trajectory` (only its accepted patches), with the
    move times of the program, the verdict per patch and a digest of what was verified. Only
    :func:`verify_trajectory` makes one; the URScript export accepts nothing else and checks
    the digest (a trajectory changed after its verification is refused)."""

    trajectory: Trajectory
    dt: np.ndarray
    tool_xyz: np.ndarray
    verdicts: list
    figures: dict
    digest: str

    def matches(self) -> bool:
        return trajectory_digest(self.trajectory, self.dt) == self.digest


def trajectory_digest(traj: Trajectory, dt: np.ndarray) -> str:
    h = hashlib.blake2b(digest_size=16)
    for a in (np.asarray(traj.q, float), np.asarray(traj.labels, np.int64),
              np.asarray(traj.path_id, np.int64), np.asarray(dt, float)):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def move_times(q, labels, path_id, tool_xyz=None, times=None, cut_speed: float = 0.05,
               free_speed: float = 1.0, joint_speed_limit: float = 3.0) -> np.ndarray:
    """Time (s) of the move into each sample (dt[0] = 0): cutting moves (consecutive cut or
    interface samples of one toolpath) at ``cut_speed`` of the tool origin (``tool_xyz``;
    without it the trajectory's ``times``), never with a joint above ``joint_speed_limit``;
    free moves with the leading joint at ``free_speed``; at least 8 ms (the controller's
    cycle)."""
    q = np.asarray(q, float)
    lab = np.asarray(labels)
    pid = np.asarray(path_id)
    T = len(q)
    dt = np.zeros(T)
    for i in range(1, T):
        dq = np.abs(q[i, :6] - q[i - 1, :6]).max()
        cutting = lab[i] != FREE and lab[i - 1] != FREE and pid[i] == pid[i - 1]
        if cutting:
            if tool_xyz is not None:
                d = np.linalg.norm(tool_xyz[i] - tool_xyz[i - 1]) / cut_speed
            else:
                d = float(times[i] - times[i - 1])
            d = max(d, dq / joint_speed_limit)
        else:
            d = dq / free_speed
        dt[i] = max(d, 0.008)
    return dt


def dense_configurations(q: np.ndarray, step: float, reach_radius: float):
    """Joint-space linear interpolation between consecutive rows of q (n, 6): (configurations
    (m, 6), index of the move each belongs to (m,), its parameter s in [0, 1]). The samples
    themselves are included (s = 0 of each move, and the last sample)."""
    q = np.asarray(q, float)
    if len(q) < 2:
        return q.copy(), np.zeros(len(q), int), np.zeros(len(q))
    dq = np.diff(q, axis=0)
    n = np.maximum(1, np.ceil(np.abs(dq).sum(1) * reach_radius / step).astype(int))
    move = np.repeat(np.arange(len(dq)), n)
    start = np.repeat(np.cumsum(n) - n, n)
    s = (np.arange(int(n.sum())) - start) / np.repeat(n, n)
    Q = q[move] + s[:, None] * dq[move]
    Q = np.vstack([Q, q[-1:]])
    return Q, np.append(move, len(dq) - 1), np.append(s, 1.0)


class _Dist:
    """Minimum signed distance to a union of meshes; points farther than ``cutoff`` from a
    mesh's bounding box get the box distance (a lower bound, enough above every margin)."""

    def __init__(self, meshes, cutoff: float) -> None:
        # prisms (the table, the drum) in closed form, other meshes by open3d: both exact
        self.md = [exact_mesh_distance(np.asarray(m.vertices, float),
                                       np.asarray(m.faces, np.int64)) for m in meshes]
        self.cutoff = cutoff

    def __call__(self, x: np.ndarray) -> np.ndarray:
        d = np.full(len(x), np.inf)
        for md in self.md:
            d = np.minimum(d, md.query(x, cutoff=self.cutoff)[0])
        return d


def _link_points(k, link, local) -> np.ndarray:
    """World positions (n, m, 3) of points fixed on links (7 = tool, rigid with joint 6)."""
    lk = np.minimum(np.asarray(link), 6)
    return np.einsum("nmab,mb->nma", k.Rl[:, lk], local) + k.pl[:, lk]


def _config_clearances(rb, Q, theta, labels, obst: _Dist, wp: _Dist | None, prof) -> dict:
    """Per configuration: self, obstacle, loop-obstacle, arm-workpiece, handle-workpiece
    clearances and reach figures. theta (m,) turntable angles."""
    n = len(Q)
    k = rb.kin(Q)
    Ps = _link_points(k, rb.spheres_link, rb.spheres_c)
    r = rb.spheres_r
    a, b = rb.pairs[:, 0], rb.pairs[:, 1]
    out = {"self_collision": (np.linalg.norm(Ps[:, a] - Ps[:, b], axis=2) - r[a] - r[b]).min(1)}
    mov = np.flatnonzero(rb.spheres_link >= 2)
    d = obst(Ps[:, mov].reshape(-1, 3)).reshape(n, -1) - r[mov]
    out["obstacles"] = d.min(1)
    Tt = rb.T_j6_tool
    Pt = _link_points(k, np.full(len(prof), 6), prof @ Tt[:3, :3].T + Tt[:3, 3])
    out["tool_obstacles"] = obst(Pt.reshape(-1, 3)).reshape(n, -1).min(1)
    R = rot_axis(rb.turntable_axis, -np.asarray(theta, float))
    for name, sel in (("arm_workpiece", (rb.spheres_link >= 2) & (rb.spheres_link <= 6)),
                      ("tool_workpiece", rb.spheres_link == 7)):
        ix = np.flatnonzero(sel)
        if wp is None:
            out[name] = np.full(n, np.inf)
            continue
        Po = np.einsum("nab,nkb->nka", R, Ps[:, ix] - rb.turntable_center)
        out[name] = (wp(Po.reshape(-1, 3)).reshape(n, -1) - r[ix]).min(1)
    wc = k.o[:, 4]  # wrist centre (joint 5 origin)
    out["reach"] = np.minimum.reduce([np.abs(np.sin(Q[:, 2])), np.abs(np.sin(Q[:, 4])),
                                      np.linalg.norm(wc[:, :2] - k.o[:, 0, :2], axis=1)])
    return out


def _thresholds(st: VerifySettings, labels: np.ndarray) -> dict:
    tool_lam = np.where(labels == FREE, st.margin, st.tool_margin)
    n = len(labels)
    return {"self_collision": np.full(n, st.self_margin - st.tolerance),
            "obstacles": np.full(n, st.margin - st.tolerance),
            "tool_obstacles": np.full(n, st.margin - st.tolerance),
            "arm_workpiece": np.full(n, st.margin - st.tolerance),
            "tool_workpiece": tool_lam - st.tolerance,
            "reach": np.full(n, st.singular)}


_LIP = {"self_collision": 2.0, "obstacles": 1.0, "tool_obstacles": 1.0, "arm_workpiece": 1.0,
        "tool_workpiece": 1.0}


def _evaluate(rb, st, X, labels, obst, wp, prof, where, fails, mins) -> np.ndarray:
    """Every clearance check of configurations X (m, 7) (arm joints and turntable angle);
    records minima and failures; returns the slack (m,) in metres of point motion: how far
    any robot point may move before a check can fail (negative: failing)."""
    slack = np.full(len(X), np.inf)
    for s in range(0, len(X), st.chunk):
        sl = slice(s, s + st.chunk)
        c = _config_clearances(rb, X[sl, :6], X[sl, 6], labels[sl], obst, wp, prof)
        thr = _thresholds(st, labels[sl])
        for name, v in c.items():
            mins[name] = min(mins.get(name, np.inf), float(v.min()))
            bad = np.flatnonzero(v < thr[name])
            if len(bad):
                j = bad[np.argmin(v[bad] - thr[name][bad])]
                fails.append((name, float(v[j]), float(thr[name][j]), int(where[sl][j]),
                              len(bad)))
            if name == "reach":
                continue
            slack[sl] = np.minimum(slack[sl], (v - thr[name]) / _LIP[name])
        # reach: |sin q3|, |sin q5| change at most |dq| <= motion / reach_radius
        slack[sl] = np.minimum(slack[sl], (c["reach"] - st.singular) * st.reach_radius)
    return slack


def _certify(rb, st, xa, xb, labels, where, obst, wp, prof, fails, mins) -> int:
    """Certify the straight segments xa -> xb (m, 7) in (arm joints, turntable) space:
    conservative advancement. A segment whose largest point motion D (reach_radius * |dq|_1
    + turntable_radius_bound * |dtheta|) is at most the endpoints' summed slack cannot fail
    anywhere (every check is Lipschitz in the points' motion); otherwise it is split in half,
    down to D <= step, where the endpoints' checks decide (at most step/2 below a margin in
    between). Returns the number of configurations evaluated."""
    rho = st.reach_radius
    sa = _evaluate(rb, st, xa, labels, obst, wp, prof, where, fails, mins)
    sb = _evaluate(rb, st, xb, labels, obst, wp, prof, where, fails, mins)
    count = 2 * len(xa)
    while len(xa):
        D = rho * np.abs(xb[:, :6] - xa[:, :6]).sum(1) + rho * np.abs(xb[:, 6] - xa[:, 6])
        bad = (sa < 0) | (sb < 0)
        done = bad | (sa + sb >= D) | (D <= st.step)
        keep = ~done
        if not keep.any():
            break
        xa, xb, sa, sb = xa[keep], xb[keep], sa[keep], sb[keep]
        labels, where = labels[keep], where[keep]
        xm = 0.5 * (xa + xb)
        sm = _evaluate(rb, st, xm, labels, obst, wp, prof, where, fails, mins)
        count += len(xm)
        xa, xb = np.vstack([xa, xm]), np.vstack([xm, xb])
        sa, sb = np.concatenate([sa, sm]), np.concatenate([sm, sb])
        labels, where = np.concatenate([labels, labels]), np.concatenate([where, where])
    return count


def _segment_checks(rb, st, q, labels, pid, dt, obst, wp, prof, idx0: int) -> tuple:
    """Every check of one run of samples q (n, 7) (moves between consecutive samples
    included). Returns (failures, minima). ``idx0``: index of q[0] in the input trajectory."""
    fails: list = []
    mins: dict = {}
    n = len(q)
    # joint limits of the samples (linear interpolation stays within the box)
    lo, hi = rb.q_lo, rb.q_hi
    jl = np.minimum(q - lo, hi - q).min(1)
    mins["joint_limits"] = float(jl.min()) if n else np.inf
    if n and jl.min() < 0:
        bad = np.flatnonzero(jl < 0)
        fails.append(("joint_limits", float(jl.min()), 0.0, idx0 + int(bad[0]), len(bad)))
    # joint speed of the program's moves
    if n > 1:
        sp = np.abs(np.diff(q[:, :6], axis=0)) / np.maximum(dt[1:, None], 1e-12)
        ratio = (sp / rb.v_max[None, :6]).max(1)
        mins["joint_speed"] = float(1.0 - ratio.max())
        if ratio.max() > 1.0 + 1e-9:
            bad = np.flatnonzero(ratio > 1.0 + 1e-9)
            fails.append(("joint_speed", float(ratio.max()), 1.0, idx0 + int(bad[0]) + 1,
                          len(bad)))
    # turntable: still along a toolpath, whole steps otherwise
    dth = np.diff(q[:, 6]) if n > 1 else np.zeros(0)
    along = (pid[1:] >= 0) & (pid[1:] == pid[:-1]) if n > 1 else np.zeros(0, bool)
    moving = np.abs(dth) > 1e-9
    steps = dth / rb.turntable_step
    off = np.abs(steps - np.round(steps))
    bad = np.flatnonzero((moving & along) | (moving & (off > 1e-6)))
    mins["turntable_steps"] = float(off.max()) if len(off) else 0.0
    if len(bad):
        fails.append(("turntable_steps", float(dth[bad[0]]), 0.0, idx0 + int(bad[0]) + 1,
                      len(bad)))
    # the moves between samples. The program stops before a turntable turn: the table turns
    # with the arm at the sample before it, then the arm moves (two straight segments).
    X = np.asarray(q, float)
    segs_a, segs_b, lab_s, where = [X[:1]], [X[:1]], [labels[:1]], [np.zeros(1, int)]
    if n > 1:
        corner = X[:-1].copy()
        corner[:, 6] = X[1:, 6]
        turn = np.abs(X[1:, 6] - X[:-1, 6]) > 1e-9
        ia = np.flatnonzero(turn)
        segs_a.append(X[:-1][ia])
        segs_b.append(corner[ia])
        lab_s.append(labels[:-1][ia])
        where.append(ia + 1)
        # arm moves, split in halves that take the label of their nearer sample
        mid = 0.5 * (corner + X[1:])
        i = np.arange(n - 1)
        segs_a += [corner, mid]
        segs_b += [mid, X[1:]]
        lab_s += [labels[:-1], labels[1:]]
        where += [i, i + 1]
    xa, xb = np.vstack(segs_a), np.vstack(segs_b)
    mins["checked_configurations"] = _certify(rb, st, xa, xb, np.concatenate(lab_s),
                                      idx0 + np.concatenate(where), obst, wp, prof, fails,
                                      mins)
    return fails, mins


def _run_checks(rb, st, q, labels, pid, xyz, times, obst, wp, prof):
    """Move times of a run of samples, then every check of it."""
    dt = move_times(q, labels, pid, xyz, times, st.cut_speed, st.free_speed,
                    st.joint_speed_limit)
    return _segment_checks(rb, st, q, labels, pid, dt, obst, wp, prof, 0)


def _merge(fails: list) -> list:
    """One failure per check (the worst, with the counts summed), in the order of CHECKS."""
    by: dict = {}
    for f in fails:
        g = by.get(f[0])
        worse = g is None or (f[1] - f[2]) < (g[1] - g[2])
        if f[0] == "joint_speed":
            worse = g is None or f[1] > g[1]
        cnt = f[4] + (g[4] if g else 0)
        by[f[0]] = (*(f if worse else g)[:4], cnt)
    return [by[k] for k in CHECKS if k in by]


def _reason(f) -> str:
    name, v, thr, i, count = f
    if name == "joint_speed":
        return f"{name}: {v:.3g} x the joint's speed limit at sample {i} ({count} moves)"
    if name == "turntable_steps":
        return (f"{name}: the turntable turns {np.rad2deg(v):.4g} deg into sample {i} (along a "
                f"toolpath or not a whole 1.8 deg step; {count} moves)")
    if name == "joint_limits":
        return f"{name}: {v:.4g} rad beyond a joint limit at sample {i} ({count} samples)"
    if name == "reach":
        return (f"{name}: {v:.3g} from a singularity/workspace boundary (>= {thr:.3g} needed) "
                f"near sample {i} ({count} configurations)")
    return (f"{name}: clearance {v * 1000:.1f} mm < {thr * 1000:.1f} mm near sample {i} "
            f"({count} checked configurations)")


def verify_trajectory(robot, traj: Trajectory, stock_vertices, stock_faces,
                      settings: VerifySettings | None = None, extra_obstacles=None,
                      tool_xyz=None) -> Verified:
    """Verify every patch of ``traj`` against the stock as the robot would really leave it;
    return the accepted part (refused patches cut out) with the verdicts.

    robot: the RobotModel (:func:`~.robot.cell_model`); stock_vertices/faces: the blank the
    program starts from (object frame, watertight); extra_obstacles: meshes (world) beside
    the table and turntable. Raises KernelError when no patch is safe.
    """
    from .plan import _profile_points
    from .simulate import boundary_mesh, carve, voxelize

    st = settings or VerifySettings()
    if not (0.03 <= st.cut_speed <= 0.08):
        raise KernelError(f"cut_speed {st.cut_speed} m/s outside the 3-8 cm/s range")
    if not (0 < st.free_speed <= 1.0):
        raise KernelError(f"free_speed {st.free_speed} must be in (0, 1] rad/s")
    if st.step <= 0 or st.voxel <= 0:
        raise KernelError("the check step and the voxel size must be positive")
    T = len(traj)
    if T == 0:
        raise KernelError("the trajectory is empty: nothing to export")
    q = np.asarray(traj.q, float)
    if not np.isfinite(q).all():
        raise KernelError("the trajectory has non-finite joint values; plan it again")
    lab = np.asarray(traj.labels)
    pid = np.asarray(traj.path_id)
    pos = traj.attrs.get("patch_of_sample")
    pos = np.zeros(T, int) if pos is None or len(pos) != T else np.asarray(pos, int)
    cuts = np.flatnonzero(np.diff(pos) != 0) + 1
    runs = np.split(np.arange(T), cuts)
    xyz = robot.kin(q[:, :6]).tool[:, :3, 3]
    prof = _profile_points(robot)
    cutoff = st.margin + float(robot.spheres_r.max()) + 0.02
    obst = _Dist(obstacle_meshes(robot) + list(extra_obstacles or []), cutoff)
    V, F = np.asarray(stock_vertices, float), np.asarray(stock_faces, np.int64)
    vs = voxelize(V, F, st.voxel)

    class _Mesh:
        def __init__(self, v, f):
            self.vertices, self.faces = v, f

    wp_mesh = _Mesh(V, F)
    verdicts, kept = [], []
    last = None  # index of the last accepted sample
    for run in runs:
        wp = _Dist([wp_mesh], cutoff)
        # the move across from the last accepted sample (or from the start pose): checked
        # with this patch, also when the patch before was accepted (the transition between
        # two patches belongs to no patch's own samples)
        need_start = last is None and run[0] != 0
        anchor = 0 if need_start else last
        idx = np.concatenate([[anchor], run]) if anchor is not None else run
        fails, mins = _run_checks(robot, st, q[idx], lab[idx], pid[idx], xyz[idx],
                                  traj.times[idx], obst, wp, prof)
        fails = [(n, v, t, int(idx[min(i, len(idx) - 1)]), c) for n, v, t, i, c in fails]
        via_rest = False
        if fails and anchor is not None:  # try the move across through the rest pose
            rest = np.append(robot.q_rest[:6], q[anchor, 6])
            seg = np.vstack([q[anchor], rest, q[run]])
            sx = robot.kin(seg[:, :6]).tool[:, :3, 3]
            f2, m2 = _run_checks(robot, st, seg, np.concatenate([[FREE, FREE], lab[run]]),
                                 np.concatenate([[-1, -1], pid[run]]), sx, None, obst, wp,
                                 prof)
            if not f2:
                via_rest, fails, mins = True, [], m2
        passed = not fails
        reasons = [_reason(f) for f in _merge(fails)]
        figs = {(k if k == "checked_configurations" else f"min_{k}"): v
                for k, v in mins.items()}
        figs["samples"] = int(len(run))
        figs["via_rest"] = via_rest
        verdicts.append(PatchVerdict(int(pos[run[0]]), int(run[0]), int(run[-1]) + 1, passed,
                                     reasons, figs))
        if passed:
            if need_start:
                kept.append(("sample", anchor))
            if via_rest:
                kept.append(("rest", anchor))
            kept.append(("run", run))
            carve(vs, robot, Trajectory(q[run], lab[run], pid[run], traj.times[run], None))
            wp_mesh = _Mesh(*boundary_mesh(vs))
            last = int(run[-1])
    if last is None:
        why = "; ".join(f"patch {v.patch}: {v.reasons[0]}" for v in verdicts if v.reasons)
        raise KernelError(f"no patch of the trajectory passed the export checks, so no program "
                          f"is written ({why}); plan again with a larger margin, another "
                          f"turntable angle or without the failing toolpaths")
    sel, is_rest = [], []
    for kind, v in kept:
        items = list(v) if kind == "run" else [v]
        sel += items
        is_rest += [kind == "rest"] * len(items)
    sel = np.asarray(sel, int)
    is_rest = np.asarray(is_rest, bool)
    Qk = q[sel].copy()
    Qk[is_rest, :6] = robot.q_rest[:6]  # the table keeps its angle at an inserted rest stop
    labk = np.where(is_rest, FREE, lab[sel])
    pidk = np.where(is_rest, -1, pid[sel])
    xyzk = robot.kin(Qk[:, :6]).tool[:, :3, 3]
    dt = move_times(Qk, labk, pidk, xyzk, None, st.cut_speed, st.free_speed,
                    st.joint_speed_limit)
    attrs = {k: v for k, v in traj.attrs.items() if not (isinstance(v, (list, np.ndarray))
                                                          and len(v) == T)}
    attrs["patch_of_sample"] = np.where(is_rest, -1, pos[sel])
    attrs["source_sample"] = np.where(is_rest, -1, sel)
    attrs["tool_xyz"] = xyzk
    attrs["refused_patches"] = [v.patch for v in verdicts if not v.passed]
    out = Trajectory(Qk, labk, pidk, np.cumsum(dt), np.ones(len(Qk), bool), attrs)
    figs = {"patches": len(verdicts), "accepted": sum(v.passed for v in verdicts),
            "refused": [v.patch for v in verdicts if not v.passed],
            "samples_in": T, "samples_out": len(Qk),
            "interpolation_bound": st.step / 2, "tolerance": st.tolerance,
            "step": st.step, "voxel": st.voxel, "cut_speed": st.cut_speed,
            "free_speed": st.free_speed}
    return Verified(out, dt, xyzk, verdicts, figs, trajectory_digest(out, dt))
