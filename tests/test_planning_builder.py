"""The trajectory builder's per-sample checks on a real Drake head model (a flat skin patch):
a contact stroke whose chord crosses a keep-out zone (its knots alone keep the margin) fails
sample by sample and lifts off there, and a hop between two strokes is flown through free space
with every sample reachable, in the region's configuration and clear of the head."""

from __future__ import annotations

import numpy as np
import pytest

from facewash.planning.attitude import align_z
from facewash.planning.clearance import CloudClearanceChecker
from facewash.planning.config import PlanConfig
from facewash.planning.interpolation import step_sizes
from facewash.planning.joint_trajectory import ALL_CONFIGS, ik_in_config_batch
from facewash.planning.region_planner import PlanContext
from facewash.planning.trajectory_builder import TrajectoryBuilder
from facewash.planning.waypoints import keepout_distance
from facewash.robot.kinematics import config_flags_batch
from facewash.robot.transforms import make_pose


@pytest.fixture(scope="module")
def scene():
    """A flat skin patch (150 x 150 mm, 2 mm grid, centre (0.45, 0.1, 0.45) m) facing the arm,
    as a fused cloud in {B}, with its real Drake head model; the tool starts along +x_B."""
    g = np.arange(-0.075, 0.0751, 0.002)
    yy, zz = np.meshgrid(g, g)
    cloud = np.stack([np.full(yy.size, 0.45), 0.1 + yy.ravel(), 0.45 + zz.ravel()], axis=1)
    normals = np.tile([-1.0, 0.0, 0.0], (len(cloud), 1))
    cfg = PlanConfig()
    checker = CloudClearanceChecker(cloud, cfg.tool, voxel=cfg.collision.head_voxel)
    ctx = PlanContext(cloud, normals, checker, cfg)
    R_init = align_z(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), [1, 0, 0])
    return ctx, R_init, R_init[:, 2].copy()


def _knots(scene, ys: list[float]):
    """Pressed contact poses (along the inward normal) at offsets y (m) along y_B from the patch
    centre, with their IK in the first configuration reaching them all clear of the patch."""
    ctx, R_init, view = scene
    cfg = ctx.cfg
    P = np.array([[0.45, 0.1 + y, 0.45] for y in ys])
    N = np.tile([-1.0, 0.0, 0.0], (len(P), 1))
    X = np.stack(
        [
            make_pose(align_z(R_init, -n), p - cfg.interpolation.press_depth * n)
            for p, n in zip(P, N, strict=True)
        ]
    )
    X_ET = cfg.tool.X_ET()
    for config in ALL_CONFIGS:
        Q = ik_in_config_batch(X, X_ET, config)
        if np.all(np.isfinite(Q)) and np.min(ctx.checker.check_path(Q)) >= cfg.collision.clearance:
            return X, Q, config, P, N
    pytest.fail("no configuration reaches the test knots clear of the patch")


def test_a_stroke_crossing_a_keepout_lifts_off_where_it_crosses(scene):
    ctx, R_init, view = scene
    cfg = ctx.cfg
    X, Q, config, P, N = _knots(scene, [-0.05, 0.05])
    # A small keep-out square between the two knots, on the skin: each knot keeps the margin
    # from it, the straight stroke between them runs over it.
    mid = 0.5 * (P[0] + P[1])
    u = (P[1] - P[0]) / np.linalg.norm(P[1] - P[0])
    v = np.cross(N[0], u)
    square = np.stack(
        [mid + 0.002 * (a * u + b * v) for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    )
    edge_knots = keepout_distance(P, [square]) - cfg.tool.brush_radius
    assert np.all(edge_knots >= cfg.waypoints.keepout_margin), edge_knots
    # Without the keep-out the stroke runs straight over the square (the test can fail) ...
    b0 = TrajectoryBuilder(ctx, config, R_init, view)
    free = b0.build(X, Q, np.zeros(2, int), N, P)
    assert not np.any(free.bad), b0.stats["failing_segments"]
    edge0 = keepout_distance(free.X[:, :3, 3], [square]) - cfg.tool.brush_radius
    assert np.any(free.contact & (edge0 < cfg.waypoints.keepout_margin - 0.001))
    # ... with it, the samples that cross are failures; repair cannot move the two stroke ends,
    # so the builder lifts off over the failing interval: every contact sample keeps the margin
    # and the rest of the trajectory keeps every check.
    builder = TrajectoryBuilder(ctx, config, R_init, view, [square])
    traj = builder.build(X, Q, np.zeros(2, int), N, P)
    assert builder.stats.get("contact_splits", 0) >= 1
    assert not np.any(traj.bad), builder.stats["failing_segments"]
    edge = keepout_distance(traj.X[:, :3, 3], [square]) - cfg.tool.brush_radius
    assert np.all(edge[traj.contact] >= cfg.waypoints.keepout_margin - 0.001)
    assert np.any(~traj.contact[1:-1])  # the lift-off between the two ends
    assert ctx.checker.check_path(traj.Q).min() >= cfg.collision.clearance


def test_a_hop_between_strokes_keeps_every_check(scene):
    ctx, R_init, view = scene
    cfg = ctx.cfg
    X, Q, config, P, N = _knots(scene, [-0.04, -0.01, 0.01, 0.04])
    builder = TrajectoryBuilder(ctx, config, R_init, view)
    traj = builder.build(X, Q, np.array([0, 0, 1, 1]), N, P)
    assert not np.any(traj.bad), builder.stats["failing_segments"]
    assert np.all(np.isfinite(traj.Q))
    flags = config_flags_batch(traj.Q)
    assert np.all(flags == np.asarray(config))
    dp, dr = step_sizes(traj.X)
    assert (
        dp.max() <= cfg.interpolation.max_step + 1e-9
        and dr.max() <= cfg.interpolation.max_rot_step + 1e-9
    )
    assert np.max(np.abs(np.diff(traj.Q, axis=0))) <= cfg.timing.max_joint_step + 1e-9
    # The hop leaves the skin: off-contact samples between the strokes, all clear of the head.
    off = np.flatnonzero(~traj.contact)
    assert len(off) > 0
    clear = ctx.checker.check_path(traj.Q)
    assert clear.min() >= cfg.collision.clearance
