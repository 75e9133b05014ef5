"""mesh.primitive: dimensions, closedness where promised, manifold, clean triangles."""

from __future__ import annotations

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.nodes.mesh.io import mesh_stats
from fabflow.nodes.mesh.nodes import primitive
from fabflow.nodes.mesh.primitives import SHAPES, make_primitive

CLOSED = {"relief", "bust", "mobius", "sphere", "torso", "face", "eye"}
LOOPS = {"stool": 2, "table": 2, "cylinder": 2, "wall": 1, "grid": 1}


def min_angles(m) -> np.ndarray:
    t = m.vertices[m.faces]
    out = []
    for k in range(3):
        u, v = t[:, (k + 1) % 3] - t[:, k], t[:, (k + 2) % 3] - t[:, k]
        c = (u * v).sum(1) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
        out.append(np.degrees(np.arccos(np.clip(c, -1, 1))))
    return np.min(out, axis=0)


def radius_at(m, z, tol=0.01):
    v = m.vertices
    sel = np.abs(v[:, 2] - z) < tol
    return float(np.hypot(v[sel, 0], v[sel, 1]).mean())


@pytest.mark.parametrize("shape", list(SHAPES))
def test_shape_is_clean(shape):
    m = primitive(shape=shape)
    assert 1500 <= m.n_vertices <= 10_000, m.n_vertices
    s = mesh_stats(m.vertices, m.faces)
    assert s["edge_manifold"] and s["vertex_manifold"] and s["winding_consistent"]
    assert s["degenerate_faces"] == 0 and s["duplicate_faces"] == 0
    assert s["unreferenced_vertices"] == 0 and s["components"] == 1
    assert np.percentile(min_angles(m), 5) > 35 and min_angles(m).min() > 25
    if shape in CLOSED:
        assert s["watertight"] and s["volume"] > 0, "closed and outward"
    else:
        assert s["boundary_loops"] == LOOPS[shape]
    assert m.name == shape


def test_stool_dimensions():
    m = primitive(shape="stool")
    lo, hi = m.vertices.min(0), m.vertices.max(0)
    assert np.isclose(lo[2], 0) and np.isclose(hi[2], 0.45)
    top, waist, bottom = radius_at(m, 0.45), radius_at(m, 0.225), radius_at(m, 0.0)
    assert np.isclose(top, 0.2, atol=0.005) and np.isclose(bottom, 0.2, atol=0.005)
    assert np.isclose(waist, 0.12, atol=0.005) and waist < 0.7 * top


def test_table_dimensions():
    m = primitive(shape="table")
    assert np.isclose(m.vertices[:, 2].max(), 0.75) and np.isclose(m.vertices[:, 2].min(), 0)
    r_top = np.hypot(*m.vertices[:, :2].T).max()
    assert 0.4 < r_top < 0.5
    stem, foot = radius_at(m, 0.4), radius_at(m, 0.0)
    assert stem < 0.08 and foot > 3 * stem and r_top > 5 * stem


def test_wall_bust_relief_mobius_dimensions():
    w = primitive(shape="wall")
    lo, hi = w.vertices.min(0), w.vertices.max(0)
    assert np.isclose(lo[2], 0) and np.isclose(hi[2] - lo[2], 1.5)
    assert np.isclose(hi[0] - lo[0], 1.5)
    centre = w.vertices[np.argmin(np.linalg.norm(w.vertices[:, [0, 2]] - [0, 0.75], axis=1))]
    side = w.vertices[np.argmin(np.linalg.norm(w.vertices[:, [0, 2]] - [0, 0.0], axis=1))]
    assert centre[1] < side[1] - 0.05  # the bulge stands out towards -y
    b = primitive(shape="bust")
    assert np.isclose(np.ptp(b.vertices[:, 2]), 0.25, atol=0.01)
    neck = radius_at(b, 0.04)
    head = np.hypot(*b.vertices[b.vertices[:, 2] > 0.12][:, :2].T).max()
    assert neck < 0.6 * head
    nose = b.vertices[:, 1].min()  # the nose sticks out towards -y
    assert nose < b.vertices[:, 1].max() * -1 - 0.01
    r = primitive(shape="relief")
    assert np.isclose(np.ptp(r.vertices[:, 0]), 0.2) and np.isclose(r.vertices[:, 2].min(), 0)
    mo = primitive(shape="mobius")
    assert mesh_stats(mo.vertices, mo.faces)["euler_characteristic"] == 0  # a solid torus


def test_thesis_models_dimensions():
    """The RobotSculptor models: metres, base on z = 0, sized for the UR5 turntable cell
    (the drum's radius is 0.2 m): torso, face mask, eye relief and the Moebius ring."""
    t = primitive(shape="torso")
    lo, hi = t.vertices.min(0), t.vertices.max(0)
    assert np.isclose(lo[2], 0) and np.isclose(hi[2], 0.24)
    assert 0.19 < hi[0] - lo[0] < 0.23 and 0.11 < hi[1] - lo[1] < 0.15  # wide shoulders
    base = t.vertices[t.vertices[:, 2] < 1e-9]
    assert np.hypot(*base[:, :2].T).max() > 0.06  # stands on a flat base
    assert np.hypot(*t.vertices[t.vertices[:, 2] > 0.23][:, :2].T).max() < 0.03  # the neck
    assert np.hypot(*t.vertices[:, :2].T).max() < 0.2  # on the drum
    f = primitive(shape="face")
    lo, hi = f.vertices.min(0), f.vertices.max(0)
    assert np.allclose(hi[:2] - lo[:2], [0.14, 0.19]) and np.isclose(lo[2], 0)
    v = f.vertices
    tip = v[np.argmax(v[:, 2])]
    assert abs(tip[0]) < 0.005 and -0.04 < tip[1] < 0 and 0.045 < tip[2] < 0.06  # nose tip
    e = primitive(shape="eye")
    lo, hi = e.vertices.min(0), e.vertices.max(0)
    assert np.allclose(hi[:2] - lo[:2], [0.12, 0.08]) and np.isclose(lo[2], 0)
    top = e.vertices[e.vertices[:, 2] > 0.0151]

    def height(x, y):
        return top[np.argmin(np.hypot(top[:, 0] - x, top[:, 1] - y)), 2]

    ball, corner = height(0.0, 0.001), height(0.035, 0.001)
    assert ball > corner + 0.004  # the eyeball's cap rises in the opening
    mo = primitive(shape="mobius")
    lo, hi = mo.vertices.min(0), mo.vertices.max(0)
    r = np.hypot(*mo.vertices[:, :2].T)
    assert np.isclose(lo[2], 0) and np.isclose(hi[2], 0.056, atol=1e-3)
    assert 0.14 < r.max() < 0.2 and 0.085 < r.min() < 0.1  # on the drum, a 0.18 m hole
    # Pappus: the section's area (a 0.032 x 0.024 rectangle and a 0.012 m disc) times the
    # centre circle's length (the section is centrally symmetric about the centre line)
    assert np.isclose(mesh_stats(mo.vertices, mo.faces)["volume"],
                      0.12 * 2 * np.pi * (0.032 * 0.024 + np.pi * 0.012 ** 2), rtol=0.02)


def test_sphere_cylinder_grid_exact():
    s = primitive(shape="sphere")
    assert np.allclose(np.linalg.norm(s.vertices, axis=1), 0.5)
    st = mesh_stats(s.vertices, s.faces)
    assert np.isclose(st["volume"], 4 / 3 * np.pi * 0.125, rtol=0.01)
    c = primitive(shape="cylinder")
    assert np.allclose(np.hypot(*c.vertices[:, :2].T), 0.5)
    assert np.isclose(c.vertices[:, 2].min(), 0) and np.isclose(c.vertices[:, 2].max(), 1)
    g = primitive(shape="grid", resolution=10)
    assert g.n_vertices == 121 and g.n_faces == 200
    assert np.isclose(mesh_stats(g.vertices, g.faces)["area"], 1.0)


def test_resolution_and_size():
    a = primitive(shape="stool", resolution=20)
    b = primitive(shape="stool", resolution=60)
    assert a.n_vertices < b.n_vertices
    big = primitive(shape="stool", size=2.0)
    assert np.isclose(big.vertices[:, 2].max(), 0.9)
    with pytest.raises(NodeError, match="unknown shape"):
        primitive(shape="teapot")
    with pytest.raises(ValueError):
        make_primitive("stool", resolution=2)


def test_relief_features():
    r = primitive(shape="relief")
    v = r.vertices
    top = v[v[:, 2] > 0.0199]

    def height(x, y):
        return top[np.argmin(np.hypot(top[:, 0] - x, top[:, 1] - y)), 2]

    # eye hollows (u = +-0.38, v = 0.28 of the half sizes) lie below the brow between them
    eye_l, eye_r = height(-0.038, 0.021), height(0.038, 0.021)
    between = height(-0.019, 0.021)
    assert eye_l < between - 0.003 and eye_r < between - 0.003
    # the nose ridge: a sharp crest on x = 0 (higher than both neighbours by a kink)
    crest, left, right = height(0.0, -0.004), height(-0.01, -0.004), height(0.01, -0.004)
    assert crest > left + 0.004 and crest > right + 0.004
    assert np.isclose(crest - left, crest - right, atol=1e-3)
