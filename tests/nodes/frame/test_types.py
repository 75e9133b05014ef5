import pickle

import numpy as np
import pytest

from fabflow.engine.types import read_value, write_value
from fabflow.nodes.frame.types import (
    Frame,
    cantilever,
    grid_frame,
    l_frame,
    portal,
    stool_unit,
)


@pytest.mark.parametrize("make", [cantilever, l_frame, portal, grid_frame, stool_unit])
def test_helpers_are_consistent(make):
    f = make()
    assert f.validate() == []
    assert f.nodes.shape[1] == 3 and f.bars.shape[1] == 2
    assert f.support_mask.shape == (f.n_nodes, 6)
    assert f.support_mask.any()
    assert f.load_vector.shape == (f.n_nodes, 6)
    pickle.loads(pickle.dumps(f))


def test_from_chains_orders_bars():
    f = grid_frame(3, 2)
    assert f.n_bars == 2 * 2 + 3
    assert (f.bar_kind[:4] == 0).all() and (f.bar_kind[4:] == 1).all()
    assert np.allclose(f.area, np.pi * f.diameter**2 / 4)
    assert np.isclose(f.material["G"], 210e9 / 2.6)


def test_stool_unit_shape():
    f = stool_unit()
    assert len(f.chains) == 5
    assert f.straight.sum() == 40
    # staggering: no node is the end of two straight bars
    ends = f.bars[f.straight].ravel()
    assert len(np.unique(ends)) == len(ends)


def test_json_roundtrip_and_files(tmp_path):
    f = stool_unit()
    f.attrs["bar_values"] = np.linspace(0, 1, f.n_bars)
    files = write_value(f, tmp_path, "unit")
    g = read_value(tmp_path / "unit.json", "Frame")
    assert np.allclose(g.nodes, f.nodes) and (g.bars == f.bars).all()
    assert [list(c) for c in g.chains] == [list(c) for c in f.chains]
    assert np.allclose(g.loads, f.loads)
    names = {p.name for p in files}
    assert "unit_tubes.obj" in names and "unit_tubes.ply" in names


def test_bad_shapes():
    with pytest.raises(ValueError, match="nodes"):
        Frame.from_chains(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="outside"):
        Frame.from_chains(np.zeros((3, 3)), [[0, 1, 5]])


def test_frozen_inputs_are_not_mutated():
    from fabflow.nodes.frame import nodes as N

    f = stool_unit(3, 4)
    f.attrs["note"] = {"a": None}
    key = f.fingerprint()
    f.freeze()
    assert not f.nodes.flags.writeable
    N.analyze(f)
    N.check(f)
    out = N.optimize(f, max_iter=3)
    N.collapse_load(out.frame)
    assert f.fingerprint() == key


def test_removed_bar_pairs_gather_every_stage_once():
    f = grid_frame(3, 2)
    f = f.replace(attrs={"topology_removed_bars": [[0, 1], [2, 3]], "pruned_bars": [[3, 2]],
                         "removed_bars": [[1, 4]], "letter_removed_bars": [[0, 999]]})
    P = f.removed_bar_pairs()
    assert P.tolist() == [[0, 1], [1, 4], [2, 3]]  # [3, 2] is [2, 3]; node 999 does not exist
    assert grid_frame(3, 2).removed_bar_pairs().shape == (0, 2)
