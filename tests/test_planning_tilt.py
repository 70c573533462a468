"""Tilted brush attitudes for the lateral regions (ours): waypoints that no anchor view's
attitude reaches at all get a tilted initial attitude (within ``max_tilt`` of the normal) and
the bisection towards the ideal, instead of being dropped; the guarantees stay.

On a synthetic reconstruction (canonical face, head turned 15 deg) the left lateral region is
planned with the default ``max_tilt`` and with a 1 deg cone (~ no cone: anchor bisection only)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from facewash.planning.config import AttitudeConfig, PlanConfig
from facewash.planning.pipeline import plan_reconstruction

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(scope="module")
def lateral_plans():
    from planning_synthetic import synthetic_recon

    from facewash.models.cell_config import head_pose
    from facewash.regions.pipeline import segment

    recon = synthetic_recon(head_pose(0.52, 0.03, 0.38, math.radians(15.0)), 12000, seed=5)
    regions = segment(recon)
    out = {}
    for key, cfg in (
        ("tilt", PlanConfig()),
        ("aligned", PlanConfig(attitude=AttitudeConfig(max_tilt=math.radians(1.0), tilt_steps=1))),
    ):
        res = plan_reconstruction(recon, regions, cfg, "ours", ["left_lateral"])
        out[key] = (cfg, res.regions["left_lateral"])
    return out


def test_tilting_keeps_waypoints_the_normal_cannot_reach(lateral_plans):
    _, tilt = lateral_plans["tilt"]
    _, aligned = lateral_plans["aligned"]
    mt, ma = tilt.metrics, aligned.metrics
    assert mt["waypoints"] == ma["waypoints"]
    assert mt["waypoints_dropped"] < ma["waypoints_dropped"], (mt, ma)
    assert mt["coverage"] > ma["coverage"]
    # Unreachable skin counts as not covered: the cleanable set does not depend on the arm.
    assert mt["cleanable_points"] == ma["cleanable_points"]


@pytest.mark.parametrize("key", ["tilt", "aligned"])
def test_tilted_plans_keep_the_guarantees(lateral_plans, key):
    cfg, rp = lateral_plans[key]
    m = rp.metrics
    assert rp.samples > 10
    assert 0.0 <= m["waypoint_tilt_mean"] <= m["waypoint_tilt_max"] < np.pi / 2
    if key == "tilt":
        assert m["waypoints_tilt_cone"] > 0  # the cone is what kept the extra waypoints
    assert m["configuration_flips"] == 0 and m["samples_off_config"] == 0
    assert m["ik_failures"] == 0 and m["joint_limit_violations"] == 0
    assert m["max_joint_step"] <= cfg.timing.max_joint_step + 1e-7
    assert m["max_translation_step"] <= cfg.interpolation.max_step + 1e-7
    assert m["min_clearance"] >= cfg.collision.clearance
    # The alignment error is measured at the samples against the cloud normals: reported.
    assert 0.0 <= m["normal_alignment_error_mean"] <= m["normal_alignment_error_max"] < np.pi / 2
