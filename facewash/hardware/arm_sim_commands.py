"""The commands of the simulated controller (:class:`facewash.hardware.arm_sim.ArmSimServer`):
one handler per JSON command, looked up in a table, and the arm's motion (physics step).

Reply shapes come from :mod:`facewash.hardware.arm_sim_replies`; the model's kinematics from
:mod:`facewash.hardware.arm_models` (the 6F closed form with the B's flange offset).
Units inside: rad, m, s.
"""

from __future__ import annotations

import ipaddress
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from facewash.hardware import arm_sim_replies as rep
from facewash.hardware.arm_sim_faults import (
    ERR_DISABLED,
    ERR_IK,
    ERR_LIMIT,
    ERR_NO_TOOL,
    ERR_NO_WORK,
    ERR_OVERSPEED,
    Fault,
)
from facewash.hardware.protocol import (
    ACK_FIELDS,
    CommandValidationError,
    ProtocolError,
    encode_message,
    joints_from_wire,
    joints_to_wire,
    pose_from_wire,
    validate_canfd_step,
)
from facewash.hardware.session_log import SessionLog
from facewash.robot import rm65
from facewash.robot.kinematics import closest_to_seed, fk_flange, ik_flange
from facewash.robot.transforms import invert

__all__ = ["SimCommands"]

GARBAGE = b"\x00\xffnot json {{\r\n"


@dataclass
class _Planned:
    """A planned joint path: q(tau) for tau in [0, 1], ``duration`` s."""

    command: str
    conn: _Conn | None
    q_path: np.ndarray  # (K, 6) samples at uniform tau
    duration: float
    elapsed: float = 0.0

    def q_at(self, tau: float) -> np.ndarray:
        # smooth-step time law: zero velocity at both ends
        s = 3 * tau**2 - 2 * tau**3
        x = s * (len(self.q_path) - 1)
        i = min(int(x), len(self.q_path) - 2)
        f = x - i
        return (1 - f) * self.q_path[i] + f * self.q_path[i + 1]


class _Conn:
    """One client connection; every message sent is logged (``tx``)."""

    def __init__(self, sock: socket.socket, addr: tuple, log: SessionLog) -> None:
        self.sock = sock
        self.addr = addr
        self.log = log
        self.lock = threading.Lock()
        self.closed = False

    def send(self, msg: dict) -> None:
        self.send_raw(encode_message(msg), msg)

    def send_raw(self, data: bytes, msg: dict | None = None) -> None:
        with self.lock:
            if self.closed:
                return
            try:
                self.sock.sendall(data)
            except OSError:
                self.closed = True
                return
        if msg is not None:
            self.log.sent(msg)
        else:
            self.log.note("sent_raw", data=data.decode("latin-1"))

    def close(self) -> None:
        with self.lock:
            self.closed = True
            try:
                self.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self.sock.close()


def _ik_near(X_BE6F: np.ndarray, q_seed: np.ndarray, max_jump: float = 0.35) -> np.ndarray | None:
    """The IK solution (6F flange pose) closest to ``q_seed`` (rad), or None when none lies
    within ``max_jump`` rad per joint (a configuration change or a singularity)."""
    sol = closest_to_seed(ik_flange(X_BE6F, q_seed=q_seed), q_seed)
    if sol is None or np.max(np.abs(sol.q - q_seed)) > max_jump:
        return None
    return np.array(sol.q, dtype=float)


# queries answered from the state alone: command -> method name
_QUERIES = {
    "get_current_arm_state": "_q_arm_state",
    "get_joint_degree": "_q_joint_degree",
    "get_arm_power_state": "_q_power",
    "get_arm_current_trajectory": "_q_trajectory",
    "get_arm_software_info": "_q_software_info",
    "get_arm_software_version": "_q_software_version",
    "get_realtime_push": "_q_push",
    "get_current_work_frame": "_q_work",
    "get_current_tool_frame": "_q_tool",
    "get_install_pose": "_q_install",
    "get_joint_min_pos": "_q_min_pos",
    "get_joint_max_pos": "_q_max_pos",
    "get_joint_max_acc": "_q_max_acc",
    "get_joint_max_speed": "_q_max_speed",
    "get_DH_data": "_q_dh",
    "get_force_data": "_q_force",
}
# commands that change something: command -> method name (each sends its own reply)
_ACTIONS = {
    "set_arm_power": "_c_power",
    "clear_system_err": "_c_clear",
    "set_arm_stop": "_c_stop",
    "set_arm_slow_stop": "_c_stop",
    "set_arm_pause": "_c_pause",
    "set_arm_continue": "_c_continue",
    "set_manual_tool_frame": "_c_new_tool",
    "update_tool_frame": "_c_update_tool",
    "set_change_tool_frame": "_c_change_tool",
    "set_manual_work_frame": "_c_new_work",
    "set_change_work_frame": "_c_change_work",
    "set_realtime_push": "_c_push",
    "movej": "_movej",
    "movel": "_movel",
    "movej_canfd": "_canfd",
}
# queries only one controller generation answers
_GEN_ONLY = {"get_arm_software_info": 3, "get_DH_data": 3, "get_arm_software_version": 2}


class SimCommands:
    """The command handlers and the physics of :class:`ArmSimServer` (a mixin: the server
    holds the state, ``_lock`` and ``config``)."""

    # ------------------------------------------------------------------ kinematics
    def _fk(self, q: np.ndarray) -> np.ndarray:
        """This model's flange in {B} (4x4, m)."""
        return fk_flange(q) @ self.model.X_E6F_E()

    def _reported_pose(self) -> np.ndarray:
        """The active tool frame in the active work frame (lock held)."""
        return invert(self._works[self._work]) @ self._fk(self._q) @ self._tools[self._tool]

    def _fault(self, kind: str, command: str | None = None) -> Fault | None:
        for f in self._faults:
            if f.kind == kind and (f.command is None or command is None or f.command == command):
                return f
        return None

    # ------------------------------------------------------------------ replies
    def _reply(self, conn: _Conn, command: str, msg: dict) -> None:
        if self._fault("garbage", command) is not None:
            conn.send_raw(GARBAGE)
            return
        d = self._fault("delay", command)
        if d is not None and d.delay_s > 0:
            time.sleep(d.delay_s)  # a stalled controller: everything queues behind
        lat = self._fault("latency", command)
        if lat is not None and lat.delay_s > 0:
            th = threading.Timer(lat.delay_s, conn.send, (msg,))  # answered later, others go on
            th.daemon = True
            th.start()
            return
        conn.send(msg)

    def _ack(self, conn: _Conn, command: str, ok: bool, code: int = 0) -> None:
        msg = {"command": command, ACK_FIELDS.get(command, "receive_state"): bool(ok)}
        if code:
            msg["err"] = int(code)
        self._reply(conn, command, msg)

    # ------------------------------------------------------------------ dispatch
    def _handle(self, conn: _Conn, m: dict) -> None:
        """Answer one message: an injected error, a query, an action, or 'unknown'."""
        cmd = m.get("command")
        if not isinstance(cmd, str):
            return
        with self._lock:
            f = self._fault("error", cmd)
            code = f.code if f is not None and f.command == cmd else 0
        if code:
            self._injected_error(conn, cmd, code)
            return
        try:
            self._dispatch(conn, cmd, m)
        except (ProtocolError, CommandValidationError) as e:
            self._reply(conn, cmd, {"command": cmd, "receive_state": False, "error": str(e)})

    def _injected_error(self, conn: _Conn, cmd: str, code: int) -> None:
        """The ``error=cmd:CODE`` fault: canfd latches it, a state shows it, others fail."""
        if cmd == "movej_canfd":
            with self._lock:
                self._err = code
            return
        if cmd == "get_current_arm_state":
            with self._lock:
                msg = rep.arm_state(self._q, self._reported_pose(), code, self.config.shape)
            self._reply(conn, cmd, msg)
        elif cmd in ACK_FIELDS:
            self._ack(conn, cmd, False, code)
        else:
            self._reply(conn, cmd, {"command": cmd, "err": code})

    def _dispatch(self, conn: _Conn, cmd: str, m: dict) -> None:
        gen = _GEN_ONLY.get(cmd)
        if cmd in _QUERIES and (gen is None or gen == self.config.generation):
            with self._lock:
                msg = getattr(self, _QUERIES[cmd])()
            if msg is not None:
                self._reply(conn, cmd, msg)
                return
        elif cmd in _ACTIONS:
            getattr(self, _ACTIONS[cmd])(conn, m)
            return
        self._reply(conn, cmd, {"command": cmd, "error": "unknown command"})

    # ------------------------------------------------------------------ queries (lock held)
    def _q_arm_state(self) -> dict:
        return rep.arm_state(self._q, self._reported_pose(), self._err, self.config.shape)

    def _q_joint_degree(self) -> dict:
        return {"state": "joint_degree", "joint": joints_to_wire(self._q)}

    def _q_power(self) -> dict:
        key = ("command", "get_arm_power_state") if self.config.command_keyed else None
        key = key or ("state", "arm_power_state")
        return {key[0]: key[1], "power_state": 1 if self._powered else 0}

    def _q_trajectory(self) -> dict:
        kind = "none" if self._planned is None else self._planned.command
        return rep.current_trajectory(kind, self._q)

    def _q_software_info(self) -> dict:
        return rep.software_info(self.model, self.config.generation)

    def _q_software_version(self) -> dict:
        return rep.software_version_2nd_gen(self.model)

    def _q_push(self) -> dict | None:
        if self.config.generation < 3:
            return None  # no UDP push on a 2nd-generation controller
        ip, port, cycle, fc = self._push_cfg
        return rep.realtime_push_config(cycle, self._push_on, port, ip, self.model, fc)

    def _q_work(self) -> dict:
        return rep.work_frame(self._work, self._works[self._work])

    def _q_tool(self) -> dict:
        return rep.tool_frame(self._tool, self._tools[self._tool])

    def _q_install(self) -> dict:
        return rep.install_pose()

    def _q_min_pos(self) -> dict:
        return rep.joint_limits(upper=False)

    def _q_max_pos(self) -> dict:
        return rep.joint_limits(upper=True)

    def _q_max_acc(self) -> dict:
        return rep.joint_max_acc()

    def _q_max_speed(self) -> dict:
        return rep.joint_max_speed()

    def _q_dh(self) -> dict:
        return rep.dh_data(self.model)

    def _q_force(self) -> dict | None:
        if not self.model.force_sensor:
            return None
        z = [0] * 6
        return {
            "command": "get_force_data",
            "force_data": z,
            "zero_force_data": z,
            "work_zero_force_data": z,
            "tool_zero_force_data": z,
        }

    # ------------------------------------------------------------------ actions
    def _c_power(self, conn: _Conn, m: dict) -> None:
        on = m.get("arm_power")
        if on not in (0, 1) or isinstance(on, bool):
            self._ack(conn, "set_arm_power", False)
            return
        with self._lock:
            self._powered = on == 1
            if not self._powered:
                self._halt(failed=True)
        self._ack(conn, "set_arm_power", True)

    def _c_clear(self, conn: _Conn, m: dict) -> None:
        with self._lock:
            self._err = 0
        self._ack(conn, "clear_system_err", True)

    def _c_stop(self, conn: _Conn, m: dict) -> None:
        with self._lock:
            self._halt(failed=False)
        self._ack(conn, m["command"], True)

    def _c_pause(self, conn: _Conn, m: dict) -> None:
        with self._lock:
            self._paused = True
        self._ack(conn, "set_arm_pause", True)

    def _c_continue(self, conn: _Conn, m: dict) -> None:
        with self._lock:
            self._paused = False
        self._ack(conn, "set_arm_continue", True)

    def _c_new_tool(self, conn: _Conn, m: dict) -> None:
        name = m.get("tool_name")
        if not isinstance(name, str) or not 1 <= len(name) <= 10:
            self._ack(conn, "set_manual_tool_frame", False)
            return
        X_ET = pose_from_wire(m.get("tool_pose"), "tool_pose")
        with self._lock:
            # a new name only (existing frames change with update_tool_frame), at most 10
            ok = name not in self._tools and len(self._tools) < 10
            if ok:
                self._tools[name] = X_ET
        self._ack(conn, "set_manual_tool_frame", ok)

    def _c_update_tool(self, conn: _Conn, m: dict) -> None:
        name = m.get("tool_name")
        X_ET = pose_from_wire(m.get("tool_pose"), "tool_pose")
        with self._lock:
            ok = name in self._tools and name != "Arm_Tip"
            if ok:
                self._tools[name] = X_ET
        self._ack(conn, "update_tool_frame", ok, 0 if ok else ERR_NO_TOOL)

    def _c_change_tool(self, conn: _Conn, m: dict) -> None:
        name = m.get("tool_name")
        with self._lock:
            ok = name in self._tools
            if ok:
                self._tool = name
        self._ack(conn, "set_change_tool_frame", ok, 0 if ok else ERR_NO_TOOL)

    def _c_new_work(self, conn: _Conn, m: dict) -> None:
        name = m.get("frame_name")
        ok = isinstance(name, str) and 1 <= len(name) <= 10
        X = pose_from_wire(m.get("frame_pose"), "frame_pose") if ok else None
        with self._lock:
            ok = ok and name not in self._works and len(self._works) < 10
            if ok:
                self._works[name] = X
        self._ack(conn, "set_manual_work_frame", ok)

    def _c_change_work(self, conn: _Conn, m: dict) -> None:
        name = m.get("frame_name")
        with self._lock:
            ok = name in self._works
            if ok:
                self._work = name
        self._ack(conn, "set_change_work_frame", ok, 0 if ok else ERR_NO_WORK)

    def _c_push(self, conn: _Conn, m: dict) -> None:
        ip, port, cycle = m.get("ip"), m.get("port"), m.get("cycle")
        try:
            ok_ip = ipaddress.ip_address(ip).is_loopback or self.config.allow_remote
        except (ValueError, TypeError):
            ok_ip = False
        fc = m.get("force_coordinate")  # absent: unchanged (the SDK leaves it out, -1)
        ok = (
            self.config.generation >= 3
            and ok_ip
            and isinstance(port, int)
            and 0 < port < 65536
            and isinstance(cycle, int)
            and 1 <= cycle <= 200
            and (fc is None or (isinstance(fc, int) and not isinstance(fc, bool)))
            and (fc is None or (fc in (0, 1, 2) if self.model.force_sensor else fc == -1))
        )
        if ok:
            with self._lock:
                fc = self._push_cfg[3] if fc is None or fc < 0 else fc
                self._push_cfg = (ip, port, cycle, fc)
                self._push_on = bool(m.get("enable", True))
        self._ack(conn, "set_realtime_push", ok)

    # ------------------------------------------------------------------ motion
    def _speed(self, m: dict) -> float | None:
        v = m.get("v")
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v <= 100:
            return None
        return float(v) / 100.0

    def _planned_gate(self, cmd: str) -> int:
        """Refusal code of a planned motion command (lock held). A latched system error is
        cleared by the next motion command, as on the real controller (rm_docs armState.md,
        ``clear_system_err``); an unpowered arm refuses."""
        if not self._powered:
            return ERR_DISABLED
        if self._err:
            self.log.note("error_cleared_by_motion", command=cmd, code=self._err)
            self._err = 0
        return 0

    def _start_planned(self, conn: _Conn, cmd: str, path: np.ndarray, T: float) -> None:
        """Run a planned joint path (lock held); a planned move ends any canfd stream."""
        self._canfd_target = None
        self._canfd_last = None
        T = max(T / self.config.speed_factor, 0.02)
        self._planned = _Planned(cmd, conn, path, T)
        self._paused = False

    def _movej(self, conn: _Conn, m: dict) -> None:
        q1 = joints_from_wire(m.get("joint"), "movej.joint")
        v = self._speed(m)
        if v is None:
            self._ack(conn, "movej", False)
            return
        with self._lock:
            refuse = self._planned_gate("movej")
            if not refuse and (np.any(q1 < rm65.Q_LOWER) or np.any(q1 > rm65.Q_UPPER)):
                refuse = self._err = ERR_LIMIT
            if refuse:
                self._ack(conn, "movej", False, refuse)
                return
            q0 = self._q.copy()
            # smooth-step peak speed = 1.5 x mean speed; keep the peak at v x the limit
            T = float(np.max(1.5 * np.abs(q1 - q0) / (v * rm65.QD_MAX)))
            self._start_planned(conn, "movej", np.stack([q0, q1]), T)
        self._ack(conn, "movej", True)

    def _line_path(self, q0: np.ndarray, X_BT1: np.ndarray, X_ET: np.ndarray):
        """Joints along the straight tool line from FK(q0) to ``X_BT1`` ({B}), and the
        distance (m) / angle (rad) covered; None when IK fails on the way."""
        X_BE0 = self._fk(q0)
        X_BE1 = X_BT1 @ invert(X_ET)
        X_BT0 = X_BE0 @ X_ET
        dist = float(np.linalg.norm(X_BT1[:3, 3] - X_BT0[:3, 3]))
        rots = Rotation.from_matrix(np.stack([X_BE0[:3, :3], X_BE1[:3, :3]]))
        ang = float((rots[0].inv() * rots[1]).magnitude())
        n = int(np.clip(np.ceil(max(dist / 0.002, ang / 0.01)), 2, 2000))
        slerp = Slerp([0.0, 1.0], rots)
        to_6f = invert(self.model.X_E6F_E())
        path, q = [q0], q0
        for tau in np.linspace(0.0, 1.0, n + 1)[1:]:
            X_T = np.eye(4)
            X_T[:3, :3] = slerp([tau]).as_matrix()[0] @ X_ET[:3, :3]
            X_T[:3, 3] = (1 - tau) * X_BT0[:3, 3] + tau * X_BT1[:3, 3]
            q = _ik_near(X_T @ invert(X_ET) @ to_6f, q)
            if q is None:
                return None, dist, ang
            path.append(q)
        return np.array(path), dist, ang

    def _movel(self, conn: _Conn, m: dict) -> None:
        X_WT1 = pose_from_wire(m.get("pose"), "movel.pose")
        v = self._speed(m)
        if v is None:
            self._ack(conn, "movel", False)
            return
        with self._lock:
            refuse = self._planned_gate("movel")
            q0 = self._q.copy()
            X_ET = self._tools[self._tool]
            X_BW = self._works[self._work]
        if refuse:
            self._ack(conn, "movel", False, refuse)
            return
        path, dist, ang = self._line_path(q0, X_BW @ X_WT1, X_ET)
        if path is None:
            with self._lock:
                self._err = ERR_IK
            self._ack(conn, "movel", False, ERR_IK)
            return
        cfg = self.config
        T = 1.5 * max(dist / (v * cfg.line_speed), ang / (v * cfg.angular_speed))
        with self._lock:
            self._start_planned(conn, "movel", path, T)
        self._ack(conn, "movel", True)

    def _canfd(self, conn: _Conn, m: dict) -> None:
        q1 = joints_from_wire(m.get("joint"), "movej_canfd.joint")
        follow = m.get("follow")
        if not isinstance(follow, bool):
            return
        period = self.config.canfd_period or (0.01 if follow else 0.02)
        with self._lock:
            refuse = ERR_DISABLED if not self._powered else self._err
            if not refuse:
                refuse = self._canfd_accept(q1, period)
            fb = None
            if self.config.feedback:
                fb = {
                    "state": "joint_state",
                    "joint": joints_to_wire(self._q),
                    **rep.error_fields(self._err, self.config.shape),
                }
        if fb is not None:
            self._reply(conn, "movej_canfd", fb)

    def _canfd_accept(self, q1: np.ndarray, period: float) -> int:
        """Take one pass-through frame (lock held); the error code when it is refused."""
        prev = self._canfd_last
        if prev is None:
            self.log.note("canfd_stream_start", joint=joints_to_wire(self._q))
            prev = self._q
        if np.any(q1 < rm65.Q_LOWER) or np.any(q1 > rm65.Q_UPPER):
            self._err = ERR_LIMIT
            return ERR_LIMIT
        try:
            validate_canfd_step(prev, q1, period)
        except CommandValidationError:
            self._err = ERR_OVERSPEED
            return ERR_OVERSPEED
        self._planned = None
        self._canfd_target = q1
        self._canfd_last = q1
        self._canfd_rx = time.monotonic()
        return 0

    # ------------------------------------------------------------------ physics
    def _step(self, h: float, now: float) -> None:
        """Advance the arm by ``h`` s (lock held)."""
        moving = False
        if self._planned is not None and not self._paused:
            moving = True
            self._step_planned(h)
        elif self._canfd_target is not None:
            d = self._canfd_target + self._joint_bias - self._q
            lim = rm65.QD_MAX * h
            if np.any(np.abs(d) > 1e-12):
                self._q = self._q + np.clip(d, -lim, lim)
                moving = True
            # a live stream counts as motion even when a step lands exactly on the target
            moving = moving or (now - self._canfd_rx < 0.1)
        if moving:
            self._motion_time += h
            self._hist_t.append(now)
            self._hist_q.append(self._q.copy())
            self._motion_faults()

    def _step_planned(self, h: float) -> None:
        p = self._planned
        p.elapsed += h
        tau = min(p.elapsed / p.duration, 1.0)
        self._q = p.q_at(tau)
        if tau >= 1.0:
            self._planned = None
            if self._fault("hang", p.command) is None and p.conn is not None:
                p.conn.send(rep.trajectory_state(True))

    def _motion_faults(self) -> None:
        of = self._fault("offset")
        if of is not None and self._motion_time >= of.after_motion_s:
            self._faults.remove(of)
            self._joint_bias = np.array([of.offset_rad, 0.0, 0.0, 0.0, 0.0, 0.0])
        es = self._fault("estop")
        if es is not None and self._motion_time >= es.after_motion_s:
            self._faults.remove(es)
            self._err = es.code
            self._halt(failed=True)

    def _halt(self, failed: bool) -> None:
        """Stop all motion where the arm is (lock held)."""
        p = self._planned
        self._planned = None
        self._canfd_target = None
        self._canfd_last = None
        self._paused = False
        self.stopped_count += 1
        if failed and p is not None and p.conn is not None:
            p.conn.send(rep.trajectory_state(False))
