"""Principal curvatures on surfaces with closed-form curvature, and against libigl."""

from __future__ import annotations

import numpy as np
import pytest

from fabflow.nodes.field.curvature import (
    angle_defect_gaussian,
    mean_curvature_normal,
    principal_curvatures,
)
from tests.nodes.field._field_meshes import icosphere, open_cylinder, torus


@pytest.mark.parametrize("radius", [0.5, 2.0])
def test_sphere(radius):
    V, F = icosphere(5, radius)
    c = principal_curvatures(V, F)
    # Max's normals are exact for vertices on a sphere, so Δn = e/r on every edge and the
    # per-face tensors are exactly I/r: only round-off remains (observed 5e-12)
    for k in (c.k1, c.k2, c.mean):
        assert np.abs(k * radius - 1).max() < 1e-9
    assert np.abs(c.gauss * radius**2 - 1).max() < 1e-9
    assert (c.k1 >= c.k2).all()
    # Gauss–Bonnet exactness of the angle-defect alternative: ∫K = 4π
    K = angle_defect_gaussian(V, F)
    from fabflow.nodes.geometry.operators import mass_matrix

    assert np.isclose(K @ mass_matrix(V, F).diagonal(), 4 * np.pi, rtol=1e-10)
    Hn = mean_curvature_normal(V, F)
    assert np.abs(np.linalg.norm(Hn, axis=1) * radius - 1).max() < 0.02


def test_cylinder_values_and_directions():
    r = 0.5
    V, F = open_cylinder(r=r)
    c = principal_curvatures(V, F)
    inner = np.abs(V[:, 2]) < 1.3  # away from the boundary rings
    # normals of a regular cylinder grid are exactly radial: exact up to round-off
    assert np.abs(c.k1[inner] - 1 / r).max() < 1e-8
    assert np.abs(c.k2[inner]).max() < 1e-8
    assert np.abs(np.abs(c.d2[inner][:, 2]) - 1).max() < 1e-8  # min direction: the axis
    assert np.abs(c.d1[inner][:, 2]).max() < 1e-8
    for d in (c.d1, c.d2):
        assert np.allclose(np.linalg.norm(d, axis=1), 1)
    assert np.abs(np.einsum("ij,ij->i", c.d1, c.d2)).max() < 1e-12


def test_torus_closed_form_and_igl():
    R, r = 1.0, 0.35
    V, F, theta = torus(120, 60, R, r)
    c = principal_curvatures(V, F)
    ka = 1 / r * np.ones_like(theta)  # around the tube
    kb = np.cos(theta) / (R + r * np.cos(theta))  # along the ring
    k1, k2 = np.maximum(ka, kb), np.minimum(ka, kb)
    # discretization error; observed 7e-4/r (k1) and 1.4e-3/r (k2) at 120 x 60 segments
    assert np.abs(c.k1 - k1).max() < 0.005 / r
    assert np.abs(c.k2 - k2).max() < 0.005 / r
    # the k1 direction follows the small circle (perpendicular to the ring direction)
    ring = np.stack([-V[:, 1], V[:, 0], 0 * V[:, 0]], 1)
    ring /= np.linalg.norm(ring, axis=1)[:, None]
    assert np.abs(np.einsum("ij,ij->i", c.d1, ring)).max() < 1e-2
    igl = pytest.importorskip("igl")
    _, _, pv1, pv2, _ = igl.principal_curvature(V, F)
    e_ours = np.abs(c.k1 - k1).mean() + np.abs(c.k2 - k2).mean()
    e_igl = np.abs(np.maximum(pv1, pv2) - k1).mean() + np.abs(np.minimum(pv1, pv2) - k2).mean()
    assert e_ours <= 1.5 * e_igl + 1e-3, (e_ours, e_igl)
