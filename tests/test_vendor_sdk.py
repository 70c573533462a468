"""The vendor's own Python SDK (PyPI ``robotic-arm`` 1.1.6, module ``Robotic_Arm``) drives a
real ``facewash arm-sim`` subprocess on 127.0.0.1, for both simulated models: every call must
return 0, and the simulator's session log must keep the protocol rules (hw_rules)."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from facewash.hardware.arm_models import model_by_name
from facewash.hardware.protocol_rules import RuleLimits, check_session
from facewash.hardware.session_log import read_log
from facewash.robot.kinematics import fk_flange

sdk = pytest.importorskip("Robotic_Arm.rm_robot_interface")

Q0_DEG = [0.0, -20.0, 100.0, 0.0, 70.0, 0.0]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(params=["6F", "B"])
def arm_sim(request, tmp_path: Path):
    """``facewash arm-sim --model M`` as a subprocess; yields (model, port, log path)."""
    model = request.param
    port = _free_port()
    log = tmp_path / "arm_sim.jsonl"
    cmd = [
        sys.executable, "-m", "facewash.cli", "arm-sim", "--port", str(port),
        "--model", model, "--speed-factor", "2", "--log", str(log),
        "--q0", ",".join(str(v) for v in Q0_DEG),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()  # the banner, once the server listens
        assert f"127.0.0.1:{port}" in line, line + proc.stderr.read()
        yield model, port, log
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _ok(ret) -> object:
    """An SDK return (code or (code, data)) must be 0; returns the data."""
    code, data = (ret if isinstance(ret, tuple) else (ret, None))[:2]
    assert code == 0, f"SDK call returned {code}"
    return data


def _call(fn, *args) -> object:
    """One SDK call, 30 ms after the previous one: a script must keep the documented query
    spacing (>= 20 ms between state queries; the SDK itself queries the state right after a
    blocking move's ack)."""
    time.sleep(0.030)
    return _ok(fn(*args))


def _canfd_stream(arm, q0_deg: list[float], seconds: float = 2.0, period: float = 0.01) -> int:
    """A ``seconds`` long movej_canfd stream (a 5 deg sine on joint 1) at ``period`` s;
    the first frame is the current pose (the documented rule)."""
    n = int(round(seconds / period))
    t0 = time.perf_counter()
    for k in range(n):
        q = list(q0_deg)
        q[0] += 5.0 * math.sin(math.pi * k / n) ** 2
        _ok(arm.rm_movej_canfd(q, True, 0, 0, 0))
        time.sleep(max(0.0, t0 + (k + 1) * period - time.perf_counter()))
    return n


def test_vendor_sdk_drives_arm_sim(arm_sim) -> None:
    model, port, log = arm_sim
    arm = sdk.RoboticArm(sdk.rm_thread_mode_e.RM_TRIPLE_MODE_E)
    handle = arm.rm_create_robot_arm("127.0.0.1", port, level=3)
    assert handle.id > 0, "the SDK's handshake failed"
    info = _call(arm.rm_get_arm_software_info)
    assert info["product_version"].startswith(f"RM65-{model}")
    # state and joints, in the SDK's units (deg, m, rad)
    state = _call(arm.rm_get_current_arm_state)
    assert np.allclose(state["joint"][:6], Q0_DEG, atol=1e-3)
    X = fk_flange(np.deg2rad(Q0_DEG)) @ model_by_name(model).X_E6F_E()
    assert np.allclose(state["pose"][:3], X[:3, 3], atol=2e-6)
    assert np.allclose(_call(arm.rm_get_joint_degree)[:6], Q0_DEG, atol=1e-3)
    # blocking movej to completion, then a blocking movel 2 cm down
    q1 = [5.0, -15.0, 95.0, 0.0, 70.0, 0.0]
    _call(arm.rm_movej, q1, 20, 0, 0, 1)
    assert np.allclose(_call(arm.rm_get_joint_degree)[:6], q1, atol=1e-2)
    pose = _call(arm.rm_get_current_arm_state)["pose"]
    goal = list(pose)
    goal[2] -= 0.02
    _call(arm.rm_movel, goal, 20, 0, 0, 1)
    assert abs(_call(arm.rm_get_current_arm_state)["pose"][2] - goal[2]) < 1e-5
    # a slow blocking movej (~1.7 s): the SDK polls get_arm_current_trajectory meanwhile
    q2 = list(_call(arm.rm_get_joint_degree)[:6])
    q2[0] += 20.0
    _call(arm.rm_movej, q2, 5, 0, 0, 1)
    assert abs(_call(arm.rm_get_joint_degree)[0] - q2[0]) < 1e-2
    # the real-time push: the SDK's own UDP listener and callback receive states
    udp_port = _free_port()
    got: list[list[float]] = []
    lock = threading.Lock()

    def on_state(data) -> None:
        d = data.to_dict()
        if d["errCode"] == 0:
            with lock:
                got.append(list(d["joint_status"]["joint_position"])[:6])

    cb = sdk.rm_realtime_arm_state_callback_ptr(on_state)
    arm.rm_realtime_arm_state_call_back(cb)
    fc = 0 if model_by_name(model).force_sensor else -1
    _call(
        arm.rm_set_realtime_push, sdk.rm_realtime_push_config_t(1, True, udp_port, fc, "127.0.0.1")
    )
    push = _call(arm.rm_get_realtime_push)
    assert push["enable"] and push["port"] == udp_port
    # a 2 s movej_canfd stream from the current pose
    q_now = _call(arm.rm_get_joint_degree)[:6]
    _canfd_stream(arm, q_now)
    time.sleep(0.1)
    with lock:
        pushed = np.array(got)
    assert len(pushed) > 50, "the SDK's callback received too few pushed states"
    assert np.max(pushed[:, 0]) > q_now[0] + 4.0  # the stream shows in the pushed joints
    # tool and work frames
    _call(arm.rm_set_manual_tool_frame, sdk.rm_frame_t("brush", [0, 0, 0.1, 0, 0, 0], 0.2, 0, 0, 0))
    _call(arm.rm_change_tool_frame, "brush")
    assert _call(arm.rm_get_current_tool_frame)["name"] == "brush"
    _call(arm.rm_set_manual_work_frame, "table", [0.1, 0, 0, 0, 0, 0])
    _call(arm.rm_change_work_frame, "table")
    assert _call(arm.rm_get_current_work_frame)["name"] == "table"
    _call(arm.rm_change_work_frame, "World")
    _call(
        arm.rm_set_realtime_push, sdk.rm_realtime_push_config_t(1, False, udp_port, fc, "127.0.0.1")
    )
    _call(arm.rm_set_arm_stop)
    _call(arm.rm_delete_robot_arm)
    time.sleep(0.2)  # the last replies reach the log
    events = read_log(log)
    # the simulator's receive times carry its threads' scheduling (GIL switch interval 5 ms)
    report = check_session(events, RuleLimits(generation=3, tolerance=0.010))
    assert report.violations == [], report.text()
    assert report.counts["movej_canfd"] >= 190 and report.counts["acked"] > 20
    polled = [
        e["msg"]["type"]
        for e in events
        if e["dir"] == "tx" and e["msg"].get("state") == "arm_current_trajectory"
    ]
    assert "movej" in polled  # answered while the blocking movej ran
    if os.environ.get("FACEWASH_SDK_DEBUG"):
        print(report.text())
