"""mesh.load / mesh.save / mesh.info: every bad file gets a specific error or a repair."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh

from fabflow.engine import Context, NodeError, Report
from fabflow.nodes.errors import KernelError
from fabflow.nodes.mesh import io as mio
from fabflow.nodes.mesh.nodes import info, load, save
from fabflow.nodes.types import Mesh

DATA = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "meshes"
if not DATA.is_dir():
    DATA = Path("/work/shared/data/meshes")

QUAD_V = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]]


def write(tmp_path: Path, name: str, text: str | bytes) -> str:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return str(p)


def obj_text(v, faces) -> str:
    lines = [f"v {x} {y} {z}" for x, y, z in v]
    lines += ["f " + " ".join(str(i + 1) for i in f) for f in faces]
    return "\n".join(lines) + "\n"


def ply_ascii(v, faces, element="face") -> str:
    head = ["ply", "format ascii 1.0", f"element vertex {len(v)}", "property float x",
            "property float y", "property float z", f"element {element} {len(faces)}",
            "property list uchar int vertex_indices", "end_header"]
    body = [" ".join(str(c) for c in p) for p in v]
    body += [f"{len(f)} " + " ".join(str(i) for i in f) for f in faces]
    return "\n".join(head + body) + "\n"


def ply_binary(v, faces, element="face", count="uchar") -> bytes:
    head = ("ply\nformat binary_little_endian 1.0\n"
            f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element {element} {len(faces)}\nproperty list {count} int vertex_indices\n"
            "end_header\n").encode()
    body = np.asarray(v, "<f4").tobytes()
    c = "<B" if count == "uchar" else "<i"
    for f in faces:
        body += struct.pack(c, len(f)) + np.asarray(f, "<i4").tobytes()
    return head + body


# --- kernels ----------------------------------------------------------------------------------
def test_decode_tristrips_alternating_winding_and_restart():
    t = mio.decode_tristrips(np.array([0, 1, 2, 3, 4, -1, 5, 6, 7]))
    assert t.tolist() == [[0, 1, 2], [2, 1, 3], [2, 3, 4], [5, 6, 7]]
    # degenerate joins (repeated ids) are dropped
    t = mio.decode_tristrips(np.array([0, 1, 2, 2, 3, 4]))
    assert t.tolist() == [[0, 1, 2], [3, 2, 4]]  # parity kept across the join


def test_triangulate_polygons_keeps_order():
    t = mio.triangulate_polygons([[0, 1, 2, 3], [1, 4, 2], [0, 1]])
    assert t.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2]]


def _signed_areas(V, tris):
    V = np.asarray(V, float)
    return np.array([0.5 * np.cross(V[b] - V[a], V[c] - V[a])[2] for a, b, c in tris])


@pytest.mark.parametrize("rot", range(6))
def test_concave_polygons_stay_inside(rot):
    arrow = np.array([[0, 0, 0], [2, 1, 0], [0.5, 0.5, 0], [1, 2, 0.0]])  # reflex at 2
    t = mio.triangulate_polygons(np.array([np.roll(np.arange(4), rot % 4)]), arrow)
    assert np.all(_signed_areas(arrow, t) > 0) and np.isclose(_signed_areas(arrow, t).sum(), 0.5)
    ell = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0], [1, 2, 0], [0, 2, 0.0]])
    t = mio.triangulate_polygons([np.roll(np.arange(6), rot)], ell)
    assert len(t) == 4 and np.all(_signed_areas(ell, t) > 0)
    assert np.isclose(_signed_areas(ell, t).sum(), 3.0)


def test_quads_split_along_the_shorter_diagonal():
    v = np.array([[0, 0, 0], [3, 0, 0], [3.2, 1, 0], [0.2, 1, 0.0]])
    assert mio.triangulate_polygons(np.array([[0, 1, 2, 3]]), v).tolist() == \
        [[0, 1, 3], [1, 2, 3]]


# --- good files -------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["obj", "ply_ascii", "ply_binary", "off"])
def test_polygons_are_triangulated(tmp_path, fmt):
    faces = [[0, 1, 2, 3], [1, 4, 5, 2]]
    if fmt == "obj":
        p = write(tmp_path, "q.obj", obj_text(QUAD_V, faces))
    elif fmt == "ply_ascii":
        p = write(tmp_path, "q.ply", ply_ascii(QUAD_V, faces))
    elif fmt == "ply_binary":
        p = write(tmp_path, "q.ply", ply_binary(QUAD_V, faces))
    else:
        p = write(tmp_path, "q.off", "OFF\n6 2 0\n" + "\n".join(
            " ".join(map(str, v)) for v in QUAD_V) + "\n4 0 1 2 3\n4 1 4 5 2\n")
    r = mio.load_mesh(p)
    assert r.mesh.n_faces == 4 and r.mesh.n_vertices == 6 and r.warnings == []
    assert np.isclose(trimesh.Trimesh(r.mesh.vertices, r.mesh.faces).area, 2.0)


def test_off_with_face_colours_and_wrapped_records(tmp_path):
    v = "\n".join(" ".join(map(str, p)) for p in QUAD_V)
    p = write(tmp_path, "c.off", f"COFF\n# comment\n6 2 0\n{v}\n"
              "4 0 1 2 3 255 0 0\n3 1 4 2 0 255 0\n")
    assert mio.load_mesh(p).mesh.n_faces == 3
    flat = " ".join(" ".join(map(str, q)) for q in QUAD_V)
    p = write(tmp_path, "w.off", f"OFF 6 2 0\n{flat}\n4 0 1 2 3 3 1 4 2\n")
    assert mio.load_mesh(p).mesh.n_faces == 3
    with pytest.raises(KernelError, match="w2.off.*truncated"):
        mio.load_mesh(write(tmp_path, "w2.off", f"OFF\n6 2 0\n{v}\n4 0 1 2\n"))


def test_binary_ply_mixed_polygon_sizes(tmp_path):
    p = write(tmp_path, "m.ply", ply_binary(QUAD_V, [[0, 1, 2, 3], [1, 4, 2]], count="int"))
    r = mio.load_mesh(p)
    assert r.mesh.n_faces == 3


def test_ply_triangle_strips(tmp_path):
    # a 2 x 1 grid of quads as one strip: 0 1 2 / 3 4 5 (top row)
    v = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0]]
    strip = [[3, 0, 4, 1, 5, 2]]
    r = mio.load_mesh(write(tmp_path, "s.ply", ply_binary(v, strip, element="tristrips",
                                                          count="int")))
    assert r.mesh.n_faces == 4
    n = np.cross(*(r.mesh.vertices[r.mesh.faces[:, 1:]] -
                   r.mesh.vertices[r.mesh.faces[:, :1]]).transpose(1, 0, 2))
    assert np.all(np.sign(n[:, 2]) == np.sign(n[0, 2]))  # one orientation for all
    r2 = mio.load_mesh(write(tmp_path, "s2.ply", ply_ascii(v, [[3, 0, 4, -1, 0, 1, 4, 5, 2]],
                                                          element="tristrips")))
    assert r2.mesh.n_faces == 4  # strips (3 0 4) and (0 1 4 5 2): 1 + 3 triangles


def test_stl_glb_roundtrip_and_scene(tmp_path):
    box = trimesh.creation.box()
    m = Mesh(box.vertices, box.faces)
    for ext in (".stl", ".glb", ".ply", ".obj", ".off"):
        p = save(m, path=str(tmp_path / f"b{ext}"))
        r = mio.load_mesh(p)
        assert r.mesh.n_faces == 12 and r.mesh.n_vertices == 8, ext
        assert mio.mesh_stats(r.mesh.vertices, r.mesh.faces)["watertight"], ext
    # a scene with two parts (transforms applied) is concatenated
    scene = trimesh.Scene()
    scene.add_geometry(box)
    scene.add_geometry(box, transform=trimesh.transformations.translation_matrix([3, 0, 0]))
    scene.export(tmp_path / "two.glb")
    r = mio.load_mesh(str(tmp_path / "two.glb"))
    assert r.mesh.n_faces == 24 and r.mesh.vertices[:, 0].max() > 3.4
    with pytest.raises(NodeError, match="cannot write"):
        save(m, path=str(tmp_path / "b.xyz"))


def test_obj_with_texture_and_missing_material(tmp_path):
    text = ("mtllib missing.mtl\nusemtl skin\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
            "vt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvn 0 0 1\n"
            "f 1/1/1 2/2/1 3/3/1\nf 2/4/1 4/2/1 3/1/1\n")
    r = mio.load_mesh(write(tmp_path, "t.obj", text))
    # vertices are not split at texture seams
    assert r.mesh.n_vertices == 4 and r.mesh.n_faces == 2


# --- bad files --------------------------------------------------------------------------------
def test_empty_and_missing_files(tmp_path):
    with pytest.raises(KernelError, match="empty"):
        mio.load_mesh(write(tmp_path, "e.obj", b""))
    with pytest.raises(KernelError, match="no vertices"):
        mio.load_mesh(write(tmp_path, "c.obj", "# only a comment\n"))
    with pytest.raises(KernelError, match="no faces"):
        mio.load_mesh(write(tmp_path, "p.obj", "v 0 0 0\nv 1 0 0\n"))
    with pytest.raises(KernelError, match="no such file"):
        mio.load_mesh(str(tmp_path / "nothing.ply"))
    with pytest.raises(KernelError, match="truncated"):
        mio.load_mesh(write(tmp_path, "t.ply", ply_binary(QUAD_V, [[0, 1, 2]])[:-5]))
    with pytest.raises(KernelError, match="t.ply"):
        mio.load_mesh(write(tmp_path, "t.ply", ply_binary(QUAD_V, [[0, 1, 2]])[:-5]))


def test_indices_out_of_range_name_the_faces(tmp_path):
    p = write(tmp_path, "o.obj", obj_text(QUAD_V[:4], [[0, 1, 2], [0, 2, 3], [0, 2, 9]]))
    with pytest.raises(KernelError, match=r"faces 2 use vertex indices outside 0\.\.3"):
        mio.load_mesh(p)
    p = write(tmp_path, "o.ply", ply_ascii(QUAD_V[:4], [[0, 1, 2], [-1, 2, 3]]))
    with pytest.raises(KernelError, match="faces 1 "):
        mio.load_mesh(p)


def test_nan_coordinates(tmp_path):
    v = [list(p) for p in QUAD_V]
    v[4] = ["nan", 0, 0]
    p = write(tmp_path, "n.obj", obj_text(v, [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]]))
    r = mio.load_mesh(p)
    assert r.mesh.n_faces == 3 and r.mesh.n_vertices == 5  # face [1, 4, 5] is gone
    assert np.all(np.isfinite(r.mesh.vertices))
    assert any("vertices 4 have NaN" in w for w in r.warnings)
    with pytest.raises(KernelError, match="vertices 4 have NaN"):
        mio.load_mesh(p, repair=False)


def test_degenerate_duplicate_unreferenced_removed_with_warnings(tmp_path):
    v = QUAD_V + [[5, 5, 5], [0.5, 0, 0]]  # 6 unreferenced, 7 on an edge (zero area face)
    faces = [[0, 1, 2], [0, 2, 3], [2, 0, 1], [0, 0, 3], [0, 7, 1], [1, 4, 5]]
    p = write(tmp_path, "d.obj", obj_text(v, faces))
    ctx = Context()
    m = load(path=p, ctx=ctx)
    assert m.n_faces == 3
    text = " | ".join(ctx.warnings)
    assert "removed 2 degenerate faces" in text
    assert "removed 1 duplicate faces" in text
    assert "removed 2 unreferenced vertices" in text
    assert m.n_vertices == 6
    # repair off: kept, but reported
    r = mio.load_mesh(p, repair=False)
    assert r.mesh.n_faces == 6 and len(r.warnings) == 3


def test_resolve_path_is_used(tmp_path):
    p = write(tmp_path, "a.obj", obj_text(QUAD_V[:4], [[0, 1, 2]]))
    ctx = Context(allowed_roots=(str(tmp_path / "elsewhere"),))
    with pytest.raises(NodeError, match="outside the folders"):
        load(path=p, ctx=ctx)
    assert load(path=p, ctx=Context(allowed_roots=(str(tmp_path),))).n_faces == 1


# --- info -------------------------------------------------------------------------------------
def test_info_on_known_meshes():
    box = trimesh.creation.box()
    rep = info(Mesh(box.vertices, box.faces), require_watertight=True)
    assert isinstance(rep, Report) and rep.passed
    f = rep.figures
    assert f["n_vertices"] == 8 and f["n_faces"] == 12 and f["components"] == 1
    assert f["watertight"] and f["boundary_loops"] == 0 and np.isclose(f["area"], 6.0)
    assert np.isclose(f["volume"], 1.0) and f["euler_characteristic"] == 2
    # flat annulus (quads between two circles): open, 2 boundary loops, 1 component
    n = 24
    t = 2 * np.pi * np.arange(n) / n
    v = np.vstack([np.column_stack([np.cos(t), np.sin(t), 0 * t]),
                   np.column_stack([2 * np.cos(t), 2 * np.sin(t), 0 * t])])
    i = np.arange(n)
    j = (i + 1) % n
    faces = np.vstack([np.column_stack([i, i + n, j + n]), np.column_stack([i, j + n, j])])
    rep = info(Mesh(v, faces), require_watertight=True)
    f = rep.figures
    assert f["boundary_loops"] == 2 and not f["watertight"] and f["components"] == 1
    assert f["euler_characteristic"] == 0 and f["volume"] is None
    assert not rep.checks["watertight"]["passed"] and rep.checks["edge_manifold"]["passed"]


def test_info_non_manifold():
    # two triangles sharing only a vertex: vertex non-manifold, edge manifold
    v = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]]
    rep = info(Mesh(v, [[0, 1, 2], [0, 3, 4]]))
    assert rep.figures["non_manifold_vertices"] == 1 and rep.figures["edge_manifold"]
    assert not rep.checks["vertex_manifold"]["passed"] and rep.figures["components"] == 1
    # three triangles on one edge: edge non-manifold
    v = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]]
    rep = info(Mesh(v, [[0, 1, 2], [1, 0, 3], [0, 1, 4]]))
    assert rep.figures["non_manifold_edges"] == 1 and not rep.passed
    # a duplicate face, a degenerate face and an unreferenced vertex are counted
    v = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [9, 9, 9]]
    rep = info(Mesh(v, [[0, 1, 2], [2, 1, 0], [0, 1, 3]]))
    f = rep.figures
    assert f["duplicate_faces"] == 1 and f["degenerate_faces"] == 1
    assert f["unreferenced_vertices"] == 1


# --- real meshes ------------------------------------------------------------------------------
REAL = ["stanford-bunny.obj", "spot.obj", "fandisk.obj", "nefertiti.obj", "igea.ply",
        "cheburashka.obj", "suzanne.obj"]


@pytest.mark.parametrize("name", REAL)
def test_real_meshes_load(name):
    path = DATA / name
    if not path.exists():
        pytest.skip(f"{path} not available")
    r = mio.load_mesh(str(path))
    m = r.mesh
    assert m.n_faces > 900 and np.all(np.isfinite(m.vertices))
    s = mio.mesh_stats(m.vertices, m.faces)
    assert s["degenerate_faces"] == 0 and s["duplicate_faces"] == 0
    assert s["unreferenced_vertices"] == 0
    if name in ("spot.obj", "fandisk.obj", "igea.ply", "cheburashka.obj"):
        assert s["watertight"] and s["winding_consistent"] and s["volume"] > 0
    if name == "spot.obj":
        assert m.n_vertices == 2930  # not split at the texture seams
    if name == "igea.ply":
        assert m.n_vertices == 134345 and m.n_faces > 260_000
    if name == "stanford-bunny.obj":
        assert s["boundary_loops"] >= 1


def test_textured_glb_loads_without_pil(tmp_path):
    """Materials are skipped: a textured GLB loads even when PIL cannot be imported."""
    import subprocess
    import sys

    pil = pytest.importorskip("PIL.Image")
    box = trimesh.creation.box()
    img = pil.fromarray((np.random.rand(8, 8, 3) * 255).astype(np.uint8))
    box.visual = trimesh.visual.TextureVisuals(uv=np.random.rand(8, 2), image=img)
    box.export(tmp_path / "tex.glb")
    code = (
        "import sys; sys.modules['PIL'] = None; sys.modules['PIL.Image'] = None\n"
        "from fabflow.nodes.mesh.io import load_mesh\n"
        f"r = load_mesh({str(tmp_path / 'tex.glb')!r})\n"
        "print(r.mesh.n_vertices, r.mesh.n_faces)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["8", "12"]


def test_obj_indentation_vertex_colours_negative_indices(tmp_path):
    text = "  v 0 0 0\n\tv 1 0 0\nv 0 1 0 0.5 0.5 0.5\n # c\n  f -3 -2 -1\n\n"
    r = mio.load_mesh(write(tmp_path, "w.obj", text))
    assert r.mesh.faces.tolist() == [[0, 1, 2]] and r.mesh.n_vertices == 3
    with pytest.raises(KernelError, match="lines \\[2\\]"):
        mio.load_mesh(write(tmp_path, "bad.obj", "v 0 0 0\nv 1 x 0\nf 1 2 1\n"))
