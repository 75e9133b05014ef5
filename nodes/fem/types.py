"""Port types of the fem domain: Supports, Loads, ShellResult.

Registered type names: ``ShellSupports``, ``ShellLoads``, ``ShellResult`` (prefixed so they do
not clash with the frame domain's types).

``ShellResult`` arrays carry a leading load-case axis ``C`` and, for stresses, a layer axis
(``LAYERS = ("mid", "top", "bottom")``, top = the side of the face normal). The file codecs
and pictures are registered beside the types in :mod:`.codecs`.
"""

from __future__ import annotations

import dataclasses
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

    @property
    def n_vertices(self) -> int:
        return int(np.asarray(self.fixed).shape[0])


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

    @property
    def n_cases(self) -> int:
        return len(self.names)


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
