"""Global elastic stability of a frame: geometric stiffness and the linear buckling factor.

The geometric stiffness of a bar with axial force N (tension positive) is the standard
consistent 12x12 matrix of a 3D Euler-Bernoulli beam (cubic Hermite shape functions, e.g.
McGuire, Gallagher & Ziemian, *Matrix Structural Analysis*, 2nd ed., §9.3, without the
higher-order moment terms), ``k_g = N/l · [...]``:

- bending in each local plane (v, θz) and (w, θy): ``6/5, ±l/10, 2l²/15, −l²/30`` with the signs
  of the elastic stiffness' ``6EI/l²`` terms;
- torsion (Wagner term): ``N I_p/(A l)`` on the twist DOFs, ``I_p/A = a/(2π)`` for a circular bar;
- no axial terms (the ``½u'²`` part of the axial strain is dropped, as usual).

Buckling: the lowest positive λ of ``(K + λ K_g) φ = 0`` on the free DOFs, K_g from the bar
forces at the design load: the load factor at which the whole frame loses stability (the
design load times λ). Written as ``−K_g φ = μ K φ`` with K positive definite, μ = 1/λ is the
LARGEST eigenvalue (shift-invert about λ = 0: ARPACK with K⁻¹ as the inverse operator, or a
dense solve for small frames); a frame whose bars are all in tension has μ ≤ 0: λ = inf.

Everything is complex-safe in the node positions (the optimizer differentiates by complex step).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fabflow.nodes.errors import KernelError

from .analysis import assemble, bar_dofs, bar_frames, element_matrices, solve_frame
from .strength import end_forces_local
from .types import Frame

__all__ = ["geometric_matrices", "axial_forces", "GlobalBuckling", "buckling_eigen",
           "global_buckling", "interface_stiffness", "DENSE_BELOW"]

#: free-DOF count below which the eigenproblem is solved densely (exact, no ARPACK tolerance)
DENSE_BELOW = 200


def geometric_matrices(Pi, Pj, area):
    """Global geometric stiffness per unit axial force, G (b, 12, 12): K_g,e = N_e G_e."""
    L, R = bar_frames(Pi, Pj)
    b = L.shape[0]
    dt = np.result_type(Pi.dtype, np.asarray(area).dtype, float)
    g = np.zeros((b, 12, 12), dtype=dt)
    a = 6.0 / (5.0 * L)
    c = 1.0 / 10.0 + 0 * L
    d = 2.0 * L / 15.0
    e = -L / 30.0
    for (r, s), v in {(1, 1): a, (7, 7): a, (1, 7): -a, (1, 5): c, (1, 11): c,
                      (5, 7): -c, (7, 11): -c, (5, 5): d, (11, 11): d, (5, 11): e,
                      (2, 2): a, (8, 8): a, (2, 8): -a, (2, 4): -c, (2, 10): -c,
                      (4, 8): c, (8, 10): c, (4, 4): d, (10, 10): d, (4, 10): e}.items():
        g[:, r, s] = v
        g[:, s, r] = v
    ip = np.asarray(area) / (2 * np.pi) / L  # I_p/(A l)
    g[:, 3, 3] = g[:, 9, 9] = ip
    g[:, 3, 9] = g[:, 9, 3] = -ip
    T = np.zeros((b, 12, 12), dtype=R.dtype)
    for blk in range(4):
        T[:, 3 * blk:3 * blk + 3, 3 * blk:3 * blk + 3] = R
    return np.swapaxes(T, 1, 2) @ g @ T


def axial_forces(frame: Frame, sol, nodes=None) -> np.ndarray:
    """(b,) bar axial forces N (tension positive) of a solution of ``frame`` at ``nodes``."""
    P = frame.nodes if nodes is None else np.asarray(nodes, float)
    bars = frame.bars
    fl, _ = end_forces_local(P[bars[:, 0]], P[bars[:, 1]], sol.area, sol.u[bar_dofs(bars)],
                             frame.material["E"], frame.material["G"])
    return fl[:, 6]


@dataclasses.dataclass
class GlobalBuckling:
    """factor: λ (inf when no compression can make the frame unstable); mu: 1/λ (≤ 0: none);
    mode: (k, 6) buckling mode (K-normalized, φᵀKφ = 1; zeros for "none");
    n_free: free DOFs; method: "dense", "arpack" or "none" (no axial force)."""

    factor: float
    mu: float
    mode: np.ndarray
    n_free: int
    method: str


def buckling_eigen(K: sp.spmatrix, Kg: sp.spmatrix, free: np.ndarray, lu=None,
                   dense_below: int = DENSE_BELOW) -> tuple[float, np.ndarray, str]:
    """Largest μ of ``−K_g φ = μ K φ`` on the free DOFs and its K-normalized φ (full length)."""
    Kff = K[free][:, free]
    A = -(Kg[free][:, free])
    nf = int(free.sum())
    if nf == 0:
        raise KernelError("the frame has no free degrees of freedom: nothing can buckle")
    a_max = float(abs(A).max()) if A.nnz else 0.0
    if a_max <= 1e-14 * float(abs(Kff).max()):
        # no axial force in any bar (e.g. a flat grid loaded out of its plane: first-order
        # bending only): K_g = 0, nothing can buckle; ARPACK would fail on the zero operator
        return 0.0, np.zeros(len(free)), "none"
    if nf < dense_below:
        w, V = sla.eigh(A.toarray(), Kff.toarray(), subset_by_index=[nf - 1, nf - 1])
        mu, ph, method = float(w[-1]), V[:, -1], "dense"
    else:
        if lu is None:
            lu = spla.splu(Kff.tocsc())
        Minv = spla.LinearOperator((nf, nf), matvec=lambda x: lu.solve(np.asarray(x, float)),
                                   dtype=float)
        try:
            # a fixed start vector: ARPACK's default start is random on every call (SciPy
            # 1.17), which made the figures differ in their last digits from run to run
            v0 = np.random.default_rng(0).uniform(-1.0, 1.0, nf)
            w, V = spla.eigsh(A.tocsr(), k=min(4, nf - 1), M=Kff.tocsr(), Minv=Minv,
                              which="LA", tol=1e-12, maxiter=20 * nf, v0=v0)
        except spla.ArpackNoConvergence as e:  # pragma: no cover - rare
            raise KernelError(f"the global buckling eigenproblem did not converge ({e}); "
                              f"report the frame") from None
        except spla.ArpackError as e:  # pragma: no cover - guarded above
            raise KernelError(f"the global buckling eigenproblem failed ({e}) on {nf} free "
                              f"DOFs with max |K_g| = {a_max:.3g}; report the frame") from None
        i = int(np.argmax(w))
        mu, ph, method = float(w[i]), V[:, i], "arpack"
    ph = ph / np.sqrt(ph @ (Kff @ ph))
    full = np.zeros(len(free))
    full[free] = ph
    return mu, full, method


def interface_stiffness(frame: Frame) -> sp.csr_matrix | None:
    """The neighbours' condensed stiffness S at a unit's cut DOFs (units from
    ``frame.unit_loads``: ``attrs['interface_dofs']``, ``attrs['interface_stiffness']``) as a
    (6k, 6k) matrix, or None for a frame that is not such a unit."""
    D = np.asarray(frame.attrs.get("interface_dofs", []), np.int64).reshape(-1)
    if not D.size or "interface_stiffness" not in frame.attrs:
        return None
    S = np.asarray(frame.attrs["interface_stiffness"], float)
    n = 6 * frame.n_nodes
    if S.shape != (D.size, D.size) or D.min() < 0 or D.max() >= n:
        raise KernelError(f"attrs['interface_stiffness'] is {S.shape} for {D.size} interface "
                          f"DOFs (0..{n - 1}): take the units from frame.unit_loads")
    r, c = np.meshgrid(D, D, indexing="ij")
    return sp.coo_matrix((S.ravel(), (r.ravel(), c.ravel())), shape=(n, n)).tocsr()


def global_buckling(frame: Frame, nodes: np.ndarray | None = None,
                    area: np.ndarray | None = None, loads: np.ndarray | None = None,
                    sol=None, dense_below: int = DENSE_BELOW,
                    interface: bool = True) -> GlobalBuckling:
    """Linear (eigenvalue) buckling factor of the whole frame under its loads (or ``loads``).

    A unit from ``frame.unit_loads`` is analysed with its neighbours' forces frozen at the
    cuts; alone, its cut edges would be free to buckle (a stool unit's top corners did, at
    λ ≈ 0.5 against 10.6 for the whole stool). With ``interface`` (default) the neighbours'
    condensed linear stiffness S is added to K at the cut DOFs, so the unit buckles as a part
    of the structure (the neighbours' own geometric softening is left out: close to the whole's
    λ when the rest is far from buckling)."""
    P = frame.nodes if nodes is None else np.asarray(nodes, float)
    if sol is None:
        sol = solve_frame(frame, nodes=P, area=area, loads=loads)
    N = axial_forces(frame, sol, P)
    bars = frame.bars
    G = geometric_matrices(P[bars[:, 0]], P[bars[:, 1]], sol.area)
    Kg = assemble(N[:, None, None] * G, bars, frame.n_nodes)
    S = interface_stiffness(frame) if interface else None
    K, lu = (sol.K, sol.lu) if S is None else (sol.K + S, None)
    mu, ph, method = buckling_eigen(K, Kg, sol.free, lu, dense_below)
    if not mu > 1e-12:  # λ above 1e12 × the design load: no compression that matters
        return GlobalBuckling(float("inf"), mu, np.zeros((frame.n_nodes, 6)),
                              int(sol.free.sum()), method)
    return GlobalBuckling(1.0 / mu, mu, ph.reshape(-1, 6), int(sol.free.sum()), method)


# ---------------------------------------------------------------------------------------------
# sensitivities of the buckling factor (the optimizer's global-buckling row)
H_CS = 1e-30


def _geometric_energy(Pi, Pj, area, ue, phe, E, G):
    fl, _ = end_forces_local(Pi, Pj, area, ue, E, G)
    Gm = geometric_matrices(Pi, Pj, area)
    w = np.einsum("bi,bij,bj->b", phe, Gm, phe)
    return fl[:, 6] * w, w


def geometric_energy_derivatives(Pi, Pj, area, ue, phe, E: float, G: float):
    """Per bar s_b = N_b φ_eᵀ G_b φ_e (so φᵀ K_g φ = Σ s_b) and its partial derivatives at
    fixed u and φ by complex step: dPi, dPj (b, 3), dA (b,); plus w_b = φ_eᵀ G_b φ_e and
    dN/du_e (b, 12) (N_b is linear in u_e) for the adjoint of the dependence through u."""
    Pi, Pj = np.asarray(Pi, float), np.asarray(Pj, float)
    s, w = _geometric_energy(Pi, Pj, area, ue, phe, E, G)
    b = len(area)
    dPi, dPj = np.zeros((b, 3)), np.zeros((b, 3))
    for c in range(6):
        Pic, Pjc = Pi.astype(complex), Pj.astype(complex)
        (Pic if c < 3 else Pjc)[:, c % 3] += 1j * H_CS
        (dPi if c < 3 else dPj)[:, c % 3] = _geometric_energy(Pic, Pjc, area, ue, phe, E,
                                                              G)[0].imag / H_CS
    dA = _geometric_energy(Pi, Pj, area + 1j * H_CS, ue, phe, E, G)[0].imag / H_CS
    K1, K2, _, T = element_matrices(Pi, Pj, E, G)
    Ke = area[:, None, None] * K1 + (area**2)[:, None, None] * K2
    dN = np.einsum("bj,bjk->bk", T[:, 6, :], Ke)
    return s, w, dPi, dPj, dA, dN
