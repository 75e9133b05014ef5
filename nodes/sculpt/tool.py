"""The wire loop tool: profile curve, closed loop polygon, handle samples, picture mesh.

Tool frame T (see :mod:`fabflow.nodes.sculpt.types`): x = inclining (handle axis, up and away
from the surface), y = facing (loop-plane normal = cutting direction), z = aligning (width).
The tool origin is the deepest point of the cutting profile (the point a ToolPoses sample puts
on the target surface); the profile rises to x = depth at z = -w/2 and z = +w/2, and two
straight wire legs close it at the handle tip (x = depth + leg height, z = 0).
"""

from __future__ import annotations

import numpy as np

from fabflow.nodes.types import Mesh

from .types import LoopTool

__all__ = ["profile_curve", "make_loop_tool", "resample_polyline", "tool0_mount"]

PROFILES = ("rectangular", "triangular", "semicircular")


def resample_polyline(P: np.ndarray, step: float, closed: bool = False) -> np.ndarray:
    P = np.asarray(P, float)
    if closed:
        P = np.vstack([P, P[:1]])
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    n = max(2, int(np.ceil(s[-1] / step)) + 1)
    t = np.linspace(0, s[-1], n)
    out = np.stack([np.interp(t, s, P[:, k]) for k in range(3)], axis=1)
    # keep the corners exactly
    out = np.unique(np.vstack([out, P]), axis=0) if False else out
    return out[:-1] if closed else out


def profile_curve(profile: str, width: float, depth: float, n: int = 41) -> np.ndarray:
    """Cutting profile (open curve, tool frame, y = 0) from (x, z) = (depth, -w/2) through the
    origin (the deepest point) to (depth, +w/2), n points (corners kept for polygons)."""
    w2 = width / 2
    if profile == "rectangular":
        corners = np.array([[depth, 0, -w2], [0, 0, -w2], [0, 0, w2], [depth, 0, w2]])
    elif profile == "triangular":
        corners = np.array([[depth, 0, -w2], [0, 0, 0.0], [depth, 0, w2]])
    elif profile == "semicircular":
        t = np.linspace(0, np.pi, n)
        return np.stack([depth * (1 - np.sin(t)), 0 * t, -w2 * np.cos(t)], axis=1)
    else:
        raise ValueError(f"unknown loop profile {profile!r}; use one of {PROFILES}")
    seg = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    counts = np.maximum(1, np.round(seg / seg.sum() * (n - 1)).astype(int))
    pts = [corners[i] + (corners[i + 1] - corners[i]) * t[:, None]
           for i in range(len(seg)) for t in [np.linspace(0, 1, counts[i] + 1)[:-1]]]
    return np.vstack(pts + [corners[-1:]])


def tool0_mount(total_length: float, angle: float = 0.0, extra=None) -> np.ndarray:
    """tool0 -> tool frame: the handle leaves the flange along tool0's z; x_T = -z0, y_T,z_T
    = tool0's y, x rotated by ``angle`` about z0; ``extra`` (4,4) is applied after."""
    c, s = np.cos(angle), np.sin(angle)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    R = Rz @ np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0, 0, total_length]
    return T if extra is None else T @ np.asarray(extra, float)


def _tube(P: np.ndarray, radius: float, closed: bool, k: int = 6):
    n = len(P)
    t = np.roll(P, -1, 0) - np.roll(P, 1, 0) if closed else np.gradient(P, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True) + 1e-15
    b1 = np.tile([0.0, 1.0, 0.0], (n, 1))
    b2 = np.cross(t, b1)
    b2 /= np.linalg.norm(b2, axis=1, keepdims=True) + 1e-15
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    V = (P[:, None, :] + radius * (np.cos(ang)[None, :, None] * b1[:, None, :]
                                   + np.sin(ang)[None, :, None] * b2[:, None, :])).reshape(-1, 3)
    F = []
    m = n if closed else n - 1
    for i in range(m):
        j = (i + 1) % n
        for a in range(k):
            b = (a + 1) % k
            F += [[i * k + a, j * k + a, j * k + b], [i * k + a, j * k + b, i * k + b]]
    return V, np.array(F, int)


def make_loop_tool(profile: str = "semicircular", width: float = 0.02, depth: float = 0.01,
                   wire_diameter: float = 0.001, handle_size: float = 0.010,
                   handle_length: float = 0.12, leg_height: float | None = None,
                   mount_angle: float = 0.0, loop_step: float = 0.001,
                   handle_step: float = 0.01) -> LoopTool:
    """Build the loop tool (metres, radians)."""
    if profile not in PROFILES:
        raise ValueError(f"unknown loop profile {profile!r}; use one of {PROFILES}")
    if not (width > 0 and depth > 0):
        raise ValueError("loop width and depth must be positive")
    leg = 0.5 * width + 0.01 if leg_height is None else leg_height
    prof = profile_curve(profile, width, depth, n=max(9, int(np.ceil(
        (width + 2 * depth) / loop_step)) + 1))
    tip = depth + leg
    closed = np.vstack([prof, [[tip, 0.0, 0.0]]])
    loop = resample_polyline(closed, loop_step, closed=True)
    # handle spheres start one radius above the tip (the wire legs are not collision bodies)
    hx = np.arange(tip + 0.015, tip + handle_length + 1e-9, handle_step)
    handle = np.stack([hx, 0 * hx, 0 * hx], axis=1)
    # mesh: wire tube + handle box
    import trimesh

    Vw, Fw = _tube(loop, wire_diameter / 2, closed=True)
    box = trimesh.creation.box(extents=[handle_length, handle_size, handle_size])
    box.apply_translation([tip + handle_length / 2, 0, 0])
    V = np.vstack([Vw, box.vertices])
    F = np.vstack([Fw, np.asarray(box.faces) + len(Vw)])
    offset = tool0_mount(tip + handle_length, mount_angle)
    return LoopTool(loop=loop, handle=handle, centerline=prof, profile=profile,
                    width=float(width), depth=float(depth), wire_diameter=float(wire_diameter),
                    handle_size=float(handle_size), handle_length=float(handle_length),
                    mesh=Mesh(V, F, name=f"loop_{profile}"), offset=offset)
