"""n-direction fields: Knöppel, Crane, Pinkall, Schröder 2013, "Globally Optimal Direction Fields".

A field of n directions (n = 1 vectors, n = 2 lines, n = 4 crosses) is stored per vertex as the
complex number ``Z = Xⁿ`` in the intrinsic vertex frames of :mod:`.halfedge` (X = e^{iφ} one of
the n directions). The smoothness energy is the connection Laplacian

    E(u) = Σ_faces Σ_halfedges i→j  (cot β_ij / 2) |u_j − r_ijⁿ u_i|²,   r_ij = e^{i ρ_ij},

(β_ij the angle opposite the halfedge, ρ the transport of :mod:`.halfedge`), a Hermitian
positive-semidefinite matrix A; M is the lumped (barycentric) vertex area.

* Smoothest field: the eigenvector of the smallest eigenvalue of ``A u = λ M u``
  (shift-invert Lanczos on the real 2n × 2n embedding, the shifted matrix factored once).
* Guided field: ``(A − λ_T M) u = M q̂`` with ``q̂ᴴ M q̂ = 1`` and ``λ_T < λ₁``. λ_T → λ₁ gives
  the smoothest field (the guidance only picks its phase), λ_T → −∞ returns the guidance.
  The node parameterises λ_T by ``alignment`` a ∈ [0, 1]: ``λ_T = λ₁ − 1/ℓ²`` with the
  smoothing length ``ℓ = L (1 − a)/a``, L = √(mesh area). a = 0 is the smoothest field, a = 1
  the (normalised) guidance itself, a = 0.5 smooths over the size of the mesh, a = 0.9 over a
  ninth of it. ``(A − λ_T M)`` is a screened Laplacian with decay length ℓ.
* Output: ``Z = u/|u|`` (n-th power of a unit direction), ``magnitude = |u|/max|u|``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fabflow.nodes.errors import KernelError
from fabflow.nodes.geometry import halfedge as he
from fabflow.nodes.geometry import operators as op
from fabflow.nodes.types import Mesh

from .types import DirectionField

__all__ = ["connection_laplacian", "lumped_mass", "smallest_eigenpair", "smoothest_field",
           "real_embedding", "solve_hpd", "sparse_backend",
           "guided_field", "guidance_from_vectors", "guidance_from_tensors", "direction_field",
           "DirectionResult", "lambda_from_alignment", "direction_on_mesh", "checked_mesh",
           "checked_frames", "as_values", "FieldInputError", "named", "Warn", "Progress",
           "default_warn", "no_progress"]

Warn = Callable[[str], None]
Progress = Callable[..., None]


def default_warn(message: str) -> None:
    """Where a kernel's warnings go without a node context: the log of an unnamed node."""
    logging.getLogger("fabflow.node.local").warning(message)


def no_progress(*_args) -> None:
    """The default progress callback of a kernel: nothing to report to."""


def lumped_mass(V, F) -> np.ndarray:
    """Barycentric dual vertex areas (n,) (a third of each incident face area)."""
    return np.asarray(op.mass_matrix(V, F, kind="barycentric").diagonal()).copy()


def connection_laplacian(frames: he.VertexFrames, n: int) -> sp.csr_matrix:
    """Hermitian PSD connection Laplacian (nv, nv) complex of an n-direction field."""
    conn = frames.conn
    nv = conn.n_vertices
    cot = frames.cot
    # halfedge 3f+k (corner k -> k+1) is opposite corner k+2
    w = 0.5 * cot[:, [2, 0, 1]].reshape(-1)
    r = np.exp(1j * n * frames.rho)
    a, b = conn.tail, conn.head
    rows = np.concatenate([a, b, b, a])
    cols = np.concatenate([a, b, a, b])
    vals = np.concatenate([w.astype(complex), w.astype(complex), -w * r, -w * np.conj(r)])
    A = sp.csr_matrix((vals, (rows, cols)), shape=(nv, nv))
    A.sum_duplicates()
    return A


class _CholmodFactor:
    """Supernodal Cholesky through cvxopt's CHOLMOD (optional; about 3x faster than SuperLU on
    the 2n stripe systems of a 100k-vertex mesh)."""

    def __init__(self, K: sp.csc_matrix) -> None:
        from cvxopt import cholmod, matrix, spmatrix

        low = sp.tril(K).tocoo()
        S = spmatrix(matrix(low.data.astype(np.float64)), matrix(low.row.astype(np.int64)),
                     matrix(low.col.astype(np.int64)), size=K.shape)
        self._cholmod, self._matrix = cholmod, matrix
        self._F = cholmod.symbolic(S)
        cholmod.numeric(S, self._F)  # raises ArithmeticError when K is not positive definite

    def solve(self, b: np.ndarray) -> np.ndarray:
        B = self._matrix(np.array(b, dtype=np.float64))
        self._cholmod.solve(self._F, B)
        return np.array(B).reshape(np.shape(b))


def _cholmod_available() -> bool:
    import importlib.util
    import os

    if os.environ.get("FABFLOW_SPARSE_SOLVER", "").lower() == "superlu":
        return False
    return importlib.util.find_spec("cvxopt") is not None


def sparse_backend() -> str:
    """The factorisation used for large SPD systems: "cholmod" (cvxopt installed) or "superlu"
    (set FABFLOW_SPARSE_SOLVER=superlu to force SuperLU)."""
    return "cholmod" if _cholmod_available() else "superlu"


def _factor(K: sp.spmatrix):
    """Factor a real symmetric positive-definite sparse matrix; the result has ``solve(b)``.

    CHOLMOD (through cvxopt) when it is installed and the system is large, else SuperLU with a
    symmetric (minimum degree on Aᵀ + A) ordering and no pivoting.
    """
    K = sp.csc_matrix(K)
    if K.shape[0] > 5000 and _cholmod_available():
        try:
            return _CholmodFactor(K)
        except (ArithmeticError, ImportError, ValueError):
            pass  # fall back to SuperLU
    return spla.splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True})


def real_embedding(A: sp.spmatrix) -> sp.csr_matrix:
    """Interleaved real form (2n, 2n) of a complex matrix: entry a + ib becomes the block
    ``[[a, −b], [b, a]]`` acting on ``(Re x_j, Im x_j)``. Hermitian A gives a symmetric matrix.

    SciPy's complex SuperLU is an order of magnitude slower than the real one on the same
    pattern, so every complex system here is factored in this form.
    """
    C = sp.coo_matrix(A)
    r, c = C.row.astype(np.int64), C.col.astype(np.int64)
    a, b = C.data.real, C.data.imag
    n = A.shape[0]
    rows = np.concatenate([2 * r, 2 * r, 2 * r + 1, 2 * r + 1])
    cols = np.concatenate([2 * c, 2 * c + 1, 2 * c, 2 * c + 1])
    vals = np.concatenate([a, -b, b, a])
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, 2 * n))


def smallest_eigenpair(A: sp.spmatrix, mass: np.ndarray, *, tol: float = 1e-8,
                       maxiter: int = 2000) -> tuple[float, np.ndarray]:
    """Smallest eigenvalue and eigenvector of ``A x = λ diag(mass) x``.

    A: symmetric (real) or Hermitian (complex) positive-semidefinite. A complex A is solved in
    its real embedding (:func:`real_embedding`; each eigenvalue doubled, which Lanczos does not
    mind for k = 1). ``A − σ M`` with a small negative shift σ is factored once and ARPACK's
    shift-invert Lanczos finds the eigenvalue nearest σ. Deterministic start vector.
    Returns (λ, x) with ``xᴴ M x = 1``.
    """
    A = sp.csr_matrix(A)
    mass = np.asarray(mass, dtype=np.float64)
    cplx = np.iscomplexobj(A.data)
    R = real_embedding(A) if cplx else A
    mm = np.repeat(mass, 2) if cplx else mass
    N = R.shape[0]
    scale = float(np.abs(R.diagonal()).sum() / max(mm.sum(), 1e-300))
    sigma = -1e-6 * max(scale, 1e-300)
    zero = mm <= 0  # vertices in no face: decouple them with a huge eigenvalue
    if zero.any() and not zero.all():
        mm = mm.copy()
        mm[zero] = mm[~zero].mean()
        R = (R + sp.diags(np.where(zero, 1e6 * max(scale, 1e-300) * mm, 0.0))).tocsr()
    if N <= 3:
        from scipy.linalg import eigh

        lam_all, vec_all = eigh(R.toarray(), np.diag(mm))
        lam, x = float(lam_all[0]), vec_all[:, 0]
    else:
        lu = _factor((R - sigma * sp.diags(mm)).tocsc())
        OPinv = spla.LinearOperator((N, N), matvec=lambda v: lu.solve(
            np.ascontiguousarray(v, dtype=np.float64)), dtype=np.float64)
        v0 = np.ones(N) + 0.01 * np.cos(np.arange(N))  # deterministic, generic
        try:
            w, X = spla.eigsh(R, k=1, M=sp.diags(mm).tocsr(), sigma=sigma, which="LM",
                              OPinv=OPinv, v0=v0, tol=tol, maxiter=maxiter)
            lam, x = float(w[0]), X[:, 0]
        except spla.ArpackNoConvergence:  # fall back to inverse iteration
            lam, x = _inverse_iteration(lu, R, mm, v0, 500)
    if cplx:
        x = x[0::2] + 1j * x[1::2]
    nrm = np.sqrt(np.real(np.vdot(x, mass * x)))
    return lam, x / max(nrm, 1e-300)


def _inverse_iteration(lu, R, mm, x, iters):
    x = x / np.sqrt(np.dot(x, mm * x))
    for _ in range(iters):
        y = lu.solve(mm * x)
        y /= np.sqrt(np.dot(y, mm * y))
        done = min(np.linalg.norm(y - x), np.linalg.norm(y + x)) < 1e-12
        x = y
        if done:
            break
    return float(np.dot(x, R @ x) / np.dot(x, mm * x)), x


def solve_hpd(K: sp.spmatrix, b: np.ndarray) -> np.ndarray:
    """Solve a sparse Hermitian (or real symmetric) positive-definite system ``K x = b``."""
    if np.iscomplexobj(K.data) or np.iscomplexobj(b):
        R = real_embedding(sp.csr_matrix(K, dtype=np.complex128))
        bb = np.asarray(b, dtype=np.complex128)
        rb = np.empty(2 * bb.size)
        rb[0::2], rb[1::2] = bb.real, bb.imag
        y = _factor(R.tocsc()).solve(rb)
        return y[0::2] + 1j * y[1::2]
    return _factor(sp.csc_matrix(K)).solve(np.ascontiguousarray(b, dtype=np.float64))


def lambda_from_alignment(lam1: float, alignment: float, area: float) -> float:
    """λ_T = λ₁ − 1/ℓ², ℓ = √area (1 − a)/a (see the module docstring); a in (0, 1)."""
    a = float(np.clip(alignment, 1e-12, 1.0 - 1e-12))
    ell = np.sqrt(max(area, 1e-300)) * (1.0 - a) / a
    return float(lam1 - 1.0 / ell**2)


def _fix_phase(u: np.ndarray, mass: np.ndarray, q: np.ndarray | None) -> np.ndarray:
    """Deterministic global phase: aligned with the guidance, else arg of the largest entry."""
    if q is not None:
        s = np.vdot(u, mass * q)
        if abs(s) > 0:
            return u * (s / abs(s))
    if u.size:
        i = int(np.argmax(np.abs(u)))
        if abs(u[i]) > 0:
            return u * (abs(u[i]) / u[i])
    return u


def smoothest_field(V, F, n: int = 2, frames: he.VertexFrames | None = None):
    """``(λ₁, u)``: the smoothest n-direction field (u complex per vertex, ``uᴴMu = 1``)."""
    V, F = op.as_arrays(V, F)
    frames = frames or he.vertex_frames(V, F)
    A = connection_laplacian(frames, n)
    mass = lumped_mass(V, F)
    lam, u = smallest_eigenpair(A, mass)
    return lam, _fix_phase(u, mass, None)


def guided_field(V, F, q: np.ndarray, n: int = 2, lambda_t: float = 0.0,
                 frames: he.VertexFrames | None = None, A=None, mass=None) -> np.ndarray:
    """Solve ``(A − λ_T M) u = M q̂`` (``q̂ = q/‖q‖_M``); λ_T must lie below λ₁."""
    V, F = op.as_arrays(V, F)
    frames = frames or he.vertex_frames(V, F)
    A = connection_laplacian(frames, n) if A is None else A
    mass = lumped_mass(V, F) if mass is None else mass
    q = np.asarray(q, dtype=np.complex128)
    nq = np.sqrt(np.real(np.vdot(q, mass * q)))
    if not nq > 0:
        raise ValueError("guidance is zero everywhere")
    qh = q / nq
    K = A - lambda_t * sp.diags(mass)
    zero = mass <= 0  # vertices in no face: u = 0 there
    if zero.any():
        K = K + sp.diags(np.where(zero, 1.0, 0.0))
    return solve_hpd(K.tocsr(), mass * qh)


def _face_to_vertex_power(V, F, frames, vectors_f, weights_f, n):
    """Per-face vectors -> per-vertex n-th powers (area-weighted, in each corner's frame)."""
    nv = V.shape[0]
    area = op.face_areas(V, F)
    out = np.zeros(nv, complex)
    for k in range(3):
        vi = F[:, k]
        c = (np.einsum("ij,ij->i", vectors_f, frames.e1[vi])
             + 1j * np.einsum("ij,ij->i", vectors_f, frames.e2[vi]))
        mag = np.abs(c)
        unit = np.where(mag > 0, c / np.where(mag > 0, mag, 1.0), 0)
        w = (mag if weights_f is None else weights_f) * area / 3.0
        val = w * unit**n
        out += np.bincount(vi, weights=val.real, minlength=nv) + 1j * np.bincount(
            vi, weights=val.imag, minlength=nv)
    mass = np.bincount(F.reshape(-1), weights=np.repeat(area / 3.0, 3), minlength=nv)
    return np.where(mass > 0, out / np.where(mass > 0, mass, 1.0), 0)


def guidance_from_vectors(V, F, vectors, weights=None, n: int = 2,
                          frames: he.VertexFrames | None = None,
                          location: str | None = None) -> np.ndarray:
    """Per-vertex guidance ``q = w (c/|c|)ⁿ``, ``c = <v, e1> + i <v, e2>`` the frame coordinates.

    vectors: (nv, 3) per vertex or (m, 3) per face (3D, projected to the tangent planes; a
    face vector is raised to the n-th power in each of its corners' frames and area-averaged,
    so opposite vectors of a line field do not cancel). weights: per vertex (or per face),
    default the vector length |c|. Zero vectors give q = 0 (no guidance there).
    location: "vertex" or "face"; inferred from the row count when None (vertex on a tie).
    """
    V, F = op.as_arrays(V, F)
    frames = frames or he.vertex_frames(V, F)
    v = np.asarray(vectors, dtype=np.float64)
    nv, m = V.shape[0], F.shape[0]
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] not in (nv, m):
        raise ValueError(f"vectors must have shape ({nv}, 3) or ({m}, 3), got {v.shape}")
    w = None if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    loc = location or ("vertex" if v.shape[0] == nv else "face")
    if loc not in ("vertex", "face") or v.shape[0] != (nv if loc == "vertex" else m):
        raise ValueError(f"{v.shape[0]} vectors do not fit location {loc!r}")
    if loc == "vertex":
        c = he.frame_components(v, frames)
        mag = np.abs(c)
        unit = np.where(mag > 0, c / np.where(mag > 0, mag, 1.0), 0)
        if w is None:
            w = mag
        if w.size != nv:
            raise ValueError(f"weights must have {nv} values, got {w.size}")
        return w * unit**n
    if w is not None and w.size != m:
        raise ValueError(f"per-face weights must have {m} values, got {w.size}")
    return _face_to_vertex_power(V, F, frames, v, w, n)


def guidance_from_tensors(V, F, tensors, n: int = 2, weight: str = "anisotropy",
                          direction: str = "first",
                          frames: he.VertexFrames | None = None) -> np.ndarray:
    """Per-vertex guidance from symmetric (stress) tensors.

    tensors: (nv, 3, 3) in world coordinates (projected to each vertex's tangent plane), or
    (nv, 3) in-plane components ``(σxx, σyy, σxy)`` already in the vertex frames.
    In the frame, ``q₂ = (σxx − σyy) + 2iσxy = (σ1 − σ2) e^{2iφ1}``: the line field of the
    first (algebraically largest) principal stress weighted by the anisotropy.

    direction: "first" (σ1) or "max_abs" (the principal stress of largest magnitude; turns the
    line field by 90° where |σ2| > |σ1|). weight: "anisotropy" (σ1 − σ2, isotropic points give
    no guidance), "squared" (the chosen principal stress squared, as FrameForm weights its
    guidance), or "none" (unit weight wherever the direction is defined).
    n: 2 gives the line field, 4 the cross field of both principal directions, 1 a vector field
    along the chosen direction (its sign is arbitrary).
    """
    V, F = op.as_arrays(V, F)
    frames = frames or he.vertex_frames(V, F)
    T = np.asarray(tensors, dtype=np.float64)
    nv = V.shape[0]
    if T.shape == (nv, 3, 3):
        e1, e2 = frames.e1, frames.e2
        sxx = np.einsum("ni,nij,nj->n", e1, T, e1)
        syy = np.einsum("ni,nij,nj->n", e2, T, e2)
        sxy = np.einsum("ni,nij,nj->n", e1, T, e2)
    elif T.shape == (nv, 3):
        sxx, syy, sxy = T[:, 0], T[:, 1], T[:, 2]
    else:
        raise ValueError(f"tensors must have shape ({nv}, 3, 3) or ({nv}, 3), got {T.shape}")
    q2 = (sxx - syy) + 2j * sxy
    aniso = np.abs(q2)  # σ1 − σ2
    mean = 0.5 * (sxx + syy)
    s1, s2 = mean + 0.5 * aniso, mean - 0.5 * aniso
    unit2 = np.where(aniso > 0, q2 / np.where(aniso > 0, aniso, 1.0), 0)
    chosen = s1
    if direction == "max_abs":
        flip = np.abs(s2) > np.abs(s1)
        unit2 = np.where(flip, -unit2, unit2)
        chosen = np.where(flip, s2, s1)
    elif direction != "first":
        raise ValueError(f"direction must be 'first' or 'max_abs', got {direction!r}")
    if weight == "anisotropy":
        w = aniso
    elif weight == "squared":
        w = chosen**2
    elif weight == "none":
        w = (aniso > 0).astype(float)
    else:
        raise ValueError(f"weight must be 'anisotropy', 'squared' or 'none', got {weight!r}")
    if n == 2:
        return w * unit2
    if n == 4:
        return w * unit2**2
    if n == 1:
        return w * np.sqrt(unit2)
    raise ValueError(f"n must be 1, 2 or 4, got {n}")


@dataclasses.dataclass
class DirectionResult:
    """Kernel result: unit ``z = Xⁿ``, ``magnitude`` (n,), λ₁, λ_T (nan when smoothest),
    singular faces and their indices (units of 1/n turn), and the frames used."""

    z: np.ndarray
    magnitude: np.ndarray
    n: int
    eigenvalue: float
    lambda_t: float
    singular_faces: np.ndarray
    singular_index: np.ndarray
    frames: he.VertexFrames


def direction_field(V, F, n: int = 2, guidance=None, *, alignment: float = 0.5,
                    lambda_t: float | None = None,
                    frames: he.VertexFrames | None = None) -> DirectionResult:
    """Smoothest (``guidance is None``) or guided n-direction field; see the module docstring.

    guidance: per-vertex complex ``q`` (already the n-th power, weighted), e.g. from
    :func:`guidance_from_vectors`. lambda_t: explicit λ_T (must be < λ₁); overrides alignment.
    """
    V, F = op.as_arrays(V, F)
    if n not in (1, 2, 4):
        raise ValueError(f"n must be 1, 2 or 4, got {n}")
    frames = frames or he.vertex_frames(V, F)
    A = connection_laplacian(frames, n)
    mass = lumped_mass(V, F)
    lam1, u1 = smallest_eigenpair(A, mass)
    q = None if guidance is None else np.asarray(guidance, dtype=np.complex128).reshape(-1)
    lt = float("nan")
    if q is not None and q.size != V.shape[0]:
        raise ValueError(f"guidance must have one value per vertex ({V.shape[0]}), got {q.size}")
    if q is not None and not np.any(np.abs(q) > 0):
        raise ValueError("guidance is zero everywhere")
    if q is None or (lambda_t is None and alignment <= 0.0):
        u = _fix_phase(u1, mass, q)
    elif lambda_t is None and alignment >= 1.0:
        u = q.copy()
        # fill vertices without guidance from the strongly aligned solve
        if np.any(q == 0):
            lt = lambda_from_alignment(lam1, 1 - 1e-6, float(mass.sum()))
            ug = guided_field(V, F, q, n, lt, frames, A, mass)
            u = np.where(q == 0, ug * np.sqrt(np.real(np.vdot(q, mass * q))), q)
    else:
        lt = float(lambda_t) if lambda_t is not None else lambda_from_alignment(
            lam1, alignment, float(mass.sum()))
        if not lt < lam1:
            raise ValueError(f"lambda_t = {lt:g} must be below the smallest eigenvalue "
                             f"λ₁ = {lam1:g} of the connection Laplacian")
        u = guided_field(V, F, q, n, lt, frames, A, mass)
    mag = np.abs(u)
    mag[mass <= 0] = 0.0  # vertices in no face carry no direction
    z = np.where(mag > 0, u / np.where(mag > 0, mag, 1.0), 0)
    mx = mag.max() if mag.size else 0.0
    magnitude = mag / mx if mx > 0 else mag
    idx = he.face_indices(z, frames, n)
    sf = np.flatnonzero(idx)
    return DirectionResult(z, magnitude, n, lam1, lt, sf, idx[sf], frames)


# -- the field.direction / field.stripes inputs, checked (KernelError names the node) ------------
class FieldInputError(KernelError):
    """An input a field node cannot work with; the message is final (it names the node)."""


def checked_mesh(mesh: Mesh | None, what: str) -> tuple[np.ndarray, np.ndarray]:
    """A node's mesh as (V, F) float64/int64 arrays, or a KernelError saying what is wrong."""
    if mesh is None:
        raise FieldInputError(f"{what}: no mesh connected (connect a Mesh to the 'mesh' input, "
                              "or a field that carries its mesh)")
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    if F.shape[0] == 0:
        raise FieldInputError(f"{what}: the mesh has no faces; these kernels need a triangle mesh")
    if not np.all(np.isfinite(V)):
        raise FieldInputError(f"{what}: the mesh has non-finite vertex coordinates (run mesh.load "
                              f"with repair: true)")
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise FieldInputError(f"{what}: faces index vertices outside 0..{V.shape[0] - 1}")
    return V, F


def checked_frames(V, F, what: str) -> he.VertexFrames:
    """The vertex frames, a topology error named after ``what``."""
    try:
        return he.vertex_frames(V, F)
    except he.MeshTopologyError as exc:
        raise FieldInputError(f"{what}: {exc}") from None


def as_values(x: Any, what: str) -> np.ndarray:
    """An array from an ndarray, list or field-like object with ``.values``."""
    v = getattr(x, "values", x)
    try:
        return np.asarray(v)
    except Exception as exc:  # pragma: no cover - exotic inputs
        raise FieldInputError(f"{what}: cannot read it as an array ({exc})") from None


def _reweighted(q: np.ndarray, w: np.ndarray | None, nv: int) -> np.ndarray:
    """Unit guidance times the given weights (q unchanged without weights)."""
    if w is None:
        return q
    if w.size != nv:
        raise FieldInputError(f"field.direction: weights must have {nv} values")
    mag = np.abs(q)
    return np.where(mag > 0, q / np.where(mag > 0, mag, 1), 0) * w


def _guidance(V, F, frames, vectors, guidance, tensors, w, n, tensor_weight,
              tensor_direction) -> np.ndarray | None:
    """The complex guidance q of field.direction from one of vectors, guidance, tensors."""
    nv, m = V.shape[0], F.shape[0]
    if vectors is not None:
        vals = as_values(vectors, "vectors").astype(np.float64)
        loc = getattr(vectors, "location", None)
        if vals.ndim != 2 or vals.shape[1] != 3 or vals.shape[0] not in (nv, m):
            raise FieldInputError(f"field.direction: vectors must be ({nv}, 3) per vertex or "
                                  f"({m}, 3) per face, got {vals.shape}")
        return guidance_from_vectors(V, F, vals, w, n, frames,
                                     loc if loc in ("vertex", "face") else None)
    if guidance is not None:
        q = as_values(guidance, "guidance").astype(np.complex128).reshape(-1)
        if q.size != nv:
            raise FieldInputError(f"field.direction: guidance must have one complex value per "
                                  f"vertex ({nv}), got {q.size}")
        return _reweighted(q, w, nv)
    if tensors is not None:
        T = as_values(tensors, "tensors").astype(np.float64)
        q = guidance_from_tensors(V, F, T, n, tensor_weight, tensor_direction, frames)
        return _reweighted(q, w, nv)
    return None


@contextlib.contextmanager
def named(what: str) -> Iterator[None]:
    """A ValueError of a numeric kernel becomes a FieldInputError named after ``what``; a
    FieldInputError (already named) passes unchanged."""
    try:
        yield
    except FieldInputError:
        raise
    except ValueError as exc:
        raise FieldInputError(f"{what}: {exc}") from None


def direction_on_mesh(mesh: Mesh, vectors: Any = None, guidance: Any = None,
                      weights: Any = None, tensors: Any = None, *, n: int = 2,
                      alignment: float = 0.5, lambda_t: float | None = None,
                      tensor_weight: str = "anisotropy", tensor_direction: str = "first",
                      warn: Warn = default_warn,
                      progress: Progress = no_progress) -> DirectionField:
    """The ``field.direction`` node's work on a Mesh (see that node for the parameters):
    checks the inputs (KernelError naming the node), builds the guidance, solves."""
    V, F = checked_mesh(mesh, "field.direction")
    if n not in (1, 2, 4):
        raise FieldInputError(f"field.direction: n must be 1, 2 or 4, got {n}")
    given = [x is not None for x in (vectors, guidance, tensors)]
    if sum(given) > 1:
        raise FieldInputError("field.direction: give at most one of vectors, guidance and tensors")
    frames = checked_frames(V, F, "field.direction")
    if frames.nonmanifold:
        warn(f"field.direction: {frames.nonmanifold} non-manifold vertices; the field is "
             "only consistent within each fan of faces around them")
    w = None
    if weights is not None:
        w = as_values(weights, "weights").astype(np.float64).reshape(-1)
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise FieldInputError("field.direction: weights must be finite and >= 0")
    progress(0.05, "guidance")
    with named("field.direction"):
        q = _guidance(V, F, frames, vectors, guidance, tensors, w, n, tensor_weight,
                      tensor_direction)
    if q is not None:
        if not np.all(np.isfinite(q)):
            raise FieldInputError("field.direction: the guidance has non-finite values")
        if not np.any(np.abs(q) > 0):
            raise FieldInputError("field.direction: the guidance is zero everywhere (zero vectors, "
                                  "zero weights or isotropic tensors); remove it for the smoothest "
                                  "field")
    progress(0.2, "solving")
    with named("field.direction"):
        res = direction_field(V, F, n, q, alignment=alignment, lambda_t=lambda_t,
                              frames=frames)
    progress(1.0)
    return DirectionField(z=res.z, n=n, e1=frames.e1, normal=frames.normal,
                          singular_faces=res.singular_faces, singular_index=res.singular_index,
                          magnitude=res.magnitude, eigenvalue=res.eigenvalue,
                          lambda_t=res.lambda_t, mesh=mesh, name="direction")
