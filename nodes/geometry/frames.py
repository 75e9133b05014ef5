"""Vertex frames and direction vectors on triangle meshes (the geometry core, no engine).
"""

from __future__ import annotations

import numpy as np

__all__ = ["field_vectors"]


def field_vectors(z: np.ndarray, n: int, e1: np.ndarray, e2: np.ndarray,
                  all_directions: bool = False) -> np.ndarray:
    """3D unit vectors of an n-direction field ``z = Xⁿ``: (nv, 3) representative
    ``X = e^{i arg(z)/n}``, or (nv, n, 3) all n directions ``X e^{2πik/n}``."""
    z = np.asarray(z, dtype=np.complex128)
    phi = np.angle(z) / n
    valid = (np.abs(z) > 0)[:, None]
    if not all_directions:
        x = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
        return np.where(valid, x, 0.0)
    k = np.arange(n) * (2 * np.pi / n)
    ph = phi[:, None] + k[None, :]
    x = np.cos(ph)[:, :, None] * e1[:, None, :] + np.sin(ph)[:, :, None] * e2[:, None, :]
    return np.where(valid[:, :, None], x, 0.0)
