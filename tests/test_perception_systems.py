"""RealSenseCamera on a real RealSense recording (pyrealsense2 playback of a software-device
recording of a simulated capture) and FusionSystem inside Drake diagrams (fed by the
recording, and by the simulated RgbdSensor of the station)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from facewash.io.capture import load_capture, load_truth
from facewash.perception.config import ReconConfig
from facewash.perception.evaluate import cloud_distance_to_mesh
from facewash.systems.fusion_system import CapturePoseSource, FusionSystem
from facewash.systems.realsense_camera import RealSenseCamera, RealSenseError

N = 6


@pytest.fixture(scope="module")
def bag_capture(tmp_path_factory):
    from facewash.sim.simulate import SimConfig, simulate_capture

    out = tmp_path_factory.mktemp("bagcap") / "cap"
    return simulate_capture(out, SimConfig(n_frames=N, seed=5, bag=True), progress=False)


def _recording(cap_dir):
    return next(p for p in (cap_dir / "recording.db3", cap_dir / "recording.bag") if p.exists())


def test_camera_plays_back_the_recording(bag_capture):
    cap = load_capture(bag_capture)
    cam = RealSenseCamera(_recording(bag_capture), period=0.1)
    try:
        assert cam.intrinsics.width == cap.camera.width
        assert cam.intrinsics.fx == pytest.approx(cap.camera.fx)
        assert cam.intrinsics.cx == pytest.approx(cap.camera.cx)
        assert cam.intrinsics.depth_scale == pytest.approx(cap.camera.depth_scale, rel=1e-6)
        sim = Simulator(cam)
        ctx = sim.get_mutable_context()
        seen = []
        for k in range(N):
            sim.AdvanceTo(0.1 * k + 0.01)
            n = int(cam.GetOutputPort("frame_number").Eval(ctx)[0])
            seen.append(n)
            fr = cap.frames[n]
            rgb = cam.GetOutputPort("color_image").Eval(ctx).data[:, :, :3]
            assert np.array_equal(rgb, cap.load_color(fr))
            d = cam.GetOutputPort("depth_image_32f").Eval(ctx).data[:, :, 0]
            ref = cap.load_depth(fr)
            both = np.isfinite(ref) & np.isfinite(d)
            # the recording's depth is already aligned (same intrinsics, identity extrinsics):
            # passed through unchanged
            assert np.array_equal(np.isfinite(d), np.isfinite(ref))
            assert np.abs(d[both] - ref[both]).max() < 1e-6
            t = cam.GetOutputPort("timestamp").Eval(ctx)[0]
            assert t == pytest.approx(fr.t, abs=2e-3)
        assert seen == list(range(N))
    finally:
        cam.close()


def test_camera_refuses_missing_recording(tmp_path):
    with pytest.raises(RealSenseError, match="nope.db3"):
        RealSenseCamera(tmp_path / "nope.db3")


def test_fusion_system_on_recording_matches_truth(bag_capture):
    cap = load_capture(bag_capture)
    truth = load_truth(bag_capture)
    b = DiagramBuilder()
    cam = b.AddSystem(RealSenseCamera(_recording(bag_capture), period=0.1))
    poses = b.AddSystem(CapturePoseSource(cap))
    fusion = b.AddSystem(FusionSystem(cap.camera, cap.X_EC, ReconConfig(), period=0.1))
    b.Connect(cam.GetOutputPort("frame_number"), poses.GetInputPort("frame_number"))
    b.Connect(cam.GetOutputPort("frame_number"), fusion.GetInputPort("frame_number"))
    b.Connect(cam.GetOutputPort("color_image"), fusion.GetInputPort("color_image"))
    b.Connect(cam.GetOutputPort("depth_image_32f"), fusion.GetInputPort("depth_image_32f"))
    b.Connect(poses.GetOutputPort("X_BE"), fusion.GetInputPort("X_BE"))
    diagram = b.Build()
    try:
        sim = Simulator(diagram)
        # camera and fusion update on the same tick: fusion sees frame k at tick k+1
        sim.AdvanceTo(0.1 * (N + 1) + 0.01)
        ctx = sim.get_context()
        fctx = fusion.GetMyContextFromRoot(ctx)
        fused, dropped = fusion.GetOutputPort("frames_fused").Eval(fctx)
        assert (fused, dropped) == (N, 0)
        reports = fusion.fusion_state(fctx).fuser.reports
        assert all(r["valid"] for r in reports)
        pc = fusion.GetOutputPort("point_cloud").Eval(fctx)
        assert pc.size() > 10000 and pc.has_normals()
        d = cloud_distance_to_mesh(pc.xyzs().T, truth.mesh_path, truth.X_BH)
        # only the reported (1.5 mm / 0.4 deg off) hand-eye places it: a few mm at most
        assert np.median(d) < 0.003 and np.percentile(d, 95) < 0.006
        X_BC = fusion.GetOutputPort("X_BC").Eval(fctx).GetAsMatrix4()
        X_true = np.array(truth.raw["frames_true"][N - 1]["T_base_camera"])
        assert np.linalg.norm(X_BC[:3, 3] - X_true[:3, 3]) < 0.005
    finally:
        cam.close()


def test_fusion_system_with_simulated_rgbd_sensor(bag_capture):
    """The same FusionSystem fed by the station's simulated D435 (Drake RgbdSensor)."""
    from pydrake.systems.primitives import ConstantVectorSource

    from facewash.models.cell_config import CellConfig
    from facewash.systems.station import build_station

    cap = load_capture(bag_capture)
    truth = load_truth(bag_capture)
    cell = CellConfig(X_BH=truth.X_BH, head_mesh=truth.mesh_path)
    tex = truth.mesh_path.with_suffix(".png")
    if tex.exists():
        cell.head_texture = tex
    station = build_station("sim", cell_config=cell, intrinsics=cap.camera)
    b = DiagramBuilder()
    st = b.AddSystem(station.diagram)
    q = cap.anchors()["front"].q
    src = b.AddSystem(ConstantVectorSource(q))
    b.Connect(src.get_output_port(), st.GetInputPort("q_commanded"))
    X_EC_true = np.array(truth.raw["T_flange_camera_true"])
    fusion = b.AddSystem(FusionSystem(cap.camera, X_EC_true, ReconConfig(), period=0.05))
    b.Connect(st.GetOutputPort("color_image"), fusion.GetInputPort("color_image"))
    b.Connect(st.GetOutputPort("depth_image_32f"), fusion.GetInputPort("depth_image_32f"))
    b.Connect(st.GetOutputPort("X_BE_measured"), fusion.GetInputPort("X_BE"))
    diagram = b.Build()
    # The station's cell is evaluated kinematically (no dynamics), as the simulator does:
    # fuse on demand with the forced update at a few times.
    ctx = diagram.CreateDefaultContext()
    fctx = fusion.GetMyMutableContextFromRoot(ctx)
    for k in range(3):
        ctx.SetTime(0.05 * k)
        fusion.ExecuteForcedEvents(fctx, publish=False)
    fused, dropped = fusion.GetOutputPort("frames_fused").Eval(fctx)
    assert fused >= 2 and dropped == 0
    pc = fusion.GetOutputPort("point_cloud").Eval(fctx)
    assert pc.size() > 5000
    d = cloud_distance_to_mesh(pc.xyzs().T, truth.mesh_path, truth.X_BH)
    assert np.median(d) < 0.0015  # true hand-eye, noise-free render: on the surface
