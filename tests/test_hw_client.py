"""RM65Client against real sockets on 127.0.0.1: a raw scripted peer (framing) and the arm
simulator (commands, error shapes, limits, canfd rule, tool frames, movel, stop/pause)."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from hw_rules import arm_sim_rules, far_head_cloud  # noqa: F401

from facewash.hardware.arm_sim import (
    ERR_LIMIT,
    ERR_OVERSPEED,
    ArmSimConfig,
    ArmSimServer,
    Fault,
)
from facewash.hardware.client import RM65Client, parse_host_port
from facewash.hardware.protocol import (
    ArmErrorReply,
    CommandValidationError,
    ConnectionLost,
    ReplyTimeout,
    TrajectoryFailed,
    encode_message,
    joints_to_wire,
)
from facewash.robot import rm65
from facewash.robot.kinematics import fk_flange
from facewash.robot.tool import ToolConfig
from facewash.robot.transforms import rotation_angle

Q_A = np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])


class ScriptedPeer:
    """A one-connection TCP server on 127.0.0.1 that answers each request with raw bytes."""

    def __init__(self, script) -> None:
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.port = self.srv.getsockname()[1]
        self.script = script
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()

    def _run(self) -> None:
        conn, _ = self.srv.accept()
        with conn:
            self.script(conn)
        self.srv.close()


def state_msg(err: dict) -> bytes:
    st = {"joint": [1000, 2000, 3000, 4000, 5000, 6000], "pose": [100000, 0, 500000, 0, 0, 0]}
    return encode_message({"state": "current_arm_state", "arm_state": st | err})


def test_client_reassembles_split_and_merged_replies() -> None:
    a = state_msg({"arm_err": 0, "sys_err": 0})
    b = state_msg({"err": [0x1002]})
    c = encode_message({"state": "joint_degree", "joint": [0, 0, 0, 0, 0, 1000]})

    def script(conn: socket.socket) -> None:
        conn.recv(1024)
        # first reply split mid-message and between CR and LF, with pauses
        for part in (a[:7], a[7:-1], a[-1:]):
            conn.sendall(part)
            time.sleep(0.02)
        conn.recv(1024)
        # the next two replies merged into one send, an unrelated event in front
        conn.sendall(
            encode_message({"state": "current_trajectory_state", "trajectory_state": True}) + b + c
        )
        time.sleep(0.3)

    peer = ScriptedPeer(script)
    with RM65Client("127.0.0.1", peer.port, timeout=2.0) as cl:
        s1 = cl.get_current_arm_state()
        assert s1.ok and np.allclose(np.rad2deg(s1.q), [1, 2, 3, 4, 5, 6])
        s2 = cl.get_current_arm_state()
        assert s2.errors == (0x1002,)
        assert cl.latest("state", "joint_degree")["joint"][5] == 1000
        assert cl.latest("state", "current_trajectory_state")["trajectory_state"] is True
        with pytest.raises(ConnectionLost, match="closed by the arm"):
            cl.wait_for([("state", "nothing")], timeout=3.0)
    assert [e["dir"] for e in cl.log.events].count("rx") == 4


def test_timeout_and_lost_connection_are_clear_errors() -> None:
    def silent(conn: socket.socket) -> None:
        conn.recv(1024)
        time.sleep(0.6)

    peer = ScriptedPeer(silent)
    with RM65Client("127.0.0.1", peer.port, timeout=0.3) as cl:
        with pytest.raises(ReplyTimeout, match="current_arm_state"):
            cl.get_current_arm_state()
        with pytest.raises(ConnectionLost):
            cl.wait_for([("state", "x")], timeout=2.0)
        with pytest.raises(ConnectionLost):
            cl.get_joint_degree()
    peer.th.join(2.0)
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    free_port = s.getsockname()[1]
    s.close()  # nothing listens there
    with pytest.raises(ConnectionLost, match="cannot connect"):
        RM65Client("127.0.0.1", free_port, connect_timeout=0.5)
    assert parse_host_port("127.0.0.1:8080") == ("127.0.0.1", 8080)
    with pytest.raises(ValueError, match="--arm"):
        parse_host_port("127.0.0.1:x")


@pytest.mark.parametrize("shape", ["arm_err", "err", "err_array"])
def test_error_shapes_end_to_end(shape: str) -> None:
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_A, error_shape=shape)) as sim:
        with RM65Client(*sim.address) as cl:
            st = cl.get_current_arm_state()
            assert st.ok
            raw = st.raw["arm_state"]
            assert ("arm_err" in raw) == (shape == "arm_err")
            assert isinstance(raw.get("err"), list) == (shape == "err_array")
            # a movej beyond the limit, sent raw (the client itself refuses it)
            q = Q_A.copy()
            q[2] = np.deg2rad(140.0)
            with pytest.raises(CommandValidationError, match="joint 3"):
                cl.movej(q)
            with pytest.raises(ArmErrorReply, match="0x1002"):
                cl.request({"command": "movej", "joint": joints_to_wire(q), "v": 10, "r": 0})
            st = cl.get_current_arm_state()
            assert st.errors == (ERR_LIMIT,)
            cl.clear_system_err()
            assert cl.get_current_arm_state().ok
            # as on the real controller (rm_docs armState.md): a latched system error is
            # cleared by the next motion command, which then runs
            with pytest.raises(ArmErrorReply, match="0x1002"):
                cl.request({"command": "movej", "joint": joints_to_wire(q), "v": 10, "r": 0})
            assert cl.get_current_arm_state().errors == (ERR_LIMIT,)
            cl.movej(Q_A + 0.01, v=50)
            assert cl.get_current_arm_state().ok
            cl.wait_trajectory(timeout=3.0)


def test_sim_movej_movel_tool_frame_and_completion() -> None:
    cfg = ArmSimConfig(q_initial=Q_A, speed_factor=10.0)
    X_ET = ToolConfig().X_ET()
    with ArmSimServer(config=cfg) as sim, RM65Client(*sim.address) as cl:
        assert cl.get_arm_power_state()
        cl.movej(Q_A + 0.1, v=30)
        cl.wait_trajectory(timeout=3.0)
        assert np.allclose(cl.get_joint_degree(), Q_A + 0.1, atol=1e-5)
        # tool frame: the reported pose becomes the TCP
        X_BE = fk_flange(Q_A + 0.1)
        cl.set_manual_tool_frame("brush", ToolConfig(tool_length=0.2).X_ET(), payload_kg=0.3)
        with pytest.raises(ArmErrorReply, match="0x100F"):
            cl.set_change_tool_frame("nope")
        with pytest.raises(ArmErrorReply):
            cl.set_manual_tool_frame("brush", X_ET)  # exists: must be updated instead
        cl.define_tool_frame("brush", X_ET, payload_kg=0.3)  # -> update_tool_frame + change
        assert [m["command"] for m in sim.received[-2:]] == [
            "update_tool_frame",
            "set_change_tool_frame",
        ]
        X_rep = cl.get_current_arm_state().X_pose
        assert np.linalg.norm(X_rep[:3, 3] - (X_BE @ X_ET)[:3, 3]) < 2e-5  # 0.001 deg wire
        # movel: the TCP moves 3 cm along -z_B in a straight line. Sampled deterministically:
        # the move is paused at once, then stepped (continue, wait until the simulator has
        # integrated at least one more motion step, pause, read the reported pose) until the
        # completion message, so the samples do not depend on how busy the machine is.
        X_goal = X_rep.copy()
        X_goal[2, 3] -= 0.03
        cl.movel(X_goal, v=5)  # ~0.36 s of motion at speed factor 10: >= 7 physics steps
        cl.set_arm_pause()
        pts = []
        done = False
        while not done:
            n_steps = len(sim.history()[0])
            cl.set_arm_continue()
            while len(sim.history()[0]) == n_steps and not done:
                try:  # waits on the completion message (a short move may end right here)
                    cl.wait_trajectory(timeout=0.001)
                    done = True
                except ReplyTimeout:
                    pass
            if done:
                break
            cl.set_arm_pause()
            pts.append(cl.get_current_arm_state().X_pose[:3, 3])
            try:
                cl.wait_trajectory(timeout=0.0)
                done = True
            except ReplyTimeout:
                pass
        X_end = cl.get_current_arm_state().X_pose
        assert np.linalg.norm(X_end[:3, 3] - X_goal[:3, 3]) < 1e-5
        assert rotation_angle(X_end[:3, :3].T @ X_rep[:3, :3]) < 2e-3
        pts = np.array(pts)
        # at least 3 samples of the paused arm strictly mid-move, none beyond start or goal
        z = pts[:, 2]
        assert np.all((z <= X_rep[2, 3] + 1e-6) & (z >= X_goal[2, 3] - 1e-6))
        assert np.sum((z < X_rep[2, 3] - 1e-6) & (z > X_goal[2, 3] + 1e-6)) >= 3
        assert np.all(np.diff(z) <= 1e-6)  # monotone along the line
        off_line = np.linalg.norm(pts[:, :2] - X_rep[:2, 3], axis=1)
        assert np.max(off_line) < 1e-4


@pytest.mark.protocol_violations("canfd speed")  # the raw 5 deg jump, sent on purpose
def test_sim_canfd_rule_stop_and_pause() -> None:
    cfg = ArmSimConfig(q_initial=Q_A, speed_factor=1.0, generation=2)  # joint_state replies
    with ArmSimServer(config=cfg) as sim, RM65Client(*sim.address) as cl:
        cl.begin_canfd(Q_A)
        with pytest.raises(CommandValidationError, match="speed"):
            cl.movej_canfd(Q_A + np.deg2rad(2.0))  # 200 deg/s at 10 ms: refused on the host
        assert not sim.commands("movej_canfd")
        qs = Q_A + np.linspace(0, 0.05, 20)[:, None]
        cl.stream_joints(qs)
        time.sleep(0.05)
        assert np.allclose(cl.get_joint_degree(), qs[-1], atol=1e-5)
        fb = cl.latest("state", "joint_state")  # 2nd-gen style per-frame feedback
        assert fb is not None and fb["arm_err"] == 0
        # the simulated arm enforces the rule itself: a 5 deg jump sent raw is ignored
        bad = qs[-1] + np.deg2rad(5.0)
        cl.send({"command": "movej_canfd", "joint": joints_to_wire(bad), "follow": True})
        time.sleep(0.05)
        st = cl.get_current_arm_state()
        assert st.errors == (ERR_OVERSPEED,) and np.allclose(st.q, qs[-1], atol=1e-5)
        cl.clear_system_err()
        # pause freezes a planned move, continue finishes it, stop aborts one
        cl.movej(Q_A - 0.2, v=20)
        time.sleep(0.1)
        cl.set_arm_pause()
        q_p = cl.get_joint_degree()
        time.sleep(0.15)
        assert np.allclose(cl.get_joint_degree(), q_p)
        cl.set_arm_continue()
        cl.wait_trajectory(timeout=5.0)
        assert np.allclose(cl.get_joint_degree(), Q_A - 0.2, atol=1e-5)
        cl.movej(Q_A, v=5)
        time.sleep(0.1)
        cl.set_arm_stop()
        q_s = cl.get_joint_degree()
        time.sleep(0.1)
        assert np.allclose(cl.get_joint_degree(), q_s) and not sim.moving
        with pytest.raises(ReplyTimeout):
            cl.wait_trajectory(timeout=0.2)  # a stopped move never completes


def test_sim_estop_during_movej_reports_failed_trajectory() -> None:
    cfg = ArmSimConfig(q_initial=Q_A, speed_factor=2.0)
    with ArmSimServer(config=cfg, faults=[Fault("estop", after_motion_s=0.1)]) as sim:
        with RM65Client(*sim.address) as cl:
            cl.movej(Q_A + 0.3, v=20)
            with pytest.raises(TrajectoryFailed):
                cl.wait_trajectory(timeout=3.0)
            assert cl.get_current_arm_state().errors == (0x100D,)
            assert not sim.moving


def test_sim_refuses_non_loopback_and_power_off_motion() -> None:
    with pytest.raises(ValueError, match="loopback"):
        ArmSimServer("0.0.0.0", 0)
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_A, powered=False)) as sim:
        with RM65Client(*sim.address) as cl:
            assert not cl.get_arm_power_state()
            with pytest.raises(ArmErrorReply, match="0x1010"):
                cl.movej(Q_A + 0.1)
            cl.set_arm_power(True)
            assert cl.get_arm_power_state()
    assert rm65.CANFD_MAX_STEP == pytest.approx(np.deg2rad(10))


def test_late_reply_to_a_timed_out_request_is_not_taken_for_the_next_one() -> None:
    cfg = ArmSimConfig(q_initial=Q_A, speed_factor=1.0)
    slow = Fault("delay", delay_s=0.3, command="get_joint_degree")
    with ArmSimServer(config=cfg, faults=[slow]) as sim, RM65Client(*sim.address) as cl:
        cl.movej(Q_A + 0.3, v=5)  # ~3 s move: every state snapshot differs
        with pytest.raises(ReplyTimeout):
            cl.get_joint_degree(timeout=0.1)  # snapshot taken now, answered at +0.3 s
        q = cl.get_joint_degree(timeout=2.0)  # answered at +0.6 s, snapshot at +0.3 s
        assert np.all(q - Q_A > 1e-3), "got the stale snapshot of the timed-out request"
        assert any(e["msg"].get("event") == "stale_reply_dropped" for e in cl.log.events)
        sim.clear_faults()
        cl.set_arm_stop()


def test_udp_realtime_push_from_the_simulator() -> None:
    from facewash.hardware.udp_push import RealtimePushReceiver

    cfg = ArmSimConfig(q_initial=Q_A, speed_factor=10.0)
    with ArmSimServer(config=cfg) as sim, RM65Client(*sim.address) as cl:
        with RealtimePushReceiver("127.0.0.1", 0, max_age=0.2) as rx:
            with pytest.raises(ReplyTimeout):
                rx.latest()
            with pytest.raises(ArmErrorReply):  # the simulator only pushes to loopback
                cl.set_realtime_push("10.1.2.3", rx.port, 0.005)
            with pytest.raises(CommandValidationError, match="5 ms"):
                cl.set_realtime_push("127.0.0.1", rx.port, 0.007)
            cl.set_realtime_push("127.0.0.1", rx.port, 0.005)
            time.sleep(0.1)
            st, _ = rx.latest()
            assert np.allclose(st.q, Q_A, atol=1e-5) and st.ok and rx.count >= 5
            cl.movej(Q_A + 0.2, v=50)
            cl.wait_trajectory(timeout=3.0)
            time.sleep(0.05)
            assert np.allclose(rx.latest()[0].q, Q_A + 0.2, atol=1e-5)
            cl.set_realtime_push("127.0.0.1", rx.port, 0.005, enable=False)
            time.sleep(0.3)
            with pytest.raises(ReplyTimeout, match="stopped"):
                rx.latest()
            assert rx.bad == 0


@pytest.mark.protocol_violations("no reply to 'get_current_arm_state'")  # garbage instead
def test_garbage_from_the_arm_is_a_malformed_reply_not_a_timeout() -> None:
    from facewash.hardware.client import MalformedReply

    fault = Fault("garbage", command="get_current_arm_state")
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_A), faults=[fault]) as sim:
        with RM65Client(*sim.address, timeout=5.0) as cl:
            with pytest.raises(MalformedReply, match="malformed reply .*get_current_arm_state"):
                cl.get_current_arm_state()
            assert cl.get_arm_power_state()  # the link still works


def test_command_keyed_query_reply_is_accepted() -> None:
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_A, command_keyed=True)) as sim:
        with RM65Client(*sim.address) as cl:
            assert cl.get_arm_power_state() is True
        tx = [e["msg"] for e in sim.log.events if e["dir"] == "tx"]
        assert {"command": "get_arm_power_state", "power_state": 1} in tx


@pytest.mark.protocol_violations("'get_nothing' unknown to the controller")  # on purpose
def test_command_keyed_failure_to_a_query_is_an_error() -> None:
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_A)) as sim, RM65Client(*sim.address) as cl:
        with pytest.raises(ArmErrorReply, match="unknown command"):
            cl.request({"command": "get_nothing"}, "nothing")


@pytest.mark.parametrize(("model", "generation"), [("6F", 3), ("B", 3), ("6F", 2)])
def test_identify_reads_model_firmware_and_dh(model: str, generation: int) -> None:
    from facewash.hardware.arm_check import identify, kinematics_differences
    from facewash.hardware.arm_models import model_by_name

    cfg = ArmSimConfig(q_initial=Q_A, model=model, generation=generation)
    with ArmSimServer(config=cfg) as sim, RM65Client(*sim.address) as cl:
        ident = identify(cl)
        assert ident.model == model_by_name(model) and ident.generation == generation
        assert ident.firmware == "V1.6.1"
        diffs = kinematics_differences(ident)
        if generation == 3:
            assert ident.product == f"RM65-{model}I"
            assert ident.mdh[5, 2] == pytest.approx(model_by_name(model).d6, abs=1e-9)
            assert np.allclose(ident.mdh[:5], rm65.MDH[:5], atol=1e-9)
            cl.set_realtime_push("127.0.0.1", 9999, enable=False)
            sent = cl.log.events[-2]["msg"] if cl.log.events else None
            push = [m for m in sim.commands("set_realtime_push")][-1]
            # the SDK's rule: force_coordinate only for an arm with a force sensor
            assert ("force_coordinate" in push) == (model == "6F"), (push, sent)
        else:
            assert ident.mdh is None and sim.commands("get_arm_software_version")
        assert (diffs == []) == (model == "6F")
        if model == "B":
            assert "joint_6 d 144.000 mm (arm) vs 172.500 mm (plan)" in diffs


def test_state_queries_keep_their_spacing() -> None:
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_A)) as sim:
        with RM65Client(*sim.address, state_spacing=0.025) as cl:
            for _ in range(4):
                cl.get_current_arm_state()
                cl.get_joint_degree()
                cl.get_arm_power_state()  # not a state query: not spaced
            released = [t for g, t in cl.query_releases if g == "state"]
    # the client releases each state query >= 25 ms after the previous one (it sleeps)
    assert len(released) == 8 and np.min(np.diff(released)) >= 0.025
