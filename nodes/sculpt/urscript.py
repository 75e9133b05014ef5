"""URScript export of a planned Trajectory.

Each program is ``def name():`` in column 1, an indented body, ``end`` in column 1. Targets are
``movej([6 joints], a=..., v=..., t=..., r=...)``: cut and interface moves carry a per-segment
time ``t`` that holds the cutting speed (3-8 cm/s), free transitions a time that keeps the
leading joint at or below ``free_speed`` (1 rad/s). Blend radii stay below half the spacing
to the neighbouring waypoints and are 0 where the robot must stop (around turntable turns and
at the ends). Turntable rotations between toolpaths are calls to a configurable function or a
step/direction digital-output protocol (one pulse per 1.8 degree step). Long trajectories are
chunked into several programs (at most ``max_targets`` movej each); a new ``def`` sent to the
controller replaces the running one, so chunks are sent one after another, each once the
previous has finished (each chunk starts with a plain movej to its first target).
"""

from __future__ import annotations

import socket

import numpy as np

__all__ = ["trajectory_programs", "send_program", "TurntableProtocol"]


class TurntableProtocol:
    """How a turntable rotation is written: ``mode`` 'function' emits ``<function>(deg)``;
    'digital_output' pulses ``step_pin`` once per step with the direction on ``dir_pin``."""

    def __init__(self, mode: str = "function", function: str = "rotate_turntable",
                 step_pin: int = 0, dir_pin: int = 1, step_deg: float = 1.8,
                 pulse_s: float = 0.01) -> None:
        if mode not in ("function", "digital_output"):
            raise ValueError("turntable mode must be 'function' or 'digital_output'")
        if not function.isidentifier():
            raise ValueError(f"turntable function name {function!r} is not an identifier")
        self.mode, self.function = mode, function
        self.step_pin, self.dir_pin = int(step_pin), int(dir_pin)
        self.step_deg, self.pulse_s = float(step_deg), float(pulse_s)

    def lines(self, delta_deg: float) -> list[str]:
        if self.mode == "function":
            return [f"{self.function}({delta_deg:.4f})"]
        steps = int(round(abs(delta_deg) / self.step_deg))
        return [f"set_standard_digital_out({self.dir_pin}, {delta_deg > 0})",
                "fabflow_i = 0",
                f"while fabflow_i < {steps}:",
                f"  set_standard_digital_out({self.step_pin}, True)",
                f"  sleep({self.pulse_s})",
                f"  set_standard_digital_out({self.step_pin}, False)",
                f"  sleep({self.pulse_s})",
                "  fabflow_i = fabflow_i + 1",
                "end"]


def _fmt(q) -> str:
    return "[" + ", ".join(f"{v:.6f}" for v in q) + "]"


def trajectory_programs(traj, name: str = "fabflow_sculpt", *, tool_xyz=None,
                        cut_speed: float = 0.05, free_speed: float = 1.0, acc: float = 1.4,
                        max_targets: int = 1000, turntable: TurntableProtocol | None = None,
                        blend_fraction: float = 0.4, blend_max: float = 0.005,
                        joint_speed_limit: float = 3.0,
                        allow_unsafe: bool = False) -> list[str]:
    """URScript program texts for a Trajectory (several when longer than ``max_targets``).

    tool_xyz (T, 3): tool positions (world) for cutting times and blend radii; without it the
    trajectory's own time stamps are used and blends are 0. A cutting move that would need a
    joint faster than ``joint_speed_limit`` (rad/s; the UR5's limit is about 3.15) is slowed
    down (the cut is then slower than ``cut_speed`` there, never faster).
    """
    if not name.isidentifier():
        raise ValueError(f"program name {name!r} must be a URScript identifier")
    if not (0.03 <= cut_speed <= 0.08):
        raise ValueError(f"cut_speed {cut_speed} m/s outside the 3-8 cm/s range")
    if not (0 < free_speed <= 1.0):
        raise ValueError("free_speed must be in (0, 1] rad/s")
    if not (0 < blend_fraction < 0.5):
        raise ValueError("blend_fraction must be below one half")
    safe = np.asarray(traj.safe, bool)
    if not allow_unsafe and not safe.all():
        bad = np.flatnonzero(~safe)
        raise ValueError(f"trajectory has {len(bad)} unsafe samples (first: {bad[:10].tolist()})"
                         "; refusing to export them")
    tt = turntable or TurntableProtocol()
    q = np.asarray(traj.q, float)
    lab = np.asarray(traj.labels)
    pid = np.asarray(traj.path_id)
    T = len(q)
    if T == 0:
        return []
    times = np.asarray(traj.times, float)
    # per-move time and blend radius for target i (move from i-1 to i)
    dt = np.zeros(T)
    r = np.zeros(T)
    xyz = None if tool_xyz is None else np.asarray(tool_xyz, float)
    for i in range(1, T):
        dq = np.abs(q[i, :6] - q[i - 1, :6])
        cutting = lab[i] != 0 and lab[i - 1] != 0 and pid[i] == pid[i - 1]
        if cutting:
            if xyz is not None:
                dt[i] = np.linalg.norm(xyz[i] - xyz[i - 1]) / cut_speed
            else:
                dt[i] = times[i] - times[i - 1]
            dt[i] = max(dt[i], dq.max() / joint_speed_limit)
        else:
            dt[i] = dq.max() / free_speed
        dt[i] = max(dt[i], dq.max() / free_speed if not cutting else 0.0, 0.008)
    if xyz is not None:
        gap = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
        for i in range(1, T - 1):
            r[i] = min(blend_max, blend_fraction * min(gap[i - 1], gap[i]))
    turn = np.zeros(T, bool)
    turn[1:] = np.abs(np.diff(q[:, 6])) > 1e-9
    r[np.flatnonzero(turn) - 1] = 0.0  # stop before the table turns
    r[turn] = 0.0
    r[-1] = 0.0
    # chunk at path starts
    chunks, start, count = [], 0, 0
    for i in range(T):
        count += 1
        new_path = i > 0 and pid[i] >= 0 and pid[i - 1] < 0
        if count > max_targets and (new_path or count > 2 * max_targets):
            chunks.append((start, i))
            start, count = i, 1
    chunks.append((start, T))
    progs = []
    for c, (a, b) in enumerate(chunks):
        pname = name if len(chunks) == 1 else f"{name}_{c:02d}"
        body = [f'textmsg("{pname}: {b - a} targets")']
        first = a
        body.append(f"movej({_fmt(q[first, :6])}, a={acc}, v={free_speed}, r=0)")
        for i in range(first + 1, b):
            if turn[i]:
                body += tt.lines(float(np.rad2deg(q[i, 6] - q[i - 1, 6])))
            rr = 0.0 if i == b - 1 else r[i]
            body.append(f"movej({_fmt(q[i, :6])}, a={acc}, v={free_speed}, t={dt[i]:.4f}, "
                        f"r={rr:.4f})")
        progs.append("\n".join([f"def {pname}():"] + ["  " + ln for ln in body] + ["end", ""]))
    return progs


def send_program(text: str, host: str = "127.0.0.1", port: int = 30002,
                 timeout: float = 2.0, read_reply: bool = True) -> bytes:
    """Send a program to a controller's secondary interface (default port 30002) and read
    whatever it replies before closing (empty when nothing comes within ``timeout``)."""
    with socket.create_connection((host, port), timeout=timeout) as s:
        s.sendall(text.encode("utf-8"))
        reply = b""
        if read_reply:
            try:
                reply = s.recv(4096)
            except TimeoutError:
                pass
        s.shutdown(socket.SHUT_WR)
    return reply
