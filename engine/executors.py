"""Executors: where a task's function runs.

- ``serial``: in the calling thread. Cancellation is cooperative (``ctx`` checks).
- ``process``: a pool of worker processes the engine owns. Cancelling a task terminates the
  worker running it (and starts a fresh one), so a node stuck inside a long solver call really
  stops. Progress and warnings travel back over the worker's pipe.
- ``dask``: a ``distributed`` client (an existing scheduler address, or a LocalCluster on
  127.0.0.1); the engine's cache keys are the Dask task keys.

Every executor returns ``concurrent.futures.Future`` objects whose result is a
:class:`TaskResult`.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import pickle
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from multiprocessing.connection import Connection, wait
from typing import Any

from .node import Cancelled, Context, NodeError
from .types import freeze, value_problem

__all__ = ["Task", "TaskResult", "TaskFailed", "Executor", "SerialExecutor",
           "ProcessExecutor", "DaskExecutor", "make_executor", "run_task"]


@dataclasses.dataclass
class Task:
    """One call of a node function (one item of a mapped node)."""

    key: str
    node_id: str
    func: Callable
    args: tuple
    kwargs: dict
    takes_ctx: bool
    allowed_roots: tuple[str, ...] | None = None


@dataclasses.dataclass
class TaskResult:
    value: Any
    seconds: float
    warnings: list[str]


class TaskFailed(Exception):
    """A node function raised; carries the message and the formatted traceback."""

    def __init__(self, message: str, tb: str = "", user_error: bool = False) -> None:
        super().__init__(message)
        self.message = message
        self.tb = tb
        self.user_error = user_error

    def __reduce__(self):
        return (TaskFailed, (self.message, self.tb, self.user_error))


def run_task(task: Task, progress: Callable | None = None, warn: Callable | None = None,
             cancelled: Callable | None = None) -> TaskResult:
    """Call the task's function with a Context; wrap failures in :class:`TaskFailed`."""
    ctx = Context(task.node_id, progress, warn, cancelled, task.allowed_roots)
    for v in (*task.args, *task.kwargs.values()):  # e.g. a mesh with NaN coordinates
        problem = value_problem(v)
        if problem:
            raise TaskFailed(problem, "", True)
    freeze(task.args)  # read-only inputs on every executor (copies in workers included)
    kwargs = dict(task.kwargs)
    if task.takes_ctx:
        kwargs["ctx"] = ctx
    t0 = time.perf_counter()
    try:
        value = task.func(*task.args, **kwargs)
    except Cancelled:
        raise
    except NodeError as exc:
        raise TaskFailed(str(exc), traceback.format_exc(), True) from None
    except Exception as exc:
        msg = f"{type(exc).__name__}: {exc}"
        if isinstance(exc, ValueError) and "read-only" in str(exc):
            msg += " (inputs are read-only: copy an array before changing it)"
        raise TaskFailed(msg, traceback.format_exc()) from None
    return TaskResult(value, time.perf_counter() - t0, ctx.warnings)


class Executor:
    name = "base"
    max_inflight = 4  # nodes the engine keeps in flight at once (mapped items not counted)

    def submit(self, task: Task, on_progress: Callable | None = None,
               on_warning: Callable | None = None, cancelled: Callable | None = None) -> Future:
        raise NotImplementedError

    def cancel(self, future: Future) -> None:
        """Stop a submitted task (best effort for serial and Dask)."""

    def shutdown(self) -> None:
        pass

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.shutdown()


class SerialExecutor(Executor):
    name = "serial"
    max_inflight = 1

    def submit(self, task, on_progress=None, on_warning=None, cancelled=None) -> Future:
        fut: Future = Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(run_task(task, on_progress, on_warning, cancelled))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future
            if isinstance(exc, KeyboardInterrupt):
                raise
            fut.set_exception(exc)
        return fut


# ---------------------------------------------------------------------------------------------
# process pool with killable workers
def _watch_owner(owner: int, interval: float = 1.0) -> None:
    """Exit this worker when the process that owns the pool is gone (killed by SIGTERM or
    SIGKILL, its atexit handlers never ran): a solver call in the main thread would otherwise
    keep computing, orphaned, for as long as it takes."""
    while True:
        time.sleep(interval)
        try:
            os.kill(owner, 0)
        except ProcessLookupError:
            os._exit(1)
        except PermissionError:  # pragma: no cover - the pid was reused by another user
            os._exit(1)


def _worker_main(conn: Connection, owner: int | None = None) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    if owner is not None:
        threading.Thread(target=_watch_owner, args=(owner,), name="fabflow-owner-watch",
                         daemon=True).start()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        tid, blob = msg
        try:  # e.g. the node's module is not importable in this process
            task = pickle.loads(blob)
        except Exception as exc:  # noqa: BLE001 - reported as the task's failure
            conn.send(("error", tid, TaskFailed(
                f"the worker process could not load the task: {type(exc).__name__}: {exc}")))
            continue

        def progress(f: float, m: str | None, tid=tid) -> None:
            conn.send(("progress", tid, f, m))

        def warn(m: str, tid=tid) -> None:
            conn.send(("warning", tid, m))

        try:
            res = run_task(task, progress, warn, None)
            conn.send(("done", tid, res))
        except BaseException as exc:  # noqa: BLE001
            if not isinstance(exc, (TaskFailed, Cancelled)):
                exc = TaskFailed(f"{type(exc).__name__}: {exc}", traceback.format_exc())
            try:
                conn.send(("error", tid, exc))
            except Exception as send_exc:  # unpicklable result or exception
                conn.send(("error", tid, TaskFailed(f"could not send the result back: "
                                                    f"{send_exc}")))


class _Worker:
    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.task_id: int | None = None

    def kill(self) -> None:
        try:
            self.proc.terminate()
            self.proc.join(2)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join(2)
        finally:
            self.conn.close()


class ProcessExecutor(Executor):
    """A local pool of ``workers`` processes (default: the number of cores)."""

    name = "process"

    def __init__(self, workers: int | None = None, start_method: str | None = None) -> None:
        self.workers = max(1, workers or os.cpu_count() or 1)
        self.max_inflight = 2 * self.workers
        method = start_method or ("forkserver" if "forkserver" in mp.get_all_start_methods()
                                  else "spawn")
        self._ctx = mp.get_context(method)
        if method == "forkserver":
            self._ctx.set_forkserver_preload(["fabflow.engine.executors", "numpy"])
        self._lock = threading.RLock()
        self._idle: list[_Worker] = []
        self._busy: dict[int, _Worker] = {}
        self._queue: deque = deque()
        self._jobs: dict[int, tuple[Future, Callable | None, Callable | None]] = {}
        self._next = 0
        self._n_started = 0
        self._closed = False
        self.dispatcher_errors = 0  # rounds of the dispatcher that failed (and were retried)
        self.dispatcher_restarts = 0
        self._wake_r, self._wake_w = self._ctx.Pipe(duplex=False)
        self._thread = threading.Thread(target=self._loop, name="fabflow-pool", daemon=True)
        self._thread.start()

    def _wake(self) -> None:
        try:
            self._wake_w.send(b"")
        except OSError:
            pass

    def submit(self, task, on_progress=None, on_warning=None, cancelled=None) -> Future:
        fut: Future = Future()
        with self._lock:
            if self._closed:
                raise RuntimeError("executor is shut down")
            if not self._thread.is_alive():  # the dispatcher died: start a fresh one
                self._thread = threading.Thread(target=self._loop, name="fabflow-pool",
                                                daemon=True)
                self._thread.start()
                self.dispatcher_restarts += 1
            tid = self._next
            self._next += 1
            fut._fabflow_tid = tid  # type: ignore[attr-defined]
            self._jobs[tid] = (fut, on_progress, on_warning)
            self._queue.append((tid, task))
        self._wake()
        return fut

    def _dispatch(self) -> None:
        with self._lock:
            for w in [w for w in self._idle if not w.proc.is_alive()]:
                self._idle.remove(w)  # an idle worker killed from outside: replaced below
                self._n_started -= 1
                w.kill()
            while self._queue:
                if not self._idle:
                    if self._n_started < self.workers:
                        try:
                            self._idle.append(_Worker(self._ctx))
                        except Exception as exc:  # noqa: BLE001 - e.g. no __main__ guard
                            if self._busy or self._idle:
                                return  # the running workers go on; retry later
                            self._fail_queued(exc)
                            return
                        self._n_started += 1
                    else:
                        return
                tid, task = self._queue.popleft()
                job = self._jobs.get(tid)
                if job is None:  # cancelled (and forgotten) while queued
                    continue
                fut = job[0]
                if fut.cancelled() or not fut.set_running_or_notify_cancel():
                    self._jobs.pop(tid, None)
                    continue
                w = self._idle.pop()
                try:
                    w.conn.send((tid, pickle.dumps(task, protocol=pickle.HIGHEST_PROTOCOL)))
                except Exception as exc:  # unpicklable task
                    self._idle.append(w)
                    self._jobs.pop(tid, None)
                    fut.set_exception(TaskFailed(f"could not send the task to a worker: {exc}"))
                    continue
                w.task_id = tid
                self._busy[tid] = w

    def _fail_queued(self, exc: BaseException) -> None:
        """No worker process could be started: fail every queued task with the reason."""
        why = f"{type(exc).__name__}: {exc}".strip()
        hint = (" (a script that starts process runs needs `if __name__ == \"__main__\":`"
                " around them)" if "bootstrapping phase" in why else "")
        while self._queue:
            tid, _ = self._queue.popleft()
            job = self._jobs.pop(tid, None)
            if job is None:
                continue
            fut = job[0]
            if fut.set_running_or_notify_cancel():
                fut.set_exception(TaskFailed("could not start a worker process: "
                                             + why.splitlines()[0] + hint))

    def _loop(self) -> None:
        """The dispatcher thread: it must outlive any error of one round (a bug here would
        leave every later run waiting forever), so a failing round is logged and retried."""
        while True:
            try:
                if not self._round():
                    return
            except Exception:  # noqa: BLE001 - keep dispatching; the next round starts clean
                import logging

                logging.getLogger("fabflow.engine").exception("process pool dispatcher error")
                self.dispatcher_errors += 1
                time.sleep(0.05)

    def _round(self) -> bool:
        """One round: hand queued tasks to idle workers, wait for messages. False: closed."""
        self._dispatch()
        with self._lock:
            if self._closed:
                return False
            conns = [w.conn for w in self._busy.values()]
        try:
            ready = wait([self._wake_r, *conns], timeout=1.0)
        except (OSError, ValueError):  # a worker's pipe closed by cancel() meanwhile
            return True
        for c in ready:
            if c is self._wake_r:
                try:
                    while self._wake_r.poll():
                        self._wake_r.recv_bytes()
                except (EOFError, OSError):
                    return False
                continue
            self._receive(c)
        self._reap()
        return True

    def _reap(self) -> None:
        """Busy workers whose process is gone without a word (killed from outside, crashed
        before it could answer): fail their task and free the slot for a fresh worker."""
        with self._lock:
            dead = [w for w in self._busy.values() if not w.proc.is_alive()]
        for w in dead:
            if not w.conn.poll():  # a last message is still to be read: _receive handles it
                self._worker_died(w)

    def _receive(self, conn: Connection) -> None:
        with self._lock:
            w = next((w for w in self._busy.values() if w.conn is conn), None)
        if w is None:
            return
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            self._worker_died(w)
            return
        kind, tid = msg[0], msg[1]
        job = self._jobs.get(tid)
        if job is None:
            return
        fut, on_progress, on_warning = job
        if kind == "progress":
            if on_progress:
                on_progress(msg[2], msg[3])
            return
        if kind == "warning":
            if on_warning:
                on_warning(msg[2])
            return
        with self._lock:
            self._busy.pop(tid, None)
            self._jobs.pop(tid, None)
            w.task_id = None
            self._idle.append(w)
        if kind == "done":
            fut.set_result(msg[2])
        else:
            fut.set_exception(msg[2])

    def _worker_died(self, w: _Worker) -> None:
        with self._lock:
            tid = w.task_id
            if self._busy.get(tid) is not w:  # already handled (cancelled or reaped)
                return
            del self._busy[tid]
            job = self._jobs.pop(tid, None)
            self._n_started -= 1
        w.kill()
        if job is not None and not job[0].done():
            code = w.proc.exitcode
            job[0].set_exception(TaskFailed(
                f"the worker process died (exit code {code}); the node may have run out of "
                "memory or crashed in native code"))

    def cancel(self, future: Future) -> None:
        tid = getattr(future, "_fabflow_tid", None)
        with self._lock:
            if future.cancel():  # still queued: forget it (the dispatcher skips its entry)
                self._jobs.pop(tid, None)
                self._queue = deque(q for q in self._queue if q[0] != tid)
                return
            w = self._busy.pop(tid, None)
            job = self._jobs.pop(tid, None)
            if w is not None:
                self._n_started -= 1
        if w is not None:
            w.kill()
        if job is not None and not job[0].done():
            job[0].set_exception(Cancelled(f"task {tid} cancelled"))
        self._wake()

    def shutdown(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            workers = self._idle + list(self._busy.values())
            jobs = list(self._jobs.values())
            self._idle, self._busy, self._jobs = [], {}, {}
        self._wake()
        for fut, _, _ in jobs:
            if not fut.done():
                fut.cancel() or fut.set_exception(Cancelled("executor shut down"))
        for w in workers:
            try:
                w.conn.send(None)
            except Exception:
                pass
        for w in workers:
            w.proc.join(1)
            if w.proc.is_alive():
                w.kill()
        self._thread.join(2)


# ---------------------------------------------------------------------------------------------
_DASK_TOPIC = "fabflow-progress"


def _run_task_dask(task: Task, key: str) -> TaskResult:
    """run_task inside a Dask worker: progress goes to the client as worker events on
    ``_DASK_TOPIC`` (``(key, fraction, message)``); warnings come back with the result."""
    from distributed import get_worker

    worker = get_worker()

    def progress(f: float, m: str | None) -> None:
        worker.log_event(_DASK_TOPIC, (key, float(f), m))

    return run_task(task, progress, None, None)


class DaskExecutor(Executor):
    """Runs tasks on a Dask ``distributed`` cluster; task keys are the engine's cache keys.
    Progress reaches the engine as worker events (``Client.subscribe_topic``); events that
    arrive after their task finished are dropped."""

    name = "dask"
    max_inflight = 256

    def __init__(self, scheduler: str | None = None, workers: int | None = None) -> None:
        from distributed import Client, LocalCluster

        self._cluster = None
        if scheduler:
            self.client = Client(scheduler)
        else:
            self._cluster = LocalCluster(
                n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                host="127.0.0.1", dashboard_address=None, silence_logs=40)
            self.client = Client(self._cluster)
        self._progress: dict[str, list[Callable]] = {}
        self._plock = threading.Lock()
        self.client.subscribe_topic(_DASK_TOPIC, self._on_event)

    def _on_event(self, event: Any) -> None:
        try:
            key, f, m = event[1]
        except (TypeError, ValueError, IndexError):
            return
        with self._plock:
            cbs = list(self._progress.get(key, ()))
        for cb in cbs:
            cb(f, m)

    def submit(self, task, on_progress=None, on_warning=None, cancelled=None) -> Future:
        fut: Future = Future()
        fut.set_running_or_notify_cancel()
        key = f"{task.node_id}-{task.key}"
        if on_progress is not None:
            with self._plock:
                self._progress.setdefault(key, []).append(on_progress)
        dfut = self.client.submit(_run_task_dask, task, key, key=key, pure=False)
        fut._fabflow_dask = dfut  # type: ignore[attr-defined]

        def done(df: Any) -> None:
            if on_progress is not None:
                with self._plock:
                    cbs = self._progress.get(key, [])
                    if on_progress in cbs:
                        cbs.remove(on_progress)
                    if not cbs:
                        self._progress.pop(key, None)
            if fut.done():
                return
            try:
                res = df.result()
            except BaseException as exc:  # noqa: BLE001
                if not fut.done():
                    fut.set_exception(exc if isinstance(exc, (TaskFailed, Cancelled))
                                      else TaskFailed(f"{type(exc).__name__}: {exc}"))
                return
            if on_warning:
                for w in res.warnings:
                    on_warning(w)
            if not fut.done():
                fut.set_result(res)

        dfut.add_done_callback(done)
        return fut

    def cancel(self, future: Future) -> None:
        dfut = getattr(future, "_fabflow_dask", None)
        if dfut is not None:
            self.client.cancel(dfut, force=True)
        if not future.done():
            future.set_exception(Cancelled("cancelled"))

    def shutdown(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(kind: str = "process", workers: int | None = None,
                  scheduler: str | None = None) -> Executor:
    """``serial``, ``process`` or ``dask`` (``scheduler`` address, or a LocalCluster)."""
    if kind == "serial":
        return SerialExecutor()
    if kind == "process":
        return ProcessExecutor(workers)
    if kind == "dask":
        return DaskExecutor(scheduler, workers)
    raise ValueError(f"unknown executor {kind!r}: choose serial, process or dask")
