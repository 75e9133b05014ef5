"""Broken mesh files and arrays: repaired with a warning that says what and where, or refused
with a message that says why, before any kernel sees them (our own malformed files)."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest
import trimesh

from fabflow.engine.graph import parse_graph
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine
from fabflow.engine.types import read_value
from fabflow.nodes.errors import KernelError
from fabflow.nodes.geometry.checks import check_mesh, mesh_problem
from fabflow.nodes.mesh import io as mio
from fabflow.nodes.types import Mesh

TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TET_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def ply(V: np.ndarray, F) -> str:
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(V)}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {len(F)}\n"
            "property list uchar int vertex_indices\nend_header\n")
    return head + "".join(f"{x} {y} {z}\n" for x, y, z in V) + \
        "".join(f"3 {a} {b} {c}\n" for a, b, c in F)


def test_reading_a_ply_with_nan_vertices_passes_the_warnings_on(tmp_path):
    V = np.vstack([TET_V, [[np.nan, 0, 0], [0, np.inf, 0]]])
    F = np.vstack([TET_F, [[0, 1, 4], [1, 2, 5], [4, 5, 0]]])
    p = tmp_path / "nan.ply"
    p.write_text(ply(V, F))
    got: list[str] = []
    m = read_value(p, "Mesh", warn=got.append)
    assert got == ["nan.ply: vertices 4, 5 have NaN/inf coordinates; dropped the 3 faces that "
                   "use them", "nan.ply: removed 2 unreferenced vertices"]
    assert m.n_vertices == 4 and m.n_faces == 4 and np.isfinite(m.vertices).all()
    with pytest.warns(mio.MeshRepaired, match="vertices 4, 5 have NaN"):  # no callback
        read_value(p, "Mesh")


def test_degenerate_obj_faces_are_removed_and_counted(tmp_path):
    p = tmp_path / "deg.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nv 2 0 0\n"
                 "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\nf 1 2 5\nf 1 1 2\n")
    got: list[str] = []
    m = read_value(p, "Mesh", warn=got.append)
    assert got == ["deg.obj: removed 2 degenerate faces (repeated vertex or zero area)",
                   "deg.obj: removed 1 unreferenced vertices"]
    assert m.n_faces == 4


def test_a_truncated_binary_stl_says_it_is_truncated(tmp_path):
    full = tmp_path / "full.stl"
    trimesh.creation.icosphere(1).export(full)
    data = full.read_bytes()
    assert len(data) == 84 + 50 * 80
    cut = tmp_path / "cut.stl"
    cut.write_bytes(data[:84 + 50 * 30 + 17])
    with pytest.raises(KernelError) as ei:
        mio.load_mesh(str(cut))
    assert str(ei.value) == (f"{cut}: the binary STL is truncated: it declares 80 triangles but "
                             "holds bytes for 30 (1601 bytes, 4084 expected). Export or copy "
                             "the file again; it was cut off.")
    short = tmp_path / "short.stl"
    short.write_bytes(data[:40])
    with pytest.raises(KernelError, match="the file is truncated: 40 bytes, shorter than the "
                                          "84-byte header of a binary STL"):
        mio.load_mesh(str(short))
    assert mio.load_mesh(str(full)).mesh.n_faces == 80  # the whole file still reads
    ascii_stl = tmp_path / "a.stl"
    trimesh.creation.box().export(ascii_stl, file_type="stl_ascii")
    assert mio.load_mesh(str(ascii_stl)).mesh.n_faces == 12


def test_the_shared_mesh_check():
    assert mesh_problem(TET_V, TET_F) is None
    V = TET_V.copy()
    V[[1, 3], 2] = np.nan
    assert mesh_problem(V, TET_F, "surface") == (
        "surface: 2 vertices with NaN or infinite coordinates (vertices 1, 3); fix or remove "
        "them (mesh.load repairs files with repair on)")
    F = TET_F.copy()
    F[2, 1] = 4
    F[3, 0] = -1
    with pytest.raises(KernelError, match=r"^mesh: 2 faces use vertex indices outside 0\.\.3 "
                                          r"\(faces 2, 3\)$"):
        check_mesh(TET_V, F)
    assert "1 face uses" in mesh_problem(TET_V, TET_F[:1] + [0, 0, 7])
    assert mesh_problem(TET_V, np.zeros((0, 3), int), need_faces=True) == \
        "mesh: the mesh has no faces"
    assert Mesh(V, TET_F).problem() is not None and Mesh(TET_V, TET_F).problem() is None


def test_no_node_gets_a_mesh_with_nan_coordinates():
    """However a mesh arrives (here: as a run input, as from a client), the engine refuses it
    before the node runs, with the check's message."""
    import fabflow.nodes.mesh.nodes as mesh_nodes

    reg = Registry()
    reg.add_module(mesh_nodes)
    g = parse_graph(textwrap.dedent("""
        inputs:
          surface: {type: Mesh}
        nodes:
          info: {type: mesh.info, in: {mesh: $surface}}
        outputs: {info: info}
    """), registry=reg)
    V = TET_V.copy()
    V[2] = [np.nan, 0, 0]
    r = Engine(registry=reg).run(g, inputs={"surface": Mesh(V, TET_F)}, executor="serial")
    assert not r.ok
    assert r.status["info"].error == ("mesh: 1 vertex with NaN or infinite coordinates "
                                      "(vertices 2); fix or remove them (mesh.load repairs "
                                      "files with repair on)")
    r = Engine(registry=reg).run(g, inputs={"surface": Mesh(TET_V, TET_F)}, executor="serial")
    assert r.ok
