"""The command line: run, validate, nodes --json, graph, --explain, errors, Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from fabflow.cli import _print_report, build_parser, main
from fabflow.engine.types import Report

ROOT = Path(__file__).resolve().parents[2]
FABFLOW = str(Path(sys.executable).with_name("fabflow"))


def test_nodes_json_catalogue(capsys):
    assert main(["nodes", "--json"]) == 0
    cat = json.loads(capsys.readouterr().out)
    names = {n["name"]: n for n in cat["nodes"]}
    assert "mesh.load" in names and "mesh.primitive" in names
    prim = names["mesh.primitive"]
    assert {"name", "version", "doc", "inputs", "params", "outputs"} <= set(prim)
    shape = next(p for p in prim["params"] if p["name"] == "shape")
    assert "stool" in shape.get("choices", []) and shape["default"] == "stool"


def test_validate_all_example_graphs(capsys):
    graphs = sorted(str(p) for p in (ROOT / "graphs").glob("*.yaml"))
    assert graphs
    assert main(["validate", *graphs]) == 0, capsys.readouterr().err


def test_validate_reports_problems(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text("nodes:\n  a: {type: mesh.primitve}\n  b: {type: mesh.info, in: {mesh: a}}\n")
    assert main(["validate", str(p)]) == 2
    err = capsys.readouterr().err
    assert f"{p}:2:" in err and "did you mean 'mesh.primitive'?" in err
    assert "1 problem" in err


def test_run_writes_outputs_and_run_json(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(ROOT / "graphs/mesh_info.yaml"), "--executor", "serial",
                 "--set", "surface.shape=sphere", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    run = json.loads((out / "run.json").read_text())
    assert run["ok"] and run["nodes"]["info"]["status"] == "computed"
    assert (out / "info.json").is_file() and (out / "surface.ply").is_file()
    assert "surface.ply" in run["files"]["surface"]


def test_run_input_from_file_and_explain(tmp_path, capsys):
    mesh = tmp_path / "in.ply"
    assert main(["run", str(ROOT / "graphs/mesh_info.yaml"), "--executor", "serial",
                 "--out", str(tmp_path / "a")]) == 0
    (tmp_path / "a" / "surface.ply").rename(mesh)
    cache = str(tmp_path / "cache")
    args = ["run", str(ROOT / "graphs/mesh_info.yaml"), "--input", f"surface={mesh}",
            "--cache", cache, "--executor", "serial"]
    assert main(args) == 0
    capsys.readouterr()
    assert main([*args, "--explain"]) == 0
    assert "0 of 1 nodes would recompute" in capsys.readouterr().out


def test_run_errors_are_one_line(tmp_path, capsys):
    g = str(ROOT / "graphs/mesh_info.yaml")
    assert main(["run", g, "--input", "nope=x.ply"]) == 2
    assert "has no input 'nope'" in capsys.readouterr().err
    assert main(["run", g, "--input", "surface=/nonexistent.ply"]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["run", g, "--set", "info.require_watertight"]) == 2
    assert "must look like NAME=VALUE" in capsys.readouterr().err


def test_failing_node_exit_code(tmp_path, capsys):
    p = tmp_path / "g.yaml"
    p.write_text("nodes:\n  m: {type: mesh.load, params: {path: /nonexistent/x.obj}}\n"
                 "outputs: {m: m}\n")
    assert main(["run", str(p), "--executor", "serial", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "node 'm' failed" in err
    run = json.loads((tmp_path / "o" / "run.json").read_text())
    assert run["nodes"]["m"]["status"] == "failed"


def test_graph_drawing(capsys):
    assert main(["graph", str(ROOT / "graphs/mesh_info.yaml"), "--format", "mermaid"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("flowchart LR") and "in_surface" in out
    assert main(["graph", str(ROOT / "graphs/mesh_info.yaml"), "--format", "dot"]) == 0
    assert capsys.readouterr().out.startswith('digraph "mesh-info"')


@pytest.mark.skipif(not Path(FABFLOW).exists(), reason="console script not installed")
def test_ctrl_c_stops_cleanly_and_keeps_finished_results(tmp_path):
    p = tmp_path / "slow.yaml"
    p.write_text(textwrap.dedent("""
        nodes:
          info: {type: mesh.info, in: {mesh: prim}}
          prim: {type: mesh.primitive, params: {shape: sphere}}
          a: {type: t.const}
          stuck: {type: t.stuck, in: {a: a}, params: {seconds: 300}}
        outputs: {info: info, stuck: stuck}
    """))
    # t.stuck sleeps without checking ctx: only killing its worker stops it
    # SIGINT back to its default in the child: a suite started with SIGINT ignored (in the
    # background of a shell, some CI runners) would pass the ignore on, and Python then
    # installs no KeyboardInterrupt handler (subprocess's restore_signals does not cover SIGINT)
    proc = subprocess.Popen([FABFLOW, "run", str(p), "--out", str(tmp_path / "o"),
                             "--executor", "process", "--workers", "2",
                             "--plugin", "tests.engine.testnodes"],
                            stdin=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                            env={**os.environ, "PYTHONUNBUFFERED": "1",
                                 "PYTHONPATH": str(ROOT)})
    out = tmp_path / "o"
    time.sleep(8)  # the workers start and finish the quick nodes; stuck keeps sleeping
    proc.send_signal(signal.SIGINT)
    t0 = time.time()
    try:
        code = proc.wait(timeout=30)
    finally:
        proc.kill()
    err = proc.stderr.read()
    assert code == 130, err
    assert time.time() - t0 < 10
    run = json.loads((out / "run.json").read_text())
    assert run["cancelled"] and run["nodes"]["info"]["status"] == "computed"
    assert (out / "info.json").is_file()


def test_run_selected_output(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", str(ROOT / "graphs/mesh_info.yaml"), "--executor", "serial",
                 "--output", "surface", "--out", str(out)]) == 0
    run = json.loads((out / "run.json").read_text())
    assert list(run["nodes"]) == ["$surface"] and not (out / "info.json").exists()
    assert main(["run", str(ROOT / "graphs/mesh_info.yaml"), "--output", "nope"]) == 2
    assert "no graph output 'nope'" in capsys.readouterr().err


def _report(passed_b: bool) -> Report:
    checks = {"a": {"passed": True, "count": 0, "worst": 0.5},
              "b": {"passed": passed_b, "count": 2, "worst": 1.5},
              "c": {"passed": False, "count": 1}}
    table = [["rule", "passed", "count"], ["a", "yes", "0"],
             ["b", "yes" if passed_b else "NO", "2"]]
    return Report(title="frame.check", figures={"bars": 3}, checks=checks, table=table)


def test_report_table_once_and_details_with_verbose(capsys):
    rep = _report(passed_b=False)
    _print_report("check", rep)
    out = capsys.readouterr().out
    assert out.count("frame.check") == 1 and "[FAIL]" in out
    assert out.count(" a ") == 1 and out.count(" b ") == 1  # one table row each, no list line
    assert "count=2" not in out and "worst=" not in out
    assert "FAIL c" in out  # a failed check without a table row is still named
    _print_report("check", rep, verbose=True)
    out = capsys.readouterr().out
    assert "ok   a" in out and "FAIL b" in out and "count=2" in out and "worst=1.5" in out
    assert out.count("rule  passed  count") == 1
    # no table: figures and every check, as before
    _print_report("r", Report(title="t", figures={"bars": 3}, checks=_report(True).checks))
    out = capsys.readouterr().out
    assert "bars" in out and "ok   a" in out and "FAIL c" in out
    assert build_parser().parse_args(["run", "g.yaml", "--verbose"]).verbose
    assert not build_parser().parse_args(["run", "g.yaml"]).verbose


def test_report_tables_of_records_print_with_a_header(capsys):
    from fabflow.engine.types import Report

    records = [{"diameters_mm": [6, 6], "factor": 1.7}, {"diameters_mm": [8], "factor": 2.1}]
    rep = Report(title="sizing", figures={}, checks={"ok": {"passed": True}}, table=records)
    _print_report("sizing", rep)
    lines = capsys.readouterr().out.splitlines()
    assert lines[2].split() == ["diameters_mm", "factor"]
    assert lines[3].split()[-1] == "1.7" and lines[4].split()[-1] == "2.1"
