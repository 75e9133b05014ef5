"""Export-time safety verification of a robot trajectory (RobotSculptor II).

Nothing the planner stored is trusted (not ``Trajectory.safe``, not its reports): every check
is evaluated again, independently of the planner's energy and its grids, on

* every sample of the trajectory,
* the motion between consecutive samples, interpolated linearly in joint space (what
  ``movej`` does), certified by conservative advancement element by element: each sphere
  pair, sphere, profile point and reach figure gets a bound on how much it can change along
  a move (the chain's joint-axis distances, :func:`_motion_bounds`); a move whose every
  element keeps enough slack at its two ends for that change is certified, any other is
  halved, down to moves where no point moves more than ``step``,
* every turntable turn: the arm stands still at the previous sample while the workpiece turns
  under it (certified the same way: only the workpiece clearances change).

Distances are 1-Lipschitz in the points, so between checked configurations a clearance can be
at most ``step / 2`` (a sphere pair: ``step``) below the checked minimum; ``step`` defaults to
1 mm and the bound is reported as ``interpolation_bound``. Workpiece distances are exact
within a cutoff (margin + the largest sphere radius + 2 cm) and lower bounds beyond it (a
12 mm grid of exact distances less its error bound screens the exact queries), which is all a
clearance test and an advancement step need.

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

from .distance import PrismDistance, exact_mesh_distance, obstacle_meshes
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
    """Minimum signed distance to a union of meshes: exact (closed form for prisms, open3d
    otherwise) for every point within ``cutoff`` of a mesh, a lower bound of it elsewhere.

    Lower bounds: the distance to a mesh's bounding box beyond it, and inside it (meshes other
    than prisms) a trilinear grid of exact distances at ``screen`` spacing less its error
    bound (sqrt(3)/2 spacing for a 1-Lipschitz distance, :class:`~.distance.DistanceGrid`):
    a point the grid places farther than ``cutoff`` is not queried exactly. The grid is built
    once per mesh content (``shared_mesh_grid``). A lower bound is all that a clearance test
    and a conservative advancement step need (below ``cutoff`` every value is exact)."""

    def __init__(self, meshes, cutoff: float, screen: float = 0.012) -> None:
        # prisms (the table, the drum) in closed form, other meshes by open3d: both exact
        self.md = [exact_mesh_distance(np.asarray(m.vertices, float),
                                       np.asarray(m.faces, np.int64)) for m in meshes]
        self.cutoff = cutoff
        self.screen = screen
        self._grids: dict = {}

    def _grid(self, md):
        g = self._grids.get(id(md))
        if g is None or g[0] is not md:
            from .distance import shared_mesh_grid

            g = (md, shared_mesh_grid(md, self.cutoff + self.screen, self.screen))
            self._grids[id(md)] = g
        return g[1]

    def _one(self, md, x: np.ndarray) -> np.ndarray:
        if isinstance(md, PrismDistance) or self.screen <= 0 or len(x) < 64:
            return md.query(x, cutoff=self.cutoff)[0]
        g = self._grid(md)
        hi = g.origin + g.h * (np.array(g.values.shape) - 1)
        inside = np.all((x >= g.origin) & (x <= hi), axis=1)
        d = np.empty(len(x))
        if (~inside).any():  # beyond the grid's pad: farther than cutoff from the box
            d[~inside] = md.query(x[~inside], cutoff=self.cutoff)[0]
        ii = np.flatnonzero(inside)
        if len(ii):
            lb = g.query(x[ii], grad=False)[0] - g.error_bound
            near = lb <= self.cutoff
            d[ii] = lb
            if near.any():
                d[ii[near]] = md._exact(x[ii[near]])[0]
        return d

    def __call__(self, x: np.ndarray) -> np.ndarray:
        d = np.full(len(x), np.inf)
        for md in self.md:
            d = np.minimum(d, self._one(md, x))
        return d


def _link_points(k, link, local) -> np.ndarray:
    """World positions (n, m, 3) of points fixed on links (7 = tool, rigid with joint 6)."""
    lk = np.minimum(np.asarray(link), 6)
    return np.einsum("nmab,mb->nma", k.Rl[:, lk], local) + k.pl[:, lk]


class _Layout:
    """The clearance elements of one configuration and the motion bounds of their points.

    Points: the collision spheres' centres, the cutting profile's points and the wrist centre
    (joint 5's origin). Elements, in groups (CHECKS order): self_collision (sphere pairs),
    obstacles (spheres of links >= 2), tool_obstacles (profile points), arm_workpiece
    (spheres of links 2-6), tool_workpiece (tool-handle spheres), reach (|sin q3|, |sin q5|,
    the wrist centre's distance from the base axis).

    ``chain[p, k]``: a bound on the distance of point p from joint k's origin (the lengths of
    the joint placements between them plus the point's offset on its link: a rigid chain),
    0 for joints that do not move it."""

    def __init__(self, rb, prof) -> None:
        from .robot import load_ur5

        Tt = rb.T_j6_tool
        self.prof_local = np.asarray(prof, float) @ Tt[:3, :3].T + Tt[:3, 3]
        ns, npf = len(rb.spheres_r), len(prof)
        self.link = np.concatenate([np.minimum(rb.spheres_link, 6), np.full(npf, 6), [5]])
        self.local = np.vstack([rb.spheres_c, self.prof_local, np.zeros((1, 3))])
        model, _ = load_ur5()
        tl = np.array([np.linalg.norm(model.jointPlacements[j + 1].translation)
                       for j in range(6)])
        P = len(self.link)
        chain = np.zeros((P, 6))
        off = np.linalg.norm(self.local, axis=1)
        for p in range(P):
            for k in range(int(self.link[p])):
                chain[p, k] = tl[k + 1:self.link[p]].sum() + off[p]
        self.chain = chain
        self.moves = chain > 0
        self.n_spheres, self.n_prof = ns, npf
        self.sph = np.arange(ns)
        self.prf = ns + np.arange(npf)
        self.wc = P - 1
        self.mov = np.flatnonzero(rb.spheres_link >= 2)
        self.arm = np.flatnonzero((rb.spheres_link >= 2) & (rb.spheres_link <= 6))
        self.tool = np.flatnonzero(rb.spheres_link == 7)
        self.pa, self.pb = rb.pairs[:, 0], rb.pairs[:, 1]
        sizes = [len(self.pa), len(self.mov), npf, len(self.arm), len(self.tool), 3]
        names = ("self_collision", "obstacles", "tool_obstacles", "arm_workpiece",
                 "tool_workpiece", "reach")
        edges = np.concatenate([[0], np.cumsum(sizes)])
        self.groups = {nm: slice(int(a), int(b)) for nm, a, b in
                       zip(names, edges[:-1], edges[1:], strict=True)}
        self.E = int(edges[-1])


def _layout(rb, prof) -> _Layout:
    key = (id(rb), np.asarray(prof).tobytes())
    lay = _LAYOUTS.get(key)
    if lay is None or lay[0] is not rb:
        _LAYOUTS.clear()
        lay = _LAYOUTS[key] = (rb, _Layout(rb, prof))
    return lay[1]


_LAYOUTS: dict = {}


def _config_elements(rb, lay: _Layout, Q, theta, obst: _Dist, wp: _Dist | None):
    """Per configuration (Q (n, 6) arm joints, theta (n,) turntable angles): every element's
    value (n, E) (clearances in metres, reach figures), and the motion geometry of the points
    at it: rho (n, P, 6) their distances from the joint axes, rho_t (n, P) from the turntable
    axis."""
    n = len(Q)
    k = rb.kin(Q)
    Pw = _link_points(k, lay.link, lay.local)          # (n, P, 3)
    Ps = Pw[:, lay.sph]
    r = rb.spheres_r
    v = np.empty((n, lay.E))
    g = lay.groups
    v[:, g["self_collision"]] = (np.linalg.norm(Ps[:, lay.pa] - Ps[:, lay.pb], axis=2)
                                 - r[lay.pa] - r[lay.pb])
    v[:, g["obstacles"]] = obst(Ps[:, lay.mov].reshape(-1, 3)).reshape(n, -1) - r[lay.mov]
    v[:, g["tool_obstacles"]] = obst(Pw[:, lay.prf].reshape(-1, 3)).reshape(n, -1)
    R = rot_axis(rb.turntable_axis, -np.asarray(theta, float))
    for name, ix in (("arm_workpiece", lay.arm), ("tool_workpiece", lay.tool)):
        if wp is None:
            v[:, g[name]] = np.inf
            continue
        Po = np.einsum("nab,nkb->nka", R, Ps[:, ix] - rb.turntable_center)
        v[:, g[name]] = wp(Po.reshape(-1, 3)).reshape(n, -1) - r[ix]
    wc = Pw[:, lay.wc]
    v[:, g["reach"]] = np.column_stack([np.abs(np.sin(Q[:, 2])), np.abs(np.sin(Q[:, 4])),
                                        np.linalg.norm(wc[:, :2] - k.o[:, 0, :2], axis=1)])
    d = Pw[:, :, None, :] - k.o[:, None, :, :]         # (n, P, 6, 3)
    rho = np.linalg.norm(np.cross(k.w[:, None, :, :], d), axis=3) * lay.moves[None]
    a = rb.turntable_axis
    dc = Pw - rb.turntable_center
    rho_t = np.linalg.norm(dc - (dc @ a)[..., None] * a, axis=2)
    return v, rho, rho_t


def _thresholds(st: VerifySettings, lay: _Layout, labels: np.ndarray) -> np.ndarray:
    """Per configuration and element (n, E): the value each element must reach."""
    g = lay.groups
    thr = np.empty((len(labels), lay.E))
    thr[:, g["self_collision"]] = st.self_margin - st.tolerance
    for name in ("obstacles", "tool_obstacles", "arm_workpiece"):
        thr[:, g[name]] = st.margin - st.tolerance
    tool_lam = np.where(np.asarray(labels) == FREE, st.margin, st.tool_margin)
    thr[:, g["tool_workpiece"]] = (tool_lam - st.tolerance)[:, None]
    thr[:, g["reach"]] = st.singular
    return thr


def _element_slack(rb, st, lay, X, labels, obst, wp, where, fails, mins):
    """Every check of configurations X (m, 7) (arm joints and turntable angle): records the
    minima and failures; returns per element the slack (m, E) (value less its threshold:
    negative fails) and the points' axis distances (rho (m, P, 6), rho_t (m, P))."""
    m = len(X)
    S = np.empty((m, lay.E))
    rho = np.empty((m, len(lay.link), 6))
    rho_t = np.empty((m, len(lay.link)))
    for s in range(0, m, st.chunk):
        sl = slice(s, s + st.chunk)
        v, rho[sl], rho_t[sl] = _config_elements(rb, lay, X[sl, :6], X[sl, 6], obst, wp)
        thr = _thresholds(st, lay, labels[sl])
        S[sl] = v - thr
        for name, g in lay.groups.items():
            vg = v[:, g].min(1)
            sg = S[sl, g].min(1)
            mins[name] = min(mins.get(name, np.inf), float(vg.min()))
            bad = np.flatnonzero(~(sg >= 0))  # NaN fails
            if len(bad):
                j = bad[np.argmin(sg[bad])]
                fails.append((name, float(vg[j]), float(vg[j] - sg[j]), int(where[sl][j]),
                              len(bad)))
    return S, rho, rho_t


def _evaluate(rb, st, X, labels, obst, wp, prof, where, fails, mins) -> np.ndarray:
    """Every clearance check of configurations X (m, 7) (arm joints and turntable angle);
    records minima and failures; returns the slack (m,) in metres of point motion: how far
    any robot point may move before a check can fail (negative: failing)."""
    lay = _layout(rb, prof)
    S, _, _ = _element_slack(rb, st, lay, X, labels, obst, wp, where, fails, mins)
    g = lay.groups
    out = np.full(len(X), np.inf)
    for name, sl in g.items():
        scale = 0.5 if name == "self_collision" else (st.reach_radius if name == "reach"
                                                      else 1.0)
        out = np.minimum(out, S[:, sl].min(1) * scale)
    return out


def _motion_bounds(rb, lay: _Layout, xa, xb, rho_a, rho_b, rt_a, rt_b) -> np.ndarray:
    """Per segment xa -> xb (s, 7) (joint-linear, the turntable linear too) and element: a
    bound (s, E) on how much the element's value can change along it (metres; reach:
    |sin q3|, |sin q5| and metres).

    A point p on the chain moves at |dp/ds| <= sum_k |dq_k| rho_k(s), rho_k its distance from
    joint k's axis. rho_k depends only on the joints beyond k, so along the segment
    rho_k(s) <= min(chain_k, rho_k(end) + sum_{j>k} |dq_j| chain_j) at either end. In the
    workpiece's (turning) frame the point moves at most |dtheta| (rho_t + the arm's motion)
    more; a sphere pair's distance changes at most by both spheres' motions."""
    dq = np.abs(xb[:, :6] - xa[:, :6])                       # (s, 6)
    C = lay.chain[None]                                       # (1, P, 6)
    cd = C * dq[:, None, :]
    tail = np.cumsum(cd[..., ::-1], axis=2)[..., ::-1] - cd   # sum_{j>k}
    Rk = np.minimum(C, np.minimum(rho_a, rho_b) + tail)
    D = (Rk * dq[:, None, :]).sum(2)                          # (s, P)
    dth = np.abs(xb[:, 6] - xa[:, 6])[:, None]
    Dt = D + dth * (np.minimum(rt_a, rt_b) + D)
    g = lay.groups
    out = np.empty((len(xa), lay.E))
    out[:, g["self_collision"]] = D[:, lay.pa] + D[:, lay.pb]
    out[:, g["obstacles"]] = D[:, lay.mov]
    out[:, g["tool_obstacles"]] = D[:, lay.prf]
    out[:, g["arm_workpiece"]] = Dt[:, lay.arm]
    out[:, g["tool_workpiece"]] = Dt[:, lay.tool]
    # the base joint turns the wrist centre about the base axis: its distance stays
    wc = (Rk[:, lay.wc, 1:] * dq[:, 1:]).sum(1)
    out[:, g["reach"]] = np.column_stack([dq[:, 2], dq[:, 4], wc])
    return out


def _certify(rb, st, xa, xb, labels, where, obst, wp, prof, fails, mins,
             batch: int = 1000) -> int:
    """Certify the straight segments xa -> xb (m, 7) in (arm joints, turntable) space by
    conservative advancement, element by element: an element (a sphere pair, a sphere against
    the obstacles or the workpiece, a profile point, a reach figure) whose change along the
    segment is bounded by D (:func:`_motion_bounds`) and whose endpoint slacks sum to at
    least D cannot fail anywhere on it (its value is D-Lipschitz in the segment parameter).
    A segment with an element that is neither certified nor moving at most ``step`` (a sphere
    pair: 2 step; |sin q3|, |sin q5|: step / reach_radius) is split in half; the endpoints'
    checks decide the rest (at most step/2 below a margin in between, a pair: step). Returns
    the number of configurations evaluated."""
    lay = _layout(rb, prof)
    stop = np.full(lay.E, st.step)
    stop[lay.groups["self_collision"]] = 2 * st.step
    r = lay.groups["reach"]
    stop[r.start:r.start + 2] = st.step / st.reach_radius
    count = 0
    for b0 in range(0, len(xa), batch):
        sl = slice(b0, b0 + batch)
        A, B, lab, wh = xa[sl], xb[sl], labels[sl], where[sl]
        sa, ra, ta = _element_slack(rb, st, lay, A, lab, obst, wp, wh, fails, mins)
        sb, rb_, tb = _element_slack(rb, st, lay, B, lab, obst, wp, wh, fails, mins)
        count += 2 * len(A)
        while len(A):
            D = _motion_bounds(rb, lay, A, B, ra, rb_, ta, tb)
            bad = ~((sa >= 0).all(1) & (sb >= 0).all(1))
            done = bad | ((sa + sb >= D) | (D <= stop)).all(1)
            keep = ~done
            if not keep.any():
                break
            A, B, sa, sb = A[keep], B[keep], sa[keep], sb[keep]
            ra, rb_, ta, tb = ra[keep], rb_[keep], ta[keep], tb[keep]
            lab, wh = lab[keep], wh[keep]
            M = 0.5 * (A + B)
            sm, rm, tm = _element_slack(rb, st, lay, M, lab, obst, wp, wh, fails, mins)
            count += len(M)
            A, B = np.vstack([A, M]), np.vstack([M, B])
            sa, sb = np.vstack([sa, sm]), np.vstack([sm, sb])
            ra, rb_ = np.concatenate([ra, rm]), np.concatenate([rm, rb_])
            ta, tb = np.vstack([ta, tm]), np.vstack([tm, tb])
            lab, wh = np.concatenate([lab, lab]), np.concatenate([wh, wh])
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
