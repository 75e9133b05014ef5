"""Real-world meshes (scans with holes, CAD with sharp edges, a 50k bust) through the kernels.

Skipped when ../shared/data/meshes is absent. About 15 s in total on this machine.
"""

from __future__ import annotations

import numpy as np
import pytest

from fabflow.engine import Context
from fabflow.nodes.field import nodes as fn
from fabflow.nodes.types import Mesh
from tests.nodes.field._field_meshes import load_shared


@pytest.mark.parametrize("name", ["stanford-bunny.obj", "fandisk.obj", "nefertiti.obj"])
def test_real_meshes(name):
    V, F = load_shared(name)
    m = Mesh(V, F)
    ctx = Context()
    a, b = int(np.argmin(V[:, 2])), int(np.argmax(V[:, 2]))
    s = fn.laplace(m, [{"vertices": [a], "value": 0.0}, {"vertices": [b], "value": 1.0}],
                   ctx=ctx).values
    assert np.isfinite(s).all() and s.min() > -1e-6 and s.max() < 1 + 1e-6
    g = fn.geodesic(m, [[a], [b]], ctx=ctx)
    d = g.distance.values
    finite = np.isfinite(d)
    assert not np.isnan(d).any()
    # vertices on components without a source are inf (warned); the rest are finite
    assert finite.mean() > 0.95
    diag = np.linalg.norm(V.max(0) - V.min(0))
    assert d[finite].max() < 3 * diag and d[finite].min() > -0.05 * diag
    c = fn.curvature(m, ctx=ctx)
    for f in (c.k1, c.k2, c.mean, c.gauss, c.d1, c.d2):
        assert np.isfinite(f.values).all()
    assert (c.k1.values >= c.k2.values).all()
