"""sculpt.decompose: strokes -> groups -> geodesic patch growth -> overlap rings."""

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.engine.types import write_value
from fabflow.nodes.mesh.primitives import make_primitive
from fabflow.nodes.sculpt import decompose as dk
from fabflow.nodes.sculpt.nodes import decompose


@pytest.fixture(scope="module")
def relief():
    return make_primitive("relief", resolution=40)


def _top(mesh, x, y):
    """Points on the relief's top surface above (x, y) (closest surface points)."""
    q = np.column_stack([x, y, np.full(len(x), 0.06)])
    P, _, _ = dk.closest_points(mesh.vertices, mesh.faces, q)
    # closest points of a point above the top lie on the top
    return P.tolist()


def _strokes(mesh):
    xs = np.linspace(-0.06, 0.06, 4)
    return [
        _top(mesh, xs, np.full(4, 0.045)),                # upper band
        _top(mesh, xs, np.full(4, -0.045)),               # lower band
        _top(mesh, np.zeros(3), np.linspace(-0.02, 0.02, 3)),  # nose
    ]


def _core_faces(p):
    return np.asarray(p.parent_faces)[np.asarray(p.attrs["core"])]


def _ring_bfs(F, core_faces, rings, allowed):
    """Independent reference: faces within `rings` vertex-rings of the core (sets)."""
    sel = set(core_faces.tolist())
    vf = {}
    for f, tri in enumerate(F):
        for v in tri:
            vf.setdefault(int(v), []).append(f)
    for _ in range(rings):
        verts = {int(v) for f in sel for v in F[f]}
        sel |= {f for v in verts for f in vf[v] if allowed[f]}
    return sel


def test_patches_cover_mesh_once_and_grow_by_rings(relief):
    rings = 3
    out = decompose(relief, _strokes(relief), rings=rings, max_tilt=60.0)
    m = relief.n_faces
    assert len(out.patches) == 3
    allowed = out.layout.labels >= 0
    # exactly once before the overlap
    cores = np.concatenate([_core_faces(p) for p in out.patches])
    assert len(cores) == len(np.unique(cores)) == allowed.sum()
    counts = np.bincount(cores, minlength=m)
    assert np.all(counts[allowed] == 1) and np.all(counts[~allowed] == 0)
    # left-out faces lean more than max_tilt from +z (base and walls)
    from fabflow.nodes.geometry import operators as op
    nz = op.face_normals(relief.vertices, relief.faces)[:, 2]
    assert np.all(nz[allowed] >= np.cos(np.radians(60)) - 1e-12)
    assert np.all(nz[~allowed] < np.cos(np.radians(60)))
    for p in out.patches:
        core = _core_faces(p)
        assert np.all(out.layout.labels[core] == p.index)
        # the overlap is exactly `rings` vertex rings around the core, inside the carved part
        ref = _ring_bfs(relief.faces, core, rings, allowed)
        assert set(np.asarray(p.parent_faces).tolist()) == ref
        ring = np.asarray(p.attrs["ring"])
        assert ring.max() == rings and ring.min() == 0
        assert np.array_equal(ring > 0, p.attrs["overlap"])
        assert p.attrs["overlap_rings"] == rings
        # the sub-mesh maps into the parent
        assert np.allclose(p.mesh.vertices, relief.vertices[p.parent_vertices])
        assert np.array_equal(p.parent_vertices[p.mesh.faces], relief.faces[p.parent_faces])
        # each patch holds its stroke's faces and is edge-connected
        adj = dk.face_adjacency(relief.faces)[core][:, core]
        import scipy.sparse.csgraph as cg
        assert cg.connected_components(adj, directed=False)[0] == 1
    assert out.layout.cover.max() >= 2  # overlaps exist


def test_rings_zero_means_no_overlap(relief):
    out = decompose(relief, _strokes(relief), rings=0, max_tilt=60.0)
    for p in out.patches:
        assert not np.any(p.attrs["overlap"])
    assert out.layout.cover.max() == 1


def test_faces_go_to_the_nearest_group(relief):
    """Away from the seams, each face lies in the patch whose strokes are geodesically
    nearest (the queue only decides within a band around equal distances)."""
    strokes = _strokes(relief)
    out = decompose(relief, strokes, rings=0, max_tilt=60.0)
    from fabflow.nodes.field.geodesic import HeatGeodesic
    V, F = relief.vertices, relief.faces
    snapped = dk.snap_strokes(V, F, [np.asarray(s) for s in strokes], 0.01)
    D = HeatGeodesic(V, F).distances(snapped.vertices)[F].mean(axis=1)
    lab = out.layout.labels
    ok = lab >= 0
    Ds = np.sort(D[ok], axis=1)
    clear = (Ds[:, 1] - Ds[:, 0]) > 0.01  # 1 cm margin to the seam
    assert np.all(np.argmin(D[ok], axis=1)[clear] == lab[ok][clear])


def test_one_patch_without_strokes(relief):
    for s in (None, []):
        out = decompose(relief, s, rings=5)
        assert len(out.patches) == 1
        p = out.patches[0]
        assert p.mesh.n_faces == relief.n_faces and not np.any(p.attrs["overlap"])
        assert np.array_equal(np.sort(p.parent_faces), np.arange(relief.n_faces))


def test_touching_strokes_form_one_group(relief):
    a = _top(relief, np.linspace(-0.05, 0.05, 5), np.zeros(5))
    b = _top(relief, np.zeros(5), np.linspace(-0.035, 0.035, 5))  # crosses a
    c = _top(relief, np.linspace(-0.05, 0.05, 5), np.full(5, 0.06))
    out = decompose(relief, [a, b, c], rings=0, max_tilt=60.0)
    assert len(out.patches) == 2
    assert out.layout.groups == [[0, 1], [2]]
    assert out.patches[0].attrs["strokes"] == [0, 1]


def test_polylines_input_and_unit_scale_recenter(relief):
    from fabflow.nodes.types import Mesh, Polylines
    strokes = _strokes(relief)
    ref = decompose(relief, strokes, rings=2, max_tilt=60.0)
    # the same model in millimetres, shifted: unit_scale + recenter bring it back
    shift = np.array([10.0, -20.0, 5.0])
    mm = Mesh(relief.vertices * 1000 + shift, relief.faces)
    pl = Polylines(lines=[np.asarray(s) * 1000 + shift for s in strokes],
                   closed=[False] * len(strokes))
    out = decompose(mm, pl, rings=2, max_tilt=60.0, unit_scale=0.001, recenter=True)
    lo, hi = out.target.vertices.min(0), out.target.vertices.max(0)
    assert abs(lo[2]) < 1e-12 and np.allclose((lo[:2] + hi[:2]) / 2, 0, atol=1e-12)
    assert np.allclose(out.target.vertices, relief.vertices, atol=1e-9)
    assert np.array_equal(out.layout.labels, ref.layout.labels)
    assert len(out.strokes.lines) == 3
    # strokes already in the target frame (metres)
    tgt = decompose(mm, strokes, rings=2, max_tilt=60.0, unit_scale=0.001, recenter=True,
                    stroke_units="target")
    assert np.array_equal(tgt.layout.labels, ref.layout.labels)
    # snapped strokes lie on the surface
    _, _, d = dk.closest_points(relief.vertices, relief.faces, np.vstack(out.strokes.lines))
    assert d.max() < 1e-6


@pytest.mark.parametrize("strokes, words", [
    ([[]], ["stroke 0", "empty"]),
    ([[[0.0, 0.0, 0.5], [0.01, 0.0, 0.5]]], ["stroke 0", "off the mesh", "snap_tolerance"]),
    ("abc", ["list of polylines"]),
    ([[[0.0, 0.0], [1.0, 1.0]]], ["stroke 0", "[x, y, z]"]),
    ([[[0.0, 0.0, float("nan")]]], ["stroke 0", "non-finite"]),
])
def test_bad_strokes_give_clear_errors(relief, strokes, words):
    with pytest.raises(NodeError) as e:
        decompose(relief, strokes, max_tilt=60.0)
    msg = str(e.value)
    assert msg.startswith("sculpt.decompose:")
    for w in words:
        assert w in msg, msg


def test_stroke_on_one_vertex_is_an_error(relief):
    v = relief.vertices[np.argmax(relief.vertices[:, 2])]
    good = _strokes(relief)[0]
    for s in ([v.tolist()], [v.tolist(), (v + 1e-5).tolist()]):
        with pytest.raises(NodeError, match=r"stroke 1 collapses to a single vertex"):
            decompose(relief, [good, s], max_tilt=60.0)


def test_stroke_only_on_uncarved_faces(relief):
    bottom = [[-0.05, 0.0, 0.0], [0.05, 0.0, 0.0]]
    with pytest.raises(NodeError, match="max_tilt"):
        decompose(relief, [bottom], max_tilt=60.0)


def test_layout_pictures(relief, tmp_path):
    out = decompose(relief, _strokes(relief), rings=2, max_tilt=60.0)
    files = write_value(out.layout, tmp_path, "layout")
    names = {f.name for f in files}
    assert {"layout.json", "layout.png", "layout.ply"} <= names
    assert (tmp_path / "layout.png").stat().st_size > 10_000


def test_stroke_styles_reach_the_patches_and_their_toolpaths(relief):
    """A style per stroke (the editor's selector) becomes its patch's toolpath direction."""
    from fabflow.engine import Context
    from fabflow.nodes.sculpt.nodes import toolpaths

    strokes = _strokes(relief)
    plain = decompose(relief, strokes, rings=2, max_tilt=60.0)
    out = decompose(relief, strokes, rings=2, max_tilt=60.0, styles=["short", None, "long"])
    assert len(out.patches) == len(plain.patches)
    by_stroke = {tuple(p.attrs["strokes"]): p for p in out.patches}
    assert by_stroke[(0,)].attrs["style"] == "short"
    assert by_stroke[(1,)].attrs["style"] is None
    assert by_stroke[(2,)].attrs["style"] == "long"
    assert all("style" not in p.attrs for p in plain.patches)  # no styles: patches as before

    def lines(patch, axis):
        return [np.asarray(x) for x in toolpaths(patch, axis=axis, tool_width=0.01).paths.lines]

    def same(a, b):
        return len(a) == len(b) and all(x.shape == y.shape and np.allclose(x, y)
                                        for x, y in zip(a, b, strict=True))

    p = by_stroke[(0,)]
    assert same(lines(p, "stroke"), lines(p, "short"))
    assert not same(lines(p, "stroke"), lines(p, "long"))  # the two axes give other paths
    q = by_stroke[(1,)]  # no style: long, as axis: long
    assert same(lines(q, "stroke"), lines(q, "long"))

    with pytest.raises(NodeError, match="one entry per stroke"):
        decompose(relief, strokes, rings=2, max_tilt=60.0, styles=["short"])
    with pytest.raises(NodeError, match=r"styles\[1\] is 'diagonal'"):
        decompose(relief, strokes, rings=2, max_tilt=60.0, styles=["short", "diagonal", None])
    # strokes that touch make one patch: different styles on it are reported, the first wins
    a = _top(relief, np.linspace(-0.06, 0.0, 4), np.full(4, 0.0))
    b = _top(relief, np.linspace(0.0, 0.06, 4), np.full(4, 0.0))
    ctx = Context()
    warned = []
    ctx.warn = warned.append  # type: ignore[method-assign]
    one = decompose(relief, [a, b], rings=0, max_tilt=60.0, styles=["long", "short"], ctx=ctx)
    grouped = [p for p in one.patches if len(p.attrs["strokes"]) == 2]
    assert grouped and grouped[0].attrs["style"] == "long"
    assert any("carry the styles long, short" in w for w in warned)
