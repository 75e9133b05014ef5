"""frame.topology: the straight bars a decomposed structure does not need, removed by IPOPT on
all units' straight-bar areas at once on the reassembled whole."""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fabflow.nodes.frame.analysis import assemble, solve_frame
from fabflow.nodes.frame.buckling import (
    DENSE_BELOW,
    axial_forces,
    buckling_eigen,
    geometric_matrices,
)
from fabflow.nodes.frame.collapse import collapse_load
from fabflow.nodes.frame.nodes import topology as topology_node
from fabflow.nodes.frame.optimize import OptParams, optimize_frame
from fabflow.nodes.frame.sizing import with_diameter
from fabflow.nodes.frame.topology import whole_topology
from fabflow.nodes.frame.types import grid_frame
from fabflow.nodes.frame.unit_loads import unit_loads
from tests.nodes.frame.test_unit_loads import _split

REPO = Path(__file__).resolve().parents[3]
NX, NY = 5, 4
FORCE = [0.0, 0.0, -40.0]
# the load on the column at the largest x (a cantilever plate clamped along y = 0)
LOAD = {"load_at": "highest", "load_axis": "x"}


def _units():
    """A 5 x 4 grid (continuous bars along x, straight bars along y, row y = 0 clamped) cut
    into a left unit (columns 0-2) and a right one (columns 2-4, the loaded edge at 4); 6 mm,
    the whole holds 6.1 x the load, so most straight bars are not needed."""
    g = with_diameter(grid_frame(NX, NY, spacing=0.05, load=0.0, z_wave=0.02), 0.006)
    idx = np.arange(g.n_nodes).reshape(NY, NX)
    return g, _split(g, [set(idx[:, :3].ravel()), set(idx[:, 2:].ravel())])


def test_whole_topology_keeps_the_load_path_and_drops_what_the_unloaded_unit_does_not_need():
    g, units = _units()
    r = whole_topology(units, force=FORCE, params=OptParams(w_sparse=3.0, max_iter=80), **LOAD)
    # every pass's IPOPT run stops by itself on this small frame
    assert all(p["ipopt_status"] in (0, 1) for p in r.passes)
    assert r.factor_before > 5 and r.factor_after >= 1.5 and r.required == 1.5
    left, right = r.units
    # the unloaded left unit keeps only what holds its rows to the clamp: one straight bar per
    # gap between neighbouring rows (fewer would cut a row loose in the unit alone)
    assert int(left.straight.sum()) == NY - 1
    # the right unit keeps the straight bars of the loaded edge (the load's way to the clamp)
    edge_x = g.nodes[:, 0].max()
    s = right.bars[right.straight]
    on_edge = np.all(np.isclose(right.nodes[s][:, :, 0], edge_x), axis=1)
    assert on_edge.sum() == NY - 1
    assert sum(r.removed) == r.candidates - int(left.straight.sum() + right.straight.sum())
    assert r.weight_after_kg < r.weight_before_kg
    # the units still analyse alone (no loose part) and the whole holds what the step says
    res = unit_loads(r.units, FORCE, **LOAD)
    assert abs(collapse_load(res.whole).factor - r.factor_after) < 1e-6 * r.factor_after
    # the former route, frame.optimize's area stage per unit under the handed-over loads and
    # the interface rows, removes none of them
    per_unit = [optimize_frame(u, OptParams(w_sparse=3.0, whole_target=1.5))
                for u in unit_loads(units, FORCE, **LOAD).units]
    assert sum(o.report.figures["removed_bars"] for o in per_unit) < sum(r.removed)


def test_topology_node_reports_and_passes_through_when_disabled():
    _, units = _units()
    off = topology_node(units, enabled=False)
    assert off.units == units and off.report.figures["removed_bars"] == 0
    out = topology_node(units, force=FORCE, passes=1, **LOAD)
    fig = out.report.figures
    assert fig["removed_bars"] > 0 and fig["passes"] == 1
    assert fig["removed_bars"] == sum(fig["removed_per_unit"]) == fig["removed_per_pass"][0]
    assert out.report.checks["collapse_factor"]["passed"]
    assert fig["weight_saved_kg"] > 0
    assert [u.n_bars for u in out.units] == [u.n_bars - k for u, k in
                                             zip(units, fig["removed_per_unit"], strict=True)]


def _fingerprint() -> str:
    """sha1 of everything frame.topology decides on the small fixture (3 passes): IPOPT's
    relaxed areas of every pass, the kept bars and areas of every unit, each pass's figures
    (its time left out)."""
    _, units = _units()
    r = whole_topology(units, force=FORCE, params=OptParams(w_sparse=3.0, max_iter=80),
                       passes=3, **LOAD)
    h = hashlib.sha1()
    for a in r.relaxed:
        h.update(np.ascontiguousarray(a).tobytes())
    for u in r.units:
        h.update(np.ascontiguousarray(u.bars).tobytes())
        h.update(np.ascontiguousarray(u.area).tobytes())
    for p in r.passes:
        h.update(repr(sorted((k, v) for k, v in p.items() if k != "time_s")).encode())
    h.update(repr((r.removed, r.factor_after, r.weight_after_kg)).encode())
    return h.hexdigest()


def test_whole_topology_is_bit_identical_run_to_run_and_across_processes():
    # issue #13: the same code gave different stool designs run to run; the same inputs must
    # give the same bits, in one process (whatever ran before: an ARPACK solve with its
    # random start in between) and in another one with threaded OpenBLAS
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    first = _fingerprint()
    A = sp.random(300, 300, density=0.02, random_state=1)
    spla.eigsh((A + A.T).tocsr(), k=3, which="LA")
    assert _fingerprint() == first
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2",
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", "from tests.nodes.frame.test_topology import "
                          "_fingerprint; print(_fingerprint())"], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[-1] == first


def test_area_problem_global_buckling_eigen_is_deterministic():
    # the global buckling row's eigenproblem (buckling_eigen, which FrameProblem's global
    # state calls) on the ARPACK path (at least DENSE_BELOW free DOFs) from a fixed start:
    # the same bits every call
    f = grid_frame(8, 6, spacing=0.05, load=2000.0, z_wave=0.02)
    sol = solve_frame(f)
    assert int(sol.free.sum()) >= DENSE_BELOW
    N = axial_forces(f, sol)
    Gm = geometric_matrices(f.nodes[f.bars[:, 0]], f.nodes[f.bars[:, 1]], sol.area)
    Kg = assemble(N[:, None, None] * Gm, f.bars, f.n_nodes)
    mu1, ph1, m1 = buckling_eigen(sol.K, Kg, sol.free, sol.lu)
    mu2, ph2, _ = buckling_eigen(sol.K, Kg, sol.free, sol.lu)
    assert m1 == "arpack" and mu1 > 0
    assert mu1 == mu2 and np.array_equal(ph1, ph2)
    mu, ph, method = buckling_eigen(sol.K, Kg, sol.free, sol.lu)
    assert method == "arpack"
    assert mu1 == pytest.approx(mu, rel=1e-9)
    # both K-normalized: the same mode up to its sign
    assert abs(ph1 @ (sol.K @ ph)) == pytest.approx(1.0, abs=1e-6)


def test_area_problem_jacobian_equals_the_full_one_on_the_area_columns():
    # frame.topology's forward-sensitivity Jacobian (area columns only) against
    # FrameProblem's adjoint Jacobian of the same rows (per-bar rows of every straight bar,
    # KS row over the rest, the global buckling row forced on), at thin and thick areas
    import dataclasses

    from fabflow.nodes.frame.optimize import FrameProblem
    from fabflow.nodes.frame.topology import _AreaProblem, _drop_fabrication_rows, _whole

    _, units = _units()
    _, W = _whole(units, FORCE, LOAD["load_at"], LOAD["load_axis"], "frame", "z")
    prm = dataclasses.replace(OptParams(w_sparse=3.0, global_screen=0.0), fixed_topology=False,
                              staged=False, load_factor=1.5, keep_collapse=False,
                              whole_target=0.0, interface_tol=0.0, stress=True)
    p = _AreaProblem(W, prm)
    p.fix_nodes()
    _drop_fabrication_rows(p)
    assert p.gb_row and len(p.crit) >= p.ns
    nn = 3 * p.k
    z = p.z0.copy()
    z[nn:] = np.random.default_rng(0).uniform(0.02, 1.0, p.ns)
    Ja = p.area_jacobian(z)
    Jf = FrameProblem.jacobian(p, z).reshape(p.m, p.n)
    assert np.all(p.lb[:nn] == p.ub[:nn])  # the node columns belong to fixed variables
    assert np.allclose(Ja, Jf[:, nn:], rtol=1e-9, atol=1e-10 * np.abs(Jf).max())
    rows, cols = p.jacobianstructure()
    assert len(rows) == len(cols) == p.jacobian(z).size == p.m * p.ns
