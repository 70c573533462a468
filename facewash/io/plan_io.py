"""The plan directory (``facewash.plan/1``): plan.json, trajectories/NAME.csv and what they cite.

See ``shared/spec/formats.md`` ("Plan directory"). ``trajectories/NAME.csv`` has the header
``t,x,y,z,qw,qx,qy,qz,j1,j2,j3,j4,j5,j6``: time (s) from the region start, the TCP position (m)
and unit quaternion (w, x, y, z) in the base frame {B}, and the joints (rad) that realise it with
the plan's tool; the pose columns are forward kinematics of the joint columns. ``plan.json``
carries the format, version, parameters, the tool (``T_flange_tool`` 4x4 row-major, brush
radius), the SHA-256 of ``capture.json``, per-region metrics and validity, the top-level
``valid`` and ``files``: relative path -> SHA-256 of every other file written.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from facewash.robot.transforms import quat_wxyz

__all__ = [
    "PLAN_FORMAT",
    "CSV_HEADER",
    "PlanWriteError",
    "sha256_file",
    "jsonable",
    "write_trajectory_csv",
    "read_trajectory_csv",
    "write_plan_json",
    "hash_files",
    "SESSION_HEADER",
    "write_session_csv",
    "read_session_csv",
]

PLAN_FORMAT = "facewash.plan/1"
CSV_HEADER = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "j1", "j2", "j3", "j4", "j5", "j6")
# session.csv: the trajectory columns plus the region key of each row (or "transit").
SESSION_HEADER = (*CSV_HEADER, "region")


class PlanWriteError(ValueError):
    """A plan cannot be written (names the file or field)."""


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def jsonable(x: Any) -> Any:
    """``x`` with numpy types turned into Python ones and non-finite floats into None."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, Path):
        return str(x)
    return x


def _continuous_quats(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (N,4) w x y z of rotations (N,3,3), sign-continuous along the path."""
    q = np.stack([quat_wxyz(r) for r in R])
    for i in range(1, len(q)):
        if q[i] @ q[i - 1] < 0:
            q[i] = -q[i]
    return q


def write_trajectory_csv(path: str | Path, t: np.ndarray, X_BT: np.ndarray, Q: np.ndarray) -> Path:
    """Write one region's trajectory: times (N,) s, tool poses (N,4,4) in {B}, joints (N,6)."""
    path = Path(path)
    t = np.asarray(t, dtype=float)
    X = np.asarray(X_BT, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = len(t)
    if X.shape != (n, 4, 4) or Q.shape != (n, 6):
        raise PlanWriteError(
            f"{path}: need t (N,), X_BT (N,4,4), Q (N,6); got {X.shape}, {Q.shape}"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(X)) and np.all(np.isfinite(Q))):
        raise PlanWriteError(f"{path}: trajectory has non-finite values")
    quat = _continuous_quats(X[:, :3, :3])
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(CSV_HEADER)
        for i in range(n):
            row = [t[i], *X[i, :3, 3], *quat[i], *Q[i]]
            w.writerow([f"{v:.9g}" for v in row])
    return path


def read_trajectory_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read ``trajectories/NAME.csv`` -> (t (N,), p_BT (N,3), quat_wxyz (N,4), Q (N,6)) packed
    as (t, pose columns (N,7), Q)."""
    path = Path(path)
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0]) != CSV_HEADER:
        raise PlanWriteError(f"{path}: header must be {','.join(CSV_HEADER)}")
    a = np.array([[float(v) for v in r] for r in rows[1:] if r])
    return a[:, 0], a[:, 1:8], a[:, 8:]


def hash_files(root: Path, paths: list[Path]) -> dict[str, str]:
    """``{relative posix path: sha256}`` for files under ``root``."""
    out = {}
    for p in sorted(set(Path(x) for x in paths)):
        out[p.resolve().relative_to(root.resolve()).as_posix()] = sha256_file(p)
    return out


def write_plan_json(path: str | Path, doc: dict[str, Any]) -> Path:
    """Write ``plan.json`` (``format`` and ``created`` added when missing)."""
    path = Path(path)
    doc = dict(doc)
    doc.setdefault("format", PLAN_FORMAT)
    doc.setdefault("created", datetime.now(UTC).isoformat(timespec="seconds"))
    path.write_text(json.dumps(jsonable(doc), indent=1, allow_nan=False))
    return path


def write_session_csv(
    path: str | Path, t: np.ndarray, X_BT: np.ndarray, Q: np.ndarray, region: np.ndarray
) -> Path:
    """Write ``session.csv``: the trajectory columns of :func:`write_trajectory_csv` (t s from
    the session's start, TCP pose in {B}, joints rad) plus ``region``, the cleaning region key
    of each row or ``transit``."""
    path = Path(path)
    t = np.asarray(t, dtype=float)
    X = np.asarray(X_BT, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = len(t)
    if X.shape != (n, 4, 4) or Q.shape != (n, 6) or len(region) != n:
        raise PlanWriteError(
            f"{path}: need t (N,), X_BT (N,4,4), Q (N,6), region (N,); got {X.shape}, "
            f"{Q.shape}, {len(region)}"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(X)) and np.all(np.isfinite(Q))):
        raise PlanWriteError(f"{path}: session trajectory has non-finite values")
    bad = [str(r) for r in region if not str(r) or "," in str(r)]
    if bad:
        raise PlanWriteError(f"{path}: region names must be non-empty without commas: {bad[0]!r}")
    quat = _continuous_quats(X[:, :3, :3])
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(SESSION_HEADER)
        for i in range(n):
            row = [t[i], *X[i, :3, 3], *quat[i], *Q[i]]
            w.writerow([f"{v:.9g}" for v in row] + [str(region[i])])
    return path


def read_session_csv(
    path: str | Path,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Read ``session.csv`` -> (t (N,) s, pose columns (N,7) x y z qw qx qy qz, Q (N,6) rad,
    region (N,) str). Raises :class:`PlanWriteError` naming the file on a wrong header, and
    ValueError naming the file and row on a malformed row."""
    path = Path(path)
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0]) != SESSION_HEADER:
        raise PlanWriteError(f"{path}: header must be {','.join(SESSION_HEADER)}")
    vals, region = [], []
    for i, r in enumerate(rows[1:]):
        if not r:
            continue
        if len(r) != len(SESSION_HEADER):
            raise ValueError(f"{path}: data row {i + 1} has {len(r)} columns, expected 15")
        try:
            vals.append([float(v) for v in r[:-1]])
        except ValueError as e:
            raise ValueError(f"{path}: data row {i + 1}: {e}") from e
        region.append(r[-1])
    a = np.array(vals, dtype=float).reshape(-1, 14)
    return a[:, 0], a[:, 1:8], a[:, 8:], region
