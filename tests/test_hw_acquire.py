"""Real-acquisition path end to end on 127.0.0.1: the arm simulator moves through the three
anchors while a RealSense recording (written here with librealsense's software device and
recorder, then played back in real time by a real pyrealsense2 pipeline) provides the frames."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from hw_rules import arm_sim_rules, far_head_cloud  # noqa: F401

from facewash.hardware.acquire import acquire_capture, parse_head_pose
from facewash.hardware.arm_sim import ArmSimConfig, ArmSimServer
from facewash.hardware.execute import ExecuteConfig
from facewash.io.capture import load_capture
from facewash.models.cell_config import CellConfig, head_pose
from facewash.robot.kinematics import fk_flange
from facewash.sim.acquisition import AcquisitionConfig, plan_surround_path

W, H, FPS = 64, 48, 30


def write_recording(path: Path, seconds: float) -> None:
    """A tiny synthetic D435-like recording: depth (z16, 1 mm units) + colour (rgb8)."""
    import pyrealsense2 as rs

    dev = rs.software_device()
    ds, cs = dev.add_sensor("Depth"), dev.add_sensor("Color")

    def stream(kind, uid, bpp, fmt):
        i = rs.intrinsics()
        i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = W, H, 50.0, 50.0, W / 2, H / 2
        i.model, i.coeffs = rs.distortion.none, [0.0] * 5
        v = rs.video_stream()
        v.type, v.index, v.uid, v.width, v.height, v.fps = kind, 0, uid, W, H, FPS
        v.bpp, v.fmt, v.intrinsics = bpp, fmt, i
        return v

    dp = ds.add_video_stream(stream(rs.stream.depth, 0, 2, rs.format.z16))
    cp = cs.add_video_stream(stream(rs.stream.color, 1, 3, rs.format.rgb8))
    ds.add_read_only_option(rs.option.depth_units, 0.001)
    ex = rs.extrinsics()
    ex.rotation, ex.translation = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [0.0, 0.0, 0.0]
    dp.register_extrinsics_to(cp, ex)
    rec = rs.recorder(str(path), dev)
    ds.open(dp)
    cs.open(cp)
    sync = rs.syncer()
    ds.start(sync)
    cs.start(sync)
    t0 = time.monotonic()
    for k in range(int(seconds * FPS)):
        depth = np.full((H, W), 400 + k, np.uint16)
        color = np.full((H, W, 3), k % 256, np.uint8)
        for s, prof, arr, bpp in ((ds, dp, depth, 2), (cs, cp, color, 3)):
            f = rs.software_video_frame()
            f.pixels, f.stride, f.bpp, f.timestamp = arr.tobytes(), W * bpp, bpp, k * 1000 / FPS
            f.domain, f.frame_number = rs.timestamp_domain.hardware_clock, k
            f.profile = prof.as_video_stream_profile()
            s.on_video_frame(f)
        sync.wait_for_frames()
        time.sleep(max(0.0, t0 + (k + 1) / FPS - time.monotonic()))  # recorded in real time
    for s in (ds, cs):
        s.stop()
        s.close()
    del rec


def test_acquire_records_the_surround_motion_into_a_capture(tmp_path: Path) -> None:
    X_BH = head_pose()
    n = 12
    path = plan_surround_path(X_BH, CellConfig(X_BH=X_BH), AcquisitionConfig(n_frames=n))
    rec = tmp_path / "rec.db3"  # librealsense >= 2.57 records ROS2 .db3 (older: .bag)
    write_recording(rec, path.duration + 4.0)  # margin for a loaded machine
    cfg = ArmSimConfig(q_initial=path.Q[0] + 0.05, speed_factor=10.0)
    with ArmSimServer(config=cfg) as server:
        dry = acquire_capture(tmp_path / "dry", *server.address, camera=rec, n_frames=n)
        assert dry.ok and dry.dry_run and not (tmp_path / "dry").exists()
        assert not server.commands("movej_canfd")
        out = tmp_path / "cap"
        rep = acquire_capture(
            out, *server.address, camera=rec, n_frames=n, move=True, config=ExecuteConfig()
        )
        n_canfd = len(server.commands("movej_canfd"))
    assert rep.ok, rep.message
    assert rep.frames == n and n_canfd > 100
    # every frame's joints come from measured states close to its capture time
    assert rep.max_pose_gap < 0.1
    cap = load_capture(out)
    assert len(cap.frames) == n and cap.camera.width == W and cap.camera.fx == pytest.approx(50.0)
    anchors = cap.anchors()
    assert set(anchors) == {"left", "front", "right"}
    for name, i in path.anchor_index.items():
        f = cap.frames[i]
        assert f.anchor == name
        # the recorded joints at an anchor frame are the planned anchor joints
        assert np.max(np.abs(np.asarray(f.q) - path.Q[i])) < np.deg2rad(4.0)
    for f in cap.frames:
        # the flange pose is FK of the (interpolated) reported joints
        assert np.linalg.norm(f.X_BE[:3, 3] - fk_flange(np.asarray(f.q))[:3, 3]) < 1e-6
    ts = [f.t for f in cap.frames]
    assert all(b > a for a, b in zip(ts, ts[1:], strict=False))
    assert (out / Path(rep.log_path).name).exists()
    with pytest.raises(FileExistsError):
        acquire_capture(out, "127.0.0.1", 9, camera=rec, n_frames=n, move=True)


def test_parse_head_pose() -> None:
    X = parse_head_pose("0.5,0.1,0.4,10")
    assert np.allclose(X[:3, 3], [0.5, 0.1, 0.4])
    with pytest.raises(ValueError, match="--head-pose"):
        parse_head_pose("1,2")


def test_a_failed_acquisition_leaves_no_capture_folder(tmp_path: Path) -> None:
    """The camera stops half-way: the capture is not written at all (io.staging); the
    session log stays beside the folder name."""
    X_BH = head_pose()
    n = 12
    path = plan_surround_path(X_BH, CellConfig(X_BH=X_BH), AcquisitionConfig(n_frames=n))
    rec = tmp_path / "short.db3"
    write_recording(rec, 0.3 * path.duration)  # ends long before the arc does
    cfg = ArmSimConfig(q_initial=path.Q[0] + 0.05, speed_factor=10.0)
    out = tmp_path / "cap"
    with ArmSimServer(config=cfg) as server:
        rep = acquire_capture(out, *server.address, camera=rec, n_frames=n, move=True)
    assert not rep.ok and "frames arrived" in rep.message
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if ".partial" in p.name] == []
    assert rep.log_path is not None and rep.log_path.parent == tmp_path and rep.log_path.exists()


def test_acquisition_refuses_an_arm_of_another_model(tmp_path: Path) -> None:
    """The surround path is planned with the 6F's kinematics: an RM65-B is refused."""
    X_BH = head_pose()
    path = plan_surround_path(X_BH, CellConfig(X_BH=X_BH), AcquisitionConfig(n_frames=12))
    cfg = ArmSimConfig(q_initial=path.Q[0], model="B")
    with ArmSimServer(config=cfg) as server:
        rep = acquire_capture(tmp_path / "cap", *server.address, camera="none", n_frames=12)
        assert not server.commands("movej")
    assert not rep.ok and "not an RM65-6F" in rep.message and "joint_6 d 144.000" in rep.message
