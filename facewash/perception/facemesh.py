"""MediaPipe Face Mesh (468 landmarks, static image mode) on one RGB image.

Returns pixel coordinates in the OpenCV convention (pixel centres at integers): MediaPipe's
normalised x in [0, 1] spans the image from its left edge to its right edge, so the pixel
coordinate is ``x * width - 0.5`` (and likewise for y). Checked: shifting an image by 1 px
moves the detections by 1.03 px (bench/landmarks.py).

Mirror averaging (``flip_average=True``, the default): Face Mesh is also run on the
horizontally mirrored image, its landmarks are mapped back (u -> W - 1 - u, each landmark
exchanged with its mirror partner, :data:`MIRROR`) and averaged with the direct ones. Face Mesh
is not equivariant to image resampling: on the same face its output drifts by up to ~0.5 px
(in the image's own u direction) with the face's size in the image (bench/landmarks.py); a
mirror flips the sign of that horizontal drift, so the average cancels it, and it halves part
of the per-landmark jitter. Measured on simulated captures vs the true landmark projections:
median 2.75 -> 2.47 px, p95 6.9 -> 6.3 px (inner landmarks, 36 views), at twice the
inference time.
"""

from __future__ import annotations

import threading
from functools import lru_cache
from importlib import resources

import numpy as np

__all__ = ["N_LANDMARKS", "MIRROR", "mirror_indices", "detect_landmarks_px"]

N_LANDMARKS = 468
_lock = threading.Lock()
_meshes: dict[float, object] = {}


@lru_cache(maxsize=1)
def mirror_indices() -> np.ndarray:
    """(468,) int: for each Face Mesh landmark, the index of its left-right mirror partner
    (itself on the midline), from MediaPipe's symmetric canonical face model (x -> -x)."""
    from scipy.spatial import cKDTree

    text = resources.files("facewash.data").joinpath("canonical_face_model.obj").read_text()
    v = np.array(
        [list(map(float, ln.split()[1:4])) for ln in text.splitlines() if ln.startswith("v ")]
    )[:N_LANDMARKS]
    dist, idx = cKDTree(v).query(v * np.array([-1.0, 1.0, 1.0]))
    if len(v) != N_LANDMARKS or dist.max() > 1e-3 or not np.all(idx[idx] == np.arange(len(v))):
        raise ValueError("canonical_face_model.obj: the 468 landmarks are not mirror-symmetric")
    return idx


MIRROR = mirror_indices()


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


def _detect(img: np.ndarray, min_confidence: float) -> np.ndarray | None:
    h, w = img.shape[:2]
    with _lock:
        res = _face_mesh(float(min_confidence)).process(img)
    if not res.multi_face_landmarks:
        return None
    lm = res.multi_face_landmarks[0].landmark
    xy = np.array([[p.x, p.y] for p in lm[:N_LANDMARKS]], float)
    return np.stack([xy[:, 0] * w - 0.5, xy[:, 1] * h - 0.5], -1)


def detect_landmarks_px(
    rgb: np.ndarray, min_confidence: float = 0.5, flip_average: bool = True
) -> np.ndarray | None:
    """The 468 Face Mesh landmarks of the (single, largest) face in ``rgb`` (H,W,3) uint8 RGB,
    as (468, 2) pixel coordinates (u right, v down; OpenCV pixel centres), or None if no face
    was found. ``flip_average``: average with the detections on the mirrored image (see the
    module doc); if the mirrored image has no face, the direct detections are returned."""
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError(f"detect_landmarks_px: need an (H,W,3) RGB image, got {img.shape}")
    img = np.ascontiguousarray(img[:, :, :3], dtype=np.uint8)
    uv = _detect(img, min_confidence)
    if uv is None or not flip_average:
        return uv
    uv_m = _detect(np.ascontiguousarray(img[:, ::-1]), min_confidence)
    if uv_m is None:
        return uv
    back = uv_m[MIRROR]
    back[:, 0] = img.shape[1] - 1 - back[:, 0]
    return 0.5 * (uv + back)
