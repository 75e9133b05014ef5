"""frame.sequence: fabrication order (pre-bent first bar, bars attached bottom-up)."""

import json

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.engine.types import read_value, write_value
from fabflow.nodes.frame import decompose as dk
from fabflow.nodes.frame import initialize as ik
from fabflow.nodes.frame import parameterize as pk
from fabflow.nodes.frame.nodes import sequence as sequence_node
from fabflow.nodes.frame.sequence import fabrication_sequence
from fabflow.nodes.frame.types import STRAIGHT, Frame, grid_frame
from tests.nodes.frame.frameform_fixtures import plate_stripes

OPS = {"move", "align", "bend", "align_insertion", "insert", "clamp", "cross_weld", "cut",
       "move_on"}


@pytest.fixture(scope="module")
def frame():
    units, _, _ = dk.decompose(plate_stripes(grad=True), [])
    return ik.initialize(pk.parameterize(units[0]))


def test_order_and_operations(frame):
    seq = fabrication_sequence(frame)
    steps = seq.steps
    assert steps[0]["action"] == "prebend_by_hand"
    low = [float(frame.nodes[s["nodes"], 2].min()) for s in steps]
    assert low[0] == pytest.approx(frame.nodes[:, 2].min())  # the lowest bar first
    assert len(steps) == len(frame.chains)
    assert sorted(s["continuous_bar"] for s in steps) == list(range(len(frame.chains)))
    built = {steps[0]["continuous_bar"]}
    chain_of = frame.chain_of_node()
    inserted = []
    for s in steps[1:]:
        ops = s["operations"]
        assert {o["op"] for o in ops} <= OPS
        assert ops[0]["op"] == "move"
        for o in ops:
            if o["op"] == "insert":
                # a straight bar is inserted when its second continuous bar is built
                assert chain_of[o["to"]] in built and chain_of[o["from"]] == s["continuous_bar"]
                inserted.append(o["straight_bar"])
                assert o["length"] == pytest.approx(
                    float(np.linalg.norm(frame.nodes[o["to"]] - frame.nodes[o["from"]])), abs=1e-6)
        # each step attaches its bar to the part already built
        assert any(o["op"] == "insert" for o in ops)
        built.add(s["continuous_bar"])
    sb = np.flatnonzero(frame.bar_kind == STRAIGHT)
    assert sorted(inserted) == sorted(sb.tolist())  # every straight bar exactly once
    assert seq.figures["straight_bars_inserted"] == len(sb)
    # the bar is fed from its lower end: first nodes lower than the last (wall-like plate)
    for s in steps[1:]:
        n = s["nodes"]
        assert frame.nodes[n[0], 2] <= frame.nodes[n[-1], 2] + 1e-9


def test_bends_are_reported_in_degrees():
    fr = grid_frame(5, 3, z_wave=0.01)
    fr = fr.replace(nodes=fr.nodes[:, [0, 2, 1]])  # stand it up: rows become heights
    seq = fabrication_sequence(fr)
    bends = [o for s in seq.steps[1:] for o in s["operations"] if o["op"] == "bend"]
    assert bends and all(0 <= b["angle"] < 60 for b in bends)


def test_json_codec(tmp_path, frame):
    seq = sequence_node(frame)
    (p,) = write_value(seq, tmp_path, "s")
    d = json.loads(p.read_text())
    assert d["type"] == "FabSequence" and len(d["steps"]) == len(frame.chains)
    back = read_value(p, "FabSequence")
    assert back.figures == seq.figures


def test_frame_without_continuous_bars():
    fr = Frame(np.zeros((2, 3)) + [[0, 0, 0], [0, 0, 0.05]], [[0, 1]], [STRAIGHT], [], None,
               None, None, None)
    with pytest.raises(NodeError, match="no continuous bars"):
        sequence_node(fr)
