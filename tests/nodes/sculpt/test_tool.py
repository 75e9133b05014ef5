"""Loop tool geometry and the sculpt port types' codecs."""

import pickle

import numpy as np
import pytest

from fabflow.engine.types import read_value, write_value
from fabflow.nodes.sculpt.tool import make_loop_tool, profile_curve
from fabflow.nodes.sculpt.types import ToolPoses, Trajectory


@pytest.mark.parametrize("profile", ["rectangular", "triangular", "semicircular"])
def test_profiles(profile):
    w, d = 0.03, 0.012
    t = make_loop_tool(profile, w, d)
    c = t.centerline
    # origin = deepest point, profile spans the width and rises to the depth
    assert np.isclose(c[:, 0].min(), 0.0, atol=1e-12)
    assert np.isclose(c[:, 0].max(), d)
    assert np.isclose(c[:, 2].min(), -w / 2) and np.isclose(c[:, 2].max(), w / 2)
    assert np.allclose(c[:, 1], 0) and np.allclose(t.loop[:, 1], 0)
    # loop polygon closes above the profile, spacing ~1 mm
    seg = np.linalg.norm(np.diff(np.vstack([t.loop, t.loop[:1]]), axis=0), axis=1)
    assert seg.max() < 0.0011
    assert t.loop[:, 0].max() > d
    # handle samples on the +x axis, 10 mm square handle
    assert np.allclose(t.handle[:, 1:], 0) and np.all(t.handle[:, 0] > d)
    assert t.handle_size == 0.010 and t.wire_diameter == 0.001
    assert t.mesh is not None and t.mesh.n_faces > 100
    # the mount: tool x axis leaves the flange along -z of tool0, right-handed
    R = t.offset[:3, :3]
    assert np.isclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(R[:, 0], [0, 0, -1], atol=1e-12)


def test_profile_area_semicircle():
    c = profile_curve("semicircular", 0.02, 0.01, n=401)
    x, z = c[:, 0], c[:, 2]
    area = 0.5 * abs(np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z))
    assert abs(area - np.pi * 0.01 ** 2 / 2) / (np.pi * 0.01 ** 2 / 2) < 1e-3


def test_bad_profile():
    with pytest.raises(ValueError):
        make_loop_tool("hexagonal")
    with pytest.raises(ValueError):
        make_loop_tool("triangular", width=-1.0)


def test_codecs_roundtrip(tmp_path):
    t = make_loop_tool("triangular", 0.02, 0.01)
    files = write_value(t, tmp_path, "tool")
    assert any(f.suffix == ".png" for f in files)
    t2 = read_value(tmp_path / "tool.json", "LoopTool")
    np.testing.assert_allclose(t2.loop, t.loop)
    np.testing.assert_allclose(t2.offset, t.offset)
    assert t2.fingerprint() != "" and pickle.loads(pickle.dumps(t)).profile == "triangular"

    n = 10
    F = np.tile(np.eye(3), (n, 1, 1))
    tp = ToolPoses(np.random.default_rng(0).random((n, 3)), F, [0] * 5 + [1] * 5, [3] * n,
                   attrs={"tool_width": 0.02})
    write_value(tp, tmp_path, "poses")
    tp2 = read_value(tmp_path / "poses.json", "ToolPoses")
    np.testing.assert_allclose(tp2.positions, tp.positions)
    assert [len(p) for p in tp2.paths()] == [5, 5] and tp2.attrs["tool_width"] == 0.02
    h, arrs = tp.to_wire()
    assert ToolPoses.from_wire(h, arrs).fingerprint() == tp.fingerprint()

    tr = Trajectory(np.zeros((4, 7)), [0, 1, 2, 0], [-1, 0, 0, -1], np.arange(4.0))
    files = write_value(tr, tmp_path, "traj")
    # robot programs come only from sculpt.urscript after verification, never from a file codec
    assert not any(f.suffix == ".script" for f in files)
    tr2 = read_value(tmp_path / "traj.json", "Trajectory")
    assert tr2.label_names() == ["free", "inter", "cut", "free"]
    with pytest.raises(ValueError):
        Trajectory(np.zeros((4, 7)), [0, 1], [0] * 4, np.arange(4.0))
