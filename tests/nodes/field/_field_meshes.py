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
        V = V.copy()
        V[:, :2] += rng.uniform(-perturb * h, perturb * h, (V.shape[0], 2))  # stays planar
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


def annulus(nr: int, nt: int, a: float = 0.5, b: float = 1.0):
    """Flat annulus a <= r <= b, nr rings by nt segments, alternating diagonals."""
    r = np.linspace(a, b, nr)
    t = np.linspace(0, 2 * np.pi, nt, endpoint=False)
    R, T = np.meshgrid(r, t, indexing="ij")
    # shift every other ring by half a segment: near-equilateral triangles
    T = T + (np.arange(nr)[:, None] % 2) * (np.pi / nt)
    V = np.stack([(R * np.cos(T)).ravel(), (R * np.sin(T)).ravel(), np.zeros(R.size)], axis=1)
    idx = np.arange(nr * nt).reshape(nr, nt)
    nxt = np.roll(idx, -1, axis=1)
    faces = []
    for i in range(nr - 1):
        a0, a1, b0, b1 = idx[i], nxt[i], idx[i + 1], nxt[i + 1]
        if i % 2 == 0:
            faces += [np.stack([a0, a1, b0], 1), np.stack([a1, b1, b0], 1)]
        else:
            faces += [np.stack([a0, b1, b0], 1), np.stack([a0, a1, b1], 1)]
    return V, np.concatenate(faces)


def torus(n_big: int = 80, n_small: int = 40, R: float = 1.0, r: float = 0.35):
    """Torus grid; returns (V, F, theta) with theta the small-circle angle of each vertex."""
    u = np.linspace(0, 2 * np.pi, n_big, endpoint=False)
    v = np.linspace(0, 2 * np.pi, n_small, endpoint=False)
    U, W = np.meshgrid(u, v, indexing="ij")
    V = np.stack([(R + r * np.cos(W)) * np.cos(U), (R + r * np.cos(W)) * np.sin(U),
                  r * np.sin(W)], axis=-1).reshape(-1, 3)
    idx = np.arange(n_big * n_small).reshape(n_big, n_small)
    a, b = idx, np.roll(idx, -1, 0)
    c, d = np.roll(b, -1, 1), np.roll(a, -1, 1)
    F = np.concatenate([np.stack([a.ravel(), b.ravel(), c.ravel()], 1),
                        np.stack([a.ravel(), c.ravel(), d.ravel()], 1)])
    return V, F, W.ravel()


def open_cylinder(n_t: int = 64, n_z: int = 40, r: float = 0.5, length: float = 3.0):
    """Open cylinder around the z axis, outward-oriented faces."""
    th = np.linspace(0, 2 * np.pi, n_t, endpoint=False)
    z = np.linspace(-length / 2, length / 2, n_z)
    T, Z = np.meshgrid(th, z, indexing="ij")
    V = np.stack([r * np.cos(T).ravel(), r * np.sin(T).ravel(), Z.ravel()], 1)
    idx = np.arange(n_t * n_z).reshape(n_t, n_z)
    a, b = idx[:, :-1], np.roll(idx, -1, 0)[:, :-1]
    c, d = np.roll(idx, -1, 0)[:, 1:], idx[:, 1:]
    F = np.concatenate([np.stack([a.ravel(), b.ravel(), c.ravel()], 1),
                        np.stack([a.ravel(), c.ravel(), d.ravel()], 1)])
    return V, F


def flat_grid(nx=14, ny=11, W=1.3, H=1.0, jitter=0.25, seed=4):
    """Rectangle [0, W] x [0, H], interior vertices jittered in the plane (boundary straight)."""
    x, y = np.meshgrid(np.linspace(0, W, nx), np.linspace(0, H, ny), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    if jitter:
        rng = np.random.default_rng(seed)
        inner = np.zeros((nx, ny), bool)
        inner[1:-1, 1:-1] = True
        h = min(W / (nx - 1), H / (ny - 1))
        V[inner.ravel(), :2] += rng.uniform(-jitter * h, jitter * h, (inner.sum(), 2))
    return V, F
