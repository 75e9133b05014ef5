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
import json
from pathlib import Path
from typing import ClassVar

import numpy as np

from fabflow.engine.types import PortType
from fabflow.nodes.types import Mesh

__all__ = ["ToolPoses", "LoopTool", "Trajectory", "SEGMENT_LABELS"]

#: segment labels of trajectory samples (Trajectory.labels holds their indices)
SEGMENT_LABELS = ("free", "inter", "cut")


def _render():
    try:
        from fabflow.nodes.viz import render
    except ImportError:  # picture module is optional for the codecs
        return None
    return render


def _tolist(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, dict):
        return {k: _tolist(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_tolist(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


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

    file_ext: ClassVar[str] = ".json"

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

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        path.write_text(json.dumps({
            "positions": self.positions.tolist(), "frames": self.frames.tolist(),
            "path_id": self.path_id.tolist(), "patch_id": self.patch_id.tolist(),
            "attrs": _tolist(self.attrs),
        }))
        files = [path]
        if self.target is not None:
            files += self.target.write(path.with_suffix(".target.ply"))
        render = _render()
        if render is not None and len(self) > 0:
            try:
                files.append(self._picture(render, path.with_suffix(".png")))
            except Exception:  # pictures never break the data file
                pass
        return files

    def _picture(self, render, png: Path) -> Path:
        """The target cropped around the poses (pale), the toolpaths in colours, and the frames
        as three short axes every few samples: inclining red, facing green, aligning blue."""
        P = self.positions
        lo, hi = P.min(0), P.max(0)
        ext = float(np.max(hi - lo)) if len(P) > 1 else 0.02
        pad = 0.1 * ext + 0.005
        V = np.zeros((0, 3))
        F = np.zeros((0, 3), int)
        if self.target is not None and self.target.n_faces:
            V, F0 = self.target.vertices, self.target.faces
            c = V[F0].mean(1)
            F = F0[np.all((c >= lo - pad) & (c <= hi + pad), axis=1)]
        paths = self.paths()
        lines, colors = [], []
        pal = ("#444444", "#8c564b", "#9467bd", "#e377c2", "#7f7f7f", "#17becf")
        for k, ix in enumerate(paths):
            lines.append(P[ix])
            colors.append(pal[k % len(pal)])
        # about 100 frames over the whole set, at least the ends of every path
        step = max(1, len(self) // 100)
        sel = np.unique(np.concatenate([np.concatenate([ix[::step], ix[-1:]]) for ix in paths]))
        L = float(self.attrs.get("arrow_length", 0.0)) or 0.25 * float(
            self.attrs.get("tool_width", 0.02))
        L = min(L, 0.06 * ext) if ext > 0 else L
        for j, col in enumerate(("#d62728", "#2ca02c", "#1f77b4")):
            for i in sel:
                lines.append(np.stack([P[i], P[i] + L * self.frames[i, :, j]]))
                colors.append(col)
        rgba = np.tile([0.85, 0.85, 0.88, 1.0], (len(F), 1))
        n_p = len(np.unique(self.patch_id))
        title = ((f"patch {int(self.patch_id[0])}: " if n_p == 1 else f"{n_p} patches: ")
                 + f"{len(self)} tool poses, {len(paths)} paths; "
                 + "inclining red, facing green, aligning blue")
        return render.mesh_png(png, V, F, face_colors=rgba if len(F) else None, lines=lines,
                               line_colors=colors, title=title)

    @classmethod
    def read(cls, path: Path) -> ToolPoses:
        d = json.loads(Path(path).read_text())
        tgt = Path(path).with_suffix(".target.ply")
        target = Mesh.read(tgt) if tgt.exists() else None
        return cls(np.asarray(d["positions"], float), np.asarray(d["frames"], float),
                   np.asarray(d["path_id"], int), np.asarray(d["patch_id"], int), target,
                   d.get("attrs", {}))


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

    file_ext: ClassVar[str] = ".json"

    def __post_init__(self) -> None:
        object.__setattr__(self, "loop", np.asarray(self.loop, float).reshape(-1, 3))
        object.__setattr__(self, "handle", np.asarray(self.handle, float).reshape(-1, 3))
        object.__setattr__(self, "centerline", np.asarray(self.centerline, float).reshape(-1, 3))
        object.__setattr__(self, "offset", np.asarray(self.offset, float).reshape(4, 4))

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        path.write_text(json.dumps({
            "loop": self.loop.tolist(), "handle": self.handle.tolist(),
            "centerline": self.centerline.tolist(), "profile": self.profile,
            "width": self.width, "depth": self.depth, "wire_diameter": self.wire_diameter,
            "handle_size": self.handle_size, "handle_length": self.handle_length,
            "offset": self.offset.tolist()}))
        files = [path]
        if self.mesh is not None:
            files += self.mesh.write(path.with_suffix(".ply"))
            render = _render()
            if render is not None:
                try:
                    files.append(render.mesh_png(path.with_suffix(".png"), self.mesh.vertices,
                                                 self.mesh.faces, title=f"loop tool "
                                                 f"({self.profile})"))
                except Exception:
                    pass
        return files

    @classmethod
    def read(cls, path: Path) -> LoopTool:
        d = json.loads(Path(path).read_text())
        ply = Path(path).with_suffix(".ply")
        mesh = Mesh.read(ply) if ply.exists() else None
        return cls(mesh=mesh, **d)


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

    file_ext: ClassVar[str] = ".json"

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

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        path.write_text(json.dumps({
            "q": self.q.tolist(), "labels": self.label_names(), "path_id": self.path_id.tolist(),
            "times": self.times.tolist(), "safe": self.safe.tolist(),
            "attrs": _tolist(self.attrs)}))
        files = [path]
        xyz = self.attrs.get("tool_xyz")
        xyz = None if xyz is None else np.asarray(xyz, float).reshape(-1, 3)
        if xyz is not None and len(xyz) == len(self):
            render = _render()
            if render is not None:
                try:
                    lines, colors = [], []
                    cuts = np.flatnonzero(np.diff(self.labels) != 0) + 1
                    for seg in np.split(np.arange(len(self)), cuts):
                        lo = max(seg[0] - 1, 0)
                        lines.append(xyz[lo:seg[-1] + 1])
                        colors.append(float(self.labels[seg[0]]))
                    files.append(render.mesh_png(path.with_suffix(".png"), np.zeros((0, 3)),
                                                 np.zeros((0, 3), int), lines=lines,
                                                 line_colors=colors, cmap="viridis",
                                                 title="tool path (free/inter/cut)"))
                except Exception:  # pictures never break the data file
                    pass
        else:
            xyz = None
        try:
            from fabflow.nodes.sculpt.urscript import trajectory_programs
        except ImportError:
            return files
        if len(self) and self.safe.all():
            progs = trajectory_programs(self, name=str(self.attrs.get("program", "fabflow_sculpt")),
                                        tool_xyz=xyz)
            for i, text in enumerate(progs):
                p = path.with_suffix(".script") if len(progs) == 1 else \
                    path.with_name(f"{path.stem}_{i:02d}.script")
                p.write_text(text)
                files.append(p)
        return files

    @classmethod
    def read(cls, path: Path) -> Trajectory:
        d = json.loads(Path(path).read_text())
        labels = [SEGMENT_LABELS.index(x) if isinstance(x, str) else int(x) for x in d["labels"]]
        return cls(np.asarray(d["q"], float), np.asarray(labels, int),
                   np.asarray(d["path_id"], int), np.asarray(d["times"], float),
                   np.asarray(d.get("safe", [True] * len(labels)), bool), d.get("attrs", {}))


@dataclasses.dataclass(frozen=True, eq=False)
class RobotCell(PortType):
    """The robot cell: UR5 (pinocchio model from example-robot-data), the loop tool on the
    flange, a turntable (7th joint) and the table. World = the controller's base frame.

    turntable_center (3,): top centre of the turntable = origin of the workpiece's object frame;
    turntable_axis (3,): unit rotation axis; turntable_radius/height: drum size (m); table_z:
    table surface height; q_rest (7,): rest pose; spheres_c (s,3) / spheres_r (s,) /
    spheres_link (s,): collision spheres in joint frames (link 7 = tool); q_lo, q_hi, v_max
    (7,): joint limits (rad) and speed limits (rad/s), turntable last.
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

    file_ext: ClassVar[str] = ".json"

    def model(self):
        """The kinematic model (fabflow.nodes.sculpt.robot.RobotModel), cached per object."""
        m = self.__dict__.get("_model")
        if m is None:
            from fabflow.nodes.sculpt.robot import RobotModel

            m = RobotModel(self.tool, np.asarray(self.turntable_center, float),
                           np.asarray(self.turntable_axis, float), float(self.turntable_radius),
                           float(self.turntable_height), float(self.table_z),
                           q_rest=np.asarray(self.q_rest, float),
                           spheres_c=np.asarray(self.spheres_c, float),
                           spheres_r=np.asarray(self.spheres_r, float),
                           spheres_link=np.asarray(self.spheres_link, int),
                           q_lo=np.asarray(self.q_lo, float), q_hi=np.asarray(self.q_hi, float),
                           v_max=np.asarray(self.v_max, float))
            object.__setattr__(self, "_model", m)
        return m

    def __getstate__(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        d = {f.name: _tolist(getattr(self, f.name)) for f in dataclasses.fields(self)
             if f.name != "tool"}
        path.write_text(json.dumps(d))
        return [path, *self.tool.write(path.with_name(path.stem + ".tool.json"))]

    @classmethod
    def read(cls, path: Path) -> RobotCell:
        path = Path(path)
        d = json.loads(path.read_text())
        tool = LoopTool.read(path.with_name(path.stem + ".tool.json"))
        return cls(tool=tool, **{k: (np.asarray(v) if isinstance(v, list) else v)
                                 for k, v in d.items()})


@dataclasses.dataclass(frozen=True, eq=False)
class URScriptPrograms(PortType):
    """URScript program texts (one per chunk) with their names; written as .script files."""

    programs: list
    names: list

    file_ext: ClassVar[str] = ".script"

    def write(self, path: Path) -> list[Path]:
        path = Path(path)
        if len(self.programs) == 1:
            path.write_text(self.programs[0])
            return [path]
        out = []
        for n, text in zip(self.names, self.programs, strict=True):
            p = path.with_name(f"{path.stem}_{n}.script")
            p.write_text(text)
            out.append(p)
        return out

    @classmethod
    def read(cls, path: Path) -> URScriptPrograms:
        text = Path(path).read_text()
        first = text.splitlines()[0]
        return cls([text], [first[4:].split("(")[0]])
