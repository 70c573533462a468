"""The attitude of every waypoint of a region, in one arm configuration (``ours``, step 3).

Frames: {B}; tool {T} z into the skin; m, rad. For each waypoint the initial attitude is the
region's anchor view (another anchor's where that one cannot reach the waypoint at all); the
ideal attitude turns it minimally so z_T = -n. The brush is round, so the rotation psi about
z_T is free: each waypoint has ``z_samples`` rungs. A rung is feasible when the IK has a
solution in the configuration within the joint limits (minus ``limit_margin``) and away from
the wrist / elbow singularities (``singularity_margin``). The Slerp weight towards the ideal
is bisected (largest weight with a feasible rung); where no anchor attitude reaches, tilted
attitudes on cones around the normal (smallest tilt first, up to ``max_tilt``) start the
bisection. Every rung is checked for link clearance in batched pass/fail queries; a
waypoint whose rungs all collide retries at a lower weight, then on the tilt cone. One ladder
DP over the clear rungs picks the least joint motion.

:class:`AttitudeSearch` holds what does not change between configurations (waypoints,
normals, rung rotations); :class:`Attitudes` is the per-configuration state it fills in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facewash.planning.attitude import (
    align_z,
    bisect_weights,
    clamp_tilt,
    ladder_dp,
    rot_z,
    slerp,
    slerp_batch,
    tilt_cone,
)
from facewash.planning.joint_trajectory import ALL_CONFIGS, ik_in_config_batch, rung_poses
from facewash.planning.reach import reach_deficit
from facewash.robot.transforms import make_pose

__all__ = ["Attitudes", "Resolved", "AttitudeSearch", "configuration_scores"]

Config = tuple[int, int, int]


@dataclass
class Attitudes:
    """Per-waypoint attitude state in one configuration (W waypoints, K rungs each).

    ``R0`` (W,3,3) initial attitudes, ``R_ideal`` (W,3,3) normal-aligned ones, ``weights``
    (W,) the Slerp weight reached (NaN: none), ``Qn`` (W,K,6) rung joints (NaN: infeasible or
    colliding), ``tilted`` (W,) the initial attitude came from the tilt cone."""

    R0: np.ndarray
    R_ideal: np.ndarray
    weights: np.ndarray
    Qn: np.ndarray
    tilted: np.ndarray


@dataclass
class Resolved:
    """The outcome of :meth:`AttitudeSearch.resolve`: the waypoints ``kept`` (indices) and
    the rung ``choice`` of each, with the attitudes they came from, in ``config``."""

    config: Config
    kept: np.ndarray
    choice: np.ndarray
    att: Attitudes


class AttitudeSearch:
    """Attitudes of the waypoints ``Pc`` (W,3, pressed brush centres in {B}) with outward
    normals ``N`` (W,3), starting from the anchor attitude ``R_init`` (3,3) and the other
    anchors' ``R_alternatives``; ``clamp`` first turns anchor attitudes to within
    ``max_tilt`` of the normal. ``checker.check_path(Q, thr, fail_below=thr)`` -> (M,) m."""

    def __init__(self, Pc, N, R_init, R_alternatives, X_ET, cfg, checker, clamp: bool) -> None:
        self.Pc, self.N, self.X_ET, self.cfg = Pc, N, X_ET, cfg
        self.R_init = np.asarray(R_init, dtype=float)
        self.R_alternatives = list(R_alternatives)
        self.checker, self.clamp = checker, clamp
        self.W = len(Pc)
        self.K = cfg.attitude.z_samples
        self.psi = np.linspace(0.0, 2 * np.pi, self.K, endpoint=False)
        self.Rz = np.stack([rot_z(a) for a in self.psi])
        # Waypoints that no attitude within max_tilt of the normal can reach (closed-form
        # proof): the tilt cone is not searched for them.
        self.beyond = reach_deficit(Pc, N, X_ET, cfg.attitude.max_tilt) > 0.0
        self.thr = cfg.collision.clearance + 0.001

    # ------------------------------------------------------------------ IK of rungs
    def fresh(self) -> Attitudes:
        """Every waypoint at the anchor attitude, nothing solved yet."""
        W, K = self.W, self.K
        R0 = np.repeat(self.R_init[None], W, axis=0)
        R_ideal = np.stack([align_z(self.R_init, -n) for n in self.N])
        return Attitudes(
            R0, R_ideal, np.full(W, np.nan), np.full((W, K, 6), np.nan), np.zeros(W, bool)
        )

    def q_of(self, X: np.ndarray, config: Config) -> np.ndarray:
        """IK of rung poses X (...,4,4) in ``config`` within the limit and singularity
        margins (NaN rows where not)."""
        a = self.cfg.attitude
        return ik_in_config_batch(
            X,
            self.X_ET,
            config,
            limit_margin=a.limit_margin,
            singularity_margin=a.singularity_margin,
        )

    def nodes_q(self, att: Attitudes, idx, w, config: Config) -> np.ndarray:
        """(M,K,6) IK of the K rungs of waypoints ``idx`` at Slerp weights ``w`` (M,) between
        their initial and ideal attitudes, in one batch."""
        idx = np.asarray(idx, dtype=int)
        Ri = slerp_batch(att.R0[idx], att.R_ideal[idx], np.asarray(w, dtype=float))
        return self.q_of(rung_poses(Ri, self.Rz, self.Pc[idx]), config)

    def feasible(self, att: Attitudes, idx, w, config: Config) -> np.ndarray:
        """(M,) bool: waypoints ``idx`` have a feasible rung at weights ``w``."""
        return np.any(np.isfinite(self.nodes_q(att, idx, w, config)[:, :, 0]), axis=1)

    # ------------------------------------------------------------------ the steps
    def resolve(self, config: Config) -> Resolved:
        """Weights (bisection), clear rungs and the DP choice, in ``config``."""
        att = self.fresh()
        todo = self.anchor_bisection(att, config)  # the anchor views' attitudes first
        self.cone_starts(att, todo, config, need_clear=False)  # the tilt cone for the rest
        # Clearance of every rung, then one ladder DP over the clear rungs: the same choice as
        # a lazy DP that checks only the rungs it picks (its optimum over a superset uses
        # clear rungs only), and nearly every rung got checked that way anyway.
        self.check_all_rungs(att, config)
        kept = np.flatnonzero(
            np.isfinite(att.weights) & np.any(np.isfinite(att.Qn[:, :, 0]), axis=1)
        )
        if len(kept) == 0:
            return Resolved(config, kept, np.zeros(0, int), att)
        a = self.cfg.attitude
        choice, _ = ladder_dp(att.Qn[kept], self.psi, a.dp_rot_weight, max_jump=a.dp_max_jump)
        good = choice >= 0
        return Resolved(config, kept[good], choice[good], att)

    def anchor_bisection(self, att: Attitudes, config: Config) -> np.ndarray:
        """Bisect every waypoint from the region's anchor attitude, then the others' for the
        waypoints it does not reach; returns the waypoints none reaches."""
        todo = np.arange(self.W)
        for R_alt in [self.R_init, *self.R_alternatives]:
            if len(todo) == 0:
                break
            for i in todo:
                att.R0[i] = (
                    clamp_tilt(R_alt, -self.N[i], self.cfg.attitude.max_tilt)
                    if self.clamp
                    else R_alt
                )
                att.R_ideal[i] = align_z(att.R0[i], -self.N[i])
            w = bisect_weights(
                lambda loc, ww, todo=todo: self.feasible(att, todo[loc], ww, config),
                len(todo),
                self.cfg.attitude.bisect_eps,
            )
            got = np.isfinite(w)
            if np.any(got):
                att.weights[todo[got]] = w[got]
                att.Qn[todo[got]] = self.nodes_q(att, todo[got], w[got], config)
            todo = todo[~got]
        return todo

    def _cone_rungs(self, ii: np.ndarray, tilt: float, config: Config, need_clear: bool):
        """The tilt-cone attitudes (M,D,3,3) of waypoints ``ii`` at ``tilt`` and which of
        their rungs are feasible (and, with ``need_clear``, clear): (M,D,K) bool."""
        D = self.cfg.attitude.tilt_dirs
        Rc = np.stack([tilt_cone(self.R_init, -self.N[i], float(tilt), D) for i in ii])
        X = rung_poses(Rc.reshape(-1, 3, 3), self.Rz, np.repeat(self.Pc[ii], D, axis=0))
        Qc = self.q_of(X, config).reshape(len(ii), D, self.K, 6)
        ok = np.isfinite(Qc[..., 0])
        if need_clear and np.any(ok):
            ms, ds, ks = np.nonzero(ok)  # every feasible rung in one query
            c = self.checker.check_path(Qc[ms, ds, ks], self.thr, fail_below=self.thr)
            bad = c < self.thr
            ok[ms[bad], ds[bad], ks[bad]] = False
        return Rc, ok

    def cone_starts(self, att: Attitudes, idx, config: Config, need_clear: bool) -> np.ndarray:
        """Tilted initial attitudes around the normal (smallest tilt first) for waypoints
        ``idx`` that no anchor view's attitude reaches (or, with ``need_clear``, whose rungs
        all collide): per waypoint the direction with the most feasible (clear) rungs, then
        the bisection towards the ideal (without it for ``need_clear``: the clear rungs are
        those of the cone attitude itself). Fills ``att`` for each waypoint found; returns
        (len(idx),) bool. All waypoints go through one tilt at a time in one IK batch and one
        clearance query (each one's result is what it would get alone)."""
        a = self.cfg.attitude
        idx = np.asarray(idx, dtype=int)
        found = np.zeros(len(idx), bool)
        hopeless = self.beyond[idx]  # proven beyond reach at every attitude of the cone
        for tilt in np.linspace(a.max_tilt / a.tilt_steps, a.max_tilt, a.tilt_steps):
            loc = np.flatnonzero(~found & ~hopeless)
            if len(loc) == 0:
                break
            ii = idx[loc]
            Rc, ok = self._cone_rungs(ii, tilt, config, need_clear)
            has = np.flatnonzero(np.any(ok, axis=(1, 2)))
            if len(has) == 0:
                continue
            hi = ii[has]
            d = np.argmax(np.sum(ok[has], axis=2), axis=1)
            att.R0[hi] = Rc[has, d]
            att.R_ideal[hi] = np.stack([align_z(att.R0[i], -self.N[i]) for i in hi])
            if need_clear:
                w = np.zeros(len(hi))
            else:
                w = bisect_weights(
                    lambda j, ww, hi=hi: self.feasible(att, hi[j], ww, config),
                    len(hi),
                    a.bisect_eps,
                )
                good = np.isfinite(w)  # always (w = 0 is feasible), kept for safety
                has, hi, d, w = has[good], hi[good], d[good], w[good]
            if len(hi) == 0:
                continue
            att.weights[hi] = w
            att.Qn[hi] = self.nodes_q(att, hi, w, config)
            if need_clear:
                att.Qn[hi] = np.where(ok[has, d][..., None], att.Qn[hi], np.nan)
            att.tilted[hi] = True
            found[loc[has]] = True
        return found

    def check_all_rungs(self, att: Attitudes, config: Config) -> None:
        """Remove (NaN) every rung closer to the head than the clearance (+1 mm), in one
        batched pass/fail query per round; a waypoint left without rungs retries at a Slerp
        weight 0.25 lower, then (once) at weight 0 on the tilt cone with clear rungs, and its
        new rungs are checked in the next round."""
        W, K = self.W, self.K
        checked = np.zeros((W, K), bool)
        cone_tried = np.zeros(W, bool)
        for _ in range(8 * W + 10):
            live = np.isfinite(att.weights)[:, None] & np.isfinite(att.Qn[:, :, 0]) & ~checked
            ii, kk = np.nonzero(live)
            if len(ii) == 0:
                break
            # Only pass/fail matters: pairs beyond thr need no query at all.
            clear = self.checker.check_path(att.Qn[ii, kk], self.thr, fail_below=self.thr)
            checked[ii, kk] = True
            hit = clear < self.thr
            att.Qn[ii[hit], kk[hit]] = np.nan
            hit_i = np.unique(ii[hit])
            empty = hit_i[~np.any(np.isfinite(att.Qn[hit_i, :, 0]), axis=1)]
            lower = empty[att.weights[empty] > 0.0]
            if len(lower):
                att.weights[lower] = np.maximum(0.0, att.weights[lower] - 0.25)
                att.Qn[lower] = self.nodes_q(att, lower, att.weights[lower], config)
                checked[lower] = False
            cone = empty[(att.weights[empty] <= 0.0) & ~cone_tried[empty]]
            if len(cone):
                cone_tried[cone] = True
                got = cone[self.cone_starts(att, cone, config, need_clear=True)]
                checked[got] = np.isfinite(att.Qn[got, :, 0])

    def knots(self, res: Resolved) -> tuple[np.ndarray, np.ndarray]:
        """The knot poses X_BT (M,4,4) and joints (M,6) of the kept waypoints' chosen rungs."""
        att = res.att
        q_knot = att.Qn[res.kept, res.choice]
        X_knot = np.stack(
            [
                make_pose(
                    (
                        slerp(att.R0[i], att.R_ideal[i], att.weights[i])
                        if att.weights[i] < 1
                        else att.R_ideal[i]
                    )
                    @ rot_z(self.psi[k]),
                    self.Pc[i],
                )
                for i, k in zip(res.kept, res.choice, strict=True)
            ]
        )
        return X_knot, q_knot

    def reachable(self, i: int, R: np.ndarray, config: Config) -> bool:
        """Whether any attitude R (M,3,3) has an IK solution at waypoint i in ``config``."""
        X = np.broadcast_to(np.eye(4), (len(R), 4, 4)).copy()
        X[:, :3, :3] = R
        X[:, :3, 3] = self.Pc[i]
        return bool(np.any(np.isfinite(self.q_of(X, config)[:, 0])))


def configuration_scores(search: AttitudeSearch, hint: Config | None) -> dict[Config, tuple]:
    """Rank the eight (shoulder, elbow, wrist) configurations: most waypoints with a feasible
    ideal rung (within the margins), then the least joint motion along the ladder (forced
    jumps, e.g. J4 wrapping past its +-178 deg limit, cost heavily), then the anchor pose's
    configuration ``hint``. Uses the anchor attitude as it is (clamped or not)."""
    att, W, a = search.fresh(), search.W, search.cfg.attitude
    scores = {}
    for c in ALL_CONFIGS:
        Qc = search.nodes_q(att, np.arange(W), np.ones(W), c)
        n_ok = int(np.sum(np.any(np.isfinite(Qc[:, :, 0]), axis=1)))
        if n_ok == 0:
            scores[c] = (0, -np.inf, 0)
            continue
        _, cost = ladder_dp(Qc, search.psi, a.dp_rot_weight, max_jump=a.dp_max_jump)
        hint_bonus = int(hint is not None and tuple(hint) == c)
        scores[c] = (n_ok, -round(cost, 1), hint_bonus)
    return scores


def configuration_order(search: AttitudeSearch, scores: dict[Config, tuple]) -> list[Config]:
    """Configurations best first; with no ideal rung anywhere, those reaching the initial
    attitude most often; empty when no configuration reaches any waypoint."""
    order = sorted(scores, key=scores.get, reverse=True)
    if scores[order[0]][0] > 0:
        return order
    att, W = search.fresh(), search.W
    c2 = {c: int(np.sum(search.feasible(att, np.arange(W), np.zeros(W), c))) for c in scores}
    order = sorted(c2, key=c2.get, reverse=True)
    return order if c2[order[0]] > 0 else []


def resolve_attitudes(
    search: AttitudeSearch, order: list[Config], scores: dict[Config, tuple]
) -> Resolved:
    """Try the best-scoring configurations until one keeps 95% of the waypoints (at most
    3); the one that keeps the most."""
    best: Resolved | None = None
    for config in order[:3]:
        if best is not None and scores.get(config, (search.W,))[0] <= len(best.kept):
            continue  # cannot keep more waypoints than the best so far
        res = search.resolve(config)
        if best is None or len(res.kept) > len(best.kept):
            best = res
        if len(res.kept) >= 0.95 * search.W:
            break
    assert best is not None  # order is not empty
    return best
