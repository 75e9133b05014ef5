"""Remeshing to a target edge length: isotropic remeshing (Botsch & Kobbelt 2004), or
subdivision + quadric decimation.

``isotropic_remesh`` repeats, ``iterations`` times:

1. split every edge longer than 4/3 L at its midpoint;
2. collapse every edge shorter than 4/5 L into its midpoint (or into its boundary end), unless
   that breaks the link condition, creates an edge longer than 4/3 L, or flips a face;
3. flip edges whose flip brings the four valences closer to 6 (4 on the boundary), unless that
   folds the two faces;
4. tangential relaxation: move each interior vertex toward the area-weighted centroid of its
   neighbours within its tangent plane, then project it back onto the input surface (closest
   point, open3d RaycastingScene). Boundary vertices stay on the input boundary polyline
   (they are only created on it by splits and never moved).

The topological steps loop over edges in Python (a few µs per candidate edge); measured about
3–4 s per 10k output faces for 5 iterations, more when the input is much finer than the target
(every collapse is a Python step). A much too coarse input is first refined by vectorized 1-to-4
midpoint subdivision. The geometric steps are vectorized.

``subdivide_decimate`` is the fallback: ``trimesh.remesh.subdivide_to_size`` to refine, and
``open3d`` quadric decimation to coarsen to the face count of equilateral triangles of side L
(quadric decimation adapts to curvature, so edge lengths are far less uniform).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import trimesh

from fabflow.nodes.geometry import operators as op
from fabflow.nodes.geometry.checks import check_mesh

__all__ = ["isotropic_remesh", "subdivide_decimate", "edge_length_stats"]


def edge_length_stats(V, F) -> dict:
    """Mean, min, max, std of the unique edge lengths, and the counts."""
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64).reshape(-1, 3)
    if F.shape[0] == 0:
        return {"mean": 0.0, "min": 0.0, "max": 0.0, "std": 0.0, "edges": 0, "faces": 0,
                "vertices": int(V.shape[0])}
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    e = np.unique(e, axis=0)
    ell = np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1)
    return {"mean": float(ell.mean()), "min": float(ell.min()), "max": float(ell.max()),
            "std": float(ell.std()), "edges": int(e.shape[0]), "faces": int(F.shape[0]),
            "vertices": int(V.shape[0])}


class _Projector:
    """Closest points on the input surface (open3d, float32), or identity without open3d."""

    def __init__(self, V, F) -> None:
        self.scale = float(np.linalg.norm(V.max(0) - V.min(0))) if len(V) else 1.0
        self.center = V.mean(0) if len(V) else np.zeros(3)
        try:
            import open3d as o3d

            scene = o3d.t.geometry.RaycastingScene()
            # centred and scaled to unit size: float32 keeps ~1e-7 relative precision
            Vn = ((V - self.center) / self.scale).astype(np.float32)
            scene.add_triangles(o3d.core.Tensor(Vn), o3d.core.Tensor(F.astype(np.uint32)))
            self._scene = scene
            self._o3d = o3d
        except Exception:  # pragma: no cover - open3d missing
            self._scene = None

    def __call__(self, P: np.ndarray) -> np.ndarray:
        if self._scene is None or len(P) == 0:
            return P
        q = ((P - self.center) / self.scale).astype(np.float32)
        ans = self._scene.compute_closest_points(self._o3d.core.Tensor(q))
        return ans["points"].numpy().astype(np.float64) * self.scale + self.center


def _sub(p, q):
    return (p[0] - q[0], p[1] - q[1], p[2] - q[2])


def _cross(u, v):
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _mid(p, q):
    return (0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1]), 0.5 * (p[2] + q[2]))


class _Mesh:
    """Minimal mutable triangle mesh: face list, vertex→faces sets, growable positions."""

    def __init__(self, V: np.ndarray, F: np.ndarray) -> None:
        self.P = [tuple(p) for p in np.asarray(V, float).tolist()]  # tuples: fast scalar math
        self.F: list[list[int] | None] = [list(map(int, f)) for f in F]
        self.vf: list[set[int]] = [set() for _ in range(len(V))]
        for i, f in enumerate(self.F):
            for v in f:
                self.vf[v].add(i)
        self.fixed: list[bool] = [False] * len(V)  # boundary (and non-manifold) vertices

    # -- queries
    def edge_faces(self, a: int, b: int) -> list[int]:
        return [f for f in self.vf[a] if b in self.F[f]]

    def neighbours(self, v: int) -> set[int]:
        out: set[int] = set()
        for f in self.vf[v]:
            out.update(self.F[f])
        out.discard(v)
        return out

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        faces = np.array([f for f in self.F if f is not None], dtype=np.int64).reshape(-1, 3)
        V = np.array(self.P, float).reshape(-1, 3)
        used = np.unique(faces)
        remap = np.full(len(V), -1, np.int64)
        remap[used] = np.arange(used.size)
        return V[used], remap[faces]

    def edges(self) -> np.ndarray:
        faces = np.array([f for f in self.F if f is not None], dtype=np.int64).reshape(-1, 3)
        e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
        n = len(self.P)
        key, cnt = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
        return np.stack([key // n, key % n], 1), cnt

    def mark_boundary(self) -> None:
        e, cnt = self.edges()
        fixed = np.zeros(len(self.P), bool)
        fixed[e[cnt == 1].ravel()] = True
        fixed[e[cnt > 2].ravel()] = True  # non-manifold edges are frozen too
        self.fixed = fixed.tolist()

    # -- operations
    def _add_face(self, f: list[int]) -> int:
        self.F.append(f)
        i = len(self.F) - 1
        for v in f:
            self.vf[v].add(i)
        return i

    def _kill_face(self, i: int) -> None:
        for v in self.F[i]:
            self.vf[v].discard(i)
        self.F[i] = None

    def split(self, a: int, b: int) -> int:
        faces = self.edge_faces(a, b)
        p = len(self.P)
        self.P.append(_mid(self.P[a], self.P[b]))
        self.vf.append(set())
        boundary = len(faces) == 1
        self.fixed.append(boundary)
        for fi in faces:
            f = self.F[fi]
            k = f.index(a)
            y, z = f[(k + 1) % 3], f[(k + 2) % 3]
            self._kill_face(fi)
            if y == b:  # (a, b, c)
                c = z
                self._add_face([a, p, c])
                self._add_face([p, b, c])
            else:  # (a, c, b): edge b -> a
                c = y
                self._add_face([b, p, c])
                self._add_face([p, a, c])
        return p

    def _normal(self, f: list[int], pos: dict | None = None):
        q = [pos.get(v, self.P[v]) if pos else self.P[v] for v in f]
        return _cross(_sub(q[1], q[0]), _sub(q[2], q[0]))

    def collapse(self, a: int, b: int, high: float) -> bool:
        """Collapse edge ab (a removed); returns False when refused."""
        fa, fb = self.fixed[a], self.fixed[b]
        if fa and fb:
            return False  # keeps boundaries (and their corners) intact
        if fa:
            a, b = b, a  # keep the boundary vertex
            fa, fb = fb, fa
        shared = self.edge_faces(a, b)
        if len(shared) != 2:
            return False
        opp = {v for fi in shared for v in self.F[fi]} - {a, b}
        na, nb = self.neighbours(a), self.neighbours(b)
        if (na & nb) != opp:
            return False  # link condition
        if len(na) <= 3 or len(nb) <= 3:
            return False  # would create a degenerate (tetrahedral) configuration
        newp = self.P[b] if fb else _mid(self.P[a], self.P[b])
        for v in na | nb:
            if v not in (a, b) and math.dist(newp, self.P[v]) > high:
                return False
        pos = {a: newp, b: newp}
        for fi in (self.vf[a] | self.vf[b]) - set(shared):
            f = self.F[fi]
            n0 = self._normal(f)
            n1 = self._normal(f, pos)
            l0, l1 = math.sqrt(_dot(n0, n0)), math.sqrt(_dot(n1, n1))
            if l1 <= 1e-14 * max(l0, 1e-300) or _dot(n0, n1) <= 0.2 * l0 * l1:
                return False  # face would flip or degenerate
        for fi in shared:
            self._kill_face(fi)
        for fi in list(self.vf[a]):
            f = self.F[fi]
            f[f.index(a)] = b
            self.vf[b].add(fi)
        self.vf[a] = set()
        self.P[b] = newp
        return True

    def flip(self, a: int, b: int) -> bool:
        shared = self.edge_faces(a, b)
        if len(shared) != 2:
            return False
        f0, f1 = self.F[shared[0]], self.F[shared[1]]
        k = f0.index(a)
        if f0[(k + 1) % 3] != b:
            f0, f1 = f1, f0
            shared = shared[::-1]
            k = f0.index(a)
        if f0[(k + 1) % 3] != b:
            return False  # inconsistent orientation
        c = f0[(k + 2) % 3]
        d = [v for v in f1 if v not in (a, b)][0]
        if c == d or d in self.neighbours(c):
            return False
        new0, new1 = [a, d, c], [d, b, c]
        n0, n1 = self._normal(f0), self._normal(f1)
        n_old = (n0[0] + n1[0], n0[1] + n1[1], n0[2] + n1[2])
        lo = math.sqrt(_dot(n_old, n_old))
        for nf in (new0, new1):
            n = self._normal(nf)
            ln = math.sqrt(_dot(n, n))
            if ln <= 1e-14 * lo or _dot(n, n_old) <= 0.2 * ln * lo:
                return False
        self._kill_face(shared[0])
        self._kill_face(shared[1])
        self._add_face(new0)
        self._add_face(new1)
        return True


def _relax(V, F, fixed, project, iters: int = 1):
    n = V.shape[0]
    for _ in range(iters):
        A = op.face_areas(V, F)
        C = V[F].mean(axis=1)
        w = np.bincount(F.ravel(), weights=np.repeat(A, 3), minlength=n)
        target = np.stack([np.bincount(F.ravel(), weights=np.repeat(A, 3) * np.repeat(C[:, j], 3),
                                       minlength=n) for j in range(3)], 1)
        ok = (w > 0) & ~fixed
        target[ok] /= w[ok, None]
        N = op.vertex_normals(V, F)
        d = target - V
        d -= np.einsum("ij,ij->i", d, N)[:, None] * N
        V = V.copy()
        V[ok] += d[ok]
        V[ok] = project(V[ok])
    return V


def isotropic_remesh(V, F, target: float, iterations: int = 5,
                     progress: Callable[[float, str], None] | None = None):
    """Isotropic remeshing of (V, F) to edge length ``target``; returns (V, F).

    ``progress(fraction, message)`` is called after the splits and at the end of each round.
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64).reshape(-1, 3)
    check_mesh(V, F, "remesh", need_faces=True)
    project = _Projector(V, F)
    high, low = 4.0 / 3.0 * target, 4.0 / 5.0 * target
    # much too coarse: vectorized 1-to-4 midpoint subdivision first (midpoints lie on the
    # input faces), so that the edge-by-edge splits below only finish the job
    while edge_length_stats(V, F)["mean"] > 2.0 * high and F.shape[0] < 4e6:
        V, F = trimesh.remesh.subdivide(V, F)
    M = _Mesh(V, F)
    M.mark_boundary()
    for it in range(iterations):
        # 1. split long edges (longest first)
        e, _ = M.edges()
        P = np.array(M.P)
        ell = np.linalg.norm(P[e[:, 0]] - P[e[:, 1]], axis=1)
        queue = [tuple(x) for x in e[np.argsort(-ell)][np.sort(ell)[::-1] > high]]
        while queue:
            a, b = queue.pop()
            if not M.edge_faces(a, b) or math.dist(M.P[a], M.P[b]) <= high:
                continue
            p = M.split(a, b)
            if math.dist(M.P[a], M.P[p]) > high:
                queue += [(a, p), (p, b)]
        if progress is not None:
            progress((it + 0.3) / iterations, f"remesh iteration {it + 1}: splits")
        # 2. collapse short edges (shortest first)
        e, _ = M.edges()
        P = np.array(M.P)
        ell = np.linalg.norm(P[e[:, 0]] - P[e[:, 1]], axis=1)
        order = np.argsort(ell)
        for a, b in e[order[ell[order] < low]].tolist():
            if not M.vf[a] or not M.vf[b]:
                continue
            if math.dist(M.P[a], M.P[b]) >= low or not M.edge_faces(a, b):
                continue
            M.collapse(a, b, high)
        # 3. valence-improving flips
        e, cnt = M.edges()
        val = np.bincount(np.concatenate([e[:, 0], e[:, 1]]), minlength=len(M.P))
        opt = np.where(np.array(M.fixed), 4, 6)
        for a, b in e[cnt == 2].tolist():
            sh = M.edge_faces(a, b)
            if len(sh) != 2:
                continue
            c = [v for v in M.F[sh[0]] if v not in (a, b)][0]
            d = [v for v in M.F[sh[1]] if v not in (a, b)][0]
            before = sum((val[x] - opt[x]) ** 2 for x in (a, b, c, d))
            after = ((val[a] - 1 - opt[a]) ** 2 + (val[b] - 1 - opt[b]) ** 2
                     + (val[c] + 1 - opt[c]) ** 2 + (val[d] + 1 - opt[d]) ** 2)
            if after < before and val[a] > 3 and val[b] > 3 and M.flip(a, b):
                val[a] -= 1
                val[b] -= 1
                val[c] += 1
                val[d] += 1
        # 4. tangential relaxation + projection
        Vc = np.array(M.P)
        faces = np.array([f for f in M.F if f is not None], dtype=np.int64)
        Vc = _relax(Vc, faces, np.array(M.fixed) | np.array([not s for s in M.vf]), project)
        M.P = [tuple(p) for p in Vc.tolist()]
        if progress is not None:
            progress((it + 1) / iterations, f"remesh iteration {it + 1} done")
    return M.arrays()


def subdivide_decimate(V, F, target: float):
    """Refine with trimesh.remesh.subdivide_to_size, then coarsen with open3d quadric
    decimation to ``area / (√3/4 · target²)`` faces; returns (V, F)."""
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64).reshape(-1, 3)
    check_mesh(V, F, "remesh", need_faces=True)
    stats = edge_length_stats(V, F)
    if stats["max"] > target:
        V, F = trimesh.remesh.subdivide_to_size(V, F, max_edge=target, max_iter=30)
        tm = trimesh.Trimesh(V, F, process=True)  # merge the soup's duplicate vertices
        V, F = np.asarray(tm.vertices), np.asarray(tm.faces)
    area = float(np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]),
                                axis=1).sum() / 2)
    want = max(4, int(round(area / (np.sqrt(3) / 4 * target**2))))
    if want < F.shape[0]:
        import open3d as o3d

        om = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V),
                                       o3d.utility.Vector3iVector(F.astype(np.int32)))
        om = om.simplify_quadric_decimation(target_number_of_triangles=want)
        om.remove_unreferenced_vertices()
        V, F = np.asarray(om.vertices), np.asarray(om.triangles, dtype=np.int64)
    return V, F
