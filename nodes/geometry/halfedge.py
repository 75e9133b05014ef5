"""Halfedge connectivity, intrinsic vertex frames and discrete Levi-Civita transport.

The discrete setting of Knöppel et al. 2013/2015 (and Crane's stripes code), vectorized.

Conventions
-----------
* Halfedge ``h = 3 f + k`` of face ``f`` runs from ``F[f, k]`` (its *tail*) to
  ``F[f, (k+1) % 3]`` (its *head*). The corner ``(f, k)`` at the tail has the same index ``h``:
  the angular sector of that corner starts at halfedge ``h`` and turns counter-clockwise (about
  the face normal) to the direction ``F[f, k] -> F[f, (k+2) % 3]``.
* Vertex frames: around every vertex the outgoing halfedges are visited counter-clockwise from a
  *reference* halfedge (the outgoing boundary halfedge at boundary vertices, otherwise the
  lowest-numbered corner of the vertex); corner angles are accumulated and, at interior
  vertices only, rescaled by ``2π / Σ angles`` (so the angle sum is 2π). ``theta_tail[h]`` is
  the angle of halfedge ``h`` in its tail's frame; ``theta_head[h]`` the angle of the reverse
  direction (head -> tail) in the head's frame. For a boundary halfedge (no twin) the head angle
  is the end of the head's last corner sector.
* A tangent vector at vertex i with frame angle φ is ``cos φ e1_i + sin φ e2_i`` in 3D, with
  ``e1_i`` the reference halfedge projected to the tangent plane of the angle-weighted normal
  and ``e2_i = n_i × e1_i``. (Exact on flat meshes, the usual approximation elsewhere.)
* Transport from tail a to head b: ``rho[h] = theta_head[h] + π - theta_tail[h]``; a vector
  with angle φ at a has angle ``φ + rho`` at b (``r_ab = exp(i rho)``; an n-field uses
  ``exp(i n rho)``).
* Face holonomy ``Omega[f] = Σ_k (s_k - 1) β_k`` (β the corner angles, s the vertex scale):
  the angle defects of the vertices shared among their faces in proportion to the corner
  angles, so ``Σ_f Omega = 2π χ`` on a closed mesh.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fabflow.nodes.errors import KernelError

from . import operators as op
from .frames import any_perpendicular, vertex_tangent_frames

__all__ = ["Connectivity", "VertexFrames", "connectivity", "vertex_frames", "frame_matrices",
           "transport_angles", "face_indices", "frame_components", "frame_vectors",
           "MeshTopologyError"]

TWO_PI = 2.0 * np.pi


class MeshTopologyError(KernelError):
    """The mesh is not an oriented 2-manifold (with boundary) where the kernels need one."""


@dataclasses.dataclass(frozen=True)
class Connectivity:
    """Halfedge tables of an oriented triangle mesh.

    tail, head: (3m,) vertex ids of each halfedge; twin: (3m,) opposite halfedge or -1 on the
    boundary; edge: (3m,) undirected edge id; edges: (ne, 2) vertex ids with ``edges[:,0] <
    edges[:,1]``; n_vertices.
    """

    tail: np.ndarray
    head: np.ndarray
    twin: np.ndarray
    edge: np.ndarray
    edges: np.ndarray
    n_vertices: int


def connectivity(F: np.ndarray, n_vertices: int) -> Connectivity:
    """Halfedge tables; raises :class:`MeshTopologyError` on non-manifold or mis-oriented edges."""
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    tail = F.reshape(-1)
    head = F[:, [1, 2, 0]].reshape(-1)
    nh = tail.size
    n = int(n_vertices)
    key = tail * n + head
    order = np.argsort(key, kind="stable")
    sk = key[order]
    if nh and np.any(sk[1:] == sk[:-1]):
        bad = int(np.count_nonzero(sk[1:] == sk[:-1]))
        raise MeshTopologyError(
            f"{bad} directed edge(s) occur twice: the mesh is non-manifold or its faces are not "
            "consistently oriented (fix the mesh, e.g. with mesh repair / unify normals)")
    rkey = head * n + tail
    pos = np.searchsorted(sk, rkey)
    pos = np.minimum(pos, max(nh - 1, 0))
    found = sk[pos] == rkey if nh else np.zeros(0, bool)
    twin = np.where(found, order[pos], -1).astype(np.int64)
    lo, hi = np.minimum(tail, head), np.maximum(tail, head)
    ukey, edge = np.unique(lo * n + hi, return_inverse=True)
    edges = np.stack([ukey // n, ukey % n], axis=1)
    return Connectivity(tail, head, twin, edge.reshape(-1).astype(np.int64), edges, n)


@dataclasses.dataclass(frozen=True)
class VertexFrames:
    """Intrinsic vertex frames of a mesh (see the module docstring).

    theta_tail, theta_head: (3m,) halfedge angles; scale: (n,) angle rescaling (1 on the
    boundary); boundary: (n,) bool; e1, e2, normal: (n, 3) the 3D frame; holonomy: (m,) face
    holonomy Ω_f; angles: (m, 3) corner angles; cot: (m, 3) cotangents of the corner angles;
    nonmanifold: number of vertices whose corners form several fans (their frames are only
    consistent within a fan); conn: the :class:`Connectivity`.
    """

    theta_tail: np.ndarray
    theta_head: np.ndarray
    scale: np.ndarray
    boundary: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray
    holonomy: np.ndarray
    angles: np.ndarray
    cot: np.ndarray
    nonmanifold: int
    conn: Connectivity

    @property
    def rho(self) -> np.ndarray:
        """Transport angle per halfedge, tail -> head (``theta_head + π - theta_tail``)."""
        return self.theta_head + np.pi - self.theta_tail


def vertex_frames(V: np.ndarray, F: np.ndarray) -> VertexFrames:
    """Intrinsic vertex frames, halfedge angles and face holonomy (vectorized walk)."""
    V, F = op.as_arrays(V, F)
    n, m = V.shape[0], F.shape[0]
    conn = connectivity(F, n)
    ang = op.corner_angles(V, F)
    cot = op.cotangents(V, F)
    a = ang.reshape(-1)
    nc = 3 * m
    c = np.arange(nc)
    f, k = c // 3, c % 3
    vert = conn.tail
    # next corner counter-clockwise around the tail: twin of the halfedge entering the tail
    nxt = conn.twin[3 * f + (k + 2) % 3]
    is_start = conn.twin < 0  # outgoing boundary halfedge: start of a boundary fan
    boundary = np.zeros(n, bool)
    boundary[vert[is_start]] = True
    nstart = np.bincount(vert[is_start], minlength=n)
    cum = np.full(nc, np.nan)
    fan_start = np.full(nc, -1, np.int64)  # start corner of each corner's fan
    # starts: every boundary fan start, plus the lowest corner at interior vertices
    first = np.full(n, nc, np.int64)
    np.minimum.at(first, vert, c)
    interior_ref = first[(~boundary) & (first < nc)]
    starts = np.concatenate([c[is_start], interior_ref])
    # reference corner per vertex: lowest boundary start at boundary vertices
    ref = first.copy()
    bstart = c[is_start]
    if bstart.size:
        rb = np.full(n, nc, np.int64)
        np.minimum.at(rb, vert[bstart], bstart)
        ref[boundary] = rb[boundary]
    extra_fans = 0
    while True:
        cur = starts
        root = starts.copy()
        acc = np.zeros(cur.size)
        guard = 0
        while cur.size:
            cum[cur] = acc
            fan_start[cur] = root
            acc = acc + a[cur]
            nx = nxt[cur]
            keep = nx >= 0
            keep[keep] = np.isnan(cum[nx[keep]])
            cur, acc, root = nx[keep], acc[keep], root[keep]
            guard += 1
            if guard > nc + 1:  # pragma: no cover - cannot happen on valid tables
                raise MeshTopologyError("corner walk did not terminate")
        left = np.isnan(cum)
        if not left.any():
            break
        # corners of extra interior fans at one vertex (two cones touching): start them too
        lc = c[left]
        fl = np.full(n, nc, np.int64)
        np.minimum.at(fl, vert[lc], lc)
        starts = fl[fl < nc]
        extra_fans += starts.size
    total = np.bincount(vert, weights=a, minlength=n)
    scale = np.ones(n)
    inner = (~boundary) & (total > 0)
    scale[inner] = TWO_PI / total[inner]
    nonmanifold = int(np.count_nonzero(nstart > 1)) + extra_fans
    # the frame of a vertex is the fan of its reference corner; other fans (non-manifold
    # vertices only) keep their own zero direction
    theta_tail = scale[vert] * cum
    cb = 3 * f + (k + 1) % 3  # corner at the head inside the same face
    theta_head = scale[conn.head] * (cum[cb] + a[cb])
    # 3D frame from the reference halfedge, in the tangent plane of the angle-weighted normal
    N = op.vertex_normals(V, F)
    N[np.linalg.norm(N, axis=1) < 0.5] = (0.0, 0.0, 1.0)
    e1 = np.zeros((n, 3))
    used = ref < nc
    r = ref[used]
    d = V[conn.head[r]] - V[conn.tail[r]]
    e1[used] = d
    e1 -= np.einsum("ij,ij->i", e1, N)[:, None] * N
    nrm = np.linalg.norm(e1, axis=1)
    weak = nrm < 1e-300
    if weak.any():
        e1[weak] = any_perpendicular(N[weak])
        nrm[weak] = np.linalg.norm(e1[weak], axis=1)
    e1 /= nrm[:, None]
    e2 = np.cross(N, e1)
    hol = ((scale[F] - 1.0) * ang).sum(axis=1)
    return VertexFrames(theta_tail, theta_head, scale, boundary, e1, e2, N, hol, ang, cot,
                        nonmanifold, conn)


def frame_matrices(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Per-vertex frames (n, 3, 3), rows ``(e1, e2, n)``: the intrinsic frames of
    :func:`vertex_frames` (the frames of the n-direction field kernels), or, on a mesh without
    consistent halfedges (:class:`MeshTopologyError`), the extrinsic
    :func:`~fabflow.nodes.geometry.frames.vertex_tangent_frames` (same normal, first incident
    edge projected)."""
    try:
        fr = vertex_frames(V, F)
    except MeshTopologyError:
        return np.stack(vertex_tangent_frames(V, F), axis=1)
    return np.stack([fr.e1, fr.e2, fr.normal], axis=1)


def transport_angles(frames: VertexFrames) -> np.ndarray:
    """(3m,) transport angle tail -> head of every halfedge (see :class:`VertexFrames`)."""
    return frames.rho


def _wrap(x: np.ndarray) -> np.ndarray:
    """Angles to (-π, π]."""
    return x - TWO_PI * np.ceil((x - np.pi) / TWO_PI)


def face_indices(Z: np.ndarray, frames: VertexFrames, n: int) -> np.ndarray:
    """Integer index of an n-direction field ``Z = Xⁿ`` (per vertex) in every face, (m,).

    ``index_f = (Σ_edges wrap(arg Z_j - arg Z_i - n ρ_ij) + n Ω_f) / 2π``: the turning of Z
    relative to the transport around the face plus the face holonomy. Units are 1/n of a turn
    of X (a +1/2 line-field singularity has index +1), so the indices sum to ``n χ`` on a
    closed mesh. Faces with a zero vertex value get index 0.
    """
    conn = frames.conn
    Z = np.asarray(Z, dtype=np.complex128)
    phi = np.angle(Z)
    d = _wrap(phi[conn.head] - phi[conn.tail] - n * frames.rho)
    tot = d.reshape(-1, 3).sum(axis=1) + n * frames.holonomy
    idx = np.rint(tot / TWO_PI).astype(np.int64)
    F = conn.tail.reshape(-1, 3)
    zero = (np.abs(Z) == 0)[F].any(axis=1)
    idx[zero] = 0
    return idx


def frame_components(vectors: np.ndarray, frames: VertexFrames) -> np.ndarray:
    """Complex frame coordinates ``<v, e1> + i <v, e2>`` of per-vertex 3D vectors (n, 3)."""
    v = np.asarray(vectors, dtype=np.float64)
    return np.einsum("ij,ij->i", v, frames.e1) + 1j * np.einsum("ij,ij->i", v, frames.e2)


def frame_vectors(z: np.ndarray, frames: VertexFrames) -> np.ndarray:
    """3D tangent vectors ``Re z e1 + Im z e2`` of per-vertex complex numbers (n,) -> (n, 3)."""
    z = np.asarray(z, dtype=np.complex128)
    return z.real[:, None] * frames.e1 + z.imag[:, None] * frames.e2
