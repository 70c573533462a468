"""SE(3) interpolation of tool poses: chord-length parameter, C2 position + rotation splines.

Poses are 4x4 ``X_BT`` (tool in base, m). The path parameter ``s`` (m) is the cumulative
generalised distance ``d = sqrt(|dp|^2 + (L dtheta)^2)`` between consecutive knots
(:func:`facewash.robot.transforms.pose_distance`). Positions follow a natural cubic spline in
``s`` (C2), rotations scipy's ``RotationSpline`` (continuous angular rate and acceleration).
:func:`sample_path` places samples so that every step is at most ``max_step`` (m) in
translation and ``max_rot_step`` (rad) in rotation, refining where the bound is missed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline

from facewash.robot.transforms import pose_distance

__all__ = ["Se3Spline", "chord_parameter", "fit_spline", "sample_path", "step_sizes"]


def chord_parameter(X: np.ndarray, L: float = 0.1) -> np.ndarray:
    """Cumulative generalised chord length (m) of poses (N,4,4); s[0] = 0."""
    d = [pose_distance(X[i], X[i + 1], L) for i in range(len(X) - 1)]
    return np.concatenate([[0.0], np.cumsum(d)])


@dataclass
class Se3Spline:
    """A pose spline on ``s`` in [0, ``length``] (m); call it with s values -> (M,4,4)."""

    s_knots: np.ndarray
    pos: CubicSpline
    rot: RotationSpline | None
    R_const: np.ndarray | None

    @property
    def length(self) -> float:
        return float(self.s_knots[-1])

    def __call__(self, s: np.ndarray) -> np.ndarray:
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        X = np.broadcast_to(np.eye(4), (len(s), 4, 4)).copy()
        X[:, :3, 3] = self.pos(s)
        if self.rot is not None:
            X[:, :3, :3] = self.rot(s).as_matrix()
        else:
            X[:, :3, :3] = self.R_const
        return X


def fit_spline(X_knots: np.ndarray, L: float = 0.1, min_gap: float = 1e-5) -> Se3Spline:
    """Spline through knot poses (N,4,4); knots closer than ``min_gap`` (m, in s) are merged."""
    X = np.asarray(X_knots, dtype=float)
    if X.ndim != 3 or X.shape[1:] != (4, 4) or len(X) < 1:
        raise ValueError(f"X_knots: expected (N>=1, 4, 4) poses, got {X.shape}")
    s = chord_parameter(X, L)
    keep = np.concatenate([[True], np.diff(s) > min_gap])
    X, s = X[keep], s[keep]
    if len(X) == 1:
        X = np.stack([X[0], X[0]])
        s = np.array([0.0, min_gap])
    if len(X) == 2:
        pos = _clamped_cubic_2(s, X[:, :3, 3])
    else:
        pos = CubicSpline(s, X[:, :3, 3], bc_type="natural")
    rots = Rotation.from_matrix(X[:, :3, :3])
    rot = RotationSpline(s, rots)
    return Se3Spline(s_knots=s, pos=pos, rot=rot, R_const=None)


def _clamped_cubic_2(s: np.ndarray, p: np.ndarray) -> CubicSpline:
    """``CubicSpline(s, p, bc_type="clamped")`` through two knots s (2,) (m) and points p (2,3):
    the cubic with zero slope at both ends. Its coefficients are those scipy's Hermite form
    computes for it (the same operations: zero end slopes), built with ``construct_fast``:
    scipy's input checks and array-API dispatch cost ~20x the arithmetic for one segment, and
    most of a plan's splines are single segments (a knot and the next)."""
    x = np.ascontiguousarray(s, dtype=np.float64)
    y = np.asarray(p, dtype=np.float64)
    dxr = np.diff(x).reshape(1, 1)
    slope = np.diff(y, axis=0) / dxr
    zero = np.zeros_like(y)
    t = (zero[:-1] + zero[1:] - 2 * slope) / dxr
    c = np.stack((t / dxr, (slope - zero[:-1]) / dxr - t, zero[:-1], y[:-1]))
    return CubicSpline.construct_fast(c, x, extrapolate=True, axis=0)


def step_sizes(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and rotation (rad) steps between consecutive poses (N,4,4)."""
    dp = np.linalg.norm(np.diff(X[:, :3, 3], axis=0), axis=1)
    R = X[:, :3, :3]
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    c = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
    return dp, np.arccos(np.clip(c, -1.0, 1.0))


def sample_path(
    spline: Se3Spline,
    max_step: float = 0.0012,
    max_rot_step: float = np.radians(0.5),
    L: float = 0.1,
    safety: float = 0.8,
    max_refine: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Sample the spline with every step <= ``max_step`` (m) and <= ``max_rot_step`` (rad).

    ``L`` (m) must be the characteristic length the spline was fitted with. Starts from a
    uniform grid in s at ``safety`` times the bound and bisects any interval
    that still misses a bound. Returns (s (M,), X_BT (M,4,4)).
    """
    length = spline.length
    # A step ds in s bounds |dp| and L*dtheta near the knots; the spline can bulge between
    # them, so start at ``safety`` times the bound and refine locally.
    n = max(2, int(np.ceil(length / (safety * min(max_step, L * max_rot_step)))) + 1)
    s = np.linspace(0.0, length, n)
    X = spline(s)
    for _ in range(max_refine):
        dp, dr = step_sizes(X)
        bad = (dp > max_step) | (dr > max_rot_step)
        if not np.any(bad):
            break
        mids = 0.5 * (s[:-1][bad] + s[1:][bad])
        s = np.sort(np.concatenate([s, mids]))
        X = spline(s)
    return s, X
