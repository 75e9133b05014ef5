"""One picture of a sculpting style: patches in colours, every patch's toolpaths, and the tool
frames as small axes (inclining red, facing green, aligning blue) every few samples."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import ClassVar

import numpy as np

from fabflow.engine.types import PortType
from fabflow.nodes.types import Mesh

from .decompose import _PALETTE, patch_colors

__all__ = ["StylePreview", "make_preview"]

_AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # inclining, facing, aligning


@dataclasses.dataclass(frozen=True, eq=False)
class StylePreview(PortType):
    """Paths and frame axes of all patches over the target (PNG + JSON summary)."""

    mesh: Mesh
    labels: np.ndarray  # (m,) patch per face or empty
    paths: list  # (k, 3) per path
    path_patch: list  # patch index per path
    origins: np.ndarray  # (a, 3) frame origins drawn
    frames: np.ndarray  # (a, 3, 3) their frames (columns n, f, a)
    axis_length: float = 0.006
    title: str = ""
    view: tuple = (50.0, -70.0)
    summary: dict = dataclasses.field(default_factory=dict)

    file_ext: ClassVar[str] = ".json"

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        path.write_text(json.dumps(self.summary, indent=1))
        files = [path]
        try:
            from fabflow.nodes.viz import render
        except ImportError:
            return files
        lab = np.asarray(self.labels)
        V, F = self.mesh.vertices, self.mesh.faces
        if lab.size == len(F):
            rgba = patch_colors(lab)
            rgba[:, :3] = 0.55 * rgba[:, :3] + 0.45  # pale patch colours under the paths
        else:
            rgba = np.tile([0.8, 0.8, 0.82, 1.0], (len(F), 1))
        lines = [np.asarray(p) for p in self.paths]
        colors = [tuple(0.6 * _PALETTE[int(k) % len(_PALETTE)]) for k in self.path_patch]
        L = self.axis_length
        for j in range(3):
            for o, fr in zip(self.origins, self.frames, strict=True):
                lines.append(np.stack([o, o + L * fr[:, j]]))
                colors.append(_AXIS_COLORS[j])
        try:
            files.append(render.mesh_png(path.with_suffix(".png"), V, F, face_colors=rgba,
                                         lines=lines or None, line_colors=colors,
                                         title=self.title, view=self.view))
        except Exception:  # pictures never break the data file
            pass
        return files

    @classmethod
    def read(cls, path: Path) -> StylePreview:
        return cls(Mesh(np.zeros((0, 3)), np.zeros((0, 3), int)), np.zeros(0), [], [],
                   np.zeros((0, 3)), np.zeros((0, 3, 3)),
                   summary=json.loads(Path(path).read_text()))


def make_preview(poses: list, mesh: Mesh, labels=None, every: int = 25,
                 axis_length: float = 0.006, title: str = "",
                 view=(50.0, -70.0)) -> StylePreview:
    paths, pp, O, Fr = [], [], [], []
    per_patch = {}
    for tp in poses:
        for ix in tp.paths():
            paths.append(tp.positions[ix])
            pp.append(int(tp.patch_id[ix[0]]))
            sel = ix[::max(1, int(every))]
            O.append(tp.positions[sel])
            Fr.append(tp.frames[sel])
        if len(tp):
            k = int(tp.patch_id[0])
            d = per_patch.setdefault(k, {"paths": 0, "samples": 0, "length": 0.0})
            for ix in tp.paths():
                d["paths"] += 1
                d["samples"] += len(ix)
                d["length"] += float(np.linalg.norm(np.diff(tp.positions[ix], axis=0),
                                                    axis=1).sum())
    summary = {"patches": len(per_patch), "paths": len(paths),
               "samples": int(sum(d["samples"] for d in per_patch.values())),
               "per_patch": {str(k): v for k, v in sorted(per_patch.items())}}
    title = title or f"{len(per_patch)} patches, {len(paths)} toolpaths"
    return StylePreview(mesh, np.asarray(labels if labels is not None else np.zeros(0)),
                        paths, pp, np.vstack(O) if O else np.zeros((0, 3)),
                        np.concatenate(Fr) if Fr else np.zeros((0, 3, 3)), axis_length,
                        title, tuple(view), summary)
