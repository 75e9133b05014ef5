"""Whole-model planning rules: the planner's patch order ("auto"), unsafe free transitions
charged to the toolpath they serve, a patch refused as the robot would leave it (at rest), and
the self-collision penalty's planning slack."""

import types

import numpy as np
import pytest

from fabflow.engine.node import NodeError
from fabflow.nodes.sculpt import plan as P
from fabflow.nodes.sculpt.nodes import select
from fabflow.nodes.sculpt.types import ToolPoses, Trajectory


def _patch(centre, pid, n=4):
    c = np.asarray(centre, float)
    pos = c[None] + np.linspace(-0.002, 0.002, n)[:, None] * np.array([1.0, 0, 0])
    F = np.repeat(np.eye(3)[None], n, 0)
    return ToolPoses(pos, F, np.zeros(n, int), np.full(n, pid))


def test_auto_order_is_top_down_then_least_turntable_travel():
    # heights: a crown at 0.22; four patches around the axis at ~0.17 (one band); a patch on
    # the axis in that band; a neck at 0.07
    az = np.deg2rad([0.0, 170.0, 20.0, -100.0])
    ring = [_patch([0.05 * np.cos(a), 0.05 * np.sin(a), 0.17 + 0.001 * k], k + 1)
            for k, a in enumerate(az)]
    patches = [_patch([0.0, 0.0, 0.07], 0), *ring, _patch([0.0, 0.0, 0.22], 5),
               _patch([0.001, 0.0, 0.172], 6)]
    order = P.order_patches(patches)
    assert sorted(order) == list(range(len(patches)))
    assert order[0] == 5  # the crown first
    assert order[-1] == 0  # the neck last
    band = order[1:-1]
    assert band[0] == 6  # on the axis: no turntable travel, first of its band
    # then the highest of the ring (azimuth -100 deg, z 0.173), then always the nearest
    # azimuth, the short way round: -100 -> 170 (90 deg) -> 20 (150) -> 0 (20)
    assert band[1:] == [4, 2, 3, 1]


def test_select_auto_and_explicit_orders():
    patches = [_patch([0.0, 0.0, 0.05], 0), _patch([0.0, 0.0, 0.2], 1),
               _patch([0.03, 0.0, 0.12], 2)]
    got = select(patches, patches="auto")
    assert [int(tp.patch_id[0]) for tp in got] == [1, 2, 0]
    got = select(patches, patches=[2, 0])  # the designer's list still works, as given
    assert [int(tp.patch_id[0]) for tp in got] == [2, 0]
    with pytest.raises(NodeError, match="auto"):
        select(patches, patches="top-down")
    with pytest.raises(NodeError, match="out of range"):
        select(patches, patches=[3])


def test_unsafe_free_samples_belong_to_the_path_they_lead_into():
    #            rest  free  path 4      free  path 7   free  rest
    pid = np.array([-1, -1, 4, 4, 4, -1, -1, 7, 7, -1, -1])
    assert P.transition_paths(pid, [1]) == [4]
    assert P.transition_paths(pid, [5, 6]) == [7]
    assert P.transition_paths(pid, [9, 10]) == [7]  # the way back to rest: the last path
    assert P.transition_paths(pid, [0, 6, 10]) == [4, 7]
    assert P.transition_paths(np.full(3, -1), [1]) == []
    # and _failed_paths sends such a path to the fallbacks
    safe = np.ones(len(pid), bool)
    safe[6] = False
    tr = Trajectory(np.zeros((len(pid), 7)), np.where(pid < 0, 0, 2), pid,
                    np.arange(len(pid), dtype=float), safe, {})
    res = types.SimpleNamespace(trajectory=tr, report={"unreachable": {}, "excluded": {}})
    assert P._failed_paths(res) == [7]


def test_a_refused_patch_leaves_the_robot_at_rest():
    n = 9
    q = np.random.default_rng(0).normal(size=(n, 7))
    pid = np.array([-1, -1, 2, 2, 2, -1, -1, -1, -1])
    safe = np.ones(n, bool)
    safe[6] = False
    tr = Trajectory(q, np.where(pid < 0, 0, 2), pid, np.arange(n, dtype=float), safe,
                    {"patch": 3, "excluded_paths": [5]})
    fin = {"ok": safe.copy(), "self": np.linspace(-0.01, 0.02, n)}
    res = P.PlanResult(tr, {"unsafe_samples": [6], "samples": n, "cut_samples": 3}, {}, fin,
                       None, q[:, :6])
    out = P.refused_result(res, {2: "the free move into it collides"})
    t = out.trajectory
    assert len(t) == 1 and t.safe.all() and (t.labels == 0).all() and (t.path_id == -1).all()
    np.testing.assert_array_equal(t.q[0], q[0])  # the start (rest) pose, nothing cut
    assert t.attrs["excluded_paths"] == [2, 5] and t.attrs["refused_patch"]
    assert out.report["unsafe_samples"] == [] and out.report["refused_unsafe_samples"] == [6]
    assert out.report["cut_samples"] == 0 and len(out.final_check["self"]) == 1


def test_self_collision_penalty_aims_plan_slack_above_self_margin():
    st = P.PlanSettings()
    rb = types.SimpleNamespace(pairs=np.array([[0, 1]]), spheres_r=np.array([0.01, 0.01]))
    for gap, active in ((st.self_margin + 0.5 * st.plan_slack, True),
                        (st.self_margin + 1.5 * st.plan_slack, False)):
        Ps = np.array([[[0.0, 0, 0], [0.02 + gap, 0, 0]]])
        for detail in (True, False):
            blocks, dd = P._self_block(rb, st, Ps, None, 1.0, detail)
            r = sum(float(b.r @ b.r) for b in blocks)
            want = (st.self_margin + st.plan_slack - gap) ** 2 if active else 0.0
            assert r == pytest.approx(want, rel=1e-9, abs=1e-15), (gap, detail)
            if detail:  # the check's clearance is the distance itself
                assert dd[0, 0] == pytest.approx(gap)


def test_carvable_figures_count_only_the_surface_the_patches_cover():
    from fabflow.nodes.sculpt.simulate import carvable_figures

    # target samples on a line x in [0, 1): the patch's poses cover x < 0.5 (radius 0.05)
    ts = np.column_stack([np.linspace(0, 1, 1000, endpoint=False), np.zeros((1000, 2))])
    d_tc = np.where(ts[:, 0] < 0.25, 0.0005, 0.0015)  # 1 mm: only x < 0.25; 2 mm: all
    d_tc[ts[:, 0] >= 0.6] = 0.01  # uncarved, but outside every patch: not carvable
    cs = ts.copy()
    d_ct = np.where(ts[:, 0] < 0.25, -0.0005, 0.0015)
    poses = [np.column_stack([np.linspace(0, 0.45, 10), np.zeros((10, 2))])]
    f = carvable_figures(cs, ts, d_ct, d_tc, poses, [0.05])
    inside = ts[:, 0] <= 0.5
    assert f["carvable_target_samples"] == inside.sum()
    assert f["carvable_coverage_1mm"] == pytest.approx(250 / inside.sum())
    assert f["carvable_coverage_2mm"] == 1.0
    want = np.sqrt(np.mean(d_ct[inside] ** 2))
    assert f["carvable_rms"] == pytest.approx(want)
    assert f["carvable_undercut_share"] == pytest.approx(np.mean(d_ct[inside] > 0.001))


def _stand_in(monkeypatch, unsafe):
    """Replace the planner by a stand-in: ``unsafe(pids, settings)`` gives the paths a plan of
    ``pids`` leaves unsafe (two cut samples per path between rest samples). Returns the list
    of calls (pids, turntable angle, tilt)."""
    calls = []

    def fake_plan(robot, poses, target, workpiece=None, settings=None, extra_obstacles=None,
                  obstacles=None, ctx=None):
        pids = sorted({int(p) for p in poses.path_id})
        calls.append((pids, float(settings.turntable_angle), float(settings.tilt)))
        bad = set(unsafe(pids, settings)) & set(pids)
        pid = np.array([-1] + [p for p in pids for _ in range(2)] + [-1])
        safe = ~np.isin(pid, sorted(bad))
        tr = Trajectory(np.zeros((len(pid), 7)), np.where(pid < 0, 0, 2), pid,
                        np.arange(len(pid), dtype=float), safe, {})
        return types.SimpleNamespace(trajectory=tr, report={"unreachable": {}, "excluded": {}})

    monkeypatch.setattr(P, "plan", fake_plan)
    return calls


def _poses(n_paths, per_path=2):
    n = n_paths * per_path
    return ToolPoses(np.zeros((n, 3)), np.repeat(np.eye(3)[None], n, 0),
                     np.repeat(np.arange(n_paths), per_path), np.zeros(n, int))


def test_failing_paths_are_planned_alone_before_any_whole_group_attempt(monkeypatch):
    """Paths 1 and 2 are unsafe in any plan with other paths and safe alone (as a free move in
    among the others that fails, from rest it does not): the per-path fallback recovers both in
    one attempt each and no whole-group attempt is made (the former order tried the turntable,
    +-15 degrees and the other blade on [1, 2] first: four whole-group plans, each unsafe)."""
    calls = _stand_in(monkeypatch, lambda pids, st: {1, 2} if len(pids) > 1 else set())
    rs, log, refused = P.plan_patch(None, _poses(4), None, settings=P.PlanSettings())
    assert [e["fallback"] for e in log] == ["none", "path 1 alone", "path 2 alone"]
    assert [e["recovered"] for e in log[1:]] == [[1], [2]]
    assert not refused
    # the first plan, its re-plan without [1, 2], then only single-path plans
    assert [c[0] for c in calls] == [[0, 1, 2, 3], [0, 3], [1], [2]]
    assert [sorted({int(p) for p in r.trajectory.path_id if p >= 0}) for r in rs] == \
        [[0, 3], [1], [2]]


def test_the_per_path_rungs_come_before_halves_and_the_group(monkeypatch):
    """Path 1 is safe only re-oriented by -15 degrees, paths 2 and 3 only together with the
    turntable from the other side: each rung is tried on every path still failing before the
    next rung, then the halves, and the group attempt comes last, for the two still missing."""
    tol = np.deg2rad(15.0)

    def unsafe(pids, st):
        bad = {p for p in pids if p > 0}
        if st.tilt < P.PlanSettings().tilt - 0.5 * tol:
            bad.discard(1)
        if st.turntable_angle != 0.0 and {2, 3} <= set(pids):
            bad -= {2, 3}
        return bad

    _stand_in(monkeypatch, unsafe)
    rs, log, refused = P.plan_patch(None, _poses(4, per_path=4), None,
                                    settings=P.PlanSettings())
    names = [e["fallback"] for e in log]
    assert names[:5] == ["none", "path 1 alone", "path 2 alone", "path 3 alone",
                         "path 1 alone, turntable 180"]
    assert "path 1 alone, reorient -15 deg" in names
    assert "path 1 alone, side blade" not in names  # recovered by the rung before
    assert names[-3:] == ["path 2 in halves (2, 4)", "path 3 in halves (3, 4)",
                          "turntable 180: paths [2, 3] together"]
    # rungs: alone 3, turntable 3, +15 3, -15 3 (path 1 recovered), blade 2, halves 2, group 1
    assert len(names) == 1 + 3 + 3 + 3 + 3 + 2 + 2 + 1
    assert log[-1]["fallback"] == "turntable 180: paths [2, 3] together"
    assert log[-1]["recovered"] == [2, 3]
    assert not refused


def test_the_fallback_budget_bounds_the_attempts_and_the_refusals_say_so(monkeypatch):
    """Five paths never safe: at most max_attempts attempts after the first plan, and each
    refused path's reason names the spent budget."""
    calls = _stand_in(monkeypatch, lambda pids, st: set(range(1, 6)))
    rs, log, refused = P.plan_patch(None, _poses(6), None, settings=P.PlanSettings(),
                                    max_attempts=7)
    assert len(log) - 1 == 7
    assert len(calls) == 2 + 7  # first plan, its re-plan without the failing paths, 7 attempts
    assert sorted(refused) == [1, 2, 3, 4, 5]
    assert all("budget (7 attempts) was spent" in v for v in refused.values())
    # without a budget every rung is tried: alone, turntable, +-15 degrees, blade (no halves:
    # two poses per path), then the four group attempts
    calls.clear()
    rs, log, refused = P.plan_patch(None, _poses(6), None, settings=P.PlanSettings(),
                                    max_attempts=1000)
    assert len(log) - 1 == 5 * 5 + 4
    assert not any("budget" in v for v in refused.values())


def test_a_fallback_keeps_the_paths_it_made_safe(monkeypatch):
    """A fallback attempt whose plan leaves one of its paths unsafe is planned once more with
    the paths it did make safe, and those are recovered by that fallback (not dropped with the
    failing path). A stand-in planner: path 2 is never safe; planned in halves (2, 3), its
    second half (3) is."""
    calls = _stand_in(monkeypatch, lambda pids, st: {2})
    rs, log, refused = P.plan_patch(None, _poses(3, per_path=4), None,
                                    settings=P.PlanSettings())
    by = {e["fallback"]: e for e in log}
    assert by["none"]["failed"] == [2]
    assert by["path 2 in halves (2, 3)"]["recovered"] == [3]
    assert by["path 2 in halves (2, 3)"]["failed"] == [2]
    # the halves attempt planned [2, 3], then [3] alone with the same settings
    assert ([2, 3], 0.0, P.PlanSettings().tilt) in calls and \
        ([3], 0.0, P.PlanSettings().tilt) in calls
    assert list(refused) == [2] and "second half" in refused[2]
    assert [sorted({int(p) for p in r.trajectory.path_id if p >= 0}) for r in rs] == \
        [[0, 1], [3]]
    assert all(r.trajectory.safe.all() for r in rs)


def test_the_fallback_time_budget_stops_the_attempts_and_the_refusals_say_so(monkeypatch):
    """Five paths never safe, every plan 10 s on a stand-in clock, a 25 s time budget: the
    attempts started at 0, 10 and 20 s of fallbacks run, none after, and each refused path's
    reason names the time budget (not the attempts budget, which is far from spent)."""
    clock = [0.0]

    def unsafe(pids, st):
        clock[0] += 10.0
        return set(range(1, 6))

    calls = _stand_in(monkeypatch, unsafe)
    monkeypatch.setattr(P, "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))
    rs, log, refused = P.plan_patch(None, _poses(6), None, settings=P.PlanSettings(),
                                    max_attempts=1000, max_time=25.0)
    assert len(log) - 1 == 3 and len(calls) == 2 + 3
    assert [e["seconds"] for e in log[1:]] == [10.0, 10.0, 10.0]
    assert sorted(refused) == [1, 2, 3, 4, 5]
    assert all("fallback time budget (25 s; 30 s of fallbacks) was spent" in v
               for v in refused.values()), refused
    assert not any("attempts) was spent" in v for v in refused.values())
    # the first plan's safe re-plan (paths 0) is kept
    assert [sorted({int(p) for p in r.trajectory.path_id if p >= 0}) for r in rs] == [[0]]
    # max_time 0: no time budget, every rung tried (as without one)
    clock[0] = 0.0
    calls.clear()
    rs, log, refused = P.plan_patch(None, _poses(6), None, settings=P.PlanSettings(),
                                    max_attempts=1000, max_time=0.0)
    assert len(log) - 1 == 5 * 5 + 4
    assert not any("budget" in v for v in refused.values())
