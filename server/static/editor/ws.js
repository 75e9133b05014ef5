// The editor's side of the fabflow bridge protocol (docs/protocol.md, v1 + 1.1).
//
// decodeFrame(ArrayBuffer) -> message: a binary "FFW1" frame (or a text message's string)
// decoded into a plain object in which every wire value is decoded, without JSON for the
// arrays:
//   {"$array": i, dtype, shape} -> {dtype, shape, data}; data a typed array made for WebGL:
//       <f8 / <f4 -> Float32Array; <i8 <u8 <i4 <u4 -> Uint32Array (Int32Array if any value is
//       negative); |b1 -> Uint8Array; |i1 Int8Array, |u1 Uint8Array, <i2 Int16Array,
//       <u2 Uint16Array, <f2 Float32Array, <c8 Float32Array and <c16 Float64Array
//       (interleaved re, im)
//   {"$port": {type, fields}} -> {$type: type, ...fields}
//   {"$dict": {...}} -> object; {"$tuple": [...]} and {"$items": [[k, v], ...]} -> arrays;
//   {"$float": "nan" | "inf" | "-inf"} -> NaN / Infinity / -Infinity; {"$complex": [re, im]}
//   -> [re, im]; {"$data": [...], dtype, shape} (inline JSON arrays) -> like $array.
// The protocol's own wrappers stay: a result's outputs are {name: {value: <decoded>}}.
//
// class Bridge: one WebSocket to the server; hello 1.1, request/reply by id, runs with their
// events by run_id, cancel, and resume after a dropped connection (hello with session and
// last_seq; the server replays the missed events, requests without a reply are sent again).

export const PROTOCOL_VERSION = "1.1";
const MAGIC = 0x31574646; // "FFW1" read as a little-endian uint32

const TYPED = {
  "|b1": [Uint8Array, 1], "|i1": [Int8Array, 1], "|u1": [Uint8Array, 1],
  "<i2": [Int16Array, 2], "<u2": [Uint16Array, 2], "<i4": [Int32Array, 4],
  "<u4": [Uint32Array, 4], "<i8": [null, 8], "<u8": [null, 8], "<f2": [null, 2],
  "<f4": [Float32Array, 4], "<f8": [Float64Array, 8], "<c8": [Float32Array, 8],
  "<c16": [Float64Array, 16],
};

function count(shape) {
  let n = 1;
  for (const s of shape) n *= s;
  return n;
}

function halfToFloat(h) {
  const s = (h & 0x8000) ? -1 : 1, e = (h >> 10) & 0x1f, f = h & 0x3ff;
  if (e === 0) return s * Math.pow(2, -14) * (f / 1024);
  if (e === 31) return f ? NaN : s * Infinity;
  return s * Math.pow(2, e - 15) * (1 + f / 1024);
}

// 32-bit integers from little-endian 64-bit ones (the low words; values beyond 32 bits are
// not expected in index arrays). Int32Array when any value is negative, else Uint32Array.
function from64(buf, offset, n, signed) {
  const words = new Int32Array(buf, offset, 2 * n);
  let negative = false;
  if (signed) {
    for (let i = 1; i < 2 * n; i += 2) if (words[i] < 0) { negative = true; break; }
  }
  const out = negative ? new Int32Array(n) : new Uint32Array(n);
  for (let i = 0, j = 0; i < n; i++, j += 2) out[i] = words[j];
  return out;
}

// A typed array from `n` items of `dtype` starting at byte `offset` of `buf` (8-aligned).
export function typedArray(buf, offset, dtype, shape) {
  const spec = TYPED[dtype];
  if (!spec) throw new Error(`unsupported dtype ${dtype}`);
  const n = count(shape);
  switch (dtype) {
    case "<f8": return Float32Array.from(new Float64Array(buf, offset, n));
    case "<i8": return from64(buf, offset, n, true);
    case "<u8": return from64(buf, offset, n, false);
    case "<i4": {
      const a = new Int32Array(buf, offset, n);
      for (let i = 0; i < n; i++) if (a[i] < 0) return a.slice();
      return new Uint32Array(buf.slice(offset, offset + 4 * n));
    }
    case "<u4": return new Uint32Array(buf.slice(offset, offset + 4 * n));
    case "<f2": {
      const h = new Uint16Array(buf, offset, n), out = new Float32Array(n);
      for (let i = 0; i < n; i++) out[i] = halfToFloat(h[i]);
      return out;
    }
    case "<c8": return new Float32Array(buf.slice(offset, offset + 8 * n));
    case "<c16": return new Float64Array(buf.slice(offset, offset + 16 * n));
    default: {
      const [T, size] = spec;
      return new T(buf.slice(offset, offset + size * n));
    }
  }
}

function fromData(data, dtype, shape) {
  const flat = Array.isArray(data) ? data.flat(Infinity) : [];
  const nums = flat.map((v) => (v && typeof v === "object" && "$float" in v) ? decodeFloat(v) : v);
  if (dtype === "<f8" || dtype === "<f4" || dtype === "<f2") return Float32Array.from(nums);
  if (dtype === "<c16") return Float64Array.from(nums);
  if (dtype === "<c8") return Float32Array.from(nums);
  if (["<i8", "<u8", "<i4", "<u4"].includes(dtype)) {
    return nums.some((v) => v < 0) ? Int32Array.from(nums) : Uint32Array.from(nums);
  }
  const [T] = TYPED[dtype] || [Float64Array];
  return T.from(nums.map(Number));
}

function decodeFloat(v) {
  const s = String(v.$float).toLowerCase();
  if (s === "nan") return NaN;
  if (s === "inf" || s === "+inf" || s === "infinity") return Infinity;
  if (s === "-inf" || s === "-infinity") return -Infinity;
  return Number(s);
}

// Decode every wire value inside `node` (a parsed JSON value); `arrays` are the message's
// buffers, already typed.
export function decodeValue(node, arrays = []) {
  if (Array.isArray(node)) return node.map((v) => decodeValue(v, arrays));
  if (node === null || typeof node !== "object") return node;
  if ("$array" in node) {
    const a = arrays[node.$array];
    if (!a) throw new Error(`missing buffer ${node.$array}`);
    return { dtype: node.dtype, shape: node.shape, data: a };
  }
  if ("$data" in node && "dtype" in node) {
    return { dtype: node.dtype, shape: node.shape, data: fromData(node.$data, node.dtype, node.shape) };
  }
  if ("$port" in node) {
    const p = node.$port;
    const fields = decodeValue(p.fields, arrays) || {};
    return { $type: p.type, ...fields };
  }
  if ("$dict" in node) return decodeValue(node.$dict, arrays);
  if ("$tuple" in node) return decodeValue(node.$tuple, arrays);
  if ("$items" in node) return decodeValue(node.$items, arrays);
  if ("$float" in node) return decodeFloat(node);
  if ("$complex" in node) return node.$complex.slice();
  const out = {};
  for (const k of Object.keys(node)) out[k] = decodeValue(node[k], arrays);
  return out;
}

// A protocol message from a WebSocket payload: ArrayBuffer (binary frame) or string (text).
export function decodeFrame(payload) {
  if (typeof payload === "string") {
    const msg = JSON.parse(payload);
    return decodeValue(msg, []);
  }
  const buf = payload instanceof ArrayBuffer ? payload : payload.buffer;
  const dv = new DataView(buf);
  if (buf.byteLength < 8 || dv.getUint32(0, true) !== MAGIC) throw new Error("bad frame: magic");
  const h = dv.getUint32(4, true);
  if (8 + h > buf.byteLength) throw new Error("bad frame: header length");
  const text = new TextDecoder().decode(new Uint8Array(buf, 8, h));
  const msg = JSON.parse(text);
  let offset = Math.ceil((8 + h) / 8) * 8;
  const arrays = [];
  for (const spec of msg.buffers || []) {
    const [, size] = TYPED[spec.dtype] || [null, 0];
    if (!size) throw new Error(`bad frame: dtype ${spec.dtype}`);
    const bytes = size * count(spec.shape);
    if (offset + bytes > buf.byteLength) throw new Error("bad frame: buffer past the end");
    arrays.push(typedArray(buf, offset, spec.dtype, spec.shape));
    offset += Math.ceil(bytes / 8) * 8;
  }
  delete msg.buffers;
  return decodeValue(msg, arrays);
}

let runCounter = 0;

export class Bridge extends EventTarget {
  // url: ws://host:port/ ; options: {token, client, reconnect (default true)}
  constructor(url, options = {}) {
    super();
    this.url = url;
    this.token = options.token || null;
    this.client = options.client || "fabflow-editor";
    this.reconnect = options.reconnect !== false;
    this.ws = null;
    this.hello = null;
    this.session = null;
    this.lastSeq = 0;
    this.nextId = 1;
    this.pending = new Map();   // id -> {msg, resolve, reject}
    this.runs = new Map();      // run_id -> {onEvent, resolve, result, finished, events}
    this.closed = false;
    this.connected = false;
    this.drops = 0;
    this._ready = null;
  }

  connect() {
    if (this._ready) return this._ready;
    this._ready = new Promise((resolve, reject) => this._open(resolve, reject, 0));
    return this._ready;
  }

  _open(resolve, reject, attempt) {
    const ws = new WebSocket(this.url);
    ws.binaryType = "arraybuffer";
    this.ws = ws;
    let greeted = false;
    ws.onopen = () => {
      const hello = { type: "hello", version: PROTOCOL_VERSION, client: this.client };
      if (this.token) hello.token = this.token;
      if (this.session) { hello.session = this.session; hello.last_seq = this.lastSeq; }
      ws.send(JSON.stringify(hello));
    };
    ws.onmessage = (ev) => {
      let msg;
      try {
        msg = decodeFrame(ev.data);
      } catch (err) {
        this._emit("protocol_error", { error: String(err) });
        return;
      }
      if (!greeted) {
        if (msg.type === "hello") {
          greeted = true;
          this.connected = true;
          const again = !!this.session;
          const resumed = again && msg.resumed;
          if (again && !resumed) {
            // a new session: the old one's runs are gone with it
            for (const [id, p] of this.pending) if (p.run) this.pending.delete(id);
            for (const runId of [...this.runs.keys()]) {
              this._finishRun(runId, { refused: { type: "error", code: "session_lost",
                message: "the connection dropped and the session expired" } });
            }
          }
          this.hello = msg;
          this.session = msg.session;
          if (!resumed) this.lastSeq = 0;
          // requests whose replies the drop lost are sent again (all of them are idempotent)
          for (const [id, p] of this.pending) {
            p.resent = resumed;
            ws.send(JSON.stringify({ ...p.msg, id }));
          }
          this._emit("hello", msg);
          resolve(msg);
          return;
        }
        if (msg.type === "error") {
          this.reconnect = false;
          reject(Object.assign(new Error(msg.message), { code: msg.code, reply: msg }));
          return;
        }
      }
      this._dispatch(msg);
    };
    ws.onclose = (ev) => {
      this.connected = false;
      this._emit("close", { code: ev.code, reason: ev.reason });
      if (this.closed || !this.reconnect || [4001, 4002].includes(ev.code)) {
        if (!greeted) reject(new Error(`connection closed (${ev.code}) ${ev.reason}`));
        return;
      }
      this.drops += 1;
      const delay = Math.min(2000, 100 * Math.pow(2, attempt));
      setTimeout(() => this._open(greeted ? () => {} : resolve, greeted ? () => {} : reject,
        greeted ? 0 : attempt + 1), delay);
    };
    ws.onerror = () => {};
  }

  _emit(type, detail) {
    this.dispatchEvent(new CustomEvent(type, { detail }));
  }

  _dispatch(msg) {
    if (typeof msg.seq === "number" && msg.seq > this.lastSeq) this.lastSeq = msg.seq;
    const runId = msg.run_id;
    if (msg.re !== undefined && msg.re !== null && this.pending.has(msg.re)) {
      const p = this.pending.get(msg.re);
      this.pending.delete(msg.re);
      if (p.run) {
        // a run request's reply: `accepted` (the run's first event) or an error refusing it
        if (msg.type === "error" && msg.code === "duplicate_run_id" && p.resent) {
          return; // the server had it before the drop: its events come with the replay
        }
        if (msg.type === "error" && !runId) {
          const run = this.runs.get(p.run);
          if (run) this._finishRun(p.run, { refused: msg });
          p.resolve(msg);
          return;
        }
        p.resolve(msg);
      } else {
        p.resolve(msg);
        return;
      }
    }
    if (runId && this.runs.has(runId)) {
      const run = this.runs.get(runId);
      if (msg.type === "result") run.result = msg;
      if (msg.type === "error") run.error = msg;
      try {
        if (run.onEvent) run.onEvent(msg);
      } catch (err) {
        console.warn("run event handler failed", err); // eslint-disable-line no-console
      }
      if (msg.type === "run_finished") this._finishRun(runId, { finished: msg });
      return;
    }
    this._emit("message", msg);
  }

  _finishRun(runId, { finished = null, refused = null }) {
    const run = this.runs.get(runId);
    if (!run) return;
    this.runs.delete(runId);
    run.resolve({
      runId,
      ok: !!(finished && finished.ok),
      cancelled: !!(finished && finished.cancelled),
      finished,
      result: run.result || null,
      error: refused || run.error || null,
    });
  }

  send(msg) {
    this.ws.send(JSON.stringify(msg));
  }

  // Send now when the connection is up and greeted; otherwise the message waits in `pending`
  // and goes out after the (re)connection's hello.
  _sendIfOpen(msg) {
    if (this.connected && this.ws && this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(msg));
  }

  // A request with a reply: resolves with the reply (an `error` reply resolves too: check
  // reply.type). Sent again after a resume if the drop lost its reply.
  request(msg) {
    const id = this.nextId++;
    return new Promise((resolve, reject) => {
      this.pending.set(id, { msg, resolve, reject });
      this._sendIfOpen({ ...msg, id });
    });
  }

  // Start a run. onEvent(msg) gets every event of the run (accepted ... run_finished).
  // Returns {runId, done}: done resolves with {runId, ok, cancelled, finished, result, error}.
  run(msg, onEvent = null) {
    const runId = msg.run_id || `ed${Date.now().toString(36)}-${++runCounter}`;
    const id = this.nextId++;
    let resolveDone;
    const done = new Promise((r) => { resolveDone = r; });
    this.runs.set(runId, { onEvent, resolve: resolveDone, result: null, error: null });
    const full = { ...msg, type: "run", run_id: runId };
    this.pending.set(id, { msg: full, run: runId, resolve: () => {}, reject: () => {} });
    this._sendIfOpen({ ...full, id });
    return { runId, done };
  }

  cancel(runId) {
    if (!this.runs.has(runId)) return Promise.resolve(null);
    return this.request({ type: "cancel", run_id: runId });
  }

  // Drop the connection as a network failure would (for tests of resume).
  drop() {
    this.connected = false;
    if (this.ws) this.ws.close(4000, "dropped by the page");
  }

  close() {
    this.closed = true;
    if (this.ws) this.ws.close(1000, "bye");
  }
}
