"""Laplace-field toolpaths on a patch treated as a quad (RobotSculptor, thesis section 5.5).

* The patch's boundary loop (the longest, if there are several) is split by four *cutting
  points* c0..c3 (in loop order) into segments s_k = c_k -> c_{k+1}. The pair (s0, s2) gets the
  values 0 and 1; along s1 (from c1 to c2) the value rises as ``t**gamma`` and along s3 (from
  c3 to c0) it falls as ``(1 - t)**gamma``, t the arclength fraction and gamma the
  *distribution* (1: linear; other values bend the interpolation and pack the paths towards
  one side). Other boundary loops (holes) keep natural conditions.
* The harmonic field u (``Δu = 0``, cotangent Laplacian, :mod:`fabflow.nodes.field.laplace`)
  then lies in [0, 1] (maximum principle); its isolines run from s1 to s3 across the whole
  patch: they are the toolpaths.
* Automatic cutting points sit at quarter lengths of the loop; the quarter phase and the pair
  that gets 0/1 are chosen so that the paths run along a wanted direction: the patch's long
  axis (long paths, fewer starts and ends), its short axis, or a given vector.
* Levels: ``count`` isolines evenly spaced in u, or, from a tool width and an overlap fraction,
  a metric spacing ``w (1 - overlap)``: from a fine stack of isolines the next path is the
  farthest one whose Hausdorff distance to the previous path stays within the spacing (the
  first and last within half a spacing of s0 and s2), so neighbouring paths overlap by at
  least the requested fraction of the tool width everywhere, not just on average.
* Paths are resampled at ``step`` with their faces and barycentric coordinates; the cut
  direction is constant (all paths oriented alike, higher u on the left) or alternating.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from fabflow.nodes.field import isolines as isl
from fabflow.nodes.field import laplace as lk
from fabflow.nodes.geometry import operators as op

__all__ = ["ToolpathError", "QuadSetup", "quad_setup", "quad_field", "select_levels",
           "resample_on_mesh", "plan_toolpaths", "ToolpathSet", "hausdorff", "patch_axes",
           "toolpath_summary"]


class ToolpathError(ValueError):
    pass


class TinyPatch(ToolpathError):
    """A patch too small to carry a quad (fewer than four boundary vertices)."""


def _arclength(P: np.ndarray, closed: bool) -> np.ndarray:
    Q = np.vstack([P, P[:1]]) if closed else P
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))])


def longest_loop(V, F) -> np.ndarray:
    loops = op.boundary_loops(F)
    if not loops:
        raise ToolpathError("the patch has no boundary (a closed surface cannot be treated as "
                            "a quad): add strokes to sculpt.decompose, or leave out the base "
                            "with its max_tilt")
    lens = [_arclength(V[lp], True)[-1] for lp in loops]
    return loops[int(np.argmax(lens))]


def patch_axes(V: np.ndarray, F: np.ndarray):
    """Area-weighted principal axes (e1 long, e2 short, n normal) of a patch."""
    A = op.face_areas(V, F)
    C = V[F].mean(axis=1)
    c = (A[:, None] * C).sum(0) / max(A.sum(), 1e-300)
    X = C - c
    cov = (A[:, None, None] * X[:, :, None] * X[:, None, :]).sum(0)
    w, U = np.linalg.eigh(cov)
    n = U[:, 0]
    Nf = op.face_normals(V, F)
    if (A[:, None] * Nf).sum(0) @ n < 0:
        n = -n
    e1 = U[:, 2]
    e2 = np.cross(n, e1)
    return e1, e2, n, c


@dataclasses.dataclass
class QuadSetup:
    loop: np.ndarray  # boundary loop vertex ids (patch mesh)
    corners: np.ndarray  # (4,) positions in the loop (increasing, cyclic from corners[0])
    segments: list  # 4 arrays of vertex ids s0..s3 (end points included)
    ids: np.ndarray  # constrained vertex ids
    values: np.ndarray  # their values


def _segments(loop: np.ndarray, corners: np.ndarray) -> list[np.ndarray]:
    L = len(loop)
    segs = []
    for k in range(4):
        a, b = int(corners[k]), int(corners[(k + 1) % 4])
        n = (b - a) % L
        segs.append(loop[(a + np.arange(n + 1)) % L])
    return segs


def quad_setup(V, F, *, corners=None, direction=None, distribution: float = 1.0,
               phases: int = 24) -> QuadSetup:
    """Cutting points and Dirichlet values of a patch (see the module docstring).

    corners: four [x, y, z] points (snapped to the nearest boundary-loop vertices; s0 runs
        from the first to the second along the loop), or None for automatic quarter points.
    direction: wanted path direction (3,) for the automatic choice (default: the long axis).
    """
    V, F = op.as_arrays(V, F)
    loop = longest_loop(V, F)
    L = len(loop)
    if L < 4:
        raise TinyPatch(f"the patch boundary has only {L} vertices; need at least 4")
    P = V[loop]
    s = _arclength(P, True)
    total = s[-1]
    if corners is not None:
        c = np.asarray(corners, float)
        if c.shape != (4, 3) or not np.isfinite(c).all():
            raise ToolpathError(f"corners must be four [x, y, z] points, got shape {c.shape}")
        idx = cKDTree(P).query(c)[1]
        if len(np.unique(idx)) < 4:
            raise ToolpathError("two of the four corners snap to the same boundary vertex; "
                                "place them farther apart along the boundary")
        rel = (idx - idx[0]) % L
        order = np.argsort(rel)
        cs = idx[order]
        best = cs
    else:
        e1, e2, n, _ = patch_axes(V, F)
        t = e1 if direction is None else np.asarray(direction, float)
        t = t - (t @ n) * n
        if np.linalg.norm(t) < 1e-12:
            t = e1
        t = t / np.linalg.norm(t)
        best, best_score = None, -np.inf
        for ph in np.arange(phases) / phases * (total / 4):
            pos = ph + np.arange(4) * total / 4
            cs = np.searchsorted(s[:-1], pos, side="left") % L
            # snap to the nearest vertex by arclength
            prev = (cs - 1) % L
            d_here = np.abs(s[cs] - pos)
            d_prev = np.abs(pos - s[prev])
            cs = np.where(d_prev < d_here, prev, cs)
            if len(np.unique(cs)) < 4:
                continue
            cs = np.sort(cs)
            segs = _segments(loop, cs)
            for p in (0, 1):
                mids = [V[sg[len(sg) // 2]] for sg in segs]
                cents = [V[sg].mean(0) for sg in segs]
                v = mids[(p + 3) % 4] - mids[(p + 1) % 4]
                cc = cents[(p + 2) % 4] - cents[p]
                vn = v / max(np.linalg.norm(v), 1e-300)
                cn = cc / max(np.linalg.norm(cc), 1e-300)
                score = abs(vn @ t) - abs(cn @ t)
                if score > best_score + 1e-9:
                    best_score = score
                    best = np.roll(cs, -p)
        if best is None:
            raise ToolpathError("could not place four distinct cutting points on the boundary")
    segs = _segments(loop, best)
    ids, vals = [], []
    ids.append(segs[0])
    vals.append(np.zeros(len(segs[0])))
    ids.append(segs[2])
    vals.append(np.ones(len(segs[2])))
    for k, rising in ((1, True), (3, False)):
        sg = segs[k]
        if len(sg) <= 2:
            continue
        al = _arclength(V[sg], False)
        tt = al / max(al[-1], 1e-300)
        v = tt ** distribution if rising else (1.0 - tt) ** distribution
        ids.append(sg[1:-1])
        vals.append(v[1:-1])
    return QuadSetup(loop, np.asarray(best), segs, np.concatenate(ids), np.concatenate(vals))


def quad_field(V, F, q: QuadSetup) -> np.ndarray:
    """The harmonic field (n,) with the quad's Dirichlet values."""
    return lk.laplace_field(V, F, q.ids, q.values)


def _densify(P: np.ndarray, step: float, closed: bool = False) -> np.ndarray:
    """Points on the polyline P with gaps of at most ``step`` (vertices kept)."""
    if len(P) < 2:
        return P
    Q = np.vstack([P, P[:1]]) if closed else P
    d = Q[1:] - Q[:-1]
    k = np.maximum(1, np.ceil(np.linalg.norm(d, axis=1) / step).astype(np.int64))
    seg = np.repeat(np.arange(len(d)), k)
    start = np.cumsum(k) - k
    t = (np.arange(k.sum()) - np.repeat(start, k) + 1) / np.repeat(k, k)
    return np.vstack([Q[:1], Q[seg] + t[:, None] * d[seg]])


def hausdorff(A: np.ndarray, B: np.ndarray, ta=None, tb=None) -> float:
    ta = ta or cKDTree(A)
    tb = tb or cKDTree(B)
    return float(max(tb.query(A)[0].max(), ta.query(B)[0].max()))


def select_levels(V, F, u, q: QuadSetup, spacing: float, n_fine: int | None = None,
                  min_length: float = 0.0):
    """Levels (sorted) of the metric spacing rule and the fine isolines used.

    n_fine: size of the fine isoline stack (default: about 20 per expected path, at least
    240, at most 3000). Returns (levels, lines_by_level: dict level -> list[Isoline],
    warnings).
    """
    h = op.mean_edge_length(V, F)
    dens = max(h / 3, 1e-9)
    if n_fine is None:
        width = cKDTree(V[q.segments[0]]).query(V[q.segments[2]])[0].max()
        n_fine = int(np.clip(20 * width / spacing, 240, 3000))
    fine = (np.arange(n_fine) + 0.5) / n_fine
    ends = 0.5 ** np.arange(2, 10) / n_fine  # refined near 0 and 1 (first and last path)
    fine = np.unique(np.concatenate([fine, ends, 1.0 - ends]))
    lines = isl.scalar_isolines(V, F, u, fine)
    by: dict[float, list] = {}
    for ln in lines:
        by.setdefault(ln.value, []).append(ln)
    keys = sorted(by)
    # spacing is measured on all pieces (short ones are dropped only from the output, so
    # that pieces coming and going at holes do not look like jumps)
    clouds = [np.vstack([_densify(ln.points, dens, ln.closed) for ln in by[k]]) for k in keys]
    # points near the natural boundary (holes, other loops) do not count for the spacing: the
    # isolines meet it at any angle, pieces come and go there, and the neighbouring patch's
    # overlap covers it
    # (the points are only left out as queries; every point stays a possible nearest point)
    other = [lp for lp in op.boundary_loops(F) if not np.array_equal(lp, q.loop)]
    if other:
        nb = cKDTree(np.vstack([_densify(V[lp], dens, True) for lp in other]))
        queries = []
        for c in clouds:
            far = nb.query(c)[0] > 0.5 * spacing
            queries.append(c[far] if far.any() else c[:0])
    else:
        queries = clouds
    trees = [cKDTree(c) for c in clouds]
    warn = []
    seg0 = _densify(V[q.segments[0]], dens)
    seg2 = _densify(V[q.segments[2]], dens)

    def gap(a, ta, qa, b, tb, qb) -> float:
        d1 = tb.query(qa)[0].max() if len(qa) else 0.0
        d2 = ta.query(qb)[0].max() if len(qb) else 0.0
        return float(max(d1, d2))

    chosen: list[int] = []
    cur = (seg0, cKDTree(seg0), seg0)
    allow = 0.5 * spacing
    last = (seg2, cKDTree(seg2), seg2)
    i = 0
    while i < len(keys):
        if chosen and gap(*last, *cur) <= 0.5 * spacing:
            break
        j = i
        last_ok = None
        closing = None  # the first valid level that already reaches s2 (the last path)
        while j < len(keys):
            if gap(clouds[j], trees[j], queries[j], *cur) <= allow:
                last_ok = j
                if closing is None and gap(*last, clouds[j], trees[j], queries[j]) \
                        <= 0.5 * spacing:
                    closing = j
                j += 1
            else:
                break
        if last_ok is None:
            last_ok = i  # the fine stack is too coarse here: take the next one
            warn.append(float(keys[i]))
        if closing is not None:
            chosen.append(closing)
            break
        chosen.append(last_ok)
        cur, allow = (clouds[last_ok], trees[last_ok], queries[last_ok]), spacing
        i = last_ok + 1
    levels = [keys[k] for k in chosen]
    by = {k: [ln for ln in by[k] if ln.length >= min_length] for k in levels}
    levels = [k for k in levels if by[k]]
    msgs = []
    if warn:
        msgs.append(f"{len(warn)} neighbouring paths are farther apart than the spacing (the "
                    f"next fine isoline already was; u = {', '.join(f'{w:.3f}' for w in warn[:5])}"
                    f"{', ...' if len(warn) > 5 else ''}): the patch is irregular there")
    return levels, {k: by[k] for k in levels}, msgs


def _bary_in(Pt, A, B, C):
    v0, v1, v2 = B - A, C - A, Pt - A
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 ** 2
    den = np.where(np.abs(den) > 0, den, 1.0)
    b1 = (d11 * d20 - d01 * d21) / den
    b2 = (d00 * d21 - d01 * d20) / den
    b = np.stack([1 - b1 - b2, b1, b2], axis=1)
    b = np.clip(b, 0.0, 1.0)
    return b / b.sum(axis=1, keepdims=True)


def resample_on_mesh(V, F, P, faces, closed: bool, step: float):
    """Resample an isoline (points P, face of each segment) at ``step``: (points, faces,
    bary). Keeps both end points of open lines."""
    P = np.asarray(P, float)
    faces = np.asarray(faces, np.int64)
    s = _arclength(P, closed)
    total = s[-1]
    n = max(2, int(np.ceil(total / step)) + 1)
    if closed:
        t = np.linspace(0, total, n, endpoint=False)
        Q = np.vstack([P, P[:1]])
        segf = faces
    else:
        t = np.linspace(0, total, n)
        Q = P
        segf = faces[:-1] if len(faces) == len(P) else faces
    i = np.clip(np.searchsorted(s, t, side="right") - 1, 0, len(Q) - 2)
    seglen = np.maximum(s[i + 1] - s[i], 1e-300)
    a = np.clip((t - s[i]) / seglen, 0, 1)
    pts = Q[i] * (1 - a)[:, None] + Q[i + 1] * a[:, None]
    fid = segf[np.clip(i, 0, len(segf) - 1)]
    tri = V[F[fid]]
    bary = _bary_in(pts, tri[:, 0], tri[:, 1], tri[:, 2])
    return pts, fid, bary


@dataclasses.dataclass
class ToolpathSet:
    lines: list  # (k, 3) resampled paths, in cutting order
    faces: list  # (k,) patch faces
    bary: list  # (k, 3)
    closed: list
    levels: list  # isovalue of each path
    field: np.ndarray  # (n,) the Laplace field
    quad: QuadSetup
    spacing: float | None
    max_gap: float  # largest Hausdorff distance between neighbouring paths
    warnings: list


def plan_toolpaths(V, F, *, corners=None, direction=None, distribution: float = 1.0,
                   count: int = 0, tool_width: float = 0.02, overlap: float = 0.3,
                   alternate: bool = True, step: float = 0.002, min_length: float | None = None,
                   n_fine: int | None = None) -> ToolpathSet:
    """Toolpaths of one patch (see the module docstring). count > 0: that many levels evenly
    spaced in u; count = 0: metric spacing tool_width * (1 - overlap)."""
    V, F = op.as_arrays(V, F)
    q = quad_setup(V, F, corners=corners, direction=direction, distribution=distribution)
    u = quad_field(V, F, q)
    minl = tool_width if min_length is None else min_length
    warnings: list[str] = []
    spacing = None
    if count > 0:
        lv = (np.arange(int(count)) + 0.5) / int(count)
        found = isl.scalar_isolines(V, F, u, lv)
        by: dict[float, list] = {}
        for ln in found:
            if ln.length >= minl:
                by.setdefault(ln.value, []).append(ln)
        levels = [float(v) for v in lv if float(v) in by]
        if len(levels) < count:
            warnings.append(f"{count - len(levels)} of {count} levels gave no path longer "
                            f"than {minl:.3g} m")
    else:
        spacing = tool_width * (1.0 - overlap)
        levels, by, w = select_levels(V, F, u, q, spacing, n_fine=n_fine, min_length=minl)
        warnings += w
    lines, faces, bary, closed, lvl = [], [], [], [], []
    for k, c in enumerate(levels):
        pieces = by[c]
        for ln in pieces:
            p, f, b = resample_on_mesh(V, F, ln.points, ln.faces, ln.closed, step)
            if alternate and k % 2 == 1 and not ln.closed:
                p, f, b = p[::-1], f[::-1], b[::-1]
            lines.append(p)
            faces.append(f)
            bary.append(b)
            closed.append(bool(ln.closed))
            lvl.append(float(c))
    max_gap = 0.0
    ulev = sorted(set(lvl))
    for a, b in zip(ulev[:-1], ulev[1:], strict=True):
        A = np.vstack([_densify(x, step / 4) for x, v in zip(lines, lvl, strict=True) if v == a])
        B = np.vstack([_densify(x, step / 4) for x, v in zip(lines, lvl, strict=True) if v == b])
        max_gap = max(max_gap, hausdorff(A, B))
    return ToolpathSet(lines, faces, bary, closed, lvl, u, q, spacing, max_gap, warnings)


def toolpath_summary(res: ToolpathSet, V, ids: list, *, tool_width: float, overlap: float,
                     count: int) -> tuple[dict, dict]:
    """The figures and checks of one patch's toolpaths (``ids`` the paths' ids; the overlap
    check only when the spacing came from tool_width and overlap, ``count`` 0)."""
    lengths = [float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) for p in res.lines]
    figs = {"path_ids": ids, "isovalues": [round(v, 5) for v in res.levels],
            "spacing_target": res.spacing, "max_neighbour_gap": res.max_gap,
            "min_overlap_fraction": 1.0 - res.max_gap / tool_width if len(res.lines) > 1
            else None,
            "total_length": float(sum(lengths)),
            "mean_length": float(np.mean(lengths)) if lengths else 0.0,
            "samples": int(sum(len(p) for p in res.lines)),
            "cutting_points": V[res.quad.loop[res.quad.corners]].tolist()}
    checks = {}
    if count == 0 and len(res.lines) > 1:
        checks["overlap"] = {"passed": bool(res.max_gap <= res.spacing * (1 + 1e-6) + 1e-9),
                             "required": overlap,
                             "achieved": figs["min_overlap_fraction"]}
    return figs, checks
