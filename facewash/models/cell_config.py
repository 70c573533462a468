"""Configuration of the cleaning cell: arm + device + camera + head at a pose.

The same ``CellConfig`` is used by planning (collision queries), simulation (rendering) and
hardware (the driver replaces the simulated plant). Frames: base {B} (the arm's base_link, the
world of every plan), head {H}: origin at the centre of the head (MediaPipe canonical-model
origin), x to the person's left, y up, z out of the face (towards the nose).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from facewash.robot.tool import CameraMount, ToolConfig
from facewash.robot.transforms import make_pose


def head_pose(
    x: float = 0.52, y: float = 0.0, z: float = 0.37, yaw: float = 0.0, pitch: float = 0.0
) -> np.ndarray:
    """``X_BH`` of a head whose centre is at (x, y, z) in {B} (m), facing the arm (-x_B).

    ``yaw`` (rad) turns the head about the vertical (positive: towards the person's left),
    ``pitch`` (rad) nods it (positive: face looks down).
    """
    # Facing the arm: z_H = -x_B, y_H = +z_B, x_H = y_H x z_H = -y_B.
    R0 = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    R_yaw = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])  # about y_H (up)
    R_pitch = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])  # about x_H
    return make_pose(R0 @ R_yaw @ R_pitch, [x, y, z])


def default_X_BH() -> np.ndarray:
    """Default head pose: head centre 0.52 m out, 0.37 m up; face surface ~0.46 m from the base
    axis, inside the reachable band of ``shared/reference/cell_geometry.md``.

    Surround acquisition (``facewash.sim.acquisition.plan_surround_path``, camera 0.34 m from
    the face, anchors +-38 deg): upright views at this pose. Scanned envelope (x 0.46/0.52/0.58,
    y +-0.08, z 0.32/0.42, yaw 0/+-20 deg, pitch 0/10 deg; 54 of 108 poses plannable): x 0.46
    12/12 at yaw 0 and 8/12 at yaw +-20; x 0.52 10/12 at yaw 0, 6-7/12 at +-20; x 0.58 almost
    never (the side views are out of reach). Turned heads may get rolled views or smaller side
    yaws (32/26 deg)."""
    return head_pose()


@dataclass
class CellConfig:
    """Everything that defines the cell. Lengths in metres, poses 4x4 in {B} or {E}."""

    tool: ToolConfig = field(default_factory=ToolConfig)
    camera: CameraMount = field(default_factory=CameraMount)
    X_BH: np.ndarray = field(default_factory=default_X_BH)
    # Head geometry: an OBJ in {H} (the simulated head, or a mesh made from the fused cloud);
    # None gives an ellipsoid stand-in (semi-axes ``head_ellipsoid`` along x_H, y_H, z_H).
    head_mesh: Path | None = None
    head_ellipsoid: tuple[float, float, float] = (0.075, 0.11, 0.10)
    # Optional texture for rendering the head mesh (PNG).
    head_texture: Path | None = None
