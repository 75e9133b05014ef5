"""Topology by the optimization on the whole structure (issue #13, "topology as in the
thesis"): which straight bars a decomposed structure does not need is decided on the
reassembled whole, not unit by unit.

Why not per unit: ``frame.optimize``'s area stage on a unit works under its handed-over
(frozen) interface forces and with the interface rows, which bound the force the neighbours
would answer a change of the unit's cut displacements with (1 % of the largest interface
force). Thinning any straight bar changes those displacements, so on the stool the rows
held every straight bar at a_max (unit 0: 15 of 84 interface rows at their bound, multipliers
up to 0.87, the stress rows' KS value −0.54, far from active) and the optimizer removed 0 bars.
Without the interface rows a unit knows nothing of its neighbours' need of it.

Here IPOPT runs on the straight-bar areas of ALL units at once, on the whole structure
(:func:`unit_loads.assemble_units`, the user's load on it), the nodes fixed at their
positions (``FrameProblem.fix_nodes``; the fabrication rows are then constants and are left
out), with the thesis's objective (strength to weight,
``w_sparse`` · the approximate L0 term with γ), the whole's combined stress rows (von Mises
with bending, member buckling; global buckling where it could matter) at the required
factor, in vanishing form: every straight bar has its own rows (a/a_max)·g ≤ 0, the KS row
aggregates the continuous bars (:class:`_AreaProblem`: with the straight bars in the KS row
passes 1 and 2 ended at their iteration cap, infeasible). A bar's upper bound is its
own area (units may have different diameters after ``frame.size_rebar``). Then, as in
``frame.optimize``'s finalize: the bars below ``area_threshold`` of their own area are removed
(never cutting a part loose, :func:`optimize.keep_connected`) and the fewest of them are put
back, thickest first, with which the whole's governing collapse factor
(:func:`collapse.collapse_load`) reaches the required one (:func:`optimize._restore_strength`:
the kept bars go back to their full section, and the relaxed design's thin bars then carry
less than in the relaxation). The kept bars keep their sections.

That is one *pass*. The relaxed design of a pass is judged with every other bar thin; once
bars are gone the remaining ones are ranked differently, so the next pass runs IPOPT again on
the kept bars (from their full sections), until a pass removes nothing or ``passes`` are done.
Every pass's decision is checked on the real (full-section) whole, so even a pass whose IPOPT
run ended at its iteration cap could only remove bars the whole does not need.

Reproducible: the same units give the same bits (one process or several; OpenBLAS on one
thread for the whole step; the global buckling row's :func:`buckling.buckling_eigen` starts
ARPACK from a fixed vector).
Measured on the stool (issue #13): before, passes 1-2 stopped at their cap, and their designs
changed with any change in the last digits: the constant fabrication rows in the KKT system
(left out since) gave 7 + 2 bars in passes 1-2 instead of 10 + 3; with stress_screen 0.5 a
start perturbed by 1e-12 removed 4 bars in pass 2 instead of 0, and four runs in one process
gave four designs (pass 2 had the global buckling row, whose ARPACK start was random).

``required`` is the safety factor when the whole holds it before, else the whole's own
factor (the step never weakens a frame that is already short), as in :mod:`prune`.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from fabflow.nodes.errors import KernelError

from .analysis import bar_dofs
from .collapse import collapse_load
from .fabrication import FabConstraints
from .optimize import (
    FrameProblem,
    OptParams,
    _restore_strength,
    blas_threads,
    keep_connected,
)
from .prune import BarRemoval, drop_bars
from .types import Frame
from .unit_loads import assemble_units, user_loads

__all__ = ["WholeTopology", "whole_topology"]


@dataclasses.dataclass
class WholeTopology(BarRemoval):
    """frame.topology's result (attrs['topology_removed_bars'] of each unit: the removed bars'
    end nodes; candidates: the whole's straight bars); passes: per pass IPOPT's status,
    iterations, time, the bars removed and the factor; time_s: the whole step; relaxed: per
    pass IPOPT's areas (m²) of that pass's straight bars, in the whole's bar order."""

    passes: list[dict]
    time_s: float
    relaxed: list[np.ndarray] = dataclasses.field(default_factory=list)


def _whole(units: list[Frame], force, load_at, load_axis, support, support_axis):
    asm = assemble_units(units, support=support, support_axis=support_axis)
    W = asm.frame
    return asm, W.replace(loads=user_loads(W.nodes, force, load_at=load_at, load_axis=load_axis))


def _sub(W: Frame, alive: np.ndarray) -> Frame:
    """W with the bars `alive` only (all nodes kept; chains are the continuous bars')."""
    return W.replace(bars=W.bars[alive], bar_kind=W.bar_kind[alive], area=W.area[alive],
                     diameter=W.diameter[alive])


def _factor(f: Frame) -> tuple[float, str]:
    try:
        c = collapse_load(f)
    except (KernelError, ValueError, np.linalg.LinAlgError) as e:
        return -np.inf, f"unstable ({e})"
    return float(c.factor), str(c.mode)


def _connect(W: Frame, ids: np.ndarray, keep: np.ndarray, a: np.ndarray, units: list[Frame],
             asm, alive: np.ndarray) -> np.ndarray:
    """keep (over W's bars, W's bar i being the whole's ids[i]) with bars put back, thickest
    first, until no part is loose: in the whole, and in every unit alone with its own supports
    (frame.unit_loads analyses each unit alone; a part of a unit held only through a
    neighbouring unit would be a mechanism there)."""
    keep = keep_connected(W, keep, a)
    pos = np.full(len(alive), -1, np.int64)
    pos[ids] = np.arange(len(ids))
    for u, bm in zip(units, asm.bar_map, strict=True):
        j = pos[bm]  # position in W of every bar of u (-1: removed before)
        ku = alive[bm].copy()
        ku[j >= 0] = keep[j[j >= 0]]
        au = np.zeros(u.n_bars)
        au[j >= 0] = a[j[j >= 0]]
        ku = keep_connected(u, ku, au)
        keep[j[j >= 0]] = ku[j >= 0]
    return keep


class _AreaProblem(FrameProblem):
    """The area problem of a pass: every straight bar has its own three combined rows in
    vanishing form, (a/a_max)·g ≤ 0, and the KS row aggregates the other bars only (the
    continuous bars below ``stress_screen``; those above it have their own rows as before).

    Why (issue #13, measured on the stool): with the straight bars in the KS row, a bar enters
    it as g + log(t)/ρ (:meth:`FrameProblem._ks_vanish`), which sheds only 0.14 at t = 10⁻³.
    A thin straight bar that its neighbours squeeze (its strain is theirs, its Euler stress
    that of the reference section) has g in the thousands (stool, pass 2: σ_N = −3.4 σ_y,
    N/N_cr = 2.95, amplification 4,400): the KS row was then violated by 1-7,000 at iterates
    with t ≈ 10⁻³ and IPOPT ended passes 1 and 2 at the 80-iteration cap with the row still
    violated by 1.7 (primal infeasibility), 300 iterations did not help. Its own row t·g
    vanishes linearly in t, so the bar can leave; passes 1 and 2 then stop at IPOPT's
    optimum. A straight bar's rows are exactly the KS row's arguments (no bound is dropped:
    the per-bar rows are the stricter form)."""

    def _init_combined_rows(self, sol0):
        cl, cu = super()._init_combined_rows(sol0)
        if self.prm.keep_collapse or self._ks_slack:  # pragma: no cover - not used here
            raise KernelError("frame.topology: the area problem runs without keep_collapse")
        self.crit = np.union1d(self.crit, self.s_idx).astype(np.int64)
        self.m_stress = 3 * len(self.crit) + 1 + int(self.gb_row)
        return (np.r_[cl[:self.m_fab], np.full(self.m_stress, -2e19)],
                np.r_[cu[:self.m_fab], np.zeros(self.m_stress)])

    def _ks_vanish(self, G, t):
        A = super()._ks_vanish(G, t).copy()
        # the bars with their own rows leave the KS row (weight e^(ρ(−10³ − max)) = 0)
        A[self.crit] = -1e3
        return A

    # -- the Jacobian on the area columns only, by forward sensitivities ---------------------
    # The nodes are fixed (fix_nodes) and the fabrication rows left out, so only the ns area
    # columns are nonzero, and with a row per straight bar (m ≈ 3 ns) ns forward solves
    # K du/dz_s = −(dK/dz_s) u are a third of the m adjoint solves of
    # FrameProblem._combined_jacobian, which also fills the 3k node columns.
    def _check_area_only(self) -> None:
        if not (self.fixed_nodes and self.m_fab == 0 and self.m_iface == 0
                and self.m_surf == 0 and self._vanish_on()):  # pragma: no cover - guard
            raise KernelError("frame.topology: the area problem needs fixed nodes, no "
                              "fabrication, interface or surface rows and vanishing rows")

    def _vanish_on(self) -> bool:
        return (not self.prm.fixed_topology) and bool(self.prm.vanishing) and self.ns > 0

    def jacobianstructure(self):
        self._check_area_only()
        return (np.repeat(np.arange(self.m), self.ns),
                np.tile(3 * self.k + np.arange(self.ns), self.m))

    def jacobian(self, z):
        return self.area_jacobian(z).reshape(-1)

    def area_jacobian(self, z) -> np.ndarray:
        """(m, ns) d rows / d z over the area variables (the same derivatives as
        FrameProblem._combined_jacobian's area columns)."""
        self._check_area_only()
        st = self._solve(z)
        q, _, _, dA, dU = self._combined_state(st)
        G = self._combined_g(np.real(q))
        t = self._vanish(st)
        s, ns, am = self.s_idx, self.ns, self.a_max
        dofs = bar_dofs(self.frame.bars)
        _, dKa = self._dK(st)
        ue = st["sol"].u[dofs]
        va = np.einsum("sij,sj->si", dKa[s], ue[s])  # (dK/da_s) u on bar s's 12 DOFs
        R = np.zeros((6 * self.k, ns))
        np.add.at(R, (dofs[s], np.arange(ns)[:, None]), -va * am)
        D = st["sol"].solve(R)  # (6k, ns): du/dz_s
        dq = np.einsum("bcj,bjs->bcs", dU * self.lf, D[dofs])  # (b, 3, ns) through u
        dq[s, :, np.arange(ns)] += dA[s] * am  # each straight bar's own analysed area
        c = self.crit
        pos = np.full(self.nb, -1, np.int64)
        pos[s] = np.arange(ns)
        Jc = t[c, None, None] * dq[c]  # d(t g) = t dg + g dt, dt/dz = 1 for the own area
        ic = np.flatnonzero(pos[c] >= 0)
        Jc[ic, :, pos[c[ic]]] += G[c[ic]]
        p = self._ks_rows(self._ks_vanish(G, t))[1]
        ks = np.einsum("bc,bcs->s", p, dq) + p[s].sum(axis=1) / (
            self.prm.ks_rho * np.maximum(t[s], 1e-300))
        rows = [Jc[:, 0], Jc[:, 1], Jc[:, 2], ks[None]]
        if self.gb_row:
            rows.append(self.lf * self._mu_grad(st)[None, 3 * self.k:])
        return np.concatenate(rows)


def _drop_fabrication_rows(prob: FrameProblem) -> None:
    """The nodes are fixed, so the fabrication rows are constants, which fix_nodes bounds at
    no less than their start values: they cannot bind. Leave them out of the NLP. On the
    wall of frameform_wall_topology.yaml (2017 bars) they were 13,787 of 13,788 rows, and
    IPOPT spent more than 10 min in MUMPS factorizations of that KKT system; without them
    80 iterations take 32 s."""
    mf = prob.m_fab
    prob.fab = FabConstraints(prob.frame, prob.prm.fab, pairs=np.zeros((0, 2), np.int64),
                              include=())
    prob.m_xks = 0
    prob.m_fab = 0
    prob.cl, prob.cu = prob.cl[mf:], prob.cu[mf:]
    prob.m -= mf
    prob.__dict__.pop("_fixed_cache", None)
    prob._init_jacobian_structure()


def _area_pass(W: Frame, prm: OptParams, cancel,
               connect) -> tuple[np.ndarray, dict, np.ndarray]:
    """One pass on W: IPOPT on the straight-bar areas (nodes fixed), threshold, ``connect``
    (keep, a) -> keep (no part cut loose), restore. Returns the kept bars (b,), the pass's
    figures and IPOPT's areas of W's straight bars."""
    t0 = time.perf_counter()
    prob = _AreaProblem(W, prm)
    prob.fix_nodes()
    _drop_fabrication_rows(prob)
    nn = 3 * prob.k
    # a bar's area may not grow past its own section (units of different diameters)
    own = prob.z0[nn:].copy()
    prob.ub[nn:] = own
    prob.extra_options.update({"acceptable_tol": float(prm.areas_acceptable_tol),
                               "acceptable_iter": 5})
    z, info = prob.solve(prob.z0, cancel)
    status = int(info["status"])
    msg = info["status_msg"].decode() if isinstance(info["status_msg"], bytes) \
        else str(info["status_msg"])
    if not np.all(np.isfinite(z)):
        z = prob.last_feasible if prob.last_feasible is not None else prob.z0
    P, a = prob.design(z)
    s = prob.s_idx
    keep = np.ones(W.n_bars, bool)
    keep[s] = z[nn:] >= prm.area_threshold * own
    keep = connect(keep, a)
    if not keep.all():
        keep = _restore_strength(prob, P, W.area.copy(), W.diameter.copy(), keep, a)
    hist = prob.history
    fig = {"ipopt_status": status, "ipopt_message": msg, "ipopt_iterations": len(hist),
           "time_s": time.perf_counter() - t0,
           "kkt_dual_inf": float(hist[-1]["inf_du"]) if hist else float("nan"),
           "kkt_constr_viol": float(hist[-1]["inf_pr"]) if hist else float("nan"),
           "straight_before": int(prob.ns), "below_threshold": int(
               np.sum(z[nn:] < prm.area_threshold * own)),
           "removed": int((~keep).sum()), "load_factor": float(prob.lf)}
    return keep, fig, a[s]


def whole_topology(units: list[Frame], *, force=(0.0, 0.0, -1500.0), load_at: str = "highest",
                   load_axis: str = "z", support: str = "frame", support_axis: str = "z",
                   safety_factor: float = 1.5, params: OptParams | None = None,
                   passes: int = 3, cancel=None, progress=None) -> WholeTopology:
    """Remove the straight bars the whole structure does not need by IPOPT on all units'
    straight-bar areas on the reassembled whole (see the module docstring). ``params``: the
    objective's weights (w_sparse, gamma, alpha, ...), area_threshold, max_iter per pass,
    areas_acceptable_tol, stress_screen; the rows' load factor, topology and interface
    settings are set here."""
    units = list(units)
    if not units:
        raise KernelError("frame.topology: no unit frames given")
    if passes < 1:
        raise KernelError(f"frame.topology: passes must be at least 1, got {passes}")
    # every analysis of the step (the collapse factors too, not only IPOPT's passes) with
    # OpenBLAS on one thread: a threaded reduction sums in another order
    with blas_threads(1):
        return _whole_topology(units, force, load_at, load_axis, support, support_axis,
                               safety_factor, params, passes, cancel, progress)


def _whole_topology(units, force, load_at, load_axis, support, support_axis, safety_factor,
                    params, passes, cancel, progress) -> WholeTopology:
    t0 = time.perf_counter()
    asm, W0 = _whole(units, force, load_at, load_axis, support, support_axis)
    lam0, mode0 = _factor(W0)
    if not np.isfinite(lam0) or lam0 <= 0:
        raise KernelError(f"frame.topology: the whole structure cannot be analysed ({mode0})")
    required = float(safety_factor) if lam0 >= safety_factor else lam0
    prm = dataclasses.replace(params or OptParams(), fixed_topology=False, staged=False,
                              load_factor=required, keep_collapse=False, whole_target=0.0,
                              interface_tol=0.0, stress=True, outer_iterations=1)
    alive = np.ones(W0.n_bars, bool)
    figs: list[dict] = []
    relaxed: list[np.ndarray] = []
    for i in range(int(passes)):
        if cancel is not None and cancel():
            break
        ids = np.flatnonzero(alive)
        W = _sub(W0, alive)
        if not W.straight.any():
            break
        keep, fig, relaxed_i = _area_pass(W, prm, cancel,
                                          lambda kp, a, W=W, ids=ids: _connect(
                                              W, ids, kp, a, units, asm, alive))
        relaxed.append(relaxed_i)
        alive[ids[~keep]] = False
        fig["pass"] = i
        fig["factor"], fig["mode"] = _factor(_sub(W0, alive))
        figs.append(fig)
        if progress:
            progress((i + 1) / passes)
        if fig["removed"] == 0:
            break
    out = []
    for u, bm in zip(units, asm.bar_map, strict=True):
        out.append(drop_bars(u, np.flatnonzero(~alive[bm]), key="topology_removed_bars"))
    removed = [u.n_bars - o.n_bars for u, o in zip(units, out, strict=True)]
    # (a bar a unit alone needs to hold a part stays in that unit: drop_bars)
    lam, mode = _factor(_whole(out, force, load_at, load_axis, support, support_axis)[1])
    return WholeTopology(out, removed, int(W0.straight.sum()), required, lam0, mode0, lam, mode,
                         float(sum(u.weight() for u in units)),
                         float(sum(u.weight() for u in out)), figs,
                         time.perf_counter() - t0, relaxed)
