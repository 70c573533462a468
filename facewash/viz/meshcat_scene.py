"""Meshcat scenes of the cleaning cell: arm + device + camera + head, the fused face cloud, the
3D landmarks, the regions, tool poses along a trajectory, and a recorded arm animation that
exports to one standalone HTML file (``meshcat.StaticHtml()``, opens without a server).

Everything is drawn in the arm base frame {B}, which is Drake's world frame of the cell
(``facewash.models.cell``). Positions are metres; poses are 4x4 numpy arrays ``X_BT``.
The Meshcat server only ever listens on ``localhost``.
"""

from __future__ import annotations

import base64
import colorsys
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    Meshcat,
    MeshcatParams,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Role,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import Context, Diagram, DiagramBuilder

from facewash.models.cell import Cell, add_cell
from facewash.models.cell_config import CellConfig

__all__ = [
    "SceneError",
    "SceneConfig",
    "CellScene",
    "start_meshcat",
    "region_colors",
    "add_cell_scene",
    "add_point_cloud",
    "add_landmarks",
    "add_regions",
    "add_tool_poses",
    "animate_joint_trajectory",
    "chain_trajectories",
    "set_view",
    "export_html",
    "static_html_commands",
]


class SceneError(ValueError):
    """Bad input to a Meshcat scene function (the message names the argument)."""


@dataclass(frozen=True)
class SceneConfig:
    """Drawing sizes. Lengths in metres (Meshcat point sizes are in scene units)."""

    cloud_point_size: float = 0.0015  # fused cloud point size (m)
    region_point_size: float = 0.002  # region cloud point size (m)
    landmark_radius: float = 0.0012  # landmark sphere radius (m)
    pose_dot_size: float = 0.003  # tool-pose dot size (m)
    arrow_length: float = 0.015  # length of the drawn tool z axis (m)
    arrow_width: float = 2.0  # line width (pixels; WebGL may clamp it to 1)
    animation_rate: float = 30.0  # frames per second of recorded animations (Hz)


def start_meshcat(port: int | None = None) -> Meshcat:
    """A Drake Meshcat server bound to ``localhost`` only (``port`` None: first free >= 7000)."""
    return Meshcat(MeshcatParams(host="localhost", port=port, show_stats_plot=False))


def region_colors(names: Sequence[str]) -> dict[str, tuple[float, float, float]]:
    """Distinct RGB colours in [0, 1] for region names, stable for a given name order.

    Hues are spread with the golden ratio, so neighbouring entries differ strongly.
    """
    out: dict[str, tuple[float, float, float]] = {}
    for i, name in enumerate(names):
        h = (0.07 + i * 0.618033988749895) % 1.0
        s = 0.75 if i % 2 == 0 else 0.55
        v = 0.95 if (i // 2) % 2 == 0 else 0.75
        out[name] = colorsys.hsv_to_rgb(h, s, v)
    return out


def _points(p: np.ndarray, what: str) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise SceneError(f"{what}: expected an (N, 3) array of points in {{B}}, got {p.shape}")
    return p


def _rgba(c: Sequence[float], alpha: float = 1.0) -> Rgba:
    c = [float(v) for v in c]
    if len(c) == 3:
        c.append(alpha)
    if len(c) != 4:
        raise SceneError(f"colour {c}: expected RGB or RGBA in [0, 1]")
    return Rgba(*c)


@dataclass
class CellScene:
    """The cell drawn in Meshcat through a ``MeshcatVisualizer`` (illustration role).

    ``set_q`` moves the arm (rad) and republishes; ``animate_joint_trajectory`` records motion.
    """

    meshcat: Meshcat
    diagram: Diagram
    context: Context
    plant_context: Context
    cell: Cell
    visualizer: MeshcatVisualizer

    def set_q(self, q: np.ndarray) -> None:
        """Put the arm at joint angles ``q`` (6,) rad and publish the scene."""
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise SceneError(f"q: expected 6 finite joint angles (rad), got {q!r}")
        self.cell.set_q(self.plant_context, q)
        self.diagram.ForcedPublish(self.context)

    def X_BT(self, q: np.ndarray) -> np.ndarray:
        """Tool TCP pose in {B} (4x4) for joint angles ``q`` (rad), from the Drake plant."""
        self.cell.set_q(self.plant_context, np.asarray(q, dtype=float))
        X = self.cell.tool_frame.CalcPoseInWorld(self.plant_context)
        return X.GetAsMatrix4()


def add_cell_scene(
    meshcat: Meshcat,
    config: CellConfig | None = None,
    q: np.ndarray | None = None,
    prefix: str = "cell",
) -> CellScene:
    """Draw the cell (arm, cleaning device, D435, head) of ``config`` under ``/prefix``.

    Builds its own diagram: ``add_cell`` + a ``MeshcatVisualizer`` on the illustration role.
    ``q`` (rad, default zeros) is the arm configuration drawn first.
    """
    builder = DiagramBuilder()
    cell = add_cell(builder, config if config is not None else CellConfig())
    params = MeshcatVisualizerParams(role=Role.kIllustration, prefix=prefix)
    vis = MeshcatVisualizer.AddToBuilder(builder, cell.scene_graph, meshcat, params)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = cell.plant.GetMyMutableContextFromRoot(context)
    scene = CellScene(meshcat, diagram, context, plant_context, cell, vis)
    scene.set_q(np.zeros(6) if q is None else q)
    return scene


def add_point_cloud(
    meshcat: Meshcat,
    path: str,
    p_B: np.ndarray,
    colors: np.ndarray | None = None,
    rgb: Sequence[float] = (0.8, 0.7, 0.6),
    point_size: float = SceneConfig.cloud_point_size,
) -> int:
    """Draw points ``p_B`` (N, 3) m in {B} at ``path``; ``colors`` (N, 3) in [0, 1] per point,
    else the single colour ``rgb``. Non-finite rows are skipped. Returns the number drawn."""
    p = _points(p_B, f"add_point_cloud({path!r}): p_B")
    keep = np.all(np.isfinite(p), axis=1)
    fields = BaseField.kXYZs
    if colors is not None:
        c = np.asarray(colors, dtype=float)
        if c.shape != p.shape:
            raise SceneError(
                f"add_point_cloud({path!r}): colors shape {c.shape} != points {p.shape}"
            )
        fields = fields | BaseField.kRGBs
    cloud = PointCloud(int(keep.sum()), Fields(fields))
    cloud.mutable_xyzs()[:] = p[keep].T
    if colors is not None:
        cloud.mutable_rgbs()[:] = np.clip(np.round(c[keep] * 255.0), 0, 255).astype(np.uint8).T
    meshcat.SetObject(path, cloud, point_size, _rgba(rgb))
    return int(keep.sum())


def _unit_sphere(subdiv: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A low-poly unit sphere: an octahedron subdivided ``subdiv`` times (vertices, faces)."""
    V = [np.array(v, float) for v in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1))]
    V.append(np.array([0.0, 0.0, -1.0]))
    F = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]
    for _ in range(subdiv):
        cache: dict[tuple[int, int], int] = {}

        def mid(a: int, b: int, cache: dict[tuple[int, int], int] = cache) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = V[a] + V[b]
                V.append(m / np.linalg.norm(m))
                cache[key] = len(V) - 1
            return cache[key]

        F2 = []
        for a, b, c in F:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            F2 += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        F = F2
    return np.array(V), np.array(F, dtype=np.int32)


def _sphere_mesh(centres: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    v, f = _unit_sphere(1)
    n = len(centres)
    V = (centres[:, None, :] + radius * v[None]).reshape(-1, 3)
    F = (f[None] + (np.arange(n) * len(v))[:, None, None]).reshape(-1, 3)
    return V, F.astype(np.int32)


def add_landmarks(
    meshcat: Meshcat,
    path: str,
    landmarks_B: np.ndarray,
    radius: float = SceneConfig.landmark_radius,
    rgb: Sequence[float] = (0.1, 0.35, 1.0),
    highlight: Mapping[int, Sequence[float]] | None = None,
) -> int:
    """Draw a small sphere at each landmark (468, 3) m in {B} under ``path``; NaN rows
    (landmarks that could not be located) are skipped. ``highlight`` maps landmark index ->
    RGB, drawn 1.8x larger at ``path/highlight/NNN``. Returns the number of spheres drawn.

    All ordinary spheres are merged into one low-poly triangle mesh (``path/all``): hundreds of
    separate sphere objects make browsers without a GPU crawl through an animation.
    """
    p = _points(landmarks_B, f"add_landmarks({path!r}): landmarks_B")
    highlight = dict(highlight or {})
    ok = np.all(np.isfinite(p), axis=1)
    plain = [i for i in range(len(p)) if ok[i] and i not in highlight]
    if plain:
        V, F = _sphere_mesh(p[plain], radius)
        meshcat.SetTriangleMesh(
            f"{path}/all", np.asfortranarray(V.T), np.asfortranarray(F.T), _rgba(rgb)
        )
    n = len(plain)
    for i, c in highlight.items():
        if not (0 <= i < len(p)):
            raise SceneError(f"add_landmarks({path!r}): highlight index {i} out of range")
        if not ok[i]:
            continue
        sub = f"{path}/highlight/{i:03d}"
        meshcat.SetObject(sub, Sphere(1.8 * radius), _rgba(c))
        meshcat.SetTransform(sub, RigidTransform(p[i]))
        n += 1
    return n


def add_regions(
    meshcat: Meshcat,
    path: str,
    regions: Mapping[str, np.ndarray],
    colors: Mapping[str, Sequence[float]] | None = None,
    point_size: float = SceneConfig.region_point_size,
) -> dict[str, tuple[float, float, float]]:
    """Draw each region's points (N, 3) m in {B} at ``path/NAME`` in its own colour (toggle them
    one by one in the Meshcat controls). Returns the colour used per region (RGB in [0, 1])."""
    if not regions:
        raise SceneError(f"add_regions({path!r}): no regions given")
    cols = dict(region_colors(list(regions)))
    if colors is not None:
        cols.update({k: tuple(v[:3]) for k, v in colors.items()})
    for name, pts in regions.items():
        add_point_cloud(meshcat, f"{path}/{name}", pts, rgb=cols[name], point_size=point_size)
    return {k: cols[k] for k in regions}


def _poses(X: np.ndarray, what: str) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.ndim != 3 or X.shape[1:] != (4, 4) or len(X) == 0:
        raise SceneError(f"{what}: expected (N, 4, 4) poses in {{B}}, got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise SceneError(f"{what}: poses contain NaN/inf")
    return X


def add_tool_poses(
    meshcat: Meshcat,
    path: str,
    X_BT: np.ndarray,
    rgb: Sequence[float] = (1.0, 0.2, 0.1),
    arrow_rgb: Sequence[float] = (0.1, 0.1, 0.9),
    arrow_length: float = SceneConfig.arrow_length,
    dot_size: float = SceneConfig.pose_dot_size,
    every: int = 1,
) -> int:
    """Draw tool TCP poses ``X_BT`` (N, 4, 4) in {B}: a dot at each origin (``path/dots``) and
    the tool z axis (brush -> skin) as a segment of ``arrow_length`` m ending at the TCP
    (``path/z``), so the segments stand off the skin. Every ``every``-th pose gets a segment.
    Returns the number of poses drawn."""
    X = _poses(X_BT, f"add_tool_poses({path!r}): X_BT")
    if every < 1:
        raise SceneError(f"add_tool_poses({path!r}): every={every} must be >= 1")
    p = X[:, :3, 3]
    add_point_cloud(meshcat, f"{path}/dots", p, rgb=rgb, point_size=dot_size)
    sel = X[::every]
    end = sel[:, :3, 3]
    start = end - arrow_length * sel[:, :3, 2]
    meshcat.SetLineSegments(
        f"{path}/z",
        np.asfortranarray(start.T),
        np.asfortranarray(end.T),
        SceneConfig.arrow_width,
        _rgba(arrow_rgb),
    )
    return len(X)


def chain_trajectories(
    segments: Sequence[tuple[np.ndarray, np.ndarray]], transit: float = 1.0
) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float]]]:
    """Concatenate joint trajectories ``(t (N,), Q (N, 6))`` (s, rad) into one timeline.

    Between consecutive segments a straight joint-space move of ``transit`` s is inserted.
    That move is for display only (it is not a planned, collision-checked motion). Returns
    ``(t, Q, spans)`` with ``spans[i] = (t_start, t_end)`` of segment i on the timeline.
    """
    if not segments:
        raise SceneError("chain_trajectories: no segments")
    ts: list[np.ndarray] = []
    qs: list[np.ndarray] = []
    spans: list[tuple[float, float]] = []
    t0 = 0.0
    for k, (t, Q) in enumerate(segments):
        t = np.asarray(t, dtype=float)
        Q = np.asarray(Q, dtype=float)
        if t.ndim != 1 or Q.shape != (len(t), 6) or len(t) == 0:
            raise SceneError(f"chain_trajectories: segment {k} has t {t.shape}, Q {Q.shape}")
        if np.any(np.diff(t) < 0):
            raise SceneError(f"chain_trajectories: segment {k} times are not increasing")
        if qs and transit > 0:
            n = max(2, int(np.ceil(transit * 30)))
            s = np.linspace(0.0, 1.0, n + 1)[1:-1]
            qa, qb = qs[-1][-1], Q[0]
            ts.append(t0 + s * transit)
            qs.append(qa + s[:, None] * (qb - qa))
            t0 += transit
        tt = t - t[0] + t0
        ts.append(tt)
        qs.append(Q)
        spans.append((float(tt[0]), float(tt[-1])))
        t0 = float(tt[-1]) + (1e-3 if len(tt) == 1 else 0.0)
    return np.concatenate(ts), np.concatenate(qs), spans


def animate_joint_trajectory(
    scene: CellScene,
    t: np.ndarray,
    Q: np.ndarray,
    frame_rate: float = SceneConfig.animation_rate,
    publish: bool = True,
) -> int:
    """Record the arm following joint trajectory ``Q`` (N, 6) rad at times ``t`` (N,) s.

    The trajectory is resampled (linear in joint space) at ``frame_rate`` Hz, each frame is
    published into the visualizer's recording, and with ``publish`` the recording is sent to
    Meshcat as its animation (so ``export_html`` includes it; it autoplays and loops).
    Returns the number of recorded frames.
    """
    t = np.asarray(t, dtype=float)
    Q = np.asarray(Q, dtype=float)
    if t.ndim != 1 or Q.shape != (len(t), 6) or len(t) < 1:
        raise SceneError(f"animate_joint_trajectory: t {t.shape} and Q {Q.shape} do not match")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(Q))):
        raise SceneError("animate_joint_trajectory: t or Q contain NaN/inf")
    if np.any(np.diff(t) < 0):
        raise SceneError("animate_joint_trajectory: t must be non-decreasing")
    if frame_rate <= 0:
        raise SceneError(f"animate_joint_trajectory: frame_rate={frame_rate} must be > 0")
    tt = np.arange(t[0], t[-1] + 0.5 / frame_rate, 1.0 / frame_rate)
    Qs = np.column_stack([np.interp(tt, t, Q[:, j]) for j in range(6)])
    vis = scene.visualizer
    vis.DeleteRecording()
    vis.StartRecording(set_transforms_while_recording=False)
    for ti, qi in zip(tt, Qs, strict=True):
        scene.context.SetTime(float(ti - t[0]))
        scene.cell.set_q(scene.plant_context, qi)
        scene.diagram.ForcedPublish(scene.context)
    vis.StopRecording()
    if publish:
        vis.PublishRecording()
    # Leave the live scene at the final configuration.
    scene.set_q(Qs[-1])
    return len(tt)


def set_view(meshcat: Meshcat, p_target_B: np.ndarray, p_camera_B: np.ndarray) -> None:
    """Point the Meshcat camera from ``p_camera_B`` at ``p_target_B`` (m, in {B} = world)."""
    a = np.asarray(p_camera_B, dtype=float).reshape(3)
    b = np.asarray(p_target_B, dtype=float).reshape(3)
    if np.linalg.norm(a - b) < 1e-6:
        raise SceneError("set_view: camera and target coincide")
    meshcat.SetCameraPose(a, b)


def export_html(meshcat: Meshcat, path: str | Path, overwrite: bool = False) -> Path:
    """Write the current scene (and its published animation) as one standalone HTML file that
    opens without a server. Refuses an existing file unless ``overwrite``."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: exists; not overwritten")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml(), encoding="utf-8")
    return path


_CMD = re.compile(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)')


def _mp_str(b: bytes, i: int) -> tuple[str | None, int]:
    """Read one msgpack string at ``b[i]`` (fixstr/str8/str16/str32); None if not a string."""
    t = b[i]
    if 0xA0 <= t <= 0xBF:
        n, i = t & 0x1F, i + 1
    elif t == 0xD9:
        n, i = b[i + 1], i + 2
    elif t == 0xDA:
        n, i = int.from_bytes(b[i + 1 : i + 3], "big"), i + 3
    elif t == 0xDB:
        n, i = int.from_bytes(b[i + 1 : i + 5], "big"), i + 5
    else:
        return None, i
    return b[i : i + n].decode("utf-8", "replace"), i + n


def static_html_commands(html: str) -> list[tuple[str, str]]:
    """The ``(type, path)`` of every Meshcat command embedded in a ``StaticHtml()`` export, in
    order (e.g. ``("set_object", "/drake/face")``, ``("set_animation", "")``).

    Only the leading ``type`` and ``path`` fields of each msgpack command are decoded.
    """
    out: list[tuple[str, str]] = []
    for m in _CMD.finditer(html):
        b = base64.b64decode(m.group(1))
        fields: dict[str, str] = {}
        i = 1 if 0x80 <= b[0] <= 0x8F else 3 if b[0] == 0xDE else 5
        for _ in range(2):
            key, i = _mp_str(b, i)
            val, i = _mp_str(b, i) if key is not None else (None, i)
            if key is None or val is None:
                break
            fields[key] = val
        out.append((fields.get("type", "?"), fields.get("path", "")))
    return out
