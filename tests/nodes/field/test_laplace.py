"""Laplace and Poisson fields: closed-form checks, solver reuse, constraint parsing."""

from __future__ import annotations

import numpy as np
import pytest

from fabflow.nodes.field import laplace as lk
from fabflow.nodes.geometry import operators as op
from tests.nodes.field._field_meshes import annulus, grid, icosphere


def _annulus_error(nr, nt, a=0.5, b=1.0):
    V, F = annulus(nr, nt, a, b)
    r = np.linalg.norm(V[:, :2], axis=1)
    inner = np.flatnonzero(np.isclose(r, a))
    outer = np.flatnonzero(np.isclose(r, b))
    s = lk.laplace_field(V, F, np.concatenate([inner, outer]),
                         np.concatenate([np.zeros(inner.size), np.ones(outer.size)]))
    exact = np.log(r / a) / np.log(b / a)  # u = α + β log r with u(a) = 0, u(b) = 1
    return np.abs(s - exact).max()


def test_annulus_matches_log_and_converges():
    errs = [_annulus_error(nr, nt) for nr, nt in [(6, 40), (11, 80), (21, 160)]]
    # linear elements: nodal error O(h²); halving h must at least halve it (≈ 4x observed)
    assert errs[-1] < 2e-3, errs
    assert errs[0] / errs[1] > 2.5 and errs[1] / errs[2] > 2.5, errs


def test_dirichlet_solver_reuse_and_multi_rhs():
    V, F = grid(15, 12, perturb=0.2)
    L = op.cotan_laplacian(V, F)
    fixed = np.array([0, 5, 50, 100, 170])
    S = lk.DirichletSolver(L, fixed)
    vals = np.random.default_rng(1).standard_normal((fixed.size, 3))
    X = S.solve(vals)
    assert X.shape == (V.shape[0], 3)
    for j in range(3):
        x = S.solve(vals[:, j])
        assert np.allclose(x, X[:, j], atol=1e-12)
        assert np.allclose(x[fixed], vals[:, j])
        r = L @ x
        r[fixed] = 0
        assert np.abs(r).max() < 1e-10  # harmonic at free vertices
    # maximum principle (grid weights are non-negative for this mild jitter)
    assert X.max() <= vals.max() + 1e-12 and X.min() >= vals.min() - 1e-12


def test_linear_functions_are_harmonic_on_flat_meshes():
    V, F = grid(12, 10, perturb=0.3)
    bnd = op.boundary_loops(F)[0]
    f = 0.7 * V[:, 0] - 1.3 * V[:, 1] + 0.2
    s = lk.laplace_field(V, F, bnd, f[bnd])
    assert np.abs(s - f).max() < 1e-12  # cotan Laplacian reproduces linear functions exactly


def test_unconstrained_component_is_pinned():
    V1, F1 = icosphere(1)
    V2, F2 = icosphere(1)
    V = np.concatenate([V1, V2 + 3.0])
    F = np.concatenate([F1, F2 + V1.shape[0]])
    S = lk.DirichletSolver(op.cotan_laplacian(V, F), [0, 1])
    assert S.pinned.tolist() == [V1.shape[0]]
    s = S.solve([1.0, 1.0])
    assert np.allclose(s[:V1.shape[0]], 1.0) and np.allclose(s[V1.shape[0]:], 0.0)


def _prism_strip(n_t=24, n_z=9, radius=0.8, angle=1.5 * np.pi, seed=0):
    """A planar strip rolled onto a polygonal cylinder (folds along the generators).

    Triangles between two generators lie in one plane, so the rolled strip is exactly isometric
    to the planar one: the unrolled coordinate u is the arclength around the cross-section.
    z is jittered along each generator to make the triangles irregular.
    """
    rng = np.random.default_rng(seed)
    th = np.linspace(0, angle, n_t)
    chord = 2 * radius * np.sin((th[1] - th[0]) / 2)
    u_of = np.arange(n_t) * chord
    z = np.linspace(0, 1, n_z)[None, :] + rng.uniform(-0.03, 0.03, (n_t, n_z))
    z[:, 0], z[:, -1] = 0, 1
    T = np.repeat(th[:, None], n_z, 1)
    V = np.stack([radius * np.cos(T).ravel(), radius * np.sin(T).ravel(), z.ravel()], 1)
    u = np.repeat(u_of[:, None], n_z, 1).ravel()
    idx = np.arange(n_t * n_z).reshape(n_t, n_z)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return V, F, u


def test_poisson_reproduces_arclength_on_rolled_strip():
    V, F, u = _prism_strip()
    # unit arclength direction per face: the circumferential chord direction of its panel
    P = V[F]
    lo = np.argmin(u[F], axis=1)
    hi = np.argmax(u[F], axis=1)
    g = P[np.arange(F.shape[0]), hi] - P[np.arange(F.shape[0]), lo]
    g[:, 2] = 0.0
    g /= np.linalg.norm(g, axis=1)[:, None]
    start = np.flatnonzero(u == 0)
    s = lk.poisson_field(V, F, g, start[:1], 0.0)
    # exact up to round-off: s = u is the discrete minimizer (∇u = g on every face)
    assert np.abs(s - u).max() < 1e-10 * u.max()
    # the solver object reuses its factorization for a second guidance field (2g -> 2u)
    P_ = lk.PoissonSolver(V, F, start[:1])
    assert np.allclose(P_.solve(2 * g, 0.0), 2 * u, atol=1e-9)
    assert np.allclose(P_.solve(g, 1.5), u + 1.5, atol=1e-9)


def test_poisson_of_a_gradient_recovers_the_function():
    V, F = icosphere(3)
    f = np.sin(2 * V[:, 0]) + V[:, 1] * V[:, 2]
    g = (op.face_gradient(V, F) @ f).reshape(3, -1).T
    s = lk.poisson_field(V, F, g, [0], f[0])
    assert np.abs(s - f).max() < 1e-10


def test_select_vertices_variants():
    V, F = grid(9, 7)
    ids, notes = lk.select_vertices(V, F, {"points": [[0, 0, 0], [1.3, 1.0, 0.0]]})
    assert ids.tolist() == [0, 9 * 7 - 1] and notes == []
    ids, _ = lk.select_vertices(V, F, {"polyline": [[0, 0, 0], [1.3, 0, 0]]})
    assert sorted(ids.tolist()) == [7 * i for i in range(9)]  # the y = 0 row
    loop = op.boundary_loops(F)[0]
    fwd, _ = lk.select_vertices(V, F, {"boundary_segment": [[0, 0, 0], [1.3, 0, 0]]})
    bwd, _ = lk.select_vertices(V, F, {"boundary_segment": [[0, 0, 0], [1.3, 0, 0]],
                                       "direction": "backward"})
    sh, _ = lk.select_vertices(V, F, {"boundary_segment": [[0, 0, 0], [1.3, 0, 0]],
                                      "direction": "shortest"})
    assert fwd[0] == bwd[0] == 0 and fwd[-1] == bwd[-1] == 56
    assert len(fwd) + len(bwd) == len(loop) + 2
    assert sorted(sh.tolist()) == [7 * i for i in range(9)]
    whole, _ = lk.select_vertices(V, F, {"boundary_segment": [[0, 0, 0], [0, 0, 0]]})
    assert len(whole) == len(loop)
    _, notes = lk.select_vertices(V, F, {"points": [[10, 0, 0]]})
    assert notes and "farther" in notes[0]


@pytest.mark.parametrize("bad", [
    [], [{"vertices": [0]}], [{"vertices": [0], "value": "x"}], [{"vertices": [999], "value": 1}],
    [{"points": [[0, 0]], "value": 1}], [{"vertices": [0], "points": [[0, 0, 0]], "value": 1}],
    [{"boundary_segment": [[0, 0, 0]], "value": 1}], [{"circle": 1, "value": 1}],
])
def test_resolve_constraints_rejects_bad_input(bad):
    V, F = grid(5, 5)
    with pytest.raises(ValueError):
        lk.resolve_constraints(V, F, bad)


def test_conflicting_constraints_are_averaged():
    V, F = grid(5, 5)
    idx, vals, notes = lk.resolve_constraints(
        V, F, [{"vertices": [0, 1], "value": 0.0}, {"vertices": [1], "value": 1.0}])
    assert idx.tolist() == [0, 1] and vals.tolist() == [0.0, 0.5]
    assert any("conflicting" in n for n in notes)
