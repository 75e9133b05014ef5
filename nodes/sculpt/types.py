"""Port types of the RobotSculptor pipeline: tool poses, the loop tool, robot trajectories.

Conventions (shared by ``sculpt.tool_frames`` which produces :class:`ToolPoses` and
``sculpt.plan`` which consumes them):

* Units are SI (metres, radians inside, seconds).
* A tool frame is a rotation matrix ``F`` (3, 3) whose **columns** are

  - ``F[:, 0]`` = *inclining* ``n``: the outward surface normal at the sample,
  - ``F[:, 1]`` = *facing* ``f``: the path tangent projected into the tangent plane (unit),
  - ``F[:, 2]`` = *aligning* ``a = n × f``.

  so ``det F = +1`` (right-handed: ``n × f = a``, ``f × a = n``, ``a × n = f``).
* The loop tool (:class:`LoopTool`) is modelled in its own tool frame T whose axes are the
  same three directions: a pose (p, F) puts T at p with axes F, i.e. ``world_T_tool = [F | p]``.
  In T: x = inclining (the handle rises along +x, away from the surface), y = facing (normal of
  the loop plane; the loop should move along ±y when cutting), z = aligning (loop width). The
  loop lies in the x–z plane; the tool origin is the deepest point of its cutting profile,
  which rises to x = depth at the two ends z = ±width/2.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fabflow.engine.types import PortType
from fabflow.nodes.types import Mesh, ScalarField

__all__ = ["ToolPoses", "LoopTool", "Trajectory", "RobotCell", "URScriptPrograms", "PatchLayout",
           "StylePreview", "DeviationField", "SEGMENT_LABELS"]

#: segment labels of trajectory samples (Trajectory.labels holds their indices)
SEGMENT_LABELS = ("free", "inter", "cut")


@dataclasses.dataclass(frozen=True, eq=False)
class ToolPoses(PortType):
    """Loop-tool poses along the initial toolpaths (the style), one row per sample.

    positions (s, 3): tool centre on the target surface, metres (workpiece / object frame).
    frames (s, 3, 3): columns [inclining n (= outward surface normal), facing f (path tangent in
        the tangent plane), aligning a = n × f]; orthonormal, det = +1.
    path_id (s,) int: toolpath index; samples of one path are consecutive and ordered along the
        cut direction.
    patch_id (s,) int: patch index of each sample.
    target: the target surface (optional; the planner's E_prime samples it).
    attrs: optional extras (e.g. ``{"tool_width": 0.02, "curvature_realigned": [...]}``).
    """

    positions: np.ndarray
    frames: np.ndarray
    path_id: np.ndarray
    patch_id: np.ndarray
    target: Mesh | None = None
    attrs: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        p = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(self.frames, dtype=np.float64).reshape(-1, 3, 3)
        s = p.shape[0]
        pid = np.asarray(self.path_id, dtype=np.int64).reshape(-1)
        cid = np.asarray(self.patch_id, dtype=np.int64).reshape(-1)
        if f.shape[0] != s or pid.shape[0] != s or cid.shape[0] != s:
            raise ValueError(f"ToolPoses: positions {p.shape}, frames {f.shape}, path_id "
                             f"{pid.shape}, patch_id {cid.shape} must agree in length")
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "frames", f)
        object.__setattr__(self, "path_id", pid)
        object.__setattr__(self, "patch_id", cid)

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def inclining(self) -> np.ndarray:
        return self.frames[:, :, 0]

    @property
    def facing(self) -> np.ndarray:
        return self.frames[:, :, 1]

    @property
    def aligning(self) -> np.ndarray:
        return self.frames[:, :, 2]

    def paths(self) -> list[np.ndarray]:
        """Sample indices of each toolpath, in order of first appearance."""
        _, first = np.unique(self.path_id, return_index=True)
        return [np.flatnonzero(self.path_id == self.path_id[i]) for i in np.sort(first)]

    def subset(self, idx) -> ToolPoses:
        idx = np.asarray(idx)
        return ToolPoses(self.positions[idx], self.frames[idx], self.path_id[idx],
                         self.patch_id[idx], self.target, dict(self.attrs))


@dataclasses.dataclass(frozen=True, eq=False)
class LoopTool(PortType):
    """The wire loop tool, in its own tool frame T (origin = loop centre, the point placed on
    the surface by a ToolPoses sample).

    Tool axes match the pose frame columns: x_T = inclining (the handle rises along +x_T),
    y_T = facing (normal of the loop plane, the cutting direction), z_T = aligning (the loop's
    width). The origin is the deepest point of the cutting profile (the point a pose puts on the
    target surface); the profile spans z in [-width/2, width/2], x in [0, depth]; two wire
    legs close it above x = depth, meeting at the handle tip on the +x_T axis.

    loop (k, 3): wire centre-line points of the closed loop polygon (profile + legs, tool
        frame, metres, in the plane y = 0); the first point is not repeated at the end.
    handle (h, 3): sample points on the handle axis (for collision spheres, tool frame).
    centerline (c, 3): the cutting profile (open curve from (x,z) = (depth, -width/2) through
        the origin to (depth, +width/2), tool frame): the toolsurface is this curve swept.
    profile: "rectangular" | "triangular" | "semicircular".
    width, depth, wire_diameter, handle_size, handle_length: metres.
    mesh: triangle mesh of wire + handle in the tool frame, for pictures.
    offset (4, 4): transform tool0 (flange) -> tool frame T.
    """

    loop: np.ndarray
    handle: np.ndarray
    centerline: np.ndarray
    profile: str
    width: float
    depth: float
    wire_diameter: float = 0.001
    handle_size: float = 0.010
    handle_length: float = 0.12
    mesh: Mesh | None = None
    offset: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        object.__setattr__(self, "loop", np.asarray(self.loop, float).reshape(-1, 3))
        object.__setattr__(self, "handle", np.asarray(self.handle, float).reshape(-1, 3))
        object.__setattr__(self, "centerline", np.asarray(self.centerline, float).reshape(-1, 3))
        object.__setattr__(self, "offset", np.asarray(self.offset, float).reshape(4, 4))


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory(PortType):
    """Joint-space robot trajectory.

    q (T, 7): joint samples, radians: the 6 UR5 joints then the turntable angle.
    labels (T,) int: segment label per sample, index into SEGMENT_LABELS (0 free, 1 inter, 2 cut).
    path_id (T,) int: input toolpath of each sample (-1 for free transitions).
    times (T,) float: time stamp of each sample, seconds (times[0] = 0).
    safe (T,) bool: samples that passed the final collision / joint-limit check; the URScript
        export refuses unsafe samples.
    attrs: extras (patch id, program name, excluded paths, report figures, and "tool_xyz"
        (T, 3) tool positions in the base frame, used for the PNG and the URScript blends).
    """

    q: np.ndarray
    labels: np.ndarray
    path_id: np.ndarray
    times: np.ndarray
    safe: np.ndarray | None = None
    attrs: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        q = np.asarray(self.q, float).reshape(-1, 7)
        n = q.shape[0]
        lab = np.asarray(self.labels, np.int64).reshape(-1)
        pid = np.asarray(self.path_id, np.int64).reshape(-1)
        t = np.asarray(self.times, float).reshape(-1)
        safe = np.ones(n, bool) if self.safe is None else np.asarray(self.safe, bool).reshape(-1)
        if not (lab.shape[0] == pid.shape[0] == t.shape[0] == safe.shape[0] == n):
            raise ValueError("Trajectory: q, labels, path_id, times, safe must agree in length")
        for k, v in (("q", q), ("labels", lab), ("path_id", pid), ("times", t), ("safe", safe)):
            object.__setattr__(self, k, v)

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def label_names(self) -> list[str]:
        return [SEGMENT_LABELS[i] for i in self.labels]


@dataclasses.dataclass(frozen=True, eq=False)
class RobotCell(PortType):
    """The robot cell: UR5 (pinocchio model from example-robot-data), the loop tool on the
    flange, a turntable (7th joint) and the table. World = the controller's base frame.

    turntable_center (3,): top centre of the turntable = origin of the workpiece's object frame;
    turntable_axis (3,): unit rotation axis; turntable_radius/height: drum size (m); table_z:
    table surface height; q_rest (7,): rest pose; spheres_c (s,3) / spheres_r (s,) /
    spheres_link (s,): collision spheres in joint frames (link 7 = tool); q_lo, q_hi, v_max
    (7,): joint limits (rad) and speed limits (rad/s), turntable last. The kinematic model:
    :func:`fabflow.nodes.sculpt.robot.cell_model`.
    """

    tool: LoopTool
    turntable_center: np.ndarray
    turntable_axis: np.ndarray
    turntable_radius: float
    turntable_height: float
    table_z: float
    q_rest: np.ndarray
    spheres_c: np.ndarray
    spheres_r: np.ndarray
    spheres_link: np.ndarray
    q_lo: np.ndarray
    q_hi: np.ndarray
    v_max: np.ndarray

    def __getstate__(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)


@dataclasses.dataclass(frozen=True, eq=False)
class URScriptPrograms(PortType):
    """URScript program texts (one per chunk) with their names; written as .script files.

    verification: the export-time check (sculpt.urscript, :mod:`..verify`): figures, the
    verdict per patch (passed, reasons, smallest clearances) and ``exported_samples`` (indices
    into the input trajectory of the exported targets; -1: an inserted stop at rest); written
    beside the program as ``<name>.verification.json``."""

    programs: list
    names: list
    verification: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True, eq=False)
class PatchLayout(PortType):
    """The decomposition at a glance: the target mesh, one patch label per face (-1: not
    carved), the overlap count per face, and the snapped strokes. Written as JSON plus a PNG
    (patches in colours, strokes in black) and a face-coloured PLY."""

    mesh: Mesh
    labels: np.ndarray  # (m,) patch index of each face before the overlap (-1 not carved)
    cover: np.ndarray  # (m,) number of patches (with overlap) containing each face
    strokes: list = dataclasses.field(default_factory=list)  # snapped (k, 3) per stroke
    groups: list = dataclasses.field(default_factory=list)  # stroke ids per patch


@dataclasses.dataclass(frozen=True, eq=False)
class StylePreview(PortType):
    """Paths and frame axes of all patches over the target (PNG + JSON summary)."""

    mesh: Mesh
    labels: np.ndarray  # (m,) patch per face or empty
    paths: list  # (k, 3) per path
    path_patch: list  # patch index per path
    origins: np.ndarray  # (a, 3) frame origins drawn
    frames: np.ndarray  # (a, 3, 3) their frames (columns n, f, a)
    axis_length: float = 0.006
    title: str = ""
    view: tuple = (50.0, -70.0)
    summary: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True, eq=False)
class DeviationField(ScalarField):
    """The signed deviation (m) of a carved surface from its target, one value per vertex of
    the carved surface (``mesh``): positive where clay is left outside the target (under-cut),
    negative where the cut went into it (over-cut). ``tolerance`` (m): the coverage tolerance,
    marked on the picture's legend. A ScalarField everywhere one is taken; its picture is the
    carved clay in a diverging colour map with a legend in mm, beside a PLY with the same
    vertex colours and the deviation (mm) as the vertex quality."""

    tolerance: float = 0.001
