"""Stroke-based patch decomposition of a sculpting target (RobotSculptor, thesis section 5.5).

1. Strokes (polylines of 3D points) are resampled at half the mean edge length and snapped to
   the closest surface points; their *source vertices* are the nearest corners of the faces
   they land in.
2. Strokes whose snapped samples come within ``touch`` of each other form one group
   (union-find).
3. One heat-method geodesic distance field per group (:class:`fabflow.nodes.field.geodesic.
   HeatGeodesic`, factored once, all groups in one multi-column solve).
4. Patches grow from the faces under each group's strokes with one priority queue keyed on the
   groups' face distances (mean of the corner distances): the face popped first is assigned to
   the group that reached it with the smallest distance, then its unassigned edge neighbours
   are pushed with that group's distance. Every carved face ends in exactly one patch and every
   patch is edge-connected. Without strokes the carved region is one patch.
5. Overlap: each patch grows by ``rings`` rings of triangles (faces sharing a vertex with the
   patch) across its borders, inside the carved region.

Faces can be left out of the carving (``max_tilt``: faces whose outward normal leans more than
that from +z, e.g. the base that stands on the turntable); they belong to no patch.
"""

from __future__ import annotations

import dataclasses
import heapq

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
from scipy.spatial import cKDTree

from fabflow.nodes.geometry import operators as op
from fabflow.nodes.types import Mesh, Patch

from .types import PatchLayout

__all__ = ["StrokeError", "SnappedStrokes", "snap_strokes", "group_strokes", "grow_patches",
           "grow_rings", "decompose", "Decomposition", "PatchLayout", "submesh",
           "parse_strokes"]


class StrokeError(ValueError):
    """A stroke that cannot be used (empty, off the mesh, degenerate)."""


# ---------------------------------------------------------------------------------------------
# strokes
def parse_strokes(strokes) -> list[np.ndarray]:
    """Strokes as a list of (k, 3) float arrays: from Polylines, a list of point lists, or one
    point list. Raises StrokeError on malformed input (with the stroke index)."""
    if strokes is None:
        return []
    lines = getattr(strokes, "lines", None)
    if lines is not None:
        strokes = list(lines)
    if isinstance(strokes, np.ndarray):
        strokes = [strokes] if strokes.ndim == 2 else list(strokes)
    if not isinstance(strokes, (list, tuple)):
        raise StrokeError(f"strokes must be a list of polylines (lists of [x, y, z] points), "
                          f"got {type(strokes).__name__}")
    if len(strokes) == 0:
        return []
    # one stroke given as a bare list of points
    first = strokes[0]
    if isinstance(first, (int, float, np.floating, np.integer)):
        raise StrokeError("strokes must be a list of polylines, each a list of [x, y, z] "
                          "points; got a flat list of numbers")
    if len(first) == 3 and all(isinstance(c, (int, float, np.floating, np.integer))
                               for c in first):
        strokes = [strokes]
    out = []
    for k, s in enumerate(strokes):
        try:
            a = np.asarray(s, dtype=np.float64)
        except (TypeError, ValueError):
            raise StrokeError(f"stroke {k}: not a list of [x, y, z] points") from None
        if a.size == 0:
            raise StrokeError(f"stroke {k} is empty: give at least two [x, y, z] points "
                              f"(or remove it)")
        if a.ndim != 2 or a.shape[1] != 3:
            raise StrokeError(f"stroke {k}: expected a list of [x, y, z] points, got an array "
                              f"of shape {a.shape}")
        if not np.isfinite(a).all():
            raise StrokeError(f"stroke {k}: has non-finite coordinates")
        out.append(a)
    return out


def _resample(P: np.ndarray, step: float) -> np.ndarray:
    if len(P) == 1:
        return P.copy()
    out = [P[:1]]
    for a, b in zip(P[:-1], P[1:], strict=True):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        t = np.linspace(0, 1, k + 1)[1:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out)


def _scene(V, F):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(V, np.float32)),
                        o3d.core.Tensor(np.asarray(F, np.uint32)))
    return scene


def closest_points(V, F, Q, scene=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest surface points of queries Q (k, 3): (points, face ids, distances)."""
    Q = np.asarray(Q, float).reshape(-1, 3)
    import open3d as o3d

    scene = scene or _scene(V, F)
    r = scene.compute_closest_points(o3d.core.Tensor(Q.astype(np.float32)))
    pts = r["points"].numpy().astype(np.float64)
    fid = r["primitive_ids"].numpy().astype(np.int64)
    return pts, fid, np.linalg.norm(pts - Q, axis=1)


@dataclasses.dataclass
class SnappedStrokes:
    points: list  # per stroke (k, 3) snapped samples
    faces: list  # per stroke (k,) face ids
    vertices: list  # per stroke unique source vertex ids


def radial_points(V, F, Q, centre, scene=None) -> tuple[np.ndarray, np.ndarray]:
    """First hits of rays from ``centre`` through the points Q: (points, hit mask)."""
    import open3d as o3d

    Q = np.asarray(Q, float).reshape(-1, 3)
    d = Q - centre
    nrm = np.linalg.norm(d, axis=1)
    ok = nrm > 0
    d[ok] /= nrm[ok, None]
    scene = scene or _scene(V, F)
    rays = np.hstack([np.broadcast_to(centre, d.shape), d]).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    hit = ok & np.isfinite(t)
    return centre + np.where(hit, t, 0.0)[:, None] * d, hit


def snap_strokes(V, F, strokes: list[np.ndarray], tolerance: float,
                 mode: str = "closest") -> SnappedStrokes:
    """Resample each stroke at half the mean edge length and snap it to the surface.

    mode: ``closest`` (closest surface point; every input point must lie within
    ``tolerance`` metres of the surface) or ``radial`` (each sample moves along the ray from
    the bounding-box centre through it to the first surface hit: strokes drawn for a similar
    shape, e.g. the demo bust, land on a scan).
    Raises StrokeError for strokes off the mesh or collapsing to one vertex.
    """
    h = op.mean_edge_length(V, F) or 1.0
    centre = 0.5 * (V.min(0) + V.max(0))
    scene = _scene(V, F) if strokes else None
    pts_l, f_l, v_l = [], [], []
    for k, s in enumerate(strokes):
        if mode == "radial":
            S = _resample(s, 0.5 * h)
            S, hit = radial_points(V, F, S, centre, scene)
            if not hit.all():
                raise StrokeError(f"stroke {k}: the ray from the mesh centre through its point "
                                  f"{np.round(S[~hit][0], 5).tolist()} misses the surface")
        else:
            d_raw = closest_points(V, F, s, scene)[2]
            if d_raw.max() > tolerance:
                i = int(np.argmax(d_raw))
                raise StrokeError(
                    f"stroke {k} is off the mesh: point {i} {np.round(s[i], 5).tolist()} lies "
                    f"{d_raw[i]:.4g} m from the target surface (tolerance {tolerance:.4g} m, "
                    f"coordinates in metres after unit_scale; see stroke_units) - draw it on "
                    f"the surface, raise snap_tolerance or use snap: radial")
            S = _resample(s, 0.5 * h)
        P, fid, _ = closest_points(V, F, S, scene)
        corners = F[fid]
        dv = np.linalg.norm(V[corners] - P[:, None, :], axis=2)
        vid = corners[np.arange(len(P)), np.argmin(dv, axis=1)]
        uv = np.unique(vid)
        if uv.size < 2:
            raise StrokeError(
                f"stroke {k} collapses to a single vertex ({int(uv[0])}) after snapping: draw "
                f"it longer than one edge ({h:.3g} m)")
        pts_l.append(P)
        f_l.append(fid)
        v_l.append(uv)
    return SnappedStrokes(pts_l, f_l, v_l)


def group_strokes(snapped: SnappedStrokes, touch: float) -> list[list[int]]:
    """Groups of strokes (lists of stroke ids, ordered by first stroke) whose snapped samples
    come within ``touch`` of each other (transitively)."""
    n = len(snapped.points)
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    trees = [cKDTree(p) for p in snapped.points]
    for i in range(n):
        for j in range(i + 1, n):
            if find(i) == find(j):
                continue
            d, _ = trees[j].query(snapped.points[i], k=1, distance_upper_bound=touch)
            shared = np.intersect1d(snapped.vertices[i], snapped.vertices[j]).size > 0
            if shared or np.isfinite(d).any():
                parent[find(j)] = find(i)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0])


# ---------------------------------------------------------------------------------------------
# topology helpers
def face_adjacency(F: np.ndarray) -> sp.csr_matrix:
    """Face-face adjacency across shared edges (non-manifold edges connect all their faces)."""
    m = F.shape[0]
    E, inv = op.edges_unique(F, return_inverse=True)
    fe = inv.reshape(-1)
    ff = np.repeat(np.arange(m), 3)
    order = np.argsort(fe, kind="stable")
    fe, ff = fe[order], ff[order]
    # pairs of faces sharing an edge
    start = np.flatnonzero(np.r_[True, fe[1:] != fe[:-1]])
    cnt = np.diff(np.r_[start, fe.size])
    rows, cols = [], []
    for c in np.unique(cnt):
        if c < 2:
            continue
        s = start[cnt == c]
        idx = s[:, None] + np.arange(c)[None, :]
        fs = ff[idx]
        for a in range(c):
            for b in range(c):
                if a != b:
                    rows.append(fs[:, a])
                    cols.append(fs[:, b])
    if not rows:
        return sp.csr_matrix((m, m))
    r, c = np.concatenate(rows), np.concatenate(cols)
    return sp.csr_matrix((np.ones(r.size), (r, c)), shape=(m, m))


def vertex_face_incidence(F: np.ndarray, n: int) -> sp.csr_matrix:
    m = F.shape[0]
    return sp.csr_matrix((np.ones(3 * m), (F.reshape(-1), np.repeat(np.arange(m), 3))),
                         shape=(n, m))


def grow_patches(face_dist: np.ndarray, seeds: list[np.ndarray], adj: sp.csr_matrix,
                 allowed: np.ndarray) -> np.ndarray:
    """Priority-queue growth: label (m,) per face (index of the group, -1 not reached).

    face_dist (m, k): distance of every face to group j; seeds[j]: seed faces of group j;
    adj: face adjacency; allowed (m,) bool: faces that may be assigned.
    """
    m = face_dist.shape[0]
    label = np.full(m, -1, np.int64)
    heap: list[tuple[float, int, int]] = []
    for j, s in enumerate(seeds):
        for f in np.unique(s).tolist():
            if allowed[f]:
                heap.append((float(face_dist[f, j]), f, j))
    heapq.heapify(heap)
    indptr, indices = adj.indptr, adj.indices
    D = face_dist
    push, pop = heapq.heappush, heapq.heappop
    while heap:
        d, f, j = pop(heap)
        if label[f] >= 0:
            continue
        label[f] = j
        for nb in indices[indptr[f]:indptr[f + 1]].tolist():
            if label[nb] < 0 and allowed[nb]:
                push(heap, (max(float(D[nb, j]), d), nb, j))
    return label


def grow_rings(core: np.ndarray, rings: int, VF: sp.csr_matrix, F: np.ndarray,
               allowed: np.ndarray) -> np.ndarray:
    """Ring index (m,) per face: 0 for the core faces, r for faces added in ring r (faces
    sharing a vertex with the patch after r - 1 rings), -1 outside; only ``allowed`` faces."""
    ring = np.where(core, 0, -1).astype(np.int64)
    sel = core.copy()
    FV = VF.T.tocsr()
    for r in range(1, int(rings) + 1):
        verts = np.zeros(VF.shape[0], bool)
        verts[F[sel].reshape(-1)] = True
        touch = (FV @ verts.astype(np.float64)) > 0
        new = touch & ~sel & allowed
        if not new.any():
            break
        ring[new] = r
        sel |= new
    return ring


def submesh(V, F, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, parent_vertices) of the sub-mesh made of parent faces ``faces``."""
    Fs = F[faces]
    pv, inv = np.unique(Fs.reshape(-1), return_inverse=True)
    return V[pv], inv.reshape(-1, 3), pv


# ---------------------------------------------------------------------------------------------
# result type with its picture
_PALETTE = np.array([
    [0.12, 0.47, 0.71], [1.00, 0.50, 0.05], [0.17, 0.63, 0.17], [0.84, 0.15, 0.16],
    [0.58, 0.40, 0.74], [0.55, 0.34, 0.29], [0.89, 0.47, 0.76], [0.74, 0.74, 0.13],
    [0.09, 0.75, 0.81], [0.68, 0.78, 0.91], [1.00, 0.73, 0.47], [0.60, 0.87, 0.54]])


def patch_colors(labels: np.ndarray) -> np.ndarray:
    """RGBA per face: a palette colour per patch label, grey for -1."""
    rgba = np.ones((len(labels), 4))
    rgba[:, :3] = 0.75
    ok = labels >= 0
    rgba[ok, :3] = _PALETTE[labels[ok] % len(_PALETTE)]
    return rgba


# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Decomposition:
    labels: np.ndarray  # (m,) core patch per face (-1: not carved)
    patches: list  # list[Patch]
    strokes: SnappedStrokes | None
    groups: list  # stroke ids per patch (empty list for leftover patches)
    cover: np.ndarray  # (m,) patches per face after overlap
    notes: list  # warnings


def decompose(V, F, strokes: list[np.ndarray], *, rings: int = 15, max_tilt: float = np.pi,
              touch: float | None = None, snap_tolerance: float | None = None,
              t_factor: float = 1.0, snap: str = "closest",
              progress=None) -> Decomposition:
    """Patches of the mesh (V, F) from strokes (see the module docstring). Angles in radians,
    lengths in metres (the mesh's units)."""
    V, F = op.as_arrays(V, F)
    m = F.shape[0]
    notes: list[str] = []
    h = op.mean_edge_length(V, F) or 1.0
    diag = float(np.linalg.norm(V.max(0) - V.min(0))) if len(V) else 1.0
    Nf = op.face_normals(V, F)
    allowed = Nf[:, 2] >= np.cos(max_tilt) - 1e-12 if max_tilt < np.pi else np.ones(m, bool)
    if not allowed.any():
        raise StrokeError(f"max_tilt {np.degrees(max_tilt):.3g} degrees leaves no face to carve")
    adj = face_adjacency(F)
    VF = vertex_face_incidence(F, V.shape[0])
    labels = np.full(m, -1, np.int64)
    snapped, groups = None, []
    if strokes:
        tol = snap_tolerance if snap_tolerance is not None else max(0.02 * diag, 2 * h)
        snapped = snap_strokes(V, F, strokes, tol, snap)
        groups = group_strokes(snapped, touch if touch is not None else 1.5 * h)
        for g in groups:
            sf = np.concatenate([snapped.faces[k] for k in g])
            if not allowed[sf].any():
                raise StrokeError(f"strokes {g} lie only on faces left out by max_tilt "
                                  f"({np.degrees(max_tilt):.3g} degrees): draw them on the "
                                  f"carved surface")
        if progress:
            progress(0.2, f"geodesic distances of {len(groups)} stroke groups")
        from fabflow.nodes.field.geodesic import HeatGeodesic

        solver = HeatGeodesic(V, F, t_factor=t_factor)
        sets = [np.unique(np.concatenate([snapped.vertices[k] for k in g])) for g in groups]
        D = solver.distances(sets)
        D = np.where(np.isfinite(D), D, np.inf)
        Dface = D[F].mean(axis=1)
        seeds = [np.concatenate([snapped.faces[k] for k in g]) for g in groups]
        if progress:
            progress(0.6, "growing patches")
        labels = grow_patches(Dface, seeds, adj, allowed)
    if not strokes:
        labels[allowed] = 0  # no strokes: the whole carved surface is one patch
    else:
        # carved faces the queue did not reach (islands between faces left out by max_tilt):
        # to the geodesically nearest group
        rest = np.flatnonzero(allowed & (labels < 0))
        if rest.size:
            Dr = Dface[rest]
            fin = np.isfinite(Dr).any(axis=1)
            labels[rest[fin]] = np.argmin(np.where(np.isfinite(Dr[fin]), Dr[fin], np.inf),
                                          axis=1)
            if fin.any():
                notes.append(f"{int(fin.sum())} carved faces cut off from their patch by "
                             f"faces left out (max_tilt) join the nearest stroke group")
    # leftover carved faces (mesh components no stroke reaches): patches of their own
    rest = allowed & (labels < 0)
    if rest.any():
        sub = adj[rest][:, rest]
        ncomp, lab = csgraph.connected_components(sub, directed=False)
        base = int(labels.max()) + 1 if (labels >= 0).any() else 0
        labels[np.flatnonzero(rest)] = base + lab
        if strokes:
            notes.append(f"{int(rest.sum())} carved faces on {ncomp} part(s) without a stroke "
                         f"form patches of their own")
        groups = groups + [[] for _ in range(ncomp)]
    n_p = int(labels.max()) + 1
    patches, cover = [], np.zeros(m, np.int64)
    for p in range(n_p):
        core = labels == p
        if progress:
            progress(0.7 + 0.3 * p / n_p, f"overlap of patch {p}")
        ring = grow_rings(core, rings, VF, F, allowed)
        faces = np.flatnonzero(ring >= 0)
        cover[faces] += 1
        Vs, Fs, pv = submesh(V, F, faces)
        r = ring[faces]
        attrs = {"core": r == 0, "ring": r, "overlap": r > 0, "overlap_rings": int(rings),
                 "strokes": list(map(int, groups[p])) if p < len(groups) else [],
                 "n_core_faces": int(core.sum()), "n_faces": int(faces.size)}
        patches.append(Patch(Mesh(Vs, Fs, name=f"patch_{p}"), faces, pv, p, attrs))
    return Decomposition(labels, patches, snapped, groups, cover, notes)
