"""Closed-form RM65-6F kinematics against the vendor data, the vendor URDF and itself."""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from facewash.robot import kinematics as K
from facewash.robot.rm65 import D6, Q_LOWER, Q_UPPER
from facewash.robot.tool import ToolConfig
from facewash.robot.transforms import from_rpy_zyx, make_pose, quat_wxyz, rpy_zyx

# The vendor URDF, verbatim (tests/data/PROVENANCE.md), so the test needs no outside files.
URDF_6F = Path(__file__).parent / "data" / "RM65-6F.urdf"
if not URDF_6F.exists():  # a packaged copy, if the shared reference is not mounted
    URDF_6F = Path(__file__).resolve().parents[1] / "facewash" / "models" / "RM65-6F.urdf"


def _rot_err(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between R1 and R2 (..., 3, 3), accurate also for tiny angles."""
    D = np.swapaxes(R1, -1, -2) @ R2
    v = np.stack(
        [D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]]
    )
    s = 0.5 * np.linalg.norm(v, axis=0)
    c = 0.5 * (np.trace(D, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def _random_q(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(Q_LOWER, Q_UPPER, size=(n, 6))


# ------------------------------------------------------------------ FK vs vendor data


# shared/reference/realman_rm65.md section 1.7, RM65-6F rows: q (deg), p (m), rpy (rad).
VECTORS_6F = [
    ([0, 0, 0, 0, 0, 0], [0.0, 0.0, 0.879], [0.0, 0.0, math.pi]),
    ([10, 20, -30, 40, 50, 60], [-0.114778, -0.106489, 0.814645], [0.6189, 0.4457, -1.1279]),
    ([-45, 30, 60, 10, 45, -20], [-0.340229, 0.310275, 0.342080], [-3.0343, 0.7949, -0.4637]),
]


@pytest.mark.parametrize("q_deg, p_ref, rpy_ref", VECTORS_6F)
def test_fk_matches_reference_vectors(q_deg, p_ref, rpy_ref):
    X = K.fk_flange(np.deg2rad(q_deg))
    np.testing.assert_allclose(X[:3, 3], p_ref, atol=1e-6)
    rpy = rpy_zyx(X[:3, :3])
    d = np.angle(np.exp(1j * (rpy - np.asarray(rpy_ref))))  # wrap (yaw = +-pi at q = 0)
    assert np.all(np.abs(d) < 1e-4), (rpy, rpy_ref)
    assert _rot_err(X[:3, :3], from_rpy_zyx(rpy_ref)) < 2e-4
    np.testing.assert_array_equal(X[3], [0, 0, 0, 1])


def test_fk_matches_real_controller_sample():
    # UDP push example of a 6-axis-force arm: joints in 0.001 deg, position in um,
    # quaternion (w, x, y, z) in 1e-6.
    q = np.deg2rad(np.array([13434, -69764, 2926, -4742, -45721, -223]) * 1e-3)
    p_ref = np.array([578568, 127709, 345856]) * 1e-6
    quat_ref = np.array([-23405, 824245, 106348, 555663]) * 1e-6
    X = K.fk_flange(q)
    assert np.abs(X[:3, 3] - p_ref).max() < 10e-6
    quat = quat_wxyz(X[:3, :3])
    assert min(np.abs(quat - quat_ref).max(), np.abs(quat + quat_ref).max()) < 5e-5


def _urdf_chain(snap: bool) -> list[np.ndarray]:
    """Fixed origin transforms of joint_1..joint_6 of the vendor URDF (all axes are +z)."""
    root = ET.parse(URDF_6F).getroot()
    joints = {j.get("name"): j for j in root.iter("joint")}
    out = []
    for i in range(1, 7):
        j = joints[f"joint_{i}"]
        assert j.find("axis").get("xyz").split() == ["0", "0", "1"]
        o = j.find("origin")
        xyz = np.array([float(v) for v in o.get("xyz").split()])
        rpy = np.array([float(v) for v in o.get("rpy").split()])
        if snap:
            # The exporter writes pi/2 as 1.5708: snap near-multiples of pi/2 to the exact value.
            k = np.round(rpy / (np.pi / 2))
            near = np.abs(rpy - k * np.pi / 2) < 1e-4
            rpy = np.where(near, k * np.pi / 2, rpy)
        out.append(make_pose(from_rpy_zyx(rpy), xyz))  # URDF rpy: R = Rz(y) Ry(p) Rx(r)
    return out


def _fk_urdf(chain: list[np.ndarray], q: np.ndarray) -> np.ndarray:
    X = np.eye(4)
    for X_origin, qi in zip(chain, q, strict=True):
        c, s = math.cos(qi), math.sin(qi)
        Rz = make_pose(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
        X = X @ X_origin @ Rz
    return X


def test_fk_matches_vendor_urdf():
    rng = np.random.default_rng(7)
    exact, rounded = _urdf_chain(snap=True), _urdf_chain(snap=False)
    Q = _random_q(rng, 50)
    Xb = K.fk_flange_batch(Q)
    for q, X_batch in zip(Q, Xb, strict=True):
        X = K.fk_flange(q)
        np.testing.assert_allclose(X, _fk_urdf(exact, q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(X_batch, X, rtol=0, atol=1e-12)
        # The file as written (1.5708) is within a few um / 1e-5 rad of the exact model.
        X_r = _fk_urdf(rounded, q)
        assert np.abs(X_r[:3, 3] - X[:3, 3]).max() < 1e-5
        assert _rot_err(X_r[:3, :3], X[:3, :3]) < 2e-5


def test_wrist_centre_and_fk_tool():
    rng = np.random.default_rng(3)
    X_ET = ToolConfig().X_ET() @ make_pose(from_rpy_zyx([0.1, -0.2, 0.3]), [0.01, 0.0, 0.0])
    for q in _random_q(rng, 20):
        X = K.fk_flange(q)
        np.testing.assert_allclose(K.wrist_centre(q), X[:3, 3] - D6 * X[:3, 2], atol=1e-14)
        np.testing.assert_allclose(K.fk_tool(q, X_ET), X @ X_ET, atol=1e-14)


# ------------------------------------------------------------------ IK


def test_ik_round_trip_random():
    rng = np.random.default_rng(2026)
    Q = _random_q(rng, 2000)
    X_targets = K.fk_flange_batch(Q)
    all_q, owner = [], []
    for n, (q, X) in enumerate(zip(Q, X_targets, strict=True)):
        sols = K.ik_flange(X)
        assert sols, f"no IK solution for reachable q={q}"
        S = np.array([s.q for s in sols])
        # The original joint vector is among the solutions (all J6 turns are returned).
        assert np.abs(S - q).max(axis=1).min() < 1e-8
        # Within limits, distinct, correctly labelled.
        assert np.all(S >= Q_LOWER) and np.all(S <= Q_UPPER)
        for i, j in itertools.combinations(range(len(S)), 2):
            assert np.abs(S[i] - S[j]).max() > 1e-6
        for s in sols:
            assert s.config == K.config_flags(s.q) == (s.shoulder, s.elbow, s.wrist)
            assert -math.pi < s.q[5] - 2 * math.pi * s.turn6 <= math.pi
        # At most 8 arm/wrist branches, each with its J6 turns.
        assert len({s.config for s in sols}) <= 8
        all_q.append(S)
        owner += [n] * len(S)
    all_q = np.concatenate(all_q)
    X_sol = K.fk_flange_batch(all_q)
    X_ref = X_targets[np.array(owner)]
    assert np.abs(X_sol[:, :3, 3] - X_ref[:, :3, 3]).max() < 1e-9
    assert _rot_err(X_sol[:, :3, :3], X_ref[:, :3, :3]).max() < 1e-9


def test_ik_finds_all_eight_branches_of_a_dexterous_pose():
    # Flags of the 8 branches: every combination must be found and must map back to the pose.
    q = np.array([0.3, -0.5, 0.9, 0.4, 0.7, -0.2])
    X = K.fk_flange(q)
    wide = np.full(6, 10.0)
    sols = K.ik_flange(X, q_lower=-wide, q_upper=wide)
    assert {s.config for s in sols} == set(itertools.product((1, -1), repeat=3))
    for s in sols:
        assert np.abs(K.fk_flange(s.q) - X).max() < 1e-12


def test_ik_j6_turns():
    q = np.array([0.2, 0.3, 0.8, -0.4, 0.6, 0.0])
    sols = [s for s in K.ik_flange(K.fk_flange(q)) if s.config == K.config_flags(q)]
    np.testing.assert_allclose(sorted(s.q[5] for s in sols), [-2 * math.pi, 0.0, 2 * math.pi])
    assert sorted(s.turn6 for s in sols) == [-1, 0, 1]
    q[5] = 5.0  # principal value 5 - 2 pi; only that and +1 turn fit in +-2 pi
    sols = [s for s in K.ik_flange(K.fk_flange(q)) if s.config == K.config_flags(q)]
    np.testing.assert_allclose(sorted(s.q[5] for s in sols), [5.0 - 2 * math.pi, 5.0])
    assert sorted(s.turn6 for s in sols) == [0, 1]


def test_ik_respects_limits():
    q = np.array([0.2, 0.3, 0.8, -0.4, 0.6, 0.1])
    X = K.fk_flange(q)
    lo, hi = Q_LOWER.copy(), Q_UPPER.copy()
    lo[2] = 0.0  # only elbow-positive solutions remain
    sols = K.ik_flange(X, q_lower=lo, q_upper=hi)
    assert sols and all(s.q[2] >= 0.0 and s.elbow == 1 for s in sols)
    assert any(np.abs(s.q - q).max() < 1e-9 for s in sols)
    with pytest.raises(ValueError, match="q_lower"):
        K.ik_flange(X, q_lower=hi, q_upper=lo)


def test_ik_wrist_singularity():
    q = np.array([0.3, 0.4, 0.8, 0.7, 0.0, -0.2])
    X = K.fk_flange(q)
    sols = K.ik_flange(X)
    assert sols
    for s in sols:
        assert np.abs(K.fk_flange(s.q) - X).max() < 1e-9
    same_arm = [s for s in sols if np.abs(s.q[:3] - q[:3]).max() < 1e-9]
    assert same_arm and all(s.q[4] == 0.0 and s.wrist == 1 for s in same_arm)
    assert all(s.q[3] == 0.0 for s in same_arm)  # no seed: q4 = 0
    np.testing.assert_allclose(min(abs(s.q[5] - (q[3] + q[5])) for s in same_arm), 0.0, atol=1e-12)
    # With a seed, q4 + q6 is split as the seed has it.
    best = K.closest_to_seed(K.ik_flange(X, q_seed=q), q)
    np.testing.assert_allclose(best.q, q, atol=1e-12)
    seed = q + np.array([0, 0, 0, 0.1, 0.05, 0.3])
    best = K.ik_flange(X, q_seed=seed)[0]  # seeded results come nearest first
    np.testing.assert_allclose(best.q[3] - seed[3], best.q[5] - seed[5], atol=1e-12)
    assert np.abs(K.fk_flange(best.q) - X).max() < 1e-9


def test_ik_shoulder_singularity():
    q3 = math.radians(-105.7)
    q2 = math.atan2(-0.210 * math.sin(q3), 0.256 + 0.210 * math.cos(q3))  # rho = 0
    q = np.array([0.7, q2, q3, 0.2, -0.5, 0.4])
    X = K.fk_flange(q)
    assert np.hypot(*K.wrist_centre(q)[:2]) < 1e-12
    sols = K.ik_flange(X)
    assert sols and all(s.q[0] == 0.0 and s.shoulder == 1 for s in sols)
    for s in sols:
        assert np.abs(K.fk_flange(s.q) - X).max() < 1e-9
    seeded = K.ik_flange(X, q_seed=q)
    assert all(s.q[0] == q[0] for s in seeded)
    np.testing.assert_allclose(K.closest_to_seed(seeded, q).q, q, atol=1e-9)


def test_ik_unreachable_returns_empty():
    R = from_rpy_zyx([0.0, math.pi, 0.0])
    assert K.ik_flange(make_pose(R, [1.0, 0.0, 0.3])) == []  # beyond the reach sphere
    # Flange pointing down with the wrist centre at the shoulder (J2 axis).
    assert K.ik_flange(make_pose(R, [0.0, 0.0, 0.2405 - 0.1725])) == []
    # Stretched elbow (q3 = 0): one elbow branch, q3 = 0 exactly, labelled +1.
    q = np.array([0.1, 0.4, 0.0, 0.3, 0.5, 0.2])
    X = K.fk_flange(q)
    sols = K.ik_flange(X)
    assert any(np.abs(s.q - q).max() < 1e-9 for s in sols)
    assert all(s.q[2] == 0.0 and s.elbow == 1 for s in sols)
    for s in sols:
        assert np.abs(K.fk_flange(s.q) - X).max() < 1e-9


@pytest.mark.parametrize(
    "bad",
    [
        np.eye(3),
        np.diag([2.0, 1.0, 1.0, 1.0]),
        np.diag([1.0, 1.0, -1.0, 1.0]),
        make_pose(p=[np.nan, 0.0, 0.0]),
        np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], dtype=float),
    ],
)
def test_ik_malformed_pose_raises(bad):
    with pytest.raises(ValueError, match="X_BE"):
        K.ik_flange(bad)
    with pytest.raises(ValueError, match="X_BT"):
        K.ik_tool(bad, ToolConfig().X_ET())


def test_ik_tool_round_trip():
    rng = np.random.default_rng(11)
    X_ET = ToolConfig().X_ET() @ make_pose(from_rpy_zyx([0.0, 0.3, 0.0]))
    for q in _random_q(rng, 30):
        X_BT = K.fk_tool(q, X_ET)
        sols = K.ik_tool(X_BT, X_ET, q_seed=q)
        np.testing.assert_allclose(sols[0].q, q, atol=1e-8)  # nearest-first with a seed
        for s in sols:
            assert np.abs(K.fk_tool(s.q, X_ET) - X_BT).max() < 1e-9


def test_closest_to_seed():
    rng = np.random.default_rng(5)
    for q in _random_q(rng, 30):
        sols = K.ik_flange(K.fk_flange(q))
        assert np.abs(K.closest_to_seed(sols, q).q - q).max() < 1e-8
        for cfg in {s.config for s in sols}:
            pick = K.closest_to_seed(sols, q, config=cfg)
            cands = [s for s in sols if s.config == cfg]
            assert pick.config == cfg
            assert np.sum((pick.q - q) ** 2) == min(np.sum((s.q - q) ** 2) for s in cands)
        w = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        pick = K.closest_to_seed(sols, q + 0.1, weights=w)
        assert abs(pick.q[5] - q[5] - 0.1) == min(abs(s.q[5] - q[5] - 0.1) for s in sols)
    missing = [c for c in itertools.product((1, -1), repeat=3) if c not in {s.config for s in sols}]
    if missing:
        assert K.closest_to_seed(sols, q, config=missing[0]) is None
    assert K.closest_to_seed([], q) is None


def test_ik_flange_batch_matches_scalar():
    rng = np.random.default_rng(9)
    Q = _random_q(rng, 400)
    X = K.fk_flange_batch(Q)
    flags = K.config_flags_batch(Q)
    for n in range(5):
        assert tuple(flags[n]) == K.config_flags(Q[n])
    # A perturbed seed: with the seed exactly at Q, the wrist flip (q6 + pi) of another
    # configuration is equidistant from two J6 turns and either pick would be right.
    seed = Q + rng.normal(scale=0.01, size=Q.shape)
    for cfg in itertools.product((1, -1), repeat=3):
        Qb = K.ik_flange_batch(X, cfg, q_seed=seed)
        mine = np.all(flags == cfg, axis=1)
        np.testing.assert_allclose(Qb[mine], Q[mine], atol=1e-8)  # own config: the seed itself
        for n in np.flatnonzero(~mine)[:20]:
            ref = K.closest_to_seed(K.ik_flange(X[n]), seed[n], config=cfg)
            if ref is None:
                assert np.all(np.isnan(Qb[n]))
            else:
                np.testing.assert_allclose(Qb[n], ref.q, atol=1e-8)
        ok = ~np.isnan(Qb[:, 0])
        assert np.abs(K.fk_flange_batch(Qb[ok]) - X[ok]).max() < 1e-9


def test_ik_closest_matches_closest_to_seed():
    rng = np.random.default_rng(13)
    Q = _random_q(rng, 300)
    X = K.fk_flange_batch(Q)
    seeds = np.clip(Q + rng.normal(scale=0.5, size=Q.shape), Q_LOWER, Q_UPPER)
    configs = [None, *itertools.product((1, -1), repeat=3)]
    n_found = 0
    for n in range(len(Q)):
        cfg = configs[n % len(configs)]
        w = None if n % 2 else rng.uniform(0.1, 2.0, 6)
        ref = K.closest_to_seed(K.ik_flange(X[n], q_seed=seeds[n]), seeds[n], cfg, w)
        got = K.ik_closest(X[n], seeds[n], cfg, w)
        if ref is None:
            assert got is None
            continue
        n_found += 1
        np.testing.assert_allclose(got.q, ref.q, atol=1e-12)
        assert (got.config, got.turn6) == (ref.config, ref.turn6)
    assert n_found > 150
    assert K.ik_closest(make_pose(p=[1.0, 0.0, 0.3]), Q[0]) is None


def test_ik_flange_batch_singular_and_unreachable():
    q_wrist = np.array([0.3, 0.4, 0.8, 0.7, 0.0, -0.2])  # q5 = 0
    q3 = math.radians(-105.7)
    q2 = math.atan2(-0.210 * math.sin(q3), 0.256 + 0.210 * math.cos(q3))
    q_shoulder = np.array([0.7, q2, q3, 0.2, -0.5, 0.4])  # wrist centre on the J1 axis
    X = np.stack([K.fk_flange(q_wrist), K.fk_flange(q_shoulder), make_pose(p=[1.0, 0, 0.3])])
    seed = np.stack([q_wrist + [0, 0, 0, 0.1, 0, 0.3], q_shoulder, q_shoulder])
    Qb = K.ik_flange_batch(X, K.config_flags(q_wrist), q_seed=seed)
    np.testing.assert_allclose(Qb[0], K.ik_flange(X[0], q_seed=seed[0])[0].q, atol=1e-12)
    assert np.abs(K.fk_flange(Qb[0]) - X[0]).max() < 1e-9
    Qs = K.ik_flange_batch(X[1:2], K.config_flags(q_shoulder), q_seed=q_shoulder)
    np.testing.assert_allclose(Qs[0], q_shoulder, atol=1e-9)
    assert np.all(np.isnan(Qb[2]))
    with pytest.raises(ValueError, match="q_seed"):
        K.ik_flange_batch(X, (1, 1, 1), q_seed=np.zeros(5))
    with pytest.raises(ValueError, match="X_BE"):
        K.ik_flange_batch(np.eye(4), (1, 1, 1))


def test_bad_seed_and_weights_raise():
    X = K.fk_flange(np.full(6, 0.3))
    bad_seed = np.array([0.0, np.nan, 0, 0, 0, 0])
    for call in (
        lambda: K.ik_flange(X, q_seed=bad_seed),
        lambda: K.ik_closest(X, bad_seed),
        lambda: K.ik_closest(X, np.zeros(5)),
        lambda: K.closest_to_seed(K.ik_flange(X), bad_seed),
        lambda: K.ik_flange_batch(X[None], (1, 1, 1), q_seed=bad_seed),
    ):
        with pytest.raises(ValueError, match="q_seed"):
            call()
    with pytest.raises(ValueError, match="weights"):
        K.ik_closest(X, np.zeros(6), weights=-np.ones(6))


@pytest.mark.parametrize("which", ["q5", "q3", "rho"])
def test_ik_accurate_near_singularities(which):
    """Poses within 1e-13..1e-4 of each singularity, on both sides of the IK's singular
    thresholds: every solution reaches the pose and is labelled by its own flags."""
    rng = np.random.default_rng(17)
    for eps in (1e-4, 1e-7, 1e-9, 1e-10, 3e-11, 1e-13, 0.0):
        for _ in range(8):
            q = rng.uniform(-1.5, 1.5, 6)
            sign = rng.choice([-1.0, 1.0])
            if which == "q5":
                q[4] = sign * eps
            elif which == "q3":
                q[2] = sign * eps
            else:  # wrist centre eps from the J1 axis: rho = 0 solved for q2, then nudged
                q[2] = rng.uniform(-2.3, -0.3)
                q[1] = math.atan2(-0.210 * math.sin(q[2]), 0.256 + 0.210 * math.cos(q[2]))
                h = 0.256 * math.cos(q[1]) + 0.210 * math.cos(q[1] + q[2])
                q[1] -= sign * eps / h
            X = K.fk_flange(q)
            sols = K.ik_flange(X, q_seed=q)
            assert sols, (which, eps, q)
            for s in sols:
                Xs = K.fk_flange(s.q)
                assert np.abs(Xs[:3, 3] - X[:3, 3]).max() < 1e-9, (which, eps, q)
                assert _rot_err(Xs[:3, :3], X[:3, :3]) < 1e-9, (which, eps, q)
                assert s.config == K.config_flags(s.q)
            # The seed's own solution is found (up to the ill-conditioned q4/q6 split).
            d = np.abs(sols[0].q - q)
            assert d[[0, 1, 2, 4]].max() < 1e-6
            assert abs((sols[0].q[3] + sols[0].q[5]) - (q[3] + q[5])) < 1e-6


def test_ik_flange_batch_rows_do_not_depend_on_the_batch_or_the_memory_layout():
    # The planner batches poses freely (one call per waypoint or per region): each row must
    # come out the same, to the last bit, however the poses are grouped or laid out.
    rng = np.random.default_rng(21)
    Q = rng.uniform(K.Q_LOWER * 0.6, K.Q_UPPER * 0.6, size=(96, 6))
    X = K.fk_flange_batch(Q)
    cfg = (1, 1, 1)
    whole = K.ik_flange_batch(X, cfg)
    parts = np.concatenate([K.ik_flange_batch(X[i : i + 24], cfg) for i in range(0, 96, 24)])
    assert np.array_equal(whole, parts, equal_nan=True)
    # A strided view of a larger buffer (as slices of the rung arrays are).
    big = np.zeros((96, 2, 4, 4))
    big[:, 1] = X
    assert np.array_equal(K.ik_flange_batch(big[:, 1], cfg), whole, equal_nan=True)
    # Repeated calls, with unrelated allocations in between, give the same bits.
    for n in range(20):
        _junk = [np.empty(int(m)) for m in rng.integers(1, 600, n)]  # shuffle the heap
        assert np.array_equal(K.ik_flange_batch(X, cfg), whole, equal_nan=True)
    assert np.sum(np.isfinite(whole[:, 0])) > 10  # some rows are solved in this configuration
