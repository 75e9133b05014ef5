"""URScript export: structure, speeds, blends, chunking, turntable protocol, loopback send."""

import re
import socket
import threading

import numpy as np
import pytest

from fabflow.nodes.sculpt.types import Trajectory
from fabflow.nodes.sculpt.urscript import TurntableProtocol, send_program, trajectory_programs
from fabflow.nodes.sculpt.verify import Verified, move_times, trajectory_digest


def _verified(tr, xyz, cut_speed=0.05, joint_speed_limit=3.0):
    """A Verified value for the formatting tests (the program layout does not depend on the
    cell; verification itself is tested in test_verify.py)."""
    dt = move_times(tr.q, tr.labels, tr.path_id, xyz, tr.times, cut_speed, 1.0,
                    joint_speed_limit)
    return Verified(tr, dt, xyz, [], {"free_speed": 1.0}, trajectory_digest(tr, dt))


def _traj(n_cut=20, turn=True, safe=True):
    # free (4) -> cut path 0 (n_cut) -> free (4) -> cut path 1 (n_cut) -> free (2)
    rows = []  # (q6, label, path, xyz, theta)
    t36 = np.deg2rad(36.0)
    for k in range(4):
        rows.append(([0.1 * k, -1.5, 1.5, -1.5, -1.5, 0], 0, -1, [0.3, 0.1 * k, 0.3], 0.0))
    for p in range(2):
        for i in range(n_cut):
            rows.append(([0.4 + 0.005 * i, -1.4, 1.4, -1.5, -1.5, 0.0], 2, p,
                         [0.4 + 0.004 * i, 0.1 * p, 0.1], t36 * p))
        if p == 0:
            for k in range(4):
                rows.append(([0.5 - 0.05 * k, -1.5, 1.5, -1.5, -1.5, 0], 0, -1,
                             [0.35, 0.05 * k, 0.3], 0.0 if k < 2 or not turn else t36))
    for k in range(2):
        rows.append(([0.2, -1.5, 1.5, -1.5, -1.5, 0], 0, -1, [0.3, 0.0, 0.3 + 0.1 * k],
                     t36 if turn else 0.0))
    q = np.array([r[0] for r in rows])
    Q = np.column_stack([q, [r[4] for r in rows]])
    t = np.arange(len(Q)) * 0.1
    tr = Trajectory(Q, [r[1] for r in rows], [r[2] for r in rows], t, np.full(len(Q), safe))
    return tr, np.array([r[3] for r in rows])


def _movej(text):
    return re.findall(r"movej\(\[([^\]]*)\], a=([\d.]+), v=([\d.]+)(?:, t=([\d.]+))?, r=([\d.]+)\)",
                      text)


def test_program_structure_and_speeds():
    tr, xyz = _traj()
    (prog,) = trajectory_programs(_verified(tr, xyz), "carve_a")
    lines = prog.splitlines()
    assert lines[0] == "def carve_a():" and lines[-1] == "end"
    assert all(ln.startswith("  ") for ln in lines[1:-1])
    moves = _movej(prog)
    assert lines[1].startswith("  # fabflow-verified ")
    assert len(moves) == len(tr)
    for i, (qs, _a, _v, t, r) in enumerate(moves):
        q = np.array([float(x) for x in qs.split(",")])
        assert q.shape == (6,)
        np.testing.assert_allclose(q, tr.q[i, :6], atol=1e-6)
        if i == 0:
            continue
        t = float(t)
        cutting = tr.labels[i] and tr.labels[i - 1] and tr.path_id[i] == tr.path_id[i - 1]
        step = np.linalg.norm(xyz[i] - xyz[i - 1])
        if cutting:
            assert 0.03 <= step / t <= 0.08 + 1e-9  # 3-8 cm/s held by t
        else:
            assert np.abs(tr.q[i, :6] - tr.q[i - 1, :6]).max() / t <= 1.0 + 1e-3  # <= 1 rad/s
        # blend below half the neighbouring spacings
        if 0 < i < len(tr) - 1:
            gaps = [np.linalg.norm(xyz[i] - xyz[i - 1]), np.linalg.norm(xyz[i + 1] - xyz[i])]
            assert float(r) < 0.5 * min(gaps) + 1e-12
    # one turntable call between the toolpaths, +36 degrees
    assert prog.count("rotate_turntable(") == 1 and "rotate_turntable(36.0000)" in prog


def test_digital_output_protocol_and_chunks():
    tr, xyz = _traj(n_cut=30)
    tt = TurntableProtocol("digital_output", step_pin=2, dir_pin=3)
    progs = trajectory_programs(_verified(tr, xyz), "job", max_targets=30, turntable=tt)
    assert len(progs) >= 2
    assert all(p.startswith("def job_") and p.rstrip().endswith("end") for p in progs)
    text = "".join(progs)
    assert "while fabflow_i < 20:" in text  # 36 deg / 1.8 deg per step
    assert "set_standard_digital_out(3, True)" in text
    assert sum(len(_movej(p)) for p in progs) >= len(tr)


def test_refuses_unverified_changed_and_bad_params():
    tr, xyz = _traj()
    with pytest.raises(ValueError, match="verified"):
        trajectory_programs(tr)  # a bare Trajectory, even one flagged safe
    v = _verified(tr, xyz)
    v.trajectory.q[5, 0] += 0.3  # changed after its verification
    with pytest.raises(ValueError, match="changed after"):
        trajectory_programs(v)
    with pytest.raises(ValueError):
        trajectory_programs(_verified(tr, xyz), name="bad name")
    with pytest.raises(ValueError):
        TurntableProtocol("function", function="rm -rf")


def test_send_to_loopback_listener():
    tr, xyz = _traj()
    (prog,) = trajectory_programs(_verified(tr, xyz), "loop_test")
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    got = []

    def serve():
        conn, _ = srv.accept()
        with conn:
            buf = b""
            conn.sendall(b"ok\n")
            while True:
                chunk = conn.recv(65536)
                if not chunk:
                    break
                buf += chunk
            got.append(buf)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    reply = send_program(prog, host="127.0.0.1", port=port, timeout=2.0)
    th.join(5)
    srv.close()
    assert reply == b"ok\n"
    assert got and got[0].decode() == prog
    # an edited program (or one not made by trajectory_programs) is not sent
    with pytest.raises(ValueError, match="fabflow-verified"):
        send_program(prog.replace("movej([", "movej([1.0+", 1), host="127.0.0.1", port=port)
    with pytest.raises(ValueError, match="fabflow-verified"):
        send_program("def x():\n  movej([0, 0, 0, 0, 0, 0])\nend\n", port=port)


def test_cut_moves_respect_joint_speed_limit():
    tr, xyz = _traj()
    q = tr.q.copy()
    q[10, 0] += 0.5  # a cut step that needs a fast joint motion
    tr2 = Trajectory(q, tr.labels, tr.path_id, tr.times, tr.safe)
    (prog,) = trajectory_programs(_verified(tr2, xyz, joint_speed_limit=3.0))
    moves = _movej(prog)
    t = float(moves[10][3])
    assert np.abs(q[10, :6] - q[9, :6]).max() / t <= 3.0 + 1e-3
