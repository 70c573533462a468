"""A synthetic Reconstruction for the planning tests: the canonical face model in the cell.

MediaPipe's canonical face model (468 vertices in landmark order, cm -> m) is placed at a head
pose ``X_BH`` in {B}; its surface is sampled area-weighted (triangle normals, optional noise
along the normal); the landmarks are the vertices. The three anchor cameras sit where the
acquisition puts them (``shared/reference/cell_geometry.md``): 0.34 m from the face centre, the
front view looking down 20 deg, the side views at +-38 deg yaw looking down 8 deg.
"""

from __future__ import annotations

from importlib import resources

import numpy as np

from facewash.io.capture import CameraIntrinsics
from facewash.perception.types import AnchorView, Reconstruction
from facewash.robot.transforms import look_at, transform_points

INTRINSICS = CameraIntrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)


def canonical_face() -> tuple[np.ndarray, np.ndarray]:
    """Vertices (468,3) m in {H} and triangles (898,3) of the canonical face model."""
    text = resources.files("facewash.data").joinpath("canonical_face_model.obj").read_text()
    V, F = [], []
    for ln in text.splitlines():
        if ln.startswith("v "):
            V.append([float(x) for x in ln.split()[1:4]])
        elif ln.startswith("f "):
            F.append([int(t.split("/")[0]) - 1 for t in ln.split()[1:4]])
    return np.array(V) * 0.01, np.array(F)


def synthetic_recon(
    X_BH: np.ndarray, n_points: int = 20000, seed: int = 0, noise: float = 0.0
) -> Reconstruction:
    """The synthetic reconstruction of the canonical face at ``X_BH`` (see module docstring)."""
    rng = np.random.default_rng(seed)
    V_H, F = canonical_face()
    V = transform_points(X_BH, V_H)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cr = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cr, axis=1)
    tri = rng.choice(len(F), size=n_points, p=area / area.sum())
    r1, r2 = rng.random(n_points), rng.random(n_points)
    s1 = np.sqrt(r1)
    P = (1 - s1)[:, None] * a[tri] + (s1 * (1 - r2))[:, None] * b[tri] + (s1 * r2)[:, None] * c[tri]
    N = cr[tri] / np.linalg.norm(cr[tri], axis=1, keepdims=True)
    # Outward: the face looks along +z_H.
    N[N @ X_BH[:3, 2] < 0] *= -1
    if noise > 0:
        P = P + N * rng.normal(0.0, noise, size=(n_points, 1))
    centre = transform_points(X_BH, np.array([[0.0, 0.0, 0.03]]))[0]
    x_H, y_H, z_H = X_BH[:3, 0], X_BH[:3, 1], X_BH[:3, 2]
    anchors = {}
    for name, yaw, pitch in (("left", 38.0, 8.0), ("front", 0.0, 20.0), ("right", -38.0, 8.0)):
        y, p = np.radians(yaw), np.radians(pitch)
        d = np.cos(p) * (np.cos(y) * z_H + np.sin(y) * x_H) + np.sin(p) * y_H
        X_BC = look_at(centre + 0.34 * d, centre, y_H)
        img = np.full((INTRINSICS.height, INTRINSICS.width, 3), 128, np.uint8)
        anchors[name] = AnchorView(name, X_BC, INTRINSICS, img, None)
    return Reconstruction(
        points_B=P,
        normals_B=N,
        colors=np.full((n_points, 3), 0.8),
        landmarks_B=V.copy(),
        landmark_view=["front"] * 468,
        anchors=anchors,
        info={"synthetic": True},
    )
