"""Procedural demo shapes in metres, as clean triangle meshes.

All shapes are built from structured point sets with near-equilateral triangles:

- surfaces of revolution (:func:`revolve`) sample their profile by arc length and give every
  ring as many points as its circumference needs, zipping rings of different counts together,
  so the table's 0.45 m top and 0.05 m stem both get well-shaped triangles;
- height-field patches use grids of (close to) square cells, cut along alternating diagonals;
- the Moebius ring sweeps a centrally symmetric stadium section, closing with a half-turn
  index shift, which makes it a closed, watertight solid torus.

Shapes (default size; ``scale`` multiplies every length):

========  ===================================================================================
stool     surface of revolution, 0.45 m tall, radius 0.2 at top and bottom, 0.12 at mid-height;
          open at both ends
table     0.75 m tall: foot radius 0.25, stem 0.05, top 0.45 (flaring); open
wall      1.5 m x 1.5 m panel curved in plan (0.15 m sag) with a 0.15 m bulge at its centre;
          stands on z = 0 (x across, z up, bulging towards -y); open
relief    closed slab 0.2 m x 0.15 m, 0.02 m base, top height field with two eye hollows and
          a sharp nose ridge, facing +z
bust      closed head on a neck, 0.25 m tall, face towards -y (nose bump, eye sockets)
mobius    closed thick Moebius ring sized for the UR5 turntable cell: centre radius 0.12 m,
          section 0.056 m x 0.024 m, lowest point on z = 0
torso     closed torso 0.24 m tall on a flat base, chest towards -y (:func:`loft`)
face      closed face mask on a 0.14 x 0.19 m slab, looking up (+z), forehead towards +y
eye       closed eye relief on a 0.12 x 0.08 m slab: eyeball between upper and lower lid
sphere    closed, radius 0.5, centre at the origin
cylinder  open, radius 0.5, z from 0 to 1
grid      unit square [0, 1]^2 in z = 0
========  ===================================================================================
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.interpolate import PchipInterpolator

from fabflow.nodes.types import Mesh

__all__ = ["make_primitive", "SHAPES", "revolve", "grid_faces", "stool", "table", "wall",
           "relief", "bust", "mobius", "sphere", "cylinder", "grid", "torso", "face", "eye",
           "loft"]


# ---------------------------------------------------------------------------------------------
# building blocks
def _resample_profile(r: np.ndarray, z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n + 1 points evenly spaced by arc length along the polyline (r, z)."""
    seg = np.hypot(np.diff(r), np.diff(z))
    s = np.r_[0.0, np.cumsum(seg)]
    t = np.linspace(0.0, s[-1], n + 1)
    return np.interp(t, s, r), np.interp(t, s, z)


def _merge_by_angle(a0: int, na: int, ta: np.ndarray, b0: int, nb: int, tb: np.ndarray,
                    jb0: int) -> np.ndarray:
    """Triangles between two rings merged like sorted lists by angle: ``ta`` (na + 1) and
    ``tb`` (nb + 1) are the rings' increasing angles, each closed by its first + 2 pi; ring B's
    angles start at its point ``jb0``. Each step advances the ring whose next angle comes first."""
    tris = []
    i = j = 0
    while i < na or j < nb:
        adv_a = j >= nb or (i < na and ta[i + 1] <= tb[j + 1])
        ai, bj = a0 + i % na, b0 + (j + jb0) % nb
        if adv_a:
            tris.append((ai, a0 + (i + 1) % na, bj))
            i += 1
        else:
            tris.append((ai, b0 + (j + 1 + jb0) % nb, bj))
            j += 1
    return np.asarray(tris, dtype=np.int64)


def _zip_rings(a0: int, na: int, offa: float, b0: int, nb: int, offb: float) -> np.ndarray:
    """Triangles between ring A (na points from id a0) and ring B above it, ccw in angle.

    Ring k's point i sits at angle off_k + 2 pi i / n_k. Rings of one point (poles) give fans.
    """
    ta = offa + 2 * np.pi * np.arange(na + 1) / na
    tb = offb + 2 * np.pi * np.arange(nb + 1) / nb
    # start both rings at the points nearest angle offa
    shift = offa - offb
    jb0 = int(np.round(shift / (2 * np.pi / nb))) if nb > 1 else 0
    tb = tb + 2 * np.pi * jb0 / nb
    t = _merge_by_angle(a0, na, ta, b0, nb, tb, jb0)
    ok = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
    return t[ok]


def revolve(r: np.ndarray, z: np.ndarray, *, rings: int, twist: bool = True) -> Mesh:
    """Surface of revolution about z of the profile (r, z) (polyline, bottom to top).

    ``rings`` + 1 rings evenly spaced by arc length; ring counts follow the circumference so
    that edges are about the ring spacing long. Where the profile reaches r = 0 the ring is a
    single pole vertex (closing the surface). Normals point away from the axis for profiles
    going upwards on the outside.
    """
    rr, zz = _resample_profile(np.asarray(r, float), np.asarray(z, float), rings)
    h = float(np.sum(np.hypot(np.diff(rr), np.diff(zz)))) / rings
    eps = 1e-9 * max(1.0, float(np.max(np.abs(rr))))
    counts = np.where(rr <= eps, 1, np.maximum(6, np.round(2 * np.pi * rr / h))).astype(int)
    verts, starts, offs = [], [], []
    n = 0
    for k, (rk, zk, ck) in enumerate(zip(rr, zz, counts, strict=True)):
        off = (0.5 * (k % 2) * 2 * np.pi / ck) if twist and ck > 1 else 0.0
        ang = off + 2 * np.pi * np.arange(ck) / ck
        rk = 0.0 if ck == 1 else rk
        verts.append(np.column_stack([rk * np.cos(ang), rk * np.sin(ang), np.full(ck, zk)]))
        starts.append(n)
        offs.append(off)
        n += ck
    faces = [_zip_rings(starts[k], counts[k], offs[k], starts[k + 1], counts[k + 1], offs[k + 1])
             for k in range(rings)]
    return Mesh(np.vstack(verts), np.vstack(faces))


def grid_faces(nu: int, nv: int, *, periodic_u: bool = False) -> np.ndarray:
    """Triangles of an (nu + 1) x (nv + 1) vertex grid (id = i * (nv + 1) + j), ccw in (u, v).

    Cells are split along alternating diagonals (a criss-cross pattern without a preferred
    direction). With ``periodic_u`` the row i = nu is row 0 (ids for i < nu only).
    """
    rows = nu if periodic_u else nu + 1
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    i, j = i.ravel(), j.ravel()
    w = nv + 1

    def vid(a, b):
        return (a % rows) * w + b

    v00, v10, v11, v01 = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
    flip = (i + j) % 2 == 1
    t1 = np.where(flip[:, None], np.column_stack([v00, v10, v01]),
                  np.column_stack([v00, v10, v11]))
    t2 = np.where(flip[:, None], np.column_stack([v10, v11, v01]),
                  np.column_stack([v00, v11, v01]))
    return np.vstack([t1, t2]).astype(np.int64)


def _orient_outward(m: Mesh) -> Mesh:
    """Flip a closed mesh whose signed volume is negative."""
    t = m.vertices[m.faces]
    vol = np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0
    if vol < 0:
        return Mesh(m.vertices, m.faces[:, ::-1].copy(), name=m.name)
    return m


def _named(m: Mesh, name: str) -> Mesh:
    return Mesh(m.vertices, m.faces, name=name)


# ---------------------------------------------------------------------------------------------
# shapes
def stool(resolution: int = 48, scale: float = 1.0) -> Mesh:
    """0.45 m surface of revolution, radius 0.2 at both ends, 0.12 at mid-height; open."""
    H = 0.45
    z = np.linspace(0, H, 400)
    r = 0.12 + 0.08 * (2 * z / H - 1) ** 2
    m = revolve(r * scale, z * scale, rings=resolution)
    return _named(m, "stool")


def table(resolution: int = 72, scale: float = 1.0) -> Mesh:
    """0.75 m table: foot radius 0.25, stem radius 0.05, flaring top of radius 0.45; open."""
    z = np.linspace(0, 0.75, 2000)
    foot = 0.20 * np.exp(-((z / 0.09) ** 2))
    top = 0.40 * np.exp(-(((0.75 - z) / 0.07) ** 2))
    r = 0.05 + foot + top
    # foot: 0.25 at z=0; stem ~0.05 from 0.2 to 0.55 m; top: 0.45 at z = 0.75
    m = revolve(r * scale, z * scale, rings=resolution)
    return _named(m, "table")


def wall(resolution: int = 60, scale: float = 1.0) -> Mesh:
    """1.5 m x 1.5 m curved panel with a central bulge, bottom edge on z = 0; open."""
    W = H = 1.5
    n = int(resolution)
    x, zz = np.meshgrid(np.linspace(-W / 2, W / 2, n + 1), np.linspace(0, H, n + 1),
                        indexing="ij")
    y = 0.15 * (x / (W / 2)) ** 2 - 0.15 * np.exp(-(x ** 2 + (zz - H / 2) ** 2) / 0.3 ** 2)
    V = np.column_stack([x.ravel(), y.ravel(), zz.ravel()]) * scale
    F = grid_faces(n, n)
    # (u, v) = (x, z) is ccw seen from -y: normals point towards -y (the bulge side)
    return Mesh(V, F, name="wall")


def _relief_height(x: np.ndarray, y: np.ndarray, W: float, D: float) -> np.ndarray:
    """Height above the 0.02 m base: a face-like bas-relief that fades to 0 at the border."""
    u, v = x / (W / 2), y / (D / 2)  # in [-1, 1]
    env = np.clip(1 - u ** 2, 0, None) * np.clip(1 - v ** 2, 0, None)
    dome = 0.018 * env
    eyes = sum(0.009 * np.exp(-(((u - sx * 0.38) / 0.16) ** 2 + ((v - 0.28) / 0.13) ** 2))
               for sx in (-1, 1))
    # nose: a tent-shaped ridge (sharp crest along u = 0), from brow to tip
    ridge = 0.012 * np.clip(1 - np.abs(u) / 0.14, 0, None) * \
        np.clip(1 - ((v + 0.05) / 0.45) ** 2, 0, None)
    return (dome - eyes + ridge) * np.clip(env * 6, 0, 1)


def _relax_height_grid(X: np.ndarray, Y: np.ndarray, zfun: Callable, iters: int
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Move the interior nodes of a height-field grid so that its 3D edges even out (steep
    slopes get more nodes): ``iters`` rounds of the umbrella average of the four grid
    neighbours in 3D, back onto the surface along z (z = zfun(x, y)); the border stays."""
    X, Y = X.copy(), Y.copy()
    for _ in range(int(iters)):
        Z = zfun(X, Y)
        P = np.stack([X, Y, Z], axis=-1)
        avg = 0.25 * (P[:-2, 1:-1] + P[2:, 1:-1] + P[1:-1, :-2] + P[1:-1, 2:])
        # half a step: keeps the grid from folding
        X[1:-1, 1:-1] += 0.5 * (avg[..., 0] - X[1:-1, 1:-1])
        Y[1:-1, 1:-1] += 0.5 * (avg[..., 1] - Y[1:-1, 1:-1])
    return X, Y


def _height_slab(W: float, D: float, T: float, height: Callable, resolution: int,
                 name: str, relax: int = 0) -> Mesh:
    """Closed slab W x D: flat bottom at z = 0, walls up to a top height field
    z = T + height(x, y) over a grid of square cells (x across, y along); ``relax`` rounds of
    :func:`_relax_height_grid` even out the triangles on steep slopes."""
    nx = int(resolution) + int(resolution) % 2  # even: a grid line on x = 0
    h = W / nx
    ny = max(2, int(round(D / h)))
    xs, ys = np.linspace(-W / 2, W / 2, nx + 1), np.linspace(-D / 2, D / 2, ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    X, Y = _relax_height_grid(X, Y, lambda x, y: T + height(x, y), relax)
    Ztop = T + height(X, Y)
    nz = max(2, int(np.ceil(float(Ztop.min()) / h)))
    top = np.column_stack([X.ravel(), Y.ravel(), Ztop.ravel()])
    bottom = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    X0, Y0 = np.meshgrid(xs, ys, indexing="ij")
    bottom = np.column_stack([X0.ravel(), Y0.ravel(), np.zeros(X.size)])
    Ft = grid_faces(nx, ny)
    nt = len(top)
    Fb = grid_faces(nx, ny)[:, ::-1] + nt
    # boundary loop of the grid, ccw seen from +z: ids into the (nx+1) x (ny+1) grid
    w = ny + 1
    loop = np.r_[np.arange(0, nx) * w,                    # j = 0, i = 0..nx-1
                 nx * w + np.arange(0, ny),                # i = nx, j = 0..ny-1
                 (np.arange(nx, 0, -1)) * w + ny,          # j = ny, i = nx..1
                 np.arange(ny, 0, -1)]                     # i = 0, j = ny..1
    L = len(loop)
    # wall rings from bottom (k = 0) to top (k = nz); inner rings are new vertices
    ring_ids = [loop + nt]
    extra = []
    base = 2 * nt
    for k in range(1, nz):
        t = k / nz
        pts = bottom[loop] * (1 - t) + top[loop] * t
        extra.append(pts)
        ring_ids.append(base + np.arange(L))
        base += L
    ring_ids.append(loop)
    walls = []
    for k in range(nz):
        a, b = ring_ids[k], ring_ids[k + 1]
        a1, b1 = np.roll(a, -1), np.roll(b, -1)
        # loop runs ccw seen from above: (a, a1, b1), (a, b1, b) face outwards
        walls += [np.column_stack([a, a1, b1]), np.column_stack([a, b1, b])]
    V = np.vstack([top, bottom, *extra])
    F = np.vstack([Ft, Fb, *walls])
    return _orient_outward(Mesh(V, F, name=name))


def relief(resolution: int = 60, scale: float = 1.0) -> Mesh:
    """Closed slab 0.2 x 0.15 m: flat bottom at z = 0, 0.02 m base, bas-relief top."""
    W, D, T = 0.2, 0.15, 0.02
    m = _height_slab(W, D, T, lambda x, y: _relief_height(x, y, W, D), resolution, "relief")
    return Mesh(m.vertices * scale, m.faces, name="relief")


def _bump(u: np.ndarray, v: np.ndarray, u0: float, v0: float, su: float, sv: float
          ) -> np.ndarray:
    return np.exp(-(((u - u0) / su) ** 2 + ((v - v0) / sv) ** 2))


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _face_height(x: np.ndarray, y: np.ndarray, W: float, D: float) -> np.ndarray:
    """Height above the face mask's base: an oval face looking up (+z), forehead towards +y,
    chin towards -y: brow, two eye sockets, a nose ridge with its tip, cheeks, lips, chin."""
    u, v = x / (W / 2), y / (D / 2)
    e = 1 - (u / 0.97) ** 2 - (v / 0.97) ** 2          # oval outline (e = 0)
    env = _smoothstep(e / 0.9)                         # rises over the outer rim
    dome = 0.022 * env * (1 - 0.2 * v ** 2)
    brow = 0.003 * _bump(u, v, 0.0, 0.32, 0.7, 0.13)
    sockets = sum(0.0055 * _bump(u, v, sx * 0.34, 0.17, 0.24, 0.16) for sx in (-1, 1))
    # nose: a rounded ridge from the brow (v = 0.2) to the tip (v = -0.22), highest at the tip
    along = np.clip((0.22 - v) / 0.44, 0, 1)
    nose = 0.013 * along ** 1.3 * np.exp(-((u / (0.14 + 0.08 * along)) ** 2)) * \
        _smoothstep((v + 0.40) / 0.18)
    cheeks = sum(0.004 * _bump(u, v, sx * 0.42, -0.14, 0.25, 0.22) for sx in (-1, 1))
    lips = 0.003 * (_bump(u, v, 0.0, -0.45, 0.28, 0.07) + _bump(u, v, 0.0, -0.58, 0.24, 0.07))
    mouth = 0.0015 * _bump(u, v, 0.0, -0.515, 0.26, 0.035)
    chin = 0.004 * _bump(u, v, 0.0, -0.74, 0.28, 0.12)
    return dome + (brow - sockets + nose + cheeks + lips - mouth + chin) * env


def face(resolution: int = 48, scale: float = 1.0) -> Mesh:
    """Closed face mask on a slab 0.14 x 0.19 m: flat bottom at z = 0, 0.015 m base, the face
    looking up (+z), forehead towards +y; nose tip about 0.057 m high."""
    W, D, T = 0.14, 0.19, 0.015
    m = _height_slab(W, D, T, lambda x, y: _face_height(x, y, W, D), resolution, "face",
                     relax=30)
    return Mesh(m.vertices * scale, m.faces, name="face")


def _eye_height(x: np.ndarray, y: np.ndarray, W: float, D: float) -> np.ndarray:
    """Height above the eye slab's base: an almond eye opening (corners at u = +-0.66) with
    the eyeball's cap rising in it, the upper lid (+y) and lower lid (-y) as rounded rims
    around it, the brow's crease above the upper lid; fades to 0 at the border."""
    u, v = x / (W / 2), y / (D / 2)
    env = _smoothstep((1 - u ** 2) * (1 - v ** 2) / 0.6)
    # almond: signed distance-like d < 0 inside the opening (half-height 0.42 at u = 0)
    half = 0.42 * np.clip(1 - (u / 0.66) ** 2, 0, None) ** 0.75
    d = np.abs(v - 0.05 * (1 - (u / 0.66) ** 2)) - half
    ball = 0.011 * np.clip(1 - (u / 0.62) ** 2 - ((v - 0.03) / 0.62) ** 2, 0, None) ** 0.5
    rim = 0.007 * np.exp(-((d / 0.3) ** 2))
    inside = _smoothstep(0.5 - d / 0.3)
    lids = rim * (1 - inside) + np.maximum(ball, rim) * inside
    crease = 0.003 * _bump(u, v, 0.0, 0.70, 0.7, 0.12)
    return (0.004 + lids - crease) * env


def eye(resolution: int = 56, scale: float = 1.0) -> Mesh:
    """Closed eye relief on a slab 0.12 x 0.08 m: flat bottom at z = 0, 0.015 m base, an
    almond opening with the eyeball's cap between a rounded upper lid (+y) and lower lid (-y)."""
    W, D, T = 0.12, 0.08, 0.015
    m = _height_slab(W, D, T, lambda x, y: _eye_height(x, y, W, D), resolution, "eye",
                     relax=30)
    return Mesh(m.vertices * scale, m.faces, name="eye")


def loft(r: np.ndarray, z: np.ndarray, section: Callable, *, rings: int) -> Mesh:
    """Closed or open lofted surface about z: the profile (r, z) (bottom to top) resampled by
    arc length into ``rings`` + 1 rings; ring k is the closed curve
    ``section(phi, z_k) * r_k * (cos phi, sin phi)`` (a star-shaped scale per angle), sampled
    by its own arc length with as many points as its perimeter needs, zipped to its
    neighbours by arc-length fraction. r = 0 gives a pole vertex."""
    r, z = np.asarray(r, float), np.asarray(z, float)
    # rings evenly spaced by the RMS over angles of the meridians' arc length (not the mean
    # radius's): where the section is a wide oval its long sides get rings as dense as needed
    rd, zd = _resample_profile(r, z, 4000)
    ph = np.linspace(0.0, 2 * np.pi, 90, endpoint=False)
    rad = rd[:, None] * np.stack([np.asarray(section(ph, zk), float) for zk in zd])
    P = np.stack([rad * np.cos(ph), rad * np.sin(ph), np.broadcast_to(zd[:, None], rad.shape)],
                 axis=-1)
    ds = np.sqrt(np.mean(np.sum(np.diff(P, axis=0) ** 2, axis=-1), axis=1))
    s_prof = np.r_[0.0, np.cumsum(ds)]
    t = np.linspace(0.0, s_prof[-1], rings + 1)
    rr, zz = np.interp(t, s_prof, rd), np.interp(t, s_prof, zd)
    h = float(s_prof[-1]) / rings
    eps = 1e-9 * max(1.0, float(np.max(np.abs(rr))))
    phi = np.linspace(0.0, 2 * np.pi, 1441)
    verts, starts, counts, offs = [], [], [], []
    n = 0
    for k, (rk, zk) in enumerate(zip(rr, zz, strict=True)):
        if rk <= eps:
            pts, ck, off = np.array([[0.0, 0.0, zk]]), 1, 0.0
        else:
            rad = rk * np.asarray(section(phi, zk), float)
            cx, cy = rad * np.cos(phi), rad * np.sin(phi)
            s = np.r_[0.0, np.cumsum(np.hypot(np.diff(cx), np.diff(cy)))]
            ck = int(max(6, round(s[-1] / h)))
            off = 0.5 * (k % 2) / ck
            t = (off + np.arange(ck) / ck) * s[-1]
            pts = np.column_stack([np.interp(t, s, cx), np.interp(t, s, cy), np.full(ck, zk)])
        verts.append(pts)
        starts.append(n)
        counts.append(ck)
        offs.append(2 * np.pi * off)
        n += ck
    faces = [_zip_by_angle(starts[k], verts[k], starts[k + 1], verts[k + 1])
             for k in range(rings)]
    return Mesh(np.vstack(verts), np.vstack(faces))


def _zip_by_angle(a0: int, A: np.ndarray, b0: int, B: np.ndarray) -> np.ndarray:
    """Triangles between ring A (points from id a0, ccw about z) and ring B above it, merged
    by the points' polar angles (one-point rings are poles: fans)."""
    if len(A) == 1 or len(B) == 1:
        pole, ring, r0 = (a0, B, b0) if len(A) == 1 else (b0, A, a0)
        n = len(ring)
        i = np.arange(n)
        if len(A) == 1:   # pole below: (pole, ring[i+1], ring[i])
            return np.column_stack([np.full(n, pole), r0 + (i + 1) % n, r0 + i])
        return np.column_stack([r0 + i, r0 + (i + 1) % n, np.full(n, pole)])
    ta = np.unwrap(np.arctan2(A[:, 1], A[:, 0]))
    tb = np.unwrap(np.arctan2(B[:, 1], B[:, 0]))
    tb = tb + 2 * np.pi * np.round((ta[0] - tb[0]) / (2 * np.pi))
    jb0 = int(np.argmin(np.abs(((tb - ta[0] + np.pi) % (2 * np.pi)) - np.pi)))
    na, nb = len(A), len(B)
    tb = np.roll(tb, -jb0)
    tb = np.unwrap(tb)
    tb += 2 * np.pi * np.round((ta[0] - tb[0]) / (2 * np.pi))
    return _merge_by_angle(a0, na, np.r_[ta, ta[0] + 2 * np.pi], b0, nb,
                           np.r_[tb, tb[0] + 2 * np.pi], jb0)


def torso(resolution: int = 60, scale: float = 1.0) -> Mesh:
    """Closed torso 0.24 m tall standing on a flat base at z = 0, chest towards -y: hips,
    waist, chest and shoulders (0.21 m across the shoulders, 0.13 m deep), a neck stub with a
    flat top; pectorals, navel, spine groove and shoulder blades as relief on it."""
    # profile of the mean radius: flat base, hips, waist, chest, shoulders rolling to the neck
    zk = np.array([0.0, 0.0, 0.03, 0.075, 0.13, 0.17, 0.195, 0.21, 0.222, 0.24, 0.24])
    rk = np.array([0.0, 0.064, 0.068, 0.06, 0.072, 0.074, 0.062, 0.04, 0.027, 0.027, 0.0])
    # a smooth profile through the key points (monotone piecewise cubic in z, flat ends)
    body = PchipInterpolator(zk[1:-1], rk[1:-1])(np.linspace(0.0, 0.24, 2000))
    z = np.r_[np.zeros(60), np.linspace(0.0, 0.24, 2000)[1:], np.full(40, 0.24)]
    r = np.r_[np.linspace(0.0, rk[1], 60), body[1:], np.linspace(rk[-2], 0.0, 40)]

    def section(ph, zz):
        # width / depth of the body's oval: round at the hips and neck, wide at the shoulders
        a = 1.0 + 0.32 * np.exp(-(((zz - 0.17) / 0.05) ** 2)) + 0.12 * (zz < 0.2) * \
            np.clip(zz / 0.1, 0, 1)
        b = 1.0 / a ** 0.9
        rad = 1.0 / np.sqrt((np.cos(ph) / a) ** 2 + (np.sin(ph) / b) ** 2)
        neck = _smoothstep((zz - 0.185) / 0.04)
        return (1 - neck) * rad + neck

    m = loft(r, z, section, rings=resolution)
    V = m.vertices.copy()
    # relief as radial displacements (horizontal, away from the axis)
    rad = np.hypot(V[:, 0], V[:, 1])
    dirn = np.zeros_like(V)
    ok = rad > 1e-9
    dirn[ok, :2] = V[ok, :2] / rad[ok, None]
    body_z = _smoothstep((V[:, 2] - 0.003) / 0.01) * _smoothstep((0.205 - V[:, 2]) / 0.03)
    x, y, zz = V[:, 0], V[:, 1], V[:, 2]
    front, back = y < 0, y > 0

    def b3(x0, z0, sx, sz):
        return np.exp(-(((x - x0) / sx) ** 2 + ((zz - z0) / sz) ** 2))

    disp = 0.006 * front * (b3(0.04, 0.15, 0.03, 0.022) + b3(-0.04, 0.15, 0.03, 0.022))
    disp -= 0.004 * front * b3(0.0, 0.075, 0.008, 0.008)                   # navel
    disp -= 0.003 * back * b3(0.0, 0.11, 0.01, 0.07)                      # spine groove
    disp += 0.004 * back * (b3(0.045, 0.16, 0.025, 0.025) + b3(-0.045, 0.16, 0.025, 0.025))
    V = V + dirn * (disp * body_z)[:, None]
    return _orient_outward(Mesh(V * scale, m.faces, name="torso"))


def bust(resolution: int = 64, scale: float = 1.0) -> Mesh:
    """Closed head on a neck, 0.25 m tall, looking towards -y."""
    # profile (bottom pole -> neck -> head -> top pole)
    t = np.linspace(0, 1, 3000)
    zc, a, c = 0.165, 0.072, 0.085  # head centre height, radial and vertical semi-axes
    # head: ellipse from the chin (angle -70 deg) to the top pole (90 deg)
    phi = np.radians(-60 + 150 * t)
    r_head, z_head = a * np.cos(phi), zc + c * np.sin(phi)
    r_head[-1] = 0.0
    rn = 0.034  # neck radius
    z_join = z_head[0]
    zs = np.linspace(0.0, z_join, 200)
    r_neck = rn + (r_head[0] - rn) * np.clip((zs - (z_join - 0.02)) / 0.02, 0, 1) ** 2
    r_base = np.linspace(0.0, rn, 40)
    r = np.r_[r_base, r_neck[1:], r_head[1:]]
    z = np.r_[np.zeros(40), zs[1:], z_head[1:]]
    m = revolve(r, z, rings=resolution)
    V = m.vertices.copy()
    # features on the face (towards -y), as displacements away from the head centre
    centre = np.array([0.0, 0.0, zc])
    d = V - centre
    dist = np.linalg.norm(d, axis=1)
    u = d / np.maximum(dist, 1e-12)[:, None]
    head = V[:, 2] > z_join

    def bump(direction, width):
        dd = np.asarray(direction, float)
        dd /= np.linalg.norm(dd)
        ang = np.arccos(np.clip(u @ dd, -1, 1))
        return np.exp(-((ang / width) ** 2)) * head

    disp = 0.022 * bump([0, -1, -0.12], 0.20)                          # nose
    disp -= 0.010 * (bump([0.42, -1, 0.28], 0.17) + bump([-0.42, -1, 0.28], 0.17))  # eyes
    disp += 0.006 * bump([0, -1, -0.75], 0.25)                         # chin
    disp += 0.008 * (bump([1, 0.1, 0], 0.16) + bump([-1, 0.1, 0], 0.16))  # ears
    V = V + u * disp[:, None]
    return _orient_outward(Mesh(V * scale, m.faces, name="bust"))


def mobius(resolution: int = 160, scale: float = 1.0) -> Mesh:
    """Closed thick Moebius ring sized for the UR5's turntable cell: a 0.056 x 0.024 m stadium
    section swept along a circle of radius 0.12 m while turning half a turn (outer radius
    0.148 m: on the 0.2 m drum, within 0.6 m of the robot's base); the seam joins section point
    k to point k + m/2. Its lowest point (where the section stands upright) sits on z = 0."""
    R, w, th = 0.12, 0.056, 0.024
    nu = int(resolution)
    perim = 2 * (w - th) + np.pi * th
    h = 2 * np.pi * R / nu
    m = max(8, 2 * int(round(perim / h / 2)))  # even
    # stadium by arc length, centrally symmetric (point k + m/2 = -point k)
    s = (np.arange(m) / m) * perim
    L, rad = w - th, th / 2
    pts = np.zeros((m, 2))
    for k, sk in enumerate(s):
        q = sk % (perim / 2)
        sign = 1 if sk < perim / 2 else -1
        if q < L:  # straight edge at height +rad, from x = L/2 to -L/2
            p = np.array([L / 2 - q, rad])
        else:
            ang = np.pi / 2 + (q - L) / rad  # semicircle around (-L/2, 0)
            p = np.array([-L / 2 + rad * np.cos(ang), rad * np.sin(ang)])
        pts[k] = sign * p
    theta = 2 * np.pi * np.arange(nu) / nu
    V = []
    for t in theta:
        a = t / 2  # half a turn over the loop
        x2 = pts[:, 0] * np.cos(a) - pts[:, 1] * np.sin(a)   # radial offset
        z2 = pts[:, 0] * np.sin(a) + pts[:, 1] * np.cos(a)   # vertical offset
        rr = R + x2
        V.append(np.column_stack([rr * np.cos(t), rr * np.sin(t), z2]))
    V = np.vstack(V)
    i, k = np.meshgrid(np.arange(nu), np.arange(m), indexing="ij")
    i, k = i.ravel(), k.ravel()

    def vid(ii, kk):
        # ring nu is ring 0 with the section shifted by half
        wrap = ii >= nu
        kk = np.where(wrap, kk + m // 2, kk) % m
        return (ii % nu) * m + kk

    a, b = vid(i, k), vid(i, k + 1)
    c, d = vid(i + 1, k), vid(i + 1, k + 1)
    F = np.vstack([np.column_stack([a, c, d]), np.column_stack([a, d, b])])
    V[:, 2] -= V[:, 2].min()
    return _orient_outward(Mesh(V * scale, F, name="mobius"))


def sphere(resolution: int = 40, scale: float = 1.0) -> Mesh:
    """Closed sphere of radius 0.5 about the origin (``resolution`` rings pole to pole)."""
    phi = np.linspace(-np.pi / 2, np.pi / 2, 2000)
    r, z = 0.5 * np.cos(phi), 0.5 * np.sin(phi)
    r[0] = r[-1] = 0.0
    m = revolve(r * scale, z * scale, rings=resolution)
    return _orient_outward(_named(m, "sphere"))


def cylinder(resolution: int = 40, scale: float = 1.0) -> Mesh:
    """Open cylinder, radius 0.5, z from 0 to 1 (``resolution`` rings along z)."""
    return _named(revolve(np.array([0.5, 0.5]) * scale, np.array([0.0, 1.0]) * scale,
                          rings=resolution), "cylinder")


def grid(resolution: int = 40, scale: float = 1.0) -> Mesh:
    """Flat unit square [0, 1]^2 in z = 0, ``resolution`` cells a side, normals +z."""
    n = int(resolution)
    x, y = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="ij")
    V = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)]) * scale
    return Mesh(V, grid_faces(n, n), name="grid")


SHAPES: dict[str, Callable[..., Mesh]] = {
    "stool": stool, "table": table, "wall": wall, "relief": relief, "bust": bust,
    "mobius": mobius, "sphere": sphere, "cylinder": cylinder, "grid": grid,
    "torso": torso, "face": face, "eye": eye,
}


def make_primitive(shape: str, *, resolution: int | None = None, scale: float = 1.0) -> Mesh:
    """The named shape (:data:`SHAPES`) at its default or the given resolution."""
    fn = SHAPES.get(shape)
    if fn is None:
        raise ValueError(f"unknown shape {shape!r}; choose one of {', '.join(SHAPES)}")
    if resolution is not None and resolution < 4:
        raise ValueError(f"resolution must be at least 4, got {resolution}")
    if not (scale > 0):
        raise ValueError(f"scale must be positive, got {scale}")
    return fn(resolution, scale) if resolution is not None else fn(scale=scale)
