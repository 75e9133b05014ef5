"""Scallop height: the ridge two neighbouring passes of the loop leave between them, the
physical floor of the carved surface's deviation (no planner can carve below it with that
profile and that path spacing).

The loop's cutting profile (tool frame, :attr:`LoopTool.centerline`: x = height above the
deepest point, z = across the cut) swept along two parallel passes ``s`` apart leaves the lower
envelope min(x(z), x(z - s)); its highest point between the passes is the scallop height

    h(s) = max over z in [z_b, z_b + s] of min(x(z), x(z - s))   (z_b: the deepest point),

which for a circular profile of radius r is h = r - sqrt(r^2 - (s/2)^2) and for the
semi-elliptic profile of width w and depth d (``profile_curve("semicircular", w, d)``)
h = d (1 - sqrt(1 - (s/w)^2)). Passes farther apart than the profile's width leave an uncut
ridge (h = inf).

:func:`path_spacing` measures the spacing of a patch's toolpaths from its poses (each sample's
distance to the nearest other toolpath, as a polyline), so the report states the scallop of the
paths actually planned, beside the nominal ``w (1 - overlap)``.
"""

from __future__ import annotations

import numpy as np

from fabflow.nodes.errors import KernelError

__all__ = ["profile_height", "scallop_height", "scallop_rms", "scallop_circle", "path_spacing",
           "patch_scallop"]


def profile_height(profile: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(z, x): the cutting profile as a height function x(z) above its deepest point, z
    increasing (the lower envelope where the curve folds back)."""
    P = np.asarray(profile, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2:
        raise KernelError(f"scallop: a cutting profile is (k >= 2, 3) tool-frame points, got "
                          f"shape {P.shape}")
    z, x = P[:, 2], P[:, 0] - P[:, 0].min()
    dz = np.diff(z)
    if np.all(dz > 0) or np.all(dz < 0):  # one x per z (the loop's profiles): exact
        o = np.argsort(z)
        return z[o], x[o]
    zs = np.linspace(z.min(), z.max(), 4 * len(P) + 1)
    # lower envelope of the polyline's segments at each z
    za, zb, xa, xb = z[:-1], z[1:], x[:-1], x[1:]
    lo, hi = np.minimum(za, zb), np.maximum(za, zb)
    cover = (zs[:, None] >= lo[None] - 1e-15) & (zs[:, None] <= hi[None] + 1e-15)
    t = np.where(np.abs(zb - za) > 1e-15, (zs[:, None] - za) / np.where(
        np.abs(zb - za) > 1e-15, zb - za, 1.0), 0.0)
    xv = np.where(np.abs(zb - za) > 1e-15, xa + t * (xb - xa), np.minimum(xa, xb))
    xs = np.where(cover, xv, np.inf).min(axis=1)
    return zs, xs


def scallop_height(profile: np.ndarray, spacing: float, n: int = 2001) -> float:
    """Scallop height (m) between two parallel passes ``spacing`` apart of a cutting profile
    (k, 3) (tool frame: x up, z across); inf when the passes do not overlap."""
    s = float(spacing)
    if not np.isfinite(s) or s < 0:
        raise KernelError(f"scallop: the path spacing must be a finite length >= 0, got {s}")
    zs, xs = profile_height(profile)
    z0, z1 = zs[0], zs[-1]
    if s >= z1 - z0:
        return float("inf")
    if s == 0.0:
        return 0.0
    zb = zs[int(np.argmin(xs))]  # the deepest point: passes bottom out at zb and zb + s
    z = np.linspace(zb, zb + s, n)  # the ridge between them
    a = np.interp(z, zs, xs, left=np.inf, right=np.inf)
    b = np.interp(z - s, zs, xs, left=np.inf, right=np.inf)
    h = np.minimum(a, b).max()
    # the ridge is where the two passes cross: refine the crossings between grid points
    dd = a - b
    k = np.flatnonzero(np.isfinite(dd[:-1]) & np.isfinite(dd[1:]) & (dd[:-1] * dd[1:] < 0))
    if len(k):
        zc = z[k] + dd[k] / (dd[k] - dd[k + 1]) * (z[k + 1] - z[k])
        hc = np.minimum(np.interp(zc, zs, xs), np.interp(zc - s, zs, xs))
        h = max(h, hc.max())
    return float(h)


def scallop_rms(profile: np.ndarray, spacing: float, n: int = 4001) -> float:
    """RMS height (m) of the carved surface between two passes above its lowest points, i.e.
    the RMS deviation the scallops alone leave on a flat target touched by every pass's deepest
    point (for a circle, about h / sqrt(5) when s << r); inf when the passes do not overlap."""
    s = float(spacing)
    h = scallop_height(profile, s)
    if not np.isfinite(h) or s == 0.0:
        return h
    zs, xs = profile_height(profile)
    zb = zs[int(np.argmin(xs))]
    z = np.linspace(zb, zb + s, n)
    env = np.minimum(np.interp(z, zs, xs, left=np.inf, right=np.inf),
                     np.interp(z - s, zs, xs, left=np.inf, right=np.inf))
    return float(np.sqrt(np.trapezoid(env * env, z) / s))


def scallop_circle(radius: float, spacing: float) -> float:
    """Closed form for a circular profile: r - sqrt(r^2 - (s/2)^2) (inf for s > 2 r)."""
    r, s = float(radius), float(spacing)
    if s > 2 * r:
        return float("inf")
    return float(r - np.sqrt(r * r - 0.25 * s * s))


def _point_polyline(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Distance of points P (n, 3) to the polyline Q (m, 3)."""
    if len(Q) == 1:
        return np.linalg.norm(P - Q[0], axis=1)
    a, b = Q[:-1], Q[1:]
    ab = b - a
    t = np.clip(np.einsum("nsa,sa->ns", P[:, None] - a[None], ab) /
                np.maximum(np.einsum("sa,sa->s", ab, ab), 1e-30)[None], 0, 1)
    S = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(P[:, None] - S, axis=2).min(axis=1)


def path_spacing(positions: np.ndarray, path_id: np.ndarray) -> dict:
    """Spacing of neighbouring toolpaths (m): for every sample the distance to the nearest
    other toolpath (as a polyline); per path the median, and over the patch the median and the
    largest of those. {} for fewer than two paths."""
    X = np.asarray(positions, float)
    pid = np.asarray(path_id)
    ids = list(dict.fromkeys(pid.tolist()))
    if len(ids) < 2:
        return {}
    per = {}
    for p in ids:
        mine = X[pid == p]
        d = np.full(len(mine), np.inf)
        for q in ids:
            if q != p:
                d = np.minimum(d, _point_polyline(mine, X[pid == q]))
        per[int(p)] = float(np.median(d))
    v = np.array(list(per.values()))
    return {"per_path": per, "median": float(np.median(v)), "max": float(v.max())}


def patch_scallop(profile: np.ndarray, positions: np.ndarray, path_id: np.ndarray,
                  nominal_spacing: float | None = None) -> dict:
    """The scallop figures of one patch: measured path spacing (median and widest per path) and
    the scallop heights they imply with this profile; the nominal spacing's too when given."""
    sp = path_spacing(positions, path_id)
    out: dict = {}
    if sp:
        out.update({"path_spacing_median": sp["median"], "path_spacing_max": sp["max"],
                    "scallop_height": scallop_height(profile, sp["median"]),
                    "scallop_rms": scallop_rms(profile, sp["median"]),
                    "scallop_height_widest": scallop_height(profile, sp["max"])})
    if nominal_spacing is not None:
        out["path_spacing_nominal"] = float(nominal_spacing)
        out["scallop_height_nominal"] = scallop_height(profile, nominal_spacing)
    return out
