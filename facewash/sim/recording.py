"""Write simulated frames as a RealSense recording through pyrealsense2.

librealsense >= 2.56 (here 2.59) records ROS 2 bags: one SQLite file that must end in
``.db3`` (``rs.recorder`` refuses ``.bag``); ``rs.config.enable_device_from_file`` plays it
back like a camera.

A ``software_device`` with a "Depth" sensor (z16, ``depth_scale`` m per unit, aligned to colour:
same intrinsics, identity extrinsics) and a "Color" sensor (rgb8) is recorded by
``rs.recorder``; frames get the capture's timestamps (ms) and frame numbers (the capture frame
index), so a playback can be matched to ``capture.json``. Works offline (no camera needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from facewash.io.capture import CameraIntrinsics

__all__ = ["RecordingError", "BagWriter", "write_bag", "read_bag"]


class RecordingError(ValueError):
    """A recording cannot be written or read (names the file)."""


def _intrinsics(rs, k: CameraIntrinsics):
    intr = rs.intrinsics()
    intr.width, intr.height = k.width, k.height
    intr.ppx, intr.ppy, intr.fx, intr.fy = k.cx, k.cy, k.fx, k.fy
    intr.model = rs.distortion.brown_conrady
    intr.coeffs = [float(c) for c in k.distortion]
    return intr


def _stream(rs, kind, fmt, bpp: int, uid: int, k: CameraIntrinsics, fps: int):
    vs = rs.video_stream()
    vs.type, vs.fmt, vs.bpp = kind, fmt, bpp
    vs.width, vs.height, vs.fps = k.width, k.height, fps
    vs.index, vs.uid = 0, uid
    vs.intrinsics = _intrinsics(rs, k)
    return vs


class BagWriter:
    """Stream frames into a RealSense recording (memory stays flat).

    librealsense >= 2.56 records ROS 2 bags (SQLite), so ``path`` must end in ``.db3``; an
    existing file is never replaced. ``add(rgb, depth, t)`` takes (H,W,3) uint8 RGB,
    (H,W) uint16 depth units and the time (s); ``close()`` finishes the file.
    """

    def __init__(self, path: str | Path, intrinsics: CameraIntrinsics, fps: int = 30) -> None:
        import pyrealsense2 as rs

        self._rs = rs
        self.path = Path(path)
        if self.path.suffix != ".db3":
            raise RecordingError(f"{self.path}: a RealSense recording must end in .db3")
        if self.path.exists():
            raise RecordingError(f"{self.path}: already exists (nothing was overwritten)")
        k = self.k = intrinsics
        self._dev = rs.software_device()
        self._depth = self._dev.add_sensor("Depth")
        self._color = self._dev.add_sensor("Color")
        self._depth_profile = self._depth.add_video_stream(
            _stream(rs, rs.stream.depth, rs.format.z16, 2, 1, k, fps)
        )
        self._color_profile = self._color.add_video_stream(
            _stream(rs, rs.stream.color, rs.format.rgb8, 3, 2, k, fps)
        )
        self._depth.add_read_only_option(rs.option.depth_units, float(k.depth_scale))
        ext = rs.extrinsics()
        ext.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        ext.translation = [0.0, 0.0, 0.0]
        self._depth_profile.register_extrinsics_to(self._color_profile, ext)
        self._dev.create_matcher(rs.matchers.default)
        self._recorder = rs.recorder(str(self.path), self._dev)
        self._depth.open(self._depth_profile)
        self._color.open(self._color_profile)
        self._sink = rs.frame_queue(64)
        self._depth.start(self._sink)
        self._color.start(self._sink)
        self.count = 0
        self._open = True

    def add(self, rgb: np.ndarray, depth: np.ndarray, t: float) -> None:
        """Record one aligned colour + depth pair at time ``t`` (s)."""
        rs, k, i = self._rs, self.k, self.count
        if not self._open:
            raise RecordingError(f"{self.path}: recording already closed")
        if rgb.shape != (k.height, k.width, 3) or rgb.dtype != np.uint8:
            raise RecordingError(
                f"{self.path}: frame {i} colour must be ({k.height},{k.width},3) u8"
            )
        if depth.shape != (k.height, k.width) or depth.dtype != np.uint16:
            raise RecordingError(f"{self.path}: frame {i} depth must be ({k.height},{k.width}) u16")
        for sensor, profile, img, bpp in (
            (self._depth, self._depth_profile, depth, 2),
            (self._color, self._color_profile, rgb, 3),
        ):
            f = rs.software_video_frame()
            f.pixels = np.ascontiguousarray(img)
            f.stride = k.width * bpp
            f.bpp = bpp
            f.timestamp = float(t) * 1000.0
            f.domain = rs.timestamp_domain.hardware_clock
            f.frame_number = i
            f.profile = profile.as_video_stream_profile()
            sensor.on_video_frame(f)
        while self._sink.poll_for_frame():  # drain: the recorder already has the frame
            pass
        self.count += 1

    def close(self) -> Path:
        """Stop the sensors and close the file; returns its path."""
        if self._open:
            self._open = False
            for s in (self._depth, self._color):
                s.stop()
                s.close()
            del self._recorder  # flushes and closes the file
        return self.path


def write_bag(
    path: str | Path,
    intrinsics: CameraIntrinsics,
    frames: Sequence[tuple[np.ndarray, np.ndarray, float]],
    fps: int = 30,
) -> Path:
    """Record ``frames`` = [(rgb (H,W,3) uint8, depth (H,W) uint16 units, t s), ...] to
    ``path`` (``.db3``; see :class:`BagWriter`). Returns the path."""
    if not frames:
        raise RecordingError(f"{path}: no frames to record")
    w = BagWriter(path, intrinsics, fps)
    try:
        for rgb, depth, t in frames:
            w.add(rgb, depth, t)
    finally:
        w.close()
    return w.path


def read_bag(path: str | Path) -> list[tuple[str, int, float, np.ndarray]]:
    """All frames of a recording, not in real time: [(stream "color"|"depth", frame number,
    timestamp ms, image), ...] in playback order (``facewash.io.recording.read_recording``)."""
    from facewash.io.capture import CaptureError
    from facewash.io.recording import read_recording

    try:
        return read_recording(path)
    except CaptureError as e:
        raise RecordingError(str(e)) from None
