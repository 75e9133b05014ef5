"""Combined stresses of circular solid bars from the linear frame analysis' end forces.

Per bar and at BOTH ends, from the local end forces (N, Vy, Vz, T, My, Mz) of
:func:`analysis.end_forces` (the frame carries nodal loads only, so the moment of a bar is
linear along it and peaks at an end; there are no member loads to look for in between):

- outer-fibre normal stress  ``σ = |N|/A + amp · √(My² + Mz²)/W``,  ``W = π d³/32``;
- torsion at the outer fibre ``τ = |T|/W_t``, ``W_t = π d³/16``. The transverse shear from Vy, Vz
  is zero at the outer fibre of the bending plane and peaks (4V/3A) on the neutral axis, where
  the bending stress vanishes: it is NOT added by default (``shear=True`` adds 4|V|/3A to τ,
  a conservative upper bound of the two points combined);
- von Mises ``σ_vm = √(σ² + 3τ²) ≤ σ_yield``;
- compression members: the moment amplified by ``amp = 1/(1 − N_c/N_cr)``, ``N_cr = π² E I/(K l)²``
  (K = 1.2 as the FrameForm buckling rule), and the Euler member check ``N_c ≤ N_cr``.

Reference section. The optimizer's straight bars have a design area ``a`` that may tend to 0
(topology); like the thesis's axial stress (strain times E, independent of a) the stresses here
are those of a bar of reference area ``a_ref`` with the analysed bar's strains:
``σ_N = N/a``, ``σ_M = M r_ref/I(a)`` (= E κ r_ref), ``τ = T r_ref/J(a)`` (= G γ r_ref),
``σ_cr = π² E I(a_ref)/(a_ref (K l)²)`` and ``N_c/N_cr = −σ_N/σ_cr``. With ``a_ref = a`` (every
check of a finished frame) these are exactly the formulas above.

Everything is complex-safe (no ``abs``; ``|x|`` as ``√(x² + ε²)``, branches on real parts), so the
optimizer differentiates it by complex step.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import KernelError
from .analysis import bar_dofs, element_matrices, solve_frame

__all__ = ["StressState", "end_forces_local", "stress_state", "combined_stress",
           "yield_factors", "member_buckling_factors", "section_moduli", "AMP_CAP"]

#: beyond this compression ratio N_c/N_cr the optimizer's amplification continues as its
#: quadratic Taylor polynomial (finite and monotonic in infeasible iterates); checks use the
#: exact 1/(1 − φ), infinite at φ ≥ 1
AMP_CAP = 0.9


def section_moduli(area):
    """(d, W, W_t) of circular solid bars of ``area``: W = π d³/32, W_t = π d³/16."""
    d = np.sqrt(4 * np.asarray(area) / np.pi)
    return d, np.pi * d**3 / 32, np.pi * d**3 / 16


def end_forces_local(Pi, Pj, area, ue, E: float, G: float):
    """Local end forces (b, 12) = T (a K1 + a² K2) u_e of bars Pi -> Pj (complex-safe in every
    argument). Columns 0-5 at end i, 6-11 at end j: N-direction, Vy, Vz, T, My, Mz."""
    K1, K2, L, T = element_matrices(Pi, Pj, E, G)
    a = area
    Ke = a[:, None, None] * K1 + (a**2)[:, None, None] * K2
    fe = np.einsum("bij,bj->bi", Ke, ue)
    return np.einsum("bij,bj->bi", T, fe), L


def _sabs(x, eps):
    return np.sqrt(x * x + eps * eps)


def _amplification(phi, cap: float | None):
    """1/(1 − φ) for φ < 1 (inf beyond) or, with ``cap``, its quadratic Taylor continuation
    past φ = cap (C¹, finite, increasing)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        exact = 1.0 / (1.0 - phi)
    if cap is None:
        return np.where(np.real(phi) < 1.0, exact, np.inf)
    a0 = 1.0 / (1.0 - cap)
    t = phi - cap
    ext = a0 + a0**2 * t + a0**3 * t * t
    return np.where(np.real(phi) <= cap, exact, ext)


@dataclasses.dataclass
class StressState:
    """Per-bar stresses (Pa). Ends: column 0 = end i, 1 = end j.

    sigma_N: (b,) signed axial stress N/A (tension positive); sigma_M: (b, 2) bending stress
    √(My² + Mz²)/W before amplification; tau: (b, 2) shear stress (torsion, + 4V/3A with
    ``shear``); sigma_cr: (b,) Euler stress π²EI/(A(Kl)²); phi: (b,) N_c/N_cr (0 in tension);
    amp: (b,) 1/(1 − φ); sigma: (b, 2) outer-fibre normal stress |σ_N| + amp σ_M;
    von_mises: (b, 2) √(σ² + 3τ²)."""

    sigma_N: np.ndarray
    sigma_M: np.ndarray
    tau: np.ndarray
    sigma_cr: np.ndarray
    phi: np.ndarray
    amp: np.ndarray
    sigma: np.ndarray
    von_mises: np.ndarray


def stress_state(fl, area, a_ref, L, E: float, K: float = 1.2, *, shear: bool = False,
                 eps: float = 0.0, amp_cap: float | None = None) -> StressState:
    """Combined stresses from local end forces ``fl`` (b, 12) of bars of analysed ``area``
    (b,), reference area ``a_ref`` (b,) and length ``L`` (b,) (see the module docstring).

    ``eps`` (Pa) smooths |σ_N|, the moment magnitude and max(0, −σ_N) as √(x² + ε²) (the
    optimizer: differentiable everywhere; 0: exact); ``amp_cap`` see :func:`_amplification`."""
    a = area
    I = a * a / (4 * np.pi)
    J = 2 * I
    r_ref = np.sqrt(a_ref / np.pi)
    sN = fl[:, 6] / a
    c = (r_ref / I)[:, None]
    m2 = np.stack([fl[:, 4] ** 2 + fl[:, 5] ** 2, fl[:, 10] ** 2 + fl[:, 11] ** 2], 1)
    sM = np.sqrt(m2 * c * c + eps * eps)
    tau = np.stack([_sabs(fl[:, 3], 0.0), _sabs(fl[:, 9], 0.0)], 1) * (r_ref / J)[:, None]
    if shear:
        v = np.stack([np.sqrt(fl[:, 1] ** 2 + fl[:, 2] ** 2),
                      np.sqrt(fl[:, 7] ** 2 + fl[:, 8] ** 2)], 1)
        tau = tau + 4 * v / (3 * a[:, None])
    scr = np.pi**2 * E * (a_ref / (4 * np.pi)) / (K * L) ** 2
    comp = 0.5 * (-sN + _sabs(sN, eps))  # max(0, −σ_N)
    phi = comp / scr
    amp = _amplification(phi, amp_cap)
    sig = _sabs(sN, eps)[:, None] + amp[:, None] * sM
    vm = np.sqrt(sig * sig + 3 * tau * tau)
    return StressState(sN, sM, tau, scr, phi, amp, sig, vm)


def combined_stress(frame, sol, nodes=None, a_ref=None, K: float = 1.2, *,
                    shear: bool = False, scale: float = 1.0) -> StressState:
    """:func:`stress_state` of a solved frame (``sol`` from :func:`analysis.solve_frame` at
    ``nodes``, default the frame's), its load times ``scale``; ``a_ref`` defaults to the
    analysed areas."""
    P = frame.nodes if nodes is None else np.asarray(nodes, float)
    bars = frame.bars
    ue = sol.u[bar_dofs(bars)] * scale
    fl, L = end_forces_local(P[bars[:, 0]], P[bars[:, 1]], sol.area, ue, frame.material["E"],
                             frame.material["G"])
    ar = sol.area if a_ref is None else np.asarray(a_ref, float)
    return stress_state(fl, sol.area, ar, L, frame.material["E"], K, shear=shear)


def yield_factors(st: StressState, sigma_yield: float, iters: int = 100) -> np.ndarray:
    """(b, 2) load factor λ at which each bar end reaches σ_vm = σ_yield, the amplification
    growing with the load: (λ|σ_N| + λ σ_M/(1 − λφ))² + 3(λτ)² = σ_y², solved by bisection on
    [0, min(σ_y/σ_vm,lin, 1/φ)) (monotonic there); an end without moment yields at
    σ_y/σ_vm (no amplification); inf for an unstressed end."""
    sN = np.abs(st.sigma_N)[:, None] * np.ones((1, 2))
    sM, tau = st.sigma_M, st.tau
    phi = st.phi[:, None] * np.ones((1, 2))
    lin = np.sqrt((sN + sM) ** 2 + 3 * tau**2)
    with np.errstate(divide="ignore"):
        hi = np.where(lin > 0, sigma_yield / np.where(lin > 0, lin, 1.0), np.inf)
        hi = np.minimum(hi, np.where(phi > 0, 1.0 / np.where(phi > 0, phi, 1.0), np.inf))
    out = hi.copy()
    fin = np.isfinite(hi)
    lo = np.zeros_like(hi)
    up = np.where(fin, hi, 0.0)

    def f(lam):
        with np.errstate(divide="ignore", invalid="ignore"):
            s = lam * sN + lam * sM / (1.0 - lam * phi)
        s = np.where(lam * phi < 1.0, s, np.inf)
        return s * s + 3 * (lam * tau) ** 2 - sigma_yield**2

    for _ in range(iters):
        mid = 0.5 * (lo + up)
        pos = f(mid) > 0
        up = np.where(pos, mid, up)
        lo = np.where(pos, lo, mid)
    out[fin] = (0.5 * (lo + up))[fin]
    # no moment to amplify: first yield is the linear one, even beyond the Euler load (the
    # member-buckling factor reports that); otherwise the amplified moment makes the end yield
    # before N reaches N_cr
    with np.errstate(divide="ignore"):
        plain = np.where(lin > 0, sigma_yield / np.where(lin > 0, lin, 1.0), np.inf)
    return np.where(sM > 0, out, plain)


def member_buckling_factors(st: StressState) -> np.ndarray:
    """(b,) load factor of Euler member buckling, σ_cr/σ_c (inf in tension)."""
    comp = np.maximum(-np.real(st.sigma_N), 0.0)
    with np.errstate(divide="ignore"):
        return np.where(comp > 0, np.real(st.sigma_cr) / np.where(comp > 0, comp, 1.0), np.inf)


# ---------------------------------------------------------------------------------------------
# the optimizer's per-bar strength rows and their partial derivatives
H_CS = 1e-30


def bar_rows(Pi, Pj, area, a_ref, ue, E: float, G: float, K: float, sigma_yield: float, *,
             eps: float | None = None, amp_cap: float | None = AMP_CAP):
    """(b, 3) strength rows per bar, feasible ≤ 0 after subtracting 1 from the first two:
    ``[σ_vm,i/σ_y, σ_vm,j/σ_y, (−σ_N − σ_cr)/σ_y]`` (von Mises at both ends with the amplified
    moment; Euler member buckling) at end displacements ``ue`` (b, 12). Complex-safe in every
    array argument; ``eps`` defaults to 1e-6 σ_y (smooth |·|)."""
    fl, L = end_forces_local(Pi, Pj, area, ue, E, G)
    return _rows_from_forces(fl, area, a_ref, L, E, K, sigma_yield, eps, amp_cap)


def _rows_from_forces(fl, area, a_ref, L, E, K, sy, eps, amp_cap):
    eps = 1e-6 * sy if eps is None else eps
    st = stress_state(fl, area, a_ref, L, E, K, eps=eps, amp_cap=amp_cap)
    return np.stack([st.von_mises[:, 0] / sy, st.von_mises[:, 1] / sy,
                     (-st.sigma_N - st.sigma_cr) / sy], axis=1)


def bar_rows_derivatives(Pi, Pj, area, a_ref, ue, E: float, G: float, K: float,
                         sigma_yield: float, *, eps: float | None = None,
                         amp_cap: float | None = AMP_CAP):
    """Rows (b, 3) and their partial derivatives by complex step: wrt the end positions
    dPi, dPj (b, 3, 3) [row, coordinate], the analysed area dA (b, 3) and the end displacements
    dU (b, 3, 12), each with the other arguments fixed."""
    Pi, Pj = np.asarray(Pi, float), np.asarray(Pj, float)
    area, ue = np.asarray(area, float), np.asarray(ue, float)
    K1, K2, L, T = element_matrices(Pi, Pj, E, G)
    Tl = np.einsum("bij,bjk->bik", T, area[:, None, None] * K1 + (area**2)[:, None, None] * K2)
    fl = np.einsum("bij,bj->bi", Tl, ue)
    q = _rows_from_forces(fl, area, a_ref, L, E, K, sigma_yield, eps, amp_cap)
    b = len(area)
    dPi = np.zeros((b, 3, 3))
    dPj = np.zeros((b, 3, 3))
    for c in range(6):
        Pic, Pjc = Pi.astype(complex), Pj.astype(complex)
        (Pic if c < 3 else Pjc)[:, c % 3] += 1j * H_CS
        qc = bar_rows(Pic, Pjc, area, a_ref, ue, E, G, K, sigma_yield, eps=eps,
                      amp_cap=amp_cap)
        (dPi if c < 3 else dPj)[:, :, c % 3] = qc.imag / H_CS
    qa = bar_rows(Pi, Pj, area + 1j * H_CS, a_ref, ue, E, G, K, sigma_yield, eps=eps,
                  amp_cap=amp_cap)
    dA = qa.imag / H_CS
    dF = np.zeros((b, 3, 12))
    for c in range(12):
        flc = fl.astype(complex)
        flc[:, c] += 1j * H_CS
        dF[:, :, c] = _rows_from_forces(flc, area, a_ref, L, E, K, sigma_yield, eps,
                                        amp_cap).imag / H_CS
    dU = np.einsum("brc,bcj->brj", dF, Tl)
    return q, dPi, dPj, dA, dU


def coloured(frame):
    """``frame`` with ``attrs['bar_values']`` = each bar's von Mises stress ratio (worst end,
    bending, torsion and amplification included; the criterion the checks use) for pictures,
    or the frame as given when it cannot be analysed (a mechanism)."""
    try:
        st = combined_stress(frame, solve_frame(frame))
    except KernelError:
        return frame
    ratio = st.von_mises.max(axis=1) / frame.material["sigma_yield"]
    return frame.replace(attrs={**frame.attrs, "bar_values": ratio,
                                "bar_values_name": "stress ratio (von Mises, combined)"})
