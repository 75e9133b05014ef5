"""Isolines of piecewise-linear fields: vertex scalar fields and periodic stripe phases.

Both cases run through one extractor working on *halfedge values*: every halfedge (face f,
corner k -> k+1) carries the values of the field at its two ends **as seen from face f**. For a
vertex field they are the vertex values; for a stripe pattern (:mod:`.stripes`) they are the
per-corner phase α of the face, the third edge ending at ``α_0 + 2π n_f``.

* Crossings: a level c crosses a halfedge with end values (u, v) iff ``min < c <= max``. This is
  the symbolic perturbation "f == c counts as f > c" (every vertex value is lifted by an
  infinitesimal ε), so a level exactly at a vertex never produces a crossing on both of its
  edges with a dangling zero-length piece; the crossing lies at the vertex itself (t = 0 or 1).
  Consecutive points that coincide (a line running through a vertex) are merged into one, and
  lines that collapse to a point (a level equal to a local maximum at one vertex) are dropped.
* Stitching: a crossing is identified by its undirected edge and its rank along the edge (from
  the lower vertex id), so the two faces of an edge meet in the same point. In each face the
  crossings of one level are paired into segments (in a face of a linear field there are exactly
  two). Unpaired crossings, which only occur in the branch faces of a stripe pattern (n_f ≠ 0:
  forks and ends of stripes), are joined to the face's centroid, where the polyline ends.
  Segments are chained into polylines in O(number of points) (a Python loop over points).
* Output: ordered polylines, closed ones without a repeated end point. ``faces[i]`` is the face
  containing the segment from point i to point i+1 (the last point of an open line: the face
  of its last segment) and ``bary[i]`` the barycentric coordinates of point i in that face.
  Scalar isolines are oriented with the higher values on their left (seen from the side the
  face normals point to). Stripe isolines have no global orientation (the phase's sign is per
  face).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from fabflow.nodes.geometry import halfedge as he
from fabflow.nodes.geometry import operators as op

__all__ = ["Isoline", "scalar_isolines", "stripe_isolines", "isolines_from_halfedge_values",
           "levels_for", "to_polylines"]

TWO_PI = 2.0 * np.pi


@dataclasses.dataclass
class Isoline:
    """One polyline on a mesh: points (k, 3), faces (k,), bary (k, 3), closed, value."""

    points: np.ndarray
    faces: np.ndarray
    bary: np.ndarray
    closed: bool
    value: float

    @property
    def length(self) -> float:
        p = self.points
        if len(p) < 2:
            return 0.0
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        if self.closed:
            seg += np.linalg.norm(p[0] - p[-1])
        return float(seg)


def levels_for(f, values=None, count: int | None = None, spacing: float | None = None,
               offset: float = 0.0) -> np.ndarray:
    """Sorted unique isovalues: ``values`` as given; or ``count`` levels evenly inside the
    range, ``min + (k+1)(max−min)/(count+1)``, k < count (extremes excluded); or every
    ``offset + k·spacing`` inside ``[min, max]``."""
    f = np.asarray(f, dtype=np.float64)
    if values is not None:
        lv = np.asarray(values, dtype=np.float64).reshape(-1)
    elif count is not None:
        lo, hi = float(f.min()), float(f.max())
        lv = lo + (np.arange(int(count)) + 1.0) * (hi - lo) / (int(count) + 1.0)
    elif spacing is not None:
        if not spacing > 0:
            raise ValueError(f"spacing must be > 0, got {spacing}")
        lo, hi = float(f.min()), float(f.max())
        k0 = np.ceil((lo - offset) / spacing)
        k1 = np.floor((hi - offset) / spacing)
        lv = offset + np.arange(k0, k1 + 1) * spacing
    else:
        raise ValueError("give values, count or spacing")
    if not np.all(np.isfinite(lv)):
        raise ValueError("isovalues must be finite")
    return np.unique(lv)


def _crossings(va, vb, levels, period):
    """Per halfedge: first level index and count of levels c with min < c <= max."""
    lo, hi = np.minimum(va, vb), np.maximum(va, vb)
    if period is None:
        i0 = np.searchsorted(levels, lo, side="right")
        i1 = np.searchsorted(levels, hi, side="right")
    else:
        i0 = np.floor(lo / period).astype(np.int64) + 1
        i1 = np.floor(hi / period).astype(np.int64) + 1
    return i0.astype(np.int64), (i1 - i0).astype(np.int64)


class _Crossings(NamedTuple):
    """The level crossings of the halfedges, one row per (halfedge, level), and the nodes
    (crossings identified across the two faces of an edge)."""

    h: np.ndarray  # (total,) halfedge
    lev: np.ndarray  # (total,) level index
    c: np.ndarray  # (total,) level value
    t: np.ndarray  # (total,) position along the halfedge, from its tail
    node: np.ndarray  # (total,) node id
    na: np.ndarray  # (nodes,) the node's edge: tail vertex
    nb: np.ndarray  # (nodes,) head vertex
    nt: np.ndarray  # (nodes,) position from na to nb


def _crossing_nodes(conn: he.Connectivity, nh: int, va, vb, levels, period
                    ) -> _Crossings | None:
    """Every crossing of a level with one of the ``nh`` halfedges and its node, identified by
    its undirected edge and its rank along the edge from the lower vertex id; None if none."""
    i0, cnt = _crossings(va, vb, levels, period)
    total = int(cnt.sum())
    if total == 0:
        return None
    h = np.repeat(np.arange(nh), cnt)
    starts = np.cumsum(cnt) - cnt
    j = np.arange(total) - np.repeat(starts, cnt)
    lev = i0[h] + j
    c = levels[lev] if period is None else lev * period
    a, b = va[h], vb[h]
    t = np.clip((c - a) / (b - a), 0.0, 1.0)
    ch = cnt[h]
    ra = np.where(a < b, j, ch - 1 - j)  # rank from the tail
    tail, head = conn.tail[h], conn.head[h]
    r = np.where(tail < head, ra, ch - 1 - ra)  # rank from the lower vertex id
    kmax = int(cnt.max()) + 1
    key = conn.edge[h] * kmax + r
    _, first, node = np.unique(key, return_index=True, return_inverse=True)
    # node geometry (from its first halfedge occurrence)
    return _Crossings(h, lev, c, t, node.reshape(-1), tail[first], head[first], t[first])


def _segments(x: _Crossings, lone_faces):
    """Segments (node a, node b, face, level value) from pairing the crossings of one level
    inside each face in boundary order; unpaired crossings (and all crossings of
    ``lone_faces``) are joined to a centroid node ``nn + i`` of their face ``cen_f[i]``."""
    total = x.h.size
    nn = x.na.size
    face = x.h // 3
    pos = (x.h % 3) + x.t  # boundary order: halfedge, then distance from its tail
    order = np.lexsort((pos, x.lev, face))
    fs, ls = face[order], x.lev[order]
    newgrp = np.ones(total, bool)
    newgrp[1:] = (fs[1:] != fs[:-1]) | (ls[1:] != ls[:-1])
    gid = np.cumsum(newgrp) - 1
    gstart = np.flatnonzero(newgrp)
    g = np.arange(total) - gstart[gid]
    gsize = np.diff(np.append(gstart, total))[gid]
    first_of_pair = (g % 2 == 0) & (g + 1 < gsize)
    lone = (g % 2 == 0) & (g + 1 >= gsize)
    if lone_faces is not None:
        isl = np.asarray(lone_faces, bool).reshape(-1)[fs]
        first_of_pair &= ~isl
        lone |= isl
    p0 = order[first_of_pair]
    p1 = order[np.flatnonzero(first_of_pair) + 1]
    seg_a, seg_b, seg_f, seg_v = x.node[p0], x.node[p1], face[p0], x.c[p0]
    lone_idx = order[lone]
    nl = lone_idx.size
    cen_f = face[lone_idx]
    if nl:
        seg_a = np.concatenate([seg_a, x.node[lone_idx]])
        seg_b = np.concatenate([seg_b, nn + np.arange(nl)])
        seg_f = np.concatenate([seg_f, cen_f])
        seg_v = np.concatenate([seg_v, x.c[lone_idx]])
    return seg_a, seg_b, seg_f, seg_v, cen_f


def _incidence(seg_a, seg_b, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """(n_nodes, 2) the segments at each node (at most two, -1: none) and each node's degree."""
    ns = seg_a.size
    ends = np.concatenate([seg_a, seg_b])
    sid = np.concatenate([np.arange(ns), np.arange(ns)])
    o = np.argsort(ends, kind="stable")
    ends, sid = ends[o], sid[o]
    deg = np.bincount(ends, minlength=n_nodes)
    inc = np.full((n_nodes, 2), -1, np.int64)
    st = np.cumsum(deg) - deg
    slot = np.arange(ends.size) - st[ends]
    ok = slot < 2
    inc[ends[ok], slot[ok]] = sid[ok]
    return inc, deg


def _chains(seg_a, seg_b, n_nodes: int) -> list[tuple[list[int], list[int], bool]]:
    """Segments chained into (nodes, segments, closed): open chains from their degree-1 ends
    first, then the closed loops (Python loop, O(points))."""
    inc, deg = _incidence(seg_a, seg_b, n_nodes)
    inc_l = inc.tolist()
    sa, sb = seg_a.tolist(), seg_b.tolist()
    ns = seg_a.size
    used = bytearray(ns)
    chains: list[tuple[list[int], list[int], bool]] = []

    def walk(start: int, seg0: int) -> tuple[list[int], list[int]]:
        nodes, segs = [start], []
        cur, s = start, seg0
        while s >= 0 and not used[s]:
            used[s] = 1
            segs.append(s)
            nxt = sb[s] if sa[s] == cur else sa[s]
            nodes.append(nxt)
            cur = nxt
            i0_, i1_ = inc_l[cur]
            s = i1_ if i0_ == s else i0_
        return nodes, segs

    deg_l = np.minimum(deg, 2)
    for v in np.flatnonzero(deg_l == 1).tolist():
        s0 = inc_l[v][0]
        if s0 >= 0 and not used[s0]:
            nodes, segs = walk(v, s0)
            chains.append((nodes, segs, False))
    for s0 in range(ns):
        if not used[s0]:
            nodes, segs = walk(sa[s0], s0)
            closed = nodes[-1] == nodes[0] and len(segs) > 1
            if closed:
                nodes = nodes[:-1]
            chains.append((nodes, segs, closed))
    return chains


class _Nodes(NamedTuple):
    """Every node's point and where it lies: on edge (a, b) at t, or a centroid (a = b = -1)."""

    P: np.ndarray
    a: np.ndarray
    b: np.ndarray
    t: np.ndarray


def _node_table(V, F, x: _Crossings, cen_f) -> _Nodes:
    nn, nl = x.na.size, cen_f.size
    P = np.empty((nn + nl, 3))
    P[:nn] = V[x.na] * (1.0 - x.nt)[:, None] + V[x.nb] * x.nt[:, None]
    if nl:
        P[nn:] = V[F[cen_f]].mean(axis=1)
    return _Nodes(P, np.concatenate([x.na, np.full(nl, -1)]),
                  np.concatenate([x.nb, np.full(nl, -1)]), np.concatenate([x.nt, np.zeros(nl)]))


def _chain_isoline(nodes, segs, closed: bool, seg_f, seg_v, nd: _Nodes, V, F, tol: float,
                   grad_dir) -> Isoline | None:
    """One chain as an Isoline (oriented if ``grad_dir``, coincident consecutive points
    merged); None if it collapses."""
    nodes = np.asarray(nodes, np.int64)
    segs = np.asarray(segs, np.int64)
    if segs.size == 0:
        return None
    sf = seg_f[segs]
    pf = sf if closed else np.append(sf, sf[-1])
    pts = nd.P[nodes]
    if grad_dir is not None:
        nodes, pf, pts = _orient(nodes, pf, pts, closed, grad_dir, V, F)
    # merge coincident consecutive points (keep the later one and its face)
    if len(pts) > 1:
        nxt = np.roll(pts, -1, axis=0)
        d = np.linalg.norm(nxt - pts, axis=1)
        keep = d > tol
        if not closed:
            keep[-1] = True
        nodes, pf, pts = nodes[keep], pf[keep], pts[keep]
    if (closed and len(pts) < 3) or len(pts) < 2:
        return None
    bary = _bary(nodes, pf, nd.a, nd.b, nd.t, F)
    return Isoline(pts, pf.astype(np.int64), bary, bool(closed), float(seg_v[segs[0]]))


def isolines_from_halfedge_values(V, F, va, vb, *, levels=None, period: float | None = None,
                                  conn: he.Connectivity | None = None,
                                  orient: bool = False, lone_faces=None) -> list[Isoline]:
    """Isolines of per-face linear data given on halfedges (see the module docstring).

    va, vb: (m, 3) values at the start and end of halfedge (f, k) = corner k -> k+1.
    levels: sorted isovalues, or period: every multiple of ``period`` is a level.
    orient: turn every line so that larger values lie on its left (consistent data only).
    lone_faces: (m,) bool, faces whose crossings are not paired but all joined to the centroid
    (faces where the data are not one linear function, e.g. sheet flips of a stripe pattern).
    """
    V, F = op.as_arrays(V, F)
    m = F.shape[0]
    if m == 0:
        return []
    conn = conn or he.connectivity(F, V.shape[0])
    va = np.asarray(va, dtype=np.float64).reshape(-1)
    vb = np.asarray(vb, dtype=np.float64).reshape(-1)
    if levels is not None:
        levels = np.asarray(levels, dtype=np.float64).reshape(-1)
        if levels.size == 0:
            return []
    x = _crossing_nodes(conn, 3 * m, va, vb, levels, period)
    if x is None:
        return []
    seg_a, seg_b, seg_f, seg_v, cen_f = _segments(x, lone_faces)
    chains = _chains(seg_a, seg_b, x.na.size + cen_f.size)
    if not chains:
        return []
    nd = _node_table(V, F, x, cen_f)
    scale = float(np.abs(V).max()) if V.size else 1.0
    tol = 1e-12 * max(scale, 1e-300)
    grad_dir = _face_value_gradients(V, F, va.reshape(m, 3)) if orient else None
    out: list[Isoline] = []
    for nodes, segs, closed in chains:
        line = _chain_isoline(nodes, segs, closed, seg_f, seg_v, nd, V, F, tol, grad_dir)
        if line is not None:
            out.append(line)
    return out


def _bary(nodes, faces, node_a, node_b, node_t, F):
    k = nodes.size
    bary = np.zeros((k, 3))
    ia, ib = node_a[nodes], node_b[nodes]
    fv = F[faces]
    cen = ia < 0
    ma = fv == ia[:, None]
    mb = fv == ib[:, None]
    bary += ma * (1.0 - node_t[nodes])[:, None]
    bary += mb * node_t[nodes][:, None]
    bary[cen] = 1.0 / 3.0
    return bary


def _face_value_gradients(V, F, vals):
    """Per-face gradient of the linear interpolant of corner values, (m, 3)."""
    P = V[F]
    n2 = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    a2 = np.einsum("ij,ij->i", n2, n2)
    a2 = np.where(a2 > 0, a2, 1.0)
    g = np.zeros((F.shape[0], 3))
    for k in range(3):
        e = P[:, (k + 2) % 3] - P[:, (k + 1) % 3]  # edge opposite corner k
        g += vals[:, k:k + 1] * np.cross(n2, e) / a2[:, None]
    return g, n2


def _orient(nodes, pf, pts, closed, grad_dir, V, F):
    g, n2 = grad_dir
    d = np.diff(pts, axis=0) if not closed else np.roll(pts, -1, axis=0) - pts
    segf = pf[: len(d)]
    left = np.cross(n2[segf], d)
    score = float(np.einsum("ij,ij->", left, g[segf]))
    if score >= 0:
        return nodes, pf, pts
    if closed:
        k = len(nodes)
        idx = (-np.arange(k)) % k
        nn_ = nodes[idx]
        # outgoing segment of new point i joins old points -i and -i-1: old face index -i-1
        pf2 = pf[(-np.arange(k) - 1) % k]
        return nn_, pf2, pts[idx]
    k = len(nodes)
    segs_faces = pf[:-1][::-1]
    pf2 = np.append(segs_faces, segs_faces[-1])
    return nodes[::-1], pf2, pts[::-1]


def scalar_isolines(V, F, f, levels) -> list[Isoline]:
    """Isolines of a per-vertex scalar field ``f`` (n,) at the given isovalues."""
    V, F = op.as_arrays(V, F)
    f = np.asarray(f, dtype=np.float64).reshape(-1)
    if f.size != V.shape[0]:
        raise ValueError(f"field has {f.size} values for {V.shape[0]} vertices")
    lv = np.unique(np.asarray(levels, dtype=np.float64).reshape(-1))
    fa = f[F]
    return isolines_from_halfedge_values(V, F, fa, fa[:, [1, 2, 0]], levels=lv, orient=True)


def stripe_isolines(V, F, alpha, fork=None, alpha_end=None, *, offset: float = 0.0,
                    lone_faces=None) -> list[Isoline]:
    """Stripes ``alpha ≡ offset (mod 2π)`` of a per-corner phase (m, 3) (see :mod:`.stripes`).

    fork: (m,) n_f per face (the edge corner 2 -> corner 0 ends at ``alpha_0 + 2π n_f``);
    omitted = 0. alpha_end: (m, 3) per-halfedge end phases (:func:`.stripes.face_texture`);
    when given it replaces the values derived from alpha and fork, and faces where it does not
    continue alpha (sheet flips inside singular faces) have all their crossings joined to the
    centroid, where the stripes end. offset: phase of the isolines in radians (π for the
    mid-lines). Each polyline's value is the offset.
    """
    V, F = op.as_arrays(V, F)
    al = np.asarray(alpha, dtype=np.float64).reshape(-1, 3) - offset
    if al.shape[0] != F.shape[0]:
        raise ValueError(f"alpha has {al.shape[0]} rows for {F.shape[0]} faces")
    chain = al[:, [1, 2, 0]].copy()
    if fork is not None:
        chain[:, 2] += TWO_PI * np.asarray(fork, dtype=np.float64).reshape(-1)
    if alpha_end is not None:
        end = np.asarray(alpha_end, dtype=np.float64).reshape(-1, 3) - offset
        if lone_faces is None:
            gap = np.abs(end - chain)
            lone_faces = (gap > 1e-9 * np.maximum(1.0, np.abs(chain))).any(axis=1)
    else:
        end = chain
    lines = isolines_from_halfedge_values(V, F, al, end, period=TWO_PI, lone_faces=lone_faces)
    for ln in lines:
        ln.value = float(offset)
    return lines


def to_polylines(lines: list[Isoline], mesh=None, name: str = ""):
    """Pack isolines into a :class:`fabflow.nodes.types.Polylines`."""
    from fabflow.nodes.types import Polylines

    return Polylines(lines=[ln.points for ln in lines], closed=[ln.closed for ln in lines],
                     faces=[ln.faces for ln in lines], bary=[ln.bary for ln in lines],
                     values=[ln.value for ln in lines], mesh=mesh, name=name)
