"""Draw a graph's Hops component from the description fabflow's Hops endpoint answers.

Rhino is not available here, so docs/img/hops_stool_component.png is drawn from the same data
Hops builds its component from (``GET /<graph>``): the inputs on the left with their ParamType,
Default and [Minimum, Maximum], the outputs on the right.

    .venv/bin/python docs/draw_hops_component.py graphs/frameform_stool.yaml docs/img/x.png
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyBboxPatch  # noqa: E402

from fabflow.engine.graph import load_graph  # noqa: E402
from fabflow.engine.registry import default_registry  # noqa: E402
from fabflow.server import hops  # noqa: E402

COLOURS = {"Number": "#4e79a7", "Integer": "#59a14f", "Boolean": "#e15759", "Text": "#9c755f",
           "Mesh": "#f28e2b", "Geometry": "#b07aa1", "Curve": "#76b7b2", "Plane": "#edc948",
           "Vector": "#ff9da7", "Point": "#222222"}
ROW = 0.19  # inches per parameter row


def _short(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"


def _default_text(p: dict) -> str:
    d = p.get("Default")
    text = "" if d is None else "[list]" if isinstance(d, dict) else str(d)
    rng = ""
    if "Minimum" in p or "Maximum" in p:
        rng = f"  [{p.get('Minimum', '−∞')}, {p.get('Maximum', '∞')}]"
    return f"{p['ParamType']}  {_short(text, 22)}{rng}"


def draw(graph_file: Path, out: Path) -> None:
    name = graph_file.stem
    g = load_graph(graph_file, registry=default_registry())
    d = hops.describe(hops.component(g, name))
    ins, outs = d["Inputs"], d["Outputs"]
    h = max(len(ins), len(outs)) * ROW + 0.9
    fig = plt.figure(figsize=(11.0, h + 0.9), dpi=110)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, 11.0)
    ax.set_ylim(-0.6, h + 0.3)
    ax.axis("off")
    x0, x1, top = 3.45, 7.45, h - 0.35
    mid = (top + 0.15) / 2
    ax.add_patch(FancyBboxPatch((x0, 0.15), x1 - x0, top - 0.15, fc="#d9d9d9", ec="#333333",
                                lw=1.4, boxstyle="round,pad=0.02,rounding_size=0.15"))
    ax.add_patch(FancyBboxPatch((5.45, 0.4), 0.7, top - 0.65, fc="#3b3b3b", ec="#222222",
                                boxstyle="round,pad=0.02,rounding_size=0.1"))
    ax.text(5.8, mid, f"Hops  ·  {name}", rotation=90, ha="center", va="center", color="white",
            fontsize=13, fontweight="bold")

    def rows(params: list) -> list[float]:
        y0 = mid + len(params) * ROW / 2 - ROW / 2
        return [y0 - i * ROW for i in range(len(params))]

    for p, y in zip(ins, rows(ins), strict=True):
        c = COLOURS.get(p["ParamType"], "k")
        ax.plot([x0 - 0.05], [y], "o", ms=4.5, color=c, mec="k", mew=0.4)
        ax.text(x0 + 0.08, y, _short(p["Name"], 27), fontsize=6.6, va="center", ha="left",
                color="#111111" if p["AtLeast"] > 0 else "#333333")
        label = _default_text(p) + (" (list)" if p["AtMost"] > 1 else "")
        ax.text(x0 - 0.14, y, label, fontsize=5.6, va="center", ha="right", color=c)
    for p, y in zip(outs, rows(outs), strict=True):
        c = COLOURS.get(p["ParamType"], "k")
        ax.plot([x1 + 0.05], [y], "o", ms=4.5, color=c, mec="k", mew=0.4)
        ax.text(x1 - 0.08, y, p["Name"], fontsize=6.6, va="center", ha="right")
        ax.text(x1 + 0.16, y, p["ParamType"] + (" (list)" if p["AtMost"] > 1 else ""),
                fontsize=5.8, va="center", ha="left", color=c)
    n_graph = sum("." not in p["Name"] for p in ins)
    n_req = sum(p["AtLeast"] > 0 for p in ins)
    ax.text(0.1, h + 0.05, f"The {name} graph as Grasshopper's Hops component, drawn from GET "
            f"/{name}: {len(ins)} inputs ({n_graph} graph inputs, {len(ins) - n_graph} node "
            f"params; {n_req} required), {len(outs)} outputs", fontsize=8.5, va="bottom")
    ax.text(0.1, -0.45, "left: ParamType, Default and [Minimum, Maximum] as the description "
            "gives them; an optional input left empty keeps the graph's value", fontsize=7,
            va="bottom", color="#444444")
    used = [t for t in COLOURS if any(p["ParamType"] == t for p in ins + outs)]
    for k, t in enumerate(used):
        ax.plot([9.0], [h - 0.2 - 0.2 * k], "o", ms=5, color=COLOURS[t], mec="k", mew=0.4)
        ax.text(9.12, h - 0.2 - 0.2 * k, t, fontsize=7, va="center")
    fig.savefig(out)
    plt.close(fig)


if __name__ == "__main__":
    draw(Path(sys.argv[1]), Path(sys.argv[2]))
