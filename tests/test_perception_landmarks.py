"""Face Mesh detection conventions and mirror averaging, with real MediaPipe inference on the
sim's source photo and on a small simulated capture (true camera poses from truth.json)."""

from __future__ import annotations

import numpy as np
import pytest

from facewash.perception.evaluate import FACE_OVAL, _canonical
from facewash.perception.facemesh import MIRROR, detect_landmarks_px


@pytest.fixture(scope="module")
def photo():
    import skimage.data

    return skimage.data.astronaut()


def test_mirror_indices_pair_left_and_right():
    assert MIRROR.shape == (468,)
    assert np.array_equal(MIRROR[MIRROR], np.arange(468))  # an involution
    v = _canonical()[:468]
    assert np.allclose(v[MIRROR], v * [-1, 1, 1], atol=1e-3)
    # outer eye corners, mouth corners, cheek outline; nose tip and chin on the midline
    for a, b in ((33, 263), (61, 291), (234, 454)):
        assert MIRROR[a] == b and MIRROR[b] == a
    assert MIRROR[1] == 1 and MIRROR[152] == 152


def test_pixel_convention(photo):
    """Shifting the image moves the detections by as much (Face Mesh jitters by up to ~0.6 px,
    so over several shifts), and the pixel-centre convention (u = x W - 0.5) makes the plain
    detector nearly mirror-symmetric: with u = x W instead, a mirrored image's detections
    mapped back (W - 1 - u) would sit 1 px to the left."""
    a = detect_landmarks_px(photo, flip_average=False)
    shifts = np.arange(1, 5)
    du = []
    for k in shifts:
        shifted = np.empty_like(photo)
        shifted[:, k:], shifted[:, :k] = photo[:, :-k], photo[:, :1]
        du.append(np.median(detect_landmarks_px(shifted, flip_average=False)[:, 0] - a[:, 0]))
    slope, offset = np.polyfit(shifts, du, 1)
    assert abs(slope - 1.0) < 0.2 and abs(offset) < 0.6
    m = detect_landmarks_px(np.ascontiguousarray(photo[:, ::-1]), flip_average=False)
    back = photo.shape[1] - 1 - m[MIRROR, 0]
    assert abs(np.median(back - a[:, 0])) < 0.4  # measured -0.15


def test_flip_average_is_exactly_mirror_equivariant(photo):
    a = detect_landmarks_px(photo)
    m = detect_landmarks_px(np.ascontiguousarray(photo[:, ::-1]))
    back = m[MIRROR].copy()
    back[:, 0] = photo.shape[1] - 1 - back[:, 0]
    assert np.allclose(back, a, atol=1e-3)
    # while the plain detector is not (sub-pixel, but systematic)
    a0 = detect_landmarks_px(photo, flip_average=False)
    m0 = detect_landmarks_px(np.ascontiguousarray(photo[:, ::-1]), flip_average=False)
    back0 = m0[MIRROR].copy()
    back0[:, 0] = photo.shape[1] - 1 - back0[:, 0]
    assert np.max(np.abs(back0 - a0)) > 0.05


def test_no_face_gives_none():
    assert detect_landmarks_px(np.full((240, 320, 3), 128, np.uint8)) is None
    with pytest.raises(ValueError, match="RGB"):
        detect_landmarks_px(np.zeros((240, 320), np.uint8))


@pytest.fixture(scope="module")
def small_capture(tmp_path_factory):
    from facewash.models.cell_config import head_pose
    from facewash.sim.simulate import SimConfig, simulate_capture

    out = tmp_path_factory.mktemp("lmcap") / "cap"
    # a seed and head pose that bench/perception.py does not use
    cfg = SimConfig(X_BH=head_pose(yaw=np.radians(-8.0)), seed=11, n_frames=8)
    return simulate_capture(out, cfg, progress=False)


def test_mirror_average_reduces_the_horizontal_bias_on_renders(small_capture):
    """The renders' detections sit right (+u) of the true landmark projections (Face Mesh
    drifts with the face's image size; the sim's truth is Face Mesh on a smaller photo face).
    Mirror averaging must shrink that offset and not worsen the pixel error."""
    from facewash.io.capture import load_capture, load_truth
    from facewash.perception.evaluate import true_camera_poses
    from facewash.perception.rgbd import project
    from facewash.robot.transforms import invert, transform_points

    cap, truth = load_capture(small_capture), load_truth(small_capture)
    X_true = true_camera_poses(truth)
    inner = np.ones(468, bool)
    inner[list(FACE_OVAL)] = False
    res = {False: [], True: []}
    for fr in cap.frames:
        img = cap.load_color(fr)
        t = project(cap.camera, transform_points(invert(X_true[fr.index]), truth.landmarks_B))
        for flip in res:
            uv = detect_landmarks_px(img, flip_average=flip)
            assert uv is not None, f"frame {fr.index}: no face"
            res[flip].append((uv - t)[inner])
    direct, mirror = np.concatenate(res[False]), np.concatenate(res[True])
    du_direct, du_mirror = np.median(direct[:, 0]), np.median(mirror[:, 0])
    err_direct = np.median(np.linalg.norm(direct, axis=1))
    err_mirror = np.median(np.linalg.norm(mirror, axis=1))
    assert du_direct > 0.3  # the bias is there (measured +0.6..+1.0 px on the bench captures)
    assert abs(du_mirror) < 0.7 * abs(du_direct)
    assert err_mirror < err_direct + 0.05
    assert err_mirror < 3.5  # px, measured ~2.4-2.7 on the bench captures
