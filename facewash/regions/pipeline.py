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
from typing import Any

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


def _unit_normals(recon: Reconstruction, config: RegionConfig) -> tuple[np.ndarray, np.ndarray]:
    """The points (N,3) m and unit normals of the cloud (zero where a normal is missing),
    re-estimated by PCA over ``normal_neighbours`` points when that is > 0."""
    P = np.asarray(recon.points_B, float)
    N = np.asarray(recon.normals_B, float)
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    bad_n = ~np.isfinite(norm[:, 0]) | (norm[:, 0] < 1e-9)
    N = np.where(bad_n[:, None], 0.0, N / np.where(bad_n[:, None], 1.0, norm))
    if config.normal_neighbours > 0 and len(P) > config.normal_neighbours:
        N = pca_normals(P, N, config.normal_neighbours)
    return P, N


def _anatomical_region(
    li: int, key: str, cut: Any, P: np.ndarray, N: np.ndarray, missing: np.ndarray, min_points: int
) -> Region:
    """Anatomical region ``key`` (label ``li`` of the cut) with its curvature features, or
    flagged without them if it has fewer than ``min_points`` points or lost most of its
    boundary landmarks (``missing``: (468,) bool)."""
    idx = np.flatnonzero(cut.labels == li).astype(np.int64)
    name, side = split_key(key)
    w: list[str] = []
    frac_missing = float(missing[list(REGION_LOOPS[key])].mean())
    if frac_missing > 0.5:
        w.append(f"{key}: {frac_missing:.0%} of its boundary landmarks were not located")
    feats = None
    if len(idx) >= min_points:
        feats = region_features(P[idx], N[idx])
    else:
        w.append(f"{key}: only {len(idx)} points (need {min_points})")
    return Region(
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


def _complexity(
    anatomical: dict[str, Region],
    cleaning: dict[str, Region],
    up_B: np.ndarray,
    config: RegionConfig,
) -> dict[str, Any]:
    """The planning-complexity totals and details of the 16 and the 9 regions (``up_B``: the
    face's up axis in {B})."""
    kw = dict(
        connection_cost=config.connection_cost,
        connection_length_m=config.connection_length_m,
        spread_reference_rad=config.spread_reference_rad,
    )
    c16 = complexity_score(anatomical, up_B, **kw)
    c9 = complexity_score(cleaning, up_B, **kw)
    return {
        "anatomical": c16["total"],
        "cleaning": c9["total"],
        "anatomical_detail": c16,
        "cleaning_detail": c9,
    }


def _segment_info(frame: Any, cut: Any, L: np.ndarray) -> dict[str, Any]:
    """``FaceRegions.info``: the fitted face frame, the cut's diagnostics and label images."""
    return {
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


def _with_region_warnings(warnings: list[str], regions: list[Region]) -> list[str]:
    """``warnings`` followed by every region's own warnings, each once, in order."""
    for r in regions:
        for msg in r.warnings:
            if msg not in warnings:
                warnings.append(msg)
    return warnings


def segment(recon: Reconstruction, config: RegionConfig | None = None) -> FaceRegions:
    """Segment the fused face (cloud and landmarks in {B}) into regions.

    Raises :class:`ReconstructionError` / :class:`facewash.regions.face_frame.LandmarkError`
    (both ValueError) on malformed input or too few located landmarks. Regions with fewer than
    ``config.min_region_points`` points are returned flagged, without features."""
    config = config or RegionConfig()
    _validate(recon)
    # The points and their unit normals.
    P, N = _unit_normals(recon, config)
    # The canonical face fitted to the landmarks; the missing ones filled from it.
    warnings: list[str] = []
    frame = fit_face_frame(recon.landmarks_B, config.min_landmarks)
    L = fill_missing_landmarks(recon.landmarks_B, frame)
    n_missing = 468 - frame.n_used
    if n_missing:
        warnings.append(f"{n_missing} landmarks missing, filled from the fitted canonical face")
    # Cut the cloud by the region polygons in the anchor views.
    cut = cut_cloud(P, N, L, recon.anchors, config)
    # The 16 anatomical regions with their curvature features.
    missing = ~np.all(np.isfinite(np.asarray(recon.landmarks_B, float)), axis=1)
    anatomical = {
        key: _anatomical_region(li, key, cut, P, N, missing, config.min_region_points)
        for li, key in enumerate(LABEL_KEYS[:N_REGIONS])
    }
    feats = {k: r.features for k, r in anatomical.items()}
    if all(f is None for f in feats.values()):
        raise ReconstructionError(
            "Reconstruction.points_B: no region has enough points - is the cloud the face?"
        )
    # The complexity thresholds and the 9 cleaning regions.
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
    # The keep-out zones (their landmark loops and points) and every region's warnings.
    keepout = {k: L[list(loop)].copy() for k, loop in KEEPOUT_LOOPS.items()}
    hole_labels = np.arange(N_REGIONS, len(LABEL_KEYS))
    keep_idx = np.flatnonzero(np.isin(cut.labels, hole_labels)).astype(np.int64)
    flagged = [k for k, r in {**anatomical, **cleaning}.items() if r.flagged]
    warnings = _with_region_warnings(warnings, [*anatomical.values(), *cleaning.values()])
    return FaceRegions(
        anatomical=anatomical,
        cleaning=cleaning,
        thresholds=thresholds,
        complexity=_complexity(anatomical, cleaning, frame.R_BF[:, 1], config),
        keepout=keepout,
        keepout_loops=dict(KEEPOUT_LOOPS),
        region_loops=dict(REGION_LOOPS),
        keepout_point_indices=keep_idx,
        flagged=flagged,
        warnings=warnings,
        info=_segment_info(frame, cut, L),
    )


def regions_from_cli(args: argparse.Namespace) -> int:
    """``facewash regions RECON_DIR [--out DIR] [--overwrite]``: load the reconstruction, segment,
    write regions.json, regions/*.ply and the images; print the feature table."""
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
    written = _write_whole(regions, recon, out, into_existing=args.out is None)
    print(comparison_table(regions.anatomical, regions.thresholds))
    print(
        f"complexity: anatomical (16) {regions.complexity['anatomical']:.2f}, "
        f"cleaning (9) {regions.complexity['cleaning']:.2f}"
    )
    for w in regions.warnings:
        print(f"warning: {w}")
    print(f"wrote {len(written)} files to {out}")
    return 0


def _write_whole(regions: FaceRegions, recon: Any, out: Path, into_existing: bool) -> list[Path]:
    """Write the regions whole or not at all: into a staging folder, then renamed into place
    (a new ``out``), or, ``into_existing`` (the reconstruction folder), moved in entry by
    entry once everything is written; refused, the folder untouched, if one would replace a
    file."""
    import os
    import shutil
    import tempfile

    from facewash.io.regions_io import RegionsOutputError, write_regions
    from facewash.io.staging import staged_dir

    if not into_existing:
        with staged_dir(out, "regions") as tmp:  # refuses a non-empty out first
            written = write_regions(regions, recon, tmp)
        return [out / p.relative_to(tmp) for p in written]
    tmp = Path(tempfile.mkdtemp(prefix=".regions.partial-", dir=out.parent))
    try:
        written = write_regions(regions, recon, tmp)
        entries = sorted(tmp.iterdir())
        clash = [e.name for e in entries if (out / e.name).exists()]
        if clash:
            raise RegionsOutputError(
                f"{out}: refusing to write regions ({out / clash[0]} exists); "
                "choose an empty --out folder"
            )
        for e in entries:
            os.replace(e, out / e.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [out / p.relative_to(tmp) for p in written]
