// Three.js objects for fabflow's port values. Every builder returns a "drawing":
//   {object: THREE.Object3D, kind, triangles, colorbar: {min, max, label, cmap, diverging?}
//    | null, pickables: [THREE.Mesh], note, robot?: {...}}
// Geometry is built from the decoded typed arrays directly (no per-vertex JS objects), so a
// mesh of a million triangles costs a few copies of its arrays and nothing else.
import * as THREE from "three";
import { arr, f32, f64, i32, isPointList, minMax, rows, typeOf, u32 } from "./arrays.js";
import { cmapTexture, sample, unitColor } from "./colormap.js";

// ------------------------------------------------------------------------------------------
// the surface shader: lit by a head light; colour modes
//   0 solid, 1 colour map of `value` (+ isolines), 2 stripe phase (`value` in turns),
//   3 vertex colours, 4 line families: isolines of value*scale1 and value2*scale2
const VERT = `
#ifdef USE_VALUE
attribute float value;
varying float vValue;
#endif
#ifdef USE_VALUE2
attribute float value2;
varying float vValue2;
#endif
#ifdef USE_VCOLOR
attribute vec3 vcolor;
varying vec3 vColor;
#endif
varying vec3 vNormal;
varying vec3 vView;
void main() {
#ifdef USE_VALUE
  vValue = value;
#endif
#ifdef USE_VALUE2
  vValue2 = value2;
#endif
#ifdef USE_VCOLOR
  vColor = vcolor;
#endif
  vec4 mv = modelViewMatrix * vec4(position, 1.0);
  vView = -mv.xyz;
  vNormal = normalMatrix * normal;
  gl_Position = projectionMatrix * mv;
}`;

const FRAG = `
uniform int mode;
uniform vec3 baseColor;
uniform vec3 color1;
uniform vec3 color2;
uniform sampler2D cmap;
uniform float vmin;
uniform float vmax;
uniform float nIso;
uniform float scale1;
uniform float scale2;
uniform float opacity;
uniform int diverging;
uniform float dlim;
uniform int useVColor;
#ifdef USE_VALUE
varying float vValue;
#else
const float vValue = 0.0;
#endif
#ifdef USE_VALUE2
varying float vValue2;
#else
const float vValue2 = 0.0;
#endif
#ifdef USE_VCOLOR
varying vec3 vColor;
#else
const vec3 vColor = vec3(0.8);
#endif
varying vec3 vNormal;
varying vec3 vView;
float gridLine(float x, float px) {
  float w = fwidth(x);
  float d = abs(fract(x + 0.5) - 0.5);
  return 1.0 - smoothstep(0.5 * px * w, px * w, d);
}
void main() {
  float l = 1.0;
  if (length(vNormal) > 1e-20) l = abs(dot(normalize(vNormal), normalize(vView)));
  float shade = 0.38 + 0.62 * l;
  vec3 c = baseColor;
  if (mode == 1) {
    float span = max(vmax - vmin, 1e-30);
    float t = diverging == 1 ? 0.5 + 0.5 * vValue / dlim : (vValue - vmin) / span;
    c = texture2D(cmap, vec2(clamp(t, 0.0, 1.0), 0.5)).rgb;
    if (nIso > 0.0) c = mix(c, vec3(0.08), 0.75 * gridLine((vValue - vmin) / span * nIso, 1.2));
  } else if (mode == 2) {
    float x = vValue * scale1;
    float t = 0.5 + 0.5 * cos(6.28318530718 * x);
    c = texture2D(cmap, vec2(0.15 + 0.7 * t, 0.5)).rgb;
    c = mix(c, vec3(0.05), gridLine(x, 1.6));
  } else if (mode == 3) {
    c = vColor;
  } else if (mode == 4) {
    c = useVColor == 1 ? vColor : baseColor;
    if (scale1 > 0.0) c = mix(c, color1, gridLine(vValue * scale1, 1.6));
    if (scale2 > 0.0) c = mix(c, color2, gridLine(vValue2 * scale2, 1.4));
  }
  gl_FragColor = vec4(c * shade, opacity);
}`;

export function surfaceMaterial(opts = {}) {
  const m = new THREE.ShaderMaterial({
    vertexShader: VERT,
    fragmentShader: FRAG,
    side: THREE.DoubleSide,
    transparent: (opts.opacity ?? 1) < 1,
    depthWrite: (opts.opacity ?? 1) >= 1,
    polygonOffset: true, // lines drawn on the surface stay in front of it
    polygonOffsetFactor: 1,
    polygonOffsetUnits: 1,
    uniforms: {
      mode: { value: opts.mode ?? 0 },
      baseColor: { value: new THREE.Vector3(...(opts.color || [0.78, 0.78, 0.76])) },
      color1: { value: new THREE.Vector3(...(opts.color1 || [0.1, 0.2, 0.55])) },
      color2: { value: new THREE.Vector3(...(opts.color2 || [0.85, 0.4, 0.05])) },
      cmap: { value: cmapTexture(opts.cmap || "viridis") },
      vmin: { value: opts.vmin ?? 0 },
      vmax: { value: opts.vmax ?? 1 },
      nIso: { value: opts.nIso ?? 0 },
      scale1: { value: opts.scale1 ?? 0 },
      scale2: { value: opts.scale2 ?? 0 },
      opacity: { value: opts.opacity ?? 1 },
      diverging: { value: opts.diverging ? 1 : 0 },
      dlim: { value: opts.dlim ?? 1 },
      useVColor: { value: opts.useVColor ? 1 : 0 },
    },
  });
  return m;
}

// sRGB (0..1) -> linear, for colours of line and Lambert materials (three converts back)
function lin(c) {
  return c <= 0.04045 ? c / 12.92 : Math.pow((c + 0.055) / 1.055, 2.4);
}
function linRGB(rgb) {
  return [lin(rgb[0]), lin(rgb[1]), lin(rgb[2])];
}

// ------------------------------------------------------------------------------------------
// meshes
/** Positions (Float32Array, 3n) and faces (Uint32Array, 3m) of a decoded Mesh. */
export function meshArrays(mesh) {
  return { P: f32(mesh.vertices), F: u32(mesh.faces) };
}

/** Area-weighted vertex normals straight on the typed arrays (three's computeVertexNormals
 *  goes through Vector3 objects per corner: several times slower on big meshes). */
export function vertexNormals(P, F) {
  const N = new Float32Array(P.length);
  for (let f = 0; f < F.length; f += 3) {
    const a = 3 * F[f];
    const b = 3 * F[f + 1];
    const c = 3 * F[f + 2];
    const ux = P[b] - P[a], uy = P[b + 1] - P[a + 1], uz = P[b + 2] - P[a + 2];
    const vx = P[c] - P[a], vy = P[c + 1] - P[a + 1], vz = P[c + 2] - P[a + 2];
    const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    N[a] += nx; N[a + 1] += ny; N[a + 2] += nz;
    N[b] += nx; N[b + 1] += ny; N[b + 2] += nz;
    N[c] += nx; N[c + 1] += ny; N[c + 2] += nz;
  }
  for (let i = 0; i < N.length; i += 3) {
    const l = Math.hypot(N[i], N[i + 1], N[i + 2]) || 1;
    N[i] /= l; N[i + 1] /= l; N[i + 2] /= l;
  }
  return N;
}

function indexedGeometry(P, F) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(P, 3));
  g.setIndex(new THREE.BufferAttribute(F, 1));
  g.setAttribute("normal", new THREE.BufferAttribute(vertexNormals(P, F), 3));
  return g;
}

/** A non-indexed copy (3 vertices per face) of an indexed geometry's position and normal. */
function expanded(g, F) {
  const P = g.getAttribute("position").array;
  const N = g.getAttribute("normal").array;
  const m = F.length / 3;
  const Pe = new Float32Array(9 * m);
  const Ne = new Float32Array(9 * m);
  for (let k = 0; k < 3 * m; k++) {
    const v = 3 * F[k];
    Pe[3 * k] = P[v];
    Pe[3 * k + 1] = P[v + 1];
    Pe[3 * k + 2] = P[v + 2];
    Ne[3 * k] = N[v];
    Ne[3 * k + 1] = N[v + 1];
    Ne[3 * k + 2] = N[v + 2];
  }
  const e = new THREE.BufferGeometry();
  e.setAttribute("position", new THREE.BufferAttribute(Pe, 3));
  e.setAttribute("normal", new THREE.BufferAttribute(Ne, 3));
  return e;
}

/** Per-face values repeated on the three corners. */
function perCorner(faceValues, m) {
  const out = new Float32Array(3 * m);
  for (let f = 0; f < m; f++) out[3 * f] = out[3 * f + 1] = out[3 * f + 2] = faceValues[f];
  return out;
}

/** Face colours (rgb 0..1 per face, Float32Array 3m) as a per-corner colour attribute. */
function faceColorAttr(rgb, m) {
  const out = new Float32Array(9 * m);
  for (let f = 0; f < m; f++) {
    for (let k = 0; k < 3; k++) {
      out[9 * f + 3 * k] = rgb[3 * f];
      out[9 * f + 3 * k + 1] = rgb[3 * f + 1];
      out[9 * f + 3 * k + 2] = rgb[3 * f + 2];
    }
  }
  return out;
}

/** A surface from a Mesh value with a colouring:
 *  {mode, vertexValues | faceValues | cornerValues, value2 (same location), faceRGB, vertexRGB,
 *   ...shader options}. */
export function surface(mesh, opt = {}) {
  const { P, F } = meshArrays(mesh);
  const m = F.length / 3;
  const nv = P.length / 3;
  let g = indexedGeometry(P, F);
  const perFace = opt.faceValues || opt.cornerValues || opt.faceRGB || opt.cornerValues2;
  if (perFace) {
    g = expanded(g, F);
    if (opt.faceValues) g.setAttribute("value", new THREE.BufferAttribute(perCorner(opt.faceValues, m), 1));
    if (opt.cornerValues) g.setAttribute("value", new THREE.BufferAttribute(f32(opt.cornerValues), 1));
    if (opt.cornerValues2) g.setAttribute("value2", new THREE.BufferAttribute(f32(opt.cornerValues2), 1));
    if (opt.faceRGB) g.setAttribute("vcolor", new THREE.BufferAttribute(faceColorAttr(opt.faceRGB, m), 3));
  } else {
    if (opt.vertexValues) g.setAttribute("value", new THREE.BufferAttribute(f32(opt.vertexValues), 1));
    if (opt.vertexValues2) g.setAttribute("value2", new THREE.BufferAttribute(f32(opt.vertexValues2), 1));
    if (opt.vertexRGB) g.setAttribute("vcolor", new THREE.BufferAttribute(opt.vertexRGB, 3));
  }
  g.computeBoundingSphere();
  g.computeBoundingBox();
  const mat = surfaceMaterial(opt);
  // only the varyings the colouring needs (fewer per-triangle set-ups in a software rasterizer)
  if (g.getAttribute("value")) mat.defines.USE_VALUE = "";
  if (g.getAttribute("value2")) mat.defines.USE_VALUE2 = "";
  if (g.getAttribute("vcolor")) mat.defines.USE_VCOLOR = "";
  const obj = new THREE.Mesh(g, mat);
  obj.userData.fabflowSurface = true;
  obj.userData.nVertices = nv;
  return obj;
}

function meanEdge(P, F) {
  const m = F.length / 3;
  const step = Math.max(1, Math.floor(m / 4000));
  let s = 0;
  let n = 0;
  for (let f = 0; f < m; f += step) {
    const a = 3 * F[3 * f];
    const b = 3 * F[3 * f + 1];
    s += Math.hypot(P[a] - P[b], P[a + 1] - P[b + 1], P[a + 2] - P[b + 2]);
    n++;
  }
  return n ? s / n : 0.01;
}

function diag(P) {
  const b = new THREE.Box3();
  b.setFromArray(P);
  return b.min.distanceTo(b.max) || 1;
}

// ------------------------------------------------------------------------------------------
// lines and points
/** LineSegments from a Float32Array of segment end points (6 per segment) and optional
 *  per-vertex colours (sRGB 0..1, 3 per end point) or one colour. */
function segments(pos, colors, color = [0.15, 0.15, 0.15], width = 1) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(pos, 3));
  let mat;
  if (colors) {
    const c = new Float32Array(colors.length);
    for (let i = 0; i < c.length; i++) c[i] = lin(colors[i]);
    g.setAttribute("color", new THREE.BufferAttribute(c, 3));
    mat = new THREE.LineBasicMaterial({ vertexColors: true, linewidth: width });
  } else {
    mat = new THREE.LineBasicMaterial({ color: new THREE.Color().setRGB(...color, THREE.SRGBColorSpace), linewidth: width });
  }
  g.computeBoundingSphere();
  return new THREE.LineSegments(g, mat);
}

/** Segments of a list of polylines (each {data, shape} (k, 3) or nested list); colour per
 *  line (function of the line index) or one colour. */
function polylineSegments(lines, closed, colorOf, color) {
  let n = 0;
  const L = lines.map((l) => f32(l));
  L.forEach((p, i) => {
    const k = p.length / 3;
    n += Math.max(0, k - 1) + (closed && closed[i] && k > 2 ? 1 : 0);
  });
  const pos = new Float32Array(6 * n);
  const col = colorOf ? new Float32Array(6 * n) : null;
  let s = 0;
  L.forEach((p, i) => {
    const k = p.length / 3;
    const c = colorOf ? colorOf(i) : null;
    const push = (a, b) => {
      pos.set(p.subarray(3 * a, 3 * a + 3), 6 * s);
      pos.set(p.subarray(3 * b, 3 * b + 3), 6 * s + 3);
      if (col) {
        col.set(c, 6 * s);
        col.set(c, 6 * s + 3);
      }
      s++;
    };
    for (let j = 0; j + 1 < k; j++) push(j, j + 1);
    if (closed && closed[i] && k > 2) push(k - 1, 0);
  });
  return segments(pos, col, color);
}

/** Small spheres at points (Float32Array 3n), instanced. */
function spheres(P, radius, color = [0.85, 0.1, 0.1]) {
  const n = P.length / 3;
  const geo = new THREE.SphereGeometry(1, 12, 8);
  const mat = new THREE.MeshLambertMaterial({ color: new THREE.Color().setRGB(...color, THREE.SRGBColorSpace) });
  const im = new THREE.InstancedMesh(geo, mat, Math.max(n, 1));
  im.count = n;
  const M = new THREE.Matrix4();
  for (let i = 0; i < n; i++) {
    M.makeScale(radius, radius, radius);
    M.setPosition(P[3 * i], P[3 * i + 1], P[3 * i + 2]);
    im.setMatrixAt(i, M);
  }
  im.computeBoundingSphere();
  return im;
}

// ------------------------------------------------------------------------------------------
// builders per port type
function draw(object, kind, extra = {}) {
  return { object, kind, triangles: 0, colorbar: null, pickables: [], note: "", ...extra };
}

function meshDrawing(mesh, opt = {}, kind = "mesh") {
  const s = surface(mesh, opt);
  const nf = u32(mesh.faces).length / 3;
  return draw(s, kind, { triangles: nf, pickables: [s] });
}

function buildMesh(v) {
  // vertex colours when the value carries them (e.g. a coloured mesh from a codec)
  const vc = v.vertex_colors || v.colors;
  if (vc) {
    const c = f32(vc);
    const nv = f32(v.vertices).length / 3;
    const width = c.length / nv;
    const rgb = new Float32Array(3 * nv);
    const scale = minMax(c)[1] > 1.001 ? 1 / 255 : 1;
    for (let i = 0; i < nv; i++) {
      for (let k = 0; k < 3; k++) rgb[3 * i + k] = c[width * i + k] * scale;
    }
    return meshDrawing(v, { mode: 3, vertexRGB: rgb });
  }
  return meshDrawing(v, { mode: 0 });
}

/** Colour bar entry of values d (exact min/max of the finite values). */
function bar(d, label, cmap = "viridis", extra = {}) {
  const [lo, hi] = minMax(d);
  return { min: lo, max: hi, label, cmap, ...extra };
}

function buildScalar(v, type) {
  const mesh = v.mesh;
  if (!mesh) return draw(null, "scalar", { note: "a ScalarField without its mesh" });
  const dev = type === "DeviationField";
  let d = f64(v.values);
  if (dev) d = d.map((x) => 1000 * x); // millimetres, as its PNG
  const nf = u32(mesh.faces).length / 3;
  const nv = f32(mesh.vertices).length / 3;
  const loc = v.location || "vertex";
  const cb = bar(d, dev ? "signed deviation (mm): + clay left, − over-cut" : (v.name || "value"),
    dev ? "RdBu_r" : "viridis");
  if (dev) cb.scale = 1000;
  const opt = { mode: 1, vmin: cb.min, vmax: cb.max, nIso: dev ? 0 : 10, cmap: cb.cmap };
  if (dev) {
    // symmetric scale (as the PNG): the carved clay in a diverging map around zero
    const L = Math.max(Math.abs(cb.min), Math.abs(cb.max), 2000 * (v.tolerance || 0), 1e-9);
    Object.assign(opt, { diverging: true, dlim: L });
    Object.assign(cb, { diverging: true, limit: L, tolerance: 1000 * (v.tolerance || 0) });
  }
  if (loc === "face" && d.length === nf) opt.faceValues = d;
  else if (loc === "corner" && d.length === 3 * nf) opt.cornerValues = d;
  else if (d.length === nv) opt.vertexValues = d;
  else return draw(null, "scalar", { note: `${d.length} values for ${nv} vertices / ${nf} faces` });
  const res = meshDrawing(mesh, opt, dev ? "deviation" : "scalar");
  res.colorbar = cb;
  return res;
}

function buildVector(v) {
  const mesh = v.mesh;
  if (!mesh) return draw(null, "vectors", { note: "a VectorField without its mesh" });
  const { P, F } = meshArrays(mesh);
  const V = f32(v.values);
  const face = (v.location || "vertex") === "face";
  const n = V.length / 3;
  const base = new Float32Array(3 * n);
  if (face) {
    for (let f = 0; f < n; f++) {
      for (let k = 0; k < 3; k++) {
        base[3 * f + k] = (P[3 * F[3 * f] + k] + P[3 * F[3 * f + 1] + k] + P[3 * F[3 * f + 2] + k]) / 3;
      }
    }
  } else base.set(P.subarray(0, 3 * n));
  const stride = Math.max(1, Math.ceil(n / 20000));
  const h = meanEdge(P, F) * Math.sqrt(stride);
  const mag = new Float64Array(n);
  for (let i = 0; i < n; i++) mag[i] = Math.hypot(V[3 * i], V[3 * i + 1], V[3 * i + 2]);
  const [, mx] = minMax(mag);
  const cnt = Math.ceil(n / stride);
  const pos = new Float32Array(6 * cnt);
  const col = new Float32Array(6 * cnt);
  const cb = bar(mag, `|${v.name || "vector"}|`);
  let s = 0;
  for (let i = 0; i < n; i += stride, s++) {
    const sc = (0.9 * h) / (mx || 1);
    for (let k = 0; k < 3; k++) {
      pos[6 * s + k] = base[3 * i + k];
      pos[6 * s + 3 + k] = base[3 * i + k] + sc * V[3 * i + k];
    }
    const c = sample("viridis", (mag[i] - cb.min) / ((cb.max - cb.min) || 1));
    col.set(c, 6 * s);
    col.set(c, 6 * s + 3);
  }
  const g = new THREE.Group();
  const srf = surface(mesh, { mode: 0, color: [0.88, 0.88, 0.86] });
  g.add(srf, segments(pos, col));
  return draw(g, "vectors", { triangles: F.length / 3, pickables: [srf], colorbar: cb });
}

/** (nv, n, 3) glyph segments of an n-direction field, centred on the vertices. */
function directionGlyphs(df, P, F) {
  const z = f64(df.z);
  const n = Number(df.n) || 1;
  const e1 = f32(df.e1);
  const nr = f32(df.normal);
  const nv = e1.length / 3;
  const complexInterleaved = z.length === 2 * nv;
  const mag = df.magnitude ? f64(df.magnitude) : null;
  const stride = Math.max(1, Math.ceil(nv / 12000));
  const h = meanEdge(P, F) * Math.sqrt(stride);
  const L = 0.8 * h;
  const dirs = n === 4 ? 2 : 1; // a cross is two lines through the vertex
  const cnt = Math.ceil(nv / stride) * dirs;
  const pos = new Float32Array(6 * cnt);
  const col = new Float32Array(6 * cnt);
  let s = 0;
  for (let i = 0; i < nv; i += stride) {
    const re = complexInterleaved ? z[2 * i] : z[i];
    const im = complexInterleaved ? z[2 * i + 1] : 0;
    if (re === 0 && im === 0) continue;
    const phi0 = Math.atan2(im, re) / n;
    const ex = e1[3 * i], ey = e1[3 * i + 1], ez = e1[3 * i + 2];
    const nx = nr[3 * i], ny = nr[3 * i + 1], nz = nr[3 * i + 2];
    // e2 = normal x e1
    const fx = ny * ez - nz * ey, fy = nz * ex - nx * ez, fz = nx * ey - ny * ex;
    // dark glyphs (readable on the light surface); faint where the solved field is weak
    const w = mag ? 0.15 + 0.55 * (1 - Math.min(Math.max(mag[i], 0), 1)) : 0.15;
    const c = [0.08 + 0.8 * w * 0.9, 0.1 + 0.8 * w * 0.9, 0.25 + 0.6 * w];
    for (let k = 0; k < dirs; k++) {
      const phi = phi0 + (k * Math.PI) / 2;
      const dx = Math.cos(phi) * ex + Math.sin(phi) * fx;
      const dy = Math.cos(phi) * ey + Math.sin(phi) * fy;
      const dz = Math.cos(phi) * ez + Math.sin(phi) * fz;
      const a0 = n === 1 ? 0 : -0.5 * L;
      const a1 = n === 1 ? L : 0.5 * L;
      const off = 0.05 * L;
      const px = P[3 * i] + off * nx, py = P[3 * i + 1] + off * ny, pz = P[3 * i + 2] + off * nz;
      pos[6 * s] = px + a0 * dx;
      pos[6 * s + 1] = py + a0 * dy;
      pos[6 * s + 2] = pz + a0 * dz;
      pos[6 * s + 3] = px + a1 * dx;
      pos[6 * s + 4] = py + a1 * dy;
      pos[6 * s + 5] = pz + a1 * dz;
      col.set(c, 6 * s);
      col.set(c, 6 * s + 3);
      s++;
    }
  }
  return segments(pos.subarray(0, 6 * s), col.subarray(0, 6 * s));
}

function buildDirection(v) {
  const mesh = v.mesh;
  if (!mesh) return draw(null, "directions", { note: "a DirectionField without its mesh" });
  const { P, F } = meshArrays(mesh);
  const g = new THREE.Group();
  const srf = surface(mesh, { mode: 0, color: [0.9, 0.9, 0.88] });
  g.add(srf, directionGlyphs(v, P, F));
  const res = draw(g, "directions", { triangles: F.length / 3, pickables: [srf],
    note: `${Number(v.n) || 1}-direction field${v.magnitude ? " (faint where weak)" : ""}` });
  return res;
}

function buildStripes(v) {
  const mesh = v.mesh || (v.field && v.field.mesh);
  if (!mesh) return draw(null, "stripes", { note: "a StripePattern without its mesh" });
  // the phase in turns; stripes are alpha = 0 mod 2 pi
  const a = f64(v.alpha);
  const t = new Float32Array(a.length);
  for (let i = 0; i < a.length; i++) t[i] = a[i] / (2 * Math.PI);
  return meshDrawing(mesh, { mode: 2, cornerValues: t, scale1: 1, cmap: "coolwarm" }, "stripes");
}

function buildFrameStripes(v) {
  const mesh = v.mesh;
  const c = f64(v.continuous.alpha);
  const s = f64(v.straight.alpha);
  const t1 = new Float32Array(c.length);
  const t2 = new Float32Array(s.length);
  for (let i = 0; i < c.length; i++) t1[i] = c[i] / (2 * Math.PI);
  for (let i = 0; i < s.length; i++) t2[i] = s[i] / (2 * Math.PI);
  const res = meshDrawing(mesh, { mode: 4, cornerValues: t1, cornerValues2: t2, scale1: 1, scale2: 1,
    color: [0.92, 0.92, 0.9] }, "stripes");
  res.legend = [["continuous bars", [0.1, 0.2, 0.55]], ["straight bars", [0.85, 0.4, 0.05]]];
  return res;
}

function buildPolylines(v) {
  const lines = v.lines || [];
  const vals = v.values ? v.values.map(Number) : null;
  let colorOf = null;
  let cb = null;
  if (vals && vals.length === lines.length && lines.length > 1) {
    const [lo, hi] = minMax(vals);
    if (hi > lo) {
      cb = { min: lo, max: hi, label: `${v.name || "polylines"} value`, cmap: "viridis" };
      // viridis without its palest end: lines stay visible on a light surface
      colorOf = (i) => sample("viridis", 0.85 * (vals[i] - lo) / (hi - lo));
      cb.t1 = 0.85;
    }
  }
  const g = new THREE.Group();
  g.add(polylineSegments(lines, v.closed, colorOf, [0.75, 0.1, 0.1]));
  const res = draw(g, "polylines", { colorbar: cb, note: `${lines.length} polylines` });
  if (v.mesh) {
    const srf = surface(v.mesh, { mode: 0, color: [0.9, 0.9, 0.88] });
    g.add(srf);
    res.pickables = [srf];
    res.triangles = u32(v.mesh.faces).length / 3;
  }
  return res;
}

function unitRGB(labels, grey = [0.82, 0.82, 0.82]) {
  const out = new Float32Array(3 * labels.length);
  for (let f = 0; f < labels.length; f++) out.set(labels[f] < 0 ? grey : unitColor(labels[f]), 3 * f);
  return out;
}

function buildDecomposition(v) {
  const mesh = v.mesh;
  const lab = i32(v.face_unit);
  const res = meshDrawing(mesh, { mode: 3, faceRGB: unitRGB(lab) }, "units");
  const g = new THREE.Group();
  g.add(res.object);
  const P = f32(mesh.vertices);
  if (v.cuts && v.cuts.length) g.add(polylineSegments(v.cuts, null, null, [0.05, 0.05, 0.05]));
  if (v.seeds && rows(v.seeds)) {
    const S = f64(v.seeds);
    g.add(spheres(new Float32Array(S), diag(P) / 90));
    res.seeds = [];
    for (let i = 0; i + 2 < S.length; i += 3) res.seeds.push([S[i], S[i + 1], S[i + 2]]);
  }
  res.object = g;
  const units = new Set(lab);
  units.delete(-1);
  res.note = `${units.size} units`;
  res.legend = [...units].sort((a, b) => a - b).slice(0, 12).map((u) => [`unit ${u}`, unitColor(u)]);
  return res;
}

function buildLayout(v) {
  const lab = i32(v.labels);
  const res = meshDrawing(v.mesh, { mode: 3, faceRGB: unitRGB(lab) }, "units");
  const g = new THREE.Group();
  g.add(res.object);
  if (v.strokes && v.strokes.length) g.add(polylineSegments(v.strokes, null, null, [0, 0, 0]));
  res.object = g;
  const units = new Set(lab);
  units.delete(-1);
  res.note = `${units.size} patches`;
  res.legend = [...units].sort((a, b) => a - b).slice(0, 12).map((u) => [`patch ${u}`, unitColor(u)]);
  return res;
}

function buildPatch(v, k) {
  const idx = Number.isFinite(Number(v.index)) ? Number(v.index) : k;
  const res = meshDrawing(v.mesh, { mode: 0, color: unitColor(idx) }, "units");
  res.legend = [[`unit ${idx}`, unitColor(idx)]];
  return res;
}

function buildParam(v, k) {
  const mesh = v.unit.mesh;
  const idx = Number.isFinite(Number(v.unit.index)) ? Number(v.unit.index) : k;
  const nu = Number(v.n_u) || 10;
  const nvv = Number(v.n_v) || 10;
  const c = unitColor(idx).map((x) => 0.55 + 0.45 * x);
  const res = meshDrawing(mesh, { mode: 4, vertexValues: v.u, vertexValues2: v.v, scale1: nu,
    scale2: nvv, color: c }, "parameterization");
  res.legend = [["u isolines (continuous bars)", [0.1, 0.2, 0.55]], ["v isolines (straight bars)", [0.85, 0.4, 0.05]]];
  return res;
}

function buildShell(v) {
  const d = f64(v.envelope_vertex);
  for (let i = 0; i < d.length; i++) d[i] /= 1e6;
  const res = meshDrawing(v.mesh, { mode: 1, vertexValues: d, nIso: 10 }, "scalar");
  const cb = bar(d, "von Mises envelope (MPa)");
  res.object.material.uniforms.vmin.value = cb.min;
  res.object.material.uniforms.vmax.value = cb.max;
  res.colorbar = cb;
  return res;
}

// ------------------------------------------------------------------------------------------
// frames: bars as instanced cylinders (tubes), coloured by attrs.bar_values
const Y = new THREE.Vector3(0, 1, 0);

function tubes(P, bars, radius, colorOf, sides) {
  const b = bars.length / 2;
  const geo = new THREE.CylinderGeometry(1, 1, 1, sides, 1, true);
  const mat = new THREE.MeshLambertMaterial({ color: 0xffffff });
  const im = new THREE.InstancedMesh(geo, mat, Math.max(b, 1));
  im.count = b;
  const M = new THREE.Matrix4();
  const q = new THREE.Quaternion();
  const a = new THREE.Vector3();
  const c = new THREE.Vector3();
  const d = new THREE.Vector3();
  const s = new THREE.Vector3();
  const col = new THREE.Color();
  for (let i = 0; i < b; i++) {
    const i0 = 3 * bars[2 * i];
    const i1 = 3 * bars[2 * i + 1];
    a.set(P[i0], P[i0 + 1], P[i0 + 2]);
    c.set(P[i1], P[i1 + 1], P[i1 + 2]);
    d.subVectors(c, a);
    const len = d.length();
    q.setFromUnitVectors(Y, len > 0 ? d.divideScalar(len) : Y);
    const r = typeof radius === "function" ? radius(i) : radius;
    s.set(r, len, r);
    M.compose(a.add(c).multiplyScalar(0.5), q, s);
    im.setMatrixAt(i, M);
    col.setRGB(...colorOf(i), THREE.SRGBColorSpace);
    im.setColorAt(i, col);
  }
  im.computeBoundingSphere();
  return im;
}


// Node pairs of every removed bar, each once: the optimizer's (removed_bars), frame.topology's
// (topology_removed_bars), frame.prune's (pruned_bars) and the letter step's; drawn grey.
const REMOVED_BAR_KEYS = ["removed_bars", "topology_removed_bars", "pruned_bars", "letter_removed_bars"];
function removedBars(attrs, nNodes) {
  const seen = new Set();
  const out = [];
  for (const key of REMOVED_BAR_KEYS) {
    const v = attrs[key];
    if (!v) continue;
    const a = Array.isArray(v) ? v.flat() : Array.from(u32(v));
    for (let i = 0; i + 1 < a.length; i += 2) {
      const p = Math.min(a[i], a[i + 1]), q = Math.max(a[i], a[i + 1]);
      if (!(p >= 0 && q < nNodes)) continue;
      const id = `${p},${q}`;
      if (seen.has(id)) continue;
      seen.add(id);
      out.push(p, q);
    }
  }
  return new Uint32Array(out);
}

function frameParts(v, range) {
  const P = f32(v.nodes);
  const bars = u32(v.bars);
  const nb = bars.length / 2;
  const attrs = v.attrs || {};
  const kind = i32(v.bar_kind);
  const dia = f64(v.diameter);
  const D = diag(P);
  const rmin = D / 700; // a bar stays visible in a whole-structure view
  const bv = attrs.bar_values ? f64(attrs.bar_values) : null;
  const viol = new Set(attrs.violations ? Array.from(i32(attrs.violations)) : []);
  const lo = range ? range.min : 0;
  const hi = range ? range.max : 1;
  const colorOf = (i) => {
    if (viol.has(i)) return [1, 0, 0];
    if (bv && bv.length === nb) return sample("viridis", (bv[i] - lo) / ((hi - lo) || 1));
    return kind[i] === 0 ? [0.12, 0.25, 0.6] : [0.85, 0.45, 0.1];
  };
  const sides = nb > 5000 ? 4 : 10;
  const g = new THREE.Group();
  g.add(tubes(P, bars, (i) => Math.max(0.5 * (dia[i] || 0), rmin), colorOf, sides));
  const removed = removedBars(attrs, P.length / 3);
  if (removed.length) {
    const t = tubes(P, removed, rmin * 0.8, () => [0.65, 0.65, 0.65], 4);
    t.material.transparent = true;
    t.material.opacity = 0.45;
    g.add(t);
  }
  const sup = v.supports ? arr(v.supports) : null;
  if (sup) {
    const k = P.length / 3;
    const w = sup.data.length / k;
    const pts = [];
    for (let i = 0; i < k; i++) {
      let fixed = false;
      for (let j = 0; j < w; j++) fixed = fixed || Boolean(sup.data[w * i + j]);
      if (fixed) pts.push(P[3 * i], P[3 * i + 1], P[3 * i + 2]);
    }
    if (pts.length) g.add(spheres(new Float32Array(pts), rmin * 2.2, [0.1, 0.1, 0.1]));
  }
  return { group: g, bars: nb, removed: removed ? removed.length / 2 : 0, triangles: nb * 2 * sides };
}

function frameRange(frames) {
  let lo = Infinity;
  let hi = -Infinity;
  let label = null;
  for (const f of frames) {
    const a = f.attrs || {};
    if (!a.bar_values) continue;
    const [l, h] = minMax(f64(a.bar_values));
    lo = Math.min(lo, l);
    hi = Math.max(hi, h);
    label = label || a.bar_values_name || "bar value";
  }
  return label ? { min: lo, max: hi, label, cmap: "viridis" } : null;
}

function buildFrames(frames) {
  const range = frameRange(frames);
  const g = new THREE.Group();
  let nb = 0;
  let nr = 0;
  let tri = 0;
  for (const f of frames) {
    const p = frameParts(f, range);
    g.add(p.group);
    nb += p.bars;
    nr += p.removed;
    tri += p.triangles;
  }
  const res = draw(g, "frame", { colorbar: range, triangles: tri,
    note: `${frames.length > 1 ? frames.length + " frames, " : ""}${nb} bars${nr ? `, ${nr} removed (grey)` : ""}` });
  res.legend = range ? [] : [["continuous bars", [0.12, 0.25, 0.6]], ["straight bars", [0.85, 0.45, 0.1]]];
  if (nr) res.legend.push(["removed bars", [0.65, 0.65, 0.65]]);
  return res;
}

// ------------------------------------------------------------------------------------------
// sculpting: tool frames, tool, trajectories, previews
function axesSegments(O, Fr, L, stride = 1) {
  const n = O.length / 3;
  const cnt = Math.ceil(n / stride);
  const pos = new Float32Array(18 * cnt);
  const col = new Float32Array(18 * cnt);
  const C = [[0.85, 0.1, 0.1], [0.1, 0.65, 0.1], [0.1, 0.25, 0.9]]; // n, f, a
  let s = 0;
  for (let i = 0; i < n; i += stride) {
    for (let c = 0; c < 3; c++) {
      const o = 18 * s + 6 * c;
      for (let k = 0; k < 3; k++) {
        pos[o + k] = O[3 * i + k];
        pos[o + 3 + k] = O[3 * i + k] + L * Fr[9 * i + 3 * k + c]; // column c of F
      }
      col.set(C[c], o);
      col.set(C[c], o + 3);
    }
    s++;
  }
  return segments(pos.subarray(0, 18 * s), col.subarray(0, 18 * s));
}

function pathSegments(P, ids, colorOfId) {
  const n = P.length / 3;
  let cnt = 0;
  for (let i = 0; i + 1 < n; i++) if (ids[i] === ids[i + 1]) cnt++;
  const pos = new Float32Array(6 * cnt);
  const col = new Float32Array(6 * cnt);
  let s = 0;
  for (let i = 0; i + 1 < n; i++) {
    if (ids[i] !== ids[i + 1]) continue;
    pos.set(P.subarray(3 * i, 3 * i + 6), 6 * s);
    const c = colorOfId(ids[i], i);
    col.set(c, 6 * s);
    col.set(c, 6 * s + 3);
    s++;
  }
  return segments(pos, col);
}

function buildToolPoses(v) {
  const O = f32(v.positions);
  const Fr = f32(v.frames);
  const n = O.length / 3;
  const pid = i32(v.path_id);
  const patch = i32(v.patch_id);
  const D = diag(O);
  const L = Math.min(0.006, D / 25) || 0.006;
  const g = new THREE.Group();
  g.add(axesSegments(O, Fr, L, Math.max(1, Math.ceil(n / 4000))));
  g.add(pathSegments(O, pid, (_, i) => unitColor(patch[i]).map((x) => 0.6 * x)));
  const res = draw(g, "tool frames", { note: `${n} tool frames` });
  if (v.target) {
    const srf = surface(v.target, { mode: 0, color: [0.9, 0.9, 0.88] });
    g.add(srf);
    res.pickables = [srf];
    res.triangles = u32(v.target.faces).length / 3;
  }
  res.legend = [["inclining n", [0.85, 0.1, 0.1]], ["facing f", [0.1, 0.65, 0.1]], ["aligning a", [0.1, 0.25, 0.9]]];
  return res;
}

function buildTool(v) {
  const g = new THREE.Group();
  const res = draw(g, "tool");
  if (v.mesh) {
    const s = surface(v.mesh, { mode: 0, color: [0.6, 0.62, 0.66] });
    g.add(s);
    res.triangles = u32(v.mesh.faces).length / 3;
  }
  g.add(polylineSegments([v.loop], [true], null, [0.8, 0.2, 0.1]));
  return res;
}

export const SEGMENT_COLORS = { 0: [0.6, 0.6, 0.6], 1: [0.95, 0.55, 0.1], 2: [0.12, 0.35, 0.85] };

function buildTrajectory(v) {
  const attrs = v.attrs || {};
  const g = new THREE.Group();
  const lab = i32(v.labels);
  const n = lab.length;
  const res = draw(g, "trajectory", { note: `${n} samples, ${(f64(v.times)[n - 1] || 0).toFixed(1)} s` });
  if (attrs.tool_xyz) {
    const P = f32(attrs.tool_xyz);
    const ids = new Int32Array(n); // one polyline, coloured by the segment kind of its start
    g.add(pathSegments(P, ids, (_, i) => SEGMENT_COLORS[lab[i]] || [0, 0, 0]));
  }
  res.legend = [["free", SEGMENT_COLORS[0]], ["inter", SEGMENT_COLORS[1]], ["cut", SEGMENT_COLORS[2]]];
  res.robot = { q: f64(v.q), times: f64(v.times), labels: lab, safe: v.safe ? arr(v.safe).data : null };
  return res;
}

function buildCell(v) {
  const res = draw(new THREE.Group(), "robot cell");
  res.robot = { cell: v, q: f64(v.q_rest), times: new Float64Array([0]) };
  return res;
}

function buildPreview(v) {
  const lab = i32(v.labels);
  const m = u32(v.mesh.faces).length / 3;
  const res = meshDrawing(v.mesh, lab.length === m ? { mode: 3, faceRGB: unitRGB(lab) } : { mode: 0 }, "preview");
  const g = new THREE.Group();
  g.add(res.object);
  const pp = v.path_patch || [];
  g.add(polylineSegments(v.paths || [], null, (i) => unitColor(Number(pp[i]) || 0).map((x) => 0.5 * x)));
  if (v.origins && rows(v.origins)) g.add(axesSegments(f32(v.origins), f32(v.frames), Number(v.axis_length) || 0.006));
  res.object = g;
  return res;
}

function buildPoints(v) {
  const P = new Float32Array(v.flat());
  return draw(spheres(P, diag(P.length > 3 ? P : new Float32Array([0, 0, 0, 1, 1, 1])) / 60), "points",
    { note: `${v.length} points` });
}

// ------------------------------------------------------------------------------------------
const NO_PICTURE = new Set(["Report", "OptHistory", "FabSequence", "URScriptPrograms",
  "ShellSupports", "ShellLoads"]);

/** A drawing of one decoded value (or a list of values of one type). */
export function build(value, type = "") {
  if (Array.isArray(value) && !isPointList(value)) {
    if (!value.length) return draw(null, "list", { note: "an empty list" });
    const t0 = typeOf(value[0], "");
    if (t0 === "Frame") return buildFrames(value);
    const parts = value.map((x, k) => build1(x, typeOf(x, ""), k));
    const g = new THREE.Group();
    const res = draw(g, parts[0].kind, { note: `${value.length} × ${t0 || "value"}` });
    const legend = [];
    for (const p of parts) {
      if (p.object) g.add(p.object);
      res.triangles += p.triangles;
      res.pickables.push(...p.pickables);
      if (p.colorbar) {
        const cb = res.colorbar;
        res.colorbar = cb ? { ...cb, min: Math.min(cb.min, p.colorbar.min), max: Math.max(cb.max, p.colorbar.max) } : { ...p.colorbar };
      }
      if (p.legend) legend.push(...p.legend);
      if (p.robot && !res.robot) res.robot = p.robot;
    }
    if (res.colorbar) {
      // one colour scale over all items
      for (const p of parts) {
        p.object && p.object.traverse((o) => {
          const u = o.material && o.material.uniforms;
          if (u && u.mode.value === 1 && !u.diverging.value) {
            u.vmin.value = res.colorbar.min;
            u.vmax.value = res.colorbar.max;
          }
        });
      }
    }
    const seen = new Set();
    res.legend = legend.filter(([l]) => !seen.has(l) && seen.add(l)).slice(0, 14);
    res.ok = parts.some((p) => p.object);
    return res;
  }
  return build1(value, typeOf(value, type));
}

function build1(v, type, k = 0) {
  if (isPointList(v)) return buildPoints(v);
  if (v == null || typeof v !== "object") return draw(null, "none", { note: `${type || typeof v} has no 3D picture` });
  switch (type) {
    case "Mesh": return buildMesh(v);
    case "ScalarField": case "DeviationField": return buildScalar(v, type);
    case "VectorField": return buildVector(v);
    case "DirectionField": return buildDirection(v);
    case "StripePattern": return buildStripes(v);
    case "FrameStripes": return buildFrameStripes(v);
    case "Polylines": return buildPolylines(v);
    case "Decomposition": return buildDecomposition(v);
    case "PatchLayout": return buildLayout(v);
    case "Patch": return buildPatch(v, k);
    case "UnitParameterization": return buildParam(v, k);
    case "ShellResult": return buildShell(v);
    case "Frame": return buildFrames([v]);
    case "ToolPoses": return buildToolPoses(v);
    case "LoopTool": return buildTool(v);
    case "Trajectory": return buildTrajectory(v);
    case "RobotCell": return buildCell(v);
    case "StylePreview": return buildPreview(v);
    default:
      if (v.vertices && v.faces) return buildMesh(v);
      if (v.mesh && v.mesh.vertices) return meshDrawing(v.mesh, { mode: 0 });
      return draw(null, "none", { note: `${type || "this value"} has no 3D picture${NO_PICTURE.has(type) ? " (see its report / PNG)" : ""}` });
  }
}
