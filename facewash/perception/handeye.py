"""Joint re-estimation of the hand-eye transform and the model placement in {B}.

After registration every valid frame i has a camera pose ``X_WC_i`` in the model frame {W}
(ICP) and a reported flange pose ``X_BE_i``. Both must satisfy ``X_BW X_WC_i = X_BE_i X_EC``
(the robot-world/hand-eye equation AX = YB). Solving it for the constant ``X_BW`` and
``X_EC`` by nonlinear least squares removes the capture's hand-eye error from the fused cloud,
which a single anchor pose cannot do. Metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from facewash.robot.transforms import invert, make_pose, rotation_angle

__all__ = ["HandEyeResult", "solve_robot_world_hand_eye", "rotation_spread"]


@dataclass
class HandEyeResult:
    """``X_BW`` model frame in base, ``X_EC`` camera in flange, residual RMS (m, rad)."""

    X_BW: np.ndarray
    X_EC: np.ndarray
    rms_translation: float
    rms_rotation: float
    ok: bool


def _exp(v: np.ndarray) -> np.ndarray:
    return make_pose(Rotation.from_rotvec(v[:3]).as_matrix(), v[3:])


def rotation_spread(Xs: list[np.ndarray]) -> float:
    """Largest rotation angle (rad) between any pose's rotation and the first one."""
    return max(rotation_angle(Xs[0][:3, :3].T @ X[:3, :3]) for X in Xs)


def solve_robot_world_hand_eye(
    X_BE: list[np.ndarray],
    X_WC: list[np.ndarray],
    X_EC0: np.ndarray,
    X_BW0: np.ndarray,
    length: float = 0.3,
    min_spread: float = np.radians(10.0),
    sigma_frame: float = 0.0005,
    sigma_prior: tuple[float, float] = (0.003, np.radians(1.0)),
) -> HandEyeResult:
    """Solve ``X_BW X_WC_i = X_BE_i X_EC`` for ``X_BW`` and ``X_EC`` starting from the given
    initial guesses. ``length`` (m) weighs rotation residuals against translation ones (a
    point ``length`` in front of the camera); ``sigma_frame`` (m) is the per-frame residual
    scale and ``sigma_prior`` (m, rad) the a-priori uncertainty of ``X_EC0``: directions the
    motion cannot observe (e.g. translation along the axis of a single-axis arc) stay at
    the prior instead of drifting. Returns ``ok=False`` (and the initial guesses)
    when the camera rotations span less than ``min_spread`` rad (unobservable)."""
    if len(X_BE) != len(X_WC) or len(X_BE) < 3:
        raise ValueError("solve_robot_world_hand_eye: need >= 3 paired poses")
    if rotation_spread(X_WC) < min_spread:
        return HandEyeResult(X_BW0.copy(), X_EC0.copy(), np.nan, np.nan, False)
    A = [invert(x) for x in X_BE]

    def residual(v: np.ndarray) -> np.ndarray:
        X_BW = _exp(v[:6]) @ X_BW0
        X_EC = X_EC0 @ _exp(v[6:])
        out = []
        iX_EC = invert(X_EC)
        for Ai, Wi in zip(A, X_WC, strict=True):
            E = iX_EC @ Ai @ X_BW @ Wi
            out.append(E[:3, 3] / sigma_frame)
            out.append(length * Rotation.from_matrix(E[:3, :3]).as_rotvec() / sigma_frame)
        out.append(v[6:9] / sigma_prior[1])
        out.append(v[9:12] / sigma_prior[0])
        return np.concatenate(out)

    sol = least_squares(residual, np.zeros(12), method="lm", xtol=1e-12, ftol=1e-12)
    r = sol.fun[:-6].reshape(-1, 2, 3) * sigma_frame
    X_BW = _exp(sol.x[:6]) @ X_BW0
    X_EC = X_EC0 @ _exp(sol.x[6:])
    return HandEyeResult(
        X_BW=X_BW,
        X_EC=X_EC,
        rms_translation=float(np.sqrt(np.mean(np.sum(r[:, 0] ** 2, 1)))),
        rms_rotation=float(np.sqrt(np.mean(np.sum(r[:, 1] ** 2, 1))) / length),
        ok=bool(sol.success),
    )
