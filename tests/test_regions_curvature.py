"""Curvature features on surfaces of known curvature (sphere, cylinder, plane, saddle)."""

from __future__ import annotations

import numpy as np
import pytest

from facewash.regions.curvature import CurvatureError, region_features


def _rot(seed):
    q = np.random.default_rng(seed).normal(size=(3, 3))
    Q, _ = np.linalg.qr(q)
    return Q * np.sign(np.linalg.det(Q))


def _sphere_cap(R, half_angle, n=3000, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.uniform(np.cos(half_angle), 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - z**2)
    nrm = np.column_stack([s * np.cos(phi), s * np.sin(phi), z])
    return R * nrm, nrm


@pytest.mark.parametrize("R", [0.03, 0.08, 0.2])
def test_sphere_cap_from_outside(R):
    P, N = _sphere_cap(R, np.deg2rad(15))  # quadric fit: ~4% bias at 15 deg
    Q = _rot(1)
    f = region_features(P @ Q.T + [0.4, -0.1, 0.3], N @ Q.T)
    assert f.mean_curvature == pytest.approx(1 / R, rel=0.05)
    assert f.gaussian_curvature == pytest.approx(1 / R**2, rel=0.1)
    assert 0 < f.surface_variation < 0.05


def test_sphere_seen_from_inside_is_negative_mean_curvature():
    R = 0.05
    P, N = _sphere_cap(R, np.deg2rad(20))
    f = region_features(P, -N)  # outward normal points to the centre: a hollow (eye socket)
    assert f.mean_curvature == pytest.approx(-1 / R, rel=0.05)
    assert f.gaussian_curvature == pytest.approx(1 / R**2, rel=0.1)


def test_cylinder_has_half_curvature_and_zero_gaussian():
    R = 0.06
    rng = np.random.default_rng(2)
    th = rng.uniform(-0.4, 0.4, 3000)
    y = rng.uniform(-0.02, 0.02, 3000)
    N = np.column_stack([np.sin(th), np.zeros_like(th), np.cos(th)])
    P = np.column_stack([R * np.sin(th), y, R * np.cos(th)])
    f = region_features(P, N)
    assert f.mean_curvature == pytest.approx(1 / (2 * R), rel=0.05)
    assert abs(f.gaussian_curvature) < 0.05 / R**2


def test_plane_is_flat_and_noise_free_variation_zero():
    rng = np.random.default_rng(3)
    P = np.column_stack([rng.uniform(-0.05, 0.05, (2000, 2)), np.zeros(2000)])
    Q = _rot(4)
    f = region_features(P @ Q.T, np.tile(Q[:, 2], (2000, 1)))
    assert abs(f.mean_curvature) < 1e-6 and abs(f.gaussian_curvature) < 1e-6
    assert f.surface_variation < 1e-12
    assert f.normal_spread < 1e-6


def test_saddle_has_negative_gaussian_curvature():
    rng = np.random.default_rng(5)
    XY = rng.uniform(-0.02, 0.02, (3000, 2))
    k1, k2 = 20.0, -10.0  # principal curvatures 1/m
    Z = -0.5 * (k1 * XY[:, 0] ** 2 + k2 * XY[:, 1] ** 2)
    P = np.column_stack([XY, Z])
    f = region_features(P, np.tile([0, 0, 1.0], (3000, 1)))
    assert f.gaussian_curvature == pytest.approx(k1 * k2, rel=0.05)
    assert f.mean_curvature == pytest.approx((k1 + k2) / 2, rel=0.05)


def test_too_few_points_is_a_clear_error():
    with pytest.raises(CurvatureError, match="at least 6"):
        region_features(np.zeros((3, 3)))
