"""``ArmSession``: one connection to the arm with the checks shared by execution and
acquisition: the arm's identity (model, firmware, DH) read at connect, state polls that raise
on an arm error, movej with a bounded wait, joint-path streaming with tracking checks (first
frame = the measured pose), and a stop that retries over a fresh connection. Units: rad, s."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from facewash.hardware.arm_check import ArmIdentity, identify
from facewash.hardware.client import RM65Client
from facewash.hardware.execute_config import (
    ExecuteConfig,
    ExecutionReport,
    RegionReport,
    StreamStalled,
    TrackingError,
    movej_time,
    resample_joints,
)
from facewash.hardware.plan_file import RegionTrajectory
from facewash.hardware.protocol import ArmFault, ReplyTimeout, RM65Error
from facewash.hardware.session_log import SessionLog
from facewash.hardware.udp_push import RealtimePushReceiver

__all__ = ["ArmSession", "tracking_window"]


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

    def __init__(
        self, host: str, port: int, cfg: ExecuteConfig, log: SessionLog, check_arm: bool = True
    ) -> None:
        self.host, self.port, self.cfg, self.log = host, port, cfg, log
        self.client = RM65Client(
            host,
            port,
            timeout=cfg.reply_timeout,
            log=log,
            canfd_period=cfg.period,
            follow=cfg.follow,
            state_spacing=cfg.state_spacing,
            force_spacing=cfg.force_spacing,
        )
        self.identity: ArmIdentity | None = None
        try:
            if check_arm:
                self.identity = identify(self.client)
        except BaseException:
            self.client.close()
            raise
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
        est = movej_time(q - q_now, v)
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
        frame k is sent (an exception aborts; ``t_k`` the plan time of that frame: the measured
        start frame, when one is put first, has ``t[0]``)."""
        cfg = self.cfg
        self.log.note("region_start", region=name)
        self.movej(q[0], cfg.approach_speed, f"{name}: approach movej")
        qs = resample_joints(t, q, cfg.period)
        q_meas = self.state().q
        self.client.begin_canfd(q_meas)
        if np.max(np.abs(qs[0] - q_meas)) > 1e-9:
            # the first frame must equal the current pose (motionConfig.md); the arm stands
            # within settle_tol of qs[0], so the next frame is a small step
            qs = np.vstack([q_meas, qs])
        lead = len(qs) - len(resample_joints(t, q, cfg.period))  # 1 with the measured start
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
                hook(k, t[0] + max(k - lead, 0) * cfg.period, q_k)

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
        self._settle(name, qs[-1])  # arrival at the retreat stand-off
        rep.executed = True
        self.log.note("region_done", region=name, max_tracking_error=max_err)

    def _settle(self, name: str, q_last: np.ndarray) -> None:
        """Wait until the arm is within ``settle_tol`` of ``q_last`` (rad), or raise."""
        cfg = self.cfg
        deadline = time.monotonic() + cfg.settle_timeout
        while True:
            err = float(np.max(np.abs(self.state().q - q_last)))
            if err <= cfg.settle_tol:
                return
            if time.monotonic() > deadline:
                raise TrackingError(
                    f"{name}: arm did not settle at the last sample "
                    f"({np.rad2deg(err):.2f} deg away after {cfg.settle_timeout:.1f} s)"
                )
            time.sleep(cfg.state_poll)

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
