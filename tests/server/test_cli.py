"""`fabflow serve` / `fabflow send` through server/cli.py: a real server process on 127.0.0.1
(token from the environment), inputs read through their declared types, outputs written."""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fabflow.engine.types import codec_for, read_value
from fabflow.nodes.types import Mesh
from fabflow.server.app import ConfigError, ServerConfig, check_config
from fabflow.server.cli import add_send_arguments, add_serve_arguments, send_main, serve_main

from .conftest import GRAPHS

ROOT = Path(__file__).resolve().parents[2]


def parse(adder, argv):
    p = argparse.ArgumentParser()
    adder(p)
    return p.parse_args(argv)


def test_serve_arguments_and_host_policy(capsys):
    a = parse(add_serve_arguments, [])
    assert a.host == "127.0.0.1" and a.port == 8765 and not a.allow_inline
    a = parse(add_serve_arguments, ["--max-message-size", "64MiB", "--workers", "3",
                                    "--token", "t", "--graphs", str(GRAPHS), "--allow-inline"])
    assert a.max_message_size == 64 * 2**20 and a.workers == 3 and a.graphs == [str(GRAPHS)]
    # another interface needs an explicit flag (checked before binding anything)
    assert serve_main(parse(add_serve_arguments, ["--host", "0.0.0.0"])) == 2
    assert "--allow-remote" in capsys.readouterr().err
    with pytest.raises(ConfigError):
        check_config(ServerConfig(host="192.168.1.5"))
    w = check_config(ServerConfig(host="0.0.0.0", allow_remote=True))
    assert w and "WARNING" in w[0] and "No --token" in w[0]
    w = check_config(ServerConfig(host="0.0.0.0", allow_remote=True, token="x"))
    assert "token is required" in w[0]
    assert check_config(ServerConfig()) == []
    with pytest.raises(ConfigError):
        check_config(ServerConfig(graphs=["/no/such/folder"]))


@pytest.fixture(scope="module")
def served():
    env = {**os.environ, "FABFLOW_TOKEN": "env-token", "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "fabflow.server.cli", "serve", "--port", "0", "--graphs",
         str(GRAPHS), "--executor", "serial", "--allow-inline", "--nodes-module",
         "tests.server.nodes_for_tests", "--log-level", "WARNING"],
        cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
    url = None
    t0 = time.time()
    lines = []
    while time.time() - t0 < 30:
        line = proc.stderr.readline()
        lines.append(line)
        m = re.search(r"listening on (ws://127\.0\.0\.1:\d+)", line)
        if m:
            url = m.group(1)
            break
        if proc.poll() is not None:
            break
    assert url, "".join(lines)
    yield url
    proc.terminate()
    proc.wait(10)


def send(url, *argv, token="env-token"):
    a = parse(add_send_arguments, [*argv, "--url", url, "--token", token, "--quiet"])
    return send_main(a)


def test_send_reads_inputs_and_writes_outputs(served, tmp_path):
    m = Mesh(np.random.rand(6, 3), np.array([[0, 1, 2], [2, 3, 4], [3, 4, 5]]))
    ply = tmp_path / "in.ply"
    codec_for("Mesh").write(m, ply)
    out = tmp_path / "out"
    # a local graph path names the server's graph by its file stem
    rc = send(served, str(GRAPHS / "pipeline.yaml"), "--input", f"mesh={ply}",
              "--set", "plus.b=0.5", "--out", str(out))
    assert rc == 0
    run = json.loads((out / "run.json").read_text())
    assert run["ok"] and run["counts"] == {"computed": 3}
    back = read_value(out / "scaled.ply", "Mesh")
    np.testing.assert_allclose(back.vertices, 2 * m.vertices, rtol=1e-6)
    assert json.loads((out / "total.json").read_text()) == 3.5
    # inline: the local file is sent as YAML
    rc = send(served, str(GRAPHS / "trivial.yaml"), "--inline", "--set", "x=2", "--out",
              str(tmp_path / "inl"))
    assert rc == 0 and json.loads((tmp_path / "inl" / "y.json").read_text()) == 3.0


def test_send_failures(served, tmp_path, capsys):
    assert send(served, "trivial", token="wrong") == 1
    assert "unauthorized" in capsys.readouterr().err
    assert send(served, "no_such_graph") == 1
    assert "unknown_graph" in capsys.readouterr().err
    assert send(served, "failing", "--out", str(tmp_path / "f")) == 1
    run = json.loads((tmp_path / "f" / "run.json").read_text())
    assert not run["ok"] and run["missing"] == ["after"]
    assert send(served, "trivial", "--input", "nope=x.ply") == 2
    assert send(served, "trivial", "--set", "novalue") == 2
    assert send(served, "broken/invalid") == 1
    err = capsys.readouterr().err
    assert "graph_invalid" in err and "invalid.yaml:" in err
    assert send(served, "sleep", "--timeout", "0.3") == 1
    assert "timed out" in capsys.readouterr().err


def test_serve_and_hops_read_their_shared_flags_alike():
    # the listening, executor and plugin flags are defined once (server/cli.py) for both
    from fabflow.server.hops_cli import add_hops_arguments

    argv = ["--host", "0.0.0.0", "--allow-remote", "--token", "t0k", "--graphs", "g1",
            "--graphs", "g2", "--allow-read", "r", "--executor", "serial", "--workers", "2",
            "--scheduler", "tcp://x:1", "--session-cache", "1MiB", "--plugin", "m1",
            "--nodes-module", "m2", "--log-level", "DEBUG"]
    a, b = parse(add_serve_arguments, argv), parse(add_hops_arguments, argv)
    shared = ("host", "allow_remote", "token", "graphs", "allow_read", "executor", "workers",
              "scheduler", "session_cache", "nodes_module", "log_level")
    assert {k: getattr(a, k) for k in shared} == {k: getattr(b, k) for k in shared}
    assert a.session_cache == 2**20 and a.nodes_module == ["m1", "m2"]
    assert (a.port, b.port) == (8765, 6500)  # each listener its own default port
