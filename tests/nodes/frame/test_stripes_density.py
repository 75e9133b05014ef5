"""frame.stripes: stress-aligned direction field, stripe density from stress magnitude."""

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.engine.types import write_value
from fabflow.nodes.field import isolines as ik
from fabflow.nodes.frame import stripes as stk
from fabflow.nodes.frame.nodes import stripes as stripes_node
from fabflow.nodes.types import ScalarField
from tests.nodes.frame.frameform_fixtures import plate_stripes, uniaxial, wall_plate


def test_spacing_bounds_follow_the_process():
    b = stk.spacing_bounds(0.028, 0.105, 0.015, margin=0.0)
    assert (b.cont_min, b.cont_max) == (0.028, 0.105)
    assert b.straight_min == pytest.approx(0.030)  # two node distances (staggering)
    m = stk.spacing_bounds(margin=0.15)
    assert 0.028 < m.cont_min < m.cont_max < 0.105
    with pytest.raises(ValueError):
        stk.spacing_bounds(0.1, 0.105, margin=0.3)


def test_density_linear_between_the_process_densities():
    s = np.array([0.0, 0.5, 1.0, 2.0])
    nu, ref = stk.density_from_stress(s, 0.03, 0.1, quantile=2 / 3)
    assert ref == pytest.approx(1.0)
    assert nu[0] == pytest.approx(1 / 0.1)  # zero stress: lowest density
    assert nu[-1] == pytest.approx(1 / 0.03) and nu[2] == pytest.approx(1 / 0.03)  # peak
    assert np.all(np.diff(nu) >= 0)  # more stress, more bars
    h = 1 / nu[1]
    t = 0.5 / ref
    assert h == pytest.approx(0.1 + t * (0.03 - 0.1))


def _count_crossings(lines, x0, z0, z1):
    """Number of stripes crossing the vertical segment x = x0, z in [z0, z1]."""
    n = 0
    for ln in lines:
        P = ln.points
        a, b = P[:-1], P[1:]
        cross = (a[:, 0] - x0) * (b[:, 0] - x0) < 0
        zc = a[cross, 2]
        n += int(np.sum((zc > z0) & (zc < z1)))
    return n


def _count_z_crossings(lines, z0, x0, x1):
    n = 0
    for ln in lines:
        P = ln.points
        a, b = P[:-1], P[1:]
        cross = (a[:, 2] - z0) * (b[:, 2] - z0) < 0
        xc = a[cross, 0]
        n += int(np.sum((xc > x0) & (xc < x1)))
    return n


def test_more_bars_where_the_stress_is_high():
    fs = plate_stripes(grad=True)
    V, F = fs.mesh.vertices, fs.mesh.faces
    # continuous bars follow σ1 (horizontal): stripes counted along vertical lines
    d = fs.direction_vectors()
    assert np.abs(d[:, 0]).mean() > 0.99
    assert fs.density_cont[V[:, 0] > 0.35].mean() > 2 * fs.density_cont[V[:, 0] < 0.05].mean()
    cont = ik.stripe_isolines(V, F, fs.continuous.alpha, fs.continuous.fork,
                              fs.continuous.alpha_end)
    lo = _count_crossings(cont, 0.05, 0.02, 0.28)
    hi = _count_crossings(cont, 0.35, 0.02, 0.28)
    assert hi > lo
    # the spacings stay inside the process bounds
    assert 1 / fs.density_cont.max() >= 0.028 and 1 / fs.density_cont.min() <= 0.105
    # straight bars: stripes across the continuous bars, counted along a horizontal line
    st = ik.stripe_isolines(V, F, fs.straight.alpha, fs.straight.fork, fs.straight.alpha_end)
    n_left = _count_z_crossings(st, 0.1537, 0.0, 0.2)
    n_right = _count_z_crossings(st, 0.1537, 0.2, 0.4)
    assert n_right > n_left


def test_principal_choice_turns_the_bars():
    m = wall_plate(0.2, 0.15)
    T = uniaxial(m, [1.0, 0.0, 0.0], 4e5)  # σ1 = σxx > 0, σ2 = 0
    a = stk.frame_stripes(m, T, principal="first")
    b = stk.frame_stripes(m, T + uniaxial(m, [0, 0, 1.0], -1e5), principal="second")
    assert np.abs(a.direction_vectors()[:, 0]).mean() > 0.99
    assert np.abs(b.direction_vectors()[:, 2]).mean() > 0.99


def test_no_stress_is_a_clear_error():
    m = wall_plate(0.1, 0.1, 0.01)
    with pytest.raises(NodeError, match="no stress"):
        stripes_node(m, np.zeros((m.n_vertices, 3, 3)))
    with pytest.raises(NodeError, match="stress has"):
        stripes_node(m, uniaxial(m, [1, 0, 0], 1e5), ScalarField(np.ones(3)))


def test_node_outputs_and_pictures(tmp_path):
    m = wall_plate(0.12, 0.1, 0.008)
    out = stripes_node(m, uniaxial(m, [1, 0, 0], 1e5))
    assert out.density.values.shape == (m.n_vertices,)
    files = write_value(out.stripes, tmp_path, "s")
    assert any(f.suffix == ".png" for f in files)
