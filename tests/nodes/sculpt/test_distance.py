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


def test_prism_distance_is_the_meshs_exact_distance():
    """The cell's table (a box) and drum (a 48-gon cylinder) and a tilted 7-gon prism get the
    closed-form prism distance: exact against the box's analytic SDF, within open3d's float32
    accuracy of its mesh distance elsewhere (points near the surface included), the same
    inside/outside, and x - d g on the surface (g: the direction from the closest point); a
    non-prism (a sphere) keeps the open3d distance."""
    from fabflow.nodes.sculpt.distance import PrismDistance, exact_mesh_distance, obstacle_meshes
    from fabflow.nodes.sculpt.robot import make_robot
    from fabflow.nodes.sculpt.tool import make_loop_tool

    table, drum = obstacle_meshes(make_robot(make_loop_tool()))
    tilted = trimesh.creation.cylinder(radius=0.1, height=0.05, sections=7)
    tilted.apply_transform(trimesh.transformations.rotation_matrix(0.7, [1, 2, 3]))
    rng = np.random.default_rng(3)
    for m in (table, drum, tilted):
        pd = exact_mesh_distance(m.vertices, m.faces)
        assert isinstance(pd, PrismDistance)
        x = m.bounds[0] - 0.1 + rng.uniform(0, 1, (20000, 3)) * (np.ptp(m.bounds, 0) + 0.2)
        x = np.vstack([x, m.sample(3000, seed=4) + rng.normal(0, 1e-3, (3000, 3))])
        d, g = pd.query(x)
        ref, _ = MeshDistance(m.vertices, m.faces, signed=True).query(x)
        # open3d works in float32: about 1e-7 relative to the coordinates (up to 1.3 m here)
        np.testing.assert_allclose(d, ref, atol=5e-5)
        np.testing.assert_array_equal(pd.inside(x), d < 0)
        np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-9)
        on = x - d[:, None] * g
        assert np.abs(pd.query(on)[0]).max() < 1e-9
        if m is table:
            c, h = m.bounds.mean(0), 0.5 * np.ptp(m.bounds, 0)
            q = np.abs(x - c) - h
            sdf = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)
            np.testing.assert_allclose(d, sdf, atol=1e-12)
    s = trimesh.creation.icosphere(2, radius=0.1)
    assert not isinstance(exact_mesh_distance(s.vertices, s.faces), PrismDistance)
