"""Perception on synthetic ray-cast captures: registration, fusion, hand-eye, landmarks, I/O.

The capture is the MediaPipe canonical face (metres) ray-cast with Open3D, with depth noise,
a background plane, a 1.5 mm / 0.4 deg hand-eye error and 0.1 mm flange noise; truth.json holds
the true camera poses, so every accuracy number is checked against ground truth.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from facewash.io.capture import load_capture, load_truth
from facewash.io.recon_io import ReconIOError, load_reconstruction, save_reconstruction
from facewash.perception.config import (
    FusionConfig,
    ReconConfig,
    ReconConfigError,
    RegistrationConfig,
)
from facewash.perception.evaluate import evaluate, true_camera_poses
from facewash.perception.fusion import VoxelAccumulator
from facewash.perception.handeye import solve_robot_world_hand_eye
from facewash.perception.landmarks import lift_landmarks_view, select_best_view
from facewash.perception.pipeline import reconstruct
from facewash.perception.rgbd import backproject, project
from facewash.perception.synthetic import SynthConfig, synth_capture
from facewash.robot.transforms import invert, make_pose, rotation_angle

SMALL = SynthConfig(n_frames=12, seed=3)


@pytest.fixture(scope="session")
def synth_dir(tmp_path_factory):
    return synth_capture(tmp_path_factory.mktemp("synth") / "cap", SMALL)


@pytest.fixture(scope="session")
def recon_model(synth_dir):
    return reconstruct(synth_dir, ReconConfig(registration=RegistrationConfig(method="model")))


def _cam_errors(recon, truth):
    tc = true_camera_poses(truth)
    return np.array(
        [
            np.linalg.norm((invert(tc[i]) @ np.array(recon.info["X_BC"][i]))[:3, 3])
            for i in range(len(tc))
        ]
    )


def test_backproject_project_roundtrip():
    from facewash.io.capture import CameraIntrinsics

    intr = CameraIntrinsics(8, 6, 10.0, 11.0, 3.5, 2.5)
    d = np.full((6, 8), 0.5, np.float32)
    d[0, 0] = np.nan
    d[1, 1] = 2.0
    pts, _, idx = backproject(d, intr, depth_max=1.0)
    assert len(pts) == 46 and 0 not in idx and 9 not in idx
    uv = project(intr, pts)
    np.testing.assert_allclose(uv[:, 0], idx % 8, atol=1e-9)
    np.testing.assert_allclose(uv[:, 1], idx // 8, atol=1e-9)


def test_voxel_accumulator_averages_observations():
    acc = VoxelAccumulator(0.01)
    rng = np.random.default_rng(0)
    p = np.array([[0.005, 0.005, 0.005], [0.105, 0.005, 0.005]])
    for _ in range(50):
        acc.add(p + rng.normal(scale=0.0005, size=p.shape), camera_position=np.zeros(3))
    assert len(acc) >= 2
    main = acc.count >= 10
    np.testing.assert_allclose(acc.points(main), p, atol=0.0004)
    assert acc.count[main].sum() > 90


def test_handeye_recovers_known_transform():
    rng = np.random.default_rng(1)
    from scipy.spatial.transform import Rotation

    X_EC = make_pose(Rotation.from_rotvec([0.01, -0.02, 0.005]).as_matrix(), [0.07, 0.01, 0.05])
    X_BW = make_pose(Rotation.from_rotvec([0.0, 0.01, 0.0]).as_matrix(), [0.002, -0.001, 0.003])
    X_BE, X_WC = [], []
    for _ in range(20):
        E = make_pose(
            Rotation.from_rotvec(rng.normal(scale=0.4, size=3)).as_matrix(),
            rng.normal(size=3) * 0.1,
        )
        X_BE.append(E)
        X_WC.append(invert(X_BW) @ E @ X_EC)
    X_EC0 = X_EC @ make_pose(
        Rotation.from_rotvec([0.004, 0.003, -0.002]).as_matrix(), [0.0015, -0.001, 0.001]
    )
    # exact, independent data (the default n_independent=1 models path-correlated ICP drift)
    he = solve_robot_world_hand_eye(X_BE, X_WC, X_EC0, np.eye(4), n_independent=len(X_BE))
    assert he.ok
    D = invert(X_EC) @ he.X_EC
    # exact data: only the weak prior on X_EC0 biases the answer (< 0.1 mm, 0.01 deg)
    assert np.linalg.norm(D[:3, 3]) < 1e-4 and rotation_angle(D[:3, :3]) < 2e-4


def test_model_registration_is_accurate_and_corrects_handeye(synth_dir, recon_model):
    truth = load_truth(synth_dir)
    rep = recon_model.frame_reports
    assert all(r["valid"] for r in rep), [r["reason"] for r in rep if not r["valid"]]
    assert all(r["fitness"] > 0.8 and r["rmse"] < 0.002 for r in rep[1:])
    err = _cam_errors(recon_model, truth)
    assert err.max() < 0.0025, err
    ev = evaluate(recon_model, truth)
    assert ev["cloud"]["rms"] < 0.0012, ev["cloud"]
    # The hand-eye rotation error (0.4 deg in the capture) is estimated away.
    X_true = np.array(truth.raw["T_flange_camera_true"])
    D = invert(X_true) @ np.array(recon_model.info["X_EC_estimated"])
    D0 = invert(X_true) @ load_capture(synth_dir).X_EC
    assert rotation_angle(D[:3, :3]) < 0.5 * rotation_angle(D0[:3, :3])
    # Everything is cropped to the head: no background-plane points survive.
    p_H = (recon_model.points_B - truth.X_BH[:3, 3]) @ truth.X_BH[:3, :3]
    assert p_H[:, 2].min() > -0.06


def test_normals_point_outward(recon_model):
    # Outward = towards the cameras: for a face, mostly along the anchors' -z_C.
    z_front = recon_model.anchors["front"].X_BC[:3, 2]
    frac = np.mean(recon_model.normals_B @ -z_front > 0)
    assert frac > 0.97
    np.testing.assert_allclose(np.linalg.norm(recon_model.normals_B, axis=1), 1.0, atol=1e-6)


def test_model_beats_chain_and_arm(synth_dir, recon_model):
    truth = load_truth(synth_dir)
    cap = load_capture(synth_dir)
    chain = reconstruct(
        cap, ReconConfig(registration=RegistrationConfig(method="chain", anchoring="front"))
    )
    arm = reconstruct(cap, ReconConfig(registration=RegistrationConfig(method="arm")))
    rms = {
        k: evaluate(r, truth)["cloud"]["rms"]
        for k, r in (("model", recon_model), ("chain", chain), ("arm", arm))
    }
    assert rms["model"] < rms["arm"], rms
    assert rms["model"] < rms["chain"], rms
    assert np.median(_cam_errors(recon_model, truth)) < np.median(_cam_errors(arm, truth))


def test_bad_frame_is_dropped_and_logged(synth_dir, tmp_path):
    doc = json.loads((synth_dir / "capture.json").read_text())
    X = np.array(doc["frames"][5]["T_base_flange"])
    X[:3, 3] += [0.03, 0.0, 0.0]  # the arm "reports" a pose 3 cm off
    doc["frames"][5]["T_base_flange"] = X.tolist()
    for sub in ("color", "depth"):
        (tmp_path / sub).symlink_to(synth_dir / sub)
    (tmp_path / "capture.json").write_text(json.dumps(doc))
    r = reconstruct(tmp_path, ReconConfig())
    bad = [x for x in r.frame_reports if not x["valid"]]
    assert [x["index"] for x in bad] == [5]
    assert "arm motion" in bad[0]["reason"] or "fitness" in bad[0]["reason"]
    assert r.info["frames_dropped"] == [5]
    err = _cam_errors(r, load_truth(synth_dir))
    assert np.delete(err, 5).max() < 0.003


def test_landmark_lifting_on_true_pixels(synth_dir, recon_model):
    """With the true landmark pixels the lifted 3D landmarks lie within ~1 mm of the truth:
    this isolates the 2D->3D step from Face Mesh's own pixel error."""
    truth = load_truth(synth_dir)
    tc = true_camera_poses(truth)
    cap = load_capture(synth_dir)
    views = []
    for name, a in recon_model.anchors.items():
        i = cap.anchors()[name].index
        X_CB = invert(tc[i])
        uv = project(a.intrinsics, truth.landmarks_B @ X_CB[:3, :3].T + X_CB[:3, 3])
        views.append(
            lift_landmarks_view(
                name, uv, a.X_BC, a.intrinsics, recon_model.points_B, recon_model.normals_B
            )
        )
    p, names = select_best_view(views)
    err = np.linalg.norm(p - truth.landmarks_B, axis=1)
    ok = np.isfinite(err)
    assert ok.mean() > 0.9
    assert np.median(err[ok]) < 0.0015
    # The canonical mesh's mouth is a hole: the inner-lip landmarks sit on its rim, where the
    # 3 px neighbourhood mixes both lips. Everywhere else p95 must be < 4 mm.
    from facewash.perception.evaluate import landmark_areas

    mouth = np.zeros(468, bool)
    mouth[landmark_areas()["mouth"]] = True
    assert np.percentile(err[ok & ~mouth], 95) < 0.004
    assert np.median(err[ok & mouth]) < 0.008
    assert {"front", "left", "right"} <= set(n for n in names if n)


def test_recon_roundtrip_and_refuses_nonempty(recon_model, tmp_path):
    out = save_reconstruction(recon_model, tmp_path / "r")
    back = load_reconstruction(out)
    np.testing.assert_allclose(back.points_B, recon_model.points_B, atol=1e-9)
    np.testing.assert_allclose(back.normals_B, recon_model.normals_B, atol=1e-6)
    assert np.array_equal(np.isnan(back.landmarks_B), np.isnan(recon_model.landmarks_B))
    for k, a in recon_model.anchors.items():
        np.testing.assert_allclose(back.anchors[k].X_BC, a.X_BC)
        assert back.anchors[k].color.shape == a.color.shape
    doc = json.loads((out / "landmarks.json").read_text())
    assert doc["format"] == "facewash.landmarks/1" and doc["frame"] == "base"
    assert len(doc["points"]) == 468 and len(doc["view"]) == 468
    before = (out / "face.ply").read_bytes()
    with pytest.raises(FileExistsError):
        save_reconstruction(recon_model, out)
    assert (out / "face.ply").read_bytes() == before
    (out / "landmarks.json").write_text('{"format": "facewash.landmarks/1", "frame": "camera"}')
    with pytest.raises(ReconIOError, match="landmarks.json.*frame"):
        load_reconstruction(out)


def test_config_rejects_bad_values():
    with pytest.raises(ReconConfigError, match="registration"):
        RegistrationConfig(method="icp")
    with pytest.raises(ReconConfigError, match="voxel_size"):
        FusionConfig(voxel_size=0.0)


def test_face_oval_constant_matches_mediapipe():
    from mediapipe.python.solutions.face_mesh_connections import FACEMESH_FACE_OVAL

    from facewash.perception.evaluate import FACE_OVAL

    assert sorted(FACE_OVAL) == sorted({i for e in FACEMESH_FACE_OVAL for i in e})
