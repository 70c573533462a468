"""Writing the plan directory (``facewash.plan/1``): every file of a planned capture.

``write_plan_dir`` writes face.ply, landmarks.json, regions.json + regions/*.ply, one
``trajectories/NAME.csv`` per planned region and plan.json (format, version, method, the
planning ``parameters`` (flat, under the names they always had), the full effective
``config`` of all three stages (nested by section), tool, capture hash,
head model, per-region metrics, validity, timings and ``files``: relative path -> SHA-256 of
every other file written). See ``shared/spec/formats.md`` and :mod:`facewash.io.plan_io`.
Units: m, rad, s; every pose and point in the arm base {B}.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from facewash.io.plan_io import hash_files, sha256_file, write_plan_json, write_trajectory_csv

if TYPE_CHECKING:
    from facewash.perception.types import Reconstruction
    from facewash.planning.config import PlanConfig
    from facewash.planning.result import PlanResult, RegionPlan
    from facewash.regions.types import FaceRegions

__all__ = ["write_plan_dir", "region_entry"]


def region_entry(rp: RegionPlan) -> dict[str, Any]:
    """The plan.json entry of one planned region: validity, failures, metrics, knots."""
    d: dict[str, Any] = {
        "name": rp.name,
        "method": rp.method,
        "valid": bool(rp.valid),
        "failures": list(rp.failures),
        "configuration": list(rp.config) if rp.config is not None else None,
        "trajectory": f"trajectories/{rp.name}.csv" if rp.samples >= 2 else None,
        "planning_time": rp.planning_time,
    }
    d.update(rp.metrics)
    d["samples"] = rp.samples
    d["duration"] = float(rp.t[-1] - rp.t[0]) if rp.samples else 0.0
    d["waypoints_B"] = np.asarray(rp.waypoints_B).tolist()
    if rp.knots_X_BT is not None and len(rp.knots_X_BT):
        d["knots_X_BT"] = np.asarray(rp.knots_X_BT).tolist()
    return d


def _write_data_files(
    out: Path, result: PlanResult, recon: Reconstruction, regions: FaceRegions
) -> list[Path]:
    """face.ply, landmarks.json, the regions and the trajectory CSVs; returns the files."""
    from facewash.io.recon_io import write_cloud, write_landmarks
    from facewash.io.regions_io import write_regions

    written = [write_cloud(out / "face.ply", recon.points_B, recon.normals_B, recon.colors)]
    written.append(write_landmarks(out / "landmarks.json", recon.landmarks_B, recon.landmark_view))
    written += [Path(p) for p in write_regions(regions, recon, out, allow_existing_dir=True)]
    (out / "trajectories").mkdir(exist_ok=True)
    for rp in result.regions.values():
        if rp.samples >= 2:
            path = out / "trajectories" / f"{rp.name}.csv"
            written.append(write_trajectory_csv(path, rp.t, rp.X_BT, rp.Q))
    return [p for p in written if p.is_file()]


def _head_model_entry(cfg: PlanConfig, result: PlanResult) -> dict[str, Any]:
    c = cfg.collision
    return {
        "kind": c.head_model,
        "description": "overlapping convex pieces of the fused cloud (Drake Convex)"
        if c.head_model == "patches"
        else "union of spheres on the voxel-downsampled fused cloud",
        "voxel": c.head_voxel,
        "sphere_radius": c.head_sphere_radius if c.head_model == "spheres" else None,
        "geometries": result.info.get("head_geometries"),
    }


def write_plan_dir(
    out: Path,
    result: PlanResult,
    recon: Reconstruction,
    regions: FaceRegions,
    cfg: PlanConfig,
    capture_json: Path | None,
    timings: dict[str, float],
    config: dict[str, Any] | None = None,
    X_EC: np.ndarray | None = None,
) -> list[Path]:
    """Write the plan folder ``out`` (already checked empty); returns the files written.
    ``config``: the full effective configuration (:func:`facewash.config.config_to_dict`),
    embedded as plan.json ``config`` so that ``--config plan.json`` plans the same again;
    ``X_EC``: the hand-eye transform the plan used (camera in flange, 4x4, m), written as
    ``T_flange_camera``. Last, ``plan.sha256`` (the digest of plan.json, which ``files``
    cannot cover) is written beside plan.json."""
    from facewash import __version__
    from facewash.io.plan_digest import write_plan_digest

    out.mkdir(parents=True, exist_ok=True)
    written = _write_data_files(out, result, recon, regions)
    doc = {
        "format": "facewash.plan/1",
        "version": __version__,
        "software": "facewash",
        "method": result.method,
        "frame": "base",
        "parameters": cfg.flat_parameters(),
        "config": config,
        "tool": {
            "T_flange_tool": cfg.tool.X_ET().tolist(),
            "brush_radius": cfg.tool.brush_radius,
            "brush_length": cfg.tool.brush_length,
            "tool_length": cfg.tool.tool_length,
            "housing_radius": cfg.tool.housing_radius,
        },
        "capture": {
            "path": str(capture_json) if capture_json is not None else None,
            "sha256": sha256_file(capture_json) if capture_json is not None else None,
        },
        "head_model": _head_model_entry(cfg, result),
        "T_flange_camera": None if X_EC is None else np.asarray(X_EC, dtype=float).tolist(),
        "regions": {k: region_entry(rp) for k, rp in result.regions.items()},
        "valid": bool(result.valid),
        "timings": timings,
        "workers": result.info.get("workers"),
        "files": hash_files(out, written),
    }
    written.append(write_plan_json(out / "plan.json", doc))
    (out / "plan.sha256").unlink(missing_ok=True)  # stale once plan.json is (re)written
    written.append(write_plan_digest(out))
    return written
