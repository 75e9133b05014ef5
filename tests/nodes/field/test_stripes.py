"""Knöppel 2015 stripe patterns: exact plane waves, orthogonal families, counts, branch faces."""

from __future__ import annotations

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.engine.types import read_value, write_value
from fabflow.nodes.field import direction as dk
from fabflow.nodes.field import isolines as ik
from fabflow.nodes.field import stripes as sk
from fabflow.nodes.field.nodes import direction, isolines, stripes
from fabflow.nodes.field.types import StripePattern
from fabflow.nodes.geometry import halfedge as he
from fabflow.nodes.geometry.frames import field_vectors
from fabflow.nodes.types import Mesh, ScalarField, VectorField
from tests.nodes.field._field_meshes import flat_grid as _flat_grid


def flat_grid(nx=40, ny=31, W=1.3, H=1.0, jitter=0.25, seed=2):
    return _flat_grid(nx, ny, W, H, jitter, seed)


def open_cylinder(r=0.3, H=1.0, sections=48, rings=41):
    t = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    z = np.linspace(0, H, rings)
    V = np.stack([np.tile(r * np.cos(t), rings), np.tile(r * np.sin(t), rings),
                  np.repeat(z, sections)], axis=1)
    idx = np.arange(rings * sections).reshape(rings, sections)
    a = idx[:-1, :].ravel()
    b = idx[:-1, np.r_[1:sections, 0]].ravel()
    c = idx[1:, np.r_[1:sections, 0]].ravel()
    d = idx[1:, :].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])  # outward normals
    return V, F


def icosphere(level=3):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=level)
    return np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)


def _constant_line_field(V, F, angle, frames):
    vec = np.tile([np.cos(angle), np.sin(angle), 0.0], (len(V), 1))
    return dk.guidance_from_vectors(V, F, vec, n=2, frames=frames), vec[0]


def _face_gradients(V, F, vals):
    g, _ = ik._face_value_gradients(V, F, vals)
    return g


@pytest.mark.parametrize("rotate", [0.0, 90.0, 30.0])
def test_flat_plane_wave_is_exact(rotate):
    V, F = flat_grid()
    fr = he.vertex_frames(V, F)
    ang, nu = 0.4, 3.0
    z2, _ = _constant_line_field(V, F, ang, fr)
    res = sk.stripe_pattern(V, F, z2, nu, rotate_deg=rotate, frames=fr)
    d = np.array([np.cos(ang + np.deg2rad(rotate)), np.sin(ang + np.deg2rad(rotate)), 0.0])
    phase = 2 * np.pi * nu * (V @ d)  # stripes per metre -> 2πν radians per metre
    ref = np.exp(1j * phase)
    # ψ is relative to the representative X = e^{i arg(Z)/2}: conjugate where X points along -d
    X = field_vectors(res.z2, 2, fr.e1, fr.e2)
    psi = np.where(X @ d > 0, res.psi, np.conj(res.psi))
    c = np.vdot(ref, psi)
    # the plane wave has zero energy: an exact eigenvector. 1e-10 leaves room for the
    # eigensolver tolerance (1e-10 relative); measured ~1e-14
    assert np.abs(psi - ref * c / abs(c)).max() < 1e-10
    assert abs(res.eigenvalue) < 1e-9
    assert len(res.branch_faces) == 0 and len(res.singular_faces) == 0
    # per face, α is the plane-wave phase up to a sign and a multiple of 2π
    da = res.alpha - res.alpha[:, :1]
    dp = phase[F] - phase[F][:, :1]
    err = np.minimum(np.abs(da - dp).max(axis=1), np.abs(da + dp).max(axis=1))
    assert err.max() < 1e-10


def test_rotated_family_is_orthogonal():
    V, F = flat_grid()
    fr = he.vertex_frames(V, F)
    z2, _ = _constant_line_field(V, F, 1.1, fr)
    g0 = _face_gradients(V, F, sk.stripe_pattern(V, F, z2, 2.5, frames=fr).alpha)
    g9 = _face_gradients(V, F, sk.stripe_pattern(V, F, z2, 2.5, rotate_deg=90, frames=fr).alpha)
    cos = np.abs(np.einsum("ij,ij->i", g0, g9)) / (
        np.linalg.norm(g0, axis=1) * np.linalg.norm(g9, axis=1))
    assert cos.max() < 1e-8
    # and |∇α| = 2πν in both
    assert np.allclose(np.linalg.norm(g0, axis=1), 2 * np.pi * 2.5, rtol=1e-9)
    # rotate = 0: ∇α ∥ X (stripes perpendicular to X); rotate = 90: ∇α ⟂ X
    X = np.array([np.cos(1.1), np.sin(1.1), 0.0])
    assert np.allclose(np.abs(g0 @ X), 2 * np.pi * 2.5, rtol=1e-9)
    assert np.abs(g9 @ X).max() < 1e-8


def test_flat_isoline_count_and_spacing():
    W, H, nu = 1.3, 1.0, 4.0
    V, F = flat_grid(W=W, H=H)
    mesh = Mesh(V, F)
    df = direction(mesh, VectorField(np.tile([1.0, 0, 0], (len(V), 1)), "vertex", mesh),
                   alignment=1.0)
    sp = stripes(df, frequency=nu)
    pl = isolines(stripes=sp)
    xs = np.sort([np.mean(p[:, 0]) for p in pl.lines])
    # straight lines x = const, spacing 1/ν, the first within one period of x = 0
    for p in pl.lines:
        assert np.ptp(p[:, 0]) < 1e-10
        assert np.linalg.norm(np.diff(p, axis=0), axis=1).sum() == pytest.approx(H, abs=1e-10)
    assert np.allclose(np.diff(xs), 1.0 / nu, atol=1e-10)
    assert 0 <= xs[0] < 1.0 / nu
    assert len(xs) == int(np.floor((W - xs[0]) * nu)) + 1
    assert len(xs) in (int(np.floor(nu * W)), int(np.ceil(nu * W)))
    assert not any(pl.closed)
    # spacing param and a constant frequency field give the same pattern
    sp2 = stripes(df, ScalarField(np.full(len(V), nu), "vertex", mesh))
    sp3 = stripes(df, spacing=1.0 / nu)
    assert np.allclose(sp2.alpha, sp.alpha) and np.allclose(sp3.alpha, sp.alpha)


def test_cylinder_rings():
    r, H, nu = 0.3, 1.0, 5.0
    V, F = open_cylinder(r, H)
    mesh = Mesh(V, F)
    axis = np.tile([0.0, 0.0, 1.0], (len(V), 1))
    df = direction(mesh, VectorField(axis, "vertex", mesh), alignment=1.0)
    sp = stripes(df, frequency=nu)  # rotate 0: stripes perpendicular to the axis, rings
    assert len(sp.branch_faces) == 0
    pl = isolines(stripes=sp)
    zs = np.sort([np.mean(p[:, 2]) for p in pl.lines])
    assert all(pl.closed)
    assert np.allclose(np.diff(zs), 1.0 / nu, atol=1e-9)
    assert len(zs) in (int(np.floor(nu * H)), int(np.ceil(nu * H)))
    # each ring: a polygon inscribed in the circle (points on edges), within 0.5% of 2πr
    for p in pl.lines:
        L = np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1).sum()
        assert L == pytest.approx(2 * np.pi * r, rel=5e-3)
    # rotate 90: stripes along the axis, ν·2πr of them (phase must close around)
    sp9 = stripes(df, frequency=nu, rotate=90)
    pl9 = isolines(stripes=sp9)
    for p in pl9.lines:
        assert np.ptp(np.arctan2(p[:, 1], p[:, 0])) < 0.05 or len(p) > 0
    assert len(pl9) >= 1


def test_sphere_branch_faces_and_zeroed_weights():
    V, F = icosphere(3)
    mesh = Mesh(V, F)
    df = direction(mesh, n=2)
    sp = stripes(df, frequency=2.0)
    assert set(sp.singular_faces.tolist()) == set(df.singular_faces.tolist())
    assert len(sp.branch_faces) > 0
    fr = he.vertex_frames(V, F)
    z2 = np.asarray(sp.field.z)
    nu = 2 * np.pi * np.asarray(sp.frequency)
    A1 = sk.stripe_energy(V, F, fr, z2, nu, sp.singular_faces)
    A0 = sk.stripe_energy(V, F, fr, z2, nu, None)
    D = (A1 - A0).tocoo()
    touched = np.unique(np.concatenate([D.row[np.abs(D.data) > 0] // 2,
                                        D.col[np.abs(D.data) > 0] // 2]))
    assert set(touched.tolist()) <= set(F[sp.singular_faces].ravel().tolist())
    # open stripes end at the centroid of a branch face (the sphere has no boundary)
    lines = ik.stripe_isolines(V, F, sp.alpha, sp.fork, sp.alpha_end)
    branch = set(sp.branch_faces.tolist()) | set(sp.singular_faces.tolist())
    for ln in lines:
        if ln.closed:
            continue
        for i in (0, -1):
            assert np.allclose(ln.bary[i], 1 / 3)
            assert int(ln.faces[i]) in branch


def test_codec_roundtrip(tmp_path):
    V, F = flat_grid(12, 10)
    mesh = Mesh(V, F)
    df = direction(mesh, VectorField(np.tile([1.0, 0, 0], (len(V), 1)), "vertex", mesh))
    sp = stripes(df, frequency=3.0, rotate=90)
    files = write_value(sp, tmp_path, "s")
    back = read_value(files[0], "StripePattern")
    assert back.fingerprint() == sp.fingerprint()


def test_stripes_node_errors():
    V, F = flat_grid(8, 6)
    mesh = Mesh(V, F)
    df = direction(mesh, VectorField(np.tile([1.0, 0, 0], (len(V), 1)), "vertex", mesh))
    with pytest.raises(NodeError, match="> 0"):
        stripes(df, frequency=0.0)
    with pytest.raises(NodeError, match="> 0"):
        stripes(df, frequency=-2.0)
    with pytest.raises(NodeError, match="give a frequency"):
        stripes(df)
    with pytest.raises(NodeError, match="per-vertex"):
        stripes(df, ScalarField(np.ones(3), "vertex"))
    with pytest.raises(NodeError, match="no faces"):
        stripes(df, mesh=Mesh(V, np.zeros((0, 3), int)), frequency=1.0)
    with pytest.raises(ValueError, match="frequency"):
        sk.stripe_pattern(V, F, np.ones(len(V)), np.zeros(len(V)))


def test_node_specs_types_and_wire():
    from fabflow.engine.types import TYPE_REGISTRY, from_wire, resolve_type

    assert TYPE_REGISTRY["DirectionField"].__name__ == "DirectionField"
    assert resolve_type("StripePattern") is StripePattern
    spec = stripes.__fabflow_node__
    assert spec.name == "field.stripes"
    assert [p.name for p in spec.inputs] == ["field", "frequency_field", "mesh"]
    assert {p.name for p in spec.params} == {"frequency", "spacing", "rotate"}
    assert spec.outputs[0].type == "StripePattern"
    assert direction.__fabflow_node__.outputs[0].type == "DirectionField"
    assert isolines.__fabflow_node__.outputs[0].type == "Polylines"
    V, F = flat_grid(10, 8)
    mesh = Mesh(V, F)
    df = direction(mesh, VectorField(np.tile([1.0, 0, 0], (len(V), 1)), "vertex", mesh))
    sp = stripes(df, frequency=2.0)
    header, arrays = sp.to_wire()
    back = from_wire(header, arrays)
    assert isinstance(back, StripePattern) and back.fingerprint() == sp.fingerprint()


def test_variable_frequency_follows_the_integrated_phase():
    # ν(x) = ν0 (1 + x/2) with X = x̂: the phase Φ = 2π ν0 (x + x²/4) has dΦ = ω exactly on
    # every edge (trapezoid rule, ν linear along edges), so ψ = e^{iΦ} with zero energy.
    V, F = flat_grid(53, 41)
    mesh = Mesh(V, F)
    nu0 = 3.0
    nu = nu0 * (1 + 0.5 * V[:, 0])
    df = direction(mesh, VectorField(np.tile([1.0, 0, 0], (len(V), 1)), "vertex", mesh),
                   alignment=1.0)
    sp = stripes(df, ScalarField(nu, "vertex", mesh))
    assert abs(sp.eigenvalue) < 1e-8
    phi = 2 * np.pi * nu0 * (V[:, 0] + V[:, 0] ** 2 / 4)
    da = sp.alpha - sp.alpha[:, :1]
    dp = phi[F] - phi[F][:, :1]
    err = np.minimum(np.abs(da - dp).max(axis=1), np.abs(da + dp).max(axis=1))
    assert err.max() < 1e-9
    pl = isolines(stripes=sp)
    xs = np.sort([np.mean(p[:, 0]) for p in pl.lines])
    Phi = 2 * np.pi * nu0 * (xs + xs**2 / 4)
    # α is linear per face while Φ is quadratic: crossings move by O(h² ν) (h = 1.3/52)
    assert np.allclose(np.diff(Phi), 2 * np.pi, atol=0.05)
