"""The plan evaluator on a pass with known answers: a level brush dragged along a line on a
flat skin, a keep-out square beside it, a grid of region points; and on a plan directory whose
joints come from the arm's IK (trajectory CSV -> FK -> tool poses)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from facewash.contact.brush import brush_contact
from facewash.contact.evaluate import (
    evaluate_plan_dir,
    evaluate_region,
    loop_distance,
    patch_coverage,
    plan_tool,
)
from facewash.contact.shapes import slab_mesh
from facewash.contact.skin import skin_from_mesh
from facewash.robot.tool import ToolConfig, ToolConfigError

TOOL = ToolConfig()
R = TOOL.brush_radius


def _line_poses(depths: np.ndarray, y: float = 0.0) -> np.ndarray:
    """Level tool poses (z down into the skin z <= 0) along x in [-30, 30] mm."""
    n = len(depths)
    X = np.tile(np.eye(4), (n, 1, 1))
    X[:, :3, :3] = np.diag([1.0, -1.0, -1.0])
    X[:, 0, 3] = np.linspace(-0.03, 0.03, n)
    X[:, 1, 3] = y
    X[:, 2, 3] = -depths
    return X


@pytest.fixture(scope="module")
def slab():
    return skin_from_mesh(*slab_mesh(), closed=True, source="slab")


def test_a_level_pass_on_flat_skin(slab) -> None:
    n = 61
    depths = np.full(n, 0.002)
    depths[:5] = depths[-5:] = -0.003  # approach and lift-off: 3 mm above
    X = _line_poses(depths)
    g = np.linspace(-0.06, 0.06, 121) + 3e-4  # off the R = 20 mm circle (no ties)
    P = np.array([[x, y, 0.0] for x in g for y in g])
    clean = np.ones(len(P), bool)
    # a keep-out square 35 mm off the line: the patch edge (y = 20 mm) is 15 mm from it
    sq = np.array([[-0.01, 0.035, 0], [0.01, 0.035, 0], [0.01, 0.05, 0], [-0.01, 0.05, 0]])
    rc = evaluate_region("strip", X, slab, TOOL, P, clean, [sq], 0.008, pitch=0.001)
    touch = rc.touching
    assert touch.sum() == n - 10 and not touch[:5].any() and not touch[-5:].any()
    np.testing.assert_allclose(rc.force[touch], 1.0, rtol=1e-4)
    np.testing.assert_allclose(rc.deepest[touch], 0.002, atol=1e-7)
    assert np.all(np.isinf(rc.keepout_distance[~touch]))
    assert rc.keepout_distance[touch].min() == pytest.approx(0.015, abs=3e-4)
    assert rc.metrics["keepout_violations"] == 0
    assert rc.metrics["force_max"] == pytest.approx(1.0, rel=1e-4)
    assert rc.metrics["deeper_than_5mm"] == 0.0
    # brushed: the stadium swept by the disc along x in [-25, 25] mm (the touching samples)
    x0, x1 = X[5, 0, 3], X[-6, 0, 3]
    dx = np.clip(P[:, 0], x0, x1) - P[:, 0]
    want = np.mean(np.hypot(dx, P[:, 1]) <= R)
    assert rc.patch_coverage == pytest.approx(want, abs=0.003)


def test_keepout_is_measured_from_the_touching_rim(slab) -> None:
    """Tilted 30 deg and lifted so the centre is 2 mm above the skin (a centre-depth test
    sees no contact): the rim is in the skin, and its distance to a keep-out loop beside it
    is measured from the rim's skin points (found here by intersecting the rim's bristle lines
    with the plane, independently of the model's grid)."""
    X = _line_poses(np.full(3, -0.002))
    th = math.radians(30)
    c, s = math.cos(th), math.sin(th)
    X[:, :3, :3] = X[:, :3, :3] @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    a = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    rim_T = np.column_stack([R * np.cos(a), R * np.sin(a), np.zeros_like(a)])
    reach_x = []
    for Xi in X:
        p = rim_T @ Xi[:3, :3].T + Xi[:3, 3]
        z = Xi[:3, 2]
        t = -p[:, 2] / z[2]  # along the bristle to the plane z_B = 0
        inside = t <= 0  # the rim point is already below the plane: compressed
        reach_x.append((p + t[:, None] * z)[inside, 0])
    hi = max(r.max() for r in reach_x)  # the patch's farthest extent along +x
    lo = min(r.min() for r in reach_x)
    side = 1.0 if abs(hi) > abs(lo) else -1.0
    edge = (hi if side > 0 else lo) + side * 0.005  # a loop 5 mm beyond the patch
    sq = np.array([[0.0, -0.01, 0], [0.0, 0.01, 0], [0.01, 0.01, 0], [0.01, -0.01, 0]])
    sq[:, 0] = edge + side * sq[:, 0]
    rc = evaluate_region("tilt", X, slab, TOOL, np.zeros((1, 3)), np.ones(1, bool), [sq], 0.008)
    assert rc.touching.all()
    np.testing.assert_allclose(rc.deepest, (R * s - 0.002) / c, rtol=1e-3)
    assert rc.keepout_distance.min() == pytest.approx(0.005, abs=2e-4)
    assert rc.metrics["keepout_violations"] >= 1


def test_coverage_ignores_skin_behind_the_first_surface(slab) -> None:
    """A point within the disc's radius but behind the first skin surface along the bristle
    lines (as the far side of a ridge is) is not brushed; the surface itself is."""
    X = _line_poses(np.array([0.004]))  # 4 mm in: the first surface is 4 mm behind the face
    x0 = X[0, 0, 3]
    bc = brush_contact(X, slab, TOOL)
    P = np.array([[x0, 0.005, 0.0], [x0, 0.005, -0.004], [x0, 0.025, 0.0]])
    assert list(patch_coverage(bc, P)) == [True, False, False]


def test_plan_tool_reads_nested_parameters_and_refuses_bad_values() -> None:
    meta = {
        "tool": {"T_flange_tool": np.eye(4).tolist(), "brush_radius": 0.018},
        "parameters": {"tooling": {"tool": {"bristle_stiffness": 5e5, "force_max": 2.0}}},
    }
    meta["tool"]["T_flange_tool"][2][3] = 0.12
    tool, X_ET = plan_tool(meta)
    assert tool.brush_radius == 0.018 and tool.bristle_stiffness == 5e5 and tool.force_max == 2.0
    assert X_ET[2, 3] == 0.12
    meta["parameters"]["tooling"]["tool"]["bristle_stiffness"] = -1.0
    with pytest.raises(ToolConfigError, match="bristle_stiffness"):
        plan_tool(meta)
    with pytest.raises(ValueError, match="T_flange_tool"):
        plan_tool({"tool": {}}, "x/plan.json")


def test_plan_directory_from_ik_joints(tmp_path) -> None:
    """A plan directory whose trajectory joints come from the arm's IK: the evaluator's
    FK-derived poses press the skin as the poses did (1 N at 2 mm on a wall in reach)."""
    from facewash.io.plan_io import write_plan_json, write_trajectory_csv
    from facewash.io.recon_io import write_cloud
    from facewash.io.regions_io import REGIONS_FORMAT, write_ply
    from facewash.robot.kinematics import ik_tool

    # the skin: the wall x >= 0.45 m in {B}, facing the arm (outward normal -x)
    V, F = slab_mesh()
    Rw = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0.0]])  # slab z -> -x_B
    Vw = V @ Rw.T + [0.45, 0.0, 0.35]
    skin = skin_from_mesh(Vw, F, True, "wall")
    R_BT = np.column_stack([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]])  # z_T = +x_B
    ys = np.linspace(-0.02, 0.02, 21)
    Q, q = [], None
    for y in ys:
        X = np.eye(4)
        X[:3, :3] = R_BT
        X[:3, 3] = [0.45 + 0.002, y, 0.35]
        q = ik_tool(X, TOOL.X_ET(), q_seed=q)[0].q
        Q.append(q)
    Q = np.array(Q)
    from facewash.robot.kinematics import fk_flange_batch

    Xs = fk_flange_batch(Q) @ TOOL.X_ET()
    (tmp_path / "trajectories").mkdir()
    (tmp_path / "regions").mkdir()
    write_trajectory_csv(tmp_path / "trajectories" / "wall.csv", np.arange(21) * 0.1, Xs, Q)
    g = np.linspace(-0.03, 0.03, 31) + 3e-4  # off the R = 20 mm circle (no ties)
    P = np.array([[0.45, y, 0.35 + z] for y in g for z in g])
    N = np.tile([-1.0, 0, 0], (len(P), 1))
    write_cloud(tmp_path / "face.ply", P, N, np.zeros_like(P))
    write_ply(tmp_path / "regions" / "wall.ply", P, N, np.zeros((len(P), 3), np.uint8))
    doc = {"format": REGIONS_FORMAT, "cleaning": [{"key": "wall", "points": len(P)}]}
    doc["keepout"] = {}
    (tmp_path / "regions.json").write_text(json.dumps(doc))
    write_plan_json(tmp_path / "plan.json", {"tool": {"T_flange_tool": TOOL.X_ET().tolist()}})
    res = evaluate_plan_dir(tmp_path, skin)
    rc = res["wall"]
    assert rc.touching.all()
    np.testing.assert_allclose(rc.force, 1.0, rtol=1e-3)
    # brushed: within R of the 40 mm vertical pass
    dy = np.clip(P[:, 1], -0.02, 0.02) - P[:, 1]
    want = np.mean(np.hypot(dy, P[:, 2] - 0.35) <= R)
    assert rc.patch_coverage == pytest.approx(want, abs=0.003)


def test_loop_distance_inside_only_near_the_loop_plane() -> None:
    """A skin point over a keep-out loop is at distance 0; one 10 mm off the loop's plane
    (a chin under a mouth loop) is measured to the loop's edges, not called inside."""
    sq = np.array([[0, 0, 0], [0.01, 0, 0], [0.01, 0.01, 0], [0, 0.01, 0.0]])
    P = np.array([[0.005, 0.005, 0.0], [0.005, 0.005, 0.01], [0.02, 0.005, 0.0], [0.5, 0, 0]])
    d = loop_distance(P, [sq])
    assert d[0] == 0.0
    assert d[1] == pytest.approx(math.hypot(0.005, 0.01), rel=1e-9)
    assert d[2] == pytest.approx(0.01, rel=1e-9)
    assert d[3] >= 0.02  # beyond 20 mm: a lower bound
    assert d[3] <= np.linalg.norm(P[3] - sq, axis=1).min()
