"""Reach diagnosis: the wrist-centre band of the RM65 and the closed-form proof that a point is
beyond reach at every attitude within the tilt cone, checked against the closed-form IK; and the
planner's report of why a region's coverage falls short."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from facewash.planning.attitude import align_z, rot_z, tilt_cone
from facewash.planning.config import PlanConfig
from facewash.planning.joint_trajectory import ALL_CONFIGS, ik_in_config_batch, rung_poses
from facewash.planning.reach import reach_deficit, wrist_band
from facewash.robot.kinematics import fk_flange_batch
from facewash.robot.rm65 import D1, D6, Q_LOWER, Q_UPPER

sys.path.insert(0, str(Path(__file__).parent))


def test_wrist_band_is_what_forward_kinematics_spans():
    rng = np.random.default_rng(0)
    Q = rng.uniform(Q_LOWER, Q_UPPER, size=(4000, 6))
    X = fk_flange_batch(Q)
    w = X[:, :3, 3] - D6 * X[:, :3, 2]
    d = np.linalg.norm(w - [0.0, 0.0, D1], axis=1)
    lo, hi = wrist_band()
    assert np.all(d >= lo - 1e-12) and np.all(d <= hi + 1e-12)
    # The ends are attained: stretched elbow and the fold limit.
    for q3, target in ((0.0, hi), (Q_UPPER[2], lo)):
        q = np.array([0.3, -0.4, q3, 0.5, 0.7, 0.1])
        Xq = fk_flange_batch(q[None])[0]
        wq = Xq[:3, 3] - D6 * Xq[:3, 2]
        assert np.linalg.norm(wq - [0.0, 0.0, D1]) == pytest.approx(target, abs=1e-12)


def test_reach_deficit_is_zero_wherever_the_arm_actually_reaches():
    """Necessary condition: any pose FK produces (tool axis tilted from the normal by up to
    max_tilt) has deficit 0."""
    cfg = PlanConfig()
    X_ET = cfg.tool.X_ET()
    rng = np.random.default_rng(1)
    Q = rng.uniform(Q_LOWER, Q_UPPER, size=(3000, 6))
    X = fk_flange_batch(Q) @ X_ET
    z = X[:, :3, 2]
    # Outward normal n: -z tilted by a random angle <= max_tilt about a random perpendicular.
    a = rng.uniform(0.0, cfg.attitude.max_tilt, size=len(z))
    perp = np.cross(z, rng.normal(size=z.shape))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    n = -(np.cos(a)[:, None] * z + np.sin(a)[:, None] * perp)
    d = reach_deficit(X[:, :3, 3], n, X_ET, cfg.attitude.max_tilt)
    assert np.all(d == 0.0)


def test_a_positive_deficit_means_no_ik_at_any_attitude_of_the_cone():
    cfg = PlanConfig()
    X_ET = cfg.tool.X_ET()
    tilt = math.radians(15.0)
    # Points straight out from the shoulder, normals facing the arm: the far ones are beyond the
    # stretched arm; at 0.29 m the tool's length puts the wrist on the shoulder (the elbow
    # cannot fold that far); 0.45 m is reachable.
    xs = np.array([0.29, 0.45, 0.9, 1.0])
    P = np.stack([xs, np.zeros_like(xs), np.full_like(xs, D1)], axis=1)
    N = np.tile([-1.0, 0.0, 0.0], (len(xs), 1))
    d, side = reach_deficit(P, N, X_ET, tilt, return_side=True)
    assert list(side) == [-1, 0, 1, 1], (d, side)
    assert np.all((d > 0) == (side != 0))
    psi = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    Rz = np.stack([rot_z(a) for a in psi])
    R_ref = align_z(np.eye(3), [1.0, 0.0, 0.0])
    for p, n, di in zip(P, N, d, strict=True):
        Rs = [align_z(R_ref, -n)]
        for t in np.linspace(tilt / 6, tilt, 6):
            Rs += list(tilt_cone(R_ref, -n, float(t), 16))
        # every candidate attitude at every free rotation, as the planner's rungs
        X = rung_poses(np.stack(Rs), Rz, np.repeat(p[None], len(Rs), 0)).reshape(-1, 4, 4)
        reached = any(
            np.any(np.isfinite(ik_in_config_batch(X, X_ET, c)[:, 0])) for c in ALL_CONFIGS
        )
        assert reached == (di == 0.0), (p, di)


def test_a_turned_head_reports_why_its_far_cheek_falls_short():
    """Head turned 20 deg away and 0.56 m out: the far lateral region cannot reach 95% and its
    failure names the waypoints beyond reach, each of which truly has no IK."""
    from planning_synthetic import synthetic_recon

    from facewash.models.cell_config import head_pose
    from facewash.planning.pipeline import plan_reconstruction
    from facewash.regions.pipeline import segment

    recon = synthetic_recon(head_pose(0.56, 0.03, 0.38, math.radians(20.0)), 12000, seed=5)
    regions = segment(recon)
    res = plan_reconstruction(recon, regions, PlanConfig(), "ours", ["left_lateral"], workers=1)
    rp = res.regions["left_lateral"]
    m = rp.metrics
    assert not rp.valid
    msg = "; ".join(rp.failures)
    assert "coverage" in msg and "beyond the arm's reach" in msg, msg
    assert m["waypoints_beyond_reach"] > 0
    assert m["waypoints_beyond_reach_far"] == m["waypoints_beyond_reach"]  # too far, not near
    assert "move the head closer" in msg
    assert m["reach_deficit_max"] > 0.0
    n = (
        m["waypoints_beyond_reach"]
        + m["waypoints_blocked"]
        + m["waypoints_no_ik"]
        + m["waypoints_in_dropped_pieces"]
    )
    assert n == m["waypoints_dropped"]
