"""The fused face cloud as small convex pieces (or sphere centres): the head of the
clearance queries (:mod:`facewash.planning.clearance.checker` registers them with Drake).

``voxel_centres``: the centroid of every occupied ``voxel`` cell. ``patch_pieces``: each
cell's points plus those within ``overlap`` of the cell, thickened by +-``thickness`` / 2
along the cell's PCA normal (so neighbouring pieces overlap and leave no gap); its convex hull
(``hull_vertices``) is taken only when the piece is registered. Points and lengths in {B}, m.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

__all__ = ["voxel_centres", "unique_cells", "cell_points", "patch_pieces", "hull_vertices"]


def unique_cells(key: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(key, axis=0, return_inverse=True, return_counts=True)`` for integer cell
    keys (N,3), through one scalar code per row that sorts like the rows (several times
    faster; the same cells in the same lexicographic order)."""
    if len(key) == 0:
        return key.reshape(0, 3), np.zeros(0, np.int64), np.zeros(0, np.int64)
    lo = key.min(axis=0)
    k = key - lo
    n = k.max(axis=0) + 1
    code = (k[:, 0] * n[1] + k[:, 1]) * n[2] + k[:, 2]
    _, first, inv, counts = np.unique(
        code, return_index=True, return_inverse=True, return_counts=True
    )
    return key[first], inv.reshape(-1), counts


def voxel_centres(points_B: np.ndarray, voxel: float) -> np.ndarray:
    """Centroids (M,3) of the points (N,3) falling into each cubic voxel of edge ``voxel`` m."""
    P = np.asarray(points_B, dtype=float)
    P = P[np.all(np.isfinite(P), axis=1)]
    key = np.floor(P / voxel).astype(np.int64)
    _, inv, counts = unique_cells(key)
    out = np.zeros((len(counts), 3))
    np.add.at(out, inv, P)
    return out / counts[:, None]


def cell_points(
    P: np.ndarray, cells: np.ndarray, voxel: float, overlap: float
) -> tuple[np.ndarray, np.ndarray]:
    """The points of each grown cell ``[k voxel - overlap, (k + 1) voxel + overlap]`` (m, {B}):
    ``(idx, starts)``, cell ``ci`` holds ``P[idx[starts[ci]:starts[ci + 1]]]``, in the order of
    one ``cKDTree.query_ball_point`` per cell (one batched query, one vectorised box test)."""
    lo = cells * voxel - overlap
    hi = (cells + 1) * voxel + overlap
    lists = cKDTree(P).query_ball_point(
        0.5 * (lo + hi), 0.5 * np.sqrt(3) * (voxel + 2 * overlap), return_sorted=False
    )
    sizes = np.fromiter(map(len, lists), np.int64, len(lists))
    idx = np.fromiter(itertools.chain.from_iterable(lists), np.int64, int(sizes.sum()))
    owner = np.repeat(np.arange(len(cells)), sizes)
    Q = P[idx]
    inside = np.all((Q >= lo[owner]) & (Q <= hi[owner]), axis=1)
    idx, owner = idx[inside], owner[inside]
    return idx, np.searchsorted(owner, np.arange(len(cells) + 1))


def patch_pieces(
    points_B: np.ndarray, voxel: float, overlap: float, thickness: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(centre (3,), points (M,3)) of each convex piece in {B} (see the module docstring): the
    piece is the convex hull of its points (the cell's points moved +-``thickness`` / 2 along
    the cell's normal), computed when the piece is registered with Drake
    (:func:`hull_vertices`), so pieces that no query reaches never pay for it. Cells whose
    points are (nearly) collinear have no solid hull and give no piece. The point selection
    and the normals' ``eigh`` are batched over all cells; the means and covariances stay per
    cell (numpy's per-array summation order: the same floats as a per-cell loop)."""
    P = np.asarray(points_B, dtype=float)
    P = P[np.all(np.isfinite(P), axis=1)]
    key = np.floor(P / voxel).astype(np.int64)
    cells, _, _ = unique_cells(key)
    idx, starts = cell_points(P, cells, voxel, overlap)
    Qs, cs, covs = [], [], []
    for ci in np.flatnonzero(np.diff(starts) >= 3):
        Q = P[idx[starts[ci] : starts[ci + 1]]]
        c = Q.mean(axis=0)
        Qs.append(Q)
        cs.append(c)
        covs.append(np.cov((Q - c).T) if len(Q) > 3 else np.eye(3))
    if not Qs:
        return []
    w, V = np.linalg.eigh(np.stack(covs))  # same vectors as per-matrix calls
    normals = V[:, :, 0]
    # Collinear points (second variance ~0) thicken to a flat set: no solid piece.
    solid = w[:, 1] > 1e-12 * np.maximum(w[:, 2], 1e-300)
    out = []
    for Q, c, n, ok in zip(Qs, cs, normals, solid, strict=True):
        if ok:
            out.append((c, np.vstack([Q + 0.5 * thickness * n, Q - 0.5 * thickness * n])))
    return out


def hull_vertices(pts: np.ndarray) -> np.ndarray:
    """The vertices (M,3) of the convex hull of ``pts`` (N,3) (all of them if qhull cannot
    separate them; Drake then takes the hull itself)."""
    try:
        return pts[ConvexHull(pts).vertices]
    except QhullError:
        return pts
