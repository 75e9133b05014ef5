# r: websockets==13.1
# ruff: noqa: UP031  (runs in Rhino 8's CPython 3.9)
"""fabflow bridge: a Grasshopper script component for Rhino 8 (CPython 3).

Component inputs (add them in the script editor; type hints in brackets):
    url       [str]   server address, default ws://127.0.0.1:8765
    token     [str]   the server's --token, if any
    graph     [str]   graph name on the server (see `fabflow serve --graphs DIR`)
    mesh      [Mesh]  the mesh to send
    mesh_in   [str]   the graph input that receives the mesh, default "mesh"
    params    [str, list access]  overrides "node.param=value" (value is JSON: 0.004, true)
    run       [bool]  start a run (a button or a toggle)
    cancel    [bool]  cancel the current run
Component outputs:
    status    text: idle / running / ok / failed / cancelled / error
    progress  the latest progress line (also shown under the component)
    meshes    Rhino meshes of every Mesh (or Patch) output
    curves    polylines of every Polylines output
    numbers   numbers of every numeric output (one branch per output)
    outputs   every output as text (name: summary)
    log       the run's events, one per line

The run happens in a background thread so Rhino stays responsive; when it ends the component
re-solves itself and shows the results. The connection is kept between solutions, so the
server's session cache makes re-runs incremental (moving one slider recomputes only what lies
downstream of it). Geometry is converted from the document's units to metres and back.

The Rhino-free part (message building, array packing, decoding) lives in fabflow_bridge.py next
to this file and is tested against the real server; this adapter is NOT tested outside Rhino.
"""

import importlib.util
import json
import os
import sys
import threading
import time

import Grasshopper  # noqa: F401  (only available inside Rhino)
import Rhino
import Rhino.Geometry as rg
import scriptcontext as sc

_HERE = os.environ.get("FABFLOW_GH_DIR") or os.path.join(
    os.path.expanduser("~"), "fabflow", "clients", "grasshopper")


def _load_bridge():
    """fabflow_bridge.py from _HERE, executed once per Rhino session as an import would be
    (kept in sys.modules, so re-solving the component reuses its module and classes)."""
    mod = sys.modules.get("fabflow_bridge")
    if mod is None:
        spec = importlib.util.spec_from_file_location(
            "fabflow_bridge", os.path.join(_HERE, "fabflow_bridge.py"))
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        sys.modules["fabflow_bridge"] = mod
    return mod


fb = _load_bridge()

KEY = "fabflow_bridge_" + str(ghenv.Component.InstanceGuid)  # noqa: F821 (GhPython global)
if KEY not in sc.sticky:
    sc.sticky[KEY] = {"thread": None, "client": None, "result": None, "error": None,
                      "progress": "", "run_id": None, "log": [], "last_expire": 0.0}
state = sc.sticky[KEY]


def _unit_scale():
    doc = Rhino.RhinoDoc.ActiveDoc
    if doc is None:
        return 1.0
    return Rhino.RhinoMath.UnitScale(doc.ModelUnitSystem, Rhino.UnitSystem.Meters)


def mesh_to_lists(m, scale):
    m = m.DuplicateMesh()
    m.Faces.ConvertQuadsToTriangles()
    verts = [(v.X * scale, v.Y * scale, v.Z * scale) for v in m.Vertices]
    faces = [(f.A, f.B, f.C) for f in m.Faces]
    return verts, faces


def lists_to_mesh(verts, faces, scale):
    m = rg.Mesh()
    inv = 1.0 / scale
    for x, y, z in verts:
        m.Vertices.Add(x * inv, y * inv, z * inv)
    for a, b, c in faces:
        m.Faces.AddFace(int(a), int(b), int(c))
    m.Normals.ComputeNormals()
    m.Compact()
    return m


def lists_to_curve(points, closed, scale):
    inv = 1.0 / scale
    pts = [rg.Point3d(p[0] * inv, p[1] * inv, p[2] * inv) for p in points]
    if closed and pts:
        pts.append(pts[0])
    return rg.PolylineCurve(pts)


def _parse_params(items):
    out = {}
    for it in items or []:
        if not it or "=" not in it:
            continue
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = json.loads(v)
        except ValueError:
            out[k.strip()] = v.strip()
    return out


def _expire(min_gap=0.0):
    now = time.time()
    if now - state["last_expire"] < min_gap:
        return
    state["last_expire"] = now
    comp = ghenv.Component  # noqa: F821
    doc = comp.OnPingDocument()
    if doc is not None:
        doc.ScheduleSolution(10, lambda d: comp.ExpireSolution(False))


def _on_event(m):
    t = m.get("type")
    if t == "node_progress":
        state["progress"] = "%s %3.0f%% %s" % (m["node"], 100 * m["fraction"],
                                               m.get("message") or "")
        _expire(0.25)
    elif t in ("node_finished", "node_failed", "node_skipped", "warning", "cancelled"):
        line = "%s %s %s" % (t, m.get("node") or "", m.get("error") or m.get("message") or "")
        state["log"].append(line.strip())
        state["progress"] = line.strip()
        _expire(0.25)


def _worker(url, token, graph, inputs, overrides):
    try:
        client = state["client"]
        if client is None:
            client = fb.BridgeClient(url, token or None)
            state["client"] = client
        res = client.run(graph, inputs=inputs, overrides=overrides, run_id=state["run_id"],
                         on_event=_on_event)
        state["result"] = res
        state["error"] = res.get("error")
    except Exception as exc:  # noqa: BLE001 - shown on the component
        state["error"] = "%s: %s" % (type(exc).__name__, exc)
        try:
            if state["client"] is not None:
                state["client"].close()
        except Exception:  # noqa: BLE001
            pass
        state["client"] = None
    finally:
        state["thread"] = None
        _expire()


# -- the solution ------------------------------------------------------------------------------
_url = url or "ws://127.0.0.1:8765"  # noqa: F821 (component inputs are globals)
_scale = _unit_scale()

if cancel and state["thread"] is not None and state["client"] is not None:  # noqa: F821
    try:
        state["client"].cancel(state["run_id"])
    except Exception as exc:  # noqa: BLE001
        state["error"] = str(exc)

if run and state["thread"] is None:  # noqa: F821
    _inputs = {}
    if mesh is not None:  # noqa: F821
        v, f = mesh_to_lists(mesh, _scale)  # noqa: F821
        _inputs[mesh_in or "mesh"] = fb.pack_mesh(v, f)  # noqa: F821
    state["run_id"] = "gh-%d" % int(time.time() * 1000)
    state["result"] = None
    state["error"] = None
    state["log"] = []
    state["progress"] = "starting"
    th = threading.Thread(target=_worker, args=(_url, token, graph, _inputs,  # noqa: F821
                                                _parse_params(params)))  # noqa: F821
    th.daemon = True
    state["thread"] = th
    th.start()

res = state["result"]
if state["thread"] is not None:
    status = "running"
elif state["error"] and not res:
    status = "error: " + state["error"]
elif res is None:
    status = "idle"
else:
    status = "cancelled" if res["cancelled"] else ("ok" if res["ok"] else "failed")
    if res.get("error"):
        status += ": " + res["error"]

progress = state["progress"]
ghenv.Component.Message = (progress or status)[:40]  # noqa: F821
meshes, curves, numbers, outputs = [], [], [], []
if res:
    from Grasshopper import DataTree
    from Grasshopper.Kernel.Data import GH_Path

    tree = DataTree[object]()
    for i, (name, value) in enumerate(sorted(res["outputs"].items())):
        ml = fb.mesh_lists(value)
        if ml is not None:
            meshes.append(lists_to_mesh(ml[0], ml[1], _scale))
        items = value if isinstance(value, list) else [value]
        for item in items:
            ml = fb.mesh_lists(item)
            if ml is not None and item is not value:
                meshes.append(lists_to_mesh(ml[0], ml[1], _scale))
            pl = fb.polylines_lists(item)
            if pl is not None:
                curves.extend(lists_to_curve(p, c, _scale) for p, c in pl)
        nums = fb.numbers(value)
        if nums is not None:
            tree.AddRange(nums, GH_Path(i))
        outputs.append("%s: %s" % (name, type(value).__name__ if not isinstance(value, dict)
                                   else value.get("type")))
    numbers = tree
log = list(state["log"])
