"""The editor's canvas page in headless Chromium, against a real server (conftest.py)."""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np
import pytest

from fabflow.server.protocol import encode_message, pack_values

ROOT_GRAPHS = Path(__file__).resolve().parents[3] / "graphs"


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


def test_page_loads_and_lists_graphs(shared_page, editor_graphs):
    page = shared_page
    names = page.eval_on_selector_all("#graphs li", "els => els.map(e => e.dataset.graph)")
    expected = {p.stem for p in editor_graphs.glob("*.yaml")}
    assert expected <= set(names), expected - set(names)
    assert "frameform_stool" in names
    assert page.evaluate("window.fabflow.bridge.hello.version").startswith("1.")


def test_decode_frame_every_dtype(shared_page):
    page = shared_page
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


def test_decode_frame_real_mesh_result(shared_page):
    """A Mesh result frame as the server sends it, decoded by the page's ws.js."""
    page = shared_page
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


def test_run_through_the_bridge_decodes_the_result(shared_page):
    """A real run over the page's WebSocket: the binary result frame arrives decoded."""
    page = shared_page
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
    page.evaluate("window.fabflow.state.graph = null")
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


def test_open_stool_shows_its_nodes_links_and_widgets(shared_page, editor_graphs):
    page = shared_page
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
    assert summ["nodes"]["$unit_load"]["widgets"][0]["type"] == "fftext"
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


def picture_path(tmp_path, name: str) -> Path:
    """docs/img/<name> when docs/pictures.sh asks for the README's pictures, else tmp."""
    import os

    d = os.environ.get("FABFLOW_PICTURES")
    return (Path(d) if d else tmp_path) / name


def test_thickness_slider_reruns_downstream_only(page, tmp_path):
    page.set_viewport_size({"width": 1920, "height": 1080})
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
    # the README's picture: the stool's canvas after the rerun, the stripes in the viewer
    if page.evaluate("window.fabflow.viewer !== null"):
        assert "stripes" in page.evaluate("window.fabflow.viewer.keys()")
    page.evaluate("window.fabflow.view.canvas.deselectAllNodes()")
    page.fill("#palette-search", "frame.")  # the palette searched (not the tests' bt.* nodes)
    # the README shows the graphs of graphs/ only, not the tests' own (editor_*)
    page.evaluate("document.querySelectorAll('#graphs li[data-graph^=\"editor_\"]')"
                  ".forEach((li) => { li.hidden = true; })")
    page.mouse.move(5, 1075)
    page.wait_for_timeout(300)
    page.screenshot(path=str(picture_path(tmp_path, "editor_canvas_stool.png")))


def drag(page, a, b):
    page.mouse.move(*a)
    page.mouse.down()
    page.mouse.move((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, steps=3)
    page.mouse.move(*b, steps=3)
    page.mouse.up()


def test_incompatible_link_is_refused_with_the_engines_reason(shared_page, editor_graphs):
    page = shared_page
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


def test_compatible_link_is_made_and_edits_the_model(shared_page):
    page = shared_page
    open_graph(page, "frameform_stool")
    before = n_history(page)
    # wire the graph output 'checks' to the sequence instead (any type may be a graph output)
    a = page.evaluate("window.fabflow.view.slotPos('sequence', 'out', 'out')")
    b = page.evaluate("window.fabflow.view.slotPos('@outputs', 'in', 'checks')")
    drag(page, a, b)
    page.wait_for_function("window.fabflow.view.model.outputs.checks === 'sequence.out'",
                           timeout=10000)
    assert page.evaluate("window.fabflow.view.structureEdited") is True
    # nothing on display: the edit runs nothing (not every output, the optimizer included)
    page.wait_for_function("window.fabflow.idle()")
    assert n_history(page) == before


def set_number(page, node: str, param: str, text: str) -> None:
    """Type a value into a slider widget's number box (litegraph's prompt)."""
    r = page.evaluate("([n, p]) => window.fabflow.view.widgetRect(n, p)", [node, param])
    page.mouse.click(r["box"]["x"] + r["box"]["width"] / 2, r["y"] + r["height"] / 2)
    page.wait_for_selector(".graphdialog .value")
    page.fill(".graphdialog .value", text)
    page.press(".graphdialog .value", "Enter")


def test_invalid_param_shows_its_error_on_the_node_and_field(shared_page):
    page = shared_page
    open_graph(page, "frameform_stool")
    before = n_history(page)
    set_number(page, "fem", "thickness", "-1")
    page.wait_for_function("window.fabflow.state.problems.length > 0", timeout=10000)
    probs = page.evaluate("window.fabflow.state.problems")
    assert any(p["node"] == "fem" and p["field"] == "thickness" for p in probs), probs
    fem = page.evaluate("window.fabflow.view.summary().nodes.fem")
    w = next(w for w in fem["widgets"] if w["param"] == "thickness")
    assert w["error"] and w["value"] == -1
    assert fem["problems"] and fem["problems"][0]["field"] == "thickness"
    assert "thickness" in page.inner_text("#problems")
    # nothing ran with the bad value
    assert n_history(page) == before
    # a list param's JSON field: text that is not JSON is refused on the field itself
    r = page.evaluate("window.fabflow.view.widgetRect('$unit_load', 'value')")
    page.mouse.click(r["x"] + r["width"] / 2, r["y"] + r["height"] / 2)
    page.wait_for_selector(".graphdialog textarea.value")
    page.fill(".graphdialog textarea.value", "[0, 0, -500")
    page.click(".graphdialog button")
    w = page.evaluate("window.fabflow.view.summary().nodes['$unit_load'].widgets[0]")
    assert w["error"].startswith("not JSON") and w["value"] == "[0, 0, -500"
    assert page.evaluate("window.fabflow.view.model.inputs.unit_load.default") == [0, 0, -500]


def test_failing_node_shows_its_message_and_the_rest_finishes(shared_page):
    page = shared_page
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
    # recomputed but unchanged: x 1 -> 2 and good.b 2 -> 1 in one run: good computes 3 again
    # (early cutoff), so 'also' is served from the cache
    before = n_history(page)
    page.evaluate("window.fabflow.showOutput('also')")
    wait_idle(page, before)
    before = n_history(page)
    page.evaluate("window.fabflow.setInputValue('x', 2.0);"
                  "window.fabflow.view._paramChanged('good', 'b', 1.0)")
    run = wait_idle(page, before)
    assert run["request"]["inputs"] == {"x": {"value": 2.0}}
    assert run["request"]["overrides"] == {"good.b": 1.0}
    assert run["unchanged"] == ["good"] and run["transitions"]["good"][-1] == "unchanged"
    assert run["transitions"]["also"][-1] == "cached"
    assert run["outputs"]["also"]["value"] == pytest.approx(4.0)
    assert page.evaluate("window.fabflow.state.nodes.good.unchanged") is True


def test_subgraph_opens_into_its_own_canvas_and_back(shared_page):
    page = shared_page
    open_graph(page, "frameform_stool")
    n = page.evaluate("(() => { const n = window.fabflow.view.byId.get('ff2');"
                      " return window.fabflow.view.toScreen(n.pos[0] + 40, n.pos[1] - 12); })()")
    page.mouse.dblclick(*n)
    page.wait_for_function("window.fabflow.session.stack.length === 2", timeout=10000)
    crumbs = page.inner_text("#crumbs")
    assert "frameform_stool" in crumbs and "frameform_optimize" in crumbs
    sub = page.evaluate("window.fabflow.view.summary()")
    assert "optimize" in " ".join(v["type"] or "" for v in sub["nodes"].values())
    assert "$frames" in sub["nodes"]
    # a port of the subgraph is shown through the subgraph node's output that exposes it
    up = page.evaluate("window.fabflow.subgraphOutput({ref: 'prune.report', label: 'x'})")
    assert up["ref"] == "ff2.pruning"
    assert page.evaluate("window.fabflow.subgraphOutput({ref: 'optimize.history', label: 'x'})"
                         )["ref"] == "ff2.history"
    assert page.evaluate("window.fabflow.subgraphOutput({ref: 'prune.units', label: 'x'})") is None
    page.click('#crumbs a[data-level="0"]')
    page.wait_for_function("window.fabflow.session.stack.length === 1")
    assert len(page.evaluate("window.fabflow.view.summary()")["nodes"]) == 14


def test_palette_search_adds_a_node(shared_page):
    page = shared_page
    open_graph(page, "editor_small")
    page.fill("#palette-search", "frame.opt")
    items = page.eval_on_selector_all("#palette li", "els => els.map(e => e.dataset.type)")
    assert "frame.optimize" in items and all("opt" in i for i in items)
    page.click('#palette li[data-type="frame.optimize"]')
    summ = page.evaluate("window.fabflow.view.summary()")
    assert summ["nodes"]["optimize"]["type"] == "frame.optimize"
    assert "frame" in summ["nodes"]["optimize"]["inputs"]
    assert page.evaluate("window.fabflow.view.model.nodes.optimize.type") == "frame.optimize"
    # the canvas's own menu offers the editor's actions, not litegraph's demo node types
    box = page.locator("#canvas").bounding_box()
    empty = (box["x"] + box["width"] - 15, box["y"] + box["height"] - 15)
    page.mouse.click(*empty, button="right")
    entries = page.eval_on_selector_all(".litecontextmenu .litemenu-entry",
                                        "els => els.map(e => e.textContent)")
    assert "Auto layout" in entries and not any("Add Node" in e for e in entries), entries
    page.keyboard.press("Escape")
    page.mouse.click(*empty)
    # a node's menu removes it from the model
    xy = page.evaluate("(() => { const n = window.fabflow.view.byId.get('optimize');"
                       " return window.fabflow.view.toScreen(n.pos[0] + 30, n.pos[1] - 12); })()")
    page.mouse.click(*xy, button="right")
    page.click(".litecontextmenu .litemenu-entry:has-text('Remove')")
    assert page.evaluate("'optimize' in window.fabflow.view.model.nodes") is False
    assert "optimize" not in page.evaluate("window.fabflow.view.summary()")["nodes"]
    # copy and paste would make nodes the model does not have: they do nothing
    page.mouse.click(*page.evaluate("(() => { const n = window.fabflow.view.byId.get('info');"
                                    " return window.fabflow.view.toScreen(n.pos[0] + 30,"
                                    " n.pos[1] - 12); })()"))
    page.keyboard.press("Control+c")
    page.keyboard.press("Control+v")
    assert len(page.evaluate("window.fabflow.view.graph._nodes")) == \
        len(page.evaluate("window.fabflow.view.summary()")["nodes"])


def test_clicking_an_output_slot_runs_it_and_shows_it(page):
    open_graph(page, "frameform_stool")
    # a coarser surface (resolution 32, an override of the input's default node) keeps the
    # decomposition's reruns short
    page.evaluate("window.fabflow.view.model.inputs.surface.default.params.resolution = 32;"
                  "window.fabflow.view.hooks.onDefaultParam('surface', 'resolution', 32)")
    before = n_history(page)
    page.mouse.click(*page.evaluate("window.fabflow.view.slotPos('$surface', 'out', 'surface')"))
    run = wait_idle(page, before)
    assert run["ok"] and run["request"]["outputs"] == ["$surface"]
    assert list(run["outputs"]) == ["$surface"]
    assert set(run["nodes"]) == {"$surface"}  # nothing else computed
    assert page.evaluate("window.fabflow.state.displayed") == ["$surface"]
    if page.evaluate("window.fabflow.viewer !== null"):
        assert "$surface" in page.evaluate("window.fabflow.viewer.keys()")
        assert page.evaluate("window.fabflow.viewer.stats().triangles") > 1000
    # a graph output from the outputs node's row
    before = n_history(page)
    page.mouse.click(*page.evaluate("window.fabflow.view.slotPos('@outputs', 'in', 'cuts')"))
    run = wait_idle(page, before)
    assert run["ok"] and set(run["request"]["outputs"]) == {"$surface", "cuts"}
    assert run["nodes"]["$surface"]["cached"] is True and "decompose" in run["computed"]
    assert "optimize" not in " ".join(run["nodes"])  # the optimizer was not asked for
    # the mapped node shows its item count: three seeds, three units parameterized
    before = n_history(page)
    page.mouse.click(*page.evaluate(
        "window.fabflow.view.slotPos('@outputs', 'in', 'parameterizations')"))
    run = wait_idle(page, before)
    assert run["ok"] and "parameterize" in run["computed"]
    assert page.evaluate("window.fabflow.state.nodes.parameterize.items") == 3
    assert page.evaluate("window.fabflow.view.itemCounts.parameterize") == 3
    # seeds picked in the viewer (its onSeeds hook) become the graph input and rerun
    seeds = [[0.12, 0.0, 0.225], [-0.06, 0.1039, 0.225]]
    before = n_history(page)
    page.evaluate("(s) => window.fabflow.hooks.onSeeds(s)", seeds)
    run = wait_idle(page, before)
    assert run["ok"], run
    assert run["request"]["inputs"] == {"seeds": {"value": seeds}}
    assert {"decompose", "parameterize"} <= set(run["computed"])
    assert run["nodes"]["fem"]["cached"] is True
    assert page.evaluate("window.fabflow.state.nodes.parameterize.items") == 2
    assert page.evaluate("window.fabflow.view.model.inputs.seeds.default") == seeds


def test_newer_change_cancels_the_run_in_progress(page):
    open_graph(page, "editor_sleep")
    page.evaluate("window.fabflow.showOutput('after')")
    page.wait_for_function("window.fabflow.state.nodes.nap && "
                           "window.fabflow.state.nodes.nap.state === 'running'", timeout=20000)
    before = n_history(page)
    page.evaluate("window.fabflow.view._paramChanged('nap', 'seconds', 0.2)")
    run = wait_idle(page, before)
    hist = page.evaluate("window.fabflow.state.history")
    assert hist[0]["cancelled"] is True
    assert run["ok"] and run["request"]["overrides"] == {"nap.seconds": 0.2}
    assert page.evaluate("window.fabflow.state.nodes.nap.state") == "done"


def test_resume_after_a_dropped_connection(page):
    open_graph(page, "editor_sleep")
    before = n_history(page)
    page.evaluate("window.fabflow.showOutput('after')")
    page.wait_for_function("window.fabflow.state.nodes.nap && "
                           "window.fabflow.state.nodes.nap.state === 'running'", timeout=20000)
    session = page.evaluate("window.fabflow.bridge.session")
    # a request made while the connection is down is sent once the session is resumed
    pong = page.evaluate("""async () => { const b = window.fabflow.bridge; b.drop();
        const r = await b.request({type: 'ping', data: {n: 7}}); return r; }""")
    assert pong["type"] == "pong" and pong["data"] == {"n": 7}
    run = wait_idle(page, before, timeout=30000)
    assert run["ok"], run
    assert page.evaluate("window.fabflow.bridge.drops") == 1
    assert page.evaluate("window.fabflow.bridge.session") == session
    assert page.evaluate("window.fabflow.bridge.hello.resumed") is True
    assert run["transitions"]["after"][-1] == "done"


def _cli(*args: str) -> str:
    import subprocess
    import sys

    exe = Path(sys.executable).with_name("fabflow")
    res = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    return res.stdout + res.stderr


def test_save_and_reload_give_the_same_graph(page, browser, editor_server, editor_graphs,
                                             tmp_path):
    import json

    import yaml

    from .conftest import open_editor

    path = editor_graphs / "editor_save_stool.yaml"
    original = path.read_text()
    open_graph(page, "editor_save_stool")
    # move a node with the mouse (its title bar) and edit a param through its widget
    n = page.evaluate("(() => { const n = window.fabflow.view.byId.get('check');"
                      " return [n.pos[0], n.pos[1]]; })()")
    a = page.evaluate("([x, y]) => window.fabflow.view.toScreen(x + 60, y - 12)", n)
    drag(page, a, (a[0] + 80, a[1] + 40))
    moved = page.evaluate("window.fabflow.view.byId.get('check').pos")
    assert moved != n
    page.evaluate("window.fabflow.view._paramChanged('fem', 'thickness', 0.006)")
    # the surface's resolution typed into its number box (a param of the input's default
    # node; coarser, so that the CLI run below is short)
    set_number(page, "$surface", "resolution", "24")
    assert page.evaluate("window.fabflow.view.model.inputs.surface.default.params") == {
        "shape": "stool", "resolution": 24}
    assert not page.is_disabled("#save")
    page.click("#save")
    page.wait_for_function("window.fabflow.lastSaved", timeout=10000)
    saved_model = page.evaluate("window.fabflow.view.model")
    positions = page.evaluate("window.fabflow.view.positions()")
    text = path.read_text()
    assert text != original
    doc = yaml.safe_load(text)
    assert doc["nodes"]["fem"]["params"]["thickness"] == pytest.approx(0.006)
    assert doc["inputs"]["surface"]["default"]["params"]["resolution"] == 24
    assert doc["ui"]["nodes"]["check"] == [round(moved[0]), round(moved[1])]
    # comments and the untouched lines survive (ruamel round trip)
    kept = [ln for ln in original.splitlines()
            if "thickness" not in ln and "resolution: 64" not in ln]
    lines = text.splitlines()
    assert all(ln in lines for ln in kept), [ln for ln in kept if ln not in lines][:3]
    # reload the page: the same graph, the same places
    ctx, page2, errors = open_editor(browser, editor_server)
    try:
        summ = open_graph(page2, "editor_save_stool")
        model2 = page2.evaluate("window.fabflow.view.model")
        assert {k: v for k, v in model2.items() if k != "ui"} == \
            {k: v for k, v in saved_model.items() if k != "ui"}
        for nid, p in positions.items():
            assert summ["nodes"][nid]["pos"] == p, nid
        assert not errors.errors, errors.errors
    finally:
        ctx.close()
    # the file validates and runs with the CLI (up to the stripes: the optimizer takes minutes)
    _cli("validate", str(path))
    out = tmp_path / "run"
    _cli("run", str(path), "--output", "stripes", "--out", str(out), "--no-progress",
         "--executor", "serial")
    assert json.loads((out / "run.json").read_text())["ok"] is True


def test_save_as_downloads_the_yaml_without_allow_edit(browser, readonly_server, editor_graphs):
    from fabflow.engine.graph import parse_graph

    from .conftest import open_editor

    ctx, page, errors = open_editor(browser, readonly_server)
    try:
        assert page.evaluate("window.fabflow.bridge.hello.capabilities").count("edit") == 0
        open_graph(page, "editor_small")
        assert page.is_disabled("#save")
        reply = page.evaluate("window.fabflow.bridge.request({type: 'save_graph', "
                              "graph: 'editor_small', model: window.fabflow.view.model})")
        assert reply["type"] == "error" and reply["code"] == "edit_not_allowed"
        with page.expect_download() as dl:
            page.click("#save-as")
        text = Path(dl.value.path()).read_text()
        assert dl.value.suggested_filename == "editor_small.yaml"
        # the server's rendering (render_graph): the file as it is plus the layout section
        assert page.evaluate("window.fabflow.lastDownload.how") == "server"
        original = (editor_graphs / "editor_small.yaml").read_text()
        assert text.startswith(original.rstrip("\n")) and "ui:" in text[len(original) - 1:]
        g = parse_graph(text, str(editor_graphs / "editor_small_copy.yaml"),
                        base_dir=editor_graphs)
        assert set(g.nodes) == {"info"} and set(g.outputs) == {"info"}
        assert not errors.errors, errors.errors
    finally:
        ctx.close()


SYNTHETIC_JS = """(n) => {
  // a 200-node DAG of bt.add nodes (each adds one or two earlier nodes), as get_graph would
  // describe it, loaded into the page's canvas
  let seed = 7;
  const rnd = () => (seed = (seed * 16807) % 2147483647) / 2147483647;
  const nodes = {}, ports = {};
  for (let i = 0; i < n; i++) {
    const id = `n${i}`;
    const e = {type: 'bt.add', in: {}, params: {b: Math.round(rnd() * 100) / 10}};
    if (i === 0) e.in.a = '$x';
    else e.in.a = `n${Math.max(0, i - 1 - Math.floor(rnd() * 6))}`;
    nodes[id] = e;
    ports[id] = {inputs: {a: 'float'}, outputs: {out: 'float'}};
  }
  const model = {fabflow: 1, name: 'synthetic', inputs: {x: {type: 'float', default: 1.0}},
                 nodes, outputs: {last: `n${n - 1}`}};
  const t0 = performance.now();
  window.fabflow.view.load({type: 'graph_source', name: 'synthetic', model, ports,
                            subgraphs: {}, editable: false});
  return {loadMs: performance.now() - t0, summary: window.fabflow.view.summary()};
}"""

FRAMES_JS = """async (frames) => {
  // pan and zoom like a user does: one step per animation frame, the canvas drawn each time;
  // the draw time of each frame and the interval between frames
  const c = window.fabflow.view.canvas;
  const draw = [], gap = [];
  let last = performance.now();
  for (let k = 0; k < frames; k++) {
    await new Promise((r) => requestAnimationFrame(r));
    const t = performance.now();
    gap.push(t - last);
    last = t;
    const phase = k / frames * 2 * Math.PI;
    c.ds.offset[0] += 12 * Math.cos(phase);
    c.ds.offset[1] += 8 * Math.sin(phase);
    c.ds.changeScale(c.ds.scale * (k % 40 < 20 ? 1.03 : 1 / 1.03), [400, 300]);
    c.setDirty(true, true);
    const t1 = performance.now();
    c.draw(true, true);
    draw.push(performance.now() - t1);
  }
  const q = (a, p) => a.slice().sort((x, y) => x - y)[Math.floor(p * (a.length - 1))];
  return {frames, scaleEnd: c.ds.scale, visible: c.visible_nodes.length,
          drawMean: draw.reduce((a, b) => a + b, 0) / draw.length, drawP95: q(draw, 0.95),
          drawMax: Math.max(...draw), gapMedian: q(gap, 0.5), gapP95: q(gap, 0.95)};
}"""


def test_200_node_graph_pans_and_zooms_smoothly(shared_page, record_property):
    page = shared_page
    import os

    res = page.evaluate(SYNTHETIC_JS, 200)
    summ = res["summary"]
    assert len(summ["nodes"]) == 202 and len(summ["links"]) == 201
    page.evaluate("window.fabflow.view.fit()")
    # zoomed to fit every node (all visible), then zoomed in over part of it
    stats = page.evaluate(FRAMES_JS, 120)
    page.evaluate("window.fabflow.view.canvas.ds.changeScale(1.0, [400, 300])")
    near = page.evaluate(FRAMES_JS, 60)
    # the same with real input: wheel zooms and a drag pan on the empty canvas through
    # Chromium's input pipeline; the page records the time between the frames it draws
    page.evaluate("window.fabflow.view.fit()")
    page.evaluate("""() => { const c = window.fabflow.view.canvas, rec = window.__frames = [];
      const draw = c.draw.bind(c);
      c.draw = (a, b) => { const t = performance.now(); draw(a, b);
                           rec.push([t, performance.now() - t]); }; }""")
    box = page.locator("#canvas").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] - 30
    page.mouse.move(cx, cy)
    for k in range(20):
        page.mouse.wheel(0, -120 if k < 10 else 120)
    page.mouse.down()
    page.mouse.move(cx - 200, cy - 100, steps=30)
    page.mouse.up()
    page.wait_for_timeout(100)
    real = page.evaluate("""() => { const f = window.__frames, d = f.map((x) => x[1]);
      const g = f.slice(1).map((x, i) => x[0] - f[i][0]);
      const q = (a, p) => a.slice().sort((x, y) => x - y)[Math.floor(p * (a.length - 1))];
      return {frames: f.length, drawP95: q(d, 0.95), gapMedian: q(g, 0.5),
              gapP95: q(g, 0.95)}; }""")
    load = os.getloadavg()[0]
    msg = (f"200-node canvas: load {res['loadMs']:.0f} ms; fitted ({stats['visible']} visible): "
           f"draw mean {stats['drawMean']:.1f} ms, p95 {stats['drawP95']:.1f} ms, "
           f"frame interval median {stats['gapMedian']:.1f} ms p95 {stats['gapP95']:.1f} ms; "
           f"zoomed in ({near['visible']} visible): draw mean {near['drawMean']:.1f} ms, "
           f"p95 {near['drawP95']:.1f} ms; real wheel + drag input: {real['frames']} frames, "
           f"draw p95 {real['drawP95']:.1f} ms, frame interval median {real['gapMedian']:.1f} ms "
           f"p95 {real['gapP95']:.1f} ms (load average {load:.1f})")
    print(msg)
    record_property("canvas_200", msg)
    # smooth: a frame drawn well within 1/30 s (software rendering on a loaded 2-core machine)
    assert stats["drawP95"] < 33 and near["drawP95"] < 33 and real["drawP95"] < 33, msg
    assert real["frames"] > 20, msg


def test_page_with_a_token_connects(browser, editor_graphs):
    from .conftest import EditorServer, open_editor

    server = EditorServer(editor_graphs, allow_edit=False, token="s3cret-token")
    try:
        ctx, page, errors = open_editor(browser, server)
        try:
            assert page.evaluate("window.fabflow.bridge.hello.type") == "hello"
            assert page.evaluate("window.fabflow.graphs.length") > 20
            assert not errors.errors, errors.errors
        finally:
            ctx.close()
    finally:
        server.stop()


def test_structure_edit_runs_the_edited_model(page):
    """A node added from the palette and wired with the mouse: the rerun sends the model."""
    open_graph(page, "editor_small")
    page.fill("#palette-search", "mesh.prim")
    page.click('#palette li[data-type="mesh.primitive"]')
    summ = page.evaluate("window.fabflow.view.summary()")
    out = summ["nodes"]["primitive"]["outputs"][0]
    # the new node's mesh into info (replacing the graph input's link)
    drag(page, page.evaluate(f"window.fabflow.view.slotPos('primitive', 'out', '{out}')"),
         page.evaluate("window.fabflow.view.slotPos('info', 'in', 'mesh')"))
    page.wait_for_function(f"window.fabflow.view.model.nodes.info.in.mesh === 'primitive.{out}'",
                           timeout=10000)
    before = n_history(page)
    page.mouse.click(*page.evaluate("window.fabflow.view.slotPos('@outputs', 'in', 'info')"))
    run = wait_idle(page, before)
    assert run["ok"], run
    assert run["request"]["model"]["nodes"]["primitive"] == {"type": "mesh.primitive", "in": {},
                                                             "params": {}}
    assert set(run["nodes"]) == {"primitive", "info"}, run["nodes"]
    assert {"primitive", "info"} <= set(run["computed"])
    # one run: the edit's own debounced rerun was folded into the click's
    assert n_history(page) == before + 1


def test_slider_to_picture_on_the_stripes_wall(page, record_property):
    """The time from a slider change to the updated picture (the wall's stripes)."""
    import os

    open_graph(page, "field_stripes_wall")
    before = n_history(page)
    page.evaluate("window.fabflow.showOutput('stripes')")
    first = wait_idle(page, before)
    assert first["ok"], first
    r = page.evaluate("window.fabflow.view.widgetRect('directions', 'alignment')")
    before = n_history(page)
    page.mouse.click(r["slider"]["x"] + 0.8 * r["slider"]["width"], r["y"] + r["height"] / 2)
    run = wait_idle(page, before)
    assert run["ok"], run
    assert page.evaluate("window.fabflow.view.model.nodes.directions.params.alignment") == \
        pytest.approx(0.8, abs=0.01)
    assert {"directions", "stripes"} <= set(run["computed"])
    assert run["nodes"]["curvature"]["cached"] is True
    shown = page.evaluate("window.fabflow.state.lastShown")
    assert shown["keys"] == ["stripes"] and shown["editToShownMs"] is not None
    viewer = page.evaluate("window.fabflow.viewer && window.fabflow.viewer.stats()")
    show = f", viewer show {viewer['lastShowMs']:.0f} ms" if viewer else ""
    msg = (f"stripes wall, directions.alignment 0.5 -> 0.8: slider to picture "
           f"{shown['editToShownMs'] / 1000:.2f} s (debounce 0.3 s, run {run['seconds']:.2f} s "
           f"on the server, result to picture {shown['resultToShownMs']:.0f} ms"
           f"{show}; "
           f"load average {os.getloadavg()[0]:.1f})")
    print(msg)
    record_property("slider_to_picture", msg)
    assert shown["editToShownMs"] > run["seconds"] * 1000


def test_strokes_hook_sets_the_input_and_keeps_the_styles(shared_page, editor_graphs):
    import yaml

    page = shared_page
    open_graph(page, "sculpt_eye")
    doc = yaml.safe_load((editor_graphs / "sculpt_eye.yaml").read_text())
    picks = page.evaluate("window.fabflow.hooks.picks()")
    assert picks["strokes"] == doc["inputs"]["strokes"]["default"]["value"]
    two = picks["strokes"][:2]
    page.evaluate("(s) => window.fabflow.hooks.onStrokes(s, {styles: ['long', 'short']})", two)
    assert page.evaluate("window.fabflow.session.inputs.strokes") == two
    assert page.evaluate("window.fabflow.view.model.inputs.strokes.default") == {"value": two}
    assert page.evaluate("window.fabflow.hooks.picks().styles") == ["long", "short"]
    with page.expect_download() as dl:
        page.click("#save-as")
    saved = yaml.safe_load(Path(dl.value.path()).read_text())
    assert saved["inputs"]["strokes"]["default"] == {"value": two}
    assert saved["ui"]["stroke_styles"] == {"strokes": ["long", "short"]}


def test_every_graph_opens_on_the_canvas(shared_page, editor_graphs):
    """Each graph of graphs/ opens with all its nodes, inputs and outputs and no page error."""
    import yaml

    page = shared_page
    names = sorted(p.stem for p in (ROOT_GRAPHS).glob("*.yaml"))
    assert len(names) >= 20
    for name in names:
        summ = open_graph(page, name)
        doc = yaml.safe_load((editor_graphs / f"{name}.yaml").read_text())
        want = {*(doc.get("nodes") or {}), *(f"${i}" for i in doc.get("inputs") or {})}
        if doc.get("outputs"):
            want.add("@outputs")
        assert set(summ["nodes"]) == want, name
        assert not page.evaluate("window.fabflow.state.problems"), (name, page.evaluate(
            "window.fabflow.state.problems"))
