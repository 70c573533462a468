"""Quality figures of a region trajectory: coverage and normal alignment.

Points in {B} (m), angles in rad.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["coverage", "alignment_errors"]


def coverage(
    region_points_B: np.ndarray,
    contact_p_BT: np.ndarray,
    brush_radius: float,
    cleanable: np.ndarray | None = None,
) -> float:
    """Share of the region's cleanable points within ``brush_radius`` (m) of the contact path.

    ``contact_p_BT`` (M,3): TCP positions while in contact; ``cleanable`` (N,) bool selects the
    points that may be brushed (outside the keep-out margin); default all. Distances are
    Euclidean in {B} from each point to the nearest contact sample (samples are <= 1.2 mm apart,
    so this is within ~0.6 mm of the distance to the path)."""
    P = np.asarray(region_points_B, dtype=float)
    if cleanable is not None:
        P = P[np.asarray(cleanable, dtype=bool)]
    if len(P) == 0:
        return 1.0
    C = np.asarray(contact_p_BT, dtype=float)
    if len(C) == 0:
        return 0.0
    d, _ = cKDTree(C).query(P)
    return float(np.mean(d <= brush_radius))


def alignment_errors(z_T_B: np.ndarray, normals_B: np.ndarray) -> np.ndarray:
    """Angle (rad) between each tool z axis (N,3) and the inward normal ``-n`` (N,3)."""
    z = np.asarray(z_T_B, dtype=float)
    n = np.asarray(normals_B, dtype=float)
    return np.arccos(np.clip(-np.einsum("ij,ij->i", z, n), -1.0, 1.0))
