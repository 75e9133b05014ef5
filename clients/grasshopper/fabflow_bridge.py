# ruff: noqa: UP004, UP031, B905  (runs in Rhino 8's CPython 3.9: keep it plain)
"""Rhino-free client of the fabflow bridge (protocol 1.0, see docs/protocol.md).

Standard library only, plus ``websockets`` (its synchronous client, websockets >= 12) for the
connection, so it runs inside Rhino 8's CPython 3.9 without numpy. The Grasshopper component
(``fabflow_gh.py``) only converts Rhino geometry to and from the plain Python data used here:

- a mesh is ``(vertices, faces)``: lists of ``(x, y, z)`` floats (metres) and ``(a, b, c)``
  vertex indices (triangles);
- outputs come back as plain Python: a port value becomes ``{"type": "Mesh", ...fields}``, an
  array becomes :class:`Array` (``.rows()`` gives a list of tuples, ``.tolist()`` nested lists).

This module is tested against the real server in ``tests/server/test_grasshopper_module.py``.
"""

import array
import collections
import itertools
import json
import socket
import struct
import sys
import threading
import time
import uuid

PROTOCOL_VERSION = "1.0"
MAGIC = b"FFW1"
_LITTLE = sys.byteorder == "little"

# dtype string -> (array typecode, itemsize); typecodes with a guaranteed size
_TYPECODES = {"<f8": "d", "<f4": "f", "<i8": "q", "<u8": "Q", "<i4": "i", "<u4": "I",
              "<i2": "h", "<u2": "H", "|i1": "b", "|u1": "B", "|b1": "B"}


class BridgeError(Exception):
    """An ``error`` message from the server."""

    def __init__(self, code, message, path=None, details=None):
        Exception.__init__(self, "%s: %s%s" % (code, message, " (at %s)" % path if path else ""))
        self.code = code
        self.message = message
        self.path = path
        self.details = details or {}


class Array(object):
    """A received array: ``dtype`` (e.g. "<f8"), ``shape`` and a flat ``array.array``."""

    def __init__(self, dtype, shape, data):
        self.dtype = dtype
        self.shape = tuple(shape)
        self.data = data

    def __len__(self):
        return self.shape[0] if self.shape else 1

    def rows(self):
        """A 2-D array as a list of tuples (a 1-D array as a list)."""
        if len(self.shape) <= 1:
            return list(self.data)
        w = 1
        for d in self.shape[1:]:
            w *= d
        d = self.data
        return [tuple(d[i:i + w]) for i in range(0, len(d), w)]

    def tolist(self):
        def build(flat, shape):
            if len(shape) <= 1:
                return list(flat)
            step = len(flat) // shape[0] if shape[0] else 0
            return [build(flat[i * step:(i + 1) * step], shape[1:]) for i in range(shape[0])]
        return build(self.data, list(self.shape))

    def __repr__(self):
        return "Array(%s, %s)" % (self.dtype, list(self.shape))


# ---------------------------------------------------------------------------------------------
# packing
def _buffer(values, typecode, dtype, shape):
    a = array.array(typecode, values)
    if not _LITTLE:
        a.byteswap()
    n = 1
    for d in shape:
        n *= d
    if len(a) != n:
        raise ValueError("%d values do not fill the shape %s" % (len(a), list(shape)))
    return {"dtype": dtype, "shape": list(shape), "data": a.tobytes()}


def pack_mesh(vertices, faces, name=""):
    """A Mesh wire value and its two buffers from plain lists (triangles only).

    Returns ``(value, buffers)``; array references are 0 and 1 (see :func:`run_message`, which
    renumbers them when several inputs are sent).
    """
    flat_v = [float(c) for v in vertices for c in v]
    flat_f = [int(i) for f in faces for i in f]
    if len(flat_v) != 3 * len(vertices) or len(flat_f) != 3 * len(faces):
        raise ValueError("vertices must be (x, y, z) and faces (a, b, c) triangles")
    bufs = [_buffer(flat_v, "d", "<f8", (len(vertices), 3)),
            _buffer(flat_f, "q", "<i8", (len(faces), 3))]
    value = {"$port": {"type": "Mesh", "fields": {"$dict": {
        "vertices": {"$array": 0, "dtype": "<f8", "shape": [len(vertices), 3]},
        "faces": {"$array": 1, "dtype": "<i8", "shape": [len(faces), 3]},
        "name": str(name)}}}}
    return value, bufs


def _as_array(data, typecode):
    """``data`` (an ``array.array``, bytes-like in machine order, or a sequence) as an
    ``array.array`` of ``typecode``; bytes are taken as they are (no per-item Python loop)."""
    if isinstance(data, array.array):
        return data if data.typecode == typecode else array.array(typecode, data)
    if isinstance(data, (bytes, bytearray, memoryview)):
        a = array.array(typecode)
        a.frombytes(bytes(data))
        return a
    return array.array(typecode, data)


def _has_negative(a):
    """Whether an int32/int64 ``array`` holds a negative value, without a Python loop over it
    (the sign bit of every little-endian item's top byte)."""
    if not _LITTLE:
        return len(a) > 0 and min(a) < 0
    top = memoryview(a.tobytes())[a.itemsize - 1::a.itemsize].tobytes()
    return len(top.translate(None, bytes(range(128)))) > 0


def pack_mesh_arrays(vertices, faces, name="", face_typecode="q"):
    """A Mesh wire value from FLAT arrays: ``vertices`` 3n doubles (``array('d')`` or their
    bytes, e.g. a pinned ``Point3d[]`` copied as it is), ``faces`` 3m vertex indices
    (``face_typecode``: "q" int64, or "i" int32 as ``Mesh.Faces.ToIntArray(True)`` gives,
    sent as they are: the protocol takes ``<i4`` and the server's Mesh widens them).

    No per-vertex Python loop: the arrays go into the buffers as they are. Negative indices
    are refused here; indices beyond the vertex count are the server's to report (the run
    fails with "faces use vertex indices outside 0..n-1"). Returns ``(value, buffers)`` like
    :func:`pack_mesh`.
    """
    v = _as_array(vertices, "d")
    f = _as_array(faces, face_typecode)
    if f.typecode not in ("i", "q") or f.itemsize not in (4, 8):
        f = array.array("q", f)
    dtype = "<i4" if f.itemsize == 4 else "<i8"
    if len(v) % 3 or len(f) % 3:
        raise ValueError("vertices must be 3n doubles and faces 3m indices (triangles)")
    n, m = len(v) // 3, len(f) // 3
    if _has_negative(f):
        raise ValueError("a face has a negative vertex index")
    if not _LITTLE:
        v = array.array("d", v)
        v.byteswap()
        f = array.array(f.typecode, f)
        f.byteswap()
    bufs = [{"dtype": "<f8", "shape": [n, 3], "data": v.tobytes()},
            {"dtype": dtype, "shape": [m, 3], "data": f.tobytes()}]
    value = {"$port": {"type": "Mesh", "fields": {"$dict": {
        "vertices": {"$array": 0, "dtype": "<f8", "shape": [n, 3]},
        "faces": {"$array": 1, "dtype": dtype, "shape": [m, 3]},
        "name": str(name)}}}}
    return value, bufs


def pack_floats(values, shape=None):
    """A float64 array wire value (1-D unless ``shape`` is given)."""
    vals = [float(x) for x in values]
    shape = list(shape) if shape is not None else [len(vals)]
    return {"$array": 0, "dtype": "<f8", "shape": shape}, [_buffer(vals, "d", "<f8", shape)]


def plain_value(x):
    """A JSON-able Python value (number, string, list, dict with str keys) as a wire value."""
    if isinstance(x, float) and x != x:
        return {"$float": "nan"}
    if isinstance(x, float) and x in (float("inf"), float("-inf")):
        return {"$float": "inf" if x > 0 else "-inf"}
    if isinstance(x, tuple):
        return {"$tuple": [plain_value(y) for y in x]}
    if isinstance(x, list):
        return [plain_value(y) for y in x]
    if isinstance(x, dict):
        return {"$dict": {str(k): plain_value(v) for k, v in x.items()}}
    return x


def _renumber(value, offset):
    if not offset:
        return value
    if isinstance(value, dict):
        if "$array" in value and isinstance(value["$array"], int):
            out = dict(value)
            out["$array"] = value["$array"] + offset
            return out
        return dict((k, _renumber(v, offset)) for k, v in value.items())
    if isinstance(value, list):
        return [_renumber(v, offset) for v in value]
    return value


def run_message(graph=None, inputs=None, overrides=None, run_id=None, yaml=None,
                outputs=None):
    """The ``run`` message and its buffers.

    ``inputs`` maps names to ``(value, buffers)`` pairs (from :func:`pack_mesh`,
    :func:`pack_floats`) or to plain values.
    """
    msg = {"type": "run", "run_id": run_id or uuid.uuid4().hex[:16]}
    if yaml is not None:
        msg["yaml"] = yaml
    else:
        msg["graph"] = graph
    buffers = []
    wire = {}
    for name, v in (inputs or {}).items():
        if isinstance(v, tuple) and len(v) == 2 and isinstance(v[1], list) and \
                all(isinstance(b, dict) and "data" in b for b in v[1]):
            value, bufs = v
            wire[name] = {"value": _renumber(value, len(buffers))}
            buffers.extend(bufs)
        else:
            wire[name] = {"value": plain_value(v)}
    if wire:
        msg["inputs"] = wire
    if overrides:
        msg["overrides"] = dict(overrides)
    if outputs is not None:
        msg["outputs"] = list(outputs)
    return msg, buffers


def encode_message(msg, buffers=None):
    """One WebSocket payload: JSON text, or the binary framing when there are buffers."""
    if not buffers:
        return json.dumps(msg, separators=(",", ":"))
    header = dict(msg)
    header["buffers"] = [{"dtype": b["dtype"], "shape": list(b["shape"])} for b in buffers]
    h = json.dumps(header, separators=(",", ":")).encode("utf-8")
    parts = [struct.pack("<4sI", MAGIC, len(h)), h, b"\0" * ((-(8 + len(h))) % 8)]
    for b in buffers:
        parts.append(b["data"])
        parts.append(b"\0" * ((-len(b["data"])) % 8))
    return b"".join(parts)


def decode_message(payload):
    """``(message, arrays)`` of a server payload (text or binary framing)."""
    if isinstance(payload, str):
        return json.loads(payload), []
    payload = bytes(payload)
    if len(payload) < 8 or payload[:4] != MAGIC:
        raise BridgeError("bad_frame", "binary message without the FFW1 header")
    (hlen,) = struct.unpack_from("<I", payload, 4)
    msg = json.loads(payload[8:8 + hlen].decode("utf-8"))
    off = 8 + hlen
    off += (-off) % 8
    arrays = []
    for spec in msg.get("buffers", []):
        dtype, shape = spec["dtype"], spec["shape"]
        n = 1
        for d in shape:
            n *= d
        if dtype in ("<c8", "<c16"):
            tc, size = ("f", 4) if dtype == "<c8" else ("d", 8)
            a = array.array(tc)
            a.frombytes(payload[off:off + 2 * n * size])
            data = [complex(a[2 * i], a[2 * i + 1]) for i in range(n)]
            nbytes = 2 * n * size
        elif dtype in _TYPECODES:
            a = array.array(_TYPECODES[dtype])
            nbytes = n * a.itemsize
            a.frombytes(payload[off:off + nbytes])
            if not _LITTLE:
                a.byteswap()
            data = a if dtype != "|b1" else array.array("B", a)
        elif dtype == "<f2":
            nbytes = 2 * n
            data = [struct.unpack_from("<e", payload, off + 2 * i)[0] for i in range(n)]
        else:
            raise BridgeError("bad_frame", "unsupported dtype %s" % dtype)
        arrays.append(Array(dtype, shape, data))
        off += nbytes + (-nbytes) % 8
    return msg, arrays


def unpack_value(x, arrays):
    """A wire value as plain Python (port values as dicts with their ``type``)."""
    if isinstance(x, list):
        return [unpack_value(y, arrays) for y in x]
    if not isinstance(x, dict):
        return x
    if "value" in x and len(x) == 1:
        return unpack_value(x["value"], arrays)
    if "$array" in x:
        return arrays[x["$array"]]
    if "$data" in x:
        data = x["$data"]
        return Array(x.get("dtype", "<f8"), x.get("shape", [len(data)]), data)
    if "$port" in x:
        p = x["$port"]
        out = {"type": p.get("type")}
        fields = unpack_value(p.get("fields", {}), arrays)
        if isinstance(fields, dict):
            out.update(fields)
        return out
    if "$dict" in x:
        return dict((k, unpack_value(v, arrays)) for k, v in x["$dict"].items())
    if "$items" in x:
        return [(unpack_value(k, arrays), unpack_value(v, arrays)) for k, v in x["$items"]]
    if "$tuple" in x:
        return tuple(unpack_value(y, arrays) for y in x["$tuple"])
    if "$list" in x:
        return [unpack_value(y, arrays) for y in x["$list"]]
    if "$complex" in x:
        return complex(*x["$complex"])
    if "$float" in x:
        return float(x["$float"])
    return dict((k, unpack_value(v, arrays)) for k, v in x.items())


# ---------------------------------------------------------------------------------------------
# interpreting outputs
def mesh_lists(value):
    """``(vertices, faces)`` lists of a Mesh-like output (a Mesh, or a Patch's mesh)."""
    if isinstance(value, dict) and value.get("type") == "Patch":
        value = value.get("mesh")
    if isinstance(value, dict) and "vertices" in value and "faces" in value:
        return value["vertices"].rows(), [tuple(int(i) for i in f) for f in value["faces"].rows()]
    return None


def polylines_lists(value):
    """``[(points, closed)]`` of a Polylines output."""
    if not (isinstance(value, dict) and value.get("type") == "Polylines"):
        return None
    lines = value.get("lines") or []
    closed = value.get("closed") or [False] * len(lines)
    return [(ln.rows() if isinstance(ln, Array) else ln, bool(c))
            for ln, c in zip(lines, closed)]


def numbers(value):
    """Flat list of numbers of a number, list of numbers, array or field."""
    if isinstance(value, bool):
        return [float(value)]
    if isinstance(value, (int, float)):
        return [float(value)]
    if isinstance(value, Array):
        return [float(x) for x in value.data]
    if isinstance(value, dict) and "values" in value:
        return numbers(value["values"])
    if isinstance(value, (list, tuple)) and all(isinstance(x, (int, float)) for x in value):
        return [float(x) for x in value]
    return None


# ---------------------------------------------------------------------------------------------
# connection
def connection_lost(exc):
    """Whether ``exc`` means "the connection is gone" (a closed WebSocket, a reset socket), as
    opposed to a timeout or an answer of the server."""
    from websockets.exceptions import ConnectionClosed

    if isinstance(exc, TimeoutError):  # an OSError too, but the connection is fine
        return False
    return isinstance(exc, (ConnectionClosed, OSError, EOFError))


class BridgeClient(object):
    """A blocking connection to a fabflow server (websockets' sync client) that survives a
    dropped connection.

    It remembers its ``session`` and the highest event ``seq`` it processed (``last_seq``).
    When the connection drops while :meth:`run` waits, it reconnects (``reconnect_delays``),
    says hello with ``session`` + ``last_seq``, and the server replays the events it missed
    (docs/protocol.md, "Sessions, sequence numbers, resume"); replayed events it had already
    seen are skipped. If the run request itself never reached the server, it is sent again; if
    the session expired (``resumed: false``: the grace period passed), the run is sent again on
    the new session. ``reconnects`` counts the reconnections, ``resumed`` the resumed ones.

    A connection can also die without anyone closing it (a laptop's Wi-Fi changes, a router
    forgets it): when nothing arrives for ``heartbeat`` seconds while a run is going, it pings
    the server; no answer within another ``heartbeat`` counts as a drop.
    """

    def __init__(self, url="ws://127.0.0.1:8765", token=None, timeout=10.0, session=None,
                 last_seq=0, reconnect_delays=(0.1, 0.3, 1.0, 2.0, 4.0, 8.0),
                 client_name="fabflow-grasshopper", heartbeat=15.0):
        self.heartbeat = heartbeat
        self.url = url
        self.token = token
        self.timeout = timeout
        self.session = session
        self.last_seq = int(last_seq or 0)
        self.reconnect_delays = tuple(reconnect_delays)
        self.client_name = client_name
        self.reconnects = 0
        self.resumed = 0
        self.hello = {}
        self._ws = None
        self._ids = itertools.count(1)
        self._lock = threading.RLock()
        self._cancel_wanted = set()  # run ids whose cancel must (still) reach the server
        self.pending = collections.deque(maxlen=1000)  # messages nobody waited for
        self._backlog = collections.deque()  # replayed events read during a resume
        self._closed = False
        self._open()

    # -- connection ---------------------------------------------------------------------------
    def _open(self):
        from websockets.sync.client import connect

        ws = connect(self.url, max_size=None, open_timeout=self.timeout, compression=None)
        ws = ws.__enter__()  # the connection itself (websockets 13 to 17 alike)
        hello = {"type": "hello", "version": PROTOCOL_VERSION, "client": self.client_name,
                 "capabilities": ["binary_frames", "resume"]}
        if self.token:
            hello["token"] = self.token
        if self.session:
            hello["session"] = self.session
            hello["last_seq"] = self.last_seq
        ws.send(encode_message(hello))
        reply, _ = decode_message(ws.recv(self.timeout))
        if reply.get("type") == "error":
            ws.close()
            raise BridgeError(reply["code"], reply["message"], reply.get("path"))
        if reply.get("type") != "hello":
            ws.close()
            raise BridgeError("bad_message", "expected the server's hello, got %r"
                              % (reply,))
        with self._lock:
            self._ws = ws
            self.hello = reply
            if not reply.get("resumed"):
                self.last_seq = 0  # a new session numbers its events from 1
            self.session = reply.get("session")
        return reply

    def reconnect(self):
        """Close this connection (if still open) and open a new one resuming the session,
        retrying with ``reconnect_delays``. Returns the server's hello (``resumed``,
        ``replayed``: that many missed events follow, ``lost``)."""
        if self._closed:
            raise BridgeError("closed", "the client was closed")
        with self._lock:
            old, self._ws = self._ws, None
        if old is not None:
            try:  # no closing handshake on a dead connection: that would wait for a timeout
                old.socket.shutdown(socket.SHUT_RDWR)
            except Exception:  # noqa: BLE001 - already closed
                pass
            try:
                old.close()
            except Exception:  # noqa: BLE001 - it is gone anyway
                pass
        last = None
        for delay in (0.0,) + self.reconnect_delays:
            if delay:
                time.sleep(delay)
            if self._closed:
                raise BridgeError("closed", "the client was closed")
            try:
                hello = self._open()
            except BridgeError:
                raise  # the server answered and refused (token, version): no point retrying
            except Exception as exc:  # noqa: BLE001 - server restarting, network down
                last = exc
                continue
            self.reconnects += 1
            if hello.get("resumed"):
                self.resumed += 1
            return hello
        raise BridgeError("closed", "could not reconnect to %s: %s" % (self.url, last))

    def _send(self, msg, buffers=None):
        payload = encode_message(msg, buffers)
        limit = self.hello.get("max_message_size")
        if limit and len(payload) > limit:
            raise BridgeError("too_large", "message of %d bytes exceeds the server's limit of %d"
                              % (len(payload), limit))
        if isinstance(payload, bytes) and len(payload) > (1 << 20):
            # fragments of 1 MiB: websockets reassembles them much faster than one huge frame
            mv = memoryview(payload)
            payload = [mv[i:i + (1 << 20)] for i in range(0, len(payload), 1 << 20)]
        with self._lock:
            ws = self._ws
            if ws is None:
                raise BridgeError("closed", "not connected (reconnecting)")
            ws.send(payload)

    def _recv(self, timeout=None):
        """The next message that is not a replayed event already processed; event ``seq``s
        update :attr:`last_seq`. A lost connection raises one of :func:`_connection_errors`,
        a timeout ``TimeoutError``."""
        if self._backlog:
            return self._backlog.popleft()
        while True:
            ws = self._ws
            if ws is None:
                raise EOFError("not connected")
            msg, arrays = decode_message(ws.recv(timeout))
            if self._fresh(msg):
                return msg, arrays

    def _fresh(self, msg):
        """False for a replayed event seen before (its ``seq`` <= :attr:`last_seq`)."""
        seq = msg.get("seq")
        if isinstance(seq, int) and not isinstance(seq, bool):
            if seq <= self.last_seq:
                return False
            self.last_seq = seq
        return True

    def request(self, msg, timeout=30.0):
        rid = "gh%d" % next(self._ids)
        msg = dict(msg)
        msg["id"] = rid
        self._send(msg)
        deadline = time.time() + timeout
        while True:
            reply, arrays = self._recv(max(0.01, deadline - time.time()))
            if reply.get("re") == rid:
                if reply.get("type") == "error":
                    raise BridgeError(reply["code"], reply["message"], reply.get("path"),
                                      reply.get("details"))
                return reply
            self.pending.append((reply, arrays))

    def ping(self):
        t0 = time.time()
        self.request({"type": "ping"})
        return time.time() - t0

    def list_graphs(self):
        return self.request({"type": "list_graphs"})["graphs"]

    def describe_graph(self, name):
        return self.request({"type": "describe_graph", "graph": name})["graph"]

    def cancel(self, run_id):
        """Cancel a run (callable from another thread while :meth:`run` waits). If the
        connection is down, the cancel is sent as soon as :meth:`run` has reconnected."""
        self._cancel_wanted.add(run_id)
        try:
            self._send({"type": "cancel", "run_id": run_id})
        except Exception:  # noqa: BLE001 - resent after the reconnect
            pass

    def run(self, graph=None, inputs=None, overrides=None, run_id=None, yaml=None,
            outputs=None, on_event=None, timeout=None, resume=True):
        """Run and wait for the end. Returns a dict: ok, cancelled, outputs (plain Python),
        missing, nodes, counts, error, events, reconnects. ``on_event(msg)`` sees every event
        (and ``{"type": "reconnected", "local": True, ...}`` after a dropped connection).
        ``resume``: reconnect and resume the session when the connection drops."""
        msg, buffers = run_message(graph, inputs, overrides, run_id, yaml, outputs)
        rid = "gh%d" % next(self._ids)
        msg["id"] = rid
        run_id = msg["run_id"]
        res = {"run_id": run_id, "ok": False, "cancelled": False, "outputs": {}, "missing": [],
               "nodes": {}, "counts": {}, "error": None, "events": [], "reconnects": 0}
        accepted = False
        try:
            self._send(msg, buffers)
        except Exception as exc:  # noqa: BLE001 - re-raised unless the connection dropped
            if not (resume and connection_lost(exc)):
                raise
            accepted = self._resume_run(msg, buffers, res, on_event, accepted)
        deadline = None if timeout is None else time.time() + timeout
        hb = self.heartbeat if resume else None
        pinged = False
        try:
            while True:
                left = None if deadline is None else max(0.01, deadline - time.time())
                wait = left if hb is None else (hb if left is None else min(left, hb))
                try:
                    m, arrays = self._recv(wait)
                except Exception as exc:  # noqa: BLE001 - re-raised unless it dropped
                    if isinstance(exc, TimeoutError) and hb is not None and (
                            deadline is None or time.time() < deadline):
                        if not pinged:
                            try:
                                self._send({"type": "ping", "id": "heartbeat"})
                                pinged = True
                                continue
                            except Exception as exc2:  # noqa: BLE001
                                exc = exc2
                        else:  # no answer to the ping either: the connection is dead
                            exc = EOFError("no answer from the server in %.0f s" % (2 * hb))
                    if not (resume and connection_lost(exc)):
                        raise
                    accepted = self._resume_run(msg, buffers, res, on_event, accepted)
                    pinged = False
                    continue
                pinged = False
                if m.get("type") == "pong" and m.get("re") == "heartbeat":
                    continue
                if m.get("type") == "error" and (m.get("re") == rid or
                                                 m.get("run_id") == run_id):
                    if m.get("code") == "duplicate_run_id" and m.get("re") == rid:
                        continue  # our re-sent run after a resume: the server has it already
                    if m.get("re") == rid and m.get("run_id") is None:
                        raise BridgeError(m["code"], m["message"], m.get("path"),
                                          m.get("details"))
                    if m.get("code") != "unknown_run":  # a late cancel
                        res["error"] = "%s: %s" % (m["code"], m["message"])
                    continue
                if m.get("run_id") != run_id:
                    self.pending.append((m, arrays))
                    continue
                t = m.get("type")
                if t == "accepted":
                    accepted = True
                if t == "result":
                    res["outputs"] = dict((k, unpack_value(v, arrays))
                                          for k, v in m.get("outputs", {}).items())
                    res["missing"] = m.get("missing", [])
                    res["events"].append({"type": "result", "seq": m.get("seq")})
                else:
                    res["events"].append(m)
                if on_event is not None:
                    on_event(m)
                if t == "run_finished":
                    res["ok"] = bool(m.get("ok"))
                    res["cancelled"] = bool(m.get("cancelled"))
                    res["nodes"] = m.get("nodes", {})
                    res["counts"] = m.get("counts", {})
                    res["error"] = m.get("error") or res["error"]
                    return res
        finally:
            self._cancel_wanted.discard(run_id)

    def _resume_run(self, msg, buffers, res, on_event, accepted):
        """After a drop inside :meth:`run`: reconnect, read the replay, send the run again if
        the server never accepted it (or the session is new), resend a wanted cancel.
        Returns whether the run is known to be accepted."""
        run_id = msg["run_id"]
        attempts = len(self.reconnect_delays) + 1
        for _ in range(attempts):
            hello = self.reconnect()  # retries itself; BridgeError when it gives up
            res["reconnects"] += 1
            note = {"type": "reconnected", "local": True, "run_id": run_id,
                    "resumed": bool(hello.get("resumed")), "replayed": hello.get("replayed", 0),
                    "lost": hello.get("lost", 0), "session": hello.get("session")}
            res["events"].append(note)
            if on_event is not None:
                on_event(note)
            if not hello.get("resumed"):
                accepted = False  # a new session: the run (and its cache) are gone
            try:
                # the replay comes first, in order: keep what is new for run()'s loop and look
                # for our run's "accepted" in it
                self._backlog.clear()
                for _ in range(int(hello.get("replayed") or 0)):
                    m, arrays = decode_message(self._ws.recv(self.timeout))
                    if self._fresh(m):
                        self._backlog.append((m, arrays))
                        if m.get("run_id") == run_id and m.get("type") == "accepted":
                            accepted = True
                if not accepted:
                    self._send(msg, buffers)  # duplicate_run_id would mean it was there
                if run_id in self._cancel_wanted:
                    self._send({"type": "cancel", "run_id": run_id})
                return accepted
            except Exception as exc:  # noqa: BLE001 - re-raised unless it dropped again
                if not connection_lost(exc):
                    raise
                continue  # dropped again during the resume: once more
        raise BridgeError("closed", "the connection keeps dropping (%d attempts)" % attempts)

    def close(self):
        """Close the connection for good (a :meth:`run` waiting in another thread ends with
        ``BridgeError("closed")`` instead of reconnecting)."""
        self._closed = True
        with self._lock:
            ws, self._ws = self._ws, None
        if ws is not None:
            ws.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
