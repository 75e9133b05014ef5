// Param widgets for litegraph nodes, generated from the node catalogue (`list_nodes`).
//
//   Range (float/int with `range`)  -> "ffrange": a slider with its bounds and a number box on
//                                      one row (drag the slider; click the box for an exact value)
//   choices (Literal)               -> combo
//   bool                            -> toggle
//   str                             -> text field
//   list / Any / other JSON         -> JSON text field (parsed; a parse error is shown on it)
//   int/float without range         -> number
// Every widget keeps the param's doc (`w.ff.doc`) for the canvas's tooltip, and `w.ff.error`
// (a validation problem of that field) which it draws in red.

const ERR = "#ff6b6b";

export function isRange(spec) {
  return (spec.type === "float" || spec.type === "int") && Array.isArray(spec.range);
}

// Slider bounds of a range: the declared ones, an open end replaced by a span around the
// default (the number box still takes any value the range allows).
export function sliderBounds(spec, value) {
  let [lo, hi] = spec.range;
  const ref = Math.abs(Number(value ?? spec.default ?? 1)) || 1;
  if (lo === null || lo === undefined) lo = hi !== null && hi !== undefined ? Math.min(-4 * ref, hi - ref) : -4 * ref;
  if (hi === null || hi === undefined) hi = Math.max(lo + ref, 4 * ref);
  if (!(hi > lo)) hi = lo + 1;
  return [lo, hi];
}

export function formatNumber(v, isInt = false) {
  if (v === null || v === undefined || Number.isNaN(Number(v))) return String(v);
  const x = Number(v);
  if (isInt) return String(Math.round(x));
  if (x === 0) return "0";
  const a = Math.abs(x);
  if (a >= 1e5 || a < 1e-3) return x.toExponential(3).replace(/\.?0+e/, "e");
  return String(Number(x.toPrecision(4)));
}

function drawError(ctx, w, width, y, H) {
  if (!w.ff || !w.ff.error) return;
  ctx.save();
  ctx.strokeStyle = ERR;
  ctx.lineWidth = 2;
  ctx.strokeRect(13, y - 1, width - 26, H + 2);
  ctx.restore();
}

// The slider + number box widget (a litegraph custom widget: draw + mouse).
function rangeWidget(name, value, spec, onChange) {
  const isInt = spec.type === "int";
  const w = {
    type: "ffrange", name, value, options: {},
    ff: { doc: spec.doc || "", spec, error: null, isInt },
    draw(ctx, node, width, y, H) {
      const [lo, hi] = sliderBounds(spec, this.value);
      const margin = 15, split = Math.round((width - 2 * margin) * 0.62);
      const x0 = margin, x1 = margin + split, x2 = width - margin;
      ctx.fillStyle = LiteGraph.WIDGET_BGCOLOR;
      ctx.fillRect(x0, y, split, H);
      const t = Math.min(1, Math.max(0, (Number(this.value) - lo) / (hi - lo)));
      ctx.fillStyle = this.ff.error ? "#944" : "#5a7086";
      ctx.fillRect(x0, y, t * split, H);
      ctx.strokeStyle = LiteGraph.WIDGET_OUTLINE_COLOR;
      ctx.strokeRect(x0, y, split, H);
      ctx.fillStyle = LiteGraph.WIDGET_BGCOLOR;
      ctx.fillRect(x1 + 4, y, x2 - x1 - 4, H);
      ctx.strokeRect(x1 + 4, y, x2 - x1 - 4, H);
      ctx.font = "12px Arial";
      ctx.textAlign = "left";
      ctx.fillStyle = this.ff.error ? ERR : LiteGraph.WIDGET_SECONDARY_TEXT_COLOR;
      ctx.fillText(name, x0 + 6, y + H * 0.7);
      ctx.textAlign = "right";
      ctx.fillStyle = this.ff.error ? ERR : LiteGraph.WIDGET_TEXT_COLOR;
      ctx.fillText(formatNumber(this.value, isInt), x2 - 6, y + H * 0.7);
      drawError(ctx, this, width, y, H);
      this.ff.rects = { slider: [x0, split], box: [x1 + 4, x2 - x1 - 4] };
    },
    mouse(event, pos, node) {
      const r = this.ff.rects;
      if (!r) return false;
      const type = event.type;
      const down = type === "pointerdown" || type === "mousedown";
      const move = type === "pointermove" || type === "mousemove";
      const up = type === "pointerup" || type === "mouseup";
      if (down) this.ff.drag = pos[0] < r.box[0] ? "slider" : "box";
      if (this.ff.drag === "slider" && (down || move)) {
        const [lo, hi] = sliderBounds(spec, this.value);
        const t = Math.min(1, Math.max(0, (pos[0] - r.slider[0]) / r.slider[1]));
        let v = lo + t * (hi - lo);
        v = isInt ? Math.round(v) : Number(v.toPrecision(4));
        if (v !== this.value) {
          this.value = v;
          onChange(v, this, node);
        }
        return true;
      }
      if (up && this.ff.drag === "box" && pos[0] >= r.box[0]) {
        const canvas = node.graph && node.graph.list_of_graphcanvas && node.graph.list_of_graphcanvas[0];
        this.ff.drag = null;
        if (canvas) {
          canvas.prompt(name, this.value, (text) => {
            const v = Number(text);
            this.value = Number.isFinite(v) ? (isInt ? Math.round(v) : v) : text;
            onChange(this.value, this, node);
            node.setDirtyCanvas(true, true);
          }, event);
        }
        return true;
      }
      if (up) this.ff.drag = null;
      return false;
    },
    computeSize(width) { return [width, LiteGraph.NODE_WIDGET_HEIGHT]; },
  };
  return w;
}

// A text field (plain, or JSON parsed on commit): the label on the left, the value on the
// right cut to the room left with an ellipsis; a click opens litegraph's prompt.
function textWidget(name, text, doc, onCommit, multiline) {
  return {
    type: "fftext", name, value: text, options: {},
    ff: { doc, error: null },
    draw(ctx, node, width, y, H) {
      const margin = 15;
      ctx.fillStyle = LiteGraph.WIDGET_BGCOLOR;
      ctx.beginPath();
      ctx.roundRect(margin, y, width - 2 * margin, H, [H * 0.5]);
      ctx.fill();
      ctx.strokeStyle = this.ff.error ? ERR : LiteGraph.WIDGET_OUTLINE_COLOR;
      ctx.lineWidth = this.ff.error ? 2 : 1;
      ctx.stroke();
      ctx.lineWidth = 1;
      ctx.font = "12px Arial";
      ctx.textAlign = "left";
      ctx.fillStyle = this.ff.error ? ERR : LiteGraph.WIDGET_SECONDARY_TEXT_COLOR;
      ctx.fillText(name, margin * 2, y + H * 0.7);
      const room = width - 2 * margin - 2 * margin - ctx.measureText(name).width - 12;
      let t = String(this.value);
      if (ctx.measureText(t).width > room) {
        while (t.length > 1 && ctx.measureText(`${t}…`).width > room) t = t.slice(0, -1);
        t = `${t}…`;
      }
      ctx.textAlign = "right";
      ctx.fillStyle = LiteGraph.WIDGET_TEXT_COLOR;
      ctx.fillText(t, width - margin * 2, y + H * 0.7);
    },
    mouse(event, pos, node) {
      const up = event.type === "pointerup" || event.type === "mouseup";
      if (!up) return false;
      const canvas = node.graph && node.graph.list_of_graphcanvas && node.graph.list_of_graphcanvas[0];
      if (canvas) canvas.prompt(name, this.value, (v) => { onCommit(String(v), this); node.setDirtyCanvas(true, true); }, event, multiline);
      return true;
    },
    computeSize(width) { return [width, LiteGraph.NODE_WIDGET_HEIGHT]; },
  };
}

function jsonText(v) {
  try {
    return JSON.stringify(v);
  } catch {
    return String(v);
  }
}

// Add the widget for param `name` (catalogue entry `spec`, current `value`) to `node`.
// onChange(value) is called with the new (parsed) value.
export function addParamWidget(node, name, spec, value, onChange) {
  const doc = spec.doc || "";
  const call = (v, w) => onChange(v, w);
  let w;
  if (typeof value === "string" && value.startsWith("$")) {
    // bound to a graph input: shown as an input slot instead (canvas.js)
    return null;
  }
  if (Array.isArray(spec.choices) && spec.choices.length) {
    w = node.addWidget("combo", name, value ?? spec.default, (v) => call(v, w), { values: spec.choices.slice() });
  } else if (spec.type === "bool") {
    w = node.addWidget("toggle", name, !!(value ?? spec.default), (v) => call(!!v, w), {});
  } else if (isRange(spec)) {
    w = node.addCustomWidget(rangeWidget(name, value ?? spec.default ?? 0, spec, (v) => call(v, w)));
  } else if ((spec.type === "float" || spec.type === "int") && (typeof (value ?? spec.default) === "number")) {
    w = node.addWidget("number", name, value ?? spec.default, (v) => call(spec.type === "int" ? Math.round(v) : v, w),
      { precision: spec.type === "int" ? 0 : 4, step: spec.type === "int" ? 10 : 0.1 });
  } else if (spec.type === "str" && (value === undefined || value === null || typeof value === "string")) {
    w = node.addCustomWidget(textWidget(name, value ?? spec.default ?? "", doc, (v, wd) => {
      wd.value = v;
      call(v, wd);
    }, false));
  } else {
    // list, Any, or a value of another shape: an editable JSON field
    const shown = jsonText(value === undefined ? spec.default : value);
    w = node.addCustomWidget(textWidget(name, shown, doc, (text, wd) => {
      let v;
      try {
        v = JSON.parse(text);
      } catch (err) {
        wd.value = text;
        wd.ff.error = `not JSON: ${err.message}`;
        wd.ff.localError = true;
        node.setDirtyCanvas(true, true);
        if (node.ffView) node.ffView.localProblem(node, name, wd.ff.error);
        return;
      }
      wd.ff.localError = false;
      wd.ff.error = null;
      wd.value = jsonText(v);
      call(v, wd);
    }, true));
    w.ff.json = true;
  }
  w.ff = { ...(w.ff || {}), doc, spec, error: null, param: name };
  return w;
}

// A param spec for a subgraph node's param (no catalogue entry): inferred from its value.
export function specFromValue(name, value, type) {
  const t = type || (typeof value === "boolean" ? "bool" : typeof value === "number"
    ? (Number.isInteger(value) ? "float" : "float") : typeof value === "string" ? "str" : "list");
  return { name, type: t === "int" || t === "float" || t === "bool" || t === "str" ? t : "list",
    default: value, doc: `subgraph input ${name}${type ? ` (${type})` : ""}` };
}
