"""Accuracy of a reconstruction against a simulated capture's ground truth (``truth.json``).

Landmark 3D error (m) in {B} vs ``landmarks_base``, per face area; the fused cloud's
unsigned distance (m) to the true head mesh (OBJ in {H}, placed by ``T_base_head``); and, when
the truth carries the true camera poses, the camera pose error at the anchors.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np
import open3d as o3d

from facewash.io.capture import Truth
from facewash.perception.types import Reconstruction
from facewash.robot.transforms import invert, rotation_angle, transform_points

# MediaPipe's FACEMESH_FACE_OVAL (the face outline): on the silhouette in every view, the least
# well-defined landmarks; reported apart from the inner ones.
FACE_OVAL = (
    10, 21, 54, 58, 67, 93, 103, 109, 127, 132, 136, 148, 149, 150, 152, 162, 172, 176,
    234, 251, 284, 288, 297, 323, 332, 338, 356, 361, 365, 377, 378, 379, 389, 397, 400, 454,
)  # fmt: skip

__all__ = [
    "FACE_OVAL",
    "landmark_areas",
    "evaluate",
    "format_evaluation",
    "cloud_distance_to_mesh",
    "true_camera_poses",
]


@lru_cache(maxsize=1)
def _canonical() -> np.ndarray:
    text = resources.files("facewash.data").joinpath("canonical_face_model.obj").read_text()
    v = [list(map(float, ln.split()[1:4])) for ln in text.splitlines() if ln.startswith("v ")]
    return np.array(v)  # cm, MediaPipe order


def landmark_areas() -> dict[str, np.ndarray]:
    """Coarse face areas (forehead, eyes, nose, mouth, chin, cheeks) as landmark index arrays,
    from the canonical face model (a benchmark breakdown, not the anatomical regions)."""
    v = _canonical()
    x, y, z = np.abs(v[:, 0]), v[:, 1], v[:, 2]
    area = np.full(len(v), "cheeks", dtype=object)
    area[y <= -6.5] = "chin"
    area[(x < 3.5) & (y > -6.5) & (y <= -3.0)] = "mouth"
    area[(x < 2.0) & (y > -3.0) & (y <= 4.5) & (z > 4.0)] = "nose"
    area[(x >= 1.5) & (x < 6.0) & (y > 1.5) & (y <= 4.5) & ~((x < 2.0) & (z > 4.0))] = "eyes"
    area[y > 4.5] = "forehead"
    return {
        a: np.flatnonzero(area == a)
        for a in ("forehead", "eyes", "nose", "mouth", "chin", "cheeks")
    }


def cloud_distance_to_mesh(points_B: np.ndarray, mesh_path: Any, X_BH: np.ndarray) -> np.ndarray:
    """Unsigned distance (m) of each point (N,3) in {B} to the mesh (OBJ in {H}) at ``X_BH``."""
    mesh = o3d.io.read_triangle_mesh(str(mesh_path))
    if len(mesh.triangles) == 0:
        raise ValueError(f"{mesh_path}: no triangles in the truth mesh")
    V = transform_points(X_BH, np.asarray(mesh.vertices))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(V.astype(np.float32)),
        o3d.core.Tensor(np.asarray(mesh.triangles).astype(np.uint32)),
    )
    d = scene.compute_distance(o3d.core.Tensor(np.asarray(points_B, np.float32)))
    return d.numpy().astype(float)


def _stats(e: np.ndarray) -> dict[str, float]:
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"n": 0, "median": np.nan, "p95": np.nan, "max": np.nan, "rms": np.nan}
    return {
        "n": int(e.size),
        "median": float(np.median(e)),
        "p95": float(np.percentile(e, 95)),
        "max": float(e.max()),
        "rms": float(np.sqrt(np.mean(e**2))),
    }


def evaluate(recon: Reconstruction, truth: Truth, face_distance: float = 0.35) -> dict[str, Any]:
    """Errors of ``recon`` vs ``truth`` (metres; rotations in radians). The anchor pose error
    (registration drift + hand-eye error) is given as camera translation, rotation, and the
    displacement ``at_face`` of a point ``face_distance`` m along the camera axis."""
    err = np.linalg.norm(recon.landmarks_B - truth.landmarks_B, axis=1)
    out: dict[str, Any] = {"landmarks": _stats(err), "landmarks_missing": int(np.isnan(err).sum())}
    out["landmark_areas"] = {a: _stats(err[idx]) for a, idx in landmark_areas().items()}
    oval = np.zeros(len(err), bool)
    oval[list(FACE_OVAL)] = True
    out["landmarks_oval"] = _stats(err[oval])
    out["landmarks_inner"] = _stats(err[~oval])
    out["landmark_errors"] = err
    d = cloud_distance_to_mesh(recon.points_B, truth.mesh_path, truth.X_BH)
    out["cloud"] = _stats(d)
    true_cams = true_camera_poses(truth)
    if true_cams is not None and "X_BC" in recon.info:
        poses = {}
        for a, v in recon.anchors.items():
            i = _anchor_index(recon, a)
            if i is not None and i < len(true_cams):
                D = invert(true_cams[i]) @ v.X_BC
                # displacement of what the camera sees: a point on its axis at the face
                p_face = np.array([0.0, 0.0, face_distance, 1.0])
                poses[a] = {
                    "translation": float(np.linalg.norm(D[:3, 3])),
                    "rotation": rotation_angle(D[:3, :3]),
                    "at_face": float(np.linalg.norm((D @ p_face - p_face)[:3])),
                }
        out["anchor_pose_error"] = poses
        # registration drift alone (without the common offset that the hand-eye error leaves):
        # each side anchor's pose relative to the front one, vs the true relative pose
        i_f = _anchor_index(recon, "front")
        rel = {}
        if i_f is not None and "front" in recon.anchors:
            X_f, T_f = recon.anchors["front"].X_BC, true_cams[i_f]
            p_face = np.array([0.0, 0.0, face_distance, 1.0])
            for a in ("left", "right"):
                i = _anchor_index(recon, a)
                if i is None or a not in recon.anchors:
                    continue
                E = invert(invert(T_f) @ true_cams[i]) @ (invert(X_f) @ recon.anchors[a].X_BC)
                rel[a] = float(np.linalg.norm((E @ p_face - p_face)[:3]))
        out["anchor_relative_drift"] = rel
    return out


def true_camera_poses(truth: Truth) -> list[np.ndarray] | None:
    """The true camera poses X_BC per frame (``frames_true[i].T_base_camera``), if present."""
    ft = truth.raw.get("frames_true")
    if not isinstance(ft, list) or not ft or "T_base_camera" not in ft[0]:
        return None
    return [np.array(f["T_base_camera"], float) for f in ft]


def _anchor_index(recon: Reconstruction, name: str) -> int | None:
    for r in recon.frame_reports:
        if r.get("anchor") == name:
            return int(r["index"])
    return None


def format_evaluation(ev: dict[str, Any]) -> str:
    """Human-readable accuracy summary (mm)."""
    lm, cl = ev["landmarks"], ev["cloud"]
    lines = [
        f"landmark error vs truth: median {lm['median'] * 1e3:.2f} mm, p95 {lm['p95'] * 1e3:.2f} "
        f"mm, max {lm['max'] * 1e3:.2f} mm ({lm['n']} located, {ev['landmarks_missing']} missing)",
        f"  inner (without the face oval): median {ev['landmarks_inner']['median'] * 1e3:.2f} mm,"
        f" p95 {ev['landmarks_inner']['p95'] * 1e3:.2f} mm; face oval: median "
        f"{ev['landmarks_oval']['median'] * 1e3:.2f} mm",
        f"cloud distance to true surface: RMS {cl['rms'] * 1e3:.2f} mm, "
        f"p95 {cl['p95'] * 1e3:.2f} mm ({cl['n']} points)",
    ]
    for a, d in ev.get("anchor_relative_drift", {}).items():
        lines.append(f"anchor {a} relative to front: drift {d * 1e3:.2f} mm at the face")
    for a, s in ev.get("anchor_pose_error", {}).items():
        lines.append(
            f"anchor {a}: camera pose error {s['translation'] * 1e3:.2f} mm, "
            f"{np.degrees(s['rotation']):.3f} deg; {s['at_face'] * 1e3:.2f} mm at the face"
        )
    return "\n".join(lines)
