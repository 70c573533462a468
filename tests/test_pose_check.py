"""``robot.transforms.check_pose``: the one 4x4 pose validation shared by io.capture and
robot.kinematics (review item 10); each reason is named, in the caller's error type."""

from __future__ import annotations

import numpy as np
import pytest

from facewash.robot.kinematics import MalformedPoseError, ik_tool
from facewash.robot.transforms import check_pose, make_pose


class _Err(ValueError):
    pass


@pytest.mark.parametrize(
    "X, reason",
    [
        ("abc", "not a numeric 4x4"),
        (np.eye(3), "got shape (3, 3)"),
        (np.full((4, 4), np.nan), "non-finite"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "not a proper rotation"),
        (np.diag([1.0, 2.0, 1.0, 1.0]), "not a proper rotation"),
        (np.vstack([np.eye(4)[:3], [0.0, 0.0, 1.0, 1.0]]), "last row"),
    ],
)
def test_check_pose_names_the_field_and_the_reason(X, reason: str) -> None:
    with pytest.raises(_Err, match="T_base_flange") as ei:
        check_pose(X, "T_base_flange", error=_Err)
    assert reason in str(ei.value)


def test_check_pose_accepts_a_rigid_transform_within_tol() -> None:
    X = make_pose(p=np.array([0.1, 0.2, 0.3]))
    X[0, 1] = 1e-7
    out = check_pose(X.tolist(), "X", tol=1e-6)
    assert out.dtype == float and out.shape == (4, 4) and np.allclose(out, X)
    with pytest.raises(ValueError, match="proper rotation"):
        check_pose(X, "X", tol=1e-8)


def test_callers_raise_their_own_error_types() -> None:
    with pytest.raises(MalformedPoseError, match="X_ET: not a rigid transform"):
        ik_tool(np.eye(4), np.diag([1.0, 1.0, -1.0, 1.0]))
