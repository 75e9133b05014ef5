"""The bridge's session logic as a sans-I/O state machine (protocol v1, docs/protocol.md).

Like the websockets library's split of protocol and connection, :class:`Bridge` holds every
decision of the server and performs none of its I/O: it takes events in, as plain method calls
(a connection opened, a message received, a message sent, a timer fired, an engine event, a run
done, a blocking job done) and answers each with a list of :class:`Action` for the caller to
perform (transmit a connection's queued messages, close it, start or cancel a run, set or cancel
a timer, run a blocking job off the event loop). No asyncio, no sockets, no threads: the tests
drive it directly, and :mod:`fabflow.server.app` adapts it to websockets and a thread pool.

Outgoing messages wait in each :class:`Conn`'s queue; the adapter sends the head
(:meth:`Conn.next_payload`) and reports it sent (:meth:`Bridge.sent`), which is what bounds a
slow client (backpressure). Blocking jobs (loading graph files, decoding inputs, parsing big
messages) come out as :class:`Offload`; the adapter runs them and reports back with
:meth:`Bridge.offload_done` before it feeds the connection's next message, so one connection's
messages are handled in order.
"""

from __future__ import annotations

import collections
import dataclasses
import hmac
import itertools
import json
import logging
import time
import traceback
import uuid
from collections.abc import Callable
from typing import Any

from fabflow.engine.graph import Graph, GraphError, parse_graph, with_outputs
from fabflow.engine.node import ParamSpec
from fabflow.engine.paths import PathPolicy
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine, Event, EventKind, RunResult
from fabflow.engine.types import TYPE_REGISTRY, from_wire, jsonable, remap_array_refs

from . import protocol as P
from .graph_edit import EditError, model_to_yaml
from .library import GraphLibrary
from .session import RunState, Session, payload_size

log = logging.getLogger("fabflow.server")

__all__ = ["ServerConfig", "Bridge", "Conn", "Action", "Transmit", "Close", "StartRun",
           "CancelRun", "SetTimer", "CancelTimer", "Offload", "encode_result"]


@dataclasses.dataclass
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = None
    graphs: list[str] = dataclasses.field(default_factory=list)  # folders of offered graphs
    allow_read: list[str] = dataclasses.field(default_factory=list)  # extra readable folders
    allow_inline: bool = False
    allow_edit: bool = False           # the editor may save graphs and run edited ones
    allow_remote: bool = False
    static_root: str | None = None     # the HTTP side's files (None: the package's static/)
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


# A message as sent: text, one binary frame, or the parts of a fragmented binary message.
Payload = str | bytes | list

# ---------------------------------------------------------------------------------------------
# actions
class Action:
    """Something the machine asks its adapter to do."""


@dataclasses.dataclass(eq=False)
class Transmit(Action):
    """``conn`` has queued messages: send them (head first, :meth:`Bridge.sent` after each)."""
    conn: Conn


@dataclasses.dataclass(eq=False)
class Close(Action):
    """Close ``conn``'s socket; with ``flush``, after its queued messages went out."""
    conn: Conn
    code: int
    reason: str
    flush: bool = True


@dataclasses.dataclass(eq=False)
class StartRun(Action):
    """Run ``run`` on ``engine`` off the event loop; report with :meth:`Bridge.run_done`
    (its events with :meth:`Bridge.engine_event`)."""
    run: RunState
    engine: Engine
    allowed_roots: tuple[str, ...] | None


@dataclasses.dataclass(eq=False)
class CancelRun(Action):
    """Cancel a started run (its engine stops at the next cancellation point)."""
    run: RunState


@dataclasses.dataclass(eq=False)
class SetTimer(Action):
    """Call :meth:`Bridge.timer` with ``key`` after ``delay`` seconds (replacing any timer of
    that key)."""
    key: tuple[str, Any]
    delay: float


@dataclasses.dataclass(eq=False)
class CancelTimer(Action):
    key: tuple[str, Any]


@dataclasses.dataclass(eq=False)
class Offload(Action):
    """Run ``job()`` off the event loop, then report with :meth:`Bridge.offload_done` before
    feeding ``conn`` its next message."""
    conn: Conn
    job: Callable[[], Any]
    then: Callable[[Any], None]
    re_id: Any = None


# ---------------------------------------------------------------------------------------------
class Conn:
    """One client connection: handshake phase, its session, an ordered, bounded send queue."""

    _ids = itertools.count(1)

    def __init__(self) -> None:
        self.id = next(self._ids)
        self.session: Session | None = None
        self.hello_done = False
        self.closing = False
        self.out: collections.deque[tuple[Payload, int, bool]] = collections.deque()
        self.out_bytes = 0
        self.live_items = 0
        self.live_bytes = 0

    def next_payload(self) -> Payload | None:
        """The next payload to send (it stays queued until reported sent)."""
        if self.closing or not self.out:
            return None
        return self.out[0][0]

    def __repr__(self) -> str:
        return f"<Conn {self.id}>"


_FORWARDED = {EventKind.RUN_STARTED, EventKind.NODE_STARTED, EventKind.NODE_PROGRESS,
              EventKind.NODE_FINISHED, EventKind.NODE_FAILED, EventKind.NODE_SKIPPED,
              EventKind.WARNING}
_BIG_MESSAGE = 1 << 20  # bytes: parsed off the event loop


class Bridge:
    """Every session and connection of a server, and what happens to them."""

    def __init__(self, config: ServerConfig, registry: Registry,
                 engine_factory: Callable[[], Engine] | None = None,
                 server_name: str = "fabflow", clock: Callable[[], float] = time.time,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self.config = config
        self.registry = registry
        self.engine_factory = engine_factory or self._default_engine
        self.server_name = server_name
        self.clock = clock
        self.monotonic = monotonic
        self.paths = PathPolicy.within([*config.graphs, *config.allow_read])
        self.graphs = GraphLibrary(config.graphs, registry, self.paths)
        self.sessions: dict[str, Session] = {}
        self.conns: set[Conn] = set()
        self.waiting: collections.deque[tuple[Session, RunState]] = collections.deque()
        self.owner: dict[RunState, Session] = {}  # active runs' sessions
        self.running = 0
        self.stats: collections.Counter = collections.Counter()
        self._actions: list[Action] = []
        self._dirty: dict[Conn, None] = {}

    def _default_engine(self) -> Engine:
        return Engine(registry=self.registry, cache_bytes=self.config.session_cache_bytes)

    # -- entry points: each returns the actions to perform ---------------------------------------
    def connect(self) -> tuple[Conn, list[Action]]:
        """A new connection: it has ``hello_timeout`` seconds to say hello."""
        conn = Conn()
        self.conns.add(conn)
        self._do(SetTimer(("hello", conn), self.config.hello_timeout))
        return conn, self._take()

    def receive(self, conn: Conn, payload: str | bytes) -> list[Action]:
        """A message from the client (text or binary frame)."""
        if conn.closing or conn not in self.conns:
            return []
        self._guard(conn, None, self._handshake if not conn.hello_done else self._dispatch,
                    conn, payload)
        return self._take()

    def sent(self, conn: Conn, payload: Payload) -> list[Action]:
        """The adapter sent ``payload`` (the head of ``conn``'s queue)."""
        if conn.out and conn.out[0][0] is payload:
            _, n, replay = conn.out.popleft()
            conn.out_bytes -= n
            if not replay:
                conn.live_items -= 1
                conn.live_bytes -= n
        return self._take()

    def disconnected(self, conn: Conn) -> list[Action]:
        """The socket is gone (closed by either side)."""
        self.conns.discard(conn)
        conn.closing = True
        conn.out.clear()
        self._do(CancelTimer(("hello", conn)))
        if conn.session is not None:
            self._detach(conn.session, conn)
        return self._take()

    def timer(self, key: tuple[str, Any]) -> list[Action]:
        """A timer set by :class:`SetTimer` fired: ``("hello", conn)`` or ``("grace", id)``."""
        kind, what = key
        if kind == "hello" and what in self.conns and not what.hello_done:
            what.closing = True
            self._do(Close(what, P.CloseCode.HELLO_TIMEOUT, "no hello received in time",
                           flush=False))
        elif kind == "grace":
            sess = self.sessions.get(what)
            if sess is not None and sess.conn is None:
                self.close_session(sess, "client gone")
        return self._take()

    def offload_done(self, action: Offload, result: Any = None,
                     error: BaseException | None = None) -> list[Action]:
        """A blocking job finished (``error`` when it raised)."""
        if error is not None:
            self._failed(action.conn, action.re_id, error)
        else:
            self._guard(action.conn, action.re_id, action.then, result)
        return self._take()

    def engine_event(self, run: RunState, ev: Event) -> list[Action]:
        """An event of a started run (from the engine)."""
        sess = self.owner.get(run)
        if sess is not None:
            msg = _event_message(run, ev)
            if msg is not None:
                self._emit(sess, msg)
        return self._take()

    def run_done(self, run: RunState, outcome: tuple) -> list[Action]:
        """A started run ended: ``("done", result, encoded)``, ``("cancelled", result)``,
        ``("graph_error", exc)`` or ``("error", exc)``."""
        self.running -= 1
        sess = self.owner.pop(run, None)
        if sess is not None:
            sess.busy = False
            sess.runs.pop(run.run_id, None)
            self._finish(sess, run, outcome)
        self._schedule()
        return self._take()

    def shutdown(self) -> list[Action]:
        """The server stops: every session closes (its runs are cancelled)."""
        for sess in list(self.sessions.values()):
            self.close_session(sess, "server shutting down")
        return self._take()

    # -- sessions --------------------------------------------------------------------------------
    def close_session(self, sess: Session, reason: str = "session closed") -> None:
        """Cancel every run and release the engine (cache), the log and the runs."""
        if sess.closed:
            return
        sess.closed = True
        self._do(CancelTimer(("grace", sess.id)))
        for r in list(sess.runs.values()):
            r.cancel_reason = reason
            self._cancel(sess, r)
        self.sessions.pop(sess.id, None)
        sess.log.clear()
        sess.engine = None  # the run threads drop their references as they end
        log.info("session %s closed: %s", sess.id[:8], reason)
        self._schedule()

    def _detach(self, sess: Session, conn: Conn) -> None:
        if sess.conn is not conn:
            return
        sess.conn = None
        if not sess.closed:
            self._do(SetTimer(("grace", sess.id), max(0.0, self.config.grace)))

    # -- output ----------------------------------------------------------------------------------
    def _do(self, action: Action) -> None:
        self._actions.append(action)

    def _take(self) -> list[Action]:
        out = self._actions + [Transmit(c) for c in self._dirty if not c.closing]
        self._actions = []
        self._dirty = {}
        return out

    def _push(self, conn: Conn, payload: Payload, replay: bool = False) -> None:
        """Queue a payload. Replayed events (already bounded by the session log) do not count
        against the slow-client limits; live ones do."""
        if conn.closing:
            return
        n = payload_size(payload)
        conn.out.append((payload, n, replay))
        conn.out_bytes += n
        if not replay:
            conn.live_items += 1
            conn.live_bytes += n
            cfg = self.config
            head = conn.out[0]
            in_flight = head[1] if not head[2] else 0
            if (conn.live_items > cfg.send_queue_items
                    or conn.live_bytes - in_flight > cfg.send_queue_bytes):
                self._too_slow(conn)
                return
        self._dirty[conn] = None

    def _reply(self, conn: Conn, msg: dict) -> None:
        self._push(conn, P.encode_message(msg))

    def _too_slow(self, conn: Conn) -> None:
        log.warning("closing a connection that does not read its events (%d unsent, %d bytes)",
                    len(conn.out), conn.out_bytes)
        conn.closing = True
        conn.out.clear()
        conn.out_bytes = conn.live_bytes = conn.live_items = 0
        if conn.session is not None:
            self._detach(conn.session, conn)
        self._do(Close(conn, P.CloseCode.SLOW_CLIENT, "slow_client: events not read; reconnect "
                       "with the session id to get the ones still in the log", flush=False))

    def _emit(self, sess: Session, msg: dict, arrays: list | None = None) -> None:
        """Sequence an event, keep it in the log, hand it to the live connection (if any)."""
        if sess.closed:
            return
        msg["seq"] = sess.log.last_seq + 1
        msg.setdefault("time", self.clock())
        # binary: a list of parts (arrays not copied), sent as one fragmented message
        payload = P.encode_message_parts(msg, arrays) if arrays else P.encode_message(msg)
        self._log(sess, payload)

    def _emit_json_body(self, sess: Session, body: str) -> None:
        """Emit a pre-serialized JSON object (without seq and time: they are added here)."""
        if sess.closed:
            return
        seq = sess.log.last_seq + 1
        self._log(sess, f'{{"seq":{seq},"time":{self.clock()!r},' + body[1:])

    def _log(self, sess: Session, payload: Payload) -> None:
        entry = sess.log.append(payload)
        if sess.conn is not None:
            self._push(sess.conn, entry.payload)

    # -- errors ----------------------------------------------------------------------------------
    def _guard(self, conn: Conn, re_id: Any, fn: Callable, *args: Any) -> None:
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - reported to the client, the server goes on
            self._failed(conn, re_id, exc)

    def _failed(self, conn: Conn, re_id: Any, exc: BaseException) -> None:
        if isinstance(exc, P.ProtocolError):
            self.stats["errors"] += 1
            self._reply(conn, exc.to_message())
            return
        self.stats["internal"] += 1
        log.error("internal error handling a message:\n%s",
                  "".join(traceback.format_exception(exc)))
        self._reply(conn, P.error_message(P.ErrorCode.INTERNAL,
                                          f"internal server error: {type(exc).__name__}: {exc}"))

    # -- handshake -------------------------------------------------------------------------------
    def _handshake(self, conn: Conn, payload: str | bytes) -> None:
        c = self.config
        if self._other_major(conn, payload):
            return
        msg = P.parse_message(payload, c.max_message_size)
        if msg.type != "hello":
            raise P.ProtocolError(
                P.ErrorCode.HELLO_REQUIRED, "the first message must be a hello "
                f"({{\"type\": \"hello\", \"version\": \"{P.PROTOCOL_VERSION}\"}})", "/type",
                msg.id)
        d = msg.data
        if c.token is not None:
            given = d.get("token")
            ok = isinstance(given, str) and hmac.compare_digest(
                given.encode("utf-8", "surrogatepass"), c.token.encode("utf-8", "surrogatepass"))
            if not ok:
                self.stats["unauthorized"] += 1
                self._reply(conn, P.error_message(
                    P.ErrorCode.UNAUTHORIZED,
                    "missing token" if given is None else "wrong token", "/token", msg.id))
                conn.closing = True
                self._do(CancelTimer(("hello", conn)))
                self._do(Close(conn, P.CloseCode.UNAUTHORIZED, "unauthorized"))
                return
        conn.hello_done = True
        self._do(CancelTimer(("hello", conn)))
        replay: list = []
        lost = 0
        sid = d.get("session")
        sess = self.sessions.get(sid) if isinstance(sid, str) else None
        resumed = sess is not None and not sess.closed
        if resumed:
            if sess.conn is not None and sess.conn is not conn:  # taken over
                old = sess.conn
                self._detach(sess, old)
                old.closing = True
                self._do(Close(old, 1000, "session resumed by another connection",
                               flush=False))
            replay, lost = sess.log.since(int(d.get("last_seq", 0)))
        else:
            sess = Session(self.engine_factory(), c.event_log_items, c.event_log_bytes)
            self.sessions[sess.id] = sess
        conn.session = sess
        self._do(CancelTimer(("grace", sess.id)))
        sess.conn = conn
        caps = ["binary_frames", "json_arrays", "resume", "cancel", "graph_source",
                "node_outputs"]
        if c.allow_inline:
            caps.append("inline_yaml")
        if c.allow_edit:
            caps.append("edit")
        hello = {"type": "hello", "version": P.PROTOCOL_VERSION, "server": self.server_name,
                 "capabilities": caps, "session": sess.id, "resumed": resumed,
                 "replayed": len(replay), "lost": lost, "last_seq": sess.log.last_seq,
                 "max_message_size": c.max_message_size, "allow_inline": c.allow_inline,
                 "allow_edit": c.allow_edit, "grace_seconds": c.grace}
        if msg.id is not None:
            hello["re"] = msg.id
        self._reply(conn, hello)
        for e in replay:
            self._push(conn, e.payload, replay=True)

    def _other_major(self, conn: Conn, payload: str | bytes) -> bool:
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
        self._reply(conn, P.error_message(
            P.ErrorCode.VERSION_MISMATCH,
            f"this server speaks protocol {P.PROTOCOL_VERSION} (major {P.PROTOCOL_MAJOR}); "
            f"the client speaks {obj['version']}", "/version", re_id,
            {"server_version": P.PROTOCOL_VERSION}))
        conn.closing = True
        self._do(CancelTimer(("hello", conn)))
        self._do(Close(conn, P.CloseCode.VERSION_MISMATCH, "protocol version mismatch"))
        return True

    # -- requests --------------------------------------------------------------------------------
    def _dispatch(self, conn: Conn, payload: str | bytes) -> None:
        if len(payload) > _BIG_MESSAGE:  # big JSON: parsed off the event loop
            self._do(Offload(conn, lambda: P.parse_message(payload, self.config.max_message_size),
                             lambda msg: self._handle(conn, msg)))
            return
        self._handle(conn, P.parse_message(payload, self.config.max_message_size))

    def _handle(self, conn: Conn, msg: P.Message) -> None:
        handler = _HANDLERS.get(msg.type)
        if handler is None:
            raise P.ProtocolError(P.ErrorCode.BAD_MESSAGE,
                                  "hello was already exchanged on this connection",
                                  "/type", msg.id)
        handler(self, conn, msg)

    @staticmethod
    def _re(msg: P.Message, out: dict) -> dict:
        if msg.id is not None:
            out["re"] = msg.id
        return out

    def _list_graphs(self, conn: Conn, msg: P.Message) -> None:
        self._do(Offload(conn, self.graphs.listing, lambda listing: self._reply(
            conn, self._re(msg, {"type": "graphs", "graphs": listing})), msg.id))

    def _describe_graph(self, conn: Conn, msg: P.Message) -> None:
        name = msg.data["graph"]

        def then(g: Graph) -> None:
            desc = jsonable(g.describe(), "null")
            self._reply(conn, self._re(msg, {"type": "graph", "name": name, "graph": desc}))

        self._do(Offload(conn, lambda: self._load_named(name, msg.id, "/graph"), then, msg.id))

    # -- the editor (1.1) ------------------------------------------------------------------------
    def _lookup(self, name: str, re_id: Any, path: str):
        p = self.graphs.lookup(name)
        if p is None:
            names = sorted(self.graphs.files())
            raise P.ProtocolError(P.ErrorCode.UNKNOWN_GRAPH,
                                  f"no graph {name!r} on this server (offered: "
                                  f"{', '.join(names[:50]) or 'none'})", path, re_id)
        return p

    def _graph_job(self, conn: Conn, msg: P.Message, call: Callable[[], dict],
                   then: str | Callable[[dict], None], graph_at: str = "/graph") -> None:
        """Run ``call`` (a lookup and a ``self.graphs`` method: file I/O) off the event loop,
        its GraphError a protocol error at ``graph_at`` and its EditError one at /model;
        ``then`` is the reply's type (the result merged into it) or a function of the
        result."""
        def job() -> dict:
            try:
                return call()
            except GraphError as exc:
                raise graph_error(exc, msg.id, graph_at) from None
            except EditError as exc:
                raise P.ProtocolError(P.ErrorCode.GRAPH_INVALID, str(exc), "/model",
                                      msg.id) from None

        if isinstance(then, str):
            kind = then

            def then(out: dict) -> None:
                self._reply(conn, self._re(msg, {"type": kind, **jsonable(out, "null")}))

        self._do(Offload(conn, job, then, msg.id))

    def _get_graph(self, conn: Conn, msg: P.Message) -> None:
        name = msg.data["graph"]
        self._graph_job(conn, msg, lambda: self.graphs.source(
            self._lookup(name, msg.id, "/graph"), self.config.allow_edit), "graph_source")

    def _validate_graph(self, conn: Conn, msg: P.Message) -> None:
        d = msg.data
        self._graph_job(conn, msg, lambda: self.graphs.validate(
            self._lookup(d["graph"], msg.id, "/graph") if "graph" in d else None,
            d.get("model")), "validation")

    def _save_graph(self, conn: Conn, msg: P.Message) -> None:
        d = msg.data
        if not self.config.allow_edit:
            raise P.ProtocolError(P.ErrorCode.EDIT_NOT_ALLOWED,
                                  "this server does not save graphs (start it with "
                                  "--allow-edit); download the YAML instead", None, msg.id)

        def call() -> dict:
            p = self._lookup(d["graph"], msg.id, "/graph")
            try:
                return self.graphs.save(p, d["model"])
            except PermissionError as exc:
                raise P.ProtocolError(P.ErrorCode.EDIT_NOT_ALLOWED,
                                      f"cannot save {d['graph']!r}: {exc}", "/graph",
                                      msg.id) from None

        def then(out: dict) -> None:
            if out["changed"]:
                self.stats["graphs_saved"] += 1
                log.info("saved graph %s (%s)", out["name"], out["file"])
            self._reply(conn, self._re(msg, {"type": "saved", **out}))

        self._graph_job(conn, msg, call, then, graph_at="/model")

    def _render_graph(self, conn: Conn, msg: P.Message) -> None:
        """What save_graph would write, without writing (allowed without --allow-edit: the
        editor's "save as" downloads it)."""
        d = msg.data
        self._graph_job(conn, msg, lambda: self.graphs.render(
            self._lookup(d["graph"], msg.id, "/graph"), d["model"]), "rendered")

    def _list_nodes(self, conn: Conn, msg: P.Message) -> None:
        cat = jsonable(self.registry.catalogue(), "null")
        self._reply(conn, self._re(msg, {"type": "nodes", "nodes": cat}))

    def _ping(self, conn: Conn, msg: P.Message) -> None:
        out = {"type": "pong", "time": self.clock()}
        if "data" in msg.data:
            out["data"] = msg.data["data"]
        self._reply(conn, self._re(msg, out))

    def _cancel_msg(self, conn: Conn, msg: P.Message) -> None:
        rid = msg.data["run_id"]
        sess = conn.session
        run = sess.runs.get(rid)
        if run is None:
            raise P.ProtocolError(P.ErrorCode.UNKNOWN_RUN,
                                  f"no active run {rid!r} in this session (finished, or never "
                                  "started)", "/run_id", msg.id)
        run.cancel_reason = run.cancel_reason or "cancelled by the client"
        self._reply(conn, self._re(msg, {"type": "ack", "of": "cancel", "run_id": rid}))
        self._cancel(sess, run)
        self._schedule()

    def _load_named(self, name: str, re_id: Any, path: str) -> Graph:
        p = self.graphs.lookup(name)
        if p is None:
            names = sorted(self.graphs.files())
            raise P.ProtocolError(P.ErrorCode.UNKNOWN_GRAPH,
                                  f"no graph {name!r} on this server (offered: "
                                  f"{', '.join(names[:50]) or 'none'})", path, re_id)
        try:
            return self.graphs.load(p)
        except GraphError as exc:
            raise graph_error(exc, re_id, path) from None

    def _run(self, conn: Conn, msg: P.Message) -> None:
        sess = conn.session
        c = self.config
        d = msg.data
        run_id = d.get("run_id") or uuid.uuid4().hex[:16]
        if sess.used(run_id):
            raise P.ProtocolError(P.ErrorCode.DUPLICATE_RUN_ID,
                                  f"run id {run_id!r} was already used in this session",
                                  "/run_id", msg.id)
        if len(sess.runs) >= c.max_runs_per_session:
            raise P.ProtocolError(P.ErrorCode.TOO_MANY_RUNS,
                                  f"this session already has {len(sess.runs)} active runs "
                                  f"(limit {c.max_runs_per_session})", None, msg.id)
        active = sum(len(x.runs) for x in self.sessions.values())
        if active >= c.max_active_runs:
            raise P.ProtocolError(P.ErrorCode.TOO_MANY_RUNS,
                                  f"the server has {active} active runs (limit "
                                  f"{c.max_active_runs}); try again later", None, msg.id)
        if "yaml" in d and not c.allow_inline:
            raise P.ProtocolError(P.ErrorCode.INLINE_NOT_ALLOWED,
                                  "this server does not run inline graphs (start it with "
                                  "--allow-inline); run a graph by name instead", "/yaml",
                                  msg.id)
        if "model" in d:
            if not (c.allow_edit or c.allow_inline):
                raise P.ProtocolError(P.ErrorCode.EDIT_NOT_ALLOWED,
                                      "this server does not run edited graphs (start it with "
                                      "--allow-edit); run the graph by name instead",
                                      "/model", msg.id)
            if "graph" not in d:
                raise P.ProtocolError(P.ErrorCode.INVALID_FIELD,
                                      "run: a 'model' needs 'graph', the file it was opened "
                                      "from", "/graph", msg.id)

        def then(prepared: tuple[Graph, dict, str]) -> None:
            graph, inputs, name = prepared
            if sess.used(run_id):  # raced while preparing
                raise P.ProtocolError(P.ErrorCode.DUPLICATE_RUN_ID,
                                      f"run id {run_id!r} was already used in this session",
                                      "/run_id", msg.id)
            sess.remember_run_id(run_id)
            run = RunState(run_id, name, graph, inputs, d.get("overrides") or {},
                           d.get("outputs"), d.get("array_encoding", "binary"),
                           accepted=self.monotonic(), re_id=msg.id)
            if sess.closed:
                return
            sess.runs[run_id] = run
            self.owner[run] = sess
            queued = sess.busy or self.running >= max(1, c.max_concurrent_runs) \
                or bool(self.waiting)
            self._emit(sess, self._re(msg, {"type": "accepted", "run_id": run_id,
                                            "graph": name, "queued": queued}))
            self.waiting.append((sess, run))
            self._schedule()

        self._do(Offload(conn, lambda: self.prepare(msg), then, msg.id))

    # -- runs ------------------------------------------------------------------------------------
    def prepare(self, msg: P.Message) -> tuple[Graph, dict, str]:
        """Load the graph and decode the inputs (a blocking job). Raises ProtocolError."""
        d = msg.data
        if "model" in d:
            name = d["graph"]
            path = self._lookup(name, msg.id, "/graph")
            try:
                text = model_to_yaml(d["model"])
                graph = parse_graph(text, source=str(path), base_dir=path.parent,
                                    registry=self.registry, paths=self.paths)
            except EditError as exc:
                raise P.ProtocolError(P.ErrorCode.GRAPH_INVALID, str(exc), "/model",
                                      msg.id) from None
            except GraphError as exc:
                raise graph_error(exc, msg.id, "/model") from None
        elif "yaml" in d:
            text = d["yaml"]
            check_inline(text, msg.id)
            try:
                graph = parse_graph(text, source="<inline>",
                                    base_dir=self.graphs.roots[0] if self.graphs.roots else None,
                                    registry=self.registry, paths=self.paths)
            except GraphError as exc:
                raise graph_error(exc, msg.id, "/yaml") from None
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
            tname = known[iname].type
            if tname in ("float", "int"):  # e.g. a 400-digit integer for a float input
                problem = ParamSpec(iname, tname).check(value)
                if problem:
                    raise P.ProtocolError(P.ErrorCode.BAD_INPUT, f"input {iname!r} {problem}",
                                          path + "/value", msg.id)
            cls = TYPE_REGISTRY.get(tname)
            if cls is not None and not isinstance(value, cls):
                raise P.ProtocolError(P.ErrorCode.BAD_INPUT,
                                      f"input {iname!r} must be a {tname}, got "
                                      f"{type(value).__name__}", path, msg.id)
            inputs[iname] = value
        for i, o in enumerate(d.get("outputs") or []):
            if o in graph.outputs:
                continue
            try:  # 1.1: a node port, a node, a graph input
                with_outputs(graph, [o])
            except GraphError as exc:
                raise P.ProtocolError(P.ErrorCode.INVALID_FIELD,
                                      f"graph {name!r}: {exc.problems[0].message}",
                                      f"/outputs/{i}", msg.id) from None
        return graph, inputs, name

    def _schedule(self) -> None:
        """Start waiting runs, in order: one per session, ``max_concurrent_runs`` in all."""
        limit = max(1, self.config.max_concurrent_runs)
        keep: collections.deque[tuple[Session, RunState]] = collections.deque()
        while self.waiting:
            sess, run = self.waiting.popleft()
            if sess.closed or run.cancel.cancelled:
                sess.runs.pop(run.run_id, None)
                self.owner.pop(run, None)
                self._finish(sess, run, ("cancelled", None))
                continue
            if sess.busy or self.running >= limit:
                keep.append((sess, run))
                continue
            sess.busy = True
            self.running += 1
            run.started = True
            self._do(StartRun(run, sess.engine, self.paths.roots))
        self.waiting = keep

    def _cancel(self, sess: Session, run: RunState) -> None:
        run.cancel.cancel()
        if run.started:
            self._do(CancelRun(run))

    def _finish(self, sess: Session, run: RunState, outcome: tuple) -> None:
        kind = outcome[0]
        base = {"run_id": run.run_id}
        if kind == "done":
            res, (msg, arrays, body, problems) = outcome[1], outcome[2]
            for p in problems:
                self._emit(sess, {"type": "warning", "run_id": run.run_id, "node": None,
                                  "message": p})
            if arrays:
                self._emit(sess, msg, arrays=arrays)
            else:
                self._emit_json_body(sess, body)
            self._emit(sess, {"type": "run_finished", **base, "ok": bool(res.ok),
                              "cancelled": False, "seconds": float(res.seconds),
                              **run_status(res)})
            self.stats["runs_ok" if res.ok else "runs_failed"] += 1
        elif kind == "cancelled":
            res = outcome[1]
            self._emit(sess, {"type": "cancelled", **base,
                              "reason": run.cancel_reason or "cancelled"})
            extra = run_status(res) if res is not None else {}
            self._emit(sess, {"type": "run_finished", **base, "ok": False, "cancelled": True,
                              "seconds": float(self.monotonic() - run.accepted), **extra})
            self.stats["runs_cancelled"] += 1
        else:
            exc = outcome[1]
            if kind == "graph_error":
                err = graph_error(exc, run.re_id, "/overrides")
                if sess.conn is not None and not sess.closed:
                    self._reply(sess.conn, err.to_message(run_id=run.run_id))
                text = err.message
            else:
                text = f"{type(exc).__name__}: {exc}"
            self._emit(sess, {"type": "run_finished", **base, "ok": False, "cancelled": False,
                              "seconds": float(self.monotonic() - run.accepted),
                              "error": text})
            self.stats["runs_error"] += 1


_HANDLERS: dict[str, Callable[[Bridge, Conn, P.Message], None]] = {
    "list_graphs": Bridge._list_graphs,
    "describe_graph": Bridge._describe_graph,
    "list_nodes": Bridge._list_nodes,
    "ping": Bridge._ping,
    "cancel": Bridge._cancel_msg,
    "run": Bridge._run,
    "get_graph": Bridge._get_graph,
    "validate_graph": Bridge._validate_graph,
    "save_graph": Bridge._save_graph,
    "render_graph": Bridge._render_graph,
}


# ---------------------------------------------------------------------------------------------
# pure helpers
def _event_message(run: RunState, ev: Event) -> dict | None:
    """An engine event as the client's event message (None: not forwarded)."""
    kind = ev.kind
    if kind not in _FORWARDED:
        return None
    data = ev.data or {}
    msg: dict = {"type": str(kind), "run_id": run.run_id, "time": float(ev.time)}
    if kind != EventKind.RUN_STARTED:
        if kind == EventKind.WARNING:
            msg["node"] = ev.node
            msg["message"] = str(data.get("message", ""))
        else:
            msg["node"] = str(ev.node)
    if kind == EventKind.NODE_PROGRESS:
        try:
            f = float(data.get("fraction", 0.0))
        except (TypeError, ValueError):
            f = 0.0
        msg["fraction"] = min(max(f if f == f else 0.0, 0.0), 1.0)
        m = data.get("message")
        msg["message"] = None if m is None else str(m)
    elif kind == EventKind.NODE_FINISHED:
        msg["cached"] = bool(data.get("cached", False))
        s = data.get("seconds")
        msg["seconds"] = float(s) if isinstance(s, (int, float)) else None
        if data.get("unchanged"):
            msg["unchanged"] = True
        items = data.get("items")
        if isinstance(items, int) and not isinstance(items, bool):  # a mapped node
            msg["items"] = items
            ic = data.get("items_cached")
            msg["items_cached"] = int(ic) if isinstance(ic, int) else 0
    elif kind == EventKind.NODE_FAILED:
        if data.get("cancelled"):
            return None  # reported by the run's own 'cancelled' event
        msg["error"] = str(data.get("error", "failed"))
    elif kind == EventKind.NODE_SKIPPED:
        r = data.get("reason")
        msg["reason"] = None if r is None else str(r)
    return msg


def encode_result(run: RunState, res: RunResult) -> tuple:
    """Outputs through the wire codecs (CPU work for the run thread: big arrays, big JSON):
    ``(message, arrays or None, JSON body or None, problems)``."""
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
    body = json.dumps(msg, separators=(",", ":"))  # without seq/time: added when emitted
    return msg, None, body, problems


def run_status(res: RunResult) -> dict:
    nodes = {}
    counts: collections.Counter = collections.Counter()
    for nid, st in res.status.items():
        state = str(st.state)
        counts[state] += 1
        nodes[str(nid)] = {"state": state, "cached": bool(st.cached),
                           "seconds": float(st.seconds),
                           "error": None if st.error is None else str(st.error)}
        if getattr(st, "unchanged", False):
            nodes[str(nid)]["unchanged"] = True
        if st.items is not None:
            nodes[str(nid)]["items"] = int(st.items)
            nodes[str(nid)]["items_cached"] = int(st.items_cached)
    return {"nodes": nodes, "counts": dict(counts)}


def graph_error(exc: GraphError, re_id: Any, path: str) -> P.ProtocolError:
    problems = [p.to_dict() for p in exc.problems]
    first = problems[0] if problems else {}
    p = path
    name = first.get("name")
    if path == "/overrides" and name:
        p = f"/overrides/{name}"
    return P.ProtocolError(P.ErrorCode.GRAPH_INVALID, str(exc)[:4000], p, re_id,
                           {"problems": jsonable(problems, "null")})


def check_inline(text: str, re_id: Any) -> None:
    """Inline graphs may not use YAML aliases at all (graph files may, within the engine's
    expansion budget). One pass over libyaml's event stream: nothing is constructed, and
    nesting, size, control characters and aliases' expansion are then bounded by
    ``parse_graph`` (with line and column)."""
    import yaml

    from fabflow.engine.graph import MAX_GRAPH_BYTES, _SafeLoader, _unprintable

    if len(text) > MAX_GRAPH_BYTES or _unprintable(text) is not None:
        return  # parse_graph says what and where
    try:
        for ev in yaml.parse(text, Loader=_SafeLoader):
            if isinstance(ev, yaml.AliasEvent):  # "billion laughs": refuse aliases
                raise P.ProtocolError(
                    P.ErrorCode.GRAPH_INVALID,
                    f"inline graphs may not use YAML aliases (line {ev.start_mark.line + 1}, "
                    f"*{ev.anchor}); write the values out", "/yaml", re_id)
    except yaml.YAMLError:
        return  # the engine's parser reports it with line and column

