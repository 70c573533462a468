"""Pose helpers: inverses, rigidity checks, Euler/quaternion conventions, look-at frames."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from facewash.robot import transforms as tf


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(3)


def random_pose(rng: np.random.Generator) -> np.ndarray:
    return tf.make_pose(
        Rotation.random(random_state=rng.integers(1 << 31)).as_matrix(), rng.normal(size=3)
    )


def test_invert_and_rigid(rng: np.random.Generator) -> None:
    for _ in range(50):
        X = random_pose(rng)
        assert tf.is_rigid(X)
        np.testing.assert_allclose(X @ tf.invert(X), np.eye(4), atol=1e-12)
    bad = np.eye(4)
    bad[0, 0] = -1.0  # a reflection: orthonormal but det -1
    assert not tf.is_rigid(bad)
    assert not tf.is_rigid(np.eye(3))


def test_rpy_zyx_matches_controller_convention(rng: np.random.Generator) -> None:
    # R = Rz(yaw) Ry(pitch) Rx(roll), as the RM65 reports Euler angles.
    roll, pitch, yaw = 0.3, -0.7, 2.1
    Rx = Rotation.from_rotvec([roll, 0, 0]).as_matrix()
    Ry = Rotation.from_rotvec([0, pitch, 0]).as_matrix()
    Rz = Rotation.from_rotvec([0, 0, yaw]).as_matrix()
    R = Rz @ Ry @ Rx
    np.testing.assert_allclose(tf.rpy_zyx(R), [roll, pitch, yaw], atol=1e-12)
    np.testing.assert_allclose(tf.from_rpy_zyx([roll, pitch, yaw]), R, atol=1e-12)


def test_quaternion_round_trip(rng: np.random.Generator) -> None:
    for _ in range(50):
        R = random_pose(rng)[:3, :3]
        q = tf.quat_wxyz(R)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        np.testing.assert_allclose(tf.from_quat_wxyz(q), R, atol=1e-12)


def test_pose_distance_and_angle() -> None:
    A = np.eye(4)
    B = tf.make_pose(Rotation.from_rotvec([0, 0, 0.5]).as_matrix(), [0.003, 0.004, 0])
    assert tf.rotation_angle(B[:3, :3]) == pytest.approx(0.5)
    assert tf.pose_distance(A, B, L=0.1) == pytest.approx(np.hypot(0.005, 0.05))


def test_look_at_is_optical_frame() -> None:
    X = tf.look_at([0, 0, 0], [1, 0, 0], up_A=[0, 0, 1])
    np.testing.assert_allclose(X[:3, 2], [1, 0, 0], atol=1e-12)  # z forward
    np.testing.assert_allclose(X[:3, 1], [0, 0, -1], atol=1e-12)  # y down
    assert tf.is_rigid(X)
    with pytest.raises(ValueError):
        tf.look_at([0, 0, 0], [0, 0, 1], up_A=[0, 0, 1])


def test_rotation_angle_is_accurate_for_tiny_and_large_angles() -> None:
    for angle in (1e-12, 1e-9, 1e-6, 0.3, np.pi - 1e-6):
        R = Rotation.from_rotvec(angle * np.array([0.6, -0.8, 0.0])).as_matrix()
        assert tf.rotation_angle(R) == pytest.approx(angle, rel=1e-6)
