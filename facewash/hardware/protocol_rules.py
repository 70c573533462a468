"""The documented rules of the RM65 JSON protocol, checked over a controller-side session log.

The log is the simulator's (:attr:`facewash.hardware.arm_sim.ArmSimServer.log`, or its
``--log`` file): events ``{"mono": s, "dir": "rx"|"tx"|"note", "msg": {...}}`` where ``rx`` is
what the controller received. The rules (``shared/reference/realman_rm65.md`` section 2,
``realman_rm65_force.md``):

- **query spacing**: state queries (``get_current_arm_state``, ``get_joint_degree``) no
  closer than 20 ms (2nd-generation controller over Ethernet, section 2.1); force queries
  (``get_force_data``) no closer than 50 ms (2nd generation);
- **canfd step and speed**: consecutive ``movej_canfd`` frames of a stream move no joint
  more than 10 deg, nor faster than 180 deg/s at the nominal period (10 ms high-follow,
  20 ms low-follow; motionConfig.md);
- **first target = current pose**: the first frame of a stream equals the joints the arm is
  at (the simulator notes them as ``canfd_stream_start``; motionConfig.md);
- **an ack for every command**: every command gets its reply (``movej_canfd`` on a
  3rd-generation controller has none), and none is answered "unknown command".

Times are the simulator's receive times (monotonic s); ``tolerance`` absorbs scheduling.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RuleLimits", "RuleReport", "check_session", "STATE_QUERIES", "FORCE_QUERIES"]

STATE_QUERIES = ("get_current_arm_state", "get_joint_degree")
FORCE_QUERIES = ("get_force_data",)
# a query's reply state when it is not keyed by the command itself
_REPLY_STATE = {
    "get_current_arm_state": "current_arm_state",
    "get_joint_degree": "joint_degree",
    "get_arm_power_state": "arm_power_state",
    "get_arm_current_trajectory": "arm_current_trajectory",
    "get_current_work_frame": "current_work_frame",
    "get_current_tool_frame": "current_tool_frame",
    "get_install_pose": "install_pose",
    "get_joint_min_pos": "joint_min_pos",
    "get_joint_max_pos": "joint_max_pos",
    "get_joint_max_acc": "joint_max_acc",
    "get_joint_max_speed": "joint_max_speed",
    "get_arm_software_version": "arm_software_version",
}
_REPLY_COMMAND = {"get_arm_software_info": "arm_software_info"}
# queries a client may send to learn the controller's generation (unknown to older ones)
_PROBES = ("get_arm_software_info",)
_UNPROMPTED = ("current_trajectory_state", "realtime_arm_joint_state", "joint_state")


@dataclass(frozen=True)
class RuleLimits:
    """The limits checked (s, deg). ``generation``: the controller's (3: no canfd reply)."""

    generation: int = 3
    state_spacing: float = 0.020
    force_spacing: float = 0.050
    canfd_max_step_deg: float = 10.0
    canfd_max_speed_deg: float = 180.0
    canfd_period: float | None = None  # None: 10 ms with follow, 20 ms without
    first_frame_tol_deg: float = 0.01
    stream_gap: float = 0.5  # s without a frame ends a stream
    tolerance: float = 0.002  # s


@dataclass
class RuleReport:
    """``violations`` (text, empty = the session kept every rule) and ``counts``."""

    violations: list[str] = field(default_factory=list)
    counts: Counter = field(default_factory=Counter)

    def text(self) -> str:
        """A summary with the first violations."""
        head = f"{len(self.violations)} protocol rule violation(s); counts {dict(self.counts)}"
        return "\n".join([head, *self.violations[:20]])


def _spacing(rx: list[tuple[float, dict]], names: tuple, limit: float, tol: float, rep) -> None:
    t = [tm for tm, m in rx if m.get("command") in names]
    rep.counts[f"{names[0]}..."] += len(t)
    for a, b in zip(t[:-1], t[1:], strict=True):
        if b - a < limit - tol:
            rep.violations.append(
                f"query spacing: {names} {1e3 * (b - a):.1f} ms apart (>= {1e3 * limit:.0f} ms)"
            )


def _canfd(rx: list[tuple[float, dict]], lim: RuleLimits, rep: RuleReport) -> None:
    prev: tuple[float, np.ndarray] | None = None
    for tm, m in rx:
        if m.get("command") != "movej_canfd":
            if m.get("command") in ("movej", "movel", "set_arm_stop", "set_arm_slow_stop"):
                prev = None  # a planned move or a stop ends the stream
            continue
        rep.counts["movej_canfd"] += 1
        q = np.asarray(m.get("joint", [np.nan] * 6), dtype=float) / 1000.0  # deg
        if prev is not None and tm - prev[0] < lim.stream_gap:
            period = lim.canfd_period or (0.01 if m.get("follow") else 0.02)
            step = float(np.max(np.abs(q - prev[1])))
            if step > lim.canfd_max_step_deg:
                rep.violations.append(f"canfd step {step:.3f} deg > {lim.canfd_max_step_deg}")
            elif step / period > lim.canfd_max_speed_deg * (1 + 1e-9) + 0.001 / period:
                rep.violations.append(
                    f"canfd speed {step / period:.1f} deg/s > {lim.canfd_max_speed_deg} at "
                    f"{period * 1e3:.0f} ms"
                )
        else:
            rep.counts["streams"] += 1
        prev = (tm, q)


def _first_frames(events: list[dict], lim: RuleLimits, rep: RuleReport) -> None:
    last = None
    for e in events:
        m = e["msg"]
        if e["dir"] == "rx" and m.get("command") == "movej_canfd":
            last = np.asarray(m.get("joint"), dtype=float) / 1000.0
        elif e["dir"] == "note" and m.get("event") == "canfd_stream_start" and last is not None:
            at = np.asarray(m["joint"], dtype=float) / 1000.0
            d = float(np.max(np.abs(last - at)))
            if d > lim.first_frame_tol_deg:
                rep.violations.append(
                    f"first canfd frame {d:.3f} deg from the current pose (the rule: equal)"
                )


def _matches(cmd: str, reply: dict) -> bool:
    if reply.get("command") is not None and reply["command"] in (cmd, _REPLY_COMMAND.get(cmd)):
        return True
    return reply.get("state") is not None and reply.get("state") == _REPLY_STATE.get(cmd)


def _acks(events: list[dict], lim: RuleLimits, rep: RuleReport) -> None:
    pending: list[str] = []
    for e in events:
        m = e["msg"]
        if e["dir"] == "rx" and isinstance(m.get("command"), str):
            if m["command"] == "movej_canfd" and lim.generation >= 3:
                continue
            pending.append(m["command"])
        elif e["dir"] == "tx" and m.get("state") == "joint_state" and lim.generation < 3:
            # the 2nd-generation reply to a movej_canfd frame
            i = next((k for k, c in enumerate(pending) if c == "movej_canfd"), None)
            if i is not None:
                pending.pop(i)
                rep.counts["acked"] += 1
        elif e["dir"] == "tx" and m.get("state") not in _UNPROMPTED:
            i = next((k for k, c in enumerate(pending) if _matches(c, m)), None)
            if i is None:
                rep.violations.append(f"reply to no pending command: {str(m)[:100]}")
                continue
            cmd = pending.pop(i)
            rep.counts["acked"] += 1
            if m.get("error") == "unknown command" and cmd not in _PROBES:
                rep.violations.append(f"command {cmd!r} unknown to the controller")
    rep.violations += [f"no reply to {c!r}" for c in pending]


def check_session(events: list[dict], limits: RuleLimits | None = None) -> RuleReport:
    """Check a controller-side session log against the documented rules (module docstring)."""
    lim = limits or RuleLimits()
    rep = RuleReport()
    rx = [(float(e["mono"]), e["msg"]) for e in events if e["dir"] == "rx"]
    _spacing(rx, STATE_QUERIES, lim.state_spacing, lim.tolerance, rep)
    _spacing(rx, FORCE_QUERIES, lim.force_spacing, lim.tolerance, rep)
    _canfd(rx, lim, rep)
    _first_frames(events, lim, rep)
    _acks(events, lim, rep)
    return rep
