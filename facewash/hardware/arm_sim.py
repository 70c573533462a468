"""A protocol-level RM65 controller simulator: a TCP server on 127.0.0.1 speaking the JSON
protocol of ``shared/reference/realman_rm65.md`` section 2 and answering the vendor SDK's
handshake (``shared/reference/realman_rm65_sdk.md``), backed by the arm's kinematics.

Which controller generation each behaviour follows (``ArmSimConfig.generation``, default 3;
``--generation 2`` and the shape flags emulate older firmware):

===========================================  ==========  =====================================
behaviour                                    generation  source
===========================================  ==========  =====================================
``get_arm_software_info`` (Product_version,  3           RM_API2 log of an RM65-BI, V1.5.6
algorithm/ctrl/dynamic/plan info)
``get_arm_software_version``                 2           vendor ROS driver (Armsoftversion)
``get_DH_data`` (the model's MDH table)      3           rm_docs armConfig.md
``get_realtime_push`` / UDP push, 5 ms       3           rm_docs udpConfig.md, RM_API2 logs
UDP ``waypoint`` position + euler + quat,    3           rm_docs udpConfig.md; SDK 1.1.6
``err`` array, ``arm_current_status``
``err`` array in ``current_arm_state``       3 (newest)  vendor ROS1 driver 2025; SDK 1.1.6
``arm_err`` + ``sys_err``                    2 / 3.7.4   rm_docs armState.md, RM_API2 log V1.5.6
no TCP reply to ``movej_canfd``              3           rm_docs motionConfig.md
``joint_state`` reply per canfd frame        2           rm_docs motionConfig.md
``current_trajectory_state`` with device,    3           RM_API2 log V1.5.6
trajectory_connect
latched error cleared by the next planned    all         rm_docs armState.md (clear_system_err)
motion command (``movej``/``movel``)
``get_arm_power_state`` keyed by ``command`` 4           rm_docs robot4th (``--command-keyed``)
work/tool frames, install pose, joint        2 and 3     RM_API2 logs (V1.5.6, V1.6.1)
limits / max speed / max acc
===========================================  ==========  =====================================

What it models (units: rad, m, s inside; wire units via :mod:`facewash.hardware.protocol`):
``movej`` at ``v`` % of the joint speed limits (smooth-step profile), ``movel`` as a straight
line of the active tool frame in the active work frame (seeded IK per step, 0.25 m/s and
0.6 rad/s at 100 %), both acked with ``receive_state`` and finished by an unprompted
``current_trajectory_state``; ``movej_canfd`` pass-through (the arm follows each frame at the
joint speed limits; a frame beyond the joint limits (0x1002) or breaking the 10 deg /
180 deg/s rule (0x1009) is ignored and latches the error; frames are ignored while an error
is latched); power, stop / slow stop, pause / continue, tool and work frames. ``model``
"6F" or "B" (d6 172.5 / 144 mm, :mod:`facewash.hardware.arm_models`) sets the kinematics, the
``Product_version`` and the DH data. Every message in and out goes to ``log`` (a
:class:`~facewash.hardware.session_log.SessionLog`, from the controller's side: ``rx`` = from
the client) for :mod:`facewash.hardware.protocol_rules`. Faults: :mod:`.arm_sim_faults`.
"""

from __future__ import annotations

import argparse
import ipaddress
import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from facewash.hardware import arm_sim_replies as rep
from facewash.hardware.arm_models import model_by_name
from facewash.hardware.arm_sim_commands import SimCommands, _Conn
from facewash.hardware.arm_sim_faults import (
    ERR_COLLISION,
    ERR_DISABLED,
    ERR_IK,
    ERR_LIMIT,
    ERR_NO_TOOL,
    ERR_NO_WORK,
    ERR_OVERSPEED,
    Fault,
    parse_fault,
)
from facewash.hardware.protocol import FrameSplitter, ProtocolError, encode_message
from facewash.hardware.session_log import SessionLog
from facewash.robot import rm65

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
    "ERR_NO_WORK",
]

_SHAPES = ("arm_err", "err", "err_array")


def _default_q0() -> np.ndarray:
    return np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])


@dataclass(frozen=True)
class ArmSimConfig:
    """Simulator settings. Angles rad, times s, speeds SI.

    ``model``: "6F" (default) or "B"; ``generation``: 3 (default) or 2 (see the module table).
    ``speed_factor`` scales the speed of planned moves (movej/movel) only: 10 = ten times the
    real arm, for short tests. ``dt`` is the physics step. ``error_shape``: ``"arm_err"``
    (``arm_err`` + ``sys_err``), ``"err"`` (scalar) or ``"err_array"``; None: ``err_array``
    on generation 3, ``arm_err`` on 2. ``canfd_feedback``: the 2nd-generation ``joint_state``
    reply per frame (None: on generation 2). ``canfd_period`` is the nominal frame period the
    180 deg/s rule is judged at (None: 10 ms high-follow, 20 ms low-follow).
    ``command_keyed``: answer ``get_arm_power_state`` with a ``command`` key (4th gen).
    ``allow_remote`` must be True to bind anything but a loopback address. ``log_path``: also
    write the session log (JSON lines) there.
    """

    q_initial: np.ndarray = field(default_factory=_default_q0)
    speed_factor: float = 1.0
    dt: float = 0.002
    powered: bool = True
    model: str = "6F"
    generation: int = 3
    error_shape: str | None = None
    canfd_feedback: bool | None = None
    canfd_period: float | None = None
    command_keyed: bool = False
    line_speed: float = 0.25  # m/s at v = 100 %
    angular_speed: float = 0.6  # rad/s at v = 100 %
    allow_remote: bool = False
    log_path: Path | None = None

    def __post_init__(self) -> None:
        q = np.asarray(self.q_initial, dtype=float)
        if q.shape != (6,) or np.any(q < rm65.Q_LOWER) or np.any(q > rm65.Q_UPPER):
            raise ValueError("ArmSimConfig.q_initial: 6 joint angles (rad) within the limits")
        if not (self.speed_factor > 0 and 0 < self.dt <= 0.02):
            raise ValueError("ArmSimConfig: speed_factor > 0 and dt in (0, 0.02] s")
        if self.error_shape is not None and self.error_shape not in _SHAPES:
            raise ValueError(f"ArmSimConfig.error_shape={self.error_shape!r}: one of {_SHAPES}")
        if self.generation not in (2, 3):
            raise ValueError(f"ArmSimConfig.generation={self.generation!r}: 2 or 3")
        model_by_name(self.model)

    @property
    def shape(self) -> str:
        """The error-field shape in use."""
        if self.error_shape is not None:
            return self.error_shape
        return "err_array" if self.generation >= 3 else "arm_err"

    @property
    def feedback(self) -> bool:
        """True when each movej_canfd frame is answered (2nd generation)."""
        return self.generation == 2 if self.canfd_feedback is None else bool(self.canfd_feedback)


class ArmSimServer(SimCommands):
    """The simulated controller. ``start()`` binds (port 0 = a free port) and runs the accept,
    client, physics and UDP-push threads; ``stop()`` ends them. Use as a context manager.

    Inspection API (thread-safe): ``q`` (rad), ``errors``, ``received`` (every message, in
    order; ``received_t`` their monotonic times), ``commands(name)``, ``command_times(name)``,
    ``history()`` (times s, joints rad of the motion), ``stopped_count``, ``log`` (every
    message in and out, for :func:`facewash.hardware.protocol_rules.check_session`).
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
        self.model = model_by_name(self.config.model)
        self.log = SessionLog(self.config.log_path, keep_in_memory=True)
        self._init_state(faults)
        self._conns: list[_Conn] = []
        self._push_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.pushed = 0
        self._running = False
        self._threads: list[threading.Thread] = []
        self._srv: socket.socket | None = None

    def _init_state(self, faults: Sequence[Fault]) -> None:
        """The controller's state at power-up."""
        self._lock = threading.RLock()
        self._faults: list[Fault] = list(faults)
        self._q = np.asarray(self.config.q_initial, dtype=float).copy()
        self._powered = self.config.powered
        self._err = 0
        self._paused = False
        self._planned = None
        self._canfd_target: np.ndarray | None = None
        self._joint_bias = np.zeros(6)  # the "offset" fault: pass-through following error (rad)
        self._canfd_last: np.ndarray | None = None
        self._canfd_rx = -1e9  # monotonic time of the last accepted canfd frame
        self._tools: dict[str, np.ndarray] = {"Arm_Tip": np.eye(4)}
        self._tool = "Arm_Tip"
        self._works: dict[str, np.ndarray] = {"World": np.eye(4)}
        self._work = "World"
        self._motion_time = 0.0
        self._n_messages = 0
        self.received: list[dict] = []
        self.received_t: list[float] = []  # time.monotonic() of each received message
        self.stopped_count = 0
        self._hist_t: list[float] = []
        self._hist_q: list[np.ndarray] = []
        # UDP push: (ip, port, cycle in 5 ms units, force_coordinate); off until enabled
        self._push_cfg = ("127.0.0.1", 8089, 1, 0)
        self._push_on = False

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
        self.log.note(
            "arm_sim_start",
            port=self._port,
            model=self.model.name,
            generation=self.config.generation,
            shape=self.config.shape,
        )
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
        self.log.close()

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
            self._push_on = False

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
            conn = _Conn(sock, addr, self.log)
            self._conns.append(conn)
            th = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            th.start()

    def _take(self, m: dict) -> bool:
        """Record a received message; False when the ``drop`` fault closes the link now."""
        now = time.monotonic()
        with self._lock:
            drop = self._fault("drop")
            if drop is not None and self._n_messages >= drop.after_messages:
                self._faults.remove(drop)  # fires once
                return False
            self._n_messages += 1
            self.received.append(m)
            self.received_t.append(now)
        self.log.received(m)
        return True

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
                self.log.note("malformed_request", error=str(e))
            for m in msgs:
                if not self._take(m):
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
                on, (ip, port, cycle, _) = self._push_on, self._push_cfg
                if on:
                    msg = rep.udp_state(
                        self._q,
                        self._reported_pose(),
                        self._err,
                        self.config.shape,
                        self._powered,
                        self._planned is not None,
                    )
            if not on:
                time.sleep(0.01)
                next_t = time.monotonic()
                continue
            try:
                self._push_sock.sendto(encode_message(msg), (ip, port))
                self.pushed += 1
            except OSError:
                pass
            next_t += 0.005 * cycle
            time.sleep(max(0.0, next_t - time.monotonic()))


# --------------------------------------------------------------------------- CLI
def _q0_from_text(text: str) -> np.ndarray:
    """``--q0 a,b,c,d,e,f`` (deg) -> rad; ValueError naming the option."""
    try:
        q0 = [float(v) for v in text.split(",")]
    except ValueError as e:
        raise ValueError(f"--q0 {text!r}: expected 6 comma-separated degrees") from e
    if len(q0) != 6:
        raise ValueError(f"--q0 {text!r}: expected 6 comma-separated degrees")
    return np.deg2rad(q0)


def config_from_cli(args: argparse.Namespace) -> ArmSimConfig:
    """The :class:`ArmSimConfig` of the ``facewash arm-sim`` options."""
    kw: dict = {}
    if getattr(args, "speed_factor", None) is not None:
        kw["speed_factor"] = float(args.speed_factor)
    if getattr(args, "error_shape", None):
        kw["error_shape"] = args.error_shape
    if getattr(args, "allow_remote", False):
        kw["allow_remote"] = True
    if getattr(args, "q0", None):
        kw["q_initial"] = _q0_from_text(args.q0)
    if getattr(args, "model", None):
        kw["model"] = model_by_name(args.model).name
    if getattr(args, "generation", None) is not None:
        kw["generation"] = int(args.generation)
    if getattr(args, "command_keyed", False):
        kw["command_keyed"] = True
    if getattr(args, "log", None):
        kw["log_path"] = Path(args.log)
    return ArmSimConfig(**kw)


def arm_sim_from_cli(args: argparse.Namespace) -> int:
    """``facewash arm-sim``: run the simulator in the foreground until Ctrl-C (or SIGTERM)."""
    import signal

    faults = [parse_fault(s) for s in getattr(args, "fault", []) or []]
    server = ArmSimServer(args.host, args.port, config_from_cli(args), faults)
    server.start()
    cfg = server.config
    print(
        f"arm-sim: RM65-{server.model.name} (generation {cfg.generation} controller, "
        f"{cfg.shape} errors) JSON protocol on {server.host}:{server.port}"
        + (f" with faults {', '.join(getattr(args, 'fault', []))}" if faults else "")
        + " (Ctrl-C to stop)",
        flush=True,
    )

    def _term(*_: object) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, _term)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        server.stop()
    return 0
