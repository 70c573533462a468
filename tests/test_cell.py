"""The Drake cell model: URDF kinematics vs the MDH closed form, frames, inertias, geometry,
and use inside a larger diagram (RgbdSensor driven by MultibodyPositionToGeometryPose)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from facewash.models.cell import CellModelError, add_cell, build_cell, urdf_path
from facewash.models.cell_config import CellConfig, head_pose
from facewash.robot import kinematics
from facewash.robot.rm65 import JOINT_NAMES, LINK_NAMES, Q_LOWER, Q_UPPER, QD_MAX
from facewash.robot.tool import CameraMount, ToolConfig
from facewash.robot.transforms import from_quat_wxyz, look_at, make_pose, rotation_angle


@pytest.fixture(scope="module")
def cd():
    return build_cell(CellConfig(), head_only=False)


def _poses(cd, q):
    cd.cell.set_q(cd.plant_context, q)
    c = cd.cell
    return [
        f.CalcPose(cd.plant_context, c.base_frame).GetAsMatrix4()
        for f in (c.flange_frame, c.tool_frame, c.camera_frame)
    ]


def test_plant_fk_equals_mdh_closed_form(cd):
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = rng.uniform(Q_LOWER, Q_UPPER)
        X_BE, _, _ = _poses(cd, q)
        np.testing.assert_allclose(X_BE, kinematics.fk_flange(q), atol=1e-9, rtol=0)


@pytest.mark.parametrize(
    "q_deg, p, rpy",
    [
        ([0, 0, 0, 0, 0, 0], [0, 0, 0.879], [0, 0, np.pi]),
        ([10, 20, -30, 40, 50, 60], [-0.114778, -0.106489, 0.814645], [0.6189, 0.4457, -1.1279]),
        ([-45, 30, 60, 10, 45, -20], [-0.340229, 0.310275, 0.342080], [-3.0343, 0.7949, -0.4637]),
    ],
)
def test_plant_fk_reference_vectors(cd, q_deg, p, rpy):
    """realman_rm65.md 1.7, RM65-6F rows (printed to 1e-6 m and 1e-4 rad)."""
    X_BE, _, _ = _poses(cd, np.deg2rad(q_deg))
    np.testing.assert_allclose(X_BE[:3, 3], p, atol=1.5e-6)
    from facewash.robot.transforms import from_rpy_zyx

    assert rotation_angle(X_BE[:3, :3].T @ from_rpy_zyx(np.array(rpy))) < 2e-4


def test_plant_fk_real_controller_sample(cd):
    """The UDP push sample of a real 6-axis-force arm (realman_rm65.md 1.7): <= 8 um."""
    q = np.deg2rad(np.array([13434, -69764, 2926, -4742, -45721, -223]) * 1e-3)
    X_BE, _, _ = _poses(cd, q)
    np.testing.assert_allclose(X_BE[:3, 3], [0.578568, 0.127709, 0.345856], atol=1e-5)
    R = from_quat_wxyz(np.array([-23405, 824245, 106348, 555663]) * 1e-6)
    assert rotation_angle(X_BE[:3, :3].T @ R) < 1e-4


def test_tool_and_camera_frames_follow_config():
    tool = ToolConfig(tool_length=0.15, brush_length=0.025, brush_radius=0.018)
    X_EC = make_pose(look_at([0.0, 0.0, 0.0], [0.1, 0.2, 1.0])[:3, :3], [0.06, -0.01, 0.05])
    cd = build_cell(CellConfig(tool=tool, camera=CameraMount(X_EC=X_EC)))
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(Q_LOWER, Q_UPPER)
        X_BE, X_BT, X_BC = _poses(cd, q)
        np.testing.assert_allclose(X_BT, X_BE @ tool.X_ET(), atol=1e-12)
        np.testing.assert_allclose(X_BC, X_BE @ X_EC, atol=1e-12)
        # The d435 body frame is the optical frame too (for an RgbdSensor with X_PB = I).
        X_BD = cd.plant.EvalBodyPoseInWorld(cd.plant_context, cd.cell.camera_body).GetAsMatrix4()
        np.testing.assert_allclose(X_BD, X_BC, atol=1e-12)


def test_brush_face_is_the_tcp(cd):
    """The brush cylinder's far face is centred on {T}; the housing ends at the brush base."""
    c, insp = cd.cell, cd.scene_graph.model_inspector()
    tool = c.config.tool
    (brush,) = c.ids("brush")
    (housing,) = c.ids("housing")
    X_EG = insp.GetPoseInFrame(brush).GetAsMatrix4()
    far_face = X_EG @ np.array([0.0, 0.0, insp.GetShape(brush).length() / 2, 1.0])
    np.testing.assert_allclose(far_face[:3], tool.X_ET()[:3, 3], atol=1e-12)
    assert insp.GetShape(brush).radius() == tool.brush_radius
    X_EH = insp.GetPoseInFrame(housing).GetAsMatrix4()
    end = X_EH @ np.array([0.0, 0.0, insp.GetShape(housing).length() / 2, 1.0])
    assert end[2] == pytest.approx(tool.housing_length, abs=1e-12)


def test_joint_limits_and_names(cd):
    plant = cd.plant
    np.testing.assert_allclose(plant.GetPositionUpperLimits(), Q_UPPER, atol=1e-12)
    np.testing.assert_allclose(plant.GetPositionLowerLimits(), Q_LOWER, atol=1e-12)
    np.testing.assert_allclose(plant.GetVelocityUpperLimits(), QD_MAX, atol=1e-12)
    assert plant.num_positions() == 6
    for i, name in enumerate(JOINT_NAMES):
        assert plant.GetJointByName(name).position_start() == i


def test_inertias_physical_and_mass_matches_spec():
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(urdf_path()))
    plant.Finalize()
    total = 0.0
    for name in LINK_NAMES:
        M = plant.GetBodyByName(name).default_spatial_inertia()
        assert M.IsPhysicallyValid(), name
        I_com = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        ev = np.linalg.eigvalsh(I_com)
        assert ev.min() > 0.0, name
        assert ev[0] + ev[1] >= ev[2], name  # triangle inequality
        total += M.get_mass()
    # [WEB-PARAM] self weight 7.3 kg (RM65-6F); the corrected link_1 COM is used.
    assert total == pytest.approx(7.3, abs=0.05)
    com1 = plant.GetBodyByName("link_1").default_com()
    np.testing.assert_allclose(com1, [0.000491, 0.007803, -0.010744], atol=1e-12)


def test_device_and_camera_inertias_physical(cd):
    for body in (cd.cell.device_body, cd.cell.camera_body):
        M = body.default_spatial_inertia()
        assert M.IsPhysicallyValid() and M.get_mass() > 0.0, body.name()
    # The device COM sits on the tool axis, half way to the brush face.
    com = cd.cell.device_body.default_com()
    np.testing.assert_allclose(com, [0.0, 0.0, cd.cell.config.tool.tool_length / 2], atol=1e-12)


def test_link_geometry_encloses_the_kinematic_skeleton(cd):
    """Points along base -> shoulder -> elbow -> wrist -> flange lie inside the link shapes."""
    c = cd.cell
    arm = set(cd.cell.ids(*LINK_NAMES))
    rng = np.random.default_rng(11)
    for _ in range(10):
        q = rng.uniform(Q_LOWER, Q_UPPER)
        c.set_q(cd.plant_context, q)
        pts = [np.array([0.0, 0.0, 0.02])]
        for name in ("link_2", "link_3", "link_4", "link_6"):
            body = c.plant.GetBodyByName(name, c.arm)
            pts.append(c.plant.EvalBodyPoseInWorld(cd.plant_context, body).translation())
        qo = cd.query_object()
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            for t in np.linspace(0.0, 0.95, 9):
                p = a + t * (b - a)
                d = [r.distance for r in qo.ComputeSignedDistanceToPoint(p, 0.0) if r.id_G in arm]
                assert d and min(d) < -0.005, (q, t, p)


def test_geometry_roles_are_distinguishable(cd):
    roles = set(cd.cell.roles.values())
    assert roles == set(LINK_NAMES) | {"housing", "brush", "camera", "head"}
    insp = cd.scene_graph.model_inspector()
    for g, r in cd.cell.roles.items():
        if r in ("housing", "brush", "camera", "head"):
            assert r in insp.GetName(g)
    assert set(cd.cell.visual_roles.values()) == roles


def test_bad_config_is_rejected(tmp_path):
    with pytest.raises(CellModelError, match="head_mesh"):
        build_cell(CellConfig(head_mesh=tmp_path / "missing.obj"))
    with pytest.raises(CellModelError, match="head_ellipsoid"):
        build_cell(CellConfig(head_ellipsoid=(0.1, -0.1, 0.1)))
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(CellModelError, match="X_BH"):
        build_cell(CellConfig(X_BH=bad))


def _render(config: CellConfig):
    """Render colour/depth/label (64x48) from a camera 0.35 m in front of the head along z_H,
    with the plant poses driven by MultibodyPositionToGeometryPose (the simulation's use)."""
    X_BH = config.X_BH
    p_BH = X_BH[:3, 3]
    X_BC = look_at(p_BH + 0.35 * X_BH[:3, 2], p_BH)
    sols = kinematics.ik_flange(X_BC @ np.linalg.inv(config.camera.X_EC))
    assert sols, "camera pose must be reachable for this test"
    q = sols[0].q

    builder = DiagramBuilder()
    sg = builder.AddSystem(SceneGraph())
    plant = builder.AddSystem(MultibodyPlant(0.0))
    plant.RegisterAsSourceForSceneGraph(sg)
    cell = add_cell(builder, config, plant=plant, scene_graph=sg)
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant))
    builder.Connect(to_pose.get_output_port(), sg.get_source_pose_port(plant.get_source_id()))
    src = builder.AddSystem(ConstantVectorSource(np.asarray(q)))
    builder.Connect(src.get_output_port(), to_pose.get_input_port())
    core = RenderCameraCore(
        "vtk", CameraInfo(64, 48, np.deg2rad(42.0)), ClippingRange(0.01, 3.0), RigidTransform()
    )
    sensor = builder.AddSystem(
        RgbdSensor(
            plant.GetBodyFrameIdOrThrow(cell.camera_body.index()),
            RigidTransform(),
            ColorRenderCamera(core),
            DepthRenderCamera(core, DepthRange(0.05, 2.0)),
        )
    )
    builder.Connect(sg.get_query_output_port(), sensor.query_object_input_port())
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    sctx = sensor.GetMyContextFromRoot(ctx)
    rgb = np.asarray(sensor.color_image_output_port().Eval(sctx).data)[:, :, :3]
    depth = np.asarray(sensor.depth_image_32F_output_port().Eval(sctx).data)[:, :, 0]
    label = np.asarray(sensor.label_image_output_port().Eval(sctx).data)[:, :, 0]
    return rgb, depth, label, cell


def test_rgbd_sensor_on_camera_frame_with_position_driven_plant():
    """An RgbdSensor on the d435 body: centre depth = 0.35 m - c (the ellipsoid's front)."""
    config = CellConfig(X_BH=head_pose(0.75, 0.0, 0.37))
    rgb, depth, label, cell = _render(config)
    c_front = config.head_ellipsoid[2]
    assert depth[24, 32] == pytest.approx(0.35 - c_front, abs=2e-3)
    assert label[24, 32] == int(cell.head_body.index())
    head = label == int(cell.head_body.index())
    # Silhouette ~ pi * (f a / d) * (f b / d) px with f = 24 / tan(21 deg) = 62.5 px: ~26 %.
    assert 0.2 < np.mean(head) < 0.4
    # Taller than wide: y_H (0.11 m) maps to the image vertical, x_H (0.075 m) horizontal.
    rows, cols = np.nonzero(head)
    assert np.ptp(rows) > 1.3 * np.ptp(cols)
    # Skin colour (lit): red > green > blue.
    r, g, b = (int(v) for v in rgb[24, 32])
    assert r > g > b


def _quad_obj(path, with_mtl: bool) -> None:
    """A 0.3 m square at z_H = 0.1 facing +z_H, with texture coordinates."""
    head = "mtllib m.mtl\nusemtl mat\n" if with_mtl else ""
    path.write_text(
        head
        + "v -0.15 -0.15 0.1\nv 0.15 -0.15 0.1\nv 0.15 0.15 0.1\nv -0.15 0.15 0.1\n"
        + "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1 4/4/1\n"
    )


def test_head_mesh_texture_and_own_materials_render(tmp_path):
    import cv2

    red = np.zeros((8, 8, 3), np.uint8)
    red[:, :, 2] = 255  # BGR
    green = np.zeros((8, 8, 3), np.uint8)
    green[:, :, 1] = 255
    cv2.imwrite(str(tmp_path / "red.png"), red)
    cv2.imwrite(str(tmp_path / "green.png"), green)
    (tmp_path / "m.mtl").write_text("newmtl mat\nKd 1 1 1\nmap_Kd red.png\n")
    _quad_obj(tmp_path / "own.obj", with_mtl=True)
    _quad_obj(tmp_path / "bare.obj", with_mtl=False)
    X_BH = head_pose(0.75, 0.0, 0.37)
    rgb, depth, _, _ = _render(CellConfig(X_BH=X_BH, head_mesh=tmp_path / "own.obj"))
    assert depth[24, 32] == pytest.approx(0.25, abs=2e-3)
    assert rgb[24, 32].tolist() == [255, 0, 0]  # the OBJ's own material (textures are unlit)
    rgb, _, _, _ = _render(
        CellConfig(X_BH=X_BH, head_mesh=tmp_path / "bare.obj", head_texture=tmp_path / "green.png")
    )
    assert rgb[24, 32].tolist() == [0, 255, 0]
