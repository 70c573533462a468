"""segment() on synthetic faces built from the canonical model (honest geometry, two head poses):
16 + 9 regions, disjoint, covering the true face surface, thresholds, complexity, robustness."""

from __future__ import annotations

import numpy as np
import pytest
from regions_synthetic import synthetic_face
from scipy.spatial import cKDTree

from facewash.regions.cut import LABEL_KEYS
from facewash.regions.definitions import (
    CLEANING_MEMBERS,
    KEEPOUT_LOOPS,
    REGION_LOOPS,
)
from facewash.regions.face_frame import LandmarkError, fit_face_frame
from facewash.regions.merge import FEATURES, comparison_table
from facewash.regions.pipeline import ReconstructionError, segment
from facewash.regions.topology import region_triangles, triangle_labels

POSES = {
    "frontal": dict(yaw_deg=0.0, pitch_deg=0.0, noise_m=0.0005, seed=1),
    "turned": dict(yaw_deg=20.0, pitch_deg=-10.0, noise_m=0.001, seed=2),
}


@pytest.fixture(scope="module", params=list(POSES))
def face(request):
    sf = synthetic_face(n_points=15000, **POSES[request.param])
    return sf, segment(sf.recon)


def _true_labels(sf):
    lab = triangle_labels(sf.triangles)
    t = -np.ones(len(sf.triangles), int)
    for i, k in enumerate(LABEL_KEYS):
        t[lab[k]] = i
    return t


def test_sixteen_and_nine_nonempty_disjoint_regions(face):
    sf, fr = face
    assert list(fr.anatomical) == list(REGION_LOOPS)
    assert list(fr.cleaning) == list(CLEANING_MEMBERS)
    for group in (fr.anatomical, fr.cleaning):
        seen = np.zeros(len(sf.recon.points_B), int)
        for k, r in group.items():
            assert r.n_points >= 100, k
            assert not r.flagged, (k, r.warnings)
            assert r.features is not None and np.isfinite(r.features.mean_curvature)
            seen[r.point_indices] += 1
        assert seen.max() == 1  # disjoint
        seen[fr.keepout_point_indices] += 1
        assert seen.max() == 1  # holes are in no region
    anat = np.concatenate([r.point_indices for r in fr.anatomical.values()])
    clean = np.concatenate([r.point_indices for r in fr.cleaning.values()])
    assert set(anat.tolist()) == set(clean.tolist())
    assert fr.cleaning["left_lateral"].side == "left"
    assert fr.cleaning["labial_mental"].members == ["labial", "mental"]


def test_regions_cover_the_true_face_surface(face):
    """Sample the true surface (outside the holes), take the nearest cloud point: it must be in a
    region, and in the right one."""
    sf, fr = face
    rng = np.random.default_rng(7)
    V, F = sf.vertices_B, sf.triangles
    truth = _true_labels(sf)
    keep = truth < len(REGION_LOOPS)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1) * keep
    t = rng.choice(len(F), 4000, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(4000)), rng.random(4000)
    S = (1 - r1)[:, None] * a[t] + (r1 * (1 - r2))[:, None] * b[t] + (r1 * r2)[:, None] * c[t]
    _, j = cKDTree(sf.recon.points_B).query(S)
    label = -np.ones(len(sf.recon.points_B), int)
    for i, k in enumerate(REGION_LOOPS):
        label[fr.anatomical[k].point_indices] = i
    covered = np.mean(label[j] >= 0)
    correct = np.mean(label[j] == truth[t])
    print(f"covered {covered:.3f}, correct region {correct:.3f}")
    assert covered > 0.97
    assert correct > 0.93


def test_true_landmarks_fall_in_their_polygon_region(face):
    """Landmarks strictly inside a region (on none of the loops) are assigned to that region."""
    sf, fr = face
    tris = region_triangles()
    on_loop = set()
    for loop in (*REGION_LOOPS.values(), *KEEPOUT_LOOPS.values()):
        on_loop |= set(loop)
    label = -np.ones(len(sf.recon.points_B), int)
    for i, k in enumerate(REGION_LOOPS):
        label[fr.anatomical[k].point_indices] = i
    tree = cKDTree(sf.recon.points_B)
    hits, total = 0, 0
    for i, k in enumerate(REGION_LOOPS):
        inner = sorted(set(tris[k].ravel()) - on_loop)
        if not inner:
            continue
        _, j = tree.query(sf.vertices_B[inner], k=5)
        votes = label[j]
        hits += int(np.sum(np.mean(votes == i, axis=1) > 0.5))
        total += len(inner)
    print(f"interior landmarks in their region: {hits}/{total}")
    assert total > 150
    assert hits / total > 0.95


def test_thresholds_are_mean_plus_std_and_printed_beside_the_method(face):
    _, fr = face
    for name in FEATURES:
        v = np.array([r.features.magnitudes()[name] for r in fr.anatomical.values()])
        assert fr.thresholds[name] == pytest.approx(v.mean() + v.std())
    for r in (*fr.anatomical.values(), *fr.cleaning.values()):
        m = r.features.magnitudes()
        assert r.complex == any(m[f] > fr.thresholds[f] for f in FEATURES)
    # the nose is the most curved region of any face
    assert fr.anatomical["nasal"].complex
    table = comparison_table(fr.anatomical, fr.thresholds)
    print("\n" + table)
    assert "0.018" in table and "200.00" in table and "1312.61" in table


def test_curvature_signs_make_sense(face):
    _, fr = face
    # the nose bulges out, the orbits are hollow
    assert fr.anatomical["nasal"].features.mean_curvature > 0
    assert fr.anatomical["left_orbital"].features.mean_curvature < 0
    assert fr.anatomical["right_orbital"].features.mean_curvature < 0


def test_cleaning_regions_are_less_complex_to_plan(face):
    _, fr = face
    c16, c9 = fr.complexity["anatomical"], fr.complexity["cleaning"]
    print(f"C(16) = {c16:.2f}, C(9) = {c9:.2f}")
    assert np.isfinite(c16) and np.isfinite(c9)
    assert c9 < c16
    d16, d9 = fr.complexity["anatomical_detail"], fr.complexity["cleaning_detail"]
    assert len(d16["order"]) == 16 and len(d9["order"]) == 9
    # merging trades connections for within-region non-uniformity
    assert d9["connection"] < d16["connection"]
    assert d9["nonuniformity"] > 0


def test_keepout_polygons_in_base_frame(face):
    sf, fr = face
    assert set(fr.keepout) == set(KEEPOUT_LOOPS)
    for k, poly in fr.keepout.items():
        np.testing.assert_allclose(poly, sf.vertices_B[list(KEEPOUT_LOOPS[k])])


def test_missing_landmarks_are_filled_and_reported():
    sf = synthetic_face(n_points=8000, seed=3)
    L = sf.recon.landmarks_B.copy()
    rng = np.random.default_rng(0)
    gone = rng.choice(468, 140, replace=False)
    L[gone] = np.nan
    sf.recon.landmarks_B = L
    fr = segment(sf.recon)
    assert any("140 landmarks missing" in w for w in fr.warnings)
    assert all(r.n_points > 30 for r in fr.anatomical.values())
    # the fitted stand-ins are close to the truth (the canonical model is the truth here)
    Lf = fr.info["landmarks_filled_B"]
    assert np.max(np.linalg.norm(Lf[gone] - sf.vertices_B[gone], axis=1)) < 1e-6


def test_too_few_landmarks_is_a_clear_error():
    sf = synthetic_face(n_points=3000, seed=4)
    L = sf.recon.landmarks_B.copy()
    L[50:] = np.nan
    sf.recon.landmarks_B = L
    with pytest.raises(LandmarkError, match="landmarks_B.*only 50 of 468"):
        segment(sf.recon)
    sf.recon.landmarks_B = np.zeros((10, 3))
    with pytest.raises(ValueError, match="landmarks_B"):
        segment(sf.recon)


def test_region_without_points_is_flagged_not_a_crash():
    sf = synthetic_face(n_points=8000, seed=5)
    truth = _true_labels(sf)[sf.sample_triangle]
    drop = truth == LABEL_KEYS.index("left_temporal")
    r = sf.recon
    r.points_B, r.normals_B, r.colors = r.points_B[~drop], r.normals_B[~drop], r.colors[~drop]
    fr = segment(r)
    lt = fr.anatomical["left_temporal"]
    assert lt.flagged and lt.features is None and lt.n_points < 30
    assert "left_temporal" in fr.flagged
    assert fr.cleaning["left_lateral"].flagged
    assert fr.cleaning["left_lateral"].features is not None  # the rest of the lateral region
    assert not fr.anatomical["right_temporal"].flagged


def test_malformed_reconstruction_names_the_field():
    sf = synthetic_face(n_points=2000, seed=6)
    sf.recon.normals_B = sf.recon.normals_B[:10]
    with pytest.raises(ReconstructionError, match="normals_B"):
        segment(sf.recon)
    sf = synthetic_face(n_points=2000, seed=6)
    sf.recon.anchors = {}
    with pytest.raises(ReconstructionError, match="anchors"):
        segment(sf.recon)


def test_medial_lateral_split_by_surface_orientation(face):
    sf, fr = face
    frame = fit_face_frame(sf.recon.landmarks_B)
    frontal = frame.R_BF[:, 2]
    tris = region_triangles()
    V = sf.vertices_B
    for side in ("left", "right"):
        infra = set(fr.cleaning[f"{side}_infraorbital"].point_indices.tolist())
        lateral = set(fr.cleaning[f"{side}_lateral"].point_indices.tolist())
        for part in ("zygomatic", "buccal"):
            key = f"{side}_{part}"
            idx = fr.anatomical[key].point_indices
            med = np.array(sorted(set(idx.tolist()) & infra))
            lat = np.array(sorted(set(idx.tolist()) & lateral))
            assert len(med) > 50 and len(lat) > 50, key
            assert len(med) + len(lat) == len(idx)
            # the truth: the triangle each point was sampled on, and its normal's angle
            tl = triangle_labels(sf.triangles)[key]
            T = sf.triangles[tl]
            n = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
            ang = np.degrees(np.arccos(n @ frontal / np.linalg.norm(n, axis=1)))
            angle_of = dict(zip(tl.tolist(), ang.tolist(), strict=True))
            a_med = np.array([angle_of.get(t, np.nan) for t in sf.sample_triangle[med]])
            a_lat = np.array([angle_of.get(t, np.nan) for t in sf.sample_triangle[lat]])
            assert np.nanmean(a_med < 55) > 0.9 and np.nanmean(a_lat > 55) > 0.9, key
    assert set(tris) >= {"left_zygomatic", "right_buccal"}


def test_a_single_front_view_still_segments():
    sf = synthetic_face(n_points=8000, seed=8)
    sf.recon.anchors = {"front": sf.recon.anchors["front"]}
    fr = segment(sf.recon)
    assert all(r.view == "front" for r in fr.anatomical.values())
    assert all(r.n_points > 50 for r in fr.anatomical.values())
