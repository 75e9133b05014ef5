"""Designs that hold and the thesis's topology (issue #13): frame.size_rebar's discrete rebar
choice and frame.prune's removal of straight bars the whole structure does not need."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fabflow.nodes.frame.collapse import collapse_load
from fabflow.nodes.frame.prune import prune_straight_bars
from fabflow.nodes.frame.sizing import choose_diameters, with_diameter
from fabflow.nodes.frame.types import stool_unit
from fabflow.nodes.frame.unit_loads import unit_loads

F = [0.0, 0.0, -1500.0]
GRAPHS = Path(__file__).resolve().parents[3] / "graphs"


def whole_factor(frames) -> float:
    return collapse_load(unit_loads(frames, F).whole).factor


def test_sizing_takes_the_smallest_diameter_that_holds():
    f = stool_unit(3, 5)  # 4.5 mm: collapse factor about 0.52 at 1500 N
    assert whole_factor([f]) < 1.5
    s = choose_diameters([f], F, safety_factor=1.5)
    assert s.holds and s.factor_after >= 1.5
    (d,) = s.diameters
    # independently: d holds, the next smaller size of the list does not
    sizes = [0.006, 0.008, 0.010, 0.012, 0.014, 0.016]
    assert d in sizes
    assert whole_factor([with_diameter(f, d)]) == pytest.approx(s.factor_after, rel=1e-9)
    k = sizes.index(d)
    assert k > 0 and whole_factor([with_diameter(f, sizes[k - 1])]) < 1.5
    assert np.allclose(s.units[0].area, np.pi * d**2 / 4)


def test_sizing_keeps_a_frame_that_holds_and_says_when_it_cannot():
    f = with_diameter(stool_unit(3, 5), 0.010)
    s = choose_diameters([f], F, safety_factor=1.5)
    assert s.holds and "unchanged" in s.message and s.diameters == [0.010]
    s = choose_diameters([stool_unit(3, 5)], F, safety_factor=1e6, diameters=[0.006, 0.008])
    assert not s.holds and "CANNOT" in s.message and s.diameters == [0.008]


def test_prune_removes_unneeded_straight_bars_and_keeps_the_factor():
    s = choose_diameters([stool_unit(3, 5)], F, safety_factor=1.5)
    units = unit_loads(s.units, F).units
    p = prune_straight_bars(units, safety_factor=1.5)
    assert sum(p.removed) >= 1
    assert p.factor_after >= p.required >= 1.5
    assert p.weight_after_kg < p.weight_before_kg
    (u0,), (u1,) = units, p.units
    assert int(u0.straight.sum()) - int(u1.straight.sum()) == sum(p.removed)
    assert int((~u0.straight).sum()) == int((~u1.straight).sum())  # continuous bars all kept
    # every accepted bisection trial holds the requirement, the result re-analysed too
    assert all(t["factor"] >= p.required for t in p.trials if t["k"] == sum(p.removed))
    assert collapse_load(unit_loads(p.units, F).whole).factor >= 1.5


@pytest.mark.slow
def test_thesis_grid_counts():
    from fabflow.engine.graph import load_graph
    from fabflow.engine.registry import Registry
    from fabflow.engine.run import Engine

    reg = Registry()
    for m in ("fabflow.nodes.mesh.nodes", "fabflow.nodes.fem.nodes",
              "fabflow.nodes.frame.nodes", "fabflow.nodes.field.nodes"):
        reg.add_module(m)
    g = load_graph(GRAPHS / "frameform_stool_thesis.yaml", reg)
    res = Engine(reg).run(g, executor="serial")
    assert res.ok
    for fr in res.outputs["frames"]:  # 5 hoops x 12 straight bars per unit (thesis 5 x 10)
        assert len(fr.chains) == 5 and int(fr.straight.sum()) == 12
    assert all(c["passed"] for r in res.outputs["optimized_checks"]
               for c in r.checks.values()), "optimized units fail frame.check"
    from fabflow.nodes.frame.collapse import collapse_load

    assert collapse_load(res.outputs["whole_optimized"]).factor >= 1.5


def test_sizing_keeps_the_bars_clearance():
    from itertools import combinations

    from fabflow.nodes.frame.fabrication import segment_distance
    from fabflow.nodes.frame.sizing import clearance_deficit

    f = stool_unit(3, 5)
    # independently: the closest two straight bars (no shared node), brute force
    P, B = f.nodes, f.bars
    s = np.flatnonzero(f.straight)
    dmin = min(float(segment_distance(P[B[i, 0]], P[B[i, 1]], P[B[j, 0]], P[B[j, 1]]))
               for i, j in combinations(s, 2) if not set(B[i]) & set(B[j]))
    for d in (0.012, 0.014):
        assert clearance_deficit(f, d) == pytest.approx(max(2 * d - dmin, 0.0), abs=1e-12)
    # no diameter holds 1e6: every unit ends at its largest admissible size, 12 mm (4.0 mm
    # short of the clearance, within the 5 mm slack; 14 mm is 8 mm short), and says so
    s = choose_diameters([f], F, safety_factor=1e6)
    assert not s.holds and s.diameters == [0.012] and s.admissible_max == [0.012]
    assert "CANNOT" in s.message and "clearance caps 12 mm" in s.message
    assert choose_diameters([f], F, safety_factor=1e6, clearance_slack=None).diameters == [0.016]
