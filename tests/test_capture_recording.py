"""A capture given as a RealSense recording plus capture.json without image paths.

Real pyrealsense2 playback of a recording written by ``facewash simulate --bag``; the
reconstruction from the recording must equal the one from the PNG capture of the same frames.
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facewash.io.capture import CaptureError, load_capture
from facewash.io.recon_io import read_landmarks
from facewash.io.recording import expand_recording, is_recording_capture

FACEWASH = [sys.executable, "-m", "facewash.cli"]


@pytest.fixture(scope="module")
def sim_with_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("rec")
    cap = root / "cap"
    run = subprocess.run(
        [*FACEWASH, "simulate", "--out", str(cap), "--frames", "8", "--seed", "4", "--bag"],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert (cap / "recording.db3").is_file()
    return cap


def recording_only(cap: Path, dest: Path) -> Path:
    """Copy of ``cap`` as the format's extension: the recording + JSON without image paths."""
    dest.mkdir()
    shutil.copy(cap / "recording.db3", dest / "recording.db3")
    raw = json.loads((cap / "capture.json").read_text())
    for fr in raw["frames"]:
        del fr["color"], fr["depth"]
    raw["recording"] = "recording.db3"
    (dest / "capture.json").write_text(json.dumps(raw))
    return dest


def test_expanded_recording_equals_the_png_capture(
    sim_with_recording: Path, tmp_path: Path
) -> None:
    src = recording_only(sim_with_recording, tmp_path / "rec")
    assert is_recording_capture(src) and not is_recording_capture(sim_with_recording)
    with pytest.raises(CaptureError, match="capture.json"):
        load_capture(src)  # no image paths: the ordinary loader refuses it clearly
    out = expand_recording(src, tmp_path / "expanded")
    a, b = load_capture(sim_with_recording), load_capture(out)
    assert len(a.frames) == len(b.frames) == 8
    assert a.anchors().keys() == b.anchors().keys()
    for fa, fb in zip(a.frames, b.frames, strict=True):
        np.testing.assert_array_equal(a.load_color(fa), b.load_color(fb))
        np.testing.assert_array_equal(a.load_depth_raw(fa), b.load_depth_raw(fb))
        np.testing.assert_allclose(fa.X_BE, fb.X_BE)
    assert sorted(p.name for p in src.iterdir()) == ["capture.json", "recording.db3"]  # untouched


def test_missing_recording_frame_is_named(sim_with_recording: Path, tmp_path: Path) -> None:
    src = recording_only(sim_with_recording, tmp_path / "rec")
    raw = json.loads((src / "capture.json").read_text())
    raw["frames"][3]["frame_number"] = 999
    (src / "capture.json").write_text(json.dumps(raw))
    with pytest.raises(CaptureError, match=r"frames\[3\].*999"):
        expand_recording(src, tmp_path / "expanded")


def test_reconstruct_from_the_recording(sim_with_recording: Path, tmp_path: Path) -> None:
    src = recording_only(sim_with_recording, tmp_path / "rec")
    outs = {}
    for name, cap in (("png", sim_with_recording), ("rec", src)):
        outs[name] = tmp_path / f"recon_{name}"
        run = subprocess.run(
            [*FACEWASH, "reconstruct", str(cap), "--out", str(outs[name])],
            capture_output=True,
            text=True,
        )
        assert run.returncode == 0, run.stderr
    assert (outs["rec"] / "capture" / "capture.json").is_file()
    pa, _ = read_landmarks(outs["png"] / "landmarks.json")
    pb, _ = read_landmarks(outs["rec"] / "landmarks.json")
    located = np.isfinite(pa[:, 0])
    assert located.sum() > 300
    np.testing.assert_array_equal(located, np.isfinite(pb[:, 0]))
    np.testing.assert_allclose(pa[located], pb[located], atol=1e-6)
