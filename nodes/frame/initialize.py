"""FrameForm step 4 (``frame.initialize``): an initial frame per unit from its parameterizations.

1. Continuous bars: isolines of ``u`` at ``k/n_u``, k = 0..n_u (the first and last run along the
   Dirichlet segments, at ``u = 10⁻⁶`` from them).
2. Branching continuous bars: between two neighbouring bars at levels a < b, the isoline at
   ``(a + b)/2`` is kept where the two bars are farther apart than ``branch_factor`` (1.3) times
   the local target spacing ``1/ν_c`` from the stress (so the frame follows the stress density
   along the bars too, which one 0/1 parameterization cannot), clipped to
   ``[2.2 straight_min, branch_gap]`` (branch_gap default: the continuous-bar spacing target's
   upper end): both halves stay above the process minimum;
   pieces shorter than ``min_branch`` (straight_max) are dropped; repeated on the finer
   dyadic levels up to ``branch_depth`` times. A branching bar starts and ends at its branch
   points, where the gap crosses ``branch_gap``, and is welded to its neighbours like any
   other bar.
3. Straight bars: along isolines of ``v`` at ``(j + ¼)/n_v`` (phase 0) and ``(j + ¾)/n_v``
   (phase 1). On every such isoline the continuous bars it crosses, sorted by their u level, are
   neighbours; each consecutive pair gives a candidate straight bar, whose ends are then moved
   to the points of both bars nearest the candidate's midpoint (so the bar meets both bars at
   about a right angle, which the insertion-angle rules want).
4. Staggering: gaps are processed from the lowest; each gap takes the phase whose candidates
   keep the larger distance (along the shared bar) from the nodes already placed there, so
   consecutive gaps alternate and no two straight bars meet a continuous bar at one point.
   A candidate is accepted when its length lies in [straight_min, straight_max] and both ends
   are at least ``node_gap`` (default 1.1 × cont_min) from every node already on those bars.
5. Chains: each continuous bar's nodes are its straight-bar ends (in order along the bar), its
   two end points (welds keep node_gap from them, so that the ends on a cut stay where the
   neighbouring unit's bars end) and extra bend nodes where
   a segment would be longer than ``max_segment`` or the bar turns by more than
   ``bend_target`` degrees (never closer than node_gap), so the chords follow the surface and
   the bends at weld nodes stay small enough for the insertion-angle rules.
6. Supports: nodes within ``support_tol`` of the unit's lowest node (z). Optional loads: a total
   force spread equally over the nodes within support_tol of the highest node.

7. Feed direction and welds: every continuous bar is oriented (its feed direction) so that
   the asymmetric insertion rules (lean back ≤ 15°, forward ≤ 8°) are violated least; where a
   straight bar still violates them, its ends slide along their bars by up to ``slide``
   (12 mm) to the best position (node_gap kept).

Continuous bars are isolines of one function, so they never cross; straight bars of one gap
are ordered along v, so they never cross either. The result is checked with the shared
fabrication rules (:mod:`.fabrication`); the violating bars are stored in
``attrs['violations']`` so the frame's picture highlights them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from fabflow.nodes.field import isolines as ik

from .fabrication import FabParams, check_report
from .parameterize import UnitParameterization
from .types import Frame, default_material

__all__ = ["InitParams", "initialize", "Bar"]


@dataclasses.dataclass(frozen=True)
class InitParams:
    straight_min: float = 0.028
    straight_max: float = 0.105
    cont_min: float = 0.015
    node_gap: float | None = None  # default 1.1 × cont_min
    branching: bool = True
    branch_gap: float | None = None  # default the continuous spacing target's upper end
    branch_depth: int = 3
    branch_factor: float = 1.3  # branch where the gap exceeds this many target spacings
    min_branch: float | None = None  # default straight_max
    max_segment: float = 0.06
    bend_target: float = 10.0  # degrees of turning per segment before a bend node is added
    alpha_back: float = 98.0
    alpha_forw: float = 105.0
    slide: float = 0.012  # how far weld points may slide along their bars (insertion angles)
    support_tol: float = 0.03
    diameter: float = 4.5e-3
    straight_diameter: float | None = None


@dataclasses.dataclass
class Bar:
    """A continuous bar: polyline P (k, 3), arc length s (k,), v along it (k,), level u."""

    P: np.ndarray
    s: np.ndarray
    v: np.ndarray
    level: float
    branch: bool = False
    closed: bool = False

    def point(self, t):
        t = np.clip(np.asarray(t, float), 0, self.s[-1])
        i = np.clip(np.searchsorted(self.s, t, side="right") - 1, 0, len(self.s) - 2)
        w = (t - self.s[i]) / np.maximum(self.s[i + 1] - self.s[i], 1e-300)
        return self.P[i] + w[..., None] * (self.P[i + 1] - self.P[i])

    def closest(self, q):
        """Arc-length position and point of the bar nearest q."""
        A, B = self.P[:-1], self.P[1:]
        d = B - A
        t = np.clip(np.einsum("ij,ij->i", q - A, d) / np.maximum(np.einsum("ij,ij->i", d, d),
                                                                  1e-300), 0, 1)
        C = A + t[:, None] * d
        k = int(np.argmin(np.linalg.norm(C - q, axis=1)))
        return float(self.s[k] + t[k] * (self.s[k + 1] - self.s[k])), C[k]

    def crossings(self, c):
        """Arc-length positions where v = c."""
        a, b = self.v[:-1] - c, self.v[1:] - c
        idx = np.flatnonzero((a <= 0) & (b > 0) | (a > 0) & (b <= 0))
        w = a[idx] / np.where(a[idx] - b[idx] != 0, a[idx] - b[idx], 1.0)
        return self.s[idx] + w * (self.s[idx + 1] - self.s[idx])


def _bar_from_isoline(ln, F, v, level, branch=False, keep=None):
    P = ln.points
    vals = np.einsum("ij,ij->i", ln.bary, v[F[ln.faces]])
    if ln.closed:
        P = np.vstack([P, P[:1]])
        vals = np.r_[vals, vals[:1]]
    if keep is not None:
        P, vals = P[keep], vals[keep]
    if len(P) < 2:
        return None
    s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    if s[-1] <= 0:
        return None
    return Bar(P, s, vals, float(level), branch, bool(ln.closed and keep is None))


def _resample(bar: Bar, h: float) -> np.ndarray:
    n = max(int(np.ceil(bar.s[-1] / h)), 1)
    return bar.point(np.linspace(0, bar.s[-1], n + 1))


def continuous_bars(par: UnitParameterization, prm: InitParams, cont_max: float):
    """Base and branching continuous bars of a unit."""
    V, F = par.mesh.vertices, par.mesh.faces
    u, v = par.u, par.v
    N = par.n_u
    eps = 1e-6
    lv = np.arange(N + 1) / N
    bars: list[Bar] = []
    for ell in lv:
        for ln in ik.scalar_isolines(V, F, u, [float(np.clip(ell, eps, 1 - eps))]):
            b = _bar_from_isoline(ln, F, v, ell)
            if b is not None and b.s[-1] > prm.straight_min:
                bars.append(b)
    n_branch = 0
    if prm.branching:
        gap = prm.branch_gap or cont_max
        min_len = prm.min_branch if prm.min_branch is not None else prm.straight_max
        h = 0.25 * prm.straight_min
        step = 1.0 / N
        dens = np.asarray(par.density_cont, float)
        lo_gap = 2.2 * prm.straight_min  # both halves clearly above the process minimum
        for _depth in range(prm.branch_depth):
            step /= 2
            cands = np.arange(step, 1.0, 2 * step)
            new: list[Bar] = []
            for ell in cands:
                lo = [b for b in bars if b.level < ell]
                hi = [b for b in bars if b.level > ell]
                if not lo or not hi:
                    continue
                tlo = cKDTree(np.vstack([_resample(b, h) for b in lo]))
                thi = cKDTree(np.vstack([_resample(b, h) for b in hi]))
                for ln in ik.scalar_isolines(V, F, u, [float(ell)]):
                    P = ln.points
                    g = tlo.query(P)[0] + thi.query(P)[0]
                    nu = np.einsum("ij,ij->i", ln.bary, dens[F[ln.faces]])
                    thr = np.clip(prm.branch_factor / nu, lo_gap, gap)
                    keep = g > thr
                    if not keep.any():
                        continue
                    # runs of kept points
                    idx = np.flatnonzero(keep)
                    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
                    for r in runs:
                        if len(r) < 2:
                            continue
                        b = _bar_from_isoline(ln, F, v, ell, True, keep=r)
                        if b is not None and b.s[-1] >= min_len:
                            new.append(b)
            if not new:
                break
            bars.extend(new)
            n_branch += len(new)
    bars.sort(key=lambda b: b.level)
    return bars, n_branch


def straight_candidates(bars: list[Bar], n_v: int, prm: InitParams):
    """Candidate straight bars per gap: {(lower, upper): {phase: [(c, sA, sB, pA, pB)]}}."""
    out: dict = {}
    levels_c = (np.arange(2 * n_v) + 0.5) / (2 * n_v)
    for j, c in enumerate(levels_c):
        phase = j % 2
        hits = []
        for bi, b in enumerate(bars):
            for s in b.crossings(c):
                hits.append((b.level, bi, float(s)))
        hits.sort()
        for (la, a, sa), (lb, bb, sb) in zip(hits[:-1], hits[1:], strict=True):
            if a == bb or la == lb:
                continue
            pa, pb = bars[a].point(sa), bars[bb].point(sb)
            if np.linalg.norm(pb - pa) > 2.0 * prm.straight_max:
                continue  # not neighbours on the surface (e.g. across a notch)
            m = 0.5 * (pa + pb)
            sa2, pa2 = bars[a].closest(m)
            sb2, pb2 = bars[bb].closest(m)
            out.setdefault((a, bb), {0: [], 1: []})[phase].append((float(c), sa2, sb2, pa2,
                                                                    pb2))
    return out


def _turning_profile(bar: Bar, h: float = 0.005):
    """Cumulative turning angle (rad) of a bar as a function of arc length (sampled every h,
    so mesh-scale kinks do not count)."""
    n = max(int(np.ceil(bar.s[-1] / h)), 2)
    t = np.linspace(0, bar.s[-1], n + 1)
    Q = bar.point(t)
    d = np.diff(Q, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    ang = np.arccos(np.clip(np.einsum("ij,ij->i", d[:-1], d[1:]), -1, 1))
    cum = np.r_[0, np.cumsum(ang)]
    tm = 0.5 * (t[:-1] + t[1:])
    return lambda x: float(np.interp(x, tm, cum))


def orient_chains(P, chains, pairs, alpha_back: float = 98.0, alpha_forw: float = 105.0):
    """Feed direction of every continuous bar: the insertion rules are asymmetric (a straight
    bar may lean back by up to alpha_forw − 90° but forward only by alpha_back − 90°), and a
    chain's orientation only affects the rows of its own nodes, so each chain independently
    takes the orientation with the smaller total violation (ties: as traced)."""
    cb, cf = np.cos(np.radians(alpha_back)), np.cos(np.radians(alpha_forw))
    other = {}
    for a, b in pairs:
        other.setdefault(int(a), []).append(int(b))
        other.setdefault(int(b), []).append(int(a))
    out = []
    for c in chains:
        c = np.asarray(c)
        cost = []
        for cc in (c, c[::-1]):
            tot = 0.0
            for k, i in enumerate(cc):
                for j in other.get(int(i), []):
                    e = P[j] - P[i]
                    e = e / max(np.linalg.norm(e), 1e-300)
                    for nb, cbound in ((k - 1, cb), (k + 1, cf)):
                        if 0 <= nb < len(cc):
                            f = P[cc[nb]] - P[i]
                            f = f / max(np.linalg.norm(f), 1e-300)
                            tot += max(0.0, cbound - float(e @ f))
            cost.append(tot)
        out.append(c if cost[0] <= cost[1] else c[::-1].copy())
    return out


def _insertion_cost(P, i, j, prev, nxt, cb, cf):
    """Violation (cosine units, ≥ 0) of the two insertion rows of straight bar i→j at i."""
    e = P[j] - P[i]
    e = e / max(np.linalg.norm(e), 1e-300)
    c = 0.0
    for nb, bound in ((prev[i], cb), (nxt[i], cf)):
        if nb >= 0:
            f = P[nb] - P[i]
            c += max(0.0, bound - float(e @ f) / max(np.linalg.norm(f), 1e-300))
    return c


class _Clearance:
    """Is a straight bar from bar a to bar b clear of every other continuous bar?"""

    def __init__(self, bars, radius: float, h: float = 0.002) -> None:
        pts, ids = [], []
        for bi, b in enumerate(bars):
            Q = _resample(b, h)
            pts.append(Q)
            ids.append(np.full(len(Q), bi))
        self.ids = np.concatenate(ids)
        self.tree = cKDTree(np.vstack(pts))
        self.r = radius

    def ok(self, pa, pb, a, b) -> bool:
        n = max(int(np.linalg.norm(pb - pa) / 0.002), 2)
        S = pa + np.linspace(0, 1, n + 1)[:, None] * (pb - pa)
        hits = self.tree.query_ball_point(S, self.r)
        for h in hits:
            if h and np.any((self.ids[h] != a) & (self.ids[h] != b)):
                return False
        return True


def slide_welds(P, chains, pairs, bars, node_bar, node_s, prm: InitParams, node_gap: float,
                clear: _Clearance | None = None):
    """Slide the two ends of every straight bar along their continuous bars (by up to
    ``prm.slide`` metres, keeping node_gap to the neighbouring nodes) where that reduces the
    violation of the insertion-angle rules; two greedy sweeps."""
    P = P.copy()
    k = len(P)
    prev = np.full(k, -1, np.int64)
    nxt = np.full(k, -1, np.int64)
    for c in chains:
        prev[c[1:]] = c[:-1]
        nxt[c[:-1]] = c[1:]
    cb, cf = np.cos(np.radians(prm.alpha_back)), np.cos(np.radians(prm.alpha_forw))
    steps = np.linspace(-prm.slide, prm.slide, 7)

    def limits(n):
        lo, hi = 0.0, bars[node_bar[n]].s[-1]
        for nb in (prev[n], nxt[n]):
            if nb >= 0:
                if node_s[nb] < node_s[n]:
                    lo = max(lo, node_s[nb] + node_gap)
                else:
                    hi = min(hi, node_s[nb] - node_gap)
        return lo, hi

    for _sweep in range(2):
        for a, b in pairs:
            def cost(pa, pb, a=a, b=b):
                Q = P
                oa, ob = Q[a].copy(), Q[b].copy()
                Q[a], Q[b] = pa, pb
                c = (_insertion_cost(Q, a, b, prev, nxt, cb, cf)
                     + _insertion_cost(Q, b, a, prev, nxt, cb, cf))
                L = float(np.linalg.norm(pb - pa))
                if not prm.straight_min <= L <= prm.straight_max:
                    c += 10.0
                if clear is not None and not clear.ok(pa, pb, node_bar[a], node_bar[b]):
                    c += 10.0
                Q[a], Q[b] = oa, ob
                return c

            c0 = cost(P[a], P[b])
            if c0 <= 0:
                continue
            la, ha = limits(a)
            lb, hb = limits(b)
            best = (c0, node_s[a], node_s[b])
            for da in steps:
                ta = node_s[a] + da
                if not la <= ta <= ha:
                    continue
                pa = bars[node_bar[a]].point(ta)
                for db in steps:
                    tb = node_s[b] + db
                    if not lb <= tb <= hb:
                        continue
                    c = cost(pa, bars[node_bar[b]].point(tb)) + 1e-3 * (abs(da) + abs(db))
                    if c < best[0] - 1e-9:
                        best = (c, ta, tb)
            if best[1] != node_s[a] or best[2] != node_s[b]:
                node_s[a], node_s[b] = best[1], best[2]
                P[a] = bars[node_bar[a]].point(best[1])
                P[b] = bars[node_bar[b]].point(best[2])
    return P


def _clearance(cands, existing) -> float:
    """Smallest distance (along the lower bar) of candidate ends to its existing nodes."""
    if not cands or not existing:
        return np.inf
    ex = np.asarray(existing)
    return min(float(np.min(np.abs(ex - c[1]))) for c in cands)


def _place_straight_bars(bars, cands, prm: InitParams, node_gap: float):
    """Straight bars between neighbouring continuous bars, lowest pairs first, each candidate
    kept when its length is within the bounds, its ends keep ``node_gap`` from other welds and
    the bar ends, and it passes over no other continuous bar. Returns the weld positions per
    bar, the straight bars (bar a, s on a, bar b, s on b), the skip counts and the clearance
    test."""
    nodes_s: list[list[float]] = [[] for _ in bars]  # weld positions per bar
    straight: list[tuple[int, float, int, float]] = []
    skipped = {"too_short": 0, "too_long": 0, "too_close": 0, "crossing": 0}
    clear = _Clearance(bars, 2.0 * prm.diameter + 0.003)
    order = sorted(cands, key=lambda k: (bars[k[0]].level, bars[k[1]].level))
    for a, b in order:
        ph = cands[(a, b)]

        first = 0 if _clearance(ph[0], nodes_s[a]) >= _clearance(ph[1], nodes_s[a]) else 1
        for _c, sa, sb, pa, pb in ph[first]:
            L = float(np.linalg.norm(pb - pa))
            if L < prm.straight_min:
                skipped["too_short"] += 1
                continue
            if L > prm.straight_max:
                skipped["too_long"] += 1
                continue
            if (nodes_s[a] and np.min(np.abs(np.asarray(nodes_s[a]) - sa)) < node_gap) or \
               (nodes_s[b] and np.min(np.abs(np.asarray(nodes_s[b]) - sb)) < node_gap) or \
               min(sa, bars[a].s[-1] - sa, sb, bars[b].s[-1] - sb) < node_gap:
                # the bar ends are kept as nodes (they meet the neighbouring unit's bars)
                skipped["too_close"] += 1
                continue
            if not clear.ok(pa, pb, a, b):
                skipped["crossing"] += 1  # it would pass over another continuous bar
                continue
            nodes_s[a].append(sa)
            nodes_s[b].append(sb)
            straight.append((a, sa, b, sb))
    return nodes_s, straight, skipped, clear


def _chain_nodes(bars, nodes_s, prm: InitParams, node_gap: float):
    """Node chains of the continuous bars that carry welds: their ends, the welds and bend
    nodes on long or strongly curved segments. Returns the node points, the map (bar, s) ->
    node id and the chains."""
    pts: list[np.ndarray] = []
    key_to_id: dict = {}
    chains = []
    for bi, bar in enumerate(bars):
        welds = sorted(set(nodes_s[bi]))
        if not welds:
            continue  # a bar without straight bars would float: leave it out
        L = bar.s[-1]
        pos = [0.0, *welds, L]
        # bend nodes on long or strongly curved segments
        turn = _turning_profile(bar)
        full = [pos[0]]
        for t in pos[1:]:
            t0 = full[-1]
            k = int(np.ceil((t - t0) / prm.max_segment))
            k = max(k, int(np.ceil((turn(t) - turn(t0)) / np.radians(prm.bend_target))))
            k = min(k, max(int(np.floor((t - t0) / node_gap)), 1))
            if k > 1:
                full.extend(t0 + (t - t0) * np.arange(1, k) / k)
            full.append(t)
        ids = []
        for t in full:
            key = (bi, round(float(t), 12))
            if key not in key_to_id:
                key_to_id[key] = len(pts)
                pts.append(bar.point(t))
            ids.append(key_to_id[key])
        chains.append(np.asarray(ids, np.int64))
    return pts, key_to_id, chains


def _supports_and_loads(P: np.ndarray, load, prm: InitParams):
    """Supports: nodes within support_tol of the lowest; the total force ``load`` spread over
    the nodes within support_tol of the highest."""
    k = len(P)
    zmin, zmax = P[:, 2].min(), P[:, 2].max()
    sup = P[:, 2] <= zmin + prm.support_tol
    loads = None
    if load is not None and len(load):
        f = np.asarray(load, float).reshape(-1)
        if f.size != 3:
            raise ValueError(f"load must be a total force [fx, fy, fz] in newtons, got {load!r}")
        top = np.flatnonzero(P[:, 2] >= zmax - prm.support_tol)
        loads = np.zeros((k, 6))
        loads[top, :3] = f / len(top)
    return sup, loads


def _violating_bars(frame: Frame, checks: dict) -> list[int]:
    """Bars of every failed rule (a node's rule marks the bars at that node)."""
    viol = set()
    nb = {}
    for i, (x, y) in enumerate(frame.bars):
        nb.setdefault(int(x), []).append(i)
        nb.setdefault(int(y), []).append(i)
    for c in checks.values():
        if not c.get("passed", True):
            viol.update(int(b) for b in c.get("bars", []))
            for nd in c.get("nodes", []):
                viol.update(nb.get(int(nd), []))
    return sorted(viol)


def initialize(par: UnitParameterization, prm: InitParams | None = None, *,
               material: dict | None = None, load=None, cont_max: float | None = None,
               fab: FabParams | None = None, name: str = "") -> Frame:
    """The ``frame.initialize`` kernel (see the module docstring)."""
    prm = prm or InitParams()
    node_gap = prm.node_gap if prm.node_gap is not None else 1.1 * prm.cont_min
    if cont_max is None:
        b = par.unit.attrs.get("bounds") or {}
        cont_max = float(b.get("cont_max", 0.85 * prm.straight_max))
    bars, n_branch = continuous_bars(par, prm, cont_max)
    if len(bars) < 2:
        raise ValueError(f"{par.name or 'unit'}: fewer than two continuous bars fit the unit; "
                         "it is too small or too narrow at the process spacing")
    cands = straight_candidates(bars, par.n_v, prm)
    nodes_s, straight, skipped, clear = _place_straight_bars(bars, cands, prm, node_gap)
    pts, key_to_id, chains = _chain_nodes(bars, nodes_s, prm, node_gap)
    pairs = []
    for a, sa, b, sb in straight:
        ka, kb = (a, round(float(sa), 12)), (b, round(float(sb), 12))
        if ka in key_to_id and kb in key_to_id:
            pairs.append((key_to_id[ka], key_to_id[kb]))
    P = np.asarray(pts, float).reshape(-1, 3)
    k = len(P)
    if pairs:
        chains = orient_chains(P, chains, np.asarray(pairs), prm.alpha_back, prm.alpha_forw)
        if prm.slide > 0:
            node_bar = np.zeros(k, np.int64)
            node_s = np.zeros(k)
            for (bi, t), nid in key_to_id.items():
                node_bar[nid], node_s[nid] = bi, t
            P = slide_welds(P, chains, np.asarray(pairs), bars, node_bar, node_s, prm,
                            node_gap, clear)
            chains = orient_chains(P, chains, np.asarray(pairs), prm.alpha_back,
                                   prm.alpha_forw)
    if k == 0 or not pairs:
        raise ValueError(f"{par.name or 'unit'}: no straight bar fits between the continuous "
                         "bars at the process bounds; the unit is too small or too narrow")
    sup, loads = _supports_and_loads(P, load, prm)
    uid = int(par.unit.attrs.get("unit", par.unit.index))
    mat = dict(material or default_material())
    sd = prm.straight_diameter or prm.diameter
    frame = Frame.from_chains(P, chains, pairs, diameter=prm.diameter, straight_diameter=sd,
                              supports=sup, unit=np.full(k, uid), loads=loads, material=mat,
                              name=name or f"{par.mesh.name or 'unit'}_frame")
    rep = check_report(frame, fab or FabParams(straight_min=prm.straight_min,
                                              straight_max=prm.straight_max,
                                              cont_min=prm.cont_min), stress=False)
    attrs = dict(frame.attrs)
    attrs.update({
        "violations": _violating_bars(frame, rep.checks),
        "figures": {"unit": uid, "continuous_bars": len(chains),
                    "branching_bars": int(sum(1 for bi, b in enumerate(bars)
                                              if b.branch and nodes_s[bi])),
                    "straight_bars": len(pairs), "nodes": k, "n_u": par.n_u, "n_v": par.n_v,
                    "skipped": skipped, "fabricable": bool(rep.figures["fabricable"]),
                    "violations": int(rep.figures["violations"])},
        "chain_levels": [float(bars[bi].level) for bi in range(len(bars)) if nodes_s[bi]],
        "chain_branch": [bool(bars[bi].branch) for bi in range(len(bars)) if nodes_s[bi]],
    })
    return frame.replace(attrs=attrs)
