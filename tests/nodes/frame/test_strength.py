"""Combined stresses of circular bars (frame.strength) against PyNite and closed forms; the
optimizer's combined strength rows and global-buckling row against finite differences."""

import numpy as np
import pytest

from fabflow.nodes.frame.analysis import solve_frame
from fabflow.nodes.frame.collapse import collapse_load
from fabflow.nodes.frame.optimize import FrameProblem, OptParams
from fabflow.nodes.frame.strength import (
    combined_stress,
    member_buckling_factors,
    stress_state,
    yield_factors,
)
from fabflow.nodes.frame.types import Frame, cantilever, stool_unit

E, G, SY = 210e9, 210e9 / 2.6, 500e6


def random_frame(seed: int) -> Frame:
    """A random connected 3D frame: a random spanning tree plus extra bars, a few clamped and
    pinned nodes, random nodal forces and moments, random diameters 4-12 mm."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(7, 13))
    P = rng.uniform(0, 0.6, (k, 3))
    bars = [(int(rng.integers(0, i)), i) for i in range(1, k)]
    while len(bars) < k + 5:
        i, j = sorted(int(x) for x in rng.choice(k, 2, replace=False))
        if (i, j) not in bars:
            bars.append((i, j))
    bars = np.array(bars)
    b = len(bars)
    d = rng.uniform(0.004, 0.012, b)
    S = np.zeros((k, 6), bool)
    S[0] = True
    S[1, :3] = True  # a pin
    S[2] = True
    F = np.zeros((k, 6))
    F[3:, :3] = rng.normal(0, 200.0, (k - 3, 3))
    F[3:, 3:] = rng.normal(0, 5.0, (k - 3, 3))
    return Frame(P, bars, np.ones(b, np.int64), [], d, np.pi * d**2 / 4, S, np.zeros(k, int), F,
                 {"E": E, "nu": 0.3, "G": G, "sigma_yield": SY, "density": 7850.0}, {}, "rnd")


def pynite_end_forces(f: Frame):
    """(b, 2, 4) |N|, √(My² + Mz²), |T|, √(Vy² + Vz²) at both ends of every bar from PyNite."""
    from Pynite import FEModel3D

    m = FEModel3D()
    for n, p in enumerate(f.nodes):
        m.add_node(f"N{n}", *map(float, p))
    m.add_material("steel", E, G, 0.3, 7850.0)
    for b, (i, j) in enumerate(f.bars):
        a = float(f.area[b])
        m.add_section(f"S{b}", a, a * a / (4 * np.pi), a * a / (4 * np.pi), a * a / (2 * np.pi))
        m.add_member(f"M{b}", f"N{i}", f"N{j}", "steel", f"S{b}")
    for n, s in enumerate(f.support_mask):
        if s.any():
            m.def_support(f"N{n}", *map(bool, s))
    for n, row in enumerate(f.loads):
        for c, name in enumerate(("FX", "FY", "FZ", "MX", "MY", "MZ")):
            if row[c]:
                m.add_node_load(f"N{n}", name, float(row[c]))
    m.add_load_combo("C", {"Case 1": 1.0})
    m.analyze_linear(check_stability=False)
    out = np.zeros((f.n_bars, 2, 4))
    for b in range(f.n_bars):
        mem = m.members[f"M{b}"]
        for e, x in enumerate((0.0, mem.L())):
            out[b, e] = [abs(mem.axial(x, "C")),
                         np.hypot(mem.moment("My", x, "C"), mem.moment("Mz", x, "C")),
                         abs(mem.torque(x, "C")),
                         np.hypot(mem.shear("Fy", x, "C"), mem.shear("Fz", x, "C"))]
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_combined_stresses_match_pynite(seed):
    f = random_frame(seed)
    ref = pynite_end_forces(f)
    st = combined_stress(f, solve_frame(f))
    a = f.area
    d = np.sqrt(4 * a / np.pi)
    W, Wt = np.pi * d**3 / 32, np.pi * d**3 / 16
    # our stresses against the same formulas on PyNite's member end forces
    N, M, T = ref[:, 0, 0], ref[..., 1], ref[..., 2]
    assert np.allclose(np.abs(st.sigma_N), N / a, rtol=1e-6, atol=1e-9 * SY)
    assert np.allclose(st.sigma_M, M / W[:, None], rtol=1e-6, atol=1e-9 * SY)
    assert np.allclose(st.tau, T / Wt[:, None], rtol=1e-6, atol=1e-9 * SY)
    scr = np.pi**2 * E * (a / (4 * np.pi)) / (1.2 * f.lengths()) ** 2
    comp = np.where(st.sigma_N < 0, N / a, 0.0)
    amp = np.where(comp < scr, 1 / (1 - comp / scr), np.inf)
    sig = N[:, None] / a[:, None] + amp[:, None] * M / W[:, None]
    vm = np.sqrt(sig**2 + 3 * (T / Wt[:, None]) ** 2)
    assert np.allclose(st.von_mises, vm, rtol=1e-6, atol=1e-9 * SY)
    # the frames are really 3D: bending, torsion and axial force all matter (bars between two
    # supported nodes carry nothing)
    assert (M > 1e-3 * M.max()).mean() > 0.75 and T.max() > 0.05 * M.max()
    # shear option: + 4|V|/3A on τ
    sh = combined_stress(f, solve_frame(f), shear=True)
    assert np.allclose(sh.tau, T / Wt[:, None] + 4 * ref[..., 3] / (3 * a[:, None]), rtol=1e-6,
                       atol=1e-9 * SY)


def test_cantilever_closed_form_axial_bending_torsion():
    L, d = 0.4, 0.01
    Fx, Fz, Mx = -300.0, 40.0, 3.0  # compression, tip shear, torque
    f = cantilever(L, 4, diameter=d, tip_load=(Fx, 0, Fz, Mx, 0, 0))
    st = combined_stress(f, solve_frame(f))
    A, W, Wt = np.pi * d**2 / 4, np.pi * d**3 / 32, np.pi * d**3 / 16
    assert np.allclose(st.sigma_N, Fx / A, rtol=1e-10)
    x = np.linspace(0, L, 5)
    M = Fz * (L - x)  # at the bar ends, root first
    assert np.allclose(st.sigma_M[:, 0], M[:-1] / W, rtol=1e-9)
    assert np.allclose(st.sigma_M[:, 1], M[1:] / W, rtol=1e-9, atol=1e-6)
    assert np.allclose(st.tau, Mx / Wt, rtol=1e-9)
    Ncr = np.pi**2 * E * (np.pi * d**4 / 64) / (1.2 * L / 4) ** 2  # each bar its own member
    assert np.allclose(st.amp, 1 / (1 - 300.0 / Ncr), rtol=1e-9)
    root = np.sqrt((300 / A + st.amp[0] * Fz * L / W) ** 2 + 3 * (Mx / Wt) ** 2)
    assert st.von_mises[0, 0] == pytest.approx(root, rel=1e-9)


def test_yield_factor_solves_the_amplified_condition():
    rng = np.random.default_rng(5)
    b = 50
    fl = rng.normal(size=(b, 12)) * np.tile([300.0, 20, 20, 1, 5, 5], 2)  # N, N·m
    fl[:, 0] = -fl[:, 6]
    area = np.full(b, np.pi * 0.006**2 / 4)
    L = rng.uniform(0.05, 0.3, b)
    st = stress_state(fl, area, area, L, E)
    lam = yield_factors(st, SY)
    # residual of (λ|σN| + λσM/(1 − λφ))² + 3(λτ)² = σy² at the solution, below 1/φ
    s = lam * np.abs(st.sigma_N)[:, None] + lam * st.sigma_M / (1 - lam * st.phi[:, None])
    res = np.sqrt(s**2 + 3 * (lam * st.tau) ** 2) / SY - 1
    assert np.abs(res).max() < 1e-9
    assert np.all(lam * st.phi[:, None] < 1)
    # amplification only lowers it below the linear factor; tension bars: exactly linear
    lin = SY / np.sqrt((np.abs(st.sigma_N)[:, None] + st.sigma_M) ** 2 + 3 * st.tau**2)
    assert np.all(lam <= lin * (1 + 1e-12))
    t = st.sigma_N > 0
    assert np.allclose(lam[t], lin[t], rtol=1e-10)
    mb = member_buckling_factors(st)
    assert np.all(np.isinf(mb[t])) and np.allclose(mb[~t], 1 / st.phi[~t])


def test_stool_unit_bending_dominates():
    """The issue's claim: in welded frames the bending stress is 25-34x the axial stress; the
    combined first yield comes far below the axial collapse factor."""
    f = stool_unit(5, 10)
    st = combined_stress(f, solve_frame(f))
    ratio = st.sigma_M.max(axis=1) / np.maximum(np.abs(st.sigma_N), 1e-300)
    assert np.median(ratio) > 5
    c = collapse_load(f)
    assert c.mode == "yield" and c.factor_axial > 5 * c.factor


def _fd_check(prob: FrameProblem, z: np.ndarray, cols: np.ndarray, h: float = 1e-4):
    J = prob.stress_jacobian(z)[:, cols]
    Jfd = np.zeros_like(J)
    for n, i in enumerate(cols):
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        Jfd[:, n] = (prob._stress_rows(zp) - prob._stress_rows(zm)) / (2 * h)
    scale = np.abs(Jfd).max(axis=1, keepdims=True)
    # per row relative 1e-5 (central differences on variables of order 1: truncation ~h² |g'''|,
    # measured 3e-7 relative at h = 1e-4; the solves' round-off, ~2e-12 in g, makes smaller h
    # worse), absolute 1e-7 for rows that hardly depend on z (bars next to supports)
    return np.abs(J - Jfd) <= 1e-5 * scale + 1e-7, J, Jfd


def test_combined_rows_adjoint_matches_finite_differences():
    f = stool_unit(3, 4)
    prob = FrameProblem(f, OptParams(stress_screen=0.3, load_factor=0.9))
    nc = len(prob.crit)
    assert nc > 5 and prob.gb_row and prob.m_stress == 3 * nc + 2
    rng = np.random.default_rng(1)
    z = np.clip(prob.z0 + 0.3 * rng.uniform(-1, 1, prob.n), prob.lb, prob.ub)
    z[3 * prob.k:] = rng.uniform(0.4, 1.0, prob.ns)  # thinner straight bars: area sensitivities
    free = np.flatnonzero(prob.ub[:3 * prob.k] > prob.lb[:3 * prob.k])
    cols = np.r_[rng.choice(free, 14, replace=False), 3 * prob.k + np.arange(min(prob.ns, 6))]
    ok, J, Jfd = _fd_check(prob, z, cols)
    assert ok.all()
    # the rows really vary with shape, areas and (via the global row) the eigenvalue
    assert np.abs(Jfd[:, 14:]).max() > 1e-3 and np.abs(Jfd[-1]).max() > 1e-3
    g = prob._stress_rows(z)
    mu = g[-1] + 1.0  # lf = 0.9 · μ
    from fabflow.nodes.frame.buckling import global_buckling

    P, a = prob.design(z)
    gb = global_buckling(f, nodes=P, area=prob._area_eff(a))
    assert mu / 0.9 == pytest.approx(1 / gb.factor, rel=1e-9)


def test_axial_rows_stay_selectable():
    f = stool_unit(3, 4)
    pa = FrameProblem(f, OptParams(strength="axial", stress_screen=0.0))
    assert pa.m_stress == 2 * f.n_bars + 1
    pc = FrameProblem(f, OptParams(stress_screen=0.0, global_buckling=False))
    assert pc.m_stress == 3 * f.n_bars + 1
    # the global row is screened out where the initial λ is far above the load factor
    lam = collapse_load(f).factor_global_buckling
    for lf, rows in ((0.5 * lam * 0.1, 3 * f.n_bars + 1), (2 * lam * 0.1, 3 * f.n_bars + 2)):
        assert FrameProblem(f, OptParams(stress_screen=0.0, load_factor=lf)).m_stress == rows
    # the combined collapse factor (rows' criterion) is far below the axial one
    assert pc.collapse0 < 0.2 * pa.collapse0
    with pytest.raises(Exception, match="unknown strength"):
        FrameProblem(f, OptParams(strength="bending"))


def test_vanishing_rows_are_area_times_the_plain_rows():
    # free topology: a straight bar's stress rows are (a/a_max)·g, g the plain rows at the same
    # design (continuous bars and the global row unchanged); the adjoint Jacobian of that form
    # is checked against finite differences in the test above (vanishing is the default)
    f = stool_unit(3, 4)
    pv = FrameProblem(f, OptParams(stress_screen=0.3, load_factor=0.9))
    pp = FrameProblem(f, OptParams(stress_screen=0.3, load_factor=0.9, vanishing=False))
    assert np.array_equal(pv.crit, pp.crit)
    rng = np.random.default_rng(3)
    z = pv.z0.copy()
    z[3 * pv.k:] = rng.uniform(0.05, 1.0, pv.ns)
    gv, gp = pv._stress_rows(z), pp._stress_rows(z)
    t = np.ones(f.n_bars)
    t[pv.s_idx] = z[3 * pv.k:]
    nc = len(pv.crit)
    tt = np.tile(t[pv.crit], 3)
    assert np.allclose(gv[:3 * nc], tt * gp[:3 * nc], rtol=1e-12, atol=1e-14)
    assert gv[-1] == pytest.approx(gp[-1], rel=1e-12)  # the global-buckling row
    assert not np.allclose(gv[:3 * nc], gp[:3 * nc])


def test_whole_target_scales_the_rows_load_factor():
    f = stool_unit(3, 4)
    p0 = FrameProblem(f, OptParams(stress_screen=0.3))
    lam_u = p0.collapse0
    # the rows' reference sections (a_max) vs the frame's own: equal to 2e-6 here
    assert lam_u == pytest.approx(collapse_load(f).factor, rel=1e-4)
    # a unit of a whole whose governing factor is a third of the unit's: rows at lam_u * 1.5 / lw
    lw = lam_u / 3.0
    g = f.replace(attrs={**f.attrs, "whole_collapse_factor": lw})
    p1 = FrameProblem(g, OptParams(stress_screen=0.3, whole_target=1.5))
    assert p1.lf == pytest.approx(lam_u * 1.5 / lw, rel=1e-12)  # = 4.5
    # without the whole's factor: the target itself; never below load_factor
    assert FrameProblem(f, OptParams(stress_screen=0.3, whole_target=1.5)).lf == 1.5
    assert FrameProblem(g, OptParams(stress_screen=0.3, whole_target=1.5,
                                     load_factor=9.0)).lf == 9.0
