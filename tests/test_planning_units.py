"""Planning building blocks on synthetic geometry: attitudes, ladder DP, splines, normals,
coverage raster with keep-outs, timing, the head model and the plan files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from facewash.io.plan_io import (
    CSV_HEADER,
    PlanWriteError,
    read_trajectory_csv,
    write_plan_json,
    write_trajectory_csv,
)
from facewash.planning.attitude import (
    align_z,
    angle_between,
    bisect_weight,
    clamp_tilt,
    ladder_dp,
    rot_z,
    slerp,
    tilt_cone,
)
from facewash.planning.config import (
    InterpolationConfig,
    PlanConfig,
    PlanningError,
    WaypointConfig,
)
from facewash.planning.interpolation import fit_spline, sample_path, step_sizes
from facewash.planning.normals import estimate_normals
from facewash.planning.timing import finite_differences, time_parameterize
from facewash.planning.waypoints import cleanable_mask, coverage_path, keepout_distance
from facewash.robot.kinematics import fk_flange_batch
from facewash.robot.rm65 import QD_MAX
from facewash.robot.transforms import make_pose, rotation_angle


def test_align_z_is_the_smallest_rotation_onto_the_target():
    rng = np.random.default_rng(0)
    for _ in range(20):
        R0 = Rotation.random(random_state=rng).as_matrix()
        z = rng.normal(size=3)
        z /= np.linalg.norm(z)
        R = align_z(R0, z)
        assert np.allclose(R[:, 2], z, atol=1e-9)
        # The turn equals the angle between the z axes: nothing spent about z.
        ang = np.arccos(np.clip(R0[:, 2] @ z, -1, 1))
        assert rotation_angle(R0.T @ R) == pytest.approx(ang, abs=1e-7)


def test_bisection_finds_the_feasibility_boundary_to_eps():
    for w_true in (0.0, 0.13, 0.5, 0.97):
        w = bisect_weight(lambda w, b=w_true: w <= b, eps=0.01)
        assert w is not None and w <= w_true + 1e-12 and w_true - w <= 0.01
    assert bisect_weight(lambda w: True) == 1.0
    assert bisect_weight(lambda w: False) is None


def test_clamp_tilt_and_tilt_cone_put_the_brush_axis_at_the_asked_tilt():
    rng = np.random.default_rng(3)
    for _ in range(10):
        R0 = Rotation.random(random_state=rng).as_matrix()
        z = rng.normal(size=3)
        z /= np.linalg.norm(z)
        tilt0 = float(angle_between(R0[:, 2], z)[0])
        Rc = clamp_tilt(R0, z, np.radians(30.0))
        got = float(angle_between(Rc[:, 2], z)[0])
        assert got == pytest.approx(min(tilt0, np.radians(30.0)), abs=1e-6)
        # Clamping only turns towards the ideal: the ideal attitude stays the same.
        assert np.allclose(align_z(Rc, z), align_z(R0, z), atol=1e-6)
        cone = tilt_cone(R0, z, np.radians(25.0), 8)
        assert cone.shape == (8, 3, 3)
        assert np.allclose(angle_between(cone[:, :, 2], z), np.radians(25.0), atol=1e-9)
        for R in cone:
            assert np.allclose(R.T @ R, np.eye(3), atol=1e-9)
        # Eight distinct directions around the normal; the first leans towards R0's z.
        assert len({tuple(np.round(R[:, 2], 6)) for R in cone}) == 8
        lean = [float(R[:, 2] @ R0[:, 2]) for R in cone]
        assert int(np.argmax(lean)) == 0


def test_slerp_endpoints_and_midpoint():
    R0 = np.eye(3)
    R1 = rot_z(1.0)
    assert np.allclose(slerp(R0, R1, 0.0), R0)
    assert np.allclose(slerp(R0, R1, 1.0), R1)
    assert rotation_angle(slerp(R0, R1, 0.5)) == pytest.approx(0.5)


def test_ladder_dp_takes_the_least_motion_and_avoids_forbidden_jumps():
    W, K = 6, 4
    psi = np.linspace(0, 2 * np.pi, K, endpoint=False)
    Q = np.zeros((W, K, 6))
    for k in range(K):
        Q[:, k, 5] = psi[k]  # rung k: J6 at psi_k
    Q[:, :, 0] = np.arange(W)[:, None] * 0.01
    Q[2, 0] = np.nan  # rung 0 unavailable at waypoint 2
    choice, cost = ladder_dp(Q, psi, rot_weight=0.02, max_jump=np.radians(10))
    # Staying on one rung is cheapest; rung 0 is broken at layer 2 so the DP stays on 1..3.
    assert len(set(choice.tolist())) == 1 and choice[0] != 0
    assert cost == pytest.approx(0.05, abs=1e-9)
    # A layer without any rung is skipped (-1), the rest still chained.
    Q[3] = np.nan
    choice, _ = ladder_dp(Q, psi, max_jump=np.radians(10))
    assert choice[3] == -1 and np.all(choice[[0, 1, 2, 4, 5]] >= 0)


def _knots(n=8, seed=0):
    rng = np.random.default_rng(seed)
    X = []
    for i in range(n):
        R = Rotation.from_rotvec([0.1 * i, 0.05 * np.sin(i), 0.3 * i]).as_matrix()
        X.append(make_pose(R, [0.4 + 0.005 * i, 0.01 * np.sin(i), 0.35 + rng.normal() * 1e-3]))
    return np.stack(X)


def test_spline_passes_through_knots_and_samples_keep_the_step_bounds():
    K = _knots()
    sp = fit_spline(K, L=0.1)
    X = sp(sp.s_knots)
    assert np.allclose(X[:, :3, 3], K[:, :3, 3], atol=1e-9)
    assert all(rotation_angle(a[:3, :3].T @ b[:3, :3]) < 1e-7 for a, b in zip(X, K, strict=True))
    s, Xs = sample_path(sp, 0.0012, np.radians(0.5), L=0.1)
    dp, dr = step_sizes(Xs)
    assert dp.max() <= 0.0012 and dr.max() <= np.radians(0.5)
    assert np.all(np.diff(s) > 0)


def test_growing_ball_normals_on_a_sphere_are_radial_and_outward():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(4000, 3))
    d[:, 2] = -np.abs(d[:, 2])  # the half facing a camera at -z
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = np.array([0.5, 0.0, 0.4])
    P = c + 0.08 * d
    q = P[:50]
    n, r = estimate_normals(P, q, view_dirs_B=np.array([0.0, 0.0, 1.0]), k=30, r0=0.002)
    radial = (q - c) / 0.08
    assert np.min(np.einsum("ij,ij->i", n, radial)) > 0.98  # outward, within ~11 deg
    assert np.all(r >= 0.002) and np.all(np.isclose((r - 0.002) / 0.001 % 1, 0) | (r == 0.03))


def _plane_patch(n=6000, half=0.05, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-half, half, size=(n, 2))
    P = np.column_stack([np.full(n, 0.45), uv[:, 0], 0.37 + uv[:, 1]])  # plane x = 0.45
    N = np.tile([-1.0, 0.0, 0.0], (n, 1))
    return P, N


def test_coverage_raster_covers_the_cleanable_area_and_keeps_out():
    P, _ = _plane_patch()
    t = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    eye = np.column_stack([np.full(16, 0.45), 0.01 * np.cos(t), 0.37 + 0.006 * np.sin(t)])
    r, margin = 0.02, 0.008
    cp = coverage_path(P, [eye], r, 0.03, 0.005, margin, P, outward_B=np.array([-1.0, 0, 0]))
    assert len(cp.points_B) > 10
    assert keepout_distance(cp.points_B, [eye]).min() >= r + margin - 1e-9
    clean = cleanable_mask(P, [eye], P, r, margin)
    assert 0.3 < clean.mean() < 1.0  # the keep-out removes some area, not all
    d = np.min(np.linalg.norm(P[clean][:, None] - cp.points_B[None], axis=2), axis=1)
    assert np.mean(d <= r) >= 0.95
    # Points inside the eye opening are not cleanable.
    inside = keepout_distance(P, [eye]) == 0
    assert inside.any() and not clean[inside].any()


def test_time_parameterisation_respects_every_limit_and_starts_and_ends_at_rest():
    n = 300
    s = np.linspace(0, 1, n)
    Q = np.column_stack([0.3 * np.sin(2 * np.pi * s * k) for k in range(1, 7)])
    X = fk_flange_batch(Q)
    qd = QD_MAX * 0.5
    t = time_parameterize(Q, X, qd, qdd_max=2.0, tcp_speed=0.05, tcp_rot_speed=0.8)
    assert t[0] == 0 and np.all(np.diff(t) > 0)
    v, a = finite_differences(t, Q)
    assert np.all(np.abs(v) <= qd * (1 + 1e-9))
    assert np.max(np.abs(a)) <= 2.0 * (1 + 1e-6)
    dp = np.linalg.norm(np.diff(X[:, :3, 3], axis=0), axis=1)
    assert np.max(dp / np.diff(t)) <= 0.05 * (1 + 1e-9)


def test_plan_config_rejects_nonsense_naming_the_field():
    with pytest.raises(PlanningError, match=r"interpolation\.max_step"):
        InterpolationConfig(max_step=0.0)
    with pytest.raises(PlanningError, match=r"waypoints\.overlap"):
        PlanConfig(waypoints=WaypointConfig(overlap=1.0))
    assert PlanConfig().line_spacing == pytest.approx(0.03)


def test_trajectory_csv_round_trip_and_pose_columns_are_fk(tmp_path):
    rng = np.random.default_rng(3)
    Q = np.cumsum(rng.normal(scale=0.01, size=(50, 6)), axis=0)
    X_ET = make_pose(p=[0, 0, 0.12])
    X = fk_flange_batch(Q) @ X_ET
    t = np.linspace(0, 5, 50)
    p = write_trajectory_csv(tmp_path / "a.csv", t, X, Q)
    assert p.read_text().splitlines()[0] == ",".join(CSV_HEADER)
    t2, pose, Q2 = read_trajectory_csv(p)
    assert np.allclose(t2, t) and np.allclose(Q2, Q, atol=1e-8)
    assert np.allclose(pose[:, :3], X[:, :3, 3], atol=1e-8)
    q = pose[:, 3:]
    assert np.allclose(np.linalg.norm(q, axis=1), 1, atol=1e-7)
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)  # sign-continuous
    with pytest.raises(PlanWriteError, match="non-finite"):
        Q[3, 2] = np.nan
        write_trajectory_csv(tmp_path / "b.csv", t, X, Q)


def test_plan_json_refuses_nan_and_writes_format(tmp_path):
    p = write_plan_json(tmp_path / "plan.json", {"x": float("inf"), "y": np.float32(1.5)})
    d = json.loads(p.read_text())
    assert d["format"] == "facewash.plan/1" and d["x"] is None and d["y"] == 1.5


# ----------------------------------------------------------------------------------------
# The fast paths give the results of the plain formulations (the planner's output must not
# depend on how these are computed).
# ----------------------------------------------------------------------------------------


def _ladder_reference(Q, psi, rot_weight, max_jump, start_q=None):
    """Layer-by-layer ladder DP written plainly (the formulation ladder_dp batches)."""
    W, K, _ = Q.shape
    feas = np.all(np.isfinite(Q), axis=2)
    if W == 0:
        return np.zeros(0, int), 0.0
    if start_q is not None:
        d0 = np.nan_to_num(np.max(np.abs(Q[0] - start_q), axis=1), nan=np.inf)
        cost = np.where(feas[0], d0, np.inf)
    else:
        cost = np.where(feas[0], 0.0, np.inf)
    back = np.full((W, K), -1)
    dpsi = np.abs(np.angle(np.exp(1j * (psi[:, None] - psi[None, :]))))
    last, prev = (0, 0) if feas[0].any() else (-1, -1)
    for i in range(1, W):
        if not feas[i].any():
            continue
        if prev < 0 or not np.isfinite(cost).any():
            cost, last, prev = np.where(feas[i], 0.0, np.inf), i, i
            continue
        dq = np.full((K, K), np.inf)
        for a in range(K):
            for b in range(K):
                if feas[prev, a] and feas[i, b]:
                    dq[a, b] = np.max(np.abs(Q[prev, a] - Q[i, b]))
        edge = dq + rot_weight * dpsi
        total = cost[:, None] + np.where(dq <= max_jump, edge, np.inf)
        if not np.isfinite(total).any():
            total = cost[:, None] + edge + 10.0
        bp = np.argmin(total, axis=0)
        cost = np.where(feas[i], total[bp, np.arange(K)], np.inf)
        back[i] = np.where(feas[i], bp, -1)
        last, prev = i, i
    choice = np.full(W, -1)
    if last < 0 or not np.isfinite(cost).any():
        return choice, np.inf
    k = int(np.argmin(cost))
    best = float(cost[k])
    layers = [i for i in range(last + 1) if feas[i].any()]
    for n in range(len(layers) - 1, -1, -1):
        i = layers[n]
        choice[i] = k
        if n > 0:
            kp = back[i, k]
            k = int(kp) if kp >= 0 else int(np.flatnonzero(feas[layers[n - 1]])[0])
    return choice, best


def test_ladder_dp_equals_the_plain_layer_by_layer_recursion():
    rng = np.random.default_rng(7)
    for it in range(60):
        W, K = int(rng.integers(0, 14)), int(rng.integers(1, 7))
        Q = np.cumsum(rng.normal(scale=0.08, size=(W, K, 6)), axis=0)
        Q[rng.random((W, K)) < rng.uniform(0, 0.6)] = np.nan  # infeasible rungs
        Q[rng.random(W) < 0.15] = np.nan  # unreachable layers (skipped)
        psi = np.linspace(0.0, 2 * np.pi, K, endpoint=False)
        start = rng.normal(scale=0.1, size=6) if it % 3 == 0 else None
        max_jump = float(rng.choice([0.02, 0.15, 10.0]))  # 0.02: mostly forced jumps
        got = ladder_dp(Q, psi, 0.02, max_jump, start)
        ref = _ladder_reference(Q, psi, 0.02, max_jump, start)
        assert np.array_equal(got[0], ref[0]), it
        assert got[1] == ref[1] or (np.isinf(got[1]) and np.isinf(ref[1])), it
        # Chosen rungs are feasible, and exactly the layers with a feasible rung get one.
        reach = np.any(np.all(np.isfinite(Q), axis=2), axis=1) if W else np.zeros(0, bool)
        if np.isfinite(got[1]):
            assert np.array_equal(got[0] >= 0, reach)


def test_slerp_and_slerp_batch_are_scipy_slerp():
    from scipy.spatial.transform import Slerp

    from facewash.planning.attitude import slerp_batch

    R0 = Rotation.random(50, random_state=11).as_matrix()
    R1 = Rotation.random(50, random_state=12).as_matrix()
    w = np.random.default_rng(13).uniform(-0.2, 1.2, 50)
    w[:3] = [0.0, 1.0, 0.5]
    ref = np.stack(
        [
            a
            if x <= 0
            else b
            if x >= 1
            else Slerp([0, 1], Rotation.from_matrix([a, b]))([x]).as_matrix()[0]
            for a, b, x in zip(R0, R1, w, strict=True)
        ]
    )
    one = np.stack([slerp(a, b, x) for a, b, x in zip(R0, R1, w, strict=True)])
    assert np.allclose(one, ref, atol=1e-14, rtol=0)
    assert np.array_equal(slerp_batch(R0, R1, w), one)  # row i == slerp(R0[i], R1[i], w[i])
    with pytest.raises(ValueError, match="slerp_batch"):
        slerp_batch(R0, R1[:3], w)
    with pytest.raises(ValueError, match="NaN"):  # as scipy's Slerp refuses a NaN time
        slerp(R0[0], R1[0], float("nan"))
    with pytest.raises(ValueError, match="NaN"):
        slerp_batch(R0[:2], R1[:2], np.array([0.5, np.nan]))


def test_timing_pass_equals_the_numpy_formulation():
    from facewash.planning import timing

    def largest_rate_np(d, c, p, amax, hi):
        def ok(x):
            tau = 1.0 / x if p is None else 0.5 * (p + 1.0 / x)
            return bool(np.all(np.abs(d * x - c) <= amax * tau * (1 + 1e-9) + 1e-15))

        if ok(hi):
            return hi
        pp, half = (0.0, 1.0) if p is None else (p, 0.5)
        cands = []
        for sgn in (1.0, -1.0):
            for a2, b1 in zip(sgn * d, -sgn * c - amax * half * pp, strict=True):
                c0 = -amax * half
                if abs(a2) < 1e-15:
                    if abs(b1) > 1e-15:
                        cands.append(-c0 / b1)
                    continue
                disc = b1 * b1 - 4 * a2 * c0
                if disc >= 0:
                    sq = np.sqrt(disc)
                    cands += [(-b1 - sq) / (2 * a2), (-b1 + sq) / (2 * a2)]
        for x in sorted((x for x in cands if 0 < x < hi), reverse=True):
            for y in (x * (1 - 1e-9), x * (1 - 1e-6)):
                if ok(y):
                    return y
        x = hi
        while x > 1e-9 and not ok(x):
            x *= 0.5
        return x

    rng = np.random.default_rng(5)
    D = np.cumsum(rng.normal(scale=2e-3, size=(300, 6)), axis=0) * rng.random((300, 1))
    D[40:45] = 0.0  # standing still for a while
    U = rng.uniform(5.0, 400.0, 300)
    u, c, p = np.zeros(300), np.zeros(6), None
    for i in range(300):
        u[i] = largest_rate_np(D[i], c, p, 2.5, U[i])
        c, p = D[i] * u[i], 1.0 / u[i]
    assert np.array_equal(timing._pass(D, U, 2.5), u)
    assert np.all(u <= U) and np.all(u > 0)


def test_unwrap_j6_keeps_j6_continuous_within_its_limits():
    from facewash.planning.joint_trajectory import unwrap_j6
    from facewash.robot.rm65 import Q_LOWER, Q_UPPER

    rng = np.random.default_rng(2)
    q6 = np.cumsum(rng.normal(scale=0.4, size=400))  # a J6 path over several turns
    Q = np.zeros((400, 6))
    Q[:, 5] = np.pi - np.mod(np.pi - q6, 2 * np.pi)  # principal values, as the IK gives them
    Q[rng.random(400) < 0.05] = np.nan
    out = unwrap_j6(Q)
    ok = np.isfinite(out[:, 5])
    assert np.array_equal(ok, np.isfinite(Q[:, 5]))
    assert np.allclose(np.mod(out[ok, 5] - Q[ok, 5] + 1e-9, 2 * np.pi), 1e-9, atol=1e-12)
    assert np.all((out[ok, 5] >= Q_LOWER[5]) & (out[ok, 5] <= Q_UPPER[5]))
    steps = np.abs(np.diff(out[ok, 5]))
    # A step above pi remains only where the unwrapped value would leave the +-360 deg range.
    big = np.flatnonzero(steps > np.pi + 1e-12)
    for j in big:
        a, b = out[ok, 5][j], out[ok, 5][j + 1]
        k = np.round((b - a) / (2 * np.pi))
        assert not (Q_LOWER[5] <= b - 2 * np.pi * k <= Q_UPPER[5])
    assert np.array_equal(Q[:, :5], out[:, :5], equal_nan=True)


def test_keepout_segment_distance_is_the_plain_point_to_segment_distance():
    from facewash.planning.waypoints import _seg_dist

    rng = np.random.default_rng(4)
    p = rng.normal(scale=0.03, size=(200, 3))
    a = rng.normal(scale=0.03, size=(9, 3))
    b = np.roll(a, -1, axis=0)
    b[3] = a[3]  # a degenerate (zero-length) edge
    d = _seg_dist(p, a, b)
    for i in range(0, 200, 7):
        for m in range(9):
            ab = b[m] - a[m]
            t = np.clip((p[i] - a[m]) @ ab / max(ab @ ab, 1e-18), 0.0, 1.0)
            assert d[i, m] == pytest.approx(np.linalg.norm(p[i] - a[m] - t * ab), abs=1e-15)


def test_batched_rungs_ik_and_bisection_equal_the_per_waypoint_loops():
    from facewash.planning.attitude import bisect_weights, slerp_batch
    from facewash.planning.joint_trajectory import ik_in_config_batch, rung_poses
    from facewash.robot.kinematics import config_flags_batch, ik_flange_batch
    from facewash.robot.rm65 import Q_LOWER, Q_UPPER
    from facewash.robot.transforms import invert

    W, K = 40, 24
    s = np.linspace(0, 1, W)[:, None]
    q_w = np.array([0.0, -0.6, 1.6, 0.0, 1.1, 0.0]) + [0.4, 0.2, 0.3, 0.5, 0.6, 0.5] * np.sin(
        2 * np.pi * s * [1, 2, 1.5, 1, 2.5, 1.2]
    )
    X_ET = PlanConfig().tool.X_ET()
    X_T = fk_flange_batch(q_w) @ X_ET
    R_ideal = X_T[:, :3, :3]
    R0 = np.einsum("wij,jk->wik", R_ideal, Rotation.from_rotvec([0.5, -0.4, 0.2]).as_matrix())
    p = X_T[:, :3, 3]
    psi = np.linspace(0, 2 * np.pi, K, endpoint=False)
    Rz = np.stack([rot_z(a) for a in psi])
    cfg = (1, 1, 1)
    lm, sm = 0.05, np.radians(3)

    def node_q(i, w):  # the per-waypoint formulation (one IK call per waypoint)
        Ri = slerp(R0[i], R_ideal[i], w) if w < 1.0 else R_ideal[i]
        X = np.broadcast_to(np.eye(4), (K, 4, 4)).copy()
        X[:, :3, :3] = np.einsum("ij,kjl->kil", Ri, Rz)
        X[:, :3, 3] = p[i]
        Q = ik_flange_batch(X @ invert(X_ET), cfg, Q_LOWER + lm, Q_UPPER - lm)
        ok = np.all(np.isfinite(Q), axis=1)
        Q[ok & np.any(config_flags_batch(np.where(ok[:, None], Q, 0.0)) != cfg, axis=1)] = np.nan
        Q[(np.abs(Q[:, 4]) < sm) | (np.abs(Q[:, 2]) < sm)] = np.nan
        return Q

    def node_q_batch(idx, w):
        Rw = slerp_batch(R0[idx], R_ideal[idx], w)
        return ik_in_config_batch(rung_poses(Rw, Rz, p[idx]), X_ET, cfg, None, lm, sm)

    for w in (1.0, 0.0, 0.37):
        loop = np.stack([node_q(i, w) for i in range(W)])
        assert np.array_equal(node_q_batch(np.arange(W), np.full(W, w)), loop, equal_nan=True)
    feas_w = np.isfinite(loop[:, :, 0]).any(axis=1)
    assert 0 < feas_w.sum() < W  # some waypoints reachable at this attitude, some not

    def feasible(idx, w):
        return np.isfinite(node_q_batch(idx, w)[:, :, 0]).any(axis=1)

    got = bisect_weights(feasible, W, 0.01)
    ref = [
        bisect_weight(lambda w, i=i: bool(np.isfinite(node_q(i, w)[:, 0]).any())) for i in range(W)
    ]
    assert np.array_equal(got, np.array([np.nan if r is None else r for r in ref]), equal_nan=True)
    assert len(set(np.round(got[np.isfinite(got)], 6))) > 1  # the bisection actually ran


def test_attitude_cross_product_is_numpys():
    from facewash.planning.attitude import _cross

    rng = np.random.default_rng(17)
    for _ in range(200):
        a, b, B = rng.normal(size=3), rng.normal(size=3), rng.normal(size=(5, 3))
        assert np.array_equal(_cross(a, b), np.cross(a, b))
        assert np.array_equal(_cross(a, B), np.cross(a, B))


def test_timing_sweep_equals_the_sequential_scan_however_it_is_split(monkeypatch):
    """The fixed-point sweep of _passes (array rounds, then a python tail) gives the rates of
    the plain sequential scan with _largest_rate, bit for bit: all-array, all-python and the
    default split; two sequences laid end to end are the two passes on their own."""
    from facewash.planning import timing

    def scan(D, U, amax):
        u, x_prev = np.zeros(len(U)), None
        for i in range(len(U)):
            if x_prev is None:
                c, p = [0.0] * 6, None
            else:
                c, p = [dj * x_prev for dj in D[i - 1].tolist()], 1.0 / x_prev
            u[i] = x_prev = timing._largest_rate(D[i].tolist(), c, p, amax, float(U[i]))
        return u

    rng = np.random.default_rng(11)
    n = 1500
    D = np.cumsum(rng.normal(scale=2e-3, size=(n, 6)), axis=0) * rng.random((n, 1))
    D[100:110] = 0.0  # standing still
    D[200:205, 2] = 0.0  # one joint still (its bounds are linear in the rate)
    U = rng.uniform(5.0, 400.0, n)
    U[300:340] = 2000.0  # a fast stretch: long acceleration-limited ramps
    ref_f, ref_b = scan(D, U, 2.5), scan(-D[::-1], U[::-1], 2.5)
    start = np.zeros(2 * n, bool)
    start[n] = True
    for below in (0, 10**9, timing._SCALAR_BELOW):
        monkeypatch.setattr(timing, "_SCALAR_BELOW", below)
        assert np.array_equal(timing._pass(D, U, 2.5), ref_f)
        both = timing._passes(np.vstack([D, -D[::-1]]), np.concatenate([U, U[::-1]]), start, 2.5)
        assert np.array_equal(both[:n], ref_f) and np.array_equal(both[n:], ref_b)
    assert np.sum(ref_f < U) > 100  # the case is acceleration-limited in many places


def test_timing_rates_batch_equals_largest_rate_row_by_row():
    """_rates_batch on hand-made rows: from rest, at the limit already, still joints, a
    reversal, tiny and large steps - each row what _largest_rate gives."""
    from facewash.planning import timing

    rng = np.random.default_rng(3)
    B = 400
    D = rng.normal(scale=3e-3, size=(B, 6)) * rng.choice([1e-4, 1.0, 30.0], size=(B, 1))
    Dp = D * rng.uniform(-1.5, 2.5, size=(B, 6))
    D[:20] = 0.0  # no motion: feasible at the limit
    D[20:60, rng.integers(0, 6, 40)] = 0.0  # a still joint
    Dp[60:100] = -D[60:100]  # a reversal
    xp = rng.uniform(1.0, 500.0, B)
    hi = rng.uniform(1.0, 800.0, B)
    rest = rng.random(B) < 0.2
    # Two joints whose bounds (from rest: x <= sqrt(amax / |d|)) lie 1e-7 apart: the larger
    # root fails at its first shrink (1 - 1e-9) and passes at its second (1 - 1e-6).
    D[100:110] = 0.0
    D[100:110, 0] = 1e-3 * rng.uniform(1.0, 2.0, 10)
    D[100:110, 1] = D[100:110, 0] * (1 + 2e-7)
    rest[100:110], hi[100:110] = True, 1e3
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        got = timing._rates_batch(D, Dp, xp, rest, hi, 2.5)
    for i in range(B):
        if rest[i]:
            c, p = [0.0] * 6, None
        else:
            c, p = [dj * float(xp[i]) for dj in Dp[i].tolist()], 1.0 / float(xp[i])
        want = timing._largest_rate(D[i].tolist(), c, p, 2.5, float(hi[i]))
        assert got[i] == want, i
    assert 0 < np.sum(got < hi) < B  # both kinds of rows occur
    x1 = np.sqrt(2.5 * (1 + 1e-9) / D[100:110, 0])  # the first joint's bound
    assert np.allclose(got[100:110], x1 * (1 - 1e-6), rtol=1e-8)  # its second shrink


def test_two_knot_position_spline_is_scipys_clamped_cubic():
    """fit_spline's single-segment position spline (built from coefficients) is
    CubicSpline(bc_type='clamped') to the bit: coefficients, values and derivatives, also
    outside the knots and for a segment that does not move."""
    from scipy.interpolate import CubicSpline

    from facewash.planning.interpolation import _clamped_cubic_2

    rng = np.random.default_rng(8)
    for k in range(300):
        s = np.sort(rng.uniform(0.0, 0.05, 2))
        s[0] = 0.0 if k % 2 else s[0]
        p = rng.normal(scale=0.3, size=(2, 3))
        if k % 10 == 0:
            p[1] = p[0]
        ref, got = CubicSpline(s, p, bc_type="clamped"), _clamped_cubic_2(s, p)
        assert isinstance(got, CubicSpline)
        assert np.array_equal(got.c, ref.c) and np.array_equal(got.x, ref.x)
        q = np.linspace(s[0] - 0.01, s[1] + 0.01, 41)
        for nu in (0, 1, 2):
            assert np.array_equal(got(q, nu), ref(q, nu))
    assert np.allclose(got([s[0], s[1]], 1), 0.0)  # zero slope at both ends


def test_waypoint_bounds_give_the_plain_all_pairs_answers():
    """The bounded keep-out distance / clear mask, the box-pruned nearest test, the batched
    cloud projector and the packed voxel thinning equal the plain computations: every
    polygon's edges for every point, tree.query on every point, np.median per sample,
    np.unique on rows. Edge cases: points inside a polygon and off its plane, far points, NaN
    points, a two-vertex polygon, a polygon with a NaN vertex."""
    from matplotlib.path import Path as MplPath
    from scipy.spatial import cKDTree

    from facewash.planning import waypoints as wp

    rng = np.random.default_rng(21)
    a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    eye = np.column_stack([0.015 * np.cos(a), 0.01 * np.sin(a), 0.002 * np.sin(2 * a)])
    mouth = eye * 1.5 + [0.0, -0.05, 0.004]
    mouth[3] = np.nan  # a vertex lost
    polys = [
        eye + [0.03, 0.0, 0.0],
        eye - [0.03, 0.0, 0.0],
        mouth,
        np.array([[0, 0.03, 0], [0.01, 0.03, 0]]),
    ]
    p = rng.uniform([-0.08, -0.09, -0.03], [0.08, 0.06, 0.03], (4000, 3))
    p[:50] = polys[0][0] * 0.3 + [0.021, 0.0, 0.0]  # inside the first eye, in and off its plane
    p[:50, 2] = np.linspace(-0.03, 0.03, 50)
    p[60:65] = np.nan

    def plain(p):
        out = np.full(len(p), np.inf)
        for poly in polys:
            V = poly[np.all(np.isfinite(poly), axis=1)]
            d = wp._seg_dist(p, V, np.roll(V, -1, axis=0)).min(axis=1)
            if len(V) >= 3:
                fr = wp.region_frame(V)
                uvh = fr.to_uvh(p)
                inside = MplPath(fr.to_uvh(V)[:, :2]).contains_points(uvh[:, :2])
                d = np.where(inside & (np.abs(uvh[:, 2]) < 0.025), 0.0, d)
            out = np.minimum(out, d)
        return out

    ref = plain(p)
    assert np.array_equal(wp.keepout_distance(p, polys), ref, equal_nan=True)
    assert np.sum(ref == 0) > 10 and np.sum(np.isnan(ref)) == 5
    for need in (0.0, 0.008, 0.028, 0.1):
        assert np.array_equal(wp._keepout_clear(p, polys, need), ref >= need)
    # nearest-point test with the box prune
    tree = cKDTree(rng.uniform(-0.02, 0.02, (500, 3)))
    for r in (0.001, 0.01, 0.05):
        d, _ = tree.query(np.nan_to_num(p, nan=1.0))
        assert np.array_equal(wp._within(tree, p, r), (d <= r) & np.all(np.isfinite(p), axis=1))
    # the projector's medians (odd and even counts, an outer layer and a far one)
    cloud = np.column_stack([rng.uniform(-0.02, 0.02, (3000, 2)), rng.normal(0, 0.002, 3000)])
    cloud[::7, 2] -= 0.02  # a far side below
    fr = wp.RegionFrame(c=np.zeros(3), E=np.eye(3))
    proj = wp._CloudProjector(cloud, fr, (np.full(2, -0.03), np.full(2, 0.03)), 0.002)
    uv = rng.uniform(-0.025, 0.025, (300, 2))
    h, on = proj(uv)
    want = np.full(len(uv), np.nan)
    for i, nb in enumerate(proj.tree.query_ball_point(uv, proj.radius)):
        if len(nb) >= 3:
            hh = proj.uvh[nb, 2]
            want[i] = np.median(hh[hh >= hh.max() - 0.004])
    assert np.array_equal(h, want, equal_nan=True) and np.array_equal(on, np.isfinite(want))
    assert 0 < on.sum() < len(uv)
    # voxel thinning
    key = np.floor(rng.normal(0, 0.01, (5000, 3)) / 0.002).astype(np.int64)
    first = np.sort(np.unique(key, axis=0, return_index=True)[1])
    assert np.array_equal(wp._first_of_each_voxel(key), first)
    key[0] = [-(2**40), 0, 2**40]  # a span too wide to pack: the row sort
    first = np.sort(np.unique(key, axis=0, return_index=True)[1])
    assert np.array_equal(wp._first_of_each_voxel(key), first)
