"""Scripted plan execution against the protocol-level arm simulator on 127.0.0.1.

A small valid plan is built from real kinematics (pose columns = FK of the joints with the
tool); the simulator runs planned moves 10x faster than the real arm so each test is short.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hw_rules import arm_sim_rules, far_head_cloud  # noqa: F401

from facewash.hardware.arm_sim import ArmSimConfig, ArmSimServer, Fault, parse_fault
from facewash.hardware.execute import ExecuteConfig, execute_plan, resample_joints
from facewash.hardware.plan_file import PlanRefused, sha256_file, write_joint_plan
from facewash.hardware.protocol import joints_from_wire
from facewash.hardware.session_log import read_log
from facewash.io.plan_digest import write_plan_digest
from facewash.robot.kinematics import fk_flange_batch
from facewash.robot.tool import ToolConfig

Q_A = np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])
X_ET = ToolConfig().X_ET()


def joint_path(
    duration: float = 0.6, dt: float = 0.05, amp: float = 0.15, planner_limits: bool = True
) -> tuple:
    """A smooth joint path starting (and ending) near Q_A. Raw: peak speed ~0.8 rad/s at the
    defaults. With ``planner_limits`` (the plans execute re-verifies must keep the planner's
    limits) it is sampled every 10 ms and its amplitude scaled down until the TCP is at most
    40 mm/s (the planner's limit near the face is 50 mm/s)."""
    dirs = np.array([1.0, 0.5, -0.7, 0.8, -0.6, 1.0])
    if planner_limits:
        dt = min(dt, 0.01)
    t = np.arange(0.0, duration + 1e-9, dt)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)  # 0 -> 1, zero speed at both ends
    q = Q_A + amp * s[:, None] * dirs
    if planner_limits:
        p = (fk_flange_batch(q) @ X_ET)[:, :3, 3]
        v = np.max(np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t))
        if v > 0.04:
            q = Q_A + amp * (0.04 / v) * s[:, None] * dirs
    return t, q


def save_meta(p: Path, meta: dict) -> None:
    """Rewrite plan.json and its digest plan.sha256 (as anyone editing the plan could)."""
    (p / "plan.json").write_text(json.dumps(meta))
    (p / "plan.sha256").unlink()
    write_plan_digest(p)


@pytest.fixture()
def plan_dir(tmp_path: Path) -> Path:
    return write_joint_plan(
        tmp_path / "plan", {"forehead": joint_path()}, X_ET, face_B=far_head_cloud()
    )


def sim(faults=(), **kw) -> ArmSimServer:
    cfg = ArmSimConfig(q_initial=Q_A + 0.1, speed_factor=10.0, **kw)
    return ArmSimServer("127.0.0.1", 0, cfg, faults).start()


FAST = ExecuteConfig(completion_margin=1.0, reply_timeout=1.0)
NO_VIA = ExecuteConfig(completion_margin=1.0, reply_timeout=1.0, via_poses=())


def check_log_complete(report, server: ArmSimServer) -> list[dict]:
    """The log exists, starts and ends the session, and holds every message the arm got."""
    ev = read_log(report.log_path)
    notes = [e["msg"]["event"] for e in ev if e["dir"] == "note"]
    assert notes[0] == "session_start" and notes[-1] == "session_end"
    tx = [e["msg"] for e in ev if e["dir"] == "tx"]
    it = iter(tx)
    assert all(any(m == x for x in it) for m in server.received), "arm got a message not logged"
    assert any(e["dir"] == "rx" for e in ev)
    assert all(isinstance(e["t"], float) for e in ev)
    return ev


@pytest.mark.parametrize("period", [0.01, 0.02])  # high-follow 10 ms, low-follow 20 ms
def test_region_executes_and_measured_trajectory_matches_plan(plan_dir: Path, period) -> None:
    t, q = joint_path()
    cfg = ExecuteConfig(
        completion_margin=1.0, reply_timeout=1.0, period=period, follow=period <= 0.01
    )
    with sim() as server:
        report = execute_plan(plan_dir, *server.address, move=True, config=cfg)
        q_end = server.q
        t_h, q_h = server.history()
        canfd = server.commands("movej_canfd")
        n_canfd = len(canfd)
        t_canfd = server.command_times("movej_canfd")
        tool = server.commands("set_manual_tool_frame")
    assert report.ok, report.message
    (reg,) = report.regions
    assert reg.executed and reg.name == "forehead"
    qs = resample_joints(t, q, period)
    # the stream starts with the measured pose (the documented rule), then the plan's frames
    assert n_canfd == len(qs) + 1 and len(qs) == reg.frames
    assert np.allclose(joints_from_wire(canfd[1]["joint"]), qs[0], atol=1e-4)
    assert np.max(np.abs(joints_from_wire(canfd[0]["joint"]) - qs[0])) < FAST.settle_tol * 3
    assert all(m["follow"] is (period <= 0.01) for m in canfd)
    # the tool frame sent is the plan's (um on the wire)
    assert tool and tool[0]["tool_pose"][:3] == [0, 0, int(round(X_ET[2, 3] * 1e6))]
    # measured (polled) joints follow the commanded ones closely and end at the last sample
    assert reg.q_measured.shape[0] >= 5  # polled every ~20 ms by the tracking monitor
    assert reg.max_tracking_error < np.deg2rad(1.0)
    assert np.max(np.abs(q_end - q[-1])) < FAST.settle_tol
    # every state the simulated arm passed through while streaming lies on the planned path
    dense = resample_joints(t, q, 0.001)
    late = q_h[t_h >= t_canfd[0]]
    assert len(late) > 10
    d = np.min(np.max(np.abs(late[:, None, :] - dense[None, :, :]), axis=2), axis=1)
    assert np.max(d) < np.deg2rad(0.5)
    ev = check_log_complete(report, server)
    n_tx = sum(1 for e in ev if e["dir"] == "tx" and e["msg"]["command"] == "movej_canfd")
    assert n_tx == len(qs) + 1


def test_dry_run_moves_nothing_and_each_session_gets_a_new_log(plan_dir: Path) -> None:
    with sim() as server:
        q0 = server.q
        r1 = execute_plan(plan_dir, *server.address)
        r2 = execute_plan(plan_dir, *server.address)
        moves = [m for m in server.received if m["command"].startswith("move")]
        q1 = server.q
    assert r1.ok and r1.dry_run and "no motion" in r1.message
    assert not moves and np.array_equal(q0, q1)
    assert r1.log_path != r2.log_path and r1.log_path.exists() and r2.log_path.exists()
    (reg,) = r1.regions
    assert not reg.executed and reg.approach_joint_distance == pytest.approx(0.1, abs=1e-5)
    # the plan's own files are untouched
    meta = json.loads((plan_dir / "plan.json").read_text())
    for rel, h in meta["files"].items():
        assert sha256_file(plan_dir / rel) == h


def test_invalid_or_modified_plans_are_refused(tmp_path: Path) -> None:
    t, q = joint_path()
    port = 9  # nothing listens: refusal must come before connecting
    # top-level valid = false
    p = write_joint_plan(
        tmp_path / "a", {"nasal": (t, q)}, X_ET, valid=False, face_B=far_head_cloud()
    )
    with pytest.raises(PlanRefused, match="did not pass validation"):
        execute_plan(p, "127.0.0.1", port)
    # a trajectory edited after planning
    p = write_joint_plan(tmp_path / "b", {"nasal": (t, q)}, X_ET, face_B=far_head_cloud())
    f = p / "trajectories/nasal.csv"
    lines = f.read_text().splitlines(keepends=True)
    lines[2] = "0.0500001" + lines[2][lines[2].index(",") :]  # sample 2's time, 0.1 us later
    f.write_text("".join(lines))
    with pytest.raises(PlanRefused, match="changed since planning"):
        execute_plan(p, "127.0.0.1", port)
    # joints beyond a limit (hashes consistent)
    q_bad = q.copy()
    q_bad[3, 4] = np.deg2rad(129.0)
    p = write_joint_plan(tmp_path / "c", {"nasal": (t, q_bad)}, X_ET, face_B=far_head_cloud())
    with pytest.raises(PlanRefused, match="joint limits"):
        execute_plan(p, "127.0.0.1", port)
    # too fast for the arm / the 180 deg/s pass-through rule
    p = write_joint_plan(tmp_path / "d", {"nasal": (t * 0.05, q)}, X_ET, face_B=far_head_cloud())
    with pytest.raises(PlanRefused, match="deg/s|TCP speed"):
        execute_plan(p, "127.0.0.1", port)
    # pose columns not FK of the joints (planned with another tool)
    p = write_joint_plan(
        tmp_path / "e",
        {"nasal": (t, q)},
        ToolConfig(tool_length=0.15).X_ET(),
        face_B=far_head_cloud(),
    )
    meta = json.loads((p / "plan.json").read_text())
    meta["tool"]["T_flange_tool"] = X_ET.tolist()
    save_meta(p, meta)
    with pytest.raises(PlanRefused, match="disagree with FK"):
        execute_plan(p, "127.0.0.1", port)
    # unknown region and missing hashes
    p = write_joint_plan(tmp_path / "f", {"nasal": (t, q)}, X_ET, face_B=far_head_cloud())
    with pytest.raises(PlanRefused, match="no trajectory for region"):
        execute_plan(p, "127.0.0.1", port, regions=["forehead"])
    meta = json.loads((p / "plan.json").read_text())
    del meta["files"]
    save_meta(p, meta)
    with pytest.raises(PlanRefused, match="files"):
        execute_plan(p, "127.0.0.1", port)
    # plan.json edited, its digest not recomputed
    (p / "plan.json").write_text((p / "plan.json").read_text() + " ")
    with pytest.raises(PlanRefused, match="plan.sha256: plan.json changed"):
        execute_plan(p, "127.0.0.1", port)
    # no session log is written for a refused plan
    assert not list(tmp_path.glob("*/session_*.jsonl"))


@pytest.mark.parametrize(
    "fault, cfg, expect",
    [
        ("drop=25", FAST, "ConnectionLost"),
        pytest.param(
            "delay=1.5@get_current_arm_state",
            ExecuteConfig(reply_timeout=0.5),
            "ReplyTimeout",
            # the stalled controller is stopped before it answers: its log lacks that reply
            marks=pytest.mark.protocol_violations("no reply to 'get_current_arm_state'"),
        ),
        ("error=movej:0x1002", FAST, "0x1002 target angle beyond limit"),
        ("error=movej_canfd:0x1009", FAST, "0x1009 over velocity limit"),
        ("estop=0.3", FAST, "0x100D collision detected"),
        ("hang=movej", FAST, "no completion message"),
    ],
)
def test_fault_stops_the_arm_with_a_clear_message_and_a_complete_log(
    plan_dir: Path, fault: str, cfg: ExecuteConfig, expect: str
) -> None:
    with sim([parse_fault(fault)]) as server:
        report = execute_plan(plan_dir, *server.address, move=True, config=cfg)
        stops = server.commands("set_arm_stop")
        moving = server.moving
    assert not report.ok
    assert expect in report.message, report.message
    assert report.stop_sent, report.stop_error
    assert stops and not moving
    ev = check_log_complete(report, server)
    notes = [e["msg"] for e in ev if e["dir"] == "note"]
    assert any(n["event"] == "fault" for n in notes)
    assert any(n["event"] == "stop" and n["ok"] for n in notes)


def test_ctrl_c_stops_the_arm_and_logs(plan_dir: Path) -> None:
    t, q = joint_path(duration=3.0, amp=0.3)
    p = write_joint_plan(
        plan_dir.parent / "long", {"lateral": (t, q)}, X_ET, face_B=far_head_cloud()
    )
    with sim() as server:
        done = threading.Event()

        def ctrl_c_once_streaming() -> None:  # a real SIGINT, 20 frames into the stream
            while not done.is_set():
                if len(server.commands("movej_canfd")) >= 20:
                    os.kill(os.getpid(), signal.SIGINT)
                    return
                time.sleep(0.005)

        th = threading.Thread(target=ctrl_c_once_streaming, daemon=True)
        # Python's own Ctrl-C handler, even if this run inherited SIGINT ignored (a background
        # job of a non-interactive shell): what is tested is how execute takes the interrupt.
        old = signal.signal(signal.SIGINT, signal.default_int_handler)
        th.start()
        try:
            with pytest.raises(KeyboardInterrupt):
                execute_plan(p, *server.address, move=True, config=FAST)
        finally:
            done.set()
            th.join()
            signal.signal(signal.SIGINT, old)
        stops = server.commands("set_arm_stop")
        moving = server.moving
        n_canfd = len(server.commands("movej_canfd"))
    assert stops and not moving
    assert 0 < n_canfd < len(resample_joints(t, q, FAST.period))
    (log,) = list(p.glob("session_*.jsonl"))
    notes = [e["msg"] for e in read_log(log) if e["dir"] == "note"]
    key = [n["event"] for n in notes if n["event"] in ("interrupted", "stop", "session_end")]
    assert key == ["interrupted", "stop", "session_end"]
    assert next(n for n in notes if n["event"] == "stop")["ok"] is True


def test_fault_spec_parsing() -> None:
    assert parse_fault("drop=20") == Fault("drop", after_messages=20)
    assert parse_fault("delay=0.5@movej") == Fault("delay", delay_s=0.5, command="movej")
    assert parse_fault("latency=0.01") == Fault("latency", delay_s=0.01)
    assert parse_fault("error=movel:0x1003") == Fault("error", command="movel", code=0x1003)
    assert parse_fault("estop=1.5") == Fault("estop", after_motion_s=1.5)
    assert parse_fault("hang").kind == "hang"
    for bad in ("explode=1", "drop=x", "error=movej", "estop=1:zz"):
        with pytest.raises(ValueError, match="--fault"):
            parse_fault(bad)


def _ellipsoid_cloud(n: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals on the default CellConfig head ellipsoid, in {B}."""
    from facewash.models.cell_config import CellConfig

    c = CellConfig()
    a = np.array(c.head_ellipsoid)
    u = np.random.default_rng(0).normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p_H = u * a
    n_H = p_H / a**2
    n_H /= np.linalg.norm(n_H, axis=1, keepdims=True)
    R, p = c.X_BH[:3, :3], c.X_BH[:3, 3]
    return p_H @ R.T + p, n_H @ R.T


# Both ends clear the default head by > 2 cm, the joint-space line between them does not.
Q_FROM = np.deg2rad([46.62, -68.34, -36.31, -98.69, -118.83, -171.02])
Q_TO = np.deg2rad([27.62, -3.12, -56.01, -33.69, -84.67, -230.48])


def _crossing_plan(tmp_path: Path) -> Path:
    """A one-region plan starting at Q_TO; its face.ply: points on the default head."""
    t = np.linspace(0.0, 1.0, 101)
    s = 0.5 - 0.5 * np.cos(np.pi * t)  # from rest to rest: within the planner's limits
    q = Q_TO + 0.05 * s[:, None] * np.array([0, -1, 1, 0, 0, 0])
    p = write_joint_plan(
        tmp_path / "plan", {"forehead": (t, q)}, X_ET, face_B=_ellipsoid_cloud()[0]
    )
    meta = json.loads((p / "plan.json").read_text())
    meta["head_model"] = {"voxel": 0.02, "sphere_radius": 0.015}  # coarse: fast to build
    save_meta(p, meta)
    return p


def test_transfer_through_the_head_is_refused_before_any_motion(tmp_path: Path) -> None:
    p = _crossing_plan(tmp_path)
    cfg = ArmSimConfig(q_initial=Q_FROM, speed_factor=10.0)
    with ArmSimServer("127.0.0.1", 0, cfg).start() as server:
        dry = execute_plan(p, *server.address, config=NO_VIA)
        report = execute_plan(p, *server.address, move=True, config=NO_VIA)
        moves = [m for m in server.received if m["command"].startswith("move")]
    for r in (dry, report):
        assert not r.ok and "TransferBlocked" in r.message and "from the head" in r.message
        assert r.regions[0].approach_clearance < NO_VIA.transfer_clearance
    assert not moves
    # the same plan starting from where the region begins is fine (and checked)
    cfg = ArmSimConfig(q_initial=Q_TO, speed_factor=10.0)
    with ArmSimServer("127.0.0.1", 0, cfg).start() as server:
        ok = execute_plan(p, *server.address, config=NO_VIA)
    assert ok.ok and not ok.warnings and ok.regions[0].approach_clearance > 0.01


def test_a_crossing_approach_goes_through_the_upright_arm(tmp_path: Path) -> None:
    """With the default via poses the same approach is flown in checked legs: the arm lifts
    upright, turns there, and comes down to the region; the arm really goes there (movej to
    the via poses first)."""
    from facewash.hardware.execute import transfer_checker, transfer_clearances
    from facewash.hardware.plan_file import load_plan

    p = _crossing_plan(tmp_path)
    checker, _ = transfer_checker(load_plan(p))
    direct = transfer_clearances(checker, [(Q_FROM, Q_TO)])[0]
    assert direct < FAST.transfer_clearance  # the direct movej would cross the head
    cfg = ArmSimConfig(q_initial=Q_FROM, speed_factor=10.0)
    with ArmSimServer("127.0.0.1", 0, cfg).start() as server:
        report = execute_plan(p, *server.address, move=True, config=FAST)
        moves = [m for m in server.received if m["command"] == "movej"]
    assert report.ok, report.summary()
    rep = report.regions[0]
    assert rep.approach_via is not None and rep.executed
    via = list(rep.approach_via)
    path = [Q_FROM, *via, Q_TO]
    legs = transfer_clearances(checker, list(zip(path[:-1], path[1:], strict=True)))
    assert min(legs) >= FAST.transfer_clearance
    assert rep.approach_clearance == pytest.approx(min(legs))
    # the controller got the via movejs, then the approach to the region's first sample
    joints = [joints_from_wire(m["joint"]) for m in moves]
    assert len(joints) >= len(via) + 1
    for k, v in enumerate(via):
        assert np.allclose(joints[k], v, atol=1e-4)
    assert np.allclose(joints[len(via)], Q_TO, atol=1e-4)
    assert "pose(s) clear of the head" in report.summary()


def test_a_plan_without_its_head_is_refused(plan_dir: Path) -> None:
    """Without face.ply nothing can be re-verified: refused before connecting."""
    meta = json.loads((plan_dir / "plan.json").read_text())
    del meta["files"]["face.ply"]
    (plan_dir / "face.ply").unlink()
    save_meta(plan_dir, meta)
    with pytest.raises(PlanRefused, match="face.ply: the fused face cloud is needed"):
        execute_plan(plan_dir, "127.0.0.1", 9)


def test_two_regions_run_in_order_and_a_subset_runs_alone(tmp_path: Path) -> None:
    t, q = joint_path(duration=0.4, amp=0.1)
    q2 = q[::-1] + np.array([0.0, 0.05, -0.05, 0.0, 0.0, 0.0])  # starts 0.05 rad off region 1
    p = write_joint_plan(
        tmp_path / "plan", {"forehead": (t, q), "nasal": (t, q2)}, X_ET, face_B=far_head_cloud()
    )
    with sim() as server:
        r = execute_plan(p, *server.address, move=True, config=FAST)
        movej = [joints_from_wire(m["joint"]) for m in server.commands("movej")]
        q_end = server.q
    assert r.ok, r.message
    assert [g.name for g in r.regions] == ["forehead", "nasal"]
    assert all(g.executed for g in r.regions)
    # one approach movej per region, to each region's first sample
    assert len(movej) == 2
    assert np.allclose(movej[0], q[0], atol=1e-5) and np.allclose(movej[1], q2[0], atol=1e-5)
    assert np.max(np.abs(q_end - q2[-1])) < FAST.settle_tol
    with sim() as server:
        r = execute_plan(p, *server.address, regions=["nasal"], move=True, config=FAST)
        movej = [joints_from_wire(m["joint"]) for m in server.commands("movej")]
    assert r.ok and [g.name for g in r.regions] == ["nasal"]
    assert len(movej) == 1 and np.allclose(movej[0], q2[0], atol=1e-5)


def test_a_busy_arm_is_not_started(plan_dir: Path) -> None:
    from facewash.hardware.client import RM65Client

    with sim() as server, RM65Client(*server.address) as other:
        other.movej(Q_A - 0.3, v=1)  # someone else's slow move is running
        r = execute_plan(plan_dir, *server.address, move=True, config=FAST)
        sent = [m["command"] for m in server.received]
    assert not r.ok and "still running a movej trajectory" in r.message
    assert sent.count("movej") == 1 and "movej_canfd" not in sent


def test_region_marked_invalid_is_refused(tmp_path: Path) -> None:
    t, q = joint_path()
    p = write_joint_plan(
        tmp_path / "plan", {"forehead": (t, q), "nasal": (t, q)}, X_ET, face_B=far_head_cloud()
    )
    meta = json.loads((p / "plan.json").read_text())
    meta["regions"]["nasal"]["valid"] = False
    save_meta(p, meta)
    with pytest.raises(PlanRefused, match="field regions.nasal.valid is false"):
        execute_plan(p, "127.0.0.1", 9)


def test_valid_regions_of_a_partly_invalid_plan_run_when_selected(tmp_path: Path) -> None:
    """Top-level valid=false (one region failed): the whole plan is refused, the valid regions
    run when named, a named invalid region is refused by name, and every file is still
    hash-checked."""
    t, q = joint_path(duration=0.4, amp=0.1)
    p = write_joint_plan(
        tmp_path / "plan",
        {"forehead": (t, q), "nasal": (t, q)},
        X_ET,
        valid=False,
        face_B=far_head_cloud(),
    )
    meta = json.loads((p / "plan.json").read_text())
    meta["regions"]["nasal"]["valid"] = False
    save_meta(p, meta)
    with pytest.raises(PlanRefused, match="did not pass validation.*--regions"):
        execute_plan(p, "127.0.0.1", 9)
    with pytest.raises(PlanRefused, match="field regions.nasal.valid is false"):
        execute_plan(p, "127.0.0.1", 9, regions=["forehead", "nasal"])
    # a region with no valid flag of its own is not taken as valid in an invalid plan
    meta["regions"]["forehead"].pop("valid")
    save_meta(p, meta)
    with pytest.raises(PlanRefused, match="field regions.forehead.valid is not true"):
        execute_plan(p, "127.0.0.1", 9, regions=["forehead"])
    meta["regions"]["forehead"]["valid"] = True
    save_meta(p, meta)
    with sim() as server:
        r = execute_plan(p, *server.address, regions=["forehead"], move=True, config=FAST)
        q_end = server.q
    assert r.ok, r.message
    assert [g.name for g in r.regions] == ["forehead"] and r.regions[0].executed
    assert np.max(np.abs(q_end - q[-1])) < FAST.settle_tol
    # the unselected region's file is still covered by the hash check
    f = p / "trajectories/nasal.csv"
    f.write_text(f.read_text() + "\n")
    with pytest.raises(PlanRefused, match="nasal.csv: changed since planning"):
        execute_plan(p, "127.0.0.1", 9, regions=["forehead"])


def test_a_stop_that_fails_is_reported_not_hidden(plan_dir: Path) -> None:
    faults = [parse_fault("estop=0.2"), parse_fault("error=set_arm_stop:0x1001")]
    with sim(faults) as server:
        r = execute_plan(plan_dir, *server.address, move=True, config=FAST)
        n_stop = len(server.commands("set_arm_stop"))
    assert not r.ok and "0x100D" in r.message
    assert not r.stop_sent and "0x1001" in r.stop_error
    assert n_stop == 2  # on the session's connection, then once more on a fresh one
    assert "STOP FAILED" in r.summary()


def test_region_tracked_with_the_udp_push_instead_of_polling(plan_dir: Path) -> None:
    cfg = ExecuteConfig(
        completion_margin=1.0, reply_timeout=1.0, udp_push_port=0, udp_push_max_age=0.5
    )
    with sim() as server:
        r = execute_plan(plan_dir, *server.address, move=True, config=cfg)
        t_canfd = server.command_times("movej_canfd")
        t_state = server.command_times("get_current_arm_state")
        pushes = server.pushed
        push_cmds = server.commands("set_realtime_push")
    assert r.ok, r.message
    reg = r.regions[0]
    assert reg.executed and len(reg.q_measured) >= 5 and reg.max_tracking_error < np.deg2rad(1)
    # no TCP state polls while streaming: the tracking monitor read the UDP push
    during = (t_state > t_canfd[0]) & (t_state < t_canfd[-1])
    assert not np.any(during)
    assert pushes > 50
    assert [m["enable"] for m in push_cmds] == [True, False]  # switched off at the end


def test_udp_push_dying_mid_stream_stops_the_arm(plan_dir: Path) -> None:
    cfg = ExecuteConfig(
        completion_margin=1.0, reply_timeout=1.0, udp_push_port=0, udp_push_max_age=0.15
    )
    with sim() as server:
        done = threading.Event()

        def kill_push() -> None:
            while not done.is_set():
                if len(server.commands("movej_canfd")) >= 10:
                    server.stop_push()
                    return
                time.sleep(0.002)

        th = threading.Thread(target=kill_push, daemon=True)
        th.start()
        try:
            r = execute_plan(plan_dir, *server.address, move=True, config=cfg)
        finally:
            done.set()
            th.join()
        stops = server.commands("set_arm_stop")
        moving = server.moving
    assert not r.ok and "ReplyTimeout" in r.message and "push" in r.message
    assert r.stop_sent and stops and not moving
    check_log_complete(r, server)


def test_tracking_window_follows_the_actual_send_times() -> None:
    from facewash.hardware.execute import tracking_window

    period, n = 0.01, 100
    t_sent = np.arange(n) * period
    # steady stream: frames sent within tracking_lag before the request (and >= lag_frames)
    lo, hi = tracking_window(t_sent, 50, 51, t_req=0.495, lag=0.05, lag_frames=0)
    assert (lo, hi) == (44, 51)  # frame 44 (sent at 0.44 s) is the last sent <= 0.445 s
    lo, hi = tracking_window(t_sent, 50, 51, t_req=0.495, lag=0.05, lag_frames=10)
    assert (lo, hi) == (39, 51)
    # this host's stream stalled 238 ms after frame 29: the arm holds frame 29, which stays in
    # the window for any request during or just after the gap
    stalled = np.where(np.arange(n) < 30, t_sent, t_sent + 0.238)
    for t_req in (0.30, 0.40, 0.52, 0.56):
        k0 = int(np.sum(stalled <= t_req))
        lo, hi = tracking_window(stalled, k0, k0, t_req, lag=0.05, lag_frames=0)
        assert lo <= 29 < hi, (t_req, lo, hi)
    # long after the gap the window has moved on (the arm must have caught up)
    k0 = int(np.sum(stalled <= 0.80))
    lo, _ = tracking_window(stalled, k0, k0, 0.80, lag=0.05, lag_frames=0)
    assert lo > 29 and stalled[lo] <= 0.75 < stalled[lo + 1]


def test_a_real_deviation_is_still_a_tracking_error(plan_dir: Path) -> None:
    # joint 1 follows the stream 0.1 rad off after 0.3 s of motion (slipped joint)
    with sim([parse_fault("offset=0.1@0.3")]) as server:
        t, q = joint_path(duration=1.5)
        p = write_joint_plan(
            plan_dir.parent / "slow", {"forehead": (t, q)}, X_ET, face_B=far_head_cloud()
        )
        r = execute_plan(p, *server.address, move=True, config=FAST)
        moving = server.moving
    assert not r.ok and "TrackingError" in r.message, r.message
    assert "from the closest of the commanded frames" in r.message
    assert "longest send gap" in r.message and "state round trip" in r.message  # diagnosis
    assert r.stop_sent and not moving


def _run_path_with_a_stall(plan_dir: Path, stall: float, limit: float):
    """Stream a fast region through ArmSession with this host's sender stalled ``stall`` s
    after frame 30 (a real sleep in the sending thread)."""
    from facewash.hardware.execute import ArmSession, RegionReport
    from facewash.hardware.session_log import SessionLog, new_log_path

    # peak ~1.6 rad/s: 0.9 deg a frame (run_joint_path directly: no plan re-verification)
    t, q = joint_path(duration=0.6, amp=0.3, planner_limits=False)
    cfg = ExecuteConfig(completion_margin=1.0, reply_timeout=1.0, stream_stall_limit=limit)
    rep = RegionReport("forehead", len(t), 0.6, 0, 0.0, 0.0)

    def hook(k: int, t_k: float, q_k: np.ndarray) -> None:
        if k == 30:
            time.sleep(stall)

    with sim() as server:
        log = SessionLog(new_log_path(plan_dir, "session"))
        sess = ArmSession(*server.address, cfg, log)
        try:
            sess.run_joint_path("forehead", t, q, rep, hook=hook)
            err = None
        except Exception as e:  # noqa: BLE001 - the test inspects it
            err = e
            sess.stop()
        finally:
            sess.close()
            log.close()
        n_sent = len(server.commands("movej_canfd"))
    return err, rep, n_sent


def test_a_stall_of_our_own_stream_is_its_own_fault_not_a_tracking_error(plan_dir: Path) -> None:
    from facewash.hardware.execute import StreamStalled

    # beyond the limit: a clear "stream stalled" fault, right after the gap
    err, rep, n_sent = _run_path_with_a_stall(plan_dir, stall=0.3, limit=0.2)
    assert isinstance(err, StreamStalled), err
    assert "stream stalled" in str(err) and "before frame 31" in str(err)
    assert n_sent == 32  # frames 0..31: nothing sent after the stall was detected
    # within the limit: the arm held still during the gap; the region completes
    err, rep, n_sent = _run_path_with_a_stall(plan_dir, stall=0.3, limit=1.0)
    assert err is None, err
    assert rep.executed and n_sent == rep.q_commanded.shape[0]
    assert rep.max_tracking_error < FAST.tracking_tol


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"period": 0.5}, "period"),
        ({"period": 0.0}, "period"),
        ({"period": float("nan")}, "period"),
        ({"period": 0.02, "follow": True}, "period"),
        ({"tracking_lag": -1.0}, "tracking_lag"),
        ({"stream_stall_limit": 0.01}, "stream_stall_limit"),
        ({"state_poll": 0.0}, "state_poll"),
        ({"reply_timeout": 0.0}, "reply_timeout"),
        ({"q_safe": (0.0, 0.0, 0.0, 0.0, 3.0, 0.0)}, "q_safe"),
        ({"udp_push_port": 70000}, "udp_push_port"),
    ],
)
def test_bad_execute_config_is_a_bad_input_error(kw: dict, field: str) -> None:
    from facewash.hardware.execute import ExecuteConfigError

    with pytest.raises(ExecuteConfigError, match=f"ExecuteConfig.{field}="):
        ExecuteConfig(**kw)
    assert issubclass(ExecuteConfigError, ValueError)


def test_cli_bad_period_exits_2_before_connecting(plan_dir: Path, capsys) -> None:
    from facewash.cli import main

    # port 9: nothing listens, so a connection attempt would be a session failure (exit 1)
    assert main(["execute", str(plan_dir), "--arm", "127.0.0.1:9", "--period", "0.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ExecuteConfig.period=0.5" in err[0], err
    assert not list(plan_dir.glob("session_*.jsonl"))
