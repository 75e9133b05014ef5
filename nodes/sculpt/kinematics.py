"""UR5 kinematics helpers: closed-form inverse kinematics (Hawkins 2013), branch selection by
dynamic programming, and axis-angle rotations (turntable).

All angles in radians. The IK works in the controller's ``base`` frame (= DH frame 0) and
returns joint vectors whose forward kinematics reproduces ``base_T_tool0`` (DH frame 6).
"""

from __future__ import annotations

import numpy as np

__all__ = ["UR5_DH", "ik_ur", "select_branches", "rot_axis", "wrap_near"]

#: UR5 (CB3) nominal standard DH: d1, a2, a3, d4, d5, d6 (metres)
UR5_DH = dict(d1=0.089159, a2=-0.425, a3=-0.39225, d4=0.10915, d5=0.09465, d6=0.0823)


def rot_axis(axis, angle) -> np.ndarray:
    """Rotation matrix/matrices about unit ``axis`` by ``angle`` (scalar or (n,)): (3,3)/(n,3,3)."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    th = np.asarray(angle, float)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    s = np.sin(th)[..., None, None]
    c = np.cos(th)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def ik_ur(T: np.ndarray, dh: dict | None = None, tol: float = 1e-9
          ) -> tuple[np.ndarray, np.ndarray]:
    """All closed-form IK solutions of a UR arm for target(s) ``T`` (4,4) or (n,4,4).

    Returns ``(Q, ok)``: Q (n, 8, 6) joint vectors wrapped to (-pi, pi], ok (n, 8) bool telling
    which branches exist (target reachable for that shoulder/wrist/elbow choice).
    Branch index = 4*shoulder + 2*wrist + elbow.
    """
    p = dh or UR5_DH
    d1, a2, a3, d4, d5, d6 = p["d1"], p["a2"], p["a3"], p["d4"], p["d5"], p["d6"]
    T = np.asarray(T, float)
    single = T.ndim == 2
    T = T.reshape(-1, 4, 4)
    n = T.shape[0]
    Q = np.zeros((n, 8, 6))
    ok = np.ones((n, 8), bool)
    R = T[:, :3, :3]
    P = T[:, :3, 3]
    # shoulder (q1): wrist centre p05 = p - d6 * z6
    p05 = P - d6 * R[:, :, 2]
    rho = np.hypot(p05[:, 0], p05[:, 1])
    ratio = d4 / np.maximum(rho, 1e-12)
    reach1 = ratio <= 1 + tol
    phi = np.arccos(np.clip(ratio, -1, 1))
    psi = np.arctan2(p05[:, 1], p05[:, 0])
    for s_i, sgn in enumerate((1.0, -1.0)):
        q1 = psi + sgn * phi + np.pi / 2
        c1, s1 = np.cos(q1), np.sin(q1)
        # wrist 2 (q5)
        c5v = (P[:, 0] * s1 - P[:, 1] * c1 - d4) / d6
        reach5 = np.abs(c5v) <= 1 + tol
        a5 = np.arccos(np.clip(c5v, -1, 1))
        for w_i, q5 in enumerate((a5, -a5)):
            s5 = np.sin(q5)
            sing = np.abs(s5) < 1e-10
            s5s = np.where(sing, 1.0, s5)
            # wrist 3 (q6): row z of R16 = [s5 c6, -s5 s6, c5]
            T01 = _dh(q1, d1, 0.0, np.pi / 2)
            M = np.linalg.inv(T01) @ T
            q6 = np.where(sing, 0.0, np.arctan2(-M[:, 2, 1] / s5s, M[:, 2, 0] / s5s))
            # planar RRR (q2, q3, q4) in frame 1
            # T14 = T01^-1 * T06 * T46^-1
            T45 = _dh(q5, d5, 0.0, -np.pi / 2)
            T56 = _dh(q6, d6, 0.0, 0.0)
            T46 = T45 @ T56
            T14 = np.linalg.inv(T01) @ T @ np.linalg.inv(T46)
            px, py = T14[:, 0, 3], T14[:, 1, 3]
            c3v = (px * px + py * py - a2 * a2 - a3 * a3) / (2 * a2 * a3)
            reach3 = np.abs(c3v) <= 1 + tol
            a3c = np.arccos(np.clip(c3v, -1, 1))
            for e_i, q3 in enumerate((a3c, -a3c)):
                q2 = np.arctan2(py, px) - np.arctan2(a3 * np.sin(q3), a2 + a3 * np.cos(q3))
                # q4 = angle of x4 in frame 1 minus (q2 + q3)
                q234 = np.arctan2(T14[:, 1, 0], T14[:, 0, 0])
                q4 = q234 - q2 - q3
                b = 4 * s_i + 2 * w_i + e_i
                Q[:, b] = np.stack([q1, q2, q3, q4, q5, q6], axis=1)
                ok[:, b] = reach1 & reach5 & reach3
    Q = (Q + np.pi) % (2 * np.pi) - np.pi
    if single:
        return Q[0], ok[0]
    return Q, ok


def _dh(theta, d, a, alpha):
    """Standard DH transforms for an array of joint angles: (n, 4, 4)."""
    theta = np.asarray(theta, float)
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    n = theta.shape[0]
    A = np.zeros((n, 4, 4))
    A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 0, 3] = ct, -st * ca, st * sa, a * ct
    A[:, 1, 0], A[:, 1, 1], A[:, 1, 2], A[:, 1, 3] = st, ct * ca, -ct * sa, a * st
    A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = sa, ca, d
    A[:, 3, 3] = 1
    return A


def wrap_near(q, ref):
    """Shift each angle of ``q`` by multiples of 2 pi to be closest to ``ref``."""
    return ref + (np.asarray(q) - ref + np.pi) % (2 * np.pi) - np.pi


def select_branches(Q: np.ndarray, ok: np.ndarray, q_start=None, lo=None, hi=None,
                    weights=None, unary=None, max_jump: float = 1.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Pick one IK branch per sample minimising the summed weighted joint change (dynamic
    programming over samples x branches), unwrapping angles by 2 pi to stay continuous.

    Q (n, 8, 6), ok (n, 8); unary (n, 8) optional extra cost per branch (e.g. collisions).
    Transitions that move a joint by more than ``max_jump`` (a reconfiguration between two
    neighbouring samples) or leave [lo, hi] once unwrapped cost 1e6 each (the step from
    ``q_start`` is free of the jump cost: a free transition precedes it).
    Returns (q (n, 6), feasible (n,) bool) — samples without any
    valid branch keep the previous sample's choice and are flagged infeasible.
    """
    n = Q.shape[0]
    w = np.ones(6) if weights is None else np.asarray(weights, float)
    big = 1e9
    soft = 1e6
    U = np.zeros((n, 8)) if unary is None else np.asarray(unary, float)
    lo6 = None if lo is None else np.asarray(lo, float)[:6].copy()
    hi6 = None if hi is None else np.asarray(hi, float)[:6].copy()
    if lo6 is not None:
        # joints with a range of 3 pi or more are shifted by 2 pi as a whole afterwards: only
        # the narrow ones (the elbow, +-pi) constrain the unwrapped values here
        wide = (hi6 - lo6) >= 3 * np.pi
        lo6[wide], hi6[wide] = -np.inf, np.inf
    cost = np.full((n, 8), big)
    back = np.zeros((n, 8), int)
    Qu = Q.copy()
    # unwrap sample by sample along each branch pair is ambiguous; use wrap_near on parents
    if q_start is None:
        cost[0] = np.where(ok[0], U[0], big)
    else:
        Qu[0] = wrap_near(Q[0], np.asarray(q_start)[None, :6])
        c0 = (w * (Qu[0] - q_start[:6]) ** 2).sum(1) + U[0]
        if lo6 is not None:
            c0 += soft * np.any((Qu[0] < lo6) | (Qu[0] > hi6), axis=1)
        cost[0] = np.where(ok[0], c0, big)
    for i in range(1, n):
        # distance from every previous branch to every current branch, angles wrapped
        diff = (Q[i][None, :, :] - Qu[i - 1][:, None, :] + np.pi) % (2 * np.pi) - np.pi
        c = cost[i - 1][:, None] + (w * diff ** 2).sum(2)
        c = c + soft * (np.abs(diff).max(2) > max_jump)
        if lo6 is not None:
            new = Qu[i - 1][:, None, :] + diff
            c = c + soft * np.any((new < lo6) | (new > hi6), axis=2)
        back[i] = np.argmin(c, axis=0)
        cost[i] = np.where(ok[i], c[back[i], np.arange(8)] + U[i], big)
        Qu[i] = Qu[i - 1][back[i]] + diff[back[i], np.arange(8)]
    b = int(np.argmin(cost[-1]))
    idx = np.zeros(n, int)
    for i in range(n - 1, -1, -1):
        idx[i] = b
        b = back[i, b]
    q = Qu[np.arange(n), idx]
    feas = ok[np.arange(n), idx]
    if lo is not None and hi is not None:
        # shift the whole trajectory per joint by 2 pi k to sit inside the limits if possible
        ref = q[0] if q_start is None else np.asarray(q_start, float)[:6]
        for k in range(6):
            fits = [sh for sh in 2 * np.pi * np.arange(-2, 3)
                    if np.all(q[:, k] + sh >= lo[k]) and np.all(q[:, k] + sh <= hi[k])]
            if fits:
                q[:, k] += min(fits, key=lambda sh: abs(q[0, k] + sh - ref[k]))
        feas &= np.all((q >= np.asarray(lo)[:6]) & (q <= np.asarray(hi)[:6]), axis=1)
    return q, feas
