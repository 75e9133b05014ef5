"""Material-removal preview of the wire loop and deviation metrics.

The stock is a voxel model (occupancy of voxel centres). Between two consecutive tool poses a
voxel centre x is removed when the loop plane passes it — its facing coordinate
y_T = f . (x - o) changes sign — and, at the crossing, its in-plane coordinates (x_T, z_T)
(interpolated linearly between the two poses) lie inside the closed loop polygon.

The carved surface (:func:`surface_mesh`) is the marching-cubes surface (scikit-image) of the
smoothed occupancy; where the stock is untouched it follows the stock's own surface through a
sub-voxel field of its signed distance (:func:`stock_field`), so the blank shows no voxel
terraces. Where the loop cut, a stock that records its cut (:meth:`VoxelStock.track_cut`,
started by :func:`stock_field`) keeps per voxel the signed distance, in the loop's plane at the
crossing, from the voxel centre to the loop polygon (negative inside: removed), the smallest of
every crossing: its zero level is the swept surface itself, so the carved clay shows no voxel
terraces either (at 1 mm voxels a gently sloped cut was a staircase of 1 mm steps).
:func:`boundary_mesh` gives the voxel faces themselves (exact for the voxel model).
Deviation from the target: RMS and Hausdorff both ways, signed over-/under-cut (distances and
volumes), coverage.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from matplotlib.path import Path as MplPath

from .distance import MeshDistance

__all__ = ["VoxelStock", "voxelize", "carve", "carve_poses", "boundary_mesh", "deviation",
           "carvable_figures",
           "remove_islands", "surface_mesh", "stock_field",
           "patch_deviations"]


@dataclasses.dataclass
class VoxelStock:
    occ: np.ndarray      # (nx, ny, nz) bool
    origin: np.ndarray   # centre of voxel (0,0,0)
    h: float
    # (nx, ny, nz) float32 or None: signed in-plane distance (m) of each voxel centre to the
    # loop polygon at its crossings (smallest; negative: inside, removed), +inf if never crossed
    cut: np.ndarray | None = None

    def track_cut(self) -> VoxelStock:
        """Start recording the cut's sub-voxel distance (:attr:`cut`); returns self."""
        if self.cut is None:
            self.cut = np.full(self.occ.shape, np.inf, np.float32)
        return self

    def centres(self, idx=None) -> np.ndarray:
        if idx is None:
            idx = np.argwhere(self.occ)
        return self.origin + self.h * np.asarray(idx, float)

    @property
    def volume(self) -> float:
        return float(self.occ.sum()) * self.h ** 3

    def copy(self) -> VoxelStock:
        return VoxelStock(self.occ.copy(), self.origin.copy(), self.h,
                          None if self.cut is None else self.cut.copy())


def voxelize(vertices, faces, h: float, pad: int = 2) -> VoxelStock:
    """Voxel model of a watertight mesh (centres inside are full), spacing h."""
    V = np.asarray(vertices, float)
    lo = V.min(0) + 0.5 * h - pad * h   # cell-centred: the cells tile the bounding box
    hi = V.max(0) + pad * h
    n = np.ceil((hi - lo) / h).astype(int) + 1
    axes = [lo[k] + h * np.arange(n[k]) for k in range(3)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    md = MeshDistance(V, faces, signed=True)
    occ = np.zeros(len(X), bool)
    for s in range(0, len(X), 2_000_000):
        occ[s:s + 2_000_000] = md.inside(X[s:s + 2_000_000])
    return VoxelStock(occ.reshape(n), lo, h)


def _polygon_distance(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Unsigned distance of the points p (n, 2) to the closed polygon's edges (k, 2)."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-30)
    best = np.full(len(p), np.inf)
    for s in range(0, len(p), 4096):
        q = p[s:s + 4096, None, :] - a[None]
        t = np.clip(np.einsum("nkj,kj->nk", q, ab) / L2, 0.0, 1.0)
        d = q - t[..., None] * ab[None]
        best[s:s + 4096] = np.sqrt(np.einsum("nkj,nkj->nk", d, d).min(axis=1))
    return best


def carve_poses(stock: VoxelStock, origins, frames, loop_xz, active=None) -> int:
    """Remove (in place) the voxels swept by the loop between consecutive poses.

    origins (T, 3), frames (T, 3, 3) (columns = tool axes x, y, z) in the stock's frame;
    loop_xz (k, 2): closed loop polygon in the tool's (x, z) plane; active (T-1,) bool: which
    pairs cut. Returns the number of voxels removed. A stock recording its cut
    (``stock.cut``, :meth:`VoxelStock.track_cut`) also gets, for every voxel the loop plane
    crosses (kept, or removed less than 1.5 voxels deep), the smallest signed distance of its
    crossing point to the loop polygon.
    """
    loop_xz = np.asarray(loop_xz, float)
    poly = MplPath(np.vstack([loop_xz, loop_xz[:1]]))
    h = stock.h
    track = stock.cut is not None
    L3 = np.column_stack([loop_xz[:, 0], np.zeros(len(loop_xz)), loop_xz[:, 1]])
    removed = 0
    T = len(origins)
    for i in range(T - 1):
        if active is not None and not active[i]:
            continue
        oa, ob = origins[i], origins[i + 1]
        # bounding box of the loop at both poses (the swept region lies between them; the
        # rotation between two samples is small)
        W = np.vstack([oa + L3 @ frames[i].T, ob + L3 @ frames[i + 1].T])
        lo = np.maximum(np.floor((W.min(0) - h - stock.origin) / h).astype(int), 0)
        hi = np.minimum(np.ceil((W.max(0) + h - stock.origin) / h).astype(int) + 1,
                        stock.occ.shape)
        if np.any(hi <= lo):
            continue
        sub = stock.occ[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
        if track:
            csub = stock.cut[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
            # removed voxels near the cut's surface still take a smaller distance
            idx = np.argwhere(sub | (np.isfinite(csub) & (csub > -1.5 * h)))
        else:
            idx = np.argwhere(sub)
        if len(idx) == 0:
            continue
        x = stock.origin + h * (idx + lo)
        ta = (x - oa) @ frames[i]       # tool coordinates at pose a
        tb = (x - ob) @ frames[i + 1]
        ya, yb = ta[:, 1], tb[:, 1]
        cross = (ya * yb <= 0) & (ya != yb)
        if not cross.any():
            continue
        t = ya[cross] / (ya[cross] - yb[cross])
        p = (1 - t)[:, None] * ta[cross][:, [0, 2]] + t[:, None] * tb[cross][:, [0, 2]]
        inside = poly.contains_points(p)
        ci = idx[np.flatnonzero(cross)]
        if track:
            c = _polygon_distance(p, loop_xz)
            c[inside] *= -1.0
            prev = csub[ci[:, 0], ci[:, 1], ci[:, 2]]
            csub[ci[:, 0], ci[:, 1], ci[:, 2]] = np.minimum(prev, c).astype(np.float32)
        kill = ci[inside]
        kill = kill[sub[kill[:, 0], kill[:, 1], kill[:, 2]]]
        sub[kill[:, 0], kill[:, 1], kill[:, 2]] = False
        removed += len(kill)
    return removed


def _object_poses(robot, q):
    """Tool origins (n, 3) and frames (n, 3, 3) in the object frame of the joint states q."""
    from .kinematics import rot_axis

    k = robot.kin(q[:, :6])
    th = q[:, 6]
    o = robot.to_object(k.tool[:, None, :3, 3], th)[:, 0] if len(th) else np.zeros((0, 3))
    F = np.einsum("nab,nbc->nac", rot_axis(robot.turntable_axis, -th), k.tool[:, :3, :3])
    return o, F


def carve(stock: VoxelStock, robot, traj, tool=None, step: float | None = None) -> int:
    """Carve the stock (object frame) along a Trajectory: cut and inter samples, the
    turntable angle of each sample mapping world poses into the object frame.

    step (metres): between two consecutive samples of a toolpath the arm moves in joint space
    (movej); with a step, that motion is sampled (joints interpolated linearly) so that no
    point of the loop moves more than ``step`` between two carved poses: what the loop really
    sweeps, where a tool turning or swinging between sparse samples cuts off the chord of the
    two poses alone (the face's nose: 4 mm deeper at 1 mm steps). Default: the stock's voxel
    when it records its cut (:meth:`VoxelStock.track_cut`, the carved preview), else none
    (the planner's and the export check's workpiece state, carved at the samples only)."""
    tool = tool or robot.tool
    if step is None and stock.cut is not None:
        step = stock.h
    q = np.asarray(traj.q, float)
    lab = traj.labels
    act = (lab[:-1] != 0) & (lab[1:] != 0) & (traj.path_id[:-1] == traj.path_id[1:])
    o, F = _object_poses(robot, q)
    if step and len(q) > 1:
        r = float(np.linalg.norm(tool.loop, axis=1).max())
        dr = np.linalg.norm(np.diff(o, axis=0), axis=1)
        c = np.einsum("nab,nab->n", F[:-1], F[1:])      # trace(Fa^T Fb)
        ang = np.arccos(np.clip(0.5 * (c - 1.0), -1.0, 1.0))
        n = np.where(act, np.maximum(1, np.ceil((dr + r * ang) / step)), 1).astype(int)
        if n.max() > 1:
            rows, acts = [q[:1]], []
            for i in range(len(q) - 1):
                t = (np.arange(1, n[i] + 1) / n[i])[:, None]
                rows.append(q[i] + t * (q[i + 1] - q[i]))
                acts.append(np.full(n[i], act[i]))
            q = np.vstack(rows)
            act = np.concatenate(acts)
            o, F = _object_poses(robot, q)
    return carve_poses(stock, o, F, tool.loop[:, [0, 2]], act)


def boundary_mesh(stock: VoxelStock):
    """Triangle mesh of the faces between full and empty voxels (outward oriented)."""
    occ = np.pad(stock.occ, 1)
    h = stock.h
    V, F = [], []
    nv = 0
    # unit-cube face corners per axis direction (+/-)
    for ax in range(3):
        for sgn in (1, -1):
            sh = np.roll(occ, -sgn, axis=ax)
            face = occ & ~sh
            idx = np.argwhere(face) - 1  # voxel indices in the unpadded grid
            if len(idx) == 0:
                continue
            c = stock.origin + h * idx.astype(float)
            u, v = [a for a in range(3) if a != ax]
            off = np.zeros(3)
            off[ax] = 0.5 * sgn * h
            du = np.zeros(3)
            du[u] = 0.5 * h
            dv = np.zeros(3)
            dv[v] = 0.5 * h
            quad = np.stack([c + off - du - dv, c + off + du - dv, c + off + du + dv,
                             c + off - du + dv], axis=1)
            m = len(idx)
            V.append(quad.reshape(-1, 3))
            base = nv + 4 * np.arange(m)[:, None]
            tri = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]])
            # orientation: normal along sgn * e_ax
            n = np.cross(du, dv)
            if np.dot(n, off) < 0:
                tri = tri[:, ::-1]
            F.append(tri)
            nv += 4 * m
    if not V:
        return np.zeros((0, 3)), np.zeros((0, 3), int)
    V = np.vstack(V)
    F = np.vstack(F)
    q = np.round((V - stock.origin) / (0.5 * h)).astype(np.int64)
    uq, inv = np.unique(q, axis=0, return_inverse=True)
    Vu = stock.origin + 0.5 * h * uq
    return Vu, inv.reshape(-1)[F]


def _surface_samples(V, F, n: int, seed: int = 0):
    import trimesh

    tm = trimesh.Trimesh(V, F, process=False)
    pts, _ = trimesh.sample.sample_surface(tm, n, seed=seed)
    return np.asarray(pts)


def deviation(carved_v, carved_f, target_v, target_f, n_samples: int = 20000,
              coverage_tol: float = 0.001, region=None) -> dict:
    """Deviation of a carved surface C from the target T (metres).

    C->T uses signed distance to the target (positive outside: material left = under-cut;
    negative inside: over-cut). ``region`` optionally restricts both sample sets to points
    within a box ((lo, hi) arrays). Coverage: fraction of target samples within coverage_tol
    of C. Vertices are included in the samples so that the extremes are found.
    """
    cs = np.vstack([_surface_samples(carved_v, carved_f, n_samples, 1), carved_v])
    ts = np.vstack([_surface_samples(target_v, target_f, n_samples, 2), target_v])
    if region is not None:
        lo, hi = (np.asarray(a, float) for a in region)
        cs = cs[np.all((cs >= lo) & (cs <= hi), axis=1)]
        ts = ts[np.all((ts >= lo) & (ts <= hi), axis=1)]
    tgt = MeshDistance(target_v, target_f)
    car = MeshDistance(carved_v, carved_f, signed=False)
    d_ct, _ = tgt.query(cs)
    d_tc, _ = car.query(ts)
    a_ct = np.abs(d_ct)
    return {
        "rms_carved_to_target": float(np.sqrt(np.mean(a_ct ** 2))),
        "rms_target_to_carved": float(np.sqrt(np.mean(d_tc ** 2))),
        "hausdorff_carved_to_target": float(a_ct.max()),
        "hausdorff_target_to_carved": float(d_tc.max()),
        "hausdorff": float(max(a_ct.max(), d_tc.max())),
        "p95_carved_to_target": float(np.percentile(a_ct, 95)),
        "chamfer": float(0.5 * (a_ct.mean() + d_tc.mean())),
        "max_undercut": float(max(d_ct.max(), 0.0)) if tgt.signed else float("nan"),
        "max_overcut": float(max(-d_ct.min(), 0.0)) if tgt.signed else float("nan"),
        "coverage": float(np.mean(d_tc <= coverage_tol)),
        "signed_carved_to_target": d_ct, "carved_samples": cs,
    }


def patch_deviations(carved_v, carved_f, target_v, target_f, patch_positions: list,
                     radii: list, coverage_tol: float = 0.001,
                     n_samples: int = 40000) -> list[dict]:
    """Deviation figures of a carved surface C from the target T per patch: only the surface
    samples within ``radii[i]`` (metres) of the patch's tool positions ``patch_positions[i]``
    (m, 3) count. A patch without samples near its poses gets only its sample counts (no
    ``hausdorff``)."""
    from scipy.spatial import cKDTree

    cs = np.vstack([_surface_samples(carved_v, carved_f, n_samples, 1), carved_v])
    ts = np.vstack([_surface_samples(target_v, target_f, n_samples, 2), target_v])
    d_ct, _ = MeshDistance(target_v, target_f).query(cs)
    d_tc, _ = MeshDistance(carved_v, carved_f, signed=False).query(ts)
    whole = carvable_figures(cs, ts, d_ct, d_tc, patch_positions, radii)
    out = []
    for positions, r in zip(patch_positions, radii, strict=True):
        tree = cKDTree(positions)
        mc = tree.query(cs, k=1)[0] <= r
        mt = tree.query(ts, k=1)[0] <= r
        a = np.abs(d_ct[mc])
        b = d_tc[mt]
        figs = {"deviation_region_radius": r, "carved_samples_in_patch": int(mc.sum()),
                "target_samples_in_patch": int(mt.sum())}
        if mc.any() and mt.any():
            figs.update({
                "rms_carved_to_target": float(np.sqrt(np.mean(a ** 2))),
                "rms_target_to_carved": float(np.sqrt(np.mean(b ** 2))),
                "hausdorff_carved_to_target": float(a.max()),
                "hausdorff_target_to_carved": float(b.max()),
                "hausdorff": float(max(a.max(), b.max())),
                "max_undercut": float(max(d_ct[mc].max(), 0.0)),
                "max_overcut": float(max(-d_ct[mc].min(), 0.0)),
                "coverage": float(np.mean(b <= coverage_tol)),
                "coverage_tol": coverage_tol})
        figs.update(whole)
        out.append(figs)
    return out


def carvable_figures(cs, ts, d_ct, d_tc, patch_positions: list, radii: list) -> dict:
    """The whole model's deviation over its carvable surface: the target samples ``ts``
    within a patch's radius of any of its tool positions (the surface the patches' toolpaths
    are drawn over; a flat base or walls steeper than the decomposition's max_tilt are not
    carvable), and the carved samples ``cs`` over the same region. Coverage within 1 mm and
    2 mm (fraction of the carvable target samples that close to the carved surface), RMS and
    95th percentile of |carved -> target|, the under-cut share. Keys ``carvable_*``."""
    from scipy.spatial import cKDTree

    mt = np.zeros(len(ts), bool)
    mc = np.zeros(len(cs), bool)
    for positions, r in zip(patch_positions, radii, strict=True):
        if len(positions) == 0:
            continue
        tree = cKDTree(positions)
        mt |= tree.query(ts, k=1)[0] <= r
        mc |= tree.query(cs, k=1)[0] <= r
    figs = {"carvable_target_samples": int(mt.sum()),
            "carvable_fraction_of_target": float(mt.mean()) if len(mt) else 0.0}
    if mt.any() and mc.any():
        a = np.abs(d_ct[mc])
        figs.update({
            "carvable_coverage_1mm": float(np.mean(d_tc[mt] <= 0.001)),
            "carvable_coverage_2mm": float(np.mean(d_tc[mt] <= 0.002)),
            "carvable_rms": float(np.sqrt(np.mean(a ** 2))),
            "carvable_p95": float(np.percentile(a, 95)),
            "carvable_undercut_share": float(np.mean(d_ct[mc] > 0.001)),
            "carvable_overcut_share": float(np.mean(d_ct[mc] < -0.001))})
    return figs


def remove_islands(stock: VoxelStock) -> float:
    """Remove (in place) the voxel components (6-connected) not connected to the base (the
    lowest occupied layer, standing on the turntable): pieces the loop cut free fall off.
    Returns their volume (m^3)."""
    from scipy import ndimage

    occ = stock.occ
    if not occ.any():
        return 0.0
    lab, n = ndimage.label(occ)
    z0 = int(np.argwhere(occ.any(axis=(0, 1)))[0, 0])
    base = np.unique(lab[:, :, z0])
    keep = np.isin(lab, base[base > 0])
    fall = occ & ~keep
    stock.occ[fall] = False
    return float(fall.sum()) * stock.h ** 3


def stock_field(stock: VoxelStock, vertices, faces) -> np.ndarray:
    """A sub-voxel occupancy field of the uncut stock (float32, the grid of ``stock``): near
    its surface the ramp clip(1/2 - sd / (3 h), 0, 1) of the signed distance sd to the stock
    mesh (negative inside), 1 / 0 farther inside / outside. Its half level is the stock's
    surface itself (exact for planes under marching cubes' linear interpolation), not the
    voxel staircase; see :func:`surface_mesh`. Also starts the stock's record of the cut
    (:meth:`VoxelStock.track_cut`), so that the carved surface is sub-voxel too."""
    from scipy import ndimage

    stock.track_cut()
    occ = stock.occ
    f = occ.astype(np.float32)
    st = np.ones((3, 3, 3), bool)
    band = ndimage.binary_dilation(occ, st, 2) & ~ndimage.binary_erosion(occ, st, 2)
    idx = np.argwhere(band)
    if len(idx):
        sd, _ = MeshDistance(vertices, faces, signed=True).query(stock.centres(idx))
        f[band] = np.clip(0.5 - sd / (3.0 * stock.h), 0.0, 1.0)
    return f


def surface_mesh(stock: VoxelStock, sigma: float = 0.8, base: np.ndarray | None = None):
    """A smooth triangle mesh of the voxel model: marching cubes (scikit-image) of the
    occupancy smoothed by a Gaussian of ``sigma`` voxels, at level 1/2 (the smoothed field's
    half level sits on the voxel boundary for flat walls, within about a voxel elsewhere).
    ``base``: the uncut stock's :func:`stock_field` on the same grid: where no voxel was
    removed near it, the surface is the stock's own (no voxel terraces on the untouched blank);
    removed voxels count 0, unless the stock recorded its cut (``stock.cut``): then every
    voxel the loop crossed takes the ramp clip(1/2 + c / (3 h), 0, 1) of its signed distance c
    to the loop (the smaller of it and the stock's), so the cut's half level is the swept
    surface, not the voxel staircase; pieces that fell off (removed, never cut) count 0.
    Outward oriented, closed where the model is."""
    from scipy import ndimage
    from skimage import measure

    if not stock.occ.any():
        return np.zeros((0, 3)), np.zeros((0, 3), int)
    occ = stock.occ.astype(np.float32)
    if base is not None:
        # kept voxels and voxels never inside keep the stock's ramp; removed ones are empty
        occ = np.where(stock.occ | (base < 0.5), base, 0.0).astype(np.float32)
    if stock.cut is not None:
        c = stock.cut
        g = np.clip(0.5 + c / (3.0 * stock.h), 0.0, 1.0).astype(np.float32)  # inf -> 1
        b = base if base is not None else np.where(stock.occ | np.isfinite(c), 1.0, 0.0)
        occ = np.where(stock.occ | (c < 0), np.minimum(b, g), occ).astype(np.float32)
    f = np.pad(occ, 2)
    if sigma > 0:
        f = ndimage.gaussian_filter(f, sigma)
    V, F, _, _ = measure.marching_cubes(f, 0.5, spacing=(stock.h,) * 3)
    V = V + stock.origin - 2 * stock.h
    # marching cubes orients normals towards increasing values (inside): flip to outward
    return V, F[:, ::-1].astype(np.int64)
