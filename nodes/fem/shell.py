"""The shell analysis kernel: mesh + supports + load cases -> :class:`ShellResult`."""

from __future__ import annotations

import time

import numpy as np

from fabflow.nodes.errors import KernelError
from fabflow.nodes.geometry.halfedge import frame_matrices
from fabflow.nodes.geometry.operators import face_areas, face_normals
from fabflow.nodes.types import Mesh

from .assemble import orientation_conflicts
from .loads import LOAD_PRESETS, resolve_case
from .solve import resultant, solve_linear
from .stress import (
    face_forces,
    layer_stresses,
    local_to_global,
    principal_2d,
    smooth_max,
    tangent_components,
    vertex_average,
    von_mises,
)
from .supports import SUPPORT_PRESETS, support_mask
from .types import Loads, ShellResult, Supports

__all__ = ["analyze", "build_supports", "build_loads", "shell_inputs", "equilibrium_checks"]


def build_supports(V, F, specs: list[dict]) -> Supports:
    """Supports from a list of support specs (see :mod:`.supports`)."""
    mask, sets = support_mask(np.asarray(V, float), np.asarray(F, np.int64), specs)
    return Supports(mask, list(specs), sets)


def build_loads(V, F, cases: list[dict]) -> Loads:
    """Loads from a list of load cases ``{"name", "loads": [items]}`` (see :mod:`.loads`)."""
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    area, normals = face_areas(V, F), face_normals(V, F)
    names, nodal, grav = [], [], []
    for i, case in enumerate(cases):
        Pn, g = resolve_case(V, F, case, area, normals)
        names.append(str(case.get("name", f"case{i}")))
        nodal.append(Pn)
        grav.append(g)
    return Loads(names, np.asarray(nodal).reshape(len(cases), V.shape[0], 6),
                 np.asarray(grav).reshape(len(cases), 3), list(cases))


def shell_inputs(mesh: Mesh, supports: Supports | None, loads: Loads | None, *,
                 supports_preset: str, loads_preset: str) -> tuple[Supports, Loads]:
    """The supports and loads of ``fem.shell``: the given ones, else the presets, checked
    against the mesh."""
    V, F = mesh.vertices, mesh.faces
    if supports is None:
        if supports_preset == "none":
            raise KernelError("fem.shell: no supports; connect fem.supports or set "
                              "supports_preset")
        supports = build_supports(V, F, SUPPORT_PRESETS[supports_preset])
    if loads is None:
        if loads_preset == "none":
            raise KernelError("fem.shell: no loads; connect fem.loads or set loads_preset")
        loads = build_loads(V, F, LOAD_PRESETS[loads_preset])
    if supports.n_vertices != mesh.n_vertices:
        raise KernelError(f"fem.shell: the supports were made for {supports.n_vertices} "
                          f"vertices but the mesh has {mesh.n_vertices}; build them from the "
                          "same mesh")
    if loads.nodal.shape[1] != mesh.n_vertices:
        raise KernelError(f"fem.shell: the loads were made for {loads.nodal.shape[1]} vertices "
                          f"but the mesh has {mesh.n_vertices}; build them from the same mesh")
    if loads.n_cases == 0:
        raise KernelError("fem.shell: the loads hold no load case")
    return supports, loads


def equilibrium_checks(res: ShellResult, tol: float = 1e-6) -> dict:
    """Per load case: the relative equilibrium error of the solution is below ``tol``."""
    checks = {}
    for nm in res.case_names:
        err = res.figures[nm]["equilibrium_error"]
        checks[f"equilibrium_{nm}"] = {"passed": bool(err < tol), "relative_error": err}
    return checks


def analyze(mesh: Mesh, supports: Supports, loads: Loads, *, E: float, nu: float,
            thickness, density: float = 0.0, drill: float = 1e-3, membrane: str = "cst",
            envelope_p: float = 8.0,
            allow_nonmanifold: bool = False, progress=None) -> tuple[ShellResult, list[str]]:
    """Linear static analysis of every load case; returns the result and warnings."""
    V = np.asarray(mesh.vertices, float)
    F = np.asarray(mesh.faces, np.int64)
    t = thickness
    t0 = time.perf_counter()
    cases = [(loads.nodal[c], loads.gravity[c]) for c in range(loads.n_cases)]
    sol = solve_linear(V, F, E=E, nu=nu, t=t, density=density, fixed=supports.fixed,
                       cases=cases, drill=drill, membrane=membrane,
                       allow_nonmanifold=allow_nonmanifold,
                       progress=progress, names=list(loads.names))
    t1 = time.perf_counter()
    R = sol.R
    C = loads.n_cases
    Nf, Mf = [], []
    for c in range(C):
        N, M = face_forces(V, F, R, sol.U[c], E, nu, t, membrane)
        Nf.append(N)
        Mf.append(M)
    Nf = np.asarray(Nf).reshape(C, F.shape[0], 3)
    Mf = np.asarray(Mf).reshape(C, F.shape[0], 3)
    S_loc = np.stack([layer_stresses(Nf[c], Mf[c], t) for c in range(C)])  # (C, 3, m, 3)
    S_glob = local_to_global(S_loc, R)                                      # (C, 3, m, 3, 3)
    s1, s2, phi = principal_2d(S_loc[..., 0], S_loc[..., 1], S_loc[..., 2])
    fdir = (np.cos(phi)[..., None] * R[:, 0] + np.sin(phi)[..., None] * R[:, 1])
    fvm = von_mises(s1, s2)
    # vertices: average global tensors, project onto the vertex tangent planes
    Sv = vertex_average(V, F, S_glob, axis=2)                               # (C, 3, n, 3, 3)
    fr = frame_matrices(V, F)
    tv = tangent_components(Sv, fr)                                         # (C, 3, n, 3)
    v1, v2, vphi = principal_2d(tv[..., 0], tv[..., 1], tv[..., 2])
    vdir = np.cos(vphi)[..., None] * fr[:, 0] + np.sin(vphi)[..., None] * fr[:, 1]
    vvm = von_mises(v1, v2)
    guidance = (tv[..., 0] - tv[..., 1]) + 2j * tv[..., 2]
    gov_v = np.maximum(vvm[:, 1], vvm[:, 2])
    gov_f = np.maximum(fvm[:, 1], fvm[:, 2])
    env_v = smooth_max(gov_v, envelope_p, axis=0)
    env_f = smooth_max(gov_f, envelope_p, axis=0)
    t2 = time.perf_counter()
    figures: dict = {"n_vertices": int(V.shape[0]), "n_faces": int(F.shape[0]),
                     "n_dofs": int(6 * V.shape[0]), "n_free_dofs": int((~sol.fixed).sum()),
                     "timings_s": {**sol.timings, "solve_total": t1 - t0, "stresses": t2 - t1}}
    warnings = list(sol.warnings)
    bad = orientation_conflicts(F)
    if bad.size:
        ids = ", ".join(str(int(i)) for i in bad[:12]) + (" …" if bad.size > 12 else "")
        warnings.append(f"faces {ids} ({bad.size} in all) are not oriented consistently with "
                        "their neighbours: top/bottom stresses mix in vertex averages; orient "
                        "the mesh (e.g. trimesh fix_normals) before the analysis")
    c0 = V.mean(0)
    for c, name in enumerate(loads.names):
        app = resultant(sol.applied[c], V, c0)
        rea = resultant(sol.reactions[c], V, c0)
        scale = max(float(np.abs(app).max()), 1e-300)
        imbalance = float(np.abs(app + rea).max() / scale) if np.abs(app).max() > 0 else 0.0
        umax = float(np.linalg.norm(sol.U[c, :, :3], axis=1).max())
        figures[name] = {"max_displacement": umax,
                         "max_von_mises": float(gov_f[c].max()),
                         "applied_resultant": app.tolist(), "reaction_resultant": rea.tolist(),
                         "equilibrium_error": imbalance}
        if np.abs(app).max() == 0:
            warnings.append(f"load case {name!r} applies no load: its results are all zero")
    res = ShellResult(
        mesh=mesh, case_names=list(loads.names),
        displacements=sol.U[:, :, :3].copy(), rotations=sol.U[:, :, 3:].copy(),
        reactions=sol.reactions, applied=sol.applied, face_frames=R, vertex_frames=fr,
        membrane_forces=Nf, moments=Mf, face_stress_local=S_loc, face_stress=S_glob,
        face_principal=np.stack([s1, s2], -1), face_principal_dir=fdir,
        vertex_stress=Sv, vertex_principal=np.stack([v1, v2], -1), vertex_principal_dir=vdir,
        face_von_mises=fvm, vertex_von_mises=vvm, guidance=guidance,
        envelope_vertex=env_v, envelope_face=env_f, envelope_p=float(envelope_p),
        material={"E": E, "nu": nu, "thickness": float(np.mean(t)), "density": density,
                  "drill": drill, "membrane": membrane},
        figures=figures)
    return res, warnings
