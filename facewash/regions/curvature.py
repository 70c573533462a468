"""Curvature features of a region's points: PCA surface variation and quadric H, K.

Surface variation ``l1 / (l1 + l2 + l3)`` with l1 <= l2 <= l3 the eigenvalues of the points'
covariance (0 for a plane, 1/3 for isotropic scatter).

The quadric ``z = aX^2 + bY^2 + cXY + dX + eY + f`` is fitted by least squares in the local frame
whose origin is the centroid and whose z axis is the PCA normal (the eigenvector of l1), turned
to point outwards (along the mean of the given outward normals). At the local origin
(X, Y) = (0, 0) the first fundamental form is E = 1 + d^2, F = d e, G = 1 + e^2, the second
(unit normal pointing to -z, i.e. *into* the surface for an outward z) L = -2a/w, M = -c/w,
N = -2b/w with w = sqrt(1 + d^2 + e^2), and

    H = (E N - 2 F M + G L) / (2 (E G - F^2)),   K = (L N - M^2) / (E G - F^2).

Sign convention: H > 0 where the surface bulges outwards (convex, like a sphere seen from
outside: H = 1/R, K = 1/R^2); H < 0 in hollows (eye sockets). K > 0 for bowls/domes, K < 0 at
saddles, 0 on planes and cylinders (cylinder radius R: |H| = 1/(2R)).
"""

from __future__ import annotations

import numpy as np

from facewash.regions.types import RegionFeatures

__all__ = [
    "CurvatureError",
    "pca_normals",
    "pca_frame",
    "surface_variation",
    "fit_quadric",
    "region_features",
]


class CurvatureError(ValueError):
    """Too few or degenerate points for the curvature features."""


def pca_frame(
    points: np.ndarray, normals: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA of points (N, 3): returns (centroid (3,), R (3, 3) with columns x, y, z = the local
    frame in the points' frame, z the smallest-variance axis, eigenvalues ascending (3,)).

    If ``normals`` (N, 3) are given, z is turned to agree with their mean (outward)."""
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 6:
        raise CurvatureError(f"need at least 6 points of shape (N, 3), got {P.shape}")
    c = P.mean(axis=0)
    C = np.cov((P - c).T, bias=True)
    w, U = np.linalg.eigh(C)
    z = U[:, 0]
    if normals is not None and len(normals):
        m = np.nanmean(np.asarray(normals, float), axis=0)
        if np.dot(z, m) < 0:
            z = -z
    x = U[:, 2]
    y = np.cross(z, x)
    x = np.cross(y, z)
    R = np.column_stack([x / np.linalg.norm(x), y / np.linalg.norm(y), z])
    return c, R, np.clip(w, 0.0, None)


def pca_normals(
    points: np.ndarray, normals: np.ndarray, k: int = 64, chunk: int = 20000
) -> np.ndarray:
    """Unit normals (N, 3) of points (N, 3) by PCA over their ``k`` nearest neighbours, each
    turned to agree with the given (outward) ``normals`` (N, 3); rows whose given normal is zero
    keep the PCA sign."""
    from scipy.spatial import cKDTree

    P = np.asarray(points, float)
    G = np.asarray(normals, float)
    k = min(k, len(P))
    out = np.zeros_like(P)
    tree = cKDTree(P)
    for s in range(0, len(P), chunk):
        _, j = tree.query(P[s : s + chunk], k=k)
        Q = P[j] - P[j].mean(axis=1, keepdims=True)
        C = np.einsum("nki,nkj->nij", Q, Q)
        _, U = np.linalg.eigh(C)
        n = U[:, :, 0]
        flip = np.einsum("ij,ij->i", n, G[s : s + chunk]) < 0
        n[flip] *= -1
        out[s : s + chunk] = n
    return out


def surface_variation(eigenvalues: np.ndarray) -> float:
    """l1 / (l1 + l2 + l3) of ascending covariance eigenvalues (dimensionless)."""
    w = np.asarray(eigenvalues, float)
    s = float(w.sum())
    return float(w[0] / s) if s > 0 else 0.0


def fit_quadric(points_local: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares (a, b, c, d, e, f) of z = aX^2 + bY^2 + cXY + dX + eY + f for points (N, 3)
    in the local frame (m); returns the coefficients and the RMS residual (m)."""
    X, Y, Z = points_local[:, 0], points_local[:, 1], points_local[:, 2]
    A = np.column_stack([X * X, Y * Y, X * Y, X, Y, np.ones_like(X)])
    coef, *_ = np.linalg.lstsq(A, Z, rcond=None)
    rms = float(np.sqrt(np.mean((A @ coef - Z) ** 2)))
    return coef, rms


def quadric_curvatures(coef: np.ndarray) -> tuple[float, float]:
    """(H in 1/m, K in 1/m^2) of the quadric at X = Y = 0, with the module's sign convention."""
    a, b, c, d, e, _ = (float(v) for v in coef)
    E, F, G = 1 + d * d, d * e, 1 + e * e
    w = np.sqrt(1 + d * d + e * e)
    L, M, N = -2 * a / w, -c / w, -2 * b / w
    den = E * G - F * F
    H = (E * N - 2 * F * M + G * L) / (2 * den)
    K = (L * N - M * M) / den
    return float(H), float(K)


def region_features(points: np.ndarray, normals: np.ndarray | None = None) -> RegionFeatures:
    """Curvature features of one region's points (N, 3) in {B} (m), with their outward unit
    normals (N, 3) for orientation and the normal spread."""
    P = np.asarray(points, dtype=float)
    c, R, w = pca_frame(P, normals)
    local = (P - c) @ R
    coef, rms = fit_quadric(local)
    H, K = quadric_curvatures(coef)
    spread = 0.0
    if normals is not None and len(normals):
        n = np.asarray(normals, float)
        m = n.mean(axis=0)
        m /= max(np.linalg.norm(m), 1e-12)
        ang = np.arccos(np.clip(n @ m, -1.0, 1.0))
        spread = float(np.sqrt(np.mean(ang**2)))
    return RegionFeatures(
        surface_variation=surface_variation(w),
        mean_curvature=H,
        gaussian_curvature=K,
        normal_spread=spread,
        quadric=tuple(float(v) for v in coef),
        rms_residual=rms,
        centroid_B=tuple(float(v) for v in c),
        normal_B=tuple(float(v) for v in R[:, 2]),
        n_points=len(P),
    )
