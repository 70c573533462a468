"""``RM65Client``: the RM65 TCP JSON driver (host side).

A reader thread splits the byte stream at CR LF and routes each message by its ``command`` key
(acks) or its ``state`` key (data and events such as ``current_trajectory_state``) into
waitable queues. Every wait has a timeout; a lost connection raises :class:`ConnectionLost`,
a refused command :class:`ArmErrorReply`. Units at this API are rad, m, s; the wire units live
in :mod:`facewash.hardware.protocol` only. Everything sent is validated first (types, ranges,
finite numbers, joint limits, the ``movej_canfd`` step/speed rule).
"""

from __future__ import annotations

import gc
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence

import numpy as np

from facewash.hardware.protocol import (
    ACK_FIELDS,
    ArmErrorReply,
    ArmFault,
    ArmState,
    CommandValidationError,
    ConnectionLost,
    FrameSplitter,
    ProtocolError,
    ReplyTimeout,
    TrajectoryFailed,
    encode_message,
    joints_from_wire,
    joints_to_wire,
    parse_arm_state,
    parse_error_codes,
    pose_to_wire,
    validate_canfd_step,
    validate_joints,
)
from facewash.hardware.session_log import SessionLog

__all__ = [
    "RM65Client",
    "MalformedReply",
    "parse_host_port",
    "MAX_HIGH_FOLLOW_PERIOD",
    "MAX_LOW_FOLLOW_PERIOD",
    "STATE_QUERIES",
    "FORCE_QUERIES",
]

# Minimum spacing between queries (shared/reference/realman_rm65.md 2.1: no faster than 20 ms
# on a 2nd-generation controller over normal Ethernet; realman_rm65_force.md 1: force no
# faster than 50 ms on 2nd gen). The client keeps them on every generation by default.
STATE_QUERIES = ("get_current_arm_state", "get_joint_degree")
FORCE_QUERIES = ("get_force_data",)
# keys that mark a command-keyed message as a failure rather than a query's data
_FAILURE_KEYS = ("error", "receive_state", "set_state", "get_state")


class MalformedReply(ProtocolError):
    """The arm answered with bytes that are not a protocol message (not JSON, not an object):
    a broken controller, or not a controller at that address."""


MAX_HIGH_FOLLOW_PERIOD = 0.010  # s: high-follow pass-through needs a period <= 10 ms
MAX_LOW_FOLLOW_PERIOD = 0.020  # s: low-follow on a normal Ethernet link, 20 ms


def parse_host_port(text: str, default_port: int = 8080) -> tuple[str, int]:
    """``"HOST:PORT"`` (or ``"HOST"``) -> ``(host, port)``; raises ValueError naming the text."""
    host, sep, port = str(text).rpartition(":")
    if not sep:
        host, port = str(text), str(default_port)
    try:
        p = int(port)
    except ValueError as e:
        raise ValueError(f"--arm {text!r}: port {port!r} is not an integer") from e
    if not host or not (0 < p < 65536):
        raise ValueError(f"--arm {text!r}: expected HOST:PORT")
    return host, p


class RM65Client:
    """A connection to an RM65 controller (or to :mod:`facewash.hardware.arm_sim`).

    ``timeout`` (s) bounds every wait for a reply unless a call gives its own. ``log`` records
    every message sent and received. ``canfd_period`` (s) and ``follow`` configure
    pass-through streaming (high-follow needs <= 10 ms, low-follow <= 20 ms). Use as a context
    manager or call :meth:`close`.
    """

    def __init__(
        self,
        host: str,
        port: int,
        timeout: float = 2.0,
        log: SessionLog | None = None,
        canfd_period: float = 0.01,
        follow: bool = True,
        connect_timeout: float = 3.0,
        state_spacing: float = 0.020,
        force_spacing: float = 0.050,
    ) -> None:
        if not (timeout > 0):
            raise ValueError(f"RM65Client timeout must be > 0 s, got {timeout}")
        if not (0.0 <= state_spacing <= 1.0 and 0.0 <= force_spacing <= 1.0):
            raise ValueError(
                f"RM65Client state_spacing={state_spacing}, force_spacing={force_spacing}: 0..1 s"
            )
        self.state_spacing, self.force_spacing = float(state_spacing), float(force_spacing)
        self._spacing_lock = threading.Lock()
        self._last_query: dict[str, float] = {}  # query group -> monotonic send time
        # (group, monotonic time) each spaced query was released to be sent, newest last
        self.query_releases: deque = deque(maxlen=1024)
        self.force_sensor: bool | None = None  # set by facewash.hardware.arm_check.identify
        self.host, self.port = str(host), int(port)
        self.timeout = float(timeout)
        self.log = log if log is not None else SessionLog(None)
        self._check_period(canfd_period, follow)
        self.canfd_period = float(canfd_period)
        self.follow = bool(follow)
        self._cond = threading.Condition()
        self._queues: dict[tuple[str, str], deque] = {}
        # replies still owed to requests that timed out: the next one on that key is stale
        self._stale: dict[tuple[str, str], int] = {}
        self._req_locks: dict[tuple[str, str], threading.Lock] = {}
        self._lost: ConnectionLost | None = None
        self._protocol_errors: list[str] = []
        self._send_lock = threading.Lock()
        self._canfd_last: np.ndarray | None = None
        self.stream_stats: dict[str, float] = {}
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=connect_timeout)
        except OSError as e:
            raise ConnectionLost(
                f"cannot connect to the arm at {self.host}:{self.port}: {e}"
            ) from e
        self._sock.settimeout(None)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.log.note("connect", host=self.host, port=self.port)
        self._closing = False
        self._reader = threading.Thread(target=self._read_loop, name="rm65-reader", daemon=True)
        self._reader.start()

    # ------------------------------------------------------------------ plumbing
    @staticmethod
    def _check_period(period: float, follow: bool) -> None:
        limit = MAX_HIGH_FOLLOW_PERIOD if follow else MAX_LOW_FOLLOW_PERIOD
        if not (0.0005 <= period <= limit + 1e-12):
            raise CommandValidationError(
                f"movej_canfd period {period * 1000:.1f} ms: must be in [0.5, {limit * 1000:.0f}]"
                f" ms for {'high' if follow else 'low'}-follow"
            )

    def _read_loop(self) -> None:
        splitter = FrameSplitter()
        reason = "connection closed by the arm"
        try:
            while True:
                data = self._sock.recv(65536)
                if not data:
                    break
                try:
                    msgs = splitter.feed(data)
                except ProtocolError as e:
                    msgs = getattr(e, "messages", [])
                    self.log.note("protocol_error", error=str(e))
                    with self._cond:
                        self._protocol_errors.append(str(e))
                        self._cond.notify_all()
                for m in msgs:
                    self._route(m)
        except OSError as e:
            reason = f"connection to the arm failed: {e}"
        if self._closing:
            reason = "connection closed by the host"
        with self._cond:
            self._lost = ConnectionLost(f"{reason} ({self.host}:{self.port})")
            self._cond.notify_all()
        self.log.note("disconnect", reason=reason)

    def _route(self, msg: dict) -> None:
        self.log.received(msg)
        if isinstance(msg.get("command"), str):
            key = ("command", msg["command"])
        elif isinstance(msg.get("state"), str):
            key = ("state", msg["state"])
        else:
            self.log.note("unroutable", msg=msg)
            return
        with self._cond:
            if self._stale.get(key, 0) > 0:
                # the late answer to a request that already timed out: never hand it to a
                # newer request (the protocol has no request ids; replies come in order)
                self._stale[key] -= 1
                self.log.note("stale_reply_dropped", key=list(key))
                return
            self._queues.setdefault(key, deque(maxlen=512)).append(msg)
            self._cond.notify_all()

    @property
    def connected(self) -> bool:
        """False once the connection is lost or closed."""
        return self._lost is None

    def send(self, msg: dict) -> None:
        """Send one message (validated, framed). Raises ConnectionLost."""
        data = encode_message(msg)
        if self._lost is not None:
            raise self._lost
        with self._send_lock:
            try:
                self._sock.sendall(data)
            except OSError as e:
                lost = ConnectionLost(f"sending to the arm at {self.host}:{self.port} failed: {e}")
                with self._cond:
                    self._lost = self._lost or lost
                    self._cond.notify_all()
                raise lost from e
        self.log.sent(msg)

    def _drain(self, *keys: tuple[str, str]) -> None:
        with self._cond:
            for k in keys:
                if k in self._queues:
                    self._queues[k].clear()

    def wait_for(
        self,
        keys: Sequence[tuple[str, str]],
        timeout: float | None = None,
        what: str = "",
        since_errors: int | None = None,
    ) -> dict:
        """Wait for the next message with one of ``keys`` (``("command"|"state", name)``).

        Raises :class:`MalformedReply` when a line that is not a protocol message arrives
        meanwhile (after ``since_errors`` malformed lines, default: from now on),
        :class:`ReplyTimeout` when nothing came, :class:`ConnectionLost`."""
        timeout = self.timeout if timeout is None else float(timeout)
        deadline = time.monotonic() + timeout
        with self._cond:
            n_bad = len(self._protocol_errors) if since_errors is None else since_errors
            while True:
                for k in keys:
                    q = self._queues.get(k)
                    if q:
                        return q.popleft()
                if len(self._protocol_errors) > n_bad:
                    raise MalformedReply(
                        f"malformed reply from the arm at {self.host}:{self.port}"
                        f"{(' (' + what + ')') if what else ''}: {self._protocol_errors[-1]}"
                    )
                if self._lost is not None:
                    raise self._lost
                left = deadline - time.monotonic()
                if left <= 0:
                    names = " or ".join(f"{a} '{b}'" for a, b in keys)
                    raise ReplyTimeout(
                        f"no {names} from the arm at {self.host}:{self.port} within "
                        f"{timeout:.2f} s{(' (' + what + ')') if what else ''}"
                    )
                self._cond.wait(left)

    def latest(self, kind: str, name: str) -> dict | None:
        """The newest queued message with that key, without removing it (None if none)."""
        with self._cond:
            q = self._queues.get((kind, name))
            return q[-1] if q else None

    def request(
        self,
        msg: dict,
        reply_state: str | None = None,
        timeout: float | None = None,
        reply_command: str | None = None,
    ):
        """Send ``msg`` and wait for its reply.

        Acks (``{"command": NAME, FIELD: bool}``) must be true and carry no error code, or
        :class:`ArmErrorReply` is raised. For queries (``reply_state`` given) a ``command``
        message with the query's name is accepted when it carries data (a documented
        command-keyed reply), else it is an error reply. ``reply_command``: the query is
        answered by a message with that ``command`` (``get_arm_software_info`` ->
        ``arm_software_info``). Thread-safe: concurrent requests expecting the same reply
        take turns. A reply that is not a protocol message raises :class:`MalformedReply`.
        """
        name = msg["command"]
        keys: list[tuple[str, str]] = [("command", name)]
        if reply_state is not None:
            keys.insert(0, ("state", reply_state))
        if reply_command is not None and reply_command != name:
            keys.insert(0, ("command", reply_command))
        with self._cond:
            lock = self._req_locks.setdefault(keys[0], threading.Lock())
        with lock:  # requests with the same reply key (from several threads) take turns
            self._drain(*keys)
            self._keep_spacing(name)
            with self._cond:
                n_bad = len(self._protocol_errors)
            self.send(msg)
            try:
                reply = self.wait_for(keys, timeout, f"reply to '{name}'", since_errors=n_bad)
            except ReplyTimeout:
                with self._cond:
                    self._stale[keys[0]] = self._stale.get(keys[0], 0) + 1
                raise
        if reply_state is not None and reply.get("state") == reply_state:
            return reply
        if reply_command is not None and reply.get("command") == reply_command:
            if self._is_data_reply(reply):
                return reply
            raise ArmErrorReply(name, reply, parse_error_codes(reply, f"reply to '{name}'"))
        if reply_state is not None and self._is_data_reply(reply):
            return reply  # a documented command-keyed query reply (e.g. 4th-gen power state)
        field = ACK_FIELDS.get(name)
        codes = parse_error_codes(reply, f"reply to '{name}'")
        ok = reply.get(field) is True if field is not None else False
        if reply_state is not None or not ok or codes:
            raise ArmErrorReply(name, reply, codes)
        return reply

    @staticmethod
    def _is_data_reply(reply: dict) -> bool:
        """A ``command``-keyed answer to a query that carries data, not a failure: some
        documented queries reply that way (``get_arm_power_state`` on 4th-gen controllers,
        ``get_realtime_push``, ``get_DH_data``, ``get_force_data``)."""
        data = [k for k in reply if k != "command"]
        if not data or any(k in reply for k in _FAILURE_KEYS):
            return False
        try:
            return not parse_error_codes(reply)
        except ProtocolError:
            return False

    def _keep_spacing(self, name: str) -> None:
        """Sleep until the query group of ``name`` may be sent again (state queries
        ``state_spacing`` s apart, force queries ``force_spacing`` s)."""
        if name in STATE_QUERIES:
            group, gap = "state", self.state_spacing
        elif name in FORCE_QUERIES:
            group, gap = "force", self.force_spacing
        else:
            return
        with self._spacing_lock:
            wait = self._last_query.get(group, -1e9) + gap - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            now = self._last_query[group] = time.monotonic()
            self.query_releases.append((group, now))

    def close(self) -> None:
        """Close the connection (idempotent)."""
        self._closing = True
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()
        self._reader.join(timeout=2.0)

    def __enter__(self) -> RM65Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ queries
    def get_current_arm_state(self, check: bool = False, timeout: float | None = None) -> ArmState:
        """Joints (rad), reported pose (m) and error codes. ``check``: raise ArmFault on error."""
        reply = self.request({"command": "get_current_arm_state"}, "current_arm_state", timeout)
        st = parse_arm_state(reply)
        if check and st.errors:
            raise ArmFault(st.errors, "in current_arm_state")
        return st

    def get_joint_degree(self, timeout: float | None = None) -> np.ndarray:
        """Joint angles (6, rad) from ``get_joint_degree``."""
        reply = self.request({"command": "get_joint_degree"}, "joint_degree", timeout)
        return joints_from_wire(reply.get("joint"), "joint_degree.joint")

    def set_realtime_push(
        self, ip: str, port: int, cycle: float = 0.005, enable: bool = True, timeout=None
    ) -> None:
        """Ask the controller to push ``realtime_arm_joint_state`` datagrams to ``ip:port``
        every ``cycle`` s (a multiple of 5 ms, 5 ms..1 s); ``enable=False`` stops it.
        ``force_coordinate`` is sent only to an arm known to carry a force sensor
        (:attr:`force_sensor`, set when the arm was identified), as the vendor SDK does."""
        n = int(round(cycle / 0.005))
        if not (1 <= n <= 200) or abs(n * 0.005 - cycle) > 1e-9:
            raise CommandValidationError(f"realtime push cycle {cycle} s: a multiple of 5 ms")
        if not (0 < int(port) < 65536) or not isinstance(ip, str) or not ip:
            raise CommandValidationError(f"realtime push target {ip!r}:{port}: invalid")
        msg = {
            "command": "set_realtime_push",
            "cycle": n,
            "enable": bool(enable),
            "port": int(port),
        }
        if self.force_sensor:
            msg["force_coordinate"] = 0  # the sensor frame; left out without a sensor (SDK)
        msg["ip"] = ip
        self.request(msg, None, timeout)

    def get_arm_current_trajectory(self, timeout: float | None = None) -> str:
        """What the arm is running now: ``"none"``, ``"movej"``, ``"movel"``, ``"movec"``..."""
        reply = self.request(
            {"command": "get_arm_current_trajectory"}, "arm_current_trajectory", timeout
        )
        kind = reply.get("type")
        if not isinstance(kind, str):
            raise ProtocolError(f"arm_current_trajectory.type: expected a string, got {kind!r}")
        return kind

    def get_arm_power_state(self, timeout: float | None = None) -> bool:
        """True when the arm is powered."""
        reply = self.request({"command": "get_arm_power_state"}, "arm_power_state", timeout)
        ps = reply.get("power_state")  # state- or command-keyed, as the firmware has it
        if isinstance(ps, bool) or ps not in (0, 1):
            raise ProtocolError(f"arm_power_state.power_state: expected 0 or 1, got {ps!r}")
        return ps == 1

    def set_arm_power(self, on: bool = True, timeout: float | None = None) -> None:
        """Power the arm on (True) or off."""
        self.request({"command": "set_arm_power", "arm_power": 1 if on else 0}, None, timeout)

    def clear_system_err(self, timeout: float | None = None) -> None:
        """Clear the controller's system error."""
        self.request({"command": "clear_system_err"}, None, timeout)

    # ------------------------------------------------------------------ frames
    @staticmethod
    def _tool_msg(command: str, name: str, X_ET, payload_kg: float, p_ECom) -> dict:
        if not isinstance(name, str) or not (1 <= len(name) <= 10) or not name.isascii():
            raise CommandValidationError(f"tool frame name {name!r}: 1-10 ASCII characters")
        if not (0.0 <= float(payload_kg) <= 5.0):
            raise CommandValidationError(f"tool payload {payload_kg} kg outside [0, 5] kg")
        com = np.asarray(p_ECom, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)) or np.any(np.abs(com) > 1.0):
            raise CommandValidationError(f"tool COM {p_ECom!r}: 3 finite values within 1 m")
        X = np.asarray(X_ET, dtype=float)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)) or np.linalg.norm(X[:3, 3]) > 0.5:
            raise CommandValidationError("tool pose: a finite 4x4 within 0.5 m of the flange")
        return {
            "command": command,
            "tool_name": name,
            "tool_pose": pose_to_wire(X),
            "payload": int(round(float(payload_kg) * 1000.0)),  # g
            "position": [int(round(v)) for v in com * 1e6],  # 0.001 mm
        }

    def set_manual_tool_frame(
        self,
        name: str,
        X_ET: np.ndarray,
        payload_kg: float = 0.0,
        p_ECom: Sequence[float] = (0.0, 0.0, 0.0),
        timeout: float | None = None,
    ) -> None:
        """Define a new tool frame ``name`` at ``X_ET`` (4x4, m, flange frame); payload kg,
        payload COM ``p_ECom`` (m, flange frame)."""
        msg = self._tool_msg("set_manual_tool_frame", name, X_ET, payload_kg, p_ECom)
        self.request(msg, None, timeout)

    def update_tool_frame(
        self,
        name: str,
        X_ET: np.ndarray,
        payload_kg: float = 0.0,
        p_ECom: Sequence[float] = (0.0, 0.0, 0.0),
        timeout: float | None = None,
    ) -> None:
        """Change the existing tool frame ``name`` (same arguments as set_manual_tool_frame)."""
        msg = self._tool_msg("update_tool_frame", name, X_ET, payload_kg, p_ECom)
        self.request(msg, None, timeout)

    def define_tool_frame(
        self,
        name: str,
        X_ET: np.ndarray,
        payload_kg: float = 0.0,
        p_ECom: Sequence[float] = (0.0, 0.0, 0.0),
        timeout: float | None = None,
    ) -> None:
        """Create tool frame ``name`` or, if the controller refuses because it exists, update
        it; then make it the active tool frame."""
        try:
            self.set_manual_tool_frame(name, X_ET, payload_kg, p_ECom, timeout)
        except ArmErrorReply:
            self.update_tool_frame(name, X_ET, payload_kg, p_ECom, timeout)
        self.set_change_tool_frame(name, timeout)

    def set_change_tool_frame(self, name: str, timeout: float | None = None) -> None:
        """Make tool frame ``name`` the active one."""
        if not isinstance(name, str) or not (1 <= len(name) <= 10):
            raise CommandValidationError(f"tool frame name {name!r}: 1-10 characters")
        self.request({"command": "set_change_tool_frame", "tool_name": name}, None, timeout)

    # ------------------------------------------------------------------ motion
    @staticmethod
    def _check_speed(v: float) -> int:
        if isinstance(v, bool) or not isinstance(v, int | float) or not (1 <= v <= 100):
            raise CommandValidationError(f"speed ratio v={v!r}: must be a number in [1, 100] %")
        return int(round(v))

    def movej(self, q: Sequence[float], v: float = 10, timeout: float | None = None) -> None:
        """Planned joint move to ``q`` (6, rad) at ``v`` % of the joint speed limits.

        Returns at the ack; wait for arrival with :meth:`wait_trajectory`.
        """
        qv = validate_joints(q, "movej target")
        self._drain(("state", "current_trajectory_state"))
        msg = {
            "command": "movej",
            "joint": joints_to_wire(qv),
            "v": self._check_speed(v),
            "r": 0,
            "trajectory_connect": 0,
        }
        self.request(msg, None, timeout)

    def movel(self, X_pose: np.ndarray, v: float = 10, timeout: float | None = None) -> None:
        """Planned straight-line move of the active tool frame to ``X_pose`` (4x4, m, {B})."""
        X = np.asarray(X_pose, dtype=float)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)) or np.linalg.norm(X[:3, 3]) > 1.0:
            raise CommandValidationError("movel target: a finite 4x4 pose within 1 m of the base")
        self._drain(("state", "current_trajectory_state"))
        msg = {
            "command": "movel",
            "pose": pose_to_wire(X),
            "v": self._check_speed(v),
            "r": 0,
            "trajectory_connect": 0,
        }
        self.request(msg, None, timeout)

    def wait_trajectory(self, timeout: float | None = None) -> dict:
        """Wait for the arm joints' ``current_trajectory_state``; False raises TrajectoryFailed."""
        deadline = time.monotonic() + (self.timeout if timeout is None else float(timeout))
        while True:
            left = max(0.0, deadline - time.monotonic())
            msg = self.wait_for(
                [("state", "current_trajectory_state")], left, what="motion completion"
            )
            if msg.get("device", 0) != 0:
                continue  # gripper / hand / lift: not ours
            if msg.get("trajectory_state") is not True:
                raise TrajectoryFailed(f"the arm reports the motion failed: {msg}")
            if msg.get("trajectory_connect", 0) == 1:
                continue  # a linked segment finished; more follow
            return msg

    def set_arm_stop(self, timeout: float | None = None) -> None:
        """Quick stop (emergency-style) of any motion."""
        self._canfd_last = None
        self.request({"command": "set_arm_stop"}, None, timeout)

    def set_arm_slow_stop(self, timeout: float | None = None) -> None:
        """Slow stop along the path."""
        self._canfd_last = None
        self.request({"command": "set_arm_slow_stop"}, None, timeout)

    def set_arm_pause(self, timeout: float | None = None) -> None:
        """Pause the running planned motion."""
        self.request({"command": "set_arm_pause"}, None, timeout)

    def set_arm_continue(self, timeout: float | None = None) -> None:
        """Resume a paused motion."""
        self.request({"command": "set_arm_continue"}, None, timeout)

    def stop_best_effort(self, timeout: float = 1.0) -> str | None:
        """Try ``set_arm_stop``; return None on success, else the reason it failed (no raise)."""
        try:
            self.set_arm_stop(timeout=timeout)
            return None
        except Exception as e:  # noqa: BLE001 - a stop attempt must never raise
            return f"{type(e).__name__}: {e}"

    # ------------------------------------------------------------------ pass-through
    def begin_canfd(self, q_start: Sequence[float]) -> None:
        """Start a pass-through stream from the measured joints ``q_start`` (rad)."""
        self._canfd_last = validate_joints(q_start, "movej_canfd start (measured joints)")

    def movej_canfd(self, q: Sequence[float]) -> None:
        """Send one pass-through frame (rad). No reply is awaited (3rd-gen controllers send
        none). The frame is refused unless it is within the joint limits and within 10 deg and
        180 deg/s (at ``canfd_period``) of the previous frame; call :meth:`begin_canfd` first.
        """
        if self._canfd_last is None:
            raise CommandValidationError("movej_canfd: call begin_canfd(measured q) first")
        qv = validate_canfd_step(self._canfd_last, q, self.canfd_period)
        self.send({"command": "movej_canfd", "joint": joints_to_wire(qv), "follow": self.follow})
        self._canfd_last = qv

    def stream_joints(
        self,
        qs: np.ndarray,
        on_frame: Callable[[int, np.ndarray], None] | None = None,
    ) -> dict[str, float]:
        """Stream joint frames ``qs`` (N x 6, rad) at a steady ``canfd_period``.

        Frames are validated as a whole before the first is sent (limits, step, speed from the
        previous frame or the :meth:`begin_canfd` start). ``on_frame(k, q_k)`` runs after each
        send (for tracking checks; an exception aborts the stream). If the host falls behind by
        more than a period, the schedule is re-anchored rather than bursting late frames.
        Returns timing statistics (s): ``frames``, ``max_late``, ``reanchors``.
        """
        qs = np.asarray(qs, dtype=float)
        if qs.ndim != 2 or qs.shape[1] != 6 or len(qs) == 0:
            raise CommandValidationError(f"stream_joints: expected N x 6 joints, got {qs.shape}")
        if self._canfd_last is None:
            raise CommandValidationError("stream_joints: call begin_canfd(measured q) first")
        prev = self._canfd_last
        for k, q in enumerate(qs):
            prev = validate_canfd_step(prev, q, self.canfd_period, what=f"stream frame {k}")
        period = self.canfd_period
        gc_was_enabled = gc.isenabled()
        gc.disable()  # no collector pauses inside the stream; re-enabled right after
        try:
            return self._stream(qs, on_frame, period)
        finally:
            if gc_was_enabled:
                gc.enable()

    def _stream(self, qs: np.ndarray, on_frame, period: float) -> dict[str, float]:
        t0 = time.perf_counter()
        max_late, reanchors = 0.0, 0
        for k, q in enumerate(qs):
            target = t0 + k * period
            now = time.perf_counter()
            if target > now:
                time.sleep(target - now)  # Linux sleep overshoots by ~0.1 ms: good enough
            late = time.perf_counter() - target
            max_late = max(max_late, late)
            if late > period:
                t0 += late
                reanchors += 1
            self.movej_canfd(q)
            if on_frame is not None:
                on_frame(k, q)
        self.stream_stats = {"frames": float(len(qs)), "max_late": max_late, "reanchors": reanchors}
        return self.stream_stats
