"""Selectors, supports, loads, the rigid-body check and input errors."""

import numpy as np
import pytest

from fabflow.engine import Context, NodeError
from fabflow.nodes.errors import KernelError
from fabflow.nodes.fem import benchmarks as B
from fabflow.nodes.fem.loads import vertex_areas
from fabflow.nodes.fem.nodes import loads, shell, supports
from fabflow.nodes.fem.shell import analyze, build_loads, build_supports
from fabflow.nodes.fem.supports import select_vertices
from fabflow.nodes.types import Mesh


def _plate(n=6):
    uv, F = B.grid(n, n)
    V = np.column_stack([uv, np.zeros(len(uv))])
    return V, F


def _stool(**kw):
    V, F = B.stool_surface(n_rings=8, n_around=24, **kw)
    return Mesh(V, F, "stool")


def test_selectors():
    V, F = _plate(4)
    assert set(select_vertices(V, F, {"select": "lowest", "axis": "x"})) == set(range(5))
    hi = select_vertices(V, F, {"select": "highest", "axis": "y"})
    assert np.allclose(V[hi, 1], 1.0) and len(hi) == 5
    assert len(select_vertices(V, F, {"select": "boundary", "loop": 0})) == 16
    box = select_vertices(V, F, {"box": [[0.2, 0.2, -1], [0.8, 0.8, 1]]})
    assert len(box) == 9
    pts = select_vertices(V, F, {"points": [[0.26, 0.49, 0.01]]})
    assert np.allclose(V[pts[0]], [0.25, 0.5, 0.0])
    with pytest.raises(KernelError, match="more than tol"):
        select_vertices(V, F, {"points": [[3.0, 0, 0]], "tol": 0.1})
    with pytest.raises(KernelError, match="chose no vertex"):
        select_vertices(V, F, {"box": [[5, 5, 5], [6, 6, 6]]})
    m = _stool()
    low = select_vertices(m.vertices, m.faces, {"select": "boundary", "loop": "lowest"})
    assert np.allclose(m.vertices[low, 2], 0.0) and len(low) == 24


def test_support_kinds_and_masks():
    V, F = _plate(2)
    s = build_supports(V, F, [{"ids": [0], "kind": "pinned"},
                              {"ids": [1], "kind": "symmetry", "axis": "x"},
                              {"ids": [2], "dofs": ["uz", "rx"]},
                              {"ids": [3], "dofs": [1, 0, 0, 0, 0, 1]},
                              {"ids": [4], "kind": "roller", "axis": "y"}])
    assert s.fixed[0].tolist() == [1, 1, 1, 0, 0, 0]
    assert s.fixed[1].tolist() == [1, 0, 0, 0, 1, 1]
    assert s.fixed[2].tolist() == [0, 0, 1, 1, 0, 0]
    assert s.fixed[3].tolist() == [1, 0, 0, 0, 0, 1]
    assert s.fixed[4].tolist() == [0, 1, 0, 0, 0, 0]
    with pytest.raises(KernelError, match="unknown DOF"):
        build_supports(V, F, [{"ids": [0], "dofs": ["uw"]}])


@pytest.mark.parametrize("specs, phrase", [
    ([], "translate along x"),
    ([{"select": "lowest", "axis": "z", "kind": "pinned",
       "tol": 1e-9}], None),                                        # a ring of pins: enough
    ([{"select": "lowest", "axis": "z", "dofs": ["uz"]}], "translate along x"),
    ([{"select": "lowest", "axis": "z", "dofs": ["ux", "uy", "uz"]}], None),
])
def test_rigid_body_detection_stool(specs, phrase):
    m = _stool()
    s = build_supports(m.vertices, m.faces, specs) if specs else \
        build_supports(m.vertices, m.faces, [{"ids": [0], "dofs": []}])
    l = build_loads(m.vertices, m.faces, [{"name": "a", "loads": [
        {"type": "total_force", "force": [0, 0, -1], "select": "highest"}]}])
    if phrase is None:
        analyze(m, s, l, E=1e9, nu=0.3, thickness=0.01)
    else:
        with pytest.raises(KernelError, match="not enough supports") as ei:
            analyze(m, s, l, E=1e9, nu=0.3, thickness=0.01)
        assert phrase in str(ei.value)


def test_rigid_body_messages_name_axes():
    m = _stool()
    V, F = m.vertices, m.faces
    l = build_loads(V, F, [{"name": "a", "loads": [{"type": "self_weight"}]}])
    # vertical rollers on the bottom ring: in-plane translations and rotation about z remain
    s = build_supports(V, F, [{"select": "lowest", "dofs": ["uz"]}])
    with pytest.raises(KernelError) as ei:
        analyze(m, s, l, E=1e9, nu=0.3, thickness=0.01, density=1.0)
    msg = str(ei.value)
    assert "translate along x" in msg and "translate along y" in msg and "rotate about z" in msg
    assert "rotate about x" not in msg
    # one pinned vertex: rotations about that point remain
    s = build_supports(V, F, [{"ids": [0], "kind": "pinned"}])
    with pytest.raises(KernelError, match="rotate about an axis along z through"):
        analyze(m, s, l, E=1e9, nu=0.3, thickness=0.01, density=1.0)
    # flat plate pinned along one straight edge: it can rotate about that edge (x axis)
    V2, F2 = _plate(4)
    s = build_supports(V2, F2, [{"select": "lowest", "axis": "y", "kind": "pinned"}])
    with pytest.raises(KernelError, match="along x through"):
        analyze(Mesh(V2, F2), s, build_loads(V2, F2, [{"name": "a", "loads": [
            {"type": "area_load", "q": [0, 0, -1]}]}]), E=1e9, nu=0.3, thickness=0.01)


def test_disconnected_part_reported():
    V, F = _plate(2)
    V2 = np.concatenate([V, V + [3.0, 0, 0]])
    F2 = np.concatenate([F, F + len(V)])
    s = build_supports(V2, F2, [{"select": "lowest", "axis": "x", "kind": "fixed"}])
    l = build_loads(V2, F2, [{"name": "a", "loads": [{"type": "area_load", "q": [0, 0, 1]}]}])
    with pytest.raises(KernelError, match="part 1 of 2"):
        analyze(Mesh(V2, F2), s, l, E=1e9, nu=0.3, thickness=0.01)


def test_degenerate_and_nonmanifold_faces_reported():
    V, F = _plate(2)
    Vd = np.concatenate([V, [[0.25, 0.0, 0.0]]])
    Fd = np.concatenate([F, [[0, len(V), 3]]])   # zero-area sliver on the x axis
    s = build_supports(Vd, Fd, [{"select": "lowest", "axis": "x", "kind": "fixed"}])
    l = build_loads(Vd, Fd, [{"name": "a", "loads": [{"type": "area_load", "q": [0, 0, 1]}]}])
    with pytest.raises(KernelError, match=f"faces {len(F)} have"):
        analyze(Mesh(Vd, Fd), s, l, E=1e9, nu=0.3, thickness=0.01)
    Fr = np.concatenate([F, [[0, 0, 1]]])
    with pytest.raises(KernelError, match="repeat a vertex"):
        analyze(Mesh(V, Fr), s.__class__(np.zeros((len(V), 6), bool)), build_loads(
            V, F, [{"name": "a", "loads": []}]), E=1e9, nu=0.3, thickness=0.01)
    # a fin on an interior edge: three faces share it
    Vn = np.concatenate([V, [[0.25, 0.0, 0.5]]])
    e = F[0][[0, 2]]   # the diagonal of the first quad, shared by two faces
    Fn = np.concatenate([F, [[e[0], e[1], len(V)]]])
    s = build_supports(Vn, Fn, [{"select": "lowest", "axis": "x", "kind": "fixed"}])
    l = build_loads(Vn, Fn, [{"name": "a", "loads": [{"type": "area_load", "q": [0, 0, 1]}]}])
    with pytest.raises(KernelError, match="non-manifold"):
        analyze(Mesh(Vn, Fn), s, l, E=1e9, nu=0.3, thickness=0.01)
    r, _ = analyze(Mesh(Vn, Fn), s, l, E=1e9, nu=0.3, thickness=0.01, allow_nonmanifold=True)
    assert np.isfinite(r.displacements).all()


def test_load_types_resultants():
    m = _stool()
    V, F = m.vertices, m.faces
    area = m.trimesh.area_faces
    cases = [
        {"name": "sw", "loads": [{"type": "self_weight", "g": 10.0}]},
        {"name": "area", "loads": [{"type": "area_load", "q": [1.0, 0, 0]}]},
        {"name": "top", "loads": [{"type": "total_force", "force": [0, 0, -1500],
                                   "select": "highest", "axis": "z"}]},
        {"name": "eq", "loads": [{"type": "total_force", "force": [0, 10, 0],
                                  "select": "lowest", "weight": "equal"}]},
        {"name": "pt", "loads": [{"type": "point", "ids": [0, 1], "force": [1, 2, 3],
                                  "moment": [0, 0, 1]}]},
        {"name": "line", "loads": [{"type": "line", "q": [0, 0, -2.0], "select": "boundary",
                                    "loop": "highest"}]},
        {"name": "p", "loads": [{"type": "pressure", "p": 3.0}]},
    ]
    l = build_loads(V, F, cases)
    assert l.names == [c["name"] for c in cases]
    assert np.allclose(l.gravity[0], [0, 0, -10.0]) and not l.nodal[0].any()
    assert np.allclose(l.nodal[1, :, 0].sum(), area.sum())
    assert np.allclose(l.nodal[2, :, :3].sum(0), [0, 0, -1500])
    top = select_vertices(V, F, {"select": "highest"})
    assert np.count_nonzero(l.nodal[2, :, 2]) == len(top)
    assert np.allclose(l.nodal[3, l.nodal[3, :, 1] != 0, 1], 10 / 24)
    assert np.allclose(l.nodal[4, :, :3].sum(0), [2, 4, 6]) and l.nodal[4, :, 5].sum() == 2
    ring = V[top][np.argsort(np.arctan2(V[top, 1], V[top, 0]))]
    circ = np.linalg.norm(np.roll(ring, -1, 0) - ring, axis=1).sum()
    assert np.isclose(l.nodal[5, :, 2].sum(), -2.0 * circ)
    # pressure: the resultant is p times the mesh's vector area, which for this open surface of
    # revolution is the difference of the two end polygons' areas, along z
    P = V[F]
    vec_area = 0.5 * np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]).sum(0)
    assert np.allclose(l.nodal[6, :, :3].sum(0), 3.0 * vec_area)
    poly = 0.5 * 24 * np.sin(2 * np.pi / 24)
    assert np.isclose(abs(vec_area[2]), poly * abs(0.17 ** 2 - 0.2 ** 2), rtol=1e-9)
    assert np.allclose(vec_area[:2], 0, atol=1e-12)
    assert np.allclose(vertex_areas(V, F, area).sum(), area.sum())


def test_reactions_balance_every_case_and_envelope():
    m = _stool()
    s = supports(m, preset="stool")
    l = loads(m, preset="wall_all", cases=[{"name": "sw", "loads": [{"type": "self_weight"}]},
                                           {"name": "twist", "loads": [
                                               {"type": "point", "ids": [int(
                                                   np.argmax(m.vertices[:, 2]))],
                                                "force": [0, 0, 0], "moment": [0, 0, 5.0]}]}])
    o = shell(m, s, l, thickness=0.004)
    r = o.result
    V = m.vertices
    for c, name in enumerate(r.case_names):
        F = r.applied[c] + r.reactions[c]
        assert np.abs(F[:, :3].sum(0)).max() < 1e-8 * max(1.0, np.abs(r.applied[c]).sum())
        mom = F[:, 3:].sum(0) + np.cross(V, F[:, :3]).sum(0)
        assert np.abs(mom).max() < 1e-8 * max(1.0, np.abs(r.applied[c]).sum())
        assert o.report.checks[f"equilibrium_{name}"]["passed"]
    gov = np.maximum(r.vertex_von_mises[:, 1], r.vertex_von_mises[:, 2])
    assert np.all(r.envelope_vertex >= gov.max(0) * (1 - 1e-12))
    assert np.all(r.envelope_vertex <= gov.max(0) * len(r.case_names) ** (1 / 8) * (1 + 1e-12))


def test_zero_loads_warn_and_give_zero():
    m = _stool()
    ctx = Context()
    l = loads(m, cases=[{"name": "none", "loads": [{"type": "point", "ids": [3],
                                                    "force": [0, 0, 0]}]}], ctx=ctx)
    assert ctx.warnings
    ctx = Context()
    o = shell(m, supports(m), l, ctx=ctx)
    assert any("no load" in w for w in ctx.warnings)
    assert not o.displacements.values.any() and not o.von_mises.values.any()
    assert not o.guidance.any()


def test_mismatched_inputs_are_node_errors():
    m = _stool()
    other = Mesh(*_plate(3))
    with pytest.raises(NodeError, match="supports were made for"):
        shell(m, supports(other, select="lowest", axis="x"), loads(m, preset="stool"))
    with pytest.raises(NodeError, match="no load case"):
        loads(m)
    with pytest.raises(NodeError, match="unknown load type"):
        loads(m, cases=[{"name": "x", "loads": [{"type": "wind"}]}])
    with pytest.raises(NodeError, match="no load case"):
        shell(m, supports(m), loads(m, preset="stool"), case="nope")


def test_load_on_supported_dofs_warns():
    m = _stool()
    ctx = Context()
    shell(m, supports(m), loads(m, force=[0, 0, -10.0], select="lowest"), ctx=ctx)
    assert any("supported DOFs" in w for w in ctx.warnings)


def test_singular_model_is_a_node_error():
    V, F, specs, cases, mat, probe, ref = B.square_plate(4)
    m = Mesh(V, F)
    with pytest.raises(NodeError, match="drill is 0"):
        shell(m, supports(m, select="none", specs=specs), loads(m, cases=cases), drill=0.0)


def test_inconsistent_orientation_warns():
    m = _stool()
    F = m.faces.copy()
    F[5] = F[5, [0, 2, 1]]
    m2 = Mesh(m.vertices, F)
    ctx = Context()
    shell(m2, supports(m2), loads(m2, preset="stool"), ctx=ctx)
    assert any("faces 5" in w and "oriented" in w for w in ctx.warnings)
    ctx = Context()
    shell(m, supports(m), loads(m, preset="stool"), ctx=ctx)
    assert not any("oriented" in w for w in ctx.warnings)


def test_unreferenced_vertices_are_held_and_reported():
    m = _stool()
    V = np.concatenate([m.vertices, [[5.0, 5.0, 5.0]]])
    m2 = Mesh(V, m.faces)
    ctx = Context()
    o = shell(m2, supports(m2), loads(m2, preset="stool"), ctx=ctx)
    assert any("belong to no face" in w for w in ctx.warnings)
    assert np.all(o.displacements.values[-1] == 0)
    ref = shell(m, supports(m), loads(m, preset="stool"))
    assert np.allclose(o.displacements.values[:-1], ref.displacements.values)
