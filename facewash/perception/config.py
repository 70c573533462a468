"""``ReconConfig``: every parameter of the perception stage (metres, radians, pixels)."""

from __future__ import annotations

import math
from dataclasses import dataclass

REGISTRATIONS = ("model", "chain", "arm")
ANCHORINGS = ("handeye", "front", "reference")


class ReconConfigError(ValueError):
    """A ``ReconConfig`` field is out of range (the message names the field)."""


@dataclass(frozen=True)
class ReconConfig:
    """Parameters of the reconstruction (fusion + 3D landmarks).

    Registration:
      ``registration``: ``"model"`` registers each frame to the growing fused model (default;
      lowest drift measured, see bench/perception.py), ``"chain"`` frame-to-frame ICP (the
      method's baseline), ``"arm"`` the arm's reported poses through the hand-eye transform only.
      ``anchoring``: how the fused model is placed in {B}: ``"handeye"`` jointly re-estimates the
      hand-eye transform X_EC and the model-to-base pose from all registered frames (default),
      ``"front"`` puts the front anchor at its reported pose, ``"reference"`` keeps frame 0 at
      its reported pose.
    Cropping (per frame, camera frame {C}): depth in [``depth_min``, ``depth_max``] m, and points
    within ``head_radius`` m of the head centre estimated on the front anchor.
    """

    registration: str = "model"
    anchoring: str = "handeye"
    # hand-eye re-estimation (anchoring="handeye", see perception/handeye.py): a-priori accuracy
    # of the capture's reported X_EC (prior sigma), RMS error of a registered camera pose, and
    # how many statistically independent frames the (path-correlated) ICP poses amount to
    handeye_prior_m: float = 0.002  # m
    handeye_prior_rad: float = math.radians(0.5)  # rad
    handeye_sigma_frame: float = 0.0005  # m
    handeye_independent_frames: float = 1.0
    # cropping
    depth_min: float = 0.12  # m
    depth_max: float = 1.0  # m
    head_radius: float = 0.13  # m, sphere around the estimated head centre
    head_depth_offset: float = 0.07  # m, head centre behind the face surface along the view
    edge_jump: float = 0.0  # m, drop pixels next to a depth jump larger than this (0 = off)
    edge_dilate_px: int = 1
    pixel_stride: int = 2  # back-project every n-th pixel row and column (1 = all)
    # per-frame cloud for ICP: depth binned into bin_px x bin_px blocks (normals from the grid)
    bin_px: int = 6  # px
    icp_voxel: float = 0.003  # m, voxel of the ICP target model (points + normals)
    normal_radius: float = 0.006  # m, normal estimation radius of the final cloud
    # colour of the fused cloud: False (default) colours it once from the anchor images (the
    # best-facing anchor per point); True also decodes and fuses every frame's colour image
    use_colors: bool = False
    # ICP (point-to-plane, Open3D)
    icp_max_distance: float = 0.006  # m, correspondence distance
    icp_max_iterations: int = 30
    icp_coarse_distance: float = 0.015  # m, first coarse pass (0 disables)
    icp_robust_scale: float = 0.0  # m, Tukey kernel scale of the fine pass (0 = least squares)
    # validity of a registration
    min_fitness: float = 0.4  # fraction of source points with a correspondence
    max_rmse: float = 0.003  # m, inlier RMSE
    max_prior_translation: float = 0.008  # m, ICP vs arm motion disagreement
    max_prior_rotation: float = math.radians(2.0)  # rad
    # fusion
    voxel_size: float = 0.0015  # m, fused-cloud voxel
    min_voxel_count: int = 3  # observations a voxel needs to be kept
    sor_neighbors: int = 20  # statistical outlier removal
    sor_std_ratio: float = 2.5
    sor_every: int = 15  # frames between outlier removals while the model grows
    smooth_radius: float = 0.004  # m, final projection onto local planes (0 = off)
    smooth_iterations: int = 2
    # landmarks
    landmark_radius_px: float = 3.0  # px, neighbourhood of a landmark in the projected cloud
    front_surface_depth: float = 0.004  # m, points this far behind the nearest are kept
    min_landmark_points: int = 3
    min_view_cos: float = 0.35  # cos of max angle between view ray and surface normal
    max_reproj_px: float = 8.0  # px, a view's candidate must reproject this close elsewhere
    face_min_detection_confidence: float = 0.5
    # Face Mesh also on the mirrored image, averaged (cancels its horizontal drift with the
    # face's image size; see perception/facemesh.py): lm median 2.01 -> 1.88 mm on the bench
    face_flip_average: bool = True
    refine_landmarks: bool = True  # multi-view reprojection refinement on the surface
    # non-anchor frames also run through Face Mesh for it (20: p95 -0.1..-0.2 mm vs 6 on the
    # 3 bench captures, median about the same; see bench/landmarks.py)
    landmark_extra_views: int = 20
    refine_radius: float = 0.008  # m, search radius on the surface
    refine_cap_px: float = 6.0  # px, truncation of the reprojection cost

    def __post_init__(self) -> None:
        if self.registration not in REGISTRATIONS:
            raise ReconConfigError(
                f"ReconConfig.registration must be one of {REGISTRATIONS}, "
                f"got {self.registration!r}"
            )
        if self.anchoring not in ANCHORINGS:
            raise ReconConfigError(
                f"ReconConfig.anchoring must be one of {ANCHORINGS}, got {self.anchoring!r}"
            )
        if not 0 <= self.depth_min < self.depth_max:
            raise ReconConfigError("ReconConfig.depth_min/depth_max: need 0 <= min < max (m)")
        for name in (
            "head_radius",
            "icp_voxel",
            "normal_radius",
            "icp_max_distance",
            "max_rmse",
            "voxel_size",
            "landmark_radius_px",
            "front_surface_depth",
            "handeye_prior_m",
            "handeye_prior_rad",
            "handeye_sigma_frame",
        ):
            if not getattr(self, name) > 0:
                raise ReconConfigError(f"ReconConfig.{name} must be positive")
        if self.pixel_stride < 1 or self.icp_max_iterations < 1 or self.bin_px < 1:
            raise ReconConfigError(
                "ReconConfig.pixel_stride/icp_max_iterations/bin_px must be >= 1"
            )
        if not self.handeye_independent_frames >= 1:
            raise ReconConfigError("ReconConfig.handeye_independent_frames must be >= 1")
        if not 0 <= self.min_fitness <= 1:
            raise ReconConfigError("ReconConfig.min_fitness must be in [0, 1]")
