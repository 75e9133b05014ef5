"""Every registered port type survives file write -> read and to_wire -> from_wire unchanged.

The types come from the registry after every entry point is loaded, so a new type is covered
automatically; a type without an example value (``register_example``) fails the test.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fabflow.engine.registry import default_registry
from fabflow.engine.types import (
    EXAMPLES,
    TYPE_REGISTRY,
    PortType,
    from_wire,
    read_value,
    to_wire,
    write_value,
)
from fabflow.nodes.types import Mesh, ScalarField, VectorField

default_registry()  # loads every fabflow.nodes entry point: their types and codecs register
_TEST_MODULES = ("tests.",)
TYPES = sorted(n for n, c in TYPE_REGISTRY.items() if not c.__module__.startswith(_TEST_MODULES))


def same(a, b) -> bool:
    """Structural equality: arrays by dtype kind and values (NaN equal), sequences item-wise."""
    if isinstance(a, PortType) or isinstance(b, PortType):
        if type(a) is not type(b):
            return False
        fa, fb = a._fields(), b._fields()
        return fa.keys() == fb.keys() and all(same(fa[k], fb[k]) for k in fa)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype.hasobject or b.dtype.hasobject:
            pairs = zip(a.ravel(), b.ravel(), strict=True)
            return a.shape == b.shape and all(same(x, y) for x, y in pairs)
        if a.shape != b.shape:
            return False
        if a.dtype.kind in "fc" or b.dtype.kind in "fc":
            return bool(np.array_equal(a, b, equal_nan=True))
        return bool(np.array_equal(a, b))
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    return a == b


def test_every_registered_type_has_an_example():
    missing = [n for n in TYPES if n not in EXAMPLES]
    assert not missing, f"register_example(...) for: {', '.join(missing)}"


@pytest.mark.parametrize("type_name", TYPES)
def test_file_and_wire_roundtrip(type_name, tmp_path):
    if type_name not in EXAMPLES:
        pytest.fail(f"no example value registered for {type_name}")
    value = EXAMPLES[type_name]()
    assert type(value).type_name == type_name
    files = write_value(value, tmp_path, "v")
    back = read_value(files[0], type_name)
    assert same(back, value), f"{type_name}: file write -> read changed the value"
    header, arrays = to_wire(value)
    assert same(from_wire(header, arrays), value), f"{type_name}: wire round trip changed it"
    assert from_wire(header, arrays).fingerprint() == value.fingerprint()


_FINITE = st.floats(-1e6, 1e6, allow_nan=False, width=64)


@st.composite
def meshes(draw) -> Mesh:
    n = draw(st.integers(3, 8))
    V = draw(hnp.arrays(np.float64, (n, 3), elements=_FINITE))
    F = draw(hnp.arrays(np.int64, (draw(st.integers(0, 6)), 3), elements=st.integers(0, n - 1)))
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    name = draw(st.text(st.characters(codec="utf-8", exclude_characters="\r\n"), max_size=12))
    return Mesh(V, F, name)


@st.composite
def fields(draw):
    mesh = draw(meshes())
    cls = draw(st.sampled_from([ScalarField, VectorField]))
    location = draw(st.sampled_from(["vertex", "face"]))
    n = mesh.n_vertices if location == "vertex" else mesh.n_faces
    shape = (n,) if cls is ScalarField else (n, 3)
    dtype = draw(st.sampled_from([np.float64, np.complex128])) if cls is ScalarField \
        else np.float64
    values = draw(hnp.arrays(dtype, shape))  # NaN and inf included
    return cls(values, location, draw(st.none() | st.just(mesh)), draw(st.text(max_size=8)))


@settings(max_examples=40, deadline=None)
@given(fields())
def test_fields_keep_location_mesh_and_name(tmp_path_factory, field):
    d = tmp_path_factory.mktemp("f")
    files = write_value(field, d, "field")
    back = read_value(files[0], type(field).type_name)
    assert same(back, field)
    assert (back.location, back.name) == (field.location, field.name)
    assert (back.mesh is None) == (field.mesh is None)
    header, arrays = to_wire(field)
    assert same(from_wire(header, arrays), field)


@settings(max_examples=25, deadline=None)
@given(meshes())
def test_mesh_wire_roundtrip(mesh):
    header, arrays = to_wire(mesh)
    back = from_wire(header, arrays)
    assert same(back, mesh) and dataclasses.asdict(back).keys() == dataclasses.asdict(mesh).keys()
