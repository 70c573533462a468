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

Speed: the rotation conversions call scipy's compiled rotation kernels directly (the same
kernels ``scipy.spatial.transform.Rotation`` runs, without its per-call array-API overhead),
so the results are the ones ``Rotation`` / ``Slerp`` give, at a fraction of the cost;
:func:`slerp_batch` interpolates many pairs in one call and :func:`bisect_weights` bisects
many waypoints with one feasibility call per step. :func:`ladder_dp` computes all edge costs in
one batch. All of these give exactly the results of the one-at-a-time formulations.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

try:  # scipy's compiled rotation kernels (what Rotation runs for numpy input)
    from scipy.spatial.transform import _rotation_cy as _cy
except ImportError:  # pragma: no cover - other scipy layouts: the public API, same results
    _cy = None

__all__ = [
    "rot_z",
    "align_z",
    "slerp",
    "slerp_batch",
    "bisect_weight",
    "bisect_weights",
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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of 3-vectors (a (3,), b (3,) or (N,3)): the same products and differences
    (so the same bits) without its generic-axis overhead (~40 us a call)."""
    a0, a1, a2 = (float(v) for v in a)
    if b.ndim == 1:
        b0, b1, b2 = (float(v) for v in b)
        return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.column_stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _rotvec_matrices(rv: np.ndarray) -> np.ndarray:
    """Rotation matrices (N,3,3) of rotation vectors (N,3) (rad), as ``Rotation.from_rotvec``."""
    if _cy is None:
        return Rotation.from_rotvec(rv).as_matrix()
    return np.asarray(_cy.as_matrix(_cy.from_rotvec(rv, degrees=False)))


def _slerp_rows(R0: np.ndarray, R1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Slerp of rotation pairs (N,3,3), (N,3,3) at weights (N,) in (0, 1), row by row the same
    operations as ``Slerp([0, 1], [R0, R1])([w])``: quaternions of both ends, the relative
    rotation vector, scaled by w, composed onto R0 and renormalised."""
    if _cy is None:
        return np.stack(
            [
                Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([a, b])))([x]).as_matrix()[0]
                for a, b, x in zip(R0, R1, w, strict=True)
            ]
        )
    # Rotation matrices from our own products are orthonormal to round-off, for which the
    # validated and the unvalidated conversions agree (the validation projects onto SO(3)).
    q0 = _cy.from_matrix(R0, assume_valid=True)
    q1 = _cy.from_matrix(R1, assume_valid=True)
    rel = _cy.from_quat(_cy.compose_quat(_cy.inv(q0), q1), normalize=True, copy=False)
    # Slerp's weight on the [0, 1] interval: (w - 0) / (1 - 0).
    alpha = (np.asarray(w, dtype=float) - 0.0) / 1.0
    qr = _cy.from_rotvec(np.asarray(_cy.as_rotvec(rel, degrees=False)) * alpha[:, None])
    out = _cy.from_quat(_cy.compose_quat(q0, qr), normalize=True, copy=False)
    return np.asarray(_cy.as_matrix(out))


def _kernels_agree() -> bool:
    """The compiled kernels, called as above, give what Rotation / Slerp give (checked once at
    import on a few rotations; any other scipy falls back to the public API)."""
    try:
        rng = np.random.default_rng(0)
        R = Rotation.random(6, random_state=rng).as_matrix()
        w = np.array([0.1, 0.5, 0.9])
        ref = np.stack(
            [
                Slerp([0.0, 1.0], Rotation.from_matrix(R[i : i + 2]))([x]).as_matrix()[0]
                for i, x in zip((0, 2, 4), w, strict=True)
            ]
        )
        rv = rng.normal(size=(4, 3))
        return bool(
            np.array_equal(_slerp_rows(R[0::2], R[1::2], w), ref)
            and np.array_equal(_rotvec_matrices(rv), Rotation.from_rotvec(rv).as_matrix())
        )
    except Exception:  # pragma: no cover - a changed private signature
        return False


if _cy is not None and not _kernels_agree():  # pragma: no cover
    _cy = None


def align_z(R_ref: np.ndarray, z_target: np.ndarray) -> np.ndarray:
    """``R`` with ``R[:, 2] = z_target`` (unit, {B}) reached from ``R_ref`` by the smallest
    rotation (about ``z_ref x z_target``)."""
    z0 = R_ref[:, 2]
    z1 = np.asarray(z_target, dtype=float)
    z1 = z1 / np.linalg.norm(z1)
    axis = _cross(z0, z1)
    s = np.linalg.norm(axis)
    c = float(np.clip(z0 @ z1, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return R_ref.copy()
        # Opposite: turn pi about the reference x axis.
        return _rotvec_matrices((np.pi * R_ref[:, 0])[None])[0] @ R_ref
    return _rotvec_matrices((axis / s * np.arctan2(s, c))[None])[0] @ R_ref


def slerp(R0: np.ndarray, R1: np.ndarray, w: float) -> np.ndarray:
    """Spherical linear interpolation between rotations R0 (w = 0) and R1 (w = 1)."""
    if w <= 0.0:
        return R0.copy()
    if w >= 1.0:
        return R1.copy()
    if w != w:
        raise ValueError("slerp: the weight w is NaN")
    return _slerp_rows(np.asarray(R0, dtype=float)[None], np.asarray(R1, dtype=float)[None], [w])[0]


def slerp_batch(R0: np.ndarray, R1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """:func:`slerp` of many pairs at once: rotations (N,3,3) and (N,3,3), weights (N,) ->
    (N,3,3); row i equals ``slerp(R0[i], R1[i], w[i])`` (R0 where w <= 0, R1 where w >= 1)."""
    R0 = np.asarray(R0, dtype=float)
    R1 = np.asarray(R1, dtype=float)
    w = np.asarray(w, dtype=float)
    if R0.ndim != 3 or R0.shape[1:] != (3, 3) or R1.shape != R0.shape or w.shape != R0.shape[:1]:
        raise ValueError(
            f"slerp_batch: expected (N,3,3), (N,3,3), (N,), got {R0.shape}, {R1.shape}, {w.shape}"
        )
    if np.isnan(w).any():
        raise ValueError(f"slerp_batch: NaN weights at rows {np.flatnonzero(np.isnan(w))[:5]}")
    out = np.where((w <= 0.0)[:, None, None], R0, R1)
    mid = np.flatnonzero((w > 0.0) & (w < 1.0))
    if len(mid):
        out[mid] = _slerp_rows(R0[mid], R1[mid], w[mid])
    return out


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
    e = _cross(z, d)
    a = 2.0 * np.pi * np.arange(n_dirs) / n_dirs
    t = np.cos(a)[:, None] * d + np.sin(a)[:, None] * e  # tilt directions (unit, perp. to z)
    axis = _cross(z, t)  # turning z about these axes by +tilt moves it towards t
    return _rotvec_matrices(tilt * axis) @ R1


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


def bisect_weights(
    feasible: Callable[[np.ndarray, np.ndarray], np.ndarray], n: int, eps: float = 0.01
) -> np.ndarray:
    """:func:`bisect_weight` for ``n`` independent problems at once.

    ``feasible(idx, w)`` gets problem indices (M,) int and weights (M,) and returns (M,) bool.
    Returns (n,) weights: problem i gets exactly ``bisect_weight(lambda w: feasible([i], [w])
    [0], eps)``, NaN for ``None``. Every problem bisects the same intervals (all start from
    [0, 1] and halve), so a step asks ``feasible`` once for all the problems still open."""
    out = np.full(n, np.nan)
    idx = np.arange(n)
    ok1 = np.asarray(feasible(idx, np.ones(n)), dtype=bool)
    out[ok1] = 1.0
    idx = idx[~ok1]
    if len(idx):
        ok0 = np.asarray(feasible(idx, np.zeros(len(idx))), dtype=bool)
        idx = idx[ok0]
    lo, hi = np.zeros(len(idx)), np.ones(len(idx))
    while len(idx) and hi[0] - lo[0] > eps:
        mid = 0.5 * (lo + hi)
        f = np.asarray(feasible(idx, mid), dtype=bool)
        lo = np.where(f, mid, lo)
        hi = np.where(f, hi, mid)
    out[idx] = lo
    return out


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

    Layers without a feasible rung are skipped (the chain continues from the last reachable
    one). The edge costs of all layer pairs are computed in one batch; only the recursion over
    the layers is sequential.
    """
    Q = np.asarray(Q, dtype=float)
    W = len(Q)
    if W == 0:
        return np.zeros(0, int), 0.0
    feas = np.all(np.isfinite(Q), axis=2)
    pair_of, edge, masked = _ladder_edges(Q, feas, np.asarray(psi, float), rot_weight, max_jump)
    if start_q is not None:
        d0 = np.max(np.abs(Q[0] - start_q), axis=1)
        cost = np.where(feas[0], np.nan_to_num(d0, nan=np.inf), np.inf)
    else:
        cost = np.where(feas[0], 0.0, np.inf)
    cost, back, last_ok = _ladder_forward(feas, cost, pair_of, edge, masked)
    if last_ok < 0 or not np.isfinite(cost).any():
        return np.full(W, -1, dtype=int), np.inf
    k = int(np.argmin(cost))
    return _ladder_backtrack(feas, back, last_ok, k), float(cost[k])


def _ladder_edges(Q, feas, psi, rot_weight: float, max_jump: float):
    """The edges (prev, i) between each reachable layer after the first and the reachable
    layer before it: {i: edge index}, their costs (P,K,K) and the costs with jumps beyond
    ``max_jump`` forbidden (inf)."""
    any_feas = np.any(feas, axis=1).tolist()
    dpsi = np.abs(np.angle(np.exp(1j * (psi[:, None] - psi[None, :]))))
    pairs = []
    prev = 0 if any_feas[0] else -1
    for i in range(1, len(Q)):
        if any_feas[i]:
            if prev >= 0:
                pairs.append((prev, i))
            prev = i
    pair_of = {i: n for n, (_, i) in enumerate(pairs)}
    if not pairs:
        return pair_of, None, None
    dq = _max_abs_change(Q, np.array(pairs))  # (P, K, K), NaN where a rung is out
    np.nan_to_num(dq, copy=False, nan=np.inf)
    edge = dq + rot_weight * dpsi
    return pair_of, edge, np.where(dq <= max_jump, edge, np.inf)


def _ladder_forward(feas, cost, pair_of, edge, masked):
    """The DP over the layers from the first layer's ``cost`` (K,): the last costs, the back
    pointers (W,K) (-1: no predecessor) and the last reachable layer (-1: none)."""
    W, K = feas.shape
    INF = np.inf
    infeas = ~feas
    any_feas = np.any(feas, axis=1).tolist()
    all_feas = np.all(feas, axis=1).tolist()
    cols = np.arange(K)
    back = np.full((W, K), -1, dtype=int)
    last_ok = 0 if any_feas[0] else -1
    cost_finite = bool(np.isfinite(cost).any())
    for i in range(1, W):
        if not any_feas[i]:
            continue  # an unreachable layer is skipped: the previous costs carry over
        n = pair_of.get(i)
        if n is None or not cost_finite:
            cost = np.where(feas[i], 0.0, INF)
            cost_finite = True
        else:
            # Costs are finite or +inf (never NaN): a finite total exists iff a column
            # minimum is.
            total = cost[:, None] + masked[n]
            best_prev = total.argmin(axis=0)
            new = total[best_prev, cols]
            if not np.isfinite(new).any():
                total = cost[:, None] + edge[n] + 10.0  # forced jump, heavily penalised
                best_prev = total.argmin(axis=0)
                new = total[best_prev, cols]
            if not all_feas[i]:
                out = infeas[i]
                new[out] = INF
                best_prev[out] = -1
            back[i] = best_prev
            cost = new
            cost_finite = bool(np.isfinite(new).any())
        last_ok = i
    return cost, back, last_ok


def _ladder_backtrack(feas, back, last_ok: int, k: int) -> np.ndarray:
    """The chosen rung per layer (W,) (-1: unreachable layer), from rung ``k`` of the last
    reachable layer ``last_ok`` back along the pointers ``back``."""
    any_feas = np.any(feas, axis=1).tolist()
    choice = np.full(len(feas), -1, dtype=int)
    i = last_ok
    while i >= 0:
        if not any_feas[i]:
            i -= 1
            continue
        choice[i] = k
        kp = back[i, k]
        i -= 1
        while i >= 0 and not any_feas[i]:
            i -= 1
        if i < 0:
            break
        if kp < 0:
            # Restarted chain (no finite predecessor): pick the best rung of the earlier layer.
            kp = int(np.flatnonzero(feas[i])[0])
        k = int(kp)
    return choice


def _max_abs_change(Q: np.ndarray, pairs: np.ndarray, block: int = 256) -> np.ndarray:
    """(P, K, K) max over joints of |Q[a, k] - Q[b, l]| for layer pairs (a, b) = pairs[p] of
    ``Q`` (W,K,J); NaN where either rung has a NaN. One joint at a time on whole blocks (exact:
    subtraction, abs and max round the same way in any order)."""
    Qt = np.ascontiguousarray(np.moveaxis(Q, 2, 0))  # (J, W, K)
    P, K, J = len(pairs), Q.shape[1], Q.shape[2]
    out = np.empty((P, K, K))
    for s in range(0, P, block):
        ab = pairs[s : s + block]
        A, B = Qt[:, ab[:, 0], :, None], Qt[:, ab[:, 1], None, :]
        dq = out[s : s + block]
        np.subtract(A[0], B[0], out=dq)
        np.abs(dq, out=dq)
        tmp = np.empty_like(dq)
        for j in range(1, J):
            np.subtract(A[j], B[j], out=tmp)
            np.abs(tmp, out=tmp)
            np.maximum(dq, tmp, out=dq)
    return out
