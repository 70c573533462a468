"""Configuration of the planning stage (``PlanConfig``) and its error type.

Every length is in metres, every angle in radians, every time in seconds. Frames: the arm base
{B} is the world of every plan; the tool TCP {T} has z pointing from the brush into the skin.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from facewash.robot.tool import ToolConfig

__all__ = ["PlanningError", "PlanConfig", "METHODS"]

METHODS: tuple[str, ...] = ("ours", "paper")


class PlanningError(ValueError):
    """Planning input is malformed (names the region, file or field)."""


@dataclass(frozen=True)
class PlanConfig:
    """Parameters of the cleaning-trajectory planner (defaults in brackets).

    Waypoints (``ours``: coverage raster on the region surface):
        overlap [0.25]: share of the brush diameter that neighbouring raster lines overlap; the
            line spacing is ``2 * brush_radius * (1 - overlap)`` (m).
        waypoint_step [0.005 m]: spacing of waypoints along a raster line.
        keepout_margin [0.008 m]: minimum distance from the brush edge to a keep-out zone
            (eyes, nostrils, mouth opening); the brush centre stays ``brush_radius + margin``
            away from every keep-out polygon (measured in the region's PCA plane, which can only
            under-estimate the 3D distance: conservative).
        min_line_length [0.004 m]: raster pieces shorter than this become a single waypoint.
    Normals (growing spherical neighbourhood + PCA):
        normal_k [30], normal_r0 [0.006 m], normal_dr [0.001 m], normal_rmax [0.03 m].
        normal_smoothing [0.003 m]: ours smooths the waypoint normals along each raster piece
            (Gaussian over arc length, this sigma) so the attitude does not jitter with noise.
    Attitude:
        bisect_eps [0.01]: tolerance on the Slerp weight between the initial (anchor view) and
            the ideal (normal-aligned) attitude.
        z_samples [24]: samples of the free rotation about the brush axis (ours only).
        max_tilt [40 deg]: when no anchor view's attitude reaches a waypoint (or a repair
            knot) at all, tilted attitudes on cones of ``tilt_steps`` [8] angles up to
            ``max_tilt`` between the brush axis and the inward normal, ``tilt_dirs`` [12]
            directions each, are tried (smallest tilt first) as the initial attitude, then
            bisected towards the ideal as usual (the soft round brush still contacts the skin
            tilted this far). Waypoints an anchor attitude reaches keep the plain bisection
            from it (its tilt is not capped: see ``waypoint_tilt_max`` in the metrics); a
            region whose plan is invalid is re-planned with those anchor attitudes first turned
            to within ``max_tilt`` of the normal, and the better plan is kept.
        singularity_margin [10 deg]: waypoint rungs keep |q5| and |q3| at least this far from
            0 (wrist / elbow singularities) so interpolation between them stays well-conditioned.
        limit_margin [3 deg]: waypoint rungs stay this far inside the joint limits, so samples
            interpolated between them do not fall off a limit.
        dp_max_jump [10 deg]: largest joint change between consecutive waypoints the ladder DP
            accepts without a heavy penalty.
        dp_rot_weight [0.1]: DP cost per radian of rotation about z, added to the joint
            motion (rad) so equal-motion choices prefer a steady brush.
    Interpolation:
        L [0.1 m]: characteristic length of the SE(3) distance sqrt(|dp|^2 + (L dtheta)^2).
        max_step [0.0012 m], max_rot_step [0.5 deg]: bounds on the TCP step between samples.
        standoff [0.030 m]: approach / retreat distance along the tool axis.
        press_depth [0.001 m]: the TCP goes this far below the surface along the inward normal.
        hop_height [0.030 m]: lift-off between raster pieces separated by a keep-out zone.
    Joint trajectory and timing:
        max_joint_step [1 deg]: bound on any joint's change between samples (rad).
        qd_scale [0.5]: share of the RM65 joint speed limits used.
        qdd_max [5.0 rad/s^2]: joint acceleration bound (the vendor publishes none; the JSON API
            caps it at 52 rad/s^2).
        tcp_speed [0.050 m/s]: TCP speed limit near the face; tcp_rot_speed [0.8 rad/s].
        repair_iterations [6]: passes of the per-sample repair loop (ours only).
    Collision:
        clearance [0.010 m]: minimum distance of any arm link, the camera or the housing to
            the head (the brush may touch).
        head_model ["patches"]: the head for clearance queries, built from the fused cloud:
            "patches" = overlapping convex pieces of ``head_voxel`` [0.012 m] cells (thickened
            by 1 mm), "spheres" = spheres of ``head_sphere_radius`` [0.005 m] on a
            ``head_voxel`` grid (use 0.005 m then). Either way clearances are lower bounds of
            the clearance to the cloud's surface (see ``facewash.planning.head_model``).
    Coverage:
        coverage_min [0.95]: share of the region's cleanable points (those outside the
            keep-out margin) within the brush radius of the contact path needed for ``valid``.
    """

    tool: ToolConfig = field(default_factory=ToolConfig)
    overlap: float = 0.25
    waypoint_step: float = 0.005
    keepout_margin: float = 0.008
    min_line_length: float = 0.004
    normal_k: int = 30
    normal_r0: float = 0.006
    normal_dr: float = 0.001
    normal_rmax: float = 0.03
    normal_smoothing: float = 0.003
    bisect_eps: float = 0.01
    z_samples: int = 24
    max_tilt: float = math.radians(40.0)
    tilt_steps: int = 8
    tilt_dirs: int = 12
    singularity_margin: float = math.radians(10.0)
    limit_margin: float = math.radians(3.0)
    dp_max_jump: float = math.radians(10.0)
    dp_rot_weight: float = 0.1
    L: float = 0.1
    max_step: float = 0.0012
    max_rot_step: float = math.radians(0.5)
    standoff: float = 0.030
    press_depth: float = 0.001
    hop_height: float = 0.030
    max_joint_step: float = math.radians(1.0)
    qd_scale: float = 0.5
    qdd_max: float = 5.0
    tcp_speed: float = 0.050
    tcp_rot_speed: float = 0.8
    repair_iterations: int = 6
    clearance: float = 0.010
    head_model: str = "patches"
    head_voxel: float = 0.012
    head_sphere_radius: float = 0.005
    coverage_min: float = 0.95

    def __post_init__(self) -> None:
        positive = (
            "waypoint_step",
            "normal_r0",
            "normal_dr",
            "normal_rmax",
            "bisect_eps",
            "L",
            "max_step",
            "max_rot_step",
            "max_joint_step",
            "qd_scale",
            "qdd_max",
            "tcp_speed",
            "tcp_rot_speed",
            "head_voxel",
            "head_sphere_radius",
        )
        for name in positive:
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise PlanningError(f"PlanConfig.{name}={v} must be > 0")
        for name in ("keepout_margin", "standoff", "press_depth", "hop_height", "clearance"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise PlanningError(f"PlanConfig.{name}={v} must be >= 0")
        if not (0.0 <= self.overlap < 1.0):
            raise PlanningError(f"PlanConfig.overlap={self.overlap} must be in [0, 1)")
        if not (0.0 < self.coverage_min <= 1.0):
            raise PlanningError(f"PlanConfig.coverage_min={self.coverage_min} not in (0, 1]")
        if self.normal_k < 3:
            raise PlanningError(f"PlanConfig.normal_k={self.normal_k} must be >= 3")
        if not (0.0 < self.max_tilt < math.pi / 2):
            raise PlanningError(f"PlanConfig.max_tilt={self.max_tilt} rad not in (0, pi/2)")
        if self.tilt_steps < 1 or self.tilt_dirs < 1:
            raise PlanningError(
                f"PlanConfig.tilt_steps={self.tilt_steps}, tilt_dirs={self.tilt_dirs}: >= 1"
            )
        if self.z_samples < 1:
            raise PlanningError(f"PlanConfig.z_samples={self.z_samples} must be >= 1")
        if self.head_model not in ("patches", "spheres"):
            raise PlanningError(f"PlanConfig.head_model={self.head_model!r}: patches or spheres")
        if self.qd_scale > 1.0:
            raise PlanningError(f"PlanConfig.qd_scale={self.qd_scale} must be <= 1")

    @property
    def line_spacing(self) -> float:
        """Raster line spacing (m): brush diameter times (1 - overlap)."""
        return 2.0 * self.tool.brush_radius * (1.0 - self.overlap)

    def to_json(self) -> dict[str, Any]:
        """The parameters as a JSON-ready dict (tool included)."""
        d = asdict(self)
        d["tool"] = asdict(self.tool)
        return d
