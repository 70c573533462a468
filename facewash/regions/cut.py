"""Cutting the fused face cloud into the anatomical regions, view by view (the method's cut).

For each anchor view (camera pose ``X_BC`` in {B}, pinhole intrinsics):

1. Every region polygon is filled in pixel coordinates with ``cv2.fillPoly`` (scan-line fill);
   the polygon vertices are the 3D landmarks projected into the view. A region is filled as the
   union of its Face Mesh triangles (:func:`facewash.regions.topology.region_triangles`), drawn
   far-to-near with back faces culled (painter's algorithm), so that where the projection folds
   (the far cheek behind the nose in a side view) the front-most region wins. Keep-out holes get
   their own labels.
2. The cloud is projected into the view and a z-buffer keeps, per cell, only the points nearest
   the camera (within ``zbuffer_tolerance_m`` of the front-most, i.e. the front surface layer of
   the fused cloud) whose normal faces the camera (``max_view_angle_deg``).

Each region's best view is the one whose direction from the region's centre to the camera is
best aligned with the region's outward normal (side regions come from the side views). A point
then takes, deterministically:

a. the label it has in the best view of that label (if several views qualify: the view best
   aligned with the point's own normal; ties: view order);
b. else, if visible in some view, its label in the view best aligned with its normal;
   (a point visible there but outside every polygon is off the face: unassigned);
c. else (visible as front-most in no view): the majority label of its ``fill_neighbours``
   nearest labelled points, if the nearest lies within ``fill_max_distance_m``.

Points farther than ``max_surface_distance_m`` from the landmark surface (hair, background,
hands) and per-region statistical outliers (mean distance to their k nearest region neighbours
above both mean + ratio * std and three times the median: isolated points, not the sparser
edges of a fused cloud) are left unassigned. Every point ends in at most one
region (or one hole, or none).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from facewash.perception.types import AnchorView
from facewash.regions.config import RegionConfig
from facewash.regions.definitions import KEEPOUT_LOOPS, REGION_LOOPS
from facewash.regions.topology import region_triangles

__all__ = [
    "LABEL_KEYS",
    "project",
    "label_image",
    "visible_mask",
    "landmark_surface_samples",
    "CutResult",
    "cut_cloud",
]

#: label value -> key: 0..15 the anatomical regions (definitions order), 16..20 the holes.
LABEL_KEYS: tuple[str, ...] = (*REGION_LOOPS, *KEEPOUT_LOOPS)
N_REGIONS = len(REGION_LOOPS)


def project(p_B: np.ndarray, X_BC: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of points (N, 3) in {B} into a camera at ``X_BC``: pixels (N, 2)
    (OpenCV convention) and depths z (N,) in metres along the optical axis (<= 0: behind)."""
    R, t = X_BC[:3, :3], X_BC[:3, 3]
    p_C = (np.asarray(p_B, float) - t) @ R
    z = p_C[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * p_C[:, 0] / z + K[0, 2]
        v = K[1, 1] * p_C[:, 1] / z + K[1, 2]
    return np.column_stack([u, v]), z


def label_image(
    landmarks_B: np.ndarray,
    X_BC: np.ndarray,
    K: np.ndarray,
    shape: tuple[int, int],
    landmarks_px: np.ndarray | None = None,
) -> np.ndarray:
    """(H, W) int32 image of region/hole labels (index into :data:`LABEL_KEYS`, -1 = none):
    the region polygons of the projected landmarks (468, 3) in {B}, filled with cv2.fillPoly.

    If ``landmarks_px`` (468, 2) is given (the view's own Face Mesh detections), its finite rows
    replace the projections as polygon vertices; depth order and culling still use 3D."""
    tris = region_triangles()
    img = -np.ones(shape, dtype=np.int32)
    uv, z = project(landmarks_B, X_BC, K)
    if landmarks_px is not None:
        px = np.asarray(landmarks_px, float)
        if px.shape == uv.shape:
            ok_px = np.all(np.isfinite(px), axis=1)
            uv = uv.copy()
            uv[ok_px] = px[ok_px]
    R, t = X_BC[:3, :3], X_BC[:3, 3]
    p_C = (landmarks_B - t) @ R
    all_t, all_l = [], []
    for lab, key in enumerate(LABEL_KEYS):
        all_t.append(tris[key])
        all_l.append(np.full(len(tris[key]), lab))
    T = np.concatenate(all_t)
    lab = np.concatenate(all_l)
    a, b, c = p_C[T[:, 0]], p_C[T[:, 1]], p_C[T[:, 2]]
    n = np.cross(b - a, c - a)
    cen = (a + b + c) / 3
    front = np.einsum("ij,ij->i", n, cen) < 0  # normal towards the camera at the origin
    ok = front & np.all(z[T] > 1e-3, axis=1) & np.all(np.isfinite(uv[T]).reshape(len(T), -1), 1)
    order = np.argsort(-cen[:, 2])  # far first
    shift = 4
    scale = float(1 << shift)
    for i in order:
        if not ok[i]:
            continue
        pts = np.round(uv[T[i]] * scale).astype(np.int32).reshape(1, 3, 2)
        cv2.fillPoly(img, pts, int(lab[i]), lineType=cv2.LINE_8, shift=shift)
    return img


def visible_mask(
    p_B: np.ndarray,
    n_B: np.ndarray,
    X_BC: np.ndarray,
    K: np.ndarray,
    shape: tuple[int, int],
    cell_px: int,
    tolerance_m: float,
    max_angle_deg: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """z-buffer visibility of points (N, 3) with outward normals (N, 3) in {B} in one view.

    Returns (visible (N,) bool, pixel (N, 2) int rounded pixel, cos (N,) cosine between the
    normal and the direction to the camera)."""
    uv, z = project(p_B, X_BC, K)
    H, W = shape
    pix = np.full((len(p_B), 2), -1, dtype=np.int64)
    inside = (z > 1e-3) & np.all(np.isfinite(uv), axis=1)
    pix[inside] = np.round(uv[inside]).astype(np.int64)
    inside &= (pix[:, 0] >= 0) & (pix[:, 0] < W) & (pix[:, 1] >= 0) & (pix[:, 1] < H)
    to_cam = X_BC[:3, 3] - p_B
    to_cam /= np.maximum(np.linalg.norm(to_cam, axis=1, keepdims=True), 1e-12)
    cos = np.einsum("ij,ij->i", n_B, to_cam)
    facing = cos > np.cos(np.deg2rad(max_angle_deg))
    cand = inside & facing
    visible = np.zeros(len(p_B), dtype=bool)
    if cand.any():
        cw = max(1, int(cell_px))
        cx, cy = pix[cand, 0] // cw, pix[cand, 1] // cw
        ncx = W // cw + 1
        cell = cy * ncx + cx
        zmin = np.full((H // cw + 1) * ncx, np.inf)
        # every point, facing or not, occludes: use all inside points for the buffer
        ai = inside
        acell = (pix[ai, 1] // cw) * ncx + pix[ai, 0] // cw
        np.minimum.at(zmin, acell, z[ai])
        visible[np.flatnonzero(cand)] = z[cand] <= zmin[cell] + tolerance_m
    return visible, pix, cos


def landmark_surface_samples(
    landmarks_B: np.ndarray, per_edge: int = 6
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense barycentric samples of the landmark surface (all region and hole triangles):
    points (S, 3) in {B}, unit normals (S, 3) and the label (S,) of the triangle each came from."""
    tris = region_triangles()
    k = per_edge
    bary = np.array(
        [(i / k, j / k, 1 - (i + j) / k) for i in range(k + 1) for j in range(k + 1 - i)]
    )
    pts, nrm, lab = [], [], []
    for li, key in enumerate(LABEL_KEYS):
        T = tris[key]
        a, b, c = landmarks_B[T[:, 0]], landmarks_B[T[:, 1]], landmarks_B[T[:, 2]]
        n = np.cross(b - a, c - a)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        P = (
            bary[None, :, 0:1] * a[:, None]
            + bary[None, :, 1:2] * b[:, None]
            + bary[None, :, 2:3] * c[:, None]
        )
        pts.append(P.reshape(-1, 3))
        nrm.append(np.repeat(n, len(bary), axis=0))
        lab.append(np.full(len(T) * len(bary), li))
    return np.concatenate(pts), np.concatenate(nrm), np.concatenate(lab)


@dataclass
class CutResult:
    """Result of :func:`cut_cloud`.

    ``labels`` (N,) per point: index into :data:`LABEL_KEYS` or -1 (unassigned); ``how`` (N,)
    0 = unassigned, 1 = rule a (best view), 2 = rule b (other view), 3 = rule c (filled);
    ``best_view`` region key -> view name; ``view_scores`` key -> {view: alignment cosine};
    ``label_images`` view -> (H, W) label image; ``cell_px`` the z-buffer cell used;
    ``surface_distance`` (N,) m to the landmark surface; ``outliers`` (N,) bool removed points.
    """

    labels: np.ndarray
    how: np.ndarray
    best_view: dict[str, str]
    view_scores: dict[str, dict[str, float]]
    label_images: dict[str, np.ndarray]
    cell_px: int
    surface_distance: np.ndarray
    outliers: np.ndarray
    info: dict[str, float] = field(default_factory=dict)


def _best_views(landmarks_B: np.ndarray, anchors: dict[str, AnchorView]):
    tris = region_triangles()
    best, scores = {}, {}
    for key in LABEL_KEYS:
        T = tris[key]
        a, b, c = landmarks_B[T[:, 0]], landmarks_B[T[:, 1]], landmarks_B[T[:, 2]]
        n_area = np.cross(b - a, c - a)  # area-weighted
        n = n_area.sum(0)
        n /= max(np.linalg.norm(n), 1e-12)
        cen = ((a + b + c) / 3 * np.linalg.norm(n_area, axis=1, keepdims=True)).sum(0)
        cen /= max(np.linalg.norm(n_area, axis=1).sum(), 1e-12)
        sc = {}
        for name, view in anchors.items():
            d = view.X_BC[:3, 3] - cen
            sc[name] = float(n @ d / max(np.linalg.norm(d), 1e-12))
        scores[key] = sc
        best[key] = max(sc, key=lambda v: (sc[v], -list(anchors).index(v)))
    return best, scores


@dataclass
class _ViewLabels:
    """Each point's label in each view (V, N) (-1: not visible there or outside every
    polygon), the cosine between its normal and the direction to that camera (V, N) (-inf:
    not visible) and each view's label image (H, W)."""

    labels: np.ndarray
    cos: np.ndarray
    images: dict[str, np.ndarray]


def _auto_cell_px(P: np.ndarray, near: np.ndarray, anchors: dict[str, AnchorView]) -> int:
    """The z-buffer cell (px): about two point spacings at the median depth of the views."""
    sub = P[near][:: max(1, near.sum() // 4000)] if near.any() else P[:4000]
    d2, _ = cKDTree(P[near] if near.any() else P).query(sub, k=2)
    spacing = float(np.median(d2[:, 1]))
    zs, fs = [], []
    for v in anchors.values():
        _, z = project(sub, v.X_BC, v.intrinsics.K())
        zs.append(np.median(z[z > 0]) if np.any(z > 0) else 0.3)
        fs.append(v.intrinsics.fx)
    return max(1, int(np.ceil(2.0 * np.median(fs) * spacing / np.median(zs))))


def _label_in_views(
    P: np.ndarray,
    Nn: np.ndarray,
    near: np.ndarray,
    landmarks_B: np.ndarray,
    anchors: dict[str, AnchorView],
    cell: int,
    config: RegionConfig,
) -> _ViewLabels:
    """Fill the region polygons of every view and read the label under each visible point
    (z-buffer front layer, facing the camera, near the landmark surface)."""
    V, n_pts = len(anchors), len(P)
    out = _ViewLabels(-np.ones((V, n_pts), dtype=np.int64), np.full((V, n_pts), -np.inf), {})
    for vi, (name, view) in enumerate(anchors.items()):
        K = view.intrinsics.K()
        shape = (view.intrinsics.height, view.intrinsics.width)
        lpx = view.landmarks_px if config.polygon_vertices == "landmarks_px" else None
        img = label_image(landmarks_B, view.X_BC, K, shape, lpx)
        out.images[name] = img
        vis, pix, cos = visible_mask(
            P,
            Nn,
            view.X_BC,
            K,
            shape,
            cell,
            config.zbuffer_tolerance_m,
            config.max_view_angle_deg,
        )
        vis &= near
        li = np.flatnonzero(vis)
        out.labels[vi, li] = img[pix[li, 1], pix[li, 0]]
        out.cos[vi] = np.where(vis, cos, -np.inf)  # visible, inside a polygon or not
    return out


def _labels_from_views(
    vl: _ViewLabels, best_idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rules a and b of the module doc (``best_idx``: the best view of every label). Returns
    (labels (N,), how (N,) int8, seen (N,) bool: visible in some view)."""
    V, n_pts = vl.labels.shape
    labels = -np.ones(n_pts, dtype=np.int64)
    how = np.zeros(n_pts, dtype=np.int8)
    # rule a: label from the view that is best for that label
    is_best = np.zeros((V, n_pts), dtype=bool)
    for vi in range(V):
        m = vl.labels[vi] >= 0
        is_best[vi, m] = best_idx[vl.labels[vi, m]] == vi
    seen = np.isfinite(vl.cos).any(axis=0)
    score_a = np.where(is_best, vl.cos, -np.inf)
    va = np.argmax(score_a, axis=0)  # argmax takes the first view on ties
    has_a = np.isfinite(score_a[va, np.arange(n_pts)])
    labels[has_a] = vl.labels[va[has_a], np.flatnonzero(has_a)]
    how[has_a] = 1
    # rule b: any view where visible, the one best aligned with the point normal; a point
    # outside every polygon in that view stays unassigned (it is off the face)
    vb = np.argmax(vl.cos, axis=0)
    has_b = ~has_a & seen
    labels[has_b] = vl.labels[vb[has_b], np.flatnonzero(has_b)]
    how[has_b & (labels >= 0)] = 2
    return labels, how, seen


def _region_outliers(P: np.ndarray, labels: np.ndarray, config: RegionConfig) -> np.ndarray:
    """Per-region statistical outliers (N,) bool: isolated points only, beyond mean + ratio *
    std AND several typical spacings away from their k nearest region neighbours."""
    outliers = np.zeros(len(P), dtype=bool)
    k = config.outlier_neighbours
    for li in range(len(LABEL_KEYS)):
        idx = np.flatnonzero(labels == li)
        if len(idx) <= k + 1:
            continue
        d, _ = cKDTree(P[idx]).query(P[idx], k=k + 1)
        md = d[:, 1:].mean(1)
        limit = max(md.mean() + config.outlier_std_ratio * md.std(), 3.0 * np.median(md))
        bad = md > limit
        outliers[idx[bad]] = True
    return outliers


def _fill_unseen(
    P: np.ndarray, labels: np.ndarray, how: np.ndarray, todo: np.ndarray, config: RegionConfig
) -> None:
    """Rule c, in place: points ``todo`` take the majority label of their ``fill_neighbours``
    nearest labelled points if the nearest lies within ``fill_max_distance_m``."""
    lab_idx = np.flatnonzero(labels >= 0)
    if not (len(todo) and len(lab_idx)):
        return
    kk = min(config.fill_neighbours, len(lab_idx))
    d, j = cKDTree(P[lab_idx]).query(P[todo], k=kk)
    d, j = d.reshape(len(todo), kk), j.reshape(len(todo), kk)
    neigh = labels[lab_idx[j]]
    ok = d[:, 0] <= config.fill_max_distance_m
    for t, row, good in zip(todo, neigh, ok, strict=True):
        if good:
            vals, cnt = np.unique(row, return_counts=True)
            labels[t] = vals[np.argmax(cnt)]  # ties: smallest label
            how[t] = 3


def cut_cloud(
    points_B: np.ndarray,
    normals_B: np.ndarray,
    landmarks_B: np.ndarray,
    anchors: dict[str, AnchorView],
    config: RegionConfig | None = None,
) -> CutResult:
    """Label the cloud points (N, 3) in {B} with outward normals (N, 3) by the region polygons
    of the complete landmarks (468, 3) in {B} (no NaN) seen from the anchor views (see the module
    docstring for the rules)."""
    config = config or RegionConfig()
    P = np.asarray(points_B, float)
    Nn = np.asarray(normals_B, float)
    views = list(anchors)
    if not views:
        raise ValueError("Reconstruction.anchors: no anchor view to cut the regions from")
    # Distance to the landmark surface -> background / hair / hand outliers.
    S, _, _ = landmark_surface_samples(landmarks_B)
    dist, _ = cKDTree(S).query(P, k=1)
    near = dist <= config.max_surface_distance_m
    # The z-buffer cell (px).
    cell = config.zbuffer_cell_px
    if cell <= 0:
        cell = _auto_cell_px(P, near, anchors)
    # Each label's best view; each point's label in every view.
    best, scores = _best_views(landmarks_B, anchors)
    vl = _label_in_views(P, Nn, near, landmarks_B, anchors, cell, config)
    # Rules a and b: the label from the best view, else from any view that sees the point.
    best_idx = np.array([views.index(best[k]) for k in LABEL_KEYS])
    labels, how, seen = _labels_from_views(vl, best_idx)
    # Per-region outliers are unassigned.
    outliers = _region_outliers(P, labels, config)
    labels[outliers] = -1
    how[outliers] = 0
    # Rule c: fill points seen by no view from their labelled neighbours.
    _fill_unseen(P, labels, how, np.flatnonzero(~seen & near & ~outliers), config)
    info = {
        "points": float(len(P)),
        "near_surface": float(near.sum()),
        "rule_a": float((how == 1).sum()),
        "rule_b": float((how == 2).sum()),
        "rule_c": float((how == 3).sum()),
        "outliers": float(outliers.sum()),
    }
    return CutResult(labels, how, best, scores, vl.images, cell, dist, outliers, info)
