"""Closed-form forward and inverse kinematics of the Realman RM65-6F (numpy only).

Frames and units (see ``shared/spec/formats.md``): base {B} = URDF ``base_link`` (mounting
face), flange {E} = MDH frame {6}, wrist centre W = origin of MDH frames {4} and {5} (where
axes 4, 5 and 6 meet). Metres and radians. ``q`` is always the controller joint vector (rad),
shape (6,); the MDH angle is ``theta_i = q_i + offset_i`` (``facewash.robot.rm65.MDH``).

Geometry used by the IK (derived from the MDH table, checked at import):
axes 1 and 2 intersect at height ``D1``; there is no shoulder or elbow offset; the wrist is
spherical. In the joint-1-rotated frame {1} the wrist centre lies in the x1-z1 plane at

    rho = -A2 sin(q2) - D4 sin(q2 + q3)          (directed radius along +x1, m)
    h   =  A2 cos(q2) + D4 cos(q2 + q3)          (height above the shoulder, m)

so ``p_BW = Rz(q1) [rho, 0, D1 + h]``. The wrist orientation satisfies
``R_B3(q1..q3)^T R_BE Rx(-pi/2) = Ry(-q4) Rz(q5) Ry(-q6)``.

Configuration flags (:func:`config_flags`), each +1 or -1:

* ``shoulder`` = sign of ``rho``: +1 when the wrist centre lies on the +x1 side of the joint-1
  axis (x1 = the base x axis turned by q1), -1 on the -x1 side. For a wrist centre at horizontal
  position (px, py), shoulder +1 is the branch ``q1 = atan2(py, px)`` and shoulder -1 is
  ``q1 = atan2(py, px) +- pi``. (At q1 = 0, positive q2 tips the arm towards -x_B, which is
  shoulder -1.)
* ``elbow`` = sign of ``q3``.
* ``wrist`` = sign of ``q5``.

Zero convention: a value with ``|v| <= FLAG_ZERO_TOL`` (1e-12, in m for rho, rad for q3, q5)
counts as +1. The IK returns exactly ``q5 = 0`` at the wrist singularity and ``q3 = 0`` at the
stretched-elbow boundary, so these solutions are labelled +1.

Multi-turn joints: the IK computes each joint's principal value in (-pi, pi] and then returns
every ``q_j + 2 pi k`` that lies within ``[q_lower_j, q_upper_j]`` (with the default limits only
J6, +-360 deg, has such alternatives: each base solution comes back as two entries, or three
when q6 = 0 exactly). The alternatives share the (shoulder, elbow, wrist) flags and differ in
:attr:`IkSolution.turn6`, the J6 turn count ``k`` relative to the principal value.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from facewash.robot.rm65 import A2, D1, D4, D6, MDH, Q_LOWER, Q_UPPER
from facewash.robot.transforms import check_pose

__all__ = [
    "FLAG_ZERO_TOL",
    "WRIST_SINGULAR_TOL",
    "ELBOW_SINGULAR_TOL",
    "SHOULDER_SINGULAR_TOL",
    "MalformedPoseError",
    "IkSolution",
    "fk_flange",
    "fk_flange_batch",
    "fk_tool",
    "wrist_centre",
    "config_flags",
    "config_flags_batch",
    "ik_flange",
    "ik_tool",
    "ik_flange_batch",
    "ik_closest",
    "closest_to_seed",
]

FLAG_ZERO_TOL = 1e-12
"""|value| at or below which a flag quantity (rho in m, q3 or q5 in rad) counts as zero (+1)."""
WRIST_SINGULAR_TOL = 1e-10
"""|sin q5| below which the IK treats J4 and J6 as coaxial and returns q5 = 0 exactly."""
ELBOW_SINGULAR_TOL = 1e-7
"""|q3| (rad) below which the arm counts as stretched: q3 = 0 exactly, one elbow branch.
(Snapping moves the wrist centre by less than 1e-15 m; acos cannot resolve |q3| < ~1.5e-8.)"""
SHOULDER_SINGULAR_TOL = 1e-10
"""Horizontal distance (m) of the wrist centre from the J1 axis below which q1 is free."""
_LIMIT_TOL = 1e-10  # rad: solutions this far outside a limit are clipped onto it
_REACH_TOL = 1e-9  # tolerance on cos(q3) outside [-1, 1] before a target is unreachable
_TWO_PI = 2.0 * math.pi
_PI = math.pi


class MalformedPoseError(ValueError):
    """A pose handed to the kinematics is not a finite 4x4 rigid transform."""


def _check_structure() -> None:
    """The closed-form IK relies on the MDH table's structure; fail loudly if it changed."""
    expect = np.array(
        [
            [0.0, 0.0, D1, 0.0],
            [0.0, np.pi / 2, 0.0, np.pi / 2],
            [A2, 0.0, 0.0, np.pi / 2],
            [0.0, np.pi / 2, D4, 0.0],
            [0.0, -np.pi / 2, 0.0, 0.0],
            [0.0, np.pi / 2, D6, 0.0],
        ]
    )
    if MDH.shape != (6, 4) or not np.allclose(MDH, expect, atol=1e-15):
        raise RuntimeError("facewash.robot.rm65.MDH no longer matches the closed-form IK")


_check_structure()
_ALPHA = MDH[:, 1].copy()
_A = MDH[:, 0].copy()
_D = MDH[:, 2].copy()
_OFFSET = MDH[:, 3].copy()
_CA = np.cos(_ALPHA)
_SA = np.sin(_ALPHA)
_CA[np.abs(_CA) < 1e-15] = 0.0  # exact 0/+-1 for the +-90 deg twists
_SA[np.abs(_SA) < 1e-15] = 0.0


# --------------------------------------------------------------------------------------------
# Forward kinematics
# --------------------------------------------------------------------------------------------


def _as_q(q: np.ndarray, name: str = "q") -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (6,):
        raise ValueError(f"{name}: expected a joint vector of shape (6,), got {q.shape}")
    return q


def _seed_list(q_seed: np.ndarray) -> list[float]:
    """A finite (6,) seed as a list of floats, or a ValueError naming ``q_seed``."""
    seed = _as_q(q_seed, "q_seed").tolist()
    if not math.isfinite(sum(seed)):
        raise ValueError(f"q_seed: non-finite joint values {seed}")
    return seed


def fk_flange_batch(Q: np.ndarray) -> np.ndarray:
    """Flange poses ``X_BE`` (N,4,4) for joint vectors ``Q`` (N,6), rad, from the MDH table.

    Each link transform is ``Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)`` with
    ``theta_i = q_i + offset_i``. Poses are of the flange frame {E} in the base frame {B}, m.
    """
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != 6:
        raise ValueError(f"Q: expected joint vectors of shape (N, 6), got {Q.shape}")
    n = Q.shape[0]
    th = Q + _OFFSET
    ct = np.cos(th)
    st = np.sin(th)
    X = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    for i in range(6):
        ca, sa, a, d = _CA[i], _SA[i], _A[i], _D[i]
        c, s = ct[:, i], st[:, i]
        T = np.zeros((n, 4, 4))
        T[:, 0, 0] = c
        T[:, 0, 1] = -s
        T[:, 0, 3] = a
        T[:, 1, 0] = s * ca
        T[:, 1, 1] = c * ca
        T[:, 1, 2] = -sa
        T[:, 1, 3] = -sa * d
        T[:, 2, 0] = s * sa
        T[:, 2, 1] = c * sa
        T[:, 2, 2] = ca
        T[:, 2, 3] = ca * d
        T[:, 3, 3] = 1.0
        X = X @ T
    return X


def _fk_scalar(q: Sequence[float]) -> list[list[float]]:
    """X_BE as nested lists (closed form of the MDH chain), for speed inside the IK and FK."""
    q1, q2, q3, q4, q5, q6 = q
    c1, s1 = math.cos(q1), math.sin(q1)
    c2, s2 = math.cos(q2), math.sin(q2)
    c23, s23 = math.cos(q2 + q3), math.sin(q2 + q3)
    c4, s4 = math.cos(q4), math.sin(q4)
    c5, s5 = math.cos(q5), math.sin(q5)
    c6, s6 = math.cos(q6), math.sin(q6)
    # Wrist rotation in frame {3}: R_36 = Ry(-q4) Rz(q5) Ry(-q6) Rx(pi/2).
    # Ry(a) Rz(b) Ry(c) with a = -q4, b = q5, c = -q6 (sa = -s4, sc = -s6):
    m00 = c4 * c5 * c6 - s4 * s6
    m01 = -c4 * s5
    m02 = -c4 * c5 * s6 - s4 * c6
    m10 = s5 * c6
    m11 = c5
    m12 = -s5 * s6
    m20 = s4 * c5 * c6 + c4 * s6
    m21 = -s4 * s5
    m22 = -s4 * c5 * s6 + c4 * c6
    # R_36 = M Rx(pi/2): columns (M0, M2, -M1).
    r3 = ((m00, m02, -m01), (m10, m12, -m11), (m20, m22, -m21))
    # R_B3 = Rz(q1) Rx(pi/2) Rz(q2 + q3 + pi); with u = q2 + q3: Rz(u + pi) = -Rz(u) in xy.
    # Rx(pi/2) Rz(t) = [[ct, -st, 0], [0, 0, -1], [st, ct, 0]], ct = -c23, st = -s23.
    ct, st = -c23, -s23
    b = ((ct, -st, 0.0), (0.0, 0.0, -1.0), (st, ct, 0.0))
    rb3 = (
        (c1 * b[0][0] - s1 * b[1][0], c1 * b[0][1] - s1 * b[1][1], c1 * b[0][2] - s1 * b[1][2]),
        (s1 * b[0][0] + c1 * b[1][0], s1 * b[0][1] + c1 * b[1][1], s1 * b[0][2] + c1 * b[1][2]),
        b[2],
    )
    R = [[sum(rb3[i][k] * r3[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    rho = -A2 * s2 - D4 * s23
    hz = D1 + A2 * c2 + D4 * c23
    px = c1 * rho + D6 * R[0][2]
    py = s1 * rho + D6 * R[1][2]
    pz = hz + D6 * R[2][2]
    return [R[0] + [px], R[1] + [py], R[2] + [pz], [0.0, 0.0, 0.0, 1.0]]


def fk_flange(q: np.ndarray) -> np.ndarray:
    """Flange pose ``X_BE`` (4x4, m) for the controller joint vector ``q`` (6,), rad."""
    return np.array(_fk_scalar(_as_q(q).tolist()))


def fk_tool(q: np.ndarray, X_ET: np.ndarray) -> np.ndarray:
    """Tool pose ``X_BT = X_BE(q) @ X_ET`` (4x4, m); ``X_ET`` is the TCP in the flange frame."""
    X_ET = _check_pose(X_ET, "X_ET")
    return fk_flange(q) @ X_ET


def wrist_centre(q: np.ndarray) -> np.ndarray:
    """Wrist centre ``p_BW`` (3,), m: where axes 4, 5 and 6 meet, expressed in the base frame."""
    q1, q2, q3 = _as_q(q)[:3]
    rho = -A2 * math.sin(q2) - D4 * math.sin(q2 + q3)
    h = A2 * math.cos(q2) + D4 * math.cos(q2 + q3)
    return np.array([math.cos(q1) * rho, math.sin(q1) * rho, D1 + h])


# --------------------------------------------------------------------------------------------
# Configuration flags
# --------------------------------------------------------------------------------------------


def _sgn(v: float) -> int:
    return -1 if v < -FLAG_ZERO_TOL else 1


def config_flags(q: np.ndarray) -> tuple[int, int, int]:
    """Configuration flags ``(shoulder, elbow, wrist)`` of ``q`` (rad), each +1 or -1.

    ``shoulder`` = sign of the directed radius ``rho = -A2 sin q2 - D4 sin(q2+q3)`` (m), the
    wrist centre's coordinate along x1 (base x turned by q1): +1 = wrist centre on the +x1 side
    of the J1 axis. ``elbow`` = sign of q3, ``wrist`` = sign of q5. Values with
    ``|v| <= FLAG_ZERO_TOL`` count as +1.
    """
    q = _as_q(q)
    q2, q3, q5 = float(q[1]), float(q[2]), float(q[4])
    rho = -A2 * math.sin(q2) - D4 * math.sin(q2 + q3)
    return (_sgn(rho), _sgn(q3), _sgn(q5))


def config_flags_batch(Q: np.ndarray) -> np.ndarray:
    """Flags (N,3) int of joint vectors ``Q`` (N,6): columns shoulder, elbow, wrist (see above)."""
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != 6:
        raise ValueError(f"Q: expected joint vectors of shape (N, 6), got {Q.shape}")
    rho = -A2 * np.sin(Q[:, 1]) - D4 * np.sin(Q[:, 1] + Q[:, 2])
    v = np.column_stack([rho, Q[:, 2], Q[:, 4]])
    return np.where(v < -FLAG_ZERO_TOL, -1, 1).astype(int)


# --------------------------------------------------------------------------------------------
# Inverse kinematics
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, slots=True)
class IkSolution:
    """One IK solution: joint vector ``q`` (6,), rad, and its configuration flags.

    ``shoulder``, ``elbow``, ``wrist`` are +1/-1 as defined by :func:`config_flags` (they always
    equal ``config_flags(q)``). ``turn6`` is the J6 turn count k: ``q[5] = principal + 2 pi k``
    with the principal value in (-pi, pi]; solutions that differ only in ``turn6`` reach the
    same pose. The IK hands out ``q`` read-only. Equality is identity (compare ``q`` with
    ``np.allclose`` to compare solutions).
    """

    q: np.ndarray
    shoulder: int
    elbow: int
    wrist: int
    turn6: int = 0

    @property
    def config(self) -> tuple[int, int, int]:
        """The configuration tuple ``(shoulder, elbow, wrist)``."""
        return (self.shoulder, self.elbow, self.wrist)


def _check_pose(X: np.ndarray, name: str, tol: float = 1e-6) -> np.ndarray:
    """Return ``X`` as a float (4,4) array or raise :class:`MalformedPoseError` naming it."""
    return check_pose(X, name, tol, MalformedPoseError)


def _check_limits(q_lower: np.ndarray, q_upper: np.ndarray) -> tuple[list[float], list[float]]:
    lo = np.asarray(q_lower, dtype=float)
    hi = np.asarray(q_upper, dtype=float)
    if lo.shape != (6,) or hi.shape != (6,):
        raise ValueError(f"q_lower/q_upper: expected shape (6,), got {lo.shape}, {hi.shape}")
    if not np.all(lo <= hi):
        raise ValueError("q_lower/q_upper: some lower limit exceeds its upper limit")
    return lo.tolist(), hi.tolist()


def _wrap(a: float) -> float:
    """Angle wrapped into (-pi, pi]."""
    a = math.fmod(a + _PI, _TWO_PI)
    if a <= 0.0:
        a += _TWO_PI
    return a - _PI


def _arm_branches(
    R: list[list[float]],
    p: list[float],
    seed: list[float] | None,
    config: tuple[int, int, int] | None = None,
) -> list[tuple[float, float, float]]:
    """Principal (q1, q2, q3) of the arm branches (up to 4) placing the wrist centre.

    With ``config``, shoulder/elbow branches whose flag is determined and different are skipped
    (the singular branches are always kept; callers filter on the computed flags).
    """
    # Wrist centre p_BW = p_BE - D6 z_E.
    wx = p[0] - D6 * R[0][2]
    wy = p[1] - D6 * R[1][2]
    h = p[2] - D6 * R[2][2] - D1
    r_h = math.hypot(wx, wy)
    c3 = (r_h * r_h + h * h - A2 * A2 - D4 * D4) / (2.0 * A2 * D4)
    if c3 > 1.0 + _REACH_TOL or c3 < -1.0 - _REACH_TOL:
        return []
    q3a = math.acos(min(1.0, max(-1.0, c3)))
    if r_h < SHOULDER_SINGULAR_TOL:
        # Wrist centre on the J1 axis: q1 is free; keep the seed's q1 (or 0).
        q1 = seed[0] if seed is not None else 0.0
        shoulders = [(q1, math.cos(q1) * wx + math.sin(q1) * wy)]
    else:
        q1 = math.atan2(wy, wx)
        shoulders = [(q1, r_h), (_wrap(q1 + _PI), -r_h)]
        if config is not None:
            shoulders = [shoulders[0] if config[0] > 0 else shoulders[1]]
    if q3a < ELBOW_SINGULAR_TOL:
        elbows = [0.0]  # stretched arm: the two elbow branches coincide
    else:
        elbows = [q3a, -q3a] if config is None else [config[1] * q3a]
    k1 = A2 + D4 * c3
    out = []
    for q1, rho in shoulders:
        phi0 = math.atan2(-rho, h)
        for q3 in elbows:
            out.append((q1, _wrap(phi0 - math.atan2(D4 * math.sin(q3), k1)), q3))
    return out


def _wrist_branches(
    R: list[list[float]],
    q1: float,
    q2: float,
    q3: float,
    seed: list[float] | None,
    config: tuple[int, int, int] | None = None,
) -> list[tuple[float, float, float]]:
    """Principal (q4, q5, q6) of the wrist branches (up to 2) for one arm branch."""
    r00, r01, r02 = R[0]
    r10, r11, r12 = R[1]
    r20, r21, r22 = R[2]
    c1, s1 = math.cos(q1), math.sin(q1)
    # A = Rz(q1)^T R (rows a0, a1, R[2]); B = Rx(-pi/2) A has rows (a0, R[2], -a1).
    a00, a01, a02 = c1 * r00 + s1 * r10, c1 * r01 + s1 * r11, c1 * r02 + s1 * r12
    a10, a11, a12 = c1 * r10 - s1 * r00, c1 * r11 - s1 * r01, c1 * r12 - s1 * r02
    u = q2 + q3
    # C = Rz(u + pi)^T B with cos(u + pi) = -cos u, sin(u + pi) = -sin u.
    cu, su = -math.cos(u), -math.sin(u)
    # M = C Rx(-pi/2): columns (C0, -C2, C1); M = Ry(-q4) Rz(q5) Ry(-q6).
    m00 = cu * a00 + su * r20
    m01 = -(cu * a02 + su * r22)
    m02 = cu * a01 + su * r21
    m10 = cu * r20 - su * a00
    m11 = su * a02 - cu * r22
    m12 = cu * r21 - su * a01
    m20, m21, m22 = -a10, a12, -a11
    sb = math.hypot(m10, m12)
    if sb < WRIST_SINGULAR_TOL:
        # J4 and J6 coaxial: with q5 = 0, M = Ry(-(q4 + q6)). Split q4 + q6 as close
        # to the seed as possible (q5 = pi, outside the RM65 limits, keeps seed q4).
        if seed is not None and m11 > 0:
            delta = _wrap(-math.atan2(m02, m00) - seed[3] - seed[5])
            a = -_wrap(seed[3] + 0.5 * delta)
        else:
            a = -seed[3] if seed is not None else 0.0
        wrists = [(a, 0.0 if m11 > 0 else _PI)]
    else:
        b = math.atan2(sb, m11)
        if config is None:
            wrists = [(math.atan2(m21, -m01), b), (math.atan2(-m21, m01), -b)]
        elif config[2] > 0:
            wrists = [(math.atan2(m21, -m01), b)]
        else:
            wrists = [(math.atan2(-m21, m01), -b)]
    out = []
    for a, b in wrists:
        sa, ca = math.sin(a), math.cos(a)
        # Ry(-a) M = Rz(b) Ry(c): its last row is (-sin c, 0, cos c).
        c = math.atan2(-(sa * m00 + ca * m20), sa * m02 + ca * m22)
        out.append((_wrap(-a), b, _wrap(-c)))
    return out


def _base_solutions(
    R: list[list[float]],
    p: list[float],
    seed: list[float] | None,
    config: tuple[int, int, int] | None = None,
) -> list[tuple[float, float, float, float, float, float]]:
    """Principal-value IK solutions (up to 8) for flange rotation ``R`` and position ``p``."""
    return [
        arm + wr
        for arm in _arm_branches(R, p, seed, config)
        for wr in _wrist_branches(R, *arm, seed, config)
    ]


def _clip(v: float, lo: float, hi: float) -> float:
    return v if lo <= v <= hi else (lo if v < lo else hi)


def _expand(
    base: list[tuple[float, ...]], lims: _Limits
) -> list[tuple[list[float], int, tuple[int, int, int]]]:
    """All 2 pi alternatives of each base solution within limits: (q, turn6, flags)."""
    lo, hi, multi = lims.lo, lims.hi, lims.multi
    tol = _LIMIT_TOL
    out: list[tuple[list[float], int, tuple[int, int, int]]] = []
    fast = not any(multi[:5])  # RM65 limits: only J6 can take several turns
    for qb in base:
        if fast:
            head = []
            for j in range(5):
                v = qb[j]
                if not (lo[j] - tol <= v <= hi[j] + tol):
                    break
                head.append(_clip(v, lo[j], hi[j]))
            if len(head) < 5:
                continue
            flags = _flags(head)
            v = qb[5]
            l6, h6 = lo[5], hi[5]
            for k in range(math.ceil((l6 - tol - v) / _TWO_PI), _floor((h6 + tol - v) / _TWO_PI)):
                out.append((head + [_clip(v + k * _TWO_PI, l6, h6)], k, flags))
            continue
        per_joint: list[list[tuple[float, int]]] = []
        for j in range(6):
            v = qb[j]
            k_lo = math.ceil((lo[j] - tol - v) / _TWO_PI)
            k_hi = _floor((hi[j] + tol - v) / _TWO_PI)
            if k_lo >= k_hi:
                break
            per_joint.append([(_clip(v + k * _TWO_PI, lo[j], hi[j]), k) for k in range(k_lo, k_hi)])
        if len(per_joint) < 6:
            continue
        for combo in itertools.product(*per_joint):
            q = [x for x, _ in combo]
            out.append((q, combo[5][1], _flags(q)))
    return out


def _floor(x: float) -> int:
    """floor(x) + 1: the exclusive upper end of a turn-count range."""
    return math.floor(x) + 1


def _pose_rows(X: np.ndarray, name: str, tol: float = 1e-6) -> list[list[float]]:
    """Fast validation of a single pose; returns it as nested lists (4 rows of 4)."""
    if type(X) is not np.ndarray or X.dtype != np.float64 or X.shape != (4, 4):
        X = _check_pose(X, name, tol)
    Xl = X.tolist()
    if not math.isfinite(sum(Xl[0]) + sum(Xl[1]) + sum(Xl[2]) + sum(Xl[3])):
        _check_pose(X, name, tol)  # raises for NaN/inf (a huge finite sum may overflow: fine)
    c = [[Xl[0][j], Xl[1][j], Xl[2][j]] for j in range(3)]  # columns of R
    err = max(
        abs(c[0][0] * c[0][0] + c[0][1] * c[0][1] + c[0][2] * c[0][2] - 1.0),
        abs(c[1][0] * c[1][0] + c[1][1] * c[1][1] + c[1][2] * c[1][2] - 1.0),
        abs(c[2][0] * c[2][0] + c[2][1] * c[2][1] + c[2][2] * c[2][2] - 1.0),
        abs(c[0][0] * c[1][0] + c[0][1] * c[1][1] + c[0][2] * c[1][2]),
        abs(c[0][0] * c[2][0] + c[0][1] * c[2][1] + c[0][2] * c[2][2]),
        abs(c[1][0] * c[2][0] + c[1][1] * c[2][1] + c[1][2] * c[2][2]),
    )
    # det = c0 . (c1 x c2)
    det = (
        c[0][0] * (c[1][1] * c[2][2] - c[1][2] * c[2][1])
        - c[0][1] * (c[1][0] * c[2][2] - c[1][2] * c[2][0])
        + c[0][2] * (c[1][0] * c[2][1] - c[1][1] * c[2][0])
    )
    last = Xl[3]
    if (
        err > tol
        or abs(det - 1.0) > tol
        or abs(last[0]) > tol
        or abs(last[1]) > tol
        or abs(last[2]) > tol
        or abs(last[3] - 1.0) > tol
    ):
        _check_pose(X, name, tol)  # raises with the precise reason
    return Xl


@dataclass(frozen=True)
class _Limits:
    lo: list[float]
    hi: list[float]
    multi: list[bool]  # joint range admits more than one 2 pi turn of some angle


def _make_limits(q_lower: np.ndarray, q_upper: np.ndarray) -> _Limits:
    lo, hi = _check_limits(q_lower, q_upper)
    multi = [(h - l + 2 * _LIMIT_TOL) >= _TWO_PI for l, h in zip(lo, hi, strict=True)]
    return _Limits(lo, hi, multi)


_DEFAULT_LIMITS = _make_limits(Q_LOWER, Q_UPPER)


def _limits(q_lower: np.ndarray, q_upper: np.ndarray) -> _Limits:
    if q_lower is Q_LOWER and q_upper is Q_UPPER:
        return _DEFAULT_LIMITS
    return _make_limits(q_lower, q_upper)


def _flags(q: list[float]) -> tuple[int, int, int]:
    rho = -A2 * math.sin(q[1]) - D4 * math.sin(q[1] + q[2])
    return (_sgn(rho), _sgn(q[2]), _sgn(q[4]))


def ik_flange(
    X_BE: np.ndarray,
    q_lower: np.ndarray = Q_LOWER,
    q_upper: np.ndarray = Q_UPPER,
    q_seed: np.ndarray | None = None,
) -> list[IkSolution]:
    """All analytic IK solutions reaching the flange pose ``X_BE`` (4x4, m, flange in base).

    Returns up to 8 base solutions (2 shoulder x 2 elbow x 2 wrist), each expanded into every
    ``2 pi`` alternative within ``[q_lower, q_upper]`` (rad; with the default limits J6 gives two
    or three entries per base solution, labelled by :attr:`IkSolution.turn6`). Solutions outside
    the limits are dropped; the solutions are distinct. An unreachable pose
    gives ``[]``. Order: sorted by joint distance to ``q_seed`` when given, else in branch order
    (shoulder, elbow, wrist, turn6).

    Singularities: if ``|sin q5| < WRIST_SINGULAR_TOL`` (J4, J6 coaxial) one wrist solution with
    ``q5 = 0`` is returned per arm branch; only ``q4 + q6`` is determined and it is split as
    close as possible to ``q_seed`` (equal share of the residual to J4 and J6), or ``q4 = 0``
    without a seed. If the wrist centre is within ``SHOULDER_SINGULAR_TOL`` of the J1 axis,
    q1 is free: the seed's q1 (or 0) is used and only that shoulder branch is returned.

    Raises:
        MalformedPoseError (a ValueError): ``X_BE`` is not a finite 4x4 rigid transform.
    """
    Xl = _pose_rows(X_BE, "X_BE")
    seed = None if q_seed is None else _seed_list(q_seed)
    return _ik_rows(Xl, _limits(q_lower, q_upper), seed)


def _ik_rows(Xl: list[list[float]], lims: _Limits, seed: list[float] | None) -> list[IkSolution]:
    """:func:`ik_flange` on a validated pose given as nested lists."""
    base = _base_solutions([Xl[0][:3], Xl[1][:3], Xl[2][:3]], [Xl[0][3], Xl[1][3], Xl[2][3]], seed)
    # Branches coincide only at q3 = 0 exactly (one elbow is kept) and at the wrist
    # singularity (one wrist is kept), so no further de-duplication is needed.
    kept = _expand(base, lims)
    if not kept:
        return []
    if seed is not None and len(kept) > 1:
        s1, s2, s3, s4, s5, s6 = seed

        def dist(z: tuple[list[float], int, tuple[int, int, int]]) -> float:
            q = z[0]
            return (
                (q[0] - s1) ** 2
                + (q[1] - s2) ** 2
                + (q[2] - s3) ** 2
                + (q[3] - s4) ** 2
                + (q[4] - s5) ** 2
                + (q[5] - s6) ** 2
            )

        kept.sort(key=dist)
    Q = np.array([z[0] for z in kept])
    Q.flags.writeable = False  # rows are handed out as the (frozen) solutions' q
    return [IkSolution(Q[i], f[0], f[1], f[2], k6) for i, (_, k6, f) in enumerate(kept)]


def ik_tool(
    X_BT: np.ndarray,
    X_ET: np.ndarray,
    q_lower: np.ndarray = Q_LOWER,
    q_upper: np.ndarray = Q_UPPER,
    q_seed: np.ndarray | None = None,
) -> list[IkSolution]:
    """IK for a tool pose: solves :func:`ik_flange` at ``X_BE = X_BT @ inv(X_ET)`` (4x4, m).

    ``X_BT`` is the TCP {T} in the base {B}; ``X_ET`` the TCP in the flange {E}
    (e.g. ``ToolConfig.X_ET()``). Same return and error behaviour as :func:`ik_flange`.
    """
    A = _pose_rows(X_BT, "X_BT")
    B = _pose_rows(X_ET, "X_ET")
    seed = None if q_seed is None else _seed_list(q_seed)
    return _ik_rows(_compose_inv(A, B), _limits(q_lower, q_upper), seed)


def _compose_inv(A: list[list[float]], B: list[list[float]]) -> list[list[float]]:
    """A @ inv(B) for rigid poses given as nested lists (4 rows of 4)."""
    # inv(B) = [R^T, -R^T p]; (A inv(B))[i][j] = sum_k A[i][k] R[j][k], t = A p_A - (...) p_B.
    out = []
    for i in range(3):
        a0, a1, a2, a3 = A[i]
        r = [a0 * B[j][0] + a1 * B[j][1] + a2 * B[j][2] for j in range(3)]
        t = a3 - (r[0] * B[0][3] + r[1] * B[1][3] + r[2] * B[2][3])
        out.append([r[0], r[1], r[2], t])
    out.append([0.0, 0.0, 0.0, 1.0])
    return out


def _nearest_turns(
    v: tuple[float, ...],
    j0: int,
    seed: list[float],
    lo: list[float],
    hi: list[float],
    multi: list[bool],
) -> list[float] | None:
    """Joints ``j0..j0+len(v)-1`` moved by the 2 pi turns nearest the seed within the limits,
    clipped onto the limits; ``None`` if one of them cannot be placed within its limits."""
    out = []
    tol = _LIMIT_TOL
    for i, x in enumerate(v):
        j = j0 + i
        lj, hj = lo[j], hi[j]
        if multi[j] or not (lj - tol <= x <= hj + tol):
            k = round((seed[j] - x) / _TWO_PI)
            k_lo = math.ceil((lj - tol - x) / _TWO_PI)
            k_hi = math.floor((hj + tol - x) / _TWO_PI)
            x += max(k_lo, min(k_hi, k)) * _TWO_PI
            if not (lj - tol <= x <= hj + tol):
                return None
        out.append(x if lj <= x <= hj else (lj if x < lj else hj))
    return out


def _weight_tuple(weights: np.ndarray | None) -> tuple[float, ...]:
    """The six joint weights of the seed distance (default ones), checked."""
    if weights is None:
        return (1.0,) * 6
    w = tuple(np.asarray(weights, dtype=float).tolist())
    if len(w) != 6 or min(w) < 0:
        raise ValueError(f"weights: expected 6 non-negative values, got {w}")
    return w


def _best_wrist(
    R: list[list[float]],
    arm: tuple[float, ...],
    x_arm: list[float],
    d_arm: float,
    seed: list[float],
    config: tuple[int, int, int] | None,
    w: tuple[float, ...],
    lims: _Limits,
    best: tuple | None,
    best_d: float,
) -> tuple[tuple | None, float]:
    """The wrist branches of one arm branch (``x_arm`` at weighted squared distance
    ``d_arm`` from the seed): returns the (q, turn6, flags) nearest the seed, with its
    distance, if one beats ``best_d``; else ``best`` and ``best_d`` unchanged."""
    for wr in _wrist_branches(R, arm[0], arm[1], arm[2], seed, config):
        x_wr = _nearest_turns(wr, 3, seed, lims.lo, lims.hi, lims.multi)
        if x_wr is None:
            continue
        d = d_arm + sum(w[3 + j] * (x_wr[j] - seed[3 + j]) ** 2 for j in range(3))
        if d >= best_d:
            continue
        q = x_arm + x_wr
        flags = _flags(q)
        if config is not None and flags != config:
            continue
        k6 = round((q[5] - wr[2]) / _TWO_PI)
        best, best_d = (q, k6, flags), d
    return best, best_d


def ik_closest(
    X_BE: np.ndarray,
    q_seed: np.ndarray,
    config: tuple[int, int, int] | None = None,
    weights: np.ndarray | None = None,
    q_lower: np.ndarray = Q_LOWER,
    q_upper: np.ndarray = Q_UPPER,
) -> IkSolution | None:
    """The IK solution of flange pose ``X_BE`` (4x4, m) nearest ``q_seed`` (6,), rad.

    Same result as ``closest_to_seed(ik_flange(X_BE, q_lower, q_upper, q_seed), q_seed,
    config, weights)`` but computes only the requested branches and, per joint, only the
    ``2 pi`` turn nearest the seed, so it is the fast path for tracking a path. Returns ``None``
    when the pose is unreachable in ``config`` within the limits. At the shoulder, elbow or
    wrist singularity only the +1 flag exists (see :func:`ik_flange`), so asking for -1 there
    gives ``None``. Raises :class:`MalformedPoseError` for a malformed ``X_BE``.
    """
    Xl = _pose_rows(X_BE, "X_BE")
    lims = _limits(q_lower, q_upper)
    seed = _seed_list(q_seed)
    w = _weight_tuple(weights)
    if config is not None:
        config = tuple(config)
    R = [Xl[0][:3], Xl[1][:3], Xl[2][:3]]
    lo, hi, multi = lims.lo, lims.hi, lims.multi
    # Branch and bound: arm branches in order of their (q1, q2, q3) distance to the seed, a
    # lower bound of the full distance; the wrist is solved only while it can still win.
    arms = []
    for arm in _arm_branches(R, [Xl[0][3], Xl[1][3], Xl[2][3]], seed, config):
        x = _nearest_turns(arm, 0, seed, lo, hi, multi)
        if x is not None:
            arms.append((sum(w[j] * (x[j] - seed[j]) ** 2 for j in range(3)), x, arm))
    arms.sort(key=lambda z: z[0])
    best, best_d = None, math.inf
    for d_arm, x_arm, arm in arms:
        if d_arm >= best_d:
            break
        best, best_d = _best_wrist(R, arm, x_arm, d_arm, seed, config, w, lims, best, best_d)
    if best is None:
        return None
    q, k6, f = best
    qa = np.array(q)
    qa.flags.writeable = False
    return IkSolution(qa, f[0], f[1], f[2], k6)


def closest_to_seed(
    solutions: Sequence[IkSolution],
    q_seed: np.ndarray,
    config: tuple[int, int, int] | None = None,
    weights: np.ndarray | None = None,
) -> IkSolution | None:
    """The solution minimising ``sum_j w_j (q_j - q_seed_j)^2`` (rad^2), or ``None`` if none.

    ``config`` (shoulder, elbow, wrist) restricts the choice to that configuration;
    ``weights`` (6,) defaults to ones. Ties go to the first solution in ``solutions``.
    """
    seed = np.array(_seed_list(q_seed))
    w = np.ones(6) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (6,) or np.any(w < 0):
        raise ValueError(f"weights: expected 6 non-negative values, got {w}")
    best, best_d = None, math.inf
    for s in solutions:
        if config is not None and s.config != tuple(config):
            continue
        d = float(np.sum(w * (s.q - seed) ** 2))
        if d < best_d:
            best, best_d = s, d
    return best


# --------------------------------------------------------------------------------------------
# Vectorised IK in one configuration
# --------------------------------------------------------------------------------------------


def _wrap_np(a: np.ndarray) -> np.ndarray:
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def _batch_limits(q_lower: np.ndarray, q_upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Limits as float (6,) arrays (same checks and messages as :func:`_check_limits`)."""
    if q_lower is Q_LOWER and q_upper is Q_UPPER:
        return _Q_LOWER_F, _Q_UPPER_F
    lo = np.asarray(q_lower, dtype=float)
    hi = np.asarray(q_upper, dtype=float)
    if lo.shape != (6,) or hi.shape != (6,) or not (lo <= hi).all():
        _check_limits(q_lower, q_upper)  # raises with the precise reason
    return lo, hi


_Q_LOWER_F = np.asarray(Q_LOWER, dtype=float)
_Q_UPPER_F = np.asarray(Q_UPPER, dtype=float)
_2PI = 2.0 * np.pi
_CONFIGS = frozenset((s, e, w) for s in (-1, 1) for e in (-1, 1) for w in (-1, 1))


def _batch_inputs(
    X_BE: np.ndarray,
    config: tuple[int, int, int],
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    q_seed: np.ndarray | None,
) -> tuple[np.ndarray, tuple[int, int, int], np.ndarray, np.ndarray, np.ndarray | None]:
    """Checked inputs of :func:`ik_flange_batch`: poses (N,4,4), the configuration flags, the
    limits (6,) rad and the seed broadcast to (N,6) (or None)."""
    X = np.asarray(X_BE, dtype=float)
    if X.ndim != 3 or X.shape[1:] != (4, 4):
        raise MalformedPoseError(f"X_BE: expected poses of shape (N, 4, 4), got {X.shape}")
    config = tuple(config)
    if config not in _CONFIGS or len(config) != 3:
        raise ValueError(f"config: expected three flags in {{-1, +1}}, got {config}")
    lo, hi = _batch_limits(q_lower, q_upper)
    n = X.shape[0]
    seed = None
    if q_seed is not None:
        try:
            seed = np.broadcast_to(np.asarray(q_seed, dtype=float), (n, 6))
        except ValueError:
            raise ValueError(
                f"q_seed: expected shape (6,) or ({n}, 6), got {np.shape(q_seed)}"
            ) from None
        if not np.isfinite(seed).all():
            raise ValueError("q_seed: non-finite joint values")
    return X, config, lo, hi, seed


def _batch_arm(
    w: np.ndarray, shoulder: int, elbow: int, seed: np.ndarray | None
) -> tuple[np.ndarray, ...]:
    """q1, q2, q3 (N,) rad placing the wrist centres ``w`` (N,3) m in {B}, their cos/sin of
    q1 and the reachable mask (N,). At the shoulder singularity q1 is the seed's (or 0)."""
    # Contiguous copies: numpy 1.26 runs arctan2 on strided inputs through libm instead of its
    # SIMD kernel whenever the output buffer happens to sit right after the input's buffer
    # (a conservative overlap test), which changes the last bit depending on the heap layout.
    wx, wy = w[:, 0].copy(), w[:, 1].copy()
    h = w[:, 2] - D1
    r_h = np.hypot(wx, wy)
    c3 = (r_h**2 + h**2 - A2**2 - D4**2) / (2.0 * A2 * D4)
    ok = (c3 <= 1.0 + _REACH_TOL) & (c3 >= -1.0 - _REACH_TOL)
    q3a = np.arccos(c3.clip(-1.0, 1.0))
    q3 = np.where(q3a < ELBOW_SINGULAR_TOL, 0.0, elbow * q3a)
    sing1 = r_h < SHOULDER_SINGULAR_TOL
    q1 = np.arctan2(wy, wx)
    if shoulder < 0:
        q1 = _wrap_np(q1 + np.pi)
    any_sing1 = sing1.any()
    if any_sing1:
        q1 = np.where(sing1, seed[:, 0] if seed is not None else 0.0, q1)
    c1, s1 = np.cos(q1), np.sin(q1)
    if any_sing1:
        rho = np.where(sing1, c1 * wx + s1 * wy, shoulder * r_h)
    else:
        rho = shoulder * r_h
    k1 = A2 + D4 * np.cos(q3)
    k2 = D4 * np.sin(q3)
    q2 = _wrap_np(np.arctan2(-rho, h) - np.arctan2(k2, k1))
    return q1, q2, q3, c1, s1, ok


def _batch_wrist(
    R: np.ndarray,
    c1: np.ndarray,
    s1: np.ndarray,
    u: np.ndarray,
    wrist: int,
    seed: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The wrist angles (a, b, c) (N,) rad (q4 = wrap(-a), q5 = b, q6 = wrap(-c)) of the
    rotations ``R`` (N,3,3) left after the arm (cos/sin of q1, ``u`` = q2 + q3). At the wrist
    singularity q4 + q6 is split as in :func:`ik_flange`."""
    cu, su = -np.cos(u), -np.sin(u)
    c1c, s1c = c1[:, None], s1[:, None]
    R0, R1, a2 = R[:, 0, :], R[:, 1, :], R[:, 2, :]
    a0 = c1c * R0 + s1c * R1
    a1 = -s1c * R0 + c1c * R1
    cuc, suc = cu[:, None], su[:, None]
    C0 = cuc * a0 + suc * a2
    C1 = -suc * a0 + cuc * a2
    # M = C Rx(-pi/2) with C = (C0; C1; -a1): columns (C0, -C2, C1).
    m00, m01, m02 = C0[:, 0], -C0[:, 2], C0[:, 1]
    m10, m11, m12 = C1[:, 0], -C1[:, 2], C1[:, 1]
    m20, m21, m22 = -a1[:, 0], a1[:, 2], -a1[:, 1]
    sb = np.hypot(m10, m12)
    sing5 = sb < WRIST_SINGULAR_TOL
    b = wrist * np.arctan2(sb, m11)
    a = np.arctan2(wrist * m21, -wrist * m01)
    if sing5.any():
        if seed is not None:  # split q4 + q6 like ik_flange (equal share of the residual)
            delta = _wrap_np(-np.arctan2(m02.copy(), m00.copy()) - seed[:, 3] - seed[:, 5])
            a_s = np.where(m11 > 0, -_wrap_np(seed[:, 3] + 0.5 * delta), -seed[:, 3])
        else:
            a_s = 0.0
        a = np.where(sing5, a_s, a)
        b = np.where(sing5, np.where(m11 > 0, 0.0, np.pi), b)
    sa, ca = np.sin(a), np.cos(a)
    c = np.arctan2(-(sa * m00 + ca * m20), sa * m02 + ca * m22)
    return a, b, c


def _batch_turns(
    Q: np.ndarray, seed: np.ndarray | None, lo: np.ndarray, hi: np.ndarray, ok: np.ndarray
) -> np.ndarray:
    """Per joint, the 2 pi alternative closest to the seed (or principal) within the limits;
    rows unreachable (``ok`` False) or outside the limits become NaN."""
    ref = seed if seed is not None else Q
    k = np.round((ref - Q) / _2PI)
    np.maximum(k, np.ceil((lo - _LIMIT_TOL - Q) / _2PI), out=k)
    np.minimum(k, np.floor((hi + _LIMIT_TOL - Q) / _2PI), out=k)
    Q = Q + _2PI * k
    inside = ((Q >= lo - _LIMIT_TOL) & (Q <= hi + _LIMIT_TOL)).all(axis=1)
    Q = Q.clip(lo, hi)
    Q[~(ok & inside)] = np.nan
    return Q


def ik_flange_batch(
    X_BE: np.ndarray,
    config: tuple[int, int, int],
    q_lower: np.ndarray = Q_LOWER,
    q_upper: np.ndarray = Q_UPPER,
    q_seed: np.ndarray | None = None,
) -> np.ndarray:
    """Vectorised IK of many flange poses ``X_BE`` (N,4,4) in one configuration -> (N,6) rad.

    ``config`` = (shoulder, elbow, wrist) as in :func:`config_flags`. Rows that are unreachable
    or outside ``[q_lower, q_upper]`` are NaN. Each joint takes the ``2 pi`` alternative within
    limits closest to ``q_seed`` ((6,) or (N,6); default: the principal value when in limits).
    At the wrist singularity q5 = 0 and q4 + q6 is split as in :func:`ik_flange`; at the shoulder
    singularity q1 is the seed's q1 (or 0). Near those singularities a returned row may carry a
    flag value of +1 where ``config`` asked for -1 (the two branches coincide there). Poses are
    not checked for rigidity (use :func:`ik_flange` for validated single poses). Each row
    depends only on its own pose (and seed row): one call on many poses gives the same rows as
    one call per pose.
    """
    X, (shoulder, elbow, wrist), lo, hi, seed = _batch_inputs(
        X_BE, config, q_lower, q_upper, q_seed
    )
    R = X[:, :3, :3]
    # The arm joints from the wrist centre (the flange origin D6 back along the flange z).
    q1, q2, q3, c1, s1, ok = _batch_arm(X[:, :3, 3] - D6 * R[:, :, 2], shoulder, elbow, seed)
    # The wrist joints from the rotation left after the arm.
    a, b, c = _batch_wrist(R, c1, s1, q2 + q3, wrist, seed)
    Q = np.empty((X.shape[0], 6))
    Q[:, 0] = q1
    Q[:, 1] = q2
    Q[:, 2] = q3
    Q[:, 3] = _wrap_np(-a)
    Q[:, 4] = b
    Q[:, 5] = _wrap_np(-c)
    # Pick the 2 pi alternative per joint: closest to the seed (or principal), within limits.
    return _batch_turns(Q, seed, lo, hi, ok)
