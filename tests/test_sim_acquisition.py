"""Surround acquisition planning: anchors, one configuration, continuity, speed, clearance."""

from __future__ import annotations

import numpy as np
import pytest

from facewash.models.cell_config import CellConfig, head_pose
from facewash.robot.kinematics import config_flags, fk_flange
from facewash.robot.rm65 import Q_LOWER, Q_UPPER, QD_MAX
from facewash.robot.transforms import invert, rotation_angle, transform_points
from facewash.sim.acquisition import (
    AcquisitionConfig,
    AcquisitionError,
    head_clearance,
    plan_anchor_poses,
    plan_surround_path,
)

X_BH = head_pose()
CFG = AcquisitionConfig(n_frames=45)


@pytest.fixture(scope="module")
def path():
    return plan_surround_path(X_BH, CellConfig(X_BH=X_BH), CFG)


def test_anchor_poses_look_at_the_face_from_left_front_right():
    A = plan_anchor_poses(X_BH, config=CFG)
    t_B = transform_points(X_BH, np.array([CFG.target_H]))[0]
    for X_BC in A.values():
        d = t_B - X_BC[:3, 3]
        assert np.linalg.norm(d) == pytest.approx(CFG.distance, abs=1e-9)
        assert X_BC[:3, 2] @ d / np.linalg.norm(d) == pytest.approx(1.0, abs=1e-9)
        # Image up (-y_C) is the head's up, projected: the face is upright at roll 0.
        assert -X_BC[:3, 1] @ X_BH[:3, 1] > 0.9
    # In the head frame: left anchor on the person's left (+x_H), right on -x_H, front centred
    # and above (looking down ~20 deg).
    p_H = {n: transform_points(invert(X_BH), X[None, :3, 3])[0] for n, X in A.items()}
    assert p_H["left"][0] > 0.15 and p_H["right"][0] < -0.15 and abs(p_H["front"][0]) < 1e-9
    down = np.degrees(np.arcsin((p_H["front"][1] - CFG.target_H[1]) / CFG.distance))
    assert down == pytest.approx(20.0, abs=1e-6)


def test_path_has_one_configuration_and_is_continuous_within_limits(path):
    assert path.Q.shape == (45, 6) and path.times.shape == (45,)
    flags = {config_flags(q) for q in path.knot_Q}
    assert flags == {path.ik_config}
    assert np.all(path.knot_Q >= Q_LOWER) and np.all(path.knot_Q <= Q_UPPER)
    assert np.max(np.abs(np.diff(path.knot_Q, axis=0))) <= CFG.max_joint_step
    # Constant joint-space speed between start/stop ramps, at most speed_fraction of the
    # limits (joint 1, the swing near the front shoulder singularity, sets the pace).
    qd = np.abs(np.diff(path.knot_Q, axis=0)) / np.diff(path.knot_times)[:, None]
    scaled = np.max(qd / QD_MAX, axis=1)
    assert np.max(scaled) <= CFG.speed_fraction + 1e-9
    cruise = (path.knot_times[:-1] > CFG.ramp_time) & (
        path.knot_times[1:] < path.duration - CFG.ramp_time
    )
    assert cruise.sum() > 0.6 * len(scaled)
    assert np.ptp(scaled[cruise]) < 1e-6  # constant while cruising
    assert scaled[0] < 0.5 * scaled[cruise][0] and scaled[-1] < 0.5 * scaled[cruise][0]
    assert np.all(np.diff(path.times) > 0) and path.times[0] == 0.0
    print(
        f"duration {path.duration:.2f} s, joint-1 swing {np.ptp(path.Q[:, 0]):.2f} rad, "
        f"peak speed / limit {np.round(path.peak_speed / QD_MAX, 2)}"
    )


def test_anchor_frames_sit_at_the_anchor_poses(path):
    A = plan_anchor_poses(X_BH, config=CFG)
    X_EC = CellConfig().camera.X_EC
    for name, i in path.anchor_index.items():
        X_BC = fk_flange(path.Q[i]) @ X_EC
        np.testing.assert_allclose(X_BC, path.X_BC[i], atol=1e-9)
        assert np.linalg.norm(X_BC[:3, 3] - A[name][:3, 3]) < 1e-6
        # The anchor may be rolled about the optical axis only.
        R = A[name][:3, :3].T @ X_BC[:3, :3]
        assert np.allclose(R[:, 2], [0, 0, 1], atol=1e-6)
        assert rotation_angle(R) == pytest.approx(abs(path.rolls[name]), abs=1e-6)
    assert path.anchor_index["left"] == 0 and path.anchor_index["right"] == 44


def test_path_keeps_clear_of_the_head(path):
    c = head_clearance(CellConfig(X_BH=X_BH), path.Q[::4])
    print(f"min link-to-head clearance {c.min():.3f} m")
    assert c.min() >= CFG.min_clearance
    assert path.min_clearance >= CFG.min_clearance


def test_unreachable_head_is_a_clear_error():
    far = head_pose(1.3, 0.0, 0.37)
    with pytest.raises(AcquisitionError, match="no reachable"):
        plan_surround_path(far, CellConfig(X_BH=far), AcquisitionConfig(max_attempts=3))
    with pytest.raises(ValueError, match="n_path_samples"):
        AcquisitionConfig(n_path_samples=100)


def test_a_turned_head_falls_back_to_a_smaller_side_yaw():
    X = head_pose(0.52, 0.0, 0.37, np.deg2rad(20.0))
    p = plan_surround_path(X, CellConfig(X_BH=X), AcquisitionConfig(n_frames=9))
    print(f"turned head: side yaw {np.rad2deg(p.side_yaw):.0f} deg, config {p.ik_config}")
    assert p.side_yaw < AcquisitionConfig().side_yaw
    assert {config_flags(q) for q in p.knot_Q} == {p.ik_config}
