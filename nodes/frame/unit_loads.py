"""Global to local (FrameForm II, ``frame.unit_loads``): assemble the whole structure from its unit
frames, analyse it under the user's load, and hand every unit the forces and moments its
neighbours exert on it along the cuts, so that the units can be optimized independently (and in
parallel: the result is a ``list[Frame]`` that list-mapped nodes run over).

Assembly. FrameForm I's zipper parameterizations make the continuous bars of neighbouring units
end at the same points of a cut, so bar ends of neighbouring units coincide: nodes of different
units closer than ``merge_tol`` (default 1 mm) become one node of the whole structure at their
mean position, and the handed-over unit frames are snapped to it (the stool's cut nodes coincide
to round-off, the table's within about 1e-6 m), so units and whole agree exactly. Where a chain end
on a cut has no partner within ``merge_tol`` (the zipper did not line the bars up), it is joined
to the nearest chain end of another unit within ``zip_tol`` by a *connector* bar (kind
continuous, the continuous bar's diameter: the weld that continues the bar across the cut) in
the global model only; the connector's force then acts on the unit's own end node. Both cases are
reported (``figures['merged_nodes']``, ``figures['connectors']``).

Supports of the whole structure: with ``support="frame"`` a node is supported when it is
supported in *every* unit that contains it and lies within ``support_tol`` (3 cm, FrameForm I's
default) of the whole structure's lowest coordinate along ``support_axis`` (FrameForm I supports
the lowest nodes of each unit, so an upper unit of the 2×2 wall "supports" its cut towards the
unit below; that cut is not a support of the wall); otherwise the nodes within
``support_tol`` of the lowest/highest coordinate along ``support_axis`` (e.g. the cantilever
wall's x-minimum side).

Loads: the total force ``force`` spread equally over the nodes within ``load_tol`` of the
highest/lowest coordinate along ``load_axis`` of the whole structure (the stool's top ring).

Hand-over. With ``u`` the displacements of the whole structure, the load handed to unit U at
each of its nodes n is the sum of U's own element end forces there, ``g_U(n) = Σ_{e∈U} K_e u_e``
(global axes). At nodes inside U this is the user load; at a cut node it is the unit's share of
the user load (split equally among the units sharing the node) plus the force the neighbours
exert (``attrs['interface_loads']``). Supports of each unit: its nodes that are supports of the
whole structure (all 6 DOF as given). Because ``u`` restricted to U then satisfies U's own
equilibrium equations with these supports, U analysed alone reproduces the whole structure's bar
forces exactly (up to round-off). A unit without any support of the whole structure (upper units
of a stacked decomposition) is clamped at ONE cut node, the one nearest the support side
(towards the neighbour below): the unit's loads elsewhere plus the neighbour's force at that node
are in equilibrium, so this statically determinate clamp carries exactly the neighbour's force
there (``attrs['interface_loads']`` at the clamp; the difference is checked,
``figures['max_clamp_reaction_N']``) and the bar forces are again exact; only a rigid-body
motion separates the unit's displacements from the whole structure's. Weak springs were not
used: they would perturb the forces by their stiffness.

Cut nodes are listed in ``attrs['cut_nodes']`` and also in ``attrs['fixed_nodes']``, which
``frame.optimize`` keeps in place, so the optimized units still meet along the cuts (their
interface forces were computed for those points).

Interface stiffness. Frozen interface forces stay right only while the cut nodes move as they
did: when every unit, under its frozen loads, keeps the displacements and rotations of its cut
nodes, the units' fields fit together and are the whole structure's solution (equilibrium and
compatibility hold, and the solution is unique). What a mismatch ``Δ = u_B − u⁰_B`` costs is
the force the neighbours answer it with, ``S Δ``, with ``S`` the neighbours' stiffness condensed
on the unit's (free) cut DOFs B (Schur complement, the rest R of the structure eliminated):
``S = K_N,BB − K_N,BR K_RR⁻¹ K_N,RB`` (``K_N`` the stiffness of the other units' bars). Each
unit carries ``attrs['interface_dofs']`` (local DOF indices 6·node + component) and
``attrs['interface_stiffness']`` (S, N/m, N, N·m/rad); ``frame.optimize`` bounds ``S Δ``
relative to the largest interface force (its ``interface_tol``), which keeps the reassembled
structure's bar forces close to the ones each unit was optimized for (measured on the stool:
the reassembled collapse load fell 29.6 → 28.9 kN with frozen forces alone and rises to
36.8 kN with the bound; the example tests assert the rise).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from fabflow.nodes.errors import KernelError

from .analysis import analyze, assemble, bar_dofs, solve_frame
from .fabrication import CheckResult
from .strength import coloured
from .types import CONTINUOUS, Frame

__all__ = ["Assembly", "assemble_units", "unit_loads", "UnitLoadsResult", "reassemble",
           "interface_stiffness"]

_AX = {"x": 0, "y": 1, "z": 2}


@dataclasses.dataclass
class Assembly:
    """The whole structure and the maps from unit nodes/bars to it."""

    frame: Frame
    node_map: list  # per unit: (k_u,) global node id of every unit node
    bar_map: list  # per unit: (b_u,) global bar id of every unit bar
    n_connectors: int
    merged: int


def _extreme(P: np.ndarray, axis: str, side: str, tol: float) -> np.ndarray:
    c = P[:, _AX[axis]]
    if side == "highest":
        return c >= c.max() - tol
    return c <= c.min() + tol


def _merge_nodes(units: list[Frame], merge_tol: float):
    """Nodes of different units within merge_tol become one (union-find): the merged
    positions (k, 3), per unit its global node ids, the multiplicity of every global node
    (how many units contain it) and the number of merges."""
    P_all = np.concatenate([u.nodes for u in units])
    owner = np.concatenate([np.full(u.n_nodes, i) for i, u in enumerate(units)])
    offs = np.cumsum([0] + [u.n_nodes for u in units])
    parent = np.arange(len(P_all))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    tree = cKDTree(P_all)
    merged = 0
    for a, b in tree.query_pairs(merge_tol, output_type="ndarray"):
        if owner[a] == owner[b]:
            continue
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
            merged += 1
    roots = np.array([find(i) for i in range(len(P_all))])
    uniq, gid = np.unique(roots, return_inverse=True)
    k = len(uniq)
    P = np.zeros((k, 3))
    cnt = np.bincount(gid, minlength=k)
    np.add.at(P, gid, P_all)
    P /= cnt[:, None]
    node_map = [gid[offs[i]:offs[i + 1]] for i in range(len(units))]
    mult = np.zeros(k, np.int64)
    for nm in node_map:
        mult[np.unique(nm)] += 1
    return P, node_map, mult, merged


def _add_connectors(units, node_map, P, mult, zip_tol, bars, kind, diam, area, chains) -> int:
    """Zipper connectors: chain ends on a cut without a partner within merge_tol joined to the
    nearest lonely chain end of another unit within zip_tol (appended to the bar lists);
    returns how many."""
    ends = []
    for ui, (u, nm) in enumerate(zip(units, node_map, strict=True)):
        for c in u.chains:
            if len(c) < 2:
                continue
            for e in (c[0], c[-1]):
                ends.append((ui, int(nm[e]), float(u.diameter[_chain_bar(u, c, e)])))
    n_conn = 0
    if not ends or len(units) <= 1:
        return n_conn
    E = np.array([e[1] for e in ends])
    EU = np.array([e[0] for e in ends])
    lonely = mult[E] == 1
    if not lonely.any():
        return n_conn
    t = cKDTree(P[E])
    seen = set()
    for i in np.flatnonzero(lonely):
        dist, js = t.query(P[E[i]], k=min(8, len(E)))
        for d, j in zip(np.atleast_1d(dist), np.atleast_1d(js), strict=True):
            if d > zip_tol:
                break
            if EU[j] == EU[i] or not lonely[j] or E[j] == E[i]:
                continue
            key = (min(E[i], E[j]), max(E[i], E[j]))
            if key not in seen:
                seen.add(key)
                bars.append(np.array([key]))
                kind.append(np.array([CONTINUOUS]))
                diam.append(np.array([ends[i][2]]))
                area.append(np.array([np.pi * ends[i][2] ** 2 / 4]))
                chains.append(np.array(key))
                n_conn += 1
            break
    return n_conn


def _whole_supports(units, node_map, P, support, support_axis, support_tol) -> np.ndarray:
    """(k, 6) support mask of the whole structure (see the module docstring)."""
    k = len(P)
    if support == "frame":
        sup = np.ones((k, 6), bool)
        for u, nm in zip(units, node_map, strict=True):
            s = np.ones((k, 6), bool)
            s[nm] = u.support_mask
            sup &= s
        # ... and near the whole structure's lowest side: FrameForm I supports each unit's
        # lowest nodes, which for an upper unit lie along its lower cut, not on the ground
        sup &= _extreme(P, support_axis, "lowest", support_tol)[:, None]
    else:
        sup = np.zeros((k, 6), bool)
        sup[_extreme(P, support_axis, support, support_tol)] = True
    return sup


def assemble_units(units: list[Frame], *, merge_tol: float = 1e-3, zip_tol: float = 0.02,
                   support: str = "frame", support_axis: str = "z",
                   support_tol: float = 0.03) -> Assembly:
    """One frame of the whole structure from unit frames (see the module docstring)."""
    if not units:
        raise KernelError("frame.unit_loads: no unit frames given")
    P, node_map, mult, merged = _merge_nodes(units, merge_tol)
    k = len(P)
    bars, kind, diam, area, chains, bar_map = [], [], [], [], [], []
    nb = 0
    for u, nm in zip(units, node_map, strict=True):
        bars.append(nm[u.bars])
        kind.append(u.bar_kind)
        diam.append(u.diameter)
        area.append(u.area)
        chains += [nm[c] for c in u.chains]
        bar_map.append(np.arange(nb, nb + u.n_bars))
        nb += u.n_bars
    n_conn = _add_connectors(units, node_map, P, mult, zip_tol, bars, kind, diam, area, chains)
    bars = np.concatenate(bars)
    kind = np.concatenate(kind)
    diam = np.concatenate(diam)
    area = np.concatenate(area)
    sup = _whole_supports(units, node_map, P, support, support_axis, support_tol)
    unit = np.full(k, -1, np.int64)
    for ui, nm in enumerate(node_map):
        unit[nm] = np.where(unit[nm] < 0, ui, unit[nm])
    mat = dict(units[0].material)
    whole = Frame(P, bars, kind, chains, diam, area, sup, unit, None, mat,
                  {"multiplicity": mult}, "whole")
    return Assembly(whole, node_map, bar_map, n_conn, merged)


def _chain_bar(u: Frame, c, e) -> int:
    """Index of the kind-0 bar at chain end e."""
    nb = c[1] if e == c[0] else c[-2]
    m = ((u.bars[:, 0] == e) & (u.bars[:, 1] == nb)) | ((u.bars[:, 0] == nb) & (u.bars[:, 1] == e))
    idx = np.flatnonzero(m)
    return int(idx[0]) if idx.size else 0


def user_loads(P: np.ndarray, force, *, load_at: str = "highest", load_axis: str = "z",
               load_tol: float = 0.01) -> np.ndarray:
    f = np.asarray(force, float).reshape(-1)
    if f.shape != (3,):
        raise KernelError(f"frame.unit_loads: force must be [fx, fy, fz] in newtons, got {force!r}")
    sel = _extreme(P, load_axis, load_at, load_tol)
    L = np.zeros((len(P), 6))
    L[sel, :3] = f / sel.sum()
    return L


@dataclasses.dataclass
class UnitLoadsResult:
    units: list
    whole: Frame
    report: CheckResult


def _unit_supports(ui, u, nm, asm, W, support, support_axis):
    """Unit ui's cut nodes (shared with other units or ending at a zipper connector), its
    supports (those of the whole structure) and its clamp node (-1: none; else the cut node
    nearest the support side, for a unit without supports)."""
    cut = asm.frame.attrs["multiplicity"][nm] > 1
    # zipper connectors also make an end node a cut node
    conn = np.zeros(u.n_nodes, bool)
    if asm.n_connectors:
        cb = W.bars[-asm.n_connectors:]
        conn = np.isin(nm, cb.ravel())
    cut = cut | conn
    sup = W.support_mask[nm].copy()
    clamp = -1
    if not sup.any():
        cand = np.flatnonzero(cut)
        if cand.size == 0:
            raise KernelError(f"frame.unit_loads: unit {ui} has no supports and no cut nodes: "
                              "it is not connected to the rest of the structure")
        ax = _AX[support_axis]
        c = u.nodes[cand, ax]
        clamp = int(cand[np.argmax(c)] if support == "highest" else cand[np.argmin(c)])
        sup[clamp] = True
    return cut, sup, clamp


def _hand_over(ui, u, nm, bm, asm, W, res, sol, fg, F, force, support, support_axis):
    """Unit ui's frame with its handed-over loads and supports (see the module docstring),
    its row of the report and the clamp's reaction residual (0 without a clamp)."""
    mult = asm.frame.attrs["multiplicity"]
    gfree = ~W.support_mask.reshape(-1)
    ku = u.n_nodes
    g = np.zeros((ku, 6))
    # local node index of every global node of this unit
    loc = {int(n): i for i, n in enumerate(nm)}
    ub = W.bars[bm]
    li = np.array([[loc[int(a)], loc[int(b)]] for a, b in ub]).reshape(-1, 2)
    np.add.at(g, li[:, 0], fg[bm, :6])
    np.add.at(g, li[:, 1], fg[bm, 6:])
    share = F[nm] / mult[nm][:, None]
    cut, sup, clamp = _unit_supports(ui, u, nm, asm, W, support, support_axis)
    loads = np.where(sup, share, g)
    interface = np.where(cut[:, None] & (~sup | (np.arange(ku) == clamp)[:, None]),
                         g - share, 0.0)
    # check: the unit alone reproduces the whole structure's bar forces
    # node positions snapped to the merged ones (moves of at most merge_tol)
    snap = float(np.linalg.norm(W.nodes[nm] - u.nodes, axis=1).max())
    uf = u.replace(nodes=W.nodes[nm], loads=loads, supports=sup)
    ra = analyze(uf)
    fw = res.axial_force[bm]
    scale = max(float(np.abs(res.axial_force).max()), 1e-300)
    err = float(np.abs(ra.axial_force - fw).max() / scale)
    rc = 0.0
    if clamp >= 0:
        # the clamp carries exactly the neighbour's force at that node, nothing more
        rc = float(np.abs(ra.reactions[clamp] - interface[clamp]).max())
    iface_dofs, S = interface_stiffness(sol.K, sol.K1, sol.K2, W.area, W.bars, bm, nm, cut,
                                        gfree)
    col = dict(u.attrs)
    for key in ("bar_values", "bar_values_name", "violations", "interface_dofs",
                "interface_stiffness"):
        col.pop(key, None)
    # node lists as plain lists (JSON-friendly in the written files)
    col.update({"cut_nodes": np.flatnonzero(cut).tolist(),
                "fixed_nodes": np.flatnonzero(cut).tolist(),
                "interface_loads": interface, "user_loads": share,
                "interface_dofs": iface_dofs.tolist(), "interface_stiffness": S,
                "clamp_node": clamp, "global_nodes": nm,
                "bar_force_error": err,
                "design_load_N": float(np.linalg.norm(np.asarray(force, float)))})
    row = {"unit": ui, "name": u.name, "cut_nodes": int(cut.sum()),
           "supports": int(sup.any(axis=1).sum()), "clamped_cut_node": clamp,
           "user_force_N": [float(x) for x in share[:, :3].sum(axis=0)],
           "interface_force_N": [float(x) for x in interface[:, :3].sum(axis=0)],
           "max_interface_force_N": float(np.linalg.norm(interface[:, :3], axis=1).max()
                                          if cut.any() else 0.0),
           "bar_force_rel_error": err, "snap_m": snap}
    # pictures: the unit's bars by their stress ratio under the loads handed over here
    return coloured(uf.replace(attrs=col)), row, rc


def _unit_table(per_unit) -> list:
    table = [["unit", "cut nodes", "supports", "user force (N)", "interface force (N)",
              "bar-force error"]]
    for p in per_unit:
        table.append([p["unit"], p["cut_nodes"], p["supports"],
                      "(" + ", ".join(f"{x:.1f}" for x in p["user_force_N"]) + ")",
                      "(" + ", ".join(f"{x:.1f}" for x in p["interface_force_N"]) + ")",
                      f"{p['bar_force_rel_error']:.2e}"])
    return table


def unit_loads(units: list[Frame], force=(0.0, 0.0, -1500.0), *, load_at: str = "highest",
               load_axis: str = "z", load_tol: float = 0.01, support: str = "frame",
               support_axis: str = "z", support_tol: float = 0.03, merge_tol: float = 1e-3,
               zip_tol: float = 0.02) -> UnitLoadsResult:
    asm = assemble_units(units, merge_tol=merge_tol, zip_tol=zip_tol, support=support,
                         support_axis=support_axis, support_tol=support_tol)
    W = asm.frame
    F = user_loads(W.nodes, force, load_at=load_at, load_axis=load_axis, load_tol=load_tol)
    W = W.replace(loads=F)
    if not W.support_mask.any():
        raise KernelError("frame.unit_loads: the whole structure has no supports (no node is "
                          "supported in every unit containing it); set support to lowest/highest "
                          "with support_axis, or give the units supports")
    sol = solve_frame(W)  # raises a KernelError naming a mechanism
    res = analyze(W)
    W = res.frame.replace(attrs={**res.frame.attrs,
                                 "multiplicity": asm.frame.attrs["multiplicity"]})
    # element end forces in global axes, per bar (b, 12)
    dofs = bar_dofs(W.bars)
    ae = W.area
    Ke = ae[:, None, None] * sol.K1 + (ae**2)[:, None, None] * sol.K2
    fg = np.einsum("bij,bj->bi", Ke, sol.u[dofs])
    out = []
    max_clamp = 0.0
    figs = {"units": len(units), "nodes_whole": W.n_nodes, "bars_whole": W.n_bars,
            "merged_nodes": int(asm.merged), "connectors": int(asm.n_connectors),
            "force_N": [float(x) for x in np.asarray(force, float)],
            "loaded_nodes": int(np.any(F[:, :3] != 0, axis=1).sum()),
            "compliance_whole": float(res.compliance),
            "max_stress_ratio_whole": float(np.abs(res.axial_stress).max()
                                            / W.material["sigma_yield"]),
            "per_unit": []}
    for ui, (u, nm, bm) in enumerate(zip(units, asm.node_map, asm.bar_map, strict=True)):
        uf, row, rc = _hand_over(ui, u, nm, bm, asm, W, res, sol, fg, F, force, support,
                                 support_axis)
        max_clamp = max(max_clamp, rc)
        out.append(uf)
        figs["per_unit"].append(row)
    figs["max_bar_force_rel_error"] = max(p["bar_force_rel_error"] for p in figs["per_unit"])
    figs["max_clamp_reaction_N"] = max_clamp
    rep = CheckResult(title="frame.unit_loads", figures=figs, checks={},
                      table=_unit_table(figs["per_unit"]))
    return UnitLoadsResult(out, W, rep)


def interface_stiffness(K: sp.spmatrix, K1: np.ndarray, K2: np.ndarray, area: np.ndarray,
                        bars: np.ndarray, unit_bars: np.ndarray, unit_nodes: np.ndarray,
                        cut: np.ndarray, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local DOFs (6·node + component) of a unit's cut nodes that are free in the whole
    structure, and the other units' stiffness condensed on them (dense, SI units).

    K: whole stiffness (6k, 6k); K1, K2, area, bars: the whole structure's element data;
    unit_bars/unit_nodes: the unit's global bar and node ids; cut: (k_u,) bool cut nodes;
    free: (6k,) bool free DOFs of the whole structure."""
    import scipy.sparse.linalg as spla

    k = K.shape[0] // 6
    gc = unit_nodes[cut]
    lc = np.flatnonzero(cut)
    B = (6 * gc[:, None] + np.arange(6)).reshape(-1)
    Bl = (6 * lc[:, None] + np.arange(6)).reshape(-1)
    keep = free[B]
    B, Bl = B[keep], Bl[keep]
    if B.size == 0:
        return Bl, np.zeros((0, 0))
    inside = np.zeros(k, bool)
    inside[unit_nodes] = True
    R = (6 * np.flatnonzero(~inside)[:, None] + np.arange(6)).reshape(-1)
    R = R[free[R]]
    others = np.setdiff1d(np.arange(len(bars)), unit_bars)
    Ke = area[others, None, None] * K1[others] + (area[others] ** 2)[:, None, None] * K2[others]
    KN = assemble(Ke, bars[others], k).tocsr()
    S = KN[B][:, B].toarray()
    if R.size:
        KBR = KN[B][:, R].toarray()
        X = spla.splu(K[R][:, R].tocsc()).solve(np.ascontiguousarray(KBR.T))
        S = S - KBR @ X
    return Bl, 0.5 * (S + S.T)


def reassemble(units: list[Frame], whole_loads_from: Frame | None = None, *,
               merge_tol: float = 1e-3, zip_tol: float = 0.02, support: str = "frame",
               support_axis: str = "z", support_tol: float = 0.03) -> Frame:
    """The whole structure from (optimized) units, with the user loads of ``unit_loads``
    (``attrs['user_loads']``, summed over the units sharing a node)."""
    asm = assemble_units(units, merge_tol=merge_tol, zip_tol=zip_tol, support=support,
                         support_axis=support_axis, support_tol=support_tol)
    W = asm.frame
    L = np.zeros((W.n_nodes, 6))
    for u, nm in zip(units, asm.node_map, strict=True):
        ul = u.attrs.get("user_loads")
        if ul is not None:
            np.add.at(L, nm, np.asarray(ul, float))
    sup = W.support_mask
    if not sup.any():
        raise KernelError("the reassembled structure has no supports")
    return W.replace(loads=L)
