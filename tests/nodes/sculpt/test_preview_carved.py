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


def test_carved_figures_split_top_walls_and_base():
    """Top: area-weighted RMS of a uniform ramp over [-2, 2] mm is 2 / sqrt(3), half of it
    within +-1 mm; the walls' median is their +3 mm (the top row of wall faces, which shares
    the top's edge, is a tenth of them); the base, facing down, counts in neither: the top is
    0.01 m^2 of 0.018 m^2 of top and walls."""
    V, F, d = _slab()
    f = carved_figures(V, F, d, 1.0)
    assert f["top_rms"] == pytest.approx(2 / np.sqrt(3), rel=0.01)
    assert f["top_within"] == pytest.approx(0.5, abs=0.03)
    assert f["top_min"] == pytest.approx(-2.0, abs=0.05)
    assert f["top_max"] == pytest.approx(2.0, abs=0.05)
    assert f["walls_median"] == pytest.approx(3.0)
    assert f["top_area_share"] == pytest.approx(0.01 / 0.018, rel=1e-6)
    assert f["walls_area_share"] == pytest.approx(0.008 / 0.018, rel=1e-6)
    assert f["pieces"] == 1
    s = trimesh.creation.icosphere(2, radius=0.002)   # a loose crumb beside the slab
    V2 = np.vstack([V, s.vertices + [0.08, 0, 0.01]])
    F2 = np.vstack([F, s.faces + len(V)])
    assert carved_figures(V2, F2, np.r_[d, np.zeros(len(s.vertices))], 1.0)["pieces"] == 2
    # a steeper limit: walls still walls; every face within 89 deg of up but the base
    assert carved_figures(V, F, d, 1.0, max_tilt=89.0)["walls_median"] == 3.0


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
