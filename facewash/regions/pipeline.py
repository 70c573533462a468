"""The regions stage: Reconstruction -> 16 anatomical + 9 cleaning regions (+ keep-out holes).

``segment(recon, RegionConfig())`` fits the canonical face to the landmarks (filling missing
ones), cuts the cloud by the region polygons in the anchor views (:mod:`.cut`), computes the
curvature features (:mod:`.curvature`), the complexity thresholds and the cleaning regions
(:mod:`.merge`) and the planning-complexity scores (:mod:`.complexity`).
``regions_from_cli(args)`` is ``facewash regions RECON_DIR [--out DIR]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from facewash.perception.types import Reconstruction
from facewash.regions.complexity import complexity_score
from facewash.regions.config import RegionConfig
from facewash.regions.curvature import pca_normals, region_features
from facewash.regions.cut import LABEL_KEYS, N_REGIONS, cut_cloud
from facewash.regions.definitions import KEEPOUT_LOOPS, REGION_LOOPS, split_key
from facewash.regions.face_frame import LandmarkError, fill_missing_landmarks, fit_face_frame
from facewash.regions.merge import best_view, compute_thresholds, is_complex, merge_cleaning
from facewash.regions.topology import region_triangles
from facewash.regions.types import FaceRegions, Region

__all__ = ["RegionConfig", "ReconstructionError", "LandmarkError", "segment", "regions_from_cli"]


class ReconstructionError(ValueError):
    """The Reconstruction given to the regions stage is malformed (names the field)."""


def _validate(recon: Reconstruction) -> None:
    P = np.asarray(recon.points_B)
    N = np.asarray(recon.normals_B)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ReconstructionError(f"Reconstruction.points_B: expected (N, 3), got {P.shape}")
    if N.shape != P.shape:
        raise ReconstructionError(
            f"Reconstruction.normals_B: shape {N.shape} does not match points_B {P.shape}"
        )
    if not np.all(np.isfinite(P)):
        raise ReconstructionError("Reconstruction.points_B: contains NaN or inf")
    if not recon.anchors:
        raise ReconstructionError("Reconstruction.anchors: no anchor view")
    for name, v in recon.anchors.items():
        X = np.asarray(v.X_BC)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)):
            raise ReconstructionError(f"Reconstruction.anchors['{name}'].X_BC: not a 4x4 pose")


def segment(recon: Reconstruction, config: RegionConfig | None = None) -> FaceRegions:
    """Segment the fused face (cloud and landmarks in {B}) into regions.

    Raises :class:`ReconstructionError` / :class:`facewash.regions.face_frame.LandmarkError`
    (both ValueError) on malformed input or too few located landmarks. Regions with fewer than
    ``config.min_region_points`` points are returned flagged, without features."""
    config = config or RegionConfig()
    _validate(recon)
    P = np.asarray(recon.points_B, float)
    N = np.asarray(recon.normals_B, float)
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    bad_n = ~np.isfinite(norm[:, 0]) | (norm[:, 0] < 1e-9)
    N = np.where(bad_n[:, None], 0.0, N / np.where(bad_n[:, None], 1.0, norm))
    if config.normal_neighbours > 0 and len(P) > config.normal_neighbours:
        N = pca_normals(P, N, config.normal_neighbours)
    warnings: list[str] = []
    frame = fit_face_frame(recon.landmarks_B, config.min_landmarks)
    L = fill_missing_landmarks(recon.landmarks_B, frame)
    n_missing = 468 - frame.n_used
    if n_missing:
        warnings.append(f"{n_missing} landmarks missing, filled from the fitted canonical face")
    cut = cut_cloud(P, N, L, recon.anchors, config)
    missing = ~np.all(np.isfinite(np.asarray(recon.landmarks_B, float)), axis=1)

    anatomical: dict[str, Region] = {}
    for li, key in enumerate(LABEL_KEYS[:N_REGIONS]):
        idx = np.flatnonzero(cut.labels == li).astype(np.int64)
        name, side = split_key(key)
        w: list[str] = []
        loop = REGION_LOOPS[key]
        frac_missing = float(missing[list(loop)].mean())
        if frac_missing > 0.5:
            w.append(f"{key}: {frac_missing:.0%} of its boundary landmarks were not located")
        feats = None
        if len(idx) >= config.min_region_points:
            feats = region_features(P[idx], N[idx])
        else:
            w.append(f"{key}: only {len(idx)} points (need {config.min_region_points})")
        anatomical[key] = Region(
            key=key,
            name=name,
            side=side,
            point_indices=idx,
            features=feats,
            members=[key],
            view=cut.best_view[key],
            flagged=bool(w),
            warnings=w,
            landmark_indices=sorted({int(v) for v in region_triangles()[key].ravel()}),
        )
    feats = {k: r.features for k, r in anatomical.items()}
    if all(f is None for f in feats.values()):
        raise ReconstructionError(
            "Reconstruction.points_B: no region has enough points - is the cloud the face?"
        )
    thresholds = compute_thresholds(feats)
    for r in anatomical.values():
        r.complex = is_complex(r.features, thresholds)
    cleaning = merge_cleaning(
        anatomical,
        P,
        N,
        frame,
        thresholds,
        L,
        config.min_region_points,
        config.medial_max_angle_deg,
    )
    for r in cleaning.values():
        r.view = best_view(r.features, recon.anchors)
    up_B = frame.R_BF[:, 1]
    kw = dict(
        connection_cost=config.connection_cost,
        connection_length_m=config.connection_length_m,
        spread_reference_rad=config.spread_reference_rad,
    )
    c16 = complexity_score(anatomical, up_B, **kw)
    c9 = complexity_score(cleaning, up_B, **kw)
    keepout = {k: L[list(loop)].copy() for k, loop in KEEPOUT_LOOPS.items()}
    hole_labels = np.arange(N_REGIONS, len(LABEL_KEYS))
    keep_idx = np.flatnonzero(np.isin(cut.labels, hole_labels)).astype(np.int64)
    flagged = [k for k, r in {**anatomical, **cleaning}.items() if r.flagged]
    for r in (*anatomical.values(), *cleaning.values()):
        for msg in r.warnings:
            if msg not in warnings:
                warnings.append(msg)
    info = {
        "face_frame": {
            "scale": frame.scale,
            "R_BF": frame.R_BF.tolist(),
            "p_BF": frame.p_BF.tolist(),
            "rms_m": frame.rms_m,
            "landmarks_used": frame.n_used,
        },
        "cut": {**cut.info, "zbuffer_cell_px": cut.cell_px},
        "view_scores": cut.view_scores,
        "landmarks_filled_B": L,
        "label_images": cut.label_images,
        "labels": cut.labels,
    }
    return FaceRegions(
        anatomical=anatomical,
        cleaning=cleaning,
        thresholds=thresholds,
        complexity={
            "anatomical": c16["total"],
            "cleaning": c9["total"],
            "anatomical_detail": c16,
            "cleaning_detail": c9,
        },
        keepout=keepout,
        keepout_loops=dict(KEEPOUT_LOOPS),
        region_loops=dict(REGION_LOOPS),
        keepout_point_indices=keep_idx,
        flagged=flagged,
        warnings=warnings,
        info=info,
    )


def regions_from_cli(args: argparse.Namespace) -> int:
    """``facewash regions RECON_DIR [--out DIR] [--overwrite]``: load the reconstruction, segment,
    write regions.json, regions/*.ply and the images; print the feature table."""
    from facewash.io.regions_io import write_regions
    from facewash.regions.merge import comparison_table

    try:
        from facewash.io.recon_io import load_reconstruction
    except ImportError as e:  # the perception stage's reader is not there yet
        raise ReconstructionError(
            f"cannot read {args.recon}: facewash.io.recon_io is not available ({e})"
        ) from e
    recon_dir = Path(args.recon)
    recon = load_reconstruction(recon_dir)
    from facewash.config import load_config

    cfg = load_config(getattr(args, "config", None), getattr(args, "set", None)).regions
    regions = segment(recon, cfg)
    out = Path(args.out) if args.out is not None else recon_dir
    written = write_regions(
        regions,
        recon,
        out,
        overwrite=bool(getattr(args, "overwrite", False)),
        allow_existing_dir=args.out is None,
    )
    print(comparison_table(regions.anatomical, regions.thresholds))
    print(
        f"complexity: anatomical (16) {regions.complexity['anatomical']:.2f}, "
        f"cleaning (9) {regions.complexity['cleaning']:.2f}"
    )
    for w in regions.warnings:
        print(f"warning: {w}")
    print(f"wrote {len(written)} files to {out}")
    return 0
