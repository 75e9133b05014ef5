"""Python client of the fabflow bridge: an asyncio API and a blocking wrapper.

Async::

    async with await AsyncClient.connect("ws://127.0.0.1:8765", token=None) as c:
        print(await c.list_graphs())
        run = await c.run("frameform_stool", inputs={"surface": mesh},
                          overrides={"fem.thickness": 0.004}, on_event=print)
        res = await run.result()          # RunResult: ok, cancelled, outputs, nodes, events
        mesh_out = res.outputs["frame"]

Blocking (a private event loop in a background thread)::

    with Client("ws://127.0.0.1:8765") as c:
        res = c.run("frameform_stool", inputs={"surface": mesh}).result(timeout=600)

Values are encoded with the engine's wire codec (``fabflow.engine.types.to_wire``); outputs
are decoded with ``from_wire`` (node modules are imported on demand when an output's port type
is not registered yet).
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import websockets
from websockets.asyncio.client import connect as ws_connect
from websockets.exceptions import ConnectionClosed

from . import protocol as P

__all__ = ["AsyncClient", "Client", "RunHandle", "SyncRun", "RunResult", "BridgeError"]


class BridgeError(Exception):
    """An ``error`` message from the server (or a local protocol check)."""

    def __init__(self, code: str, message: str, path: str | None = None,
                 details: dict | None = None, msg: dict | None = None) -> None:
        super().__init__(f"{code}: {message}" + (f" (at {path})" if path else ""))
        self.code = code
        self.message = message
        self.path = path
        self.details = details or {}
        self.msg = msg or {}

    @classmethod
    def from_message(cls, m: dict) -> BridgeError:
        return cls(m.get("code", "?"), m.get("message", ""), m.get("path"), m.get("details"), m)


@dataclasses.dataclass
class RunResult:
    run_id: str
    ok: bool
    cancelled: bool
    outputs: dict[str, Any]
    missing: list[str]
    nodes: dict[str, dict]
    counts: dict[str, int]
    seconds: float
    error: str | None
    events: list[dict]

    @property
    def computed(self) -> list[str]:
        return [k for k, s in self.nodes.items() if s.get("state") == "computed"]

    @property
    def cached(self) -> list[str]:
        return [k for k, s in self.nodes.items() if s.get("state") == "cached"]


def _from_wire(header: dict, arrays: list) -> Any:
    from fabflow.engine.types import from_wire

    try:
        return from_wire(header, arrays)
    except ValueError as exc:
        if "unknown port type" not in str(exc):
            raise
        from fabflow.engine.registry import default_registry

        default_registry()  # imports the node modules, which register their port types
        return from_wire(header, arrays)


def decode_outputs(wire: dict, arrays: list) -> dict[str, Any]:
    return P.unpack_values(wire, arrays, from_wire=_from_wire)


class RunHandle:
    """A run started by :meth:`AsyncClient.run`: its events as they come, and its result."""

    def __init__(self, client: AsyncClient, run_id: str,
                 on_event: Callable[[dict], Any] | None, decode: bool) -> None:
        self.client = client
        self.run_id = run_id
        self.on_event = on_event
        self.decode = decode
        self.events: list[dict] = []
        self.graph: str | None = None
        self._outputs: dict = {}
        self._missing: list[str] = []
        self._errors: list[dict] = []
        self._done: asyncio.Future = asyncio.get_running_loop().create_future()
        self.raw_outputs: tuple[dict, list] | None = None

    @property
    def done(self) -> bool:
        return self._done.done()

    def _feed(self, msg: dict, arrays: list) -> None:
        t = msg.get("type")
        if t != "result":
            self.events.append(msg)
        if t == "result":
            self.events.append({k: v for k, v in msg.items() if k != "outputs"})
            self._missing = list(msg.get("missing", []))
            if self.decode:
                try:
                    self._outputs = decode_outputs(msg.get("outputs", {}), arrays)
                except Exception as exc:  # noqa: BLE001
                    self._errors.append({"code": "bad_output", "message": str(exc)})
            else:
                self.raw_outputs = (msg.get("outputs", {}), arrays)
        elif t == "error":
            self._errors.append(msg)
        if self.on_event is not None:
            try:
                self.on_event(msg)
            except Exception:  # noqa: BLE001 - a broken callback must not stop the client
                pass
        if t == "run_finished" and not self._done.done():
            err = msg.get("error")
            if err is None and self._errors:
                err = "; ".join(str(e.get("message")) for e in self._errors)
            self._done.set_result(RunResult(
                self.run_id, bool(msg.get("ok")), bool(msg.get("cancelled")), self._outputs,
                self._missing, msg.get("nodes", {}), msg.get("counts", {}),
                float(msg.get("seconds", 0.0)), err, self.events))

    def _fail(self, exc: BaseException) -> None:
        if not self._done.done():
            self._done.set_exception(exc)

    async def result(self, timeout: float | None = None) -> RunResult:
        return await asyncio.wait_for(asyncio.shield(self._done), timeout)

    async def cancel(self) -> None:
        if not self._done.done():
            try:
                await self.client.request({"type": "cancel", "run_id": self.run_id})
            except BridgeError as exc:
                if exc.code != P.ErrorCode.UNKNOWN_RUN:
                    raise


class AsyncClient:
    """One connection (and session) to a fabflow bridge."""

    def __init__(self, url: str, token: str | None = None, *, validate: bool = False,
                 client_name: str = "fabflow-python", open_timeout: float = 10.0) -> None:
        self.url = url
        self.token = token
        self.validate = validate
        self.client_name = client_name
        self.open_timeout = open_timeout
        self.ws: Any = None
        self.server_hello: dict = {}
        self.session_id: str | None = None
        self.last_seq = 0
        self.runs: dict[str, RunHandle] = {}
        self.unsolicited: list[dict] = []
        self.schema_problems: list[str] = []
        self.received = 0
        self._ids = itertools.count(1)
        self._pending: dict[Any, asyncio.Future] = {}
        self._reader: asyncio.Task | None = None
        self.close_code: int | None = None
        self.close_reason: str | None = None

    # -- connection ------------------------------------------------------------------------------
    @classmethod
    async def connect(cls, url: str, token: str | None = None, *, session: str | None = None,
                      last_seq: int = 0, **kw: Any) -> AsyncClient:
        c = cls(url, token, **kw)
        c.session_id = session
        c.last_seq = last_seq
        await c._open()
        return c

    async def _open(self) -> None:
        self.ws = await ws_connect(self.url, max_size=None, compression=None,
                                   open_timeout=self.open_timeout, max_queue=64,
                                   close_timeout=2)
        hello: dict = {"type": "hello", "version": P.PROTOCOL_VERSION,
                       "client": self.client_name,
                       "capabilities": ["binary_frames", "json_arrays", "resume"]}
        if self.token is not None:
            hello["token"] = self.token
        if self.session_id is not None:
            hello["session"] = self.session_id
            hello["last_seq"] = self.last_seq
        await self.ws.send(P.encode_message(hello))
        try:
            reply, _ = P.decode_frame(await asyncio.wait_for(self.ws.recv(), self.open_timeout))
        except ConnectionClosed as exc:
            raise BridgeError("closed", f"server closed the connection: {exc}") from None
        self._check_schema(reply)
        if reply.get("type") == "error":
            await self.ws.close()
            raise BridgeError.from_message(reply)
        if reply.get("type") != "hello":
            raise BridgeError("bad_message", f"expected the server's hello, got {reply!r}"[:300])
        self.server_hello = reply
        if not reply.get("resumed"):
            self.last_seq = 0
        self.session_id = reply["session"]
        self._reader = asyncio.get_running_loop().create_task(self._read())

    async def reconnect(self) -> dict:
        """Open a new connection resuming this session; missed events are replayed."""
        await self.close()
        await self._open()
        return self.server_hello

    async def close(self) -> None:
        if self.ws is not None:
            await self.ws.close()
        if self._reader is not None:
            try:
                await self._reader
            except Exception:  # noqa: BLE001
                pass

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: Any) -> None:
        await self.close()

    def _check_schema(self, msg: Any) -> None:
        if self.validate:
            problems = P.check_server_message(msg)
            if problems:
                self.schema_problems.append(f"{msg.get('type')}: {problems}")

    async def _read(self) -> None:
        try:
            async for payload in self.ws:
                self.received += 1
                try:
                    msg, arrays = P.decode_frame(payload)
                except P.ProtocolError as exc:
                    self.schema_problems.append(f"undecodable server message: {exc}")
                    continue
                self._check_schema(msg)
                self._route(msg, arrays)
        except ConnectionClosed:
            pass
        finally:
            self.close_code = getattr(self.ws, "close_code", None)
            self.close_reason = getattr(self.ws, "close_reason", None)
            err = BridgeError("closed", f"connection closed ({self.close_code} "
                              f"{self.close_reason or ''})".strip())
            for f in self._pending.values():
                if not f.done():
                    f.set_exception(err)
            self._pending.clear()

    def _route(self, msg: dict, arrays: list) -> None:
        seq = msg.get("seq")
        if isinstance(seq, int):
            if seq <= self.last_seq:
                return  # a replayed event already seen
            self.last_seq = seq
        re_id = msg.get("re")
        fut = self._pending.pop(re_id, None) if re_id is not None else None
        if fut is not None and not fut.done():
            fut.set_result(msg)
        rid = msg.get("run_id")
        run = self.runs.get(rid) if isinstance(rid, str) else None
        if run is not None:
            run._feed(msg, arrays)
            if msg.get("type") == "run_finished":
                self.runs.pop(rid, None)
        elif fut is None:
            self.unsolicited.append(msg)

    # -- requests --------------------------------------------------------------------------------
    async def send_raw(self, payload: str | bytes) -> None:
        """Send a payload as is (tests of malformed messages)."""
        await self.ws.send(payload)

    async def request(self, msg: dict, arrays: list | None = None,
                      timeout: float | None = 60.0) -> dict:
        """Send a request and wait for its reply; ``error`` replies raise BridgeError."""
        rid = msg.setdefault("id", f"r{next(self._ids)}")
        fut = asyncio.get_running_loop().create_future()
        self._pending[rid] = fut
        payload = P.encode_message_parts(msg, arrays) if arrays else P.encode_message(msg)
        size = sum(len(p) if not isinstance(p, memoryview) else p.nbytes for p in payload) \
            if isinstance(payload, list) else len(payload)
        limit = self.server_hello.get("max_message_size")
        if limit is not None and size > limit:
            self._pending.pop(rid, None)
            raise BridgeError(P.ErrorCode.TOO_LARGE,
                              f"message of {size} bytes exceeds the server's limit of {limit}")
        try:
            await self.ws.send(payload)
        except ConnectionClosed as exc:
            self._pending.pop(rid, None)
            raise BridgeError("closed", f"connection closed: {exc}") from None
        reply = await asyncio.wait_for(fut, timeout)
        if reply.get("type") == "error":
            raise BridgeError.from_message(reply)
        return reply

    async def ping(self) -> float:
        t0 = time.perf_counter()
        await self.request({"type": "ping"})
        return time.perf_counter() - t0

    async def list_graphs(self) -> list[dict]:
        return (await self.request({"type": "list_graphs"}))["graphs"]

    async def describe_graph(self, name: str) -> dict:
        return (await self.request({"type": "describe_graph", "graph": name}))["graph"]

    async def list_nodes(self) -> list[dict]:
        return (await self.request({"type": "list_nodes"}))["nodes"]

    async def run(self, graph: str | None = None, *, yaml: str | None = None,
                  inputs: dict[str, Any] | None = None, overrides: dict | None = None,
                  outputs: list[str] | None = None, run_id: str | None = None,
                  array_encoding: str = "binary", on_event: Callable[[dict], Any] | None = None,
                  decode: bool = True, timeout: float | None = 120.0,
                  model: dict | None = None) -> RunHandle:
        """Start a run; returns once the server accepted it (errors raise BridgeError).

        ``model`` (protocol 1.1): an edited graph as JSON, run as if it were the file
        ``graph``; ``outputs`` may name node ports (``fem.von_mises``) and inputs (``$mesh``)."""
        run_id = run_id or uuid.uuid4().hex[:16]
        msg: dict = {"type": "run", "run_id": run_id}
        if yaml is not None:
            msg["yaml"] = yaml
        else:
            msg["graph"] = graph
        if model is not None:
            msg["model"] = model
        arrays: list = []
        if inputs:
            msg["inputs"], arrays = P.pack_values(inputs, array_encoding)
        if overrides:
            msg["overrides"] = overrides
        if outputs is not None:
            msg["outputs"] = list(outputs)
        if array_encoding != "binary":
            msg["array_encoding"] = array_encoding
        handle = RunHandle(self, run_id, on_event, decode)
        self.runs[run_id] = handle
        try:
            reply = await self.request(msg, arrays, timeout)
        except BaseException:
            self.runs.pop(run_id, None)
            raise
        handle.graph = reply.get("graph")
        return handle

    async def run_and_wait(self, graph: str | None = None, timeout: float | None = None,
                           **kw: Any) -> RunResult:
        h = await self.run(graph, **kw)
        return await h.result(timeout)


# ---------------------------------------------------------------------------------------------
class SyncRun:
    def __init__(self, client: Client, handle: RunHandle) -> None:
        self._client = client
        self.handle = handle
        self.run_id = handle.run_id

    @property
    def events(self) -> list[dict]:
        return self.handle.events

    def result(self, timeout: float | None = None) -> RunResult:
        return self._client._call(self.handle.result(timeout))

    def cancel(self) -> None:
        self._client._call(self.handle.cancel())


class Client:
    """Blocking client: the same API as :class:`AsyncClient`, on a private event loop.

    ``on_event`` callbacks run on the client's loop thread.
    """

    def __init__(self, url: str, token: str | None = None, **kw: Any) -> None:
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True,
                                        name="fabflow-client")
        self._thread.start()
        try:
            self._c: AsyncClient = self._call(AsyncClient.connect(url, token, **kw))
        except BaseException:
            self._stop()
            raise

    def _call(self, coro: Any) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self._loop).result()

    def _stop(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)
        self._loop.close()

    @property
    def session_id(self) -> str | None:
        return self._c.session_id

    @property
    def server_hello(self) -> dict:
        return self._c.server_hello

    def ping(self) -> float:
        return self._call(self._c.ping())

    def list_graphs(self) -> list[dict]:
        return self._call(self._c.list_graphs())

    def describe_graph(self, name: str) -> dict:
        return self._call(self._c.describe_graph(name))

    def list_nodes(self) -> list[dict]:
        return self._call(self._c.list_nodes())

    def run(self, graph: str | None = None, **kw: Any) -> SyncRun:
        return SyncRun(self, self._call(self._c.run(graph, **kw)))

    def run_and_wait(self, graph: str | None = None, timeout: float | None = None,
                     **kw: Any) -> RunResult:
        return self.run(graph, **kw).result(timeout)

    def close(self) -> None:
        try:
            self._call(self._c.close())
        finally:
            self._stop()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


_ = websockets  # the dependency this module is about
