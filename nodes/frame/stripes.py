"""FrameForm step 1 (``frame.stripes``): stress-aligned direction field and two stripe patterns.

From a shell analysis (per-vertex stress tensors):

1. guidance ``q = σ_c² e^{2iφ_c}`` in the vertex frames, with ``c`` the chosen principal stress
   (``first`` = σ1, the algebraically largest; ``second`` = σ2; ``max_abs`` = the one of
   largest magnitude) and ``φ_c`` its direction: the line field of the principal direction
   weighted by the squared principal stress, so low-stress noise is smoothed away;
2. the guided line field (``field.direction``, n = 2): the direction ``d`` of the continuous
   bars;
3. the stripe density from the stress magnitude ``s`` (governing von Mises, normalised by a
   high quantile so that a stress singularity at a support does not flatten the rest):
   ``t = clip(s / s_q, 0, 1)``, spacing ``h(t) = h_max + t (h_min − h_max)`` (the process's
   lowest bar density where the stress is zero, the highest where it peaks), frequency
   ``ν = 1/h`` stripes per metre;
4. two stripe patterns (``field.stripes``): ``continuous`` runs **along** d (rotate 90°) with
   the continuous-bar spacing, ``straight`` runs across d (rotate 0°) with the straight-bar
   spacing.

Spacing bounds from the process: neighbouring continuous bars are joined by straight bars of
28–105 mm, so continuous bars are ``[28, 105] mm`` apart; straight bars meet a continuous bar at
nodes at least 15 mm apart and consecutive gaps are staggered (a node between every two straight
bars of one gap), so straight bars are at least ``2 · 15 mm`` apart along a bar. A ``margin``
(default 15 %) keeps the targets inside the bounds: ``h_min = 28 (1 + m)``,
``h_max = 105 (1 − m)`` for continuous bars, ``[2 · 15 (1 + m), 105 (1 − m)]`` for straight bars.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fabflow.nodes.field import direction as dk
from fabflow.nodes.field import stripes as sk
from fabflow.nodes.geometry import halfedge as he
from fabflow.nodes.types import Mesh, ScalarField

from .types import FrameStripes

__all__ = ["FrameStripes", "SpacingBounds", "spacing_bounds", "principal_guidance",
           "density_from_stress", "stress_magnitude"]


@dataclasses.dataclass(frozen=True)
class SpacingBounds:
    """Target spacings (m) of continuous bars (``cont``) and straight bars (``straight``)."""

    cont_min: float
    cont_max: float
    straight_min: float
    straight_max: float


def spacing_bounds(straight_min: float = 0.028, straight_max: float = 0.105,
                   node_min: float = 0.015, margin: float = 0.15) -> SpacingBounds:
    """Spacing targets from the process bounds (see the module docstring)."""
    if not 0 <= margin < 0.5:
        raise ValueError(f"margin must lie in [0, 0.5), got {margin}")
    cmin, cmax = straight_min * (1 + margin), straight_max * (1 - margin)
    smin, smax = 2 * node_min * (1 + margin), straight_max * (1 - margin)
    if cmin >= cmax:
        raise ValueError(f"the continuous-bar spacing bounds are empty with margin {margin}: "
                         f"{cmin * 1e3:.1f} mm >= {cmax * 1e3:.1f} mm")
    return SpacingBounds(cmin, cmax, min(smin, smax), smax)


def tangent_stress(V, F, T, frames: he.VertexFrames) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray]:
    """(σxx, σyy, σxy) in the vertex frames from world tensors (n, 3, 3) or frame components."""
    T = np.asarray(T, dtype=np.float64)
    n = V.shape[0]
    if T.shape == (n, 3, 3):
        e1, e2 = frames.e1, frames.e2
        return (np.einsum("ni,nij,nj->n", e1, T, e1), np.einsum("ni,nij,nj->n", e2, T, e2),
                np.einsum("ni,nij,nj->n", e1, T, e2))
    if T.shape == (n, 3):
        return T[:, 0], T[:, 1], T[:, 2]
    raise ValueError(f"stress tensors must have shape ({n}, 3, 3) or ({n}, 3), got {T.shape}")


def principal_guidance(sxx, syy, sxy, principal: str = "first") -> np.ndarray:
    """``q = σ_c² e^{2iφ_c}`` (complex, per vertex) for the chosen principal stress c."""
    q2 = (sxx - syy) + 2j * sxy
    an = np.abs(q2)
    mean = 0.5 * (sxx + syy)
    s1, s2 = mean + 0.5 * an, mean - 0.5 * an
    unit = np.where(an > 0, q2 / np.where(an > 0, an, 1.0), 0)
    if principal == "first":
        chosen = s1
    elif principal == "second":
        unit, chosen = -unit, s2
    elif principal == "max_abs":
        flip = np.abs(s2) > np.abs(s1)
        unit = np.where(flip, -unit, unit)
        chosen = np.where(flip, s2, s1)
    else:
        raise ValueError(f"principal must be first, second or max_abs, got {principal!r}")
    return chosen**2 * unit


def stress_magnitude(sxx, syy, sxy) -> np.ndarray:
    """Plane-stress von Mises from the in-plane components."""
    return np.sqrt(np.maximum(sxx**2 - sxx * syy + syy**2 + 3 * sxy**2, 0.0))


def density_from_stress(s: np.ndarray, h_min: float, h_max: float,
                        quantile: float = 0.98) -> tuple[np.ndarray, float]:
    """Frequency (stripes per metre) ``1/h`` with h linear in ``s / quantile(s)`` from h_max at
    zero stress to h_min at the peak; returns (frequency, the normalising stress)."""
    s = np.abs(np.asarray(s, float))
    ref = float(np.quantile(s, quantile)) if s.size else 0.0
    if not ref > 0:
        ref = float(s.max()) if s.size else 0.0
    t = np.clip(s / ref, 0.0, 1.0) if ref > 0 else np.zeros_like(s)
    h = h_max + t * (h_min - h_max)
    return 1.0 / h, ref


def frame_stripes(mesh: Mesh, tensors: np.ndarray, stress: np.ndarray | None = None, *,
                  principal: str = "first", alignment: float = 0.5,
                  bounds: SpacingBounds | None = None, quantile: float = 0.98,
                  name: str = "") -> FrameStripes:
    """The ``frame.stripes`` kernel: mesh + per-vertex stress tensors (n, 3, 3) world or
    (n, 3) frame components -> :class:`FrameStripes`. ``stress`` (n,) overrides the von Mises
    magnitude used for the density. Raises ValueError on a stress-free surface."""
    V = np.asarray(mesh.vertices, float)
    F = np.asarray(mesh.faces, np.int64)
    bounds = bounds or spacing_bounds()
    frames = he.vertex_frames(V, F)
    sxx, syy, sxy = tangent_stress(V, F, tensors, frames)
    mag = stress_magnitude(sxx, syy, sxy) if stress is None else np.abs(np.asarray(stress,
                                                                                    float))
    if mag.shape != (V.shape[0],):
        raise ValueError(f"stress magnitude must have one value per vertex ({V.shape[0]})")
    if not np.all(np.isfinite(mag)) or not np.any(mag > 0):
        raise ValueError("the surface carries no stress (all stresses are zero): give fem.shell "
                         "a load case that loads it")
    q = principal_guidance(sxx, syy, sxy, principal)
    if not np.any(np.abs(q) > 0):
        raise ValueError(f"the {principal} principal stress is zero everywhere: no direction "
                         "to follow (choose another principal)")
    field = dk.direction_on_mesh(mesh, guidance=q, n=2, alignment=alignment)
    nu_c, _ = density_from_stress(mag, bounds.cont_min, bounds.cont_max, quantile)
    nu_s, _ = density_from_stress(mag, bounds.straight_min, bounds.straight_max, quantile)
    fc = _scalar(nu_c, mesh, "continuous-bar density (1/m)")
    fs = _scalar(nu_s, mesh, "straight-bar density (1/m)")
    cont = sk.stripes_on_mesh(field, fc, rotate=90.0)
    straight = sk.stripes_on_mesh(field, fs, rotate=0.0)
    return FrameStripes(mesh=mesh, field=field,
                        continuous=dataclasses.replace(cont, name="continuous stripes"),
                        straight=dataclasses.replace(straight, name="straight stripes"),
                        density_cont=nu_c, density_straight=nu_s, stress=mag,
                        bounds=dataclasses.asdict(bounds), principal=principal,
                        name=name or (mesh.name + "_stripes" if mesh.name else "stripes"))


def _scalar(values, mesh, name):
    return ScalarField(np.asarray(values, float), "vertex", mesh, name)
