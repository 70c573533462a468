"""Complexity thresholds and the merge of the 16 anatomical into the 9 cleaning regions.

Thresholds (the method's rule): for each feature f in (surface variation, |H|, |K|) the
threshold is mean + 1 standard deviation (population std, ddof = 0) of f over the anatomical
regions that have features. A region is *complex* if any of its features exceeds its threshold.

Medial/lateral split of the zygomatic and buccal regions: each point takes the Face Mesh
triangle of its region nearest to it (on the landmark surface); the point is *medial* when that
triangle's normal is within ``medial_max_angle_deg`` (default 55 deg) of the face's frontal
axis (z of the fitted face frame, :mod:`facewash.regions.face_frame`), else *lateral*. The split
line therefore runs along Face Mesh edges: on the canonical face the zygomatic triangles' normals
lie at 33-48 deg (medial, below the outer eye corner) or 62-81 deg (lateral, towards the ear) and
the buccal ones at 28-54 or 63-80 deg, so 55 deg falls in the natural gap. Medial parts join the
infraorbital cleaning region (surfaces that face forward), lateral parts the lateral one (surfaces
that face sideways). Features of the merged regions are recomputed from their points.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from facewash.regions.curvature import region_features
from facewash.regions.definitions import CLEANING_MEMBERS, split_key
from facewash.regions.face_frame import FaceFrame
from facewash.regions.topology import region_triangles
from facewash.regions.types import Region, RegionFeatures

__all__ = [
    "FEATURES",
    "METHOD_THRESHOLDS",
    "METHOD_TABLE",
    "compute_thresholds",
    "is_complex",
    "split_medial_lateral",
    "merge_cleaning",
    "member_triangles",
    "best_view",
    "comparison_table",
]

FEATURES: tuple[str, ...] = ("surface_variation", "mean_curvature", "gaussian_curvature")

#: The method's thresholds (surface variation, |H| 1/m, |K| 1/m^2), for comparison only.
METHOD_THRESHOLDS: dict[str, float] = {
    "surface_variation": 0.018,
    "mean_curvature": 15.0,
    "gaussian_curvature": 200.0,
}

#: The method's per-region features (surface variation, |H| 1/m, |K| 1/m^2); None = not given.
METHOD_TABLE: dict[str, tuple[float | None, float | None, float | None]] = {
    "forehead": (0.015, 13.13, 168.84),
    "orbital": (None, None, 410.97),
    "nasal": (0.044, None, 701.76),
    "infraorbital": (0.005, 16.84, 68.23),
    "zygomatic": (0.007, 11.00, 112.85),
    "buccal": (0.008, 8.73, 32.83),
    "labial": (0.027, 20.40, 350.30),
    "mental": (0.018, 40.58, 1312.61),
    "temporal": (0.007, 5.05, 9.73),
    "mandibular": (0.002, 1.83, 39.37),
}


def compute_thresholds(features: dict[str, RegionFeatures | None]) -> dict[str, float]:
    """mean + 1 std of (surface variation, |H|, |K|) over the regions with features."""
    rows = [f.magnitudes() for f in features.values() if f is not None]
    if not rows:
        raise ValueError("no anatomical region has features: cannot compute thresholds")
    out = {}
    for name in FEATURES:
        v = np.array([r[name] for r in rows])
        out[name] = float(v.mean() + v.std())
    return out


def is_complex(features: RegionFeatures | None, thresholds: dict[str, float]) -> bool:
    """True if any feature magnitude exceeds its threshold (False without features)."""
    if features is None:
        return False
    m = features.magnitudes()
    return any(m[k] > thresholds[k] for k in FEATURES)


def split_medial_lateral(
    point_indices: np.ndarray,
    points_B: np.ndarray,
    landmarks_B: np.ndarray,
    key: str,
    frontal_B: np.ndarray,
    max_angle_deg: float = 55.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Split region ``key``'s point indices into (medial, lateral) by the angle between the
    normal of the region's nearest Face Mesh triangle (complete landmarks (468, 3) in {B}) and
    the face's frontal axis ``frontal_B`` (3,) (see module docstring)."""
    idx = np.asarray(point_indices, dtype=np.int64)
    if len(idx) == 0:
        return idx, idx
    T = region_triangles()[key]
    a, b, c = landmarks_B[T[:, 0]], landmarks_B[T[:, 1]], landmarks_B[T[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    k = 6
    bary = np.array(
        [(i / k, j / k, 1 - (i + j) / k) for i in range(k + 1) for j in range(k + 1 - i)]
    )
    S = np.einsum("sb,tbi->tsi", bary, np.stack([a, b, c], axis=1)).reshape(-1, 3)
    tri_of = np.repeat(np.arange(len(T)), len(bary))
    _, j = cKDTree(S).query(points_B[idx])
    f = np.asarray(frontal_B, float)
    cos = n[tri_of[j]] @ (f / np.linalg.norm(f))
    medial = cos > np.cos(np.deg2rad(max_angle_deg))
    return idx[medial], idx[~medial]


def member_triangles(
    member: str, landmarks_B: np.ndarray, frontal_B: np.ndarray, max_angle_deg: float = 55.0
) -> np.ndarray:
    """(n, 3) Face Mesh triangles of a cleaning-region member: an anatomical key, or
    "medial_KEY" / "lateral_KEY" (the triangles of KEY facing within / beyond ``max_angle_deg``
    of the frontal axis, by the same rule as :func:`split_medial_lateral`)."""
    part, _, key = member.partition("_")
    if part not in ("medial", "lateral"):
        return region_triangles()[member]
    T = region_triangles()[key]
    a, b, c = landmarks_B[T[:, 0]], landmarks_B[T[:, 1]], landmarks_B[T[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    f = np.asarray(frontal_B, float)
    medial = n @ (f / np.linalg.norm(f)) > np.cos(np.deg2rad(max_angle_deg))
    return T[medial] if part == "medial" else T[~medial]


def best_view(features: RegionFeatures, anchors: dict) -> str | None:
    """The anchor (name -> object with ``X_BC``) whose camera centre is best aligned with the
    region's outward normal as seen from its centroid; ties: anchor order."""
    if features is None or not anchors:
        return None
    c = np.asarray(features.centroid_B)
    n = np.asarray(features.normal_B)
    best, score = None, -np.inf
    for name, v in anchors.items():
        d = np.asarray(v.X_BC)[:3, 3] - c
        s = float(n @ d / max(np.linalg.norm(d), 1e-12))
        if s > score:
            best, score = name, s
    return best


def _features_or_none(P: np.ndarray, N: np.ndarray, min_points: int) -> RegionFeatures | None:
    if len(P) < min_points:
        return None
    return region_features(P, N)


def _member_parts(
    anatomical: dict[str, Region],
    points_B: np.ndarray,
    landmarks_B: np.ndarray,
    frame: FaceFrame,
    medial_max_angle_deg: float,
) -> dict[str, np.ndarray]:
    """Point indices of every merge member: the anatomical regions, with the side zygomatic
    and buccal ones split into ``medial_KEY`` and ``lateral_KEY``."""
    parts: dict[str, np.ndarray] = {}
    for key, reg in anatomical.items():
        name, side = split_key(key)
        if name in ("zygomatic", "buccal") and side is not None:
            med, lat = split_medial_lateral(
                reg.point_indices,
                points_B,
                landmarks_B,
                key,
                frame.R_BF[:, 2],
                medial_max_angle_deg,
            )
            parts["medial_" + key], parts["lateral_" + key] = med, lat
        else:
            parts[key] = np.asarray(reg.point_indices, dtype=np.int64)
    return parts


def merge_cleaning(
    anatomical: dict[str, Region],
    points_B: np.ndarray,
    normals_B: np.ndarray,
    frame: FaceFrame,
    thresholds: dict[str, float],
    landmarks_B: np.ndarray,
    min_points: int = 30,
    medial_max_angle_deg: float = 55.0,
) -> dict[str, Region]:
    """The 9 cleaning regions from the 16 anatomical ones (see module docstring); features
    recomputed on the merged points, complex flag by the same thresholds."""
    parts = _member_parts(anatomical, points_B, landmarks_B, frame, medial_max_angle_deg)
    out: dict[str, Region] = {}
    for key, members in CLEANING_MEMBERS.items():
        # The merged points and their features.
        idx = np.unique(np.concatenate([parts[m] for m in members])).astype(np.int64)
        feats = _features_or_none(points_B[idx], normals_B[idx], min_points)
        # The anatomical regions it comes from pass on their warnings and flags.
        anat_keys = []
        for m in members:
            base = m.split("_", 1)[1] if m.startswith(("medial_", "lateral_")) else m
            if base not in anat_keys:
                anat_keys.append(base)
        warnings = [w for a in anat_keys for w in anatomical[a].warnings]
        flagged = feats is None or any(anatomical[a].flagged for a in anat_keys)
        if feats is None:
            warnings.append(f"cleaning region {key}: only {len(idx)} points")
        tri = np.concatenate(
            [
                member_triangles(m, landmarks_B, frame.R_BF[:, 2], medial_max_angle_deg)
                for m in members
            ]
        )
        name, side = split_key(key)
        out[key] = Region(
            key=key,
            name=name,
            side=side,
            point_indices=idx,
            features=feats,
            complex=is_complex(feats, thresholds),
            members=list(members),
            view=None,
            flagged=flagged,
            warnings=warnings,
            landmark_indices=sorted({int(v) for v in tri.ravel()}),
        )
    return out


def comparison_table(anatomical: dict[str, Region], thresholds: dict[str, float]) -> str:
    """A text table of our features (left/right averaged) and thresholds beside the method's."""

    def fmt(v: float | None, p: int) -> str:
        return "-" if v is None else f"{v:.{p}f}"

    lines = [
        f"{'region':<13}{'SV ours':>9}{'SV paper':>9}{'|H| ours':>10}{'|H| paper':>10}"
        f"{'|K| ours':>10}{'|K| paper':>11}",
    ]
    for name, paper in METHOD_TABLE.items():
        rows = [
            r.features.magnitudes()
            for k, r in anatomical.items()
            if split_key(k)[0] == name and r.features is not None
        ]
        ours = [float(np.mean([r[f] for r in rows])) if rows else None for f in FEATURES]
        lines.append(
            f"{name:<13}{fmt(ours[0], 3):>9}{fmt(paper[0], 3):>9}{fmt(ours[1], 2):>10}"
            f"{fmt(paper[1], 2):>10}{fmt(ours[2], 1):>10}{fmt(paper[2], 2):>11}"
        )
    t = [thresholds[f] for f in FEATURES]
    m = [METHOD_THRESHOLDS[f] for f in FEATURES]
    lines.append(
        f"{'threshold':<13}{t[0]:>9.3f}{m[0]:>9.3f}{t[1]:>10.2f}{m[1]:>10.2f}"
        f"{t[2]:>10.1f}{m[2]:>11.2f}"
    )
    return "\n".join(lines)
