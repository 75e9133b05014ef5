"""Session state: one engine (its own cache), a bounded, sequenced event log, the runs.

Plain data, no I/O and no event loop: :mod:`fabflow.server.machine` decides what happens to
sessions (attach, detach, the grace period, release) and :mod:`fabflow.server.app` performs it.
A session outlives its connection by a grace period: a client that reconnects with the session
id gets the events it missed (replayed from the log); one that does not come back has its runs
cancelled and its engine, cache and log released.
"""

from __future__ import annotations

import collections
import secrets
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from fabflow.engine.graph import Graph
from fabflow.engine.run import CancelToken, Engine

if TYPE_CHECKING:
    from .machine import Conn


def payload_size(payload: Any) -> int:
    if isinstance(payload, list):
        return sum(p.nbytes if isinstance(p, memoryview) else len(p) for p in payload)
    return len(payload)


@dataclass
class LogEntry:
    seq: int
    payload: str | bytes | list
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

    def append(self, payload: str | bytes | list) -> LogEntry:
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


@dataclass(eq=False)
class RunState:
    run_id: str
    graph_name: str
    graph: Graph
    inputs: dict
    overrides: dict
    outputs: list[str] | None
    array_encoding: str
    cancel: CancelToken = field(default_factory=CancelToken)
    accepted: float = 0.0              # monotonic time the run was accepted
    re_id: Any = None                  # the id of the client's run message
    started: bool = False              # handed to the engine (else still queued)
    cancel_reason: str | None = None


class Session:
    def __init__(self, engine: Engine, log_items: int, log_bytes: int) -> None:
        self.id = secrets.token_urlsafe(18)
        self.engine: Engine | None = engine
        self.log = EventLog(log_items, log_bytes)
        self.runs: dict[str, RunState] = {}       # active: queued or running
        self.recent_run_ids: collections.OrderedDict[str, None] = collections.OrderedDict()
        self.conn: Conn | None = None
        self.busy = False                          # one run at a time (shared engine cache)
        self.closed = False

    def remember_run_id(self, run_id: str) -> None:
        self.recent_run_ids[run_id] = None
        while len(self.recent_run_ids) > 10000:
            self.recent_run_ids.popitem(last=False)

    def used(self, run_id: str) -> bool:
        return run_id in self.runs or run_id in self.recent_run_ids
