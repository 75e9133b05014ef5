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


def test_marching_cubes_sphere_area_and_radius():
    """Marching cubes of a voxelized sphere (R = 10 voxels): area and radius within what the
    voxel size allows (the voxel faces' area overstates a sphere's by the staircase factor
    3/2; the smoothed marching-cubes surface lies within half a voxel of the sphere)."""
    from fabflow.nodes.sculpt.simulate import surface_mesh

    R, h = 0.02, 0.002
    s = trimesh.creation.icosphere(5, radius=R)
    vs = voxelize(s.vertices, s.faces, h)
    V, F = surface_mesh(vs)
    m = trimesh.Trimesh(V, F)
    assert m.is_watertight and m.volume > 0  # closed, outward
    r = np.linalg.norm(V, axis=1)
    assert np.abs(r - R).max() < 0.5 * h
    # area of a sphere whose radius is within h/2: (1 +- h / (2 R))^2 ~ +-10 %; found ~0.3 %
    assert abs(m.area / (4 * np.pi * R ** 2) - 1) < 0.02
    Vb, Fb = boundary_mesh(vs)
    assert trimesh.Trimesh(Vb, Fb).area / (4 * np.pi * R ** 2) > 1.4  # the cubes it replaces


def test_islands_fall_off():
    from fabflow.nodes.sculpt.simulate import VoxelStock, remove_islands

    occ = np.zeros((20, 20, 20), bool)
    occ[:, :, :5] = True          # the base block on the turntable
    occ[5:10, 5:10, 5:12] = True  # a column standing on it (kept)
    occ[14:17, 14:17, 10:13] = True  # a floating piece cut free (27 voxels)
    st = VoxelStock(occ.copy(), np.zeros(3), 0.001)
    fell = remove_islands(st)
    assert fell == pytest.approx(27 * 1e-9)
    assert st.occ[7, 7, 11] and not st.occ[15, 15, 11]
    assert st.occ.sum() == occ.sum() - 27


def test_deviation_picture_and_coloured_ply(tmp_path):
    """sculpt.simulate's deviation: a PNG with the symmetric diverging scale and a PLY whose
    vertex colours follow the signed deviation (red: clay left, blue: over-cut, white: on the
    target) and whose vertex quality is the deviation in mm; the .npz reads back equal."""
    from fabflow.engine.types import codec_for, write_value
    from fabflow.nodes.sculpt.codecs import deviation_limit
    from fabflow.nodes.sculpt.types import DeviationField
    from fabflow.nodes.types import Mesh

    s = trimesh.creation.icosphere(3, radius=0.02)
    d = 0.1 * s.vertices[:, 2]  # -2 .. +2 mm
    f = DeviationField(d, "vertex", Mesh(s.vertices, s.faces), "signed deviation (m)", 0.001)
    files = {p.suffix: p for p in write_value(f, tmp_path, "deviation")}
    assert set(files) == {".npz", ".png", ".ply"}
    back = codec_for(DeviationField).read(files[".npz"])
    assert isinstance(back, DeviationField) and back.tolerance == 0.001
    np.testing.assert_array_equal(back.values, d)
    ply = trimesh.load(files[".ply"], process=False)
    np.testing.assert_allclose(ply.vertices, s.vertices, atol=1e-6)
    rgb = np.asarray(ply.visual.vertex_colors)[:, :3].astype(int)
    top, bottom, mid = np.argmax(d), np.argmin(d), np.argmin(np.abs(d))
    assert rgb[top, 0] > rgb[top, 2] + 60       # under-cut: (dark) red
    assert rgb[bottom, 2] > rgb[bottom, 0] + 60   # over-cut: (dark) blue
    assert rgb[mid].min() > 220                  # on target: white
    q = np.asarray(ply.metadata["_ply_raw"]["vertex"]["data"]["quality"], float)
    np.testing.assert_allclose(q, 1000 * d, atol=1e-4)
    # the symmetric range: 98 % of |d| and at least twice the tolerance, a round number
    assert deviation_limit(np.array([0.2, -0.3]), 1.0) == 2.0
    assert deviation_limit(np.linspace(-2.6, 2.6, 1001), 1.0) == 3.0
    assert deviation_limit(np.linspace(-3.3, 3.3, 1001), 1.0) == 4.0
    assert deviation_limit(np.array([40.0, -1.0, 0.0]), 0.5) == 50.0
    assert deviation_limit(np.full(10, 3.0000024), 1.0) == 3.0  # a micron over: still 3
    assert deviation_limit(np.full(10, 3.002), 1.0) == 4.0


def test_untouched_blank_has_no_voxel_terraces():
    """A block whose top slopes gently (0.12 and 0.05): marching cubes of the bare occupancy
    leaves terraces (about 0.3 mm at 1 mm voxels); with the stock's sub-voxel field the top is
    the plane itself (linear interpolation of a linear ramp), within 0.02 mm after smoothing;
    carving still shows (removed voxels count empty)."""
    from fabflow.nodes.sculpt.distance import MeshDistance
    from fabflow.nodes.sculpt.simulate import stock_field, surface_mesh

    b = trimesh.creation.box(extents=[0.06, 0.06, 0.02])
    b.apply_translation([0, 0, 0.01])
    V = np.asarray(b.vertices).copy()
    top = V[:, 2] > 0.015
    V[top, 2] += 0.12 * V[top, 0] + 0.05 * V[top, 1]
    st = voxelize(V, b.faces, 0.001)
    base = stock_field(st, V, b.faces)
    md = MeshDistance(V, b.faces)

    def top_dev(Vm):
        c = Vm[(np.abs(Vm[:, 0]) < 0.02) & (np.abs(Vm[:, 1]) < 0.02) & (Vm[:, 2] > 0.015)]
        return np.abs(md.query(c)[0]).max()

    assert top_dev(surface_mesh(st, 0.8)[0]) > 0.2e-3
    assert top_dev(surface_mesh(st, 0.0, base)[0]) < 1e-6
    assert top_dev(surface_mesh(st, 0.8, base)[0]) < 2e-5
    st.occ[25:35, 25:35, 15:] = False  # a pocket through the top
    Vc, Fc = surface_mesh(st, 0.8, base)
    m = trimesh.Trimesh(Vc, Fc)
    assert m.is_watertight
    assert m.volume == pytest.approx(st.volume, rel=0.01)


def test_carved_floor_follows_the_swept_loop_not_the_voxel_staircase():
    """A flat-bottomed loop swept along y, tilted so that its floor rises 0.1 per unit x,
    through a block at 1 mm voxels: the binary occupancy leaves 1 mm terraces (the floor
    off the swept plane by about half a voxel); with the cut recorded (the signed in-plane
    distance to the loop, VoxelStock.track_cut) the floor is the swept plane within a
    twentieth of a voxel. Recording removes exactly the same voxels."""
    from fabflow.nodes.sculpt.simulate import surface_mesh

    tool = make_loop_tool("rectangular", 0.03, 0.012)
    box = trimesh.creation.box(extents=[0.05, 0.05, 0.02])
    box.apply_translation([0, 0, -0.01])  # top at z = 0
    a = np.arctan(0.1)
    n = np.array([-np.sin(a), 0.0, np.cos(a)])
    ys = np.linspace(-0.04, 0.04, 81)
    O = np.stack([0 * ys, ys, np.full_like(ys, -0.0043)], 1)
    fr = _frames(len(ys), n, [0, 1, 0])
    plain = voxelize(box.vertices, box.faces, 0.001)
    tracked = voxelize(box.vertices, box.faces, 0.001).track_cut()
    r0 = carve_poses(plain, O, fr, tool.loop[:, [0, 2]])
    r1 = carve_poses(tracked, O, fr, tool.loop[:, [0, 2]])
    assert r0 == r1 > 0
    np.testing.assert_array_equal(plain.occ, tracked.occ)

    def floor_dev(st):
        V, F = surface_mesh(st, 0.8)
        m = (np.abs(V[:, 0]) < 0.009) & (np.abs(V[:, 1]) < 0.015) \
            & (V[:, 2] < -0.0015) & (V[:, 2] > -0.01)  # the floor, not the walls or bottom
        assert m.sum() > 300
        return np.abs((V[m] - O[0]) @ n).max()

    assert floor_dev(plain) > 0.25e-3
    assert floor_dev(tracked) < 0.05e-3
    assert plain.copy().cut is None and tracked.copy().cut is not tracked.cut


class _Swing:
    """A stand-in robot whose loop swings like a pendulum: joint 0 is the angle a about the
    world x axis through the pivot (0, 0, P), the tool origin at radius L below it, the
    facing axis along the swing, the inclining axis towards the pivot; object frame = world."""

    turntable_axis = np.array([0.0, 0.0, 1.0])

    def __init__(self, tool, pivot, radius):
        self.tool, self.P, self.L = tool, pivot, radius

    def kin(self, X):
        a = np.asarray(X, float)[:, 0]
        s, c = np.sin(a), np.cos(a)
        T = np.tile(np.eye(4), (len(a), 1, 1))
        T[:, :3, 0] = np.stack([0 * a, -s, c], 1)         # inclining: towards the pivot
        T[:, :3, 1] = np.stack([0 * a, c, s], 1)          # facing: along the swing
        T[:, :3, 2] = [-1.0, 0.0, 0.0]                     # aligning = inclining x facing
        T[:, :3, 3] = np.stack([0 * a, self.L * s, self.P - self.L * c], 1)

        class K:
            tool = T
        return K

    def to_object(self, P, th):
        return P


def test_carve_follows_the_joint_motion_between_samples():
    """Two samples of a loop swinging 0.4 rad on a 0.1 m pendulum, its lowest point 3 mm
    into a block: the loop's path between them is the arc, 3 mm deep at the middle. Carved
    at the two poses alone the middle is cut less than 2 mm deep (the poses' loops reach
    1 mm, L (1 - cos 0.2) above the arc's bottom, and only their box is swept); with the joint
    motion sampled every voxel (step, the default of a stock recording its cut) it is 3 mm,
    within a voxel."""
    from fabflow.nodes.sculpt.simulate import carve
    from fabflow.nodes.sculpt.types import Trajectory

    h = 0.0005
    tool = make_loop_tool("rectangular", 0.01, 0.004)
    box = trimesh.creation.box(extents=[0.03, 0.06, 0.02])
    box.apply_translation([0, 0, -0.01])
    rb = _Swing(tool, 0.097, 0.1)
    q = np.zeros((2, 7))
    q[:, 0] = [-0.2, 0.2]
    traj = Trajectory(q, [2, 2], [0, 0], [0.0, 1.0], [True, True], {})

    def depth(st):
        full = voxelize(box.vertices, box.faces, h)
        gone = full.occ & ~st.occ
        c = full.centres(np.argwhere(gone))
        mid = c[(np.abs(c[:, 0]) < 0.002) & (np.abs(c[:, 1]) < 0.001)]
        return -mid[:, 2].min()

    pairs = voxelize(box.vertices, box.faces, h)
    carve(pairs, rb, traj)
    assert depth(pairs) < 0.002
    swept = voxelize(box.vertices, box.faces, h).track_cut()
    carve(swept, rb, traj)
    assert depth(swept) == pytest.approx(0.003, abs=1.5 * h)
    explicit = voxelize(box.vertices, box.faces, h)
    carve(explicit, rb, traj, step=h)
    np.testing.assert_array_equal(explicit.occ, swept.occ)
