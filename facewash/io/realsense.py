"""Starting an Intel RealSense D435 pipeline (live device or a recording played back).

The one place the RealSense pipeline is configured and started; used by
:class:`facewash.hardware.acquire.RealSenseSource` (scripted acquisition) and
:class:`facewash.systems.realsense_camera.RealSenseCamera` (the Drake LeafSystem).
Colour RGB8 + depth Z16 streams; the returned intrinsics are the colour camera's (pixels,
OpenCV convention) with the device's depth scale (m per depth unit). pyrealsense2 is imported
lazily, so importing this module needs no camera library.
"""

from __future__ import annotations

import datetime
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from facewash.io.capture import CameraIntrinsics

__all__ = ["RealSenseOpenError", "RealSenseStream", "start_realsense"]


class RealSenseOpenError(ValueError):
    """The camera or recording cannot be opened (the message names the source)."""


@dataclass
class RealSenseStream:
    """A started pipeline: ``rs`` (the pyrealsense2 module), ``pipe``, ``profile``, ``device``,
    ``playback`` (None for a live camera), ``intrinsics`` (colour stream, depth scale m/unit)."""

    rs: Any
    pipe: Any
    profile: Any
    device: Any
    playback: Any
    intrinsics: CameraIntrinsics


def start_realsense(
    recording: str | Path | None = None,
    width: int = 640,
    height: int = 480,
    fps: int = 30,
    realtime: bool = True,
    name: str | None = None,
) -> RealSenseStream:
    """Start colour (RGB8) + depth (Z16) streaming.

    ``recording``: a RealSense recording (``.bag`` / ``.db3``) to play back once (no repeat),
    or None for the first connected camera at ``width`` x ``height`` px and ``fps`` Hz;
    ``realtime``: play a recording back at its recorded rate (False: frame by frame).
    ``name`` names the source in error messages (default: the path, or ``"live"``).
    Raises :class:`RealSenseOpenError` (a ValueError) when the recording is missing, the
    pipeline does not start, or a depth or colour stream is missing (the pipeline is stopped).
    """
    import pyrealsense2 as rs

    src = name or (str(recording) if recording is not None else "live")
    cfg = rs.config()
    if recording is not None:
        path = Path(recording)
        if not path.is_file():
            raise RealSenseOpenError(f"{src}: no such RealSense recording ({path})")
        cfg.enable_device_from_file(str(path), repeat_playback=False)
    else:
        cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        cfg.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
    pipe = rs.pipeline()
    try:
        profile = pipe.start(cfg)
    except RuntimeError as e:
        raise RealSenseOpenError(f"{src}: cannot start the RealSense pipeline ({e})") from None
    dev = profile.get_device()
    playback = None
    try:
        if recording is not None:
            playback = dev.as_playback()
            playback.set_real_time(bool(realtime))
            if not realtime:
                # pipe.start() already began playing in real time; frames played before the
                # switch can be lost, so rewind to the first frame.
                playback.pause()
                playback.seek(datetime.timedelta(0))
                playback.resume()
        depth_scale = float(dev.first_depth_sensor().get_depth_scale())
        ci = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
    except RuntimeError as e:
        pipe.stop()
        raise RealSenseOpenError(f"{src}: needs a depth and a colour stream ({e})") from None
    coeffs = tuple(float(c) for c in list(ci.coeffs)[:5])
    intr = CameraIntrinsics(
        width=int(ci.width),
        height=int(ci.height),
        fx=float(ci.fx),
        fy=float(ci.fy),
        cx=float(ci.ppx),
        cy=float(ci.ppy),
        depth_scale=depth_scale,
        distortion=coeffs + (0.0,) * (5 - len(coeffs)),
    )
    return RealSenseStream(rs, pipe, profile, dev, playback, intr)
