"""Head clearance queries and the Drake IK fallback on the real cell plant."""

from __future__ import annotations

import numpy as np
import pytest

from facewash.models.cell import build_cell
from facewash.models.cell_config import CellConfig, head_pose
from facewash.robot import kinematics
from facewash.robot.collision import MOVING_ROLES, CellClearanceChecker, CollisionQueryError
from facewash.robot.drake_ik import DrakeIk, rotation_error, solve_ik_drake
from facewash.robot.rm65 import Q_LOWER, Q_UPPER
from facewash.robot.transforms import make_pose

# Default head: centre (0.52, 0, 0.37), facing -x_B; the face front (z_H semi-axis 0.10) is the
# plane x = 0.42 at the nose axis.
FACE_X = 0.52 - CellConfig().head_ellipsoid[2]
# Tool z along +x_B (into the face), x_T = -y_B... any right-handed frame with z = +x_B.
R_INTO_FACE = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.fixture(scope="module")
def checker():
    return CellClearanceChecker(CellConfig(), clearance=0.010, max_distance=0.3)


def _q_for_tcp(X_BT: np.ndarray, config: CellConfig, seed=None) -> np.ndarray:
    sols = kinematics.ik_tool(X_BT, config.tool.X_ET(), q_seed=seed)
    assert sols, "test target must be reachable"
    return sols[0].q


def test_clear_pose_arm_up(checker):
    """q = 0: the upper arm (vertical capsule r = 50 mm) is the closest, 0.42 - 0.05 m away."""
    d = checker.distances(np.zeros(6))
    assert set(d) == set(MOVING_ROLES)
    assert all(v == np.inf for v in d.values())  # all beyond max_distance = 0.3 m
    assert checker.min_clearance(np.zeros(6)) == (np.inf, "")
    assert not checker.in_collision(np.zeros(6))
    far = CellClearanceChecker(checker.config, max_distance=1.0)
    dmin, role = far.min_clearance(np.zeros(6))
    assert dmin == pytest.approx(FACE_X - 0.05, abs=1e-6)
    assert role == "link_2"


def test_exact_distance_to_an_ellipsoid_beside_the_forearm():
    """At q = 0 the forearm is a vertical capsule r = 45 mm on the base axis. A head whose
    front (c = 0.10 m) faces it from x = 0.30 m is 0.30 - 0.10 - 0.045 = 0.155 m away."""
    chk = CellClearanceChecker(CellConfig(X_BH=head_pose(0.30, 0.0, 0.60)), max_distance=0.3)
    d = chk.distances(np.zeros(6))
    assert d["link_3"] == pytest.approx(0.155, abs=1e-6)
    dmin, role = chk.min_clearance(np.zeros(6))
    assert dmin == pytest.approx(0.155, abs=1e-6)
    assert role in ("link_3", "link_4", "link_5")


def test_head_on_the_forearm_is_a_collision():
    chk = CellClearanceChecker(CellConfig(X_BH=head_pose(0.0, 0.0, 0.60)))
    d = chk.distances(np.zeros(6))
    assert d["link_3"] < -0.05
    assert chk.in_collision(np.zeros(6))
    assert chk.check_path(np.zeros((3, 6)))[0] < -0.05


def test_tcp_inside_the_head_drives_wrist_and_device_into_it(checker):
    """TCP 6 cm past the head centre: housing, link_6 and link_5 are inside the head."""
    cfg = checker.config
    X_BT = make_pose(R_INTO_FACE, cfg.X_BH[:3, 3] + [0.06, 0.0, 0.0])
    q = _q_for_tcp(X_BT, cfg)
    d = checker.distances(q)
    assert d["housing"] < -0.03
    assert d["link_6"] < 0.0
    assert d["link_5"] < 0.0
    assert checker.in_collision(q)
    dmin, role = checker.min_clearance(q)
    assert dmin == min(d.values()) and d[role] == dmin


def test_brush_excluded_and_press_depth(checker):
    """Brush 5 mm into the face along the normal: only the brush touches the head."""
    cfg = checker.config
    X_BT = make_pose(R_INTO_FACE, [FACE_X + 0.005, 0.0, 0.37])
    q = _q_for_tcp(X_BT, cfg)
    assert checker.brush_head_distance(q) == pytest.approx(-0.005, abs=2e-4)
    dmin, role = checker.min_clearance(q)
    assert dmin > checker.clearance, role
    assert not checker.in_collision(q)
    # Housing front is brush_length behind the TCP; the face bulges towards it by < 3 mm.
    assert checker.distances(q)["housing"] == pytest.approx(cfg.tool.brush_length - 0.005, abs=3e-3)


def test_check_path_matches_pointwise_minimum(checker):
    rng = np.random.default_rng(5)
    Q = rng.uniform(Q_LOWER, Q_UPPER, size=(25, 6))
    out = checker.check_path(Q)
    assert out.shape == (25,)
    for q, v in zip(Q, out, strict=True):
        assert v == checker.min_clearance(q)[0]


def test_fk_plant_matches_closed_form(checker):
    rng = np.random.default_rng(9)
    cfg = checker.config
    for _ in range(10):
        q = rng.uniform(Q_LOWER, Q_UPPER)
        X_BE, X_BT, X_BC = checker.fk_plant(q)
        X = kinematics.fk_flange(q)
        np.testing.assert_allclose(X_BE, X, atol=1e-9)
        np.testing.assert_allclose(X_BT, X @ cfg.tool.X_ET(), atol=1e-9)
        np.testing.assert_allclose(X_BC, X @ cfg.camera.X_EC, atol=1e-9)


def test_mesh_head_uses_the_hull(tmp_path):
    """An OBJ cube (0.2 m) 0.3 m from the base axis, z in [0.5, 0.7]: the elbow cylinder
    (r = 50 mm, top at z = 0.5465) is the closest, 0.3 - 0.1 - 0.05 m away."""
    v = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.1, 0.1) for z in (-0.1, 0.1)])
    faces = [
        (1, 3, 4, 2),
        (5, 6, 8, 7),
        (1, 2, 6, 5),
        (3, 7, 8, 4),
        (1, 5, 7, 3),
        (2, 4, 8, 6),
    ]
    obj = tmp_path / "cube.obj"
    obj.write_text(
        "".join(f"v {a} {b} {c}\n" for a, b, c in v)
        + "".join("f " + " ".join(map(str, f)) + "\n" for f in faces)
    )
    chk = CellClearanceChecker(
        CellConfig(X_BH=head_pose(0.30, 0.0, 0.60), head_mesh=obj), max_distance=0.3
    )
    # Convex-vs-cylinder goes through GJK (FCL): ~3e-5 m here.
    assert chk.distances(np.zeros(6))["link_3"] == pytest.approx(0.150, abs=1e-4)
    dmin, role = chk.min_clearance(np.zeros(6))
    assert dmin == pytest.approx(0.150, abs=1e-4)
    assert role in ("link_2", "link_3")  # both carry an elbow cylinder


def _segment_distance(a0, a1, b0, b1, n=2001):
    t = np.linspace(0.0, 1.0, n)[:, None]
    A = a0 + t * (a1 - a0)
    B = b0 + t * (b1 - b0)
    return min(np.linalg.norm(B - a, axis=1).min() for a in A[::10])


def test_self_collision_device_into_upper_arm(checker):
    assert checker.self_clearance(np.zeros(6))[0] > 0.05
    # Elbow folded, wrist bent back: the housing comes down onto the upper arm.
    q = np.array([-2.586, -0.803, 2.015, -0.17, 1.767, -0.507])
    d, key = checker.self_clearance(q)
    assert d < -0.02 and key == "housing/link_2"
    assert checker.self_in_collision(q) and not checker.self_in_collision(np.zeros(6))
    # Independent check: housing axis (flange -> brush base) vs upper-arm axis
    # (shoulder -> elbow) closer than the two radii (housing 32 mm + upper arm 50 mm).
    plant, ctx = checker.cell.plant, checker._cd.plant_context
    checker.cell.set_q(ctx, q)
    p = {
        n: plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName(n)).translation()
        for n in ("link_2", "link_3")
    }
    X_BE = kinematics.fk_flange(q)
    h0 = X_BE[:3, 3]
    h1 = h0 + X_BE[:3, 2] * checker.config.tool.housing_length
    assert _segment_distance(h0, h1, p["link_2"], p["link_3"]) < 0.032 + 0.05


def test_bad_input_is_rejected(checker):
    with pytest.raises(CollisionQueryError, match="q"):
        checker.distances(np.zeros(5))
    with pytest.raises(CollisionQueryError, match="Q"):
        checker.check_path(np.zeros((4, 7)))
    with pytest.raises(CollisionQueryError, match="max_distance"):
        CellClearanceChecker(CellConfig(), clearance=0.2, max_distance=0.1)


# ------------------------------------------------------------------------------ Drake IK
def test_drake_ik_reaches_a_target_and_agrees_with_closed_form(checker):
    cfg = checker.config
    ik = DrakeIk(cfg, min_clearance=0.01)
    rng = np.random.default_rng(2)
    done = 0
    while done < 5:
        q_true = rng.uniform(0.8 * Q_LOWER, 0.8 * Q_UPPER)
        if checker.min_clearance(q_true)[0] < 0.05:
            continue
        X_BT = kinematics.fk_flange(q_true) @ cfg.tool.X_ET()
        q = ik.solve(X_BT, q_true + rng.normal(0.0, 0.05, 6))
        assert q is not None
        X = kinematics.fk_flange(q) @ cfg.tool.X_ET()
        assert np.linalg.norm(X[:3, 3] - X_BT[:3, 3]) < 2e-6
        assert rotation_error(X[:3, :3].T @ X_BT[:3, :3]) < 1e-5
        assert np.all(q >= Q_LOWER) and np.all(q <= Q_UPPER)
        sols = kinematics.ik_tool(X_BT, cfg.tool.X_ET())
        assert min(np.abs(s.q - q).max() for s in sols) < 1e-4
        done += 1


def test_drake_ik_touches_the_face_with_the_brush_only(checker):
    """TCP on the face along the normal: the brush may touch, links keep >= 10 mm."""
    cfg = checker.config
    X_BT = make_pose(R_INTO_FACE, [FACE_X + 0.003, 0.0, 0.37])
    seed = _q_for_tcp(X_BT, cfg) + 0.05
    q = solve_ik_drake(cfg, X_BT, seed, min_clearance=0.01)
    assert q is not None
    assert checker.min_clearance(q)[0] >= 0.01 - 1e-6
    assert checker.brush_head_distance(q) == pytest.approx(-0.003, abs=2e-4)


def test_drake_ik_refuses_a_target_that_needs_the_housing_in_the_head(checker):
    cfg = checker.config
    X_BT = make_pose(R_INTO_FACE, [FACE_X + 0.05, 0.0, 0.37])
    seed = _q_for_tcp(X_BT, cfg)
    assert checker.min_clearance(seed)[0] < 0.0  # the closed form gives a colliding answer
    assert solve_ik_drake(cfg, X_BT, seed, min_clearance=0.01) is None
    # Without the clearance constraint the same target is solved.
    assert solve_ik_drake(cfg, X_BT, seed, min_clearance=0.0) is not None


def test_drake_ik_uses_a_given_scene(checker):
    """With a caller's scene (head parked far away) the housing-in-head target is solvable."""
    cfg = checker.config
    X_BT = make_pose(R_INTO_FACE, [FACE_X + 0.05, 0.0, 0.37])
    seed = _q_for_tcp(X_BT, cfg)
    far = build_cell(CellConfig(X_BH=head_pose(0.0, 0.0, -5.0)), head_only=True)
    q = DrakeIk(cfg, min_clearance=0.01, cell_diagram=far).solve(X_BT, seed)
    assert q is not None
    assert checker.min_clearance(q)[0] < 0.0  # ... and it collides with the real head


def test_drake_ik_polish_reaches_machine_precision(checker):
    cfg = checker.config
    q_true = np.array([0.3, -0.4, 1.2, 0.2, 0.9, -0.5])
    X_BT = kinematics.fk_flange(q_true) @ cfg.tool.X_ET()
    q = DrakeIk(cfg, min_clearance=0.0, polish=True).solve(X_BT, q_true + 0.05)
    assert q is not None
    np.testing.assert_allclose(q, q_true, atol=1e-9)
