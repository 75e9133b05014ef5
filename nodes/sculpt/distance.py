"""Distance queries with gradients: open3d raycasting scenes for the workpiece and target,
precomputed distance grids for static obstacles (table, turntable).

Both give ``(d, g)``: signed distance (negative inside) of query points (n, 3) and its gradient
(n, 3) (unit, pointing away from the surface). Objects pickle (the scene is rebuilt lazily).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MeshDistance", "PrismDistance", "exact_mesh_distance", "DistanceGrid",
           "obstacle_meshes", "obstacle_grid", "QueryTimer",
           "exact_for_margin", "EXACT_MARGIN",
           "mesh_grid", "shared_mesh_distance", "shared_mesh_grid"]


class QueryTimer:
    """Accumulates seconds and query counts of distance evaluations."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.queries = 0


class MeshDistance:
    """Signed (watertight mesh) or unsigned distance to a triangle mesh via open3d.

    Queries are float32 inside open3d (about 1e-7 relative accuracy): gradients are exact
    directions to the closest point, values accurate to ~1e-7 m near the workpiece.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, signed: bool | None = None,
                 timer: QueryTimer | None = None) -> None:
        self.vertices = np.asarray(vertices, float)
        self.faces = np.asarray(faces, np.int64)
        if signed is None:
            import trimesh

            signed = bool(trimesh.Trimesh(self.vertices, self.faces, process=False).is_watertight)
        self.signed = signed
        self.timer = timer or QueryTimer()
        self._scene = None

    def __getstate__(self):
        return {"vertices": self.vertices, "faces": self.faces, "signed": self.signed,
                "timer": QueryTimer(), "_scene": None}

    def _get_scene(self):
        if self._scene is None:
            import open3d as o3d

            sc = o3d.t.geometry.RaycastingScene()
            sc.add_triangles(o3d.core.Tensor(self.vertices.astype(np.float32)),
                             o3d.core.Tensor(self.faces.astype(np.uint32)))
            self._scene = sc
        return self._scene

    def query(self, x: np.ndarray, cutoff: float | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance and gradient. With ``cutoff``, points whose distance to the mesh's
        bounding box exceeds it get that box distance instead (a lower bound of the true
        distance, with its gradient): enough for one-sided penalties active below cutoff."""
        import time

        t0 = time.perf_counter()
        x = np.asarray(x, float)
        shape = x.shape[:-1]
        xf = x.reshape(-1, 3)
        if xf.shape[0] == 0:
            return np.zeros(shape), np.zeros(shape + (3,))
        if cutoff is not None:
            lo, hi = self.vertices.min(0), self.vertices.max(0)
            off = xf - np.clip(xf, lo, hi)
            dbox = np.linalg.norm(off, axis=1)
            far = dbox > cutoff
            d = dbox.copy()
            g = off / np.maximum(dbox, 1e-300)[:, None]
            near = ~far
            if near.any():
                dn, gn = self._exact(xf[near])
                d[near], g[near] = dn, gn
        else:
            d, g = self._exact(xf)
        self.timer.seconds += time.perf_counter() - t0
        self.timer.queries += xf.shape[0]
        return d.reshape(shape), g.reshape(shape + (3,))

    def inside(self, x: np.ndarray) -> np.ndarray:
        """Occupancy (bool) of query points (watertight mesh; majority of 3 ray directions, so
        rays grazing an edge do not flip single points)."""
        import open3d as o3d

        xf = np.asarray(x, float).reshape(-1, 3)
        occ = self._get_scene().compute_occupancy(o3d.core.Tensor(xf.astype(np.float32)),
                                                 nsamples=3)
        return occ.numpy().reshape(np.shape(x)[:-1]) > 0.5

    def _exact(self, xf):
        import open3d as o3d

        sc = self._get_scene()
        xt = o3d.core.Tensor(xf.astype(np.float32))
        res = sc.compute_closest_points(xt)
        cp = res["points"].numpy().astype(float)
        diff = xf - cp
        dist = np.linalg.norm(diff, axis=1)
        nrm = res["primitive_normals"].numpy().astype(float)
        g = np.where(dist[:, None] > 1e-9, diff / np.maximum(dist, 1e-300)[:, None], nrm)
        if self.signed:
            occ = sc.compute_occupancy(xt, nsamples=3).numpy() > 0.5
            sgn = np.where(occ, -1.0, 1.0)
            d = sgn * dist
            g = g * sgn[:, None]
        else:
            d = dist
        return d, g


class PrismDistance(MeshDistance):
    """Exact signed distance to a right prism over a convex polygon, in closed form (float64):
    the same solid as its mesh, without open3d's closest-point and ray-casting queries. The
    cell's static obstacles are such prisms (the table slab: a box; the turntable drum: a
    48-gon cylinder), and their distances are queried for every collision sphere and tool
    point near them in every planner evaluation and export check. Build it with
    :func:`exact_mesh_distance`, which checks that the mesh is this prism.

    The prism is polygon x [zlo, zhi] in the frame (e1, e2, axis); with d2 the polygon's
    signed 2D distance and dz the slab's, d = max(d2, dz) inside and
    sqrt(max(d2, 0)^2 + max(dz, 0)^2) outside (the distance to a product of convex sets)."""

    def __init__(self, vertices, faces, frame: np.ndarray, polygon: np.ndarray, zlo: float,
                 zhi: float, timer: QueryTimer | None = None) -> None:
        super().__init__(vertices, faces, signed=True, timer=timer)
        self.frame = np.asarray(frame, float)        # rows e1, e2, axis
        self.polygon = np.asarray(polygon, float)    # (E, 2), counter-clockwise
        self.zlo, self.zhi = float(zlo), float(zhi)
        self._c = self.polygon.mean(0)
        p = self._p = self.polygon - self._c
        e = self._edge = np.roll(p, -1, axis=0) - p
        self._len2 = (e ** 2).sum(1)
        self._nrm = np.column_stack([e[:, 1], -e[:, 0]]) / np.sqrt(self._len2)[:, None]
        self._pn = (p * self._nrm).sum(1)
        self._pe = (p * e).sum(1)
        self._p2 = (p ** 2).sum(1)

    def _polygon_distance(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (n,) and unit gradient (n, 2) of 2D points to the polygon. The
        nearest edge comes from (n, E) matrix products (squared distances expanded about the
        polygon's centroid); its distance and direction are then computed directly."""
        p, e, nrm, len2 = self._p, self._edge, self._nrm, self._len2
        u = u - self._c
        s = u @ nrm.T - self._pn                                # signed line distances
        inside = (s <= 0).all(1)
        d = np.empty(len(u))
        g = np.empty((len(u), 2))
        if inside.any():
            j = np.argmax(s[inside], axis=1)
            d[inside] = s[inside, j]
            g[inside] = nrm[j]
        out = np.flatnonzero(~inside)
        if len(out):
            uo = u[out]
            ue = uo @ e.T - self._pe                            # (u - p_j) . e_j
            t = np.clip(ue / len2, 0.0, 1.0)
            rr = (uo ** 2).sum(1)[:, None] - 2 * uo @ p.T + self._p2
            j = np.argmin(rr - 2 * t * ue + t ** 2 * len2, axis=1)
            diff = uo - p[j] - t[np.arange(len(j)), j, None] * e[j]
            dist = np.sqrt((diff ** 2).sum(1))
            d[out] = dist
            g[out] = diff / np.maximum(dist, 1e-300)[:, None]
        return d, g

    def _exact(self, xf):
        xf = np.asarray(xf, float)
        d = np.empty(len(xf))
        g = np.empty((len(xf), 3))
        for s0 in range(0, len(xf), 8192):
            sl = slice(s0, s0 + 8192)
            loc = xf[sl] @ self.frame.T
            d2, g2 = self._polygon_distance(loc[:, :2])
            h = loc[:, 2]
            below, above = self.zlo - h, h - self.zhi
            dz = np.maximum(below, above)
            gz = np.where(below > above, -1.0, 1.0)
            gl = np.zeros((len(loc), 3))
            ins = (d2 <= 0) & (dz <= 0)
            side = ins & (d2 > dz)
            gl[side, :2] = g2[side]
            cap = ins & ~side
            gl[cap, 2] = gz[cap]
            dd = np.where(ins, np.maximum(d2, dz), 0.0)
            o = ~ins
            a, b = np.maximum(d2[o], 0.0), np.maximum(dz[o], 0.0)
            r = np.hypot(a, b)
            dd[o] = r
            go = np.zeros((int(o.sum()), 3))
            go[:, :2] = g2[o] * a[:, None]
            go[:, 2] = gz[o] * b
            go /= np.maximum(r, 1e-300)[:, None]
            gl[o] = go
            d[sl] = dd
            g[sl] = gl @ self.frame
        return d, g

    def inside(self, x: np.ndarray) -> np.ndarray:
        xf = np.asarray(x, float).reshape(-1, 3)
        return (self._exact(xf)[0] < 0).reshape(np.shape(x)[:-1])


def exact_mesh_distance(vertices, faces, tol: float = 1e-9) -> MeshDistance:
    """The signed distance of a watertight mesh: a :class:`PrismDistance` (closed form) when
    the mesh is a right prism over a convex polygon (every face normal along one axis or
    perpendicular to it, every vertex on one of the two cap planes, the mesh's volume the
    prism's), else the open3d :class:`MeshDistance`."""
    import trimesh
    from scipy.spatial import ConvexHull

    V = np.asarray(vertices, float)
    F = np.asarray(faces, np.int64)
    tm = trimesh.Trimesh(V, F, process=False)
    fallback = MeshDistance(V, F, signed=True)
    if not (tm.is_watertight and tm.is_convex):
        return fallback
    nrm = tm.face_normals
    scale = float(np.ptp(V, axis=0).max()) or 1.0
    for a in nrm[np.unique(np.round(nrm, 9), axis=0, return_index=True)[1]]:
        c = np.abs(nrm @ a)
        if not np.all((c < 1e-9) | (c > 1 - 1e-9)):
            continue
        e1 = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        frame = np.vstack([e1, np.cross(a, e1), a])
        loc = V @ frame.T
        zlo, zhi = loc[:, 2].min(), loc[:, 2].max()
        if not np.all(np.minimum(np.abs(loc[:, 2] - zlo), np.abs(loc[:, 2] - zhi))
                      < tol * scale):
            continue
        hull = ConvexHull(loc[:, :2])
        # a convex mesh with every vertex on the two cap planes is the hull of its caps,
        # inside the prism (2D hull) x [zlo, zhi]: the same solid exactly when the volumes agree
        if abs(hull.volume * (zhi - zlo) - abs(tm.volume)) > 1e-7 * abs(tm.volume):
            continue
        return PrismDistance(V, F, frame, loc[hull.vertices, :2], zlo, zhi)  # CCW (scipy)
    return fallback


class DistanceGrid:
    """Signed distance sampled on a regular grid; trilinear value (scipy.ndimage.map_coordinates,
    order 1) and the exact gradient of that trilinear interpolant. Outside the grid the value
    continues as (boundary value + distance to the box).

    With ``exact`` meshes the grid is only a screen: every point whose grid value is below
    ``exact_below`` (or that lies outside the grid) gets the exact distance and gradient of
    those meshes. With ``exact_below >= error_bound + threshold`` a point the grid places
    farther than that is truly farther than ``threshold``, so every value that can decide a
    ``d < threshold`` test is exact (the obstacle grid: the same distances as the export-time
    verification, :mod:`.verify`)."""

    def __init__(self, values: np.ndarray, origin: np.ndarray, spacing: float,
                 timer: QueryTimer | None = None, exact: list | None = None,
                 exact_below: float = 0.0) -> None:
        self.values = np.asarray(values, float)
        self.origin = np.asarray(origin, float)
        self.h = float(spacing)
        self.timer = timer or QueryTimer()
        # exact refinement near the limit: points whose grid value is below exact_below (or
        # that lie outside the grid) get the exact minimum over these MeshDistances
        self.exact = list(exact) if exact else None
        self.exact_below = float(exact_below)

    @property
    def error_bound(self) -> float:
        """Largest |trilinear interpolant - f| of a 1-Lipschitz f (a distance) inside the grid:
        the interpolant is a convex combination of corner values, each within its distance to
        the point, and E|corner - x| <= sqrt(sum f_k (1 - f_k)) h <= sqrt(3)/2 h (Jensen)."""
        return 0.5 * np.sqrt(3.0) * self.h

    def __getstate__(self):
        d = dict(self.__dict__)
        d["timer"] = QueryTimer()
        return d

    def query(self, x: np.ndarray, cutoff=None, grad: bool = True
              ) -> tuple[np.ndarray, np.ndarray | None]:
        """Trilinear value (scipy.ndimage.map_coordinates, order 1) and the exact gradient of
        that interpolant (None with ``grad=False``: line-search trials need the value only)."""
        import time

        from scipy.ndimage import map_coordinates

        t0 = time.perf_counter()
        x = np.asarray(x, float)
        shape = x.shape[:-1]
        xf = x.reshape(-1, 3)
        V = self.values
        dims = np.array(V.shape)
        u = (xf - self.origin) / self.h
        uc = np.clip(u, 0, dims - 1.0)
        outside = u - uc
        i0 = np.minimum(np.floor(uc).astype(np.int64), dims - 2)
        f = uc - i0
        sx, sy = dims[1] * dims[2], dims[2]
        base = i0[:, 0] * sx + i0[:, 1] * sy + i0[:, 2]
        flat = V.reshape(-1)
        d = map_coordinates(V, uc.T, order=1, mode="nearest")
        on = np.linalg.norm(outside, axis=1)
        out = on > 0
        g = None
        if grad:
            # the gradient of the trilinear interpolant, corner by corner (the same operations
            # in the same order as the value's weights: results reproducible bit for bit)
            fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
            wx = (1 - fx, fx)
            wy = (1 - fy, fy)
            wz = (1 - fz, fz)
            g = np.zeros_like(xf)
            for dx in (0, 1):
                for dy in (0, 1):
                    for dz in (0, 1):
                        v = flat[base + (dx * sx + dy * sy + dz)]
                        g[:, 0] += v * (1 if dx else -1) * wy[dy] * wz[dz]
                        g[:, 1] += v * wx[dx] * (1 if dy else -1) * wz[dz]
                        g[:, 2] += v * wx[dx] * wy[dy] * (1 if dz else -1)
            g /= self.h
            if out.any():
                g[out] = outside[out] / on[out, None] + 0 * g[out]
        if out.any():
            d = d + on * self.h
        if self.exact:
            near = np.flatnonzero((d < self.exact_below) | out)
            if len(near):
                de = np.full(len(near), np.inf)
                ge = np.zeros((len(near), 3))
                for md in self.exact:
                    dm, gm = md._exact(xf[near])
                    closer = dm < de
                    de[closer], ge[closer] = dm[closer], gm[closer]
                d = d.copy()
                d[near] = de
                if g is not None:
                    g[near] = ge
        self.timer.seconds += time.perf_counter() - t0
        self.timer.queries += xf.shape[0]
        return d.reshape(shape), (None if g is None else g.reshape(shape + (3,)))


def mesh_grid(md: MeshDistance, pad: float, spacing: float, timer=None) -> DistanceGrid:
    """Signed-distance grid of a mesh over its bounding box padded by ``pad``."""
    lo = md.vertices.min(0) - pad
    hi = md.vertices.max(0) + pad
    n = np.maximum(2, np.ceil((hi - lo) / spacing).astype(int) + 1)
    axes = [lo[k] + spacing * np.arange(n[k]) for k in range(3)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    d, _ = md.query(X)
    return DistanceGrid(d.reshape(n), lo, spacing, timer)


_SHARED: dict = {}
_SHARED_MAX = 6


def _mesh_key(vertices, faces, *extra) -> str:
    import hashlib

    h = hashlib.blake2b(repr(extra).encode(), digest_size=16)
    h.update(np.ascontiguousarray(np.asarray(vertices, float)).tobytes())
    h.update(np.ascontiguousarray(np.asarray(faces, np.int64)).tobytes())
    return h.hexdigest()


def _shared(key, make):
    if key not in _SHARED:
        while len(_SHARED) >= _SHARED_MAX:
            _SHARED.pop(next(iter(_SHARED)))
        _SHARED[key] = make()
    return _SHARED[key]


def shared_mesh_distance(vertices, faces, timer: QueryTimer | None = None) -> MeshDistance:
    """A :class:`MeshDistance` of this mesh whose open3d scene and watertightness test are
    built once per process and mesh content (the planner's re-planning rounds and fallback
    attempts query the same workpiece and target many times); the timer is the caller's."""
    key = _mesh_key(vertices, faces, "md")
    base = _shared(key, lambda: MeshDistance(vertices, faces))
    md = MeshDistance(base.vertices, base.faces, signed=base.signed, timer=timer)
    md._scene = base._get_scene()
    return md


def shared_mesh_grid(md: MeshDistance, pad: float, spacing: float,
                     timer: QueryTimer | None = None) -> DistanceGrid:
    """:func:`mesh_grid`, computed once per process and (mesh content, pad, spacing); the
    values are the same array (read-only use), the timer is the caller's."""
    key = _mesh_key(md.vertices, md.faces, "grid", float(pad), float(spacing))
    g = _shared(key, lambda: mesh_grid(md, pad, spacing))
    return DistanceGrid(g.values, g.origin, g.h, timer)


def obstacle_meshes(robot) -> list:
    """Static obstacles of the cell as trimesh meshes in the world: the table (a slab below
    z = table_z, with a hole around the robot base) and the turntable drum."""
    import trimesh

    c = robot.turntable_center
    a = robot.turntable_axis
    h = robot.turntable_height
    drum = trimesh.creation.cylinder(radius=robot.turntable_radius, height=h, sections=48)
    # cylinder is centred on the origin along z: align with the axis, top at the centre
    z = np.array([0, 0, 1.0])
    R = np.eye(4)
    v = np.cross(z, a)
    if np.linalg.norm(v) > 1e-9:
        R = trimesh.transformations.rotation_matrix(np.arccos(np.clip(z @ a, -1, 1)), v)
    drum.apply_transform(R)
    drum.apply_translation(c - a * h / 2)
    table = trimesh.creation.box(extents=[2.0, 2.0, 0.05])
    table.apply_translation([0.3, 0, robot.table_z - 0.025])
    return [table, drum]


_GRID_CACHE: dict = {}


#: clearance thresholds (margin, metres) up to which obstacle_grid's values are exact by default
EXACT_MARGIN = 0.02


def obstacle_grid(robot, spacing: float = 0.02, bounds=None, timer: QueryTimer | None = None,
                  extra: list | None = None, exact_margin: float = EXACT_MARGIN
                  ) -> DistanceGrid:
    """Distance grid of the union of the static obstacles (min of their signed distances);
    ``extra``: more watertight obstacle meshes (trimesh or objects with vertices/faces) in the
    world frame. Cached per process by content.

    The grid screens; near the limit the values are exact mesh distances (the meshes the
    export-time verification uses): every point within ``error_bound`` (sqrt(3)/2 spacing)
    + the largest collision-sphere radius + ``exact_margin`` of an obstacle by the grid's
    estimate is queried exactly, so every clearance test against a margin up to
    ``exact_margin`` sees the exact distance. (A 20 mm grid alone is up to 17 mm off near the
    table's and the drum's edges, where the distance is far from trilinear.)"""
    import hashlib

    meshes = obstacle_meshes(robot) + list(extra or [])
    band = 0.5 * np.sqrt(3.0) * spacing + float(np.max(robot.spheres_r, initial=0.0)) \
        + float(exact_margin)
    h = hashlib.blake2b(repr((spacing, None if bounds is None else np.asarray(bounds).tolist(),
                              band)).encode(), digest_size=16)
    for m in meshes:
        h.update(np.ascontiguousarray(np.asarray(m.vertices, float)).tobytes())
        h.update(np.ascontiguousarray(np.asarray(m.faces, np.int64)).tobytes())
    key = h.hexdigest()
    if key in _GRID_CACHE:
        g = _GRID_CACHE[key]
        return DistanceGrid(g.values, g.origin, g.h, timer, g.exact, g.exact_below)
    if bounds is None:
        bounds = np.array([[-0.9, -0.9, robot.table_z - 0.1], [1.1, 0.9, 1.0]])
    lo, hi = np.asarray(bounds, float)
    n = np.maximum(2, np.ceil((hi - lo) / spacing).astype(int) + 1)
    axes = [lo[k] + spacing * np.arange(n[k]) for k in range(3)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    vals = np.full(len(X), np.inf)
    mds = []
    for m in meshes:
        md = exact_mesh_distance(m.vertices, m.faces)
        d, _ = md.query(X)
        vals = np.minimum(vals, d)
        mds.append(md)
    g = DistanceGrid(vals.reshape(n), lo, spacing, timer, mds, band)
    _GRID_CACHE[key] = g
    return g


def exact_for_margin(grid, robot, margin: float):
    """``grid`` (an :func:`obstacle_grid`) with its exact band widened, when needed, so that
    clearance tests of the robot's spheres and tool points against ``margin`` see exact
    distances (same values and meshes; other distance objects are returned as they are)."""
    if not isinstance(grid, DistanceGrid) or not grid.exact:
        return grid
    need = grid.error_bound + float(np.max(robot.spheres_r, initial=0.0)) + float(margin)
    if grid.exact_below >= need:
        return grid
    return DistanceGrid(grid.values, grid.origin, grid.h, grid.timer, grid.exact, need)
