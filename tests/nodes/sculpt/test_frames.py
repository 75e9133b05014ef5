"""sculpt.tool_frames: loop-tool frames along toolpaths, curvature re-alignment; the example
graphs end to end (demo shapes, and the scanned bust when ../shared/data is there)."""

from pathlib import Path

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.nodes.mesh.primitives import make_primitive
from fabflow.nodes.sculpt import frames as fk
from fabflow.nodes.sculpt.nodes import PATH_ID_STRIDE, decompose, tool_frames, toolpaths
from fabflow.nodes.sculpt.types import ToolPoses
from fabflow.nodes.types import Mesh, Patch

REPO = Path(__file__).resolve().parents[3]
NEFERTITI = REPO.parent / "shared" / "data" / "meshes" / "nefertiti.obj"
CORNERS = [[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]]  # paths along x


def _height_patch(h, n=60, index=0):
    g = make_primitive("grid", resolution=n)
    V = g.vertices * [0.1, 0.1, 0.0]
    V[:, 2] = h(V[:, 0], V[:, 1])
    m = Mesh(V, g.faces)
    return Patch(m, np.arange(m.n_faces), np.arange(m.n_vertices), index, {})


def _ridge(x, y):
    return 0.006 * np.exp(-((x - 0.05) / 0.004) ** 2)


def _check_frames(tp: ToolPoses):
    Fr = tp.frames
    assert np.allclose(np.einsum("sji,sjk->sik", Fr, Fr), np.eye(3), atol=1e-10)
    assert np.allclose(np.linalg.det(Fr), 1.0, atol=1e-10)
    n, f, a = tp.inclining, tp.facing, tp.aligning
    assert np.allclose(np.cross(n, f), a, atol=1e-10)
    assert np.allclose(np.einsum("ij,ij->i", n, f), 0, atol=1e-10)


@pytest.fixture(scope="module")
def ridge_paths():
    patch = _height_patch(_ridge, index=2)
    return patch, toolpaths(patch, count=6, corners=CORNERS, step=0.001)


def _dome(x, y):
    return 0.01 * np.sin(np.pi * x / 0.1) * np.sin(np.pi * y / 0.1)


def _dome_normal(P):
    k = np.pi / 0.1
    zx = 0.01 * k * np.cos(k * P[:, 0]) * np.sin(k * P[:, 1])
    zy = 0.01 * k * np.sin(k * P[:, 0]) * np.cos(k * P[:, 1])
    n = np.column_stack([-zx, -zy, np.ones(len(P))])
    return n / np.linalg.norm(n, axis=1)[:, None]


def test_frames_orthonormal_right_handed_facing_tangent_inclining_normal():
    patch = _height_patch(_dome, index=2)
    tp = toolpaths(patch, count=6, corners=CORNERS, step=0.001)
    poses = tool_frames(patch, tp.paths, realign=False)
    assert isinstance(poses, ToolPoses) and len(poses) == sum(len(p) for p in tp.paths.lines)
    _check_frames(poses)
    # inclining = the outward surface normal (analytic normal of the height field)
    cosang = np.einsum("ij,ij->i", poses.inclining, _dome_normal(poses.positions))
    assert np.degrees(np.arccos(np.clip(cosang, -1, 1))).max() < 0.5
    # facing = the path tangent projected into the tangent plane, pointing along the path
    for ix in poses.paths():
        P, n, f = poses.positions[ix], poses.inclining[ix], poses.facing[ix]
        t = np.gradient(P, axis=0)
        tp_ = t - np.einsum("ij,ij->i", t, n)[:, None] * n
        tp_ /= np.linalg.norm(tp_, axis=1)[:, None]
        assert np.allclose(f, tp_, atol=1e-10)
        assert np.all(np.einsum("ij,ij->i", f[1:], P[1:] - P[:-1]) > 0)
    # ids: path ids from the toolpaths, patch id from the patch, paths consecutive
    assert set(poses.patch_id.tolist()) == {2}
    assert [int(poses.path_id[ix[0]]) for ix in poses.paths()] == \
        [2 * PATH_ID_STRIDE + k for k in range(6)]
    for ix in poses.paths():
        assert np.all(np.diff(ix) == 1)
    assert poses.target is patch.mesh


def test_flat_patch_frames_are_exact():
    patch = _height_patch(lambda x, y: 0 * x)
    tp = toolpaths(patch, count=3, corners=CORNERS)
    poses = tool_frames(patch, tp.paths)
    _check_frames(poses)
    assert np.allclose(poses.inclining, [0, 0, 1], atol=1e-12)
    assert np.allclose(np.abs(poses.facing), [1, 0, 0], atol=1e-9)
    assert not np.any(poses.attrs["realign_weight"])  # no curvature on a plane


def test_curvature_realignment_only_near_high_curvature(ridge_paths):
    patch, tp = ridge_paths
    plain = tool_frames(patch, tp.paths, realign=False)
    re = tool_frames(patch, tp.paths, r_near=0.002, curvature_threshold=100.0)
    _check_frames(re)
    w = np.asarray(re.attrs["realign_weight"])
    kbar = np.asarray(re.attrs["curvature"])
    x = re.positions[:, 0]
    # far from the crest nothing changes, bit for bit
    assert np.all(w[kbar <= 100.0] == 0)
    same = w == 0
    assert np.array_equal(re.frames[same], plain.frames[same])
    assert np.all(same[np.abs(x - 0.05) > 0.012])
    # on the crest (curvature 750 1/m) the facing turns along the ridge (y), away from the path
    crest = np.abs(x - 0.05) < 0.0008
    assert crest.sum() >= 6 and np.all(w[crest] == 1.0)
    assert np.all(np.abs(re.facing[crest, 1]) > 0.99)
    assert np.all(np.abs(plain.facing[crest, 0]) > 0.95)
    assert re.attrs["n_realigned"] == int((w > 0).sum()) > 0
    # the inclining axis never changes
    assert np.array_equal(re.inclining, plain.inclining)


def test_smoothed_curvature_tensor_average():
    # on a cylinder of radius R the strongest direction is the circumference, kbar = 1/R
    R = 0.05
    t, z = np.meshgrid(np.linspace(0, np.pi, 80), np.linspace(0, 0.1, 40), indexing="ij")
    V = np.column_stack([R * np.cos(t).ravel(), R * np.sin(t).ravel(), z.ravel()])
    from fabflow.nodes.field.curvature import principal_curvatures
    from fabflow.nodes.mesh.primitives import grid_faces
    F = grid_faces(79, 39)
    r = principal_curvatures(V, F)
    P = np.array([[0.0, R, 0.05]])
    kbar, d = fk.smoothed_curvature(V, (r.k1, r.k2, r.d1, r.d2), P, 0.01, normals=[[0, 1, 0]])
    assert abs(kbar[0] - 1 / R) < 0.05 / R
    assert abs(d[0, 0]) > 0.98  # circumferential at the top of the arc


def test_target_normals_and_errors():
    r = make_primitive("relief", resolution=40)
    d = decompose(r, None, max_tilt=60.0)
    p = d.patches[0]
    tp = toolpaths(p, count=4)
    poses = tool_frames(p, tp.paths, d.target)
    _check_frames(poses)
    assert poses.target is d.target
    assert np.all(poses.inclining[:, 2] > 0.3)  # outward = up on the top
    # paths of another patch (faces out of range), or without faces
    small = _height_patch(lambda x, y: 0 * x, n=4)
    with pytest.raises(NodeError, match="pair up"):
        tool_frames(small, tp.paths)
    from fabflow.nodes.types import Polylines
    with pytest.raises(NodeError, match="barycentric"):
        tool_frames(p, Polylines(lines=tp.paths.lines, closed=tp.paths.closed))
    other = Mesh(r.vertices[:10], r.faces[:1])
    with pytest.raises(NodeError, match="does not belong"):
        tool_frames(p, tp.paths, other)


# ------------------------------------------------------------------------------------------
# the example graphs
def _run(graph, inputs=None, overrides=None, outputs=None):
    """Run an example graph up to the style outputs (the planner stages are tested elsewhere)."""
    from fabflow.engine.graph import load_graph
    from fabflow.engine.run import Engine

    res = Engine().run(load_graph(str(REPO / "graphs" / graph)), inputs=inputs,
                       overrides=overrides, executor="serial", outputs=outputs)
    bad = {k: s.error for k, s in res.status.items() if s.state == "failed"}
    assert res.ok, bad
    return res.outputs


def test_relief_graph_three_styles():
    styles = ("parallel", "crossing", "dense")
    out = _run("sculpt_relief.yaml",
               inputs={"surface": make_primitive("relief", resolution=40)},
               outputs=[f"{s}_{k}" for s in styles for k in ("poses", "report")]
               + ["crossing_preview"])
    n_patches = {s: len(out[f"{s}_poses"]) for s in ("parallel", "crossing", "dense")}
    assert n_patches == {"parallel": 1, "crossing": 5, "dense": 2}
    for s in ("parallel", "crossing", "dense"):
        for tp in out[f"{s}_poses"]:
            assert len(tp) > 0
            _check_frames(tp)
    # visibly different: density and directions
    spacing = {s: out[f"{s}_report"][0].figures["spacing_target"] for s in n_patches}
    assert spacing["dense"] < 0.5 * spacing["parallel"]
    assert out["crossing_preview"].summary["patches"] == 5


def test_bust_graph_five_or_more_patches():
    out = _run("sculpt_bust.yaml", outputs=["poses"])
    assert len(out["poses"]) >= 5
    assert all(len(tp) > 0 for tp in out["poses"])
    ids = np.concatenate([tp.path_id for tp in out["poses"]])
    assert len(np.unique(ids)) == sum(len(tp.paths()) for tp in out["poses"])


@pytest.mark.skipif(not NEFERTITI.exists(), reason="../shared/data/meshes is absent")
def test_bust_graph_on_the_scanned_nefertiti():
    import open3d as o3d

    from fabflow.nodes.mesh.nodes import load

    full = load(path=str(NEFERTITI))
    om = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(full.vertices),
                                   o3d.utility.Vector3iVector(full.faces))
    om = om.simplify_quadric_decimation(12000)  # keeps the test short
    mesh = Mesh(np.asarray(om.vertices), np.asarray(om.triangles), name="nefertiti")
    # mm -> m at 0.7 scale (0.35 m tall: the face at the demo bust's face height), base on
    # z = 0; the demo bust's strokes land on the scan by radial projection
    out = _run("sculpt_bust.yaml", inputs={"surface": mesh, "unit_scale": 0.0007,
                                           "recenter": True, "snap": "radial"},
               outputs=["target", "layout", "poses"])
    tgt = out["target"]
    assert abs(tgt.vertices[:, 2].min()) < 1e-12 and 0.3 < tgt.vertices[:, 2].max() < 0.4
    # the nose stroke's patch is on the face (front, -y) at face height
    lab = out["layout"].labels
    c = tgt.vertices[tgt.faces[lab == 0]].mean(axis=(0, 1))
    assert c[1] < -0.03 and 0.1 < c[2] < 0.25
    assert len(out["poses"]) >= 5
    n_paths = 0
    for tp in out["poses"]:
        _check_frames(tp)
        n_paths += len(tp.paths())
    assert n_paths >= 20


def test_scan_noise_does_not_trigger_realignment():
    """Vertex noise gives large per-vertex curvatures of both signs; the averaged shape
    operator stays small, so frames on a noisy plane keep their path-tangent facing."""
    rng = np.random.default_rng(0)
    patch = _height_patch(lambda x, y: 0 * x, n=60)
    V = patch.mesh.vertices.copy()
    V[:, 2] += rng.normal(0, 4e-4, len(V))  # 0.4 mm noise on 1.7 mm edges
    noisy = Mesh(V, patch.mesh.faces)
    patch = Patch(noisy, patch.parent_faces, patch.parent_vertices, 0, {})
    from fabflow.nodes.field.curvature import principal_curvatures
    r = principal_curvatures(V, noisy.faces)
    assert np.median(np.maximum(np.abs(r.k1), np.abs(r.k2))) > 60  # noisy per vertex
    tp = toolpaths(patch, count=4, corners=CORNERS)
    poses = tool_frames(patch, tp.paths, noisy, r_near=0.01, curvature_threshold=60.0)
    assert poses.attrs["n_realigned"] == 0
    _check_frames(poses)
