"""McNeel's Hops protocol, sans I/O: fabflow graphs as Grasshopper functions (docs/grasshopper.md).

Hops (the component shipped with Rhino 7 and 8) asks an HTTP server three things; this module
answers each from a graph, and knows no sockets, threads or geometry:

- ``GET /`` the function list (:func:`function_list`): one object per graph with its ``Uri``;
- ``GET /<graph>`` the component description (:func:`describe`, an ``IoResponseSchema``): the
  graph inputs, then every tunable ``node.param`` (the list ``describe_graph`` gives) as an
  optional input whose empty value keeps the graph's default; the outputs;
- ``POST /solve`` (:func:`parse_solve`, :func:`translate`, :func:`build_response`): Hops'
  ``Schema`` (``pointer``, ``values`` of ``ParamName`` + ``InnerTree``, ``modelunits``,
  tolerances) becomes the engine's ``inputs``/``overrides``; the run's outputs become ``values``
  (branches ``{0}``, ``{1}``, ...), ``errors`` and ``warnings``.

Numbers, integers, booleans and text are converted here (``System.Double`` data is a JSON
string such as ``"0.004"`` or ``"1E-05"``, parsed culture-independently). Everything else goes
through the port types' interop registry (:func:`fabflow.engine.types.interop_for` with target
``"rhino"``), which the node library fills (meshes, polylines, planes through rhino3dm); a type
without one is shown as a one-line text summary. Lengths are converted between the model's
units (``modelunits``) and the metres fabflow computes in; plain numbers are never scaled (each
param's documentation gives its unit). The shapes come from McNeel's source (compute.rhino3d
``src/hops/RemoteDefinition.cs``, ``HopsComponent.cs``, ``compute.geometry/IO/Schema.cs``, and
ghhops-server-py); the HTTP side is :mod:`fabflow.server.hops_http`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Callable
from typing import Any

from fabflow.engine.graph import Graph, Ref
from fabflow.engine.types import (
    TYPE_REGISTRY,
    InteropContext,
    PortType,
    interop_for,
    is_list_type,
    jsonable,
    list_item_type,
    type_name_of,
)

from . import protocol as P

__all__ = ["HopsError", "HopsInput", "HopsOutput", "Component", "UNITS", "unit_scale",
           "component", "describe", "function_list", "parse_solve", "SolveRequest",
           "translate", "build_response", "error_body", "split_token_path", "INT32_MAX"]

TARGET = "rhino"
INT32_MAX = 2**31 - 1
LIST_MAX = INT32_MAX  # ghhops' AtMost for list access

# Rhino.UnitSystem names (RhinoDoc.ModelUnitSystem.ToString()) -> metres per unit
UNITS: dict[str, float] = {
    "Meters": 1.0, "Millimeters": 1e-3, "Centimeters": 1e-2, "Decimeters": 0.1,
    "Kilometers": 1e3, "Microns": 1e-6, "Nanometers": 1e-9, "Angstroms": 1e-10,
    "Dekameters": 10.0, "Hectometers": 100.0, "Megameters": 1e6, "Gigameters": 1e9,
    "Inches": 0.0254, "Feet": 0.3048, "Yards": 0.9144, "Miles": 1609.344, "Mils": 2.54e-5,
    "Microinches": 2.54e-8, "PrinterPoints": 0.0254 / 72, "PrinterPicas": 0.0254 / 6,
    "NauticalMiles": 1852.0, "AstronomicalUnits": 1.495978707e11,
    "LightYears": 9.4607304725808e15, "Parsecs": 3.085677581491367e16,
}

_BUILTIN = {  # fabflow type -> (Grasshopper ParamType, Hops type of an item)
    "float": ("Number", "System.Double"),
    "int": ("Integer", "System.Int32"),
    "bool": ("Boolean", "System.Boolean"),
    "str": ("Text", "System.String"),
}
_RESULT_TYPE = {"Number": "System.Double", "Integer": "System.Int32", "Boolean": "System.Boolean",
                "Text": "System.String", "Mesh": "Rhino.Geometry.Mesh",
                "Curve": "Rhino.Geometry.PolylineCurve", "Plane": "Rhino.Geometry.Plane",
                "Point": "Rhino.Geometry.Point3d", "Vector": "Rhino.Geometry.Vector3d",
                "Geometry": "Rhino.Geometry.GeometryBase"}
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


class HopsError(Exception):
    """A request Hops gets an ``errors`` answer for: ``status`` is the HTTP status."""

    def __init__(self, status: int, *messages: str) -> None:
        super().__init__(messages[0] if messages else "error")
        self.status = status
        self.messages = list(messages)


def error_body(*messages: str, warnings: list[str] | None = None) -> dict:
    """A /solve answer with errors only (what ghhops answers too)."""
    return {"values": [], "errors": list(messages), "warnings": list(warnings or [])}


def unit_scale(name: Any) -> tuple[float, str | None]:
    """Metres per model unit of a Rhino unit name, and a warning when it is not a length."""
    if name is None or name == "":
        return 1.0, None
    if not isinstance(name, str):
        raise HopsError(400, f"modelunits must be a Rhino unit name such as \"Millimeters\", "
                             f"got {json.dumps(name)[:40]}")
    if name in UNITS:
        return UNITS[name], None
    low = {k.lower(): v for k, v in UNITS.items()}
    if name.lower() in low:
        return low[name.lower()], None
    if name in ("None", "Unset", "CustomUnits"):
        return 1.0, (f"model units {name!r}: geometry is taken as metres (set the Rhino "
                     "document's units to get it converted)")
    raise HopsError(400, f"unknown model units {name!r} (one of: {', '.join(UNITS)})")


# ---------------------------------------------------------------------------------------------
# the description
@dataclasses.dataclass
class HopsInput:
    """One Hops input: a graph input (``target`` its name) or a param (``node.param``)."""

    name: str
    target: str
    kind: str                  # "input" | "param"
    type: str                  # fabflow type name
    param_type: str            # Grasshopper ParamType
    access: str                # "item" | "list"
    required: bool
    yaml: bool = False         # Text holding a YAML/JSON value (like --set)
    port_item: str | None = None  # port type name decoded through the interop registry
    default: Any = None
    has_default: bool = False
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple | None = None
    description: str = ""
    points: bool = False       # a list of [x, y, z] (metres) given as Rhino points

    def schema(self) -> dict:
        d: dict = {"Name": self.name, "Nickname": self.name, "Description": self.description,
                   "ParamType": self.param_type,
                   "ResultType": _RESULT_TYPE.get(self.param_type, "System.Object"),
                   "AtLeast": 1 if self.required else 0,
                   "AtMost": 1 if self.access == "item" else LIST_MAX, "TreeAccess": False}
        if self.has_default:
            d["Default"] = self.default
        if self.minimum is not None:
            d["Minimum"] = self.minimum
        if self.maximum is not None:
            d["Maximum"] = self.maximum
        return d


@dataclasses.dataclass
class HopsOutput:
    name: str
    type: str
    param_type: str
    description: str

    def schema(self) -> dict:
        return {"Name": self.name, "Nickname": self.name, "Description": self.description,
                "ParamType": self.param_type,
                "ResultType": _RESULT_TYPE.get(self.param_type, "System.Object"),
                "AtLeast": 1, "AtMost": LIST_MAX if is_list_type(self.type) else 1}


@dataclasses.dataclass
class Component:
    """A graph as a Hops function: its name (the URL path), inputs and outputs."""

    name: str
    title: str
    description: str
    inputs: list[HopsInput]
    outputs: list[HopsOutput]
    skipped: list[str]         # graph inputs Hops cannot set (their defaults are used)

    def input(self, name: str) -> HopsInput | None:
        for i in self.inputs:
            if i.name == name:
                return i
        return None


def _finite(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _scalar_default(t: str, v: Any) -> tuple[bool, Any]:
    """Whether ``v`` can be a Hops Default for a param of fabflow type ``t`` (and the value)."""
    if v is None:
        return False, None
    if t == "float" and _finite(v) is not None:
        return True, float(v)
    if t == "int" and isinstance(v, int) and not isinstance(v, bool):
        return True, int(v)
    if t == "bool" and isinstance(v, bool):
        return True, v
    if t == "str" and isinstance(v, str):
        return True, v
    return False, None


def _tree_default(name: str, hops_type: str, items: list) -> dict:
    """A list default the way Hops reads one (HopsComponent: a DataTree JSON with InnerTree)."""
    return {"ParamName": name, "InnerTree": {"{0}": [
        {"type": hops_type, "data": _data_string(hops_type, x)} for x in items]}}


def _yaml_text(v: Any) -> str:
    return json.dumps(jsonable(v, "repr"), ensure_ascii=False)


def _kind(t: str) -> tuple[str, str, bool, str | None]:
    """fabflow type -> (ParamType, access, yaml text?, port type decoded by interop)."""
    if t in _BUILTIN:
        return _BUILTIN[t][0], "item", False, None
    if is_list_type(t) and list_item_type(t) in _BUILTIN:
        return _BUILTIN[list_item_type(t)][0], "list", False, None
    item = list_item_type(t) if is_list_type(t) else t
    if item in TYPE_REGISTRY:
        it = interop_for(TARGET, item)
        if it is not None and it.decode is not None:
            if it.gather and is_list_type(t):
                return "", "", False, None  # a list of lists of curves: no Hops form
            return it.param, "list" if is_list_type(t) or it.gather else "item", False, item
        return "", "", False, None  # not settable from Hops
    return "Text", "item", True, None  # list, dict, Any, ndarray: YAML/JSON text like --set


def _unwrap(v: Any) -> Any:
    return v["value"] if isinstance(v, dict) and set(v) == {"value"} else v


def _is_point_list(v: Any) -> bool:
    """A non-empty list of [x, y, z] numbers (a graph input such as the stool's seeds)."""
    v = _unwrap(v)
    return (isinstance(v, list) and bool(v)
            and all(isinstance(q, list) and len(q) == 3 and all(_finite(c) is not None for c in q)
                    for q in v))


def _point(name: str, hops_type: str, payload: Any, unit: float) -> list[float]:
    """A Rhino point (``{"X": .., "Y": .., "Z": ..}``, model units) as [x, y, z] in metres."""
    if hops_type not in ("Rhino.Geometry.Point3d", "Rhino.Geometry.Point") and \
            not isinstance(payload, dict):
        raise HopsError(400, f"{name}: expects points, got {hops_type}")
    if isinstance(payload, dict) and "Location" in payload:  # a Rhino.Geometry.Point object
        payload = payload["Location"]
    try:
        xyz = [float(payload[k]) for k in ("X", "Y", "Z")]
    except (KeyError, TypeError, ValueError):
        raise HopsError(400, f"{name}: cannot read a point from {str(payload)[:60]!r} "
                             "(expected {\"X\": .., \"Y\": .., \"Z\": ..})") from None
    if not all(math.isfinite(c) for c in xyz):
        raise HopsError(400, f"{name}: a point has a non-finite coordinate")
    return [c * unit for c in xyz]


def _range_text(lo: Any, hi: Any) -> str:
    if lo is None and hi is None:
        return ""
    return f" in [{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"


def component(graph: Graph, name: str) -> Component:
    """The Hops function of ``graph`` (offered as ``name``), built from ``graph.describe()``."""
    desc = graph.describe()
    inputs: list[HopsInput] = []
    skipped: list[str] = []
    for gi in desc["inputs"]:
        t = str(gi.get("type") or "Any")
        ptype, access, yaml_text, port = _kind(t)
        if not ptype:
            if gi.get("required"):
                ptype, access, yaml_text = "Text", "item", True  # refused at solve time
            else:
                skipped.append(gi["name"])
                continue
        doc = str(gi.get("doc") or "")
        h = HopsInput(gi["name"], gi["name"], "input", t, ptype, access,
                      bool(gi.get("required")), yaml_text, port)
        d = gi.get("default")
        if yaml_text and _is_point_list(d):
            # points picked in Rhino (the seeds of frame.decompose): Point list, metres inside;
            # no Default (Hops would show it in the model's units): empty keeps the graph's
            h.param_type, h.access, h.yaml, h.points = "Point", "list", False, True
            h.description = (f"graph input {gi['name']}: points, in the model's units"
                             + (f": {doc}" if doc else "")
                             + f". Empty: the graph's default ({len(_unwrap(d))} points)")
            inputs.append(h)
            continue
        if isinstance(d, dict) and "node" in d:
            dtext = f"made by {d['node']}"
        elif "default" in gi:
            dtext = _yaml_text(d)
            h.has_default, h.default = _scalar_default(t, d)
            if yaml_text and d is not None:
                h.has_default, h.default = True, _yaml_text(d)
        else:
            dtext = ""
        h.description = (f"graph input {gi['name']} ({t})" + (f": {doc}" if doc else "")
                         + ("" if h.required else ". Empty: the graph's default"
                            + (f" ({dtext})" if dtext else "")))
        inputs.append(h)
    for p in desc["params"]:
        inst = graph.nodes.get(p["node"])
        if inst is not None and isinstance(inst.params.get(p["name"]), Ref):
            continue  # set from a graph input ($name), which is offered itself
        t = str(p.get("type") or "Any")
        ptype, access, yaml_text, port = _kind(t)
        if not ptype:
            continue
        full = f"{p['node']}.{p['name']}"
        h = HopsInput(full, full, "param", t, ptype, access, False, yaml_text, port)
        default = p.get("default")
        ok, val = _scalar_default(t, default)
        if t == "int" and ok and abs(val) > INT32_MAX:
            h.param_type = "Number"  # Grasshopper's Integer is 32 bits
        if ok:
            h.has_default, h.default = True, val
        elif access == "list" and isinstance(default, list) and default:
            hops_t = _BUILTIN[list_item_type(t)][1]
            if all(_scalar_default(list_item_type(t), x)[0] for x in default):
                h.has_default, h.default = True, _tree_default(full, hops_t, default)
        elif yaml_text and default is not None:
            h.has_default, h.default = True, _yaml_text(default)
        rng = p.get("range")
        if rng and t in ("float", "int"):
            lo, hi = (_finite(rng[0]), _finite(rng[1]))
            if h.param_type == "Integer":
                lo = None if lo is None else max(lo, -INT32_MAX - 1)
                hi = None if hi is None else min(hi, INT32_MAX)
            h.minimum = int(lo) if lo is not None and t == "int" else lo
            h.maximum = int(hi) if hi is not None and t == "int" else hi
        h.choices = tuple(p["choices"]) if p.get("choices") else None
        doc = str(p.get("doc") or "").strip()
        extra = _range_text(*(rng or (None, None)))
        if h.choices:
            extra += " (one of: " + ", ".join(map(str, h.choices)) + ")"
        if yaml_text:
            extra += "; as YAML/JSON text, like --set"
        h.description = (f"{full} ({t}{extra})" + (f": {doc}" if doc else "")
                         + f". Empty: the graph's value {_yaml_text(default)}")
        inputs.append(h)
    outputs = []
    for o in desc["outputs"]:
        t = str(o.get("type") or "Any")
        ptype, what = _output_kind(t)
        outputs.append(HopsOutput(o["name"], t, ptype, f"{o['name']} ({t}): {what}"))
    title = str(desc.get("name") or name)
    text = str(desc.get("description") or "").strip()
    if skipped:
        text += (f" (inputs {', '.join(skipped)} cannot be set from Hops: the graph's defaults "
                 "are used)")
    return Component(name, title, text, inputs, outputs, skipped)


def _output_kind(t: str) -> tuple[str, str]:
    item = list_item_type(t) if is_list_type(t) else t
    many = "one branch per item; " if is_list_type(t) and item not in _BUILTIN else ""
    if item in _BUILTIN:
        return _BUILTIN[item][0], ("a list" if is_list_type(t) else "a value")
    it = interop_for(TARGET, item) if item in TYPE_REGISTRY else None
    if it is not None:
        return it.param, many + (it.description or it.param)
    return "Text", many + "a one-line summary (no Rhino form for this type)"


def describe(comp: Component) -> dict:
    """``GET /<graph>``: the IoResponseSchema Hops builds the component from."""
    return {"Description": comp.description or comp.title, "CacheKey": None,
            "InputNames": [i.name for i in comp.inputs],
            "OutputNames": [o.name for o in comp.outputs], "Icon": None,
            "Inputs": [i.schema() for i in comp.inputs],
            "Outputs": [o.schema() for o in comp.outputs], "Warnings": [], "Errors": []}


def function_list(entries: list[tuple[str, Component | None, str]]) -> list[dict]:
    """``GET /``: one object per offered graph (``name``, its component or None, an error):
    ``Uri`` gives Hops' function menu its entries (FunctionMgr_Schema)."""
    out = []
    for name, comp, err in entries:
        d: dict = {"Uri": "/" + name, "Name": name, "Nickname": name,
                   "Category": "fabflow", "Subcategory": name.rpartition("/")[0] or "graphs",
                   "Icon": None}
        if comp is not None:
            d["Description"] = comp.description or comp.title
            d["Inputs"] = [i.schema() for i in comp.inputs]
            d["Outputs"] = [o.schema() for o in comp.outputs]
        else:
            d["Description"] = f"cannot be offered: {err}"[:2000]
            d["Inputs"], d["Outputs"] = [], []
        out.append(d)
    return out


# ---------------------------------------------------------------------------------------------
# tokens in URL paths
def split_token_path(path: str) -> tuple[str | None, str]:
    """``/t/<token>/rest`` -> (token, ``/rest``); anything else -> (None, path). The one place
    a token rides that Hops carries on every request: the URL path comes back in ``pointer``."""
    p = path if path.startswith("/") else "/" + path
    if p.startswith("/t/"):
        token, sep, rest = p[3:].partition("/")
        return token, "/" + rest if sep else "/"
    return None, p


# ---------------------------------------------------------------------------------------------
# /solve requests
@dataclasses.dataclass
class SolveRequest:
    pointer: str
    values: dict[str, list[tuple[str, list[tuple[str, Any]]]]]  # name -> [(path, items)]
    unit: float
    units: str
    tolerance: float
    warnings: list[str]


def _path_key(path: str) -> tuple:
    try:
        return tuple(int(x) for x in path.strip().strip("{}").split(";") if x.strip() != "")
    except ValueError:
        return (math.inf, path)


def _payload(hops_type: str, data: Any) -> Any:
    """The value inside an item's ``data``: Hops sends JSON text (``JsonConvert`` of a double,
    an int, a JSON-quoted string, a geometry's ToJSON); raw text is taken as it is."""
    if not isinstance(data, str):
        return data
    if hops_type == "System.Double":
        return data  # parsed by _number, culture-independently
    try:
        return strict_loads(data)
    except HopsError:
        return data


def _refuse_constant(s: str) -> float:
    raise HopsError(400, f"bad request JSON: {s} is not JSON (standard JSON has no NaN or "
                         "Infinity)")


def _checked_float(s: str) -> float:
    x = float(s)
    if not math.isfinite(x):
        raise HopsError(400, f"bad request JSON: the number {s[:40]} is beyond the range of a "
                             "double (about 1.8e308)")
    return x


def _checked_int(s: str) -> int:
    digits = len(s.lstrip("-"))
    if digits > 1000:
        raise HopsError(400, f"bad request JSON: an integer of {digits} digits (at most 1000)")
    return int(s)


def strict_loads(text: str) -> Any:
    """Standard JSON with the bridge's number rules (finite doubles, integers of at most 1000
    digits, no NaN/Infinity), checked by the parser's own hooks, so digits inside strings
    (base64 geometry) are never mistaken for numbers; too deep a nesting is refused."""
    try:
        return json.loads(text, parse_constant=_refuse_constant, parse_float=_checked_float,
                          parse_int=_checked_int)
    except RecursionError:
        raise HopsError(400, "bad request JSON: objects and arrays nested too deeply") from None
    except ValueError as exc:
        raise HopsError(400, f"bad request JSON: {P._short(exc)}") from None


def parse_solve(body: bytes | str) -> SolveRequest:
    """Parse a /solve body (limits of the bridge: nesting, number sizes). Raises HopsError."""
    try:
        text = body.decode("utf-8") if isinstance(body, (bytes, bytearray)) else body
    except UnicodeDecodeError as exc:
        raise HopsError(400, f"the request is not UTF-8 text: {exc}") from None
    data = strict_loads(text)
    if not isinstance(data, dict):
        raise HopsError(400, "the request must be a JSON object (Hops' solve schema)")
    pointer = data.get("pointer")
    if pointer is not None and not isinstance(pointer, str):
        raise HopsError(400, "pointer must be a string (the function's URL path)")
    warnings: list[str] = []
    unit, w = unit_scale(data.get("modelunits"))
    if w:
        warnings.append(w)
    tol = data.get("absolutetolerance", 0.0)
    if _finite(tol) is None or tol < 0:
        raise HopsError(400, "absolutetolerance must be a non-negative number")
    raw = data.get("values", [])
    if raw is None:
        raw = []
    if not isinstance(raw, list):
        raise HopsError(400, "values must be a list of {ParamName, InnerTree}")
    values: dict[str, list[tuple[str, list[tuple[str, Any]]]]] = {}
    for i, v in enumerate(raw):
        if not isinstance(v, dict) or not isinstance(v.get("ParamName"), str):
            raise HopsError(400, f"values[{i}] must be an object with a string ParamName")
        name = v["ParamName"]
        if name.startswith("RH_IN:"):
            name = name.rsplit(":", 1)[-1]
        tree = v.get("InnerTree")
        tree = {} if tree is None else tree
        if not isinstance(tree, dict):
            raise HopsError(400, f"values[{i}] ({name}): InnerTree must be an object of "
                                 "branches")
        branches = []
        for path in sorted(tree, key=_path_key):
            items = tree[path]
            if not isinstance(items, list):
                raise HopsError(400, f"{name}: branch {path} must be a list of items")
            parsed = []
            for j, it in enumerate(items):
                if not isinstance(it, dict) or not isinstance(it.get("type"), str) \
                        or "data" not in it:
                    raise HopsError(400, f"{name}: item {j} of branch {path} must be an "
                                         "object {type, data}")
                parsed.append((it["type"], _payload(it["type"], it["data"])))
            branches.append((path, parsed))
        values[name] = branches
    return SolveRequest(pointer or "", values, unit, str(data.get("modelunits") or "Meters"),
                        float(tol), warnings)


def _number(name: str, t: str, payload: Any) -> float:
    if isinstance(payload, bool):
        raise HopsError(400, f"{name}: expects a number, got {payload!r}")
    if isinstance(payload, (int, float)):
        x = float(payload)
    elif isinstance(payload, str):
        s = payload.strip().strip('"')
        if s in ("NaN", "Infinity", "-Infinity"):
            raise HopsError(400, f"{name}: expects a finite number, got {s}")
        if not _NUMBER.fullmatch(s):
            hint = " (write the decimal point as '.')" if "," in s else ""
            raise HopsError(400, f"{name}: expects a number, got {s[:40]!r}{hint}")
        x = float(s)
    else:
        raise HopsError(400, f"{name}: expects a number, got {type(payload).__name__}")
    if not math.isfinite(x):
        raise HopsError(400, f"{name}: the number {payload!s:.40} is beyond a double's range")
    return x


def _convert(h: HopsInput, hops_type: str, payload: Any) -> Any:
    """One item of a builtin-typed input as a Python value."""
    t = list_item_type(h.type) if h.access == "list" else h.type
    if h.yaml:
        t = "yaml"
    if t == "float":
        return _number(h.name, hops_type, payload)
    if t == "int":
        x = payload
        if isinstance(x, str) or isinstance(x, float):
            x = _number(h.name, hops_type, x)
        if isinstance(x, bool) or not float(x).is_integer():
            raise HopsError(400, f"{h.name}: expects an integer, got {payload!r:.40}")
        return int(x)
    if t == "bool":
        if isinstance(payload, bool):
            return payload
        if isinstance(payload, str) and payload.strip().lower() in ("true", "false"):
            return payload.strip().lower() == "true"
        raise HopsError(400, f"{h.name}: expects true or false, got {payload!r:.40}")
    text = payload if isinstance(payload, str) else json.dumps(payload)
    if t == "str":
        return text
    import yaml  # "yaml": a value written like --set NODE.PARAM=VALUE

    if P._depth_exceeded(text):
        raise HopsError(400, f"{h.name}: the value nests deeper than {P.MAX_DEPTH} levels")
    try:
        return yaml.safe_load(text)
    except RecursionError:
        raise HopsError(400, f"{h.name}: the value nests too deeply") from None
    except yaml.YAMLError as exc:
        raise HopsError(400, f"{h.name}: not a YAML/JSON value: {str(exc)[:200]}") from None


def translate(comp: Component, req: SolveRequest,
              warn: Callable[[str], None] | None = None) -> tuple[dict, dict]:
    """The request's values as the engine's ``inputs`` (port values) and ``overrides``.
    Unknown names are Hops' "Bad inputs" (it re-reads the description); bad values raise
    HopsError 400 naming the input."""
    unknown = [n for n in req.values if comp.input(n) is None]
    if unknown:
        raise HopsError(500, "Bad inputs", f"graph {comp.name!r} has no input "
                        f"{', '.join(map(repr, unknown[:5]))}: the component is out of date "
                        "(Hops re-reads the description)")
    ctx = InteropContext(unit=req.unit, tolerance=req.tolerance, warn=warn)
    inputs: dict[str, Any] = {}
    overrides: dict[str, Any] = {}
    for name, branches in req.values.items():
        h = comp.input(name)
        items = [it for _, its in branches for it in its]
        if not items:
            continue  # empty: the graph's default
        if h.access == "item" and len(items) > 1:
            raise HopsError(400, f"{name}: expects one value, got {len(items)} (Hops solves "
                                 "once per item when an item input gets a list)")
        if h.port_item is not None:
            it = interop_for(TARGET, h.port_item)
            try:
                vals = [it.decode(items, ctx)] if it.gather else \
                    [it.decode([x], ctx) for x in items]
            except (ValueError, TypeError, KeyError) as exc:
                raise HopsError(400, f"{name}: cannot read the {h.param_type.lower()}: "
                                     f"{P._short(exc)}") from None
            cls = TYPE_REGISTRY[h.port_item]
            bad = [type(v).__name__ for v in vals if not isinstance(v, cls)]
            if bad:
                raise HopsError(400, f"{name}: expects {h.port_item}, got {bad[0]}")
            value: Any = vals if h.access == "list" and not it.gather else vals[0]
        elif h.points:
            value = [_point(name, t, p, req.unit) for t, p in items]
        else:
            vals = [_convert(h, t, p) for t, p in items]
            value = vals if h.access == "list" else vals[0]
        if h.kind == "input" and h.port_item is not None:
            inputs[h.target] = value
        else:
            overrides[h.target] = value
    return inputs, overrides


# ---------------------------------------------------------------------------------------------
# responses
def _data_string(hops_type: str, payload: Any) -> str:
    """An item's ``data``: text as it is (Hops trims quotes and shows the rest; JSON escapes
    would show as backslashes), numbers as invariant JSON numbers, the rest as JSON."""
    if hops_type == "System.String":
        return str(payload)
    if hops_type == "System.Double":
        return repr(float(payload))
    if hops_type == "System.Boolean":
        return "true" if payload else "false"
    if hops_type == "System.Int32":
        return str(int(payload))
    return json.dumps(payload, separators=(",", ":"), allow_nan=False)


def summary(v: Any, depth: int = 0) -> str:
    """A one-line description of any value (for types with no Rhino form)."""
    import numpy as np

    if isinstance(v, PortType):
        if depth > 1:
            return v.type_name
        fields = ", ".join(f"{k}={summary(x, depth + 1)}" for k, x in v._fields().items())
        return f"{v.type_name}({fields})"[:2000]
    if isinstance(v, np.ndarray):
        return f"{v.dtype}[{'x'.join(map(str, v.shape))}]"
    if isinstance(v, (list, tuple)):
        if len(v) > 4 or depth > 1:
            return f"[{len(v)} items]"
        return "[" + ", ".join(summary(x, depth + 1) for x in v) + "]"
    if isinstance(v, dict):
        return f"{{{len(v)} keys}}" if depth else json.dumps(jsonable(v, "repr"))[:400]
    return json.dumps(jsonable(v, "repr"))[:400]


def _encode(v: Any, t: str, ctx: InteropContext) -> list[list[tuple[str, Any]]]:
    """A value of fabflow type ``t`` as branches of (Hops type, payload) items."""
    if hasattr(v, "item") and hasattr(v, "dtype") and getattr(v, "ndim", 1) == 0:
        v = v.item()  # a numpy scalar
    if t in _BUILTIN:
        hops_type = _BUILTIN[t][1]
        if t == "float" and not (isinstance(v, (int, float)) and math.isfinite(float(v))):
            return [[("System.String", summary(v))]]
        return [[(hops_type, v)]]
    if isinstance(v, PortType):
        it = interop_for(TARGET, type(v))
        if it is not None:
            return it.encode(v, ctx)
    if isinstance(v, (bool, int, float, str)):
        tn = type_name_of(type(v))
        return _encode(v, tn, ctx)
    return [[("System.String", summary(v))]]


def _output_tree(o: HopsOutput, value: Any, ctx: InteropContext) -> dict[str, list]:
    tree: dict[str, list] = {}
    if is_list_type(o.type) and hasattr(value, "tolist") and hasattr(value, "dtype"):
        value = value.tolist()  # a numpy array for a list[float] output
    if is_list_type(o.type) and isinstance(value, (list, tuple)):
        item = list_item_type(o.type)
        if item in _BUILTIN:  # a list of numbers: one branch
            tree["{0}"] = [_item(t, p) for v in value for br in _encode(v, item, ctx)
                           for t, p in br]
            return tree
        for i, v in enumerate(value):
            branches = _encode(v, item, ctx)
            for j, br in enumerate(branches):
                key = f"{{{i}}}" if len(branches) == 1 else f"{{{i};{j}}}"
                tree[key] = [_item(t, p) for t, p in br]
        return tree
    branches = _encode(value, o.type, ctx)
    for j, br in enumerate(branches):
        tree[f"{{{j}}}"] = [_item(t, p) for t, p in br]
    return tree


def _item(hops_type: str, payload: Any) -> dict:
    return {"type": hops_type, "data": _data_string(hops_type, payload)}


def build_response(comp: Component, outputs: dict[str, Any], unit: float,
                   errors: list[str] | None = None, warnings: list[str] | None = None,
                   extra: dict | None = None) -> dict:
    """The /solve answer: one ``values`` entry per output (a missing output has an empty
    tree, so that Hops keeps its outputs), ``errors`` and ``warnings`` shown on the component,
    plus ``fabflow`` (run and cache figures; Hops ignores it)."""
    errors = list(errors or [])
    warnings = list(warnings or [])
    ctx = InteropContext(unit=unit, warn=warnings.append)
    values = []
    for o in comp.outputs:
        tree: dict = {}
        if o.name in outputs:
            try:
                tree = _output_tree(o, outputs[o.name], ctx)
            except Exception as exc:  # noqa: BLE001 - one unconvertible output, not the run
                errors.append(f"output {o.name!r} cannot be sent to Rhino: "
                              f"{type(exc).__name__}: {P._short(exc)}")
                tree = {}
        values.append({"ParamName": o.name, "InnerTree": tree})
    out = {"values": values, "errors": errors, "warnings": warnings, "pointer": None}
    if extra:
        out["fabflow"] = extra
    return out
