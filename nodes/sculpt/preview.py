"""The data of one picture of a sculpting style (:class:`~.types.StylePreview`): every patch's
toolpaths and the tool frames every few samples; :mod:`.codecs` draws it."""

from __future__ import annotations

import numpy as np

from fabflow.nodes.types import Mesh

from .types import StylePreview

__all__ = ["StylePreview", "make_preview"]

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
