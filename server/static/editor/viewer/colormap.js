// Colour maps of the viewer: the ones the PNG pictures use (matplotlib's viridis, coolwarm,
// RdBu_r, tab10), sampled at 33 stops (sRGB 0..255) and interpolated linearly.
import * as THREE from "three";

const STOPS = {
  viridis: [68,1,84,71,13,96,72,24,106,72,35,116,71,45,123,69,55,129,66,64,134,62,73,137,59,82,139,55,91,141,51,99,141,47,107,142,44,114,142,41,122,142,38,130,142,35,137,142,33,145,140,31,152,139,31,160,136,34,167,133,40,174,128,50,182,122,63,188,115,78,195,107,94,201,98,112,207,87,132,212,75,152,216,62,173,220,48,194,223,35,216,226,25,236,229,27,253,231,37],
  coolwarm: [59,76,192,68,90,204,78,104,216,88,117,225,98,130,234,108,143,241,119,154,247,130,166,251,141,176,254,152,185,255,163,194,254,174,201,252,185,208,249,195,213,244,204,217,237,213,219,229,221,220,220,229,216,209,236,211,197,241,204,184,245,196,172,247,186,159,247,176,147,246,165,134,244,152,122,240,139,110,235,125,98,228,110,86,221,95,75,212,78,65,202,59,55,190,36,46,180,4,38],
  // the carved stock's signed deviation: blue = over-cut (negative), red = clay left
  RdBu_r: [5,48,97,14,65,121,23,82,144,31,99,168,42,113,178,52,128,185,63,142,192,82,157,200,107,172,209,132,188,217,155,201,224,174,211,230,194,221,236,212,230,241,224,236,243,236,242,245,247,246,246,249,238,231,251,229,216,253,220,201,251,204,180,248,187,158,245,170,137,238,150,119,228,128,102,219,107,85,208,85,72,197,62,61,186,40,50,171,22,42,147,14,38,124,7,34,103,0,31],
};

export const TAB10 = [[31,119,180],[255,127,14],[44,160,44],[214,39,40],[148,103,189],
  [140,86,75],[227,119,194],[127,127,127],[188,189,34],[23,190,207]];

/** [r, g, b] in 0..1 of colour map `name` at t in [0, 1]. */
export function sample(name, t) {
  const s = STOPS[name] || STOPS.viridis;
  const n = s.length / 3 - 1;
  const x = Math.min(Math.max(Number.isFinite(t) ? t : 0, 0), 1) * n;
  const i = Math.min(Math.floor(x), n - 1);
  const f = x - i;
  return [0, 1, 2].map((c) => ((1 - f) * s[3 * i + c] + f * s[3 * (i + 1) + c]) / 255);
}

/** Unit colour k (matplotlib's tab10, cycling), [r, g, b] in 0..1. */
export function unitColor(k) {
  const c = TAB10[((k % 10) + 10) % 10];
  return [c[0] / 255, c[1] / 255, c[2] / 255];
}

const textures = {};
/** A 256 x 1 texture of the colour map (for the field shader), cached. */
export function cmapTexture(name) {
  if (textures[name]) return textures[name];
  const data = new Uint8Array(256 * 4);
  for (let i = 0; i < 256; i++) {
    const c = sample(name, i / 255);
    data[4 * i] = Math.round(c[0] * 255);
    data[4 * i + 1] = Math.round(c[1] * 255);
    data[4 * i + 2] = Math.round(c[2] * 255);
    data[4 * i + 3] = 255;
  }
  const tex = new THREE.DataTexture(data, 256, 1, THREE.RGBAFormat);
  tex.magFilter = THREE.LinearFilter;
  tex.minFilter = THREE.LinearFilter;
  tex.colorSpace = THREE.SRGBColorSpace;
  tex.needsUpdate = true;
  textures[name] = tex;
  return tex;
}

/** CSS linear-gradient of the colour map between t0 and t1 (bottom to top). */
export function cssGradient(name, t0 = 0, t1 = 1) {
  const parts = [];
  for (let i = 0; i <= 16; i++) {
    const c = sample(name, t0 + (t1 - t0) * (i / 16)).map((x) => Math.round(x * 255));
    parts.push(`rgb(${c[0]},${c[1]},${c[2]}) ${(100 * i / 16).toFixed(1)}%`);
  }
  return `linear-gradient(to top, ${parts.join(", ")})`;
}
