"""Result types of the regions stage. Positions in the arm base frame {B}, metres."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["RegionFeatures", "Region", "FaceRegions"]


@dataclass(frozen=True)
class RegionFeatures:
    """Curvature features of one region's points.

    ``surface_variation``: PCA l1/(l1+l2+l3), l1 the smallest eigenvalue (dimensionless).
    ``mean_curvature`` H (1/m) and ``gaussian_curvature`` K (1/m^2) of the least-squares quadric at
    the region's centre; H > 0 where the surface bulges outwards (a sphere seen from outside has
    H = +1/R, K = +1/R^2). ``normal_spread`` RMS angle (rad) of the point normals about their mean.
    ``centroid_B`` (3,) and ``normal_B`` (3,) the region's centre and outward PCA normal in {B}.
    """

    surface_variation: float
    mean_curvature: float
    gaussian_curvature: float
    normal_spread: float
    quadric: tuple[float, ...]
    rms_residual: float
    centroid_B: tuple[float, float, float]
    normal_B: tuple[float, float, float]
    n_points: int

    def magnitudes(self) -> dict[str, float]:
        """The three features the complexity rule compares: (surface variation, |H|, |K|)."""
        return {
            "surface_variation": self.surface_variation,
            "mean_curvature": abs(self.mean_curvature),
            "gaussian_curvature": abs(self.gaussian_curvature),
        }


@dataclass
class Region:
    """One anatomical or cleaning region.

    ``key`` e.g. "left_orbital" (unsided: "forehead"); ``name`` without side; ``side`` "left",
    "right" or None (the person's side). ``point_indices`` index ``Reconstruction.points_B``.
    ``members`` the anatomical parts (for a cleaning region; [key] for an anatomical one);
    ``view`` the anchor view the region was cut from (for a cleaning region: the anchor view
    that faces it best, by the same rule). ``landmark_indices`` the Face Mesh landmarks (indices
    into the 468) on the region's triangles (boundary included). ``flagged`` is True when the
    region is unreliable (see ``warnings``).
    """

    key: str
    name: str
    side: str | None
    point_indices: np.ndarray
    features: RegionFeatures | None
    complex: bool = False
    members: list[str] = field(default_factory=list)
    view: str | None = None
    flagged: bool = False
    warnings: list[str] = field(default_factory=list)
    landmark_indices: list[int] = field(default_factory=list)

    @property
    def n_points(self) -> int:
        return int(len(self.point_indices))


@dataclass
class FaceRegions:
    """All regions of one face.

    ``anatomical`` 16 and ``cleaning`` 9 regions keyed by region key; ``thresholds`` the
    complexity thresholds (surface_variation, mean_curvature on |H| in 1/m, gaussian_curvature on
    |K| in 1/m^2); ``complexity`` {"anatomical": C16, "cleaning": C9} plus their breakdowns;
    ``keepout`` hole key -> (M, 3) closed 3D polygon in {B} (landmark positions; landmarks that
    were not located are filled from the fitted canonical face); ``keepout_loops`` /
    ``region_loops`` the landmark-index loops;
    ``keepout_point_indices`` cloud points that fell inside a hole; ``flagged`` the keys of
    unreliable regions, ``warnings`` human-readable notes; ``info``: "face_frame" (fitted
    canonical face: scale, R_BF, p_BF, rms_m), "cut" (point counts per assignment rule),
    "view_scores" (region -> view -> alignment cosine), "landmarks_filled_B" (468, 3) the
    landmarks used (missing ones filled), "label_images" (view -> (H, W) label image) and
    "labels" (N,) the cut's label per point (index into ``cut.LABEL_KEYS``, -1 none).
    """

    anatomical: dict[str, Region]
    cleaning: dict[str, Region]
    thresholds: dict[str, float]
    complexity: dict[str, Any]
    keepout: dict[str, np.ndarray]
    keepout_loops: dict[str, tuple[int, ...]]
    region_loops: dict[str, tuple[int, ...]]
    keepout_point_indices: np.ndarray
    flagged: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
