"""Skin surfaces the brush model casts its bristle rays against: triangle meshes in {B}.

Two sources:

* :func:`skin_from_truth`: the digital twin's true head surface (``truth.json`` ``mesh``, an
  OBJ in {H}, closed, counter-clockwise from outside), moved to {B} with ``T_base_head``.
* :func:`skin_from_cloud`: the planner's view of the skin, a mesh of the fused cloud
  (``face.ply``) built as a spherical range map: the cloud is binned by direction (azimuth,
  elevation) seen from a point inside the head (``back`` behind the cloud's centroid against its
  mean outward normal), each cell's vertex at the mean range of its points, neighbouring cells
  joined into triangles unless their ranges jump by more than ``jump`` (a silhouette). Small
  holes (cells without points, a few per cent at 1 mm cells) are filled from their neighbours.
  Why not Poisson: Open3D's screened Poisson gives a similar surface (1.08 vs 1.16 mm RMS to
  the truth on the default capture, the cloud itself being 1.15 mm) but takes ~2 s at depth 7
  where the range map takes < 0.1 s, and planning a whole face takes about that long; a face
  seen from inside the head is single-valued in direction nearly everywhere (nose included).

Rays are cast with Open3D's ``RaycastingScene`` (float32, BVH, all cores); coordinates are
shifted by the mesh centre first so float32 keeps ~10 nm resolution. Units: metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d

__all__ = ["SkinError", "SkinMesh", "skin_from_mesh", "skin_from_truth", "skin_from_cloud"]


class SkinError(ValueError):
    """A skin surface cannot be built (names the file or the field)."""


@dataclass
class SkinMesh:
    """A triangle mesh in {B} (``vertices`` (V,3) m, ``faces`` (F,3), outward = CCW) and its
    ray-casting scene. ``closed``: True for a watertight solid (a ray starting inside meets a
    back face first); ``source`` says where it came from."""

    vertices: np.ndarray
    faces: np.ndarray
    closed: bool
    source: str
    _scene: object = None
    _shift: np.ndarray | None = None

    def __post_init__(self) -> None:
        V = np.asarray(self.vertices, dtype=float)
        F = np.asarray(self.faces, dtype=np.int64)
        if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            raise SkinError(
                f"{self.source}: need vertices (V,3) and faces (F,3), got {V.shape}, {F.shape}"
            )
        if F.min() < 0 or F.max() >= len(V) or not np.all(np.isfinite(V)):
            raise SkinError(f"{self.source}: face indices out of range or non-finite vertices")
        self.vertices, self.faces = V, F
        self._shift = V[np.unique(F)].mean(axis=0)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor((V - self._shift).astype(np.float32)),
            o3d.core.Tensor(F.astype(np.uint32)),
        )
        self._scene = scene

    def cast(self, origins_B: np.ndarray, dirs_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hit of rays (M,3) from ``origins_B`` along unit ``dirs_B`` (M,3), {B}.

        Returns ``t`` (M,) m along the ray (``inf``: no hit) and ``back`` (M,) bool: the hit
        is a back face (the ray started inside the skin)."""
        o = np.asarray(origins_B, dtype=float) - self._shift
        d = np.asarray(dirs_B, dtype=float)
        return self.cast_shifted(np.concatenate([o, d], axis=1).astype(np.float32))

    @property
    def shift(self) -> np.ndarray:
        """(3,) m: the point subtracted from every coordinate before casting (float32)."""
        return self._shift

    def cast_shifted(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`cast` on packed float32 rays (M,6): origin minus :attr:`shift`, unit
        direction (the batched path: no float64 copies)."""
        hit = self._scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays)))
        t = hit["t_hit"].numpy()
        n = hit["primitive_normals"].numpy()
        back = np.isfinite(t) & (np.einsum("ij,ij->i", n, rays[:, 3:]) > 0.0)
        return t.astype(float), back

    def distance(self, p_B: np.ndarray) -> np.ndarray:
        """Unsigned distance (N,) m from points (N,3) in {B} to the mesh."""
        q = (np.asarray(p_B, dtype=float) - self._shift).astype(np.float32)
        return self._scene.compute_distance(o3d.core.Tensor(q)).numpy().astype(float)

    def inside(self, p_B: np.ndarray) -> np.ndarray:
        """(N,) bool: points inside the solid (closed meshes; always False when open)."""
        if not self.closed:
            return np.zeros(len(p_B), bool)
        q = (np.asarray(p_B, dtype=float) - self._shift).astype(np.float32)
        return self._scene.compute_occupancy(o3d.core.Tensor(q)).numpy() > 0.5

    def closest_points(self, p_B: np.ndarray) -> np.ndarray:
        """Closest points (N,3) on the mesh to points ``p_B`` (N,3), {B}."""
        q = (np.asarray(p_B, dtype=float) - self._shift).astype(np.float32)
        out = self._scene.compute_closest_points(o3d.core.Tensor(q))
        return out["points"].numpy().astype(float) + self._shift


def skin_from_mesh(
    vertices: np.ndarray, faces: np.ndarray, closed: bool = True, source: str = "mesh"
) -> SkinMesh:
    """A :class:`SkinMesh` from vertices (V,3) m in {B} and faces (F,3), CCW from outside."""
    return SkinMesh(np.asarray(vertices, float), np.asarray(faces), closed, source)


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    V, F = [], []
    for line in path.read_text().splitlines():
        s = line.split()
        if not s:
            continue
        if s[0] == "v":
            V.append([float(x) for x in s[1:4]])
        elif s[0] == "f":
            idx = [int(t.split("/")[0]) for t in s[1:]]
            idx = [i - 1 if i > 0 else len(V) + i for i in idx]
            F += [[idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1)]
    if not V or not F:
        raise SkinError(f"{path}: no vertices or faces")
    return np.array(V, dtype=float), np.array(F, dtype=np.int64)


def skin_from_truth(capture_dir: str | Path) -> SkinMesh:
    """The true skin of a simulated capture in {B}: ``truth.json`` ``mesh`` (OBJ in {H})
    moved by ``T_base_head``. Raises :class:`facewash.io.capture.CaptureError` (a
    ``ValueError``) naming the file when there is no ground truth."""
    from facewash.io.capture import load_truth

    truth = load_truth(capture_dir)
    V_H, F = _read_obj(truth.mesh_path)
    X = truth.X_BH
    return SkinMesh(V_H @ X[:3, :3].T + X[:3, 3], F, True, str(truth.mesh_path))


def _face_frame(P: np.ndarray, N: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward (mean outward normal), up and side unit axes of a face cloud."""
    f = N.mean(axis=0)
    if not np.linalg.norm(f) > 1e-6:
        raise SkinError("cloud normals: their mean is zero (need outward normals)")
    f /= np.linalg.norm(f)
    C = P - P.mean(axis=0)
    w, U = np.linalg.eigh(C.T @ C)
    axes = U[:, np.argsort(w)[::-1]].T
    u = next((a for a in axes if abs(a @ f) < 0.7), axes[0])
    u = u - (u @ f) * f
    u /= np.linalg.norm(u)
    return f, u, np.cross(u, f)


def _fill_holes(rr: np.ndarray, passes: int) -> np.ndarray:
    """Fill empty cells (NaN) that have >= 3 filled 8-neighbours with their mean."""
    for _ in range(passes):
        pad = np.pad(rr, 1, constant_values=np.nan)
        stack = np.stack(
            [
                pad[1 + i : pad.shape[0] - 1 + i, 1 + j : pad.shape[1] - 1 + j]
                for i in (-1, 0, 1)
                for j in (-1, 0, 1)
                if i or j
            ]
        )
        cnt = np.sum(np.isfinite(stack), axis=0)
        mean = np.nansum(stack, axis=0) / np.maximum(cnt, 1)
        fill = np.isnan(rr) & (cnt >= 3)
        if not np.any(fill):
            break
        rr = np.where(fill, mean, rr)
    return rr


def skin_from_cloud(
    points_B: np.ndarray,
    normals_B: np.ndarray,
    cell: float = 0.001,
    back: float = 0.07,
    jump: float = 0.004,
    fill_passes: int = 3,
) -> SkinMesh:
    """The skin as the planner sees it: a range-map mesh of the fused cloud (m, {B}).

    ``points_B``/``normals_B`` (N,3): the cloud and its outward normals; ``cell`` (m): the
    range-map cell at the cloud's median range; ``back`` (m): how far behind the centroid the
    projection centre lies; ``jump`` (m): the largest range step a triangle may bridge;
    ``fill_passes``: hole-filling passes (each fills cells with >= 3 filled neighbours)."""
    P = np.asarray(points_B, dtype=float)
    N = np.asarray(normals_B, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or N.shape != P.shape or len(P) < 100:
        raise SkinError(f"cloud: need >= 100 points (N,3) with normals, got {P.shape}, {N.shape}")
    f, u, s = _face_frame(P, N)
    c = P.mean(axis=0) - back * f
    v = P - c
    r = np.linalg.norm(v, axis=1)
    az = np.arctan2(v @ s, v @ f)
    el = np.arcsin(np.clip((v @ u) / r, -1.0, 1.0))
    da = cell / float(np.median(r))
    ia = np.floor((az - az.min()) / da).astype(np.int64)
    ie = np.floor((el - el.min()) / da).astype(np.int64)
    na, ne = int(ia.max()) + 1, int(ie.max()) + 1
    k = ia * ne + ie
    cnt = np.bincount(k, minlength=na * ne)
    rr = np.where(cnt > 0, np.bincount(k, r, minlength=na * ne) / np.maximum(cnt, 1), np.nan)
    rr = _fill_holes(rr.reshape(na, ne), fill_passes)
    A, E = np.meshgrid(
        az.min() + (np.arange(na) + 0.5) * da, el.min() + (np.arange(ne) + 0.5) * da, indexing="ij"
    )
    dirs = np.cos(E)[..., None] * (np.sin(A)[..., None] * s + np.cos(A)[..., None] * f)
    dirs = dirs + np.sin(E)[..., None] * u
    V = (c + np.nan_to_num(rr)[..., None] * dirs).reshape(-1, 3)
    idx = np.arange(na * ne).reshape(na, ne)
    a, b, cc, d = (
        idx[:-1, :-1].ravel(),
        idx[1:, :-1].ravel(),
        idx[1:, 1:].ravel(),
        idx[:-1, 1:].ravel(),
    )
    T = np.concatenate([np.stack([a, cc, b], 1), np.stack([a, d, cc], 1)])
    R = rr.ravel()[T]
    ok = np.all(np.isfinite(R), axis=1)
    ok[ok] = (R[ok].max(axis=1) - R[ok].min(axis=1)) < jump
    T = _outward(V, T[ok], c)
    return SkinMesh(V, T, False, f"fused cloud range map ({len(P)} points, {cell * 1e3:.1f} mm)")


def _outward(V: np.ndarray, T: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Faces wound so their normals point away from ``centre`` (the inside of the head)."""
    n = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    flip = np.einsum("ij,ij->i", n, V[T].mean(axis=1) - centre) < 0
    T = T.copy()
    T[flip] = T[flip][:, [0, 2, 1]]
    return T
