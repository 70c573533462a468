"""Plan one cleaning region (``ours``): coverage raster -> attitudes -> splines -> verified joints.

Frames: everything in the arm base {B}; tool {T} z into the skin; m, rad, s.

1. Waypoints: boustrophedon raster on the region surface, outside the keep-out zones
   (:func:`facewash.planning.waypoints.coverage_path`).
2. Normals: growing-ball PCA on the fused cloud, oriented against the anchor camera's z.
3. Attitudes: the initial attitude is the anchor view's camera attitude; the ideal one turns it
   minimally so z_T = -n. The brush is round, so the rotation psi about z_T is free: each
   waypoint gets ``z_samples`` rungs; a rung is feasible when the IK has a solution within
   limits in the region's configuration and the links keep their clearance. If no rung of the
   ideal attitude is feasible, the Slerp weight towards the ideal is bisected (largest weight
   with a feasible rung). Dynamic programming over the ladder picks the rungs with the least
   joint motion.
4. Each contact piece is a C2 SE(3) spline; approach / retreat / hops are straight moves along
   the tool axis. Samples keep every step within the bounds.
5. Every sample gets its IK in the region's configuration; failing samples (no IK, another
   configuration, a joint jump, or a clearance violation) are repaired: first the free z
   rotation, then attitude bisection towards the initial attitude at that sample, then the
   repaired pose becomes a knot and the piece is re-splined; repeat.
6. Time parameterisation and verification (:mod:`facewash.planning.verify`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from facewash.planning.attitude import align_z, bisect_weight, ladder_dp, rot_z, slerp
from facewash.planning.config import PlanConfig
from facewash.planning.interpolation import fit_spline, sample_path
from facewash.planning.joint_trajectory import ALL_CONFIGS, sample_failures, unwrap_j6
from facewash.planning.normals import estimate_normals
from facewash.planning.result import RegionPlan
from facewash.planning.timing import time_parameterize
from facewash.planning.verify import region_metrics, verify_region
from facewash.planning.waypoints import coverage_path, keepout_distance
from facewash.robot.kinematics import config_flags_batch, fk_flange_batch, ik_flange_batch
from facewash.robot.rm65 import QD_MAX
from facewash.robot.transforms import invert, make_pose

_DEBUG = False
__all__ = ["RegionInput", "PlanContext", "cleanable_mask", "plan_region_ours", "ik_nodes"]


@dataclass
class RegionInput:
    """What the planner needs of one cleaning region (all in {B}, m).

    ``points_B`` (N,3) the region's surface points; ``keepouts_B`` keep-out polygons (M,3);
    ``R_init`` (3,3) the initial tool attitude (the anchor view's camera attitude);
    ``view_dir_B`` (3,) that camera's z axis (orients normals outward); ``config_hint`` the
    anchor pose's (shoulder, elbow, wrist), preferred when it is (nearly) as good as the best;
    ``landmarks_B`` (L,3) the region's landmarks (the method's waypoints).
    """

    name: str
    points_B: np.ndarray
    keepouts_B: list[np.ndarray]
    R_init: np.ndarray
    view_dir_B: np.ndarray
    config_hint: tuple[int, int, int] | None = None
    landmarks_B: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


@dataclass
class PlanContext:
    """Shared by all regions of one plan: the fused cloud (N,3) with outward normals (N,3) in
    {B}, its KD-tree, a clearance checker (``check_path(Q) -> (N,)`` m) and the config."""

    cloud_B: np.ndarray
    cloud_normals_B: np.ndarray
    checker: object
    cfg: PlanConfig
    tree: cKDTree | None = None

    def __post_init__(self) -> None:
        if self.tree is None:
            self.tree = cKDTree(self.cloud_B)


def cleanable_mask(points_B: np.ndarray, keepouts_B: list[np.ndarray], margin: float):
    """(N,) bool: region points at least ``margin`` (m) from every keep-out polygon."""
    if not keepouts_B:
        return np.ones(len(points_B), bool)
    return keepout_distance(points_B, keepouts_B) >= margin


def _poses(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(K,4,4) poses from rotations (K,3,3) and one position (3,)."""
    X = np.broadcast_to(np.eye(4), (len(R), 4, 4)).copy()
    X[:, :3, :3] = R
    X[:, :3, 3] = p
    return X


def ik_nodes(X_BT: np.ndarray, X_ET: np.ndarray, config, q_seed=None) -> np.ndarray:
    """IK (K,6) of tool poses (K,4,4) in ``config``; NaN rows where unreachable, outside the
    limits or landing on another configuration."""
    Q = ik_flange_batch(X_BT @ invert(X_ET), tuple(config), q_seed=q_seed)
    ok = np.all(np.isfinite(Q), axis=1)
    if np.any(ok):
        fl = config_flags_batch(np.where(ok[:, None], Q, 0.0))
        Q[ok & np.any(fl != np.asarray(config), axis=1)] = np.nan
    return Q


def _failed(inp: RegionInput, method: str, reason: str, t0: float) -> RegionPlan:
    return RegionPlan(
        name=inp.name,
        method=method,
        t=np.zeros(0),
        X_BT=np.zeros((0, 4, 4)),
        Q=np.zeros((0, 6)),
        contact=np.zeros(0, bool),
        config=None,
        valid=False,
        failures=[reason],
        planning_time=time.perf_counter() - t0,
    )


class _Segment:
    """A piece of the path: knot poses + whether it is in contact; sampled on demand."""

    def __init__(self, knots: list[np.ndarray], contact: bool):
        self.knots = list(knots)
        self.contact = contact

    def sample(self, cfg: PlanConfig) -> np.ndarray:
        spline = fit_spline(np.stack(self.knots), cfg.L)
        _, X = sample_path(spline, cfg.max_step, cfg.max_rot_step, L=cfg.L)
        self._spline = spline
        return X

    def insert(self, X_new: np.ndarray, frac: float) -> None:
        """Insert a knot at relative position ``frac`` in [0, 1] along the segment's knots
        (replacing the nearest knot when it is close)."""
        s = self._spline.s_knots
        n = len(self.knots)
        if len(s) != n:  # merged knots: fall back on index position
            s = np.linspace(0.0, 1.0, n)
            target = frac
        else:
            target = frac * s[-1]
        j = int(np.searchsorted(s, target))
        j = min(max(j, 1), n - 1)
        gap = s[j] - s[j - 1]
        if gap > 0 and (target - s[j - 1]) < 0.2 * gap and j - 1 > 0:
            self.knots[j - 1] = X_new
        elif gap > 0 and (s[j] - target) < 0.2 * gap and j < n - 1:
            self.knots[j] = X_new
        else:
            self.knots.insert(j, X_new)

    def remove_near(self, frac: float) -> bool:
        """Drop the knot nearest to relative position ``frac``; False if only 2 knots remain."""
        if len(self.knots) <= 2:
            return False
        s = self._spline.s_knots
        if len(s) != len(self.knots):
            s = np.linspace(0.0, 1.0, len(self.knots))
        j = int(np.argmin(np.abs(s / max(s[-1], 1e-12) - frac)))
        del self.knots[j]
        return True


def _repair_pose(
    X: np.ndarray,
    R_init: np.ndarray,
    q_ref: np.ndarray,
    config,
    ctx: PlanContext,
) -> np.ndarray | None:
    """A feasible replacement for the failing tool pose X: free z rotation first (closest in
    joints to ``q_ref``), then the largest Slerp weight from the initial attitude."""
    cfg = ctx.cfg
    X_ET = cfg.tool.X_ET()
    deltas = np.radians(np.concatenate([np.arange(10, 181, 10), -np.arange(10, 180, 10)]))
    R = np.einsum("ij,kjl->kil", X[:3, :3], np.stack([rot_z(d) for d in deltas]))
    Xs = _poses(R, X[:3, 3])
    Q = ik_nodes(Xs, X_ET, config, q_seed=q_ref)
    ok = np.all(np.isfinite(Q), axis=1)
    if np.any(ok):
        clear = np.full(len(Q), -np.inf)
        clear[ok] = ctx.checker.check_path(Q[ok])
        ok &= clear >= cfg.clearance + 0.001
    if np.any(ok):
        d = np.max(np.abs(Q - q_ref), axis=1)
        d[~ok] = np.inf
        return Xs[int(np.argmin(d))]
    R_goal = align_z(R_init, X[:3, 2])  # the initial attitude with this z: psi kept

    def feas(w: float) -> bool:
        Xw = make_pose(slerp(R_init, X[:3, :3], w), X[:3, 3])[None]
        q = ik_nodes(Xw, X_ET, config, q_seed=q_ref)
        if not np.all(np.isfinite(q)):
            return False
        return bool(ctx.checker.check_path(q)[0] >= cfg.clearance + 0.001)

    del R_goal
    w = bisect_weight(feas, cfg.bisect_eps)
    if w is None:
        return None
    return make_pose(slerp(R_init, X[:3, :3], w), X[:3, 3])


def plan_region_ours(inp: RegionInput, ctx: PlanContext) -> RegionPlan:
    """Plan, repair, time and verify one region with our method (see the module docstring)."""
    t0 = time.perf_counter()
    cfg = ctx.cfg
    X_ET = cfg.tool.X_ET()
    r = cfg.tool.brush_radius
    pts = np.asarray(inp.points_B, dtype=float)
    if len(pts) < 10:
        return _failed(inp, "ours", f"region {inp.name!r} has only {len(pts)} points", t0)
    cp = coverage_path(
        pts,
        inp.keepouts_B,
        r,
        cfg.line_spacing,
        cfg.waypoint_step,
        cfg.keepout_margin,
        outward_B=-np.asarray(inp.view_dir_B),
        cloud_B=ctx.cloud_B,
        cloud_normals_B=ctx.cloud_normals_B,
    )
    if len(cp.points_B) == 0:
        return _failed(inp, "ours", "no waypoint clear of the keep-out zones", t0)
    P = cp.points_B
    N, _ = estimate_normals(
        ctx.cloud_B,
        P,
        inp.view_dir_B,
        cfg.normal_k,
        cfg.normal_r0,
        cfg.normal_dr,
        cfg.normal_rmax,
        tree=ctx.tree,
    )
    Pc = P - cfg.press_depth * N
    R_init = np.asarray(inp.R_init, dtype=float)
    R_ideal = np.stack([align_z(R_init, -n) for n in N])
    K = cfg.z_samples
    psi = np.linspace(0.0, 2 * np.pi, K, endpoint=False)
    Rz = np.stack([rot_z(a) for a in psi])
    W = len(P)

    def rungs(i: int, w: float) -> np.ndarray:
        Ri = slerp(R_init, R_ideal[i], w) if w < 1.0 else R_ideal[i]
        return _poses(np.einsum("ij,kjl->kil", Ri, Rz), Pc[i])

    # Region configuration: the one with the most kinematically feasible ideal rungs.
    all_ideal = np.concatenate([rungs(i, 1.0) for i in range(W)])
    counts = {}
    for c in ALL_CONFIGS:
        Qc = ik_nodes(all_ideal, X_ET, c)
        counts[c] = int(np.sum(np.all(np.isfinite(Qc), axis=1)))
    best = max(counts, key=counts.get)
    hint = tuple(inp.config_hint) if inp.config_hint is not None else None
    config = hint if hint in counts and counts[hint] >= 0.9 * counts[best] else best
    if counts[config] == 0:
        # No ideal rung anywhere: fall back on the configuration of the initial attitude.
        init = np.stack([make_pose(R_init, p) for p in Pc])
        c2 = {c: int(np.sum(np.all(np.isfinite(ik_nodes(init, X_ET, c)), 1))) for c in counts}
        config = max(c2, key=c2.get)
        if c2[config] == 0:
            return _failed(inp, "ours", "unreachable: no IK solution at any waypoint", t0)

    def node_q(i: int, w: float) -> np.ndarray:
        Q = ik_nodes(rungs(i, w), X_ET, config)
        sing = (np.abs(Q[:, 4]) < cfg.singularity_margin) | (
            np.abs(Q[:, 2]) < cfg.singularity_margin
        )
        Q[sing] = np.nan
        return Q

    # Largest alignment weight per waypoint with a kinematically feasible rung (bisection).
    weights = np.full(W, np.nan)
    Qn = np.full((W, K, 6), np.nan)
    for i in range(W):
        w = bisect_weight(lambda w, i=i: bool(np.any(np.isfinite(node_q(i, w)[:, 0]))))
        if w is not None:
            weights[i] = w
            Qn[i] = node_q(i, w)
    # Ladder DP; clearance is checked lazily on the chosen rungs: a colliding rung is removed
    # and the DP re-run; a waypoint left without rungs first retries at lower alignment.
    checked = np.zeros((W, K), bool)
    for _ in range(8 * W + 10):
        kept = np.flatnonzero(np.isfinite(weights) & np.any(np.isfinite(Qn[:, :, 0]), axis=1))
        if len(kept) == 0:
            break
        choice, _ = ladder_dp(Qn[kept], psi, cfg.dp_rot_weight)
        todo = [(i, k) for i, k in zip(kept, choice, strict=True) if k >= 0 and not checked[i, k]]
        if not todo:
            break
        Qc = np.stack([Qn[i, k] for i, k in todo])
        clear = ctx.checker.check_path(Qc)
        for (i, k), c in zip(todo, clear, strict=True):
            checked[i, k] = True
            if c < cfg.clearance + 0.001:
                Qn[i, k] = np.nan
                if not np.any(np.isfinite(Qn[i, :, 0])) and weights[i] > 0.0:
                    weights[i] = max(0.0, weights[i] - 0.25)
                    Qn[i] = node_q(i, weights[i])
                    checked[i] = False
    kept = np.flatnonzero(np.isfinite(weights) & np.any(np.isfinite(Qn[:, :, 0]), axis=1))
    if len(kept) == 0:
        return _failed(
            inp, "ours", f"unreachable: none of {W} waypoints has a collision-free IK", t0
        )
    choice, _ = ladder_dp(Qn[kept], psi, cfg.dp_rot_weight)
    good = choice >= 0
    kept, choice = kept[good], choice[good]
    q_knot = Qn[kept, choice]
    X_knot = np.stack(
        [
            make_pose(
                (slerp(R_init, R_ideal[i], weights[i]) if weights[i] < 1 else R_ideal[i])
                @ rot_z(psi[k]),
                Pc[i],
            )
            for i, k in zip(kept, choice, strict=True)
        ]
    )
    pieces = cp.piece[kept]
    Nk = N[kept]

    # Segments: approach, contact pieces joined by hops, retreat.
    def lifted(j: int, h: float) -> np.ndarray:
        X = X_knot[j].copy()
        X[:3, 3] = X[:3, 3] + h * Nk[j]
        return X

    segs: list[_Segment] = [_Segment([lifted(0, cfg.standoff), X_knot[0]], False)]
    start = 0
    for j in range(1, len(kept) + 1):
        if j == len(kept) or pieces[j] != pieces[j - 1]:
            segs.append(_Segment(list(X_knot[start:j]), True))
            if j < len(kept):
                h = cfg.hop_height
                for _ in range(3):
                    a, b = lifted(j - 1, h), lifted(j, h)
                    tt = np.linspace(0, 1, 20)[:, None]
                    line = a[:3, 3] * (1 - tt) + b[:3, 3] * tt
                    if np.min(ctx.tree.query(line)[0]) >= 0.5 * cfg.hop_height:
                        break
                    h *= 2
                segs.append(_Segment([X_knot[j - 1], a], False))
                segs.append(_Segment([a, b], False))
                segs.append(_Segment([b, X_knot[j]], False))
            start = j
    segs.append(_Segment([X_knot[-1], lifted(len(kept) - 1, cfg.standoff)], False))

    q_start = q_knot[0]
    repairs = 0
    dropped_knots = 0
    failures_left = None
    for _it in range(cfg.repair_iterations + 1):
        Xs, Cs, owner, frac = [], [], [], []
        for si, sg in enumerate(segs):
            X = sg.sample(cfg)
            if Xs:
                X = X[1:]  # the junction sample is the previous segment's last
            Xs.append(X)
            Cs.append(np.full(len(X), sg.contact))
            owner.append(np.full(len(X), si))
            frac.append(np.linspace(0.0, 1.0, len(X) + (1 if si else 0))[(1 if si else 0) :])
        X_all = np.concatenate(Xs)
        contact = np.concatenate(Cs)
        owner_all = np.concatenate(owner)
        frac_all = np.concatenate(frac)
        Q = ik_nodes(X_all, X_ET, config, q_seed=q_start)
        Q = unwrap_j6(Q)
        bad = sample_failures(Q, config, cfg.max_joint_step)
        ok_rows = np.all(np.isfinite(Q), axis=1)
        clear = np.full(len(Q), np.inf)
        if np.any(ok_rows):
            clear[ok_rows] = ctx.checker.check_path(Q[ok_rows])
        bad |= clear < cfg.clearance
        failures_left = int(np.sum(bad))
        if _DEBUG:
            for si in range(len(segs)):
                sel = owner_all == si
                print(
                    si,
                    segs[si].contact,
                    len(segs[si].knots),
                    int(sel.sum()),
                    int(bad[sel].sum()),
                    int(np.sum(~ok_rows[sel])),
                    int(np.sum(clear[sel] < cfg.clearance)),
                )
        if failures_left == 0 or _it == cfg.repair_iterations:
            break
        # Repair the middle sample of each run of failing samples in a contact segment.
        idx = np.flatnonzero(bad)
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        changed = False
        for run in runs:
            mid = int(run[len(run) // 2])
            si = int(owner_all[mid])
            good_idx = np.flatnonzero(~bad)
            q_ref = Q[good_idx[np.argmin(np.abs(good_idx - mid))]] if len(good_idx) else q_start
            if not segs[si].contact:
                continue
            X_new = _repair_pose(X_all[mid], R_init, q_ref, config, ctx)
            if X_new is None:
                changed |= segs[si].remove_near(float(frac_all[mid]))
                dropped_knots += 1
                continue
            segs[si].insert(X_new, float(frac_all[mid]))
            repairs += 1
            changed = True
        if not changed:
            break
    Q_exec = np.where(np.isfinite(Q), Q, np.nan)
    ik_fail = int(np.sum(~np.all(np.isfinite(Q_exec), axis=1)))
    if ik_fail:
        # Hold the last good joint vector (what an executor would do) so the file is complete.
        for i in range(len(Q_exec)):
            if not np.all(np.isfinite(Q_exec[i])):
                Q_exec[i] = Q_exec[i - 1] if i > 0 else q_start
    X_exec = fk_flange_batch(Q_exec) @ X_ET
    t = time_parameterize(
        Q_exec,
        X_exec,
        QD_MAX * cfg.qd_scale,
        cfg.qdd_max,
        cfg.tcp_speed,
        cfg.tcp_rot_speed,
    )
    plan = RegionPlan(
        name=inp.name,
        method="ours",
        t=t,
        X_BT=X_exec,
        Q=Q_exec,
        contact=contact,
        config=tuple(int(v) for v in config),
        waypoints_B=P[kept],
    )
    clean = cleanable_mask(pts, inp.keepouts_B, cfg.keepout_margin)
    m = region_metrics(
        plan,
        cfg,
        ctx.checker,
        pts,
        clean,
        ctx.cloud_B,
        ctx.cloud_normals_B,
        ctx.tree,
        ik_failures=ik_fail,
    )
    m["waypoints"] = int(W)
    m["waypoints_dropped"] = int(W - len(kept))
    m["waypoints_dropped_keepout"] = int(cp.dropped_keepout)
    m["waypoint_alignment_weight_min"] = float(np.nanmin(weights)) if len(kept) else 0.0
    m["repairs"] = int(repairs)
    m["knots_dropped_in_repair"] = int(dropped_knots)
    m["unrepaired_samples"] = int(failures_left or 0)
    m["pieces"] = int(len(np.unique(pieces)))
    plan.metrics = m
    plan.failures = verify_region(m, cfg)
    if failures_left:
        plan.failures.append(f"{failures_left} samples could not be repaired")
    plan.valid = not plan.failures
    plan.planning_time = time.perf_counter() - t0
    m["planning_time"] = plan.planning_time
    return plan
