"""The published method (``--method paper``), reproduced as described, for side-by-side numbers.

Per cleaning region (frames {B}, m, rad):

1. Waypoints: the region's 3D landmarks, ordered in zigzag rows, all kept (dense).
2. Normals: growing spherical neighbourhood + PCA, oriented against the anchor camera's z.
3. Attitude: initial = the anchor view's camera attitude, ideal = z_T along the inward normal
   (smallest rotation from the initial one, no use of the brush's symmetry). If the ideal pose
   fails the dual criterion (an IK solution within the joint limits AND in the region's
   reference configuration, the anchor pose's), Slerp between initial and ideal and bisect for
   the largest feasible weight (tolerance ``bisect_eps``); a waypoint failing even at the
   initial attitude is skipped.
4. One Cartesian spline (positions C2, rotations ``RotationSpline``) through the reachable
   poses, sampled within the same step bounds as ours, with straight approach / retreat.
5. Pointwise IK: every sample takes the analytic solution closest to the previous sample's
   joints (any configuration); no solution = an IK failure (the joints hold). No z-rotation
   freedom, no repair, no collision avoidance: the same verification then measures
   configuration flips, IK failures, joint jumps and clearance, which is where the published
   method failed.
"""

from __future__ import annotations

import time

import numpy as np

from facewash.planning.attitude import align_z, bisect_weight, slerp
from facewash.planning.config import PlanConfig
from facewash.planning.interpolation import fit_spline, sample_path
from facewash.planning.joint_trajectory import ALL_CONFIGS, ik_in_config_batch
from facewash.planning.region_planner import PlanContext, RegionInput, _failed
from facewash.planning.result import RegionPlan
from facewash.planning.trajectory_builder import Trajectory, TrajectoryBuilder
from facewash.planning.waypoints import landmark_path
from facewash.robot.kinematics import closest_to_seed, ik_tool
from facewash.robot.transforms import make_pose

__all__ = ["plan_region_paper", "pointwise_ik"]


def pointwise_ik(X_BT: np.ndarray, X_ET: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, int]:
    """The method's IK along samples (N,4,4): each sample's analytic solution closest to the
    previous one (any configuration). Returns joints (N,6), NaN rows where no solution exists,
    and the number of such IK failures."""
    Q = np.full((len(X_BT), 6), np.nan)
    q_prev = np.asarray(q0, dtype=float)
    fails = 0
    for i, X in enumerate(X_BT):
        sol = closest_to_seed(ik_tool(X, X_ET), q_prev)
        if sol is None:
            fails += 1
            continue
        Q[i] = sol.q
        q_prev = sol.q
    return Q, fails


def plan_region_paper(inp: RegionInput, ctx: PlanContext) -> RegionPlan:
    """Plan one region with the published method (see the module docstring)."""
    t0 = time.perf_counter()
    cfg = ctx.cfg
    pts = np.asarray(inp.points_B, dtype=float)
    if len(pts) < 10:
        return _failed(inp, "paper", f"region {inp.name!r} has only {len(pts)} points", t0)
    # landmark waypoints, their normals and pressed centres
    P = landmark_path(inp.landmarks_B, pts)
    if len(P) < 2:
        return _failed(inp, "paper", f"only {len(P)} landmarks in the region", t0)
    N = ctx.normals(P, inp.view_dir_B)
    Pc = P - cfg.interpolation.press_depth * N
    R_init = np.asarray(inp.R_init, dtype=float)
    config = _paper_config(inp, R_init, Pc, cfg.tool.X_ET())
    # one Slerp bisection per waypoint (ideal attitude if it has IK, else the largest weight)
    K, kept = _paper_knots(R_init, N, Pc, config, cfg)
    if len(K) < 2:
        return _failed(inp, "paper", "unreachable: fewer than 2 landmark waypoints pass", t0)
    # approach, the spline through the knots, retreat; point-wise IK of every sample
    traj, fails = _paper_trajectory(K, config, cfg)
    builder = TrajectoryBuilder(ctx, config, R_init, inp.view_dir_B)
    plan = builder.finish(inp, "paper", traj, P[kept], pts, ik_failures=fails)
    m = plan.metrics
    m["waypoints"] = int(len(P))
    m["waypoints_dropped"] = int(len(P) - len(kept))
    plan.planning_time = time.perf_counter() - t0
    m["planning_time"] = plan.planning_time
    return plan


def _paper_config(inp: RegionInput, R_init: np.ndarray, Pc: np.ndarray, X_ET: np.ndarray):
    """The anchor pose's configuration, else the one in which the anchor attitude reaches the
    most waypoints."""
    if inp.config_hint is not None:
        return tuple(inp.config_hint)
    X = np.stack([make_pose(R_init, p) for p in Pc])
    counts = {
        c: int(np.sum(np.isfinite(ik_in_config_batch(X, X_ET, c)[:, 0]))) for c in ALL_CONFIGS
    }
    return max(counts, key=counts.get)


def _paper_knots(R_init, N, Pc, config, cfg: PlanConfig) -> tuple[np.ndarray, list[int]]:
    """Knot poses (M,4,4) of the waypoints that some Slerp weight reaches, and their indices."""
    X_ET = cfg.tool.X_ET()

    def pose(i: int, w: float) -> np.ndarray:
        return make_pose(slerp(R_init, align_z(R_init, -N[i]), w), Pc[i])

    def dual(i: int, w: float) -> bool:
        return bool(np.all(np.isfinite(ik_in_config_batch(pose(i, w)[None], X_ET, config))))

    knots, kept = [], []
    for i in range(len(Pc)):
        w = bisect_weight(lambda w, i=i: dual(i, w), cfg.attitude.bisect_eps)
        if w is not None:
            knots.append(pose(i, w))
            kept.append(i)
    return (np.stack(knots) if knots else np.zeros((0, 4, 4))), kept


def _paper_trajectory(K: np.ndarray, config, cfg: PlanConfig) -> tuple[Trajectory, int]:
    """Approach along -z, the SE(3) spline through the knots K, retreat; point-wise IK from the
    first knot's solution (the method's interpolation, no configuration control)."""
    ip = cfg.interpolation

    def lifted(X: np.ndarray) -> np.ndarray:
        Y = X.copy()
        Y[:3, 3] -= ip.standoff * Y[:3, 2]
        return Y

    parts, contact = [], []
    for seg, c in (([lifted(K[0]), K[0]], False), (list(K), True), ([K[-1], lifted(K[-1])], False)):
        _, X = sample_path(fit_spline(np.stack(seg), ip.L), ip.max_step, ip.max_rot_step, L=ip.L)
        if parts:
            X = X[1:]
        parts.append(X)
        contact.append(np.full(len(X), c))
    X_all = np.concatenate(parts)
    X_ET = cfg.tool.X_ET()
    q0 = ik_in_config_batch(K[:1], X_ET, config)[0]
    Q, fails = pointwise_ik(X_all, X_ET, q0)
    traj = Trajectory(
        X=X_all,
        Q=Q,
        contact=np.concatenate(contact),
        bad=~np.all(np.isfinite(Q), axis=1),
        stats={"waypoint_source": "landmarks"},
        knots=K,
    )
    return traj, fails
