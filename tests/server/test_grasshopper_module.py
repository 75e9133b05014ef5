"""The Rhino-free Grasshopper module (clients/grasshopper/fabflow_bridge.py) against the real
server, and what can be checked of the Rhino script (fabflow_gh.py) without Rhino: that it and
the Rhino-free modules need nothing newer than Rhino 8's CPython 3.9 (vermin). The component's
decisions (fabflow_component.py) are tested in test_grasshopper_component.py."""

from __future__ import annotations

import ast
import importlib.util
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fabflow.server import protocol as P

GH = Path(__file__).resolve().parents[2] / "clients" / "grasshopper"
SCRIPTS = ["fabflow_bridge.py", "fabflow_component.py", "fabflow_gh.py"]


@pytest.fixture(scope="module")
def fb():
    spec = importlib.util.spec_from_file_location("fabflow_bridge", GH / "fabflow_bridge.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _imports(name):
    tree = ast.parse((GH / name).read_text())
    return {a.name.split(".")[0] for n in ast.walk(tree)
            if isinstance(n, (ast.Import, ast.ImportFrom))
            for a in (n.names if isinstance(n, ast.Import) else [ast.alias(n.module or "")])}


def test_modules_are_rhino_and_numpy_free():
    stdlib = {"array", "collections", "hashlib", "itertools", "json", "math", "socket",
              "struct", "sys", "threading", "time", "uuid"}
    assert _imports("fabflow_bridge.py") <= stdlib | {"websockets"}
    assert _imports("fabflow_component.py") <= stdlib | {"fabflow_bridge"}
    # the Rhino script is where Rhino is, and only there
    assert {"Rhino", "Grasshopper", "System", "clr"} <= _imports("fabflow_gh.py")


def _vermin():
    exe = Path(sys.executable).with_name("vermin")
    exe = str(exe) if exe.exists() else shutil.which("vermin")
    if exe is None:
        pytest.fail("vermin is a test dependency (pip install -e '.[test]')")
    return exe


def _vermin_39(path):
    """vermin's verdict: exit code 0 and no violations if ``path`` runs on Python <= 3.9.
    Annotations are evaluated when a function is defined (no ``from __future__ import
    annotations`` in these scripts), so ``X | Y`` in one fails on 3.9: vermin checks that
    only with --eval-annotations and its union-types feature."""
    return subprocess.run([_vermin(), "--target=3.9-", "--violations", "--eval-annotations",
                           "--feature", "union-types", "--no-tips", "-q",
                           "--no-parse-comments", str(path)],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("name", SCRIPTS)
def test_scripts_run_on_rhinos_python_39(name):
    r = _vermin_39(GH / name)
    assert r.returncode == 0 and r.stdout.strip() == "", r.stdout + r.stderr


def test_vermin_catches_what_39_lacks(tmp_path):
    # the check above can fail: vermin flags syntax and library use newer than 3.9
    for src in ["def f(x):\n    match x:\n        case 1:\n            return 2\n",
                "def f(a: int | None):\n    return a\n",
                "print(list(zip([1], [2], strict=True)))\n",
                "print((5).bit_count())\n"]:
        p = tmp_path / "new.py"
        p.write_text(src)
        r = _vermin_39(p)
        assert r.returncode != 0 and "3.10" in r.stdout, (src, r.stdout)


def test_framing_agrees_with_the_server(fb):
    verts = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.5)]
    msg, bufs = fb.run_message("mesh_identity", {"mesh": fb.pack_mesh(verts, [(0, 1, 2)]),
                                                 "w": fb.pack_floats([1, 2, 3, 4], (2, 2)),
                                                 "k": 2.5}, run_id="r1")
    payload = fb.encode_message(msg, bufs)
    parsed = P.parse_message(payload)
    assert parsed.type == "run" and len(parsed.arrays) == 3
    values = P.unpack_values(parsed.data["inputs"], parsed.arrays, path="/inputs")
    np.testing.assert_array_equal(values["mesh"].vertices, np.array(verts))
    assert values["mesh"].faces.dtype == np.int64
    np.testing.assert_array_equal(values["w"], [[1, 2], [3, 4]])
    assert values["k"] == 2.5
    # server -> module
    from fabflow.nodes.types import Mesh, Polylines

    out, arrays = P.pack_values({"m": Mesh(np.array(verts), np.array([[0, 1, 2]])),
                                 "p": Polylines([np.zeros((2, 3)), np.ones((3, 3))],
                                                [False, True]),
                                 "c": np.array([1 + 2j]), "n": 7})
    m, arr = fb.decode_message(P.encode_message({"type": "result", "outputs": out}, arrays))
    got = {k: fb.unpack_value(v, arr) for k, v in m["outputs"].items()}
    v, f = fb.mesh_lists(got["m"])
    assert v == verts and f == [(0, 1, 2)]
    pl = fb.polylines_lists(got["p"])
    assert [len(p) for p, _ in pl] == [2, 3] and [c for _, c in pl] == [False, True]
    assert got["c"].data == [1 + 2j] and fb.numbers(got["n"]) == [7.0]


def test_against_the_real_server(server, fb):
    verts = [(float(i), float(i % 3), 0.0) for i in range(30)]
    faces = [(i, i + 1, i + 2) for i in range(28)]
    with fb.BridgeClient(server.url) as c:
        assert c.hello["version"].split(".")[0] == "1"  # any minor version of major 1
        assert c.ping() < 1.0
        assert any(g["name"] == "pipeline" for g in c.list_graphs())
        assert c.describe_graph("pipeline")["inputs"][0]["name"] == "mesh"
        events = []
        res = c.run("pipeline", inputs={"mesh": fb.pack_mesh(verts, faces)},
                    overrides={"scaled.k": 0.5}, on_event=events.append)
        assert res["ok"], res
        v, f = fb.mesh_lists(res["outputs"]["scaled"])
        np.testing.assert_allclose(v, 0.5 * np.array(verts))
        assert f == faces
        assert fb.numbers(res["outputs"]["total"]) == [29.0]
        assert {"accepted", "node_started", "node_finished", "result", "run_finished"} <= \
            {e["type"] for e in events}
        for e in events:
            if e["type"] != "result":
                assert P.check_server_message(e) == [], e
        # incremental: a downstream param only
        res = c.run("pipeline", inputs={"mesh": fb.pack_mesh(verts, faces)},
                    overrides={"scaled.k": 0.5, "plus.b": 3})
        assert res["counts"] == {"cached": 2, "computed": 1}
        # errors
        with pytest.raises(fb.BridgeError) as ei:
            c.run("no_such_graph")
        assert ei.value.code == "unknown_graph"
        res = c.run("failing")
        assert not res["ok"] and res["missing"] == ["after"]
        # cancel from another thread while run() waits
        rid = "gh-cancel"
        threading.Timer(0.3, c.cancel, args=(rid,)).start()
        t0 = time.time()
        res = c.run("sleep", run_id=rid, overrides={"nap.seconds": 20})
        assert res["cancelled"] and time.time() - t0 < 5
