"""Regions on real simulated captures (Drake-rendered RGB-D, D435 noise) after the perception
stage's reconstruction, checked against the simulator's ground truth (true mesh, landmarks)."""

from __future__ import annotations

import copy

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree

from facewash.io.capture import load_truth
from facewash.models.cell_config import head_pose
from facewash.perception.pipeline import reconstruct
from facewash.regions.cut import LABEL_KEYS, N_REGIONS, landmark_surface_samples
from facewash.regions.definitions import KEEPOUT_LOOPS, REGION_LOOPS
from facewash.regions.pipeline import segment
from facewash.regions.topology import region_triangles
from facewash.sim.simulate import SimConfig, simulate_capture

POSES = {
    "default": dict(),
    "turned": dict(yaw=np.deg2rad(12.0), pitch=np.deg2rad(6.0)),
}

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", params=list(POSES))
def sim(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(f"sim_{request.param}") / "capture"
    cfg = SimConfig(X_BH=head_pose(**POSES[request.param]), n_frames=20, seed=3)
    cap = simulate_capture(out, cfg, progress=False)
    recon = reconstruct(cap)
    truth = load_truth(cap)
    # the same fused cloud cut with the TRUE landmarks separates this stage's error from the
    # perception stage's landmark error
    with_truth = copy.copy(recon)
    with_truth.landmarks_B = truth.landmarks_B.copy()
    return recon, truth, segment(recon), segment(with_truth)


def _point_labels(recon, fr):
    label = -np.ones(len(recon.points_B), int)
    for i, k in enumerate(REGION_LOOPS):
        label[fr.anatomical[k].point_indices] = i
    return label


def _true_face_samples(truth, n=6000, seed=0):
    """Uniform samples of the TRUE mesh (in {B}) on the face between hairline and chin, outside
    the keep-out holes, with the region each lies in (the truth landmarks' polygons)."""
    mesh = o3d.io.read_triangle_mesh(str(truth.mesh_path))
    V = np.asarray(mesh.vertices) @ truth.X_BH[:3, :3].T + truth.X_BH[:3, 3]
    F = np.asarray(mesh.triangles)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    rng = np.random.default_rng(seed)
    t = rng.choice(len(F), size=60000, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(60000)), rng.random(60000)
    S = (1 - r1)[:, None] * a[t] + (r1 * (1 - r2))[:, None] * b[t] + (r1 * r2)[:, None] * c[t]
    L, Ln, lab = landmark_surface_samples(truth.landmarks_B, per_edge=10)
    d, j = cKDTree(L).query(S)
    off = S - L[j]
    tangential = np.linalg.norm(off - np.sum(off * Ln[j], axis=1)[:, None] * Ln[j], axis=1)
    # on the face: close to the landmark surface and not beyond its border (the face oval)
    on_face = (d < 0.006) & (tangential < 0.001)
    S, lab = S[on_face], lab[j[on_face]]
    keep = lab < N_REGIONS
    idx = rng.choice(np.flatnonzero(keep), size=min(n, int(keep.sum())), replace=False)
    return S[idx], lab[idx]


def test_all_regions_found_and_disjoint(sim):
    recon, _, fr, _ = sim
    assert len(fr.anatomical) == 16 and len(fr.cleaning) == 9
    for group in (fr.anatomical, fr.cleaning):
        seen = np.zeros(len(recon.points_B), int)
        for k, r in group.items():
            assert r.n_points > 300, k
            assert r.features is not None, k
            seen[r.point_indices] += 1
        assert seen.max() == 1
    assert fr.complexity["cleaning"] < fr.complexity["anatomical"]
    assert fr.anatomical["nasal"].complex


def test_covers_the_true_face_surface(sim):
    """Sample the TRUE face surface, take the nearest fused-cloud point: it must be assigned to
    a region, and to the region the true landmarks' polygons put the sample in."""
    recon, truth, fr, fr_truth = sim
    S, true_lab = _true_face_samples(truth)
    d, j = cKDTree(recon.points_B).query(S)
    has_cloud = d < 0.005  # where the fused cloud reaches the true surface at all
    assert has_cloud.mean() > 0.9
    result = {}
    for name, regions in (("recon landmarks", fr), ("true landmarks", fr_truth)):
        label = _point_labels(recon, regions)[j[has_cloud]]
        result[name] = (np.mean(label >= 0), np.mean(label == true_lab[has_cloud]))
        print(f"{name}: assigned {result[name][0]:.3f}, right region {result[name][1]:.3f}")
    # with the perception stage's landmarks (a few mm off along the surface, up to ~1 cm on
    # the chin contour)
    assert result["recon landmarks"][0] > 0.92
    assert result["recon landmarks"][1] > 0.80
    # the cut itself, given the true landmarks
    assert result["true landmarks"][0] > 0.96
    assert result["true landmarks"][1] > 0.92


def test_true_landmarks_agree_with_the_polygons(sim):
    recon, truth, fr, fr_truth = sim
    tris = region_triangles()
    on_loop = set()
    for loop in (*REGION_LOOPS.values(), *KEEPOUT_LOOPS.values()):
        on_loop |= set(loop)
    label = _point_labels(recon, fr)
    tree = cKDTree(recon.points_B)
    hits = total = 0
    for i, k in enumerate(REGION_LOOPS):
        inner = sorted(set(tris[k].ravel()) - on_loop)
        if not inner:
            continue
        _, j = tree.query(truth.landmarks_B[inner], k=9)
        hits += int(np.sum(np.mean(label[j] == i, axis=1) > 0.5))
        total += len(inner)
    print(f"interior true landmarks in their region: {hits}/{total}")
    assert hits / total > 0.85


def test_keepout_holes_hold_no_region_points(sim):
    """Cloud points near the true eye/mouth openings are keep-out, not region points."""
    recon, truth, fr, fr_truth = sim
    label = _point_labels(recon, fr)
    tris = region_triangles()
    for hole in ("left_eye", "right_eye", "mouth"):
        T = tris[hole]
        c = truth.landmarks_B[T].mean(axis=1)  # triangle centres of the true opening
        _, j = cKDTree(recon.points_B).query(c)
        assert np.mean(label[j] < 0) > 0.6, hole
    assert len(fr.keepout_point_indices) > 0
    assert LABEL_KEYS[N_REGIONS] == "left_eye"
