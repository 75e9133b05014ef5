"""Port-type protocol: fingerprints, freezing, wire and file codecs."""

import numpy as np
import pytest

from fabflow.engine.types import (
    Report,
    fingerprint,
    freeze,
    from_wire,
    nbytes_of,
    read_value,
    to_wire,
    type_accepts,
    write_value,
)
from fabflow.nodes.types import Mesh, Polylines, ScalarField


def test_fingerprints_include_dtype_and_shape():
    a = np.zeros(6, dtype=np.float64)
    assert fingerprint(a) != fingerprint(a.astype(np.float32))
    assert fingerprint(a) != fingerprint(a.reshape(2, 3))
    assert fingerprint(a.reshape(2, 3)) != fingerprint(a.reshape(3, 2))
    assert fingerprint(np.zeros(8, np.uint8)) != fingerprint(np.zeros(1, np.float64))
    assert fingerprint(1) != fingerprint(1.0) != fingerprint(True)
    assert fingerprint({"a": 1, "b": 2}) == fingerprint({"b": 2, "a": 1})
    assert fingerprint([1, 2]) != fingerprint((1, 2))
    assert fingerprint("ab") != fingerprint(["a", "b"])
    # empty arrays of any shape (a unit without cut nodes has a (0, 0) interface stiffness)
    empties = [np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)), np.zeros(0)]
    assert len({fingerprint(e) for e in empties}) == 4
    # a non-contiguous view hashes like its contiguous copy
    b = np.arange(12.0).reshape(3, 4)
    assert fingerprint(b[:, ::2]) == fingerprint(np.ascontiguousarray(b[:, ::2]))


def test_fingerprint_is_content_based():
    v = np.random.default_rng(0).random((10, 3))
    f = np.array([[0, 1, 2], [2, 3, 4]])
    assert Mesh(v, f).fingerprint() == Mesh(v.copy(), f.copy()).fingerprint()
    v2 = v.copy()
    v2[0, 0] += 1e-12
    assert Mesh(v, f).fingerprint() != Mesh(v2, f).fingerprint()
    with pytest.raises(TypeError, match="cannot fingerprint"):
        fingerprint(object())


def test_freeze_makes_arrays_read_only():
    m = Mesh(np.zeros((3, 3)), [[0, 1, 2]])
    s = ScalarField(np.zeros(3), mesh=m)
    freeze({"x": [s]})
    with pytest.raises(ValueError):
        s.values[0] = 1
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 1


def test_wire_roundtrip_nested():
    m = Mesh(np.random.default_rng(1).random((5, 3)), [[0, 1, 2], [2, 3, 4]], name="m")
    value = {"mesh": m, "fields": [ScalarField(np.arange(5.0), mesh=m)], "n": 3,
             "t": (1, "a"), "c": 1 + 2j, "inf": float("inf"),
             "big": np.arange(12, dtype=">i4").reshape(3, 4)}
    header, arrays = to_wire(value)
    assert all(isinstance(a, np.ndarray) and a.dtype.byteorder in "<=|" for a in arrays)
    import json

    json.dumps(header)  # JSON-able
    back = from_wire(header, arrays)
    assert fingerprint(back["mesh"]) == fingerprint(m)
    assert np.array_equal(back["fields"][0].values, np.arange(5.0))
    assert back["t"] == (1, "a") and back["c"] == 1 + 2j and back["inf"] == float("inf")
    assert np.array_equal(back["big"], np.arange(12).reshape(3, 4))


def test_wire_rejects_bad_array_refs():
    with pytest.raises(ValueError, match="out of range"):
        from_wire({"value": {"$array": 3, "dtype": "<f8", "shape": [2]}}, [])
    with pytest.raises(ValueError, match="cannot take the shape"):
        from_wire({"value": {"$array": 0, "dtype": "<f8", "shape": [3]}}, [np.zeros(2)])


def test_file_codecs(tmp_path):
    r = Report("r", figures={"x": 1.5}, checks={"c": {"passed": False, "worst": 2}})
    [p] = write_value(r, tmp_path, "rep")
    assert p.name == "rep.json" and not read_value(p, "Report").passed
    pl = Polylines([np.zeros((2, 3)), np.ones((3, 3))], [False, True], values=[0.0, 1.0])
    files = write_value(pl, tmp_path, "lines")
    back = read_value(files[0], "Polylines")
    assert len(back) == 2 and back.closed == [False, True]
    [a] = write_value(np.arange(3), tmp_path, "arr")
    assert np.array_equal(read_value(a), np.arange(3))
    [j] = write_value({"a": [1, 2]}, tmp_path, "plain")
    assert read_value(j) == {"a": [1, 2]}


def test_type_accepts():
    assert type_accepts("float", "int")
    assert type_accepts("Any", "Mesh") and type_accepts("Mesh", "Any")
    assert not type_accepts("Mesh", "float")
    assert type_accepts("list[float]", "list[int]")
    assert not type_accepts("Mesh", "list[Mesh]")


def test_nbytes():
    assert nbytes_of(np.zeros(1000)) >= 8000
    assert nbytes_of([np.zeros(100), np.zeros(100)]) >= 1600


def test_a_failing_picture_writer_never_breaks_writing_the_data(tmp_path, monkeypatch, caplog):
    """write_value is the one place that guards picture writers: the data file and the other
    pictures are written, the failure is logged with the type and the writer's name."""
    import fabflow.engine.types as T

    drawn = []

    def broken(value, stem):
        raise RuntimeError("renderer exploded")

    def fine(value, stem):
        p = stem.with_name(stem.name + "_ok.txt")
        p.write_text("ok")
        drawn.append(p)
        return [p]

    monkeypatch.setitem(T.PICTURES, "Report", [broken, fine])
    r = Report("r", figures={"x": 1.5})
    with caplog.at_level("WARNING", logger="fabflow.engine.types"):
        files = write_value(r, tmp_path, "rep")
    assert [p.name for p in files] == ["rep.json", "rep_ok.txt"] and drawn
    assert read_value(files[0], "Report").figures == {"x": 1.5}
    assert "Report: could not draw" in caplog.text and "broken" in caplog.text
