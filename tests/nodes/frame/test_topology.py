"""frame.topology: the straight bars a decomposed structure does not need, removed by IPOPT on
all units' straight-bar areas at once on the reassembled whole."""

import numpy as np

from fabflow.nodes.frame.collapse import collapse_load
from fabflow.nodes.frame.nodes import topology as topology_node
from fabflow.nodes.frame.optimize import OptParams, optimize_frame
from fabflow.nodes.frame.sizing import with_diameter
from fabflow.nodes.frame.topology import whole_topology
from fabflow.nodes.frame.types import grid_frame
from fabflow.nodes.frame.unit_loads import unit_loads
from tests.nodes.frame.test_unit_loads import _split

NX, NY = 5, 4
FORCE = [0.0, 0.0, -40.0]
# the load on the column at the largest x (a cantilever plate clamped along y = 0)
LOAD = {"load_at": "highest", "load_axis": "x"}


def _units():
    """A 5 x 4 grid (continuous bars along x, straight bars along y, row y = 0 clamped) cut
    into a left unit (columns 0-2) and a right one (columns 2-4, the loaded edge at 4); 6 mm,
    the whole holds 6.1 x the load, so most straight bars are not needed."""
    g = with_diameter(grid_frame(NX, NY, spacing=0.05, load=0.0, z_wave=0.02), 0.006)
    idx = np.arange(g.n_nodes).reshape(NY, NX)
    return g, _split(g, [set(idx[:, :3].ravel()), set(idx[:, 2:].ravel())])


def test_whole_topology_keeps_the_load_path_and_drops_what_the_unloaded_unit_does_not_need():
    g, units = _units()
    r = whole_topology(units, force=FORCE, params=OptParams(w_sparse=3.0, max_iter=80), **LOAD)
    # every pass's IPOPT run stops by itself on this small frame
    assert all(p["ipopt_status"] in (0, 1) for p in r.passes)
    assert r.factor_before > 5 and r.factor_after >= 1.5 and r.required == 1.5
    left, right = r.units
    # the unloaded left unit keeps only what holds its rows to the clamp: one straight bar per
    # gap between neighbouring rows (fewer would cut a row loose in the unit alone)
    assert int(left.straight.sum()) == NY - 1
    # the right unit keeps the straight bars of the loaded edge (the load's way to the clamp)
    edge_x = g.nodes[:, 0].max()
    s = right.bars[right.straight]
    on_edge = np.all(np.isclose(right.nodes[s][:, :, 0], edge_x), axis=1)
    assert on_edge.sum() == NY - 1
    assert sum(r.removed) == r.candidates - int(left.straight.sum() + right.straight.sum())
    assert r.weight_after_kg < r.weight_before_kg
    # the units still analyse alone (no loose part) and the whole holds what the step says
    res = unit_loads(r.units, FORCE, **LOAD)
    assert abs(collapse_load(res.whole).factor - r.factor_after) < 1e-6 * r.factor_after
    # the former route, frame.optimize's area stage per unit under the handed-over loads and
    # the interface rows, removes none of them
    per_unit = [optimize_frame(u, OptParams(w_sparse=3.0, whole_target=1.5))
                for u in unit_loads(units, FORCE, **LOAD).units]
    assert sum(o.report.figures["removed_bars"] for o in per_unit) < sum(r.removed)


def test_topology_node_reports_and_passes_through_when_disabled():
    _, units = _units()
    off = topology_node(units, enabled=False)
    assert off.units == units and off.report.figures["removed_bars"] == 0
    out = topology_node(units, force=FORCE, passes=1, **LOAD)
    fig = out.report.figures
    assert fig["removed_bars"] > 0 and fig["passes"] == 1
    assert fig["removed_bars"] == sum(fig["removed_per_unit"]) == fig["removed_per_pass"][0]
    assert out.report.checks["collapse_factor"]["passed"]
    assert fig["weight_saved_kg"] > 0
    assert [u.n_bars for u in out.units] == [u.n_bars - k for u, k in
                                             zip(units, fig["removed_per_unit"], strict=True)]
