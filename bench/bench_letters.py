"""The letter walls S and I (graphs/frameform_wall_letter_S.yaml, _I.yaml: the thesis's grids
15 × 19 and 15 × 21, 1.5 m, 300 N, B500B 6 mm): time, IPOPT iterations and status, weight,
and how the letter shows in the straight-bar density (frame.letter_density: mean ratio
optimized/initial inside the letter against outside, target ≥ 1.3; Pearson correlation of the
texture with log(ratio), target ≥ 0.5), the collapse load factors by criterion (first yield,
member and global buckling, the thesis's axial one) before -> after, beside the thesis's
15 × 19 / 15 × 21 grids and 67–119 min per wall.

    python -m bench.bench_letters [--letters S I] [--pictures docs/img] [--set art_gain=3]
                                  [--save DIR] [--redraw DIR]

``--pictures DIR`` also writes the front views ``frameform_wall_letter_<L>.png`` that the README
shows (see :func:`front_png`). ``--set`` changes graph inputs (``art_gain=3``) or node
parameters (``letter_field.falloff=0``) for a trial; ``--save DIR`` keeps each wall's outputs
(pickle) so that ``--redraw DIR`` can draw the pictures again without optimizing.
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


def front_png(out: dict, path: Path, title: str) -> Path:
    """The wall seen from the front (its best-fit plane), four panels:

    1. the initial frame over the letter (light grey), bars to scale;
    2. the optimized frame as built: continuous bars light grey, straight bars black, each line
       as wide as the rebar (its diameter at the picture's scale);
    3. the optimized straight bars alone, 2.5 x their real width, each shaded (light grey 0.7
       to black 1.7, linear) by the straight-bar length per area at its midpoint as a multiple
       of the initial frame's median: the density ``frame.letter_density`` measures (Gaussian
       of its sigma) computed from the optimized bars only, i.e. what the eye integrates where
       there is more bar per area. At the rebar's real width (panel 2) the zigzags of the
       continuous bars hide a letter whose strokes run across them (the S); here it reads;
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
    V, F = np.asarray(fld.mesh.vertices, float), np.asarray(fld.mesh.faces)
    u, v, _ = projection_frame(V, F, "fit")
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
        seg = puv[np.asarray(fr.bars)]
        d = np.broadcast_to(np.asarray(fr.diameter, float), st.shape)
        return seg[st], seg[~st], d[st], d[~st], P, np.asarray(fr.bars)[st]

    # the bars' collections with their diameters (m); the widths are set once the layout is
    # fixed (points per metre at each panel's scale)
    widths = []

    def bars(ax, seg, diam, **kw):
        lc = LineCollection(seg, **kw)
        ax.add_collection(lc)
        widths.append((ax, lc, diam))
        return lc

    s0, c0, d0s, d0c, _, _ = segments(fr0)
    axes[0].tripcolor(uv[:, 0], uv[:, 1], F, fld.values, cmap="Greys", vmin=0, vmax=3.5,
                      shading="gouraud", rasterized=True)
    bars(axes[0], c0, d0c, colors="0.6")
    bars(axes[0], s0, d0s, colors="k")
    axes[0].set_title("initial frame over the letter", fontsize=10)

    s1, c1, d1s, d1c, P1, sb = segments(fr1)
    bars(axes[1], c1, d1c, colors="0.72")
    bars(axes[1], s1, d1s, colors="k")
    axes[1].set_title(f"optimized frame, bars to scale ({1e3 * float(np.max(d1s)):.0f} mm), "
                      "straight bars black", fontsize=10)

    A, B = P1[sb[:, 0]], P1[sb[:, 1]]
    rel = bar_density(0.5 * (A + B), A, B, sigma) / rho_med
    grey = LinearSegmentedColormap.from_list("bars", ["0.88", "0.0"])
    lc = bars(axes[2], s1, 2.5 * d1s, cmap=grey, norm=Normalize(0.7, 1.7))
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
            m = out["density"][0].figures
            p = front_png(out, Path(a.pictures or a.redraw) / f"frameform_wall_letter_{L}.png",
                          f"letter {L}: straight-bar density inside / outside "
                          f"{m['contrast']:.2f}x, Pearson {m['pearson_log_ratio']:.2f}")
            print(f"letter {L}: picture {p} redrawn from {a.redraw}")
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
        print(collapse_rows(fr0, fr1))
        if a.pictures:
            p = front_png(out, Path(a.pictures) / f"frameform_wall_letter_{L}.png",
                          f"letter {L}: straight-bar density inside / outside "
                          f"{m['contrast']:.2f}x, Pearson {m['pearson_log_ratio']:.2f}")
            print(f"  picture {p}")


if __name__ == "__main__":
    main()
