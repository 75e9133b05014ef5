"""The letter walls S and I (graphs/frameform_wall_letter_S.yaml, _I.yaml: the thesis's grids
15 × 19 and 15 × 21, 1.5 m, 300 N, B500B 6 mm): time, IPOPT iterations and status, weight,
and how the letter shows in the straight-bar density (frame.letter_density: mean ratio
optimized/initial inside the letter against outside, target ≥ 1.3; Pearson correlation of the
texture with log(ratio), target ≥ 0.5), the collapse load factors by criterion (first yield,
member and global buckling, the thesis's axial one) before -> after, beside the thesis's
15 × 19 / 15 × 21 grids and 67–119 min per wall. Also how the letter shows AS BUILT
(:func:`ink_contrast`): every bar, continuous and straight alike, drawn at its real width (the
rebar is the same to the eye), the share of the wall the bars cover averaged by a Gaussian one
bar spacing (5 cm) wide, inside the letter against outside, and its Pearson correlation with
the letter: what a person looking at the wall integrates. The straight-bar measure alone can
rise while the wall as built shows nothing: on the S the continuous bars spread apart inside
the letter so that its straight bars get longer (as built 1.11, Pearson 0.30, against 1.58 /
0.88 for the straight bars).

    python -m bench.bench_letters [--letters S I] [--pictures docs/img] [--set art_gain=3]
                                  [--save DIR] [--redraw DIR]

``--pictures DIR`` also writes the front views ``frameform_wall_letter_<L>.png`` that the README
shows (see :func:`front_png`) and ``frameform_wall_letter_<L>_built.png`` (the initial and the
optimized wall as built, 2 mm per pixel, :func:`built_png`). ``--set`` changes graph inputs
(``art_gain=3``) or node parameters (``letter_field.falloff=0``) for a trial; ``--save DIR``
keeps each wall's outputs (pickle) so that ``--redraw DIR`` can draw the pictures again
without optimizing.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import time
from pathlib import Path

import numpy as np

from fabflow.engine.graph import load_graph
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine
from fabflow.nodes.field.texture import projection_frame
from fabflow.nodes.frame.optimize import blas_threads

GRAPHS = Path(__file__).resolve().parents[1] / "graphs"
MODULES = ("fabflow.nodes.mesh.nodes", "fabflow.nodes.fem.nodes", "fabflow.nodes.frame.nodes",
           "fabflow.nodes.field.nodes")


def registry() -> Registry:
    reg = Registry()
    for mod in MODULES:
        reg.add_module(mod)
    return reg


def run_letter(letter: str, inputs: dict | None = None,
               overrides: dict | None = None) -> tuple[dict, float]:
    """Run the letter's graph (graph ``inputs`` such as art_gain, node ``overrides`` such as
    ``letter_field.falloff``); the outputs and the wall time (s)."""
    reg = registry()
    g = load_graph(GRAPHS / f"frameform_wall_letter_{letter}.yaml", reg)
    t = time.perf_counter()
    res = Engine(reg).run(g, inputs=inputs or None, overrides=overrides or None)
    dt = time.perf_counter() - t
    if not res.ok:
        raise SystemExit({k: s.error for k, s in res.status.items() if s.error})
    return res.outputs, dt


#: the as-built views: metres per pixel of the raster the ink measure draws the bars into
INK_PX = 0.0015


def _plane(fld) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The wall's vertices, faces and its best-fit plane's axes u, v (the front view)."""
    V, F = np.asarray(fld.mesh.vertices, float), np.asarray(fld.mesh.faces)
    u, v, _ = projection_frame(V, F, "fit")
    return V, F, u, v


def ink_image(frame, fld, px: float = INK_PX, which: str = "all"):
    """The frame seen from the front as built: every bar (``which``: all, straight or
    continuous) drawn black on white at its real diameter into a raster of ``px`` m per pixel
    (antialiased, butt ends), over the wall's extent. Returns (ink in [0, 1] with row 0 at the
    lowest v, the raster's (u, v) origin)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    V, _, u, v = _plane(fld)
    uv = np.c_[V @ u, V @ v]
    lo, hi = uv.min(0), uv.max(0)
    w, h = (int(round(x)) for x in (hi - lo) / px)
    fig = Figure(figsize=(w / 100, h / 100), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    P = np.asarray(frame.nodes, float)
    st = np.asarray(frame.straight, bool)
    sel = {"all": np.ones_like(st), "straight": st, "continuous": ~st}[which]
    seg = np.c_[P @ u, P @ v][np.asarray(frame.bars)[sel]]
    d = np.broadcast_to(np.asarray(frame.diameter, float), st.shape)[sel]
    ax.add_collection(LineCollection(seg, colors="k", linewidths=d * 72.0 / (100 * px),
                                     capstyle="butt"))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.axis("off")
    fig.canvas.draw()
    img = 1.0 - np.asarray(fig.canvas.buffer_rgba())[..., 0].astype(float) / 255.0
    return img[::-1], lo


def ink_contrast(frame, fld, sigma: float = 0.05, which: str = "all",
                 margin: float = 0.1) -> dict:
    """How the letter shows in the frame as a person sees it: the fraction of the wall the
    bars cover (:func:`ink_image`, every bar at its real width; rebar is rebar, so continuous
    and straight bars count alike), averaged by a Gaussian ``sigma`` wide (one bar spacing),
    at the wall's vertices more than ``margin`` from its edges: inside the letter (texture
    > 0.5) against outside (< 0.05), and the Pearson correlation of the texture with it."""
    from scipy.ndimage import gaussian_filter, map_coordinates

    V, _, u, v = _plane(fld)
    uv = np.c_[V @ u, V @ v]
    s = np.asarray(fld.values, float)
    img, lo = ink_image(frame, fld, INK_PX, which)
    k = map_coordinates(gaussian_filter(img, sigma / INK_PX, mode="constant"),
                        [(uv[:, 1] - lo[1]) / INK_PX, (uv[:, 0] - lo[0]) / INK_PX], order=1,
                        mode="nearest")
    ok = np.all((uv > lo + margin) & (uv < uv.max(0) - margin), axis=1)
    ins, outs = ok & (s > 0.5), ok & (s < 0.05)
    return {"inside": float(k[ins].mean()), "outside": float(k[outs].mean()),
            "contrast": float(k[ins].mean() / k[outs].mean()),
            "pearson": float(np.corrcoef(s[ok], k[ok])[0, 1])}


def front_png(out: dict, path: Path, title: str) -> Path:
    """The wall seen from the front (its best-fit plane), four panels:

    1. the initial frame over the letter (light grey), every bar black at its real width;
    2. the optimized frame as built: every bar black at its real width (the rebar's diameter
       at the picture's scale; continuous and straight bars alike, as a person sees the
       rebar), no letter behind it;
    3. the optimized straight bars alone, 2.5 x their real width, each shaded (light grey 0.7
       to black 1.7, linear) by the straight-bar length per area at its midpoint as a multiple
       of the initial frame's median: the density ``frame.letter_density`` measures (Gaussian
       of its sigma) computed from the optimized bars only;
    4. the density ratio optimized / initial (frame.letter_density's ratio, blue below 1, red
       above) with the letter's outline (texture 0.5) as a thin line.

    Panels 2 and 3 show the bars only (no letter, no outline, no texture behind them): the
    letter must show there by the bars themselves."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LinearSegmentedColormap, Normalize, TwoSlopeNorm
    from matplotlib.figure import Figure

    from fabflow.nodes.frame.density import bar_density

    fld = out["letter_field"]
    V, F, u, v = _plane(fld)
    uv = np.c_[V @ u, V @ v]
    fr0, fr1 = out["initial"][0], out["optimized"][0]
    (den,) = out["density"]
    sigma = float(den.figures.get("sigma", 0.05))
    rho_med = float(den.figures["density_initial_median"])
    fig = Figure(figsize=(20, 5.6), dpi=100)
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, 4, k + 1) for k in range(4)]

    def segments(fr):
        P = np.asarray(fr.nodes, float)
        puv = np.c_[P @ u, P @ v]
        st = np.asarray(fr.straight, bool)
        d = np.broadcast_to(np.asarray(fr.diameter, float), st.shape)
        return puv[np.asarray(fr.bars)], st, d, P

    # the bars' collections with their diameters (m); the widths are set once the layout is
    # fixed (points per metre at each panel's scale)
    widths = []

    def bars(ax, seg, diam, **kw):
        lc = LineCollection(seg, capstyle="butt", **kw)
        ax.add_collection(lc)
        widths.append((ax, lc, diam))
        return lc

    seg0, _, d0, _ = segments(fr0)
    axes[0].tripcolor(uv[:, 0], uv[:, 1], F, fld.values, cmap="Greys", vmin=0, vmax=3.5,
                      shading="gouraud", rasterized=True)
    bars(axes[0], seg0, d0, colors="k")
    axes[0].set_title("initial frame over the letter, bars to scale", fontsize=10)

    seg1, st1, d1, P1 = segments(fr1)
    bars(axes[1], seg1, d1, colors="k")
    axes[1].set_title(f"optimized frame as built: every bar to scale "
                      f"({1e3 * float(np.max(d1)):.0f} mm)", fontsize=10)

    sb = np.asarray(fr1.bars)[st1]
    A, B = P1[sb[:, 0]], P1[sb[:, 1]]
    rel = bar_density(0.5 * (A + B), A, B, sigma) / rho_med
    grey = LinearSegmentedColormap.from_list("bars", ["0.88", "0.0"])
    lc = bars(axes[2], seg1[st1], 2.5 * d1[st1], cmap=grey, norm=Normalize(0.7, 1.7))
    lc.set_array(rel)
    axes[2].set_title(f"optimized straight bars (2.5 x wide), grey: bar length per area "
                      f"(Gaussian {100 * sigma:.0f} cm)", fontsize=9)
    cb = fig.colorbar(lc, ax=axes[2], fraction=0.046, pad=0.02)
    cb.set_label("x the initial frame's median", fontsize=8)

    ratio = np.asarray(out["density_ratio"][0].values, float)
    tc = axes[3].tripcolor(uv[:, 0], uv[:, 1], F, ratio, cmap="RdBu_r",
                           norm=TwoSlopeNorm(1.0, 0.5, 1.5), shading="gouraud",
                           rasterized=True)
    axes[3].tricontour(uv[:, 0], uv[:, 1], F, fld.values, levels=[0.5], colors="k",
                       linewidths=0.6)
    axes[3].set_title("straight-bar density optimized / initial (letter outlined)",
                      fontsize=10)
    fig.colorbar(tc, ax=axes[3], fraction=0.046, pad=0.02)
    for ax in axes[:2]:  # the same room as the colour bars take, so the panels match in size
        fig.colorbar(tc, ax=ax, fraction=0.046, pad=0.02).ax.set_visible(False)
    for ax in axes:
        ax.set_aspect("equal")
        ax.set_xlim(uv[:, 0].min(), uv[:, 0].max())
        ax.set_ylim(uv[:, 1].min(), uv[:, 1].max())
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    for ax, lc, diam in widths:
        ax.apply_aspect()
        pt_per_m = (ax.get_position().width * fig.bbox.width / np.ptp(ax.get_xlim())
                    * 72.0 / fig.dpi)
        lc.set_linewidths(pt_per_m * diam)
    fig.savefig(path)
    return path


def built_png(out: dict, path: Path, px: float = 0.002) -> Path:
    """The optimized wall alone as built, large: every bar black at its real width at ``px`` m
    per pixel (2 mm: a 1.5 m wall 750 px wide, each 6 mm bar 3 px), the initial frame beside
    it at the same scale; no letter, no shading."""
    from matplotlib.image import imsave

    fld = out["letter_field"]
    imgs = [ink_image(out[k][0], fld, px)[0][::-1] for k in ("initial", "optimized")]
    gap = np.zeros((imgs[0].shape[0], int(round(0.1 / px))))
    imsave(path, 1.0 - np.hstack([imgs[0], gap, imgs[1]]), cmap="gray", vmin=0, vmax=1)
    return path


def seen_contrast(out: dict) -> dict:
    """How the letter shows in the optimized straight bars alone (what panel 3 of
    :func:`front_png` shades): their length per area ρ (the measure's Gaussian) at the wall's
    vertices, with no reference to the initial frame, inside the letter (texture > 0.5) against
    outside (< 0.05), and the Pearson correlation of the texture with log ρ; the same for the
    initial frame (a letter the initial layout already hints at). Vertices where the initial
    density is below 0.25 x its median are left out, as in frame.letter_density."""
    from fabflow.nodes.frame.density import density_ratio

    fld = out["letter_field"]
    V, s = np.asarray(fld.mesh.vertices, float), np.asarray(fld.values, float)
    sigma = float(out["density"][0].figures.get("sigma", 0.05))
    ratio, r0, r1 = density_ratio(V, out["initial"][0], out["optimized"][0], sigma)
    ok = np.isfinite(ratio)
    ins, outs = ok & (s > 0.5), ok & (s < 0.05)
    res = {}
    for key, r in (("initial", r0), ("optimized", r1)):
        res[key] = (float(np.mean(r[ins]) / np.mean(r[outs])),
                    float(np.corrcoef(s[ok], np.log(np.maximum(r[ok], 1e-12)))[0, 1]))
    return res


def picture_title(letter: str, out: dict) -> str:
    """The four-panel picture's title: the straight-bar measure and the as-built one."""
    m = out["density"][0].figures
    c = ink_contrast(out["optimized"][0], out["letter_field"])
    return (f"letter {letter}: straight-bar density ratio inside / outside "
            f"{m['contrast']:.2f}x, Pearson {m['pearson_log_ratio']:.2f}; as built (every "
            f"bar's ink, Gaussian 5 cm) inside / outside {c['contrast']:.2f}x, Pearson "
            f"{c['pearson']:.2f}")


def ink_line(out: dict) -> str:
    """The as-built measure (:func:`ink_contrast`) of the initial and the optimized frame."""
    fld = out["letter_field"]
    c0, c1 = (ink_contrast(out[k][0], fld) for k in ("initial", "optimized"))
    return (f"  as built (every bar at its real width, the wall's ink averaged by a Gaussian "
            f"5 cm): inside / outside {c0['contrast']:.2f} -> {c1['contrast']:.2f}, "
            f"Pearson(texture, ink) {c0['pearson']:.2f} -> {c1['pearson']:.2f} (initial -> "
            f"optimized; bars cover {c1['inside']:.3f} of the wall inside the letter, "
            f"{c1['outside']:.3f} outside){_built_line(out)}")


def _built_line(out: dict) -> str:
    """frame.letter_density's own as-built figures (rebar_coverage: welds count twice)."""
    m = out["density"][0].figures
    if "built_contrast" not in m:
        return ""
    return (f"; frame.letter_density as built {m['built_contrast_initial']:.2f} -> "
            f"{m['built_contrast']:.2f}, Pearson {m['built_pearson']:.2f}")


CRITERIA = (("factor_yield", "first yield"), ("factor_member_buckling", "member buckling"),
            ("factor_global_buckling", "global buckling"), ("factor_axial", "axial (thesis)"))
THESIS = {"S": "thesis: 15 x 19, 67-119 min", "I": "thesis: 15 x 21, 67-119 min"}


def collapse_rows(before, after) -> str:
    """Collapse load factors by criterion, initial -> optimized, and the governing one."""
    from fabflow.nodes.frame.collapse import collapse_load

    c0, c1 = collapse_load(before), collapse_load(after)
    parts = [f"{lab} {getattr(c0, k):.3g} -> {getattr(c1, k):.3g}" for k, lab in CRITERIA]
    return (f"  collapse factors (x 300 N): {'; '.join(parts)}; governing {c0.factor:.3g} "
            f"({c0.mode}) -> {c1.factor:.3g} ({c1.mode}), safety factor 1.5")


PICKLED = ("letter_field", "initial", "optimized", "density", "density_ratio", "optimization",
           "check")


def parse_sets(items: list[str]) -> tuple[dict, dict]:
    """``name=value`` pairs (values as JSON where they parse, else strings): graph inputs, and
    node parameters where the name has a dot (``letter_field.falloff=0``)."""
    inputs, overrides = {}, {}
    for item in items:
        k, sep, v = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: give name=value")
        try:
            val = json.loads(v)
        except ValueError:
            val = v
        (overrides if "." in k else inputs)[k] = val
    return inputs, overrides


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--letters", nargs="+", default=["S", "I"])
    ap.add_argument("--pictures", default="", help="directory for the front-view PNGs")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="graph inputs (art_gain=3) or node parameters (letter_field.falloff=0)")
    ap.add_argument("--save", default="", help="directory: pickle each wall's outputs there "
                    "(frameform_wall_letter_<L>.pkl) to redraw without optimizing")
    ap.add_argument("--redraw", default="", help="directory of --save pickles: draw the "
                    "pictures from them (no optimization; time, load and collapse not printed)")
    a = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    inputs, overrides = parse_sets(a.set)
    for L in a.letters:
        if a.redraw:
            with open(Path(a.redraw) / f"frameform_wall_letter_{L}.pkl", "rb") as fh:
                out = pickle.load(fh)  # noqa: S301 - the bench's own files
            p = front_png(out, Path(a.pictures or a.redraw) / f"frameform_wall_letter_{L}.png",
                          picture_title(L, out))
            b = built_png(out, p.with_name(f"frameform_wall_letter_{L}_built.png"))
            print(f"letter {L}: pictures {p}, {b} redrawn from {a.redraw}")
            print(ink_line(out))
            continue
        la = os.getloadavg()[0]
        with blas_threads(1):
            out, dt = run_letter(L, inputs, overrides)
        if a.save:
            with open(Path(a.save) / f"frameform_wall_letter_{L}.pkl", "wb") as fh:
                pickle.dump({k: out[k] for k in PICKLED}, fh)
        (opt,) = out["optimization"]
        (den,) = out["density"]
        f, m = opt.figures, den.figures
        fr0, fr1 = out["initial"][0], out["optimized"][0]
        (chk,) = out["check"]
        if inputs or overrides:
            print(f"letter {L} with {inputs} {overrides}")
        print(f"letter {L} ({THESIS[L]}): {len(fr0.chains)} continuous bars, "
              f"{int(fr0.straight.sum())} straight bars, {fr0.n_nodes} nodes; graph {dt:.0f} s "
              f"({dt / 60:.1f} min at load average {la:.1f} on {os.cpu_count()} cores; "
              f"optimization {f['time_s']:.0f} s), IPOPT {f['ipopt_iterations']} iterations: "
              f"{f['ipopt_message']} (KKT at the stop: dual inf "
              f"{f.get('kkt_dual_inf', float('nan')):.2g}, constraint viol "
              f"{f.get('kkt_constr_viol', float('nan')):.2g})")
        print(f"  weight {f['weight_before_kg']:.2f} -> {f['weight_after_kg']:.2f} kg, "
              f"frame.check fabricable {chk.figures.get('fabricable')}; density ratio inside "
              f"{m['ratio_inside']:.3f}, outside {m['ratio_outside']:.3f}: contrast "
              f"{m['contrast']:.2f} (target >= 1.3), Pearson(texture, log ratio) "
              f"{m['pearson_log_ratio']:.2f} (target >= 0.5)")
        sc = seen_contrast(out)
        print(f"  in the straight bars alone (no initial frame): density inside / outside "
              f"{sc['optimized'][0]:.2f}, Pearson(texture, log density) {sc['optimized'][1]:.2f}"
              f" (initial frame {sc['initial'][0]:.2f} / {sc['initial'][1]:.2f})")
        print(ink_line(out))
        print(collapse_rows(fr0, fr1))
        if a.pictures:
            p = front_png(out, Path(a.pictures) / f"frameform_wall_letter_{L}.png",
                          picture_title(L, out))
            b = built_png(out, p.with_name(f"frameform_wall_letter_{L}_built.png"))
            print(f"  pictures {p}, {b}")


if __name__ == "__main__":
    main()
