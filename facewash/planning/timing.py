"""Time parameterisation of a sampled joint path under velocity / acceleration / TCP limits.

Input: joint samples ``Q`` (N,6) rad and tool positions ``p_BT`` (N,3) m (and rotations), the
path is linear in joint space between samples. Each segment first gets the shortest duration
its joint speed (``qd_max``, rad/s), TCP speed (m/s) and TCP angular speed (rad/s) limits allow;
then segments are slowed where the finite-difference joint acceleration
``(v_{i} - v_{i-1}) / ((dt_{i-1} + dt_i) / 2)`` exceeds ``qdd_max`` (rad/s^2), the path starting
and ending at rest, until every bound holds. Durations only ever grow, so the velocity bounds
keep holding (a discrete equivalent of TOPP; the result is checked by ``verify``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["time_parameterize", "finite_differences"]


def finite_differences(t: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segment velocities (N-1,6) and sample accelerations (N,6) of a piecewise-linear path
    that starts and ends at rest (rad/s, rad/s^2)."""
    dt = np.diff(t)
    v = np.diff(Q, axis=0) / dt[:, None]
    vz = np.vstack([np.zeros((1, Q.shape[1])), v, np.zeros((1, Q.shape[1]))])
    dtz = np.concatenate([[dt[0]], dt, [dt[-1]]])
    a = np.diff(vz, axis=0) / (0.5 * (dtz[:-1] + dtz[1:]))[:, None]
    return v, a


def time_parameterize(
    Q: np.ndarray,
    X_BT: np.ndarray,
    qd_max: np.ndarray,
    qdd_max: float,
    tcp_speed: float,
    tcp_rot_speed: float,
    max_iter: int = 500,
) -> np.ndarray:
    """Sample times t (N,) s, t[0] = 0, meeting the limits described in the module docstring."""
    Q = np.asarray(Q, dtype=float)
    n = len(Q)
    if n < 2:
        return np.zeros(n)
    dq = np.abs(np.diff(Q, axis=0))
    dp = np.linalg.norm(np.diff(X_BT[:, :3, 3], axis=0), axis=1)
    R = X_BT[:, :3, :3]
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    dth = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    dt = np.max(dq / np.asarray(qd_max)[None, :], axis=1)
    dt = np.maximum(dt, dp / tcp_speed)
    dt = np.maximum(dt, dth / tcp_rot_speed)
    dt = np.maximum(dt, 1e-4)
    for _ in range(max_iter):
        t = np.concatenate([[0.0], np.cumsum(dt)])
        _, a = finite_differences(t, Q)
        amax = np.max(np.abs(a), axis=1)
        over = amax > qdd_max * (1 - 1e-9)
        if not np.any(over):
            break
        # Acceleration scales like 1/dt^2: stretch the segments around each offending sample.
        f = np.sqrt(np.maximum(amax / qdd_max, 1.0)) * 1.02
        grow = np.ones(n - 1)
        grow = np.maximum(grow, np.where(over[:-1], f[:-1], 1.0))
        grow = np.maximum(grow, np.where(over[1:], f[1:], 1.0))
        dt = dt * grow
    return np.concatenate([[0.0], np.cumsum(dt)])
