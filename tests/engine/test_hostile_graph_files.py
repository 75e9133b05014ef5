"""Malformed graph files on the command line: one line per problem, exit code 2, quickly.

Our own generators: a billion-laughs file, control characters, invalid UTF-8, deep nesting,
an oversized file, too many values, 5000-digit integers, 400-digit overrides.
"""

from __future__ import annotations

import time

import pytest

from fabflow.cli import main
from fabflow.engine.graph import MAX_ALIAS_EXPANSION, MAX_GRAPH_BYTES


def bomb(levels: int = 9, where: str = "description") -> str:
    lines = ["fabflow: 1", "x0: &x0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels):
        lines.append(f"x{i}: &x{i} [" + ", ".join([f"*x{i - 1}"] * 10) + "]")
    if where == "params":
        lines += ["nodes:", f"  a: {{type: t.const, params: {{value: *x{levels - 1}}}}}"]
    else:
        lines += [f"description: *x{levels - 1}", "nodes: {}"]
    return "\n".join(lines) + "\n"


CASES = {
    # x3 = 10 * x2 = 100 * x1 = 1000 * x0 stands for 11110 values: its line is refused
    "bomb_description": (bomb().encode(), "5:", f"the aliases of this graph expand to more "
                         f"than {MAX_ALIAS_EXPANSION} values (at *x2)"),
    "bomb_params": (bomb(where="params").encode(), "5:", "the aliases of this graph expand"),
    "nul": (b"fabflow: 1\nname: a\x00b\nnodes: {}\n", "2:8:",
            "the character '\\x00' (U+0000) is not allowed in a graph"),
    "bell": (b"fabflow: 1\ndescription: \"ring\x07\"\nnodes: {}\n", "2:19:", "(U+0007)"),
    "utf8": (b"fabflow: 1\nname: caf\xe9\nnodes: {}\n", "2:10:",
             "the graph file is not UTF-8: byte 0xe9 at offset 20 cannot be decoded"),
    "deep_flow": (b"fabflow: 1\nnodes: {}\ndescription: " + b"[" * 3000 + b"]" * 3000 + b"\n",
                  "3:", "nest"),
    "deep_block": (("fabflow: 1\nnodes: {}\ndescription:\n" + "".join(
        " " * (2 * i) + "- \n" for i in range(200))).encode(), "67:127:",  # the 65th level
        "mappings and lists nest deeper than 64 levels here"),
    "huge_int": (b"fabflow: 1\nname: " + b"9" * 5000 + b"\nnodes: {}\n", "2:7:",
                 "an integer of 5000 digits (at most 1000)"),
    "too_many_values": (b"fabflow: 1\nnodes: {}\ndescription: [" + b",".join([b"1"] * 210_000)
                        + b"]\n", "3:", "the graph holds more than 200000 values"),
    "too_big": (b"fabflow: 1\nnodes: {}\ndescription: |\n" + (b"  " + b"y" * 98 + b"\n")
                * (MAX_GRAPH_BYTES // 100 + 10), "1:1:", "more than the 4 MiB a graph may have"),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("command", ["validate", "run"])
def test_malformed_graph_files(tmp_path, capsys, case, command):
    data, where, message = CASES[case]
    p = tmp_path / f"{case}.yaml"
    p.write_bytes(data)
    args = [command, str(p), "--plugin", "tests.engine.testnodes"]
    if command == "run":
        args += ["--out", str(tmp_path / "o")]
    t0 = time.perf_counter()
    code = main(args)
    dt = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and message in err, err
    first = err.splitlines()[0]
    assert first.startswith(f"{p}:{where}") and message in first, first
    assert dt < 10, dt  # refused quickly (a billion-laughs file took > 60 s before)


def test_a_400_digit_override_is_a_one_line_error(tmp_path, capsys):
    p = tmp_path / "g.yaml"
    p.write_text("fabflow: 1\nnodes:\n  c: {type: t.const}\n  m: {type: t.mul, in: {a: c}}\n"
                 "outputs: {m: m}\n")
    code = main(["run", str(p), "--plugin", "tests.engine.testnodes", "--set",
                 "c.value=" + "9" * 400, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and "9" * 100 not in err, err
    assert "node 'c' param 'value' expects a number within the range of a double (about " \
           "1.8e308), got an integer of 400 digits" in err


def test_small_aliases_still_work(tmp_path, capsys):
    p = tmp_path / "g.yaml"
    p.write_text("fabflow: 1\nnodes:\n  a: &base {type: t.const, params: {value: 2}}\n"
                 "  b: *base\n  m: {type: t.add, in: {a: a, b: b}}\noutputs: {m: m}\n")
    assert main(["validate", str(p), "--plugin", "tests.engine.testnodes"]) == 0, \
        capsys.readouterr().err
