"""Stock and initial-vs-planned evidence for the RobotSculptor graphs (entry point
``sculpt_stock = "fabflow.nodes.sculpt.stock_nodes"``).

``sculpt.stock``: the clay blank the planner and the preview start from, derived from the
target: a bounding-box slab, or the target offset outwards (a roughed blank).
``sculpt.initial_check``: the IK-initialised trajectory of a patch (the toolpaths as drawn,
before optimisation) checked with the planner's own check, beside the planned trajectory's
figures: the evidence that the planner resolved a collision (e.g. in an eye-like concavity).
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np

from fabflow.engine import Context, NodeError, Range, Report, node
from fabflow.nodes.types import Mesh

from .types import RobotCell, ToolPoses, Trajectory

__all__ = ["stock", "initial_check", "stock_mesh", "trajectory_clearances"]


def stock_mesh(vertices: np.ndarray, faces: np.ndarray, shape: str, margin: float,
               floor: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Stock (V, F) around a target: 'box' = its bounding box grown by ``margin`` (not below the
    target's lowest point when ``floor``), 'offset' = vertices moved ``margin`` along the
    area-weighted vertex normals (same topology: watertight when the target is)."""
    import trimesh

    V = np.asarray(vertices, float)
    F = np.asarray(faces, np.int64)
    lo, hi = V.min(0), V.max(0)
    if shape == "box":
        lo2, hi2 = lo - margin, hi + margin
        if floor:
            lo2[2] = lo[2]
        b = trimesh.creation.box(extents=hi2 - lo2)
        b.apply_translation((hi2 + lo2) / 2)
        return np.asarray(b.vertices), np.asarray(b.faces)
    tm = trimesh.Trimesh(V, F, process=False)
    n = np.asarray(tm.vertex_normals)
    Vo = V + margin * n
    if floor:
        # keep the base on the turntable: nothing below the target's lowest point
        Vo[:, 2] = np.maximum(Vo[:, 2], lo[2])
    return Vo, F


@node("sculpt.stock", version=1)
def stock(target: Mesh, *, shape: Literal["offset", "box"] = "offset",
          margin: Annotated[float, Range(0.0, 0.1)] = 0.004,
          floor: bool = True, ctx: Context = None) -> Mesh:
    """The clay blank around the target (object frame), for sculpt.plan_sequence /
    sculpt.simulate / sculpt.report.

    shape: offset (the target grown by `margin` along its vertex normals: a roughed blank from
        which one pass of the loop removes about `margin`) or box (bounding-box slab grown by
        `margin`: a loop tool cannot remove a thick slab in one pass, expect under-cut and
        excluded paths where the handle would enter it)
    margin: metres
    floor: keep the stock's bottom on the target's lowest point (the turntable top)
    """
    if target.n_faces == 0:
        raise NodeError("sculpt.stock: the target mesh has no faces")
    if not target.trimesh.is_watertight:
        raise NodeError("sculpt.stock: the target must be a closed (watertight) mesh so that "
                        "its stock is; repair it (e.g. mesh.remesh) or close its base")
    V, F = stock_mesh(target.vertices, target.faces, shape, margin, floor)
    return Mesh(V, F, name=f"stock ({shape}, {margin * 1000:.1f} mm)")


def trajectory_clearances(rb, Q, theta, labels, obstacles, workpiece, target, prof_local,
                          tool_margin: float, margin: float, self_margin: float) -> dict:
    """Per-sample clearances of arm joints Q (n, 6) at turntable angles theta (n,): link-sphere
    self clearance, spheres (links >= 2 and tool handle) vs table/turntable, arm spheres and
    tool-handle spheres vs the workpiece, the cutting profile's gouge into the target (cut and
    interface samples), joint-limit margin; and ``ok`` per sample with the planner's margins."""
    from .kinematics import rot_axis

    Q = np.asarray(Q, float)
    n = len(Q)
    k = rb.kin(Q)
    Ps, _ = rb.points(k, rb.spheres_link, rb.spheres_c)
    r = rb.spheres_r
    a, b = rb.pairs[:, 0], rb.pairs[:, 1]
    dself = (np.linalg.norm(Ps[:, a] - Ps[:, b], axis=2) - r[a] - r[b]).min(1)
    mov = np.flatnonzero(rb.spheres_link >= 2)
    d, _ = obstacles.query(Ps[:, mov].reshape(-1, 3))
    dobs = (d.reshape(n, -1) - r[mov]).min(1)
    R = rot_axis(rb.turntable_axis, -np.asarray(theta, float))

    def obj(P):  # (n, m, 3) world -> object frame
        return np.einsum("nab,nkb->nka", R, P - rb.turntable_center)

    out = {}
    for name, sel in (("arm_workpiece", (rb.spheres_link >= 2) & (rb.spheres_link <= 6)),
                      ("tool_workpiece", rb.spheres_link == 7)):
        ix = np.flatnonzero(sel)
        d, _ = workpiece.query(obj(Ps[:, ix]).reshape(-1, 3))
        out[name] = (d.reshape(n, -1) - r[ix]).min(1)
    Pt, _ = rb.tool_points(k, prof_local)
    d, _ = target.query(obj(Pt).reshape(-1, 3))
    gouge = np.maximum(-d.reshape(n, -1).min(1), 0.0)
    gouge[labels == 0] = 0.0
    jl = np.minimum(Q - rb.q_lo[:6], rb.q_hi[:6] - Q).min(1)
    tool_lam = np.where(labels == 0, margin, tool_margin)
    ok = ((dself >= self_margin - 1e-3) & (dobs >= margin - 1e-3)
          & (out["arm_workpiece"] >= margin - 1e-3)
          & (out["tool_workpiece"] >= tool_lam - 1e-3) & (jl >= 0))
    return {"self": dself, "obstacles": dobs, **out, "gouge": gouge, "joint_margin": jl,
            "ok": ok}


def _summary(c: dict) -> dict:
    return {"colliding_samples": int((~c["ok"]).sum()), "samples": int(len(c["ok"])),
            "min_self_clearance": float(c["self"].min()),
            "min_obstacle_clearance": float(c["obstacles"].min()),
            "min_arm_workpiece_clearance": float(c["arm_workpiece"].min()),
            "min_tool_workpiece_clearance": float(c["tool_workpiece"].min()),
            "max_gouge": float(c["gouge"].max()),
            "min_joint_limit_margin": float(c["joint_margin"].min())}


@node("sculpt.initial_check", version=1)
def initial_check(robot: RobotCell, poses: list[ToolPoses], trajectories: list[Trajectory],
                  target: Mesh = None, workpiece: Mesh = None, *,
                  patch: Annotated[int, Range(0, 1000)] = 0,
                  margin: Annotated[float, Range(0.0, 0.1)] = 0.01,
                  ctx: Context = None) -> Report:
    """The toolpaths as drawn (IK-initialised, not optimised: the planner's starting point)
    beside the planned `trajectory` of the same patch, both checked against the same
    workpiece with the planner's margins: initial and planned minimum clearance per collision
    pair (self, table/turntable, arm vs clay, tool handle vs clay), the loop's gouge into the
    target, joint-limit margin, and the number of colliding samples.

    poses, trajectories: the planned patches' ToolPoses (sculpt.select) and trajectories
        (sculpt.plan_sequence), in the same order
    patch: which item of the lists to compare
    workpiece: the clay that patch was planned against (default the target): the stock for the
        first patch of a sequence
    margin: arm/tool clearance of the planner (its `margin`)
    """
    from .distance import MeshDistance, obstacle_grid
    from .plan import PlanSettings, build_problem

    ctx = ctx or Context()
    poses, trajectories = list(poses), list(trajectories)
    if not (patch < len(poses) and patch < len(trajectories)):
        raise NodeError(f"sculpt.initial_check: patch {patch} out of range ({len(poses)} "
                        f"ToolPoses, {len(trajectories)} trajectories)")
    poses, trajectory = poses[patch], trajectories[patch]
    target = target if target is not None else poses.target
    if target is None:
        raise NodeError("sculpt.initial_check: no target (connect `target`)")
    st = PlanSettings(margin=margin)
    rb = robot.model()
    rep: dict = {}
    obst = obstacle_grid(rb)
    pr = build_problem(rb, poses, target, workpiece, st, obstacles=obst, report=rep)
    wp = workpiece if workpiece is not None else target
    wpd = MeshDistance(wp.vertices, wp.faces)
    tgd = MeshDistance(target.vertices, target.faces)
    args = (obst, wpd, tgd, pr.prof_local, st.tool_margin, st.margin, st.self_margin)
    ini = trajectory_clearances(rb, pr.q0, pr.theta, pr.labels, *args)
    q = trajectory.q
    fin = trajectory_clearances(rb, q[:, :6], q[:, 6], trajectory.labels, *args)
    si, sf = _summary(ini), _summary(fin)
    figs = {f"initial_{k}": v for k, v in si.items()}
    figs.update({f"planned_{k}": v for k, v in sf.items()})
    figs["initial_colliding_pose_indices"] = sorted(
        {int(i) for i in pr.pose_index[~ini["ok"]] if i >= 0})[:50]
    figs.update({"margin": st.margin, "tool_margin": st.tool_margin,
                 "self_margin": st.self_margin,
                 "unreachable_paths": sorted(int(p) for p in rep.get("unreachable", {}))})
    checks = {"initial_collides": {"passed": bool((~ini["ok"]).any()),
                                   "samples": si["colliding_samples"]},
              "planned_collision_free": {"passed": bool(fin["ok"].all()),
                                         "samples": sf["colliding_samples"]}}
    return Report(f"initial vs planned, patch {int(poses.patch_id[0])}", figs, checks)


@node("sculpt.select", version=1)
def select(poses: list[ToolPoses], *, patches: list = None,
           stride: Annotated[int, Range(1, 20)] = 1,
           max_samples: Annotated[int, Range(0, 100000)] = 0,
           ctx: Context = None) -> list[ToolPoses]:
    """Pick the patches to plan (in the given order: the planning sequence) and thin their
    samples, to bound the planning time.

    patches: indices into `poses` (default all, in order); negative indices count from the end
    stride: keep every stride-th sample of each toolpath (its first and last always)
    max_samples: 0 = no cap; else a larger stride per patch where needed so that about this
        many samples remain (bounds the time on large scans)
    """
    items = list(poses)
    if not items:
        raise NodeError("sculpt.select: no ToolPoses given")
    idx = list(range(len(items))) if patches is None else [int(i) for i in patches]
    bad = [i for i in idx if not -len(items) <= i < len(items)]
    if bad or not idx:
        raise NodeError(f"sculpt.select: patch indices {bad or idx} out of range for "
                        f"{len(items)} patches (0..{len(items) - 1})")
    out = []
    for i in idx:
        tp = items[i]
        step = stride
        if max_samples and len(tp) > max_samples * stride:
            step = int(np.ceil(len(tp) / max_samples))
        if step > 1:
            keep = []
            for ix in tp.paths():
                k = ix[::step]
                if k[-1] != ix[-1]:
                    k = np.append(k, ix[-1])
                keep.append(k)
            keep = np.concatenate(keep)
            n = len(tp)
            tp = tp.subset(keep)
            attrs = {k: (np.asarray(v)[keep].tolist() if isinstance(v, (list, np.ndarray))
                         and len(v) == n else v) for k, v in tp.attrs.items()}
            attrs["stride"] = step
            tp = ToolPoses(tp.positions, tp.frames, tp.path_id, tp.patch_id, tp.target, attrs)
        out.append(tp)
    return out


@node("sculpt.join", version=1)
def join(trajectories: list[Trajectory], *, name: str = "fabflow_sculpt",
         ctx: Context = None) -> Trajectory:
    """The trajectories of a model's patches (sculpt.plan_sequence) one after another (each
    starts and ends at the rest pose): one trajectory for the carved preview and one program.

    name: program name (attrs)
    """
    ctx = ctx or Context()
    trs = list(trajectories)
    if not trs:
        raise NodeError("sculpt.join: no trajectories")
    for k, tr in enumerate(trs):
        left = tr.attrs.get("excluded_paths", [])
        if left:
            ctx.warn(f"sculpt.join: patch {tr.attrs.get('patch', k)}: toolpaths "
                     f"{sorted(int(p) for p in left)} are not in the program (unreachable or "
                     "collisions unresolved; see the patch's report)")
        if len(tr) and not tr.safe.all():
            ctx.warn(f"sculpt.join: patch {tr.attrs.get('patch', k)} has "
                     f"{int((~tr.safe).sum())} unsafe samples; the URScript export refuses them")
    q, lab, pid, t, safe, xyz, patch = [], [], [], [], [], [], []
    t0 = 0.0
    for k, tr in enumerate(trs):
        s = slice(1, None) if k else slice(None)  # the shared rest pose once
        q.append(tr.q[s])
        lab.append(tr.labels[s])
        pid.append(tr.path_id[s])
        tt = tr.times + t0
        t.append(tt[s])
        t0 = float(tt[-1]) if len(tt) else t0
        safe.append(tr.safe[s])
        patch.append(np.full(len(tr.q[s]), int(tr.attrs.get("patch", k))))
        x = tr.attrs.get("tool_xyz")
        xyz.append(None if x is None else np.asarray(x, float).reshape(-1, 3)[s])
    attrs = {"program": name, "patches": [int(tr.attrs.get("patch", k))
                                          for k, tr in enumerate(trs)],
             "patch_of_sample": np.concatenate(patch),
             "excluded_paths": sorted(int(p) for tr in trs
                                      for p in tr.attrs.get("excluded_paths", []))}
    if all(x is not None for x in xyz):
        attrs["tool_xyz"] = np.vstack(xyz)
    return Trajectory(np.vstack(q), np.concatenate(lab), np.concatenate(pid),
                      np.concatenate(t), np.concatenate(safe), attrs)


@node("sculpt.patch_deviation", version=1)
def patch_deviation(carved: Mesh, target: Mesh, poses: list[ToolPoses],
                    sim_report: Report = None, *,
                    radius: Annotated[float, Range(0.0, 0.1)] = 0.0,
                    coverage_tol: Annotated[float, Range(0.0, 0.02)] = 0.001,
                    n_samples: Annotated[int, Range(1000, 500000)] = 40000,
                    ctx: Context = None) -> list[Report]:
    """Deviation of the carved surface from the target per planned patch: only surface
    samples within `radius` of the patch's tool poses count (its cut region). One Report per
    patch (same order as `poses`, ready to pair with sculpt.report's other inputs), with the
    whole model's figures of `sim_report` (sculpt.simulate) prefixed ``model_``.

    radius: metres; 0 = half the tool width recorded in the poses (else 1 cm)
    coverage_tol: a target sample is covered when the carved surface is this close
    """
    from scipy.spatial import cKDTree

    from .distance import MeshDistance
    from .simulate import _surface_samples

    items = list(poses)
    if carved.n_faces == 0:
        raise NodeError("sculpt.patch_deviation: the carved mesh is empty")
    cs = np.vstack([_surface_samples(carved.vertices, carved.faces, n_samples, 1),
                    carved.vertices])
    ts = np.vstack([_surface_samples(target.vertices, target.faces, n_samples, 2),
                    target.vertices])
    d_ct, _ = MeshDistance(target.vertices, target.faces).query(cs)
    d_tc, _ = MeshDistance(carved.vertices, carved.faces, signed=False).query(ts)
    model = {} if sim_report is None else {
        f"model_{k}": v for k, v in sim_report.figures.items() if np.isscalar(v)}
    out = []
    for tp in items:
        r = radius or 0.5 * float(tp.attrs.get("tool_width", 0.02))
        tree = cKDTree(tp.positions)
        mc = tree.query(cs, k=1)[0] <= r
        mt = tree.query(ts, k=1)[0] <= r
        a = np.abs(d_ct[mc])
        b = d_tc[mt]
        figs = {"deviation_region_radius": r, "carved_samples_in_patch": int(mc.sum()),
                "target_samples_in_patch": int(mt.sum())}
        if mc.any() and mt.any():
            figs.update({
                "rms_carved_to_target": float(np.sqrt(np.mean(a ** 2))),
                "rms_target_to_carved": float(np.sqrt(np.mean(b ** 2))),
                "hausdorff_carved_to_target": float(a.max()),
                "hausdorff_target_to_carved": float(b.max()),
                "hausdorff": float(max(a.max(), b.max())),
                "max_undercut": float(max(d_ct[mc].max(), 0.0)),
                "max_overcut": float(max(-d_ct[mc].min(), 0.0)),
                "coverage": float(np.mean(b <= coverage_tol)),
                "coverage_tol": coverage_tol})
        else:
            ctx = ctx or Context()
            ctx.warn(f"sculpt.patch_deviation: patch {int(tp.patch_id[0])}: no surface "
                     "samples near its poses")
        figs.update(model)
        out.append(Report(f"deviation, patch {int(tp.patch_id[0])}", figs, {}))
    return out
