"""URScript export of a planned Trajectory.

Only a :class:`~.verify.Verified` trajectory is exported (the independent export-time check of
:mod:`.verify`: refused patches are not in it), and only an unchanged exported program is sent.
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

import hashlib
import socket

import numpy as np

from .verify import Verified

__all__ = ["trajectory_programs", "send_program", "TurntableProtocol", "program_is_verified"]

_VERIFIED_TAG = "# fabflow-verified "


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


def _body_digest(body: list[str]) -> str:
    return hashlib.blake2b("\n".join(body).encode(), digest_size=16).hexdigest()


def trajectory_programs(verified: Verified, name: str = "fabflow_sculpt", *,
                        acc: float = 1.4, max_targets: int = 1000,
                        turntable: TurntableProtocol | None = None,
                        blend_fraction: float = 0.4, blend_max: float = 0.005) -> list[str]:
    """URScript program texts for a verified trajectory (several when longer than
    ``max_targets``).

    verified: the result of :func:`~.verify.verify_trajectory` (nothing else is accepted:
    a trajectory is exported only as its independent export-time check left it, refused
    patches cut out). The move times are the verified ones (cutting speed, joint-speed limits;
    see :func:`~.verify.move_times`); blend radii come from the tool positions. Each program
    carries a ``# fabflow-verified`` line with a digest of its body, which
    :func:`send_program` checks.
    """
    if not isinstance(verified, Verified):
        raise ValueError("trajectory_programs exports only a verified trajectory (the result "
                         "of verify_trajectory), not a bare Trajectory: verify it against the "
                         "stock and the cell first")
    if not verified.matches():
        raise ValueError("the verified trajectory was changed after its verification; "
                         "verify it again")
    if not name.isidentifier():
        raise ValueError(f"program name {name!r} must be a URScript identifier")
    if not (0 < blend_fraction < 0.5):
        raise ValueError("blend_fraction must be below one half")
    traj = verified.trajectory
    tt = turntable or TurntableProtocol()
    q = np.asarray(traj.q, float)
    pid = np.asarray(traj.path_id)
    T = len(q)
    if T == 0:
        return []
    dt = np.asarray(verified.dt, float)
    free_speed = float(verified.figures.get("free_speed", 1.0))
    xyz = np.asarray(verified.tool_xyz, float)
    r = np.zeros(T)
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
        body.insert(0, f"{_VERIFIED_TAG}{_body_digest(body)}")
        progs.append("\n".join([f"def {pname}():"] + ["  " + ln for ln in body] + ["end", ""]))
    return progs


def program_is_verified(text: str) -> bool:
    """True when ``text`` is one program of :func:`trajectory_programs`, unchanged."""
    lines = text.splitlines()
    if len(lines) < 3 or not lines[0].startswith("def ") or lines[-1] != "end":
        return False
    body = [ln[2:] for ln in lines[1:-1]]
    if not body[0].startswith(_VERIFIED_TAG):
        return False
    return body[0][len(_VERIFIED_TAG):] == _body_digest(body[1:])


def send_program(text: str, host: str = "127.0.0.1", port: int = 30002,
                 timeout: float = 2.0, read_reply: bool = True) -> bytes:
    """Send a program to a controller's secondary interface (default port 30002) and read
    whatever it replies before closing (empty when nothing comes within ``timeout``).

    Only an unchanged program of :func:`trajectory_programs` (verified at export) is sent."""
    if not program_is_verified(text):
        raise ValueError("refusing to send a program that is not an unchanged export of "
                         "trajectory_programs (its '# fabflow-verified' digest is missing or "
                         "does not match its body)")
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
