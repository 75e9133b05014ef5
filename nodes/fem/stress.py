"""Stress recovery: membrane forces, moments, layer stresses, principal values and directions.

Layers: ``LAYERS = ("mid", "top", "bottom")``; ``top`` is the side the face normal (the winding's
right-hand normal) points to, at ``z = +t/2``. Stresses are constant per face (CST membrane;
DKT moments are evaluated at the centroid). Vertex values average the faces' global 3×3 tensors
with corner-angle weights and are then projected onto the vertex tangent plane.

Principal stresses are ordered ``σ1 ≥ σ2`` (signed, so σ1 is the most tensile). The direction of
σ1 in a frame ``(e1, e2)`` is at ``φ1 = ½ atan2(2σxy, σxx − σyy)``; the line-field encoding is
``q = (σxx − σyy) + 2iσxy = (σ1 − σ2) e^{2iφ1}``.
"""

from __future__ import annotations

import numpy as np

from fabflow.nodes.geometry.operators import corner_angles

from .element import (
    LOCAL_BENDING,
    LOCAL_MEMBRANE,
    LOCAL_OPT,
    bending_D,
    dkt_B,
    local_coordinates,
    membrane_B,
    membrane_D,
    membrane_opt,
)

__all__ = ["LAYERS", "face_forces", "layer_stresses", "local_to_global", "principal_2d",
           "von_mises", "vertex_average", "tangent_components",
           "smooth_max"]

LAYERS = ("mid", "top", "bottom")


def face_forces(V, F, R, U, E, nu, t, membrane: str = "cst") -> tuple[np.ndarray, np.ndarray]:
    """Membrane forces N (m, 3) [Nxx, Nyy, Nxy] (N/m) and moments M (m, 3) (N·m/m), face-local.

    ``U`` (n, 6) global displacements and rotations; membrane strains at the centroid of the
    chosen membrane element (CST: constant; OPT: basic + higher-order part at the centroid).
    """
    m = F.shape[0]
    t = np.broadcast_to(np.asarray(t, float), (m,))
    Ue = U[F]  # (m, 3, 6)
    ul = np.concatenate([np.einsum("mij,mkj->mki", R, Ue[:, :, :3]),
                         np.einsum("mij,mkj->mki", R, Ue[:, :, 3:])], axis=2).reshape(m, 18)
    xy = local_coordinates(V, F, R)
    if membrane == "opt":
        _, Bc = membrane_opt(xy, E, nu, t)
        eps = np.einsum("mij,mj->mi", Bc, ul[:, LOCAL_OPT])
    else:
        Bm, _, _ = membrane_B(xy)
        eps = np.einsum("mij,mj->mi", Bm, ul[:, LOCAL_MEMBRANE])
    N = np.einsum("mij,mj->mi", membrane_D(E, nu, t), eps)
    Bb = dkt_B(xy, 1.0 / 3.0, 1.0 / 3.0)
    kap = np.einsum("mij,mj->mi", Bb, ul[:, LOCAL_BENDING])
    M = np.einsum("mij,mj->mi", bending_D(E, nu, t), kap)
    return N, M


def layer_stresses(N: np.ndarray, M: np.ndarray, t) -> np.ndarray:
    """Face-local stresses (3 layers, m, 3) [σxx, σyy, σxy] for mid, top, bottom."""
    t = np.broadcast_to(np.asarray(t, float), (N.shape[0],))[:, None]
    mid = N / t
    b = 6.0 * M / t ** 2
    return np.stack([mid, mid + b, mid - b])


def local_to_global(S: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Voigt [σxx, σyy, σxy] in face frames (..., m, 3) to global 3×3 tensors (..., m, 3, 3)."""
    S2 = np.stack([np.stack([S[..., 0], S[..., 2]], -1),
                   np.stack([S[..., 2], S[..., 1]], -1)], -2)
    E2 = R[:, :2, :]  # rows e1, e2
    return np.einsum("mai,...mab,mbj->...mij", E2, S2, E2)


def principal_2d(sxx, syy, sxy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """σ1 ≥ σ2 and the angle φ1 of σ1 (radians, in (-π/2, π/2]) in the frame of the components."""
    c = 0.5 * (sxx + syy)
    r = np.hypot(0.5 * (sxx - syy), sxy)
    phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    return c + r, c - r, phi


def von_mises(s1, s2) -> np.ndarray:
    """Plane-stress von Mises stress from the principal stresses."""
    return np.sqrt(np.maximum(s1 * s1 - s1 * s2 + s2 * s2, 0.0))


def vertex_average(V, F, face_values: np.ndarray, axis: int = 0) -> np.ndarray:
    """Corner-angle weighted average to vertices of per-face values; ``axis`` is the face axis."""
    w = corner_angles(V, F)  # (m, 3)
    n = V.shape[0]
    fv = np.moveaxis(np.asarray(face_values), axis, 0)
    shape = (-1,) + (1,) * (fv.ndim - 1)
    out = np.zeros((n,) + fv.shape[1:])
    wsum = np.zeros(n)
    for k in range(3):
        np.add.at(out, F[:, k], w[:, k].reshape(shape) * fv)
        np.add.at(wsum, F[:, k], w[:, k])
    out /= np.maximum(wsum, 1e-300).reshape(shape)
    return np.moveaxis(out, 0, axis)


def tangent_components(S: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """In-plane components [σxx, σyy, σxy] (..., n, 3) of global tensors (..., n, 3, 3)."""
    e1, e2 = frames[:, 0], frames[:, 1]
    sxx = np.einsum("ni,...nij,nj->...n", e1, S, e1)
    syy = np.einsum("ni,...nij,nj->...n", e2, S, e2)
    sxy = np.einsum("ni,...nij,nj->...n", e1, S, e2)
    return np.stack([sxx, syy, sxy], -1)


def smooth_max(values: np.ndarray, p: float = 8.0, axis: int = 0) -> np.ndarray:
    """p-norm ``(Σ_c |v_c|^p)^(1/p)`` over ``axis`` (load cases): a smooth upper bound of the
    maximum, ``max ≤ result ≤ C^(1/p)·max`` for C cases. Scaled to avoid overflow."""
    v = np.abs(values)
    s = v.max(axis=axis, keepdims=True)
    s = np.where(s > 0, s, 1.0)
    return (np.squeeze(s, axis) * (((v / s) ** p).sum(axis=axis)) ** (1.0 / p))
