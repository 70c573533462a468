"""RM65 TCP JSON protocol: framing, wire-unit conversion and message parsing, in ONE place.

Wire format (``shared/reference/realman_rm65.md`` section 2): compact one-line UTF-8 JSON
terminated by CR LF. Every number on the wire is an integer:

=====================  =================  =====================
quantity               wire unit          library unit
=====================  =================  =====================
joint angle            0.001 deg          rad
position x, y, z       1 um (0.001 mm)    m
Euler rx, ry, rz       0.001 rad (ZYX)    rad; R = Rz Ry Rx
quaternion w, x, y, z  1e-6               unitless
=====================  =================  =====================

Nothing else in facewash multiplies by these scale factors: the client and the arm simulator
both call the functions here.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from facewash.robot import rm65
from facewash.robot.transforms import from_quat_wxyz, from_rpy_zyx, make_pose, quat_wxyz, rpy_zyx

__all__ = [
    "TERMINATOR",
    "JOINT_UNITS_PER_DEG",
    "POS_UNITS_PER_M",
    "EULER_UNITS_PER_RAD",
    "QUAT_UNITS",
    "ERROR_CODES",
    "ACK_FIELDS",
    "RM65Error",
    "ProtocolError",
    "CommandValidationError",
    "ArmErrorReply",
    "ArmFault",
    "TrajectoryFailed",
    "ConnectionLost",
    "ReplyTimeout",
    "encode_message",
    "FrameSplitter",
    "joints_to_wire",
    "joints_from_wire",
    "pose_to_wire",
    "pose_from_wire",
    "pose_quat_to_wire",
    "pose_quat_from_wire",
    "quat_wxyz_to_wire",
    "ArmState",
    "parse_arm_state",
    "parse_realtime_state",
    "parse_error_codes",
    "describe_error",
    "validate_joints",
    "validate_canfd_step",
]

TERMINATOR = b"\r\n"
JOINT_UNITS_PER_DEG = 1000  # 0.001 deg
POS_UNITS_PER_M = 1_000_000  # 1 um
EULER_UNITS_PER_RAD = 1000  # 0.001 rad
QUAT_UNITS = 1_000_000  # 1e-6
MAX_MESSAGE_BYTES = 1 << 20  # a controller message is < 1 kB; anything this big is garbage

# Acknowledgements: {"command": NAME, FIELD: true|false} (section 2.3, 2.4, 2.6).
ACK_FIELDS: dict[str, str] = {
    "movej": "receive_state",
    "movel": "receive_state",
    "movej_p": "receive_state",
    "set_arm_stop": "arm_stop",
    "set_arm_slow_stop": "arm_slow_stop",
    "set_arm_pause": "arm_pause",
    "set_arm_continue": "arm_continue",
    "set_arm_power": "arm_power",
    "set_manual_tool_frame": "manual_tool_frame",
    "set_change_tool_frame": "change_tool_frame",
    "update_tool_frame": "update_state",
    "set_manual_work_frame": "manual_work_frame",
    "set_change_work_frame": "change_work_frame",
    "set_realtime_push": "state",
    "clear_system_err": "clear_state",
}

# System / arm error codes (errorList.md), the ones the driver and the simulator use by name.
ERROR_CODES: dict[int, str] = {
    0x0000: "OK",
    0x1001: "joint communication fault",
    0x1002: "target angle beyond limit",
    0x1003: "unreachable / singular (IK failure)",
    0x1004: "real-time kernel comms error",
    0x1005: "joint bus error",
    0x1006: "planner kernel error",
    0x1007: "joint over-speed",
    0x1008: "end interface board not connected",
    0x1009: "over velocity limit",
    0x100A: "over acceleration limit",
    0x100B: "joint brake not released",
    0x100C: "over-speed while drag-teaching",
    0x100D: "collision detected",
    0x100E: "no such work frame",
    0x100F: "no such tool frame",
    0x1010: "joint disabled error",
    0x1011: "arc planning error",
    0x1012: "self-collision",
    0x1013: "electronic fence hit",
    0x1014: "beyond joint soft limit",
    0x5003: "controller over-temperature",
}


# --------------------------------------------------------------------------- errors
class RM65Error(Exception):
    """Base class of every error raised by the RM65 driver stack."""


class ProtocolError(RM65Error, ValueError):
    """A message on the wire is malformed (not JSON, wrong field type or shape)."""


class CommandValidationError(RM65Error, ValueError):
    """A command was refused on the host before sending: it would be unsafe or ill-formed."""


class ArmErrorReply(RM65Error):
    """The arm answered a command with a failure (``false`` ack and/or a non-zero error code)."""

    def __init__(self, command: str, reply: dict, codes: Sequence[int] = ()) -> None:
        self.command = command
        self.reply = reply
        self.codes = tuple(int(c) for c in codes)
        super().__init__(
            f"arm refused '{command}': reply {json.dumps(reply, separators=(',', ':'))}"
            + (f" ({'; '.join(describe_error(c) for c in self.codes)})" if self.codes else "")
        )


class ArmFault(RM65Error):
    """The arm reports a non-zero system/arm error code in its state."""

    def __init__(self, codes: Sequence[int], where: str = "") -> None:
        self.codes = tuple(int(c) for c in codes)
        msg = "; ".join(describe_error(c) for c in self.codes)
        super().__init__(f"arm fault{(' ' + where) if where else ''}: {msg}")


class TrajectoryFailed(RM65Error):
    """``current_trajectory_state`` reported ``trajectory_state: false``."""


class ConnectionLost(RM65Error, ConnectionError):
    """The TCP connection to the arm closed or failed."""


class ReplyTimeout(RM65Error, TimeoutError):
    """No reply (or no completion message) arrived within the timeout."""


def describe_error(code: int) -> str:
    """``0x1002 target angle beyond limit`` style text for an arm error code."""
    return f"0x{int(code):04X} {ERROR_CODES.get(int(code), 'unknown error')}"


# --------------------------------------------------------------------------- framing
def encode_message(msg: dict) -> bytes:
    """One message as compact one-line UTF-8 JSON plus CR LF.

    Refuses anything that is not a dict with a string ``command`` or ``state`` key, and any
    non-finite float (JSON has no NaN/Inf; the controller would choke on them).
    """
    if not isinstance(msg, dict) or not (
        isinstance(msg.get("command"), str) or isinstance(msg.get("state"), str)
    ):
        raise ProtocolError(f"message must be a dict with a 'command' or 'state' key: {msg!r}")
    try:
        text = json.dumps(msg, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    except (TypeError, ValueError) as e:
        raise ProtocolError(f"message {msg.get('command', msg.get('state'))!r}: {e}") from e
    return text.encode("ascii") + TERMINATOR


class FrameSplitter:
    """Splits a TCP byte stream into messages at CR LF.

    ``feed(chunk)`` returns the complete messages (parsed dicts) in the bytes seen so far; a
    message split over several chunks, several messages in one chunk, and a CR LF split between
    two chunks are all handled. Empty lines are skipped. A line that is not a JSON object
    raises ``ProtocolError`` (after which the splitter keeps working on the following bytes).
    """

    def __init__(self, max_bytes: int = MAX_MESSAGE_BYTES) -> None:
        self._buf = bytearray()
        self._max = int(max_bytes)

    @property
    def pending(self) -> int:
        """Bytes held waiting for a terminator."""
        return len(self._buf)

    def feed(self, chunk: bytes) -> list[dict]:
        """Add ``chunk``; return the complete messages, in order."""
        self._buf.extend(chunk)
        out: list[dict] = []
        bad: list[str] = []
        while True:
            i = self._buf.find(TERMINATOR)
            if i < 0:
                break
            line = bytes(self._buf[:i])
            del self._buf[: i + len(TERMINATOR)]
            if not line.strip():
                continue
            try:
                msg = json.loads(line.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                bad.append(f"{line[:80]!r}: {e}")
                continue
            if not isinstance(msg, dict):
                bad.append(f"{line[:80]!r}: not a JSON object")
                continue
            out.append(msg)
        if len(self._buf) > self._max:
            n = len(self._buf)
            self._buf.clear()
            bad.append(f"{n} bytes without a CR LF terminator")
        if bad:
            err = ProtocolError("malformed message(s) on the wire: " + "; ".join(bad))
            err.messages = out  # the good messages are not lost
            raise err
        return out


# --------------------------------------------------------------------------- units
def _finite_vector(x: Iterable[float], n: int, what: str) -> np.ndarray:
    try:
        v = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as e:
        raise CommandValidationError(f"{what}: not a numeric vector: {x!r}") from e
    if v.shape != (n,):
        raise CommandValidationError(f"{what}: expected {n} values, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise CommandValidationError(f"{what}: non-finite value in {v.tolist()}")
    return v


def _int_list(x: object, n: int, what: str) -> list[int]:
    if not isinstance(x, list | tuple) or len(x) != n:
        raise ProtocolError(f"{what}: expected a list of {n} integers, got {x!r}")
    out = []
    for v in x:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ProtocolError(f"{what}: expected integers, got {x!r}")
        out.append(int(round(v)))
    return out


def joints_to_wire(q: Sequence[float]) -> list[int]:
    """Joint angles (6, rad) -> wire integers (0.001 deg)."""
    v = _finite_vector(q, 6, "joint angles (rad)")
    return [int(round(a)) for a in np.rad2deg(v) * JOINT_UNITS_PER_DEG]


def joints_from_wire(joint: object, what: str = "joint") -> np.ndarray:
    """Wire integers (0.001 deg) -> joint angles (6, rad)."""
    return np.deg2rad(np.asarray(_int_list(joint, 6, what), dtype=float) / JOINT_UNITS_PER_DEG)


def pose_to_wire(X: np.ndarray) -> list[int]:
    """4x4 pose (m) -> ``[x, y, z (um), rx, ry, rz (0.001 rad, ZYX)]``."""
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        raise CommandValidationError(f"pose: expected a finite 4x4 matrix, got shape {X.shape}")
    p = X[:3, 3] * POS_UNITS_PER_M
    e = rpy_zyx(X[:3, :3]) * EULER_UNITS_PER_RAD
    return [int(round(a)) for a in np.concatenate([p, e])]


def pose_from_wire(pose: object, what: str = "pose") -> np.ndarray:
    """``[x, y, z (um), rx, ry, rz (0.001 rad)]`` -> 4x4 pose (m)."""
    v = np.asarray(_int_list(pose, 6, what), dtype=float)
    return make_pose(from_rpy_zyx(v[3:] / EULER_UNITS_PER_RAD), v[:3] / POS_UNITS_PER_M)


def pose_quat_to_wire(X: np.ndarray) -> list[int]:
    """4x4 pose -> ``[x, y, z (um), w, qx, qy, qz (1e-6)]`` (the ``pose_quat`` field)."""
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        raise CommandValidationError(f"pose: expected a finite 4x4 matrix, got shape {X.shape}")
    v = np.concatenate([X[:3, 3] * POS_UNITS_PER_M, quat_wxyz(X[:3, :3]) * QUAT_UNITS])
    return [int(round(a)) for a in v]


def quat_wxyz_to_wire(R: np.ndarray) -> list[int]:
    """Rotation (3x3) -> ``[w, x, y, z]`` (1e-6), the UDP ``waypoint.quat``, w >= 0."""
    q = quat_wxyz(np.asarray(R, dtype=float))
    if q[0] < 0:
        q = -q
    return [int(round(a)) for a in q * QUAT_UNITS]


def pose_quat_from_wire(pose_quat: object, what: str = "pose_quat") -> np.ndarray:
    """``[x, y, z (um), w, qx, qy, qz (1e-6)]`` -> 4x4 pose (m)."""
    v = np.asarray(_int_list(pose_quat, 7, what), dtype=float)
    q = v[3:] / QUAT_UNITS
    nq = np.linalg.norm(q)
    if not 0.9 < nq < 1.1:
        raise ProtocolError(f"{what}: quaternion norm {nq:.4f} is not ~1")
    return make_pose(from_quat_wxyz(q / nq), v[:3] / POS_UNITS_PER_M)


# --------------------------------------------------------------------------- state
@dataclass(frozen=True)
class ArmState:
    """One ``current_arm_state`` reply in library units.

    ``q`` joint angles (6, rad); ``X_pose``: the active tool frame in the active work frame (4x4,
    m; the flange in {B} when no tool frame is set); ``errors``: the non-zero error codes from
    whichever field shape the firmware used; ``raw`` the message as received.
    """

    q: np.ndarray
    X_pose: np.ndarray
    errors: tuple[int, ...] = ()
    raw: dict = field(default_factory=dict, compare=False, repr=False)
    euler_mismatch: float = float("nan")  # rad, UDP quat vs euler (nan: not both given)

    @property
    def ok(self) -> bool:
        """True when the arm reports no error."""
        return not self.errors


def parse_error_codes(obj: dict, what: str = "arm_state") -> tuple[int, ...]:
    """Non-zero error codes of a state object, accepting all three documented shapes.

    ``{"arm_err": a, "sys_err": s}`` (protocol 3.7.4), ``{"err": e}`` (scalar, newer English
    docs) and ``{"err": [e1, e2, ...]}`` (array, ROS1 driver 2025). Missing fields mean no error.
    """
    codes: list[int] = []
    for key in ("arm_err", "sys_err", "err"):
        if key not in obj:
            continue
        v = obj[key]
        items = v if isinstance(v, list) else [v]
        for c in items:
            if isinstance(c, bool) or not isinstance(c, int | float):
                raise ProtocolError(f"{what}.{key}: expected integer error code(s), got {v!r}")
            if int(c) != 0:
                codes.append(int(c))
    return tuple(dict.fromkeys(codes))  # unique, in order


def parse_arm_state(msg: dict) -> ArmState:
    """Parse a ``{"state": "current_arm_state", "arm_state": {...}}`` message."""
    if msg.get("state") != "current_arm_state" or not isinstance(msg.get("arm_state"), dict):
        raise ProtocolError(f"not a current_arm_state message: {msg!r}")
    st = msg["arm_state"]
    q = joints_from_wire(st.get("joint"), "arm_state.joint")
    X = pose_from_wire(st.get("pose"), "arm_state.pose")
    return ArmState(q=q, X_pose=X, errors=parse_error_codes(st), raw=msg)


def parse_realtime_state(msg: dict) -> ArmState:
    """Parse a UDP ``realtime_arm_joint_state`` datagram (3rd-gen controller push).

    ``joint_status.joint_position`` (0.001 deg) and ``waypoint.position`` (um) with the
    orientation from ``quat`` (1e-6, w x y z) when present: the docs' ``euler`` examples are
    placeholders (``[2935, 2935, 2935]`` next to a consistent ``quat``,
    ``realman_rm65.md`` 1.7), so ``euler`` (0.001 rad) is used only without ``quat``. When
    both are present their disagreement (rad) is in :attr:`ArmState.euler_mismatch`.
    Errors in any of the three shapes.
    """
    if msg.get("state") != "realtime_arm_joint_state":
        raise ProtocolError(f"not a realtime_arm_joint_state datagram: {str(msg)[:120]}")
    js, wp = msg.get("joint_status"), msg.get("waypoint")
    if not isinstance(js, dict) or not isinstance(wp, dict):
        raise ProtocolError("realtime_arm_joint_state: joint_status and waypoint objects needed")
    q = joints_from_wire(js.get("joint_position"), "joint_status.joint_position")
    pos = _int_list(wp.get("position"), 3, "waypoint.position")
    mismatch = float("nan")
    if "quat" in wp:
        X = pose_quat_from_wire(pos + _int_list(wp["quat"], 4, "waypoint.quat"), "waypoint")
        if "euler" in wp:
            X_e = pose_from_wire(pos + _int_list(wp["euler"], 3, "waypoint.euler"), "waypoint")
            c = (np.trace(X[:3, :3].T @ X_e[:3, :3]) - 1.0) / 2.0
            mismatch = float(np.arccos(np.clip(c, -1.0, 1.0)))
    else:
        X = pose_from_wire(pos + _int_list(wp.get("euler"), 3, "waypoint.euler"), "waypoint")
    return ArmState(
        q=q,
        X_pose=X,
        errors=parse_error_codes(msg, "realtime_arm_joint_state"),
        raw=msg,
        euler_mismatch=mismatch,
    )


# --------------------------------------------------------------------------- validation
def validate_joints(q: Sequence[float], what: str = "joint target") -> np.ndarray:
    """Check a joint vector (6, rad) is finite and inside ``rm65.Q_LOWER..Q_UPPER``."""
    v = _finite_vector(q, 6, what)
    bad = np.nonzero((v < rm65.Q_LOWER) | (v > rm65.Q_UPPER))[0]
    if bad.size:
        j = int(bad[0])
        raise CommandValidationError(
            f"{what}: joint {j + 1} = {np.rad2deg(v[j]):.3f} deg outside the limit "
            f"[{np.rad2deg(rm65.Q_LOWER[j]):.1f}, {np.rad2deg(rm65.Q_UPPER[j]):.1f}] deg"
        )
    return v


def validate_canfd_step(
    q_prev: Sequence[float],
    q_next: Sequence[float],
    period: float,
    max_step: float = rm65.CANFD_MAX_STEP,
    max_speed: float = rm65.CANFD_MAX_SPEED,
    what: str = "movej_canfd frame",
) -> np.ndarray:
    """Check one pass-through frame against the previous one (rad, period in s).

    The controller ignores a frame that moves any joint more than ``max_step`` (10 deg) or
    faster than ``max_speed`` (180 deg/s, measured as step / period). Returns ``q_next``.
    """
    q1 = validate_joints(q_next, what)
    q0 = _finite_vector(q_prev, 6, f"{what} (previous frame)")
    if not (period > 0 and math.isfinite(period)):
        raise CommandValidationError(f"{what}: period must be > 0 s, got {period}")
    dq = np.abs(q1 - q0)
    j = int(np.argmax(dq))
    if dq[j] > max_step + 1e-12:
        raise CommandValidationError(
            f"{what}: joint {j + 1} steps {np.rad2deg(dq[j]):.3f} deg > "
            f"{np.rad2deg(max_step):.1f} deg per frame"
        )
    if dq[j] / period > max_speed * (1 + 1e-9):
        raise CommandValidationError(
            f"{what}: joint {j + 1} speed {np.rad2deg(dq[j] / period):.1f} deg/s > "
            f"{np.rad2deg(max_speed):.0f} deg/s at a {period * 1000:.1f} ms period"
        )
    return q1
