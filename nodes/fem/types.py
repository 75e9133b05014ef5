"""Port types of the fem domain: Supports, Loads, ShellResult.

Registered type names: ``ShellSupports``, ``ShellLoads``, ``ShellResult`` (prefixed so they do
not clash with the frame domain's types).

``ShellResult`` arrays carry a leading load-case axis ``C`` and, for stresses, a layer axis
(``LAYERS = ("mid", "top", "bottom")``, top = the side of the face normal). Its file codec
writes ``<name>.npz`` with every array, plus ``<name>.png`` (deformed shape coloured by von
Mises with σ1 directions) and ``<name>.ply`` (vertex colours) for the primary case.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import ClassVar

import numpy as np

from fabflow.engine.types import PortType
from fabflow.nodes.types import Mesh

__all__ = ["Supports", "Loads", "ShellResult", "LAYERS"]

LAYERS = ("mid", "top", "bottom")


@dataclasses.dataclass(frozen=True, eq=False)
class Supports(PortType):
    """Fixed DOFs per vertex: ``fixed`` (n, 6) bool over (ux, uy, uz, rx, ry, rz).

    ``sets`` lists the vertex ids chosen by each spec of ``specs`` (the input that made them).
    """

    fixed: np.ndarray
    specs: list = dataclasses.field(default_factory=list)
    sets: list = dataclasses.field(default_factory=list)

    type_name: ClassVar[str] = "ShellSupports"
    file_ext: ClassVar[str] = ".json"

    @property
    def n_vertices(self) -> int:
        return int(np.asarray(self.fixed).shape[0])

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        path.write_text(json.dumps({
            "fixed": np.asarray(self.fixed).astype(int).tolist(),
            "specs": self.specs,
            "sets": [np.asarray(s).tolist() for s in self.sets],
        }))
        return [path]

    @classmethod
    def read(cls, path: Path) -> Supports:
        d = json.loads(Path(path).read_text())
        return cls(np.asarray(d["fixed"], bool), d.get("specs", []),
                   [np.asarray(s, np.int64) for s in d.get("sets", [])])


@dataclasses.dataclass(frozen=True, eq=False)
class Loads(PortType):
    """Load cases: ``nodal`` (C, n, 6) forces/moments (N, N·m) and ``gravity`` (C, 3) (m/s²).

    ``gravity`` is the self-weight acceleration of each case; fem.shell multiplies it by
    density·thickness·area (lumped). ``names`` are the case names, ``specs`` the input items.
    """

    names: list
    nodal: np.ndarray
    gravity: np.ndarray
    specs: list = dataclasses.field(default_factory=list)

    type_name: ClassVar[str] = "ShellLoads"
    file_ext: ClassVar[str] = ".npz"

    @property
    def n_cases(self) -> int:
        return len(self.names)

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        np.savez_compressed(path, nodal=np.asarray(self.nodal),
                            gravity=np.asarray(self.gravity),
                            names=np.asarray(self.names, dtype=str),
                            specs=np.asarray(json.dumps(self.specs)))
        return [path]

    @classmethod
    def read(cls, path: Path) -> Loads:
        d = np.load(path, allow_pickle=False)
        return cls([str(x) for x in d["names"]], d["nodal"], d["gravity"],
                   json.loads(str(d["specs"])))


@dataclasses.dataclass(frozen=True, eq=False)
class ShellResult(PortType):
    """Everything fem.shell computed, for all load cases.

    Shapes (C cases, n vertices, m faces, 3 layers mid/top/bottom):

    * ``displacements``, ``rotations`` (C, n, 3) global; ``reactions`` (C, n, 6) at fixed DOFs
    * ``face_frames`` (m, 3, 3) rows e1, e2, n; ``vertex_frames`` (n, 3, 3) rows e1, e2, n
    * ``membrane_forces`` (C, m, 3) [Nxx, Nyy, Nxy] N/m; ``moments`` (C, m, 3) [Mxx, Myy, Mxy]
      N·m/m, both in the face frames; ``M = ∫σ z dz`` with z along the face normal, so
      ``σ_top = N/t + 6M/t²`` (a plate sagging away from its normal has M < 0)
    * ``face_stress_local`` (C, 3, m, 3) [σxx, σyy, σxy] Pa; ``face_stress`` (C, 3, m, 3, 3) global
    * ``face_principal`` (C, 3, m, 2) σ1 ≥ σ2; ``face_principal_dir`` (C, 3, m, 3) σ1 direction
    * ``vertex_stress`` (C, 3, n, 3, 3) corner-angle averaged global tensors
    * ``vertex_principal`` (C, 3, n, 2), ``vertex_principal_dir`` (C, 3, n, 3)
    * ``face_von_mises`` (C, 3, m), ``vertex_von_mises`` (C, 3, n)
    * ``guidance`` (C, 3, n) complex: (σxx − σyy) + 2iσxy in ``vertex_frames``
    * ``envelope_vertex`` (n,), ``envelope_face`` (m,): p-norm over cases of the governing von
      Mises (max over top/bottom) with exponent ``envelope_p``
    * ``figures``: summary numbers (max displacement, reaction balance, timings)
    """

    mesh: Mesh
    case_names: list
    displacements: np.ndarray
    rotations: np.ndarray
    reactions: np.ndarray
    applied: np.ndarray
    face_frames: np.ndarray
    vertex_frames: np.ndarray
    membrane_forces: np.ndarray
    moments: np.ndarray
    face_stress_local: np.ndarray
    face_stress: np.ndarray
    face_principal: np.ndarray
    face_principal_dir: np.ndarray
    vertex_stress: np.ndarray
    vertex_principal: np.ndarray
    vertex_principal_dir: np.ndarray
    face_von_mises: np.ndarray
    vertex_von_mises: np.ndarray
    guidance: np.ndarray
    envelope_vertex: np.ndarray
    envelope_face: np.ndarray
    envelope_p: float = 8.0
    material: dict = dataclasses.field(default_factory=dict)
    figures: dict = dataclasses.field(default_factory=dict)

    file_ext: ClassVar[str] = ".npz"

    def case_index(self, case: int | str = 0) -> int:
        if isinstance(case, str):
            if case not in self.case_names:
                raise KeyError(f"no load case {case!r}; cases are {self.case_names}")
            return self.case_names.index(case)
        return int(case)

    def governing_von_mises(self, case: int | str = 0) -> np.ndarray:
        """Per-vertex max of top and bottom von Mises for one case (n,)."""
        c = self.case_index(case)
        return np.maximum(self.vertex_von_mises[c, 1], self.vertex_von_mises[c, 2])

    def _arrays(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                out[f.name] = v
        out["vertices"] = self.mesh.vertices
        out["faces"] = self.mesh.faces
        out["case_names"] = np.asarray(self.case_names, dtype=str)
        out["meta"] = np.asarray(json.dumps({"material": self.material,
                                             "figures": _jsonable(self.figures),
                                             "envelope_p": self.envelope_p,
                                             "mesh_name": self.mesh.name}))
        return out

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        np.savez_compressed(path, **self._arrays())
        return [path, *self.pictures(path.with_suffix(""))]

    def pictures(self, stem: Path, case: int | str = 0) -> list[Path]:
        """PNG of the deformed shape (von Mises colours, σ1 directions) and a coloured PLY."""
        try:
            from fabflow.nodes.viz import render
        except ImportError:  # the picture module is optional for the codec
            return []
        stem = Path(stem)
        c = self.case_index(case)
        V = self.mesh.vertices
        F = self.mesh.faces
        u = self.displacements[c]
        umax = float(np.linalg.norm(u, axis=1).max()) if len(u) else 0.0
        diag = float(np.linalg.norm(V.max(0) - V.min(0))) if len(V) else 1.0
        scale = 0.1 * diag / umax if umax > 0 else 0.0
        Vd = V + scale * u
        vm = self.governing_von_mises(c)
        d = self.vertex_principal_dir[c, 0]          # mid-surface σ1 direction
        s = self.vertex_principal[c, 0, :, 0]
        arrows = (Vd, d * (np.abs(s) / max(float(np.abs(s).max()), 1e-300))[:, None])
        title = (f"{self.mesh.name or 'shell'}, case {self.case_names[c]}: von Mises "
                 f"(max {vm.max():.3g} Pa)\nmid-surface σ1 directions, deformation ×{scale:.3g}")
        files = []
        files.append(render.mesh_png(stem.with_suffix(".png"), Vd, F, vertex_values=vm,
                                     arrows=arrows, title=title, cmap="inferno"))
        files.append(render.colored_ply(stem.with_suffix(".ply"), Vd, F, vm, cmap="inferno"))
        return files

    @classmethod
    def read(cls, path: Path) -> ShellResult:
        d = np.load(path, allow_pickle=False)
        meta = json.loads(str(d["meta"]))
        mesh = Mesh(d["vertices"], d["faces"], meta.get("mesh_name", ""))
        kw = {f.name: d[f.name] for f in dataclasses.fields(cls) if f.name in d.files
              and f.name not in ("case_names",)}
        return cls(mesh=mesh, case_names=[str(x) for x in d["case_names"]],
                   envelope_p=float(meta.get("envelope_p", 8.0)),
                   material=meta.get("material", {}), figures=meta.get("figures", {}), **kw)


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v
