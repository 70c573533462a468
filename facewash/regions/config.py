"""Configuration of the regions stage."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["RegionConfig"]


@dataclass(frozen=True)
class RegionConfig:
    """Parameters of :func:`facewash.regions.pipeline.segment`. Lengths in metres, angles in
    degrees.

    polygon_vertices: "landmarks_3d" fills each view's polygons at the projections of the 3D
        landmarks; "landmarks_px" at the view's own MediaPipe detections (where found).
    min_landmarks: fewest located (non-NaN) landmarks accepted; below it segmentation fails.
    min_region_points: a region with fewer points is flagged (and gets no features).
    zbuffer_cell_px: z-buffer cell size in pixels; 0 = automatic (about two point spacings).
    zbuffer_tolerance_m: a point is visible in a view if it lies at most this far behind the
        nearest point of its z-buffer cell (the front surface layer of the fused cloud, which
        is several mm thick with D435 noise; 4 mm left ~18% of a simulated fused face unseen).
    normal_neighbours: the regions stage re-estimates the normals by PCA over this many nearest
        points (oriented like the given ones): fused clouds carry noisy 30-point normals, and
        the normal spread of the complexity score should measure the surface, not the noise.
        0 = use the Reconstruction's normals as they are.
    max_view_angle_deg: a point is visible only if its normal is within this angle of the
        direction to the camera.
    max_surface_distance_m: points farther than this from the landmark surface are outliers.
    outlier_neighbours, outlier_std_ratio: per-region statistical outlier removal (mean distance
        to the k nearest region neighbours above mean + ratio * std and above three times its
        median: isolated points only).
    fill_neighbours: points visible in no view take the majority label of this many nearest
        labelled points (if the nearest is within ``fill_max_distance_m``).
    fill_max_distance_m: see ``fill_neighbours``.
    medial_max_angle_deg: zygomatic/buccal points whose Face Mesh triangle faces within this
        angle of the face's frontal axis are medial (join the infraorbital cleaning region).
    connection_cost: fixed cost of one region-to-region connection in the complexity score.
    connection_length_m: path length that costs as much as one unit in the complexity score.
    spread_reference_rad: normal spread that costs one unit in the complexity score.
    """

    polygon_vertices: str = "landmarks_3d"
    min_landmarks: int = 120
    min_region_points: int = 30
    zbuffer_cell_px: int = 0
    zbuffer_tolerance_m: float = 0.008
    normal_neighbours: int = 64
    max_view_angle_deg: float = 80.0
    max_surface_distance_m: float = 0.015
    outlier_neighbours: int = 8
    outlier_std_ratio: float = 3.0
    fill_neighbours: int = 5
    fill_max_distance_m: float = 0.006
    medial_max_angle_deg: float = 55.0
    connection_cost: float = 1.0
    connection_length_m: float = 0.05
    spread_reference_rad: float = 0.35

    def __post_init__(self) -> None:
        for name in (
            "zbuffer_tolerance_m",
            "max_surface_distance_m",
            "fill_max_distance_m",
            "connection_length_m",
            "spread_reference_rad",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"RegionConfig.{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.max_view_angle_deg <= 90:
            raise ValueError("RegionConfig.max_view_angle_deg must be in (0, 90]")
        if self.polygon_vertices not in ("landmarks_3d", "landmarks_px"):
            raise ValueError(
                "RegionConfig.polygon_vertices must be 'landmarks_3d' or 'landmarks_px'"
            )
        if self.normal_neighbours < 0 or 0 < self.normal_neighbours < 6:
            raise ValueError("RegionConfig.normal_neighbours must be 0 or >= 6")
        if self.min_landmarks < 3 or self.min_region_points < 6:
            raise ValueError("RegionConfig.min_landmarks >= 3 and min_region_points >= 6")
