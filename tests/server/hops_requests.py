"""Request bodies built the way McNeel's Hops component builds them.

From compute.rhino3d (mcneel/compute.rhino3d, snapshot b826c51, 2024-10-11):

- ``src/hops/RemoteDefinition.cs`` ``CreateSolveInput``: one ``values`` entry per input of the
  description, always (an input with no data has an empty ``InnerTree``); branch keys are
  ``GH_Path.ToString()`` ("{0}"); ``pointer`` is the pasted URL's path without its leading "/"
  (``new Uri(Path).AbsolutePath.Substring(1)``, no query); ``modelunits`` is
  ``RhinoDoc.ModelUnitSystem.ToString()``; ``cachesolve`` true (the component's default).
- ``src/compute.geometry/IO/Schema.cs``: the property names and order (``absolutetolerance``,
  ``angletolerance`` and ``recursionlevel`` left out when 0; ``warnings``/``errors`` present as
  empty lists), ``ResthopperObject(obj)``: ``type`` = ``obj.GetType().FullName``, ``data`` =
  ``geometry.ToJSON(RhinoVersion 7)`` for geometry, ``JsonConvert.SerializeObject(obj)`` for
  the rest (a double as .NET's round-trip text, a string JSON-quoted, a Point3d with all its
  public properties).

rhino3dm stands in for RhinoCommon: its ``Encode()`` gives the same JSON object
(version, archive3dm, opennurbs, data) that ``ToJSON`` does.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def newtonsoft_double(x: float) -> str:
    """``JsonConvert.SerializeObject(double)``: .NET's shortest round-trip text ("R"),
    exponent form below 1e-4 and from 1e15 ("1E-05", "1E+15"), and ".0" added to integers."""
    x = float(x)
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "Infinity" if x > 0 else "-Infinity"
    if x == 0:
        return "-0.0" if math.copysign(1, x) < 0 else "0.0"
    r = repr(abs(x))
    mant, _, exp = r.partition("e")
    e = int(exp) if exp else 0
    digits = mant.replace(".", "")
    point = (mant.index(".") if "." in mant else len(mant)) + e
    digits = digits.lstrip("0")
    lead0 = len(mant.replace(".", "")) - len(mant.replace(".", "").lstrip("0"))
    point -= lead0
    digits = digits.rstrip("0") or "0"
    sign = "-" if x < 0 else ""
    e10 = point - 1  # scientific exponent
    if e10 < -4 or e10 >= 15:
        m = digits[0] + ("." + digits[1:] if len(digits) > 1 else "")
        return f"{sign}{m}E{'+' if e10 >= 0 else '-'}{abs(e10):02d}"
    if point <= 0:
        return f"{sign}0.{'0' * -point}{digits}"
    if point >= len(digits):
        return f"{sign}{digits}{'0' * (point - len(digits))}.0"
    return f"{sign}{digits[:point]}.{digits[point:]}"


def item_double(x: float) -> dict:
    return {"type": "System.Double", "data": newtonsoft_double(x)}


def item_int(i: int) -> dict:
    return {"type": "System.Int32", "data": str(int(i))}


def item_bool(b: bool) -> dict:
    return {"type": "System.Boolean", "data": "true" if b else "false"}


def item_text(s: str) -> dict:
    return {"type": "System.String", "data": json.dumps(s)}


def item_point(p: Any) -> dict:
    x, y, z = (float(c) for c in p)
    d = {"X": x, "Y": y, "Z": z, "IsValid": True, "MinimumCoordinate": min(x, y, z),
         "MaximumCoordinate": max(x, y, z)}
    return {"type": "Rhino.Geometry.Point3d", "data": json.dumps(d, separators=(",", ":"))}


def rhino_mesh_object(V: Any, F: Any):
    """A rhino3dm mesh (double-precision vertices; faces triangles or quads)."""
    import rhino3dm

    m = rhino3dm.Mesh()
    m.Vertices.UseDoublePrecisionVertices = True
    for x, y, z in np.asarray(V, float).tolist():
        m.Vertices.AddPoint3d(x, y, z)
    for f in np.asarray(F).tolist():
        m.Faces.AddFace(*f)
    return m


def item_geometry(obj: Any, type_name: str | None = None) -> dict:
    """``ResthopperObject(geometry)``: the geometry's JSON as a string."""
    t = type_name or f"Rhino.Geometry.{type(obj).__name__}"
    return {"type": t, "data": json.dumps(obj.Encode(), separators=(",", ":"))}


def item_mesh(V: Any, F: Any) -> dict:
    return item_geometry(rhino_mesh_object(V, F), "Rhino.Geometry.Mesh")


def solve_body(description: dict, pointer: str, values: dict[str, list[dict]] | None = None,
               modelunits: str = "Meters", tolerance: float = 0.001,
               angle_tolerance: float = 1.0) -> dict:
    """The Schema Hops posts to /solve for a component built from ``description``: every input
    present, the given ones with their items in branch {0}, the others empty."""
    values = values or {}
    unknown = set(values) - {i["Name"] for i in description["Inputs"]}
    assert not unknown, unknown
    body: dict = {}
    if tolerance:
        body["absolutetolerance"] = tolerance
    if angle_tolerance:
        body["angletolerance"] = angle_tolerance
    body.update({"modelunits": modelunits, "dataversion": 7, "algo": None, "pointer": pointer,
                 "cachesolve": True,
                 "values": [{"ParamName": i["Name"],
                             "InnerTree": {"{0}": values[i["Name"]]} if i["Name"] in values
                             else {}} for i in description["Inputs"]],
                 "warnings": [], "errors": []})
    return body


def decode_tree(tree: dict) -> dict[str, list[tuple[str, Any]]]:
    """A response's InnerTree as {path: [(type, value)]}: numbers parsed, geometry decoded with
    rhino3dm, text as it is (what Hops' GooFromResthopperObject does)."""
    import rhino3dm

    out = {}
    for path, items in tree.items():
        row = []
        for it in items:
            t, data = it["type"], it["data"]
            if t == "System.Double":
                row.append((t, float(data)))
            elif t == "System.Int32":
                row.append((t, int(data)))
            elif t == "System.Boolean":
                row.append((t, data.lower() == "true"))
            elif t == "System.String":
                row.append((t, data.strip('"')))
            elif t in ("Rhino.Geometry.Point3d", "Rhino.Geometry.Vector3d", "Rhino.Geometry.Plane"):
                row.append((t, json.loads(data)))
            else:
                row.append((t, rhino3dm.CommonObject.Decode(json.loads(data))))
        out[path] = row
    return out


def mesh_arrays(m: Any) -> tuple[np.ndarray, np.ndarray]:
    V = np.array([(p.X, p.Y, p.Z) for p in m.Vertices.ToPoint3dArray()], float).reshape(-1, 3)
    F = np.array([m.Faces[i] for i in range(m.Faces.Count)], np.int64).reshape(-1, 4)
    return V, F
