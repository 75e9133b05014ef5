"""frame.unit_loads: whole structure from units, interface forces handed over, units alone
reproduce the whole structure's bar forces; frame.assemble; optimize keeps cut nodes."""

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.nodes.frame import decompose as dk
from fabflow.nodes.frame import initialize as ik
from fabflow.nodes.frame import parameterize as pk
from fabflow.nodes.frame.analysis import analyze
from fabflow.nodes.frame.nodes import assemble as assemble_node
from fabflow.nodes.frame.nodes import unit_loads as unit_loads_node
from fabflow.nodes.frame.types import Frame, grid_frame
from fabflow.nodes.frame.unit_loads import assemble_units, unit_loads
from tests.nodes.frame.frameform_fixtures import plate_stripes

# Tolerance of the reproduction test. The hand-over is exact in exact arithmetic (the unit's
# equilibrium equations are rows of the whole structure's); what remains is the round-off of
# two sparse LU solves of systems with condition numbers up to about 1e8 (axial EA/l against
# bending EI/l³ of 4.5 mm bars), i.e. about 1e-16 · 1e8 relative to the largest bar force.
TOL = 1e-7


def _split(frame: Frame, node_sets, names=("a", "b", "c", "d")) -> list[Frame]:
    """Sub-frames on node subsets (bars with both ends inside), supports as in frame."""
    out = []
    taken = np.zeros(frame.n_bars, bool)  # a bar along a shared row belongs to one unit only
    for ui, ids in enumerate(node_sets):
        ids = np.asarray(sorted(ids))
        loc = -np.ones(frame.n_nodes, np.int64)
        loc[ids] = np.arange(len(ids))
        keep = np.all(loc[frame.bars] >= 0, axis=1) & ~taken
        taken |= keep
        kept = {(min(a, b), max(a, b)) for a, b in frame.bars[keep & frame.continuous]}
        chains = []
        for c in frame.chains:
            inside = loc[c] >= 0
            segs = [(min(a, b), max(a, b)) for a, b in zip(c[:-1], c[1:], strict=True)]
            if inside.sum() >= 2 and all(sg in kept for sg in segs
                                         if loc[sg[0]] >= 0 and loc[sg[1]] >= 0):
                chains.append(loc[c[inside]])
        sup = frame.support_mask[ids]
        # FrameForm I supports each unit's lowest nodes: do the same (upper units "supported"
        # along their lowest cut, which is NOT a support of the whole)
        z = frame.nodes[ids, 1]
        if not sup.any():
            sup = np.repeat((z <= z.min() + 1e-9)[:, None], 6, axis=1)
        out.append(Frame(frame.nodes[ids], loc[frame.bars[keep]], frame.bar_kind[keep], chains,
                         frame.diameter[keep], frame.area[keep], sup,
                         np.full(len(ids), ui), None, frame.material, {}, names[ui]))
    return out


def _grid():
    # 6 continuous bars along x (rows y = 0..0.25), straight bars along y; row 0 clamped
    return grid_frame(7, 6, spacing=0.05, load=0.0, z_wave=0.02)


def _whole_forces(g: Frame, force, **kw):
    from fabflow.nodes.frame.unit_loads import user_loads

    return analyze(g.replace(loads=user_loads(g.nodes, force, **kw)))


def test_stacked_units_reproduce_the_whole_structure():
    g = _grid()
    idx = np.arange(g.n_nodes).reshape(6, 7)
    lower, upper = set(idx[:3].ravel()), set(idx[2:].ravel())  # share row 2
    units = _split(g, [lower, upper])
    res = unit_loads(units, [30.0, 0.0, -200.0], load_at="highest", load_axis="y", support_axis="y")
    fig = res.report.figures
    assert fig["merged_nodes"] == 7 and fig["connectors"] == 0
    # upper unit: no support of the whole; clamped at one cut node without reaction
    up = res.units[1]
    assert up.attrs["clamp_node"] >= 0
    assert up.support_mask.any(axis=1).sum() == 1
    assert fig["max_clamp_reaction_N"] < 1e-8 * 200
    whole = _whole_forces(g, [30.0, 0.0, -200.0], load_at="highest", load_axis="y")
    scale = np.abs(whole.axial_force).max()
    for u in res.units:
        ra = analyze(u)
        # match each unit bar to the whole structure's bar by its end points
        for b, (i, j) in enumerate(u.bars):
            gi = np.flatnonzero(np.all(np.isclose(g.nodes, u.nodes[i]), axis=1))[0]
            gj = np.flatnonzero(np.all(np.isclose(g.nodes, u.nodes[j]), axis=1))[0]
            gb = np.flatnonzero(((g.bars[:, 0] == gi) & (g.bars[:, 1] == gj))
                                | ((g.bars[:, 0] == gj) & (g.bars[:, 1] == gi)))[0]
            assert abs(ra.axial_force[b] - whole.axial_force[gb]) <= TOL * scale
        assert u.attrs["bar_force_error"] < TOL
        # pictures colour each unit by its own bars' stress ratio under the handed-over loads
        vals, name = u.bar_values()
        assert len(vals) == u.n_bars and "stress ratio" in name and np.all(vals >= 0)
    # the neighbour's forces carry the user load: the upper unit's loads (user share plus
    # interface forces, the clamp node's included) are self-equilibrated, and the clamp's
    # reaction is exactly the neighbour's force at that node
    inter = res.units[1].attrs["interface_loads"]
    user = res.units[1].attrs["user_loads"]
    assert np.allclose(inter[:, :3].sum(axis=0) + user[:, :3].sum(axis=0), 0, atol=1e-8 * 200)
    c = up.attrs["clamp_node"]
    assert np.allclose(analyze(up).reactions[c], inter[c], atol=1e-8 * 200)
    # actio = reactio on the shared row
    low_cut = res.units[0].attrs["interface_loads"][:, :3].sum(axis=0)
    assert np.allclose(low_cut + inter[:, :3].sum(axis=0), 0, atol=1e-8 * 200)


def test_side_by_side_units_and_moments_at_the_cut():
    g = _grid()
    idx = np.arange(g.n_nodes).reshape(6, 7)
    left, right = set(idx[:, :4].ravel()), set(idx[:, 3:].ravel())  # share column 3
    units = _split(g, [left, right])
    res = unit_loads(units, [0.0, 0.0, -100.0], load_at="highest", load_axis="y", support_axis="y")
    assert res.report.figures["max_bar_force_rel_error"] < TOL
    # welded joints: moments cross the cut too
    m = np.abs(res.units[0].attrs["interface_loads"][:, 3:]).max()
    assert m > 1e-6
    # every unit keeps its own supports (row 0), no clamp
    assert all(u.attrs["clamp_node"] == -1 for u in res.units)
    # cut nodes are fixed for the optimizer and the shares of the user load add up
    total = sum(u.attrs["user_loads"][:, 2].sum() for u in res.units)
    assert total == pytest.approx(-100.0)
    assert len(res.units[0].attrs["fixed_nodes"]) == 6


def test_interface_stiffness_predicts_the_whole_after_a_unit_changes():
    """S is the neighbours' stiffness condensed on the cut DOFs: when one unit changes (nodes
    moved, areas scaled), that unit with S attached and the loads F_frozen + S u0_B carries
    exactly the whole structure's new displacements (neighbours unchanged)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from fabflow.nodes.frame.analysis import solve_frame
    from fabflow.nodes.frame.unit_loads import user_loads

    g = _grid()
    idx = np.arange(g.n_nodes).reshape(6, 7)
    sets = [set(idx[:, :3].ravel()), set(idx[:, 2:5].ravel()), set(idx[:, 4:].ravel())]
    res = unit_loads(_split(g, sets), [0.0, 0.0, -100.0], load_at="highest", load_axis="y",
                     support_axis="y")
    u1 = res.units[1]
    D = np.asarray(u1.attrs["interface_dofs"])
    S = u1.attrs["interface_stiffness"]
    assert len(u1.attrs["cut_nodes"]) == 12 and S.shape == (len(D), len(D))
    assert np.allclose(S, S.T) and np.linalg.eigvalsh(S).min() > -1e-9 * np.abs(S).max()
    u0 = solve_frame(u1).u
    # change the middle unit: interior nodes move by up to 2 mm, straight bars 1.5x thicker
    rng = np.random.default_rng(4)
    inner = np.setdiff1d(np.arange(u1.n_nodes), np.r_[u1.attrs["cut_nodes"],
                                                      np.flatnonzero(u1.support_mask.any(1))])
    P = u1.nodes.copy()
    P[inner] += rng.uniform(-0.002, 0.002, (len(inner), 3))
    u1m = u1.replace(nodes=P, area=np.where(u1.straight, 1.5 * u1.area, u1.area))
    # the whole structure with the changed unit
    asm = assemble_units([res.units[0], u1m, res.units[2]], support="frame", support_axis="y")
    W = asm.frame
    W = W.replace(loads=user_loads(W.nodes, [0.0, 0.0, -100.0], load_at="highest",
                                   load_axis="y"))
    uw = solve_frame(W).u.reshape(-1, 6)[asm.node_map[1]].reshape(-1)
    # the unit alone with the condensed neighbours
    sol = solve_frame(u1m)
    n = 6 * u1m.n_nodes
    K = sol.K + sp.coo_matrix((S.ravel(), (np.repeat(D, len(D)), np.tile(D, len(D)))),
                              shape=(n, n)).tocsr()
    f = u1m.load_vector.reshape(-1).copy()
    f[D] += S @ u0[D]
    free = ~u1m.support_mask.reshape(-1)
    uu = np.zeros(n)
    uu[free] = spla.spsolve(K[free][:, free].tocsc(), f[free])
    assert np.abs(uu - uw).max() < 1e-8 * np.abs(uw).max()
    # ... while the frozen interface forces alone miss the redistribution
    assert np.abs(sol.u - uw).max() > 1e-3 * np.abs(uw).max()


def test_unmatched_bar_ends_are_zipped_by_connectors():
    g = _grid()
    idx = np.arange(g.n_nodes).reshape(6, 7)
    units = _split(g, [set(idx[:3].ravel()), set(idx[3:].ravel())])  # no shared row
    res = unit_loads(units, [0.0, 0.0, -50.0], load_at="highest", load_axis="y", support_axis="y",
                     zip_tol=0.06)
    fig = res.report.figures
    assert fig["merged_nodes"] == 0
    # every chain end of the upper unit's first row has a partner: 2 per chain crossing? the
    # grid's chains run along x, so only chain ends (x = 0 and x = max) are zipped
    assert fig["connectors"] >= 2
    assert fig["max_bar_force_rel_error"] < TOL


def test_frameform_units_on_a_plate_and_node_wrappers():
    fs = plate_stripes(grad=True)
    units, _, _ = dk.decompose(fs, [[0.2, 0.0, 0.15]])
    frames = [ik.initialize(pk.parameterize(u)) for u in units]
    asm = assemble_units(frames)
    assert asm.merged >= 4
    out = unit_loads_node(frames, force=[0.0, 0.0, -300.0])
    assert len(out.units) == 2
    assert out.report.figures["max_bar_force_rel_error"] < TOL
    for u in out.units:
        assert u.loads is not None and u.attrs["design_load_N"] == pytest.approx(300.0)
    whole = assemble_node(out.units)
    assert whole.n_nodes == out.whole.n_nodes
    assert np.allclose(whole.loads, out.whole.loads)
    with pytest.raises(NodeError, match="no unit frames"):
        unit_loads_node([])
    with pytest.raises(NodeError, match="force"):
        unit_loads_node(frames, force=[1.0, 2.0])


def _left_unit() -> Frame:
    """The left one of two side-by-side grid units (sharing column 3) from unit_loads."""
    g = _grid()
    idx = np.arange(g.n_nodes).reshape(6, 7)
    units = _split(g, [set(idx[:, :4].ravel()), set(idx[:, 3:].ravel())])
    res = unit_loads(units, [0.0, 0.0, -100.0], load_at="highest", load_axis="y", support_axis="y")
    return res.units[0]


def test_optimize_keeps_cut_nodes_in_place():
    from fabflow.nodes.frame.optimize import FrameProblem, OptParams

    u = _left_unit()
    prob = FrameProblem(u, OptParams(max_iter=5))
    lb = prob.lb[:3 * u.n_nodes].reshape(-1, 3)
    ub = prob.ub[:3 * u.n_nodes].reshape(-1, 3)
    cut = u.attrs["fixed_nodes"]
    assert np.all(lb[cut] == 0) and np.all(ub[cut] == 0)
    free = np.setdiff1d(np.arange(u.n_nodes), np.r_[cut, np.flatnonzero(u.support_mask.any(1))])
    assert np.all(ub[free] > 0)


def test_interface_rows_jacobian_matches_finite_differences():
    from fabflow.nodes.frame.optimize import FrameProblem, OptParams

    u = _left_unit()
    pr = FrameProblem(u, OptParams(stress_screen=0.9, interface_tol=0.01))
    assert pr.m_iface == len(u.attrs["interface_dofs"]) > 0
    blk = slice(pr.m - pr.m_iface, pr.m)
    # the initial design meets them exactly (Δ = 0), bounds ±interface_tol
    assert np.abs(pr.constraints(pr.z0)[blk]).max() < 1e-9
    assert np.all(pr.cl[blk] == -0.01) and np.all(pr.cu[blk] == 0.01)
    rng = np.random.default_rng(2)
    z = pr.z0.copy()
    movable = pr.ub[:3 * pr.k] > pr.lb[:3 * pr.k]
    z[:3 * pr.k] += rng.uniform(-0.5, 0.5, 3 * pr.k) * movable
    z[3 * pr.k:] = rng.uniform(0.3, 1.0, pr.ns)
    r, c = pr.jacobianstructure()
    J = np.zeros((pr.m, pr.n))
    J[r, c] = pr.jacobian(z)
    # h = 1e-4 (in units of the 1 cm move limit): the rows are S·Δu with S ~ EA/l, so their
    # round-off grows like 1/h below that (measured: 6e-8 at 1e-4, 5e-6 at 1e-6), while the
    # O(h²) truncation stays far below the tolerance
    h = 1e-4
    fd = np.array([(pr.constraints(z + h * e)[blk] - pr.constraints(z - h * e)[blk]) / (2 * h)
                   for e in np.eye(pr.n)]).T
    assert np.abs(fd).max() > 1e-3  # the rows do depend on the design
    assert np.abs(J[blk] - fd).max() < 1e-6 * np.abs(fd).max()
    # off: no rows
    assert FrameProblem(u, OptParams(interface_tol=0.0)).m_iface == 0
