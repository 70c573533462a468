"""The capture directory format (``facewash.capture/1``) and ground truth (``facewash.truth/1``).

See ``shared/spec/formats.md`` and the README. A capture is ``capture.json`` plus ``color/``
(8-bit RGB PNG) and ``depth/`` (16-bit PNG, aligned to colour, 0 = no data). All poses are 4x4
row-major nested lists; ``T_a_b`` is frame b in frame a; metres and radians.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from facewash.robot.transforms import check_pose, is_rigid

CAPTURE_FORMAT = "facewash.capture/1"
TRUTH_FORMAT = "facewash.truth/1"
ANCHOR_NAMES = ("left", "front", "right")

__all__ = [
    "CAPTURE_FORMAT",
    "TRUTH_FORMAT",
    "ANCHOR_NAMES",
    "CaptureError",
    "CameraIntrinsics",
    "CaptureFrame",
    "Capture",
    "Truth",
    "load_capture",
    "load_truth",
    "CaptureWriter",
    "write_truth",
    "ensure_empty_dir",
    "OutputExistsError",
]


class CaptureError(ValueError):
    """A capture (or truth file) is missing, malformed or inconsistent. The message names the
    file and the field."""


class OutputExistsError(FileExistsError, ValueError):
    """An output folder already holds files; nothing was written or overwritten."""


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the colour camera (pixels), OpenCV pixel convention.

    ``depth_scale`` is metres per depth unit; ``distortion`` Brown-Conrady (k1, k2, p1, p2, k3).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float = 0.001
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def K(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_json(cls, cam: dict[str, Any]) -> CameraIntrinsics:
        """From the ``camera`` object of the formats (KeyError/TypeError/ValueError if bad)."""
        return cls(
            int(cam["width"]),
            int(cam["height"]),
            float(cam["fx"]),
            float(cam["fy"]),
            float(cam["cx"]),
            float(cam["cy"]),
            float(cam.get("depth_scale", 0.001)),
            tuple(float(v) for v in cam.get("distortion", [0.0] * 5)),
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "depth_scale": self.depth_scale,
            "distortion": list(self.distortion),
        }


def d435_color_640x480() -> CameraIntrinsics:
    """Typical D435 colour intrinsics at 640x480 (see realman_rm65.md section 4)."""
    return CameraIntrinsics(640, 480, 615.0, 615.0, 320.0, 240.0)


@dataclass
class CaptureFrame:
    """One frame of a capture. ``X_BE`` is the flange pose the arm reported (4x4, m)."""

    index: int
    color_path: Path
    depth_path: Path
    t: float
    X_BE: np.ndarray
    q: np.ndarray | None = None
    anchor: str | None = None


@dataclass
class Capture:
    """A loaded, validated capture. ``X_EC`` is the hand-eye transform (camera in flange)."""

    root: Path
    camera: CameraIntrinsics
    X_EC: np.ndarray
    frames: list[CaptureFrame]
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def json_path(self) -> Path:
        return self.root / "capture.json"

    def anchors(self) -> dict[str, CaptureFrame]:
        """The three anchor frames by name (left, front, right)."""
        return {f.anchor: f for f in self.frames if f.anchor is not None}

    def load_color(self, frame: CaptureFrame) -> np.ndarray:
        """RGB image (H, W, 3) uint8 of a frame."""
        img = cv2.imread(str(frame.color_path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise CaptureError(
                f"{frame.color_path}: cannot read colour image (frame {frame.index})"
            )
        if img.ndim != 3 or img.shape[2] not in (3, 4) or img.dtype != np.uint8:
            raise CaptureError(
                f"{frame.color_path}: colour image of frame {frame.index} must be 8-bit RGB, "
                f"got shape {img.shape} dtype {img.dtype}"
            )
        img = cv2.cvtColor(img[:, :, :3], cv2.COLOR_BGR2RGB)
        self._check_size(frame.color_path, frame.index, img.shape[:2])
        return img

    def load_depth_raw(self, frame: CaptureFrame) -> np.ndarray:
        """Raw 16-bit depth (H, W) uint16 of a frame (0 = no data)."""
        d = cv2.imread(str(frame.depth_path), cv2.IMREAD_UNCHANGED)
        if d is None:
            raise CaptureError(f"{frame.depth_path}: cannot read depth image (frame {frame.index})")
        if d.ndim != 2 or d.dtype != np.uint16:
            raise CaptureError(
                f"{frame.depth_path}: depth of frame {frame.index} must be single-channel 16-bit, "
                f"got shape {d.shape} dtype {d.dtype}"
            )
        self._check_size(frame.depth_path, frame.index, d.shape)
        return d

    def load_depth(self, frame: CaptureFrame) -> np.ndarray:
        """Depth in metres (H, W) float32, NaN where there is no data."""
        d = self.load_depth_raw(frame).astype(np.float32) * np.float32(self.camera.depth_scale)
        d[d == 0] = np.nan
        return d

    def _check_size(self, path: Path, index: int, hw: tuple[int, ...]) -> None:
        if tuple(hw) != (self.camera.height, self.camera.width):
            raise CaptureError(
                f"{path}: frame {index} is {hw[1]}x{hw[0]}, but capture.json camera says "
                f"{self.camera.width}x{self.camera.height}"
            )


def _pose(value: Any, where: str, tol: float = 1e-4) -> np.ndarray:
    return check_pose(value, where, tol, CaptureError)


def _number(d: dict[str, Any], key: str, where: str, positive: bool = False) -> float:
    if key not in d:
        raise CaptureError(f"{where}: missing field '{key}'")
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CaptureError(f"{where}: field '{key}' must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise CaptureError(f"{where}: field '{key}' must be positive, got {v!r}")
    return float(v)


def _read_capture_json(path: Path) -> tuple[Path, Path, dict[str, Any]]:
    """The capture folder, its ``capture.json`` path and the parsed JSON (format checked)."""
    root = path.parent if path.name == "capture.json" else path
    jpath = root / "capture.json"
    if not root.is_dir():
        raise CaptureError(f"{root}: capture directory does not exist")
    if not jpath.is_file():
        raise CaptureError(f"{jpath}: missing (a capture directory holds capture.json)")
    try:
        raw = json.loads(jpath.read_text())
    except json.JSONDecodeError as e:
        raise CaptureError(f"{jpath}: not valid JSON ({e})") from None
    if not isinstance(raw, dict):
        raise CaptureError(f"{jpath}: top level must be a JSON object")
    fmt = raw.get("format")
    if fmt != CAPTURE_FORMAT:
        raise CaptureError(f"{jpath}: field 'format' must be '{CAPTURE_FORMAT}', got {fmt!r}")
    return root, jpath, raw


def _parse_camera(raw: dict[str, Any], jpath: Path) -> CameraIntrinsics:
    """The ``camera`` object of capture.json (px; depth_scale m per count)."""
    cam = raw.get("camera")
    if not isinstance(cam, dict):
        raise CaptureError(f"{jpath}: missing object 'camera'")
    w = "camera"
    width, height = _number(cam, "width", f"{jpath}: {w}"), _number(cam, "height", f"{jpath}: {w}")
    if width != int(width) or height != int(height) or width <= 0 or height <= 0:
        raise CaptureError(f"{jpath}: camera width/height must be positive integers")
    dist = cam.get("distortion", [0, 0, 0, 0, 0])
    if not isinstance(dist, list) or len(dist) != 5:
        raise CaptureError(
            f"{jpath}: camera.distortion must be a list of 5 numbers (k1 k2 p1 p2 k3)"
        )
    return CameraIntrinsics(
        width=int(width),
        height=int(height),
        fx=_number(cam, "fx", f"{jpath}: {w}", positive=True),
        fy=_number(cam, "fy", f"{jpath}: {w}", positive=True),
        cx=_number(cam, "cx", f"{jpath}: {w}"),
        cy=_number(cam, "cy", f"{jpath}: {w}"),
        depth_scale=_number(cam, "depth_scale", f"{jpath}: {w}", positive=True),
        distortion=tuple(float(x) for x in dist),
    )


def _inside(root: Path, rel: str, where: str, key: str) -> Path:
    """The image file ``rel`` of a frame: a path relative to the capture folder ``root`` that
    stays inside it (no absolute path, no ``..`` out of it; a symbolic link placed in the
    folder is the user's own and may point anywhere) and names a regular file."""
    parts = Path(os.path.normpath(rel)).parts
    if Path(rel).is_absolute() or (parts and parts[0] == ".."):
        raise CaptureError(
            f"{where}: path {rel!r} leaves the capture folder {root} (image paths are "
            "relative to capture.json and stay inside its folder)"
        )
    p = root / rel
    if not p.exists():
        raise CaptureError(f"{where}: {key} image {p} does not exist")
    if not p.is_file():
        target = f" (a link to {p.resolve()})" if p.is_symlink() else ""
        raise CaptureError(f"{where}: {key} image {p} is not a regular file{target}")
    return p


def _check_plausible_camera(cam: CameraIntrinsics, jpath: Path) -> None:
    """Refuse intrinsics that disagree with the image size: a principal point outside the
    image, or a field of view no RGB-D camera has (20-150 deg; the D435's colour ~69 deg)."""
    for name, c, size in (("cx", cam.cx, cam.width), ("cy", cam.cy, cam.height)):
        if not (0.0 <= c <= size - 1):
            raise CaptureError(
                f"{jpath}: camera.{name}={c} px lies outside the {cam.width}x{cam.height} image"
            )
    for name, f, size in (("fx", cam.fx, cam.width), ("fy", cam.fy, cam.height)):
        fov = math.degrees(2.0 * math.atan(size / (2.0 * f)))
        if not (20.0 <= fov <= 150.0):
            raise CaptureError(
                f"{jpath}: camera.{name}={f} px gives a {fov:.0f} deg field of view over "
                f"{size} px (expected 20-150 deg): check the intrinsics against the images"
            )


def _check_poses_move(frames: list[CaptureFrame], jpath: Path) -> None:
    """Refuse a capture whose reported flange poses do not move (a surround capture spans
    tens of centimetres): every frames[i].T_base_flange within 1 mm / 0.5 deg of frame 0."""
    X0 = frames[0].X_BE
    for f in frames[1:]:
        d = float(np.linalg.norm(f.X_BE[:3, 3] - X0[:3, 3]))
        c = float(np.clip((np.trace(X0[:3, :3].T @ f.X_BE[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
        if d > 0.001 or math.degrees(math.acos(c)) > 0.5:
            return
    raise CaptureError(
        f"{jpath}: frames[*].T_base_flange: all {len(frames)} frames report the same flange "
        "pose; a surround capture moves the camera around the face (are the poses recorded?)"
    )


def _parse_frame(
    fr: Any, i: int, root: Path, where: str, t_prev: float, anchors: dict[str, int]
) -> CaptureFrame:
    """Frame ``i`` of capture.json: image files, time (s, not before ``t_prev``), flange pose,
    optional joints (rad) and anchor (recorded in ``anchors``, which must not hold it yet)."""
    if not isinstance(fr, dict):
        raise CaptureError(f"{where}: must be an object")
    for key in ("color", "depth"):
        if not isinstance(fr.get(key), str):
            raise CaptureError(f"{where}: missing image path '{key}'")
    color_path = _inside(root, fr["color"], f"{where}.color", "color")
    depth_path = _inside(root, fr["depth"], f"{where}.depth", "depth")
    t = _number(fr, "t", where)
    if t < t_prev:
        raise CaptureError(f"{where}: time 't'={t} goes backwards (frames must be in order)")
    if "T_base_flange" not in fr:
        raise CaptureError(f"{where}: missing field 'T_base_flange'")
    X_BE = _pose(fr["T_base_flange"], f"{where}.T_base_flange")
    q = None
    if fr.get("q") is not None:
        q = np.array(fr["q"], dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise CaptureError(f"{where}: field 'q' must hold 6 finite joint angles (rad)")
    anchor = fr.get("anchor")
    if anchor is not None:
        if anchor not in ANCHOR_NAMES:
            raise CaptureError(
                f"{where}: anchor must be one of {ANCHOR_NAMES} or null, got {anchor!r}"
            )
        if anchor in anchors:
            raise CaptureError(
                f"{where}: duplicate anchor '{anchor}' (also frames[{anchors[anchor]}])"
            )
        anchors[anchor] = i
    return CaptureFrame(i, color_path, depth_path, t, X_BE, q, anchor)


def _parse_frames(raw: dict[str, Any], root: Path, jpath: Path) -> list[CaptureFrame]:
    """Every frame of capture.json, in time order, with one anchor each of left/front/right."""
    frames_raw = raw.get("frames")
    if not isinstance(frames_raw, list) or not frames_raw:
        raise CaptureError(f"{jpath}: field 'frames' must be a non-empty list")
    frames: list[CaptureFrame] = []
    anchors: dict[str, int] = {}
    t_prev = -math.inf
    for i, fr in enumerate(frames_raw):
        frames.append(_parse_frame(fr, i, root, f"{jpath}: frames[{i}]", t_prev, anchors))
        t_prev = frames[-1].t
    missing = [a for a in ANCHOR_NAMES if a not in anchors]
    if missing:
        raise CaptureError(
            f"{jpath}: no frame marked as anchor {missing} (need left, front, right)"
        )
    return frames


def load_capture(path: str | Path, check_images: bool = True) -> Capture:
    """Load and validate a capture directory (or its ``capture.json``).

    Checks the format tag, camera fields, hand-eye transform, every frame's fields and pose
    rigidity, that the image files exist, exactly one anchor each of left/front/right, and (if
    ``check_images``) every image's size and bit depth. Raises ``CaptureError`` naming the
    file and field of the first problem.
    """
    # capture.json and its format tag.
    root, jpath, raw = _read_capture_json(Path(path))
    # The camera and the hand-eye transform.
    camera = _parse_camera(raw, jpath)
    _check_plausible_camera(camera, jpath)
    if "T_flange_camera" not in raw:
        raise CaptureError(f"{jpath}: missing field 'T_flange_camera' (the hand-eye transform)")
    X_EC = _pose(raw["T_flange_camera"], f"{jpath}: T_flange_camera")
    # The frames.
    frames = _parse_frames(raw, root, jpath)
    if len(frames) > 1:
        _check_poses_move(frames, jpath)
    capture = Capture(root=root, camera=camera, X_EC=X_EC, frames=frames, raw=raw)
    # Every image's size and bit depth.
    if check_images:
        for f in frames:
            capture.load_color(f)
            capture.load_depth_raw(f)
    return capture


@dataclass
class Truth:
    """Ground truth of a simulated capture: head pose, landmark positions, true mesh."""

    X_BH: np.ndarray
    landmarks_B: np.ndarray  # (468, 3) m
    mesh_path: Path
    raw: dict[str, Any] = field(default_factory=dict)


def load_truth(path: str | Path) -> Truth:
    """Load ``truth.json`` from a capture directory (or the file itself)."""
    path = Path(path)
    jpath = path / "truth.json" if path.is_dir() else path
    if not jpath.is_file():
        raise CaptureError(f"{jpath}: missing (only simulated captures carry ground truth)")
    try:
        raw = json.loads(jpath.read_text())
    except json.JSONDecodeError as e:
        raise CaptureError(f"{jpath}: not valid JSON ({e})") from None
    if not isinstance(raw, dict) or raw.get("format") != TRUTH_FORMAT:
        raise CaptureError(f"{jpath}: field 'format' must be '{TRUTH_FORMAT}'")
    X_BH = _pose(raw.get("T_base_head"), f"{jpath}: T_base_head")
    lm = np.array(raw.get("landmarks_base"), dtype=float)
    if lm.shape != (468, 3):
        raise CaptureError(f"{jpath}: landmarks_base must be 468 x 3, got {lm.shape}")
    mesh = jpath.parent / str(raw.get("mesh", ""))
    if not mesh.is_file():
        raise CaptureError(f"{jpath}: mesh file {mesh} does not exist")
    return Truth(X_BH=X_BH, landmarks_B=lm, mesh_path=mesh, raw=raw)


def ensure_empty_dir(path: Path, what: str = "output", overwrite: bool = False) -> Path:
    """Create ``path`` or accept it if empty; refuse a non-empty folder unless ``overwrite``.

    Nothing is ever deleted here: with ``overwrite`` the files are replaced one by one as they
    are written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputExistsError(f"{path}: {what} path exists and is not a folder")
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise OutputExistsError(
            f"{path}: {what} folder is not empty; choose a new folder (nothing was overwritten)"
        )
    path.mkdir(parents=True, exist_ok=True)
    return path


def _as_list(X: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(X)]


class CaptureWriter:
    """Write a capture frame by frame (images go to disk at once, so memory stays flat).

    >>> w = CaptureWriter(out, camera, X_EC)            # doctest: +SKIP
    >>> w.add(rgb_u8, depth_u16, t, X_BE, q, anchor)   # doctest: +SKIP
    >>> w.close(extra={"source": "sim"})               # doctest: +SKIP
    """

    def __init__(
        self, root: str | Path, camera: CameraIntrinsics, X_EC: np.ndarray, overwrite: bool = False
    ) -> None:
        if not is_rigid(np.asarray(X_EC, float)):
            raise ValueError("CaptureWriter: X_EC must be a rigid 4x4 transform")
        self.root = ensure_empty_dir(Path(root), "capture", overwrite)
        (self.root / "color").mkdir(exist_ok=True)
        (self.root / "depth").mkdir(exist_ok=True)
        self.camera = camera
        self.X_EC = np.asarray(X_EC, float)
        self.frames: list[dict[str, Any]] = []

    def add(
        self,
        color: np.ndarray,
        depth: np.ndarray,
        t: float,
        X_BE: np.ndarray,
        q: np.ndarray | None = None,
        anchor: str | None = None,
    ) -> int:
        """Append a frame: ``color`` (H,W,3) uint8 RGB, ``depth`` (H,W) uint16 in depth units,
        ``t`` s, ``X_BE`` the reported flange pose, ``q`` joints (rad), ``anchor`` name or None.
        Returns the frame index."""
        i = len(self.frames)
        H, W = self.camera.height, self.camera.width
        if color.shape != (H, W, 3) or color.dtype != np.uint8:
            raise ValueError(f"frame {i}: color must be ({H},{W},3) uint8, got {color.shape}")
        if depth.shape != (H, W) or depth.dtype != np.uint16:
            raise ValueError(f"frame {i}: depth must be ({H},{W}) uint16, got {depth.shape}")
        if not is_rigid(np.asarray(X_BE, float)):
            raise ValueError(f"frame {i}: X_BE is not a rigid transform")
        if anchor is not None and anchor not in ANCHOR_NAMES:
            raise ValueError(f"frame {i}: anchor must be one of {ANCHOR_NAMES}")
        name = f"{i:06d}.png"
        cv2.imwrite(str(self.root / "color" / name), cv2.cvtColor(color, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(self.root / "depth" / name), depth)
        self.frames.append(
            {
                "color": f"color/{name}",
                "depth": f"depth/{name}",
                "t": float(t),
                "q": None if q is None else [float(v) for v in q],
                "T_base_flange": _as_list(X_BE),
                "anchor": anchor,
            }
        )
        return i

    def close(self, extra: dict[str, Any] | None = None) -> Path:
        """Write ``capture.json`` (with optional extra top-level fields); returns its path."""
        doc: dict[str, Any] = {
            "format": CAPTURE_FORMAT,
            "camera": self.camera.to_json(),
            "T_flange_camera": _as_list(self.X_EC),
            "frames": self.frames,
        }
        if extra:
            for k, v in extra.items():
                if k in doc:
                    raise ValueError(
                        f"capture.json: extra field '{k}' would replace a format field"
                    )
                doc[k] = v
        path = self.root / "capture.json"
        path.write_text(json.dumps(doc, indent=1))
        return path


def write_truth(
    root: str | Path, X_BH: np.ndarray, landmarks_B: np.ndarray, mesh: str, **extra: Any
) -> Path:
    """Write ``truth.json`` next to ``capture.json``; ``mesh`` is the OBJ path relative to it."""
    lm = np.asarray(landmarks_B, float)
    if lm.shape != (468, 3):
        raise ValueError(f"truth: landmarks_B must be (468, 3), got {lm.shape}")
    doc = {
        "format": TRUTH_FORMAT,
        "T_base_head": _as_list(X_BH),
        "landmarks_base": _as_list(lm),
        "mesh": mesh,
        **extra,
    }
    path = Path(root) / "truth.json"
    path.write_text(json.dumps(doc, indent=1))
    return path
