"""Port types of the direction-field and stripe-pattern nodes: DirectionField, StripePattern.

Both are frozen dataclasses of numpy arrays (hash, byte size, freezing and the wire codec come
from :class:`fabflow.engine.types.PortType`). Their file codecs (one ``.npz`` with every field
and the mesh) and PNG pictures are registered in :mod:`.codecs`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fabflow.engine.types import PortType
from fabflow.nodes.geometry.frames import field_vectors
from fabflow.nodes.types import Mesh

__all__ = ["DirectionField", "StripePattern"]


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
        return field_vectors(self.z, self.n, self.e1, self.e2, all_directions)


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

    @property
    def branch_index(self) -> np.ndarray:
        return np.asarray(self.fork)[np.asarray(self.branch_faces, dtype=np.int64)]
