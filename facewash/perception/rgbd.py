"""Back-projection of aligned RGB-D frames into the camera frame {C} and cropping.

Pixels follow the OpenCV/RealSense convention (pixel centres at integer coordinates). Depth is
in metres with NaN (or 0) for no data; points are in the colour optical frame {C}
(x right, y down, z forward), metres.
"""

from __future__ import annotations

import numpy as np

from facewash.io.capture import CameraIntrinsics

__all__ = ["backproject", "project", "pixel_rays", "crop_sphere"]


def pixel_rays(intr: CameraIntrinsics, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rays (N,3) in {C} with z = 1 through pixels (u, v) (pixel-centre convention)."""
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    return np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1)


def backproject(
    depth_m: np.ndarray,
    intr: CameraIntrinsics,
    color: np.ndarray | None = None,
    depth_min: float = 0.0,
    depth_max: float = np.inf,
    stride: int = 1,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Back-project a depth image (H,W) in metres into points p_CP (N,3) in {C}.

    Pixels with no data (NaN or <= 0) or outside [depth_min, depth_max] are skipped. Returns
    ``(points, colors, pixel_index)``: colours (N,3) float in [0, 1] (None without ``color``)
    and the flat pixel index of each point. Lens distortion is not modelled (rectified images).
    """
    d = np.asarray(depth_m)
    if d.shape != (intr.height, intr.width):
        raise ValueError(
            f"backproject: depth is {d.shape[1]}x{d.shape[0]} but intrinsics are "
            f"{intr.width}x{intr.height}"
        )
    if stride > 1:
        vv, uu = np.mgrid[0 : intr.height : stride, 0 : intr.width : stride]
        z = d[vv, uu]
        flat = (vv * intr.width + uu).ravel()
        z = z.ravel()
    else:
        z = d.ravel()
        flat = np.arange(z.size)
    ok = np.isfinite(z) & (z > max(depth_min, 0.0)) & (z <= depth_max)
    idx = flat[ok]
    z = z[ok].astype(float)
    u = (idx % intr.width).astype(float)
    v = (idx // intr.width).astype(float)
    pts = np.stack([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z], -1)
    cols = None
    if color is not None:
        cols = color.reshape(-1, color.shape[-1])[idx, :3].astype(float) / 255.0
    return pts, cols, idx


def project(intr: CameraIntrinsics, p_CP: np.ndarray) -> np.ndarray:
    """Pinhole projection of points (N,3) in {C} to pixels (N,2) (u, v); NaN behind the camera."""
    p = np.asarray(p_CP, float)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([intr.fx * p[:, 0] / z + intr.cx, intr.fy * p[:, 1] / z + intr.cy], -1)
    uv[~(z > 0)] = np.nan
    return uv


def crop_sphere(points: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """Boolean mask of the points (N,3) within ``radius`` (m) of ``center`` (same frame)."""
    d = np.asarray(points) - np.asarray(center, float)
    return np.einsum("ij,ij->i", d, d) <= radius * radius
