"""The WebSocket bridge server: a thin websockets adapter around :class:`~.machine.Bridge`.

Every decision (handshake, auth, resume and replay, backpressure, the run lifecycle, the
session grace period) is the sans-I/O machine's; this module feeds it what happens on the
sockets, timers and run threads, and performs the actions it returns. It owns the event loop's
side: the websockets server, one sender task per connection, timers, and the thread pool that
runs engine runs (progress events coalesced per node, delivered on the loop).

Embedding (tests, benchmarks)::

    server = BridgeServer(ServerConfig(port=0, graphs=["graphs"]), registry=my_registry)
    await server.start()          # server.port is the bound port
    ...
    await server.close()
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import logging
import os
import threading
import traceback
from collections.abc import Callable
from importlib.metadata import version
from typing import Any

import websockets
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from fabflow.engine.executors import Executor, make_executor
from fabflow.engine.graph import GraphError
from fabflow.engine.registry import Registry, default_registry
from fabflow.engine.run import Engine, Event, EventKind

from .library import GraphLibrary
from .listen import LOOPBACK, ConfigError, check_listen
from .machine import (
    Action,
    Bridge,
    CancelRun,
    CancelTimer,
    Close,
    Conn,
    Offload,
    ServerConfig,
    SetTimer,
    StartRun,
    Transmit,
    encode_result,
)
from .session import RunState, Session
from .static_files import HttpReply, StaticSite, check_origin

log = logging.getLogger("fabflow.server")

__all__ = ["ServerConfig", "BridgeServer", "GraphLibrary", "run_server", "check_config",
           "ConfigError"]


def check_config(cfg: ServerConfig) -> list[str]:
    """Raise ConfigError for unsafe settings; return warnings to print."""
    warnings = check_listen(cfg.host, cfg.port, cfg.allow_remote, cfg.token, cfg.graphs,
                            "the bridge runs")
    if cfg.max_message_size < 1024:
        raise ConfigError("--max-message-size must be at least 1024 bytes")
    return warnings


class _Link:
    """A machine connection and its socket: the sender task sends the machine's queue."""

    def __init__(self, conn: Conn, ws: ServerConnection) -> None:
        self.conn = conn
        self.ws = ws
        self.wake = asyncio.Event()
        self.sender: asyncio.Task | None = None


class BridgeServer:
    def __init__(self, config: ServerConfig | None = None, registry: Registry | None = None,
                 engine_factory: Callable[[], Engine] | None = None,
                 executor: Executor | None = None) -> None:
        self.machine = Bridge(config or ServerConfig(), registry or default_registry(),
                              engine_factory, server_name=_server_name())
        self._executor = executor
        self._own_executor = executor is None
        self.pool = concurrent.futures.ThreadPoolExecutor(
            max_workers=max(1, self.config.max_concurrent_runs), thread_name_prefix="fabflow-run")
        self._links: dict[Conn, _Link] = {}
        self._timers: dict[tuple[str, Any], asyncio.TimerHandle] = {}
        self._runs: set[asyncio.Future] = set()
        self._server: Server | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.port: int | None = None
        self.site = StaticSite(self.config.static_root, self.config.token)

    # -- the machine's state, for embedding and tests ----------------------------------------------
    @property
    def config(self) -> ServerConfig:
        return self.machine.config

    @property
    def registry(self) -> Registry:
        return self.machine.registry

    @property
    def graphs(self) -> GraphLibrary:
        return self.machine.graphs

    @property
    def sessions(self) -> dict[str, Session]:
        return self.machine.sessions

    @property
    def stats(self) -> collections.Counter:
        return self.machine.stats

    @property
    def executor(self) -> Executor:
        if self._executor is None:
            c = self.config
            self._executor = make_executor(c.executor, c.workers, c.scheduler)
        return self._executor

    # -- lifecycle ---------------------------------------------------------------------------------
    async def start(self) -> BridgeServer:
        c = self.config
        self._loop = asyncio.get_running_loop()
        _malloc.large_blocks_mapped()
        _ = self.executor  # start worker processes before the first run
        self._server = await serve(
            self._handler, c.host, c.port, max_size=c.max_message_size,
            close_timeout=c.close_timeout, ping_interval=c.ping_interval,
            max_queue=64, compression=None, logger=logging.getLogger("fabflow.server.ws"),
            process_request=self._process_request)
        sock = next(iter(self._server.sockets))
        self.port = sock.getsockname()[1]
        log.info("fabflow bridge on ws://%s:%s", c.host, self.port)
        return self

    @property
    def url(self) -> str:
        host = self.config.host
        host = f"[{host}]" if ":" in host else host
        return f"ws://{host}:{self.port}"

    @property
    def http_url(self) -> str:
        """The editor's address (with ``?token=`` when the server has a token)."""
        import urllib.parse

        host = self.config.host
        host = f"[{host}]" if ":" in host else host
        q = f"?token={urllib.parse.quote(self.config.token, safe='')}" if self.config.token \
            else ""
        return f"http://{host}:{self.port}/{q}"

    async def serve_forever(self) -> None:
        await self._server.serve_forever()

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            for link in list(self._links.values()):
                link.conn.closing = True
                link.wake.set()
            await self._server.wait_closed()
        await self._perform(self.machine.shutdown())
        for h in self._timers.values():
            h.cancel()
        self._timers.clear()
        # runs were cancelled; wait for their threads off the loop (a node stuck in a long
        # call on the serial executor cannot be interrupted: give up waiting after a while)
        try:
            await asyncio.wait_for(asyncio.to_thread(
                self.pool.shutdown, wait=True, cancel_futures=True), 15.0)
        except TimeoutError:
            log.warning("some runs did not stop within 15 s of the shutdown")
        if self._own_executor and self._executor is not None:
            self._executor.shutdown()
            self._executor = None

    async def __aenter__(self) -> BridgeServer:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # -- plain HTTP (the editor's files) and the upgrade's origin ---------------------------------
    async def _process_request(self, connection: ServerConnection,
                               request: Request) -> Response | None:
        h = request.headers
        upgrade = "websocket" in h.get("Upgrade", "").lower()
        why = check_origin(h, self.config.host in LOOPBACK and not self.config.allow_remote)
        if why is not None:
            self.stats["http_refused_origin"] += 1
            reply = self.site.text_reply(403, f"refused: {why}\n")
            return _response(reply)
        if upgrade:
            return None  # the WebSocket handshake goes on
        reply = await asyncio.to_thread(self.site.respond, request.method, request.path, h)
        self.stats[f"http_{reply.status}"] += 1
        return _response(reply)

    # -- connections -------------------------------------------------------------------------------
    async def _handler(self, ws: ServerConnection) -> None:
        conn, actions = self.machine.connect()
        link = _Link(conn, ws)
        self._links[conn] = link
        link.sender = asyncio.create_task(self._sender(link))
        try:
            await self._perform(actions)
            async for payload in ws:
                if conn.closing:
                    break
                await self._perform(self.machine.receive(conn, payload))
        except ConnectionClosed:
            pass
        except Exception:  # noqa: BLE001 - one broken connection must not stop the server
            log.exception("connection handler failed")
        finally:
            self._links.pop(conn, None)
            link.wake.set()
            link.sender.cancel()
            await self._perform(self.machine.disconnected(conn))

    async def _sender(self, link: _Link) -> None:
        conn = link.conn
        try:
            while not conn.closing:
                payload = conn.next_payload()
                if payload is None:
                    link.wake.clear()
                    await link.wake.wait()
                    continue
                await link.ws.send(payload)
                await self._perform(self.machine.sent(conn, payload))
        except ConnectionClosed:
            pass

    async def _close(self, link: _Link, action: Close) -> None:
        if action.flush:  # the last replies (an error saying why) go out first
            if link.sender is not None:
                await asyncio.wait({link.sender})  # it stops after its message in flight
            try:
                while link.conn.out:
                    payload = link.conn.out[0][0]
                    await link.ws.send(payload)
                    self.machine.sent(link.conn, payload)
            except ConnectionClosed:
                return
        await link.ws.close(action.code, action.reason)

    # -- actions -----------------------------------------------------------------------------------
    async def _perform(self, actions: list[Action]) -> None:
        for a in actions:
            if isinstance(a, Offload):
                try:
                    result = await asyncio.to_thread(a.job)
                except Exception as exc:  # noqa: BLE001 - the machine reports it
                    more = self.machine.offload_done(a, error=exc)
                else:
                    more = self.machine.offload_done(a, result)
                await self._perform(more)
            else:
                self._act(a)

    def _act(self, a: Action) -> None:
        """The actions that need no waiting (also from timers and run threads' callbacks)."""
        if isinstance(a, Transmit):
            link = self._links.get(a.conn)
            if link is not None:
                link.wake.set()
        elif isinstance(a, Close):
            link = self._links.get(a.conn)
            if link is not None:
                link.wake.set()
                self._loop.create_task(self._close(link, a))
        elif isinstance(a, SetTimer):
            old = self._timers.pop(a.key, None)
            if old is not None:
                old.cancel()
            self._timers[a.key] = self._loop.call_later(a.delay, self._fire, a.key)
        elif isinstance(a, CancelTimer):
            old = self._timers.pop(a.key, None)
            if old is not None:
                old.cancel()
        elif isinstance(a, StartRun):
            fut = self._loop.run_in_executor(self.pool, self._run_blocking, a)
            self._runs.add(fut)
            fut.add_done_callback(self._runs.discard)
        elif isinstance(a, CancelRun):
            a.run.cancel.cancel()
        else:
            raise TypeError(f"unknown action {a!r}")

    def _act_all(self, actions: list[Action]) -> None:
        for a in actions:
            if isinstance(a, Offload):  # only messages ask for blocking jobs
                raise TypeError("offload outside a message")
            self._act(a)

    def _fire(self, key: tuple[str, Any]) -> None:
        self._timers.pop(key, None)
        self._act_all(self.machine.timer(key))
        if key[0] == "grace" and key[1] not in self.machine.sessions:
            _malloc.trim()  # a session's engine and cache were just released

    # -- runs (in the pool's threads) --------------------------------------------------------------
    def _run_blocking(self, start: StartRun) -> None:
        run = start.run
        loop = self._loop
        # Progress is coalesced per node while the loop is busy (only the latest fraction is
        # delivered), so a node reporting progress in a tight loop cannot flood the loop.
        pending: dict[str | None, Event] = {}
        lock = threading.Lock()

        def deliver(ev: Event) -> None:
            self._act_all(self.machine.engine_event(run, ev))

        def flush(node: str | None) -> None:
            with lock:
                ev = pending.pop(node, None)
            if ev is not None:
                deliver(ev)

        def on_event(ev: Event) -> None:
            if ev.kind == EventKind.NODE_PROGRESS:
                with lock:
                    first = ev.node not in pending
                    pending[ev.node] = ev
                if first:
                    loop.call_soon_threadsafe(flush, ev.node)
                return
            loop.call_soon_threadsafe(deliver, ev)

        outcome: tuple
        try:
            res = start.engine.run(run.graph, inputs=run.inputs, overrides=run.overrides,
                                   executor=self.executor, on_event=on_event, cancel=run.cancel,
                                   allowed_roots=start.allowed_roots, run_id=run.run_id,
                                   outputs=run.outputs or None)
            if res.cancelled:
                outcome = ("cancelled", res)
            else:
                outcome = ("done", res, encode_result(run, res))
        except GraphError as exc:
            outcome = ("graph_error", exc)
        except Exception as exc:  # noqa: BLE001
            log.error("run %s failed in the server:\n%s", run.run_id, traceback.format_exc())
            outcome = ("error", exc)
        finally:
            run.inputs = {}
        del start
        loop.call_soon_threadsafe(self._done, run, outcome)

    def _done(self, run: RunState, outcome: tuple) -> None:
        self._act_all(self.machine.run_done(run, outcome))


def _response(reply: HttpReply) -> Response:
    return Response(reply.status, reply.reason, Headers(reply.headers), reply.body)


class _Malloc:
    """glibc's allocator, so that memory released with a session goes back to the system.

    Without this the server's resident memory stays at its peak after a load test: glibc
    raises its mmap threshold after the first large block is freed (so later arrays come from
    the heap and thread arenas, which are not returned), and arenas are trimmed only at their
    top. Two calls fix that: ``mallopt(M_MMAP_THRESHOLD, 1 MiB)`` once (blocks of 1 MiB and
    more are mapped, and unmapped when freed) and ``malloc_trim(0)`` when a session is
    released. Elsewhere (macOS, musl) both are no-ops; ``FABFLOW_MALLOC_TUNING=0`` turns
    them off. ``bench/bench_bridge_memory.py``
    measures it."""

    M_MMAP_THRESHOLD = -3

    def __init__(self) -> None:
        self._libc: Any = None
        self._set = False
        if os.environ.get("FABFLOW_MALLOC_TUNING", "1") == "0":  # off (for the benchmark)
            return
        try:
            import ctypes
            import ctypes.util

            name = ctypes.util.find_library("c") or "libc.so.6"
            libc = ctypes.CDLL(name)
            if hasattr(libc, "malloc_trim") and hasattr(libc, "mallopt"):
                self._libc = libc
        except OSError:
            pass

    def large_blocks_mapped(self, threshold: int = 1 << 20) -> None:
        if self._libc is not None and not self._set:
            self._set = bool(self._libc.mallopt(self.M_MMAP_THRESHOLD, threshold))

    def trim(self) -> None:
        if self._libc is not None:
            self._libc.malloc_trim(0)


_malloc = _Malloc()


def _server_name() -> str:
    return f"fabflow/{version('fabflow')} websockets/{websockets.__version__}"


async def run_server(config: ServerConfig, registry: Registry | None = None,
                     ready: Callable[[BridgeServer], None] | None = None) -> None:
    """Start a server and serve until cancelled (the CLI's ``fabflow serve``)."""
    server = BridgeServer(config, registry=registry)
    await server.start()
    if ready is not None:
        ready(server)
    try:
        await server.serve_forever()
    finally:
        await server.close()
