"""Point-to-plane ICP (Open3D) between a frame and a target cloud, with validity checks.

Poses are 4x4 numpy arrays: ``X_TS`` maps source-frame points into the target frame. The
arm's reported motion (through the hand-eye transform) is the initial guess and the check
the ICP result must agree with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from facewash.robot.transforms import invert, is_rigid, rotation_angle

__all__ = ["IcpResult", "make_cloud", "icp_point_to_plane", "check_registration"]


@dataclass
class IcpResult:
    """ICP outcome: ``X_TS`` (4x4), ``fitness`` (fraction of source points matched),
    ``rmse`` (m, inlier RMSE), and the deviation from the initial guess (m, rad)."""

    X_TS: np.ndarray
    fitness: float
    rmse: float
    d_translation: float
    d_rotation: float
    valid: bool = True
    reason: str = ""


def make_cloud(points: np.ndarray, normals: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    """An Open3D cloud from (N,3) points (and normals)."""
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, float))
    return pc


def icp_point_to_plane(
    source: o3d.geometry.PointCloud,
    target: o3d.geometry.PointCloud,
    X_TS_init: np.ndarray,
    max_distance: float,
    max_iterations: int = 30,
    coarse_distance: float = 0.0,
    robust_scale: float = 0.0,
) -> IcpResult:
    """Register ``source`` to ``target`` (which must carry normals) by point-to-plane ICP.

    ``X_TS_init`` is the initial guess; ``coarse_distance`` (m, 0 = off) runs a first pass
    with a wider correspondence distance; ``robust_scale`` (m, 0 = plain least squares) uses a
    Tukey kernel of that scale in the fine pass. Distances in metres.
    """
    if not target.has_normals():
        raise ValueError("icp_point_to_plane: target cloud needs normals")
    est = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    X = np.asarray(X_TS_init, float)
    if coarse_distance > max_distance:
        crit = o3d.pipelines.registration.ICPConvergenceCriteria(
            relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=max(5, max_iterations // 3)
        )
        r = o3d.pipelines.registration.registration_icp(
            source, target, coarse_distance, X, est, crit
        )
        X = np.asarray(r.transformation)
    crit = o3d.pipelines.registration.ICPConvergenceCriteria(
        relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=max_iterations
    )
    if robust_scale > 0:
        est = o3d.pipelines.registration.TransformationEstimationPointToPlane(
            o3d.pipelines.registration.TukeyLoss(k=robust_scale)
        )
    r = o3d.pipelines.registration.registration_icp(source, target, max_distance, X, est, crit)
    X = np.asarray(r.transformation).copy()
    D = invert(np.asarray(X_TS_init, float)) @ X
    return IcpResult(
        X_TS=X,
        fitness=float(r.fitness),
        rmse=float(r.inlier_rmse),
        d_translation=float(np.linalg.norm(D[:3, 3])),
        d_rotation=rotation_angle(D[:3, :3]),
    )


def check_registration(
    res: IcpResult,
    min_fitness: float,
    max_rmse: float,
    max_translation: float,
    max_rotation: float,
) -> IcpResult:
    """Mark ``res`` valid or not (with the reason): fitness >= ``min_fitness``, inlier RMSE <=
    ``max_rmse`` (m), rotation orthonormal with det +1, and deviation from the arm-predicted
    pose within ``max_translation`` (m) / ``max_rotation`` (rad)."""
    reasons = []
    if not is_rigid(res.X_TS, tol=1e-6):
        reasons.append("not a rigid transform")
    if not res.fitness >= min_fitness:
        reasons.append(f"fitness {res.fitness:.2f} < {min_fitness:.2f}")
    if not res.rmse <= max_rmse or res.fitness == 0:
        reasons.append(f"rmse {res.rmse * 1e3:.2f} mm > {max_rmse * 1e3:.2f} mm")
    if not res.d_translation <= max_translation:
        reasons.append(
            f"disagrees with arm motion by {res.d_translation * 1e3:.1f} mm "
            f"(> {max_translation * 1e3:.1f})"
        )
    if not res.d_rotation <= max_rotation:
        reasons.append(
            f"disagrees with arm motion by {np.degrees(res.d_rotation):.2f} deg "
            f"(> {np.degrees(max_rotation):.2f})"
        )
    res.valid = not reasons
    res.reason = "; ".join(reasons)
    return res
