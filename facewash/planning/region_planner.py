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
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from facewash.planning.attitude import (
    align_z,
    angle_between,
    bisect_weights,
    clamp_tilt,
    ladder_dp,
    rot_z,
    slerp,
    slerp_batch,
    tilt_cone,
)
from facewash.planning.config import PlanConfig
from facewash.planning.joint_trajectory import ALL_CONFIGS, ik_in_config_batch, rung_poses
from facewash.planning.normals import estimate_normals
from facewash.planning.reach import reach_deficit
from facewash.planning.result import RegionPlan
from facewash.planning.trajectory_builder import TrajectoryBuilder
from facewash.planning.waypoints import coverage_path
from facewash.robot.transforms import make_pose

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
    keepouts_B: list[np.ndarray]
    R_init: np.ndarray
    view_dir_B: np.ndarray
    config_hint: tuple[int, int, int] | None = None
    landmarks_B: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    R_alternatives: list[np.ndarray] = field(default_factory=list)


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


def _poses(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(K,4,4) poses from rotations (K,3,3) and one position (3,)."""
    X = np.broadcast_to(np.eye(4), (len(R), 4, 4)).copy()
    X[:, :3, :3] = R
    X[:, :3, 3] = p
    return X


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


def plan_region_ours(inp: RegionInput, ctx: PlanContext) -> RegionPlan:
    """Plan, repair, time and verify one region with our method (see the module docstring).

    If the plan is invalid, the region is planned once more with every anchor attitude first
    turned to within ``max_tilt`` of the normal (a different, often more reachable start of
    the bisection), and the better plan (valid first, then coverage) is returned; both went
    through the same verification. ``metrics['tilt_clamped']`` says which one it is."""
    t0 = time.perf_counter()
    # What both attempts share: the waypoints, normals and configuration scores (they do not
    # depend on the clamping) and the builder's segment memo. Each attempt's explanation of
    # dropped waypoints is worked out only for the plan returned.
    shared: dict = {}
    rp, explain = _plan_region_ours(inp, ctx, clamp=False, shared=shared)
    if not (rp.valid or rp.samples < 2):
        rp2, explain2 = _plan_region_ours(inp, ctx, clamp=True, shared=shared)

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
    inp: RegionInput, ctx: PlanContext, clamp: bool, shared: dict | None = None
) -> tuple[RegionPlan, Callable[[RegionPlan], None] | None]:
    """One attempt of :func:`plan_region_ours`: the plan, and when its coverage falls short a
    function that adds the explanation of the dropped waypoints to it (or None)."""
    t0 = time.perf_counter()
    shared = {} if shared is None else shared
    cfg = ctx.cfg
    X_ET = cfg.tool.X_ET()
    r = cfg.tool.brush_radius
    pts = np.asarray(inp.points_B, dtype=float)
    if len(pts) < 10:
        return _failed(inp, "ours", f"region {inp.name!r} has only {len(pts)} points", t0), None
    if "path" not in shared:
        cp = coverage_path(
            pts,
            inp.keepouts_B,
            r,
            cfg.line_spacing,
            cfg.waypoints.step,
            cfg.waypoints.keepout_margin,
            ctx.cloud_B,
            outward_B=-np.asarray(inp.view_dir_B),
        )
        N = None
        if len(cp.points_B):
            N = ctx.normals(cp.points_B, inp.view_dir_B)
            N = smooth_along_pieces(N, cp.points_B, cp.piece, cfg.normals.smoothing)
        shared["path"] = (cp, N)
    cp, N = shared["path"]
    if len(cp.points_B) == 0:
        return _failed(inp, "ours", "no waypoint clear of the keep-out zones", t0), None
    P = cp.points_B
    Pc = P - cfg.interpolation.press_depth * N
    R_init = np.asarray(inp.R_init, dtype=float)
    W = len(P)
    # Per-waypoint initial attitude (the region's anchor view; another anchor's where that one
    # cannot reach the waypoint at all) and the ideal attitude turned minimally from it.
    R0 = np.repeat(R_init[None], W, axis=0)
    R_ideal = np.stack([align_z(R_init, -n) for n in N])
    # Waypoints that no attitude within max_tilt of the normal can reach (closed-form proof):
    # the tilt cone is not searched for them.
    beyond = reach_deficit(Pc, N, X_ET, cfg.attitude.max_tilt) > 0.0
    K = cfg.attitude.z_samples
    psi = np.linspace(0.0, 2 * np.pi, K, endpoint=False)
    Rz = np.stack([rot_z(a) for a in psi])

    def _reach_note() -> str:
        d, side = reach_deficit(Pc, N, X_ET, cfg.attitude.max_tilt, return_side=True)
        n = int(np.sum(side != 0))
        if n == 0:
            return ""
        phrase = reach_phrase(n, int(np.sum(side > 0)), float(np.max(d)), cfg.attitude.max_tilt)
        return f" ({n} of {W} waypoints: {phrase})"

    def q_of(X: np.ndarray, config) -> np.ndarray:
        """IK of rung poses X (...,4,4) in ``config`` within the limit and singularity
        margins (NaN rows where not)."""
        return ik_in_config_batch(
            X,
            X_ET,
            config,
            limit_margin=cfg.attitude.limit_margin,
            singularity_margin=cfg.attitude.singularity_margin,
        )

    def nodes_q(idx: np.ndarray, w: np.ndarray, config) -> np.ndarray:
        """(M,K,6) IK of the K rungs of waypoints ``idx`` at Slerp weights ``w`` (M,) between
        their initial and ideal attitudes, in one batch."""
        idx = np.asarray(idx, dtype=int)
        Ri = slerp_batch(R0[idx], R_ideal[idx], np.asarray(w, dtype=float))
        return q_of(rung_poses(Ri, Rz, Pc[idx]), config)

    # Region configuration: most waypoints with a feasible ideal rung (within the margins),
    # then the least joint motion along the ladder (forced jumps, e.g. J4 wrapping past its
    # +-178 deg limit, cost heavily), then the anchor pose's configuration.
    # (The scores use the anchor attitude as it is, clamped or not: shared by both attempts.)
    if "scores" not in shared:
        scores = {}
        for c in ALL_CONFIGS:
            Qc = nodes_q(np.arange(W), np.ones(W), c)
            n_ok = int(np.sum(np.any(np.isfinite(Qc[:, :, 0]), axis=1)))
            if n_ok == 0:
                scores[c] = (0, -np.inf, 0)
                continue
            _, cost = ladder_dp(
                Qc, psi, cfg.attitude.dp_rot_weight, max_jump=cfg.attitude.dp_max_jump
            )
            hint_bonus = int(inp.config_hint is not None and tuple(inp.config_hint) == c)
            scores[c] = (n_ok, -round(cost, 1), hint_bonus)
        shared["scores"] = scores
    scores = shared["scores"]
    order = sorted(scores, key=scores.get, reverse=True)
    if scores[order[0]][0] == 0:
        # No ideal rung anywhere: the configurations reaching the initial attitude most often.
        c2 = {
            c: int(np.sum(np.any(np.isfinite(nodes_q(np.arange(W), np.zeros(W), c)[:, :, 0]), 1)))
            for c in scores
        }
        order = sorted(c2, key=c2.get, reverse=True)
        if c2[order[0]] == 0:
            why = "unreachable: no IK solution at any waypoint" + _reach_note()
            return _failed(inp, "ours", why, t0), None

    def resolve(config):
        """Weights (bisection), clear rungs and the DP choice, in ``config``."""

        weights = np.full(W, np.nan)
        Qn = np.full((W, K, 6), np.nan)
        R0[:] = R_init
        R_ideal[:] = np.stack([align_z(R_init, -n) for n in N])
        tilted = np.zeros(W, bool)  # initial attitude from the tilt cone, not an anchor view

        def cone_starts(idx: np.ndarray, need_clear: bool) -> np.ndarray:
            """Tilted initial attitudes around the normal (smallest tilt first) for waypoints
            ``idx`` that no anchor view's attitude reaches (or, with ``need_clear``, whose
            rungs all collide): per waypoint the direction with the most feasible (clear)
            rungs, then the bisection towards the ideal (without it for ``need_clear``: the
            clear rungs are those of the cone attitude itself). Sets weights, Qn, R0, R_ideal
            and tilted of each waypoint found; returns (len(idx),) bool. All waypoints go
            through one tilt at a time in one IK batch and one clearance query (each one's
            result is what it would get alone)."""
            idx = np.asarray(idx, dtype=int)
            found = np.zeros(len(idx), bool)
            # Waypoints proven beyond reach at every attitude of the cone have no start there.
            hopeless = beyond[idx]
            tilts = np.linspace(
                cfg.attitude.max_tilt / cfg.attitude.tilt_steps,
                cfg.attitude.max_tilt,
                cfg.attitude.tilt_steps,
            )
            D = cfg.attitude.tilt_dirs
            thr = cfg.collision.clearance + 0.001
            for tilt in tilts:
                loc = np.flatnonzero(~found & ~hopeless)
                if len(loc) == 0:
                    break
                ii = idx[loc]
                Rc = np.stack([tilt_cone(R_init, -N[i], float(tilt), D) for i in ii])
                X = rung_poses(Rc.reshape(-1, 3, 3), Rz, np.repeat(Pc[ii], D, axis=0))
                Qc = q_of(X, config).reshape(len(ii), D, K, 6)
                ok = np.isfinite(Qc[..., 0])
                if need_clear and np.any(ok):
                    ms, ds, ks = np.nonzero(ok)  # every feasible rung in one query
                    c = ctx.checker.check_path(Qc[ms, ds, ks], thr, fail_below=thr)
                    bad = c < thr
                    ok[ms[bad], ds[bad], ks[bad]] = False
                has = np.flatnonzero(np.any(ok, axis=(1, 2)))
                if len(has) == 0:
                    continue
                hi = ii[has]
                d = np.argmax(np.sum(ok[has], axis=2), axis=1)
                R0[hi] = Rc[has, d]
                R_ideal[hi] = np.stack([align_z(R0[i], -N[i]) for i in hi])
                if need_clear:
                    w = np.zeros(len(hi))
                else:
                    w = bisect_weights(
                        lambda j, ww, hi=hi: np.any(
                            np.isfinite(nodes_q(hi[j], ww, config)[:, :, 0]), axis=1
                        ),
                        len(hi),
                        cfg.attitude.bisect_eps,
                    )
                    good = np.isfinite(w)  # always (w = 0 is feasible), kept for safety
                    has, hi, d, w = has[good], hi[good], d[good], w[good]
                if len(hi) == 0:
                    continue
                weights[hi] = w
                Qn[hi] = nodes_q(hi, w, config)
                if need_clear:
                    Qn[hi] = np.where(ok[has, d][..., None], Qn[hi], np.nan)
                tilted[hi] = True
                found[loc[has]] = True
            return found

        def check_all_rungs() -> None:
            """Remove (NaN) every rung closer to the head than the clearance (+1 mm), in one
            batched pass/fail query per round; a waypoint left without rungs retries at a
            Slerp weight 0.25 lower, then (once) at weight 0 on the tilt cone with clear
            rungs, and its new rungs are checked in the next round."""
            checked = np.zeros((W, K), bool)
            cone_tried = np.zeros(W, bool)
            thr = cfg.collision.clearance + 0.001
            for _ in range(8 * W + 10):
                live = np.isfinite(weights)[:, None] & np.isfinite(Qn[:, :, 0]) & ~checked
                ii, kk = np.nonzero(live)
                if len(ii) == 0:
                    break
                # Only pass/fail matters: pairs beyond thr need no query at all.
                clear = ctx.checker.check_path(Qn[ii, kk], thr, fail_below=thr)
                checked[ii, kk] = True
                hit = clear < thr
                Qn[ii[hit], kk[hit]] = np.nan
                hit_i = np.unique(ii[hit])
                empty = hit_i[~np.any(np.isfinite(Qn[hit_i, :, 0]), axis=1)]
                lower = empty[weights[empty] > 0.0]
                if len(lower):
                    weights[lower] = np.maximum(0.0, weights[lower] - 0.25)
                    Qn[lower] = nodes_q(lower, weights[lower], config)
                    checked[lower] = False
                cone = empty[(weights[empty] <= 0.0) & ~cone_tried[empty]]
                if len(cone):
                    cone_tried[cone] = True
                    got = cone[cone_starts(cone, need_clear=True)]
                    checked[got] = np.isfinite(Qn[got, :, 0])

        # The anchor views' attitudes first (all waypoints bisect at once), then the tilt cone
        # for the waypoints none of them reaches.
        todo = np.arange(W)
        for R_alt in [R_init, *inp.R_alternatives]:
            if len(todo) == 0:
                break
            for i in todo:
                R0[i] = clamp_tilt(R_alt, -N[i], cfg.attitude.max_tilt) if clamp else R_alt
                R_ideal[i] = align_z(R0[i], -N[i])
            w = bisect_weights(
                lambda loc, ww, todo=todo: np.any(
                    np.isfinite(nodes_q(todo[loc], ww, config)[:, :, 0]), axis=1
                ),
                len(todo),
                cfg.attitude.bisect_eps,
            )
            got = np.isfinite(w)
            if np.any(got):
                weights[todo[got]] = w[got]
                Qn[todo[got]] = nodes_q(todo[got], w[got], config)
            todo = todo[~got]
        cone_starts(todo, need_clear=False)
        # Clearance of every rung (one batched pass/fail query, then again for the rungs that
        # replaced colliding ones), then one ladder DP over the clear rungs: the same choice
        # as a lazy DP that checks only the rungs it picks (its optimum over a superset uses
        # clear rungs only), and nearly every rung got checked that way anyway.
        check_all_rungs()
        kept = np.flatnonzero(np.isfinite(weights) & np.any(np.isfinite(Qn[:, :, 0]), axis=1))
        if len(kept) == 0:
            return kept, np.zeros(0, int), weights, Qn, R0.copy(), R_ideal.copy(), tilted
        choice, _ = ladder_dp(
            Qn[kept], psi, cfg.attitude.dp_rot_weight, max_jump=cfg.attitude.dp_max_jump
        )
        good = choice >= 0
        return kept[good], choice[good], weights, Qn, R0.copy(), R_ideal.copy(), tilted

    # Try the best-scoring configurations until one keeps 95% of the waypoints (at most 3).
    best = None
    for config in order[:3]:
        if best is not None and scores.get(config, (W,))[0] <= len(best[1]):
            continue  # cannot keep more waypoints than the best so far
        res = resolve(config)
        if best is None or len(res[0]) > len(best[1]):
            best = (config, *res)
        if len(res[0]) >= 0.95 * W:
            break
    config, kept, choice, weights, Qn, R0_, Ri_, tilted = best
    if len(kept) == 0:
        why = f"unreachable: none of {W} waypoints has a collision-free IK" + _reach_note()
        return _failed(inp, "ours", why, t0), None
    q_knot = Qn[kept, choice]
    X_knot = np.stack(
        [
            make_pose(
                (slerp(R0_[i], Ri_[i], weights[i]) if weights[i] < 1 else Ri_[i]) @ rot_z(psi[k]),
                Pc[i],
            )
            for i, k in zip(kept, choice, strict=True)
        ]
    )
    pieces = cp.piece[kept]
    kept_resolved = kept.copy()
    # Build; as a last resort, pieces that still fail after repair (e.g. a hop that cannot be
    # flown in this configuration) are left out and the rest rebuilt: coverage may drop (and
    # is then reported), but nothing unexecutable is kept.
    pieces_dropped = []
    fail_count: dict[int, int] = {}
    # Segments unchanged between the rebuilds (and the two attempts) are not built again.
    memo: dict = shared.setdefault("memo", {})
    for _ in range(max(6, len(np.unique(pieces)))):
        builder = TrajectoryBuilder(ctx, config, R_init, inp.view_dir_B, inp.keepouts_B, memo=memo)
        traj = builder.build(X_knot, q_knot, pieces, N[kept], P[kept])
        if not builder.failing_pieces or len(np.unique(pieces)) <= 1:
            break
        size = {int(p): int(np.sum(pieces == p)) for p in np.unique(pieces)}
        for group in builder.failing_pieces:
            for p in set(group):
                fail_count[p] = fail_count.get(p, 0) + 1
        drop = set()
        for group in builder.failing_pieces:
            g = [p for p in group if p in size]
            if g:
                # The piece that keeps failing (e.g. the far end of every hop into it), else
                # the smaller one.
                drop.add(min(g, key=lambda p: (-fail_count[p], size[p])))
        if len(drop) >= len(size):
            break
        keep = ~np.isin(pieces, list(drop))
        pieces_dropped += sorted(drop)
        kept, X_knot, q_knot, pieces = kept[keep], X_knot[keep], q_knot[keep], pieces[keep]
    plan = builder.finish(inp, "ours", traj, P[kept], pts)
    m = plan.metrics
    m["waypoints"] = int(W)
    m["waypoints_dropped"] = int(W - len(kept))
    m["waypoints_dropped_keepout"] = int(cp.dropped_keepout)
    m["waypoint_alignment_weight_min"] = float(np.nanmin(weights[kept]))
    # Planned brush tilt from the inward normal at the kept waypoints (the knots as built may
    # differ after repair; the samples' figure is normal_alignment_error_*).
    tilt = angle_between(X_knot[:, :3, 2], -N[kept])
    m["waypoint_tilt_mean"] = float(np.mean(tilt)) if len(tilt) else 0.0
    m["waypoint_tilt_max"] = float(np.max(tilt)) if len(tilt) else 0.0
    m["waypoints_tilt_cone"] = int(np.sum(tilted[kept]))
    m["tilt_clamped"] = bool(clamp)
    m["pieces"] = int(len(np.unique(pieces)))
    m["pieces_dropped"] = [int(p) for p in pieces_dropped]
    explain = None
    if any(f.startswith("coverage") for f in plan.failures):
        dropped = np.setdiff1d(np.arange(W), kept_resolved)
        in_pieces = np.setdiff1d(kept_resolved, kept)

        def explain(plan: RegionPlan) -> None:
            why = explain_dropped(
                dropped,
                in_pieces,
                Pc,
                N,
                R_init,
                lambda i, R: bool(np.any(np.isfinite(q_of(_poses(R, Pc[i]), config)[:, 0]))),
                Rz,
                cfg,
            )
            plan.metrics.update(why.metrics)
            plan.failures = [
                f"{f}: {why.text(W)}" if f.startswith("coverage") else f for f in plan.failures
            ]

    plan.planning_time = time.perf_counter() - t0
    m["planning_time"] = plan.planning_time
    return plan, explain
