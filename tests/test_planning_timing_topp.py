"""Time-optimal timing (facewash.planning.topp): Drake's TOPP-RA on the smooth path, then the
discrete checks the verification makes, on real RM65 kinematics (FK with the plan's tool)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from facewash.planning.config import PlanConfig
from facewash.planning.timing import finite_differences, time_parameterize
from facewash.planning.topp import (
    sample_jerk,
    smooth_profile,
    speed_limited_durations,
    stop_samples,
    time_optimal,
)
from facewash.robot.kinematics import fk_flange_batch
from facewash.robot.rm65 import QD_MAX

CFG = PlanConfig()
QD = QD_MAX * CFG.timing.qd_scale
Q0 = np.array([0.0, 0.4, 1.2, 0.0, 1.0, 0.3])


def _poses(Q: np.ndarray) -> np.ndarray:
    return fk_flange_batch(Q) @ CFG.tool.X_ET()


def _u_turn(n: int = 400, step: float = math.radians(0.5)) -> np.ndarray:
    """Joints along a line, a half circle and back (a raster U-turn in joint space)."""
    d1 = np.array([1.0, 0.3, -0.2, 0.1, 0.2, -0.4])
    d1 /= np.linalg.norm(d1)
    d2 = np.array([0.2, -1.0, 0.1, 0.3, -0.1, 0.0])
    d2 -= (d2 @ d1) * d1
    d2 /= np.linalg.norm(d2)
    r = 0.05
    leg = np.arange(n // 3) * step
    arc = np.linspace(0, math.pi, int(math.pi * r / step))[1:]
    a = Q0 + leg[:, None] * d1
    c = a[-1] + r * d2
    b = c[None] + r * (np.sin(arc)[:, None] * d1 - np.cos(arc)[:, None] * d2)
    back = b[-1] - leg[1:, None] * d1
    return np.vstack([a, b, back])


def _check(tp, jerk_max: float, max_dt: float = 0.05) -> None:
    dt = np.diff(tp.t)
    assert np.all(dt > 0)
    assert dt.max() <= max_dt + 1e-12
    v, a = finite_differences(tp.t, tp.Q)
    assert np.max(np.abs(v) / QD) <= 1 + 1e-9
    assert np.max(np.abs(a)) <= CFG.timing.qdd_max * (1 + 1e-9)
    assert np.max(np.abs(sample_jerk(tp.t, tp.Q))) <= jerk_max * (1 + 1e-9)
    dp = np.linalg.norm(np.diff(tp.X_BT[:, :3, 3], axis=0), axis=1)
    assert np.max(dp / dt) <= CFG.timing.tcp_speed * (1 + 1e-9)
    np.testing.assert_allclose(tp.X_BT, _poses(tp.Q), atol=1e-12)


def _timed(Q, contact, jerk_max=1000.0):
    tm = CFG.timing
    return time_optimal(
        Q, _poses(Q), contact, CFG.tool, QD, tm.qdd_max, tm.tcp_speed, tm.tcp_rot_speed, jerk_max
    )


@pytest.mark.parametrize("jerk_max", [1e9, 1000.0, 300.0])
def test_a_u_turn_on_the_skin_is_timed_without_a_stop_and_keeps_every_bound(jerk_max):
    Q = _u_turn()
    tp = _timed(Q, np.ones(len(Q), bool), jerk_max)
    _check(tp, jerk_max)
    assert list(tp.stops) == [0, len(tp.t) - 1]  # no stop in the turn
    v, _ = finite_differences(tp.t, tp.Q)
    speed = np.linalg.norm(v, axis=1)
    mid = slice(len(speed) // 4, 3 * len(speed) // 4)  # the half circle and around it
    assert speed[mid].min() > 0.2 * speed.max()


def test_it_is_as_fast_as_the_discrete_passes_on_a_smooth_path_and_near_the_bound():
    # (On a smooth, evenly sampled path the discrete passes are near-optimal too; they crawl
    # at the kinks of real plans: bench/session.py compares both on those.)
    Q = _u_turn()
    X = _poses(Q)
    tm = CFG.timing
    old = time_parameterize(Q, X, QD, tm.qdd_max, tm.tcp_speed, tm.tcp_rot_speed)
    tp = _timed(Q, np.ones(len(Q), bool))
    bound = speed_limited_durations(Q, X, QD, tm.tcp_speed, tm.tcp_rot_speed).sum()
    assert bound <= tp.t[-1] <= 1.3 * bound
    assert tp.t[-1] < 1.03 * old[-1]


def test_it_is_within_two_percent_of_drake_toppra_on_the_spline_of_the_same_path():
    from pydrake.multibody.optimization import Toppra
    from pydrake.trajectories import PiecewisePolynomial

    from facewash.models.cell import build_cell
    from facewash.models.cell_config import CellConfig

    Q = _u_turn()
    tp = _timed(Q, np.ones(len(Q), bool), jerk_max=1e9)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))])
    path = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(s, Q.T, False)
    cd = build_cell(CellConfig(tool=CFG.tool))
    top = Toppra(path, cd.cell.plant, s)
    top.AddJointVelocityLimit(-QD, QD)
    a = np.full(6, CFG.timing.qdd_max)
    top.AddJointAccelerationLimit(-a, a)
    top.AddFrameTranslationalSpeedLimit(cd.cell.tool_frame, CFG.timing.tcp_speed)
    ref = top.SolvePathParameterization().end_time()
    assert abs(tp.t[-1] - ref) <= 0.02 * ref


def test_touch_down_and_lift_off_are_stops_and_long_intervals_are_split():
    Q = _u_turn()
    contact = np.zeros(len(Q), bool)
    contact[60:200] = True
    tp = _timed(Q, contact)
    _check(tp, 1000.0)
    stops = stop_samples(Q, contact, QD, math.radians(45))
    assert {59, 199} <= set(stops.tolist())
    # The executed rows: every input row once, in order, plus rows on chords of the intervals
    # next to the stops (where the arm starts from rest).
    own = tp.source[tp.source >= 0]
    np.testing.assert_array_equal(own, np.arange(len(Q)))
    assert np.any(tp.inserted)
    for i in np.flatnonzero(tp.inserted):
        lo = np.flatnonzero(~tp.inserted[:i])[-1]
        hi = i + np.flatnonzero(~tp.inserted[i:])[0]
        w = np.linalg.norm(tp.Q[i] - tp.Q[lo]) / np.linalg.norm(tp.Q[hi] - tp.Q[lo])
        np.testing.assert_allclose(tp.Q[i], tp.Q[lo] + w * (tp.Q[hi] - tp.Q[lo]), atol=1e-12)
    v, _ = finite_differences(tp.t, tp.Q)
    for r in tp.stops[1:-1]:  # at rest: the intervals on both sides are slow
        assert np.linalg.norm(v[r - 1]) < 0.1 and np.linalg.norm(v[r]) < 0.1


def test_smooth_profile_stays_below_and_flattens_the_switch():
    s = np.linspace(0.0, 1.0, 501)
    x = np.minimum(2 * 5 * s, 2 * 5 * (1 - s))  # bang-bang: sdot^2 a tent
    x = np.minimum(x, 2.0)
    y = smooth_profile(s, x, 0.05)
    assert np.all(y <= x + 1e-15)
    assert y[0] == 0 and y[-1] == 0
    curv = np.abs(np.diff(y, 2)) / (s[1] - s[0]) ** 2
    curv_x = np.abs(np.diff(x, 2)) / (s[1] - s[0]) ** 2
    assert curv[50:-50].max() < 0.2 * curv_x[50:-50].max()
