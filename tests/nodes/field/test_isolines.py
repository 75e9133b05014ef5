"""Isolines: exact lengths and counts on a plane and a cylinder, connectivity and order,
isovalues exactly at vertices, orientation, and a peer check against potpourri3d."""

from __future__ import annotations

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.nodes.field import isolines as ik
from fabflow.nodes.field.nodes import isolines
from fabflow.nodes.types import Mesh, Polylines, ScalarField
from tests.nodes.field._field_meshes import flat_grid


def open_cylinder(r=0.3, H=1.0, sections=40, rings=21, twist=0.0):
    t = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    z = np.linspace(0, H, rings)
    ang = t[None, :] + twist * np.arange(rings)[:, None]
    V = np.stack([(r * np.cos(ang)).ravel(), (r * np.sin(ang)).ravel(),
                  np.repeat(z, sections)], axis=1)
    idx = np.arange(rings * sections).reshape(rings, sections)
    a = idx[:-1, :].ravel()
    b = idx[:-1, np.r_[1:sections, 0]].ravel()
    c = idx[1:, np.r_[1:sections, 0]].ravel()
    d = idx[1:, :].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return V, F


def check_on_mesh(V, F, lines):
    """Every point is reproduced by its face/bary, and each segment lies in one face: point
    i+1 has valid barycentric coordinates in faces[i] (consecutive points share that face)."""
    for ln in lines:
        P = np.einsum("kc,kcd->kd", ln.bary, V[F[ln.faces]])
        assert np.abs(P - ln.points).max() < 1e-12
        assert np.allclose(ln.bary.sum(axis=1), 1.0) and ln.bary.min() > -1e-12
        nxt = np.roll(ln.points, -1, axis=0)
        segs = range(len(ln.points) if ln.closed else len(ln.points) - 1)
        for i in segs:
            tri = V[F[ln.faces[i]]]
            bc = _bary_of(tri, nxt[i])
            assert bc.min() > -1e-9, (i, bc)
            assert np.linalg.norm(bc @ tri - nxt[i]) < 1e-9
        # no zero-length pieces
        d = np.linalg.norm(np.diff(np.vstack([ln.points, ln.points[:1]]) if ln.closed
                                   else ln.points, axis=0), axis=1)
        assert d.min() > 1e-12


def _bary_of(tri, p):
    a, b, c = tri
    T = np.stack([b - a, c - a], axis=1)
    uv, *_ = np.linalg.lstsq(T, p - a, rcond=None)
    return np.array([1 - uv.sum(), uv[0], uv[1]])


def test_plane_straight_lines_exact_length():
    V, F = flat_grid()
    f = V[:, 0]
    levels = [0.1, 0.37, 0.5, 0.91, 1.2]
    lines = ik.scalar_isolines(V, F, f, levels)
    assert len(lines) == len(levels)
    assert sorted(ln.value for ln in lines) == levels
    for ln in lines:
        assert not ln.closed
        assert np.abs(ln.points[:, 0] - ln.value).max() < 1e-12  # f = x is linear: exact
        assert ln.length == pytest.approx(1.0, abs=1e-12)  # straight, across the height
    check_on_mesh(V, F, lines)


def test_cylinder_circles():
    r, N = 0.3, 40
    V, F = open_cylinder(r, sections=N, twist=0.37)  # twisted rings: levels between vertices
    lines = ik.scalar_isolines(V, F, V[:, 2], [0.123, 0.5 + 1e-3, 0.871])
    assert len(lines) == 3 and all(ln.closed for ln in lines)
    for ln in lines:
        rad = np.linalg.norm(ln.points[:, :2], axis=1)
        assert rad.max() <= r + 1e-12
        # points on edges of the inscribed polygons: the length lies between that of the
        # inscribed N-gon reduced by the chord sag and 2πr; within 0.5% of 2πr
        assert ln.length == pytest.approx(2 * np.pi * r, rel=5e-3)
        assert ln.length < 2 * np.pi * r
    check_on_mesh(V, F, lines)


def test_isovalue_exactly_at_vertices():
    # unjittered grid: every level is a column of vertices
    V, F = flat_grid(jitter=0.0)
    xs = np.unique(V[:, 0])
    lines = ik.scalar_isolines(V, F, V[:, 0], xs[1:-1])
    assert len(lines) == len(xs) - 2
    for ln in lines:
        assert len(ln.points) == 11  # exactly the vertices of the column, no duplicates
        assert ln.length == pytest.approx(1.0, abs=1e-12)
    check_on_mesh(V, F, lines)
    # the level of the boundary column x = 0 (the minimum): f >= c everywhere, no line
    assert ik.scalar_isolines(V, F, V[:, 0], [xs[0]]) == []
    # cylinder with the level exactly on a ring of vertices: one closed N-gon
    r, N = 0.3, 40
    V, F = open_cylinder(r, sections=N)
    z = np.unique(V[:, 2])
    lines = ik.scalar_isolines(V, F, V[:, 2], [z[7]])
    assert len(lines) == 1 and lines[0].closed and len(lines[0].points) == N
    assert lines[0].length == pytest.approx(2 * N * r * np.sin(np.pi / N), rel=1e-12)
    check_on_mesh(V, F, lines)
    # a level equal to an isolated maximum at one vertex collapses to a point: dropped
    V, F = flat_grid(jitter=0.0)
    f = np.zeros(len(V))
    f[60] = 1.0
    assert ik.scalar_isolines(V, F, f, [1.0]) == []
    assert len(ik.scalar_isolines(V, F, f, [0.5])) == 1


def test_orientation_higher_on_the_left():
    V, F = flat_grid()
    for ln in ik.scalar_isolines(V, F, V[:, 0], [0.3, 0.8]):
        d = ln.points[-1] - ln.points[0]
        assert d[1] < 0  # f = x grows to +x, which is the left of a line running along -y
    V, F = open_cylinder()
    for ln in ik.scalar_isolines(V, F, V[:, 2], [0.4]):
        p = ln.points
        # normals point outward, f grows upward: n × d = +z means counter-clockwise seen
        # from above (at (r, 0, 0): x × y = z)
        area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
        assert area > 0


def test_peer_potpourri3d_crossing_counts():
    pp3d = pytest.importorskip("potpourri3d")
    import trimesh

    s = trimesh.creation.icosphere(3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces, np.int64)
    f = V[:, 2] + 0.3 * np.sin(3 * V[:, 0]) * V[:, 1]
    for c in (-0.41, 0.05, 0.33):
        mine = ik.scalar_isolines(V, F, f, [c])
        peer = pp3d.MeshMarchingTrianglesSolver(V, F).marching_triangles(f, c)
        assert len(mine) == len(peer)
        assert sorted(len(ln.points) for ln in mine) == sorted(
            len(p) - (1 if p[0][0] == p[-1][0] else 0) for p in peer)
        check_on_mesh(V, F, mine)


def test_levels_and_node():
    V, F = flat_grid()
    mesh = Mesh(V, F)
    fld = ScalarField(V[:, 0], "vertex", mesh)
    assert np.allclose(ik.levels_for(V[:, 0], count=3), [1.3 / 4, 1.3 / 2, 3 * 1.3 / 4])
    assert np.allclose(ik.levels_for(V[:, 0], spacing=0.5), [0.0, 0.5, 1.0])
    pl = isolines(fld, count=4)
    assert isinstance(pl, Polylines) and len(pl) == 4
    assert len(pl.faces) == 4 and all(len(b) == len(p) for b, p in zip(pl.bary, pl.lines,
                                                                        strict=True))
    assert np.allclose(sorted(pl.values), ik.levels_for(V[:, 0], count=4))
    assert len(isolines(fld, values=[0.2, 0.4])) == 2
    assert len(isolines(fld, spacing=0.25, offset=0.1)) == 5  # 0.1, 0.35, ..., 1.1
    assert len(isolines(fld)) == 10
    with pytest.raises(NodeError, match="exactly one"):
        isolines()
    with pytest.raises(NodeError, match="per-vertex"):
        isolines(ScalarField(np.ones(len(F)), "face", mesh))
    with pytest.raises(NodeError, match="no mesh"):
        isolines(ScalarField(V[:, 0], "vertex"))
    with pytest.raises(NodeError, match="no faces"):
        isolines(ScalarField(V[:, 0], "vertex"), mesh=Mesh(V, np.zeros((0, 3), int)))
    with pytest.raises(NodeError, match="spacing"):
        isolines(fld, spacing=-1.0)


def test_stripe_isolines_with_several_crossings_per_edge():
    # a phase that winds several times along each edge of a coarse mesh: crossings must still
    # be stitched across edges into straight lines x = k/ν
    V, F = flat_grid(6, 5, jitter=0.2)
    nu = 7.0
    alpha = 2 * np.pi * nu * V[:, 0][F]
    lines = ik.stripe_isolines(V, F, alpha)
    xs = np.sort([ln.points[:, 0].mean() for ln in lines])
    k = np.arange(1, int(np.floor(1.3 * nu)) + 1)
    assert np.allclose(xs, k / nu, atol=1e-12)
    for ln in lines:
        assert ln.length == pytest.approx(1.0, abs=1e-12)
    check_on_mesh(V, F, lines)
