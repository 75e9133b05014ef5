"""Local straight-bar density of a frame on its surface, and how a letter shows in it.

The density at a point x is the straight bars' length per area around x, smoothed by a 2D
Gaussian of width ``sigma`` (one bar spacing, about 5 cm on the letter walls):

    ρ(x) = Σ_bars ∫_bar G_σ(|x − y|) dy,   G_σ(r) = exp(−r²/2σ²) / (2πσ²)   [m / m² = 1/m]

(the integral along each bar by Gauss–Legendre quadrature). Parallel straight bars a distance
s apart give ρ = 1/s away from the ends (by Poisson summation the ripple is
2 exp(−2π²σ²/s²) of the mean: 1.4 % for σ = s/2, 6e-9 for σ = s).

A letter "shows" when the density rises where the texture is high and not elsewhere:
:func:`letter_density_metrics` samples ρ of the initial and the optimized frame at the
surface's vertices and compares the ratio ρ_opt/ρ_init inside the letter (texture > 0.5) with
the ratio outside it (texture < 0.05), and correlates the texture with log(ratio).

As built a person sees every bar, continuous and straight: :func:`rebar_coverage` is the share
of the surface the bars cover (diameter × length per area, the same kernel) and
:func:`built_metrics` compares it inside and outside the letter, with no reference to the
initial frame.
"""

from __future__ import annotations

import numpy as np

from fabflow.nodes.errors import KernelError

__all__ = ["bar_density", "density_ratio", "letter_density_metrics", "rebar_coverage",
           "kernel_mass", "built_metrics", "DensityTarget"]


def bar_density(points: np.ndarray, ends_a: np.ndarray, ends_b: np.ndarray, sigma: float,
                n_quad: int = 8, chunk: int = 2048,
                weights: np.ndarray | None = None) -> np.ndarray:
    """ρ at ``points`` (n, 3) of the segments (ends_a[i], ends_b[i]) (m, 3): length per area
    (1/m) with a 2D Gaussian kernel of standard deviation ``sigma`` (m); with ``weights``
    (m,) each segment's length counts that many times (its diameter: the area it covers)."""
    X = np.asarray(points, float).reshape(-1, 3)
    A = np.asarray(ends_a, float).reshape(-1, 3)
    B = np.asarray(ends_b, float).reshape(-1, 3)
    if A.shape != B.shape:
        raise KernelError(f"bar_density: {len(A)} start points but {len(B)} end points")
    if not sigma > 0:
        raise KernelError(f"bar_density: sigma must be a positive length (m), got {sigma}")
    if len(A) == 0:
        return np.zeros(len(X))
    L = np.linalg.norm(B - A, axis=1)
    n_q = max(int(n_quad), int(np.ceil(4 * L.max() / sigma)))  # ≥ 4 nodes per sigma
    t, w = np.polynomial.legendre.leggauss(n_q)
    t, w = 0.5 * (t + 1), 0.5 * w
    Q = (A[:, None] + t[None, :, None] * (B - A)[:, None]).reshape(-1, 3)  # (m n_q, 3)
    if weights is not None:
        L = L * np.broadcast_to(np.asarray(weights, float).reshape(-1), L.shape)
    W = (L[:, None] * w[None]).reshape(-1)
    c = 1.0 / (2 * np.pi * sigma**2)
    out = np.zeros(len(X))
    tree = None
    try:
        from scipy.spatial import cKDTree

        tree = cKDTree(Q)
    except ImportError:  # pragma: no cover - scipy is a hard dependency
        pass
    cut = 6.0 * sigma  # the 2D Gaussian mass beyond: exp(-18) = 1.5e-8
    for lo in range(0, len(X), chunk):
        Xc = X[lo:lo + chunk]
        if tree is not None:
            D = tree.sparse_distance_matrix(cKDTree(Xc), cut, output_type="coo_matrix")
            g = W[D.row] * np.exp(-0.5 * (D.data / sigma) ** 2)
            out[lo:lo + chunk] = c * np.bincount(D.col, weights=g, minlength=len(Xc))
        else:  # pragma: no cover
            r2 = np.sum((Xc[:, None] - Q[None]) ** 2, axis=2)
            out[lo:lo + chunk] = c * (np.exp(-0.5 * r2 / sigma**2) @ W)
    return out


def _straight_segments(frame) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(frame.straight, bool)
    b = np.asarray(frame.bars)[s]
    P = np.asarray(frame.nodes, float)
    return P[b[:, 0]], P[b[:, 1]]


def density_ratio(vertices: np.ndarray, initial, optimized, sigma: float = 0.05,
                  min_density: float = 0.25) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ratio, ρ_init, ρ_opt) of the straight bars at the points ``vertices``; ratio is NaN
    where ρ_init is below ``min_density`` × its median (outside the frame, at its borders)."""
    X = np.asarray(vertices, float).reshape(-1, 3)
    r0 = bar_density(X, *_straight_segments(initial), sigma)
    r1 = bar_density(X, *_straight_segments(optimized), sigma)
    if not np.any(r0 > 0):
        raise KernelError("letter density: the initial frame has no straight bars near the "
                          "sample points (another surface, or a frame without straight bars?)")
    ok = r0 >= min_density * np.median(r0[r0 > 0])
    return np.where(ok, r1 / np.where(ok, r0, 1.0), np.nan), r0, r1


def letter_density_metrics(vertices: np.ndarray, texture: np.ndarray, initial, optimized,
                           sigma: float = 0.05, inside: float = 0.5, outside: float = 0.05,
                           min_density: float = 0.25) -> dict:
    """How the optimized frame's straight-bar density follows a texture (a letter).

    vertices: (n, 3) sample points (the wall's vertices); texture: (n,) in [0, 1];
    initial, optimized: Frames (same surface); sigma: Gaussian width (m).
    Vertices where the initial density is below ``min_density`` × its median (outside the
    frame, at its borders) are left out. Returns the mean ratio ρ_opt/ρ_init inside
    (texture > inside) and outside (texture < outside), their quotient ``contrast``, the
    Pearson correlation of texture and log(ratio) and the counts.
    """
    X = np.asarray(vertices, float).reshape(-1, 3)
    s = np.asarray(texture, float).reshape(-1)
    if s.shape[0] != X.shape[0]:
        raise KernelError(f"letter_density_metrics: {s.shape[0]} texture values for "
                          f"{X.shape[0]} vertices: give one value per vertex")
    ratio, r0, r1 = density_ratio(X, initial, optimized, sigma, min_density)
    ok = np.isfinite(ratio)
    ins = ok & (s > inside)
    out = ok & (s < outside)
    if not ins.any() or not out.any():
        raise KernelError(f"letter_density_metrics: {int(ins.sum())} vertices inside the "
                          f"letter (texture > {inside}) and {int(out.sum())} outside "
                          f"(texture < {outside}): the texture must have both")
    lr = np.log(np.maximum(ratio[ok], 1e-12))
    st = s[ok]
    pearson = float(np.corrcoef(st, lr)[0, 1]) if np.std(st) > 0 and np.std(lr) > 0 else 0.0
    m_in, m_out = float(np.mean(ratio[ins])), float(np.mean(ratio[out]))
    return {"ratio_inside": m_in, "ratio_outside": m_out, "contrast": m_in / m_out,
            "pearson_log_ratio": pearson, "n_inside": int(ins.sum()),
            "n_outside": int(out.sum()), "n_sampled": int(ok.sum()), "sigma": float(sigma),
            "density_initial_median": float(np.median(r0[ok])),
            "density_optimized_median": float(np.median(r1[ok]))}


def rebar_coverage(points: np.ndarray, frame, sigma: float) -> np.ndarray:
    """The share of the surface the frame's bars cover as built, seen from the front, around
    ``points`` (n, 3): every bar, continuous and straight alike, counted with the area it
    covers (diameter × length), smoothed by the Gaussian of :func:`bar_density` (width
    ``sigma``, m). Dimensionless, in [0, 1] while bars do not overlap (6 mm bars 5 cm apart:
    0.12); rebar is rebar, so this is what a person sees of the frame from a few metres."""
    P = np.asarray(frame.nodes, float)
    b = np.asarray(frame.bars)
    d = np.broadcast_to(np.asarray(frame.diameter, float).reshape(-1), (len(b),))
    return bar_density(points, P[b[:, 0]], P[b[:, 1]], sigma, weights=d)


def kernel_mass(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                sigma: float) -> np.ndarray:
    """∫_S G_σ(|x − y|) dy over the surface (vertices, faces) at ``points``, by vertex areas
    (a third of each adjacent triangle): 1 far inside, about 1/2 on a straight edge. Points
    with a mass near 1 are at least about 2σ from the surface's border, where a smoothed
    measure is not thinned by the kernel reaching past the edge."""
    from scipy.spatial import cKDTree

    V = np.asarray(vertices, float).reshape(-1, 3)
    F = np.asarray(faces, np.int64).reshape(-1, 3)
    X = np.asarray(points, float).reshape(-1, 3)
    ar = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]),
                              axis=1)
    A = np.bincount(F.reshape(-1), weights=np.repeat(ar / 3.0, 3), minlength=len(V))
    D = cKDTree(V).sparse_distance_matrix(cKDTree(X), 6.0 * sigma, output_type="coo_matrix")
    g = A[D.row] * np.exp(-0.5 * (D.data / sigma) ** 2) / (2 * np.pi * sigma**2)
    return np.bincount(D.col, weights=g, minlength=len(X))


def built_metrics(vertices: np.ndarray, faces: np.ndarray, texture: np.ndarray, initial,
                  optimized, sigma: float = 0.05, inside: float = 0.5, outside: float = 0.05,
                  min_mass: float = 0.95) -> dict:
    """How a letter shows in the frame as built (:func:`rebar_coverage`, every bar at its
    real diameter), initial and optimized: the mean coverage inside the letter (texture >
    ``inside``) over the mean outside it (< ``outside``), ``built_contrast``, and the Pearson
    correlation of texture and coverage, ``built_pearson``, at the surface's vertices at
    least about 2σ from its border (:func:`kernel_mass` ≥ ``min_mass``). Unlike
    :func:`letter_density_metrics` this compares with nothing but the frame itself: a
    letter that only the straight bars carry, while the continuous bars cover the wall
    evenly, shows far less here. On the letter wall S (6 mm, σ 5 cm) an S that reads at
    thumbnail size measured 1.93 / 0.91; one that read as rungs only, 1.48 / 0.71 (welds
    overlap and count twice here: a raster of the bars, which unites them, gave 1.83 / 0.90
    and 1.39 / 0.66)."""
    X = np.asarray(vertices, float).reshape(-1, 3)
    s = np.asarray(texture, float).reshape(-1)
    if s.shape[0] != X.shape[0]:
        raise KernelError(f"built_metrics: {s.shape[0]} texture values for {X.shape[0]} "
                          f"vertices: give one value per vertex")
    ok = kernel_mass(X, X, faces, sigma) >= min_mass
    ins, out = ok & (s > inside), ok & (s < outside)
    if not ins.any() or not out.any():
        raise KernelError(f"built_metrics: {int(ins.sum())} vertices inside the letter and "
                          f"{int(out.sum())} outside, away from the border: the texture must "
                          f"have both")
    res: dict = {}
    for key, fr in (("initial", initial), ("optimized", optimized)):
        c = rebar_coverage(X, fr, sigma)
        sfx = "" if key == "optimized" else "_initial"
        res[f"built_inside{sfx}"] = float(c[ins].mean())
        res[f"built_outside{sfx}"] = float(c[out].mean())
        res[f"built_contrast{sfx}"] = float(c[ins].mean() / c[out].mean())
        res[f"built_pearson{sfx}"] = (float(np.corrcoef(s[ok], c[ok])[0, 1])
                                      if np.std(c[ok]) > 0 and np.std(s[ok]) > 0 else 0.0)
    res["built_n_sampled"] = int(ok.sum())
    return res


class DensityTarget:
    """The letter as a target for the straight-bar density (the artistic term of
    ``frame.optimize`` with ``art_mode: density``): at sample points x_v of the surface

        f(P) = Σ_v (log(ρ(x_v; P) + ε) − log(ρ⁰_v + ε) − log(1 + gain · s_v))² / f⁰,

    ρ(x; P) = Σ_b L_b · mean_{y ∈ bar b} G_σ(|x − y|) the straight bars' length per area with
    their current lengths L_b = |p_j − p_i| (ends ``ends`` (m, 2) node indices, positions P):
    the quantity :func:`letter_density_metrics` measures, so the optimizer is rewarded only for
    what the measure sees. Counting each bar with its initial length (``lengths="initial"``)
    let the optimizer raise the target by drawing the continuous bars together (more bars per
    area, each shorter: the length per area stays), which on the letter wall I (a stroke along
    the continuous bars) was nearly all IPOPT did. With current lengths a stroke along the
    continuous bars gains by bars sliding in from its ends and by the continuous bar inside it
    zigzagging so that its straight bars run diagonally (longer, the insertion angles kept at
    the bends). ρ⁰ the initial frame's, s the
    texture at x_v in [0, 1], ε = 5 % of the median ρ⁰, f⁰ the value at the start (so f = 1
    there and ``w_art`` weighs it against the strength-to-weight term). It asks for ``1 + gain``
    × the initial density inside the letter and for the initial density outside it: the
    letter pulls straight bars in and the rest of the frame is held at its regular layout.
    Only samples where ρ⁰ is at
    least ``min_density`` × its median count (not outside the frame, nor at its borders),
    as in :func:`letter_density_metrics`. The quadrature has ``n_quad`` Gauss–Legendre
    nodes per bar; kernel pairs beyond ``cut`` σ are left out (weight below e^-8).
    """

    def __init__(self, points: np.ndarray, texture: np.ndarray, P0: np.ndarray,
                 ends: np.ndarray, sigma: float, gain: float = 0.5, n_quad: int = 6,
                 cut: float = 4.0, min_density: float = 0.25, lengths: str = "current") -> None:
        from scipy.spatial import cKDTree

        X = np.asarray(points, float).reshape(-1, 3)
        s = np.asarray(texture, float).reshape(-1)
        if s.shape[0] != X.shape[0]:
            raise KernelError(f"density target: {s.shape[0]} texture values for {X.shape[0]} "
                              "sample points: give one value per vertex of the target")
        if not np.all(np.isfinite(s)):
            raise KernelError("density target: the artistic field has non-finite values: give "
                              "finite values per vertex, e.g. field.texture's output")
        if not sigma > 0:
            raise KernelError(f"density target: sigma must be a positive length (m), got "
                              f"{sigma}")
        if not gain > -1:
            raise KernelError(f"density target: gain must exceed -1 (the density asked for "
                              f"inside the letter is 1 + gain times the initial), got {gain}")
        if lengths not in ("current", "initial"):
            raise KernelError(f"density target: lengths must be current or initial, got "
                              f"{lengths!r}")
        self.current = lengths == "current"
        self.ends = np.asarray(ends, np.int64).reshape(-1, 2)
        if len(self.ends) == 0:
            raise KernelError("density target: the frame has no straight bars, so there is no "
                              "straight-bar density to shape: use art_mode attract")
        self.sigma, self.cut = float(sigma), float(cut)
        t, w = np.polynomial.legendre.leggauss(int(n_quad))
        self.t, self.w = 0.5 * (t + 1), 0.5 * w
        P0 = np.asarray(P0, float)
        A, B = P0[self.ends[:, 0]], P0[self.ends[:, 1]]
        self.L0 = np.linalg.norm(B - A, axis=1)
        r0 = bar_density(X, A, B, self.sigma)
        pos = r0[r0 > 0]
        if pos.size == 0:
            raise KernelError("density target: no straight bar lies near the target surface")
        med = float(np.median(pos))
        ok = r0 >= min_density * med
        self.X, self.s = X[ok], np.clip(s[ok], 0.0, None)
        self.eps = 0.05 * med
        self.tree = cKDTree(self.X)
        self.goal = np.log(self._rho(P0)[0] + self.eps) + np.log1p(gain * self.s)
        self.f0 = 1.0
        f0 = self.value_grad(P0, grad=False)[0]
        self.f0 = f0 if f0 > 0 else 1.0

    def density(self, P: np.ndarray) -> np.ndarray:
        """ρ at the sample points for node positions P (1/m; kernel truncated at the cut as
        in :meth:`value_grad`)."""
        return self._rho(np.asarray(P, float))[0]

    def _rho(self, P: np.ndarray):
        # IPOPT asks for the objective and then its gradient at the same design: the kernel
        # pairs of the last positions are kept (one neighbour search per design, not two)
        key = P.tobytes()
        if key != getattr(self, "_last_key", None):
            self._last = self._rho_pairs(P)
            self._last_key = key
        return self._last

    def _rho_pairs(self, P: np.ndarray):
        from scipy.spatial import cKDTree

        A, B = P[self.ends[:, 0]], P[self.ends[:, 1]]
        nq = len(self.t)
        Q = (A[:, None] + self.t[None, :, None] * (B - A)[:, None]).reshape(-1, 3)
        D = cKDTree(Q).sparse_distance_matrix(self.tree, self.cut * self.sigma,
                                              output_type="coo_matrix")
        qi, v = D.row, D.col
        c = 1.0 / (2 * np.pi * self.sigma**2)
        b, iq = qi // nq, qi % nq
        # the kernel less its value at the cut, so that f stays continuous when a pair crosses
        # the cut (the gradient of the constant is zero; the density is off by e^-8 relative)
        E = B - A
        L = np.linalg.norm(E, axis=1) if self.current else self.L0
        g = c * self.w[iq] * L[b] * np.maximum(
            np.exp(-0.5 * (D.data / self.sigma) ** 2) - np.exp(-0.5 * self.cut**2), 0.0)
        rho = np.bincount(v, weights=g, minlength=len(self.X))
        return rho, Q, qi, v, b, iq, g, E, L

    def value_grad(self, P: np.ndarray, grad: bool = True) -> tuple[float, np.ndarray | None]:
        """f(P) and ∂f/∂P (k, 3) (None without ``grad``)."""
        P = np.asarray(P, float)
        rho, Q, qi, v, b, iq, g, E, L = self._rho(P)
        r = np.log(rho + self.eps) - self.goal
        f = float(np.sum(r * r)) / self.f0
        if not grad:
            return f, None
        dv = 2.0 * r / (rho + self.eps) / self.f0  # ∂f/∂ρ_v
        # ρ_v = Σ g(|x_v − y_q|), y_q = A + t_q (B − A): ∂g/∂y_q = g (x_v − y_q)/σ² (the
        # truncation's constant has no gradient; pairs beyond the cut have g = 0), so per
        # quadrature point ∂f/∂y_q = (Σ_v w x_v − y_q Σ_v w)/σ² with w = dv_v g: four sums
        # over the pairs (the wall S with every bar: 3.9 M pairs, 0.20 → 0.09 s)
        m, nq = len(self.ends), len(self.t)
        wd = g * dv[v]
        s1 = np.bincount(qi, weights=wd, minlength=m * nq)
        Xv = self.X[v]
        sX = np.stack([np.bincount(qi, weights=wd * Xv[:, a], minlength=m * nq)
                       for a in range(3)], axis=1)
        dQ = ((sX - Q * s1[:, None]) / self.sigma**2).reshape(m, nq, 3)
        gA = np.einsum("q,mqa->ma", 1.0 - self.t, dQ)
        gB = np.einsum("q,mqa->ma", self.t, dQ)
        if self.current:  # g ∝ L: ∂L/∂B = −∂L/∂A = E/L
            gl = s1.reshape(m, nq).sum(axis=1) / np.maximum(L, 1e-300)
            u = E / np.maximum(L, 1e-300)[:, None]
            gA -= gl[:, None] * u
            gB += gl[:, None] * u
        G = np.zeros_like(P)
        np.add.at(G, self.ends[:, 0], gA)
        np.add.at(G, self.ends[:, 1], gB)
        return f, G
