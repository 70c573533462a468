"""MediaPipe Face Mesh (468 landmarks, static image mode) on one RGB image.

Returns pixel coordinates in the OpenCV convention (pixel centres at integers): MediaPipe's
normalised x in [0, 1] spans the image from its left edge to its right edge, so the pixel
coordinate is ``x * width - 0.5`` (and likewise for y).
"""

from __future__ import annotations

import threading

import numpy as np

__all__ = ["N_LANDMARKS", "detect_landmarks_px"]

N_LANDMARKS = 468
_lock = threading.Lock()
_meshes: dict[float, object] = {}


def _face_mesh(min_conf: float):
    import mediapipe as mp

    if min_conf not in _meshes:
        _meshes[min_conf] = mp.solutions.face_mesh.FaceMesh(
            static_image_mode=True,
            max_num_faces=1,
            refine_landmarks=False,
            min_detection_confidence=min_conf,
        )
    return _meshes[min_conf]


def detect_landmarks_px(rgb: np.ndarray, min_confidence: float = 0.5) -> np.ndarray | None:
    """The 468 Face Mesh landmarks of the (single, largest) face in ``rgb`` (H,W,3) uint8 RGB,
    as (468, 2) pixel coordinates (u right, v down; OpenCV pixel centres), or None if no face
    was found."""
    img = np.ascontiguousarray(rgb[:, :, :3], dtype=np.uint8)
    if img.ndim != 3:
        raise ValueError(f"detect_landmarks_px: need an (H,W,3) RGB image, got {rgb.shape}")
    h, w = img.shape[:2]
    with _lock:
        res = _face_mesh(float(min_confidence)).process(img)
    if not res.multi_face_landmarks:
        return None
    lm = res.multi_face_landmarks[0].landmark
    xy = np.array([[p.x, p.y] for p in lm[:N_LANDMARKS]], float)
    return np.stack([xy[:, 0] * w - 0.5, xy[:, 1] * h - 0.5], -1)
