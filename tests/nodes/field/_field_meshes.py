"""Shared meshes for the field-kernel tests (pytest puts this folder on sys.path)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

MESH_DIR = Path(__file__).resolve().parents[4] / "shared" / "data" / "meshes"


def icosphere(level: int = 3, radius: float = 1.0):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    return np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)


def grid(nx: int = 12, ny: int = 9, perturb: float = 0.0, seed: int = 0):
    """Triangulated unit-ish rectangle in the xy plane (with boundary), optionally jittered."""
    x, y = np.meshgrid(np.linspace(0, 1.3, nx), np.linspace(0, 1.0, ny), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    if perturb:
        rng = np.random.default_rng(seed)
        h = 1.3 / (nx - 1)
        V = V + rng.uniform(-perturb * h, perturb * h, V.shape)
    return V, F


def load_shared(name: str):
    """(V, F) of a mesh in ../shared/data/meshes, or skip the test when it is absent."""
    path = MESH_DIR / name
    if not path.exists():
        pytest.skip(f"{path} not available")
    import trimesh

    m = trimesh.load(str(path), force="mesh", process=False)
    V = np.asarray(m.vertices, float)
    F = np.asarray(m.faces, np.int64)
    # drop unreferenced vertices (OBJ quirks) so that every operator is well posed
    used = np.unique(F)
    remap = np.full(V.shape[0], -1)
    remap[used] = np.arange(used.size)
    return V[used], remap[F]
