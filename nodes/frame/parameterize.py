"""FrameForm step 3 (``frame.parameterize``): two local Poisson parameterizations per unit.

Per unit (a disk-like Patch from ``frame.decompose``):

1. Boundary split into four segments at four corners: given corner points (snapped to the
   boundary), else the unit's corner candidates from ``frame.decompose`` (cut ends and sharp
   corners of the original boundary), else automatically the four sharpest turns of the loop.
2. The opposite pair of segments that runs most nearly along the continuous-bar direction d is
   the pair of the first parameterization ``u`` (continuous bars are its isolines, so they run
   from one of the other segments to the opposite one); the lower of the two gets 0, the other 1.
   The remaining pair gets 0/1 in the second parameterization ``v``.
3. Two Poisson solves ``Δs = ∇·g`` (``field.laplace.PoissonSolver``: factor once per fixed set):
   ``u`` with ``g = ν_c d⊥`` (the continuous-bar stripe field rotated 90°: ``∇u`` across the
   bars) and ``v`` with ``g = ν_s d`` (the rotation and the segments alternated). The line field
   has no sign: per face, d is oriented along the gradient of the harmonic function with the
   same boundary values, and g is scaled to match it on average, so the 0/1 Dirichlet values
   and the stripe density agree.
4. Zipper: on the segments of the *other* pair that are cuts (shared with a neighbouring unit)
   the field gets Dirichlet values too: the density-weighted arc-length fraction along the
   segment, from its end at the 0 segment to its end at the 1 segment. The values depend only
   on the cut (shared vertices, shared densities), so both units see the same values and their
   bars meet at the same points of the cut. Where the segment is the surface's own boundary the
   natural (Neumann) condition stays.
5. Level counts: ``n_u`` gaps between continuous bars (levels ``k/n_u``) so that the spacing
   ``1/(n_u |∇u|)`` matches the target ``1/ν_c`` (median over the unit) without dropping below
   the process minimum (straight_min) in 98 % of the unit; ``n_v`` likewise for straight bars
   (minimum ``2 · cont_min``). A unit with zipped segments takes the count frame.decompose
   computed for its cuts instead (the median over the cuts of one family of ``∫ν ds`` along
   the cut), so that neighbours place the same bars across a shared cut (still capped by the
   minimum spacing). A unit too narrow for two continuous bars is an error.
"""

from __future__ import annotations

import numpy as np

from fabflow.nodes.field.laplace import PoissonSolver
from fabflow.nodes.geometry import operators as op
from fabflow.nodes.types import Patch

from .types import UnitParameterization, segment_vertices

__all__ = ["ParameterizeError", "UnitParameterization", "parameterize", "choose_corners",
           "face_directions"]


class ParameterizeError(ValueError):
    """A unit that cannot be parameterized; the message says what to change."""


def _turning(V, loop):
    P = V[loop]
    a = P - np.roll(P, 1, axis=0)
    b = np.roll(P, -1, axis=0) - P
    c = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(a, axis=1)
                                                  * np.linalg.norm(b, axis=1), 1e-300)
    return np.arccos(np.clip(c, -1, 1))


def _smoothed_turning(V, loop, w: int = 3):
    """Turning angle between the directions w vertices back and w ahead (robust on jagged
    cuts)."""
    P = V[loop]
    a = P - np.roll(P, w, axis=0)
    b = np.roll(P, -w, axis=0) - P
    c = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(a, axis=1)
                                                  * np.linalg.norm(b, axis=1), 1e-300)
    return np.arccos(np.clip(c, -1, 1))


def choose_corners(V, loop, candidates=None, given=None) -> np.ndarray:
    """Four corner positions (indices into ``loop``, sorted)."""
    n = len(loop)
    if n < 8:
        raise ParameterizeError(f"the unit's boundary has only {n} vertices: the unit is too "
                                "small to split its boundary into four segments")
    P = V[loop]
    per = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    s = np.r_[0, np.cumsum(per)][:-1]
    L = per.sum()
    turn = _smoothed_turning(V, loop)

    def far_enough(i, chosen, frac=0.08):
        for j in chosen:
            d = abs(s[i] - s[j])
            if min(d, L - d) < frac * L:
                return False
        return True

    if given is not None and len(given):
        G = np.asarray(given, float).reshape(-1, 3)
        if len(G) != 4:
            raise ParameterizeError(f"corners: give exactly four points, got {len(G)}")
        idx = [int(np.argmin(np.linalg.norm(P - g, axis=1))) for g in G]
        if len(set(idx)) < 4:
            raise ParameterizeError("corners: two given corners snap to the same boundary "
                                    "vertex; give four distinct points on the unit's boundary")
        return np.sort(np.asarray(idx))
    chosen: list[int] = []
    if candidates is not None:
        cand = np.flatnonzero(np.asarray(candidates, bool)[loop])
        for i in cand[np.argsort(-turn[cand])]:
            if len(chosen) < 4 and far_enough(i, chosen):
                chosen.append(int(i))
    for i in np.argsort(-turn):
        if len(chosen) >= 4:
            break
        if far_enough(i, chosen):
            chosen.append(int(i))
    if len(chosen) < 4:
        raise ParameterizeError("could not find four well-separated corners on the unit's "
                                "boundary; give them as corner points")
    return np.sort(np.asarray(chosen))


def face_directions(V, F, d):
    """Per-face unit direction from a per-vertex line field d (signs aligned to corner 0),
    projected into the face plane; returns (dirs (m, 3), normals (m, 3))."""
    D = d[F]  # (m, 3, 3)
    ref = D[:, 0]
    sgn = np.sign(np.einsum("mkj,mj->mk", D, ref))
    sgn[sgn == 0] = 1
    avg = (D * sgn[:, :, None]).sum(1)
    N = op.face_normals(V, F)
    avg = avg - np.einsum("ij,ij->i", avg, N)[:, None] * N
    nrm = np.linalg.norm(avg, axis=1, keepdims=True)
    return avg / np.maximum(nrm, 1e-300), N


def _grad(V, F, f):
    G = op.face_gradient(V, F)
    m = F.shape[0]
    return (G @ f).reshape(3, m).T


def _zipper_values(V, seg_ids, dens):
    """Density-weighted arc-length fraction along a vertex path (0 at its first vertex)."""
    P = V[seg_ids]
    w = 0.5 * (dens[seg_ids[:-1]] + dens[seg_ids[1:]]) * np.linalg.norm(np.diff(P, axis=0),
                                                                        axis=1)
    c = np.r_[0, np.cumsum(w)]
    return c / max(c[-1], 1e-300), float(c[-1])


def _solve(V, F, fixed, vals, g_dir, dens_f, area):
    """Poisson field with guidance ``dens_f · g_dir`` oriented and scaled to the harmonic
    field with the same Dirichlet data."""
    ps = PoissonSolver(V, F, fixed)
    h = ps.solve(np.zeros((F.shape[0], 3)), vals)
    gh = _grad(V, F, h)
    sgn = np.sign(np.einsum("ij,ij->i", g_dir, gh))
    sgn[sgn == 0] = 1
    g = g_dir * (sgn * dens_f)[:, None]
    c = float(np.sum(area * np.einsum("ij,ij->i", g, gh)))
    scale = float(np.sum(area * np.einsum("ij,ij->i", gh, gh))) / c if c > 0 else 0.0
    s = ps.solve(g * scale, vals)
    return s, h


def _stripe_data(a, label):
    """The unit's line field and the two stripe densities (from ``frame.decompose``)."""
    need = ("direction", "density_cont", "density_straight")
    if any(k not in a for k in need):
        raise ParameterizeError(f"{label}: the patch carries no stripe data; make the units "
                                "with frame.decompose")
    return (np.asarray(a["direction"], float), np.asarray(a["density_cont"], float),
            np.asarray(a["density_straight"], float))


def _single_loop(F, label):
    loops = op.boundary_loops(F)
    if len(loops) != 1:
        raise ParameterizeError(
            f"{label} has {len(loops)} boundary loops; every unit must be a disk with one "
            "boundary (a band or a closed surface needs a cut: add a seed point)")
    return loops[0]


def _segment_labels(n, ci):
    """Per boundary position the segment 0..3 it belongs to, split at the corners ``ci``."""
    segment = np.zeros(n, np.int64)
    for s_, (i0, i1) in enumerate(zip(ci, np.roll(ci, -1), strict=True)):
        if s_ < 3:
            segment[i0:i1] = s_
        else:
            segment[i0:] = 3
            segment[:ci[0]] = 3
    return segment


def _alignment(V, d, ids):
    """How nearly a vertex path runs along the line field d (1: along it, 0: across)."""
    P = V[ids]
    e = np.diff(P, axis=0)
    ln = np.linalg.norm(e, axis=1)
    dm = 0.5 * (d[ids[:-1]] + d[ids[1:]] * np.sign(np.einsum(
        "ij,ij->i", d[ids[:-1]], d[ids[1:]]))[:, None])
    dm /= np.maximum(np.linalg.norm(dm, axis=1, keepdims=True), 1e-300)
    return float(np.sum(np.abs(np.einsum("ij,ij->i", e, dm)))) / max(ln.sum(), 1e-300)


def _segment_roles(V, segs, al):
    """The segments of the 0 and 1 values of u and v: (pair_u, pair_v, u0, u1, v0, v1)."""
    pair_u = (0, 2) if al[0] + al[2] >= al[1] + al[3] else (1, 3)
    pair_v = tuple(s_ for s_ in range(4) if s_ not in pair_u)
    zmean = [V[sg, 2].mean() for sg in segs]
    u0, u1 = sorted(pair_u, key=lambda s_: zmean[s_])
    # v = 0 on the segment that follows u0 in loop order (a consistent handedness)
    v0 = (u0 + 1) % 4 if (u0 + 1) % 4 in pair_v else (u0 - 1) % 4
    v1 = [s_ for s_ in pair_v if s_ != v0][0]
    return pair_u, pair_v, u0, u1, v0, v1


def _fixed_set(V, segs, s0, s1, others, dens, cut_v, zipper, zipped):
    """Dirichlet vertices and values: 0 on segment s0, 1 on s1, and the zipper values on
    those of ``others`` that are cuts (appended to ``zipped``)."""
    ids = [segs[s0], segs[s1]]
    vals = [np.zeros(len(segs[s0])), np.ones(len(segs[s1]))]
    for so in others:
        sg = segs[so]
        if not zipper or len(sg) <= 2 or cut_v[sg[1:-1]].mean() < 0.5:
            continue
        # orient from the end touching s0 to the end touching s1
        if sg[0] in set(segs[s1].tolist()):
            sg = sg[::-1]
        z, _ = _zipper_values(V, sg, dens)
        ids.append(sg[1:-1])
        vals.append(z[1:-1])
        zipped.append(int(so))
    ids = np.concatenate(ids)
    vals = np.concatenate(vals)
    uq, inv = np.unique(ids, return_inverse=True)
    vv = np.bincount(inv, weights=vals, minlength=len(uq)) / np.bincount(inv)
    return uq, vv


def _levels(V, F, area, f, dens_f, hmin, what, label):
    """(area-weighted median of the target gap count, largest count above the minimum
    spacing ``hmin``, the unit's narrow width across the isolines of f)."""
    gm = np.linalg.norm(_grad(V, F, f), axis=1)
    ok = gm > 1e-9
    if not ok.any():
        raise ParameterizeError(f"{label}: the {what} parameterization is constant")
    target = dens_f[ok] / gm[ok]  # gaps for the target spacing, per face
    w = area[ok]
    o = np.argsort(target)
    cw = np.cumsum(w[o])
    med = float(target[o][np.searchsorted(cw, 0.5 * cw[-1])])
    g98 = float(np.quantile(gm[ok], 0.98))
    width = 1.0 / g98  # narrow width of the unit across the bars (98 %)
    nmax = int(np.floor(width / hmin + 1e-9))
    return med, nmax, width


def parameterize(unit: Patch, *, corners=None, zipper: bool = True,
                 straight_min: float = 0.028, cont_min: float = 0.015,
                 n_u: int = 0, n_v: int = 0, name: str = "") -> UnitParameterization:
    """The ``frame.parameterize`` kernel (see the module docstring)."""
    V = np.asarray(unit.mesh.vertices, float)
    F = np.asarray(unit.mesh.faces, np.int64)
    a = unit.attrs
    uid = int(a.get("unit", unit.index))
    label = name or f"unit {uid}"
    d, nu_c, nu_s = _stripe_data(a, label)
    loop = _single_loop(F, label)
    ci = choose_corners(V, loop, a.get("corner"), corners)
    segment = _segment_labels(len(loop), ci)
    segs = [segment_vertices(loop, segment, s_) for s_ in range(4)]
    al = [_alignment(V, d, sg) for sg in segs]
    pair_u, pair_v, u0, u1, v0, v1 = _segment_roles(V, segs, al)
    cut_v = np.asarray(a.get("cut_vertex", np.zeros(len(V), bool)), bool)
    dirs_f, N = face_directions(V, F, d)
    perp_f = np.cross(N, dirs_f)
    area = op.face_areas(V, F)
    nuc_f = nu_c[F].mean(1)
    nus_f = nu_s[F].mean(1)
    zipped = []
    fu, vu = _fixed_set(V, segs, u0, u1, pair_v, nu_c, cut_v, zipper, zipped)
    u, _ = _solve(V, F, fu, vu, perp_f, nuc_f, area)
    fv, vv = _fixed_set(V, segs, v0, v1, pair_u, nu_s, cut_v, zipper, zipped)
    v, _ = _solve(V, F, fv, vv, dirs_f, nus_f, area)
    u = np.clip(u, 0.0, 1.0)
    v = np.clip(v, 0.0, 1.0)
    med_u, nmax_u, width_u = _levels(V, F, area, u, nuc_f, straight_min, "first", label)
    if nmax_u < 1:
        raise ParameterizeError(
            f"{label} is too narrow for two continuous bars: it is about {width_u * 1e3:.0f} mm "
            f"wide across the continuous bars where it is narrowest, below the process minimum "
            f"spacing {straight_min * 1e3:.0f} mm; remove a cut (seed) or make the unit wider")
    zip_u = any(z in pair_v for z in zipped)
    zip_v = any(z in pair_u for z in zipped)
    nu_auto = a.get("zip_n_cont") if zip_u and a.get("zip_n_cont") else round(med_u)
    nu_ = int(n_u) if n_u else int(np.clip(nu_auto, 1, nmax_u))
    med_v, nmax_v, width_v = _levels(V, F, area, v, nus_f, 2 * cont_min, "second", label)
    nv_auto = a.get("zip_n_straight") if zip_v and a.get("zip_n_straight") else round(med_v)
    nv_ = int(n_v) if n_v else int(np.clip(nv_auto, 1, max(nmax_v, 1)))
    figs = {"unit": uid, "n_u": nu_, "n_v": nv_, "target_n_u": med_u, "max_n_u": nmax_u,
            "target_n_v": med_v, "max_n_v": nmax_v, "width_u_m": width_u,
            "width_v_m": width_v, "segments_u": [int(u0), int(u1)],
            "segments_v": [int(v0), int(v1)], "zipped": zipped,
            "alignment": [round(x, 3) for x in al]}
    return UnitParameterization(unit, u, v, nu_, nv_, loop, segment, loop[ci], int(u0),
                                int(u1), int(v0), int(v1), zipped, d, nu_c, nu_s, figs,
                                name=label)
