"""Port types of the direction-field and stripe-pattern nodes: DirectionField, StripePattern.

Both are frozen dataclasses of numpy arrays (hash, byte size, freezing and the wire codec come
from :class:`fabflow.engine.types.PortType`). Their file codec writes one ``.npz`` (every field,
the mesh included as ``mesh_vertices``/``mesh_faces``) and, when
:mod:`fabflow.nodes.viz.render` is importable, a PNG picture next to it.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import ClassVar

import numpy as np

from fabflow.engine.types import PortType
from fabflow.nodes.types import Mesh

__all__ = ["DirectionField", "StripePattern"]

log = logging.getLogger(__name__)


def _render():
    try:
        from fabflow.nodes.viz import render
    except ImportError:  # pictures are optional
        return None
    return render


def _mesh_arrays(d: dict, mesh: Mesh | None) -> None:
    if mesh is not None:
        d["mesh_vertices"] = np.asarray(mesh.vertices)
        d["mesh_faces"] = np.asarray(mesh.faces)
        d["mesh_name"] = np.asarray(mesh.name)


def _mesh_from(d) -> Mesh | None:
    if "mesh_vertices" not in d:
        return None
    name = str(d["mesh_name"]) if "mesh_name" in d else ""
    return Mesh(np.asarray(d["mesh_vertices"]), np.asarray(d["mesh_faces"]), name)


def _df_arrays(df: DirectionField, prefix: str = "") -> dict:
    d = {prefix + f.name: getattr(df, f.name) for f in dataclasses.fields(df)
         if f.name not in ("mesh", "magnitude")}
    if df.magnitude is not None:
        d[prefix + "magnitude"] = df.magnitude
    return d


def _df_from(d, prefix: str, mesh: Mesh | None) -> DirectionField:
    p = prefix
    return DirectionField(
        z=d[p + "z"], n=int(d[p + "n"]), e1=d[p + "e1"], normal=d[p + "normal"],
        singular_faces=d[p + "singular_faces"], singular_index=d[p + "singular_index"],
        magnitude=d[p + "magnitude"] if p + "magnitude" in d else None,
        eigenvalue=float(d[p + "eigenvalue"]), lambda_t=float(d[p + "lambda_t"]),
        mesh=mesh, name=str(d[p + "name"]))


@dataclasses.dataclass(frozen=True, eq=False)
class DirectionField(PortType):
    """An n-direction field (n = 1, 2, 4) per vertex (Knöppel et al. 2013).

    z: (nv,) complex, unit ``Xⁿ`` in the vertex frames (0 where undefined); n; e1, normal:
    (nv, 3) the frames (a frame angle φ is the 3D vector ``cos φ e1 + sin φ (normal × e1)``);
    magnitude: (nv,) ``|u|/max|u|`` of the solved field (a confidence, 1 for guidance copies);
    singular_faces (k,) int and singular_index (k,) int: faces with a non-zero index, in units
    of 1/n turn (they sum to ``n χ`` on a closed mesh); eigenvalue: λ₁ of the connection
    Laplacian (1/m²); lambda_t: λ_T of the guided solve (nan for the smoothest field).
    """

    z: np.ndarray
    n: int
    e1: np.ndarray
    normal: np.ndarray
    singular_faces: np.ndarray
    singular_index: np.ndarray
    magnitude: np.ndarray | None = None
    eigenvalue: float = float("nan")
    lambda_t: float = float("nan")
    mesh: Mesh | None = None
    name: str = ""

    file_ext: ClassVar[str] = ".npz"

    @property
    def e2(self) -> np.ndarray:
        return np.cross(self.normal, self.e1)

    @property
    def angle(self) -> np.ndarray:
        """(nv,) frame angle of the representative direction, ``arg(z)/n``."""
        return np.angle(self.z) / self.n

    def to_vectors(self, all_directions: bool = False) -> np.ndarray:
        """3D unit vectors: (nv, 3) representative ``X = e^{i arg(z)/n}`` or (nv, n, 3) all n
        directions (X turned by multiples of 2π/n). Zero where z = 0."""
        from .direction import field_vectors

        return field_vectors(self.z, self.n, self.e1, self.e2, all_directions)

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        d = _df_arrays(self)
        _mesh_arrays(d, self.mesh)
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **{k: np.asarray(v) for k, v in d.items()})
        files = [path]
        render = _render()
        if render is not None and self.mesh is not None:
            try:
                V, F = self.mesh.vertices, self.mesh.faces
                pts = V[F[np.asarray(self.singular_faces, dtype=np.int64)]].mean(axis=1) \
                    if len(self.singular_faces) else None
                h = float(np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1).mean()) if len(F) \
                    else 1.0
                X = self.to_vectors() * (0.8 * h)
                files.append(render.mesh_png(
                    path.with_suffix(".png"), V, F, arrows=(V, X), points=pts,
                    title=f"{self.name or 'direction field'} (n = {self.n}, "
                          f"{len(self.singular_faces)} singular faces)"))
            except Exception:  # a picture must never break writing the data
                log.warning("DirectionField: could not draw %s", path, exc_info=True)
        return files

    @classmethod
    def read(cls, path: Path) -> DirectionField:
        with np.load(path, allow_pickle=False) as d:
            return _df_from(d, "", _mesh_from(d))


@dataclasses.dataclass(frozen=True, eq=False)
class StripePattern(PortType):
    """A stripe pattern (Knöppel et al. 2015): stripes are the isolines ``alpha ≡ 0 (mod 2π)``.

    alpha: (m, 3) per-corner phase in radians, linear inside each face; its sign and multiple
    of 2π are per face (only the isolines are global). The third edge of a face (corner 2 ->
    corner 0) ends at ``alpha[f, 0] + 2π fork[f]``.
    alpha_end: (m, 3) phase at the end of halfedge k (corner k -> k+1) unwrapped along that edge
    alone; equal to the next corner's alpha except in faces where the line field's sheets flip
    (odd-index singular faces), which the isolines treat as ends of stripes.
    psi: (nv,) unit complex per-vertex phase, relative to the representative direction
    ``X = e^{i arg(z)/2}`` of the line field (conjugated where X is flipped).
    fork: (m,) int ``n_f``; branch_faces (k,) = faces with ``n_f ≠ 0`` (forks or ends of stripes).
    singular_faces: (s,) singular faces of the line field (their cotan weights were zeroed).
    field: the line field (DirectionField, n = 2) used, after the rotation.
    frequency: (nv,) stripes per metre (stripe spacing ``1/frequency`` metres).
    rotate: the rotation (degrees) applied to the input line field; eigenvalue: λ of the
    stripe energy (0 for an exact plane wave).
    """

    alpha: np.ndarray
    alpha_end: np.ndarray
    psi: np.ndarray
    fork: np.ndarray
    branch_faces: np.ndarray
    singular_faces: np.ndarray
    field: DirectionField
    frequency: np.ndarray
    rotate: float = 0.0
    eigenvalue: float = float("nan")
    mesh: Mesh | None = None
    name: str = ""

    file_ext: ClassVar[str] = ".npz"

    @property
    def branch_index(self) -> np.ndarray:
        return np.asarray(self.fork)[np.asarray(self.branch_faces, dtype=np.int64)]

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
             if f.name not in ("mesh", "field")}
        d.update(_df_arrays(self.field, "field_"))
        _mesh_arrays(d, self.mesh)
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **{k: np.asarray(v) for k, v in d.items()})
        files = [path]
        render = _render()
        if render is not None and self.mesh is not None:
            try:
                from .isolines import stripe_isolines

                V, F = self.mesh.vertices, self.mesh.faces
                lines = stripe_isolines(V, F, self.alpha, self.fork, self.alpha_end)
                draw = [np.vstack([ln.points, ln.points[:1]]) if ln.closed else ln.points
                        for ln in lines]
                files.append(render.mesh_png(
                    path.with_suffix(".png"), V, F,
                    face_values=np.cos(np.asarray(self.alpha)).mean(axis=1), cmap="coolwarm",
                    lines=draw, line_colors="k",
                    title=f"{self.name or 'stripes'} ({len(lines)} isolines, "
                          f"{len(self.branch_faces)} branch faces)"))
            except Exception:
                log.warning("StripePattern: could not draw %s", path, exc_info=True)
        return files

    @classmethod
    def read(cls, path: Path) -> StripePattern:
        with np.load(path, allow_pickle=False) as d:
            mesh = _mesh_from(d)
            fd = _df_from(d, "field_", mesh)
            return cls(alpha=d["alpha"], alpha_end=d["alpha_end"], psi=d["psi"], fork=d["fork"],
                       branch_faces=d["branch_faces"], singular_faces=d["singular_faces"],
                       field=fd, frequency=d["frequency"], rotate=float(d["rotate"]),
                       eigenvalue=float(d["eigenvalue"]), mesh=mesh, name=str(d["name"]))
