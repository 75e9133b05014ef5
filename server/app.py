"""The WebSocket bridge server: connections, requests, runs off the event loop.

The server knows nothing about geometry: input values are decoded with
``fabflow.engine.types.from_wire`` and outputs encoded with ``to_wire``; everything else is
engine calls (``load_graph``/``parse_graph``, ``Engine.run``, the registry's catalogue).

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
import dataclasses
import hmac
import json
import logging
import threading
import time
import traceback
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import websockets
from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed

from fabflow.engine.paths import PathPolicy
from fabflow.engine.types import jsonable, remap_array_refs

from . import protocol as P
from .session import RunState, Session, payload_size

log = logging.getLogger("fabflow.server")

__all__ = ["ServerConfig", "BridgeServer", "GraphLibrary", "run_server"]

LOOPBACK = ("127.0.0.1", "::1", "localhost")


@dataclasses.dataclass
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = None
    graphs: list[str] = dataclasses.field(default_factory=list)  # folders of offered graphs
    allow_read: list[str] = dataclasses.field(default_factory=list)  # extra readable folders
    allow_inline: bool = False
    allow_remote: bool = False
    max_message_size: int = 256 * 2**20
    executor: str = "process"          # serial | process | dask
    workers: int | None = None         # executor workers
    scheduler: str | None = None       # dask scheduler address
    max_concurrent_runs: int = 4       # runs executing at once, over all sessions
    max_runs_per_session: int = 16     # active (queued + running) runs of one session
    max_active_runs: int = 256         # active runs over all sessions
    session_cache_bytes: int = 512 * 2**20
    grace: float = 30.0                # seconds a detached session waits for its client
    event_log_items: int = 20000       # per session, for replay after reconnect
    event_log_bytes: int = 256 * 2**20
    send_queue_items: int = 10000      # unsent messages of one connection before it is closed
    send_queue_bytes: int = 256 * 2**20
    hello_timeout: float = 10.0
    close_timeout: float = 2.0
    ping_interval: float | None = 20.0


class ConfigError(ValueError):
    pass


def check_config(cfg: ServerConfig) -> list[str]:
    """Raise ConfigError for unsafe settings; return warnings to print."""
    warnings = []
    if cfg.host not in LOOPBACK:
        if not cfg.allow_remote:
            raise ConfigError(
                f"refusing to listen on {cfg.host!r}: the bridge runs graphs for whoever "
                "connects. Use --allow-remote (and --token) to listen beyond this machine.")
        warnings.append(
            f"WARNING: listening on {cfg.host}:{cfg.port}, reachable from other machines. "
            + ("A token is required." if cfg.token else
               "No --token is set: anyone who can reach this port can run graphs."))
    for d in cfg.graphs:
        if not Path(d).is_dir():
            raise ConfigError(f"--graphs {d!r}: not a folder")
    if cfg.max_message_size < 1024:
        raise ConfigError("--max-message-size must be at least 1024 bytes")
    return warnings


# ---------------------------------------------------------------------------------------------
class GraphLibrary:
    """The graph files a server offers, by name (file stem, relative path or declared name)."""

    def __init__(self, roots: list[str], registry: Any, paths: PathPolicy) -> None:
        self.roots = [Path(r).resolve() for r in roots]
        self.registry = registry
        self.paths = paths
        self._cache: dict[Path, tuple[int, Any]] = {}

    def files(self) -> dict[str, Path]:
        out: dict[str, Path] = {}
        for root in self.roots:
            for p in sorted(root.rglob("*")):
                if p.suffix not in (".yaml", ".yml") or not p.is_file():
                    continue
                rel = p.relative_to(root)
                if any(part.startswith(".") for part in rel.parts):
                    continue
                out.setdefault(rel.with_suffix("").as_posix(), p)
        return out

    def load(self, path: Path) -> Any:
        """The validated graph (cached until the file changes); raises GraphError."""
        from fabflow.engine.graph import load_graph

        mtime = path.stat().st_mtime_ns
        hit = self._cache.get(path)
        if hit is not None and hit[0] == mtime:
            if isinstance(hit[1], Exception):
                raise hit[1]
            return hit[1]
        try:
            g = load_graph(path, registry=self.registry, paths=self.paths)
        except Exception as exc:
            self._cache[path] = (mtime, exc)
            raise
        self._cache[path] = (mtime, g)
        return g

    def lookup(self, name: str) -> Path | None:
        files = self.files()
        n = name.replace("\\", "/")
        for cand in (n, n.removesuffix(".yaml").removesuffix(".yml")):
            if cand in files:
                return files[cand]
        stem = Path(n).stem if n.endswith((".yaml", ".yml")) else None
        if stem is not None:  # "graphs/x.yaml" given as a path on the client side
            by_stem = [p for k, p in files.items() if Path(k).name == stem]
            if len(by_stem) == 1:
                return by_stem[0]
        for p in files.values():  # the graph's declared name
            try:
                g = self.load(p)
            except Exception:
                continue
            if g.name == name:
                return p
        return None

    def listing(self) -> list[dict]:
        out = []
        for name, p in self.files().items():
            d: dict = {"name": name, "file": p.name}
            try:
                g = self.load(p)
                d["title"] = str(g.name)
                d["description"] = str(g.description or "")
            except Exception as exc:
                d["error"] = str(exc)[:2000]
            out.append(d)
        return out


# ---------------------------------------------------------------------------------------------
class Connection:
    """One WebSocket: an ordered, bounded outgoing queue and its sender task."""

    def __init__(self, server: BridgeServer, ws: ServerConnection) -> None:
        self.server = server
        self.ws = ws
        self.session: Session | None = None
        self.out: collections.deque = collections.deque()
        self.out_bytes = 0
        self.live_items = 0
        self.live_bytes = 0
        self.wake = asyncio.Event()
        self.closing = False

    def push(self, payload: str | bytes | list, replay: bool = False) -> None:
        """Queue a payload. Replayed events (already bounded by the session log) do not count
        against the slow-client limits; live ones do."""
        if self.closing:
            return
        n = _size(payload)
        self.out.append((payload, n, replay))
        self.out_bytes += n
        if not replay:
            self.live_items += 1
            self.live_bytes += n
            cfg = self.server.config
            head = self.out[0]
            in_flight = head[1] if not head[2] else 0
            if (self.live_items > cfg.send_queue_items
                    or self.live_bytes - in_flight > cfg.send_queue_bytes):
                self.too_slow()
                return
        self.wake.set()

    def reply(self, msg: dict) -> None:
        self.push(P.encode_message(msg))

    def too_slow(self) -> None:
        log.warning("closing a connection that does not read its events (%d unsent, %d bytes)",
                    len(self.out), self.out_bytes)
        self.closing = True
        self.out.clear()
        self.out_bytes = self.live_bytes = self.live_items = 0
        if self.session is not None:
            self.session.detach(self)
        asyncio.get_running_loop().create_task(self.ws.close(
            P.CloseCode.SLOW_CLIENT, "slow_client: events not read; reconnect with the session "
            "id to get the ones still in the log"))

    async def sender(self) -> None:
        try:
            while not self.closing:
                if not self.out:
                    self.wake.clear()
                    await self.wake.wait()
                    continue
                payload, n, replay = self.out[0]
                await self.ws.send(payload)
                if self.out and self.out[0][0] is payload:
                    self.out.popleft()
                    self.out_bytes -= n
                    if not replay:
                        self.live_items -= 1
                        self.live_bytes -= n
        except ConnectionClosed:
            pass


_size = payload_size


# ---------------------------------------------------------------------------------------------
class BridgeServer:
    def __init__(self, config: ServerConfig | None = None, registry: Any = None,
                 engine_factory: Callable[[], Any] | None = None, executor: Any = None) -> None:
        self.config = config or ServerConfig()
        if registry is None:
            from fabflow.engine.registry import default_registry

            registry = default_registry()
        self.registry = registry
        self._engine_factory = engine_factory
        self._executor = executor
        self._own_executor = executor is None
        self.paths = PathPolicy.within([*self.config.graphs, *self.config.allow_read])
        self.graphs = GraphLibrary(self.config.graphs, registry, self.paths)
        self.sessions: dict[str, Session] = {}
        self.connections: set[Connection] = set()
        self.run_slots: asyncio.Semaphore | None = None
        self.pool = concurrent.futures.ThreadPoolExecutor(
            max_workers=max(1, self.config.max_concurrent_runs), thread_name_prefix="fabflow-run")
        self._server: Any = None
        self.port: int | None = None
        self.stats = collections.Counter()

    # -- lifecycle -------------------------------------------------------------------------------
    def make_engine(self) -> Any:
        if self._engine_factory is not None:
            return self._engine_factory()
        from fabflow.engine.run import Engine

        return Engine(registry=self.registry, cache_bytes=self.config.session_cache_bytes)

    @property
    def executor(self) -> Any:
        if self._executor is None:
            from fabflow.engine.executors import make_executor

            c = self.config
            self._executor = make_executor(c.executor, c.workers, c.scheduler)
        return self._executor

    async def start(self) -> BridgeServer:
        c = self.config
        self.run_slots = asyncio.Semaphore(max(1, c.max_concurrent_runs))
        _ = self.executor  # start worker processes before the first run
        self._server = await serve(
            self._handler, c.host, c.port, max_size=c.max_message_size,
            close_timeout=c.close_timeout, ping_interval=c.ping_interval,
            max_queue=64, compression=None, logger=logging.getLogger("fabflow.server.ws"))
        sock = next(iter(self._server.sockets))
        self.port = sock.getsockname()[1]
        log.info("fabflow bridge on ws://%s:%s", c.host, self.port)
        return self

    @property
    def url(self) -> str:
        host = self.config.host
        host = f"[{host}]" if ":" in host else host
        return f"ws://{host}:{self.port}"

    async def serve_forever(self) -> None:
        await self._server.serve_forever()

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            for conn in list(self.connections):
                conn.closing = True
            await self._server.wait_closed()
        for s in list(self.sessions.values()):
            s.close("server shutting down")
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

    async def __aexit__(self, *exc: Any) -> None:
        await self.close()

    # -- connection ------------------------------------------------------------------------------
    async def _handler(self, ws: ServerConnection) -> None:
        conn = Connection(self, ws)
        self.connections.add(conn)
        sender: asyncio.Task | None = None
        try:
            if not await self._handshake(conn):
                return
            sender = asyncio.create_task(conn.sender())
            async for payload in ws:
                if conn.closing:
                    break
                await self._dispatch(conn, payload)
        except ConnectionClosed:
            pass
        except Exception:  # noqa: BLE001 - one broken connection must not stop the server
            log.exception("connection handler failed")
        finally:
            self.connections.discard(conn)
            conn.closing = True
            conn.wake.set()
            if sender is not None:
                sender.cancel()
            if conn.session is not None:
                conn.session.detach(conn)

    async def _send_direct(self, ws: ServerConnection, msg: dict) -> None:
        await ws.send(P.encode_message(msg))

    async def _other_major(self, ws: ServerConnection, payload: Any) -> bool:
        """A hello of another major version (whatever else it contains): say so, close."""
        try:
            obj, _ = P.decode_frame(payload, self.config.max_message_size)
        except P.ProtocolError:
            return False
        if not isinstance(obj, dict) or obj.get("type") != "hello":
            return False
        v = P.parse_version(obj.get("version"))
        if v is None or v[0] == P.PROTOCOL_MAJOR:
            return False
        re_id = obj.get("id") if isinstance(obj.get("id"), (str, int)) else None
        await self._send_direct(ws, P.error_message(
            P.ErrorCode.VERSION_MISMATCH,
            f"this server speaks protocol {P.PROTOCOL_VERSION} (major {P.PROTOCOL_MAJOR}); "
            f"the client speaks {obj['version']}", "/version", re_id,
            {"server_version": P.PROTOCOL_VERSION}))
        await ws.close(P.CloseCode.VERSION_MISMATCH, "protocol version mismatch")
        return True

    async def _handshake(self, conn: Connection) -> bool:
        c = self.config
        ws = conn.ws
        deadline = time.monotonic() + c.hello_timeout
        while True:
            try:
                payload = await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic()))
            except TimeoutError:
                await ws.close(P.CloseCode.HELLO_TIMEOUT, "no hello received in time")
                return False
            if await self._other_major(ws, payload):
                return False
            try:
                msg = P.parse_message(payload, c.max_message_size)
            except P.ProtocolError as exc:
                self.stats["errors"] += 1
                await self._send_direct(ws, exc.to_message())
                continue
            if msg.type != "hello":
                await self._send_direct(ws, P.error_message(
                    P.ErrorCode.HELLO_REQUIRED, "the first message must be a hello "
                    f"({{\"type\": \"hello\", \"version\": \"{P.PROTOCOL_VERSION}\"}})",
                    "/type", msg.id))
                continue
            break
        d = msg.data
        if c.token is not None:
            given = d.get("token")
            ok = isinstance(given, str) and hmac.compare_digest(
                given.encode("utf-8", "surrogatepass"), c.token.encode("utf-8", "surrogatepass"))
            if not ok:
                self.stats["unauthorized"] += 1
                await self._send_direct(ws, P.error_message(
                    P.ErrorCode.UNAUTHORIZED,
                    "missing token" if given is None else "wrong token", "/token", msg.id))
                await ws.close(P.CloseCode.UNAUTHORIZED, "unauthorized")
                return False
        # session: resume or new
        resumed = False
        replay: list = []
        lost = 0
        sid = d.get("session")
        sess = self.sessions.get(sid) if isinstance(sid, str) else None
        if sess is not None and not sess.closed:
            if sess.conn is not None and sess.conn is not conn:  # taken over
                old = sess.conn
                sess.detach(old)
                old.closing = True
                asyncio.get_running_loop().create_task(
                    old.ws.close(1000, "session resumed by another connection"))
            replay, lost = sess.log.since(int(d.get("last_seq", 0)))
            resumed = True
        else:
            sess = Session(self)
            self.sessions[sess.id] = sess
        conn.session = sess
        sess.attach(conn)
        caps = ["binary_frames", "json_arrays", "resume", "cancel"]
        if c.allow_inline:
            caps.append("inline_yaml")
        hello = {"type": "hello", "version": P.PROTOCOL_VERSION, "server": _server_name(),
                 "capabilities": caps, "session": sess.id, "resumed": resumed,
                 "replayed": len(replay), "lost": lost, "last_seq": sess.log.last_seq,
                 "max_message_size": c.max_message_size, "allow_inline": c.allow_inline,
                 "grace_seconds": c.grace}
        if msg.id is not None:
            hello["re"] = msg.id
        conn.reply(hello)
        for e in replay:
            conn.push(e.payload, replay=True)
        return True

    async def _dispatch(self, conn: Connection, payload: str | bytes) -> None:
        c = self.config
        try:
            if len(payload) > (1 << 20):  # big JSON: parse off the loop
                msg = await asyncio.to_thread(P.parse_message, payload, c.max_message_size)
            else:
                msg = P.parse_message(payload, c.max_message_size)
            handler = self._handlers.get(msg.type)
            if handler is None:
                raise P.ProtocolError(P.ErrorCode.BAD_MESSAGE,
                                      "hello was already exchanged on this connection",
                                      "/type", msg.id)
            await handler(self, conn, msg)
        except P.ProtocolError as exc:
            self.stats["errors"] += 1
            conn.reply(exc.to_message())
        except Exception as exc:  # noqa: BLE001
            self.stats["internal"] += 1
            log.error("internal error handling a message:\n%s", traceback.format_exc())
            conn.reply(P.error_message(P.ErrorCode.INTERNAL,
                                       f"internal server error: {type(exc).__name__}: {exc}"))

    # -- requests --------------------------------------------------------------------------------
    @staticmethod
    def _re(msg: P.Message, out: dict) -> dict:
        if msg.id is not None:
            out["re"] = msg.id
        return out

    async def _list_graphs(self, conn: Connection, msg: P.Message) -> None:
        listing = await asyncio.to_thread(self.graphs.listing)
        conn.reply(self._re(msg, {"type": "graphs", "graphs": listing}))

    async def _describe_graph(self, conn: Connection, msg: P.Message) -> None:
        name = msg.data["graph"]
        g = await asyncio.to_thread(self._load_named, name, msg.id, "/graph")
        desc = jsonable(g.describe(), "null")
        conn.reply(self._re(msg, {"type": "graph", "name": name, "graph": desc}))

    async def _list_nodes(self, conn: Connection, msg: P.Message) -> None:
        cat = jsonable(self.registry.catalogue(), "null")
        conn.reply(self._re(msg, {"type": "nodes", "nodes": cat}))

    async def _ping(self, conn: Connection, msg: P.Message) -> None:
        out = {"type": "pong", "time": time.time()}
        if "data" in msg.data:
            out["data"] = msg.data["data"]
        conn.reply(self._re(msg, out))

    async def _cancel(self, conn: Connection, msg: P.Message) -> None:
        rid = msg.data["run_id"]
        run = conn.session.runs.get(rid)
        if run is None:
            raise P.ProtocolError(P.ErrorCode.UNKNOWN_RUN,
                                  f"no active run {rid!r} in this session (finished, or never "
                                  "started)", "/run_id", msg.id)
        run.cancel_reason = run.cancel_reason or "cancelled by the client"
        run.cancel.cancel()
        conn.reply(self._re(msg, {"type": "ack", "of": "cancel", "run_id": rid}))

    def _load_named(self, name: str, re_id: Any, path: str) -> Any:
        from fabflow.engine.graph import GraphError

        p = self.graphs.lookup(name)
        if p is None:
            names = sorted(self.graphs.files())
            raise P.ProtocolError(P.ErrorCode.UNKNOWN_GRAPH,
                                  f"no graph {name!r} on this server (offered: "
                                  f"{', '.join(names[:50]) or 'none'})", path, re_id)
        try:
            return self.graphs.load(p)
        except GraphError as exc:
            raise _graph_error(exc, re_id, path) from None

    async def _run(self, conn: Connection, msg: P.Message) -> None:
        sess = conn.session
        d = msg.data
        run_id = d.get("run_id") or uuid.uuid4().hex[:16]
        if run_id in sess.runs or run_id in sess.recent_run_ids:
            raise P.ProtocolError(P.ErrorCode.DUPLICATE_RUN_ID,
                                  f"run id {run_id!r} was already used in this session",
                                  "/run_id", msg.id)
        if len(sess.runs) >= self.config.max_runs_per_session:
            raise P.ProtocolError(P.ErrorCode.TOO_MANY_RUNS,
                                  f"this session already has {len(sess.runs)} active runs "
                                  f"(limit {self.config.max_runs_per_session})", None, msg.id)
        active = sum(len(x.runs) for x in self.sessions.values())
        if active >= self.config.max_active_runs:
            raise P.ProtocolError(P.ErrorCode.TOO_MANY_RUNS,
                                  f"the server has {active} active runs (limit "
                                  f"{self.config.max_active_runs}); try again later", None,
                                  msg.id)
        if "yaml" in d and not self.config.allow_inline:
            raise P.ProtocolError(P.ErrorCode.INLINE_NOT_ALLOWED,
                                  "this server does not run inline graphs (start it with "
                                  "--allow-inline); run a graph by name instead", "/yaml",
                                  msg.id)
        graph, inputs, name = await asyncio.to_thread(self._prepare, msg)
        if run_id in sess.runs or run_id in sess.recent_run_ids:  # raced while preparing
            raise P.ProtocolError(P.ErrorCode.DUPLICATE_RUN_ID,
                                  f"run id {run_id!r} was already used in this session",
                                  "/run_id", msg.id)
        sess.remember_run_id(run_id)
        run = RunState(run_id, name, graph, inputs, d.get("overrides") or {},
                       d.get("outputs"), d.get("array_encoding", "binary"),
                       _cancel_token())
        sess.runs[run_id] = run
        queued = sess.run_lock.locked() or (self.run_slots is not None
                                            and self.run_slots.locked())
        sess.emit(self._re(msg, {"type": "accepted", "run_id": run_id, "graph": name,
                                 "queued": queued}))
        run.task = asyncio.get_running_loop().create_task(self._execute(sess, run, msg.id))

    def _prepare(self, msg: P.Message) -> tuple[Any, dict, str]:
        """Load the graph and decode the inputs (in a thread). Raises ProtocolError."""
        from fabflow.engine.graph import GraphError, parse_graph
        from fabflow.engine.types import TYPE_REGISTRY, from_wire

        d = msg.data
        if "yaml" in d:
            text = d["yaml"]
            self._check_inline(text, msg.id)
            try:
                graph = parse_graph(text, source="<inline>",
                                    base_dir=self.graphs.roots[0] if self.graphs.roots else None,
                                    registry=self.registry, paths=self.paths)
            except GraphError as exc:
                raise _graph_error(exc, msg.id, "/yaml") from None
            except RecursionError:
                raise P.ProtocolError(P.ErrorCode.GRAPH_INVALID, "inline graph nested too "
                                      "deeply", "/yaml", msg.id) from None
            name = str(graph.name)
        else:
            name = d["graph"]
            graph = self._load_named(name, msg.id, "/graph")
        known = graph.inputs
        arrays = list(msg.arrays)
        inputs: dict[str, Any] = {}
        for iname, header in (d.get("inputs") or {}).items():
            path = f"/inputs/{iname}"
            if iname not in known:
                raise P.ProtocolError(P.ErrorCode.BAD_INPUT,
                                      f"graph {name!r} has no input {iname!r} (inputs: "
                                      f"{', '.join(known) or 'none'})", path, msg.id)
            h = P.inline_arrays(header, arrays, path)
            try:
                value = from_wire(h, arrays)
            except Exception as exc:  # noqa: BLE001 - any decoding failure is the client's
                raise P.ProtocolError(P.ErrorCode.BAD_INPUT,
                                      f"input {iname!r} cannot be decoded: "
                                      f"{type(exc).__name__}: {P._short(exc)}", path,
                                      msg.id) from None
            tname = getattr(known[iname], "type", "Any")
            cls = TYPE_REGISTRY.get(tname)
            if cls is not None and not isinstance(value, cls):
                raise P.ProtocolError(P.ErrorCode.BAD_INPUT,
                                      f"input {iname!r} must be a {tname}, got "
                                      f"{type(value).__name__}", path, msg.id)
            inputs[iname] = value
        for i, o in enumerate(d.get("outputs") or []):
            if o not in graph.outputs:
                raise P.ProtocolError(P.ErrorCode.INVALID_FIELD,
                                      f"graph {name!r} has no output {o!r} (outputs: "
                                      f"{', '.join(graph.outputs)})", f"/outputs/{i}", msg.id)
        return graph, inputs, name

    def _check_inline(self, text: str, re_id: Any) -> None:
        """Inline graphs: bounded nesting, no YAML aliases (which files they may include and
        read is the engine's :class:`PathPolicy`, given to ``parse_graph``)."""
        import yaml

        depth = deepest = 0
        for ch in text:  # cheap guard before any YAML parsing (which is slow when deep)
            if ch in "[{":
                depth += 1
                deepest = max(deepest, depth)
            elif ch in "]}":
                depth -= 1
        indent = max((len(ln) - len(ln.lstrip(" ")) for ln in text.splitlines()), default=0)
        if deepest > _MAX_INLINE_DEPTH or indent > 4 * _MAX_INLINE_DEPTH:
            raise P.ProtocolError(P.ErrorCode.GRAPH_INVALID,
                                  "inline graph nested too deeply", "/yaml", re_id)
        try:
            yaml.load(text, Loader=_NoAliasLoader)  # noqa: S506 - a SafeLoader
        except _AliasFound as exc:  # "billion laughs": refuse aliases
            raise P.ProtocolError(P.ErrorCode.GRAPH_INVALID,
                                  f"inline graphs may not use YAML aliases ({exc}); write the "
                                  "values out", "/yaml", re_id) from None
        except (yaml.YAMLError, RecursionError):
            return  # the engine's parser reports it with line and column

    async def _execute(self, sess: Session, run: RunState, re_id: Any) -> None:
        loop = asyncio.get_running_loop()
        t0 = time.perf_counter()
        outcome: tuple = ("cancelled", None)
        try:
            async with sess.run_lock:
                async with self.run_slots:
                    if not run.cancel.cancelled and not sess.closed:
                        engine = sess.engine
                        outcome = await loop.run_in_executor(
                            self.pool, self._run_blocking, engine, sess, run, loop)
                        del engine
        except Exception as exc:  # noqa: BLE001
            log.error("run %s failed in the server:\n%s", run.run_id, traceback.format_exc())
            outcome = ("error", exc)
        finally:
            sess.runs.pop(run.run_id, None)
        self._finish(sess, run, outcome, re_id, time.perf_counter() - t0)

    def _run_blocking(self, engine: Any, sess: Session, run: RunState,
                      loop: asyncio.AbstractEventLoop) -> tuple:
        from fabflow.engine.graph import GraphError

        # Progress is coalesced per node while the loop is busy (only the latest fraction is
        # delivered), so a node reporting progress in a tight loop cannot flood the loop.
        pending: dict = {}
        lock = threading.Lock()

        def flush(node: Any) -> None:
            with lock:
                ev = pending.pop(node, None)
            if ev is not None:
                sess.event_from_engine(run, ev)

        def on_event(ev: Any) -> None:
            if getattr(ev, "kind", None) == "node_progress":
                with lock:
                    first = ev.node not in pending
                    pending[ev.node] = ev
                if first:
                    loop.call_soon_threadsafe(flush, ev.node)
                return
            loop.call_soon_threadsafe(sess.event_from_engine, run, ev)

        try:
            res = engine.run(run.graph, inputs=run.inputs, overrides=run.overrides,
                             executor=self.executor, on_event=on_event, cancel=run.cancel,
                             run_id=run.run_id,
                             outputs=run.outputs or None)
        except GraphError as exc:
            return ("graph_error", exc)
        except Exception as exc:  # noqa: BLE001
            log.error("engine.run raised:\n%s", traceback.format_exc())
            return ("error", exc)
        finally:
            run.inputs = {}
        if res.cancelled:
            return ("cancelled", res)
        return ("done", res, self._encode_result(run, res))

    def _encode_result(self, run: RunState, res: Any) -> tuple:
        """Outputs through the wire codecs (in the run thread: big arrays, big JSON)."""
        names = run.outputs or list(run.graph.outputs)
        values = {}
        missing = []
        problems = []
        for n in names:
            if n in res.outputs:
                values[n] = res.outputs[n]
            else:
                missing.append(n)
        wire: dict = {}
        arrays: list = []
        for n, v in values.items():
            try:
                w, a = P.pack_values({n: v}, run.array_encoding)
            except Exception as exc:  # noqa: BLE001 - e.g. a value without a wire codec
                missing.append(n)
                problems.append(f"output {n!r} cannot be sent: {type(exc).__name__}: {exc}")
                continue
            if a:
                base = len(arrays)
                w = remap_array_refs(w, lambda r, base=base: {**r, "$array": r["$array"] + base})
                arrays.extend(a)
            wire.update(w)
        msg = {"type": "result", "run_id": run.run_id, "outputs": wire, "missing": missing,
               "array_encoding": run.array_encoding}
        if arrays:
            return msg, arrays, None, problems
        body = json.dumps(msg, separators=(",", ":"))  # without seq/time: added on the loop
        return msg, None, body, problems

    def _finish(self, sess: Session, run: RunState, outcome: tuple, re_id: Any,
                seconds: float) -> None:
        kind = outcome[0]
        base = {"run_id": run.run_id}
        if kind == "done":
            res, (msg, arrays, body, problems) = outcome[1], outcome[2]
            for p in problems:
                sess.emit({"type": "warning", "run_id": run.run_id, "node": None, "message": p})
            if arrays:
                sess.emit(msg, arrays=arrays)
            else:
                sess.emit_json_body(body)
            sess.emit({"type": "run_finished", **base, "ok": bool(res.ok), "cancelled": False,
                       "seconds": float(res.seconds), **_status(res)})
            self.stats["runs_ok" if res.ok else "runs_failed"] += 1
        elif kind == "cancelled":
            res = outcome[1]
            sess.emit({"type": "cancelled", **base,
                       "reason": run.cancel_reason or "cancelled"})
            extra = _status(res) if res is not None else {}
            sess.emit({"type": "run_finished", **base, "ok": False, "cancelled": True,
                       "seconds": float(seconds), **extra})
            self.stats["runs_cancelled"] += 1
        else:
            exc = outcome[1]
            if kind == "graph_error":
                err = _graph_error(exc, re_id, "/overrides")
                if sess.conn is not None:
                    sess.conn.reply(err.to_message(run_id=run.run_id))
                text = err.message
            else:
                text = f"{type(exc).__name__}: {exc}"
            sess.emit({"type": "run_finished", **base, "ok": False, "cancelled": False,
                       "seconds": float(seconds), "error": text})
            self.stats["runs_error"] += 1

    _handlers: dict = {}


BridgeServer._handlers = {
    "list_graphs": BridgeServer._list_graphs,
    "describe_graph": BridgeServer._describe_graph,
    "list_nodes": BridgeServer._list_nodes,
    "ping": BridgeServer._ping,
    "cancel": BridgeServer._cancel,
    "run": BridgeServer._run,
}


_MAX_INLINE_DEPTH = 64


class _AliasFound(Exception):
    pass


def _no_alias_loader() -> type:
    import yaml

    class Loader(yaml.SafeLoader):
        def compose_node(self, parent: Any, index: Any) -> Any:
            if self.check_event(yaml.AliasEvent):
                ev = self.peek_event()
                raise _AliasFound(f"line {ev.start_mark.line + 1}")
            return super().compose_node(parent, index)

    return Loader


_NoAliasLoader = _no_alias_loader()


def _cancel_token() -> Any:
    from fabflow.engine.run import CancelToken

    return CancelToken()


def _status(res: Any) -> dict:
    nodes = {}
    counts: collections.Counter = collections.Counter()
    for nid, st in (getattr(res, "status", None) or {}).items():
        state = str(getattr(st, "state", "unknown"))
        counts[state] += 1
        secs = getattr(st, "seconds", None)
        err = getattr(st, "error", None)
        nodes[str(nid)] = {"state": state, "cached": bool(getattr(st, "cached", False)),
                           "seconds": float(secs) if isinstance(secs, (int, float)) else None,
                           "error": None if err is None else str(err)}
    return {"nodes": nodes, "counts": dict(counts)}


def _graph_error(exc: Any, re_id: Any, path: str) -> P.ProtocolError:
    problems = [p.to_dict() if hasattr(p, "to_dict") else {"message": str(p)}
                for p in getattr(exc, "problems", [])]
    first = problems[0] if problems else {}
    p = path
    name = first.get("name")
    if path == "/overrides" and name:
        p = f"/overrides/{name}"
    return P.ProtocolError(P.ErrorCode.GRAPH_INVALID, str(exc)[:4000], p, re_id,
                           {"problems": jsonable(problems, "null")})


def _server_name() -> str:
    try:
        from fabflow import __version__
    except ImportError:  # pragma: no cover
        __version__ = "?"
    return f"fabflow/{__version__} websockets/{websockets.__version__}"


async def run_server(config: ServerConfig, registry: Any = None,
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
