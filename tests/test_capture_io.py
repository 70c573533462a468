"""load_capture / load_truth: one test per kind of bad capture, each must name file and field."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from facewash.io.capture import (
    CameraIntrinsics,
    CaptureError,
    CaptureWriter,
    load_capture,
    load_truth,
    write_truth,
)
from facewash.robot.transforms import make_pose

W, H = 32, 24
CAM = CameraIntrinsics(W, H, 30.0, 30.0, 15.5, 11.5)


def _write(root: Path, n: int = 4) -> Path:
    w = CaptureWriter(root, CAM, make_pose(p=[0.075, 0.0, 0.045]))
    anchors = {0: "left", 1: "front", n - 1: "right"}
    for i in range(n):
        rgb = np.full((H, W, 3), 40 * i, np.uint8)
        depth = np.full((H, W), 350 + i, np.uint16)
        w.add(rgb, depth, 0.1 * i, make_pose(p=[0.3, 0.01 * i, 0.4]), np.zeros(6), anchors.get(i))
    w.close()
    return root


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    return _write(tmp_path_factory.mktemp("cap") / "good")


@pytest.fixture
def cap(good, tmp_path) -> Path:
    dst = tmp_path / "cap"
    shutil.copytree(good, dst)
    return dst


def _edit(cap: Path, fn) -> Path:
    p = cap / "capture.json"
    doc = json.loads(p.read_text())
    fn(doc)
    p.write_text(json.dumps(doc))
    return cap


def test_good_capture_loads(good):
    c = load_capture(good)
    assert len(c.frames) == 4 and set(c.anchors()) == {"left", "front", "right"}
    assert c.load_color(c.frames[2]).shape == (H, W, 3)
    d = c.load_depth(c.frames[2])
    assert d.dtype == np.float32 and abs(float(d[0, 0]) - 0.352) < 1e-6
    np.testing.assert_allclose(c.frames[3].X_BE[:3, 3], [0.3, 0.03, 0.4])
    assert load_capture(good / "capture.json").root == good


def test_missing_directory_and_json(tmp_path):
    with pytest.raises(CaptureError, match="does not exist"):
        load_capture(tmp_path / "nope")
    with pytest.raises(CaptureError, match="capture.json.*missing"):
        load_capture(tmp_path)


def test_bad_json(cap):
    (cap / "capture.json").write_text('{"format": "facewash.capture/1", ')
    with pytest.raises(CaptureError, match="capture.json.*not valid JSON"):
        load_capture(cap)


def test_wrong_format_tag(cap):
    _edit(cap, lambda d: d.update(format="facewash.capture/2"))
    with pytest.raises(CaptureError, match="capture.json.*'format'"):
        load_capture(cap)


def test_absent_color_image(cap):
    (cap / "color" / "000002.png").unlink()
    with pytest.raises(CaptureError, match=r"frames\[2\].*color image.*000002.png"):
        load_capture(cap)


def test_absent_depth_image(cap):
    (cap / "depth" / "000001.png").unlink()
    with pytest.raises(CaptureError, match=r"frames\[1\].*depth image.*000001.png"):
        load_capture(cap)


def test_no_frames(cap):
    _edit(cap, lambda d: d.update(frames=[]))
    with pytest.raises(CaptureError, match="capture.json.*'frames'"):
        load_capture(cap)


def test_missing_image_path_field(cap):
    _edit(cap, lambda d: d["frames"][0].pop("depth"))
    with pytest.raises(CaptureError, match=r"frames\[0\].*'depth'"):
        load_capture(cap)


def test_wrong_color_size(cap):
    cv2.imwrite(str(cap / "color" / "000003.png"), np.zeros((H, W + 2, 3), np.uint8))
    with pytest.raises(CaptureError, match=r"color.*000003.png.*34x24.*32x24"):
        load_capture(cap)


def test_wrong_depth_size(cap):
    cv2.imwrite(str(cap / "depth" / "000000.png"), np.zeros((H - 1, W), np.uint16))
    with pytest.raises(CaptureError, match=r"depth.*000000.png.*32x23"):
        load_capture(cap)


def test_depth_not_16_bit(cap):
    cv2.imwrite(str(cap / "depth" / "000002.png"), np.zeros((H, W), np.uint8))
    with pytest.raises(CaptureError, match=r"000002.png.*16-bit"):
        load_capture(cap)


def test_color_not_rgb(cap):
    cv2.imwrite(str(cap / "color" / "000001.png"), np.zeros((H, W), np.uint8))
    with pytest.raises(CaptureError, match=r"000001.png.*8-bit RGB"):
        load_capture(cap)


def test_unreadable_image(cap):
    (cap / "depth" / "000001.png").write_bytes(b"not a png")
    with pytest.raises(CaptureError, match=r"000001.png.*cannot read depth"):
        load_capture(cap)


def test_images_not_checked_when_asked(cap):
    cv2.imwrite(str(cap / "depth" / "000002.png"), np.zeros((H, W), np.uint8))
    c = load_capture(cap, check_images=False)
    with pytest.raises(CaptureError, match="16-bit"):
        c.load_depth(c.frames[2])


def test_non_orthonormal_flange_pose(cap):
    def f(d):
        X = np.array(d["frames"][1]["T_base_flange"])
        X[:3, :3] *= 1.1
        d["frames"][1]["T_base_flange"] = X.tolist()

    _edit(cap, f)
    with pytest.raises(CaptureError, match=r"frames\[1\].T_base_flange.*rigid"):
        load_capture(cap)


def test_reflection_pose_rejected(cap):
    _edit(cap, lambda d: d["frames"][0].update(T_base_flange=np.diag([1, 1, -1, 1.0]).tolist()))
    with pytest.raises(CaptureError, match=r"frames\[0\].T_base_flange.*det \+1"):
        load_capture(cap)


def test_non_orthonormal_hand_eye(cap):
    _edit(
        cap,
        lambda d: d.update(
            T_flange_camera=[[1, 0.2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
        ),
    )
    with pytest.raises(CaptureError, match="T_flange_camera.*rigid"):
        load_capture(cap)


def test_pose_wrong_shape(cap):
    _edit(cap, lambda d: d["frames"][2].update(T_base_flange=[[1, 0, 0], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(CaptureError, match=r"frames\[2\].T_base_flange.*4x4"):
        load_capture(cap)


def test_missing_hand_eye(cap):
    _edit(cap, lambda d: d.pop("T_flange_camera"))
    with pytest.raises(CaptureError, match="T_flange_camera"):
        load_capture(cap)


def test_missing_flange_pose(cap):
    _edit(cap, lambda d: d["frames"][3].pop("T_base_flange"))
    with pytest.raises(CaptureError, match=r"frames\[3\].*'T_base_flange'"):
        load_capture(cap)


def test_no_anchor(cap):
    _edit(cap, lambda d: d["frames"][1].update(anchor=None))
    with pytest.raises(CaptureError, match=r"capture.json.*anchor.*front"):
        load_capture(cap)


def test_duplicate_anchor(cap):
    _edit(cap, lambda d: d["frames"][2].update(anchor="left"))
    with pytest.raises(CaptureError, match=r"frames\[2\].*duplicate anchor 'left'.*frames\[0\]"):
        load_capture(cap)


def test_unknown_anchor_name(cap):
    _edit(cap, lambda d: d["frames"][2].update(anchor="top"))
    with pytest.raises(CaptureError, match=r"frames\[2\].*anchor.*'top'"):
        load_capture(cap)


@pytest.mark.parametrize("field", ["fx", "fy", "cx", "cy", "width", "height", "depth_scale"])
def test_missing_camera_field(cap, field):
    _edit(cap, lambda d: d["camera"].pop(field))
    with pytest.raises(CaptureError, match=f"capture.json.*camera.*'{field}'"):
        load_capture(cap)


def test_bad_camera_values(cap):
    _edit(cap, lambda d: d["camera"].update(fx=-1.0))
    with pytest.raises(CaptureError, match="camera.*'fx'.*positive"):
        load_capture(cap)
    _edit(cap, lambda d: d["camera"].update(fx=600.0, distortion=[0, 0]))
    with pytest.raises(CaptureError, match="camera.distortion"):
        load_capture(cap)


def test_missing_time_and_time_backwards(cap):
    _edit(cap, lambda d: d["frames"][1].pop("t"))
    with pytest.raises(CaptureError, match=r"frames\[1\].*'t'"):
        load_capture(cap)
    _edit(cap, lambda d: d["frames"][1].update(t=5.0))
    with pytest.raises(CaptureError, match=r"frames\[2\].*backwards"):
        load_capture(cap)


def test_bad_joint_vector(cap):
    _edit(cap, lambda d: d["frames"][0].update(q=[0, 0, 0]))
    with pytest.raises(CaptureError, match=r"frames\[0\].*'q'"):
        load_capture(cap)


def test_writer_refuses_non_empty_folder(good):
    before = (good / "capture.json").read_text()
    with pytest.raises(FileExistsError, match="not empty"):
        CaptureWriter(good, CAM, np.eye(4))
    assert (good / "capture.json").read_text() == before


def test_writer_rejects_bad_frames(tmp_path):
    w = CaptureWriter(tmp_path / "w", CAM, np.eye(4))
    with pytest.raises(ValueError, match="depth"):
        w.add(np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.float32), 0, np.eye(4))
    with pytest.raises(ValueError, match="rigid"):
        w.add(np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint16), 0, 2 * np.eye(4))
    with pytest.raises(ValueError, match="extra field 'frames'"):
        w.close(extra={"frames": []})


def test_truth_roundtrip_and_errors(cap):
    (cap / "head.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    lm = np.random.default_rng(0).normal(size=(468, 3))
    write_truth(cap, make_pose(p=[0.5, 0, 0.4]), lm, "head.obj")
    t = load_truth(cap)
    np.testing.assert_allclose(t.landmarks_B, lm)
    assert t.mesh_path == cap / "head.obj"
    doc = json.loads((cap / "truth.json").read_text())
    doc["landmarks_base"] = doc["landmarks_base"][:400]
    (cap / "truth.json").write_text(json.dumps(doc))
    with pytest.raises(CaptureError, match="truth.json.*landmarks_base.*468"):
        load_truth(cap)
    (cap / "truth.json").write_text("{")
    with pytest.raises(CaptureError, match="truth.json.*not valid JSON"):
        load_truth(cap)
    (cap / "truth.json").unlink()
    with pytest.raises(CaptureError, match="truth.json.*missing"):
        load_truth(cap)


def test_image_paths_that_leave_the_capture_are_refused(cap, tmp_path):
    import json

    doc = json.loads((cap / "capture.json").read_text())
    outside = tmp_path / "elsewhere.png"
    outside.write_bytes((cap / doc["frames"][0]["color"]).read_bytes())
    for bad in ("../elsewhere.png", str(outside)):
        doc["frames"][0]["color"] = bad
        (cap / "capture.json").write_text(json.dumps(doc))
        with pytest.raises(CaptureError, match=r"frames\[0\]\.color: path .* leaves the capture"):
            load_capture(cap)


def test_a_link_to_a_device_is_refused_naming_it(cap):
    link = cap / "depth" / "000001.png"
    link.unlink()
    link.symlink_to("/dev/zero")
    with pytest.raises(
        CaptureError, match=r"frames\[1\]\.depth: .* not a regular file .*/dev/zero"
    ):
        load_capture(cap)


def test_implausible_intrinsics_and_motionless_poses_are_refused(cap):
    import json

    doc = json.loads((cap / "capture.json").read_text())
    good = json.dumps(doc)
    doc["camera"]["fx"] *= 10
    (cap / "capture.json").write_text(json.dumps(doc))
    with pytest.raises(CaptureError, match=r"camera\.fx=.* field of view"):
        load_capture(cap)
    doc = json.loads(good)
    doc["camera"]["cx"] = -5.0
    (cap / "capture.json").write_text(json.dumps(doc))
    with pytest.raises(CaptureError, match=r"camera\.cx=-5\.0 px lies outside"):
        load_capture(cap)
    doc = json.loads(good)
    for fr in doc["frames"]:
        fr["T_base_flange"] = doc["frames"][0]["T_base_flange"]
    (cap / "capture.json").write_text(json.dumps(doc))
    with pytest.raises(CaptureError, match=r"T_base_flange: all .* same flange pose"):
        load_capture(cap)
