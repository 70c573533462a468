"""The head as seen by planning: many small convex pieces of the fused cloud, in a Drake cell.

Why not one mesh: Drake answers distance queries against a ``Mesh``/``Convex`` with its convex
hull, and the hull of a face bridges its concavities (nose tip to cheek, the eye sockets), which
reports false housing collisions when brushing next to the nose. Two representations of the
fused cloud in {B}:

* ``"patches"`` (default): the cloud is cut into cubic cells of edge ``voxel`` (m, 12 mm by
  default); each cell's points, plus those within ``overlap`` of the cell (so neighbouring pieces
  overlap and leave no gap), thickened by +-``thickness`` / 2 along the cell's PCA normal,
  become one anchored Drake ``Convex`` (their hull). A piece bulges outward from the surface by
  at most its sag over 12 mm plus ``thickness`` / 2 (sub-millimetre on cheeks and forehead, a
  few mm at the nose tip), so link clearances are lower bounds of the true ones, conservative
  by about that much, and concavities between pieces stay open.
* ``"spheres"``: a ``Sphere`` of ``radius`` at every voxel centroid; with
  ``radius >= voxel / sqrt(2)`` the union covers the sampled surface, clearances are
  conservative by at most ``radius``. Slower to build (one geometry per 5 mm voxel).

Holes in the cloud larger than the piece overlap are not filled (the cloud must cover the face).

The arm, device and camera come from :func:`facewash.models.cell.add_cell`; the cell's own head
geometry (an ellipsoid stand-in, parked far below the base) is filtered out of every query, so
only link/housing/camera-vs-sphere pairs are computed; the brush is excluded (it may touch).
Joint vectors ``q`` in rad, poses 4x4 in {B}.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import (
    CollisionFilterDeclaration,
    Convex,
    GeometryInstance,
    GeometrySet,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder
from scipy.spatial import ConvexHull, QhullError, cKDTree

from facewash.models.cell import CLEARANCE_ROLES, add_cell
from facewash.models.cell_config import CellConfig
from facewash.robot.tool import ToolConfig
from facewash.robot.transforms import make_pose

__all__ = ["voxel_centres", "HeadSphereChecker", "HeadCloudChecker"]

_PARKED_HEAD = make_pose(p=[0.0, 0.0, -20.0])  # the cell's stand-in head, out of the way


def voxel_centres(points_B: np.ndarray, voxel: float) -> np.ndarray:
    """Centroids (M,3) of the points (N,3) falling into each cubic voxel of edge ``voxel`` m."""
    P = np.asarray(points_B, dtype=float)
    P = P[np.all(np.isfinite(P), axis=1)]
    key = np.floor(P / voxel).astype(np.int64)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    out = np.zeros((len(counts), 3))
    np.add.at(out, inv, P)
    return out / counts[:, None]


def _patch_pieces(
    points_B: np.ndarray, voxel: float, overlap: float, thickness: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(centre (3,), points (M,3)) of each convex piece (see the module docstring)."""
    P = np.asarray(points_B, dtype=float)
    P = P[np.all(np.isfinite(P), axis=1)]
    key = np.floor(P / voxel).astype(np.int64)
    cells, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    tree = cKDTree(P)
    out = []
    for ci in range(len(cells)):
        lo = cells[ci] * voxel - overlap
        hi = (cells[ci] + 1) * voxel + overlap
        centre = 0.5 * (lo + hi)
        idx = tree.query_ball_point(centre, 0.5 * np.sqrt(3) * (voxel + 2 * overlap))
        Q = P[idx]
        Q = Q[np.all((Q >= lo) & (Q <= hi), axis=1)]
        if len(Q) < 3:
            continue
        c = Q.mean(axis=0)
        w, V = np.linalg.eigh(np.cov((Q - c).T) if len(Q) > 3 else np.eye(3))
        n = V[:, 0]
        pts = np.vstack([Q + 0.5 * thickness * n, Q - 0.5 * thickness * n])
        try:
            pts = pts[ConvexHull(pts).vertices]  # only the hull's vertices matter
        except QhullError:
            continue
        out.append((c, pts))
    return out


class HeadSphereChecker:
    """Clearance (m) from links 1-6, the housing and the camera to the sphere-union head.

    Parameters: ``points_B`` the fused face cloud (N,3) in {B}; ``tool`` the device; ``X_EC``
    the camera mount (4x4, flange frame); ``voxel``/``radius`` the sphere model (m);
    ``max_distance`` (m): pairs farther apart are not computed (reported as ``inf``).
    """

    def __init__(
        self,
        points_B: np.ndarray,
        tool: ToolConfig | None = None,
        X_EC: np.ndarray | None = None,
        voxel: float = 0.012,
        radius: float = 0.005,
        max_distance: float = 0.02,
        representation: str = "patches",
        overlap: float = 0.002,
        thickness: float = 0.001,
    ) -> None:
        cfg = CellConfig(X_BH=_PARKED_HEAD, head_ellipsoid=(0.01, 0.01, 0.01))
        if tool is not None:
            cfg.tool = tool
        if X_EC is not None:
            from facewash.robot.tool import CameraMount

            cfg.camera = CameraMount(X_EC=np.asarray(X_EC, dtype=float))
        if representation not in ("patches", "spheres"):
            raise ValueError(f"representation={representation!r}: 'patches' or 'spheres'")
        self.representation = representation
        self.centres_B = voxel_centres(points_B, voxel)
        if len(self.centres_B) == 0:
            raise ValueError("HeadSphereChecker: the face cloud has no finite points")
        self.radius = float(radius)
        self.max_distance = float(max_distance)
        builder = DiagramBuilder()
        cell = add_cell(builder, cfg)
        sg = cell.scene_graph
        src = sg.RegisterSource("head_spheres")
        self._sphere_ids = []
        if representation == "spheres":
            shape = Sphere(self.radius)
            for i, c in enumerate(self.centres_B):
                gid = sg.RegisterAnchoredGeometry(
                    src, GeometryInstance(RigidTransform(c), shape, f"head_sphere_{i}")
                )
                sg.AssignRole(src, gid, ProximityProperties())
                self._sphere_ids.append(gid)
        else:
            self.pieces = _patch_pieces(points_B, voxel, overlap, thickness)
            for i, (c, pts) in enumerate(self.pieces):
                shape = Convex((pts - c).T.copy(), f"head_piece_{i}")
                gid = sg.RegisterAnchoredGeometry(
                    src, GeometryInstance(RigidTransform(c), shape, f"head_piece_{i}")
                )
                sg.AssignRole(src, gid, ProximityProperties())
                self._sphere_ids.append(gid)
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.cell = cell
        self.plant_context = cell.plant.GetMyMutableContextFromRoot(self.context)
        self.sg_context = sg.GetMyMutableContextFromRoot(self.context)
        keep = [g for g, r in cell.roles.items() if r in CLEARANCE_ROLES and r != "base_link"]
        self._role_of = dict(cell.roles)
        everything = GeometrySet(list(cell.roles.keys()))
        not_kept = GeometrySet([g for g in cell.roles if g not in set(keep)])
        spheres = GeometrySet(self._sphere_ids)
        decl = (
            CollisionFilterDeclaration().ExcludeWithin(everything).ExcludeBetween(spheres, not_kept)
        )
        sg.collision_filter_manager(self.sg_context).Apply(decl)
        self._sphere_set = set(self._sphere_ids)

    def _pairs(self, q: np.ndarray, max_distance: float | None = None):
        self.cell.set_q(self.plant_context, q)
        qo = self.cell.scene_graph.get_query_output_port().Eval(self.sg_context)
        md = self.max_distance if max_distance is None else max_distance
        return qo.ComputeSignedDistancePairwiseClosestPoints(md)

    def distances(self, q: np.ndarray) -> dict[str, float]:
        """Signed distance (m) per role (link_1..link_6, housing, camera) to the head spheres at
        ``q`` (rad); ``inf`` beyond ``max_distance``."""
        out = {r: np.inf for r in CLEARANCE_ROLES if r != "base_link"}
        for p in self._pairs(np.asarray(q, dtype=float)):
            g = p.id_B if p.id_A in self._sphere_set else p.id_A
            r = self._role_of.get(g)
            if r in out and p.distance < out[r]:
                out[r] = float(p.distance)
        return out

    def min_clearance(self, q: np.ndarray) -> tuple[float, str]:
        """Smallest clearance (m) at ``q`` and the role that has it (``(inf, "")`` if none)."""
        d = self.distances(q)
        role = min(d, key=d.get)
        return (float(d[role]), role) if np.isfinite(d[role]) else (float("inf"), "")

    def check_path(self, Q: np.ndarray, max_distance: float | None = None) -> np.ndarray:
        """Minimum clearance (m, ``inf`` beyond ``max_distance``, default the checker's) at
        each row of ``Q`` (N,6); rows with NaN give ``-inf``. A small ``max_distance`` (just
        above the clearance bound) makes a pass/fail check cheaper."""
        Q = np.asarray(Q, dtype=float)
        out = np.full(len(Q), np.inf)
        for i, q in enumerate(Q):
            if not np.all(np.isfinite(q)):
                out[i] = -np.inf
                continue
            for p in self._pairs(q, max_distance):
                if p.distance < out[i]:
                    out[i] = p.distance
        return out


HeadCloudChecker = HeadSphereChecker
"""Alias: the checker is not sphere-only (default representation: convex patches)."""
