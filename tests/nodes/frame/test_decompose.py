"""frame.decompose: cuts from seeds along the stripes, units, automatic mode, errors."""

import numpy as np
import pytest

from fabflow.engine import NodeError
from fabflow.engine.types import write_value
from fabflow.nodes.frame import decompose as dk
from fabflow.nodes.frame.nodes import decompose as decompose_node
from fabflow.nodes.geometry import operators as op
from tests.nodes.frame.frameform_fixtures import band_stripes, plate_stripes


def _on_boundary(V, F, p, tol=1e-9):
    b = np.zeros(len(V), bool)
    for lp in op.boundary_loops(F):
        b[lp] = True
    return bool(np.min(np.linalg.norm(V[b] - p, axis=1)) < tol)


def test_cut_runs_to_the_boundary_both_ways_and_splits_the_plate():
    fs = plate_stripes(grad=False)
    units, cuts, dec = dk.decompose(fs, [[0.2, 0.0, 0.15]])
    assert len(units) == 2 and len(cuts) == 1
    c = cuts[0]
    assert c.ends == ("boundary", "boundary")
    V = dec.mesh.vertices
    F = fs.mesh.faces
    for end in (c.path[0], c.path[-1]):
        assert _on_boundary(V, F, V[end])
    # straight-family cut: across the (horizontal) continuous bars, i.e. roughly vertical
    P = V[c.path]
    assert np.ptp(P[:, 2]) > 0.29 and np.ptp(P[:, 0]) < 0.03
    # every face in exactly one unit; the units share the cut's vertices exactly
    faces = np.concatenate([u.parent_faces for u in units])
    assert np.array_equal(np.sort(faces), np.arange(fs.mesh.n_faces))
    shared = np.intersect1d(units[0].parent_vertices, units[1].parent_vertices)
    assert set(shared.tolist()) == set(c.path.tolist())
    for u in units:
        on = u.attrs["cut_vertex"]
        assert set(u.parent_vertices[on].tolist()) == set(c.path.tolist())


def test_second_cut_ends_on_the_earlier_cut():
    fs = plate_stripes(grad=False)
    units, cuts, _ = dk.decompose(fs, [[0.2, 0.0, 0.15], [0.1, 0.0, 0.15]],
                                  ["straight", "continuous"])
    assert cuts[1].family == "continuous"
    assert "cut 0" in cuts[1].ends and "boundary" in cuts[1].ends
    end = cuts[1].path[0] if cuts[1].ends[0] == "cut 0" else cuts[1].path[-1]
    assert end in set(cuts[0].path.tolist())
    assert len(units) == 3


def test_seed_off_the_surface():
    fs = plate_stripes(grad=False)
    with pytest.raises(dk.DecomposeError, match="seed 0 .* mm from the surface"):
        dk.decompose(fs, [[0.2, 0.1, 0.15]])
    with pytest.raises(NodeError, match="move it onto the surface"):
        decompose_node(fs, seeds=[[0.2, 0.1, 0.15]])


def test_cut_that_cannot_reach_a_boundary():
    fs = band_stripes()  # continuous bars are horizontal rings: their cut closes on itself
    with pytest.raises(dk.DecomposeError, match="cannot reach a boundary"):
        dk.decompose(fs, [[0.15, 0.0, 0.12]], ["continuous"])


def test_band_needs_cuts_and_automatic_mode_finds_three_units():
    fs = band_stripes()
    units, cuts, dec, crit = dk.auto_decompose(fs, reach_box=(1.0, 1.0, 1.0),
                                               head_angle=70.0)
    assert len(units) >= 3
    assert all(c["collision_free"] and c["fits_box"] for c in crit)
    for c in cuts:
        assert c.ends == ("boundary", "boundary")
    assert dec.figures["units"] == len(units)
    # two cuts do not pass the head-angle test: every normal within 70° of one direction
    u2, _, _ = dk.decompose(fs, dk._even_points(fs.mesh.vertices,
                                                op.boundary_loops(fs.mesh.faces)[0], 2) +
                            [0, 0, 0.12])
    c2 = [dk.unit_criteria(u.mesh.vertices, u.mesh.faces) for u in u2]
    assert not all(c["cone_ok"] for c in c2)


def test_node_outputs(tmp_path):
    fs = plate_stripes(grad=False)
    out = decompose_node(fs, seeds=[[0.2, 0.0, 0.15]])
    assert len(out.units) == 2 and len(out.cuts) == 1
    files = write_value(out.layout, tmp_path, "layout")
    assert any(f.suffix == ".png" for f in files)
    one = decompose_node(fs)  # no seeds: the whole surface is one unit
    assert len(one.units) == 1


def test_automatic_mode_on_a_disk_cuts_for_the_reach_box():
    fs = plate_stripes(grad=False)  # 0.4 m x 0.3 m, continuous bars horizontal
    units, cuts, dec, crit = dk.auto_decompose(fs, reach_box=(0.35, 0.35, 0.35))
    assert len(units) == 2 and [c.family for c in cuts] == ["straight"]
    assert all(c["fits_box"] for c in crit)
    assert dec.figures["auto"] == {"continuous_cuts": 0, "straight_cuts": 1}
    one, _, _, _ = dk.auto_decompose(fs, reach_box=(1.0, 1.0, 1.0))
    assert len(one) == 1


def test_isoline_tracing_follows_the_stripe_itself():
    fs = plate_stripes(grad=False)
    out = decompose_node(fs, seeds=[[0.2, 0.0, 0.15]], trace="isoline")
    assert len(out.units) == 2 and out.layout.cut_ends == [["boundary", "boundary"]]
