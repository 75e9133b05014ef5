# r: websockets==13.1
# ruff: noqa: UP031  (runs in Rhino 8's CPython 3.9)
"""fabflow bridge: a Grasshopper script component for Rhino 8 (CPython 3.9).

Component inputs (add them in the script editor; type hints in brackets):
    url       [str]   server address, default ws://127.0.0.1:8765
    token     [str]   the server's --token, if any
    graph     [str]   graph name on the server (see `fabflow serve --graphs DIR`)
    mesh      [Mesh]  the mesh to send (a Brep wired in is meshed by Grasshopper)
    mesh_in   [str]   the graph input that receives the mesh, default "mesh"
    params    [str, list access]  overrides "node.param=value" (value is JSON: 0.004, true)
    run       [bool]  start a run on False -> True (a Button, or a Toggle switched on)
    auto      [bool]  rerun whenever an input changes (the server's cache does the rest)
    cancel    [bool]  cancel the current run (on False -> True)
    weld      [float] also merge vertices closer than this (document units); 0 or empty: off
Component outputs:
    status    text: idle / running / ok / failed / cancelled / error: ...
    progress  the latest progress line (also shown under the component)
    meshes    Rhino meshes of every Mesh (or Patch) output, double-precision vertices
    curves    polylines of every Polylines output and of Frame bars
    numbers   numbers of every numeric output (branch {i}: the i-th line of `outputs`)
    outputs   every output as text (name: summary)
    log       the run's events, one per line

Everything that decides (rising edges, the auto-rerun fingerprint, the weld by position,
resuming the session after a dropped connection, results to flat arrays) is in the Rhino-free
fabflow_component.py / fabflow_bridge.py next to this file, tested against the real server.
This script only moves geometry between Rhino and flat arrays in bulk (no per-vertex Python
loop), asks Grasshopper for a new solution on the UI thread, and cancels its run when the
component is deleted. The tests run it on stand-ins for the RhinoCommon members it calls
(tests/server/test_grasshopper_component.py), not in Rhino.
"""

import ctypes
import importlib.util
import math
import os
import sys

import clr  # pythonnet, inside Rhino 8
import Grasshopper  # only available inside Rhino
import Rhino
import Rhino.Geometry as rg
import scriptcontext as sc
import System
from System.Runtime.InteropServices import GCHandle, GCHandleType

_HERE = os.environ.get("FABFLOW_GH_DIR") or os.path.join(
    os.path.expanduser("~"), "fabflow", "clients", "grasshopper")


def _load(name):
    """A module next to this script, loaded once per Rhino session (kept in sys.modules, so
    re-solving reuses its classes and the state kept in sticky)."""
    mod = sys.modules.get(name)
    if mod is None:
        path = os.path.join(_HERE, name + ".py")
        if not os.path.isfile(path):
            raise ImportError("%s not found in %s: copy clients/grasshopper there or set "
                              "FABFLOW_GH_DIR to its folder" % (name + ".py", _HERE))
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return mod


fb = _load("fabflow_bridge")
fc = _load("fabflow_component")


# -- .NET arrays <-> bytes in one block ---------------------------------------------------------
def _net_bytes(net_array, nbytes):
    """The memory of a blittable .NET array (Point3d[]: 24 bytes an item, int[]: 4) as bytes."""
    if nbytes == 0:
        return b""
    h = GCHandle.Alloc(net_array, GCHandleType.Pinned)
    try:
        return ctypes.string_at(h.AddrOfPinnedObject().ToInt64(), nbytes)
    finally:
        h.Free()


def _net_array(net_type, count, data):
    """A new .NET array of ``count`` ``net_type`` structs filled with ``data`` (bytes)."""
    a = System.Array.CreateInstance(clr.GetClrType(net_type), count)
    if count:
        h = GCHandle.Alloc(a, GCHandleType.Pinned)
        try:
            ctypes.memmove(h.AddrOfPinnedObject().ToInt64(), data, len(data))
        finally:
            h.Free()
    return a


def _unit_scale():
    """Document units -> metres (fabflow computes in SI)."""
    doc = Rhino.RhinoDoc.ActiveDoc
    if doc is None:
        return 1.0
    return Rhino.RhinoMath.UnitScale(doc.ModelUnitSystem, Rhino.UnitSystem.Meters)


def _mesh_reader(m, scale):
    """A function giving the mesh as fc.MeshData (metres): welded where vertices coincide
    (Mesh.Weld(pi): Brep-derived meshes come with the seams' vertices doubled), double
    precision, triangles, copied in bulk. Called only when the controller needs the mesh."""
    def read():
        d = m.DuplicateMesh()
        d.Vertices.UseDoublePrecisionVertices = True
        if scale != 1.0:
            d.Transform(rg.Transform.Scale(rg.Point3d.Origin, scale))
        d.Weld(math.pi)
        pts = d.Vertices.ToPoint3dArray()
        idx = d.Faces.ToIntArray(True)
        return fc.MeshData(_net_bytes(pts, 24 * pts.Length), _net_bytes(idx, 4 * idx.Length))
    return read


def _rhino_mesh(vertex_bytes, face_bytes, inv):
    m = rg.Mesh()
    m.Vertices.UseDoublePrecisionVertices = True
    m.Vertices.AddVertices(_net_array(rg.Point3d, len(vertex_bytes) // 24, vertex_bytes))
    m.Faces.AddFaces(_net_array(rg.MeshFace, len(face_bytes) // 16, face_bytes))
    if inv != 1.0:
        m.Transform(rg.Transform.Scale(rg.Point3d.Origin, inv))
    m.Normals.ComputeNormals()
    m.Compact()
    return m


def _rhino_curve(point_bytes, closed, inv):
    if closed and point_bytes:
        point_bytes = point_bytes + point_bytes[:24]
    c = rg.PolylineCurve(_net_array(rg.Point3d, len(point_bytes) // 24, point_bytes))
    if inv != 1.0:
        c.Transform(rg.Transform.Scale(rg.Point3d.Origin, inv))
    return c


def _notifier(comp):
    """Ask Grasshopper for a new solution from any thread: on the UI thread, expire the
    component, or schedule that if a solution is running right now."""
    def on_ui():
        doc = comp.OnPingDocument()
        if doc is None:
            return
        if doc.SolutionState == Grasshopper.Kernel.GH_ProcessStep.Process:
            doc.ScheduleSolution(1, lambda d: comp.ExpireSolution(False))
        else:
            comp.ExpireSolution(True)

    def notify():
        Rhino.RhinoApp.InvokeOnUiThread(System.Action(on_ui))
    return notify


def _on_removal(comp, key, ctrl):
    """When the component is deleted from the canvas: cancel its run on the server (a long
    optimisation would otherwise go on) and close the connection."""
    doc = comp.OnPingDocument()
    if doc is None:
        return False
    guid = comp.InstanceGuid

    def deleted(sender, e):
        if any(o.InstanceGuid == guid for o in e.Objects):
            ctrl.close()
            sc.sticky.pop(key, None)
            sc.sticky.pop(key + "_built", None)
    doc.ObjectsDeleted += deleted
    return True


# -- the solution --------------------------------------------------------------------------------
KEY = "fabflow_component_" + str(ghenv.Component.InstanceGuid)  # noqa: F821 (GhPython)
ctrl = sc.sticky.get(KEY)
if ctrl is None or not isinstance(ctrl, fc.Controller):
    ctrl = fc.Controller(notify=_notifier(ghenv.Component))  # noqa: F821
    ctrl.watched = False
    sc.sticky[KEY] = ctrl
if not getattr(ctrl, "watched", True):
    ctrl.watched = _on_removal(ghenv.Component, KEY, ctrl)  # noqa: F821

_in = globals().get  # an input the user did not add is simply absent
_mesh = _in("mesh")
_scale = _unit_scale()
view = ctrl.solve(url=_in("url"), token=_in("token"), graph=_in("graph"),
                  mesh=_mesh_reader(_mesh, _scale) if _mesh is not None else None,
                  mesh_in=_in("mesh_in"), params=_in("params"), run=_in("run"),
                  auto=_in("auto"), cancel=_in("cancel"),
                  weld_tolerance=(_in("weld") or 0.0) * _scale)

status = view["status"]
progress = view["progress"]
ghenv.Component.Message = view["message"]  # noqa: F821
log = view["log"]
meshes, curves, numbers, outputs = [], [], [], []
out = view["outputs"]
if out is not None:
    # Rhino geometry is built once per result (Grasshopper re-solves many times while a run
    # goes), from the flat arrays in bulk
    built = sc.sticky.get(KEY + "_built")
    if built is None or built[0] != (id(ctrl), view["result_id"], _scale):
        inv = 1.0 / _scale
        built = ((id(ctrl), view["result_id"], _scale),
                 [_rhino_mesh(vb, fb16, inv) for _, vb, fb16 in out["meshes"]],
                 [_rhino_curve(pb, closed, inv) for _, pb, closed in out["curves"]])
        sc.sticky[KEY + "_built"] = built
    meshes, curves = list(built[1]), list(built[2])
    from Grasshopper import DataTree
    from Grasshopper.Kernel.Data import GH_Path

    tree = DataTree[object]()
    for name, nums in out["numbers"]:
        tree.AddRange(nums, GH_Path(out["names"].index(name)))
    numbers = tree
    outputs = list(out["summary"])
    if view["stale"]:
        status += " (outputs: the previous inputs' result)"
