// The graph canvas: a fabflow graph (the `model` of a `graph_source` reply) drawn and edited
// with litegraph. The model (plain JSON, as the YAML file is written) stays the source of
// truth; litegraph's LGraph is the view of it. Edits change the model and are reported to
// main.js through the hooks:
//   onParam(nodeId, param, value)        a param widget changed
//   onInputValue(name, value)            a graph input's value changed (its widget)
//   onDefaultParam(input, param, value)  a param of a graph input's default node changed
//   onStructure(reason)                  links / nodes changed (the run then sends the model)
//   onOutputClick({ref, type, label})    an output slot was clicked (ref: "node.port", "$in")
//   onOpenSubgraph(nodeId)               a subgraph node was double-clicked
//   validate(model) -> Promise<problems> the engine's verdict on a candidate model
//   onMessage(text, kind)                tell the user (a refused link)

import { addParamWidget, specFromValue, formatNumber } from "./widgets.js";

const FIXED_COLORS = {
  Mesh: "#7fb8ff", ScalarField: "#ffb347", VectorField: "#c38fff", FrameStripes: "#5fd3a8",
  Polylines: "#e6e68a", Patch: "#f08aa0", "list[Patch]": "#f08aa0", Frame: "#ff7b5c",
  ShellResult: "#9aa6b2", Report: "#bbbbbb", ndarray: "#8fa3a3", list: "#a8c66c",
  float: "#d9d9d9", int: "#d9d9d9", bool: "#d9d9d9", str: "#d9d9d9",
};

// A stable colour per port type ("list[Frame]" shares the hue of "Frame").
export function typeColor(type) {
  if (!type) return "#aaaaaa";
  if (FIXED_COLORS[type]) return FIXED_COLORS[type];
  const base = String(type).replace(/^list\[(.*)\]$/, "$1");
  if (FIXED_COLORS[base]) return FIXED_COLORS[base];
  let h = 0;
  for (const c of base) h = (h * 31 + c.charCodeAt(0)) >>> 0;
  return `hsl(${h % 360}, 60%, 66%)`;
}

const CATEGORY_COLORS = {
  mesh: ["#2f4a63", "#23384b"], fem: ["#5a4630", "#45361f"], field: ["#4b3a62", "#3a2d4d"],
  frame: ["#2f5a47", "#224536"], sculpt: ["#5e3340", "#482631"], viz: ["#3d4a4a", "#2f3939"],
  io: ["#3a3f47", "#2b2f35"], sub: ["#2d4f66", "#203c4f"],
};

const STATE_STYLE = {
  queued: { color: "#8899aa", text: "queued" },
  running: { color: "#f5c542", text: "running" },
  done: { color: "#59c36a", text: "done" },
  cached: { color: "#5aa9e6", text: "cached" },
  unchanged: { color: "#7bd3c4", text: "unchanged" },
  failed: { color: "#ff5f5f", text: "failed" },
  skipped: { color: "#888888", text: "skipped" },
};

function clone(x) {
  return x === undefined ? undefined : JSON.parse(JSON.stringify(x));
}

function uiPositions(model) {
  const ui = model && model.ui;
  return (ui && ui.nodes && typeof ui.nodes === "object") ? ui.nodes : {};
}

// The node a reference string points at: "$input" | "node" | "node.port" | literal.
export function parseRef(ref, nodeIds) {
  if (typeof ref !== "string") return { literal: ref };
  if (ref.startsWith("$")) return { input: ref.slice(1) };
  if (nodeIds.has(ref)) return { node: ref, port: null };
  const dot = ref.indexOf(".");
  if (dot > 0 && nodeIds.has(ref.slice(0, dot))) return { node: ref.slice(0, dot), port: ref.slice(dot + 1) };
  return { literal: ref };
}

// litegraph drops all text below a zoom of 0.6 ("low quality"); the editor keeps text down to
// LOW_QUALITY_BELOW so that a whole graph fitted to the canvas stays readable.
const LOW_QUALITY_BELOW = 0.3;

let FF_TYPE_REGISTERED = false;
function registerType() {
  if (FF_TYPE_REGISTERED) return;
  const drawNode = LGraphCanvas.prototype.drawNode;
  LGraphCanvas.prototype.drawNode = function (node, ctx) {
    const s = this.ds.scale;
    if (s >= LOW_QUALITY_BELOW && s < 0.6) {
      this.ds.scale = 0.6;
      try {
        return drawNode.call(this, node, ctx);
      } finally {
        this.ds.scale = s;
      }
    }
    return drawNode.call(this, node, ctx);
  };
  function FabflowNode() {
    this.properties = {};
  }
  FabflowNode.title = "fabflow node";
  LiteGraph.registerNodeType("fabflow/node", FabflowNode);
  FF_TYPE_REGISTERED = true;
}

export class GraphView {
  constructor(canvasEl, hooks = {}) {
    registerType();
    this.el = canvasEl;
    this.hooks = hooks;
    this.catalogue = new Map();
    this.graph = new LGraph();
    this.canvas = new LGraphCanvas(canvasEl, this.graph, { autoresize: true });
    const c = this.canvas;
    c.render_canvas_border = false;
    c.allow_searchbox = false;
    c.show_info = false;
    c.render_shadows = false;
    c.background_image = null;
    c.clear_background_color = "#1e2024";
    c.render_connections_border = false;
    c.highquality_render = true;
    c.links_render_mode = LiteGraph.SPLINE_LINK;
    this.loading = false;
    this.byId = new Map();     // fabflow node id (or "$input" / "@outputs") -> LGraphNode
    this.source = null;
    this.model = null;
    this.problems = [];
    this.states = {};
    this.itemCounts = {};
    this.pendingClick = null;
    this.showAllParams = new Set();
    // litegraph's own menus would add its demo node types, clone or paste nodes the model does
    // not know: the editor's menus offer only what it keeps in the model
    c.getCanvasMenuOptions = () => [
      { content: "Fit to view", callback: () => this.fit() },
      { content: "Auto layout", callback: () => { this.layout(true); this.fit(); } },
    ];
    c.getNodeMenuOptions = (node) => {
      const opts = [];
      if (node.ff.kind === "sub") opts.push({ content: "Open subgraph", callback: () => this.hooks.onOpenSubgraph && this.hooks.onOpenSubgraph(node.ff.id) });
      if (node.ff.kind === "node" || node.ff.kind === "sub" || node.ff.kind === "input") {
        const key = node.ff.id;
        opts.push({ content: this.showAllParams.has(key) ? "Fewer params" : "All params", callback: () => {
          if (this.showAllParams.has(key)) this.showAllParams.delete(key); else this.showAllParams.add(key);
          this.rebuild();
        } });
      }
      opts.push({ content: node.flags.collapsed ? "Expand" : "Collapse", callback: () => { node.collapse(); c.setDirty(true, true); } });
      opts.push(null, { content: "Remove", callback: () => { this.graph.remove(node); c.setDirty(true, true); } });
      return opts;
    };
    c.copyToClipboard = () => {};
    c.pasteFromClipboard = () => {};
    this._installHandlers();
    this.resize();
    window.addEventListener("resize", () => this.resize());
  }

  setCatalogue(nodes) {
    this.catalogue = new Map(nodes.map((n) => [n.name, n]));
  }

  resize() {
    const box = this.el.parentElement.getBoundingClientRect();
    this.canvas.resize(Math.max(100, Math.floor(box.width)), Math.max(100, Math.floor(box.height)));
  }

  // -- building -------------------------------------------------------------------------------
  load(source, { prefix = "" } = {}) {
    this.source = source;
    this.prefix = prefix;
    this.model = clone(source.model);
    if (!this.model.nodes) this.model.nodes = {};
    if (!this.model.inputs) this.model.inputs = {};
    if (!this.model.outputs) this.model.outputs = {};
    this.structureEdited = false;
    this.rebuild();
    const pos = uiPositions(this.model);
    const known = Object.keys(this.model.nodes).filter((id) => Array.isArray(pos[id])).length;
    if (known < Object.keys(this.model.nodes).length) this.layout(!known);
    this.fit();
  }

  rebuild() {
    this.loading = true;
    try {
      this.graph.clear();
      this.byId.clear();
      const m = this.model, ports = (this.source && this.source.ports) || {};
      const pos = uiPositions(m);
      for (const [name, decl] of Object.entries(m.inputs || {})) this._addInputNode(name, decl, pos);
      for (const [id, entry] of Object.entries(m.nodes || {})) this._addNode(id, entry, ports[id], pos);
      this._addOutputsNode(pos);
      this._wireAll();
    } finally {
      this.loading = false;
    }
    this.applyStates();
    this.applyProblems();
    this.canvas.setDirty(true, true);
  }

  _newNode(title, kind, id, category) {
    const node = LiteGraph.createNode("fabflow/node", title);
    node.title = title;
    node.ff = { kind, id, category };
    node.ffView = this;
    const [col, bg] = CATEGORY_COLORS[category] || CATEGORY_COLORS.io;
    node.color = col;
    node.bgcolor = bg;
    node.onDrawForeground = (ctx) => this._drawNode(node, ctx);
    node.onConnectInput = (slot, type, output, srcNode, srcSlot) => this._connectInput(node, slot, srcNode, srcSlot);
    node.onConnectionsChange = (side, slot, connected, link) => this._connectionChange(node, side, slot, connected, link);
    node.onDblClick = () => { if (kind === "sub" && this.hooks.onOpenSubgraph) this.hooks.onOpenSubgraph(id); };
    node.onRemoved = () => this._removed(node);
    node.getSlotMenuOptions = (slot) => {
      if (slot.output) {
        const i = node.outputs.indexOf(slot.output);
        const opts = [{ content: "Show in viewer", callback: () => this.hooks.onOutputClick && this.hooks.onOutputClick({ ref: this.refOf(node, i), type: slot.output.ff_type, label: this.refOf(node, i) }) }];
        if (slot.output.links && slot.output.links.length) opts.push({ content: "Disconnect Links", slot });
        return opts;
      }
      const i = node.inputs.indexOf(slot.input);
      return slot.input.link !== null && slot.input.link !== undefined
        ? [{ content: "Disconnect", callback: () => { node.disconnectInput(i); this.canvas.setDirty(true, true); } }] : [];
    };
    return node;
  }

  _place(node, id, pos) {
    const p = pos[id];
    if (Array.isArray(p) && p.length >= 2) node.pos = [Number(p[0]), Number(p[1])];
    this.graph.add(node);
    this.byId.set(id, node);
  }

  _addSlot(node, side, name, type, extra = {}) {
    const color = typeColor(type);
    const opts = { color_on: color, color_off: color, ff_type: type, label: extra.label, ...extra };
    if (side === "in") node.addInput(name, 0, opts);
    else node.addOutput(name, type || 0, opts);
  }

  _addInputNode(name, decl, pos) {
    const d = (decl && typeof decl === "object") ? decl : { type: "Any", default: decl };
    const node = this._newNode(`$${name}`, "input", `$${name}`, "io");
    node.ff.input = name;
    this._addSlot(node, "out", name, d.type || "Any");
    const dflt = d.default;
    if (dflt && typeof dflt === "object" && !Array.isArray(dflt) && typeof dflt.node === "string") {
      // a node-valued default (run as the flat node "$name"): its params are widgets
      node.ff.defaultNode = dflt.node;
      node.title = `$${name} = ${dflt.node}`;
      const spec = this.catalogue.get(dflt.node);
      const params = dflt.params || {};
      for (const p of (spec ? spec.params : [])) {
        if (!(p.name in params) && !this.showAllParams.has(`$${name}`)) continue;
        addParamWidget(node, p.name, p, params[p.name], (v) => {
          if (!d.default.params) d.default.params = {};
          d.default.params[p.name] = v;
          if (this.hooks.onDefaultParam) this.hooks.onDefaultParam(name, p.name, v);
        });
      }
      if (spec) this._moreButton(node, `$${name}`, spec.params.length - Object.keys(params).length);
    } else if (dflt !== undefined) {
      // {value: X} is the file's way to write a literal default that is itself a mapping
      const wrapped = isWrapped(dflt);
      const value = wrapped ? dflt.value : dflt;
      const spec = specFromValue(name, value, ["float", "int", "bool", "str"].includes(d.type) ? d.type : null);
      spec.doc = `graph input ${name} (${d.type || "Any"})`;
      addParamWidget(node, "value", spec, value, (v) => {
        d.default = wrapped ? { value: v } : v;
        if (this.hooks.onInputValue) this.hooks.onInputValue(name, v);
      });
    }
    node.size = node.computeSize();
    node.size[0] = Math.max(node.size[0], 200);
    this._place(node, `$${name}`, pos);
  }

  _addNode(id, entry, portInfo, pos) {
    const type = String(entry.type || "?");
    const isSub = /\.ya?ml$/.test(type);
    const spec = isSub ? null : this.catalogue.get(type);
    const category = isSub ? "sub" : type.split(".")[0];
    const node = this._newNode(id, isSub ? "sub" : "node", id, category);
    node.ff.type = type;
    node.ff.mapped = !!entry.map || !!(portInfo && portInfo.mapped);
    const ins = (portInfo && portInfo.inputs) || Object.fromEntries((spec ? spec.inputs : []).map((p) => [p.name, p.type]));
    const outs = (portInfo && portInfo.outputs) || Object.fromEntries((spec ? spec.outputs : []).map((p) => [p.name, p.type]));
    const params = entry.params || {};
    const paramNames = new Set((spec ? spec.params : []).map((p) => p.name));
    const wired = entry.in || {};
    for (const [p, t] of Object.entries(ins)) {
      if (isSub && p in params) continue; // a subgraph input given as a param: a widget below
      // a subgraph's inputs with defaults are many: only the wired ones get a slot
      if (isSub && !(p in wired) && !this.showAllParams.has(id)) continue;
      this._addSlot(node, "in", p, t);
    }
    for (const [p, v] of Object.entries(params)) {
      if (typeof v === "string" && v.startsWith("$")) this._addSlot(node, "in", p, ins[p] || "param", { ff_param: true, label: `${p} (param)` });
    }
    for (const [p, t] of Object.entries(outs)) this._addSlot(node, "out", p, t);
    node.title = isSub ? `${id}  ·  [${type}]` : `${id}  ·  ${type}`;
    const docs = spec ? spec.doc || "" : `subgraph ${type}: double-click to open`;
    node.ff.doc = docs;
    // params: the ones written in the file, the rest behind the "all params" button
    const showAll = this.showAllParams.has(id);
    if (spec) {
      for (const p of spec.params) {
        if (!(p.name in params) && !showAll) continue;
        addParamWidget(node, p.name, p, params[p.name], (v) => this._paramChanged(id, p.name, v));
      }
      for (const [p, v] of Object.entries(params)) {
        if (!paramNames.has(p) && !(typeof v === "string" && v.startsWith("$"))) {
          addParamWidget(node, p, specFromValue(p, v), v, (val) => this._paramChanged(id, p, val));
        }
      }
      this._moreButton(node, id, spec.params.length - Object.keys(params).length);
    } else {
      for (const [p, v] of Object.entries(params)) {
        if (typeof v === "string" && v.startsWith("$")) continue;
        addParamWidget(node, p, specFromValue(p, v, ins[p]), v, (val) => this._paramChanged(id, p, val));
      }
      const hidden = Object.keys(ins).filter((p) => !(p in wired) && !(p in params)).length;
      if (hidden || this.showAllParams.has(id)) {
        node.addWidget("button", this.showAllParams.has(id) ? "fewer inputs" : `+ ${hidden} inputs with defaults`, null, () => {
          if (this.showAllParams.has(id)) this.showAllParams.delete(id); else this.showAllParams.add(id);
          this.rebuild();
        });
      }
    }
    node.size = node.computeSize();
    node.size[0] = Math.max(node.size[0], 210);
    this._place(node, id, pos);
  }

  _moreButton(node, key, hidden) {
    if (hidden <= 0 && !this.showAllParams.has(key)) return;
    const label = this.showAllParams.has(key) ? "fewer params" : `+ ${hidden} more params`;
    node.addWidget("button", label, null, () => {
      if (this.showAllParams.has(key)) this.showAllParams.delete(key);
      else this.showAllParams.add(key);
      this.rebuild();
    });
  }

  _addOutputsNode(pos) {
    const outs = this.model.outputs || {};
    if (!Object.keys(outs).length) return;
    const node = this._newNode("outputs", "outputs", "@outputs", "io");
    const types = (this.source && this.source.output_types) || {};
    for (const name of Object.keys(outs)) this._addSlot(node, "in", name, types[name] || this._refType(outs[name]));
    node.size = node.computeSize();
    node.size[0] = Math.max(node.size[0], 180);
    this._place(node, "@outputs", pos);
  }

  _refType(ref) {
    const ids = new Set(Object.keys(this.model.nodes));
    const r = parseRef(ref, ids);
    const ports = (this.source && this.source.ports) || {};
    if (r.node) {
      const outs = (ports[r.node] && ports[r.node].outputs) || {};
      if (r.port) return outs[r.port];
      return Object.values(outs)[0];
    }
    if (r.input) {
      const d = this.model.inputs[r.input];
      return d && d.type;
    }
    return null;
  }

  // Resolve a reference to [LGraphNode, output slot index].
  _source(ref) {
    const ids = new Set(Object.keys(this.model.nodes));
    const r = parseRef(ref, ids);
    if (r.input !== undefined) {
      const n = this.byId.get(`$${r.input}`);
      return n ? [n, 0] : null;
    }
    if (r.node) {
      const n = this.byId.get(r.node);
      if (!n || !n.outputs || !n.outputs.length) return null;
      if (!r.port) return [n, 0];
      const i = n.outputs.findIndex((o) => o.name === r.port);
      return i >= 0 ? [n, i] : null;
    }
    return null;
  }

  _wireAll() {
    for (const [id, entry] of Object.entries(this.model.nodes)) {
      const node = this.byId.get(id);
      for (const [port, ref] of Object.entries(entry.in || {})) this._wire(ref, node, port);
      for (const [p, v] of Object.entries(entry.params || {})) {
        if (typeof v === "string" && v.startsWith("$")) this._wire(v, node, p);
      }
    }
    const outNode = this.byId.get("@outputs");
    if (outNode) for (const [name, ref] of Object.entries(this.model.outputs)) this._wire(ref, outNode, name);
  }

  _wire(ref, node, port) {
    const src = this._source(ref);
    const slot = node.inputs ? node.inputs.findIndex((s) => s.name === port) : -1;
    if (!src || slot < 0) return;
    const from = src[0].outputs[src[1]].ff_type, to = node.inputs[slot].ff_type;
    // a list into a port of its item type: the engine maps the node over the list
    if (from && to && from === `list[${to}]` && node.ff.kind !== "outputs") node.ff.mapped = true;
    this._allow = true;
    try {
      const link = src[0].connect(src[1], node, slot);
      if (link) link.color = typeColor(from);
    } finally {
      this._allow = false;
    }
  }

  // -- layout ---------------------------------------------------------------------------------
  // Layered layout: columns by longest path from the graph inputs, order in a column by the
  // mean row of the sources (one barycentre sweep), stacked with the nodes' real heights.
  layout(all = true) {
    const pos = uiPositions(this.model);
    const ids = [...this.byId.keys()];
    const preds = new Map(ids.map((id) => [id, []]));
    for (const link of Object.values(this.graph.links || {})) {
      if (!link) continue;
      const a = this.graph.getNodeById(link.origin_id), b = this.graph.getNodeById(link.target_id);
      if (a && b) preds.get(b.ff.id).push(a.ff.id);
    }
    const depth = new Map();
    const visit = (id, stack = new Set()) => {
      if (depth.has(id)) return depth.get(id);
      if (stack.has(id)) return 0;
      stack.add(id);
      const d = preds.get(id).length ? 1 + Math.max(...preds.get(id).map((p) => visit(p, stack))) : 0;
      stack.delete(id);
      depth.set(id, d);
      return d;
    };
    ids.forEach((id) => visit(id));
    // a graph input goes in the column just before its first consumer (not all in the first
    // column: graphs with many inputs would make one very tall column)
    const consumers = new Map(ids.map((id) => [id, []]));
    for (const [b, ps] of preds) for (const a of ps) consumers.get(a).push(b);
    for (const [id, n] of this.byId) {
      if (n.ff.kind !== "input") continue;
      const cs = consumers.get(id).filter((c) => c !== "@outputs").map((c) => depth.get(c));
      if (cs.length) depth.set(id, Math.max(0, Math.min(...cs) - 1));
    }
    let maxD = 0;
    for (const [id, d] of depth) if (id !== "@outputs") maxD = Math.max(maxD, d);
    if (this.byId.has("@outputs")) depth.set("@outputs", maxD + 1);
    const cols = [];
    for (const id of ids) {
      const d = depth.get(id);
      (cols[d] = cols[d] || []).push(id);
    }
    const row = new Map();
    const title = LiteGraph.NODE_TITLE_HEIGHT, gapY = 34, gapX = 70;
    const columns = cols.filter(Boolean);
    const dims = columns.map((col) => {
      col.sort((a, b) => {
        const ma = mean(preds.get(a).map((p) => row.get(p) ?? 0)), mb = mean(preds.get(b).map((p) => row.get(p) ?? 0));
        return ma - mb;
      });
      col.forEach((id, k) => row.set(id, k));
      const width = Math.max(...col.map((id) => this.byId.get(id).size[0]));
      const height = col.reduce((h, id) => h + this.byId.get(id).size[1] + title + gapY, 0);
      return { width, height };
    });
    // the columns in one band, or wrapped into bands below each other: the arrangement that
    // fits the canvas at the largest scale
    const W = this.canvas.canvas.width || 800, H = this.canvas.canvas.height || 600;
    let best = null;
    for (let bands = 1; bands <= Math.min(4, columns.length); bands++) {
      const total = dims.reduce((a, d) => a + d.width + gapX, 0), per = total / bands;
      const groups = [[]];
      let acc = 0;
      dims.forEach((d, k) => {
        if (acc > 0 && acc + (d.width + gapX) / 2 > per * groups.length && groups.length < bands) groups.push([]);
        groups[groups.length - 1].push(k);
        acc += d.width + gapX;
      });
      let w = 0, h = 0;
      for (const g of groups) {
        w = Math.max(w, g.reduce((a, k) => a + dims[k].width + gapX, 0));
        h += Math.max(...g.map((k) => dims[k].height)) + 60;
      }
      const scale = Math.min(W / w, H / h);
      if (!best || scale > best.scale * 1.05) best = { scale, groups };
    }
    let y0 = 40;
    for (const g of best.groups) {
      let x = 40, bandH = 0;
      for (const k of g) {
        let y = y0;
        for (const id of columns[k]) {
          const n = this.byId.get(id);
          if (all || !Array.isArray(pos[id])) n.pos = [x, y + title];
          y += n.size[1] + title + gapY;
        }
        bandH = Math.max(bandH, y - y0);
        x += dims[k].width + gapX;
      }
      y0 += bandH + 60;
    }
    this.canvas.setDirty(true, true);
  }

  fit() {
    const nodes = this.graph._nodes;
    if (!nodes.length) return;
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    for (const n of nodes) {
      x0 = Math.min(x0, n.pos[0]); y0 = Math.min(y0, n.pos[1] - LiteGraph.NODE_TITLE_HEIGHT);
      x1 = Math.max(x1, n.pos[0] + n.size[0]); y1 = Math.max(y1, n.pos[1] + n.size[1] + 24);
    }
    const w = this.canvas.canvas.width, h = this.canvas.canvas.height;
    const s = Math.min(1.1, Math.max(0.1, Math.min(w / (x1 - x0 + 60), h / (y1 - y0 + 60))));
    this.canvas.ds.scale = s;
    this.canvas.ds.offset = [-x0 + (w / s - (x1 - x0)) / 2, -y0 + (h / s - (y1 - y0)) / 2];
    this.canvas.setDirty(true, true);
  }

  camera() {
    return { offset: [...this.canvas.ds.offset], scale: this.canvas.ds.scale };
  }

  positions() {
    const out = {};
    for (const [id, n] of this.byId) out[id] = [Math.round(n.pos[0]), Math.round(n.pos[1])];
    return out;
  }

  // -- editing --------------------------------------------------------------------------------
  _paramChanged(id, param, value) {
    const entry = this.model.nodes[id];
    if (!entry.params) entry.params = {};
    entry.params[param] = value;
    if (this.hooks.onParam) this.hooks.onParam(id, param, value);
  }

  // The reference an output slot stands for ("node.port", "$input").
  refOf(node, slot) {
    if (node.ff.kind === "input") return `$${node.ff.input}`;
    const out = node.outputs[slot];
    return `${node.ff.id}.${out.name}`;
  }

  _connectInput(node, slot, srcNode, srcSlot) {
    if (this._allow || this.loading) return true;
    const ref = this.refOf(srcNode, srcSlot);
    const candidate = clone(this.model);
    const port = node.inputs[slot].name;
    this._applyLink(candidate, node, node.inputs[slot], ref);
    this._tryLink(candidate, node, slot, srcNode, srcSlot, port);
    return false; // connected (or refused) once the engine has answered
  }

  _applyLink(model, node, input, ref) {
    if (node.ff.kind === "outputs") {
      model.outputs[input.name] = ref;
    } else if (input.ff_param) {
      model.nodes[node.ff.id].params = model.nodes[node.ff.id].params || {};
      model.nodes[node.ff.id].params[input.name] = ref;
    } else {
      const e = model.nodes[node.ff.id];
      e.in = e.in || {};
      e.in[input.name] = ref;
    }
  }

  async _tryLink(candidate, node, slot, srcNode, srcSlot, port) {
    let problems = [];
    try {
      problems = this.hooks.validate ? await this.hooks.validate(candidate) : [];
    } catch (err) {
      problems = [{ node: node.ff.id, field: port, message: String(err.message || err) }];
    }
    const mine = problems.filter((p) => p.node === node.ff.id && (p.field === port || p.field === null || p.field === undefined));
    if (mine.length) {
      const why = mine.map((p) => p.message).join("; ");
      this.lastRefusal = { node: node.ff.id, port, ref: this.refOf(srcNode, srcSlot), message: why };
      if (this.hooks.onMessage) this.hooks.onMessage(`link refused: ${this.refOf(srcNode, srcSlot)} → ${node.ff.id}.${port}: ${why}`, "error");
      this.canvas.setDirty(true, true);
      return;
    }
    this.lastRefusal = null;
    this._allow = true;
    try {
      const link = srcNode.connect(srcSlot, node, slot);
      if (link) link.color = typeColor(srcNode.outputs[srcSlot].ff_type);
    } finally {
      this._allow = false;
    }
    this._applyLink(this.model, node, node.inputs[slot], this.refOf(srcNode, srcSlot));
    this._structure("link");
  }

  _connectionChange(node, side, slot, connected) {
    if (this.loading || side !== LiteGraph.INPUT || connected || this._removing) return;
    const input = node.inputs && node.inputs[slot];
    if (!input) return;
    if (node.ff.kind === "outputs") {
      delete this.model.outputs[input.name];
    } else if (node.ff.kind !== "input" && this.model.nodes[node.ff.id]) {
      const e = this.model.nodes[node.ff.id];
      if (input.ff_param) { if (e.params) delete e.params[input.name]; } else if (e.in) delete e.in[input.name];
    }
    this._structure("unlink");
  }

  _removed(node) {
    if (this.loading) return;
    const id = node.ff.id;
    if (node.ff.kind === "node" || node.ff.kind === "sub") delete this.model.nodes[id];
    else if (node.ff.kind === "input") delete this.model.inputs[node.ff.input];
    else if (node.ff.kind === "outputs") this.model.outputs = {};
    this.byId.delete(id);
    this._structure("remove");
  }

  _structure(reason) {
    this.structureEdited = true;
    if (this.hooks.onStructure) this.hooks.onStructure(reason);
  }

  uniqueId(type) {
    const base = String(type).split(".").pop().replace(/\.ya?ml$/, "").replace(/[^A-Za-z0-9_]/g, "_") || "node";
    let id = base, k = 2;
    while (this.model.nodes[id] || this.byId.has(id)) id = `${base}${k++}`;
    return id;
  }

  // Add a node of a catalogue type at the centre of the view (or at `at`).
  addNode(type, at = null) {
    const id = this.uniqueId(type);
    this.model.nodes[id] = { type, in: {}, params: {} };
    const c = this.canvas;
    const centre = at || [c.canvas.width / 2 / c.ds.scale - c.ds.offset[0] - 110, c.canvas.height / 2 / c.ds.scale - c.ds.offset[1] - 40];
    this.loading = true;
    try {
      this._addNode(id, this.model.nodes[id], null, { [id]: centre });
    } finally {
      this.loading = false;
    }
    this._structure("add");
    this.canvas.setDirty(true, true);
    return id;
  }

  // -- run states and problems ----------------------------------------------------------------
  setStates(states, itemCounts = {}) {
    this.states = states;
    this.itemCounts = itemCounts;
    this.applyStates();
  }

  applyStates() {
    this.canvas.setDirty(true, false);
  }

  setProblems(problems) {
    this.problems = problems || [];
    this.applyProblems();
  }

  localProblem(node, field, message) {
    this.problems = this.problems.filter((p) => !(p.node === node.ff.id && p.field === field));
    this.problems.push({ node: node.ff.id, field, message, local: true });
    this.applyProblems();
    if (this.hooks.onLocalProblem) this.hooks.onLocalProblem(this.problems);
  }

  applyProblems() {
    for (const n of this.byId.values()) {
      n.ff.problems = [];
      for (const w of n.widgets || []) if (w.ff && !w.ff.localError) w.ff.error = null;
    }
    for (const p of this.problems) {
      const n = this.nodeFor(p.node);
      if (!n) continue;
      n.ff.problems.push(p);
      const w = (n.widgets || []).find((x) => x.ff && x.ff.param === p.field);
      if (w) w.ff.error = p.message;
    }
    this.canvas.setDirty(true, false);
  }

  nodeFor(id) {
    if (id === null || id === undefined) return null;
    if (this.byId.has(id)) return this.byId.get(id);
    if (this.byId.has(`$${id}`)) return this.byId.get(`$${id}`);
    return null;
  }

  // -- drawing --------------------------------------------------------------------------------
  _drawNode(node, ctx) {
    const st = this.states[node.ff.id];
    const w = node.size[0], h = node.size[1], T = LiteGraph.NODE_TITLE_HEIGHT;
    if (node.ff.mapped || this.itemCounts[node.ff.id]) {
      const n = this.itemCounts[node.ff.id];
      ctx.fillStyle = "#ffd27f";
      ctx.font = "bold 12px Arial";
      ctx.textAlign = "left";
      ctx.fillText(n ? `×${n}` : "mapped", 6, h + 14);
    }
    for (const wd of node.widgets || []) {
      if (wd.ff && wd.ff.error && wd.type !== "ffrange" && wd.type !== "fftext") {
        ctx.save();
        ctx.strokeStyle = "#ff6b6b";
        ctx.lineWidth = 2;
        ctx.strokeRect(13, wd.last_y - 1, w - 26, LiteGraph.NODE_WIDGET_HEIGHT + 2);
        ctx.restore();
      }
    }
    if (st && st.state && STATE_STYLE[st.state]) {
      const style = STATE_STYLE[st.state];
      ctx.save();
      ctx.strokeStyle = style.color;
      ctx.lineWidth = st.state === "running" ? 3 : 2;
      ctx.strokeRect(-1, -T - 1, w + 2, h + T + 2);
      let text = style.text;
      if ((st.state === "done" || st.state === "unchanged") && typeof st.seconds === "number") text += ` ${st.seconds < 10 ? st.seconds.toFixed(2) : st.seconds.toFixed(1)} s`;
      if (st.state === "running" && typeof st.progress === "number") text += ` ${Math.round(100 * st.progress)}%`;
      ctx.font = "bold 11px Arial";
      const tw = ctx.measureText(text).width + 10;
      ctx.fillStyle = style.color;
      ctx.fillRect(w - tw, -T - 16, tw, 15);
      ctx.fillStyle = "#111";
      ctx.textAlign = "left";
      ctx.fillText(text, w - tw + 5, -T - 4.5);
      if (st.state === "running") {
        ctx.fillStyle = "#333";
        ctx.fillRect(0, -4, w, 4);
        ctx.fillStyle = style.color;
        ctx.fillRect(0, -4, w * Math.min(1, Math.max(0, st.progress || 0)), 4);
      }
      ctx.restore();
      if (st.state === "failed" && st.error) this._drawMessage(ctx, node, st.error, "#ff8080");
    }
    const probs = node.ff.problems || [];
    if (probs.length) {
      ctx.save();
      ctx.strokeStyle = "#ff4040";
      ctx.setLineDash([6, 3]);
      ctx.lineWidth = 2;
      ctx.strokeRect(-4, -T - 4, w + 8, h + T + 8);
      ctx.restore();
      const text = probs.map((p) => (p.field ? `${p.field}: ` : "") + p.message).join("\n");
      this._drawMessage(ctx, node, text, "#ff9b9b", st && st.state === "failed" ? 1 : 0);
    }
  }

  _drawMessage(ctx, node, text, color, skip = 0) {
    ctx.save();
    ctx.font = "12px Arial";
    ctx.fillStyle = color;
    ctx.textAlign = "left";
    const maxW = Math.max(220, node.size[0]);
    const lines = [];
    for (const para of String(text).split("\n")) {
      let line = "";
      for (const word of para.split(" ")) {
        const t = line ? `${line} ${word}` : word;
        if (ctx.measureText(t).width > maxW && line) { lines.push(line); line = word; } else line = t;
      }
      lines.push(line);
    }
    const y0 = node.size[1] + 16 + (node.ff.mapped ? 14 : 0) + skip * 16 * 3;
    lines.slice(0, 6).forEach((l, k) => ctx.fillText(l, 0, y0 + 15 * k));
    ctx.restore();
  }

  // -- pointer --------------------------------------------------------------------------------
  // The slot under a screen point: {node, side: "in" | "out", i} or null.
  slotAt(clientX, clientY) {
    const [x, y] = this.toCanvas(clientX, clientY);
    const nodes = this.graph._nodes;
    for (let k = nodes.length - 1; k >= 0; k--) {
      const n = nodes[k];
      for (const [side, list] of [["out", n.outputs], ["in", n.inputs]]) {
        for (let i = 0; i < (list || []).length; i++) {
          const p = n.getConnectionPos(side === "in", i);
          if (Math.abs(x - p[0]) <= 12 && Math.abs(y - p[1]) <= 9) return { node: n, side, i };
        }
      }
    }
    return null;
  }

  _installHandlers() {
    const el = this.el, box = el.parentElement;
    // Clicks on slots, seen before litegraph's own handlers (capture on the parent): a click
    // on an output slot shows that output (a drag still makes a link); a click on a row of the
    // outputs node shows that graph output (litegraph would pick the link up instead).
    box.addEventListener("pointerdown", (e) => {
      if (e.button !== 0) return;
      const hit = this.slotAt(e.clientX, e.clientY);
      this.pendingClick = null;
      if (!hit) return;
      if (hit.side === "out" || hit.node.ff.kind === "outputs") {
        this.pendingClick = { ...hit, x: e.clientX, y: e.clientY };
      }
      if (hit.side === "in" && hit.node.ff.kind === "outputs") {
        e.stopPropagation();
        e.preventDefault();
      }
    }, true);
    box.addEventListener("pointerup", (e) => {
      const pc = this.pendingClick;
      this.pendingClick = null;
      if (!pc) return;
      const ours = pc.side === "in";
      if (ours) { e.stopPropagation(); e.preventDefault(); }
      if (Math.hypot(e.clientX - pc.x, e.clientY - pc.y) > 5) return;
      const node = pc.node;
      let info;
      if (pc.side === "out") {
        const out = node.outputs[pc.i];
        info = { ref: this.refOf(node, pc.i), type: out.ff_type || out.type, label: this.refOf(node, pc.i) };
        // litegraph started dragging a link on the press: drop it
        const c = this.canvas;
        c.connecting_node = null;
        c.connecting_output = null;
        c.connecting_input = null;
        c.connecting_pos = null;
        c.connecting_slot = -1;
        c.setDirty(true, true);
      } else {
        const name = node.inputs[pc.i].name;
        info = { ref: name, output: name, type: node.inputs[pc.i].ff_type, label: `output ${name}` };
      }
      if (this.hooks.onOutputClick) this.hooks.onOutputClick(info);
    }, true);
    el.addEventListener("pointermove", (e) => {
      const tip = this.tooltipAt(e.clientX, e.clientY);
      if (el.title !== tip) el.title = tip;
    });
  }

  // Screen point -> canvas coordinates.
  toCanvas(clientX, clientY) {
    const r = this.el.getBoundingClientRect();
    const ds = this.canvas.ds;
    return [(clientX - r.left) / ds.scale - ds.offset[0], (clientY - r.top) / ds.scale - ds.offset[1]];
  }

  // Canvas coordinates -> screen point.
  toScreen(x, y) {
    const r = this.el.getBoundingClientRect();
    const ds = this.canvas.ds;
    return [r.left + (x + ds.offset[0]) * ds.scale, r.top + (y + ds.offset[1]) * ds.scale];
  }

  tooltipAt(clientX, clientY) {
    const [x, y] = this.toCanvas(clientX, clientY);
    const node = this.graph.getNodeOnPos(x, y, this.graph._nodes, 5);
    if (!node) return "";
    const ly = y - node.pos[1];
    for (const w of node.widgets || []) {
      if (w.last_y !== undefined && ly >= w.last_y && ly <= w.last_y + LiteGraph.NODE_WIDGET_HEIGHT) {
        const doc = (w.ff && w.ff.doc) || "";
        const err = w.ff && w.ff.error ? `\n⚠ ${w.ff.error}` : "";
        return `${w.ff && w.ff.param ? w.ff.param : w.name}: ${doc}${err}`;
      }
    }
    const st = this.states[node.ff.id];
    const state = st && st.state ? `\n[${st.state}${st.error ? `: ${st.error}` : ""}]` : "";
    return `${node.ff.id}${node.ff.type ? ` (${node.ff.type})` : ""}\n${node.ff.doc || ""}${state}`.trim();
  }

  // Where a widget / slot is on the screen (for the browser tests and the page's own use).
  widgetRect(id, param) {
    const n = this.byId.get(id);
    if (!n) return null;
    const w = (n.widgets || []).find((x) => (x.ff && x.ff.param === param) || x.name === param);
    if (!w || w.last_y === undefined) return null;
    const [x0, y0] = this.toScreen(n.pos[0] + 15, n.pos[1] + w.last_y);
    const [x1, y1] = this.toScreen(n.pos[0] + n.size[0] - 15, n.pos[1] + w.last_y + LiteGraph.NODE_WIDGET_HEIGHT);
    const r = { x: x0, y: y0, width: x1 - x0, height: y1 - y0, type: w.type };
    if (w.ff && w.ff.rects) {
      const [sx, sw] = w.ff.rects.slider;
      r.slider = { x: this.toScreen(n.pos[0] + sx, 0)[0], width: sw * this.canvas.ds.scale };
      const [bx, bw] = w.ff.rects.box;
      r.box = { x: this.toScreen(n.pos[0] + bx, 0)[0], width: bw * this.canvas.ds.scale };
    }
    return r;
  }

  slotPos(id, side, name) {
    const n = this.byId.get(id);
    if (!n) return null;
    const list = side === "in" ? n.inputs : n.outputs;
    const i = (list || []).findIndex((s) => s.name === name);
    if (i < 0) return null;
    const p = n.getConnectionPos(side === "in", i);
    return this.toScreen(p[0], p[1]);
  }

  // A summary for tests: nodes and links as the canvas shows them.
  summary() {
    const nodes = {}, links = [];
    for (const [id, n] of this.byId) {
      nodes[id] = { kind: n.ff.kind, type: n.ff.type || null, inputs: (n.inputs || []).map((s) => s.name),
        outputs: (n.outputs || []).map((s) => s.name), pos: [...n.pos], size: [...n.size],
        widgets: (n.widgets || []).filter((w) => w.ff && w.ff.param).map((w) => ({ param: w.ff.param, type: w.type, value: w.value, error: w.ff.error || null, doc: w.ff.doc || "" })),
        problems: (n.ff.problems || []).map((p) => ({ field: p.field, message: p.message })) };
    }
    for (const l of Object.values(this.graph.links || {})) {
      if (!l) continue;
      const a = this.graph.getNodeById(l.origin_id), b = this.graph.getNodeById(l.target_id);
      links.push({ from: a.ff.id, out: a.outputs[l.origin_slot].name, to: b.ff.id, in: b.inputs[l.target_slot].name,
        color: l.color || null });
    }
    return { nodes, links };
  }
}

export function isWrapped(v) {
  return !!v && typeof v === "object" && !Array.isArray(v) && Object.keys(v).length === 1 && "value" in v;
}

function mean(xs) {
  return xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : 0;
}

export { formatNumber };
