"""Why a waypoint cannot be brushed: the arm's wrist-centre reach, and what blocks the rest.

Frames: {B} the arm base, m and rad. The RM65's wrist centre (joints 4-6 axes) sits ``D6``
behind the flange along the flange z axis, the flange ``X_ET`` behind the tool point; joint 2's
axis crosses the joint-1 axis ``D1`` above the base origin (the shoulder point). Whatever joints
1, 2 and 4-6 do, the distance from the shoulder point to the wrist centre is set by the elbow
alone, ``d^2 = A2^2 + D4^2 + 2 A2 D4 cos(q3)`` (stretched at q3 = 0), so ``d`` lies in
``[d_min, A2 + D4]``: ``d_min`` at the elbow's fold limit (|q3| = 135 deg: ~0.183 m), 0.466 m
stretched.

:func:`reach_deficit` is a necessary condition, in closed form: over every tool attitude whose z
axis is within ``max_tilt`` of the inward normal, the wrist centre's distance to the shoulder
point ranges over an interval (it depends only on the angle between the tool axis and the
shoulder-to-point direction); the deficit is how far (m) that interval misses the arm's band. A
positive deficit proves that no attitude within the cone reaches the point, whatever the
configuration and the free rotation about the brush axis; zero does not prove reach (joint limits,
configuration, clearance still apply).
"""

from __future__ import annotations

import numpy as np

from facewash.robot.rm65 import A2, D1, D4, D6, Q_UPPER

__all__ = ["wrist_band", "reach_deficit"]


def wrist_band() -> tuple[float, float]:
    """(d_min, d_max) m: the shoulder-to-wrist-centre distances the RM65 can take (elbow folded
    to its joint-3 limit, elbow stretched)."""
    q3 = float(Q_UPPER[2])
    d_min = float(np.sqrt(A2**2 + D4**2 + 2.0 * A2 * D4 * np.cos(q3)))
    return d_min, float(A2 + D4)


def reach_deficit(
    p_BT: np.ndarray,
    n_B: np.ndarray,
    X_ET: np.ndarray,
    max_tilt: float,
    return_side: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Per point, how far (m, >= 0) the wrist centre stays outside the arm's reach band for every
    tool attitude with z within ``max_tilt`` (rad) of ``-n_B``.

    ``p_BT`` (N,3) tool points in {B}; ``n_B`` (N,3) outward unit normals in {B}; ``X_ET`` (4,4)
    the tool in the flange frame. The wrist centre is taken on the tool axis, ``l`` behind the
    tool point with ``l`` = the tool's length along the flange z plus ``D6`` (exact for a tool
    mounted along the flange axis, as the brush is; lateral offsets are ignored). 0 where some
    attitude in the cone puts the wrist centre inside the band. With ``return_side`` also
    (N,) ints: +1 where the wrist would have to go beyond the stretched arm (too far), -1
    where the elbow would have to fold past its limit (too close), 0 where reachable."""
    P = np.atleast_2d(np.asarray(p_BT, dtype=float))
    Nn = np.atleast_2d(np.asarray(n_B, dtype=float))
    X_ET = np.asarray(X_ET, dtype=float)
    ell = float(X_ET[2, 3]) + D6
    s = np.array([0.0, 0.0, D1])
    v = P - s
    r = np.linalg.norm(v, axis=1)
    u = v / np.maximum(r, 1e-12)[:, None]
    z0 = -Nn / np.linalg.norm(Nn, axis=1, keepdims=True)
    # Angle between the inward normal and the shoulder-to-point direction; the cone's axes make
    # angles in [max(0, a - tilt), min(pi, a + tilt)] with u.
    a = np.arccos(np.clip(np.einsum("ij,ij->i", z0, u), -1.0, 1.0))
    a_near = np.maximum(0.0, a - max_tilt)
    a_far = np.minimum(np.pi, a + max_tilt)

    def dist(angle: np.ndarray) -> np.ndarray:
        # |p - l z - s| with angle(z, u) = angle.
        return np.sqrt(np.maximum(r**2 + ell**2 - 2.0 * r * ell * np.cos(angle), 0.0))

    d_lo, d_hi = dist(a_near), dist(a_far)
    b_lo, b_hi = wrist_band()
    out = np.zeros(len(P))
    out = np.where(d_lo > b_hi, d_lo - b_hi, out)
    out = np.where(d_hi < b_lo, b_lo - d_hi, out)
    if return_side:
        side = np.where(d_lo > b_hi, 1, np.where(d_hi < b_lo, -1, 0))
        return out, side
    return out
