"""Small synthetic surfaces and stress fields for the FrameForm I tests (fast: no shell FEM).

plate(): a flat rectangle in z = 0 (x along the width, y up the height, so "lowest" is z for
nothing: the tests that need a lowest boundary use wall-like plates standing in x-z).
"""

from __future__ import annotations

import functools

import numpy as np

from fabflow.nodes.frame.stripes import frame_stripes
from fabflow.nodes.mesh.primitives import grid_faces
from fabflow.nodes.types import Mesh


def wall_plate(width=0.4, height=0.3, h=0.006, name="plate") -> Mesh:
    """A flat plate standing in the x-z plane (z up), lower edge on z = 0."""
    nu, nv = int(round(width / h)), int(round(height / h))
    x, z = np.meshgrid(np.linspace(0, width, nu + 1), np.linspace(0, height, nv + 1),
                       indexing="ij")
    V = np.column_stack([x.ravel(), np.zeros(x.size), z.ravel()])
    return Mesh(V, grid_faces(nu, nv), name=name)


def trapezoid(bottom=0.12, top=0.5, height=0.45, h=0.008, name="fan") -> Mesh:
    """A flat trapezoid in x-z: narrow at the bottom, wide at the top (a fan)."""
    nu, nv = int(round(top / h)), int(round(height / h))
    s, t = np.meshgrid(np.linspace(-0.5, 0.5, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    w = bottom + (top - bottom) * t
    V = np.column_stack([(s * w).ravel(), np.zeros(s.size), (t * height).ravel()])
    return Mesh(V, grid_faces(nu, nv), name=name)


def band(radius=0.15, height=0.25, h=0.008, name="band") -> Mesh:
    """An open cylinder (a band, two boundary loops) about z."""
    n = int(round(2 * np.pi * radius / h))
    nv = int(round(height / h))
    th, z = np.meshgrid(np.arange(n) * 2 * np.pi / n, np.linspace(0, height, nv + 1),
                        indexing="ij")
    V = np.column_stack([radius * np.cos(th).ravel(), radius * np.sin(th).ravel(), z.ravel()])
    return Mesh(V, grid_faces(n, nv, periodic_u=True), name=name)


def uniaxial(mesh: Mesh, direction, magnitude) -> np.ndarray:
    """World stress tensors σ (n, 3, 3) = s(x) d dᵀ (s per vertex or scalar)."""
    n = mesh.n_vertices
    d = np.broadcast_to(np.asarray(direction, float), (n, 3))
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    s = np.broadcast_to(np.asarray(magnitude, float), (n,))
    return s[:, None, None] * d[:, :, None] * d[:, None, :]


def hoop_tensors(mesh: Mesh, s_hoop=1e6, s_axial=-3e5) -> np.ndarray:
    V = mesh.vertices
    t = np.column_stack([-V[:, 1], V[:, 0], 0 * V[:, 0]])
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    ez = np.tile([0.0, 0.0, 1.0], (len(V), 1))
    return (s_hoop * t[:, :, None] * t[:, None, :] + s_axial * ez[:, :, None] * ez[:, None, :])


@functools.cache
def plate_stripes(width=0.4, height=0.3, grad=True):
    """Stripes on a wall plate: σ1 horizontal (continuous bars horizontal), its magnitude rising
    with x when ``grad`` is True or "x", with height when "z", uniform when False."""
    m = wall_plate(width, height)
    x, z = m.vertices[:, 0], m.vertices[:, 2]
    if grad is True or grad == "x":
        s = 1e4 + 1e6 * (x / width) ** 2
    elif grad == "z":
        s = 1e5 + 9e5 * (z / height)
    else:
        s = np.full(m.n_vertices, 5e5)
    T = uniaxial(m, [1.0, 0.0, 0.0], s)
    return frame_stripes(m, T, principal="first", alignment=0.5)


@functools.cache
def fan_stripes():
    """Continuous bars running up a fan (along z), fanning out towards the top."""
    m = trapezoid()
    T = uniaxial(m, [0.0, 0.0, 1.0], -5e5)
    # σ along the fan's rays: direction from the apex below
    V = m.vertices
    apex = np.array([0.0, 0.0, -0.45 * 0.12 / (0.5 - 0.12)])
    d = V - apex
    T = uniaxial(m, d, -5e5)
    return frame_stripes(m, T, principal="second", alignment=0.5)


@functools.cache
def band_stripes():
    m = band()
    return frame_stripes(m, hoop_tensors(m), principal="first", alignment=0.5)
