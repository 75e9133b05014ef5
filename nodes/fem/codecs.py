"""File codecs, pictures and example values of the fem types (registered on import of the domain).

* ``ShellSupports``: JSON (fixed DOFs, specs, vertex sets).
* ``ShellLoads``: compressed ``.npz`` (nodal vectors, gravity, case names, specs as JSON).
* ``ShellResult``: compressed ``.npz`` with every array, the mesh and the metadata, plus
  ``<name>.png`` (deformed shape coloured by von Mises with σ1 directions) and ``<name>.ply``
  (vertex colours) for the primary case.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from fabflow.engine.types import jsonable, register_codec, register_example, register_picture
from fabflow.nodes.types import Mesh
from fabflow.nodes.viz import render

from .types import Loads, ShellResult, Supports

__all__ = ["shell_pictures"]


def _write_supports(s: Supports, path: Path) -> list[Path]:
    Path(path).write_text(json.dumps({
        "fixed": np.asarray(s.fixed).astype(int).tolist(),
        "specs": s.specs,
        "sets": [np.asarray(x).tolist() for x in s.sets],
    }))
    return [Path(path)]


def _read_supports(path: Path) -> Supports:
    d = json.loads(Path(path).read_text())
    return Supports(np.asarray(d["fixed"], bool), d.get("specs", []),
                    [np.asarray(s, np.int64) for s in d.get("sets", [])])


def _write_loads(lo: Loads, path: Path) -> list[Path]:
    np.savez_compressed(path, nodal=np.asarray(lo.nodal), gravity=np.asarray(lo.gravity),
                        names=np.asarray(lo.names, dtype=str),
                        specs=np.asarray(json.dumps(lo.specs)))
    return [Path(path)]


def _read_loads(path: Path) -> Loads:
    with np.load(path, allow_pickle=False) as d:
        return Loads([str(x) for x in d["names"]], d["nodal"], d["gravity"],
                     json.loads(str(d["specs"])))


def _result_arrays(r: ShellResult) -> dict:
    out = {}
    for f in dataclasses.fields(r):
        v = getattr(r, f.name)
        if isinstance(v, np.ndarray):
            out[f.name] = v
    out["vertices"] = r.mesh.vertices
    out["faces"] = r.mesh.faces
    out["case_names"] = np.asarray(r.case_names, dtype=str)
    out["meta"] = np.asarray(json.dumps({"material": r.material,
                                         "figures": jsonable(r.figures, "keep"),
                                         "envelope_p": r.envelope_p,
                                         "mesh_name": r.mesh.name}))
    return out


def _write_result(r: ShellResult, path: Path) -> list[Path]:
    np.savez_compressed(path, **_result_arrays(r))
    return [Path(path)]


def _read_result(path: Path) -> ShellResult:
    with np.load(path, allow_pickle=False) as d:
        meta = json.loads(str(d["meta"]))
        mesh = Mesh(d["vertices"], d["faces"], meta.get("mesh_name", ""))
        kw = {f.name: d[f.name] for f in dataclasses.fields(ShellResult) if f.name in d.files
              and f.name not in ("case_names",)}
        return ShellResult(mesh=mesh, case_names=[str(x) for x in d["case_names"]],
                           envelope_p=float(meta.get("envelope_p", 8.0)),
                           material=meta.get("material", {}), figures=meta.get("figures", {}),
                           **kw)


def shell_pictures(r: ShellResult, stem: Path, case: int | str = 0) -> list[Path]:
    """PNG of the deformed shape (von Mises colours, σ1 directions) and a coloured PLY."""
    stem = Path(stem)
    c = r.case_index(case)
    V = r.mesh.vertices
    F = r.mesh.faces
    u = r.displacements[c]
    umax = float(np.linalg.norm(u, axis=1).max()) if len(u) else 0.0
    diag = float(np.linalg.norm(V.max(0) - V.min(0))) if len(V) else 1.0
    scale = 0.1 * diag / umax if umax > 0 else 0.0
    Vd = V + scale * u
    vm = r.governing_von_mises(c)
    d = r.vertex_principal_dir[c, 0]          # mid-surface σ1 direction
    s = r.vertex_principal[c, 0, :, 0]
    arrows = (Vd, d * (np.abs(s) / max(float(np.abs(s).max()), 1e-300))[:, None])
    title = (f"{r.mesh.name or 'shell'}, case {r.case_names[c]}: von Mises "
             f"(max {vm.max():.3g} Pa)\nmid-surface σ1 directions, deformation ×{scale:.3g}")
    return [render.mesh_png(stem.with_suffix(".png"), Vd, F, vertex_values=vm, arrows=arrows,
                            title=title, cmap="inferno"),
            render.colored_ply(stem.with_suffix(".ply"), Vd, F, vm, cmap="inferno")]


def _example_result() -> ShellResult:
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.2], [0, 1, 0]], float)
    mesh = Mesh(V, np.array([[0, 1, 2], [0, 2, 3]]), "plate")
    rng = np.random.default_rng(3)
    C, n, m = 2, 4, 2

    def a(*shape: int) -> np.ndarray:
        return rng.standard_normal(shape)

    return ShellResult(
        mesh, ["dead", "wind"], a(C, n, 3), a(C, n, 3), a(C, n, 6), a(C, n, 6), a(m, 3, 3),
        a(n, 3, 3), a(C, m, 3), a(C, m, 3), a(C, 3, m, 3), a(C, 3, m, 3, 3), a(C, 3, m, 2),
        a(C, 3, m, 3), a(C, 3, n, 3, 3), a(C, 3, n, 2), a(C, 3, n, 3), np.abs(a(C, 3, m)),
        np.abs(a(C, 3, n)), a(C, 3, n) + 1j * a(C, 3, n), np.abs(a(n)), np.abs(a(m)), 6.0,
        {"E": 210e9, "nu": 0.3}, {"max_displacement": 0.25, "cases": 2})


register_codec(Supports, ".json", _write_supports, _read_supports)
register_codec(Loads, ".npz", _write_loads, _read_loads)
register_codec(ShellResult, ".npz", _write_result, _read_result)
register_picture(ShellResult, shell_pictures)

register_example(Supports, lambda: Supports(np.eye(3, 6, dtype=bool), [{"where": "z<0.01"}],
                                            [np.array([0, 2])]))
register_example(Loads, lambda: Loads(["dead", "wind"], np.arange(36.0).reshape(2, 3, 6),
                                      np.array([[0, 0, -9.81], [0, 0, 0]]), [{"gravity": True}]))
register_example(ShellResult, _example_result)
