"""Pictures: PNG files are real 1000x800 PNGs, PLY files load back in trimesh."""

from __future__ import annotations

import struct

import numpy as np
import pytest
import trimesh

from fabflow.engine.types import write_value
from fabflow.nodes.types import Mesh, Polylines, ScalarField, VectorField
from fabflow.nodes.viz import render

PNG_SIG = b"\x89PNG\r\n\x1a\n"


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIG, f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def check_png(path) -> None:
    assert path.exists() and path.stat().st_size > 2000
    assert png_size(path) == (1000, 800)


@pytest.fixture(scope="module")
def sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=2)


def test_mesh_png_shaded(tmp_path, sphere):
    p = render.mesh_png(tmp_path / "a.png", sphere.vertices, sphere.faces, title="sphere")
    check_png(p)


def test_mesh_png_values_lines_arrows_points(tmp_path, sphere):
    v, f = sphere.vertices, sphere.faces
    p = render.mesh_png(
        tmp_path / "b.png", v, f, vertex_values=v[:, 2], cmap="magma",
        lines=[v[:20], np.zeros((0, 3)), v[20:21]], line_colors=[0.0, 1.0, 2.0],
        arrows=(v, np.cross(v, [0, 0, 1])), points=v[:5], view=(10, 30))
    check_png(p)
    check_png(render.mesh_png(tmp_path / "c.png", v, f, face_values=np.arange(len(f)),
                              clim=(0, 10)))
    check_png(render.mesh_png(tmp_path / "d.png", v, f, face_colors=np.random.rand(len(f), 3)))
    check_png(render.mesh_png(tmp_path / "e.png", v, f, face_colors="red"))


def test_mesh_png_degenerate_inputs(tmp_path, sphere):
    v, f = sphere.vertices, sphere.faces
    # constant values, NaN values, empty lines, empty mesh, zero arrows, flat mesh
    check_png(render.mesh_png(tmp_path / "1.png", v, f, vertex_values=np.ones(len(v))))
    vals = v[:, 0].copy()
    vals[:10] = np.nan
    check_png(render.mesh_png(tmp_path / "2.png", v, f, vertex_values=vals))
    check_png(render.mesh_png(tmp_path / "3.png", v, f, lines=[]))
    check_png(render.mesh_png(tmp_path / "4.png", np.zeros((0, 3)), np.zeros((0, 3), int)))
    check_png(render.mesh_png(tmp_path / "5.png", v, f, arrows=(v, np.zeros_like(v))))
    flat = trimesh.creation.box().vertices * [1, 1, 0]
    check_png(render.mesh_png(tmp_path / "6.png", flat, trimesh.creation.box().faces))
    check_png(render.mesh_png(tmp_path / "7.png", v, f, vertex_values=np.full(len(v), np.nan)))
    check_png(render.mesh_png(tmp_path / "8.png", np.zeros((0, 3)), [],
                              lines=[np.array([[0, 0, 0], [1, 1, 1.0]])]))


def test_mesh_png_many_faces(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=6)  # 82k faces
    n = len(m.vertices)
    arrows = (m.vertices, np.tile([1.0, 0, 0], (n, 1)))
    check_png(render.mesh_png(tmp_path / "big.png", m.vertices, m.faces,
                              vertex_values=m.vertices[:, 0], arrows=arrows,
                              lines=[m.vertices[:40000]]))


def test_colored_ply_loads_back(tmp_path, sphere):
    p = render.colored_ply(tmp_path / "c.ply", sphere.vertices, sphere.faces,
                           sphere.vertices[:, 1])
    assert p.read_bytes().startswith(b"ply\nformat binary_little_endian")
    m = trimesh.load(p, process=False)
    assert len(m.vertices) == len(sphere.vertices) and len(m.faces) == len(sphere.faces)
    colors = m.visual.vertex_colors
    assert colors.shape == (len(sphere.vertices), 4)
    assert len(np.unique(colors[:, :3], axis=0)) > 10


def test_lines_ply_loads_back(tmp_path):
    lines = [np.random.rand(5, 3), np.random.rand(3, 3), np.zeros((0, 3))]
    p = render.lines_ply(tmp_path / "l.ply", lines, closed=[False, True, False])
    text = p.read_text()
    assert "element vertex 8" in text and "element edge 7" in text
    path = trimesh.load(p)
    assert len(path.vertices) == 8
    empty = render.lines_ply(tmp_path / "e.ply", [])
    assert "element vertex 0" in empty.read_text()


def test_field_pictures(tmp_path, sphere):
    mesh = Mesh(sphere.vertices, sphere.faces)
    nv, nf = mesh.n_vertices, mesh.n_faces
    files = render.field_pictures(ScalarField(mesh.vertices[:, 2], "vertex", mesh),
                                  tmp_path / "sv")
    assert [f.name for f in files] == ["sv.png", "sv.ply"]
    check_png(files[0])
    assert len(trimesh.load(files[1], process=False).vertices) == nv
    files = render.field_pictures(ScalarField(np.arange(nf, dtype=float), "face", mesh),
                                  tmp_path / "sf")
    check_png(files[0])
    assert len(trimesh.load(files[1], process=False).faces) == nf
    files = render.field_pictures(ScalarField(np.random.rand(nf, 3), "corner", mesh),
                                  tmp_path / "sc")
    assert len(files) == 2
    files = render.field_pictures(
        VectorField(np.cross(mesh.vertices, [0, 0, 1]), "vertex", mesh), tmp_path / "vv")
    check_png(files[0])
    files = render.field_pictures(
        VectorField(np.tile([0, 0, 1.0], (nf, 1)), "face", mesh), tmp_path / "vf")
    check_png(files[0])
    # no mesh, or values that do not fit: nothing, and no crash
    assert render.field_pictures(ScalarField(np.ones(3)), tmp_path / "x") == []
    assert render.field_pictures(ScalarField(np.ones(3), "vertex", mesh), tmp_path / "y") == []


def test_polyline_files(tmp_path, sphere):
    mesh = Mesh(sphere.vertices, sphere.faces)
    pl = Polylines([sphere.vertices[:10], sphere.vertices[10:14]], [False, True],
                   values=[0.0, 1.0], mesh=mesh)
    files = render.polyline_files(pl, tmp_path / "pl")
    assert [f.name for f in files] == ["pl.ply", "pl.png"]
    check_png(files[1])
    assert len(trimesh.load(files[0]).vertices) == 14
    files = render.polyline_files(Polylines([], []), tmp_path / "empty")
    assert files[0].exists()


def test_codecs_write_pictures(tmp_path, sphere):
    mesh = Mesh(sphere.vertices, sphere.faces)
    files = write_value(ScalarField(mesh.vertices[:, 0], "vertex", mesh, "x"), tmp_path, "f")
    assert {f.suffix for f in files} == {".npz", ".png", ".ply"}
    files = write_value(Polylines([sphere.vertices[:10]], [False]), tmp_path, "p")
    assert {f.suffix for f in files} == {".json", ".ply", ".png"}


def test_far_side_lines_and_arrows_are_hidden(tmp_path, sphere):
    """Lines/arrows are depth-sorted with the faces: the sphere hides its far side."""
    from matplotlib.image import imread

    v, f = sphere.vertices, sphere.faces
    eye = render._view_dir(*render.DEFAULT_VIEW)
    t = np.linspace(0, 2 * np.pi, 200)
    a = np.cross(eye, [0, 0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(eye, a)
    # circles of radius 0.6 on the sphere, centred on the near and the far pole of the view
    ring = 0.6 * (np.outer(np.cos(t), a) + np.outer(np.sin(t), b))
    near = ring + np.sqrt(1 - 0.36) * eye
    far = ring - np.sqrt(1 - 0.36) * eye
    plain = imread(render.mesh_png(tmp_path / "plain.png", v, f))
    with_far = imread(render.mesh_png(tmp_path / "far.png", v, f, lines=[far],
                                      line_colors="red"))
    with_near = imread(render.mesh_png(tmp_path / "near.png", v, f, lines=[near],
                                       line_colors="red"))
    changed_far = np.mean(np.any(np.abs(with_far - plain) > 0.1, axis=2))
    changed_near = np.mean(np.any(np.abs(with_near - plain) > 0.1, axis=2))
    assert changed_near > 0.002 and changed_far < 0.1 * changed_near


@pytest.mark.parametrize("name", ["$\\frac$", "a\x06b\x13\U0003f6ae\x98", "n" * 5000,
                                  "σ₁ ≤ 0.5 f_y"])
def test_names_no_font_draws_or_mathtext_still_render(tmp_path, sphere, name):
    """A field's name goes into the picture's title: mathtext ('$'), control and unassigned
    characters, and very long names render as plain text, without a missing-glyph warning."""
    import warnings

    mesh = Mesh(sphere.vertices, sphere.faces)
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="Glyph")
        files = render.field_pictures(ScalarField(mesh.vertices[:, 2], "vertex", mesh, name=name),
                                      tmp_path / "f")
    check_png(files[0])
    label = render.plain_label(name)
    assert len(label) <= 120 and label.isprintable()
    if name.isprintable() and len(name) <= 120:
        assert label == name
