"""The test oracle of :func:`facewash.planning.clearance.lower_bounds.candidate_pairs`: the
same rigorous bounds computed the straightforward way (head sphere -> clusters -> pieces, three
separating directions per pair with exact support functions), without the fast version's
shortcuts. The tests check that the fast candidates are a subset of these and their bounds at
least these; ``bench/collision.py`` times both. Frames: {W} = {B}; poses 4x4; lengths m.
"""

from __future__ import annotations

import numpy as np

from facewash.planning.clearance.lower_bounds import (
    _CAPS,
    _CYL,
    _ELL,
    _SPHERE,
    ArmShapes,
    HeadPieces,
    JointChain,
    geometry_poses,
)


def arm_support(shapes: ArmShapes, g: np.ndarray, X_WG: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``max_{a in G} u.a`` (M,) of geometries ``g`` (M,) at poses ``X_WG`` (M,4,4) along unit
    directions ``u`` (M,3) in {W} (exact for every kind)."""
    v = np.einsum("mji,mj->mi", X_WG[:, :3, :3], u)  # u in the geometry frame
    kind = shapes.kind[g]
    e = shapes.half[g]
    av = np.abs(v)
    s = np.sum(e * av, axis=1)  # box
    cyl = e[:, 2] * av[:, 2] + e[:, 0] * np.sqrt(np.maximum(0.0, v[:, 0] ** 2 + v[:, 1] ** 2))
    s = np.where(kind == _CYL, cyl, s)
    s = np.where(kind == _CAPS, e[:, 2] * av[:, 2] + e[:, 0], s)
    s = np.where(kind == _SPHERE, e[:, 0], s)
    s = np.where(kind == _ELL, np.sqrt(np.sum((e * v) ** 2, axis=1)), s)
    return np.einsum("mi,mi->m", u, X_WG[:, :3, 3]) + s


def piece_min_support(pieces: HeadPieces, p: np.ndarray, u: np.ndarray) -> np.ndarray:
    """A lower bound of ``min_{b in piece} u.b`` (M,) for pieces ``p`` (M,) along unit
    directions ``u`` (M,3): the support of the piece's inflated bounding box."""
    a = np.abs(np.einsum("mij,mi->mj", pieces.axes[p], u))
    return (
        np.einsum("mi,mi->m", u, pieces.centres[p])
        - np.sum(a * pieces.half[p], axis=1)
        - pieces.inflate[p]
    )


def _seg_dist(c: np.ndarray, a: np.ndarray, ax: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Distance (...) from points ``c`` to the segments ``a + t ax``, ``|t| <= h``."""
    d = c - a
    t = np.clip(np.sum(d * ax, axis=-1), -h, h)
    return np.linalg.norm(d - t[..., None] * ax, axis=-1)


def _sphere_bound(
    c: np.ndarray,
    R: np.ndarray | float,
    a: np.ndarray,
    ax: np.ndarray,
    h: np.ndarray,
    r: np.ndarray,
    e: np.ndarray,
) -> np.ndarray:
    """Lower bound (...) of the signed distance from arm geometries (capsule: core segment
    ``a + t ax``, ``|t| <= h``, radius ``r``; extent ``e`` along ``ax`` from ``a``) to spheres
    (centres ``c``, radii ``R``): the larger of the capsule-sphere gap and the gap along the
    axis."""
    d = c - a
    along = np.sum(d * ax, axis=-1)
    t = np.clip(along, -h, h)
    seg = np.linalg.norm(d - t[..., None] * ax, axis=-1) - r
    return np.maximum(seg, np.abs(along) - e) - R


def _unit(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(d, axis=1)
    ok = n > 1e-12
    out = np.zeros_like(d)
    out[ok] = d[ok] / n[ok, None]
    return out, ok


def _expand(sel: np.ndarray, k: np.ndarray, pieces: HeadPieces) -> tuple[np.ndarray, np.ndarray]:
    """(selection index, piece) for every member piece of the clusters ``k``."""
    counts = pieces.ptr[k + 1] - pieces.ptr[k]
    total = int(counts.sum())
    first = np.repeat(pieces.ptr[k], counts)
    offs = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.repeat(sel, counts), pieces.members[first + offs]


def candidate_pairs_reference(
    chain: JointChain,
    shapes: ArmShapes,
    pieces: HeadPieces,
    Q: np.ndarray,
    max_distance: float,
    tol: float = 1e-4,
    X_WL: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The (row, geometry, piece) triples whose signed distance may be below
    ``max_distance + tol`` (m), for finite joint rows ``Q`` (N,n) rad, and a rigorous lower
    bound (m) of each one's signed distance: ``(rows, g, p, lower)`` (M,) each, sorted by row
    then bound. Every pair left out has a signed distance >= ``max_distance + tol``.
    ``X_WL`` (N,n,4,4): the chain bodies' poses of ``Q`` (:func:`chain_poses`), when the
    caller has them already.

    The straightforward version (full (N*G) arrays, a dense rows x clusters matrix, the
    general support functions), kept as the reference of :func:`candidate_pairs` for the tests
    and ``bench/collision.py``: the same bounds, so the same candidates up to rounding."""
    Q = np.asarray(Q, dtype=float)
    N = len(Q)
    G = len(shapes.kind)
    empty = (np.zeros(0, int), np.zeros(0, int), np.zeros(0, int), np.zeros(0))
    if N == 0:
        return empty
    cut = float(max_distance) + float(tol)
    X_WG = geometry_poses(chain, shapes, Q).reshape(N * G, 4, 4)
    g_all = np.tile(np.arange(G), N)
    # Each geometry inside a capsule: core segment (centre, axis, half length) + radius.
    c_G = X_WG[:, :3, 3]
    ax_G = X_WG[np.arange(N * G), :3, shapes.axis_index[g_all]]
    h_G = shapes.seg[g_all]
    r_G = shapes.cap_radius[g_all]
    e_G = shapes.axial[g_all]
    # 1. Geometry vs the head sphere.
    d = _sphere_bound(pieces.head_centre, pieces.head_radius, c_G, ax_G, h_G, r_G, e_G)
    sel = np.flatnonzero(d < cut)
    if len(sel) == 0:
        return empty
    # 2. ... vs the cluster spheres: bounding spheres first (dense), then the capsule.
    c = c_G[sel]
    C = pieces.cluster_centres
    D2 = np.sum(c * c, axis=1)[:, None] + np.sum(C * C, axis=1)[None] - 2.0 * (c @ C.T)
    reach = shapes.radius[g_all[sel]][:, None] + pieces.cluster_radius[None] + cut
    si, k = np.nonzero(D2 < reach * reach + 1e-9)
    if len(si) == 0:
        return empty
    f = sel[si]
    d = _sphere_bound(C[k], pieces.cluster_radius[k], c_G[f], ax_G[f], h_G[f], r_G[f], e_G[f])
    # ... and the cluster's box along the geometry's axis (the arm's extent there: e_G).
    bc, ba, bh, bi = (v[k] for v in pieces.cluster_box)
    u = ax_G[f] * np.where(np.einsum("mi,mi->m", bc - c_G[f], ax_G[f]) >= 0.0, 1.0, -1.0)[:, None]
    b = (
        np.einsum("mi,mi->m", u, bc - c_G[f])
        - np.sum(np.abs(np.einsum("mij,mi->mj", ba, u)) * bh, axis=1)
        - bi
        - e_G[f]
    )
    d = np.maximum(d, b)
    keep = d < cut
    si, k = si[keep], k[keep]
    if len(si) == 0:
        return empty
    # 3. ... vs the member pieces: their spheres, and along the geometry's axis each piece's
    #    box inside a flat cylinder (axis the piece normal, radius its in-plane half diagonal).
    s, p = _expand(sel[si], k, pieces)
    cp = pieces.centres[p]
    a, ax = c_G[s], ax_G[s]
    d = cp - a
    along = np.einsum("mi,mi->m", d, ax)
    t = np.clip(along, -h_G[s], h_G[s])
    lb = np.linalg.norm(d - t[:, None] * ax, axis=1) - r_G[s] - pieces.radius[p]
    cn = np.abs(np.einsum("mi,mi->m", pieces.normals[p], ax))
    hp = pieces.half[p]
    ext = hp[:, 0] * cn + np.hypot(hp[:, 1], hp[:, 2]) * np.sqrt(np.maximum(0.0, 1.0 - cn * cn))
    lb = np.maximum(lb, np.abs(along) - e_G[s] - ext - pieces.inflate[p])
    keep = lb < cut
    s, p, lb, cp = s[keep], p[keep], lb[keep], cp[keep]
    if len(s) == 0:
        return empty
    # 4. Separating directions with the exact arm support and the piece's box support:
    #    the closest core-segment point -> piece centre, the piece normal, the core axis.
    g = g_all[s]
    X = X_WG[s]
    a = X[:, :3, 3]
    ax = ax_G[s]
    t = np.clip(np.einsum("mi,mi->m", cp - a, ax), -h_G[s], h_G[s])
    u, ok = _unit(cp - (a + t[:, None] * ax))
    b = piece_min_support(pieces, p, u) - arm_support(shapes, g, X, u)
    lb = np.where(ok, np.maximum(lb, b), lb)
    n = pieces.normals[p]
    u2 = n * np.where(np.einsum("mi,mi->m", cp - a, n) >= 0.0, 1.0, -1.0)[:, None]
    b = piece_min_support(pieces, p, u2) - arm_support(shapes, g, X, u2)
    lb = np.maximum(lb, b)
    u3 = ax * np.where(np.einsum("mi,mi->m", cp - a, ax) >= 0.0, 1.0, -1.0)[:, None]
    b = piece_min_support(pieces, p, u3) - arm_support(shapes, g, X, u3)
    lb = np.maximum(lb, b)
    keep = lb < cut
    rows = s[keep] // G
    g, p, lb = g[keep], p[keep], lb[keep]
    order = np.lexsort((lb, rows))
    return rows[order], g[order], p[order], lb[order]
