"""Reading and checking a plan directory before it goes near the arm.

Format: ``shared/spec/formats.md`` ("Plan directory"); the CSV reader/writer and the SHA-256
are :mod:`facewash.io.plan_io`'s, only the safety checks live here. Checked here: ``plan.json``
parses, has ``format`` facewash.plan/1 and ``valid: true`` (with an explicit list of regions:
each selected region's ``valid: true`` instead, so the valid regions of a partly failed plan can
run); every file listed in ``files`` (relative path
-> SHA-256) is unchanged, and every trajectory to run is listed; ``tool.T_flange_tool`` is a
rigid 4x4; each ``trajectories/NAME.csv`` has the documented header, increasing times, finite
values, joints inside the limits, joint speeds within the arm's limits and within the
``movej_canfd`` 180 deg/s rule, and pose columns that agree with FK of the joints with the
plan's tool. Units: s, m, rad; poses in {B}.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

from facewash.io import plan_io
from facewash.io.plan_digest import PlanDigestError, check_plan_digest, write_plan_digest
from facewash.io.plan_io import CSV_HEADER, sha256_file
from facewash.robot import rm65
from facewash.robot.kinematics import fk_flange_batch
from facewash.robot.transforms import from_quat_wxyz, is_rigid

__all__ = [
    "PlanRefused",
    "RegionTrajectory",
    "LoadedPlan",
    "CSV_HEADER",
    "sha256_file",
    "load_plan",
    "read_trajectory_csv",
    "check_trajectory",
    "write_joint_plan",
]


class PlanRefused(ValueError):
    """The plan must not be executed; the message names the file and field at fault."""


@dataclass(frozen=True)
class RegionTrajectory:
    """One region's trajectory. ``t`` (N,) s from the region start; ``p_BT`` (N,3) m;
    ``quat_BT`` (N,4) w x y z; ``q`` (N,6) rad. Row 0 is the approach stand-off, row N-1 the
    retreat stand-off."""

    name: str
    path: Path
    t: np.ndarray
    p_BT: np.ndarray
    quat_BT: np.ndarray
    q: np.ndarray
    # the region key (or "transit") of each row: a whole-face session only
    labels: tuple[str, ...] | None = None

    @property
    def duration(self) -> float:
        """Duration (s)."""
        return float(self.t[-1] - self.t[0])


@dataclass(frozen=True)
class LoadedPlan:
    """A checked plan: ``meta`` (plan.json), ``X_ET`` (4x4, tool in flange, m), trajectories."""

    root: Path
    meta: dict
    X_ET: np.ndarray
    brush_radius: float
    trajectories: dict[str, RegionTrajectory]
    digest_ok: bool = False  # plan.sha256 present and matching


def read_trajectory_csv(path: Path, name: str | None = None) -> RegionTrajectory:
    """Parse ``trajectories/NAME.csv`` (header ``t,x,y,z,qw,qx,qy,qz,j1..j6``) with
    :func:`facewash.io.plan_io.read_trajectory_csv`; raise :class:`PlanRefused` naming the file
    on an unreadable file, a wrong header or column count, a non-numeric or non-finite value or
    fewer than 2 samples. Units: s, m, rad; poses in {B}."""
    path = Path(path)
    try:
        t, pose, q = plan_io.read_trajectory_csv(path)
    except OSError as e:
        raise PlanRefused(f"{path}: cannot read trajectory: {e}") from e
    except plan_io.PlanWriteError as e:  # the header
        raise PlanRefused(str(e)) from e
    except (ValueError, IndexError) as e:  # non-numeric, ragged rows, no data rows
        raise PlanRefused(
            f"{path}: expected {len(CSV_HEADER)} numeric columns per data row ({e})"
        ) from e
    if pose.shape[1] != 7 or q.shape[1] != 6:
        raise PlanRefused(
            f"{path}: expected {len(CSV_HEADER)} columns, got {1 + pose.shape[1] + q.shape[1]}"
        )
    if len(t) < 2:
        raise PlanRefused(f"{path}: needs at least 2 samples (approach and retreat), got {len(t)}")
    a = np.column_stack([t, pose, q])
    if not np.all(np.isfinite(a)):
        r = int(np.nonzero(~np.all(np.isfinite(a), axis=1))[0][0])
        raise PlanRefused(f"{path}: non-finite value in data row {r + 1}")
    return RegionTrajectory(
        name=name or path.stem, path=path, t=a[:, 0], p_BT=a[:, 1:4], quat_BT=a[:, 4:8], q=a[:, 8:]
    )


def check_trajectory(
    tr: RegionTrajectory,
    X_ET: np.ndarray,
    fk_tol_p: float = 1e-3,
    fk_tol_r: float = 1e-2,
    speed_margin: float = 1.0,
) -> None:
    """Raise PlanRefused unless ``tr`` is safe to stream (see module docstring).

    ``fk_tol_p`` (m) / ``fk_tol_r`` (rad): allowed disagreement of the pose columns with FK of
    the joints; ``speed_margin`` scales the speed limits (1 = the limits themselves).
    """
    where = f"{tr.path}"
    dt = np.diff(tr.t)
    if np.any(dt <= 0):
        r = int(np.nonzero(dt <= 0)[0][0])
        raise PlanRefused(f"{where}: column t not strictly increasing at data row {r + 2}")
    low = np.nonzero(np.any(tr.q < rm65.Q_LOWER, axis=1) | np.any(tr.q > rm65.Q_UPPER, axis=1))[0]
    if low.size:
        r = int(low[0])
        raise PlanRefused(
            f"{where}: data row {r + 1} joints {np.rad2deg(tr.q[r]).round(2).tolist()} deg "
            "outside the RM65 joint limits"
        )
    qd = np.abs(np.diff(tr.q, axis=0)) / dt[:, None]
    lim = np.minimum(rm65.QD_MAX, rm65.CANFD_MAX_SPEED) * speed_margin
    bad = np.nonzero(np.any(qd > lim, axis=1))[0]
    if bad.size:
        r = int(bad[0])
        j = int(np.argmax(qd[r] / lim))
        raise PlanRefused(
            f"{where}: joint j{j + 1} speed {np.rad2deg(qd[r, j]):.1f} deg/s between data rows "
            f"{r + 1} and {r + 2} exceeds {np.rad2deg(lim[j]):.0f} deg/s"
        )
    n = np.linalg.norm(tr.quat_BT, axis=1)
    if np.any(np.abs(n - 1) > 1e-3):
        raise PlanRefused(f"{where}: quaternion columns qw..qz are not unit length")
    X_BT = fk_flange_batch(tr.q) @ X_ET
    dp = np.linalg.norm(X_BT[:, :3, 3] - tr.p_BT, axis=1)
    R = np.stack([from_quat_wxyz(qq / np.linalg.norm(qq)) for qq in tr.quat_BT])
    c = (np.einsum("nij,nij->n", R, X_BT[:, :3, :3]) - 1.0) / 2.0
    dr = np.arccos(np.clip(c, -1.0, 1.0))
    if np.max(dp) > fk_tol_p or np.max(dr) > fk_tol_r:
        r = int(np.argmax(dp / fk_tol_p + dr / fk_tol_r))
        raise PlanRefused(
            f"{where}: pose columns disagree with FK of the joints at data row {r + 1} "
            f"({dp[r] * 1000:.2f} mm, {np.rad2deg(dr[r]):.2f} deg)"
        )


def _plan_regions_meta(meta: dict) -> dict[str, dict]:
    regs = meta.get("regions")
    if isinstance(regs, dict):
        return {str(k): v for k, v in regs.items() if isinstance(v, dict)}
    if isinstance(regs, list):
        return {str(r["name"]): r for r in regs if isinstance(r, dict) and "name" in r}
    return {}


def _read_meta(pj: Path) -> dict:
    """plan.json parsed, with ``format`` facewash.plan/1."""
    if not pj.is_file():
        raise PlanRefused(f"{pj}: no plan.json in the plan directory")
    try:
        meta = json.loads(pj.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PlanRefused(f"{pj}: not valid JSON: {e}") from e
    if not isinstance(meta, dict):
        raise PlanRefused(f"{pj}: top level must be an object")
    if meta.get("format") != "facewash.plan/1":
        raise PlanRefused(f"{pj}: field format {meta.get('format')!r}, expected 'facewash.plan/1'")
    return meta


def _read_tool(meta: dict, pj: Path) -> tuple[np.ndarray, float]:
    """``tool.T_flange_tool`` (4x4, m, rigid, within 0.5 m) and ``tool.brush_radius`` (m)."""
    tool = meta.get("tool")
    if not isinstance(tool, dict) or "T_flange_tool" not in tool:
        raise PlanRefused(f"{pj}: field tool.T_flange_tool missing")
    try:
        X_ET = np.array(tool["T_flange_tool"], dtype=float)
    except (TypeError, ValueError) as e:
        raise PlanRefused(f"{pj}: field tool.T_flange_tool is not a 4x4 matrix") from e
    if X_ET.shape != (4, 4) or not is_rigid(X_ET, tol=1e-5) or np.linalg.norm(X_ET[:3, 3]) > 0.5:
        raise PlanRefused(
            f"{pj}: field tool.T_flange_tool is not a rigid 4x4 within 0.5 m of the flange"
        )
    r = tool.get("brush_radius", float("nan"))
    return X_ET, float(r) if isinstance(r, int | float) and not isinstance(r, bool) else np.nan


def _check_files(meta: dict, root: Path, pj: Path, require_hashes: bool) -> dict[str, str]:
    """Every file listed in ``files`` is inside the plan and unchanged; returns the map."""
    files = meta.get("files")
    if files is None and require_hashes:
        raise PlanRefused(f"{pj}: field files (relative path -> sha256) missing; cannot verify")
    files = files or {}
    if not isinstance(files, dict):
        raise PlanRefused(f"{pj}: field files must map relative paths to sha256 strings")
    for rel, digest in files.items():
        pp = PurePosixPath(rel)
        if pp.is_absolute() or ".." in pp.parts:
            raise PlanRefused(f"{pj}: field files entry {rel!r} is not a path inside the plan")
        f = root / pp
        if f.is_symlink() or not f.is_file():
            raise PlanRefused(f"{f}: listed in plan.json files but missing (or a symlink)")
        if sha256_file(f) != str(digest).lower():
            raise PlanRefused(f"{f}: changed since planning (SHA-256 differs from plan.json)")
    return files


def _select_regions(root: Path, regions: list[str] | None) -> list[str]:
    """The regions to run: ``regions`` (each must have a trajectory), default all."""
    tdir = root / "trajectories"
    available = sorted(p.stem for p in tdir.glob("*.csv")) if tdir.is_dir() else []
    if not available:
        raise PlanRefused(f"{tdir}: no trajectories/*.csv in the plan")
    if regions is not None and not regions:
        raise PlanRefused(f"{tdir}: the list of regions to run is empty")
    names = available if regions is None else list(regions)
    unknown = [n for n in names if n not in available]
    if unknown:
        raise PlanRefused(
            f"{tdir}: no trajectory for region(s) {', '.join(unknown)} "
            f"(available: {', '.join(available)})"
        )
    return names


def _check_region_flags(meta: dict, pj: Path, name: str) -> None:
    """The flags can only refuse: a region marked invalid (or not marked valid in a plan
    that is not valid as a whole) does not run. Passing them proves nothing (they are
    re-verified, :mod:`facewash.hardware.plan_verify`)."""
    r_valid = _plan_regions_meta(meta).get(name, {}).get("valid")
    if r_valid is False:
        raise PlanRefused(f"{pj}: field regions.{name}.valid is false")
    if meta.get("valid") is not True and r_valid is not True:
        raise PlanRefused(
            f"{pj}: the plan did not pass validation and field regions.{name}.valid is not "
            f"true ({r_valid!r})"
        )


def load_plan(
    plan_dir: Path,
    regions: list[str] | None = None,
    require_hashes: bool = True,
    fk_tol_p: float = 1e-3,
    fk_tol_r: float = 1e-2,
    require_digest: bool = False,
    session: bool = False,
) -> LoadedPlan:
    """Load and check a plan directory; raise :class:`PlanRefused` (a ValueError) on any problem.

    ``regions``: the cleaning regions to run (default: every ``trajectories/*.csv``; an empty
    list is refused). ``require_digest``: refuse a plan without ``plan.sha256`` (a digest that
    does not match is always refused). ``session``: the whole-face session instead
    (plan.json ``session.file``, one trajectory named ``session``; ``regions`` must be None).
    """
    root = Path(plan_dir)
    pj = root / "plan.json"
    meta = _read_meta(pj)
    if regions is None and meta.get("valid") is not True:
        raise PlanRefused(
            f"{pj}: the plan did not pass validation (field valid={meta.get('valid')!r}); "
            "name the valid regions to run with --regions"
        )
    try:
        digest_ok = check_plan_digest(root, required=require_digest)
    except PlanDigestError as e:
        raise PlanRefused(str(e)) from e
    X_ET, brush_radius = _read_tool(meta, pj)
    files = _check_files(meta, root, pj, require_hashes)
    if session:
        if regions is not None:
            raise PlanRefused(f"{pj}: --session runs the whole session; give no --regions")
        tr = _session_trajectory(meta, root, pj, files, require_hashes)
        check_trajectory(tr, X_ET, fk_tol_p, fk_tol_r)
        return LoadedPlan(root, meta, X_ET, brush_radius, {"session": tr}, digest_ok)
    out: dict[str, RegionTrajectory] = {}
    for n in _select_regions(root, regions):
        rel = f"trajectories/{n}.csv"
        if require_hashes and rel not in files:
            raise PlanRefused(f"{root / rel}: not listed in plan.json files; cannot verify")
        _check_region_flags(meta, pj, n)
        tr = read_trajectory_csv(root / rel, n)
        check_trajectory(tr, X_ET, fk_tol_p, fk_tol_r)
        out[n] = tr
    return LoadedPlan(root, meta, X_ET, brush_radius, out, digest_ok)


def _session_trajectory(
    meta: dict, root: Path, pj: Path, files: dict[str, str], require_hashes: bool
) -> RegionTrajectory:
    """The session trajectory of a plan (plan.json ``session``: its ``file``, listed in
    ``files``, and ``valid`` true; the flag can only refuse, the samples are re-verified)."""
    sess = meta.get("session")
    if not isinstance(sess, dict):
        raise PlanRefused(f"{pj}: no field session (planned without a whole-face session)")
    if sess.get("valid") is not True:
        why = "; ".join(str(f) for f in sess.get("failures", [])) or "no reason given"
        raise PlanRefused(f"{pj}: field session.valid is {sess.get('valid')!r} ({why})")
    rel = sess.get("file")
    if not isinstance(rel, str) or Path(rel).is_absolute() or ".." in Path(rel).parts:
        raise PlanRefused(f"{pj}: field session.file {rel!r} is not a path inside the plan")
    if require_hashes and rel not in files:
        raise PlanRefused(f"{root / rel}: not listed in plan.json files; cannot verify")
    try:
        t, pose, q, labels = plan_io.read_session_csv(root / rel)
    except OSError as e:
        raise PlanRefused(f"{root / rel}: cannot read the session: {e}") from e
    except ValueError as e:  # the header (PlanWriteError) or a malformed row
        raise PlanRefused(str(e)) from e
    a = np.column_stack([t, pose, q])
    if len(t) < 2 or not np.all(np.isfinite(a)):
        raise PlanRefused(f"{root / rel}: needs at least 2 finite samples")
    return RegionTrajectory(
        "session", root / rel, t, pose[:, :3], pose[:, 3:], q, labels=tuple(labels)
    )


def write_joint_plan(
    out_dir: Path,
    paths: dict[str, tuple[np.ndarray, np.ndarray]],
    X_ET: np.ndarray,
    brush_radius: float = 0.02,
    valid: bool = True,
    overwrite: bool = False,
    face_B: np.ndarray | None = None,
    keepouts_B: dict[str, np.ndarray] | None = None,
) -> Path:
    """Write a minimal plan directory from joint paths (for arm bring-up and tests).

    ``paths``: region name -> ``(t (N,) s, q (N,6) rad)``; the pose columns are FK of the
    joints with the tool ``X_ET`` (4x4, m). ``face_B`` (N,3, m, {B}): the head cloud written as
    ``face.ply`` (and ``regions.json`` with ``keepouts_B``, name -> polygon (M,3)), which
    ``facewash execute`` needs to re-verify the clearances; without it the plan is refused by
    execute. ``plan.json`` carries format, ``valid``, the tool, per-region samples/duration and
    the SHA-256 of every file written; ``plan.sha256`` covers plan.json. Refuses a non-empty
    ``out_dir`` unless ``overwrite``. Returns ``out_dir``.
    """
    from facewash import __version__

    out = Path(out_dir)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out}: output folder is not empty (pass overwrite=True)")
    (out / "trajectories").mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    regions: dict[str, dict] = {}
    for name, (t, q) in paths.items():
        t = np.asarray(t, dtype=float)
        q = np.asarray(q, dtype=float)
        X_BT = fk_flange_batch(q) @ np.asarray(X_ET, dtype=float)
        rel = f"trajectories/{name}.csv"
        plan_io.write_trajectory_csv(out / rel, t, X_BT, q)
        files[rel] = sha256_file(out / rel)
        regions[name] = {
            "name": name,
            "samples": int(len(t)),
            "duration": float(t[-1] - t[0]),
            "max_joint_step": float(np.max(np.abs(np.diff(q, axis=0)))) if len(q) > 1 else 0.0,
            "valid": True,
        }
    if face_B is not None:
        files.update(_write_head(out, np.asarray(face_B, dtype=float), keepouts_B or {}))
    meta = {
        "format": "facewash.plan/1",
        "version": __version__,
        "valid": bool(valid),
        "tool": {"T_flange_tool": np.asarray(X_ET, float).tolist(), "brush_radius": brush_radius},
        "regions": regions,
        "files": files,
    }
    (out / "plan.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")
    if (out / "plan.sha256").exists():
        (out / "plan.sha256").unlink()  # overwrite=True: the old digest is stale
    write_plan_digest(out)
    return out


def _write_head(out: Path, face_B: np.ndarray, keepouts_B: dict[str, np.ndarray]) -> dict:
    """``face.ply`` (normals: away from the cloud's centroid) and a ``regions.json`` holding
    only the keep-out polygons; returns their SHA-256 entries."""
    from facewash.io.recon_io import write_cloud

    n = face_B - face_B.mean(axis=0)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    write_cloud(out / "face.ply", face_B, n, np.full_like(face_B, 0.5))
    doc = {
        "format": "facewash.regions/1",
        "frame": "base",
        "anatomical": [],
        "cleaning": [],
        "keepout": {
            k: {"loop": list(range(len(v))), "points": np.asarray(v, float).tolist()}
            for k, v in keepouts_B.items()
        },
    }
    (out / "regions.json").write_text(json.dumps(doc), encoding="utf-8")
    return {f: sha256_file(out / f) for f in ("face.ply", "regions.json")}
