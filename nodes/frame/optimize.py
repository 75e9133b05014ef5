"""Fabrication-aware shape and topology optimization of a frame with IPOPT (FrameForm II).

Design variables: node positions ``p`` (supports fixed) and, for straight bars only, areas
``a ∈ [0, a_max]``. IPOPT sees scaled variables ``z_p = (p − p⁰)/move_limit ∈ [−1, 1]`` and
``z_a = a/a_max ∈ [0, 1]``.

Equilibrium ``K(a, p) u = f`` is solved at every new design (cached on x); straight bars are
analysed with ``a + AREA_FLOOR·a_max`` so that a vanishing bar never makes K singular.
Derivatives: compliance ``dC/dx = −uᵀ (dK/dx) u``; stresses by adjoint solves
``K λ_b = ∂σ_b/∂u``, ``dσ_b/dx = ∂σ_b/∂x − λ_bᵀ (dK/dx) u``. ``dK_e/dp`` is taken per element
by complex step on :func:`analysis.element_matrices` (vectorized over bars, exact to round-off);
``dK_e/da = K1_e + 2 a K2_e``.

Objective (weights as in the thesis's Table 4.1):

- ``w_s_to_w · (ΣV/V⁰ + alpha · C/C⁰)`` (volume over all bars, compliance fᵀu);
- ``w_sparse · (1/|E_s|) Σ ((a/a_max)² + ε²)^(1/γ)`` (approximate L0; ε = 1e-3 keeps the
  gradient finite at a = 0);
- ``w_target · (1/k) Σ w_i (n_iᵀ(p_i − q_i))² / h²``: squared distance of node i to the tangent
  plane (q_i, n_i) at its nearest point on the target mesh, with weights
  ``w_i = 1/(1 + d⁰_i/h)`` decaying with the initial distance, h the mean initial bar length.
  The planes are a smooth local implicit approximation of the surface; they are recomputed
  between outer IPOPT runs (``outer_iterations``), not inside one (IPOPT needs a fixed
  objective); sharp features survive because each node keeps its own plane;
- regularity: ``w_reg_length · (1/b) Σ ½((|e| − |e⁰|)/|e⁰|)²`` over all bars,
  ``w_reg_sine · (1/t) Σ sin²(β − β⁰)`` and ``w_reg_cosine · (1/t) Σ (1 + cos β')^τ`` over
  consecutive chain segments (β the bending angle, β' = π − β the angle between the two
  segments at the node);
- artistic target ``−w_art · (1/k) Σ (φ(p_i) − φ(p⁰_i))`` with φ the artistic field s
  smoothed on the target by a Gaussian of width ``art_sigma`` (default h),
  ``φ(p) = Σ_j A_j G(p − x_j) s_j / Σ_j A_j G(p − x_j)``
  (x_j sampling the target's triangles, areas A_j; :class:`ArtPotential`): a node moves up
  ∇φ, which is non-zero only within a few σ of the letter's edges, so the letter gathers the
  bars near it and the rest stays regular (the former linear term with w(d) = 1/(1 + d)
  pulled every node towards the letter from everywhere and pinned 89 % of the wall's
  nodes at the move limit). ``art_mode: density`` instead asks a bar density for the letter
  (:class:`density.DensityTarget`), of the straight bars (``art_bars: straight``, what
  ``frame.letter_density`` measures) or of every bar (``all``: what a person sees of the
  rebar; counting the straight bars alone, the continuous bars of the S wall spread apart in
  the letter to make its straight bars longer, and the letter did not show at the bars' real
  width).

Move bounds: ``|p − p⁰| ≤ move_limit`` per coordinate; with ``surface_tol`` > 0 also
``|n_iᵀ(p_i − q_i)| ≤ surface_tol`` (the tangent planes of the target term, sparse linear rows),
so that with a generous move limit the nodes slide along the target surface.

Constraints: all rows of :class:`fabrication.FabConstraints` (same code as ``frame.check``;
crossing candidates are every pair that could come within reach inside the move limit, the reach
box centres are fixed at the initial frame). A candidate pair whose initial gap (distance less
the clearance) is at least 2√3·min(move_limit, ``crossing_near``) gets no row of its own: all
such far pairs share ONE Kreisselmeier-Steinhauser row ``KS_ρ(1 − dist/clear) ≤ 0`` (KS ≥ max,
so no far pair can cross either; its gradient in closed form,
:func:`fabrication.segment_distance_grad`). With a 5 cm move limit the letter wall had 70,602
crossing rows, 94 % of them more than 3.5 cm from touching, and IPOPT's sparse factorization of
that KKT system took ~60 s per iteration; with the KS row IPOPT's own work is ~0.2 s and a
whole iteration (analysis, adjoints, density term) ~1 s. With move_limit ≤
crossing_near (the 1 cm default) every candidate keeps its own row, as before. The split is
chosen again when it goes stale (``crossing_repartition``): when a pair of the KS row comes
within half the near gap, IPOPT is stopped, the pairs near at that iterate get rows of their
own and IPOPT continues warm (iterate, multipliers, barrier parameter) on the iterations left
(:func:`_crossing_rounds`; on the letter wall I the zigzag had pushed neighbouring
continuous bars, 3.8 cm apart at the start, into the one KS row, violated at every iterate
from the 52nd). With the split, IPOPT's L-BFGS gets a least initial curvature
(``crossing_lbfgs_min``, scaled variables) so that its steps stop spanning several cm of the
box; both together made I stop at IPOPT's acceptable level (265 iterations, was the
301 cap). Then the stress
bounds ``|σ| ≤ σ_y`` and buckling
``(−σ − σ_cr(l))/σ_y ≤ 0`` (σ the linearized axial stress, σ_cr with K = 1.2 and I at a_max).
Stress rows: exact per-bar rows ``−1 ≤ σ/σ_y ≤ 1`` and ``(−σ − σ_cr)/σ_y ≤ 0`` for the bars whose
initial ratio (yield or buckling) is at least ``stress_screen``, plus ONE Kreisselmeier-
Steinhauser row ``KS_ρ(all 3b stress rows) ≤ 0`` covering every bar (KS ≥ max, so it is
conservative by at most log(3b)/ρ; ρ = ``ks_rho``). The KS gradient costs one adjoint solve,
so the Jacobian stays cheap; per-bar rows cost one adjoint each. Stresses are evaluated at
``load_factor`` × the design load (``keep_collapse``: at least the initial collapse factor
+ ``collapse_margin``, so the collapse load cannot fall).
That is ``strength="axial"`` (the thesis's rows). The default ``strength="combined"``
(:mod:`strength`, :mod:`buckling`) has per critical bar three rows ≤ 0: von Mises at each end
/σ_y − 1 (|N|/A + the moment amplified by 1/(1 − N_c/N_cr) over W, torsion; the stresses of
the reference section a_ref with the analysed strains, like the axial σ) and Euler member
buckling; a KS row over all 3b; and with ``global_buckling`` one row ``lf/λ − 1 ≤ 0`` on the
global buckling factor λ at the design load (written ``lf·μ − 1``, μ = 1/λ the largest
eigenvalue of −K_g φ = μ K φ, smooth also for a tension-only frame; dμ = −μ φᵀdKφ − φᵀdK_gφ
with K_g depending on u through the bar forces: one more adjoint). The collapse factor that
``keep_collapse`` keeps is then the combined one.

Interface rows (units from ``frame.unit_loads``, which carry ``interface_dofs`` and the other
units' condensed stiffness ``interface_stiffness`` S): ``−tol ≤ (S (u_B − u⁰_B))_i / F_ref ≤
tol`` per free cut DOF, F_ref the largest interface force (moment rows: moment), tol =
``interface_tol``. Frozen interface forces are right only while the cut nodes move as before;
these rows bound the force the neighbours would answer a different motion with, so the
reassembled structure keeps the bar forces each unit was optimized for (one adjoint per row).

Free topology runs in two stages by default (``staged``): IPOPT on the straight bars' areas
alone at the initial geometry, the bars below ``area_threshold`` removed (strength restored,
see :func:`_restore_strength`), then IPOPT on the node positions of the kept bars (fixed
topology, rows at the first stage's load factor). In one run with both, IPOPT needed 360-500
iterations on a stool unit at w_sparse 0.1 and did not stop within 600 at the thesis's
w_sparse 3, its result depending on round-off; staged, 105-180 iterations, the same design
from perturbed starts. With vanishing rows the all-bar KS row is (1/ρ) log Σ t_b e^{ρ g_b}
(each bar weighted by its area fraction t): KS over the products t·g counted every vanished
bar's zero rows as e^0 and kept its value log(count)/ρ above 0 once any bar was gone.

The final frame (small straight bars removed, never cutting a part loose: the thickest removed
bars go back until every part holds a support; the rest at a_max) is re-analysed and re-checked
with the exact per-bar rules of ``frame.check``; anything still violated is reported.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import scipy.sparse as sp

from fabflow.nodes.errors import KernelError

from .analysis import (
    AREA_FLOOR,
    assemble,
    axial_stress,
    bar_dofs,
    check_mechanism,
    element_matrices,
    solve_frame,
)
from .density import DensityTarget
from .fabrication import (
    CheckResult,
    FabConstraints,
    FabParams,
    _crossing_block,
    buckling_stress,
    chain_triples,
    check_report,
    complex_step_jacobian,
    crossing_pairs,
    reach_bounds,
    segment_distance,
    segment_distance_grad,
)
from .strength import coloured
from .types import STRAIGHT, Frame

FAB_BLOCKS = ("bend", "plane", "straight_min", "straight_max", "cont_min", "insert_back",
              "insert_forw", "crossing", "reach")

__all__ = ["OptParams", "FrameProblem", "OptResult", "optimize_frame", "target_planes",
           "ArtPotential"]

H_CS = 1e-30


@dataclasses.dataclass(frozen=True)
class OptParams:
    w_s_to_w: float = 1.0
    alpha: float = 1.0
    w_sparse: float = 0.1
    gamma: float = 3.0
    sparse_eps: float = 1e-3  # ε of the sparsity term ((t² + ε²)^(1/γ), t = a/a_max)
    w_target: float = 1.0
    w_reg_length: float = 1.0
    w_reg_sine: float = 3.0
    w_reg_cosine: float = 1.0
    tau: float = 5.0
    w_art: float = 0.0
    art_sigma: float = 0.0  # m, width of the artistic attraction kernel (0: the mean bar length)
    art_mode: str = "attract"  # "attract" (ArtPotential on the nodes) or "density" (DensityTarget)
    art_gain: float = 0.5  # density mode: 1 + gain × the initial straight-bar density in the letter
    # density mode: the bars the density counts, "straight" (the straight bars, as
    # frame.letter_density measures) or "all" (every bar: what a person sees of the rebar)
    art_bars: str = "straight"
    # density mode with free topology: the shape with every bar, then letter_topology removes
    # straight bars outside the letter; the density kept at their midpoints (0: what the
    # strength allows). On the S wall (measured on the 8 cm shape): 0 removed 370 of 376 and
    # the S read best as built (ink 1.52 / 0.75) but Pearson(texture, log ratio) fell to 0.45
    # (outside ratios 0.02-0.3); 0.15: 271 removed, 4.31 / 0.81, as built 1.38 / 0.66;
    # 0.35: 188, 2.64 / 0.84, as built 1.27 / 0.58 (the S hardly reads)
    letter_keep_density: float = 0.15
    a_max: float | None = None  # default: the largest straight-bar area of the input
    move_limit: float = 0.01  # m, per coordinate
    surface_tol: float = 0.0  # m, |n·(p − q)| ≤ this to the target's tangent planes (0: off)
    area_threshold: float = 0.1  # bars below this fraction of a_max are removed
    fixed_topology: bool = False  # keep every straight bar (areas stay at a_max)
    staged: bool = True  # free topology: areas at the initial geometry first, then the shape
    # of the kept bars (fixed topology); False: areas and nodes in one IPOPT run
    areas_acceptable_tol: float = 0.1  # staged: IPOPT's acceptable_tol in the area stage
    stress: bool = True
    strength: str = "combined"  # stress rows: "combined" (bending, von Mises) or "axial"
    global_buckling: bool = True  # combined: also a row on the global buckling factor
    global_screen: float = 0.1  # ... when load_factor/λ⁰ is at least this (λ⁰ initial)
    stress_screen: float = 0.5  # per-bar stress rows for bars above this initial ratio
    ks_rho: float = 50.0  # KS aggregation sharpness of the all-bar stress row
    load_factor: float = 1.0  # stress rows hold at load_factor × the design load
    vanishing: bool = True  # free topology: straight bars' stress rows as (a/a_max)·g ≤ 0
    whole_target: float = 0.0  # >0: rows at λ⁰·whole_target/attrs['whole_collapse_factor']
    keep_collapse: bool = False  # ... and at least at the initial collapse factor (+ margin)
    collapse_margin: float = 0.02
    interface_tol: float = 0.01  # |S Δu_cut| ≤ this × the largest interface force
    crossing_near: float = 0.01  # m: pairs with initial gap < 2√3·min(move_limit, this) get
    # their own crossing row, the farther candidates one KS row
    crossing_cell: float = 0.0  # m: the far pairs' KS rows, one per cell of this size (0: one)
    crossing_repartition: int = 8  # at most this many times per IPOPT run: when a pair of the
    # KS row comes within half that gap, stop, choose the rows again there, continue warm
    crossing_lbfgs_min: float = 0.1  # with far pairs in KS rows (a move limit above
    # crossing_near): the least initial curvature of IPOPT's L-BFGS (scaled variables; 0: IPOPT's)
    max_iter: int = 150
    tol: float = 1e-6
    outer_iterations: int = 1
    fab: FabParams = dataclasses.field(default_factory=FabParams)


# ---------------------------------------------------------------------------------------------
# target surface helpers
def _closest(mesh, Q):
    """Closest points, distances and face normals of points Q on a Mesh."""
    V = np.asarray(mesh.vertices, float)
    F = np.asarray(mesh.faces, np.int64)
    try:
        import open3d as o3d

        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)),
                            o3d.core.Tensor(F.astype(np.uint32)))
        ans = scene.compute_closest_points(o3d.core.Tensor(Q.astype(np.float32)))
        fid = ans["primitive_ids"].numpy().astype(np.int64)
        # refine in double precision on the found face
    except Exception:
        import trimesh

        tm = trimesh.Trimesh(V, F, process=False)
        _, _, fid = trimesh.proximity.closest_point(tm, Q)
        fid = np.asarray(fid, np.int64)
    A, B, C = V[F[fid, 0]], V[F[fid, 1]], V[F[fid, 2]]
    n = np.cross(B - A, C - A)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    import trimesh

    q = trimesh.triangles.closest_point(np.stack([A, B, C], 1), Q)
    return q, np.linalg.norm(Q - q, axis=1), n


def target_planes(mesh, P: np.ndarray, h: float):
    """(q, n, w): tangent plane of the nearest surface point per node, weights 1/(1 + d/h)."""
    q, d, n = _closest(mesh, P)
    return q, n, 1.0 / (1.0 + d / h)


def _face_samples(V: np.ndarray, F: np.ndarray, s: np.ndarray, size: float):
    """Sample points, areas and linearly interpolated values of a per-vertex field s: the
    centroids of the sub-triangles of each face split m × m (m = ⌈longest edge / size⌉), so
    that a coarse mesh (a few large triangles) is sampled as finely as a dense one."""
    t = V[F]
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    edge = np.max(np.linalg.norm(t - np.roll(t, 1, axis=1), axis=2), axis=1)
    m_f = np.maximum(1, np.ceil(edge / size)).astype(np.int64)
    X, A, S = [], [], []
    for m in np.unique(m_f):
        f = np.flatnonzero(m_f == m)
        i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
        up = (i + j) <= m - 1
        dn = (i + j) <= m - 2
        b = np.r_[np.c_[i[up] + 1 / 3, j[up] + 1 / 3], np.c_[i[dn] + 2 / 3, j[dn] + 2 / 3]] / m
        bc = np.c_[1 - b.sum(axis=1), b]  # (m², 3) barycentric coordinates
        X.append(np.einsum("qc,fcd->fqd", bc, t[f]).reshape(-1, 3))
        S.append((s[F[f]] @ bc.T).reshape(-1))
        A.append(np.repeat(area[f] / (m * m), len(bc)))
    return np.concatenate(X), np.concatenate(A), np.concatenate(S)


class ArtPotential:
    """The artistic field s, smoothed on the surface by a Gaussian of width sigma:

        φ(p) = Σ_j A_j G(p − x_j) s_j / Σ_j A_j G(p − x_j),   G(r) = exp(−|r|²/2σ²),

    over sample points x_j of the target (sub-triangle centroids no farther apart than σ/2,
    s interpolated linearly) with their areas A_j (a local Nadaraya–Watson average:
    no bias at the surface's borders, values in [min s, max s]). The artistic term rewards
    nodes for sitting where φ is high, so a node moves up ∇φ, which vanishes farther than a
    few σ from the letter's edges and inside its strokes: the letter attracts only the bars
    near it, and the rest of the frame keeps its regular layout (held by the regularity terms).
    """

    def __init__(self, mesh, s: np.ndarray, sigma: float) -> None:
        from scipy.spatial import cKDTree

        V = np.asarray(mesh.vertices, float)
        F = np.asarray(mesh.faces, np.int64).reshape(-1, 3)
        s = np.asarray(s, float).reshape(-1)
        if s.shape[0] != V.shape[0]:
            raise KernelError(f"the artistic field has {s.shape[0]} values but the "
                              f"target mesh has {V.shape[0]} vertices: give one value "
                              "per vertex")
        if not np.all(np.isfinite(s)):
            raise KernelError("the artistic field has non-finite values (NaN or inf): give "
                              "finite values per vertex, e.g. field.texture's output")
        if not sigma > 0:
            raise KernelError(f"art_sigma must be a positive length (m), got {sigma}")
        self.sigma = float(sigma)
        self.X, self.A, self.s = _face_samples(V, F, s, 0.5 * self.sigma)
        self.tree = cKDTree(self.X)

    def value_grad(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """φ (k,) and ∇φ (k, 3) at the points P (k, 3); samples beyond 5σ are left out
        (weight below e^-12.5); φ = 0 with none."""
        from scipy.spatial import cKDTree

        P = np.asarray(P, float)
        D = cKDTree(P).sparse_distance_matrix(self.tree, 5.0 * self.sigma,
                                              output_type="coo_matrix")
        i, j = D.row, D.col
        R = P[i] - self.X[j]
        w = self.A[j] * np.exp(-0.5 * np.sum(R * R, axis=1) / self.sigma**2)
        k = len(P)
        den = np.bincount(i, weights=w, minlength=k)
        num = np.bincount(i, weights=w * self.s[j], minlength=k)
        ok = den > 0
        phi = np.where(ok, num / np.where(ok, den, 1.0), 0.0)
        # ∇φ = Σ_j ∇w_j (s_j − φ) / Σ_j w_j, ∇w_j = −w_j (p − x_j)/σ²
        c = -w * (self.s[j] - phi[i]) / self.sigma**2
        G = np.zeros((k, 3))
        for a in range(3):
            G[:, a] = np.bincount(i, weights=c * R[:, a], minlength=k)
        G[ok] /= den[ok, None]
        return phi, G


# ---------------------------------------------------------------------------------------------
# row-wise regularity terms (complex-safe)
def _dot(a, b):
    return np.sum(a * b, axis=-1)


def _reg_length(X, d):
    e = X[:, 1] - X[:, 0]
    r = (np.sqrt(_dot(e, e)) - d["L0"]) / d["L0"]
    return 0.5 * r * r


def _bend_cos_sin(X):
    a = X[:, 1] - X[:, 0]
    b = X[:, 2] - X[:, 1]
    na, nb = np.sqrt(_dot(a, a)), np.sqrt(_dot(b, b))
    c = _dot(a, b) / (na * nb)
    x = np.cross(a, b)
    s = np.sqrt(_dot(x, x) + 1e-30) / (na * nb)
    return c, s


def _reg_sine(X, d):
    c, s = _bend_cos_sin(X)
    v = s * d["c0"] - c * d["s0"]
    return v * v


def _reg_cosine(X, d):
    c, _ = _bend_cos_sin(X)  # cos β' = −cos β
    return (1.0 - c) ** d["tau"]


class _RowTerm:
    def __init__(self, fn, pts, data, weight):
        self.fn, self.pts, self.data = fn, pts, data
        self.weight = weight / max(len(pts), 1)

    def value_grad(self, P):
        if len(self.pts) == 0 or self.weight == 0:
            return 0.0, np.zeros_like(P)
        X = P[self.pts]
        v = float(np.sum(np.real(self.fn(X, self.data)))) * self.weight
        G = complex_step_jacobian(lambda Y: self.fn(Y, self.data), X) * self.weight
        out = np.zeros_like(P)
        np.add.at(out, self.pts.reshape(-1), G.reshape(-1, 3))
        return v, out


# ---------------------------------------------------------------------------------------------
class FrameProblem:
    """The NLP in cyipopt's problem interface (objective, gradient, constraints, jacobian,
    jacobianstructure, intermediate). Also usable directly for gradient checks."""

    def __init__(self, frame: Frame, params: OptParams, target=None, art_field=None,
                 ks_slack: bool = False) -> None:
        self.frame = frame
        self.prm = params
        # allow the combined KS row its initial excess over the max row (as keep_collapse
        # does): the staged shape run starts where the area stage's strength restore put it
        self._ks_slack = bool(ks_slack)
        check_mechanism(frame)
        if frame.loads is None or not np.any(frame.loads):
            raise KernelError("frame.optimize needs loads on the frame (strength-to-weight and "
                              "stress constraints): give the frame nodal loads")
        self._init_design()
        reach_lo, reach_hi = self._init_fabrication_rows()
        sol0 = self._init_objective(target, art_field)
        self._init_bounds(reach_lo, reach_hi)
        self.nb = frame.n_bars
        cl, cu = self._init_stress_rows(sol0)
        cl, cu = self._init_interface_rows(sol0, cl, cu)
        self.m_iface = len(self.iface)
        cl, cu = self._init_surface_rows(cl, cu)
        self.m = self.m_fab + self.m_stress + self.m_iface + self.m_surf
        self.cl, self.cu = cl, cu
        self._init_jacobian_structure()
        self._cache_key = None
        self._state = None
        self.history: list[dict] = []
        self.last_feasible: np.ndarray | None = None
        self.n_solves = 0
        self._last_eval = None
        self.extra_options: dict = {}

    def _init_design(self) -> None:
        """Design variables: node moves (3k, scaled by the move limit) and the straight bars'
        areas (scaled by a_max); material and reference data."""
        frame, prm = self.frame, self.prm
        self.k = frame.n_nodes
        self.s_idx = np.flatnonzero(frame.bar_kind == STRAIGHT)
        self.ns = len(self.s_idx)
        amax = prm.a_max or (float(frame.area[self.s_idx].max()) if self.ns else 1.0)
        self.a_max = amax
        self.P0 = frame.nodes.copy()
        self.s_p = float(prm.move_limit)
        self.E = frame.material["E"]
        self.sy = frame.material["sigma_yield"]
        self.a_fixed = frame.area.copy()
        self.a_ref = np.where(frame.bar_kind == STRAIGHT, amax, frame.area)
        self.h = float(np.mean(frame.lengths()))

    def _init_fabrication_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The fabrication rows (shared implementation) and the far crossing pairs' KS row;
        returns the reach box as node bounds."""
        frame, prm = self.frame, self.prm
        margin = 2 * np.sqrt(3) * self.s_p
        # every candidate that could come within reach inside the move limit (fixed for the
        # whole run); which of them get a row of their own is chosen from the positions
        self.cross_pairs = crossing_pairs(frame, self.P0, margin=margin,
                                          factor=prm.fab.crossing_factor)
        self.cross_near = 2 * np.sqrt(3) * min(self.s_p, float(prm.crossing_near))
        self.cross_split = self.cross_near < margin
        # the reach rows are linear in p: the optimizer imposes them as the equivalent variable
        # bounds (reach_bounds, same centres and box) instead of 6k constraint rows
        self.fab = FabConstraints(frame, prm.fab, pairs=np.zeros((0, 2), np.int64),
                                  include=tuple(n for n in FAB_BLOCKS if n != "reach"))
        self._partition_crossings(self.P0)
        return reach_bounds(frame, prm.fab)

    def _far_mask(self, P: np.ndarray) -> np.ndarray:
        """Which crossing candidates are far at positions P: gap (distance less the
        clearance) at least ``cross_near``."""
        pairs = self.cross_pairs
        far = np.zeros(len(pairs), bool)
        if self.cross_split and len(pairs):
            b, p, q = self.frame.bars, pairs[:, 0], pairs[:, 1]
            gap = (segment_distance(P[b[p, 0]], P[b[p, 1]], P[b[q, 0]], P[b[q, 1]])
                   - self.prm.fab.crossing_factor * (self.frame.diameter[p]
                                                     + self.frame.diameter[q]))
            far = gap >= self.cross_near
        return far

    def _partition_crossings(self, P: np.ndarray) -> None:
        """Rows of their own for the candidates near at P (the crossing block, the last of
        the fabrication rows), one KS row over the far ones (:meth:`_init_far_crossings`)."""
        far = self._far_mask(P)
        self.cross_far = far
        self._init_far_crossings(self.cross_pairs[far], P)
        blocks = [b for b in self.fab.blocks if b.name != "crossing"]
        blocks.append(_crossing_block(self.frame, self.prm.fab, P, self.cross_pairs[~far]))
        self.fab.blocks = blocks
        self.fab._index(blocks)
        self.m_fab = self.fab.m + self.m_xks

    def _crossing_rows_pairs(self) -> np.ndarray:
        """The (m, 2) bar pairs of the crossing block's rows, in row order."""
        return next(b for b in self.fab.blocks if b.name == "crossing").data["pairs"]

    def repartition_crossings(self, z) -> dict:
        """Choose the crossing rows again at the design z (between outer IPOPT runs): pairs
        whose current gap is below ``cross_near`` get a row of their own, the rest share the KS
        row, its ρ set from their current gaps. The candidates and the move box stay those
        of the initial frame. Returns the old → new row map of the constraint vector
        ({"keep_old", "keep_new"}: indices of the rows present in both), for warm starts."""
        P, _ = self.design(z)
        old_pairs = self._crossing_rows_pairs()
        old_cs = self.fab.slices["crossing"]
        m_old, mf_old = self.m, self.m_fab
        self._partition_crossings(P)
        new_cs = self.fab.slices["crossing"]
        new_pairs = self._crossing_rows_pairs()
        # the rows before the crossing block and after the fabrication rows stay
        tail_old = np.arange(mf_old, m_old)
        tail_new = np.arange(self.m_fab, self.m_fab + len(tail_old))
        key = np.int64(self.frame.n_bars)
        ko = old_pairs[:, 0] * key + old_pairs[:, 1]
        kn = new_pairs[:, 0] * key + new_pairs[:, 1]
        _, io, inew = np.intersect1d(ko, kn, return_indices=True)
        keep_old = np.r_[np.arange(old_cs.start), old_cs.start + io, tail_old]
        keep_new = np.r_[np.arange(new_cs.start), new_cs.start + inew, tail_new]
        self.cl = np.r_[self.cl[:old_cs.start], np.full(self.m_fab - old_cs.start, -2e19),
                        self.cl[mf_old:]]
        self.cu = np.r_[self.cu[:old_cs.start], np.zeros(self.m_fab - old_cs.start),
                        self.cu[mf_old:]]
        self.m = len(self.cl)
        self._init_jacobian_structure()
        self._last_eval = None
        return {"keep_old": keep_old, "keep_new": keep_new,
                "near_rows": int(new_cs.stop - new_cs.start),
                "far_pairs": int(self.cross_far.sum())}

    def crossing_stale(self, z) -> bool:
        """Whether a pair of the KS row has come within half the near gap at the design z
        (the partition chosen at the run's start no longer separates the pairs that may
        touch from those that cannot)."""
        if not self.m_xks:
            return False
        P, _ = self.design(z)
        d = segment_distance(*np.moveaxis(P[self.xks_pts], 1, 0))
        return bool(np.any(d - self.xks_clear < 0.5 * self.cross_near))

    def _init_far_crossings(self, pairs: np.ndarray, P: np.ndarray) -> None:
        """The far crossing pairs (m, 2) bar ids: their end nodes (m, 4), clearances, their KS
        rows (one, or with ``crossing_cell`` > 0 one per cell of that size holding the pairs'
        midpoints at P), each row's sparsity (the coordinates of the nodes its pairs touch)
        and ρ (from its pairs' gaps at the positions P)."""
        frame, k = self.frame, self.k
        self.xks_pts = np.c_[frame.bars[pairs[:, 0]], frame.bars[pairs[:, 1]]].astype(np.int64)
        self.xks_clear = self.prm.fab.crossing_factor * (frame.diameter[pairs[:, 0]]
                                                         + frame.diameter[pairs[:, 1]])
        cell = float(self.prm.crossing_cell)
        if cell > 0 and len(pairs):
            key = np.floor(P[self.xks_pts].mean(axis=1) / cell).astype(np.int64)
            _, grp = np.unique(key, axis=0, return_inverse=True)
            self.xks_group = grp.reshape(-1)
        else:
            self.xks_group = np.zeros(len(pairs), np.int64)
        self.m_xks = int(self.xks_group.max()) + 1 if len(pairs) else 0
        # the rows' sparsity: (group, coordinate) of every pair's 4 ends × 3 axes
        coord = 3 * self.xks_pts[:, :, None] + np.arange(3)
        keys = (self.xks_group[:, None, None] * (3 * k) + coord).reshape(-1)
        uk, self.xks_inv = np.unique(keys, return_inverse=True)
        self.xks_inv = self.xks_inv.reshape(-1)
        self.xks_rows, self.xks_cols = uk // (3 * k), uk % (3 * k)
        self.xks_rho = np.full(self.m_xks, float(self.prm.ks_rho))
        if self.m_xks:
            # every far pair is at least `near` from touching (g ≤ g_max < 0); KS exceeds the
            # max by at most log(m)/ρ, so with ρ ≥ 2 log(m)/|g_max| KS ≤ g_max/2 there
            g0 = 1.0 - segment_distance(*np.moveaxis(P[self.xks_pts], 1, 0)) / self.xks_clear
            gmax = np.full(self.m_xks, -np.inf)
            np.maximum.at(gmax, self.xks_group, g0)
            cnt = np.bincount(self.xks_group, minlength=self.m_xks)
            self.xks_rho = np.maximum(self.xks_rho,
                                      2 * np.log(cnt) / np.maximum(-gmax, 1e-12))

    def _xks(self, P: np.ndarray, grad: bool = True):
        """KS per row over its far pairs' crossing rows 1 − dist/clear: (ks (m_xks,), the
        Jacobian values in the order of (xks_rows, xks_cols) (scaled by the move limit) or
        None, the pairs' rows)."""
        X = P[self.xks_pts]
        if grad:
            d, D = segment_distance_grad(X[:, 0], X[:, 1], X[:, 2], X[:, 3])
        else:
            d, D = segment_distance(X[:, 0], X[:, 1], X[:, 2], X[:, 3]), None
        g = 1.0 - d / self.xks_clear
        grp = self.xks_group
        rho = self.xks_rho[grp]
        gm = np.full(self.m_xks, -np.inf)
        np.maximum.at(gm, grp, g)
        e = np.exp(rho * (g - gm[grp]))
        S = np.bincount(grp, weights=e, minlength=self.m_xks)
        ks = gm + np.log(S) / self.xks_rho
        if not grad:
            return ks, None, g
        w = -(e / S[grp]) / self.xks_clear  # dKS/d dist per pair
        V = np.bincount(self.xks_inv, weights=(w[:, None, None] * D).reshape(-1),
                        minlength=len(self.xks_cols))
        return ks, V * self.s_p, g

    def _init_objective(self, target, art_field):
        """Start point, reference volume and compliance, regularity terms, target planes and
        the artistic directions; returns the initial solution."""
        frame, prm, amax = self.frame, self.prm, self.a_max
        a0 = np.clip(frame.area[self.s_idx], 0, amax)
        self.z0 = np.r_[np.zeros(3 * self.k), a0 / amax]
        self.V0 = float(np.sum(frame.lengths() * frame.area))
        sol0 = solve_frame(frame, area=self._area_eff(frame.area), check=False)
        self.C0 = sol0.compliance
        trip = chain_triples(frame)
        if len(trip):
            c0, s0 = _bend_cos_sin(self.P0[trip])
            n = np.sqrt(c0**2 + s0**2)
            c0, s0 = c0 / n, s0 / n
        else:
            c0 = s0 = np.zeros(0)
        self.terms = [
            _RowTerm(_reg_length, frame.bars, {"L0": frame.lengths()}, prm.w_reg_length),
            _RowTerm(_reg_sine, trip, {"c0": c0, "s0": s0}, prm.w_reg_sine),
            _RowTerm(_reg_cosine, trip, {"tau": prm.tau}, prm.w_reg_cosine),
        ]
        self.target = target
        self.planes = None
        if target is not None and prm.w_target > 0:
            self.planes = target_planes(target, self.P0, self.h)
        if self.planes is None and target is not None and prm.surface_tol > 0:
            self.planes = target_planes(target, self.P0, self.h)
        self.art = None
        if art_field is not None and prm.w_art > 0:
            if target is None:
                raise KernelError("the artistic field needs the target mesh it lives on")
            if prm.art_mode == "density":
                if prm.art_bars not in ("straight", "all"):
                    raise KernelError(f"frame.optimize: unknown art_bars {prm.art_bars!r}: use "
                                      "straight or all")
                ends = frame.bars if prm.art_bars == "all" else frame.bars[self.s_idx]
                self.art = DensityTarget(np.asarray(target.vertices, float), art_field, self.P0,
                                         ends, prm.art_sigma or self.h, gain=prm.art_gain)
            elif prm.art_mode == "attract":
                self.art = ArtPotential(target, art_field, prm.art_sigma or self.h)
                self.art_phi0 = self.art.value_grad(self.P0)[0]
            else:
                raise KernelError(f"frame.optimize: unknown art_mode {prm.art_mode!r}: use "
                                  "attract or density")
        return sol0

    def _init_bounds(self, reach_lo: np.ndarray, reach_hi: np.ndarray) -> None:
        """Variable bounds: move limit and reach box per node coordinate (supports and fixed
        nodes stay), straight-bar areas in [0, 1] (1 with fixed topology)."""
        frame, prm = self.frame, self.prm
        fixed = frame.support_mask.any(axis=1)
        # nodes kept in place besides the supports (frame.unit_loads: the cut nodes, where the
        # neighbouring units' bars end and the interface forces act)
        fx = np.asarray(frame.attrs.get("fixed_nodes", []), np.int64).reshape(-1)
        fixed[fx[(fx >= 0) & (fx < self.k)]] = True
        with np.errstate(invalid="ignore"):
            lo = np.clip((reach_lo - self.P0) / self.s_p, -1.0, 1.0)
            hi = np.clip((reach_hi - self.P0) / self.s_p, -1.0, 1.0)
        # a node farther outside the box than the move limit moves as far as it may towards it
        # (the final check then reports the reach violation)
        out = lo > hi
        hi[out] = lo[out]
        lo[fixed] = hi[fixed] = 0.0
        alo = np.zeros(self.ns)
        ahi = np.ones(self.ns)
        if prm.fixed_topology:
            alo[:] = 1.0
        self.lb = np.r_[lo.reshape(-1), alo]
        self.fixed_nodes = False
        self.ub = np.r_[hi.reshape(-1), ahi]
        self.z0 = np.clip(self.z0, self.lb, self.ub)
        if prm.fixed_topology:
            self.z0[3 * self.k:] = 1.0

    def fix_nodes(self) -> None:
        """Keep every node at its start (the staged area run): only the areas are free. The
        fabrication rows are then constant; any the start violates (e.g. an insertion angle
        that only the shape stage can mend) get their start value as bound, else IPOPT would
        call the area problem infeasible (table unit at 14 mm: insert_back 3.6e-3)."""
        nn = 3 * self.k
        self.lb[:nn] = self.ub[:nn] = self.z0[:nn] = 0.0
        self.fixed_nodes = True
        g0 = self.constraints(self.z0)[:self.m_fab]
        self.cu = self.cu.copy()
        self.cu[:self.m_fab] = np.maximum(self.cu[:self.m_fab], g0)

    def _init_stress_rows(self, sol0) -> tuple[np.ndarray, np.ndarray]:
        """Stress rows: per bar for the critical bars (initial yield or buckling ratio above
        stress_screen), plus one KS aggregate over every bar's three stress rows; returns the
        constraint bounds so far (fabrication and stress rows)."""
        frame, prm = self.frame, self.prm
        if prm.strength not in ("combined", "axial"):
            raise KernelError(f"frame.optimize: unknown strength {prm.strength!r}: use "
                              f"combined or axial")
        if prm.stress and prm.strength == "combined":
            return self._init_combined_rows(sol0)
        self.crit = np.zeros(0, np.int64)
        self.lf = 1.0
        self.collapse0 = None
        lf = 1.0
        if prm.stress:
            sig0, _ = axial_stress(self.P0, frame.bars, sol0.u, self.E)
            scr0 = buckling_stress(frame, self.P0, self.a_ref, prm.fab.K_buckling)
            ratio0 = np.maximum(np.abs(sig0) / self.sy, -sig0 / scr0)
            self.collapse0 = 1.0 / max(float(ratio0.max()), 1e-300)
            lf = float(prm.load_factor)
            if prm.keep_collapse:
                lf = max(lf, self.collapse0 * (1.0 + prm.collapse_margin))
            lf = max(lf, self._whole_target_factor())
            self.lf = lf
            ratio0 = ratio0 * lf
            self.crit = np.flatnonzero(ratio0 >= prm.stress_screen)
        nc = len(self.crit)
        self.m_stress = 2 * nc + 1 if prm.stress else 0
        cl = np.r_[np.full(self.m_fab, -2e19)]
        cu = np.r_[np.zeros(self.m_fab)]
        if prm.stress:
            cl = np.r_[cl, -np.ones(nc), np.full(nc + 1, -2e19)]
            cu = np.r_[cu, np.ones(nc), np.zeros(nc + 1)]
        self.ks_shift = 0.0
        if prm.stress and prm.keep_collapse:
            # the KS row over-estimates the max row by up to log(3b)/rho; at the initial design
            # (where the critical bar sits at the collapse bound) that alone would make the start
            # infeasible. Allow the KS row its initial excess over the max row: the screened
            # critical bars keep their exact rows, the KS row guards the others.
            sig0s, _ = axial_stress(self.P0, frame.bars, sol0.u, self.E)
            scr0s = buckling_stress(frame, self.P0, self.a_ref, prm.fab.K_buckling)
            g0 = np.r_[sig0s * lf / self.sy - 1, -sig0s * lf / self.sy - 1,
                       (-sig0s * lf - scr0s) / self.sy]
            ks0, _ = self._ks(sig0s * lf, scr0s)
            self.ks_shift = float(max(0.0, ks0 - g0.max()))
            cu[-1] = self.ks_shift
        return cl, cu

    def _init_interface_rows(self, sol0, cl: np.ndarray,
                             cu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interface rows (frame.unit_loads' units): the force S Δ the neighbours answer a
        mismatch Δ = u_B − u⁰_B of the cut DOFs with stays within interface_tol of the largest
        interface force (moment rows: of the largest interface moment); returns the bounds
        with these rows appended."""
        frame, prm = self.frame, self.prm
        self.iface = np.zeros(0, np.int64)
        D = np.asarray(frame.attrs.get("interface_dofs", []), np.int64).reshape(-1)
        if prm.interface_tol and prm.interface_tol > 0 and D.size:
            S = np.asarray(frame.attrs["interface_stiffness"], float)
            if S.shape != (D.size, D.size) or D.min() < 0 or D.max() >= 6 * self.k:
                raise KernelError(f"frame.optimize: attrs['interface_stiffness'] is "
                                  f"{S.shape} for {D.size} interface DOFs (0..{6 * self.k - 1}):"
                                  " take the units from frame.unit_loads")
            keep = ~frame.support_mask.reshape(-1)[D]  # a unit's clamp: Δ = 0 there
            D, S = D[keep], S[np.ix_(keep, keep)]
            rot = (D % 6) >= 3
            il = np.asarray(frame.attrs.get("interface_loads", np.zeros((self.k, 6))), float)
            il = il.reshape(-1)[D] if il.size == 6 * self.k else np.zeros(len(D))
            s = np.ones(len(D))
            for m in (rot, ~rot):
                if m.any():
                    ref = np.abs(il[m]).max()
                    if not ref > 0:
                        ref = np.abs(S[m] @ sol0.u[D]).max()
                    s[m] = max(float(ref), 1e-300)
            self.iface, self.iface_u0 = D, sol0.u[D].copy()
            self.iface_M = S / s[:, None]
            t = float(prm.interface_tol)
            cl = np.r_[cl, np.full(len(D), -t)]
            cu = np.r_[cu, np.full(len(D), t)]
        return cl, cu

    def _init_surface_rows(self, cl: np.ndarray, cu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Surface rows (surface_tol > 0): −tol ≤ n_iᵀ(p_i − q_i) ≤ tol per free node, the
        distance to the tangent plane (q_i, n_i) at the nearest target point (refreshed between
        outer runs like the target term): the nodes slide along the surface within the move
        limit instead of leaving it. Linear in p; a start farther than tol stays feasible
        (the row's bound is widened to the initial distance)."""
        self.surf_nodes = np.zeros(0, np.int64)
        self.m_surf = 0
        tol = float(self.prm.surface_tol)
        if tol <= 0:
            return cl, cu
        if self.planes is None:
            raise KernelError("surface_tol needs the target surface: connect frame.optimize's "
                              "target input (or set surface_tol 0)")
        free = (self.ub[:3 * self.k] > self.lb[:3 * self.k]).reshape(-1, 3).any(axis=1)
        self.surf_nodes = np.flatnonzero(free)
        self.m_surf = len(self.surf_nodes)
        r0 = np.abs(self._surface_rows(self.P0))
        t = np.maximum(tol, r0 * (1 + 1e-9))
        return np.r_[cl, -t], np.r_[cu, t]

    def _surface_rows(self, P: np.ndarray) -> np.ndarray:
        q, n, _ = self.planes
        i = self.surf_nodes
        return np.sum(n[i] * (P[i] - q[i]), axis=1)

    def _init_jacobian_structure(self) -> None:
        """Sparse fabrication rows, dense stress and interface rows, sparse surface rows."""
        n = self.n = 3 * self.k + self.ns
        fr, fcol = self.fab.structure
        if self.m_xks:
            fr = np.r_[fr, self.fab.m + self.xks_rows]
            fcol = np.r_[fcol, self.xks_cols]
        md = self.m_stress + self.m_iface
        if md:
            sr = np.repeat(np.arange(self.m_fab, self.m_fab + md), n)
            sc = np.tile(np.arange(n), md)
            self.rows = np.r_[fr, sr]
            self.cols = np.r_[fcol, sc]
        else:
            self.rows, self.cols = fr, fcol
        if self.m_surf:
            r0 = self.m_fab + md
            self.rows = np.r_[self.rows, np.repeat(r0 + np.arange(self.m_surf), 3)]
            self.cols = np.r_[self.cols, (3 * self.surf_nodes[:, None] + np.arange(3)).ravel()]

    # -- design ------------------------------------------------------------------------------
    def design(self, z) -> tuple[np.ndarray, np.ndarray]:
        """(P (k, 3), a (b,)) of scaled variables z (a: the true areas, no floor)."""
        z = np.asarray(z, float)
        P = self.P0 + self.s_p * z[:3 * self.k].reshape(-1, 3)
        a = self.a_fixed.copy()
        a[self.s_idx] = self.a_max * z[3 * self.k:]
        return P, a

    def _area_eff(self, a):
        a = np.asarray(a, float).copy()
        a[self.s_idx] = a[self.s_idx] + AREA_FLOOR * self.a_max
        return a

    def _solve(self, z):
        key = np.asarray(z, float).tobytes()
        if key == self._cache_key:
            return self._state
        P, a = self.design(z)
        ae = self._area_eff(a)
        sol = solve_frame(self.frame, nodes=P, area=ae, check=False)
        self.n_solves += 1
        self._cache_key = key
        self._state = {"P": P, "a": a, "ae": ae, "sol": sol, "dK": None}
        return self._state

    def _dK(self, st):
        """Per-element derivatives: dKp (b, 6, 12, 12) wrt end coordinates, dKa (b, 12, 12)."""
        if st["dK"] is None:
            P, ae = st["P"], st["ae"]
            bars = self.frame.bars
            Pi, Pj = P[bars[:, 0]], P[bars[:, 1]]
            b = len(bars)
            # fixed nodes (fix_nodes): no derivative wrt the node coordinates is needed
            dKp = None if self.fixed_nodes else np.zeros((b, 6, 12, 12))
            for c in range(0 if self.fixed_nodes else 6):
                Pic, Pjc = Pi.astype(complex), Pj.astype(complex)
                (Pic if c < 3 else Pjc)[:, c % 3] += 1j * H_CS
                K1, K2, _, _ = element_matrices(Pic, Pjc, self.E, self.frame.material["G"])
                dKp[:, c] = (ae[:, None, None] * K1.imag + (ae**2)[:, None, None] * K2.imag) / H_CS
            sol = st["sol"]
            dKa = sol.K1 + 2 * ae[:, None, None] * sol.K2
            st["dK"] = (dKp, dKa)
        return st["dK"]

    def _adjoint_grad(self, st, lam: np.ndarray) -> np.ndarray:
        """−λᵀ (dK/dz) u for adjoint vectors lam (6k, r) -> (r, n) gradient wrt z."""
        dKp, dKa = self._dK(st)
        bars = self.frame.bars
        dofs = bar_dofs(bars)
        ue = st["sol"].u[dofs]  # (b, 12)
        le = lam[dofs]  # (b, 12, r)
        r = lam.shape[1]
        G = np.zeros((r, self.k, 3))
        if dKp is not None:  # (fixed nodes: zero, IPOPT drops those columns)
            vp = np.einsum("bcij,bj->bci", dKp, ue)  # (b, 6, 12)
            gp = -np.einsum("bir,bci->rbc", le, vp)  # (r, b, 6)
            np.add.at(G.transpose(1, 0, 2), bars[:, 0], gp[:, :, :3].transpose(1, 0, 2))
            np.add.at(G.transpose(1, 0, 2), bars[:, 1], gp[:, :, 3:].transpose(1, 0, 2))
        va = np.einsum("bij,bj->bi", dKa[self.s_idx], ue[self.s_idx])  # (s, 12)
        ga = -np.einsum("sir,si->rs", le[self.s_idx], va)  # (r, s)
        return np.concatenate([G.reshape(r, -1) * self.s_p, ga * self.a_max], axis=1)

    # -- objective ---------------------------------------------------------------------------
    def objective_terms(self, z) -> dict[str, float]:
        return self._objective(z, grad=False)[0]

    def _objective(self, z, grad: bool):
        st = self._solve(z)
        P, a = st["P"], st["a"]
        prm = self.prm
        bars = self.frame.bars
        d = P[bars[:, 1]] - P[bars[:, 0]]
        L = np.sqrt(np.sum(d * d, axis=1))
        e = d / L[:, None]
        gP = np.zeros((self.k, 3))
        ga = np.zeros(self.ns)
        terms = {}
        # strength to weight
        V = float(np.sum(L * a))
        C = st["sol"].compliance
        terms["volume"] = prm.w_s_to_w * V / self.V0
        terms["compliance"] = prm.w_s_to_w * prm.alpha * C / self.C0
        if grad:
            wv = prm.w_s_to_w / self.V0
            np.add.at(gP, bars[:, 1], wv * a[:, None] * e)
            np.add.at(gP, bars[:, 0], -wv * a[:, None] * e)
            ga += wv * L[self.s_idx]
            gc = self._adjoint_grad(st, st["sol"].u[:, None])[0]  # dC/dz = −uᵀ dK u
            gc *= prm.w_s_to_w * prm.alpha / self.C0
        # sparsity
        if self.ns and prm.w_sparse:
            t = a[self.s_idx] / self.a_max
            q = t * t + prm.sparse_eps**2
            terms["sparsity"] = prm.w_sparse * float(np.sum(q ** (1 / prm.gamma))) / self.ns
            if grad:
                ga += (prm.w_sparse / self.ns * (1 / prm.gamma) * q ** (1 / prm.gamma - 1)
                       * 2 * t / self.a_max)
        # target
        if self.planes is not None and prm.w_target > 0:
            q, n, w = self.planes
            r = np.sum(n * (P - q), axis=1)
            c = prm.w_target / (self.k * self.h**2)
            terms["target"] = c * float(np.sum(w * r * r))
            if grad:
                gP += 2 * c * (w * r)[:, None] * n
        # regularity
        for name, term in zip(("reg_length", "reg_sine", "reg_cosine"), self.terms, strict=True):
            v, g = self._fixed(name, lambda term=term: term.value_grad(P))
            terms[name] = v
            if grad:
                gP += g
        # artistic
        if isinstance(self.art, DensityTarget):
            v, g = self.art.value_grad(P, grad=grad)
            terms["artistic"] = prm.w_art * v
            if grad:
                gP += prm.w_art * g
        elif self.art is not None:
            c = prm.w_art / self.k
            phi, gphi = self.art.value_grad(P)
            terms["artistic"] = -c * float(np.sum(phi - self.art_phi0))
            if grad:
                gP -= c * gphi
        if not grad:
            return terms, None
        g = np.r_[gP.reshape(-1) * self.s_p, ga * self.a_max] + gc
        return terms, g

    def objective(self, z):
        return float(sum(self._objective(z, grad=False)[0].values()))

    def gradient(self, z):
        return self._objective(z, grad=True)[1]

    # -- constraints -------------------------------------------------------------------------
    def _stress_values(self, st):
        """σ (b,) linear axial stress and σ_cr (b,) at the cached design."""
        sig, _ = axial_stress(st["P"], self.frame.bars, st["sol"].u, self.E)
        scr = buckling_stress(self.frame, st["P"], self.a_ref, self.prm.fab.K_buckling)
        return sig, scr

    def _ks(self, sig, scr):
        """KS aggregate of [σ/σ_y − 1, −σ/σ_y − 1, (−σ − σ_cr)/σ_y] and its weights."""
        rho = self.prm.ks_rho
        g = np.r_[sig / self.sy - 1, -sig / self.sy - 1, (-sig - scr) / self.sy]
        gm = g.max()
        e = np.exp(rho * (g - gm))
        ks = gm + np.log(e.sum()) / rho
        w = (e / e.sum()).reshape(3, -1)
        return ks, w

    def _stress_rows(self, z):
        if self.prm.strength == "combined":
            return self._combined_rows(z)
        st = self._solve(z)
        sig, scr = self._stress_values(st)
        sig = sig * self.lf
        ks, _ = self._ks(sig, scr)
        c = self.crit
        return np.r_[sig[c] / self.sy, (-sig[c] - scr[c]) / self.sy, ks]

    def _combo_grad(self, st, Ws: np.ndarray, Wc: np.ndarray) -> np.ndarray:
        """Gradients wrt z of Σ_b Ws[b, r] σ_b + Wc[b, r] σ_cr,b for every column r -> (r, n)."""
        P, u = st["P"], st["sol"].u
        bars = self.frame.bars
        U = u.reshape(-1, 6)[:, :3]
        d = P[bars[:, 1]] - P[bars[:, 0]]
        du = U[bars[:, 1]] - U[bars[:, 0]]
        L2 = np.sum(d * d, axis=1)
        dd = np.sum(d * du, axis=1)
        r = Ws.shape[1]
        # adjoint right-hand sides Σ_b Ws[b, r] ∂σ_b/∂u
        Gu = np.zeros((self.k, 6, r))
        cu = (self.E * d / L2[:, None])[:, :, None] * Ws[:, None, :]  # (b, 3, r)
        np.add.at(Gu[:, :3], bars[:, 1], cu)
        np.add.at(Gu[:, :3], bars[:, 0], -cu)
        lam = st["sol"].solve(Gu.reshape(6 * self.k, r))
        J = self._adjoint_grad(st, lam)  # (r, n)
        # explicit ∂σ/∂p and ∂σ_cr/∂p
        gj = self.E * (du / L2[:, None] - 2 * (dd / L2**2)[:, None] * d)  # dσ/dp_j
        scr = buckling_stress(self.frame, P, self.a_ref, self.prm.fab.K_buckling)
        gcr = (-2 * scr / L2)[:, None] * d  # dσ_cr/dp_j
        ex = gj[:, :, None] * Ws[:, None, :] + gcr[:, :, None] * Wc[:, None, :]  # (b, 3, r)
        Gp = np.zeros((self.k, 3, r))
        np.add.at(Gp, bars[:, 1], ex)
        np.add.at(Gp, bars[:, 0], -ex)
        J[:, :3 * self.k] += Gp.transpose(2, 0, 1).reshape(r, -1) * self.s_p
        return J

    def stress_jacobian(self, z) -> np.ndarray:
        """(m_stress, n) dense Jacobian of the stress rows."""
        if self.prm.strength == "combined":
            return self._combined_jacobian(z)
        st = self._solve(z)
        sig, scr = self._stress_values(st)
        nb, c = self.nb, self.crit
        nc = len(c)
        Ws = np.zeros((nb, 2 * nc + 1))
        Wc = np.zeros((nb, 2 * nc + 1))
        Ws[c, np.arange(nc)] = 1 / self.sy
        Ws[c, nc + np.arange(nc)] = -1 / self.sy
        Wc[c, nc + np.arange(nc)] = -1 / self.sy
        _, w = self._ks(sig * self.lf, scr)
        Ws[:, -1] = (w[0] - w[1] - w[2]) / self.sy
        Wc[:, -1] = -w[2] / self.sy
        return self._combo_grad(st, Ws * self.lf, Wc)

    # -- combined strength rows (strength="combined") ---------------------------------------
    # Per critical bar: von Mises at both ends /σ_y − 1 (outer-fibre axial + amplified bending,
    # torsion) and Euler member buckling (−σ_N − σ_cr)/σ_y, at load_factor × the design load;
    # one KS row over all 3b of them; with global_buckling one row lf·μ − 1 (μ = 1/λ, λ the
    # global buckling factor at the design load). Adjoint sensitivities: the rows depend on u
    # through the bars' end forces (one adjoint per row); the eigenvalue by
    # dμ = −μ φᵀ dK φ − φᵀ dK_g φ (φᵀKφ = 1), K_g depending on u through the axial forces
    # (one more adjoint).
    def _combined_state(self, st, derivatives: bool = True):
        """Cached per-bar rows q (b, 3) at lf × the load and (``derivatives``) their partial
        derivatives: (q,) or (q, dPi, dPj, dA, dU)."""
        key = "q" if derivatives else "q_val"
        if st.get(key) is None:
            from .strength import bar_rows, bar_rows_derivatives

            fn = bar_rows_derivatives if derivatives else bar_rows
            P, bars = st["P"], self.frame.bars
            ue = st["sol"].u[bar_dofs(bars)] * self.lf
            out = fn(P[bars[:, 0]], P[bars[:, 1]], st["ae"], self.a_ref, ue, self.E,
                     self.frame.material["G"], self.prm.fab.K_buckling, self.sy)
            st[key] = out if derivatives else (out,)
        return st[key]

    def _global_state(self, st):
        """Cached global buckling (μ = 1/λ, φ) at the design load of the current design."""
        if st.get("gb") is None:
            from .buckling import (
                axial_forces,
                buckling_eigen,
                geometric_matrices,
                interface_stiffness,
            )

            P, bars = st["P"], self.frame.bars
            N = axial_forces(self.frame, st["sol"], P)
            Gm = geometric_matrices(P[bars[:, 0]], P[bars[:, 1]], st["ae"])
            Kg = assemble(N[:, None, None] * Gm, bars, self.k)
            # a unit: the neighbours' condensed stiffness at the cuts (constant in z)
            if not hasattr(self, "_S_iface"):
                self._S_iface = interface_stiffness(self.frame)
            S = self._S_iface
            K, lu = (st["sol"].K, st["sol"].lu) if S is None else (st["sol"].K + S, None)
            mu, ph, _ = buckling_eigen(K, Kg, st["sol"].free, lu)
            st["gb"] = (mu, ph)
        return st["gb"]

    def _whole_target_factor(self) -> float:
        """``whole_target`` (a unit of a decomposed structure): the load factor of this unit's
        rows that corresponds to ``whole_target`` on the whole, λ⁰_unit · whole_target / λ_whole
        (λ_whole from ``attrs['whole_collapse_factor']``, frame.size_rebar's; without it
        whole_target itself). A unit under its handed-over loads is several times stronger
        than the whole (stool: units 9.9-14.2, whole 3.31): rows at the plain safety factor
        let the units thin until the reassembled whole held 0.48. 0 when off."""
        wt = float(self.prm.whole_target)
        if not wt > 0:
            return 0.0
        lw = self.frame.attrs.get("whole_collapse_factor")
        if lw is None or not float(lw) > 0 or self.collapse0 is None:
            return wt
        return float(self.collapse0) * wt / float(lw)

    @staticmethod
    def _combined_g(q):
        return np.stack([q[:, 0] - 1.0, q[:, 1] - 1.0, q[:, 2]], axis=1)

    def _vanish(self, st) -> np.ndarray | None:
        """(b,) factors t of the vanishing-constraint form (free topology): a straight bar's
        stress rows are t·g ≤ 0 with t = a/a_max its area fraction (1 for continuous bars), so
        a bar on its way out no longer has to meet the stress bounds at the reference section
        (the singular optimum of stress-constrained topology optimization: with plain rows g ≤ 0
        IPOPT could not thin any straight bar); a bar that stays (t ≈ 1) meets them exactly.
        None with fixed topology or ``vanishing`` off."""
        if self.prm.fixed_topology or not self.prm.vanishing or not self.ns:
            return None
        t = np.ones(self.nb)
        t[self.s_idx] = st["a"][self.s_idx] / self.a_max
        return t

    def _ks_rows(self, G):
        """KS aggregate of the rows G (b, 3) and its weights (b, 3)."""
        rho = self.prm.ks_rho
        g = G.reshape(-1)
        gm = g.max()
        e = np.exp(rho * (g - gm))
        return gm + np.log(e.sum()) / rho, (e / e.sum()).reshape(G.shape)

    def _init_combined_rows(self, sol0) -> tuple[np.ndarray, np.ndarray]:
        """The combined rows' screening, load factor and bounds (see _init_stress_rows)."""
        from .buckling import global_buckling
        from .strength import bar_rows, combined_stress, member_buckling_factors, yield_factors

        frame, prm = self.frame, self.prm
        # the rows' stresses (reference sections, the analysed design's strains)
        st0 = combined_stress(frame, sol0, a_ref=self.a_ref, K=prm.fab.K_buckling)
        lam = [float(yield_factors(st0, self.sy).min()),
               float(member_buckling_factors(st0).min())]
        lam_g = float("inf")
        if prm.global_buckling:
            lam_g = global_buckling(frame, area=sol0.area, sol=sol0).factor
        self.collapse0 = min(lam + [lam_g])
        lf = float(prm.load_factor)
        if prm.keep_collapse:
            lf = max(lf, self.collapse0 * (1.0 + prm.collapse_margin))
        lf = max(lf, self._whole_target_factor())
        self.lf = lf
        # the global row (an eigensolve per design) only where it could matter: lf/λ⁰ above
        # global_screen (frame.check reports the final frame's global buckling in any case)
        self.gb_row = bool(prm.global_buckling) and lf / lam_g >= prm.global_screen
        P0, bars = self.P0, frame.bars
        q0 = np.real(bar_rows(P0[bars[:, 0]], P0[bars[:, 1]], sol0.area, self.a_ref,
                              sol0.u[bar_dofs(bars)] * lf, self.E, frame.material["G"],
                              prm.fab.K_buckling, self.sy))
        ratio0 = np.maximum(np.maximum(q0[:, 0], q0[:, 1]), -st0.sigma_N * lf / st0.sigma_cr)
        self.crit = np.flatnonzero(ratio0 >= prm.stress_screen)
        nc = len(self.crit)
        self.m_stress = 3 * nc + 1 + int(self.gb_row)
        cl = np.r_[np.full(self.m_fab, -2e19), np.full(self.m_stress, -2e19)]
        cu = np.r_[np.zeros(self.m_fab), np.zeros(self.m_stress)]
        self.ks_shift = 0.0
        if prm.keep_collapse or self._ks_slack:
            G0 = self._combined_g(q0)
            t0 = None
            if not prm.fixed_topology and prm.vanishing and self.ns:
                t0 = np.ones(self.nb)
                t0[self.s_idx] = np.clip(frame.area[self.s_idx] / self.a_max, 0, 1)
            ks0, _ = self._ks_rows(self._ks_vanish(G0, t0))
            if t0 is not None:
                G0 = G0 * t0[:, None]
            self.ks_shift = float(max(0.0, ks0 - G0.max()))
            cu[self.m_fab + 3 * nc] = self.ks_shift
        return cl, cu

    def _ks_vanish(self, G: np.ndarray, t: np.ndarray | None) -> np.ndarray:
        """The KS row's arguments: G, or with vanishing factors t, G + log(t)/ρ (KS =
        (1/ρ) log Σ t_b e^{ρ g_b}: each bar counts with its area fraction). The per-bar rows
        t·g of vanished bars are 0, and KS over zeros is log(count)/ρ > 0: KS(t·g) ≤ 0 kept
        every straight bar above a few per cent of a_max (stool unit: 7 removed instead of 21).
        A bar at t keeps its rows to within log(1/t)/ρ (0.014 at t = 0.5, ρ = 50)."""
        if t is None:
            return G
        return G + np.log(np.maximum(t, 1e-300))[:, None] / self.prm.ks_rho

    def _combined_rows(self, z):
        st = self._solve(z)
        G = self._combined_g(np.real(self._combined_state(st, derivatives=False)[0]))
        t = self._vanish(st)
        ks, _ = self._ks_rows(self._ks_vanish(G, t))
        if t is not None:
            G = G * t[:, None]
        c = self.crit
        rows = [G[c, 0], G[c, 1], G[c, 2], [ks]]
        if self.gb_row:
            rows.append([self.lf * self._global_state(st)[0] - 1.0])
        return np.concatenate(rows)

    def _combined_jacobian(self, z) -> np.ndarray:
        st = self._solve(z)
        q, dPi, dPj, dA, dU = self._combined_state(st)
        G = self._combined_g(np.real(q))
        t = self._vanish(st)
        nb, c = self.nb, self.crit
        nc = len(c)
        r = 3 * nc + 1
        W = np.zeros((nb, 3, r))  # d(row)/d(g): unit weights (× t), the KS weights
        for col in range(3):
            W[c, col, col * nc + np.arange(nc)] = 1.0
        p = self._ks_rows(self._ks_vanish(G, t))[1]
        if t is None:
            W[:, :, -1] = p
            J = self._weighted_rows_grad(st, W, dPi, dPj, dA, dU * self.lf)
        else:
            # per-bar rows: d(t g) = t dg + g dt; KS: dKS = Σ p dg + Σ_c p_c dt/(ρ t);
            # dt/dz_a = 1 for the bar's own area variable
            Wg = W * t[:, None, None]
            Wg[:, :, -1] = p
            J = self._weighted_rows_grad(st, Wg, dPi, dPj, dA, dU * self.lf)
            s = self.s_idx
            J[:-1, 3 * self.k:] += np.einsum("scr,sc->rs", W[s, :, :-1], G[s])
            J[-1, 3 * self.k:] += p[s].sum(axis=1) / (self.prm.ks_rho
                                                      * np.maximum(t[s], 1e-300))
        if self.gb_row:
            J = np.vstack([J, self.lf * self._mu_grad(st)[None]])
        return J

    def _weighted_rows_grad(self, st, W, dPi, dPj, dA, dU) -> np.ndarray:
        """(r, n) gradients of Σ_b,c W[b, c, r] q_bc (q: per-bar rows with partials dPi, dPj
        (b, 3, 3), dA (b, 3), dU (b, 3, 12) wrt the end displacements)."""
        bars = self.frame.bars
        r = W.shape[2]
        rhs = np.zeros((6 * self.k, r))
        np.add.at(rhs, bar_dofs(bars), np.einsum("bcr,bcj->bjr", W, dU))
        J = self._adjoint_grad(st, st["sol"].solve(rhs))  # −λᵀ (dK/dz) u, K λ = rhs
        Gp = np.zeros((self.k, 3, r))
        np.add.at(Gp, bars[:, 0], np.einsum("bcr,bcx->bxr", W, dPi))
        np.add.at(Gp, bars[:, 1], np.einsum("bcr,bcx->bxr", W, dPj))
        J[:, :3 * self.k] += Gp.transpose(2, 0, 1).reshape(r, -1) * self.s_p
        s = self.s_idx
        J[:, 3 * self.k:] += np.einsum("scr,sc->rs", W[s], dA[s]) * self.a_max
        return J

    def _quad_dK(self, st, v) -> np.ndarray:
        """(n,) vᵀ (dK/dz) v."""
        dKp, dKa = self._dK(st)
        bars = self.frame.bars
        ve = v[bar_dofs(bars)]
        G = np.zeros((self.k, 3))
        if dKp is not None:
            gp = np.einsum("bi,bcij,bj->bc", ve, dKp, ve)
            np.add.at(G, bars[:, 0], gp[:, :3])
            np.add.at(G, bars[:, 1], gp[:, 3:])
        s = self.s_idx
        ga = np.einsum("si,sij,sj->s", ve[s], dKa[s], ve[s])
        return np.r_[G.reshape(-1) * self.s_p, ga * self.a_max]

    def _mu_grad(self, st) -> np.ndarray:
        """(n,) dμ/dz = −μ φᵀ(dK/dz)φ − φᵀ(dK_g/dz)φ (φᵀKφ = 1)."""
        from .buckling import geometric_energy_derivatives

        mu, ph = self._global_state(st)
        P, bars = st["P"], self.frame.bars
        dofs = bar_dofs(bars)
        _, w, dPi, dPj, dA, dN = geometric_energy_derivatives(
            P[bars[:, 0]], P[bars[:, 1]], st["ae"], st["sol"].u[dofs], ph[dofs], self.E,
            self.frame.material["G"])
        # φᵀ dK_g φ: explicit (positions, areas at fixed u) + through u (adjoint of N)
        Gp = np.zeros((self.k, 3))
        np.add.at(Gp, bars[:, 0], dPi)
        np.add.at(Gp, bars[:, 1], dPj)
        g_kg = np.r_[Gp.reshape(-1) * self.s_p, dA[self.s_idx] * self.a_max]
        rhs = np.zeros(6 * self.k)
        np.add.at(rhs, dofs, w[:, None] * dN)
        eta = st["sol"].solve(rhs)
        g_kg = g_kg + self._adjoint_grad(st, eta[:, None])[0]
        return -mu * self._quad_dK(st, ph) - g_kg

    def _iface_rows(self, st):
        return self.iface_M @ (st["sol"].u[self.iface] - self.iface_u0)

    def iface_jacobian(self, z) -> np.ndarray:
        """(m_iface, n): M du_D/dz with du_D/dz = −e_Dᵀ K⁻¹ (dK/dz) u (adjoints with the
        rows of M as right-hand sides: one per cut DOF)."""
        st = self._solve(z)
        R = np.zeros((6 * self.k, self.m_iface))
        R[self.iface] = self.iface_M.T
        lam = st["sol"].solve(R)
        return self._adjoint_grad(st, lam)

    def _fixed(self, key: str, fn):
        """fn() once while the nodes are fixed (fix_nodes: the fabrication rows, their
        Jacobian and the regularity terms depend on the nodes only), else every call."""
        if not self.fixed_nodes:
            return fn()
        cache = self.__dict__.setdefault("_fixed_cache", {})
        if key not in cache:
            cache[key] = fn()
        return cache[key]

    def _fab_rows(self, P):
        g = self.fab.evaluate(P)
        if self.m_xks:
            g = np.r_[g, self._xks(P, grad=False)[0]]
        return g

    def _fab_jacobian(self, P):
        parts = [self.fab.jacobian(P) * self.s_p]
        if self.m_xks:
            parts.append(self._xks(P)[1])
        return np.concatenate(parts)

    def constraints(self, z):
        st = self._solve(z)
        g = self._fixed("fab", lambda: self._fab_rows(st["P"]))
        if self.prm.stress:
            g = np.r_[g, self._stress_rows(z)]
        if self.m_iface:
            g = np.r_[g, self._iface_rows(st)]
        if self.m_surf:
            g = np.r_[g, self._surface_rows(st["P"])]
        viol = float(max(0.0, np.max(np.r_[g - self.cu, self.cl - g, 0.0])))
        self._last_eval = (np.array(z, float), viol)
        return g

    def jacobianstructure(self):
        return self.rows, self.cols

    def jacobian(self, z):
        st = self._solve(z)
        parts = [self._fixed("fab_jac", lambda: self._fab_jacobian(st["P"]))]
        if self.prm.stress:
            parts.append(self.stress_jacobian(z).reshape(-1))
        if self.m_iface:
            parts.append(self.iface_jacobian(z).reshape(-1))
        if self.m_surf:
            parts.append(self.planes[1][self.surf_nodes].reshape(-1) * self.s_p)
        return np.concatenate(parts)

    def violation(self, z) -> float:
        g = self.constraints(z)
        return float(max(0.0, np.max(np.r_[g - self.cu, self.cl - g, 0.0])))

    def intermediate(self, alg_mod, iter_count, obj_value, inf_pr, inf_du, mu, d_norm,
                     regularization_size, alpha_du, alpha_pr, ls_trials):
        self.history.append({"iter": int(iter_count), "objective": float(obj_value),
                             "inf_pr": float(inf_pr), "inf_du": float(inf_du), "mu": float(mu),
                             "time": time.perf_counter() - self._t0})
        # IPOPT 3.11 has no get_current_iterate: the last constraint evaluation before this
        # callback is (normally) the accepted iterate
        if self._last_eval is not None and self._last_eval[1] <= self.prm.fab.tol:
            self.last_feasible = self._last_eval[0]
        self.history[-1]["violation"] = (float(self._last_eval[1]) if self._last_eval
                                         is not None else None)
        if self._cancel is not None and self._cancel():
            return False
        return True

    # -- run ---------------------------------------------------------------------------------
    def solve(self, z0=None, cancel=None, warm: dict | None = None):
        """IPOPT from z0 (default the start); ``warm``: multipliers {lagrange, zl, zu} for
        a warm start (with the warm_start options in extra_options)."""
        import cyipopt

        self._cancel = cancel
        self._t0 = time.perf_counter()
        nlp = cyipopt.Problem(n=self.n, m=self.m, problem_obj=self, lb=self.lb, ub=self.ub,
                              cl=self.cl, cu=self.cu)
        self._ipopt = nlp
        for k, v in (("sb", "yes"), ("print_level", 0), ("hessian_approximation",
                                                         "limited-memory"),
                     ("max_iter", int(self.prm.max_iter)), ("tol", float(self.prm.tol)),
                     # convergence (issue #13): with L-BFGS the dual infeasibility stalls
                     # near 1e-4 and the primal one blips to 1e-6..1e-5 on the active
                     # fabrication/stress rows, so neither tol=1e-6 nor the old acceptable
                     # test (8 iterations in a row with violation <= 1e-7) was ever met: every
                     # table unit ran to the 150 cap. Accepting at frame.check's own row
                     # tolerance (fab.tol) with 3 iterations of relative objective change
                     # <= 1e-4, and 25 L-BFGS pairs instead of 6, stops a table unit after 91
                     # iterations and a stool unit after 111-121 (objective equal to 1e-5)
                     ("constr_viol_tol", 1e-8),
                     ("acceptable_constr_viol_tol", float(self.prm.fab.tol)),
                     ("mu_strategy", "adaptive"), ("bound_relax_factor", 0.0),
                     ("acceptable_tol", 1e-3), ("acceptable_iter", 3),
                     ("acceptable_obj_change_tol", 1e-4),
                     ("limited_memory_max_history", 25),
                     *self.extra_options.items()):
            nlp.add_option(k, v)
        z, info = nlp.solve(np.asarray(self.z0 if z0 is None else z0, float), **(warm or {}))
        return np.asarray(z, float), info


@dataclasses.dataclass
class OptResult:
    frame: Frame
    initial: Frame
    report: CheckResult
    history: list
    z: np.ndarray
    status: int
    message: str


def keep_connected(frame: Frame, keep: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Put removed bars back, thickest first, until every connected part of the kept bars
    holds a support: removing thin straight bars must not cut a piece of the frame loose (a
    short continuous bar held only by straight bars became a free 6-node part on the wall)."""
    from scipy.sparse.csgraph import connected_components

    keep = keep.copy()
    sup = frame.support_mask.any(axis=1)
    k = frame.n_nodes
    on_bars = np.zeros(k, bool)
    on_bars[frame.bars.ravel()] = True

    def parts():
        e = frame.bars[keep]
        g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(k, k))
        _, lab = connected_components(g, directed=False)
        held = np.zeros(lab.max() + 1, bool)
        held[lab[sup]] = True
        return lab, on_bars & ~held[lab]

    lab, loose = parts()
    for b in np.flatnonzero(~keep)[np.argsort(-a[~keep], kind="stable")]:
        if not loose.any():
            break
        i, j = frame.bars[b]
        if (loose[i] or loose[j]) and lab[i] != lab[j]:
            keep[b] = True
            lab, loose = parts()  # the parts change only when a bar goes back
    return keep


def letter_topology(frame: Frame, target, field, load_factor: float, *,
                    outside: float = 0.05, keep_density: float = 0.0, sigma: float = 0.05,
                    strength: str = "combined", a_max: float | None = None) -> tuple[Frame, dict]:
    """The letter by topology (issue #13, "letters a person sees"): remove the straight bars
    outside the letter that the structure does not need, so that the letter shows by the
    density of bars (the thesis's "variations in densities"), decided on the real frame.

    Candidates: the straight bars whose midpoint's nearest target vertex has the letter
    ``field`` below ``outside``, lowest first (stable: the frame's bar order on ties). Each is
    removed in turn if (1) no part of the frame comes loose (:func:`keep_connected`), (2) the
    governing collapse factor (:func:`collapse.collapse_load`, ``strength``) stays at least
    ``load_factor`` × 1.02, and (3) the straight-bar length per area (Gaussian ``sigma``) at
    every candidate's midpoint stays at least ``keep_density`` × that of ``frame`` (0: as many
    as the strength allows; 0.35 keeps about half of them, spread out). Nothing else changes:
    the fabrication rules hold as before (they are rules on the nodes and the bars left), so
    the frame stays fabricable and holds its load factor. Returns the frame without the bars
    (attrs['letter_removed_bars']: their end nodes) and figures."""
    from scipy.spatial import cKDTree

    from .collapse import collapse_load
    from .density import bar_density

    t0 = time.perf_counter()
    P = np.asarray(frame.nodes, float)
    st = np.flatnonzero(frame.straight)
    fig = {"letter_candidates": 0, "letter_removed": 0}
    if frame.loads is None or not np.any(frame.loads) or len(st) == 0:
        return frame, fig
    mid = 0.5 * (P[frame.bars[st, 0]] + P[frame.bars[st, 1]])
    _, iv = cKDTree(np.asarray(target.vertices, float)).query(mid)
    sb = np.asarray(field, float).reshape(-1)[iv]
    sel = sb < outside
    cand = st[sel][np.argsort(sb[sel], kind="stable")]
    fig["letter_candidates"] = int(len(cand))
    if len(cand) == 0:
        return frame, fig

    def sub(keep):
        return frame.replace(bars=frame.bars[keep], bar_kind=frame.bar_kind[keep],
                             area=frame.area[keep], diameter=frame.diameter[keep])

    def factor(keep) -> float:
        try:
            return float(collapse_load(sub(keep), a_max, criterion=strength).factor)
        except (KernelError, ValueError, np.linalg.LinAlgError):
            return 0.0  # a mechanism

    need = float(load_factor) * 1.02
    cm = 0.5 * (P[frame.bars[cand, 0]] + P[frame.bars[cand, 1]])
    rho0 = bar_density(cm, P[frame.bars[st, 0]], P[frame.bars[st, 1]], sigma)
    rho = rho0.copy()
    keep = np.ones(frame.n_bars, bool)
    for b in cand:
        contrib = bar_density(cm, P[frame.bars[[b], 0]], P[frame.bars[[b], 1]], sigma)
        if keep_density > 0 and np.any((rho - contrib < keep_density * rho0)
                                       & (contrib > 1e-3 * rho0)):
            continue
        kp = keep.copy()
        kp[b] = False
        if not np.array_equal(keep_connected(frame, kp, kp.astype(float)), kp):
            continue
        if factor(kp) >= need:
            keep, rho = kp, rho - contrib
    out = sub(keep)
    attrs = {k: v for k, v in frame.attrs.items() if k not in ("bar_values", "violations")}
    attrs["letter_removed_bars"] = frame.bars[~keep].tolist()
    fig.update({"letter_removed": int((~keep).sum()), "letter_factor": factor(keep),
                "letter_required": need, "letter_keep_density": float(keep_density),
                "letter_weight_before_kg": frame.weight(), "letter_weight_after_kg": out.weight(),
                "letter_time_s": time.perf_counter() - t0})
    return out.replace(attrs=attrs), fig


def _finalize(problem: FrameProblem, z: np.ndarray, prm: OptParams) -> tuple[Frame, list]:
    """Remove straight bars below the area threshold, set the rest to a_max."""
    f = problem.frame
    P, a = problem.design(z)
    keep = np.ones(f.n_bars, bool)
    if not prm.fixed_topology:
        keep[problem.s_idx] = a[problem.s_idx] >= prm.area_threshold * problem.a_max
        keep = keep_connected(f, keep, a)
    area = f.area.copy()
    area[problem.s_idx] = problem.a_max
    dia = f.diameter.copy()
    dia[problem.s_idx] = np.sqrt(4 * problem.a_max / np.pi)
    if not prm.fixed_topology and prm.stress and not keep.all():
        keep = _restore_strength(problem, P, area, dia, keep, a)
    removed = f.bars[~keep]
    out = _kept(f, P, area, dia, keep)
    return out, removed.tolist()


def _kept(f: Frame, P, area, dia, keep) -> Frame:
    attrs = {**{k: v for k, v in f.attrs.items() if k not in ("bar_values", "violations")},
             "removed_bars": f.bars[~keep].tolist()}  # a list: JSON-friendly in the files
    return f.replace(nodes=P, bars=f.bars[keep], bar_kind=f.bar_kind[keep], area=area[keep],
                     diameter=dia[keep], attrs=attrs)


def _restore_strength(problem: FrameProblem, P, area, dia, keep, a) -> np.ndarray:
    """Free topology: the bars below the threshold still carried a little in the relaxed
    problem, so removing them (and rounding the rest to a_max) can leave the frame short of
    the strength the rows held (measured: von Mises 1.015 σ_y on a stool unit). Put removed
    bars back, thickest first, the fewest (bisection on the count) with which the governing
    collapse factor (:func:`collapse.collapse_load`, the rows' criterion) reaches the rows'
    load factor, or the all-kept frame's factor when that is lower."""
    from .collapse import collapse_load

    f = problem.frame
    if f.loads is None or not np.any(f.loads):
        return keep

    def factor(kp) -> float:
        try:
            return float(collapse_load(_kept(f, P, area, dia, kp), problem.a_max,
                                       criterion=problem.prm.strength).factor)
        except (KernelError, ValueError, np.linalg.LinAlgError):
            return 0.0  # a mechanism

    need = min(float(problem.lf), factor(np.ones(f.n_bars, bool))) * (1 - 1e-9)
    if factor(keep) >= need:
        return keep
    out = np.flatnonzero(~keep)
    order = out[np.argsort(-a[out], kind="stable")]
    lo, hi = 1, len(order)  # restore order[:r]
    while lo < hi:
        mid = (lo + hi) // 2
        kp = keep.copy()
        kp[order[:mid]] = True
        if factor(kp) >= need:
            hi = mid
        else:
            lo = mid + 1
    kp = keep.copy()
    kp[order[:lo]] = True
    return kp


_BLAS_SYMBOLS = (("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
                 ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
                 ("openblas_set_num_threads", "openblas_get_num_threads"),
                 ("openblas_set_num_threads64_", "openblas_get_num_threads64_"))


class blas_threads:
    """Context manager: limit the loaded OpenBLAS libraries (numpy's and scipy's) to ``n``
    threads and restore them afterwards (threadpoolctl is not installed).

    The optimizer's dense solves are small (a few thousand unknowns): threaded OpenBLAS gains
    nothing there and on a loaded 2-core machine, or with several units optimizing in parallel
    worker processes, its spinning threads made a stool unit 5x slower (28 s against 6 s).
    """

    def __init__(self, n: int = 1) -> None:
        self.n = int(n)
        self._restore: list = []

    def __enter__(self):
        import ctypes

        try:
            paths = {ln.split()[-1] for ln in open("/proc/self/maps")
                     if "openblas" in ln.lower() and ln.rstrip().endswith(".so")}
        except OSError:
            paths = set()
        for path in sorted(paths):
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for set_name, get_name in _BLAS_SYMBOLS:
                if hasattr(lib, set_name) and hasattr(lib, get_name):
                    try:
                        old = int(getattr(lib, get_name)())
                        getattr(lib, set_name)(self.n)
                        self._restore.append((getattr(lib, set_name), old))
                    except Exception:  # pragma: no cover - an unexpected ABI
                        pass
                    break
        return self

    def __exit__(self, *exc):
        for fn, old in self._restore:
            try:
                fn(old)
            except Exception:  # pragma: no cover
                pass
        self._restore = []
        return False


def optimize_frame(frame: Frame, params: OptParams | None = None, target=None, art_field=None,
                   cancel=None, progress=None) -> OptResult:
    """Run IPOPT (``outer_iterations`` times, refreshing the target planes) and finalize
    (with OpenBLAS limited to one thread, see :class:`blas_threads`)."""
    with blas_threads(1):
        return _optimize_frame(frame, params, target, art_field, cancel, progress)


# warm restart after a crossing re-partition: the iterate and its multipliers as they were
# (IPOPT's default push of 1e-2 off the bounds and a fresh barrier of 0.1 undid the run: a
# restart so from 600 iterations on the letter wall I went back to the objective of iteration 10)
WARM_START = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
              "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
              "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9}


def _crossing_rounds(prob: FrameProblem, z: np.ndarray, prm: OptParams, cancel):
    """One IPOPT run of at most ``max_iter`` iterations on prob from z. With far crossing
    pairs in a KS row the run is stopped when one of them comes within half the near gap
    (:meth:`FrameProblem.crossing_stale`); the rows are then chosen again at that iterate
    (:meth:`FrameProblem.repartition_crossings`) and IPOPT continues warm from it, with its
    multipliers and barrier parameter, on the iterations left, at most
    ``crossing_repartition`` times. Returns (z, info, history, rounds)."""
    left = int(prm.max_iter)
    opts0 = dict(prob.extra_options)
    if prob.cross_split and prm.crossing_lbfgs_min > 0 and not prob.fixed_nodes:
        opts0.setdefault("limited_memory_init_val_min", float(prm.crossing_lbfgs_min))
    warm: dict | None = None
    history: list = []
    rounds: list = []
    mu = {"last": None}

    def stop() -> bool:
        if cancel is not None and cancel():
            return True
        if (len(rounds) < int(prm.crossing_repartition) and prob._last_eval is not None
                and prob.crossing_stale(prob._last_eval[0])):
            stop.stale = True
            return True
        return False

    while True:
        stop.stale = False
        prob.extra_options = {**opts0, "max_iter": left}
        if warm is not None:
            prob.extra_options.update({**WARM_START, "mu_init": mu["last"]})
        z_new, info = (prob.solve(z, stop) if warm is None
                       else prob.solve(z, stop, warm=warm))
        history += [dict(h, crossing_round=len(rounds)) for h in prob.history]
        n_it = len(prob.history)
        if prob.history:
            mu["last"] = float(prob.history[-1].get("mu", 1e-4))
        prob.history = []
        left -= max(n_it - 1, 1)
        if not stop.stale or left <= 0 or not np.all(np.isfinite(z_new)):
            prob.extra_options = opts0
            return z_new, info, history, rounds
        mp = prob.repartition_crossings(z_new)
        lam = np.zeros(prob.m)
        lam[mp["keep_new"]] = np.asarray(info["mult_g"])[mp["keep_old"]]
        warm = {"lagrange": lam, "zl": np.asarray(info["mult_x_L"]),
                "zu": np.asarray(info["mult_x_U"])}
        rounds.append({"iteration": len(history), "near_rows": mp["near_rows"],
                       "far_pairs": mp["far_pairs"]})
        z = z_new


def _ipopt_runs(prob: FrameProblem, z: np.ndarray, prm: OptParams, target, cancel,
                progress, stage: str, done: float = 0.0, share: float = 1.0):
    """``outer_iterations`` IPOPT runs on prob from z (refreshing the target planes between
    them), each with its crossing re-partitions (:func:`_crossing_rounds`); on a failed run
    the last feasible iterate. Returns (z, status, message, history, used_last)."""
    status, msg = 0, ""
    history = []
    used_last = False
    n_outer = 1 if prob.fixed_nodes else max(1, prm.outer_iterations)
    prob.crossing_rounds = []
    for outer in range(n_outer):
        if outer > 0 and prob.planes is not None:
            P, _ = prob.design(z)
            prob.planes = target_planes(target, P, prob.h)
            prob._cache_key = None
        z_new, info, hist, rounds = _crossing_rounds(prob, z, prm, cancel)
        history += [dict(h, outer=outer, stage=stage) for h in hist]
        prob.crossing_rounds += [dict(r, outer=outer, stage=stage) for r in rounds]
        status, msg = int(info["status"]), info["status_msg"]
        if isinstance(msg, bytes):
            msg = msg.decode()
        ok = (status in (0, 1) and bool(np.all(np.isfinite(z_new)))
              and (status == 0 or prob.violation(z_new) <= prm.fab.tol))
        if not ok:
            if np.all(np.isfinite(z_new)) and prob.violation(z_new) <= prm.fab.tol:
                z = z_new
            elif prob.last_feasible is not None:
                z = prob.last_feasible
                used_last = True
            break
        z = z_new
        if progress:
            progress(done + share * (outer + 1) / n_outer)
    return z, status, msg, history, used_last


def _stage_figures(prefix: str, status: int, msg: str, history: list, t: float) -> dict:
    """IPOPT's figures of a run (``prefix`` "" for the whole, "areas_"/"shape_" per stage):
    status, message, iterations, time (s), and its (scaled) dual infeasibility and constraint
    violation at the last iterate."""
    last = history[-1] if history else {"inf_du": float("nan"), "inf_pr": float("nan")}
    return {f"{prefix}ipopt_status": status, f"{prefix}ipopt_message": msg,
            f"{prefix}ipopt_iterations": len(history), f"{prefix}time_s": t,
            f"{prefix}kkt_dual_inf": float(last["inf_du"]),
            f"{prefix}kkt_constr_viol": float(last["inf_pr"])}


def _optimize_frame(frame: Frame, params: OptParams | None = None, target=None, art_field=None,
                    cancel=None, progress=None) -> OptResult:
    """Free topology with ``staged`` (the default): IPOPT first on the straight bars' areas
    alone at the initial geometry (the bars below area_threshold are removed, the strength
    restored as in :func:`_finalize`), then on the node positions of the kept bars with fixed
    topology, its stress rows at the area stage's load factor. In one run with both (staged
    False) IPOPT needed 360-500 iterations on a stool unit at w_sparse 0.1 and did not stop
    within 600 at the thesis's w_sparse 3 (the objective still falling, the result depending
    on round-off); each stage alone stops at IPOPT's acceptable level. ``max_iter`` is per
    stage; the area stage stops at ``areas_acceptable_tol`` (its dual infeasibility stalls at
    1e-2..1e-1 under L-BFGS while the objective is flat to 1e-6)."""
    prm = params or OptParams()
    t0 = time.perf_counter()
    # a density-mode letter with free topology: IPOPT on the shape with every bar, then the
    # letter's topology on the real frame (letter_topology). The area stage on the S wall (532
    # straight bars, each with its vanishing rows) had not finished its IPOPT run after 47 min
    letter = (not prm.fixed_topology and prm.art_mode == "density" and prm.w_art > 0
              and art_field is not None and target is not None)
    if letter:
        prm = dataclasses.replace(prm, fixed_topology=True)
    prob = FrameProblem(frame, prm, target, art_field)
    staged = bool(prm.staged) and not prm.fixed_topology and prob.ns > 0
    stage_fig: dict = {}
    removed_first: list | None = None
    if staged:
        prob.fix_nodes()
        prob.extra_options.update({"acceptable_tol": float(prm.areas_acceptable_tol),
                                   "acceptable_iter": 5})
        z, status, msg, history, used_last = _ipopt_runs(prob, prob.z0, prm, target, cancel,
                                                         progress, "areas", 0.0, 0.5)
        stage_fig.update(_stage_figures("areas_", status, msg, history,
                                        time.perf_counter() - t0))
        if status in (0, 1, -1):  # converged, or the cap with a usable iterate: the shape
            t1 = time.perf_counter()
            frame1, removed_first = _finalize(prob, z, prm)
            prm2 = dataclasses.replace(prm, fixed_topology=True, load_factor=prob.lf,
                                       whole_target=0.0, keep_collapse=False,
                                       a_max=prob.a_max)
            prob = FrameProblem(frame1, prm2, target, art_field, ks_slack=True)
            z, st2, msg2, hist2, used2 = _ipopt_runs(prob, prob.z0, prm2, target, cancel,
                                                     progress, "shape", 0.5, 0.5)
            stage_fig.update(_stage_figures("shape_", st2, msg2, hist2,
                                            time.perf_counter() - t1))
            history += hist2
            used_last = used_last or used2
            if status in (0, 1):
                status, msg = st2, msg2
            else:
                msg = f"area stage: {msg}; shape stage: {msg2}"
            prm = prm2
    else:
        z, status, msg, history, used_last = _ipopt_runs(prob, prob.z0, prm, target, cancel,
                                                         progress, "joint")
    terms = prob.objective_terms(z)
    out, removed = _finalize(prob, z, prm)
    if removed_first is not None:  # the bars the area stage removed
        removed = removed_first
        out = out.replace(attrs={**out.attrs, "removed_bars": list(removed)})
    letter_fig: dict = {}
    if letter:
        out, letter_fig = letter_topology(out, target, art_field, prob.lf,
                                          keep_density=prm.letter_keep_density,
                                          strength=prm.strength, a_max=prob.a_max)
        removed = [*removed, *out.attrs.get("letter_removed_bars", [])]
        out = out.replace(attrs={**out.attrs, "removed_bars": list(removed)})
        prm = dataclasses.replace(prm, fixed_topology=False)
    rep = check_report(out, prm.fab, stress=prm.stress, a_max=prob.a_max,
                       strength=prm.strength, title="frame.optimize")
    out = coloured(out)  # bars by the von Mises ratio the checks use; unchanged if a mechanism
    out = out.replace(attrs={**out.attrs, "violations": sorted({b for c in rep.checks.values()
                                                                for b in c.get("bars", [])})})
    init_rep = check_report(frame, prm.fab, stress=prm.stress, a_max=prob.a_max,
                            strength=prm.strength)
    fig = dict(rep.figures)
    fig.update({
        **_stage_figures("", status, msg, history, time.perf_counter() - t0),
        "fe_solves": prob.n_solves,
        "bars_before": frame.n_bars, "bars_after": out.n_bars,
        "straight_before": int(frame.straight.sum()), "straight_after": int(out.straight.sum()),
        "removed_bars": len(removed), "weight_before_kg": frame.weight(),
        "weight_after_kg": out.weight(), "a_max": prob.a_max,
        "initial_fabricable": init_rep.figures["fabricable"],
        "objective_terms": terms, "objective": float(sum(terms.values())),
        "last_feasible_used": used_last,
        "staged": staged, **stage_fig, "letter_topology": letter, **letter_fig,
    })
    report = CheckResult(title="frame.optimize", figures=fig, checks=rep.checks, table=rep.table)
    return OptResult(out, frame, report, history, z, status, msg)
