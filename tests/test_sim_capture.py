"""End-to-end simulated captures: Drake rendering + real MediaPipe on the rendered anchors."""

from __future__ import annotations

import json

import mediapipe as mp
import numpy as np
import open3d as o3d
import pytest

from facewash.io.capture import load_capture, load_truth
from facewash.models.cell_config import head_pose
from facewash.robot.transforms import invert, rotation_angle, transform_points
from facewash.sim.noise import DepthNoiseConfig
from facewash.sim.simulate import SimConfig, SimError, parse_head_pose, simulate_capture


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("sim_cache")


@pytest.fixture(scope="module")
def capture_dir(tmp_path_factory, cache):
    out = tmp_path_factory.mktemp("cap") / "capture"
    return simulate_capture(out, SimConfig(n_frames=9, seed=3, cache_dir=cache), progress=False)


@pytest.fixture(scope="module")
def face_mesh():
    with mp.solutions.face_mesh.FaceMesh(
        static_image_mode=True, max_num_faces=3, refine_landmarks=False
    ) as fm:
        yield fm


def _mesh_scene(path):
    V, F = [], []
    for line in path.read_text().splitlines():
        s = line.split()
        if s and s[0] == "v":
            V.append([float(x) for x in s[1:4]])
        elif s and s[0] == "f":
            F.append([int(t.split("/")[0]) - 1 for t in s[1:4]])
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(np.array(V, np.float32), np.array(F, np.uint32))
    return scene


def test_capture_validates_and_has_three_anchors(capture_dir):
    cap = load_capture(capture_dir)
    assert len(cap.frames) == 9
    anchors = cap.anchors()
    assert set(anchors) == {"left", "front", "right"}
    assert anchors["left"].index == 0 and anchors["right"].index == 8
    t = np.array([f.t for f in cap.frames])
    assert np.all(np.diff(t) > 0)
    truth = load_truth(capture_dir)
    assert truth.landmarks_B.shape == (468, 3)
    raw = json.loads((capture_dir / "capture.json").read_text())
    assert raw["source"] == "facewash.sim"


def test_reported_calibration_is_off_by_the_configured_error(capture_dir):
    cap, truth = load_capture(capture_dir), load_truth(capture_dir)
    X_EC_true = np.array(truth.raw["T_flange_camera_true"])
    d = invert(X_EC_true) @ cap.X_EC
    print(
        f"hand-eye error {np.linalg.norm(d[:3, 3]) * 1e3:.3f} mm, "
        f"{np.rad2deg(rotation_angle(d[:3, :3])):.3f} deg"
    )
    assert np.linalg.norm(d[:3, 3]) == pytest.approx(0.0015, rel=1e-6)
    assert np.rad2deg(rotation_angle(d[:3, :3])) == pytest.approx(0.4, rel=1e-4)
    errs = []
    for f, ft in zip(cap.frames, truth.raw["frames_true"], strict=True):
        e = invert(np.array(ft["T_base_flange"])) @ f.X_BE
        errs.append(np.linalg.norm(e[:3, 3]))
        assert np.allclose(f.q, ft["q"])
    assert 0 < np.mean(errs) < 5e-4  # ~0.1 mm RMS noise on the reported flange poses


def test_mediapipe_finds_one_face_where_the_true_landmarks_project(capture_dir, face_mesh):
    cap, truth = load_capture(capture_dir), load_truth(capture_dir)
    K = cap.camera
    for name, f in cap.anchors().items():
        res = face_mesh.process(cap.load_color(f))
        n = len(res.multi_face_landmarks or [])
        assert n == 1, f"{name}: MediaPipe found {n} faces"
        det = np.array(
            [
                [p.x * K.width - 0.5, p.y * K.height - 0.5]
                for p in res.multi_face_landmarks[0].landmark
            ]
        )
        X_BC = np.array(truth.raw["frames_true"][f.index]["T_base_camera"])
        p_C = transform_points(invert(X_BC), truth.landmarks_B)
        proj = np.stack(
            [K.fx * p_C[:, 0] / p_C[:, 2] + K.cx, K.fy * p_C[:, 1] / p_C[:, 2] + K.cy], 1
        )
        # Compare where the landmark is visible: its depth matches the rendered depth there
        # (hidden contour points are guessed by MediaPipe, not seen).
        d = cap.load_depth(f)
        ui = np.clip(np.round(proj).astype(int), 0, [K.width - 1, K.height - 1])
        dz = d[ui[:, 1], ui[:, 0]]
        with np.errstate(invalid="ignore"):
            vis = np.isfinite(dz) & (p_C[:, 2] < dz + 0.004)
        e = np.linalg.norm(det - proj, axis=1)[vis]
        print(
            f"{name}: {vis.sum()} visible landmarks, reprojection vs MediaPipe median "
            f"{np.median(e):.2f} px, p90 {np.percentile(e, 90):.2f} px, max {e.max():.2f} px"
        )
        assert vis.sum() > 250
        assert np.median(e) < 5.0
        assert np.percentile(e, 90) < 12.0


def test_back_projected_depth_lies_on_the_true_surface(capture_dir):
    cap, truth = load_capture(capture_dir), load_truth(capture_dir)
    scene = _mesh_scene(truth.mesh_path)
    K = cap.camera
    X_HB = invert(truth.X_BH)
    for name, f in cap.anchors().items():
        d = cap.load_depth(f)
        v, u = np.nonzero(np.isfinite(d))
        z = d[v, u]
        assert 0.2 < np.median(z) < 0.5, f"{name}: camera-to-head depth {np.median(z)} m"
        assert 0.15 < len(z) / d.size < 0.6
        p_C = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], 1)
        X_BC = np.array(truth.raw["frames_true"][f.index]["T_base_camera"])
        p_H = transform_points(X_HB @ X_BC, p_C).astype(np.float32)
        dist = scene.compute_distance(o3d.core.Tensor(p_H)).numpy()
        print(
            f"{name}: depth-to-true-surface median {np.median(dist) * 1e3:.2f} mm, "
            f"p90 {np.percentile(dist, 90) * 1e3:.2f} mm"
        )
        # Noise ~1 mm at 0.3 m (+0.3 mm quantisation): median |error| ~0.7 sigma.
        assert np.median(dist) < 1.2e-3
        assert np.percentile(dist, 90) < 3.0e-3


def test_another_head_pose_gives_another_valid_capture(tmp_path, cache, capture_dir, face_mesh):
    """Another pose, a deformed head, no noise: valid, different, depth exactly on the mesh."""
    X_BH = head_pose(0.50, 0.04, 0.39, np.deg2rad(10.0), np.deg2rad(5.0))
    out = simulate_capture(
        tmp_path / "cap2",
        SimConfig(
            X_BH=X_BH,
            n_frames=5,
            seed=4,
            depth_noise=DepthNoiseConfig.none(),
            color_noise=0.0,
            head_deform=1.0,
            cache_dir=cache,
        ),
        progress=False,
    )
    cap, truth = load_capture(out), load_truth(out)
    assert len(cap.frames) == 5
    np.testing.assert_allclose(truth.X_BH, X_BH)
    first = load_truth(capture_dir)
    assert np.linalg.norm(truth.landmarks_B - first.landmarks_B, axis=1).min() > 0.01
    assert truth.raw["head"]["deform"] == 1.0
    for name, f in cap.anchors().items():
        res = face_mesh.process(cap.load_color(f))
        assert len(res.multi_face_landmarks or []) == 1, name
    # Noise-free depth on the true surface to quantisation level.
    scene = _mesh_scene(truth.mesh_path)
    f = cap.anchors()["front"]
    d = cap.load_depth(f)
    v, u = np.nonzero(np.isfinite(d))
    z = d[v, u]
    K = cap.camera
    p_C = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], 1)
    X_BC = np.array(truth.raw["frames_true"][f.index]["T_base_camera"])
    p_H = transform_points(invert(truth.X_BH) @ X_BC, p_C).astype(np.float32)
    dist = scene.compute_distance(o3d.core.Tensor(p_H)).numpy()
    print(f"noise-free: depth-to-surface median {np.median(dist) * 1e3:.3f} mm")
    assert np.median(dist) < 0.4e-3


def test_output_folder_is_never_overwritten(tmp_path, cache):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not empty"):
        simulate_capture(out, SimConfig(n_frames=3, cache_dir=cache), progress=False)
    assert (out / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_bad_settings_name_the_field():
    with pytest.raises(SimError, match="n_frames"):
        SimConfig(n_frames=1)
    with pytest.raises(SimError, match="head-pose"):
        parse_head_pose("0.5,0.1")
    X = parse_head_pose("0.5,0.0,0.4,10,5")
    np.testing.assert_allclose(X, head_pose(0.5, 0.0, 0.4, np.deg2rad(10), np.deg2rad(5)))
