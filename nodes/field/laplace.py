"""Harmonic (Laplace) and Poisson scalar fields with Dirichlet values, factor once, solve many.

With the positive-semidefinite cotangent Laplacian ``L`` (see :mod:`.operators`):

* Laplace: ``L s = 0`` on free vertices, ``s = c`` on fixed vertices.
* Poisson: ``s`` minimizes ``∫|∇s − g|²`` for a per-face guidance field ``g`` (m, 3) with
  ``s = c`` on fixed vertices. Its normal equations are ``L s = Gᵀ A g = −D g`` (``D`` the weak
  divergence), i.e. ``Δs = ∇·g``, with natural (Neumann, ``∂s/∂n = g·n``) conditions elsewhere.

:class:`DirichletSolver` factors ``L_ff`` (``L`` restricted to the free vertices) once with
SuperLU in symmetric mode and solves any number of right-hand sides and fixed values. A
connected component without a fixed vertex (``L_ff`` would be singular) gets its first vertex
pinned to 0; ``solver.pinned`` lists those vertices so that callers can warn.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

from fabflow.nodes.geometry import operators as op

__all__ = ["DirichletSolver", "factorize_spd", "laplace_field", "poisson_field",
           "poisson_rhs", "PoissonSolver", "select_vertices", "resolve_constraints"]


def factorize_spd(A: sp.spmatrix):
    """Factor a sparse symmetric positive-definite matrix once; returns ``solve(b)``.

    SuperLU in symmetric mode (no pivoting, which an SPD matrix allows) with the
    MMD_AT_PLUS_A (minimum degree on A + Aᵀ) ordering, applied to the matrix pre-permuted by
    reverse Cuthill–McKee. Measured here: minimum degree gives 1.5–2x less fill and 2x faster
    solves than COLAMD, but its ordering time depends badly on the input numbering (135 s on a
    trimesh icosphere of 41k vertices, 0.75 s after RCM). ``solve`` accepts (k,) or (k, r)
    right-hand sides.
    """
    A = sp.csr_matrix(A)
    if A.shape[0] == 0:
        return lambda b: np.zeros_like(np.asarray(b, dtype=float))
    p = csgraph.reverse_cuthill_mckee(A, symmetric_mode=True).astype(np.int64)
    Ap = sp.csc_matrix(A[p][:, p])
    lu = spla.splu(Ap, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})

    def solve(b):
        b = np.asarray(b, dtype=np.float64)
        x = np.empty_like(b)
        x[p] = lu.solve(np.ascontiguousarray(b[p]) if b.ndim == 1 else np.asfortranarray(b[p]))
        return x

    solve.lu = lu
    solve.perm = p
    return solve


class DirichletSolver:
    """``L s = rhs`` with ``s[fixed] = values``: ``L_ff`` factored once, many solves.

    L: (n, n) symmetric positive-semidefinite sparse matrix (e.g. ``cotan_laplacian``).
    fixed_idx: vertex ids with Dirichlet values (duplicates allowed).
    pin: pin the first vertex of every connected component without a fixed vertex to 0
    (needed for a singular L; pass False for a definite matrix such as ``M + tL``).
    """

    def __init__(self, L: sp.spmatrix, fixed_idx, pin: bool = True) -> None:
        L = sp.csr_matrix(L)
        n = L.shape[0]
        fixed = np.unique(np.asarray(fixed_idx, dtype=np.int64).reshape(-1))
        if fixed.size and (fixed[0] < 0 or fixed[-1] >= n):
            raise ValueError(f"fixed vertex ids must lie in [0, {n}), got {fixed[0]}..{fixed[-1]}")
        if pin:
            ncomp, lab = csgraph.connected_components(L, directed=False)
            has = np.zeros(ncomp, dtype=bool)
            has[lab[fixed]] = True
            # first vertex of every component without a Dirichlet vertex
            first = np.full(ncomp, n, dtype=np.int64)
            np.minimum.at(first, lab, np.arange(n))
            pins = np.sort(first[~has])
        else:
            pins = np.zeros(0, np.int64)
        self.n = n
        self.user_fixed = fixed
        self.pinned = pins
        self.fixed = np.concatenate([fixed, pins])
        free = np.ones(n, dtype=bool)
        free[self.fixed] = False
        self.free = np.flatnonzero(free)
        Lf = L[self.free]
        self._Lfc = Lf[:, self.fixed].tocsr()
        self._solve = factorize_spd(Lf[:, self.free])

    def solve(self, values=None, rhs=None) -> np.ndarray:
        """Solution (n,) or (n, r) for fixed ``values`` (len(user_fixed),[r]) and ``rhs`` (n,[r]).

        ``values`` follow the order of ``self.user_fixed`` (sorted unique ids); pinned vertices
        are 0. Either may be omitted (zero).
        """
        k = self.user_fixed.size
        if values is None:
            shape_r = () if rhs is None or np.ndim(rhs) == 1 else (np.shape(rhs)[1],)
            values = np.zeros((k, *shape_r))
        values = np.asarray(values, dtype=np.float64)
        r_shape = values.shape[1:]
        if rhs is not None:
            rhs = np.asarray(rhs, dtype=np.float64)
            if rhs.shape[1:] != r_shape:
                if values.ndim == 1 and rhs.ndim == 2:
                    values = np.repeat(values[:, None], rhs.shape[1], axis=1)
                    r_shape = values.shape[1:]
                else:
                    raise ValueError("rhs and values have incompatible shapes")
        c = np.concatenate([values, np.zeros((self.pinned.size, *r_shape))])
        b = -(self._Lfc @ c)
        if rhs is not None:
            b = b + rhs[self.free]
        s = np.empty((self.n, *r_shape))
        s[self.fixed] = c
        s[self.free] = self._solve(b)
        return s


def _fixed_arrays(fixed_idx, fixed_vals):
    idx = np.asarray(fixed_idx, dtype=np.int64).reshape(-1)
    vals = np.broadcast_to(np.asarray(fixed_vals, dtype=np.float64), idx.shape).copy()
    # a vertex listed several times gets the mean of its values
    u, inv = np.unique(idx, return_inverse=True)
    sums = np.bincount(inv, weights=vals, minlength=u.size)
    cnt = np.bincount(inv, minlength=u.size)
    return u, sums / np.maximum(cnt, 1)


def laplace_field(V, F, fixed_idx, fixed_vals, L: sp.spmatrix | None = None) -> np.ndarray:
    """Harmonic scalar field (n,) with ``s[fixed_idx] = fixed_vals`` (values broadcast)."""
    V, F = op.as_arrays(V, F)
    L = op.cotan_laplacian(V, F) if L is None else L
    u, vals = _fixed_arrays(fixed_idx, fixed_vals)
    return DirichletSolver(L, u).solve(vals)


def poisson_rhs(V, F, g) -> np.ndarray:
    """Right-hand side ``Gᵀ A g = −D g`` (n,) of the Poisson problem for face field g (m, 3)."""
    V, F = op.as_arrays(V, F)
    g = np.asarray(g, dtype=np.float64).reshape(-1, 3)
    if g.shape[0] != F.shape[0]:
        raise ValueError(f"guidance field needs one vector per face ({F.shape[0]}), got {g.shape}")
    return -(op.divergence(V, F) @ g.T.reshape(-1))


class PoissonSolver:
    """Poisson fields ``min ∫|∇s − g|²`` on one mesh and one fixed set, many guidance fields.

    The Laplacian restricted to the free vertices is factored once; ``solve(g, fixed_vals)``
    costs one divergence product and one back-substitution. Without fixed vertices each
    component's first vertex is pinned to 0 (the solution is defined up to a constant).
    """

    def __init__(self, V, F, fixed_idx=()) -> None:
        self.V, self.F = op.as_arrays(V, F)
        self.D = op.divergence(self.V, self.F)
        L = -(self.D @ op.face_gradient(self.V, self.F))  # == cotan_laplacian, exactly matching D
        self.L = L.tocsr()
        self.fixed_idx = np.unique(np.asarray(fixed_idx, dtype=np.int64).reshape(-1))
        self.dirichlet = DirichletSolver(self.L, self.fixed_idx)

    @property
    def pinned(self) -> np.ndarray:
        return self.dirichlet.pinned

    def solve(self, g, fixed_vals=0.0) -> np.ndarray:
        """Field (n,) for guidance g (m, 3) and values at ``fixed_idx`` (scalar or array)."""
        g = np.asarray(g, dtype=np.float64).reshape(-1, 3)
        if g.shape[0] != self.F.shape[0]:
            raise ValueError(f"guidance needs one vector per face ({self.F.shape[0]}), "
                             f"got {g.shape[0]}")
        rhs = -(self.D @ g.T.reshape(-1))
        vals = np.broadcast_to(np.asarray(fixed_vals, float), self.fixed_idx.shape)
        return self.dirichlet.solve(vals, rhs)


def poisson_field(V, F, g, fixed_idx=(), fixed_vals=0.0) -> np.ndarray:
    """Minimizer (n,) of ``∫|∇s − g|²`` with ``s[fixed_idx] = fixed_vals``: ``Δs = ∇·g``.

    g: per-face guidance vectors (m, 3). fixed_idx empty: the solution is shifted so that the
    first vertex of each connected component is 0.
    """
    idx, vals = _fixed_arrays(fixed_idx, fixed_vals) if np.size(fixed_idx) else (
        np.zeros(0, np.int64), np.zeros(0))
    return PoissonSolver(V, F, idx).solve(g, vals)


# --- Dirichlet constraints given flexibly (vertex ids, points, boundary segments, polylines) --

def _nearest(V: np.ndarray, pts) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial import cKDTree

    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    d, i = cKDTree(V).query(pts)
    return np.asarray(i, np.int64), np.asarray(d, float)


def _sample_polyline(pts: np.ndarray, step: float) -> np.ndarray:
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        t = np.linspace(0, 1, k + 1)[1:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out)


def select_vertices(V, F, spec, what: str = "constraint") -> tuple[np.ndarray, list[str]]:
    """Vertex ids described by ``spec``; returns ``(ids, notes)`` (notes: snapping warnings).

    spec is one of
      * a list of ints, or ``{"vertices": [...]}``;
      * ``{"points": [[x, y, z], ...]}``: each point snapped to its nearest vertex;
      * ``{"polyline": [[x, y, z], ...]}`` (or a bare list of points): the polyline sampled at
        half the mean edge length, each sample snapped to its nearest vertex;
      * ``{"boundary_segment": [p_start, p_end], "direction": "forward"|"backward"|"shortest"}``:
        the boundary-loop vertices from the boundary vertex nearest p_start to the one nearest
        p_end, along the loop orientation (default), against it, or the shorter way; equal
        end points select the whole loop.
    Raises ValueError with a readable message on malformed input.
    """
    V, F = op.as_arrays(V, F)
    n = V.shape[0]
    notes: list[str] = []
    h = op.mean_edge_length(V, F) or 1.0

    def check_far(d, label):
        far = d > 2.0 * h
        if far.any():
            notes.append(f"{what}: {int(far.sum())} {label} lie farther than 2 mean edge lengths "
                         f"from the mesh (max {d.max():.3g} m); snapped anyway")

    if isinstance(spec, dict):
        keys = set(spec) - {"value", "direction", "name"}
        if len(keys) != 1:
            raise ValueError(f"{what}: give exactly one of vertices, points, polyline, "
                             f"boundary_segment (got {sorted(keys) or 'none'})")
        key = keys.pop()
        data = spec[key]
    else:
        data = spec
        arr = np.asarray(data, dtype=object)
        key = "polyline" if arr.ndim == 2 and arr.shape[-1] == 3 else "vertices"
        if arr.ndim == 1 and len(arr) and isinstance(arr[0], (list, tuple)):
            key = "polyline"
    if key == "vertices":
        try:
            ids = np.asarray(data, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise ValueError(f"{what}: vertices must be a list of integer ids") from None
        if ids.size and (np.any(ids != np.round(ids)) or ids.min() < 0 or ids.max() >= n):
            raise ValueError(f"{what}: vertex ids must be integers in [0, {n})")
        return ids.astype(np.int64), notes
    if key in ("points", "polyline", "boundary_segment"):
        try:
            pts = np.asarray(data, dtype=np.float64).reshape(-1, 3)
        except (TypeError, ValueError):
            raise ValueError(f"{what}: {key} must be a list of [x, y, z] points") from None
        if pts.shape[0] == 0 or not np.isfinite(pts).all():
            raise ValueError(f"{what}: {key} needs at least one finite [x, y, z] point")
    else:
        raise ValueError(f"{what}: unknown key {key!r} (use vertices, points, polyline or "
                         f"boundary_segment)")
    if key == "points":
        ids, d = _nearest(V, pts)
        check_far(d, "points")
        return ids, notes
    if key == "polyline":
        samples = _sample_polyline(pts, 0.5 * h)
        ids, d = _nearest(V, samples)
        check_far(d, "polyline samples")
        _, first = np.unique(ids, return_index=True)
        return ids[np.sort(first)], notes
    # boundary segment
    if pts.shape[0] != 2:
        raise ValueError(f"{what}: boundary_segment needs two points [p_start, p_end]")
    loops = op.boundary_loops(F)
    if not loops:
        raise ValueError(f"{what}: boundary_segment on a mesh without boundary")
    allb = np.concatenate(loops)
    which = np.concatenate([np.full(len(lp), i) for i, lp in enumerate(loops)])
    pos = np.concatenate([np.arange(len(lp)) for lp in loops])
    j, d = _nearest(V[allb], pts)
    check_far(d, "boundary_segment end points")
    if which[j[0]] != which[j[1]]:
        raise ValueError(f"{what}: the two boundary_segment points are nearest to different "
                         f"boundary loops")
    loop = loops[which[j[0]]]
    a, b, L = pos[j[0]], pos[j[1]], len(loop)
    if a == b:
        return loop.copy(), notes
    fwd = np.arange(a, a + ((b - a) % L) + 1) % L
    bwd = np.arange(a, a - ((a - b) % L) - 1, -1) % L
    direction = spec.get("direction", "forward") if isinstance(spec, dict) else "forward"
    if direction == "forward":
        sel = fwd
    elif direction == "backward":
        sel = bwd
    elif direction == "shortest":
        lf = np.linalg.norm(np.diff(V[loop[fwd]], axis=0), axis=1).sum()
        lb = np.linalg.norm(np.diff(V[loop[bwd]], axis=0), axis=1).sum()
        sel = fwd if lf <= lb else bwd
    else:
        raise ValueError(f"{what}: direction must be forward, backward or shortest")
    return loop[sel], notes


def resolve_constraints(V, F, constraints) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Turn a list of constraint dicts (each with a ``value``) into ``(ids, values, notes)``.

    Each item: ``{"vertices" | "points" | "polyline" | "boundary_segment": ..., "value": v}``
    (see :func:`select_vertices`). A vertex named by several items gets the mean of their
    values (noted).
    """
    if isinstance(constraints, dict):
        constraints = [constraints]
    if not isinstance(constraints, (list, tuple)) or not constraints:
        raise ValueError("constraints: give a non-empty list of {<selector>: ..., value: v}")
    ids, vals, notes = [], [], []
    for k, c in enumerate(constraints):
        what = f"constraints[{k}]"
        if not isinstance(c, dict) or "value" not in c:
            raise ValueError(f"{what}: expected a mapping with a 'value' and one of vertices, "
                             f"points, polyline, boundary_segment")
        try:
            v = float(c["value"])
        except (TypeError, ValueError):
            raise ValueError(f"{what}: value must be a number, got {c['value']!r}") from None
        if not np.isfinite(v):
            raise ValueError(f"{what}: value must be finite")
        i, nt = select_vertices(V, F, c, what)
        if i.size == 0:
            raise ValueError(f"{what}: selects no vertex")
        ids.append(i)
        vals.append(np.full(i.size, v))
        notes += nt
    idx = np.concatenate(ids)
    val = np.concatenate(vals)
    u, inv = np.unique(idx, return_inverse=True)
    lo = np.full(u.size, np.inf)
    hi = np.full(u.size, -np.inf)
    np.minimum.at(lo, inv, val)
    np.maximum.at(hi, inv, val)
    clash = int(np.count_nonzero(hi > lo))
    if clash:
        notes.append(f"constraints: {clash} vertices have conflicting values; they get the mean")
    u, mean = _fixed_arrays(idx, val)
    return u, mean, notes
