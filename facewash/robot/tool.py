"""The end cleaning device (housing + round soft brush) and the D435 mount on the flange.

Frames (see ``shared/spec/formats.md``): flange {E}; tool TCP {T} at the centre of the brush
face, z perpendicular to the face pointing from the brush into the skin, which is the flange
z axis here (the device is straight); camera {C} is the D435 colour optical frame
(x right, y down, z forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from facewash.robot.transforms import make_pose

# Uniform compression (m) of the whole brush face that gives ``BRUSH_REFERENCE_FORCE`` (N):
# the calibration of the default bristle stiffness (issue 13).
BRUSH_REFERENCE_COMPRESSION = 0.002
BRUSH_REFERENCE_FORCE = 1.0


class ToolConfigError(ValueError):
    """A tool parameter is out of range (the message names the ``ToolConfig`` field)."""


@dataclass(frozen=True)
class ToolConfig:
    """Geometry of the cleaning device, metres, in the flange frame {E}, and its brush.

    The device is a cylinder housing on the flange axis, followed by the brush. The brush
    face (the TCP) is ``tool_length`` from the flange face along +z_E.

    Geometry:
        brush_radius [0.020 m]: radius of the round brush face (the 40 mm brush of the cell).
        brush_length [0.030 m]: free bristle length, brush base to brush face.
        tool_length [0.120 m]: flange face to brush face; housing_radius [0.032 m].
    Bristles (the contact model of :mod:`facewash.contact`; each bristle a linear spring
    along the brush axis, the face a bed of them):
        bristle_stiffness [3.98e5 N/m^3]: normal force per unit face area per metre of
            compression (Pa/m). No measured value exists for the real brush yet; the default
            is chosen so that a uniform 2 mm compression of the whole 20 mm-radius face gives
            1.0 N: ``1 N / (pi * 0.020^2 m^2 * 0.002 m)`` (issue 13). Measure it by pressing
            the brush on a scale with the arm's force sensor and replace it.
        bristle_max_deflection [0.004 m]: the largest compression any bristle may take (the
            plans keep every bristle within it; the model stays linear beyond, which
            over-estimates the force there: conservative). 4 mm, 13% of the 30 mm bristles,
            is issue 13's default limit; the real brush's buckling onset is not measured.
    Press (what a gentle plan aims for, N; issue 13's defaults):
        force_target [1.0 N]: the normal force a contact sample aims for.
        force_min [0.3 N], force_max [2.5 N]: the band every contact sample must stay in
            (below 0.3 N the bristles barely clean and the RM65's 6-axis sensor, 1-4 N
            accuracy at 200 N full scale, cannot tell it from noise; 2.5 N is the comfort
            limit the issue sets for a face).
    """

    brush_radius: float = 0.020
    brush_length: float = 0.030  # bristle length, brush base to brush face
    tool_length: float = 0.120  # flange face to brush face
    housing_radius: float = 0.032
    bristle_stiffness: float = BRUSH_REFERENCE_FORCE / (
        math.pi * 0.020**2 * BRUSH_REFERENCE_COMPRESSION
    )
    bristle_max_deflection: float = 0.004
    force_target: float = 1.0
    force_min: float = 0.3
    force_max: float = 2.5

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ToolConfigError(f"ToolConfig.{name}={v!r} must be a finite number")
        if not (0 < self.brush_radius < 0.1):
            raise ToolConfigError(f"ToolConfig.brush_radius={self.brush_radius} m out of (0, 0.1)")
        if not (0 < self.brush_length < self.tool_length):
            raise ToolConfigError(
                f"ToolConfig.brush_length={self.brush_length} m must be in (0, tool_length)"
            )
        if not (0.02 < self.tool_length < 0.5):
            raise ToolConfigError(f"ToolConfig.tool_length={self.tool_length} m out of (0.02, 0.5)")
        if not self.bristle_stiffness > 0:
            raise ToolConfigError(
                f"ToolConfig.bristle_stiffness={self.bristle_stiffness} N/m^3 must be > 0"
            )
        if not (0 < self.bristle_max_deflection <= self.brush_length):
            raise ToolConfigError(
                f"ToolConfig.bristle_max_deflection={self.bristle_max_deflection} m must be "
                "in (0, brush_length]"
            )
        if not (0 <= self.force_min <= self.force_max):
            raise ToolConfigError(
                f"ToolConfig.force_min={self.force_min} N, force_max={self.force_max} N: the "
                "band needs 0 <= force_min <= force_max"
            )
        if not (self.force_min <= self.force_target <= self.force_max):
            raise ToolConfigError(
                f"ToolConfig.force_target={self.force_target} N must lie in the band "
                f"[force_min, force_max] = [{self.force_min}, {self.force_max}] N"
            )

    @property
    def brush_area(self) -> float:
        """Area (m^2) of the round brush face."""
        return math.pi * self.brush_radius**2

    @property
    def housing_length(self) -> float:
        """Length (m) of the housing from the flange face to the brush base."""
        return self.tool_length - self.brush_length

    def X_ET(self) -> np.ndarray:
        """Pose of the TCP {T} in the flange frame {E} (4x4)."""
        return make_pose(p=[0.0, 0.0, self.tool_length])


def default_X_EC() -> np.ndarray:
    """Nominal hand-eye transform: the D435 colour optical frame in the flange frame.

    The camera sits on the side of the device housing, 75 mm off the tool axis along +x_E
    and 45 mm out from the flange face, looking along the tool axis (z_C = z_E). The brush
    is then ~43 deg off the camera axis, outside the 640x480 colour field of view.
    """
    return make_pose(p=[0.075, 0.0, 0.045])


@dataclass(frozen=True)
class CameraMount:
    """Where the D435 sits on the device: ``X_EC`` (4x4, m) and its body size (m)."""

    X_EC: np.ndarray = field(default_factory=default_X_EC)
    body_size: tuple[float, float, float] = (0.090, 0.025, 0.025)  # D435 case, x y z
