"""fem nodes inside a YAML graph run by the engine (params validation, caching, failures)."""

import textwrap

import numpy as np
import pytest

from fabflow.engine.graph import parse_graph
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine
from fabflow.nodes.fem import benchmarks as B
from fabflow.nodes.types import Mesh

GRAPH = """
    fabflow: 1
    name: fem-test
    inputs:
      surface: {type: Mesh}
    nodes:
      supports:
        type: fem.supports
        in: {mesh: $surface}
        params: {select: lowest, axis: z, kind: fixed}
      loads:
        type: fem.loads
        in: {mesh: $surface}
        params:
          cases:
            - name: top
              loads: [{type: total_force, force: [0, 0, -1500], select: highest, axis: z}]
            - name: sw
              loads: [{type: self_weight}]
      fem:
        type: fem.shell
        in: {mesh: $surface, supports: supports, loads: loads}
        params: {thickness: 0.005, layer: mid, case: top}
    outputs:
      result: fem.result
      tensors: fem.stress_tensors
      directions: fem.principal_directions
      report: fem.report
"""


@pytest.fixture(scope="module")
def reg():
    r = Registry()
    r.add_module("fabflow.nodes.fem.nodes")
    return r


def _mesh():
    V, F = B.stool_surface(n_rings=8, n_around=24)
    return Mesh(V, F, "stool")


def test_graph_runs_and_caches(reg):
    g = parse_graph(textwrap.dedent(GRAPH), registry=reg)
    eng = Engine(reg)
    m = _mesh()
    res = eng.run(g, inputs={"surface": m})
    assert res.ok, {k: s.error for k, s in res.status.items()}
    out = res.outputs
    assert out["tensors"].shape == (m.n_vertices, 3, 3)
    assert out["report"].passed
    assert np.isclose(out["result"].reactions[0, :, 2].sum(), 1500.0)
    again = eng.run(g, inputs={"surface": m})
    assert "fem" in again.cached
    changed = eng.run(g, inputs={"surface": m}, overrides={"fem.thickness": 0.004})
    assert "fem" in changed.computed and "supports" in changed.cached


def test_graph_reports_insufficient_supports(reg):
    text = GRAPH.replace("params: {select: lowest, axis: z, kind: fixed}",
                         "params: {select: lowest, axis: z, dofs: [uz]}")
    g = parse_graph(textwrap.dedent(text), registry=reg)
    res = Engine(reg).run(g, inputs={"surface": _mesh()})
    assert not res.ok
    err = res.status["fem"].error
    assert "not enough supports" in err and "translate along x" in err
    assert "Traceback" not in err
