"""``facewash plan`` end to end on a simulated capture (real Drake rendering, MediaPipe, ICP):
the plan directory, every property of the trajectories re-measured from the files, the true
head's clearance, the executor's acceptance, the published method side by side, and an
unreachable head reported region by region."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from facewash.hardware.plan_file import load_plan
from facewash.io.capture import load_truth
from facewash.io.plan_io import read_trajectory_csv, sha256_file
from facewash.planning.clearance import CloudClearanceChecker
from facewash.planning.config import PlanConfig
from facewash.planning.interpolation import step_sizes
from facewash.planning.pipeline import plan, plan_reconstruction
from facewash.robot.kinematics import config_flags_batch, fk_flange_batch
from facewash.robot.transforms import from_quat_wxyz, transform_points

REGIONS = ["forehead", "left_orbital"]


@pytest.fixture(scope="session")
def capture(tmp_path_factory) -> Path:
    from facewash.sim.simulate import SimConfig, simulate_capture

    out = tmp_path_factory.mktemp("planning") / "capture"
    return simulate_capture(out, SimConfig(seed=3, n_frames=24), progress=False)


@pytest.fixture(scope="session")
def planned(capture, tmp_path_factory):
    root = tmp_path_factory.mktemp("plans")
    ours = plan(capture, root / "ours", PlanConfig(), "ours", REGIONS, progress=False)
    paper = plan(capture, root / "paper", PlanConfig(), "paper", REGIONS, progress=False)
    return ours, paper


def _read(plan_dir: Path, name: str):
    t, pose, Q = read_trajectory_csv(plan_dir / "trajectories" / f"{name}.csv")
    X = np.broadcast_to(np.eye(4), (len(t), 4, 4)).copy()
    X[:, :3, 3] = pose[:, :3]
    X[:, :3, :3] = np.stack([from_quat_wxyz(q) for q in pose[:, 3:]])
    return t, X, Q


def test_plan_directory_follows_the_spec(planned, capture):
    ours, _ = planned
    d = ours.out_dir
    for f in ("plan.json", "face.ply", "landmarks.json", "regions.json"):
        assert (d / f).is_file(), f
    meta = json.loads((d / "plan.json").read_text())
    assert meta["format"] == "facewash.plan/1" and meta["version"]
    assert meta["capture"]["sha256"] == sha256_file(Path(capture) / "capture.json")
    T = np.array(meta["tool"]["T_flange_tool"])
    assert np.allclose(T, PlanConfig().tool.X_ET()) and meta["tool"]["brush_radius"] == 0.02
    assert set(meta["regions"]) == set(REGIONS)
    for rel, h in meta["files"].items():
        assert sha256_file(d / rel) == h, rel
    assert f"trajectories/{REGIONS[0]}.csv" in meta["files"]
    for name in REGIONS:
        r = meta["regions"][name]
        for key in (
            "samples",
            "duration",
            "max_translation_step",
            "max_rotation_step",
            "max_joint_step",
            "configuration_flips",
            "ik_failures",
            "min_clearance",
            "normal_alignment_error_mean",
            "normal_alignment_error_max",
            "coverage",
            "valid",
        ):
            assert key in r, (name, key)
    assert meta["valid"] == all(meta["regions"][n]["valid"] for n in REGIONS)


@pytest.mark.parametrize("name", REGIONS)
def test_ours_is_executable_by_construction(planned, name):
    """Re-measured from the CSV: one configuration, no IK failure, steps within bounds,
    pose columns = FK of the joints, limits, coverage -> the region is valid."""
    ours, _ = planned
    cfg = PlanConfig()
    rp = ours.regions[name]
    assert rp.valid, rp.failures
    t, X, Q = _read(ours.out_dir, name)
    flags = config_flags_batch(Q)
    assert np.all(flags == flags[0]) and tuple(flags[0]) == rp.config
    X_fk = fk_flange_batch(Q) @ cfg.tool.X_ET()
    assert np.max(np.linalg.norm(X_fk[:, :3, 3] - X[:, :3, 3], axis=1)) < 1e-6
    dp, dr = step_sizes(X_fk)
    assert (
        dp.max() <= cfg.interpolation.max_step + 1e-7
        and dr.max() <= cfg.interpolation.max_rot_step + 1e-6
    )
    assert np.max(np.abs(np.diff(Q, axis=0))) <= cfg.timing.max_joint_step + 1e-7
    assert np.all(np.diff(t) > 0)
    assert rp.metrics["coverage"] >= cfg.verify.coverage_min
    assert rp.metrics["ik_failures"] == 0 and rp.metrics["configuration_flips"] == 0
    # The brush edge keeps its margin from the eyes, nostrils and mouth at every contact sample.
    assert rp.metrics.get("keepout_violations", 0) == 0
    # Starts and ends off the skin: the first and last samples are the stand-offs.
    assert not rp.contact[0] and not rp.contact[-1] and rp.contact.any()


def test_clearance_against_the_true_head(planned, capture):
    """No link, camera or housing closer than the bound to the TRUE surface: an independent
    head model built from points sampled on the simulator's true mesh."""
    import open3d as o3d

    ours, _ = planned
    truth = load_truth(capture)
    mesh = o3d.io.read_triangle_mesh(str(truth.mesh_path))
    P_H = np.asarray(mesh.sample_points_uniformly(60000).points)
    checker = CloudClearanceChecker(transform_points(truth.X_BH, P_H))
    for name in REGIONS:
        _, _, Q = _read(ours.out_dir, name)
        clear = checker.check_path(Q[::3])
        # The plan's model is the noisy fused cloud; allow 2 mm of reconstruction error.
        assert clear.min() >= PlanConfig().collision.clearance - 0.002, (name, clear.min())


def test_the_executor_accepts_the_plan(planned):
    ours, _ = planned
    assert ours.valid
    lp = load_plan(ours.out_dir)
    assert set(lp.trajectories) == set(REGIONS)
    assert np.allclose(lp.X_ET, PlanConfig().tool.X_ET())


def test_paper_baseline_is_measured_by_the_same_checks(planned):
    """The published method runs on the same capture; its figures are what its files show
    (flips counted from the joints, IK failures, steps), and its validity follows them."""
    _, paper = planned
    for name in REGIONS:
        rp = paper.regions[name]
        if rp.samples < 2:
            assert not rp.valid and rp.failures
            continue
        _, X, Q = _read(paper.out_dir, name)
        flags = config_flags_batch(Q)
        flips = int(np.sum(np.any(np.diff(flags, axis=0) != 0, axis=1)))
        assert rp.metrics["configuration_flips"] == flips
        assert rp.metrics["max_joint_step"] == pytest.approx(
            np.max(np.abs(np.diff(Q, axis=0))), abs=1e-7
        )
        bad = flips > 0 or rp.metrics["ik_failures"] > 0
        assert (not rp.valid) or not bad
    meta = json.loads((paper.out_dir / "plan.json").read_text())
    assert meta["method"] == "paper"


def test_writer_refuses_a_non_empty_folder_before_any_work(capture, tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not empty"):
        plan(capture, tmp_path, progress=False)
    assert (tmp_path / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


def test_unreachable_head_is_reported_region_by_region():
    """A face 0.9 m out is beyond the RM65's reach: every region is invalid and says why."""
    sys.path.insert(0, str(Path(__file__).parent))
    from planning_synthetic import synthetic_recon

    from facewash.models.cell_config import head_pose
    from facewash.regions.pipeline import segment

    recon = synthetic_recon(head_pose(x=0.95), n_points=8000, seed=2)
    regions = segment(recon)
    res = plan_reconstruction(recon, regions, PlanConfig(), "ours", ["forehead", "nasal"])
    assert not res.valid
    for name in ("forehead", "nasal"):
        rp = res.regions[name]
        assert not rp.valid
        assert any("unreachable" in f for f in rp.failures), rp.failures
        # ... and why: out of the arm's reach, with what to change.
        assert any("move the head closer" in f for f in rp.failures), rp.failures


def test_simulated_arm_executes_a_region_in_the_diagram(planned, capture):
    """JointTrajectorySource -> SimArm -> position-to-pose -> SceneGraph with the TRUE head:
    along the executed path the brush stays on the true surface (distance measured with
    Open3D against the true mesh) and no link, the camera or the housing touches the head
    (Drake distance query against the true mesh, a convex hull: conservative)."""
    import open3d as o3d
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from facewash.io.capture import d435_color_640x480
    from facewash.models.cell import head_only_filter
    from facewash.models.cell_config import CellConfig
    from facewash.sim.cell_sim import add_sim_cell
    from facewash.systems.planner_system import JointTrajectorySource
    from facewash.systems.sim_arm import SimArm

    ours, _ = planned
    rp = ours.regions["forehead"]
    truth = load_truth(capture)

    def arm(builder, cell):
        a = builder.AddSystem(SimArm())
        return a, a.get_input_port(0), a.GetOutputPort("q_measured")

    builder = DiagramBuilder()
    cfg_cell = CellConfig(X_BH=truth.X_BH, head_mesh=truth.mesh_path)
    sc = add_sim_cell(builder, cfg_cell, d435_color_640x480(), arm=arm, with_camera=False)
    src = builder.AddSystem(JointTrajectorySource(rp))
    builder.Connect(src.GetOutputPort("q_commanded"), sc.q_input)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    sg_ctx = sc.scene_graph.GetMyMutableContextFromRoot(ctx)
    sc.scene_graph.collision_filter_manager(sg_ctx).Apply(head_only_filter(sc.cell))
    arm_ctx = sc.arm.GetMyContextFromRoot(ctx)
    src_ctx = src.GetMyContextFromRoot(ctx)

    mesh = o3d.t.geometry.TriangleMesh.from_legacy(o3d.io.read_triangle_mesh(str(truth.mesh_path)))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh)
    X_HB = np.linalg.inv(truth.X_BH)
    X_ET = PlanConfig().tool.X_ET()
    roles = sc.cell.roles
    depth, min_link = [], np.inf
    for t in rp.t[::4]:
        sim.AdvanceTo(float(t))
        X_BE = sc.arm.GetOutputPort("X_BE_measured").Eval(arm_ctx).GetAsMatrix4()
        p_BT = (X_BE @ X_ET)[:3, 3]
        if src.GetOutputPort("in_contact").Eval(src_ctx)[0] > 0.5:
            p_H = transform_points(X_HB, p_BT[None]).astype(np.float32)
            depth.append(float(scene.compute_signed_distance(p_H).numpy()[0]))
        qo = sc.scene_graph.get_query_output_port().Eval(sg_ctx)
        for p in qo.ComputeSignedDistancePairwiseClosestPoints(0.05):
            if "brush" in (roles.get(p.id_A), roles.get(p.id_B)):
                continue
            min_link = min(min_link, p.distance)
    depth = np.array(depth)
    assert len(depth) > 20
    # On the true skin: the TCP is pressed ~1 mm in; allow the reconstruction error.
    assert np.median(np.abs(depth)) < 0.003, np.percentile(np.abs(depth), [50, 95])
    assert np.max(np.abs(depth)) < 0.006
    assert min_link > 0.0, min_link
    assert sim.get_context().get_time() == pytest.approx(rp.t[::4][-1])


def test_planner_system_plans_from_its_input_ports():
    """PlannerSystem in a diagram: reconstruction + regions in, a verified plan out, cached."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import DiagramBuilder

    sys.path.insert(0, str(Path(__file__).parent))
    from planning_synthetic import synthetic_recon

    from facewash.models.cell_config import head_pose
    from facewash.regions.pipeline import segment
    from facewash.systems.planner_system import PlannerSystem

    recon = synthetic_recon(head_pose(), n_points=12000, seed=4)
    regions = segment(recon)
    builder = DiagramBuilder()
    ps = builder.AddSystem(PlannerSystem(PlanConfig(), "ours", ["nasal"]))
    builder.ExportInput(ps.GetInputPort("reconstruction"), "reconstruction")
    builder.ExportInput(ps.GetInputPort("regions"), "regions")
    builder.ExportOutput(ps.GetOutputPort("plan"), "plan")
    d = builder.Build()
    ctx = d.CreateDefaultContext()
    d.get_input_port(0).FixValue(ctx, AbstractValue.Make(recon))
    d.get_input_port(1).FixValue(ctx, AbstractValue.Make(regions))
    res = d.get_output_port(0).Eval(ctx)
    assert list(res.regions) == ["nasal"]
    rp = res.regions["nasal"]
    assert rp.samples > 10 and rp.metrics["configuration_flips"] == 0
    assert d.get_output_port(0).Eval(ctx) is res  # cached, not re-planned


def test_unknown_region_is_refused_before_any_work_and_creates_nothing(capture, tmp_path):
    from facewash.planning.config import PlanningError

    out = tmp_path / "plan"
    with pytest.raises(PlanningError, match="bogus"):
        plan(capture, out, regions=["forehead", "bogus"], progress=False)
    assert not out.exists()
