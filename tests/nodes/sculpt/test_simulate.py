"""Material removal (voxel model swept by the loop) and deviation metrics."""

import numpy as np
import pytest
import trimesh

from fabflow.nodes.sculpt.simulate import boundary_mesh, carve_poses, deviation, voxelize
from fabflow.nodes.sculpt.tool import make_loop_tool


def _frames(n, normal, facing):
    n_ = np.asarray(normal, float)
    f = np.asarray(facing, float)
    return np.tile(np.stack([n_, f, np.cross(n_, f)], 1), (n, 1, 1))


def test_semicircular_groove_volume_within_one_percent():
    R = 0.01
    tool = make_loop_tool("semicircular", 2 * R, R)
    box = trimesh.creation.box(extents=[0.04, 0.04, 0.03])
    box.apply_translation([0, 0, -0.015])  # top face at z = 0
    st = voxelize(box.vertices, box.faces, 0.0005)
    assert abs(st.volume - 0.04 * 0.04 * 0.03) < 1e-12
    v0 = st.volume
    ys = np.linspace(-0.03, 0.03, 61)
    O = np.stack([0 * ys, ys, np.full_like(ys, -R)], 1)  # deepest point R below the top
    carve_poses(st, O, _frames(len(ys), [0, 0, 1], [0, 1, 0]), tool.loop[:, [0, 2]])
    removed = v0 - st.volume
    exact = 0.5 * np.pi * R ** 2 * 0.04
    assert abs(removed / exact - 1) < 0.01


def test_no_removal_without_crossing_and_reverse_direction():
    tool = make_loop_tool("rectangular", 0.02, 0.01)
    box = trimesh.creation.box(extents=[0.03, 0.03, 0.02])
    st = voxelize(box.vertices, box.faces, 0.001)
    v0 = st.volume
    # moving sideways (within the loop plane) removes nothing: no plane crossing
    xs = np.linspace(-0.03, 0.03, 31)
    O = np.stack([xs, 0 * xs, np.zeros_like(xs)], 1)
    carve_poses(st, O, _frames(31, [0, 0, 1], [0, 1, 0]), tool.loop[:, [0, 2]])
    assert st.volume == v0
    # moving backwards along -facing removes like forwards
    ys = np.linspace(0.03, -0.03, 31)
    O = np.stack([0 * ys, ys, np.zeros_like(ys)], 1)
    carve_poses(st, O, _frames(31, [0, 0, 1], [0, 1, 0]), tool.loop[:, [0, 2]])
    assert st.volume < v0


def test_boundary_mesh_is_closed_and_matches_voxel_volume():
    s = trimesh.creation.icosphere(3, radius=0.02)
    st = voxelize(s.vertices, s.faces, 0.002)
    V, F = boundary_mesh(st)
    m = trimesh.Trimesh(V, F)
    assert m.is_watertight
    assert abs(m.volume - st.volume) < 1e-12


@pytest.mark.parametrize("delta", [0.002, 0.01])
def test_concentric_spheres_metrics(delta):
    inner = trimesh.creation.icosphere(5, radius=0.1)
    outer = trimesh.creation.icosphere(5, radius=0.1 + delta)
    m = deviation(outer.vertices, outer.faces, inner.vertices, inner.faces, n_samples=5000)
    for k in ("hausdorff", "rms_carved_to_target", "rms_target_to_carved",
              "hausdorff_target_to_carved"):
        assert abs(m[k] - delta) < 0.005 * delta + 2e-5, k
    assert abs(m["max_undercut"] - delta) < 0.005 * delta + 2e-5  # outer = material left
    assert m["max_overcut"] == 0.0
    m2 = deviation(inner.vertices, inner.faces, outer.vertices, outer.faces, n_samples=5000)
    assert abs(m2["max_overcut"] - delta) < 0.005 * delta + 2e-5
    assert m["coverage"] == 0.0
    m3 = deviation(inner.vertices, inner.faces, inner.vertices, inner.faces, n_samples=2000)
    assert m3["hausdorff"] < 1e-6 and m3["coverage"] == 1.0
