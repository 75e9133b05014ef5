"""Free transitions planned move by move with the export's own checks (RobotSculptor II).

A free move the planner's optimisation leaves unsafe is planned again here, without the
optimiser (:func:`plan_transition`): joint-linear with the turntable turning at either end, a
retreat along the tool axis or straight up (3/6/10 cm), the clearance pose 15 cm above the
rest pose, then RRT-Connect in joint + turntable space whose every node and edge the export's
verification certifies (:mod:`.verify`), shortcut afterwards. :func:`repair_transitions`
splices such transitions into a plan; :func:`bridge_paths` replaces a failing toolpath by one
certified transition so that the other paths keep their optimised samples. Angles in rad,
lengths in m.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np

from .plan import FREE, Problem, _export_failures, _step_bounds

LOG = logging.getLogger(__name__)

__all__ = ["plan_transition", "splice_transition", "bridge_paths", "repair_transitions"]

def _densify(W: np.ndarray, step: float) -> np.ndarray:
    """Waypoints W (m, 7) with samples inserted on every arm move so that no joint moves more
    than ``step`` (rad) between two samples (the same joint-linear path; a turntable turn, an
    arm standing still, stays one move). The first waypoint is left out (it is the sample
    before the transition)."""
    out = []
    for a, b in zip(W[:-1], W[1:], strict=True):
        n = max(1, int(np.ceil(np.abs(b[:6] - a[:6]).max() / step)))
        s = np.arange(1, n + 1)[:, None] / n
        seg = a[None] + s * (b - a)[None]
        seg[:, 6] = b[6]
        out.append(seg)
    return np.vstack(out) if out else np.zeros((0, 7))


def _retract(rb, q: np.ndarray, heights, direction=None) -> list:
    """Configurations (7,) lifting the tool from configuration q (arm joints + turntable)
    to each of ``heights`` (m) along ``direction`` (world; default the tool's inclining axis,
    tool x, away from the surface as the approach/retreat), the tool's orientation kept, by
    IK on q's branch; stops at the first height it cannot reach."""
    k = rb.kin(q[None, :6])
    T = k.tool[0]
    d = T[:3, 0] if direction is None else np.asarray(direction, float)
    out = []
    prev = q[:6]
    for h in heights:
        P = T[:3, 3] + h * d
        qq, ok = rb.ik_path(P[None], T[None, :3, :3], q_start=prev)
        if not ok.all():
            break
        qn = prev + (qq[0] - prev + np.pi) % (2 * np.pi) - np.pi
        if np.abs(qn - prev).max() > 1.0 or np.any(qn < rb.q_lo[:6]) or \
                np.any(qn > rb.q_hi[:6]):
            break
        out.append(np.append(qn, q[6]))
        prev = qn
    return out


def _clear_retract(rb, checker, q: np.ndarray, heights) -> list:
    """The longest retreat from q (:func:`_retract`) whose configurations all pass the
    export's checks, along the tool's inclining axis, the turntable axis (up) or half-way
    between (the chest of a figure facing the robot retracts into the arm along its tool
    axis; up is clear)."""
    x = rb.kin(q[None, :6]).tool[0, :3, 0]
    up = np.asarray(rb.turntable_axis, float)
    best: list = []
    for d in (x, up, (x + up) / max(np.linalg.norm(x + up), 1e-9)):
        ch = _retract(rb, q, heights, d)
        if ch:
            ok = _config_ok(rb, checker, np.vstack(ch))
            n = int(np.argmin(ok)) if not ok.all() else len(ch)
            ch = ch[:n]
        if len(ch) > len(best):
            best = ch
        if len(best) == len(heights):
            break
    return best


def _hub(rb, height: float = 0.15) -> np.ndarray:
    """The transitions' clearance pose: the rest pose with the tool raised by ``height`` (m)
    along the turntable axis (orientation kept; the rest pose itself when unreachable)."""
    rest = np.asarray(rb.q_rest[:6], float)
    got = _retract(rb, np.append(rest, 0.0), [height / 3, 2 * height / 3, height],
                   rb.turntable_axis)
    return got[-1][:6] if len(got) == 3 else rest


def _config_ok(rb, checker, Q: np.ndarray, label: int = FREE) -> np.ndarray:
    """The export's checks at configurations Q (m, 7) (every clearance and the singularity
    distance, joint limits): ok per configuration."""
    from .verify import _evaluate

    vs, obst, wp, prof = checker
    m = len(Q)
    slack = _evaluate(rb, vs, Q, np.full(m, label), obst, wp, prof, np.arange(m), [], {})
    inside = np.all((Q[:, :6] >= rb.q_lo[:6]) & (Q[:, :6] <= rb.q_hi[:6]), axis=1)
    return (slack >= 0) & inside


def _edge_ok(rb, checker, a: np.ndarray, b: np.ndarray, label: int = FREE) -> bool:
    """The export's certification of the joint-linear move a -> b (7,)."""
    from .verify import _certify

    vs, obst, wp, prof = checker
    fails: list = []
    _certify(rb, vs, a[None], b[None], np.full(1, label), np.zeros(1, int), obst, wp, prof,
             fails, {})
    return not fails


def _rrt_connect(rb, checker, qa: np.ndarray, qb: np.ndarray, rng, iters: int = 150,
                 step: float = 0.35, spread: float = 1.0) -> list | None:
    """RRT-Connect between configurations qa and qb (7,, one turntable angle) in the arm's
    joint space, every node and edge passed by the export's own checks; random samples in
    the box around qa and qb widened by ``spread`` rad, elbow and wrist kept on the rest
    pose's side. Returns the waypoints from qa to qb (shortcut greedily) or None."""
    side = np.sign(np.sin(np.asarray(rb.q_rest, float)[[2, 4]]))
    lo = np.maximum(np.minimum(qa[:6], qb[:6]) - spread, rb.q_lo[:6])
    hi = np.minimum(np.maximum(qa[:6], qb[:6]) + spread, rb.q_hi[:6])
    th = qa[6]
    trees = [[qa[:6]], [qb[:6]]]
    parents = [[-1], [-1]]

    def extend(t, target):
        nodes = np.asarray(trees[t])
        j = int(np.argmin(np.abs(nodes - target).sum(1)))
        d = target - nodes[j]
        n = np.abs(d).max()
        new = target if n <= step else nodes[j] + d * (step / n)
        a, b = np.append(nodes[j], th), np.append(new, th)
        if not _config_ok(rb, checker, b[None])[0] or not _edge_ok(rb, checker, a, b):
            return None
        trees[t].append(new)
        parents[t].append(j)
        return len(trees[t]) - 1

    def chain(t, i):
        out = []
        while i >= 0:
            out.append(trees[t][i])
            i = parents[t][i]
        return out

    for it in range(iters):
        x = lo + rng.random(6) * (hi - lo)
        if np.sign(np.sin(x[2])) != side[0] or np.sign(np.sin(x[4])) != side[1]:
            continue
        a = it % 2  # grow both trees in turn
        i = extend(a, x)
        if i is None:
            continue
        # connect the other tree towards the new node
        other = 1 - a
        target = trees[a][i]
        j = None
        for _ in range(40):
            jn = extend(other, target)
            if jn is None:
                break
            j = jn
            if np.abs(trees[other][j] - target).max() < 1e-12:
                pa, pb = chain(a, i), chain(other, j)
                path = pa[::-1] + pb[1:] if a == 0 else pb[::-1] + pa[1:]
                path = [np.append(p, th) for p in path]
                return _shortcut(rb, checker, path)
    return None


def _shortcut(rb, checker, path: list) -> list:
    """Greedy shortcut of a waypoint path: from each kept waypoint, the farthest later one
    the export's check lets it reach directly."""
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not _edge_ok(rb, checker, path[i], path[j]):
            j -= 1
        out.append(path[j])
        i = j
    return out


def plan_transition(pr: Problem, checker, qa: np.ndarray, qb: np.ndarray, ends=(FREE, FREE),
                    pids=(-1, -1), heights=(0.03, 0.06, 0.1), rng=None, rrt_iters: int = 400
                    ) -> tuple[np.ndarray | None, str]:
    """A free transition from configuration qa to qb (arm joints + turntable, (7,)) that the
    export's checks pass, found without the optimiser (the planner's samples only see the
    moves between them through a sagitta bound; this is certified move by move):

    1. joint-linear, the table turning at the start or at the end;
    2. retract along the tool's inclining axis to a clearance height (``heights``) at both
       ends, the table turning at the top of one of them, joint-linear between the tops;
    3. the same through the clearance pose (:func:`_hub`: the rest pose with the tool 15 cm
       higher) or the rest pose, the table turning there;
    4. RRT-Connect (:func:`_rrt_connect`) from the top of the retreat to the clearance pose
       and from there to the top of the approach.

    ``ends`` (labels) and ``pids`` (toolpaths) of qa and qb as in the trajectory (the export
    takes the margins of a move's half from its nearer sample). Returns (the samples strictly
    between qa and qb (m, 7), no joint moving more than free_joint_step between two, and the
    name of the way found) or (None, reason)."""
    rb, st = pr.robot, pr.settings
    rng = np.random.default_rng(0) if rng is None else rng
    tha, thb = float(qa[6]), float(qb[6])
    rest = np.asarray(rb.q_rest[:6], float)

    def at(q, th):
        return np.append(np.asarray(q, float)[:6], th)

    def tried(W):
        inner = _densify(np.vstack([qa[None]] + [np.atleast_2d(w) for w in W] + [qb[None]]),
                         st.free_joint_step)[:-1]
        seq = np.vstack([qa[None], inner, qb[None]])
        lab = np.concatenate([[ends[0]], np.full(len(inner), FREE), [ends[1]]])
        pid = np.concatenate([[pids[0]], np.full(len(inner), -1), [pids[1]]])
        if not len(inner):
            return None
        return inner if not _export_failures(rb, checker, seq, lab, pid) else None

    for q, lab in ((qa, ends[0]), (qb, ends[1])):
        if not _config_ok(rb, checker, q[None], lab)[0]:
            return None, "an end of the transition fails the export's checks itself"
    up_a = _clear_retract(rb, checker, qa, heights)
    up_b = _clear_retract(rb, checker, qb, heights)
    hub = _hub(rb)
    cands = [("joint-linear, turn at the start", [at(qa, thb)]),
             ("joint-linear, turn at the end", [at(qb, tha)])]
    for h in range(min(len(up_a), len(up_b))):
        A, B = up_a[: h + 1], up_b[: h + 1]
        hb = [at(b, thb) for b in B[::-1]]
        cands.append((f"retract {heights[h] * 1000:.0f} mm, turn at the top of the retreat",
                      A + [at(A[-1], thb)] + hb))
        cands.append((f"retract {heights[h] * 1000:.0f} mm, turn at the top of the approach",
                      A + [at(B[-1], tha)] + hb))
    A = up_a
    B = [at(b, thb) for b in up_b[::-1]]
    for nm, q_h in (("the clearance pose", hub), ("the rest pose", rest)):
        cands.append((f"through {nm}", [at(q_h, tha), at(q_h, thb)]))
        if A or B:
            cands.append((f"retract {len(A)}/{len(B)} heights, through {nm}",
                          A + [at(q_h, tha), at(q_h, thb)] + B))
    for name, W in cands:
        got = tried(W)
        if got is not None:
            return got, name
    # 4. sampled: retreat top -> clearance pose (table at tha), clearance pose -> approach top
    A_top = up_a[-1] if up_a else qa
    B_top = at(up_b[-1], thb) if up_b else qb
    p1 = _rrt_connect(rb, checker, A_top, at(hub, tha), rng, rrt_iters)
    if p1 is not None:
        p2 = _rrt_connect(rb, checker, at(hub, thb), B_top, rng, rrt_iters)
        if p2 is not None:
            W = up_a + p1[1:] + p2 + B[1:]
            got = tried(W)
            if got is not None:
                return got, "retract, RRT-Connect through the clearance pose"
    return None, "no transition found (joint-linear, retract, clearance pose, RRT-Connect)"


def _free_runs(labels: np.ndarray) -> list[tuple[int, int]]:
    """(first, stop) of every run of consecutive free samples."""
    fr = np.asarray(labels) == FREE
    d = np.diff(np.concatenate([[0], fr.astype(int), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(),
                    strict=True))


def splice_transition(pr: Problem, X: np.ndarray, lo: int, hi: int, W: np.ndarray
                      ) -> tuple[Problem, np.ndarray]:
    """The problem and joints with the samples lo..hi-1 replaced by free samples W (m, 7)
    (not fixed, no pose to match): the cut pairs/triples inside the range are dropped (with
    their input spacing), the later ones shifted."""
    m = len(W)
    shift = m - (hi - lo)

    def cat(a, mid):
        return np.concatenate([a[:lo], mid, a[hi:]])

    def remap(ix):
        ix = np.asarray(ix, int)
        return np.where(ix >= hi, ix + shift, ix)

    def outside(ix):
        return ~((ix >= lo) & (ix < hi)).any(axis=1)

    assert not pr.fixed[lo:hi].any()
    labels = cat(pr.labels, np.full(m, FREE))
    kp, kt = outside(pr.cut_pairs), outside(pr.cut_triples)
    lbar = pr.lbar[kp]
    new = dataclasses.replace(
        pr, q0=cat(pr.q0, W[:, :6]), theta=cat(pr.theta, W[:, 6]), labels=labels,
        path_id=cat(pr.path_id, np.full(m, -1)), fixed=cat(pr.fixed, np.zeros(m, bool)),
        match_pos=cat(pr.match_pos, np.full((m, 3), np.nan)),
        match_axes=cat(pr.match_axes, np.full((m, 3, 3), np.nan)),
        cut_pairs=remap(pr.cut_pairs[kp]).reshape(-1, 2),
        cut_triples=remap(pr.cut_triples[kt]).reshape(-1, 3), lbar=lbar,
        delta=_step_bounds(pr.settings, labels, lbar),
        pose_index=cat(pr.pose_index, np.full(m, -1)))
    return new, cat(X, W[:, :6])


def bridge_paths(pr: Problem, X: np.ndarray, pids, checker, report: dict):
    """The trajectory without toolpaths ``pids``: each one, with the free transitions into
    and out of it, replaced by one transition from the sample before to the sample after
    (:func:`plan_transition`, certified by the export's checks), the other paths' optimised
    samples kept as they are. Returns (problem, joints) or None when a bridge is not found."""
    log = report.setdefault("transitions", [])
    rng = np.random.default_rng(1)
    for p in sorted(pids, key=lambda p: -int(np.flatnonzero(pr.path_id == p)[0])):
        ix = np.flatnonzero(pr.path_id == p)
        s, e = int(ix[0]), int(ix[-1]) + 1
        fr = pr.labels == FREE
        f0 = s
        while f0 > 0 and fr[f0 - 1] and not pr.fixed[f0 - 1]:
            f0 -= 1
        f1 = e
        while f1 < len(X) and fr[f1] and not pr.fixed[f1]:
            f1 += 1
        a, b = f0 - 1, min(f1, len(X) - 1)
        t0 = time.perf_counter()
        qa, qb = np.append(X[a], pr.theta[a]), np.append(X[b], pr.theta[b])
        W, how = plan_transition(pr, checker, qa, qb, (int(pr.labels[a]), int(pr.labels[b])),
                                 (int(pr.path_id[a]), int(pr.path_id[b])), rng=rng)
        log.append({"samples": [a + 1, b], "bridges_path": int(p), "found": W is not None,
                    "how": how, "seconds": round(time.perf_counter() - t0, 2)})
        LOG.info("bridge over path %s: %s (%.1f s)", int(p), how, time.perf_counter() - t0)
        if W is None:
            return None
        pr, X = splice_transition(pr, X, a + 1, b, W)
    return pr, X


def repair_transitions(pr: Problem, X: np.ndarray, ok: np.ndarray, checker, report: dict
                       ) -> tuple[Problem, np.ndarray]:
    """Every free transition with a sample the checks failed near (``ok`` False), replaced by
    :func:`plan_transition`'s certified one when it finds one (report "transitions": one
    entry per transition tried: samples, way found or reason, seconds)."""
    log = report.setdefault("transitions", [])
    rng = np.random.default_rng(0)
    # later runs first: a splice shifts only the samples after it
    for first, stop in reversed(_free_runs(pr.labels)):
        t0 = time.perf_counter()
        a = first - 1 if first > 0 else 0  # the sample before (the rest pose at the start)
        b = stop if stop < len(X) else len(X) - 1
        lo, hi = a + 1, b
        if hi <= lo:
            continue
        run = np.arange(a, b + 1)
        q_run = np.column_stack([X[run], pr.theta[run]])
        # the whole-trajectory check names the worst configuration per check only: each
        # transition is checked on its own (the export's checks on its samples and moves)
        if ok[first:stop].all() and not _export_failures(pr.robot, checker, q_run,
                                                         pr.labels[run], pr.path_id[run]):
            continue
        qa = np.append(X[a], pr.theta[a])
        qb = np.append(X[b], pr.theta[b])
        W, how = plan_transition(pr, checker, qa, qb, (int(pr.labels[a]), int(pr.labels[b])),
                                 (int(pr.path_id[a]), int(pr.path_id[b])), rng=rng)
        log.append({"samples": [int(lo), int(hi)], "into_path": int(pr.path_id[b]),
                    "found": W is not None, "how": how,
                    "seconds": round(time.perf_counter() - t0, 2)})
        LOG.info("transition into path %s: %s (%.1f s)", int(pr.path_id[b]), how,
                 time.perf_counter() - t0)
        if W is not None:
            pr, X = splice_transition(pr, X, lo, hi, W)
    return pr, X
