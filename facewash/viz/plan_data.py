"""Load a plan directory (``shared/spec/formats.md``) into arrays for figures and scenes.

Only the public format is read: ``plan.json``, ``face.ply``, ``landmarks.json``,
``regions.json``, ``regions/*.ply`` (and ``regions/anatomical/*.ply`` when present) and
``trajectories/NAME.csv``. Poses are 4x4 ``X_BT`` in the base frame {B} (m), joints rad.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d

from facewash.hardware.plan_file import read_trajectory_csv
from facewash.io.recon_io import read_cloud, read_landmarks
from facewash.robot.transforms import from_quat_wxyz

__all__ = [
    "PlanDataError",
    "Trajectory",
    "PlanData",
    "read_trajectory",
    "read_points",
    "region_meta",
    "load_plan_dir",
]


class PlanDataError(ValueError):
    """A plan directory file is missing or malformed (names the file and field)."""


@dataclass
class Trajectory:
    """One region trajectory: ``t`` (N,) s, ``X_BT`` (N, 4, 4) tool poses in {B}, ``Q`` (N, 6)
    joints (rad), as stored in ``trajectories/NAME.csv``."""

    name: str
    t: np.ndarray
    X_BT: np.ndarray
    Q: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0


@dataclass
class PlanData:
    """Everything a plan directory holds, as arrays (see the module doc)."""

    root: Path
    meta: dict[str, Any]
    cloud_B: np.ndarray
    normals_B: np.ndarray
    colors: np.ndarray
    landmarks_B: np.ndarray
    landmark_view: list[str | None]
    regions_doc: dict[str, Any]
    cleaning: dict[str, np.ndarray]
    anatomical: dict[str, np.ndarray]
    trajectories: dict[str, Trajectory] = field(default_factory=dict)

    @property
    def method(self) -> str:
        return str(self.meta.get("method", self.meta.get("parameters", {}).get("method", "?")))

    @property
    def valid(self) -> bool:
        return self.meta.get("valid") is True

    def region_meta(self) -> dict[str, dict[str, Any]]:
        return region_meta(self.meta)


def read_trajectory(path: str | Path, name: str | None = None) -> Trajectory:
    """Read ``trajectories/NAME.csv`` into a :class:`Trajectory` (poses rebuilt from the
    position and w-x-y-z quaternion columns)."""
    try:
        rt = read_trajectory_csv(Path(path), name)
    except ValueError as e:
        raise PlanDataError(str(e)) from e
    X = np.tile(np.eye(4), (len(rt.t), 1, 1))
    X[:, :3, 3] = rt.p_BT
    for i, q in enumerate(rt.quat_BT):
        n = np.linalg.norm(q)
        if not (0.9 < n < 1.1):
            raise PlanDataError(f"{path}: row {i + 1}: quaternion norm {n:.3f} is not 1")
        X[i, :3, :3] = from_quat_wxyz(q / n)
    return Trajectory(rt.name, rt.t.copy(), X, rt.q.copy())


def read_points(path: str | Path) -> np.ndarray:
    """Points (N, 3) of a PLY file (m)."""
    path = Path(path)
    if not path.is_file():
        raise PlanDataError(f"{path}: missing")
    pc = o3d.io.read_point_cloud(str(path))
    p = np.asarray(pc.points).copy()
    if len(p) == 0:
        raise PlanDataError(f"{path}: no points")
    return p


def region_meta(meta: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``plan.json`` per-region entries keyed by region name (``regions`` as a dict or a list
    of objects with ``name``)."""
    regs = meta.get("regions")
    if isinstance(regs, dict):
        return {str(k): v for k, v in regs.items() if isinstance(v, dict)}
    if isinstance(regs, list):
        out = {}
        for r in regs:
            if isinstance(r, dict) and ("key" in r or "name" in r):
                out[str(r.get("key", r.get("name")))] = r
        return out
    return {}


def _region_points(root: Path, doc: dict[str, Any], group: str) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for i, r in enumerate(doc.get(group, []) or []):
        if not isinstance(r, dict) or "name" not in r:
            raise PlanDataError(f"{root / 'regions.json'}: {group}[{i}] has no 'name'")
        key = r.get("key") or (f"{r['side']}_{r['name']}" if r.get("side") else r["name"])
        ply = r.get("ply") or (f"regions/{key}.ply" if group == "cleaning" else None)
        if ply and (root / ply).is_file():
            out[key] = read_points(root / ply)
    return out


def load_plan_dir(root: str | Path) -> PlanData:
    """Load a plan directory; raises :class:`PlanDataError` naming the missing/bad file."""
    root = Path(root)
    pj = root / "plan.json"
    if not pj.is_file():
        raise PlanDataError(f"{pj}: no plan.json (not a plan directory)")
    try:
        meta = json.loads(pj.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise PlanDataError(f"{pj}: not valid JSON ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != "facewash.plan/1":
        raise PlanDataError(f"{pj}: field 'format' must be 'facewash.plan/1'")
    try:
        P, N, C = read_cloud(root / "face.ply")
        L, view = read_landmarks(root / "landmarks.json")
    except ValueError as e:
        raise PlanDataError(str(e)) from e
    rj = root / "regions.json"
    if not rj.is_file():
        raise PlanDataError(f"{rj}: missing")
    try:
        rdoc = json.loads(rj.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise PlanDataError(f"{rj}: not valid JSON ({e})") from None
    cleaning = _region_points(root, rdoc, "cleaning")
    anatomical = _region_points(root, rdoc, "anatomical")
    trajs: dict[str, Trajectory] = {}
    tdir = root / "trajectories"
    order = list(region_meta(meta)) or [r.get("key", r.get("name")) for r in rdoc["cleaning"]]
    files = {p.stem: p for p in sorted(tdir.glob("*.csv"))} if tdir.is_dir() else {}
    for name in [n for n in order if n in files] + [n for n in files if n not in order]:
        trajs[name] = read_trajectory(files[name], name)
    return PlanData(root, meta, P, N, C, L, view, rdoc, cleaning, anatomical, trajs)
