"""The bridge on the engine's process executor: real library nodes, and cancellation of a
node stuck in one long call (the executor terminates its worker)."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from fabflow.engine.types import Report
from fabflow.nodes.types import Mesh

from .conftest import ServerThread, arun, assert_schema_clean, config, connect


def test_process_executor_real_nodes_and_stuck_cancel():
    s = ServerThread(config(executor="process", workers=2))
    try:
        async def main():
            c = await connect(s)
            # the library's mesh nodes, default input from mesh.primitive, on worker processes
            res = await c.run_and_wait("real_mesh", timeout=60)
            assert res.ok, res
            rep = res.outputs["report"]
            assert isinstance(rep, Report) and rep.figures
            # the same graph with the client's own mesh
            m = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]),
                     np.array([[0, 1, 2], [1, 3, 2]]))
            res = await c.run_and_wait("real_mesh", inputs={"surface": m}, timeout=60)
            assert res.ok and res.outputs["report"].figures != rep.figures
            # a node stuck in a long call: cancel terminates its worker
            events = []
            h = await c.run("stuck", on_event=events.append)
            while not any(e["type"] == "node_started" for e in events):
                await asyncio.sleep(0.02)
            await asyncio.sleep(0.3)
            t0 = time.monotonic()
            await h.cancel()
            r = await h.result(20)
            assert r.cancelled and time.monotonic() - t0 < 5
            # the pool still works afterwards, for this client and others
            assert (await c.run_and_wait("trivial", inputs={"x": 1.0}, timeout=30)).outputs == \
                {"y": 2.0}
            other = await connect(s)
            assert (await other.run_and_wait("trivial", inputs={"x": 2.0}, timeout=30)).ok
            assert_schema_clean(c)
            await c.close()
            await other.close()
        arun(main(), timeout=120)
    finally:
        s.stop()


def test_repository_graphs_over_the_bridge():
    """The repository's own graphs/ folder with the installed node library."""
    from pathlib import Path

    from fabflow.engine.registry import default_registry

    root = Path(__file__).resolve().parents[2] / "graphs"
    s = ServerThread(config(graphs=[str(root)], allow_inline=False),
                     registry=default_registry())
    try:
        async def main():
            c = await connect(s)
            listing = await c.list_graphs()
            assert any(g["name"] == "mesh_info" for g in listing)
            for g in listing:  # every graph is listed, described or reported as invalid
                if "error" not in g:
                    d = await c.describe_graph(g["name"])
                    assert d["outputs"]
            m = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
                     np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]))
            res = await c.run_and_wait("mesh_info", inputs={"surface": m}, timeout=60)
            assert res.ok, res
            assert isinstance(res.outputs["info"], Report)
            np.testing.assert_array_equal(res.outputs["surface"].faces, m.faces)
            assert_schema_clean(c)
            await c.close()
        arun(main(), timeout=120)
    finally:
        s.stop()


@pytest.mark.slow
def test_frameform_stool_over_the_bridge(tmp_path):
    """The issue's "done when": graphs/frameform_stool.yaml with the client's own mesh, over
    the bridge on the process executor, with progress; a re-run in the session is cached."""
    from pathlib import Path

    from fabflow.engine.registry import default_registry
    from fabflow.nodes.mesh.nodes import primitive

    root = Path(__file__).resolve().parents[2] / "graphs"
    if not (root / "frameform_stool.yaml").is_file():
        pytest.skip("graphs/frameform_stool.yaml not present")
    s = ServerThread(config(graphs=[str(root)], allow_inline=False, executor="process"),
                     registry=default_registry())
    try:
        async def main():
            c = await connect(s)
            surface = primitive(shape="stool", resolution=40)
            events = []
            res = await c.run_and_wait("frameform_stool", inputs={"surface": surface},
                                       on_event=events.append, timeout=600)
            assert res.ok, res.error or res.nodes
            assert any(e["type"] == "node_progress" for e in events)
            assert res.outputs and not res.missing
            again = await c.run_and_wait("frameform_stool", inputs={"surface": surface},
                                         timeout=600)
            assert again.ok and again.computed == []
            assert_schema_clean(c)
            await c.close()
        arun(main(), timeout=900)
    finally:
        s.stop()
