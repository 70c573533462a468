"""Planner hot paths: the previous implementation against the current one, in the same run.

Each row times one function on realistic synthetic inputs (reachable RM65 poses in front of
the arm, 24 z rungs per waypoint, keep-out rings, a joint path of a few thousand samples), old
(the implementation before the speed-up, kept below as ``_old_*``) and new (the library),
checks that both give the same result (``same``: bit-identical, else the largest difference)
and prints the per-call times and the speed-up. The rows "batched" show what a caller gains by
handing many poses / pairs to one call instead of one call per waypoint (the region planner's
per-waypoint loops).

    .venv/bin/python bench/planning_hotpaths.py            # default sizes
    .venv/bin/python bench/planning_hotpaths.py --repeat 5 # more repetitions (best of)
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation, RotationSpline, Slerp

from facewash.planning import attitude, interpolation, joint_trajectory, timing, waypoints
from facewash.planning.config import PlanConfig
from facewash.robot import kinematics as kin
from facewash.robot.rm65 import A2, D1, D4, D6, Q_LOWER, Q_UPPER, QD_MAX
from facewash.robot.transforms import invert

# --------------------------------------------------------------------------------------------
# The previous implementations (verbatim, renamed)
# --------------------------------------------------------------------------------------------


def _old_slerp(R0, R1, w):
    if w <= 0.0:
        return R0.copy()
    if w >= 1.0:
        return R1.copy()
    s = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([R0, R1])))
    return s([w]).as_matrix()[0]


def _old_align_z(R_ref, z_target):
    z0 = R_ref[:, 2]
    z1 = np.asarray(z_target, dtype=float)
    z1 = z1 / np.linalg.norm(z1)
    axis = np.cross(z0, z1)
    s = np.linalg.norm(axis)
    c = float(np.clip(z0 @ z1, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return R_ref.copy()
        return Rotation.from_rotvec(np.pi * R_ref[:, 0]).as_matrix() @ R_ref
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix() @ R_ref


def _old_tilt_cone(R_ref, z_ideal, tilt, n_dirs):
    z = np.asarray(z_ideal, dtype=float)
    z = z / np.linalg.norm(z)
    R1 = _old_align_z(R_ref, z)
    d = R_ref[:, 2] - (R_ref[:, 2] @ z) * z
    if np.linalg.norm(d) < 1e-9:
        d = R1[:, 0]
    d = d / np.linalg.norm(d)
    e = np.cross(z, d)
    out = np.empty((n_dirs, 3, 3))
    for k in range(n_dirs):
        a = 2.0 * np.pi * k / n_dirs
        t = np.cos(a) * d + np.sin(a) * e
        axis = np.cross(z, t)
        out[k] = Rotation.from_rotvec(tilt * axis).as_matrix() @ R1
    return out


_30_DEG = np.radians(30.0)


def _old_ladder_dp(Q, psi, rot_weight=0.02, max_jump=_30_DEG, start_q=None):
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
            continue
        prev = i - 1
        while prev >= 0 and not np.any(feas[prev]):
            prev -= 1
        if prev < 0 or not np.any(np.isfinite(cost)):
            cost = np.where(feas[i], 0.0, INF)
            last_ok = i
            continue
        dq = np.max(np.abs(Q[prev][:, None, :] - Q[i][None, :, :]), axis=2)
        dq = np.nan_to_num(dq, nan=INF)
        edge = dq + rot_weight * dpsi
        allowed = dq <= max_jump
        total = cost[:, None] + np.where(allowed, edge, INF)
        if not np.any(np.isfinite(total)):
            total = cost[:, None] + edge + 10.0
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
            kp = int(np.flatnonzero(feas[i])[0])
        k = int(kp)
    return choice, total_cost


def _old_feasible(d, c, p, amax, x):
    tau = 1.0 / x if p is None else 0.5 * (p + 1.0 / x)
    return bool(np.all(np.abs(d * x - c) <= amax * tau * (1 + 1e-9) + 1e-15))


def _old_largest_rate(d, c, p, amax, hi):
    if _old_feasible(d, c, p, amax, hi):
        return hi
    pp = 0.0 if p is None else p
    half = 0.5 if p is not None else 1.0
    cands = []
    for sgn in (1.0, -1.0):
        A = sgn * d
        B = -sgn * c - amax * half * pp
        C = np.full_like(d, -amax * half)
        for a2, b1, c0 in zip(A, B, C, strict=True):
            if abs(a2) < 1e-15:
                if abs(b1) > 1e-15:
                    cands.append(-c0 / b1)
                continue
            disc = b1 * b1 - 4 * a2 * c0
            if disc < 0:
                continue
            sq = np.sqrt(disc)
            cands += [(-b1 - sq) / (2 * a2), (-b1 + sq) / (2 * a2)]
    cands = sorted((x for x in cands if 0 < x < hi), reverse=True)
    for x in cands:
        for y in (x * (1 - 1e-9), x * (1 - 1e-6)):
            if _old_feasible(d, c, p, amax, y):
                return y
    x = hi
    while x > 1e-9 and not _old_feasible(d, c, p, amax, x):
        x *= 0.5
    return x


def _old_pass(D, U, amax):
    u = np.zeros(len(U))
    c = np.zeros(D.shape[1])
    p = None
    for i in range(len(U)):
        x = _old_largest_rate(D[i], c, p, amax, U[i])
        u[i] = x
        c = D[i] * x
        p = 1.0 / x
    return u


def _old_unwrap_j6(Q, q_lower=Q_LOWER, q_upper=Q_UPPER):
    Q = np.array(Q, dtype=float)
    prev = None
    for i in range(len(Q)):
        if not np.all(np.isfinite(Q[i])):
            continue
        if prev is not None:
            d = Q[i, 5] - prev
            k = np.round(d / (2 * np.pi))
            if k != 0:
                cand = Q[i, 5] - 2 * np.pi * k
                if q_lower[5] <= cand <= q_upper[5]:
                    Q[i, 5] = cand
        prev = Q[i, 5]
    return Q


def _old_seg_dist(p, a, b):
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    ap = p[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nmj,mj->nm", ap, ab) / L2, 0.0, 1.0)
    d = ap - t[..., None] * ab[None]
    return np.linalg.norm(d, axis=2)


def _old_greedy_cover(A, Pc, covered, radius):
    """The previous gap-fill greedy: ball query per centre over all cleanable points."""
    near_A = cKDTree(Pc).query_ball_point(A, radius)
    rows = np.repeat(np.arange(len(A)), [len(nb) for nb in near_A])
    cols = np.concatenate([np.asarray(nb, dtype=int) for nb in near_A]) if len(rows) else rows
    M = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(A), len(Pc)))
    chosen = []
    for _ in range(80):
        if np.mean(covered) >= 0.995:
            break
        gain = M @ (~covered).astype(float)
        k = int(np.argmax(gain))
        if gain[k] < 2:
            break
        chosen.append(k)
        covered[near_A[k]] = True
    return chosen


def _old_keepout_distance(p_B, polygons_B):
    """The previous keep-out distance: every polygon's edges for every point."""
    p = np.atleast_2d(np.asarray(p_B, dtype=float))
    out = np.full(len(p), np.inf)
    for poly in polygons_B:
        V, V_next, fr, path = waypoints._polygon(poly)[:4]
        if len(V) < 2:
            continue
        d = waypoints._seg_dist(p, V, V_next).min(axis=1)
        if fr is not None:
            uvh_p = fr.to_uvh(p)
            inside = path.contains_points(uvh_p[:, :2])
            inside &= np.abs(uvh_p[:, 2]) < 0.025
            d = np.where(inside, 0.0, d)
        out = np.minimum(out, d)
    return out


def _old_within(tree, p, radius):
    d, _ = tree.query(p, distance_upper_bound=radius * (1.0 + 1e-9) + 1e-300)
    return d <= radius


def _old_projector_call(self, uv):
    """The previous cloud projector: one np.median per sample."""
    h = np.full(len(uv), np.nan)
    if self.tree is None:
        return h, np.zeros(len(uv), bool)
    for i, nb in enumerate(self.tree.query_ball_point(uv, self.radius)):
        if len(nb) >= 3:
            hh = self.uvh[nb, 2]
            top = hh[hh >= hh.max() - 0.004]
            h[i] = float(np.median(top))
    return h, np.isfinite(h)


def _old_first_of_each_voxel(key):
    _, first = np.unique(key, axis=0, return_index=True)
    return np.sort(first)


def _clear_waypoint_caches() -> None:
    for cache in (waypoints._ALLOWED_CACHE, waypoints._CLEAN_CACHE, waypoints._TREE_CACHE):
        cache.clear()


def _coverage_paths(regions, *args):
    """coverage_path on each region (a fresh plan: the allowed-centre and cleanable-mask caches
    start empty, then serve the later regions as they do in a plan)."""
    _clear_waypoint_caches()
    out = []
    for P in regions:
        c = waypoints.coverage_path(P, *args)
        out.append((c.points_B, c.piece, c.dropped_keepout))
    return out


def _old_coverage_paths(regions, *args):
    """_coverage_paths with the previous keep-out test, nearest-point test, cloud projector and
    voxel thinning swapped in."""
    saved = (
        waypoints._keepout_clear,
        waypoints._within,
        waypoints._CloudProjector.__call__,
        waypoints._first_of_each_voxel,
    )
    waypoints._keepout_clear = lambda p, polys, need: _old_keepout_distance(p, polys) >= need
    waypoints._within = _old_within
    waypoints._CloudProjector.__call__ = _old_projector_call
    waypoints._first_of_each_voxel = _old_first_of_each_voxel
    try:
        return _coverage_paths(regions, *args)
    finally:
        (
            waypoints._keepout_clear,
            waypoints._within,
            waypoints._CloudProjector.__call__,
            waypoints._first_of_each_voxel,
        ) = saved


def _old_fit_spline(X_knots, L=0.1, min_gap=1e-5):
    """fit_spline before the single-segment position spline: scipy's CubicSpline throughout."""
    X = np.asarray(X_knots, dtype=float)
    s = interpolation.chord_parameter(X, L)
    keep = np.concatenate([[True], np.diff(s) > min_gap])
    X, s = X[keep], s[keep]
    if len(X) == 1:
        X = np.stack([X[0], X[0]])
        s = np.array([0.0, min_gap])
    if len(X) == 2:
        pos = CubicSpline(s, X[:, :3, 3], bc_type="clamped")
    else:
        pos = CubicSpline(s, X[:, :3, 3], bc_type="natural")
    rot = RotationSpline(s, Rotation.from_matrix(X[:, :3, :3]))
    return interpolation.Se3Spline(s_knots=s, pos=pos, rot=rot, R_const=None)


def _fit_and_sample(fit, knot_sets):
    """Each knot set's spline, sampled as the trajectory builder does (s, X_BT per set)."""
    out = []
    for Xk in knot_sets:
        sp = fit(Xk)
        s, X = interpolation.sample_path(sp)
        out.append((sp.s_knots, s, X))
    return out


def _prev_pass(D, U, amax):
    """The forward pass before the fixed-point sweep: the at-limit pre-check on arrays, then a
    sequential scan with _largest_rate on python floats."""
    Da = np.asarray(D, dtype=float)
    Ua = np.asarray(U, dtype=float)
    n = len(Ua)
    if n == 0:
        return np.zeros(0)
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
    prev_hi = True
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
            x = timing._largest_rate(Dl[i], c_i, p, amax, hi)
        u[i] = x
        prev_hi = x == hi
    return np.array(u, dtype=float)


def _old_time_parameterize(
    Q, X_BT, qd_max, qdd_max, tcp_speed, tcp_rot_speed, max_iter=500, pass_fn=_old_pass
):
    """time_parameterize as it was before the fixed-point sweep, with a given forward pass
    (``_old_pass``: the first one; ``_prev_pass``: the at-limit pre-check)."""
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
    uf = pass_fn(D, U, a)
    ub = pass_fn(-D[::-1], U[::-1], a)[::-1]
    dt = 1.0 / np.minimum(uf, ub)
    for _ in range(max_iter):
        t = np.concatenate([[0.0], np.cumsum(dt)])
        _, acc = timing.finite_differences(t, Q)
        amax = np.max(np.abs(acc), axis=1)
        over = amax > qdd_max * (1 - 1e-9)
        if not np.any(over):
            break
        f = np.sqrt(np.maximum(amax / qdd_max, 1.0)) * 1.02
        grow = np.ones(n - 1)
        grow = np.maximum(grow, np.where(over[:-1], f[:-1], 1.0))
        grow = np.maximum(grow, np.where(over[1:], f[1:], 1.0))
        dt = dt * grow
    return np.concatenate([[0.0], np.cumsum(dt)])


def _node_q_loop(slerp_f, ik_f, R0, R1, p, Rz, w, X_ET, lo, hi):
    """The region planner's per-waypoint pattern: one slerp and one IK call per waypoint."""
    out = []
    for i in range(len(R0)):
        Ri = slerp_f(R0[i], R1[i], w[i]) if w[i] < 1.0 else R1[i]
        X = np.broadcast_to(np.eye(4), (len(Rz), 4, 4)).copy()
        X[:, :3, :3] = np.einsum("ij,kjl->kil", Ri, Rz)
        X[:, :3, 3] = p[i]
        Q = ik_f(X @ invert(X_ET), CONFIG, lo, hi)
        ok = np.all(np.isfinite(Q), axis=1)
        fl = kin.config_flags_batch(np.where(ok[:, None], Q, 0.0))
        Q[ok & np.any(fl != np.asarray(CONFIG), axis=1)] = np.nan
        out.append(Q)
    return np.stack(out)


def _node_q_batch(R0, R1, p, Rz, w, X_ET, margin):
    Rw = attitude.slerp_batch(R0, R1, w)
    return joint_trajectory.ik_in_config_batch(
        joint_trajectory.rung_poses(Rw, Rz, p), X_ET, CONFIG, None, margin
    )


def _bisect_loop(slerp_f, ik_f, R0, R1, p, Rz, X_ET, lo, hi):
    def feas(i, w):
        Q = _node_q_loop(
            slerp_f, ik_f, R0[i : i + 1], R1[i : i + 1], p[i : i + 1], Rz, [w], X_ET, lo, hi
        )
        return bool(np.isfinite(Q[0, :, 0]).any())

    out = [attitude.bisect_weight(lambda w, i=i: feas(i, w)) for i in range(len(R0))]
    return np.array([np.nan if w is None else w for w in out])


def _bisect_batch(R0, R1, p, Rz, X_ET, margin):
    def feas(idx, w):
        Q = _node_q_batch(R0[idx], R1[idx], p[idx], Rz, w, X_ET, margin)
        return np.isfinite(Q[:, :, 0]).any(axis=1)

    return attitude.bisect_weights(feas, len(R0))


def _old_ik_flange_batch(X_BE, config, q_lower=Q_LOWER, q_upper=Q_UPPER, q_seed=None):
    X = np.asarray(X_BE, dtype=float)
    lo, hi = (np.asarray(v) for v in kin._check_limits(q_lower, q_upper))
    n = X.shape[0]
    shoulder, elbow, wrist = config
    seed = None if q_seed is None else np.broadcast_to(np.asarray(q_seed, dtype=float), (n, 6))
    wrap = kin._wrap_np
    R = X[:, :3, :3]
    w = X[:, :3, 3] - D6 * R[:, :, 2]
    h = w[:, 2] - D1
    r_h = np.hypot(w[:, 0], w[:, 1])
    c3 = (r_h**2 + h**2 - A2**2 - D4**2) / (2.0 * A2 * D4)
    ok = (c3 <= 1.0 + kin._REACH_TOL) & (c3 >= -1.0 - kin._REACH_TOL)
    q3a = np.arccos(np.clip(c3, -1.0, 1.0))
    q3 = np.where(q3a < kin.ELBOW_SINGULAR_TOL, 0.0, elbow * q3a)
    sing1 = r_h < kin.SHOULDER_SINGULAR_TOL
    q1 = np.arctan2(w[:, 1], w[:, 0])
    if shoulder < 0:
        q1 = wrap(q1 + np.pi)
    if np.any(sing1):
        q1 = np.where(sing1, seed[:, 0] if seed is not None else 0.0, q1)
    c1, s1 = np.cos(q1), np.sin(q1)
    rho = np.where(sing1, c1 * w[:, 0] + s1 * w[:, 1], shoulder * r_h)
    k1 = A2 + D4 * np.cos(q3)
    k2 = D4 * np.sin(q3)
    q2 = wrap(np.arctan2(-rho, h) - np.arctan2(k2, k1))
    u = q2 + q3
    cu, su = -np.cos(u), -np.sin(u)
    a0 = c1[:, None] * R[:, 0, :] + s1[:, None] * R[:, 1, :]
    a1 = -s1[:, None] * R[:, 0, :] + c1[:, None] * R[:, 1, :]
    a2 = R[:, 2, :]
    C0 = cu[:, None] * a0 + su[:, None] * a2
    C1 = -su[:, None] * a0 + cu[:, None] * a2
    C2 = -a1
    m00, m01, m02 = C0[:, 0], -C0[:, 2], C0[:, 1]
    m10, m11, m12 = C1[:, 0], -C1[:, 2], C1[:, 1]
    m20, m21, m22 = C2[:, 0], -C2[:, 2], C2[:, 1]
    sb = np.hypot(m10, m12)
    sing5 = sb < kin.WRIST_SINGULAR_TOL
    b = wrist * np.arctan2(sb, m11)
    a = np.arctan2(wrist * m21, -wrist * m01)
    if np.any(sing5):
        if seed is not None:
            delta = wrap(-np.arctan2(m02, m00) - seed[:, 3] - seed[:, 5])
            a_s = np.where(m11 > 0, -wrap(seed[:, 3] + 0.5 * delta), -seed[:, 3])
        else:
            a_s = 0.0
        a = np.where(sing5, a_s, a)
        b = np.where(sing5, np.where(m11 > 0, 0.0, np.pi), b)
    sa, ca = np.sin(a), np.cos(a)
    c = np.arctan2(-(sa * m00 + ca * m20), sa * m02 + ca * m22)
    Q = np.column_stack([q1, q2, q3, wrap(-a), b, wrap(-c)])
    ref = seed if seed is not None else Q
    k = np.round((ref - Q) / (2.0 * np.pi))
    k = np.clip(k, np.ceil((lo - kin._LIMIT_TOL - Q) / (2.0 * np.pi)), None)
    k = np.clip(k, None, np.floor((hi + kin._LIMIT_TOL - Q) / (2.0 * np.pi)))
    Q = Q + 2.0 * np.pi * k
    inside = np.all((Q >= lo - kin._LIMIT_TOL) & (Q <= hi + kin._LIMIT_TOL), axis=1)
    Q = np.clip(Q, lo, hi)
    Q[~(ok & inside)] = np.nan
    return Q


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------

Q_NOMINAL = np.array([0.0, -0.6, 1.6, 0.0, 1.1, 0.0])  # tool roughly forward, face height
CONFIG = kin.config_flags(Q_NOMINAL)


def _waypoint_poses(W: int, rng: np.random.Generator) -> np.ndarray:
    """(W,4,4) reachable flange poses along a smooth joint-space sweep (a raster-like path)."""
    s = np.linspace(0.0, 1.0, W)[:, None]
    amp = np.array([0.35, 0.15, 0.2, 0.4, 0.3, 0.5])
    Q = Q_NOMINAL + amp * np.sin(2 * np.pi * (s * [1.0, 2.0, 1.5, 1.0, 2.5, 1.2]))
    return kin.fk_flange_batch(Q + rng.normal(0, 0.002, Q.shape))


def _rungs(X: np.ndarray, K: int) -> np.ndarray:
    """(W*K,4,4) the poses turned about their z axis at K equally spaced angles."""
    psi = np.linspace(0.0, 2 * np.pi, K, endpoint=False)
    Rz = np.stack([attitude.rot_z(a) for a in psi])
    out = np.repeat(X[:, None], K, axis=1)
    out[:, :, :3, :3] = np.einsum("wij,kjl->wkil", X[:, :3, :3], Rz)
    return out.reshape(-1, 4, 4)


def _same(a, b) -> str:
    if isinstance(a, tuple):
        parts = [_same(x, y) for x, y in zip(a, b, strict=True)]
        return "yes" if all(p == "yes" for p in parts) else max(parts)
    if isinstance(a, float | int):
        return "yes" if a == b else f"{abs(a - b):.1e}"
    if hasattr(a, "tocsr"):  # sparse matrices: same pattern and values
        return "yes" if a.shape == b.shape and (a != b).nnz == 0 else "DIFF"
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return "SHAPE"
    if np.array_equal(a, b, equal_nan=True):
        return "yes"
    if not np.array_equal(np.isnan(a), np.isnan(b)):
        return "NAN"
    return f"{np.nanmax(np.abs(a - b)):.1e}"


def _time(fn, repeat: int) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="repetitions per row (best is kept)")
    ap.add_argument("--waypoints", type=int, default=50, help="waypoints per region (W)")
    ap.add_argument("--rungs", type=int, default=24, help="z samples per waypoint (K)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    W, K = args.waypoints, args.rungs
    X = _waypoint_poses(W, rng)
    XK = _rungs(X, K)
    lo, hi = Q_LOWER + 0.05, Q_UPPER - 0.05  # the planner's limit margin (new arrays per call)
    Qw = kin.ik_flange_batch(XK, CONFIG, lo, hi).reshape(W, K, 6)
    psi = np.linspace(0.0, 2 * np.pi, K, endpoint=False)
    Rr = Rotation.random(400, random_state=1).as_matrix()
    Ri = Rotation.random(400, random_state=2).as_matrix()
    wts = rng.uniform(0.05, 0.95, 400)
    zs = -Rr[:, :, 2] + 0.4 * rng.normal(size=(400, 3))
    zs /= np.linalg.norm(zs, axis=1, keepdims=True)
    # A joint path (N samples) for the timing and the J6 unwrap.
    n_path = 3000
    s = np.linspace(0, 1, n_path)[:, None]
    Qp = Q_NOMINAL + [0.3, 0.1, 0.15, 0.6, 0.25, 3.5] * np.sin(2 * np.pi * s * [1, 3, 2, 1, 4, 2])
    Xp = kin.fk_flange_batch(Qp)
    Qj = Qp.copy()
    Qj[:, 5] = kin._wrap_np(Qj[:, 5])  # principal J6 values: what the IK hands out
    Qj[rng.random(n_path) < 0.02] = np.nan

    # Keep-out rings (eyes, nostrils, mouth) and points around them.
    def ring(c, r, m):
        a = np.linspace(0, 2 * np.pi, m, endpoint=False)
        return np.asarray(c) + r * np.column_stack([np.cos(a), np.sin(a), np.zeros(m)])

    polys = [
        ring([0.03, 0.02, 0], 0.015, 16),
        ring([-0.03, 0.02, 0], 0.015, 16),
        ring([0, -0.04, 0], 0.02, 20),
        ring([0.008, -0.01, 0], 0.004, 7),
        ring([-0.008, -0.01, 0], 0.004, 7),
    ]
    pts = rng.uniform([-0.07, -0.08, -0.01], [0.07, 0.06, 0.01], (3000, 3))
    cloud = rng.uniform([-0.03, -0.03, -0.001], [0.03, 0.03, 0.001], (5000, 3))  # ~1.4 pts/mm2
    cand = cloud[rng.choice(len(cloud), 2000, replace=False)]
    hit = np.ones(len(cloud), bool)  # what a raster covers already: all but a few patches
    for c in cloud[rng.choice(len(cloud), 6, replace=False)]:
        hit &= np.linalg.norm(cloud - c, axis=1) > 0.008
    amax = 0.999 * 3.0

    # Spline knots as the builder's segments have them: mostly a knot and the next (5-15 mm
    # apart, a few degrees of turn), some longer runs.
    def knot_run(m):
        p0 = rng.uniform(-0.05, 0.05, 3)
        step = rng.normal(0, 0.006, (m, 3))
        Rk = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.04, (m, 3)), axis=0)).as_matrix()
        Xk = np.broadcast_to(np.eye(4), (m, 4, 4)).copy()
        Xk[:, :3, :3], Xk[:, :3, 3] = Rk, p0 + np.cumsum(step, axis=0)
        return Xk

    knots_2 = [knot_run(2) for _ in range(200)]
    knots_n = [knot_run(int(m)) for m in rng.integers(3, 12, 20)]
    # A path that is fast in places and stops in others (the raster's lines, lifts and turns):
    # acceleration-limited ramps of many lengths, as in the planner's paths.
    speed = np.repeat(rng.choice([0.05, 0.3, 1.0, 3.0], 30), n_path // 30)
    speed = np.convolve(speed, np.ones(15) / 15, mode="same")[: n_path - 1]
    D_ramp = np.diff(Qp, axis=0)
    U_ramp = speed / np.max(np.abs(D_ramp) / QD_MAX, axis=1) * 0.5
    Qr = Qp[0] + np.concatenate([[np.zeros(6)], np.cumsum(D_ramp * speed[:, None], axis=0)])
    Xr = kin.fk_flange_batch(Qr)
    # Many short ramps (the speed changes every 10 samples): the planner's paths look like this
    # (~1600 acceleration-limited runs of 1-60 segments in a p0 plan's 18 passes).
    short = np.repeat(rng.choice([0.05, 0.3, 1.0, 3.0], n_path // 10 + 1), 10)[: n_path - 1]
    short = np.convolve(short, np.ones(3) / 3, mode="same")
    U_short = short / np.max(np.abs(D_ramp) / QD_MAX, axis=1) * 0.5
    # A face-like patch (sphere cap of 0.1 m radius, ~1 point/mm2) with keep-out rings on it,
    # three regions on it and the default raster parameters.
    xy = rng.uniform([-0.07, -0.09], [0.07, 0.07], (22000, 2))
    face = np.column_stack([xy, -(xy**2).sum(axis=1) / 0.2])

    def on_face(P):
        return np.column_stack([P[:, :2], -(P[:, :2] ** 2).sum(axis=1) / 0.2])

    face_polys = [on_face(q) for q in polys]
    boxes = [
        ([-0.05, 0.035], [0.05, 0.07]),
        ([-0.07, -0.03], [-0.02, 0.03]),
        ([0.0, 0.0], [0.06, 0.04]),
    ]
    regions = [
        face[np.all((face[:, :2] >= lo_) & (face[:, :2] <= hi_), axis=1)] for lo_, hi_ in boxes
    ]
    pc = PlanConfig()
    cov_args = (
        face_polys,
        pc.tool.brush_radius,
        pc.line_spacing,
        pc.waypoints.step,
        pc.waypoints.keepout_margin,
        face,
        np.array([0.0, 0.0, 1.0]),
    )
    # Region-planner patterns: W waypoints, initial attitudes tilted off the ideal ones.
    X_ET = PlanConfig().tool.X_ET()
    XT = X @ X_ET
    R1w, pw = XT[:, :3, :3], XT[:, :3, 3]
    R0w = np.einsum("wij,jk->wik", R1w, Rotation.from_rotvec([0.5, -0.4, 0.2]).as_matrix())
    Rz = np.stack([attitude.rot_z(a) for a in psi])
    w_mid = np.full(W, 0.5)

    def loop(f, *xs):
        return lambda: [f(*a) for a in zip(*xs, strict=True)]

    rows = [
        (
            "attitude.ladder_dp",
            f"W={W} K={K}",
            1,
            lambda: _old_ladder_dp(Qw, psi, 0.02, np.radians(10)),
            lambda: attitude.ladder_dp(Qw, psi, 0.02, np.radians(10)),
        ),
        (
            "attitude.slerp",
            "1 pair",
            400,
            loop(_old_slerp, Rr, Ri, wts),
            loop(attitude.slerp, Rr, Ri, wts),
        ),
        (
            "attitude.slerp_batch",
            "400 pairs (batched)",
            400,
            loop(_old_slerp, Rr, Ri, wts),
            lambda: attitude.slerp_batch(Rr, Ri, wts),
        ),
        (
            "attitude.align_z",
            "1 attitude",
            400,
            loop(_old_align_z, Rr, zs),
            loop(attitude.align_z, Rr, zs),
        ),
        (
            "attitude.tilt_cone",
            "12 directions",
            100,
            loop(_old_tilt_cone, Rr[:100], zs[:100], [0.1] * 100, [12] * 100),
            loop(attitude.tilt_cone, Rr[:100], zs[:100], [0.1] * 100, [12] * 100),
        ),
        (
            "kinematics.ik_flange_batch",
            f"{K} poses",
            W,
            lambda: [
                _old_ik_flange_batch(XK[i * K : (i + 1) * K], CONFIG, lo, hi) for i in range(W)
            ],
            lambda: [
                kin.ik_flange_batch(XK[i * K : (i + 1) * K], CONFIG, lo, hi) for i in range(W)
            ],
        ),
        (
            "kinematics.ik_flange_batch",
            f"{W}x{K} poses (batched)",
            W,
            lambda: np.concatenate(
                [_old_ik_flange_batch(XK[i * K : (i + 1) * K], CONFIG, lo, hi) for i in range(W)]
            ),
            lambda: kin.ik_flange_batch(XK, CONFIG, lo, hi),
        ),
        (
            "rungs+IK, 1 call per waypoint",
            f"W={W} K={K} (as the region planner's rung IK)",
            W,
            lambda: _node_q_loop(
                _old_slerp, _old_ik_flange_batch, R0w, R1w, pw, Rz, w_mid, X_ET, lo, hi
            ),
            lambda: _node_q_loop(
                attitude.slerp, kin.ik_flange_batch, R0w, R1w, pw, Rz, w_mid, X_ET, lo, hi
            ),
        ),
        (
            "rungs+IK, batched",
            f"W={W} K={K} (1 call)",
            W,
            lambda: _node_q_loop(
                _old_slerp, _old_ik_flange_batch, R0w, R1w, pw, Rz, w_mid, X_ET, lo, hi
            ),
            lambda: _node_q_batch(R0w, R1w, pw, Rz, w_mid, X_ET, 0.05),
        ),
        (
            "bisection per waypoint",
            f"W={W} (bisect_weight loop)",
            W,
            lambda: _bisect_loop(_old_slerp, _old_ik_flange_batch, R0w, R1w, pw, Rz, X_ET, lo, hi),
            lambda: _bisect_loop(
                attitude.slerp, kin.ik_flange_batch, R0w, R1w, pw, Rz, X_ET, lo, hi
            ),
        ),
        (
            "bisection, batched",
            f"W={W} (bisect_weights)",
            W,
            lambda: _bisect_loop(_old_slerp, _old_ik_flange_batch, R0w, R1w, pw, Rz, X_ET, lo, hi),
            lambda: _bisect_batch(R0w, R1w, pw, Rz, X_ET, 0.05),
        ),
        (
            "timing._pass (fwd)",
            f"N={n_path}",
            1,
            lambda: _old_pass(np.diff(Qp, axis=0), np.full(n_path - 1, 400.0), amax),
            lambda: timing._pass(np.diff(Qp, axis=0), np.full(n_path - 1, 400.0), amax),
        ),
        (
            "timing.time_parameterize",
            f"N={n_path}",
            1,
            lambda: _old_time_parameterize(Qp, Xp, QD_MAX, 3.0, 0.05, 0.5),
            lambda: timing.time_parameterize(Qp, Xp, QD_MAX, 3.0, 0.05, 0.5),
        ),
        (
            "timing._pass vs at-limit scan",
            f"N={n_path}, ramps",
            1,
            lambda: _prev_pass(D_ramp, U_ramp, amax),
            lambda: timing._pass(D_ramp, U_ramp, amax),
        ),
        (
            "timing._pass vs at-limit scan",
            f"N={n_path}, short ramps",
            1,
            lambda: _prev_pass(D_ramp, U_short, amax),
            lambda: timing._pass(D_ramp, U_short, amax),
        ),
        (
            "time_parameterize vs at-limit",
            f"N={n_path}, ramps",
            1,
            lambda: _old_time_parameterize(Qr, Xr, QD_MAX, 3.0, 0.05, 0.5, pass_fn=_prev_pass),
            lambda: timing.time_parameterize(Qr, Xr, QD_MAX, 3.0, 0.05, 0.5),
        ),
        (
            "interpolation.fit_spline",
            "2 knots",
            len(knots_2),
            lambda: [_old_fit_spline(Xk).pos.c for Xk in knots_2],
            lambda: [interpolation.fit_spline(Xk).pos.c for Xk in knots_2],
        ),
        (
            "fit_spline + sample_path",
            "2 knots",
            len(knots_2),
            lambda: _fit_and_sample(_old_fit_spline, knots_2),
            lambda: _fit_and_sample(interpolation.fit_spline, knots_2),
        ),
        (
            "fit_spline + sample_path",
            "3-11 knots",
            len(knots_n),
            lambda: _fit_and_sample(_old_fit_spline, knots_n),
            lambda: _fit_and_sample(interpolation.fit_spline, knots_n),
        ),
        (
            "joint_trajectory.unwrap_j6",
            f"N={n_path}",
            1,
            lambda: _old_unwrap_j6(Qj),
            lambda: joint_trajectory.unwrap_j6(Qj),
        ),
        (
            "waypoints._seg_dist",
            "3000 pts x 16 edges",
            5,
            lambda: [_old_seg_dist(pts, V, np.roll(V, -1, axis=0)) for V in polys],
            lambda: [waypoints._seg_dist(pts, V, np.roll(V, -1, axis=0)) for V in polys],
        ),
        (
            "waypoints.keepout_distance",
            f"{len(face)} pts x 5 rings",
            1,
            lambda: _old_keepout_distance(face, face_polys),
            lambda: waypoints.keepout_distance(face, face_polys),
        ),
        (
            "waypoints.coverage_path",
            f"3 regions, {len(face)}-pt cloud",
            3,
            lambda: _old_coverage_paths(regions, *cov_args),
            lambda: _coverage_paths(regions, *cov_args),
        ),
        (
            "waypoints gap-fill greedy",
            "2000 centres x 5000 points",
            1,
            lambda: _old_greedy_cover(cand, cloud, hit.copy(), 0.0095),
            lambda: waypoints._greedy_cover(cand, cloud, hit.copy(), 0.0095),
        ),
    ]
    print(
        f"{'function':30s} {'input':26s} {'old ms/call':>12s} {'new ms/call':>12s} "
        f"{'speed-up':>9s}  same"
    )
    for name, what, per, old, new in rows:
        t_new, out_new = _time(new, args.repeat)
        t_old, out_old = _time(old, args.repeat)
        if isinstance(out_old, list) and not isinstance(out_new, list):
            out_old = np.stack(out_old) if name.startswith("attitude") else out_old
        same = _same(
            tuple(out_old) if isinstance(out_old, list) else out_old,
            tuple(out_new) if isinstance(out_new, list) else out_new,
        )
        print(
            f"{name:30s} {what:26s} {t_old / per * 1e3:12.3f} {t_new / per * 1e3:12.3f} "
            f"{t_old / t_new:8.1f}x  {same}"
        )


if __name__ == "__main__":
    main()
