"""Geometric port types: meshes, fields on meshes, polylines, patches.

They are frozen dataclasses of numpy arrays (see :class:`fabflow.engine.types.PortType`), so
hashing, byte sizes, freezing and the wire codec come for free. This module holds data only: the
file codecs (PLY/NPZ/JSON) and pictures (PNG, vertex-coloured PLY) are registered beside it in
:mod:`fabflow.nodes.codecs`.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from fabflow.engine.types import PortType
from fabflow.nodes.geometry.checks import mesh_problem

Location = Literal["vertex", "face", "corner"]


@dataclasses.dataclass(frozen=True, eq=False)
class Mesh(PortType):
    """A triangle mesh in metres: ``vertices`` (n, 3) float64, ``faces`` (m, 3) int64."""

    vertices: np.ndarray
    faces: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"mesh vertices must have shape (n, 3), got {v.shape}")
        if f.size == 0:
            f = f.reshape(0, 3)
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"mesh faces must have shape (m, 3), got {f.shape}")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)

    def _problem(self) -> str | None:  # asked by the engine before a node gets the mesh
        return mesh_problem(self.vertices, self.faces, "mesh")

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def trimesh(self):
        """A ``trimesh.Trimesh`` view (built on demand, not processed, cached per object)."""
        tm = self.__dict__.get("_tm")
        if tm is None:
            import trimesh

            tm = trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)
            object.__setattr__(self, "_tm", tm)
        return tm

    def __getstate__(self) -> dict:
        return {"vertices": self.vertices, "faces": self.faces, "name": self.name}

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)


@dataclasses.dataclass(frozen=True, eq=False)
class ScalarField(PortType):
    """One value per vertex, face or corner of ``mesh`` (units as the producing node says)."""

    values: np.ndarray
    location: str = "vertex"
    mesh: Mesh | None = None
    name: str = ""


@dataclasses.dataclass(frozen=True, eq=False)
class VectorField(PortType):
    """One 3D vector per vertex or face of ``mesh``: ``values`` (n, 3)."""

    values: np.ndarray
    location: str = "vertex"
    mesh: Mesh | None = None
    name: str = ""


@dataclasses.dataclass(frozen=True, eq=False)
class Polylines(PortType):
    """3D polylines (isolines, cuts, toolpaths).

    ``lines[i]`` is a (k_i, 3) array; ``closed[i]`` says whether it closes on itself. When the
    lines lie on a mesh, ``faces[i]`` (k_i,) and ``bary[i]`` (k_i, 3) give each point's face and
    barycentric coordinates; ``values[i]`` is the isovalue or label of line i.
    """

    lines: list = dataclasses.field(default_factory=list)
    closed: list = dataclasses.field(default_factory=list)
    faces: list | None = None
    bary: list | None = None
    values: list | None = None
    mesh: Mesh | None = None
    name: str = ""

    def __len__(self) -> int:
        return len(self.lines)


@dataclasses.dataclass(frozen=True, eq=False)
class Patch(PortType):
    """A sub-mesh with its map into a parent mesh.

    ``parent_faces[i]`` is the parent face of sub-mesh face i, ``parent_vertices[j]`` the parent
    vertex of sub-mesh vertex j. ``attrs`` carries per-patch data (index, overlap masks, cut
    ids). Lists of patches (``list[Patch]``) map nodes over units.
    """

    mesh: Mesh
    parent_faces: np.ndarray
    parent_vertices: np.ndarray
    index: int = 0
    attrs: dict = dataclasses.field(default_factory=dict)
