"""The editor's canvas page in headless Chromium, against a real server (conftest.py)."""

from __future__ import annotations

import base64

import numpy as np
import pytest

from fabflow.server.protocol import encode_message, pack_values


def _frame_b64(msg: dict, arrays: list[np.ndarray]) -> str:
    data = encode_message(msg, arrays)
    assert isinstance(data, bytes)
    return base64.b64encode(data).decode()


DECODE_JS = """(b64) => {
  const bin = atob(b64); const u = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) u[i] = bin.charCodeAt(i);
  const m = window.fabflow.decodeFrame(u.buffer);
  const out = {};
  const walk = (v, path) => {
    if (v && v.data && ArrayBuffer.isView(v.data)) {
      out[path] = {ctor: v.data.constructor.name, data: Array.from(v.data), shape: v.shape,
                   dtype: v.dtype};
      return;
    }
    if (typeof v === 'number' && !Number.isFinite(v)) { out[path] = String(v); return; }
    if (v && typeof v === 'object') for (const k of Object.keys(v)) walk(v[k], path + '/' + k);
    else out[path] = v;
  };
  walk(m, '');
  return out;
}"""


def test_page_loads_and_lists_graphs(page, editor_graphs):
    names = page.eval_on_selector_all("#graphs li", "els => els.map(e => e.dataset.graph)")
    expected = {p.stem for p in editor_graphs.glob("*.yaml")}
    assert expected <= set(names), expected - set(names)
    assert "frameform_stool" in names
    assert page.evaluate("window.fabflow.bridge.hello.version").startswith("1.")


def test_decode_frame_every_dtype(page):
    arrays = [np.array([[0.5, -1.25, 3.0], [1e-3, 2.0, -0.0]], dtype="<f8"),
              np.array([[0, 1, 2], [2, 3, 4000000]], dtype="<i8"),
              np.array([-1, 5], dtype="<i8"),
              np.array([7, 8], dtype="<u8"),
              np.array([-3, 4], dtype="<i4"),
              np.array([3, 4], dtype="<i4"),
              np.array([True, False, True], dtype="|b1"),
              np.array([1.5, -2.0], dtype="<f4"),
              np.array([1, 65535], dtype="<u2"),
              np.array([0.5, -2.0], dtype="<f2"),
              np.array([255, 1, 2], dtype="|u1")]
    value = {"$dict": {f"a{i}": {"$array": i, "dtype": a.dtype.str, "shape": list(a.shape)}
                       for i, a in enumerate(arrays)}}
    value["$dict"]["nan"] = {"$float": "nan"}
    value["$dict"]["tup"] = {"$tuple": [1, {"$float": "-inf"}]}
    msg = {"type": "result", "run_id": "t", "seq": 1, "time": 0.0, "missing": [],
           "array_encoding": "binary", "outputs": {"v": {"value": value}}}
    out = page.evaluate(DECODE_JS, _frame_b64(msg, arrays))
    expect = {0: "Float32Array", 1: "Uint32Array", 2: "Int32Array", 3: "Uint32Array",
              4: "Int32Array", 5: "Uint32Array", 6: "Uint8Array", 7: "Float32Array",
              8: "Uint16Array", 9: "Float32Array", 10: "Uint8Array"}
    for i, a in enumerate(arrays):
        got = out[f"/outputs/v/value/a{i}"]
        assert got["ctor"] == expect[i], (i, got)
        assert got["shape"] == list(a.shape) and got["dtype"] == a.dtype.str
        np.testing.assert_allclose(np.asarray(got["data"], float), a.astype(float).ravel(),
                                   rtol=1e-6)
    assert out["/outputs/v/value/nan"] == "NaN"
    assert out["/outputs/v/value/tup/1"] == "-Infinity"
    assert out["/type"] == "result"


def test_decode_frame_real_mesh_result(page):
    """A Mesh result frame as the server sends it, decoded by the page's ws.js."""
    from fabflow.nodes.mesh.nodes import primitive

    mesh = primitive(shape="stool", resolution=12)
    wire, arrays = pack_values({"mesh": mesh})
    msg = {"type": "result", "run_id": "t", "seq": 3, "time": 0.0, "missing": [],
           "array_encoding": "binary", "outputs": wire}
    out = page.evaluate(DECODE_JS, _frame_b64(msg, arrays))
    assert out["/outputs/mesh/value/$type"] == "Mesh"
    v = out["/outputs/mesh/value/vertices"]
    f = out["/outputs/mesh/value/faces"]
    assert v["ctor"] == "Float32Array" and f["ctor"] == "Uint32Array"
    np.testing.assert_allclose(np.reshape(v["data"], (-1, 3)), mesh.vertices, atol=1e-6)
    assert np.array_equal(np.reshape(f["data"], (-1, 3)), mesh.faces)


def test_run_through_the_bridge_decodes_the_result(page):
    """A real run over the page's WebSocket: the binary result frame arrives decoded."""
    res = page.evaluate("""async () => {
      const {done} = window.fabflow.bridge.run({graph: 'editor_failing'});
      const r = await done;
      return {ok: r.ok, outputs: r.result && r.result.outputs,
              missing: r.result && r.result.missing, nodes: r.finished.nodes};
    }""")
    assert res["ok"] is False
    assert res["outputs"]["good"]["value"] == pytest.approx(3.0)
    assert res["outputs"]["also"]["value"] == pytest.approx(4.0)
    assert "after" in res["missing"]
    assert res["nodes"]["bad"]["state"] == "failed"
