"""Node wrappers of the fem domain (registered through the fabflow.nodes entry point).

``fem.supports`` and ``fem.loads`` turn selectors and load items (dicts, settable in YAML) into
:class:`Supports` / :class:`Loads`; ``fem.shell`` runs the linear facet-shell analysis (OPT or
CST membrane + DKT bending, see :mod:`.element`) for every load case.

YAML, the thesis's stool (1500 N down on the top ring, fixed lowest ring)::

    fem:
      type: fem.shell
      in: {mesh: $surface}
      params: {thickness: 0.005, supports_preset: stool, loads_preset: stool}

or explicitly::

    supports: {type: fem.supports, in: {mesh: $surface},
               params: {select: lowest, axis: z, kind: fixed}}
    loads:    {type: fem.loads, in: {mesh: $surface},
               params: {cases: [{name: top, loads: [{type: total_force, force: [0, 0, -1500],
                                                    select: highest, axis: z}]}]}}
    fem:      {type: fem.shell, in: {mesh: $surface, supports: supports, loads: loads}}
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Literal

import numpy as np

from fabflow.engine import Context, NodeError, Range, node
from fabflow.engine.types import Report
from fabflow.nodes.nodekit import kernel_errors
from fabflow.nodes.types import Mesh, ScalarField, VectorField

from .loads import LOAD_PRESETS
from .shell import analyze, build_loads, build_supports, equilibrium_checks, shell_inputs
from .supports import SUPPORT_PRESETS
from .types import LAYERS, Loads, ShellResult, Supports

__all__ = ["supports", "loads", "shell", "ShellOutputs"]

SupportPreset = Literal["none", "lowest_ring_fixed", "lowest_ring_pinned", "stool", "table",
                        "wall", "wall_cantilever"]
LoadPreset = Literal["none", "stool", "table", "wall", "wall_shear", "wall_cantilever",
                     "wall_all", "self_weight"]


def _support_specs(preset: str, select: str, axis: str, tol, kind: str, dofs, box, ids, points,
                   loop, specs) -> list[dict]:
    out: list[dict] = []
    if preset != "none":
        out += [dict(s) for s in SUPPORT_PRESETS[preset]]
    elif select != "none":
        spec = {"select": select, "axis": axis, "kind": kind}
        for k, v in (("tol", tol), ("dofs", dofs), ("box", box), ("ids", ids),
                     ("points", points), ("loop", loop)):
            if v is not None:
                spec[k] = v
        out.append(spec)
    for s in specs or []:
        if not isinstance(s, dict):
            raise NodeError(f"fem.supports: every entry of specs must be a mapping, got {s!r}")
        out.append(dict(s))
    return out


@node("fem.supports", version=1)
def supports(mesh: Mesh, *,
             preset: SupportPreset = "none",
             select: Literal["lowest", "highest", "boundary", "box", "ids", "points",
                             "all", "none"] = "lowest",
             axis: Literal["x", "y", "z"] = "z",
             tol: float = None,
             kind: Literal["fixed", "pinned", "roller", "symmetry"] = "fixed",
             dofs: list = None,
             box: list = None,
             ids: list = None,
             points: list = None,
             loop: int | str = None,
             specs: list = None,
             ctx: Context | None = None) -> Supports:
    """Fixed or pinned vertex sets of a shell, chosen by selectors.

    preset: a named support set (stool/table/wall: fixed lowest ring; wall_cantilever: fixed
        at the x-minimum side); "none" builds one set from the params below
    select: lowest/highest (within tol of the min/max along axis), boundary (a loop), box,
        ids, points (snapped to the nearest vertices), all, or none (only specs/preset)
    axis: coordinate axis of lowest/highest, roller and symmetry supports
    tol: metres; default 1e-6 of the bounding-box diagonal (lowest/highest) or none (points)
    kind: fixed (6 DOF), pinned (translations), roller (translation along axis), symmetry
        (plane normal to axis)
    dofs: per-DOF mask instead of kind: names (ux uy uz rx ry rz) or six 0/1 entries
    box: [[xmin, ymin, zmin], [xmax, ymax, zmax]] for select: box
    ids: vertex ids for select: ids
    points: [[x, y, z], ...] for select: points
    loop: boundary loop: an index (longest first), lowest, highest or all
    specs: further support specs (mappings with the keys above), combined with the preset or
        the set the params above describe
    """
    ctx = ctx or Context()
    all_specs = _support_specs(preset, select, axis, tol, kind, dofs, box, ids, points,
                               None if loop is None else (int(loop) if str(loop).isdigit()
                                                          else loop), specs)
    with kernel_errors():
        s = build_supports(mesh.vertices, mesh.faces, all_specs)
    ctx.log.info("fem.supports: %d vertices, %d fixed DOFs", int(s.fixed.any(1).sum()),
                 int(s.fixed.sum()))
    return s


@node("fem.loads", version=1)
def loads(mesh: Mesh, *,
          preset: LoadPreset = "none",
          cases: list = None,
          name: str = "load",
          force: list = None,
          select: Literal["lowest", "highest", "boundary", "box", "ids", "points",
                          "all"] = "highest",
          axis: Literal["x", "y", "z"] = "z",
          tol: float = None,
          pressure: float = 0.0,
          self_weight: bool = False,
          ctx: Context | None = None) -> Loads:
    """Load cases on a shell mesh; each case gets its own results in fem.shell.

    preset: named cases — stool/table: 1500 N down spread over the top ring; wall: 300 N down
        on the top edge; wall_shear: 300 N along +x on the top edge; wall_cantilever: 300 N
        down on the x-maximum side; wall_all: vertical and shear cases; self_weight
    cases: list of {name, loads: [items]}; item types self_weight, area_load, pressure,
        total_force, point, line, nodal (see fabflow.nodes.fem.loads); added after the preset
    name: name of the single case built from force/pressure/self_weight
    force: total force [fx, fy, fz] (N) spread over the vertices chosen by select/axis/tol
    select: selector of the force's vertices (see fem.supports)
    axis: axis of select
    tol: selector tolerance (m)
    pressure: N/m² along the face normals (0: none)
    self_weight: add density·thickness·g·area (density/thickness are fem.shell params)
    """
    ctx = ctx or Context()
    all_cases: list[dict] = []
    if preset != "none":
        all_cases += [dict(c) for c in LOAD_PRESETS[preset]]
    items: list[dict] = []
    if force is not None:
        it = {"type": "total_force", "force": list(force), "select": select, "axis": axis}
        if tol is not None:
            it["tol"] = tol
        items.append(it)
    if pressure:
        items.append({"type": "pressure", "p": float(pressure)})
    if self_weight:
        items.append({"type": "self_weight"})
    if items:
        all_cases.append({"name": name, "loads": items})
    for c in cases or []:
        if not isinstance(c, dict):
            raise NodeError(f"fem.loads: every case must be a mapping {{name, loads}}, got {c!r}")
        all_cases.append(dict(c))
    if not all_cases:
        raise NodeError("fem.loads: no load case; give a preset, cases, force, pressure or "
                        "self_weight: true")
    names = [str(c.get("name", f"case{i}")) for i, c in enumerate(all_cases)]
    if len(set(names)) != len(names):
        raise NodeError(f"fem.loads: case names must be unique, got {names}")
    with kernel_errors():
        out = build_loads(mesh.vertices, mesh.faces, all_cases)
    if not np.any(out.nodal) and not np.any(out.gravity):
        ctx.warn("fem.loads: every load case is zero")
    return out


@dataclasses.dataclass
class ShellOutputs:
    """Ports of fem.shell (single-case ports show the primary case and the chosen layer)."""

    result: ShellResult
    displacements: VectorField
    rotations: VectorField
    von_mises: ScalarField
    von_mises_faces: ScalarField
    envelope: ScalarField
    sigma1: ScalarField
    sigma2: ScalarField
    principal_directions: VectorField
    stress_tensors: np.ndarray
    guidance: np.ndarray
    vertex_frames: np.ndarray
    reactions: VectorField
    report: Report


@node("fem.shell", version=1)
def shell(mesh: Mesh, supports: Supports = None, loads: Loads = None, *,
          E: Annotated[float, Range(1.0, None)] = 210e9,
          nu: Annotated[float, Range(-0.99, 0.4999)] = 0.3,
          thickness: Annotated[float, Range(1e-9, None)] = 0.005,
          density: Annotated[float, Range(0.0, None)] = 7850.0,
          drill: Annotated[float, Range(0.0, 1.0)] = 1e-3,
          membrane: Literal["cst", "opt"] = "cst",
          layer: Literal["mid", "top", "bottom"] = "mid",
          case: str = "",
          envelope_p: Annotated[float, Range(1.0, 256.0)] = 8.0,
          supports_preset: SupportPreset = "lowest_ring_fixed",
          loads_preset: LoadPreset = "self_weight",
          allow_nonmanifold: bool = False,
          ctx: Context | None = None) -> ShellOutputs:
    """Linear elastic shell analysis of a triangle mesh: displacements, stresses, principal field.

    Flat facets: membrane (CST + drilling penalty, or ANDES OPT with drilling rotations) + DKT
    bending (Batoz 1980), 6 DOF per vertex, small displacements. Stresses in Pa, constant per
    face, corner-angle averaged to vertices.
    supports: fixed DOFs (fem.supports); when absent, supports_preset is used
    loads: load cases (fem.loads); when absent, loads_preset is used
    E: Young's modulus (Pa)
    nu: Poisson's ratio
    thickness: shell thickness (m)
    density: kg/m³ for self-weight load items
    drill: drilling penalty factor of the cst membrane (k = drill·E·t·area); small, 1e-3
    membrane: cst (constant strain + drilling penalty; exact for constant stress under the
        lumped loads used here) or opt (ANDES OPT triangle with drilling rotations, Felippa
        2003: far better in-plane bending and coarse-mesh displacements, but lumped loads carry
        no drilling moments, so stresses next to loaded edges/corners have a local error)
    layer: surface of the single-layer ports (principal directions, tensors, guidance)
    case: name of the load case of the single-case ports (default: the first)
    envelope_p: exponent of the envelope over cases: (Σ_c vm_c^p)^(1/p) of the governing von
        Mises (max over top/bottom); max ≤ envelope ≤ C^(1/p)·max
    supports_preset: supports when the supports port is empty
    loads_preset: load cases when the loads port is empty
    allow_nonmanifold: accept edges shared by more than two faces (shell junctions)
    """
    ctx = ctx or Context()
    with kernel_errors():
        supports, loads = shell_inputs(mesh, supports, loads, supports_preset=supports_preset,
                                       loads_preset=loads_preset)
    ctx.progress(0.05, "assembling")
    with kernel_errors():
        res, warns = analyze(mesh, supports, loads, E=E, nu=nu, thickness=thickness,
                             density=density, drill=drill, membrane=membrane,
                             envelope_p=envelope_p, allow_nonmanifold=allow_nonmanifold,
                             progress=ctx.progress)
    for w in warns:
        ctx.warn(w)
    try:
        c = res.case_index(case) if case else 0
    except KeyError as exc:
        raise NodeError(f"fem.shell: {exc.args[0]}") from None
    L = LAYERS.index(layer)
    cname = res.case_names[c]

    def vf(values, name, loc="vertex"):
        return VectorField(np.ascontiguousarray(values), loc, mesh, name)

    def sf(values, name, loc="vertex"):
        return ScalarField(np.ascontiguousarray(values), loc, mesh, name)

    report = Report(title=f"fem.shell: {mesh.name or 'mesh'}", figures=res.figures,
                    checks=equilibrium_checks(res))
    ctx.progress(1.0, "done")
    return ShellOutputs(
        result=res,
        displacements=vf(res.displacements[c], f"displacement [{cname}] (m)"),
        rotations=vf(res.rotations[c], f"rotation [{cname}] (rad)"),
        von_mises=sf(res.governing_von_mises(c), f"von Mises, max top/bottom [{cname}] (Pa)"),
        von_mises_faces=sf(np.maximum(res.face_von_mises[c, 1], res.face_von_mises[c, 2]),
                           f"von Mises per face [{cname}] (Pa)", "face"),
        envelope=sf(res.envelope_vertex, f"von Mises envelope, p={envelope_p:g} (Pa)"),
        sigma1=sf(res.vertex_principal[c, L, :, 0], f"sigma1 {layer} [{cname}] (Pa)"),
        sigma2=sf(res.vertex_principal[c, L, :, 1], f"sigma2 {layer} [{cname}] (Pa)"),
        principal_directions=vf(res.vertex_principal_dir[c, L],
                                f"sigma1 direction {layer} [{cname}]"),
        stress_tensors=np.ascontiguousarray(res.vertex_stress[c, L]),
        guidance=np.ascontiguousarray(res.guidance[c, L]),
        vertex_frames=np.ascontiguousarray(res.vertex_frames),
        reactions=vf(res.reactions[c, :, :3], f"reaction force [{cname}] (N)"),
        report=report,
    )
