"""The Hops protocol, sans I/O: descriptions of every graph, Hops-shaped requests, rhino3dm
geometry both ways, units, and refusals (fabflow.server.hops).

Request bodies come from :mod:`.hops_requests` (built as McNeel's RemoteDefinition.cs does)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fabflow.engine.graph import load_graph
from fabflow.engine.registry import default_registry
from fabflow.engine.types import InteropContext, Report, interop_for
from fabflow.server import hops as H

from . import hops_requests as R

ROOT = Path(__file__).resolve().parents[2]
GRAPHS = sorted((ROOT / "graphs").glob("*.yaml"))

# IGH_Param.TypeName of the params Hops can create (RemoteDefinition.ParamFromIoResponseSchema)
HOPS_PARAM_TYPES = {"Arc", "Boolean", "Box", "Brep", "Circle", "Colour", "Complex", "Culture",
                    "Curve", "Field", "Geometry", "Group", "Guid", "Integer", "Interval",
                    "Interval2D", "LatLonLocation", "Line", "Matrix", "Mesh", "MeshFace",
                    "MeshParameters", "Number", "Plane", "Point", "Rectangle", "Text",
                    "StructurePath", "SubD", "Surface", "Time", "Transform", "Vector"}


@pytest.fixture(scope="module")
def registry():
    return default_registry()


def _comp(name: str, registry=None):
    g = load_graph(ROOT / "graphs" / f"{name}.yaml", registry=registry)
    return g, H.component(g, name)


# ---- descriptions ---------------------------------------------------------------------------
@pytest.mark.parametrize("path", GRAPHS, ids=[p.stem for p in GRAPHS])
def test_description_of_every_graph_is_valid(path, registry):
    g = load_graph(path, registry=registry)
    comp = H.component(g, path.stem)
    d = H.describe(comp)
    json.dumps(d, allow_nan=False)  # strict JSON: what Newtonsoft reads
    names = [i["Name"] for i in d["Inputs"]]
    assert len(names) == len(set(names)), "input names must be unique"
    assert names == d["InputNames"]
    desc = g.describe()
    # every graph input Hops can set, and every tunable param of a settable type, is offered
    offered = set(names)
    for gi in desc["inputs"]:
        assert gi["name"] in offered or gi["name"] in comp.skipped
    from fabflow.engine.graph import Ref

    for p in desc["params"]:
        bound = isinstance(g.nodes[p["node"]].params.get(p["name"]), Ref)
        assert (f"{p['node']}.{p['name']}" in offered) != bound, p  # $input-bound: the input
    for i in d["Inputs"]:
        assert i["ParamType"] in HOPS_PARAM_TYPES, i
        access = (i["AtLeast"], i["AtMost"])
        assert i["AtLeast"] in (0, 1) and i["AtMost"] in (1, H.LIST_MAX), i
        assert access != (-1, -1) and not i["TreeAccess"]
        if "Default" in i:
            dv = i["Default"]
            if isinstance(dv, dict):  # a list default: the DataTree JSON Hops parses
                assert i["AtMost"] == H.LIST_MAX and set(dv) == {"ParamName", "InnerTree"}
                items = dv["InnerTree"]["{0}"]
                vals = [float(x["data"]) for x in items]
            elif i["ParamType"] == "Number":
                assert isinstance(dv, (int, float)) and not isinstance(dv, bool)
                assert math.isfinite(dv)
                vals = [dv]
            elif i["ParamType"] == "Integer":
                assert isinstance(dv, int) and not isinstance(dv, bool)
                assert -2**31 <= dv < 2**31
                vals = [dv]
            elif i["ParamType"] == "Boolean":
                assert isinstance(dv, bool)
                vals = []
            else:
                assert i["ParamType"] == "Text" and isinstance(dv, str), i
                vals = []
            for v in vals:  # Hops refuses a value outside [Minimum, Maximum] (CheckMinMax)
                if "Minimum" in i:
                    assert v >= i["Minimum"], i
                if "Maximum" in i:
                    assert v <= i["Maximum"], i
        if "Minimum" in i and "Maximum" in i:
            assert i["Minimum"] <= i["Maximum"]
    for o in d["Outputs"]:
        assert o["ParamType"] in HOPS_PARAM_TYPES, o
    assert [o["Name"] for o in d["Outputs"]] == list(g.outputs)


def test_function_list_names_every_graph(registry):
    entries = []
    for p in GRAPHS:
        g = load_graph(p, registry=registry)
        entries.append((p.stem, H.component(g, p.stem), ""))
    entries.append(("broken", None, "line 3: bad"))
    lst = H.function_list(entries)
    assert [e["Uri"] for e in lst] == [f"/{p.stem}" for p in GRAPHS] + ["/broken"]
    assert all(isinstance(e["Name"], str) and "Inputs" in e for e in lst)
    assert "bad" in lst[-1]["Description"]


def test_fem_shell_description_maps_types_defaults_and_ranges(registry):
    _, comp = _comp("fem_shell", registry)
    d = {i["Name"]: i for i in H.describe(comp)["Inputs"]}
    assert d["surface"]["ParamType"] == "Mesh" and d["surface"]["AtLeast"] == 0
    t = d["fem.thickness"]
    assert (t["ParamType"], t["Default"], t["Minimum"], t["AtLeast"], t["AtMost"]) == \
        ("Number", 0.005, 1e-09, 0, 1)
    assert "Maximum" not in t  # Range(1e-9, None)
    m = d["fem.membrane"]
    assert m["ParamType"] == "Text" and m["Default"] == "cst" and "one of: cst, opt" in \
        m["Description"]
    assert d["fem.allow_nonmanifold"]["ParamType"] == "Boolean"
    outs = {o["Name"]: o["ParamType"] for o in H.describe(comp)["Outputs"]}
    assert outs == {"result": "Text", "von_mises": "Number", "principal_directions": "Vector",
                    "report": "Text"}


# ---- requests -------------------------------------------------------------------------------
def test_numbers_are_parsed_culture_independently(registry):
    _, comp = _comp("fem_shell", registry)
    desc = H.describe(comp)
    for x in (0.004, 1e-05, 210e9, 2.5e-07, 1.0):
        body = R.solve_body(desc, "fem_shell", {"fem.thickness": [R.item_double(x)]})
        _, ov = H.translate(comp, H.parse_solve(json.dumps(body)))
        assert ov == {"fem.thickness": x} and isinstance(ov["fem.thickness"], float)
    body = R.solve_body(desc, "fem_shell",
                        {"fem.thickness": [{"type": "System.Double", "data": "0,004"}]})
    with pytest.raises(H.HopsError) as e:
        H.translate(comp, H.parse_solve(json.dumps(body)))
    assert e.value.status == 400 and "decimal point" in e.value.messages[0]
    assert "fem.thickness" in e.value.messages[0]


def test_booleans_text_and_empty_inputs(registry):
    _, comp = _comp("fem_shell", registry)
    desc = H.describe(comp)
    body = R.solve_body(desc, "fem_shell", {"fem.allow_nonmanifold": [R.item_bool(True)],
                                            "fem.membrane": [R.item_text("opt")]})
    inputs, ov = H.translate(comp, H.parse_solve(json.dumps(body)))
    assert inputs == {} and ov == {"fem.allow_nonmanifold": True, "fem.membrane": "opt"}
    body = R.solve_body(desc, "fem_shell")  # nothing connected: every default kept
    assert H.translate(comp, H.parse_solve(json.dumps(body))) == ({}, {})


def test_list_and_yaml_params(registry):
    _, comp = _comp("frameform_stool", registry)
    desc = {i["Name"]: i for i in H.describe(comp)["Inputs"]}
    # a list of [x, y, z] (the seeds) is a Point list: picked in Rhino, model units outside
    assert desc["seeds"]["ParamType"] == "Point" and desc["seeds"]["AtMost"] > 1
    assert desc["seeds"]["AtLeast"] == 0 and "Default" not in desc["seeds"]
    assert desc["unit_load"]["ParamType"] == "Text"  # one vector of forces: YAML/JSON text
    body = R.solve_body(H.describe(comp), "frameform_stool",
                        {"seeds": [R.item_point([0.1, 0, 0.2]), R.item_point([0, 0.1, 0.2])],
                         "unit_load": [R.item_text("[0, 0, -400]")]})
    _, ov = H.translate(comp, H.parse_solve(json.dumps(body)))
    assert ov == {"seeds": [[0.1, 0, 0.2], [0, 0.1, 0.2]], "unit_load": [0, 0, -400]}
    body = R.solve_body(H.describe(comp), "frameform_stool",
                        {"seeds": [R.item_point([120.0, 0, 225.0])]}, modelunits="Millimeters")
    _, ov = H.translate(comp, H.parse_solve(json.dumps(body)))
    assert np.allclose(ov["seeds"], [[0.12, 0.0, 0.225]], rtol=0, atol=1e-15)
    no_z = {"type": "Rhino.Geometry.Point3d", "data": '{"X": 1, "Y": 2}'}
    for bad, words in ([R.item_text("[1, 2, 3]")], "expects points"), \
            ([no_z], "cannot read a point"):
        body = R.solve_body(H.describe(comp), "frameform_stool", {"seeds": bad})
        with pytest.raises(H.HopsError, match=words):
            H.translate(comp, H.parse_solve(json.dumps(body)))


def test_refusals_name_the_problem(registry):
    _, comp = _comp("fem_shell", registry)
    desc = H.describe(comp)
    cases = [
        (b"{not json", 400, "bad request JSON"),
        (b"[1, 2]", 400, "JSON object"),
        (b"\xff\xfe", 400, "UTF-8"),
        (json.dumps({"values": "x"}).encode(), 400, "values must be a list"),
        (json.dumps({"values": [{"ParamName": "a", "InnerTree": []}]}).encode(), 400,
         "InnerTree"),
        (json.dumps({"values": [{"ParamName": 3}]}).encode(), 400, "ParamName"),
        (b'{"values": [], "absolutetolerance": NaN}', 400, "NaN"),
        (b'{"values": [], "absolutetolerance": 1e999}', 400, "range of a double"),
        (b"[" * 100000 + b"]" * 100000, 400, "nested too deeply"),
        (b'{"values": [], "absolutetolerance": 1' + b"0" * 1200 + b"}", 400, "1201 digits"),
        (json.dumps({"values": [], "modelunits": "Furlongs"}).encode(), 400, "model units"),
    ]
    for body, status, text in cases:
        with pytest.raises(H.HopsError) as e:
            H.parse_solve(body)
        assert e.value.status == status and text in " ".join(e.value.messages), (body, e.value)
    # unknown input: Hops' "Bad inputs" (status 500 makes it re-read the description)
    body = R.solve_body(desc, "fem_shell")
    body["values"].append({"ParamName": "no_such", "InnerTree": {}})
    with pytest.raises(H.HopsError) as e:
        H.translate(comp, H.parse_solve(json.dumps(body)))
    assert e.value.status == 500 and e.value.messages[0] == "Bad inputs"
    # wrong types
    for name, item, text in [
        ("fem.thickness", R.item_text("thick"), "expects a number"),
        ("fem.allow_nonmanifold", R.item_text("yes"), "true or false"),
        ("surface", R.item_point((0, 0, 0)), "Rhino.Geometry.Mesh"),
        ("surface", {"type": "Rhino.Geometry.Mesh", "data": json.dumps(
            {"version": 10000, "archive3dm": 70, "opennurbs": 0, "data": "AAAAnotamesh"})},
         "cannot read the mesh"),
        ("surface", {"type": "Rhino.Geometry.Mesh", "data": "{}"}, "cannot read the mesh"),
    ]:
        body = R.solve_body(desc, "fem_shell", {name: [item]})
        with pytest.raises(H.HopsError) as e:
            H.translate(comp, H.parse_solve(json.dumps(body)))
        assert e.value.status == 400 and text in e.value.messages[0], (name, e.value.messages)
        assert name in e.value.messages[0]
    body = R.solve_body(desc, "fem_shell", {"fem.thickness": [R.item_double(0.1),
                                                              R.item_double(0.2)]})
    with pytest.raises(H.HopsError, match="expects one value"):
        H.translate(comp, H.parse_solve(json.dumps(body)))


def test_digits_inside_geometry_strings_are_not_numbers(registry):
    """Base64 mesh data holds runs such as "9e317": text, not a number beyond a double."""
    _, comp = _comp("fem_shell", registry)
    body = R.solve_body(H.describe(comp), "fem_shell")
    body["values"][0]["InnerTree"] = {"{0}": [{"type": "Rhino.Geometry.Mesh",
                                               "data": "x9e317x" + "A" * (2 << 20)}]}
    req = H.parse_solve(json.dumps(body).encode())  # a 2 MiB body: no false refusal
    assert req.values["surface"][0][1][0][1].startswith("x9e317x")


def test_yaml_values_are_bounded(registry):
    _, comp = _comp("frameform_stool", registry)
    body = R.solve_body(H.describe(comp), "frameform_stool",
                        {"unit_load": [R.item_text("[" * 500 + "]" * 500)]})
    with pytest.raises(H.HopsError, match="unit_load: the value nests deeper"):
        H.translate(comp, H.parse_solve(json.dumps(body)))


def test_token_path_prefix():
    assert H.split_token_path("/t/abc/fem_shell") == ("abc", "/fem_shell")
    assert H.split_token_path("t/abc/sub/x") == ("abc", "/sub/x")
    assert H.split_token_path("/t/abc") == ("abc", "/")
    assert H.split_token_path("fem_shell") == (None, "/fem_shell")


# ---- geometry through rhino3dm ----------------------------------------------------------------
def _stool():
    from fabflow.nodes.mesh.primitives import stool

    m = stool(resolution=24)
    return m.vertices, m.faces


def test_mesh_round_trip_through_rhino3dm_is_exact():
    import rhino3dm

    import fabflow.nodes  # noqa: F401 - registers the interop
    from fabflow.nodes.types import Mesh

    V, F = _stool()
    m = Mesh(V, F)
    it = interop_for("rhino", Mesh)
    (t, payload), = it.encode(m, InteropContext())[0]
    assert t == "Rhino.Geometry.Mesh" and set(payload) == {"version", "archive3dm",
                                                           "opennurbs", "data"}
    obj = rhino3dm.CommonObject.Decode(payload)  # what Rhino gets, double precision
    W, G = R.mesh_arrays(obj)
    assert np.array_equal(W, m.vertices) and np.array_equal(G[:, :3], m.faces)
    back = it.decode([(t, json.loads(json.dumps(payload)))], InteropContext())
    assert np.array_equal(back.vertices, m.vertices) and np.array_equal(back.faces, m.faces)
    # millimetres: coordinates 1000x on the Rhino side, back to metres on ours
    (t, payload), = it.encode(m, InteropContext(unit=1e-3))[0]
    W, _ = R.mesh_arrays(rhino3dm.CommonObject.Decode(payload))
    np.testing.assert_allclose(W, m.vertices * 1000, rtol=1e-15, atol=1e-12)
    back = it.decode([(t, payload)], InteropContext(unit=1e-3))
    np.testing.assert_allclose(back.vertices, m.vertices, rtol=1e-15, atol=1e-15)


def test_mesh_from_hops_quads_split_and_seams_welded():
    import fabflow.nodes  # noqa: F401
    from fabflow.nodes.types import Mesh

    # two quads side by side, as a Brep mesh comes: each face with its own corner vertices
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                  [1, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0]], float) * 1000  # mm
    F = np.array([[0, 1, 2, 3], [4, 5, 6, 7]])
    item = R.item_mesh(V, F)
    warnings = []
    payload = H._payload(item["type"], item["data"])
    m = interop_for("rhino", Mesh).decode([(item["type"], payload)],
                                          InteropContext(unit=1e-3, tolerance=0.001,
                                                         warn=warnings.append))
    assert m.n_faces == 4 and m.n_vertices == 6  # 2 seam vertices welded, quads split
    np.testing.assert_allclose(m.vertices.max(axis=0), [2, 1, 0])
    assert any("welded 2" in w for w in warnings) and any("2 quads" in w for w in warnings)
    # the welded mesh is one connected sheet: 7 edges... interior edge shared by 2 faces
    edges = np.sort(np.concatenate([m.faces[:, [0, 1]], m.faces[:, [1, 2]],
                                    m.faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).sum() == 3  # two quad diagonals and the seam


def test_outputs_frame_planes_report_and_lists():
    import rhino3dm

    import fabflow.nodes  # noqa: F401
    from fabflow.nodes.frame.types import cantilever
    from fabflow.nodes.sculpt.types import ToolPoses

    fr = cantilever(1.0, 3)
    ctx = InteropContext(unit=1e-3)
    branches = interop_for("rhino", type(fr)).encode(fr, ctx)
    assert len(branches) == 2 and len(branches[1]) == 1
    curves = [rhino3dm.CommonObject.Decode(p) for _, p in branches[0]]
    assert all(isinstance(c, rhino3dm.PolylineCurve) for c in curves)
    n_seg = sum(c.PointCount - 1 for c in curves)
    assert n_seg == fr.n_bars  # every bar drawn once
    tubes = rhino3dm.CommonObject.Decode(branches[1][0][1])
    W, _ = R.mesh_arrays(tubes)
    lo = fr.nodes.min(axis=0) * 1000
    assert W.min(axis=0)[0] <= lo[0] + 1e-6  # in millimetres
    # tool poses: planes, Z = the surface normal, one branch per path
    fr3 = np.stack([np.eye(3)[:, [2, 0, 1]]] * 3)  # columns n=z, f=x, a=y
    tp = ToolPoses(np.array([[0, 0, 0.1], [0.01, 0, 0.1], [0, 0.02, 0.1]]), fr3,
                   np.array([0, 0, 1]), np.array([0, 0, 0]))
    b = interop_for("rhino", ToolPoses).encode(tp, ctx)
    assert [len(x) for x in b] == [2, 1]
    t, plane = b[0][1]
    assert t == "Rhino.Geometry.Plane"
    assert plane["Origin"] == {"X": 10.0, "Y": 0.0, "Z": 100.0}
    assert plane["ZAxis"] == {"X": 0.0, "Y": 0.0, "Z": 1.0}
    assert plane["XAxis"] == {"X": 1.0, "Y": 0.0, "Z": 0.0}
    # a report as lines of text
    rep = Report("check", {"mass_kg": 2.5, "mode": "yield"},
                 {"reach": {"passed": False, "margin": -0.1}})
    lines = [p for _, p in interop_for("rhino", Report).encode(rep, ctx)[0]]
    assert lines[0] == "check: FAIL" and "mass_kg = 2.5" in lines
    assert "mode = yield" in lines  # unquoted: Hops trims quotes at both ends of a text
    assert "FAIL reach: margin=-0.1" in lines


def test_response_shapes_and_missing_outputs(registry):
    g, comp = _comp("fem_shell", registry)
    rep = Report("r", {"a": 1})
    out = H.build_response(comp, {"report": rep, "von_mises": None}, 1.0,
                           errors=["node 'fem' failed: x"], extra={"cache": "1 of 2"})
    assert [v["ParamName"] for v in out["values"]] == list(g.outputs)
    trees = {v["ParamName"]: v["InnerTree"] for v in out["values"]}
    assert trees["result"] == {} and trees["principal_directions"] == {}
    assert trees["report"]["{0}"][0] == {"type": "System.String", "data": "r: PASS"}
    assert out["errors"] == ["node 'fem' failed: x"] and out["fabflow"] == {"cache": "1 of 2"}
    json.dumps(out, allow_nan=False)


def test_list_outputs_are_branches():
    comp = H.Component("x", "x", "", [], [H.HopsOutput("reports", "list[Report]", "Text", ""),
                                          H.HopsOutput("xs", "list[float]", "Number", ""),
                                          H.HopsOutput("n", "int", "Integer", "")], [])
    out = H.build_response(comp, {"reports": [Report("a"), Report("b")],
                                  "xs": np.array([0.1, 2.0]), "n": np.int64(3)}, 1.0)
    t = {v["ParamName"]: v["InnerTree"] for v in out["values"]}
    assert list(t["reports"]) == ["{0}", "{1}"] and t["reports"]["{1}"][0]["data"] == "b: PASS"
    assert t["xs"] == {"{0}": [R.item_double(0.1), R.item_double(2.0)]}
    assert t["n"] == {"{0}": [{"type": "System.Int32", "data": "3"}]}


def test_units():
    assert H.unit_scale("Millimeters") == (1e-3, None)
    assert H.unit_scale("Inches") == (0.0254, None)
    assert H.unit_scale(None) == (1.0, None)
    s, w = H.unit_scale("None")
    assert s == 1.0 and "metres" in w
    with pytest.raises(H.HopsError):
        H.unit_scale("Cubits")


def test_curves_in_and_out():
    import rhino3dm

    import fabflow.nodes  # noqa: F401
    from fabflow.nodes.types import Polylines

    it = interop_for("rhino", Polylines)
    pl = Polylines([np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]]),
                    np.array([[0, 0, 1], [0.5, 0.25, 1]])], [True, False])
    ctx = InteropContext(unit=1e-3)
    items = it.encode(pl, ctx)[0]
    c0 = rhino3dm.CommonObject.Decode(items[0][1])
    assert c0.PointCount == 4 and c0.IsClosed  # closed: the first point repeated, in mm
    assert (c0.Point(1).X, c0.Point(3).X) == (1000.0, 0.0)
    circle = rhino3dm.Circle(rhino3dm.Point3d(0, 0, 0), 10.0).ToNurbsCurve()  # a 10 mm circle
    back = it.decode(items + [("Rhino.Geometry.NurbsCurve", circle.Encode())], ctx)
    assert back.closed == [True, False, True]
    np.testing.assert_array_equal(back.lines[0], pl.lines[0])
    np.testing.assert_array_equal(back.lines[1], pl.lines[1])
    np.testing.assert_allclose(np.linalg.norm(back.lines[2], axis=1), 0.01, rtol=1e-12)
    with pytest.raises(ValueError, match="expected curves"):
        it.decode([("Rhino.Geometry.Mesh", {})], ctx)


def test_a_polylines_input_gathers_the_curves_of_its_list():
    import fabflow.nodes  # noqa: F401
    from fabflow.engine.graph import parse_graph
    from fabflow.nodes.types import Polylines

    from .conftest import make_registry

    g = parse_graph("fabflow: 1\nname: cur\ninputs:\n  curves: {type: Polylines}\nnodes:\n"
                    "  same: {type: bt.identity, in: {x: $curves}}\noutputs:\n  out: same\n",
                    registry=make_registry())
    comp = H.component(g, "cur")
    d = H.describe(comp)["Inputs"][0]
    assert (d["Name"], d["ParamType"], d["AtLeast"], d["AtMost"]) == ("curves", "Curve", 1,
                                                                      H.LIST_MAX)
    it = interop_for("rhino", Polylines)
    lines = [np.array([[0, 0, 0], [1, 0, 0]]), np.array([[0, 1, 0], [1, 1, 0], [1, 2, 0]])]
    items = [{"type": t, "data": json.dumps(p)}
             for t, p in it.encode(Polylines(lines, [False, False]), InteropContext())[0]]
    body = R.solve_body(H.describe(comp), "cur", {"curves": items})
    inputs, ov = H.translate(comp, H.parse_solve(json.dumps(body)))
    assert ov == {} and isinstance(inputs["curves"], Polylines)
    assert len(inputs["curves"].lines) == 2
    np.testing.assert_array_equal(inputs["curves"].lines[1], lines[1])


# ---- every example graph, both directions, without running it ----------------------------
def _example(t: str):
    """A value of fabflow type ``t`` (its registered example; a list of two for list[X])."""
    from fabflow.engine.graph import is_list_type, list_item_type
    from fabflow.engine.types import EXAMPLES

    if is_list_type(t):
        one = _example(list_item_type(t))
        return None if one is None else [one, _example(list_item_type(t))]
    builtin = {"float": 0.25, "int": 3, "bool": True, "str": "text"}
    if t in builtin:
        return builtin[t]
    return EXAMPLES[t]() if t in EXAMPLES else None


@pytest.mark.parametrize("path", GRAPHS, ids=[p.stem for p in GRAPHS])
def test_every_graph_solves_through_hops_shaped_bodies(path, registry):
    """For every example graph, without the minutes a real run takes (fem_shell, mesh_info and
    the stool run for real in test_hops_http): (1) Hops' body with nothing connected, and with
    every offered input sent back at its Default (what an unconnected Hops input does), becomes
    a run the engine accepts (Engine.explain: validated, keys made, nothing run) and keeps
    every value the graph has; (2) a value of every output's type goes through build_response
    as strict JSON whose geometry rhino3dm decodes again."""
    import rhino3dm

    from fabflow.engine.run import Engine

    g = load_graph(path, registry=registry)
    comp = H.component(g, path.stem)
    d = H.describe(comp)
    empty = H.parse_solve(json.dumps(R.solve_body(d, path.stem)))
    assert H.translate(comp, empty) == ({}, {})
    echoed = {}
    for i in d["Inputs"]:
        dv = i.get("Default")
        if dv is None:
            continue
        if isinstance(dv, dict):
            echoed[i["Name"]] = dv["InnerTree"]["{0}"]
        else:
            item = {"Number": R.item_double, "Integer": R.item_int, "Boolean": R.item_bool,
                    "Text": R.item_text}[i["ParamType"]](dv)
            echoed[i["Name"]] = [item]
    inputs, overrides = H.translate(comp, H.parse_solve(json.dumps(
        R.solve_body(d, path.stem, echoed))))
    described = {f"{p['node']}.{p['name']}": p["default"] for p in g.describe()["params"]}
    for k, v in overrides.items():
        if k in described and not isinstance(described[k], (dict, list)):
            assert v == described[k], (k, v, described[k])  # a Default echoed back is the same
    required = [i["Name"] for i in d["Inputs"] if i["AtLeast"] == 1]
    if required:  # a subgraph's own inputs (frameform_optimize): the engine names each one
        from fabflow.engine.graph import GraphError

        with pytest.raises(GraphError) as ei:
            Engine().explain(g, inputs, overrides)
        assert all(f"graph input {n!r}" in str(ei.value) for n in required), str(ei.value)
    else:
        assert Engine().explain(g, inputs, overrides), "the engine accepted the run"

    outputs = {}
    for o in g.describe()["outputs"]:
        v = _example(str(o["type"]))
        if v is not None:
            outputs[o["name"]] = v
    assert outputs or not g.outputs
    out = H.build_response(comp, outputs, 1.0)
    assert out["errors"] == [], out["errors"]
    json.dumps(out, allow_nan=False)
    n_geometry = 0
    for entry in out["values"]:
        for items in entry["InnerTree"].values():
            for it in items:
                assert isinstance(it["data"], str), it
                if it["type"].startswith("Rhino.Geometry.") and it["type"] not in (
                        "Rhino.Geometry.Point3d", "Rhino.Geometry.Vector3d",
                        "Rhino.Geometry.Plane"):
                    assert rhino3dm.CommonObject.Decode(json.loads(it["data"])) is not None, it
                    n_geometry += 1
    if any(o.param_type in ("Mesh", "Curve", "Geometry") for o in comp.outputs
           if o.name in outputs):
        assert n_geometry > 0
