"""Heat-method geodesic distance (Crane, Weischedel, Wardetzky 2013), factor once, query many.

1. Heat flow: ``(M + t L) u = δ_γ`` (``L`` PSD cotan Laplacian, ``M`` lumped mass), one
   backward-Euler step of length ``t = t_factor · h²`` (``h`` the mean edge length).
2. ``X = −∇u / |∇u|`` per face.
3. Poisson: ``L φ = −D X`` (``D`` the weak divergence, equal to the paper's ``∇·X``), then
   ``φ`` is shifted so that its minimum over the source vertices is 0.

Boundary conditions of the heat step (meshes with boundary): ``"average"`` (default, the
paper's recommendation and what geometry-central/potpourri3d do) averages the Neumann solution
(natural conditions) and the Dirichlet solution (``u = 0`` on the boundary); ``"neumann"`` and
``"dirichlet"`` use one of them. Closed meshes only need the Neumann factor. The Poisson step
always uses natural conditions (one pinned vertex per connected component).

All factorizations (``M + tL``, its interior restriction, ``L``) are computed once in
:class:`HeatGeodesic` and reused for every source set; several source sets are solved as one
multi-column right-hand side.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from fabflow.nodes.geometry import operators as op

from .laplace import DirichletSolver, factorize_spd

__all__ = ["HeatGeodesic", "heat_geodesic"]


class HeatGeodesic:
    """Prefactored heat-method solver on one mesh.

    V, F: the mesh. t_factor: heat time as a multiple of the mean edge length squared.
    boundary: ``"average"``, ``"neumann"`` or ``"dirichlet"`` heat-step conditions.
    mass: lumped mass kind, ``"barycentric"`` (as geometry-central) or ``"voronoi"``.
    """

    def __init__(self, V, F, t_factor: float = 1.0, boundary: str = "average",
                 mass: str = "barycentric") -> None:
        if boundary not in ("average", "neumann", "dirichlet"):
            raise ValueError(f"boundary must be average, neumann or dirichlet, got {boundary!r}")
        self.V, self.F = op.as_arrays(V, F)
        n = self.V.shape[0]
        self.n = n
        cot, self.n_clamped = op.cotangents_with_count(self.V, self.F)
        self.G = op.face_gradient(self.V, self.F)
        self.D = op.divergence(self.V, self.F)
        self.L = op.laplacian_from_cotangents(cot, self.F, n)
        self.M = op.mass_matrix(self.V, self.F, mass).tocsr()
        self.h = op.mean_edge_length(self.V, self.F)
        self.t = float(t_factor) * self.h ** 2
        A = (self.M + self.t * self.L).tocsr()
        loops = op.boundary_loops(self.F)
        bnd = np.unique(np.concatenate(loops)) if loops else np.zeros(0, np.int64)
        self.boundary_vertices = bnd
        self.boundary = boundary if bnd.size else "neumann"
        # unreferenced vertices have zero mass and no Laplacian row: give them a unit diagonal
        empty = np.flatnonzero(self.M.diagonal() <= 0)
        if empty.size:
            A = (A + sp.csr_matrix((np.ones(empty.size), (empty, empty)), shape=(n, n))).tocsr()
        self._heat_n = factorize_spd(A) if self.boundary in ("average", "neumann") else None
        if self.boundary in ("average", "dirichlet"):
            self._heat_d = DirichletSolver(A, bnd, pin=False)
        else:
            self._heat_d = None
        self._poisson = DirichletSolver(self.L, np.zeros(0, np.int64))
        self.last_flat_faces = 0

    def heat(self, delta: np.ndarray) -> np.ndarray:
        """Heat step for right-hand side(s) ``delta`` (n,) or (n, r)."""
        if self.boundary == "neumann":
            return self._heat_n(delta)
        ud = self._heat_d.solve(rhs=delta)
        if self.boundary == "dirichlet":
            return ud
        return 0.5 * (self._heat_n(delta) + ud)

    def distances(self, source_sets) -> np.ndarray:
        """Distance fields (n, k) for k source sets (each a sequence of vertex ids)."""
        sets = [np.unique(np.asarray(s, dtype=np.int64).reshape(-1)) for s in source_sets]
        k = len(sets)
        n, m = self.n, self.F.shape[0]
        for s in sets:
            if s.size == 0:
                raise ValueError("a source set is empty")
            if s[0] < 0 or s[-1] >= n:
                raise ValueError(f"source vertex ids must lie in [0, {n})")
        delta = np.zeros((n, k))
        for j, s in enumerate(sets):
            delta[s, j] = 1.0
        u = self.heat(delta)  # (n, k)
        g = (self.G @ u).reshape(3, m, k)  # (3, m, k)
        nrm = np.sqrt((g * g).sum(axis=0))
        # faces where the heat underflowed to exactly 0 (very fine meshes far from the source,
        # or components without a source): their direction is unknown and set to zero
        self.last_flat_faces = int((nrm == 0).sum(axis=0).max()) if k else 0
        with np.errstate(divide="ignore", invalid="ignore"):
            X = np.where(nrm > 0, -g / nrm, 0.0)
        div = self.D @ X.reshape(3 * m, k)
        phi = self._poisson.solve(rhs=-div)
        for j, s in enumerate(sets):
            phi[:, j] -= phi[s, j].min()
        return phi

    def distance(self, source_vertex_ids) -> np.ndarray:
        """Distance field (n,) from one source set (vertex ids)."""
        return self.distances([source_vertex_ids])[:, 0]

    def nearest(self, source_sets) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(each (n, k), nearest distance (n,), label (n,) = index of the nearest set)``."""
        d = self.distances(source_sets)
        lab = np.argmin(d, axis=1)
        return d, d[np.arange(self.n), lab], lab


def heat_geodesic(V, F, sources, t_factor: float = 1.0, boundary: str = "average") -> np.ndarray:
    """One-shot heat-method distance (n,) from the vertex ids ``sources``."""
    return HeatGeodesic(V, F, t_factor, boundary).distance(sources)
