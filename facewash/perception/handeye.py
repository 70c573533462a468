"""Joint re-estimation of the hand-eye transform and the model placement in {B}.

After registration every valid frame i has a camera pose ``X_WC_i`` in the model frame {W}
(ICP) and a reported flange pose ``X_BE_i``. Both must satisfy ``X_BW X_WC_i = X_BE_i X_EC``
(the robot-world/hand-eye equation AX = YB). Solving it for the constant ``X_BW`` and
``X_EC`` by nonlinear least squares removes the capture's hand-eye error from the fused cloud,
which a single anchor pose cannot do. Metres and radians.

Observability and the prior. The surround arc turns the camera mostly about one axis, so the
hand-eye components along that axis (translation, and rotation about it) are barely observed:
they trade against ``X_BW`` and a shift of a few mm changes the residuals by a fraction of a
millimetre. The errors of the registered poses ``X_WC_i`` are ICP drift, strongly correlated
along the path, not independent per frame; weighing N frames as N independent observations
made the solve trust that fraction of a millimetre and wander 3-4 mm along the weak axis
(held-out captures seed 11 / seed 7: cloud RMS 2.0-2.8 mm vs 0.5-1.0 mm elsewhere). The data
term is therefore the *mean* squared residual over frames divided by ``sigma_frame**2`` times
``n_independent`` (the effective number of independent frames; 1 = fully correlated drift),
and a Gaussian prior on the hand-eye correction (``sigma_prior``: the reported hand-eye's
accuracy) keeps the weak directions at the reported value while the well-observed ones are
corrected. The posterior standard deviations of the correction along its principal
directions are reported so callers can see which directions the capture determined.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from facewash.robot.transforms import invert, make_pose, rotation_angle

__all__ = ["HandEyeResult", "solve_robot_world_hand_eye", "rotation_spread"]


@dataclass
class HandEyeResult:
    """``X_BW`` model frame in base, ``X_EC`` camera in flange, residual RMS (m, rad).

    ``std_translation`` (m) / ``std_rotation`` (rad): posterior standard deviations of the
    hand-eye correction along its principal directions (ascending; a value close to the prior
    sigma means the capture did not observe that direction and it stayed at the reported
    hand-eye). ``correction_translation`` (m) / ``correction_rotation`` (rad): size of the
    change from the reported ``X_EC``."""

    X_BW: np.ndarray
    X_EC: np.ndarray
    rms_translation: float
    rms_rotation: float
    ok: bool
    std_translation: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    std_rotation: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    correction_translation: float = 0.0
    correction_rotation: float = 0.0


def _exp(v: np.ndarray) -> np.ndarray:
    return make_pose(Rotation.from_rotvec(v[:3]).as_matrix(), v[3:])


def rotation_spread(Xs: list[np.ndarray]) -> float:
    """Largest rotation angle (rad) between any pose's rotation and the first one."""
    return max(rotation_angle(Xs[0][:3, :3].T @ X[:3, :3]) for X in Xs)


@dataclass
class _HandEyeResiduals:
    """The weighted residuals of ``X_BW X_WC_i = X_BE_i X_EC`` for the correction ``v``
    (12,): v[:6] left-multiplies ``X_BW0``, v[6:] right-multiplies ``X_EC0`` (rotation
    vector rad, then translation m). Per frame the translation (m) and ``length`` x the
    rotation (rad) of ``inv(X_EC) inv(X_BE_i) X_BW X_WC_i``, times ``w``; then the prior
    terms of the hand-eye correction."""

    X_EB: list[np.ndarray]  # inv(X_BE_i)
    X_WC: list[np.ndarray]
    X_EC0: np.ndarray
    X_BW0: np.ndarray
    length: float
    w: float
    sigma_prior: tuple[float, float]

    def __call__(self, v: np.ndarray) -> np.ndarray:
        X_BW = _exp(v[:6]) @ self.X_BW0
        X_EC = self.X_EC0 @ _exp(v[6:])
        out = []
        iX_EC = invert(X_EC)
        for Ai, Wi in zip(self.X_EB, self.X_WC, strict=True):
            E = iX_EC @ Ai @ X_BW @ Wi
            out.append(E[:3, 3] * self.w)
            out.append(self.length * Rotation.from_matrix(E[:3, :3]).as_rotvec() * self.w)
        out.append(v[6:9] / self.sigma_prior[1])
        out.append(v[9:12] / self.sigma_prior[0])
        return np.concatenate(out)


def _check_hand_eye_args(
    X_BE: list[np.ndarray],
    X_WC: list[np.ndarray],
    sigma_frame: float,
    sigma_prior: tuple[float, float],
    n_independent: float,
) -> None:
    if len(X_BE) != len(X_WC) or len(X_BE) < 3:
        raise ValueError("solve_robot_world_hand_eye: need >= 3 paired poses")
    if not (sigma_frame > 0 and sigma_prior[0] > 0 and sigma_prior[1] > 0):
        raise ValueError("solve_robot_world_hand_eye: sigma_frame and sigma_prior must be > 0")
    if not 1.0 <= n_independent:
        raise ValueError("solve_robot_world_hand_eye: n_independent must be >= 1")


def _hand_eye_result(sol: Any, res: _HandEyeResiduals) -> HandEyeResult:
    """The solved poses, residual RMS (m, rad), posterior standard deviations (Gauss-Newton
    covariance at the solution) and size of the hand-eye correction (m, rad)."""
    r = sol.fun[:-6].reshape(-1, 2, 3) / res.w
    X_BW = _exp(sol.x[:6]) @ res.X_BW0
    X_EC = res.X_EC0 @ _exp(sol.x[6:])
    J = sol.jac
    cov = np.linalg.pinv(J.T @ J)[6:, 6:]
    std_r = np.sqrt(np.clip(np.linalg.eigvalsh(cov[:3, :3]), 0, None))
    std_t = np.sqrt(np.clip(np.linalg.eigvalsh(cov[3:, 3:]), 0, None))
    return HandEyeResult(
        X_BW=X_BW,
        X_EC=X_EC,
        rms_translation=float(np.sqrt(np.mean(np.sum(r[:, 0] ** 2, 1)))),
        rms_rotation=float(np.sqrt(np.mean(np.sum(r[:, 1] ** 2, 1))) / res.length),
        ok=bool(sol.success),
        std_translation=std_t,
        std_rotation=std_r,
        correction_translation=float(np.linalg.norm(sol.x[9:12])),
        correction_rotation=float(np.linalg.norm(sol.x[6:9])),
    )


def solve_robot_world_hand_eye(
    X_BE: list[np.ndarray],
    X_WC: list[np.ndarray],
    X_EC0: np.ndarray,
    X_BW0: np.ndarray,
    length: float = 0.3,
    min_spread: float = np.radians(10.0),
    sigma_frame: float = 0.0005,
    sigma_prior: tuple[float, float] = (0.002, np.radians(0.5)),
    n_independent: float = 1.0,
) -> HandEyeResult:
    """Solve ``X_BW X_WC_i = X_BE_i X_EC`` for ``X_BW`` and ``X_EC`` starting from the given
    initial guesses (``X_EC0``: the reported hand-eye, also the prior's mean).

    ``X_BE``: flange poses in {B}; ``X_WC``: registered camera poses in the model frame {W}
    (4x4, m). ``length`` (m) weighs rotation residuals against translation ones (a point
    ``length`` in front of the camera); ``sigma_frame`` (m) is the RMS error of a registered
    pose (drift + flange noise); ``n_independent`` the number of statistically independent
    frames the data amount to (ICP drift is correlated along the path: 1 by default, at most
    the number of frames); ``sigma_prior`` (m, rad) the a-priori uncertainty of ``X_EC0``.
    Directions the motion cannot observe (e.g. translation along the axis of a single-axis
    arc) stay at the prior instead of drifting. Returns ``ok=False`` (and the initial
    guesses) when the camera rotations span less than ``min_spread`` rad (unobservable)."""
    _check_hand_eye_args(X_BE, X_WC, sigma_frame, sigma_prior, n_independent)
    if rotation_spread(X_WC) < min_spread:
        return HandEyeResult(X_BW0.copy(), X_EC0.copy(), np.nan, np.nan, False)
    n = len(X_BE)
    # data weight: sum over frames of (r / sigma_frame)^2 * n_independent / n
    w = np.sqrt(min(n_independent, n) / n) / sigma_frame
    res = _HandEyeResiduals([invert(x) for x in X_BE], X_WC, X_EC0, X_BW0, length, w, sigma_prior)
    sol = least_squares(res, np.zeros(12), method="lm", xtol=1e-12, ftol=1e-12)
    return _hand_eye_result(sol, res)
