"""The RobotSculptor II node wrappers: registration, and a small end-to-end run from tool poses
to a URScript program, a carved preview and a report."""

import numpy as np
import pytest
import trimesh

from fabflow.engine import NodeError
from fabflow.engine.registry import Registry
from fabflow.engine.types import write_value
from fabflow.nodes.sculpt import nodes as RN
from fabflow.nodes.types import Mesh

from ._sculpt_scenes import line_poses, slab

NAMES = {"sculpt.tool", "sculpt.robot", "sculpt.plan", "sculpt.simulate", "sculpt.urscript",
         "sculpt.report"}


def test_nodes_register_with_ports():
    reg = Registry()
    reg.add_module("fabflow.nodes.sculpt.nodes")
    assert NAMES <= set(reg.names())
    plan = reg.get("sculpt.plan")
    assert [p.name for p in plan.inputs] == ["robot", "poses", "target", "workpiece", "obstacles"]
    assert {o.name for o in plan.outputs} == {"trajectory", "report"}
    assert reg.get("sculpt.tool").param("profile").choices == ("rectangular", "triangular",
                                                               "semicircular")
    for n in NAMES:
        reg.get(n).catalogue()


def test_bad_inputs_give_node_errors():
    cell = RN.robot(RN.tool())
    tp = line_poses(slab(), n=5)
    bad = type(tp)(tp.positions, -tp.frames, tp.path_id, tp.patch_id, tp.target)
    with pytest.raises(NodeError, match="right-handed"):
        RN.plan(cell, bad)
    with pytest.raises(NodeError, match="target"):
        RN.plan(cell, type(tp)(tp.positions, tp.frames, tp.path_id, tp.patch_id))
    with pytest.raises(NodeError):
        RN.robot(RN.tool(), turntable_axis=[0, 0, 0])


def test_pipeline_poses_to_program_preview_report(tmp_path):
    tool = RN.tool(profile="semicircular", width=0.02, depth=0.01)
    cell = RN.robot(tool)
    target = slab(height=0.04)
    # stock 6 mm above the target: the cut removes material
    b = trimesh.creation.box(extents=[0.16, 0.16, 0.046])
    b.apply_translation([0, 0, 0.023])
    stock = Mesh(b.vertices, b.faces)
    tp = line_poses(target, n=10)
    out = RN.plan(cell, tp, target, stock, iters_stage2=4)
    assert out.report.passed and out.trajectory.safe.all()
    sim = RN.simulate(cell, out.trajectory, stock, target, voxel=0.002)
    f = sim.report.figures
    assert f["removed_volume"] > 0 and sim.carved.n_faces > 0
    assert np.isfinite(f["rms_carved_to_target"]) and 0 <= f["coverage"] <= 1
    prog = RN.urscript(out.trajectory, cell, stock, name="patch0")
    assert prog.programs[0].startswith("def patch0():")
    assert prog.verification["accepted"] == 1 and not prog.verification["refused"]
    with pytest.raises(NodeError, match="stock"):
        RN.urscript(out.trajectory, cell, name="patch0")
    rep = RN.report(cell, out.trajectory, out.report, sim.report, stock)
    assert rep.passed, rep.checks
    for k in ("trajectory_points", "min_clearance_per_pair", "min_joint_limit_margin",
              "coverage", "rms_carved_to_target", "time_total", "iterations"):
        assert k in rep.figures
    files = []
    for v, n in ((out.trajectory, "traj"), (sim.deviation, "dev"), (prog, "prog"), (rep, "rep")):
        files += write_value(v, tmp_path, n)
    assert any(p.suffix == ".png" for p in files) and any(p.suffix == ".script" for p in files)


@pytest.mark.slow
def test_plan_sequence_updates_workpiece():
    cell = RN.robot(RN.tool())
    target = slab(height=0.04)
    b = trimesh.creation.box(extents=[0.16, 0.16, 0.046])
    b.apply_translation([0, 0, 0.023])
    stock = Mesh(b.vertices, b.faces)
    p0 = line_poses(target, y=-0.01, n=8, path=0, patch=0)
    p1 = line_poses(target, y=0.01, n=8, path=1, patch=1)
    out = RN.plan_sequence(cell, [p0, p1], target, stock, iters_stage2=3)
    assert len(out.trajectories) == 2 and all(t.safe.all() for t in out.trajectories)
    assert out.workpiece.trimesh.volume < stock.trimesh.volume - 1e-7
