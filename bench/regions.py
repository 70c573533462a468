"""Regions stage: speed and accuracy of the view-based cut vs a 3D nearest-triangle baseline.

Input: a synthetic face built from the canonical model (``tests/regions_synthetic.py``: true
region of every point known from the triangle it was sampled on), optionally also a saved
reconstruction with its simulated capture (``--recon DIR --capture DIR``, truth from
``truth.json``: the true region of a cloud point is that of the nearest TRUE landmark-surface
sample, for points within 6 mm of that surface and not beyond its border).

Rows:

- ``baseline nearest triangle``: every point takes the label of the nearest sample of the
  landmark surface in 3D (no views, no z-buffer, no outlier handling; points > 15 mm away: none).
- ``cut (method)``: :func:`facewash.regions.cut.cut_cloud`, the method's per-view polygon fill
  with z-buffer, the labels used by ``segment``.
- ``segment (all)``: the whole stage (normals, cut, features, merge, complexity).

Columns: wall time (s), share of face points assigned, share assigned to their true region.

Run: ``.venv/bin/python bench/regions.py [--points 30000] [--recon R --capture C]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from regions_synthetic import synthetic_face  # noqa: E402

from facewash.regions.curvature import pca_normals  # noqa: E402
from facewash.regions.cut import (  # noqa: E402
    LABEL_KEYS,
    N_REGIONS,
    cut_cloud,
    landmark_surface_samples,
)
from facewash.regions.face_frame import fill_missing_landmarks, fit_face_frame  # noqa: E402
from facewash.regions.pipeline import segment  # noqa: E402
from facewash.regions.topology import triangle_labels  # noqa: E402


def baseline_labels(points_B: np.ndarray, landmarks_B: np.ndarray) -> np.ndarray:
    S, _, lab = landmark_surface_samples(landmarks_B)
    d, j = cKDTree(S).query(points_B)
    out = lab[j].astype(np.int64)
    out[d > 0.015] = -1
    return out


def run_case(name, recon, truth_labels, rows):
    face = truth_labels >= 0
    in_region = face & (truth_labels < N_REGIONS)

    def score(labels):
        a = np.mean(labels[in_region] >= 0) if in_region.any() else float("nan")
        c = np.mean(labels[in_region] == truth_labels[in_region])
        return a, c

    L = fill_missing_landmarks(recon.landmarks_B, fit_face_frame(recon.landmarks_B))
    t = time.perf_counter()
    lb = baseline_labels(recon.points_B, L)
    rows.append((name, "baseline nearest triangle", time.perf_counter() - t, *score(lb)))
    t = time.perf_counter()
    N = pca_normals(recon.points_B, recon.normals_B, 64)
    res = cut_cloud(recon.points_B, N, L, recon.anchors)
    rows.append((name, "cut (method)", time.perf_counter() - t, *score(res.labels)))
    t = time.perf_counter()
    fr = segment(recon)
    dt = time.perf_counter() - t
    lab = -np.ones(len(recon.points_B), np.int64)
    for i, k in enumerate(LABEL_KEYS[:N_REGIONS]):
        lab[fr.anatomical[k].point_indices] = i
    rows.append((name, "segment (all)", dt, *score(lab)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=30000)
    ap.add_argument("--recon", type=Path, default=None)
    ap.add_argument("--capture", type=Path, default=None)
    args = ap.parse_args()
    rows: list[tuple] = []
    for noise in (0.0005, 0.002):
        sf = synthetic_face(n_points=args.points, seed=0, yaw_deg=10.0, noise_m=noise)
        tl = triangle_labels(sf.triangles)
        t = -np.ones(len(sf.triangles), np.int64)
        for i, k in enumerate(LABEL_KEYS):
            t[tl[k]] = i
        run_case(f"synthetic noise {noise * 1000:.1f} mm", sf.recon, t[sf.sample_triangle], rows)
    if args.recon and args.capture:
        from facewash.io.capture import load_truth
        from facewash.io.recon_io import load_reconstruction

        recon = load_reconstruction(args.recon)
        truth = load_truth(args.capture)
        S, Sn, lab = landmark_surface_samples(truth.landmarks_B, per_edge=10)
        d, j = cKDTree(S).query(recon.points_B)
        off = recon.points_B - S[j]
        tang = np.linalg.norm(off - np.sum(off * Sn[j], axis=1)[:, None] * Sn[j], axis=1)
        # on the true face: near the true landmark surface and not beyond its border
        tlab = np.where((d < 0.006) & (tang < 0.001), lab[j], -1)
        run_case("simulated capture", recon, tlab, rows)
    print(f"{'case':<24}{'method':<28}{'time s':>8}{'assigned':>10}{'correct':>10}")
    for case, meth, dt, a, c in rows:
        print(f"{case:<24}{meth:<28}{dt:>8.2f}{a:>10.3f}{c:>10.3f}")


if __name__ == "__main__":
    main()
