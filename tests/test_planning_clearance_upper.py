"""The upper bounds that let a pass/fail clearance check reject rows without Drake.

``point_signed_distance`` must equal Drake's point query (``ComputeSignedDistanceToPoint``)
for every arm geometry of the real cell at random configurations, inside and outside; for
sphere and ellipsoid kinds (not on the arm) it is checked against Drake's pair query to a tiny
sphere. In ``check_path(..., fail_below=...)`` a row rejected by a piece centre must really be
below the threshold (Drake's all-pairs value), and every other row keeps its exact value.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import (
    Ellipsoid,
    GeometryInstance,
    ProximityProperties,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from facewash.models.cell_config import head_pose
from facewash.planning.clearance import CloudClearanceChecker
from facewash.planning.clearance.lower_bounds import ArmShapes, geometry_poses
from facewash.planning.clearance.upper_bounds import point_signed_distance
from facewash.planning.config import PlanConfig
from facewash.robot.rm65 import Q_LOWER, Q_UPPER

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(scope="module")
def checker():
    from planning_synthetic import synthetic_recon

    recon = synthetic_recon(head_pose(0.52, 0.0, 0.37), 6000, seed=4)
    cfg = PlanConfig()
    return CloudClearanceChecker(recon.points_B, cfg.tool, voxel=cfg.collision.head_voxel)


def test_point_distance_equals_drake_for_every_arm_geometry(checker):
    chain, shapes, _ = checker._bounds
    rng = np.random.default_rng(3)
    port = checker.cell.scene_graph.get_query_output_port()
    n_inside = n = 0
    for q in rng.uniform(0.9 * Q_LOWER, 0.9 * Q_UPPER, (6, 6)):
        X_WG = geometry_poses(chain, shapes, q[None])[0]  # (G,4,4)
        checker.cell.set_q(checker.plant_context, q)
        qo = port.Eval(checker.sg_context)
        for gi, gid in enumerate(checker._arm_ids):
            # Points around the geometry: some inside, most within 5 cm.
            r = float(shapes.radius[gi])
            pts = X_WG[gi, :3, 3] + rng.uniform(-1.0, 1.0, (40, 3)) * (r + 0.05)
            got = point_signed_distance(
                shapes, np.full(len(pts), gi), np.repeat(X_WG[gi][None], len(pts), 0), pts
            )
            for p, d in zip(pts, got, strict=True):
                ref = [x.distance for x in qo.ComputeSignedDistanceToPoint(p, 1.0) if x.id_G == gid]
                assert len(ref) == 1
                assert d == pytest.approx(ref[0], abs=1e-9)
                n_inside += int(d < 0)
                n += 1
    assert n_inside > 20 and n - n_inside > 200


def _tiny_sphere_distance(shape, X_WG: np.ndarray, p: np.ndarray) -> float:
    """Drake's signed distance from ``shape`` at ``X_WG`` to a 1e-7 m sphere at ``p``, plus
    its radius (the point's signed distance)."""
    builder = DiagramBuilder()
    sg = builder.AddSystem(SceneGraph())
    src = sg.RegisterSource("t")
    ids = []
    for X, s, name in (
        (RigidTransform(RotationMatrix(X_WG[:3, :3]), X_WG[:3, 3]), shape, "g"),
        (RigidTransform(p), Sphere(1e-7), "p"),
    ):
        g = GeometryInstance(X, s, name)
        g.set_proximity_properties(ProximityProperties())
        ids.append(sg.RegisterAnchoredGeometry(src, g))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    qo = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(ctx))
    return qo.ComputeSignedDistancePairClosestPoints(ids[0], ids[1]).distance + 1e-7


def test_sphere_exact_and_ellipsoid_an_upper_bound():
    shapes = ArmShapes.from_shapes(
        [0, 0], [np.eye(4), np.eye(4)], [("sphere", 0.03), ("ellipsoid", 0.05, 0.03, 0.02)]
    )
    rng = np.random.default_rng(5)
    R = RotationMatrix.MakeXRotation(0.4).multiply(RotationMatrix.MakeZRotation(1.1)).matrix()
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, [0.1, -0.2, 0.3]
    # Points in a box around the ellipsoid (in its frame), so some lie inside.
    pts = X[:3, 3] + (rng.uniform(-1.0, 1.0, (40, 3)) * [0.06, 0.04, 0.03]) @ R.T
    for gi, shape in ((0, Sphere(0.03)), (1, Ellipsoid(0.05, 0.03, 0.02))):
        got = point_signed_distance(
            shapes, np.full(len(pts), gi), np.repeat(X[None], len(pts), 0), pts
        )
        ref = np.array([_tiny_sphere_distance(shape, X, p) for p in pts])
        if gi == 0:
            np.testing.assert_allclose(got, ref, atol=1e-6)
        else:
            assert np.all(got >= ref - 1e-6)
            assert np.any(ref < 0) and np.any(ref > 0)


def test_fail_below_rejects_only_rows_truly_below(checker):
    """Rows near the face (the brush on the skin at random attitudes): those the piece
    centres reject are below the threshold by Drake's all-pairs query; the rest are exact;
    and the bound really decides rows (else the test would prove nothing)."""
    from facewash.planning.joint_trajectory import ik_in_config_batch

    cfg = PlanConfig()
    rng = np.random.default_rng(8)
    centres = checker._centre_array
    p = centres[rng.integers(0, len(centres), 400)]
    # Tool z roughly towards the head (+x in {B}), tilted up to ~60 deg at random.
    z = np.array([1.0, 0.0, 0.0]) + rng.normal(0.0, 0.8, (len(p), 3))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    X = np.tile(np.eye(4), (len(p), 1, 1))
    for i, zi in enumerate(z):
        x = np.cross(zi, rng.normal(size=3))
        x /= np.linalg.norm(x)
        X[i, :3, :3] = np.column_stack([x, np.cross(zi, x), zi])
        X[i, :3, 3] = p[i]
    Q = np.concatenate(
        [ik_in_config_batch(X, cfg.tool.X_ET(), c) for c in ((1, 1, 1), (1, -1, 1), (-1, 1, -1))]
    )
    Q = Q[np.all(np.isfinite(Q), axis=1)]
    assert len(Q) > 100
    thr = cfg.collision.clearance + 0.001
    exact = checker.check_path_drake(Q, cfg.collision.clearance + 0.002)
    got = checker.check_path(Q, cfg.collision.clearance + 0.002, fail_below=thr)
    passing = exact >= thr
    assert passing.sum() > 10 and (~passing).sum() > 10
    np.testing.assert_array_equal(got[passing], exact[passing])
    assert np.all(got[~passing] < thr) and np.all(got[~passing] >= exact[~passing] - 1e-9)
    # Rejected by the bound: values that are not any Drake pair distance (above the minimum).
    assert np.sum(got[~passing] > exact[~passing] + 1e-6) > 5
