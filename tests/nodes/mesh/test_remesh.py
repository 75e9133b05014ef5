"""mesh.remesh: target edge length reached, surface and boundary kept, valid topology."""

from __future__ import annotations

import numpy as np
import pytest

from fabflow.engine import Context, NodeError
from fabflow.nodes.geometry import operators as op
from fabflow.nodes.mesh.nodes import remesh
from fabflow.nodes.mesh.remesh import edge_length_stats, isotropic_remesh
from fabflow.nodes.types import Mesh


def _sphere(level=3):
    import trimesh

    s = trimesh.creation.icosphere(level)
    return np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)


def _plane(n=15):
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 0.7, n), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), 0 * x.ravel()], 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return V, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _check_manifold_oriented(F):
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = he[:, 0] * (F.max() + 1) + he[:, 1]
    assert np.unique(key).size == key.size  # each directed half-edge once: manifold, oriented
    e, cnt = np.unique(np.sort(he, 1), axis=0, return_counts=True)
    assert cnt.max() <= 2


@pytest.mark.parametrize("target", [0.1, 0.3])
def test_sphere_isotropic(target):
    V, F = _sphere(3)  # mean edge ~0.1
    V2, F2 = isotropic_remesh(V, F, target)
    st = edge_length_stats(V2, F2)
    assert abs(st["mean"] - target) / target < 0.1, st
    assert st["max"] < 1.5 * target and st["min"] > 0.4 * target, st
    r = np.linalg.norm(V2, axis=1)
    assert np.abs(r - 1).max() < 0.02  # projected back onto the input polyhedron
    assert op.boundary_loops(F2) == []
    _check_manifold_oriented(F2)
    assert np.degrees(op.corner_angles(V2, F2).min()) > 20


def test_plane_keeps_boundary_and_flatness():
    V, F = _plane()
    V2, F2 = isotropic_remesh(V, F, 0.04)
    st = edge_length_stats(V2, F2)
    assert abs(st["mean"] - 0.04) / 0.04 < 0.1, st
    assert np.abs(V2[:, 2]).max() < 1e-6
    assert np.allclose(V2.min(0)[:2], [0, 0]) and np.allclose(V2.max(0)[:2], [1, 0.7])
    assert len(op.boundary_loops(F2)) == 1
    assert np.isclose(op.face_areas(V2, F2).sum(), 0.7, rtol=1e-9)
    _check_manifold_oriented(F2)


def test_node_report_and_methods():
    V, F = _sphere(3)
    m = Mesh(V, F, name="ball")
    r = remesh(m, target_edge_length=0.2)
    assert r.mesh.name == "ball"
    assert r.report.passed
    assert abs(r.report.figures["mean_edge_length"] - 0.2) < 0.02
    r2 = remesh(m, relative_length=2.0, method="subdivide_decimate", ctx=Context())
    mean0 = edge_length_stats(V, F)["mean"]
    assert abs(r2.report.figures["target_edge_length"] - 2 * mean0) < 1e-12
    assert abs(r2.report.figures["mean_edge_length"] / (2 * mean0) - 1) < 0.15
    spec = remesh.__fabflow_node__
    assert spec.name == "mesh.remesh" and [p.name for p in spec.outputs] == ["mesh", "report"]
    with pytest.raises(NodeError):
        remesh(m, target_edge_length=1e-6)  # far too many faces
    with pytest.raises(NodeError):
        remesh(None)
