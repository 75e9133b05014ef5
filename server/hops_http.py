"""The Hops HTTP listener: ``fabflow hops`` (docs/grasshopper.md).

A stdlib :class:`http.server.ThreadingHTTPServer` around :class:`HopsService`, which holds the
sessions and runs; the protocol itself (descriptions, requests, responses) is the sans-I/O
:mod:`fabflow.server.hops`.

- Loopback by default; another interface needs ``allow_remote`` (a warning is printed).
- ``--token``: every request must carry it, as the ``RhinoComputeKey`` header (what Hops sends
  on /solve when its preference "API Key" is set), ``Authorization: Bearer <token>``, a URL
  path prefix ``/t/<token>/`` (the one carrier Hops keeps on *every* request with nothing
  configured: Hops' GETs carry no header, and its POST /solve drops the URL's query but sends
  the path back as ``pointer``), or ``?token=`` on GETs. Compared in constant time.
- Bodies above ``max_body`` bytes are refused before they are read (413); a body needs a
  ``Content-Length`` (411). Every error is a JSON answer with an ``errors`` entry, never a
  traceback; the server keeps serving.
- One session per (graph, client address): a long-lived engine with its own cache, so a
  slider moved in Grasshopper recomputes only what depends on it (the answer's ``fabflow``
  field says which nodes ran and which came from the cache). A session runs one job at a time.
- Hops waits 100 s for an answer (its HTTP timeout). A run still going after ``deadline``
  seconds (default 90) keeps running; the answer (status 202, which Hops does not keep in its
  memory cache) carries the last finished result of that session, or none, and a warning.
  Solving again with the same inputs waits for the run again and returns its result when done.
"""

from __future__ import annotations

import collections
import dataclasses
import hmac
import json
import logging
import re
import threading
import time
import traceback
import urllib.parse
import uuid
from collections.abc import Mapping
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from fabflow.engine.executors import Executor, make_executor
from fabflow.engine.graph import GraphError
from fabflow.engine.paths import PathPolicy
from fabflow.engine.registry import Registry, default_registry
from fabflow.engine.run import CancelToken, Engine, NodeState
from fabflow.engine.types import fingerprint, jsonable

from . import hops as H
from .library import GraphLibrary
from .listen import ConfigError, check_listen

log = logging.getLogger("fabflow.server.hops")

__all__ = ["HopsConfig", "HopsService", "HopsHTTPServer", "DEFAULT_PORT"]

DEFAULT_PORT = 6500
LINGER_BYTES = 64 * 2**20  # at most this much of a refused body is read (and dropped)
LINGER_SECONDS = 3.0       # ... for at most this long


@dataclasses.dataclass
class HopsConfig:
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    token: str | None = None
    graphs: list[str] = dataclasses.field(default_factory=list)
    allow_read: list[str] = dataclasses.field(default_factory=list)
    allow_remote: bool = False
    max_body: int = 256 * 2**20        # bytes of a request body
    deadline: float = 90.0             # seconds a /solve waits for its run (Hops: 100 s)
    executor: str = "process"
    workers: int | None = None
    scheduler: str | None = None
    session_cache_bytes: int = 512 * 2**20
    max_sessions: int = 16             # (graph, client) sessions kept (LRU)
    max_jobs: int = 16                 # runs queued or running over all sessions


def check_config(cfg: HopsConfig) -> list[str]:
    """Raise ConfigError for unsafe settings; return warnings to print."""
    out = check_listen(cfg.host, cfg.port, cfg.allow_remote, cfg.token, cfg.graphs,
                       "the Hops endpoints run")
    if cfg.deadline <= 0:
        raise ConfigError("--deadline must be positive")
    return out


@dataclasses.dataclass(eq=False)
class _Job:
    key: str
    comp: H.Component
    cancel: CancelToken = dataclasses.field(default_factory=CancelToken)
    done: threading.Event = dataclasses.field(default_factory=threading.Event)
    result: tuple[int, dict] | None = None
    waiters: int = 0
    started: float = dataclasses.field(default_factory=time.monotonic)
    thread: threading.Thread | None = None


class _Session:
    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.lock = threading.Lock()
        self.job: _Job | None = None
        self.done: collections.OrderedDict[str, tuple[int, dict]] = collections.OrderedDict()
        self.last: dict | None = None      # the last finished answer (for long runs)


class HopsService:
    """Sessions, runs and routing of the Hops endpoints; thread-safe, no sockets."""

    def __init__(self, config: HopsConfig, registry: Registry | None = None,
                 executor: Executor | None = None) -> None:
        self.config = config
        self.registry = registry or default_registry()
        self.paths = PathPolicy.within([*config.graphs, *config.allow_read])
        self.library = GraphLibrary(config.graphs, self.registry, self.paths)
        self._executor = executor
        self._own_executor = executor is None
        self._ex_lock = threading.Lock()
        self.sessions: collections.OrderedDict[tuple, _Session] = collections.OrderedDict()
        self.lock = threading.Lock()
        self.jobs = 0
        self.stats: collections.Counter = collections.Counter()
        self._comps: dict[tuple, H.Component] = {}

    @property
    def executor(self) -> Executor:
        with self._ex_lock:
            if self._executor is None:
                c = self.config
                self._executor = make_executor(c.executor, c.workers, c.scheduler)
            return self._executor

    def close(self) -> None:
        with self.lock:
            sessions = list(self.sessions.values())
            self.sessions.clear()
        for s in sessions:
            job = s.job
            if job is not None and not job.done.is_set():
                job.cancel.cancel()
        for s in sessions:
            job = s.job
            if job is not None and job.thread is not None:
                job.thread.join(15)
        if self._own_executor and self._executor is not None:
            self._executor.shutdown()
            self._executor = None

    # -- requests ------------------------------------------------------------------------------
    def handle(self, method: str, target: str, headers: Mapping[str, str], body: bytes | None,
               client: str = "") -> tuple[int, Any]:
        """One HTTP request -> (status, JSON value). Never raises."""
        try:
            return self._handle(method, target, headers, body, client)
        except H.HopsError as exc:
            self.stats["errors"] += 1
            return exc.status, H.error_body(*exc.messages)
        except Exception as exc:  # noqa: BLE001 - a server bug: logged, answered, not fatal
            self.stats["internal"] += 1
            log.error("internal error in a Hops request:\n%s",
                      "".join(traceback.format_exception(exc)))
            return 500, H.error_body(f"internal server error: {type(exc).__name__}: {exc}")

    def _authorized(self, headers: Mapping[str, str], path_token: str | None,
                    query: dict) -> bool:
        want = self.config.token
        if want is None:
            return True
        given = [headers.get("RhinoComputeKey"), headers.get("X-Fabflow-Token"), path_token]
        auth = headers.get("Authorization") or ""
        if auth.lower().startswith("bearer "):
            given.append(auth[7:].strip())
        given += query.get("token", [])
        w = want.encode("utf-8", "surrogatepass")
        return any(isinstance(g, str) and hmac.compare_digest(
            g.encode("utf-8", "surrogatepass"), w) for g in given)

    def _handle(self, method: str, target: str, headers: Mapping[str, str],
                body: bytes | None, client: str) -> tuple[int, Any]:
        url = urllib.parse.urlsplit(target)
        query = urllib.parse.parse_qs(url.query)
        path_token, path = H.split_token_path(urllib.parse.unquote(url.path) or "/")
        if path_token is None and method == "POST" and body:
            path_token = _pointer_token(body)  # POST /solve: Hops sends the URL path here
        if not self._authorized(headers, path_token, query):
            self.stats["unauthorized"] += 1
            msg = ("unauthorized: this server needs its token (Hops: paste the URL as "
                   "http://HOST:PORT/t/<token>/<graph>, or set Hops' API Key to the token)")
            if method == "GET" and path not in ("/", "/solve"):
                return 401, _description_error(path.strip("/"), msg)
            return 401, H.error_body(msg)
        name = path.strip("/")
        if method == "HEAD":
            return 200, {}
        if method == "GET":
            if name == "":
                return 200, self.function_list()
            if name == "solve":
                return 405, H.error_body("GET /solve: solve with POST (Hops' solve schema)")
            return self.description(name)
        if method == "POST":
            if body is None:
                raise H.HopsError(411, "a POST needs a Content-Length body")
            return self.solve(body, client, None if name == "solve" else name)
        raise H.HopsError(405, f"{method} is not served here (GET, HEAD and POST are)")

    # -- descriptions --------------------------------------------------------------------------
    def _component(self, name: str) -> tuple[H.Component, Any, Path]:
        p = self.library.lookup(name)
        if p is None:
            offered = sorted(self.library.files())
            raise H.HopsError(404, f"no graph {name!r} on this server (offered: "
                                   f"{', '.join(offered[:50]) or 'none'})")
        try:
            graph = self.library.load(p)
        except GraphError as exc:
            raise H.HopsError(400, *[str(q) for q in exc.problems][:20]) from None
        key = (str(p), p.stat().st_mtime_ns, name)
        comp = self._comps.get(key)
        if comp is None:
            comp = H.component(graph, name)
            if len(self._comps) > 256:
                self._comps.clear()
            self._comps[key] = comp
        return comp, graph, p

    def description(self, name: str) -> tuple[int, dict]:
        try:
            comp, _, _ = self._component(name)
        except H.HopsError as exc:
            return exc.status, _description_error(name, "; ".join(exc.messages))
        return 200, H.describe(comp)

    def function_list(self) -> list[dict]:
        entries = []
        for name in sorted(self.library.files()):
            try:
                comp, _, _ = self._component(name)
                entries.append((name, comp, ""))
            except H.HopsError as exc:
                entries.append((name, None, "; ".join(exc.messages)))
        return H.function_list(entries)

    # -- sessions ------------------------------------------------------------------------------
    def _session(self, key: tuple) -> _Session:
        with self.lock:
            s = self.sessions.get(key)
            if s is None:
                s = _Session(Engine(registry=self.registry,
                                    cache_bytes=self.config.session_cache_bytes))
                self.sessions[key] = s
                for k in list(self.sessions):  # least recently used first, idle ones only
                    if len(self.sessions) <= self.config.max_sessions:
                        break
                    old = self.sessions[k]
                    if k != key and (old.job is None or old.job.done.is_set()):
                        del self.sessions[k]
            self.sessions.move_to_end(key)
            return s

    # -- solve ---------------------------------------------------------------------------------
    def solve(self, body: bytes, client: str, path_name: str | None = None) -> tuple[int, dict]:
        req = H.parse_solve(body)
        name = path_name
        if name is None:
            _, ptr = H.split_token_path(urllib.parse.unquote(req.pointer))
            name = ptr.strip("/")
        if not name:
            raise H.HopsError(400, "no function named: the request's pointer is empty (solve "
                                   "with the URL of a graph, e.g. http://127.0.0.1:6500/fem_shell)")
        comp, graph, p = self._component(name)
        warnings = list(req.warnings)
        inputs, overrides = H.translate(comp, req, warnings.append)
        key = fingerprint([str(p), p.stat().st_mtime_ns,
                           {k: fingerprint(v) for k, v in sorted(inputs.items())},
                           jsonable(overrides, "repr"), req.unit])
        sess = self._session((str(p), client))
        start = None
        with sess.lock:
            hit = sess.done.get(key)
            if hit is not None:
                sess.done.move_to_end(key)
                self.stats["answered_from_session"] += 1
                return hit
            job = sess.job
            if job is None or job.done.is_set() or job.key != key:
                prev = job if job is not None and not job.done.is_set() else None
                if prev is not None and prev.waiters == 0:
                    prev.cancel.cancel()  # nobody waits for it any more: superseded
                with self.lock:
                    if self.jobs >= self.config.max_jobs:
                        raise H.HopsError(503, f"the server has {self.jobs} runs in progress "
                                               f"(limit {self.config.max_jobs}); try again later")
                    self.jobs += 1
                job = _Job(key, comp)
                sess.job = job
                start = (job, prev)
            job.waiters += 1
        if start is not None:
            job.thread = threading.Thread(
                target=self._run_job, args=(sess, start[0], start[1], graph, inputs, overrides,
                                            req.unit, warnings),
                name=f"hops-{name}", daemon=True)
            job.thread.start()
        finished = job.done.wait(self.config.deadline)
        with sess.lock:
            job.waiters -= 1
            last = sess.last
        if finished and job.result is not None:
            return job.result
        self.stats["deadline"] += 1
        waited = time.monotonic() - job.started
        msg = (f"fabflow: {comp.name} is still running ({waited:.0f} s so far; this server "
               f"answers after {self.config.deadline:.0f} s, before Hops' own timeout). "
               + ("The outputs are the last finished result; " if last else "")
               + "solve again with the same inputs (e.g. Recompute, F5) to get the result "
               "when it is done")
        if last is not None:
            out = dict(last)
            out["warnings"] = [msg, *last.get("warnings", [])]
            out["errors"] = []
            out["fabflow"] = {**last.get("fabflow", {}), "provisional": True,
                              "running_seconds": round(waited, 3)}
            return 202, out
        body_ = H.build_response(comp, {}, req.unit, warnings=[msg],
                                 extra={"provisional": True, "running_seconds": round(waited, 3)})
        return 202, body_

    def _run_job(self, sess: _Session, job: _Job, prev: _Job | None, graph: Any, inputs: dict,
                 overrides: dict, unit: float, warnings: list[str]) -> None:
        try:
            if prev is not None:  # one run at a time per session (its engine and cache)
                prev.done.wait()  # (an event: the thread may not even be started yet)
            if job.cancel.cancelled:
                job.result = (503, H.error_body("superseded by a newer solve"))
                return
            job.result = self._execute(sess, job, graph, inputs, overrides, unit, warnings)
        except Exception as exc:  # noqa: BLE001 - reported to the waiting request
            log.error("Hops run failed:\n%s", "".join(traceback.format_exception(exc)))
            job.result = (500, H.error_body(f"internal server error: {type(exc).__name__}: "
                                            f"{exc}"))
        finally:
            with sess.lock:
                status, body = job.result
                if status in (200,):
                    sess.done[job.key] = job.result
                    while len(sess.done) > 8:
                        sess.done.popitem(last=False)
                    sess.last = body
            with self.lock:
                self.jobs -= 1
            job.done.set()

    def _execute(self, sess: _Session, job: _Job, graph: Any, inputs: dict, overrides: dict,
                 unit: float, warnings: list[str]) -> tuple[int, dict]:
        comp = job.comp
        run_id = uuid.uuid4().hex[:12]
        try:
            res = sess.engine.run(graph, inputs, overrides, executor=self.executor,
                                  cancel=job.cancel, allowed_roots=self.paths.roots,
                                  run_id=run_id)
        except GraphError as exc:
            return 400, H.error_body(*[q.message for q in exc.problems][:20],
                                     warnings=warnings)
        if res.cancelled:
            return 503, H.error_body("the run was cancelled (superseded or server stopping)")
        errors = []
        for nid, st in res.status.items():
            if st.state == NodeState.FAILED:
                errors.append(f"node {nid!r} failed: {st.error}")
            for w in st.warnings:
                warnings.append(f"{nid}: {w}")
        skipped = [n for n, st in res.status.items() if st.state == NodeState.SKIPPED]
        if skipped:
            errors.append(f"skipped (upstream failed): {', '.join(skipped[:20])}")
        computed, cached = res.computed, res.cached
        extra = {"run_id": run_id, "ok": bool(res.ok), "seconds": round(res.seconds, 6),
                 "computed": computed, "cached": cached,
                 "cache": f"{len(computed)} of {len(res.status)} nodes computed, "
                          f"{len(cached)} from the session cache"}
        body = H.build_response(comp, res.outputs, unit, errors, warnings, extra)
        self.stats["runs"] += 1
        return 200, body


_POINTER = re.compile(rb'"pointer"\s*:\s*"/?t/([^/"\\]{1,256})/')


def _pointer_token(body: bytes) -> str | None:
    """The token of a ``t/<token>/...`` pointer, found without parsing the body (Hops writes
    ``pointer`` before ``values``: a look at the first 64 KiB), so that an unauthorized body
    is never parsed."""
    m = _POINTER.search(body[:65536])
    if m is None:
        return None
    try:
        return urllib.parse.unquote(m.group(1).decode("utf-8"))
    except UnicodeDecodeError:
        return None


def _description_error(name: str, msg: str) -> dict:
    """A description Hops can build (an empty component) whose text says what is wrong."""
    return {"Description": f"fabflow: {msg}", "CacheKey": None, "InputNames": [],
            "OutputNames": [], "Icon": None, "Inputs": [], "Outputs": [], "Warnings": [],
            "Errors": [msg]}


# ---------------------------------------------------------------------------------------------
class _Handler(BaseHTTPRequestHandler):
    service: HopsService  # set on the subclass made per server
    server_version = "fabflow-hops"
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
        log.info("%s %s", self.address_string(), format % args)

    def _send(self, status: int, value: Any, head: bool = False) -> None:
        data = json.dumps(value, separators=(",", ":"), allow_nan=False).encode("utf-8")
        self.send_response(status)
        self.send_header("Content-Type", "application/json; charset=utf-8")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        if not head:
            self.wfile.write(data)

    def _client(self) -> str:
        extra = self.headers.get("X-Fabflow-Client") or ""
        return f"{self.client_address[0]}|{extra[:128]}"

    def do_HEAD(self) -> None:  # noqa: N802 - stdlib name
        status, value = self.service.handle("HEAD", self.path, self.headers, None, self._client())
        self._send(status, value, head=True)

    def do_GET(self) -> None:  # noqa: N802
        status, value = self.service.handle("GET", self.path, self.headers, None, self._client())
        self._send(status, value)

    def do_POST(self) -> None:  # noqa: N802
        length = self.headers.get("Content-Length")
        limit = self.service.config.max_body
        if length is None:
            self.close_connection = True
            self._send(411, H.error_body("a POST needs a Content-Length (chunked bodies are "
                                         "not accepted)"))
            return
        try:
            n = int(length)
            if n < 0:
                raise ValueError(length)
        except ValueError:
            self.close_connection = True
            self._send(400, H.error_body(f"bad Content-Length {length[:40]!r}"))
            return
        if n > limit:
            self.close_connection = True  # the body is not kept
            self._send(413, H.error_body(f"the request is {n} bytes, more than this server's "
                                         f"limit of {limit} bytes (--max-body)"))
            self._linger(n)
            return
        body = self.rfile.read(n)
        if len(body) != n:
            self.close_connection = True
            return
        status, value = self.service.handle("POST", self.path, self.headers, body,
                                            self._client())
        self._send(status, value)

    def _linger(self, n: int) -> None:
        """After an early answer, read and drop (64 KiB at a time, nothing kept) what the
        client is still sending, up to LINGER_BYTES or LINGER_SECONDS: closing at once would
        reset the connection under a client still writing its body, which then sees a broken
        pipe instead of the answer (the "lingering close" of HTTP servers)."""
        left = min(n, LINGER_BYTES)
        deadline = time.monotonic() + LINGER_SECONDS
        try:
            self.connection.settimeout(0.5)
            while left > 0 and time.monotonic() < deadline:
                chunk = self.rfile.read1(min(left, 65536))
                if not chunk:
                    break
                left -= len(chunk)
        except (OSError, ValueError):
            pass

    def _other(self) -> None:
        self._send(405, H.error_body(f"{self.command} is not served here"))

    do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _other  # noqa: N815


class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A client that went away (Hops timed out) is one log line, not a traceback."""
        import sys

        exc = sys.exc_info()[1]
        if isinstance(exc, (BrokenPipeError, ConnectionResetError, TimeoutError)):
            log.info("%s: the client went away (%s)", client_address[0], type(exc).__name__)
            return
        log.error("Hops request handler failed:\n%s", traceback.format_exc())


class HopsHTTPServer:
    """The listener: ``start()`` serves in a background thread; ``close()`` stops it."""

    def __init__(self, config: HopsConfig, registry: Registry | None = None,
                 executor: Executor | None = None) -> None:
        self.service = HopsService(config, registry, executor)
        handler = type("HopsHandler", (_Handler,), {"service": self.service})
        self.httpd = _Server((config.host, config.port), handler, bind_and_activate=True)
        self.port = self.httpd.server_address[1]
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host = self.service.config.host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}"

    def start(self) -> HopsHTTPServer:
        _ = self.service.executor  # start worker processes before the first solve
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="fabflow-hops",
                                        daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        self.httpd.serve_forever()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.service.close()
        if self._thread is not None:
            self._thread.join(10)

    def __enter__(self) -> HopsHTTPServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
