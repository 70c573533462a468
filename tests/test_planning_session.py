"""The whole-face session (facewash.planning.session): region order, verified transits, one
timed trajectory, session.csv in the plan folder and its tamper check. A synthetic head (the
canonical face, tests/planning_synthetic.py) planned with the real planner and Drake
clearance queries; three regions keep it short."""

from __future__ import annotations

import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from facewash.io.plan_dir import write_plan_dir
from facewash.io.plan_io import PlanWriteError, read_session_csv, write_session_csv
from facewash.models.cell_config import head_pose
from facewash.planning.config import PlanConfig
from facewash.planning.interpolation import step_sizes
from facewash.planning.pipeline import plan_reconstruction
from facewash.planning.region_planner import PlanContext
from facewash.planning.session import (
    TRANSIT,
    build_session,
    order_regions,
    transit_estimate,
    verify_session,
)
from facewash.planning.timing import finite_differences
from facewash.robot.kinematics import config_flags_batch
from facewash.robot.rm65 import QD_MAX

sys.path.insert(0, str(Path(__file__).parent))
from planning_synthetic import synthetic_recon  # noqa: E402

CFG = PlanConfig()
NAMES = ["forehead", "left_orbital", "nasal"]


@pytest.fixture(scope="module")
def planned():
    from facewash.regions.pipeline import segment

    recon = synthetic_recon(head_pose(0.52, 0.0, 0.37, 0.0, 0.0), 6000, 2)
    regions = segment(recon)
    res = plan_reconstruction(recon, regions, CFG, "ours", NAMES, workers=1)
    return recon, regions, res


@pytest.fixture(scope="module")
def ctx(planned):
    from facewash.planning.clearance.checker import CloudClearanceChecker

    recon, _, _ = planned
    c = CFG.collision
    checker = CloudClearanceChecker(
        recon.points_B,
        CFG.tool,
        None,
        voxel=c.head_voxel,
        radius=c.head_sphere_radius,
        representation=c.head_model,
    )
    return PlanContext(np.asarray(recon.points_B), np.asarray(recon.normals_B), checker, CFG)


@pytest.fixture(scope="module")
def session(planned, ctx):
    _, _, res = planned
    # Start and rest: the arm upright-ish away from the face (its zero pose is the RM65's home).
    q_start = np.array([0.0, 0.3, 1.2, 0.0, 1.3, 0.0])
    return build_session(res.regions, ctx, q_start, check_all=True), q_start


def test_order_regions_is_the_cheapest_order(planned):
    rng = np.random.default_rng(3)
    starts = {k: rng.uniform(-2, 2, 6) for k in "abcde"}
    ends = {k: rng.uniform(-2, 2, 6) for k in "abcde"}
    q0, qr = rng.uniform(-2, 2, 6), rng.uniform(-2, 2, 6)
    qd = QD_MAX * 0.5

    def cost(order):
        c = transit_estimate(q0, starts[order[0]], qd) + transit_estimate(ends[order[-1]], qr, qd)
        return c + sum(
            transit_estimate(ends[a], starts[b], qd) for a, b in itertools.pairwise(order)
        )

    best = min(itertools.permutations("abcde"), key=cost)
    got = order_regions(starts, ends, q0, qr, qd)
    assert sorted(got) == sorted("abcde")
    assert cost(got) == pytest.approx(cost(best))


def test_the_session_runs_every_valid_region_once_and_passes_every_check(planned, session, ctx):
    _, _, res = planned
    s, q_start = session
    valid = [k for k, rp in res.regions.items() if rp.valid]
    assert valid, [rp.failures for rp in res.regions.values()]
    assert sorted(s.order) == sorted(valid)
    assert s.valid, s.failures
    np.testing.assert_allclose(s.Q[0], q_start)
    np.testing.assert_allclose(s.Q[-1], q_start)  # back to rest
    # The region rows are the region's own samples, in order, once each (the first one held
    # at rest after the transit that reached it).
    for k in s.order:
        rows = np.flatnonzero(s.region == k)
        assert np.all(np.diff(rows) == 1)
        np.testing.assert_array_equal(s.Q[rows], res.regions[k].Q)
    # Every sample, checked here again: steps, speeds, the longest interval, configurations.
    dt = np.diff(s.t)
    assert np.all(dt > 0) and dt.max() <= 0.05 + 1e-9
    dp, dr = step_sizes(s.X_BT)
    assert dp.max() <= CFG.interpolation.max_step + 1e-9
    assert dr.max() <= CFG.interpolation.max_rot_step + 1e-9
    assert np.max(np.abs(np.diff(s.Q, axis=0))) <= CFG.timing.max_joint_step + 1e-9
    v, a = finite_differences(s.t, s.Q)
    assert np.max(np.abs(v) / QD_MAX) <= CFG.timing.qd_scale + 1e-6
    assert np.max(np.abs(a)) <= CFG.timing.qdd_max * (1 + 1e-6)
    on_skin = s.contact[:-1] & s.contact[1:]
    assert np.max(dp[on_skin] / dt[on_skin]) <= CFG.timing.tcp_speed * (1 + 1e-6)
    flags = config_flags_batch(s.Q)
    for k in s.order:
        assert np.all(flags[s.region == k] == np.asarray(res.regions[k].config))
    # Link-to-head clearance of every transit row with the planner's head model.
    tr = s.region == TRANSIT
    assert np.min(ctx.checker.check_path(s.Q[tr])) >= CFG.collision.clearance
    m = s.metrics
    assert m["duration"] == pytest.approx(s.t[-1])
    assert 0 < m["contact_time"] < m["duration"]
    assert m["speed_limit_bound"] <= m["duration"]


def test_verify_session_catches_a_sample_moved_into_the_head(planned, session, ctx):
    _, _, res = planned
    s, _ = session
    import copy

    bad = copy.deepcopy(s)
    i = int(np.flatnonzero(bad.region == TRANSIT)[len(bad.t) // 50])
    bad.Q[i] = bad.Q[i] + np.radians([0.0, 0.0, 0.0, 0.0, 0.0, 5.0])
    fails = verify_session(bad, {k: p.config for k, p in res.regions.items()}, ctx, 0.25, 0.05)
    assert any("steps above the bound" in f for f in fails)
    assert any("FK" in f for f in fails)  # the pose columns no longer match


def test_session_csv_is_in_the_plan_and_an_edited_one_is_refused(planned, session, tmp_path):
    from facewash.hardware.plan_file import PlanRefused, load_plan

    recon, regions, res = planned
    res.info["session"] = session[0]  # what plan_reconstruction(..., session=True) files
    out = tmp_path / "plan"
    write_plan_dir(out, res, recon, regions, CFG, None, {})
    doc = json.loads((out / "plan.json").read_text())
    se = doc["session"]
    assert se["file"] == "session.csv" and "session.csv" in doc["files"]
    assert sorted(se["order"]) == sorted(k for k in NAMES if doc["regions"][k]["valid"])
    assert se["valid"] is True, se["failures"]
    assert se["duration"] > se["contact_time"] > 0
    t, pose, q, region = read_session_csv(out / "session.csv")
    assert math.isclose(t[-1], se["duration"], rel_tol=1e-6)
    assert set(region) == {TRANSIT, *se["order"]}
    for k in NAMES:  # the per-region CSVs stay
        assert (out / "trajectories" / f"{k}.csv").is_file()
    load_plan(out)  # accepted as written
    lines = (out / "session.csv").read_text().splitlines()
    cols = lines[100].split(",")
    cols[8] = f"{float(cols[8]) + 1e-4:.9g}"  # j1 of one row, by 0.1 mrad
    lines[100] = ",".join(cols)
    (out / "session.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(PlanRefused, match="session.csv"):
        load_plan(out)


def test_session_csv_round_trip_and_bad_files_name_themselves(session, tmp_path):
    s, _ = session
    p = write_session_csv(tmp_path / "session.csv", s.t, s.X_BT, s.Q, s.region)
    t, pose, q, region = read_session_csv(p)
    np.testing.assert_allclose(t, s.t, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(q, s.Q, atol=1e-8)
    np.testing.assert_allclose(pose[:, :3], s.X_BT[:, :3, 3], atol=1e-8)
    assert region == [str(r) for r in s.region]
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x\n0,1\n")
    with pytest.raises(PlanWriteError, match="bad.csv"):
        read_session_csv(bad)
    with pytest.raises(PlanWriteError, match="out.csv"):
        write_session_csv(tmp_path / "out.csv", s.t, s.X_BT, s.Q, s.region[:-1])


def test_plan_reconstruction_files_a_session_that_starts_and_rests_at_the_first_region(planned):
    # Without a capture (no last joint reading) the session starts at the first region's
    # stand-off and returns there.
    recon, regions, _ = planned
    res = plan_reconstruction(recon, regions, CFG, "ours", NAMES, workers=1, session=True)
    s = res.info["session"]
    assert s.valid, s.failures
    assert sorted(s.order) == sorted(k for k, rp in res.regions.items() if rp.valid)
    first = res.regions[s.order[0]]
    np.testing.assert_allclose(s.Q[0], first.Q[0])
    np.testing.assert_allclose(s.Q[-1], first.Q[0])
    assert res.info["session_time"] > 0
    paper = plan_reconstruction(recon, regions, CFG, "paper", NAMES[:1], workers=1, session=True)
    assert "session" not in paper.info  # the published method has none
