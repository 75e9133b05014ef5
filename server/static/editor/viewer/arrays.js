// Access to decoded port values: typed arrays ({dtype, shape, data} from ws.js's decodeFrame)
// or plain nested JS arrays (values typed in a graph, JSON), without per-element objects.

/** {data, shape} of an array-like value (typed array wrapper, typed array or nested list). */
export function arr(x) {
  if (x == null) return null;
  if (x.data !== undefined && x.shape !== undefined) return { data: x.data, shape: x.shape };
  if (ArrayBuffer.isView(x)) return { data: x, shape: [x.length] };
  if (Array.isArray(x)) {
    const shape = [];
    let y = x;
    while (Array.isArray(y)) {
      shape.push(y.length);
      y = y[0];
    }
    const flat = shape.length > 1 ? x.flat(shape.length - 1) : x;
    return { data: flat, shape };
  }
  return null;
}

/** Number of elements along the first axis. */
export function rows(x) {
  const a = arr(x);
  return a ? a.shape[0] || 0 : 0;
}

/** A Float32Array of the values (the typed array itself when it already is one). */
export function f32(x) {
  const a = arr(x);
  if (!a) return new Float32Array(0);
  if (a.data instanceof Float32Array) return a.data;
  const d = a.data;
  const out = new Float32Array(d.length);
  for (let i = 0; i < d.length; i++) out[i] = Number(d[i]);
  return out;
}

/** A Float64Array copy (for exact figures such as a field's min and max). */
export function f64(x) {
  const a = arr(x);
  if (!a) return new Float64Array(0);
  if (a.data instanceof Float64Array) return a.data;
  const d = a.data;
  const out = new Float64Array(d.length);
  for (let i = 0; i < d.length; i++) out[i] = Number(d[i]);
  return out;
}

/** A Uint32Array of non-negative integers (a view when the data are 32-bit already). */
export function u32(x) {
  const a = arr(x);
  if (!a) return new Uint32Array(0);
  const d = a.data;
  if (d instanceof Uint32Array) return d;
  if (d instanceof Int32Array) return new Uint32Array(d.buffer, d.byteOffset, d.length);
  const out = new Uint32Array(d.length);
  for (let i = 0; i < d.length; i++) out[i] = Number(d[i]);
  return out;
}

/** Int32Array (labels that may be -1). */
export function i32(x) {
  const a = arr(x);
  if (!a) return new Int32Array(0);
  const d = a.data;
  if (d instanceof Int32Array) return d;
  const out = new Int32Array(d.length);
  for (let i = 0; i < d.length; i++) out[i] = Number(d[i]);
  return out;
}

/** Finite min and max of a numeric array (NaN, NaN when there is none). */
export function minMax(d) {
  let lo = Infinity;
  let hi = -Infinity;
  for (let i = 0; i < d.length; i++) {
    const v = d[i];
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  return lo <= hi ? [lo, hi] : [NaN, NaN];
}

/** The port type name of a decoded value. */
export function typeOf(v, fallback = "") {
  if (v && typeof v === "object" && typeof v.$type === "string") return v.$type;
  return fallback || "";
}

/** True for a list of [x, y, z] points given as plain numbers. */
export function isPointList(v) {
  return Array.isArray(v) && v.length > 0 && v.every((p) => Array.isArray(p) && p.length === 3
    && p.every((c) => typeof c === "number"));
}
