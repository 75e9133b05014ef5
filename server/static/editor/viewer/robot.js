// The UR5 of the sculpting cell: its link meshes and kinematic chain come from the server's
// asset robot/ur5.json (made from example-robot-data's URDF by fabflow.nodes.sculpt.codecs),
// forward kinematics here in JS (float64), a turntable as the 7th joint, and a player that
// moves the robot along a Trajectory with a time slider.
import * as THREE from "three";

/** Decode a base64 string into a typed array of the given constructor. */
function b64(s, T) {
  const bin = atob(s);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new T(bytes.buffer);
}

let assetPromise = null;

/** The robot asset (cached per page): {joints, base, links: [{joint, placement, P, F}], tool0,
 *  tool: {offset, P, F}, cell}. Rejects when the server has no such asset. */
export function loadUR5(url = "/assets/robot/ur5.json") {
  if (!assetPromise) {
    const q = new URLSearchParams(window.location.search).get("token");
    const full = q ? `${url}?token=${encodeURIComponent(q)}` : url;
    assetPromise = fetch(full, { credentials: "same-origin" }).then((r) => {
      if (!r.ok) throw new Error(`robot asset: HTTP ${r.status}`);
      return r.json();
    }).then((a) => {
      for (const l of a.links) {
        l.P = b64(l.mesh.vertices, Float32Array);
        l.F = b64(l.mesh.faces, Uint32Array);
      }
      if (a.tool && a.tool.mesh) {
        a.tool.P = b64(a.tool.mesh.vertices, Float32Array);
        a.tool.F = b64(a.tool.mesh.faces, Uint32Array);
      }
      return a;
    });
    assetPromise.catch(() => { assetPromise = null; });
  }
  return assetPromise;
}

// 4x4 matrices as row-major arrays of 16 float64 numbers
function mul(A, B) {
  const C = new Array(16).fill(0);
  for (let r = 0; r < 4; r++) {
    for (let c = 0; c < 4; c++) {
      let s = 0;
      for (let k = 0; k < 4; k++) s += A[4 * r + k] * B[4 * k + c];
      C[4 * r + c] = s;
    }
  }
  return C;
}

/** Rotation by angle t about the unit axis a (Rodrigues), as a 4x4 row-major matrix. */
export function rotAxis(a, t) {
  const [x, y, z] = a;
  const c = Math.cos(t);
  const s = Math.sin(t);
  const C = 1 - c;
  return [
    c + x * x * C, x * y * C - z * s, x * z * C + y * s, 0,
    y * x * C + z * s, c + y * y * C, y * z * C - x * s, 0,
    z * x * C - y * s, z * y * C + x * s, c + z * z * C, 0,
    0, 0, 0, 1,
  ];
}

/** Joint frames of the arm in the controller's base frame (the planner's world) for the six
 *  joint angles q: [W_0 (the base), W_1, ..., W_6] row-major 4x4, as pinocchio's oMi mapped
 *  by base_T_universe. */
export function fk(asset, q) {
  const out = [asset.base.slice()];
  const M = [Array.from({ length: 16 }, (_, i) => (i % 5 === 0 ? 1 : 0))];
  asset.joints.forEach((j, k) => {
    const parent = M[j.parent];
    M.push(mul(mul(parent, j.placement), rotAxis(j.axis, q[k] || 0)));
    out.push(mul(asset.base, M[k + 1]));
  });
  return out;
}

function toMatrix4(R) {
  const m = new THREE.Matrix4();
  m.set(...R);
  return m;
}

function linkMesh(P, F, color) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(P, 3));
  g.setIndex(new THREE.BufferAttribute(F, 1));
  g.computeVertexNormals();
  const m = new THREE.Mesh(g, new THREE.MeshLambertMaterial({
    color: new THREE.Color().setRGB(...color, THREE.SRGBColorSpace) }));
  m.matrixAutoUpdate = false;
  return m;
}

/** A robot (THREE.Group) posed by setQ(q7): arm links, loop tool, turntable, table. `cell`: a
 *  RobotCell value (its turntable and table), else the asset's default cell. */
export function makeRobot(asset, cell = null) {
  const group = new THREE.Group();
  const links = asset.links.map((l) => {
    const m = linkMesh(l.P, l.F, l.joint === 0 ? [0.35, 0.37, 0.4] : [0.62, 0.66, 0.72]);
    group.add(m);
    return { mesh: m, joint: l.joint, placement: l.placement };
  });
  let tool = null;
  if (asset.tool && asset.tool.P) {
    tool = linkMesh(asset.tool.P, asset.tool.F, [0.75, 0.45, 0.15]);
    group.add(tool);
  }
  const c = { ...asset.cell };
  if (cell) {
    const num = (x) => (x && x.data ? Array.from(x.data) : x);
    c.turntable_center = num(cell.turntable_center) || c.turntable_center;
    c.turntable_axis = num(cell.turntable_axis) || c.turntable_axis;
    c.turntable_radius = Number(cell.turntable_radius ?? c.turntable_radius);
    c.turntable_height = Number(cell.turntable_height ?? c.turntable_height);
    c.table_z = Number(cell.table_z ?? c.table_z);
  }
  // turntable drum: its top centre is the object frame's origin; it turns with q[6]
  const turn = new THREE.Group();
  turn.matrixAutoUpdate = false;
  const drum = new THREE.Mesh(new THREE.CylinderGeometry(c.turntable_radius, c.turntable_radius,
    c.turntable_height, 48), new THREE.MeshLambertMaterial({ color: 0x8a8f96 }));
  drum.rotation.x = Math.PI / 2; // cylinder axis y -> z
  drum.position.z = -c.turntable_height / 2;
  const mark = new THREE.Mesh(new THREE.BoxGeometry(c.turntable_radius, 0.01, 0.004),
    new THREE.MeshLambertMaterial({ color: 0x303030 }));
  mark.position.set(c.turntable_radius / 2, 0, 0.002);
  turn.add(drum, mark);
  group.add(turn);
  const table = new THREE.Mesh(new THREE.BoxGeometry(1.6, 1.2, 0.02),
    new THREE.MeshLambertMaterial({ color: 0xd8d2c4, transparent: true, opacity: 0.6 }));
  table.position.set(0.3, 0, c.table_z - 0.01);
  group.add(table);
  const T = (a) => toMatrix4(a);
  const setQ = (q) => {
    const W = fk(asset, q);
    for (const l of links) l.mesh.matrix.copy(T(mul(W[l.joint], l.placement)));
    if (tool) tool.matrix.copy(T(mul(mul(W[6], asset.tool0), asset.tool.offset)));
    const ax = c.turntable_axis || [0, 0, 1];
    const n = Math.hypot(...ax) || 1;
    const R = rotAxis(ax.map((x) => x / n), q[6] || 0);
    R[3] = c.turntable_center[0];
    R[7] = c.turntable_center[1];
    R[11] = c.turntable_center[2];
    turn.matrix.copy(T(R));
    group.updateMatrixWorld(true);
  };
  // what "fit" frames: the arm, its tool and the turntable (not the table)
  const fitObjects = [...links.map((l) => l.mesh), ...(tool ? [tool] : []), turn];
  return { group, setQ, turntable: turn, cell: c, fitObjects };
}

/** Joint vector (7) at time t, linear between the samples of q (T x 7) at `times`. */
export function qAt(q, times, t) {
  const n = times.length;
  if (n === 0) return new Array(7).fill(0);
  if (t <= times[0] || n === 1) return Array.from(q.subarray(0, 7));
  if (t >= times[n - 1]) return Array.from(q.subarray(7 * (n - 1), 7 * n));
  let lo = 0;
  let hi = n - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (times[mid] <= t) lo = mid;
    else hi = mid;
  }
  const f = (t - times[lo]) / ((times[hi] - times[lo]) || 1);
  const out = new Array(7);
  for (let k = 0; k < 7; k++) out[k] = (1 - f) * q[7 * lo + k] + f * q[7 * hi + k];
  return out;
}
