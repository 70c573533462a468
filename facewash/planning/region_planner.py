"""Plan one cleaning region (``ours``): coverage raster -> attitudes -> splines -> verified joints.

Frames: everything in the arm base {B}; tool {T} z into the skin; m, rad, s.

1. Waypoints: boustrophedon raster on the face cloud over the region (brush centres may sit
   just outside it), outside the keep-out zones by ``brush_radius + keepout_margin``, plus a
   greedy gap fill of missed cleanable points (:func:`facewash.planning.waypoints.coverage_path`).
2. Normals: growing-ball PCA on the fused cloud, oriented against the anchor camera's z,
   lightly smoothed along each raster piece.
3. Attitudes: the initial attitude is the anchor view's camera attitude (another anchor's for a
   waypoint that one cannot reach at all); the ideal one turns it minimally so z_T = -n. The
   brush is round, so the rotation psi about z_T is free: each waypoint gets ``z_samples``
   rungs; a rung is feasible when the IK has a solution within the limits (minus
   ``limit_margin``), away from the wrist / elbow singularities (``singularity_margin``), in
   the region's configuration. If no rung of the ideal attitude is feasible, the Slerp weight
   towards the ideal is bisected (largest weight with a feasible rung). Where no anchor
   attitude reaches a waypoint at all (or every rung of it collides), tilted attitudes on
   cones around the normal (up to ``max_tilt``, smallest tilt first) become the initial
   attitude of the bisection instead of dropping the waypoint. Every rung is checked for
   link clearance (Drake, one batched pass/fail query); a waypoint whose rungs all collide
   retries at lower alignment, then on the tilt cone. Dynamic programming over the clear
   rungs picks the ones with the least joint motion. The configuration
   is the one with the most reachable waypoints and the cheapest ladder (up to three are
   tried when waypoints drop out).
4-6. Splines, joint trajectory, repair, timing and verification:
   :mod:`facewash.planning.trajectory_builder`. Pieces that still fail after repair are left
   out (coverage then reports it), so what is written is executable.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from facewash.planning.attitude import align_z, angle_between, tilt_cone
from facewash.planning.attitude_search import (
    AttitudeSearch,
    Resolved,
    configuration_order,
    configuration_scores,
    resolve_attitudes,
)
from facewash.planning.clearance.protocol import ClearanceChecker
from facewash.planning.config import PlanConfig
from facewash.planning.normals import estimate_normals
from facewash.planning.reach import reach_deficit
from facewash.planning.result import RegionPlan
from facewash.planning.trajectory_builder import TrajectoryBuilder
from facewash.planning.waypoints import CoveragePath, coverage_path

__all__ = [
    "RegionInput",
    "PlanContext",
    "plan_region_ours",
    "DropReport",
    "explain_dropped",
    "reach_phrase",
]


@dataclass
class RegionInput:
    """What the planner needs of one cleaning region (all in {B}, m).

    ``points_B`` (N,3) the region's surface points; ``keepouts_B`` keep-out polygons (M,3);
    ``R_init`` (3,3) the initial tool attitude (the anchor view's camera attitude);
    ``view_dir_B`` (3,) that camera's z axis (orients normals outward); ``config_hint`` the
    anchor pose's (shoulder, elbow, wrist), preferred when it is (nearly) as good as the best;
    ``landmarks_B`` (L,3) the region's landmarks (the method's waypoints);
    ``R_alternatives`` other initial attitudes (the other anchor views) that ours falls back
    on for a waypoint the region's own anchor attitude cannot reach.
    """

    name: str
    points_B: np.ndarray
    keepouts_B: Sequence[np.ndarray]  # a waypoints.Keepouts in plans
    R_init: np.ndarray
    view_dir_B: np.ndarray
    config_hint: tuple[int, int, int] | None = None
    landmarks_B: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    R_alternatives: list[np.ndarray] = field(default_factory=list)


@dataclass
class PlanContext:
    """Shared by all regions of one plan: the fused cloud (N,3) with outward normals (N,3) in
    {B}, its KD-tree, a clearance checker (``check_path(Q) -> (N,)`` m; the planner's is a
    :class:`~facewash.planning.clearance.CloudClearanceChecker`) and the config."""

    cloud_B: np.ndarray
    cloud_normals_B: np.ndarray
    checker: ClearanceChecker
    cfg: PlanConfig
    tree: cKDTree | None = None

    def __post_init__(self) -> None:
        if self.tree is None:
            self.tree = cKDTree(self.cloud_B)

    def normals(self, points_B: np.ndarray, view_dir_B: np.ndarray) -> np.ndarray:
        """Outward unit normals (M,3) of the cloud at ``points_B`` (M,3), {B}: the growing-ball
        PCA of :func:`facewash.planning.normals.estimate_normals` with the config's
        ``normal_k``, ``normal_r0``, ``normal_dr``, ``normal_rmax``, oriented against the viewing
        direction ``view_dir_B`` (3,)."""
        c = self.cfg
        N, _ = estimate_normals(
            self.cloud_B,
            points_B,
            view_dir_B,
            c.normals.k,
            c.normals.r0,
            c.normals.dr,
            c.normals.rmax,
            tree=self.tree,
        )
        return N


def smooth_along_pieces(
    N: np.ndarray, P: np.ndarray, piece: np.ndarray, sigma: float
) -> np.ndarray:
    """Normals (W,3) smoothed along each raster piece: Gaussian weights of width ``sigma`` (m)
    over the arc length between waypoints P (W,3); renormalised. ``sigma`` <= 0: unchanged."""
    if sigma <= 0 or len(N) < 3:
        return N
    out = N.copy()
    for pc in np.unique(piece):
        idx = np.flatnonzero(piece == pc)
        if len(idx) < 3:
            continue
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P[idx], axis=0), axis=1))])
        w = np.exp(-0.5 * ((s[:, None] - s[None, :]) / sigma) ** 2)
        m = w @ N[idx]
        out[idx] = m / np.linalg.norm(m, axis=1, keepdims=True)
    return out


def reach_phrase(beyond: int, too_far: int, deficit_max: float, max_tilt: float) -> str:
    """What a user reads about ``beyond`` waypoints proven out of reach (``too_far`` of them
    past the stretched arm, the rest inside the elbow's fold limit; the worst wrist-centre
    deficit ``deficit_max`` m; the tilt cone ``max_tilt`` rad) and which way to move the head."""
    near = beyond - too_far
    where = (
        "too far from the arm's shoulder or turned away from it: move the head closer "
        "or turn this side towards the arm"
        if near == 0
        else "too close to the arm's shoulder (the elbow cannot fold further): move the head away"
        if too_far == 0
        else f"{too_far} too far, {near} too close to the arm's shoulder"
    )
    return (
        f"{beyond} beyond the arm's reach at every attitude within "
        f"{np.degrees(max_tilt):.0f} deg of the normal (the wrist centre up to "
        f"{deficit_max * 1e3:.0f} mm outside its band; {where})"
    )


@dataclass
class DropReport:
    """Why waypoints were left out of a region's plan (counts, and the worst reach deficit)."""

    beyond_reach: int
    reach_deficit_max: float  # m
    too_far: int  # of beyond_reach: the wrist would have to go past the stretched arm
    blocked: int
    no_ik: int
    in_dropped_pieces: int
    max_tilt: float  # rad
    clearance: float  # m

    @property
    def metrics(self) -> dict:
        """The counts as plan metrics (``waypoints_beyond_reach``, ...; deficit in m)."""
        return {
            "waypoints_beyond_reach": self.beyond_reach,
            "waypoints_beyond_reach_far": self.too_far,
            "reach_deficit_max": self.reach_deficit_max,
            "waypoints_blocked": self.blocked,
            "waypoints_no_ik": self.no_ik,
            "waypoints_in_dropped_pieces": self.in_dropped_pieces,
        }

    def text(self, n_waypoints: int) -> str:
        """One sentence for a user: what was dropped, why, and what to change."""
        n = self.beyond_reach + self.blocked + self.no_ik + self.in_dropped_pieces
        parts = []
        if self.beyond_reach:
            parts.append(
                reach_phrase(self.beyond_reach, self.too_far, self.reach_deficit_max, self.max_tilt)
            )
        if self.blocked:
            parts.append(
                f"{self.blocked} reachable only with a link, the camera or the housing closer "
                f"than {self.clearance * 1e3:.0f} mm to the head"
            )
        if self.no_ik:
            parts.append(
                f"{self.no_ik} without an IK solution in the region's configuration within the "
                "joint limits and singularity margins"
            )
        if self.in_dropped_pieces:
            parts.append(
                f"{self.in_dropped_pieces} in raster pieces left out because they, or the hop "
                "into them, still failed a check after repair"
            )
        if not parts:
            return "no waypoint was dropped (the brush footprint misses part of the region)"
        return f"{n} of {n_waypoints} waypoints dropped: " + "; ".join(parts)


def explain_dropped(
    dropped: np.ndarray,
    in_pieces: np.ndarray,
    Pc: np.ndarray,
    N: np.ndarray,
    R_init: np.ndarray,
    reachable: Callable[[int, np.ndarray], bool],
    Rz: np.ndarray,
    cfg: PlanConfig,
) -> DropReport:
    """Classify dropped waypoints: ``dropped`` (indices into the waypoints ``Pc`` (W,3) with
    outward normals ``N`` (W,3), {B}) that no collision-free attitude was found for, and
    ``in_pieces`` those lost with a raster piece. ``reachable(i, R)`` says whether any of the
    attitudes ``R`` (M,3,3) has an IK solution at waypoint i in the region's configuration;
    it is asked once per waypoint with every candidate attitude (the ideal one and the tilt
    cone's) turned by every free rotation ``Rz`` (K,3,3) about the brush axis. Beyond reach
    is proven in closed form (:func:`facewash.planning.reach.reach_deficit`); the rest is
    "blocked" when an attitude of the tilt cone reaches (so the clearance failed), else
    "no IK"."""
    dropped = np.asarray(dropped, dtype=int)
    X_ET = cfg.tool.X_ET()
    deficit, side = (
        reach_deficit(Pc[dropped], N[dropped], X_ET, cfg.attitude.max_tilt, return_side=True)
        if len(dropped)
        else (np.zeros(0), np.zeros(0, int))
    )
    far = deficit > 0
    blocked = no_ik = 0
    tilts = np.linspace(0.0, cfg.attitude.max_tilt, cfg.attitude.tilt_steps + 1)
    for i in dropped[~far]:
        cands = np.concatenate(
            [align_z(R_init, -N[i])[None]]
            + [tilt_cone(R_init, -N[i], float(t), cfg.attitude.tilt_dirs) for t in tilts[1:]]
        )
        if reachable(int(i), np.einsum("cij,kjl->ckil", cands, Rz).reshape(-1, 3, 3)):
            blocked += 1
        else:
            no_ik += 1
    return DropReport(
        beyond_reach=int(np.sum(far)),
        reach_deficit_max=float(np.max(deficit)) if np.any(far) else 0.0,
        too_far=int(np.sum(side > 0)),
        blocked=blocked,
        no_ik=no_ik,
        in_dropped_pieces=int(len(in_pieces)),
        max_tilt=float(cfg.attitude.max_tilt),
        clearance=float(cfg.collision.clearance),
    )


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


@dataclass
class RegionWaypoints:
    """Steps 1-2 of a region, shared by both attempts: the coverage raster ``cp``
    (:class:`facewash.planning.waypoints.CoveragePath`), the outward normals ``N`` (W,3) at
    its waypoints ``P`` (W,3) and the pressed brush centres ``Pc`` = P - press_depth N, {B}."""

    cp: CoveragePath
    N: np.ndarray
    P: np.ndarray
    Pc: np.ndarray


@dataclass
class AttemptCache:
    """What the attempts of one region share: the waypoints, the configuration scores (they
    do not depend on the clamping) and the builder's memo of segments already built."""

    waypoints: RegionWaypoints | None = None
    scores: dict | None = None
    memo: dict = field(default_factory=dict)


@dataclass
class BuiltPieces:
    """Step 5's outcome: the trajectory and builder, and what is left of the knots."""

    builder: TrajectoryBuilder
    traj: object
    kept: np.ndarray
    X_knot: np.ndarray
    pieces: np.ndarray
    pieces_dropped: list[int]


def plan_region_ours(inp: RegionInput, ctx: PlanContext) -> RegionPlan:
    """Plan, repair, time and verify one region with our method (see the module docstring).

    If the plan is invalid, the region is planned once more with every anchor attitude first
    turned to within ``max_tilt`` of the normal (a different, often more reachable start of
    the bisection), and the better plan (valid first, then coverage) is returned; both went
    through the same verification. ``metrics['tilt_clamped']`` says which one it is."""
    t0 = time.perf_counter()
    # Each attempt's explanation of dropped waypoints is worked out only for the plan returned.
    cache = AttemptCache()
    rp, explain = _plan_region_ours(inp, ctx, clamp=False, cache=cache)
    if not (rp.valid or rp.samples < 2):
        rp2, explain2 = _plan_region_ours(inp, ctx, clamp=True, cache=cache)

        def rank(p: RegionPlan) -> tuple:
            return (bool(p.valid), p.samples >= 2, float(p.metrics.get("coverage", 0.0)))

        if rank(rp2) > rank(rp):
            rp, explain = rp2, explain2
    if explain is not None:
        explain(rp)
    rp.planning_time = time.perf_counter() - t0
    rp.metrics["planning_time"] = rp.planning_time
    return rp


def _plan_region_ours(
    inp: RegionInput, ctx: PlanContext, clamp: bool, cache: AttemptCache | None = None
) -> tuple[RegionPlan, Callable[[RegionPlan], None] | None]:
    """One attempt of :func:`plan_region_ours`: the plan, and when its coverage falls short a
    function that adds the explanation of the dropped waypoints to it (or None)."""
    t0 = time.perf_counter()
    cache = AttemptCache() if cache is None else cache
    if len(inp.points_B) < 10:
        return _failed(
            inp, "ours", f"region {inp.name!r} has only {len(inp.points_B)} points", t0
        ), None
    # 1-2. coverage raster outside the keep-outs, smoothed outward normals
    cache.waypoints = cache.waypoints or waypoints_and_normals(inp, ctx)
    wp = cache.waypoints
    if len(wp.P) == 0:
        return _failed(inp, "ours", "no waypoint clear of the keep-out zones", t0), None
    search = AttitudeSearch(
        wp.Pc,
        wp.N,
        inp.R_init,
        inp.R_alternatives,
        ctx.cfg.tool.X_ET(),
        ctx.cfg,
        ctx.checker,
        clamp,
    )
    # 3. rank the arm configurations, then resolve every waypoint's attitude in the best ones
    cache.scores = cache.scores or configuration_scores(search, inp.config_hint)
    order = configuration_order(search, cache.scores)
    if not order:
        why = "unreachable: no IK solution at any waypoint" + _reach_note(wp, ctx.cfg)
        return _failed(inp, "ours", why, t0), None
    res = resolve_attitudes(search, order, cache.scores)
    if len(res.kept) == 0:
        why = f"unreachable: none of {search.W} waypoints has a collision-free IK"
        return _failed(inp, "ours", why + _reach_note(wp, ctx.cfg), t0), None
    # 4-5. knots -> splines -> verified joints; pieces that still fail are left out
    built = build_pieces(inp, ctx, res, search, wp, cache.memo)
    # 6. the plan, its metrics, and (if coverage falls short) the reasons to add
    plan = built.builder.finish(
        inp, "ours", built.traj, wp.P[built.kept], np.asarray(inp.points_B, float)
    )
    region_metrics(plan, wp, res, built, clamp)
    explain = _explanation(plan, wp, res, built, search, ctx.cfg)
    plan.planning_time = time.perf_counter() - t0
    plan.metrics["planning_time"] = plan.planning_time
    return plan, explain


def waypoints_and_normals(inp: RegionInput, ctx: PlanContext) -> RegionWaypoints:
    """Steps 1-2: the coverage raster on the region (brush centres ``brush_radius +
    keepout_margin`` clear of the keep-outs, gaps filled) and its outward normals, smoothed
    along each raster piece; the pressed centres ``press_depth`` inside the surface."""
    cfg = ctx.cfg
    cp = coverage_path(
        np.asarray(inp.points_B, dtype=float),
        inp.keepouts_B,
        cfg.tool.brush_radius,
        cfg.line_spacing,
        cfg.waypoints.step,
        cfg.waypoints.keepout_margin,
        ctx.cloud_B,
        outward_B=-np.asarray(inp.view_dir_B),
    )
    if len(cp.points_B) == 0:
        empty = np.zeros((0, 3))
        return RegionWaypoints(cp, empty, empty, empty)
    N = ctx.normals(cp.points_B, inp.view_dir_B)
    N = smooth_along_pieces(N, cp.points_B, cp.piece, cfg.normals.smoothing)
    P = cp.points_B
    return RegionWaypoints(cp, N, P, P - cfg.interpolation.press_depth * N)


def _reach_note(wp: RegionWaypoints, cfg: PlanConfig) -> str:
    """'(n of W waypoints: ... beyond the arm's reach ...)' or '' when none is proven so."""
    max_tilt = cfg.attitude.max_tilt
    d, side = reach_deficit(wp.Pc, wp.N, cfg.tool.X_ET(), max_tilt, return_side=True)
    n = int(np.sum(side != 0))
    if n == 0:
        return ""
    phrase = reach_phrase(n, int(np.sum(side > 0)), float(np.max(d)), max_tilt)
    return f" ({n} of {len(wp.P)} waypoints: {phrase})"


def build_pieces(
    inp: RegionInput,
    ctx: PlanContext,
    res: Resolved,
    search: AttitudeSearch,
    wp: RegionWaypoints,
    memo: dict,
) -> BuiltPieces:
    """Build the trajectory through the knots; as a last resort, raster pieces that still
    fail after repair (e.g. a hop that cannot be flown in this configuration) are left out
    and the rest rebuilt: coverage may drop (and is then reported), but nothing unexecutable
    is kept. Segments unchanged between rebuilds (and attempts) come from ``memo``."""
    X_knot, q_knot = search.knots(res)
    kept, pieces = res.kept, wp.cp.piece[res.kept]
    dropped: list[int] = []
    fail_count: dict[int, int] = {}
    for _ in range(max(6, len(np.unique(pieces)))):
        builder = TrajectoryBuilder(
            ctx, res.config, search.R_init, inp.view_dir_B, inp.keepouts_B, memo=memo
        )
        traj = builder.build(X_knot, q_knot, pieces, wp.N[kept], wp.P[kept])
        if not builder.failing_pieces or len(np.unique(pieces)) <= 1:
            break
        drop = _pieces_to_drop(builder.failing_pieces, pieces, fail_count)
        if drop is None:
            break
        keep = ~np.isin(pieces, list(drop))
        dropped += sorted(drop)
        kept, X_knot, q_knot, pieces = kept[keep], X_knot[keep], q_knot[keep], pieces[keep]
    return BuiltPieces(builder, traj, kept, X_knot, pieces, dropped)


def _pieces_to_drop(failing: list, pieces: np.ndarray, fail_count: dict[int, int]) -> set | None:
    """Of each failing group of pieces, the one that keeps failing (e.g. the far end of every
    hop into it), else the smaller one; None when that would drop every piece."""
    size = {int(p): int(np.sum(pieces == p)) for p in np.unique(pieces)}
    for group in failing:
        for p in set(group):
            fail_count[p] = fail_count.get(p, 0) + 1
    drop = set()
    for group in failing:
        g = [p for p in group if p in size]
        if g:
            drop.add(min(g, key=lambda p: (-fail_count[p], size[p])))
    return None if len(drop) >= len(size) else drop


def region_metrics(
    plan: RegionPlan, wp: RegionWaypoints, res: Resolved, built: BuiltPieces, clamp: bool
) -> None:
    """Add the waypoint-level metrics of the attempt to ``plan.metrics``: waypoints kept and
    dropped, the least alignment weight, the planned brush tilt from the inward normal at
    the kept waypoints (the knots as built may differ after repair; the samples' figure is
    ``normal_alignment_error_*``), tilt-cone starts, pieces."""
    m, kept, W = plan.metrics, built.kept, len(wp.P)
    m["waypoints"] = int(W)
    m["waypoints_dropped"] = int(W - len(kept))
    m["waypoints_dropped_keepout"] = int(wp.cp.dropped_keepout)
    m["waypoint_alignment_weight_min"] = float(np.nanmin(res.att.weights[kept]))
    tilt = angle_between(built.X_knot[:, :3, 2], -wp.N[kept])
    m["waypoint_tilt_mean"] = float(np.mean(tilt)) if len(tilt) else 0.0
    m["waypoint_tilt_max"] = float(np.max(tilt)) if len(tilt) else 0.0
    m["waypoints_tilt_cone"] = int(np.sum(res.att.tilted[kept]))
    m["tilt_clamped"] = bool(clamp)
    m["pieces"] = int(len(np.unique(built.pieces)))
    m["pieces_dropped"] = [int(p) for p in built.pieces_dropped]


def _explanation(
    plan: RegionPlan,
    wp: RegionWaypoints,
    res: Resolved,
    built: BuiltPieces,
    search: AttitudeSearch,
    cfg: PlanConfig,
) -> Callable[[RegionPlan], None] | None:
    """When the coverage falls short: a function that adds to a plan why its waypoints were
    dropped (worked out only for the attempt that is returned); else None."""
    if not any(f.startswith("coverage") for f in plan.failures):
        return None
    W = len(wp.P)
    dropped = np.setdiff1d(np.arange(W), res.kept)
    in_pieces = np.setdiff1d(res.kept, built.kept)

    def explain(plan: RegionPlan) -> None:
        why = explain_dropped(
            dropped,
            in_pieces,
            wp.Pc,
            wp.N,
            search.R_init,
            lambda i, R: search.reachable(i, R, res.config),
            search.Rz,
            cfg,
        )
        plan.metrics.update(why.metrics)
        plan.failures = [
            f"{f}: {why.text(W)}" if f.startswith("coverage") else f for f in plan.failures
        ]

    return explain
