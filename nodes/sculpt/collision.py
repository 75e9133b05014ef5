"""Sphere-model collision queries of the robot cell (no derivatives): used to pick IK branches
and for reports. The planner's differentiable versions live in :mod:`.plan`."""

from __future__ import annotations

import numpy as np

from .kinematics import rot_axis

__all__ = ["clearances", "config_violation", "trajectory_clearances", "clearance_summary"]


def clearances(robot, Q: np.ndarray, theta, obstacles=None, workpiece=None,
               cutoff: float | None = None) -> dict:
    """Minimum clearance (m) per config for: 'self' (non-adjacent link sphere pairs),
    'obstacles' (spheres of links >= 2 and the tool vs table/turntable grid), 'workpiece'
    (arm spheres, tool handle excluded, vs the workpiece in the object frame).

    Q (n, 6); theta scalar or (n,). Missing distance objects give +inf. ``cutoff``: workpiece
    distances beyond it may be returned as a lower bound (faster; enough for violations).
    """
    Q = np.atleast_2d(Q)
    n = len(Q)
    k = robot.kin(Q)
    Ps, _ = robot.points(k, robot.spheres_link, robot.spheres_c)
    r = robot.spheres_r
    a, b = robot.pairs[:, 0], robot.pairs[:, 1]
    dpair = np.linalg.norm(Ps[:, a] - Ps[:, b], axis=2) - r[a] - r[b]
    dself = dpair.min(axis=1)
    out = {"self": dself}
    # minimum over samples per link pair
    la, lb = robot.spheres_link[a], robot.spheres_link[b]
    per = {}
    mins = dpair.min(axis=0)
    for x, y, v in zip(la, lb, mins, strict=True):
        key = (int(min(x, y)), int(max(x, y)))
        per[key] = min(per.get(key, np.inf), float(v))
    out["pairs"] = per
    mov = np.flatnonzero(robot.spheres_link >= 2)
    if obstacles is not None:
        d, _ = obstacles.query(Ps[:, mov].reshape(-1, 3))
        out["obstacles"] = (d.reshape(n, -1) - r[mov]).min(axis=1)
    else:
        out["obstacles"] = np.full(n, np.inf)
    arm = np.flatnonzero((robot.spheres_link >= 2) & (robot.spheres_link <= 6))
    if workpiece is not None:
        th = np.broadcast_to(np.asarray(theta, float), (n,))
        P = Ps[:, arm]
        R = rot_axis(robot.turntable_axis, -th)
        Po = np.einsum("nab,nkb->nka", R, P - robot.turntable_center)
        d, _ = workpiece.query(Po.reshape(-1, 3), cutoff=cutoff)
        out["workpiece"] = (d.reshape(n, -1) - r[arm]).min(axis=1)
    else:
        out["workpiece"] = np.full(n, np.inf)
    return out


def config_violation(robot, Q, theta, obstacles=None, workpiece=None, margin=0.01,
                     self_margin=0.005) -> np.ndarray:
    """Summed clearance shortfall (m) per config: 0 when every margin holds."""
    cut = margin + float(robot.spheres_r.max()) + 0.01
    c = clearances(robot, Q, theta, obstacles, workpiece, cutoff=cut)
    v = np.maximum(self_margin - c["self"], 0)
    v += np.maximum(margin - c["obstacles"], 0)
    v += np.maximum(margin - c["workpiece"], 0)
    return v


def trajectory_clearances(rb, Q, theta, labels, obstacles, workpiece, target, prof_local,
                          tool_margin: float, margin: float, self_margin: float) -> dict:
    """Per-sample clearances of arm joints Q (n, 6) at turntable angles theta (n,): link-sphere
    self clearance, spheres (links >= 2 and tool handle) vs table/turntable, arm spheres and
    tool-handle spheres vs the workpiece, the cutting profile's gouge into the target (cut and
    interface samples), joint-limit margin; and ``ok`` per sample with the planner's margins."""
    Q = np.asarray(Q, float)
    n = len(Q)
    k = rb.kin(Q)
    Ps, _ = rb.points(k, rb.spheres_link, rb.spheres_c)
    r = rb.spheres_r
    a, b = rb.pairs[:, 0], rb.pairs[:, 1]
    dself = (np.linalg.norm(Ps[:, a] - Ps[:, b], axis=2) - r[a] - r[b]).min(1)
    mov = np.flatnonzero(rb.spheres_link >= 2)
    d, _ = obstacles.query(Ps[:, mov].reshape(-1, 3))
    dobs = (d.reshape(n, -1) - r[mov]).min(1)
    R = rot_axis(rb.turntable_axis, -np.asarray(theta, float))

    def obj(P):  # (n, m, 3) world -> object frame
        return np.einsum("nab,nkb->nka", R, P - rb.turntable_center)

    out = {}
    for name, sel in (("arm_workpiece", (rb.spheres_link >= 2) & (rb.spheres_link <= 6)),
                      ("tool_workpiece", rb.spheres_link == 7)):
        ix = np.flatnonzero(sel)
        d, _ = workpiece.query(obj(Ps[:, ix]).reshape(-1, 3))
        out[name] = (d.reshape(n, -1) - r[ix]).min(1)
    Pt, _ = rb.tool_points(k, prof_local)
    d, _ = target.query(obj(Pt).reshape(-1, 3))
    gouge = np.maximum(-d.reshape(n, -1).min(1), 0.0)
    gouge[labels == 0] = 0.0
    jl = np.minimum(Q - rb.q_lo[:6], rb.q_hi[:6] - Q).min(1)
    tool_lam = np.where(labels == 0, margin, tool_margin)
    ok = ((dself >= self_margin - 1e-3) & (dobs >= margin - 1e-3)
          & (out["arm_workpiece"] >= margin - 1e-3)
          & (out["tool_workpiece"] >= tool_lam - 1e-3) & (jl >= 0))
    return {"self": dself, "obstacles": dobs, **out, "gouge": gouge, "joint_margin": jl,
            "ok": ok}


def clearance_summary(c: dict) -> dict:
    """Colliding samples and the smallest clearances of :func:`trajectory_clearances`."""
    return {"colliding_samples": int((~c["ok"]).sum()), "samples": int(len(c["ok"])),
            "min_self_clearance": float(c["self"].min()),
            "min_obstacle_clearance": float(c["obstacles"].min()),
            "min_arm_workpiece_clearance": float(c["arm_workpiece"].min()),
            "min_tool_workpiece_clearance": float(c["tool_workpiece"].min()),
            "max_gouge": float(c["gouge"].max()),
            "min_joint_limit_margin": float(c["joint_margin"].min())}
