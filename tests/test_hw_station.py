"""The station's "hardware" scenario wires RM65Driver (talking to the arm simulator on
127.0.0.1) with the same exported ports as the simulated arm."""

from __future__ import annotations

import numpy as np
from hw_rules import arm_sim_rules, far_head_cloud  # noqa: F401
from pydrake.systems.analysis import Simulator

from facewash.hardware.arm_sim import ArmSimConfig, ArmSimServer
from facewash.hardware.client import RM65Client
from facewash.robot.kinematics import fk_flange
from facewash.systems.rm65_driver import RM65Driver
from facewash.systems.station import build_station

Q_B = np.deg2rad([10.0, -25.0, 95.0, 5.0, 65.0, -10.0])


def test_hardware_station_reports_the_arm_state() -> None:
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_B)) as sim, RM65Client(*sim.address) as cl:
        station = build_station("hardware", client=cl)
        d = station.diagram
        assert isinstance(station.arm, RM65Driver)
        assert d.HasInputPort("q_commanded")
        for name in ("q_measured", "X_BE_measured"):
            assert d.HasOutputPort(name)
        simulator = Simulator(d)
        ctx = simulator.get_mutable_context()
        d.GetInputPort("q_commanded").FixValue(ctx, Q_B)
        simulator.Initialize()  # the driver's initialisation event reads the arm
        q = d.GetOutputPort("q_measured").Eval(ctx)
        X = d.GetOutputPort("X_BE_measured").Eval(ctx)
        assert np.max(np.abs(q - Q_B)) < 1e-5
        assert np.linalg.norm(X.translation() - fk_flange(Q_B)[:3, 3]) < 1e-5
        assert sim.commands("get_current_arm_state")
