"""The simulated cell: camera pixel convention, depth, station ports (real Drake rendering)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import (
    GeometryInstance,
    MakePhongIllustrationProperties,
    MakeRenderEngineVtk,
    PerceptionProperties,
    RenderEngineVtkParams,
    Rgba,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import RgbdSensor

from facewash.io.capture import CameraIntrinsics
from facewash.models.cell_config import CellConfig
from facewash.robot.kinematics import fk_flange
from facewash.robot.transforms import pose_distance
from facewash.sim.cell_sim import RENDERER_NAME, camera_info, render_cameras
from facewash.systems.station import StationError, build_station

# An off-centre principal point and unequal focal lengths make convention errors visible.
K = CameraIntrinsics(320, 240, 300.0, 280.0, 157.0, 121.0)


def _render_sphere(p_C: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Render a white sphere at p_C (camera optical frame = world) -> (gray, depth)."""
    builder = DiagramBuilder()
    sg = builder.AddSystem(SceneGraph())
    params = RenderEngineVtkParams()
    params.default_clear_color = np.zeros(3)
    sg.AddRenderer(RENDERER_NAME, MakeRenderEngineVtk(params))
    src = sg.RegisterSource("test")
    inst = GeometryInstance(RigidTransform(p_C), Sphere(radius), "ball")
    percep = PerceptionProperties()
    percep.AddProperty("phong", "diffuse", Rgba(1, 1, 1, 1))
    inst.set_perception_properties(percep)
    inst.set_illustration_properties(MakePhongIllustrationProperties([1, 1, 1, 1]))
    sg.RegisterAnchoredGeometry(src, inst)
    color_cam, depth_cam = render_cameras(K)
    sensor = builder.AddSystem(
        RgbdSensor(sg.world_frame_id(), RigidTransform(), color_cam, depth_cam)
    )
    builder.Connect(sg.get_query_output_port(), sensor.query_object_input_port())
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    sctx = sensor.GetMyContextFromRoot(ctx)
    rgb = sensor.color_image_output_port().Eval(sctx).data[:, :, :3].astype(float)
    depth = sensor.depth_image_32F_output_port().Eval(sctx).data[:, :, 0].copy()
    return rgb.mean(axis=2), depth


def test_camera_info_shifts_principal_point_by_half_a_pixel():
    info = camera_info(K)
    assert info.center_x() == pytest.approx(K.cx + 0.5)
    assert info.center_y() == pytest.approx(K.cy + 0.5)
    assert info.focal_x() == K.fx and info.focal_y() == K.fy


def _ellipse_centre(p: np.ndarray, radius: float) -> tuple[float, float]:
    """Exact image centre (OpenCV pixels) of a sphere's silhouette ellipse: along the radial
    image direction it spans the view angles theta -+ alpha (cone half-angle alpha)."""
    d = np.linalg.norm(p)
    theta = np.arctan2(np.hypot(p[0], p[1]), p[2])
    alpha = np.arcsin(radius / d)
    r_img = 0.5 * (np.tan(theta + alpha) + np.tan(theta - alpha))  # normalised image units
    phi = np.arctan2(p[1], p[0])
    return K.fx * r_img * np.cos(phi) + K.cx, K.fy * r_img * np.sin(phi) + K.cy


@pytest.mark.parametrize("p_C", [(0.0, 0.0, 0.5), (0.06, -0.04, 0.45), (-0.05, 0.05, 0.6)])
def test_rendered_point_lands_on_its_opencv_projection(p_C):
    p, radius = np.array(p_C), 0.02
    _, depth = _render_sphere(p, radius)
    w = np.isfinite(depth) & (depth > 0)  # the ball's silhouette in the depth image
    vv, uu = np.mgrid[0 : K.height, 0 : K.width]
    u_img, v_img = uu[w].mean(), vv[w].mean()
    u_ref, v_ref = _ellipse_centre(p, radius)
    print(f"sphere centroid ({u_img:.3f}, {v_img:.3f}) vs expected ({u_ref:.3f}, {v_ref:.3f})")
    # A half-pixel convention error would show as 0.5 px.
    assert abs(u_img - u_ref) < 0.1 and abs(v_img - v_ref) < 0.1
    # Depth (z along the optical axis) at the projected centre: the sphere's front surface.
    u0, v0 = K.fx * p[0] / p[2] + K.cx, K.fy * p[1] / p[2] + K.cy
    ray = np.array([(round(u0) - K.cx) / K.fx, (round(v0) - K.cy) / K.fy, 1.0])
    # Ray-sphere intersection: smallest t with |t ray - p| = radius; depth is t (z = 1).
    a, b, c = ray @ ray, -2 * ray @ p, p @ p - radius**2
    t = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
    assert depth[int(round(v0)), int(round(u0))] == pytest.approx(t, abs=2e-4)


def test_station_sim_ports_follow_the_commanded_joints():
    station = build_station("sim", CellConfig())
    ctx = station.diagram.CreateDefaultContext()
    q = np.array([0.3, 0.5, -1.2, 0.4, -1.0, 0.7])
    station.diagram.GetInputPort("q_commanded").FixValue(ctx, q)
    q_meas = station.diagram.GetOutputPort("q_measured").Eval(ctx)
    np.testing.assert_allclose(q_meas, q)
    X_BE = station.diagram.GetOutputPort("X_BE_measured").Eval(ctx).GetAsMatrix4()
    assert pose_distance(X_BE, fk_flange(q)) < 1e-9
    # The sensor sits on the camera optical frame: X_BC = X_BE @ X_EC (URDF plant vs MDH FK).
    X_BC = station.diagram.GetOutputPort("X_BC").Eval(ctx).GetAsMatrix4()
    assert pose_distance(X_BC, X_BE @ CellConfig().camera.X_EC) < 1e-6
    rgb = station.diagram.GetOutputPort("color_image").Eval(ctx).data
    assert rgb.shape == (480, 640, 4)


def test_station_hardware_needs_a_client_and_unknown_scenarios_fail():
    with pytest.raises(StationError, match="client"):
        build_station("hardware", CellConfig())
    with pytest.raises(StationError, match="scenario"):
        build_station("gazebo", CellConfig())


def test_station_renders_what_the_trajectory_diagram_renders():
    """The station (SimArm in the loop) and the capture diagram (trajectory straight into the
    geometry) show the same image for the same joints: swapping the arm system is seamless."""
    from pydrake.trajectories import PiecewisePolynomial

    from facewash.io.capture import d435_color_640x480
    from facewash.sim.cell_sim import build_trajectory_diagram, color_from_port

    cfg = CellConfig()
    q = np.array([1.55, 1.58, -1.46, -0.9, -1.78, 1.48])  # a left-anchor-like pose
    traj = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.column_stack([q, q]))
    diagram, _ = build_trajectory_diagram(cfg, d435_color_640x480(), traj)
    ctx = diagram.CreateDefaultContext()
    a = color_from_port(diagram.GetOutputPort("color_image"), ctx)
    station = build_station("sim", cfg)
    sctx = station.diagram.CreateDefaultContext()
    station.diagram.GetInputPort("q_commanded").FixValue(sctx, q)
    b = color_from_port(station.diagram.GetOutputPort("color_image"), sctx)
    assert a.std() > 5  # the head is in view, not an empty background
    np.testing.assert_array_equal(a, b)


def test_capture_through_the_sim_arm_system_is_the_same_capture(tmp_path):
    """simulate_capture with the SimArm LeafSystem in the loop (the hardware-swap path)."""
    from facewash.io.capture import load_capture
    from facewash.sim.noise import DepthNoiseConfig
    from facewash.sim.simulate import SimConfig, simulate_capture
    from facewash.systems.station import sim_arm_factory

    cfg = SimConfig(
        n_frames=3,
        depth_noise=DepthNoiseConfig.none(),
        color_noise=0.0,
        cache_dir=tmp_path / "cache",
    )
    a = load_capture(simulate_capture(tmp_path / "direct", cfg, progress=False))
    b = load_capture(simulate_capture(tmp_path / "arm", cfg, progress=False, arm=sim_arm_factory))
    for fa, fb in zip(a.frames, b.frames, strict=True):
        np.testing.assert_allclose(fa.q, fb.q)
        np.testing.assert_array_equal(a.load_color(fa), b.load_color(fb))
        np.testing.assert_array_equal(a.load_depth_raw(fa), b.load_depth_raw(fb))


def test_station_hardware_scenario_drives_the_arm_simulator_over_tcp(tmp_path):
    """Same ports, real systems: the station streams to the protocol-level arm simulator on
    127.0.0.1 and reports what the arm measures; the camera is a RealSense recording (made by
    the simulator) played back through pyrealsense2."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from facewash.hardware.arm_sim import ArmSimConfig, ArmSimServer
    from facewash.hardware.client import RM65Client
    from facewash.io.capture import load_capture
    from facewash.sim.noise import DepthNoiseConfig
    from facewash.sim.simulate import SimConfig, simulate_capture
    from facewash.systems.realsense_camera import RealSenseCamera

    cap = load_capture(
        simulate_capture(
            tmp_path / "cap",
            SimConfig(
                n_frames=3,
                depth_noise=DepthNoiseConfig.none(),
                bag=True,
                cache_dir=tmp_path / "cache",
            ),
            progress=False,
        )
    )
    q0 = np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])
    q1 = q0 + np.array([0.08, -0.04, 0.06, 0.1, -0.08, 0.15])
    cam = RealSenseCamera(cap.root / "recording.db3", period=0.1)
    with ArmSimServer(config=ArmSimConfig(q_initial=q0)) as sim, RM65Client(*sim.address) as cl:
        station = build_station("hardware", CellConfig(), client=cl, period=0.01, hw_camera=cam)
        try:
            b = DiagramBuilder()
            st = b.AddSystem(station.diagram)
            src = b.AddSystem(
                TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, 0.3], np.c_[q0, q1]))
            )
            b.Connect(src.get_output_port(), st.GetInputPort("q_commanded"))
            d = b.Build()
            simulator = Simulator(d)
            simulator.set_target_realtime_rate(1.0)
            simulator.AdvanceTo(0.4)
            ctx = st.GetMyContextFromRoot(simulator.get_context())
            q_meas = st.GetOutputPort("q_measured").Eval(ctx)
            X_BE = st.GetOutputPort("X_BE_measured").Eval(ctx).GetAsMatrix4()
            rgb = st.GetOutputPort("color_image").Eval(ctx).data[:, :, :3]
        finally:
            station.arm.close()
            cam.close()
        q_arm = sim.q
    assert np.max(np.abs(q_arm - q1)) < 1e-4
    assert np.max(np.abs(q_meas - q1)) < 1e-3
    assert np.linalg.norm(X_BE[:3, 3] - fk_flange(q_meas)[:3, 3]) < 1e-4
    # Played back frames are the capture's frames (one per 0.1 s update: frames 0..2 by 0.4 s).
    np.testing.assert_array_equal(rgb, cap.load_color(cap.frames[-1]))
