"""``facewash simulate --bag``: the CLI end to end and the RealSense recording played back."""

from __future__ import annotations

import numpy as np
import pytest

from facewash.cli import main
from facewash.io.capture import d435_color_640x480, load_capture, load_truth
from facewash.sim.recording import BagWriter, RecordingError, read_bag


def test_cli_writes_a_capture_and_a_matching_recording(tmp_path, monkeypatch):
    monkeypatch.setenv("FACEWASH_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "cap"
    rc = main(
        [
            "simulate",
            "--out",
            str(out),
            "--frames",
            "4",
            "--noise",
            "none",
            "--seed",
            "2",
            "--head-pose",
            "0.52,0.0,0.37,-8",
            "--bag",
            "--deform",
            "0.5",
        ]
    )
    assert rc == 0
    cap = load_capture(out)
    assert len(cap.frames) == 4
    truth = load_truth(out)
    assert truth.X_BH[0, 3] == pytest.approx(0.52)
    assert truth.raw["head"]["deform"] == 0.5
    frames = read_bag(out / "recording.db3")
    color = {n: img for kind, n, _, img in frames if kind == "color"}
    depth = {n: img for kind, n, _, img in frames if kind == "depth"}
    assert sorted(color) == sorted(depth) == [0, 1, 2, 3]
    for f in cap.frames:
        np.testing.assert_array_equal(color[f.index], cap.load_color(f))
        np.testing.assert_array_equal(depth[f.index], cap.load_depth_raw(f))
    ts = sorted(t for kind, _, t, _ in frames if kind == "color")
    np.testing.assert_allclose(ts, [f.t * 1000.0 for f in cap.frames], atol=1e-3)
    # The same folder again is refused with a one-line error (exit code 2), nothing touched.
    before = sorted(p.name for p in out.iterdir())
    assert main(["simulate", "--out", str(out), "--frames", "4"]) == 2
    assert sorted(p.name for p in out.iterdir()) == before


def test_recording_refuses_to_replace_a_file_or_a_wrong_extension(tmp_path):
    k = d435_color_640x480()
    existing = tmp_path / "r.db3"
    existing.write_bytes(b"mine")
    with pytest.raises(RecordingError, match="already exists"):
        BagWriter(existing, k)
    assert existing.read_bytes() == b"mine"
    with pytest.raises(RecordingError, match=".db3"):
        BagWriter(tmp_path / "r.bag", k)
