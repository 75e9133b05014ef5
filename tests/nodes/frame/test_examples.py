"""FrameForm II example graphs: unit loads -> optimize (mapped over units) -> collapse loads and
reports. The small real pipeline (coarse 0.45 m wall, shell FEM, FrameForm I, two units) is a
regular test; the full example graphs are @pytest.mark.slow."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from fabflow.engine.graph import load_graph
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine
from fabflow.nodes.frame.fabrication import FabParams, check_report

GRAPHS = Path(__file__).resolve().parents[3] / "graphs"
MODULES = ("fabflow.nodes.mesh.nodes", "fabflow.nodes.fem.nodes", "fabflow.nodes.frame.nodes",
           "fabflow.nodes.field.nodes")


def _registry():
    reg = Registry()
    for mod in MODULES:
        reg.add_module(mod)
    return reg


def _run(path, **inputs):
    reg = _registry()
    g = load_graph(path, reg)
    res = Engine(reg).run(g, inputs=inputs)
    assert res.ok, {k: s.error for k, s in res.status.items() if s.error}
    return res.outputs


def _assert_improved(out, *, reach_box=(1.0, 1.0, 1.0), strict=True):
    """Every optimized unit passes frame.check and the stress bounds; the collapse load rises
    and the weight falls against the initial unit frames."""
    prm = FabParams(reach_box=tuple(reach_box) if reach_box else None)
    for rep, fr, init in zip(out["report"], out["optimized"], out["initial"], strict=True):
        chk = check_report(fr, prm, stress=True, a_max=rep.figures.get("a_max_after"))
        bad = [n for n, c in chk.checks.items() if not c["passed"]]
        assert chk.figures["fabricable"], bad
        f = rep.figures
        assert all(v == 0 for v in f["violations_after"].values()), f["violations_after"]
        assert f["max_stress_ratio_after"] < 1.0
        assert f["weight_kg_after"] < f["weight_kg_before"]
        if strict:
            assert f["collapse_load_N_after"] > f["collapse_load_N_before"]
        assert fr.n_nodes == init.n_nodes
    for c0, c1 in zip(out["collapse_before"], out["collapse_after"], strict=True):
        assert c1 > c0
    if "collapse_whole_after" in out:
        # the reassembled structure too (the units optimized apart, against frozen interface
        # forces plus the interface-stiffness bound of frame.optimize)
        assert out["collapse_whole_after"] > out["collapse_whole_before"]


def _small_two_unit_graph(tmp_path):
    """A 2-unit FrameForm I + II pipeline on a coarse 0.45 m wall (one vertical cut)."""
    g = {"fabflow": 1, "name": "small-ff2",
         "inputs": {"surface": {"type": "Mesh"}},
         "nodes": {
             "ff1": {"type": str(GRAPHS / "frameform_wall.yaml"), "in": {"surface": "$surface"},
                     "params": {"seeds": [[0.0, -0.045, 0.225]], "families": ["continuous"]}},
             "ff2": {"type": str(GRAPHS / "frameform_optimize.yaml"),
                     "in": {"frames": "ff1.frames", "target": "$surface"},
                     "params": {"force": [0.0, 0.0, -300.0], "max_iter": 60}}},
         "outputs": {k: f"ff2.{k}" for k in (
             "initial", "optimized", "report", "check", "collapse_before", "collapse_after",
             "unit_loads_report", "history", "collapse_whole_before", "collapse_whole_after")}}
    p = tmp_path / "small_ff2.yaml"
    p.write_text(yaml.safe_dump(g))
    return p


def test_small_real_pipeline_collapse_rises_weight_falls(tmp_path):
    from fabflow.nodes.mesh.primitives import make_primitive

    wall = make_primitive("wall", resolution=40, scale=0.3)
    out = _run(_small_two_unit_graph(tmp_path), surface=wall)
    assert len(out["optimized"]) == 2
    ul = out["unit_loads_report"].figures
    assert ul["merged_nodes"] > 0 and ul["max_bar_force_rel_error"] < 1e-7
    _assert_improved(out)
    for h in out["history"]:
        assert len(h.iteration) > 0 and np.isfinite(h.objective).all()


def test_example_graphs_validate():
    reg = _registry()
    for name in ("frameform_optimize.yaml", "frameform_wall_letter.yaml",
                 "frameform_wall_loadcases.yaml", "frameform_wall_2x2_opt.yaml",
                 "frameform_stool.yaml", "frameform_table.yaml",
                 "frameform_wall_topology.yaml"):
        load_graph(GRAPHS / name, reg)


@pytest.mark.slow
@pytest.mark.timeout(3600)  # the dense table: 14 min at load 4-8, 23 min at load 10-18
@pytest.mark.parametrize("name", ["frameform_stool.yaml", "frameform_table.yaml"])
def test_stool_and_table_end_to_end(name):
    out = _run(GRAPHS / name)
    if "report" not in out:
        pytest.skip(f"{name} has no FrameForm II stage yet")
    assert len(out["report"]) == 3
    _assert_holds(out)
    if name == "frameform_stool.yaml":
        # topology by the optimizer on the whole (frame.topology), not only by frame.prune:
        # measured 18 + 8 + 2 of 77 straight bars in three converged passes, frame.prune 4
        # more (2.936 -> 2.427 kg)
        tp = out["topology"].figures
        assert tp["enabled"] and tp["removed_bars"] >= 15, tp["removed_per_pass"]
        assert tp["removed_bars"] > out["pruning"].figures["removed_bars"]


def _assert_holds(out, safety_factor=1.5):
    """Issue #13's "designs that hold": every optimized (and pruned) unit passes frame.check,
    the reassembled whole holds safety_factor x the design load by the governing criterion
    (frame.prune may trade a unit's surplus for weight, so a unit's own collapse load need not
    rise), and the weight falls against the sized units."""
    from fabflow.nodes.frame.collapse import collapse_load

    for chk in out["optimized_checks"]:
        assert chk.figures["fabricable"], [n for n, c in chk.checks.items() if not c["passed"]]
    for rep in out["report"]:
        f = rep.figures
        assert all(v == 0 for v in f["violations_after"].values()), f["violations_after"]
        assert f["max_stress_ratio_after"] < 1.0
        if "topology" not in out or not out["topology"].figures["enabled"]:
            assert f["weight_kg_after"] < f["weight_kg_before"]
    # with frame.topology a unit's report starts after the topology step, and the shape stage
    # may add a little length (stool: +0.8 % on one unit): the weight falls against the sized
    # units as a whole
    assert (sum(u.weight() for u in out["optimized"])
            < out["sizing"].figures["weight_after_kg"])
    assert out["sizing"].figures["holds"]
    assert collapse_load(out["whole_optimized"]).factor >= safety_factor


@pytest.mark.slow
@pytest.mark.timeout(1800)  # a thesis-grid wall: S and I together 15.5 min at load 1
# measured 2026-12-24 (every bar counted, art_gain 1, 5 cm move limit): S acceptable stop
# after 273 iterations, straight bars 4.09 / 0.79, as built (frame.letter_density's
# built_*) 1.86 / 0.92, collapse 3.19; I after 290, 1.49 / 0.73, as built 1.55 / 0.88,
# collapse 18.6. With the straight bars alone counted the straight-bar figures were as high
# (S 4.45 / 0.79, I 1.64 / 0.93) but the walls as built showed rungs, not an S (1.48 / 0.71),
# and a faint I (1.41 / 0.68): the as-built Pearson >= 0.8 tells the two apart
@pytest.mark.parametrize("letter", ["S", "I"])
def test_letter_wall(letter):
    """Issue #13 item 4 on the thesis's grids (15 x 19 for S, 15 x 21 for I): the letter shows
    in the straight-bar density (contrast >= 1.3, Pearson >= 0.5), every unit passes
    frame.check, holds 1.5 x the design load by the combined criterion, and IPOPT converges
    (optimal or the acceptable stop, not the iteration cap)."""
    from fabflow.nodes.frame.collapse import collapse_load

    out = _run(GRAPHS / f"frameform_wall_letter_{letter}.yaml")
    (den,) = out["density"]
    m = den.figures
    assert m["contrast"] >= 1.3 and m["pearson_log_ratio"] >= 0.5, m
    # and as built, every bar at its real width: what a person sees
    assert m["built_contrast"] >= 1.4 and m["built_pearson"] >= 0.8, m
    assert m["built_contrast_initial"] < 1.1  # the initial wall shows no letter
    prm = FabParams(reach_box=(2.0, 2.0, 2.0))
    for fr, opt in zip(out["optimized"], out["optimization"], strict=True):
        chk = check_report(fr, prm, stress=True)
        assert chk.figures["fabricable"], [n for n, c in chk.checks.items() if not c["passed"]]
        assert collapse_load(fr).factor >= 1.5
        assert opt.figures["ipopt_status"] in (0, 1), opt.figures["ipopt_message"]
        if letter == "S":  # the S by topology (letter_topology): measured 238 of 327 removed
            f = opt.figures
            assert f["letter_topology"] and f["letter_removed"] > 0.5 * f["letter_candidates"]


@pytest.mark.slow
def test_wall_topology_removes_bars():
    out = _run(GRAPHS / "frameform_wall_topology.yaml")
    _assert_improved(out, reach_box=(2.0, 2.0, 2.0))
    # topology by the optimizer on the whole (frame.topology) before the shape stage: most
    # straight bars go under the top load (measured 591 of 645 removed, 15.09 -> 10.15 kg)
    tp = out["topology"].figures
    assert tp["removed_bars"] > 0.4 * tp["candidates"], tp["removed_per_pass"]
    sized_kg = out["sizing"].figures["weight_after_kg"]
    assert sum(u.weight() for u in out["optimized"]) < 0.85 * sized_kg


@pytest.mark.slow
def test_wall_loadcases():
    out = _run(GRAPHS / "frameform_wall_loadcases.yaml")
    collapse = {}
    for case in ("top", "shear", "cantilever"):
        (rep,) = out[f"{case}_report"]
        f = rep.figures
        assert f["fabricable"] and all(v == 0 for v in f["violations_after"].values())
        assert f["weight_kg_after"] < f["weight_kg_before"]
        assert f["collapse_load_N_after"] > f["collapse_load_N_before"]
        collapse[case] = f["collapse_load_N_after"]
    # the load case changes the result: the cantilever is the weakest, the top load the least
    assert collapse["top"] > collapse["shear"] > collapse["cantilever"]


@pytest.mark.slow
def test_wall_2x2_against_global():
    out = _run(GRAPHS / "frameform_wall_2x2_opt.yaml")
    assert len(out["decomposed_report"]) == 4
    for rep in [*out["decomposed_report"], *out["global_report"]]:
        f = rep.figures
        assert f["fabricable"] and f["weight_kg_after"] < f["weight_kg_before"]
        assert f["collapse_load_N_after"] > f["collapse_load_N_before"]
    assert out["decomposed_whole_optimized"].n_nodes > 0
