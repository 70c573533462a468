"""The perception stage: capture -> fused face cloud + 3D landmarks in the base frame {B}.

``reconstruct(capture, ReconConfig())`` runs: per frame back-projection and head crop,
registration (``"model"`` frame-to-model ICP, ``"chain"`` frame-to-frame ICP, or ``"arm"``
reported poses only) with the arm's motion through the hand-eye transform as initial guess and
as the check, voxel fusion with statistical outlier removal, placement of the model in {B}
(hand-eye re-estimation by default), outward normals, then Face Mesh on the three anchor
images and landmark lifting on the cloud.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from facewash.io.capture import CameraIntrinsics, Capture, load_capture
from facewash.perception.config import ReconConfig
from facewash.perception.facemesh import detect_landmarks_px
from facewash.perception.fusion import (
    VoxelAccumulator,
    estimate_normals,
    project_to_local_planes,
    remove_statistical_outliers,
)
from facewash.perception.handeye import solve_robot_world_hand_eye
from facewash.perception.landmarks import (
    lift_landmarks_view,
    refine_on_surface,
    select_best_view,
)
from facewash.perception.registration import (
    IcpResult,
    check_registration,
    icp_point_to_plane,
    make_cloud,
)
from facewash.perception.rgbd import (
    backproject,
    binned_cloud,
    crop_sphere,
    depth_edge_mask,
    pixel_rays,
)
from facewash.perception.types import AnchorView, Reconstruction
from facewash.robot.transforms import invert, transform_points

__all__ = [
    "ReconConfig",
    "reconstruct",
    "reconstruct_from_cli",
    "estimate_head_center",
    "FrameCloud",
    "prepare_frame",
    "Fuser",
]


def _no_depth_reason(depth_m: np.ndarray, intr: CameraIntrinsics, config: ReconConfig) -> str:
    """Why the front anchor's depth has no face in range: no data at all, or depths whose
    scale disagrees with the expected range (camera.depth_scale)."""
    valid = depth_m[np.isfinite(depth_m) & (depth_m > 0)]
    rng = f"[{config.cropping.depth_min}, {config.cropping.depth_max}] m"
    if valid.size == 0:
        return "front anchor depth image: no depth data at all (every pixel 0)"
    med = float(np.median(valid))
    return (
        f"front anchor depth image: no depth within {rng} in the image centre (median "
        f"{med:.3g} m with camera.depth_scale={intr.depth_scale} m/unit): check "
        "camera.depth_scale in capture.json"
    )


def estimate_head_center(
    depth_m: np.ndarray,
    intr: CameraIntrinsics,
    X_BC: np.ndarray,
    landmarks_px: np.ndarray | None,
    config: ReconConfig,
) -> np.ndarray:
    """Head centre p_BH (3,) in {B} (m) from one (front) frame with depth (H,W) m and camera
    pose ``X_BC``: the face surface depth at the Face Mesh landmarks (468,2) px (or, without
    a face, the nearest surface in the image centre), pushed ``head_depth_offset`` m further
    along the camera ray."""
    h, w = depth_m.shape
    if landmarks_px is not None:
        uv = np.round(landmarks_px).astype(int)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        z = depth_m[uv[inside, 1], uv[inside, 0]]
        z = z[np.isfinite(z) & (z > config.cropping.depth_min) & (z < config.cropping.depth_max)]
        if z.size >= 20:
            c = landmarks_px[inside].mean(axis=0)
            d_face = float(np.median(z))
            ray = pixel_rays(intr, c[:1], c[1:])[0]
            p = ray * d_face + ray / np.linalg.norm(ray) * config.cropping.head_depth_offset
            return transform_points(X_BC, p[None])[0]
    win = depth_m[h // 3 : 2 * h // 3, w // 3 : 2 * w // 3]
    z = win[
        np.isfinite(win) & (win > config.cropping.depth_min) & (win < config.cropping.depth_max)
    ]
    if z.size == 0:
        raise ValueError(_no_depth_reason(depth_m, intr, config))
    d_face = float(np.percentile(z, 10))
    ray = pixel_rays(intr, np.array([(w - 1) / 2]), np.array([(h - 1) / 2]))[0]
    p = ray * d_face + ray / np.linalg.norm(ray) * config.cropping.head_depth_offset
    return transform_points(X_BC, p[None])[0]


@dataclass
class FrameCloud:
    """One cropped frame in its camera frame {C}: full-resolution points/colours for fusion and
    the down-sampled cloud with normals (towards the camera) for ICP."""

    points_C: np.ndarray
    colors: np.ndarray
    down_C: np.ndarray
    down_normals_C: np.ndarray


def prepare_frame(
    depth_m: np.ndarray,
    color: np.ndarray | None,
    intr: Any,
    X_BC_prior: np.ndarray,
    p_B_head: np.ndarray | None,
    config: ReconConfig,
) -> FrameCloud:
    """Back-project, crop (depth range + head sphere around ``p_B_head`` in {B}, using the
    prior camera pose ``X_BC_prior``) and bin one frame (see ``rgbd.binned_cloud``)."""
    if config.cropping.edge_jump > 0:
        depth_m = np.where(
            depth_edge_mask(depth_m, config.cropping.edge_jump, config.cropping.edge_dilate_px),
            np.nan,
            depth_m,
        )
    pts, cols, idx = backproject(
        depth_m,
        intr,
        color,
        config.cropping.depth_min,
        config.cropping.depth_max,
        config.cropping.pixel_stride,
    )
    if p_B_head is not None and len(pts):
        p_C_head = transform_points(invert(X_BC_prior), np.asarray(p_B_head)[None])[0]
        keep = crop_sphere(pts, p_C_head, config.cropping.head_radius)
        pts, idx = pts[keep], idx[keep]
        cols = None if cols is None else cols[keep]
    if cols is None:
        cols = np.zeros((len(pts), 3))
    if len(pts) < 50:
        return FrameCloud(pts, cols, np.zeros((0, 3)), np.zeros((0, 3)))
    # bin only the bounding box of the kept pixels (aligned to the bins)
    b = config.registration.bin_px
    W = depth_m.shape[1]
    u, v = idx % W, idx // W
    u0, v0 = (u.min() // b) * b, (v.min() // b) * b
    u1, v1 = u.max() + 1, v.max() + 1
    masked = np.full((v1 - v0, u1 - u0), np.nan, np.float32)
    masked[v - v0, u - u0] = depth_m.flat[idx]
    fill = 0.5 / config.cropping.pixel_stride**2  # a strided back-projection fills fewer pixels
    down, nrm = binned_cloud(masked, intr, b, min_fill=fill, offset=(u0, v0))
    return FrameCloud(pts, cols, down, nrm)


class Fuser:
    """Incremental registration + fusion of frames into a model frame {W} (metres).

    {W} is the prior camera pose of the first frame mapped to {B}: ``X_WC_0 = X_BE_0 X_EC``, so
    {W} coincides with {B} up to the drift/hand-eye error that anchoring removes later.
    """

    def __init__(self, config: ReconConfig) -> None:
        self.config = config
        self.acc = VoxelAccumulator(config.fusion.voxel_size)  # the fused cloud
        self.icp_acc = VoxelAccumulator(config.registration.voxel)  # the ICP target (with normals)
        self.X_WC: list[np.ndarray | None] = []
        self.X_BC_prior: list[np.ndarray] = []
        self.reports: list[dict[str, Any]] = []
        self._last: int | None = None  # index of the last valid frame
        self._last_cloud: Any = None
        self._target: Any = None
        self._frames_since_sor = 0

    def _model_target(self):
        a = self.icp_acc
        return make_cloud(a.points(), a.normals())

    def add(self, fc: FrameCloud, X_BC_prior: np.ndarray, **report: Any) -> dict[str, Any]:
        """Register and fuse one frame; returns its report (fitness, RMSE, validity)."""
        i = len(self.X_WC)
        self.X_BC_prior.append(X_BC_prior)
        rep: dict[str, Any] = {"index": i, **report, "n_points": int(len(fc.points_C))}
        src = make_cloud(fc.down_C, fc.down_normals_C)
        # The camera pose in {W} (None: the frame is dropped, the reason in the report).
        X = self._register(fc, src, X_BC_prior, rep)
        self.X_WC.append(X)
        # Fuse the frame's points (and ICP target) at that pose.
        if X is not None:
            self._fuse(fc, src, X, i)
        self.reports.append(rep)
        return rep

    def _register(
        self, fc: FrameCloud, src: Any, X_BC_prior: np.ndarray, rep: dict[str, Any]
    ) -> np.ndarray | None:
        """X_WC of the new frame: its prior for the first (reference) frame and for "arm"
        registration, else ICP from the arm-predicted pose ("chain": to the last frame,
        "model": to the fused model), kept if the registration checks pass. Records the
        outcome in ``rep``."""
        cfg = self.config
        if len(fc.down_C) < 50:
            rep.update(valid=False, reason="too few points after cropping")
            return None
        if self._last is None:
            rep.update(valid=True, reason="reference", fitness=1.0, rmse=0.0)
            return X_BC_prior.copy()  # reference frame
        X_W_last = self.X_WC[self._last]
        arm_rel = invert(self.X_BC_prior[self._last]) @ X_BC_prior  # X_{C_last C_i}
        if cfg.registration.method == "arm":
            rep.update(valid=True, reason="arm", fitness=np.nan, rmse=np.nan)
            return X_BC_prior.copy()
        if cfg.registration.method == "chain":
            target, X_init = self._last_cloud, arm_rel
        else:
            target, X_init = self._target, X_W_last @ arm_rel
        res = icp_point_to_plane(
            src,
            target,
            X_init,
            cfg.registration.max_distance,
            cfg.registration.max_iterations,
            cfg.registration.coarse_distance,
            cfg.registration.robust_scale,
        )
        # "chain": cumulative, right-multiplied; "model": already in {W}.
        X_cand = X_W_last @ res.X_TS if cfg.registration.method == "chain" else res.X_TS
        check_registration(
            res,
            cfg.registration.min_fitness,
            cfg.registration.max_rmse,
            cfg.registration.max_prior_translation,
            cfg.registration.max_prior_rotation,
        )
        rep.update(_icp_report(res))
        return X_cand if res.valid else None

    def _fuse(self, fc: FrameCloud, src: Any, X: np.ndarray, i: int) -> None:
        """Add frame ``i``'s points at camera pose ``X`` (X_WC) to the fused cloud (and the
        ICP target for "model" registration), with outlier removal every ``sor_every``
        frames."""
        cfg = self.config
        R, t = X[:3, :3], X[:3, 3]
        self.acc.add(fc.points_C @ R.T + t, fc.colors, camera_position=t)
        if cfg.registration.method == "model":
            self.icp_acc.add(fc.down_C @ R.T + t, normals=fc.down_normals_C @ R.T)
        self._last = i
        self._last_cloud = src
        self._frames_since_sor += 1
        if cfg.fusion.sor_every and self._frames_since_sor >= cfg.fusion.sor_every:
            self.clean()
        if cfg.registration.method == "model":
            self._target = self._model_target()

    def clean(self) -> None:
        """Statistical outlier removal on the growing model: on the ICP target (the model
        the next frames register against; cheap at its coarser voxel), or the fused cloud when
        there is none. The fused cloud itself is cleaned once in ``final_cloud``."""
        cfg = self.config
        acc = self.icp_acc if len(self.icp_acc) else self.acc
        if len(acc):
            acc.remove(
                remove_statistical_outliers(
                    acc.points(), cfg.fusion.sor_neighbors, cfg.fusion.sor_std_ratio
                )
            )
        self._frames_since_sor = 0

    def final_cloud(self, X_BW: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """The fused cloud in {B}: voxels seen ``min_voxel_count`` times, outliers removed,
        outward normals (towards the cameras that saw each point), plane-projection smoothing.
        ``X_BW`` places the model frame in {B} (default identity). Returns (points (N,3) m,
        normals (N,3), colours (N,3) in [0,1])."""
        cfg = self.config
        X_BW = np.eye(4) if X_BW is None else X_BW
        acc = self.acc
        keep = acc.occupied(cfg.fusion.min_voxel_count)
        if keep.sum() < 100:
            keep = acc.occupied(1)
        if keep.sum() < 4:
            z = np.zeros((0, 3))
            return z, z.copy(), z.copy()
        pts_W = acc.points(keep)
        cols = acc.colors(keep)
        view_W = acc.view_dirs(keep)
        inl = remove_statistical_outliers(pts_W, cfg.fusion.sor_neighbors, cfg.fusion.sor_std_ratio)
        pts_W, cols, view_W = pts_W[inl], cols[inl], view_W[inl]
        points_B = transform_points(X_BW, pts_W)
        view_B = view_W @ X_BW[:3, :3].T
        normals_B = estimate_normals(points_B, cfg.fusion.normal_radius, toward=view_B)
        if cfg.fusion.smooth_radius > 0:
            points_B = project_to_local_planes(
                points_B, normals_B, cfg.fusion.smooth_radius, cfg.fusion.smooth_iterations
            )
            normals_B = estimate_normals(points_B, cfg.fusion.normal_radius, toward=view_B)
        return points_B, normals_B, cols

    def pose(self, i: int) -> np.ndarray:
        """X_WC of frame i; for a dropped frame, the arm-predicted one from the nearest valid
        earlier frame (or its prior if none)."""
        if self.X_WC[i] is not None:
            return self.X_WC[i]
        for j in range(i - 1, -1, -1):
            if self.X_WC[j] is not None:
                return self.X_WC[j] @ invert(self.X_BC_prior[j]) @ self.X_BC_prior[i]
        return self.X_BC_prior[i]


def colors_from_views(
    points_B: np.ndarray,
    normals_B: np.ndarray,
    views: list[tuple[np.ndarray, np.ndarray]],
    intr: Any,
) -> np.ndarray:
    """Colours (N,3) in [0,1] of points (N,3) in {B} sampled from images: each point takes the
    pixel of the view (``(X_BC, rgb)``) whose camera ray is best aligned with its normal;
    points outside every image stay grey."""
    out = np.full((len(points_B), 3), 0.5)
    best = np.full(len(points_B), -np.inf)
    for X_BC, rgb in views:
        X_CB = invert(X_BC)
        p_C = transform_points(X_CB, points_B)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.round(intr.fx * p_C[:, 0] / p_C[:, 2] + intr.cx)
            v = np.round(intr.fy * p_C[:, 1] / p_C[:, 2] + intr.cy)
        inside = (p_C[:, 2] > 0) & (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
        cos = -np.einsum("ij,ij->i", normals_B @ X_CB[:3, :3].T, p_C) / (
            np.linalg.norm(p_C, axis=1) + 1e-12
        )
        take = inside & (cos > best)
        ui, vi = u[take].astype(int), v[take].astype(int)
        out[take] = rgb[vi, ui, :3] / 255.0
        best[take] = cos[take]
    return out


def _icp_report(res: IcpResult) -> dict[str, Any]:
    return {
        "valid": bool(res.valid),
        "reason": res.reason,
        "fitness": res.fitness,
        "rmse": res.rmse,
        "d_translation": res.d_translation,
        "d_rotation": res.d_rotation,
    }


def _as_capture(capture: Capture | str | Path) -> Capture:
    if isinstance(capture, Capture):
        return capture
    return load_capture(capture)


@dataclass
class _AnchorFaces:
    """The anchor frames' colour images (H,W,3) uint8 and their Face Mesh detections
    ((468,2) px, or None without a face), by anchor name (left, front, right)."""

    colors: dict[str, np.ndarray]
    landmarks_px: dict[str, np.ndarray | None]


@dataclass
class _Placement:
    """The model frame {W} placed in {B}: ``X_BW``, the hand-eye ``X_EC`` estimated with it
    (the reported one when not re-estimated) and the hand-eye solve's report (empty if none)."""

    X_BW: np.ndarray
    X_EC: np.ndarray
    handeye: dict[str, Any]


@dataclass
class _LocatedLandmarks:
    """The 468 landmarks in {B} (NaN rows where not located), the view each came from, the
    anchor views as perception saw them and the frames Face Mesh also ran on."""

    landmarks_B: np.ndarray
    landmark_view: list[str | None]
    anchor_views: dict[str, AnchorView]
    extra_frames: list[int]


def _detect_anchor_faces(cap: Capture, cfg: ReconConfig) -> _AnchorFaces:
    """Load the anchor images and run Face Mesh on each."""
    faces = _AnchorFaces({}, {})
    for name, fr in cap.anchors().items():
        faces.colors[name] = cap.load_color(fr)
        faces.landmarks_px[name] = detect_landmarks_px(
            faces.colors[name],
            cfg.landmarks.face_min_detection_confidence,
            cfg.landmarks.face_flip_average,
        )
    return faces


def _fuse_frames(
    cap: Capture, faces: _AnchorFaces, p_B_head: np.ndarray, cfg: ReconConfig, progress: bool
) -> Fuser:
    """Crop every frame around the head and register + fuse it into the model frame {W};
    each frame report gets its wall and CPU time (s)."""
    fuser = Fuser(cfg)
    it = cap.frames
    if progress:
        from tqdm import tqdm

        it = tqdm(cap.frames, desc=f"reconstruct ({cfg.registration.method})", unit="frame")
    for fr in it:
        t0, c0 = time.perf_counter(), time.process_time()
        X_BC_prior = fr.X_BE @ cap.X_EC
        if fr.anchor:
            color = faces.colors[fr.anchor]
        else:
            color = cap.load_color(fr) if cfg.fusion.use_colors else None
        fc = prepare_frame(cap.load_depth(fr), color, cap.camera, X_BC_prior, p_B_head, cfg)
        rep = fuser.add(fc, X_BC_prior, t=fr.t, anchor=fr.anchor)
        rep["time"] = time.perf_counter() - t0
        rep["cpu_time"] = time.process_time() - c0  # all threads of the process
    return fuser


def _handeye_report(he: Any) -> dict[str, Any]:
    """The hand-eye solve's residuals, uncertainties and correction (m, rad) as plain data."""
    return {
        "ok": he.ok,
        "rms_translation": he.rms_translation,
        "rms_rotation": he.rms_rotation,
        "std_translation": he.std_translation.tolist(),
        "std_rotation": he.std_rotation.tolist(),
        "correction_translation": he.correction_translation,
        "correction_rotation": he.correction_rotation,
    }


def _place_model(cap: Capture, fuser: Fuser, cfg: ReconConfig) -> _Placement:
    """``X_BW`` by ``cfg.registration.anchoring``: robot-world/hand-eye re-estimation over the
    registered frames ("handeye", at least 3), the front anchor's prior pose ("front"), or identity
    (``registration.method == "arm"``: {W} is {B})."""
    placement = _Placement(np.eye(4), cap.X_EC.copy(), {})
    if cfg.registration.method == "arm":
        return placement
    valid = [i for i, X in enumerate(fuser.X_WC) if X is not None]
    if cfg.registration.anchoring == "handeye" and len(valid) >= 3:
        he = solve_robot_world_hand_eye(
            [cap.frames[i].X_BE for i in valid],
            [fuser.X_WC[i] for i in valid],
            cap.X_EC,
            np.eye(4),
            sigma_frame=cfg.handeye.sigma_frame,
            sigma_prior=(cfg.handeye.prior_m, cfg.handeye.prior_rad),
            n_independent=cfg.handeye.independent_frames,
        )
        if he.ok:
            placement.X_BW, placement.X_EC = he.X_BW, he.X_EC
        placement.handeye = _handeye_report(he)
    elif cfg.registration.anchoring == "front":
        i = cap.anchors()["front"].index
        placement.X_BW = fuser.X_BC_prior[i] @ invert(fuser.pose(i))
    return placement


def _cloud_in_base(
    cap: Capture, fuser: Fuser, faces: _AnchorFaces, X_BW: np.ndarray, cfg: ReconConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fused cloud in {B} (points m, normals, colours); without fused colours
    (``use_colors`` off) the colours are sampled from the anchor images."""
    points_B, normals_B, cols = fuser.final_cloud(X_BW)
    if not cfg.fusion.use_colors:
        cols = colors_from_views(
            points_B,
            normals_B,
            [(X_BW @ fuser.pose(fr.index), faces.colors[n]) for n, fr in cap.anchors().items()],
            cap.camera,
        )
    return points_B, normals_B, cols


def _lift_view(
    name: str,
    uv: np.ndarray | None,
    X_BC: np.ndarray,
    cap: Capture,
    points_B: np.ndarray,
    normals_B: np.ndarray,
    cfg: ReconConfig,
) -> Any:
    """Face Mesh detections ``uv`` (px) of one view with camera pose ``X_BC`` lifted onto the
    cloud (see ``landmarks.lift_landmarks_view``)."""
    return lift_landmarks_view(
        name,
        uv,
        X_BC,
        cap.camera,
        points_B,
        normals_B,
        cfg.landmarks.radius_px,
        cfg.landmarks.front_surface_depth,
        cfg.landmarks.min_points,
    )


def _extra_landmark_views(
    cap: Capture,
    fuser: Fuser,
    X_BW: np.ndarray,
    points_B: np.ndarray,
    normals_B: np.ndarray,
    cfg: ReconConfig,
) -> tuple[list[Any], list[int]]:
    """Face Mesh on ``landmark_extra_views`` registered non-anchor frames spread over the
    surround motion, lifted onto the cloud. Returns the views and their frame indices."""
    views, extra_idx = [], []
    n = len(cap.frames)
    for i in np.unique(np.linspace(0, n - 1, cfg.landmarks.extra_views + 2).round()[1:-1]):
        fr = cap.frames[int(i)]
        if fr.anchor is not None or fuser.X_WC[fr.index] is None:
            continue
        uv = detect_landmarks_px(
            cap.load_color(fr),
            cfg.landmarks.face_min_detection_confidence,
            cfg.landmarks.face_flip_average,
        )
        if uv is None:
            continue
        X_BC = X_BW @ fuser.X_WC[fr.index]
        views.append(_lift_view(f"frame{fr.index}", uv, X_BC, cap, points_B, normals_B, cfg))
        extra_idx.append(fr.index)
    return views, extra_idx


def _locate_landmarks(
    cap: Capture,
    fuser: Fuser,
    faces: _AnchorFaces,
    X_BW: np.ndarray,
    points_B: np.ndarray,
    normals_B: np.ndarray,
    cfg: ReconConfig,
) -> _LocatedLandmarks:
    """Landmarks from the best anchor view per landmark, then (``refine_landmarks``) refined
    by multi-view reprojection on the surface with Face Mesh on a few more frames."""
    anchor_views: dict[str, AnchorView] = {}
    views = []
    for name, fr in cap.anchors().items():
        X_BC = X_BW @ fuser.pose(fr.index)
        uv = faces.landmarks_px[name]
        anchor_views[name] = AnchorView(name, X_BC, cap.camera, faces.colors[name], uv)
        views.append(_lift_view(name, uv, X_BC, cap, points_B, normals_B, cfg))
    landmarks_B, landmark_view = select_best_view(
        views, cfg.landmarks.min_view_cos, cfg.landmarks.max_reproj_px
    )
    extra_idx: list[int] = []
    if cfg.landmarks.refine:
        extra, extra_idx = _extra_landmark_views(cap, fuser, X_BW, points_B, normals_B, cfg)
        views += extra
        landmarks_B = refine_on_surface(
            landmarks_B,
            views,
            points_B,
            normals_B,
            cfg.landmarks.refine_radius,
            cfg.landmarks.refine_cap_px,
        )
    return _LocatedLandmarks(landmarks_B, landmark_view, anchor_views, extra_idx)


def reconstruct(
    capture: Capture | str | Path, config: ReconConfig | None = None, progress: bool = False
) -> Reconstruction:
    """Fused face cloud (points, outward normals, colours) and the 468 3D landmarks, all in the
    base frame {B} (metres), from a capture (loaded or its folder).

    Frame reports give per-frame fitness, inlier RMSE (m), deviation from the arm motion
    (m, rad), validity with the reason, and processing time (s). ``info`` carries the
    anchoring (estimated hand-eye ``X_EC``, ``X_BW``) and counts.
    """
    cap = _as_capture(capture)
    cfg = config if config is not None else ReconConfig()
    t_start = time.perf_counter()
    # Face Mesh on the anchor images (also gives the head crop).
    faces = _detect_anchor_faces(cap, cfg)
    # The head centre in {B} from the front anchor: the crop sphere of every frame.
    front = cap.anchors()["front"]
    try:
        p_B_head = estimate_head_center(
            cap.load_depth(front),
            cap.camera,
            front.X_BE @ cap.X_EC,
            faces.landmarks_px["front"],
            cfg,
        )
    except ValueError as e:  # name the frame and its file
        raise ValueError(f"{front.depth_path} (frames[{front.index}], front anchor): {e}") from None
    # Register and fuse every frame into the model frame {W}.
    fuser = _fuse_frames(cap, faces, p_B_head, cfg, progress)
    t_fuse = time.perf_counter() - t_start
    # Place the model in {B}.
    placement = _place_model(cap, fuser, cfg)
    # The fused cloud in {B}: points, outward normals, colours.
    points_B, normals_B, cols = _cloud_in_base(cap, fuser, faces, placement.X_BW, cfg)
    # The 3D landmarks on the cloud.
    lm = _locate_landmarks(cap, fuser, faces, placement.X_BW, points_B, normals_B, cfg)
    X_BW = placement.X_BW
    info: dict[str, Any] = {
        "config": asdict(cfg),
        "capture": str(cap.root),
        "frames": len(cap.frames),
        "frames_fused": sum(1 for r in fuser.reports if r.get("valid")),
        "frames_dropped": [r["index"] for r in fuser.reports if not r.get("valid")],
        "points": int(len(points_B)),
        "landmarks_located": int(np.isfinite(lm.landmarks_B[:, 0]).sum()),
        "X_BW": X_BW.tolist(),
        "X_EC_reported": cap.X_EC.tolist(),
        "X_EC_estimated": placement.X_EC.tolist(),
        "handeye": placement.handeye,
        "landmark_extra_frames": lm.extra_frames,
        "p_B_head": p_B_head.tolist(),
        "time_fusion": t_fuse,
        "time_total": time.perf_counter() - t_start,
        "X_BC": [(X_BW @ fuser.pose(i)).tolist() for i in range(len(cap.frames))],
    }
    return Reconstruction(
        points_B=points_B,
        normals_B=normals_B,
        colors=cols,
        landmarks_B=lm.landmarks_B,
        landmark_view=lm.landmark_view,
        anchors=lm.anchor_views,
        frame_reports=fuser.reports,
        info=info,
        X_EC=np.asarray(placement.X_EC, dtype=float),
    )


def summarize_reports(reports: list[dict[str, Any]]) -> str:
    """A short text summary of per-frame registration statistics."""
    fit = np.array([r.get("fitness", np.nan) for r in reports[1:]], float)
    rmse = np.array([r.get("rmse", np.nan) for r in reports[1:]], float)
    tms = np.array([r.get("time", np.nan) for r in reports], float)
    bad = [r for r in reports if not r.get("valid")]
    lines = [
        f"frames: {len(reports)}, fused: {len(reports) - len(bad)}, dropped: {len(bad)}",
    ]
    if np.isfinite(fit).any():
        lines.append(
            f"ICP fitness: median {np.nanmedian(fit):.3f}, min {np.nanmin(fit):.3f}; "
            f"inlier RMSE: median {np.nanmedian(rmse) * 1e3:.2f} mm, "
            f"max {np.nanmax(rmse) * 1e3:.2f} mm"
        )
    lines.append(f"time per frame: median {np.nanmedian(tms) * 1e3:.1f} ms")
    for r in bad:
        lines.append(f"  dropped frame {r['index']}: {r.get('reason', '')}")
    return "\n".join(lines)


def _cli_config(args: Any) -> ReconConfig:
    """The reconstruction config of the command line: defaults <- ``--config`` <- ``--set``
    <- ``--registration`` (when given)."""
    from dataclasses import replace

    from facewash.config import load_config

    cfg = load_config(getattr(args, "config", None), getattr(args, "set", None)).reconstruction
    if getattr(args, "registration", None):
        cfg = replace(cfg, registration=replace(cfg.registration, method=args.registration))
    return cfg


def reconstruct_from_cli(args: Any) -> int:
    """``facewash reconstruct CAPTURE --out DIR [--registration model|chain|arm]``: written
    whole or not at all (a staging folder renamed into place; nothing left on failure)."""
    from facewash.io.recon_io import save_reconstruction
    from facewash.io.recording import expand_recording, is_recording_capture
    from facewash.io.staging import staged_dir

    out = Path(args.out)
    recording = is_recording_capture(args.capture)
    cfg = _cli_config(args)  # a bad --config or --set is refused before any work
    if not recording:
        cap = load_capture(args.capture)  # validate the input before touching the output
    with staged_dir(out, "reconstruction") as tmp:  # refuses a non-empty target first
        if recording:  # the format's extension: expand the recording into OUT/capture first
            print(f"expanding the RealSense recording of {args.capture} into {out / 'capture'}")
            cap = load_capture(expand_recording(args.capture, tmp / "capture"))
        recon = reconstruct(cap, cfg, progress=True)
        if recording:  # the capture's final place, not the staging folder's
            recon.info["capture"] = str(out / "capture")
        save_reconstruction(recon, tmp, overwrite=True)
    print(summarize_reports(recon.frame_reports))
    print(
        f"cloud: {len(recon.points_B)} points; landmarks located: "
        f"{recon.info['landmarks_located']}/468; written to {out}"
    )
    truth_root = Path(args.capture)
    truth_root = truth_root.parent if truth_root.name == "capture.json" else truth_root
    if (truth_root / "truth.json").is_file():
        from facewash.io.capture import load_truth
        from facewash.perception.evaluate import evaluate, format_evaluation

        print(format_evaluation(evaluate(recon, load_truth(truth_root))))
    return 0
