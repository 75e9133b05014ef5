"""fabflow bridge protocol v1 (1.1: the editor's messages): messages, framing, schemas, parsing.

Everything here is pure (no sockets, no engine runs) so it is shared by the server, the Python
client and the tests, and fuzzed with hypothesis. ``docs/protocol.md`` is the prose version; the
JSON Schemas in ``server/schemas/`` are generated from :data:`CLIENT_SCHEMAS` and
:data:`SERVER_SCHEMAS` (``python -m fabflow.server.protocol --write-schemas``) and a test checks
that the files are up to date.

Framing (see docs/protocol.md):

* a WebSocket **text** message is one JSON object (a message without arrays);
* a WebSocket **binary** message is self-contained::

      offset 0   4 bytes   magic b"FFW1"
      offset 4   4 bytes   uint32 little-endian H: length of the JSON header
      offset 8   H bytes   the message as UTF-8 JSON; its "buffers" list describes the arrays
                 pad       zero bytes up to a multiple of 8
      then, for every entry i of "buffers" ({"dtype": "<f8", "shape": [n, 3]}):
                 itemsize * prod(shape) bytes, little-endian, C order, then zero padding to a
                 multiple of 8

  The message's total length must be exactly that. Wire values reference the arrays with
  ``{"$array": i, "dtype": ..., "shape": ...}`` (the engine's wire codec).
"""

from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fabflow.engine.types import remap_array_refs

__all__ = [
    "PROTOCOL_VERSION", "PROTOCOL_MAJOR", "PROTOCOL_MINOR", "MAGIC", "ALLOWED_DTYPES",
    "ProtocolError", "Message", "ErrorCode", "CloseCode",
    "encode_message", "encode_message_parts", "decode_frame", "parse_message",
    "check_server_message",
    "pack_values", "unpack_values", "inline_arrays", "CLIENT_SCHEMAS", "SERVER_SCHEMAS",
    "SERVER_EVENT_TYPES", "error_message", "parse_version",
]

PROTOCOL_MAJOR = 1
PROTOCOL_MINOR = 1  # 1.1: get_graph, validate_graph, save_graph, run with model / node outputs
PROTOCOL_VERSION = f"{PROTOCOL_MAJOR}.{PROTOCOL_MINOR}"
MAGIC = b"FFW1"
_HEAD = struct.Struct("<4sI")

# Plain numeric dtypes only: no objects, no structured or big-endian dtypes.
ALLOWED_DTYPES = ("|b1", "|i1", "|u1", "<i2", "<u2", "<i4", "<u4", "<i8", "<u8",
                  "<f2", "<f4", "<f8", "<c8", "<c16")
_MAX_DIMS = 8
MAX_DEPTH = 64
"""Deepest nesting of objects and arrays a message may have (the message itself is level 1)."""
MAX_INT_DIGITS = 1000
"""Most digits an integer literal may have (Python would refuse above 4300, slowly)."""
_MAX_BUFFER_ITEMS = 2**48  # product of a buffer's non-zero dimensions


class ErrorCode:
    BAD_JSON = "bad_json"                    # a text frame (or binary header) is not JSON
    BAD_MESSAGE = "bad_message"              # JSON, but not an object with a string "type"
    UNKNOWN_TYPE = "unknown_type"            # no such client message type
    INVALID_FIELD = "invalid_field"          # a field is missing, mistyped or unknown
    BAD_FRAME = "bad_frame"                  # binary framing broken (magic, lengths, buffers)
    TOO_LARGE = "too_large"                  # message over the server's max_message_size
    HELLO_REQUIRED = "hello_required"        # first message must be hello
    VERSION_MISMATCH = "version_mismatch"    # other major version: the server closes
    UNAUTHORIZED = "unauthorized"            # wrong or missing token: the server closes
    UNKNOWN_GRAPH = "unknown_graph"
    GRAPH_INVALID = "graph_invalid"          # validation failed (details.problems)
    INLINE_NOT_ALLOWED = "inline_not_allowed"
    BAD_INPUT = "bad_input"                  # an input value cannot be decoded / wrong type
    DUPLICATE_RUN_ID = "duplicate_run_id"
    UNKNOWN_RUN = "unknown_run"
    TOO_MANY_RUNS = "too_many_runs"
    UNKNOWN_SESSION = "unknown_session"      # resume of an expired session (a new one is made)
    EDIT_NOT_ALLOWED = "edit_not_allowed"    # 1.1: save / run an edited model without the flag
    SLOW_CLIENT = "slow_client"              # events not read fast enough: the server closes
    TOO_DEEP = "too_deep"                    # objects/arrays nested beyond MAX_DEPTH
    NUMBER_TOO_LARGE = "number_too_large"    # an integer beyond MAX_INT_DIGITS, a float > 1e308
    INTERNAL = "internal"                    # a server bug; the server keeps serving

    ALL = ("bad_json", "bad_message", "unknown_type", "invalid_field", "bad_frame", "too_large",
           "too_deep", "number_too_large",
           "hello_required", "version_mismatch", "unauthorized", "unknown_graph",
           "graph_invalid", "inline_not_allowed", "bad_input", "duplicate_run_id",
           "unknown_run", "too_many_runs", "unknown_session", "slow_client", "internal",
           "edit_not_allowed")


class CloseCode:
    """WebSocket close codes the server uses (besides 1000 normal, 1009 message too big)."""

    UNAUTHORIZED = 4001
    VERSION_MISMATCH = 4002
    HELLO_TIMEOUT = 4003
    SLOW_CLIENT = 4004
    SHUTDOWN = 1001


class ProtocolError(Exception):
    """A message the server refuses: becomes an ``error`` message (code, message, path)."""

    def __init__(self, code: str, message: str, path: str | None = None,
                 re_id: Any = None, details: dict | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.path = path
        self.re_id = re_id
        self.details = details

    def to_message(self, **extra: Any) -> dict:
        return error_message(self.code, self.message, self.path, self.re_id, self.details,
                             **extra)


def error_message(code: str, message: str, path: str | None = None, re_id: Any = None,
                  details: dict | None = None, **extra: Any) -> dict:
    msg: dict = {"type": "error", "code": code, "message": message}
    if path is not None:
        msg["path"] = path
    if re_id is not None:
        msg["re"] = re_id
    if details:
        msg["details"] = details
    msg.update({k: v for k, v in extra.items() if v is not None})
    return msg


@dataclass
class Message:
    """A parsed client message: the JSON object and the arrays of its binary frame."""

    type: str
    data: dict
    arrays: list[np.ndarray] = field(default_factory=list)

    @property
    def id(self) -> Any:
        return self.data.get("id")


def parse_version(v: Any) -> tuple[int, int] | None:
    if not isinstance(v, str):
        return None
    m = re.fullmatch(r"(\d{1,6})\.(\d{1,6})", v)
    return (int(m.group(1)), int(m.group(2))) if m else None


# ---------------------------------------------------------------------------------------------
# schemas (JSON Schema 2020-12). Source of truth; server/schemas/*.json are generated from it.
_SCHEMA_URI = "https://json-schema.org/draft/2020-12/schema"
_ID = {"oneOf": [{"type": "string", "maxLength": 128}, {"type": "integer"}],
       "description": "client-chosen request id, echoed as 're' in the reply"}
_RE = {"oneOf": [{"type": "string", "maxLength": 128}, {"type": "integer"}],
       "description": "the id of the request this message answers"}
_RUN_ID = {"type": "string", "pattern": r"^[A-Za-z0-9._:\-]{1,128}$"}
_NAME = {"type": "string", "minLength": 1, "maxLength": 256}
_BUFFERS = {
    "type": "array", "maxItems": 100000,
    "description": "arrays that follow the JSON header in a binary frame, in order",
    "items": {"type": "object", "additionalProperties": False, "required": ["dtype", "shape"],
              "properties": {"dtype": {"enum": list(ALLOWED_DTYPES)},
                             "shape": {"type": "array", "maxItems": _MAX_DIMS,
                                       "items": {"type": "integer", "minimum": 0}}}},
}
_WIRE_VALUE = {
    "type": "object", "required": ["value"], "additionalProperties": False,
    "description": "a value as encoded by fabflow.engine.types.to_wire; '$array': i indexes "
                   "'buffers'; {'$data': [numbers], 'dtype', 'shape'} is an inline JSON array",
    "properties": {"value": {}},
}
_MODEL = {"type": "object", "maxProperties": 64,
          "description": "1.1: a graph as plain JSON, the YAML file parsed as written: fabflow, "
                         "name, description, inputs, nodes {id: {type, in, params}}, outputs, "
                         "ui {nodes: {id: [x, y]}, camera: {position, target}}"}


def _obj(type_: str, props: dict, required: tuple = (), title: str = "", extra: bool = False,
         **kw: Any) -> dict:
    return {
        "$schema": _SCHEMA_URI, "$id": f"fabflow-protocol-v1/{type_}", "title": title or type_,
        "type": "object", "additionalProperties": extra,
        "required": ["type", *required],
        "properties": {"type": {"const": type_}, **props}, **kw,
    }


CLIENT_SCHEMAS: dict[str, dict] = {
    "hello": _obj("hello", {
        "id": _ID,
        "version": {"type": "string", "pattern": r"^\d{1,6}\.\d{1,6}$"},
        "client": {"type": "string", "maxLength": 256},
        "capabilities": {"type": "array", "maxItems": 64,
                         "items": {"type": "string", "maxLength": 64}},
        "token": {"type": "string", "maxLength": 4096},
        "session": {"type": "string", "maxLength": 128},
        "last_seq": {"type": "integer", "minimum": 0},
    }, ("version",), "client hello: first message of every connection"),
    "list_graphs": _obj("list_graphs", {"id": _ID}),
    "describe_graph": _obj("describe_graph", {"id": _ID, "graph": _NAME}, ("graph",)),
    "list_nodes": _obj("list_nodes", {"id": _ID}),
    "run": _obj("run", {
        "id": _ID,
        "run_id": _RUN_ID,
        "graph": _NAME,
        "yaml": {"type": "string", "maxLength": 1 << 20},
        "inputs": {"type": "object", "additionalProperties": _WIRE_VALUE,
                   "propertyNames": {"pattern": r"^[A-Za-z_][A-Za-z0-9_\-]{0,127}$"}},
        "overrides": {"type": "object", "propertyNames": {"maxLength": 300}},
        "model": _MODEL,
        "outputs": {"type": "array", "items": _NAME, "minItems": 1, "maxItems": 1000,
                    "description": "graph outputs, node ports (node.port), nodes (their "
                                   "first output) or graph inputs ($name); at least one (omit "
                                   "the field for every graph output: an empty list would "
                                   "silently mean all, optimizers included)"},
        "array_encoding": {"enum": ["binary", "json"]},
        "buffers": _BUFFERS,
    }, (), "start a run", oneOf=[{"required": ["graph"]}, {"required": ["yaml"]}]),
    "get_graph": _obj("get_graph", {"id": _ID, "graph": _NAME}, ("graph",),
                      "1.1: a graph file's source, its model and every node's ports"),
    "validate_graph": _obj("validate_graph", {"id": _ID, "graph": _NAME, "model": _MODEL}, (),
                           "1.1: the engine's problems of an edited graph, per node and field",
                           anyOf=[{"required": ["graph"]}, {"required": ["model"]}]),
    "save_graph": _obj("save_graph", {"id": _ID, "graph": _NAME, "model": _MODEL},
                       ("graph", "model"), "1.1: write an edited graph back to its file"),
    "render_graph": _obj("render_graph", {"id": _ID, "graph": _NAME, "model": _MODEL},
                         ("graph", "model"), "1.1: the text save_graph would write, unwritten"),
    "cancel": _obj("cancel", {"id": _ID, "run_id": _RUN_ID}, ("run_id",)),
    "ping": _obj("ping", {"id": _ID, "data": {}}),
}

_PORTS = {"type": "object", "required": ["inputs", "outputs"], "properties": {
    "inputs": {"type": "object", "additionalProperties": {"type": "string"}},
    "outputs": {"type": "object", "additionalProperties": {"type": "string"}},
    "mapped": {"type": "boolean"}}}
_PROBLEM = {"type": "object", "required": ["node", "field", "message"], "properties": {
    "node": {"type": ["string", "null"]}, "field": {"type": ["string", "null"]},
    "message": {"type": "string"}, "severity": {"enum": ["error", "warning"]},
    "line": {"type": "integer"}, "column": {"type": "integer"}, "file": {"type": "string"}}}
_EVENT = {"seq": {"type": "integer", "minimum": 1}, "run_id": _RUN_ID, "time": {"type": "number"}}
_EV_REQ = ("seq", "run_id", "time")
_NODE = {"type": "string"}
_NUM_OR_NULL = {"type": ["number", "null"]}

SERVER_SCHEMAS: dict[str, dict] = {
    "hello": _obj("hello", {
        "re": _RE, "version": {"type": "string"}, "server": {"type": "string"},
        "capabilities": {"type": "array", "items": {"type": "string"}},
        "session": {"type": "string"}, "resumed": {"type": "boolean"},
        "replayed": {"type": "integer", "minimum": 0}, "lost": {"type": "integer", "minimum": 0},
        "last_seq": {"type": "integer", "minimum": 0},
        "max_message_size": {"type": "integer"}, "allow_inline": {"type": "boolean"},
        "allow_edit": {"type": "boolean"}, "grace_seconds": {"type": "number"},
    }, ("version", "server", "capabilities", "session", "resumed", "max_message_size",
        "allow_inline"), "server hello: the reply to the client's hello"),
    "graphs": _obj("graphs", {"re": _RE, "graphs": {"type": "array", "items": {
        "type": "object", "required": ["name", "file"], "additionalProperties": False,
        "properties": {"name": {"type": "string"}, "file": {"type": "string"},
                       "title": {"type": "string"}, "description": {"type": "string"},
                       "error": {"type": "string"}}}}}, ("graphs",)),
    "graph": _obj("graph", {"re": _RE, "name": {"type": "string"}, "graph": {
        "type": "object", "required": ["name", "description", "inputs", "params", "outputs"],
        "properties": {"name": {"type": "string"}, "description": {"type": "string"},
                       "inputs": {"type": "array", "items": {"type": "object",
                                  "required": ["name", "type"]}},
                       "params": {"type": "array", "items": {"type": "object",
                                  "required": ["node", "name", "type"]}},
                       "outputs": {"type": "array", "items": {"type": "object",
                                   "required": ["name", "type"]}}}}}, ("name", "graph")),
    "nodes": _obj("nodes", {"re": _RE, "nodes": {"type": "array", "items": {
        "type": "object", "required": ["name", "version", "inputs", "params", "outputs"]}}},
        ("nodes",)),
    "graph_source": _obj("graph_source", {
        "re": _RE, "name": {"type": "string"}, "file": {"type": "string"},
        "yaml": {"type": "string"}, "model": {"type": ["object", "null"]},
        "editable": {"type": "boolean"},
        "ports": {"type": "object", "additionalProperties": _PORTS},
        "subgraphs": {"type": "object", "additionalProperties": {"type": "string"}},
        "problems": {"type": "array", "items": _PROBLEM},
        "warnings": {"type": "array", "items": _PROBLEM}},
        ("name", "file", "yaml", "model", "editable", "ports", "subgraphs"),
        "1.1: the reply to get_graph"),
    "validation": _obj("validation", {
        "re": _RE, "ok": {"type": "boolean"},
        "problems": {"type": "array", "items": _PROBLEM},
        "warnings": {"type": "array", "items": _PROBLEM},
        "ports": {"type": "object", "additionalProperties": _PORTS}},
        ("ok", "problems"), "1.1: the reply to validate_graph"),
    "saved": _obj("saved", {"re": _RE, "name": {"type": "string"}, "file": {"type": "string"},
                            "yaml": {"type": "string"}, "changed": {"type": "boolean"}},
                  ("name", "file", "yaml"), "1.1: the reply to save_graph"),
    "rendered": _obj("rendered", {"re": _RE, "name": {"type": "string"},
                                  "file": {"type": "string"}, "yaml": {"type": "string"},
                                  "changed": {"type": "boolean"},
                                  "problems": {"type": "array", "items": _PROBLEM}},
                     ("name", "file", "yaml"), "1.1: the reply to render_graph"),
    "pong": _obj("pong", {"re": _RE, "time": {"type": "number"}, "data": {}}, ("time",)),
    "ack": _obj("ack", {"re": _RE, "of": {"enum": ["cancel"]}, "run_id": _RUN_ID},
                ("of", "run_id")),
    "error": _obj("error", {
        "re": _RE, "code": {"enum": list(ErrorCode.ALL)}, "message": {"type": "string"},
        "path": {"type": "string"}, "run_id": {"type": "string"},
        "details": {"type": "object"}}, ("code", "message")),
    # -- run events: all carry seq (per session, strictly increasing), run_id and time --------
    "accepted": _obj("accepted", {**_EVENT, "re": _RE, "graph": {"type": "string"},
                                  "queued": {"type": "boolean"}}, _EV_REQ + ("graph",)),
    "run_started": _obj("run_started", {**_EVENT}, _EV_REQ),
    "node_started": _obj("node_started", {**_EVENT, "node": _NODE}, _EV_REQ + ("node",)),
    "node_progress": _obj("node_progress", {
        **_EVENT, "node": _NODE, "fraction": {"type": "number", "minimum": 0, "maximum": 1},
        "message": {"type": ["string", "null"]}}, _EV_REQ + ("node", "fraction")),
    "node_finished": _obj("node_finished", {
        **_EVENT, "node": _NODE, "cached": {"type": "boolean"}, "seconds": _NUM_OR_NULL,
        "unchanged": {"type": "boolean", "description": "1.1: recomputed to the same outputs "
                                                        "as its previous run (early cutoff)"},
        "items": {"type": "integer", "minimum": 0,
                  "description": "1.1: a mapped node's number of items"},
        "items_cached": {"type": "integer", "minimum": 0}},
        _EV_REQ + ("node", "cached")),
    "node_failed": _obj("node_failed", {**_EVENT, "node": _NODE, "error": {"type": "string"}},
                        _EV_REQ + ("node", "error")),
    "node_skipped": _obj("node_skipped", {**_EVENT, "node": _NODE,
                                          "reason": {"type": ["string", "null"]}},
                         _EV_REQ + ("node",)),
    "warning": _obj("warning", {**_EVENT, "node": {"type": ["string", "null"]},
                                "message": {"type": "string"}}, _EV_REQ + ("message",)),
    "result": _obj("result", {
        **_EVENT, "outputs": {"type": "object", "additionalProperties": _WIRE_VALUE},
        "missing": {"type": "array", "items": {"type": "string"}},
        "array_encoding": {"enum": ["binary", "json"]}, "buffers": _BUFFERS},
        _EV_REQ + ("outputs",)),
    "cancelled": _obj("cancelled", {**_EVENT, "reason": {"type": "string"}}, _EV_REQ),
    "run_finished": _obj("run_finished", {
        **_EVENT, "ok": {"type": "boolean"}, "cancelled": {"type": "boolean"},
        "seconds": {"type": "number"}, "error": {"type": "string"},
        "nodes": {"type": "object", "additionalProperties": {
            "type": "object", "required": ["state"], "properties": {
                "state": {"type": "string"}, "cached": {"type": ["boolean", "null"]},
                "unchanged": {"type": "boolean"}, "items": {"type": "integer"},
                "items_cached": {"type": "integer"}, "seconds": _NUM_OR_NULL,
                "error": {"type": ["string", "null"]}}}},
        "counts": {"type": "object", "additionalProperties": {"type": "integer"}}},
        _EV_REQ + ("ok", "cancelled")),
}

SERVER_EVENT_TYPES = ("accepted", "run_started", "node_started", "node_progress",
                      "node_finished", "node_failed", "node_skipped", "warning", "result",
                      "cancelled", "run_finished")

_VALIDATORS: dict[tuple[str, str], Any] = {}


def _validator(side: str, type_: str) -> Any:
    key = (side, type_)
    v = _VALIDATORS.get(key)
    if v is None:
        import jsonschema

        schema = (CLIENT_SCHEMAS if side == "client" else SERVER_SCHEMAS)[type_]
        cls = jsonschema.validators.validator_for(schema)
        v = _VALIDATORS[key] = cls(schema)
    return v


def _pointer(path: Any) -> str:
    parts = [str(p).replace("~", "~0").replace("/", "~1") for p in path]
    return "/" + "/".join(parts) if parts else ""


def _schema_error(type_: str, data: dict, side: str = "client") -> ProtocolError | None:
    """The most useful schema violation of ``data`` as a ProtocolError, or None."""
    v = _validator(side, type_)
    errors = list(v.iter_errors(data))
    if not errors:
        return None
    import jsonschema.exceptions

    err = jsonschema.exceptions.best_match(errors)
    path = list(err.absolute_path)
    if err.validator == "additionalProperties":
        extra = sorted(set(err.instance) - set(err.schema.get("properties", {})), key=str) \
            if isinstance(err.instance, dict) else []
        name = (extra or ["?"])[0]
        known = sorted(err.schema.get("properties", {}))
        return ProtocolError(ErrorCode.INVALID_FIELD,
                             f"unknown field {name!r} in {type_} (known: {', '.join(known)})",
                             _pointer([*path, name]))
    if err.validator == "required":
        missing = [r for r in err.validator_value if r not in err.instance]
        name = missing[0] if missing else "?"
        return ProtocolError(ErrorCode.INVALID_FIELD, f"{type_}: missing field {name!r}",
                             _pointer([*path, name]))
    if err.validator == "oneOf" and not path and type_ == "run":
        both = "graph" in data and "yaml" in data
        return ProtocolError(ErrorCode.INVALID_FIELD,
                             "run: give either 'graph' (a name) or 'yaml' (inline), "
                             + ("not both" if both else "one is required"),
                             "/yaml" if both else "/graph")
    msg = err.message
    if len(msg) > 300:
        msg = msg[:300] + "..."
    return ProtocolError(ErrorCode.INVALID_FIELD, f"{type_}: field {_pointer(path) or '/'}: "
                         f"{msg}", _pointer(path))


def check_server_message(data: dict) -> list[str]:
    """Schema problems of a message the server sent (empty list = valid). For tests/clients."""
    t = data.get("type") if isinstance(data, dict) else None
    if t not in SERVER_SCHEMAS:
        return [f"unknown server message type {t!r}"]
    return [f"{_pointer(e.absolute_path)}: {e.message}"
            for e in _validator("server", t).iter_errors(data)]


# ---------------------------------------------------------------------------------------------
# framing
def _pad8(n: int) -> int:
    return (-n) % 8


def encode_message(msg: dict, arrays: list[np.ndarray] | None = None) -> str | bytes:
    """A message as one WebSocket payload: JSON text, or the binary framing when it has arrays.

    ``msg`` must not contain "buffers"; it is filled in from ``arrays``.
    """
    if not arrays:
        return json.dumps(msg, separators=(",", ":"), allow_nan=True)
    return b"".join(encode_message_parts(msg, arrays))


def encode_message_parts(msg: dict, arrays: list[np.ndarray]) -> list:
    """The binary framing as a list of bytes-like parts (arrays are not copied)."""
    bufs = []
    arrs = []
    for a in arrays:
        a = np.ascontiguousarray(a)
        if a.dtype.byteorder == ">" or (a.dtype.byteorder == "=" and not _LITTLE):
            a = a.astype(a.dtype.newbyteorder("<"))
        ds = a.dtype.str
        if ds not in ALLOWED_DTYPES:
            raise TypeError(f"arrays of dtype {ds} cannot travel on the wire "
                            f"(allowed: {', '.join(ALLOWED_DTYPES)})")
        bufs.append({"dtype": ds, "shape": list(a.shape)})
        arrs.append(a)
    header = json.dumps({**msg, "buffers": bufs}, separators=(",", ":"),
                        allow_nan=True).encode()
    parts: list = [_HEAD.pack(MAGIC, len(header)), header]
    if _pad8(8 + len(header)):
        parts.append(b"\0" * _pad8(8 + len(header)))
    for a in arrs:
        if a.nbytes:
            parts.append(memoryview(a.reshape(-1)).cast("B"))
        if _pad8(a.nbytes):
            parts.append(b"\0" * _pad8(a.nbytes))
    return _fragments(parts)


FRAGMENT_BYTES = 1 << 20


def _fragments(parts: list) -> list:
    """Regroup parts into WebSocket fragments of about 1 MiB: small parts are joined, big
    arrays sliced (views, no copy). websockets reassembles many moderate frames far faster
    than one huge frame, and accepts at most 4096 fragments per message."""
    total = sum(len(p) if not isinstance(p, memoryview) else p.nbytes for p in parts)
    chunk = max(FRAGMENT_BYTES, -(-total // 2048))
    out: list = []
    small: list = []
    small_n = 0
    for p in parts:
        n = p.nbytes if isinstance(p, memoryview) else len(p)
        if n < 65536:
            small.append(bytes(p))
            small_n += n
            if small_n >= 65536:
                out.append(b"".join(small))
                small, small_n = [], 0
            continue
        if small:
            out.append(b"".join(small))
            small, small_n = [], 0
        mv = p if isinstance(p, memoryview) else memoryview(p)
        for i in range(0, n, chunk):
            out.append(mv[i:i + chunk])
    if small:
        out.append(b"".join(small))
    return out


_LITTLE = np.little_endian


def decode_frame(data: str | bytes | bytearray | memoryview, max_size: int | None = None
                 ) -> tuple[Any, list[np.ndarray]]:
    """Split one WebSocket payload into (decoded JSON, arrays). Raises ProtocolError.

    Arrays are zero-copy read-only views into ``data``.
    """
    if max_size is not None and len(data) > max_size:
        raise ProtocolError(ErrorCode.TOO_LARGE,
                            f"message of {len(data)} bytes exceeds the limit of {max_size}")
    if isinstance(data, str):
        try:
            return _loads(data), []
        except (ValueError, RecursionError) as exc:
            raise ProtocolError(ErrorCode.BAD_JSON, f"not valid JSON: {_short(exc)}") from None
    buf = memoryview(data).cast("B") if not isinstance(data, bytes) else data
    n = len(buf)
    if n < 8:
        raise ProtocolError(ErrorCode.BAD_FRAME,
                            f"binary frame of {n} bytes is shorter than its 8-byte prefix "
                            "(magic 'FFW1' + header length)")
    magic, hlen = _HEAD.unpack_from(buf, 0)
    if magic != MAGIC:
        raise ProtocolError(ErrorCode.BAD_FRAME,
                            f"binary frame does not start with the magic b'FFW1' (got {magic!r});"
                            " every binary message carries its own JSON header")
    if 8 + hlen > n:
        raise ProtocolError(ErrorCode.BAD_FRAME,
                            f"binary frame declares a {hlen}-byte header but only {n - 8} bytes "
                            "follow the prefix")
    try:
        obj = _loads(bytes(buf[8:8 + hlen]).decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise ProtocolError(ErrorCode.BAD_JSON,
                            f"binary frame header is not valid JSON: {_short(exc)}") from None
    if not isinstance(obj, dict):
        raise ProtocolError(ErrorCode.BAD_MESSAGE,
                            "a message must be a JSON object with a 'type' field")
    specs = obj.get("buffers", [])
    if not isinstance(specs, list):
        raise ProtocolError(ErrorCode.BAD_FRAME, "'buffers' must be a list", "/buffers")
    offset = 8 + hlen + _pad8(8 + hlen)
    arrays: list[np.ndarray] = []
    for i, spec in enumerate(specs):
        dtype, shape = _buffer_spec(spec, i)
        count = math.prod(shape)
        nbytes = count * dtype.itemsize
        if offset + nbytes > n:
            raise ProtocolError(
                ErrorCode.BAD_FRAME,
                f"buffer {i} ({spec['dtype']} {list(shape)}) needs {nbytes} bytes at offset "
                f"{offset}, but the frame has {n} bytes", f"/buffers/{i}")
        a = np.frombuffer(buf, dtype=dtype, count=count, offset=offset).reshape(shape)
        arrays.append(a)
        offset += nbytes + _pad8(nbytes)
    if offset != n and not (specs == [] and offset >= n):
        raise ProtocolError(ErrorCode.BAD_FRAME,
                            f"binary frame has {n} bytes but its header and buffers account for "
                            f"{offset} (each part is padded to a multiple of 8)")
    return obj, arrays


def _buffer_spec(spec: Any, i: int) -> tuple[np.dtype, tuple[int, ...]]:
    path = f"/buffers/{i}"
    if not isinstance(spec, dict) or set(spec) != {"dtype", "shape"}:
        raise ProtocolError(ErrorCode.BAD_FRAME,
                            f"buffer {i} must be {{\"dtype\": ..., \"shape\": [...]}}", path)
    ds, shape = spec["dtype"], spec["shape"]
    if not isinstance(ds, str) or ds not in ALLOWED_DTYPES:
        raise ProtocolError(ErrorCode.BAD_FRAME,
                            f"buffer {i}: dtype {ds!r} not allowed (use one of "
                            f"{', '.join(ALLOWED_DTYPES)})", path + "/dtype")
    if (not isinstance(shape, list) or len(shape) > _MAX_DIMS
            or not all(isinstance(d, int) and not isinstance(d, bool) and 0 <= d < 2**40
                       for d in shape)):
        raise ProtocolError(ErrorCode.BAD_FRAME,
                            f"buffer {i}: shape must be a list of at most {_MAX_DIMS} "
                            "non-negative integers", path + "/shape")
    if math.prod(max(d, 1) for d in shape) > _MAX_BUFFER_ITEMS:
        raise ProtocolError(ErrorCode.BAD_FRAME,
                            f"buffer {i}: shape {shape} is too large (the product of its "
                            f"non-zero dimensions may be at most 2**48)", path + "/shape")
    return np.dtype(ds), tuple(shape)


class _Refused(Exception):
    """Raised from inside json.loads' hooks: a literal the protocol refuses."""

    def __init__(self, code: str, what: str, token: str) -> None:
        super().__init__(what)
        self.code, self.what, self.token = code, what, token


def _parse_constant(s: str) -> float:
    raise _Refused(ErrorCode.BAD_JSON,
                   f"{s} is not JSON (standard JSON has no NaN or Infinity: send null, or the "
                   "value in a binary buffer)", s)


# number literals that may be too large: long integers, long mantissas, 3+ digit exponents
_LOCATE_MAX = 2**20  # bytes of text :func:`_locate` scans for a JSON Pointer
_EXP3 = re.compile(r"[eE]\+?\d{3}")


def _suspect_numbers(text: str) -> bool:
    """Whether ``text`` may hold a number literal beyond the limits: an exponent of 3+ digits,
    or a run of 300+ digits (numpy over the bytes: Python's regex takes ~0.2 s per MB)."""
    if ("e" in text or "E" in text) and _EXP3.search(text):
        return True
    b = np.frombuffer(text.encode("utf-8", "surrogatepass"), dtype=np.uint8)
    if b.size < 300:
        return False
    d = ((b >= 48) & (b <= 57)).view(np.int8)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], d, [0]))))
    return bool(edges.size) and int((edges[1::2] - edges[0::2]).max()) >= 300


_BIG_NUMBER = re.compile(r"(?P<int>-?\d{" + str(MAX_INT_DIGITS + 1) + r",})(?![.eE\d])"
                         r"|-?\d+(?:\.\d+)?[eE]\+?\d{3,}"
                         r"|-?\d{300,}(?:\.\d+(?:[eE][+-]?\d+)?|[eE][+-]?\d+)")
_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)
_TOKEN = re.compile(r'\s*(?:(?P<s>"(?:[^"\\]|\\.)*")|(?P<p>[\[\]{},:])|(?P<v>[^\s\[\]{},:"]+))',
                    re.S)


def _depth_exceeded(text: str) -> bool:
    """Whether objects/arrays nest deeper than MAX_DEPTH, without recursion: strings are
    blanked out (one regex pass), then the nesting level is a running sum of brackets."""
    if text.count("[") + text.count("{") <= MAX_DEPTH:
        return False
    skeleton = _STRING.sub("", text).encode("utf-8", "replace")
    b = np.frombuffer(skeleton, dtype=np.uint8)
    step = (np.isin(b, (ord("["), ord("{"))).astype(np.int32)
            - np.isin(b, (ord("]"), ord("}"))).astype(np.int32))
    return bool(step.size) and int(np.cumsum(step).max()) > MAX_DEPTH


def _pointer_of(parts: list) -> str:
    return "".join("/" + str(p).replace("~", "~0").replace("/", "~1")
                   for p in parts if p is not None)


def _locate(text: str, token: str | None, partial: bool = False) -> str | None:
    """JSON Pointer of the first container deeper than MAX_DEPTH (``token`` None) or of the
    first scalar literal ``token`` ("" for the root; None: not found). A flat token scan (no
    recursion); only on error paths. ``partial``: the token may be part of a literal."""
    if len(text) > _LOCATE_MAX:  # the flat scan runs ~0.3 MB/s: no pointer for big messages
        return ""
    stack: list[list] = []  # [kind, key or index]
    pos = 0
    for m in _TOKEN.finditer(text):
        if m.start() != pos:
            return None
        pos = m.end()
        p = m.group("p")
        if p in ("{", "["):
            if token is None and len(stack) >= MAX_DEPTH:
                return _pointer_of([f[1] for f in stack])
            stack.append(["o", None] if p == "{" else ["a", 0])
        elif p in ("}", "]"):
            if stack:
                stack.pop()
        elif p == ",":
            if stack:
                if stack[-1][0] == "a":
                    stack[-1][1] += 1
                else:
                    stack[-1][1] = None
        elif p == ":":
            pass
        elif m.group("s") is not None:
            if stack and stack[-1][0] == "o" and stack[-1][1] is None:
                try:
                    stack[-1][1] = json.loads(m.group("s"))
                except ValueError:
                    return None
        elif m.group("v") == token or (partial and token and token in (m.group("v") or "")):
            return _pointer_of([f[1] for f in stack])
    return None


def _loads(text: str) -> Any:
    """Standard JSON within the protocol's limits (docs/protocol.md, *Limits*): nesting at
    most MAX_DEPTH levels, integers of at most MAX_INT_DIGITS digits, finite numbers, no
    NaN/Infinity. The limits are checked while parsing, before any recursive walk; a
    refusal is a ProtocolError with the JSON Pointer of the offending value."""
    if _depth_exceeded(text):
        raise ProtocolError(ErrorCode.TOO_DEEP,
                            f"objects and arrays are nested deeper than {MAX_DEPTH} levels",
                            _locate(text, None) or None)
    suspects = _BIG_NUMBER.finditer(text) if _suspect_numbers(text) else ()
    for m in suspects:  # candidates (in strings too): C speed, no per-number hooks
        token, what = m.group(0), None
        digits = len(token.lstrip("-"))
        if m.group("int") is not None and digits > MAX_INT_DIGITS:
            what = f"an integer of {digits} digits (at most {MAX_INT_DIGITS})"
        elif m.group("int") is None and not math.isfinite(float(token)):
            what = (f"the number {token[:40]}{'...' if len(token) > 40 else ''} is beyond the "
                    "range of a double (about 1.8e308)")
        if what is not None:
            where = _locate(text, token, partial=True)
            if where == "" and len(text) > _LOCATE_MAX:
                # too big to scan for where the candidate stands (it may lie inside a string,
                # e.g. base64 text): the parser's own number hooks decide
                return _loads_checking_numbers(text)
            if where is not None:  # a number, not digits inside a string
                raise ProtocolError(ErrorCode.NUMBER_TOO_LARGE, f"not accepted: {what}",
                                    where or None)
    try:
        return json.loads(text, parse_constant=_parse_constant)
    except _Refused as r:
        raise ProtocolError(r.code, f"not accepted: {r.what}",
                            _locate(text, r.token) or None) from None


def _checked_int(s: str) -> int:
    if len(s.lstrip("-")) > MAX_INT_DIGITS:
        raise _Refused(ErrorCode.NUMBER_TOO_LARGE, f"an integer of {len(s.lstrip('-'))} digits "
                       f"(at most {MAX_INT_DIGITS})", s)
    return int(s)


def _checked_float(s: str) -> float:
    x = float(s)
    if not math.isfinite(x):
        raise _Refused(ErrorCode.NUMBER_TOO_LARGE, f"the number {s[:40]}"
                       f"{'...' if len(s) > 40 else ''} is beyond the range of a double (about "
                       "1.8e308)", s)
    return x


def _loads_checking_numbers(text: str) -> Any:
    """json.loads with a hook on every number literal (slower; for big texts whose suspect
    digits could not be located): only real number literals are refused, with no pointer."""
    try:
        return json.loads(text, parse_constant=_parse_constant, parse_int=_checked_int,
                          parse_float=_checked_float)
    except _Refused as r:
        raise ProtocolError(r.code, f"not accepted: {r.what}", None) from None


def _short(exc: BaseException) -> str:
    s = str(exc)
    return s if len(s) < 200 else s[:200] + "..."


def parse_message(data: str | bytes, max_size: int | None = None) -> Message:
    """Decode and validate one client payload. Raises :class:`ProtocolError`, nothing else
    (for any input: the hypothesis fuzz test holds it to that)."""
    try:
        return _parse_message(data, max_size)
    except ProtocolError:
        raise
    except Exception as exc:  # noqa: BLE001 - a parser bug must not take the connection down
        raise ProtocolError(ErrorCode.BAD_MESSAGE,
                            f"message could not be parsed: {type(exc).__name__}: {_short(exc)}"
                            ) from None


def _parse_message(data: str | bytes, max_size: int | None) -> Message:
    obj, arrays = decode_frame(data, max_size)
    if not isinstance(obj, dict):
        raise ProtocolError(ErrorCode.BAD_MESSAGE,
                            f"a message must be a JSON object with a 'type' field, got "
                            f"{type(obj).__name__}")
    re_id = obj.get("id")
    if not (isinstance(re_id, int) and not isinstance(re_id, bool)
            or isinstance(re_id, str) and len(re_id) <= 128):
        re_id = None
    t = obj.get("type")
    if not isinstance(t, str):
        raise ProtocolError(ErrorCode.BAD_MESSAGE,
                            "a message must be a JSON object with a string 'type' field",
                            "/type", re_id)
    if t not in CLIENT_SCHEMAS:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE,
                            f"unknown message type {t[:64]!r} (known: "
                            f"{', '.join(sorted(CLIENT_SCHEMAS))})", "/type", re_id)
    if isinstance(data, str) and "buffers" in obj:
        raise ProtocolError(ErrorCode.BAD_FRAME,
                            "'buffers' is only allowed in binary frames", "/buffers", re_id)
    err = _schema_error(t, obj)
    if err is not None:
        err.re_id = re_id
        raise err
    return Message(t, obj, arrays)


# ---------------------------------------------------------------------------------------------
# values <-> wire values with message-wide array indices
def pack_values(values: dict[str, Any], array_encoding: str = "binary",
                to_wire: Any = None) -> tuple[dict[str, dict], list[np.ndarray]]:
    """Encode ``{name: value}`` with the engine's wire codec into one array list.

    Returns ``({name: {"value": ...}}, arrays)`` where ``$array`` indices are message-wide.
    With ``array_encoding="json"`` arrays are inlined as ``{"$data": [...], ...}`` and the
    list is empty (the slow baseline; for clients without binary support and benchmarks).
    """
    if to_wire is None:
        from fabflow.engine.types import to_wire
    out: dict[str, dict] = {}
    arrays: list[np.ndarray] = []
    for name, value in values.items():
        header, sub = to_wire(value)
        base = len(arrays)
        if array_encoding == "json":
            out[name] = remap_array_refs(header, lambda r, sub=sub: _json_array(r, sub))
        else:
            arrays.extend(sub)
            out[name] = remap_array_refs(header, lambda r, base=base: {**r, "$array": r["$array"]
                                                                 + base}) if base else header
    return out, arrays


def _json_array(ref: dict, arrays: list[np.ndarray]) -> dict:
    a = arrays[ref["$array"]]
    data = a.reshape(-1)
    if a.dtype.kind == "c":
        data = np.stack([data.real, data.imag], axis=-1).reshape(-1)
    return {"$data": data.tolist(), "dtype": a.dtype.str, "shape": list(a.shape)}


def inline_arrays(value: Any, arrays: list[np.ndarray], path: str) -> Any:
    """Replace inline ``{"$data": [...], "dtype", "shape"}`` arrays by ``$array`` references
    (appending to ``arrays``) and check every ``$array`` reference. Raises ProtocolError."""
    n_bin = len(arrays)

    def walk(x: Any, p: str) -> Any:
        if isinstance(x, dict):
            if "$data" in x:
                return _from_json_array(x, p)
            if "$array" in x:
                i = x["$array"]
                if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < n_bin:
                    raise ProtocolError(ErrorCode.BAD_INPUT,
                                        f"array reference {i!r} out of range (the message has "
                                        f"{n_bin} buffers)", p + "/$array")
                return x
            return {k: walk(y, f"{p}/{k}") for k, y in x.items()}
        if isinstance(x, list):
            return [walk(y, f"{p}/{j}") for j, y in enumerate(x)]
        return x

    def _from_json_array(x: dict, p: str) -> dict:
        ds = x.get("dtype", "<f8")
        shape = x.get("shape")
        data = x["$data"]
        if ds not in ALLOWED_DTYPES:
            raise ProtocolError(ErrorCode.BAD_INPUT, f"inline array dtype {ds!r} not allowed",
                                p + "/dtype")
        if not isinstance(data, list):
            raise ProtocolError(ErrorCode.BAD_INPUT, "'$data' must be a list of numbers",
                                p + "/$data")
        dt = np.dtype(ds)
        try:
            flat = np.asarray(data, dtype=np.float64 if dt.kind == "c" else dt).reshape(-1)
            if dt.kind == "c":
                flat = (flat[0::2] + 1j * flat[1::2]).astype(dt)
        except (ValueError, TypeError, OverflowError) as exc:
            raise ProtocolError(ErrorCode.BAD_INPUT, f"inline array: {_short(exc)}",
                                p + "/$data") from None
        if shape is None:
            shape = [flat.size]
        if (not isinstance(shape, list) or len(shape) > _MAX_DIMS
                or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0
                           for d in shape) or math.prod(shape) != flat.size):
            raise ProtocolError(ErrorCode.BAD_INPUT,
                                f"inline array: shape {shape!r} does not fit {flat.size} items",
                                p + "/shape")
        arrays.append(flat.reshape(shape))
        return {"$array": len(arrays) - 1, "dtype": dt.str, "shape": list(shape)}

    return walk(value, path)


def unpack_values(wire: dict[str, dict], arrays: list[np.ndarray], from_wire: Any = None,
                  path: str = "/outputs") -> dict[str, Any]:
    """Inverse of :func:`pack_values` (accepts inline JSON arrays too)."""
    if from_wire is None:
        from fabflow.engine.types import from_wire
    arrays = list(arrays)
    out = {}
    for name, header in wire.items():
        h = inline_arrays(header, arrays, f"{path}/{name}")
        out[name] = from_wire(h, arrays)
    return out


def _main(argv: list[str] | None = None) -> int:
    import argparse
    from pathlib import Path

    ap = argparse.ArgumentParser(description="write or check the protocol's JSON Schemas")
    ap.add_argument("--write-schemas", action="store_true")
    ap.add_argument("--dir", default=str(Path(__file__).parent / "schemas"))
    a = ap.parse_args(argv)
    d = Path(a.dir)
    stale = []
    for side, schemas in (("client", CLIENT_SCHEMAS), ("server", SERVER_SCHEMAS)):
        for t, s in schemas.items():
            p = d / side / f"{t}.json"
            text = json.dumps(s, indent=2) + "\n"
            if a.write_schemas:
                p.parent.mkdir(parents=True, exist_ok=True)
                p.write_text(text)
            elif not p.is_file() or p.read_text() != text:
                stale.append(str(p))
    if stale:
        print("stale schema files (run with --write-schemas):\n  " + "\n  ".join(stale))
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
