"""Small helpers for 4x4 homogeneous poses (numpy), in Drake's monogram notation.

``X_AB`` is the pose of frame B in frame A (a 4x4 array, metres); ``p_AQ`` a point Q in A;
``R_AB`` a 3x3 rotation. ``X_AC = X_AB @ X_BC``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "make_pose",
    "invert",
    "is_rigid",
    "check_pose",
    "rotation_angle",
    "pose_distance",
    "quat_wxyz",
    "from_quat_wxyz",
    "rpy_zyx",
    "from_rpy_zyx",
    "transform_points",
    "look_at",
]


def make_pose(R: np.ndarray | None = None, p: np.ndarray | None = None) -> np.ndarray:
    """Return the 4x4 pose with rotation ``R`` (3x3, default identity) and translation ``p`` (m)."""
    X = np.eye(4)
    if R is not None:
        X[:3, :3] = R
    if p is not None:
        X[:3, 3] = p
    return X


def invert(X_AB: np.ndarray) -> np.ndarray:
    """Return ``X_BA`` for a rigid ``X_AB``."""
    R = X_AB[:3, :3]
    X = np.eye(4)
    X[:3, :3] = R.T
    X[:3, 3] = -R.T @ X_AB[:3, 3]
    return X


def is_rigid(X: np.ndarray, tol: float = 1e-6) -> bool:
    """True if ``X`` is a 4x4 rigid transform: orthonormal R with det +1, last row 0 0 0 1."""
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        return False
    R = X[:3, :3]
    return (
        np.allclose(R.T @ R, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1.0) < tol
        and np.allclose(X[3], [0, 0, 0, 1], atol=tol)
    )


def check_pose(
    X: object, name: str, tol: float = 1e-6, error: type[ValueError] = ValueError
) -> np.ndarray:
    """``X`` as a float (4, 4) rigid transform, or raise ``error`` (a ValueError subclass) whose
    message names ``name`` (a file/field/frame) and the precise reason: not numeric, wrong
    shape, non-finite entries, rotation block not orthonormal with det +1, last row not
    0 0 0 1 (each within ``tol``). The one 4x4 pose validation of io and robot."""
    try:
        A = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: not a numeric 4x4 matrix ({exc})") from None
    if A.shape != (4, 4):
        raise error(f"{name}: must be a 4x4 matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise error(f"{name}: pose has non-finite entries")
    R = A[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if err > tol or abs(det - 1.0) > tol:
        raise error(
            f"{name}: not a rigid transform: rotation block is not a proper rotation "
            f"(|R^T R - I| = {err:.2e}, det = {det:.6f}; orthonormal with det +1 required)"
        )
    if np.abs(A[3] - (0.0, 0.0, 0.0, 1.0)).max() > tol:
        raise error(
            f"{name}: not a rigid transform: last row is {A[3].tolist()}, expected [0, 0, 0, 1]"
        )
    return A


def rotation_angle(R_AB: np.ndarray) -> float:
    """Geodesic angle (rad) of a rotation matrix: the norm of its SO(3) log."""
    # atan2(|sin|, cos) stays accurate near 0 and pi, where arccos of the trace does not.
    c = (np.trace(R_AB) - 1.0) / 2.0
    w = np.array([R_AB[2, 1] - R_AB[1, 2], R_AB[0, 2] - R_AB[2, 0], R_AB[1, 0] - R_AB[0, 1]])
    return float(np.arctan2(0.5 * np.linalg.norm(w), c))


def pose_distance(X_A: np.ndarray, X_B: np.ndarray, L: float = 0.1) -> float:
    """SE(3) generalised distance sqrt(|dp|^2 + (L*dtheta)^2) (m); L is a length (m)."""
    dp = X_B[:3, 3] - X_A[:3, 3]
    dth = rotation_angle(X_A[:3, :3].T @ X_B[:3, :3])
    return float(np.sqrt(dp @ dp + (L * dth) ** 2))


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, with w >= 0."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def from_quat_wxyz(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion given as (w, x, y, z)."""
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def rpy_zyx(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) with R = Rz(yaw) Ry(pitch) Rx(roll): the RM65 controller's Euler."""
    yaw, pitch, roll = Rotation.from_matrix(R).as_euler("ZYX")
    return np.array([roll, pitch, yaw])


def from_rpy_zyx(rpy: np.ndarray) -> np.ndarray:
    """Rotation matrix R = Rz(rpy[2]) Ry(rpy[1]) Rx(rpy[0])."""
    return Rotation.from_euler("ZYX", [rpy[2], rpy[1], rpy[0]]).as_matrix()


def transform_points(X_AB: np.ndarray, p_BQ: np.ndarray) -> np.ndarray:
    """Map points (N,3) given in B into A."""
    p = np.asarray(p_BQ, dtype=float)
    return p @ X_AB[:3, :3].T + X_AB[:3, 3]


def look_at(p_AC: np.ndarray, p_AT: np.ndarray, up_A: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Pose X_AC of an optical frame (x right, y down, z forward) at ``p_AC`` looking at ``p_AT``.

    ``up_A`` is the direction that should appear "up" (-y) in the image.
    """
    z = np.asarray(p_AT, float) - np.asarray(p_AC, float)
    z /= np.linalg.norm(z)
    up = np.asarray(up_A, float)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to the up vector")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(np.column_stack([x, y, z]), p_AC)
