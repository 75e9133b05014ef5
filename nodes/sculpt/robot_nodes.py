"""Node wrappers of the RobotSculptor II side: tool, robot cell, planner, preview, URScript,
report (entry point ``robot = "fabflow.nodes.sculpt.robot_nodes"``)."""

from __future__ import annotations

import dataclasses
from typing import Annotated, Literal

import numpy as np

from fabflow.engine import Context, NodeError, Range, Report, node
from fabflow.nodes.types import Mesh, ScalarField

from .types import LoopTool, RobotCell, ToolPoses, Trajectory, URScriptPrograms

LINK_NAMES = ("base", "shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3", "tool")


@node("sculpt.tool", version=1)
def tool(*, profile: Literal["rectangular", "triangular", "semicircular"] = "semicircular",
         width: Annotated[float, Range(0.002, 0.2)] = 0.02,
         depth: Annotated[float, Range(0.001, 0.1)] = 0.01,
         wire_diameter: Annotated[float, Range(0.0002, 0.005)] = 0.001,
         handle_size: Annotated[float, Range(0.002, 0.05)] = 0.010,
         handle_length: Annotated[float, Range(0.02, 0.5)] = 0.12,
         mount_angle: Annotated[float, Range(-180.0, 180.0)] = 0.0,
         ctx: Context = None) -> LoopTool:
    """The wire loop tool: planar loop (profile, width, depth; 1 mm steel wire) on a square
    handle, as sample points (loop polygon, cutting profile, handle) and a picture mesh.

    mount_angle: rotation of the tool about the flange axis, degrees
    """
    from .tool import make_loop_tool

    return make_loop_tool(profile, width, depth, wire_diameter, handle_size, handle_length,
                          mount_angle=np.deg2rad(mount_angle))


@node("sculpt.robot", version=1)
def robot(tool: LoopTool = None, *, turntable_center: list = None,
          turntable_axis: list = None,
          turntable_radius: Annotated[float, Range(0.02, 1.0)] = 0.2,
          turntable_height: Annotated[float, Range(0.0, 1.0)] = 0.11,
          table_z: float = -0.05, ctx: Context = None) -> RobotCell:
    """UR5 (example-robot-data URDF via pinocchio) with the loop tool on its flange and a
    turntable as 7th joint carrying the workpiece.

    turntable_center: top centre of the turntable in the robot base frame, metres
        (default [0.45, 0, 0.06]); the workpiece's object frame sits there
    turntable_axis: rotation axis (default [0, 0, 1])
    table_z: height of the table surface in the base frame
    """
    from .robot import make_cell
    from .tool import make_loop_tool

    c = [0.45, 0.0, 0.06] if turntable_center is None else turntable_center
    a = [0.0, 0.0, 1.0] if turntable_axis is None else turntable_axis
    if len(c) != 3 or len(a) != 3 or np.linalg.norm(a) < 1e-9:
        raise NodeError("sculpt.robot: turntable_center and turntable_axis need 3 numbers, "
                        "the axis non-zero")
    try:
        return make_cell(tool or make_loop_tool(), turntable_center=c, turntable_axis=a,
                         turntable_radius=turntable_radius, turntable_height=turntable_height,
                         table_z=table_z)
    except FileNotFoundError as e:
        raise NodeError(f"sculpt.robot: {e}") from None


@dataclasses.dataclass
class PlanOutput:
    trajectory: Trajectory
    report: Report


def _plan_report(res, title="plan") -> Report:
    r = res.report
    fc = res.final_check
    figs = {k: r[k] for k in ("samples", "cut_samples", "iterations", "evaluations",
                              "time_total", "time_distance", "time_kinematics", "time_solve",
                              "time_assemble", "distance_queries", "initial_collisions")}
    figs.update({"min_self_clearance": float(fc["self"].min()),
                 "min_obstacle_clearance": float(fc["spheres_obstacles"].min()),
                 "min_arm_workpiece_clearance": float(fc["arm_workpiece"].min()),
                 "min_joint_limit_margin": float(fc["joint_margin"].min()),
                 "max_cut_position_error": float(np.nanmax(
                     np.where(res.problem.labels == 2, fc["pos_err"], np.nan)))
                 if (res.problem.labels == 2).any() else 0.0})
    checks = {
        "all_samples_safe": {"passed": bool(res.trajectory.safe.all()),
                             "unsafe": r["unsafe_samples"][:50]},
        "no_unreachable_paths": {"passed": not r.get("unreachable"),
                                 "paths": {str(k): v for k, v in r.get("unreachable",
                                                                        {}).items()}},
        "no_excluded_paths": {"passed": not r.get("excluded"),
                              "paths": {str(k): v for k, v in r.get("excluded", {}).items()}},
    }
    return Report(title, figs, checks)


@node("sculpt.plan", version=1)
def plan(robot: RobotCell, poses: ToolPoses, target: Mesh = None, workpiece: Mesh = None,
         obstacles: Mesh = None, *,
         margin: Annotated[float, Range(0.0, 0.1)] = 0.01,
         tau: Annotated[float, Range(1e-4, 0.05)] = 0.004,
         turntable: Literal["fixed", "search"] = "search",
         turntable_angle: Annotated[float, Range(-360.0, 360.0)] = 0.0,
         iters_stage1: Annotated[int, Range(1, 500)] = 25,
         iters_stage2: Annotated[int, Range(0, 500)] = 10,
         fade_rounds: Annotated[int, Range(1, 20)] = 3,
         n_free: Annotated[int, Range(2, 200)] = 8,
         lift: Annotated[float, Range(0.0, 0.3)] = 0.03,
         ctx: Context = None) -> PlanOutput:
    """Joint-space trajectory optimisation of one patch (all its toolpaths together).

    poses: tool poses in the workpiece's object frame; target: the target surface (default
    poses.target); workpiece: the current stock for clearance (default the target);
    obstacles: extra static obstacles in the robot base frame (watertight mesh).
    turntable_angle: degrees; 'fixed' uses only it, 'search' (default) starts there and picks,
        per toolpath, the nearest multiple of 9 degrees (1.8-degree steps) at which every pose
        is reachable.
    Unreachable or unresolved toolpaths are reported and left out of the trajectory.
    """
    from .plan import PlanSettings
    from .plan import plan as run_plan

    ctx = ctx or Context()
    target = target if target is not None else poses.target
    if target is None:
        raise NodeError("sculpt.plan: no target surface (connect `target` or give ToolPoses "
                        "with a target mesh)")
    if len(poses) < 2:
        raise NodeError("sculpt.plan: need at least two tool poses")
    fr = poses.frames
    if not np.allclose(np.einsum("nab,nac->nbc", fr, fr), np.eye(3), atol=1e-4) or \
            np.any(np.linalg.det(fr) < 0):
        raise NodeError("sculpt.plan: tool frames must be orthonormal and right-handed "
                        "(columns inclining, facing, aligning = inclining x facing)")
    st = PlanSettings(margin=margin, tau=tau, turntable=turntable,
                      turntable_angle=np.deg2rad(turntable_angle), iters_stage1=iters_stage1,
                      iters_stage2=iters_stage2, fade_rounds=fade_rounds, n_free=n_free,
                      lift=lift)
    extra = None
    if obstacles is not None:
        extra = [obstacles.trimesh]
    res = run_plan(robot.model(), poses, target, workpiece, st, extra_obstacles=extra, ctx=ctx)
    rep = _plan_report(res)
    for k, v in res.report.get("unreachable", {}).items():
        ctx.warn(f"sculpt.plan: toolpath {k} unreachable (samples {v['samples'][:10]})")
    for k, v in res.report.get("excluded", {}).items():
        ctx.warn(f"sculpt.plan: toolpath {k} left out: collisions unresolved at samples "
                 f"{v['samples'][:10]}")
    traj = res.trajectory
    attrs = dict(traj.attrs)
    attrs["report"] = {k: v for k, v in rep.figures.items()}
    attrs["tool_xyz"] = robot.model().kin(traj.q[:, :6]).tool[:, :3, 3]
    traj = Trajectory(traj.q, traj.labels, traj.path_id, traj.times, traj.safe, attrs)
    return PlanOutput(traj, rep)


@dataclasses.dataclass
class SimulateOutput:
    carved: Mesh
    deviation: ScalarField
    report: Report


@node("sculpt.simulate", version=1)
def simulate(robot: RobotCell, trajectory: Trajectory, stock: Mesh, target: Mesh = None, *,
             voxel: Annotated[float, Range(1e-4, 0.02)] = 0.001,
             coverage_tol: Annotated[float, Range(0.0, 0.02)] = 0.001,
             ctx: Context = None) -> SimulateOutput:
    """Material removal by the swept loop on a voxel model of the stock (object frame), the
    carved surface, and its deviation from the target (RMS, Hausdorff both ways, over-/under-
    cut, coverage); the deviation field's PNG is the heat map.

    voxel: voxel size, metres
    """
    from .simulate import boundary_mesh, carve, deviation, voxelize

    ctx = ctx or Context()
    n_cells = np.prod((stock.vertices.max(0) - stock.vertices.min(0)) / voxel)
    if n_cells > 6e7:
        raise NodeError(f"sculpt.simulate: {n_cells:.3g} voxels; increase `voxel`")
    if not stock.trimesh.is_watertight:
        raise NodeError("sculpt.simulate: the stock mesh must be watertight")
    vs = voxelize(stock.vertices, stock.faces, voxel)
    full = vs.copy()
    v0 = vs.volume
    carve(vs, robot.model(), trajectory)
    V, F = boundary_mesh(vs)
    carved = Mesh(V, F, name="carved")
    figs = {"stock_volume": v0, "removed_volume": v0 - vs.volume, "voxel": voxel}
    values = np.zeros(len(V))
    if target is not None and len(F):
        m = deviation(V, F, target.vertices, target.faces, coverage_tol=coverage_tol)
        from .distance import MeshDistance

        values, _ = MeshDistance(target.vertices, target.faces).query(V)
        figs.update({k: v for k, v in m.items() if not isinstance(v, np.ndarray)})
        inside_t = MeshDistance(target.vertices, target.faces).inside(vs.centres())
        figs["undercut_volume"] = float((~inside_t).sum()) * voxel ** 3
        removed = full.occ & ~vs.occ
        rem_c = full.centres(np.argwhere(removed))
        figs["overcut_volume"] = float(MeshDistance(target.vertices, target.faces)
                                       .inside(rem_c).sum()) * voxel ** 3 if len(rem_c) else 0.0
    dev = ScalarField(values, "vertex", carved, name="signed deviation (m)")
    return SimulateOutput(carved, dev, Report("simulate", figs, {}))


@node("sculpt.urscript", version=1)
def urscript(trajectory: Trajectory, robot: RobotCell = None, *,
             name: str = "fabflow_sculpt",
             cut_speed: Annotated[float, Range(0.03, 0.08)] = 0.05,
             free_speed: Annotated[float, Range(0.01, 1.0)] = 1.0,
             max_targets: Annotated[int, Range(10, 2500)] = 1000,
             turntable_mode: Literal["function", "digital_output"] = "function",
             turntable_function: str = "rotate_turntable",
             step_pin: int = 0, dir_pin: int = 1,
             ctx: Context = None) -> URScriptPrograms:
    """URScript programs: movej targets, cutting speed held by per-segment times, at most
    free_speed rad/s on the leading axis in transitions, blends below half the spacing,
    turntable turns between toolpaths, chunked beyond max_targets.

    cut_speed: m/s (3-8 cm/s)
    """
    from .urscript import TurntableProtocol, trajectory_programs

    try:
        tt = TurntableProtocol(turntable_mode, turntable_function, step_pin, dir_pin)
        xyz = None
        if robot is not None:
            xyz = robot.model().kin(trajectory.q[:, :6]).tool[:, :3, 3]
        progs = trajectory_programs(trajectory, name, tool_xyz=xyz, cut_speed=cut_speed,
                                    free_speed=free_speed, max_targets=max_targets,
                                    turntable=tt)
    except ValueError as e:
        raise NodeError(f"sculpt.urscript: {e}") from None
    names = [p.splitlines()[0][4:].split("(")[0] for p in progs]
    return URScriptPrograms(progs, names)


@node("sculpt.report", version=1)
def report(robot: RobotCell, trajectory: Trajectory, plan_report: Report = None,
           sim_report: Report = None, workpiece: Mesh = None, obstacles: Mesh = None, *,
           margin: Annotated[float, Range(0.0, 0.1)] = 0.01,
           self_margin: Annotated[float, Range(0.0, 0.1)] = 0.005,
           ctx: Context = None) -> Report:
    """Per-patch report: trajectory points, minimum clearance per collision pair (>= margin),
    joint-limit margin, coverage, deviation, optimisation time and iterations.

    workpiece: the clay (object frame) for the arm clearance; obstacles: the extra obstacles
    given to the planner (base frame)."""
    from .collision import clearances
    from .distance import MeshDistance, obstacle_grid

    m = robot.model()
    q = trajectory.q
    grid = obstacle_grid(m, extra=None if obstacles is None else [obstacles.trimesh])
    wp = None if workpiece is None else MeshDistance(workpiece.vertices, workpiece.faces)
    c = clearances(m, q[:, :6], q[:, 6], grid, wp)
    jl = np.minimum(q[:, :6] - m.q_lo[:6], m.q_hi[:6] - q[:, :6])
    figs = {"patch": trajectory.attrs.get("patch", 0), "trajectory_points": len(trajectory),
            "cut_points": int((trajectory.labels == 2).sum()),
            "duration_s": float(trajectory.times[-1]) if len(trajectory) else 0.0,
            "min_joint_limit_margin": float(jl.min()),
            "min_obstacle_clearance": float(c["obstacles"].min()),
            "min_arm_workpiece_clearance": float(c["workpiece"].min())}
    pairs = {f"{LINK_NAMES[a]}-{LINK_NAMES[b]}": v for (a, b), v in c["pairs"].items()}
    figs["min_clearance_per_pair"] = {k: round(v, 5) for k, v in sorted(pairs.items())}
    for src in (plan_report, sim_report):
        if src is not None:
            figs.update({k: v for k, v in src.figures.items() if k not in figs})
    checks = {
        "self_clearance": {"passed": bool(min(pairs.values()) >= self_margin - 1e-3),
                           "min": float(min(pairs.values())), "planner_margin": self_margin},
        "obstacle_clearance": {"passed": bool(c["obstacles"].min() >= margin - 1e-3),
                               "min": float(c["obstacles"].min()), "margin": margin},
        "joint_limits": {"passed": bool(jl.min() >= 0), "min_margin": float(jl.min())},
        "arm_workpiece_clearance": {"passed": bool(c["workpiece"].min() >= margin - 1e-3),
                                    "min": float(c["workpiece"].min())},
        "all_samples_safe": {"passed": bool(trajectory.safe.all())},
    }
    if plan_report is not None:
        checks.update({k: v for k, v in plan_report.checks.items() if k not in checks})
    return Report(f"sculpt patch {figs['patch']}", figs, checks)


@dataclasses.dataclass
class PlanSequenceOutput:
    trajectories: list[Trajectory]
    reports: list[Report]
    workpiece: Mesh


@node("sculpt.plan_sequence", version=1)
def plan_sequence(robot: RobotCell, patches: list[ToolPoses], target: Mesh, stock: Mesh,
                  obstacles: Mesh = None, *,
                  margin: Annotated[float, Range(0.0, 0.1)] = 0.01,
                  voxel: Annotated[float, Range(5e-4, 0.02)] = 0.002,
                  iters_stage1: Annotated[int, Range(1, 500)] = 25,
                  iters_stage2: Annotated[int, Range(0, 500)] = 10,
                  ctx: Context = None) -> PlanSequenceOutput:
    """Plan the patches of one model in order, updating the workpiece after each patch by the
    material it removed (voxel carving), so later patches see the carved clay.

    voxel: voxel size of the stock model, metres
    """
    from .plan import PlanSettings
    from .plan import plan_sequence as run

    ctx = ctx or Context()
    if not stock.trimesh.is_watertight:
        raise NodeError("sculpt.plan_sequence: the stock mesh must be watertight")
    st = PlanSettings(margin=margin, iters_stage1=iters_stage1, iters_stage2=iters_stage2)
    extra = None if obstacles is None else [obstacles.trimesh]
    results, vs = run(robot.model(), list(patches), target, stock, st, voxel, extra, ctx)
    from .simulate import boundary_mesh

    V, F = boundary_mesh(vs)
    trajs, reps = [], []
    for res in results:
        tr = res.trajectory
        attrs = dict(tr.attrs)
        attrs["tool_xyz"] = robot.model().kin(tr.q[:, :6]).tool[:, :3, 3]
        trajs.append(Trajectory(tr.q, tr.labels, tr.path_id, tr.times, tr.safe, attrs))
        reps.append(_plan_report(res, f"plan patch {attrs.get('patch', 0)}"))
    return PlanSequenceOutput(trajs, reps, Mesh(V, F, name="carved stock"))
