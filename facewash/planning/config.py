"""Configuration of the planning stage (``PlanConfig``, nested by section) and its error type.

Every length is in metres, every angle in radians, every time in seconds. Frames: the arm base
{B} is the world of every plan; the tool TCP {T} has z pointing from the brush into the skin.

``PlanConfig`` holds one frozen dataclass per section (``waypoints``, ``normals``, ``attitude``,
``interpolation``, ``timing``, ``collision``, ``verify``) and the ``tool``. Each section checks
its own fields; a bad value raises :class:`PlanningError` naming ``section.field``. Files and
command lines reach it through :mod:`facewash.config` (YAML, strict: unknown keys refused).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from facewash.robot.tool import ToolConfig

__all__ = [
    "PlanningError",
    "PlanConfig",
    "WaypointConfig",
    "NormalConfig",
    "AttitudeConfig",
    "InterpolationConfig",
    "TimingConfig",
    "CollisionConfig",
    "VerifyConfig",
    "METHODS",
    "FLAT_NAMES",
]

METHODS: tuple[str, ...] = ("ours", "paper")


class PlanningError(ValueError):
    """Planning input is malformed (names the region, file or field)."""


def _check(section: str, obj: Any, positive: tuple[str, ...] = (), non_negative=()) -> None:
    """Raise :class:`PlanningError` for the first field of ``obj`` out of its range."""
    for name in positive:
        v = getattr(obj, name)
        if not (np.isfinite(v) and v > 0):
            raise PlanningError(f"PlanConfig.{section}.{name}={v} must be > 0")
    for name in non_negative:
        v = getattr(obj, name)
        if not (np.isfinite(v) and v >= 0):
            raise PlanningError(f"PlanConfig.{section}.{name}={v} must be >= 0")


@dataclass(frozen=True)
class WaypointConfig:
    """Coverage raster on the region surface (``ours``)."""

    # share of the brush diameter that neighbouring raster lines overlap (line spacing is
    # 2 * brush_radius * (1 - overlap)), in [0, 1)
    overlap: float = 0.25
    # spacing of waypoints along a raster line (m)
    step: float = 0.005
    # minimum distance from the brush edge to a keep-out zone (eyes, nostrils, mouth opening);
    # measured in the region's PCA plane, which can only under-estimate it (m)
    keepout_margin: float = 0.008
    # raster pieces shorter than this become a single waypoint (m)
    min_line_length: float = 0.004

    def __post_init__(self) -> None:
        _check("waypoints", self, ("step",), ("keepout_margin", "min_line_length"))
        if not (0.0 <= self.overlap < 1.0):
            raise PlanningError(f"PlanConfig.waypoints.overlap={self.overlap} must be in [0, 1)")


@dataclass(frozen=True)
class NormalConfig:
    """Surface normals: a growing spherical neighbourhood + PCA."""

    # points the neighbourhood must hold (>= 3)
    k: int = 30
    # first radius of the neighbourhood (m)
    r0: float = 0.006
    # radius increment (m)
    dr: float = 0.001
    # largest radius (m)
    rmax: float = 0.03
    # sigma of the Gaussian smoothing of waypoint normals along a raster piece (m, 0 = off)
    smoothing: float = 0.003

    def __post_init__(self) -> None:
        _check("normals", self, ("r0", "dr", "rmax"), ("smoothing",))
        if self.k < 3:
            raise PlanningError(f"PlanConfig.normals.k={self.k} must be >= 3")


@dataclass(frozen=True)
class AttitudeConfig:
    """Tool attitude per waypoint: Slerp bisection, free brush rotation, tilt cone, ladder DP.

    When no anchor view's attitude reaches a waypoint (or a repair knot) at all, tilted
    attitudes on cones of ``tilt_steps`` angles up to ``max_tilt`` between the brush axis and
    the inward normal, ``tilt_dirs`` directions each, are tried (smallest tilt first) as the
    initial attitude, then bisected towards the ideal as usual (the soft round brush still
    contacts the skin tilted this far). Waypoints an anchor attitude reaches keep the plain
    bisection from it (its tilt is not capped: see ``waypoint_tilt_max`` in the metrics); a
    region whose plan is invalid is re-planned with those anchor attitudes first turned to
    within ``max_tilt`` of the normal, and the better plan is kept."""

    # tolerance on the Slerp weight between the initial (anchor view) and the ideal
    # (normal-aligned) attitude
    bisect_eps: float = 0.01
    # samples of the free rotation about the brush axis (ours only)
    z_samples: int = 24
    # largest tilt between brush axis and inward normal on the tilt cones, in (0, pi/2) (rad)
    max_tilt: float = math.radians(40.0)
    # cone angles up to max_tilt (smallest first)
    tilt_steps: int = 8
    # directions on each cone
    tilt_dirs: int = 12
    # waypoint rungs keep |q5| and |q3| at least this far from 0 (rad)
    singularity_margin: float = math.radians(10.0)
    # waypoint rungs stay this far inside the joint limits (rad)
    limit_margin: float = math.radians(3.0)
    # largest joint change between consecutive waypoints the ladder DP takes unpenalised (rad)
    dp_max_jump: float = math.radians(10.0)
    # DP cost per radian of rotation about the brush axis (rad of joint motion per rad)
    dp_rot_weight: float = 0.1

    def __post_init__(self) -> None:
        _check("attitude", self, ("bisect_eps",), ("singularity_margin", "limit_margin"))
        if not (0.0 < self.max_tilt < math.pi / 2):
            raise PlanningError(
                f"PlanConfig.attitude.max_tilt={self.max_tilt} rad not in (0, pi/2)"
            )
        for name in ("tilt_steps", "tilt_dirs", "z_samples"):
            if getattr(self, name) < 1:
                raise PlanningError(f"PlanConfig.attitude.{name}={getattr(self, name)}: >= 1")


@dataclass(frozen=True)
class InterpolationConfig:
    """SE(3) arc-length splines between knots, approach, press and hops."""

    # characteristic length of the SE(3) distance sqrt(|dp|^2 + (L dtheta)^2) (m)
    L: float = 0.1
    # largest TCP translation between samples (m)
    max_step: float = 0.0012
    # largest TCP rotation between samples (rad)
    max_rot_step: float = math.radians(0.5)
    # approach / retreat distance along the tool axis (m)
    standoff: float = 0.030
    # the TCP goes this far below the surface along the inward normal (m)
    press_depth: float = 0.001
    # lift-off between raster pieces separated by a keep-out zone (m)
    hop_height: float = 0.030

    def __post_init__(self) -> None:
        _check(
            "interpolation",
            self,
            ("L", "max_step", "max_rot_step"),
            ("standoff", "press_depth", "hop_height"),
        )


@dataclass(frozen=True)
class TimingConfig:
    """Joint trajectory and its time parameterisation."""

    # largest change of any joint between samples (rad)
    max_joint_step: float = math.radians(1.0)
    # share of the RM65 joint speed limits used, in (0, 1]
    qd_scale: float = 0.5
    # joint acceleration bound (rad/s^2; the vendor publishes none, the JSON API caps 52)
    qdd_max: float = 5.0
    # TCP speed limit near the face (m/s)
    tcp_speed: float = 0.050
    # TCP angular speed limit (rad/s)
    tcp_rot_speed: float = 0.8

    def __post_init__(self) -> None:
        _check("timing", self, ("max_joint_step", "qd_scale", "qdd_max", "tcp_speed"))
        _check("timing", self, ("tcp_rot_speed",))
        if self.qd_scale > 1.0:
            raise PlanningError(f"PlanConfig.timing.qd_scale={self.qd_scale} must be <= 1")


@dataclass(frozen=True)
class CollisionConfig:
    """Link-to-head clearance and the head model it is measured against. Either head model
    gives lower bounds of the clearance to the fused cloud's surface (see
    :mod:`facewash.planning.clearance.checker`)."""

    # least distance of any arm link, the camera or the housing to the head (m; the brush may
    # touch)
    clearance: float = 0.010
    # "patches" = overlapping convex pieces of head_voxel cells of the fused cloud (thickened
    # by 1 mm); "spheres" = spheres of head_sphere_radius on a head_voxel grid (use 0.005 m)
    head_model: str = "patches"
    # cell edge of the head pieces (m)
    head_voxel: float = 0.012
    # sphere radius of the "spheres" head model (m)
    head_sphere_radius: float = 0.005

    def __post_init__(self) -> None:
        _check("collision", self, ("head_voxel", "head_sphere_radius"), ("clearance",))
        if self.head_model not in ("patches", "spheres"):
            raise PlanningError(
                f"PlanConfig.collision.head_model={self.head_model!r}: patches or spheres"
            )


@dataclass(frozen=True)
class VerifyConfig:
    """Repair of failing samples and what makes a region valid."""

    # passes of the per-sample repair loop (ours only)
    repair_iterations: int = 6
    # share of the region's cleanable points (outside the keep-out margin) within the brush
    # radius of the contact path needed for a valid region, in (0, 1]
    coverage_min: float = 0.95

    def __post_init__(self) -> None:
        if not (0.0 < self.coverage_min <= 1.0):
            raise PlanningError(f"PlanConfig.verify.coverage_min={self.coverage_min} not in (0, 1]")
        if self.repair_iterations < 0:
            raise PlanningError(
                f"PlanConfig.verify.repair_iterations={self.repair_iterations} must be >= 0"
            )


@dataclass(frozen=True)
class PlanConfig:
    """Parameters of the cleaning-trajectory planner, one section per step (see each class)."""

    # the brush device: radius, lengths, housing (facewash.robot.tool)
    tool: ToolConfig = field(default_factory=ToolConfig)
    # coverage raster
    waypoints: WaypointConfig = field(default_factory=WaypointConfig)
    # surface normals
    normals: NormalConfig = field(default_factory=NormalConfig)
    # tool attitudes
    attitude: AttitudeConfig = field(default_factory=AttitudeConfig)
    # SE(3) interpolation, approach, press, hops
    interpolation: InterpolationConfig = field(default_factory=InterpolationConfig)
    # joint steps and speed limits
    timing: TimingConfig = field(default_factory=TimingConfig)
    # link-to-head clearance
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    # repair and validity
    verify: VerifyConfig = field(default_factory=VerifyConfig)

    @property
    def line_spacing(self) -> float:
        """Raster line spacing (m): brush diameter times (1 - overlap)."""
        return 2.0 * self.tool.brush_radius * (1.0 - self.waypoints.overlap)

    def to_json(self) -> dict[str, Any]:
        """The parameters as a JSON-ready dict, nested by section (tool included)."""
        return asdict(self)

    def flat_parameters(self) -> dict[str, Any]:
        """plan.json ``parameters``: every field under the flat name it had before the
        sections (:data:`FLAT_NAMES`; a public contract: names are never renamed), plus
        ``tool``. The nested form is plan.json ``config.planning``."""
        out: dict[str, Any] = {"tool": asdict(self.tool)}
        for name, (section, f) in FLAT_NAMES.items():
            out[name] = getattr(getattr(self, section), f)
        return out

    def with_flat(self, **values: Any) -> PlanConfig:
        """A copy with fields given by their flat names (``clearance=0.012``)."""
        by_section: dict[str, dict[str, Any]] = {}
        for name, v in values.items():
            if name not in FLAT_NAMES:
                raise PlanningError(f"PlanConfig: unknown parameter {name!r}")
            section, f = FLAT_NAMES[name]
            by_section.setdefault(section, {})[f] = v
        return replace(
            self, **{sec: replace(getattr(self, sec), **kw) for sec, kw in by_section.items()}
        )


# plan.json ``parameters`` names (flat, as before the sections) -> (section, field)
FLAT_NAMES: dict[str, tuple[str, str]] = {
    "overlap": ("waypoints", "overlap"),
    "waypoint_step": ("waypoints", "step"),
    "keepout_margin": ("waypoints", "keepout_margin"),
    "min_line_length": ("waypoints", "min_line_length"),
    "normal_k": ("normals", "k"),
    "normal_r0": ("normals", "r0"),
    "normal_dr": ("normals", "dr"),
    "normal_rmax": ("normals", "rmax"),
    "normal_smoothing": ("normals", "smoothing"),
    "bisect_eps": ("attitude", "bisect_eps"),
    "z_samples": ("attitude", "z_samples"),
    "max_tilt": ("attitude", "max_tilt"),
    "tilt_steps": ("attitude", "tilt_steps"),
    "tilt_dirs": ("attitude", "tilt_dirs"),
    "singularity_margin": ("attitude", "singularity_margin"),
    "limit_margin": ("attitude", "limit_margin"),
    "dp_max_jump": ("attitude", "dp_max_jump"),
    "dp_rot_weight": ("attitude", "dp_rot_weight"),
    "L": ("interpolation", "L"),
    "max_step": ("interpolation", "max_step"),
    "max_rot_step": ("interpolation", "max_rot_step"),
    "standoff": ("interpolation", "standoff"),
    "press_depth": ("interpolation", "press_depth"),
    "hop_height": ("interpolation", "hop_height"),
    "max_joint_step": ("timing", "max_joint_step"),
    "qd_scale": ("timing", "qd_scale"),
    "qdd_max": ("timing", "qdd_max"),
    "tcp_speed": ("timing", "tcp_speed"),
    "tcp_rot_speed": ("timing", "tcp_rot_speed"),
    "repair_iterations": ("verify", "repair_iterations"),
    "clearance": ("collision", "clearance"),
    "head_model": ("collision", "head_model"),
    "head_voxel": ("collision", "head_voxel"),
    "head_sphere_radius": ("collision", "head_sphere_radius"),
    "coverage_min": ("verify", "coverage_min"),
}
