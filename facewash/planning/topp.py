"""Time-optimal timing of a sampled joint path with Drake's TOPP-RA, then exact sample checks.

Input: joint samples ``Q`` (N,6) rad that a region's planner verified (IK, configuration,
clearance, steps) and their tool poses ``X_BT`` (N,4,4) in {B}; the samples are kept (the
executor interpolates linearly between streamed samples, so the executed path is the polyline
through them). Output: sample times t (N',) s and the samples, where N' >= N only because
intervals longer than ``max_dt`` (next to a stop) get extra samples on the chord of their
interval (linear in joint space: points of the executed polyline; the caller verifies them).

1. The path is cut at its *stops*: the ends, touch-down and lift-off (where ``contact``
   changes) and true corners (the joint direction turns by more than ``corner_angle``
   between two steps: lift-off to transit, transit to descent). Between stops the path is one
   C2 cubic spline through the samples (Drake ``PiecewisePolynomial``), parameterised by the
   cumulative joint-space distance s (rad); a raster turn on the skin is a smooth U-turn of it.
2. Each stretch is timed from rest to rest by :class:`pydrake.multibody.optimization.Toppra`
   with the joint speed (``qd_max``) and acceleration (``qdd_max``) limits and the TCP speed
   limit (``tcp_speed``, m/s) of the plan's tool frame; the TCP angular limit
   (``tcp_rot_speed``, rad/s) enters as a TCP speed limit that varies along s,
   ``tcp_rot_speed * |dp/ds| / |dtheta/ds|`` (the same bound on ds/dt).
3. Samples get the exact time of TOPP-RA's profile at their s (the profile is linear in
   sdot^2 between grid points); long intervals are split (see above).
4. The discrete properties the verification measures are then enforced on the samples
   themselves: every interval at least its speed-limited duration, and local stretching
   (durations only grow) until the finite-difference joint acceleration is within
   ``qdd_max`` and the finite-difference joint jerk within ``jerk_max`` (rad/s^3; comfort).

Units: rad, rad/s, rad/s^2, rad/s^3, m, m/s, s.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from facewash.planning.timing import finite_differences

if TYPE_CHECKING:
    from facewash.planning.clearance.protocol import ClearanceChecker
    from facewash.planning.config import PlanConfig
    from facewash.robot.tool import ToolConfig

__all__ = [
    "TimedPath",
    "speed_limited_durations",
    "stop_samples",
    "dedupe",
    "sample_jerk",
    "time_optimal",
]


@dataclass
class TimedPath:
    """A timed sample sequence: ``t`` (N,) s from 0, ``Q`` (N,6) rad, ``X_BT`` (N,4,4),
    ``contact`` (N,) bool, ``inserted`` (N,) True on rows added on a chord, ``stops`` the
    indices of the rows where the arm is at rest by design, ``source`` (N,) the index of each
    row in the input (-1 for inserted rows)."""

    t: np.ndarray
    Q: np.ndarray
    X_BT: np.ndarray
    contact: np.ndarray
    inserted: np.ndarray
    stops: np.ndarray
    source: np.ndarray


def _rot_steps(X: np.ndarray) -> np.ndarray:
    R = X[:, :3, :3]
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    return np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))


def speed_limited_durations(
    Q: np.ndarray,
    X_BT: np.ndarray,
    qd_max: np.ndarray,
    tcp_speed: float | np.ndarray,
    tcp_rot_speed: float,
) -> np.ndarray:
    """Shortest duration (N-1,) s of each sample interval under the joint speed (rad/s), TCP
    speed (m/s; a number or one per interval) and TCP angular speed (rad/s) limits alone:
    their sum is the speed-limit bound of the path (no acceleration)."""
    dq = np.abs(np.diff(Q, axis=0)) / np.asarray(qd_max)[None, :]
    dp = np.linalg.norm(np.diff(X_BT[:, :3, 3], axis=0), axis=1)
    return np.maximum.reduce([dq.max(axis=1), dp / tcp_speed, _rot_steps(X_BT) / tcp_rot_speed])


def dedupe(
    Q: np.ndarray, X_BT: np.ndarray, contact: np.ndarray, tol: float = 1e-9
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Drop rows whose joints repeat the previous kept row's (max |dq| <= ``tol`` rad: a knot
    sampled twice at a segment junction); a dropped row's contact flag is OR-ed into the kept
    one. Returns (Q, X_BT, contact, kept row indices)."""
    keep = [0]
    c = [bool(contact[0])]
    for i in range(1, len(Q)):
        if np.max(np.abs(Q[i] - Q[keep[-1]])) <= tol:
            c[-1] = c[-1] or bool(contact[i])
            continue
        keep.append(i)
        c.append(bool(contact[i]))
    k = np.asarray(keep)
    return Q[k], X_BT[k], np.asarray(c, bool), k


def stop_samples(
    Q: np.ndarray, contact: np.ndarray, qd_max: np.ndarray, corner_angle: float
) -> np.ndarray:
    """Indices of the rows where the path stops (sorted, first and last included): contact
    changes (the row before a touch-down, the last row on the skin before a lift-off) and
    corners, where the speed-normalised joint direction (dq / qd_max) turns by more than
    ``corner_angle`` (rad) between consecutive steps."""
    n = len(Q)
    stops = {0, n - 1}
    stops |= set((np.flatnonzero(contact[:-1] != contact[1:])).tolist())
    if n > 2:
        W = np.diff(Q, axis=0) / np.asarray(qd_max)[None, :]
        nw = np.linalg.norm(W, axis=1)
        c = np.einsum("ij,ij->i", W[:-1], W[1:]) / np.maximum(nw[:-1] * nw[1:], 1e-300)
        stops |= set((np.flatnonzero(c < math.cos(corner_angle)) + 1).tolist())
    return np.asarray(sorted(stops), dtype=int)


def sample_jerk(t: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Finite-difference joint jerk (N-1,6) rad/s^3 between consecutive samples: the change
    of :func:`facewash.planning.timing.finite_differences`' sample accelerations over the
    interval."""
    if len(t) < 2:
        return np.zeros((0, Q.shape[1]))
    _, a = finite_differences(t, Q)
    return np.diff(a, axis=0) / np.diff(t)[:, None]


@functools.lru_cache(maxsize=4)
def _arm_plant(tool):
    """The RM65 plant with the tool frame ``tool_tcp`` of ``tool`` (cached per process)."""
    from facewash.models.cell import build_cell
    from facewash.models.cell_config import CellConfig

    cd = build_cell(CellConfig(tool=tool))
    return cd, cd.cell.plant, cd.cell.tool_frame


def _toppra_stretch(
    Q: np.ndarray, X: np.ndarray, lim: dict, tool, grid_max: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """TOPP-RA on one stretch (rest to rest): the samples' path positions s (n,) (rad, the
    cumulative joint distance) and the time-optimal sdot^2 (n,) there; None if it fails."""
    from pydrake.multibody.optimization import Toppra
    from pydrake.trajectories import PiecewisePolynomial

    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))])
    n = len(s)
    if n < 4:
        return None  # a step or two: timed at the speed limits and stretched
    path = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(s, Q.T, False)
    k = max(1, int(math.ceil(n / grid_max)))
    gi = np.unique(np.r_[np.arange(0, n, k), n - 1])
    g = s[gi]
    _, plant, frame = _arm_plant(tool)
    tp = Toppra(path, plant, g)
    tp.AddJointVelocityLimit(-lim["qd"], lim["qd"])
    a = np.full(6, lim["qdd"])
    tp.AddJointAccelerationLimit(-a, a)
    # TCP speed, and the angular limit as a speed limit along s: v <= w |dp/ds| / |dth/ds|.
    ds = np.maximum(np.diff(s), 1e-12)
    dp = np.linalg.norm(np.diff(X[:, :3, 3], axis=0), axis=1) / ds
    dth = _rot_steps(X) / ds
    v = np.minimum(lim["v"], lim["w"] * dp / np.maximum(dth, 1e-12))
    # (Near a pure rotation the encoding fails; the exact per-interval floor still holds.)
    v = np.maximum(v, 0.1 * lim["v"])
    v_s = np.minimum(np.r_[v, v[-1]], np.r_[v[0], v])[gi]  # both intervals at a sample
    v_s = np.maximum(v_s, 1e-6)
    tp.AddFrameTranslationalSpeedLimit(frame, PiecewisePolynomial.FirstOrderHold(g, v_s[None]))
    r = tp.SolvePathParameterization()
    if r is None:
        return None
    T = np.asarray(r.get_segment_times())
    sg = np.asarray([r.value(x)[0, 0] for x in T])
    x = np.maximum(np.asarray([r.EvalDerivative(x, 1)[0, 0] for x in T]), 0.0) ** 2
    # Between profile nodes sdot^2 is linear in s: its value at every sample.
    j = np.clip(np.searchsorted(sg, s, side="right") - 1, 0, len(sg) - 2)
    w = np.clip((s - sg[j]) / np.maximum(sg[j + 1] - sg[j], 1e-15), 0.0, 1.0)
    xs = x[j] + w * (x[j + 1] - x[j])
    xs[0] = xs[-1] = 0.0
    return (s, xs) if np.all(np.isfinite(xs)) else None


def smooth_profile(s: np.ndarray, x: np.ndarray, h: float) -> np.ndarray:
    """A smoother speed profile below ``x`` (n,) = sdot^2 at path positions ``s`` (n,) (rad):
    a moving minimum then a moving average over +-h (rad of path, shrunk to a third of the
    distance to either end so the ends keep moving). The minimum keeps the result below
    ``x`` and keeps its slope (the path acceleration); the average bounds the change of that
    slope (the jerk) by about ``max |dx/ds| / h``."""
    n = len(s)
    if n < 3 or h <= 0:
        return x.copy()
    L = s[-1]
    hh = np.minimum(h, np.minimum(s, L - s) / 3.0)
    lo = np.searchsorted(s, s - hh, side="left")
    hi = np.searchsorted(s, s + hh, side="right")
    xe = np.array([x[a:b].min() for a, b in zip(lo.tolist(), hi.tolist(), strict=True)])
    integ = np.concatenate([[0.0], np.cumsum(0.5 * (xe[1:] + xe[:-1]) * np.diff(s))])
    num = np.interp(s + hh, s, integ) - np.interp(s - hh, s, integ)
    xb = np.where(hh > 0, num / np.maximum(2 * hh, 1e-300), xe)
    return np.minimum(xb, x)


def _times(s: np.ndarray, x: np.ndarray, acc: float) -> np.ndarray:
    """Sample times (n,) s from 0 of a profile sdot^2 = ``x`` linear in s between samples; no
    interval longer than rest-to-rest over it at path acceleration ``acc`` (rad/s^2), which
    bounds the intervals where the profile touches 0 (TOPP-RA can reach rest one grid point
    early)."""
    den = np.sqrt(np.maximum(x[1:], 0.0)) + np.sqrt(np.maximum(x[:-1], 0.0))
    ds = np.diff(s)
    dt = np.minimum(2 * ds / np.maximum(den, 1e-300), 2 * np.sqrt(ds / acc))
    return np.concatenate([[0.0], np.cumsum(dt)])


def _split_long(
    t: np.ndarray, Q: np.ndarray, stop: np.ndarray, max_dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Split every interval longer than ``max_dt`` (s) into equal-time pieces whose joints lie
    on the interval's chord: accelerating from a stop at its start (position ~ tau^2),
    decelerating into a stop at its end, else linear. Returns (t, Q, inserted mask, index of
    each new row's source row, -1 for inserted ones)."""
    dt = np.diff(t)
    long = np.flatnonzero(dt > max_dt)
    if len(long) == 0:
        n = len(t)
        return t, Q, np.zeros(n, bool), np.arange(n)
    ts, qs, ins, src = [t[:1]], [Q[:1]], [np.zeros(1, bool)], [np.zeros(1, int)]
    prev = 0
    for i in long:
        ts.append(t[prev + 1 : i + 1])
        qs.append(Q[prev + 1 : i + 1])
        ins.append(np.zeros(i - prev, bool))
        src.append(np.arange(prev + 1, i + 1))
        m = int(math.ceil(dt[i] / (0.9 * max_dt)))
        tau = np.arange(1, m) / m
        if stop[i] and stop[i + 1]:
            lam = 3 * tau**2 - 2 * tau**3
        elif stop[i]:
            lam = tau**2
        elif stop[i + 1]:
            lam = 1 - (1 - tau) ** 2
        else:
            lam = tau
        ts.append(t[i] + tau * dt[i])
        qs.append(Q[i][None] + lam[:, None] * (Q[i + 1] - Q[i])[None])
        ins.append(np.ones(m - 1, bool))
        src.append(np.full(m - 1, -1))
        prev = i
    ts.append(t[prev + 1 :])
    qs.append(Q[prev + 1 :])
    ins.append(np.zeros(len(t) - prev - 1, bool))
    src.append(np.arange(prev + 1, len(t)))
    return np.concatenate(ts), np.concatenate(qs), np.concatenate(ins), np.concatenate(src)


def _rescale(
    dt: np.ndarray,
    Q: np.ndarray,
    sid: np.ndarray,
    qdd_max: float,
    jerk_max: float,
    max_iter: int = 30,
) -> np.ndarray:
    """Slow whole stretches (intervals with the same ``sid``, rest to rest) uniformly until
    the finite-difference joint acceleration is <= ``qdd_max`` and the jerk <= ``jerk_max``
    at every sample: a uniform slow-down by f divides speeds by f, accelerations by f^2 and
    jerks by f^3 and creates no new peak (a local one would). Returns the new durations."""
    dt = dt.copy()
    for _ in range(max_iter):
        t = np.concatenate([[0.0], np.cumsum(dt)])
        _, a = finite_differences(t, Q)
        am = np.max(np.abs(a), axis=1) / qdd_max
        jm = np.max(np.abs(np.diff(a, axis=0) / dt[:, None]), axis=1) / jerk_max
        # Per interval: the worse of its two samples' accelerations, and its jerk.
        fa = np.sqrt(np.maximum(np.maximum(am[:-1], am[1:]), 1.0))
        f = np.maximum(fa, np.cbrt(np.maximum(jm, 1.0)))
        if np.all(f <= 1 + 1e-9):
            break
        worst = np.ones(int(sid.max()) + 1)
        np.maximum.at(worst, sid, f)
        dt *= np.where(worst[sid] > 1 + 1e-9, worst[sid] * 1.002, 1.0)
    return dt


def _fd_ok(dt: np.ndarray, Q: np.ndarray, qdd_max: float, jerk_max: float) -> bool:
    """True if the samples ``Q`` timed by ``dt`` (from rest to rest) keep the finite-difference
    acceleration and jerk bounds."""
    t = np.concatenate([[0.0], np.cumsum(dt)])
    _, a = finite_differences(t, Q)
    if np.max(np.abs(a)) > qdd_max * (1 - 1e-9):
        return False
    return bool(np.max(np.abs(np.diff(a, axis=0) / dt[:, None])) <= jerk_max * (1 - 1e-9))


def _time_stretch(
    Q: np.ndarray, X: np.ndarray, dmin: np.ndarray, lim: dict, tool, grid_max: int, bounds
) -> np.ndarray:
    """Interval durations (n-1,) s of one stretch from rest to rest: TOPP-RA's profile,
    smoothed for the jerk bound (:func:`smooth_profile`), floored at the speed-limited
    durations ``dmin``; when the samples' finite differences still miss a bound, TOPP-RA
    again with 15% and 28% less acceleration and twice the smoothing, then a uniform
    slow-down (:func:`_rescale`)."""
    qdd_max, jerk_max = bounds
    dt = dmin.copy()
    for k in range(3):
        r = _toppra_stretch(Q, X, dict(lim, qdd=lim["qdd"] * 0.85**k), tool, grid_max)
        if r is None:
            break
        sp, x = r
        # Jerk: path jerk ~ sdot * |d sddot / ds| <= sdot_max * max|sddot| / h.
        acc = 0.5 * np.max(np.abs(np.diff(x) / np.maximum(np.diff(sp), 1e-15)))
        h = math.sqrt(max(float(x.max()), 0.0)) * acc / jerk_max
        for hk in (1.0, 2.0):
            dt = np.diff(_times(sp, smooth_profile(sp, x, h * hk), lim["qdd"]))
            dt = np.maximum(dt, dmin)
            if _fd_ok(dt, Q, qdd_max, jerk_max):
                return dt
    return _rescale(dt, Q, np.zeros(len(dt), int), qdd_max, jerk_max)


def _contact_of(src: np.ndarray, c0: np.ndarray) -> np.ndarray:
    """Contact flags of rows whose source rows are ``src`` (-1: inserted on a chord, on the
    skin when both rows of its interval are) given the source rows' flags ``c0``."""
    cont = np.zeros(len(src), bool)
    cont[src >= 0] = c0[src[src >= 0]]
    orig = np.flatnonzero(src >= 0)
    for i in np.flatnonzero(src < 0):
        j = np.searchsorted(orig, i)
        cont[i] = c0[src[orig[j - 1]]] and c0[src[orig[j]]]
    return cont


def time_optimal(
    Q: np.ndarray,
    X_BT: np.ndarray,
    contact: np.ndarray,
    tool: ToolConfig,
    qd_max: np.ndarray,
    qdd_max: float,
    tcp_speed: float | np.ndarray,
    tcp_rot_speed: float,
    jerk_max: float = 1000.0,
    max_dt: float = 0.05,
    corner_angle: float = math.radians(45.0),
    grid_max: int = 1500,
) -> TimedPath:
    """Time the samples (see the module docstring): ``Q`` (N,6) rad, ``X_BT`` (N,4,4) {B} the
    FK of ``Q`` with ``tool`` (a ``ToolConfig``), ``contact`` (N,) True where the brush is on
    the skin. Limits: ``qd_max`` (6,) rad/s, ``qdd_max`` rad/s^2, ``tcp_speed`` m/s (or
    one per row (N,): an interval gets the lower of its rows'),
    ``tcp_rot_speed`` rad/s, ``jerk_max`` rad/s^3; ``max_dt`` s the longest interval;
    ``corner_angle`` rad (see :func:`stop_samples`); ``grid_max`` the most TOPP-RA grid points
    per stretch (every k-th sample beyond it). Rows that repeat their predecessor's joints are
    dropped (:func:`dedupe`). A stretch TOPP-RA cannot solve is timed at its speed limits and
    left to the stretching (slow, never unsafe)."""
    from facewash.robot.kinematics import fk_flange_batch

    Q0, X0, c0, kept = dedupe(np.asarray(Q, float), np.asarray(X_BT, float), np.asarray(contact))
    qd_max = np.asarray(qd_max, dtype=float)
    n = len(Q0)
    if n < 2:
        return TimedPath(np.zeros(n), Q0, X0, c0, np.zeros(n, bool), np.arange(n), kept)
    stops = stop_samples(Q0, c0, qd_max, corner_angle)
    # TCP speed limit per interval: the lower of its two rows' limits.
    vrow = np.broadcast_to(np.asarray(tcp_speed, dtype=float), (len(Q),))[kept]
    vint = np.minimum(vrow[:-1], vrow[1:])
    lim = {"qd": 0.995 * qd_max, "qdd": 0.95 * qdd_max, "w": 0.995 * tcp_rot_speed}
    dmin = speed_limited_durations(Q0, X0, qd_max, vint, tcp_rot_speed)
    dt = np.zeros(n - 1)
    sid = np.zeros(n - 1, dtype=int)
    for k, (a, b) in enumerate(zip(stops[:-1], stops[1:], strict=True)):
        sid[a:b] = k
        lim_k = dict(lim, v=0.995 * vint[a:b])
        dt[a:b] = _time_stretch(
            Q0[a : b + 1], X0[a : b + 1], dmin[a:b], lim_k, tool, grid_max, (qdd_max, jerk_max)
        )
    is_stop = np.zeros(n, bool)
    is_stop[stops] = True
    Qc, src = Q0, np.arange(n)
    for _ in range(4):
        if np.max(dt) > max_dt:
            st = np.zeros(len(Qc), bool)
            st[src >= 0] = is_stop[src[src >= 0]]
            t = np.concatenate([[0.0], np.cumsum(dt)])
            t, Qc, _, s2 = _split_long(t, Qc, st, max_dt)
            # An inserted row's interval belongs to the stretch of the interval it split and
            # keeps its speed limits.
            row_int = np.maximum.accumulate(np.where(s2 >= 0, np.arange(len(s2)), 0))
            sid, vint = sid[s2[row_int[:-1]]], vint[s2[row_int[:-1]]]
            src = np.where(s2 >= 0, src[np.maximum(s2, 0)], -1)
            Xc = fk_flange_batch(Qc) @ tool.X_ET()
            dmin_c = speed_limited_durations(Qc, Xc, qd_max, vint, tcp_rot_speed)
            dt = np.maximum(np.diff(t), dmin_c)
        dt = _rescale(dt, Qc, sid, qdd_max, jerk_max)
        if np.max(dt) <= max_dt:
            break
    t = np.concatenate([[0.0], np.cumsum(dt)])
    X = fk_flange_batch(Qc) @ tool.X_ET()
    cont = _contact_of(src, c0)
    stop_rows = np.flatnonzero((src >= 0) & is_stop[np.maximum(src, 0)])
    src_in = np.where(src >= 0, kept[np.maximum(src, 0)], -1)
    return TimedPath(t, Qc, X, cont, src < 0, stop_rows, src_in)


# Joint jerk bound (rad/s^3, finite differences of the samples) used when none is given: the
# comfort figure reported per region (see bench/session.py for the duration it costs).
JERK_MAX = 1000.0


def time_region(
    Q: np.ndarray,
    contact: np.ndarray,
    clearance: np.ndarray | None,
    checker: ClearanceChecker,
    cfg: PlanConfig,
    jerk_max: float = JERK_MAX,
    max_dt: float = 0.05,
) -> tuple[TimedPath, np.ndarray | None]:
    """:func:`time_optimal` with a ``PlanConfig``'s limits (``cfg.timing``: qd_scale x the RM65
    joint speed limits, qdd_max, tcp_speed, tcp_rot_speed; ``cfg.tool``) on a region's joint
    samples ``Q`` (N,6) rad with their ``contact`` flags (N,). ``clearance`` (N,) m the
    samples' clearances as the builder measured them (exact up to ``cfg.collision.clearance``
    + 2 mm, inf beyond) or None; the rows inserted on chords are measured with ``checker``
    (``check_path(Q, max_distance)``) the same way. Returns the timed path and its clearances
    (None if ``clearance`` was None)."""
    from facewash.robot.kinematics import fk_flange_batch
    from facewash.robot.rm65 import QD_MAX

    tm = cfg.timing
    X = fk_flange_batch(np.asarray(Q, float)) @ cfg.tool.X_ET()
    tp = time_optimal(
        Q,
        X,
        contact,
        cfg.tool,
        QD_MAX * tm.qd_scale,
        tm.qdd_max,
        tm.tcp_speed,
        tm.tcp_rot_speed,
        jerk_max=jerk_max,
        max_dt=max_dt,
    )
    if clearance is None:
        return tp, None
    clear = np.full(len(tp.t), np.inf)
    own = tp.source >= 0
    clear[own] = np.asarray(clearance, float)[tp.source[own]]
    if np.any(~own):
        clear[~own] = checker.check_path(tp.Q[~own], cfg.collision.clearance + 0.002)
    return tp, clear


def timing_metrics(
    t: np.ndarray,
    Q: np.ndarray,
    X_BT: np.ndarray,
    contact: np.ndarray,
    cfg: PlanConfig,
    stops: int = 0,
) -> dict:
    """Figures of a timed sample sequence (t (N,) s, Q (N,6) rad, X_BT (N,4,4), contact (N,)):
    ``speed_limit_bound`` (s: every interval at its speed-limited duration, no acceleration),
    ``duration_ratio`` (duration / bound), ``longest_sample`` (s), ``max_joint_jerk``
    (rad/s^3, finite differences), ``contact_time`` (s: intervals with both ends on the skin)
    and ``timing_stops`` (rows at rest by design)."""
    from facewash.robot.rm65 import QD_MAX

    tm = cfg.timing
    n = len(t)
    if n < 2:
        return {"speed_limit_bound": 0.0, "duration_ratio": 1.0, "longest_sample": 0.0}
    b = float(
        np.sum(
            speed_limited_durations(Q, X_BT, QD_MAX * tm.qd_scale, tm.tcp_speed, tm.tcp_rot_speed)
        )
    )
    dt = np.diff(t)
    both = contact[:-1] & contact[1:]
    return {
        "speed_limit_bound": b,
        "duration_ratio": float((t[-1] - t[0]) / b) if b > 0 else 1.0,
        "longest_sample": float(dt.max()),
        "max_joint_jerk": float(np.max(np.abs(sample_jerk(t, Q)))) if n > 2 else 0.0,
        "contact_time": float(np.sum(dt[both])),
        "timing_stops": int(stops),
    }
