"""Rigorous lower bounds on arm-to-head-piece signed distances, to skip Drake pair queries.

The planner's clearance check asks, per joint vector ``q`` (rad), for the smallest Drake signed
distance between the arm's collision geometries (links 1-6, housing, camera: Drake primitives)
and the anchored head pieces (convex hulls or spheres, :mod:`facewash.planning.clearance.checker`),
when it is below a cut-off ``max_distance`` (m). This module finds, with numpy only, which
(arm geometry, head piece) pairs *can* be within the cut-off; every other pair is certified
farther, so only the candidates need an exact Drake query
(``QueryObject.ComputeSignedDistancePairClosestPoints``).

The bounds (all rigorous lower bounds of the signed distance, positive or negative):

* bounding volumes: each arm geometry lies in a capsule (core segment + radius) and within its
  axial extent along the segment's axis; a piece or a cluster of pieces in a sphere;
* separating directions: for any unit ``u``, ``min_{b in P} u.b - max_{a in G} u.a`` (support
  functions; for two convex sets the signed distance is the maximum of this over ``u``). Three
  directions are tried per pair: from the closest point of the geometry's core segment towards
  the piece centre, the piece's normal and the geometry's axis (the last one for clusters too).
  The arm supports are exact (cylinder, capsule, box, sphere, ellipsoid); a piece is bounded by
  the oriented box of its hull vertices (PCA axes), grown by its inflation radius (sphere
  pieces), a cluster by the box around its pieces' boxes.

The pairs are culled hierarchically (the head's bounding sphere, clusters of pieces, their
sub-clusters, pieces) before the per-pair directions, so the cost follows the number of nearby
pairs. The straightforward version of the same bounds lives with the tests
(``tests/clearance_reference.py``): they check this one's candidates and bounds against it.

Joint chain poses come from the Drake plant's own joint frames (see
``facewash.planning.clearance.checker``, which builds the chain and checks this numpy FK against
Drake). Frames: world {W} = base {B}; poses 4x4; lengths m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "SHAPE_KINDS",
    "JointChain",
    "ArmShapes",
    "HeadPieces",
    "chain_poses",
    "geometry_poses",
    "candidate_pairs",
]

# Arm shape kinds: ``half`` holds (r, r, h) for cylinders/capsules (axis z, half length h),
# the half extents for boxes, (r, r, r) for spheres and the semi-axes for ellipsoids.
SHAPE_KINDS: tuple[str, ...] = ("sphere", "cylinder", "capsule", "box", "ellipsoid")
_SPHERE, _CYL, _CAPS, _BOX, _ELL = range(5)


@dataclass(frozen=True)
class JointChain:
    """A serial chain of revolute joints (the arm): ``X_WP0`` (4,4) the first joint's parent
    body in {W}; per joint i: ``X_PJ[i]`` (4,4) the joint frame on the parent body, ``axis[i]``
    (3,) the unit axis in the joint frame, ``X_JC[i]`` (4,4) the child body in the joint frame
    (the inverse of the joint frame on the child). The child of joint i is the parent of i + 1.
    """

    X_WP0: np.ndarray
    X_PJ: np.ndarray
    axis: np.ndarray
    X_JC: np.ndarray

    def __post_init__(self) -> None:
        # Body i in its parent: X_PJ (I + sin q K + (1 - cos q) K^2) X_JC (Rodrigues), i.e.
        # A + sin q B + (1 - cos q) C with constant (n,4,4) A, B, C.
        a = np.asarray(self.axis, dtype=float)
        n = len(a)
        K = np.zeros((n, 4, 4))
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
        K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = a[:, 2], -a[:, 1], a[:, 0]
        object.__setattr__(
            self, "_abc", tuple(self.X_PJ @ M @ self.X_JC for M in (np.eye(4), K, K @ K))
        )


@dataclass(frozen=True)
class ArmShapes:
    """G arm collision geometries: ``link[g]`` (0..5) the chain body that carries g (link_1 =
    0), ``X_LG[g]`` (4,4) the geometry in that body's frame, ``kind[g]`` an index into
    :data:`SHAPE_KINDS`, ``half[g]`` (3,) its dimensions (see there), ``radius[g]`` a bounding
    sphere radius about the geometry origin; the geometry lies inside the capsule of radius
    ``cap_radius[g]`` around its core segment, ``seg[g]`` the segment's half length along its
    axis ``axis_index[g]`` (0 for spheres/ellipsoids), and reaches ``axial[g]`` along that axis
    from its origin."""

    link: np.ndarray
    X_LG: np.ndarray
    kind: np.ndarray
    half: np.ndarray
    radius: np.ndarray
    seg: np.ndarray
    axis_index: np.ndarray
    cap_radius: np.ndarray
    axial: np.ndarray

    def __post_init__(self) -> None:
        # For _geometry_frames: per body, the origins (homogeneous points) then the core axes
        # (directions) of its geometries as columns, padded to the widest body; and where each
        # geometry's two columns are.
        n = int(self.link.max()) + 1 if len(self.link) else 0
        col = np.zeros(len(self.link), dtype=int)
        for b in range(n):
            on = np.flatnonzero(self.link == b)
            col[on] = np.arange(len(on))
        W = int(col.max()) + 1 if len(col) else 1
        H = np.zeros((n, 4, 2 * W))
        for g, (b, j) in enumerate(zip(self.link.tolist(), col.tolist(), strict=True)):
            H[b, :, j] = self.X_LG[g, :, 3]
            H[b, :3, W + j] = self.X_LG[g, :3, self.axis_index[g]]
        object.__setattr__(self, "_frames", (H, col, col + W))
        # For _axis_support: alpha |u.axis| + beta sqrt(1 - (u.axis)^2) + gamma is a
        # cylinder's (h, r, 0), a capsule's (h, 0, r) or a sphere's (0, 0, r) support along u;
        # boxes and ellipsoids (``other``) need the full rotation.
        e, kd = self.half, self.kind
        cyl, caps, sph = kd == _CYL, kd == _CAPS, kd == _SPHERE
        alpha = np.where(cyl | caps, e[:, 2], 0.0)
        beta = np.where(cyl, e[:, 0], 0.0)
        gamma = np.where(caps | sph, e[:, 0], 0.0)
        object.__setattr__(self, "_support", (alpha, beta, gamma, (kd == _BOX) | (kd == _ELL)))

    @staticmethod
    def from_shapes(links: list[int], X_LG: list[np.ndarray], shapes: list[tuple]) -> ArmShapes:
        """From per-geometry ``(kind, dims)``: ``("cylinder"|"capsule", r, length)``,
        ``("box", sx, sy, sz)``, ``("sphere", r)``, ``("ellipsoid", a, b, c)`` (m)."""
        kind, half, radius, seg, ax, cap = [], [], [], [], [], []
        for s in shapes:
            k = SHAPE_KINDS.index(s[0])
            if k in (_CYL, _CAPS):
                r, h = float(s[1]), 0.5 * float(s[2])
                half.append((r, r, h))
                radius.append(np.hypot(r, h) if k == _CYL else r + h)
                seg.append(h)
                ax.append(2)
                cap.append(r)
            elif k == _BOX:
                e = 0.5 * np.array(s[1:4], dtype=float)
                half.append(tuple(e))
                radius.append(float(np.linalg.norm(e)))
                seg.append(float(e.max()))
                ax.append(int(np.argmax(e)))
                cap.append(float(np.hypot(*np.delete(e, np.argmax(e)))))
            elif k == _SPHERE:
                r = float(s[1])
                half.append((r, r, r))
                radius.append(r)
                seg.append(0.0)
                ax.append(2)
                cap.append(r)
            else:
                e = np.array(s[1:4], dtype=float)
                half.append(tuple(e))
                radius.append(float(e.max()))
                seg.append(0.0)
                ax.append(2)
                cap.append(float(e.max()))
            kind.append(k)
        return ArmShapes(
            link=np.asarray(links, dtype=int),
            X_LG=np.asarray(X_LG, dtype=float).reshape(-1, 4, 4),
            kind=np.asarray(kind, dtype=int),
            half=np.asarray(half, dtype=float).reshape(-1, 3),
            radius=np.asarray(radius, dtype=float),
            seg=np.asarray(seg, dtype=float),
            axis_index=np.asarray(ax, dtype=int),
            cap_radius=np.asarray(cap, dtype=float),
            axial=np.array([_axial_extent(k, e) for k, e in zip(kind, half, strict=True)]),
        )


@dataclass(frozen=True)
class HeadPieces:
    """P anchored head pieces in {W}, each bounded by an oriented box inflated by a radius:
    ``centres`` (P,3) box centres, ``axes`` (P,3,3) box axes (columns, unit), ``half`` (P,3)
    half extents, ``inflate`` (P,) radius around the box (a sphere piece: a point box and its
    radius), ``radius`` (P,) bounding sphere radii about the centres, ``normals`` (P,3) the
    direction to try as a separating axis (either sign; the thinnest box axis). Pieces are
    grouped into clusters (bounding spheres ``cluster_centres`` (K,3), ``cluster_radius`` (K,);
    members ``members[ptr[k]:ptr[k + 1]]``) and the whole head bounded by one sphere. Each
    cluster splits into sub-clusters (cells of half its edge; ``sub_*`` as ``cluster_*``; the
    sub-clusters of cluster k are ``cluster_sub_ptr[k] .. cluster_sub_ptr[k + 1] - 1``, the
    members of sub-cluster j ``members[sub_ptr[j]:sub_ptr[j + 1]]``)."""

    centres: np.ndarray
    axes: np.ndarray
    half: np.ndarray
    inflate: np.ndarray
    radius: np.ndarray
    normals: np.ndarray
    cluster_centres: np.ndarray
    cluster_radius: np.ndarray
    cluster_box: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    members: np.ndarray
    ptr: np.ndarray
    head_centre: np.ndarray
    head_radius: float
    sub_centres: np.ndarray | None = None
    sub_radius: np.ndarray | None = None
    sub_box: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    sub_ptr: np.ndarray | None = None
    cluster_sub_ptr: np.ndarray | None = None

    @staticmethod
    def build(
        vertices: list[np.ndarray], inflate: np.ndarray, cluster_size: float = 0.04
    ) -> HeadPieces:
        """From each piece's vertices (M_i,3) in {W} (the piece is their convex hull, grown by
        ``inflate[i]`` m); clusters are cubic cells of edge ``cluster_size`` m."""
        P = len(vertices)
        if P == 0:
            raise ValueError("HeadPieces.build: no pieces")
        infl = np.asarray(inflate, dtype=float).reshape(P)
        V = [np.asarray(v, dtype=float).reshape(-1, 3) for v in vertices]
        n = np.fromiter(map(len, V), np.int64, P)
        cen, axes, half = _segment_boxes(np.concatenate(V), np.r_[0, np.cumsum(n)[:-1]], n >= 4)
        rad = np.linalg.norm(half, axis=1) + infl
        normals = axes[:, :, 0]  # eigh: ascending variance, the thinnest axis first
        key = np.floor(cen / cluster_size).astype(np.int64)
        _, lab = np.unique(key, axis=0, return_inverse=True)
        lab = lab.reshape(-1)
        # Sub-clusters: cells of half the edge (each inside one cluster cell).
        sub_key = np.floor(cen / (0.5 * cluster_size)).astype(np.int64)
        _, sub = np.unique(sub_key, axis=0, return_inverse=True)
        sub = sub.reshape(-1)
        members = np.lexsort((sub, lab))  # by cluster, then sub-cell
        counts = np.bincount(lab)
        ptr = np.r_[0, np.cumsum(counts)]
        ls, ss = lab[members], sub[members]
        starts = np.flatnonzero(np.r_[True, (ls[1:] != ls[:-1]) | (ss[1:] != ss[:-1])])
        sub_ptr = np.r_[starts, P]
        cluster_sub_ptr = np.searchsorted(starts, ptr)
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T  # (8,3)
        corners = cen[members, None] + np.einsum(
            "mij,cj->mci", axes[members] * half[members, None], signs
        )  # (P,8,3): each piece's box corners, in member order
        corners = corners.reshape(-1, 3)

        def groups(slots: np.ndarray):
            """Bounding spheres, oriented boxes of the groups members[slots[i] : slots[i + 1]]."""
            st = slots[:-1]
            cm, rm = cen[members], rad[members]
            lo = np.minimum.reduceat(cm - rm[:, None], st, axis=0)
            hi = np.maximum.reduceat(cm + rm[:, None], st, axis=0)
            cc = 0.5 * (lo + hi)
            size = np.diff(slots)
            owner = np.repeat(np.arange(len(st)), size)
            cr = np.maximum.reduceat(np.linalg.norm(cm - cc[owner], axis=1) + rm, st)
            bc, ba, bh = _segment_boxes(corners, 8 * st, np.ones(len(st), dtype=bool))
            bi = np.maximum.reduceat(infl[members], st)
            return cc, cr, (bc, ba, bh, bi)

        cc, cr, cbox = groups(ptr)
        sc, sr, sbox = groups(sub_ptr)
        hc = cc.mean(axis=0)
        hr = float(np.max(np.linalg.norm(cc - hc, axis=1) + cr))
        return HeadPieces(
            cen,
            axes,
            half,
            infl,
            rad,
            normals,
            cc,
            cr,
            cbox,
            members,
            ptr,
            hc,
            hr,
            sc,
            sr,
            sbox,
            sub_ptr,
            cluster_sub_ptr,
        )


def _segment_boxes(
    X: np.ndarray, starts: np.ndarray, pca: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Oriented bounding boxes of point groups ``X[starts[i]:starts[i + 1]]`` (the last to the
    end; none empty): centres (K,3), axes (K,3,3) (columns: the covariance's eigenvectors,
    ascending variance, where ``pca[i]``; else the identity) and half extents (K,3). All groups
    in one pass (segment sums, one stacked ``eigh``); the box holds every point of its group
    whatever rounding the axes carry (the extents are the points' own projections)."""
    K = len(starts)
    n = np.diff(np.r_[starts, len(X)])
    owner = np.repeat(np.arange(K), n)
    m = np.add.reduceat(X, starts, axis=0) / n[:, None]
    D = X - m[owner]
    cov = np.add.reduceat(D[:, :, None] * D[:, None, :], starts, axis=0)
    A = np.broadcast_to(np.eye(3), (K, 3, 3)).copy()
    if pca.any():
        A[pca] = np.linalg.eigh(cov[pca] / (n[pca] - 1)[:, None, None])[1]
    t = np.einsum("ni,nij->nj", D, A[owner])  # coordinates along the box axes
    lo = np.minimum.reduceat(t, starts, axis=0)
    hi = np.maximum.reduceat(t, starts, axis=0)
    return m + np.einsum("kij,kj->ki", A, 0.5 * (lo + hi)), A, 0.5 * (hi - lo)


def _axial_extent(kind: int, half: tuple) -> float:
    """Support (m) of a shape along its core axis, from its centre."""
    if kind == _CAPS:
        return float(half[0] + half[2])
    if kind == _BOX:
        return float(max(half))
    return float(half[2])  # cylinder: half length; sphere: r; ellipsoid: c (axis z)


def chain_poses(chain: JointChain, Q: np.ndarray) -> np.ndarray:
    """Poses X_WL (N,n,4,4) of the n chain bodies (child of joint i) for joint rows ``Q`` (N,n)
    rad (Rodrigues' formula about each joint axis; all joints at once, then the chain)."""
    Q = np.asarray(Q, dtype=float)
    N, n = Q.shape
    A, B, C = chain._abc
    M = A + np.sin(Q)[..., None, None] * B + (1.0 - np.cos(Q))[..., None, None] * C
    out = np.empty((N, n, 4, 4))
    X = np.broadcast_to(chain.X_WP0, (N, 4, 4))
    for i in range(n):
        X = X @ M[:, i]
        out[:, i] = X
    return out


def geometry_poses(
    chain: JointChain, shapes: ArmShapes, Q: np.ndarray, X_WL: np.ndarray | None = None
) -> np.ndarray:
    """Poses X_WG (N,G,4,4) of the arm geometries for joint rows ``Q`` (N,n) rad (from the
    chain bodies' poses ``X_WL`` (N,n,4,4) of :func:`chain_poses` when the caller has them)."""
    if X_WL is None:
        X_WL = chain_poses(chain, Q)
    return X_WL[:, shapes.link] @ shapes.X_LG[None]


def _geometry_frames(X_WL: np.ndarray, shapes: ArmShapes) -> tuple[np.ndarray, np.ndarray]:
    """Origins and core-axis directions of the arm geometries in {W}, each (3, N, G), from the
    body poses ``X_WL`` (N,n,4,4) (one (N,n,4,4) @ (n,4,2W) product)."""
    H, c_col, a_col = shapes._frames
    Y = X_WL[:, : len(H)] @ H  # (N,n,4,2W)
    c = Y[:, shapes.link, :3, c_col]  # (G,N,3): the advanced indices go first
    ax = Y[:, shapes.link, :3, a_col]
    return np.ascontiguousarray(c.transpose(2, 1, 0)), np.ascontiguousarray(ax.transpose(2, 1, 0))


def _axis_support(shapes: ArmShapes, g: np.ndarray, vz: np.ndarray, R, u) -> np.ndarray:
    """``max_{a in G} u.(a - origin)`` (M,) of geometries ``g`` along unit ``u``: for the
    cylinders/capsules/spheres from ``vz = u.axis`` alone; for boxes/ellipsoids from the full
    rotation ``R(idx)`` (callable: (m,3,3) world rotations of the pairs ``idx``) and ``u``
    (callable: (m,3) directions of the pairs ``idx``)."""
    alpha, beta, gamma, other = shapes._support
    out = alpha[g] * np.abs(vz) + beta[g] * np.sqrt(np.maximum(0.0, 1.0 - vz * vz)) + gamma[g]
    other = np.flatnonzero(other[g])
    if len(other):
        go = g[other]
        v = np.einsum("mji,mj->mi", R(other), u(other))  # u in the geometry frame
        eo = shapes.half[go]
        box = np.sum(eo * np.abs(v), axis=1)
        ell = np.sqrt(np.sum((eo * v) ** 2, axis=1))
        out[other] = np.where(shapes.kind[go] == _BOX, box, ell)
    return out


def _expand_ptr(sel: np.ndarray, k: np.ndarray, ptr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(selection index, slot) for every slot ``ptr[k] .. ptr[k + 1] - 1`` of each ``k``."""
    counts = ptr[k + 1] - ptr[k]
    total = int(counts.sum())
    first = np.repeat(ptr[k] - (np.cumsum(counts) - counts), counts)
    return np.repeat(sel, counts), first + np.arange(total)


def _box_level(si, k, centres, radius, box, bounds, dirs=True) -> tuple[np.ndarray, np.ndarray]:
    """The (selection index ``si``, group ``k``) pairs that a group of pieces (bounding sphere
    ``centres[k]``, ``radius[k]``; oriented box ``box`` = (centres, axes, half extents,
    inflation)) may have within the cut-off: the capsule-sphere gap, the box along the core
    axis, then along (closest core point -> box centre) and along the box's thinnest axis."""
    c, ax, gs, sel, X_WL, shapes, cut = bounds
    G = len(shapes.kind)
    g = gs[si]
    a0, a1, a2 = c[0, si], c[1, si], c[2, si]
    x0, x1, x2 = ax[0, si], ax[1, si], ax[2, si]
    hg, rg, eg = shapes.seg[g], shapes.cap_radius[g], shapes.axial[g]
    bc, ba, bh, bi = box
    q0, q1, q2 = bc[k, 0] - a0, bc[k, 1] - a1, bc[k, 2] - a2
    ext = bh[k, 0] * np.abs(x0 * ba[k, 0, 0] + x1 * ba[k, 1, 0] + x2 * ba[k, 2, 0])
    ext += bh[k, 1] * np.abs(x0 * ba[k, 0, 1] + x1 * ba[k, 1, 1] + x2 * ba[k, 2, 1])
    ext += bh[k, 2] * np.abs(x0 * ba[k, 0, 2] + x1 * ba[k, 1, 2] + x2 * ba[k, 2, 2])
    d = np.abs(q0 * x0 + q1 * x1 + q2 * x2) - ext - bi[k] - eg
    q0, q1, q2 = centres[k, 0] - a0, centres[k, 1] - a1, centres[k, 2] - a2
    along = q0 * x0 + q1 * x1 + q2 * x2
    t = np.clip(along, -hg, hg)
    q0, q1, q2 = q0 - t * x0, q1 - t * x1, q2 - t * x2
    sph = np.maximum(np.sqrt(q0 * q0 + q1 * q1 + q2 * q2) - rg, np.abs(along) - eg)
    d = np.maximum(d, sph - radius[k])
    keep = np.flatnonzero(d < cut)
    si, k = si[keep], k[keep]
    if len(si) == 0 or not dirs:
        return si, k
    a0, a1, a2, x0, x1, x2, hg, g = (v[keep] for v in (a0, a1, a2, x0, x1, x2, hg, g))
    kb, kA, kh, ki = bc[k], ba[k], bh[k], bi[k]
    q0, q1, q2 = kb[:, 0] - a0, kb[:, 1] - a1, kb[:, 2] - a2
    t = np.clip(q0 * x0 + q1 * x1 + q2 * x2, -hg, hg)
    w0, w1, w2 = q0 - t * x0, q1 - t * x1, q2 - t * x2
    wn = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    ok = wn > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, wn, 1.0), 0.0)
    u0, u1, u2 = w0 * inv, w1 * inv, w2 * inv

    def R_k(idx):
        gi = g[idx]
        return X_WL[sel[si[idx]] // G, shapes.link[gi], :3, :3] @ shapes.X_LG[gi, :3, :3]

    sup = np.abs(u0 * kA[:, 0, 0] + u1 * kA[:, 1, 0] + u2 * kA[:, 2, 0]) * kh[:, 0]
    sup += np.abs(u0 * kA[:, 0, 1] + u1 * kA[:, 1, 1] + u2 * kA[:, 2, 1]) * kh[:, 1]
    sup += np.abs(u0 * kA[:, 0, 2] + u1 * kA[:, 1, 2] + u2 * kA[:, 2, 2]) * kh[:, 2]
    vz = u0 * x0 + u1 * x1 + u2 * x2
    arm = _axis_support(shapes, g, vz, R_k, lambda i: np.stack([u0[i], u1[i], u2[i]], axis=1))
    d = np.where(ok, (u0 * q0 + u1 * q1 + u2 * q2) - sup - ki - arm, -np.inf)
    n0, n1, n2 = kA[:, 0, 0], kA[:, 1, 0], kA[:, 2, 0]
    vz = n0 * x0 + n1 * x1 + n2 * x2
    arm = _axis_support(shapes, g, vz, R_k, lambda i: np.stack([n0[i], n1[i], n2[i]], axis=1))
    d = np.maximum(d, np.abs(n0 * q0 + n1 * q1 + n2 * q2) - kh[:, 0] - ki - arm)
    keep = np.flatnonzero(d < cut)
    return si[keep], k[keep]


def candidate_pairs(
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

    Every bound of the straightforward reference (``tests/clearance_reference.py``; so its
    candidates' bounds up to rounding, and no candidate it rules out), computed cheaper:
    components as contiguous (M,) arrays (no einsum on small axes); the arm's rotations only
    for boxes/ellipsoids (a cylinder's or capsule's support along ``u`` needs only
    ``u . axis``); the cluster sphere test as one matrix product; closed forms along the piece
    normal and the arm axis. One more level prunes before the pieces are expanded:
    sub-clusters (cells of half the cluster edge), each bounded by its sphere, its box along
    the core axis, along (closest core point -> box centre) and along its thinnest axis. So it
    may certify more pairs than the reference, never fewer."""
    Q = np.asarray(Q, dtype=float)
    empty = (np.zeros(0, int), np.zeros(0, int), np.zeros(0, int), np.zeros(0))
    if len(Q) == 0:
        return empty
    cut = float(max_distance) + float(tol)
    X_WL = chain_poses(chain, Q) if X_WL is None else X_WL
    # 1. each geometry's capsule vs the head's bounding sphere
    sel, c, ax = _head_level(X_WL, shapes, pieces, cut)
    if len(sel) == 0:
        return empty
    gs = sel % len(shapes.kind)
    bounds = (c, ax, gs, sel, X_WL, shapes, cut)
    # 2. ... vs the clusters (spheres, boxes), then their sub-clusters
    si, k = _cluster_spheres(c, gs, shapes, pieces, cut)
    if len(si):
        si, k = _box_level(
            si, k, pieces.cluster_centres, pieces.cluster_radius, pieces.cluster_box, bounds, False
        )
    if len(si) == 0:
        return empty
    si, k = _expand_ptr(si, k, pieces.cluster_sub_ptr)
    si, k = _box_level(si, k, pieces.sub_centres, pieces.sub_radius, pieces.sub_box, bounds)
    if len(si) == 0:
        return empty
    # 3. ... vs the member pieces' spheres and flat cylinders along the geometry's axis
    pairs = _piece_level(si, k, bounds, pieces)
    if pairs is None:
        return empty
    # 4. separating directions: closest core point -> piece centre, piece normal, core axis
    rows, g, p, lb = _piece_directions(pairs, bounds, pieces)
    order = np.lexsort((lb, rows))
    return rows[order], g[order], p[order], lb[order]


def _head_level(X_WL: np.ndarray, shapes: ArmShapes, pieces: HeadPieces, cut: float):
    """Step 1: the (row x geometry) slots ``sel`` whose capsule (core segment, radius; axial
    extent) may come within ``cut`` of the head sphere, with their origins and axes (3,S)."""
    c3, ax3 = _geometry_frames(X_WL, shapes)
    h, r, e = shapes.seg, shapes.cap_radius, shapes.axial
    dx, dy, dz = (pieces.head_centre[i] - c3[i] for i in range(3))
    along = dx * ax3[0] + dy * ax3[1] + dz * ax3[2]
    t = np.clip(along, -h, h)
    wx, wy, wz = dx - t * ax3[0], dy - t * ax3[1], dz - t * ax3[2]
    seg = np.sqrt(wx * wx + wy * wy + wz * wz) - r
    d = np.maximum(seg, np.abs(along) - e) - pieces.head_radius
    sel = np.flatnonzero((d < cut).reshape(-1))
    return sel, c3.reshape(3, -1)[:, sel], ax3.reshape(3, -1)[:, sel]


def _cluster_spheres(c, gs, shapes: ArmShapes, pieces: HeadPieces, cut: float):
    """Step 2a: (slot index, cluster) pairs whose geometry sphere may reach the cluster sphere
    (per geometry: |c - C|^2 < reach^2 as one matrix product)."""
    C = pieces.cluster_centres
    K = len(C)
    Bk = np.vstack([-2.0 * C.T, np.ones((1, K))])  # (4,K)
    CC = np.sum(C * C, axis=1)
    reach = shapes.radius[:, None] + pieces.cluster_radius[None] + cut
    thr = reach * reach + 1e-9 - CC[None]  # (G,K)
    si_l, k_l = [], []
    if len(gs) * K <= 1 << 15:  # small: one product, the thresholds gathered per row
        A = np.vstack([c, np.sum(c * c, axis=0)[None]])  # (4,S)
        i, k = np.nonzero((A.T @ Bk) < thr[gs])
        si_l.append(i)
        k_l.append(k)
    else:  # large: one product per geometry (no (S,K) threshold array)
        for gg in np.unique(gs).tolist():
            idx = np.flatnonzero(gs == gg)
            cg = c[:, idx]
            A = np.vstack([cg, np.sum(cg * cg, axis=0)[None]])  # (4,S_g)
            i, k = np.nonzero((A.T @ Bk) < thr[gg][None])
            si_l.append(idx[i])
            k_l.append(k)
    return np.concatenate(si_l), np.concatenate(k_l)


def _piece_level(si, k, bounds, pieces: HeadPieces):
    """Step 3: the (slot, piece) pairs of the sub-clusters ``k`` whose piece sphere, or the
    piece's box inside a flat cylinder (axis its normal, radius its in-plane half diagonal)
    along the geometry's axis, may come within the cut-off; None when none does. Returns the
    per-pair arrays step 4 needs."""
    c, ax, gs, _, _, shapes, cut = bounds
    s, j = _expand_ptr(si, k, pieces.sub_ptr)
    p = pieces.members[j]
    g = gs[s]
    a0, a1, a2 = c[0, s], c[1, s], c[2, s]
    x0, x1, x2 = ax[0, s], ax[1, s], ax[2, s]
    hg, rg, eg = shapes.seg[g], shapes.cap_radius[g], shapes.axial[g]
    cen, nrm, hp, inf = pieces.centres, pieces.normals, pieces.half, pieces.inflate
    q0, q1, q2 = cen[p, 0] - a0, cen[p, 1] - a1, cen[p, 2] - a2
    along = q0 * x0 + q1 * x1 + q2 * x2
    cn = nrm[p, 0] * x0 + nrm[p, 1] * x1 + nrm[p, 2] * x2  # signed: n . axis
    acn = np.abs(cn)
    diag = np.hypot(hp[p, 1], hp[p, 2])
    lb = np.abs(along) - eg - (hp[p, 0] * acn + diag * np.sqrt(np.maximum(0.0, 1.0 - acn * acn)))
    lb -= inf[p]
    t = np.clip(along, -hg, hg)
    w0, w1, w2 = q0 - t * x0, q1 - t * x1, q2 - t * x2
    wn = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    lb = np.maximum(lb, wn - rg - pieces.radius[p])
    keep = np.flatnonzero(lb < cut)
    if len(keep) == 0:
        return None
    names = (s, p, g, lb, q0, q1, q2, w0, w1, w2, wn, x0, x1, x2, cn, along)
    return tuple(v[keep] for v in names)


def _piece_directions(pairs, bounds, pieces: HeadPieces):
    """Step 4: each pair's bound along three separating directions (exact arm support, the
    piece's box support): the closest core-segment point -> piece centre (w/|w|), the piece
    normal, the core axis; returns (rows, g, p, lower bound) of the pairs still within the
    cut-off."""
    s, p, g, lb, q0, q1, q2, w0, w1, w2, wn, x0, x1, x2, cn, along = pairs
    _, _, _, sel, X_WL, shapes, cut = bounds
    G = len(shapes.kind)
    A = pieces.axes[p]  # (M,3,3) columns: normal, second, third box axis
    hp, inf = pieces.half[p], pieces.inflate[p]

    def R_of(idx):
        rows = sel[s[idx]] // G
        gi = g[idx]
        return X_WL[rows, shapes.link[gi], :3, :3] @ shapes.X_LG[gi, :3, :3]

    ok = wn > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, wn, 1.0), 0.0)
    u0, u1, u2 = w0 * inv, w1 * inv, w2 * inv
    sup = np.abs(u0 * A[:, 0, 0] + u1 * A[:, 1, 0] + u2 * A[:, 2, 0]) * hp[:, 0]
    sup += np.abs(u0 * A[:, 0, 1] + u1 * A[:, 1, 1] + u2 * A[:, 2, 1]) * hp[:, 1]
    sup += np.abs(u0 * A[:, 0, 2] + u1 * A[:, 1, 2] + u2 * A[:, 2, 2]) * hp[:, 2]
    vz = u0 * x0 + u1 * x1 + u2 * x2
    arm = _axis_support(shapes, g, vz, R_of, lambda i: np.stack([u0[i], u1[i], u2[i]], axis=1))
    b = (u0 * q0 + u1 * q1 + u2 * q2) - sup - inf - arm
    lb = np.where(ok, np.maximum(lb, b), lb)
    # along +-n: |n.d| - half_0 - inflate - arm support along n
    n0, n1, n2 = A[:, 0, 0], A[:, 1, 0], A[:, 2, 0]
    arm = _axis_support(shapes, g, cn, R_of, lambda i: np.stack([n0[i], n1[i], n2[i]], axis=1))
    b = np.abs(n0 * q0 + n1 * q1 + n2 * q2) - hp[:, 0] - inf - arm
    lb = np.maximum(lb, b)
    # along +-axis: |along| - axial extent - the piece box's support along the axis
    sup = np.abs(cn) * hp[:, 0]
    sup += np.abs(x0 * A[:, 0, 1] + x1 * A[:, 1, 1] + x2 * A[:, 2, 1]) * hp[:, 1]
    sup += np.abs(x0 * A[:, 0, 2] + x1 * A[:, 1, 2] + x2 * A[:, 2, 2]) * hp[:, 2]
    b = np.abs(along) - shapes.axial[g] - sup - inf
    lb = np.maximum(lb, b)
    keep = lb < cut
    return sel[s[keep]] // G, g[keep], p[keep], lb[keep]
