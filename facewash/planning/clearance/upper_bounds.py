"""Rigorous upper bounds on arm-to-head-piece signed distances, to reject rows without Drake.

A pass/fail clearance check (``CloudClearanceChecker.check_path(..., fail_below=...)``) only needs
to know that a row comes closer than a threshold. For convex sets G (an arm geometry) and P (a
head piece) and any point x of P, the signed distance satisfies ``sd(G, P) <= sd_G(x)``, where
``sd_G(x)`` is the signed distance of the point to G (negative inside):

* x outside G: ``sd(G, P) <= dist(G, P) <= dist(G, x)`` (and ``sd <= 0`` if they overlap);
* x inside G: every translation that separates P from G moves x out of G, so the penetration
  depth is at least ``dist(x, boundary of G)``.

So a point known to lie in a piece (its centre: the mean of the points whose hull the piece
is) that is closer to an arm geometry than the threshold proves the row fails. The point
distances are exact for spheres, capsules, cylinders and boxes; for an ellipsoid the
inscribed sphere of its smallest semi-axis is used (a subset, so its distance is an upper
bound too). Frames: {W}; poses 4x4; lengths m.
"""

from __future__ import annotations

import numpy as np

from facewash.planning.clearance.lower_bounds import SHAPE_KINDS, ArmShapes

__all__ = ["point_signed_distance"]

_SPHERE, _CYL, _CAPS, _BOX, _ELL = (SHAPE_KINDS.index(k) for k in SHAPE_KINDS)


def point_signed_distance(
    shapes: ArmShapes, g: np.ndarray, X_WG: np.ndarray, x_W: np.ndarray
) -> np.ndarray:
    """Signed distance (M,) m from points ``x_W`` (M,3) to arm geometries ``g`` (M,) posed at
    ``X_WG`` (M,4,4) in {W}: negative inside, exact for spheres, capsules, cylinders and boxes,
    an upper bound for ellipsoids (their inscribed sphere)."""
    g = np.asarray(g, dtype=int)
    X = np.asarray(X_WG, dtype=float)
    d = np.asarray(x_W, dtype=float) - X[:, :3, 3]
    v = np.einsum("mji,mj->mi", X[:, :3, :3], d)  # the point in the geometry frame
    kind = shapes.kind[g]
    e = shapes.half[g]
    out = np.full(len(g), np.inf)
    # Sphere, and the ellipsoid's inscribed sphere.
    r = np.linalg.norm(v, axis=1)
    m = kind == _SPHERE
    out[m] = r[m] - e[m, 0]
    m = kind == _ELL
    out[m] = r[m] - e[m].min(axis=1)
    # Capsule: distance to the core segment on z, minus the radius.
    m = kind == _CAPS
    if np.any(m):
        z = np.clip(v[m, 2], -e[m, 2], e[m, 2])
        w = v[m].copy()
        w[:, 2] -= z
        out[m] = np.linalg.norm(w, axis=1) - e[m, 0]
    # Cylinder: radial and axial excess.
    m = kind == _CYL
    if np.any(m):
        dr = np.hypot(v[m, 0], v[m, 1]) - e[m, 0]
        da = np.abs(v[m, 2]) - e[m, 2]
        outside = np.hypot(np.maximum(dr, 0.0), np.maximum(da, 0.0))
        out[m] = np.where((dr <= 0.0) & (da <= 0.0), np.maximum(dr, da), outside)
    # Box.
    m = kind == _BOX
    if np.any(m):
        q = np.abs(v[m]) - e[m]
        out[m] = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    return out
