"""Back-projection of aligned RGB-D frames into the camera frame {C} and cropping.

Pixels follow the OpenCV/RealSense convention (pixel centres at integer coordinates). Depth is
in metres with NaN (or 0) for no data; points are in the colour optical frame {C}
(x right, y down, z forward), metres.
"""

from __future__ import annotations

import numpy as np

from facewash.io.capture import CameraIntrinsics

__all__ = [
    "backproject",
    "binned_cloud",
    "depth_edge_mask",
    "project",
    "pixel_rays",
    "crop_sphere",
]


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


def binned_cloud(
    depth_m: np.ndarray,
    intr: CameraIntrinsics,
    bin_px: int = 4,
    min_fill: float = 0.5,
    offset: tuple[int, int] = (0, 0),
) -> tuple[np.ndarray, np.ndarray]:
    """A down-sampled cloud with normals from the organised depth image, in {C} (m).

    The image is cut into ``bin_px`` x ``bin_px`` blocks; each block with at least
    ``min_fill`` valid pixels gives the mean of its back-projected points. Normals are the
    cross product of central differences on the block grid, oriented towards the camera.
    Returns ``(points (M,3), unit normals (M,3))``; blocks without a normal are dropped.
    ``depth_m`` may be a window of the image whose top-left pixel is ``offset`` = (u0, v0).
    Much cheaper than a k-NN normal estimate, and noise-averaged over the block.
    """
    H, W = depth_m.shape
    b = int(bin_px)
    if H < 3 * b or W < 3 * b:
        return np.zeros((0, 3)), np.zeros((0, 3))
    h, w = H // b, W // b
    z = np.asarray(depth_m, np.float32)[: h * b, : w * b]
    ok = np.isfinite(z) & (z > 0)
    z0 = np.where(ok, z, np.float32(0.0))
    u = np.arange(offset[0], offset[0] + w * b, dtype=np.float32)[None, :]
    v = np.arange(offset[1], offset[1] + h * b, dtype=np.float32)[:, None]
    x0 = (u - intr.cx) / intr.fx * z0
    y0 = (v - intr.cy) / intr.fy * z0

    def block_sum(a: np.ndarray) -> np.ndarray:
        return a.reshape(h, b, w, b).sum(axis=(1, 3))

    cnt = block_sum(ok.astype(np.float32))
    good = cnt >= min_fill * b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        P = (np.stack([block_sum(x0), block_sum(y0), block_sum(z0)], -1) / cnt[..., None]).astype(
            np.float64
        )
    P[~good] = np.nan
    du = np.full_like(P, np.nan)
    dv = np.full_like(P, np.nan)
    du[:, 1:-1] = P[:, 2:] - P[:, :-2]
    dv[1:-1] = P[2:] - P[:-2]
    n = np.cross(du, dv)
    nn = np.linalg.norm(n, axis=-1)
    keep = good & np.isfinite(nn) & (nn > 0)
    # reject normals across depth discontinuities (differences much longer than the grid step)
    step = P[..., 2] * b / intr.fx
    with np.errstate(invalid="ignore"):
        keep &= (np.linalg.norm(du, axis=-1) < 6 * step) & (np.linalg.norm(dv, axis=-1) < 6 * step)
    pts = P[keep]
    nrm = n[keep] / nn[keep][:, None]
    flip = np.einsum("ij,ij->i", nrm, pts) > 0
    nrm[flip] *= -1
    return pts, nrm


def depth_edge_mask(depth_m: np.ndarray, jump: float, dilate_px: int = 1) -> np.ndarray:
    """Pixels (H,W) bool next to a depth discontinuity: a 4-neighbour differs by more than
    ``jump`` (m) or has no data, dilated by ``dilate_px``. Stereo depth puts "flying
    pixels" between foreground and background there; they bias registration and fusion."""
    import cv2

    z = np.asarray(depth_m, np.float32)
    zf = np.where(np.isfinite(z), z, np.float32(0.0))
    edge = np.zeros(z.shape, bool)
    for a, b in (
        (zf[1:, :], zf[:-1, :]),
        (zf[:, 1:], zf[:, :-1]),
    ):
        d = (np.abs(a - b) > jump) | (a == 0) | (b == 0)
        if a.shape[0] != z.shape[0]:
            edge[1:, :] |= d
            edge[:-1, :] |= d
        else:
            edge[:, 1:] |= d
            edge[:, :-1] |= d
    if dilate_px > 0:
        k = np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8)
        edge = cv2.dilate(edge.astype(np.uint8), k) > 0
    return edge & (zf > 0)
