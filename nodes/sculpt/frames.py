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

__all__ = ["FrameSet", "path_frames", "smoothed_curvature", "realign"]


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
