"""The path resolver: what a graph may include and read, decided before any file is opened."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fabflow.engine.graph import GraphError, load_graph, parse_graph
from fabflow.engine.node import Context
from fabflow.engine.paths import PathPolicy, PathRefused
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine
from tests.open_audit import never_opened


@pytest.fixture
def canary(tmp_path):
    """A graph folder and, beside it, a secret folder with canary files nobody may open."""
    root = tmp_path / "graphs"
    secret = tmp_path / "secret"
    root.mkdir()
    secret.mkdir()
    files = {}
    for name, text in (("sub.yaml", "canary_9f2_key: 1\nfabflow: 1\nnodes: {}\n"),
                       ("data.txt", "canary 9f2 content\n")):
        (secret / name).write_text(text)
        files[name] = secret / name
    (root / "link.yaml").symlink_to(secret / "sub.yaml")  # a symlink inside pointing out
    with never_opened(files.values()):
        yield root, secret


def _graph(type_: str) -> str:
    return f"fabflow: 1\nname: g\nnodes:\n  s: {{type: {json.dumps(type_)}}}\n"


def test_subgraph_outside_is_refused_before_opening(canary, reg):
    root, secret = canary
    paths = PathPolicy.within([str(root)])
    for t in (str(secret / "sub.yaml"), "../secret/sub.yaml", "link.yaml",
              "../secret/missing.yaml"):
        with pytest.raises(GraphError) as ei:
            parse_graph(_graph(t), base_dir=root, registry=reg, paths=paths)
        msg = str(ei.value)
        assert "lies outside the folders" in msg and "canary" not in msg, msg
        assert str(secret.resolve()) not in msg.replace(t, "")  # only the path as written
    # same message whether the refused file exists or not (no existence oracle)
    msgs = []
    for t in ("../secret/sub.yaml", "../secret/nothing_here.yaml"):
        with pytest.raises(GraphError) as ei:
            parse_graph(_graph(t), base_dir=root, registry=reg, paths=paths)
        msgs.append(str(ei.value).replace(t, "T"))
    assert msgs[0] == msgs[1]


def test_input_default_subgraph_outside_is_refused(canary, reg):
    root, secret = canary
    text = ("fabflow: 1\nname: g\ninputs:\n  x: {type: Any, default: {node: "
            f"{json.dumps(str(secret / 'sub.yaml'))}}}}}\nnodes: {{}}\n")
    with pytest.raises(GraphError) as ei:
        parse_graph(text, base_dir=root, registry=reg,
                    paths=PathPolicy.within([str(root)]))
    assert "lies outside the folders" in str(ei.value) and "canary" not in str(ei.value)


def test_graph_file_outside_is_refused(canary, reg):
    root, secret = canary
    with pytest.raises(GraphError) as ei:
        load_graph(secret / "sub.yaml", reg, PathPolicy.within([str(root)]))
    assert "lies outside" in str(ei.value) and "canary" not in str(ei.value)


def test_unrestricted_policy_keeps_the_cli_lookup(tmp_path, monkeypatch, reg):
    """Without roots (the CLI): subgraphs beside the graph, input files beside it, else in
    the working directory, as written."""
    (tmp_path / "sub.yaml").write_text("fabflow: 1\nnodes: {}\n")
    g = parse_graph(_graph("sub.yaml"), base_dir=tmp_path, registry=reg)
    assert g.nodes["s"].subgraph is not None
    p = PathPolicy()
    (tmp_path / "here.txt").write_text("x")
    assert p.locate("here.txt", tmp_path) == str(tmp_path / "here.txt")
    assert p.locate("elsewhere.txt", tmp_path) == "elsewhere.txt"
    assert p.locate("/abs/file.txt", tmp_path) == "/abs/file.txt"
    monkeypatch.chdir(tmp_path)
    assert PathPolicy.for_graph_file(tmp_path / "g.yaml").allows("here.txt")


def test_read_params_refused_before_opening(canary):
    root, secret = canary
    paths = PathPolicy.within([str(root)])
    ctx = Context(allowed_roots=paths.roots)
    for written in (str(secret / "data.txt"), "../secret/data.txt", "../secret/none.txt"):
        located = paths.locate(written, root)
        assert located == written  # a refused candidate is never looked at
        with pytest.raises(PathRefused) as ei:
            ctx.resolve_path(located)
        assert str(ei.value).startswith(f"path {written!r} lies outside")
        assert "canary" not in str(ei.value)
    (root / "ok.txt").write_text("fine")
    assert ctx.resolve_path(paths.locate("ok.txt", root)) == str((root / "ok.txt").resolve())


def test_engine_run_uses_the_graph_policy(canary):
    """A node reading a declared input file: the graph's policy reaches the node's Context."""
    root, secret = canary
    reg = Registry()
    reg.add_module("fabflow.nodes.mesh.nodes")
    for written in (str(secret / "data.txt"), "../secret/data.txt"):
        g = parse_graph(f"fabflow: 1\nname: g\nnodes:\n  m: {{type: mesh.load, params: "
                        f"{{path: {json.dumps(written)}}}}}\noutputs:\n  mesh: m\n",
                        base_dir=root, registry=reg, paths=PathPolicy.within([str(root)]))
        res = Engine(registry=reg).run(g)
        assert not res.ok
        err = res.status["m"].error
        assert "outside the folders" in err and "canary" not in err, err


def test_policy_resolves_symlinks(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "a" / "out").symlink_to(tmp_path / "b")
    p = PathPolicy.within([str(tmp_path / "a")])
    assert not p.allows(tmp_path / "a" / "out" / "x")
    assert p.allows(tmp_path / "a" / "x")
    assert not p.allows(Path(tmp_path / "a" / ".." / "b" / "x"))
