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


# -- the canvas ---------------------------------------------------------------------------------
def open_graph(page, name: str) -> dict:
    page.click(f'#graphs li[data-graph="{name}"]')
    page.wait_for_function(
        "(n) => window.fabflow.state.graph === n && window.fabflow.view.byId.size > 0", arg=name)
    page.wait_for_timeout(50)
    return page.evaluate("window.fabflow.view.summary()")


def wait_idle(page, runs_before: int, timeout: float = 90000) -> dict:
    """Wait until a run started after ``runs_before`` finished and nothing else is pending."""
    page.wait_for_function(
        """(n) => { const f = window.fabflow, h = f.state.history || [];
                    return h.length > n && f.idle(); }""", arg=runs_before, timeout=timeout)
    return page.evaluate("window.fabflow.state.lastRun")


def n_history(page) -> int:
    return page.evaluate("(window.fabflow.state.history || []).length")


def expected_counts(path) -> tuple[int, int]:
    """Nodes (graph inputs + nodes + the outputs node) and links of a graph file."""
    import yaml

    doc = yaml.safe_load(path.read_text())
    nodes = doc.get("nodes") or {}
    links = 0
    for entry in nodes.values():
        links += sum(1 for v in (entry.get("in") or {}).values() if isinstance(v, str))
        links += sum(1 for v in (entry.get("params") or {}).values()
                     if isinstance(v, str) and v.startswith("$"))
    links += len(doc.get("outputs") or {})
    return len(doc.get("inputs") or {}) + len(nodes) + (1 if doc.get("outputs") else 0), links


def test_open_stool_shows_its_nodes_links_and_widgets(page, editor_graphs):
    summ = open_graph(page, "frameform_stool")
    n_nodes, n_links = expected_counts(editor_graphs / "frameform_stool.yaml")
    assert len(summ["nodes"]) == n_nodes == 14
    assert len(summ["links"]) == n_links
    # describe_graph (protocol 1.0) agrees on inputs and outputs
    desc = page.evaluate("window.fabflow.bridge.request({type: 'describe_graph', "
                         "graph: 'frameform_stool'})")
    assert {f"${i['name']}" for i in desc["graph"]["inputs"]} <= set(summ["nodes"])
    assert summ["nodes"]["@outputs"]["inputs"] == [o["name"] for o in desc["graph"]["outputs"]]
    # fem.thickness: a Range -> the slider + number widget, with the param's doc
    fem = summ["nodes"]["fem"]
    w = next(w for w in fem["widgets"] if w["param"] == "thickness")
    assert w["type"] == "ffrange" and w["value"] == pytest.approx(0.005)
    assert "thickness" in w["doc"]
    # Literal -> combo, bool -> toggle (the subgraph's params), list -> JSON text
    assert any(w["type"] == "combo" and w["param"] == "principal"
               for w in summ["nodes"]["stripes"]["widgets"])
    assert {w["param"]: w["type"] for w in summ["nodes"]["ff2"]["widgets"]}["prune"] == "toggle"
    assert summ["nodes"]["$unit_load"]["widgets"][0]["type"] == "text"
    # the subgraph is one node with the subgraph's outputs; wires are coloured by type
    assert "optimized" in summ["nodes"]["ff2"]["outputs"]
    colors = {(lk["from"], lk["out"]): lk["color"] for lk in summ["links"]}
    assert colors[("$surface", "surface")] != colors[("fem", "von_mises")]
    assert all(c for c in colors.values())
    # no positions in the file: the layered layout puts every node right of its sources
    pos = {k: v["pos"] for k, v in summ["nodes"].items()}
    for lk in summ["links"]:
        a, b = pos[lk["from"]], pos[lk["to"]]
        assert a[0] < b[0] or a[1] < b[1], lk
    # the mapped node (a list of units into parameterize's single unit) says so
    assert page.evaluate("window.fabflow.view.byId.get('parameterize').ff.mapped") is True
    # the tooltip of a widget is its param's doc
    r = page.evaluate("window.fabflow.view.widgetRect('fem', 'thickness')")
    tip = page.evaluate("([x, y]) => window.fabflow.view.tooltipAt(x, y)",
                        [r["x"] + 5, r["y"] + r["height"] / 2])
    assert tip.startswith("thickness: shell thickness")


def test_thickness_slider_reruns_downstream_only(page):
    open_graph(page, "frameform_stool")
    before = n_history(page)
    # show the stripes (graph output): computes what they need, nothing else
    page.evaluate("window.fabflow.showOutput('stripes')")
    first = wait_idle(page, before)
    assert first["ok"], first
    assert first["request"]["outputs"] == ["stripes"]
    assert set(first["started"]) >= {"fem", "stripes", "supports", "loads"}
    assert "decompose" not in first["nodes"] and "ff2/optimize" not in str(first["nodes"])
    # drag fem.thickness's slider (the real widget, with the mouse)
    r = page.evaluate("window.fabflow.view.widgetRect('fem', 'thickness')")
    y = r["y"] + r["height"] / 2
    before = n_history(page)
    page.mouse.move(r["slider"]["x"] + 0.2 * r["slider"]["width"], y)
    page.mouse.down()
    page.mouse.move(r["slider"]["x"] + 0.3 * r["slider"]["width"], y, steps=4)
    page.mouse.up()
    run = wait_idle(page, before)
    assert run["ok"], run
    value = page.evaluate("window.fabflow.view.model.nodes.fem.params.thickness")
    assert 0.003 < value < 0.0075 and value != pytest.approx(0.005)
    assert run["request"]["overrides"] == {"fem.thickness": value}
    nodes = run["nodes"]
    # upstream of fem from the session cache; fem and the stripes recomputed
    for up in ("supports", "loads", "$surface"):
        assert nodes[up]["cached"] is True, (up, nodes[up])
    assert nodes["fem"]["cached"] is False and nodes["fem"]["state"] == "computed"
    assert "fem" in run["computed"] and "stripes" in run["computed"]
    assert run["transitions"]["fem"][-2:] == ["running", "done"]
    assert not {"supports", "loads", "$surface"} & set(run["computed"])
    assert run["transitions"]["supports"][-1] == "cached"
    assert "decompose" not in run["nodes"]  # not needed by the stripes
    # the page mirrors the states the canvas paints
    st = page.evaluate("window.fabflow.state.nodes")
    assert st["supports"]["state"] == "cached" and st["fem"]["state"] == "done"
    assert st["fem"]["seconds"] > 0


def drag(page, a, b):
    page.mouse.move(*a)
    page.mouse.down()
    page.mouse.move((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, steps=3)
    page.mouse.move(*b, steps=3)
    page.mouse.up()


def test_incompatible_link_is_refused_with_the_engines_reason(page, editor_graphs):
    from fabflow.engine.graph import GraphError, parse_graph

    open_graph(page, "frameform_stool")
    page.fabflow_errors.allowed.append("link refused")
    a = page.evaluate("window.fabflow.view.slotPos('fem', 'out', 'von_mises')")
    b = page.evaluate("window.fabflow.view.slotPos('decompose', 'in', 'stripes')")
    drag(page, a, b)
    page.wait_for_function("window.fabflow.view.lastRefusal !== undefined && "
                           "window.fabflow.view.lastRefusal !== null", timeout=10000)
    refusal = page.evaluate("window.fabflow.view.lastRefusal")
    assert refusal["node"] == "decompose" and refusal["port"] == "stripes"
    # the engine's own words for the same edit
    text = (editor_graphs / "frameform_stool.yaml").read_text().replace(
        "in: {stripes: stripes.stripes}", "in: {stripes: fem.von_mises}")
    with pytest.raises(GraphError) as exc:
        parse_graph(text, str(editor_graphs / "x.yaml"), base_dir=editor_graphs)
    engine = [p.message for p in exc.value.problems]
    assert any(m in refusal["message"] for m in engine), (refusal, engine)
    # shown to the user, and the old link is still there
    assert page.is_visible("#toast") and "refused" in page.inner_text("#toast")
    links = page.evaluate("window.fabflow.view.summary().links")
    assert {"from": "stripes", "out": "stripes", "to": "decompose", "in": "stripes"} in [
        {k: lk[k] for k in ("from", "out", "to", "in")} for lk in links]
    assert page.evaluate("window.fabflow.view.model.nodes.decompose.in.stripes") == \
        "stripes.stripes"


def test_compatible_link_is_made_and_edits_the_model(page):
    open_graph(page, "frameform_stool")
    # check's frame input from initialize -> rewire it to the same source again is a no-op;
    # wire the graph output 'checks' to sequence instead (any type goes to a graph output)
    a = page.evaluate("window.fabflow.view.slotPos('sequence', 'out', 'out')")
    b = page.evaluate("window.fabflow.view.slotPos('@outputs', 'in', 'checks')")
    drag(page, a, b)
    page.wait_for_function("window.fabflow.view.model.outputs.checks === 'sequence.out'",
                           timeout=10000)
    assert page.evaluate("window.fabflow.view.structureEdited") is True


def test_invalid_param_shows_its_error_on_the_node_and_field(page):
    open_graph(page, "frameform_stool")
    r = page.evaluate("window.fabflow.view.widgetRect('fem', 'thickness')")
    page.mouse.click(r["box"]["x"] + r["box"]["width"] / 2, r["y"] + r["height"] / 2)
    page.wait_for_selector(".graphdialog .value")
    page.fill(".graphdialog .value", "-1")
    page.press(".graphdialog .value", "Enter")
    page.wait_for_function("window.fabflow.state.problems.length > 0", timeout=10000)
    probs = page.evaluate("window.fabflow.state.problems")
    assert any(p["node"] == "fem" and p["field"] == "thickness" for p in probs), probs
    fem = page.evaluate("window.fabflow.view.summary().nodes.fem")
    w = next(w for w in fem["widgets"] if w["param"] == "thickness")
    assert w["error"] and w["value"] == -1
    assert fem["problems"] and fem["problems"][0]["field"] == "thickness"
    assert "thickness" in page.inner_text("#problems")
    # nothing ran with the bad value
    assert page.evaluate("(window.fabflow.state.history || []).length") == 0


def test_failing_node_shows_its_message_and_the_rest_finishes(page):
    open_graph(page, "editor_failing")
    before = n_history(page)
    page.click("#run-all")
    run = wait_idle(page, before)
    assert run["ok"] is False and not run["cancelled"]
    st = page.evaluate("window.fabflow.state.nodes")
    assert st["bad"]["state"] == "failed"
    assert "bad node: deliberately broken" in st["bad"]["error"]
    assert st["after"]["state"] == "skipped"
    assert st["good"]["state"] in ("done", "cached") and st["also"]["state"] in ("done", "cached")
    assert set(run["outputs"]) == {"good", "also"} and run["missing"] == ["after"]
    n = page.evaluate("window.fabflow.view.byId.get('bad').pos")
    tip = page.evaluate("([x, y]) => { const v = window.fabflow.view; const p = v.toScreen(x, y);"
                        " return v.tooltipAt(p[0], p[1]); }", [n[0] + 20, n[1] - 10])
    assert "deliberately broken" in tip
