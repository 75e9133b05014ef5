"""The editor's 3D viewer (server/static/editor/viewer/) in headless Chromium.

Values reach the page the way results do: encoded by the bridge's codec into one binary frame
(``fabflow.server.protocol``), decoded by the page's own ``decodeFrame`` (ws.js), then drawn by
``viewer.show``. Where the editor page has created its viewer (``window.fabflow.viewer``) the
tests use it; otherwise they create one in ``#viewer``.
"""

from __future__ import annotations

import base64
import io
import json

import numpy as np
import pytest

from fabflow.engine.types import to_wire

VIEWER_JS = "/static/editor/viewer/viewer.js"


# ---------------------------------------------------------------------------------------------
# helpers
def frame_b64(values: dict) -> str:
    """A result message carrying ``values`` (bridge codec: a binary frame, or text when there
    are no arrays), base64 for page.evaluate; text is prefixed with "T:"."""
    from fabflow.server.protocol import encode_message, pack_values

    packed, arrays = pack_values(values, to_wire=to_wire)
    data = encode_message({"type": "result", "run_id": "t", "outputs": packed}, arrays)
    if isinstance(data, str):
        return "T:" + data
    return base64.b64encode(data).decode()


SETUP = """async (url) => {
  const m = await import(url);
  const ws = await import('/static/editor/ws.js');
  window.__ffv = window.__ffv || {};
  window.__ffv.decodeFrame = (window.fabflow && window.fabflow.decodeFrame) || ws.decodeFrame;
  window.__ffv.module = m;
  if (!window.__ffv.viewer) {
    // a viewer of its own, at a fixed size above the page (the page's viewer is C's)
    const box = document.createElement('div');
    box.id = 'ffv-test';
    box.style.cssText = 'position:fixed;left:0;top:0;width:800px;height:600px;z-index:1000';
    document.body.appendChild(box);
    window.__ffv.viewer = m.createViewer(box, {
      onSeeds: (p) => {
        window.__ffv.seeds = p;
        window.__ffv.nSeedCalls = (window.__ffv.nSeedCalls || 0) + 1;
      },
      onStrokes: (s, o) => { window.__ffv.strokes = s; window.__ffv.styles = o && o.styles; },
    });
  }
  window.__ffv.viewer.clear();
  return true;
}"""

SHOW = """([b64, names]) => {
  let payload = b64.startsWith('T:') ? b64.slice(2) : null;
  if (payload === null) {
    const bin = atob(b64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    payload = bytes.buffer;
  }
  const t0 = performance.now();
  const msg = window.__ffv.decodeFrame(payload);
  const tDecode = performance.now() - t0;
  const out = {};
  for (const [key, type] of names) {
    const v = msg.outputs[key].value;
    out[key] = window.__ffv.viewer.show(key, v, {type, label: key});
  }
  const tAll = performance.now() - t0;
  return {out, tDecode, tAll, stats: window.__ffv.viewer.stats()};
}"""


def setup_viewer(page):
    page.evaluate(SETUP, VIEWER_JS)
    return page


def show(page, values: dict, types: dict | None = None):
    types = types or {}
    names = [[k, types.get(k, "")] for k in values]
    return page.evaluate(SHOW, [frame_b64(values), names])


def viewer_canvas_png(page):
    """Screenshot of the viewer's canvas as an (h, w, 3) uint8 array."""
    from PIL import Image

    loc = page.locator("#ffv-test canvas").first
    png = loc.screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


@pytest.fixture(scope="module")
def vpage(browser, editor_server):
    """One editor page for this module's tests (opening one costs ~4 s): each test sets the
    viewer up afresh; any console or page error fails the test during which it happened."""
    from .conftest import open_editor

    ctx, pg, errors = open_editor(browser, editor_server)
    pg.fabflow_errors = errors
    yield pg
    ctx.close()


@pytest.fixture
def page(vpage):
    vpage.fabflow_errors.errors.clear()
    yield vpage
    problems = list(vpage.fabflow_errors.errors)
    assert not problems, "\n".join(problems)


BACKGROUND = np.array([0xF4, 0xF4, 0xF2])


def centre_coverage(img: np.ndarray, frac: float = 0.3) -> float:
    """Share of non-background pixels in the central ``frac`` of the image."""
    h, w = img.shape[:2]
    c = img[int(h * (0.5 - frac / 2)):int(h * (0.5 + frac / 2)),
            int(w * (0.5 - frac / 2)):int(w * (0.5 + frac / 2))].astype(int)
    return float((np.abs(c - BACKGROUND).sum(axis=2) > 24).mean())


# ---------------------------------------------------------------------------------------------
def test_mesh_shows_in_the_centre(page):
    import trimesh

    from fabflow.nodes.types import Mesh

    tm = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    mesh = Mesh(np.asarray(tm.vertices), np.asarray(tm.faces))
    setup_viewer(page)
    res = show(page, {"surface": mesh}, {"surface": "Mesh"})
    assert res["out"]["surface"]["ok"], res
    assert res["stats"]["triangles"] == mesh.n_faces
    img = viewer_canvas_png(page)
    assert centre_coverage(img) > 0.95, centre_coverage(img)


def run_yaml(text: str, outputs: list[str] | None = None, inputs: dict | None = None) -> dict:
    """Run an inline graph with the installed nodes (Python side, the figures to compare)."""
    from fabflow.engine.graph import parse_graph
    from fabflow.engine.registry import default_registry
    from fabflow.engine.run import Engine

    reg = default_registry()
    g = parse_graph(text, registry=reg)
    r = Engine(registry=reg).run(g, outputs=outputs, inputs=inputs or {})
    assert r.ok, r
    return r.outputs


STOOL_FEM = """\
fabflow: 1
name: viewer-stool-fem
nodes:
  mesh: {type: mesh.primitive, params: {shape: stool, resolution: 32}}
  supports: {type: fem.supports, in: {mesh: mesh}, params: {preset: stool}}
  loads: {type: fem.loads, in: {mesh: mesh}, params: {preset: stool}}
  fem: {type: fem.shell, in: {mesh: mesh, supports: supports, loads: loads},
        params: {thickness: 0.005}}
outputs:
  surface: mesh
  von_mises: fem.von_mises
  von_mises_faces: fem.von_mises_faces
  directions: fem.principal_directions
"""


@pytest.fixture(scope="module")
def stool_fem():
    return run_yaml(STOOL_FEM)


def test_colour_bar_range_is_the_fields_min_max(page, stool_fem):
    setup_viewer(page)
    vm, vmf = stool_fem["von_mises"], stool_fem["von_mises_faces"]
    res = show(page, {"vm": vm}, {"vm": "ScalarField"})
    assert res["out"]["vm"]["ok"], res
    cb = res["stats"]["colorbar"]
    lo, hi = float(np.min(vm.values)), float(np.max(vm.values))
    assert lo < hi
    # the page holds the field as float32 (WebGL): min/max agree to float32 rounding
    assert cb["min"] == pytest.approx(lo, rel=1e-6) and cb["max"] == pytest.approx(hi, rel=1e-6)
    bar = page.locator('#ffv-test .ffv-bar[data-key="vm"]')
    assert float(bar.get_attribute("data-min")) == pytest.approx(lo, rel=1e-6)
    assert float(bar.get_attribute("data-max")) == pytest.approx(hi, rel=1e-6)
    assert centre_coverage(viewer_canvas_png(page)) > 0.3
    # a face field overlaid: two colour bars, the newest is reported, each its own range
    res = show(page, {"vmf": vmf}, {"vmf": "ScalarField"})
    bars = res["stats"]["colorbars"]
    assert set(bars) == {"vm", "vmf"} and res["stats"]["objects"] == 2
    assert bars["vmf"]["max"] == pytest.approx(float(np.max(vmf.values)), rel=1e-6)
    assert res["stats"]["colorbar"]["max"] == pytest.approx(float(np.max(vmf.values)), rel=1e-6)
    page.evaluate("window.__ffv.viewer.hide('vmf')")
    st = page.evaluate("window.__ffv.viewer.stats()")
    assert st["objects"] == 1 and st["colorbar"]["max"] == pytest.approx(hi, rel=1e-6)


def test_surface_from_a_server_run_fills_the_view(page):
    """The stool surface run through the page's own bridge (graph input `$surface`, 1.1)."""
    setup_viewer(page)
    out = page.evaluate("""async () => {
      const r = window.fabflow.bridge.run({graph: 'frameform_stool', outputs: ['$surface']});
      const done = await r.done;
      if (!done.ok) return {ok: false, error: JSON.stringify(done.error || done.finished)};
      const v = done.result.outputs['$surface'].value;
      const s = window.__ffv.viewer.show('surface', v, {type: 'Mesh', label: 'surface'});
      return {ok: s.ok, stats: window.__ffv.viewer.stats(), nf: v.faces.shape[0]};
    }""")
    if not out["ok"] and "$surface" in out.get("error", ""):
        pytest.skip(f"the server does not offer graph inputs as outputs yet: {out['error']}")
    assert out["ok"], out
    assert out["stats"]["triangles"] == out["nf"] > 1000
    assert centre_coverage(viewer_canvas_png(page)) > 0.5


def test_no_picture_types_say_so(page):
    from fabflow.engine.types import Report

    setup_viewer(page)
    res = show(page, {"r": Report("x", {"a": 1.0}, {})}, {"r": "Report"})
    assert res["out"]["r"]["ok"] is False and "no 3D picture" in res["out"]["r"]["note"]
    assert res["stats"]["objects"] == 0


def mesh_distance(mesh, points) -> np.ndarray:
    """Distance of each point to the triangle mesh (trimesh's exact closest point on every
    triangle; no spatial index needed)."""
    from trimesh.triangles import closest_point

    tris = np.asarray(mesh.vertices)[np.asarray(mesh.faces)]
    out = []
    for p in np.asarray(points, float):
        c = closest_point(tris, np.repeat(p[None], len(tris), axis=0))
        out.append(float(np.min(np.linalg.norm(c - p, axis=1))))
    return np.asarray(out)


def _project(page, p):
    return page.evaluate("""(p) => {
      const v = window.__ffv.viewer;
      const THREE_v = v.camera.position.clone().set(p[0], p[1], p[2]).project(v.camera);
      const r = v.renderer.domElement.getBoundingClientRect();
      return [r.left + (THREE_v.x + 1) / 2 * r.width, r.top + (1 - THREE_v.y) / 2 * r.height];
    }""", list(map(float, p)))


def _front_waist_points(mesh, cam_pos, z=0.225, angles=(-50.0, 0.0, 50.0)):
    """Vertices of the stool's waist facing the camera, at angles around its view direction."""
    V = np.asarray(mesh.vertices)
    near = V[np.abs(V[:, 2] - z) < 0.02]
    az = np.degrees(np.arctan2(cam_pos[1], cam_pos[0]))
    out = []
    for a in angles:
        want = np.radians(az + a)
        d = np.arctan2(near[:, 1], near[:, 0]) - want
        out.append(near[np.argmin(np.abs(np.angle(np.exp(1j * d))))])
    return out


def _stool_shown(page, resolution: int):
    """The viewer on its test page showing the stool primitive; returns the Mesh."""
    setup_viewer(page)
    surface = run_yaml("fabflow: 1\nname: s\nnodes:\n  m: {type: mesh.primitive, params: "
                       f"{{shape: stool, resolution: {resolution}}}}}\noutputs:\n  m: m\n")["m"]
    show(page, {"surface": surface}, {"surface": "Mesh"})
    return surface


def _drag(page, a, b, steps=20, bulge=0.0):
    page.mouse.move(*a)
    page.mouse.down()
    for t in np.linspace(0, 1, steps)[1:]:
        page.mouse.move(a[0] + t * (b[0] - a[0]),
                        a[1] + t * (b[1] - a[1]) - bulge * np.sin(np.pi * t))
    page.mouse.up()


def test_seed_clicks_lie_on_the_mesh_and_give_three_units(page):
    surface = _stool_shown(page, 64)
    page.evaluate("window.__ffv.viewer.setPickMode('seeds')")
    cam = page.evaluate("window.__ffv.viewer.getCamera()")
    for p in _front_waist_points(surface, cam["position"]):
        x, y = _project(page, p)
        page.mouse.click(x, y)
    seeds = page.evaluate("window.__ffv.seeds")
    assert seeds is not None and len(seeds) == 3, seeds
    dist = mesh_distance(surface, seeds)
    size = float(np.linalg.norm(np.ptp(surface.vertices, axis=0)))
    assert float(np.max(dist)) < 1e-6 * size, dist
    # drag the middle seed along the surface: it stays on the mesh
    a = _project(page, seeds[1])
    _drag(page, a, (a[0] + 20, a[1] - 15), steps=6)  # five moves of (4, -3) px
    moved = page.evaluate("window.__ffv.seeds")
    assert len(moved) == 3 and np.linalg.norm(np.subtract(moved[1], seeds[1])) > 1e-3
    dist = mesh_distance(surface, moved)
    assert float(np.max(dist)) < 1e-6 * size, dist
    # the decomposition reruns with the picked seeds through the server: three units
    out = page.evaluate("""async (seeds) => {
      const r = window.fabflow.bridge.run({graph: 'frameform_stool', outputs: ['layout'],
                                           inputs: {seeds: {value: seeds}}});
      const done = await r.done;
      if (!done.ok) return {ok: false, error: JSON.stringify(done.error || done.finished)};
      const lay = done.result.outputs.layout.value;
      const units = new Set(lay.face_unit.data);
      window.__ffv.viewer.show('layout', lay, {type: 'Decomposition', label: 'units'});
      return {ok: true, units: units.size, seeds: lay.seeds};
    }""", moved)
    assert out["ok"], out
    assert out["units"] == 3
    np.testing.assert_allclose(np.asarray(out["seeds"], float), np.asarray(moved), atol=1e-12)
    # deleting the selected seed (key Delete) leaves two
    page.evaluate("document.querySelector('#ffv-test .ffv').focus()")
    page.keyboard.press("Delete")
    assert len(page.evaluate("window.__ffv.seeds")) == 2


def test_drawn_strokes_are_accepted_by_sculpt_decompose(page):
    from fabflow.nodes.sculpt.nodes import decompose

    surface = _stool_shown(page, 32)
    page.evaluate("window.__ffv.viewer.setPickMode('strokes', {style: 'short'})")
    cam = page.evaluate("window.__ffv.viewer.getCamera()")
    # two strokes across the front: one above the waist, one below
    for z, style in ((0.33, "short"), (0.12, "long")):
        page.select_option("#ffv-test select.ffv-style", style)
        p0, _, p1 = _front_waist_points(surface, cam["position"], z=z, angles=(-40.0, 0.0, 40.0))
        _drag(page, _project(page, p0), _project(page, p1), bulge=15.0)
    strokes = page.evaluate("window.__ffv.strokes")
    styles = page.evaluate("window.__ffv.styles")
    assert strokes is not None and len(strokes) == 2 and min(map(len, strokes)) >= 5, strokes
    assert styles == ["short", "long"]
    # plain JSON: a list of [[x, y, z], ...] per stroke, as sculpt.decompose's strokes port takes
    assert all(len(p) == 3 and all(isinstance(c, float | int) for c in p)
               for s in strokes for p in s)
    # the drawn points lie on the surface
    size = float(np.linalg.norm(np.ptp(surface.vertices, axis=0)))
    assert float(np.max(mesh_distance(surface, [p for s in strokes for p in s]))) < 1e-6 * size
    out = decompose(surface, strokes, rings=2)
    assert len(out.strokes.lines) == 2
    assert len(out.patches) == 2, [p.attrs.get("strokes") for p in out.patches]
    # one stroke: click on it to select, "delete selected" removes it
    last = strokes[1][len(strokes[1]) // 2]
    page.mouse.click(*_project(page, last))
    page.locator("#ffv-test .ffv-delete").click()
    left = page.evaluate("window.__ffv.strokes")
    assert len(left) == 1 and left[0] == strokes[0]
    assert page.evaluate("window.__ffv.styles") == ["short"]


def test_ur5_forward_kinematics_matches_pinocchio(page):
    from fabflow.nodes.sculpt.robot import make_robot
    from fabflow.nodes.sculpt.tool import make_loop_tool

    rng = np.random.default_rng(5)
    Q = rng.uniform(-np.pi, np.pi, size=(5, 6))
    out = page.evaluate("""async (Q) => {
      const m = await import('/static/editor/viewer/robot.js');
      const a = await m.loadUR5();
      const mul = (A, B) => A.map((_, i) => [0, 1, 2, 3].reduce(
        (s, k) => s + A[4 * Math.floor(i / 4) + k] * B[4 * k + (i % 4)], 0));
      return {W: Q.map((q) => m.fk(a, q)), links: a.links.length,
              T: Q.map((q) => mul(mul(m.fk(a, q)[6], a.tool0), a.tool.offset))};
    }""", Q.tolist())
    assert out["links"] == 7
    k = make_robot(make_loop_tool()).kin(Q, use_pinocchio=True)
    W = np.asarray(out["W"]).reshape(5, 7, 4, 4)
    print(f"\nUR5 FK, JS vs pinocchio: position {np.abs(W[:, :, :3, 3] - k.pl).max():.2e} m, "
          f"rotation {np.abs(W[:, :, :3, :3] - k.Rl).max():.2e}")
    np.testing.assert_allclose(W[:, :, :3, 3], k.pl, atol=1e-6)
    np.testing.assert_allclose(W[:, :, :3, :3], k.Rl, atol=1e-6)
    # the tool frame too (tool0 and the loop tool's offset on joint 6)
    Tt = np.asarray(out["T"]).reshape(5, 4, 4)
    np.testing.assert_allclose(Tt, k.tool, atol=1e-6)
    # and the picture: a trajectory plays with the robot posed at the slider's time
    from fabflow.nodes.sculpt.types import Trajectory

    q = np.zeros((3, 7))
    q[:, :6] = Q[:3]
    q[:, 6] = [0.0, 0.4, 1.0]  # the turntable turns
    tr = Trajectory(q, np.array([0, 2, 2]), np.array([-1, 0, 0]), np.array([0.0, 1.0, 2.0]),
                    attrs={"tool_xyz": np.array([[0.4, 0, 0.2], [0.45, 0.05, 0.2],
                                                 [0.5, 0, 0.2]])})
    from fabflow.nodes.sculpt.robot import make_cell

    cell = make_cell(make_loop_tool())
    setup_viewer(page)
    target = grid_mesh(5)  # a workpiece in the object frame, shown with the trajectory
    res = show(page, {"target": target, "traj": tr}, {"target": "Mesh", "traj": "Trajectory"})
    assert res["out"]["traj"]["ok"], res
    page.wait_for_function("(window.__ffv.viewer.stats().robot || {}).loaded === true")
    page.evaluate("window.__ffv.viewer.seek(1.5)")
    assert page.evaluate("window.__ffv.viewer.stats().robot.t") == pytest.approx(1.5)
    assert page.locator("#ffv-test .ffv-play input[type=range]").count() == 1
    # the workpiece rides on the turntable: object frame -> c + R(z, q6(t)) x
    M = np.asarray(page.evaluate("""() => { let m = null;
      window.__ffv.viewer.scene.traverse((o) => {
        if (o.userData && o.userData.key === 'target') m = o.matrixWorld.elements; });
      return m; }""")).reshape(4, 4).T
    th = 0.5 * (q[1, 6] + q[2, 6])  # q6 at t = 1.5 s, halfway between samples 1 and 2
    c, s_ = np.cos(th), np.sin(th)
    np.testing.assert_allclose(M[:3, 3], cell.turntable_center, atol=1e-6)
    np.testing.assert_allclose(M[:3, :3], [[c, -s_, 0], [s_, c, 0], [0, 0, 1]], atol=1e-6)


def grid_mesh(n: int):
    """A wavy (n x n)-vertex grid: 2 (n - 1)² triangles."""
    from fabflow.nodes.types import Mesh

    x = np.linspace(0.0, 1.0, n)
    X, Y = np.meshgrid(x, x)
    Z = 0.05 * np.sin(6 * X) * np.cos(5 * Y)
    V = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    F = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])
    return Mesh(V, F)


def serve_bytes(data: bytes) -> str:
    """A one-file HTTP server on a free port (CORS open) serving ``data``; its URL. (Playwright's
    request interception would carry the 36 MB through the DevTools protocol for a minute.)"""
    import http.server
    import threading

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - the stdlib's name
            self.send_response(200)
            self.send_header("Content-Type", "application/octet-stream")
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Access-Control-Allow-Origin", "*")
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *a):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return f"http://127.0.0.1:{httpd.server_address[1]}/big.bin"


def test_million_triangles_within_two_seconds(page):
    """A 1,000,000-triangle mesh appears within 2 s of its result message arriving: the
    message's bytes are in the page (fetched), then decodeFrame + viewer.show + the first frame
    drawn (a pixel read waits for the GPU) are timed in the page."""
    import os
    import time

    from fabflow.server.protocol import encode_message, pack_values

    mesh = grid_mesh(709)
    assert mesh.n_faces >= 1_000_000
    packed, arrays = pack_values({"big": mesh}, to_wire=to_wire)
    data = encode_message({"type": "result", "run_id": "t", "outputs": packed}, arrays)
    url = serve_bytes(data)
    setup_viewer(page)
    times = []
    for _ in range(2):  # the first includes compiling the shader; both must pass
        out = page.evaluate("""async (url) => {
          const buf = await (await fetch(url)).arrayBuffer();
          const t0 = performance.now();
          const msg = window.__ffv.decodeFrame(buf);
          const t1 = performance.now();
          const s = window.__ffv.viewer.show('big', msg.outputs.big.value, {type: 'Mesh'});
          const t2 = performance.now();
          return {ok: s.ok, decode: t1 - t0, show: t2 - t1, total: t2 - t0,
                  stats: window.__ffv.viewer.stats()};
        }""", url)
        assert out["ok"] and out["stats"]["triangles"] == mesh.n_faces
        times.append(out)
    load = os.getloadavg()[0]
    report = ", ".join(f"decode {t['decode']:.0f} + show {t['show']:.0f} = {t['total']:.0f} ms "
                       f"(show: {json.dumps(t['stats']['lastShowMarks'])})" for t in times)
    aa = times[0]["stats"]["antialias"]
    print(f"\n1M triangles ({mesh.n_faces}, antialias {aa}): {report}; load {load:.1f} at "
          f"{time.strftime('%H:%M')}")
    assert centre_coverage(viewer_canvas_png(page)) > 0.5
    # a pick on it (three.js's raycast visits every triangle: no spatial index)
    pick = page.evaluate("""() => { const r = document.querySelector('#ffv-test canvas')
        .getBoundingClientRect(); const t0 = performance.now();
      const p = window.__ffv.viewer.pickAt(r.left + r.width / 2, r.top + r.height / 2);
      return {p, ms: performance.now() - t0}; }""")
    print(f"pick on 1M triangles: {pick['ms']:.0f} ms")
    assert pick["p"] is not None
    assert max(t["total"] for t in times) < 2000.0, (times, load)


# ---------------------------------------------------------------------------------------------
# through the editor page itself (C's page creates the viewer as window.fabflow.viewer)
def picture_path(name: str, tmp_path):
    """docs/img/<name> when docs/pictures.sh asks for the README's pictures, else tmp."""
    import os
    from pathlib import Path

    d = os.environ.get("FABFLOW_PICTURES")
    return (Path(d) if d else tmp_path) / name


def editor_page(browser, editor_server, graph: str, size=(1600, 1000)):
    """A fresh editor page (antialiased viewer: ?aa=1, for pictures) with ``graph`` open."""
    from .conftest import open_editor

    ctx, pg, errors = open_editor(browser, editor_server, query="aa=1",
                                  viewport={"width": size[0], "height": size[1]})
    pg.wait_for_function("window.fabflow.viewer !== null && window.fabflow.viewer !== undefined")
    pg.click(f'#graphs li[data-graph="{graph}"]')
    pg.wait_for_function("(n) => window.fabflow.state.graph === n", arg=graph)
    return ctx, pg, errors


def show_output(pg, name: str, timeout: float = 90000):
    pg.evaluate("(n) => { window.fabflow.viewer.clear(); window.fabflow.showOutput(n); }", name)
    pg.wait_for_function("(n) => window.fabflow.viewer.keys().includes(n)", arg=name,
                         timeout=timeout)
    pg.wait_for_timeout(300)
    return pg.evaluate("window.fabflow.viewer.stats()")


@pytest.mark.slow
def test_picture_optimized_stool_frame(browser, editor_server, tmp_path):
    """docs/img/editor_viewer_frame.png: the stool's optimized unit frames (the whole graph
    runs: FrameForm II, minutes), bars coloured by their von Mises stress ratio, removed bars
    grey; the colour bar is the ratio's range."""
    ctx, pg, errors = editor_page(browser, editor_server, "frameform_stool", size=(1600, 860))
    try:
        st = show_output(pg, "optimized", timeout=15 * 60 * 1000)
        pg.evaluate("""() => { const v = window.fabflow.viewer;
          v.setCamera({position: [0.62, -0.95, 0.62], target: [0, 0, 0.2]}); v.fit(); }""")
        pg.wait_for_timeout(500)
        pg.locator("#viewer-box").screenshot(path=str(picture_path("editor_viewer_frame.png",
                                                                    tmp_path)))
        bars = st["colorbars"]["optimized"]
        assert "stress ratio" in bars["label"] and 0 <= bars["min"] < bars["max"] < 1.0, bars
        note = pg.locator('#viewer .ffv-legend .item[data-key="optimized"]').inner_text()
        assert "3 frames" in note and "bars" in note, note
        assert not errors.errors, errors.errors
    finally:
        ctx.close()


def test_stroke_drawn_in_the_editor_reruns_sculpt_decompose(browser, editor_server, tmp_path):
    """The bust's patches (sculpt_bust `layout`) in the page's viewer; "draw strokes" on the
    toolbar, a stroke dragged across the cheek (docs/img/editor_stroke.png while it is drawn);
    on release the page sets the graph's `strokes` input and sculpt.decompose reruns with the
    seven strokes of the graph plus the new one."""
    ctx, pg, errors = editor_page(browser, editor_server, "sculpt_bust")
    try:
        show_output(pg, "layout", timeout=180000)
        before = pg.evaluate("window.fabflow.state.runs")
        pg.evaluate("""() => window.fabflow.viewer.setCamera(
          {position: [0.42, -0.5, 0.3], target: [0.0, 0.0, 0.15]})""")
        pg.click('#viewer-tools button.ffv-mode[data-mode="strokes"]')
        n0 = pg.evaluate("window.fabflow.viewer.getStrokes().length")
        assert n0 == 8  # drawing starts from the graph's eight strokes (hooks.picks)
        # across the left cheek (the bust faces -y): from below the eye towards the ear
        pts = [[0.035, -0.055, 0.16], [0.05, -0.04, 0.15], [0.062, -0.02, 0.14]]
        scr = [pg.evaluate("""(p) => { const v = window.fabflow.viewer;
            const q = v.camera.position.clone().set(p[0], p[1], p[2]).project(v.camera);
            const r = v.renderer.domElement.getBoundingClientRect();
            return [r.left + (q.x + 1) / 2 * r.width, r.top + (1 - q.y) / 2 * r.height]; }""", p)
               for p in pts]
        pg.mouse.move(*scr[0])
        pg.mouse.down()
        path = [np.add(scr[0], t * np.subtract(scr[1], scr[0])) for t in np.linspace(0, 1, 12)]
        path += [np.add(scr[1], t * np.subtract(scr[2], scr[1])) for t in np.linspace(0, 1, 12)]
        for x, y in path[:18]:
            pg.mouse.move(float(x), float(y))
        pg.wait_for_timeout(200)
        pg.locator("#viewer-box").screenshot(path=str(picture_path("editor_stroke.png", tmp_path)))
        for x, y in path[18:]:
            pg.mouse.move(float(x), float(y))
        pg.mouse.up()
        strokes = pg.evaluate("window.fabflow.viewer.getStrokes()")
        assert len(strokes) == n0 + 1 and len(strokes[-1]["points"]) >= 5
        # the page reran the graph with the strokes as its input
        pg.wait_for_function("(n) => window.fabflow.state.runs > n && window.fabflow.idle()",
                             arg=before, timeout=180000)
        run = pg.evaluate("window.fabflow.state.lastRun")
        assert run["ok"], run
        # each stroke's style went into the graph's stroke_styles input (sculpt.decompose's
        # styles; sculpt.toolpaths axis: stroke follows it), one per stroke
        styles = pg.evaluate("window.fabflow.session.inputs.stroke_styles")
        assert styles == [s["style"] for s in strokes] and set(styles) <= {"long", "short"}
        lay = pg.evaluate("""() => { const v = window.fabflow.viewer; return v.stats(); }""")
        assert lay["objects"] >= 1
        assert not errors.errors, errors.errors
    finally:
        ctx.close()


def test_three_seeds_picked_in_the_editor_give_three_units(browser, editor_server):
    """The issue's "done when": on the stool's decomposition (frameform_stool `layout`) the
    designer picks three seed points; the page makes them the graph's `seeds` input, the graph
    reruns, and the layout shows three units cut from those seeds."""
    ctx, pg, errors = editor_page(browser, editor_server, "frameform_stool")
    try:
        show_output(pg, "layout", timeout=180000)
        pg.click('#viewer-tools button.ffv-mode[data-mode="seeds"]')
        # picking starts from the graph's three seeds; the designer starts afresh
        assert pg.evaluate("window.fabflow.viewer.getSeeds().length") == 3
        pg.evaluate("window.fabflow.viewer.setSeeds([])")
        cam = pg.evaluate("window.fabflow.viewer.getCamera()")
        V = np.asarray(pg.evaluate("""() => {
          const v = window.fabflow.viewer; let P = null;
          v.scene.traverse((o) => { if (!P && o.userData && o.userData.fabflowSurface)
            P = Array.from(o.geometry.getAttribute('position').array); });
          return P; }"""), float).reshape(-1, 3)
        from types import SimpleNamespace

        targets = _front_waist_points(SimpleNamespace(vertices=V), cam["position"],
                                      angles=(-55.0, 0.0, 55.0))
        before = pg.evaluate("window.fabflow.state.runs")
        for p in targets:
            xy = pg.evaluate("""(p) => { const v = window.fabflow.viewer;
              const q = v.camera.position.clone().set(p[0], p[1], p[2]).project(v.camera);
              const r = v.renderer.domElement.getBoundingClientRect();
              return [r.left + (q.x + 1) / 2 * r.width, r.top + (1 - q.y) / 2 * r.height]; }""",
                             list(map(float, p)))
            pg.mouse.click(*xy)
        seeds = pg.evaluate("window.fabflow.viewer.getSeeds()")
        assert len(seeds) == 3
        pg.wait_for_function("(n) => window.fabflow.state.runs > n && window.fabflow.idle()",
                             arg=before, timeout=180000)
        pg.wait_for_function("""(s) => { const st = window.fabflow.viewer.stats();
            return st.objects >= 1; }""", arg=seeds)
        note = pg.locator('#viewer .ffv-legend .item[data-key="layout"]').inner_text()
        assert "3 units" in note, note
        run = pg.evaluate("window.fabflow.state.lastRun")
        assert run["ok"], run
        np.testing.assert_allclose(run["request"]["inputs"]["seeds"]["value"], seeds, atol=1e-12)
        assert not errors.errors, errors.errors
    finally:
        ctx.close()


def test_removed_bars_of_every_stage_are_greyed(page):
    """Bars taken out by the optimizer (removed_bars), frame.topology (topology_removed_bars) and
    frame.prune (pruned_bars) are drawn as grey tubes, each pair once (the stool's optimized
    units carry the last two: 28 and 4 bars in the committed graph)."""
    from fabflow.nodes.frame.types import grid_frame

    f = grid_frame(4, 3)
    pairs = f.bars[:5].tolist()
    f = f.replace(bars=f.bars[5:], bar_kind=f.bar_kind[5:], area=f.area[5:],
                  diameter=f.diameter[5:],
                  attrs={"topology_removed_bars": pairs[:3], "pruned_bars": pairs[3:],
                         "removed_bars": [pairs[0][::-1]]})  # the same bar again, reversed
    assert len(f.removed_bar_pairs()) == 5
    setup_viewer(page)
    res = show(page, {"f": f}, {"f": "Frame"})
    assert res["out"]["f"]["ok"], res
    grey = page.evaluate("""() => { const out = [];
      window.__ffv.viewer.scene.traverse((o) => {
        if (o.isInstancedMesh && o.material.transparent && o.material.opacity < 0.5)
          out.push(o.count); });
      return out; }""")
    assert grey == [5], grey
