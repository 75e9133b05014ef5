"""The RobotSculptor example graphs end to end: toolpaths -> plan (sequence) -> URScript program,
carved preview and per-patch reports. A small real version of the relief graph (the eye patch
only, every second sample, coarse voxels) is a regular test; the full-size runs (relief
default, bust, the scanned Nefertiti) are @pytest.mark.slow."""

from pathlib import Path

import numpy as np
import pytest

from fabflow.engine.graph import load_graph
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine
from fabflow.engine.types import write_value

REPO = Path(__file__).resolve().parents[3]
NEFERTITI = REPO.parent / "shared" / "data" / "meshes" / "nefertiti.obj"
MODULES = ("fabflow.nodes.mesh.nodes", "fabflow.nodes.field.nodes", "fabflow.nodes.sculpt.nodes")
COLLISION_CHECKS = ("self_clearance", "obstacle_clearance", "arm_workpiece_clearance",
                    "joint_limits", "all_samples_safe")


def _run(graph, inputs=None):
    reg = Registry()
    for m in MODULES:
        reg.add_module(m)
    res = Engine(reg).run(load_graph(str(REPO / "graphs" / graph), reg), inputs=inputs,
                          executor="serial")
    bad = {k: s.error for k, s in res.status.items() if s.state == "failed"}
    assert res.ok, bad
    return res.outputs


def _planned_safe(tr) -> bool:
    """Every sample the planner made is safe; the samples sculpt.densify inserted between
    them (attrs 'densified', safe False) are verified by the export like every other."""
    ins = np.asarray(tr.attrs.get("densified", np.zeros(len(tr), bool)), bool)
    return bool(tr.safe[~ins].all())


def _check_program(progs):
    assert progs.programs
    for text in progs.programs:
        lines = text.splitlines()
        assert lines[0].startswith("def ") and lines[0].endswith("():")
        assert lines[-1] == "end"
        body = lines[1:-1]
        assert body and all(ln.startswith((" ", "\t")) or not ln.strip() for ln in body)
        assert any("movej(" in ln for ln in body)


def _check_reports(reports, sim, planned):
    """Every patch's report: the safety checks pass; a patch the planner refused (no safe
    toolpath) cut nothing and names its reasons; every other one carved its region."""
    assert len(reports) == planned
    for rep in reports:
        f = rep.figures
        for c in COLLISION_CHECKS:
            assert rep.checks[c]["passed"], (c, rep.checks[c])
        if f["cut_points"] == 0:  # refused whole: at rest, every path with its reason
            ref = rep.checks["no_refused_paths"]
            assert not ref["passed"] and ref["paths"], rep.checks
            assert all(isinstance(v, str) and v for v in ref["paths"].values())
            continue
        assert f["min_joint_limit_margin"] > 0
        assert f["min_obstacle_clearance"] >= 0.01 - 1e-3
        assert min(f["min_clearance_per_pair"].values()) >= 0.005 - 1e-3
        assert f["trajectory_points"] > 0 and f["cut_points"] > 0
        assert f["time_total"] > 0 and f["iterations"] > 0
        for k in ("coverage", "rms_carved_to_target", "rms_target_to_carved",
                  "hausdorff_carved_to_target", "hausdorff_target_to_carved",
                  "model_coverage", "model_rms_carved_to_target", "model_hausdorff"):
            assert np.isfinite(f[k]), k
        assert 0.5 < f["coverage"] <= 1  # within the patch's cut region
        assert f["rms_carved_to_target"] < 0.005 and f["rms_target_to_carved"] < 0.005
    s = sim.figures
    assert s["removed_volume"] > 0


def _check_eye(eye, drawn_collide: bool = True):
    f = eye.figures
    # the toolpaths as drawn: the tool handle, tilted along the normals of the eye hollow's
    # walls, enters the box blank (drawn_collide; the offset blank keeps 3 mm off the walls);
    # the planned trajectory keeps the planner's margins
    if drawn_collide:
        assert eye.checks["initial_collides"]["passed"], f
        assert f["initial_colliding_samples"] > 0
        assert f["initial_min_tool_workpiece_clearance"] < f["tool_margin"] - 1e-3
    assert eye.checks["planned_collision_free"]["passed"], f
    assert f["planned_colliding_samples"] == 0
    assert f["planned_min_tool_workpiece_clearance"] >= f["tool_margin"] - 1e-3
    assert f["planned_min_joint_limit_margin"] > 0


def test_relief_graph_small_plan_program_preview_report(tmp_path):
    # the box blank: the eye check shows the drawn paths entering it (the offset blank that
    # stock_shape auto gives the relief keeps 3 mm off the hollow's walls: they clear it)
    out = _run("sculpt_relief.yaml", inputs={"plan_patches": [5], "plan_stride": 2,
                                             "sim_voxel": 0.002, "stock_shape": "box"})
    tr = out["trajectory"]
    assert len(tr) > 0 and _planned_safe(tr)
    assert set(np.unique(tr.labels)) == {0, 1, 2}
    _check_program(out["program"])
    _check_reports(out["report"], out["simulate_report"], 1)
    assert out["report"][0].figures["patch"] == 5
    _check_eye(out["eye_check"])
    # the carved preview and the program files are written
    files = write_value(out["deviation"], tmp_path, "deviation")
    assert {p.suffix for p in files} == {".npz", ".png", ".ply"}  # picture, coloured PLY
    files += write_value(out["program"], tmp_path, "program")
    assert any(p.suffix == ".script" for p in files)
    # the stock is a closed blank around the target
    st, tg = out["stock"], out["target"]
    assert st.trimesh.is_watertight
    assert np.all(st.vertices.max(0) >= tg.vertices.max(0) - 1e-9)


def _planned(out) -> int:
    """Patches with cuts in the exported program."""
    return sum(int(r.figures["cut_points"] > 0) for r in out["report"])


@pytest.mark.slow
@pytest.mark.timeout(3600)  # about 9 min on a quiet 2-core machine, > 30 min under load
def test_relief_graph_default():
    out = _run("sculpt_relief.yaml")
    assert _planned_safe(out["trajectory"])
    _check_program(out["program"])
    _check_reports(out["report"], out["simulate_report"], 6)
    assert _planned(out) == 6
    _check_eye(out["eye_check"], drawn_collide=False)  # the default blank: offset
    f = out["patch_deviation"][0].figures  # the whole model over its carvable surface
    assert 0 < f["carvable_coverage_1mm"] <= f["carvable_coverage_2mm"] <= 1
    assert np.isfinite(f["carvable_rms"])


@pytest.mark.slow
@pytest.mark.timeout(5400)
def test_bust_graph_default():
    out = _run("sculpt_bust.yaml")
    assert _planned_safe(out["trajectory"])
    _check_program(out["program"])
    # every patch, in the planner's order (top down, then least turntable travel)
    assert [int(r.figures["patch"]) for r in out["report"]] == [3, 2, 1, 0, 6, 5, 4, 7]
    _check_reports(out["report"], out["simulate_report"], 8)
    assert _planned(out) == 8


@pytest.mark.slow
@pytest.mark.timeout(3600)  # 4.4 min at a load average of 3-5 on the 2-core machine
@pytest.mark.skipif(not NEFERTITI.exists(), reason="../shared/data/meshes is absent")
def test_bust_graph_on_the_scanned_nefertiti():
    """The scan end to end on its crown (where the unsafe transitions were: cut moves between
    thinned samples whose tool frames turned up to 112 deg, fixed by sculpt.select max_turn):
    strokes snapped onto it, toolpaths, the plan with every toolpath in it, a verified
    program and the carved preview."""
    import open3d as o3d

    from fabflow.nodes.mesh.nodes import load
    from fabflow.nodes.types import Mesh

    full = load(path=str(NEFERTITI))
    om = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(full.vertices),
                                   o3d.utility.Vector3iVector(full.faces))
    om = om.simplify_quadric_decimation(12000)
    mesh = Mesh(np.asarray(om.vertices), np.asarray(om.triangles), name="nefertiti")
    out = _run("sculpt_bust.yaml", inputs={"surface": mesh, "unit_scale": 0.0007,
                                           "recenter": True, "snap": "radial",
                                           "plan_patches": [3]})
    assert _planned_safe(out["trajectory"])
    _check_program(out["program"])
    _check_reports(out["report"], out["simulate_report"], 1)
    assert _planned(out) == 1
    assert out["plan_reports"][0].checks["no_refused_paths"]["passed"]


def _turn_deg(F):
    c = (np.einsum("nij,nij->n", F[1:], F[:-1]) - 1) / 2
    return np.rad2deg(np.arccos(np.clip(c, -1, 1)))


def test_select_keeps_samples_where_the_tool_frame_turns_quickly():
    """A straight toolpath whose tool frame turns about the normal by 2 deg per sample, then
    by 30 deg per sample over four samples: thinned to every 6th sample the frames between
    kept samples turn up to 120 deg (max_turn 0, the plain stride); with the default 45 deg
    the quick turn keeps a sample on every step it needs (at most 45 deg apart where the
    input's neighbours allow), and the slow part keeps the stride."""
    from fabflow.nodes.sculpt.nodes import select
    from fabflow.nodes.sculpt.types import ToolPoses

    ang = np.deg2rad(np.concatenate([np.arange(20) * 2.0, 38 + 30.0 * np.arange(1, 5),
                                     158 + 2.0 * np.arange(1, 21)]))
    n = len(ang)
    c, s = np.cos(ang), np.sin(ang)
    F = np.zeros((n, 3, 3))  # rows: normal z, facing and the third axis turning about it
    F[:, 0, 2] = 1.0
    F[:, 1, 0], F[:, 1, 1] = c, s
    F[:, 2, 0], F[:, 2, 1] = -s, c
    P = np.column_stack([np.linspace(0, 0.2, n), np.zeros(n), np.zeros(n)])
    tp = ToolPoses(P, F, np.zeros(n, int), np.zeros(n, int))
    plain = select([tp], stride=6, max_turn=0.0)[0]
    assert len(plain) == len(range(0, n, 6)) + 1 and _turn_deg(plain.frames).max() > 100
    out = select([tp], stride=6)[0]
    kept = np.flatnonzero(np.isin(np.arange(n), np.searchsorted(P[:, 0], out.positions[:, 0])))
    assert kept[0] == 0 and kept[-1] == n - 1
    assert _turn_deg(out.frames).max() <= 45 + 1e-9
    assert np.diff(kept).max() == 6 and len(out) < n / 2  # still thinned where it is slow
