"""Save and load a reconstruction folder (output of ``facewash reconstruct``).

```
RECON/
  face.ply             fused cloud in {B} with outward normals and colours (binary PLY)
  landmarks.json       facewash.landmarks/1: 468 points in {B} (null where unknown) + view
  reconstruction.json  facewash.reconstruction/1: anchors (X_BC, intrinsics, landmarks_px,
                       image), per-frame reports, info
  anchors/NAME.png     the anchor colour images (RGB)
```
Metres; poses 4x4 nested lists, row-major, ``T_a_b`` = frame b in frame a.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import open3d as o3d

from facewash.io.capture import CameraIntrinsics, ensure_empty_dir
from facewash.perception.types import AnchorView, Reconstruction
from facewash.robot.transforms import is_rigid

LANDMARKS_FORMAT = "facewash.landmarks/1"
RECON_FORMAT = "facewash.reconstruction/1"

__all__ = [
    "LANDMARKS_FORMAT",
    "RECON_FORMAT",
    "ReconIOError",
    "save_reconstruction",
    "load_reconstruction",
    "write_landmarks",
    "read_landmarks",
    "write_cloud",
    "read_cloud",
]


class ReconIOError(ValueError):
    """A reconstruction folder or file is missing or malformed (names the file and field)."""


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    return x


def write_landmarks(path: str | Path, landmarks_B: np.ndarray, view: list[str | None]) -> Path:
    """Write ``landmarks.json`` (facewash.landmarks/1): 468 points in {B} (m), null for NaN."""
    lm = np.asarray(landmarks_B, float)
    if lm.shape != (468, 3) or len(view) != 468:
        raise ReconIOError(f"{path}: need 468 landmarks and 468 view names, got {lm.shape}")
    pts = [None if not np.all(np.isfinite(p)) else [float(v) for v in p] for p in lm]
    doc = {"format": LANDMARKS_FORMAT, "frame": "base", "points": pts, "view": list(view)}
    path = Path(path)
    path.write_text(json.dumps(doc, indent=1))
    return path


def read_landmarks(path: str | Path) -> tuple[np.ndarray, list[str | None]]:
    """Read ``landmarks.json``: (468,3) in {B} with NaN rows for null, and the view names."""
    path = Path(path)
    if not path.is_file():
        raise ReconIOError(f"{path}: missing")
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ReconIOError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != LANDMARKS_FORMAT:
        raise ReconIOError(f"{path}: field 'format' must be '{LANDMARKS_FORMAT}'")
    if doc.get("frame") != "base":
        raise ReconIOError(f"{path}: field 'frame' must be 'base', got {doc.get('frame')!r}")
    pts, view = doc.get("points"), doc.get("view")
    if not isinstance(pts, list) or len(pts) != 468:
        raise ReconIOError(f"{path}: field 'points' must be a list of 468 entries")
    if not isinstance(view, list) or len(view) != 468:
        raise ReconIOError(f"{path}: field 'view' must be a list of 468 entries")
    out = np.full((468, 3), np.nan)
    for i, p in enumerate(pts):
        if p is None:
            continue
        if not isinstance(p, list) or len(p) != 3:
            raise ReconIOError(f"{path}: points[{i}] must be [x, y, z] or null")
        out[i] = p
    return out, view


def write_cloud(
    path: str | Path, points: np.ndarray, normals: np.ndarray, colors: np.ndarray
) -> Path:
    """Write a binary PLY with points (N,3) m, normals (N,3) and colours (N,3) in [0, 1]."""
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, float))
    pc.colors = o3d.utility.Vector3dVector(np.clip(np.asarray(colors, float), 0, 1))
    if not o3d.io.write_point_cloud(str(path), pc, write_ascii=False):
        raise OSError(f"{path}: could not write the point cloud")
    return Path(path)


def read_cloud(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a PLY: points (N,3), normals (N,3), colours (N,3) (zeros when absent)."""
    path = Path(path)
    if not path.is_file():
        raise ReconIOError(f"{path}: missing")
    pc = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pc.points)
    if len(pts) == 0:
        raise ReconIOError(f"{path}: no points (not a point cloud PLY?)")
    if not pc.has_normals():
        raise ReconIOError(f"{path}: the cloud has no normals (nx, ny, nz)")
    cols = np.asarray(pc.colors) if pc.has_colors() else np.zeros_like(pts)
    return pts.copy(), np.asarray(pc.normals).copy(), cols.copy()


def save_reconstruction(
    recon: Reconstruction, out_dir: str | Path, overwrite: bool = False
) -> Path:
    """Write ``recon`` into the new or empty folder ``out_dir`` (refuses a non-empty one unless
    ``overwrite``). Returns the folder."""
    out = ensure_empty_dir(Path(out_dir), "reconstruction", overwrite)
    (out / "anchors").mkdir(exist_ok=True)
    write_cloud(out / "face.ply", recon.points_B, recon.normals_B, recon.colors)
    write_landmarks(out / "landmarks.json", recon.landmarks_B, recon.landmark_view)
    anchors = {}
    for name, a in recon.anchors.items():
        img = f"anchors/{name}.png"
        cv2.imwrite(str(out / img), cv2.cvtColor(a.color, cv2.COLOR_RGB2BGR))
        anchors[name] = {
            "T_base_camera": np.asarray(a.X_BC).tolist(),
            "camera": a.intrinsics.to_json(),
            "landmarks_px": None if a.landmarks_px is None else np.asarray(a.landmarks_px).tolist(),
            "image": img,
        }
    doc = {
        "format": RECON_FORMAT,
        "frame": "base",
        "cloud": "face.ply",
        "landmarks": "landmarks.json",
        "anchors": anchors,
        "frame_reports": recon.frame_reports,
        "info": recon.info,
        "T_flange_camera": None if recon.X_EC is None else np.asarray(recon.X_EC).tolist(),
    }
    (out / "reconstruction.json").write_text(json.dumps(_jsonable(doc), indent=1))
    return out


def load_reconstruction(recon_dir: str | Path) -> Reconstruction:
    """Load a folder written by ``save_reconstruction`` back into a ``Reconstruction``."""
    root = Path(recon_dir)
    jpath = root / "reconstruction.json"
    if not jpath.is_file():
        raise ReconIOError(f"{jpath}: missing (not a folder written by 'facewash reconstruct')")
    try:
        doc = json.loads(jpath.read_text())
    except json.JSONDecodeError as e:
        raise ReconIOError(f"{jpath}: not valid JSON ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != RECON_FORMAT:
        raise ReconIOError(f"{jpath}: field 'format' must be '{RECON_FORMAT}'")
    pts, nrm, cols = read_cloud(root / str(doc.get("cloud", "face.ply")))
    lm, view = read_landmarks(root / str(doc.get("landmarks", "landmarks.json")))
    anchors: dict[str, AnchorView] = {}
    araw = doc.get("anchors")
    if not isinstance(araw, dict):
        raise ReconIOError(f"{jpath}: missing object 'anchors'")
    for name, a in araw.items():
        where = f"{jpath}: anchors.{name}"
        try:
            X_BC = np.array(a["T_base_camera"], float)
            cam = a["camera"]
            intr = CameraIntrinsics.from_json(cam)
        except (KeyError, TypeError, ValueError) as e:
            raise ReconIOError(f"{where}: missing or malformed field ({e})") from None
        if not is_rigid(X_BC, tol=1e-5):
            raise ReconIOError(f"{where}.T_base_camera: not a rigid transform")
        img_path = root / str(a.get("image", ""))
        img = cv2.imread(str(img_path), cv2.IMREAD_COLOR)
        if img is None:
            raise ReconIOError(f"{where}: cannot read image {img_path}")
        lpx = a.get("landmarks_px")
        anchors[name] = AnchorView(
            name,
            X_BC,
            intr,
            cv2.cvtColor(img, cv2.COLOR_BGR2RGB),
            None if lpx is None else np.array(lpx, float),
        )
    return Reconstruction(
        points_B=pts,
        normals_B=nrm,
        colors=cols,
        landmarks_B=lm,
        landmark_view=view,
        anchors=anchors,
        frame_reports=list(doc.get("frame_reports", [])),
        info=dict(doc.get("info", {})),
        X_EC=_hand_eye(doc, jpath),
    )


def _hand_eye(doc: dict, jpath: Path) -> np.ndarray | None:
    """reconstruction.json ``T_flange_camera`` (or, written before it, ``info.X_EC_estimated``)
    as a rigid 4x4, None when absent."""
    raw = doc.get("T_flange_camera", (doc.get("info") or {}).get("X_EC_estimated"))
    if raw is None:
        return None
    try:
        X = np.array(raw, dtype=float)
    except (TypeError, ValueError):
        X = np.zeros(0)
    if X.shape != (4, 4) or not is_rigid(X, tol=1e-5):
        raise ReconIOError(f"{jpath}: T_flange_camera is not a rigid 4x4 transform")
    return X
