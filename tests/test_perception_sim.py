"""End to end on a small simulated capture (Drake-rendered textured head, D435 noise, hand-eye
error): `facewash reconstruct` with real MediaPipe inference, checked against truth.json."""

from __future__ import annotations

import json

import numpy as np
import pytest

from facewash.cli import main
from facewash.io.capture import load_truth
from facewash.io.recon_io import load_reconstruction
from facewash.perception.evaluate import evaluate


@pytest.fixture(scope="module")
def sim_capture(tmp_path_factory):
    from facewash.sim.simulate import SimConfig, simulate_capture

    out = tmp_path_factory.mktemp("simcap") / "cap"
    return simulate_capture(out, SimConfig(n_frames=16, seed=1), progress=False)


@pytest.fixture(scope="module")
def recon_dir(sim_capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("recon") / "r"
    assert main(["reconstruct", str(sim_capture), "--out", str(out)]) == 0
    return out


def test_cli_writes_the_reconstruction(recon_dir, capsys):
    names = sorted(p.name for p in recon_dir.iterdir())
    assert names == ["anchors", "face.ply", "landmarks.json", "reconstruction.json"]
    assert sorted(p.name for p in (recon_dir / "anchors").iterdir()) == [
        "front.png",
        "left.png",
        "right.png",
    ]
    lm = json.loads((recon_dir / "landmarks.json").read_text())
    assert lm["format"] == "facewash.landmarks/1" and lm["frame"] == "base"
    assert len(lm["points"]) == 468 and len(lm["view"]) == 468
    assert all((p is None) == (v is None) for p, v in zip(lm["points"], lm["view"], strict=True))
    doc = json.loads((recon_dir / "reconstruction.json").read_text())
    assert len(doc["frame_reports"]) == 16
    assert all(a["landmarks_px"] is not None for a in doc["anchors"].values())


def test_accuracy_against_truth(sim_capture, recon_dir):
    recon = load_reconstruction(recon_dir)
    ev = evaluate(recon, load_truth(sim_capture))
    # measured on this capture: landmarks median 1.63 mm, p95 4.37 mm, 437 located (mirror-
    # averaged Face Mesh; 1.73 / 4.29 / 435 without); cloud RMS ~0.45 mm
    assert ev["landmarks"]["n"] >= 420
    assert ev["landmarks"]["median"] < 0.0021
    assert ev["landmarks"]["p95"] < 0.006
    assert ev["cloud"]["rms"] < 0.0008
    for a in ("left", "front", "right"):
        assert ev["anchor_pose_error"][a]["at_face"] < 0.0025
    # outward normals: towards the front camera on the face
    z = recon.anchors["front"].X_BC[:3, 2]
    assert np.mean(recon.normals_B @ -z > 0) > 0.8


def test_model_beats_arm_only(sim_capture, recon_dir):
    from facewash.perception.config import ReconConfig, RegistrationConfig
    from facewash.perception.pipeline import reconstruct

    truth = load_truth(sim_capture)
    arm = evaluate(
        reconstruct(sim_capture, ReconConfig(registration=RegistrationConfig(method="arm"))), truth
    )
    model = evaluate(load_reconstruction(recon_dir), truth)
    assert model["cloud"]["rms"] < arm["cloud"]["rms"]
    assert model["landmarks"]["median"] < arm["landmarks"]["median"]


def test_cli_refuses_non_empty_output(sim_capture, recon_dir, capsys):
    before = (recon_dir / "face.ply").read_bytes()
    assert main(["reconstruct", str(sim_capture), "--out", str(recon_dir)]) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and str(recon_dir) in err
    assert (recon_dir / "face.ply").read_bytes() == before


def test_cli_reports_bad_capture(tmp_path, capsys):
    (tmp_path / "cap").mkdir()
    (tmp_path / "cap" / "capture.json").write_text("{}")
    assert main(["reconstruct", str(tmp_path / "cap"), "--out", str(tmp_path / "o")]) == 2
    assert "capture.json" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_registration_flag(sim_capture, tmp_path):
    out = tmp_path / "arm"
    assert main(["reconstruct", str(sim_capture), "--out", str(out), "--registration", "arm"]) == 0
    doc = json.loads((out / "reconstruction.json").read_text())
    assert doc["info"]["config"]["registration"]["method"] == "arm"
    assert all(r["reason"] in ("reference", "arm") for r in doc["frame_reports"])
