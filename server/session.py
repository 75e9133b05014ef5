"""Sessions: one engine (its own cache), a bounded, sequenced event log, the session's runs.

A session outlives its connection by a grace period: a client that reconnects with the session
id gets the events it missed (replayed from the log); one that does not come back has its runs
cancelled and its engine, cache and log released.

Threading: everything here runs on the server's event loop, except :meth:`RunState.execute`'s
blocking part, which runs in the server's run thread pool and talks back only through
``loop.call_soon_threadsafe``.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import secrets
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from . import protocol as P

if TYPE_CHECKING:
    from .app import BridgeServer, Connection

log = logging.getLogger("fabflow.server")

# Engine event kinds forwarded to clients (run_finished / run_cancelled are replaced by the
# server's own result / cancelled / run_finished sequence).
_FORWARDED = {"run_started", "node_started", "node_progress", "node_finished", "node_failed",
              "node_skipped", "warning"}


def payload_size(payload: Any) -> int:
    if isinstance(payload, list):
        return sum(p.nbytes if isinstance(p, memoryview) else len(p) for p in payload)
    return len(payload)


@dataclass
class LogEntry:
    seq: int
    payload: str | bytes
    nbytes: int


class EventLog:
    """The session's sequenced events, bounded by count and bytes (oldest evicted first)."""

    def __init__(self, max_items: int, max_bytes: int) -> None:
        self.max_items = max_items
        self.max_bytes = max_bytes
        self.entries: collections.deque[LogEntry] = collections.deque()
        self.bytes = 0
        self.last_seq = 0
        self.evicted_upto = 0  # every seq <= this is gone

    def append(self, payload: str | bytes) -> LogEntry:
        self.last_seq += 1
        e = LogEntry(self.last_seq, payload, payload_size(payload))
        self.entries.append(e)
        self.bytes += e.nbytes
        while self.entries and (len(self.entries) > self.max_items
                                or (self.bytes > self.max_bytes and len(self.entries) > 1)):
            old = self.entries.popleft()
            self.bytes -= old.nbytes
            self.evicted_upto = old.seq
        return e

    def since(self, last_seq: int) -> tuple[list[LogEntry], int]:
        """Entries with seq > last_seq, and how many of those were already evicted."""
        lost = max(0, self.evicted_upto - last_seq)
        return [e for e in self.entries if e.seq > last_seq], lost

    def clear(self) -> None:
        self.entries.clear()
        self.bytes = 0


@dataclass
class RunState:
    run_id: str
    graph_name: str
    graph: Any
    inputs: dict
    overrides: dict
    outputs: list[str] | None
    array_encoding: str
    cancel: Any  # engine CancelToken
    task: asyncio.Task | None = None
    started: float = field(default_factory=time.time)
    cancel_reason: str | None = None


class Session:
    def __init__(self, server: BridgeServer) -> None:
        self.server = server
        self.id = secrets.token_urlsafe(18)
        cfg = server.config
        self.engine = server.make_engine()
        self.log = EventLog(cfg.event_log_items, cfg.event_log_bytes)
        self.runs: dict[str, RunState] = {}
        self.recent_run_ids: collections.OrderedDict[str, None] = collections.OrderedDict()
        self.conn: Connection | None = None
        self.expiry: asyncio.TimerHandle | None = None
        self.closed = False
        self.run_lock = asyncio.Lock()  # one run at a time per session (shared engine cache)

    # -- connection ------------------------------------------------------------------------------
    def attach(self, conn: Connection) -> None:
        if self.expiry is not None:
            self.expiry.cancel()
            self.expiry = None
        self.conn = conn

    def detach(self, conn: Connection) -> None:
        if self.conn is not conn:
            return
        self.conn = None
        if self.closed:
            return
        grace = self.server.config.grace
        loop = asyncio.get_running_loop()
        self.expiry = loop.call_later(max(0.0, grace), self.close, "client gone")

    def close(self, reason: str = "session closed") -> None:
        """Cancel every run and release the engine (cache), the log and the runs."""
        if self.closed:
            return
        self.closed = True
        if self.expiry is not None:
            self.expiry.cancel()
            self.expiry = None
        for r in list(self.runs.values()):
            r.cancel_reason = reason
            r.cancel.cancel()
        self.server.sessions.pop(self.id, None)
        self.log.clear()
        self.engine = None  # the run threads drop their references as they end
        log.info("session %s closed: %s", self.id[:8], reason)

    # -- events ----------------------------------------------------------------------------------
    def emit(self, msg: dict, arrays: list | None = None, payload: str | bytes | None = None
             ) -> None:
        """Sequence an event, keep it in the log, hand it to the live connection (if any)."""
        if self.closed:
            return
        seq = self.log.last_seq + 1
        msg["seq"] = seq
        msg.setdefault("time", time.time())
        if payload is None:
            # binary: a list of parts (arrays not copied), sent as one fragmented message
            payload = P.encode_message_parts(msg, arrays) if arrays else P.encode_message(msg)
        entry = self.log.append(payload)
        if self.conn is not None:
            self.conn.push(entry.payload)

    def emit_json_body(self, body: str) -> None:
        """Emit a pre-serialized JSON object (without seq and time: they are added here)."""
        if self.closed:
            return
        seq = self.log.last_seq + 1
        payload = f'{{"seq":{seq},"time":{time.time()!r},' + body[1:]
        entry = self.log.append(payload)
        if self.conn is not None:
            self.conn.push(entry.payload)

    def event_from_engine(self, run: RunState, ev: Any) -> None:
        kind = getattr(ev, "kind", None)
        if kind not in _FORWARDED:
            return
        data = getattr(ev, "data", {}) or {}
        msg: dict = {"type": kind, "run_id": run.run_id, "time": float(ev.time)}
        node = getattr(ev, "node", None)
        if kind != "run_started":
            if kind == "warning":
                msg["node"] = node
                msg["message"] = str(data.get("message", ""))
            else:
                msg["node"] = str(node)
        if kind == "node_progress":
            try:
                f = float(data.get("fraction", 0.0))
            except (TypeError, ValueError):
                f = 0.0
            msg["fraction"] = min(max(f if f == f else 0.0, 0.0), 1.0)
            m = data.get("message")
            msg["message"] = None if m is None else str(m)
        elif kind == "node_finished":
            msg["cached"] = bool(data.get("cached", False))
            s = data.get("seconds")
            msg["seconds"] = float(s) if isinstance(s, (int, float)) else None
        elif kind == "node_failed":
            if data.get("cancelled"):
                return  # reported by the run's own 'cancelled' event
            msg["error"] = str(data.get("error", "failed"))
        elif kind == "node_skipped":
            r = data.get("reason")
            msg["reason"] = None if r is None else str(r)
        self.emit(msg)

    def remember_run_id(self, run_id: str) -> None:
        self.recent_run_ids[run_id] = None
        while len(self.recent_run_ids) > 10000:
            self.recent_run_ids.popitem(last=False)
