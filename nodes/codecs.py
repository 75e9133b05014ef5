"""File codecs, pictures and example values of the shared geometric types (:mod:`.types`).

Registered with :func:`fabflow.engine.types.register_codec` (and ``register_picture``,
``register_example``) when :mod:`fabflow.nodes` is imported. Every codec is lossless:
``read(write(v))`` gives a value equal to ``v`` (the round-trip test checks it).

* ``Mesh``: binary PLY with double coordinates and the name in a ``comment fabflow-name`` line.
* ``ScalarField`` / ``VectorField``: ``.npz`` with values, location, name and the mesh; a PNG and
  a vertex-coloured PLY beside it when the field knows its mesh.
* ``Polylines``: JSON (lines, flags, faces, barycentric coordinates, values, name, mesh); PLY
  and PNG pictures beside it.
* ``Patch``: the sub-mesh as PLY plus a JSON of the maps and attributes.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from fabflow.engine.types import register_codec, register_example, register_picture
from fabflow.nodes.mesh.io import MeshRepaired, load_mesh
from fabflow.nodes.types import Mesh, Patch, Polylines, ScalarField, VectorField

__all__ = ["write_mesh", "read_mesh", "mesh_arrays", "mesh_from_arrays", "text_array",
           "array_text"]

_NAME_TAG = "comment fabflow-name "


def text_array(s: str) -> np.ndarray:
    """A string as UTF-8 bytes for an ``.npz`` (numpy's own strings drop trailing NULs)."""
    return np.frombuffer(s.encode(), dtype=np.uint8)


def array_text(a: Any) -> str:
    """Inverse of :func:`text_array`."""
    return np.asarray(a, dtype=np.uint8).tobytes().decode()


# -- Mesh ---------------------------------------------------------------------------------------
def write_mesh(mesh: Mesh, path: Path) -> list[Path]:
    """Binary little-endian PLY with float64 vertices, int32 faces and the mesh name."""
    path = Path(path)
    V = np.ascontiguousarray(mesh.vertices, dtype="<f8")
    F = np.asarray(mesh.faces)
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"{_NAME_TAG}{json.dumps(mesh.name)}\n"
        f"element vertex {len(V)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    faces = np.empty(len(F), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    faces["n"] = 3
    faces["idx"] = F
    with open(path, "wb") as fh:
        fh.write(header.encode())
        fh.write(V.tobytes())
        fh.write(faces.tobytes())
    return [path]


def _ply_name(path: Path) -> str | None:
    with open(path, "rb") as fh:
        for raw in fh:
            line = raw.decode("utf-8", errors="replace").rstrip("\r\n")
            if line.startswith(_NAME_TAG):
                return str(json.loads(line[len(_NAME_TAG):]))
            if line == "end_header":
                return None
    return None


def read_mesh(path: Path) -> Mesh:
    """A mesh file (any format :func:`~fabflow.nodes.mesh.io.load_mesh` reads, checked and
    repaired); the name written by :func:`write_mesh`, else the file's stem."""
    result = load_mesh(str(path))
    for w in result.warnings:  # what was repaired: the reader's caller shows it
        warnings.warn(w, MeshRepaired, stacklevel=2)
    mesh = result.mesh
    name = _ply_name(Path(path)) if Path(path).suffix.lower() == ".ply" else None
    return mesh if name is None else Mesh(mesh.vertices, mesh.faces, name)


def mesh_arrays(mesh: Mesh | None, prefix: str = "mesh_") -> dict[str, np.ndarray]:
    """A mesh as ``{prefix}vertices/faces/name`` arrays for an ``.npz`` (nothing for None)."""
    if mesh is None:
        return {}
    return {prefix + "vertices": np.asarray(mesh.vertices),
            prefix + "faces": np.asarray(mesh.faces), prefix + "name": text_array(mesh.name)}


def mesh_from_arrays(d: Any, prefix: str = "mesh_") -> Mesh | None:
    """Inverse of :func:`mesh_arrays` on a loaded ``.npz``."""
    if prefix + "vertices" not in d:
        return None
    return Mesh(np.asarray(d[prefix + "vertices"]), np.asarray(d[prefix + "faces"]),
                array_text(d[prefix + "name"]))


# -- fields -------------------------------------------------------------------------------------
def _write_field(field: ScalarField | VectorField, path: Path) -> list[Path]:
    np.savez(path, values=np.asarray(field.values), location=text_array(field.location),
             name=text_array(field.name), **mesh_arrays(field.mesh))
    return [Path(path)]


def _field_reader(cls: type) -> Any:
    def read(path: Path) -> ScalarField | VectorField:
        with np.load(path, allow_pickle=False) as d:
            return cls(np.array(d["values"]), array_text(d["location"]), mesh_from_arrays(d),
                       array_text(d["name"]))

    return read


def _field_pictures(field: ScalarField | VectorField, stem: Path) -> list[Path]:
    """PNG (and vertex-coloured PLY) of a field that knows its mesh; nothing otherwise."""
    if field.mesh is None:
        return []
    from fabflow.nodes.viz import render  # matplotlib only when drawing: mesh.io stays light

    return render.field_pictures(field, stem)


# -- polylines ----------------------------------------------------------------------------------
def _write_polylines(pl: Polylines, path: Path) -> list[Path]:
    m = pl.mesh
    data = {
        "lines": [np.asarray(p).tolist() for p in pl.lines],
        "closed": [bool(c) for c in pl.closed],
        "values": None if pl.values is None else [float(v) for v in pl.values],
        "faces": None if pl.faces is None else [np.asarray(f).tolist() for f in pl.faces],
        "bary": None if pl.bary is None else [np.asarray(b).tolist() for b in pl.bary],
        "name": pl.name,
        "mesh": None if m is None else {"vertices": m.vertices.tolist(),
                                        "faces": m.faces.tolist(), "name": m.name},
    }
    Path(path).write_text(json.dumps(data))
    return [Path(path)]


def _read_polylines(path: Path) -> Polylines:
    d = json.loads(Path(path).read_text())
    lines = [np.asarray(p, dtype=float).reshape(-1, 3) for p in d["lines"]]
    faces = None if d.get("faces") is None else [np.asarray(f, np.int64) for f in d["faces"]]
    bary = None if d.get("bary") is None else \
        [np.asarray(b, float).reshape(-1, 3) for b in d["bary"]]
    m = d.get("mesh")
    mesh = None if m is None else Mesh(np.asarray(m["vertices"], float).reshape(-1, 3),
                                       np.asarray(m["faces"], np.int64), m.get("name", ""))
    return Polylines(lines, d.get("closed", [False] * len(lines)), faces, bary, d.get("values"),
                     mesh, d.get("name", ""))


def _polyline_pictures(pl: Polylines, stem: Path) -> list[Path]:
    from fabflow.nodes.viz import render

    return render.polyline_files(pl, stem)


# -- patches ------------------------------------------------------------------------------------
def _write_patch(patch: Patch, path: Path) -> list[Path]:
    files = write_mesh(patch.mesh, path)
    meta = Path(path).with_suffix(".json")
    arrays = {k: v for k, v in patch.attrs.items() if isinstance(v, np.ndarray)}
    meta.write_text(json.dumps({
        "index": patch.index,
        "parent_faces": np.asarray(patch.parent_faces).tolist(),
        "parent_vertices": np.asarray(patch.parent_vertices).tolist(),
        "attrs": {k: (v.tolist() if k in arrays else v) for k, v in patch.attrs.items()},
        "array_dtypes": {k: v.dtype.str for k, v in arrays.items()},
    }))
    return files + [meta]


def _read_patch(path: Path) -> Patch:
    d = json.loads(Path(path).with_suffix(".json").read_text())
    dtypes = d.get("array_dtypes", {})
    attrs = {k: (np.asarray(v, dtype=dtypes[k]) if k in dtypes else v)
             for k, v in d.get("attrs", {}).items()}
    return Patch(read_mesh(path), np.asarray(d["parent_faces"], np.int64),
                 np.asarray(d["parent_vertices"], np.int64), int(d.get("index", 0)), attrs)


# -- examples for the round-trip test -----------------------------------------------------------
def _example_mesh() -> Mesh:
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.25], [0, 1, 0.1]], float)
    return Mesh(V, np.array([[0, 1, 2], [0, 2, 3]]), "quad")


register_codec(Mesh, ".ply", write_mesh, read_mesh)
register_codec(ScalarField, ".npz", _write_field, _field_reader(ScalarField))
register_codec(VectorField, ".npz", _write_field, _field_reader(VectorField))
register_picture(ScalarField, _field_pictures)
register_picture(VectorField, _field_pictures)
register_codec(Polylines, ".json", _write_polylines, _read_polylines)
register_picture(Polylines, _polyline_pictures)
register_codec(Patch, ".ply", _write_patch, _read_patch)

register_example(Mesh, _example_mesh)
register_example(ScalarField, lambda: ScalarField(np.array([0.5, -1.0]), "face", _example_mesh(),
                                                  "height"))
register_example(VectorField, lambda: VectorField(np.arange(12.0).reshape(4, 3), "vertex",
                                                  _example_mesh(), "flow"))
register_example(Polylines, lambda: Polylines(
    [np.array([[0, 0, 0], [1, 0, 0.5]]), np.array([[0, 1, 0], [1, 1, 0], [1, 2, 0]])],
    [False, True], [np.array([0, 1]), np.array([1, 1, 0])], [np.full((2, 3), 1 / 3),
                                                             np.eye(3)],
    [0.5, 1.5], _example_mesh(), "cuts"))
register_example(Patch, lambda: Patch(_example_mesh(), np.array([4, 7]), np.array([0, 2, 3, 9]),
                                      2, {"cut": np.array([True, False]), "label": "a"}))
