"""Writing the regions stage's outputs (``facewash.regions/1``).

``write_regions(regions, recon, out_dir)`` writes::

    OUT/regions.json                 the schema of shared/spec/formats.md + extra fields
    OUT/regions/KEY.ply              points of the 9 cleaning regions in {B} (the planner's input)
    OUT/regions/anatomical/KEY.ply   points of the 16 anatomical regions in {B}
    OUT/regions_VIEW.png             each anchor photo with the region polygons drawn over it
    OUT/regions_cloud.png            orthographic front view of the cloud coloured by region

KEY is the region key ("forehead", "left_orbital", "labial_mental", ...). PLY files are binary
little-endian with float x y z nx ny nz (m, {B}) and uchar red green blue. All numbers in
regions.json are metres / 1/m / 1/m^2 / radians; ``null`` where a value is not available.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from facewash.perception.types import Reconstruction
from facewash.regions.definitions import REGION_LOOPS
from facewash.regions.merge import METHOD_TABLE, METHOD_THRESHOLDS
from facewash.regions.types import FaceRegions, Region

__all__ = [
    "REGIONS_FORMAT",
    "RegionsOutputError",
    "regions_to_json",
    "write_ply",
    "read_ply",
    "read_regions",
    "write_regions",
    "region_colors",
]

REGIONS_FORMAT = "facewash.regions/1"


class RegionsOutputError(ValueError):
    """The output folder cannot be written (names the folder / file)."""


def _num(v: float | None) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _region_json(r: Region, cleaning: bool) -> dict[str, Any]:
    f = r.features
    d: dict[str, Any] = {"name": r.name, "side": r.side}
    if cleaning:
        # anatomical keys; "parts" says which half of a split zygomatic/buccal region is in
        members: list[str] = []
        for m in r.members:
            base = m.split("_", 1)[1] if m.startswith(("medial_", "lateral_")) else m
            if base not in members:
                members.append(base)
        d["members"] = members
        d["parts"] = list(r.members)
    d["points"] = r.n_points
    d["surface_variation"] = _num(f.surface_variation) if f else None
    d["mean_curvature"] = _num(f.mean_curvature) if f else None
    d["gaussian_curvature"] = _num(f.gaussian_curvature) if f else None
    d["complex"] = bool(r.complex)
    # extras
    d["key"] = r.key
    d["ply"] = f"regions/{r.key}.ply" if cleaning else f"regions/anatomical/{r.key}.ply"
    d["view"] = r.view
    d["landmarks"] = list(r.landmark_indices)
    d["flagged"] = bool(r.flagged)
    d["warnings"] = list(r.warnings)
    if f is not None:
        d["normal_spread"] = _num(f.normal_spread)
        d["centroid"] = [float(x) for x in f.centroid_B]
        d["normal"] = [float(x) for x in f.normal_B]
        d["quadric"] = [float(x) for x in f.quadric]
        d["quadric_rms"] = _num(f.rms_residual)
    if not cleaning:
        d["loop"] = list(REGION_LOOPS[r.key])
    return d


def regions_to_json(regions: FaceRegions) -> dict[str, Any]:
    """The regions.json document (a dict) of ``regions``."""

    def clean_detail(c: dict[str, Any]) -> dict[str, Any]:
        return {
            "total": _num(c.get("total")),
            "connection": _num(c.get("connection")),
            "nonuniformity": _num(c.get("nonuniformity")),
            "order": list(c.get("order", [])),
        }

    keepout = {}
    for k, pts in regions.keepout.items():
        keepout[k] = {
            "loop": list(regions.keepout_loops[k]),
            "points": [
                [float(x) for x in p] if np.all(np.isfinite(p)) else None
                for p in np.asarray(pts, float)
            ],
        }
    return {
        "format": REGIONS_FORMAT,
        "frame": "base",
        "anatomical": [_region_json(r, False) for r in regions.anatomical.values()],
        "thresholds": {
            **{k: _num(v) for k, v in regions.thresholds.items()},
            "rule": "mean + 1 std over the anatomical regions",
            "applied_to": "surface variation, |mean curvature|, |gaussian curvature|",
            "method": dict(METHOD_THRESHOLDS),
        },
        "cleaning": [_region_json(r, True) for r in regions.cleaning.values()],
        "complexity": {
            "anatomical": _num(regions.complexity["anatomical"]),
            "cleaning": _num(regions.complexity["cleaning"]),
            "anatomical_detail": clean_detail(regions.complexity.get("anatomical_detail", {})),
            "cleaning_detail": clean_detail(regions.complexity.get("cleaning_detail", {})),
            "formula": "sum over N-1 connections (c0 + length/L) + sum over regions "
            "(normal spread / sigma_ref); see facewash.regions.complexity",
        },
        "keepout": keepout,
        "keepout_points": int(len(regions.keepout_point_indices)),
        "method_table": {
            k: dict(
                zip(("surface_variation", "mean_curvature", "gaussian_curvature"), v, strict=True)
            )
            for k, v in METHOD_TABLE.items()
        },
        "flagged": list(regions.flagged),
        "warnings": list(regions.warnings),
        "curvature_sign": "H > 0 where the surface bulges outwards (sphere: H = 1/R, K = 1/R^2)",
    }


def write_ply(path: Path, points: np.ndarray, normals: np.ndarray, colors: np.ndarray) -> None:
    """Binary PLY of points (N, 3) m, normals (N, 3), colours (N, 3) in [0, 1]."""
    P = np.asarray(points, np.float32).reshape(-1, 3)
    N = np.asarray(normals, np.float32).reshape(-1, 3)
    C = np.clip(np.round(np.asarray(colors, float).reshape(-1, 3) * 255), 0, 255).astype(np.uint8)
    dt = np.dtype(
        [(n, "<f4") for n in ("x", "y", "z", "nx", "ny", "nz")]
        + [(n, "u1") for n in ("red", "green", "blue")]
    )
    arr = np.empty(len(P), dtype=dt)
    for i, n in enumerate(("x", "y", "z")):
        arr[n] = P[:, i]
    for i, n in enumerate(("nx", "ny", "nz")):
        arr[n] = N[:, i]
    for i, n in enumerate(("red", "green", "blue")):
        arr[n] = C[:, i]
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment facewash region, frame base, metres\n"
        f"element vertex {len(P)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(arr.tobytes())


def read_ply(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a PLY written by :func:`write_ply`: points, normals (float64) and colours in [0, 1]."""
    data = Path(path).read_bytes()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply") or end < 0:
        raise RegionsOutputError(f"{path}: not a PLY file")
    header = data[:end].decode("ascii").splitlines()
    n = next(int(h.split()[2]) for h in header if h.startswith("element vertex"))
    dt = np.dtype(
        [(k, "<f4") for k in ("x", "y", "z", "nx", "ny", "nz")]
        + [(k, "u1") for k in ("red", "green", "blue")]
    )
    arr = np.frombuffer(data[end + len(b"end_header\n") :], dtype=dt, count=n)
    P = np.column_stack([arr["x"], arr["y"], arr["z"]]).astype(float)
    N = np.column_stack([arr["nx"], arr["ny"], arr["nz"]]).astype(float)
    C = np.column_stack([arr["red"], arr["green"], arr["blue"]]).astype(float) / 255.0
    return P, N, C


def read_regions(
    out_dir: Path, which: str = "cleaning"
) -> tuple[dict[str, Any], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Read a folder written by :func:`write_regions`: the regions.json document and, for the
    ``which`` ("cleaning" or "anatomical") regions, key -> (points (N, 3), normals (N, 3)) in {B}.
    Raises :class:`RegionsOutputError` naming the file on a missing or malformed input."""
    root = Path(out_dir)
    jpath = root / "regions.json"
    if not jpath.is_file():
        raise RegionsOutputError(f"{jpath}: missing (not a folder written by 'facewash regions')")
    try:
        doc = json.loads(jpath.read_text())
    except json.JSONDecodeError as e:
        raise RegionsOutputError(f"{jpath}: not valid JSON ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != REGIONS_FORMAT:
        raise RegionsOutputError(f"{jpath}: field 'format' must be '{REGIONS_FORMAT}'")
    if which not in ("cleaning", "anatomical") or not isinstance(doc.get(which), list):
        raise RegionsOutputError(f"{jpath}: no list '{which}'")
    clouds = {}
    for e in doc[which]:
        key = e.get("key") or (f"{e['side']}_{e['name']}" if e.get("side") else e["name"])
        sub = "regions" if which == "cleaning" else "regions/anatomical"
        path = root / str(e.get("ply", f"{sub}/{key}.ply"))
        if not path.is_file():
            raise RegionsOutputError(f"{jpath}: {which} region '{key}': missing {path}")
        P, N, _ = read_ply(path)
        if len(P) != int(e.get("points", len(P))):
            raise RegionsOutputError(f"{path}: {len(P)} points, regions.json says {e['points']}")
        clouds[key] = (P, N)
    return doc, clouds


def region_colors(keys: list[str]) -> dict[str, tuple[int, int, int]]:
    """A fixed, distinct RGB colour per key (HSV wheel)."""
    out = {}
    for i, k in enumerate(keys):
        h = int(180 * ((i * 0.61803398875) % 1.0))
        hsv = np.uint8([[[h, 200, 235]]])
        out[k] = tuple(int(x) for x in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])
    return out


def _project(p_B: np.ndarray, X_BC: np.ndarray, K: np.ndarray) -> np.ndarray:
    p_C = (p_B - X_BC[:3, 3]) @ X_BC[:3, :3]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (p_C @ K.T)[:, :2] / p_C[:, 2:3]
    return uv


def _view_image(regions: FaceRegions, recon: Reconstruction, name: str) -> np.ndarray:
    view = recon.anchors[name]
    photo = np.asarray(view.color, np.uint8)
    if photo.ndim != 3:
        photo = np.zeros((view.intrinsics.height, view.intrinsics.width, 3), np.uint8)
    img = photo.copy()
    labels_img = regions.info.get("label_images", {}).get(name)
    keys = list(REGION_LOOPS)
    cols = region_colors(keys)
    if labels_img is not None and labels_img.shape == img.shape[:2]:
        over = np.zeros_like(img)
        for li, k in enumerate(keys):
            over[labels_img == li] = cols[k]
        m = (labels_img >= 0) & (labels_img < len(keys))
        img[m] = (0.55 * img[m] + 0.45 * over[m]).astype(np.uint8)
    L = np.asarray(regions.info.get("landmarks_filled_B"), float)
    if L.shape == (468, 3):
        uv = _project(L, view.X_BC, view.intrinsics.K())
        for k in keys:
            pts = uv[list(REGION_LOOPS[k])]
            if np.all(np.isfinite(pts)):
                cv2.polylines(img, [np.round(pts).astype(np.int32)], True, cols[k], 1, cv2.LINE_AA)
        for loop in regions.keepout_loops.values():
            pts = uv[list(loop)]
            if np.all(np.isfinite(pts)):
                cv2.polylines(img, [np.round(pts).astype(np.int32)], True, (255, 0, 0), 1)
    cv2.putText(img, f"regions: {name} view", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255,) * 3)
    return img


def _cloud_image(
    regions: FaceRegions, recon: Reconstruction, which: str, px_per_m: float = 2500.0
) -> np.ndarray:
    P = np.asarray(recon.points_B, float)
    ff = regions.info.get("face_frame")
    R = np.asarray(ff["R_BF"]) if ff else np.eye(3)
    p0 = np.asarray(ff["p_BF"]) if ff else P.mean(0)
    q = (P - p0) @ R  # face frame: x person's left, y up, z out of the face
    group = regions.cleaning if which == "cleaning" else regions.anatomical
    keys = list(group)
    cols = region_colors(keys)
    lab = -np.ones(len(P), dtype=np.int64)
    for i, k in enumerate(keys):
        lab[group[k].point_indices] = i
    lab[regions.keepout_point_indices] = -2
    sel = np.abs(q[:, 0]) < 0.15
    lo, hi = q[sel, :2].min(0) - 0.01, q[sel, :2].max(0) + 0.01
    W, H = int((hi[0] - lo[0]) * px_per_m) + 1, int((hi[1] - lo[1]) * px_per_m) + 1
    W, H = min(W, 2000), min(H, 2000)
    img = np.full((H, W, 3), 255, np.uint8)
    u = ((q[:, 0] - lo[0]) * px_per_m).astype(int)
    v = ((hi[1] - q[:, 1]) * px_per_m).astype(int)
    order = np.argsort(q[:, 2])  # far first
    palette = np.array([cols[k] for k in keys] + [(0, 0, 0), (170, 170, 170)], np.uint8)
    c_idx = np.where(lab >= 0, lab, np.where(lab == -2, len(keys), len(keys) + 1))
    for du in (0, 1):
        for dv in (0, 1):
            uu, vv = u[order] + du, v[order] + dv
            ok = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
            img[vv[ok], uu[ok]] = palette[c_idx[order][ok]]
    panel = np.full((max(H, 18 + 16 * (len(keys) + 1)), 190, 3), 255, np.uint8)
    y = 18
    for k in [*keys, "keep-out"]:
        c = cols.get(k, (0, 0, 0))
        cv2.rectangle(panel, (6, y - 10), (18, y + 2), c, -1)
        cv2.putText(panel, k, (24, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        y += 16
    canvas = np.full((max(H, panel.shape[0]), W + panel.shape[1], 3), 255, np.uint8)
    canvas[:H, :W] = img
    canvas[: panel.shape[0], W:] = panel
    return canvas


def write_regions(
    regions: FaceRegions,
    recon: Reconstruction,
    out_dir: Path,
    overwrite: bool = False,
    allow_existing_dir: bool = False,
) -> list[Path]:
    """Write regions.json, the region PLYs and the images into ``out_dir``; returns the paths.

    Refuses (:class:`RegionsOutputError`) a non-empty ``out_dir`` unless ``overwrite`` (replace
    our own files) or ``allow_existing_dir`` (add our files next to others, e.g. into the
    reconstruction folder, but never replace any existing file)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise RegionsOutputError(f"{out}: exists and is not a folder")
    targets = [out / "regions.json"]
    targets += [out / "regions" / f"{k}.ply" for k in regions.cleaning]
    targets += [out / "regions" / "anatomical" / f"{k}.ply" for k in regions.anatomical]
    targets += [out / f"regions_{v}.png" for v in recon.anchors]
    targets += [out / "regions_cloud.png", out / "regions_cloud_anatomical.png"]
    if out.exists() and any(out.iterdir()) and not overwrite:
        existing = [t for t in targets if t.exists()]
        if not allow_existing_dir or existing:
            what = f"{existing[0]} exists" if existing else "the folder is not empty"
            raise RegionsOutputError(
                f"{out}: refusing to write regions ({what}); choose an empty --out folder"
            )
    (out / "regions" / "anatomical").mkdir(parents=True, exist_ok=True)
    P = np.asarray(recon.points_B, float)
    N = np.asarray(recon.normals_B, float)
    C = np.asarray(recon.colors, float)
    if C.shape != P.shape:
        C = np.full_like(P, 0.7)
    if C.size and C.max() > 1.0:
        C = C / 255.0
    written: list[Path] = []
    doc = regions_to_json(regions)
    targets[0].write_text(json.dumps(doc, indent=1))
    written.append(targets[0])
    for group, sub in ((regions.cleaning, out / "regions"), (regions.anatomical, None)):
        for k, r in group.items():
            path = (sub / f"{k}.ply") if sub else out / "regions" / "anatomical" / f"{k}.ply"
            idx = r.point_indices
            write_ply(path, P[idx], N[idx], C[idx])
            written.append(path)
    for v in recon.anchors:
        img = _view_image(regions, recon, v)
        path = out / f"regions_{v}.png"
        cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        written.append(path)
    for which, name in (("cleaning", "regions_cloud.png"), ("anatomical", None)):
        path = out / (name or "regions_cloud_anatomical.png")
        cv2.imwrite(str(path), cv2.cvtColor(_cloud_image(regions, recon, which), cv2.COLOR_RGB2BGR))
        written.append(path)
    return written
