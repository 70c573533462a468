"""``build_station``: the cleaning cell as one Drake Diagram with a scenario switch.

Manipulation-station style: the same exported ports whether the arm is simulated or real.

- input ``q_commanded`` (6, rad);
- outputs ``q_measured`` (6, rad), ``X_BE_measured`` (AbstractValue ``RigidTransform``, {E} in
  {B}); the plant's geometry is posed from ``q_measured`` (so collision queries and
  visualisation follow the measured arm);
- ``scenario="sim"`` adds :class:`~facewash.systems.sim_arm.SimArm` and the simulated D435
  (``RgbdSensor`` on the camera optical frame, RenderEngineVtk), exporting ``color_image``
  (ImageRgba8U), ``depth_image_32f`` (ImageDepth32F, m, aligned to colour) and ``X_BC``
  (sensor pose, AbstractValue ``RigidTransform``);
- ``scenario="hardware"`` adds :class:`~facewash.systems.rm65_driver.RM65Driver` on the given
  client (wall-clock: run with ``Simulator.set_target_realtime_rate(1.0)``) and, if given, the
  real camera system (e.g. :class:`~facewash.systems.realsense_camera.RealSenseCamera`, live
  or a recording), whose ``color_image`` / ``depth_image_32f`` are exported under the same
  names as the simulated camera's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, InputPort, OutputPort

from facewash.io.capture import CameraIntrinsics, d435_color_640x480
from facewash.models.cell import Cell
from facewash.models.cell_config import CellConfig
from facewash.sim.cell_sim import SimCameraConfig, SimCell, add_sim_cell
from facewash.systems.sim_arm import SimArm

__all__ = ["SCENARIOS", "StationError", "Station", "build_station", "sim_arm_factory"]

SCENARIOS = ("sim", "hardware")


class StationError(ValueError):
    """Bad station arguments (names the argument)."""


@dataclass
class Station:
    """The built station diagram and handles into it (``sim_cell`` only in ``"sim"``,
    ``camera`` the real camera system in ``"hardware"`` if one was given)."""

    diagram: Diagram
    scenario: str
    cell: Cell
    arm: object
    sim_cell: SimCell | None = None
    camera: object | None = None


def sim_arm_factory(builder: DiagramBuilder, cell: Cell) -> tuple[SimArm, InputPort, OutputPort]:
    """Arm hook for :func:`facewash.sim.cell_sim.add_sim_cell` (and ``simulate_capture``):
    adds a :class:`SimArm`; returns (system, q_commanded input, q_measured output)."""
    arm = builder.AddSystem(SimArm())
    arm.set_name("sim_arm")
    return arm, arm.GetInputPort("q_commanded"), arm.GetOutputPort("q_measured")


def _hardware_arm_factory(client, period: float, X_ET, state_poll):
    def factory(builder: DiagramBuilder, cell: Cell):
        from facewash.systems.rm65_driver import RM65Driver

        arm = builder.AddSystem(RM65Driver(client, period=period, X_ET=X_ET, state_poll=state_poll))
        arm.set_name("rm65_driver")
        return arm, arm.GetInputPort("q_commanded"), arm.GetOutputPort("q_measured")

    return factory


def _add_hardware_camera(builder: DiagramBuilder, camera) -> None:
    """Add the real camera system and export its images under the simulated camera's names."""
    for name in ("color_image", "depth_image_32f"):
        if not camera.HasOutputPort(name):
            raise StationError(f"build_station: camera system has no output port '{name}'")
    builder.AddSystem(camera)
    for name in ("color_image", "depth_image_32f"):
        builder.ExportOutput(camera.GetOutputPort(name), name)


def build_station(
    scenario: str = "sim",
    cell_config: CellConfig | None = None,
    intrinsics: CameraIntrinsics | None = None,
    camera: SimCameraConfig | None = None,
    client: Any = None,
    period: float = 0.01,
    X_ET: np.ndarray | None = None,
    state_poll: float | None = None,
    hw_camera: Any = None,
) -> Station:
    """Build the station diagram for ``scenario`` ("sim" or "hardware").

    ``cell_config``: the cell (default :class:`CellConfig`); ``intrinsics``/``camera``: the
    simulated camera ("sim" only; default D435 640x480); ``client``: a connected
    ``RM65Client`` ("hardware" only), ``period`` its streaming period (s), ``X_ET`` the tool
    frame active on the controller (4x4 or None), ``state_poll`` the driver's background
    state-poll period (s, None = read every tick); call ``station.arm.close()`` when done;
    ``hw_camera``: the real camera LeafSystem ("hardware" only, optional).
    """
    if scenario not in SCENARIOS:
        raise StationError(f"build_station: scenario must be one of {SCENARIOS}, got {scenario!r}")
    cell_config = cell_config or CellConfig()
    builder = DiagramBuilder()
    if scenario == "sim":
        if client is not None or hw_camera is not None:
            raise StationError(
                "build_station: 'client' and 'hw_camera' are only for scenario='hardware'"
            )
        sc = add_sim_cell(
            builder, cell_config, intrinsics or d435_color_640x480(), camera, arm=sim_arm_factory
        )
        builder.ExportOutput(sc.sensor.color_image_output_port(), "color_image")
        builder.ExportOutput(sc.sensor.depth_image_32F_output_port(), "depth_image_32f")
        builder.ExportOutput(sc.sensor.body_pose_in_world_output_port(), "X_BC")
    else:
        if client is None:
            raise StationError("build_station: scenario='hardware' needs a connected 'client'")
        sc = add_sim_cell(
            builder,
            cell_config,
            intrinsics or d435_color_640x480(),
            camera,
            arm=_hardware_arm_factory(client, period, X_ET, state_poll),
            with_camera=False,
        )
        if hw_camera is not None:
            _add_hardware_camera(builder, hw_camera)
    builder.ExportInput(sc.q_input, "q_commanded")
    builder.ExportOutput(sc.arm.GetOutputPort("q_measured"), "q_measured")
    builder.ExportOutput(sc.arm.GetOutputPort("X_BE_measured"), "X_BE_measured")
    diagram = builder.Build()
    diagram.set_name(f"facewash_station_{scenario}")
    return Station(
        diagram=diagram,
        scenario=scenario,
        cell=sc.cell,
        arm=sc.arm,
        sim_cell=sc if scenario == "sim" else None,
        camera=hw_camera,
    )
