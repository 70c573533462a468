"""Sensor and calibration error models of the simulated cell.

Depth (D435-like, on an ideal rendered depth image in metres, NaN = no data):

- optionally the coarser depth grid: the D435 depth imager at 640x480 has fx ~ 384 px vs.
  ~615 for colour, so depth aligned to colour is resampled from a grid
  ``depth_resolution_scale`` as fine (0.625; nearest neighbour: blocky edges, as in
  ``rs.align`` output). Off by default (1.0) so the default captures stay as the other
  stages' tests were tuned on;
- axial noise growing quadratically with depth, ``sigma(z) = sigma_ref * (z / z_ref)^2``
  (stereo: RMS_z ~ z^2 s / (f B); ~1 mm at 0.3 m), partly spatially correlated (the
  stereo matcher's smooth "waves"), partly per pixel;
- missing pixels: a few percent, in small clusters;
- depth edges: pixels next to a depth jump are dropped or become "flying pixels" with a depth
  between the foreground and the background;
- quantisation to ``depth_scale`` (1 mm) units in uint16, 0 = no data.

Colour: additive Gaussian sensor noise (8-bit counts).

Calibration: the capture reports a hand-eye transform off the true one by a fixed-size error
in a seeded random direction, and flange poses with small random noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "DepthNoiseConfig",
    "apply_depth_noise",
    "quantize_depth",
    "add_color_noise",
    "perturb_pose_fixed",
    "perturb_pose_gaussian",
]


@dataclass(frozen=True)
class DepthNoiseConfig:
    """D435-like depth noise. Lengths in metres.

    ``sigma_ref``: depth std at ``z_ref``; ``correlated_share``: share of the variance that is
    spatially smooth (Gaussian-blurred with ``correlation_px`` pixels); ``missing_fraction``:
    share of valid pixels dropped, in clusters of ~``missing_cluster_px``; ``edge_jump``: depth
    difference to a 4-neighbour that marks a depth edge; ``edge_drop``: share of edge pixels
    dropped; ``flying_fraction``: share of the remaining edge pixels moved to a random depth
    between the two sides; ``depth_resolution_scale``: depth-grid pitch relative to colour
    (1 = same grid, default; 0.625 = the D435's 640x480 depth imager); ``depth_scale``:
    metres per uint16 unit.
    """

    sigma_ref: float = 0.001
    z_ref: float = 0.30
    correlated_share: float = 0.5
    correlation_px: float = 4.0
    missing_fraction: float = 0.03
    missing_cluster_px: int = 3
    edge_jump: float = 0.012
    edge_drop: float = 0.35
    flying_fraction: float = 0.5
    depth_resolution_scale: float = 1.0
    depth_scale: float = 0.001

    def __post_init__(self) -> None:
        for name in ("sigma_ref", "missing_fraction", "edge_drop", "flying_fraction"):
            if getattr(self, name) < 0:
                raise ValueError(f"DepthNoiseConfig.{name} must be >= 0")
        for name in ("missing_fraction", "edge_drop", "flying_fraction", "correlated_share"):
            if getattr(self, name) > 1:
                raise ValueError(f"DepthNoiseConfig.{name} must be <= 1")
        if not (0.1 <= self.depth_resolution_scale <= 1.0):
            raise ValueError("DepthNoiseConfig.depth_resolution_scale must be in [0.1, 1]")
        if self.z_ref <= 0 or self.depth_scale <= 0 or self.edge_jump <= 0:
            raise ValueError("DepthNoiseConfig: z_ref, depth_scale, edge_jump must be > 0")

    @classmethod
    def none(cls) -> DepthNoiseConfig:
        """No noise, no dropouts, no flying pixels (quantisation only)."""
        return cls(
            sigma_ref=0.0,
            missing_fraction=0.0,
            edge_drop=0.0,
            flying_fraction=0.0,
            depth_resolution_scale=1.0,
        )

    @classmethod
    def scaled(cls, scale: float) -> DepthNoiseConfig:
        """The default model with the depth noise std multiplied by ``scale`` (>= 0); 0 means
        :meth:`none`."""
        if not np.isfinite(scale) or scale < 0:
            raise ValueError(f"depth noise scale must be a finite number >= 0, got {scale}")
        if scale == 0:
            return cls.none()
        return cls(sigma_ref=0.001 * scale)

    def sigma(self, z: np.ndarray) -> np.ndarray:
        """Depth noise std (m) at depth ``z`` (m)."""
        return self.sigma_ref * (np.asarray(z) / self.z_ref) ** 2


def _depth_edges(z: np.ndarray, jump: float) -> tuple[np.ndarray, np.ndarray]:
    """Edge mask (pixels with a 4-neighbour more than ``jump`` away, or next to no data) and,
    for each, the depth of its farthest valid neighbour (the other side of the edge)."""
    valid = np.isfinite(z)
    zf = np.where(valid, z, 0.0).astype(np.float32)
    jumpy = np.zeros(z.shape, bool)
    hole_next = np.zeros(z.shape, bool)
    far = np.full(z.shape, -np.inf, np.float32)
    H, W = z.shape
    # (target slice, source slice) for the up, down, left, right neighbours.
    shifts = [
        ((slice(1, H), slice(None)), (slice(0, H - 1), slice(None))),
        ((slice(0, H - 1), slice(None)), (slice(1, H), slice(None))),
        ((slice(None), slice(1, W)), (slice(None), slice(0, W - 1))),
        ((slice(None), slice(0, W - 1)), (slice(None), slice(1, W))),
    ]
    for dst, src in shifts:
        n, nv = zf[src], valid[src]
        jumpy[dst] |= nv & (np.abs(n - zf[dst]) > jump)
        hole_next[dst] |= ~nv
        far[dst] = np.maximum(far[dst], np.where(nv, n, -np.inf))
    # The image border counts as "next to no data" too.
    hole_next[0, :] = hole_next[-1, :] = True
    hole_next[:, 0] = hole_next[:, -1] = True
    return valid & (jumpy | hole_next), far.astype(np.float64)


def apply_depth_noise(
    depth: np.ndarray, config: DepthNoiseConfig, rng: np.random.Generator
) -> np.ndarray:
    """Noisy depth (H,W) float32 m, NaN = no data, from the ideal ``depth`` (H,W) m (NaN/0/inf =
    no data). Deterministic for a given ``rng`` state."""
    z = np.array(depth, dtype=np.float64)
    z[~np.isfinite(z) | (z <= 0)] = np.nan
    if config.depth_resolution_scale < 1.0:
        H, W = z.shape
        w = max(int(round(W * config.depth_resolution_scale)), 1)
        h = max(int(round(H * config.depth_resolution_scale)), 1)
        coarse = cv2.resize(z, (w, h), interpolation=cv2.INTER_NEAREST)
        z = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_NEAREST)
    valid = np.isfinite(z)
    out = z.copy()
    if config.sigma_ref > 0:
        s = np.where(valid, config.sigma(np.nan_to_num(z)), 0.0)
        white = rng.standard_normal(z.shape, dtype=np.float32)
        smooth = cv2.GaussianBlur(
            rng.standard_normal(z.shape, dtype=np.float32), (0, 0), config.correlation_px
        ).astype(np.float64)
        smooth /= max(float(smooth.std()), 1e-12)
        c = config.correlated_share
        out = out + s * (np.sqrt(c) * smooth + np.sqrt(1 - c) * white)
    if config.edge_drop > 0 or config.flying_fraction > 0:
        edge, far = _depth_edges(z, config.edge_jump)
        u = rng.random(z.shape)
        drop = edge & (u < config.edge_drop)
        fly = (
            edge & ~drop & (u < config.edge_drop + (1 - config.edge_drop) * config.flying_fraction)
        )
        fly &= np.isfinite(far) & (far > z + config.edge_jump)
        t = rng.random(z.shape)
        out = np.where(fly, z + t * (far - z), out)
        out[drop] = np.nan
    if config.missing_fraction > 0:
        k = max(int(config.missing_cluster_px), 1)
        # Seeds at rate f / k^2 dilated to k x k clusters give about f missing.
        seeds = rng.random(z.shape) < config.missing_fraction / (k * k)
        holes = cv2.dilate(seeds.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
        out[holes] = np.nan
    out[~valid] = np.nan
    out[out <= 0] = np.nan
    return out.astype(np.float32)


def quantize_depth(depth: np.ndarray, depth_scale: float = 0.001) -> np.ndarray:
    """Depth (m, NaN = no data) -> uint16 counts of ``depth_scale`` m (rounded), 0 = no data;
    depths beyond the uint16 range become 0."""
    d = np.asarray(depth, dtype=np.float64) / depth_scale
    ok = np.isfinite(d) & (d >= 0.5) & (d < 65535.5)
    out = np.zeros(d.shape, np.uint16)
    out[ok] = np.round(d[ok]).astype(np.uint16)
    return out


def add_color_noise(rgb: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Add Gaussian noise of std ``sigma`` (8-bit counts) to an RGB uint8 image."""
    if sigma <= 0:
        return np.asarray(rgb, np.uint8).copy()
    noisy = rgb.astype(np.float32) + np.float32(sigma) * rng.standard_normal(
        rgb.shape, dtype=np.float32
    )
    return np.clip(np.round(noisy), 0, 255).astype(np.uint8)


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def perturb_pose_fixed(
    X: np.ndarray, translation: float, rotation: float, rng: np.random.Generator
) -> np.ndarray:
    """``X @ dX`` with ``dX`` a translation of exactly ``translation`` m and a rotation of exactly
    ``rotation`` rad, both in seeded random directions (expressed in X's child frame)."""
    dX = np.eye(4)
    dX[:3, :3] = Rotation.from_rotvec(rotation * _unit(rng)).as_matrix()
    dX[:3, 3] = translation * _unit(rng)
    return np.asarray(X, float) @ dX


def perturb_pose_gaussian(
    X: np.ndarray, translation_rms: float, rotation_rms: float, rng: np.random.Generator
) -> np.ndarray:
    """``X @ dX`` with ``dX`` isotropic Gaussian: translation RMS norm ``translation_rms`` m,
    rotation-vector RMS norm ``rotation_rms`` rad."""
    dX = np.eye(4)
    dX[:3, :3] = Rotation.from_rotvec(rng.normal(0.0, rotation_rms / np.sqrt(3), 3)).as_matrix()
    dX[:3, 3] = rng.normal(0.0, translation_rms / np.sqrt(3), 3)
    return np.asarray(X, float) @ dX
