"""RM65Driver LeafSystem in a real Drake diagram, streaming to the arm simulator (127.0.0.1)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hw_rules import arm_sim_rules, far_head_cloud  # noqa: F401
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from facewash.hardware.arm_sim import ArmSimConfig, ArmSimServer
from facewash.hardware.client import RM65Client
from facewash.hardware.protocol import CommandValidationError
from facewash.robot.kinematics import fk_flange
from facewash.systems.rm65_driver import RM65Driver

Q_A = np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])


def diagram(client: RM65Client, times, qs, state_poll=None):
    b = DiagramBuilder()
    src = b.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, qs.T)))
    drv = b.AddSystem(RM65Driver(client, period=0.01, state_poll=state_poll))
    log = b.AddSystem(VectorLogSink(6))
    b.Connect(src.get_output_port(), drv.GetInputPort("q_commanded"))
    b.Connect(drv.GetOutputPort("q_measured"), log.get_input_port())
    d = b.Build()
    return d, drv, log


@pytest.mark.parametrize("state_poll", [None, 0.02])
def test_driver_streams_command_and_reports_measured_state(state_poll) -> None:
    times = np.array([0.0, 0.4])
    qs = np.stack([Q_A, Q_A + np.array([0.1, -0.05, 0.08, 0.1, -0.1, 0.2])])
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_A)) as sim, RM65Client(*sim.address) as cl:
        d, drv, log = diagram(cl, times, qs, state_poll)
        simulator = Simulator(d)
        simulator.set_target_realtime_rate(1.0)
        simulator.Initialize()
        simulator.AdvanceTo(0.5)
        ctx = drv.GetMyContextFromRoot(simulator.get_context())
        q_meas = drv.GetOutputPort("q_measured").Eval(ctx)
        X = drv.GetOutputPort("X_BE_measured").Eval(ctx)
        time.sleep(0.05)  # let the last frame arrive before counting
        n_sent = len(sim.commands("movej_canfd"))
        n_state = len(sim.commands("get_current_arm_state"))
        q_sim = sim.q
        drv.close()
    if state_poll is not None:  # ~0.5 s / 20 ms polls, not one per 10 ms tick
        assert n_state < n_sent * 0.8
    assert n_sent == drv.frames_sent >= 45
    assert np.max(np.abs(q_sim - qs[-1])) < 1e-4
    assert np.max(np.abs(q_meas - qs[-1])) < 1e-3
    X_fk = fk_flange(q_meas)
    assert np.linalg.norm(X.translation() - X_fk[:3, 3]) < 1e-4
    assert np.allclose(X.rotation().matrix(), X_fk[:3, :3], atol=3e-3)
    data = log.FindLog(simulator.get_context()).data()
    # measured joints move monotonically from the start towards the target on joint 6
    assert data[5, 0] == pytest.approx(Q_A[5], abs=1e-4) and data[5, -1] > data[5, 0] + 0.19


def test_driver_refuses_a_jump_and_stops_the_arm() -> None:
    times = np.array([0.0, 0.05])
    qs = np.stack([Q_A + 0.3, Q_A + 0.3])  # 17 deg away from where the arm is
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_A)) as sim, RM65Client(*sim.address) as cl:
        d, drv, _ = diagram(cl, times, qs)
        simulator = Simulator(d)
        with pytest.raises(CommandValidationError, match="deg per frame"):
            simulator.Initialize()
            simulator.AdvanceTo(0.1)
        assert sim.commands("set_arm_stop") and not sim.commands("movej_canfd")
        assert np.allclose(sim.q, Q_A)
