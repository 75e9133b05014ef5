"""Linear static solve of the facet shell: supports check, factorization, reactions."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fabflow.nodes.errors import KernelError

from .assemble import assemble_stiffness, check_mesh, connected_components
from .supports import rigid_body_problems

__all__ = ["Solution", "solve_linear", "check_supports", "self_weight_loads", "vertex_order",
           "free_dof_order"]


@dataclasses.dataclass
class Solution:
    """Raw solver output: per case displacements/rotations and reactions (C, n, 6)."""

    U: np.ndarray
    reactions: np.ndarray
    applied: np.ndarray
    R: np.ndarray            # face frames (m, 3, 3)
    area: np.ndarray         # face areas (m,)
    fixed: np.ndarray        # (n, 6) bool, as used (unreferenced vertices added)
    timings: dict
    warnings: list


def check_supports(V: np.ndarray, F: np.ndarray, fixed: np.ndarray) -> None:
    """Raise KernelError when some face-connected part can still move as a rigid body."""
    k, lab = connected_components(V.shape[0], F)
    msgs = []
    for c in range(k):
        ids = np.nonzero(lab == c)[0]
        probs = rigid_body_problems(V, fixed, ids)
        if probs:
            where = "" if k == 1 else f" (part {c} of {k}: vertices {ids[0]}…, {len(ids)} in all)"
            msgs.append(f"the structure{where} can still " + ", ".join(probs))
    if msgs:
        raise KernelError("not enough supports: " + "; ".join(msgs)
                          + ". Add supports (fem.supports) that stop these motions.")


def self_weight_loads(V: np.ndarray, F: np.ndarray, area: np.ndarray, density: float,
                      t, grav: np.ndarray) -> np.ndarray:
    """Lumped nodal self-weight forces (n, 3) for the acceleration vector ``grav``."""
    t = np.broadcast_to(np.asarray(t, float), area.shape)
    mass = density * t * area / 3.0
    f = np.zeros((V.shape[0], 3))
    for k in range(3):
        np.add.at(f, F[:, k], np.outer(mass, grav))
    return f


def vertex_order(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Fill-reducing vertex order: SuperLU's minimum degree on the vertex graph (Laplacian + I).

    The 6 DOFs of a vertex are indistinguishable in the stiffness graph, so ordering vertices
    is as good as ordering DOFs and 36× cheaper to compute.
    """
    n = V.shape[0]
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                      shape=(n, n)).tocsr()
    A.data[:] = 1.0
    L = (sp.diags(np.asarray(A.sum(axis=1)).ravel() + 1.0) - A).tocsc()
    lu = spla.splu(L, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    return np.argsort(lu.perm_c)


def free_dof_order(V: np.ndarray, F: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Permutation of the free DOFs (indices into the free-DOF vector) in vertex order."""
    n = V.shape[0]
    order = vertex_order(V, F)
    dof = (6 * order[:, None] + np.arange(6)).ravel()
    index = -np.ones(6 * n, np.int64)
    index[np.nonzero(free)[0]] = np.arange(int(free.sum()))
    p = index[dof]
    return p[p >= 0]


def solve_linear(V: np.ndarray, F: np.ndarray, *, E: float, nu: float, t, density: float,
                 fixed: np.ndarray, cases: list[tuple[np.ndarray, np.ndarray]],
                 drill: float = 1e-3, membrane: str = "cst", allow_nonmanifold: bool = False,
                 progress=None, names: list[str] | None = None) -> Solution:
    """Solve K u = f for every load case ``(nodal (n, 6), gravity (3,))`` with u = 0 on ``fixed``.

    One sparse LU factorization (SuperLU, vertex minimum-degree order, diagonal pivots) serves
    all cases.
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    n = V.shape[0]
    warnings: list[str] = []
    tm = {}
    t0 = time.perf_counter()
    check_mesh(V, F, allow_nonmanifold=allow_nonmanifold)
    fixed = np.array(fixed, dtype=bool, copy=True).reshape(n, 6)
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    if (~used).any():
        fixed[~used] = True
        warnings.append(f"{int((~used).sum())} vertices belong to no face; they are held fixed")
    check_supports(V, F, fixed)
    K, _, R, area = assemble_stiffness(V, F, E, nu, t, drill, membrane)
    tm["assemble"] = time.perf_counter() - t0
    if progress:
        progress(0.3, "assembled")
    C = len(cases)
    Fext = np.zeros((C, n * 6))
    for c, (P, grav) in enumerate(cases):
        f = np.array(P, float).reshape(n, 6).copy()
        if np.any(grav):
            f[:, :3] += self_weight_loads(V, F, area, density, t, grav)
        Fext[c] = f.ravel()
    free = ~fixed.ravel()
    for c in range(C):
        tot = np.abs(Fext[c]).sum()
        on_fixed = np.abs(Fext[c, ~free]).sum()
        if tot > 0 and on_fixed > 1e-9 * tot:
            label = repr(names[c]) if names else str(c)
            warnings.append(f"load case {label}: {100 * on_fixed / tot:.3g} % of the applied load "
                            "acts on supported DOFs and goes straight into the reactions")
    U = np.zeros((C, 6 * n))
    t1 = time.perf_counter()
    nonzero = np.abs(Fext).max(axis=1) > 0
    if nonzero.any() and free.any():
        perm = free_dof_order(V, F, free)
        Kff = K[free][:, free][perm][:, perm].tocsc()
        try:
            # vertex-level minimum-degree order (computed on the 6× smaller vertex graph),
            # diagonal pivots only (K is SPD): partial pivoting would wreck the ordering
            # (drilling DOFs have small diagonals)
            lu = spla.splu(Kff, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
        except RuntimeError as exc:
            hint = ("drill is 0, so the in-plane rotation of coplanar facets is free: use a "
                    "small drill such as 1e-3" if drill <= 0 and membrane == "cst" else
                    "look for parts held only along a line of pins, or DOFs no element stiffens")
            raise KernelError("fem.shell: the stiffness matrix is singular although the supports "
                              f"stop all rigid motions: the model has a mechanism; {hint} "
                              f"({exc})") from None
        tm["factorize"] = time.perf_counter() - t1
        if progress:
            progress(0.7, "factorized")
        rhs = Fext[nonzero][:, free].T[perm]
        sol = lu.solve(np.ascontiguousarray(rhs)).reshape(rhs.shape)
        if not np.isfinite(sol).all():
            raise KernelError("fem.shell: the solve produced non-finite displacements; the mesh "
                              "has a mechanism or the material parameters are invalid")
        resid = np.abs(Kff @ sol - rhs).max() / max(np.abs(rhs).max(), 1e-300)
        if resid > 1e-6:
            warnings.append(f"linear solve residual {resid:.2e} is large; the model is badly "
                            "conditioned (check for near-mechanisms)")
        full = np.empty_like(sol)
        full[perm] = sol
        U[np.nonzero(nonzero)[0][:, None], np.nonzero(free)[0][None, :]] = full.T
    tm["solve"] = time.perf_counter() - t1
    reac = (K @ U.T).T - Fext
    reac[:, free] = 0.0
    return Solution(U=U.reshape(C, n, 6), reactions=reac.reshape(C, n, 6),
                    applied=Fext.reshape(C, n, 6), R=R, area=area, fixed=fixed, timings=tm,
                    warnings=warnings)


def resultant(X: np.ndarray, V: np.ndarray, about: np.ndarray | None = None) -> np.ndarray:
    """Force and moment resultant (6,) of nodal (n, 6) forces/moments about ``about``."""
    c = V.mean(0) if about is None else about
    f = X[:, :3].sum(0)
    m = X[:, 3:].sum(0) + np.cross(V - c, X[:, :3]).sum(0)
    return np.concatenate([f, m])


__all__.append("resultant")
