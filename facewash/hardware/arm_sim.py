"""A protocol-level RM65 controller simulator: a TCP server on 127.0.0.1 speaking the JSON
protocol of ``shared/reference/realman_rm65.md`` section 2, backed by the arm's kinematics.

What it models (units: rad, m, s inside; wire units via :mod:`facewash.hardware.protocol`):

- ``movej`` at ``v`` % of the joint speed limits (smooth-step profile), ``movel`` as a
  straight line of the active tool frame (position lerp + rotation slerp, seeded IK per step,
  0.25 m/s and 0.6 rad/s at 100 %), both acked with ``receive_state`` and finished by an
  unprompted ``current_trajectory_state``; ``speed_factor`` speeds planned moves up for tests.
- ``movej_canfd`` pass-through: the arm follows each frame at the joint speed limits; a frame
  beyond the joint limits (0x1002) or breaking the 10 deg / 180 deg/s rule (0x1009) is ignored
  and latches the error. No TCP reply (3rd gen) unless ``canfd_feedback`` (2nd gen
  ``joint_state`` per frame).
- power on/off, stop / slow stop, pause / continue, tool frames, ``get_current_arm_state`` in
  any of the three documented error shapes, ``get_joint_degree``, ``clear_system_err``.
- A latched error (limit, over-speed, emergency stop) refuses motion until ``clear_system_err``.

Fault injection (:class:`Fault`, CLI ``--fault``): ``drop=N`` close the connection when the
(N+1)-th message arrives; ``delay=T[@command]`` answer after T s, stalling the connection;
``latency=T[@command]`` answer T s later without stalling; ``error=command:code``
answer that command with a failure and the code; ``estop=T[:code]`` after T s of motion stop
the arm and report the code (default 0x100D); ``hang[=command]`` never send the completion;
``offset=RAD[@T]`` after T s of motion joint 1 follows movej_canfd frames RAD off (a tracking
deviation with no error code).
"""

from __future__ import annotations

import argparse
import ipaddress
import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from facewash.hardware.protocol import (
    ACK_FIELDS,
    CommandValidationError,
    FrameSplitter,
    ProtocolError,
    encode_message,
    joints_from_wire,
    joints_to_wire,
    pose_from_wire,
    pose_to_wire,
    validate_canfd_step,
)
from facewash.robot import rm65
from facewash.robot.kinematics import closest_to_seed, fk_flange, ik_flange
from facewash.robot.transforms import invert

__all__ = [
    "Fault",
    "parse_fault",
    "ArmSimConfig",
    "ArmSimServer",
    "arm_sim_from_cli",
    "ERR_LIMIT",
    "ERR_IK",
    "ERR_OVERSPEED",
    "ERR_COLLISION",
    "ERR_DISABLED",
    "ERR_NO_TOOL",
]

ERR_LIMIT = 0x1002
ERR_IK = 0x1003
ERR_OVERSPEED = 0x1009
ERR_COLLISION = 0x100D
ERR_NO_TOOL = 0x100F
ERR_DISABLED = 0x1010

_FAULT_KINDS = ("drop", "delay", "latency", "error", "estop", "hang", "offset")


# --------------------------------------------------------------------------- faults
@dataclass(frozen=True)
class Fault:
    """One injected fault.

    ``kind``: ``"drop"`` (close the connection when message ``after_messages + 1`` arrives;
    fires once), ``"delay"`` (sleep ``delay_s`` before each reply, to ``command`` only if set;
    the connection stalls meanwhile), ``"latency"`` (send those replies ``delay_s`` later while
    the connection goes on: a slow-answering but working controller),
    ``"error"`` (answer ``command`` with a failure carrying ``code``), ``"estop"`` (after
    ``after_motion_s`` s of motion stop the arm and latch ``code``; fires once), ``"hang"`` (no
    completion message for planned motions, or only for ``command``), ``"offset"`` (after
    ``after_motion_s`` s of motion joint 1 follows pass-through frames ``offset_rad`` off the
    commanded angle: a slipped or mis-calibrated joint, a real tracking deviation).
    """

    kind: str
    after_messages: int = 0
    delay_s: float = 0.0
    command: str | None = None
    code: int = ERR_COLLISION
    after_motion_s: float = 0.0
    offset_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in _FAULT_KINDS:
            raise ValueError(f"Fault.kind={self.kind!r}: one of {', '.join(_FAULT_KINDS)}")
        if self.after_messages < 0 or self.delay_s < 0 or self.after_motion_s < 0:
            raise ValueError(f"Fault {self.kind}: counts and times must be >= 0")
        if self.kind == "error" and not self.command:
            raise ValueError("Fault 'error' needs a command (error=COMMAND:CODE)")


def _parse_code(text: str, spec: str) -> int:
    try:
        return int(text, 0)
    except ValueError as e:
        raise ValueError(f"--fault {spec!r}: error code {text!r} is not an integer") from e


def parse_fault(spec: str) -> Fault:
    """Parse a CLI fault: ``drop=N``, ``delay=T[@cmd]``, ``latency=T[@cmd]``,
    ``error=cmd:CODE``, ``estop=T[:CODE]``, ``hang[=cmd]``, ``offset=RAD[@T]`` (T in s, CODE
    decimal or 0x hex, RAD in rad)."""
    kind, _, arg = str(spec).partition("=")
    kind = kind.strip()
    try:
        if kind == "drop":
            return Fault("drop", after_messages=int(arg))
        if kind in ("delay", "latency"):
            t, _, cmd = arg.partition("@")
            return Fault(kind, delay_s=float(t), command=cmd or None)
        if kind == "error":
            cmd, _, code = arg.partition(":")
            if not cmd or not code:
                raise ValueError("expected error=COMMAND:CODE")
            return Fault("error", command=cmd, code=_parse_code(code, spec))
        if kind == "estop":
            t, _, code = arg.partition(":")
            return Fault(
                "estop",
                after_motion_s=float(t),
                code=_parse_code(code, spec) if code else ERR_COLLISION,
            )
        if kind == "hang":
            return Fault("hang", command=arg or None)
        if kind == "offset":
            rad, _, t = arg.partition("@")
            return Fault("offset", offset_rad=float(rad), after_motion_s=float(t or 0.0))
    except ValueError as e:
        raise ValueError(f"--fault {spec!r}: {e}") from e
    raise ValueError(f"--fault {spec!r}: unknown kind {kind!r} (one of {', '.join(_FAULT_KINDS)})")


def _ik_near(X_BE: np.ndarray, q_seed: np.ndarray, max_jump: float = 0.35) -> np.ndarray | None:
    """The IK solution for ``X_BE`` closest to ``q_seed`` (rad), or None when none lies within
    ``max_jump`` rad per joint (a straight line the arm cannot follow without a configuration
    change or through a singularity)."""
    sol = closest_to_seed(ik_flange(X_BE, q_seed=q_seed), q_seed)
    if sol is None or np.max(np.abs(sol.q - q_seed)) > max_jump:
        return None
    return np.array(sol.q, dtype=float)


# --------------------------------------------------------------------------- config
def _default_q0() -> np.ndarray:
    return np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])


@dataclass(frozen=True)
class ArmSimConfig:
    """Simulator settings. Angles rad, times s, speeds SI.

    ``speed_factor`` scales the speed of planned moves (movej/movel) only: 10 = ten times the
    real arm, for short tests. ``dt`` is the physics step. ``error_shape``: ``"arm_err"``
    (``arm_err`` + ``sys_err``), ``"err"`` (scalar) or ``"err_array"``. ``canfd_period`` is the
    nominal frame period the 180 deg/s rule is judged at (None: 10 ms high-follow, 20 ms
    low-follow). ``allow_remote`` must be True to bind anything but a loopback address.
    """

    q_initial: np.ndarray = field(default_factory=_default_q0)
    speed_factor: float = 1.0
    dt: float = 0.002
    powered: bool = True
    error_shape: str = "arm_err"
    canfd_feedback: bool = False
    canfd_period: float | None = None
    line_speed: float = 0.25  # m/s at v = 100 %
    angular_speed: float = 0.6  # rad/s at v = 100 %
    allow_remote: bool = False

    def __post_init__(self) -> None:
        q = np.asarray(self.q_initial, dtype=float)
        if q.shape != (6,) or np.any(q < rm65.Q_LOWER) or np.any(q > rm65.Q_UPPER):
            raise ValueError("ArmSimConfig.q_initial: 6 joint angles (rad) within the limits")
        if not (self.speed_factor > 0 and 0 < self.dt <= 0.02):
            raise ValueError("ArmSimConfig: speed_factor > 0 and dt in (0, 0.02] s")
        if self.error_shape not in ("arm_err", "err", "err_array"):
            raise ValueError(f"ArmSimConfig.error_shape={self.error_shape!r}")


# --------------------------------------------------------------------------- motions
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
    def __init__(self, sock: socket.socket, addr: tuple) -> None:
        self.sock = sock
        self.addr = addr
        self.lock = threading.Lock()
        self.closed = False

    def send(self, msg: dict) -> None:
        data = encode_message(msg)
        with self.lock:
            if self.closed:
                return
            try:
                self.sock.sendall(data)
            except OSError:
                self.closed = True

    def close(self) -> None:
        with self.lock:
            self.closed = True
            try:
                self.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self.sock.close()


# --------------------------------------------------------------------------- server
class ArmSimServer:
    """The simulated controller. ``start()`` binds (port 0 = a free port) and runs the accept,
    client and physics threads; ``stop()`` ends them. Use as a context manager.

    Inspection API (thread-safe): ``q`` (rad), ``errors``, ``received`` (every message, in
    order; ``received_t`` their monotonic times), ``command_times(name)``,
    ``history()`` (times s, joints rad of the motion), ``stopped_count``.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        config: ArmSimConfig | None = None,
        faults: Sequence[Fault] = (),
    ) -> None:
        self.config = config or ArmSimConfig()
        try:
            loopback = ipaddress.ip_address(host).is_loopback
        except ValueError:
            loopback = host == "localhost"
        if not loopback and not self.config.allow_remote:
            raise ValueError(
                f"arm-sim host {host!r}: only loopback addresses (127.0.0.1) unless "
                "ArmSimConfig.allow_remote"
            )
        self.host, self._port = host, int(port)
        self._lock = threading.RLock()
        self._faults: list[Fault] = list(faults)
        self._q = np.asarray(self.config.q_initial, dtype=float).copy()
        self._powered = self.config.powered
        self._err = 0
        self._paused = False
        self._planned: _Planned | None = None
        self._canfd_target: np.ndarray | None = None
        self._joint_bias = np.zeros(6)  # the "offset" fault: pass-through following error (rad)
        self._canfd_last: np.ndarray | None = None
        self._canfd_rx = -1e9  # monotonic time of the last accepted canfd frame
        self._tools: dict[str, np.ndarray] = {"Arm_Tip": np.eye(4)}
        self._tool = "Arm_Tip"
        self._motion_time = 0.0
        self._n_messages = 0
        self.received: list[dict] = []
        self.received_t: list[float] = []  # time.monotonic() of each received message
        self.stopped_count = 0
        self._hist_t: list[float] = []
        self._hist_q: list[np.ndarray] = []
        self._conns: list[_Conn] = []
        self._push: tuple[str, int, float] | None = None  # (ip, port, period s)
        self._push_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.pushed = 0
        self._running = False
        self._threads: list[threading.Thread] = []
        self._srv: socket.socket | None = None

    # ------------------------------------------------------------------ lifecycle
    @property
    def port(self) -> int:
        """The bound TCP port."""
        return self._port

    @property
    def address(self) -> tuple[str, int]:
        """``(host, port)`` to connect to."""
        return self.host, self._port

    def start(self) -> ArmSimServer:
        """Bind, listen and start the threads; returns self."""
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((self.host, self._port))
        srv.listen(4)
        srv.settimeout(0.2)
        self._srv = srv
        self._port = srv.getsockname()[1]
        self._running = True
        for target, name in (
            (self._accept_loop, "accept"),
            (self._physics_loop, "physics"),
            (self._push_loop, "udp-push"),
        ):
            th = threading.Thread(target=target, name=f"arm-sim-{name}", daemon=True)
            th.start()
            self._threads.append(th)
        return self

    def stop(self) -> None:
        """Stop all threads and close all sockets (idempotent)."""
        self._running = False
        for c in list(self._conns):
            c.close()
        if self._srv is not None:
            self._srv.close()
        self._push_sock.close()
        for th in self._threads:
            th.join(timeout=2.0)
        self._threads.clear()

    def __enter__(self) -> ArmSimServer:
        return self.start() if not self._running else self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ inspection / API
    @property
    def q(self) -> np.ndarray:
        """Current joint angles (rad)."""
        with self._lock:
            return self._q.copy()

    @property
    def errors(self) -> int:
        """The latched error code (0 = none)."""
        with self._lock:
            return self._err

    @property
    def moving(self) -> bool:
        """True while a planned motion runs or the arm is still following a canfd target."""
        with self._lock:
            return self._planned is not None or (
                self._canfd_target is not None and not np.allclose(self._canfd_target, self._q)
            )

    def stop_push(self) -> None:
        """Stop the UDP realtime push (as if the controller's push died)."""
        with self._lock:
            self._push = None

    def add_fault(self, fault: Fault) -> None:
        """Inject a fault from now on."""
        with self._lock:
            self._faults.append(fault)

    def clear_faults(self) -> None:
        """Remove all injected faults."""
        with self._lock:
            self._faults.clear()

    def history(self) -> tuple[np.ndarray, np.ndarray]:
        """``(t, q)``: monotonic times (s) and joints (N x 6, rad) recorded while moving."""
        with self._lock:
            return np.array(self._hist_t), np.array(self._hist_q).reshape(-1, 6)

    def commands(self, name: str) -> list[dict]:
        """Every received message with ``command == name``."""
        with self._lock:
            return [m for m in self.received if m.get("command") == name]

    def command_times(self, name: str) -> np.ndarray:
        """Monotonic receive times (s) of every message with ``command == name``."""
        with self._lock:
            return np.array(
                [
                    t
                    for t, m in zip(self.received_t, self.received, strict=True)
                    if m.get("command") == name
                ]
            )

    def _fault(self, kind: str, command: str | None = None) -> Fault | None:
        for f in self._faults:
            if f.kind == kind and (f.command is None or command is None or f.command == command):
                return f
        return None

    # ------------------------------------------------------------------ threads
    def _accept_loop(self) -> None:
        while self._running:
            try:
                sock, addr = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn = _Conn(sock, addr)
            self._conns.append(conn)
            th = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            th.start()

    def _serve(self, conn: _Conn) -> None:
        splitter = FrameSplitter()
        conn.sock.settimeout(0.5)
        while self._running and not conn.closed:
            try:
                data = conn.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            if not data:
                break
            try:
                msgs = splitter.feed(data)
            except ProtocolError as e:
                msgs = getattr(e, "messages", [])
            for m in msgs:
                with self._lock:
                    drop = self._fault("drop")
                    if drop is not None and self._n_messages >= drop.after_messages:
                        self._faults.remove(drop)  # fires once
                        fire = True
                    else:
                        fire = False
                        self._n_messages += 1
                        self.received.append(m)
                        self.received_t.append(time.monotonic())
                if fire:
                    conn.close()
                    break
                self._handle(conn, m)
        conn.close()
        if conn in self._conns:
            self._conns.remove(conn)

    def _physics_loop(self) -> None:
        last = time.monotonic()
        while self._running:
            time.sleep(self.config.dt)
            now = time.monotonic()
            h = min(now - last, 0.05)
            last = now
            with self._lock:
                self._step(h, now)

    def _push_loop(self) -> None:
        next_t = time.monotonic()
        while self._running:
            with self._lock:
                push = self._push
                if push is not None:
                    msg = {
                        "state": "realtime_arm_joint_state",
                        "joint_status": {
                            "joint_position": joints_to_wire(self._q),
                            "joint_en_flag": [1 if self._powered else 0] * 6,
                            "joint_err_code": [0] * 6,
                        },
                        "waypoint": {
                            "position": pose_to_wire(self._reported_pose())[:3],
                            "euler": pose_to_wire(self._reported_pose())[3:],
                        },
                        **self._error_fields(self._err),
                    }
            if push is None:
                time.sleep(0.01)
                next_t = time.monotonic()
                continue
            try:
                self._push_sock.sendto(encode_message(msg), push[:2])
                self.pushed += 1
            except OSError:
                pass
            next_t += push[2]
            time.sleep(max(0.0, next_t - time.monotonic()))

    def _step(self, h: float, now: float) -> None:
        moving = False
        if self._planned is not None and not self._paused:
            p = self._planned
            p.elapsed += h
            tau = min(p.elapsed / p.duration, 1.0)
            self._q = p.q_at(tau)
            moving = True
            if tau >= 1.0:
                self._planned = None
                if self._fault("hang", p.command) is None and p.conn is not None:
                    p.conn.send(
                        {
                            "state": "current_trajectory_state",
                            "trajectory_state": True,
                            "device": 0,
                            "trajectory_connect": 0,
                        }
                    )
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
            p.conn.send(
                {
                    "state": "current_trajectory_state",
                    "trajectory_state": False,
                    "device": 0,
                    "trajectory_connect": 0,
                }
            )

    # ------------------------------------------------------------------ messages
    def _reply(self, conn: _Conn, command: str, msg: dict) -> None:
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

    def _error_fields(self, code: int) -> dict:
        shape = self.config.error_shape
        if shape == "arm_err":
            return {"arm_err": int(code), "sys_err": 0}
        if shape == "err":
            return {"err": int(code)}
        return {"err": [int(code)] if code else [0]}

    def _reported_pose(self) -> np.ndarray:
        return fk_flange(self._q) @ self._tools[self._tool]

    def _motion_refusal(self) -> int:
        if not self._powered:
            return ERR_DISABLED
        return self._err

    def _handle(self, conn: _Conn, m: dict) -> None:  # noqa: C901 - one branch per command
        cmd = m.get("command")
        if not isinstance(cmd, str):
            return
        with self._lock:
            err_fault = self._fault("error", cmd)
            if err_fault is not None and err_fault.command == cmd:
                code = err_fault.code
            else:
                code = 0
        if code and cmd == "movej_canfd":
            with self._lock:
                self._err = code
            return
        if code and cmd == "get_current_arm_state":
            with self._lock:
                st = {
                    "joint": joints_to_wire(self._q),
                    "pose": pose_to_wire(self._reported_pose()),
                    **self._error_fields(code),
                }
            self._reply(conn, cmd, {"state": "current_arm_state", "arm_state": st})
            return
        if code:
            if cmd in ACK_FIELDS:
                self._ack(conn, cmd, False, code)
            else:
                self._reply(conn, cmd, {"command": cmd, "err": code})
            return
        try:
            self._dispatch(conn, cmd, m)
        except (ProtocolError, CommandValidationError) as e:
            self._reply(conn, cmd, {"command": cmd, "receive_state": False, "error": str(e)})

    def _dispatch(self, conn: _Conn, cmd: str, m: dict) -> None:  # noqa: C901
        L = self._lock
        if cmd == "get_current_arm_state":
            with L:
                st = {
                    "joint": joints_to_wire(self._q),
                    "pose": pose_to_wire(self._reported_pose()),
                    **self._error_fields(self._err),
                }
            self._reply(conn, cmd, {"state": "current_arm_state", "arm_state": st})
        elif cmd == "get_joint_degree":
            with L:
                j = joints_to_wire(self._q)
            self._reply(conn, cmd, {"state": "joint_degree", "joint": j})
        elif cmd == "get_arm_power_state":
            with L:
                ps = 1 if self._powered else 0
            self._reply(conn, cmd, {"state": "arm_power_state", "power_state": ps})
        elif cmd == "set_arm_power":
            on = m.get("arm_power")
            if on not in (0, 1) or isinstance(on, bool):
                self._ack(conn, cmd, False)
                return
            with L:
                self._powered = on == 1
                if not self._powered:
                    self._halt(failed=True)
            self._ack(conn, cmd, True)
        elif cmd == "clear_system_err":
            with L:
                self._err = 0
            self._ack(conn, cmd, True)
        elif cmd in ("set_arm_stop", "set_arm_slow_stop"):
            with L:
                self._halt(failed=False)
            self._ack(conn, cmd, True)
        elif cmd == "set_arm_pause":
            with L:
                self._paused = True
            self._ack(conn, cmd, True)
        elif cmd == "set_arm_continue":
            with L:
                self._paused = False
            self._ack(conn, cmd, True)
        elif cmd == "set_manual_tool_frame":
            name = m.get("tool_name")
            if not isinstance(name, str) or not 1 <= len(name) <= 10:
                self._ack(conn, cmd, False)
                return
            X_ET = pose_from_wire(m.get("tool_pose"), "tool_pose")
            with L:
                # a new name only (existing frames change with update_tool_frame), at most 10
                ok = name not in self._tools and len(self._tools) < 10
                if ok:
                    self._tools[name] = X_ET
            self._ack(conn, cmd, ok)
        elif cmd == "update_tool_frame":
            name = m.get("tool_name")
            X_ET = pose_from_wire(m.get("tool_pose"), "tool_pose")
            with L:
                ok = name in self._tools and name != "Arm_Tip"
                if ok:
                    self._tools[name] = X_ET
            self._ack(conn, cmd, ok, 0 if ok else ERR_NO_TOOL)
        elif cmd == "set_change_tool_frame":
            name = m.get("tool_name")
            with L:
                ok = name in self._tools
                if ok:
                    self._tool = name
            self._ack(conn, cmd, ok, 0 if ok else ERR_NO_TOOL)
        elif cmd == "get_current_tool_frame":
            with L:
                msg = {
                    "state": "current_tool_frame",
                    "tool_name": self._tool,
                    "pose": pose_to_wire(self._tools[self._tool]),
                    "payload": 0,
                    "position": [0, 0, 0],
                }
            self._reply(conn, cmd, msg)
        elif cmd == "set_realtime_push":
            ip, port, cycle = m.get("ip"), m.get("port"), m.get("cycle")
            try:
                ok_ip = ipaddress.ip_address(ip).is_loopback or self.config.allow_remote
            except (ValueError, TypeError):
                ok_ip = False
            ok = (
                ok_ip
                and isinstance(port, int)
                and 0 < port < 65536
                and isinstance(cycle, int)
                and 1 <= cycle <= 200
            )
            if ok:
                with L:
                    self._push = (ip, port, 0.005 * cycle) if m.get("enable", True) else None
            self._ack(conn, cmd, ok)
        elif cmd == "get_arm_current_trajectory":
            with L:
                p = self._planned
                kind = "none" if p is None else p.command
                data = joints_to_wire(self._q)
            self._reply(conn, cmd, {"state": "arm_current_trajectory", "type": kind, "data": data})
        elif cmd == "movej":
            self._movej(conn, m)
        elif cmd == "movel":
            self._movel(conn, m)
        elif cmd == "movej_canfd":
            self._canfd(conn, m)
        else:
            self._reply(conn, cmd, {"command": cmd, "error": "unknown command"})

    def _speed(self, m: dict) -> float | None:
        v = m.get("v")
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v <= 100:
            return None
        return float(v) / 100.0

    def _movej(self, conn: _Conn, m: dict) -> None:
        q1 = joints_from_wire(m.get("joint"), "movej.joint")
        v = self._speed(m)
        if v is None:
            self._ack(conn, "movej", False)
            return
        with self._lock:
            refuse = self._motion_refusal()
            if not refuse and (np.any(q1 < rm65.Q_LOWER) or np.any(q1 > rm65.Q_UPPER)):
                refuse = ERR_LIMIT
                self._err = ERR_LIMIT
            if refuse:
                self._ack(conn, "movej", False, refuse)
                return
            q0 = self._q.copy()
            # smooth-step peak speed = 1.5 x mean speed; keep the peak at v x the limit
            T = float(np.max(1.5 * np.abs(q1 - q0) / (v * rm65.QD_MAX)))
            T = max(T / self.config.speed_factor, 0.02)
            self._canfd_target = None
            self._canfd_last = None  # a planned move ends any pass-through stream
            self._planned = _Planned("movej", conn, np.stack([q0, q1]), T)
            self._paused = False
        self._ack(conn, "movej", True)

    def _movel(self, conn: _Conn, m: dict) -> None:
        X_BT1 = pose_from_wire(m.get("pose"), "movel.pose")
        v = self._speed(m)
        if v is None:
            self._ack(conn, "movel", False)
            return
        with self._lock:
            refuse = self._motion_refusal()
            q0 = self._q.copy()
            X_ET = self._tools[self._tool]
        if refuse:
            self._ack(conn, "movel", False, refuse)
            return
        X_BE0 = fk_flange(q0)
        X_BE1 = X_BT1 @ invert(X_ET)
        X_BT0 = X_BE0 @ X_ET
        dist = float(np.linalg.norm(X_BT1[:3, 3] - X_BT0[:3, 3]))
        rots = Rotation.from_matrix(np.stack([X_BE0[:3, :3], X_BE1[:3, :3]]))
        ang = float((rots[0].inv() * rots[1]).magnitude())
        T = 1.5 * max(dist / (v * self.config.line_speed), ang / (v * self.config.angular_speed))
        n = int(np.clip(np.ceil(max(dist / 0.002, ang / 0.01)), 2, 2000))
        slerp = Slerp([0.0, 1.0], rots)
        path = [q0]
        q = q0
        for tau in np.linspace(0.0, 1.0, n + 1)[1:]:
            X = np.eye(4)
            X[:3, :3] = slerp([tau]).as_matrix()[0]
            X[:3, 3] = (1 - tau) * X_BE0[:3, 3] + tau * X_BE1[:3, 3]
            # T_ET is fixed, so interpolating the flange along the tool path: same line
            X_T = X @ X_ET
            X_T[:3, 3] = (1 - tau) * X_BT0[:3, 3] + tau * X_BT1[:3, 3]
            q = _ik_near(X_T @ invert(X_ET), q)
            if q is None:
                with self._lock:
                    self._err = ERR_IK
                self._ack(conn, "movel", False, ERR_IK)
                return
            path.append(q)
        with self._lock:
            self._canfd_target = None
            self._canfd_last = None
            T = max(T / self.config.speed_factor, 0.02)
            self._planned = _Planned("movel", conn, np.array(path), T)
            self._paused = False
        self._ack(conn, "movel", True)

    def _canfd(self, conn: _Conn, m: dict) -> None:
        q1 = joints_from_wire(m.get("joint"), "movej_canfd.joint")
        follow = m.get("follow")
        if not isinstance(follow, bool):
            return
        period = self.config.canfd_period or (0.01 if follow else 0.02)
        with self._lock:
            refuse = self._motion_refusal()
            if not refuse:
                prev = self._canfd_last if self._canfd_last is not None else self._q
                if np.any(q1 < rm65.Q_LOWER) or np.any(q1 > rm65.Q_UPPER):
                    refuse = self._err = ERR_LIMIT
                else:
                    try:
                        validate_canfd_step(prev, q1, period)
                    except CommandValidationError:
                        refuse = self._err = ERR_OVERSPEED
            if not refuse:
                self._planned = None
                self._canfd_target = q1
                self._canfd_last = q1
                self._canfd_rx = time.monotonic()
            fb = None
            if self.config.canfd_feedback:
                fb = {
                    "state": "joint_state",
                    "joint": joints_to_wire(self._q),
                    **self._error_fields(self._err),
                }
        if fb is not None:
            self._reply(conn, "movej_canfd", fb)


# --------------------------------------------------------------------------- CLI
def arm_sim_from_cli(args: argparse.Namespace) -> int:
    """``facewash arm-sim``: run the simulator in the foreground until Ctrl-C."""
    faults = [parse_fault(s) for s in getattr(args, "fault", []) or []]
    cfg_kwargs: dict = {}
    if getattr(args, "speed_factor", None) is not None:
        cfg_kwargs["speed_factor"] = float(args.speed_factor)
    if getattr(args, "error_shape", None):
        cfg_kwargs["error_shape"] = args.error_shape
    if getattr(args, "allow_remote", False):
        cfg_kwargs["allow_remote"] = True
    if getattr(args, "q0", None):
        try:
            q0 = [float(v) for v in args.q0.split(",")]
        except ValueError as e:
            raise ValueError(f"--q0 {args.q0!r}: expected 6 comma-separated degrees") from e
        if len(q0) != 6:
            raise ValueError(f"--q0 {args.q0!r}: expected 6 comma-separated degrees")
        cfg_kwargs["q_initial"] = np.deg2rad(q0)
    server = ArmSimServer(args.host, args.port, ArmSimConfig(**cfg_kwargs), faults)
    server.start()
    print(
        f"arm-sim: RM65 JSON protocol on {server.host}:{server.port}"
        + (f" with faults {', '.join(getattr(args, 'fault', []))}" if faults else "")
        + " (Ctrl-C to stop)",
        flush=True,
    )
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0
