"""``FusionSystem``: the perception fusion (``perception.pipeline.Fuser``) inside a Drake
diagram, fed by the simulated RgbdSensor or by ``RealSenseCamera``; and ``CapturePoseSource``,
which replays a capture's reported flange poses by frame number next to a recording.

FusionSystem input ports:
  ``color_image``      ImageRgba8U (colour, aligned with depth);
  ``depth_image_32f``  ImageDepth32F (m; 0, NaN or inf = no data);
  ``X_BE``             AbstractValue RigidTransform, the flange pose the arm reports;
  ``frame_number``     [n] (optional): when connected, a frame is fused only when n changes.
Output ports:
  ``point_cloud``      pydrake.perception.PointCloud in {B} (xyz m, outward normals, rgb) of
                       the model so far (``Fuser.final_cloud``: outliers removed, smoothed);
  ``X_BC``             AbstractValue RigidTransform, registered pose of the last fused frame;
  ``frames_fused``     [count of frames registered and fused, count dropped].
A periodic unrestricted update (``period`` s) registers and fuses the current inputs (also
available as a forced event: ``fusion.ExecuteForcedEvents(context)`` fuses on demand, for
diagrams evaluated without a Simulator). The
model frame is {B} through the first frame's reported pose (the offline ``reconstruct``
additionally re-estimates the hand-eye transform over all frames).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import BasicVector, LeafSystem

from facewash.io.capture import CameraIntrinsics, Capture
from facewash.perception.config import ReconConfig
from facewash.perception.pipeline import Fuser, estimate_head_center, prepare_frame

__all__ = ["FusionSystem", "CapturePoseSource", "to_drake_cloud"]


class _State:
    """The mutable fusion state kept in the context (deep-copied with it)."""

    def __init__(self, config: ReconConfig, p_B_head: np.ndarray | None) -> None:
        self.fuser = Fuser(config)
        self.p_B_head = None if p_B_head is None else np.asarray(p_B_head, float)
        self.last_number: float | None = None

    def __deepcopy__(self, memo: dict) -> _State:
        new = _State.__new__(_State)
        new.fuser = copy.copy(self.fuser)
        for name in ("acc", "icp_acc"):
            setattr(new.fuser, name, copy.deepcopy(getattr(self.fuser, name), memo))
        new.fuser.X_WC = list(self.fuser.X_WC)
        new.fuser.X_BC_prior = list(self.fuser.X_BC_prior)
        new.fuser.reports = list(self.fuser.reports)
        new.p_B_head = None if self.p_B_head is None else self.p_B_head.copy()
        new.last_number = self.last_number
        return new


def to_drake_cloud(points: np.ndarray, normals: np.ndarray, colors: np.ndarray) -> PointCloud:
    """A Drake PointCloud (xyz, normals, rgb) from (N,3) arrays (colours in [0, 1])."""
    pc = PointCloud(len(points), Fields(BaseField.kXYZs | BaseField.kNormals | BaseField.kRGBs))
    if len(points):
        pc.mutable_xyzs()[:] = np.asarray(points, np.float32).T
        pc.mutable_normals()[:] = np.asarray(normals, np.float32).T
        pc.mutable_rgbs()[:] = np.clip(np.asarray(colors) * 255, 0, 255).astype(np.uint8).T
    return pc


class FusionSystem(LeafSystem):
    """Registers and fuses RGB-D frames into a face cloud in {B}.

    ``intrinsics``: the colour camera; ``X_EC``: the hand-eye transform (4x4, m);
    ``config``: the perception parameters; ``p_B_head``: head centre in {B} for the crop (m;
    None: estimated from the first frame, nearest surface in the image centre).
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        X_EC: np.ndarray,
        config: ReconConfig | None = None,
        p_B_head: np.ndarray | None = None,
        period: float = 1.0 / 30.0,
    ) -> None:
        super().__init__()
        self.intrinsics = intrinsics
        self.X_EC = np.asarray(X_EC, float)
        self.config = config or ReconConfig()
        W, H = intrinsics.width, intrinsics.height
        from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

        self._color = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U(W, H))
        )
        self._depth = self.DeclareAbstractInputPort(
            "depth_image_32f", AbstractValue.Make(ImageDepth32F(W, H))
        )
        self._pose = self.DeclareAbstractInputPort("X_BE", AbstractValue.Make(RigidTransform()))
        self._number = self.DeclareVectorInputPort("frame_number", 1)
        self._state = self.DeclareAbstractState(AbstractValue.Make(_State(self.config, p_B_head)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareForcedUnrestrictedUpdateEvent(self._update)
        self.DeclareAbstractOutputPort(
            "point_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc_cloud
        )
        self.DeclareAbstractOutputPort(
            "X_BC", lambda: AbstractValue.Make(RigidTransform()), self._calc_X_BC
        )
        self.DeclareVectorOutputPort("frames_fused", BasicVector(2), self._calc_count)

    def fusion_state(self, context) -> Any:
        """The fusion state (``.fuser`` is the ``perception.pipeline.Fuser``)."""
        return context.get_abstract_state(int(self._state)).get_value()

    def _update(self, context, state) -> None:
        st: _State = copy.deepcopy(self.fusion_state(context))
        if self._number.HasValue(context):
            n = float(self._number.Eval(context)[0])
            if n < 0 or n == st.last_number:
                return
            st.last_number = n
        depth = np.array(self._depth.Eval(context).data[:, :, 0], np.float32)
        depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
        color = np.array(self._color.Eval(context).data[:, :, :3], np.uint8)
        X_BE = self._pose.Eval(context).GetAsMatrix4()
        X_BC_prior = X_BE @ self.X_EC
        if st.p_B_head is None:
            st.p_B_head = estimate_head_center(
                depth, self.intrinsics, X_BC_prior, None, self.config
            )
        fc = prepare_frame(depth, color, self.intrinsics, X_BC_prior, st.p_B_head, self.config)
        st.fuser.add(fc, X_BC_prior, t=float(context.get_time()), anchor=None)
        state.get_mutable_abstract_state(int(self._state)).set_value(st)

    def _calc_cloud(self, context, output) -> None:
        pts, nrm, cols = self.fusion_state(context).fuser.final_cloud()
        output.set_value(to_drake_cloud(pts, nrm, cols))

    def _calc_X_BC(self, context, output) -> None:
        f = self.fusion_state(context).fuser
        X = next((x for x in reversed(f.X_WC) if x is not None), None)
        output.set_value(RigidTransform() if X is None else RigidTransform(X))

    def _calc_count(self, context, output) -> None:
        f = self.fusion_state(context).fuser
        ok = sum(1 for x in f.X_WC if x is not None)
        output.SetFromVector([ok, len(f.X_WC) - ok])


class CapturePoseSource(LeafSystem):
    """Replays a capture's reported flange poses: input ``frame_number`` [n], output ``X_BE``
    (AbstractValue RigidTransform) of capture frame n (frame 0's pose for n < 0)."""

    def __init__(self, capture: Capture) -> None:
        super().__init__()
        self._X = [f.X_BE.copy() for f in capture.frames]
        self._n = self.DeclareVectorInputPort("frame_number", 1)
        self.DeclareAbstractOutputPort(
            "X_BE", lambda: AbstractValue.Make(RigidTransform()), self._calc
        )

    def _calc(self, context, output) -> None:
        n = int(round(float(self._n.Eval(context)[0])))
        if n >= len(self._X):
            raise ValueError(f"CapturePoseSource: frame {n} not in the capture ({len(self._X)})")
        output.set_value(RigidTransform(self._X[max(n, 0)]))
