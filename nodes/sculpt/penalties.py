"""Residual building blocks of the planner's energy E = sum r^2.

Every term is a :class:`Block`: residuals ``r`` (m,) and, per dependency, the trajectory sample
each residual depends on and its (m, 6) Jacobian row block with respect to that sample's six
arm joints. :func:`assemble` turns blocks into a sparse Jacobian (residuals x 6 N) whose
normal matrix is banded in time.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp

__all__ = ["Block", "assemble", "one_sided", "smooth_step", "energy"]


@dataclasses.dataclass
class Block:
    name: str
    r: np.ndarray
    deps: list  # [(samples (m,), J (m, 6))]


def one_sided(d: np.ndarray, lam: float, w: float):
    """Residual sqrt(w) * min(d - lam, 0) (energy w (d - lam)^2 for d < lam) and dr/dd."""
    s = np.sqrt(w)
    act = d < lam
    return s * np.where(act, d - lam, 0.0), s * act.astype(float)


def smooth_step(d: np.ndarray, tau: float, w: float):
    """Residual r with r^2 = w * x^2 (2 - x^2) for x = d / tau < 1 and w beyond (quadratic
    near zero, constant past the transition width tau, C1); returns (r, dr/dd) for d >= 0."""
    x = np.asarray(d, float) / tau
    inside = x < 1
    xi = np.where(inside, x, 0.0)
    root = np.sqrt(np.maximum(2 - xi * xi, 1e-12))
    s = np.sqrt(w)
    r = np.where(inside, s * xi * root, s)
    dr = np.where(inside, s * (2 - 2 * xi * xi) / root / tau, 0.0)
    return r, dr


def assemble(blocks: list[Block], var_of_sample: np.ndarray, nvar: int):
    """Stack blocks into (r (M,), J csr (M, 6 * nvar)); fixed samples (var -1) are dropped."""
    rs, rows, cols, vals = [], [], [], []
    off = 0
    for b in blocks:
        m = len(b.r)
        if m == 0:
            continue
        rs.append(b.r)
        ridx = off + np.arange(m)
        for samp, J in b.deps:
            v = var_of_sample[samp]
            keep = v >= 0
            if not keep.any():
                continue
            rr = np.repeat(ridx[keep], 6)
            cc = (6 * v[keep][:, None] + np.arange(6)[None, :]).reshape(-1)
            rows.append(rr)
            cols.append(cc)
            vals.append(J[keep].reshape(-1))
        off += m
    r = np.concatenate(rs) if rs else np.zeros(0)
    if rows:
        J = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(off, 6 * nvar))
    else:
        J = sp.csr_matrix((off, 6 * nvar))
    return r, J


def energy(blocks: list[Block]) -> dict:
    return {b.name: float(b.r @ b.r) for b in blocks}
