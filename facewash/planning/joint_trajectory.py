"""Joint trajectories along sampled tool poses, in one arm configuration.

Tool poses ``X_BT`` (N,4,4) in {B}, m; joint vectors (N,6), rad. The IK is the closed-form one
of :mod:`facewash.robot.kinematics`, restricted to one (shoulder, elbow, wrist) configuration;
J6 (+-360 deg) has two turns per pose and is kept continuous along the path.
"""

from __future__ import annotations

import numpy as np

from facewash.robot.kinematics import config_flags_batch, ik_flange_batch
from facewash.robot.rm65 import Q_LOWER, Q_UPPER
from facewash.robot.transforms import invert

__all__ = [
    "ALL_CONFIGS",
    "ik_path",
    "unwrap_j6",
    "sample_failures",
    "rung_poses",
    "ik_in_config_batch",
]

ALL_CONFIGS: tuple[tuple[int, int, int], ...] = tuple(
    (s, e, w) for s in (1, -1) for e in (1, -1) for w in (1, -1)
)


def unwrap_j6(
    Q: np.ndarray, q_lower: np.ndarray = Q_LOWER, q_upper: np.ndarray = Q_UPPER
) -> np.ndarray:
    """Shift J6 by multiples of 2 pi so consecutive rows differ by at most pi where the limits
    allow it (rows with NaN are skipped). Returns a copy."""
    Q = np.array(Q, dtype=float)
    # Sequential (each row follows the previous kept one): python floats, same arithmetic.
    fin = np.isfinite(Q).all(axis=1).tolist()
    col = Q[:, 5].tolist()
    lo, hi = float(q_lower[5]), float(q_upper[5])
    two_pi = 2 * np.pi
    prev = None
    for i, ok in enumerate(fin):
        if not ok:
            continue
        if prev is not None:
            r = (col[i] - prev) / two_pi
            k = round(r) if abs(r) < 1e300 else 0  # (an overflowing step is left alone)
            if k != 0:
                cand = col[i] - two_pi * k
                if lo <= cand <= hi:
                    col[i] = cand
        prev = col[i]
    Q[:, 5] = col
    return Q


def ik_path(
    X_BT: np.ndarray,
    X_ET: np.ndarray,
    config: tuple[int, int, int],
    q_seed: np.ndarray | None = None,
) -> np.ndarray:
    """Joint vectors (N,6) rad realising tool poses (N,4,4) in ``config``; NaN rows where the
    pose is unreachable, outside the limits, or the IK lands on another configuration (possible
    only next to a singularity). J6 is made continuous, starting near ``q_seed`` (6,)."""
    X_BE = np.asarray(X_BT, dtype=float) @ invert(np.asarray(X_ET, dtype=float))
    Q = ik_flange_batch(X_BE, tuple(config), q_seed=q_seed)
    ok = np.all(np.isfinite(Q), axis=1)
    if np.any(ok):
        flags = config_flags_batch(np.where(ok[:, None], Q, 0.0))
        wrong = ok & np.any(flags != np.asarray(config), axis=1)
        Q[wrong] = np.nan
    return unwrap_j6(Q)


def sample_failures(
    Q: np.ndarray, config: tuple[int, int, int], max_joint_step: float
) -> np.ndarray:
    """Boolean mask (N,) of samples that fail: no IK, wrong configuration, or a joint step to
    a neighbour above ``max_joint_step`` (rad; both ends of such a step are marked)."""
    Q = np.asarray(Q, dtype=float)
    bad = ~np.all(np.isfinite(Q), axis=1)
    if np.any(~bad):
        flags = config_flags_batch(np.where(bad[:, None], 0.0, Q))
        bad |= ~bad & np.any(flags != np.asarray(config), axis=1)
    if len(Q) > 1:
        step = np.max(np.abs(np.diff(Q, axis=0)), axis=1)
        jump = ~(step <= max_joint_step)  # NaN counts as a jump
        bad[:-1] |= jump
        bad[1:] |= jump
    return bad


def rung_poses(R_BT: np.ndarray, Rz: np.ndarray, p_BT: np.ndarray) -> np.ndarray:
    """Tool poses (W,K,4,4) of W waypoints at K free rotations about the brush axis.

    ``R_BT`` (W,3,3) the waypoint attitudes and ``p_BT`` (W,3) their positions (m) in {B};
    ``Rz`` (K,3,3) the rotations about the tool z axis. Pose [i, k] has rotation
    ``R_BT[i] @ Rz[k]`` (computed as ``np.einsum('ij,kjl->kil', R_BT[i], Rz)``, to the last bit)
    and position ``p_BT[i]``: the rung poses a per-waypoint loop builds, in one call."""
    R = np.ascontiguousarray(R_BT, dtype=float)
    p = np.asarray(p_BT, dtype=float)
    Rz = np.ascontiguousarray(Rz, dtype=float)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or p.shape != (len(R), 3) or Rz.shape[1:] != (3, 3):
        raise ValueError(
            f"rung_poses: expected R_BT (W,3,3), Rz (K,3,3), p_BT (W,3), got {R.shape}, "
            f"{Rz.shape}, {p.shape}"
        )
    X = np.zeros((len(R), len(Rz), 4, 4))
    X[:, :, :3, :3] = np.einsum("wij,kjl->wkil", R, Rz)
    X[:, :, :3, 3] = p[:, None, :]
    X[:, :, 3, 3] = 1.0
    return X


def ik_in_config_batch(
    X_BT: np.ndarray,
    X_ET: np.ndarray,
    config: tuple[int, int, int],
    q_seed: np.ndarray | None = None,
    limit_margin: float = 0.0,
    singularity_margin: float = 0.0,
) -> np.ndarray:
    """Joint vectors (..., 6) rad of tool poses (..., 4, 4) ({B}, m) in ``config``, in one call.

    NaN rows where a pose is unreachable, outside the joint limits shrunk by ``limit_margin``
    (rad), lands on another configuration, or (``singularity_margin`` > 0, rad) has |q5| or
    |q3| below it. ``q_seed`` (6,) or (..., 6) picks the 2 pi turn per joint. Each row is the
    one a call on that pose alone gives (to the last bit), so a loop over waypoints that calls
    the IK once per waypoint can hand all its (W, K) rung poses to one call."""
    X = np.asarray(X_BT, dtype=float)
    if X.ndim < 2 or X.shape[-2:] != (4, 4):
        raise ValueError(f"X_BT: expected poses of shape (..., 4, 4), got {X.shape}")
    lead = X.shape[:-2]
    n = int(np.prod(lead, dtype=int))
    seed = None
    if q_seed is not None:
        seed = np.asarray(q_seed, dtype=float)
        seed = seed if seed.shape == (6,) else seed.reshape(n, 6)
    lo, hi = Q_LOWER + limit_margin, Q_UPPER - limit_margin
    X_BE = X.reshape(n, 4, 4) @ invert(np.asarray(X_ET, dtype=float))
    Q = ik_flange_batch(X_BE, tuple(config), lo, hi, q_seed=seed)
    ok = np.isfinite(Q).all(axis=1)
    if ok.any():
        fl = config_flags_batch(np.where(ok[:, None], Q, 0.0))
        Q[ok & (fl != np.asarray(config)).any(axis=1)] = np.nan
    if singularity_margin > 0:
        with np.errstate(invalid="ignore"):
            sing = (np.abs(Q[:, 4]) < singularity_margin) | (np.abs(Q[:, 2]) < singularity_margin)
        Q[sing] = np.nan
    return Q.reshape(*lead, 6)
