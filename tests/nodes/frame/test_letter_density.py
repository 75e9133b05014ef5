"""The local straight-bar density (bar length per area, Gaussian kernel) and the letter metrics
on synthetic frames with a known density, and the artistic attraction potential."""

import numpy as np
import pytest

from fabflow.nodes.errors import KernelError
from fabflow.nodes.frame.density import (
    bar_density,
    built_metrics,
    kernel_mass,
    letter_density_metrics,
    rebar_coverage,
)
from fabflow.nodes.frame.optimize import ArtPotential
from fabflow.nodes.frame.types import Frame
from fabflow.nodes.types import Mesh


def _parallel(y: np.ndarray, x0: float = -0.6, x1: float = 0.6):
    """Straight bars along x at heights y (z = 0)."""
    A = np.c_[np.full(len(y), x0), y, np.zeros(len(y))]
    B = np.c_[np.full(len(y), x1), y, np.zeros(len(y))]
    return A, B


def _grid_points(half: float, n: int) -> np.ndarray:
    g = np.linspace(-half, half, n)
    X, Y = np.meshgrid(g, g)
    return np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]


def test_parallel_bars_density_is_one_over_spacing():
    # bars s apart: ρ = 1/s (Poisson summation: ripple 2 exp(-2π²σ²/s²) = 6e-9 for σ = s)
    s = 0.05
    A, B = _parallel(np.arange(-11, 12) * s, -0.5, 0.5)
    X = _grid_points(0.2, 5)  # ≥ 5σ from the ends and the outermost bars
    rho = bar_density(X, A, B, sigma=s)
    assert np.allclose(rho, 1 / s, rtol=1e-6)
    # σ = s/2: the ripple is 2 exp(-π²/2) = 1.4 % of the mean, largest on a bar
    rho = bar_density(np.array([[0.0, 0.0, 0.0], [0.0, s / 2, 0.0]]), A, B, sigma=s / 2)
    assert rho[0] / (1 / s) - 1 == pytest.approx(2 * np.exp(-np.pi**2 / 2), rel=1e-2)
    assert rho[1] / (1 / s) - 1 == pytest.approx(-2 * np.exp(-np.pi**2 / 2), rel=1e-2)


def test_single_bar_closed_form():
    # one long bar: ρ at distance r = exp(-r²/2σ²)/(√(2π) σ) (the kernel's 6σ cut-off drops
    # a mass of e^-18 = 1.5e-8)
    A, B = np.array([[-1.0, 0, 0]]), np.array([[1.0, 0, 0]])
    sig = 0.05
    r = np.array([0.0, 0.03, 0.07])
    rho = bar_density(np.c_[np.zeros(3), r, np.zeros(3)], A, B, sig)
    assert np.allclose(rho, np.exp(-r**2 / (2 * sig**2)) / (np.sqrt(2 * np.pi) * sig),
                       rtol=3e-8)


def _frame(y_bars: np.ndarray) -> Frame:
    """Straight bars along x at heights y_bars between two continuous bars at x = ±0.6."""
    A, B = _parallel(y_bars)
    n = len(y_bars)
    P = np.r_[A, B]
    order = np.argsort(y_bars)
    chains = [order, n + order]
    straight = np.c_[np.arange(n), n + np.arange(n)]
    sup = np.zeros((2 * n, 6), bool)
    sup[order[0]] = sup[n + order[0]] = True
    return Frame.from_chains(P, chains, straight, diameter=0.006, supports=sup)


def test_letter_metrics_on_a_known_density_change():
    s = 0.05
    y0 = np.arange(-16, 17) * s
    # optimized: the bars with y > 0 twice as dense (spacing s/2), the rest unchanged
    y1 = np.r_[y0[y0 <= 0], np.arange(1, 33) * s / 2]
    X = _grid_points(0.3, 25)
    # the "letter": y > 3σ (1), outside: y < -3σ (0), the blurred step between them (0.3):
    # the ratio is 1 + Φ(y/σ) across the step, within 1 − Φ(3) = 1.3e-3 of 2 and 1 beyond 3σ
    tex = np.where(X[:, 1] > 3 * s, 1.0, np.where(X[:, 1] < -3 * s, 0.0, 0.3))
    m = letter_density_metrics(X, tex, _frame(y0), _frame(y1), sigma=s)
    assert m["ratio_inside"] == pytest.approx(2.0, abs=1.5e-3)
    assert m["ratio_outside"] == pytest.approx(1.0, abs=1.5e-3)
    assert m["contrast"] > 1.95
    assert m["pearson_log_ratio"] > 0.7  # (0.72: in the 0.3 band log(ratio) spans 0 ... log 2)
    # the same frame twice: no contrast, and log(ratio) = 0 has no correlation
    m0 = letter_density_metrics(X, tex, _frame(y0), _frame(y0), sigma=s)
    assert m0["contrast"] == pytest.approx(1.0) and m0["pearson_log_ratio"] == 0.0
    with pytest.raises(KernelError, match="texture values"):
        letter_density_metrics(X, tex[:-1], _frame(y0), _frame(y1))
    with pytest.raises(KernelError, match="inside the letter"):
        letter_density_metrics(X, np.zeros(len(X)), _frame(y0), _frame(y1))


def _plane(n: int = 31, half: float = 0.3) -> Mesh:
    g = np.linspace(-half, half, n)
    X, Y = np.meshgrid(g, g)
    V = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), \
        idx[1:, 1:].ravel()
    return Mesh(V, np.r_[np.c_[a, b, d], np.c_[a, d, c]])


def test_rebar_coverage_is_diameter_over_spacing():
    # parallel 6 mm bars s apart cover d/s of the surface (as ρ = 1/s above, times d); the
    # continuous bars at x = ±0.6 are 6σ from the nearest sample point (mass e^-18)
    s = 0.05
    fr = _frame(np.arange(-16, 17) * s)
    X = _grid_points(0.2, 5)
    assert np.allclose(rebar_coverage(X, fr, s), 0.006 / s, rtol=1e-6)
    # a bar twice as thick covers twice as much
    fr2 = fr.replace(diameter=np.full(fr.n_bars, 0.012))
    assert np.allclose(rebar_coverage(X, fr2, s), 0.012 / s, rtol=1e-6)


def test_kernel_mass_inside_on_an_edge_and_in_a_corner():
    # the Gaussian's mass over a square (lumped vertex areas, h = 0.4σ): 1 in the middle,
    # Φ(0) = 1/2 on a straight edge, 1/4 in a corner, Φ(2) = 0.97725 at 2σ from an edge.
    # Across an edge the lumped areas are the trapezoid rule, error h²/12·|f'| at the cut
    # (1.4e-3 at 2σ: f' = 2φ(2)/σ² there); a corner vertex has 1 or 2 triangles, not 1/4 of
    # a square (2e-3): 3e-3 covers both
    mesh = _plane(31, 0.3)
    sig = 0.05
    X = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.3, 0.3, 0.0], [0.2, 0.0, 0.0]])
    m = kernel_mass(X, mesh.vertices, mesh.faces, sig)
    assert m == pytest.approx([1.0, 0.5, 0.25, 0.97725], abs=3e-3)


def test_built_metrics_see_every_bar():
    # the top half with its straight bars twice as dense: coverage d/s → 2d/s, so the
    # letter (y > 3σ) shows 2 × as built; the same frame twice shows nothing
    s = 0.05
    mesh = _plane(31, 0.3)
    V = mesh.vertices
    y0 = np.arange(-16, 17) * s
    y1 = np.r_[y0[y0 <= 0], np.arange(1, 33) * s / 2]
    tex = np.where(V[:, 1] > 3 * s, 1.0, np.where(V[:, 1] < -3 * s, 0.0, 0.3))
    m = built_metrics(V, mesh.faces, tex, _frame(y0), _frame(y1), sigma=s)
    assert m["built_contrast"] == pytest.approx(2.0, abs=2e-3)
    assert m["built_inside"] == pytest.approx(2 * 0.006 / s, rel=2e-3)
    assert m["built_contrast_initial"] == pytest.approx(1.0, abs=1e-6)
    # the bars are long lines here: coverage d Σ_i φ((y − y_i)/σ)/σ (about d/s (1 + Φ(y/σ))):
    # its Pearson with the texture over the sampled vertices, most of them in the 0.3 band
    from scipy.stats import norm

    ok = np.all(np.abs(V[:, :2]) <= 0.2 + 1e-9, axis=1)
    lines = norm.pdf((V[ok, 1][:, None] - y1[None]) / s).sum(axis=1)
    expect = np.corrcoef(tex[ok], lines)[0, 1]
    assert m["built_pearson"] == pytest.approx(expect, abs=1e-6)
    # only vertices about 2σ inside the border are sampled (|x|, |y| ≤ 0.2: 21 × 21)
    assert m["built_n_sampled"] == 21 * 21
    with pytest.raises(KernelError, match="texture values"):
        built_metrics(V, mesh.faces, tex[:-1], _frame(y0), _frame(y1))
    with pytest.raises(KernelError, match="inside the letter"):
        built_metrics(V, mesh.faces, np.zeros(len(V)), _frame(y0), _frame(y1))


def test_built_coverage_matches_a_raster_of_the_bars():
    # independent: bench_letters's ink_image draws every bar at its real width into a 1.5 mm
    # raster (welds united, antialiased), blurred by the same Gaussian; the two agree where
    # bars do not overlap: straight bars at jittered heights (at least 1.6 cm apart) between
    # two continuous bars
    from scipy.ndimage import gaussian_filter, map_coordinates

    from bench.bench_letters import INK_PX, ink_image
    from bench.bench_letters import _plane as front_plane
    from fabflow.nodes.types import ScalarField

    rng = np.random.default_rng(3)
    fr = _frame(np.arange(-14, 15) * 0.028 + rng.uniform(-0.006, 0.006, 29))
    mesh = _plane(61, 0.6)
    fld = ScalarField(np.zeros(len(mesh.vertices)), "vertex", mesh)
    img, lo = ink_image(fr, fld, INK_PX)
    _, _, u, v = front_plane(fld)
    X = _grid_points(0.25, 11)
    ink = map_coordinates(gaussian_filter(img, 0.05 / INK_PX, mode="constant"),
                          [(X @ v - lo[1]) / INK_PX, (X @ u - lo[0]) / INK_PX], order=1)
    # the raster's antialiasing and pixel rounding of a 4-pixel line: 3 % of d
    assert rebar_coverage(X, fr, 0.05) == pytest.approx(ink, rel=0.03)


def test_art_potential_is_a_local_smoothing_of_the_field():
    mesh = _plane()
    # a linear field is reproduced exactly away from the border (symmetric kernel)
    s = 2.0 + 3.0 * mesh.vertices[:, 0]
    pot = ArtPotential(mesh, s, sigma=0.03)
    P = np.array([[0.0, 0.0, 0.0], [0.05, -0.04, 0.0], [0.1, 0.1, 0.002]])
    phi, g = pot.value_grad(P)
    assert np.allclose(phi, 2.0 + 3.0 * P[:, 0], atol=1e-9)
    # ∇φ = 3 Var_w(x)/σ²: the kernel cut at 5σ loses (1 + 12.5) e^-12.5 = 5e-5 of the variance
    assert np.allclose(g[:, 0], 3.0 * (1 - 13.5 * np.exp(-12.5)), rtol=1e-5)
    assert np.allclose(g[:, 1], 0.0, atol=1e-6)
    # a step: ∇φ points into the letter near its edge and vanishes a few σ away
    step = (mesh.vertices[:, 0] > 0).astype(float)
    pot = ArtPotential(mesh, step, sigma=0.02)
    phi, g = pot.value_grad(np.array([[-0.01, 0, 0], [0.01, 0, 0], [-0.15, 0, 0],
                                      [0.15, 0, 0]]))
    assert g[0, 0] > 5 and g[1, 0] > 5
    assert np.abs(g[2:]).max() < 1e-6 and phi[2] < 1e-6 and phi[3] > 1 - 1e-6
    with pytest.raises(KernelError, match="one value per vertex"):
        ArtPotential(mesh, step[:-1], sigma=0.02)


def test_surface_rows_and_artistic_gradient_against_finite_differences():
    import trimesh

    from fabflow.nodes.frame.optimize import FrameProblem, OptParams
    from fabflow.nodes.frame.types import stool_unit

    f = stool_unit(3, 4, jitter=0.003, seed=1)
    m = trimesh.creation.cylinder(radius=0.2, height=0.4, sections=64)
    tgt = Mesh(m.vertices + [0, 0, 0.1], m.faces)  # a few large faces: sampled finer
    s = np.sin(10 * tgt.vertices[:, 2])
    off = dict(w_s_to_w=0.0, w_sparse=0.0, w_target=0.0, w_reg_length=0.0, w_reg_sine=0.0,
               w_reg_cosine=0.0)
    pr = FrameProblem(f, OptParams(**off, w_art=1.0, surface_tol=0.002, stress=False,
                                   move_limit=0.02), tgt, s)
    assert pr.m_surf == int((~f.support_mask.any(axis=1)).sum())
    rng = np.random.default_rng(0)
    z = pr.z0 + rng.uniform(-0.3, 0.3, pr.n) * (pr.ub > pr.lb)
    r, c = pr.jacobianstructure()
    J = np.zeros((pr.m, pr.n))
    J[r, c] = pr.jacobian(z)
    h = 1e-6
    cols = rng.choice(np.flatnonzero(pr.ub > pr.lb), 10, replace=False)  # a sample of columns
    E = np.eye(pr.n)[cols] * h
    fd = np.array([(pr.constraints(z + e) - pr.constraints(z - e)) / (2 * h) for e in E]).T
    rows = slice(pr.m - pr.m_surf, pr.m)
    assert np.abs(J[rows][:, cols] - fd[rows]).max() < 1e-8 * np.abs(fd[rows]).max()
    # the rows are the distances to the tangent planes: n·(p − q), the cylinder's radius here
    P, _ = pr.design(z)
    i = pr.surf_nodes
    rad = np.linalg.norm(P[i, :2], axis=1)
    assert np.allclose(np.abs(pr.constraints(z)[rows]), np.abs(rad - 0.2), atol=1e-3)
    g = pr.gradient(z)
    fd = np.array([(pr.objective(z + e) - pr.objective(z - e)) / (2 * h) for e in E])
    assert pr.objective(z) != 0
    assert np.abs(g[cols] - fd).max() < 1e-6 * np.abs(fd).max()


@pytest.mark.parametrize("lengths", ["current", "initial"])
def test_density_target_gradient_against_finite_differences(lengths):
    from fabflow.nodes.frame.density import DensityTarget

    rng = np.random.default_rng(0)
    X = _grid_points(0.25, 26) + 0.25
    s = np.exp(-((X[:, 0] - 0.25) ** 2) / 0.005)
    # 30 bars 4-10 cm long (as on the walls: at most the 10.5 cm longest straight bar)
    A = np.c_[rng.uniform(0, 0.5, 30), rng.uniform(0, 0.5, 30), rng.normal(0, 0.005, 30)]
    ang = rng.uniform(0, 2 * np.pi, 30)
    B = A + rng.uniform(0.04, 0.1, 30)[:, None] * np.c_[np.cos(ang), np.sin(ang), np.zeros(30)]
    P = np.r_[A, B]
    ends = np.c_[np.arange(30), np.arange(30, 60)]
    # cut 12 σ: no kernel pair crosses the cut within the finite-difference step
    T = DensityTarget(X, s, P, ends, 0.05, gain=0.5, cut=12.0, lengths=lengths)
    assert T.value_grad(P, grad=False)[0] == pytest.approx(1.0)  # normalized at the start
    P1 = P + rng.normal(0, 0.01, P.shape)
    # current lengths: the straight-bar density of bar_density (the measure) at any design;
    # initial lengths: only at the start (a stretched bar counts with its initial length).
    # 6 Gauss-Legendre nodes on bars up to 2 sigma long against bar_density's 8: within 1 %
    for Pk, same in ((P, True), (P1, lengths == "current")):
        ref = bar_density(T.X, Pk[ends[:, 0]], Pk[ends[:, 1]], 0.05)
        err = np.abs(T.density(Pk) - ref).max() / ref.max()
        assert err < 1e-2 if same else err > 5e-2, err
    f, G = T.value_grad(P1)
    h = 1e-6
    cols = rng.choice(P1.size, 60, replace=False)  # a third of the coordinates, both ends
    fd = np.zeros(len(cols))
    for n, c in enumerate(cols):
        E = np.zeros(P1.size)
        E[c] = h
        E = E.reshape(P1.shape)
        fd[n] = (T.value_grad(P1 + E, False)[0] - T.value_grad(P1 - E, False)[0]) / (2 * h)
    assert np.abs(G.reshape(-1)[cols] - fd).max() < 1e-6 * np.abs(fd).max()
    with pytest.raises(KernelError, match="one value per vertex"):
        DensityTarget(X, s[:-1], P, ends, 0.05)
    with pytest.raises(KernelError, match="no straight bars"):
        DensityTarget(X, s, P, np.zeros((0, 2), int), 0.05)
    with pytest.raises(KernelError, match="current or initial"):
        DensityTarget(X, s, P, ends, 0.05, lengths="final")


def _wall_grid(nx: int, ny: int, dx: float = 0.04, dz: float = 0.05, load: float = 30.0):
    """A small wall in the x-z plane: ny horizontal continuous bars of nx nodes dx apart, dz
    above one another, joined by vertical straight bars at alternate nodes (every node welds
    at most one straight bar); the bottom bar clamped, the top one loaded down (in plane)."""
    X, Z = np.meshgrid(np.arange(nx) * dx, np.arange(ny) * dz)
    P = np.c_[X.ravel(), np.zeros(X.size), Z.ravel()]
    idx = np.arange(nx * ny).reshape(ny, nx)
    st = [(idx[r, i], idx[r + 1, i]) for r in range(ny - 1) for i in range(nx)
          if (i + r) % 2 == 0]
    sup = np.zeros((nx * ny, 6), bool)
    sup[idx[0]] = True
    loads = np.zeros((nx * ny, 6))
    loads[idx[-1], 2] = -load / nx
    return Frame.from_chains(P, [idx[r] for r in range(ny)], np.array(st), diameter=0.006,
                             supports=sup, loads=loads, name="wall grid")


def _wall_plane(P: np.ndarray, h: float = 0.01) -> Mesh:
    gx = np.arange(-0.04, P[:, 0].max() + 0.04 + 1e-9, h)
    gz = np.arange(-0.04, P[:, 2].max() + 0.04 + 1e-9, h)
    X, Z = np.meshgrid(gx, gz)
    V = np.c_[X.ravel(), np.zeros(X.size), Z.ravel()]
    idx = np.arange(X.size).reshape(len(gz), len(gx))
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), \
        idx[1:, 1:].ravel()
    return Mesh(V, np.r_[np.c_[a, b, d], np.c_[a, d, c]])


def test_density_target_gathers_straight_bars_into_a_stroke():
    """The small real version of the letter walls: a 0.48 m wall grid (4 continuous bars, 19
    straight bars 8 cm apart per gap) and a vertical stroke 10 cm wide in its middle. The
    density mode pulls straight bars sideways along the continuous bars into the stroke
    (measured contrast 1.36, Pearson 0.91, outside 1.00 after 30 iterations with the bars
    counted with their current lengths; 1.32 / 0.62 with their initial lengths; the initial
    frame: 1.0 and 0); the frame stays fabricable and strong."""
    from fabflow.nodes.frame.collapse import collapse_load
    from fabflow.nodes.frame.fabrication import FabParams, check_report
    from fabflow.nodes.frame.optimize import OptParams, optimize_frame

    f = _wall_grid(13, 4)
    tgt = _wall_plane(f.nodes)
    V = np.asarray(tgt.vertices)
    xc = 0.5 * f.nodes[:, 0].max()
    s = np.clip((0.07 - np.abs(V[:, 0] - xc)) / 0.04, 0, 1)  # 1 within ±5 cm, 0 beyond ±7
    m0 = letter_density_metrics(V, s, f, f)
    assert m0["contrast"] == pytest.approx(1.0) and m0["pearson_log_ratio"] == 0.0
    fab = FabParams(reach_box=None)
    prm = OptParams(w_art=1.0, art_mode="density", art_sigma=0.05, move_limit=0.05,
                    surface_tol=0.002, fixed_topology=True, load_factor=1.5, max_iter=30,
                    fab=fab)
    res = optimize_frame(f, prm, tgt, s)
    m = letter_density_metrics(V, s, f, res.frame)
    assert m["contrast"] > 1.2 and m["pearson_log_ratio"] > 0.5, m
    assert m["ratio_inside"] > 1.1 and m["ratio_outside"] > 0.8, m
    chk = check_report(res.frame, fab, stress=True)
    assert chk.figures["fabricable"], [n for n, c in chk.checks.items() if not c["passed"]]
    assert collapse_load(res.frame).factor >= 1.5
    with pytest.raises(KernelError, match="art_mode"):
        optimize_frame(f, OptParams(w_art=1.0, art_mode="letters", max_iter=1), tgt, s)


def test_density_target_shows_a_stroke_along_the_continuous_bars():
    """The letter I's case in small: a stroke 10 cm high and 48 cm long ALONG the continuous
    bars of a 0.96 m × 0.30 m wall grid (7 continuous bars, 8 cm between straight bars per gap),
    so straight bars can come in only from the stroke's two ends. With the bars counted with
    their current lengths (the measure's density) the continuous bar in the stroke zigzags and
    its straight bars run diagonally: measured contrast 1.33, Pearson 0.69 after 30 iterations
    (counting initial lengths, IPOPT draws the continuous bars together instead: 1.24 / 0.45
    after 30, which fails here); fabricable and strong."""
    from fabflow.nodes.frame.collapse import collapse_load
    from fabflow.nodes.frame.fabrication import FabParams, check_report
    from fabflow.nodes.frame.optimize import OptParams, optimize_frame

    f = _wall_grid(25, 7)
    tgt = _wall_plane(f.nodes)
    V = np.asarray(tgt.vertices)
    xc, zc = 0.5 * f.nodes[:, 0].max(), 0.5 * f.nodes[:, 2].max()
    s = (np.clip((0.26 - np.abs(V[:, 0] - xc)) / 0.04, 0, 1)
         * np.clip((0.07 - np.abs(V[:, 2] - zc)) / 0.04, 0, 1))
    fab = FabParams(reach_box=None)
    prm = OptParams(w_art=1.0, art_mode="density", art_sigma=0.05, art_gain=2.0,
                    move_limit=0.05, surface_tol=0.002, fixed_topology=True, load_factor=1.5,
                    max_iter=30, fab=fab)
    res = optimize_frame(f, prm, tgt, s)
    m = letter_density_metrics(V, s, f, res.frame)
    assert m["contrast"] > 1.25 and m["pearson_log_ratio"] > 0.55, m
    assert 0.9 < m["ratio_outside"] < 1.1, m
    chk = check_report(res.frame, fab, stress=True)
    assert chk.figures["fabricable"], [n for n, c in chk.checks.items() if not c["passed"]]
    assert collapse_load(res.frame).factor >= 1.5
