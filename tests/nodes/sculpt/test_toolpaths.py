"""sculpt.toolpaths: quad cutting points, Laplace field, isoline toolpaths and their spacing."""

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.engine.types import write_value
from fabflow.nodes.mesh.primitives import make_primitive
from fabflow.nodes.sculpt import toolpaths as tk
from fabflow.nodes.sculpt.nodes import PATH_ID_STRIDE, decompose, toolpaths
from fabflow.nodes.types import Mesh, Patch


def _patch(mesh, index=0):
    return Patch(mesh, np.arange(mesh.n_faces), np.arange(mesh.n_vertices), index, {})


def _rect(a=0.1, b=0.1, n=30, index=0):
    g = make_primitive("grid", resolution=n)
    V = g.vertices * [a, b, 1.0]
    return _patch(Mesh(V, g.faces), index)


def _seg_dist(P, Q):
    """Distance from each point of P to the polyline Q (exact point-segment distances)."""
    A, B = Q[:-1], Q[1:]
    AB = B - A
    L2 = np.maximum(np.einsum("ij,ij->i", AB, AB), 1e-300)
    t = np.clip(np.einsum("pij,ij->pi", P[:, None, :] - A[None], AB) / L2, 0, 1)
    C = A[None] + t[..., None] * AB[None]
    return np.linalg.norm(P[:, None, :] - C, axis=2).min(axis=1)


def _gap(P, Q):
    return max(_seg_dist(P, Q).max(), _seg_dist(Q, P).max())


@pytest.fixture(scope="module")
def square():
    return _rect()


def test_field_is_0_and_1_on_its_segment_pair_and_within_bounds(square):
    V, F = square.mesh.vertices, square.mesh.faces
    for dist in (1.0, 2.5, 0.4):
        q = tk.quad_setup(V, F, distribution=dist)
        u = tk.quad_field(V, F, q)
        assert np.allclose(u[q.segments[0]], 0.0, atol=1e-12)
        assert np.allclose(u[q.segments[2]], 1.0, atol=1e-12)
        assert u.min() >= -1e-12 and u.max() <= 1 + 1e-12
        # the side segments rise (s1) and fall (s3) monotonically with the distribution
        for k, sign in ((1, 1), (3, -1)):
            s = u[q.segments[k]]
            assert np.all(sign * np.diff(s) >= -1e-12)
        s1 = q.segments[1]
        al = np.r_[0, np.cumsum(np.linalg.norm(np.diff(V[s1], axis=0), axis=1))]
        assert np.allclose(u[s1], (al / al[-1]) ** dist, atol=1e-12)
    # automatic cutting points sit at quarter lengths of the boundary loop
    q = tk.quad_setup(V, F)
    lens = [np.linalg.norm(np.diff(V[s], axis=0), axis=1).sum() for s in q.segments]
    assert np.allclose(lens, 0.1, atol=0.1 / 30 + 1e-12)


def test_node_outputs_and_ids(square):
    out = toolpaths(_rect(index=3), count=5)
    assert len(out.paths.lines) == 5
    assert out.paths.values == [float(3 * PATH_ID_STRIDE + k) for k in range(5)]
    assert out.field.values.shape == (square.mesh.n_vertices,)
    assert out.report.figures["paths"] == 5
    for p, f, b in zip(out.paths.lines, out.paths.faces, out.paths.bary, strict=True):
        # barycentric coordinates reproduce the points on their faces
        tri = square.mesh.vertices[square.mesh.faces[f]]
        assert np.allclose(np.einsum("ij,ijk->ik", b, tri), p, atol=1e-12)


@pytest.mark.parametrize("count", [1, 4, 9])
def test_number_of_paths_follows_count(square, count):
    out = toolpaths(square, count=count, tool_width=0.01)
    assert len(out.paths.lines) == count
    iso = out.report.figures["isovalues"]
    assert np.allclose(iso, (np.arange(count) + 0.5) / count, atol=1e-5)
    # each path spans the patch (from side segment to side segment: long paths)
    for p in out.paths.lines:
        assert np.linalg.norm(p[-1] - p[0]) > 0.09


@pytest.mark.parametrize("width, overlap", [(0.02, 0.3), (0.02, 0.5), (0.012, 0.3)])
def test_spacing_and_overlap_follow_params(square, width, overlap):
    out = toolpaths(square, tool_width=width, overlap=overlap, step=0.002)
    lines = out.paths.lines
    spacing = width * (1 - overlap)
    gaps = [_gap(a, b) for a, b in zip(lines[:-1], lines[1:], strict=True)]
    # neighbouring paths overlap by at least the requested fraction of the tool width ...
    assert max(gaps) <= spacing * 1.01
    assert 1 - max(gaps) / width >= overlap - 0.01
    # ... and are not much denser than needed (the fine level stack is 1/240 of the range;
    # the last gap takes the remainder)
    assert min(gaps[:-1]) >= 0.85 * spacing
    # about side / spacing paths; first and last within half a spacing of their sides
    n_expect = int(np.ceil(0.1 / spacing))
    assert n_expect - 1 <= len(lines) <= n_expect + 1
    q = tk.quad_setup(square.mesh.vertices, square.mesh.faces)
    V = square.mesh.vertices
    s0, s2 = V[q.segments[0]], V[q.segments[2]]
    assert _seg_dist(lines[0], s0).max() <= 0.5 * spacing * 1.01
    assert _seg_dist(lines[-1], s2).max() <= 0.5 * spacing * 1.01
    assert out.report.checks["overlap"]["passed"]


def test_denser_overlap_gives_more_paths(square):
    n = [len(toolpaths(square, overlap=o).paths.lines) for o in (0.3, 0.5, 0.7)]
    assert n[0] < n[1] < n[2]


def test_resampling_step(square):
    for step in (0.001, 0.004):
        out = toolpaths(square, count=3, step=step)
        for p in out.paths.lines:
            d = np.linalg.norm(np.diff(p, axis=0), axis=1)
            assert d.max() <= step * 1.0001
            assert d.mean() >= 0.9 * step


def test_direction_alternating_or_constant(square):
    def heads(out):
        return np.array([p[-1] - p[0] for p in out.paths.lines])

    alt = heads(toolpaths(square, count=6, direction="alternating"))
    const = heads(toolpaths(square, count=6, direction="constant"))
    dots_alt = np.einsum("ij,ij->i", alt[:-1], alt[1:])
    dots_const = np.einsum("ij,ij->i", const[:-1], const[1:])
    assert np.all(dots_alt < 0)
    assert np.all(dots_const > 0)


def test_axis_long_short_given_and_corners():
    rect = _rect(0.2, 0.1, n=40)

    def mean_dir(out):
        d = np.array([p[-1] - p[0] for p in out.paths.lines])
        d /= np.linalg.norm(d, axis=1)[:, None]
        return np.abs(d).mean(axis=0)

    long = toolpaths(rect, count=4, axis="long")
    assert mean_dir(long)[0] > 0.95  # along x, the long side
    short = toolpaths(rect, count=4, axis="short")
    assert mean_dir(short)[1] > 0.95
    given = toolpaths(rect, count=4, axis="given", path_direction={0: [0, 1, 0]})
    assert mean_dir(given)[1] > 0.95
    # alternate: even patches long, odd patches short (crossing neighbours)
    odd = _rect(0.2, 0.1, n=40, index=1)
    assert mean_dir(toolpaths(odd, count=4, axis="alternate"))[1] > 0.95
    # given corners: s0 from (0,0) to (0.2,0) gets 0, (0.2,0.1)-(0,0.1) gets 1
    c = [[0, 0, 0], [0.2, 0, 0], [0.2, 0.1, 0], [0, 0.1, 0]]
    out = toolpaths(rect, count=3, corners=c)
    assert mean_dir(out)[0] > 0.95
    ys = [p[:, 1].mean() for p in out.paths.lines]
    assert np.allclose(ys, [0.1 / 6, 0.05, 0.1 * 5 / 6], atol=2e-3)
    assert np.allclose(out.report.figures["cutting_points"], c, atol=1e-12)
    with pytest.raises(NodeError, match="given"):
        toolpaths(rect, axis="given")
    with pytest.raises(NodeError, match="corners"):
        toolpaths(rect, corners=[[0, 0, 0]])


def test_distribution_bends_the_paths(square):
    even = toolpaths(square, count=5, corners=[[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0],
                                                [0, 0.1, 0]])
    bent = toolpaths(square, count=5, distribution=2.5,
                     corners=[[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]])
    ye = np.array([p[:, 1].mean() for p in even.paths.lines])
    yb = np.array([p[:, 1].mean() for p in bent.paths.lines])
    assert np.allclose(ye, (np.arange(5) + 0.5) / 5 * 0.1, atol=2e-3)
    assert np.all(yb[1:-1] > ye[1:-1] + 0.005)  # gamma > 1 packs them towards the 1-side


def test_closed_patch_is_an_error():
    s = make_primitive("sphere", resolution=12, scale=0.1)
    with pytest.raises(NodeError, match="no boundary"):
        toolpaths(_patch(s))


def test_paths_on_relief_patches():
    r = make_primitive("relief", resolution=40)
    d = decompose(r, None, max_tilt=60.0)
    out = toolpaths(d.patches[0], tool_width=0.02)
    rep = out.report.figures
    assert rep["paths"] >= 8 and rep["min_overlap_fraction"] >= 0.3 - 1e-6
    # the paths lie on the surface
    from fabflow.nodes.sculpt.decompose import closest_points
    _, _, dist = closest_points(r.vertices, r.faces, np.vstack(out.paths.lines))
    assert dist.max() < 1e-6
    files = write_value(out.paths, __import__("tempfile").mkdtemp(), "paths")
    assert {f.suffix for f in files} >= {".json", ".ply", ".png"}
