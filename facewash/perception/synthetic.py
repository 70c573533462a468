"""Synthetic RGB-D captures by ray casting a mesh (Open3D), for tests and benchmarks.

Independent of the Drake simulator (``facewash.sim``): the MediaPipe canonical face model
(cm -> m) placed at ``X_BH`` in {B}, a background plane, an arc of camera poses around the face,
a hand-eye error and flange-pose noise like the real cell. Writes a capture with
``CaptureWriter`` and a ``truth.json`` (with the true camera poses ``T_base_camera``).
The shading is plain (MediaPipe will not find a face in it): use the simulator's captures
for Face Mesh.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from facewash.io.capture import CameraIntrinsics, CaptureWriter, write_truth
from facewash.models.cell_config import head_pose
from facewash.robot.tool import default_X_EC
from facewash.robot.transforms import invert, look_at, make_pose, transform_points

__all__ = ["SynthConfig", "canonical_face_mesh", "render_depth", "synth_capture"]


@dataclass(frozen=True)
class SynthConfig:
    """Synthetic capture parameters (metres, radians)."""

    n_frames: int = 15
    width: int = 640
    height: int = 480
    fx: float = 615.0
    yaw_span: float = np.radians(38.0)  # camera arc +- about the head's vertical
    distance: float = 0.34  # camera to face centre
    pitch: float = np.radians(15.0)  # camera looks down
    depth_noise: float = 0.0006  # m, 1 sigma at 0.35 m (grows with z^2)
    depth_scale: float = 0.0001  # m per depth unit
    handeye_error: tuple[float, float] = (0.0015, np.radians(0.4))  # m, rad
    flange_noise: float = 0.0001  # m (and flange_noise/0.3 rad)
    background: float = 0.25  # m behind the head centre (plane); 0 = none
    seed: int = 0
    X_BH: tuple = tuple(map(tuple, head_pose()))


def canonical_face_mesh() -> o3d.geometry.TriangleMesh:
    """The MediaPipe canonical face model in metres (468 vertices in landmark order), {H}."""
    text = resources.files("facewash.data").joinpath("canonical_face_model.obj").read_text()
    V, F = [], []
    for ln in text.splitlines():
        if ln.startswith("v "):
            V.append([float(x) for x in ln.split()[1:4]])
        elif ln.startswith("f "):
            F.append([int(tok.split("/")[0]) - 1 for tok in ln.split()[1:4]])
    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.array(V) * 0.01), o3d.utility.Vector3iVector(np.array(F))
    )
    m.compute_vertex_normals()
    return m


def render_depth(
    scene: o3d.t.geometry.RaycastingScene, intr: CameraIntrinsics, X_BC: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H,W) m along z_C (inf = no hit) and the hit normals (H,W,3) in {B}."""
    v, u = np.mgrid[0 : intr.height, 0 : intr.width].astype(float)
    d_C = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1)
    d_B = d_C.reshape(-1, 3) @ X_BC[:3, :3].T
    o_B = np.broadcast_to(X_BC[:3, 3], d_B.shape)
    rays = o3d.core.Tensor(np.hstack([o_B, d_B]).astype(np.float32))
    hit = scene.cast_rays(rays)
    t = hit["t_hit"].numpy().reshape(intr.height, intr.width).astype(float)  # z because d_z=1
    n = hit["primitive_normals"].numpy().reshape(intr.height, intr.width, 3)
    return t, n


def _face_scene(X_BH: np.ndarray, V_B: np.ndarray, F: np.ndarray, background: float):
    """A ray-casting scene of the face triangles (vertices in {B}) and, if ``background`` > 0,
    a 1.2 m square wall that far behind the head centre."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(V_B.astype(np.float32)), o3d.core.Tensor(F.astype(np.uint32))
    )
    if background > 0:
        c = X_BH[:3, 3] - X_BH[:3, 2] * background
        a, b = X_BH[:3, 0] * 0.6, X_BH[:3, 1] * 0.6
        P = np.array([c - a - b, c + a - b, c + a + b, c - a + b])
        scene.add_triangles(
            o3d.core.Tensor(P.astype(np.float32)),
            o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)),
        )
    return scene


def _reported_handeye(
    X_EC_true: np.ndarray, handeye_error: tuple[float, float], rng: np.random.Generator
) -> np.ndarray:
    """The true hand-eye moved by (m, rad) ``handeye_error`` in random directions."""
    dp, dth = handeye_error
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    dirp = rng.normal(size=3)
    dirp /= np.linalg.norm(dirp)
    return X_EC_true @ make_pose(Rotation.from_rotvec(axis * dth).as_matrix(), dirp * dp)


def _camera_pose(yaw: float, cfg: SynthConfig, X_BH: np.ndarray) -> np.ndarray:
    """X_BC looking at the face from ``cfg.distance`` m, turned by ``yaw`` rad about the
    head's up axis and pitched by ``cfg.pitch``."""
    p_face = transform_points(X_BH, np.array([[0.0, 0.0, 0.06]]))[0]
    up_B = X_BH[:3, 1]
    Ry = Rotation.from_rotvec(up_B * yaw).as_matrix()
    Rp = Rotation.from_rotvec(Ry @ X_BH[:3, 0] * -cfg.pitch).as_matrix()
    dirv = Rp @ Ry @ X_BH[:3, 2]
    return look_at(p_face + dirv * cfg.distance, p_face, up_B)


def _render_frame(
    scene: Any,
    intr: CameraIntrinsics,
    X_BC: np.ndarray,
    cfg: SynthConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Noisy 16-bit depth and a shaded skin-coloured RGB image of the scene from ``X_BC``."""
    z, n_B = render_depth(scene, intr, X_BC)
    ok = np.isfinite(z)
    with np.errstate(invalid="ignore"):
        zn = z + rng.normal(size=z.shape) * cfg.depth_noise * (z / 0.35) ** 2
    d16 = np.where(ok, np.round(zn / cfg.depth_scale), 0).clip(0, 65535).astype(np.uint16)
    light = np.array([0.3, 0.5, 1.0])
    shade = np.clip(np.abs(n_B @ (X_BC[:3, :3] @ light / np.linalg.norm(light))), 0.2, 1.0)
    rgb = (np.stack([shade * 220, shade * 170, shade * 150], -1) * ok[..., None]).astype(np.uint8)
    return rgb, d16


def _write_obj(path: Path, V: np.ndarray, F: np.ndarray) -> None:
    """A plain OBJ of vertices (m) and triangles."""
    with path.open("w") as f:
        for p in V:
            f.write(f"v {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}\n")
        for t in F:
            f.write(f"f {t[0] + 1} {t[1] + 1} {t[2] + 1}\n")


def synth_capture(out: str | Path, cfg: SynthConfig | None = None) -> Path:
    """Write a synthetic capture (and truth) into the new/empty folder ``out``."""
    cfg = cfg or SynthConfig()
    rng = np.random.default_rng(cfg.seed)
    out = Path(out)
    intr = CameraIntrinsics(
        cfg.width,
        cfg.height,
        cfg.fx,
        cfg.fx,
        (cfg.width - 1) / 2,
        (cfg.height - 1) / 2,
        depth_scale=cfg.depth_scale,
    )
    # The canonical face at X_BH (and the background wall) to ray-cast.
    X_BH = np.array(cfg.X_BH, float)
    mesh = canonical_face_mesh()
    V_B = transform_points(X_BH, np.asarray(mesh.vertices))
    F = np.asarray(mesh.triangles)
    scene = _face_scene(X_BH, V_B, F, cfg.background)
    # The reported (wrong) hand-eye.
    X_EC_true = default_X_EC()
    X_EC_rep = _reported_handeye(X_EC_true, cfg.handeye_error, rng)
    w = CaptureWriter(out, intr, X_EC_rep)
    # Every frame: camera pose on the arc, rendered images, noisy flange pose.
    anchors = {0: "left", cfg.n_frames // 2: "front", cfg.n_frames - 1: "right"}
    true_cams = []
    for i, yaw in enumerate(np.linspace(-cfg.yaw_span, cfg.yaw_span, cfg.n_frames)):
        X_BC = _camera_pose(yaw, cfg, X_BH)
        true_cams.append(X_BC.tolist())
        rgb, d16 = _render_frame(scene, intr, X_BC, cfg, rng)
        X_BE_true = X_BC @ invert(X_EC_true)
        noise = make_pose(
            Rotation.from_rotvec(rng.normal(size=3) * cfg.flange_noise / 0.3).as_matrix(),
            rng.normal(size=3) * cfg.flange_noise,
        )
        w.add(rgb, d16, 0.1 * i, X_BE_true @ noise, None, anchors.get(i))
    w.close(extra={"source": "facewash.perception.synthetic"})
    # The truth: the head mesh and the true camera poses.
    _write_obj(out / "truth_head.obj", np.asarray(mesh.vertices), F)
    write_truth(
        out,
        X_BH,
        V_B,
        "truth_head.obj",
        frames_true=[{"T_base_camera": X} for X in true_cams],
        T_flange_camera_true=X_EC_true.tolist(),
    )
    return out
