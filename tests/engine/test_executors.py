"""The process pool under cancellation in every order: the dispatcher never dies, a dead
worker or dispatcher is replaced, and the pool keeps running graphs afterwards."""

from __future__ import annotations

import os
import random
import signal
import sys
import textwrap
import time
from concurrent.futures import Future

import pytest

from fabflow.engine.executors import Cancelled, ProcessExecutor, Task, TaskFailed
from fabflow.engine.graph import parse_graph
from fabflow.engine.run import Engine


def nap(seconds: float, value: float) -> float:
    time.sleep(seconds)
    return value


def whoami() -> int:
    return os.getpid()


def task(i: int, seconds: float = 0.0) -> Task:
    return Task(f"k{i}", f"n{i}", nap, (seconds, float(i)), {}, False)


GRAPH = """
    nodes:
      a: {type: t.const, params: {value: 2}}
      m: {type: t.mul, in: {a: a}, params: {k: 3}}
    outputs: {m: m}
"""


def _outcome(f: Future, timeout: float = 30) -> str:
    try:
        f.result(timeout)
        return "done"
    except (Cancelled, TaskFailed):
        return "failed"
    except BaseException as exc:  # noqa: BLE001 - concurrent.futures.CancelledError
        if type(exc).__name__ == "CancelledError":
            return "cancelled"
        raise


def test_cancel_the_queued_task_then_run_a_graph(reg):
    """The issue's reproduction: one worker, two tasks, the queued one cancelled."""
    with ProcessExecutor(1) as ex:
        running = ex.submit(task(0, 0.6))
        queued = ex.submit(task(1, 0.0))
        ex.cancel(queued)
        assert queued.cancelled()
        assert running.result(30).value == 0.0
        g = parse_graph(textwrap.dedent(GRAPH), registry=reg)
        r = Engine(registry=reg).run(g, executor=ex)
        assert r.ok and r.outputs == {"m": 6.0}
        assert ex._thread.is_alive() and ex.dispatcher_errors == 0
        assert not ex._jobs and not ex._queue


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_cancel_orders_never_kill_the_dispatcher(reg, seed):
    rnd = random.Random(seed)
    with ProcessExecutor(1) as ex:
        futs = [ex.submit(task(i, rnd.choice([0.0, 0.05, 0.3]))) for i in range(8)]
        order = list(range(8))
        rnd.shuffle(order)
        victims = order[:5]
        for i in victims:  # queued or running, whichever they are now
            time.sleep(rnd.choice([0.0, 0.02, 0.1]))
            ex.cancel(futs[i])
            ex.cancel(futs[i])  # twice: harmless
        outcomes = [_outcome(f) for f in futs]
        for i, o in enumerate(outcomes):
            assert o == ("done" if i not in victims else o), (i, o)
            if i in victims:
                assert o in ("cancelled", "failed", "done")
        assert all(futs[i].result(1).value == float(i) for i in range(8) if i not in victims)
        assert ex._thread.is_alive() and ex.dispatcher_errors == 0
        g = parse_graph(textwrap.dedent(GRAPH), registry=reg)
        assert Engine(registry=reg).run(g, executor=ex).outputs == {"m": 6.0}
        assert not ex._jobs and not ex._busy


def test_a_worker_killed_from_outside_is_replaced():
    with ProcessExecutor(1) as ex:
        pid = ex.submit(Task("w", "w", whoami, (), {}, False)).result(30).value
        os.kill(pid, signal.SIGKILL)  # idle worker dies: the next task gets a fresh one
        time.sleep(0.2)
        pid2 = ex.submit(Task("w2", "w", whoami, (), {}, False)).result(30).value
        assert pid2 != pid
        busy = ex.submit(task(9, 30.0))  # a busy worker killed: its task fails, no hang
        time.sleep(0.5)
        os.kill(ex._busy[busy._fabflow_tid].proc.pid, signal.SIGKILL)
        with pytest.raises(TaskFailed, match="worker process died"):
            busy.result(10)
        assert ex.submit(task(3)).result(30).value == 3.0


def test_a_dead_dispatcher_is_detected_and_replaced():
    with ProcessExecutor(1) as ex:
        assert ex.submit(task(1)).result(30).value == 1.0
        ex._closed = True  # stop the dispatcher thread the way shutdown would ...
        ex._wake()
        ex._thread.join(5)
        assert not ex._thread.is_alive()
        ex._closed = False  # ... but keep the pool open: submit notices and restarts it
        assert ex.submit(task(2)).result(30).value == 2.0
        assert ex.dispatcher_restarts == 1


def test_a_task_the_worker_cannot_load_fails_with_the_reason():
    """A node function whose module the worker cannot import: the task fails with the
    ImportError, the worker lives on (it used to die with exit code 1, every task alike)."""
    import types

    mod = types.ModuleType("fabflow_no_such_module")
    exec("def f():\n    return 1\n", mod.__dict__)
    sys.modules["fabflow_no_such_module"] = mod
    try:
        with ProcessExecutor(1) as ex:
            fut = ex.submit(Task("x", "x", mod.f, (), {}, False))
            with pytest.raises(TaskFailed, match="the worker process could not load the task: "
                                                 "ModuleNotFoundError"):
                fut.result(30)
            pid = ex.submit(Task("w", "w", whoami, (), {}, False)).result(30).value
            assert pid == ex.submit(Task("w2", "w", whoami, (), {}, False)).result(30).value
    finally:
        del sys.modules["fabflow_no_such_module"]
