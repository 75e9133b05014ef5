"""Distance queries: open3d scene (signed, gradient) and the trilinear grid."""

import numpy as np
import pytest
import trimesh
from scipy.ndimage import map_coordinates

from fabflow.nodes.sculpt.distance import DistanceGrid, MeshDistance, mesh_grid


def test_mesh_distance_signed_and_gradient():
    s = trimesh.creation.icosphere(5, radius=0.1)
    md = MeshDistance(s.vertices, s.faces)
    assert md.signed
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 3))
    x *= (rng.uniform(0.02, 0.3, 200) / np.linalg.norm(x, axis=1))[:, None]
    d, g = md.query(x)
    r = np.linalg.norm(x, axis=1)
    np.testing.assert_allclose(d, r - 0.1, atol=2e-4)
    # facet normals of the level-5 icosphere deviate from radial by up to ~0.01
    np.testing.assert_allclose(g, x / r[:, None], atol=2e-2)
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-6)
    # the bounding-box cutoff gives a lower bound far away and exact values near
    dc, _ = md.query(x, cutoff=0.05)
    assert np.all(dc <= d + 1e-9)
    near = r < 0.14
    np.testing.assert_allclose(dc[near], d[near])
    assert md.inside(np.array([[0, 0, 0.0], [0.2, 0, 0]])).tolist() == [True, False]


def test_grid_matches_map_coordinates_and_its_gradient():
    rng = np.random.default_rng(1)
    V = rng.normal(size=(12, 10, 8))
    g = DistanceGrid(V, np.array([0.1, -0.2, 0.0]), 0.01)
    x = g.origin + 0.01 * rng.uniform(0.2, [10.5, 8.5, 6.5], (300, 3))
    d, grad = g.query(x)
    ref = map_coordinates(V, ((x - g.origin) / 0.01).T, order=1)
    np.testing.assert_allclose(d, ref, atol=1e-12)
    h = 1e-7
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fd = (g.query(x + e)[0] - g.query(x - e)[0]) / (2 * h)
        np.testing.assert_allclose(grad[:, k], fd, rtol=1e-4, atol=1e-4)


def test_mesh_grid_close_to_exact():
    b = trimesh.creation.box(extents=[0.1, 0.1, 0.05])
    md = MeshDistance(b.vertices, b.faces)
    grid = mesh_grid(md, 0.05, 0.004)
    x = np.random.default_rng(2).uniform([-0.09, -0.09, -0.06], [0.09, 0.09, 0.06], (500, 3))
    d_exact, _ = md.query(x)
    d_grid, _ = grid.query(x)
    assert np.abs(d_exact - d_grid).max() < 0.004


def test_obstacle_grid_exact_near_the_limit():
    """The 20 mm obstacle grid alone is millimetres off near the drum's rim (the distance to
    an edge is far from trilinear); with its exact band every point the grid puts within
    error_bound + the largest sphere + EXACT_MARGIN gets the exact mesh distance (the export
    verification's), with and without gradients."""
    from fabflow.nodes.sculpt.distance import (
        EXACT_MARGIN,
        exact_for_margin,
        obstacle_grid,
        obstacle_meshes,
    )
    from fabflow.nodes.sculpt.robot import make_robot
    from fabflow.nodes.sculpt.tool import make_loop_tool

    rb = make_robot(make_loop_tool())
    g = obstacle_grid(rb)
    assert g.error_bound == pytest.approx(0.5 * np.sqrt(3) * 0.02)
    assert g.exact_below == pytest.approx(g.error_bound + rb.spheres_r.max() + EXACT_MARGIN)
    raw = DistanceGrid(g.values, g.origin, g.h)
    rng = np.random.default_rng(0)
    c, R = rb.turntable_center, rb.turntable_radius
    a = rng.uniform(0, 2 * np.pi, 1500)
    r = R + rng.uniform(-0.03, 0.03, 1500)
    P = np.stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a),
                  c[2] + rng.uniform(-0.02, 0.04, 1500)], 1)
    ex = np.min([MeshDistance(m.vertices, m.faces, signed=True).query(P)[0]
                 for m in obstacle_meshes(rb)], axis=0)
    near = ex < 0.03
    assert np.abs(raw.query(P)[0] - ex)[near].max() > 0.003  # the grid alone: > 3 mm off
    d, gr = g.query(P)
    np.testing.assert_allclose(d[near], ex[near], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(gr[near], axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(g.query(P, grad=False)[0], d)
    # a wider margin widens the band, a narrower one keeps the grid as it is
    assert exact_for_margin(g, rb, 0.01) is g
    assert exact_for_margin(g, rb, 0.04).exact_below > g.exact_below
