"""Reading, checking and repairing triangle meshes from files.

:func:`load_mesh` reads OBJ, PLY and OFF with its own small readers and STL, GLB/GLTF (and the
other formats trimesh knows) through ``trimesh.load(..., process=False)``; a ``trimesh.Scene``
is flattened by concatenating its geometry with the scene transforms. Materials and textures are
never loaded, so a missing image library (PIL) cannot break a load.

Why own readers for OBJ/PLY/OFF: trimesh splits OBJ vertices at texture/normal seams (spot.obj
comes back with 3225 instead of 2930 vertices, i.e. with holes along its UV seams), reads no
PLY triangle strips (igea.ply comes back as a point cloud) and fails on binary PLY polygons of
mixed sizes. The readers here keep the file's vertex numbering, triangulate polygons (fans) and
decode strips.

Bad input, decided once for every format:

- empty file, no vertices, or no faces: :class:`KernelError` (what is missing, how to fix it);
- face indices out of range: :class:`KernelError` naming the offending face ids;
- NaN/inf coordinates: with ``repair=True`` the faces that use such vertices are dropped (and
  the vertices with them) and a warning names the vertex ids; with ``repair=False`` a
  KernelError names them;
- polygons and triangle strips: triangulated (no warning, this is normal content);
- degenerate faces (repeated index or zero area), duplicate faces (same vertex set) and
  unreferenced vertices: removed with a warning that gives the counts (``repair=False``:
  kept, and the warning says so).

:func:`mesh_stats` measures a mesh (counts, bounds, area, boundary loops, edge and vertex
manifoldness, watertightness, degenerate/duplicate faces, unreferenced vertices, components);
the ``mesh.info`` node turns it into a Report.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from fabflow.nodes.errors import KernelError
from fabflow.nodes.geometry.checks import mesh_problem
from fabflow.nodes.types import Mesh

__all__ = ["LoadResult", "MeshRepaired", "load_mesh", "read_arrays", "clean_mesh", "mesh_stats",
           "save_mesh", "decode_tristrips", "triangulate_polygons", "SAVE_FORMATS"]

#: extensions :func:`save_mesh` writes
SAVE_FORMATS = (".ply", ".obj", ".stl", ".off", ".glb")


class MeshRepaired(UserWarning):
    """A mesh file was repaired while read (the message says what was removed and where)."""


@dataclasses.dataclass
class LoadResult:
    """A loaded (and, with ``repair``, repaired) mesh and the warnings about what was done."""

    mesh: Mesh
    warnings: list[str] = dataclasses.field(default_factory=list)


# ---------------------------------------------------------------------------------------------
# polygons and strips
def _fan(polys: np.ndarray) -> np.ndarray:
    k = polys.shape[1]
    tris = [np.column_stack([polys[:, 0], polys[:, i], polys[:, i + 1]]) for i in range(1, k - 1)]
    return np.stack(tris, axis=1).reshape(-1, 3)  # the triangles of one polygon together


def _ear_clip(poly: np.ndarray, V: np.ndarray) -> np.ndarray | None:
    """Ear clipping of one (possibly concave) planar-ish polygon; None when it fails."""
    P = V[poly]
    n = np.zeros(3)
    for i in range(len(P)):  # Newell normal
        a, b = P[i], P[(i + 1) % len(P)]
        n += [(a[1] - b[1]) * (a[2] + b[2]), (a[2] - b[2]) * (a[0] + b[0]),
              (a[0] - b[0]) * (a[1] + b[1])]
    if not np.linalg.norm(n) > 0:
        return None
    n /= np.linalg.norm(n)
    e1 = P[1] - P[0] - np.dot(P[1] - P[0], n) * n
    if not np.linalg.norm(e1) > 0:
        e1 = np.cross(n, [1.0, 0, 0]) if abs(n[0]) < 0.9 else np.cross(n, [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    q = np.column_stack([P @ e1, P @ e2])  # ccw in (e1, e2) by construction of n
    idx = list(range(len(poly)))
    out = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(idx) > 3 and guard < 4 * len(poly) ** 2:
        guard += 1
        m = len(idx)
        for t in range(m):
            i0, i1, i2 = idx[t - 1], idx[t], idx[(t + 1) % m]
            if cross(q[i0], q[i1], q[i2]) <= 0:
                continue  # reflex corner
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                if (cross(q[i0], q[i1], q[j]) >= 0 and cross(q[i1], q[i2], q[j]) >= 0
                        and cross(q[i2], q[i0], q[j]) >= 0):
                    inside = True
                    break
            if not inside:
                out.append((poly[i0], poly[i1], poly[i2]))
                idx.pop(t)
                break
        else:
            return None
    if len(idx) == 3:
        out.append(tuple(poly[i] for i in idx))
    return np.asarray(out, dtype=np.int64) if len(out) == len(poly) - 2 else None


def triangulate_polygons(polys: list[np.ndarray] | np.ndarray,
                         vertices: np.ndarray | None = None) -> np.ndarray:
    """Triangulate polygons (each a sequence of >= 3 vertex ids) into (m, 3) triangles.

    Polygons with fewer than 3 vertices are skipped; the triangles of each polygon come in
    the polygon's order. Without ``vertices``: fans from each polygon's first vertex. With
    them: quads are split along their shorter diagonal, convex n-gons fanned, and concave
    polygons ear-clipped (in their best-fit plane), so no triangle leaves its polygon.
    """
    V = None if vertices is None else np.asarray(vertices, dtype=np.float64)
    if isinstance(polys, np.ndarray) and polys.ndim == 2:
        polys = polys.astype(np.int64)
        k = polys.shape[1]
        if k < 3 or len(polys) == 0:
            return np.zeros((0, 3), np.int64)
        if k == 3:
            return polys
        if V is None or polys.max() >= len(V) or polys.min() < 0:
            return _fan(polys)  # out-of-range ids are reported later, by the checks
        P = V[polys]  # (n, k, 3)
        edges = np.roll(P, -1, axis=1) - P
        turn = np.cross(edges, np.roll(edges, -1, axis=1))  # at corner i + 1
        normal = turn.sum(axis=1)
        with np.errstate(invalid="ignore"):
            convex = np.all(np.einsum("nkd,nd->nk", turn, normal) >= 0, axis=1)
        if k == 4:
            d02 = np.linalg.norm(P[:, 2] - P[:, 0], axis=1)
            d13 = np.linalg.norm(P[:, 3] - P[:, 1], axis=1)
            alt = d13 < d02 - 1e-12 * (d13 + d02)  # shorter diagonal (ties: 0 -- 2)
            # a concave quad must be cut through its reflex corner r: diagonal r -- r + 2
            if not convex.all():
                with np.errstate(invalid="ignore"):
                    dots = np.einsum("nkd,nd->nk", turn, normal)
                reflex = (np.argmin(np.nan_to_num(dots, nan=0.0), axis=1) + 1) % 4
                alt = np.where(convex, alt, reflex % 2 == 1)
            tri = np.where(alt[:, None, None],
                           np.stack([polys[:, [0, 1, 3]], polys[:, [1, 2, 3]]], axis=1),
                           np.stack([polys[:, [0, 1, 2]], polys[:, [0, 2, 3]]], axis=1))
            return tri.reshape(-1, 3)
        out = _fan(polys).reshape(len(polys), k - 2, 3)
        for i in np.flatnonzero(~convex):
            t = _ear_clip(polys[i], V)
            if t is not None:
                out[i] = t
        return out.reshape(-1, 3)
    by_len: dict[int, list[int]] = {}
    polys = list(polys)
    for i, p in enumerate(polys):
        by_len.setdefault(len(p), []).append(i)
    parts, order = [], []
    for k, idx in by_len.items():
        if k < 3:
            continue
        arr = np.asarray([polys[i] for i in idx], dtype=np.int64).reshape(len(idx), k)
        parts.append(triangulate_polygons(arr, V))
        order.append(np.repeat(np.asarray(idx), k - 2))
    if not parts:
        return np.zeros((0, 3), np.int64)
    tris = np.vstack(parts)
    return tris[np.argsort(np.concatenate(order), kind="stable")]


def decode_tristrips(strips: np.ndarray | list) -> np.ndarray:
    """Triangles of triangle strips: ``-1`` restarts a strip, winding alternates.

    Triangle i of a strip s is (s[i], s[i+1], s[i+2]) for even i and (s[i+1], s[i], s[i+2]) for
    odd i, so all triangles keep the orientation of the first. Triangles that repeat a vertex
    (the joins some writers use instead of -1) are dropped.
    """
    if isinstance(strips, np.ndarray) and strips.ndim == 1:
        seqs = [strips]
    else:
        seqs = [np.asarray(s).ravel() for s in strips]
    out = []
    for seq in seqs:
        seq = np.asarray(seq, dtype=np.int64)
        if seq.size == 0:
            continue
        cut = np.flatnonzero(seq < 0)
        starts = np.r_[0, cut + 1]
        ends = np.r_[cut, len(seq)]
        for a, b in zip(starts, ends, strict=True):
            s = seq[a:b]
            if len(s) < 3:
                continue
            t = np.column_stack([s[:-2], s[1:-1], s[2:]])
            odd = np.arange(len(t)) % 2 == 1
            t[odd, 0], t[odd, 1] = s[1:-1][odd], s[:-2][odd]
            out.append(t)
    if not out:
        return np.zeros((0, 3), np.int64)
    tris = np.vstack(out)
    ok = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
    return tris[ok]


# ---------------------------------------------------------------------------------------------
# readers
def _bad(path: str, what: str, fix: str) -> KernelError:
    return KernelError(f"{path}: {what}. {fix}")


def _read_obj(path: str) -> tuple[np.ndarray, np.ndarray, int]:
    """Vertices and triangles of an OBJ ('v' and 'f' records; everything else ignored)."""
    with open(path, "rb") as fh:
        text = fh.read().decode("utf-8", errors="replace")
    text = text.replace("\\\r\n", " ").replace("\\\n", " ")
    verts: list[list[float]] = []
    polys: list[list[int]] = []
    bad_lines: list[int] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        if len(line) < 2:
            continue
        if line[0] in " \t":
            line = line.lstrip()
            if len(line) < 2:
                continue
        c0, c1 = line[0], line[1]
        if c0 == "v" and (c1 == " " or c1 == "\t"):
            parts = line.split()
            try:
                verts.append([float(parts[1]), float(parts[2]), float(parts[3])])
            except (IndexError, ValueError):
                bad_lines.append(lineno)
                verts.append([np.nan, np.nan, np.nan])
        elif c0 == "f" and (c1 == " " or c1 == "\t"):
            try:
                ids = [int(tok.split("/", 1)[0]) for tok in line.split()[1:]]
            except ValueError:
                bad_lines.append(lineno)
                continue
            n = len(verts)
            # 1-based; negative = relative to the vertices read so far
            polys.append([i - 1 if i > 0 else n + i if i < 0 else -(10**12) for i in ids])
    if bad_lines:
        raise _bad(path, f"unreadable 'v'/'f' records on lines {bad_lines[:10]}"
                   + (" ..." if len(bad_lines) > 10 else ""),
                   "Fix or remove those lines (each 'v' needs x y z, each 'f' vertex numbers).")
    V = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    F = triangulate_polygons(polys, V)
    return V, F, len(polys)


def _read_off(path: str) -> tuple[np.ndarray, np.ndarray, int]:
    """OFF / COFF / NOFF: one vertex and one face per line (face colours after the ids are
    ignored); files that wrap records across lines are read as a token stream."""
    with open(path, "rb") as fh:
        text = fh.read().decode("utf-8", errors="replace")
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines:
        raise _bad(path, "the file is empty", "Export the mesh again.")
    m = re.match(r"^(ST)?(C)?(N)?(4)?(n)?OFF(.*)$", lines[0])
    if not m:
        raise _bad(path, f"not an OFF file (first line {lines[0]!r})", "Check the file type.")
    try:
        V, polys = _read_off_lines(path, lines)
    except KernelError:
        # token stream: vertices of 3 coordinates (+ normals/colours), faces 'k i1 .. ik'
        # without colours
        tokens = (m.group(6) + " " + " ".join(lines[1:])).split()
        try:
            nv, nf = int(tokens[0]), int(tokens[1])
            cols = 3 + (3 if m.group(3) else 0) + (4 if m.group(2) else 0) + \
                (2 if m.group(1) else 0)
            body = tokens[3:]
            V = np.asarray(body[: nv * cols], dtype=np.float64).reshape(nv, cols)[:, :3]
            pos = nv * cols
            polys = []
            for _ in range(nf):
                k = int(body[pos])
                polys.append([int(x) for x in body[pos + 1: pos + 1 + k]])
                pos += 1 + k
        except (IndexError, ValueError):
            raise _bad(path, "the OFF data is truncated or malformed",
                       "Export the mesh again; the header counts must match the data.") from None
    return V, triangulate_polygons(polys, V), len(polys)


def _read_off_lines(path: str, lines: list[str]) -> tuple[np.ndarray, list[list[int]]]:
    """Line-based OFF reader (faces may carry colours after their indices)."""
    try:
        head = lines[0].split()
        counts = head[1:] if len(head) > 1 else lines[1].split()
        start = 1 if len(head) > 1 else 2
        nv, nf = int(counts[0]), int(counts[1])
        V = np.asarray([ln.split()[:3] for ln in lines[start:start + nv]],
                       dtype=np.float64).reshape(-1, 3)
        polys = []
        for ln in lines[start + nv:start + nv + nf]:
            t = ln.split()
            k = int(t[0])
            if len(t) < 1 + k:
                raise ValueError(f"face line {ln!r} lists fewer than {k} vertices")
            polys.append([int(x) for x in t[1:1 + k]])
    except (IndexError, ValueError) as e:
        raise _bad(path, f"the OFF data is truncated or malformed ({e})",
                   "Export the mesh again; the header counts must match the data.") from None
    if len(V) != nv or len(polys) != nf:
        raise _bad(path, f"the header announces {nv} vertices and {nf} faces but the file "
                   f"holds {len(V)} and {len(polys)}", "Export the mesh again.")
    return V, polys


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _read_ply(path: str) -> dict[str, dict[str, Any]]:
    """All elements of a PLY file: ``{element: {property: array or list of arrays}}``."""
    with open(path, "rb") as fh:
        data = fh.read()
    if not data.startswith(b"ply"):
        raise _bad(path, "not a PLY file (it does not start with 'ply')", "Check the file type.")
    end = data.find(b"end_header")
    if end < 0:
        raise _bad(path, "the PLY header has no 'end_header'", "The file is truncated.")
    nl = data.find(b"\n", end)
    header = data[:end].decode("ascii", errors="replace").splitlines()
    body = data[nl + 1:] if nl >= 0 else b""
    fmt = None
    elements: list[tuple[str, int, list[tuple]]] = []
    for line in header:
        t = line.split()
        if not t:
            continue
        if t[0] == "format":
            fmt = t[1]
        elif t[0] == "element":
            elements.append((t[1], int(t[2]), []))
        elif t[0] == "property" and elements:
            if t[1] == "list":
                elements[-1][2].append((t[4], "list", _PLY_TYPES[t[2]], _PLY_TYPES[t[3]]))
            else:
                elements[-1][2].append((t[2], "scalar", _PLY_TYPES[t[1]], None))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise _bad(path, f"unknown PLY format {fmt!r}", "Use ascii or binary PLY.")
    out: dict[str, dict[str, Any]] = {}
    if fmt == "ascii":
        tokens = body.split()
        pos = 0
        for name, count, props in elements:
            cols: dict[str, Any] = {}
            if all(kind == "scalar" for _, kind, _, _ in props):
                k = len(props)
                block = np.asarray(tokens[pos:pos + count * k], dtype=np.float64)
                if block.size != count * k:
                    raise _bad(path, f"element '{name}' is truncated", "Export the file again.")
                block = block.reshape(count, k)
                pos += count * k
                for j, (pname, _, dt, _) in enumerate(props):
                    cols[pname] = block[:, j].astype(dt)
            else:
                rows: dict[str, list] = {p[0]: [] for p in props}
                try:
                    for _ in range(count):
                        for pname, kind, _dt, it in props:
                            if kind == "scalar":
                                rows[pname].append(float(tokens[pos]))
                                pos += 1
                            else:
                                k = int(float(tokens[pos]))
                                rows[pname].append(np.asarray(tokens[pos + 1:pos + 1 + k],
                                                              dtype=np.float64).astype(it))
                                pos += 1 + k
                except (IndexError, ValueError):
                    raise _bad(path, f"element '{name}' is truncated or malformed",
                               "Export the file again.") from None
                for pname, kind, dt, _ in props:
                    cols[pname] = np.asarray(rows[pname], dtype=dt) if kind == "scalar" \
                        else rows[pname]
            out[name] = cols
        return out
    bo = "<" if fmt == "binary_little_endian" else ">"
    pos = 0
    for name, count, props in elements:
        cols = {}
        if all(kind == "scalar" for _, kind, _, _ in props):
            dt = np.dtype([(p[0], bo + p[2]) for p in props])
            nbytes = dt.itemsize * count
            if pos + nbytes > len(body):
                raise _bad(path, f"element '{name}' is truncated ({count} rows announced)",
                           "Export the file again.")
            arr = np.frombuffer(body, dtype=dt, count=count, offset=pos)
            pos += nbytes
            for p in props:
                cols[p[0]] = arr[p[0]].copy()
            out[name] = cols
            continue
        # try: every list in the element has the length of the first row's
        fixed = _ply_fixed_rows(body, pos, count, props, bo)
        if fixed is not None:
            cols, pos = fixed
        else:
            cols, pos = _ply_rows(path, name, body, pos, count, props, bo)
        out[name] = cols
    return out


def _ply_fixed_rows(body: bytes, pos: int, count: int, props: list, bo: str):
    fields = []
    p = pos
    for pname, kind, dt, it in props:
        if kind == "scalar":
            fields.append((pname, bo + dt))
            p += np.dtype(dt).itemsize
        else:
            if p + np.dtype(dt).itemsize > len(body):
                return None
            k = int(np.frombuffer(body, dtype=bo + dt, count=1, offset=p)[0])
            fields.append((pname + "__n", bo + dt))
            fields.append((pname, bo + it, (k,)))
            p += np.dtype(dt).itemsize + k * np.dtype(it).itemsize
    dtype = np.dtype(fields)
    if count == 0:
        return {pr[0]: np.zeros(0) for pr in props}, pos
    if pos + dtype.itemsize * count > len(body):
        return None
    arr = np.frombuffer(body, dtype=dtype, count=count, offset=pos)
    cols = {}
    for pname, kind, _, _ in props:
        if kind == "list":
            k = arr[pname].shape[1] if arr[pname].ndim == 2 else 1
            if not np.all(arr[pname + "__n"] == k):
                return None
            cols[pname] = arr[pname].reshape(count, -1).copy()
        else:
            cols[pname] = arr[pname].copy()
    return cols, pos + dtype.itemsize * count


def _ply_rows(path: str, name: str, body: bytes, pos: int, count: int, props: list, bo: str):
    """Row-by-row binary reader for lists of varying length (mixed polygons)."""
    rows: dict[str, list] = {p[0]: [] for p in props}
    try:
        for _ in range(count):
            for pname, kind, dt, it in props:
                d = np.dtype(bo + dt)
                v = np.frombuffer(body, dtype=d, count=1, offset=pos)[0]
                pos += d.itemsize
                if kind == "scalar":
                    rows[pname].append(v)
                else:
                    di = np.dtype(bo + it)
                    k = int(v)
                    rows[pname].append(np.frombuffer(body, dtype=di, count=k, offset=pos))
                    pos += k * di.itemsize
    except ValueError:
        raise _bad(path, f"element '{name}' is truncated ({count} rows announced)",
                   "Export the file again.") from None
    cols = {p[0]: (np.asarray(rows[p[0]]) if p[1] == "scalar" else rows[p[0]]) for p in props}
    return cols, pos


def _ply_arrays(path: str) -> tuple[np.ndarray, np.ndarray, int]:
    els = _read_ply(path)
    vert = els.get("vertex") or els.get("vertices")
    if vert is None or not all(k in vert for k in ("x", "y", "z")):
        raise _bad(path, "the PLY file has no 'vertex' element with x, y, z",
                   "Export the mesh with vertex positions.")
    V = np.column_stack([np.asarray(vert[k], dtype=np.float64) for k in ("x", "y", "z")])
    tris: list[np.ndarray] = []
    n_polys = 0
    for ename in ("face", "faces"):
        el = els.get(ename)
        if el is None:
            continue
        key = next((k for k in ("vertex_indices", "vertex_index") if k in el), None)
        if key is None:
            key = next((k for k, v in el.items() if isinstance(v, list)
                        or (isinstance(v, np.ndarray) and v.ndim == 2)), None)
        if key is None:
            continue
        polys = el[key]
        n_polys += len(polys)
        tris.append(triangulate_polygons(polys if isinstance(polys, np.ndarray)
                                         else [np.asarray(p) for p in polys], V))
    for ename in ("tristrips", "tristrip", "strips"):
        el = els.get(ename)
        if el is None:
            continue
        key = next((k for k in ("vertex_indices", "vertex_index") if k in el), None)
        if key is None:
            key = next(iter(el), None)
        if key is None:
            continue
        strips = el[key]
        seqs = list(strips) if not isinstance(strips, np.ndarray) or strips.ndim == 2 else \
            [strips]
        t = decode_tristrips([np.asarray(s).ravel() for s in seqs])
        n_polys += len(t)
        tris.append(t)
    F = np.vstack(tris) if tris else np.zeros((0, 3), np.int64)
    return V, F.astype(np.int64), n_polys


def _scene_arrays(path: str) -> tuple[np.ndarray, np.ndarray, int]:
    import trimesh

    kw: dict[str, Any] = {"process": False, "skip_materials": True}
    try:
        loaded = trimesh.load(path, **kw)
    except TypeError:
        kw.pop("skip_materials")
        loaded = trimesh.load(path, **kw)
    except ImportError as e:  # an optional image or format library is missing
        raise _bad(path, f"trimesh needs a missing library for this file ({e})",
                   "Convert the mesh to PLY or OBJ, or install the library named.") from None
    except Exception as e:
        raise _bad(path, f"trimesh cannot read this file ({type(e).__name__}: {e})",
                   "Check the file, or convert it to PLY or OBJ.") from None
    meshes: list[tuple[np.ndarray, np.ndarray]] = []
    if isinstance(loaded, trimesh.Scene):
        for node_name in loaded.graph.nodes_geometry:
            transform, geom_name = loaded.graph[node_name]
            g = loaded.geometry.get(geom_name)
            if isinstance(g, trimesh.Trimesh) and len(g.faces):
                v = np.asarray(g.vertices, dtype=np.float64)
                v = v @ np.asarray(transform)[:3, :3].T + np.asarray(transform)[:3, 3]
                meshes.append((v, np.asarray(g.faces, dtype=np.int64)))
    elif isinstance(loaded, trimesh.Trimesh):
        meshes.append((np.asarray(loaded.vertices, np.float64),
                       np.asarray(loaded.faces, np.int64)))
    elif hasattr(loaded, "vertices"):
        meshes.append((np.asarray(loaded.vertices, np.float64), np.zeros((0, 3), np.int64)))
    if not meshes:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), 0
    off = np.cumsum([0] + [len(v) for v, _ in meshes[:-1]])
    V = np.vstack([v for v, _ in meshes])
    F = np.vstack([f + o for (_, f), o in zip(meshes, off, strict=True)])
    if Path(path).suffix.lower() == ".stl" or len(meshes) > 1:
        # triangle soup (STL) and scene parts: weld exactly coincident vertices
        V, inv = np.unique(V, axis=0, return_inverse=True)
        F = inv.reshape(-1)[F]
    return V, F, len(F)


def read_arrays(path: str) -> tuple[np.ndarray, np.ndarray, int]:
    """Raw ``(vertices, triangles, polygon count)`` of a mesh file, before any checking."""
    p = str(path)
    if not os.path.exists(p):
        raise KernelError(f"{p}: no such file. Check the path (relative paths start from the "
                          "folder the graph runs in).")
    if os.path.isdir(p):
        raise KernelError(f"{p}: is a folder, not a mesh file. Name the file itself.")
    if os.path.getsize(p) == 0:
        raise _bad(p, "the file is empty (0 bytes)", "Export the mesh again.")
    ext = Path(p).suffix.lower()
    try:
        if ext == ".obj":
            return _read_obj(p)
        if ext == ".ply":
            return _ply_arrays(p)
        if ext == ".off":
            return _read_off(p)
    except KernelError:
        raise
    except (ValueError, IndexError, KeyError, OverflowError, MemoryError) as e:
        raise _bad(p, f"the {ext[1:].upper()} data is malformed ({type(e).__name__}: {e})",
                   "Export the mesh again, or convert it with MeshLab.") from None
    if ext == ".stl":
        _check_binary_stl(p)
    return _scene_arrays(p)


def _check_binary_stl(path: str) -> None:
    """A binary STL is an 80-byte header, a uint32 triangle count N and 50 bytes per
    triangle: a file shorter than 84 + 50 N that is not ASCII STL is truncated (trimesh would
    read it as empty: "holds no vertices")."""
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(84)
        sample = head + fh.read(4096)
    if len(head) < 84:
        if head.lstrip().lower().startswith(b"solid"):
            return  # a (tiny) ASCII STL: trimesh says what it holds
        raise _bad(path, f"the file is truncated: {size} bytes, shorter than the 84-byte "
                   "header of a binary STL", "Export the mesh again.")
    n = int.from_bytes(head[80:84], "little")
    expected = 84 + 50 * n
    if size >= expected:
        return
    ascii_stl = head.lstrip().lower().startswith(b"solid") and b"facet" in sample.lower() \
        and all(b < 128 for b in sample)
    if ascii_stl:
        return
    whole = max(0, (size - 84) // 50)
    raise _bad(path, f"the binary STL is truncated: it declares {n} triangles but holds bytes "
               f"for {whole} ({size} bytes, {expected} expected)",
               "Export or copy the file again; it was cut off.")


# ---------------------------------------------------------------------------------------------
# checking and repair
def _ids(a: np.ndarray, n: int = 10) -> str:
    a = np.asarray(a).ravel()
    s = ", ".join(str(int(x)) for x in a[:n])
    return s + (f", ... ({len(a)} in all)" if len(a) > n else "")


def _face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    if not len(F):
        return np.zeros(0)
    t = V[F]
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)


def _degenerate(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Faces with a repeated vertex or (relative to the mesh size) zero area."""
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    used = np.unique(F)
    diag = float(np.linalg.norm(np.ptp(V[used], axis=0))) if len(used) else 1.0
    with np.errstate(invalid="ignore", over="ignore"):
        area = _face_areas(V, F)
    return rep | ~(area > 1e-12 * diag * diag)


def _duplicates(F: np.ndarray) -> np.ndarray:
    """Faces whose vertex set repeats an earlier face's (the first one is kept)."""
    if not len(F):
        return np.zeros(0, bool)
    key = np.sort(F, axis=1)
    n = int(key.max()) + 1
    if n < 2**21:
        _, first = np.unique((key[:, 0] << 42) | (key[:, 1] << 21) | key[:, 2],
                             return_index=True)
    else:
        _, first = np.unique(key, axis=0, return_index=True)
    dup = np.ones(len(F), bool)
    dup[first] = False
    return dup


def clean_mesh(V: np.ndarray, F: np.ndarray, *, source: str = "mesh", repair: bool = True,
               ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Check raw arrays; return repaired ``(vertices, faces, warnings)`` (see module doc)."""
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    warnings: list[str] = []
    if len(V) == 0:
        raise _bad(source, "the file holds no vertices", "Export the mesh again, with geometry.")
    if len(F) == 0:
        raise _bad(source, f"the file holds {len(V)} vertices but no faces (a point cloud?)",
                   "Export a surface mesh with faces, or reconstruct one (e.g. in MeshLab).")
    out = np.flatnonzero(np.any((F < 0) | (F >= len(V)), axis=1))
    if len(out):
        raise _bad(source, f"faces {_ids(out)} use vertex indices outside 0..{len(V) - 1}",
                   "The file is corrupt or truncated: export it again.")
    bad_v = np.flatnonzero(~np.all(np.isfinite(V), axis=1))
    if len(bad_v):
        used = np.zeros(len(V), bool)
        used[F.ravel()] = True
        bad_used = bad_v[used[bad_v]]
        if len(bad_used):
            if not repair:
                raise _bad(source, f"vertices {_ids(bad_used)} have NaN or infinite "
                           "coordinates", "Fix them in the modeller, or load with repair on "
                           "to drop the faces that use them.")
            bad_mask = np.zeros(len(V), bool)
            bad_mask[bad_v] = True
            drop = np.any(bad_mask[F], axis=1)
            F = F[~drop]
            warnings.append(f"{source}: vertices {_ids(bad_used)} have NaN/inf coordinates; "
                            f"dropped the {int(drop.sum())} faces that use them")
            if len(F) == 0:
                raise _bad(source, "every face uses a vertex with NaN/inf coordinates",
                           "Export the mesh again.")
    deg = _degenerate(V, F)
    if deg.any():
        if repair:
            F = F[~deg]
            warnings.append(f"{source}: removed {int(deg.sum())} degenerate faces "
                            "(repeated vertex or zero area)")
            if len(F) == 0:
                raise _bad(source, "every face is degenerate (zero area)",
                           "Export the mesh again.")
        else:
            warnings.append(f"{source}: {int(deg.sum())} degenerate faces (kept: repair off)")
    dup = _duplicates(F)
    if dup.any():
        if repair:
            F = F[~dup]
            warnings.append(f"{source}: removed {int(dup.sum())} duplicate faces")
        else:
            warnings.append(f"{source}: {int(dup.sum())} duplicate faces (kept: repair off)")
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    n_unref = int((~used).sum())
    if n_unref:
        if repair or len(bad_v):
            remap = np.cumsum(used) - 1
            V = V[used]
            F = remap[F]
            warnings.append(f"{source}: removed {n_unref} unreferenced vertices")
        else:
            warnings.append(f"{source}: {n_unref} unreferenced vertices (kept: repair off)")
    return V, F, warnings


def load_mesh(path: str, *, repair: bool = True) -> LoadResult:
    """Read a mesh file (OBJ, PLY, STL, OFF, GLB, ...) into a checked triangle :class:`Mesh`.

    Raises KernelError for files that cannot give a mesh; see the module docstring for what is
    repaired. (The ``mesh.load`` node resolves the path through its Context first.)
    """
    p = str(path)
    V, F, _ = read_arrays(p)
    V, F, warnings = clean_mesh(V, F, source=os.path.basename(p) or p, repair=repair)
    return LoadResult(Mesh(V, F, name=Path(p).stem), warnings)


def save_mesh(mesh: Mesh, path: str) -> str:
    """Write ``mesh`` with the format of ``path``'s extension (:data:`SAVE_FORMATS`)."""
    ext = Path(path).suffix.lower()
    if ext not in SAVE_FORMATS:
        raise KernelError(f"{path}: cannot write '{ext or 'no extension'}' files. Use one of "
                          f"{', '.join(SAVE_FORMATS)}.")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    import trimesh

    tm = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False,
                         validate=False)
    if ext == ".obj":
        data = trimesh.exchange.obj.export_obj(tm, include_normals=False, include_color=False,
                                               include_texture=False)
    elif ext == ".ply":
        data = trimesh.exchange.ply.export_ply(tm, encoding="binary", vertex_normal=False)
    else:
        data = tm.export(file_type=ext[1:])
    with open(path, "wb") as fh:
        fh.write(data.encode() if isinstance(data, str) else data)
    return str(path)


# ---------------------------------------------------------------------------------------------
# measuring
def _components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    return connected_components(g, directed=False)[1]


def mesh_stats(vertices: np.ndarray, faces: np.ndarray) -> dict[str, Any]:
    """Counts, bounds, area and topology of a triangle mesh (no repair), as plain numbers.

    Keys: n_vertices, n_faces, bounds_min, bounds_max, size, area, volume (None unless
    watertight and consistently wound), n_edges, boundary_edges, boundary_loops,
    non_manifold_edges, non_manifold_vertices, edge_manifold, vertex_manifold, watertight,
    winding_consistent, euler_characteristic, degenerate_faces, duplicate_faces,
    unreferenced_vertices, nonfinite_vertices, components.
    """
    V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    problem = mesh_problem(np.zeros_like(V), F)  # indices only: NaN coordinates are counted
    if problem:
        raise KernelError(problem)
    nv, nf = len(V), len(F)
    finite = np.all(np.isfinite(V), axis=1)
    used = np.zeros(nv, bool)
    if nf:
        used[F.ravel()] = True
    pts = V[used & finite] if (used & finite).any() else V[finite]
    lo = pts.min(axis=0) if len(pts) else np.zeros(3)
    hi = pts.max(axis=0) if len(pts) else np.zeros(3)
    s: dict[str, Any] = {
        "n_vertices": nv, "n_faces": nf,
        "bounds_min": lo.tolist(), "bounds_max": hi.tolist(), "size": (hi - lo).tolist(),
        "nonfinite_vertices": int((~finite).sum()),
        "unreferenced_vertices": int((~used).sum()),
    }
    if nf == 0:
        s.update(area=0.0, volume=None, n_edges=0, boundary_edges=0, boundary_loops=0,
                 non_manifold_edges=0, non_manifold_vertices=0, edge_manifold=True,
                 vertex_manifold=True, watertight=False, winding_consistent=True,
                 euler_characteristic=int(used.sum()), degenerate_faces=0, duplicate_faces=0,
                 components=0)
        return s
    with np.errstate(invalid="ignore", over="ignore"):
        areas = _face_areas(V, F)
    s["area"] = float(np.nansum(areas))
    s["degenerate_faces"] = int(_degenerate(V, F).sum())
    s["duplicate_faces"] = int(_duplicates(F).sum())
    # edges
    he = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])  # half-edges, face-major blocks
    he_face = np.tile(np.arange(nf), 3)
    und = np.sort(he, axis=1)
    _, first_he, inv, counts = np.unique(und[:, 0] * np.int64(nv) + und[:, 1],
                                         return_index=True, return_inverse=True,
                                         return_counts=True)
    uniq = und[first_he]
    inv = inv.reshape(-1)
    n_edges = len(uniq)
    s["n_edges"] = int(n_edges)
    boundary = counts == 1
    s["boundary_edges"] = int(boundary.sum())
    s["non_manifold_edges"] = int((counts > 2).sum())
    s["edge_manifold"] = s["non_manifold_edges"] == 0
    # winding: on a manifold edge the two half-edges run opposite ways
    fwd = he[:, 0] < he[:, 1]
    inner = counts[inv] == 2
    same_dir = np.zeros(n_edges, np.int64)
    np.add.at(same_dir, inv[inner], np.where(fwd[inner], 1, -1))
    s["winding_consistent"] = bool(np.all(same_dir[counts == 2] == 0))
    s["watertight"] = bool(np.all(counts == 2))
    # boundary loops: components of the boundary-edge graph
    if boundary.any():
        be = uniq[boundary]
        vids, local = np.unique(be, return_inverse=True)
        local = local.reshape(-1, 2)
        lab = _components(len(vids), local[:, 0], local[:, 1])
        s["boundary_loops"] = int(len(np.unique(lab)))
    else:
        s["boundary_loops"] = 0
    # vertex manifoldness: the faces around a vertex form one fan (corners joined across edges)
    corner = np.arange(3 * nf).reshape(nf, 3)  # corner (f, k) = 3 f + k
    # half-edge block j (0, 1, 2) of face f goes from corner k=j to corner k=(j+1)%3
    j = np.repeat(np.arange(3), nf)
    c_from = corner[he_face, j]
    c_to = corner[he_face, (j + 1) % 3]
    order = np.argsort(inv, kind="stable")
    inv_s = inv[order]
    starts = np.flatnonzero(np.r_[True, inv_s[1:] != inv_s[:-1]])
    first = order[starts]
    rep = first[np.searchsorted(starts, np.arange(len(inv_s)), side="right") - 1]
    # link every half-edge of an edge with the edge's first half-edge, matching vertex ids
    other = order
    base = rep
    a_ids, b_ids = [], []
    same = he[other, 0] == he[base, 0]
    a_ids.append(np.where(same, c_from[other], c_to[other]))
    b_ids.append(c_from[base])
    a_ids.append(np.where(same, c_to[other], c_from[other]))
    b_ids.append(c_to[base])
    lab = _components(3 * nf, np.concatenate(a_ids), np.concatenate(b_ids))
    cv = F.ravel()  # vertex of corner 3f+k
    fans = np.unique(cv * np.int64(3 * nf) + lab)
    per_vertex = np.bincount(fans // (3 * nf), minlength=nv)
    s["non_manifold_vertices"] = int((per_vertex > 1).sum())
    s["vertex_manifold"] = s["non_manifold_vertices"] == 0
    # components (through shared edges) and Euler characteristic
    comp = _components(nv, he[:, 0], he[:, 1])
    s["components"] = int(len(np.unique(comp[used])))
    s["euler_characteristic"] = int(used.sum() - n_edges + nf)
    vol = None
    if s["watertight"] and s["winding_consistent"]:
        t = V[F]
        vol = float(np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0)
    s["volume"] = vol
    return s
