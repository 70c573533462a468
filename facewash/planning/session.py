"""The whole-face session: one timed, verified trajectory through every cleaning region.

Frames: {B} for poses (4x4, m), tool {T} z into the skin; joints rad; time s.

1. **Order** (:func:`order_regions`): the regions' order that minimises the estimated transit
   time (joint-space distance at the joint speed limits) from the pose where the capture
   ended, through every region (each from its approach stand-off to its retreat stand-off), to
   a rest pose: an exact Held-Karp search over the <= 9 regions.
2. **Transits** (:func:`plan_transit`): planned and verified like every other sample, with the
   region planner's own code (:class:`facewash.planning.trajectory_builder.TrajectoryBuilder`:
   straight Cartesian legs and lift-offs in a region's configuration, its clearance queries):
   a joint-space line between the two ends; else lift each end along its tool axis (in its
   region's configuration) and fly the joint-space line between the lifted poses; else go
   through the capture's end pose (lifted ends first). Every sample keeps the step bounds and
   the link-to-head clearance; nothing is left to execute time.
3. **Timing**: the regions keep their own timing (each starts and ends at rest); a transit is
   timed by :func:`facewash.planning.topp.time_optimal`, at ``tcp_speed`` where the brush is
   within ``near_face`` of the face and at up to ``tcp_speed_far`` elsewhere.
4. **Verification** (:func:`verify_session`): every sample of the concatenated trajectory:
   FK of the joints, joint limits, steps, joint speed, acceleration, TCP speed (on the skin and
   near the face ``tcp_speed``), the longest interval, one configuration inside each region,
   link-to-head clearance of the transits (the regions' samples were verified by their own
   region: the session is valid only if every region is), optionally of every sample.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from facewash.planning.interpolation import step_sizes
from facewash.planning.joint_trajectory import unwrap_j6
from facewash.planning.timing import finite_differences
from facewash.planning.topp import JERK_MAX, sample_jerk, speed_limited_durations, time_optimal
from facewash.robot.kinematics import config_flags, config_flags_batch, fk_flange_batch
from facewash.robot.rm65 import Q_LOWER, Q_UPPER, QD_MAX

if TYPE_CHECKING:
    from facewash.planning.config import PlanConfig
    from facewash.planning.region_planner import PlanContext

__all__ = [
    "Session",
    "TRANSIT",
    "NEAR_FACE",
    "TCP_SPEED_FAR",
    "transit_estimate",
    "order_regions",
    "plan_transit",
    "build_session",
    "verify_session",
    "session_summary",
]

TRANSIT = "transit"
# Brush-to-face distance (m, TCP to the nearest cloud point) within which the TCP keeps the
# face speed limit ``tcp_speed``; beyond it a transit may go up to TCP_SPEED_FAR (m/s).
NEAR_FACE = 0.05
TCP_SPEED_FAR = 0.25


@dataclass
class Session:
    """The session trajectory: ``t`` (N,) s from 0, ``X_BT`` (N,4,4), ``Q`` (N,6) rad,
    ``contact`` (N,) bool, ``region`` (N,) str (the region key, or ``"transit"``), ``order``
    the regions in execution order, ``valid`` and ``failures`` from :func:`verify_session`,
    ``metrics`` its figures (duration, contact_time, speed_limit_bound, ...)."""

    t: np.ndarray
    X_BT: np.ndarray
    Q: np.ndarray
    contact: np.ndarray
    region: np.ndarray
    order: list[str]
    valid: bool = False
    failures: list[str] = field(default_factory=list)
    metrics: dict[str, Any] = field(default_factory=dict)


def transit_estimate(
    qa: np.ndarray,
    qb: np.ndarray,
    qd_max: np.ndarray,
    X_ET: np.ndarray | None = None,
    tcp_speed: float | None = None,
) -> float:
    """Estimated transit time (s) of the joint-space line qa -> qb (rad): the largest joint
    change over its speed limit ``qd_max`` (rad/s); with the tool ``X_ET`` (4x4) and a TCP
    speed limit (m/s), at least the TCP's path length (17 points of the line) over it."""
    qa, qb = np.asarray(qa, float), np.asarray(qb, float)
    est = float(np.max(np.abs(qb - qa) / qd_max))
    if X_ET is not None and tcp_speed is not None:
        u = np.linspace(0.0, 1.0, 17)[:, None]
        p = (fk_flange_batch(qa[None] * (1 - u) + qb[None] * u) @ X_ET)[:, :3, 3]
        est = max(est, float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) / tcp_speed)
    return est


def order_regions(
    starts: dict[str, np.ndarray],
    ends: dict[str, np.ndarray],
    q_start: np.ndarray,
    q_rest: np.ndarray,
    qd_max: np.ndarray,
    penalty: dict[tuple[str, str], float] | None = None,
    estimate: Callable[[np.ndarray, np.ndarray], float] | None = None,
) -> list[str]:
    """The order of the regions (keys of ``starts``: first joints (6,), ``ends``: last joints)
    that minimises the summed :func:`transit_estimate` from ``q_start`` through every region to
    ``q_rest`` (exact: Held-Karp dynamic programming over subsets; ties keep the given order).
    ``penalty`` {(from, to): s} is added to those transits ("start" and "rest" name the ends),
    e.g. a large one for a transit found infeasible; ``estimate(qa, qb) -> s`` replaces
    :func:`transit_estimate` with the joint limits alone."""
    keys = list(starts)
    n = len(keys)
    if n == 0:
        return []
    pen = penalty or {}
    est = estimate or (lambda qa, qb: transit_estimate(qa, qb, qd_max))
    c0 = [est(q_start, starts[k]) + pen.get(("start", k), 0.0) for k in keys]
    cr = [est(ends[k], q_rest) + pen.get((k, "rest"), 0.0) for k in keys]
    cij = [[est(ends[a], starts[b]) + pen.get((a, b), 0.0) for b in keys] for a in keys]
    best: dict[tuple[int, int], tuple[float, int]] = {}
    for j in range(n):
        best[(1 << j, j)] = (c0[j], -1)
    for size in range(2, n + 1):
        for sub in itertools.combinations(range(n), size):
            mask = sum(1 << j for j in sub)
            for j in sub:
                prev = mask ^ (1 << j)
                best[(mask, j)] = min(
                    ((best[(prev, i)][0] + cij[i][j], i) for i in sub if i != j),
                    key=lambda v: v[0],
                )
    full = (1 << n) - 1
    j = min(range(n), key=lambda k: best[(full, k)][0] + cr[k])
    out, mask = [], full
    while j >= 0:
        out.append(keys[j])
        mask, j = mask ^ (1 << j), best[(mask, j)][1]
    return out[::-1]


@dataclass
class _Leg:
    Q: np.ndarray  # (n,6) rad
    ok: bool
    why: str = ""


def _builder(ctx, config):
    from facewash.planning.trajectory_builder import TrajectoryBuilder

    return TrajectoryBuilder(ctx, tuple(int(v) for v in config), np.eye(3), np.eye(3)[2])


def _tool_poses(Q: np.ndarray, cfg) -> np.ndarray:
    return fk_flange_batch(np.atleast_2d(Q)) @ cfg.tool.X_ET()


def _steps_ok(Q: np.ndarray, cfg) -> bool:
    """Every joint and TCP step of ``Q`` (n,6) within the plan's bounds."""
    if len(Q) < 2 or not np.all(np.isfinite(Q)):
        return len(Q) >= 1 and bool(np.all(np.isfinite(Q)))
    dp, dr = step_sizes(_tool_poses(Q, cfg))
    dq = np.max(np.abs(np.diff(Q, axis=0)))
    ip = cfg.interpolation
    ok = dq <= cfg.timing.max_joint_step + 1e-12
    return bool(ok and dp.max() <= ip.max_step + 1e-12 and dr.max() <= ip.max_rot_step + 1e-12)


def _joint_leg(qa: np.ndarray, qb: np.ndarray, ctx) -> _Leg:
    """A line in joint space from qa to qb (configurations may differ), sampled like the
    builder's joint transit (joint steps <= 0.8 max_joint_step, TCP steps within their
    bounds), every row's clearance checked with the builder's transit query."""
    cfg = ctx.cfg
    ip, tm = cfg.interpolation, cfg.timing
    n = max(2, int(math.ceil(np.max(np.abs(qb - qa)) / (0.8 * tm.max_joint_step))) + 1)
    u = np.linspace(0.0, 1.0, n)
    for _ in range(8):
        Q = qa[None] * (1 - u[:, None]) + qb[None] * u[:, None]
        dp, dr = step_sizes(_tool_poses(Q, cfg))
        over = (dp > ip.max_step) | (dr > ip.max_rot_step)
        if not np.any(over):
            break
        u = np.sort(np.concatenate([u, 0.5 * (u[:-1][over] + u[1:][over])]))
    clear = _builder(ctx, config_flags(qa))._clear_transit(Q)
    ok = bool(np.all(clear >= cfg.collision.clearance))
    return _Leg(Q, ok, "" if ok else "a link comes closer than the clearance to the head")


def _same_config_leg(qa: np.ndarray, qb: np.ndarray, ctx) -> _Leg:
    """The region planner's own transit between two poses of one configuration: a straight
    Cartesian line, else linear in joint space, else through a via pose (the builder's
    ``_sample``, with its checks)."""
    from facewash.planning.trajectory_builder import _Segment

    c = config_flags(qa)
    b = _builder(ctx, c)
    Xa, Xb = _tool_poses(qa, ctx.cfg)[0], _tool_poses(qb, ctx.cfg)[0]
    sg = _Segment([Xa, Xb], [qa, qb], False, "transit", ())
    b._sample(sg)
    Q = sg.Q
    # The builder's legs are solved separately: J6 on one turn across their junctions, as
    # its build does (the same poses, so the checks stay valid).
    Q = unwrap_j6(Q)
    ends = np.allclose(Q[0], qa, atol=1e-7) and np.allclose(Q[-1], qb, atol=1e-7)
    ok = not np.any(sg.bad) and ends and _steps_ok(Q, ctx.cfg)
    return _Leg(Q, bool(ok), "" if ok else "no collision-free transit in the configuration")


def _lift_leg(q: np.ndarray, h_max: float, ctx) -> _Leg:
    """Straight back along the tool axis from joints q, as far as feasible up to ``h_max``
    (m; the builder's lift-off: its height search and its sampled, checked Cartesian line)."""
    from facewash.planning.trajectory_builder import _Segment

    b = _builder(ctx, config_flags(q))
    X = _tool_poses(q, ctx.cfg)[0]
    h = b._lift_height(X, q, h_max)
    if h <= 0:
        return _Leg(q[None], False, "no feasible lift-off")
    sg = _Segment([X, b._lifted(X, h)], [q, q], False, "lift", ())
    b._sample_cartesian(sg)
    ok = not np.any(sg.bad) and np.allclose(sg.Q[0], q, atol=1e-7) and _steps_ok(sg.Q, ctx.cfg)
    return _Leg(sg.Q, bool(ok), "" if ok else "lift-off fails a check")


def _chain(legs: list[_Leg]) -> _Leg:
    Q = np.concatenate([lg.Q if i == 0 else lg.Q[1:] for i, lg in enumerate(legs)])
    bad = [lg.why for lg in legs if not lg.ok]
    return _Leg(Q, not bad, "; ".join(bad))


def _mid(qa: np.ndarray, qb: np.ndarray, ctx) -> _Leg:
    if tuple(config_flags(qa)) == tuple(config_flags(qb)):
        leg = _same_config_leg(qa, qb, ctx)
        if leg.ok:
            return leg
    return _joint_leg(qa, qb, ctx)


def plan_transit(
    qa: np.ndarray, qb: np.ndarray, ctx: PlanContext, q_via: np.ndarray | None = None
) -> tuple[np.ndarray, bool, str]:
    """Joints (n,6) rad from ``qa`` to ``qb`` (rows 0 and n-1 are qa and qb), whether every
    sample passed, and how the transit goes (see the module docstring; ``q_via`` (6,) or
    (V,6): poses a last-resort transit may go through, e.g. the capture's, which kept the
    camera away from the face)."""
    qa, qb = np.asarray(qa, float), np.asarray(qb, float)
    if np.max(np.abs(qb - qa)) < 1e-12:
        return np.stack([qa, qb]), True, "none"
    leg = _mid(qa, qb, ctx)
    if leg.ok:
        return leg.Q, True, "direct"
    tried = [leg.why]
    for h in (0.06, 0.12):
        la, lb = _lift_leg(qa, h, ctx), _lift_leg(qb, h, ctx)
        if not (la.ok and lb.ok):
            tried.append(la.why or lb.why)
            continue
        mid = _mid(la.Q[-1], lb.Q[-1], ctx)
        down = _Leg(lb.Q[::-1], True)
        leg = _chain([la, mid, down])
        if leg.ok:
            return leg.Q, True, f"lifted {h * 1e3:.0f} mm"
        tried.append(leg.why)
    vias = [] if q_via is None else [np.asarray(v, float) for v in q_via if np.size(v) == 6]
    if q_via is not None and np.ndim(q_via) == 1 and np.size(q_via) == 6:
        vias = [np.asarray(q_via, float)]
    la, lb = _lift_leg(qa, 0.06, ctx), _lift_leg(qb, 0.06, ctx)
    # Lifted first where the lift-off is feasible, else straight from the stand-off.
    up = [la] if la.ok else []
    down = [_Leg(lb.Q[::-1], True)] if lb.ok else []
    a0, b0 = (la.Q[-1] if la.ok else qa), (lb.Q[-1] if lb.ok else qb)
    for i, v in enumerate(vias):
        legs = [*up, _mid(a0, v, ctx), _mid(v, b0, ctx), *down]
        leg = _chain(legs)
        if leg.ok:
            return leg.Q, True, f"through via pose {i} (a capture pose)"
        tried.append(leg.why)
    return leg.Q, False, "no verified transit: " + "; ".join(dict.fromkeys(w for w in tried if w))


def _transit_speeds(X: np.ndarray, ctx, tcp_speed: float, far: float, near: float) -> np.ndarray:
    """Per-row TCP speed limit (m/s) of a transit: ``tcp_speed`` within ``near`` (m) of the
    cloud, ``far`` beyond."""
    d, _ = ctx.tree.query(X[:, :3, 3])
    return np.where(d < near, tcp_speed, far)


def _timed_transit(Q: np.ndarray, ctx, far: float, near: float, jerk_max: float):
    cfg = ctx.cfg
    tm = cfg.timing
    X = _tool_poses(Q, cfg)
    v = _transit_speeds(X, ctx, tm.tcp_speed, far, near)
    return time_optimal(
        Q,
        X,
        np.zeros(len(Q), bool),
        cfg.tool,
        QD_MAX * tm.qd_scale,
        tm.qdd_max,
        v,
        tm.tcp_rot_speed,
        jerk_max=jerk_max,
    )


def _order_and_transits(usable: dict, ctx, q0, qr, vias: list, rounds: int = 4):
    """The order (:func:`order_regions`) and its planned transits {(from, to): (Q, ok, how)};
    a transit that cannot be verified is penalised and the order searched again (up to
    ``rounds`` times), so an infeasible pair is avoided when another order allows it."""
    qd = QD_MAX * ctx.cfg.timing.qd_scale
    starts = {k: rp.Q[0] for k, rp in usable.items()}
    ends = {k: rp.Q[-1] for k, rp in usable.items()}
    joints = {**{("a", k): v for k, v in ends.items()}, **{("b", k): v for k, v in starts.items()}}
    joints[("a", "start")], joints[("b", "rest")] = q0, qr
    penalty: dict[tuple[str, str], float] = {}
    done: dict[tuple[str, str], tuple] = {}
    for _ in range(rounds):
        order = order_regions(starts, ends, q0, qr, qd, penalty)
        pairs = list(itertools.pairwise(["start", *order, "rest"]))
        for pr in pairs:
            if pr not in done:
                done[pr] = plan_transit(joints[("a", pr[0])], joints[("b", pr[1])], ctx, vias)
        bad = [pr for pr in pairs if not done[pr][1]]
        if not bad:
            break
        penalty.update({pr: 1e6 for pr in bad})
    return order, {pr: done[pr] for pr in pairs}


def _assemble(parts: list[tuple]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One trajectory (t, Q, contact, region) from timed parts (t from 0, Q, contact, name)
    that each start and end at rest. A part's first row repeats the previous part's last:
    it is held for a dwell as long as the longer of the two intervals around it, so the
    finite differences at the junction are those each part was verified with. Parts of one
    row (a transit between identical poses) are skipped."""
    ts, Qs, cs, rs = [], [], [], []
    t_end = 0.0
    for t, Q, c, name in parts:
        if len(t) < 2:
            continue
        dwell = max(float(np.diff(ts[-1])[-1]), float(t[1] - t[0])) if ts else 0.0
        ts.append(t_end + dwell + t)
        Qs.append(Q)
        cs.append(c)
        rs.append(np.full(len(t), name, dtype=object))
        t_end = float(ts[-1][-1])
    return np.concatenate(ts), np.concatenate(Qs), np.concatenate(cs), np.concatenate(rs)


def build_session(
    plans: dict,
    ctx: PlanContext,
    q_start: np.ndarray | None,
    q_rest: np.ndarray | None = None,
    tcp_speed_far: float = TCP_SPEED_FAR,
    near_face: float = NEAR_FACE,
    jerk_max: float = JERK_MAX,
    check_all: bool = False,
    q_via: np.ndarray | None = None,
) -> Session:
    """The session through the valid regions of ``plans`` ({key: RegionPlan}) with the
    planner's context ``ctx`` (``PlanContext``: cloud, KD-tree, clearance checker, config):
    from ``q_start`` (6,) rad (where the capture ended; None: start at the first region) to
    ``q_rest`` (default ``q_start``), verified by :func:`verify_session` (``check_all``: also
    the clearance of the regions' own samples, again). ``q_via`` (V,6) rad: more poses a
    transit may go through (after ``q_start``), e.g. the capture's anchor poses."""
    usable = {k: rp for k, rp in plans.items() if rp.valid and rp.samples >= 2}
    if not usable:
        e = np.zeros(0)
        return Session(
            e,
            np.zeros((0, 4, 4)),
            np.zeros((0, 6)),
            e.astype(bool),
            e.astype(object),
            [],
            False,
            ["no valid region to run"],
        )
    q0 = np.asarray(q_start if q_start is not None else next(iter(usable.values())).Q[0], float)
    qr = np.asarray(q_rest if q_rest is not None else q0, float)
    vias = [v for v in [q_start, *([] if q_via is None else list(q_via))] if v is not None]
    order, transits = _order_and_transits(usable, ctx, q0, qr, vias)
    parts = []
    for (_, b), (Qt, _, _) in transits.items():
        tp = _timed_transit(Qt, ctx, tcp_speed_far, near_face, jerk_max)
        parts.append((tp.t, tp.Q, np.zeros(len(tp.t), bool), TRANSIT))
        if b != "rest":
            rp = usable[b]
            parts.append((rp.t - rp.t[0], rp.Q, np.asarray(rp.contact, bool), b))
    t, Q, c, r = _assemble(parts)
    s = Session(t, _tool_poses(Q, ctx.cfg), Q, c, r, order)
    s.failures = [
        f"transit {a} -> {b}: {how}" for (a, b), (_, ok, how) in transits.items() if not ok
    ]
    left = [k for k in plans if k not in usable]
    if left:
        s.failures.append(f"regions left out (not valid): {', '.join(left)}")
    s.metrics = session_summary(s, ctx.cfg, tcp_speed_far, near_face, ctx)
    s.metrics["transits"] = [f"{a} -> {b}: {how}" for (a, b), (_, _, how) in transits.items()]
    configs = {k: p.config for k, p in plans.items()}
    s.failures += verify_session(s, configs, ctx, tcp_speed_far, near_face, check_all, jerk_max)
    s.valid = not s.failures
    return s


def _row_speed_limits(s: Session, ctx, far: float, near: float) -> np.ndarray:
    """Per-interval TCP speed limit (m/s): ``tcp_speed`` on the regions' rows (their own
    limit everywhere) and on transit rows within ``near`` of the face, ``far`` elsewhere."""
    v = np.full(len(s.t), ctx.cfg.timing.tcp_speed)
    tr = s.region == TRANSIT
    if np.any(tr):
        v[tr] = _transit_speeds(s.X_BT[tr], ctx, ctx.cfg.timing.tcp_speed, far, near)
    return np.minimum(v[:-1], v[1:])


def session_summary(
    s: Session, cfg: PlanConfig, far: float, near: float, ctx: PlanContext
) -> dict[str, Any]:
    """The session's figures: ``duration``, ``contact_time`` (s with the brush on the skin),
    ``contact_share``, ``speed_limit_bound`` (s; every interval at its speed-limited
    duration), ``duration_ratio``, ``transit_time``, ``longest_sample`` (s),
    ``max_joint_jerk`` (rad/s^3), ``max_joint_acceleration`` (rad/s^2), ``samples``."""
    n = len(s.t)
    if n < 2:
        return {"duration": 0.0, "contact_time": 0.0, "samples": n}
    tm = cfg.timing
    dt = np.diff(s.t)
    both = s.contact[:-1] & s.contact[1:]
    tr = (s.region[:-1] == TRANSIT) | (s.region[1:] == TRANSIT)
    lim = _row_speed_limits(s, ctx, far, near)
    bound = float(
        np.sum(speed_limited_durations(s.Q, s.X_BT, QD_MAX * tm.qd_scale, lim, tm.tcp_rot_speed))
    )
    _, a = finite_differences(s.t, s.Q)
    dur = float(s.t[-1] - s.t[0])
    return {
        "duration": dur,
        "contact_time": float(np.sum(dt[both])),
        "contact_share": float(np.sum(dt[both]) / dur) if dur > 0 else 0.0,
        "speed_limit_bound": bound,
        "duration_ratio": dur / bound if bound > 0 else 1.0,
        "transit_time": float(np.sum(dt[tr])),
        "longest_sample": float(dt.max()),
        "max_joint_jerk": float(np.max(np.abs(sample_jerk(s.t, s.Q)))) if n > 2 else 0.0,
        "max_joint_acceleration": float(np.max(np.abs(a))),
        "samples": int(n),
    }


def verify_session(
    s: Session,
    configs: dict[str, tuple[int, int, int]],
    ctx: PlanContext,
    far: float,
    near: float,
    check_all: bool = False,
    jerk_max: float = JERK_MAX,
) -> list[str]:
    """The checks every sample of the session passes (see the module docstring; ``jerk_max``
    rad/s^3 the comfort bound on the finite-difference joint jerk); returns the failures
    (empty = valid). ``configs`` the arm configuration of each region by key."""
    cfg = ctx.cfg
    ip, tm = cfg.interpolation, cfg.timing
    f: list[str] = []
    if len(s.t) < 2:
        return ["no session trajectory"]
    dt = np.diff(s.t)
    if np.any(dt <= 0):
        f.append("times not strictly increasing")
    if np.max(np.abs(_tool_poses(s.Q, cfg) - s.X_BT)) > 1e-9:
        f.append("pose columns disagree with FK of the joints")
    if np.any((s.Q < Q_LOWER - 1e-9) | (s.Q > Q_UPPER + 1e-9)):
        f.append("samples beyond the joint limits")
    dp, dr = step_sizes(s.X_BT)
    dq = np.max(np.abs(np.diff(s.Q, axis=0)), axis=1)
    for name, v, b in (
        ("translation", dp, ip.max_step),
        ("rotation", dr, ip.max_rot_step),
        ("joint", dq, tm.max_joint_step),
    ):
        if np.max(v) > b + 1e-9:
            f.append(f"{int(np.sum(v > b + 1e-9))} {name} steps above the bound")
    v, a = finite_differences(s.t, s.Q)
    if np.max(np.abs(v) / QD_MAX) > tm.qd_scale + 1e-6:
        f.append(f"joint speed {np.max(np.abs(v) / QD_MAX):.3f} of the limit > qd_scale")
    if np.max(np.abs(a)) > tm.qdd_max * (1 + 1e-6):
        f.append(f"joint acceleration {np.max(np.abs(a)):.2f} rad/s^2 > qdd_max")
    jerk = np.max(np.abs(sample_jerk(s.t, s.Q))) if len(s.t) > 2 else 0.0
    if jerk > jerk_max * (1 + 1e-6):
        f.append(f"joint jerk {jerk:.0f} rad/s^3 > {jerk_max:.0f}")
    spd = dp / dt
    lim = _row_speed_limits(s, ctx, far, near)
    if np.any(spd > lim * (1 + 1e-6)):
        f.append(f"{int(np.sum(spd > lim * (1 + 1e-6)))} intervals above their TCP speed limit")
    if np.max(dt) > 0.05 + 1e-9:
        f.append(f"longest sample {np.max(dt) * 1e3:.0f} ms > 50 ms")
    flags = config_flags_batch(s.Q)
    for k in s.order:
        rows = s.region == k
        if np.any(np.any(flags[rows] != np.asarray(configs[k]), axis=1)):
            f.append(f"{k}: samples off the region's configuration")
    rows = np.ones(len(s.t), bool) if check_all else s.region == TRANSIT
    if np.any(rows):
        c = ctx.checker.check_path(s.Q[rows], cfg.collision.clearance + 0.002)
        if np.any(c < cfg.collision.clearance):
            f.append(
                f"{int(np.sum(c < cfg.collision.clearance))} samples with link-to-head "
                f"clearance < {cfg.collision.clearance * 1e3:.0f} mm"
            )
    return f
