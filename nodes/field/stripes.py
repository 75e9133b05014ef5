"""Stripe patterns: Knöppel, Crane, Pinkall, Schröder 2015, "Stripe Patterns on Surfaces".

Input: a unit line field (n = 2 direction field, ``Z = X²`` in the vertex frames of
:mod:`.halfedge`) and a per-vertex frequency ν in **stripes per metre** (geometry-central's
convention: the phase advances by ``2π ν`` radians per metre along X, so neighbouring stripes
are ``1/ν`` metres apart; Crane's original code takes radians per metre).

Orientation (which way round): the phase gradient is ``2π ν X``, so the stripes (isolines
``α ≡ 0 mod 2π``) run **perpendicular** to X. ``rotate_deg`` turns X first
(``X → e^{i rotate} X``, i.e. ``Z → e^{2i rotate} Z``; 90° is ``Z → −Z``): with
``rotate_deg = 90`` the stripes run **along** X. For bars along a direction d feed d with
``rotate_deg = 90`` (or d turned by 90° with ``rotate_deg = 0``).

Discretisation (per halfedge i → j, θ_i the angle of i → j at i, θ_j the angle of i → j at j):
``X_i = e^{i arg(Z_i)/2}``; sheet sign ``s = sign<r_ij X_i, X_j>`` (X_j is flipped when s < 0);
``ω_ij = (ℓ_ij/2)(ν_i cos(φ_i − θ_i) + ν_j cos(φ_j − θ_j))`` (ν in radians per metre here);
weights ``cot β / 2`` per face, set to 0 in the singular faces of the line field. The energy
``Σ w |ψ_j − e^{iω} ψ_i|²`` (``|ψ_j − e^{−iω} conj ψ_i|²`` across a sheet flip) is a real
quadratic form on ``x_i = (Re ψ_i, Im ψ_i)``; ψ is the eigenvector of its smallest eigenvalue
``A x = λ B x`` (B the barycentric vertex areas), normalised per vertex.
Crane adds ``10⁻⁴ I`` to A to make it definite; here the definiteness comes from a spectral
shift ``A − σB`` inside the shift-invert solver instead, which leaves the eigenvector unchanged.

Texture per face (i, j, k): ``α_i = arg ψ_i`` and ``α_j = α_i + ω_ij − arg(e^{iω_ij} ψ_i/ψ_j)``
around to ``α_l`` (all in the sheet of corner i); ``n_f = round((α_l − α_i)/2π) ≠ 0`` marks a
fork or an end of stripes inside the face (*branch faces*). The sign of α and its multiple of
2π are per face: isolines are well defined, integer stripe numbers are not.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp

from fabflow.nodes.geometry import halfedge as he
from fabflow.nodes.geometry import operators as op
from fabflow.nodes.types import Mesh

from .direction import (
    FieldInputError,
    Progress,
    Warn,
    as_values,
    checked_frames,
    checked_mesh,
    default_warn,
    lumped_mass,
    named,
    no_progress,
    smallest_eigenpair,
)
from .types import DirectionField, StripePattern

__all__ = ["stripe_energy", "stripe_pattern", "StripeResult", "face_texture",
           "line_field_from", "stripes_on_mesh", "line_field_in_frames"]

TWO_PI = 2.0 * np.pi


def line_field_from(z: np.ndarray, n: int) -> np.ndarray:
    """Unit line field ``X²`` from an n-direction field ``z = Xⁿ`` (n = 1, 2, 4; for n = 4 the
    representative direction's line family is used)."""
    z = np.asarray(z, dtype=np.complex128)
    mag = np.abs(z)
    u = np.where(mag > 0, z / np.where(mag > 0, mag, 1.0), 0)
    if n == 2:
        return u
    if n == 1:
        return u**2
    if n == 4:
        return np.where(mag > 0, np.exp(0.5j * np.angle(u)), 0)
    raise ValueError(f"n must be 1, 2 or 4, got {n}")


def _halfedge_forms(V, F, frames: he.VertexFrames, z2: np.ndarray, nu: np.ndarray):
    """Per halfedge: sheet sign s (±1), ω (radians), length; also φ (per vertex)."""
    conn = frames.conn
    a, b = conn.tail, conn.head
    phi = 0.5 * np.angle(z2)
    rho = frames.rho
    s = np.where(np.cos(phi[a] + rho - phi[b]) >= 0.0, 1.0, -1.0)
    phib = phi[b] + np.where(s < 0, np.pi, 0.0)
    th_i = frames.theta_tail
    th_j = frames.theta_head + np.pi
    ell = np.linalg.norm(V[b] - V[a], axis=1)
    omega = 0.5 * ell * (nu[a] * np.cos(phi[a] - th_i) + nu[b] * np.cos(phib - th_j))
    return s, omega, ell, phi


def stripe_energy(V, F, frames: he.VertexFrames, z2, nu, singular_faces=None) -> sp.csr_matrix:
    """Real (2n, 2n) symmetric PSD stripe energy (see the module docstring); ν in rad/m.

    Assembled per undirected edge: the two halfedges of an edge carry the same sheet sign and
    the same energy term (ω_ji = −ω_ij without a sheet flip, ω_ji = ω_ij across one), so the
    edge weight is the sum of the two faces' ``cot/2`` and one halfedge gives s and ω.
    """
    V, F = op.as_arrays(V, F)
    conn = frames.conn
    nv = conn.n_vertices
    s, omega, _, _ = _halfedge_forms(V, F, frames, z2, nu)
    w = 0.5 * frames.cot[:, [2, 0, 1]].copy()
    if singular_faces is not None and len(singular_faces):
        w[np.asarray(singular_faces, dtype=np.int64)] = 0.0
    w = w.reshape(-1)
    ne = conn.edges.shape[0]
    we = np.bincount(conn.edge, weights=w, minlength=ne)
    first = np.full(ne, -1, np.int64)
    first[conn.edge[::-1]] = np.arange(conn.edge.size)[::-1]  # one halfedge per edge
    a, b = conn.tail[first], conn.head[first]
    s, omega = s[first], omega[first]
    c, sn = we * np.cos(omega), we * np.sin(omega)
    pos = s > 0
    # block A_ab (rows of a, columns of b); A_ba is its transpose
    # s > 0: [[-c, -sn], [sn, -c]];  s < 0: [[-c, sn], [sn, c]]
    b01 = np.where(pos, -sn, sn)
    b11 = np.where(pos, -c, c)
    ra, rb = 2 * a, 2 * b
    diag = np.bincount(a, weights=we, minlength=nv) + np.bincount(b, weights=we, minlength=nv)
    d2 = np.repeat(diag, 2)
    idx = np.arange(2 * nv)
    rows = np.concatenate([idx, ra, ra, ra + 1, ra + 1, rb, rb + 1, rb, rb + 1])
    cols = np.concatenate([idx, rb, rb + 1, rb, rb + 1, ra, ra, ra + 1, ra + 1])
    vals = np.concatenate([d2, -c, b01, sn, b11, -c, b01, sn, b11])
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * nv, 2 * nv))


def _wrap(x):
    return x - TWO_PI * np.ceil((x - np.pi) / TWO_PI)


def face_texture(V, F, frames: he.VertexFrames, z2, nu, psi):
    """Per-corner phase ``alpha`` (m, 3), per-halfedge end phase ``alpha_end`` (m, 3), the fork
    number ``n_f`` (m,) and the faces whose sheets do not close (``flip``, (m,) bool).

    Halfedge k of a face runs from ``alpha[:, k]`` to ``alpha_end[:, k]``, unwrapped along the
    edge alone (ψ of the far end taken in the sheet continued across that edge), so the two
    faces of an edge see the same crossings. In a face whose sheets close (every face but the
    odd-index singular faces of the line field) ``alpha_end[:, k] = alpha[:, k+1]`` and the last
    edge ends at ``alpha[:, 0] + 2π n_f``.
    """
    V, F = op.as_arrays(V, F)
    m = F.shape[0]
    s, omega_h, _, _ = _halfedge_forms(V, F, frames, z2, nu)
    s = s.reshape(m, 3)
    omega_h = omega_h.reshape(m, 3)  # in the sheet of each halfedge's tail
    # sheet of each corner relative to corner 0 (via the edges 0->1 and 2->0)
    sig = np.stack([np.ones(m), s[:, 0], s[:, 2]], axis=1)
    flip = sig[:, 1] * s[:, 1] != sig[:, 2]
    psiF = psi[F]
    ang = np.angle(psiF)  # own sheet; the conjugate sheet negates the argument

    def step(k, sa):
        """Phase increment along halfedge k starting in sheet sa of its tail."""
        j = (k + 1) % 3
        sb = sa * s[:, k]
        om = sa * omega_h[:, k]
        return om - _wrap(om + sa * ang[:, k] - sb * ang[:, j])

    alpha = np.empty((m, 3))
    end = np.empty((m, 3))
    alpha[:, 0] = ang[:, 0]
    end[:, 0] = alpha[:, 0] + step(0, sig[:, 0])
    alpha[:, 1] = end[:, 0]
    end[:, 1] = alpha[:, 1] + step(1, sig[:, 1])
    alpha[:, 2] = np.where(flip, sig[:, 2] * ang[:, 2], end[:, 1])
    end[:, 2] = alpha[:, 2] + step(2, sig[:, 2])
    nf = np.rint((end[:, 2] - alpha[:, 0]) / TWO_PI).astype(np.int64)
    nf[flip] = 0  # no consistent phase around these faces (they are singular faces)
    return alpha, end, nf, flip


@dataclasses.dataclass
class StripeResult:
    """alpha (m, 3) per-corner phase (radians); alpha_end (m, 3) per-halfedge end phase (see
    :func:`face_texture`); psi (n,) unit complex; branch_faces with
    branch_index n_f; singular_faces of the line field; z2 the (rotated) line field used;
    frequency (n,) stripes per metre; eigenvalue; max_phase_step = max 2πνℓ over edges."""

    alpha: np.ndarray
    alpha_end: np.ndarray
    psi: np.ndarray
    branch_faces: np.ndarray
    branch_index: np.ndarray
    singular_faces: np.ndarray
    z2: np.ndarray
    frequency: np.ndarray
    eigenvalue: float
    max_phase_step: float
    frames: he.VertexFrames


def stripe_pattern(V, F, z2, frequency, *, rotate_deg: float = 0.0,
                   frames: he.VertexFrames | None = None) -> StripeResult:
    """Stripe pattern of a line field ``z2`` (n,) and frequency (scalar or (n,), stripes/m)."""
    V, F = op.as_arrays(V, F)
    nv = V.shape[0]
    frames = frames or he.vertex_frames(V, F)
    z2 = np.asarray(z2, dtype=np.complex128).reshape(-1)
    if z2.size != nv:
        raise ValueError(f"line field must have one value per vertex ({nv}), got {z2.size}")
    mag = np.abs(z2)
    z2 = np.where(mag > 0, z2 / np.where(mag > 0, mag, 1.0), 1.0 + 0j)
    if rotate_deg:
        z2 = z2 * np.exp(2j * np.deg2rad(rotate_deg))
    freq = np.broadcast_to(np.asarray(frequency, dtype=np.float64), (nv,)).copy()
    if not np.all(np.isfinite(freq)) or np.any(freq <= 0):
        raise ValueError("frequency must be finite and > 0 at every vertex")
    nu = TWO_PI * freq
    idx = he.face_indices(z2, frames, 2)
    sing = np.flatnonzero(idx)
    A = stripe_energy(V, F, frames, z2, nu, sing)
    mass = lumped_mass(V, F)
    lam, x = smallest_eigenpair(A, np.repeat(mass, 2))
    psi = x[0::2] + 1j * x[1::2]
    pm = np.abs(psi)
    psi = np.where(pm > 0, psi / np.where(pm > 0, pm, 1.0), 1.0 + 0j)
    alpha, alpha_end, nf, _ = face_texture(V, F, frames, z2, nu, psi)
    bf = np.flatnonzero(nf)
    conn = frames.conn
    ell = np.linalg.norm(V[conn.head] - V[conn.tail], axis=1)
    step = float(np.max(0.5 * (nu[conn.tail] + nu[conn.head]) * ell)) if ell.size else 0.0
    return StripeResult(alpha, alpha_end, psi, bf, nf[bf], sing, z2, freq, lam, step, frames)


# -- the field.stripes node's work ---------------------------------------------------------------
def line_field_in_frames(field: DirectionField, frames: he.VertexFrames,
                         warn: Warn = default_warn) -> np.ndarray:
    """The field as a unit line field X² in ``frames`` (converted through 3D if needed)."""
    z = np.asarray(field.z, dtype=np.complex128).reshape(-1)
    nv = frames.e1.shape[0]
    if z.size != nv:
        raise FieldInputError(f"field.stripes: the direction field has {z.size} values for a "
                              f"mesh of {nv} vertices")
    if field.n not in (1, 2, 4):
        raise FieldInputError(f"field.stripes: unsupported direction field n = {field.n}")
    if field.n == 4:
        warn("field.stripes: a cross field (n = 4) was given; its representative direction "
             "family is used as the line field")
    same = (np.shape(field.e1) == frames.e1.shape
            and np.allclose(field.e1, frames.e1, atol=1e-9))
    if same:
        return line_field_from(z, field.n)
    X = field.to_vectors()
    c = he.frame_components(X, frames)
    mag = np.abs(c)
    return np.where(mag > 0, (c / np.where(mag > 0, mag, 1)) ** 2, 0)


def _frequency(nv: int, frequency_field, frequency, spacing) -> np.ndarray:
    """Per-vertex frequency (stripes per metre) from a field, a frequency or a spacing."""
    if frequency_field is not None:
        freq = as_values(frequency_field, "frequency_field").astype(np.float64).reshape(-1)
        if freq.size != nv:
            raise FieldInputError(f"field.stripes: frequency_field has {freq.size} values for "
                                  f"{nv} vertices (it must be a per-vertex field)")
    elif frequency is not None:
        freq = np.full(nv, float(frequency))
    elif spacing is not None:
        if not spacing > 0:
            raise FieldInputError(f"field.stripes: spacing must be > 0 metres, got {spacing}")
        freq = np.full(nv, 1.0 / float(spacing))
    else:
        raise FieldInputError("field.stripes: give a frequency (stripes per metre), a spacing "
                              "(metres) or a frequency_field")
    if not np.all(np.isfinite(freq)) or np.any(freq <= 0):
        raise FieldInputError("field.stripes: the frequency must be finite and > 0 everywhere "
                              f"(min {np.nanmin(freq):g} stripes per metre)")
    return freq


def stripes_on_mesh(field: DirectionField, frequency_field=None, mesh: Mesh | None = None, *,
                    frequency: float | None = None, spacing: float | None = None,
                    rotate: float = 0.0, warn: Warn = default_warn,
                    progress: Progress = no_progress) -> StripePattern:
    """The ``field.stripes`` node's work (see that node for the parameters): checks the inputs
    (FieldInputError naming the node), solves, and warns when the stripes are too dense."""
    if field is None:
        raise FieldInputError("field.stripes: connect a DirectionField")
    mesh = mesh if mesh is not None else field.mesh
    V, F = checked_mesh(mesh, "field.stripes")
    freq = _frequency(V.shape[0], frequency_field, frequency, spacing)
    frames = checked_frames(V, F, "field.stripes")
    z2 = line_field_in_frames(field, frames, warn)
    if not np.any(np.abs(z2) > 0):
        raise FieldInputError("field.stripes: the line field is zero everywhere")
    progress(0.1, "stripe energy")
    with named("field.stripes"):
        res = stripe_pattern(V, F, z2, freq, rotate_deg=rotate, frames=frames)
    if res.max_phase_step > np.pi / 2:
        warn(f"field.stripes: the phase advances up to {res.max_phase_step:.2f} rad along "
             "one edge (more than π/2, fewer than 4 edges per stripe): refine the mesh or "
             "lower the frequency")
    fd = DirectionField(z=res.z2, n=2, e1=frames.e1, normal=frames.normal,
                        singular_faces=res.singular_faces,
                        singular_index=he.face_indices(res.z2, frames, 2)[res.singular_faces],
                        mesh=mesh, name="line field")
    fork = np.zeros(F.shape[0], np.int64)
    fork[res.branch_faces] = res.branch_index
    progress(1.0)
    return StripePattern(alpha=res.alpha, alpha_end=res.alpha_end, psi=res.psi, fork=fork,
                         branch_faces=res.branch_faces, singular_faces=res.singular_faces,
                         field=fd, frequency=res.frequency, rotate=float(rotate),
                         eigenvalue=res.eigenvalue, mesh=mesh, name="stripes")
