"""Sphere-model collision queries of the robot cell (no derivatives): used to pick IK branches
and for reports. The planner's differentiable versions live in :mod:`.plan`."""

from __future__ import annotations

import numpy as np

__all__ = ["clearances", "config_violation"]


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
        from .kinematics import rot_axis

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
