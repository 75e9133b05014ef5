"""Discrete operators against libigl (an independent implementation).

Tolerance 1e-10 (relative to the largest entry): both sides evaluate the same closed formulas in
double precision, so differences are pure round-off (observed ~1e-15 relative).
"""

from __future__ import annotations

import numpy as np
import pytest

from fabflow.nodes.geometry import operators as op
from fabflow.nodes.geometry.frames import vertex_tangent_frames
from tests.nodes.field._field_meshes import grid, icosphere, load_shared

igl = pytest.importorskip("igl")
TOL = 1e-10


def _meshes():
    out = {"icosphere": icosphere(3), "jittered_grid": grid(14, 11, perturb=0.3)}
    # a bent, jittered grid (non-planar, obtuse triangles)
    V, F = grid(10, 10, perturb=0.35, seed=3)
    V = V.copy()
    V[:, 2] = 0.3 * np.sin(3 * V[:, 0]) * np.cos(2 * V[:, 1])
    out["bumpy_grid"] = (V, F)
    return out


MESHES = _meshes()


def _spot():
    return load_shared("spot.obj")


@pytest.fixture(params=[*MESHES, "spot"])
def mesh(request):
    if request.param == "spot":
        return _spot()
    return MESHES[request.param]


def _close(A, B, tol=TOL):
    A = A.toarray() if hasattr(A, "toarray") else np.asarray(A)
    B = B.toarray() if hasattr(B, "toarray") else np.asarray(B)
    scale = max(1.0, np.abs(B).max())
    assert A.shape == B.shape
    err = np.abs(A - B).max() / scale
    assert err < tol, err


def _close_sparse(A, B, tol=TOL):
    D = (A - B).tocoo()
    scale = max(1.0, np.abs(B.tocoo().data).max())
    err = np.abs(D.data).max() / scale if D.nnz else 0.0
    assert A.shape == B.shape
    assert err < tol, err


def test_laplacian_matches_igl(mesh):
    V, F = mesh
    L = op.cotan_laplacian(V, F)
    _close_sparse(L, -igl.cotmatrix(V, F))
    # positive semidefinite convention, rows sum to zero
    x = np.random.default_rng(0).standard_normal(V.shape[0])
    assert x @ (L @ x) > 0
    assert np.abs(L @ np.ones(V.shape[0])).max() < 1e-10 * abs(L).max()


@pytest.mark.parametrize("kind,igl_kind", [("voronoi", "MASSMATRIX_TYPE_VORONOI"),
                                           ("barycentric", "MASSMATRIX_TYPE_BARYCENTRIC")])
def test_mass_matches_igl(mesh, kind, igl_kind):
    V, F = mesh
    M = op.mass_matrix(V, F, kind)
    Mi = igl.massmatrix(V, F, getattr(igl, igl_kind))
    _close_sparse(M.tocsr(), Mi.tocsr())
    assert np.isclose(M.diagonal().sum(), op.face_areas(V, F).sum(), rtol=1e-12)


def test_gradient_and_divergence(mesh):
    V, F = mesh
    G = op.face_gradient(V, F)
    _close_sparse(G, igl.grad(V, F).tocsr())
    D = op.divergence(V, F)
    assert D.shape == (V.shape[0], 3 * F.shape[0])
    _close_sparse(D @ G, -op.cotan_laplacian(V, F))
    # gradient of a linear function is exact on every face
    a = np.array([0.3, -1.2, 0.7])
    g = (G @ (V @ a)).reshape(3, -1).T
    Nf = op.face_normals(V, F)
    a_t = a - (Nf @ a)[:, None] * Nf  # tangential part of a
    assert np.abs(g - a_t).max() < 1e-9


def test_areas_normals_angles(mesh):
    V, F = mesh
    assert np.allclose(op.face_areas(V, F), 0.5 * igl.doublearea(V, F).ravel(), atol=1e-14)
    assert np.allclose(op.face_normals(V, F), igl.per_face_normals(V, F, np.ones(3)), atol=1e-10)
    ang = op.corner_angles(V, F)
    assert np.allclose(ang.sum(1), np.pi, atol=1e-12)
    cot = op.cotangents(V, F)
    assert np.allclose(cot, 1 / np.tan(ang), atol=1e-8)
    Ni = igl.per_vertex_normals(V, F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_ANGLE)
    assert np.abs(op.vertex_normals(V, F) - Ni).max() < 1e-10


def test_frames_orthonormal(mesh):
    V, F = mesh
    e1, e2, n = vertex_tangent_frames(V, F)
    for a in (e1, e2, n):
        assert np.allclose(np.linalg.norm(a, axis=1), 1, atol=1e-12)
    assert np.abs(np.einsum("ij,ij->i", e1, e2)).max() < 1e-12
    assert np.abs(np.einsum("ij,ij->i", e1, n)).max() < 1e-12
    assert np.allclose(np.cross(e1, e2), n, atol=1e-12)


def test_edges_unique():
    V, F = MESHES["icosphere"]
    E, FE = op.edges_unique(F, return_inverse=True)
    assert E.shape[0] == 3 * F.shape[0] // 2  # closed mesh
    assert (E[:, 0] < E[:, 1]).all()
    for k in range(3):
        pair = np.sort(F[:, [(k + 1) % 3, (k + 2) % 3]], axis=1)
        assert (E[FE[:, k]] == pair).all()


def test_boundary_loops_match_igl():
    V, F = grid(8, 6)
    loops = op.boundary_loops(F)
    assert len(loops) == 1
    ref = np.asarray(igl.boundary_loop(F))
    lp = loops[0]
    assert set(lp.tolist()) == set(ref.tolist()) and len(lp) == len(ref) == 2 * (8 + 6) - 4
    # same cyclic order (igl also follows the face orientation)
    k = int(np.where(lp == ref[0])[0][0])
    assert (np.roll(lp, -k) == ref).all()
    # two holes: an annulus has two loops
    A = icosphere(2)
    keep = np.abs(A[0][A[1]].mean(1)[:, 2]) < 0.6
    loops = op.boundary_loops(A[1][keep])
    assert len(loops) == 2
    assert op.boundary_loops(MESHES["icosphere"][1]) == []


def test_degenerate_triangles_are_clamped():
    V = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0], [1, 1, 0]], float)
    F = np.array([[0, 1, 3], [1, 2, 3], [0, 2, 1], [3, 4, 1]])  # a flat and a zero-edge face
    cot, n_clamped = op.cotangents_with_count(V, F, clamp=1e6)
    assert np.isfinite(cot).all() and np.abs(cot).max() <= 1e6
    assert n_clamped >= 3
    for M in (op.cotan_laplacian(V, F), op.face_gradient(V, F), op.mass_matrix(V, F).tocsr()):
        assert np.isfinite(M.data).all()
    assert np.isfinite(op.vertex_normals(V, F)).all()
    assert np.isfinite(np.concatenate(vertex_tangent_frames(V, F))).all()
