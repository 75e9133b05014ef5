"""The editor's 3D viewer (server/static/editor/viewer/) in headless Chromium.

Values reach the page the way results do: encoded by the bridge's codec into one binary frame
(``fabflow.server.protocol``), decoded by the page's own ``decodeFrame`` (ws.js), then drawn by
``viewer.show``. Where the editor page has created its viewer (``window.fabflow.viewer``) the
tests use it; otherwise they create one in ``#viewer``.
"""

from __future__ import annotations

import base64
import io

import numpy as np

from fabflow.engine.types import to_wire

VIEWER_JS = "/static/editor/viewer/viewer.js"


# ---------------------------------------------------------------------------------------------
# helpers
def frame_b64(values: dict) -> str:
    """A binary result frame carrying ``values`` (bridge codec), base64 for page.evaluate."""
    from fabflow.server.protocol import encode_message, pack_values

    packed, arrays = pack_values(values, to_wire=to_wire)
    data = encode_message({"type": "result", "run_id": "t", "outputs": packed}, arrays)
    if isinstance(data, str):
        data = data.encode()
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
  const bin = atob(b64);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  const t0 = performance.now();
  const msg = window.__ffv.decodeFrame(bytes.buffer);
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
