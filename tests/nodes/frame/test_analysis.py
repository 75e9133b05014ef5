import numpy as np
import pytest

from fabflow.nodes.errors import KernelError
from fabflow.nodes.frame.analysis import analyze, element_matrices
from fabflow.nodes.frame.types import Frame, cantilever, grid_frame, l_frame, portal

E, G = 210e9, 210e9 / 2.6
D = 0.02
A = np.pi * D**2 / 4
I = A**2 / (4 * np.pi)
J = A**2 / (2 * np.pi)


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 0, 1), (1, 2, -0.5)])
@pytest.mark.parametrize("n", [1, 4])
def test_cantilever_closed_forms(axis, n):
    ax = np.asarray(axis, float) / np.linalg.norm(axis)
    perp = np.cross(ax, [0.3, 1.0, 0.1])
    perp /= np.linalg.norm(perp)
    L, P, T = 1.3, 250.0, 40.0
    f = cantilever(L, n, axis=ax, diameter=D, tip_load=np.r_[P * perp, 0, 0, 0])
    r = analyze(f)
    tip = r.displacements[-1]
    assert np.isclose(tip @ perp, P * L**3 / (3 * E * I), rtol=1e-10)
    rot = np.linalg.norm(r.rotations[-1])
    assert np.isclose(rot, P * L**2 / (2 * E * I), rtol=1e-10)
    # axial and twist
    f = cantilever(L, n, axis=ax, diameter=D, tip_load=np.r_[P * ax, T * ax])
    r = analyze(f)
    assert np.isclose(r.displacements[-1] @ ax, P * L / (E * A), rtol=1e-10)
    assert np.isclose(r.rotations[-1] @ ax, T * L / (G * J), rtol=1e-10)
    assert np.allclose(r.axial_stress, P / A, rtol=1e-10)
    assert np.allclose(r.axial_force, P, rtol=1e-10)
    # reactions balance the load
    assert np.allclose(r.reactions[0, :3], -P * ax, atol=1e-9)
    assert np.isclose(r.compliance, P * P * L / (E * A) + T * T * L / (G * J), rtol=1e-10)


def test_cantilever_bending_stress_and_exact_strain():
    L, P = 1.0, 100.0
    f = cantilever(L, 1, diameter=D, tip_load=(0, 0, -P, 0, 0, 0))
    r = analyze(f)
    assert np.isclose(r.bending_stress[0], P * L * (D / 2) / I, rtol=1e-10)
    # transverse tip load: linear axial strain is zero, exact strain is second order
    assert abs(r.axial_stress[0]) < 1e-6
    delta = P * L**3 / (3 * E * I)
    assert 0 < r.axial_stress_exact[0] < E * delta**2 / L**2


@pytest.mark.parametrize("n", [1, 3])
def test_l_frame(n):
    a, b, P = 1.0, 0.8, 300.0
    r = analyze(l_frame(a, b, P=P, n=n, diameter=D))
    exact = P * b**3 / (3 * E * I) + P * a**3 / (3 * E * I) + P * b**2 * a / (G * J)
    assert np.isclose(-r.displacements[-1, 2], exact, rtol=1e-10)


def test_portal_fixed_base():
    # fixed-base portal, same section everywhere, sway under a horizontal top load H
    # (slope-deflection, axial strain neglected): Δ = H h³ (3k + 2) / (12 E I (6k + 1)),
    # k = (I_b / w) / (I_c / h). Axial shortening of the columns adds ~2e-4 relative here.
    h, w, H = 1.0, 1.5, 500.0
    r = analyze(portal(w, h, H=H, n=2, diameter=D))
    k = (I / w) / (I / h)
    exact = H * h**3 * (3 * k + 2) / (12 * E * I * (6 * k + 1))
    assert np.isclose(r.displacements[2, 0], exact, rtol=1e-3)
    assert np.isclose(r.displacements[4, 0], exact, rtol=1e-3)
    # base reactions balance the load
    assert np.isclose(r.reactions[:, 0].sum(), -H, rtol=1e-10)


def test_mechanisms_named():
    f = cantilever(1.0, 2)
    lone = Frame(np.r_[f.nodes, [[5.0, 5, 5]]], f.bars, f.bar_kind, [], f.diameter, f.area,
                 np.r_[f.supports, False], np.zeros(4, int), None, f.material)
    with pytest.raises(KernelError, match="node 3 is not connected to any bar"):
        analyze(lone)
    free = f.replace(supports=np.zeros(3, bool))
    with pytest.raises(KernelError, match="no supports"):
        analyze(free)
    # pinned (translations only) at two points: free to rotate about the line through them
    g = grid_frame(3, 2)
    S = np.zeros((g.n_nodes, 6), bool)
    S[[0, 2], :3] = True
    with pytest.raises(KernelError, match="rotate about the axis through .* along \\(1, 0, 0\\)"
                       "|rotate about the axis through .* along \\(-1, -?0, -?0\\)"):
        analyze(g.replace(supports=S))
    # a roller: z fixed only -> can translate in the plane
    S = np.zeros((g.n_nodes, 6), bool)
    S[:, 2] = True
    with pytest.raises(KernelError, match="translate"):
        analyze(g.replace(supports=S))
    with pytest.raises(KernelError, match="zero length"):
        analyze(f.replace(nodes=np.zeros((3, 3))))
    with pytest.raises(KernelError, match="no cross-section"):
        analyze(f.replace(area=np.array([1e-4, 0.0])))


def test_element_matrix_symmetric_rigid_modes():
    rng = np.random.default_rng(1)
    Pi, Pj = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    K1, K2, L, T = element_matrices(Pi, Pj, E, G)
    K = K1 * 1e-4 + K2 * 1e-8
    assert np.allclose(K, np.swapaxes(K, 1, 2))
    # rigid rotation about z through the origin is a zero-energy mode
    w = np.array([0.0, 0.0, 1.0])
    W = np.tile(w, (5, 1))
    u = np.concatenate([np.cross(W, Pi), W, np.cross(W, Pj), W], axis=1)
    assert np.abs(np.einsum("bij,bj->bi", K, u)).max() < 1e-6 * np.abs(K).max()


def _pynite(frame):
    from Pynite import FEModel3D

    m = FEModel3D()
    mat = frame.material
    m.add_material("steel", mat["E"], mat["G"], mat["nu"], mat["density"])
    for i, p in enumerate(frame.nodes):
        m.add_node(f"N{i}", *map(float, p))
    for bi, (a, b) in enumerate(frame.bars):
        ar = float(frame.area[bi])
        m.add_section(f"S{bi}", ar, ar**2 / (4 * np.pi), ar**2 / (4 * np.pi), ar**2 / (2 * np.pi))
        m.add_member(f"M{bi}", f"N{a}", f"N{b}", "steel", f"S{bi}")
    for i, s in enumerate(frame.support_mask):
        if s.any():
            m.def_support(f"N{i}", *map(bool, s))
    for i, ld in enumerate(frame.load_vector):
        for c, name in enumerate(["FX", "FY", "FZ", "MX", "MY", "MZ"]):
            if ld[c] != 0:
                m.add_node_load(f"N{i}", name, float(ld[c]))
    m.analyze_linear(check_stability=False)
    U = np.array([[m.nodes[f"N{i}"].__dict__[k]["Combo 1"] for k in
                   ("DX", "DY", "DZ", "RX", "RY", "RZ")] for i in range(frame.n_nodes)])
    return U


def test_against_pynite_few_hundred_bars():
    f = grid_frame(12, 10, spacing=0.05, z_wave=0.03, load=200.0)
    rng = np.random.default_rng(0)
    P = f.nodes + rng.uniform(-0.005, 0.005, f.nodes.shape)
    loads = f.load_vector.copy()
    loads[:, :3] += rng.normal(size=(f.n_nodes, 3)) * 5.0
    loads[:, 3:] += rng.normal(size=(f.n_nodes, 3)) * 0.1
    area = f.area * rng.uniform(0.5, 1.5, f.n_bars)
    f = f.replace(nodes=P, loads=loads, area=area)
    assert f.n_bars > 200
    r = analyze(f)
    U = _pynite(f)
    ours = np.c_[r.displacements, r.rotations]
    rel = np.abs(ours - U).max() / np.abs(U).max()
    assert rel < 1e-8, rel


def test_pinned_portal_rotates_about_base_line():
    p = portal()
    S = np.zeros((p.n_nodes, 6), bool)
    S[[0, p.n_nodes - 1], :3] = True
    with pytest.raises(KernelError, match=r"rotate about the axis through \(0.5, 0, 0\) "
                                        r"along \(-?1, 0, 0\)"):
        analyze(p.replace(supports=S))
    # three non-collinear pins hold a grid
    g = grid_frame(4, 3, z_wave=0.01)
    S = np.zeros((g.n_nodes, 6), bool)
    S[[0, 3, 11], :3] = True
    assert analyze(g.replace(supports=S)).compliance > 0
