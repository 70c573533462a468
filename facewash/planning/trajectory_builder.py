"""From attitude-resolved knots to a verified, timed joint trajectory (steps 4-6 of ``ours``).

Frames: {B} for poses (4x4, m), tool {T} z into the skin; joints in rad; time in s.

The path is a list of segments: approach (straight back along the tool axis from a stand-off),
contact pieces (a C2 SE(3) spline through the knots), hops between pieces (lift along the tool
axis, a transit that is linear in joint space between the two lifted poses' IK in the region's
configuration, descend) and the retreat. Each segment is sampled within the step bounds and every
sample gets its closed-form IK in the region's configuration, seeded for J6 continuity.
Samples that fail (no IK within limits, another configuration, a joint step above the bound
after local refinement, or a link/camera/housing clearance below the bound) are repaired in
their contact segment: a new knot is planned at the middle of the failing knot interval (surface
point, normal, free z rotation closest in joints to the interval's mean, attitude bisection
towards the initial attitude if needed, the initial attitude taken from the tilt cone when the
anchor view's cannot reach the knot); when the
interval is already short or no such knot is feasible, the worse of its two knots is dropped.
Repeat until every sample passes (or the iteration budget is spent: then the plan is reported
invalid, never silently "fixed").
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from facewash.planning.attitude import align_z, bisect_weight, rot_z, slerp, tilt_cone
from facewash.planning.interpolation import fit_spline, sample_path, step_sizes
from facewash.planning.joint_trajectory import ik_in_config_batch, rung_poses, unwrap_j6
from facewash.planning.result import RegionPlan
from facewash.planning.timing import time_parameterize
from facewash.planning.topp import time_region, timing_metrics
from facewash.planning.verify import TOUCH_BAND, region_metrics, verify_region
from facewash.planning.waypoints import as_keepouts, cleanable_mask, keepout_distance
from facewash.robot.kinematics import config_flags_batch, fk_flange_batch
from facewash.robot.rm65 import QD_MAX

__all__ = ["Trajectory", "TrajectoryBuilder"]


@dataclass
class _Segment:
    knots: list[np.ndarray]
    q: list[np.ndarray]
    contact: bool
    kind: str = "contact"
    pieces: tuple = ()
    dirty: bool = True
    X: np.ndarray | None = None
    clear: np.ndarray | None = None
    Q: np.ndarray | None = None
    bad: np.ndarray | None = None
    s: np.ndarray | None = None
    s_knots: np.ndarray | None = None


def _contact(knots: list[np.ndarray], q: list[np.ndarray], pieces: tuple) -> _Segment:
    """A contact segment through ``knots`` (4,4 poses) with their joints; a single knot is a
    touch-down (the knot twice)."""
    if len(knots) == 1:
        knots, q = knots * 2, q * 2
    return _Segment(list(knots), list(q), True, "contact", pieces)


@dataclass
class Trajectory:
    """Concatenated samples: poses (N,4,4), joints (N,6) (NaN = failed), contact (N,) bool,
    the failure mask (N,) and repair statistics."""

    X: np.ndarray
    Q: np.ndarray
    contact: np.ndarray
    bad: np.ndarray
    stats: dict = field(default_factory=dict)
    knots: np.ndarray | None = None
    clearance: np.ndarray | None = None  # (N,) m, exact up to clearance + 2 mm, inf beyond


class TrajectoryBuilder:
    """Builds one region's trajectory in ``config`` (see the module docstring)."""

    def __init__(
        self,
        ctx,
        config,
        R_init: np.ndarray,
        view_dir_B: np.ndarray,
        keepouts_B: list[np.ndarray] | None = None,
        memo: dict | None = None,
    ):
        self.ctx = ctx
        # Results of segments already built in this configuration (``memo``, shared between
        # the rebuilds of one region after pieces were left out): a segment's samples, repair
        # and split depend on its own knots only, so a rebuild reuses them unchanged.
        self.memo = memo
        # Keep-out polygons (M,3) in {B}: contact samples whose brush edge comes within
        # keepout_margin of one fail like a collision (the spline between two knots that
        # keep the margin can cut the corner of a keep-out zone).
        self.keepouts = as_keepouts(keepouts_B or [])
        self.cfg = ctx.cfg
        self.config = tuple(int(v) for v in config)
        self.R_init = np.asarray(R_init, dtype=float)
        self.view = np.asarray(view_dir_B, dtype=float)
        self.X_ET = self.cfg.tool.X_ET()
        K = self.cfg.attitude.z_samples
        self.psi = np.linspace(0.0, 2 * np.pi, K, endpoint=False)
        self.Rz = np.stack([rot_z(a) for a in self.psi])
        self.stats = {"repairs": 0, "knots_dropped": 0, "lifts_reduced": [], "iterations": 0}

    # ------------------------------------------------------------------ helpers
    def _ik(self, X, q_seed=None, margins=False):
        c = self.cfg
        if margins:
            return ik_in_config_batch(
                X,
                self.X_ET,
                self.config,
                q_seed,
                c.attitude.limit_margin,
                c.attitude.singularity_margin,
            )
        return ik_in_config_batch(X, self.X_ET, self.config, q_seed)

    def _clear(self, Q: np.ndarray, fail_below: float | None = None) -> np.ndarray:
        """Clearance (m) per row, exact up to clearance + 2 mm (``inf`` beyond: a pass).
        ``fail_below`` (m): a pass/fail check, rows below it get some value below it (see
        the checker's ``check_path``); rows at or above it stay exact."""
        out = np.full(len(Q), -np.inf)
        ok = np.all(np.isfinite(Q), axis=1)
        if np.any(ok):
            out[ok] = self.ctx.checker.check_path(
                Q[ok], self.cfg.collision.clearance + 0.002, fail_below=fail_below
            )
        return out

    def _clear_transit(self, Q: np.ndarray) -> np.ndarray:
        """:meth:`_clear` for a transit, which is kept only if every row passes: gives up at
        the first failure (a row without IK, or one below the clearance; every row then reads
        ``-inf``), checking the middle row first, then every 16th row. Rows of a passing
        transit get exactly the values of :meth:`_clear` (a transit through the head has most
        of its rows deep in it, and those are the expensive queries)."""
        n = len(Q)
        fail = np.full(n, -np.inf)
        if n == 0 or not np.all(np.isfinite(Q)):
            return fail
        out = np.full(n, np.nan)
        c = self.cfg.collision.clearance  # a row below it fails the transit: pass/fail queries
        # The middle row alone first (a transit through the head is deepest there), then
        # every 16th row, then the rest.
        mid = n // 2
        out[mid] = self._clear(Q[mid : mid + 1], fail_below=c)[0]
        if out[mid] < c:
            return fail
        coarse = np.flatnonzero(np.isnan(out[::16])) * 16
        out[coarse] = self._clear(Q[coarse], fail_below=c)
        if np.any(out[coarse] < c):
            return fail
        rest = np.flatnonzero(np.isnan(out))
        if len(rest):
            out[rest] = self._clear(Q[rest], fail_below=c)
        return fail if np.any(out < self.cfg.collision.clearance) else out

    def _keepout_ok(self, p_B: np.ndarray) -> np.ndarray:
        """(N,) True where a brush centre (N,3) keeps its edge ``keepout_margin`` (less 0.5 mm
        of the 1 mm verification tolerance) from every keep-out zone."""
        if not self.keepouts:
            return np.ones(len(p_B), bool)
        edge = keepout_distance(p_B, self.keepouts) - self.cfg.tool.brush_radius
        return edge >= self.cfg.waypoints.keepout_margin - 0.0005

    def _lifted(self, X: np.ndarray, h: float) -> np.ndarray:
        Y = X.copy()
        Y[:3, 3] = Y[:3, 3] - h * Y[:3, 2]
        return Y

    def _lift_height(self, X: np.ndarray, q: np.ndarray, h_max: float) -> float:
        """Largest lift (m, <= h_max, >= 5 mm) back along the tool axis that stays feasible."""
        if self.memo is None:
            return self._lift_height_search(X, q, h_max)
        key = ("lift", np.asarray(X).tobytes(), np.asarray(q).tobytes(), float(h_max))
        if key not in self.memo:
            n0 = len(self.stats["lifts_reduced"])
            h = self._lift_height_search(X, q, h_max)
            self.memo[key] = (h, self.stats["lifts_reduced"][n0:])
            return h
        h, noted = self.memo[key]
        self.stats["lifts_reduced"] += list(noted)
        return h

    def _lift_height_search(self, X: np.ndarray, q: np.ndarray, h_max: float) -> float:
        for h in np.linspace(h_max, min(0.005, h_max), 6):
            n = max(2, int(np.ceil(h / 0.002)) + 1)
            line = np.stack([self._lifted(X, x) for x in np.linspace(0.0, h, n)])
            Q = self._ik(line, q)
            if not np.all(np.isfinite(Q)):
                continue
            if np.max(np.abs(np.diff(Q, axis=0))) > 4 * self.cfg.timing.max_joint_step:
                continue
            thr = self.cfg.collision.clearance + 0.001
            if np.min(self._clear(Q, fail_below=thr)) < thr:
                continue
            if h < h_max:
                self.stats["lifts_reduced"].append(round(float(h), 4))
            return float(h)
        self.stats["lifts_reduced"].append(0.0)
        return 0.0

    # ------------------------------------------------------------------ sampling
    def _sample_joint_transit(self, sg: _Segment) -> None:
        """Transit above the skin in joint space: linear from IK(a) to IK(b) (both in the
        region's configuration), sampled so every joint and TCP step keeps its bound."""
        cfg = self.cfg
        qa = self._ik(sg.knots[0][None], sg.q[0])[0]
        qb = self._ik(sg.knots[-1][None], sg.q[-1])[0]
        if not (np.all(np.isfinite(qa)) and np.all(np.isfinite(qb))):
            X = np.stack([sg.knots[0], sg.knots[-1]])
            Q = np.stack([qa, qb])
            sg.X, sg.Q, sg.bad = X, Q, np.ones(2, bool)
            sg.clear = np.full(2, -np.inf)
            sg.s, sg.s_knots = np.array([0.0, 1.0]), np.array([0.0, 1.0])
            sg.dirty = False
            return
        n = max(2, int(np.ceil(np.max(np.abs(qb - qa)) / (0.8 * cfg.timing.max_joint_step))) + 1)
        u = np.linspace(0.0, 1.0, n)
        for _ in range(8):
            Q = qa[None] * (1 - u[:, None]) + qb[None] * u[:, None]
            X = fk_flange_batch(Q) @ self.X_ET
            dp, dr = step_sizes(X)
            over = (dp > cfg.interpolation.max_step) | (dr > cfg.interpolation.max_rot_step)
            if not np.any(over):
                break
            u = np.sort(np.concatenate([u, 0.5 * (u[:-1][over] + u[1:][over])]))
        flags = config_flags_batch(Q)
        bad = np.any(flags != np.asarray(self.config), axis=1)
        sg.clear = self._clear_transit(Q)
        bad |= sg.clear < cfg.collision.clearance
        # The pose knots become FK of the joint ends (identical up to round-off).
        sg.X, sg.Q, sg.bad, sg.s, sg.s_knots = X, Q, bad, u, np.array([0.0, 1.0])
        sg.dirty = False

    def _sample_direct_transit(self, sg: _Segment) -> None:
        """A straight Cartesian transit first; if it fails, linear in joint space; keeps the
        better (fewest failing samples)."""
        self._sample_cartesian(sg)
        if np.any(sg.bad):
            best = (sg.X, sg.Q, sg.bad, sg.s, sg.s_knots, sg.clear)
            self._sample_joint_transit(sg)
            if np.sum(sg.bad) >= np.sum(best[2]):
                sg.X, sg.Q, sg.bad, sg.s, sg.s_knots, sg.clear = best
            else:
                self.stats["joint_space_transits"] = self.stats.get("joint_space_transits", 0) + 1

    def _via_poses(self, a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
        """Candidate via poses (4,4) for a transit a -> b that cannot be flown directly: the
        midpoint moved 20-60 mm away from the face, up, down or sideways, at the mid, a's or
        b's attitude; nearest first."""
        mid = 0.5 * (a[:3, 3] + b[:3, 3])
        away = -(a[:3, 2] + b[:3, 2])
        away = away / max(np.linalg.norm(away), 1e-9)
        up = np.array([0.0, 0.0, 1.0])
        side = np.cross(away, up)
        side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.eye(3)[0]
        dirs = [away, up, -up, side, -side, away + up, away - up, up + side, up - side]
        dirs = [d / np.linalg.norm(d) for d in dirs]
        rots = [slerp(a[:3, :3], b[:3, :3], 0.5), a[:3, :3], b[:3, :3]]
        out = []
        for dist in (0.02, 0.04, 0.06):
            for d in dirs:
                for R in rots:
                    X = np.eye(4)
                    X[:3, :3] = R
                    X[:3, 3] = mid + dist * d
                    out.append(X)
        return out

    def _sample_via_transit(self, sg: _Segment, max_tries: int = 12) -> None:
        """Replace a failing direct transit by two legs through a via pose (see
        :meth:`_via_poses`) when that leaves fewer failing samples (none, if one is found
        within ``max_tries`` reachable vias)."""
        a, b = sg.knots[0], sg.knots[-1]
        qa, qb = sg.q[0], sg.q[-1]
        best_bad = int(np.sum(sg.bad))
        tries = 0
        vias = self._via_poses(a, b)
        Qv = self._ik(np.stack(vias), 0.5 * (qa + qb), margins=True)  # every via in one call
        c = self.cfg.collision.clearance
        clear_v = self._clear(Qv, fail_below=c)  # and their clearance (-inf without IK)
        for Xv, qv, cv in zip(vias, Qv, clear_v, strict=True):
            if not np.all(np.isfinite(qv)) or cv < c:
                continue
            tries += 1
            legs = [
                _Segment([a, Xv], [qa, qv], False, "transit", sg.pieces),
                _Segment([Xv, b], [qv, qb], False, "transit", sg.pieces),
            ]
            for leg in legs:
                self._sample_direct_transit(leg)
                if np.any(leg.bad):
                    break
            n_bad = sum(int(np.sum(leg.bad)) for leg in legs if leg.bad is not None)
            complete = all(leg.bad is not None for leg in legs)
            if complete and n_bad < best_bad:
                l0, l1 = legs
                sg.X = np.concatenate([l0.X, l1.X[1:]])
                sg.Q = np.concatenate([l0.Q, l1.Q[1:]])
                sg.bad = np.concatenate([l0.bad, l1.bad[1:]])
                sg.clear = np.concatenate([l0.clear, l1.clear[1:]])
                n0 = len(l0.X)
                sg.s = np.linspace(0.0, 1.0, len(sg.X))
                sg.s_knots = np.array([0.0, sg.s[n0 - 1], 1.0])
                best_bad = n_bad
                self.stats["via_transits"] = self.stats.get("via_transits", 0) + 1
            if best_bad == 0 or tries >= max_tries:
                break

    def _sample(self, sg: _Segment) -> None:
        if sg.kind == "transit":
            self._sample_direct_transit(sg)
            if np.any(sg.bad):
                self._sample_via_transit(sg)
            return
        self._sample_cartesian(sg)

    def _sample_cartesian(self, sg: _Segment) -> None:
        cfg = self.cfg
        spline = fit_spline(np.stack(sg.knots), cfg.interpolation.L)
        s, X = sample_path(
            spline,
            cfg.interpolation.max_step,
            cfg.interpolation.max_rot_step,
            L=cfg.interpolation.L,
        )
        seed = sg.q[0]
        Q = unwrap_j6(self._ik(X, seed))
        # Local refinement where the joints step more than the bound (near-singular spots).
        for _ in range(5):
            ok = np.all(np.isfinite(Q), axis=1)
            step = np.max(np.abs(np.diff(Q, axis=0)), axis=1)
            over = (step > cfg.timing.max_joint_step) & ok[:-1] & ok[1:]
            if not np.any(over):
                break
            mids = 0.5 * (s[:-1][over] + s[1:][over])
            s = np.sort(np.concatenate([s, mids]))
            X = spline(s)
            Q = unwrap_j6(self._ik(X, seed))
        bad = ~np.all(np.isfinite(Q), axis=1)
        if len(Q) > 1:
            step = np.max(np.abs(np.diff(Q, axis=0)), axis=1)
            jump = ~(step <= cfg.timing.max_joint_step)
            bad[:-1] |= jump
            bad[1:] |= jump
        clear = self._clear_transit(Q) if sg.kind == "transit" else self._clear(Q)
        bad |= clear < cfg.collision.clearance
        if sg.contact:
            bad |= ~self._keepout_ok(X[:, :3, 3])
        elif self.keepouts:  # approach, lift-off, hops: where the brush still touches
            near = np.flatnonzero(self.ctx.tree.query(X[:, :3, 3])[0] <= TOUCH_BAND)
            bad[near] |= ~self._keepout_ok(X[near, :3, 3])
        sg.X, sg.Q, sg.bad, sg.s, sg.s_knots = X, Q, bad, s, spline.s_knots
        sg.clear = clear
        sg.dirty = False

    # ------------------------------------------------------------------ repair
    def _mid_knot(self, Xa, Xb, qa, qb) -> tuple[np.ndarray, np.ndarray] | None:
        """A feasible knot between knots a and b: on the surface, normal-aligned as far as
        feasible, the free z rotation closest in joints to (qa + qb) / 2."""
        cfg, ctx = self.cfg, self.ctx
        p = 0.5 * (Xa[:3, 3] + Xb[:3, 3])
        _, i = ctx.tree.query(p)
        n0 = ctx.cloud_normals_B[i]
        # Drop the midpoint onto the local surface, then press.
        p = p + ((ctx.cloud_B[i] - p) @ n0) * n0
        n = ctx.normals(p[None], self.view)[0]
        pc = p - cfg.interpolation.press_depth * n
        if not self._keepout_ok(pc[None])[0]:
            return None  # the midpoint is too near a keep-out: drop a knot instead
        q_ref = 0.5 * (qa + qb)
        # Initial attitude: the anchor view's; if it cannot reach the knot, the smallest tilt
        # cone (as for the waypoints) that can.
        R_start = self.R_init

        def reach(R: np.ndarray) -> bool:
            X = rung_poses(R[None], self.Rz, pc[None])[0]
            return bool(np.any(np.isfinite(self._ik(X, q_ref, margins=True)[:, 0])))

        if not reach(R_start):
            # The first cone attitude (smallest tilt first) with a feasible rung: every
            # candidate's rungs in one IK batch.
            tilts = np.linspace(
                cfg.attitude.max_tilt / cfg.attitude.tilt_steps,
                cfg.attitude.max_tilt,
                cfg.attitude.tilt_steps,
            )
            cands = np.concatenate(
                [tilt_cone(self.R_init, -n, float(t), cfg.attitude.tilt_dirs) for t in tilts]
            )
            X = rung_poses(cands, self.Rz, np.repeat(pc[None], len(cands), axis=0))
            ok = np.any(np.isfinite(self._ik(X, q_ref, margins=True)[..., 0]), axis=1)
            if not np.any(ok):
                return None
            R_start = cands[int(np.argmax(ok))]
        R_ideal = align_z(R_start, -n)

        def rungs(w: float):
            X = rung_poses(slerp(R_start, R_ideal, w)[None], self.Rz, pc[None])[0]
            Q = self._ik(X, q_ref, margins=True)
            return X, Q

        def feas(w: float) -> bool:
            return bool(np.any(np.isfinite(rungs(w)[1][:, 0])))

        w = bisect_weight(feas, cfg.attitude.bisect_eps)
        if w is None:
            return None
        X, Q = rungs(w)
        d = np.max(np.abs(Q - q_ref), axis=1)
        d[~np.isfinite(d)] = np.inf
        for k in np.argsort(d):
            if not np.isfinite(d[k]) or d[k] > 2 * cfg.attitude.dp_max_jump:
                break
            thr = cfg.collision.clearance + 0.001
            if self._clear(Q[k : k + 1], fail_below=thr)[0] >= thr:
                return X[k], Q[k]
        return None

    def _repair(self, sg: _Segment) -> bool:
        """One repair pass over a contact segment; True if it changed."""
        idx = np.flatnonzero(sg.bad)
        if len(idx) == 0:
            return False
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        # Knot intervals holding failing samples (one action per interval, from the back so
        # that indices stay valid).
        intervals = set()
        for run in runs:
            for i in (run[0], run[len(run) // 2], run[-1]):
                j = int(np.searchsorted(sg.s_knots, sg.s[i], side="right"))
                intervals.add(min(max(j, 1), len(sg.knots) - 1))
        if len(sg.s_knots) != len(sg.knots):
            return False
        changed = False
        for j in sorted(intervals, reverse=True):
            Xa, Xb = sg.knots[j - 1], sg.knots[j]
            qa, qb = sg.q[j - 1], sg.q[j]
            gap = sg.s_knots[j] - sg.s_knots[j - 1]
            mid = self._mid_knot(Xa, Xb, qa, qb) if gap > 0.0015 else None
            if mid is not None:
                sg.knots.insert(j, mid[0])
                sg.q.insert(j, mid[1])
                self.stats["repairs"] += 1
                changed = True
                continue
            if len(sg.knots) <= 2:
                continue
            # Drop the knot of the interval that is not a segment end and moves the joints more.
            cand = [k for k in (j - 1, j) if 0 < k < len(sg.knots) - 1]
            if not cand:
                cand = [j - 1] if j - 1 > 0 else [j]
            if len(cand) > 1:
                other = {j - 1: qb, j: qa}
                cand.sort(key=lambda k: -float(np.max(np.abs(sg.q[k] - other[k]))))
            k = cand[0]
            del sg.knots[k]
            del sg.q[k]
            self.stats["knots_dropped"] += 1
            changed = True
        sg.dirty = changed
        return changed

    def _hop(self, Xa, qa, Xb, qb, pab: tuple) -> list[_Segment]:
        """Lift off at knot a (up to ``hop_height`` along the tool axis), transit, descend
        onto knot b."""
        h = self.cfg.interpolation.hop_height
        a = self._lifted(Xa, self._lift_height(Xa, qa, h))
        b = self._lifted(Xb, self._lift_height(Xb, qb, h))
        return [
            _Segment([Xa, a], [qa, qa], False, "lift", pab),
            _Segment([a, b], [qa, qb], False, "transit", pab),
            _Segment([b, Xb], [qb, qb], False, "descend", pab),
        ]

    def _split_failing(self, sg: _Segment) -> list[_Segment]:
        """A contact segment still failing after repair, cut at its failing knot intervals into
        contact runs joined by hops (``[sg]`` if it passes or cannot be cut)."""
        if not (sg.contact and np.any(sg.bad)) or len(sg.s_knots) != len(sg.knots):
            return [sg]
        n = len(sg.knots)
        if n < 2:
            return [sg]
        cut = set()
        for i in np.flatnonzero(sg.bad):
            j = int(np.searchsorted(sg.s_knots, sg.s[i], side="right"))
            cut.add(min(max(j, 1), n - 1))
        bounds = [0, *sorted(cut), n]
        out: list[_Segment] = []
        pc = sg.pieces
        for r, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
            run = _contact(sg.knots[lo:hi], sg.q[lo:hi], pc)
            if r > 0:
                prev = out[-1]
                out += self._hop(prev.knots[-1], prev.q[-1], run.knots[0], run.q[0], pc * 2)
            out.append(run)
        self.stats["contact_splits"] = self.stats.get("contact_splits", 0) + len(cut)
        return out

    def _process(self, sg: _Segment) -> list[_Segment]:
        """Sample a segment; repair a failing contact segment until it passes, stops changing
        or ``repair_iterations`` are spent; as a last resort inside a piece, lift off over the
        knot intervals that still fail (a hop replaces them) rather than leave the whole piece
        out. Returns the segment, or the parts it was cut into, all sampled."""
        cfg = self.cfg
        used = 0
        for it in range(cfg.verify.repair_iterations + 1):
            if sg.dirty:
                self._sample(sg)
            if it == cfg.verify.repair_iterations or not (sg.contact and np.any(sg.bad)):
                break
            if not self._repair(sg):
                break
            used = it + 1
        self.stats["iterations"] = max(self.stats["iterations"], used)
        parts = self._split_failing(sg)
        for part in parts:
            if part.dirty:
                self._sample(part)
        return parts

    def _processed(self, sg: _Segment) -> list[_Segment]:
        """:meth:`_process`, through the memo when there is one (same parts, same counts)."""
        if self.memo is None:
            return self._process(sg)
        key = (
            sg.kind,
            sg.contact,
            sg.pieces,
            np.stack(sg.knots).tobytes(),
            np.stack(sg.q).tobytes(),
        )
        hit = self.memo.get(key)
        if hit is None:
            before = {k: (len(v) if isinstance(v, list) else v) for k, v in self.stats.items()}
            parts = self._process(sg)
            delta = {}
            for k, v in self.stats.items():
                if k == "iterations":
                    continue
                if isinstance(v, list):
                    delta[k] = v[before.get(k, 0) :]
                elif v != before.get(k, 0):
                    delta[k] = v - before.get(k, 0)
            self.memo[key] = (copy.deepcopy(parts), delta)
            return parts
        parts, delta = hit
        for k, v in delta.items():
            if isinstance(v, list):
                self.stats[k] = self.stats.get(k, []) + list(v)
            else:
                self.stats[k] = self.stats.get(k, 0) + v
        return copy.deepcopy(parts)

    # ------------------------------------------------------------------ build
    def build(
        self,
        X_knot: np.ndarray,
        q_knot: np.ndarray,
        pieces: np.ndarray,
        normals: np.ndarray,
        points: np.ndarray,
    ) -> Trajectory:
        """Segments from the knots (N,4,4), their IK (N,6) and piece ids (N,); sample, repair."""
        cfg = self.cfg
        segs: list[_Segment] = []
        h0 = self._lift_height(X_knot[0], q_knot[0], cfg.interpolation.standoff)
        segs.append(
            _Segment(
                [self._lifted(X_knot[0], h0), X_knot[0]],
                [q_knot[0]] * 2,
                False,
                "approach",
                (int(pieces[0]),),
            )
        )
        start = 0
        n = len(X_knot)
        for j in range(1, n + 1):
            if j == n or pieces[j] != pieces[j - 1]:
                pc = (int(pieces[start]),)
                segs.append(_contact(list(X_knot[start:j]), list(q_knot[start:j]), pc))
                if j < n:
                    pab = (int(pieces[j - 1]), int(pieces[j]))
                    segs += self._hop(X_knot[j - 1], q_knot[j - 1], X_knot[j], q_knot[j], pab)
                start = j
        hn = self._lift_height(X_knot[-1], q_knot[-1], cfg.interpolation.standoff)
        segs.append(
            _Segment(
                [X_knot[-1], self._lifted(X_knot[-1], hn)],
                [q_knot[-1]] * 2,
                False,
                "retreat",
                (int(pieces[-1]),),
            )
        )

        segs = [part for sg in segs for part in self._processed(sg)]
        X = np.concatenate([sg.X if i == 0 else sg.X[1:] for i, sg in enumerate(segs)])
        Q = np.concatenate([sg.Q if i == 0 else sg.Q[1:] for i, sg in enumerate(segs)])
        # Segments were solved separately: keep J6 on one turn across their junctions (the
        # same poses, so the clearances stay valid).
        Q = unwrap_j6(Q)
        bad = np.concatenate([sg.bad if i == 0 else sg.bad[1:] for i, sg in enumerate(segs)])
        clear = np.concatenate([sg.clear if i == 0 else sg.clear[1:] for i, sg in enumerate(segs)])
        contact = np.concatenate(
            [np.full(len(sg.X) - (0 if i == 0 else 1), sg.contact) for i, sg in enumerate(segs)]
        )
        # Segment junctions: the joint step across them is part of the check too.
        if len(Q) > 1:
            step = np.max(np.abs(np.diff(Q, axis=0)), axis=1)
            jump = ~(step <= cfg.timing.max_joint_step)
            bad[:-1] |= jump
            bad[1:] |= jump
        self.stats["unrepaired_samples"] = int(np.sum(bad))
        self.stats["failing_segments"] = [
            (i, sg.kind, int(np.sum(sg.bad))) for i, sg in enumerate(segs) if np.any(sg.bad)
        ]
        # The pieces whose removal would remove each failure (for the caller's last resort).
        self.failing_pieces = [sg.pieces for sg in segs if np.any(sg.bad)]
        knots = [k for sg in segs if sg.contact for k in sg.knots]
        return Trajectory(
            X=X,
            Q=Q,
            contact=contact,
            bad=bad,
            stats=dict(self.stats),
            knots=np.array(knots),
            clearance=clear,
        )

    def finish(
        self,
        inp,
        method: str,
        traj: Trajectory,
        waypoints_B: np.ndarray,
        region_points_B: np.ndarray,
        ik_failures: int | None = None,
    ) -> RegionPlan:
        """Time, measure and verify: the :class:`RegionPlan` of ``traj``."""
        cfg, ctx = self.cfg, self.ctx
        Q = traj.Q.copy()
        fails = ~np.all(np.isfinite(Q), axis=1)
        n_fail = int(np.sum(fails)) if ik_failures is None else int(ik_failures)
        if np.any(fails):
            # Keep the file complete: hold the last good joints (what an executor would do),
            # and the plan is invalid anyway.
            good = np.flatnonzero(~fails)
            if len(good) == 0:
                Q[:] = 0.0
            else:
                for i in np.flatnonzero(fails):
                    prev = good[good < i]
                    Q[i] = Q[prev[-1]] if len(prev) else Q[good[0]]
        clearance = traj.clearance if not np.any(fails) else None
        contact = traj.contact
        if method == "ours":
            # Time-optimal timing on the smooth path (the published method keeps its own).
            tp, clearance = time_region(Q, contact, clearance, ctx.checker, cfg)
            t, X, Q, contact = tp.t, tp.X_BT, tp.Q, tp.contact
        else:
            X = fk_flange_batch(Q) @ self.X_ET
            t = time_parameterize(
                Q,
                X,
                QD_MAX * cfg.timing.qd_scale,
                cfg.timing.qdd_max,
                cfg.timing.tcp_speed,
                cfg.timing.tcp_rot_speed,
            )
        plan = RegionPlan(
            name=inp.name,
            method=method,
            t=t,
            X_BT=X,
            Q=Q,
            contact=contact,
            config=self.config,
            waypoints_B=np.asarray(waypoints_B),
            knots_X_BT=traj.knots,
        )
        clean = cleanable_mask(
            region_points_B,
            inp.keepouts_B,
            ctx.cloud_B,
            cfg.tool.brush_radius,
            cfg.waypoints.keepout_margin,
        )
        m = region_metrics(
            plan,
            cfg,
            ctx.checker,
            region_points_B,
            clean,
            ctx.cloud_B,
            ctx.cloud_normals_B,
            ctx.tree,
            ik_failures=n_fail,
            clearance=clearance,
            clearance_cutoff=cfg.collision.clearance + 0.002,
        )
        m["cleanable_fraction"] = float(np.mean(clean)) if len(clean) else 0.0
        # Keep-outs: the brush edge of every touching sample (contact-flagged, or the TCP
        # within TOUCH_BAND of the cloud) vs. the keep-out polygons.
        touching = contact | (ctx.tree.query(X[:, :3, 3])[0] <= TOUCH_BAND)
        C = X[touching, :3, 3]
        if inp.keepouts_B and len(C):
            edge = keepout_distance(C, inp.keepouts_B) - cfg.tool.brush_radius
            m["min_keepout_distance"] = float(edge.min())
            m["keepout_violations"] = int(np.sum(edge < cfg.waypoints.keepout_margin - 0.001))
        for k, v in traj.stats.items():
            m[k] = v
        if method == "ours":
            m.update(timing_metrics(t, Q, X, contact, cfg, stops=len(tp.stops)))
        plan.metrics = m
        plan.failures = verify_region(m, cfg)
        if traj.stats.get("unrepaired_samples"):
            plan.failures.append(f"{traj.stats['unrepaired_samples']} samples failed a check")
        plan.valid = not plan.failures
        return plan
