"""FrameForm step 2 (``frame.decompose``): cut the surface into fabricable units.

Cuts from seed points
    A seed (a 3D point, snapped to the surface; farther than ``seed_tol`` is an error) picks
    the stripe isoline through it: the isoline of the chosen stripe family (``straight``: cuts
    run across the continuous bars, along the straight bars; ``continuous``: along the
    continuous bars) at the phase the pattern has at the seed. The isoline is walked from the
    seed in both directions until it reaches the boundary or an earlier cut. A walk that closes
    on itself or ends inside the surface (at a fork of the stripes) is an error naming the seed.

Cuts on mesh edges
    Every isoline point lies on a mesh edge; it is snapped to the nearer end of that edge, so
    consecutive points give a path of mesh edges. An isoline that crosses an earlier cut
    crosses one of its edges, whose both ends belong to that cut: the walk stops exactly on
    it. The surface is then cut open along the cut edges (vertices are duplicated per side),
    and the units are the connected components. Neighbouring units share the cut's vertices
    exactly, which the zipper of ``frame.parameterize`` relies on. The cut is as fine as the
    mesh (a few millimetres on the demo shapes).

Automatic mode (simplification of the thesis's criterion, documented here)
    Cuts are added until every unit (i) fits the robot's reach box (axis-aligned extents, the
    rule ``frame.check`` evaluates) and (ii) can be built from one approach direction without
    the head colliding with the already built part. (ii) is simplified to two tests: the unit's
    normals all lie within ``head_angle`` of the unit's mean normal (the head approaches along
    it), and a ray from every (sampled) vertex along that direction, offset by ``head_clearance``
    from the surface, hits no other part of the unit within ``head_length`` (the already built
    part is approximated by the whole unit: conservative). Candidates on a band (two or more
    boundary loops, e.g. the stool): ``k`` cuts of the straight family seeded evenly along the
    lowest boundary loop (k = 1, 2, ...; with the default 75° the stool needs three), and rows
    of continuous-family cuts when a unit is too tall. On a disk (one loop, e.g. the wall):
    grids of ``k_c`` continuous-family by ``k_s`` straight-family cuts, fewest units first
    (the 1.5 m wall needs 2 x 2 for the 1 m reach box).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from fabflow.nodes.field import isolines as ik
from fabflow.nodes.geometry import operators as op
from fabflow.nodes.types import Mesh, Patch, Polylines

from .types import Decomposition, FrameStripes

__all__ = ["DecomposeError", "Cut", "Decomposition", "trace_cut", "cut_open", "decompose",
           "auto_decompose", "unit_criteria"]


class DecomposeError(ValueError):
    """Bad seeds or cuts; the message names the seed and what to change."""


@dataclasses.dataclass
class Cut:
    """A cut: ``path`` mesh vertex ids (an edge path), ``points`` its isoline points (3D),
    ``ends`` what each end reached (``"boundary"`` or ``"cut k"``), ``seed``, ``family``."""

    path: np.ndarray
    points: np.ndarray
    ends: tuple
    seed: np.ndarray
    family: str


# ---------------------------------------------------------------------------------------------
def _closest_point(V, F, p):
    """Closest surface points of query points p (k, 3): (points, distances, faces).

    Candidate faces: those around the 12 nearest vertices; per face the exact closest point
    (inside the triangle, or on the nearest edge)."""
    from scipy.spatial import cKDTree

    p = np.asarray(p, float).reshape(-1, 3)
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    _, nb = cKDTree(V).query(p, k=min(12, len(V)))
    nb = np.atleast_2d(nb)
    vf = sp.csr_matrix((np.ones(F.size), (F.reshape(-1), np.repeat(np.arange(len(F)), 3))),
                       shape=(len(V), len(F)))
    out_c, out_d, out_f = [], [], []
    for q, vs in zip(p, nb, strict=True):
        cand = np.unique(vf[vs].indices)
        T = V[F[cand]]
        b = _bary(np.repeat(q[None], len(cand), 0), T)
        inside = (b >= 0).all(1)
        best = (np.inf, None, -1)
        if inside.any():
            C = np.einsum("ik,ikj->ij", b[inside], T[inside])
            d = np.linalg.norm(C - q, axis=1)
            i = int(np.argmin(d))
            best = (float(d[i]), C[i], int(cand[inside][i]))
        for a_, b_ in ((0, 1), (1, 2), (2, 0)):
            A, B = T[:, a_], T[:, b_]
            e = B - A
            t = np.clip(np.einsum("ij,ij->i", q - A, e) / np.maximum(
                np.einsum("ij,ij->i", e, e), 1e-300), 0, 1)
            C = A + t[:, None] * e
            d = np.linalg.norm(C - q, axis=1)
            i = int(np.argmin(d))
            if d[i] < best[0] - 1e-15:
                best = (float(d[i]), C[i], int(cand[i]))
        out_d.append(best[0])
        out_c.append(best[1])
        out_f.append(best[2])
    return np.asarray(out_c).reshape(-1, 3), np.asarray(out_d), np.asarray(out_f, np.int64)


def _bary(P, tri):
    """Barycentric coordinates of points P (k, 3) in triangles tri (k, 3, 3)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, P - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = np.where(np.abs(d00 * d11 - d01**2) > 0, d00 * d11 - d01**2, 1.0)
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    return np.stack([1 - w1 - w2, w1, w2], axis=1)


def _snap(F, faces, bary):
    """Vertex nearest (largest barycentric weight) to each isoline point."""
    return F[faces, np.argmax(bary, axis=1)]


def _clean_path(path):
    """Drop repeated vertices and loops from a vertex sequence (keeps a simple path)."""
    out: list[int] = []
    pos: dict[int, int] = {}
    for v in path:
        v = int(v)
        if v in pos:  # a loop back to an earlier vertex: cut it out
            k = pos[v]
            for w in out[k + 1:]:
                pos.pop(w, None)
            out = out[:k + 1]
            continue
        pos[v] = len(out)
        out.append(v)
    return np.asarray(out, np.int64)


def trace_cut(V, F, pattern, seed, *, boundary: np.ndarray, taken: np.ndarray,
              cut_owner: np.ndarray, seed_tol: float = 0.02, index: int = 0,
              family: str = "straight", method: str = "streamline",
              face_dirs: np.ndarray | None = None) -> Cut:
    """Trace the cut of one seed on stripe pattern ``pattern`` (see the module docstring).

    boundary: (n,) bool boundary vertices; taken: (n,) bool vertices of earlier cuts;
    cut_owner: (n,) int index of the earlier cut owning each vertex (-1). method: streamline
    (follow the stripes' direction field, face by face: never stops at a fork) or isoline (the
    stripe isoline itself; stops with an error at forks). face_dirs: (m, 3) per-face unit
    direction of the stripes (streamline).
    """
    seed = np.asarray(seed, float).reshape(3)
    c, d, tri = _closest_point(V, F, seed)
    if not np.isfinite(d[0]) or d[0] > seed_tol:
        raise DecomposeError(
            f"seed {index} at {seed.round(4).tolist()} is {float(d[0]) * 1e3:.1f} mm from the "
            f"surface (more than seed_tol = {seed_tol * 1e3:.0f} mm): move it onto the surface")
    f0 = int(tri[0])
    p0 = c[0]
    if method == "streamline":
        return _trace_streamline(V, F, face_dirs, f0, p0, seed, boundary, taken, cut_owner,
                                 index, family)
    b0 = _bary(p0[None], V[F[f0]][None])[0]
    alpha = np.asarray(pattern.alpha, float)
    a0 = float(b0 @ alpha[f0])
    err = None
    # Stripe phases have a per-face sign (sheets), so only the stripes (α ≡ 0) and their
    # mid-lines (α ≡ π) are consistent isolines; the cut follows whichever passes nearer the
    # seed (at most a quarter of the stripe spacing away), the other one if that fails.
    d0 = abs(np.angle(np.exp(1j * a0)))
    for off in ((0.0, np.pi) if d0 <= np.pi / 2 else (np.pi, 0.0)):
        try:
            return _trace_at(V, F, pattern, alpha, off, seed, p0, boundary, taken,
                             cut_owner, index, family)
        except DecomposeError as e:
            err = e
    raise err


def _exit(V, F, f, p, w, skip_edge=-1):
    """Where the ray p + t w (in face f's plane) leaves face f: (edge k, point, t)."""
    A = V[F[f]]
    e1 = A[1] - A[0]
    e1 = e1 / np.linalg.norm(e1)
    n = np.cross(A[1] - A[0], A[2] - A[0])
    n = n / np.linalg.norm(n)
    e2 = np.cross(n, e1)
    X = np.stack([(A - A[0]) @ e1, (A - A[0]) @ e2], 1)
    q = np.array([(p - A[0]) @ e1, (p - A[0]) @ e2])
    r = np.array([w @ e1, w @ e2])
    best = (np.inf, -1, None)
    for k in range(3):
        if k == skip_edge:
            continue
        a, b = X[k], X[(k + 1) % 3]
        M = np.array([[r[0], a[0] - b[0]], [r[1], a[1] - b[1]]])
        det = np.linalg.det(M)
        if abs(det) < 1e-18:
            continue
        t, sp_ = np.linalg.solve(M, a - q)
        if t > 1e-12 and -1e-9 <= sp_ <= 1 + 1e-9 and t < best[0]:
            best = (t, k, np.clip(sp_, 0, 1))
    if best[1] < 0:
        return -1, None, 0.0
    t, k, sp_ = best
    sp_ = min(max(sp_, 1e-4), 1 - 1e-4)  # never exactly through a vertex
    pt = A[k] + sp_ * (A[(k + 1) % 3] - A[k])
    return k, pt, t


def _trace_streamline(V, F, face_dirs, f0, p0, seed, boundary, taken, cut_owner, index,
                      family):
    from fabflow.nodes.geometry import halfedge as he

    conn = he.connectivity(F, V.shape[0])
    twin = conn.twin
    m = F.shape[0]
    vs = int(F[f0][np.argmin(np.linalg.norm(V[F[f0]] - p0, axis=1))])
    if taken[vs] or boundary[vs]:
        raise DecomposeError(f"seed {index} at {seed.round(4).tolist()} lies on the boundary "
                             "or on an earlier cut: move it into the surface")

    around = np.flatnonzero((F == vs).any(1))
    hmean = op.mean_edge_length(V, F)

    def start(sign):
        """A face and a point just inside it from which the ray leaves properly."""
        w0 = sign * face_dirs[f0]
        for f in [f0, *around.tolist()]:
            cen = V[F[f]].mean(0)
            base = p0 if f == f0 else V[vs]
            q = base + 1e-3 * (cen - base)
            w = face_dirs[f] if face_dirs[f] @ w0 >= 0 else -face_dirs[f]
            k, _, _ = _exit(V, F, f, q, w)
            if k >= 0:
                return f, q, w
        return f0, p0, w0

    def walk(sign):
        f, p, w = start(sign)
        path, pts = [vs], [p0]
        skip = -1
        travelled = 0.0
        for _ in range(4 * m):
            if travelled > 20 * hmean and np.linalg.norm(p - p0) < 2 * hmean:
                break  # back at the seed: a closed streamline
            d = face_dirs[f]
            if not np.any(d):
                raise DecomposeError(
                    f"the cut from seed {index} at {seed.round(4).tolist()} runs into a "
                    f"singular point of the {family} stripes at {np.round(p, 4).tolist()} and "
                    "cannot reach a boundary: move the seed")
            w = d if d @ w >= 0 else -d
            k, pt, _ = _exit(V, F, f, p, w, skip)
            if k < 0:  # the ray does not enter this face: continue from a face around p
                vx = int(F[f][np.argmin(np.linalg.norm(V[F[f]] - p, axis=1))])
                for f2 in np.flatnonzero((F == vx).any(1)):
                    d2 = face_dirs[f2] if face_dirs[f2] @ w >= 0 else -face_dirs[f2]
                    q = p + 1e-3 * (V[F[f2]].mean(0) - p)
                    k, pt, _ = _exit(V, F, f2, q, d2)
                    if k >= 0:
                        f, w = int(f2), d2
                        break
            if k < 0:
                raise DecomposeError(f"the cut from seed {index} got stuck at "
                                     f"{np.round(p, 4).tolist()}: move the seed")
            a, b = F[f, k], F[f, (k + 1) % 3]
            v = int(a if np.linalg.norm(pt - V[a]) <= np.linalg.norm(pt - V[b]) else b)
            travelled += float(np.linalg.norm(pt - p))
            path.append(v)
            pts.append(pt)
            if taken[v] or taken[a] and taken[b]:
                hit = v if taken[v] else a
                if not taken[v]:
                    path.append(int(a))
                return path, f"cut {int(cut_owner[hit])}", pts
            h = twin[3 * f + k]
            if boundary[v] or h < 0:
                if not boundary[v]:
                    path.append(int(a if boundary[a] else b))
                return path, "boundary", pts
            f = int(h // 3)
            skip = int(h % 3)
            p = pt
        raise DecomposeError(
            f"the cut from seed {index} at {seed.round(4).tolist()} runs around a closed "
            f"{family} stripe and cannot reach a boundary or an earlier cut: choose the other "
            "stripe family, or seed an earlier cut that this one can end on")

    pa, ea, qa = walk(+1.0)
    pb, eb, qb = walk(-1.0)
    path = _clean_path(list(reversed(pb)) + pa[1:])
    pts = np.asarray(list(reversed(qb)) + qa[1:], float)
    return Cut(path, pts, (eb, ea), seed, family)


def _trace_at(V, F, pattern, alpha, a0, seed, p0, boundary, taken, cut_owner, index, family):
    lines = ik.stripe_isolines(V, F, alpha, pattern.fork, pattern.alpha_end, offset=a0)
    best = None
    for li, ln in enumerate(lines):
        P = ln.points
        if len(P) < 2:
            continue
        Q = np.vstack([P[1:], P[:1]]) if ln.closed else P[1:]
        A = P[:len(Q)]
        d_ = Q - A
        t = np.clip(np.einsum("ij,ij->i", p0 - A, d_) / np.maximum(
            np.einsum("ij,ij->i", d_, d_), 1e-300), 0, 1)
        dist = np.linalg.norm(A + t[:, None] * d_ - p0, axis=1)
        k = int(np.argmin(dist))
        if best is None or dist[k] < best[0]:
            best = (float(dist[k]), li, k, A[k] + t[k] * d_[k])
    if best is None:
        raise DecomposeError(f"seed {index} at {seed.round(4).tolist()}: no {family} stripe "
                             "passes through it (a singular point of the stripes?): move it")
    _, li, k, psplit = best
    ln = lines[li]
    P, fa, ba = ln.points, ln.faces, ln.bary
    n = len(P)
    snapped = _snap(F, fa, ba)
    # snap the seed point to the nearest vertex of its face
    fs = int(fa[k])
    vs = int(F[fs][np.argmin(np.linalg.norm(V[F[fs]] - psplit, axis=1))])

    def walk(step):
        """Vertices from the seed outwards; returns (path, end, points)."""
        path, pts = [vs], [psplit]
        i = k + 1 if step > 0 else k
        seen = 0
        while True:
            if ln.closed:
                i %= n
            elif i < 0 or i >= n:
                # an open line ended: on the boundary, or inside the surface at a fork
                last = path[-1]
                if boundary[last]:
                    return path, "boundary", pts
                raise DecomposeError(
                    f"the cut from seed {index} at {seed.round(4).tolist()} ends inside the "
                    f"surface at {np.round(pts[-1], 4).tolist()} (a fork or end of the {family} "
                    "stripes) and cannot reach a boundary: move the seed or add a seed whose "
                    "cut it can end on")
            v = int(snapped[i])
            path.append(v)
            pts.append(P[i])
            seen += 1
            if taken[v]:
                return path, f"cut {int(cut_owner[v])}", pts
            if boundary[v]:
                return path, "boundary", pts
            if seen > n + 1:
                raise DecomposeError(
                    f"the cut from seed {index} at {seed.round(4).tolist()} runs around a closed "
                    f"{family} stripe and cannot reach a boundary or an earlier cut: choose the "
                    "other stripe family, or seed an earlier cut that this one can end on")
            i += step

    if taken[vs] or boundary[vs]:
        raise DecomposeError(f"seed {index} at {seed.round(4).tolist()} lies on the boundary "
                             "or on an earlier cut: move it into the surface")
    pa, ea, qa = walk(+1)
    pb, eb, qb = walk(-1)
    path = _clean_path(list(reversed(pb)) + pa[1:])
    pts = np.asarray(list(reversed(qb)) + qa[1:], float)
    return Cut(path, pts, (eb, ea), seed, family)


# ---------------------------------------------------------------------------------------------
def cut_open(V, F, cut_edges: np.ndarray):
    """Cut a mesh open along edges (k, 2): returns (vertex id per corner group (g,), faces on
    the groups (m, 3), face component label (m,), number of components)."""
    F = np.asarray(F, np.int64)
    m = F.shape[0]
    E, FE = op.edges_unique(F, return_inverse=True)
    ne = E.shape[0]
    nmax = int(F.max()) + 1
    key = E[:, 0] * nmax + E[:, 1]
    is_cut = np.zeros(ne, bool)
    if len(cut_edges):
        ce = np.sort(np.asarray(cut_edges, np.int64).reshape(-1, 2), axis=1)
        ck = ce[:, 0] * nmax + ce[:, 1]
        is_cut = np.isin(key, ck)
    # faces of every edge
    ef = FE.reshape(-1)  # edge of (f, k) = opposite corner k
    fidx = np.repeat(np.arange(m), 3)
    kidx = np.tile(np.arange(3), m)
    order = np.argsort(ef, kind="stable")
    efs = ef[order]
    first = np.searchsorted(efs, np.arange(ne), side="left")
    cnt = np.bincount(efs, minlength=ne)
    two = np.flatnonzero((cnt == 2) & ~is_cut)
    h1 = order[first[two]]
    h2 = order[first[two] + 1]
    f1, k1 = fidx[h1], kidx[h1]
    f2 = fidx[h2]
    # corners of the edge's two vertices in both faces
    rows, cols = [], []
    for a in (1, 2):
        va = F[f1, (k1 + a) % 3]
        # position of va in face f2
        pos2 = np.argmax(F[f2] == va[:, None], axis=1)
        rows.append(3 * f1 + (k1 + a) % 3)
        cols.append(3 * f2 + pos2)
    rows = np.concatenate(rows)
    cols = np.concatenate(cols)
    G = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * m, 3 * m))
    ng, lab = csgraph.connected_components(G, directed=False)
    groups_vertex = np.zeros(ng, np.int64)
    groups_vertex[lab] = F.reshape(-1)
    Fg = lab.reshape(m, 3)
    # face adjacency across uncut interior edges
    A = sp.coo_matrix((np.ones(len(two)), (f1, f2)), shape=(m, m))
    nc, flab = csgraph.connected_components(A, directed=False)
    return groups_vertex, Fg, flab, nc


def _boundary_mask(F, n):
    loops = op.boundary_loops(F)
    b = np.zeros(n, bool)
    for lp in loops:
        b[lp] = True
    return b, loops


def unit_criteria(V, F, *, reach_box=(1.0, 1.0, 1.0), head_angle: float = 75.0,
                  head_length: float = 0.15, head_clearance: float = 0.005,
                  samples: int = 400) -> dict:
    """The automatic mode's tests on one unit mesh: extents vs the reach box and the
    simplified head-collision test (see the module docstring)."""
    ext = V.max(0) - V.min(0)
    box = np.asarray(reach_box, float) if reach_box is not None else np.full(3, np.inf)
    fits = bool(np.all(ext <= box))
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    a = fn.sum(0)
    na = np.linalg.norm(a)
    if na <= 1e-12:
        return {"fits_box": fits, "extent": ext.tolist(), "cone_ok": False,
                "min_cos": -1.0, "collision_free": False, "hits": -1}
    a = a / na
    nrm = fn / np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    area = 0.5 * np.linalg.norm(fn, axis=1)
    big = area > 1e-3 * area.mean()
    cosmin = float((nrm[big] @ a).min()) if big.any() else 1.0
    cone_ok = cosmin >= np.cos(np.radians(head_angle))
    import open3d as o3d  # slow to import: only when the head test runs

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)),
                        o3d.core.Tensor(F.astype(np.uint32)))
    rng = np.random.default_rng(0)
    ids = rng.choice(len(V), size=min(samples, len(V)), replace=False)
    O = V[ids] + head_clearance * a
    rays = np.hstack([O, np.tile(a, (len(O), 1))]).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    hits = int(np.sum(t < head_length))
    return {"fits_box": fits, "extent": ext.tolist(), "cone_ok": bool(cone_ok),
            "min_cos": cosmin, "collision_free": bool(cone_ok and hits == 0), "hits": hits}


def _straighten(V, F, cut: Cut, movable: np.ndarray, iterations: int = 3):
    """Move the cut's own vertices onto the traced curve and smooth them along the cut, so
    that the unit boundaries are smooth instead of zig-zagging along mesh edges. A move that
    would flip a triangle is undone."""
    V0 = V
    V = V.copy()
    path = cut.path
    ids = path[movable]
    if len(ids) == 0:
        return V
    Q = cut.points
    if len(Q) >= 2:
        A, B = Q[:-1], Q[1:]
        d = B - A
        dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
        for v in ids:
            t = np.clip(np.einsum("ij,j->i", d, V[v]) - np.einsum("ij,ij->i", d, A), 0, dd) / dd
            C = A + t[:, None] * d
            V[v] = C[np.argmin(np.linalg.norm(C - V[v], axis=1))]
    P = V[path].copy()
    mov = np.flatnonzero(movable)
    mov = mov[(mov > 0) & (mov < len(path) - 1)]
    for _ in range(iterations):
        P[mov] = 0.25 * P[mov - 1] + 0.5 * P[mov] + 0.25 * P[mov + 1]
    V[path[mov]] = P[mov]
    # undo moves that flip or collapse triangles
    for _ in range(3):
        n_old = np.cross(V0[F[:, 1]] - V0[F[:, 0]], V0[F[:, 2]] - V0[F[:, 0]])
        n_new = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        bad = np.einsum("ij,ij->i", n_old, n_new) <= 0.05 * np.einsum("ij,ij->i", n_old, n_old)
        if not bad.any():
            break
        vb = np.intersect1d(np.unique(F[bad]), path)
        V[vb] = V0[vb]
    return V


def _seed_families(seeds, families):
    seeds = np.asarray(seeds if seeds is not None else [], float).reshape(-1, 3)
    if families is None or len(families) == 0:
        families = ["straight"] * len(seeds)
    if isinstance(families, str):
        families = [families] * len(seeds)
    if len(families) != len(seeds):
        raise DecomposeError(f"families has {len(families)} entries for {len(seeds)} seeds: "
                             "give one family (straight or continuous) per seed")
    return seeds, families


def _trace_cuts(stripes, V, F, boundary, seeds, families, seed_tol, straighten, method):
    """The cuts of the seeds in order (each avoids the earlier ones); returns the vertex
    positions (moved when ``straighten``), the cuts and the mask of cut vertices."""
    n = V.shape[0]
    from .parameterize import face_directions

    dcont, nrm = face_directions(V, F, stripes.direction_vectors())
    fdirs = {"continuous": dcont, "straight": np.cross(nrm, dcont)}
    taken = np.zeros(n, bool)
    owner = np.full(n, -1, np.int64)
    cuts: list[Cut] = []
    for i, (s, fam) in enumerate(zip(seeds, families, strict=True)):
        if fam not in ("straight", "continuous"):
            raise DecomposeError(f"family of seed {i} must be straight or continuous, got "
                                 f"{fam!r}")
        pat = stripes.straight if fam == "straight" else stripes.continuous
        fd = None
        if method == "streamline":
            fd = fdirs[fam]
        c = trace_cut(V, F, pat, s, boundary=boundary, taken=taken, cut_owner=owner,
                      seed_tol=seed_tol, index=i, family=fam, method=method, face_dirs=fd)
        new = ~taken[c.path]
        if straighten:
            V = _straighten(V, F, c, new & ~boundary[c.path])
        owner[c.path[new]] = i
        taken[c.path] = True
        cuts.append(c)
    return V, cuts, taken


def _relabel_units(V, F, flab, nc):
    """Units relabelled by the height of their lowest point, then by angle (stable, readable)."""
    keys = []
    for u in range(nc):
        fc = np.flatnonzero(flab == u)
        P = V[F[fc]].reshape(-1, 3)
        c = P.mean(0)
        keys.append((round(float(P[:, 2].min()), 3), float(np.arctan2(c[1], c[0])), u))
    order = [k[2] for k in sorted(keys)]
    remap = np.empty(nc, np.int64)
    remap[order] = np.arange(nc)
    return remap[flab]


def _corner_vertices(V, F, cuts):
    """Original sharp boundary corners (turning angle > 45°) and cut ends: unit corners."""
    corner_v = np.zeros(V.shape[0], bool)
    for c in cuts:
        corner_v[c.path[[0, -1]]] = True
    for lp in op.boundary_loops(F):
        P = V[lp]
        a = P - np.roll(P, 1, axis=0)
        b = np.roll(P, -1, axis=0) - P
        cosang = np.einsum("ij,ij->i", a, b) / np.maximum(
            np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        corner_v[lp[cosang < np.cos(np.radians(45.0))]] = True
    return corner_v


def _zip_counts(stripes, V, cuts) -> dict:
    """Bar counts along the cuts, one per cut family (zipper: neighbouring units that share a
    cut must place the same number of bars across it; parameterize uses these)."""
    zip_counts = {}
    for fam, dens, key in (("straight", stripes.density_cont, "zip_n_cont"),
                           ("continuous", stripes.density_straight, "zip_n_straight")):
        ints = []
        for c in cuts:
            if c.family != fam or len(c.path) < 2:
                continue
            P = V[c.path]
            w = 0.5 * (dens[c.path[:-1]] + dens[c.path[1:]])
            ints.append(float(np.sum(w * np.linalg.norm(np.diff(P, axis=0), axis=1))))
        if ints:
            zip_counts[key] = max(1, int(round(float(np.median(ints)))))
    return zip_counts


def decompose(stripes: FrameStripes, seeds, families=None, *, seed_tol: float = 0.02,
              min_faces: int = 20, straighten: bool = True,
              method: str = "streamline") -> tuple[list[Patch], list[Cut], Decomposition]:
    """Cut the surface along the cuts of ``seeds`` ((s, 3); ``families`` one family per seed,
    default straight) and build one :class:`Patch` per unit."""
    mesh = stripes.mesh
    V = np.asarray(mesh.vertices, float)
    F = np.asarray(mesh.faces, np.int64)
    n = V.shape[0]
    seeds, families = _seed_families(seeds, families)
    boundary, _ = _boundary_mask(F, n)
    V, cuts, taken = _trace_cuts(stripes, V, F, boundary, seeds, families, seed_tol,
                                 straighten, method)
    edges = [np.stack([c.path[:-1], c.path[1:]], 1) for c in cuts if len(c.path) > 1]
    edges = np.concatenate(edges) if edges else np.zeros((0, 2), np.int64)
    gv, Fg, flab, nc = cut_open(V, F, edges)
    flab = _relabel_units(V, F, flab, nc)
    dirs = stripes.direction_vectors()
    corner_v = _corner_vertices(V, F, cuts)
    zip_counts = _zip_counts(stripes, V, cuts)
    units: list[Patch] = []
    for u in range(nc):
        fc = np.flatnonzero(flab == u)
        if len(fc) < min_faces:
            raise DecomposeError(f"unit {u} has only {len(fc)} faces: two cuts run too close "
                                 "together; move or remove a seed")
        g = np.unique(Fg[fc])
        gl = np.full(Fg.max() + 1, -1, np.int64)
        gl[g] = np.arange(len(g))
        Fu = gl[Fg[fc]]
        pv = gv[g]
        sub = Mesh(V[pv], Fu, name=f"{mesh.name or 'surface'}_unit{u}")
        attrs = {"unit": u, "direction": dirs[pv], "density_cont": stripes.density_cont[pv],
                 "density_straight": stripes.density_straight[pv],
                 "stress": stripes.stress[pv], "cut_vertex": taken[pv],
                 "corner": corner_v[pv], "bounds": dict(stripes.bounds),
                 "n_units": nc, **zip_counts}
        units.append(Patch(sub, fc, pv, u, attrs))
    figs = {"units": nc, "cuts": len(cuts),
            "faces_per_unit": [int((flab == u).sum()) for u in range(nc)]}
    dec = Decomposition(Mesh(V, F, mesh.name), flab, [V[c.path] for c in cuts],
                        [list(c.ends) for c in cuts], seeds.tolist(), figs,
                        name=f"{mesh.name or 'surface'} decomposition")
    return units, cuts, dec


def cuts_polylines(cuts: list[Cut], mesh: Mesh) -> Polylines:
    V = np.asarray(mesh.vertices)
    return Polylines(lines=[V[c.path] for c in cuts], closed=[False] * len(cuts),
                     values=[float(i) for i in range(len(cuts))], mesh=mesh, name="cuts")


def _even_points(V, loop, k, offset=0.5):
    """k points evenly spaced by arc length along a closed vertex loop (at (j + offset)/k)."""
    P = V[loop]
    seg = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    s = np.r_[0, np.cumsum(seg)]
    out = []
    for j in range(k):
        t = (j + offset) / k * s[-1]
        i = min(int(np.searchsorted(s, t, side="right") - 1), len(P) - 1)
        w = (t - s[i]) / max(seg[i], 1e-300)
        out.append(P[i] + w * (P[(i + 1) % len(P)] - P[i]))
    return np.asarray(out).reshape(-1, 3)


def auto_decompose(stripes: FrameStripes, *, reach_box=(1.0, 1.0, 1.0),
                   head_angle: float = 75.0, head_length: float = 0.15,
                   head_clearance: float = 0.005, max_cuts: int = 8, inset: float = 0.03):
    """Automatic mode (see the module docstring): returns decompose()'s result plus the seeds,
    families and per-unit criteria of the chosen decomposition."""
    mesh = stripes.mesh
    V = np.asarray(mesh.vertices, float)
    F = np.asarray(mesh.faces, np.int64)
    loops = op.boundary_loops(F)
    if not loops:
        raise DecomposeError("automatic decomposition needs a surface with a boundary (closed "
                             "surfaces need seed points)")
    low = min(loops, key=lambda lp: V[lp, 2].mean())
    nrm = op.vertex_normals(V, F)
    band = len(loops) >= 2
    last_err = None
    if not band:
        return _auto_disk(stripes, reach_box=reach_box, head_angle=head_angle,
                          head_length=head_length, head_clearance=head_clearance,
                          max_cuts=max_cuts)
    for kc in range(0, 4):
        for ks in range(0, max_cuts + 1):
            if band and ks == 0:
                continue  # a band must be opened by at least one cut
            seeds, fams = [], []
            if ks:
                # seeds just above the lowest loop (moved inwards along the surface)
                P = _even_points(V, low, ks, 0.0 if band else 0.5)
                for p in P:
                    j = int(np.argmin(np.linalg.norm(V - p, axis=1)))
                    q = _inward(V, F, j, inset)
                    seeds.append(q)
                    fams.append("straight")
            if kc:
                zs = V[:, 2].min() + (np.arange(kc) + 1) / (kc + 1) * np.ptp(V[:, 2])
                for z in zs:
                    # one seed per side of every straight cut (or one, when there is none)
                    cand = np.flatnonzero(np.abs(V[:, 2] - z) < 0.5 * op.mean_edge_length(V, F)
                                          + 1e-9)
                    if not len(cand):
                        continue
                    if ks == 0:
                        seeds.append(V[cand[np.argmin(np.abs(V[cand, 0] - V[:, 0].mean()))]])
                        fams.append("continuous")
                    else:
                        ang = np.arctan2(V[cand, 1], V[cand, 0])
                        for p in _even_points(V, low, ks, 0.5 if band else 0.0):
                            a0 = np.arctan2(p[1], p[0])
                            j = cand[np.argmin(np.abs(np.angle(np.exp(1j * (ang - a0)))))]
                            seeds.append(V[j] + 0 * nrm[j])
                            fams.append("continuous")
            try:
                units, cuts, dec = decompose(stripes, np.asarray(seeds).reshape(-1, 3), fams)
            except DecomposeError as e:
                last_err = e
                continue
            crit = [unit_criteria(p.mesh.vertices, p.mesh.faces, reach_box=reach_box,
                                  head_angle=head_angle, head_length=head_length,
                                  head_clearance=head_clearance) for p in units]
            ok = all(c["fits_box"] and c["collision_free"] for c in crit)
            if ok:
                dec.figures["criteria"] = crit
                dec.figures["auto"] = {"straight_cuts": ks, "continuous_rows": kc}
                return units, cuts, dec, crit
            tall = any(not c["fits_box"] and c["extent"][2] > (reach_box or [np.inf] * 3)[2]
                       for c in crit)
            if tall and kc < 3:
                break  # more straight cuts cannot shorten a unit: add a row of cuts
    raise DecomposeError("automatic decomposition found no cut layout within max_cuts = "
                         f"{max_cuts} whose units fit the reach box and the head-collision test "
                         f"(last problem: {last_err}); give seed points")


def _check(units, reach_box, head_angle, head_length, head_clearance):
    crit = [unit_criteria(p.mesh.vertices, p.mesh.faces, reach_box=reach_box,
                          head_angle=head_angle, head_length=head_length,
                          head_clearance=head_clearance) for p in units]
    return crit, all(c["fits_box"] and c["collision_free"] for c in crit)


def _auto_disk(stripes: FrameStripes, *, reach_box, head_angle, head_length, head_clearance,
               max_cuts):
    """Automatic mode on a disk-like surface: grids of k_c cuts of the continuous family and
    k_s cuts of the straight family (fewest cuts first). The continuous-family cuts are seeded
    evenly (by vertex quantiles) along the surface's mean straight-bar direction, each through
    the middle of the surface; the straight-family cuts evenly along the mean continuous-bar
    direction, one seed in every strip between consecutive continuous-family cuts."""
    V = np.asarray(stripes.mesh.vertices, float)
    d = stripes.direction_vectors()
    nrm = np.asarray(stripes.field.normal, float)
    dp = np.cross(nrm, d)

    def axis(x):
        w, U = np.linalg.eigh(x.T @ x)
        return U[:, -1]

    ec, es = axis(d), axis(dp)
    tc, ts = V @ es, V @ ec  # across the continuous-family cuts, across the straight ones
    last = None
    layouts = sorted(((kc, ks) for kc in range(max_cuts + 1) for ks in range(max_cuts + 1)
                      if kc + ks <= max_cuts), key=lambda k: (k[0] + 1) * (k[1] + 1))
    for kc, ks in layouts:
        a = np.quantile(tc, (np.arange(kc) + 1) / (kc + 1)) if kc else np.zeros(0)
        b = np.quantile(ts, (np.arange(ks) + 1) / (ks + 1)) if ks else np.zeros(0)
        seeds, fams = [], []
        mid_s = np.median(ts)
        for ai in a:
            seeds.append(V[np.argmin(np.abs(tc - ai) + np.abs(ts - mid_s))])
            fams.append("continuous")
        edges = np.r_[tc.min(), a, tc.max()]
        for bj in b:
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                c = 0.5 * (lo + hi)
                seeds.append(V[np.argmin(np.abs(ts - bj) + np.abs(tc - c))])
                fams.append("straight")
        try:
            units, cuts, dec = decompose(stripes, np.asarray(seeds).reshape(-1, 3), fams)
        except DecomposeError as e:
            last = e
            continue
        crit, ok = _check(units, reach_box, head_angle, head_length, head_clearance)
        if ok:
            dec.figures["criteria"] = crit
            dec.figures["auto"] = {"continuous_cuts": kc, "straight_cuts": ks}
            return units, cuts, dec, crit
    raise DecomposeError("automatic decomposition found no cut layout within max_cuts = "
                         f"{max_cuts} whose units fit the reach box and the head-collision test "
                         f"(last problem: {last}); give seed points")


def _inward(V, F, j, dist):
    """A point about ``dist`` from boundary vertex j into the surface (nearest vertex at a
    geodesic-ish distance: the vertex whose distance to j is closest to dist among vertices
    that are not on the boundary)."""
    b, _ = _boundary_mask(F, V.shape[0])
    d = np.linalg.norm(V - V[j], axis=1)
    cand = np.flatnonzero(~b)
    return V[cand[np.argmin(np.abs(d[cand] - dist))]]
