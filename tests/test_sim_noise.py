"""Depth/colour noise and calibration-error models, measured on a flat target."""

from __future__ import annotations

import numpy as np
import pytest

from facewash.robot.transforms import invert, rotation_angle
from facewash.sim.noise import (
    DepthNoiseConfig,
    add_color_noise,
    apply_depth_noise,
    perturb_pose_fixed,
    perturb_pose_gaussian,
    quantize_depth,
)

H, W = 240, 320


def _flat(z: float) -> np.ndarray:
    return np.full((H, W), z)


def _measured_std(z: float, cfg: DepthNoiseConfig, seed: int = 0) -> tuple[float, float]:
    """Std (m) of the quantised noisy depth of a flat target at z, and the missing share."""
    d = apply_depth_noise(_flat(z), cfg, np.random.default_rng(seed))
    q = quantize_depth(d) * cfg.depth_scale
    inner = q[5:-5, 5:-5]  # keep away from the image border (counts as an edge)
    ok = inner > 0
    return float(inner[ok].std()), float(1.0 - ok.mean())


def test_std_at_30cm_is_about_one_millimetre_and_missing_share_a_few_percent():
    cfg = DepthNoiseConfig()
    std, missing = _measured_std(0.30, cfg)
    print(f"flat target at 0.30 m: std {std * 1e3:.3f} mm, missing {missing * 100:.2f} %")
    assert 0.8e-3 < std < 1.25e-3  # 1 mm noise + 1 mm quantisation (+0.083 mm^2)
    assert 0.015 < missing < 0.05


def test_noise_grows_quadratically_with_depth():
    cfg = DepthNoiseConfig()
    s30, _ = _measured_std(0.30, cfg)
    s60, _ = _measured_std(0.60, cfg)
    print(f"std 0.30 m {s30 * 1e3:.3f} mm, 0.60 m {s60 * 1e3:.3f} mm, ratio {s60 / s30:.2f}")
    assert 3.3 < s60 / s30 < 4.5


def test_no_noise_is_exact_quantisation_and_keeps_every_pixel():
    d = apply_depth_noise(_flat(0.3004), DepthNoiseConfig.none(), np.random.default_rng(0))
    q = quantize_depth(d)
    assert q.dtype == np.uint16 and np.all(q == 300)


def test_flying_pixels_only_at_a_depth_step():
    z = _flat(0.30)
    z[:, W // 2 :] = 0.40  # a 10 cm step
    d = apply_depth_noise(
        z, DepthNoiseConfig(sigma_ref=0.0, missing_fraction=0.0), np.random.default_rng(1)
    )
    between = np.isfinite(d) & (d > 0.305) & (d < 0.395)
    cols = np.nonzero(between)[1]
    assert between.sum() > 0.2 * H  # a good share of the edge pixels fly
    assert np.all(np.abs(cols - (W // 2 - 0.5)) <= 1.0)  # ... and only there
    assert np.isnan(d[:, W // 2 - 1 : W // 2 + 1]).sum() > 0  # some edge pixels are dropped


def test_quantize_handles_no_data_and_range():
    d = np.array([[np.nan, 0.0, 0.0004, 0.0006, 70.0, 1.2345]])
    assert quantize_depth(d).tolist() == [[0, 0, 0, 1, 0, 1234]]


def test_scaled_and_invalid_settings():
    assert DepthNoiseConfig.scaled(2.0).sigma(0.3) == pytest.approx(0.002)
    assert DepthNoiseConfig.scaled(0.0) == DepthNoiseConfig.none()
    with pytest.raises(ValueError, match="scale"):
        DepthNoiseConfig.scaled(-1.0)
    with pytest.raises(ValueError, match="missing_fraction"):
        DepthNoiseConfig(missing_fraction=1.5)


def test_color_noise_std():
    rgb = np.full((100, 100, 3), 128, np.uint8)
    out = add_color_noise(rgb, 2.0, np.random.default_rng(0))
    assert out.dtype == np.uint8
    assert 1.8 < (out.astype(float) - 128).std() < 2.2


def test_fixed_pose_error_has_the_requested_size():
    rng = np.random.default_rng(3)
    X = np.eye(4)
    X[:3, 3] = [0.075, 0, 0.045]
    Y = perturb_pose_fixed(X, 0.0015, np.deg2rad(0.4), rng)
    dX = invert(X) @ Y
    assert np.linalg.norm(dX[:3, 3]) == pytest.approx(0.0015, rel=1e-9)
    assert rotation_angle(dX[:3, :3]) == pytest.approx(np.deg2rad(0.4), rel=1e-6)
    Z = perturb_pose_fixed(X, 0.0015, np.deg2rad(0.4), np.random.default_rng(4))
    assert not np.allclose(Y, Z)  # the direction depends on the seed


def test_gaussian_pose_noise_rms():
    rng = np.random.default_rng(5)
    d = [invert(np.eye(4)) @ perturb_pose_gaussian(np.eye(4), 1e-4, 1e-3, rng) for _ in range(2000)]
    t = np.sqrt(np.mean([np.sum(x[:3, 3] ** 2) for x in d]))
    r = np.sqrt(np.mean([rotation_angle(x[:3, :3]) ** 2 for x in d]))
    assert t == pytest.approx(1e-4, rel=0.08) and r == pytest.approx(1e-3, rel=0.08)


def test_depth_is_resampled_from_the_coarser_depth_grid():
    z = np.tile(np.linspace(0.3, 0.4, W), (H, 1))  # every column its own depth
    cfg = DepthNoiseConfig(
        sigma_ref=0.0,
        missing_fraction=0.0,
        edge_drop=0.0,
        flying_fraction=0.0,
        depth_resolution_scale=0.625,
    )
    d = apply_depth_noise(z, cfg, np.random.default_rng(0))
    distinct = len(np.unique(d[H // 2]))
    print(f"distinct depths in a row: {distinct} of {W} (scale {cfg.depth_resolution_scale})")
    assert distinct == pytest.approx(cfg.depth_resolution_scale * W, abs=2)
    assert np.max(np.abs(d - z)) < 2.5 * 0.1 / W  # at most ~2 colour pixels away
