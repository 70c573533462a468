"""Verification of a region trajectory: every property the executor relies on, measured.

Everything is recomputed from the joint samples (the truth that gets executed): forward
kinematics, configuration flags, steps, limits, speeds, clearance (Drake queries against the
head model), coverage and normal alignment. Units: m, rad, s; poses in {B}.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from facewash.planning.config import PlanConfig
from facewash.planning.interpolation import step_sizes
from facewash.planning.metrics import alignment_errors, coverage
from facewash.planning.result import RegionPlan
from facewash.planning.timing import finite_differences
from facewash.robot.kinematics import config_flags_batch, fk_flange_batch
from facewash.robot.rm65 import Q_LOWER, Q_UPPER, QD_MAX

__all__ = ["TOUCH_BAND", "region_metrics", "verify_region"]

_TOL = 1e-9
# A sample touches the face when its TCP (the brush face centre) is within this distance of
# the fused cloud, contact-flagged or not (approach, lift-off, hops): keep-outs are checked on
# every touching sample, by the planner and again by ``facewash execute`` (m).
TOUCH_BAND = 0.003


def region_metrics(
    plan: RegionPlan,
    cfg: PlanConfig,
    checker: Any,
    region_points_B: np.ndarray,
    cleanable: np.ndarray,
    cloud_B: np.ndarray,
    cloud_normals_B: np.ndarray,
    cloud_tree: cKDTree | None = None,
    ik_failures: int = 0,
    clearance: np.ndarray | None = None,
    clearance_cutoff: float | None = None,
) -> dict[str, Any]:
    """The figures of one region trajectory (see :func:`verify_region` for the checks).

    ``checker`` has ``check_path(Q) -> (N,)`` clearances in m (``CloudClearanceChecker`` or
    ``facewash.robot.collision.CellClearanceChecker``); ``cloud_normals_B`` are outward
    normals of the cloud used for the alignment error at contact samples. ``clearance``: the
    per-sample clearances (m) already measured with the same checker on exactly these joints
    (exact up to ``clearance_cutoff``, ``inf`` beyond), so they are not queried twice.
    """
    Q, X, t = plan.Q, plan.X_BT, plan.t
    n = len(Q)
    m: dict[str, Any] = {"samples": int(n), "duration": float(t[-1] - t[0]) if n else 0.0}
    if n == 0:
        return m
    X_ET = cfg.tool.X_ET()
    X_fk = fk_flange_batch(Q) @ X_ET
    m["fk_error_max"] = float(np.max(np.linalg.norm(X_fk[:, :3, 3] - X[:, :3, 3], axis=1)))
    flags = config_flags_batch(Q)
    changes = np.any(np.diff(flags, axis=0) != 0, axis=1) if n > 1 else np.zeros(0, bool)
    m["configuration_flips"] = int(np.sum(changes))
    ref = plan.config if plan.config is not None else tuple(flags[0])
    m["samples_off_config"] = int(np.sum(np.any(flags != np.asarray(ref), axis=1)))
    m["ik_failures"] = int(ik_failures)
    dp, dr = step_sizes(X)
    m["max_translation_step"] = float(dp.max()) if len(dp) else 0.0
    m["max_rotation_step"] = float(dr.max()) if len(dr) else 0.0
    dq = np.abs(np.diff(Q, axis=0))
    m["max_joint_step"] = float(dq.max()) if len(dq) else 0.0
    m["joint_limit_violations"] = int(np.sum(np.any((Q < Q_LOWER - _TOL) | (Q > Q_UPPER), 1)))
    if n > 1:
        v, a = finite_differences(t, Q)
        m["max_joint_speed_ratio"] = float(np.max(np.abs(v) / QD_MAX))
        m["max_joint_acceleration"] = float(np.max(np.abs(a)))
        seg_contact = plan.contact[:-1] & plan.contact[1:]
        spd = dp / np.diff(t)
        m["max_tcp_speed"] = float(spd.max())
        m["max_tcp_speed_contact"] = float(spd[seg_contact].max()) if np.any(seg_contact) else 0.0
    if clearance is not None and len(clearance) == n:
        clear = np.asarray(clearance, dtype=float)
        cutoff = float(clearance_cutoff if clearance_cutoff is not None else np.inf)
    else:
        clear = checker.check_path(Q)
        cutoff = float(getattr(checker, "max_distance", np.inf))
    m["min_clearance"] = float(np.min(clear))
    if not np.isfinite(m["min_clearance"]):
        # Nothing within the query range: the clearance is at least the cut-off.
        m["min_clearance"] = cutoff
        m["min_clearance_is_lower_bound"] = True
    m["clearance_violations"] = int(np.sum(clear < cfg.collision.clearance))
    C = X[plan.contact, :3, 3]
    m["contact_samples"] = int(len(C))
    m["coverage"] = coverage(region_points_B, C, cfg.tool.brush_radius, cleanable)
    m["cleanable_points"] = int(np.sum(cleanable))
    if len(C):
        tree = cloud_tree if cloud_tree is not None else cKDTree(cloud_B)
        _, idx = tree.query(C)
        nrm = cloud_normals_B[idx]
        err = alignment_errors(X[plan.contact, :3, 2], nrm)
        m["normal_alignment_error_mean"] = float(np.mean(err))
        m["normal_alignment_error_max"] = float(np.max(err))
        depth = np.einsum("ij,ij->i", cloud_B[idx] - C, nrm)
        m["press_depth_mean"] = float(np.mean(depth))
        m["press_depth_max"] = float(np.max(depth))
    return m


def verify_region(m: dict[str, Any], cfg: PlanConfig) -> list[str]:
    """The checks a valid region trajectory passes; returns the failures (empty = valid)."""
    f: list[str] = []
    if m.get("samples", 0) < 2:
        return ["no trajectory"]
    if m["ik_failures"]:
        f.append(f"{m['ik_failures']} samples without an IK solution")
    if m["configuration_flips"] or m["samples_off_config"]:
        f.append(
            f"{m['configuration_flips']} configuration flips, "
            f"{m['samples_off_config']} samples off the region's configuration"
        )
    if m["fk_error_max"] > 1e-6:
        f.append(f"pose columns disagree with FK by {m['fk_error_max']:.2e} m")
    if m["max_translation_step"] > cfg.interpolation.max_step + _TOL:
        f.append(f"translation step {m['max_translation_step'] * 1e3:.2f} mm > bound")
    if m["max_rotation_step"] > cfg.interpolation.max_rot_step + _TOL:
        f.append(f"rotation step {np.degrees(m['max_rotation_step']):.2f} deg > bound")
    if m["max_joint_step"] > cfg.timing.max_joint_step + _TOL:
        f.append(f"joint step {np.degrees(m['max_joint_step']):.2f} deg > bound")
    if m["joint_limit_violations"]:
        f.append(f"{m['joint_limit_violations']} samples beyond joint limits")
    if m.get("max_joint_speed_ratio", 0.0) > cfg.timing.qd_scale + 1e-6:
        f.append(f"joint speed {m['max_joint_speed_ratio']:.2f} of the limit > qd_scale")
    if m.get("max_joint_acceleration", 0.0) > cfg.timing.qdd_max * (1 + 1e-6):
        f.append(f"joint acceleration {m['max_joint_acceleration']:.2f} rad/s^2 > qdd_max")
    if m.get("max_tcp_speed", 0.0) > cfg.timing.tcp_speed * (1 + 1e-6):
        f.append(f"TCP speed {m['max_tcp_speed'] * 1e3:.1f} mm/s > limit")
    if m["clearance_violations"]:
        f.append(
            f"{m['clearance_violations']} samples with link-to-head clearance "
            f"< {cfg.collision.clearance * 1e3:.0f} mm (min {m['min_clearance'] * 1e3:.1f} mm)"
        )
    if m.get("keepout_violations"):
        f.append(
            f"{m['keepout_violations']} touching samples bring the brush edge within "
            f"{cfg.waypoints.keepout_margin * 1e3:.0f} mm of a keep-out zone "
            f"(closest {m['min_keepout_distance'] * 1e3:.1f} mm)"
        )
    if m["coverage"] < cfg.verify.coverage_min:
        f.append(f"coverage {m['coverage']:.1%} < {cfg.verify.coverage_min:.0%}")
    return f
