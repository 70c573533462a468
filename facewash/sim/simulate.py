"""``simulate_capture``: a surround RGB-D capture of the simulated head, with ground truth.

Pipeline: generate (or load from the cache) the textured head -> place it at ``X_BH`` in the
cell -> plan the surround path (anchors left/front/right, one IK configuration, constant joint
speed) -> drive the arm through the Drake diagram (``TrajectorySource`` -> position-to-pose
-> ``SceneGraph`` -> ``RgbdSensor`` on the camera frame) and render every frame -> add D435-like
depth noise, colour noise and calibration errors -> write the capture (``facewash.capture/1``)
and ``truth.json`` (``facewash.truth/1``) with the true surface ``truth_head.obj`` in {H}.

What the capture reports vs. the truth:

- ``T_flange_camera`` is the true hand-eye transform perturbed by ``handeye_error_m`` /
  ``handeye_error_rad`` (fixed size, seeded direction); the truth is in
  ``truth.json: T_flange_camera_true``.
- each frame's ``T_base_flange`` is the true flange pose (FK of the rendered joints) with
  small Gaussian noise (``flange_noise_m`` / ``flange_noise_rad``); the truth is in
  ``truth.json: frames_true[i].T_base_flange``. ``q`` is the rendered (true) joint vector.
"""

from __future__ import annotations

import argparse
import math
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from facewash.io.capture import (
    CameraIntrinsics,
    CaptureWriter,
    d435_color_640x480,
    write_truth,
)
from facewash.models.cell_config import CellConfig, default_X_BH, head_pose
from facewash.robot.transforms import is_rigid, pose_distance, transform_points
from facewash.sim.acquisition import AcquisitionConfig, SurroundPath, plan_surround_path
from facewash.sim.cell_sim import ArmFactory, SimCameraConfig
from facewash.sim.head import HeadModel, generate_head
from facewash.sim.noise import (
    DepthNoiseConfig,
    add_color_noise,
    apply_depth_noise,
    perturb_pose_fixed,
    perturb_pose_gaussian,
    quantize_depth,
)

__all__ = ["SimConfig", "SimError", "simulate_capture", "simulate_from_cli", "parse_head_pose"]


class SimError(ValueError):
    """A simulation setting is invalid (the message names the field)."""


@dataclass(frozen=True)
class SimConfig:
    """Settings of one simulated capture. Lengths m, angles rad.

    ``X_BH``: head pose in the base frame (4x4; default :func:`default_X_BH`); ``seed``: seeds
    the noise, the calibration error directions and the head deformation; ``n_frames``: frames
    of the surround motion (30 fps nominal); ``depth_noise``: the depth model
    (:meth:`DepthNoiseConfig.none` for ideal depth); ``color_noise``: colour noise std (8-bit
    counts); ``handeye_error_m``/``handeye_error_rad``: size of the error of the reported
    hand-eye transform; ``flange_noise_m``/``flange_noise_rad``: RMS noise of the reported
    flange poses; ``head_scale``: cheekbone width (m, landmarks 234-454); ``head_deform``:
    shape deformation amplitude (see :func:`generate_head`); ``photo``: face photo (PNG/JPG;
    default the built-in astronaut); ``cache_dir``: head cache (default ``~/.cache/facewash``);
    ``intrinsics``: the colour camera; ``camera``: rendering settings; ``acquisition``: the
    surround path (its ``n_frames`` is replaced by ``n_frames``); ``overwrite``: write into
    a non-empty folder (files are replaced, nothing else deleted); ``bag``: also write
    ``recording.db3`` (a RealSense recording of the same frames, ROS 2 bag format; frame
    numbers = capture frame indices).
    """

    X_BH: np.ndarray = field(default_factory=default_X_BH)
    seed: int = 0
    n_frames: int = 60
    depth_noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    color_noise: float = 2.0
    handeye_error_m: float = 0.0015
    handeye_error_rad: float = float(np.deg2rad(0.4))
    flange_noise_m: float = 0.0001
    flange_noise_rad: float = float(np.deg2rad(0.01))
    head_scale: float = 0.14
    head_deform: float = 0.0
    photo: Path | None = None
    cache_dir: Path | None = None
    intrinsics: CameraIntrinsics = field(default_factory=d435_color_640x480)
    camera: SimCameraConfig = field(default_factory=SimCameraConfig)
    acquisition: AcquisitionConfig = field(default_factory=AcquisitionConfig)
    overwrite: bool = False
    bag: bool = False

    def __post_init__(self) -> None:
        X = np.asarray(self.X_BH, dtype=float)
        if X.shape != (4, 4) or not is_rigid(X):
            raise SimError("SimConfig.X_BH: not a rigid 4x4 transform")
        if not (3 <= self.n_frames <= 2000):
            raise SimError(f"SimConfig.n_frames={self.n_frames} outside [3, 2000]")
        for name in (
            "color_noise",
            "handeye_error_m",
            "handeye_error_rad",
            "flange_noise_m",
            "flange_noise_rad",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise SimError(f"SimConfig.{name}={v} must be a finite number >= 0")
        if self.photo is not None and not Path(self.photo).is_file():
            raise SimError(f"SimConfig.photo: no such file {self.photo}")


def _as_list(X: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(X, dtype=float)]


def _check_out_dir(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: capture path exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(
            f"{out}: capture folder is not empty; choose a new folder (nothing was overwritten)"
        )


def _load_photo(path: Path | None) -> np.ndarray | None:
    if path is None:
        return None
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise SimError(f"SimConfig.photo: {path} is not a readable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _copy_head_files(head: HeadModel, out: Path) -> str:
    """Copy the head OBJ/MTL/PNG into the capture as truth_head.*; returns the OBJ name."""
    obj = head.obj_path.read_text().replace("mtllib head.mtl", "mtllib truth_head.mtl", 1)
    (out / "truth_head.obj").write_text(obj)
    (out / "truth_head.mtl").write_text(
        head.mtl_path.read_text().replace("map_Kd head.png", "map_Kd truth_head.png")
    )
    shutil.copyfile(head.png_path, out / "truth_head.png")
    return "truth_head.obj"


@dataclass
class _Renderer:
    """The simulation diagram of one capture, evaluated frame by frame. It has no dynamics of
    interest (the arm is driven kinematically; the plant's own state is unused), so each
    frame is the diagram evaluated at its time."""

    sc: Any
    ctx: Any
    plant_ctx: Any
    to_pose_ctx: Any
    color_port: Any
    depth_port: Any
    pose_port: Any

    @classmethod
    def build(
        cls, cell_config: CellConfig, config: SimConfig, path: SurroundPath, arm: ArmFactory | None
    ) -> _Renderer:
        """The diagram driving the arm along ``path`` (first-order hold of its knots)."""
        from pydrake.trajectories import PiecewisePolynomial

        from facewash.sim.cell_sim import build_trajectory_diagram

        traj = PiecewisePolynomial.FirstOrderHold(path.knot_times, path.knot_Q.T)
        diagram, sc = build_trajectory_diagram(
            cell_config, config.intrinsics, traj, config.camera, arm=arm
        )
        ctx = diagram.CreateDefaultContext()
        return cls(
            sc=sc,
            ctx=ctx,
            plant_ctx=sc.plant.CreateDefaultContext(),  # the plant is a model, not a subsystem
            to_pose_ctx=sc.to_pose.GetMyContextFromRoot(ctx),
            color_port=diagram.GetOutputPort("color_image"),
            depth_port=diagram.GetOutputPort("depth_image_32f"),
            pose_port=diagram.GetOutputPort("X_BC"),
        )

    def render(self, t: float, X_EC_true: np.ndarray) -> tuple[np.ndarray, ...]:
        """The frame at time ``t`` (s): measured joints q (rad), true flange and camera poses
        X_BE, X_BC in {B} (checked against ``X_EC_true``), clean RGB and depth (m)."""
        from facewash.sim.cell_sim import color_from_port, depth_from_port

        sc, ctx = self.sc, self.ctx
        ctx.SetTime(t)
        q = np.array(sc.to_pose.get_input_port().Eval(self.to_pose_ctx), dtype=float)  # measured
        sc.plant.SetPositions(self.plant_ctx, sc.cell.arm, q)
        X_BE = sc.plant.CalcRelativeTransform(
            self.plant_ctx, sc.plant.world_frame(), sc.cell.flange_frame
        ).GetAsMatrix4()
        X_BC = self.pose_port.Eval(ctx).GetAsMatrix4()
        if pose_distance(X_BC, X_BE @ X_EC_true) > 1e-6:
            raise RuntimeError("simulate_capture: sensor pose disagrees with flange @ X_EC")
        return (
            q,
            X_BE,
            X_BC,
            color_from_port(self.color_port, ctx),
            depth_from_port(self.depth_port, ctx),
        )


def _write_frames(
    renderer: _Renderer,
    path: SurroundPath,
    writer: CaptureWriter,
    bag: Any,
    config: SimConfig,
    X_EC_true: np.ndarray,
    rng: np.random.Generator,
    progress: bool,
) -> list[dict[str, Any]]:
    """Render every frame of ``path``, add the colour/depth/flange-pose noise (in that order
    from ``rng``), write it to the capture (and the recording). Returns the true joints and
    poses of every frame (``truth.json: frames_true``)."""
    anchor_of = {i: name for name, i in path.anchor_index.items()}
    frames_true: list[dict[str, Any]] = []
    iterator = range(len(path.times))
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="simulate", unit="frame")
    for i in iterator:
        t = float(path.times[i])
        q, X_BE, X_BC, rgb_clean, depth_clean = renderer.render(t, X_EC_true)
        rgb = add_color_noise(rgb_clean, config.color_noise, rng)
        depth = apply_depth_noise(depth_clean, config.depth_noise, rng)
        depth_u16 = quantize_depth(depth, config.intrinsics.depth_scale)
        X_BE_reported = perturb_pose_gaussian(
            X_BE, config.flange_noise_m, config.flange_noise_rad, rng
        )
        writer.add(rgb, depth_u16, t, X_BE_reported, q, anchor_of.get(i))
        frames_true.append(
            {
                "t": t,
                "q": [float(v) for v in q],
                "T_base_flange": _as_list(X_BE),
                "T_base_camera": _as_list(X_BC),
            }
        )
        if bag is not None:
            bag.add(rgb, depth_u16, t)
    return frames_true


def _acquisition_doc(path: SurroundPath, acq: AcquisitionConfig) -> dict[str, Any]:
    """The surround path's summary for ``capture.json: acquisition``."""
    return {
        "ik_config": list(path.ik_config),
        "rolls": {k: float(v) for k, v in path.rolls.items()},
        "side_yaw": path.side_yaw,
        "min_clearance": path.min_clearance,
        "duration": path.duration,
        "fps_effective": (len(path.times) - 1) / path.duration,
        "peak_joint_speed": [float(v) for v in path.peak_speed],
        "distance": acq.distance,
        "target_head": list(acq.target_H),
    }


def _write_truth_files(
    out: Path,
    head: HeadModel,
    config: SimConfig,
    X_EC_true: np.ndarray,
    X_EC_reported: np.ndarray,
    frames_true: list[dict[str, Any]],
) -> None:
    """The true head surface (truth_head.*) and ``truth.json``: head pose and landmarks,
    true and reported hand-eye, true frame poses, the noise settings."""
    X_BH = np.asarray(config.X_BH, dtype=float)
    mesh = _copy_head_files(head, out)
    landmarks_B = transform_points(X_BH, head.landmarks_H)
    write_truth(
        out,
        X_BH,
        landmarks_B,
        mesh,
        landmarks_head=_as_list(head.landmarks_H),
        T_flange_camera_true=_as_list(X_EC_true),
        T_flange_camera_reported=_as_list(X_EC_reported),
        frames_true=frames_true,
        noise={
            "depth": {
                k: getattr(config.depth_noise, k) for k in config.depth_noise.__dataclass_fields__
            },
            "color_sigma": config.color_noise,
            "handeye_error_m": config.handeye_error_m,
            "handeye_error_rad": config.handeye_error_rad,
            "flange_noise_m": config.flange_noise_m,
            "flange_noise_rad": config.flange_noise_rad,
        },
        head={"scale": config.head_scale, "deform": config.head_deform, "seed": config.seed},
    )


def simulate_capture(
    out_dir: str | Path,
    config: SimConfig | None = None,
    progress: bool = True,
    arm: ArmFactory | None = None,
) -> Path:
    """Simulate a surround capture into ``out_dir`` (refused if not empty unless
    ``config.overwrite``); returns the capture folder. See the module doc for what is written.

    ``arm``: optional arm-system hook (see :func:`facewash.sim.cell_sim.add_sim_cell`), e.g.
    ``facewash.systems.station.sim_arm_factory`` to put the ``SimArm`` LeafSystem between the
    trajectory source and the geometry; None connects the trajectory directly (the same
    images: the simulated arm tracks exactly).
    """
    config = config or SimConfig()
    out = Path(out_dir)
    _check_out_dir(out, config.overwrite)  # fail early, before any work (creates nothing)
    rng = np.random.default_rng(config.seed)
    X_BH = np.asarray(config.X_BH, dtype=float)
    # The textured head (generated or from the cache) in the cell.
    head = generate_head(
        _load_photo(config.photo),
        scale=config.head_scale,
        deform=config.head_deform,
        seed=config.seed,
        cache_dir=config.cache_dir,
    )
    cell_config = CellConfig(X_BH=X_BH, head_mesh=head.obj_path, head_texture=head.png_path)
    X_EC_true = np.asarray(cell_config.camera.X_EC, dtype=float)
    # The surround path and the diagram that renders it.
    acq = replace(config.acquisition, n_frames=config.n_frames)
    path: SurroundPath = plan_surround_path(X_BH, cell_config, acq, X_EC=X_EC_true)
    renderer = _Renderer.build(cell_config, config, path, arm)
    # The reported hand-eye (a fixed-size error) and the writers.
    X_EC_reported = perturb_pose_fixed(
        X_EC_true, config.handeye_error_m, config.handeye_error_rad, rng
    )
    writer = CaptureWriter(out, config.intrinsics, X_EC_reported, overwrite=config.overwrite)
    bag = None
    if config.bag:
        from facewash.sim.recording import BagWriter

        bag = BagWriter(out / "recording.db3", config.intrinsics, fps=int(round(acq.fps)))
    # Render, perturb and write every frame.
    try:
        frames_true = _write_frames(renderer, path, writer, bag, config, X_EC_true, rng, progress)
    except BaseException:
        if bag is not None:
            bag.close()
        raise
    # capture.json, then the truth.
    extra = {"source": "facewash.sim", "seed": config.seed}
    writer.close(extra={**extra, "acquisition": _acquisition_doc(path, acq)})
    _write_truth_files(out, head, config, X_EC_true, X_EC_reported, frames_true)
    if bag is not None:
        bag.close()
    return out


def parse_head_pose(text: str) -> np.ndarray:
    """``"x,y,z[,yaw_deg[,pitch_deg]]"`` (m, deg) -> ``X_BH`` via :func:`head_pose`."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise SimError(
            f"--head-pose {text!r}: expected numbers x,y,z[,yaw_deg[,pitch_deg]]"
        ) from None
    if not (3 <= len(vals) <= 5) or not all(math.isfinite(v) for v in vals):
        raise SimError(f"--head-pose {text!r}: expected 3 to 5 finite numbers")
    x, y, z = vals[:3]
    yaw = np.deg2rad(vals[3]) if len(vals) > 3 else 0.0
    pitch = np.deg2rad(vals[4]) if len(vals) > 4 else 0.0
    return head_pose(x, y, z, yaw, pitch)


def _parse_noise(text: str) -> DepthNoiseConfig:
    t = text.strip().lower()
    if t == "d435":
        return DepthNoiseConfig()
    if t == "none":
        return DepthNoiseConfig.none()
    try:
        return DepthNoiseConfig.scaled(float(t))
    except ValueError:
        raise SimError(f"--noise {text!r}: expected 'd435', 'none' or a scale >= 0") from None


def simulate_from_cli(args: argparse.Namespace) -> int:
    """``facewash simulate``: build a :class:`SimConfig` from the CLI arguments and run."""
    kw: dict[str, Any] = {"seed": int(args.seed), "bag": bool(getattr(args, "bag", False))}
    if getattr(args, "head_pose", None):
        kw["X_BH"] = parse_head_pose(args.head_pose)
    if getattr(args, "frames", None) is not None:
        kw["n_frames"] = int(args.frames)
    if getattr(args, "deform", None):
        kw["head_deform"] = float(args.deform)
    if getattr(args, "photo", None) is not None:
        kw["photo"] = Path(args.photo)
    noise = getattr(args, "noise", "d435")
    kw["depth_noise"] = _parse_noise(noise)
    if noise.strip().lower() == "none":
        kw["color_noise"] = 0.0
    from facewash.io.staging import staged_dir

    config = SimConfig(**kw)  # bad settings are refused before any work
    out = Path(args.out)
    try:
        with staged_dir(out, "capture") as tmp:  # whole or not at all; a non-empty out refused
            simulate_capture(tmp, config, progress=True)
    except FileExistsError as e:
        raise SimError(str(e)) from None
    print(f"wrote capture {out}")
    return 0
