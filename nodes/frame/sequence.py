"""FrameForm step 6 (``frame.sequence``): the fabrication order of a unit, as JSON.

The Mesh Mould process builds a unit bar by bar:

1. the first continuous bar (the lowest; the supports) is pre-bent by hand and fixed;
2. every next continuous bar is the one joined by straight bars to the part already built
   whose lowest node is lowest (ties: the most straight bars to the built part). It is fed
   through the head from one end; at each of its nodes the robot

   ``move`` to the node, ``align`` the bar, ``bend`` it by the angle between the previous and
   the next segment in the bending plane, and, where a straight bar joins the node to the
   built part, ``align_insertion`` (the insertion direction), ``insert`` the straight bar
   (its length), ``clamp``, ``cross_weld`` both ends, ``cut`` the straight bar, ``move_on``.

   Straight bars are inserted bottom-most first within a step (the order of the nodes along
   the bar is chosen so that the bar is fed from its lower end).

Output: :class:`FabSequence` (JSON with one entry per step and per operation, coordinates in
metres, angles in degrees), which a robot program generator can read.
"""

from __future__ import annotations

import numpy as np

from .types import STRAIGHT, FabSequence, Frame

__all__ = ["FabSequence", "fabrication_sequence"]


def _r(x):
    return [round(float(v), 6) for v in np.asarray(x).reshape(-1)]


def _bend(P, l, i, k):
    """Bending angle (deg) at i between l→i and i→k, and the bending-plane normal."""
    a, b = P[i] - P[l], P[k] - P[i]
    c = float(np.dot(a, b) / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-300))
    n = np.cross(a, b)
    nn = np.linalg.norm(n)
    return float(np.degrees(np.arccos(np.clip(c, -1, 1)))), (n / nn if nn > 1e-12 else n)


def fabrication_sequence(frame: Frame) -> FabSequence:
    """The order of operations for one frame (see the module docstring)."""
    P = frame.nodes
    chains = [np.asarray(c) for c in frame.chains]
    if not chains:
        raise ValueError("the frame has no continuous bars to sequence")
    chain_of = np.full(frame.n_nodes, -1)
    for ci, c in enumerate(chains):
        chain_of[c] = np.where(chain_of[c] < 0, ci, chain_of[c])
    sb = np.flatnonzero(frame.bar_kind == STRAIGHT)
    B = frame.bars[sb]
    low = [float(P[c, 2].min()) for c in chains]
    built = np.zeros(len(chains), bool)
    first = int(np.argmin(low))
    order = [first]
    built[first] = True
    while not built.all():
        best = None
        for ci in np.flatnonzero(~built):
            ca, cb = chain_of[B[:, 0]], chain_of[B[:, 1]]
            links = int(np.sum(((ca == ci) & built[cb]) | ((cb == ci) & built[ca])))
            key = (links == 0, low[ci], -links)
            if best is None or key < best[0]:
                best = (key, int(ci))
        order.append(best[1])
        built[best[1]] = True
    steps = []
    c0 = chains[first]
    if P[c0[-1], 2] < P[c0[0], 2]:
        c0 = c0[::-1]
    pre = {"step": 0, "action": "prebend_by_hand", "continuous_bar": first,
           "nodes": [int(x) for x in c0], "points": [_r(P[x]) for x in c0],
           "length": float(np.sum(np.linalg.norm(np.diff(P[c0], axis=0), axis=1))),
           "bends": []}
    for j in range(1, len(c0) - 1):
        ang, nrm = _bend(P, c0[j - 1], c0[j], c0[j + 1])
        pre["bends"].append({"node": int(c0[j]), "angle": round(ang, 3), "plane": _r(nrm)})
    steps.append(pre)
    done = {first}
    inserted = 0
    for si, ci in enumerate(order[1:], start=1):
        c = chains[ci]
        if P[c[-1], 2] < P[c[0], 2] or (abs(P[c[-1], 2] - P[c[0], 2]) < 1e-9 and c[-1] < c[0]):
            c = c[::-1]
        ops = []
        for j, i in enumerate(c):
            i = int(i)
            ops.append({"op": "move", "node": i, "point": _r(P[i])})
            ops.append({"op": "align", "node": i})
            if 0 < j < len(c) - 1:
                ang, nrm = _bend(P, c[j - 1], i, c[j + 1])
                ops.append({"op": "bend", "node": i, "angle": round(ang, 3), "plane": _r(nrm)})
            mine = np.flatnonzero((B[:, 0] == i) | (B[:, 1] == i))
            for r in mine:
                other = int(B[r, 1] if B[r, 0] == i else B[r, 0])
                if chain_of[other] not in done:
                    continue  # inserted later, when its other bar is built
                d = P[other] - P[i]
                L = float(np.linalg.norm(d))
                ops += [{"op": "align_insertion", "node": i, "direction": _r(d / max(L, 1e-300))},
                        {"op": "insert", "straight_bar": int(sb[r]), "from": i, "to": other,
                         "length": round(L, 6)},
                        {"op": "clamp", "node": i},
                        {"op": "cross_weld", "nodes": [i, other],
                         "points": [_r(P[i]), _r(P[other])]},
                        {"op": "cut", "straight_bar": int(sb[r])}]
                inserted += 1
            ops.append({"op": "move_on", "node": i})
        steps.append({"step": si, "action": "attach_continuous_bar", "continuous_bar": int(ci),
                      "nodes": [int(x) for x in c], "operations": ops})
        done.add(int(ci))
    figs = {"steps": len(steps), "continuous_bars": len(chains),
            "straight_bars": int(len(sb)), "straight_bars_inserted": inserted,
            "unit": int(frame.unit[0]) if frame.n_nodes else 0}
    if inserted != len(sb):
        figs["warning"] = (f"{len(sb) - inserted} straight bars join bars that are never both "
                           "built (e.g. both ends on one bar)")
    return FabSequence(steps, figs, name=f"{frame.name or 'frame'}_sequence")
