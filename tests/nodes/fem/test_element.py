"""Element-level checks: rigid-body modes, symmetry, membrane and bending patch tests."""

import numpy as np
import pytest

from fabflow.nodes.fem.assemble import assemble_stiffness
from fabflow.nodes.fem.element import (
    dkt_B,
    element_stiffness_global,
    element_stiffness_local,
    face_frames,
    local_coordinates,
)


def _random_triangles(k, seed=0):
    rng = np.random.default_rng(seed)
    V = rng.normal(size=(3 * k, 3))
    F = np.arange(3 * k).reshape(k, 3)
    return V, F


@pytest.mark.parametrize("membrane", ["cst", "opt"])
def test_free_element_has_six_rigid_modes(membrane):
    V, F = _random_triangles(20)
    K, R, A = element_stiffness_global(V, F, 2.1e11, 0.3, 0.01, drill=1e-3, membrane=membrane)
    for Ke in K:
        assert np.allclose(Ke, Ke.T, rtol=0, atol=1e-9 * np.abs(Ke).max())
        ev = np.linalg.eigvalsh(Ke)
        rel = ev / ev.max()
        assert np.all(rel > -1e-10)
        assert np.sum(rel < 1e-10) == 6          # exactly the 6 rigid motions
        assert rel[6] > 1e-10


@pytest.mark.parametrize("membrane", ["cst", "opt"])
def test_rigid_motions_are_zero_energy(membrane):
    V, F = _random_triangles(5, seed=1)
    K, _, _ = element_stiffness_global(V, F, 1e9, 0.25, 0.02, membrane=membrane)
    rng = np.random.default_rng(2)
    for e in range(len(F)):
        X = V[F[e]]
        w, v0 = rng.normal(size=3), rng.normal(size=3)
        u = np.concatenate([np.r_[v0 + np.cross(w, x), w] for x in X])
        assert np.abs(K[e] @ u).max() < 1e-8 * np.abs(K[e]).max() * np.abs(u).max()


def test_drilling_stiffness_is_small():
    V, F = _random_triangles(5, seed=3)
    R, _ = face_frames(V, F)
    xy = local_coordinates(V, F, R)
    K0 = element_stiffness_local(xy, 1e9, 0.3, 0.01, drill=0.0)
    K1 = element_stiffness_local(xy, 1e9, 0.3, 0.01, drill=1e-3)
    drill_dofs = [5, 11, 17]
    assert np.allclose(K0[:, drill_dofs][:, :, drill_dofs], 0.0)
    mem = [0, 1, 6, 7, 12, 13]
    ratio = np.abs(K1 - K0)[:, mem][:, :, mem].max() / np.abs(K0[:, mem][:, :, mem]).max()
    assert ratio < 5e-3


def _patch():
    """Irregular flat patch: a distorted 4×4 grid (interior nodes moved)."""
    rng = np.random.default_rng(7)
    x, y = np.meshgrid(np.linspace(0, 2, 5), np.linspace(0, 1.5, 5), indexing="ij")
    P = np.column_stack([x.ravel(), y.ravel()])
    inner = (P[:, 0] > 0) & (P[:, 0] < 2) & (P[:, 1] > 0) & (P[:, 1] < 1.5)
    P[inner] += rng.uniform(-0.12, 0.12, size=(inner.sum(), 2))
    idx = np.arange(25).reshape(5, 5)
    a, b, c, d = (idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(),
                  idx[:-1, 1:].ravel())
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return P, F, ~inner


@pytest.mark.parametrize("membrane", ["cst", "opt"])
@pytest.mark.parametrize("tilt", [False, True])
def test_membrane_patch_constant_strain(tilt, membrane):
    P, F, bnd = _patch()
    V = np.column_stack([P, np.zeros(len(P))])
    Rg = np.eye(3)
    if tilt:  # the patch test holds in any orientation
        c, s = np.cos(0.7), np.sin(0.7)
        Rg = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ np.array(
            [[c, 0, s], [0, 1, 0], [-s, 0, c]])
        V = V @ Rg.T
    E, nu, t = 1e3, 0.3, 0.1
    K, _, _, _ = assemble_stiffness(V, F, E, nu, t, membrane=membrane)
    # linear in-plane field in the patch's own plane: u = a x + b y + ..., v = ...
    ux = 1e-3 * (2 * P[:, 0] - P[:, 1] + 0.5)
    uy = 1e-3 * (0.5 * P[:, 0] + 3 * P[:, 1] - 1)
    U = np.zeros((len(P), 6))
    U[:, :3] = np.column_stack([ux, uy, np.zeros(len(P))]) @ Rg.T
    omega = 0.5 * 1e-3 * (0.5 - (-1.0))   # in-plane rotation (∂v/∂x − ∂u/∂y)/2
    U[:, 3:] = omega * Rg[:, 2]
    # boundary nodes prescribed; interior nodes free in u, v, w and the drilling rotation;
    # the global rx, ry of interior nodes are held at the exact (rigid) values
    presc = np.zeros((len(P), 6), bool)
    presc[bnd] = True
    presc[:, 3:5] = True
    u = U.ravel()
    f = ~presc.ravel()
    import scipy.sparse.linalg as spla

    rhs = -(K[f][:, ~f] @ u[~f])
    uf = spla.spsolve(K[f][:, f].tocsc(), rhs)
    assert np.allclose(uf, u[f], atol=1e-12 + 1e-9 * np.abs(u).max())


def test_bending_patch_constant_curvature():
    P, F, bnd = _patch()
    V = np.column_stack([P, np.zeros(len(P))])
    E, nu, t = 1e3, 0.3, 0.1
    K, _, R, _ = assemble_stiffness(V, F, E, nu, t)
    x, y = P[:, 0], P[:, 1]
    a, b, c = 0.3, -0.2, 0.15   # w = a x²/2 + b y²/2 + c x y
    w = a * x * x / 2 + b * y * y / 2 + c * x * y
    wx, wy = a * x + c * y, b * y + c * x
    U = np.zeros((len(P), 6))
    U[:, 2], U[:, 3], U[:, 4] = w, wy, -wx   # θx = w,y, θy = −w,x
    presc = np.zeros((len(P), 6), bool)
    presc[bnd] = True
    presc[:, [0, 1, 5]] = True   # membrane DOFs held (flat plate: decoupled)
    u = U.ravel()
    f = ~presc.ravel()
    import scipy.sparse.linalg as spla

    uf = spla.spsolve(K[f][:, f].tocsc(), -(K[f][:, ~f] @ u[~f]))
    assert np.allclose(uf, u[f], atol=1e-12)
    # curvature κ = (−w,xx, −w,yy, −2w,xy) everywhere in every element
    xy = local_coordinates(V, F, R)
    Ue = U[F]
    ub = np.concatenate([Ue[:, :, 2:3], Ue[:, :, 3:5]], axis=2)
    # the face frames rotate about z only (flat patch): transform θ to local axes
    th = np.einsum("mij,mkj->mki", R[:, :2, :2], Ue[:, :, 3:5])
    ub = np.concatenate([Ue[:, :, 2:3], th], axis=2).reshape(-1, 9)
    for xi, eta in [(1 / 3, 1 / 3), (0.1, 0.7), (0.6, 0.2)]:
        kap = np.einsum("mij,mj->mi", dkt_B(xy, xi, eta), ub)
        # rotate the expected curvature tensor into each face frame
        Kg = -np.array([[a, c], [c, b]])
        e1 = R[:, 0, :2]
        e2 = R[:, 1, :2]
        kxx = np.einsum("mi,ij,mj->m", e1, Kg, e1)
        kyy = np.einsum("mi,ij,mj->m", e2, Kg, e2)
        kxy = np.einsum("mi,ij,mj->m", e1, Kg, e2)
        assert np.allclose(kap, np.column_stack([kxx, kyy, 2 * kxy]), atol=1e-10)


def test_opt_membrane_strain_recovery_is_exact_for_linear_fields():
    from fabflow.nodes.fem.element import membrane_opt

    rng = np.random.default_rng(4)
    xy = rng.normal(size=(6, 3, 2))
    _, Bc = membrane_opt(xy, 1.0, 0.3, 0.1)
    G = np.array([[0.3, -0.2], [0.5, 0.1]])   # u = G x: strain (0.3, 0.1, 0.3)
    w = 0.5 * (G[1, 0] - G[0, 1])
    u = np.concatenate([np.concatenate([xy[:, k] @ G.T, np.full((6, 1), w)], 1)
                        for k in range(3)], 1)
    eps = np.einsum("mij,mj->mi", Bc, u)
    assert np.allclose(eps, [0.3, 0.1, 0.3])


@pytest.mark.parametrize("membrane, n, lo, hi", [
    ("cst", (10, 2), 0.55, 0.60), ("cst", (40, 8), 0.95, 0.96),
    ("opt", (10, 2), 0.998, 1.001), ("opt", (40, 8), 0.9995, 1.0005)])
def test_in_plane_cantilever(membrane, n, lo, hi):
    """Membrane cantilever 10 × 2 under a tip shear: Timoshenko beam PL³/3EI + PL/κGA.

    Measured tip deflection / reference: CST 0.571 (10×2), 0.955 (40×8); OPT 0.9993, 0.99996.
    """
    from fabflow.nodes.fem import benchmarks as B
    from fabflow.nodes.fem.shell import analyze, build_loads, build_supports
    from fabflow.nodes.types import Mesh

    L, h, E = 10.0, 2.0, 1000.0
    ref = L ** 3 / (3 * E * h ** 3 / 12) + L / (5 / 6 * E / 2 * h)
    uv, F = B.grid(*n)
    V = np.column_stack([uv[:, 0] * L, uv[:, 1] * h - h / 2, 0 * uv[:, 0]])
    specs = [{"select": "lowest", "axis": "x", "kind": "fixed"},
             {"select": "all", "dofs": ["uz", "rx", "ry"]}]
    cases = [{"name": "tip", "loads": [{"type": "total_force", "force": [0, 1.0, 0],
                                        "select": "highest", "axis": "x", "weight": "equal"}]}]
    r, _ = analyze(Mesh(V, F), build_supports(V, F, specs), build_loads(V, F, cases), E=E,
                   nu=0.0, thickness=1.0, membrane=membrane)
    tip = np.isclose(V[:, 0], L)
    ratio = r.displacements[0, tip, 1].mean() / ref
    assert lo < ratio < hi, ratio
