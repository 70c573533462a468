"""Planning-complexity score of a set of regions.

Cleaning a face region by region costs two things: every change of region is a *connection*
(retreat from the skin, transfer, re-approach, a new inverse-kinematics configuration to find
and check), and inside a region the tool must follow the surface, which is harder the more the
surface normal varies (more re-orientation, more risk of configuration changes). We score a
partition of the face into N regions as

    C = sum_{i=1}^{N-1} ( c0 + |p_{i+1} - p_i| / L )  +  sum_{r=1}^{N} sigma_r / sigma_ref

* the first sum is the **connection cost**: the regions are visited in a greedy
  nearest-neighbour tour of their centroids p_i (m) starting from the highest region (largest
  coordinate along the face's up axis); each of the N - 1 connections costs a fixed ``c0``
  (``RegionConfig.connection_cost``, default 1) plus its transfer length over ``L``
  (``connection_length_m``, default 0.05 m);
* the second sum is the **within-region curvature non-uniformity**: sigma_r is the RMS angle
  (rad) between the region's point normals and their mean normal, over ``sigma_ref``
  (``spread_reference_rad``, default 0.35 rad = 20 deg). A plane scores 0; a region whose
  normals spread by 20 deg RMS scores 1. It measures how non-uniform the surface orientation
  is over the region, the integrated effect of its curvature: the tool has to turn that much
  while it sweeps the region (a sphere cap scores > 0 although its curvature is constant).

C is dimensionless. Merging regions removes connections but increases each merged region's
normal spread; the 9 cleaning regions should score lower than the 16 anatomical ones.
"""

from __future__ import annotations

import numpy as np

from facewash.regions.types import Region

__all__ = ["complexity_score"]


def complexity_score(
    regions: dict[str, Region],
    up_B: np.ndarray,
    connection_cost: float = 1.0,
    connection_length_m: float = 0.05,
    spread_reference_rad: float = 0.35,
) -> dict:
    """C of the regions that have features (see module docstring). ``up_B`` (3,) the face's up
    axis in {B}. Returns {"total", "connection", "nonuniformity", "order", "per_region"}."""
    keys = [k for k, r in regions.items() if r.features is not None]
    if not keys:
        return {"total": float("nan"), "connection": 0.0, "nonuniformity": 0.0, "order": []}
    cen = np.array([regions[k].features.centroid_B for k in keys])
    up = np.asarray(up_B, float)
    start = int(np.argmax(cen @ up))
    order = [start]
    left = set(range(len(keys))) - {start}
    conn = 0.0
    while left:
        cur = order[-1]
        nxt = min(left, key=lambda j: (float(np.linalg.norm(cen[j] - cen[cur])), j))
        conn += connection_cost + float(np.linalg.norm(cen[nxt] - cen[cur])) / connection_length_m
        order.append(nxt)
        left.remove(nxt)
    per = {k: regions[k].features.normal_spread / spread_reference_rad for k in keys}
    nonu = float(sum(per.values()))
    return {
        "total": conn + nonu,
        "connection": conn,
        "nonuniformity": nonu,
        "order": [keys[i] for i in order],
        "per_region": per,
    }
