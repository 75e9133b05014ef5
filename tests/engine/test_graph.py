"""Graph parsing and validation: every problem at once, with positions and suggestions."""

import textwrap

import pytest

from fabflow.engine.graph import GraphError, load_graph, parse_graph


def problems(text, reg, **kw):
    with pytest.raises(GraphError) as ei:
        parse_graph(textwrap.dedent(text), registry=reg, **kw)
    return ei.value.problems


def test_valid_graph_describe(reg):
    g = parse_graph(textwrap.dedent("""
        fabflow: 1
        name: demo
        inputs:
          x: {type: float, default: 2.0}
        nodes:
          a: {type: t.mul, in: {a: $x}, params: {k: 3}}
        outputs:
          y: a
    """), registry=reg)
    d = g.describe()
    assert d["name"] == "demo"
    assert d["inputs"][0] == {"name": "x", "type": "float", "required": False, "default": 2.0}
    k = next(p for p in d["params"] if p["name"] == "k")
    assert k["default"] == 3 and k["range"] == [-100, 100]
    assert d["outputs"] == [{"name": "y", "type": "float"}]


def test_many_errors_reported_at_once_with_lines(reg):
    text = """\
        fabflow: 1
        nodes:
          a: {type: t.cosnt}
          b:
            type: t.add
            in: {a: c, q: a}
            params: {offfset: 1}
          c: {type: t.mul, in: {a: b}, params: {k: 1000}}
          d: {type: t.sum, in: {xs: nowhere.out}}
          e: {type: t.add}
        outputs:
          z: zz
    """
    ps = problems(text, reg)
    msgs = [(p.line, p.message) for p in ps]
    def find(fragment):
        hits = [m for m in msgs if fragment in m[1]]
        assert hits, f"missing {fragment!r} in {msgs}"
        return hits[0]
    assert find("unknown node type 't.cosnt'; did you mean 't.const'?")[0] == 3
    assert find("has no input 'q'")[0] == 6
    assert find("has no param 'offfset'; did you mean 'offset'?")[0] == 7
    assert find("must be <= 100, got 1000")[0] == 8
    cyc = find("cycle:")
    assert "b -> c -> b" in cyc[1] or "c -> b -> c" in cyc[1]
    assert find("unknown node 'nowhere'")[0] == 9
    assert find("missing its required input 'a'")[0] == 10
    assert find("output 'z': unknown node 'zz'")[0] == 12
    assert all(p.file == "<inline>" and p.col >= 1 for p in ps)


def test_duplicate_ids_and_unknown_keys(reg):
    ps = problems("""
        nodes:
          a: {type: t.const}
          a: {type: t.const}
          b: {type: t.const, parms: {}}
        extra: 1
    """, reg)
    text = "\n".join(p.message for p in ps)
    assert "duplicate key 'a'" in text
    assert "unknown key 'parms'; did you mean 'params'?" in text
    assert "unknown top-level key 'extra'" in text


def test_type_mismatch(reg):
    ps = problems("""
        nodes:
          s: {type: t.split, in: {a: 1.0}}
          n: {type: t.norm, in: {x: s.lo}}
    """, reg)
    assert any("expects ndarray, but s.lo gives float" in p.message for p in ps)


def test_bad_param_types_and_choices(reg):
    ps = problems("""
        nodes:
          a: {type: t.array, params: {n: 1.5, dtype: f16}}
    """, reg)
    text = "\n".join(p.message for p in ps)
    assert "param 'n' expects an integer" in text
    assert "param 'dtype' must be one of ['f8', 'f4']" in text


def test_yaml_syntax_error_has_position(reg):
    ps = problems("nodes:\n  a: {type: t.const\n", reg)
    assert ps[0].line >= 2 and "not valid YAML" in ps[0].message


def test_unsafe_yaml_rejected(reg):
    ps = problems("nodes: !!python/object/apply:os.system ['echo hi']\n", reg)
    assert "not valid YAML" in ps[0].message


def test_ambiguous_multi_output_ref(reg):
    ps = problems("""
        nodes:
          s: {type: t.split, in: {a: 1.0}}
          m: {type: t.mul, in: {a: s}}
    """, reg)
    assert any("has several outputs (lo, hi)" in p.message for p in ps)


def test_subgraph_validation_and_missing_file(reg, tmp_path):
    (tmp_path / "sub.yaml").write_text(textwrap.dedent("""
        inputs:
          x: {type: float}
        nodes:
          m: {type: t.mul, in: {a: $x}, params: {k: 10}}
        outputs:
          y: m
    """))
    (tmp_path / "main.yaml").write_text(textwrap.dedent("""
        nodes:
          a: {type: t.const, params: {value: 2}}
          s: {type: sub.yaml, in: {x: a}}
          t: {type: missing.yaml}
          u: {type: t.add, in: {a: s.y}}
        outputs: {u: u}
    """))
    with pytest.raises(GraphError) as ei:
        load_graph(tmp_path / "main.yaml", registry=reg)
    assert any("subgraph file 'missing.yaml' not found" in p.message and p.line == 5
               for p in ei.value.problems)


def test_missing_file():
    with pytest.raises(GraphError, match="not found"):
        load_graph("/nonexistent/graph.yaml")


def test_warns_about_unused_outputs(reg):
    g = parse_graph("nodes:\n  a: {type: t.const}\n  b: {type: t.const}\noutputs: {a: a}\n",
                    registry=reg)
    assert [w.name for w in g.warnings] == ["b"]
