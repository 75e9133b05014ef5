"""Vertex frames of the geometry core: intrinsic halfedge frames, and the extrinsic tangent
frames where a mesh has no consistent halfedges."""

from __future__ import annotations

import numpy as np
import pytest

from fabflow.nodes.geometry import halfedge as he
from fabflow.nodes.geometry import operators as op
from fabflow.nodes.geometry.frames import vertex_tangent_frames
from tests.nodes.field._field_meshes import grid, icosphere


def test_frame_matrices_are_the_halfedge_frames():
    V, F = icosphere(2)
    fr = he.vertex_frames(V, F)
    M = he.frame_matrices(V, F)
    assert M.shape == (V.shape[0], 3, 3)
    assert np.array_equal(M, np.stack([fr.e1, fr.e2, fr.normal], axis=1))
    assert np.allclose(np.einsum("nij,nkj->nik", M, M), np.eye(3), atol=1e-12)


def test_frame_matrices_fall_back_to_tangent_frames_on_misoriented_faces():
    V, F = grid(6, 5)
    F = F.copy()
    F[3] = F[3, ::-1]
    with pytest.raises(he.MeshTopologyError):
        he.vertex_frames(V, F)
    assert np.array_equal(he.frame_matrices(V, F), np.stack(vertex_tangent_frames(V, F), axis=1))


def test_halfedge_normals_are_the_angle_weighted_normals():
    V, F = grid(7, 6, perturb=0.3)
    V = V.copy()
    V[:, 2] = 0.2 * np.sin(2 * V[:, 0])
    assert np.array_equal(he.vertex_frames(V, F).normal, op.vertex_normals(V, F))


def test_area_weighted_normals():
    V, F = icosphere(2)
    N = op.area_weighted_vertex_normals(V, F)
    assert np.allclose(np.linalg.norm(N, axis=1), 1.0)
    assert (np.einsum("ij,ij->i", N, V) > 0.99).all()  # outward on a unit sphere
