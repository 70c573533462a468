"""Analytic skins as triangle meshes (m): a flat slab, a sphere (a convex bump such as the nose
tip) and a spherical bowl (a concave patch such as the orbit). For the tests and the
hydroelastic cross-check, where the answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import open3d as o3d
from scipy.spatial import Delaunay

__all__ = ["slab_mesh", "sphere_mesh", "bowl_mesh"]


def slab_mesh(half: float = 0.1, thickness: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """A box with its top face on z = 0 (the skin z <= 0), ``2 half`` wide; outward normals."""
    box = o3d.geometry.TriangleMesh.create_box(2 * half, 2 * half, thickness)
    box.translate([-half, -half, -thickness])
    return np.asarray(box.vertices).copy(), np.asarray(box.triangles).copy()


def sphere_mesh(radius: float, resolution: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """A sphere of ``radius`` (m) at the origin (chord sag ~ radius * (pi / resolution)^2 / 8)."""
    s = o3d.geometry.TriangleMesh.create_sphere(radius, resolution=resolution)
    return np.asarray(s.vertices).copy(), np.asarray(s.triangles).copy()


def bowl_mesh(rho: float, r_max: float, rings: int = 140) -> tuple[np.ndarray, np.ndarray]:
    """An open spherical bowl: the lower cap z = rho - sqrt(rho^2 - r^2) of the sphere of
    radius ``rho`` centred at (0, 0, rho), out to radius ``r_max`` < rho; the skin lies below
    it, faces wound so their normals point up into the bowl (out of the skin)."""
    if not (0 < r_max < rho):
        raise ValueError(f"bowl_mesh: r_max={r_max} m must be in (0, rho={rho} m)")
    pts = [np.zeros((1, 2))]
    for r in np.sqrt(np.linspace(0, 1, rings))[1:] * r_max:
        m = max(6, int(2 * math.pi * r / (r_max / rings)))
        a = 2 * math.pi * np.arange(m) / m
        pts.append(np.column_stack([r * np.cos(a), r * np.sin(a)]))
    xy = np.vstack(pts)
    V = np.column_stack([xy, rho - np.sqrt(rho**2 - np.sum(xy**2, axis=1))])
    T = Delaunay(xy).simplices.astype(np.int64)
    nz = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])[:, 2]
    T[nz < 0] = T[nz < 0][:, [0, 2, 1]]
    return V, T
