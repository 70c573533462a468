"""Waypoints on a cleaning region: a coverage raster (ours) or ordered landmarks (the method).

All points in the base frame {B}, metres. A region is given by its surface points (N,3); keep-out
zones (eye openings, nostrils, mouth) by closed 3D polygons (M,3) in {B}.

The coverage raster works in the region's PCA plane: (u, v) are the coordinates along the two
largest principal axes, h the height along the smallest. Raster lines run along u, spaced by
``spacing`` in v; each line is sampled every ``step`` and lifted back onto the surface by an
inverse-distance weighted height of the nearest region points. Samples closer than
``brush_radius + margin`` to a keep-out polygon (3D distance to its edges, or inside it) are
dropped; what remains of a line splits into *pieces*; consecutive pieces are joined in contact
when the straight join stays clear, otherwise the caller lifts the brush (a hop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.path import Path as MplPath
from scipy.spatial import cKDTree

__all__ = [
    "RegionFrame",
    "CoveragePath",
    "region_frame",
    "keepout_distance",
    "coverage_path",
    "landmark_path",
]


@dataclass(frozen=True)
class RegionFrame:
    """PCA frame of a region: centroid ``c`` (3,) m and axes ``E`` (3,3) whose columns are
    (u, v, h) directions in {B}; ``h`` is the smallest-variance axis."""

    c: np.ndarray
    E: np.ndarray

    def to_uvh(self, p_B: np.ndarray) -> np.ndarray:
        """(N,3) points in {B} -> (N,3) (u, v, h) coordinates (m)."""
        return (np.asarray(p_B, dtype=float) - self.c) @ self.E

    def to_B(self, uvh: np.ndarray) -> np.ndarray:
        """(N,3) (u, v, h) coordinates (m) -> points in {B}."""
        return np.asarray(uvh, dtype=float) @ self.E.T + self.c


@dataclass
class CoveragePath:
    """Waypoints (W,3) on the surface in {B} (m) and the piece index of each; a change of piece
    between consecutive waypoints means the join is not clear (the brush must hop)."""

    points_B: np.ndarray
    piece: np.ndarray
    frame: RegionFrame
    dropped_keepout: int = 0


def region_frame(points_B: np.ndarray, outward_B: np.ndarray | None = None) -> RegionFrame:
    """PCA frame of the region points (N,3), {B}. With ``outward_B`` (3,), h points that way."""
    P = np.asarray(points_B, dtype=float)
    c = P.mean(axis=0)
    w, V = np.linalg.eigh(np.cov((P - c).T))
    E = V[:, ::-1].copy()  # largest first: u, v, h
    if outward_B is not None and E[:, 2] @ np.asarray(outward_B, dtype=float) < 0:
        E[:, 2] *= -1.0
    if np.linalg.det(E) < 0:
        E[:, 1] *= -1.0
    return RegionFrame(c=c, E=E)


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (N,M) from points p (N,3) to segments a->b (M,3)."""
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    ap = p[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nmj,mj->nm", ap, ab) / L2, 0.0, 1.0)
    d = ap - t[..., None] * ab[None]
    return np.linalg.norm(d, axis=2)


def keepout_distance(p_B: np.ndarray, polygons_B: list[np.ndarray]) -> np.ndarray:
    """Distance (m) from points (N,3) to the nearest keep-out polygon (0 inside one), {B}.

    Distance to a polygon = 3D distance to its edges; a point whose projection onto the
    polygon's best-fit plane falls inside the polygon (and lies within 25 mm of that plane)
    counts as inside (distance 0). No polygons: ``inf`` everywhere.
    """
    p = np.atleast_2d(np.asarray(p_B, dtype=float))
    out = np.full(len(p), np.inf)
    for poly in polygons_B:
        V = np.asarray(poly, dtype=float)
        V = V[np.all(np.isfinite(V), axis=1)]
        if len(V) < 2:
            continue
        d = _seg_dist(p, V, np.roll(V, -1, axis=0)).min(axis=1)
        if len(V) >= 3:
            fr = region_frame(V)
            uvh_p = fr.to_uvh(p)
            uvh_v = fr.to_uvh(V)
            inside = MplPath(uvh_v[:, :2]).contains_points(uvh_p[:, :2])
            inside &= np.abs(uvh_p[:, 2]) < 0.025
            d = np.where(inside, 0.0, d)
        out = np.minimum(out, d)
    return out


class _Lifter:
    """Lift (u, v) to the surface: inverse-distance weighted h of the nearest region points."""

    def __init__(self, uvh: np.ndarray, k: int = 8):
        self.uvh = uvh
        self.tree = cKDTree(uvh[:, :2])
        self.k = min(k, len(uvh))

    def __call__(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, i = self.tree.query(uv, k=self.k)
        d = d.reshape(len(uv), self.k)
        i = i.reshape(len(uv), self.k)
        w = 1.0 / np.maximum(d, 1e-4) ** 2
        h = np.sum(w * self.uvh[i, 2], axis=1) / np.sum(w, axis=1)
        return h, d[:, 0]


def coverage_path(
    points_B: np.ndarray,
    keepouts_B: list[np.ndarray],
    brush_radius: float,
    spacing: float,
    step: float,
    margin: float,
    outward_B: np.ndarray | None = None,
    support: float | None = None,
    cloud_B: np.ndarray | None = None,
    cloud_normals_B: np.ndarray | None = None,
) -> CoveragePath:
    """Boustrophedon coverage raster of a region (see the module docstring).

    ``points_B`` (N,3) region surface points, {B}, m; ``spacing`` line spacing (m); ``step``
    waypoint spacing along a line (m); brush centres keep ``brush_radius + margin`` (m) from
    every keep-out polygon. ``support`` (m, default ``max(step, 3 mm)``): a raster sample needs a
    region point within this distance in (u, v) to count as on the region. With the whole face
    cloud (``cloud_B`` + outward ``cloud_normals_B``), consecutive raster pieces are joined in
    contact across the face outside the region (the join is projected onto the cloud and must
    stay on it and clear of the keep-outs); otherwise joins must stay on the region.
    """
    P = np.asarray(points_B, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 10:
        raise ValueError(f"region points: expected (N>=10, 3), got {P.shape}")
    fr = region_frame(P, outward_B)
    cloud = None
    if cloud_B is not None and cloud_normals_B is not None:
        cloud = (np.asarray(cloud_B, float), np.asarray(cloud_normals_B, float))
        cloud = (*cloud, cKDTree(cloud[0]))
    uvh = fr.to_uvh(P)
    lift = _Lifter(uvh)
    support = max(step, 0.003) if support is None else support
    need = brush_radius + margin
    v_lo, v_hi = uvh[:, 1].min(), uvh[:, 1].max()
    n_lines = max(1, int(np.ceil((v_hi - v_lo) / spacing)))
    dv = (v_hi - v_lo) / n_lines
    pts: list[np.ndarray] = []
    pieces: list[int] = []
    piece = -1
    dropped = 0
    prev_end: np.ndarray | None = None
    for j in range(n_lines):
        v = v_lo + (j + 0.5) * dv
        band = np.abs(uvh[:, 1] - v) <= dv / 2 + 1e-9
        if not np.any(band):
            continue
        u_lo, u_hi = uvh[band, 0].min(), uvh[band, 0].max()
        n_u = max(2, int(np.ceil((u_hi - u_lo) / step)) + 1)
        u = np.linspace(u_lo, u_hi, n_u)
        if j % 2 == 1:
            u = u[::-1]
        uv = np.column_stack([u, np.full_like(u, v)])
        h, dnear = lift(uv)
        on = dnear <= support
        p = fr.to_B(np.column_stack([uv, h]))
        kd = keepout_distance(p, keepouts_B) if keepouts_B else np.full(len(p), np.inf)
        ok = on & (kd >= need)
        dropped += int(np.sum(on & ~ok))
        # Split into runs of consecutive ok samples.
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            continue
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        for run in runs:
            seg = p[run]
            start = seg[0]
            joined = False
            if prev_end is not None and np.linalg.norm(start - prev_end) <= 1.6 * spacing + step:
                if cloud is not None:
                    join = _cloud_join(prev_end, start, cloud, keepouts_B, need, step)
                    if join is not None:
                        joined = True
                        if len(join):
                            pts.append(join)
                            pieces.extend([piece] * len(join))
                else:
                    joined = _join_clear(prev_end, start, fr, lift, keepouts_B, need, support, step)
            if not joined:
                piece += 1
            pts.append(seg)
            pieces.extend([piece] * len(seg))
            prev_end = seg[-1]
    if not pts:
        return CoveragePath(np.zeros((0, 3)), np.zeros(0, int), fr, dropped)
    return CoveragePath(np.vstack(pts), np.asarray(pieces, dtype=int), fr, dropped)


def _join_clear(
    a: np.ndarray,
    b: np.ndarray,
    fr: RegionFrame,
    lift: _Lifter,
    keepouts: list[np.ndarray],
    need: float,
    support: float,
    step: float,
) -> bool:
    """True if the surface path between waypoints a and b stays on the region and clear."""
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / (0.5 * step))) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    uv = fr.to_uvh(a[None] * (1 - t) + b[None] * t)[:, :2]
    h, dnear = lift(uv)
    if np.any(dnear > support):
        return False
    if keepouts:
        p = fr.to_B(np.column_stack([uv, h]))
        if np.any(keepout_distance(p, keepouts) < need):
            return False
    return True


def _cloud_join(a, b, cloud, keepouts, need: float, step: float, tol: float = 0.003):
    """Intermediate waypoints (J,3) joining a -> b on the cloud surface, or None if the join
    leaves the cloud (a projected sample farther than ``tol`` m from every cloud point) or
    comes closer than ``need`` to a keep-out polygon."""
    P, N, tree = cloud
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
    t = np.linspace(0.0, 1.0, n)[1:-1, None]
    if len(t) == 0:
        return np.zeros((0, 3))
    q = a[None] * (1 - t) + b[None] * t
    for _ in range(2):  # project onto the local tangent plane of the nearest cloud point
        d, i = tree.query(q)
        q = q + np.einsum("ij,ij->i", P[i] - q, N[i])[:, None] * N[i]
    d, _ = tree.query(q)
    if np.any(d > tol):
        return None
    if keepouts and np.any(keepout_distance(q, keepouts) < need):
        return None
    return q


def landmark_path(
    landmarks_B: np.ndarray, region_points_B: np.ndarray, row_spacing: float = 0.012, near=0.004
) -> np.ndarray:
    """The method's waypoints: the region's 3D landmarks (those within ``near`` m of a region
    point; NaN rows skipped), ordered in zigzag rows of ``row_spacing`` (m) in the region's PCA
    plane. Returns (W,3) in {B} and keeps them all (dense)."""
    L = np.asarray(landmarks_B, dtype=float)
    P = np.asarray(region_points_B, dtype=float)
    good = np.all(np.isfinite(L), axis=1)
    Lg = L[good]
    if len(Lg) == 0:
        return np.zeros((0, 3))
    d, _ = cKDTree(P).query(Lg)
    Lg = Lg[d <= near]
    if len(Lg) == 0:
        return np.zeros((0, 3))
    fr = region_frame(P)
    uvh = fr.to_uvh(Lg)
    row = np.floor((uvh[:, 1] - uvh[:, 1].min()) / row_spacing).astype(int)
    order = []
    for r, k in enumerate(np.unique(row)):
        ids = np.flatnonzero(row == k)
        ids = ids[np.argsort(uvh[ids, 0])]
        order.extend(ids if r % 2 == 0 else ids[::-1])
    return Lg[np.asarray(order, dtype=int)]
