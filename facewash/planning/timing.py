"""Time parameterisation of a sampled joint path under velocity / acceleration / TCP limits.

Input: joint samples ``Q`` (N,6) rad and tool positions ``p_BT`` (N,3) m (and rotations), the
path is linear in joint space between samples. Each segment first gets the shortest duration
its joint speed (``qd_max``, rad/s), TCP speed (m/s) and TCP angular speed (rad/s) limits allow;
then forward / backward passes (a discrete equivalent of TOPP) slow segments where the
finite-difference joint acceleration ``(v_{i} - v_{i-1}) / ((dt_{i-1} + dt_i) / 2)`` would
exceed ``qdd_max`` (rad/s^2), the path starting and ending at rest. Durations only ever grow
from the velocity-limited ones, so the velocity bounds keep holding; the result is checked by
``verify``.
"""

from __future__ import annotations

import math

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


def _feasible(d: list[float], c: list[float], p: float | None, amax: float, x: float) -> bool:
    """|d_j x - c_j| <= amax tau(x) for every joint j (python floats: this runs ~10^5 times)."""
    tau = 1.0 / x if p is None else 0.5 * (p + 1.0 / x)
    lim = amax * tau * (1 + 1e-9) + 1e-15
    for dj, cj in zip(d, c, strict=True):
        if not abs(dj * x - cj) <= lim:
            return False
    return True


def _largest_rate(d: list[float], c: list[float], p: float | None, amax: float, hi: float) -> float:
    """Largest rate x in (0, hi] with |d x - c| <= amax tau(x) for every joint, where
    tau = (p + 1/x) / 2 (or 1/x at the start). Multiplying by x > 0 turns each joint's two
    one-sided bounds into quadratics in x; the answer is hi or one of their roots.

    ``d``, ``c`` are the joint changes of this segment and ``c`` = d_prev * x_prev (lists of
    floats, rad); ``p`` = 1 / x_prev (s) or None at rest."""
    if _feasible(d, c, p, amax, hi):
        return hi
    pp = 0.0 if p is None else p
    half = 0.5 if p is not None else 1.0
    # +-(d x^2 - c x) - amax * half * (pp x + 1) <= 0
    cands = []
    c0 = -amax * half
    bb = amax * half * pp
    for sgn in (1.0, -1.0):
        for dj, cj in zip(d, c, strict=True):
            a2 = sgn * dj
            b1 = -sgn * cj - bb
            if abs(a2) < 1e-15:
                if abs(b1) > 1e-15:
                    cands.append(-c0 / b1)
                continue
            disc = b1 * b1 - 4 * a2 * c0
            if disc < 0:
                continue
            sq = math.sqrt(disc)
            cands += [(-b1 - sq) / (2 * a2), (-b1 + sq) / (2 * a2)]
    cands = sorted((x for x in cands if 0 < x < hi), reverse=True)
    for x in cands:
        for y in (x * (1 - 1e-9), x * (1 - 1e-6)):
            if _feasible(d, c, p, amax, y):
                return y
    # Only very slow motion is left (always feasible as x -> 0).
    x = hi
    while x > 1e-9 and not _feasible(d, c, p, amax, x):
        x *= 0.5
    return x


def _pass(D: np.ndarray, U: np.ndarray, amax: float) -> np.ndarray:
    """One forward pass of the discrete speed profile: segment rates u (N-1,) (segments/s),
    u_i <= U_i, each as large as the acceleration bound at its start sample allows given
    u_{i-1} (rest before the first segment). ``D`` (N-1,6) the joint change per segment.

    Sequential by nature. Most segments run at their velocity limit: whether segment i can
    follow segment i-1 when both run at their limits is checked for all i at once (the same
    floating-point operations as :func:`_feasible`), and only the other segments go through
    :func:`_largest_rate` (on python floats)."""
    Da = np.asarray(D, dtype=float)
    Ua = np.asarray(U, dtype=float)
    n = len(Ua)
    if n == 0:
        return np.zeros(0)
    # at_hi[i]: U_i is feasible after segment i-1 ran at U_{i-1} (after rest for i = 0).
    tau = np.empty(n)
    tau[0] = 1.0 / Ua[0]
    tau[1:] = 0.5 * (1.0 / Ua[:-1] + 1.0 / Ua[1:])
    lim = amax * tau * (1 + 1e-9) + 1e-15
    c = np.zeros_like(Da)
    c[1:] = Da[:-1] * Ua[:-1, None]
    at_hi = np.all(np.abs(Da * Ua[:, None] - c) <= lim[:, None], axis=1).tolist()
    Dl = Da.tolist()
    Ul = Ua.tolist()
    amax = float(amax)
    u = [0.0] * n
    prev_hi = True  # the state before segment 0 (rest) is what at_hi[0] assumed
    for i in range(n):
        hi = Ul[i]
        if prev_hi and at_hi[i]:
            x = hi
        else:
            if i == 0:
                c_i, p = [0.0] * len(Dl[0]), None
            else:
                x_prev = u[i - 1]
                c_i, p = [dj * x_prev for dj in Dl[i - 1]], 1.0 / x_prev
            x = _largest_rate(Dl[i], c_i, p, amax, hi)
        u[i] = x
        prev_hi = x == hi
    return np.array(u, dtype=float)


def time_parameterize(
    Q: np.ndarray,
    X_BT: np.ndarray,
    qd_max: np.ndarray,
    qdd_max: float,
    tcp_speed: float,
    tcp_rot_speed: float,
    max_iter: int = 500,
) -> np.ndarray:
    """Sample times t (N,) s, t[0] = 0, meeting the limits described in the module docstring.

    Velocity limits give each segment a largest rate; a forward pass (from rest) and a
    backward pass (to rest) lower the rates where the acceleration bound needs it, the
    smaller of the two is kept, and a final local stretching pass removes what the two
    one-sided passes leave (rarely anything)."""
    Q = np.asarray(Q, dtype=float)
    n = len(Q)
    if n < 2:
        return np.zeros(n)
    D = np.diff(Q, axis=0)
    dq = np.abs(D)
    dp = np.linalg.norm(np.diff(X_BT[:, :3, 3], axis=0), axis=1)
    R = X_BT[:, :3, :3]
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    dth = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    dt = np.max(dq / np.asarray(qd_max)[None, :], axis=1)
    dt = np.maximum(dt, dp / tcp_speed)
    dt = np.maximum(dt, dth / tcp_rot_speed)
    dt = np.maximum(dt, 1e-4)
    U = 1.0 / dt
    a = 0.999 * qdd_max
    uf = _pass(D, U, a)
    ub = _pass(-D[::-1], U[::-1], a)[::-1]
    dt = 1.0 / np.minimum(uf, ub)
    for _ in range(max_iter):
        t = np.concatenate([[0.0], np.cumsum(dt)])
        _, acc = finite_differences(t, Q)
        amax = np.max(np.abs(acc), axis=1)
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
