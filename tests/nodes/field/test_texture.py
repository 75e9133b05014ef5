"""field.texture: letters and images projected onto meshes as fields in [0, 1]."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imsave

from fabflow.engine import Context, NodeError
from fabflow.nodes.field import texture as tex
from fabflow.nodes.field.nodes import texture
from fabflow.nodes.mesh.primitives import bust, grid, relief
from fabflow.nodes.types import ScalarField


@pytest.fixture(scope="module")
def square():
    return grid(60)


def test_letter_I_is_a_vertical_band(square):
    f = texture(square, letter="I", axis="z", falloff=0.0)
    assert isinstance(f, ScalarField) and f.location == "vertex" and f.mesh is square
    x, y, v = square.vertices[:, 0], square.vertices[:, 1], f.values
    assert np.mean((v > 0.01) & (v < 0.99)) < 0.03  # hard edge: (almost) only 0 and 1
    on = v > 0.5
    # the band: a narrow range of x around the centre, covering most of the height
    assert np.all(np.abs(x[on] - 0.5) < 0.1)
    assert np.ptp(y[on]) > 0.6
    mid = (np.abs(y - 0.5) < 0.2)
    for xc in np.unique(x[mid]):
        col = v[mid & (x == xc)]
        assert np.allclose(col, col[0], atol=1e-6), "constant along the band"
    assert np.all(v[np.abs(x - 0.5) > 0.15] == 0)


def test_letters_differ_and_stay_in_unit_range(square):
    fs = {L: texture(square, letter=L, axis="z").values for L in "SIG"}
    for v in fs.values():
        assert v.min() >= 0 and v.max() <= 1 and v.max() > 0.99
        assert np.any((v > 0.01) & (v < 0.99)), "smooth falloff"
    assert np.abs(fs["S"] - fs["G"]).mean() > 0.05
    assert np.abs(fs["S"] - fs["I"]).mean() > 0.05


def test_letter_raster_holes_and_falloff():
    o = tex.letter_raster("O", resolution=128, falloff=0.0)
    h, w = o.shape
    assert o[h // 2, w // 2] == 0.0 and o.max() == 1.0  # the hole stays empty
    soft = tex.letter_raster("O", resolution=128, falloff=0.2)
    assert np.count_nonzero((soft > 0.05) & (soft < 0.95)) > \
        np.count_nonzero((o > 0.05) & (o < 0.95))
    with pytest.raises(ValueError):
        tex.letter_raster(" ")


def test_projection_frames():
    for axis in "xyz":
        u, v, n = tex.projection_frame(np.zeros((3, 3)), None, axis)
        assert np.allclose(np.cross(u, v), n)
    m = bust()
    u, v, n = tex.projection_frame(m.vertices, m.faces, "fit")
    assert np.allclose(np.cross(u, v), n) and abs(v[2]) > 0.9  # upright on a standing bust
    g = grid(10)
    u, v, n = tex.projection_frame(g.vertices, g.faces, "fit")
    assert np.allclose(n, [0, 0, 1])  # the side the faces look at
    flipped = tex.projection_frame(g.vertices, g.faces[:, ::-1], "fit")
    assert np.allclose(flipped[2], [0, 0, -1])
    r = relief()  # closed: seen from above (the default view's side)
    assert tex.projection_frame(r.vertices, r.faces, "fit")[2][2] > 0.99


def test_front_only_and_fit_plane_on_bust():
    m = bust()
    both = texture(m, letter="I", axis="y", falloff=0.0).values
    front = texture(m, letter="I", axis="y", falloff=0.0, front_only=True).values
    assert both.sum() > front.sum() > 0
    assert np.all(m.vertices[front > 0, 1] < 0.02)  # the face side (-y)
    fit = texture(m, letter="S").values
    assert 0 <= fit.min() and fit.max() <= 1 and fit.max() > 0.9


def test_image_file(tmp_path, square):
    img = np.tile(np.linspace(0, 1, 64), (32, 1))  # dark left, white right
    p = tmp_path / "ramp.png"
    imsave(p, img, cmap="gray", vmin=0, vmax=1)
    f = texture(square, image=str(p), axis="z", fit="stretch", scale=1.0, falloff=0.0)
    x, v = square.vertices[:, 0], f.values
    assert 0 <= v.min() and v.max() <= 1
    mid = np.abs(square.vertices[:, 1] - 0.5) < 0.3
    assert np.corrcoef(x[mid], v[mid])[0, 1] > 0.99
    assert v[x == 0].max() < 0.05 and v[x == 1].min() > 0.95
    inv = texture(square, image=str(p), axis="z", fit="stretch", scale=1.0, invert=True,
                  falloff=0.0)
    assert np.corrcoef(x[mid], inv.values[mid])[0, 1] < -0.99
    with pytest.raises(NodeError, match="no such image"):
        texture(square, image=str(tmp_path / "missing.png"))
    with pytest.raises(NodeError, match="outside the folders"):
        texture(square, image=str(p), ctx=Context(allowed_roots=(str(tmp_path / "x"),)))


def test_picture_missing_the_mesh_warns(square):
    ctx = Context()
    f = texture(square, letter="I", axis="z", center=[5.0, 5.0], ctx=ctx)
    assert f.values.max() == 0 and ctx.warnings
