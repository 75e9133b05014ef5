"""What the editor needs from the engine (issue #15): problems on their node and field, the
graph drawn even when it is invalid, any node port or input as a run output, the early-cutoff
flag, and a top-level ``ui:`` section that is accepted and ignored."""

from __future__ import annotations

import textwrap

import pytest

from fabflow.engine.graph import (
    GraphError,
    check_graph,
    node_ports,
    parse_graph,
    resolve_output,
    with_outputs,
)
from fabflow.engine.run import Engine

CHAIN = """
    name: chain
    inputs:
      x: {type: float, default: 1.0}
      n: {type: int, default: 4}
    nodes:
      a: {type: t.add, in: {a: $x}, params: {offset: 0.25}}
      r: {type: t.round, in: {a: a}}
      m: {type: t.mul, in: {a: r}, params: {k: 3}}
      xs: {type: t.range, params: {n: $n}}
      each: {type: t.mul, in: {a: xs}}
      s: {type: t.sum, in: {xs: each}}
    outputs:
      y: m
      total: s
    ui:
      nodes: {a: [0, 0], r: [200, 0]}
      camera: {position: [1, 2, 3], target: [0, 0, 0]}
      anything: [1, {deep: true}]
"""


def G(text, reg):
    return parse_graph(textwrap.dedent(text), registry=reg)


def test_ui_section_is_accepted_and_ignored(reg):
    g = G(CHAIN, reg)
    plain = G(CHAIN.split("    ui:")[0], reg)
    assert g.describe() == plain.describe()
    e = Engine(registry=reg)
    assert e.run(g).outputs == e.run(plain).outputs


def test_problems_name_node_and_field(reg):
    bad = (CHAIN.replace("k: 3", "k: 300").replace("t.round", "t.rownd")
           .replace("{a: a}}\n      m", "{a: a, b: a}}\n      m")
           .replace("in: {xs: each}", "in: {xs: each, q: m}")
           .replace("offset: 0.25", "offset: 0.25, nope: 1"))
    with pytest.raises(GraphError) as ei:
        G(bad, reg)
    got = {(p.node, p.field) for p in ei.value.problems}
    assert ("m", "k") in got            # out of range
    assert ("r", None) in got           # unknown node type
    assert ("s", "q") in got            # unknown input port
    assert ("a", "nope") in got         # unknown param
    for p in ei.value.problems:
        d = p.to_dict()
        assert d["node"] in {"m", "r", "s", "a"} and "line" in d


def test_link_problem_gives_the_engine_reason(reg):
    bad = CHAIN.replace("in: {xs: each}", "in: {xs: m}")
    with pytest.raises(GraphError) as ei:
        G(bad, reg)
    [p] = ei.value.problems
    assert (p.node, p.field) == ("s", "xs")
    assert "expects list[float]" in p.message and "gives float" in p.message


def test_check_graph_returns_the_graph_with_its_problems(reg):
    g, problems, warnings = check_graph(textwrap.dedent(CHAIN.replace("t.round", "t.nope")),
                                        registry=reg)
    assert g is not None and set(g.nodes) == {"a", "r", "m", "xs", "each", "s"}
    assert [(p.node, p.field) for p in problems] == [("r", None)]
    ports = node_ports(g)
    assert "r" not in ports  # unknown type: no ports
    assert ports["a"] == {"inputs": {"a": "float", "b": "float"}, "outputs": {"out": "float"},
                          "mapped": False}
    assert ports["each"]["mapped"] is True and ports["s"]["mapped"] is False
    g, problems, _ = check_graph("nodes: [1, 2", registry=reg)
    assert g is None and problems and problems[0].node is None


def test_outputs_may_name_node_ports_nodes_and_inputs(reg):
    g = G(CHAIN, reg)
    assert resolve_output(g, "y").node == "m"
    assert resolve_output(g, "r").port == "out"
    assert resolve_output(g, "$x").input == "x"
    for bad in ("$nope", "nonode", "m.nope"):
        with pytest.raises(GraphError):
            resolve_output(g, bad)
    assert with_outputs(g, ["y", "total"]) is g
    r = Engine(registry=reg).run(g, outputs=["a", "m.out", "$x", "$n", "each", "y"])
    assert r.ok
    assert r.outputs == {"a": 1.25, "m.out": 3.0, "$x": 1.0, "$n": 4,
                         "each": [0.0, 2.0, 4.0, 6.0], "y": 3.0}
    assert set(r.status) == {"a", "r", "m", "xs", "each"}  # s is not needed
    r = Engine(registry=reg).run(g, outputs=["r"])
    assert set(r.status) == {"a", "r"}
    e = Engine(registry=reg)
    rows = e.explain(g, outputs=["r"])
    assert [row["node"] for row in rows] == ["a", "r"]


def test_unchanged_marks_early_cutoff(reg):
    g = G(CHAIN, reg)
    e = Engine(registry=reg)
    events: list = []
    r1 = e.run(g, on_event=events.append)
    assert not any(s.unchanged for s in r1.status.values())
    events.clear()
    # a: 1.25 -> 1.3, r rounds both to 1.0: r recomputes to the same value, m is a cache hit
    r2 = e.run(g, overrides={"a.offset": 0.3}, on_event=events.append)
    assert r2.status["a"].state == "computed" and not r2.status["a"].unchanged
    assert r2.status["r"].state == "computed" and r2.status["r"].unchanged
    assert r2.status["m"].state == "cached" and not r2.status["m"].unchanged
    fin = {ev.node: ev.data for ev in events if ev.kind == "node_finished"}
    assert fin["r"]["unchanged"] is True and fin["a"]["unchanged"] is False
    assert r2.status["r"].to_dict()["unchanged"] is True
    # a real change is not "unchanged"
    r3 = e.run(g, overrides={"a.offset": 2.0})
    assert not r3.status["r"].unchanged and r3.status["m"].state == "computed"
