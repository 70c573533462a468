"""Tool attitudes: normal alignment, Slerp bisection, and the free rotation about the brush axis.

Rotations are 3x3 ``R_BT`` (tool {T} in base {B}); the tool z axis points from the brush into
the skin, so the ideal attitude has ``z_T = -n`` for the outward surface normal ``n``.

* :func:`align_z` turns a reference attitude by the smallest rotation that puts its z on a target.
* :func:`bisect_weight` finds the largest Slerp weight w in [0, 1] between the initial (w = 0)
  and the ideal (w = 1) attitude that passes a feasibility test, to a tolerance ``eps``.
* :func:`clamp_tilt` moves an initial attitude towards the ideal one until its z axis is within
  a maximum tilt of the ideal z; :func:`tilt_cone` lists attitudes whose z axis is tilted by a
  given angle from the ideal z (all directions), the initial attitudes tried when the anchor
  view's attitude cannot reach a waypoint.
* :func:`ladder_dp` chooses one sample of the free z rotation per waypoint by dynamic
  programming over the ladder graph (layers = waypoints, rungs = z samples) for the smallest
  joint motion.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

__all__ = [
    "rot_z",
    "align_z",
    "slerp",
    "bisect_weight",
    "ladder_dp",
    "angle_between",
    "clamp_tilt",
    "tilt_cone",
]


def rot_z(psi: float) -> np.ndarray:
    """Rotation (3x3) by ``psi`` rad about z."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between unit vectors (N,3) and (N,3) or (3,)."""
    a = np.atleast_2d(a)
    b = np.broadcast_to(b, a.shape)
    return np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0))


def align_z(R_ref: np.ndarray, z_target: np.ndarray) -> np.ndarray:
    """``R`` with ``R[:, 2] = z_target`` (unit, {B}) reached from ``R_ref`` by the smallest
    rotation (about ``z_ref x z_target``)."""
    z0 = R_ref[:, 2]
    z1 = np.asarray(z_target, dtype=float)
    z1 = z1 / np.linalg.norm(z1)
    axis = np.cross(z0, z1)
    s = np.linalg.norm(axis)
    c = float(np.clip(z0 @ z1, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return R_ref.copy()
        # Opposite: turn pi about the reference x axis.
        return Rotation.from_rotvec(np.pi * R_ref[:, 0]).as_matrix() @ R_ref
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix() @ R_ref


def slerp(R0: np.ndarray, R1: np.ndarray, w: float) -> np.ndarray:
    """Spherical linear interpolation between rotations R0 (w = 0) and R1 (w = 1)."""
    if w <= 0.0:
        return R0.copy()
    if w >= 1.0:
        return R1.copy()
    s = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([R0, R1])))
    return s([w]).as_matrix()[0]


def clamp_tilt(R0: np.ndarray, z_ideal: np.ndarray, max_tilt: float) -> np.ndarray:
    """``R0`` turned towards ``align_z(R0, z_ideal)`` (Slerp) just far enough that the angle
    between its z axis and ``z_ideal`` ({B}, unit) is at most ``max_tilt`` (rad).

    Slerp between ``R0`` and ``align_z(R0, z)`` turns about one fixed axis, so the z tilt
    shrinks linearly with the weight: ``tilt(w) = (1 - w) * tilt(0)``."""
    tilt = float(angle_between(R0[:, 2], np.asarray(z_ideal, dtype=float))[0])
    if tilt <= max_tilt:
        return np.asarray(R0, dtype=float).copy()
    return slerp(R0, align_z(R0, z_ideal), 1.0 - max_tilt / tilt)


def tilt_cone(R_ref: np.ndarray, z_ideal: np.ndarray, tilt: float, n_dirs: int) -> np.ndarray:
    """(n_dirs,3,3) attitudes whose z axis makes the angle ``tilt`` (rad) with ``z_ideal``
    ({B}, unit), at ``n_dirs`` equally spaced directions around it; each is reached from
    ``align_z(R_ref, z_ideal)`` by the rotation about an axis perpendicular to ``z_ideal``.
    The first direction tilts towards ``R_ref``'s own z axis (the anchor view's)."""
    z = np.asarray(z_ideal, dtype=float)
    z = z / np.linalg.norm(z)
    R1 = align_z(R_ref, z)
    # Reference tilt direction: towards R_ref's z (projected), else R1's x axis.
    d = R_ref[:, 2] - (R_ref[:, 2] @ z) * z
    if np.linalg.norm(d) < 1e-9:
        d = R1[:, 0]
    d = d / np.linalg.norm(d)
    e = np.cross(z, d)
    out = np.empty((n_dirs, 3, 3))
    for k in range(n_dirs):
        a = 2.0 * np.pi * k / n_dirs
        t = np.cos(a) * d + np.sin(a) * e  # tilt direction (unit, perpendicular to z)
        axis = np.cross(z, t)  # turning z about this axis by +tilt moves it towards t
        out[k] = Rotation.from_rotvec(tilt * axis).as_matrix() @ R1
    return out


def bisect_weight(feasible: Callable[[float], bool], eps: float = 0.01) -> float | None:
    """Largest weight w in [0, 1] (to ``eps``) with ``feasible(w)``, by bisection.

    ``feasible(1)`` is tried first (the ideal attitude). If it fails, ``feasible(0)`` (the
    initial attitude) must hold, else ``None`` is returned; then the interval [lo, hi] with
    feasible(lo) is halved until ``hi - lo <= eps`` and ``lo`` is returned.
    """
    if feasible(1.0):
        return 1.0
    if not feasible(0.0):
        return None
    lo, hi = 0.0, 1.0
    while hi - lo > eps:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            lo = mid
        else:
            hi = mid
    return lo


def ladder_dp(
    Q: np.ndarray,
    psi: np.ndarray,
    rot_weight: float = 0.02,
    max_jump: float = np.radians(30.0),
    start_q: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Choose one rung per layer of a ladder graph for the least joint motion.

    ``Q`` (W,K,6): joint vectors (rad) of waypoint i at z sample k, NaN where infeasible;
    ``psi`` (K,) the z angles (rad). Edge cost between consecutive layers = max-abs joint
    change (rad) + ``rot_weight`` * |wrapped psi change|; edges whose joint change exceeds
    ``max_jump`` are forbidden unless a layer has no other way through (then the smallest jump
    is taken). ``start_q`` (6,) adds the motion from it to the first layer. Returns the chosen
    rung per layer (W,) int (-1 for a layer with no feasible rung) and the total cost.
    """
    W, K, _ = Q.shape
    feas = np.all(np.isfinite(Q), axis=2)
    INF = np.inf
    cost = np.full(K, INF)
    if W == 0:
        return np.zeros(0, int), 0.0
    if start_q is not None:
        d0 = np.max(np.abs(Q[0] - start_q), axis=1)
        cost = np.where(feas[0], np.nan_to_num(d0, nan=INF), INF)
    else:
        cost = np.where(feas[0], 0.0, INF)
    back = np.full((W, K), -1, dtype=int)
    dpsi = np.abs(np.angle(np.exp(1j * (psi[:, None] - psi[None, :]))))
    last_ok = 0 if np.any(feas[0]) else -1
    for i in range(1, W):
        if not np.any(feas[i]):
            back[i] = -1
            continue  # skip an unreachable layer: keep the previous costs
        prev = i - 1
        while prev >= 0 and not np.any(feas[prev]):
            prev -= 1
        if prev < 0 or not np.any(np.isfinite(cost)):
            cost = np.where(feas[i], 0.0, INF)
            last_ok = i
            continue
        dq = np.max(np.abs(Q[prev][:, None, :] - Q[i][None, :, :]), axis=2)  # (K_prev, K)
        dq = np.nan_to_num(dq, nan=INF)
        edge = dq + rot_weight * dpsi
        allowed = dq <= max_jump
        total = cost[:, None] + np.where(allowed, edge, INF)
        if not np.any(np.isfinite(total)):
            total = cost[:, None] + edge + 10.0  # forced jump, heavily penalised
        best_prev = np.argmin(total, axis=0)
        new = total[best_prev, np.arange(K)]
        new = np.where(feas[i], new, INF)
        back[i] = np.where(feas[i], best_prev, -1)
        cost = new
        last_ok = i
    choice = np.full(W, -1, dtype=int)
    if last_ok < 0 or not np.any(np.isfinite(cost)):
        return choice, INF
    k = int(np.argmin(cost))
    total_cost = float(cost[k])
    i = last_ok
    while i >= 0:
        if not np.any(feas[i]):
            i -= 1
            continue
        choice[i] = k
        kp = back[i, k]
        i -= 1
        while i >= 0 and not np.any(feas[i]):
            i -= 1
        if i < 0:
            break
        if kp < 0:
            # Restarted chain (no finite predecessor): pick the best rung of the earlier layer.
            kp = int(np.flatnonzero(feas[i])[0])
        k = int(kp)
    return choice, total_cost
