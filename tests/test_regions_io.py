"""regions.json (facewash.regions/1), region PLYs, images and ``facewash regions`` end to end."""

from __future__ import annotations

import json

import cv2
import numpy as np
import open3d as o3d
import pytest
from regions_synthetic import synthetic_face

from facewash.cli import main
from facewash.io.recon_io import save_reconstruction
from facewash.io.regions_io import RegionsOutputError, read_ply, read_regions, write_regions
from facewash.regions.pipeline import segment

SPEC_ANAT = {
    "name",
    "side",
    "points",
    "surface_variation",
    "mean_curvature",
    "gaussian_curvature",
    "complex",
}
SPEC_CLEAN = {
    "name",
    "side",
    "members",
    "points",
    "surface_variation",
    "mean_curvature",
    "gaussian_curvature",
}


@pytest.fixture(scope="module")
def synth():
    sf = synthetic_face(n_points=6000, seed=11, with_images=True)
    return sf, segment(sf.recon)


def test_regions_json_follows_the_spec(synth, tmp_path):
    sf, fr = synth
    written = write_regions(fr, sf.recon, tmp_path / "out")
    doc = json.loads((tmp_path / "out" / "regions.json").read_text())
    assert doc["format"] == "facewash.regions/1"
    assert len(doc["anatomical"]) == 16 and len(doc["cleaning"]) == 9
    for e in doc["anatomical"]:
        assert SPEC_ANAT <= set(e)
        assert e["side"] in (None, "left", "right")
    names = {(e["name"], e["side"]) for e in doc["anatomical"]}
    assert ("forehead", None) in names and ("orbital", "left") in names
    assert ("mandibular", "right") in names
    cnames = {(e["name"], e["side"]) for e in doc["cleaning"]}
    assert cnames == {
        ("forehead", None),
        ("nasal", None),
        ("labial_mental", None),
        *{(n, s) for n in ("orbital", "infraorbital", "lateral") for s in ("left", "right")},
    }
    anat_keys = {e["key"] for e in doc["anatomical"]}
    for e in doc["cleaning"]:
        assert SPEC_CLEAN <= set(e)
        assert set(e["members"]) <= anat_keys
        assert e["view"] in ("left", "front", "right")
        assert len(e["landmarks"]) > 10
    infra = next(e for e in doc["cleaning"] if e["key"] == "left_infraorbital")
    assert infra["members"] == ["left_infraorbital", "left_zygomatic", "left_buccal"]
    assert "medial_left_zygomatic" in infra["parts"]
    th = doc["thresholds"]
    assert th["rule"] == "mean + 1 std over the anatomical regions"
    for k in ("surface_variation", "mean_curvature", "gaussian_curvature"):
        assert th[k] == pytest.approx(fr.thresholds[k])
    assert doc["complexity"]["cleaning"] < doc["complexity"]["anatomical"]
    assert set(doc["keepout"]) == {
        "left_eye",
        "right_eye",
        "mouth",
        "left_nostril",
        "right_nostril",
    }
    assert len(written) == 1 + 9 + 16 + 3 + 2


def test_region_plys_hold_the_region_points(synth, tmp_path):
    sf, fr = synth
    write_regions(fr, sf.recon, tmp_path)
    for key, r in fr.cleaning.items():
        path = tmp_path / "regions" / f"{key}.ply"
        pc = o3d.io.read_point_cloud(str(path))  # an independent reader
        P = np.asarray(pc.points)
        assert len(P) == r.n_points
        np.testing.assert_allclose(P, sf.recon.points_B[r.point_indices], atol=1e-6)
        assert pc.has_normals()
    P, N, _ = read_ply(tmp_path / "regions" / "anatomical" / "nasal.ply")
    np.testing.assert_allclose(
        P, sf.recon.points_B[fr.anatomical["nasal"].point_indices], atol=1e-6
    )
    for v in ("left", "front", "right"):
        img = cv2.imread(str(tmp_path / f"regions_{v}.png"))
        assert img.shape == (480, 640, 3)
        # the polygons were drawn over the photo: the image differs from the photo
        assert np.mean(np.abs(img[..., ::-1].astype(int) - sf.recon.anchors[v].color)) > 1.0
    assert cv2.imread(str(tmp_path / "regions_cloud.png")) is not None


def test_writer_never_overwrites(synth, tmp_path):
    sf, fr = synth
    (tmp_path / "mine.txt").write_text("user data")
    with pytest.raises(RegionsOutputError, match="not empty"):
        write_regions(fr, sf.recon, tmp_path)
    write_regions(fr, sf.recon, tmp_path, allow_existing_dir=True)
    with pytest.raises(RegionsOutputError, match="regions.json exists"):
        write_regions(fr, sf.recon, tmp_path, allow_existing_dir=True)
    write_regions(fr, sf.recon, tmp_path, overwrite=True)
    assert (tmp_path / "mine.txt").read_text() == "user data"


def test_cli_regions_on_a_saved_reconstruction(synth, tmp_path, capsys):
    sf, _ = synth
    recon_dir = save_reconstruction(sf.recon, tmp_path / "recon")
    out = tmp_path / "regions_out"
    assert main(["regions", str(recon_dir), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "threshold" in text and "complexity" in text
    doc = json.loads((out / "regions.json").read_text())
    assert len(doc["cleaning"]) == 9
    # default output: next to the reconstruction, without touching its files
    before = {p.name: p.read_bytes() for p in recon_dir.iterdir() if p.is_file()}
    assert main(["regions", str(recon_dir)]) == 0
    assert (recon_dir / "regions.json").is_file()
    for name, data in before.items():
        assert (recon_dir / name).read_bytes() == data
    # a second run refuses instead of overwriting
    assert main(["regions", str(recon_dir)]) == 2
    assert "exists" in capsys.readouterr().err
    # not a reconstruction folder -> clear error
    assert main(["regions", str(tmp_path / "nothing")]) == 2


def test_read_regions_round_trip_and_errors(synth, tmp_path):
    sf, fr = synth
    write_regions(fr, sf.recon, tmp_path)
    doc, clouds = read_regions(tmp_path)
    assert set(clouds) == set(fr.cleaning)
    for k, (P, _) in clouds.items():
        np.testing.assert_allclose(P, sf.recon.points_B[fr.cleaning[k].point_indices], atol=1e-6)
    _, anat = read_regions(tmp_path, "anatomical")
    assert len(anat) == 16
    (tmp_path / "regions" / "nasal.ply").unlink()
    with pytest.raises(RegionsOutputError, match="nasal"):
        read_regions(tmp_path)
    (tmp_path / "regions.json").write_text("{")
    with pytest.raises(RegionsOutputError, match="regions.json"):
        read_regions(tmp_path)
