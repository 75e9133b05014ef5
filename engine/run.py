"""Running graphs: cache keys, early cutoff, list mapping, events, failures and cancellation.

Each flat node (subgraphs expanded) becomes one task, or one task per item when it maps over a
list. A task's *content key* hashes (node type, version, params, fingerprints of the values
flowing in); its *structural key* hashes the same with the inputs' structural keys instead of
fingerprints (a Merkle chain). The content key gives early cutoff: a node whose upstream
recomputed to identical data is a cache hit. The structural key recognises unchanged parts of
a graph without hashing their inputs, and lets :meth:`Engine.explain` say what would recompute
and why without running anything.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import itertools
import os
import queue
import threading
import time
import uuid
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

import networkx as nx

from .cache import Cache
from .executors import Executor, Task, TaskFailed, TaskResult, make_executor
from .graph import FlatNode, Graph, GraphError, Problem, Source, flatten, with_outputs
from .node import Cancelled
from .registry import Registry, default_registry
from .types import fingerprint, freeze, jsonable

__all__ = ["Engine", "Event", "EventKind", "CancelToken", "NodeState", "NodeStatus", "RunResult"]


class EventKind(enum.StrEnum):
    """What an :class:`Event` reports (the values are the bridge's event types)."""

    RUN_STARTED = "run_started"
    NODE_STARTED = "node_started"
    NODE_PROGRESS = "node_progress"
    NODE_FINISHED = "node_finished"
    NODE_FAILED = "node_failed"
    NODE_SKIPPED = "node_skipped"
    WARNING = "warning"
    RUN_CANCELLED = "run_cancelled"
    RUN_FINISHED = "run_finished"


class NodeState(enum.StrEnum):
    """Where a node of a run stands (``NodeStatus.state``, ``status`` in run.json)."""

    PENDING = "pending"
    RUNNING = "running"
    CACHED = "cached"
    COMPUTED = "computed"
    FAILED = "failed"
    SKIPPED = "skipped"
    CANCELLED = "cancelled"


_DONE = (NodeState.CACHED, NodeState.COMPUTED)


@dataclasses.dataclass
class Event:
    """Something that happened during a run (docs/architecture.md, "From YAML to the wire")."""

    kind: EventKind
    run_id: str
    node: str | None = None
    data: dict = dataclasses.field(default_factory=dict)
    time: float = dataclasses.field(default_factory=time.time)
    seq: int = 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class CancelToken:
    """Set it (from any thread) to cancel a run."""

    def __init__(self) -> None:
        self._event = threading.Event()

    def cancel(self) -> None:
        self._event.set()

    @property
    def cancelled(self) -> bool:
        return self._event.is_set()

    def __call__(self) -> bool:
        return self._event.is_set()


@dataclasses.dataclass
class NodeStatus:
    state: NodeState = NodeState.PENDING
    cached: bool = False
    seconds: float = 0.0
    error: str | None = None
    traceback: str | None = None
    warnings: list[str] = dataclasses.field(default_factory=list)
    items: int | None = None
    items_cached: int = 0
    unchanged: bool = False  # recomputed to the same outputs as its previous run (early cutoff)

    def to_dict(self) -> dict:
        d = {"status": self.state, "cached": self.cached, "seconds": round(self.seconds, 6),
             "error": self.error}
        if self.unchanged:
            d["unchanged"] = True
        if self.warnings:
            d["warnings"] = self.warnings
        if self.items is not None:
            d["items"] = self.items
            d["items_cached"] = self.items_cached
        if self.traceback:
            d["traceback"] = self.traceback
        return d


@dataclasses.dataclass
class RunResult:
    run_id: str
    outputs: dict[str, Any]
    status: dict[str, NodeStatus]
    ok: bool
    cancelled: bool
    seconds: float

    def count(self, state: NodeState | str) -> int:
        return sum(1 for s in self.status.values() if s.state == state)

    @property
    def computed(self) -> list[str]:
        return [k for k, s in self.status.items() if s.state == NodeState.COMPUTED]

    @property
    def cached(self) -> list[str]:
        return [k for k, s in self.status.items() if s.state == NodeState.CACHED]

    def to_json(self) -> dict:
        return {"run_id": self.run_id, "ok": self.ok, "cancelled": self.cancelled,
                "seconds": round(self.seconds, 6),
                "nodes": {k: s.to_dict() for k, s in self.status.items()}}


def _file_stamp(path: Any) -> list:
    """(real path, size, mtime in ns) of an input file named by a param; the bare value when it
    is not a readable file (the node then reports the problem)."""
    if not isinstance(path, str) or not path:
        return [path]
    real = os.path.realpath(os.path.expanduser(path))
    try:
        st = os.stat(real)
    except OSError:
        return [real, None]
    return [real, st.st_size, st.st_mtime_ns]


def _h(*parts: Any) -> str:
    h = hashlib.blake2b(digest_size=20)
    for p in parts:
        b = p.encode() if isinstance(p, str) else p
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def list_fingerprint(item_fps: list[str]) -> str:
    return _h("list", *item_fps)


@dataclasses.dataclass
class _NodeRun:
    fn: FlatNode
    skey: str
    n_items: int | None
    item_keys: list[str]
    results: dict[int, dict] = dataclasses.field(default_factory=dict)
    futures: dict[int, Future] = dataclasses.field(default_factory=dict)
    progress: dict[int, float] = dataclasses.field(default_factory=dict)
    t0: float = 0.0


class Engine:
    """A registry plus a cache: one per session (CLI run, bridge connection)."""

    def __init__(self, registry: Registry | None = None, cache_bytes: int = 1 << 30,
                 cache_dir: str | None = None, cache: Cache | None = None) -> None:
        self.registry = registry or default_registry()
        self.cache = cache or Cache(cache_bytes, cache_dir)
        self._local = threading.local()  # per-thread fingerprint memo: concurrent runs are safe

    # -- fingerprints --------------------------------------------------------------------------
    @property
    def _fp_memo(self) -> dict[int, tuple[Any, str]]:
        memo = getattr(self._local, "memo", None)
        if memo is None:
            memo = self._local.memo = {}
        return memo

    def _fp(self, value: Any, memo: bool = True) -> str:
        """Fingerprint; lists hash their items' fingerprints (as mapped outputs do).

        ``memo`` keeps the value alive for the rest of the run: use it only for graph inputs
        and literals, never for node outputs (their references are released early).
        """
        hit = self._fp_memo.get(id(value))
        if hit is not None and hit[0] is value:
            return hit[1]
        if isinstance(value, list):
            fp = list_fingerprint([self._fp(x, memo) for x in value])
        else:
            fp = fingerprint(value)
        if memo:
            self._fp_memo[id(value)] = (value, fp)
        return fp

    @staticmethod
    def _params_fp(fn: FlatNode) -> str:
        if not fn.spec.reads:
            return fingerprint(fn.params)
        return fingerprint([fn.params, [_file_stamp(fn.params.get(r)) for r in fn.spec.reads]])

    # -- keys ------------------------------------------------------------------------------------
    def _structural_keys(self, flat: dict[str, FlatNode], order: list[str]) -> dict[str, str]:
        skeys: dict[str, str] = {}
        for fid in order:
            fn = flat[fid]
            parts = [fn.spec.name, str(fn.spec.version), self._params_fp(fn)]
            for port in sorted(fn.inputs):
                s = fn.inputs[port]
                parts.append(port)
                parts.append(("v" + self._fp(s.value)) if s.is_value
                             else ("n" + skeys[s.node] + "." + s.port))
            skeys[fid] = _h(*parts)
        return skeys

    @staticmethod
    def _order(flat: dict[str, FlatNode]) -> list[str]:
        dg = nx.DiGraph()
        dg.add_nodes_from(flat)
        for fid, fn in flat.items():
            for s in fn.inputs.values():
                if not s.is_value:
                    dg.add_edge(s.node, fid)
        return list(nx.topological_sort(dg))

    # -- explain ---------------------------------------------------------------------------------
    @staticmethod
    def _prune(graph: Graph, flat: dict[str, FlatNode], outs: dict[str, Source],
               outputs: list[str] | None) -> tuple[dict[str, FlatNode], dict[str, Source]]:
        """Keep only the requested graph outputs and the nodes they depend on."""
        if outputs is None:
            return flat, outs
        unknown = [o for o in outputs if o not in outs]
        if unknown:
            raise GraphError([Problem(graph.source, 1, 1, f"no graph output {o!r}; the graph "
                                      f"has: {', '.join(outs) or 'none'}", o) for o in unknown])
        outs = {k: outs[k] for k in outputs}
        dg = nx.DiGraph((s.node, fid) for fid, fn in flat.items()
                        for s in fn.inputs.values() if not s.is_value)
        need = {s.node for s in outs.values() if not s.is_value}
        for fid in list(need):
            if fid in dg:
                need |= nx.ancestors(dg, fid)
        return {k: v for k, v in flat.items() if k in need}, outs

    def explain(self, graph: Graph, inputs: dict | None = None,
                overrides: dict | None = None, outputs: list[str] | None = None) -> list[dict]:
        """What a run would recompute, and why, without running anything."""
        if outputs:
            graph = with_outputs(graph, outputs)
        flat, outs = flatten(graph, inputs, overrides)
        flat, _ = self._prune(graph, flat, outs, outputs)
        order = self._order(flat)
        skeys = self._structural_keys(flat, order)
        recompute: set[str] = set()
        rows = []
        for fid in order:
            fn = flat[fid]
            meta = self.cache.get_meta(skeys[fid])
            if meta is not None and all(self.cache.has(k) for k in meta["items"]):
                rows.append({"node": fid, "type": fn.spec.name, "action": "cached",
                             "reasons": []})
                continue
            reasons = self._reasons(graph, fn, skeys, recompute)
            if meta is not None and not reasons:
                reasons = ["its result was evicted from the cache"]
            recompute.add(fid)
            rows.append({"node": fid, "type": fn.spec.name, "action": "recompute",
                         "reasons": reasons})
        return rows

    def _reasons(self, graph: Graph, fn: FlatNode, skeys: dict, recompute: set) -> list[str]:
        rec = self.cache.get_record(f"{graph.name}::{fn.id}")
        if rec is None:
            return ["never computed"]
        reasons = []
        if rec["type"] != fn.spec.name:
            reasons.append(f"node type changed: {rec['type']} -> {fn.spec.name}")
        if rec["version"] != fn.spec.version:
            reasons.append(f"version changed: {rec['version']} -> {fn.spec.version}")
        for k, v in fn.params.items():
            old = rec["params"].get(k, "<unset>")
            new = jsonable(v, "keep")
            if fingerprint(old) != fingerprint(new):
                reasons.append(f"param {k} changed: {old!r} -> {new!r}")
        for port in sorted(fn.inputs):
            s = fn.inputs[port]
            now = ("v" + self._fp(s.value)) if s.is_value else ("n" + skeys[s.node])
            if rec["inputs"].get(port) == now:
                continue
            if s.is_value:
                reasons.append(f"input {port} changed (new value)")
            elif s.node in recompute:
                reasons.append(f"input {port} comes from {s.node}, which recomputes (its "
                               "result may turn out unchanged: early cutoff)")
            else:
                reasons.append(f"input {port} now comes from a different upstream result")
        for port in rec["inputs"]:
            if port not in fn.inputs:
                reasons.append(f"input {port} is no longer connected")
        return reasons

    # -- run -------------------------------------------------------------------------------------
    def run(self, graph: Graph, inputs: dict | None = None, overrides: dict | None = None,
            executor: Executor | str = "serial", on_event: Callable[[Event], None] | None = None,
            cancel: CancelToken | None = None, allowed_roots: tuple[str, ...] | None = None,
            run_id: str | None = None, workers: int | None = None,
            scheduler: str | None = None, outputs: list[str] | None = None) -> RunResult:
        """Run a graph (blocking). Raises GraphError for bad inputs/overrides, nothing else.

        ``outputs`` names the outputs wanted (default: all graph outputs); only the nodes they
        need run. Besides graph outputs a name may be a node port (``fem.von_mises``), a node
        (its only or first output) or a graph input (``$surface``: the value it resolved to);
        the result's ``outputs`` are keyed by the names as given.
        ``allowed_roots`` limits the files nodes may read (default: the graph's own
        :class:`~fabflow.engine.paths.PathPolicy`).
        """
        if allowed_roots is None:
            allowed_roots = graph.paths.roots
        if outputs:
            graph = with_outputs(graph, outputs)
        flat, outs = flatten(graph, inputs, overrides)
        flat, outs = self._prune(graph, flat, outs, outputs)
        own_executor = isinstance(executor, str)
        ex = make_executor(executor, workers, scheduler) if own_executor else executor
        try:
            return _Run(self, graph, flat, outs, ex, on_event, cancel or CancelToken(),
                        allowed_roots, run_id or uuid.uuid4().hex[:12]).execute()
        finally:
            if own_executor:
                ex.shutdown()
            self._fp_memo.clear()


class _Run:
    def __init__(self, engine: Engine, graph: Graph, flat: dict[str, FlatNode],
                 outs: dict[str, Source], ex: Executor, on_event: Callable | None,
                 cancel: CancelToken, allowed_roots: tuple[str, ...] | None, run_id: str):
        self.e = engine
        self.graph = graph
        self.flat = flat
        self.outs = outs
        self.ex = ex
        self.on_event = on_event
        self.cancel = cancel
        self.allowed_roots = allowed_roots
        self.run_id = run_id
        self.seq = itertools.count(1)
        self.lock = threading.Lock()
        self.order = engine._order(flat)
        self.status = {fid: NodeStatus() for fid in self.order}
        self.values: dict[tuple[str, str], Any] = {}
        self.fps: dict[tuple[str, str], str] = {}
        self.item_fps: dict[tuple[str, str], list[str]] = {}
        self.done = queue.Queue()
        self.running: dict[str, _NodeRun] = {}
        self._settled: list[str] = []  # nodes that reached a final state, to release below
        self.upstream = {fid: {s.node for s in fn.inputs.values() if not s.is_value}
                         for fid, fn in flat.items()}
        self.consumers: dict[str, int] = {fid: 0 for fid in flat}
        for ups in self.upstream.values():
            for u in ups:
                self.consumers[u] += 1
        for s in outs.values():
            if not s.is_value:
                self.consumers[s.node] += 1_000_000  # graph outputs are kept

    def emit(self, kind: EventKind, node: str | None = None, **data: Any) -> None:
        if self.on_event is None:
            return
        with self.lock:
            ev = Event(kind, self.run_id, node, data, time.time(), next(self.seq))
            try:
                self.on_event(ev)
            except Exception:  # a broken listener must not break the run
                pass

    # -- values ----------------------------------------------------------------------------------
    def _value(self, s: Source) -> tuple[Any, str]:
        if s.is_value:
            return s.value, self.e._fp(s.value)
        return self.values[(s.node, s.port)], self.fps[(s.node, s.port)]

    def _items(self, s: Source) -> tuple[list, list[str]]:
        v, _ = self._value(s)
        v = list(v)
        key = None if s.is_value else (s.node, s.port)
        fps = self.item_fps.get(key) if key else None
        if fps is None:
            fps = [self.e._fp(x, memo=s.is_value) for x in v]
        return v, fps

    # -- main loop -------------------------------------------------------------------------------
    def execute(self) -> RunResult:
        t0 = time.perf_counter()
        self.emit(EventKind.RUN_STARTED, graph=self.graph.name, nodes=len(self.order))
        skeys = self._skeys = self.e._structural_keys(self.flat, self.order)
        down: dict[str, list[str]] = {fid: [] for fid in self.order}
        for fid in self.order:
            for u in self.upstream[fid]:
                down[u].append(fid)
        remaining = {fid: len(self.upstream[fid]) for fid in self.order}
        # a stack: nodes whose inputs just became ready run first (depth first), so values
        # are consumed soon after they are made and the run's live memory stays small
        ready = [fid for fid in reversed(self.order) if remaining[fid] == 0]
        limit = max(1, int(getattr(self.ex, "max_inflight", 4)))

        def settle() -> None:
            while self._settled:
                for d in down[self._settled.pop()]:
                    remaining[d] -= 1
                    if remaining[d] == 0:
                        ready.append(d)

        cancelled = False
        try:
            while ready or self.running:
                if self.cancel.cancelled:
                    cancelled = True
                    break
                while ready and len(self.running) < limit and not self.cancel.cancelled:
                    fid = ready.pop()
                    bad = next((u for u in self.upstream[fid]
                                if self.status[u].state not in _DONE), None)
                    if bad is not None:
                        st = self.status[fid]
                        st.state = NodeState.SKIPPED
                        st.error = f"skipped: upstream node {bad!r} did not finish"
                        self.emit(EventKind.NODE_SKIPPED, fid, reason=st.error)
                        self._release_inputs(fid)
                        self._settled.append(fid)
                    else:
                        self._start(fid, skeys[fid])
                    settle()
                if self.cancel.cancelled:
                    cancelled = True
                    break
                if not self.running:
                    continue
                try:
                    item = self.done.get(timeout=0.05)
                except queue.Empty:
                    continue
                while True:  # this completion and whatever else finished meanwhile
                    self._complete(*item)
                    try:
                        item = self.done.get_nowait()
                    except queue.Empty:
                        break
                settle()
        except KeyboardInterrupt:
            cancelled = True
        if cancelled:
            self.cancel.cancel()
            for nr in list(self.running.values()):
                for f in nr.futures.values():
                    if not f.done():
                        self.ex.cancel(f)
                self.status[nr.fn.id].state = NodeState.CANCELLED
                self.emit(EventKind.NODE_FAILED, nr.fn.id, error="cancelled", cancelled=True)
            self.running.clear()
            for st in self.status.values():
                if st.state == NodeState.PENDING:
                    st.state = NodeState.CANCELLED
        outputs = {}
        for name, s in self.outs.items():
            if s.is_value:
                outputs[name] = s.value
            elif (s.node, s.port) in self.values:
                outputs[name] = self.values[(s.node, s.port)]
        ok = not cancelled and all(st.state in _DONE
                                   for st in self.status.values())
        seconds = time.perf_counter() - t0
        if cancelled:
            self.emit(EventKind.RUN_CANCELLED)
        self.emit(EventKind.RUN_FINISHED, ok=ok, cancelled=cancelled, seconds=seconds,
                  computed=sum(s.state == NodeState.COMPUTED for s in self.status.values()),
                  cached=sum(s.state == NodeState.CACHED for s in self.status.values()),
                  failed=sum(s.state == NodeState.FAILED for s in self.status.values()))
        return RunResult(self.run_id, outputs, self.status, ok, cancelled, seconds)

    def _start(self, fid: str, skey: str) -> None:
        fn = self.flat[fid]
        st = self.status[fid]
        st.state = NodeState.RUNNING
        self.emit(EventKind.NODE_STARTED, fid, type=fn.spec.name)
        t0 = time.perf_counter()
        # fast path: structurally identical to a cached run
        meta = self.e.cache.get_meta(skey)
        if meta is not None:
            cached = [self.e.cache.get(k) for k in meta["items"]]
            if all(c is not None for c in cached):
                nr = _NodeRun(fn, skey, meta["n_items"], meta["items"], t0=t0)
                nr.results = dict(enumerate(cached))
                st.items_cached = len(cached)
                self._finish(nr, all_cached=True)
                return
        # content keys
        pfp = self.e._params_fp(fn)
        base = [fn.spec.name, str(fn.spec.version), pfp]
        direct: dict[str, tuple[Any, str]] = {}
        mapped: dict[str, tuple[list, list[str]]] = {}
        try:
            for port, s in fn.inputs.items():
                if port in fn.mapped:
                    mapped[port] = self._items(s)
                else:
                    direct[port] = self._value(s)
        except Exception as exc:  # e.g. a mapped input that is not a list
            self._fail(fid, f"bad input: {exc}", None)
            return
        n_items = None
        if mapped:
            n_items = max(len(v[0]) for v in mapped.values())
            if any(len(v[0]) == 0 for v in mapped.values()):
                n_items = 0
        keys: list[str] = []
        calls: list[dict[str, Any]] = []
        for i in range(1 if n_items is None else n_items):
            parts = list(base)
            kwargs: dict[str, Any] = {}
            for port in sorted(fn.inputs):
                if port in mapped:
                    vals, fps = mapped[port]
                    j = min(i, len(vals) - 1)  # longest list: shorter lists repeat their last
                    kwargs[port] = vals[j]
                    parts += [port, fps[j]]
                else:
                    kwargs[port] = direct[port][0]
                    parts += [port, direct[port][1]]
            keys.append(_h(*parts))
            calls.append(kwargs)
        nr = _NodeRun(fn, skey, n_items, keys, t0=t0)
        if n_items is not None:
            st.items = n_items
        self.running[fid] = nr
        positional = [p.name for p in fn.spec.inputs]
        for i, (key, kwargs) in enumerate(zip(keys, calls, strict=True)):
            hit = self.e.cache.get(key)
            if hit is not None:
                nr.results[i] = hit
                st.items_cached += 1
                continue
            args = tuple(kwargs[p] if p in kwargs else fn.spec.input(p).default
                         for p in positional)
            task = Task(key, fid, fn.spec.func, args, dict(fn.params), fn.spec.takes_ctx,
                        self.allowed_roots)
            nr.progress[i] = 0.0
            fut = self.ex.submit(task, self._progress_cb(fid, i), self._warn_cb(fid),
                                 self.cancel)
            nr.futures[i] = fut
            fut.add_done_callback(lambda f, fid=fid, i=i: self.done.put((fid, i, f)))
        if not nr.futures:
            del self.running[fid]
            self._finish(nr, all_cached=True)

    def _progress_cb(self, fid: str, i: int) -> Callable:
        def cb(fraction: float, message: str | None) -> None:
            nr = self.running.get(fid)
            if nr is None:
                return
            nr.progress[i] = fraction
            n = nr.n_items or 1
            total = (len(nr.results) + sum(nr.progress.values())) / n
            self.emit(EventKind.NODE_PROGRESS, fid, fraction=min(total, 1.0), message=message)
        return cb

    def _warn_cb(self, fid: str) -> Callable:
        def cb(message: str) -> None:
            self.status[fid].warnings.append(message)
            self.emit(EventKind.WARNING, fid, message=message)
        return cb

    def _complete(self, fid: str, i: int, fut: Future) -> None:
        nr = self.running.get(fid)
        if nr is None:
            return
        nr.futures.pop(i, None)
        nr.progress.pop(i, None)
        try:
            res: TaskResult = fut.result()
        except (Cancelled, TaskFailed, Exception) as exc:
            if isinstance(exc, Cancelled) or self.cancel.cancelled:
                self.cancel.cancel()
                return
            msg = exc.message if isinstance(exc, TaskFailed) else f"{type(exc).__name__}: {exc}"
            tb = exc.tb if isinstance(exc, TaskFailed) else None
            if nr.n_items is not None:
                msg = f"item {i}: {msg}"
            for f in nr.futures.values():
                self.ex.cancel(f)
            del self.running[fid]
            self._fail(fid, msg, tb)
            return
        try:
            outs = nr.fn.spec.split_outputs(res.value)
            freeze(outs)
            fps = {k: self.e._fp(v, memo=False) for k, v in outs.items()}
            entry = {"outputs": outs, "fps": fps}
        except Exception as exc:
            for f in nr.futures.values():
                self.ex.cancel(f)
            del self.running[fid]
            self._fail(fid, f"bad result: {type(exc).__name__}: {exc}", None)
            return
        self.e.cache.put(nr.item_keys[i], entry)
        nr.results[i] = entry
        self.status[fid].seconds += res.seconds
        if len(nr.results) == len(nr.item_keys):
            del self.running[fid]
            self._finish(nr, all_cached=False)

    def _finish(self, nr: _NodeRun, all_cached: bool) -> None:
        fn = nr.fn
        fid = fn.id
        st = self.status[fid]
        entries = [nr.results[i] for i in range(len(nr.item_keys))]
        for p in fn.spec.outputs:
            if nr.n_items is None:
                self.values[(fid, p.name)] = entries[0]["outputs"][p.name]
                self.fps[(fid, p.name)] = entries[0]["fps"][p.name]
            else:
                vals = [e["outputs"][p.name] for e in entries]
                fps = [e["fps"][p.name] for e in entries]
                self.values[(fid, p.name)] = vals
                self.item_fps[(fid, p.name)] = fps
                self.fps[(fid, p.name)] = list_fingerprint(fps)
        st.state = NodeState.CACHED if all_cached else NodeState.COMPUTED
        st.cached = all_cached
        if all_cached:
            st.seconds = time.perf_counter() - nr.t0
        self.e.cache.put_meta(nr.skey, {"items": nr.item_keys, "n_items": nr.n_items})
        out_fps = {p.name: self.fps[(fid, p.name)] for p in fn.spec.outputs}
        prev = self.e.cache.get_record(f"{self.graph.name}::{fid}")
        # recomputed (its inputs or params changed) to exactly what it gave last time: the
        # nodes downstream are then cache hits by content key (early cutoff)
        st.unchanged = (not all_cached and prev is not None and prev.get("fps") == out_fps)
        self._record(fn, out_fps)
        self.emit(EventKind.NODE_FINISHED, fid, cached=all_cached, seconds=st.seconds,
                  items=nr.n_items, items_cached=st.items_cached, unchanged=st.unchanged)
        self._release_inputs(fid)
        self._settled.append(fid)

    def _record(self, fn: FlatNode, out_fps: dict[str, str] | None = None) -> None:
        skeys = {}
        for port, s in fn.inputs.items():
            if s.is_value:
                skeys[port] = "v" + self.e._fp(s.value)
            else:
                skeys[port] = "n" + self._skeys[s.node]
        self.e.cache.put_record(f"{self.graph.name}::{fn.id}", {
            "type": fn.spec.name, "version": fn.spec.version,
            "params": jsonable(fn.params, "keep"), "inputs": skeys, "fps": out_fps})

    def _fail(self, fid: str, msg: str, tb: str | None) -> None:
        st = self.status[fid]
        st.state = NodeState.FAILED
        st.error = msg
        st.traceback = tb
        self.emit(EventKind.NODE_FAILED, fid, error=msg)
        self._release_inputs(fid)
        self._settled.append(fid)

    def _release_inputs(self, fid: str) -> None:
        """Drop run-local references to values no pending node needs (the cache keeps its own)."""
        for u in self.upstream[fid]:
            self.consumers[u] -= 1
            if self.consumers[u] <= 0:
                for p in self.flat[u].spec.outputs:
                    self.values.pop((u, p.name), None)
                    self.item_fps.pop((u, p.name), None)
