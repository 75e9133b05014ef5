"""fem nodes: registration, outputs, stress consistency, codecs, pickling."""

import pickle

import numpy as np
import pytest

from fabflow.engine.registry import Registry
from fabflow.engine.types import fingerprint, from_wire, read_value, to_wire, write_value
from fabflow.nodes.fem import benchmarks as B
from fabflow.nodes.fem.nodes import loads, shell, supports
from fabflow.nodes.field import direction as dk
from fabflow.nodes.geometry import halfedge as he
from fabflow.nodes.mesh import primitives as prim
from fabflow.nodes.types import Mesh, ScalarField, VectorField


@pytest.fixture(scope="module")
def stool_run():
    V, F = B.stool_surface(n_rings=12, n_around=32)
    m = Mesh(V, F, "stool")
    o = shell(m, supports(m, preset="stool"),
              loads(m, preset="stool", cases=[{"name": "sw", "loads": [
                  {"type": "self_weight"}]}]), thickness=0.005, layer="mid")
    return m, o


def test_nodes_registered():
    reg = Registry()
    reg.add_module("fabflow.nodes.fem.nodes")
    names = {"fem.shell", "fem.supports", "fem.loads"}
    for n in names:
        assert reg.get(n) is not None
    spec = reg.get("fem.shell")
    assert [p.name for p in spec.inputs] == ["mesh", "supports", "loads"]
    outs = {p.name for p in spec.outputs}
    assert {"result", "displacements", "von_mises", "principal_directions", "stress_tensors",
            "guidance", "reactions", "envelope", "report"} <= outs
    assert spec.param("layer").choices == ("mid", "top", "bottom")


def test_shell_outputs_and_stress_consistency(stool_run):
    m, o = stool_run
    r = o.result
    n, nf = m.n_vertices, m.n_faces
    assert isinstance(o.displacements, VectorField) and o.displacements.values.shape == (n, 3)
    assert isinstance(o.von_mises, ScalarField) and o.von_mises_faces.location == "face"
    assert o.stress_tensors.shape == (n, 3, 3) and o.guidance.shape == (n,)
    assert r.face_stress.shape == (2, 3, nf, 3, 3)
    # σ1 ≥ σ2, directions unit and tangent
    assert np.all(r.face_principal[..., 0] >= r.face_principal[..., 1])
    assert np.all(r.vertex_principal[..., 0] >= r.vertex_principal[..., 1])
    d = o.principal_directions.values
    nrm = r.vertex_frames[:, 2]
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.abs(np.einsum("ij,ij->i", d, nrm)).max() < 1e-12
    # face global tensors have no normal component and reproduce the local components
    S = r.face_stress[0, 1]
    fn = r.face_frames[:, 2]
    assert np.abs(np.einsum("mij,mj->mi", S, fn)).max() < 1e-9 * np.abs(S).max()
    e1 = r.face_frames[:, 0]
    assert np.allclose(np.einsum("mi,mij,mj->m", e1, S, e1), r.face_stress_local[0, 1, :, 0])
    # σ1 direction is an eigenvector of the face tensor with eigenvalue σ1
    fd = r.face_principal_dir[0, 1]
    assert np.allclose(np.einsum("mij,mj->mi", S, fd), r.face_principal[0, 1, :, :1] * fd,
                       atol=1e-8 * np.abs(S).max())
    # mid = (top + bottom) / 2
    assert np.allclose(r.face_stress_local[:, 0],
                       0.5 * (r.face_stress_local[:, 1] + r.face_stress_local[:, 2]))
    # guidance q = (σ1 − σ2) e^{2iφ1}, φ1 the σ1 angle in the vertex frame (e1, e2)
    phi = np.arctan2(np.einsum("ij,ij->i", d, r.vertex_frames[:, 1]),
                     np.einsum("ij,ij->i", d, r.vertex_frames[:, 0]))
    s = r.vertex_principal[0, 0]
    assert np.allclose(o.guidance, (s[:, 0] - s[:, 1]) * np.exp(2j * phi),
                       atol=1e-9 * np.abs(o.guidance).max())
    # equilibrium in the report
    assert o.report.passed
    assert np.isclose(o.reactions.values[:, 2].sum(), 1500.0)


def test_membrane_uniaxial_tension_field():
    # strip along x pulled by a total force: σxx = P/(b t) everywhere, σ1 along ±x
    uv, F = B.grid(10, 4)
    V = np.column_stack([uv[:, 0] * 2.0, uv[:, 1] * 0.5, np.zeros(len(uv))])
    m = Mesh(V, F)
    s = supports(m, select="lowest", axis="x", kind="symmetry",
                 specs=[{"select": "all", "dofs": ["uz", "rx", "ry"]},
                        {"ids": [0], "dofs": ["uy"]}])
    lo = loads(m, cases=[{"name": "pull", "loads": [
        {"type": "line", "q": [200.0, 0, 0], "select": "highest", "axis": "x"}]}])
    o = shell(m, s, lo, E=1e6, nu=0.3, thickness=0.1)
    sig = 200.0 / 0.1
    r = o.result
    assert np.allclose(r.face_principal[0, 0, :, 0], sig, rtol=1e-9)
    assert np.allclose(r.face_principal[0, 0, :, 1], 0.0, atol=1e-9 * sig)
    assert np.allclose(np.abs(o.principal_directions.values[:, 0]), 1.0)
    assert np.allclose(o.von_mises.values, sig)
    Nf = r.membrane_forces[0]   # face frames differ in orientation: check the invariants
    assert np.allclose(Nf[:, 0] + Nf[:, 1], 200.0)
    assert np.allclose(Nf[:, 0] * Nf[:, 1] - Nf[:, 2] ** 2, 0.0, atol=1e-9)
    assert np.allclose(o.displacements.values[:, 0], sig / 1e6 * V[:, 0])


def test_plate_bending_layers_are_opposite():
    V, F, specs, cases, mat, probe, ref = B.square_plate(8, "simply")
    m = Mesh(V, F)
    o = shell(m, supports(m, select="none", specs=specs), loads(m, cases=cases), E=mat["E"],
              nu=mat["nu"], thickness=mat["t"], layer="top")
    r = o.result
    top = np.abs(r.face_stress_local[0, 1]).max()
    assert np.abs(r.face_stress_local[0, 0]).max() < 1e-6 * top
    assert np.allclose(r.face_stress_local[0, 1], -r.face_stress_local[0, 2])
    # downward load on a plate with normals up: the top surface is in compression at the centre
    c = np.argmin(np.linalg.norm(V[F].mean(1)[:, :2] - 0.5, axis=1))
    assert r.face_principal[0, 1, c, 1] < 0 and r.face_principal[0, 2, c, 0] > 0
    # moment at the centre ≈ 0.0479 q a² (Timoshenko, ν = 0.3) within the coarse-mesh error;
    # M = ∫σ z dz with z along the normal (up): sagging is negative
    assert abs(-r.moments[0, c, 0] / 0.0479 - 1) < 0.1


def test_codec_pickle_and_fingerprint(stool_run, tmp_path):
    m, o = stool_run
    files = write_value(o.result, tmp_path, "shell")
    names = {f.name for f in files}
    assert {"shell.npz", "shell.png", "shell.ply"} <= names
    back = read_value(tmp_path / "shell.npz", "ShellResult")
    assert back.case_names == o.result.case_names
    assert np.allclose(back.vertex_stress, o.result.vertex_stress)
    assert np.allclose(back.guidance, o.result.guidance)
    assert back.fingerprint() == o.result.fingerprint()
    again = pickle.loads(pickle.dumps(o))
    assert fingerprint(again.result) == fingerprint(o.result)
    h, arrays = to_wire(o.result)
    assert from_wire(h, arrays).fingerprint() == o.result.fingerprint()
    o.result.freeze()


def test_case_and_layer_selection(stool_run):
    m, o = stool_run
    o2 = shell(m, supports(m, preset="stool"),
               loads(m, preset="stool", cases=[{"name": "sw", "loads": [
                   {"type": "self_weight"}]}]), thickness=0.005, layer="bottom", case="sw")
    assert np.allclose(o2.displacements.values, o.result.displacements[1])
    assert np.allclose(o2.stress_tensors, o.result.vertex_stress[1, 2])
    assert np.allclose(o2.envelope.values, o.envelope.values)


def test_guidance_matches_field_direction_frames(stool_run):
    m, o = stool_run
    fr = he.vertex_frames(m.vertices, m.faces)
    assert np.allclose(o.vertex_frames[:, 0], fr.e1) and np.allclose(o.vertex_frames[:, 1], fr.e2)
    q = dk.guidance_from_tensors(m.vertices, m.faces, o.stress_tensors, 2, "anisotropy",
                                 "first", fr)
    assert np.allclose(o.guidance, q, atol=1e-9 * np.abs(q).max())


@pytest.mark.parametrize("shape, sup, case", [
    ("stool", "stool", "stool"), ("table", "table", "table"), ("wall", "wall", "wall_all"),
    ("wall", "wall_cantilever", "wall_cantilever")])
def test_demo_shapes_with_presets(shape, sup, case):
    m = prim.make_primitive(shape)
    o = shell(m, supports(m, preset=sup), loads(m, preset=case), thickness=0.005)
    assert o.report.passed
    for name in o.result.case_names:
        app = np.abs(o.result.applied[o.result.case_index(name)][:, :3].sum(0)).max()
        assert np.isclose(app, 1500.0 if shape != "wall" else 300.0)
    assert np.isfinite(o.von_mises.values).all() and o.von_mises.values.max() > 0
    assert np.count_nonzero(np.linalg.norm(o.principal_directions.values, axis=1)) > 0
