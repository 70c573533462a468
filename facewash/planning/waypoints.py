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

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain

import numpy as np
from matplotlib.path import Path as MplPath
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

__all__ = [
    "RegionFrame",
    "CoveragePath",
    "region_frame",
    "keepout_distance",
    "coverage_path",
    "landmark_path",
    "allowed_centres",
    "cleanable_mask",
    "Keepouts",
    "as_keepouts",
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
    """Distances (N,M) from points p (N,3) to segments a->b (M,3).

    Per coordinate on (N,M) arrays (no (N,M,3) temporaries). The projection parameter sums
    the coordinate products in the order x, z, y: the order ``np.einsum('nmj,mj->nm')``
    used here before, so the distances are unchanged to the last bit."""
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = ab[:, 0], ab[:, 1], ab[:, 2]
    dx = p[:, 0, None] - ax
    dy = p[:, 1, None] - ay
    dz = p[:, 2, None] - az
    t = dx * bx
    t += dz * bz
    t += dy * by
    t /= L2
    np.clip(t, 0.0, 1.0, out=t)
    dx -= t * bx
    dy -= t * by
    dz -= t * bz
    dx *= dx
    dy *= dy
    dz *= dz
    dx += dy
    dx += dz
    return np.sqrt(dx, out=dx)


def keepout_distance(p_B: np.ndarray, polygons_B: list[np.ndarray]) -> np.ndarray:
    """Distance (m) from points (N,3) to the nearest keep-out polygon (0 inside one), {B}.

    Distance to a polygon = 3D distance to its edges; a point whose projection onto the
    polygon's best-fit plane falls inside the polygon (and lies within 25 mm of that plane)
    counts as inside (distance 0). No polygons: ``inf`` everywhere.

    A polygon's edges are measured only for the points its bounding ball could be nearest
    to (lower bound below the smallest upper bound over all polygons); the others cannot
    change the minimum, so the distances are those of measuring every pair.
    """
    p = np.atleast_2d(np.asarray(p_B, dtype=float))
    out = np.full(len(p), np.inf)
    polys = [q for q in as_keepouts(polygons_B).geometry if len(q[0]) >= 2]
    if not polys or len(p) == 0:
        return out
    diffs = [p - q[4] for q in polys]
    rhos = [np.sqrt(np.einsum("ij,ij->i", d, d)) for d in diffs]
    # min over polygons of (distance to the ball centre + ball radius) bounds the answer
    ub = np.min([r + q[5] for r, q in zip(rhos, polys, strict=True)], axis=0) + _SLACK
    for q, diff, rho in zip(polys, diffs, rhos, strict=True):
        idx = np.flatnonzero(~(_lower_bound(rho, q) > ub))
        if len(idx):
            out[idx] = np.minimum(out[idx], _polygon_distance(p, diff, idx, q))
    return out


def _keepout_clear(p_B: np.ndarray, polygons_B: list[np.ndarray], need: float) -> np.ndarray:
    """(N,) bool: ``keepout_distance(p_B, polygons_B) >= need`` (the same mask), measuring a
    polygon only for the points within ``need`` of its bounding ball (or possibly inside it)."""
    p = np.atleast_2d(np.asarray(p_B, dtype=float))
    ok = np.ones(len(p), bool)
    for q in as_keepouts(polygons_B).geometry:
        if len(q[0]) < 2:
            continue
        diff = p - q[4]
        rho = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        idx = np.flatnonzero(~(_lower_bound(rho, q) >= need))
        if len(idx):
            ok[idx] &= _polygon_distance(p, diff, idx, q) >= need
    return ok


# Absolute slack (m) on the bounding-ball bounds: far above the round-off of the distances
# (~1e-17 m at face scale), far below anything a keep-out test resolves.
_SLACK = 1e-9


def _lower_bound(rho: np.ndarray, q: tuple) -> np.ndarray:
    """A lower bound (m) of a polygon's keep-out distance for points at ``rho`` (N,) from its
    bounding-ball centre: 0 where the point may be inside (within the inside slab's ball),
    else the distance to the ball of its edges, less the slack."""
    lb = rho - q[5] - _SLACK
    if q[2] is not None:
        lb[rho <= q[6] + _SLACK] = 0.0
    return lb


def _polygon_distance(p: np.ndarray, diff: np.ndarray, idx: np.ndarray, q: tuple) -> np.ndarray:
    """One polygon's keep-out distance (m) for the points ``p[idx]`` (edges, 0 inside), with
    ``diff = p - centre`` of all points: the (u, v, h) of the inside test come from the
    full array (the product of the whole array, as before the bounds)."""
    V, V_next, fr, path = q[:4]
    d = _seg_dist(p[idx], V, V_next).min(axis=1)
    if fr is not None:
        uvh_p = (diff @ fr.E)[idx]
        inside = path.contains_points(uvh_p[:, :2])
        inside &= np.abs(uvh_p[:, 2]) < 0.025
        d = np.where(inside, 0.0, d)
    return d


def _polygon(poly: np.ndarray) -> tuple:
    """A keep-out polygon's finite vertices V, V rolled by one (the edge ends), its best-fit
    frame and its outline in that frame's (u, v) (None, None below 3 vertices), then the centre
    of its bounding ball (the frame's origin), that ball's radius (every edge inside it) and the
    radius of the ball holding its inside slab (the outline's ball, 25 mm off the plane)."""
    V = np.asarray(poly, dtype=float)
    V = V[np.all(np.isfinite(V), axis=1)]
    fr = path = None
    c = V.mean(axis=0) if len(V) else np.zeros(3)
    if len(V) >= 3:
        fr = region_frame(V)
        c = fr.c
        path = MplPath(fr.to_uvh(V)[:, :2])
    r_edge = float(np.max(np.linalg.norm(V - c, axis=1))) if len(V) else 0.0
    r_in = float(np.hypot(r_edge, 0.025))
    return (V, np.roll(V, -1, axis=0), fr, path, c, r_edge, r_in)


class Keepouts(Sequence):
    """The keep-out polygons (eyes, nostrils, mouth opening; each (M,3) m in {B}) with what is
    derived from them and asked for again and again: each polygon's frame, outline and bounding
    balls (at construction), and, on first use, the allowed brush centres on a cloud and the
    cleanable masks of regions. It is a read-only sequence of the polygons (copies, flagged
    read-only), so what it remembers cannot go stale; build one per plan
    (:func:`facewash.planning.pipeline.region_inputs` does) and pass it wherever keep-outs go.
    A plain list of polygons works everywhere too (nothing is then remembered)."""

    def __init__(self, polygons_B) -> None:
        self._polys = []
        for poly in polygons_B:
            a = np.array(poly, dtype=float, copy=True)
            a.setflags(write=False)
            self._polys.append(a)
        self.geometry = [_polygon(a) for a in self._polys]
        self._memo: dict = {}

    def __len__(self) -> int:
        return len(self._polys)

    def __getitem__(self, i):
        return self._polys[i]

    def remember(self, key: tuple, compute):
        """The value for ``key`` (computed by ``compute()`` the first time)."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]


def as_keepouts(polygons_B: Sequence[np.ndarray]) -> Keepouts:
    """``polygons_B`` as :class:`Keepouts` (itself when it already is one)."""
    return polygons_B if isinstance(polygons_B, Keepouts) else Keepouts(polygons_B)


def _digest(*arrays: np.ndarray) -> bytes:
    """A value key of arrays (shape, dtype and bytes), for :meth:`Keepouts.remember`."""
    h = hashlib.sha1()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.shape, a.dtype.str)).encode())
        h.update(a.tobytes())
    return h.digest()


class _CloudProjector:
    """Drop (u, v) samples onto the face cloud along -h of a region frame: the outermost cloud
    points (largest h) within ``radius`` in (u, v) give the surface height (their median)."""

    def __init__(self, cloud_B: np.ndarray, fr: RegionFrame, box: np.ndarray, radius: float):
        uvh = fr.to_uvh(cloud_B)
        lo, hi = box
        u, v = uvh[:, 0], uvh[:, 1]
        sel = (u >= lo[0]) & (u <= hi[0]) & (v >= lo[1]) & (v <= hi[1])
        self.uvh = uvh[sel]
        self.radius = radius
        self.tree = cKDTree(self.uvh[:, :2]) if len(self.uvh) else None

    def __call__(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heights h (M,) and a support flag (M,) bool (cloud points found under the sample).

        Each sample with at least 3 cloud points around it gets the median height of those
        within 4 mm of their highest (the outer layer only: a far side is ignored). All
        samples at once: the neighbours' heights in one array, maxima per sample, the kept
        heights sorted per sample, the median the middle one (odd) or the mean of the middle
        two (even), as ``np.median`` computes it."""
        h = np.full(len(uv), np.nan)
        if self.tree is None:
            return h, np.zeros(len(uv), bool)
        nbs = self.tree.query_ball_point(uv, self.radius)
        lens = np.fromiter(map(len, nbs), dtype=np.intp, count=len(nbs))
        rows = np.flatnonzero(lens >= 3)
        if len(rows):
            m = lens[rows]
            idx = np.fromiter(chain.from_iterable(nbs[i] for i in rows), np.intp, int(m.sum()))
            g = np.repeat(np.arange(len(rows)), m)
            hh = self.uvh[idx, 2]
            top = np.maximum.reduceat(hh, np.cumsum(m) - m)  # NaN if a height is NaN
            keep = hh >= (top - 0.004)[g]
            gk, vk = g[keep], hh[keep]
            vs = vk[np.lexsort((vk, gk))]
            cnt = np.bincount(gk, minlength=len(rows))
            has = cnt > 0  # none kept: a NaN height (np.median of nothing: NaN)
            mid = (np.cumsum(cnt) - cnt + cnt // 2)[has]
            odd = (cnt[has] % 2) == 1
            lower = vs[np.where(odd, mid, mid - 1)]
            h[rows[has]] = np.where(odd, vs[mid], (lower + vs[mid]) / 2.0)
        return h, np.isfinite(h)


def _within(tree: cKDTree, p: np.ndarray, radius: float) -> np.ndarray:
    """(N,) bool: the nearest tree point is within ``radius`` (m) of each point p (N,d), i.e.
    ``tree.query(p)[0] <= radius``; the search is bounded just above the radius (neighbours
    beyond it come back as inf), which gives the same mask faster.
    Points outside the tree's bounding box grown by the radius are not searched for (their
    nearest point is farther)."""
    p = np.asarray(p, dtype=float)
    out = np.zeros(len(p), bool)
    lo, hi = tree.mins - (radius + _SLACK), tree.maxes + (radius + _SLACK)
    idx = np.flatnonzero(np.all((p >= lo) & (p <= hi), axis=1))
    if len(idx):
        d, _ = tree.query(p[idx], distance_upper_bound=radius * (1.0 + 1e-9) + 1e-300)
        out[idx] = d <= radius
    return out


def coverage_path(
    points_B: np.ndarray,
    keepouts_B: list[np.ndarray],
    brush_radius: float,
    spacing: float,
    step: float,
    margin: float,
    cloud_B: np.ndarray,
    outward_B: np.ndarray | None = None,
    support: float = 0.002,
    fill: bool = True,
) -> CoveragePath:
    """Boustrophedon coverage raster of a region (see the module docstring).

    ``points_B`` (N,3) region surface points and ``cloud_B`` the whole fused face cloud, {B}, m;
    ``spacing`` line spacing (m); ``step`` waypoint spacing along a line (m). A brush centre is
    a candidate when its disc (``brush_radius``) reaches a region point, it lies on the face
    cloud (dropped along -h onto cloud points within ``support`` m in (u, v)), and it keeps
    ``brush_radius + margin`` (m) from every keep-out polygon; centres may sit just outside the
    region (a ring around an eye is brushed from its outer side). Consecutive pieces are joined
    in contact when the straight join, dropped onto the cloud, stays clear; otherwise a new
    piece starts (the caller lifts the brush).
    """
    P = np.asarray(points_B, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 10:
        raise ValueError(f"region points: expected (N>=10, 3), got {P.shape}")
    keepouts_B = as_keepouts(keepouts_B)
    fr = region_frame(P, outward_B)
    uvh = fr.to_uvh(P)
    r = brush_radius
    lo = uvh[:, :2].min(axis=0) - r
    hi = uvh[:, :2].max(axis=0) + r
    proj = _CloudProjector(np.asarray(cloud_B, dtype=float), fr, (lo - 0.01, hi + 0.01), support)
    region_tree = cKDTree(uvh[:, :2])
    need = r + margin
    W, pc, dropped = _raster(uvh, lo, hi, spacing, step, r, need, fr, proj, region_tree, keepouts_B)
    if fill:
        W, pc = _fill_gaps(P, W, pc, keepouts_B, cloud_B, r, margin, fr, proj, step, spacing)
    return CoveragePath(W, pc, fr, dropped)


def _raster(uvh, lo, hi, spacing, step, r, need, fr, proj, region_tree, keepouts_B):
    """The boustrophedon lines of :func:`coverage_path`: waypoints (M,3) {B}, their piece
    index (M,) and how many on-surface samples the keep-outs dropped. Consecutive runs are
    joined in contact when the straight join, dropped onto the cloud, stays clear."""
    # Lines cover the region's v extent; the outermost sit half a spacing inside it.
    v_lo, v_hi = uvh[:, 1].min(), uvh[:, 1].max()
    n_lines = max(1, int(np.ceil((v_hi - v_lo) / spacing)))
    dv = (v_hi - v_lo) / n_lines
    v_lines = v_lo + (np.arange(n_lines) + 0.5) * dv
    # Extra lines beyond the region edge catch parts only reachable from outside (rings).
    v_lines = np.concatenate([[v_lines[0] - dv], v_lines, [v_lines[-1] + dv]])
    pts: list[np.ndarray] = []
    pieces: list[int] = []
    piece = -1
    dropped = 0
    prev_end: np.ndarray | None = None
    for j, v in enumerate(v_lines):
        n_u = max(2, int(np.ceil((hi[0] - lo[0]) / step)) + 1)
        u = np.linspace(lo[0], hi[0], n_u)
        if j % 2 == 1:
            u = u[::-1]
        uv = np.column_stack([u, np.full_like(u, v)])
        relevant = _within(region_tree, uv, r * 0.9)
        h, on = proj(uv)
        on &= relevant
        p = fr.to_B(np.column_stack([uv, np.nan_to_num(h)]))
        ok = on & _keepout_clear(p, keepouts_B, need) if keepouts_B else on.copy()
        dropped += int(np.sum(on & ~ok))
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            continue
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        for run in runs:
            seg = p[run]
            joined = False
            if prev_end is not None and np.linalg.norm(seg[0] - prev_end) <= 2.0 * spacing:
                join = _join(prev_end, seg[0], fr, proj, keepouts_B, need, step)
                if join is not None:
                    joined = True
                    if len(join):
                        pts.append(join)
                        pieces.extend([piece] * len(join))
            if not joined:
                piece += 1
            pts.append(seg)
            pieces.extend([piece] * len(seg))
            prev_end = seg[-1]
    W = np.vstack(pts) if pts else np.zeros((0, 3))
    return W, np.asarray(pieces, dtype=int), dropped


def _fill_gaps(P, W, pieces, keepouts, cloud_B, r, margin, fr, proj, step, spacing):
    """Greedy set cover of the cleanable points the raster missed: extra brush centres among
    the allowed ones (on the cloud, clear of the keep-outs), each covering as many missed
    points as possible, visited nearest-first after the raster (joined or as new pieces)."""
    need = r + margin
    A = allowed_centres(cloud_B, keepouts, need)
    if len(A) == 0:
        return W, pieces
    A = A[_within(cKDTree(P), A, r)]
    if len(A) == 0:
        return W, pieces
    Pc = P[cleanable_mask(P, keepouts, cloud_B, r, margin)]
    if len(Pc) == 0:
        return W, pieces
    covered = np.zeros(len(Pc), bool)
    if len(W):
        covered = _within(cKDTree(W), Pc, 0.95 * r)
    extra = [A[k] for k in _greedy_cover(A, Pc, covered, 0.95 * r)]
    if not extra:
        return W, pieces
    # Nearest-first tour from the raster's end.
    E = np.array(extra)
    order = []
    cur = W[-1] if len(W) else E[0]
    left = list(range(len(E)))
    while left:
        j = min(left, key=lambda i: float(np.linalg.norm(E[i] - cur)))
        order.append(j)
        cur = E[j]
        left.remove(j)
    pts = [W] if len(W) else []
    pcs = list(pieces)
    piece = int(pieces.max()) if len(pieces) else -1
    prev = W[-1] if len(W) else None
    for j in order:
        e = E[j]
        joined = False
        if prev is not None and np.linalg.norm(e - prev) <= 2.0 * spacing:
            join = _join(prev, e, fr, proj, keepouts, need, step)
            if join is not None:
                joined = True
                if len(join):
                    pts.append(join)
                    pcs.extend([piece] * len(join))
        if not joined:
            piece += 1
        pts.append(e[None])
        pcs.append(piece)
        prev = e
    return np.vstack(pts), np.asarray(pcs, dtype=int)


def _greedy_cover(A: np.ndarray, Pc: np.ndarray, covered: np.ndarray, radius: float) -> list:
    """Greedy set cover: indices into the candidate centres ``A`` (M,3), each covering the most
    points of ``Pc`` (N,3) not yet ``covered`` (N,) bool (updated in place) within ``radius``
    (m), until 99.5% are covered, a centre would add fewer than 2, or 80 centres are taken.

    Covered points never count again, so only the missed ones are columns of the incidence
    matrix; its pairs come straight from the two trees (the same pairs as a ball query per
    centre). Ties go to the first centre."""
    chosen: list[int] = []
    if np.mean(covered) >= 0.995:
        return chosen
    missed = np.flatnonzero(~covered)
    pairs = cKDTree(A).sparse_distance_matrix(cKDTree(Pc[missed]), radius, output_type="ndarray")
    M = csr_matrix((np.ones(len(pairs)), (pairs["i"], pairs["j"])), shape=(len(A), len(missed)))
    for _ in range(80):
        if np.mean(covered) >= 0.995:
            break
        gain = M @ (~covered[missed]).astype(float)
        k = int(np.argmax(gain))
        if gain[k] < 2:
            break
        chosen.append(k)
        covered[missed[M.indices[M.indptr[k] : M.indptr[k + 1]]]] = True
    return chosen


def _join(a, b, fr: RegionFrame, proj: _CloudProjector, keepouts, need: float, step: float):
    """Intermediate waypoints (J,3) from a to b dropped onto the cloud, or None if the join
    leaves the cloud or comes closer than ``need`` (m) to a keep-out polygon."""
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
    t = np.linspace(0.0, 1.0, n)[1:-1, None]
    if len(t) == 0:
        return np.zeros((0, 3))
    uv = fr.to_uvh(a[None] * (1 - t) + b[None] * t)[:, :2]
    h, on = proj(uv)
    if not np.all(on):
        return None
    q = fr.to_B(np.column_stack([uv, h]))
    if keepouts and not np.all(_keepout_clear(q, keepouts, need)):
        return None
    return q


def cleanable_mask(
    points_B: np.ndarray,
    keepouts_B: list[np.ndarray],
    cloud_B: np.ndarray,
    brush_radius: float,
    margin: float,
) -> np.ndarray:
    """(N,) bool: the region's cleanable area, the points (m, {B}) a brush disc of
    ``brush_radius`` can touch from some allowed centre on the face cloud (a centre that keeps
    ``brush_radius + margin`` from every keep-out polygon), and which are themselves at least
    ``margin`` from the keep-outs. Without keep-outs every point is cleanable."""
    P = np.asarray(points_B, dtype=float)
    if not keepouts_B:
        return np.ones(len(P), bool)
    ko = as_keepouts(keepouts_B)
    key = ("cleanable", float(brush_radius), float(margin), _digest(P, np.asarray(cloud_B)))
    # The region's mask is asked for by the gap fill and again by the metrics.
    return ko.remember(key, lambda: _cleanable(P, ko, cloud_B, brush_radius, margin)).copy()


def _cleanable(P, ko: Keepouts, cloud_B, brush_radius: float, margin: float) -> np.ndarray:
    """:func:`cleanable_mask` computed (no memory)."""
    C, tree = allowed_centres(cloud_B, ko, brush_radius + margin, with_tree=True)
    if len(C) == 0:
        return np.zeros(len(P), bool)
    return _within(tree, P, brush_radius) & _keepout_clear(P, ko, margin)


def allowed_centres(
    cloud_B: np.ndarray,
    keepouts_B: list[np.ndarray],
    need: float,
    voxel: float = 0.002,
    with_tree: bool = False,
) -> np.ndarray | tuple[np.ndarray, cKDTree | None]:
    """Cloud points (voxel-thinned, {B}) where a brush centre keeps ``need`` (m) from every
    keep-out polygon: the brush centres that are allowed at all (and, ``with_tree``, their
    k-d tree). Remembered by a :class:`Keepouts` (the same cloud is asked about once per
    region and again by the metrics)."""
    ko = as_keepouts(keepouts_B)
    P = np.asarray(cloud_B, dtype=float)
    key = ("allowed", float(need), float(voxel), _digest(P))

    def compute():
        C = P[_first_of_each_voxel(np.floor(P / voxel).astype(np.int64))]
        if len(ko):
            C = C[_keepout_clear(C, ko, need)]
        return C, (cKDTree(C) if len(C) else None)

    C, tree = ko.remember(key, compute)
    return (C, tree) if with_tree else C


def _first_of_each_voxel(key: np.ndarray) -> np.ndarray:
    """Ascending indices of the first row of each distinct integer row of ``key`` (N,3): what
    ``np.sort(np.unique(key, axis=0, return_index=True)[1])`` gives (the stable sort there
    keeps first occurrences). The rows are packed into one int64 each when their span allows
    (a 1-D sort instead of a lexicographic one on rows)."""
    if len(key) == 0:
        return np.zeros(0, dtype=np.intp)
    k0 = key.min(axis=0)
    span = [int(a) - int(b) + 1 for a, b in zip(key.max(axis=0), k0, strict=True)]
    if span[0] * span[1] * span[2] >= 2**62:
        _, first = np.unique(key, axis=0, return_index=True)
        return np.sort(first)
    k = key - k0
    flat = (k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2]
    _, first = np.unique(flat, return_index=True)
    return np.sort(first)


def landmark_path(
    landmarks_B: np.ndarray,
    region_points_B: np.ndarray,
    row_spacing: float = 0.012,
    near: float = 0.004,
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
