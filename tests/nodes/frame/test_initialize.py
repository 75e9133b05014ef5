"""frame.initialize: continuous bars, branches, staggered straight bars, supports, zipper."""

from pathlib import Path

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.engine.graph import load_graph
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine
from fabflow.engine.types import write_value
from fabflow.nodes.frame import decompose as dk
from fabflow.nodes.frame import initialize as ik
from fabflow.nodes.frame import parameterize as pk
from fabflow.nodes.frame.fabrication import FabParams, check_report
from fabflow.nodes.frame.nodes import initialize as initialize_node
from fabflow.nodes.frame.types import STRAIGHT
from tests.nodes.frame.frameform_fixtures import fan_stripes, plate_stripes

GRAPHS = Path(__file__).resolve().parents[3] / "graphs"


def _frame(fs, seeds=(), families=None, **kw):
    units, cuts, _ = dk.decompose(fs, list(seeds), families)
    frames = [ik.initialize(pk.parameterize(u), **kw) for u in units]
    return frames, units, cuts


def _failing(fr, **kw):
    rep = check_report(fr, FabParams(**kw), stress=False)
    return sorted(n for n, c in rep.checks.items() if not c["passed"])


def test_plate_frame_passes_every_rule():
    (fr,), _, _ = _frame(plate_stripes(grad=False))
    assert _failing(fr) == []
    assert fr.validate() == []
    L = fr.lengths()[fr.straight]
    assert L.min() >= 0.028 and L.max() <= 0.105
    assert fr.lengths()[fr.continuous].min() >= 0.015
    assert fr.attrs["figures"]["fabricable"] and fr.attrs["violations"] == []
    # supports: the nodes of the lowest bar (the bottom edge)
    sup = fr.supports
    assert sup.any() and np.all(fr.nodes[sup, 2] <= 0.03)
    assert len(fr.chains) >= 4 and fr.straight.sum() >= 3 * (len(fr.chains) - 1)


def test_staggering_no_two_straight_bars_at_one_point():
    (fr,), _, _ = _frame(plate_stripes(grad=False))
    B = fr.bars[fr.bar_kind == STRAIGHT]
    cnt = np.bincount(B.ravel(), minlength=fr.n_nodes)
    assert cnt.max() == 1  # every weld point carries one straight bar
    # consecutive gaps are offset: on an inner bar the welds alternate between both sides
    chain_of = fr.chain_of_node()
    for c in fr.chains[1:-1]:
        side = []
        for i in c:
            r = np.flatnonzero((B == i).any(1))
            if len(r):
                j = B[r[0], 1] if B[r[0], 0] == i else B[r[0], 0]
                side.append(chain_of[j])
        assert len(set(side)) == 2  # bars to the neighbour below and above
        assert np.mean(np.diff(side) != 0) > 0.5  # mostly alternating
    # and the weld points on a bar are at least cont_min apart
    for c in fr.chains:
        assert np.linalg.norm(np.diff(fr.nodes[c], axis=0), axis=1).min() >= 0.015


def test_denser_bars_where_the_stress_is_high():
    (fr,), _, _ = _frame(plate_stripes(grad=True))
    assert fr.attrs["figures"]["branching_bars"] >= 1
    assert _failing(fr) == []

    def bars_crossing(x):
        n = 0
        for c in fr.chains:
            X = fr.nodes[c, 0]
            n += int(X.min() < x < X.max())
        return n

    assert bars_crossing(0.37) > bars_crossing(0.03)


def test_fan_gets_branching_bars_within_bounds():
    (fr,), _, _ = _frame(fan_stripes())
    figs = fr.attrs["figures"]
    assert figs["branching_bars"] >= 2
    assert any(fr.attrs["chain_branch"])
    L = fr.lengths()[fr.straight]
    assert L.min() >= 0.028 and L.max() <= 0.105
    bad = _failing(fr)
    assert "crossing" not in bad and "distinct_weld_points" not in bad
    assert "straight_min" not in bad and "straight_max" not in bad


def test_units_split_along_a_cut_meet_with_matching_bar_ends():
    frames, units, cuts = _frame(plate_stripes(grad=True), [[0.2, 0.0, 0.15]])
    assert len(frames) == 2
    cut = dk.cuts_polylines(cuts, units[0].mesh)  # noqa: F841  (the cut exists)
    ends = []
    for fr, u in zip(frames, units, strict=True):
        onc = u.mesh.vertices[u.attrs["cut_vertex"]]
        e = np.array([fr.nodes[c[k]] for c in fr.chains for k in (0, -1)])
        d = np.min(np.linalg.norm(e[:, None] - onc[None], axis=2), axis=1)
        ends.append(e[d < 0.01])  # the bar ends lying on the cut
    a, b = ends
    assert len(a) == len(b) >= 4
    da = np.min(np.linalg.norm(a[:, None] - b[None], axis=2), axis=1)
    assert da.max() < 1e-9
    for fr in frames:
        assert _failing(fr) == []


def test_initialize_node_material_loads_and_errors():
    units, _, _ = dk.decompose(plate_stripes(grad=False), [])
    par = pk.parameterize(units[0])
    fr = initialize_node(par, diameter=0.006, grade="B500B", load=[0, 0, -300])
    assert np.allclose(fr.diameter, 0.006)
    assert fr.material["grade"] == "B500B"
    assert fr.material["G"] == pytest.approx(210e9 / 2.6)
    assert fr.loads[:, 2].sum() == pytest.approx(-300)
    assert np.all(fr.nodes[fr.loads[:, 2] < 0, 2] >= 0.27)
    with pytest.raises(NodeError, match="total force"):
        initialize_node(par, load=[1, 2])
    with pytest.raises(NodeError, match="below straight_max"):
        initialize_node(par, straight_min=0.2)


def test_frame_pictures_highlight_violations(tmp_path):
    units, _, _ = dk.decompose(plate_stripes(grad=False), [])
    fr = ik.initialize(pk.parameterize(units[0]))
    bad = fr.replace(attrs={**fr.attrs, "violations": [0, 1]})
    files = write_value(bad, tmp_path, "f")
    assert {f.suffix for f in files} >= {".json", ".obj", ".ply", ".png"}


def _run_graph(path, **inputs):
    reg = Registry()
    for mod in ("fabflow.nodes.mesh.nodes", "fabflow.nodes.fem.nodes",
                "fabflow.nodes.frame.nodes", "fabflow.nodes.field.nodes"):
        reg.add_module(mod)
    g = load_graph(path, reg)
    res = Engine(reg).run(g, inputs=inputs)
    assert res.ok, {k: s.error for k, s in res.status.items() if s.error}
    return res.outputs


def test_small_wall_graph_end_to_end():
    """The wall graph on a small, coarse wall (real FEM, every FrameForm I node)."""
    from fabflow.nodes.mesh.primitives import make_primitive

    wall = make_primitive("wall", resolution=40, scale=0.3)
    out = _run_graph(GRAPHS / "frameform_wall.yaml", surface=wall)
    (fr,) = out["frames"]
    (rep,) = out["checks"]
    assert rep.figures["fabricable"], [n for n, c in rep.checks.items() if not c["passed"]]
    assert out["sequences"][0].figures["straight_bars_inserted"] == fr.straight.sum()


@pytest.mark.slow
@pytest.mark.parametrize("name,units", [("frameform_stool.yaml", 3),
                                        ("frameform_table.yaml", 3),
                                        ("frameform_wall_2x2.yaml", 4)])
def test_example_graphs(name, units):
    out = _run_graph(GRAPHS / name)
    assert len(out["frames"]) == units
    for fr, rep in zip(out["frames"], out["checks"], strict=True):
        bad = {n for n, c in rep.checks.items() if not c["passed"]}
        assert not bad & {"crossing", "distinct_weld_points", "straight_min", "straight_max",
                          "cont_min", "welded_to_continuous", "joins_two_continuous"}
        assert fr.supports.any()
    if name == "frameform_table.yaml":
        assert all(fr.attrs["figures"]["branching_bars"] > 0 for fr in out["frames"])
    for par in out["parameterizations"]:
        assert np.all(par.u[par.segment_vertices(par.u0)] == 0)
        assert np.all(par.u[par.segment_vertices(par.u1)] == 1)
        assert np.all(par.v[par.segment_vertices(par.v0)] == 0)
        assert np.all(par.v[par.segment_vertices(par.v1)] == 1)
    if name == "frameform_stool.yaml":
        assert all(rep.figures["fabricable"] for rep in out["checks"])
        # neighbouring units meet: their bar ends on the shared cuts coincide
        ends = [np.array([fr.nodes[c[k]] for c in fr.chains for k in (0, -1)])
                for fr in out["frames"]]
        for i in range(3):
            a, b = ends[i], ends[(i + 1) % 3]
            d = np.min(np.linalg.norm(a[:, None] - b[None], axis=2), axis=1)
            assert int(np.sum(d < 1e-9)) >= 6
