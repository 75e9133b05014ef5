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

Rhino interop (:func:`fabflow.engine.types.register_interop` with target ``"rhino"``, used by
the Hops endpoints, :mod:`fabflow.server.hops`): a ``Mesh`` is a ``Rhino.Geometry.Mesh`` (double
precision vertices, ``rhino3dm``'s ``Encode()``/``Decode()`` JSON; quads split, coincident
vertices welded on the way in), ``Polylines`` are ``PolylineCurve`` curves, a ``Patch`` its
sub-mesh, a ``ScalarField`` its values as numbers, a ``VectorField`` its vectors. Lengths are
converted between metres and the model's units (:class:`~fabflow.engine.types.InteropContext`).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from fabflow.engine.types import (
    InteropContext,
    register_codec,
    register_example,
    register_interop,
    register_picture,
)
from fabflow.nodes.mesh.io import MeshRepaired, load_mesh
from fabflow.nodes.types import Mesh, Patch, Polylines, ScalarField, VectorField

__all__ = ["write_mesh", "read_mesh", "mesh_arrays", "mesh_from_arrays", "text_array",
           "array_text", "rhino_mesh", "mesh_from_rhino", "rhino_polyline", "rhino_point",
           "rhino_vector", "rhino_plane", "rhino_points", "RHINO_MESH", "RHINO_CURVE"]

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


# -- Rhino interop (Hops) -------------------------------------------------------------------------
RHINO_MESH = "Rhino.Geometry.Mesh"
RHINO_CURVE = "Rhino.Geometry.PolylineCurve"
RHINO_POINT = "Rhino.Geometry.Point3d"
RHINO_VECTOR = "Rhino.Geometry.Vector3d"
RHINO_PLANE = "Rhino.Geometry.Plane"
_MAX_RHINO_VERTICES = 20_000_000


def _xyz(p: Any) -> dict:
    return {"X": float(p[0]), "Y": float(p[1]), "Z": float(p[2])}


def rhino_point(p: Any, unit: float = 1.0) -> tuple[str, dict]:
    """A point (metres) as a ``Rhino.Geometry.Point3d`` item in model units."""
    return RHINO_POINT, _xyz(np.asarray(p, float) / unit)


def rhino_points(P: Any, unit: float = 1.0) -> list[tuple[str, dict]]:
    return [(RHINO_POINT, _xyz(p)) for p in np.asarray(P, float).reshape(-1, 3) / unit]


def rhino_vector(v: Any) -> tuple[str, dict]:
    """A vector (no unit: directions, forces) as a ``Rhino.Geometry.Vector3d`` item."""
    return RHINO_VECTOR, _xyz(np.asarray(v, float))


def rhino_plane(origin: Any, x_axis: Any, y_axis: Any, unit: float = 1.0) -> tuple[str, dict]:
    """A plane (origin in metres, axes unit vectors) as a ``Rhino.Geometry.Plane`` item: the
    JSON RhinoCommon's ``Plane`` has (Origin, XAxis, YAxis, ZAxis)."""
    x = np.asarray(x_axis, float)
    y = np.asarray(y_axis, float)
    x = x / (np.linalg.norm(x) or 1.0)
    y = y - x * float(x @ y)
    y = y / (np.linalg.norm(y) or 1.0)
    return RHINO_PLANE, {"Origin": _xyz(np.asarray(origin, float) / unit), "XAxis": _xyz(x),
                         "YAxis": _xyz(y), "ZAxis": _xyz(np.cross(x, y))}


def rhino_mesh(vertices: Any, faces: Any, unit: float = 1.0) -> tuple[str, dict]:
    """A triangle mesh (metres) as a ``Rhino.Geometry.Mesh`` item: ``rhino3dm``'s ``Encode()``
    (version, archive3dm, opennurbs, data) with double-precision vertices in model units."""
    import rhino3dm

    V = np.asarray(vertices, float).reshape(-1, 3) / unit
    F = np.asarray(faces, np.int64).reshape(-1, 3)
    m = rhino3dm.Mesh()
    m.Vertices.UseDoublePrecisionVertices = True
    add = m.Vertices.AddPoint3d  # (x, y, z) doubles; Add() would round to floats
    for x, y, z in V.tolist():
        add(x, y, z)
    face = m.Faces.AddFace
    for a, b, c in F.tolist():
        face(a, b, c)
    m.Normals.ComputeNormals()
    return RHINO_MESH, m.Encode()


def _weld(V: np.ndarray, F: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Merge vertices closer than about ``tol`` (same cell of a ``tol`` grid); faces that
    collapse are dropped. Returns vertices, faces and how many vertices were merged."""
    if len(V) == 0 or tol <= 0:
        return V, F, 0
    key = np.floor(V / tol).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    if len(first) == len(V):
        return V, F, 0
    order = np.argsort(first)  # keep the first occurrence's position and the original order
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    W = V[first[order]]
    G = rank[inv][F]
    keep = (G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 0] != G[:, 2])
    return W, G[keep], len(V) - len(W)


def mesh_from_rhino(payload: Any, ctx: InteropContext | None = None, name: str = "") -> Mesh:
    """A ``Rhino.Geometry.Mesh`` item's payload (the JSON of ``ToJSON()``/``Encode()``) as a
    triangle mesh in metres: quads split along their first diagonal, vertices closer than the
    model's absolute tolerance (or 1e-7 of the diagonal) welded (Rhino meshes of Breps come
    with one vertex per face corner along the seams). Raises ``ValueError``."""
    import rhino3dm

    ctx = ctx or InteropContext()
    if isinstance(payload, str):
        try:
            payload = json.loads(payload)
        except ValueError:
            raise ValueError("the mesh data is not the JSON of a Rhino object") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("data"), str):
        raise ValueError("the mesh data is not the JSON of a Rhino object (expected "
                         "{version, archive3dm, opennurbs, data})")
    try:
        obj = rhino3dm.CommonObject.Decode(
            {"version": int(payload.get("version", 10000)),
             "archive3dm": int(payload.get("archive3dm", 70)),
             "opennurbs": int(payload.get("opennurbs", 0)), "data": payload["data"]})
    except Exception as exc:  # noqa: BLE001 - rhino3dm raises anything on bad bytes
        raise ValueError(f"rhino3dm cannot decode the mesh: {type(exc).__name__}: {exc}") \
            from None
    if obj is None:
        raise ValueError("rhino3dm cannot decode the mesh (corrupt or not a Rhino object)")
    if not isinstance(obj, rhino3dm.Mesh):
        raise ValueError(f"expected a Rhino mesh, got a {type(obj).__name__}; mesh it first "
                         "(Grasshopper: Mesh Brep)")
    n = len(obj.Vertices)
    if n > _MAX_RHINO_VERTICES:
        raise ValueError(f"the mesh has {n} vertices, more than {_MAX_RHINO_VERTICES}")
    V = np.array([(p.X, p.Y, p.Z) for p in obj.Vertices.ToPoint3dArray()], float).reshape(-1, 3)
    fl = obj.Faces
    Q = np.array([fl[i] for i in range(fl.Count)], np.int64).reshape(-1, 4)
    quad = Q[:, 2] != Q[:, 3]
    F = np.concatenate([Q[:, :3], Q[quad][:, [0, 2, 3]]])
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise ValueError("the mesh has faces referring to missing vertices")
    if not np.all(np.isfinite(V)):
        raise ValueError("the mesh has non-finite vertex coordinates")
    V = V * ctx.unit
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if len(V) else 0.0
    tol = ctx.tolerance * ctx.unit if ctx.tolerance > 0 else 1e-7 * diag
    tol = min(tol, 1e-3 * diag)
    V, F, merged = _weld(V, F, tol)
    if merged and ctx.warn is not None:
        ctx.warn(f"mesh{' ' + name if name else ''}: welded {merged} coincident vertices "
                 f"(within {tol:.3g} m) into their neighbours")
    if quad.any() and ctx.warn is not None:
        ctx.warn(f"mesh{' ' + name if name else ''}: {int(quad.sum())} quads split into "
                 "triangles")
    return Mesh(V, F, name)


def rhino_polyline(points: Any, closed: bool = False, unit: float = 1.0) -> tuple[str, dict]:
    """A polyline (metres) as a ``Rhino.Geometry.PolylineCurve`` item in model units."""
    import rhino3dm

    P = np.asarray(points, float).reshape(-1, 3) / unit
    if closed and len(P) > 2 and not np.array_equal(P[0], P[-1]):
        P = np.vstack([P, P[:1]])
    pc = rhino3dm.PolylineCurve([rhino3dm.Point3d(*p) for p in P.tolist()])
    return RHINO_CURVE, pc.Encode()


def _curve_points(payload: Any) -> np.ndarray:
    import rhino3dm

    if isinstance(payload, str):
        payload = json.loads(payload)
    obj = rhino3dm.CommonObject.Decode(payload) if isinstance(payload, dict) else None
    if obj is None or not isinstance(obj, rhino3dm.Curve):
        raise ValueError("expected a Rhino curve")
    if isinstance(obj, rhino3dm.PolylineCurve):
        return np.array([(p.X, p.Y, p.Z) for p in (obj.Point(i) for i in range(obj.PointCount))])
    nc = obj.ToNurbsCurve()
    t0, t1 = nc.Domain.T0, nc.Domain.T1
    ts = np.linspace(t0, t1, max(2, 8 * len(nc.Points)))
    return np.array([(p.X, p.Y, p.Z) for p in (obj.PointAt(float(t)) for t in ts)])


def _mesh_to_rhino(m: Mesh, ctx: InteropContext) -> list[list[tuple[str, Any]]]:
    return [[rhino_mesh(m.vertices, m.faces, ctx.unit)]]


def _mesh_from_rhino_items(items: list[tuple[str, Any]], ctx: InteropContext) -> Mesh:
    meshes = [(t, p) for t, p in items if t == RHINO_MESH]
    if len(meshes) != 1 or len(items) != 1:
        kinds = sorted({t for t, _ in items})
        raise ValueError(f"expected one {RHINO_MESH}, got {len(items)} item(s) "
                         f"({', '.join(kinds) or 'none'})")
    return mesh_from_rhino(meshes[0][1], ctx)


def _polylines_to_rhino(pl: Polylines, ctx: InteropContext) -> list[list[tuple[str, Any]]]:
    closed = list(pl.closed) + [False] * (len(pl.lines) - len(pl.closed))
    return [[rhino_polyline(line, bool(c), ctx.unit)
             for line, c in zip(pl.lines, closed, strict=False) if len(line) >= 2]]


def _polylines_from_rhino(items: list[tuple[str, Any]], ctx: InteropContext) -> Polylines:
    lines, closed = [], []
    for t, p in items:
        if not t.startswith("Rhino.Geometry.") or "Curve" not in t:
            raise ValueError(f"expected curves, got {t}")
        P = _curve_points(p) * ctx.unit
        c = len(P) > 2 and bool(np.allclose(P[0], P[-1]))
        lines.append(P[:-1] if c else P)
        closed.append(c)
    return Polylines(lines, closed)


def _field_to_numbers(f: ScalarField, ctx: InteropContext) -> list[list[tuple[str, Any]]]:
    return [[("System.Double", float(v)) for v in np.asarray(f.values, float).reshape(-1)]]


def _vectors_to_rhino(f: VectorField, ctx: InteropContext) -> list[list[tuple[str, Any]]]:
    return [[rhino_vector(v) for v in np.asarray(f.values, float).reshape(-1, 3)]]


def _patch_to_rhino(p: Patch, ctx: InteropContext) -> list[list[tuple[str, Any]]]:
    return [[rhino_mesh(p.mesh.vertices, p.mesh.faces, ctx.unit)]]


register_interop("rhino", Mesh, "Mesh", _mesh_to_rhino, _mesh_from_rhino_items,
                 "a triangle mesh (quads are split, coincident vertices welded)")
register_interop("rhino", Polylines, "Curve", _polylines_to_rhino, _polylines_from_rhino,
                 "polylines, one curve each", gather=True)
register_interop("rhino", ScalarField, "Number", _field_to_numbers,
                 description="one number per vertex, face or corner of its mesh")
register_interop("rhino", VectorField, "Vector", _vectors_to_rhino,
                 description="one vector per vertex or face of its mesh")
register_interop("rhino", Patch, "Mesh", _patch_to_rhino, description="the patch's sub-mesh")
