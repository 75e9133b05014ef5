"""Loop-tool orientation frames along toolpaths (RobotSculptor, thesis section 5.5).

Per sample (convention of :class:`fabflow.nodes.sculpt.types.ToolPoses`, columns
[inclining, facing, aligning]):

* inclining ``n``: the outward surface normal, interpolated from the vertex normals with the
  sample's barycentric coordinates;
* facing ``f``: the path tangent (central differences) projected into the tangent plane;
* aligning ``a = n × f``.

Curvature re-alignment: the shape operators ``κ1 d1 d1ᵀ + κ2 d2 d2ᵀ`` of the surface vertices
within a ball of radius ``r_near`` around each sample are averaged (signed, so scan noise of
alternating sign cancels while the shape at the tool's scale remains) and projected into the
sample's tangent plane; its strongest principal curvature gives ``k̄`` and the direction ``d``.
Where ``k̄`` exceeds ``threshold`` the facing turns towards ``±n × d`` (the cut runs along the
direction of least bending, so the loop's width spans the strongly bent direction and a crest
or a groove is followed instead of being cut across), with the weight
``w = clip((k̄ − threshold) / threshold, 0, 1)`` (full re-alignment at twice the threshold).
Samples with ``k̄ ≤ threshold`` keep their frames exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from fabflow.nodes.geometry import operators as op

__all__ = ["FrameSet", "path_frames", "smoothed_curvature", "realign", "BLADES", "blade_contact",
           "blade_poses", "handle_axis_clearance", "choose_blade"]


def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.where(n > 0, n, 1.0)


@dataclasses.dataclass
class FrameSet:
    positions: np.ndarray  # (s, 3)
    frames: np.ndarray  # (s, 3, 3) columns [n, f, a]
    path_index: np.ndarray  # (s,) index of the input line
    weight: np.ndarray  # (s,) curvature re-alignment weight in [0, 1]
    kbar: np.ndarray  # (s,) smoothed curvature magnitude, 1/m


def tangents(P: np.ndarray, closed: bool) -> np.ndarray:
    if len(P) < 2:
        return np.zeros_like(P)
    if closed:
        return np.roll(P, -1, axis=0) - np.roll(P, 1, axis=0)
    return np.gradient(P, axis=0)


def smoothed_curvature(Vs, curv, points, r_near: float, normals=None):
    """(k̄ (s,), d (s, 3)) at the points: the shape operators of the vertices within
    ``r_near`` averaged (see the module docstring), its strongest principal curvature
    magnitude and direction in the tangent plane of ``normals`` (s, 3) (default: the plane the
    averaged operator spans)."""
    k1, k2, d1, d2 = (np.asarray(a, float) for a in curv)
    S_v = k1[:, None, None] * d1[:, :, None] * d1[:, None, :] + \
        k2[:, None, None] * d2[:, :, None] * d2[:, None, :]
    tree = cKDTree(Vs)
    balls = tree.query_ball_point(points, r=r_near)
    nearest = tree.query(points)[1]
    s = len(points)
    S = np.zeros((s, 3, 3))
    for i, b in enumerate(balls):
        if not b:
            b = [int(nearest[i])]
        S[i] = S_v[b].mean(axis=0)
    if normals is not None:
        n = np.asarray(normals, float)
        P = np.eye(3)[None] - n[:, :, None] * n[:, None, :]
        S = P @ S @ P
    w, U = np.linalg.eigh(S)  # ascending; the normal direction has eigenvalue ~0
    # strongest magnitude: the most negative or the most positive eigenvalue
    pick = np.where(np.abs(w[:, 0]) > np.abs(w[:, 2]), 0, 2)
    kbar = np.abs(w[np.arange(s), pick])
    dom = U[np.arange(s), :, pick]
    return kbar, dom


def realign(frames: np.ndarray, kbar: np.ndarray, dom: np.ndarray, threshold: float):
    """Frames re-aligned near high curvature and the weights (see the module docstring)."""
    n, f = frames[:, :, 0], frames[:, :, 1]
    w = np.clip((kbar - threshold) / max(threshold, 1e-300), 0.0, 1.0)
    out = frames.copy()
    idx = np.flatnonzero(w > 0)
    if idx.size == 0:
        return out, w
    ni, fi = n[idx], f[idx]
    d = dom[idx] - np.einsum("ij,ij->i", dom[idx], ni)[:, None] * ni
    ok = np.linalg.norm(d, axis=1) > 1e-9
    fc = _unit(np.cross(ni, _unit(d)))
    sgn = np.sign(np.einsum("ij,ij->i", fc, fi))
    sgn[sgn == 0] = 1.0
    fc *= sgn[:, None]
    fn = _unit((1 - w[idx])[:, None] * fi + w[idx][:, None] * fc)
    # exactly opposite (cannot happen after the sign choice) or undefined d: keep f
    bad = ~ok | (np.linalg.norm(fn, axis=1) < 0.5)
    fn[bad] = fi[bad]
    w[idx[bad]] = 0.0
    fn = _unit(fn - np.einsum("ij,ij->i", fn, ni)[:, None] * ni)
    out[idx, :, 1] = fn
    out[idx, :, 2] = np.cross(ni, fn)
    return out, w


def path_frames(Vs, Fs, lines, faces, bary, closed=None, *, vertex_normals=None,
                curvature=None, r_near: float = 0.01, threshold: float = 100.0) -> FrameSet:
    """Tool frames along polylines on the mesh (Vs, Fs).

    lines/faces/bary: per path (k, 3) points, (k,) faces, (k, 3) barycentric coordinates.
    vertex_normals: (n, 3) outward unit normals per vertex (default: angle-weighted).
    curvature: (k1, k2, d1, d2, X) per vertex of a mesh with vertices X (the patch, or the
        whole target), or None for no re-alignment.
    """
    Vs, Fs = op.as_arrays(Vs, Fs)
    N = op.vertex_normals(Vs, Fs) if vertex_normals is None else np.asarray(vertex_normals,
                                                                            float)
    closed = closed or [False] * len(lines)
    P_all, Fr_all, idx_all = [], [], []
    for k, (P, fc, b) in enumerate(zip(lines, faces, bary, strict=True)):
        P = np.asarray(P, float)
        if len(P) == 0:
            continue
        fc = np.asarray(fc, np.int64)
        b = np.asarray(b, float)
        n = _unit(np.einsum("ij,ijk->ik", b, N[Fs[fc]]))
        bad = np.linalg.norm(n, axis=1) < 0.5
        if bad.any():  # opposite corner normals: use the face normal
            n[bad] = op.face_normals(Vs, Fs)[fc[bad]]
        t = tangents(P, bool(closed[k]))
        f = t - np.einsum("ij,ij->i", t, n)[:, None] * n
        nf = np.linalg.norm(f, axis=1)
        good = nf > 1e-12
        if not good.any():
            raise ValueError(f"path {k}: no tangent direction (all points coincide)")
        f = np.where(good[:, None], f / np.where(nf > 0, nf, 1.0)[:, None], 0.0)
        # fill undefined tangents from the nearest defined neighbour along the path
        if not good.all():
            gi = np.flatnonzero(good)
            near = gi[np.clip(np.searchsorted(gi, np.arange(len(P))), 0, len(gi) - 1)]
            f[~good] = f[near[~good]]
            f = _unit(f - np.einsum("ij,ij->i", f, n)[:, None] * n)
        a = np.cross(n, f)
        P_all.append(P)
        Fr_all.append(np.stack([n, f, a], axis=2))
        idx_all.append(np.full(len(P), k))
    if not P_all:
        z = np.zeros(0)
        return FrameSet(np.zeros((0, 3)), np.zeros((0, 3, 3)), z.astype(int), z, z)
    P = np.vstack(P_all)
    Fr = np.concatenate(Fr_all)
    idx = np.concatenate(idx_all)
    if curvature is None:
        z = np.zeros(len(P))
        return FrameSet(P, Fr, idx, z, z)
    kbar, dom = smoothed_curvature(curvature[4], curvature[:4], P, r_near,
                                   normals=Fr[:, :, 0])
    Fr2, w = realign(Fr, kbar, dom, threshold)
    return FrameSet(P, Fr2, idx, w, kbar)


# ---------------------------------------------------------------------------------------------
# blade choice: which part of the loop cuts (thesis section 5.5, Figure 5.21)
#
# The bottom blade cuts with the deepest point of the profile, the handle along the surface
# normal (the frames above, unchanged). The side blade turns the tool about the facing axis by
# the blade angle beta: in the tool frame the surface normal becomes m = (cos beta, 0,
# sin beta), the loop touches the surface with its support point in the direction -m (the
# profile point lowest along m), and the handle leans by beta towards -/+aligning. A small
# angle of the same kind re-orients the bottom blade within its tolerance.
BLADES = ("bottom", "side", "auto")


def blade_contact(profile: np.ndarray, angle: float) -> np.ndarray:
    """The profile point (tool frame, (3,)) that touches the surface when the tool is turned
    by ``angle`` (rad) about its facing axis: the support point of the cutting profile in the
    direction -m, m = (cos angle, 0, sin angle)."""
    P = np.asarray(profile, float).reshape(-1, 3)
    m = np.array([np.cos(angle), 0.0, np.sin(angle)])
    h = P @ m
    lo = h.min()
    near = np.flatnonzero(h <= lo + 1e-9)
    return P[near].mean(axis=0)


def blade_poses(positions: np.ndarray, frames: np.ndarray, profile: np.ndarray,
                angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Tool-frame poses (tool origin (s, 3), tool axes (s, 3, 3)) that cut the surface poses
    (``positions`` on the surface, ``frames`` columns [n, f, a]) with the loop turned by
    ``angle`` about the facing axis: x_T = cos b n - sin b a, y_T = f, z_T = sin b n + cos b a
    (so n = cos b x_T + sin b z_T), and the contact point (:func:`blade_contact`) on the
    surface position. ``angle = 0`` returns the inputs (the bottom blade)."""
    P = np.asarray(positions, float).reshape(-1, 3)
    F = np.asarray(frames, float).reshape(-1, 3, 3)
    if angle == 0.0:
        return P.copy(), F.copy()
    c, s = np.cos(angle), np.sin(angle)
    n, f, a = F[:, :, 0], F[:, :, 1], F[:, :, 2]
    xT = c * n - s * a
    zT = s * n + c * a
    T = np.stack([xT, f, zT], axis=2)
    cp = blade_contact(profile, angle)
    return P - np.einsum("nab,b->na", T, cp), T


def handle_axis_clearance(positions: np.ndarray, frames: np.ndarray, profile: np.ndarray,
                          angle: float, surface_points: np.ndarray, *, reach: float = 0.30,
                          start: float = 0.02, step: float = 0.005,
                          floor_z: float | None = None) -> np.ndarray:
    """Per pose, the smallest distance (m) from the tool's axis (from ``start`` above the tool
    origin to ``reach``: loop legs, handle, flange and wrist) to the target's surface points
    (and to the plane z = floor_z when given: the turntable top), with the loop turned by
    ``angle``. A clear arm has a large value; a handle that dives into the model, near zero."""
    Pt, Ft = blade_poses(positions, frames, profile, angle)
    ts = np.arange(start, reach + 1e-12, step)
    X = Pt[:, None, :] + ts[None, :, None] * Ft[:, None, :, 0]
    tree = cKDTree(np.asarray(surface_points, float).reshape(-1, 3))
    d, _ = tree.query(X.reshape(-1, 3))
    d = d.reshape(len(Pt), len(ts))
    if floor_z is not None:
        d = np.minimum(d, X[..., 2] - floor_z)
    return d.min(axis=1)


def choose_blade(positions: np.ndarray, frames: np.ndarray, profile: np.ndarray,
                 side_angle: float, surface_points: np.ndarray, *, clearance: float = 0.01,
                 start: float = 0.045, floor_z: float | None = None) -> dict:
    """The blade of one patch (``blade: auto``): the bottom blade unless the side blade
    (turned by +side_angle or -side_angle) keeps the tool's axis clear of the model at clearly
    more poses. The axis is checked from ``start`` (the handle's first collision sphere, above
    the loop and its legs) on. Returns {"blade", "angle" (rad, signed), "clear_fraction":
    {candidate: share of poses whose axis stays ``clearance`` away}, "up": mean upward (+z)
    component of the handle axis per candidate}. Ties (within 5 % of the poses) keep the
    bottom blade; between the two side signs the one with the handle more upright wins a tie."""
    cands = {"bottom": 0.0, "side+": float(side_angle), "side-": -float(side_angle)}
    frac, up = {}, {}
    for k, ang in cands.items():
        d = handle_axis_clearance(positions, frames, profile, ang, surface_points,
                                  start=start, floor_z=floor_z)
        frac[k] = float((d >= clearance).mean()) if len(d) else 1.0
        _, Ft = blade_poses(positions, frames, profile, ang)
        up[k] = float(Ft[:, 2, 0].mean()) if len(Ft) else 0.0
    side = max(("side+", "side-"), key=lambda k: (round(frac[k], 2), up[k]))
    if frac[side] > frac["bottom"] + 0.05:
        return {"blade": "side", "angle": cands[side], "clear_fraction": frac, "up": up}
    return {"blade": "bottom", "angle": 0.0, "clear_fraction": frac, "up": up}
