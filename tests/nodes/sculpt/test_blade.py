"""Blade choice (bottom / side / auto) and the planner's fallbacks before refusing a path."""

import numpy as np
import pytest

from fabflow.nodes.sculpt import frames as fk
from fabflow.nodes.sculpt import plan as P
from fabflow.nodes.sculpt.robot import make_robot
from fabflow.nodes.sculpt.tool import make_loop_tool, profile_curve
from fabflow.nodes.sculpt.types import ToolPoses

from ._sculpt_scenes import concat, line_poses, slab


def _random_frames(k, seed=0):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    f = np.cross(n, rng.normal(size=(k, 3)))
    f /= np.linalg.norm(f, axis=1, keepdims=True)
    return rng.normal(size=(k, 3)), np.stack([n, f, np.cross(n, f)], axis=2)


@pytest.mark.parametrize("deg", [0.0, 30.0, 60.0, -60.0, 90.0])
def test_side_blade_semicircle_touches_the_surface_closed_form(deg):
    """Semicircular loop of radius r = depth = width/2 turned by b about facing: the support
    point is (r (1 - cos b), 0, -r sin b); the loop's centre sits r above the surface point
    along its normal, the facing is kept, the frame stays a rotation."""
    r = 0.01
    prof = profile_curve("semicircular", 2 * r, r, n=2001)
    b = np.deg2rad(deg)
    c = fk.blade_contact(prof, b)
    assert np.allclose(c, [r * (1 - np.cos(b)), 0, -r * np.sin(b)], atol=2e-5)
    P0, F = _random_frames(7)
    Pt, T = fk.blade_poses(P0, F, prof, b)
    assert np.allclose(np.einsum("nab,nac->nbc", T, T), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(T), 1.0)
    assert np.allclose(T[:, :, 1], F[:, :, 1])  # facing (cut direction) unchanged
    centre = Pt + np.einsum("nab,b->na", T, [r, 0, 0])
    assert np.allclose(centre, P0 + r * F[:, :, 0], atol=2e-5)
    # the handle leans by b from the normal
    assert np.allclose(np.einsum("na,na->n", T[:, :, 0], F[:, :, 0]), np.cos(b))
    # every profile point stays on or above the tangent plane (nothing gouges)
    prof_w = Pt[:, None] + np.einsum("nab,kb->nka", T, prof)
    h = np.einsum("nka,na->nk", prof_w - P0[:, None], F[:, :, 0])
    assert h.min() > -1e-5


def _tube(radius, height, inner, n=2000):
    """Points of a vertical tube wall and surface poses on it (normals inward for the inside
    of a ring, outward for its outside), facing along the wall's circumference."""
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    z = np.linspace(0, height, 10)
    T, Z = np.meshgrid(t, z)
    pts = np.stack([radius * np.cos(T).ravel(), radius * np.sin(T).ravel(), Z.ravel()], 1)
    a = np.linspace(0, np.pi / 2, 12)
    pos = np.stack([radius * np.cos(a), radius * np.sin(a), np.full_like(a, height / 2)], 1)
    out = np.stack([np.cos(a), np.sin(a), 0 * a], 1)
    nrm = -out if inner else out
    fac = np.stack([-np.sin(a), np.cos(a), 0 * a], 1)
    F = np.stack([nrm, fac, np.cross(nrm, fac)], axis=2)
    return pts, pos, F


def test_auto_blade_side_inside_a_ring_bottom_outside():
    prof = profile_curve("semicircular", 0.02, 0.01)
    pts, pos, F = _tube(0.08, 0.05, inner=True)
    ch = fk.choose_blade(pos, F, prof, np.deg2rad(60), pts, floor_z=0.0)
    # bottom blade: the handle crosses the ring's hole and hits the far wall (0.16 m away)
    assert ch["clear_fraction"]["bottom"] == 0.0
    assert ch["blade"] == "side" and ch["angle"] != 0
    _, T = fk.blade_poses(pos, F, prof, ch["angle"])
    assert T[:, 2, 0].min() > 0.8  # the chosen side leans the handle up, out of the ring
    pts, pos, F = _tube(0.08, 0.05, inner=False)
    ch = fk.choose_blade(pos, F, prof, np.deg2rad(60), pts, floor_z=0.0)
    assert ch["blade"] == "bottom" and ch["clear_fraction"]["bottom"] == 1.0


def _side_and_unreachable():
    rb = make_robot(make_loop_tool("semicircular", 0.02, 0.01))
    target = slab()
    tp = concat(line_poses(target, n=10, path=0), line_poses(target, x0=1.5, x1=1.6, n=5, path=1))
    tp = ToolPoses(tp.positions, tp.frames, tp.path_id, tp.patch_id, target, {"blade_angle": 60.0})
    return rb, target, tp


def _check_side_plan(rb, rs, refused):
    assert refused == {1: "unreachable"}
    res = P.merge_results(rs)
    assert res.trajectory.safe.all() and res.report["blade"] == "side"
    assert set(np.unique(res.trajectory.path_id)) == {-1, 0}
    cut = res.trajectory.labels == 2
    xT = rb.kin(res.trajectory.q[cut, :6]).tool[:, :3, 0]
    tilt = np.degrees(np.arccos(np.clip(xT[:, 2], -1, 1)))  # slab normal = +z
    assert np.all(np.abs(tilt - 60.0) < 8.0), tilt


def test_side_blade_plan_and_fallbacks_refuse_what_they_cannot_reach():
    """A short cut on a slab with the side blade (the planned handle leans ~60 degrees from
    the normal) and a path out of reach: the planner tries the fallbacks in order on it and
    refuses it with its reason; the planned rest is safe (fixed turntable: small and fast)."""
    rb, target, tp = _side_and_unreachable()
    st = P.PlanSettings(iters_stage1=10, iters_stage2=4, turntable="fixed")
    rs, log, refused = P.plan_patch(rb, tp, target, settings=st,
                                    fallbacks=("reorient", "blade", "split"))
    assert [e["fallback"] for e in log] == [
        "none", "path 1 alone", "path 1 alone, reorient +15 deg",
        "path 1 alone, reorient -15 deg", "path 1 alone, bottom blade",
        "path 1 in halves (1, 2)"]
    _check_side_plan(rb, rs, refused)


@pytest.mark.slow
def test_all_fallbacks_in_order_with_the_turntable_search():
    rb, target, tp = _side_and_unreachable()
    st = P.PlanSettings(iters_stage1=10, iters_stage2=4)
    rs, log, refused = P.plan_patch(rb, tp, target, settings=st)
    assert [e["fallback"] for e in log] == [
        "none", "path 1 alone", "path 1 alone, turntable 180", "path 1 alone, reorient +15 deg",
        "path 1 alone, reorient -15 deg", "path 1 alone, bottom blade",
        "path 1 in halves (1, 2)"]
    _check_side_plan(rb, rs, refused)
