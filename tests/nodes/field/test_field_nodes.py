"""field.laplace, poisson, geodesic and curvature nodes: specs, plain calls, warnings, errors."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from fabflow.engine import Context, NodeError
from fabflow.nodes.field import nodes as fn
from fabflow.nodes.types import Mesh, ScalarField, VectorField
from tests.nodes.field._field_meshes import annulus, grid, icosphere


def _mesh(V, F):
    return Mesh(V, F)


def test_specs():
    specs = {f.__fabflow_node__.name: f.__fabflow_node__
             for f in (fn.laplace, fn.poisson, fn.geodesic, fn.curvature)}
    assert set(specs) == {"field.laplace", "field.poisson", "field.geodesic", "field.curvature"}
    g = specs["field.geodesic"]
    assert [p.name for p in g.inputs] == ["mesh", "sources"]
    assert [p.name for p in g.params] == ["t_factor", "boundary"]
    assert [p.name for p in g.outputs] == ["distance", "nearest", "each"]
    assert g.param("t_factor").check(1000.0) is not None
    assert [p.name for p in specs["field.curvature"].outputs] == ["k1", "k2", "d1", "d2", "mean",
                                                                  "gauss"]
    assert [p.name for p in specs["field.poisson"].inputs] == ["mesh", "guidance", "constraints"]
    for s in specs.values():
        s.catalogue()  # JSON-able


def test_laplace_node_on_annulus_with_boundary_segments():
    V, F = annulus(11, 80)
    m = _mesh(V, F)
    out = fn.laplace(m, [{"boundary_segment": [[0.5, 0, 0], [0.5, 0, 0]], "value": 0.0},
                         {"boundary_segment": [[1, 0, 0], [1, 0, 0]], "value": 1.0}])
    assert isinstance(out, ScalarField) and out.location == "vertex" and out.mesh is m
    r = np.linalg.norm(V[:, :2], axis=1)
    assert np.abs(out.values - np.log(r / 0.5) / np.log(2)).max() < 0.01
    pickle.loads(pickle.dumps(out))


def test_laplace_node_points_and_polyline():
    V, F = grid(11, 9)
    m = _mesh(V, F)
    out = fn.laplace(m, [{"polyline": [[0, 0, 0], [0, 1, 0]], "value": 0.0},
                         {"points": [[1.3, 0.5, 0]], "value": 2.0}], ctx=None)
    assert out.values.min() == 0.0 and np.isclose(out.values.max(), 2.0)


@pytest.mark.parametrize("constraints", [None, [], [{"vertices": [0]}], "abc",
                                         [{"vertices": [10**6], "value": 1}]])
def test_laplace_node_errors(constraints):
    V, F = grid(5, 5)
    with pytest.raises(NodeError):
        fn.laplace(_mesh(V, F), constraints)


def test_poisson_node_face_and_vertex_guidance():
    V, F = grid(11, 9, perturb=0.2)
    m = _mesh(V, F)
    g = VectorField(np.tile([1.0, 0, 0], (F.shape[0], 1)), "face", m)
    s = fn.poisson(m, g, [{"vertices": [0], "value": 0.0}]).values
    assert np.abs(s - (V[:, 0] - V[0, 0])).max() < 1e-10
    gv = VectorField(np.tile([1.0, 0, 0.5], (V.shape[0], 1)), "vertex", m)  # normal part ignored
    s2 = fn.poisson(m, gv).values  # no constraints: zero mean
    assert abs(s2.mean()) < 1e-12
    assert np.abs(s2 - (V[:, 0] - V[:, 0].mean())).max() < 1e-10
    with pytest.raises(NodeError):
        fn.poisson(m, VectorField(np.zeros((7, 3)), "face", m))
    with pytest.raises(NodeError):
        fn.poisson(m, None)


def test_geodesic_node_sets_and_ctx():
    V, F = icosphere(3)
    m = _mesh(V, F)
    ctx = Context()
    r = fn.geodesic(m, [[0], {"points": [[0, 0, -1]]}], t_factor=2.0, ctx=ctx)
    assert len(r.each) == 2
    assert set(np.unique(r.nearest.values)) == {0, 1}
    assert np.allclose(r.distance.values, np.minimum(r.each[0].values, r.each[1].values))
    flat = fn.geodesic(m, [0, 1, 2])  # a flat id list is one set
    assert len(flat.each) == 1
    with pytest.raises(NodeError):
        fn.geodesic(m, [])
    with pytest.raises(NodeError):
        fn.geodesic(m, [[10**6]])


def test_geodesic_node_unreached_component_warns():
    V1, F1 = icosphere(1)
    V = np.concatenate([V1, V1 + 3])
    F = np.concatenate([F1, F1 + V1.shape[0]])
    ctx = Context()
    r = fn.geodesic(_mesh(V, F), [[0]], ctx=ctx)
    assert np.isinf(r.distance.values[V1.shape[0]:]).all()
    assert (r.nearest.values[V1.shape[0]:] == -1).all()
    assert any("without a source" in w for w in ctx.warnings)


def test_curvature_node():
    V, F = icosphere(3, 2.0)
    c = fn.curvature(_mesh(V, F))
    assert np.allclose(c.k1.values, 0.5) and np.allclose(c.gauss.values, 0.25)
    assert isinstance(c.d1, VectorField) and c.d1.values.shape == V.shape


def test_clamped_cotangents_warn():
    V, F = grid(6, 6)
    V = np.concatenate([V, [0.5 * (V[14] + V[15]) + [1e-9, 0, 0]]])  # sliver faces
    i = V.shape[0] - 1
    F = np.concatenate([F, [[14, 15, i], [15, 14, i]]])
    ctx = Context()
    fn.laplace(_mesh(V, F), [{"vertices": [0], "value": 0}, {"vertices": [35], "value": 1}],
               ctx=ctx)
    assert any("clamped" in w for w in ctx.warnings)


def test_bad_meshes_raise_node_errors():
    with pytest.raises(NodeError):
        fn.curvature(None)
    with pytest.raises(NodeError):
        fn.curvature(Mesh(np.zeros((3, 3)), np.zeros((0, 3), int)))
    with pytest.raises(NodeError):
        fn.curvature(Mesh(np.full((3, 3), np.nan), [[0, 1, 2]]))
