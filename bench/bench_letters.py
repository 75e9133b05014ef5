"""The letter walls S and I (graphs/frameform_wall_letter_S.yaml, _I.yaml: the thesis's grids
15 × 19 and 15 × 21, 1.5 m, 300 N, B500B 6 mm): time, IPOPT iterations and status, weight,
and how the letter shows in the straight-bar density (frame.letter_density: mean ratio
optimized/initial inside the letter against outside, target ≥ 1.3; Pearson correlation of the
texture with log(ratio), target ≥ 0.5), the collapse load factors by criterion (first yield,
member and global buckling, the thesis's axial one) before -> after, beside the thesis's
15 × 19 / 15 × 21 grids and 67–119 min per wall.

    python -m bench.bench_letters [--letters S I] [--pictures docs/img]

``--pictures DIR`` also writes the front views ``frameform_wall_letter_<L>.png`` (the initial
frame over the letter, the optimized frame alone, and the density ratio map) that the README
shows.
"""

from __future__ import annotations

import argparse
import os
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


def run_letter(letter: str) -> tuple[dict, float]:
    reg = registry()
    g = load_graph(GRAPHS / f"frameform_wall_letter_{letter}.yaml", reg)
    t = time.perf_counter()
    res = Engine(reg).run(g)
    dt = time.perf_counter() - t
    if not res.ok:
        raise SystemExit({k: s.error for k, s in res.status.items() if s.error})
    return res.outputs, dt


def front_png(out: dict, path: Path, title: str) -> Path:
    """The wall seen from the front (its best-fit plane), three panels: the initial frame over
    the letter (light grey), the optimized frame alone (straight bars dark red, continuous bars
    grey), and the straight-bar density optimized / initial (frame.letter_density's ratio, blue
    below 1, red above) with the letter's outline (texture 0.5) as a thin line: the letter must
    show in the last two panels without the texture behind them."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.figure import Figure

    fld = out["letter_field"]
    V, F = np.asarray(fld.mesh.vertices, float), np.asarray(fld.mesh.faces)
    u, v, _ = projection_frame(V, F, "fit")
    uv = np.c_[V @ u, V @ v]
    fig = Figure(figsize=(15, 5.6), dpi=100)
    FigureCanvasAgg(fig)
    frames = (out["initial"][0], out["optimized"][0])

    def frame_lines(ax, fr):
        P = np.asarray(fr.nodes, float)
        puv = np.c_[P @ u, P @ v]
        st = np.asarray(fr.straight, bool)
        segs = puv[np.asarray(fr.bars)]
        ax.add_collection(LineCollection(segs[~st], colors="0.55", linewidths=0.7))
        ax.add_collection(LineCollection(segs[st], colors="#b2182b", linewidths=1.2))

    axes = [fig.add_subplot(1, 3, k + 1) for k in range(3)]
    axes[0].tripcolor(uv[:, 0], uv[:, 1], F, fld.values, cmap="Greys", vmin=0, vmax=3.5,
                      shading="gouraud", rasterized=True)
    frame_lines(axes[0], frames[0])
    axes[0].set_title("initial frame over the letter", fontsize=10)
    frame_lines(axes[1], frames[1])
    axes[1].set_title("optimized frame", fontsize=10)
    ratio = np.asarray(out["density_ratio"][0].values, float)
    tc = axes[2].tripcolor(uv[:, 0], uv[:, 1], F, ratio, cmap="RdBu_r",
                           norm=TwoSlopeNorm(1.0, 0.5, 1.5), shading="gouraud",
                           rasterized=True)
    axes[2].tricontour(uv[:, 0], uv[:, 1], F, fld.values, levels=[0.5], colors="k",
                       linewidths=0.6)
    axes[2].set_title("straight-bar density optimized / initial (letter outlined)",
                      fontsize=10)
    fig.colorbar(tc, ax=axes[2], fraction=0.046, pad=0.02)
    for ax in axes:
        ax.set_aspect("equal")
        ax.set_xlim(uv[:, 0].min(), uv[:, 0].max())
        ax.set_ylim(uv[:, 1].min(), uv[:, 1].max())
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return path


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--letters", nargs="+", default=["S", "I"])
    ap.add_argument("--pictures", default="", help="directory for the front-view PNGs")
    a = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    for L in a.letters:
        la = os.getloadavg()[0]
        with blas_threads(1):
            out, dt = run_letter(L)
        (opt,) = out["optimization"]
        (den,) = out["density"]
        f, m = opt.figures, den.figures
        fr0, fr1 = out["initial"][0], out["optimized"][0]
        (chk,) = out["check"]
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
        print(collapse_rows(fr0, fr1))
        if a.pictures:
            p = front_png(out, Path(a.pictures) / f"frameform_wall_letter_{L}.png",
                          f"letter {L}: straight-bar density inside / outside "
                          f"{m['contrast']:.2f}x, Pearson {m['pearson_log_ratio']:.2f}")
            print(f"  picture {p}")


if __name__ == "__main__":
    main()
