// The editor's 3D viewer: createViewer(el, hooks) -> viewer (see /tmp contract / docs):
//   show(key, value, meta) / hide / clear / fit / keys; setPickMode("none"|"seeds"|"strokes");
//   setSeeds / setStrokes; hooks.onSeeds(points), hooks.onStrokes(strokes, {styles});
//   stats() -> {objects, triangles, colorbar, lastShowMs}.
// Rendering is on demand (after a change, a camera move or while a trajectory plays).
import * as THREE from "three";
import { OrbitControls } from "/static/vendor/three/OrbitControls.js";
import { build, surfaceMaterial } from "./build.js";
import { cssGradient, sample } from "./colormap.js";
import { loadUR5, makeRobot, qAt } from "./robot.js";

/** Stroke styles offered per stroke. sculpt.decompose takes the strokes as plain point lists
 *  (no style); the style is the toolpath axis sculpt.toolpaths offers for the patch a stroke
 *  makes (its `axis` param), passed beside the strokes in hooks.onStrokes(strokes, {styles}). */
export const STROKE_STYLES = [
  { value: "long", label: "paths along the patch", color: [1, 1, 1] },
  { value: "short", label: "paths across the patch", color: [1, 0.25, 0.9] },
];

const CSS = `
.ffv { position: relative; width: 100%; height: 100%; overflow: hidden; background: #f4f4f2;
  font: 12px/1.3 system-ui, sans-serif; color: #222; outline: none; }
.ffv canvas { display: block; }
.ffv-legend { position: absolute; left: 8px; top: 8px; max-width: 45%; pointer-events: auto; }
.ffv-legend .item { background: rgba(255,255,255,.85); border-radius: 4px; padding: 3px 6px;
  margin-bottom: 4px; box-shadow: 0 1px 2px rgba(0,0,0,.15); }
.ffv-legend .item b { font-weight: 600; }
.ffv-legend .item .x { float: right; cursor: pointer; margin-left: 8px; color: #888; }
.ffv-legend .sw { display: inline-block; width: 10px; height: 10px; margin: 0 4px 0 8px;
  vertical-align: -1px; border-radius: 2px; }
.ffv-legend .note { color: #666; }
.ffv-legend .entry { white-space: nowrap; display: inline-block; }
.ffv-bars { position: absolute; right: 8px; top: 8px; display: flex; gap: 6px; }
.ffv-bar { background: rgba(255,255,255,.85); border-radius: 4px; padding: 4px 6px; width: 64px;
  box-shadow: 0 1px 2px rgba(0,0,0,.15); text-align: center; }
.ffv-bar .grad { height: 150px; width: 14px; margin: 3px auto; border: 1px solid #999; }
.ffv-bar .lbl { font-size: 10px; color: #444; word-wrap: break-word; }
.ffv-pick { position: absolute; left: 8px; bottom: 8px; background: rgba(255,255,255,.9);
  border-radius: 4px; padding: 4px 8px; box-shadow: 0 1px 2px rgba(0,0,0,.15); }
.ffv-pick button, .ffv-pick select, .ffv-play button { font: inherit; margin-left: 4px; }
.ffv-play { position: absolute; left: 8px; right: 8px; bottom: 44px; display: flex; gap: 6px;
  align-items: center; background: rgba(255,255,255,.85); border-radius: 4px; padding: 3px 8px; }
.ffv-play input { flex: 1; }
.ffv-tools { position: absolute; right: 8px; bottom: 8px; }
.ffv-tools button { font: inherit; }
button.ffv-mode[aria-pressed="true"] { background: #3d6fb5; color: #fff; }
`;

function fmt(x) {
  if (!Number.isFinite(x)) return String(x);
  const a = Math.abs(x);
  if (a !== 0 && (a >= 1e5 || a < 1e-3)) return x.toExponential(3);
  return String(Number(x.toPrecision(4)));
}

function el(tag, cls, parent, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text !== undefined) e.textContent = text;
  if (parent) parent.appendChild(e);
  return e;
}

/** A material drawn a little in front of the surface it lies on (depth pulled towards the
 *  camera in clip space): marks on the near side show whole, the far side stays hidden. */
function inFront(mat) {
  mat.onBeforeCompile = (sh) => {
    sh.vertexShader = sh.vertexShader.replace("#include <project_vertex>",
      "#include <project_vertex>\n  gl_Position.z -= 0.004 * gl_Position.w;");
  };
  return mat;
}

function rgbCss(c) {
  return `rgb(${c.map((x) => Math.round(255 * x)).join(",")})`;
}

/** True when WebGL runs on a software rasterizer (SwiftShader, llvmpipe): there 4x MSAA costs
 *  four times the fill and triangle work (a 1M-triangle mesh: ~3-4 s instead of ~0.4-1 s in
 *  headless Chromium), so the viewer draws without it; on a GPU it is free and stays on. */
export function softwareRenderer() {
  try {
    const c = document.createElement("canvas");
    const gl = c.getContext("webgl2") || c.getContext("webgl");
    if (!gl) return false;
    const ext = gl.getExtension("WEBGL_debug_renderer_info");
    const name = String(ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER));
    const lose = gl.getExtension("WEBGL_lose_context");
    if (lose) lose.loseContext();
    return /swiftshader|llvmpipe|software|softpipe/i.test(name);
  } catch (err) {
    return false;
  }
}

export function createViewer(root, hooks = {}) {
  const aaParam = new URLSearchParams(location.search).get("aa");
  const AA = hooks.antialias ?? (aaParam !== null ? aaParam !== "0" : !softwareRenderer());
  if (!document.getElementById("ffv-style")) {
    const st = document.createElement("style");
    st.id = "ffv-style";
    st.textContent = CSS;
    document.head.appendChild(st);
  }
  const box = el("div", "ffv", root);
  box.tabIndex = 0;
  const renderer = new THREE.WebGLRenderer({ antialias: AA, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setClearColor(0xf4f4f2, 1);
  box.appendChild(renderer.domElement);
  const legendEl = el("div", "ffv-legend", box);
  const barsEl = el("div", "ffv-bars", box);
  const toolsEl = el("div", "ffv-tools", box);
  const fitBtn = el("button", "", toolsEl, "fit");
  fitBtn.title = "fit to view (key F)";
  fitBtn.type = "button";
  toolsEl.hidden = hooks.tools instanceof HTMLElement; // the page's toolbar has one

  const scene = new THREE.Scene();
  const camera = new THREE.PerspectiveCamera(35, 1, 0.001, 100);
  camera.up.set(0, 0, 1);
  camera.position.set(1, -1.7, 0.9);
  scene.add(camera);
  scene.add(new THREE.AmbientLight(0xffffff, 1.1));
  const head = new THREE.DirectionalLight(0xffffff, 2.0);
  head.position.set(0.3, 0.5, 1);
  camera.add(head);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.enableDamping = false;
  controls.screenSpacePanning = true;

  const items = new Map(); // key -> {drawing, meta, order}
  let order = 0;
  let lastShowMs = null;
  let lastMarks = null; // cumulative ms after build, scene, render, drawn
  let pickMode = "none";
  let strokeStyle = STROKE_STYLES[0].value;
  let seeds = []; // [[x, y, z]]
  let strokes = []; // [{points: [[x, y, z]], style}]
  let selected = null; // {kind: "seed"|"stroke", index}
  const pickGroup = new THREE.Group();
  scene.add(pickGroup);
  let player = null; // trajectory playback state

  // -- rendering -----------------------------------------------------------------------
  let pending = false;
  function renderNow() {
    pending = false;
    renderer.render(scene, camera);
  }
  function requestRender() {
    if (!pending) {
      pending = true;
      requestAnimationFrame(() => {
        if (pending) renderNow(); // not when show() has drawn meanwhile
      });
    }
  }
  controls.addEventListener("change", requestRender);

  function resize() {
    const w = Math.max(box.clientWidth, 10);
    const h = Math.max(box.clientHeight, 10);
    renderer.setSize(w, h, false);
    renderer.domElement.style.width = `${w}px`;
    renderer.domElement.style.height = `${h}px`;
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    requestRender();
  }
  new ResizeObserver(resize).observe(box);
  resize();

  // compile the surface shader now (one triangle drawn once), not when the first result of a
  // million triangles arrives
  {
    const g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(new Float32Array([0, 0, 0, 1, 0, 0, 0, 1, 0]), 3));
    g.setAttribute("normal", new THREE.BufferAttribute(new Float32Array([0, 0, 1, 0, 0, 1, 0, 0, 1]), 3));
    const warm = new THREE.Mesh(g, surfaceMaterial({}));
    scene.add(warm);
    renderer.render(scene, camera);
    scene.remove(warm);
    g.dispose();
    warm.material.dispose();
  }

  // -- camera ----------------------------------------------------------------------------
  function sceneBox() {
    const b = new THREE.Box3();
    for (const it of items.values()) if (it.drawing.object && it.drawing.object.visible) b.expandByObject(it.drawing.object);
    if (player && player.robot) for (const o of player.robot.fitObjects) b.expandByObject(o);
    return b;
  }
  function fit() {
    const b = sceneBox();
    if (b.isEmpty()) return;
    const c = b.getCenter(new THREE.Vector3());
    const r = Math.max(b.getSize(new THREE.Vector3()).length() / 2, 1e-6);
    const fov = (camera.fov * Math.PI) / 180;
    const dist = (1.02 * r) / Math.sin(Math.min(fov, fov * camera.aspect) / 2);
    const dir = camera.position.clone().sub(controls.target);
    if (dir.lengthSq() < 1e-20) dir.set(0.45, -0.78, 0.42);
    dir.normalize();
    controls.target.copy(c);
    camera.position.copy(c).addScaledVector(dir, dist);
    camera.near = dist / 100;
    camera.far = dist * 100;
    camera.updateProjectionMatrix();
    controls.update();
    requestRender();
  }
  fitBtn.addEventListener("click", fit);

  function sceneDiag() {
    const b = sceneBox();
    return b.isEmpty() ? 1 : b.getSize(new THREE.Vector3()).length();
  }

  // -- overlays --------------------------------------------------------------------------
  function refreshOverlays() {
    legendEl.textContent = "";
    barsEl.textContent = "";
    const list = [...items.entries()].sort((a, b) => a[1].order - b[1].order);
    for (const [key, it] of list) {
      const d = it.drawing;
      const div = el("div", "item", legendEl);
      div.dataset.key = key;
      const x = el("span", "x", div, "×");
      x.title = "hide";
      x.addEventListener("click", () => {
        hide(key);
        if (hooks.onHide) hooks.onHide(key);
      });
      el("b", "", div, it.meta.label || key);
      el("span", "note", div, ` ${it.meta.type || d.kind}${d.note ? ` — ${d.note}` : ""}`);
      if (d.legend && d.legend.length) {
        const row = el("div", "", div);
        for (const [label, c] of d.legend) {
          const entry = el("span", "entry", row);
          const sw = el("span", "sw", entry);
          sw.style.background = rgbCss(c);
          el("span", "", entry, label);
        }
      }
      if (d.colorbar) {
        const cb = d.colorbar;
        const b = el("div", "ffv-bar", barsEl);
        b.dataset.key = key;
        b.dataset.min = String(cb.min);
        b.dataset.max = String(cb.max);
        el("div", "max", b, fmt(cb.max));
        const g = el("div", "grad", b);
        let t0 = cb.t0 ?? 0;
        let t1 = cb.t1 ?? 1;
        if (cb.diverging) {
          t0 = 0.5 + 0.5 * cb.min / cb.limit;
          t1 = 0.5 + 0.5 * cb.max / cb.limit;
        }
        g.style.background = cssGradient(cb.cmap || "viridis", t0, t1);
        el("div", "min", b, fmt(cb.min));
        el("div", "lbl", b, cb.label || "");
      }
    }
  }

  // -- show / hide ---------------------------------------------------------------------------
  function dispose(obj) {
    if (!obj) return;
    obj.traverse((o) => {
      if (o.geometry) o.geometry.dispose();
      if (o.material) (Array.isArray(o.material) ? o.material : [o.material]).forEach((m) => m.dispose());
    });
  }

  function remove(key) {
    const it = items.get(key);
    if (!it) return false;
    if (it.drawing.object) scene.remove(it.drawing.object);
    dispose(it.drawing.object);
    if (player && player.key === key) stopPlayer();
    items.delete(key);
    return true;
  }

  function show(key, value, meta = {}) {
    const t0 = performance.now();
    const wasEmpty = items.size === 0 || ![...items.values()].some((i) => i.drawing.object);
    const replacing = items.has(key);
    let drawing;
    const marks = {};
    try {
      drawing = build(value, meta.type || "");
      marks.build = performance.now() - t0;
    } catch (err) {
      console.warn("viewer: could not draw", key, err);
      return { ok: false, kind: "error", note: String(err && err.message || err) };
    }
    if (!drawing.object && !drawing.robot) {
      if (replacing) {
        remove(key);
        refreshOverlays();
        requestRender();
      }
      return { ok: false, kind: drawing.kind, note: drawing.note };
    }
    remove(key);
    if (drawing.object) {
      drawing.object.userData.key = key;
      scene.add(drawing.object);
    }
    items.set(key, { drawing, meta, order: replacing ? items.get(key)?.order ?? order++ : order++ });
    if (drawing.robot) startPlayer(key, drawing);
    else placeWorkpiece();
    refreshOverlays();
    if (wasEmpty && !replacing) fit();
    updatePickMarkers();
    marks.scene = performance.now() - t0;
    renderNow();
    marks.render = performance.now() - t0;
    // wait for the GPU: a one-pixel read blocks until the frame is drawn
    const gl = renderer.getContext();
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
    lastShowMs = performance.now() - t0;
    marks.drawn = lastShowMs;
    lastMarks = marks;
    return { ok: true, kind: drawing.kind, note: drawing.note };
  }

  function hide(key) {
    if (remove(key)) {
      refreshOverlays();
      requestRender();
    }
  }

  function clear() {
    for (const k of [...items.keys()]) remove(k);
    refreshOverlays();
    requestRender();
  }

  // -- trajectory player ------------------------------------------------------------------
  let playEl = null;
  // values in the workpiece's object frame (targets, poses, the carved stock) ride on the
  // turntable while a trajectory plays: x_base = c + R(axis, q6) x_object
  function placeWorkpiece() {
    const on = player && player.robot && player.onTable;
    const objs = [...items.entries()].filter(([k]) => !(player && k === player.key))
      .map(([, it]) => it.drawing.object);
    for (const o of [...objs, pickGroup]) {
      if (!o) continue;
      if (on) {
        o.matrixAutoUpdate = false;
        o.matrix.copy(player.robot.turntable.matrix);
      } else if (!o.matrixAutoUpdate) {
        o.matrix.identity();
        o.matrixAutoUpdate = true;
      }
      o.updateMatrixWorld(true); // now, not at the next frame (picking, tests read it)
    }
  }

  function stopPlayer() {
    if (!player) return;
    player.onTable = false;
    placeWorkpiece();
    player.playing = false;
    if (player.robot) scene.remove(player.robot.group);
    dispose(player.robot && player.robot.group);
    player = null;
    if (playEl) {
      playEl.remove();
      playEl = null;
    }
  }

  function startPlayer(key, drawing) {
    stopPlayer();
    const r = drawing.robot;
    const state = { key, robot: null, playing: false, t: 0, q: r.q, times: r.times, error: null };
    player = state;
    const T = r.times.length ? r.times[r.times.length - 1] : 0;
    playEl = el("div", "ffv-play", box);
    const btn = el("button", "", playEl, "▶");
    btn.type = "button";
    const slider = el("input", "", playEl);
    slider.type = "range";
    slider.min = "0";
    slider.max = "1000";
    slider.value = "0";
    const lab = el("span", "", playEl, "t = 0.00 s");
    if (T <= 0) {
      btn.disabled = true;
      slider.disabled = true;
    }
    const onTable = el("label", "", playEl);
    const cb = el("input", "", onTable);
    cb.type = "checkbox";
    cb.checked = true;
    el("span", "", onTable, " workpiece on turntable");
    onTable.title = "values in the object frame (target, tool frames, carved stock) turn with the turntable";
    state.onTable = true;
    cb.addEventListener("change", () => {
      state.onTable = cb.checked;
      placeWorkpiece();
      requestRender();
    });
    const pose = () => {
      if (!state.robot) return;
      state.robot.setQ(qAt(state.q, state.times, state.t));
      placeWorkpiece();
      lab.textContent = `t = ${state.t.toFixed(2)} / ${T.toFixed(2)} s`;
      requestRender();
    };
    state.seek = (t) => {
      state.t = Math.min(Math.max(t, 0), T);
      slider.value = String(Math.round((1000 * state.t) / (T || 1)));
      pose();
    };
    slider.addEventListener("input", () => state.seek((Number(slider.value) / 1000) * T));
    let last = 0;
    const tick = (now) => {
      if (!state.playing || player !== state) return;
      const dt = last ? (now - last) / 1000 : 0;
      last = now;
      state.seek(state.t + dt);
      if (state.t >= T) {
        state.playing = false;
        btn.textContent = "▶";
        return;
      }
      requestAnimationFrame(tick);
    };
    btn.addEventListener("click", () => {
      state.playing = !state.playing;
      btn.textContent = state.playing ? "❚❚" : "▶";
      if (state.playing) {
        if (state.t >= T) state.t = 0;
        last = 0;
        requestAnimationFrame(tick);
      }
    });
    loadUR5().then((asset) => {
      if (player !== state) return;
      state.robot = makeRobot(asset, r.cell || null);
      scene.add(state.robot.group);
      pose();
      fit();
    }).catch((err) => {
      state.error = String(err && err.message || err);
      lab.textContent = `no robot model (${state.error})`;
    });
  }

  // -- picking ---------------------------------------------------------------------------
  const raycaster = new THREE.Raycaster();
  const ndc = new THREE.Vector2();
  function pickables() {
    const out = [];
    for (const it of items.values()) if (it.drawing.object && it.drawing.object.visible) out.push(...it.drawing.pickables);
    return out;
  }
  function setRay(ev) {
    const r = renderer.domElement.getBoundingClientRect();
    ndc.set(((ev.clientX - r.left) / r.width) * 2 - 1, -((ev.clientY - r.top) / r.height) * 2 + 1);
    raycaster.setFromCamera(ndc, camera);
  }
  function hitSurface(ev) {
    const p = pickables();
    if (!p.length) return null;
    setRay(ev);
    const hit = raycaster.intersectObjects(p, false)[0];
    return hit ? [hit.point.x, hit.point.y, hit.point.z] : null;
  }
  function screenOf(p) {
    const v = new THREE.Vector3(...p).project(camera);
    const r = renderer.domElement.getBoundingClientRect();
    return [(v.x + 1) / 2 * r.width + r.left, (1 - v.y) / 2 * r.height + r.top];
  }
  function nearestSeed(ev, tol = 10) {
    let best = -1;
    let bd = tol;
    seeds.forEach((s, i) => {
      const [x, y] = screenOf(s);
      const d = Math.hypot(x - ev.clientX, y - ev.clientY);
      if (d < bd) {
        bd = d;
        best = i;
      }
    });
    return best;
  }
  function nearestStroke(ev, tol = 8) {
    let best = -1;
    let bd = tol;
    strokes.forEach((s, i) => {
      const S = s.points.map(screenOf);
      for (let k = 0; k + 1 < S.length; k++) {
        const [ax, ay] = S[k];
        const [bx, by] = S[k + 1];
        const dx = bx - ax;
        const dy = by - ay;
        const t = Math.max(0, Math.min(1, ((ev.clientX - ax) * dx + (ev.clientY - ay) * dy) / (dx * dx + dy * dy || 1)));
        const d = Math.hypot(ax + t * dx - ev.clientX, ay + t * dy - ev.clientY);
        if (d < bd) {
          bd = d;
          best = i;
        }
      }
    });
    return best;
  }

  function updatePickMarkers() {
    for (const c of [...pickGroup.children]) {
      pickGroup.remove(c);
      dispose(c);
    }
    const D = sceneDiag();
    const r = D / 110;
    seeds.forEach((s, i) => {
      const sel = selected && selected.kind === "seed" && selected.index === i;
      const m = new THREE.Mesh(new THREE.SphereGeometry(r, 16, 12), new THREE.MeshLambertMaterial({
        color: sel ? 0xffc000 : 0xd01010 }));
      m.position.set(...s);
      pickGroup.add(m);
    });
    const all = liveStroke ? [...strokes, liveStroke] : strokes;
    all.forEach((s, i) => {
      if (s.points.length < 2) return;
      const sel = selected && selected.kind === "stroke" && selected.index === i;
      const st = STROKE_STYLES.find((x) => x.value === s.style) || STROKE_STYLES[0];
      const g = new THREE.BufferGeometry();
      g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(s.points.flat()), 3));
      const c = sel ? [1, 0.85, 0] : st.color;
      const col = new THREE.Color().setRGB(...c, THREE.SRGBColorSpace);
      // a dark outline under the stroke's colour: readable on every patch colour; depth-tested
      // (the surface is offset behind its lines), so strokes on the far side stay hidden
      const outline = new THREE.Points(g, inFront(new THREE.PointsMaterial({ size: 8, sizeAttenuation: false,
        color: 0x111111 })));
      outline.renderOrder = 10;
      const line = new THREE.Line(g, inFront(new THREE.LineBasicMaterial({ color: col })));
      line.renderOrder = 11;
      const dots = new THREE.Points(g, inFront(new THREE.PointsMaterial({ size: 4.5, sizeAttenuation: false,
        color: col })));
      dots.renderOrder = 12;
      pickGroup.add(outline, line, dots);
    });
    requestRender();
  }

  const emitSeeds = () => hooks.onSeeds && hooks.onSeeds(seeds.map((p) => p.slice()));
  const emitStrokes = () => hooks.onStrokes && hooks.onStrokes(strokes.map((s) => s.points.map((p) => p.slice())),
    { styles: strokes.map((s) => s.style) });

  let down = null; // {x, y, seed?}
  let liveStroke = null; // stroke being drawn {points, style}
  const canvas = renderer.domElement;
  canvas.addEventListener("pointerdown", (ev) => {
    box.focus({ preventScroll: true });
    if (ev.button !== 0 || pickMode === "none") return;
    down = { x: ev.clientX, y: ev.clientY, seed: -1 };
    if (pickMode === "seeds") {
      const i = nearestSeed(ev);
      if (i >= 0) {
        down.seed = i;
        selected = { kind: "seed", index: i };
        ev.stopImmediatePropagation();
        canvas.setPointerCapture(ev.pointerId);
        updatePickMarkers();
      }
    } else if (pickMode === "strokes") {
      // on a stroke: select it (delete, restyle); elsewhere on the surface: draw a new one
      const i = nearestStroke(ev, 6);
      const p = i >= 0 ? null : hitSurface(ev);
      if (i >= 0) {
        selected = { kind: "stroke", index: i };
        strokeStyle = strokes[i].style;
        ev.stopImmediatePropagation();
        updatePickMarkers();
        refreshPickPanel();
      } else if (p) {
        liveStroke = { points: [p], style: strokeStyle };
        selected = null;
        ev.stopImmediatePropagation();
        canvas.setPointerCapture(ev.pointerId);
      }
    }
  }, { capture: true });
  canvas.addEventListener("pointermove", (ev) => {
    if (!down) return;
    if (down.seed >= 0) {
      const p = hitSurface(ev);
      if (p) {
        seeds[down.seed] = p;
        down.moved = true;
        updatePickMarkers();
      }
      ev.stopImmediatePropagation();
    } else if (liveStroke) {
      const p = hitSurface(ev);
      if (p) {
        const q = liveStroke.points[liveStroke.points.length - 1];
        if (Math.hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]) > sceneDiag() / 400) {
          liveStroke.points.push(p);
          updatePickMarkers();
        }
      }
      ev.stopImmediatePropagation();
    }
  }, { capture: true });
  canvas.addEventListener("pointerup", (ev) => {
    if (!down) return;
    const moved = Math.hypot(ev.clientX - down.x, ev.clientY - down.y) > 4;
    if (down.seed >= 0) {
      if (down.moved) emitSeeds();
      refreshPickPanel();
    } else if (liveStroke) {
      const s = liveStroke;
      liveStroke = null;
      if (s.points.length >= 2) {
        strokes.push(s);
        selected = null; // the style selector stays on the next stroke's style
        emitStrokes();
      }
      updatePickMarkers();
      refreshPickPanel();
    } else if (pickMode === "seeds" && !moved) {
      const p = hitSurface(ev);
      if (p) {
        seeds.push(p);
        selected = { kind: "seed", index: seeds.length - 1 };
        updatePickMarkers();
        refreshPickPanel();
        emitSeeds();
      }
    }
    down = null;
  }, { capture: true });

  function deleteSelected() {
    if (!selected) return false;
    if (selected.kind === "seed" && seeds[selected.index]) {
      seeds.splice(selected.index, 1);
      selected = null;
      updatePickMarkers();
      emitSeeds();
    } else if (selected.kind === "stroke" && strokes[selected.index]) {
      strokes.splice(selected.index, 1);
      selected = null;
      updatePickMarkers();
      emitStrokes();
    } else return false;
    refreshPickPanel();
    return true;
  }

  box.addEventListener("keydown", (ev) => {
    if (ev.key === "Delete" || ev.key === "Backspace") {
      if (deleteSelected()) ev.preventDefault();
    } else if (ev.key === "f" || ev.key === "F") fit();
  });

  // pick panel: hint, stroke style, delete
  const pickEl = el("div", "ffv-pick", box);
  pickEl.hidden = true;
  function refreshPickPanel() {
    pickEl.textContent = "";
    pickEl.hidden = pickMode === "none";
    if (pickMode === "none") return;
    if (pickMode === "seeds") {
      el("span", "", pickEl, `seeds: ${seeds.length} — click the surface to add, drag a seed to move it`);
    } else {
      el("span", "", pickEl, `strokes: ${strokes.length} — press and drag on the surface; style `);
      const sel = el("select", "", pickEl);
      sel.className = "ffv-style";
      for (const s of STROKE_STYLES) {
        const o = el("option", "", sel, s.label);
        o.value = s.value;
      }
      sel.value = strokeStyle;
      sel.addEventListener("change", () => {
        strokeStyle = sel.value;
        if (selected && selected.kind === "stroke" && strokes[selected.index]) {
          strokes[selected.index].style = strokeStyle;
          updatePickMarkers();
          emitStrokes();
        }
      });
    }
    const del = el("button", "ffv-delete", pickEl, "delete selected");
    del.type = "button";
    del.disabled = !selected;
    del.addEventListener("click", deleteSelected);
  }

  // the page's toolbar (hooks.tools): view / pick seeds / draw strokes, fit
  const modeButtons = [];
  if (hooks.tools instanceof HTMLElement) {
    const MODES = [["none", "view", "orbit, pan, zoom"],
      ["seeds", "pick seeds", "click the surface: seeds of frame.decompose (drag to move, Delete to remove)"],
      ["strokes", "draw strokes", "press and drag on the surface: strokes of sculpt.decompose"]];
    for (const [mode, label, tip] of MODES) {
      const b = el("button", "ffv-mode", hooks.tools, label);
      b.type = "button";
      b.dataset.mode = mode;
      b.title = tip;
      b.addEventListener("click", () => setPickMode(mode));
      modeButtons.push(b);
    }
    const f = el("button", "ffv-fit", hooks.tools, "fit");
    f.type = "button";
    f.title = "fit to view (key F)";
    f.addEventListener("click", fit);
  }

  function setPickMode(mode, opts = {}) {
    pickMode = ["seeds", "strokes"].includes(mode) ? mode : "none";
    if (opts.style && STROKE_STYLES.some((s) => s.value === opts.style)) strokeStyle = opts.style;
    selected = null;
    for (const b of modeButtons) b.setAttribute("aria-pressed", String(b.dataset.mode === pickMode));
    // start from the graph's current picks (its seeds / strokes input) when the page tells them
    const cur = (pickMode !== "none" && typeof hooks.picks === "function") ? (hooks.picks() || {}) : {};
    if (pickMode === "seeds" && !seeds.length && Array.isArray(cur.seeds)) {
      seeds = cur.seeds.map((p) => [Number(p[0]), Number(p[1]), Number(p[2])]);
    }
    if (pickMode === "seeds" && !seeds.length) {
      // else the seeds of a decomposition on view (frame.decompose's own seeds, same frame)
      for (const it of items.values()) {
        const sd = it.drawing.seeds;
        if (sd && sd.length) {
          seeds = sd.map((p) => p.slice());
          break;
        }
      }
    }
    if (pickMode === "strokes" && !strokes.length && Array.isArray(cur.strokes)) {
      strokes = cur.strokes.map((st, i) => ({ points: st.map((p) => [Number(p[0]), Number(p[1]), Number(p[2])]),
        style: (cur.styles && cur.styles[i]) || STROKE_STYLES[0].value }));
    }
    refreshPickPanel();
    updatePickMarkers();
  }
  setPickMode("none");

  function setSeeds(points) {
    seeds = (points || []).map((p) => [Number(p[0]), Number(p[1]), Number(p[2])]);
    selected = null;
    updatePickMarkers();
    refreshPickPanel();
  }

  function setStrokes(list, opts = {}) {
    const styles = opts.styles || [];
    strokes = (list || []).map((s, i) => {
      const pts = Array.isArray(s) ? s : s.points;
      return { points: pts.map((p) => [Number(p[0]), Number(p[1]), Number(p[2])]),
        style: (s && s.style) || styles[i] || STROKE_STYLES[0].value };
    });
    selected = null;
    updatePickMarkers();
    refreshPickPanel();
  }

  function stats() {
    let tri = 0;
    let cb = null;
    let top = -1;
    const colorbars = {};
    for (const [k, it] of items) {
      tri += it.drawing.triangles || 0;
      if (it.drawing.colorbar) {
        colorbars[k] = { min: it.drawing.colorbar.min, max: it.drawing.colorbar.max, label: it.drawing.colorbar.label };
        if (it.order > top) {
          top = it.order;
          cb = { min: it.drawing.colorbar.min, max: it.drawing.colorbar.max };
        }
      }
    }
    return { antialias: AA, objects: items.size, triangles: tri, colorbar: cb, colorbars, lastShowMs, lastShowMarks: lastMarks,
      pickMode, seeds: seeds.length, strokes: strokes.length,
      robot: player ? { loaded: Boolean(player.robot), error: player.error, t: player.t } : null };
  }

  const viewer = {
    show, hide, clear, fit,
    keys: () => [...items.keys()],
    setPickMode, setSeeds, setStrokes, stats,
    getSeeds: () => seeds.map((p) => p.slice()),
    getStrokes: () => strokes.map((s) => ({ points: s.points.map((p) => p.slice()), style: s.style })),
    /** camera for the graph's ui section */
    getCamera: () => ({ position: camera.position.toArray(), target: controls.target.toArray() }),
    setCamera: (c) => {
      if (!c || !c.position || !c.target) return;
      camera.position.fromArray(c.position);
      controls.target.fromArray(c.target);
      controls.update();
      requestRender();
    },
    /** the surface point under client pixel (x, y) (what a seed click would pick), or null */
    pickAt: (x, y) => hitSurface({ clientX: x, clientY: y }),
    /** seek the trajectory player to time t (s) */
    seek: (t) => player && player.seek && player.seek(t),
    render: renderNow,
    renderer, scene, camera, controls,
    colorAt: sample,
  };
  return viewer;
}
