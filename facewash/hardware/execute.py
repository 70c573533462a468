"""Safe scripted execution of a plan directory on the RM65 (or the arm simulator).

``execute_plan`` trusts nothing in the plan folder. Before connecting it refuses a plan that
changed since planning (``files`` hashes, ``plan.sha256``), breaks a joint limit or speed
(:mod:`facewash.hardware.plan_file`), or fails the planner's own checks re-run on every
sample from the plan's own files, whatever its ``valid`` flags say
(:mod:`facewash.hardware.plan_verify`). At connect it reads which arm it drives (model,
firmware, DH data, :mod:`facewash.hardware.arm_check`) and refuses an arm whose kinematics
differ from the plan's, unless ``allow_model`` names that arm: then the trajectories are
re-targeted to its kinematics and re-verified. An arm reporting an error is refused unless the
user asked to clear it (``clear_error``). A dry run (the default) stops there. With
``move=True``, per region: set up the plan's tool frame, ``movej`` at low speed to the first
sample (through via poses when the direct move would cross the head), stream the joint
trajectory with ``movej_canfd`` resampled at the period (first frame = the measured pose),
wait until the arm has arrived at the last sample. Measured joints are compared with the
commanded ones throughout; any deviation beyond ``tracking_tol``, an arm error, a refused
command, a timeout, a lost connection or Ctrl-C stops the arm (best-effort ``set_arm_stop``,
over a fresh connection if the old one was lost) and ends the session: the executor never
moves again after an error without the user's explicit new run. Every message sent and
received goes to a new JSON-lines session log next to the plan. Units: rad, s.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from facewash.hardware.arm_check import (
    ArmMismatch,
    RetargetFailed,
    kinematics_differences,
    retarget_joints,
)
from facewash.hardware.arm_models import RM65_6F, ArmModel, model_by_name
from facewash.hardware.arm_session import ArmSession, tracking_window
from facewash.hardware.client import parse_host_port
from facewash.hardware.execute_config import (
    ArmNotReady,
    ExecuteConfig,
    ExecuteConfigError,
    ExecutionReport,
    RegionReport,
    StreamStalled,
    TrackingError,
    TransferBlocked,
    movej_time,
    resample_joints,
)
from facewash.hardware.plan_file import LoadedPlan, PlanRefused, RegionTrajectory, load_plan
from facewash.hardware.protocol import (
    ArmFault,
    CommandValidationError,
    ConnectionLost,
    ReplyTimeout,
    RM65Error,
)
from facewash.hardware.session_log import SessionLog, new_log_path
from facewash.models.cell_config import CellConfig
from facewash.robot import rm65
from facewash.robot.kinematics import fk_flange_batch
from facewash.robot.tool import ToolConfig, default_X_EC

__all__ = [
    "ExecuteConfig",
    "RegionReport",
    "ExecutionReport",
    "TrackingError",
    "StreamStalled",
    "ExecuteConfigError",
    "tracking_window",
    "ArmNotReady",
    "ArmMismatch",
    "ArmSession",
    "TransferBlocked",
    "transfer_clearances",
    "transfer_checker",
    "approach_via_candidates",
    "resample_joints",
    "reverify_plan",
    "execute_plan",
    "execute_from_cli",
]


# --------------------------------------------------------------------------- transfers
def transfer_clearances(
    checker: Any, transfers: list[tuple[np.ndarray, np.ndarray]], step: float = 0.02
) -> list[float]:
    """Minimum link-to-head clearance (m; ``inf`` beyond the checker's range) along each
    joint-interpolated move ``(q_from, q_to)`` (rad), sampled every ``step`` rad (max joint).
    A controller movej interpolates in joint space, so these samples are the arm's path."""
    out = []
    for qa, qb in transfers:
        n = max(2, int(np.ceil(np.max(np.abs(qb - qa)) / step)) + 1)
        out.append(float(np.min(checker.check_path(np.linspace(qa, qb, n)))))
    return out


def approach_via_candidates(
    q_from: np.ndarray, q_to: np.ndarray, cfg: ExecuteConfig
) -> list[list[np.ndarray]]:
    """Via pose sequences (rad) to try, in order, for a movej ``q_from`` -> ``q_to`` that would
    cross the head: first lift the arm upright with the start's base and wrist angles, turn
    there to the end's, and lower (joints 2 and 3 at 0: upper arm and forearm vertical, far
    above a head in the cell); then each of ``cfg.via_poses``; then ``cfg.q_safe``. With
    ``cfg.via_poses == ()`` only ``cfg.q_safe`` (if set) is tried."""
    qa, qb = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    lift_a, lift_b = qa.copy(), qb.copy()
    lift_a[1:3] = 0.0
    lift_b[1:3] = 0.0
    out = [[lift_a, lift_b]] if cfg.via_poses else []
    out += [[np.asarray(v, dtype=float)] for v in cfg.via_poses]
    if cfg.q_safe is not None:
        out.append([np.asarray(cfg.q_safe, dtype=float)])
    return out


def _plan_tool(plan: LoadedPlan) -> ToolConfig:
    """The device geometry of the plan (plan.json ``tool``), default ToolConfig otherwise."""
    tool = ToolConfig()
    t = plan.meta.get("tool", {})
    X_ET = plan.X_ET
    if not (np.allclose(X_ET[:3, :3], np.eye(3), atol=1e-9) and np.allclose(X_ET[:2, 3], 0)):
        return tool
    kw = {"tool_length": float(X_ET[2, 3])}
    for k in ("brush_radius", "brush_length", "housing_radius"):
        if isinstance(t.get(k), int | float) and np.isfinite(t[k]):
            kw[k] = float(t[k])
    try:
        return ToolConfig(**kw)
    except ValueError:
        return tool


def transfer_checker(
    plan: LoadedPlan,
    cell_config: CellConfig | None = None,
    max_distance: float = 0.2,
    transfer_voxel: float = 0.01,
    arm: ArmModel = RM65_6F,
) -> tuple[Any, str]:
    """A clearance checker for the movej transfers and where its head comes from, or
    ``(None, reason)``. In order: ``cell_config`` (its head, :class:`CellClearanceChecker`);
    the plan's fused face cloud ``face.ply`` as the planner's head model on a grid of at least
    ``transfer_voxel`` m (a plan without one is refused by the re-verification first).
    ``arm``: the device sits on that arm's flange (:func:`plan_verify.arm_device`)."""
    from facewash.hardware import plan_verify
    from facewash.robot.collision import CellClearanceChecker

    if cell_config is not None:
        return CellClearanceChecker(cell_config, max_distance=max_distance), "cell_config"
    tool, X_EC = plan_verify.arm_device(_plan_tool(plan), default_X_EC(), arm)
    ply = plan.root / "face.ply"
    if ply.is_file():
        from facewash.io.recon_io import read_cloud

        hm = plan.meta.get("head_model") or {}
        # coarser than the planner's model (build time grows with the piece count)
        voxel = max(float(hm.get("voxel") or 0.005), transfer_voxel)
        radius = max(float(hm.get("sphere_radius") or 0.005), voxel / np.sqrt(2.0) + 1e-4)
        pts, _, _ = read_cloud(ply)
        chk = plan_verify.transfer_head_checker(pts, tool, voxel, radius, 0.05, X_EC)
        return chk, f"{ply} (head pieces on a {voxel * 1000:.0f} mm grid)"
    return None, "no face.ply in the plan"


# --------------------------------------------------------------------------- re-verification
def reverify_plan(plan: LoadedPlan, cfg: ExecuteConfig, arm: ArmModel = RM65_6F) -> dict:
    """Re-run the planner's checks on every trajectory to stream (joints of ``arm``), from the
    plan's own files; raise :class:`PlanRefused` naming the CSV and what failed. Also refuses
    a stream that breaks the pass-through rule at ``cfg.period``. Returns name -> metrics."""
    from facewash.hardware.plan_verify import PlanVerifyError, build_context, verify_session
    from facewash.hardware.plan_verify import verify_joint_trajectory as verify

    for tr in plan.trajectories.values():
        qs = resample_joints(tr.t, tr.q, cfg.period)
        step = np.max(np.abs(np.diff(qs, axis=0))) if len(qs) > 1 else 0.0
        if step > rm65.CANFD_MAX_SPEED * cfg.period + 1e-12:
            raise PlanRefused(
                f"{tr.path}: resampled at {cfg.period * 1000:.0f} ms a frame moves "
                f"{np.rad2deg(step):.2f} deg (> 180 deg/s)"
            )
    try:
        ctx = build_context(plan.root, plan.meta, plan.X_ET, arm, cfg.touch_band)
    except PlanVerifyError as e:
        raise PlanRefused(str(e)) from e
    out = {}
    for name, tr in plan.trajectories.items():
        if tr.labels is not None:  # a whole-face session: its regions and transits
            failures, m = verify_session(ctx, tr.t, tr.q, list(tr.labels))
        else:
            failures, m = verify(ctx, name, tr.t, tr.q)
        if failures:
            raise PlanRefused(
                f"{tr.path}: re-verified for the RM65-{arm.name} from the plan's own files "
                f"(whatever plan.json says), it fails: {'; '.join(failures)}"
            )
        out[name] = m
    return out


def _retargeted(plan: LoadedPlan, arm: ArmModel) -> LoadedPlan:
    """The plan with every trajectory's joints re-solved for ``arm`` (same TCP path)."""
    trs = {}
    for name, tr in plan.trajectories.items():
        q = retarget_joints(tr.q, plan.X_ET, arm, what=str(tr.path))
        X = fk_flange_batch(q) @ arm.X_E6F_E() @ plan.X_ET
        trs[name] = RegionTrajectory(name, tr.path, tr.t, X[:, :3, 3], tr.quat_BT, q)
    return dataclasses.replace(plan, trajectories=trs)


# --------------------------------------------------------------------------- session steps
def _check_arm(
    sess: ArmSession, plan: LoadedPlan, cfg: ExecuteConfig, report: ExecutionReport
) -> tuple[LoadedPlan, ArmModel]:
    """The plan for the arm at the other end: unchanged for an RM65-6F; re-targeted and
    re-verified for the model ``cfg.allow_model`` names; refused otherwise."""
    ident = sess.identity
    diffs = kinematics_differences(ident)
    report.warnings += [] if ident.generation >= 3 else ["2nd-generation controller: no DH data"]
    if not diffs:
        return plan, RM65_6F
    allowed = model_by_name(cfg.allow_model) if cfg.allow_model else None
    if allowed is None or ident.model != allowed or kinematics_differences(ident, allowed):
        hint = (
            f"; --allow-model {ident.model.name} re-targets the plan to it"
            if ident.model is not None and allowed is None
            else ""
        )
        raise ArmMismatch(
            f"the arm at {sess.host}:{sess.port} ({ident.product}, firmware {ident.firmware}) "
            f"is not the arm the plan was made for: {'; '.join(diffs)}{hint}"
        )
    try:
        target = _retargeted(plan, allowed)
        metrics = reverify_plan(target, cfg, allowed)
    except (RetargetFailed, PlanRefused) as e:
        raise ArmMismatch(f"re-targeting the plan to the {ident.product} refused: {e}") from e
    sess.log.note(
        "retargeted", model=allowed.name, metrics={k: _small(v) for k, v in metrics.items()}
    )
    report.warnings.append(f"plan re-targeted to the RM65-{allowed.name} and re-verified")
    return target, allowed


def _small(m: dict) -> dict:
    return {k: v for k, v in m.items() if isinstance(v, int | float)}


def _arm_ready(sess: ArmSession, cfg: ExecuteConfig, move: bool, report: ExecutionReport):
    """Powered, no error (or the user's explicit clear), nothing running; returns the state."""
    c = sess.client
    if not c.get_arm_power_state():
        if not (move and cfg.power_on):
            raise ArmNotReady(f"the arm at {sess.host}:{sess.port} is not powered")
        c.set_arm_power(True)
    st = c.get_current_arm_state()
    if st.errors and move and cfg.clear_error:
        sess.log.note("clear_error_by_user", codes=list(st.errors))
        c.clear_system_err()
        report.warnings.append(f"arm error(s) {', '.join(hex(x) for x in st.errors)} cleared")
        st = c.get_current_arm_state()
    if st.errors:
        raise ArmFault(st.errors, "before execution (clear it on the arm, or --clear-error)")
    try:
        running = c.get_arm_current_trajectory()
    except ReplyTimeout:  # older firmware may not answer this query
        running = "unknown"
        report.warnings.append("the arm did not say whether a trajectory is running")
    if running not in ("none", "unknown"):
        raise ArmNotReady(f"the arm is still running a {running} trajectory; not starting")
    return st


def _region_reports(plan: LoadedPlan, q_start: np.ndarray, cfg: ExecuteConfig) -> list:
    out, q_prev = [], q_start
    for name, tr in plan.trajectories.items():
        dq = tr.q[0] - q_prev
        out.append(
            RegionReport(
                name=name,
                samples=len(tr.t),
                duration=tr.duration,
                frames=len(resample_joints(tr.t, tr.q, cfg.period)),
                approach_joint_distance=float(np.max(np.abs(dq))),
                approach_time_estimate=movej_time(dq, cfg.approach_speed),
            )
        )
        q_prev = tr.q[-1]
    return out


def _try_vias(checker, rep: RegionReport, qa, qb, cfg: ExecuteConfig, log) -> float:
    """Route a crossing approach through checked via poses; returns its clearance (m)."""
    for via in approach_via_candidates(qa, qb, cfg):
        path = [qa, *via, qb]
        legs = transfer_clearances(
            checker, list(zip(path[:-1], path[1:], strict=True)), cfg.transfer_check_step
        )
        if min(legs) >= cfg.transfer_clearance:
            rep.approach_via, rep.approach_clearance = np.stack(via), min(legs)
            rep.approach_time_estimate = sum(
                movej_time(b - a, cfg.approach_speed)
                for a, b in zip(path[:-1], path[1:], strict=True)
            )
            log.note("approach_via", region=rep.name, via=np.stack(via).tolist(), clearances=legs)
            return min(legs)
    return rep.approach_clearance


def _check_transfers(checker, source: str, plan, q0, cfg, report, log) -> None:
    """Every movej between regions keeps ``transfer_clearance``, directly or via poses."""
    transfers, q_prev = [], q0
    for tr in plan.trajectories.values():
        transfers.append((q_prev, tr.q[0]))
        q_prev = tr.q[-1]
    if cfg.q_safe is not None:
        transfers.append((q_prev, np.asarray(cfg.q_safe, dtype=float)))
    if checker is None:
        report.warnings.append(f"head unknown ({source}): movej transfers not checked")
        log.note("transfers_unchecked", reason=source)
        return
    clear = transfer_clearances(checker, transfers, cfg.transfer_check_step)
    for rep, c_min in zip(report.regions, clear, strict=False):
        rep.approach_clearance = c_min
    log.note("transfer_clearances", clearances=clear, head=source)
    for i, rep in enumerate(report.regions):
        if clear[i] < cfg.transfer_clearance:
            clear[i] = _try_vias(checker, rep, *transfers[i], cfg, log)
    bad = [i for i, c_min in enumerate(clear) if c_min < cfg.transfer_clearance]
    if bad:
        i = bad[0]
        what = (
            f"approach to region {report.regions[i].name!r}"
            if i < len(report.regions)
            else "move to the safe pose"
        )
        raise TransferBlocked(
            f"{what}: the movej passes {clear[i] * 1000:.1f} mm from the head "
            f"(< {cfg.transfer_clearance * 1000:.0f} mm); move the arm clear first"
        )


def _run(sess: ArmSession, plan: LoadedPlan, cfg: ExecuteConfig, report) -> None:
    """The motion: tool frame, then per region via movejs + approach + stream; safe pose."""
    sess.client.define_tool_frame(cfg.tool_name, plan.X_ET, payload_kg=cfg.tool_payload_kg)
    for rep in report.regions:
        for v in rep.approach_via if rep.approach_via is not None else []:
            sess.movej(v, cfg.approach_speed, f"{rep.name}: via movej")
        sess.run_region(plan.trajectories[rep.name], rep)
    if cfg.q_safe is not None:
        sess.movej(np.asarray(cfg.q_safe, dtype=float), cfg.retreat_speed, "safe pose movej")
    report.ok = True
    report.message = f"executed {len(report.regions)} region(s)"


def _session(sess, plan, cfg, move, report, log, cell_config) -> None:
    """Connected: check the arm, its state and the transfers; then run or stop (dry run)."""
    plan, arm = _check_arm(sess, plan, cfg, report)
    st = _arm_ready(sess, cfg, move, report)
    report.q_start = st.q
    report.regions = _region_reports(plan, st.q, cfg)
    checker, source = transfer_checker(plan, cell_config, arm=arm)
    _check_transfers(checker, source, plan, st.q, cfg, report, log)
    if not move:
        report.ok = True
        report.message = f"dry run: {len(plan.trajectories)} region(s) valid, arm ready; no motion"
        log.note("dry_run", regions=[r.name for r in report.regions])
        return
    _run(sess, plan, cfg, report)


def execute_plan(
    plan_dir: Path,
    host: str,
    port: int,
    regions: list[str] | None = None,
    move: bool = False,
    config: ExecuteConfig | None = None,
    log_dir: Path | None = None,
    cell_config: CellConfig | None = None,
    session: bool = False,
) -> ExecutionReport:
    """Execute (or dry-run) the cleaning regions of a plan directory on the arm at host:port;
    ``session``: the whole-face session (``session.csv``) as one trajectory instead.

    Raises :class:`PlanRefused` (a ValueError) before connecting if the plan must not run
    (changed, unsafe, or failing the re-verification from its own files). Faults during the
    session do not raise: the arm is stopped and the returned report has ``ok=False`` and a
    message; Ctrl-C stops the arm, then re-raises KeyboardInterrupt. The session log is a new
    file ``session_*.jsonl`` in ``log_dir`` (default: the plan dir). ``cell_config`` (a
    :class:`facewash.models.cell_config.CellConfig`; default: the plan's ``face.ply``, else
    plan.json ``T_base_head``) is the head the movej transfers are checked against
    (:func:`transfer_checker`).
    """
    cfg = config or ExecuteConfig()
    plan_dir = Path(plan_dir)
    plan = load_plan(
        plan_dir, regions, cfg.require_hashes, require_digest=cfg.require_digest, session=session
    )
    reverify_plan(plan, cfg)  # before connecting: a forged plan never reaches the arm
    log = SessionLog(new_log_path(Path(log_dir) if log_dir else plan_dir, "session"))
    report = ExecutionReport(plan_dir=plan_dir, dry_run=not move, log_path=log.path)
    if not plan.digest_ok:
        report.warnings.append("plan.json is not covered by a digest (no plan.sha256)")
    log.note(
        "session_start",
        plan=str(plan_dir),
        regions=list(plan.trajectories),
        move=bool(move),
        arm=f"{host}:{port}",
        config={k: v for k, v in cfg.__dict__.items()},
    )
    sess: ArmSession | None = None
    try:
        sess = ArmSession(host, port, cfg, log)
        _session(sess, plan, cfg, move, report, log, cell_config)
    except KeyboardInterrupt:
        report.interrupted, report.message = True, "interrupted by Ctrl-C"
        log.note("interrupted")
        if sess is not None:
            sess.stop_into(report)
        raise
    except (RM65Error, PlanRefused, CommandValidationError, OSError) as e:
        report.ok = False
        report.message = f"{type(e).__name__}: {e}"
        log.note("fault", kind=type(e).__name__, error=str(e))
        if sess is not None:
            sess.stop_into(report)
        elif isinstance(e, ConnectionLost):
            report.stop_error = "never connected"
    finally:
        if sess is not None:
            sess.close()
        log.note("session_end", ok=report.ok, message=report.message)
        log.close()
    return report


def execute_from_cli(args: argparse.Namespace) -> int:
    """``facewash execute PLAN --arm HOST:PORT [--scenario FILE.yaml] [--regions a,b] [--move]``:
    the scenario file first, then every flag given on the command line overrides it; the
    effective scenario is written beside the session log (``session_*.scenario.yaml``)."""
    from facewash.hardware.scenario import save_scenario, scenario_from_cli

    sc = scenario_from_cli(args)
    host, port = parse_host_port(sc.arm)
    report = execute_plan(
        Path(sc.plan),
        host,
        port,
        regions=sc.regions,
        move=sc.move,
        config=sc.execute_config(),
        session=sc.session,
    )
    # the effective scenario beside the session log: --scenario of it runs the same again
    save_scenario(sc, report.log_path.with_suffix(".scenario.yaml"))
    print(report.summary())
    return 0 if report.ok else 1
