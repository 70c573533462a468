"""Execute re-verifies everything it will stream, from the plan's own files, whatever
plan.json's ``valid`` flags, ``failures`` or metrics say.

From the plan folder: ``face.ply`` -> the planner's head model (rebuilt here, the same
clearance checker the planner used), ``regions.json`` -> the keep-out polygons, plan.json
``tool`` / ``parameters`` -> the device and the limits; then every sample of a joint
trajectory is checked with the planner's own checks (:func:`facewash.planning.verify.
region_metrics` and :func:`~facewash.planning.verify.verify_region`): every link's, the
housing's and the camera's clearance to the head, the keep-out margin of the brush edge on
the touching samples, joint limits, joint speed and acceleration, TCP speed, the step bounds,
one arm configuration. The limits are the stricter of plan.json's ``parameters`` and the
planner's defaults, so a plan.json edited to relax them gains nothing.

This is the ONE module of ``facewash.hardware`` that imports ``facewash.planning``.

Touching samples: the plan files do not mark contact, so a sample whose TCP lies within
``touch_band`` (m) of the fused cloud counts as touching (the brush presses ``press_depth``
into the skin; approach, retreat and hops are ``standoff`` / ``hop_height`` = 30 mm off).

Another arm (``arm`` not the 6F): the same 6F chain is checked with the whole device moved
``d6_6F - d6`` back along the flange axis (``ArmModel.X_E6F_E``). That is the arm's real
device pose; the 6F's link 6 (a 45 mm radius cylinder 50 mm behind the flange,
``facewash/models/rm65_6f.urdf``) holds the housing's first 28.5 mm (radius 32 mm) and the
B's shorter link 6, so the checked geometry contains the real one: clearances are lower
bounds. Units: m, rad, s; poses in {B}.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from facewash.hardware.arm_models import RM65_6F, ArmModel
from facewash.io.recon_io import read_cloud
from facewash.planning.clearance import CloudClearanceChecker
from facewash.planning.config import FLAT_NAMES, PlanConfig
from facewash.planning.result import RegionPlan
from facewash.planning.verify import region_metrics, verify_region
from facewash.planning.waypoints import keepout_distance
from facewash.robot.kinematics import config_flags_batch, fk_flange_batch
from facewash.robot.tool import ToolConfig, default_X_EC

__all__ = [
    "PlanVerifyError",
    "VerifyContext",
    "build_context",
    "verify_joint_trajectory",
    "verify_session",
    "transfer_head_checker",
    "arm_device",
]

# the limits plan.json may tighten but never relax: (field, "min" = a floor / "max" = a cap)
_SAFETY_FIELDS = {
    "clearance": "floor",
    "keepout_margin": "floor",
    "qd_scale": "cap",
    "qdd_max": "cap",
    "tcp_speed": "cap",
    "tcp_rot_speed": "cap",
    "max_step": "cap",
    "max_rot_step": "cap",
    "max_joint_step": "cap",
}


CSV_ROUNDING = 0.002  # relative slack on the speed limits for the CSV's rounding


class PlanVerifyError(ValueError):
    """The plan's own files cannot be re-verified (missing/bad face.ply, regions.json,
    tool); the message names the file and field."""


@dataclass
class VerifyContext:
    """What the re-verification needs: ``cfg`` (limits, tool as mounted on ``arm``),
    ``checker`` (the head model), the fused cloud ``cloud_B`` (N,3) / ``normals_B`` and its
    KD-tree, ``keepouts_B`` (polygons, M_i x 3), ``arm`` and ``touch_band`` (m)."""

    cfg: PlanConfig
    checker: Any
    cloud_B: np.ndarray
    normals_B: np.ndarray
    tree: cKDTree
    keepouts_B: list[np.ndarray] | None
    arm: ArmModel
    touch_band: float
    sources: dict[str, str]


def _flat_params(params: dict) -> dict:
    """plan.json ``parameters``, flat (sections, if any, merged one level deep)."""
    out: dict = {}
    for k, v in params.items():
        if isinstance(v, dict) and k != "tool":
            out.update(v)
        else:
            out[k] = v
    return out


def _plan_config(meta: dict, pj: Path, X_ET: np.ndarray) -> PlanConfig:
    """The plan's PlanConfig (from plan.json's flat ``parameters``), limits no looser than
    the defaults, tool = plan.json tool."""
    base = PlanConfig()
    flat = _flat_params(meta.get("parameters") or {})
    defaults = base.flat_parameters()
    kw: dict[str, Any] = {}
    for name in FLAT_NAMES.keys() & set(flat):
        v = flat[name]
        if isinstance(v, bool) or not isinstance(v, int | float | str):
            continue
        kw[name] = v
    for name, rule in _SAFETY_FIELDS.items():
        d, v = defaults[name], kw.get(name, defaults[name])
        if not isinstance(v, int | float) or not np.isfinite(v):
            v = d
        kw[name] = max(v, d) if rule == "floor" else min(v, d)
    try:
        return dataclasses.replace(base.with_flat(**kw), tool=_plan_tool(meta, pj, X_ET))
    except (TypeError, ValueError) as e:
        raise PlanVerifyError(f"{pj}: field parameters: {e}") from e


def _plan_tool(meta: dict, pj: Path, X_ET: np.ndarray) -> ToolConfig:
    """The device of plan.json ``tool``; its TCP must be ``tool.T_flange_tool``."""
    t = meta.get("tool") or {}
    kw = {}
    for k in ("brush_radius", "brush_length", "tool_length", "housing_radius"):
        if isinstance(t.get(k), int | float) and not isinstance(t.get(k), bool):
            kw[k] = float(t[k])
    kw.setdefault("tool_length", float(X_ET[2, 3]))
    try:
        tool = ToolConfig(**kw)
    except ValueError as e:
        raise PlanVerifyError(f"{pj}: field tool: {e}") from e
    if not np.allclose(tool.X_ET(), X_ET, atol=1e-6):
        raise PlanVerifyError(
            f"{pj}: field tool.T_flange_tool is not the device of tool.tool_length "
            f"({tool.tool_length * 1e3:.1f} mm along the flange axis)"
        )
    return tool


def _keepouts(root: Path) -> list[np.ndarray] | None:
    """Keep-out polygons (M_i x 3, {B}; NaN where a vertex was not located) of regions.json;
    None without a regions.json (then no sample may touch the face)."""
    path = root / "regions.json"
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        ko = doc["keepout"]
        return [
            np.array([p if p is not None else [np.nan] * 3 for p in v["points"]], dtype=float)
            for v in ko.values()
        ]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise PlanVerifyError(
            f"{path}: field keepout (the keep-out polygons) unreadable: {e}"
        ) from e


def _checker(meta: dict, cfg: PlanConfig, cloud: np.ndarray, X_EC: np.ndarray) -> Any:
    """The planner's head model of the cloud: the plan's kind, never coarser than default."""
    hm = meta.get("head_model") or {}
    kind = hm.get("kind") if hm.get("kind") in ("patches", "spheres") else cfg.collision.head_model
    voxel = float(hm.get("voxel") or cfg.collision.head_voxel)
    voxel = min(max(voxel, 0.003), PlanConfig().collision.head_voxel)
    radius = max(
        float(hm.get("sphere_radius") or cfg.collision.head_sphere_radius), voxel / np.sqrt(2)
    )
    return CloudClearanceChecker(
        cloud, cfg.tool, X_EC, voxel=voxel, radius=radius, representation=kind,
        max_distance=cfg.collision.clearance + 0.002,
    )  # fmt: skip


def arm_device(tool: ToolConfig, X_EC: np.ndarray, arm: ArmModel) -> tuple[ToolConfig, np.ndarray]:
    """The device (tool, camera mount ``X_EC``) as the 6F chain sees it on ``arm``: moved
    ``d6 - d6_6F`` along the flange axis (identity for the 6F; module docstring)."""
    shift = arm.X_E6F_E()
    if arm is RM65_6F:
        return tool, np.asarray(X_EC, dtype=float)
    tool = dataclasses.replace(tool, tool_length=tool.tool_length + shift[2, 3])
    return tool, shift @ np.asarray(X_EC, dtype=float)


def transfer_head_checker(
    points_B: np.ndarray,
    tool: ToolConfig,
    voxel: float,
    radius: float,
    max_distance: float,
    X_EC: np.ndarray | None = None,
) -> Any:
    """The planner's head model of the cloud on a coarser ``voxel`` grid (m), for the movej
    transfers (build time grows with the piece count)."""
    return CloudClearanceChecker(
        points_B, tool=tool, X_EC=X_EC, voxel=voxel, radius=radius, max_distance=max_distance
    )


def build_context(
    root: Path, meta: dict, X_ET: np.ndarray, arm: ArmModel = RM65_6F, touch_band: float = 0.003
) -> VerifyContext:
    """Everything :func:`verify_joint_trajectory` needs, from the plan folder ``root`` and its
    parsed plan.json ``meta`` (``X_ET``: plan.json ``tool.T_flange_tool``); ``arm``: the arm
    the trajectories are for (see the module docstring)."""
    root = Path(root)
    pj = root / "plan.json"
    cfg = _plan_config(meta, pj, X_ET)
    ply = root / "face.ply"
    try:
        cloud, normals, _ = read_cloud(ply)
    except (OSError, ValueError) as e:
        raise PlanVerifyError(f"{ply}: the fused face cloud is needed to re-verify: {e}") from e
    if len(cloud) < 100:
        raise PlanVerifyError(f"{ply}: {len(cloud)} points; not a face cloud")
    X_EC = np.asarray(meta.get("T_flange_camera") or default_X_EC(), dtype=float)
    cam_source = "plan.json T_flange_camera" if "T_flange_camera" in meta else "default mount"
    tool, X_EC = arm_device(cfg.tool, X_EC, arm)  # the device moves with a shorter flange
    cfg = dataclasses.replace(cfg, tool=tool)
    checker = _checker(meta, cfg, cloud, X_EC)
    return VerifyContext(
        cfg, checker, cloud, normals, cKDTree(cloud), _keepouts(root), arm, touch_band,
        {"head": str(ply), "camera": cam_source, "keepouts": str(root / "regions.json")},
    )  # fmt: skip


def verify_joint_trajectory(
    ctx: VerifyContext, name: str, t: np.ndarray, q: np.ndarray
) -> tuple[list[str], dict[str, Any]]:
    """Check every sample of a joint trajectory (``t`` (N,) s, ``q`` (N,6) rad of
    ``ctx.arm``) with the planner's checks; returns ``(failures, metrics)`` (no failures =
    safe to stream). Works on any joint trajectory of the plan: a region's, or a whole
    session's. ``name`` only labels the result."""
    t, q = np.asarray(t, dtype=float), np.asarray(q, dtype=float)
    cfg = ctx.cfg
    X_BT = fk_flange_batch(q) @ cfg.tool.X_ET()
    d, _ = ctx.tree.query(X_BT[:, :3, 3])
    touching = d <= ctx.touch_band
    flags = config_flags_batch(q)
    plan = RegionPlan(name, "verify", t, X_BT, q, touching, tuple(int(v) for v in flags[0]))
    C = X_BT[touching, :3, 3]
    m = region_metrics(
        plan, cfg, ctx.checker, C, np.ones(len(C), bool), ctx.cloud_B, ctx.normals_B, ctx.tree
    )
    m["touching_samples"] = int(np.sum(touching))
    extra = []
    if ctx.keepouts_B is None and len(C):
        extra.append(
            f"{len(C)} samples touch the face but the plan has no regions.json keep-outs to "
            "check them against"
        )
    if ctx.keepouts_B and len(C):
        edge = keepout_distance(C, ctx.keepouts_B) - cfg.tool.brush_radius
        m["min_keepout_distance"] = float(edge.min())
        m["keepout_violations"] = int(np.sum(edge < cfg.waypoints.keepout_margin - 0.001))
    m["coverage"] = 1.0  # not a safety property: not re-verified
    return verify_region(m, _with_rounding(cfg)) + extra, m


def verify_session(
    ctx: VerifyContext, t: np.ndarray, q: np.ndarray, labels: list[str]
) -> tuple[list[str], dict[str, Any]]:
    """Check a whole-face session (``labels`` (N,): the region key of each row, or
    ``transit``): each region's rows as that region (:func:`verify_joint_trajectory`: one
    configuration, keep-outs, contact speed, ...), then the whole trajectory with the
    planner's own session checks (:func:`facewash.planning.session.verify_session`: steps,
    joint speed, acceleration and jerk, the TCP speed limit of each row, the 50 ms rule, one
    configuration per region, every transit row's link clearance)."""
    t, q, labels = np.asarray(t, dtype=float), np.asarray(q, dtype=float), list(labels)
    failures: list[str] = []
    metrics: dict[str, Any] = {}
    bounds = np.flatnonzero(np.r_[True, np.array(labels[1:]) != np.array(labels[:-1])])
    for i, j in zip(bounds, np.r_[bounds[1:], len(labels)], strict=True):
        if labels[i] != "transit":
            fl, metrics[f"{labels[i]}@{i}"] = verify_joint_trajectory(
                ctx, labels[i], t[i:j], q[i:j]
            )
            failures += [f"{labels[i]}: {x}" for x in fl]
    return failures + _whole_session(ctx, t, q, labels), metrics


def _whole_session(
    ctx: VerifyContext, t: np.ndarray, q: np.ndarray, labels: list[str]
) -> list[str]:
    """:func:`facewash.planning.session.verify_session` on the session's rows (limits widened
    for the CSV's rounding, as for the regions; each region's configuration is its first
    row's, and :func:`verify_joint_trajectory` holds every row of it to that)."""
    from facewash.planning.region_planner import PlanContext
    from facewash.planning.session import NEAR_FACE, TCP_SPEED_FAR, TRANSIT, Session
    from facewash.planning.session import verify_session as planner_checks

    cfg = _with_rounding(ctx.cfg)
    region = np.asarray(labels)
    order = [k for k in dict.fromkeys(labels) if k != TRANSIT]
    flags = config_flags_batch(q)
    configs = {k: tuple(int(v) for v in flags[np.flatnonzero(region == k)[0]]) for k in order}
    X_BT = fk_flange_batch(q) @ cfg.tool.X_ET()
    s = Session(t, X_BT, q, np.zeros(len(t), bool), region, order)
    pctx = PlanContext(ctx.cloud_B, ctx.normals_B, ctx.checker, cfg, tree=ctx.tree)
    far = TCP_SPEED_FAR * (1 + CSV_ROUNDING)
    return [f"session: {f}" for f in planner_checks(s, configs, pctx, far, NEAR_FACE)]


def _with_rounding(cfg: PlanConfig, rel: float = CSV_ROUNDING) -> PlanConfig:
    """The speed limits widened by ``rel``: the CSV's 9 significant digits move finite
    differences of a trajectory planned at the limit by up to ~1e-4 of it."""
    return cfg.with_flat(
        qd_scale=min(1.0, cfg.timing.qd_scale * (1 + rel)),
        qdd_max=cfg.timing.qdd_max * (1 + rel),
        tcp_speed=cfg.timing.tcp_speed * (1 + rel),
    )
