"""The simulated cell as a Drake Diagram: RM65-6F + device + eye-in-hand D435 + head.

The arm is driven kinematically: a joint-position signal (6, rad) enters
``MultibodyPositionToGeometryPose`` which poses the plant's geometry in ``SceneGraph``; an
``RgbdSensor`` rendered by ``RenderEngineVtk`` sits on the camera's optical frame {C}
(``camera_optical`` = body frame of the ``d435`` body of :mod:`facewash.models.cell`), giving
colour and depth from the same camera (depth aligned to colour by construction).

Pixel convention: facewash intrinsics are OpenCV/RealSense (pixel centres at integers). Drake's
``CameraInfo`` measures the principal point from the image corner (pixel centres at
half-integers), so :func:`camera_info` passes ``cx + 0.5, cy + 0.5`` (checked by
``tests/test_sim_cell.py``, which projects a known point and finds it in the image).

Only Drake's own systems are used here; the thin facewash LeafSystems (the simulated arm, the
station with its scenario switch) live in ``facewash/systems`` and plug in through the
``arm`` hook of :func:`add_sim_cell`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, InputPort, OutputPort
from pydrake.systems.primitives import TrajectorySource
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.systems.sensors import CameraInfo, RgbdSensor
from pydrake.trajectories import PiecewisePolynomial

from facewash.io.capture import CameraIntrinsics
from facewash.models.cell import Cell, add_cell
from facewash.models.cell_config import CellConfig

__all__ = [
    "ArmFactory",
    "RENDERER_NAME",
    "SimCameraConfig",
    "SimCell",
    "camera_info",
    "render_cameras",
    "add_sim_cell",
    "build_trajectory_diagram",
    "color_from_port",
    "depth_from_port",
]

RENDERER_NAME = "facewash_vtk"


@dataclass(frozen=True)
class SimCameraConfig:
    """Rendering settings of the simulated D435 colour(+aligned depth) camera.

    ``near``/``far``: clipping planes (m); ``depth_min``/``depth_max``: the valid depth range
    (m; outside it the ideal depth is 0 = no data, like the D435's MinZ); ``background``: clear
    colour RGB in [0, 1].
    """

    near: float = 0.05
    far: float = 3.0
    depth_min: float = 0.11
    depth_max: float = 2.5
    background: tuple[float, float, float] = (0.32, 0.33, 0.35)

    def __post_init__(self) -> None:
        if not (0 < self.near < self.depth_min < self.depth_max <= self.far):
            raise ValueError(
                "SimCameraConfig: need 0 < near < depth_min < depth_max <= far, got "
                f"{self.near}, {self.depth_min}, {self.depth_max}, {self.far}"
            )


def camera_info(intrinsics: CameraIntrinsics) -> CameraInfo:
    """Drake ``CameraInfo`` reproducing the OpenCV-convention ``intrinsics`` (cx, cy + 0.5)."""
    k = intrinsics
    if any(d != 0.0 for d in k.distortion):
        raise ValueError("camera_info: the renderer is a pinhole; distortion must be zero")
    return CameraInfo(k.width, k.height, k.fx, k.fy, k.cx + 0.5, k.cy + 0.5)


def render_cameras(
    intrinsics: CameraIntrinsics, cam: SimCameraConfig | None = None
) -> tuple[ColorRenderCamera, DepthRenderCamera]:
    """Colour and depth render cameras sharing one core (same pose, same intrinsics)."""
    cam = cam or SimCameraConfig()
    core = RenderCameraCore(
        RENDERER_NAME, camera_info(intrinsics), ClippingRange(cam.near, cam.far), RigidTransform()
    )
    return ColorRenderCamera(core, False), DepthRenderCamera(
        core, DepthRange(cam.depth_min, cam.depth_max)
    )


@dataclass
class SimCell:
    """Handles into the simulated cell inside a ``DiagramBuilder``.

    ``q_input``: the joint-position input (6, rad) that poses the geometry (after the ``arm``
    hook if one was given); ``sensor``: the ``RgbdSensor`` on {C}.
    """

    plant: MultibodyPlant
    scene_graph: SceneGraph
    cell: Cell
    to_pose: MultibodyPositionToGeometryPose
    sensor: RgbdSensor | None
    q_input: InputPort
    arm: object | None = None


# An arm hook: ``arm(builder, cell) -> (system, q_commanded input, q_measured output)``.
ArmFactory = Callable[[DiagramBuilder, Cell], tuple[object, InputPort, OutputPort]]


def add_sim_cell(
    builder: DiagramBuilder,
    cell_config: CellConfig,
    intrinsics: CameraIntrinsics,
    cam: SimCameraConfig | None = None,
    arm: ArmFactory | None = None,
    with_camera: bool = True,
) -> SimCell:
    """Add plant + SceneGraph (with a VTK renderer) + position-to-pose + RgbdSensor.

    Without ``arm`` the joint positions go straight into ``MultibodyPositionToGeometryPose``;
    with it, ``arm(builder, cell)`` adds the arm system and its ``q_measured`` output poses the
    geometry, while ``SimCell.q_input`` is its ``q_commanded`` input. ``with_camera=False``
    leaves out the renderer and the sensor (``SimCell.sensor`` is then None).
    """
    cam = cam or SimCameraConfig()
    # The plant is the model only, not a subsystem: its geometry is posed by
    # MultibodyPositionToGeometryPose, so the diagram has no (meaningless) arm dynamics and a
    # Simulator can advance it (e.g. at wall-clock rate with the hardware driver).
    # MultibodyPositionToGeometryPose keeps the plant alive.
    plant = MultibodyPlant(0.0)
    plant.set_name("plant")
    scene_graph = builder.AddSystem(SceneGraph())
    scene_graph.set_name("scene_graph")
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    cell = add_cell(builder, cell_config, plant=plant, scene_graph=scene_graph)
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant))
    to_pose.set_name("position_to_pose")
    builder.Connect(
        to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id())
    )
    sensor = None
    if with_camera:
        params = RenderEngineVtkParams()
        params.default_clear_color = np.asarray(cam.background, dtype=float)
        scene_graph.AddRenderer(RENDERER_NAME, MakeRenderEngineVtk(params))
        color_cam, depth_cam = render_cameras(intrinsics, cam)
        parent = plant.GetBodyFrameIdOrThrow(cell.camera_body.index())
        sensor = builder.AddSystem(RgbdSensor(parent, RigidTransform(), color_cam, depth_cam))
        sensor.set_name("d435")
        builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    arm_system = None
    if arm is None:
        q_input = to_pose.get_input_port()
    else:
        arm_system, q_input, q_out = arm(builder, cell)
        builder.Connect(q_out, to_pose.get_input_port())
    return SimCell(plant, scene_graph, cell, to_pose, sensor, q_input, arm_system)


def build_trajectory_diagram(
    cell_config: CellConfig,
    intrinsics: CameraIntrinsics,
    q_traj: PiecewisePolynomial,
    cam: SimCameraConfig | None = None,
    arm: ArmFactory | None = None,
) -> tuple[Diagram, SimCell]:
    """A diagram ``TrajectorySource(q_traj) -> [arm] -> position-to-pose -> SceneGraph`` with
    the RgbdSensor; exported outputs ``color_image``, ``depth_image_32f`` (m) and ``X_BC``
    (the sensor pose, {C} in {B}). ``q_traj``: joint trajectory (6 rows, rad) over time (s)."""
    if q_traj.rows() != 6 or q_traj.cols() != 1:
        raise ValueError(f"q_traj must be a 6x1 trajectory, got {q_traj.rows()}x{q_traj.cols()}")
    builder = DiagramBuilder()
    sc = add_sim_cell(builder, cell_config, intrinsics, cam, arm)
    src = builder.AddSystem(TrajectorySource(q_traj))
    src.set_name("q_trajectory")
    builder.Connect(src.get_output_port(), sc.q_input)
    builder.ExportOutput(sc.sensor.color_image_output_port(), "color_image")
    builder.ExportOutput(sc.sensor.depth_image_32F_output_port(), "depth_image_32f")
    builder.ExportOutput(sc.sensor.body_pose_in_world_output_port(), "X_BC")
    if sc.arm is not None:
        for name in ("q_measured", "X_BE_measured"):
            if sc.arm.HasOutputPort(name):
                builder.ExportOutput(sc.arm.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("facewash_sim_cell")
    return diagram, sc


def color_from_port(port: OutputPort, context: Context) -> np.ndarray:
    """RGB (H,W,3) uint8 copy of an ``ImageRgba8U`` output port value."""
    img = port.Eval(context)
    return np.array(img.data[:, :, :3], dtype=np.uint8, copy=True)


def depth_from_port(port: OutputPort, context: Context) -> np.ndarray:
    """Depth (H,W) float32 metres of an ``ImageDepth32F`` port; NaN where there is no data."""
    d = np.array(port.Eval(context).data[:, :, 0], dtype=np.float32, copy=True)
    d[~np.isfinite(d) | (d <= 0)] = np.nan
    return d
