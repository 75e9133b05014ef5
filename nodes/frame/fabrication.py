"""FrameForm fabrication rules as constraint values ``g(p) ≤ 0`` with a sparse Jacobian.

ONE implementation, shared by ``frame.check`` (which evaluates and reports) and
``frame.optimize`` (which hands the same rows to IPOPT). Every rule is a *block* of rows; a row
depends on a few node positions (its "points") through a small complex-safe function, so its
gradient is exact by complex step (one evaluation per point coordinate, vectorized over rows).

All rows are dimensionless (lengths divided by their bound, angles as cosines):

============  ==============================================  =========================
block         row value g (feasible when g ≤ 0)               points
============  ==============================================  =========================
bend          cos α_bend − cos∠(p_i − p_l, p_k − p_i)         chain l → i → k
plane         n̂₁·n̂₂ − cos ε_plane, n̂₁ = ê_ij × ê_il / |·|,    straight end j, l, i, k
              n̂₂ = ê_ij × ê_ik / |·| (unit edge vectors,
              normalized cross products)
straight_min  1 − |e_ij| / l_min                              straight bar i, j
straight_max  |e_ij| / l_max − 1                              straight bar i, j
cont_min      1 − |e_ik| / l_cont                             chain segment i, k
insert_back   cos α_back − cos∠(e_ij, e_il)                   straight end j, i, previous l
insert_forw   cos α_forw − cos∠(e_ij, e_ik)                   straight end j, i, next k
crossing      1 − dist(seg₁, seg₂) / (c · (d₁ + d₂))          4 end points
reach         ±(p_n − c_u)·e_axis / h_axis − 1                node n of unit u
============  ==============================================  =========================

Here ``e_ij = p_j − p_i``, i the chain node, ``l`` its predecessor and ``k`` its successor in
chain order, ``j`` the other end of a straight bar welded at ``i``; ``c`` the crossing clearance
factor (default 1: centre-line distance above the *sum* of the diameters). The reach box is
centred on ``centres[u]`` (default: the centre of the unit's bounding box, so ``reach ≤ 0`` for
every row iff the unit fits the box); the optimizer fixes the centres at the initial frame.

Note on the plane rule, literally as the brief writes it: with ``e_il``, ``e_ik`` pointing from
the bend node to its neighbours, ``n̂₁·n̂₂ = cos`` of the dihedral angle between the half-planes
through ``e_ij`` containing l and k; a straight chain gives −1. Under the default bend (60°) and
insertion (98°/105°) bounds the angle between ``e_il`` and ``e_ik`` is at least 120° while both
stay within 105° of ``e_ij``, which already keeps the dihedral angle above 20°: at the default
bounds the plane rule is implied by the others (its test loosens them to isolate it).

Topological rules (straight bars welded only to continuous bars, never to each other nor two at
one node) have no gradient: :func:`topology_violations` reports them; the optimizer does not
change topology (it only removes straight bars).

Stress rows (:func:`stress_rows`) need an analysis: ``|σ|/σ_y − 1`` and buckling
``(−σ − σ_cr)/σ_y`` with ``σ_cr = π² E I_ref / (a_ref (K l)²)``, ``I_ref = a_ref²/(4π)``,
``a_ref = a_max`` for straight bars and the bar's own area for continuous segments. These are
the thesis's axial rules (``strength="axial"``); :func:`check_report` checks by default the
combined ones (``strength="combined"``: von Mises with bending at both bar ends, member and
global buckling; :func:`_strength_checks`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from fabflow.nodes.errors import KernelError

from .analysis import analyze
from .types import STRAIGHT, Frame

__all__ = [
    "FabParams",
    "Block",
    "FabConstraints",
    "crossing_pairs",
    "topology_violations",
    "stress_rows",
    "buckling_stress",
    "complex_step_jacobian",
    "CheckResult",
    "check_report",
    "reach_bounds",
]

H_CS = 1e-30  # complex-step size


@dataclasses.dataclass(frozen=True)
class FabParams:
    """Process bounds (angles in degrees, lengths in metres)."""

    alpha_bend: float = 60.0
    eps_plane: float = 20.0
    straight_min: float = 0.028
    straight_max: float = 0.105
    cont_min: float = 0.015
    alpha_back: float = 98.0
    alpha_forw: float = 105.0
    crossing_factor: float = 1.0
    reach_box: tuple | None = (1.0, 1.0, 1.0)  # full box size per axis (m); None: no rule
    K_buckling: float = 1.2
    tol: float = 1e-6  # a row passes when g ≤ tol


@dataclasses.dataclass(frozen=True)
class CheckResult:
    """A kernel's summary: named figures, pass/fail checks and table rows (the node layer turns
    it into the engine's ``Report`` with the same fields)."""

    title: str
    figures: dict
    checks: dict
    table: list

    @property
    def passed(self) -> bool:
        return all(bool(c.get("passed", True)) for c in self.checks.values())

    def violated(self) -> str:
        """The failed checks with their counts, ``"name (count), ..."``."""
        return ", ".join(f"{n} ({c['count']})" for n, c in self.checks.items()
                         if not c["passed"])


# ---------------------------------------------------------------------------------------------
# complex-safe geometry
def _dot(a, b):
    return np.sum(a * b, axis=-1)


def _norm(a):
    return np.sqrt(_dot(a, a))


def _cos(a, b):
    return _dot(a, b) / (_norm(a) * _norm(b))


def _where(mask, a, b):
    return np.where(mask, a, b)


def _clamp01(t):
    r = t.real
    return _where(r < 0, 0 * t, _where(r > 1, 0 * t + 1, t))


def segment_distance(P1, Q1, P2, Q2):
    """Distance between segments P1Q1 and P2Q2 (rows), complex-safe (clamping decided on real
    parts, the envelope theorem makes the derivative correct almost everywhere)."""
    return _norm(segment_closest(P1, Q1, P2, Q2)[0])


def segment_distance_grad(P1, Q1, P2, Q2):
    """(dist (m,), grad (m, 4, 3)): the distance of :func:`segment_distance` and its gradient
    wrt (P1, Q1, P2, Q2), in closed form: with the closest points P1 + s d1 and P2 + t d2 and
    u = D/|D| their unit offset, ∂|D|/∂(P1, Q1, P2, Q2) = ((1 − s) u, s u, −(1 − t) u, −t u)
    (envelope theorem: s, t minimize the distance, so their own change does not count).
    Equal to the complex-step derivative of segment_distance to round-off, one real pass
    instead of twelve complex ones."""
    D, s, t = segment_closest(P1, Q1, P2, Q2)
    dist = _norm(D)
    u = D / np.maximum(dist, 1e-300)[:, None]
    s, t = s[:, None], t[:, None]
    return dist, np.stack([(1 - s) * u, s * u, -(1 - t) * u, -t * u], axis=1)


def segment_closest(P1, Q1, P2, Q2):
    """(D, s, t): the offset D = (P1 + s d1) − (P2 + t d2) between the closest points of
    segments P1Q1 and P2Q2 (rows; d = Q − P) and their parameters s, t ∈ [0, 1];
    complex-safe as :func:`segment_distance`."""
    d1, d2, r = Q1 - P1, Q2 - P2, P1 - P2
    a, e = _dot(d1, d1), _dot(d2, d2)
    b, c, f = _dot(d1, d2), _dot(d1, r), _dot(d2, r)
    den = a * e - b * b
    par = den.real <= 1e-12 * (a.real * e.real)
    s = _where(par, 0 * a, _clamp01((b * f - c * e) / _where(par, 1 + 0 * den, den)))
    t = (b * s + f) / e
    tr = t.real
    # t outside [0, 1]: clamp t and recompute s
    s_lo = _clamp01(-c / a)
    s_hi = _clamp01((b - c) / a)
    s = _where(tr < 0, s_lo, _where(tr > 1, s_hi, s))
    t = _where(tr < 0, 0 * t, _where(tr > 1, 0 * t + 1, t))
    D = P1 + d1 * s[..., None] - (P2 + d2 * t[..., None])
    return D, s, t


# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Block:
    """One rule: rows of ``fn(X, data) -> g`` with X (m, n_pts, 3) the rows' points."""

    name: str
    entity: str  # "node" or "bar" (what the row is reported on)
    ids: np.ndarray  # (m,) node or bar id per row
    pts: np.ndarray  # (m, n_pts) node ids feeding the row
    fn: Callable
    data: dict
    natural: Callable  # g -> value in natural units (for reports)
    unit: str
    bound: float
    sense: str  # "<=" or ">=" for the natural value against bound
    description: str = ""

    @property
    def m(self) -> int:
        return int(self.ids.shape[0])

    def values(self, P) -> np.ndarray:
        if self.m == 0:
            return np.zeros(0)
        return np.real(self.fn(P[self.pts], self.data))

    def gradients(self, P) -> np.ndarray:
        """(m, n_pts, 3) exact gradients by complex step."""
        return complex_step_jacobian(lambda X: self.fn(X, self.data), P[self.pts])


def complex_step_jacobian(fn, X) -> np.ndarray:
    """d fn(X)_r / d X[r, s, c] for row-wise functions fn: (m, n, 3) -> (m,)."""
    m, n, _ = X.shape
    out = np.zeros((m, n, 3))
    if m == 0:
        return out
    Xc = X.astype(complex)
    for s in range(n):
        for c in range(3):
            Xc[:, s, c] += 1j * H_CS
            out[:, s, c] = np.imag(fn(Xc)) / H_CS
            Xc[:, s, c] -= 1j * H_CS
    return out


# rule functions (X: (m, n_pts, 3)) -----------------------------------------------------------
def _g_bend(X, d):
    l, i, k = X[:, 0], X[:, 1], X[:, 2]
    return d["c"] - _cos(i - l, k - i)


def _g_plane(X, d):
    j, l, i, k = X[:, 0], X[:, 1], X[:, 2], X[:, 3]
    eij, eil, eik = j - i, l - i, k - i
    eij = eij / _norm(eij)[:, None]
    eil = eil / _norm(eil)[:, None]
    eik = eik / _norm(eik)[:, None]
    n1 = np.cross(eij, eil)
    n2 = np.cross(eij, eik)
    eps = 1e-12
    n1 = n1 / np.sqrt(_dot(n1, n1) + eps)[:, None]
    n2 = n2 / np.sqrt(_dot(n2, n2) + eps)[:, None]
    return _dot(n1, n2) - d["c"]


def _g_len_min(X, d):
    return 1.0 - _norm(X[:, 1] - X[:, 0]) / d["L"]


def _g_len_max(X, d):
    return _norm(X[:, 1] - X[:, 0]) / d["L"] - 1.0


def _g_insert(X, d):
    j, i, o = X[:, 0], X[:, 1], X[:, 2]
    return d["c"] - _cos(j - i, o - i)


def _g_cross(X, d):
    dist = segment_distance(X[:, 0], X[:, 1], X[:, 2], X[:, 3])
    return 1.0 - dist / d["clear"]


def _g_reach(X, d):
    x = X[:, 0]
    return d["sign"] * (np.sum(x * d["axis"], axis=1) - d["centre"]) / d["half"] - 1.0


def _deg(c):
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


# ---------------------------------------------------------------------------------------------
def chain_triples(frame: Frame) -> np.ndarray:
    """(m, 3) consecutive chain nodes (l, i, k)."""
    out = [np.stack([c[:-2], c[1:-1], c[2:]], 1) for c in frame.chains if len(c) >= 3]
    return np.concatenate(out) if out else np.zeros((0, 3), np.int64)


def chain_neighbours(frame: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per node: previous and next node on its chain (-1 if none), and its chain (-1)."""
    k = frame.n_nodes
    prev = np.full(k, -1, np.int64)
    nxt = np.full(k, -1, np.int64)
    ch = np.full(k, -1, np.int64)
    for ci, c in enumerate(frame.chains):
        c = np.asarray(c)
        if len(c) == 0:
            continue
        fresh = ch[c] < 0
        cc = c[fresh]
        ch[cc] = ci
        p = np.r_[-1, c[:-1]]
        n = np.r_[c[1:], -1]
        prev[cc] = p[fresh]
        nxt[cc] = n[fresh]
    return prev, nxt, ch


def straight_ends(frame: Frame) -> np.ndarray:
    """(m, 3) rows (bar, chain node i, other end j) for both ends of every straight bar."""
    sb = np.flatnonzero(frame.bar_kind == STRAIGHT)
    if sb.size == 0:
        return np.zeros((0, 3), np.int64)
    B = frame.bars[sb]
    return np.concatenate([np.c_[sb, B[:, 0], B[:, 1]], np.c_[sb, B[:, 1], B[:, 0]]])


def crossing_pairs(frame: Frame, P: np.ndarray | None = None, margin: float = 0.0,
                   factor: float = 1.0) -> np.ndarray:
    """(m, 2) pairs of bars sharing no node whose centre-line distance is below
    ``factor·(d₁ + d₂) + margin`` (candidates for the crossing rule), except pairs that are one
    welded joint on one continuous bar (:func:`_one_joint`)."""
    P = frame.nodes if P is None else P
    bars = frame.bars
    b = len(bars)
    if b < 2:
        return np.zeros((0, 2), np.int64)
    from scipy.spatial import cKDTree

    mid = 0.5 * (P[bars[:, 0]] + P[bars[:, 1]])
    L = frame.lengths(P)
    reach = L.max() + factor * 2 * frame.diameter.max() + margin
    pairs = cKDTree(mid).query_pairs(reach, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), np.int64)
    p, q = pairs[:, 0], pairs[:, 1]
    Bp, Bq = bars[p], bars[q]
    share = ((Bp[:, :1] == Bq).any(1)) | ((Bp[:, 1:] == Bq).any(1))
    p, q = p[~share], q[~share]
    dist = segment_distance(P[bars[p, 0]], P[bars[p, 1]], P[bars[q, 0]], P[bars[q, 1]])
    need = factor * (frame.diameter[p] + frame.diameter[q])
    keep = dist < need + margin
    p, q, need = p[keep], q[keep], need[keep]
    if len(p):
        joint = _one_joint(frame, P, p, q, JOINT_REACH * need)
        p, q = p[~joint], q[~joint]
    return np.stack([p, q], 1).astype(np.int64)


#: pairs closer than this many clearances (factor·(d₁ + d₂)) along one continuous bar are one
#: welded joint, not a crossing (see :func:`_one_joint`)
JOINT_REACH = 1.5


def _one_joint(frame: Frame, P: np.ndarray, p: np.ndarray, q: np.ndarray,
               reach: np.ndarray) -> np.ndarray:
    """(m,) bool: bars p[i] and q[i] belong to one continuous bar C (two segments of C, or a
    segment of C and a straight bar welded to C) and lie less than ``reach[i]`` apart *along C*
    (arc length between the segment's span, or the weld point, on C). Such a pair is one
    physical rod, or a straight bar beside the rod it is welded to, near their weld: their
    centre-line distance is at most that arc length, so the clearance rule would fail merely
    because the welds are closer than the clearance; it is not a crossing. With ``reach`` 1.5
    clearances, a pair farther apart along C fails only where C folds back on itself (turns by
    more than ~48° in between), which is a real crossing and stays checked; pairs on different
    continuous bars, and two straight bars, always are."""
    anchors: dict[int, list] = {}  # bar -> [(chain, s_lo, s_hi, closed length or 0)]
    node_pos: dict[int, list] = {}  # node -> [(chain, s, closed length)]
    seg_of: dict[tuple[int, int], tuple] = {}
    for ci, c in enumerate(frame.chains):
        c = np.asarray(c, np.int64)
        if len(c) < 2:
            continue
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P[c], axis=0), axis=1))]
        closed = float(s[-1]) if c[0] == c[-1] else 0.0
        for n, t in zip(c.tolist(), s.tolist(), strict=True):
            node_pos.setdefault(n, []).append((ci, t, closed))
        for a, b, t0, t1 in zip(c[:-1].tolist(), c[1:].tolist(), s[:-1].tolist(), s[1:].tolist(),
                                strict=True):
            seg_of[(min(a, b), max(a, b))] = (ci, t0, t1, closed)
    bars = frame.bars
    for k in np.unique(np.r_[p, q]).tolist():
        a, b = int(bars[k, 0]), int(bars[k, 1])
        seg = seg_of.get((min(a, b), max(a, b)))
        if seg is not None and frame.bar_kind[k] != STRAIGHT:
            anchors[k] = [seg]
        else:
            anchors[k] = [(ci, t, t, cl) for n in (a, b) for ci, t, cl in node_pos.get(n, [])]
    bars_straight = frame.bar_kind == STRAIGHT
    out = np.zeros(len(p), bool)
    for i, (x, y) in enumerate(zip(p.tolist(), q.tolist(), strict=True)):
        if bars_straight[x] and bars_straight[y]:
            continue  # two straight bars: always checked (parallel neighbours need the gap)
        for cx, lo1, hi1, cl in anchors.get(x, []):
            for cy, lo2, hi2, _ in anchors.get(y, []):
                if cx != cy:
                    continue
                gap = max(0.0, max(lo1, lo2) - min(hi1, hi2))
                if cl > 0:  # closed chain: the shorter way round
                    gap = min(gap, max(0.0, cl - (max(hi1, hi2) - min(lo1, lo2))))
                if gap < reach[i]:
                    out[i] = True
                    break
            if out[i]:
                break
    return out


def _angle_blocks(frame: Frame, prm: FabParams, prev, nxt, e) -> tuple[Block, Block]:
    """The bend and plane rows (``e`` the straight-bar ends (bar, i, j) on a chain)."""
    trip = chain_triples(frame)
    cb = np.cos(np.radians(prm.alpha_bend))
    bend = Block("bend", "node", trip[:, 1], trip, _g_bend, {"c": cb},
                 lambda g, cb=cb: _deg(cb - g), "deg", prm.alpha_bend, "<=",
                 "bending angle between consecutive continuous-bar segments")
    inner = (prev[e[:, 1]] >= 0) & (nxt[e[:, 1]] >= 0)
    ei = e[inner]
    cp = np.cos(np.radians(prm.eps_plane))
    plane = Block("plane", "node", ei[:, 1],
                  np.c_[ei[:, 2], prev[ei[:, 1]], ei[:, 1], nxt[ei[:, 1]]]
                  if len(ei) else np.zeros((0, 4), np.int64), _g_plane,
                  {"c": cp}, lambda g, cp=cp: _deg(g + cp), "deg", prm.eps_plane, ">=",
                  "angle between the planes (e_ij, e_il) and (e_ij, e_ik) at a bend")
    return bend, plane


def _length_blocks(frame: Frame, prm: FabParams) -> list[Block]:
    sb = np.flatnonzero(frame.bar_kind == STRAIGHT)
    cs = np.flatnonzero(frame.bar_kind != STRAIGHT)
    lmin, lmax, lc = prm.straight_min, prm.straight_max, prm.cont_min
    return [Block("straight_min", "bar", sb, frame.bars[sb], _g_len_min, {"L": lmin},
                  lambda g, L=lmin: 1e3 * L * (1 - g), "mm", 1e3 * lmin, ">=",
                  "straight-bar length"),
            Block("straight_max", "bar", sb, frame.bars[sb], _g_len_max, {"L": lmax},
                  lambda g, L=lmax: 1e3 * L * (1 + g), "mm", 1e3 * lmax, "<=",
                  "straight-bar length"),
            Block("cont_min", "bar", cs, frame.bars[cs], _g_len_min, {"L": lc},
                  lambda g, L=lc: 1e3 * L * (1 - g), "mm", 1e3 * lc, ">=",
                  "continuous-bar segment length")]


def _insert_blocks(prm: FabParams, prev, nxt, e) -> list[Block]:
    blocks = []
    for name, nb, ang in (("insert_back", prev, prm.alpha_back),
                          ("insert_forw", nxt, prm.alpha_forw)):
        sel = e[nb[e[:, 1]] >= 0]
        c = np.cos(np.radians(ang))
        blocks.append(Block(name, "bar", sel[:, 0],
                            np.c_[sel[:, 2], sel[:, 1], nb[sel[:, 1]]] if len(sel)
                            else np.zeros((0, 3), np.int64), _g_insert, {"c": c},
                            lambda g, c=c: _deg(c - g), "deg", ang, "<=",
                            "insertion angle of a straight bar against the "
                            + ("previous" if name.endswith("back") else "next")
                            + " continuous segment"))
    return blocks


def _crossing_block(frame: Frame, prm: FabParams, P, pairs) -> Block:
    if pairs is None:
        pairs = crossing_pairs(frame, P, factor=prm.crossing_factor)
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    clear = prm.crossing_factor * (frame.diameter[pairs[:, 0]] + frame.diameter[pairs[:, 1]])
    return Block("crossing", "bar", pairs[:, 0],
                 np.c_[frame.bars[pairs[:, 0]], frame.bars[pairs[:, 1]]],
                 _g_cross, {"clear": clear, "pairs": pairs},
                 lambda g, cl=clear: 1e3 * cl * (1 - g), "mm",
                 1e3 * float(clear.min()) if len(clear) else 0.0, ">=",
                 "distance between non-adjacent bars (vs the diameter sum)")


def _reach_block(frame: Frame, prm: FabParams, P, centres) -> tuple[Block, dict]:
    """The reach rows (every node within the reach box around its unit's centre, per axis
    and side) and the centres used (default: each unit's bounding-box centre)."""
    half = 0.5 * np.asarray(prm.reach_box, float)
    if centres is None:
        centres = {}
        for u in np.unique(frame.unit):
            X = P[frame.unit == u]
            centres[int(u)] = 0.5 * (X.min(0) + X.max(0))
    nodes = np.arange(frame.n_nodes)
    rows_n, rows_ax, rows_s = [], [], []
    for ax in range(3):
        for s in (1.0, -1.0):
            rows_n.append(nodes)
            rows_ax.append(np.full(len(nodes), ax))
            rows_s.append(np.full(len(nodes), s))
    rn = np.concatenate(rows_n)
    rax = np.concatenate(rows_ax)
    rs = np.concatenate(rows_s)
    cen = np.array([centres[int(u)] for u in frame.unit]).reshape(-1, 3)
    data = {"axis": np.eye(3)[rax], "sign": rs, "centre": cen[rn, rax],
            "half": half[rax]}
    blk = Block("reach", "node", rn, rn[:, None], _g_reach, data,
                lambda g, h=half[rax]: 1e3 * 2 * h * (1 + g), "mm",
                float(1e3 * np.asarray(prm.reach_box).min()), "<=",
                "unit extent against the robot's reach box (per axis)")
    return blk, centres


class FabConstraints:
    """The fabrication rows of a frame's topology (fixed structure).

    ``evaluate(P) -> g`` (m,), ``jacobian(P) -> values`` in the order of ``structure`` (rows,
    cols) with cols = 3·node + axis, ``sparse_jacobian(P)`` as CSR (m, 3k).
    """

    def __init__(self, frame: Frame, params: FabParams | None = None, *,
                 pairs: np.ndarray | None = None, centres: dict | None = None,
                 include: tuple[str, ...] | None = None) -> None:
        self.frame = frame
        self.params = prm = params or FabParams()
        P = frame.nodes
        prev, nxt, ch = chain_neighbours(frame)
        ends = straight_ends(frame)  # (bar, i, j)
        on_chain = ch[ends[:, 1]] >= 0 if len(ends) else np.zeros(0, bool)
        e = ends[on_chain]
        blocks: list[Block] = [*_angle_blocks(frame, prm, prev, nxt, e),
                               *_length_blocks(frame, prm), *_insert_blocks(prm, prev, nxt, e),
                               _crossing_block(frame, prm, P, pairs)]
        if prm.reach_box is not None:
            reach, self.centres = _reach_block(frame, prm, P, centres)
            blocks.append(reach)
        if include is not None:
            blocks = [b for b in blocks if b.name in include]
        self.blocks = blocks
        self._index(blocks)

    def _index(self, blocks: list[Block]) -> None:
        """Row slices per block and the (rows, cols) sparsity structure."""
        off = 0
        self.slices: dict[str, slice] = {}
        rows, cols = [], []
        for blk in blocks:
            self.slices[blk.name] = slice(off, off + blk.m)
            n = blk.pts.shape[1]
            r = np.repeat(np.arange(off, off + blk.m), n * 3)
            c = (3 * blk.pts[:, :, None] + np.arange(3)).reshape(-1)
            rows.append(r)
            cols.append(c)
            off += blk.m
        self.m = off
        self.rows = np.concatenate(rows) if rows else np.zeros(0, np.int64)
        self.cols = np.concatenate(cols) if cols else np.zeros(0, np.int64)

    @property
    def structure(self) -> tuple[np.ndarray, np.ndarray]:
        return self.rows, self.cols

    def evaluate(self, P: np.ndarray) -> np.ndarray:
        P = np.asarray(P, float).reshape(-1, 3)
        return np.concatenate([b.values(P) for b in self.blocks]) if self.blocks else np.zeros(0)

    def jacobian(self, P: np.ndarray) -> np.ndarray:
        P = np.asarray(P, float).reshape(-1, 3)
        parts = [b.gradients(P).reshape(-1) for b in self.blocks]
        return np.concatenate(parts) if parts else np.zeros(0)

    def sparse_jacobian(self, P: np.ndarray) -> sp.csr_matrix:
        return sp.coo_matrix((self.jacobian(P), (self.rows, self.cols)),
                             shape=(self.m, 3 * self.frame.n_nodes)).tocsr()

    def summary(self, P: np.ndarray | None = None) -> dict:
        """{block: {passed, count, worst (natural units), bound, unit, bars/nodes, values}}."""
        P = self.frame.nodes if P is None else np.asarray(P, float).reshape(-1, 3)
        tol = self.params.tol
        out = {}
        for b in self.blocks:
            g = b.values(P)
            bad = g > tol
            ids = np.unique(b.ids[bad]).astype(int).tolist()
            if b.name == "crossing" and bad.any():
                ids = np.unique(b.data["pairs"][bad].ravel()).astype(int).tolist()
            if b.m:
                w = int(np.argmax(g))
                worst = float(b.natural(g)[w])
            else:
                worst = None
            entry = {"passed": not bad.any(), "count": int(bad.sum()), "rows": b.m,
                     "worst": worst, "worst_g": float(g.max()) if b.m else None,
                     "bound": b.bound, "sense": b.sense, "unit": b.unit,
                     "description": b.description}
            entry["bars" if b.entity == "bar" else "nodes"] = ids
            out[b.name] = entry
        return out


# ---------------------------------------------------------------------------------------------
def reach_bounds(frame: Frame, params: FabParams, centres: dict | None = None):
    """(lo, hi) (k, 3) node-coordinate bounds equivalent to the reach rows (±inf without a box):
    ``reach ≤ 0`` for every row iff ``lo ≤ p ≤ hi`` (centres as in :class:`FabConstraints`)."""
    k = frame.n_nodes
    if params.reach_box is None:
        return np.full((k, 3), -np.inf), np.full((k, 3), np.inf)
    fc = FabConstraints(frame, params, pairs=np.zeros((0, 2), np.int64), centres=centres,
                        include=("reach",))
    half = 0.5 * np.asarray(params.reach_box, float)
    cen = np.array([fc.centres[int(u)] for u in frame.unit]).reshape(-1, 3)
    return cen - half, cen + half


def topology_violations(frame: Frame) -> dict:
    """Welding rules without gradient: {rule: {passed, count, bars, nodes, ...}}."""
    prev, nxt, ch = chain_neighbours(frame)
    sb = np.flatnonzero(frame.bar_kind == STRAIGHT)
    B = frame.bars[sb]
    off = ~(ch[B] >= 0)  # (s, 2) end not on any chain
    bad_off = sb[off.any(1)]
    same = sb[(ch[B[:, 0]] == ch[B[:, 1]]) & (ch[B[:, 0]] >= 0)]
    cnt = np.bincount(B.ravel(), minlength=frame.n_nodes) if len(B) else np.zeros(frame.n_nodes)
    shared_nodes = np.flatnonzero(cnt > 1)
    bad_shared = sb[np.isin(B, shared_nodes).any(1)] if len(B) else np.zeros(0, int)
    out = {
        "welded_to_continuous": {
            "passed": bad_off.size == 0, "count": int(bad_off.size), "worst": None,
            "bars": bad_off.tolist(),
            "nodes": np.unique(B[off]).tolist() if len(B) else [],
            "description": "every straight-bar end lies on a continuous bar (chain node)"},
        "distinct_weld_points": {
            "passed": shared_nodes.size == 0, "count": int(shared_nodes.size), "worst": None,
            "bars": bad_shared.tolist(), "nodes": shared_nodes.tolist(),
            "description": "no two straight bars meet at one node (not welded to each other "
                           "nor at the same location)"},
        "joins_two_continuous": {
            "passed": same.size == 0, "count": int(same.size), "worst": None,
            "bars": same.tolist(), "nodes": [],
            "description": "a straight bar joins two different continuous bars"},
    }
    return out


def buckling_stress(frame: Frame, P: np.ndarray, a_ref: np.ndarray, K: float = 1.2):
    """Euler buckling stress π² E I_ref / (a_ref (K l)²), I_ref = a_ref²/(4π) -> (b,)."""
    L = frame.lengths(P)
    E = frame.material["E"]
    return np.pi**2 * E * (a_ref / (4 * np.pi)) / (K * L) ** 2


def stress_rows(frame: Frame, sigma: np.ndarray, P: np.ndarray | None = None,
                a_ref: np.ndarray | None = None, K: float = 1.2,
                bars: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Stress constraint values (≤ 0 feasible) per bar: ``yield`` |σ|/σ_y − 1 and ``buckling``
    (−σ − σ_cr)/σ_y."""
    P = frame.nodes if P is None else P
    a_ref = frame.area if a_ref is None else a_ref
    sy = frame.material["sigma_yield"]
    scr = buckling_stress(frame, P, a_ref, K)
    g_y = np.abs(sigma) / sy - 1.0
    g_b = (-sigma - scr) / sy
    if bars is not None:
        return {"yield": g_y[bars], "buckling": g_b[bars], "sigma_cr": scr[bars]}
    return {"yield": g_y, "buckling": g_b, "sigma_cr": scr}


def _strength_checks(frame: Frame, res, a_ref: np.ndarray, prm: FabParams, strength: str,
                     figures: dict) -> dict:
    """The stress rules at the design load. ``combined``: ``yield`` the largest von Mises
    ratio σ_vm/σ_y of a bar's two ends (outer-fibre axial + amplified bending stress, torsion),
    ``buckling`` Euler member buckling N_c/N_cr, ``global_buckling`` 1/λ of the whole frame's
    elastic stability (K + λ K_g); ``axial``: the thesis's |σ_axial|/σ_y and −σ/σ_cr. Adds
    max_stress_ratio (of the chosen criterion), max_stress_ratio_axial, compliance and
    global_buckling_factor to ``figures``."""
    from .collapse import frame_strength

    if strength not in ("combined", "axial"):
        raise KernelError(f"unknown strength criterion {strength!r}: use combined or axial")
    sy = frame.material["sigma_yield"]
    rows = stress_rows(frame, res.axial_stress, frame.nodes, a_ref, prm.K_buckling)
    ax_ratio = np.abs(res.axial_stress) / sy
    figures["max_stress_ratio_axial"] = float(ax_ratio.max())
    figures["compliance"] = res.compliance
    if strength == "axial":
        ratios = {"yield": ax_ratio, "buckling": -res.axial_stress / rows["sigma_cr"]}
        desc = {"yield": "|σ_axial|/σ_yield (thesis, axial only)",
                "buckling": "compression / Euler buckling stress"}
    else:
        fs = frame_strength(frame, a_ref, prm.K_buckling)
        ratios = {"yield": fs.yield_ratio, "buckling": fs.buckling_ratio}
        desc = {"yield": "von Mises σ_vm/σ_yield at the worse bar end: |N|/A + amplified "
                         "√(My² + Mz²)/W with torsion",
                "buckling": "compression / Euler buckling force (K l)"}
    out = {}
    for name in ("yield", "buckling"):
        r = ratios[name]
        bad = r - 1.0 > prm.tol
        out[name] = {"passed": not bad.any(), "count": int(bad.sum()), "rows": len(r),
                     "worst": float(r.max()), "bound": 1.0, "sense": "<=", "unit": "ratio",
                     "bars": np.flatnonzero(bad).tolist(), "description": desc[name]}
    figures["max_stress_ratio"] = float(ratios["yield"].max())
    if strength == "combined":
        lam = fs.glob.factor
        r = 0.0 if not np.isfinite(lam) else 1.0 / lam
        bad = r - 1.0 > prm.tol
        out["global_buckling"] = {"passed": not bad, "count": int(bad), "rows": 1,
                                  "worst": r, "bound": 1.0, "sense": "<=", "unit": "ratio",
                                  "bars": [], "description": "load checked / global elastic "
                                  "buckling load (lowest λ of K + λ K_g)"}
        figures["global_buckling_factor"] = lam
    return out


def check_report(frame: Frame, params: FabParams | None = None, *, stress: bool = True,
                 a_max: float | None = None, title: str = "frame.check",
                 strength: str = "combined", safety_factor: float = 1.0) -> CheckResult:
    """Evaluate every rule (and, with loads, the stress bounds) into a :class:`CheckResult`.
    ``strength``: the stress rules, ``combined`` (bending, amplification, torsion, global
    buckling) or ``axial`` (the thesis's), see :func:`_strength_checks`. The stress rules hold
    at ``safety_factor`` × the frame's loads (the frame analysed under the factored loads, so
    the amplification of compression members' moments grows with it): they pass exactly when
    :func:`collapse.collapse_load` of the same criterion is at least ``safety_factor``.

    checks: {rule: {passed, count, worst, bound, unit, bars | nodes}}; figures: totals;
    table: one row per rule. Stress rows are skipped when the frame has no loads.
    """
    prm = params or FabParams()
    fc = FabConstraints(frame, prm)
    checks = fc.summary()
    checks.update(topology_violations(frame))
    problems = frame.validate()
    checks["consistent"] = {"passed": not problems, "count": len(problems), "worst": None,
                            "bars": [], "problems": problems[:20],
                            "description": "chains and kind-0 bars describe the same segments"}
    figures = {"nodes": frame.n_nodes, "bars": frame.n_bars,
               "straight_bars": int(frame.straight.sum()), "chains": len(frame.chains),
               "weight_kg": frame.weight()}
    if not (np.isfinite(safety_factor) and safety_factor >= 1.0):
        raise KernelError(f"frame.check: safety_factor must be at least 1 (the stress rules "
                          f"hold at that multiple of the design load), got {safety_factor}")
    if stress and frame.loads is not None and np.any(frame.loads):
        figures["safety_factor"] = float(safety_factor)
        if safety_factor != 1.0:
            frame = frame.replace(loads=np.asarray(frame.loads, float) * safety_factor)
        try:
            res = analyze(frame)
        except KernelError as e:
            checks["stable"] = {"passed": False, "count": 1, "worst": None, "bars": [],
                                "description": str(e)}
        else:
            amax = float(a_max) if a_max is not None else float(frame.area.max())
            a_ref = np.where(frame.straight, amax, frame.area)
            checks.update(_strength_checks(frame, res, a_ref, prm, strength, figures))
            if "global_buckling_factor" in figures:  # λ on the design load, not the factored
                figures["global_buckling_factor"] *= float(safety_factor)
    table = [["rule", "passed", "count", "worst", "bound", "unit"]]
    for name, c in checks.items():
        w, bd = c.get("worst"), c.get("bound")
        table.append([name, "yes" if c["passed"] else "NO", str(c["count"]),
                      "-" if w is None else f"{w:.4g}", "-" if bd is None else f"{bd:.4g}",
                      c.get("unit", "")])
    figures["violations"] = int(sum(c["count"] for c in checks.values()))
    figures["fabricable"] = all(c["passed"] for c in checks.values())
    return CheckResult(title=title, figures=figures, checks=checks, table=table)
