"""Distance queries: open3d scene (signed, gradient) and the trilinear grid."""

import numpy as np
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
