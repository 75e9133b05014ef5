"""Global elastic buckling (frame.buckling) against closed forms (Euler columns, a fixed-base
sway portal) and against a geometrically nonlinear analysis (openseespy, corotational
elements, Southwell plot of an imperfect column)."""

import numpy as np
import pytest
from scipy.optimize import brentq

from fabflow.nodes.frame.buckling import geometric_matrices, global_buckling
from fabflow.nodes.frame.types import Frame, default_material

MAT = default_material()
E = MAT["E"]


def column(n: int, L: float, d: float, bc: str, x_imp=None) -> Frame:
    """A vertical column of n elements, axial unit load at the top (−z)."""
    z = np.linspace(0, L, n + 1)
    x = np.zeros(n + 1) if x_imp is None else x_imp(z)
    P = np.c_[x, np.zeros(n + 1), z]
    S = np.zeros((n + 1, 6), bool)
    if bc == "pinned":
        S[0, [0, 1, 2, 5]] = True  # translations and the twist at the base
        S[n, [0, 1]] = True
    else:  # cantilever
        S[0] = True
    F = np.zeros((n + 1, 6))
    F[n, 2] = -1.0
    return Frame.from_chains(P, [np.arange(n + 1)], diameter=d, supports=S, loads=F)


@pytest.mark.parametrize("bc,factor", [("pinned", 1.0), ("cantilever", 0.25)])
@pytest.mark.parametrize("n", [8, 12])
def test_euler_columns(bc, factor, n):
    L, d = 0.8, 0.01
    gb = global_buckling(column(n, L, d, bc))
    Pcr = factor * np.pi**2 * E * (np.pi * d**4 / 64) / L**2
    # consistent K_g with cubic elements converges as h⁴: 3e-5 at 8 elements pinned
    assert gb.factor == pytest.approx(Pcr, rel=2e-4)
    # the mode is the half sine (pinned) / quarter sine (cantilever) in a bending plane
    U = gb.mode[:, :2]
    lat = U[:, np.argmax(np.abs(U).max(axis=0))]
    z = np.linspace(0, L, n + 1)
    shape = np.sin(np.pi * z / L) if bc == "pinned" else 1 - np.cos(np.pi * z / (2 * L))
    c = lat @ shape / (shape @ shape)
    assert np.abs(lat - c * shape).max() < 1e-3 * np.abs(lat).max()


def portal(h: float, L: float, dc: float, db: float, n: int = 8, planar: bool = True) -> Frame:
    """Fixed-base portal: columns of height h at x = 0 and x = L (diameter dc), beam of
    span L (diameter db), n elements per member, unit vertical loads on the column tops;
    ``planar``: every node held out of the xz plane (uy, rx, rz fixed)."""
    zc = np.linspace(0, h, n + 1)
    left = np.c_[np.zeros(n + 1), np.zeros(n + 1), zc]
    right = np.c_[np.full(n + 1, L), np.zeros(n + 1), zc]
    beam = np.c_[np.linspace(0, L, n + 1)[1:-1], np.zeros(n - 1), np.full(n - 1, h)]
    P = np.r_[left, right, beam]
    ln = np.arange(n + 1)
    rn = n + 1 + np.arange(n + 1)
    bn = np.r_[ln[-1], 2 * n + 2 + np.arange(n - 1), rn[-1]]
    k = len(P)
    S = np.zeros((k, 6), bool)
    if planar:
        S[:, [1, 3, 5]] = True
    S[[0, n + 1]] = True
    F = np.zeros((k, 6))
    F[[ln[-1], rn[-1]], 2] = -1.0
    f = Frame.from_chains(P, [ln, rn, bn], diameter=dc, supports=S, loads=F)
    dia = np.where(np.arange(f.n_bars) >= 2 * n, db, dc)
    return f.replace(diameter=dia, area=np.pi * dia**2 / 4)


def sway_closed_form(h, L, Ic, Ib):
    """Fixed-base portal, antisymmetric sway, both columns at P: with no horizontal force each
    column deflects as v = a(1 − cos kx) (k² = P/EI_c); joint equilibrium with the beam's
    antisymmetric end moment 6 EI_b θ/L gives kh cot(kh) = −6 (I_b/L)/(I_c/h) (the sway
    alignment-chart equation with G_base = 0), kh in (π/2, π)."""
    r = 6 * (Ib / L) / (Ic / h)
    x = brentq(lambda x: x / np.tan(x) + r, np.pi / 2 + 1e-9, np.pi - 1e-9)
    return (x / h) ** 2 * E * Ic


@pytest.mark.parametrize("db", [0.008, 0.012, 0.02])
def test_fixed_base_sway_portal(db):
    h, L, dc = 0.6, 0.9, 0.01
    gb = global_buckling(portal(h, L, dc, db))
    Ic, Ib = np.pi * dc**4 / 64, np.pi * db**4 / 64
    ref = sway_closed_form(h, L, Ic, Ib)
    assert gb.factor == pytest.approx(ref, rel=0.02)
    assert gb.factor == pytest.approx(ref, rel=2e-3)  # what it really is
    # between the cantilever and the rotation-fixed sway column
    assert np.pi**2 * E * Ic / (4 * h**2) < gb.factor < np.pi**2 * E * Ic / h**2
    # sway mode: both column tops move the same way
    n = 8
    ux = gb.mode[:, 0]
    assert ux[n] * ux[2 * n + 1] > 0 and abs(ux[n]) > 0.5 * np.abs(gb.mode[:, :3]).max()


def test_portal_out_of_plane_is_two_cantilevers():
    """In 3D the portal's lowest mode is out of its plane: both column tops sway along y, the
    beam twists rigidly (equal top rotations about its axis) and restrains nothing, so each
    column buckles as a cantilever, π²EI/(4h²)."""
    h, L, dc = 0.6, 0.9, 0.01
    gb = global_buckling(portal(h, L, dc, 0.012, planar=False))
    Ic = np.pi * dc**4 / 64
    assert gb.factor == pytest.approx(np.pi**2 * E * Ic / (4 * h**2), rel=2e-3)
    assert np.abs(gb.mode[:, 1]).max() > 10 * np.abs(gb.mode[:, 0]).max()


def test_tension_only_frame_has_no_buckling():
    f = column(8, 0.5, 0.01, "cantilever")
    gb = global_buckling(f.replace(loads=-f.loads))
    assert gb.factor == float("inf") and not np.any(gb.mode)


@pytest.mark.parametrize("nx, ny", [(4, 3), (12, 10)])  # dense and ARPACK paths
def test_flat_grid_loaded_out_of_plane_has_no_axial_force_and_no_buckling(nx, ny):
    """First-order bending only: K_g = 0. It was a raw ARPACK error ("starting vector is
    zero") from frame.check / frame.optimize; now λ = inf, like a tension-only frame."""
    from fabflow.nodes.frame.types import grid_frame
    gb = global_buckling(grid_frame(nx, ny))
    assert gb.factor == float("inf") and gb.method == "none" and not np.any(gb.mode)
    wavy = global_buckling(grid_frame(nx, ny, z_wave=0.02))  # membrane action: finite λ
    assert np.isfinite(wavy.factor) and wavy.factor > 0


def test_geometric_stiffness_is_rigid_body_invariant_and_symmetric():
    rng = np.random.default_rng(0)
    Pi, Pj = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    a = rng.uniform(1e-5, 1e-4, 20)
    G = geometric_matrices(Pi, Pj, a)
    assert np.allclose(G, np.swapaxes(G, 1, 2))
    # a rigid translation produces no geometric force
    for t in np.eye(3):
        u = np.r_[t, 0, 0, 0, t, 0, 0, 0]
        assert np.abs(np.einsum("bij,j->bi", G, u)).max() < 1e-12


def opensees_southwell(L: float, d: float, n: int, P_est: float) -> float:
    """P_cr from a corotational (geometrically nonlinear) openseespy analysis of a pinned
    column with a half-sine imperfection of L/1000 under load control: Southwell's line
    δ/P = δ/P_cr + δ₀/P_cr through the extra mid-height deflections δ."""
    import openseespy.opensees as ops

    A, I = np.pi * d**2 / 4, np.pi * d**4 / 64
    G = MAT["G"]
    d0 = L / 1000
    ops.wipe()
    ops.model("basic", "-ndm", 3, "-ndf", 6)
    z = np.linspace(0, L, n + 1)
    for i, zi in enumerate(z):
        ops.node(i, d0 * np.sin(np.pi * zi / L), 0.0, zi)
    ops.fix(0, 1, 1, 1, 0, 0, 1)
    ops.fix(n, 1, 1, 0, 0, 0, 0)
    ops.geomTransf("Corotational", 1, 0.0, 1.0, 0.0)
    for i in range(n):
        ops.element("elasticBeamColumn", i, i, i + 1, A, E, G, 2 * I, I, I, 1)
    ops.timeSeries("Linear", 1)
    ops.pattern("Plain", 1, 1)
    ops.load(n, 0.0, 0.0, -P_est, 0.0, 0.0, 0.0)
    ops.system("BandGeneral")
    ops.numberer("RCM")
    ops.constraints("Plain")
    ops.test("NormDispIncr", 1e-12, 50)
    ops.algorithm("Newton")
    steps = 45
    ops.integrator("LoadControl", 0.9 / steps)
    ops.analysis("Static")
    lam, dev = [], []
    for _ in range(steps):
        assert ops.analyze(1) == 0
        lam.append(ops.getTime())
        dev.append(ops.nodeDisp(n // 2, 1))
    ops.wipe()
    Pk = np.array(lam) * P_est
    dk = np.array(dev)
    sel = Pk > 0.4 * P_est  # the straight part of Southwell's plot
    slope = np.polyfit(dk[sel], dk[sel] / Pk[sel], 1)[0]
    return 1.0 / slope


def test_global_buckling_matches_corotational_opensees():
    pytest.importorskip("openseespy")
    L, d = 0.8, 0.01
    lam = global_buckling(column(8, L, d, "pinned")).factor
    # elasticBeamColumn elements are linear inside: corotation alone carries the P-Δ effect
    # between nodes, which overestimates P_cr by about π²/(12 n²) (+1.3 % at n = 8, measured);
    # 24 elements bring that to 0.15 %
    Pcr = opensees_southwell(L, d, 24, lam)
    assert Pcr == pytest.approx(lam, rel=0.02)
    assert Pcr == pytest.approx(lam, rel=5e-3)  # what it really is


def test_units_buckle_with_their_neighbours_stiffness():
    """A unit from frame.unit_loads carries its neighbours' forces frozen at the cuts; alone
    its cut edge is free and buckles early (here 1.06 against 4.73 for the whole). With the
    neighbours' condensed stiffness S at the cut DOFs the unit's λ bounds the whole's from
    above (same bar forces; only the neighbours' own geometric softening is left out)."""
    from fabflow.nodes.frame.optimize import FrameProblem, OptParams
    from fabflow.nodes.frame.unit_loads import unit_loads
    from tests.nodes.frame.test_unit_loads import _grid, _split

    g = _grid()
    idx = np.arange(g.n_nodes).reshape(6, 7)
    units = _split(g, [set(idx[:3].ravel()), set(idx[2:].ravel())])
    res = unit_loads(units, [0.0, -300.0, -50.0], load_at="highest", load_axis="y",
                     support_axis="y")
    lw = global_buckling(res.whole).factor
    alone = [global_buckling(u, interface=False).factor for u in res.units]
    held = [global_buckling(u).factor for u in res.units]
    assert min(alone) < 0.5 * lw
    assert all(h >= lw * (1 - 1e-9) for h in held) and min(held) < 1.5 * lw
    # the optimizer's global row uses the same stiffness: μ·lf − 1 with μ = 1/λ_held
    up = res.units[1]
    pr = FrameProblem(up, OptParams(load_factor=1.0, interface_tol=0.0))
    # (rel 1e-5: the optimizer analyses straight bars with a + 1e-6 a_max)
    assert pr._stress_rows(pr.z0)[-1] + 1 == pytest.approx(1 / held[1], rel=1e-5)
    rng = np.random.default_rng(2)
    free = np.flatnonzero(pr.ub[:3 * pr.k] > pr.lb[:3 * pr.k])
    z = np.clip(pr.z0 + 0.2 * rng.uniform(-1, 1, pr.n), pr.lb, pr.ub)
    h = 1e-4
    Jg = pr.stress_jacobian(z)[-1]
    for i in rng.choice(free, 4, replace=False):
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        fd = (pr._stress_rows(zp)[-1] - pr._stress_rows(zm)[-1]) / (2 * h)
        assert Jg[i] == pytest.approx(fd, rel=1e-5, abs=1e-8)
