"""Safe scripted execution of a plan directory on the RM65 (or the arm simulator).

``execute_plan`` refuses a plan that is not valid, changed since planning, or breaks a joint
limit or speed (see :mod:`facewash.hardware.plan_file`). A dry run (the default) connects,
checks the arm's state and reports what would be done, without motion. With ``move=True``,
per region: set up the plan's tool frame, ``movej`` at low speed to the first sample (the
approach stand-off), stream the joint trajectory with ``movej_canfd`` resampled at the period,
wait until the arm has arrived at the last sample (the retreat stand-off). Measured joints are
compared with the commanded ones throughout; any deviation beyond ``tracking_tol``, an arm
error, a refused command, a timeout, a lost connection or Ctrl-C stops the arm
(best-effort ``set_arm_stop``, over a fresh connection if the old one was lost). Every message
sent and received goes to a new JSON-lines session log next to the plan.
Units: rad, s; joints as the controller reports them.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from facewash.hardware.client import RM65Client, parse_host_port
from facewash.hardware.plan_file import PlanRefused, RegionTrajectory, load_plan
from facewash.hardware.protocol import (
    ArmFault,
    CommandValidationError,
    ConnectionLost,
    ReplyTimeout,
    RM65Error,
)
from facewash.hardware.session_log import SessionLog, new_log_path
from facewash.hardware.udp_push import RealtimePushReceiver
from facewash.models.cell_config import CellConfig
from facewash.robot import rm65
from facewash.robot.tool import ToolConfig

__all__ = [
    "ExecuteConfig",
    "RegionReport",
    "ExecutionReport",
    "TrackingError",
    "StreamStalled",
    "ExecuteConfigError",
    "tracking_window",
    "ArmNotReady",
    "ArmSession",
    "TransferBlocked",
    "transfer_clearances",
    "transfer_checker",
    "approach_via_candidates",
    "resample_joints",
    "execute_plan",
    "execute_from_cli",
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

    def __post_init__(self) -> None:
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


def transfer_clearances(
    checker: Any, transfers: list[tuple[np.ndarray, np.ndarray]], step: float = 0.02
) -> list[float]:
    """Minimum link-to-head clearance (m; ``inf`` beyond the checker's range) along each
    joint-interpolated move ``(q_from, q_to)`` (rad), sampled every ``step`` rad (max joint).
    ``checker`` is a :class:`facewash.robot.collision.CellClearanceChecker`. A controller
    movej interpolates in joint space, so these samples are the arm's path."""
    out = []
    for qa, qb in transfers:
        n = max(2, int(np.ceil(np.max(np.abs(qb - qa)) / step)) + 1)
        out.append(float(np.min(checker.check_path(np.linspace(qa, qb, n)))))
    return out


def approach_via_candidates(
    q_from: np.ndarray, q_to: np.ndarray, cfg: ExecuteConfig
) -> list[list[np.ndarray]]:
    """Via pose sequences (rad) to try, in order, for a movej ``q_from`` -> ``q_to`` that would
    cross the head: first lift the arm upright with the start's base and wrist angles, turn
    there to the end's, and lower (joints 2 and 3 at 0: upper arm and forearm vertical, far
    above a head in the cell); then each of ``cfg.via_poses``; then ``cfg.q_safe``. With
    ``cfg.via_poses == ()`` only ``cfg.q_safe`` (if set) is tried."""
    qa, qb = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    lift_a, lift_b = qa.copy(), qb.copy()
    lift_a[1:3] = 0.0
    lift_b[1:3] = 0.0
    out = [[lift_a, lift_b]] if cfg.via_poses else []
    out += [[np.asarray(v, dtype=float)] for v in cfg.via_poses]
    if cfg.q_safe is not None:
        out.append([np.asarray(cfg.q_safe, dtype=float)])
    return out


def _plan_tool(plan) -> ToolConfig:
    """The device geometry of the plan (plan.json ``tool``), default ToolConfig otherwise."""
    tool = ToolConfig()
    t = plan.meta.get("tool", {})
    X_ET = plan.X_ET
    if not (np.allclose(X_ET[:3, :3], np.eye(3), atol=1e-9) and np.allclose(X_ET[:2, 3], 0)):
        return tool
    kw = {"tool_length": float(X_ET[2, 3])}
    for k in ("brush_radius", "brush_length", "housing_radius"):
        if isinstance(t.get(k), int | float) and np.isfinite(t[k]):
            kw[k] = float(t[k])
    try:
        return ToolConfig(**kw)
    except ValueError:
        return tool


def transfer_checker(
    plan: Any,
    cell_config: CellConfig | None = None,
    max_distance: float = 0.2,
    transfer_voxel: float = 0.01,
) -> tuple[Any, str]:
    """A clearance checker for the movej transfers and where its head comes from, or
    ``(None, reason)``. In order: ``cell_config`` (its head, :class:`CellClearanceChecker`);
    the plan's fused face cloud ``face.ply`` as the planner's union of spheres
    (:class:`facewash.planning.clearance.CloudClearanceChecker`, ``head_model`` voxel/radius, at
    least ``transfer_voxel`` m);
    plan.json ``T_base_head`` (the CellConfig head ellipsoid there)."""
    from facewash.robot.collision import CellClearanceChecker
    from facewash.robot.transforms import is_rigid

    if cell_config is not None:
        return CellClearanceChecker(cell_config, max_distance=max_distance), "cell_config"
    tool = _plan_tool(plan)
    ply = plan.root / "face.ply"
    if ply.is_file():
        from facewash.io.recon_io import read_cloud
        from facewash.planning.clearance import CloudClearanceChecker

        hm = plan.meta.get("head_model") or {}
        # coarser than the planner's model (build time grows with the sphere count) but still
        # covering the surface (radius >= voxel / sqrt 2): conservative by at most ``radius``
        voxel = max(float(hm.get("voxel") or 0.005), transfer_voxel)
        radius = max(float(hm.get("sphere_radius") or 0.005), voxel / np.sqrt(2.0) + 1e-4)
        pts, _, _ = read_cloud(ply)
        # many spheres: only pairs within 5 cm matter for a 1 cm clearance bound
        chk = CloudClearanceChecker(pts, tool=tool, voxel=voxel, radius=radius, max_distance=0.05)
        return chk, f"{ply} (union of {radius * 1000:.0f} mm spheres)"
    X_BH = plan.meta.get("T_base_head")
    if X_BH is not None:
        X_BH = np.asarray(X_BH, dtype=float)
        if X_BH.shape != (4, 4) or not is_rigid(X_BH, tol=1e-5):
            raise PlanRefused(f"{plan.root / 'plan.json'}: T_base_head is not a rigid 4x4")
        chk = CellClearanceChecker(CellConfig(tool=tool, X_BH=X_BH), max_distance=max_distance)
        return chk, "plan.json T_base_head (head ellipsoid)"
    return None, "no face.ply, no T_base_head in plan.json"


def _movej_time(dq: np.ndarray, v: float) -> float:
    """Rough movej duration (s) at ``v`` % (smooth profile, peak at v % of the limits)."""
    return float(np.max(1.5 * np.abs(dq) / (v / 100.0 * rm65.QD_MAX)))


def tracking_window(
    t_sent: np.ndarray,
    k0: int,
    k1: int,
    t_req: float,
    lag: float,
    lag_frames: int,
) -> tuple[int, int]:
    """Frames ``[lo, hi)`` a measured state could correspond to (time-based lag).

    ``t_sent`` (monotonic s): when each frame was actually sent; ``k0`` / ``k1``: frames sent
    before the state request / before its reply; ``t_req`` (monotonic s): the request time;
    ``lag`` (s): how long the arm may take to apply a frame; ``lag_frames``: at least this many
    frames before ``k0`` are allowed too. ``lo`` is the most recent frame sent at or before
    ``t_req - lag`` (the newest frame the arm must have applied; older ones it has passed), or
    ``k0 - 1 - lag_frames`` when that is older; ``hi = k1``. After a stall of the host's own
    stream the arm holds the last frame sent before the gap, which stays inside the window
    however long the gap was."""
    k0 = max(0, min(int(k0), len(t_sent)))
    i = int(np.searchsorted(np.asarray(t_sent[:k0]), t_req - lag, side="right")) - 1
    lo = max(0, min(i, k0 - 1 - int(lag_frames)))
    hi = max(lo + 1, int(k1))
    return lo, hi


class _TrackingMonitor:
    """Polls the arm's state every ``state_poll`` s in its own thread while a stream runs, so
    the stream never waits for a reply. Each measured ``q`` is compared with the frames sent
    between ``tracking_lag_frames`` before the request and its reply; the first failure (arm
    error, deviation, timeout, lost link) is kept and re-raised in the streaming thread.
    ``t_meas`` (monotonic s, the middle of each round trip) and ``q_meas`` (rad) keep the
    measured history."""

    def __init__(self, sess: ArmSession, name: str, qs: np.ndarray) -> None:
        self.sess, self.name, self.qs = sess, name, qs
        self.frames_sent = [0]
        self.t_sent = np.full(len(qs), np.inf)  # monotonic send time of each frame (s)
        self.t_meas: list[float] = []
        self.q_meas: list[np.ndarray] = []
        self.max_err = 0.0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, name="rm65-tracking", daemon=True)

    def start(self) -> None:
        self._th.start()

    def stop(self) -> None:
        self._stop.set()
        if self._th.is_alive() and threading.current_thread() is not self._th:
            self._th.join(timeout=self.sess.cfg.reply_timeout + 1.0)

    def raise_if_failed(self) -> None:
        if self.error is not None:
            raise self.error

    def _run(self) -> None:
        cfg = self.sess.cfg
        try:
            while not self._stop.is_set():
                k0 = self.frames_sent[0]
                t_req = time.monotonic()
                st = self.sess.measured_state()
                k1 = self.frames_sent[0]
                t_rep = time.monotonic()
                self.t_meas.append(0.5 * (t_req + t_rep))  # mid round trip
                self.q_meas.append(st.q)
                if k1 > 0:
                    lo, hi = tracking_window(
                        self.t_sent, k0, k1, t_req, cfg.tracking_lag, cfg.tracking_lag_frames
                    )
                    recent = self.qs[lo:hi]
                    err = float(np.min(np.max(np.abs(recent - st.q), axis=1)))
                    self.max_err = max(self.max_err, err)
                    if err > cfg.tracking_tol:
                        gaps = np.diff(self.t_sent[:k1])
                        gap = float(np.max(gaps)) if len(gaps) else 0.0
                        raise TrackingError(
                            f"{self.name}: frame {k1 - 1}: measured joints {np.rad2deg(err):.2f}"
                            f" deg from the closest of the commanded frames {lo}..{hi - 1} "
                            f"(bound {np.rad2deg(cfg.tracking_tol):.2f} deg; state round trip "
                            f"{(t_rep - t_req) * 1000:.0f} ms, longest send gap "
                            f"{gap * 1000:.0f} ms)"
                        )
                self._stop.wait(cfg.state_poll)
        except BaseException as e:  # noqa: BLE001 - handed to the streaming thread
            self.error = e


class ArmSession:
    """One connection to the arm with the checks shared by execution and acquisition: state
    polls that raise on an arm error, movej with a bounded wait, joint-path streaming with
    tracking checks, and a stop that retries over a fresh connection."""

    def __init__(self, host: str, port: int, cfg: ExecuteConfig, log: SessionLog) -> None:
        self.host, self.port, self.cfg, self.log = host, port, cfg, log
        self.client = RM65Client(
            host,
            port,
            timeout=cfg.reply_timeout,
            log=log,
            canfd_period=cfg.period,
            follow=cfg.follow,
        )
        self.push: RealtimePushReceiver | None = None
        if cfg.udp_push_port is not None:
            self.push = RealtimePushReceiver(
                cfg.udp_push_host, cfg.udp_push_port, max_age=cfg.udp_push_max_age
            ).start()
            try:
                self.client.set_realtime_push(cfg.udp_push_host, self.push.port, cfg.udp_push_cycle)
            except BaseException:
                self.close()
                raise
            log.note("udp_push", host=cfg.udp_push_host, port=self.push.port)

    def close(self) -> None:
        """Stop the UDP push (best effort) and close the connection."""
        if self.push is not None:
            if self.client.connected:
                try:
                    self.client.set_realtime_push(
                        self.cfg.udp_push_host, self.push.port, self.cfg.udp_push_cycle, False
                    )
                except RM65Error:
                    pass
            self.push.stop()
        self.client.close()

    def measured_state(self):
        """The arm's state for tracking: the newest UDP push when enabled (no request), else a
        ``get_current_arm_state`` round trip. Raises ArmFault on an arm error."""
        if self.push is None:
            return self.state()
        st, _ = self.push.latest()
        if st.errors:
            raise ArmFault(st.errors, "in the realtime push")
        return st

    def state(self):
        st = self.client.get_current_arm_state()
        if st.errors:
            raise ArmFault(st.errors, "while executing")
        return st

    def wait_motion(self, timeout: float, what: str) -> None:
        """Wait for ``current_trajectory_state`` while polling the arm's state for errors."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ReplyTimeout(f"{what}: no completion message within {timeout:.1f} s")
            try:
                self.client.wait_trajectory(timeout=min(self.cfg.state_poll * 5, left))
                return
            except ReplyTimeout:
                self.state()

    def movej(self, q: np.ndarray, v: float, what: str) -> None:
        q_now = self.state().q
        est = _movej_time(q - q_now, v)
        self.client.movej(q, v=v)
        self.wait_motion(3.0 * est + self.cfg.completion_margin, what)
        q_meas = self.state().q
        err = float(np.max(np.abs(q_meas - q)))
        if err > self.cfg.settle_tol * 3:
            raise TrackingError(
                f"{what}: arm at {np.rad2deg(err):.2f} deg from the movej target after completion"
            )

    def run_region(self, tr: RegionTrajectory, rep: RegionReport) -> None:
        """Approach, stream and settle one plan region; fills ``rep``."""
        self.run_joint_path(tr.name, tr.t, tr.q, rep)

    def run_joint_path(
        self,
        name: str,
        t: np.ndarray,
        q: np.ndarray,
        rep: RegionReport,
        hook: Callable[[int, float, np.ndarray], None] | None = None,
    ) -> None:
        """movej to ``q[0]``, stream ``q`` (N,6 rad at times ``t`` s) resampled at the period
        with tracking checks, wait for arrival at ``q[-1]``. ``hook(k, t_k, q_k)`` runs after
        frame k is sent (an exception aborts)."""
        cfg = self.cfg
        self.log.note("region_start", region=name)
        self.movej(q[0], cfg.approach_speed, f"{name}: approach movej")
        qs = resample_joints(t, q, cfg.period)
        self.client.begin_canfd(self.state().q)
        mon = _TrackingMonitor(self, name, qs)
        self.last_monitor = mon  # its (t_meas, q_meas) history stays readable afterwards
        frames_sent, t_sent = mon.frames_sent, mon.t_sent

        def on_frame(k: int, q_k: np.ndarray) -> None:
            now = time.monotonic()
            t_sent[k] = now
            frames_sent[0] = k + 1
            if k > 0 and now - t_sent[k - 1] > cfg.stream_stall_limit:
                gap = now - t_sent[k - 1]
                self.log.note("stream_stall", region=name, frame=k, gap=gap)
                raise StreamStalled(
                    f"{name}: stream stalled {gap * 1000:.0f} ms before frame {k} (limit "
                    f"{cfg.stream_stall_limit * 1000:.0f} ms; this host could not keep the "
                    f"{cfg.period * 1000:.0f} ms movej_canfd period)"
                )
            mon.raise_if_failed()
            if hook is not None:
                hook(k, t[0] + k * cfg.period, q_k)

        mon.start()
        try:
            stats = self.client.stream_joints(qs, on_frame=on_frame)
            mon.stop()
            mon.raise_if_failed()
        finally:
            mon.stop()
            rep.t_measured = np.array(mon.t_meas)
            rep.q_measured = np.array(mon.q_meas).reshape(-1, 6)
            rep.q_commanded = qs
            rep.max_tracking_error = mon.max_err
        max_err = mon.max_err
        self.log.note("stream_done", region=name, **stats)
        # arrival at the retreat stand-off
        deadline = time.monotonic() + cfg.settle_timeout
        while True:
            st = self.state()
            err = float(np.max(np.abs(st.q - qs[-1])))
            if err <= cfg.settle_tol:
                break
            if time.monotonic() > deadline:
                raise TrackingError(
                    f"{name}: arm did not settle at the last sample "
                    f"({np.rad2deg(err):.2f} deg away after {cfg.settle_timeout:.1f} s)"
                )
            time.sleep(cfg.state_poll)
        rep.executed = True
        self.log.note("region_done", region=name, max_tracking_error=max_err)

    def stop(self) -> str | None:
        """Best-effort ``set_arm_stop``; on a dead connection, once more over a fresh one.
        Returns None when the stop was acknowledged, else why it was not (never raises)."""
        reason = None
        if self.client.connected:
            reason = self.client.stop_best_effort(timeout=self.cfg.reply_timeout)
        else:
            reason = "connection lost"
        if reason is not None:
            self.log.note("stop_retry", reason=reason)
            try:
                with RM65Client(
                    self.host, self.port, timeout=self.cfg.reply_timeout, log=self.log
                ) as c2:
                    reason = c2.stop_best_effort(timeout=self.cfg.reply_timeout)
            except RM65Error as e:
                reason = f"{reason}; reconnect failed: {e}"
        self.log.note("stop", ok=reason is None, error=reason)
        return reason

    def stop_into(self, report: ExecutionReport) -> None:
        """:meth:`stop` and record the outcome in ``report``."""
        reason = self.stop()
        report.stop_sent = reason is None
        report.stop_error = reason


def execute_plan(
    plan_dir: Path,
    host: str,
    port: int,
    regions: list[str] | None = None,
    move: bool = False,
    config: ExecuteConfig | None = None,
    log_dir: Path | None = None,
    cell_config: CellConfig | None = None,
) -> ExecutionReport:
    """Execute (or dry-run) the cleaning regions of a plan directory on the arm at host:port.

    Raises :class:`PlanRefused` (a ValueError) before connecting if the plan must not run.
    Faults during the session do not raise: the arm is stopped and the returned report has
    ``ok=False`` and a message; Ctrl-C stops the arm, then re-raises KeyboardInterrupt.
    The session log is a new file ``session_*.jsonl`` in ``log_dir`` (default: the plan dir).
    ``cell_config`` (a :class:`facewash.models.cell_config.CellConfig`; default: the plan's
    ``face.ply`` as the planner's sphere model, else plan.json ``T_base_head``) is the head the
    movej transfers are checked against (:func:`transfer_checker`); with none of them the
    transfers are not checked (a warning in the report).
    """
    cfg = config or ExecuteConfig()
    plan_dir = Path(plan_dir)
    plan = load_plan(plan_dir, regions, require_hashes=cfg.require_hashes)
    checker, head_source = transfer_checker(plan, cell_config)
    # the resampled streams must pass the pass-through rule frame to frame
    for tr in plan.trajectories.values():
        qs = resample_joints(tr.t, tr.q, cfg.period)
        step = np.max(np.abs(np.diff(qs, axis=0))) if len(qs) > 1 else 0.0
        if step > rm65.CANFD_MAX_SPEED * cfg.period + 1e-12:
            raise PlanRefused(
                f"{tr.path}: resampled at {cfg.period * 1000:.0f} ms a frame moves "
                f"{np.rad2deg(step):.2f} deg (> 180 deg/s)"
            )
    log = SessionLog(new_log_path(Path(log_dir) if log_dir else plan_dir, "session"))
    report = ExecutionReport(plan_dir=plan_dir, dry_run=not move, log_path=log.path)
    log.note(
        "session_start",
        plan=str(plan_dir),
        regions=list(plan.trajectories),
        move=bool(move),
        arm=f"{host}:{port}",
        config={k: v for k, v in cfg.__dict__.items()},
    )
    sess: ArmSession | None = None
    try:
        sess = ArmSession(host, port, cfg, log)
        c = sess.client
        powered = c.get_arm_power_state()
        if not powered:
            if move and cfg.power_on:
                c.set_arm_power(True)
            else:
                raise ArmNotReady(f"the arm at {host}:{port} is not powered")
        st = c.get_current_arm_state()
        if st.errors:
            raise ArmFault(st.errors, "before execution")
        try:
            running = c.get_arm_current_trajectory()
        except ReplyTimeout:  # older firmware may not answer this query
            running = "unknown"
            report.warnings.append("the arm did not say whether a trajectory is running")
        if running not in ("none", "unknown"):
            raise ArmNotReady(f"the arm is still running a {running} trajectory; not starting")
        report.q_start = st.q
        q_prev = st.q
        for name, tr in plan.trajectories.items():
            qs = resample_joints(tr.t, tr.q, cfg.period)
            dq = tr.q[0] - q_prev
            report.regions.append(
                RegionReport(
                    name=name,
                    samples=len(tr.t),
                    duration=tr.duration,
                    frames=len(qs),
                    approach_joint_distance=float(np.max(np.abs(dq))),
                    approach_time_estimate=_movej_time(dq, cfg.approach_speed),
                )
            )
            q_prev = tr.q[-1]
        transfers = []
        q_prev = st.q
        for tr in plan.trajectories.values():
            transfers.append((q_prev, tr.q[0]))
            q_prev = tr.q[-1]
        if cfg.q_safe is not None:
            transfers.append((q_prev, np.asarray(cfg.q_safe, dtype=float)))
        if checker is None:
            report.warnings.append(
                f"head unknown ({head_source}): movej transfers not checked for clearance"
            )
            log.note("transfers_unchecked", reason=head_source)
        else:
            clear = transfer_clearances(checker, transfers, cfg.transfer_check_step)
            for rep, c_min in zip(report.regions, clear, strict=False):
                rep.approach_clearance = c_min
            log.note("transfer_clearances", clearances=clear, head=head_source)
            # An approach that would cross the head goes through via poses instead, when every
            # leg keeps the clearance.
            for i, rep in enumerate(report.regions):
                if clear[i] >= cfg.transfer_clearance:
                    continue
                qa, qb = transfers[i]
                for via in approach_via_candidates(qa, qb, cfg):
                    path = [qa, *via, qb]
                    legs = transfer_clearances(
                        checker,
                        list(zip(path[:-1], path[1:], strict=True)),
                        cfg.transfer_check_step,
                    )
                    if min(legs) >= cfg.transfer_clearance:
                        rep.approach_via, rep.approach_clearance = np.stack(via), min(legs)
                        rep.approach_time_estimate = sum(
                            _movej_time(b - a, cfg.approach_speed)
                            for a, b in zip(path[:-1], path[1:], strict=True)
                        )
                        clear[i] = min(legs)
                        log.note(
                            "approach_via",
                            region=rep.name,
                            via=np.stack(via).tolist(),
                            clearances=legs,
                        )
                        break
            bad = [i for i, c_min in enumerate(clear) if c_min < cfg.transfer_clearance]
            if bad:
                i = bad[0]
                what = (
                    f"approach to region {report.regions[i].name!r}"
                    if i < len(report.regions)
                    else "move to the safe pose"
                )
                raise TransferBlocked(
                    f"{what}: the movej passes {clear[i] * 1000:.1f} mm from the head "
                    f"(< {cfg.transfer_clearance * 1000:.0f} mm); move the arm clear first"
                )
        if not move:
            report.ok = True
            report.message = (
                f"dry run: {len(plan.trajectories)} region(s) valid, arm ready; no motion"
            )
            log.note("dry_run", regions=[r.name for r in report.regions])
            return report
        c.define_tool_frame(cfg.tool_name, plan.X_ET, payload_kg=cfg.tool_payload_kg)
        for rep in report.regions:
            for v in rep.approach_via if rep.approach_via is not None else []:
                sess.movej(v, cfg.approach_speed, f"{rep.name}: via movej")
            sess.run_region(plan.trajectories[rep.name], rep)
        if cfg.q_safe is not None:
            sess.movej(np.asarray(cfg.q_safe, dtype=float), cfg.retreat_speed, "safe pose movej")
        report.ok = True
        report.message = f"executed {len(report.regions)} region(s)"
    except KeyboardInterrupt:
        report.interrupted = True
        report.message = "interrupted by Ctrl-C"
        log.note("interrupted")
        if sess is not None:
            sess.stop_into(report)
        raise
    except (RM65Error, PlanRefused, CommandValidationError, OSError) as e:
        report.ok = False
        kind = type(e).__name__
        report.message = f"{kind}: {e}"
        log.note("fault", kind=kind, error=str(e))
        if sess is not None:
            sess.stop_into(report)
        elif isinstance(e, ConnectionLost):
            report.stop_error = "never connected"
    finally:
        if sess is not None:
            sess.close()
        log.note("session_end", ok=report.ok, message=report.message)
        log.close()
    return report


def execute_from_cli(args: argparse.Namespace) -> int:
    """``facewash execute PLAN --arm HOST:PORT [--regions a,b] [--move]``."""
    host, port = parse_host_port(args.arm)
    regions = [r.strip() for r in args.regions.split(",") if r.strip()] if args.regions else None
    kw = {}
    if getattr(args, "period", None):
        kw["period"] = float(args.period)
        kw["follow"] = kw["period"] <= 0.01
    if getattr(args, "udp_push", None):
        text = args.udp_push
        u_host, _, u_port_s = text.rpartition(":")
        try:
            u_port = int(u_port_s)
        except ValueError:
            raise ValueError(f"--udp-push {text!r}: PORT must be an integer") from None
        if not 0 <= u_port < 65536:
            raise ValueError(f"--udp-push {text!r}: PORT out of range (0 = any free port)")
        kw["udp_push_host"], kw["udp_push_port"] = u_host or "127.0.0.1", u_port
    report = execute_plan(
        args.plan, host, port, regions=regions, move=bool(args.move), config=ExecuteConfig(**kw)
    )
    print(report.summary())
    return 0 if report.ok else 1
