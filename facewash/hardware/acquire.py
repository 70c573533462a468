"""Real surround acquisition: move the arm left -> front -> right through the three anchors at
constant joint-space speed while recording RealSense frames and the arm's flange poses into a
capture folder (``shared/spec/formats.md``).

The path is :func:`facewash.sim.acquisition.plan_surround_path` (the same one the simulator
uses) for a head at ``X_BH``; motion goes through :class:`facewash.hardware.execute.ArmSession`
(approach movej, movej_canfd stream with tracking checks, stop on any fault). Frames come from
a live D435 (``camera="realsense"``) or a ``.bag`` recording played back in real time; each
frame is paired with the arm state read at that moment (``q`` and the reported flange pose).
Frames are buffered in memory during the motion and written afterwards, so disk I/O never
disturbs the 10 ms stream. Dry run by default. Units: m, rad, s.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from facewash.hardware.client import parse_host_port
from facewash.hardware.execute import ArmSession, ExecuteConfig, RegionReport, resample_joints
from facewash.hardware.protocol import RM65Error
from facewash.hardware.session_log import SessionLog, new_log_path
from facewash.io.capture import CaptureWriter
from facewash.io.staging import check_target, staged_dir
from facewash.models.cell_config import CellConfig, head_pose
from facewash.robot import rm65
from facewash.robot.kinematics import fk_flange

__all__ = [
    "CameraError",
    "RealSenseSource",
    "AcquireReport",
    "parse_head_pose",
    "acquire_capture",
    "acquire_from_cli",
]


class CameraError(RuntimeError):
    """The camera (or the recording) could not be opened or stopped delivering frames."""


def parse_head_pose(text: str | None) -> np.ndarray:
    """``"x,y,z[,yaw_deg[,pitch_deg]]"`` (m, deg) -> ``X_BH`` (4x4); None -> the default."""
    if text is None:
        return head_pose()
    try:
        v = [float(a) for a in text.split(",")]
    except ValueError as e:
        raise ValueError(f"--head-pose {text!r}: expected numbers x,y,z[,yaw_deg[,pitch]]") from e
    if not 3 <= len(v) <= 5:
        raise ValueError(f"--head-pose {text!r}: expected 3 to 5 comma-separated numbers")
    yaw = np.deg2rad(v[3]) if len(v) > 3 else 0.0
    pitch = np.deg2rad(v[4]) if len(v) > 4 else 0.0
    return head_pose(v[0], v[1], v[2], yaw, pitch)


class RealSenseSource:
    """Aligned colour (RGB uint8) + depth (uint16, aligned to colour) frames from a D435 or a
    ``.bag`` file (pyrealsense2). ``intrinsics`` are read from the stream (colour camera)."""

    def __init__(self, camera: str | Path, width: int = 640, height: int = 480, fps: int = 30):
        from facewash.io.realsense import RealSenseOpenError, start_realsense

        self.name = str(camera)
        self.is_file = self.name != "realsense"
        if self.is_file and not Path(camera).is_file():
            raise FileNotFoundError(f"--camera {camera}: recording not found")
        try:
            st = start_realsense(
                Path(camera) if self.is_file else None,
                width,
                height,
                fps,
                realtime=True,
                name=f"--camera {self.name}",
            )
        except RealSenseOpenError as e:
            raise CameraError(str(e)) from None
        rs = self._rs = st.rs
        self._pipe = st.pipe
        self._align = rs.align(rs.stream.color)
        self.intrinsics = st.intrinsics

    def poll(self) -> bool:
        """Fetch the newest frameset if one arrived (cheap; no alignment). True if new."""
        fs = self._pipe.poll_for_frames()
        if not fs:
            return False
        fs.keep()
        self._latest = fs
        self._latest_t = time.monotonic()
        # capture time on the host's monotonic clock when the device stamps in host time
        # (global/system time domains); otherwise the time the frameset arrived here
        rs = self._rs
        try:
            dom = fs.get_frame_timestamp_domain()
            if dom in (rs.timestamp_domain.global_time, rs.timestamp_domain.system_time):
                t = fs.get_timestamp() / 1000.0 - (time.time() - time.monotonic())
                if abs(t - self._latest_t) < 1.0:
                    self._latest_capture_t = t
                    return True
        except RuntimeError:
            pass
        self._latest_capture_t = self._latest_t
        return True

    def latest(self, max_age: float = 0.1) -> tuple[np.ndarray, np.ndarray, float] | None:
        """The newest frameset aligned to colour: (RGB (H,W,3) uint8, depth (H,W) uint16,
        capture time in ``time.monotonic()`` s), or None if none is younger than ``max_age`` s.
        """
        rs = self._rs
        fs = getattr(self, "_latest", None)
        if fs is None or time.monotonic() - self._latest_t > max_age:
            return None
        fs = self._align.process(fs)
        c, d = fs.get_color_frame(), fs.get_depth_frame()
        if not c or not d:
            return None
        color = np.asanyarray(c.get_data()).copy()
        if c.get_profile().format() == rs.format.bgr8:
            color = color[:, :, ::-1].copy()
        self._latest = None  # each frameset is used at most once
        return color, np.asanyarray(d.get_data()).astype(np.uint16), self._latest_capture_t

    def close(self) -> None:
        """Stop the pipeline."""
        try:
            self._pipe.stop()
        except RuntimeError:
            pass


@dataclass
class AcquireReport:
    """Outcome of :func:`acquire_capture`. ``frames`` recorded, ``anchors`` frame indices."""

    out_dir: Path
    dry_run: bool
    ok: bool = False
    message: str = ""
    frames: int = 0
    duration: float = 0.0
    anchors: dict[str, int] = field(default_factory=dict)
    max_tracking_error: float = float("nan")
    max_pose_gap: float = 0.0  # s: farthest a frame's capture time is from a measured state
    log_path: Path | None = None
    stop_sent: bool = False


def _surround_path(X_BH, cell: CellConfig, n_frames: int | None, cfg: ExecuteConfig):
    """The planned surround path and its knot times/joints (s, rad), checked for the arm."""
    from facewash.sim.acquisition import AcquisitionConfig, plan_surround_path

    acfg = AcquisitionConfig() if n_frames is None else AcquisitionConfig(n_frames=int(n_frames))
    path = plan_surround_path(X_BH, cell, acfg)
    t_path = np.asarray(path.knot_times, dtype=float)
    q_path = np.asarray(path.knot_Q, dtype=float)
    if np.any(q_path < rm65.Q_LOWER) or np.any(q_path > rm65.Q_UPPER):
        raise ValueError("acquisition path: joints outside the RM65 limits")
    qs = resample_joints(t_path, q_path, cfg.period)
    if len(qs) > 1 and np.max(np.abs(np.diff(qs, axis=0))) > rm65.CANFD_MAX_SPEED * cfg.period:
        raise ValueError("acquisition path: faster than 180 deg/s at the stream period")
    return path, t_path, q_path, len(qs)


def _check_arm(sess: ArmSession, host: str, port: int) -> None:
    """The arm is an RM65-6F (the path's kinematics) and powered."""
    from facewash.hardware.arm_check import ArmMismatch, kinematics_differences

    diffs = kinematics_differences(sess.identity)
    if diffs:
        raise ArmMismatch(f"the arm at {host}:{port} is not an RM65-6F: {'; '.join(diffs)}")
    if not sess.client.get_arm_power_state():
        raise RM65Error(f"the arm at {host}:{port} is not powered")


class _Recorder:
    """Frames grabbed during the stream (``hook``) and at rest afterwards (``finish``)."""

    def __init__(self, sess: ArmSession, cam: RealSenseSource, frame_t: np.ndarray) -> None:
        self.sess, self.cam, self.frame_t = sess, cam, frame_t
        self.buf: list[list] = []
        self.nxt = 0
        self.t0 = 0.0

    def grab(self, at_rest: bool) -> bool:
        got = self.cam.latest(max_age=0.1)
        if got is None:
            return False
        color, depth, t_cap = got
        # while moving, the joints at the capture time are interpolated afterwards from the
        # tracking monitor's measured history; at rest the current state is exact
        self.buf.append([color, depth, t_cap, self.sess.state().q if at_rest else None])
        return True

    def hook(self, k: int, t_k: float, q_k: np.ndarray) -> None:
        if k == 0:
            self.t0 = time.monotonic()
        self.cam.poll()
        if self.nxt < len(self.frame_t) and t_k + 1e-9 >= self.frame_t[self.nxt]:
            self.nxt += int(self.grab(False))

    def finish(self, camera: str | Path) -> None:
        """Frames still due are taken at the end of the arc, where the arm rests."""
        deadline = time.monotonic() + 1.0
        while self.nxt < len(self.frame_t) and time.monotonic() < deadline:
            if self.cam.poll() and self.grab(True):
                self.nxt += 1
            time.sleep(0.005)
        if len(self.buf) < len(self.frame_t):
            raise CameraError(
                f"--camera {camera}: only {len(self.buf)} of {len(self.frame_t)} frames arrived"
            )

    def joints_at_capture(self, report: AcquireReport) -> None:
        """Interpolate the joints of the frames grabbed while moving (measured history)."""
        T = np.asarray(self.sess.last_monitor.t_meas, dtype=float)
        Q = np.asarray(self.sess.last_monitor.q_meas, dtype=float).reshape(-1, 6)
        if len(T) < 2:
            raise RM65Error("acquisition: too few arm states measured during the motion")
        for b in self.buf:
            if b[3] is None:
                b[3] = np.array([np.interp(b[2], T, Q[:, j]) for j in range(6)])
                report.max_pose_gap = max(report.max_pose_gap, float(np.min(np.abs(T - b[2]))))


def _record(sess, cam, path, t_path, q_path, n_stream, report, camera) -> _Recorder:
    """Stream the surround arc while grabbing frames; returns the recorder with its buffer."""
    rec = _Recorder(sess, cam, np.asarray(path.times, dtype=float))
    rep = RegionReport("surround", len(t_path), report.duration, n_stream, 0.0, 0.0)
    sess.run_joint_path("surround", t_path, q_path, rep, hook=rec.hook)
    report.max_tracking_error = rep.max_tracking_error
    rec.finish(camera)
    rec.joints_at_capture(report)
    return rec


def _write_capture(folder: Path, rec: _Recorder, cam, cell, path, host, port, camera) -> None:
    writer = CaptureWriter(folder, cam.intrinsics, cell.camera.X_EC, overwrite=True)
    by_index = {i: a for a, i in path.anchor_index.items()}
    for i, (c, d, t_cap, q) in enumerate(rec.buf):
        # the flange pose from the joints the arm reported (= its reported flange pose
        # without a tool frame; immune to a tool frame left active on the controller)
        writer.add(c, d, t_cap - rec.t0, fk_flange(q), q, by_index.get(i))
    writer.close(extra={"source": "rm65", "arm": f"{host}:{port}", "camera_source": str(camera)})


def acquire_capture(
    out_dir: Path,
    host: str,
    port: int,
    camera: str | Path = "realsense",
    X_BH: np.ndarray | None = None,
    move: bool = False,
    n_frames: int | None = None,
    config: ExecuteConfig | None = None,
    cell_config: CellConfig | None = None,
) -> AcquireReport:
    """Record a surround capture on the arm at host:port into ``out_dir`` (see module doc).

    ``X_BH``: head pose in {B} (4x4; default ``head_pose()``); ``n_frames``: frames to record
    (default: the acquisition config's). Without ``move`` only plans the path, connects, checks
    the arm and reports. With ``move`` the capture is written whole or not at all
    (:func:`facewash.io.staging.staged_dir`: a non-empty ``out_dir`` is refused first, a
    failure or Ctrl-C leaves no folder); the session log is written beside ``out_dir``
    (``NAME.session_*.jsonl``) and moved into it when the capture is complete.
    """
    cfg = config or ExecuteConfig()
    X_BH = head_pose() if X_BH is None else np.asarray(X_BH, dtype=float)
    cell = cell_config or CellConfig(X_BH=X_BH)
    path, t_path, q_path, n_stream = _surround_path(X_BH, cell, n_frames, cfg)
    out_dir = Path(out_dir)
    report = AcquireReport(out_dir=out_dir, dry_run=not move, duration=float(t_path[-1]))
    if move:
        check_target(out_dir, "capture")
    log = SessionLog(new_log_path(out_dir.parent, f"{out_dir.name}.session") if move else None)
    report.log_path = log.path
    log.note("acquire_start", arm=f"{host}:{port}", camera=str(camera), move=bool(move))
    sess: ArmSession | None = None
    cam: RealSenseSource | None = None
    try:
        sess = ArmSession(host, port, cfg, log)
        _check_arm(sess, host, port)
        st = sess.state()
        if not move:
            report.ok = True
            report.message = (
                f"dry run: surround path {report.duration:.1f} s, {len(path.times)} frames, "
                f"approach {np.rad2deg(np.max(np.abs(q_path[0] - st.q))):.1f} deg; no motion"
            )
            return report
        cam = RealSenseSource(camera)
        rec = _record(sess, cam, path, t_path, q_path, n_stream, report, camera)
        with staged_dir(out_dir, "capture") as tmp:
            _write_capture(tmp, rec, cam, cell, path, host, port, camera)
        report.frames, report.anchors = len(rec.buf), dict(path.anchor_index)
        report.ok = True
        report.message = f"recorded {len(rec.buf)} frames in {report.duration:.1f} s"
    except (RM65Error, CameraError, OSError, ValueError) as e:
        report.message = f"{type(e).__name__}: {e}"
        log.note("fault", kind=type(e).__name__, error=str(e))
        if sess is not None:
            report.stop_sent = sess.stop() is None
    except KeyboardInterrupt:
        log.note("interrupted")
        if sess is not None:
            sess.stop()
        raise
    finally:
        if cam is not None:
            cam.close()
        if sess is not None:
            sess.close()
        log.note("acquire_end", ok=report.ok, message=report.message)
        log.close()
    if report.ok and log.path is not None:  # the complete capture keeps its log inside
        report.log_path = log.path.rename(out_dir / log.path.name.split(".", 1)[1])
    return report


def acquire_from_cli(args: argparse.Namespace) -> int:
    """``facewash acquire --arm HOST:PORT --camera realsense|FILE.bag --out DIR [--move]``."""
    host, port = parse_host_port(args.arm)
    t0 = time.monotonic()
    report = acquire_capture(
        args.out,
        host,
        port,
        camera=args.camera,
        X_BH=parse_head_pose(getattr(args, "head_pose", None)),
        move=bool(getattr(args, "move", False)),
        n_frames=getattr(args, "frames", None),
    )
    print(
        f"acquire: {'OK' if report.ok else 'STOPPED'} - {report.message} "
        f"({time.monotonic() - t0:.1f} s)"
        + (f"\n  session log: {report.log_path}" if report.log_path else "")
    )
    return 0 if report.ok else 1
