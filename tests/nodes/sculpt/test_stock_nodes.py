"""sculpt.stock, sculpt.select, sculpt.join (small, no planning)."""

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.nodes.mesh.primitives import make_primitive
from fabflow.nodes.sculpt import nodes as K
from fabflow.nodes.sculpt.types import ToolPoses, Trajectory
from fabflow.nodes.types import Mesh


@pytest.mark.parametrize("shape", ["box", "offset"])
def test_stock_is_a_closed_blank_around_the_target(shape):
    t = make_primitive("relief", resolution=30)
    s = K.stock(t, shape=shape, margin=0.004)
    assert s.trimesh.is_watertight
    assert s.trimesh.volume > t.trimesh.volume
    assert s.vertices[:, 2].max() == pytest.approx(t.vertices[:, 2].max() + 0.004, abs=1e-3)
    assert s.vertices[:, 2].min() >= t.vertices[:, 2].min() - 1e-12  # floor kept
    from fabflow.nodes.sculpt.distance import MeshDistance

    inside = MeshDistance(s.vertices, s.faces).inside(t.vertices[t.vertices[:, 2] > 1e-3])
    assert inside.mean() > 0.99


def test_box_layer_of_a_sphere_matches_the_closed_form():
    """A sphere (R) standing on the floor in its block (R + m beyond it, floor at its lowest
    point): along the radial direction u the clay ends at the first face the ray meets:
    min((R + m - R|u_x|)/|u_x|, (R + m - R|u_y|)/|u_y|, top (R + m - R u_z)/u_z, floor
    R(1 + u_z)/-u_z)."""
    import trimesh

    from fabflow.nodes.sculpt.stock import box_layer, choose_shape

    R, m = 0.05, 0.004
    s = trimesh.creation.icosphere(4, radius=R)
    V = np.asarray(s.vertices) + [0, 0, R]
    lay = box_layer(V, s.faces, m)
    u = (V - [0, 0, R]) / R
    with np.errstate(divide="ignore", invalid="ignore"):
        side = [np.where(np.abs(u[:, k]) > 1e-9, (R + m - R * np.abs(u[:, k])) / np.abs(u[:, k]),
                         np.inf) for k in (0, 1)]
        top = np.where(u[:, 2] > 1e-9, (R + m - R * u[:, 2]) / u[:, 2], np.inf)
        bot = np.where(u[:, 2] < -1e-9, R * (1 + u[:, 2]) / -u[:, 2], np.inf)
    exact = np.minimum.reduce([side[0], side[1], top, bot])
    off = V[:, 2] > V[:, 2].min() + 1e-9
    assert np.abs(lay[off] - exact[off]).max() < 5e-4  # vertex normals vs the radial direction
    assert lay[~off].max() == 0.0
    # nowhere thicker than along the upper diagonal: (R + m) sqrt(3) - R
    assert 0.03 < lay.max() <= (R + m) * np.sqrt(3) - R + 1e-4
    assert choose_shape(V, s.faces, m, 0.01)[0] == "offset"


def test_stock_auto_chooses_the_block_for_a_prismatic_model_only():
    import trimesh

    b = trimesh.creation.box(extents=[0.1, 0.08, 0.05])
    b.apply_translation([0, 0, 0.025])
    blk = K.stock(Mesh(b.vertices, b.faces), margin=0.003)  # default shape: auto
    assert blk.name.startswith("stock (box") and "auto" in blk.name
    np.testing.assert_allclose(np.ptp(blk.vertices, 0), [0.106, 0.086, 0.053], atol=1e-12)
    t = make_primitive("relief", resolution=30)
    rel = K.stock(t, margin=0.003)
    assert rel.name.startswith("stock (offset") and "> 10.0 mm" in rel.name
    assert len(rel.vertices) == len(t.vertices)  # the offset blank keeps the topology
    # a thick pass allowed: the relief gets its block
    assert K.stock(t, margin=0.003, max_layer=0.05).name.startswith("stock (box")


def test_stock_rejects_open_target():
    g = make_primitive("grid")
    with pytest.raises(NodeError, match="watertight"):
        K.stock(g)


def _poses(n_paths=3, n=10, patch=0):
    P, pid = [], []
    for k in range(n_paths):
        P.append(np.stack([np.linspace(0, 0.1, n), np.full(n, 0.01 * k), np.zeros(n)], 1))
        pid.append(np.full(n, 1000 * patch + k))
    F = np.tile(np.eye(3), (n_paths * n, 1, 1))
    return ToolPoses(np.vstack(P), F, np.concatenate(pid), np.full(n_paths * n, patch),
                     attrs={"per_sample": list(range(n_paths * n)), "tool_width": 0.02})


def test_select_orders_and_thins_keeping_path_ends():
    a, b = _poses(patch=0), _poses(patch=1)
    out = K.select([a, b], patches=[1, 0], stride=4)
    assert [int(t.patch_id[0]) for t in out] == [1, 0]
    for t, src in zip(out, (b, a), strict=True):
        for ix, ix0 in zip(t.paths(), src.paths(), strict=True):
            np.testing.assert_allclose(t.positions[ix[[0, -1]]], src.positions[ix0[[0, -1]]])
            assert len(ix) == 4  # 0, 4, 8 and the last (9)
        assert len(t.attrs["per_sample"]) == len(t)
    with pytest.raises(NodeError, match="out of range"):
        K.select([a], patches=[3])


def _traj(n, patch, excluded=()):
    q = np.zeros((n, 7))
    q[:, 0] = np.arange(n)
    lab = np.array([0] + [2] * (n - 2) + [0])
    return Trajectory(q, lab, np.where(lab == 2, patch * 1000, -1), np.arange(n, dtype=float),
                      None, {"patch": patch, "tool_xyz": np.zeros((n, 3)),
                             "excluded_paths": list(excluded)})


def test_join_chains_trajectories_sharing_the_rest_pose():
    a, b = _traj(5, 0), _traj(4, 3, excluded=[3002])
    j = K.join([a, b], name="prog")
    assert len(j) == 5 + 4 - 1
    assert np.all(np.diff(j.times) > 0)
    assert j.attrs["patches"] == [0, 3] and j.attrs["excluded_paths"] == [3002]
    assert j.attrs["tool_xyz"].shape == (8, 3) and j.attrs["program"] == "prog"
    with pytest.raises(NodeError):
        K.join([])


def test_initial_check_bad_index():
    t = make_primitive("relief", resolution=20)
    with pytest.raises(NodeError, match="out of range"):
        K.initial_check(None, [_poses()], [_traj(4, 0)], Mesh(t.vertices, t.faces), patch=2)


def test_patch_deviation_counts_only_the_patch_region():
    from fabflow.engine import Report

    t = make_primitive("relief", resolution=30)
    # carved = the target lowered by 2 mm where x > 0 (over-cut there), exact elsewhere
    V = t.vertices.copy()
    V[(V[:, 0] > 0) & (V[:, 2] > 0.015), 2] -= 0.002
    carved = Mesh(V, t.faces)
    n = 12
    left = ToolPoses(np.stack([np.linspace(-0.08, -0.03, n), np.zeros(n), np.full(n, 0.03)], 1),
                     np.tile(np.eye(3), (n, 1, 1)), np.zeros(n, int), np.zeros(n, int),
                     attrs={"tool_width": 0.02})
    right = ToolPoses(left.positions * [-1, 1, 1], left.frames, np.ones(n, int) * 1000,
                      np.ones(n, int), attrs={"tool_width": 0.02})
    reps = K.patch_deviation(carved, t, [left, right], Report("sim", {"coverage": 0.5}, {}),
                             n_samples=20000)
    a, b = (r.figures for r in reps)
    assert a["rms_carved_to_target"] < 2e-4 and a["coverage"] > 0.95
    assert b["max_overcut"] == pytest.approx(0.002, rel=0.2) and b["coverage"] < 0.2
    assert a["model_coverage"] == 0.5 and a["deviation_region_radius"] == 0.01


def test_select_max_samples_caps_large_patches():
    big = _poses(n_paths=4, n=100)
    (t,) = K.select([big], max_samples=80)
    assert 60 <= len(t) <= 100 and len(t.paths()) == 4
    (t,) = K.select([big], stride=2, max_samples=1000)  # cap not reached: the stride holds
    assert len(t) == 4 * 51  # every second sample and each path's last
