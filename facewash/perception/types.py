"""Data passed from perception to the regions and planning layers.

All positions in the arm base frame {B} (metres); ``X_BC`` is a camera pose in {B}.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from facewash.io.capture import CameraIntrinsics


@dataclass
class AnchorView:
    """One acquisition anchor (left, front or right) as perception saw it.

    ``X_BC`` is the camera pose in {B} used for fusion (flange pose @ hand-eye, corrected by the
    registration); ``landmarks_px`` the MediaPipe detections (468, 2) in pixels, or None when no
    face was found; ``color`` the RGB image (H, W, 3) uint8.
    """

    name: str
    X_BC: np.ndarray
    intrinsics: CameraIntrinsics
    color: np.ndarray
    landmarks_px: np.ndarray | None = None


@dataclass
class Reconstruction:
    """The fused face in {B}: points (N,3) m, outward unit normals (N,3), colours (N,3) in
    [0, 1]; 3D landmarks (468,3) m with NaN rows where none could be located reliably, and the
    anchor view each came from (None for those)."""

    points_B: np.ndarray
    normals_B: np.ndarray
    colors: np.ndarray
    landmarks_B: np.ndarray
    landmark_view: list[str | None]
    anchors: dict[str, AnchorView]
    frame_reports: list[dict[str, Any]] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
    # the hand-eye transform (camera {C} in flange {E}, 4x4, m) the cloud was placed with:
    # re-estimated from the registered frames (anchoring "handeye"), else the capture's; None
    # when unknown (e.g. a synthetic reconstruction)
    X_EC: np.ndarray | None = None

    def hand_eye(self, reported_X_EC: np.ndarray) -> np.ndarray:
        """The hand-eye transform to plan with (4x4): :attr:`X_EC`, else ``reported_X_EC``."""
        return np.asarray(self.X_EC if self.X_EC is not None else reported_X_EC, dtype=float)
