"""A synthetic, geometrically honest Reconstruction built from MediaPipe's canonical face model.

The canonical model (468 vertices in Face Mesh landmark order, cm -> m) is placed in the arm
base frame {B} at a head pose ``X_BH``; its surface is sampled with area-weighted barycentric
points (normals from the triangles, optional Gaussian noise along the normal); the landmarks are
the vertices; three anchor cameras look at the face from the left, front and right (~0.34 m,
+-38 deg about the head's up axis); each view's colour image is a z-buffered splat of the shaded
cloud and its ``landmarks_px`` the projected vertices. Nothing here knows the regions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facewash.io.capture import CameraIntrinsics
from facewash.perception.types import AnchorView, Reconstruction
from facewash.regions.cut import project
from facewash.regions.topology import load_canonical_face
from facewash.robot.transforms import look_at, make_pose

INTRINSICS = CameraIntrinsics(640, 480, 615.0, 615.0, 320.0, 240.0)


@dataclass
class SyntheticFace:
    recon: Reconstruction
    X_BH: np.ndarray
    vertices_B: np.ndarray  # (468, 3) true landmark positions in {B}
    triangles: np.ndarray  # (898, 3)
    sample_triangle: np.ndarray  # (N,) triangle each cloud point was sampled from


def head_pose(yaw_deg: float = 0.0, pitch_deg: float = 0.0, p_BH=(0.45, 0.0, 0.35)) -> np.ndarray:
    """Head in front of the arm, face looking back at the base (-x_B), up = +z_B, then turned by
    yaw (about the head's y) and pitch (about its x)."""
    R0 = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
    y, p = np.deg2rad(yaw_deg), np.deg2rad(pitch_deg)
    Ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    return make_pose(R0 @ Ry @ Rx, np.asarray(p_BH, float))


def _splat_image(p_B, shade, X_BC, K, shape):
    uv, z = project(p_B, X_BC, K)
    H, W = shape
    img = np.zeros((H, W, 3), np.uint8)
    zb = np.full((H, W), np.inf)
    pix = np.round(uv).astype(int)
    for du in (-1, 0, 1):
        for dv in (-1, 0, 1):
            u, v = pix[:, 0] + du, pix[:, 1] + dv
            ok = (z > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
            for i in np.flatnonzero(ok)[np.argsort(-z[ok])]:
                if z[i] < zb[v[i], u[i]]:
                    zb[v[i], u[i]] = z[i]
                    img[v[i], u[i]] = shade[i]
    return img


def synthetic_face(
    n_points: int = 20000,
    seed: int = 0,
    yaw_deg: float = 0.0,
    pitch_deg: float = 0.0,
    noise_m: float = 0.0,
    distance_m: float = 0.34,
    side_deg: float = 38.0,
    with_images: bool = False,
) -> SyntheticFace:
    """Build the synthetic face (see module docstring). ``with_images`` splats colour images
    (slower); otherwise the images are flat grey."""
    rng = np.random.default_rng(seed)
    V_H, F = load_canonical_face()
    X_BH = head_pose(yaw_deg, pitch_deg)
    V = V_H @ X_BH[:3, :3].T + X_BH[:3, 3]
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cr = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cr, axis=1)
    tri = rng.choice(len(F), size=n_points, p=area / area.sum())
    r1, r2 = rng.random(n_points), rng.random(n_points)
    s1 = np.sqrt(r1)
    w0, w1, w2 = 1 - s1, s1 * (1 - r2), s1 * r2
    P = w0[:, None] * a[tri] + w1[:, None] * b[tri] + w2[:, None] * c[tri]
    N = cr[tri] / np.linalg.norm(cr[tri], axis=1, keepdims=True)
    if noise_m > 0:
        P = P + N * rng.normal(0.0, noise_m, size=(n_points, 1))
    colors = np.full((n_points, 3), 0.8)
    # anchors: about the head's up axis, looking at the face centre
    y_B = X_BH[:3, 1]
    z_B = X_BH[:3, 2]
    centre = V.mean(axis=0)
    anchors = {}
    K = INTRINSICS.K()
    for name, ang in (("left", side_deg), ("front", 0.0), ("right", -side_deg)):
        t = np.deg2rad(ang)
        # rotate the frontal axis towards the person's left (+x_H) for "left"
        d = np.cos(t) * z_B + np.sin(t) * X_BH[:3, 0]
        X_BC = look_at(centre + distance_m * d, centre, y_B)
        uv, _ = project(V, X_BC, K)
        if with_images:
            to_cam = X_BC[:3, 3] - P
            cos = np.einsum("ij,ij->i", N, to_cam / np.linalg.norm(to_cam, axis=1, keepdims=True))
            shade = (np.clip(cos, 0, 1)[:, None] * np.array([230, 190, 170])).astype(np.uint8)
            img = _splat_image(P, shade, X_BC, K, (INTRINSICS.height, INTRINSICS.width))
        else:
            img = np.full((INTRINSICS.height, INTRINSICS.width, 3), 128, np.uint8)
        anchors[name] = AnchorView(name, X_BC, INTRINSICS, img, uv)
    recon = Reconstruction(
        points_B=P,
        normals_B=N,
        colors=colors,
        landmarks_B=V.copy(),
        landmark_view=["front"] * 468,
        anchors=anchors,
        info={"synthetic": True},
    )
    return SyntheticFace(recon, X_BH, V, F, tri)
