"""Heat-method geodesics against great-circle distances and against potpourri3d."""

from __future__ import annotations

import numpy as np
import pytest

from fabflow.nodes.field.geodesic import HeatGeodesic, heat_geodesic
from tests.nodes.field._field_meshes import grid, icosphere


@pytest.fixture(scope="module")
def sphere10k():
    V, F = icosphere(5)  # 10242 vertices
    return V / np.linalg.norm(V, axis=1)[:, None], F


def _great_circle(V, i):
    return np.arccos(np.clip(V @ V[i], -1.0, 1.0))


def test_sphere_against_great_circles_and_potpourri3d(sphere10k):
    V, F = sphere10k
    H = HeatGeodesic(V, F)
    src = [0, 1234, 7777]
    D = H.distances([[s] for s in src])
    errs = [np.abs(D[:, j] - _great_circle(V, s)).max() for j, s in enumerate(src)]
    # libigl's and potpourri3d's heat geodesics have a max error of about 0.019 on this mesh
    assert max(errs) < 0.025, errs
    pp3d = pytest.importorskip("potpourri3d")
    robust = pp3d.MeshHeatMethodDistanceSolver(V, F)  # default: intrinsic Delaunay
    plain = pp3d.MeshHeatMethodDistanceSolver(V, F, use_robust=False)  # our algorithm
    for j, s in enumerate(src):
        dp = robust.compute_distance(s)
        ep = np.abs(dp - _great_circle(V, s)).max()
        assert errs[j] <= 1.1 * ep + 1e-3, (errs[j], ep)  # no worse than the peer
        # same algorithm, same t and mass: agreement up to solver round-off and the exact
        # shift convention (observed 2e-4 on a torus; 1e-3 leaves margin)
        assert np.abs(D[:, j] - plain.compute_distance(s)).max() < 1e-3


def test_nearest_labels_and_each(sphere10k):
    V, F = sphere10k
    H = HeatGeodesic(V, F)
    sets = [[0], [5000, 5001], [9000]]
    each, dist, lab = H.nearest(sets)
    assert np.allclose(each[:, 0], H.distance([0]), atol=1e-12)  # batched == single queries
    assert np.allclose(dist, each.min(axis=1))
    exact = np.stack([np.min([_great_circle(V, i) for i in s], axis=0) for s in sets], 1)
    true_lab = exact.argmin(axis=1)
    srt = np.sort(exact, axis=1)
    clear = srt[:, 1] - srt[:, 0] > 0.05  # away from the bisectors
    assert (lab[clear] == true_lab[clear]).all()
    for s in (0, 5000, 5001, 9000):
        assert dist[s] < 1e-12 + 0.0 or dist[s] < 0.02


def test_flat_square_with_boundary():
    V, F = grid(41, 32, perturb=0.2)
    exact = np.linalg.norm(V - V[0], axis=1)
    errs = {}
    for bc in ("average", "neumann", "dirichlet"):
        d = heat_geodesic(V, F, [0], boundary=bc)
        assert np.isfinite(d).all() and abs(d[0]) < 1e-12
        errs[bc] = np.abs(d - exact).max() / exact.max()
    # the average is what Crane et al. recommend; it is far better than pure Dirichlet here
    assert errs["average"] < 0.03, errs
    assert errs["average"] < errs["dirichlet"], errs
    pp3d = pytest.importorskip("potpourri3d")
    dp = pp3d.MeshHeatMethodDistanceSolver(V, F).compute_distance(0)
    ep = np.abs(dp - exact).max() / exact.max()
    assert errs["average"] <= 1.5 * ep + 5e-3, (errs, ep)


def test_larger_t_smooths_and_rejects_bad_sources(sphere10k):
    V, F = sphere10k
    d1 = HeatGeodesic(V, F, t_factor=1.0).distance([0])
    d10 = HeatGeodesic(V, F, t_factor=10.0).distance([0])
    assert np.isfinite(d10).all() and not np.allclose(d1, d10)
    H = HeatGeodesic(V, F)
    with pytest.raises(ValueError):
        H.distance([V.shape[0]])
    with pytest.raises(ValueError):
        H.distances([[]])
