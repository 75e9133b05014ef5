"""Joint-space trajectory optimisation of the loop-tool robot (RobotSculptor II, after RoboCut).

The trajectory is a sequence of samples q_i (6 arm joints; the turntable angle is fixed per
toolpath and turns only in the free transitions between toolpaths, in 1.8 degree steps):

    rest | S_free | S_inter(in) S_cut(path 0) S_inter(out) | S_free | ... | S_free | rest

E = E_prime + E_constr + E_sec + E_match is a sum of squared residuals (see
:mod:`.penalties`); it is minimised by Gauss-Newton/Newton steps with a Levenberg-Marquardt
shift (start 1e-4, x10 whenever the step is not a descent direction or the halving line search
fails), solving the banded normal equations with a sparse LU (scipy.sparse.linalg.splu).

Stage 1 matches the input poses (quadratic penalty on tool position and the inclining/facing
axes); stage 2 fades that term out over a few rounds while the surface-matching term E_prime
(smooth step, quadratic near zero, constant beyond tau) fades in. The result is checked, not
trusted: every sample's clearances and joint margins are recomputed and the export's checks
run on the moves between them (:func:`move_check`). A free transition they fail is planned
again without the optimiser, move by move with the export's own checks
(:func:`.transitions.plan_transition`: joint-linear, a retreat along the tool axis to a
clearance height, the clearance pose above the rest pose, RRT-Connect). Offending toolpaths
are reported and left out: each with its transitions is bridged by one such certified
transition, the other paths' samples kept (:func:`.transitions.bridge_paths`); only when no
bridge is found are the remaining paths planned again (a free transition that still collides
after one denser re-plan leaves out the path it leads into). :func:`plan_patch` tries the
fallbacks on every path left out; a patch with no safe path is refused at its rest pose.

Terms (residual blocks, names as in the reports):
  match_pos, match_axis0/1   stage-1 pose matching (tool origin; inclining and facing axes),
                             1 % kept at the end so the style stays anchored
  prime                      target samples (every ~2 mm within half a tool width of the
                             paths) vs the closest segment of the swept profile (the toolsurface
                             is the cutting profile at ~2 mm resolution swept linearly between
                             consecutive cut samples), smooth step of width tau
  self                       link-sphere pairs not adjacent (SRDF) closer than self_margin +
                             plan_slack (the check: self_margin)
  spheres_obstacles          spheres of links >= 2 and the tool handle vs table + turntable
                             (+ extra obstacles): trilinear distance grid
  spheres_workpiece          the same spheres vs the workpiece (object frame): SDF grid during
                             the solve, exact open3d queries in the final check
  tool_obstacles             toolsurface (profile points) vs obstacles
  free_workpiece             profile points of S_free samples vs the workpiece
  penetration                profile points of S_cut/S_inter inside the target
  joint_lo/hi                joint limits minus joint_margin
  facing                     energy l sin^4 of the angle between facing and the cut's motion
                             (l = input spacing of the pair)
  smooth                     energy l |v_hat_{i+1} - v_hat_i|^2 ~ l alpha^2 along cuts
                             (l = median input spacing)
  jsmooth                    second differences in joint space (all samples)
  interp                     one-sided r_k (1 - cos(dq_k / 2)) above the interpolation tolerance
  step                       tool step above delta (cut: 2x the input spacing; free: 0.15 m)
  reg                        weak quadratic regulariser on joint steps
Weights, sample counts and the smooth step are design choices (the thesis does not publish
them); constraint weights (1e6) dominate, and the check decides.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from .collision import config_violation
from .distance import (
    DistanceGrid,
    MeshDistance,
    QueryTimer,
    exact_for_margin,
    obstacle_grid,
    shared_mesh_distance,
    shared_mesh_grid,
)
from .penalties import Block, assemble, one_sided, smooth_step
from .robot import RobotModel
from .types import ToolPoses, Trajectory

#: one line per planner attempt (INFO): long runs can be followed while they plan
LOG = logging.getLogger(__name__)

__all__ = ["PlanSettings", "Problem", "build_problem", "evaluate", "optimize", "plan",
           "check_trajectory", "PlanResult", "reach_figures", "plan_patch",
           "plan_sequence", "merge_results",
           "blade_angle", "FALLBACKS", "transition_paths", "refused_result", "order_patches"]

FREE, INTER, CUT = 0, 1, 2


@dataclasses.dataclass
class PlanSettings:
    margin: float = 0.01          # lambda: arm/tool clearance to workpiece and obstacles (m)
    self_margin: float = 0.005    # between link spheres
    tool_margin: float = 0.003    # tool handle vs workpiece while cutting
    joint_margin: float = 0.05    # rad
    tau: float = 0.004            # E_prime transition width (m)
    lift: float = 0.03            # S_inter height above the first/last pose (m)
    n_inter: int = 3
    n_free: int = 8
    delta_cut: float | None = None  # tool step bound while cutting (default 2x pose spacing)
    delta_free: float = 0.15
    interp_tol: float = 0.002     # joint-interpolation tolerance (m), sagitta r (1 - cos(b/2))
    interp_tol_free: float = 0.01  # same for free transitions
    free_joint_step: float = 0.15  # rad per free step used to size each transition
    target_spacing: float = 0.002
    iters_stage1: int = 25
    iters_stage2: int = 10
    fade_rounds: int = 3
    match_final: float = 0.01     # fraction of the pose-matching weight kept in the end (style)
    turntable: str = "search"     # "fixed" (only turntable_angle) or "search" (1.8 deg steps)
    turntable_angle: float = 0.0  # rad
    w_match: float = 1e4
    w_orient: float = 30.0
    w_prime: float = 30.0
    w_constr: float = 1e6
    w_facing: float = 1.0
    w_smooth: float = 0.05
    w_jsmooth: float = 0.1
    w_interp: float = 1e4
    w_step: float = 1e4
    w_reg: float = 1e-3
    replan: bool = True
    max_deviation: float = 0.05   # cut samples farther than this from their input pose fail
    workpiece_grid: float = 0.004  # spacing of the workpiece SDF grid for arm spheres (0: exact)
    debug: bool = False           # also check the trajectory after stage 1 (report key)
    blade: str = "poses"          # "poses" (ToolPoses attrs "blade_angle"), "bottom", "side"
    side_angle: float = np.deg2rad(60.0)  # side blade: tool turned about facing (rad)
    tilt: float = 0.0             # re-orientation of the loop about facing on top (rad)
    # the clearance penalties (obstacles, arm/free tool vs workpiece) aim this far above
    # margin: the samples keep headroom for the moves between them, which the export (and the
    # final move check) verifies against margin - 1 mm (m)
    plan_slack: float = 0.003
    # the export's reach check (|sin q3|, |sin q5|, wrist centre off the base axis >= singular)
    # as a penalty aiming reach_slack above it, signed: the elbow and wrist stay on the rest
    # pose's side (a sample on the other side would be joined to its neighbours through
    # sin = 0, which the export refuses)
    singular: float = 0.05
    reach_slack: float = 0.02
    # free transitions still unsafe after the optimisation are planned again with the
    # export's checks (plan_transition: retract, rest pose, RRT-Connect)
    plan_transitions: bool = True


@dataclasses.dataclass
class Timers:
    distance: float = 0.0
    kinematics: float = 0.0
    solve: float = 0.0
    assemble: float = 0.0
    evaluations: int = 0
    iterations: int = 0


@dataclasses.dataclass
class Problem:
    robot: RobotModel
    settings: PlanSettings
    q0: np.ndarray           # (N, 6) initial arm joints
    theta: np.ndarray        # (N,) turntable angle per sample
    labels: np.ndarray       # (N,)
    path_id: np.ndarray      # (N,)
    fixed: np.ndarray        # (N,) bool
    match_pos: np.ndarray    # (N, 3) world target of the tool origin (nan: none)
    match_axes: np.ndarray   # (N, 3, 3) world target axes
    cut_pairs: np.ndarray    # (P, 2) consecutive cut samples of one path
    cut_triples: np.ndarray  # (Q, 3)
    lbar: np.ndarray         # (P,) input spacing of the pairs
    delta: np.ndarray        # (N-1,) tool step bound per consecutive pair
    target_pts: np.ndarray   # (Y, 3) object-frame samples of the target
    target_w: np.ndarray     # (Y,) area weights
    prof_local: np.ndarray   # (K, 3) profile points (tool frame) of the toolsurface
    workpiece: MeshDistance
    target: MeshDistance
    obstacles: object
    timers: Timers
    dtimer: QueryTimer
    w: dict = dataclasses.field(default_factory=dict)
    wp_grid: object = None   # DistanceGrid of the workpiece (object frame) for the spheres
    pose_index: np.ndarray = None  # (N,) index into the input ToolPoses (-1: not a pose)

    @property
    def var_of_sample(self) -> np.ndarray:
        v = -np.ones(len(self.q0), int)
        v[~self.fixed] = np.arange(int((~self.fixed).sum()))
        return v


# ---------------------------------------------------------------------------------------------
# set-up
def _lifted(positions, frames, lift, n):
    """n poses from `lift` above (along inclining) down to the pose (excluded)."""
    s = np.linspace(1.0, 0.0, n + 1)[:-1]
    return positions[None, :] + (lift * s)[:, None] * frames[:, 0][None, :], s


#: (toolpath poses, cell, workpiece, obstacles, margins, angle) -> (IK feasibility, shortfall)
#: of the turntable search: re-planning rounds and fallback attempts ask for the same
#: toolpath at the same angles again (the search's IK does not depend on the previous path)
_TURNTABLE_CACHE: dict = {}


def _turntable_key(robot, pos_o, frames_o, st, obstacles, wp) -> str:
    import hashlib

    h = hashlib.blake2b(digest_size=16)
    for a in (pos_o, frames_o, robot.tool.offset, robot.turntable_center, robot.turntable_axis,
              robot.spheres_r, robot.spheres_c, getattr(obstacles, "values", np.zeros(0)),
              wp.vertices, wp.faces):
        h.update(np.ascontiguousarray(np.asarray(a, float)).tobytes())
    h.update(repr((st.margin, st.self_margin, st.singular, st.reach_slack,
                   id(obstacles.values) if hasattr(
        obstacles, "values") else id(obstacles))).encode())
    return h.hexdigest()


def choose_turntable(robot: RobotModel, pos_o, frames_o, settings: PlanSettings, prev=None,
                     penalty_at=None, cache_key=None):
    """Turntable angle (a multiple of the 1.8 degree step) for one toolpath.

    'fixed' mode only tries ``settings.turntable_angle``; 'search' tries multiples of 9 degrees
    around the whole circle, nearest to the previous path's angle (or the given angle) first,
    and takes the first at which IK reaches every pose without any collision of the
    IK-initialised arm (``penalty_at(theta)`` gives the per-configuration shortfall function);
    failing that, the reachable angle with the smallest total shortfall. Returns (theta,
    feasible mask) — the best-covering angle when none reaches all poses."""
    ref = robot.quantize_turntable(settings.turntable_angle if prev is None else prev)
    if settings.turntable == "fixed":
        cands = [robot.quantize_turntable(settings.turntable_angle)]
    else:
        k = np.arange(-20, 20)
        cands = sorted((ref + k * 5 * robot.turntable_step).tolist(), key=lambda t: abs(t - ref))
    best = None  # (key, theta, feas)
    for th in cands:
        ck = None if cache_key is None else (cache_key, float(th))
        if ck is not None and ck in _TURNTABLE_CACHE:
            feas, viol = _TURNTABLE_CACHE[ck]
            cover = feas.mean()
        else:
            P = robot.to_world(pos_o, th)
            F = np.einsum("ab,nbc->nac", _R(robot, th), frames_o)
            pen = None if penalty_at is None else penalty_at(th)
            q, feas = robot.ik_path(P, F, penalty=pen)
            cover = feas.mean()
            viol = float(pen(q).sum()) if (pen is not None and cover == 1.0) else np.inf
            if ck is not None:
                if len(_TURNTABLE_CACHE) > 50000:
                    _TURNTABLE_CACHE.clear()
                _TURNTABLE_CACHE[ck] = (feas.copy(), viol)
        key = (-cover, viol, abs(th - ref))
        if best is None or key < best[0]:
            best = (key, float(th), feas)
        if cover == 1.0 and (penalty_at is None or viol == 0.0):
            break
    return best[1], best[2]


def _R(robot, th):
    from .kinematics import rot_axis

    return rot_axis(robot.turntable_axis, th)


class _Layout:
    """Accumulates trajectory segments while the problem is laid out."""

    def __init__(self) -> None:
        self.Q, self.TH, self.LAB, self.PID, self.MP, self.MA, self.FIX = ([] for _ in range(7))
        self.POSE = []

    def add(self, q, theta, label, pid, fixed=False, mp=None, ma=None, pose=None) -> None:
        n = len(q)
        self.POSE.append(np.full(n, -1) if pose is None else np.asarray(pose))
        self.Q.append(np.asarray(q, float).reshape(n, 6))
        self.TH.append(np.broadcast_to(np.asarray(theta, float), (n,)))
        self.LAB.append(np.broadcast_to(np.asarray(label), (n,)))
        self.PID.append(np.full(n, pid))
        self.MP.append(np.full((n, 3), np.nan) if mp is None else mp)
        self.MA.append(np.full((n, 3, 3), np.nan) if ma is None else ma)
        self.FIX.append(np.full(n, fixed))

    def __len__(self) -> int:
        return sum(len(x) for x in self.Q)


def _distance_queries(robot, target, workpiece, obstacles, extra_obstacles, st):
    """The workpiece, target and obstacle distance queries, sharing one timer."""
    dtimer = QueryTimer()
    tv, tf = (target.vertices, target.faces)
    wv, wf = (workpiece.vertices, workpiece.faces) if workpiece is not None else (tv, tf)
    # open3d scenes shared across re-planning rounds and fallback attempts (same meshes)
    wp = shared_mesh_distance(wv, wf, timer=dtimer)
    tg = shared_mesh_distance(tv, tf, timer=dtimer)
    if obstacles is None:
        obstacles = obstacle_grid(robot, extra=extra_obstacles)
    # exact obstacle distances wherever a margin test can be decided (the grid only screens):
    # the planner's clearances are the export-time verification's
    obstacles = exact_for_margin(obstacles, robot, max(st.margin + st.plan_slack,
                                                       st.self_margin))
    obstacles.timer = dtimer
    return dtimer, wp, tg, obstacles


def blade_angle(poses: ToolPoses, st: PlanSettings) -> float:
    """The loop's turn about the facing axis (rad) for these poses: the blade of the poses
    (attrs "blade_angle", degrees, set by sculpt.tool_frames) or the settings' override, plus
    the settings' re-orientation ``tilt``."""
    if st.blade == "bottom":
        ang = 0.0
    elif st.blade == "side":
        own = float(poses.attrs.get("blade_angle", 0.0))
        ang = np.sign(own or 1.0) * st.side_angle
    else:
        ang = np.deg2rad(float(poses.attrs.get("blade_angle", 0.0)))
    return float(ang + st.tilt)


def _path_by_ik(robot, poses, ix, st, obstacles, wp, prev_th, last_q, unreachable):
    """One toolpath with its approach and retreat: turntable angle, world poses and arm joints
    by IK from ``last_q``; None (and an entry in ``unreachable``) when it cannot be reached.
    The surface poses become tool poses of the patch's blade (:func:`blade_angle`)."""
    from .frames import blade_poses

    pos_o, fr_o = blade_poses(poses.positions[ix], poses.frames[ix], robot.tool.centerline,
                              blade_angle(poses, st))
    pid = int(poses.path_id[ix[0]])

    def pen_at(th):
        def pen(QQ):
            return config_violation(robot, QQ, th, obstacles, wp, st.margin,
                                    st.self_margin) + reach_shortfall(robot, QQ, st)
        return pen

    th, feas = choose_turntable(robot, pos_o, fr_o, st, prev_th, pen_at,
                                cache_key=_turntable_key(robot, pos_o, fr_o, st, obstacles, wp))
    if not feas.all():
        unreachable[pid] = {"samples": ix[~feas].tolist(), "turntable": float(th)}
        return None
    R = _R(robot, th)
    P = robot.to_world(pos_o, th)
    F = np.einsum("ab,nbc->nac", R, fr_o)
    up_in, _ = _lifted(P[0], F[0], st.lift, st.n_inter)
    up_out, _ = _lifted(P[-1], F[-1], st.lift, st.n_inter)
    up_out = up_out[::-1]
    allP = np.vstack([up_in, P, up_out])
    allF = np.concatenate([np.repeat(F[:1], st.n_inter, 0), F,
                           np.repeat(F[-1:], st.n_inter, 0)])

    def pen(QQ, th=th):
        return config_violation(robot, QQ, th, obstacles, wp, st.margin,
                                st.self_margin) + reach_shortfall(robot, QQ, st)

    qp, feas2 = robot.ik_path(allP, allF, q_start=last_q, penalty=pen)
    if not feas2.all():
        bad = np.flatnonzero(~feas2)
        unreachable[pid] = {"samples": [int(ix[min(max(b - st.n_inter, 0), len(ix) - 1)])
                                        for b in bad], "turntable": float(th),
                            "reason": "approach/retreat unreachable"}
        return None
    return pid, th, P, allP, allF, qp


def _add_path(lay, st, ix, pid, th, prev_th, last_q, P, allP, allF, qp, cut_pairs, lbar):
    """Lay out the free transition from ``last_q`` and the path's samples (appending its
    consecutive cut pairs and their input spacing)."""
    nf = _n_free(st, last_q, qp[0])
    s = np.linspace(0, 1, nf + 2)[1:-1]
    qf = last_q[None] + s[:, None] * (qp[0] - last_q)[None]
    th_prev = 0.0 if prev_th is None else prev_th
    lay.add(qf, np.where(s < 0.5, th_prev, th), FREE, -1)
    base = len(lay)
    lab = np.array([INTER] * st.n_inter + [CUT] * len(ix) + [INTER] * st.n_inter)
    pose_idx = np.concatenate([np.full(st.n_inter, -1), ix, np.full(st.n_inter, -1)])
    lay.add(qp, th, lab, pid, mp=allP, ma=allF, pose=pose_idx)
    spacing = np.linalg.norm(np.diff(P, axis=0), axis=1)
    c0 = base + st.n_inter
    for k in range(len(ix) - 1):
        cut_pairs.append((c0 + k, c0 + k + 1))
        lbar.append(spacing[k])


def _step_bounds(st, labels, lbar):
    """Tool step bound per consecutive pair of samples."""
    dcut = st.delta_cut if st.delta_cut is not None else \
        (2 * np.median(lbar) if len(lbar) else 0.01)
    delta = np.full(len(labels) - 1, st.delta_free)
    both = (labels[:-1] != FREE) & (labels[1:] != FREE)
    delta[both] = max(dcut, 2 * st.lift / st.n_inter)
    return delta


def _profile_points(robot):
    """An odd number of the tool's centre-line points, about one per 2 mm of its width."""
    prof = robot.tool.centerline
    K = max(5, int(np.ceil(robot.tool.width / 0.002)) | 1)
    sel = np.unique(np.linspace(0, len(prof) - 1, K).round().astype(int))
    return prof[sel]


def build_problem(robot: RobotModel, poses: ToolPoses, target, workpiece=None,
                  settings: PlanSettings | None = None, obstacles=None,
                  extra_obstacles: list | None = None, paths: list | None = None,
                  report: dict | None = None) -> Problem:
    """Lay out the samples, initialise them by IK (branch DP) and joint interpolation."""
    st = settings or PlanSettings()
    report = report if report is not None else {}
    dtimer, wp, tg, obstacles = _distance_queries(robot, target, workpiece, obstacles,
                                                  extra_obstacles, st)
    paths = poses.paths() if paths is None else paths
    q_rest = robot.q_rest[:6]
    lay = _Layout()
    cut_pairs, lbar = [], []
    unreachable = report.setdefault("unreachable", {})
    prev_th = None
    last_q = q_rest
    # start at rest
    lay.add(q_rest[None], 0.0, FREE, -1, fixed=True)
    kept_paths = []
    for ix in paths:
        got = _path_by_ik(robot, poses, ix, st, obstacles, wp, prev_th, last_q, unreachable)
        if got is None:
            continue
        pid, th, P, allP, allF, qp = got
        kept_paths.append(pid)
        _add_path(lay, st, ix, pid, th, prev_th, last_q, P, allP, allF, qp, cut_pairs, lbar)
        last_q = qp[-1]
        prev_th = th
    nf = _n_free(st, last_q, q_rest)
    s = np.linspace(0, 1, nf + 2)[1:-1]
    th_prev = 0.0 if prev_th is None else prev_th
    lay.add(last_q[None] + s[:, None] * (q_rest - last_q)[None], np.where(s < 0.5, th_prev, 0.0),
            FREE, -1)
    lay.add(q_rest[None], 0.0, FREE, -1, fixed=True)
    q0 = np.vstack(lay.Q)
    labels = np.concatenate(lay.LAB).astype(int)
    cut_pairs = np.array(cut_pairs, int).reshape(-1, 2)
    lbar = np.array(lbar, float)
    trip = [(a, b, c) for (a, b), (b2, c) in zip(cut_pairs[:-1], cut_pairs[1:], strict=True)
            if b == b2]
    delta = _step_bounds(st, labels, lbar)
    # target samples near the kept paths (object frame)
    tpts, tw = _target_samples(target, poses, kept_paths, robot.tool.width, st)
    pr = Problem(robot, st, q0, np.concatenate(lay.TH).astype(float), labels,
                 np.concatenate(lay.PID).astype(int), np.concatenate(lay.FIX).astype(bool),
                 np.vstack(lay.MP), np.concatenate(lay.MA), cut_pairs,
                 np.array(trip, int).reshape(-1, 3),
                 lbar, delta, tpts, tw, _profile_points(robot), wp, tg, obstacles, Timers(),
                 dtimer)
    pr.w = stage_weights(st, 1.0, 0.0)
    pr.pose_index = np.concatenate(lay.POSE).astype(int)
    if st.workpiece_grid > 0 and kept_paths:
        pad = float(robot.spheres_r.max()) + st.margin + 0.03
        pr.wp_grid = shared_mesh_grid(wp, pad, st.workpiece_grid, dtimer)
    report["kept_paths"] = kept_paths
    return pr


def _n_free(st, qa, qb):
    return int(max(st.n_free, np.ceil(np.abs(qb - qa).max() / st.free_joint_step) - 1))


def _target_samples(target, poses, kept_paths, width, st):
    import trimesh

    if not kept_paths:
        return np.zeros((0, 3)), np.zeros(0)
    tm = trimesh.Trimesh(target.vertices, target.faces, process=False)
    n = int(min(200000, max(200, tm.area / st.target_spacing ** 2)))
    pts, _ = trimesh.sample.sample_surface_even(tm, n, seed=0)
    if len(pts) == 0:
        pts, _ = trimesh.sample.sample_surface(tm, n, seed=0)
    keep = np.isin(poses.path_id, kept_paths)
    tree = cKDTree(poses.positions[keep])
    d, _ = tree.query(pts, k=1)
    pts = pts[d < 0.5 * width]
    return pts, np.full(len(pts), st.target_spacing ** 2)


def stage_weights(st: PlanSettings, match: float, prime: float) -> dict:
    return {"match": st.w_match * match, "orient": st.w_orient * match,
            "prime": st.w_prime * prime}


# ---------------------------------------------------------------------------------------------
# energy
def _match_blocks(pr: Problem, X0, J0, U, dU) -> list:
    """E_match (stage 1): tool origin and axes at their targets."""
    w = pr.w
    mm = ~np.isnan(pr.match_pos[:, 0])
    if not (w["match"] > 0 and mm.any()):
        return []
    idx = np.flatnonzero(mm)
    s = np.sqrt(w["match"])
    blocks = [Block("match_pos", (s * (X0[idx] - pr.match_pos[idx])).reshape(-1),
                    [(np.repeat(idx, 3), (s * J0[idx]).reshape(-1, 6))])]
    so = np.sqrt(w["orient"])
    for c in (0, 1):
        blocks.append(Block(f"match_axis{c}",
                            (so * (U[idx, :, c] - pr.match_axes[idx, :, c])).reshape(-1),
                            [(np.repeat(idx, 3), (so * dU[idx, c]).reshape(-1, 6))]))
    return blocks


def _self_block(rb, st, Ps, Js, W, detail=True):
    """Self collision of the link spheres: (blocks, clearance per sample and sphere pair; None
    without ``detail``). Without detail only the pairs a cheap squared-distance test cannot
    rule out (1 mm slack) get the exact distance: the same residuals, far fewer norms.
    The penalty aims ``plan_slack`` above self_margin (like the clearances to the workpiece and
    obstacles): the samples keep headroom for the moves between them; the check (the returned
    clearances) is against self_margin itself."""
    a, b = rb.pairs[:, 0], rb.pairs[:, 1]
    diff = Ps[:, a] - Ps[:, b]
    lam = st.self_margin + st.plan_slack
    if detail:
        dist = np.linalg.norm(diff, axis=2)
        dd = dist - rb.spheres_r[a] - rb.spheres_r[b]
        act = dd < lam
        if not act.any():
            return [], dd
        n_i, p_i = np.nonzero(act)
        dda, dist_a = dd[act], dist[n_i, p_i]
    else:
        dd = None
        reach = rb.spheres_r[a] + rb.spheres_r[b] + lam + 1e-3
        n_i, p_i = np.nonzero(np.einsum("npa,npa->np", diff, diff) < (reach * reach)[None])
        dist_a = np.linalg.norm(diff[n_i, p_i], axis=1)
        dda = dist_a - rb.spheres_r[a[p_i]] - rb.spheres_r[b[p_i]]
        keep = dda < lam
        if not keep.any():
            return [], dd
        n_i, p_i, dda, dist_a = n_i[keep], p_i[keep], dda[keep], dist_a[keep]
    r, dr = one_sided(dda, lam, W)
    if Js is None:  # residuals only
        return [Block("self", r, [])], dd
    nrm = diff[n_i, p_i] / dist_a[:, None]
    Jd = np.einsum("ma,mak->mk", nrm, Js[n_i, a[p_i]] - Js[n_i, b[p_i]])
    return [Block("self", r, [(n_i, dr[:, None] * Jd)])], dd


def _sphere_blocks(pr: Problem, Ps, Js, detail):
    """Spheres (links >= 2, tool) vs the static obstacles and vs the workpiece (object frame of
    each sample's turntable angle): (blocks, obstacle and workpiece clearances (N*nS,), the
    moving spheres' indices)."""
    st, rb, lab = pr.settings, pr.robot, pr.labels
    W = st.w_constr
    N = len(Ps)
    mov = rb.spheres_link >= 2
    sidx = np.flatnonzero(mov)
    nS = len(sidx)
    samp = np.repeat(np.arange(N), nS)
    P = Ps[:, sidx].reshape(-1, 3)
    JP = None if Js is None else Js[:, sidx].reshape(-1, 3, 6)
    rr = np.tile(rb.spheres_r[sidx], N)
    d_obs, g_obs = _grid_query(pr.obstacles, P, JP is not None)
    lam_free = st.margin + st.plan_slack  # headroom for the moves between samples
    blocks = [_pre_block("spheres_obstacles", samp, d_obs - rr, g_obs, JP, lam_free, W)]
    th_rep = np.repeat(pr.theta, nS)
    if pr.wp_grid is not None and not detail:
        # the grid's trilinear interpolation is biased by half a cell to stay conservative;
        # the final check uses exact queries
        d_wp, g_wp = _obj_query(pr, pr.wp_grid, P, th_rep, grad=JP is not None)
        d_wp = d_wp - 0.5 * pr.wp_grid.h
    else:
        cut = None if detail else st.margin + rb.spheres_r.max() + 0.01
        d_wp, g_wp = _obj_query(pr, pr.workpiece, P, th_rep, cut)
    is_tool = np.tile(rb.spheres_link[sidx] == 7, N)
    lam = np.where(is_tool & (lab[samp] != FREE), st.tool_margin, lam_free)
    blocks.append(_pre_block("spheres_workpiece", samp, d_wp - rr, g_wp, JP, lam, W))
    return blocks, d_obs - rr, d_wp - rr, sidx


def _tool_blocks(pr: Problem, Pt, Jt, detail):
    """The toolsurface's profile points vs obstacles (all samples), vs the workpiece (free
    samples) and into the target (cut and approach samples): (blocks, obstacle clearances)."""
    st, lab = pr.settings, pr.labels
    W = st.w_constr
    nK = Pt.shape[1]
    sampK = np.repeat(np.arange(len(Pt)), nK)
    PK = Pt.reshape(-1, 3)
    JK = None if Jt is None else Jt.reshape(-1, 3, 6)
    d_to, g_to = _grid_query(pr.obstacles, PK, JK is not None)
    lam_free = st.margin + st.plan_slack
    blocks = [_pre_block("tool_obstacles", sampK, d_to, g_to, JK, lam_free, W)]
    fr = lab[sampK] == FREE
    d_fw, g_fw = _obj_query(pr, pr.workpiece, PK[fr], pr.theta[sampK[fr]],
                            None if detail else st.margin + 0.01)
    blocks.append(_pre_block("free_workpiece", sampK[fr], d_fw, g_fw,
                             None if JK is None else JK[fr], lam_free, W))
    ci = ~fr
    d_pt, g_pt = _obj_query(pr, pr.target, PK[ci], pr.theta[sampK[ci]],
                            None if detail else 0.01)
    blocks.append(_pre_block("penetration", sampK[ci], d_pt, g_pt,
                             None if JK is None else JK[ci], 0.0, W))
    return blocks, d_to


def _joint_blocks(rb, st, X) -> list:
    blocks = []
    lo, hi = rb.q_lo[:6], rb.q_hi[:6]
    for nm, d in (("joint_lo", X - lo), ("joint_hi", hi - X)):
        act = d < st.joint_margin
        if act.any():
            n_i, j_i = np.nonzero(act)
            r, dr = one_sided(d[act], st.joint_margin, st.w_constr)
            J = np.zeros((len(r), 6))
            J[np.arange(len(r)), j_i] = dr * (1 if nm == "joint_lo" else -1)
            blocks.append(Block(nm, r, [(n_i, J)]))
    return blocks


def reach_figures(rb, X: np.ndarray, k=None, jac: bool = True):
    """The export's singularity distances per sample (n, 3): elbow and wrist sines signed
    towards the rest pose's side (negative: the other branch), wrist centre's distance from
    the base axis (m); with their Jacobians (n, 3, 6) w.r.t. the six arm joints (None without
    ``jac``)."""
    k = rb.kin(X) if k is None else k
    if not jac:
        side = np.sign(np.sin(np.asarray(rb.q_rest, float)[[2, 4]]))
        side = np.where(side == 0, 1.0, side)
        wc = k.o[:, 4]
        return np.column_stack([side[0] * np.sin(X[:, 2]), side[1] * np.sin(X[:, 4]),
                                np.linalg.norm(wc[:, :2] - k.o[:, 0, :2], axis=1)]), None
    side = np.sign(np.sin(np.asarray(rb.q_rest, float)[[2, 4]]))
    side = np.where(side == 0, 1.0, side)
    n = len(X)
    F = np.empty((n, 3))
    J = np.zeros((n, 3, 6))
    for c, (j, sg) in enumerate(((2, side[0]), (4, side[1]))):
        F[:, c] = sg * np.sin(X[:, j])
        J[:, c, j] = sg * np.cos(X[:, j])
    wc, Jw = rb.points(k, np.array([5]), np.zeros((1, 3)))
    d = wc[:, 0, :2] - k.o[:, 0, :2]  # the base joint's origin is fixed
    rad = np.linalg.norm(d, axis=1)
    F[:, 2] = rad
    J[:, 2] = np.einsum("na,nak->nk", d / np.maximum(rad, 1e-12)[:, None], Jw[:, 0, :2])
    return F, J


def reach_shortfall(rb, Q: np.ndarray, st: PlanSettings) -> np.ndarray:
    """Per configuration (Q (n, 6)), how far its singularity distances (:func:`reach_figures`)
    fall short of singular + reach_slack, summed: part of the IK initialisation's and the
    turntable search's penalty, so that toolpaths start away from the singularities the
    export refuses (0: clear)."""
    F = reach_figures(rb, np.asarray(Q, float), jac=False)[0]
    return np.maximum(st.singular + st.reach_slack - F, 0.0).sum(axis=1)


def _reach_block(rb, st, X, k) -> list:
    """The export's reach check as a one-sided penalty at singular + reach_slack."""
    F, JF = reach_figures(rb, X, k)
    lam = st.singular + st.reach_slack
    act = F < lam
    if not act.any():
        return []
    n_i, c_i = np.nonzero(act)
    r, dr = one_sided(F[act], lam, st.w_constr)
    return [Block("reach", r, [(n_i, dr[:, None] * JF[n_i, c_i])])]


def evaluate(pr: Problem, X: np.ndarray, jac: bool = True, detail: bool = False):
    """Residual blocks of E at arm joints X (N, 6). With detail, also the clearances."""
    st, rb, w, tm = pr.settings, pr.robot, pr.w, pr.timers
    t0 = time.perf_counter()
    k = rb.kin(X)
    N = len(X)
    # without jac (line-search trials) the residuals are the same numbers; only the Jacobians
    # of the many sphere and profile points are skipped (the tool origin's are cheap and used)
    jac = jac or detail
    Ps, Js = rb.points(k, rb.spheres_link, rb.spheres_c, jac=jac)
    Pt, Jt = rb.tool_points(k, pr.prof_local, jac=jac)
    X0, J0 = rb.tool_points(k, np.zeros((1, 3)))
    X0, J0 = X0[:, 0], J0[:, 0]
    U, dU = rb.tool_axes(k)
    tm.kinematics += time.perf_counter() - t0
    td0 = pr.dtimer.seconds
    blocks = _match_blocks(pr, X0, J0, U, dU)
    # -- E_prime --------------------------------------------------------------------------------
    if w["prime"] > 0 and len(pr.target_pts) and len(pr.cut_pairs):
        blocks.append(_prime_block(pr, Pt, Jt, w["prime"]))
    # -- E_constr -------------------------------------------------------------------------------
    self_blocks, dd = _self_block(rb, st, Ps, Js, st.w_constr, detail)
    sphere_blocks, c_obs, c_wp, sidx = _sphere_blocks(pr, Ps, Js, detail)
    tool_blocks, d_to = _tool_blocks(pr, Pt, Jt, detail)
    blocks += self_blocks + sphere_blocks + tool_blocks + _joint_blocks(rb, st, X)
    blocks += _reach_block(rb, st, X, k)
    tm.distance += pr.dtimer.seconds - td0
    # -- E_sec ----------------------------------------------------------------------------------
    blocks += _sec_blocks(pr, X, X0, J0, U, dU)
    tm.evaluations += 1
    if detail:
        nS, nK = len(sidx), Pt.shape[1]
        info = {"self": dd, "spheres_obstacles": c_obs.reshape(N, nS),
                "spheres_workpiece": c_wp.reshape(N, nS),
                "tool_obstacles": d_to.reshape(N, nK), "tool_pos": X0, "axes": U,
                "sphere_is_tool": rb.spheres_link[sidx] == 7}
        return blocks, info
    return blocks


def _grid_query(grid, P, grad=True):
    """A distance query, without the gradient when not needed (DistanceGrid)."""
    if grad or not isinstance(grid, DistanceGrid):
        return grid.query(P)
    return grid.query(P, grad=False)


def _R_many(rb, theta):
    """Rotations about the turntable axis for many angles (n,) that take few distinct values
    (one per toolpath): computed once per distinct angle."""
    th = np.asarray(theta, float)
    u, inv = np.unique(th, return_inverse=True)
    return _R(rb, u)[inv.reshape(-1)]


def _obj_query(pr, md, P, theta, cutoff=None, grad=True):
    if len(P) == 0:
        return np.zeros(0), np.zeros((0, 3))
    rb = pr.robot
    if np.ndim(theta):
        Rm = _R_many(rb, theta)
        Po = np.einsum("nba,nb->na", Rm, P - rb.turntable_center)  # R(-th) = R(th)^T
    else:
        Po = rb.to_object(P, theta)
    if not grad and isinstance(md, DistanceGrid):
        return md.query(Po, grad=False)[0], None
    d, go = md.query(Po, cutoff=cutoff)
    if np.ndim(theta):
        g = np.einsum("nab,nb->na", Rm, go)
    else:
        g = go @ _R(rb, theta).T
    return d, g


def _pre_block(name, samp, d, g, JP, lam, w):
    act = d < lam
    if not np.any(act):
        return Block(name, np.zeros(0), [])
    lam_a = lam[act] if np.ndim(lam) else lam
    r, dr = one_sided(d[act], lam_a, w)
    if JP is None:  # residuals only
        return Block(name, r, [])
    J = dr[:, None] * np.einsum("ma,mak->mk", g[act], JP[act])
    return Block(name, r, [(samp[act], J)])


def _prime_block(pr: Problem, Pt, Jt, wp):
    """E_prime: target samples vs the swept profile (segments between consecutive cut samples
    for each profile point), smooth step of the distance to the closest segment."""
    rb = pr.robot
    i0, i1 = pr.cut_pairs[:, 0], pr.cut_pairs[:, 1]
    th = pr.theta[i0]
    # profile points in the object frame
    Rm = _R_many(rb, th)
    A = np.einsum("nba,nkb->nka", Rm, Pt[i0] - rb.turntable_center)
    B = np.einsum("nba,nkb->nka", Rm, Pt[i1] - rb.turntable_center)
    nP, nK = A.shape[:2]
    Af, Bf = A.reshape(-1, 3), B.reshape(-1, 3)
    Y = pr.target_pts
    tree = cKDTree(0.5 * (Af + Bf))
    kq = min(4, len(Af))
    _, cand = tree.query(Y, k=kq)
    cand = cand.reshape(len(Y), kq)
    a, b = Af[cand], Bf[cand]
    ab = b - a
    t = np.clip(np.einsum("yca,yca->yc", Y[:, None] - a, ab) /
                np.maximum(np.einsum("yca,yca->yc", ab, ab), 1e-18), 0, 1)
    S = a + t[..., None] * ab
    dist = np.linalg.norm(Y[:, None] - S, axis=2)
    j = np.argmin(dist, axis=1)
    ar = np.arange(len(Y))
    c = cand[ar, j]
    t = t[ar, j]
    S = S[ar, j]
    d = dist[ar, j]
    wy = wp * pr.target_w / max(pr.target_w.sum(), 1e-18)
    r, dr = smooth_step(d, pr.settings.tau, 1.0)
    sw = np.sqrt(wy)
    r = sw * r
    dr = sw * dr
    pair, kk = np.divmod(c, nK)
    if Jt is None:  # residuals only
        return Block("prime", r, [])
    gdir = (S - Y) / np.maximum(d, 1e-12)[:, None]
    # back to world axes
    gw = np.einsum("nab,nb->na", Rm[pair], gdir)
    Ja = np.einsum("ma,mak->mk", gw, Jt[i0[pair], kk]) * ((1 - t) * dr)[:, None]
    Jb = np.einsum("ma,mak->mk", gw, Jt[i1[pair], kk]) * (t * dr)[:, None]
    return Block("prime", r, [(i0[pair], Ja), (i1[pair], Jb)])


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    u = v / np.maximum(n, 1e-15)
    # d u / d v = (I - u u^T) / |v|
    D = (np.eye(3)[None] - u[..., :, None] * u[..., None, :]) / np.maximum(n, 1e-15)[..., None]
    return u, n[..., 0], D


def _sec_blocks(pr: Problem, X, X0, J0, U, dU):
    st = pr.settings
    out = []
    N = len(X)
    # facing orthogonal to cut direction: r = sqrt(w l) (1 - cos^2)
    if len(pr.cut_pairs):
        i, j = pr.cut_pairs[:, 0], pr.cut_pairs[:, 1]
        v = X0[j] - X0[i]
        vh, _, Dv = _unit(v)
        u = U[i, :, 1]
        c = np.einsum("ma,ma->m", u, vh)
        s = np.sqrt(st.w_facing * pr.lbar)
        r = s * (1 - c * c)
        g_vh = (-2 * c * s)[:, None] * u  # dr/dvh
        g_v = np.einsum("ma,mab->mb", g_vh, Dv)
        g_u = (-2 * c * s)[:, None] * vh
        Ji = np.einsum("ma,mak->mk", g_u, dU[i, 1]) - np.einsum("ma,mak->mk", g_v, J0[i])
        Jj = np.einsum("ma,mak->mk", g_v, J0[j])
        out.append(Block("facing", r, [(i, Ji), (j, Jj)]))
    # smooth cut paths: sqrt(w l) (vhat_{k+1} - vhat_k)
    if len(pr.cut_triples):
        a, b, c3 = pr.cut_triples.T
        v1h, _, D1 = _unit(X0[b] - X0[a])
        v2h, _, D2 = _unit(X0[c3] - X0[b])
        lb = np.sqrt(st.w_smooth * np.median(pr.lbar))
        s = np.full((len(a), 1, 1), lb)
        Ja = s * (D1 @ J0[a])
        Jb = s * (-(D2 @ J0[b]) - D1 @ J0[b])
        Jc = s * (D2 @ J0[c3])
        r = (s[:, :, 0] * (v2h - v1h)).reshape(-1)
        rep = lambda x: np.repeat(x, 3)  # noqa: E731
        out.append(Block("smooth", r, [(rep(a), Ja.reshape(-1, 6)), (rep(b), Jb.reshape(-1, 6)),
                                       (rep(c3), Jc.reshape(-1, 6))]))
    # joint-space smoothness (second differences), all samples
    if N >= 3:
        s = np.sqrt(st.w_jsmooth)
        r = s * (X[2:] - 2 * X[1:-1] + X[:-2])
        idx = np.arange(1, N - 1)
        m = len(idx)
        E = np.tile(np.eye(6), (m, 1))
        rows = lambda k: np.repeat(idx + k, 6)  # noqa: E731
        out.append(Block("jsmooth", r.reshape(-1), [(rows(-1), s * E), (rows(0), -2 * s * E),
                                                    (rows(1), s * E)]))
    # joint-step interpolation tolerance: one-sided on r_k (1 - cos(b/2)) - tol
    reach = np.array([0.9, 0.9, 0.5, 0.25, 0.2, 0.12])
    dq = X[1:] - X[:-1]
    sag = reach[None] * (1 - np.cos(dq / 2))
    tol = np.where((pr.labels[1:] != FREE) & (pr.labels[:-1] != FREE), st.interp_tol,
                   st.interp_tol_free)[:, None]
    act = sag > tol
    if act.any():
        n_i, k_i = np.nonzero(act)
        sw = np.sqrt(st.w_interp)
        r = sw * (sag[act] - np.broadcast_to(tol, sag.shape)[act])
        dr = sw * reach[k_i] * 0.5 * np.sin(dq[act] / 2)
        J1 = np.zeros((len(r), 6))
        J1[np.arange(len(r)), k_i] = dr
        out.append(Block("interp", r, [(n_i + 1, J1), (n_i, -J1)]))
    # tool step bound
    v = X0[1:] - X0[:-1]
    ln = np.linalg.norm(v, axis=1)
    act = ln > pr.delta
    if act.any():
        n_i = np.flatnonzero(act)
        sw = np.sqrt(st.w_step)
        r = sw * (ln[n_i] - pr.delta[n_i])
        g = sw * v[n_i] / ln[n_i, None]
        out.append(Block("step", r, [(n_i + 1, np.einsum("ma,mak->mk", g, J0[n_i + 1])),
                                     (n_i, -np.einsum("ma,mak->mk", g, J0[n_i]))]))
    # weak regularizer on steps
    s = np.sqrt(st.w_reg)
    idx = np.arange(N - 1)
    E = np.tile(np.eye(6), (N - 1, 1))
    out.append(Block("reg", (s * dq).reshape(-1), [(np.repeat(idx + 1, 6), s * E),
                                                   (np.repeat(idx, 6), -s * E)]))
    return out


def total_energy(blocks) -> float:
    return float(sum(b.r @ b.r for b in blocks))


# ---------------------------------------------------------------------------------------------
# solver
def optimize(pr: Problem, X: np.ndarray, iters: int, ctx=None, tol: float = 1e-4,
             log: list | None = None) -> np.ndarray:
    """Gauss-Newton / LM with halving line search on the banded normal equations."""
    var = pr.var_of_sample
    nvar = int((var >= 0).sum())
    free = ~pr.fixed
    mu = 1e-4
    tm = pr.timers
    blocks = evaluate(pr, X)
    E = total_energy(blocks)
    for _ in range(iters):
        if ctx is not None:
            ctx.check_cancelled()
        t0 = time.perf_counter()
        r, J = assemble(blocks, var, nvar)
        g = 2 * (J.T @ r)
        H = (2 * (J.T @ J)).tocsc()
        tm.assemble += time.perf_counter() - t0
        accepted = False
        for _ in range(8):
            t0 = time.perf_counter()
            A = H + mu * sp.identity(6 * nvar, format="csc")
            try:
                step = -splu(A).solve(g)
            except RuntimeError:
                step = None
            tm.solve += time.perf_counter() - t0
            if step is None or not np.all(np.isfinite(step)) or g @ step >= 0:
                mu *= 10
                continue
            alpha = 1.0
            while alpha > 0.004:
                Xn = X.copy()
                Xn[free] += alpha * step.reshape(-1, 6)
                # the full step usually passes: evaluate it with the Jacobians (reused by the
                # next iteration); shorter trials get the residuals only (the same numbers)
                full = alpha == 1.0
                bn = evaluate(pr, Xn, jac=full)
                En = total_energy(bn)
                if En < E + 1e-4 * alpha * (g @ step):
                    accepted = True
                    break
                alpha *= 0.5
            if accepted:
                break
            mu *= 10
        tm.iterations += 1
        if not accepted:
            break
        dE = E - En
        X, blocks, E = Xn, (bn if full else evaluate(pr, Xn)), En
        # trust-region-like LM update: short accepted steps mean the quadratic model is poor
        mu = max(mu * (0.3 if alpha == 1.0 else 1.0), 1e-8)
        if log is not None:
            log.append({"iter": tm.iterations, "E": E, "mu": mu, "alpha": alpha})
        if dE < tol * max(E, 1e-3):
            break
    return X


# ---------------------------------------------------------------------------------------------
# checks and the driver
def check_trajectory(pr: Problem, X: np.ndarray) -> dict:
    """Recompute clearances and margins per sample (not trusting the energy)."""
    st, rb = pr.settings, pr.robot
    blocks, info = evaluate(pr, X, detail=True)
    N = len(X)
    self_min = info["self"].min(axis=1) if info["self"].size else np.full(N, np.inf)
    sob = info["spheres_obstacles"].min(axis=1)
    swp_arm = np.where(info["sphere_is_tool"][None], np.inf, info["spheres_workpiece"]).min(1)
    swp_tool = np.where(info["sphere_is_tool"][None], info["spheres_workpiece"], np.inf).min(1)
    tob = info["tool_obstacles"].min(axis=1)
    jl = np.minimum(X - rb.q_lo[:6], rb.q_hi[:6] - X).min(axis=1)
    lab = pr.labels
    tool_lam = np.where(lab == FREE, st.margin, st.tool_margin)
    pos_err = np.linalg.norm(info["tool_pos"] - pr.match_pos, axis=1)
    far = (lab == CUT) & (np.nan_to_num(pos_err) > st.max_deviation)
    reach = np.abs(reach_figures(rb, X, jac=False)[0]).min(axis=1)
    failures = sample_failures(st, self_min, sob, tob, swp_arm, swp_tool, jl, tool_lam, far,
                               reach)
    ok = ~np.any(list(failures.values()), axis=0)
    return {"ok": ok, "deviates": far, "failures": failures, "self": self_min, "reach": reach,
            "spheres_obstacles": sob, "arm_workpiece": swp_arm, "tool_workpiece": swp_tool,
            "tool_obstacles": tob, "joint_margin": jl, "pos_err": pos_err,
            "energy": {b.name: float(b.r @ b.r) for b in blocks}}


def sample_failures(st, self_min, obstacles, tool_obstacles, arm_workpiece, tool_workpiece,
                    joint_margin, tool_lam, deviates, reach=None) -> dict:
    """Per check, the samples (bool (N,)) that fail it: clearances (m) against their margins
    less the 1 mm tolerance, joint margins (rad) below 0, cut samples moved beyond
    max_deviation, the export's singularity distance (``reach``: |sin q3|, |sin q5|, wrist
    centre radius, the smallest) below ``singular``. Written as "not at least the bound", so
    a NaN distance fails."""
    lam = 1e-3
    reach = np.full(len(self_min), np.inf) if reach is None else np.asarray(reach)
    return {"reach (singularity)": ~(reach >= st.singular),
            "self-collision": ~(self_min >= st.self_margin - lam),
            "arm-obstacle clearance": ~((obstacles >= st.margin - lam)
                                        & (tool_obstacles >= st.margin - lam)),
            "arm-workpiece clearance": ~(arm_workpiece >= st.margin - lam),
            "tool-workpiece clearance": ~(tool_workpiece >= tool_lam - lam),
            "joint limits": ~(joint_margin >= 0),
            "cut moved beyond max_deviation": np.asarray(deviates, bool)}


def failed_checks(fin: dict, samples) -> str:
    """Which of :func:`check_trajectory`'s checks (``fin["failures"]``) fail at the given
    trajectory samples (names joined by ", "), so that a refused path says what went wrong;
    when every sample passes, the failure lies in a move between samples, seen only by the
    export's check (:func:`move_check`: collision between samples, reach/singularity or joint
    speed; its reasons are in the plan report's ``export_check_reasons``)."""
    i = np.asarray(list(samples), dtype=np.int64)
    names = [n for n, bad in fin["failures"].items() if bad[i].any()]
    if names:
        return ", ".join(names)
    return ("a move between its samples fails the export's check (collision between "
            "samples, reach/singularity or joint speed: see export_check_reasons)")


def export_checker(pr: Problem, extra_obstacles=None) -> tuple:
    """The export-time verification's check objects for this problem (:mod:`.verify`: its
    settings with the planner's margins, exact obstacle and workpiece distances, the tool's
    profile points): (settings, obstacles, workpiece, profile)."""
    from .verify import VerifySettings, _Dist

    st, rb = pr.settings, pr.robot
    vs = VerifySettings(margin=st.margin, self_margin=st.self_margin,
                        tool_margin=st.tool_margin, singular=st.singular)
    cutoff = vs.margin + float(rb.spheres_r.max()) + 0.02
    obst = _Dist([], cutoff)
    grid = pr.obstacles
    if isinstance(grid, DistanceGrid) and grid.exact:
        obst.md = list(grid.exact)
    else:  # obstacles given without their meshes: the cell's own (and the extra ones)
        from .distance import obstacle_meshes

        obst = _Dist(obstacle_meshes(rb) + list(extra_obstacles or []), cutoff)
    wp = _Dist([], cutoff)
    wp.md = [pr.workpiece]
    return vs, obst, wp, _profile_points(rb)


def _export_failures(rb, checker, q, labels, path_id) -> list:
    """The export's failures (:func:`.verify._segment_checks`) on samples q (n, 7) and the
    moves between them, with the program's move times."""
    from .verify import _segment_checks, move_times

    vs, obst, wp, prof = checker
    xyz = rb.kin(q[:, :6]).tool[:, :3, 3]
    dt = move_times(q, labels, path_id, xyz, None, vs.cut_speed, vs.free_speed,
                    vs.joint_speed_limit)
    fails, _ = _segment_checks(rb, vs, q, labels, path_id, dt, obst, wp, prof, 0)
    return fails


def move_check(pr: Problem, X: np.ndarray, extra_obstacles=None,
               checker=None) -> tuple[np.ndarray, list]:
    """The export-time verification's checks (:mod:`.verify`, exact mesh distances, the same
    margins and tolerance) on the planned samples *and the moves between them* (joint-space
    interpolation certified by conservative advancement, turntable turns with the arm at
    rest), against the obstacles and this problem's workpiece. Returns (ok per sample: False
    at every sample the verification reported a failure near, the verification's reasons).

    The planner's own check sees the samples only; with this one a plan it calls safe is a
    plan the export accepts (on the same workpiece)."""
    from .verify import _merge, _reason

    N = len(X)
    ok = np.ones(N, bool)
    if N == 0:
        return ok, []
    checker = checker or export_checker(pr, extra_obstacles)
    q = np.column_stack([X, pr.theta])
    fails = _export_failures(pr.robot, checker, q, pr.labels, pr.path_id)
    for f in fails:
        ok[min(max(int(f[3]), 0), N - 1)] = False
    return ok, [_reason(f) for f in _merge(fails)]


def _exclusions(pr: Problem, fin: dict, paths, into: dict) -> dict:
    """Report entries of the paths a plan leaves out: their failing samples and why."""
    out = {}
    for p in paths:
        bad = np.flatnonzero((~fin["ok"]) & (pr.path_id == p))
        if p in into and not len(bad):
            out[p] = {"samples": [], "trajectory_samples": into[p],
                      "reason": "the free move into it fails: " + failed_checks(fin, into[p])}
            continue
        out[p] = {"samples": sorted({int(i) for i in pr.pose_index[bad] if i >= 0}),
                  "trajectory_samples": bad.tolist(),
                  "reason": failed_checks(fin, bad)}
    return out


@dataclasses.dataclass
class PlanResult:
    trajectory: Trajectory
    report: dict
    initial_check: dict
    final_check: dict
    problem: Problem
    X: np.ndarray


def plan(robot: RobotModel, poses: ToolPoses, target, workpiece=None,
         settings: PlanSettings | None = None, extra_obstacles: list | None = None,
         obstacles=None, ctx=None) -> PlanResult:
    """Plan one patch (all toolpaths of ``poses``, optimised together)."""
    from .transitions import bridge_paths, repair_transitions  # they use this module's checks
    st = settings or PlanSettings()
    t_start = time.perf_counter()
    report: dict = {"excluded": {}}
    if obstacles is None:
        obstacles = obstacle_grid(robot, extra=extra_obstacles)
    paths = poses.paths()
    totals = Timers()
    queries = 0
    pr = None
    for attempt in range(3):
        if pr is not None:
            for f in ("distance", "kinematics", "solve", "assemble", "evaluations",
                      "iterations"):
                setattr(totals, f, getattr(totals, f) + getattr(pr.timers, f))
            queries += pr.dtimer.queries
        pr = build_problem(robot, poses, target, workpiece, st, obstacles=obstacles,
                           paths=paths, report=report)
        X = pr.q0.copy()
        init = check_trajectory(pr, X)
        log: list = []
        pr.w = stage_weights(st, 1.0, 0.0)
        if not report["kept_paths"]:  # nothing reachable: rest to rest, nothing to optimise
            fin = init
            bad_free = np.flatnonzero(~fin["ok"] & (pr.path_id < 0))
            break
        X = optimize(pr, X, st.iters_stage1, ctx, log=log)
        report["stage1_check"] = check_trajectory(pr, X) if st.debug else None
        if ctx is not None:
            ctx.progress(0.4, "stage 1 done")
        for k in range(1, st.fade_rounds + 1):
            f = k / st.fade_rounds
            pr.w = stage_weights(st, max((1 - f) ** 2, st.match_final), f)
            X = optimize(pr, X, st.iters_stage2, ctx, log=log)
        fin = check_trajectory(pr, X)
        # the export's checks, moves between the samples included: planned safe = exportable
        checker = export_checker(pr, extra_obstacles)
        mv_ok, mv_reasons = move_check(pr, X, checker=checker)
        if st.plan_transitions and not (fin["ok"] & mv_ok)[pr.labels == FREE].all():
            # free transitions the optimiser left unsafe: planned again move by move with the
            # export's own checks (retract, rest pose, RRT-Connect), then everything checked
            pr, X = repair_transitions(pr, X, fin["ok"] & mv_ok, checker, report)
            fin = check_trajectory(pr, X)
            mv_ok, mv_reasons = move_check(pr, X, checker=checker)
        fin["moves_ok"], fin["move_reasons"] = mv_ok, mv_reasons
        sample_ok = fin["ok"]
        fin["ok"] = fin["ok"] & mv_ok
        bad_paths = sorted({int(p) for p in pr.path_id[~fin["ok"]] if p >= 0})
        # paths failing at a sample itself (not only in a move between safe samples)
        hard_paths = sorted({int(p) for p in pr.path_id[~sample_ok] if p >= 0})
        bad_free = np.flatnonzero(~fin["ok"] & (pr.path_id < 0))
        into = {}  # path -> its unsafe free-transition samples
        for i in bad_free:
            for p in transition_paths(pr.path_id, [i]):
                into.setdefault(p, []).append(int(i))
        moves_only = bool((sample_ok & ~mv_ok).any())
        drop = sorted(set(bad_paths) | set(into))
        if drop and st.replan and st.plan_transitions and len(drop) < len(report["kept_paths"]):
            # leave the failing paths out without planning the others again: the transitions
            # around each become one certified transition, the others' samples stay
            got = bridge_paths(pr, X, drop, checker, report)
            if got is not None:
                fin2 = check_trajectory(pr2 := got[0], got[1])
                mv2, mvr2 = move_check(pr2, got[1], checker=checker)
                if (fin2["ok"] & mv2).all():
                    report["excluded"].update(_exclusions(pr, fin, drop, into))
                    report["bridged_paths"] = list(drop)
                    report["kept_paths"] = [k for k in report["kept_paths"] if k not in drop]
                    pr, X = got
                    fin2["moves_ok"], fin2["move_reasons"] = mv2, mvr2
                    fin = fin2
                    bad_free = np.zeros(0, int)
                    break
        if (len(bad_free) or moves_only) and st.replan and attempt == 0:
            # a free move collides (at or between samples), or a move between two safe samples
            # does (the optimiser sees only the samples: the tool can pass through a thin
            # obstacle between two of them): plan the transitions with samples twice as dense
            # and half the sagitta; only the paths failing at a sample itself are left out
            st = dataclasses.replace(st, free_joint_step=st.free_joint_step / 2,
                                     delta_free=st.delta_free / 2, n_free=2 * st.n_free,
                                     interp_tol_free=st.interp_tol_free / 2)
            report.setdefault("denser_free_transitions", []).append(st.free_joint_step)
            bad_paths = hard_paths
            if not bad_paths:
                continue
        elif len(bad_free) and st.replan and attempt < 2:
            # still colliding on the denser transitions: leave out the paths they lead into
            # (plan_patch's fallbacks plan them again, e.g. alone: from and back to rest)
            bad_paths = sorted(set(bad_paths) | set(into))
        if bad_paths and st.replan and attempt < 2:
            report["excluded"].update(_exclusions(pr, fin, bad_paths, into))
            paths = [ix for ix in paths if int(poses.path_id[ix[0]]) not in bad_paths]
            if paths:
                continue
        break
    safe = fin["ok"].copy()
    for f in ("distance", "kinematics", "solve", "assemble", "evaluations", "iterations"):
        setattr(pr.timers, f, getattr(totals, f) + getattr(pr.timers, f))
    pr.dtimer.queries += queries
    report.update({
        "samples": int(len(X)), "cut_samples": int((pr.labels == CUT).sum()),
        "iterations": pr.timers.iterations, "evaluations": pr.timers.evaluations,
        "time_total": time.perf_counter() - t_start, "time_distance": pr.timers.distance,
        "time_kinematics": pr.timers.kinematics, "time_solve": pr.timers.solve,
        "time_assemble": pr.timers.assemble, "distance_queries": pr.dtimer.queries,
        "unsafe_samples": np.flatnonzero(~safe).tolist(),
        "unsafe_free_samples": bad_free.tolist(), "log": log[-5:],
        "export_check_reasons": list(fin.get("move_reasons", [])),
        "initial_collisions": int((~init["ok"]).sum()),
        "blade": "bottom" if blade_angle(poses, st) - st.tilt == 0.0 else "side",
        "blade_angle_deg": float(np.rad2deg(blade_angle(poses, st))),
    })
    q = np.column_stack([X, pr.theta])
    times = trajectory_times(robot, pr, X)
    traj = Trajectory(q, pr.labels, pr.path_id, times, safe,
                      {"patch": int(poses.patch_id[0]) if len(poses) else 0,
                       "excluded_paths": sorted(list(report["excluded"]) +
                                                list(report.get("unreachable", {})))})
    return PlanResult(traj, report, init, fin, pr, X)


def trajectory_times(robot, pr: Problem, X, cut_speed: float = 0.05, free_speed: float = 1.0):
    """Time stamps: cut/inter steps at the cutting speed (m/s) of the tool origin, free steps
    with at most ``free_speed`` rad/s on the leading axis (and the joints' speed limits)."""
    k = robot.kin(X)
    x0 = k.tool[:, :3, 3]
    dt = np.zeros(len(X))
    for i in range(1, len(X)):
        dq = np.abs(X[i] - X[i - 1])
        t_joint = max((dq / np.minimum(robot.v_max[:6], free_speed)).max(), 1e-3)
        if pr.labels[i] != FREE and pr.labels[i - 1] != FREE:
            t_cut = np.linalg.norm(x0[i] - x0[i - 1]) / cut_speed
            dt[i] = max(t_cut, (dq / robot.v_max[:6]).max(), 1e-3)
        else:
            dt[i] = t_joint
    return np.cumsum(dt)


def energy_terms(pr: Problem, X: np.ndarray) -> dict:
    """Energy per term at X (for logs and reports)."""
    return {b.name: float(b.r @ b.r) for b in evaluate(pr, X, jac=False)}


#: the planner's fallbacks for toolpaths it could not make safe, tried in this order
FALLBACKS = ("turntable", "reorient", "blade", "split")


def _failed_paths(res: PlanResult) -> list[int]:
    """Toolpaths of a plan that are not safely in its trajectory: unreachable, excluded, or
    with an unsafe sample left."""
    r = res.report
    bad = {int(p) for p in r.get("unreachable", {})} | {int(p) for p in r.get("excluded", {})}
    tr = res.trajectory
    bad |= {int(p) for p in tr.path_id[~tr.safe] if p >= 0}
    bad |= set(transition_paths(tr.path_id, np.flatnonzero(~tr.safe & (tr.path_id < 0))))
    return sorted(bad)


def transition_paths(path_id: np.ndarray, free_samples) -> list[int]:
    """The toolpaths that unsafe free-transition samples belong to: the path a transition
    leads into (the last transition, back to rest, belongs to the path before it). A free
    move that cannot be made safe refuses (or sends to the fallbacks) the path it serves."""
    path_id = np.asarray(path_id)
    out = set()
    for i in np.asarray(free_samples, int):
        after = np.flatnonzero(path_id[i:] >= 0)
        if len(after):
            out.add(int(path_id[i + after[0]]))
            continue
        before = np.flatnonzero(path_id[:i] >= 0)
        if len(before):
            out.add(int(path_id[before[-1]]))
    return sorted(out)


def _only_paths(poses: ToolPoses, pids) -> ToolPoses:
    keep = np.flatnonzero(np.isin(poses.path_id, list(pids)))
    sub = poses.subset(keep)
    n = len(poses)
    attrs = {k: (np.asarray(v)[keep].tolist() if isinstance(v, (list, np.ndarray))
                 and len(v) == n else v) for k, v in poses.attrs.items()}
    return ToolPoses(sub.positions, sub.frames, sub.path_id, sub.patch_id, sub.target, attrs)


def _halves(poses: ToolPoses, pid: int, new_id: int) -> ToolPoses:
    """A toolpath cut in two (the second half gets the path id ``new_id``)."""
    ix = np.flatnonzero(poses.path_id == pid)
    sub = _only_paths(poses, [pid])
    p = sub.path_id.copy()
    p[len(ix) // 2:] = new_id
    return ToolPoses(sub.positions, sub.frames, p, sub.patch_id, sub.target, dict(sub.attrs))


def _fallback_attempts(st: PlanSettings, poses: ToolPoses, fallbacks, reorient_tol: float):
    """(name, settings) of the planner's changed-settings fallbacks in order (turntable,
    reorient, blade of :data:`FALLBACKS`; "split" is the plain per-path plan and the halves)."""
    out = []
    for fb in fallbacks:
        if fb == "turntable":
            # the search from the opposite side of the table (the default search starts at
            # the previous path's angle and stops at the first collision-free one)
            out.append(("turntable 180", dataclasses.replace(
                st, turntable="search", turntable_angle=st.turntable_angle + np.pi)))
        elif fb == "reorient" and reorient_tol > 0:
            for sgn in (1, -1):
                out.append((f"reorient {np.rad2deg(sgn * reorient_tol):+.0f} deg",
                            dataclasses.replace(st, tilt=st.tilt + sgn * reorient_tol)))
        elif fb == "blade":
            own = float(poses.attrs.get("blade_angle", 0.0)) if st.blade == "poses" else \
                (0.0 if st.blade == "bottom" else 1.0)
            other = "bottom" if own != 0.0 else "side"
            out.append((f"{other} blade", dataclasses.replace(st, blade=other)))
    return out


#: planner attempts per patch after its first plan (each fallback attempt, its re-plan of the
#: paths it made safe included, counts one); what is still missing then is refused
FALLBACK_ATTEMPTS = 30


def plan_patch(robot: RobotModel, poses: ToolPoses, target, workpiece=None,
               settings: PlanSettings | None = None, obstacles=None, ctx=None,
               fallbacks=FALLBACKS, reorient_tol: float = np.deg2rad(15.0),
               max_attempts: int = FALLBACK_ATTEMPTS, max_time: float = 0.0):
    """Plan one patch; toolpaths that cannot be made safe go through the fallbacks, the cheap
    per-path ones first, before they are refused:

    1. per path, rung by rung over all failing paths (a rung is tried on every path still
       failing before the next rung): the path alone with the patch's settings ("split"),
       alone with the table's other side ("turntable"), the loop re-oriented by
       +-reorient_tol about its facing axis ("reorient"), the other blade ("blade"), then the
       path in halves ("split"). A path alone is small (seconds) and keeps the paths already
       safe as they are;
    2. only for what is still missing and only if two or more paths are: those paths together
       with each changed-settings fallback (a whole-group plan: minutes on a large patch).

    At most ``max_attempts`` attempts after the first plan, and with ``max_time`` > 0 no
    attempt is started once the fallbacks have run for ``max_time`` seconds of wall time
    (counted from the end of the first plan; an attempt under way is not cut short, so the
    fallbacks may overrun by one attempt). These are the patch's budget: the paths still
    missing then are refused with a reason that names the budget spent. An attempt whose
    plan leaves some of its paths unsafe is planned once more with the paths it made safe
    (only safe plans are kept). Returns (results: the first plan and every safe recovery
    plan, log: one entry per attempt {fallback, paths, recovered, failed, seconds}, refused:
    {path id: reason})."""
    st = settings or PlanSettings()
    t0 = time.perf_counter()
    first = plan(robot, poses, target, workpiece, st, obstacles=obstacles, ctx=ctx)
    results = [first]
    todo = _failed_paths(first)
    if todo and not first.trajectory.safe.all():
        # unsafe samples left after the planner's own re-planning: only safe plans are kept,
        # so plan the other paths once more without the failing ones
        rest = [int(p) for p in np.unique(poses.path_id) if int(p) not in todo]
        results = []
        if rest:
            again = plan(robot, _only_paths(poses, rest), target, workpiece, st,
                         obstacles=obstacles, ctx=ctx)
            if again.trajectory.safe.all():
                results = [again]
                todo = sorted(set(todo) | set(_failed_paths(again)))
            else:
                todo = sorted(int(p) for p in np.unique(poses.path_id))
        else:
            todo = sorted(int(p) for p in np.unique(poses.path_id))
    log = [{"fallback": "none", "paths": sorted(int(p) for p in np.unique(poses.path_id)),
            "recovered": [], "failed": list(todo), "seconds": time.perf_counter() - t0}]
    patch = int(poses.patch_id[0]) if len(poses) else 0
    LOG.info("patch %s: first plan of %d paths -> failed %s (%.1f s)", patch,
             len(log[0]["paths"]), todo, log[0]["seconds"])
    reasons = {p: "unsafe after planning" for p in todo}
    for p, v in first.report.get("unreachable", {}).items():
        reasons[int(p)] = v.get("reason", "unreachable")
    for p, v in first.report.get("excluded", {}).items():
        reasons[int(p)] = v.get("reason", "collision/limits")

    def attempt(name, sub, s_st):
        t1 = time.perf_counter()
        r = plan(robot, sub, target, workpiece, s_st, obstacles=obstacles, ctx=ctx)
        failed = _failed_paths(r)
        tried = sorted(int(p) for p in np.unique(sub.path_id))
        ok = [p for p in tried if p not in failed]
        if ok and not r.trajectory.safe.all():
            # only safe plans are kept: the paths this attempt made safe are planned again
            # with its settings without the failing ones (as the first plan's), instead of
            # dropping them with the failing paths
            again = plan(robot, _only_paths(sub, ok), target, workpiece, s_st,
                         obstacles=obstacles, ctx=ctx)
            if again.trajectory.safe.all():
                r = again
                failed = sorted(set(failed) | set(_failed_paths(again)))
                ok = [p for p in tried if p not in failed]
        entry = {"fallback": name, "paths": tried, "recovered": ok, "failed": failed,
                 "seconds": time.perf_counter() - t1}
        log.append(entry)
        LOG.info("patch %s: %s -> failed %s (%.1f s)", patch, name, failed, entry["seconds"])
        if ok and r.trajectory.safe.all():
            r.report["fallback"] = name
            results.append(r)
            return ok
        entry["recovered"] = []
        return []

    t_fb = time.perf_counter()
    spent = []  # which budget stopped the fallbacks: "attempts" / "time"

    def budget_left() -> bool:
        if len(log) - 1 >= max_attempts:
            spent.append("attempts")
            return False
        if max_time > 0 and time.perf_counter() - t_fb >= max_time:
            spent.append("time")
            return False
        return True

    changed = _fallback_attempts(st, poses, fallbacks, reorient_tol)
    rungs = ([("alone", st)] if "split" in fallbacks else []) + changed
    halves = "split" in fallbacks
    for rung, s_st in rungs:  # 1. each failing path alone, rung by rung
        for p in list(todo):
            if not budget_left():
                break
            name = f"path {p} alone" + ("" if rung == "alone" else f", {rung}")
            if p in attempt(name, _only_paths(poses, [p]), s_st):
                todo.remove(p)
    if halves:
        for p in list(todo):
            if not budget_left():
                break
            if int((poses.path_id == p).sum()) < 4:
                continue
            new_id = int(poses.path_id.max()) + 1
            got = attempt(f"path {p} in halves ({p}, {new_id})", _halves(poses, p, new_id), st)
            if p in got and new_id in got:
                todo.remove(p)
            elif got:
                reasons[p] = (f"only its {'first' if p in got else 'second'} half could be "
                              "made safe (that half is planned)")
    for name, s_st in changed:  # 2. what is still missing, together
        if len(todo) < 2 or not budget_left():
            break
        got = attempt(f"{name}: paths {todo} together", _only_paths(poses, todo), s_st)
        todo = [p for p in todo if p not in got]
    if todo and spent:
        what = (f"fallback time budget ({max_time:g} s; {time.perf_counter() - t_fb:.0f} s "
                f"of fallbacks)" if spent[-1] == "time" else
                f"fallback budget ({max_attempts} attempts)")
        for p in todo:
            reasons[p] = reasons.get(p, "unsafe") + f"; the patch's {what} was spent"
        LOG.info("patch %s: the %s was spent, refused %s", patch, what, todo)
    refused = {int(p): reasons.get(p, "unsafe") for p in todo}
    if not results:  # nothing safe: the patch is refused, the robot stays at rest
        results = [refused_result(first, refused)]
    return results, log, refused


def refused_result(res: PlanResult, refused: dict) -> PlanResult:
    """A patch none of whose toolpaths could be made safe, as the robot would do it: its rest
    pose alone (one safe sample, nothing cut), the first plan's report kept (its unsafe
    samples and reasons) with every toolpath listed as refused."""
    tr = res.trajectory
    keep = slice(0, 1)
    attrs = dict(tr.attrs)
    attrs["excluded_paths"] = sorted({int(p) for p in refused} |
                                     {int(p) for p in attrs.get("excluded_paths", [])})
    attrs["refused_patch"] = True
    traj = Trajectory(tr.q[keep], tr.labels[keep], np.full(1, -1), tr.times[keep] * 0.0,
                      np.ones(1, bool), attrs)
    rep = dict(res.report)
    rep["refused_unsafe_samples"] = rep.get("unsafe_samples", [])
    rep["unsafe_samples"] = []
    rep["samples"], rep["cut_samples"] = 1, 0
    fin = {k: (v[keep] if isinstance(v, np.ndarray) and len(v) == len(tr) else v)
           for k, v in res.final_check.items()}
    import types

    prob = types.SimpleNamespace(labels=tr.labels[keep])
    return PlanResult(traj, rep, res.initial_check, fin, prob, tr.q[keep, :6])


def merge_results(results: list) -> PlanResult:
    """The plans of one patch (the first and its recoveries) as one PlanResult: the
    trajectories one after another (sharing the rest pose), the checks concatenated and the
    report figures summed (times, samples) or combined (excluded/unreachable paths: only those
    no recovery planned)."""
    if len(results) == 1:
        return results[0]
    import types

    trs = [r.trajectory for r in results]
    sl = [slice(None)] + [slice(1, None)] * (len(trs) - 1)
    t_off = np.cumsum([0.0] + [float(t.times[-1]) for t in trs[:-1]])
    q = np.vstack([t.q[s] for t, s in zip(trs, sl, strict=True)])
    lab = np.concatenate([t.labels[s] for t, s in zip(trs, sl, strict=True)])
    pid = np.concatenate([t.path_id[s] for t, s in zip(trs, sl, strict=True)])
    tt = np.concatenate([(t.times + o)[s] for t, o, s in zip(trs, t_off, sl, strict=True)])
    safe = np.concatenate([t.safe[s] for t, s in zip(trs, sl, strict=True)])
    planned = {int(p) for r in results for p in np.unique(r.trajectory.path_id[
        r.trajectory.labels == CUT])}
    rep = dict(results[0].report)
    for k in ("samples", "cut_samples", "iterations", "evaluations", "time_total",
              "time_distance", "time_kinematics", "time_solve", "time_assemble",
              "distance_queries", "initial_collisions"):
        rep[k] = sum(r.report.get(k, 0) for r in results)
    for k in ("excluded", "unreachable"):
        rep[k] = {p: v for r in results for p, v in r.report.get(k, {}).items()
                  if int(p) not in planned}
    rep["transitions"] = [t for r in results for t in r.report.get("transitions", [])]
    rep["unsafe_samples"] = np.flatnonzero(~safe).tolist()
    fin = {}
    for k in ("ok", "deviates", "self", "spheres_obstacles", "arm_workpiece",
              "tool_workpiece", "tool_obstacles", "joint_margin", "pos_err"):
        fin[k] = np.concatenate([r.final_check[k][s] for r, s in zip(results, sl,
                                                                       strict=True)])
    attrs = dict(trs[0].attrs)
    attrs["excluded_paths"] = sorted({int(p) for k in ("excluded", "unreachable")
                                      for p in rep[k]})
    traj = Trajectory(q, lab, pid, tt, safe, attrs)
    prob = types.SimpleNamespace(labels=lab)
    return PlanResult(traj, rep, results[0].initial_check, fin, prob,
                      q[:, :6])


def plan_sequence(robot: RobotModel, patches: list, target, stock, settings=None,
                  voxel: float = 0.002, extra_obstacles=None, ctx=None,
                  fallbacks=FALLBACKS, reorient_tol: float = np.deg2rad(15.0),
                  max_attempts: int = FALLBACK_ATTEMPTS, max_time: float = 0.0):
    """Plan patches one after another (:func:`plan_patch`: with the fallbacks): after each
    patch the voxel stock is carved by the safe part of that patch's trajectory (what the robot
    really leaves: refused toolpaths and unsafe samples are not cut) and its boundary becomes
    the workpiece of the next patch.

    Returns (results (list of PlanResult, one per patch, recoveries merged), carved
    VoxelStock); each result's report has "fallbacks" (the attempts) and "refused"."""
    from fabflow.nodes.types import Mesh

    from .scallop import patch_scallop
    from .simulate import boundary_mesh, carve, voxelize

    vs = voxelize(stock.vertices, stock.faces, voxel)
    wp = stock
    obstacles = obstacle_grid(robot, extra=extra_obstacles)
    results = []
    for tp in patches:
        rs, log, refused = plan_patch(robot, tp, target, wp, settings, obstacles, ctx,
                                      fallbacks, reorient_tol, max_attempts, max_time)
        carved = False
        for r in rs:
            if r.trajectory.safe.all():
                carve(vs, robot, r.trajectory)
                carved = True
        if carved:
            V, F = boundary_mesh(vs)
            wp = Mesh(V, F, name="carved stock")
        res = merge_results(rs)
        res.report["fallbacks"] = log
        res.report["fallback_budget"] = int(max_attempts)
        res.report["fallback_time"] = float(max_time)
        res.report["fallback_seconds"] = float(sum(e["seconds"] for e in log[1:]))
        res.report["refused"] = refused
        # the physical floor of the deviation: the scallops the loop's profile leaves between
        # this patch's toolpaths (measured spacing)
        res.report["scallop"] = patch_scallop(robot.tool.centerline, tp.positions, tp.path_id)
        results.append(res)
    return results, vs


def order_patches(patches: list, band: float = 0.01) -> list[int]:
    """The planner's patch order ("auto"): top down, and among patches at about the same
    height the least turntable travel from the previous one.

    Each patch is located by its poses' centroid (object frame, z along the turntable axis):
    height z and azimuth atan2(y, x) about the axis. The patches are taken in bands of
    ``band`` metres of height from the top (clay cut from above falls away from what is still
    to be carved, and the finished lower patches are not passed over again); within a band
    the next patch is the one whose azimuth is nearest to the previous patch's (a patch whose
    centroid lies within ``band`` of the axis has no azimuth: it comes first in its band).
    Returns indices into ``patches``."""
    if not len(patches):
        return []
    c = np.array([np.asarray(tp.positions, float).mean(0) for tp in patches])
    z = c[:, 2]
    rad = np.hypot(c[:, 0], c[:, 1])
    az = np.arctan2(c[:, 1], c[:, 0])
    level = np.floor((z.max() - z) / band + 1e-9).astype(int)
    order: list[int] = []
    prev = None
    for lv in np.unique(level):
        left = [int(i) for i in np.flatnonzero(level == lv)]
        while left:
            def travel(i, prev=prev):
                if rad[i] < band or prev is None:
                    return (0.0 if rad[i] < band else 1.0, -z[i])
                return (1.0, abs((az[i] - prev + np.pi) % (2 * np.pi) - np.pi))
            nxt = min(left, key=lambda i: (travel(i), -z[i], i))
            left.remove(nxt)
            order.append(nxt)
            if rad[nxt] >= band:
                prev = az[nxt]
    return order
