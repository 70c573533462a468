"""A capture given as a RealSense recording (the format's extension) and its expansion.

``shared/spec/formats.md``: "A capture may also be given as a RealSense recording plus the
same JSON without the image paths". Such a ``capture.json`` has a top-level ``"recording"``
(path of the ``.db3``/``.bag`` file, relative to the capture folder) and frames without
``color``/``depth``; each frame may carry ``frame_number`` (the recording's frame number;
default: its index in ``frames``). :func:`expand_recording` plays the recording back through
pyrealsense2 (not in real time, every frame) and writes an ordinary capture folder, so every
stage reads one format. Depth is aligned to colour in the recording (same intrinsics).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from facewash.io.capture import (
    CameraIntrinsics,
    CaptureError,
    CaptureWriter,
    load_capture,
)

__all__ = ["read_recording", "is_recording_capture", "expand_recording"]


def read_recording(
    path: str | Path, timeout: float = 120.0
) -> list[tuple[str, int, float, np.ndarray]]:
    """All frames of a RealSense recording, not in real time: ``[(stream "color"|"depth",
    frame number, timestamp ms, image), ...]`` in playback order. Colour images are RGB
    (H,W,3) uint8, depth (H,W) uint16 in the device's depth units."""
    import pyrealsense2 as rs

    path = Path(path)
    if not path.is_file():
        raise CaptureError(f"{path}: no such RealSense recording")
    try:
        dev = rs.context().load_device(str(path))
    except RuntimeError as e:
        raise CaptureError(
            f"{path}: not a RealSense recording pyrealsense2 can play ({e})"
        ) from None
    playback = dev.as_playback()
    playback.set_real_time(False)
    out: list[tuple[str, int, float, np.ndarray]] = []
    q = rs.frame_queue(1024, keep_frames=True)
    sensors = dev.query_sensors()
    # Hold the playback until every sensor is started: otherwise the first frames of a sensor
    # started later are played before anyone listens, and are lost.
    playback.pause()
    for s in sensors:
        s.open(s.get_stream_profiles())
        s.start(q)
    playback.resume()
    try:
        # Drain until playback has stopped: a loaded machine may stall the playback thread, so
        # an empty queue alone does not mean the end.
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            ok, f = q.try_wait_for_frame(200)
            if ok:
                kind = "depth" if f.profile.stream_type() == rs.stream.depth else "color"
                out.append((kind, int(f.frame_number), float(f.timestamp), np.array(f.get_data())))
            elif playback.current_status() == rs.playback_status.stopped:
                break
    finally:
        for s in sensors:
            s.stop()
            s.close()
    return out


def is_recording_capture(path: str | Path) -> bool:
    """True if ``path`` (a capture folder or its ``capture.json``) is a recording-backed capture:
    a top-level ``recording`` and frames without image paths."""
    path = Path(path)
    jpath = path if path.name == "capture.json" else path / "capture.json"
    try:
        raw = json.loads(jpath.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    frames = raw.get("frames") if isinstance(raw, dict) else None
    return (
        isinstance(raw.get("recording"), str)
        and isinstance(frames, list)
        and all(isinstance(f, dict) and "color" not in f and "depth" not in f for f in frames)
    )


def expand_recording(capture: str | Path, out_dir: str | Path) -> Path:
    """Play back a recording-backed capture and write it as an ordinary capture in ``out_dir``
    (a new or empty folder; the input is only read). Copies the ground truth reference if the
    capture has one. Returns ``out_dir``. Raises ``CaptureError`` naming the file and frame
    when the recording lacks a frame or its images do not match ``camera``."""
    capture = Path(capture)
    root = capture.parent if capture.name == "capture.json" else capture
    jpath = root / "capture.json"
    if not is_recording_capture(root):
        raise CaptureError(f"{jpath}: not a recording-backed capture ('recording', no image paths)")
    raw = json.loads(jpath.read_text())
    rec_path = root / raw["recording"]
    frames = raw["frames"]
    cam = raw.get("camera", {})
    images: dict[str, dict[int, np.ndarray]] = {"color": {}, "depth": {}}
    for kind, number, _t, img in read_recording(rec_path):
        images[kind].setdefault(number, img)
    try:
        writer = CaptureWriter(out_dir, _intrinsics(cam, jpath), _matrix(raw, jpath))
    except ValueError as e:
        raise CaptureError(f"{jpath}: {e}") from None
    for i, fr in enumerate(frames):
        number = int(fr.get("frame_number", i))
        where = f"{jpath}: frames[{i}] (recording frame {number} in {rec_path.name})"
        if number not in images["color"] or number not in images["depth"]:
            raise CaptureError(f"{where}: the recording has no colour+depth for this frame")
        try:
            writer.add(
                images["color"][number],
                images["depth"][number],
                t=float(fr["t"]),
                X_BE=np.array(fr["T_base_flange"], dtype=float),
                q=None if fr.get("q") is None else np.array(fr["q"], dtype=float),
                anchor=fr.get("anchor"),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise CaptureError(f"{where}: {e}") from None
    extra = {k: v for k, v in raw.items() if k not in ("format", "camera", "T_flange_camera")}
    extra.pop("frames", None)
    extra["recording"] = str(rec_path.resolve())
    writer.close(extra=extra)
    out = Path(out_dir)
    load_capture(out)  # the expanded capture must pass the ordinary validation
    return out


def _intrinsics(cam: dict, jpath: Path) -> CameraIntrinsics:
    try:
        return CameraIntrinsics.from_json(cam)
    except (KeyError, TypeError, ValueError) as e:
        raise CaptureError(f"{jpath}: camera: missing or malformed field ({e})") from None


def _matrix(raw: dict, jpath: Path) -> np.ndarray:
    try:
        return np.array(raw["T_flange_camera"], dtype=float)
    except (KeyError, TypeError, ValueError) as e:
        raise CaptureError(f"{jpath}: T_flange_camera: missing or malformed ({e})") from None
