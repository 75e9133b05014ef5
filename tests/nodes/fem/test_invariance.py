"""Invariances: rigid motions of the model, face orientation, superposition of load cases."""

import numpy as np
from scipy.spatial.transform import Rotation

from fabflow.nodes.fem import benchmarks as B
from fabflow.nodes.fem.shell import analyze, build_loads, build_supports
from fabflow.nodes.types import Mesh

SPECS = [{"select": "boundary", "loop": 0, "kind": "pinned"}]


def _model(V, F, force):
    cases = [{"name": "a", "loads": [{"type": "point", "ids": [40, 77], "force": list(force)}]},
             {"name": "b", "loads": [{"type": "pressure", "p": 250.0}]},
             {"name": "ab", "loads": [{"type": "point", "ids": [40, 77], "force": list(force)},
                                      {"type": "pressure", "p": 250.0}]}]
    r, _ = analyze(Mesh(V, F), build_supports(V, F, SPECS), build_loads(V, F, cases),
                   E=70e9, nu=0.33, thickness=0.004)
    return r


def test_rigid_motion_of_the_whole_model():
    V, F = B.hypar_patch(12)
    f = np.array([10.0, -20.0, -300.0])
    r0 = _model(V, F, f)
    Q = Rotation.from_euler("zyx", [30, -50, 110], degrees=True).as_matrix()
    r1 = _model(V @ Q.T + [3.0, -1.0, 2.0], F, Q @ f)
    for c in range(3):
        assert np.allclose(r1.displacements[c], r0.displacements[c] @ Q.T,
                           atol=1e-9 * np.abs(r0.displacements[c]).max())
        assert np.allclose(r1.face_stress_local[c], r0.face_stress_local[c],
                           atol=1e-8 * np.abs(r0.face_stress_local[c]).max())
        S0 = np.einsum("ia,...ab,jb->...ij", Q, r0.vertex_stress[c], Q)
        assert np.allclose(r1.vertex_stress[c], S0, atol=1e-8 * np.abs(S0).max())
        assert np.allclose(r1.vertex_von_mises[c], r0.vertex_von_mises[c],
                           atol=1e-8 * r0.vertex_von_mises[c].max())


def test_superposition_of_cases():
    V, F = B.hypar_patch(12)
    r = _model(V, F, [0.0, 0.0, -100.0])
    assert np.allclose(r.displacements[2], r.displacements[0] + r.displacements[1],
                       atol=1e-12 + 1e-9 * np.abs(r.displacements[2]).max())
    assert np.allclose(r.face_stress[2], r.face_stress[0] + r.face_stress[1],
                       atol=1e-9 * np.abs(r.face_stress[2]).max())
    assert np.allclose(r.reactions[2], r.reactions[0] + r.reactions[1],
                       atol=1e-9 * np.abs(r.reactions[2]).max())


def test_flipping_all_faces_swaps_top_and_bottom():
    V, F = B.hypar_patch(10)
    f = [0.0, 0.0, -100.0]
    cases = [{"name": "a", "loads": [{"type": "point", "ids": [40, 77], "force": f}]}]

    def run(F):
        return analyze(Mesh(V, F), build_supports(V, F, SPECS), build_loads(V, F, cases),
                       E=70e9, nu=0.33, thickness=0.004)[0]

    r0, r1 = run(F), run(F[:, ::-1].copy())
    assert np.allclose(r1.displacements, r0.displacements,
                       atol=1e-10 * np.abs(r0.displacements).max())
    sc = np.abs(r0.vertex_stress).max()
    assert np.allclose(r1.vertex_stress[:, 1], r0.vertex_stress[:, 2], atol=1e-8 * sc)
    assert np.allclose(r1.vertex_stress[:, 0], r0.vertex_stress[:, 0], atol=1e-8 * sc)
