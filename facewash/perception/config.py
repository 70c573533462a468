"""``ReconConfig``: every parameter of the perception stage (metres, radians, pixels), nested by
section: ``registration`` (frame-to-model ICP and its validity checks), ``handeye`` (the
re-estimation of the hand-eye transform), ``cropping`` (per-frame depth and head crop),
``fusion`` (the fused cloud) and ``landmarks`` (Face Mesh and the 3D lifting). Each section
checks its own fields; an error names ``ReconConfig.section.field``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

REGISTRATIONS = ("model", "chain", "arm")
ANCHORINGS = ("handeye", "front", "reference")

__all__ = [
    "REGISTRATIONS",
    "ANCHORINGS",
    "ReconConfigError",
    "ReconConfig",
    "RegistrationConfig",
    "HandEyeConfig",
    "CropConfig",
    "FusionConfig",
    "LandmarkConfig",
]


class ReconConfigError(ValueError):
    """A ``ReconConfig`` field is out of range (the message names the field)."""


def _positive(section: str, obj: object, *names: str) -> None:
    for name in names:
        if not getattr(obj, name) > 0:
            raise ReconConfigError(f"ReconConfig.{section}.{name} must be positive")


@dataclass(frozen=True)
class RegistrationConfig:
    """Registering each frame, and when a registration counts as valid."""

    # "model": each frame to the growing fused model (default; lowest drift measured, see
    # bench/perception.py), "chain": frame-to-frame ICP (the method's baseline), "arm": the
    # arm's reported poses through the hand-eye transform only
    method: str = "model"
    # how the fused model is placed in {B}: "handeye" jointly re-estimates the hand-eye X_EC
    # and the model-to-base pose from all registered frames (default), "front" puts the front
    # anchor at its reported pose, "reference" keeps frame 0 at its reported pose
    anchoring: str = "handeye"
    # per-frame cloud for ICP: depth binned into bin_px x bin_px blocks (normals from the grid)
    bin_px: int = 6
    # voxel of the ICP target model, points + normals (m)
    voxel: float = 0.003
    # point-to-plane ICP (Open3D) correspondence distance (m)
    max_distance: float = 0.006
    # ICP iterations
    max_iterations: int = 30
    # first coarse pass correspondence distance (m; 0 disables)
    coarse_distance: float = 0.015
    # Tukey kernel scale of the fine pass (m; 0 = least squares)
    robust_scale: float = 0.0
    # a valid registration: fraction of source points with a correspondence
    min_fitness: float = 0.4
    # ... inlier RMSE at most (m)
    max_rmse: float = 0.003
    # ... ICP vs arm motion disagreement at most (m)
    max_prior_translation: float = 0.008
    # ... and (rad)
    max_prior_rotation: float = math.radians(2.0)

    def __post_init__(self) -> None:
        if self.method not in REGISTRATIONS:
            raise ReconConfigError(
                f"ReconConfig.registration.method must be one of {REGISTRATIONS}, "
                f"got {self.method!r}"
            )
        if self.anchoring not in ANCHORINGS:
            raise ReconConfigError(
                f"ReconConfig.registration.anchoring must be one of {ANCHORINGS}, "
                f"got {self.anchoring!r}"
            )
        _positive("registration", self, "voxel", "max_distance", "max_rmse")
        if self.max_iterations < 1 or self.bin_px < 1:
            raise ReconConfigError("ReconConfig.registration.max_iterations/bin_px must be >= 1")
        if not 0 <= self.min_fitness <= 1:
            raise ReconConfigError("ReconConfig.registration.min_fitness must be in [0, 1]")


@dataclass(frozen=True)
class HandEyeConfig:
    """Re-estimating the hand-eye transform (anchoring "handeye", perception/handeye.py)."""

    # a-priori accuracy of the capture's reported X_EC: translation sigma (m)
    prior_m: float = 0.002
    # ... rotation sigma (rad)
    prior_rad: float = math.radians(0.5)
    # RMS error of a registered camera pose (m)
    sigma_frame: float = 0.0005
    # how many statistically independent frames the (path-correlated) ICP poses amount to
    independent_frames: float = 1.0

    def __post_init__(self) -> None:
        _positive("handeye", self, "prior_m", "prior_rad", "sigma_frame")
        if not self.independent_frames >= 1:
            raise ReconConfigError("ReconConfig.handeye.independent_frames must be >= 1")


@dataclass(frozen=True)
class CropConfig:
    """Per frame, in the camera frame {C}: depth range and the sphere around the head."""

    # nearest depth kept (m)
    depth_min: float = 0.12
    # farthest depth kept (m)
    depth_max: float = 1.0
    # sphere around the estimated head centre (m)
    head_radius: float = 0.13
    # head centre behind the face surface along the view (m)
    head_depth_offset: float = 0.07
    # drop pixels next to a depth jump larger than this (m; 0 = off)
    edge_jump: float = 0.0
    # ... dilated by this many pixels
    edge_dilate_px: int = 1
    # back-project every n-th pixel row and column (1 = all)
    pixel_stride: int = 2

    def __post_init__(self) -> None:
        if not 0 <= self.depth_min < self.depth_max:
            raise ReconConfigError(
                "ReconConfig.cropping.depth_min/depth_max: need 0 <= min < max (m)"
            )
        _positive("cropping", self, "head_radius")
        if self.pixel_stride < 1:
            raise ReconConfigError("ReconConfig.cropping.pixel_stride must be >= 1")


@dataclass(frozen=True)
class FusionConfig:
    """The fused cloud: voxels, outlier removal as it grows, final smoothing and normals."""

    # fused-cloud voxel (m)
    voxel_size: float = 0.0015
    # observations a voxel needs to be kept
    min_voxel_count: int = 3
    # statistical outlier removal: neighbours
    sor_neighbors: int = 20
    # ... and the std ratio
    sor_std_ratio: float = 2.5
    # frames between outlier removals while the model grows
    sor_every: int = 15
    # final projection onto local planes (m; 0 = off)
    smooth_radius: float = 0.004
    # ... iterations
    smooth_iterations: int = 2
    # normal estimation radius of the final cloud (m)
    normal_radius: float = 0.006
    # False (default) colours the cloud once from the anchor images (the best-facing anchor
    # per point); True also decodes and fuses every frame's colour image
    use_colors: bool = False

    def __post_init__(self) -> None:
        _positive("fusion", self, "voxel_size", "normal_radius")


@dataclass(frozen=True)
class LandmarkConfig:
    """Face Mesh on the anchor views and the lifting of its 468 landmarks onto the cloud."""

    # neighbourhood of a landmark in the projected cloud (px)
    radius_px: float = 3.0
    # points this far behind the nearest are kept (m)
    front_surface_depth: float = 0.004
    # points a landmark needs
    min_points: int = 3
    # cos of the largest angle between the view ray and the surface normal
    min_view_cos: float = 0.35
    # a view's candidate must reproject this close in the other views (px)
    max_reproj_px: float = 8.0
    # Face Mesh detection confidence
    face_min_detection_confidence: float = 0.5
    # Face Mesh also on the mirrored image, averaged (cancels its horizontal drift with the
    # face's image size; see perception/facemesh.py): lm median 2.01 -> 1.88 mm on the bench
    face_flip_average: bool = True
    # multi-view reprojection refinement on the surface
    refine: bool = True
    # non-anchor frames also run through Face Mesh for it (20: p95 -0.1..-0.2 mm vs 6 on the
    # 3 bench captures, median about the same; see bench/landmarks.py)
    extra_views: int = 20
    # search radius on the surface (m)
    refine_radius: float = 0.008
    # truncation of the reprojection cost (px)
    refine_cap_px: float = 6.0

    def __post_init__(self) -> None:
        _positive("landmarks", self, "radius_px", "front_surface_depth")


@dataclass(frozen=True)
class ReconConfig:
    """Parameters of the reconstruction (fusion + 3D landmarks), one section per step."""

    # registration of every frame and its validity checks
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    # the hand-eye re-estimation
    handeye: HandEyeConfig = field(default_factory=HandEyeConfig)
    # per-frame depth range and head crop
    cropping: CropConfig = field(default_factory=CropConfig)
    # the fused cloud
    fusion: FusionConfig = field(default_factory=FusionConfig)
    # 3D landmarks
    landmarks: LandmarkConfig = field(default_factory=LandmarkConfig)
