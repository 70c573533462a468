"""Settings, errors and reports of scripted execution (:mod:`facewash.hardware.execute`),
shared with :mod:`facewash.hardware.arm_session` and :mod:`facewash.hardware.acquire`.
Units: s, rad, %, m."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from facewash.hardware.arm_models import MODELS
from facewash.hardware.protocol import RM65Error
from facewash.robot import rm65

__all__ = [
    "TrackingError",
    "StreamStalled",
    "ExecuteConfigError",
    "ArmNotReady",
    "TransferBlocked",
    "ExecuteConfig",
    "RegionReport",
    "ExecutionReport",
    "resample_joints",
    "movej_time",
]


class TrackingError(RM65Error):
    """Measured joints deviate from the commanded ones beyond the bound."""


class StreamStalled(RM65Error):
    """This host's own ``movej_canfd`` stream left a gap between two frames longer than
    ``ExecuteConfig.stream_stall_limit`` (the arm held still meanwhile); not a tracking error."""


class ExecuteConfigError(ValueError):
    """An :class:`ExecuteConfig` field is out of range (the message names the field)."""


class ArmNotReady(RM65Error):
    """The arm is not powered or reports an error before any motion."""


class TransferBlocked(RM65Error):
    """A movej between regions (or from the start pose) would bring the arm too close to the
    head; nothing moved."""


@dataclass(frozen=True)
class ExecuteConfig:
    """Execution settings (s, rad, %).

    ``period``: movej_canfd frame period (<= 0.01 s high-follow, <= 0.02 s low-follow);
    ``approach_speed`` / ``retreat_speed``: movej speed ratio (%) to the first sample / safe
    pose; ``tracking_tol``: max |measured - commanded| per joint while streaming (rad; compared
    with the closest frame the arm could be at, :func:`tracking_window`: every frame sent from
    the last one sent at least ``tracking_lag`` s before the state request (time-based, from
    the actual send times) or ``tracking_lag_frames`` frames before it, whichever is older, up
    to the last frame sent before the reply); ``stream_stall_limit`` (s): a gap between two
    consecutive frames sent longer than this stops the arm with :class:`StreamStalled`
    ("stream stalled N ms"); ``settle_tol`` / ``settle_timeout``: arrival at the end of a
    stream; ``state_poll``:
    period of ``get_current_arm_state`` polls while moving (s; >= 0.02 for 2nd-gen Ethernet);
    ``reply_timeout``: bound on every reply; ``completion_margin``: added to the estimated movej
    time to bound the wait for ``current_trajectory_state``; ``q_safe``: optional joint pose to
    movej to after the last region; ``tool_name``: tool frame name set on the controller;
    ``power_on``: power the arm if it is off (only with move=True); ``transfer_clearance``
    (m): link/housing/camera-to-head clearance required along every movej between regions
    (checked every ``transfer_check_step`` rad of joint motion, when the head pose is known);
    ``via_poses``: joint poses (rad) an approach may pass through when the direct movej to a
    region would cross the head (after lifting the arm upright with its own base and wrist
    angles, see :func:`approach_via_candidates`; every leg is checked the same way; default:
    the upright arm); ``()`` disables them and the lift (``q_safe`` is still tried).
    ``allow_model``: "B" (or "6F") lets a plan made for the RM65-6F run on that arm after its
    trajectories are re-targeted to the arm's kinematics and re-verified (default None: an arm
    whose model or DH data differ from the plan's is refused); ``clear_error``: the user's
    explicit step to clear a latched arm error (``clear_system_err``) before moving (default:
    an arm reporting an error is refused); ``require_digest``: refuse a plan without
    ``plan.sha256``; ``state_spacing`` / ``force_spacing`` (s): minimum time between state /
    force queries (2nd-gen rules: 20 / 50 ms); ``touch_band`` (m): a sample whose TCP is this
    close to the face cloud counts as touching in the keep-out re-check.
    """

    period: float = 0.01
    follow: bool = True
    approach_speed: float = 10.0
    retreat_speed: float = 10.0
    tracking_tol: float = 0.05
    tracking_lag_frames: int = 5
    tracking_lag: float = 0.05
    stream_stall_limit: float = 0.5
    settle_tol: float = 0.003
    settle_timeout: float = 2.0
    state_poll: float = 0.02
    reply_timeout: float = 2.0
    completion_margin: float = 5.0
    q_safe: tuple[float, ...] | None = None
    tool_name: str = "fw_brush"
    power_on: bool = False
    require_hashes: bool = True
    transfer_clearance: float = 0.010
    tool_payload_kg: float = 0.0
    udp_push_port: int | None = None
    udp_push_host: str = "127.0.0.1"
    udp_push_cycle: float = 0.005
    udp_push_max_age: float = 0.1
    transfer_check_step: float = 0.02
    via_poses: tuple[tuple[float, ...], ...] = ((0.0, 0.0, 0.0, 0.0, 0.0, 0.0),)
    allow_model: str | None = None
    clear_error: bool = False
    require_digest: bool = True
    state_spacing: float = 0.020
    force_spacing: float = 0.050
    touch_band: float = 0.003

    def __post_init__(self) -> None:
        self._check_values()
        if self.allow_model is not None and self.allow_model not in MODELS:
            raise ExecuteConfigError(
                f"ExecuteConfig.allow_model={self.allow_model!r}: one of {', '.join(MODELS)}"
            )
        for name in ("state_spacing", "force_spacing"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0 <= v <= 1:
                raise ExecuteConfigError(f"ExecuteConfig.{name}={v!r}: 0..1 s")
        if not (isinstance(self.touch_band, int | float) and 0 < self.touch_band <= 0.02):
            raise ExecuteConfigError(f"ExecuteConfig.touch_band={self.touch_band!r}: (0, 0.02] m")

    def _check_values(self) -> None:
        def bad(name: str, rule: str) -> ExecuteConfigError:
            return ExecuteConfigError(f"ExecuteConfig.{name}={getattr(self, name)!r}: {rule}")

        def num(name: str) -> float:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
                raise bad(name, "must be a finite number")
            return float(v)

        period = num("period")
        if not (0.002 <= period <= 0.02):
            raise bad("period", "movej_canfd period 0.002..0.02 s (<= 0.01 s with follow)")
        if self.follow and period > 0.01 + 1e-12:
            raise bad("period", "high-follow (follow=True) needs a period <= 0.01 s")
        if not (0 < num("tracking_tol") < 0.5):
            raise bad("tracking_tol", "(0, 0.5) rad")
        for name in ("approach_speed", "retreat_speed"):
            if not (1 <= num(name) <= 50):
                raise bad(name, "1..50 % (low speed only)")
        if not isinstance(self.tracking_lag_frames, int) or self.tracking_lag_frames < 0:
            raise bad("tracking_lag_frames", "an integer >= 0")
        if not (0 <= num("tracking_lag") <= 1.0):
            raise bad("tracking_lag", "0..1 s")
        if not (num("stream_stall_limit") > 2 * period):
            raise bad("stream_stall_limit", f"> 2 periods ({2 * period:.3f} s)")
        if not (0 < num("settle_tol") < 0.1):
            raise bad("settle_tol", "(0, 0.1) rad")
        for name in ("settle_timeout", "reply_timeout", "completion_margin"):
            if not (num(name) > 0):
                raise bad(name, "> 0 s")
        if not (0.005 <= num("state_poll") <= 1.0):
            raise bad("state_poll", "0.005..1 s")
        if not (num("transfer_clearance") >= 0):
            raise bad("transfer_clearance", ">= 0 m")
        if not (num("tool_payload_kg") >= 0):
            raise bad("tool_payload_kg", ">= 0 kg")
        if not (0 < num("transfer_check_step") <= 0.2):
            raise bad("transfer_check_step", "(0, 0.2] rad")
        if not (0.001 <= num("udp_push_cycle") <= 1.0):
            raise bad("udp_push_cycle", "0.001..1 s")
        if not (num("udp_push_max_age") > 0):
            raise bad("udp_push_max_age", "> 0 s")
        if self.udp_push_port is not None and not (
            isinstance(self.udp_push_port, int) and 0 <= self.udp_push_port < 65536
        ):
            raise bad("udp_push_port", "0..65535 (0 = any free port) or None")
        if self.q_safe is not None:
            q = np.asarray(self.q_safe, dtype=float)
            if q.shape != (6,) or not np.all(np.isfinite(q)):
                raise bad("q_safe", "6 finite joint angles (rad)")
            if np.any(q < rm65.Q_LOWER) or np.any(q > rm65.Q_UPPER):
                raise bad("q_safe", "outside the RM65 joint limits")
        if not isinstance(self.tool_name, str) or not self.tool_name:
            raise bad("tool_name", "a non-empty name")
        for v in self.via_poses:
            q = np.asarray(v, dtype=float)
            if q.shape != (6,) or not np.all(np.isfinite(q)):
                raise bad("via_poses", "joint poses of 6 finite angles (rad)")
            if np.any(q < rm65.Q_LOWER) or np.any(q > rm65.Q_UPPER):
                raise bad("via_poses", "a pose outside the RM65 joint limits")


@dataclass
class RegionReport:
    """What happened (or would happen) for one region. Angles rad, times s."""

    name: str
    samples: int
    duration: float
    frames: int
    approach_joint_distance: float
    approach_time_estimate: float
    approach_clearance: float = float("nan")
    approach_via: np.ndarray | None = None  # (K,6) rad: poses the approach movej goes through
    executed: bool = False
    max_tracking_error: float = float("nan")
    t_measured: np.ndarray = field(default_factory=lambda: np.zeros(0))
    q_measured: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    q_commanded: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))


@dataclass
class ExecutionReport:
    """Outcome of :func:`execute_plan`. ``ok`` False means the session stopped early."""

    plan_dir: Path
    dry_run: bool
    ok: bool = False
    message: str = ""
    log_path: Path | None = None
    regions: list[RegionReport] = field(default_factory=list)
    q_start: np.ndarray | None = None
    stop_sent: bool = False
    stop_error: str | None = None
    interrupted: bool = False
    warnings: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """A few human-readable lines."""
        head = "dry run" if self.dry_run else "execution"
        lines = [f"{head} of {self.plan_dir}: {'OK' if self.ok else 'STOPPED'} - {self.message}"]
        for r in self.regions:
            lines.append(
                f"  {r.name}: {r.samples} samples, {r.duration:.2f} s, {r.frames} frames, "
                f"approach {np.rad2deg(r.approach_joint_distance):.1f} deg "
                + (
                    f"via {len(r.approach_via)} pose(s) clear of the head "
                    if r.approach_via is not None
                    else ""
                )
                + f"(~{r.approach_time_estimate:.1f} s"
                + (
                    f", clearance {r.approach_clearance * 1000:.0f} mm)"
                    if np.isfinite(r.approach_clearance)
                    else ")"
                )
                + (
                    f", executed, max tracking error {np.rad2deg(r.max_tracking_error):.2f} deg"
                    if r.executed
                    else ""
                )
            )
        if self.stop_sent or self.stop_error:
            lines.append(
                "  arm stopped (set_arm_stop acked)"
                if self.stop_sent
                else f"  STOP FAILED: {self.stop_error}"
            )
        lines += [f"  warning: {w}" for w in self.warnings]
        if self.log_path:
            lines.append(f"  session log: {self.log_path}")
        return "\n".join(lines)


def resample_joints(t: np.ndarray, q: np.ndarray, period: float) -> np.ndarray:
    """Joint samples (N,6) at times ``t`` (N,) s, linearly resampled every ``period`` s from
    ``t[0]``; the last sample is always included. Returns (M,6) rad."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    ts = np.arange(t[0], t[-1], period)
    if len(ts) == 0 or t[-1] - ts[-1] > 1e-9:
        ts = np.append(ts, t[-1])
    return np.stack([np.interp(ts, t, q[:, j]) for j in range(6)], axis=1)


def movej_time(dq: np.ndarray, v: float) -> float:
    """Rough movej duration (s) at ``v`` % (smooth profile, peak at v % of the limits)."""
    return float(np.max(1.5 * np.abs(dq) / (v / 100.0 * rm65.QD_MAX)))
