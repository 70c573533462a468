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


def _rates_batch(
    D: np.ndarray, Dp: np.ndarray, xp: np.ndarray, rest: np.ndarray, hi: np.ndarray, amax: float
) -> np.ndarray:
    """:func:`_largest_rate` for B segments at once, the same floating-point operations on
    arrays: ``D`` (B,6) the segments' joint changes, ``Dp`` (B,6) and ``xp`` (B,) the previous
    segment's joint changes and rate (unused where ``rest`` (B,) is set: the segment starts from
    rest), ``hi`` (B,) the velocity-limited rates (segments/s). The candidates are the roots
    :func:`_largest_rate` computes; its descending scan accepts the largest candidate x whose
    shrunk rate x (1 - 1e-9), else x (1 - 1e-6), is feasible, and so does this. Rows that no
    candidate serves (only very slow motion is left) are finished by :func:`_largest_rate`.
    The caller silences numpy's divide / invalid warnings (inf and NaN roots are dropped)."""
    p = 1.0 / xp
    p[rest] = 0.0
    C = Dp * xp[:, None]
    C[rest] = 0.0
    inv = 1.0 / hi
    tau = 0.5 * (p + inv)
    tau[rest] = inv[rest]
    lim = amax * tau * (1 + 1e-9) + 1e-15
    out = hi.copy()
    todo = np.flatnonzero(~(np.abs(D * hi[:, None] - C) <= lim[:, None]).all(axis=1))
    if len(todo) == 0:
        return out
    D, C, p, rest, hi = D[todo], C[todo], p[todo], rest[todo], hi[todo]
    half = np.where(rest, 1.0, 0.5)
    c0 = (-amax * half)[:, None]
    A2 = np.concatenate([D, -D], axis=1)  # sgn * d_j for sgn = +1, -1
    B1 = np.concatenate([-C, C], axis=1) - (amax * half * p)[:, None]  # -sgn * c_j - amax half pp
    disc = B1 * B1 - 4 * A2 * c0
    sq = np.sqrt(disc)  # NaN where disc < 0: those roots drop out below
    den = 2 * A2
    R1 = (-B1 - sq) / den
    R2 = (-B1 + sq) / den
    lin = np.abs(A2) < 1e-15
    if lin.any():  # a linear bound: one root, none if its slope vanishes too
        R1 = np.where(lin, np.where(np.abs(B1) > 1e-15, -c0 / B1, np.nan), R1)
        R2[lin] = np.nan
    X = np.concatenate([R1, R2], axis=1)
    X[~((X > 0) & (X < hi[:, None]))] = np.nan
    # Feasibility of the shrunk candidates (b,K): _feasible on every entry.
    De, Ce = D[:, None, :], C[:, None, :]
    pe, re, any_rest = p[:, None], rest[:, None], bool(rest.any())

    def feasible(Y: np.ndarray) -> np.ndarray:
        iy = 1.0 / Y
        t = np.where(re, iy, 0.5 * (pe + iy)) if any_rest else 0.5 * (pe + iy)
        lm = amax * t * (1 + 1e-9) + 1e-15
        return (np.abs(De * Y[..., None] - Ce) <= lm[..., None]).all(axis=2)

    Y1 = X * (1 - 1e-9)
    f1 = feasible(Y1)  # False on NaN candidates
    best = np.max(np.where(f1, X, -np.inf), axis=1)
    rows = np.arange(len(todo))
    ans = Y1[rows, np.argmax(np.where(f1, X, -np.inf), axis=1)]
    # A larger candidate whose first shrink fails may still pass at the second one.
    hr, hk = np.nonzero(X > best[:, None])
    if len(hr):
        Xh = X[hr, hk]
        Y2 = Xh * (1 - 1e-6)
        iy = 1.0 / Y2
        t = np.where(rest[hr], iy, 0.5 * (p[hr] + iy))
        lm = amax * t * (1 + 1e-9) + 1e-15
        f2 = (np.abs(D[hr] * Y2[:, None] - C[hr]) <= lm[:, None]).all(axis=1)
        if f2.any():
            r2, x2, y2 = hr[f2], Xh[f2], Y2[f2]
            order = np.lexsort((x2, r2))  # per row, the largest such candidate last
            r2, x2, y2 = r2[order], x2[order], y2[order]
            last = np.r_[r2[1:] != r2[:-1], True]
            ans[r2[last]] = y2[last]
            best[r2[last]] = x2[last]
    out[todo] = ans
    for i in np.flatnonzero(~np.isfinite(best)):  # the halving fallback, on python floats
        c_i = [0.0] * D.shape[1] if rest[i] else C[i].tolist()
        p_i = None if rest[i] else float(p[i])
        out[todo[i]] = _largest_rate(D[i].tolist(), c_i, p_i, amax, float(hi[i]))
    return out


def _passes(D: np.ndarray, U: np.ndarray, start: np.ndarray, amax: float) -> np.ndarray:
    """Forward passes of the discrete speed profile (see :func:`_pass`) over one or more
    sequences laid end to end: segment i follows segment i-1 unless ``start[i]`` (then rest).

    Each rate is a function of the previous one only, x_i = F_i(x_{i-1}); the sequential scan
    is replaced by a fixed-point sweep that evaluates many segments per numpy call: every rate
    starts at its limit U_i (consistent wherever U_i is feasible after U_{i-1}), the
    inconsistent segments are re-evaluated together, and a segment whose rate changed makes
    its successor inconsistent. The lowest inconsistent segment always becomes final, so this
    ends, in as many rounds as the longest run of acceleration-limited segments; a fixed point
    of x_i = F_i(x_{i-1}) is the sequential scan's result (the same F, the same floats). The
    last few inconsistent segments are finished by a scan on python floats."""
    Da = np.asarray(D, dtype=float)
    Ua = np.asarray(U, dtype=float)
    n = len(Ua)
    if n == 0:
        return np.zeros(0)
    st = np.asarray(start, dtype=bool).copy()
    st[0] = True
    prv = np.arange(n) - 1
    prv[st] = 0
    # at_hi[i]: U_i is feasible after the previous segment ran at its own limit (after rest at
    # a start): the same floating-point operations as _feasible.
    inv = 1.0 / Ua
    tau = np.where(st, inv, 0.5 * (inv[prv] + inv))
    lim = amax * tau * (1 + 1e-9) + 1e-15
    c = np.where(st[:, None], 0.0, Da[prv] * Ua[prv, None])
    at_hi = np.all(np.abs(Da * Ua[:, None] - c) <= lim[:, None], axis=1)
    amax = float(amax)
    x = Ua.copy()
    # incons[i]: x_i was not computed from the current x_{i-1}. Only the fronts (inconsistent
    # segments whose predecessor is consistent) are evaluated: a segment behind an
    # inconsistent one would be evaluated again once its predecessor changes.
    incons = ~at_hi
    fronts = np.flatnonzero(incons & (st | ~incons[prv]))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        while len(fronts) > _SCALAR_BELOW:
            xp = x[prv[fronts]]
            rest = st[fronts]
            keep = at_hi[fronts] & (rest | (xp == Ua[prv[fronts]]))
            new = Ua[fronts]
            ev = ~keep
            if np.any(ev):
                rows = fronts[ev]
                new[ev] = _rates_batch(Da[rows], Da[prv[rows]], xp[ev], rest[ev], Ua[rows], amax)
            changed = new != x[fronts]
            x[fronts] = new
            incons[fronts] = False
            # The next fronts are the successors that are inconsistent now: made so by a
            # change, or inconsistent already behind this front.
            succ = fronts + 1
            inside = succ < n
            succ, changed = succ[inside], changed[inside]
            follows = ~st[succ]
            succ, changed = succ[follows], changed[follows]
            incons[succ[changed]] = True
            fronts = succ[incons[succ]]
    left = np.flatnonzero(incons)
    if len(left):
        _scan(Da, Ua, st, at_hi, x, left, amax)
    return x


# Below this many inconsistent segments a round of array operations costs more than scanning
# them on python floats.
_SCALAR_BELOW = 10


def _scan(
    D: np.ndarray,
    U: np.ndarray,
    st: np.ndarray,
    at_hi: np.ndarray,
    x: np.ndarray,
    dirty: np.ndarray,
    amax: float,
) -> None:
    """Finish :func:`_passes` in place, on python floats: from each inconsistent segment
    (ascending) re-evaluate forward while the rates change."""
    n = len(U)
    Ul, xl, stl, ahl = U.tolist(), x.tolist(), st.tolist(), at_hi.tolist()
    zeros = [0.0] * D.shape[1]
    reached = -1  # segments up to here were evaluated after their predecessor's last change
    for i in sorted(dirty.tolist()):
        if i <= reached:
            continue
        d_prev = None  # D[i - 1] as a list, when the previous step made it
        while True:
            d_i = None
            if stl[i]:
                if ahl[i]:
                    xi = Ul[i]
                else:
                    d_i = D[i].tolist()
                    xi = _largest_rate(d_i, zeros, None, amax, Ul[i])
            else:
                x_prev = xl[i - 1]
                if ahl[i] and x_prev == Ul[i - 1]:
                    xi = Ul[i]
                else:
                    if d_prev is None:
                        d_prev = D[i - 1].tolist()
                    d_i = D[i].tolist()
                    c_i = [dj * x_prev for dj in d_prev]
                    xi = _largest_rate(d_i, c_i, 1.0 / x_prev, amax, Ul[i])
            changed = xi != xl[i]
            xl[i] = xi
            reached = i
            if not changed or i + 1 >= n or stl[i + 1]:
                break
            i += 1
            d_prev = d_i
    x[:] = xl


def _pass(D: np.ndarray, U: np.ndarray, amax: float) -> np.ndarray:
    """One forward pass of the discrete speed profile: segment rates u (N-1,) (segments/s),
    u_i <= U_i, each as large as the acceleration bound at its start sample allows given
    u_{i-1} (rest before the first segment). ``D`` (N-1,6) the joint change per segment.

    Sequential by definition; computed by :func:`_passes` (which evaluates the segments that
    are not simply at their velocity limit many at a time, the same result)."""
    start = np.zeros(len(U), bool)
    return _passes(D, U, start, amax)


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
    # The forward pass (from rest) and the backward one (to rest, the reversed path from rest)
    # in one sweep: two sequences laid end to end.
    m = len(U)
    start = np.zeros(2 * m, bool)
    start[m] = True
    u = _passes(np.vstack([D, -D[::-1]]), np.concatenate([U, U[::-1]]), start, a)
    uf, ub = u[:m], u[m:][::-1]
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
