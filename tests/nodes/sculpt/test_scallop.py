"""Scallop height kernel: closed forms for circular and semi-elliptic profiles, polygonal
profiles, measured path spacing."""

import numpy as np
import pytest

from fabflow.nodes.errors import KernelError
from fabflow.nodes.sculpt.scallop import (
    patch_scallop,
    path_spacing,
    scallop_circle,
    scallop_height,
    scallop_rms,
)
from fabflow.nodes.sculpt.tool import profile_curve


@pytest.mark.parametrize("s", [0.001, 0.005, 0.014, 0.019])
def test_circle_closed_form(s):
    r = 0.01
    fine = profile_curve("semicircular", 2 * r, r, n=4001)
    # a 4000-gon's chord sagitta is r (1 - cos(pi / 8000)) < 1e-9 m; the envelope is
    # resampled at w / 16000 (linear-interpolation error < 1e-9 m where the slope is steepest)
    assert scallop_height(fine, s) == pytest.approx(r - np.sqrt(r * r - s * s / 4), abs=1e-8)
    assert scallop_circle(r, s) == pytest.approx(r - np.sqrt(r * r - s * s / 4), rel=1e-12)
    # the tool's own 41-point profile: inscribed polygon, error below its chord sagitta
    coarse = profile_curve("semicircular", 2 * r, r, n=41)
    assert scallop_height(coarse, s) == pytest.approx(scallop_circle(r, s),
                                                      abs=r * (1 - np.cos(np.pi / 80)))


def test_ellipse_and_polygons():
    w, d, s = 0.02, 0.006, 0.012
    ell = profile_curve("semicircular", w, d, n=4001)
    assert scallop_height(ell, s) == pytest.approx(d * (1 - np.sqrt(1 - (s / w) ** 2)), abs=1e-8)
    # triangular V of half-width w/2, depth d: ridge at s/2, height d s / w
    tri = profile_curve("triangular", w, d)
    assert scallop_height(tri, s) == pytest.approx(d * s / w, rel=1e-6)
    # rectangular: flat bottom, no scallop while the passes overlap
    rect = profile_curve("rectangular", w, d)
    assert scallop_height(rect, s) == pytest.approx(0.0, abs=1e-12)
    # passes farther apart than the loop is wide leave an uncut ridge
    assert scallop_height(ell, 1.01 * w) == np.inf
    assert scallop_height(ell, 0.0) == 0.0
    with pytest.raises(KernelError, match="spacing"):
        scallop_height(ell, -1.0)
    with pytest.raises(KernelError, match="profile"):
        scallop_height(np.zeros((1, 3)), 0.01)


def test_path_spacing_parallel_lines():
    # three straight paths 7 mm apart (sampled with an along-path offset between paths: the
    # polyline distance, not the nearest sample, gives the spacing)
    t = np.linspace(0, 0.1, 21)
    P, pid = [], []
    for k, off in enumerate((0.0, 0.0021, 0.0)):
        P.append(np.stack([t + off, np.full_like(t, 0.007 * k), 0 * t], 1))
        pid.append(np.full(len(t), k))
    P, pid = np.vstack(P), np.concatenate(pid)
    sp = path_spacing(P, pid)
    assert sp["median"] == pytest.approx(0.007, abs=1e-12)
    assert sp["max"] == pytest.approx(0.007, abs=1e-12)
    prof = profile_curve("semicircular", 0.02, 0.01, n=4001)
    rep = patch_scallop(prof, P, pid, nominal_spacing=0.014)
    assert rep["scallop_height"] == pytest.approx(scallop_circle(0.01, 0.007), abs=1e-8)
    assert rep["scallop_height_nominal"] == pytest.approx(scallop_circle(0.01, 0.014), abs=1e-8)
    assert path_spacing(P[:21], pid[:21]) == {}


def test_scallop_rms_vs_quadrature():
    from scipy.integrate import quad

    r, s = 0.01, 0.011
    prof = profile_curve("semicircular", 2 * r, r, n=4001)
    # exact circle: the ridge between the passes is symmetric about s/2
    ms, _ = quad(lambda y: (r - np.sqrt(r * r - y * y)) ** 2, 0, s / 2)
    exact = np.sqrt(ms / (s / 2))
    assert scallop_rms(prof, s) == pytest.approx(exact, rel=1e-4)
    assert exact < scallop_circle(r, s) / np.sqrt(5) * 1.2
