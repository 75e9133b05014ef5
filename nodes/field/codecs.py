"""File codecs, pictures and examples of the field types (registered on import of the domain).

``DirectionField`` and ``StripePattern`` are written as one compressed ``.npz`` (every field, the
mesh as ``mesh_vertices``/``mesh_faces``/``mesh_name``) with a PNG picture beside it when the
value knows its mesh.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import numpy as np

from fabflow.engine.types import register_codec, register_example, register_picture
from fabflow.nodes.codecs import mesh_arrays, mesh_from_arrays
from fabflow.nodes.types import Mesh
from fabflow.nodes.viz import render

from .isolines import stripe_isolines
from .types import DirectionField, StripePattern

log = logging.getLogger(__name__)


def _df_arrays(df: DirectionField, prefix: str = "") -> dict:
    d = {prefix + f.name: getattr(df, f.name) for f in dataclasses.fields(df)
         if f.name not in ("mesh", "magnitude")}
    if df.magnitude is not None:
        d[prefix + "magnitude"] = df.magnitude
    return d


def _df_from(d: Any, prefix: str, mesh: Mesh | None) -> DirectionField:
    p = prefix
    return DirectionField(
        z=d[p + "z"], n=int(d[p + "n"]), e1=d[p + "e1"], normal=d[p + "normal"],
        singular_faces=d[p + "singular_faces"], singular_index=d[p + "singular_index"],
        magnitude=d[p + "magnitude"] if p + "magnitude" in d else None,
        eigenvalue=float(d[p + "eigenvalue"]), lambda_t=float(d[p + "lambda_t"]),
        mesh=mesh, name=str(d[p + "name"]))


def _savez(path: Path, d: dict) -> list[Path]:
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **{k: np.asarray(v) for k, v in d.items()})
    return [Path(path)]


def _write_df(df: DirectionField, path: Path) -> list[Path]:
    return _savez(path, {**_df_arrays(df), **mesh_arrays(df.mesh)})


def _read_df(path: Path) -> DirectionField:
    with np.load(path, allow_pickle=False) as d:
        return _df_from(d, "", mesh_from_arrays(d))


def _df_picture(df: DirectionField, stem: Path) -> list[Path]:
    if df.mesh is None:
        return []
    V, F = df.mesh.vertices, df.mesh.faces
    pts = V[F[np.asarray(df.singular_faces, dtype=np.int64)]].mean(axis=1) \
        if len(df.singular_faces) else None
    h = float(np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1).mean()) if len(F) else 1.0
    X = df.to_vectors() * (0.8 * h)
    return [render.mesh_png(
        Path(stem).with_suffix(".png"), V, F, arrows=(V, X), points=pts,
        title=f"{df.name or 'direction field'} (n = {df.n}, "
              f"{len(df.singular_faces)} singular faces)")]


def _write_sp(sp: StripePattern, path: Path) -> list[Path]:
    d = {f.name: getattr(sp, f.name) for f in dataclasses.fields(sp)
         if f.name not in ("mesh", "field")}
    d.update(_df_arrays(sp.field, "field_"))
    d.update(mesh_arrays(sp.mesh))
    if sp.field.mesh is not sp.mesh:  # the line field on another (or no) mesh: keep it apart
        d["field_has_own_mesh"] = True
        d.update(mesh_arrays(sp.field.mesh, "field_mesh_"))
    return _savez(path, d)


def _read_sp(path: Path) -> StripePattern:
    with np.load(path, allow_pickle=False) as d:
        mesh = mesh_from_arrays(d)
        fmesh = mesh_from_arrays(d, "field_mesh_") if "field_has_own_mesh" in d else mesh
        fd = _df_from(d, "field_", fmesh)
        return StripePattern(
            alpha=d["alpha"], alpha_end=d["alpha_end"], psi=d["psi"], fork=d["fork"],
            branch_faces=d["branch_faces"], singular_faces=d["singular_faces"], field=fd,
            frequency=d["frequency"], rotate=float(d["rotate"]),
            eigenvalue=float(d["eigenvalue"]), mesh=mesh, name=str(d["name"]))


def _sp_picture(sp: StripePattern, stem: Path) -> list[Path]:
    if sp.mesh is None:
        return []
    V, F = sp.mesh.vertices, sp.mesh.faces
    lines = stripe_isolines(V, F, sp.alpha, sp.fork, sp.alpha_end)
    draw = [np.vstack([ln.points, ln.points[:1]]) if ln.closed else ln.points
            for ln in lines]
    return [render.mesh_png(
        Path(stem).with_suffix(".png"), V, F,
        face_values=np.cos(np.asarray(sp.alpha)).mean(axis=1), cmap="coolwarm",
        lines=draw, line_colors="k",
        title=f"{sp.name or 'stripes'} ({len(lines)} isolines, "
              f"{len(sp.branch_faces)} branch faces)")]


def _example_mesh() -> Mesh:
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    return Mesh(V, np.array([[0, 1, 2], [0, 2, 3]]), "square")


def _example_df(mesh: Mesh | None = None) -> DirectionField:
    mesh = mesh or _example_mesh()
    z = np.exp(1j * np.array([0.0, 0.5, 1.0, 1.5]))
    e1 = np.tile([1.0, 0, 0], (4, 1))
    return DirectionField(z, 2, e1, np.tile([0, 0, 1.0], (4, 1)), np.array([1], np.int64),
                          np.array([1], np.int64), np.array([1, 0.5, 0.25, 1]), 0.125,
                          float("nan"), mesh, "lines")


def _example_sp() -> StripePattern:
    mesh = _example_mesh()
    a = np.arange(6.0).reshape(2, 3)
    return StripePattern(a, a + 0.5, np.exp(1j * np.arange(4.0)), np.array([0, 1]),
                         np.array([1]), np.array([], np.int64), _example_df(mesh),
                         np.full(4, 3.0), 90.0, 0.5, mesh, "stripes")


register_codec(DirectionField, ".npz", _write_df, _read_df)
register_picture(DirectionField, _df_picture)
register_codec(StripePattern, ".npz", _write_sp, _read_sp)
register_picture(StripePattern, _sp_picture)
register_example(DirectionField, _example_df)
register_example(StripePattern, _example_sp)
