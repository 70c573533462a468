"""The end cleaning device (housing + round soft brush) and the D435 mount on the flange.

Frames (see ``shared/spec/formats.md``): flange {E}; tool TCP {T} at the centre of the brush
face, z perpendicular to the face pointing from the brush into the skin, which is the flange
z axis here (the device is straight); camera {C} is the D435 colour optical frame
(x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from facewash.robot.transforms import make_pose


@dataclass(frozen=True)
class ToolConfig:
    """Geometry of the cleaning device, metres, in the flange frame {E}.

    The device is a cylinder housing on the flange axis, followed by the brush. The brush
    face (the TCP) is ``tool_length`` from the flange face along +z_E.
    """

    brush_radius: float = 0.020
    brush_length: float = 0.030  # bristle length, brush base to brush face
    tool_length: float = 0.120  # flange face to brush face
    housing_radius: float = 0.032

    def __post_init__(self) -> None:
        if not (0 < self.brush_radius < 0.1):
            raise ValueError(f"ToolConfig.brush_radius={self.brush_radius} m out of (0, 0.1)")
        if not (0 < self.brush_length < self.tool_length):
            raise ValueError("ToolConfig.brush_length must be in (0, tool_length)")
        if not (0.02 < self.tool_length < 0.5):
            raise ValueError(f"ToolConfig.tool_length={self.tool_length} m out of (0.02, 0.5)")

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
