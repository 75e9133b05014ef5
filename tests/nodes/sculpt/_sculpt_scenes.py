"""Small sculpting scenes for the planner tests (object frame = turntable top centre)."""

import numpy as np
import trimesh

from fabflow.nodes.sculpt.types import ToolPoses
from fabflow.nodes.types import Mesh


def slab(size=0.16, height=0.04):
    b = trimesh.creation.box(extents=[size, size, height])
    b.apply_translation([0, 0, height / 2])
    return Mesh(b.vertices, b.faces, name="slab")


def line_poses(target, y=0.0, x0=-0.05, x1=0.05, n=15, z=0.04, path=0, patch=0):
    x = np.linspace(x0, x1, n)
    pos = np.stack([x, np.full(n, y), np.full(n, z)], 1)
    nrm, fac = np.array([0, 0, 1.0]), np.array([1.0, 0, 0])
    F = np.tile(np.stack([nrm, fac, np.cross(nrm, fac)], 1), (n, 1, 1))
    return ToolPoses(pos, F, np.full(n, path), np.full(n, patch), target)


def concat(*tps):
    return ToolPoses(np.vstack([t.positions for t in tps]), np.concatenate([t.frames for t in tps]),
                     np.concatenate([t.path_id for t in tps]),
                     np.concatenate([t.patch_id for t in tps]), tps[0].target)


def bar_obstacle(robot, surface_z=0.04):
    """A bar reaching over the middle of the path from the +y side, at the height of the
    tool handle: a vertical tool collides with it, a tool tilted towards -y passes."""
    c = robot.turntable_center
    z0 = c[2] + surface_z
    b = trimesh.creation.box(extents=[0.03, 0.2, 0.03])
    b.apply_translation([c[0], c[1] + 0.012 + 0.1, z0 + 0.065])
    return b


def heightfield_mesh(f, size=0.1, n=161):
    """Watertight block: top z = f(x, y) over a square, flat bottom at z = 0."""
    g = np.linspace(-size / 2, size / 2, n)
    X, Y = np.meshgrid(g, g, indexing="ij")
    top = np.stack([X.ravel(), Y.ravel(), f(X, Y).ravel()], 1)
    bot = top.copy()
    bot[:, 2] = 0
    V = np.vstack([top, bot])
    o = n * n
    idx = np.arange(o).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = [np.stack([a, b, c], 1), np.stack([a, c, d], 1), np.stack([a + o, c + o, b + o], 1),
         np.stack([a + o, d + o, c + o], 1)]
    ring = np.concatenate([idx[:, 0], idx[-1, 1:], idx[-2::-1, -1], idx[0, -2:0:-1]])
    r2 = np.roll(ring, -1)
    F += [np.stack([ring, ring + o, r2], 1), np.stack([r2, ring + o, r2 + o], 1)]
    m = trimesh.Trimesh(V, np.vstack(F), process=True)
    trimesh.repair.fix_normals(m)
    return Mesh(m.vertices, m.faces, name="heightfield")


def eye_scene(n=31):
    """A flat block with a steep eye-like pit (radius 2 cm, 2 cm deep) and one toolpath
    through it: at the pit walls a tool along the surface normal hits the opposite wall."""
    A, D, W = 0.02, 0.02, 0.0015

    def hf(x, y):
        return 0.04 - D / (1 + np.exp((np.hypot(x, y) - A) / W))

    target = heightfield_mesh(hf)
    x = np.linspace(-0.035, 0.035, n)
    y = np.zeros(n)
    pos = np.stack([x, y, hf(x, y)], 1)
    h = 1e-6
    gx = (hf(x + h, y) - hf(x - h, y)) / (2 * h)
    gy = (hf(x, y + h) - hf(x, y - h)) / (2 * h)
    nrm = np.stack([-gx, -gy, np.ones(n)], 1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    t = np.gradient(pos, axis=0)
    t -= (t * nrm).sum(1, keepdims=True) * nrm
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    F = np.stack([nrm, t, np.cross(nrm, t)], 2)
    return target, ToolPoses(pos, F, np.zeros(n, int), np.zeros(n, int), target)


def ball_scene(R=0.06, n=12, azimuths=(0, 90, 180, 270)):
    """A ball (centre 2 cm above the turntable top) with meridian toolpaths all around it."""
    s = trimesh.creation.icosphere(4, radius=R)
    s.apply_translation([0, 0, 0.02])
    target = Mesh(s.vertices, s.faces, name="ball")
    pos, F, pid = [], [], []
    for k, az in enumerate(np.radians(azimuths)):
        el = np.radians(np.linspace(10, 70, n))
        nrm = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
        p = nrm * R + [0, 0, 0.02]
        t = np.gradient(p, axis=0)
        t -= (t * nrm).sum(1, keepdims=True) * nrm
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        pos.append(p)
        F.append(np.stack([nrm, t, np.cross(nrm, t)], 2))
        pid.append(np.full(n, k))
    m = len(azimuths) * n
    return target, ToolPoses(np.vstack(pos), np.concatenate(F), np.concatenate(pid),
                             np.zeros(m, int), target)
