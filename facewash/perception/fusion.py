"""Voxel accumulation of registered frames into one fused cloud (any fixed frame, metres).

Each voxel keeps the running sums of the points, colours, unit normals and unit view
directions (point -> camera) that fell into it, so the fused point is the mean of all its
observations (averaging the depth noise across frames) and the normal can be oriented
outward (towards the cameras that saw it).
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

__all__ = ["VoxelAccumulator", "estimate_normals", "remove_statistical_outliers"]

_OFF = 1 << 20
_BITS = 21


def _keys(points: np.ndarray, voxel: float) -> np.ndarray:
    ijk = np.floor(points / voxel).astype(np.int64) + _OFF
    if ijk.min(initial=0) < 0 or ijk.max(initial=0) >= (1 << _BITS):
        raise ValueError("VoxelAccumulator: points out of the representable range")
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


class VoxelAccumulator:
    """Accumulates points (N,3) in one frame into voxels of ``voxel`` m.

    Storage grows by doubling (voxel data are appended in arrival order); a sorted copy of
    the keys is kept for lookup, so adding a frame costs one sort of its own keys plus a
    merge of the key index, never a reshuffle of the voxel data.
    """

    _FIELDS = ("sum_p", "sum_c", "sum_n", "sum_cam", "count", "count_n")

    def __init__(self, voxel: float) -> None:
        if voxel <= 0:
            raise ValueError("VoxelAccumulator: voxel must be positive (m)")
        self.voxel = float(voxel)
        self._n = 0
        self._keys = np.zeros(0, np.int64)
        self._sum_p = np.zeros((0, 3))
        self._sum_c = np.zeros((0, 3))
        self._sum_n = np.zeros((0, 3))
        self._sum_cam = np.zeros((0, 3))  # sum of camera positions over the observations
        self._count = np.zeros(0, np.int64)
        self._count_n = np.zeros(0, np.int64)
        self._sorted = np.zeros(0, np.int64)  # keys, sorted
        self._slot = np.zeros(0, np.int64)  # slot of each sorted key

    def __len__(self) -> int:
        return self._n

    # read-only views of the used part
    keys = property(lambda self: self._keys[: self._n])
    sum_p = property(lambda self: self._sum_p[: self._n])
    sum_c = property(lambda self: self._sum_c[: self._n])
    sum_n = property(lambda self: self._sum_n[: self._n])
    sum_cam = property(lambda self: self._sum_cam[: self._n])
    count = property(lambda self: self._count[: self._n])
    count_n = property(lambda self: self._count_n[: self._n])

    def _reserve(self, n: int) -> None:
        cap = len(self._keys)
        if n <= cap:
            return
        new_cap = max(n, 2 * cap, 1024)
        for name in ("_keys",) + tuple("_" + f for f in self._FIELDS):
            a = getattr(self, name)
            b = np.zeros((new_cap,) + a.shape[1:], a.dtype)
            b[: self._n] = a[: self._n]
            setattr(self, name, b)

    def _merge(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Slots of the batch's unique voxel keys (new voxels appended) and the inverse map
        batch -> unique."""
        uk, inv = np.unique(keys, return_inverse=True)
        pos = np.searchsorted(self._sorted, uk)
        found = pos < self._sorted.size
        found[found] = self._sorted[pos[found]] == uk[found]
        slots = np.empty(uk.size, np.int64)
        slots[found] = self._slot[pos[found]]
        new = uk[~found]
        if new.size:
            first = self._n
            self._reserve(first + new.size)
            new_slots = np.arange(first, first + new.size)
            self._keys[first : first + new.size] = new
            self._n += new.size
            slots[~found] = new_slots
            ins = pos[~found]
            self._sorted = np.insert(self._sorted, ins, new)
            self._slot = np.insert(self._slot, ins, new_slots)
        return slots, inv

    @staticmethod
    def _sum(inv: np.ndarray, m: int, values: np.ndarray) -> np.ndarray:
        return np.stack([np.bincount(inv, values[:, j], m) for j in range(values.shape[1])], -1)

    def add(
        self,
        points: np.ndarray,
        colors: np.ndarray | None = None,
        camera_position: np.ndarray | None = None,
        normals: np.ndarray | None = None,
    ) -> None:
        """Add points (N,3) (with colours (N,3) in [0,1], unit normals (N,3)); the
        ``camera_position`` (3,) in the same frame gives the view directions (used to orient
        normals outward)."""
        if len(points) == 0:
            return
        pos, inv = self._merge(_keys(points, self.voxel))
        m = pos.size
        c = np.bincount(inv, minlength=m)
        self._sum_p[pos] += self._sum(inv, m, points)
        if colors is not None:
            self._sum_c[pos] += self._sum(inv, m, colors)
        if camera_position is not None:
            self._sum_cam[pos] += c[:, None] * np.asarray(camera_position, float)[None, :]
        self._count[pos] += c
        if normals is not None:
            self._sum_n[pos] += self._sum(inv, m, normals)
            self._count_n[pos] += c

    def remove(self, keep: np.ndarray) -> None:
        """Keep only the voxels where the boolean mask ``keep`` (len(self),) is True."""
        keep = np.asarray(keep, bool)
        if keep.shape != (self._n,):
            raise ValueError(f"VoxelAccumulator.remove: mask must have {self._n} entries")
        for name in ("_keys",) + tuple("_" + f for f in self._FIELDS):
            setattr(self, name, getattr(self, name)[: self._n][keep].copy())
        self._n = int(keep.sum())
        order = np.argsort(self._keys)
        self._sorted = self._keys[order]
        self._slot = order.astype(np.int64)

    def occupied(self, min_count: int = 1) -> np.ndarray:
        """Boolean mask of the voxels holding at least ``min_count`` points."""
        return self.count >= min_count

    def points(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Mean point (M,3) of each voxel (of ``mask``)."""
        m = self.count >= 1 if mask is None else mask
        return self.sum_p[m] / self.count[m, None]

    def colors(self, mask: np.ndarray | None = None) -> np.ndarray:
        m = self.count >= 1 if mask is None else mask
        return np.clip(self.sum_c[m] / self.count[m, None], 0.0, 1.0)

    def normals(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Mean unit normal (M,3) of each voxel (zero where no normal was added)."""
        m = self.count >= 1 if mask is None else mask
        n = self.sum_n[m]
        return n / (np.linalg.norm(n, axis=1, keepdims=True) + 1e-12)

    def view_dirs(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Mean unit direction (M,3) from the voxel towards the cameras that saw it (zero
        where no camera position was given)."""
        m = self.count >= 1 if mask is None else mask
        v = self.sum_cam[m] - self.sum_p[m]
        v[~(np.abs(self.sum_cam[m]).sum(axis=1) > 0)] = 0.0
        return v / (np.linalg.norm(v, axis=1, keepdims=True) + 1e-12)


def estimate_normals(
    points: np.ndarray, radius: float, toward: np.ndarray, max_nn: int = 30
) -> np.ndarray:
    """Unit normals (N,3) by local PCA (Open3D), flipped to agree with ``toward`` (N,3 or 3,:
    directions pointing outward, e.g. towards the camera)."""
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    n = np.asarray(pc.normals).copy()
    t = np.broadcast_to(np.asarray(toward, float), n.shape)
    flip = np.einsum("ij,ij->i", n, t) < 0
    n[flip] *= -1
    return n


def remove_statistical_outliers(points: np.ndarray, nb: int, std_ratio: float) -> np.ndarray:
    """Boolean mask of the inliers of Open3D statistical outlier removal."""
    if len(points) <= nb:
        return np.ones(len(points), bool)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    _, idx = pc.remove_statistical_outlier(nb_neighbors=nb, std_ratio=std_ratio)
    mask = np.zeros(len(points), bool)
    mask[np.asarray(idx, int)] = True
    return mask


def project_to_local_planes(
    points: np.ndarray, normals: np.ndarray, radius: float, iterations: int = 1
) -> np.ndarray:
    """Move each point (N,3) along its unit normal (N,3) onto the plane through the centroid
    of its neighbours within ``radius`` (m): a one-step moving-least-squares smoothing.

    Voxel means of noisy frames form a shell as thick as the depth noise (points scattered
    along the view ray fall into the voxels in front of and behind the surface); averaging
    over a neighbourhood along the normal removes that scatter, while moving points only
    along the normal keeps the cloud's extent. Bias on a sphere of radius R is about
    radius^2 / (4 R).
    """
    from scipy.sparse import coo_matrix
    from scipy.spatial import cKDTree

    p = np.asarray(points, float).copy()
    n = np.asarray(normals, float)
    N = len(p)
    if N < 4:
        return p
    for _ in range(max(1, iterations)):
        pairs = cKDTree(p).query_pairs(radius, output_type="ndarray")
        i = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(N)])
        j = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(N)])
        A = coo_matrix((np.ones(i.size), (i, j)), shape=(N, N)).tocsr()
        deg = np.asarray(A.sum(axis=1)).ravel()
        c = (A @ p) / deg[:, None]
        p = p - np.einsum("ij,ij->i", p - c, n)[:, None] * n
    return p
