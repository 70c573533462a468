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

__all__ = ["ALL_CONFIGS", "ik_path", "unwrap_j6", "sample_failures"]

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
            k = round((col[i] - prev) / two_pi)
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
