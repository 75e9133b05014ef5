// The editor page: connects the bridge, lists the graphs, opens one on the canvas, reruns it
// live when a widget changes, shows clicked outputs in the viewer, saves.
//
// Test hooks: window.fabflow = {bridge, decodeFrame, state, view, viewer, open(name), ...};
// state = {graph, nodes: {flatId: {state, cached, unchanged, seconds, error, progress}},
//          runs, lastRun, problems, displayed}.
import { Bridge, decodeFrame } from "./ws.js";
import { GraphView, isWrapped } from "./canvas.js";

const params = new URLSearchParams(location.search);
const token = params.get("token");
const wsUrl = params.get("ws") || `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/`;
const DEBOUNCE_MS = Number(params.get("debounce") || 300);

const state = { graph: null, nodes: {}, runs: 0, lastRun: null, problems: [], displayed: [] };
const fabflow = { decodeFrame, state, ready: false, viewer: null, debounceMs: DEBOUNCE_MS };
window.fabflow = fabflow;

const bridge = new Bridge(wsUrl, { token });
fabflow.bridge = bridge;

const $ = (id) => document.getElementById(id);

function setStatus(text, cls = "") {
  const el = $("status");
  el.textContent = text;
  el.className = `status ${cls}`;
}

let toastTimer = null;
function toast(text, kind = "error") {
  const el = $("toast");
  el.textContent = text;
  el.className = `toast ${kind === "error" ? "" : "info"}`;
  el.hidden = false;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => { el.hidden = true; }, kind === "error" ? 9000 : 4000);
  fabflow.lastMessage = { text, kind };
}

// -- the session's edit state ------------------------------------------------------------------
const session = {
  root: null,          // name of the opened graph (the file runs are made from)
  stack: [],           // [{name, source, prefix, model}] root first; the last is on the canvas
  overrides: {},       // "prefix/node.param" -> value (params of the opened files' nodes)
  inputs: {},          // graph input -> JSON value (seeds, strokes, edited defaults)
  displayed: new Map(),// key -> {ref, output, type, label}: outputs shown in the viewer
  current: null,       // {runId, done}
  timer: null,
  catalogue: [],
  changed: null,       // the last node whose param changed
  strokeStyles: {},    // graph input -> the style of each stroke (kept in ui.stroke_styles)
};

// the server's capabilities: a list of names (or an object of flags)
function cap(name) {
  const c = bridge.hello && bridge.hello.capabilities;
  if (!c) return false;
  return Array.isArray(c) ? c.includes(name) : !!c[name];
}
const canEdit = () => cap("edit");
const hasSource = () => cap("graph_source");
const level = () => session.stack[session.stack.length - 1];

// -- canvas --------------------------------------------------------------------------------------
const view = new GraphView($("canvas"), {
  onParam(id, param, value) {
    session.editAt = performance.now();
    const lv = level();
    session.overrides[`${lv.prefix}${id}.${param}`] = value;
    session.changed = `${lv.prefix}${id}`;
    schedule("param");
  },
  onDefaultParam(input, param, value) {
    const lv = level();
    session.overrides[`${lv.prefix}$${input}.${param}`] = value;
    session.changed = `$${input}`;
    schedule("param");
  },
  onInputValue(name, value) {
    if (level().prefix) return; // a subgraph's own input: saved with that file
    session.inputs[name] = value;
    schedule("input");
  },
  onStructure() {
    updateButtons();
    schedule("structure");
  },
  onOutputClick(info) { showOutput(info).catch((err) => toast(String(err.message || err), "error")); },
  onOpenSubgraph(id) { openSubgraph(id).catch((err) => toast(`${id}: ${err.message || err}`, "error")); },
  validate: (model) => validate(model),
  onMessage: (text, kind) => toast(text, kind),
  onLocalProblem: (problems) => showProblems(problems),
});
fabflow.view = view;

async function validate(model) {
  if (!hasSource()) return [];
  const reply = await bridge.request({ type: "validate_graph", graph: level().name, model });
  if (reply.type === "error") return [{ node: null, field: null, message: reply.message }];
  return reply.problems || [];
}

function showProblems(problems) {
  state.problems = problems.map((p) => ({ node: p.node ?? null, field: p.field ?? null, message: p.message }));
  const ul = $("problems");
  ul.textContent = "";
  for (const p of state.problems) {
    const li = document.createElement("li");
    li.textContent = `${p.node ? p.node + (p.field ? "." + p.field : "") + ": " : ""}${p.message}`;
    li.dataset.node = p.node || "";
    li.dataset.field = p.field || "";
    ul.appendChild(li);
  }
}

// -- graph list, palette -------------------------------------------------------------------------
async function listGraphs() {
  const reply = await bridge.request({ type: "list_graphs" });
  const ul = $("graphs");
  ul.textContent = "";
  for (const g of reply.graphs || []) {
    const li = document.createElement("li");
    li.dataset.graph = g.name;
    li.textContent = g.name;
    li.title = g.error ? g.error : (g.description || g.title || g.name);
    if (g.error) li.classList.add("error");
    li.addEventListener("click", () => open(g.name).catch((err) => toast(`${g.name}: ${err.message || err}`, "error")));
    ul.appendChild(li);
  }
  return reply.graphs || [];
}

function renderPalette() {
  const q = $("palette-search").value.trim().toLowerCase();
  const ul = $("palette");
  ul.textContent = "";
  const items = session.catalogue.filter((n) => !q || n.name.toLowerCase().includes(q)
    || (n.doc || "").toLowerCase().split("\n")[0].includes(q));
  for (const n of items.slice(0, 200)) {
    const li = document.createElement("li");
    li.dataset.type = n.name;
    li.textContent = n.name;
    li.title = n.doc || n.name;
    li.addEventListener("click", () => {
      if (!session.root) { toast("open a graph first", "info"); return; }
      const id = view.addNode(n.name);
      toast(`added ${id} (${n.name}): connect its inputs`, "info");
    });
    ul.appendChild(li);
  }
}

// -- opening -------------------------------------------------------------------------------------
async function fetchSource(name) {
  if (hasSource()) {
    const src = await bridge.request({ type: "get_graph", graph: name });
    if (src.type === "error") throw new Error(src.message);
    return src;
  }
  // a v1.0 server: describe_graph only (no model, read-only)
  const g = await bridge.request({ type: "describe_graph", graph: name });
  if (g.type === "error") throw new Error(g.message);
  throw new Error(`the server speaks protocol ${bridge.hello.version}: the editor needs get_graph (1.1)`);
}

async function open(name) {
  cancelCurrent();
  const src = await fetchSource(name);
  session.root = name;
  session.stack = [{ name, source: src, prefix: "", model: null }];
  session.overrides = {};
  session.inputs = {};
  const ui = (src.model && src.model.ui) || {};
  session.strokeStyles = (ui.stroke_styles && typeof ui.stroke_styles === "object") ? { ...ui.stroke_styles } : {};
  session.displayed.clear();
  state.displayed = [];
  state.graph = name;
  state.nodes = {};
  state.lastRun = null;
  if (fabflow.viewer) fabflow.viewer.clear();
  view.load(src);
  // a graph with problems opens too: they are shown on their nodes
  const probs = (src.problems || []).map((p) => ({ node: p.node ?? null, field: p.field ?? null, message: p.message }));
  view.setProblems(probs);
  showProblems(probs);
  const cam = src.model && src.model.ui && src.model.ui.camera;
  if (cam && fabflow.viewer && typeof fabflow.viewer.setCamera === "function") fabflow.viewer.setCamera(cam);
  paintStates();
  for (const li of $("graphs").children) li.classList.toggle("active", li.dataset.graph === name);
  renderCrumbs();
  updateButtons();
  updateOutputsNote();
  return view.summary();
}
fabflow.open = open;

async function openSubgraph(id) {
  const lv = level();
  const subName = lv.source.subgraphs && lv.source.subgraphs[id];
  if (!subName) { toast(`${id}: no subgraph to open`, "info"); return; }
  lv.model = view.model;
  lv.camera = view.camera();
  lv.structureEdited = view.structureEdited;
  const src = await fetchSource(subName);
  session.stack.push({ name: subName, source: src, prefix: `${lv.prefix}${id}/`, model: null });
  view.load(src);
  view.structureEdited = false;
  paintStates();
  renderCrumbs();
  updateButtons();
}
fabflow.openSubgraph = openSubgraph;

function goToLevel(k) {
  if (k >= session.stack.length - 1) return;
  level().model = view.model;
  session.stack.length = k + 1;
  const lv = level();
  const edited = lv.model;
  view.load({ ...lv.source, model: edited || lv.source.model });
  view.structureEdited = !!lv.structureEdited;
  if (lv.camera) {
    view.canvas.ds.offset = lv.camera.offset;
    view.canvas.ds.scale = lv.camera.scale;
  }
  paintStates();
  renderCrumbs();
  updateButtons();
}
fabflow.goToLevel = goToLevel;

function renderCrumbs() {
  const nav = $("crumbs");
  nav.textContent = "";
  session.stack.forEach((lv, k) => {
    if (k) {
      const s = document.createElement("span");
      s.className = "sep";
      s.textContent = "›";
      nav.appendChild(s);
    }
    const a = document.createElement("a");
    a.textContent = k ? `${lv.prefix.slice(0, -1).split("/").pop()} (${lv.name})` : lv.name;
    a.dataset.level = String(k);
    a.addEventListener("click", () => goToLevel(k));
    nav.appendChild(a);
  });
}

// -- running -------------------------------------------------------------------------------------
function schedule(reason) {
  clearTimeout(session.timer);
  session.scheduled = true;
  session.timer = setTimeout(() => {
    session.scheduled = false;
    rerun({ reason });
  }, DEBOUNCE_MS);
}

// nothing scheduled, validating or running (for the tests)
fabflow.idle = () => !session.scheduled && !session.current && !session.validating;

function cancelCurrent() {
  const cur = session.current;
  if (cur) {
    bridge.cancel(cur.runId);
    session.current = null;
  }
}

function requestedOutputs(extra = []) {
  const names = new Set();
  for (const d of session.displayed.values()) names.add(d.output || d.ref);
  for (const e of extra) names.add(e);
  return [...names];
}

function updateOutputsNote() {
  const outs = requestedOutputs();
  $("outputs-note").textContent = outs.length
    ? `computing: ${outs.join(", ")} (only what these need; "Run all" for every output)`
    : "click an output slot to compute and show it (\"Run all\" computes every output)";
}

async function rerun({ reason = "", extra = [], all = false } = {}) {
  if (!session.root) return null;
  // this run includes every edit so far: a rerun still waiting for its debounce is not needed
  clearTimeout(session.timer);
  session.scheduled = false;
  const root = session.stack[0];
  const rootModel = session.stack.length === 1 ? view.model : root.model;
  const structure = session.stack.length === 1 ? view.structureEdited : root.structureEdited;
  if (session.stack.length === 1) root.structureEdited = view.structureEdited;
  // the engine's verdict first: problems are shown on their nodes and fields, no run
  if (hasSource()) {
    session.validating = true;
    let problems;
    try {
      problems = await validate(view.model);
    } finally {
      session.validating = false;
    }
    showProblems(problems);
    view.setProblems(problems);
    if (problems.length) {
      setStatus(`${problems.length} problem${problems.length > 1 ? "s" : ""}: not run`, "bad");
      return null;
    }
  }
  if (session.stack.length > 1 && view.structureEdited) {
    toast(`links or nodes edited inside ${level().name}: Save it, then the graph reruns with it`, "info");
  }
  cancelCurrent();
  const msg = { graph: session.root };
  if (structure) {
    if (!canEdit()) {
      toast("the graph's structure was edited: running it needs a server started with --allow-edit", "error");
      return null;
    }
    msg.model = rootModel;
  }
  if (Object.keys(session.overrides).length) {
    // with a model the root's own params are already in it
    const ov = {};
    for (const [k, v] of Object.entries(session.overrides)) if (!msg.model || k.includes("/")) ov[k] = v;
    if (Object.keys(ov).length) msg.overrides = ov;
  }
  if (Object.keys(session.inputs).length) {
    msg.inputs = Object.fromEntries(Object.entries(session.inputs).map(([k, v]) => [k, { value: v }]));
  }
  if (!all) {
    msg.outputs = requestedOutputs(extra);
    // nothing on display and no param changed: nothing to compute (an empty list would mean
    // every output to the server, the optimizers included)
    if (!msg.outputs.length) {
      updateOutputsNote();
      setStatus("edited: click an output slot to compute it");
      return null;
    }
  }
  updateOutputsNote();
  return startRun(msg, reason);
}
fabflow.rerun = rerun;
fabflow.runAll = () => rerun({ all: true, reason: "run all" });

function startRun(msg, reason) {
  const record = { runId: null, reason, request: msg, started: [], computed: [], transitions: {}, unchanged: [],
    ok: null, cancelled: null, finished: null, error: null, outputs: null, t0: performance.now() };
  const prev = JSON.parse(JSON.stringify(state.nodes));
  const seen = new Set();
  const onEvent = (ev) => {
    const id = ev.node;
    const mark = (s, extra = {}) => {
      const old = state.nodes[id] || {};
      state.nodes[id] = { state: s, cached: false, unchanged: false, seconds: null, error: null, progress: null, ...extra };
      (record.transitions[id] = record.transitions[id] || []).push(s);
      seen.add(id);
      return old;
    };
    switch (ev.type) {
      case "run_started":
        for (const fid of flatIdsOnCanvas()) {
          state.nodes[fid] = { ...(state.nodes[fid] || {}), state: "queued", progress: null };
          (record.transitions[fid] = record.transitions[fid] || []).push("queued");
        }
        setStatus("running…");
        break;
      case "node_started":
        record.started.push(id);
        mark("running", { progress: 0 });
        break;
      case "node_progress":
        state.nodes[id] = { ...(state.nodes[id] || {}), state: "running", progress: ev.fraction };
        break;
      case "node_finished": {
        const s = ev.cached ? "cached" : ev.unchanged ? "unchanged" : "done";
        if (ev.unchanged) record.unchanged.push(id);
        if (!ev.cached) record.computed.push(id);
        mark(s, { cached: !!ev.cached, unchanged: !!ev.unchanged, seconds: ev.seconds, items: ev.items ?? null });
        break;
      }
      case "node_failed":
        mark("failed", { error: ev.error });
        break;
      case "node_skipped":
        mark("skipped", { error: ev.reason || null });
        break;
      case "result":
        record.outputs = ev.outputs;
        record.missing = ev.missing;
        onResult(ev);
        break;
      case "error":
        record.error = ev;
        if (ev.details && ev.details.problems) {
          const probs = ev.details.problems.map((p) => ({ node: p.node ?? null, field: p.field ?? null, message: p.message }));
          showProblems(probs);
          view.setProblems(probs);
        }
        toast(ev.message, "error");
        break;
      case "run_finished":
        for (const [fid, st] of Object.entries(ev.nodes || {})) {
          if (seen.has(fid)) continue;
          const s = st.state === "cached" ? "cached" : st.state === "failed" ? "failed"
            : st.state === "skipped" ? "skipped" : st.state === "computed" ? "done" : null;
          if (s) state.nodes[fid] = { state: s, cached: !!st.cached, unchanged: false, seconds: st.seconds, error: st.error, progress: null };
        }
        // nodes this run did not need keep what they showed before
        for (const [fid, st] of Object.entries(state.nodes)) {
          if (st.state === "queued" || (st.state === "running" && ev.cancelled)) {
            if (prev[fid]) state.nodes[fid] = prev[fid]; else delete state.nodes[fid];
          }
        }
        break;
      default:
        break;
    }
    paintStates();
  };
  const run = bridge.run(msg, onEvent);
  record.runId = run.runId;
  session.current = run;
  state.runs += 1;
  run.done.then((r) => {
    record.ok = r.ok;
    record.cancelled = r.cancelled;
    record.finished = r.finished;
    record.nodes = r.finished ? r.finished.nodes : null;
    record.counts = r.finished ? r.finished.counts : null;
    record.seconds = r.finished ? r.finished.seconds : null;
    if (r.error && !record.error) {
      record.error = r.error;
      toast(r.error.message || String(r.error.code), "error");
    }
    record.wallMs = performance.now() - record.t0;
    if (session.current && session.current.runId === run.runId) session.current = null;
    state.lastRun = record;
    (state.history = state.history || []).push(record);
    if (state.history.length > 20) state.history.shift();
    if (r.cancelled) setStatus("run cancelled (superseded)");
    else if (r.ok) setStatus(`done in ${(r.finished.seconds || 0).toFixed(2)} s`, "ok");
    else setStatus(r.error ? `refused: ${r.error.message || r.error.code}` : "finished with failures", "bad");
    paintStates();
  });
  state.current = record;
  return run;
}

function flatIdsOnCanvas() {
  const lv = level();
  const ids = [];
  for (const id of view.byId.keys()) if (id !== "@outputs") ids.push(`${lv.prefix}${id}`);
  return ids;
}

// Node states of the current canvas level from the flat states (subgraph nodes: their members').
function paintStates() {
  const lv = level();
  if (!lv) return;
  const p = lv.prefix;
  const out = {}, items = {};
  for (const id of view.byId.keys()) {
    const flat = `${p}${id}`;
    if (state.nodes[flat]) out[id] = state.nodes[flat];
    if (state.nodes[flat] && state.nodes[flat].items) items[id] = state.nodes[flat].items;
    const node = view.byId.get(id);
    if (node.ff.kind === "sub") {
      const members = Object.entries(state.nodes).filter(([k]) => k.startsWith(`${flat}/`)).map(([, v]) => v);
      if (members.length) out[id] = aggregate(members);
    }
  }
  view.setStates(out, items);
}

function aggregate(members) {
  const has = (s) => members.some((m) => m.state === s);
  const failed = members.find((m) => m.state === "failed");
  if (failed) return { state: "failed", error: failed.error };
  if (has("running")) {
    const prog = members.filter((m) => m.state !== "queued").length / members.length;
    return { state: "running", progress: prog };
  }
  if (has("queued")) return { state: "queued" };
  if (members.every((m) => m.state === "cached")) return { state: "cached", cached: true };
  if (has("skipped") && !has("done")) return { state: "skipped" };
  const seconds = members.reduce((a, m) => a + (m.seconds || 0), 0);
  return { state: "done", seconds };
}

// -- viewer --------------------------------------------------------------------------------------
// what the viewer calls when the designer picks seeds or draws strokes
fabflow.hooks = {
  onSeeds: (points) => pickedSeeds(points),
  onStrokes: (strokes, extra) => pickedStrokes(strokes, extra),
  picks: () => currentPicks(),
  tools: document.getElementById("viewer-tools"),
};

function rootModel() {
  return session.stack.length === 1 ? view.model : session.stack[0].model;
}

function inputValue(name) {
  if (name in session.inputs) return session.inputs[name];
  const decl = (rootModel().inputs || {})[name];
  const d = decl && typeof decl === "object" && !Array.isArray(decl) ? decl.default : decl;
  return isWrapped(d) ? d.value : d;
}

// the graph's current seeds / strokes (the viewer starts picking from them)
function currentPicks() {
  if (!session.root) return {};
  const out = {};
  const sb = bindingOf("frame.decompose", "seeds", "param");
  if (sb) {
    const v = sb.input ? inputValue(sb.input) : ((rootModel().nodes[sb.node] || {}).params || {}).seeds;
    if (Array.isArray(v)) out.seeds = v;
  }
  const kb = bindingOf("sculpt.decompose", "strokes", "in");
  if (kb && kb.input) {
    const v = inputValue(kb.input);
    if (Array.isArray(v)) out.strokes = v;
    const styles = session.strokeStyles[kb.input];
    if (Array.isArray(styles)) out.styles = styles;
  }
  return out;
}

async function createViewerGuarded() {
  try {
    const mod = await import("./viewer/viewer.js");
    fabflow.viewer = mod.createViewer($("viewer"), fabflow.hooks);
  } catch (err) {
    fabflow.viewerError = String(err);
    console.warn("viewer unavailable:", err); // eslint-disable-line no-console
  }
}

// Inside an opened subgraph the run is still the top graph's: a port can be shown when the
// subgraph exposes it as one of its outputs (then it is "<node>.<output>" up there); null else.
function subgraphOutput(info) {
  const lv = level();
  const path = lv.prefix.slice(0, -1);
  const outs = view.model.outputs || {};
  const nodeId = info.ref.split(".")[0];
  const single = view.byId.has(nodeId) && (view.byId.get(nodeId).outputs || []).length === 1;
  const name = info.output || Object.keys(outs).find((k) => outs[k] === info.ref
    || (single && outs[k] === nodeId));
  if (!name || path.includes("/")) return null;
  return { ...info, ref: `${path}.${name}`, output: undefined, label: `${path}.${name}` };
}
fabflow.subgraphOutput = subgraphOutput;

function showOutput(info) {
  const lv = level();
  if (lv.prefix) {
    const up = subgraphOutput(info);
    if (!up) {
      toast(`${info.ref} is inside ${lv.name}: only its outputs can be shown from here`, "info");
      return Promise.resolve(null);
    }
    info = up;
  }
  const key = info.output || info.ref;
  session.displayed.set(key, info);
  state.displayed = [...session.displayed.keys()];
  updateOutputsNote();
  return rerun({ reason: `show ${key}`, extra: [key] });
}
fabflow.showOutput = (ref) => showOutput(ref.includes(".") || ref.startsWith("$") ? { ref, label: ref } : { ref, output: ref, label: `output ${ref}` });

function onResult(ev) {
  const outs = ev.outputs || {};
  const arrived = performance.now();
  state.lastResult = { keys: Object.keys(outs), missing: ev.missing || [] };
  for (const [key, info] of session.displayed) {
    const name = info.output || info.ref;
    if (!(name in outs)) continue;
    const value = outs[name] && outs[name].value;
    const type = (value && value.$type) || info.type || "";
    if (fabflow.viewer) {
      try {
        info.shown = fabflow.viewer.show(key, value, { type, label: info.label || key });
        if (info.shown && info.shown.ok === false && info.shown.note) toast(`${key}: ${info.shown.note}`, "info");
      } catch (err) {
        toast(`viewer: ${key}: ${err.message || err}`, "error");
      }
    }
  }
  // how long the designer waited: from the last widget change to the picture redrawn
  const shown = performance.now();
  state.lastShown = { keys: Object.keys(outs), resultToShownMs: shown - arrived,
    editToShownMs: session.editAt ? shown - session.editAt : null };
  session.editAt = null;
}

// seeds / strokes picked in the viewer become graph input values, then the graph reruns
function bindingOf(nodeType, field, kind) {
  const root = session.stack[0];
  const model = session.stack.length === 1 ? view.model : root.model;
  for (const [id, e] of Object.entries(model.nodes || {})) {
    if (e.type !== nodeType) continue;
    const v = kind === "param" ? (e.params || {})[field] : (e.in || {})[field];
    if (typeof v === "string" && v.startsWith("$")) return { input: v.slice(1), node: id };
    return { node: id };
  }
  return null;
}

function pickedSeeds(points) {
  const b = bindingOf("frame.decompose", "seeds", "param");
  if (!b) { toast("no frame.decompose in this graph for the seeds", "info"); return; }
  const value = points.map((p) => p.map(Number));
  if (b.input) setInputValue(b.input, value);
  else { session.overrides[`${b.node}.seeds`] = value; schedule("seeds"); }
}

// The strokes become the input feeding sculpt.decompose's strokes, their styles (the toolpath
// direction the designer chose per stroke: long | short) the input feeding its styles param
// (the sculpt graphs' stroke_styles; sculpt.toolpaths with axis: stroke follows them). The page
// also keeps the styles in the layout section (ui.stroke_styles) for graphs without that input.
function pickedStrokes(strokes, extra = {}) {
  const b = bindingOf("sculpt.decompose", "strokes", "in");
  if (!b || !b.input) { toast("no graph input feeds sculpt.decompose's strokes", "info"); return; }
  const styles = extra && Array.isArray(extra.styles) && extra.styles.length === strokes.length
    ? extra.styles.map((s) => (s === "long" || s === "short" ? s : null)) : null;
  if (styles) session.strokeStyles[b.input] = styles.slice();
  const sb = bindingOf("sculpt.decompose", "styles", "param");
  if (sb && sb.input) setInputValue(sb.input, styles);
  setInputValue(b.input, strokes);
}

function setInputValue(name, value) {
  session.inputs[name] = value;
  const root = session.stack[0];
  const model = session.stack.length === 1 ? view.model : root.model;
  const decl = model.inputs[name];
  if (decl && typeof decl === "object" && !Array.isArray(decl)) decl.default = isWrapped(decl.default) ? { value } : value;
  else model.inputs[name] = value;
  const node = session.stack.length === 1 ? view.byId.get(`$${name}`) : null;
  const w = node && (node.widgets || []).find((x) => x.ff && x.ff.param === "value");
  if (w) { w.value = w.ff.json ? JSON.stringify(value) : value; view.canvas.setDirty(true, false); }
  schedule("input");
}
fabflow.setInputValue = setInputValue;

// -- saving --------------------------------------------------------------------------------------
function modelToSave() {
  const m = JSON.parse(JSON.stringify(view.model));
  const ui = (m.ui && typeof m.ui === "object") ? m.ui : {};
  ui.nodes = view.positions();
  if (session.stack.length === 1 && Object.keys(session.strokeStyles).length) {
    ui.stroke_styles = { ...(ui.stroke_styles || {}), ...session.strokeStyles };
  }
  const v = fabflow.viewer;
  const cam = v && typeof v.getCamera === "function" ? v.getCamera() : null;
  if (cam) ui.camera = cam;
  m.ui = ui;
  return m;
}

async function save() {
  const lv = level();
  const reply = await bridge.request({ type: "save_graph", graph: lv.name, model: modelToSave() });
  if (reply.type === "error") { toast(`not saved: ${reply.message}`, "error"); return reply; }
  toast(`saved ${reply.file}`, "info");
  setStatus(`saved ${lv.name}`, "ok");
  fabflow.lastSaved = reply;
  return reply;
}
fabflow.save = save;

function yamlScalar(v) {
  if (v === null || v === undefined) return "null";
  if (typeof v === "number" || typeof v === "boolean") return String(v);
  const s = String(v);
  return /^[A-Za-z_$][A-Za-z0-9_.$/-]*$/.test(s) && !/^(true|false|null|yes|no|on|off)$/i.test(s) ? s : JSON.stringify(s);
}

// A plain YAML rendering (flow style for inner values; JSON is YAML) for "Save as" when the
// server cannot render the file itself.
export function toYaml(model) {
  const lines = [];
  const flow = (v) => (v !== null && typeof v === "object") ? JSON.stringify(v) : yamlScalar(v);
  for (const [k, v] of Object.entries(model)) {
    if (v !== null && typeof v === "object" && !Array.isArray(v) && Object.keys(v).length) {
      lines.push(`${k}:`);
      for (const [k2, v2] of Object.entries(v)) {
        if (v2 !== null && typeof v2 === "object" && !Array.isArray(v2) && (k === "nodes")) {
          lines.push(`  ${yamlScalar(k2)}:`);
          for (const [k3, v3] of Object.entries(v2)) lines.push(`    ${yamlScalar(k3)}: ${flow(v3)}`);
        } else lines.push(`  ${yamlScalar(k2)}: ${flow(v2)}`);
      }
    } else if (typeof v === "string" && v.includes("\n")) {
      lines.push(`${k}: ${JSON.stringify(v)}`);
    } else lines.push(`${k}: ${flow(v)}`);
  }
  return lines.join("\n") + "\n";
}

async function saveAs() {
  const lv = level();
  const model = modelToSave();
  let text = null;
  let file = `${lv.name.split("/").pop()}.yaml`;
  let how = "server";
  if (hasSource()) {
    // the server's own rendering (its round trip keeps the file's comments); a server
    // without render_graph answers unknown_type and the page writes plain YAML itself
    const reply = await bridge.request({ type: "render_graph", graph: lv.name, model });
    if (reply.type !== "error") { text = reply.yaml; if (reply.file) file = reply.file.split("/").pop(); }
  }
  if (text === null) { text = toYaml(model); how = "page"; }
  const a = document.createElement("a");
  a.href = URL.createObjectURL(new Blob([text], { type: "application/x-yaml" }));
  a.download = file;
  document.body.appendChild(a);
  a.click();
  a.remove();
  fabflow.lastDownload = { file, text, how };
  return fabflow.lastDownload;
}
fabflow.saveAs = saveAs;

function updateButtons() {
  const lv = level();
  const editable = !!(lv && lv.source && lv.source.editable && canEdit());
  $("save").disabled = !editable;
  $("save").title = editable ? `write ${lv.source.file}` : "the server was not started with --allow-edit, or the file is not below a --graphs folder";
  $("save-as").disabled = !lv;
}

function toggleViewer(show = null) {
  const hide = show === null ? !document.body.classList.contains("no-viewer") : !show;
  document.body.classList.toggle("no-viewer", hide);
  view.resize();
  window.dispatchEvent(new Event("resize"));
  view.fit();
}
fabflow.toggleViewer = toggleViewer;

// -- start ---------------------------------------------------------------------------------------
async function start() {
  try {
    const hello = await bridge.connect();
    setStatus(`connected (protocol ${hello.version})`, "ok");
    bridge.addEventListener("close", () => setStatus("connection lost, reconnecting…", "bad"));
    bridge.addEventListener("hello", (e) => setStatus(`connected (protocol ${e.detail.version})`, "ok"));
    const [graphs, nodes] = await Promise.all([listGraphs(), bridge.request({ type: "list_nodes" })]);
    fabflow.graphs = graphs;
    session.catalogue = (nodes.nodes || []).slice().sort((a, b) => a.name.localeCompare(b.name));
    view.setCatalogue(session.catalogue);
    renderPalette();
    $("palette-search").addEventListener("input", renderPalette);
    $("run-all").addEventListener("click", () => fabflow.runAll());
    $("fit").addEventListener("click", () => view.fit());
    $("toggle-viewer").addEventListener("click", () => toggleViewer());
    $("save").addEventListener("click", () => save());
    $("save-as").addEventListener("click", () => saveAs());
    updateOutputsNote();
    await createViewerGuarded();
    fabflow.ready = true;
    const g = params.get("graph");
    if (g) await open(g);
  } catch (err) {
    setStatus(`not connected: ${err.message}`, "bad");
    throw err;
  }
}

fabflow.session = session;
fabflow.started = start();
