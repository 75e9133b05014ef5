import numpy as np
import pytest

from fabflow.nodes.frame.fabrication import (
    FabConstraints,
    FabParams,
    check_report,
    crossing_pairs,
    segment_distance,
)
from fabflow.nodes.frame.types import STRAIGHT, Frame, stool_unit

S = 0.03  # chain spacing
W = 0.05  # straight-bar length


def tee(p2=None, b_shift=(0.0, 0.0, 0.0), b_nodes=(0, 1, 2), extra_chains=(), extra_straight=(),
        straight=((1, 4),)):
    """Chain A: nodes 0-1-2 along x; chain B: nodes 3-4-5 at y = W; straight bar 1-4.

    b_nodes: which of chain B's three nodes exist (0, 1, 2 -> nodes 3, 4, 5)."""
    P = [[0, 0, 0], [S, 0, 0], [2 * S, 0, 0] if p2 is None else p2]
    B = np.array([[0, W, 0], [S, W, 0], [2 * S, W, 0]]) + np.asarray(b_shift)
    P += B.tolist()
    chains = [[0, 1, 2], [3 + i for i in b_nodes]] if len(b_nodes) > 1 else [[0, 1, 2]]
    for c, pts in extra_chains:
        chains.append(c)
        P += pts
    return Frame.from_chains(np.array(P, float), chains, list(straight) + list(extra_straight))


def failing(rep):
    return sorted(name for name, c in rep.checks.items() if not c["passed"])


def test_base_passes():
    rep = check_report(tee())
    assert failing(rep) == []
    assert rep.figures["fabricable"]


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def test_bend():
    p2 = np.array([S, 0, 0]) + S * np.array([np.cos(np.radians(70)), 0, np.sin(np.radians(70))])
    rep = check_report(tee(p2=p2))
    assert failing(rep) == ["bend"]
    c = rep.checks["bend"]
    assert c["count"] == 1 and c["nodes"] == [1] and np.isclose(c["worst"], 70.0)


def test_plane():
    # the plane rule is implied by the bend and insertion rules at their default bounds
    # (see fabrication.py), so loosen those to isolate it
    prm = FabParams(alpha_bend=179, alpha_back=179, alpha_forw=179)
    p2 = np.array([S, 0, 0]) + S * unit([-0.3, 0.5, 0.05])
    rep = check_report(tee(p2=p2), prm)
    assert failing(rep) == ["plane"]
    assert rep.checks["plane"]["nodes"] == [1]
    assert rep.checks["plane"]["worst"] < 20


def test_straight_min_max():
    rep = check_report(tee(b_shift=(0, 0.02 - W, 0)))
    assert failing(rep) == ["straight_min"]
    assert np.isclose(rep.checks["straight_min"]["worst"], 20.0)
    rep = check_report(tee(b_shift=(0, 0.12 - W, 0)))
    assert failing(rep) == ["straight_max"]
    assert rep.checks["straight_max"]["bars"] == [4]


def test_cont_min():
    rep = check_report(tee(p2=[S + 0.01, 0, 0]))
    assert failing(rep) == ["cont_min"]
    assert np.isclose(rep.checks["cont_min"]["worst"], 10.0)


def _tilted(theta_deg, b_nodes=(0, 1, 2)):
    t = np.radians(theta_deg)
    e = W * np.array([np.cos(t), np.sin(t), 0])
    shift = np.array([S, 0, 0]) + e - np.array([S, W, 0])
    return tee(b_shift=shift, b_nodes=b_nodes)


def test_insertion_back():
    rep = check_report(_tilted(80))
    assert failing(rep) == ["insert_back"]
    assert np.isclose(rep.checks["insert_back"]["worst"], 100.0)


def test_insertion_forw():
    # straight bar lands on the first node of chain B (no previous node there)
    rep = check_report(_tilted(107, b_nodes=(1, 2)))
    assert failing(rep) == ["insert_forw"]
    assert np.isclose(rep.checks["insert_forw"]["worst"], 107.0)


def test_crossing():
    f = tee(extra_chains=[([6, 7], [[0.045, -0.03, 0.005], [0.045, 0.03, 0.005]])])
    rep = check_report(f)
    assert failing(rep) == ["crossing"]
    assert np.isclose(rep.checks["crossing"]["worst"], 5.0)
    assert 1 in rep.checks["crossing"]["bars"]  # chain A's segment 1-2


def test_reach():
    rep = check_report(tee(), FabParams(reach_box=(0.055, 0.1, 0.1)))
    assert failing(rep) == ["reach"]
    assert np.isclose(rep.checks["reach"]["worst"], 60.0)


def test_welded_to_continuous():
    rep = check_report(tee(b_nodes=(1,)))
    assert failing(rep) == ["welded_to_continuous"]
    assert rep.checks["welded_to_continuous"]["nodes"] == [4]


def test_distinct_weld_points():
    f = tee(extra_chains=[([6, 7, 8], [[0, 2 * W, 0], [S, 2 * W, 0], [2 * S, 2 * W, 0]])],
            extra_straight=[(4, 7)])
    rep = check_report(f)
    assert failing(rep) == ["distinct_weld_points"]
    assert rep.checks["distinct_weld_points"]["nodes"] == [4]


def test_joins_two_continuous():
    # a U-shaped chain closed by a straight bar (the U's 90° bends need a loose bend bound)
    u = [[0, -0.03, 0], [0, -0.08, 0], [0.05, -0.08, 0], [0.05, -0.03, 0]]
    f = tee(extra_chains=[([6, 7, 8, 9], u)], extra_straight=[(6, 9)])
    rep = check_report(f, FabParams(alpha_bend=179))
    assert failing(rep) == ["joins_two_continuous"]


def test_stress_rules():
    f = stool_unit(3, 4)
    assert failing(check_report(f, strength="axial")) == []
    loads = f.load_vector * 200.0  # crushing load: yield and buckling
    rep = check_report(f.replace(loads=loads), strength="axial")
    assert "yield" in failing(rep) and "buckling" in failing(rep)
    # buckling alone: long slender compressed bars fail buckling before yield
    rep = check_report(f.replace(loads=f.load_vector * 12.0), FabParams(K_buckling=6.0),
                       strength="axial")
    assert failing(rep) == ["buckling"]


def test_combined_stress_rules_follow_the_collapse_factors():
    from fabflow.nodes.frame.collapse import collapse_load

    f = stool_unit(3, 4)
    c = collapse_load(f)
    assert c.mode == "yield" and c.factor < c.factor_global_buckling < c.factor_member_buckling
    assert failing(check_report(f.replace(loads=f.load_vector * 0.98 * c.factor))) == []
    rep = check_report(f.replace(loads=f.load_vector * 1.02 * c.factor))
    assert failing(rep) == ["yield"]
    assert rep.checks["yield"]["worst"] > 1.0 and rep.figures["max_stress_ratio"] > 1.0
    # the axial ratio is the thesis's, far below: bending dominates these welded frames
    assert rep.figures["max_stress_ratio_axial"] < 0.2
    g = c.factor_global_buckling
    rep = check_report(f.replace(loads=f.load_vector * 1.02 * g))
    assert "global_buckling" in failing(rep) and "buckling" not in failing(rep)
    assert rep.figures["global_buckling_factor"] == pytest.approx(1 / 1.02, rel=1e-6)
    rep = check_report(f.replace(loads=f.load_vector * 0.98 * g), strength="axial")
    assert "global_buckling" not in rep.checks


def test_segment_distance():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(200, 4, 3))
    d = segment_distance(X[:, 0], X[:, 1], X[:, 2], X[:, 3])
    t = np.linspace(0, 1, 401)
    for r in range(0, 200, 20):
        A = X[r, 0] + t[:, None] * (X[r, 1] - X[r, 0])
        B = X[r, 2] + t[:, None] * (X[r, 3] - X[r, 2])
        brute = np.min(np.linalg.norm(A[:, None] - B[None], axis=2))
        assert d[r] <= brute + 1e-12 and d[r] > brute - 1e-4


def test_jacobian_matches_finite_differences():
    f = stool_unit(3, 4, jitter=0.004, seed=2)
    pairs = crossing_pairs(f, margin=0.05)
    assert len(pairs) > 0
    fc = FabConstraints(f, pairs=pairs, centres={0: np.zeros(3)})
    P = f.nodes.copy()
    Jc = fc.sparse_jacobian(P).toarray()
    h = 1e-7
    x = P.reshape(-1)
    Jfd = np.zeros_like(Jc)
    for c in range(x.size):
        xp, xm = x.copy(), x.copy()
        xp[c] += h
        xm[c] -= h
        Jfd[:, c] = (fc.evaluate(xp) - fc.evaluate(xm)) / (2 * h)
    assert fc.m == Jc.shape[0] and fc.m > 100
    err = np.abs(Jc - Jfd).max() / np.abs(Jc).max()
    assert err < 1e-5, err


@pytest.mark.parametrize("name", ["bend", "plane", "insert_back", "crossing"])
def test_structure_is_fixed(name):
    f = stool_unit(3, 4)
    fc = FabConstraints(f, pairs=crossing_pairs(f, margin=0.05))
    r, c = fc.structure
    assert len(r) == len(fc.jacobian(f.nodes)) == len(c)
    assert fc.slices[name].stop >= fc.slices[name].start


def test_inconsistent_chains_reported():
    f = tee()
    g = f.replace(bar_kind=np.array([0, 0, 0, 0, 0]))  # the straight bar marked continuous
    rep = check_report(g)
    assert "consistent" in failing(rep)


def test_reach_bounds_equal_reach_rows():
    from fabflow.nodes.frame.fabrication import reach_bounds

    f = stool_unit(3, 4, jitter=0.004)
    prm = FabParams(reach_box=(0.3, 0.2, 0.1))
    lo, hi = reach_bounds(f, prm, centres={0: np.zeros(3)})
    fc = FabConstraints(f, prm, centres={0: np.zeros(3)}, include=("reach",))
    rng = np.random.default_rng(0)
    for _ in range(5):
        P = rng.uniform(-0.1, 0.1, f.nodes.shape)
        inside = ((P >= lo) & (P <= hi)).all(axis=1)  # per node
        rows_ok = (fc.evaluate(P).reshape(6, -1) <= 1e-12).all(axis=0)
        assert 0 < inside.sum() < len(inside)
        assert (inside == rows_ok).all()


def test_crossing_skips_one_welded_joint_but_not_real_crossings():
    # chain A: 5 nodes 17 mm apart along x; chain B 60 mm away; straight bars at A's nodes 1, 3
    d, g = 0.010, 0.017  # 10 mm rebar: clearance 20 mm > the 17 mm segments
    A = [[i * g, 0, 0] for i in range(5)]
    B = [[i * g, 0.06, 0] for i in range(5)]
    f = Frame.from_chains(np.array(A + B, float), [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9]],
                          [(1, 6), (3, 8)], diameter=d)
    # segments 0-1 / 2-3 of one rod, and straight bar 1-6 beside A's segment 2-3 (17 mm from its
    # weld along A): one welded joint each, not crossings (before: 8 such pairs failed)
    assert len(crossing_pairs(f)) == 0
    assert check_report(f).checks["crossing"]["passed"]
    # the same rod folded back into a hairpin: its far segment passes 12 mm from the first one
    hp = [[0, 0, 0], [0.05, 0, 0], [0.07, 0.006, 0], [0.07, 0.018, 0], [0.05, 0.012, 0],
          [0.0, 0.012, 0]]
    h = Frame.from_chains(np.array(hp, float), [[0, 1, 2, 3, 4, 5]], [], diameter=d)
    pairs = {tuple(sorted(p)) for p in crossing_pairs(h).tolist()}
    assert (0, 4) in pairs  # segment 0-1 and segment 4-5: 50 mm + along the rod, 12 mm apart
    # two straight bars welded 17 mm apart on one rod stay checked (parallel neighbours)
    s = Frame.from_chains(np.array(A + B, float), [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9]],
                          [(1, 6), (2, 7)], diameter=d)
    sb = np.flatnonzero(s.straight)
    assert {tuple(sorted(p)) for p in crossing_pairs(s).tolist()} >= {tuple(sorted(sb))}
    # bars on different rods closer than the clearance stay checked
    C = [[i * g, 0.015, 0.0] for i in range(5)]
    c = Frame.from_chains(np.array(A + C, float), [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9]], [],
                          diameter=d)
    assert len(crossing_pairs(c)) > 0



def _zigzag_pair(rng, n=11):
    """Two rebar chains as FrameForm grows them: chain A zigzags along x (bends of 25–58° per
    node, alternating, with some out-of-plane wobble), chain B is its mirror image 60–90 mm
    away, and straight bars join them at the nodes where A bends towards B (the side on which
    the insertion angles stay below 98°/105°), so that the frames keep the fabrication rules."""
    P, turn = [np.zeros(3)], rng.choice([-1.0, 1.0])
    for _ in range(n - 1):
        h = turn * np.radians(rng.uniform(12.5, 29.0))
        P.append(P[-1] + rng.uniform(0.016, 0.035)
                 * np.array([np.cos(h), np.sin(h), rng.uniform(-0.1, 0.1)]))
        turn = -turn
    A = np.array(P)
    B = A * np.array([1.0, -1.0, 1.0]) + [0.0, rng.uniform(0.06, 0.09), 0.0]
    straight = []
    for i in range(1, n - 1):
        towards = np.cross(A[i] - A[i - 1], A[i + 1] - A[i])[2] > 0  # A turns left, to +y
        if towards and rng.random() < 0.8:
            straight.append((i, n + i))
    return np.r_[A, B], straight


def _coil(rng, n=9):
    """A rebar chain that keeps turning one way (55–58° per node, 16–20 mm segments) and rises
    less than a diameter per turn: after one turn it runs into itself, a real crossing."""
    P, h = [np.zeros(3)], 0.0
    for _ in range(n - 1):
        h += np.radians(rng.uniform(55.0, 58.0))
        P.append(P[-1] + rng.uniform(0.016, 0.020) * np.array([np.cos(h), np.sin(h), 0.0008]))
    return np.array(P) + [0.0, -0.15, 0.0]


def _samples(f, k, m=41):
    """Points along bar k's centre line and, for each chain the bar lies on or is welded to,
    where each point sits along that rod: ``(X (m, 3), [(chain, s (m,), leg (m,))])`` — for a
    continuous bar s is the arc length along the chain and leg 0; for a straight bar s is the
    chain position of its weld and leg the distance from the weld (the path through the joint)."""
    P, (i, j) = f.nodes, (int(f.bars[k, 0]), int(f.bars[k, 1]))
    t = np.linspace(0.0, 1.0, m)
    X = P[i] + t[:, None] * (P[j] - P[i])
    L = float(np.linalg.norm(P[j] - P[i]))
    out = []
    for ci, c in enumerate(f.chains):
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P[c], axis=0), axis=1))]
        pos = {int(v): float(arc[n]) for n, v in enumerate(c)}
        if f.bar_kind[k] != STRAIGHT:
            if i in pos and j in pos:
                out.append((ci, pos[i] + t * (pos[j] - pos[i]), 0.0 * t))
        else:
            for end, leg in ((i, t * L), (j, (1.0 - t) * L)):
                if end in pos:
                    out.append((ci, np.full(m, pos[end]), leg))
    return X, out


def _rods_meet_away_from_welds(f, a, b):
    """Independent physical check of two bars' rods (solid cylinders of their radii): do they
    meet (centre lines closer than D = r_a + r_b) at points that are not one piece of material,
    i.e. more than 2 D apart along every rod path that joins them? Under the bend rule (≤ 60°
    per node) a rod's own points that close in space are within 1.2 D of each other along it,
    so only a real crossing or a fold-back is reported. Brute force on sampled centre lines;
    shares no code with the crossing rule."""
    D = 0.5 * (f.diameter[a] + f.diameter[b])
    Xa, on_a = _samples(f, a)
    Xb, on_b = _samples(f, b)
    gap = np.linalg.norm(Xa[:, None] - Xb[None], axis=2)
    along = np.full(gap.shape, np.inf)
    for ca, sa, la in on_a:
        for cb, sb, lb in on_b:
            if ca == cb:
                path = np.abs(sa[:, None] - sb[None]) + la[:, None] + lb[None]
                along = np.minimum(along, path)
    return bool(((gap < D) & (along > 2.0 * D)).any())


def test_skipped_weld_pairs_never_hide_rods_that_meet():
    """The crossing rule's one-joint exception (``_one_joint``) against the physics. On random
    rebar frames that keep the bend, segment-length, insertion and straight-length rules (two
    zigzag chains joined by straight bars, some with a coil that runs into itself), every pair
    of bars whose rods really meet away from their welds (sampled, brute force) must be flagged
    by ``crossing_pairs``; the pairs it skips as one welded joint are counted too, so the
    property is exercised both ways."""
    rng = np.random.default_rng(7)
    fp = FabParams(reach_box=None)
    tried = skipped = meeting = 0
    for trial in range(150):
        d = float(rng.choice([0.006, 0.008, 0.010, 0.012]))
        P, straight = _zigzag_pair(rng)
        n = len(P) // 2
        chains = [list(range(n)), list(range(n, 2 * n))]
        if trial % 3 == 0:
            C = _coil(rng)
            chains.append(list(range(len(P), len(P) + len(C))))
            P = np.r_[P, C]
        f = Frame.from_chains(P, chains, straight, diameter=d)
        rep = check_report(f, fp)
        if not all(rep.checks[k]["passed"] for k in ("bend", "cont_min", "insert_back",
                                                     "insert_forw", "straight_min",
                                                     "straight_max")):
            continue
        tried += 1
        bars = f.bars
        x, y = np.triu_indices(len(bars), 1)
        share = (bars[x][:, :, None] == bars[y][:, None, :]).any((1, 2))
        x, y = x[~share], y[~share]
        dist = segment_distance(P[bars[x, 0]], P[bars[x, 1]], P[bars[y, 0]], P[bars[y, 1]])
        close = dist < f.diameter[x] + f.diameter[y]
        flagged = {tuple(sorted(p)) for p in crossing_pairs(f).tolist()}
        for a, b in zip(x[close].tolist(), y[close].tolist(), strict=True):
            meets = _rods_meet_away_from_welds(f, a, b)
            meeting += meets
            if (a, b) not in flagged:
                skipped += 1
                assert not meets, (trial, a, b, d)  # a real crossing skipped as a "joint"
    assert tried >= 60 and skipped >= 100 and meeting >= 10, (tried, skipped, meeting)
