"""Geometric port types: meshes, fields on meshes, polylines, patches.

They are frozen dataclasses of numpy arrays (see :class:`fabflow.engine.types.PortType`), so
hashing, byte sizes, freezing and the wire codec come for free. Their file codecs write the data
(PLY/NPY/JSON) and, where a picture helps, a PNG and a vertex-coloured PLY next to it.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np

from fabflow.engine.types import PortType

Location = Literal["vertex", "face", "corner"]


@dataclasses.dataclass(frozen=True, eq=False)
class Mesh(PortType):
    """A triangle mesh in metres: ``vertices`` (n, 3) float64, ``faces`` (m, 3) int64."""

    vertices: np.ndarray
    faces: np.ndarray
    name: str = ""

    file_ext: ClassVar[str] = ".ply"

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

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        self.trimesh.export(path)
        return [path]

    @classmethod
    def read(cls, path: Path) -> Mesh:
        from fabflow.nodes.mesh.io import load_mesh

        return load_mesh(str(path)).mesh


def _write_field_pictures(field, path: Path) -> list[Path]:
    """PNG (and vertex-coloured PLY) of a field that knows its mesh; nothing otherwise."""
    if field.mesh is None:
        return []
    try:
        from fabflow.nodes.viz import render
    except ImportError:  # the picture module is optional for the codec
        return []
    return render.field_pictures(field, path.with_suffix(""))


class _FieldCodec:
    """File codec shared by the fields: the values as .npy, pictures next to them."""

    file_ext: ClassVar[str] = ".npy"

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        np.save(path, np.asarray(self.values))
        return [path, *_write_field_pictures(self, path)]

    @classmethod
    def read(cls, path: Path):
        return cls(np.load(path, allow_pickle=False))


@dataclasses.dataclass(frozen=True, eq=False)
class ScalarField(_FieldCodec, PortType):
    """One value per vertex, face or corner of ``mesh`` (units as the producing node says)."""

    values: np.ndarray
    location: str = "vertex"
    mesh: Mesh | None = None
    name: str = ""



@dataclasses.dataclass(frozen=True, eq=False)
class VectorField(_FieldCodec, PortType):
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

    file_ext: ClassVar[str] = ".json"

    def __len__(self) -> int:
        return len(self.lines)

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        data = {
            "lines": [np.asarray(p).tolist() for p in self.lines],
            "closed": [bool(c) for c in self.closed],
            "values": None if self.values is None else [float(v) for v in self.values],
            "faces": None if self.faces is None else [np.asarray(f).tolist() for f in self.faces],
            "bary": None if self.bary is None else [np.asarray(b).tolist() for b in self.bary],
        }
        path.write_text(json.dumps(data))
        files = [path]
        try:
            from fabflow.nodes.viz import render

            files += render.polyline_files(self, path.with_suffix(""))
        except ImportError:
            pass
        return files

    @classmethod
    def read(cls, path: Path) -> Polylines:
        d = json.loads(Path(path).read_text())
        lines = [np.asarray(p, dtype=float).reshape(-1, 3) for p in d["lines"]]
        faces = None if d.get("faces") is None else [np.asarray(f, int) for f in d["faces"]]
        bary = None if d.get("bary") is None else [np.asarray(b, float) for b in d["bary"]]
        return cls(lines, d.get("closed", [False] * len(lines)), faces, bary, d.get("values"))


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

    file_ext: ClassVar[str] = ".ply"

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        files = self.mesh.write(path)
        meta = path.with_suffix(".json")
        meta.write_text(json.dumps({
            "index": self.index,
            "parent_faces": np.asarray(self.parent_faces).tolist(),
            "parent_vertices": np.asarray(self.parent_vertices).tolist(),
            "attrs": {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v)
                      for k, v in self.attrs.items()},
        }))
        return files + [meta]
