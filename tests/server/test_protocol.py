"""The protocol module on its own: framing, schemas (files, docs), and hypothesis fuzzing of
the message parser (thousands of messages, zero unhandled exceptions), offline and live."""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fabflow.server import protocol as P

ROOT = Path(__file__).resolve().parents[2]

json_scalars = st.none() | st.booleans() | st.integers(-2**70, 2**70) | \
    st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=12)
_keys = st.text(max_size=6) | st.sampled_from(["$array", "$port", "$dict", "$data", "value",
                                                "dtype", "shape", "type", "fields"])
_level1 = json_scalars | st.lists(json_scalars, max_size=4) | \
    st.dictionaries(_keys, json_scalars, max_size=4)
json_values = _level1 | st.lists(_level1, max_size=3) | st.dictionaries(_keys, _level1,
                                                                         max_size=3)
FIELDS = sorted({k for s in P.CLIENT_SCHEMAS.values() for k in s["properties"]} | {"buffers"})
types = st.sampled_from(sorted(P.CLIENT_SCHEMAS)) | st.text(max_size=12) | json_values


@st.composite
def message_dicts(draw):
    d = {}
    if draw(st.booleans()) or True:
        d["type"] = draw(types)
    for f in draw(st.lists(st.sampled_from(FIELDS), max_size=6, unique=True)):
        d[f] = draw(json_values | st.sampled_from(["1.0", "2.0", "identity", "x" * 200]))
    if draw(st.booleans()):
        d.update(draw(st.dictionaries(st.text(max_size=6), json_values, max_size=3)))
    return d


@st.composite
def text_payloads(draw):
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return json.dumps(draw(message_dicts()))
    if kind == 1:
        return json.dumps(draw(json_values))
    if kind == 2:
        s = json.dumps(draw(message_dicts()))
        i = draw(st.integers(0, len(s)))
        return s[:i] + draw(st.text(max_size=5)) + s[i + 1:]
    return draw(st.text(max_size=200))


@st.composite
def binary_payloads(draw):
    kind = draw(st.integers(0, 2))
    if kind == 0:
        return draw(st.binary(max_size=300))
    header = draw(message_dicts())
    if draw(st.booleans()):
        header["buffers"] = draw(st.lists(st.fixed_dictionaries({
            "dtype": st.sampled_from([*P.ALLOWED_DTYPES, "|O", "<V8", ">f8", "x"]),
            "shape": st.lists(st.integers(-2, 50), max_size=3)}), max_size=3))
    h = json.dumps(header).encode()
    hlen = len(h) if draw(st.booleans()) else draw(st.integers(0, 2**32 - 1))
    body = struct.pack("<4sI", P.MAGIC if kind == 1 else draw(st.binary(min_size=4,
                                                                         max_size=4)), hlen)
    body += h + b"\0" * ((-len(h)) % 8) + draw(st.binary(max_size=400))
    return body


def _check_parse(payload):
    try:
        msg = P.parse_message(payload, max_size=1 << 20)
    except P.ProtocolError as exc:
        assert exc.code in P.ErrorCode.ALL
        err = exc.to_message()
        assert P.check_server_message(json.loads(json.dumps(err))) == [], err
        return None
    assert msg.type in P.CLIENT_SCHEMAS
    return msg


@settings(max_examples=1200, deadline=None, suppress_health_check=list(HealthCheck))
@given(text_payloads())
def test_fuzz_text_messages(payload):
    _check_parse(payload)


@settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck))
@given(binary_payloads())
def test_fuzz_binary_messages(payload):
    _check_parse(payload)


def test_fuzz_live_server(server):
    """Fuzzed payloads against the real server: every reply schema-valid, no internal errors,
    and the connection keeps answering."""
    from websockets.sync.client import connect

    with connect(server.url, max_size=None) as ws:
        _live_fuzz(server, ws)
    assert server.server.stats["internal"] == 0


def _live_fuzz(server, ws):
    ws.send(json.dumps({"type": "hello", "version": "1.0"}))
    json.loads(ws.recv())
    counter = iter(range(10**9))

    @settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
    @given(text_payloads() | binary_payloads())
    def probe(payload):
        ws.send(payload)
        pid = f"probe-{next(counter)}"
        ws.send(json.dumps({"type": "ping", "id": pid}))
        while True:
            msg, _ = P.decode_frame(ws.recv(timeout=10))
            assert P.check_server_message(msg) == [], msg
            if msg.get("type") == "pong" and msg.get("re") == pid:
                break

    probe()


def test_framing_round_trip():
    arrays = [np.arange(7, dtype=np.float64), np.arange(12, dtype=np.int32).reshape(3, 4),
              np.zeros((0, 3)), np.array([True, False]), np.arange(5, dtype=">f4"),
              np.array([1 + 2j])]
    payload = P.encode_message({"type": "x", "k": 1}, arrays)
    assert isinstance(payload, bytes) and payload[:4] == b"FFW1" and len(payload) % 8 == 0
    obj, out = P.decode_frame(payload)
    assert obj["type"] == "x" and len(obj["buffers"]) == len(arrays)
    for a, b in zip(arrays, out, strict=True):
        np.testing.assert_array_equal(a, b)
        assert b.dtype.byteorder in ("<", "|", "=")
        assert not b.flags.writeable
    # zero copy: the arrays are views of the payload
    assert out[0].base is not None
    assert P.encode_message({"type": "x"}) == '{"type":"x"}'
    parts = P.encode_message_parts({"type": "x", "k": 1}, arrays)
    assert b"".join(bytes(p) for p in parts) == payload


def test_pack_unpack_values_both_encodings():
    from fabflow.nodes.types import Mesh, ScalarField

    m = Mesh(np.random.rand(5, 3), np.array([[0, 1, 2], [2, 3, 4]]))
    vals = {"m": m, "f": ScalarField(np.arange(5.0), mesh=m), "n": 3.5, "c": 1 + 2j,
            "l": [np.arange(3), "s"], "z": np.array([1 - 1j, 2j], dtype=np.complex64)}
    for enc in ("binary", "json"):
        wire, arrays = P.pack_values(vals, enc)
        assert (len(arrays) > 0) == (enc == "binary")
        json.dumps(wire)
        back = P.unpack_values(json.loads(json.dumps(wire)), arrays)
        np.testing.assert_array_equal(back["m"].faces, m.faces)
        np.testing.assert_array_equal(back["f"].mesh.vertices, m.vertices)
        assert back["n"] == 3.5 and back["c"] == 1 + 2j
        np.testing.assert_array_equal(back["l"][0], np.arange(3))
        np.testing.assert_array_equal(back["z"], vals["z"])
        assert back["z"].dtype == np.complex64


def test_schema_files_are_current():
    assert P._main(["--dir", str(ROOT / "server" / "schemas")]) == 0


def test_schemas_are_valid_json_schema():
    import jsonschema

    for schemas in (P.CLIENT_SCHEMAS, P.SERVER_SCHEMAS):
        for s in schemas.values():
            jsonschema.Draft202012Validator.check_schema(s)


def test_protocol_doc_matches_the_code():
    doc = (ROOT / "docs" / "protocol.md").read_text()
    for t in P.CLIENT_SCHEMAS:
        assert f"server/schemas/client/{t}.json" in doc, t
    for t in P.SERVER_SCHEMAS:
        assert f"server/schemas/server/{t}.json" in doc, t
    for code in P.ErrorCode.ALL:
        assert f"`{code}`" in doc, code
    for name in ("UNAUTHORIZED", "VERSION_MISMATCH", "HELLO_TIMEOUT", "SLOW_CLIENT"):
        assert str(getattr(P.CloseCode, name)) in doc, name
    assert f"`{P.PROTOCOL_VERSION}`" in doc
    assert re.search(r"FFW1", doc)
    for d in P.ALLOWED_DTYPES:
        assert d in doc, d


def test_big_messages_with_number_like_strings_are_accepted():
    """Over the pointer scan's limit (1 MiB), digit runs inside strings (base64 text such as
    "x9e317x") are not numbers: the message parses; a real huge number is still refused."""
    blob = "x9e317x" + "A" * (P._LOCATE_MAX + 10)
    msg = P.parse_message(json.dumps({"type": "ping", "data": [blob]}))
    assert msg.data["data"][0] == blob
    for literal, words in (("1e400", "beyond the range of a double"),
                           ("1" * (P.MAX_INT_DIGITS + 1), "digits")):
        pad = "A" * (P._LOCATE_MAX + 10)
        text = '{"type": "ping", "data": ["' + pad + '", ' + literal + "]}"
        with pytest.raises(P.ProtocolError, match=words) as ei:
            P.parse_message(text)
        assert ei.value.code == "number_too_large"


def test_a_run_with_an_empty_outputs_list_is_refused():
    """outputs: [] is refused (it would otherwise mean every output, the optimizers too);
    leaving the field out asks for every graph output."""
    with pytest.raises(P.ProtocolError) as ei:
        P.parse_message(json.dumps({"type": "run", "graph": "g", "outputs": []}))
    assert ei.value.path == "/outputs"
    assert P.parse_message(json.dumps({"type": "run", "graph": "g"})).type == "run"
