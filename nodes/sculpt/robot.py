"""UR5 + loop tool + turntable: the robot model of the RobotSculptor planner.

The arm is loaded with pinocchio from the URDF that ``example-robot-data`` ships. The world
frame of the planner is the controller's ``base`` frame (z up, DH frame 0); ``tool0`` is the
flange (DH frame 6). The loop tool hangs on the flange by ``tool.offset`` (tool0 -> tool
frame). A turntable is the 7th revolute joint: the workpiece's object frame is placed at
``turntable_center`` and rotates by q[6] about ``turntable_axis``:
``x_world = c + R(a, q6) x_object``.

Kinematic quantities are batched over trajectory samples: :meth:`RobotModel.kin` runs
pinocchio's forward kinematics per sample and returns joint origins and axes in the world;
point Jacobians of revolute chains are then ``J[:, k] = w_k x (p - o_k)`` (k up to the link's
joint), checked against ``pinocchio.computeFrameJacobian`` in the tests.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import sys

import numpy as np

from .kinematics import ik_ur, rot_axis, select_branches
from .types import LoopTool, RobotCell

__all__ = ["ur5_paths", "load_ur5", "RobotModel", "Kin", "make_robot", "link_spheres",
           "LINK_NAMES", "cell_model"]

LINK_NAMES = ("base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
              "wrist_2_link", "wrist_3_link", "tool")


def ur5_paths() -> tuple[str, str, str]:
    """(urdf, srdf, share dir) of example-robot-data's UR5, found under cmeel.prefix."""
    roots = []
    try:
        import cmeel

        roots.append(str(cmeel.prefix) if hasattr(cmeel, "prefix") else "")
    except Exception:
        pass
    roots += [os.path.join(p, "cmeel.prefix") for p in sys.path]
    for r in roots:
        share = os.path.join(r, "share")
        urdf = os.path.join(share, "example-robot-data/robots/ur_description/urdf/ur5_robot.urdf")
        if os.path.isfile(urdf):
            srdf = os.path.join(share, "example-robot-data/robots/ur_description/srdf/ur5.srdf")
            return urdf, srdf, share
    raise FileNotFoundError("example-robot-data's ur5_robot.urdf not found under any "
                            "cmeel.prefix/share on sys.path; pip install example-robot-data")


@functools.lru_cache(maxsize=2)
def load_ur5():
    """(model, collision_model) of the UR5, cached per process."""
    import pinocchio as pin

    urdf, _, share = ur5_paths()
    model, collision, _visual = pin.buildModelsFromUrdf(urdf, package_dirs=[share])
    return model, collision


def _srdf_disabled() -> set[frozenset]:
    import re

    _, srdf, _ = ur5_paths()
    try:
        text = open(srdf).read()
    except OSError:
        return set()
    return {frozenset(m) for m in re.findall(r'link1="([^"]+)"\s+link2="([^"]+)"', text)}


@functools.lru_cache(maxsize=1)
def link_spheres(n_slabs: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spheres covering each UR5 collision mesh with ``n_slabs`` slabs along its principal axis.

    Returns (centres (s,3) in the joint frame of the link, radii (s,), link (s,) joint index
    0..6, 0 = fixed base). Every mesh vertex lies inside its slab's sphere (conservative).
    """
    import trimesh

    _, collision = load_ur5()
    C, Rr, L = [], [], []
    for g in collision.geometryObjects:
        if not g.meshPath.endswith((".stl", ".STL", ".dae", ".obj")):
            continue
        m = trimesh.load(g.meshPath, force="mesh")
        v = np.asarray(m.vertices) * np.asarray(g.meshScale)
        v = v @ g.placement.rotation.T + g.placement.translation
        mu = v.mean(0)
        _, _, vt = np.linalg.svd(v - mu, full_matrices=False)
        ax = vt[0]
        t = (v - mu) @ ax
        edges = np.linspace(t.min(), t.max() + 1e-12, n_slabs + 1)
        for k in range(n_slabs):
            sel = (t >= edges[k]) & (t <= edges[k + 1])
            if not sel.any():
                continue
            vs = v[sel]
            c = 0.5 * (vs.min(0) + vs.max(0))
            C.append(c)
            Rr.append(np.linalg.norm(vs - c, axis=1).max())
            L.append(int(g.parentJoint))
    return np.array(C), np.array(Rr), np.array(L, int)


@dataclasses.dataclass
class Kin:
    """Kinematic state of n samples: joint origins o (n,6,3), axes w (n,6,3), rotations
    R (n,7,3,3) and origins (n,7,3) of link frames 0..6 in the world, tool frame (n,4,4)."""

    o: np.ndarray
    w: np.ndarray
    Rl: np.ndarray
    pl: np.ndarray
    tool: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class RobotModel:
    """UR5 + loop tool + turntable (picklable; pinocchio data are rebuilt per process)."""

    tool: LoopTool
    turntable_center: np.ndarray
    turntable_axis: np.ndarray
    turntable_radius: float = 0.2
    turntable_height: float = 0.11
    table_z: float = -0.05
    turntable_step: float = np.deg2rad(1.8)
    q_rest: np.ndarray = dataclasses.field(
        default_factory=lambda: np.array([np.pi, -1.9, 1.9, -1.57, -1.57, 0.0, 0.0]))
    # joint range of the elbow as on the real robot (the URDF says +-pi)
    spheres_c: np.ndarray = None
    spheres_r: np.ndarray = None
    spheres_link: np.ndarray = None
    pairs: np.ndarray = None
    q_lo: np.ndarray = None
    q_hi: np.ndarray = None
    v_max: np.ndarray = None
    tool_sphere_radius: float = 0.012

    def __post_init__(self) -> None:
        model, _ = load_ur5()
        if self.spheres_c is None:
            c, r, lk = link_spheres()
            # tool handle spheres (on joint 6) in the joint-6 frame, flange spheres skipped
            Tj6 = self.T_j6_tool
            hp = self.tool.handle
            ht = hp @ Tj6[:3, :3].T + Tj6[:3, 3]
            c = np.vstack([c, ht])
            r = np.concatenate([r, np.full(len(ht), self.tool_sphere_radius)])
            lk = np.concatenate([lk, np.full(len(ht), 7)])
            object.__setattr__(self, "spheres_c", c)
            object.__setattr__(self, "spheres_r", r)
            object.__setattr__(self, "spheres_link", lk)
        if self.pairs is None:
            object.__setattr__(self, "pairs", self._self_pairs())
        lo = np.append(model.lowerPositionLimit, -4 * np.pi)
        hi = np.append(model.upperPositionLimit, 4 * np.pi)
        if self.q_lo is None:
            object.__setattr__(self, "q_lo", lo)
        if self.q_hi is None:
            object.__setattr__(self, "q_hi", hi)
        if self.v_max is None:
            object.__setattr__(self, "v_max", np.append(model.velocityLimit, np.pi / 4))
        object.__setattr__(self, "turntable_center", np.asarray(self.turntable_center, float))
        a = np.asarray(self.turntable_axis, float)
        object.__setattr__(self, "turntable_axis", a / np.linalg.norm(a))

    # -- structure ----------------------------------------------------------------------------
    def _self_pairs(self) -> np.ndarray:
        disabled = _srdf_disabled()
        # the tool is rigid with wrist_3, and the handle passes close to wrists 1/2 by design
        lk = self.spheres_link
        names = [LINK_NAMES[i] for i in lk]
        out = []
        for i in range(len(lk)):
            for j in range(i + 1, len(lk)):
                a, b = lk[i], lk[j]
                if a == b or abs(a - b) == 1:
                    continue
                if frozenset((names[i], names[j])) in disabled:
                    continue
                if {a, b} & {7} and ({a, b} & {4, 5, 6}):
                    continue
                if {a, b} == {0, 1} or {a, b} == {0, 2}:
                    continue
                out.append((i, j))
        return np.array(out, int).reshape(-1, 2)

    @functools.cached_property
    def _pin(self):
        import pinocchio as pin

        model, _ = load_ur5()
        data = model.createData()
        fb = model.getFrameId("base")
        ft = model.getFrameId("tool0")
        data0 = model.createData()
        pin.framesForwardKinematics(model, data0, np.zeros(6))
        Mb = data0.oMf[fb]
        axes = [1 if j.shortname().endswith("RY") else (0 if j.shortname().endswith("RX") else 2)
                for j in model.joints[1:]]
        return pin, model, data, fb, ft, Mb.rotation.copy(), Mb.translation.copy(), axes

    def __getstate__(self):
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return d

    def __setstate__(self, d):
        for k, v in d.items():
            object.__setattr__(self, k, v)

    @functools.cached_property
    def T_j6_tool0(self) -> np.ndarray:
        pin, model, *_ = self._pin
        fr = model.frames[model.getFrameId("tool0")]
        return fr.placement.homogeneous.copy()

    @property
    def T_j6_tool(self) -> np.ndarray:
        if "_Tj6t" not in self.__dict__:
            model, _ = load_ur5()
            fr = model.frames[model.getFrameId("tool0")]
            object.__setattr__(self, "_Tj6t", fr.placement.homogeneous @ self.tool.offset)
        return self.__dict__["_Tj6t"]

    # -- kinematics ---------------------------------------------------------------------------
    def fk_tool0(self, q: np.ndarray) -> np.ndarray:
        """base_T_tool0 (n, 4, 4) for joint vectors q (n, >=6)."""
        k = self.kin(q)
        return k.tool @ np.linalg.inv(self.tool.offset)

    def kin(self, q: np.ndarray, use_pinocchio: bool = False) -> Kin:
        """Batched forward kinematics of n samples. By default the chain is composed in numpy
        from the pinocchio model's joint placements and axes (one batched product per joint,
        checked against ``pinocchio.forwardKinematics`` in the tests); ``use_pinocchio`` runs
        pinocchio per sample instead."""
        pin, model, data, fb, ft, Rb, pb, axes = self._pin
        q = np.atleast_2d(np.asarray(q, float))
        n = q.shape[0]
        RbT = Rb.T
        Rl = np.zeros((n, 7, 3, 3))
        pl = np.zeros((n, 7, 3))
        if use_pinocchio:
            for i in range(n):
                pin.forwardKinematics(model, data, q[i, :6])
                for j in range(7):
                    M = data.oMi[j]
                    Rl[i, j] = M.rotation
                    pl[i, j] = M.translation
        else:
            Rl[:, 0] = np.eye(3)
            for j in range(6):
                Pj = model.jointPlacements[j + 1]
                Rj = Pj.rotation
                tj = Pj.translation
                c, s_ = np.cos(q[:, j]), np.sin(q[:, j])
                Rq = np.zeros((n, 3, 3))
                a = axes[j]
                b, d = [k for k in range(3) if k != a]
                # rotation about axis a (right-handed: b -> d)
                Rq[:, a, a] = 1
                Rq[:, b, b] = c
                Rq[:, d, d] = c
                sgn = 1.0 if (a, b, d) in ((0, 1, 2), (2, 0, 1)) else -1.0
                if a == 1:  # about y: z -> x
                    Rq[:, 0, 2] = s_
                    Rq[:, 2, 0] = -s_
                else:
                    Rq[:, d, b] = sgn * s_
                    Rq[:, b, d] = -sgn * s_
                Rpar = Rl[:, j]
                pl[:, j + 1] = pl[:, j] + Rpar @ tj
                Rl[:, j + 1] = (Rpar @ Rj) @ Rq
        # universe -> base frame
        Rl = RbT @ Rl
        pl = (pl - pb) @ Rb
        o = pl[:, 1:]
        w = np.stack([Rl[:, j + 1, :, axes[j]] for j in range(6)], axis=1)
        Tt = self.T_j6_tool
        tool = np.zeros((n, 4, 4))
        tool[:, :3, :3] = Rl[:, 6] @ Tt[:3, :3]
        tool[:, :3, 3] = pl[:, 6] + Rl[:, 6] @ Tt[:3, 3]
        tool[:, 3, 3] = 1
        return Kin(o, w, Rl, pl, tool)

    def points(self, k: Kin, link: np.ndarray, local: np.ndarray, samples=None,
               jac: bool = True):
        """World positions (n, m, 3) and Jacobians (n, m, 3, 6) of points fixed on links.

        link (m,): joint index 0..6 (7 = tool, rigid with joint 6); local (m, 3) in that
        link's joint frame. ``samples`` restricts to some sample indices. ``jac=False``: the
        positions only (the Jacobian is None).
        """
        idx = slice(None) if samples is None else samples
        Rl, pl, o, w = k.Rl[idx], k.pl[idx], k.o[idx], k.w[idx]
        lk = np.minimum(np.asarray(link), 6)
        P = np.einsum("nmab,mb->nma", Rl[:, lk], local) + pl[:, lk]
        if not jac:
            return P, None
        n, m = P.shape[:2]
        J = np.empty((n, m, 3, 6))
        d = P[:, :, None, :] - o[:, None, :, :]  # (n, m, 6, 3)
        wx, wy, wz = (w[:, None, :, c] for c in range(3))
        dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
        J[:, :, 0] = wy * dz - wz * dy
        J[:, :, 1] = wz * dx - wx * dz
        J[:, :, 2] = wx * dy - wy * dx
        mask = (np.arange(6)[None, :] < lk[:, None]).astype(float)  # joint k+1 moves link>=k+1
        J *= mask[None, :, None, :]
        return P, J

    def tool_points(self, k: Kin, local_tool: np.ndarray, samples=None, jac: bool = True):
        """World positions and Jacobians of points given in the tool frame."""
        Tt = self.T_j6_tool
        loc = local_tool @ Tt[:3, :3].T + Tt[:3, 3]
        return self.points(k, np.full(len(loc), 6), loc, samples, jac)

    def tool_axes(self, k: Kin, samples=None):
        """Tool frame axes U (n, 3, 3) (columns x, y, z) and dU (n, 3[col], 3, 6)."""
        idx = slice(None) if samples is None else samples
        U = k.tool[idx, :3, :3]
        w = k.w[idx]
        cols = np.transpose(U, (0, 2, 1))  # (n, col, 3)
        dU = np.cross(w[:, None, :, :], cols[:, :, None, :])  # (n, col, 6, 3)
        return U, np.transpose(dU, (0, 1, 3, 2))

    def frame_jacobian(self, q: np.ndarray, frame: str = "tool0") -> np.ndarray:
        """pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian (6, 6) rotated into the base frame."""
        pin, model, data, fb, ft, Rb, pb, axes = self._pin
        fid = model.getFrameId(frame)
        pin.computeJointJacobians(model, data, q[:6])
        pin.framesForwardKinematics(model, data, q[:6])
        J = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return np.vstack([Rb.T @ J[:3], Rb.T @ J[3:]])

    def frame_hessian(self, q: np.ndarray, frame: str = "tool0") -> np.ndarray:
        """Kinematic Hessian (6, nv, nv) of a frame (LOCAL_WORLD_ALIGNED, universe axes).

        pinocchio 4.1 returns a column-major buffer read in C order: reinterpret it."""
        pin, model, data, fb, ft, Rb, pb, axes = self._pin
        fid = model.getFrameId(frame)
        pin.computeJointJacobians(model, data, q[:6])
        pin.framesForwardKinematics(model, data, q[:6])
        pin.computeJointKinematicHessians(model, data, q[:6])
        H = np.asarray(pin.getFrameKinematicHessian(model, data, fid,
                                                    pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))
        return H.reshape(-1).reshape((6, model.nv, model.nv), order="F")

    # -- turntable ----------------------------------------------------------------------------
    def to_object(self, x_world: np.ndarray, theta) -> np.ndarray:
        """Object-frame coordinates of world points (..., 3) for turntable angle(s) theta
        (scalar, or one per leading row)."""
        R = rot_axis(self.turntable_axis, -np.asarray(theta, float))
        d = np.asarray(x_world) - self.turntable_center
        if R.ndim == 2:
            return d @ R.T
        return np.einsum("nab,n...b->n...a", R, d)

    def to_world(self, x_obj: np.ndarray, theta) -> np.ndarray:
        R = rot_axis(self.turntable_axis, np.asarray(theta, float))
        if R.ndim == 2:
            return np.asarray(x_obj) @ R.T + self.turntable_center
        return np.einsum("nab,n...b->n...a", R, x_obj) + self.turntable_center

    def quantize_turntable(self, theta: float) -> float:
        s = self.turntable_step
        return float(np.round(theta / s) * s)

    # -- IK -----------------------------------------------------------------------------------
    def tool0_targets(self, positions: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """base_T_tool0 (n,4,4) putting the tool frame at world poses (positions, frames)."""
        n = len(positions)
        T = np.zeros((n, 4, 4))
        T[:, :3, :3] = frames
        T[:, :3, 3] = positions
        T[:, 3, 3] = 1
        return T @ np.linalg.inv(self.tool.offset)

    def ik_path(self, positions, frames, q_start=None, penalty=None):
        """IK-initialised joint vectors (n, 6) for world tool poses, branch chosen by DP for the
        smallest joint change plus ``penalty(Q (m, 6)) -> (m,)`` per branch (e.g. collision
        shortfall); returns (q, feasible mask).

        Only the branches on the rest pose's side of the elbow and the wrist (signs of sin q3
        and sin q5) are used: every move of the program is joint-linear and it starts and ends
        at rest, so from any other branch a move crosses |sin q3| = 0 or |sin q5| = 0, a
        singularity that the export's reach check refuses."""
        Q, ok = ik_ur(self.tool0_targets(positions, frames))
        side = np.sign(np.sin(np.asarray(self.q_rest, float)[[2, 4]]))
        ok = ok & (np.sign(np.sin(Q[:, :, 2])) == side[0]) & \
            (np.sign(np.sin(Q[:, :, 4])) == side[1])
        unary = None
        if penalty is not None:
            n = len(Q)
            unary = 1e3 * np.asarray(penalty(Q.reshape(-1, 6))).reshape(n, 8)
            elbow = np.abs(Q[:, :, 2]) > np.pi
            unary = unary + 1e3 * elbow
        return select_branches(Q, ok, q_start=q_start, lo=self.q_lo[:6], hi=self.q_hi[:6],
                               weights=[3, 3, 2, 1, 1, 0.5], unary=unary)


def make_robot(tool: LoopTool, *, turntable_center=(0.45, 0.0, 0.06), turntable_axis=(0, 0, 1),
               turntable_radius=0.2, turntable_height=0.11, table_z=-0.05) -> RobotModel:
    """Default cell: robot base on a 5 cm mounting plate above the table (z = -0.05), a
    turntable drum of radius 0.2 m whose top (the workpiece's object-frame origin) is at
    turntable_center."""
    return RobotModel(tool, np.asarray(turntable_center, float),
                      np.asarray(turntable_axis, float), turntable_radius, turntable_height,
                      table_z)


def make_cell(tool: LoopTool, **kw) -> RobotCell:
    """A :class:`~fabflow.nodes.sculpt.types.RobotCell` port value (see :func:`make_robot`)."""
    m = make_robot(tool, **kw)
    cell = RobotCell(tool, m.turntable_center, m.turntable_axis, m.turntable_radius,
                     m.turntable_height, m.table_z, m.q_rest, m.spheres_c, m.spheres_r,
                     m.spheres_link, m.q_lo, m.q_hi, m.v_max)
    object.__setattr__(cell, "_model", m)
    return cell


def cell_model(cell: RobotCell) -> RobotModel:
    """The kinematic model of a robot cell port value, cached on the (frozen) value."""
    m = cell.__dict__.get("_model")
    if m is None:
        m = RobotModel(cell.tool, np.asarray(cell.turntable_center, float),
                       np.asarray(cell.turntable_axis, float), float(cell.turntable_radius),
                       float(cell.turntable_height), float(cell.table_z),
                       q_rest=np.asarray(cell.q_rest, float),
                       spheres_c=np.asarray(cell.spheres_c, float),
                       spheres_r=np.asarray(cell.spheres_r, float),
                       spheres_link=np.asarray(cell.spheres_link, int),
                       q_lo=np.asarray(cell.q_lo, float), q_hi=np.asarray(cell.q_hi, float),
                       v_max=np.asarray(cell.v_max, float))
        object.__setattr__(cell, "_model", m)
    return m
