"""Hand-eye re-estimation (perception/handeye.py): poorly observed directions stay at the
reported hand-eye, and on a simulated capture that used to misplace the model (seed 7, head
yaw -10 deg, 45 frames: cloud RMS 2.8 mm, hand-eye translation off by 4.1 mm with the
unweighted solve) the placement is within bounds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from facewash.perception.handeye import solve_robot_world_hand_eye
from facewash.robot.transforms import invert, make_pose, rotation_angle


def _rot(axis, angle):
    return Rotation.from_rotvec(np.asarray(axis, float) * angle).as_matrix()


def _single_axis_arc(n=25, tilt=0.0):
    """Flange poses turning about one base axis (z through a head centre; with ``tilt`` rad
    also about x, up and down along the path), the true hand-eye, the model frame, and
    camera poses in it (exactly consistent)."""
    X_EC_true = make_pose(
        _rot([0.3, -0.5, 0.8] / np.linalg.norm([0.3, -0.5, 0.8]), 0.3), [0.02, -0.07, 0.05]
    )
    X_BW = make_pose(_rot([1, 0, 0], 0.2), [0.4, 0.1, 0.3])
    p_center = np.array([0.45, 0.0, 0.35])
    X_BE0 = make_pose(_rot([0, 1, 0], np.pi / 2), p_center + [-0.3, 0.0, 0.0])
    X_BE = []
    for k, th in enumerate(np.linspace(-0.6, 0.6, n)):
        R = make_pose(_rot([0, 0, 1], th) @ _rot([1, 0, 0], tilt * np.sin(3.0 * k / n * np.pi)))
        C = make_pose(p=p_center) @ R @ make_pose(p=-p_center)
        X_BE.append(C @ X_BE0)
    X_WC = [invert(X_BW) @ X @ X_EC_true for X in X_BE]
    axis_E = X_BE0[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # the arc's axis in {E}
    return X_BE, X_WC, X_EC_true, axis_E


def test_unobservable_translation_stays_at_prior_observable_is_corrected():
    X_BE, X_WC, X_EC_true, axis_E = _single_axis_arc()
    d_true = np.array([0.0015, -0.001, 0.0012])  # reported hand-eye translation error (m)
    X_EC0 = X_EC_true @ make_pose(p=d_true)
    he = solve_robot_world_hand_eye(X_BE, X_WC, X_EC0, np.eye(4))
    assert he.ok
    err = (invert(X_EC_true) @ he.X_EC)[:3, 3]  # in {C}
    a_C = X_EC_true[:3, :3].T @ axis_E  # arc axis in {C}
    along, along0 = err @ a_C, d_true @ a_C
    # the component along the arc's axis cannot be seen: it stays (nearly) where reported
    assert abs(along - along0) < 0.2e-3
    # the motion is explained to well within sigma_frame (0.5 mm) and the hand-eye error
    # shrinks (the perpendicular part is seen up to its coupling with the also unseen
    # rotation about the axis, which the prior holds)
    assert he.rms_translation < 0.25e-3
    assert np.linalg.norm(err) < 0.8 * np.linalg.norm(d_true)
    # and the posterior says so: the weakest direction keeps (about) the prior's 2 mm
    assert he.std_translation[-1] == pytest.approx(0.002, rel=0.1)
    assert he.std_translation[0] < 0.7 * 0.002


def test_two_axis_motion_corrects_everything():
    X_BE, X_WC, X_EC_true, _ = _single_axis_arc(tilt=0.35)
    X_EC0 = X_EC_true @ make_pose(_rot([0, 1, 0], np.radians(0.4)), [0.0015, -0.001, 0.0012])
    # frames counted as independent (exact data): every direction is corrected
    he = solve_robot_world_hand_eye(X_BE, X_WC, X_EC0, np.eye(4), n_independent=len(X_BE))
    D = invert(X_EC_true) @ he.X_EC
    assert np.linalg.norm(D[:3, 3]) < 0.1e-3
    assert rotation_angle(D[:3, :3]) < np.radians(0.02)
    assert he.std_translation[-1] < 0.001  # all directions observed (prior sigma 2 mm)
    # the default (drift fully correlated: one effective observation) corrects less, but in
    # the right direction
    he1 = solve_robot_world_hand_eye(X_BE, X_WC, X_EC0, np.eye(4))
    D1 = invert(X_EC_true) @ he1.X_EC
    assert np.linalg.norm(D1[:3, 3]) < 0.7 * np.linalg.norm((invert(X_EC_true) @ X_EC0)[:3, 3])
    assert rotation_angle(D1[:3, :3]) < np.radians(0.2)


def test_small_rotation_spread_is_reported_unobservable():
    X_BE, X_WC, X_EC_true, _ = _single_axis_arc()
    X_BE = [X_BE[12], X_BE[12] @ make_pose(p=[0.001, 0, 0]), X_BE[13]]
    X_WC = [X_WC[12], X_WC[12], X_WC[13]]
    he = solve_robot_world_hand_eye(X_BE, X_WC, X_EC_true, np.eye(4))
    assert not he.ok
    np.testing.assert_array_equal(he.X_EC, X_EC_true)


def test_bad_arguments_raise():
    X_BE, X_WC, X_EC_true, _ = _single_axis_arc()
    with pytest.raises(ValueError, match="n_independent"):
        solve_robot_world_hand_eye(X_BE, X_WC, X_EC_true, np.eye(4), n_independent=0.5)
    with pytest.raises(ValueError, match="sigma"):
        solve_robot_world_hand_eye(X_BE, X_WC, X_EC_true, np.eye(4), sigma_frame=0.0)
    with pytest.raises(ValueError, match=">= 3"):
        solve_robot_world_hand_eye(X_BE[:2], X_WC[:2], X_EC_true, np.eye(4))


@pytest.fixture(scope="module")
def failing_capture(tmp_path_factory):
    from facewash.models.cell_config import head_pose
    from facewash.sim.simulate import SimConfig, simulate_capture

    out = tmp_path_factory.mktemp("handeye") / "cap"
    cfg = SimConfig(X_BH=head_pose(yaw=np.radians(-10.0)), seed=7, n_frames=45)
    return simulate_capture(out, cfg, progress=False)


def test_placement_on_previously_failing_capture(failing_capture):
    from facewash.io.capture import load_capture, load_truth
    from facewash.perception.config import ReconConfig
    from facewash.perception.evaluate import evaluate
    from facewash.perception.pipeline import reconstruct

    truth = load_truth(failing_capture)
    recon = reconstruct(load_capture(failing_capture), ReconConfig())
    ev = evaluate(recon, truth)
    # measured 0.61 mm cloud RMS / 1.76 mm landmark median (old solve: 2.80 / 4.70 mm)
    assert ev["cloud"]["rms"] < 1.2e-3
    assert ev["landmarks"]["median"] < 2.6e-3
    X_EC_true = np.array(truth.raw["T_flange_camera_true"], float)
    X_EC_rep = (
        np.array(truth.raw["T_flange_camera_reported"], float)
        if ("T_flange_camera_reported" in truth.raw)
        else load_capture(failing_capture).X_EC
    )
    D = invert(X_EC_true) @ np.array(recon.info["X_EC_estimated"])
    D0 = invert(X_EC_true) @ X_EC_rep
    # the re-estimated hand-eye is not worse than the reported one (measured 0.90 vs 1.50 mm;
    # old solve 4.06 mm)
    assert np.linalg.norm(D[:3, 3]) < np.linalg.norm(D0[:3, 3]) + 0.2e-3
    assert rotation_angle(D[:3, :3]) < np.radians(0.4)
    info = recon.info["handeye"]
    assert info["ok"] and len(info["std_translation"]) == 3
