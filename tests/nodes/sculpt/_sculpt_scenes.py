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
