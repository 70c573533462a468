"""Fault injection of the arm simulator (:mod:`facewash.hardware.arm_sim`, CLI ``--fault``).

``drop=N`` close the connection when the (N+1)-th message arrives; ``delay=T[@command]``
answer after T s, stalling the connection; ``latency=T[@command]`` answer T s later without
stalling; ``error=command:code`` answer that command with a failure and the code;
``estop=T[:code]`` after T s of motion stop the arm and report the code (default 0x100D);
``hang[=command]`` never send the completion; ``offset=RAD[@T]`` after T s of motion joint 1
follows movej_canfd frames RAD off (a tracking deviation with no error code); ``garbage[=cmd]``
answer with bytes that are not JSON (a broken controller or the wrong server).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "Fault",
    "parse_fault",
    "ERR_LIMIT",
    "ERR_IK",
    "ERR_OVERSPEED",
    "ERR_COLLISION",
    "ERR_NO_TOOL",
    "ERR_NO_WORK",
    "ERR_DISABLED",
]

ERR_LIMIT = 0x1002
ERR_IK = 0x1003
ERR_OVERSPEED = 0x1009
ERR_COLLISION = 0x100D
ERR_NO_TOOL = 0x100F
ERR_DISABLED = 0x1010
ERR_NO_WORK = 0x100E

_FAULT_KINDS = ("drop", "delay", "latency", "error", "estop", "hang", "offset", "garbage")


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
    commanded angle: a slipped or mis-calibrated joint, a real tracking deviation),
    ``"garbage"`` (answer ``command``, or every request, with bytes that are not JSON).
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
    ``error=cmd:CODE``, ``estop=T[:CODE]``, ``hang[=cmd]``, ``garbage[=cmd]``,
    ``offset=RAD[@T]`` (T in s, CODE decimal or 0x hex, RAD in rad)."""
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
        if kind in ("hang", "garbage"):
            return Fault(kind, command=arg or None)
        if kind == "offset":
            rad, _, t = arg.partition("@")
            return Fault("offset", offset_rad=float(rad), after_motion_s=float(t or 0.0))
    except ValueError as e:
        raise ValueError(f"--fault {spec!r}: {e}") from e
    raise ValueError(f"--fault {spec!r}: unknown kind {kind!r} (one of {', '.join(_FAULT_KINDS)})")
