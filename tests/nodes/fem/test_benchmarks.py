"""Shell benchmarks with the published reference numbers (Scordelis-Lo roof, pinched cylinder,
square plates: the figures in nodes/fem/benchmarks.py)."""

import numpy as np
import pytest

from fabflow.nodes.fem import benchmarks as B
from fabflow.nodes.fem.shell import analyze, build_loads, build_supports
from fabflow.nodes.types import Mesh


def _run(model, membrane="cst"):
    V, F, specs, cases, mat, probe, ref = model
    r, warns = analyze(Mesh(V, F), build_supports(V, F, specs), build_loads(V, F, cases),
                       E=mat["E"], nu=mat["nu"], thickness=mat["t"], membrane=membrane)
    return r, probe, ref


@pytest.mark.parametrize("support", ["simply", "clamped"])
def test_square_plate_uniform_pressure(support):
    # Timoshenko: 0.00406 qa⁴/D (simply supported), 0.00126 qa⁴/D (clamped), ν = 0.3
    r, probe, ref = _run(B.square_plate(16, support))
    w = -r.displacements[0, probe, 2]
    assert abs(w / ref - 1) < 0.02, (w, ref)
    # reactions balance the applied pressure (q a² = 1)
    assert np.isclose(r.reactions[0, :, 2].sum(), 1.0, rtol=1e-9)


def test_scordelis_lo_roof_and_convergence():
    errs = []
    for n in (4, 8, 16, 32):
        r, probe, ref = _run(B.scordelis_lo(n, n))
        uz = -r.displacements[0, probe, 2]
        errs.append(abs(uz / ref - 1))
        assert r.figures["gravity"]["equilibrium_error"] < 1e-8
    # measured: 0.2171, 0.2648, 0.2901, 0.2978 against 0.3024
    assert errs[-1] < 0.03, errs
    assert all(b < a for a, b in zip(errs, errs[1:], strict=False)), errs


def test_scordelis_lo_roof_opt_membrane():
    # OPT membrane: 0.3142, 0.3033, 0.3012, 0.3007 (4², 8², 16², 32²): within 1 % from 8×8 on,
    # converging (successive changes shrink) to the facet model's limit just below 0.3024
    u = []
    for n in (4, 8, 16, 32):
        r, probe, ref = _run(B.scordelis_lo(n, n), "opt")
        u.append(-r.displacements[0, probe, 2])
    assert all(abs(x / ref - 1) < 0.01 for x in u[1:]), u
    d = np.abs(np.diff(u))
    assert d[0] > d[1] > d[2], u


def test_pinched_cylinder():
    # flat CST+DKT facets, octant with P/4; measured w/ref 0.8778 (8×8), 0.9834 (16×16),
    # 1.0006 (32×32)
    ratios = []
    for n in (8, 16, 32):
        r, probe, ref = _run(B.pinched_cylinder(n, n))
        ratios.append(-r.displacements[0, probe, 2] / ref)
    errs = [abs(x - 1) for x in ratios]
    assert errs[1] < 0.05 and errs[2] < 0.01, ratios
    assert errs[0] > errs[1] > errs[2], ratios
    # OPT membrane: 0.9116, 0.9937, 1.0033
    r, probe, ref = _run(B.pinched_cylinder(16, 16), "opt")
    assert abs(-r.displacements[0, probe, 2] / ref - 1) < 0.01


@pytest.mark.slow
def test_fine_meshes():
    # measured: Scordelis-Lo 0.29984 (64×64, 0.85% low); pinched cylinder 1.00238·ref (64×64)
    r, probe, ref = _run(B.scordelis_lo(64, 64))
    assert abs(-r.displacements[0, probe, 2] / ref - 1) < 0.015
    r, probe, ref = _run(B.pinched_cylinder(64, 64))
    assert abs(-r.displacements[0, probe, 2] / ref - 1) < 0.01


def _kirsch(n):
    V, F, specs, cases, mat = B.kirsch_plate(n, 2 * n)
    r, _ = analyze(Mesh(V, F), build_supports(V, F, specs), build_loads(V, F, cases),
                   E=mat["E"], nu=mat["nu"], thickness=mat["t"])
    Sg = r.face_stress[0, 0]
    sh = np.column_stack([Sg[:, 0, 0], Sg[:, 1, 1], Sg[:, 0, 1]])
    C = V[F].mean(1)
    se = B.kirsch_stress(C, 1.0, 1.0)
    A = r.mesh.trimesh.area_faces
    err = np.sqrt((A[:, None] * (sh - se) ** 2).sum() / (A[:, None] * se ** 2).sum())
    return err, sh[:, 0].max(), r


def test_kirsch_hole_membrane_converges():
    out = [_kirsch(n) for n in (8, 16, 32)]
    errs = [o[0] for o in out]
    peaks = [o[1] for o in out]
    # measured L2 errors 0.0464, 0.0246, 0.0126 (O(h)); peak σxx 2.88, 2.97, 2.99 (3S)
    assert errs[0] > 1.6 * errs[1] > 1.6 * 1.6 * errs[2], errs
    assert errs[-1] < 0.02
    assert abs(peaks[-1] - 3.0) < 0.05, peaks
    # the membrane problem has no out-of-plane response
    assert np.abs(out[-1][2].displacements[0, :, 2]).max() == 0.0
