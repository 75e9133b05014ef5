"""frame.parameterize: four segments, 0/1 Dirichlet values, monotone fields, zipper, errors."""

import numpy as np
import pytest
import scipy.sparse as sp

from fabflow.engine import NodeError
from fabflow.engine.types import write_value
from fabflow.nodes.frame import decompose as dk
from fabflow.nodes.frame import parameterize as pk
from fabflow.nodes.frame.nodes import parameterize as parameterize_node
from fabflow.nodes.frame.stripes import frame_stripes
from fabflow.nodes.geometry import operators as op
from fabflow.nodes.types import Patch
from tests.nodes.frame.frameform_fixtures import band_stripes, plate_stripes, uniaxial, wall_plate


def _interior_extrema(F, f, fixed):
    """Vertices (not fixed) with no smaller or no larger neighbour: local extrema."""
    E = op.edges_unique(F)
    n = len(f)
    A = sp.coo_matrix((np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                      shape=(n, n)).tocsr()
    bad = []
    for i in np.setdiff1d(np.arange(n), fixed):
        nb = A.indices[A.indptr[i]:A.indptr[i + 1]]
        if np.all(f[nb] > f[i] - 1e-12) or np.all(f[nb] < f[i] + 1e-12):
            bad.append(i)
    return bad


def test_whole_plate_dirichlet_segments_and_monotone():
    fs = plate_stripes(grad=True)
    units, _, _ = dk.decompose(fs, [])
    par = pk.parameterize(units[0])
    V = par.mesh.vertices
    # continuous bars run horizontally: u is 0 on the bottom edge, 1 on the top edge
    s0, s1 = par.segment_vertices(par.u0), par.segment_vertices(par.u1)
    assert np.allclose(V[s0, 2], 0) and np.allclose(V[s1, 2], 0.3)
    assert np.all(par.u[s0] == 0) and np.all(par.u[s1] == 1)
    t0, t1 = par.segment_vertices(par.v0), par.segment_vertices(par.v1)
    assert np.all(par.v[t0] == 0) and np.all(par.v[t1] == 1)
    assert {round(V[t0, 0].mean(), 6), round(V[t1, 0].mean(), 6)} == {0.0, 0.4}
    F = par.mesh.faces
    assert _interior_extrema(F, par.u, np.r_[s0, s1]) == []
    assert _interior_extrema(F, par.v, np.r_[t0, t1]) == []
    # monotone across: u grows with height on every vertical line
    for x in (0.05, 0.2, 0.35):
        col = np.flatnonzero(np.abs(V[:, 0] - x) < 1e-3)
        col = col[np.argsort(V[col, 2])]
        assert np.all(np.diff(par.u[col]) >= -1e-9)
    assert par.n_u >= 3 and par.n_v >= 3


def test_density_across_the_bars_shapes_u():
    """Stress rising with height: the continuous bars (isolines of u) crowd towards the top."""
    units, _, _ = dk.decompose(plate_stripes(grad="z"), [])
    par = pk.parameterize(units[0])
    V, F = par.mesh.vertices, par.mesh.faces
    g = np.linalg.norm(pk._grad(V, F, par.u), axis=1)
    zc = V[F].mean(1)[:, 2]
    assert g[zc > 0.25].mean() > 1.5 * g[zc < 0.05].mean()


def test_zipper_values_match_on_a_shared_cut():
    fs = plate_stripes(grad=True)
    units, cuts, _ = dk.decompose(fs, [[0.2, 0.0, 0.15]])
    pa, pb = (pk.parameterize(u) for u in units)
    assert pa.zipped and pb.zipped
    assert pa.n_u == pb.n_u  # the same bars across the cut
    cut = cuts[0].path
    ua = dict(zip(units[0].parent_vertices.tolist(), pa.u.tolist(), strict=True))
    ub = dict(zip(units[1].parent_vertices.tolist(), pb.u.tolist(), strict=True))
    assert np.allclose([ua[v] for v in cut], [ub[v] for v in cut], atol=1e-12)
    # and v is 0 on one side of the cut, 1 on the other
    va = dict(zip(units[0].parent_vertices.tolist(), pa.v.tolist(), strict=True))
    vb = dict(zip(units[1].parent_vertices.tolist(), pb.v.tolist(), strict=True))
    inner = cut[1:-1]
    assert {round(float(np.mean([va[v] for v in inner])), 9),
            round(float(np.mean([vb[v] for v in inner])), 9)} == {0.0, 1.0}


def test_given_corners():
    fs = plate_stripes(grad=False)
    units, _, _ = dk.decompose(fs, [])
    c = [[0, 0, 0], [0.4, 0, 0], [0.4, 0, 0.3], [0, 0, 0.3]]
    par = pk.parameterize(units[0], corners=c)
    assert sorted(map(tuple, par.mesh.vertices[par.corners].round(9).tolist())) == \
        sorted(map(tuple, np.asarray(c, float).tolist()))
    with pytest.raises(pk.ParameterizeError, match="exactly four"):
        pk.parameterize(units[0], corners=c[:3])


def test_too_narrow_unit():
    m = wall_plate(0.3, 0.02, 0.004)
    fs = frame_stripes(m, uniaxial(m, [1, 0, 0], 1e5))
    units, _, _ = dk.decompose(fs, [])
    with pytest.raises(NodeError, match="too narrow for two continuous bars"):
        parameterize_node(units[0])


def test_band_without_cut_is_an_error():
    units, _, _ = dk.decompose(band_stripes(), [])
    with pytest.raises(NodeError, match="2 boundary loops"):
        parameterize_node(units[0])


def test_patch_without_stripe_data():
    m = wall_plate(0.1, 0.1, 0.01)
    p = Patch(m, np.arange(m.n_faces), np.arange(m.n_vertices))
    with pytest.raises(NodeError, match="frame.decompose"):
        parameterize_node(p)


def test_pictures(tmp_path):
    fs = plate_stripes(grad=False)
    units, _, _ = dk.decompose(fs, [])
    files = write_value(pk.parameterize(units[0]), tmp_path, "p")
    assert sum(f.suffix == ".png" for f in files) == 2
