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
"""

from __future__ import annotations

import numpy as np

from fabflow.nodes.errors import KernelError

__all__ = ["bar_density", "density_ratio", "letter_density_metrics"]


def bar_density(points: np.ndarray, ends_a: np.ndarray, ends_b: np.ndarray, sigma: float,
                n_quad: int = 8, chunk: int = 2048) -> np.ndarray:
    """ρ at ``points`` (n, 3) of the segments (ends_a[i], ends_b[i]) (m, 3): length per area
    (1/m) with a 2D Gaussian kernel of standard deviation ``sigma`` (m)."""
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
