"""``RealSenseCamera``: an Intel RealSense D435 (live, or a recording played back) as a Drake
LeafSystem with the same output ports as the simulated camera.

Output ports:
  ``color_image``      ImageRgba8U, the colour image;
  ``depth_image_32f``  ImageDepth32F, depth aligned to colour, metres (+inf = no data, as
                       Drake's RgbdSensor);
  ``intrinsics``       AbstractValue ``CameraIntrinsics`` of the colour stream;
  ``timestamp``        [t] the frame's device timestamp (s);
  ``frame_number``     [n] the device frame number (a recording made from a capture carries
                       the capture's frame index), -1 before the first frame.
A periodic unrestricted update (``period`` s) fetches the next frame set into the state; a
recording is played back frame by frame (not in real time) unless ``realtime=True``, so a
simulation step of ``period`` advances exactly one frame. pyrealsense2 is imported lazily.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

__all__ = ["RealSenseError", "RealSenseFrame", "RealSenseCamera"]


class RealSenseError(ValueError):
    """The camera or recording cannot be opened or read (names the source)."""


@dataclass
class RealSenseFrame:
    """One aligned frame: RGB (H,W,3) uint8, depth (H,W) metres float32 (NaN = no data)."""

    color: np.ndarray
    depth_m: np.ndarray
    timestamp: float  # s
    frame_number: int


class RealSenseCamera(LeafSystem):
    """D435 colour + aligned depth. ``source``: ``"live"`` (first connected camera) or the
    path of a RealSense recording (``.bag`` or librealsense >= 2.56 ``.db3``). ``align``:
    align depth to colour with ``rs.align`` (default: only when the depth stream is not
    already in the colour frame, e.g. a recording of aligned frames)."""

    def __init__(
        self,
        source: str | Path = "live",
        period: float = 1.0 / 30.0,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        realtime: bool = False,
        align: bool | None = None,
        timeout: float = 5.0,
    ) -> None:
        super().__init__()
        from facewash.io.realsense import RealSenseOpenError, start_realsense

        self._source = str(source)
        self._timeout_ms = int(timeout * 1000)
        try:
            st = start_realsense(
                None if self._source == "live" else Path(source), width, height, fps, realtime
            )
        except RealSenseOpenError as e:
            raise RealSenseError(str(e)) from None
        rs = self._rs = st.rs
        self._pipe, profile, self._playback = st.pipe, st.profile, st.playback
        self.intrinsics = st.intrinsics
        self._depth_scale = st.intrinsics.depth_scale
        cprof = profile.get_stream(rs.stream.color).as_video_stream_profile()
        ci = cprof.get_intrinsics()
        if align is None:  # align unless depth is already in the colour frame
            dprof = profile.get_stream(rs.stream.depth).as_video_stream_profile()
            di = dprof.get_intrinsics()
            ext = dprof.get_extrinsics_to(cprof)
            same = (
                (di.width, di.height) == (ci.width, ci.height)
                and np.allclose([di.fx, di.fy, di.ppx, di.ppy], [ci.fx, ci.fy, ci.ppx, ci.ppy])
                and np.allclose(ext.rotation, np.eye(3).ravel())
                and np.allclose(ext.translation, 0.0)
            )
            align = not same
        self._align = rs.align(rs.stream.color) if align else None
        self._open = True
        W, H = self.intrinsics.width, self.intrinsics.height
        empty = RealSenseFrame(
            np.zeros((H, W, 3), np.uint8), np.full((H, W), np.nan, np.float32), 0.0, -1
        )
        self._frame_index = self.DeclareAbstractState(AbstractValue.Make(empty))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort(
            "color_image", lambda: AbstractValue.Make(ImageRgba8U(W, H)), self._calc_color
        )
        self.DeclareAbstractOutputPort(
            "depth_image_32f", lambda: AbstractValue.Make(ImageDepth32F(W, H)), self._calc_depth
        )
        self.DeclareAbstractOutputPort(
            "intrinsics", lambda: AbstractValue.Make(self.intrinsics), self._calc_intrinsics
        )
        self.DeclareVectorOutputPort("timestamp", BasicVector(1), self._calc_time)
        self.DeclareVectorOutputPort("frame_number", BasicVector(1), self._calc_number)
        self.end_of_stream = False

    # ------------------------------------------------------------------ frames
    def read_frame(self) -> RealSenseFrame | None:
        """The next aligned frame set from the device, or None at the end of a recording."""
        rs = self._rs
        if not self._open:
            return None
        while True:
            ok, fs = self._pipe.try_wait_for_frames(self._timeout_ms)
            if not ok:
                if self._playback is None:
                    raise RealSenseError(f"{self._source}: no frames within the timeout")
                self.end_of_stream = True
                return None
            if self._align is not None:
                fs = self._align.process(fs)
            c, d = fs.get_color_frame(), fs.get_depth_frame()
            if c and d:
                break
        color = np.asanyarray(c.get_data()).copy()
        if color.ndim != 3 or color.shape[2] != 3:
            raise RealSenseError(f"{self._source}: colour stream must be rgb8")
        if c.profile.format() == rs.format.bgr8:
            color = color[:, :, ::-1].copy()
        raw = np.asanyarray(d.get_data())
        depth = raw.astype(np.float32) * np.float32(self._depth_scale)
        depth[raw == 0] = np.nan
        return RealSenseFrame(color, depth, float(c.timestamp) / 1000.0, int(c.frame_number))

    def close(self) -> None:
        """Stop the RealSense pipeline (idempotent)."""
        if self._open:
            self._open = False
            self._pipe.stop()

    def _update(self, context, state) -> None:
        f = self.read_frame()
        if f is not None:
            state.get_mutable_abstract_state(int(self._frame_index)).set_value(f)

    def _frame(self, context) -> RealSenseFrame:
        return context.get_abstract_state(int(self._frame_index)).get_value()

    # ------------------------------------------------------------------ outputs
    def _calc_color(self, context, output) -> None:
        f = self._frame(context)
        img = ImageRgba8U(f.color.shape[1], f.color.shape[0])
        a = img.mutable_data
        a[:, :, :3] = f.color
        a[:, :, 3] = 255
        output.set_value(img)

    def _calc_depth(self, context, output) -> None:
        f = self._frame(context)
        img = ImageDepth32F(f.depth_m.shape[1], f.depth_m.shape[0])
        img.mutable_data[:, :, 0] = np.where(np.isfinite(f.depth_m), f.depth_m, np.inf)
        output.set_value(img)

    def _calc_intrinsics(self, context, output) -> None:
        output.set_value(self.intrinsics)

    def _calc_time(self, context, output) -> None:
        output.SetFromVector([self._frame(context).timestamp])

    def _calc_number(self, context, output) -> None:
        output.SetFromVector([float(self._frame(context).frame_number)])
