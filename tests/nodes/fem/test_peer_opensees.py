"""Peer check against openseespy's ShellDKGT (DKT bending + GT9 drilling membrane)."""

import numpy as np
import pytest

from fabflow.nodes.fem import benchmarks as B
from fabflow.nodes.fem.shell import analyze, build_loads, build_supports
from fabflow.nodes.types import Mesh

pytest.importorskip("openseespy.opensees")


def _compare(V, F, specs, cases, E=210e9, nu=0.3, t=0.01, membrane="cst"):
    s = build_supports(V, F, specs)
    l = build_loads(V, F, cases)
    r, _ = analyze(Mesh(V, F), s, l, E=E, nu=nu, thickness=t, membrane=membrane)
    U = r.displacements[0]
    Uo, _, _ = B.opensees_solve(V, F, E, nu, t, s.fixed, l.nodal[0], "ShellDKGT")
    Uo = Uo[:, :3]
    loaded = np.nonzero(np.abs(l.nodal[0]).sum(1))[0]
    rel_field = np.linalg.norm(U - Uo) / np.linalg.norm(Uo)
    rel_max = np.linalg.norm(U, axis=1).max() / np.linalg.norm(Uo, axis=1).max() - 1
    rel_loaded = np.linalg.norm(U[loaded] - Uo[loaded], axis=1) / np.linalg.norm(Uo[loaded],
                                                                               axis=1)
    return rel_field, rel_max, rel_loaded


@pytest.mark.parametrize("membrane", ["cst", "opt"])
def test_hypar_on_boundary_loop_under_point_loads(membrane):
    # measured (32×32), CST: field 0.69 %, max 0.57 %, loaded points 0.5–0.6 %;
    # OPT: field 0.81 %, max −0.66 %, loaded points 0.6–0.8 %
    V, F = B.hypar_patch(32)
    specs = [{"select": "boundary", "loop": 0, "kind": "pinned"}]
    cases = [{"name": "p", "loads": [
        {"type": "point", "points": [[0.5, 0.5, 0.0], [-0.5, 0.25, 0.0]],
         "force": [0.0, 0.0, -1000.0]},
        {"type": "point", "points": [[0.0, -0.5, 0.0]], "force": [200.0, 0.0, -500.0]}]}]
    field, mx, loaded = _compare(V, F, specs, cases, membrane=membrane)
    assert field < 0.02 and abs(mx) < 0.02 and loaded.max() < 0.02, (field, mx, loaded)


def test_spherical_cap_clamped_ring_point_loads():
    # doubly curved cap (small free hole at the pole), clamped rim; measured field difference
    # 2.2 % (16×48), 1.14 % (24×72), 0.71 % (32×96): both converge to the same answer
    V, F = B.spherical_cap(24, 72, R=1.0, half_angle_deg=40.0)
    specs = [{"select": "lowest", "axis": "z", "kind": "fixed"}]
    cases = [{"name": "p", "loads": [
        {"type": "point", "points": [[0.3, 0.2, 0.93]], "force": [0.0, 0.0, -500.0]},
        {"type": "point", "points": [[-0.4, 0.1, 0.9]], "force": [100.0, 50.0, -200.0]}]}]
    field, mx, loaded = _compare(V, F, specs, cases, t=0.005)
    assert field < 0.02 and abs(mx) < 0.02 and loaded.max() < 0.02, (field, mx, loaded)
