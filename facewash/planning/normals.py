"""Surface normals at waypoints: growing spherical neighbourhood + PCA (the method's step 2).

Points and normals are in the base frame {B} (m). The neighbourhood radius starts at ``r0`` and
grows by ``dr`` until it holds at least ``k`` cloud points (or reaches ``r_max``); the normal is
the eigenvector of the neighbourhood covariance with the smallest eigenvalue, oriented outward,
i.e. against the viewing camera's optical axis z_C (an outward normal faces the camera).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["estimate_normals", "orient_outward"]


def orient_outward(normals_B: np.ndarray, view_dirs_B: np.ndarray) -> np.ndarray:
    """Flip each normal (N,3) so that ``n . z_C < 0`` for its viewing axis ``z_C`` ((3,) or
    (N,3), unit, in {B}): outward normals face the camera that saw them."""
    n = np.asarray(normals_B, dtype=float).copy()
    z = np.broadcast_to(np.asarray(view_dirs_B, dtype=float), n.shape)
    flip = np.einsum("ij,ij->i", n, z) > 0.0
    n[flip] *= -1.0
    return n


def estimate_normals(
    cloud_B: np.ndarray,
    query_B: np.ndarray,
    view_dirs_B: np.ndarray,
    k: int = 30,
    r0: float = 0.003,
    dr: float = 0.001,
    r_max: float = 0.03,
    tree: cKDTree | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (M,3) at ``query_B`` (M,3) from the cloud ``cloud_B`` (N,3), {B}, m.

    For each query point the ball radius grows ``r0, r0 + dr, ...`` (m) until it holds ``k``
    points (at most ``r_max``; with fewer points the ``k`` nearest are used). Returns the
    normals and the radius (m) used per point. ``view_dirs_B`` is the viewing camera's z axis
    ((3,) or (M,3)) used to orient the normals outward.
    """
    cloud = np.asarray(cloud_B, dtype=float)
    q = np.atleast_2d(np.asarray(query_B, dtype=float))
    if cloud.ndim != 2 or cloud.shape[1] != 3 or len(cloud) < 3:
        raise ValueError(f"cloud_B: expected (N>=3, 3) points, got {cloud.shape}")
    tree = tree if tree is not None else cKDTree(cloud)
    kk = min(k, len(cloud))
    # Distance to the k-th neighbour tells which ring of the growing ball first holds k points.
    dk, idx = tree.query(q, k=kk)
    dk = dk.reshape(len(q), kk)
    idx = idx.reshape(len(q), kk)
    need = dk[:, -1]
    steps = np.ceil(np.maximum(need - r0, 0.0) / dr)
    radius = np.minimum(r0 + steps * dr, r_max)
    normals = np.empty_like(q)
    for i in range(len(q)):
        if radius[i] >= need[i]:
            nb = tree.query_ball_point(q[i], radius[i])
            pts = cloud[nb] if len(nb) >= 3 else cloud[idx[i]]
        else:
            pts = cloud[idx[i]]
        c = pts - pts.mean(axis=0)
        w, v = np.linalg.eigh(c.T @ c)
        normals[i] = v[:, 0]
    return orient_outward(normals, view_dirs_B), radius
