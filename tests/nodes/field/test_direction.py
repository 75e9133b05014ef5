"""Knöppel 2013 direction fields: eigenvalues on the sphere, indices, guided fields, frames."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.engine.types import from_wire, read_value, write_value
from fabflow.nodes.field import direction as dk
from fabflow.nodes.field.nodes import direction
from fabflow.nodes.field.types import DirectionField
from fabflow.nodes.geometry import halfedge as he
from fabflow.nodes.geometry.frames import field_vectors
from fabflow.nodes.types import Mesh, VectorField
from tests.nodes.field._field_meshes import flat_grid as _flat_grid


def icosphere(level=3):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=level, radius=1.0)
    return np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)


def flat_grid(nx=15, ny=12, jitter=0.25, seed=1):
    """Planar rectangle [0, 1.3] x [0, 1] in z = 0, interior vertices jittered in the plane."""
    return _flat_grid(nx, ny, 1.3, 1.0, jitter, seed)


# Measured with a prototype on a level-3 icosphere, printed to 3 decimals. The tolerance 2e-3
# covers the rounding of the quoted figures plus the choice of lumped mass (barycentric here).
@pytest.mark.parametrize("n,expected", [(1, 1.000), (2, 1.994), (4, 3.964)])
def test_sphere_smallest_eigenvalue_and_index_sum(n, expected):
    V, F = icosphere(3)
    res = dk.direction_field(V, F, n)
    assert res.eigenvalue == pytest.approx(expected, abs=2e-3)
    # Poincaré–Hopf: indices (units of 1/n turn) sum to n χ = 2n
    assert int(res.singular_index.sum()) == 2 * n
    # the smoothest fields have only the minimal +1 singularities
    assert np.all(res.singular_index == 1)
    assert np.allclose(np.abs(res.z), 1.0)


def test_frames_holonomy_and_flat_angles():
    V, F = icosphere(2)
    fr = he.vertex_frames(V, F)
    assert fr.holonomy.sum() == pytest.approx(4 * np.pi, abs=1e-10)  # 2πχ, χ = 2
    assert not fr.boundary.any()
    V, F = flat_grid()
    fr = he.vertex_frames(V, F)
    assert np.abs(fr.holonomy).max() < 1e-12
    # on a flat mesh the intrinsic halfedge angles are the planar angles in (e1, e2)
    d = V[fr.conn.head] - V[fr.conn.tail]
    z = he.frame_components(d, he.VertexFrames(**{**fr.__dict__, "e1": fr.e1[fr.conn.tail],
                                                   "e2": fr.e2[fr.conn.tail]}))
    err = np.angle(np.exp(1j * (np.angle(z) - fr.theta_tail)))
    assert np.abs(err).max() < 1e-12
    assert fr.boundary.sum() == 2 * (15 + 12) - 4


@pytest.mark.parametrize("n", [1, 2, 4])
def test_flat_constant_guidance_is_reproduced(n):
    V, F = flat_grid()
    a = 0.3
    vec = np.tile([np.cos(a), np.sin(a), 0.0], (len(V), 1))
    q = dk.guidance_from_vectors(V, F, vec, n=n)
    for alignment in (0.2, 0.5, 0.9):
        res = dk.direction_field(V, F, n, q, alignment=alignment)
        X = field_vectors(res.z, n, res.frames.e1, res.frames.e2, all_directions=True)
        err = np.min(np.linalg.norm(X - vec[:, None, :], axis=2), axis=1).max()
        # constant fields are in the kernel of the flat connection Laplacian: exact up to
        # round-off of the factorisation (1e-8 is the brief's bound)
        assert err < 1e-8
        assert len(res.singular_faces) == 0


def test_face_vectors_and_opposite_signs_do_not_cancel():
    V, F = flat_grid()
    rng = np.random.default_rng(3)
    sgn = rng.choice([-1.0, 1.0], size=len(F))
    vec = sgn[:, None] * np.array([0.0, 1.0, 0.0])
    q = dk.guidance_from_vectors(V, F, vec, n=2, location="face")
    res = dk.direction_field(V, F, 2, q, alignment=0.7)
    X = field_vectors(res.z, 2, res.frames.e1, res.frames.e2)
    assert np.abs(np.abs(X[:, 1]) - 1).max() < 1e-8


def test_alignment_trades_smoothness_for_fit():
    V, F = icosphere(2)
    fr = he.vertex_frames(V, F)
    rng = np.random.default_rng(0)
    vec = rng.normal(size=(len(V), 3))
    q = dk.guidance_from_vectors(V, F, vec, n=2, frames=fr)
    A = dk.connection_laplacian(fr, 2)
    M = dk.lumped_mass(V, F)
    qh = np.where(np.abs(q) > 0, q / np.abs(q), 0)
    fits, energies = [], []
    for a in (0.0, 0.3, 0.6, 0.9, 1.0):
        res = dk.direction_field(V, F, 2, q, alignment=a, frames=fr)
        z = res.z
        fits.append(float(np.sum(M * np.abs(z - qh) ** 2)))
        u = z * res.magnitude  # the solved field up to scale
        # Rayleigh quotient of the solution: λ₁ for a = 0, growing with the alignment
        energies.append(float(np.real(np.vdot(u, A @ u)) / np.sum(M * np.abs(u) ** 2)))
    assert energies[0] == pytest.approx(dk.direction_field(V, F, 2).eigenvalue, rel=1e-9)
    assert all(x >= y - 1e-9 for x, y in zip(fits, fits[1:], strict=False))
    assert all(x <= y + 1e-9 for x, y in zip(energies, energies[1:], strict=False))
    assert fits[-1] < 1e-20  # alignment 1 returns the normalised guidance


def test_tensor_guidance_principal_directions():
    V, F = flat_grid(8, 7)
    fr = he.vertex_frames(V, F)
    T = np.zeros((len(V), 3, 3))
    T[:, 0, 0] = 2.0   # σ1 = 2 along x
    T[:, 1, 1] = -5.0  # σ2 = -5 along y (dominant in magnitude)
    for direction_kind, axis in (("first", 0), ("max_abs", 1)):
        q = dk.guidance_from_tensors(V, F, T, n=2, direction=direction_kind, frames=fr)
        assert np.allclose(np.abs(q), 7.0)  # anisotropy σ1 − σ2
        X = field_vectors(q, 2, fr.e1, fr.e2)
        assert np.allclose(np.abs(X[:, axis]), 1.0, atol=1e-12)
    q = dk.guidance_from_tensors(V, F, T, n=2, weight="squared", direction="max_abs",
                                 frames=fr)
    assert np.allclose(np.abs(q), 25.0)
    q4 = dk.guidance_from_tensors(V, F, T, n=4, frames=fr)
    X4 = field_vectors(q4, 4, fr.e1, fr.e2, all_directions=True)
    assert np.allclose(np.sort(np.abs(X4[:, :, 0]), axis=1)[:, 2:], 1.0)


def test_node_outputs_vectors_codec_and_wire(tmp_path):
    V, F = icosphere(2)
    mesh = Mesh(V, F)
    df = direction(mesh, n=4)
    assert isinstance(df, DirectionField)
    assert int(df.singular_index.sum()) == 8
    X = df.to_vectors(all_directions=True)
    assert X.shape == (len(V), 4, 3)
    assert np.allclose(np.linalg.norm(X, axis=2), 1.0)
    assert np.abs(np.einsum("nkc,nc->nk", X, df.normal)).max() < 1e-12  # tangent
    assert np.allclose(np.einsum("nc,nc->n", X[:, 0], X[:, 1]), 0.0, atol=1e-12)
    files = write_value(df, tmp_path, "df")
    back = read_value(files[0], "DirectionField")
    assert back.fingerprint() == df.fingerprint()
    assert pickle.loads(pickle.dumps(df)).fingerprint() == df.fingerprint()
    header, arrays = df.to_wire()
    assert from_wire(header, arrays).fingerprint() == df.fingerprint()
    # guided by a VectorField (per vertex)
    vec = np.cross(df.normal, [0.0, 0.0, 1.0])
    g = direction(mesh, VectorField(vec, "vertex", mesh), n=1, alignment=0.9)
    rep = g.to_vectors()
    ok = np.linalg.norm(vec, axis=1) > 0.3
    cosang = np.einsum("nc,nc->n", rep[ok], vec[ok]) / np.linalg.norm(vec[ok], axis=1)
    assert np.median(cosang) > 0.99


def test_node_errors():
    V, F = icosphere(1)
    with pytest.raises(NodeError, match="no faces"):
        direction(Mesh(V, np.zeros((0, 3), int)))
    with pytest.raises(NodeError, match="n must be"):
        direction(Mesh(V, F), n=3)
    with pytest.raises(NodeError, match="zero everywhere"):
        direction(Mesh(V, F), VectorField(np.zeros((len(V), 3)), "vertex"))
    with pytest.raises(NodeError, match="below the smallest eigenvalue"):
        direction(Mesh(V, F), guidance=np.ones(len(V), complex), lambda_t=1e6)
    with pytest.raises(NodeError, match="one complex value per vertex"):
        direction(Mesh(V, F), guidance=np.ones(3, complex))
    bad = F.copy()
    bad[0] = bad[0, ::-1]  # one face flipped: inconsistent orientation
    with pytest.raises(NodeError, match="consistently oriented"):
        direction(Mesh(V, bad))


@pytest.mark.parametrize("n", [1, 2, 4])
def test_torus_indices_sum_to_zero(n):
    import trimesh

    t = trimesh.creation.torus(major_radius=1.0, minor_radius=0.4, major_sections=48,
                               minor_sections=24)
    res = dk.direction_field(np.asarray(t.vertices), np.asarray(t.faces), n)
    assert int(res.singular_index.sum()) == 0  # n χ, χ = 0
    fr = res.frames
    assert abs(fr.holonomy.sum()) < 1e-9


def test_node_tensor_guidance_and_weights():
    V, F = flat_grid(10, 8)
    mesh = Mesh(V, F)
    T = np.zeros((len(V), 3, 3))
    T[:, 0, 1] = T[:, 1, 0] = 3.0  # pure shear: principal directions at ±45°
    df = direction(mesh, tensors=T, alignment=0.8)
    X = df.to_vectors()
    assert np.allclose(np.abs(X[:, 0] * X[:, 1]), 0.5, atol=1e-8)  # along the diagonals
    assert np.allclose(X[:, 0] * X[:, 1], 0.5, atol=1e-8)  # σ1 = +3 along (1, 1)/√2
    w = np.linspace(0.0, 1.0, len(V))
    dfw = direction(mesh, tensors=T, weights=w, alignment=0.8)
    assert np.allclose(dfw.to_vectors()[:, 0] * dfw.to_vectors()[:, 1], 0.5, atol=1e-8)
    with pytest.raises(NodeError, match="at most one"):
        direction(mesh, VectorField(np.ones((len(V), 3)), "vertex"), tensors=T)


def test_cholmod_and_superlu_backends_agree(monkeypatch):
    pytest.importorskip("cvxopt")
    import scipy.sparse as sp

    V, F = icosphere(4)  # 2562 vertices: the real embedding (5124) takes the CHOLMOD path
    fr = he.vertex_frames(V, F)
    A = dk.connection_laplacian(fr, 2)
    M = dk.lumped_mass(V, F)
    K = (A + 0.5 * sp.diags(M)).tocsr()
    b = np.exp(1j * V[:, 0])
    x1 = dk.solve_hpd(K, b)
    monkeypatch.setenv("FABFLOW_SPARSE_SOLVER", "superlu")
    assert dk.sparse_backend() == "superlu"
    x2 = dk.solve_hpd(K, b)
    assert np.abs(x1 - x2).max() < 1e-10 * np.abs(x2).max()


def test_tiny_meshes_and_unreferenced_vertices():
    from fabflow.nodes.field.nodes import stripes

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [5, 5, 5.0]])
    one = direction(Mesh(V[:3], np.array([[0, 1, 2]])))
    assert np.allclose(np.abs(one.z), 1.0) and one.eigenvalue == pytest.approx(0, abs=1e-9)
    mesh = Mesh(V, np.array([[0, 1, 2], [1, 3, 2]]))  # vertex 4 is in no face
    df = direction(mesh)
    assert df.z[4] == 0 and np.allclose(np.abs(df.z[:4]), 1.0)
    sp_ = stripes(df, frequency=0.1)
    assert np.all(np.isfinite(sp_.alpha))
    g = direction(mesh, VectorField(np.tile([1.0, 0, 0], (5, 1)), "vertex"), alignment=0.5)
    assert g.z[4] == 0 and np.allclose(np.abs(g.to_vectors()[:4, 0]), 1.0)
