"""Lifting 2D Face Mesh landmarks to 3D on the fused cloud, choosing the best anchor view.

For each anchor view the fused cloud (in {B}) is moved into that camera frame {C} and
projected with the pinhole model; a 2D KD-tree of the projections gives, for each landmark
pixel, the cloud points within ``radius_px``. Only the front-most surface is kept (points
within ``front_depth`` m of the nearest), and the landmark is placed on its pixel's ray at
their median depth. Each landmark's final position comes from the view whose camera ray is
most aligned with the local surface normal, among the candidates that reproject onto the same
landmark's pixel in the other views (a landmark hidden in one view, e.g. the far side of the
nose, is detected there anyway, and its lifted point lands on the occluding surface: it then
reprojects far from the other views' detections). NaN where no view is reliable.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from facewash.io.capture import CameraIntrinsics
from facewash.perception.rgbd import pixel_rays, project
from facewash.robot.transforms import invert, transform_points

__all__ = ["ViewLandmarks", "lift_landmarks_view", "reprojection_errors", "select_best_view"]


@dataclass
class ViewLandmarks:
    """3D landmarks of one view: ``p_B`` (468,3) m in {B} (NaN where unknown), ``score`` (468,)
    cos of the angle between the camera ray and the surface normal (0 where unknown), and
    ``n_points`` the number of front-surface cloud points used; ``uv`` the detections (468,2)
    px (None without a face), ``X_BC`` and ``intr`` the view's camera."""

    name: str
    p_B: np.ndarray
    score: np.ndarray
    n_points: np.ndarray
    uv: np.ndarray | None = None
    X_BC: np.ndarray | None = None
    intr: CameraIntrinsics | None = None


def lift_landmarks_view(
    name: str,
    landmarks_px: np.ndarray | None,
    X_BC: np.ndarray,
    intr: CameraIntrinsics,
    points_B: np.ndarray,
    normals_B: np.ndarray,
    radius_px: float = 3.0,
    front_depth: float = 0.004,
    min_points: int = 3,
) -> ViewLandmarks:
    """3D positions in {B} of one view's landmark pixels (468,2) on the fused cloud (N,3) in
    {B} with outward normals (N,3). ``X_BC`` is that view's camera pose."""
    n = 468 if landmarks_px is None else len(landmarks_px)
    out = ViewLandmarks(
        name, np.full((n, 3), np.nan), np.zeros(n), np.zeros(n, int), landmarks_px, X_BC, intr
    )
    if landmarks_px is None or len(points_B) == 0:
        return out
    X_CB = invert(X_BC)
    p_C = transform_points(X_CB, points_B)
    n_C = normals_B @ X_CB[:3, :3].T
    uv = project(intr, p_C)
    ok = np.all(np.isfinite(uv), axis=1)
    idx_ok = np.flatnonzero(ok)
    tree = cKDTree(uv[ok])
    neigh = tree.query_ball_point(np.asarray(landmarks_px, float), r=radius_px)
    rays = pixel_rays(intr, landmarks_px[:, 0], landmarks_px[:, 1])
    for k, nb in enumerate(neigh):
        if len(nb) < min_points:
            continue
        ids = idx_ok[np.asarray(nb, int)]
        z = p_C[ids, 2]
        front = z <= z.min() + front_depth
        if front.sum() < min_points:
            continue
        zf = float(np.median(z[front]))
        p = rays[k] * zf
        nrm = n_C[ids[front]].mean(axis=0)
        nn = np.linalg.norm(nrm)
        if nn < 1e-9:
            continue
        view = -p / np.linalg.norm(p)  # from the surface point towards the camera
        out.p_B[k] = transform_points(X_BC, p[None])[0]
        out.score[k] = float(view @ (nrm / nn))
        out.n_points[k] = int(front.sum())
    return out


def reprojection_errors(views: list[ViewLandmarks]) -> np.ndarray:
    """(V, n) median pixel distance between view V's 3D candidates projected into every other
    view with detections and that view's detected pixels (NaN where undefined)."""
    V, n = len(views), len(views[0].p_B)
    E = np.full((V, n), np.nan)
    for a, va in enumerate(views):
        errs = []
        for b, vb in enumerate(views):
            if a == b or vb.uv is None or vb.X_BC is None or vb.intr is None:
                continue
            X_CB = invert(vb.X_BC)
            uv = project(vb.intr, transform_points(X_CB, va.p_B))
            errs.append(np.linalg.norm(uv - vb.uv, axis=1))
        if errs:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                E[a] = np.nanmedian(np.stack(errs), axis=0) if len(errs) > 1 else errs[0]
    return E


def select_best_view(
    views: list[ViewLandmarks], min_cos: float = 0.35, max_reproj_px: float = 8.0
) -> tuple[np.ndarray, list[str | None]]:
    """For each landmark the position from the view with the highest score (>= ``min_cos``)
    among those whose candidate reprojects within ``max_reproj_px`` of the detections in the
    other views (the check is skipped where no other view has detections). Returns (468,3) in
    {B} (NaN where none qualifies) and the view name per landmark."""
    if not views:
        raise ValueError("select_best_view: no views")
    n = len(views[0].p_B)
    S = np.stack([v.score for v in views])  # (V, n)
    S = np.where(np.isfinite(np.stack([v.p_B[:, 0] for v in views])), S, -np.inf)
    E = reprojection_errors(views)
    S = np.where(np.isnan(E) | (E <= max_reproj_px), S, -np.inf)
    best = np.argmax(S, axis=0)
    p = np.full((n, 3), np.nan)
    names: list[str | None] = [None] * n
    for k in range(n):
        if S[best[k], k] >= min_cos:
            p[k] = views[best[k]].p_B[k]
            names[k] = views[best[k]].name
    return p, names


def refine_on_surface(
    p0_B: np.ndarray,
    views: list[ViewLandmarks],
    points_B: np.ndarray,
    normals_B: np.ndarray,
    search_radius: float = 0.008,
    cap_px: float = 6.0,
    min_cos: float = 0.25,
    view_weights: dict[str, float] | None = None,
) -> np.ndarray:
    """Refine landmarks (468,3) in {B} on the fused surface by multi-view reprojection.

    For each landmark with an initial position ``p0_B``, the cloud points within
    ``search_radius`` (m) are scored by the weighted sum over views of the truncated squared
    pixel distance (cap ``cap_px``) between the point's projection and that view's detection,
    counting only views the point faces (cos >= ``min_cos`` between normal and view ray). The
    result is the soft-min weighted mean of the candidates (then it lies on the surface to
    within the local curvature). Landmarks seen in one view only keep ``p0_B``.
    """
    p_out = np.array(p0_B, float)
    usable = [v for v in views if v.uv is not None and v.X_BC is not None and v.intr is not None]
    if len(usable) < 2 or len(points_B) == 0:
        return p_out
    wts = view_weights or {}
    tree = cKDTree(points_B)
    todo = np.flatnonzero(np.isfinite(p_out[:, 0]))
    neigh = tree.query_ball_point(p_out[todo], r=search_radius)
    for k, nb in zip(todo, neigh, strict=True):
        if len(nb) < 3:
            continue
        q = points_B[nb]
        nq = normals_B[nb]
        cost = np.zeros(len(nb))
        wsum = np.zeros(len(nb))
        for v in usable:
            X_CB = invert(v.X_BC)
            q_C = transform_points(X_CB, q)
            ray = -q_C / np.linalg.norm(q_C, axis=1, keepdims=True)
            facing = np.einsum("ij,ij->i", nq @ X_CB[:3, :3].T, ray) >= min_cos
            e2 = np.sum((project(v.intr, q_C) - v.uv[k]) ** 2, axis=1)
            w = wts.get(v.name, 1.0) * facing
            cost += w * np.minimum(np.nan_to_num(e2, nan=cap_px**2), cap_px**2)
            wsum += w
        if np.count_nonzero(wsum >= 2 * min(wts.values(), default=1.0) - 1e-9) == 0:
            continue
        ok = wsum > 0
        c = np.where(ok, cost / np.maximum(wsum, 1e-12), np.inf)
        c_min = c.min()
        soft = np.exp(-(c - c_min) / 1.0)  # 1 px^2 temperature
        soft[~np.isfinite(c)] = 0
        p_out[k] = (soft[:, None] * q).sum(0) / soft.sum()
    return p_out
