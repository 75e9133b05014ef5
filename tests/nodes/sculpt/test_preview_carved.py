"""The carved-clay picture of sculpt.simulate's deviation: its figures and its two views."""

import numpy as np
import pytest
import trimesh

from fabflow.nodes.sculpt.preview import carved_clay_png, carved_figures


def _slab():
    """A 100 x 100 x 20 mm slab on z = 0 in 2 mm triangles; the deviation (mm) rises
    linearly from -2 to +2 across the top (40 mm per m of x) and is +3 on every wall."""
    b = trimesh.creation.box(extents=[0.1, 0.1, 0.02])
    b.apply_translation([0, 0, 0.01])
    V, F = trimesh.remesh.subdivide_to_size(b.vertices, b.faces, 0.002)
    d = np.where(V[:, 2] > 0.02 - 1e-9, 40.0 * V[:, 0], 3.0)
    return np.asarray(V), np.asarray(F), d


def test_carved_figures_split_surface_blank_and_base():
    """The walls (all +3 mm: more than the 1 mm tolerance of clay left) are the blank; the
    base, facing down at the bottom, counts in neither; the surface is the top plus those of
    the top row of wall faces (sharing the top's edge, valued between the edge's and 3) within
    1 mm. Over the top alone the area-weighted RMS of a uniform ramp over [-2, 2] mm would be
    2 / sqrt(3) and half of it within +-1 mm: the row moves both by a few per cent."""
    V, F, d = _slab()
    f = carved_figures(V, F, d, 1.0)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area = 0.5 * np.linalg.norm(fn, axis=1)
    fd = d[F].mean(axis=1)
    top = fn[:, 2] > 0.5 * np.linalg.norm(fn, axis=1)
    side = np.abs(fn[:, 2]) < 1e-12
    row = side & (fd <= 1.0)                     # by construction: at the top's edge
    surf = top | row
    w = area[surf] / area[surf].sum()
    assert f["surface_rms"] == pytest.approx(np.sqrt(np.sum(w * fd[surf] ** 2)), rel=1e-9)
    assert f["surface_rms"] == pytest.approx(2 / np.sqrt(3), rel=0.1)
    assert f["surface_within"] == pytest.approx(np.sum(w[np.abs(fd[surf]) <= 1.0]), rel=1e-9)
    assert f["surface_within"] == pytest.approx(0.5, abs=0.05)
    assert f["surface_min"] == pytest.approx(-2.0, abs=0.05)
    assert f["surface_max"] <= 2.0 + 1e-9
    assert f["blank_median"] == pytest.approx(3.0)
    blank_area = area[side & ~row].sum()
    assert f["blank_area_share"] == pytest.approx(blank_area / (blank_area + area[surf].sum()))
    assert 0.3 < f["blank_area_share"] < 0.45    # walls 0.008 m^2 beside a 0.01 m^2 top
    assert f["pieces"] == 1
    s = trimesh.creation.icosphere(2, radius=0.002)   # a loose crumb beside the slab
    V2 = np.vstack([V, s.vertices + [0.08, 0, 0.01]])
    F2 = np.vstack([F, s.faces + len(V)])
    assert carved_figures(V2, F2, np.r_[d, np.zeros(len(s.vertices))], 1.0)["pieces"] == 2
    # sides that were cut (their deviation varies about 0): no blank, all surface
    d2 = np.where(V[:, 2] > 0.02 - 1e-9, 40.0 * V[:, 0], 0.5 * np.sin(200 * V[:, 2]))
    f2 = carved_figures(V, F, d2, 1.0)
    assert "blank_median" not in f2 and f2["surface_area_share"] == 1.0


def test_carved_clay_png_two_views(tmp_path):
    """The PNG: the clay view (left) is terracotta (red > green > blue, no deviation
    colours), the deviation view (right) shows both ends of the diverging scale and the
    grey of the uncarved walls."""
    from PIL import Image

    V, F, d = _slab()
    p = carved_clay_png(tmp_path / "c.png", V, F, d, 1.0, 3.0)
    im = np.asarray(Image.open(p).convert("RGB")).astype(int)
    assert im.shape == (720, 1400, 3)
    body = im[150:650]
    left, right = body[:, :600].reshape(-1, 3), body[:, 620:1230].reshape(-1, 3)
    r, g, b = left.T
    clay = (r > g + 15) & (g > b + 10)
    assert clay.sum() > 20000
    assert not ((b > r + 40) & (b > g)).any()          # no blue in the clay view
    r, g, b = right.T
    assert ((r > b + 60) & (r > g + 30)).sum() > 2000  # under-cut side
    assert ((b > r + 60) & (b > g)).sum() > 2000        # over-cut side
    grey = (np.abs(r - g) < 8) & (np.abs(g - b) < 8) & (r > 60) & (r < 200)
    assert grey.sum() > 2000                           # the uncarved walls
