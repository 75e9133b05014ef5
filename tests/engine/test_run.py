"""Execution: incremental re-runs, early cutoff, mapping, executors, failures, cancellation."""

import dataclasses
import textwrap
import threading
import time

import numpy as np
import pytest

from fabflow.engine.graph import GraphError, parse_graph
from fabflow.engine.registry import Registry
from fabflow.engine.run import CancelToken, Engine


def G(text, reg, **kw):
    return parse_graph(textwrap.dedent(text), registry=reg, **kw)


CHAIN = """
    name: chain
    inputs:
      x: {type: float, default: 1.0}
    nodes:
      a: {type: t.add, in: {a: $x}, params: {offset: 0.25}}
      r: {type: t.round, in: {a: a}}
      m: {type: t.mul, in: {a: r}, params: {k: 3}}
      side: {type: t.const, params: {value: 7}}
      s: {type: t.add, in: {a: m, b: side}}
    outputs: {s: s}
"""


def test_incremental_rerun_param_input_version(reg):
    g = G(CHAIN, reg)
    e = Engine(registry=reg)
    r1 = e.run(g)
    assert r1.ok and r1.outputs["s"] == 10.0 and len(r1.computed) == 5
    r2 = e.run(g)
    assert r2.computed == [] and len(r2.cached) == 5
    # one param: exactly the node and what lies below it
    r3 = e.run(g, overrides={"m.k": 4.0})
    assert sorted(r3.computed) == ["m", "s"] and r3.outputs["s"] == 11.0
    # one input: everything downstream of $x
    r4 = e.run(g, inputs={"x": 2.0})
    assert sorted(r4.computed) == ["a", "m", "r", "s"]
    # one node version: that node and its downstream
    reg2 = Registry()
    for spec in reg.specs.values():
        reg2.add(dataclasses.replace(spec, version=spec.version + (spec.name == "t.round")))
    e2 = Engine(registry=reg2, cache=e.cache)
    r5 = e2.run(G(CHAIN, reg2))
    assert sorted(r5.computed) == ["r"]  # m and s cut off: same rounded value


def test_early_cutoff(reg):
    g = G(CHAIN, reg)
    e = Engine(registry=reg)
    e.run(g)
    r = e.run(g, overrides={"a.offset": 0.3})  # 1.3 rounds to 1.0 like 1.25
    assert sorted(r.computed) == ["a", "r"]
    assert {"m", "s", "side"} <= set(r.cached)


def test_explain_lists_reasons_without_running(reg):
    g = G(CHAIN, reg)
    e = Engine(registry=reg)
    rows = {r["node"]: r for r in e.explain(g)}
    assert all(r["action"] == "recompute" and r["reasons"] == ["never computed"]
               for r in rows.values())
    e.run(g)
    rows = {r["node"]: r for r in e.explain(g, overrides={"m.k": 5.0})}
    assert rows["m"]["reasons"] == ["param k changed: 3.0 -> 5.0"]
    assert "comes from m, which recomputes" in rows["s"]["reasons"][0]
    assert rows["a"]["action"] == rows["side"]["action"] == "cached"
    rows = {r["node"]: r for r in e.explain(g, inputs={"x": 5.0})}
    assert rows["a"]["reasons"] == ["input a changed (new value)"]


def test_disk_cache_survives_engines(reg, tmp_path):
    g = G(CHAIN, reg)
    Engine(registry=reg, cache_dir=str(tmp_path)).run(g)
    r = Engine(registry=reg, cache_dir=str(tmp_path)).run(g)
    assert r.computed == [] and r.outputs["s"] == 10.0
    rows = Engine(registry=reg, cache_dir=str(tmp_path)).explain(g, overrides={"m.k": 1.0})
    assert [r["node"] for r in rows if r["action"] == "recompute"] == ["m", "s"]


def test_an_edited_input_file_is_read_again(reg, tmp_path):
    import os

    f = tmp_path / "n.txt"
    f.write_text("1.5")
    g = G(f"""
        nodes:
          r: {{type: t.readnum, params: {{path: "{f}"}}}}
          m: {{type: t.mul, in: {{a: r}}, params: {{k: 2}}}}
        outputs: {{m: m}}
    """, reg)
    e = Engine(registry=reg, cache_dir=str(tmp_path / "cache"))
    assert e.run(g).outputs["m"] == 3.0
    assert e.run(g).computed == []  # unchanged file: all cached
    f.write_text("2.25")
    st = f.stat()
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a distinct stamp
    r = e.run(g)
    assert r.outputs["m"] == 4.5 and "r" in r.computed
    # ... also for a fresh engine on the same disk cache
    assert Engine(registry=reg, cache_dir=str(tmp_path / "cache")).run(g).outputs["m"] == 4.5
    with pytest.raises(TypeError, match="reads"):
        from fabflow.engine import node

        node("t.badreads", reads=("nope",))(lambda *, path="": 0.0)


MAP = """
    nodes:
      r: {type: t.range, params: {n: 100}}
      m: {type: t.mul, in: {a: r}, params: {k: 3}}
      s: {type: t.sum, in: {xs: m}}
    outputs: {s: s, m: m}
"""


@pytest.mark.parametrize("executor", ["serial", "process", "dask"])
def test_list_mapping_100_items_on_every_executor(reg, executor):
    r = Engine(registry=reg).run(G(MAP, reg), executor=executor, workers=2)
    assert r.ok, {k: v.error for k, v in r.status.items()}
    assert r.outputs["m"] == [3.0 * i for i in range(100)]
    assert r.outputs["s"] == 3.0 * sum(range(100))
    assert r.status["m"].items == 100


def test_mapping_items_cached_individually_and_longest_list(reg):
    e = Engine(registry=reg)
    g = G(MAP, reg)
    e.run(g)
    r = e.run(g, overrides={"r.n": 101})
    assert r.status["m"].items == 101 and r.status["m"].items_cached == 100
    g2 = G("""
        nodes:
          a: {type: t.range, params: {n: 4}}
          b: {type: t.range, params: {n: 2}}
          s: {type: t.add, in: {a: a, b: b}}
        outputs: {s: s}
    """, reg)
    assert e.run(g2).outputs["s"] == [0.0, 2.0, 3.0, 4.0]  # b repeats its last item


def test_failure_isolation(reg):
    g = G("""
        nodes:
          a: {type: t.const, params: {value: 2}}
          bad: {type: t.fail, in: {a: a}, params: {message: "the load is zero: add fem.loads"}}
          below: {type: t.mul, in: {a: bad}}
          crash: {type: t.crash, in: {a: a}}
          good: {type: t.mul, in: {a: a}}
        outputs: {below: below, good: good}
    """, reg)
    for ex in ("serial", "process"):
        r = Engine(registry=reg).run(g, executor=ex)
        assert not r.ok
        assert r.status["bad"].state == "failed"
        assert r.status["bad"].error == "the load is zero: add fem.loads"
        assert r.status["crash"].error.startswith("ZeroDivisionError")
        assert r.status["below"].state == "skipped"
        assert r.status["good"].state == "computed" and r.outputs == {"good": 4.0}


def test_inputs_are_read_only(reg):
    g = G("""
        nodes:
          a: {type: t.array, params: {n: 3}}
          m: {type: t.mutate, in: {x: a}}
          n: {type: t.norm, in: {x: a}}
        outputs: {n: n, m: m}
    """, reg)
    for ex in ("serial", "process"):
        r = Engine(registry=reg).run(g, executor=ex)
        assert r.status["m"].state == "failed" and "read-only" in r.status["m"].error
        assert r.outputs["n"] == 0.0


def test_events_and_warnings(reg):
    g = G("""
        nodes:
          a: {type: t.const}
          s: {type: t.sleep, in: {a: a}, params: {seconds: 0.05, steps: 5}}
          w: {type: t.warn, in: {a: s}}
        outputs: {w: w}
    """, reg)
    for ex in ("serial", "process", "dask"):
        evs = []
        r = Engine(registry=reg).run(g, executor=ex, on_event=evs.append, workers=1)
        kinds = [e.kind for e in evs]
        assert kinds[0] == "run_started" and kinds[-1] == "run_finished"
        assert [e.seq for e in evs] == list(range(1, len(evs) + 1))
        prog = [e.data["fraction"] for e in evs if e.kind == "node_progress"]
        assert prog == sorted(prog)
        if ex == "dask":
            # worker events travel through the scheduler: they may trail the result, and the
            # ones that arrive after the node finished are dropped
            assert 1 <= len(prog) <= 5, prog
        else:
            assert prog[-1] == 1.0 and len(prog) == 5
        assert any(e.kind == "warning" and e.data["message"] == "this is a warning"
                   for e in evs)
        fin = [e for e in evs if e.kind == "node_finished"]
        assert {e.node for e in fin} == {"a", "s", "w"}
        assert all("cached" in e.data and "seconds" in e.data for e in fin)
        assert r.status["w"].warnings == ["this is a warning"]


CANCEL = """
    nodes:
      a: {type: t.const}
      stuck: {type: t.stuck, in: {a: a}, params: {seconds: 120}}
      after: {type: t.add, in: {a: stuck}}
      quick: {type: t.add, in: {a: a}}
    outputs: {after: after, quick: quick}
"""


def test_cancel_kills_stuck_node_in_process_executor(reg):
    tok = CancelToken()
    threading.Timer(1.0, tok.cancel).start()
    t0 = time.time()
    r = Engine(registry=reg).run(G(CANCEL, reg), executor="process", cancel=tok)
    assert time.time() - t0 < 10
    assert r.cancelled and not r.ok
    assert r.status["stuck"].state == "cancelled" and r.status["after"].state == "cancelled"
    assert r.outputs == {"quick": 1.0}  # what finished is kept


def test_cancel_cooperative_in_serial(reg):
    tok = CancelToken()
    g = G("""
        nodes:
          a: {type: t.const}
          s: {type: t.sleep, in: {a: a}, params: {seconds: 30, steps: 300}}
        outputs: {s: s}
    """, reg)
    threading.Timer(0.3, tok.cancel).start()
    t0 = time.time()
    r = Engine(registry=reg).run(g, executor="serial", cancel=tok)
    assert r.cancelled and time.time() - t0 < 5


def test_shared_process_executor_survives_cancel(reg):
    from fabflow.engine.executors import ProcessExecutor

    with ProcessExecutor(2) as ex:
        tok = CancelToken()
        threading.Timer(0.5, tok.cancel).start()
        assert Engine(registry=reg).run(G(CANCEL, reg), executor=ex, cancel=tok).cancelled
        r = Engine(registry=reg).run(G(MAP, reg), executor=ex)
        assert r.ok and r.outputs["s"] == 14850.0


def test_subgraph_as_node(reg, tmp_path):
    (tmp_path / "scale.yaml").write_text(textwrap.dedent("""
        inputs:
          x: {type: float}
          k: {type: float, default: 10.0}
        nodes:
          m: {type: t.mul, in: {a: $x}, params: {k: $k}}
          r: {type: t.round, in: {a: m}}
        outputs:
          y: r
    """))
    g = G("""
        nodes:
          a: {type: t.const, params: {value: 2.5}}
          s: {type: scale.yaml, in: {x: a}, params: {k: 3}}
          t: {type: t.add, in: {a: s.y}, params: {offset: 1}}
        outputs: {t: t, y: s.y}
    """, reg, base_dir=tmp_path)
    e = Engine(registry=reg)
    r = e.run(g)
    assert r.ok and r.outputs == {"t": 9.0, "y": 8.0}
    assert set(r.status) == {"a", "s/m", "s/r", "t"}
    r2 = e.run(g, overrides={"s/m.k": 4.0})
    assert sorted(r2.computed) == ["s/m", "s/r", "t"] and r2.outputs["y"] == 10.0


def test_mapped_subgraph(reg, tmp_path):
    (tmp_path / "dbl.yaml").write_text("inputs: {x: {type: float}}\n"
                                       "nodes: {m: {type: t.mul, in: {a: $x}}}\n"
                                       "outputs: {y: m}\n")
    g = G("""
        nodes:
          r: {type: t.range, params: {n: 4}}
          d: {type: dbl.yaml, in: {x: r}}
          s: {type: t.sum, in: {xs: d.y}}
        outputs: {s: s}
    """, reg, base_dir=tmp_path)
    assert Engine(registry=reg).run(g).outputs["s"] == 12.0


def test_bad_overrides_and_missing_inputs(reg):
    g = G(CHAIN, reg)
    with pytest.raises(GraphError, match="no node param 'm.kk'; did you mean 'm.k'"):
        Engine(registry=reg).run(g, overrides={"m.kk": 1})
    with pytest.raises(GraphError, match="must be <= 100"):
        Engine(registry=reg).run(g, overrides={"m.k": 1000})
    g2 = G("inputs: {x: {type: float}}\nnodes: {a: {type: t.mul, in: {a: $x}}}\n"
           "outputs: {a: a}\n", reg)
    with pytest.raises(GraphError, match="has no default and was not given"):
        Engine(registry=reg).run(g2)


def test_memory_cache_budget_and_lru(reg):
    from fabflow.engine.cache import MemoryCache

    c = MemoryCache(max_bytes=3000)
    for k in "abc":
        assert c.put(k, np.zeros(100))  # ~900 bytes each
    c.get("a")  # a is now most recently used
    c.put("d", np.zeros(100))
    assert c.keys() == ["c", "a", "d"] and c.evictions == 1
    assert c.bytes <= 3000
    assert not c.put("huge", np.zeros(10000))
    e = Engine(registry=reg, cache_bytes=3 * 2**20)
    g = G("""
        nodes:
          b1: {type: t.blob, params: {mb: 1, seed: 1}}
          b2: {type: t.blob, params: {mb: 1, seed: 2}}
          b3: {type: t.blob, params: {mb: 1, seed: 3}}
          b4: {type: t.blob, params: {mb: 1, seed: 4}}
          n1: {type: t.norm, in: {x: b1}}
          n2: {type: t.norm, in: {x: b2}}
          n3: {type: t.norm, in: {x: b3}}
          n4: {type: t.norm, in: {x: b4}}
        outputs: {n1: n1, n2: n2, n3: n3, n4: n4}
    """, reg)
    e.run(g)
    assert e.cache.memory.bytes <= 3 * 2**20 and e.cache.memory.evictions >= 1


def test_dask_existing_scheduler_address(reg):
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        r = Engine(registry=reg).run(G(MAP, reg), executor="dask",
                                     scheduler=cluster.scheduler_address)
        assert r.ok and r.outputs["s"] == 14850.0


def test_concurrent_runs_on_one_engine(reg):
    e = Engine(registry=reg)
    g = G(MAP, reg)
    results = []

    def go(k):
        results.append(e.run(g, overrides={"m.k": float(k)}).outputs["s"])

    threads = [threading.Thread(target=go, args=(k,)) for k in range(1, 6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(results) == [k * 4950.0 for k in range(1, 6)]


def test_requested_outputs_run_only_what_they_need(reg):
    g = G(CHAIN, reg)
    r = Engine(registry=reg).run(g, outputs=[])
    assert r.ok and r.status == {} and r.outputs == {}
    g2 = G("""
        nodes:
          a: {type: t.const, params: {value: 2}}
          b: {type: t.mul, in: {a: a}}
          c: {type: t.stuck, in: {a: a}}
        outputs: {b: b, c: c}
    """, reg)
    r = Engine(registry=reg).run(g2, outputs=["b"])
    assert r.outputs == {"b": 4.0} and set(r.status) == {"a", "b"}
    with pytest.raises(GraphError, match="no graph output 'zz'"):
        Engine(registry=reg).run(g2, outputs=["zz"])


def test_worker_that_cannot_start_fails_the_run_with_the_reason(reg, monkeypatch):
    from fabflow.engine import executors

    def no_start(ctx):
        raise RuntimeError("An attempt has been made to start a new process before the\n"
                           "current process has finished its bootstrapping phase.")

    monkeypatch.setattr(executors, "_Worker", no_start)
    with executors.ProcessExecutor(2) as ex:
        t0 = time.time()
        r = Engine(registry=reg).run(G(MAP, reg), executor=ex)
    assert not r.ok and time.time() - t0 < 30  # fails, does not hang
    errors = [s.error for s in r.status.values() if s.error]
    assert errors and "could not start a worker process" in str(errors[0])
    assert "__main__" in str(errors[0])


def test_workers_exit_when_the_owner_is_killed(tmp_path):
    """SIGKILL of the process that owns a pool (no atexit, no cleanup) leaves no worker
    computing on: each worker watches its owner."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    script = tmp_path / "owner.py"
    script.write_text(textwrap.dedent("""
        import sys, time
        from fabflow.engine.executors import ProcessExecutor
        from fabflow.engine.graph import parse_graph
        from fabflow.engine.registry import Registry
        from fabflow.engine.run import Engine
        import threading

        if __name__ == "__main__":
            reg = Registry()
            reg.add_module("tests.engine.testnodes")
            g = parse_graph("nodes:\\n  a: {type: t.const}\\n  s: {type: t.stuck, in: {a: a}, "
                            "params: {seconds: 120}}\\noutputs: {s: s}\\n", registry=reg)
            ex = ProcessExecutor(1)
            threading.Thread(target=Engine(registry=reg).run, args=(g,),
                             kwargs={"executor": ex}, daemon=True).start()
            while ex._next < 2 or not ex._busy:  # the stuck node (the 2nd task) is running
                time.sleep(0.05)
            time.sleep(0.3)
            print(next(iter(ex._busy.values())).proc.pid, flush=True)
            time.sleep(120)
    """))
    root = Path(__file__).resolve().parents[2]
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                         cwd=root, env={**os.environ, "PYTHONPATH": str(root)})
    try:
        worker = int(p.stdout.readline())
        os.kill(worker, 0)  # the worker is running the stuck node
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        t0 = time.time()
        while time.time() - t0 < 10:
            try:
                os.kill(worker, 0)
                with open(f"/proc/{worker}/stat") as f:  # a zombie has exited already
                    if f.read().split(") ")[1].startswith("Z"):
                        break
            except (ProcessLookupError, FileNotFoundError):
                break
            time.sleep(0.2)
        else:
            os.kill(worker, signal.SIGKILL)
            raise AssertionError("the worker outlived its owner by 10 s")
    finally:
        if p.poll() is None:
            p.kill()


def test_relative_input_files_are_found_beside_their_graph_file(reg, tmp_path, monkeypatch):
    from fabflow.engine.graph import load_graph

    (tmp_path / "sub").mkdir()
    (tmp_path / "n.txt").write_text("7")
    (tmp_path / "sub" / "m.txt").write_text("5")
    (tmp_path / "sub" / "inner.yaml").write_text(textwrap.dedent("""
        nodes:
          r: {type: t.readnum, params: {path: m.txt}}
        outputs: {r: r}
    """))
    (tmp_path / "main.yaml").write_text(textwrap.dedent("""
        nodes:
          a: {type: t.readnum, params: {path: n.txt}}
          b: {type: sub/inner.yaml}
          c: {type: t.add, in: {a: a, b: b}}
        outputs: {c: c}
    """))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    g = load_graph(tmp_path / "main.yaml", reg)
    assert Engine(registry=reg).run(g).outputs["c"] == 12.0  # each file beside its graph
    # a path given on the command line (--set) stays relative to the working directory
    (elsewhere / "n.txt").write_text("1")
    r = Engine(registry=reg).run(g, overrides={"a.path": "n.txt"})
    assert r.outputs["c"] == 6.0
