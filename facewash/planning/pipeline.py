"""``plan``: all three layers, capture -> plan directory (``facewash plan CAPTURE --out PLAN``).

capture (``facewash.capture/1``) -> perception ``reconstruct`` (fused cloud, landmarks, anchor
views in {B}) -> regions ``segment`` (9 cleaning regions, keep-out polygons) -> per-region
planning (``ours``: :func:`facewash.planning.region_planner.plan_region_ours`; ``paper``: the
published method, :func:`facewash.planning.baseline.plan_region_paper`) -> the plan directory
(``facewash.plan/1``, see :mod:`facewash.io.plan_io`). The head geometry for clearance queries
is the fused cloud as overlapping convex pieces (:mod:`facewash.planning.clearance.checker`).

Regions are independent once the head model is built, so :func:`plan_reconstruction` plans them
in ``workers`` processes (default: one per core, at most one per region): the context (cloud,
KD-tree, the Drake clearance checker, which does not pickle) is built once in the parent and
the workers are forked from it; each worker returns its :class:`RegionPlan` by pickling. The
plans are the same as in-process ones (same samples and metrics; only ``planning_time``
differs) and come back in the regions' order. Each worker limits its BLAS / OpenMP thread
pools to one thread (``threadpoolctl``). ``workers=1``, a platform without the "fork" start
method, or a caller that is itself a daemonic worker process plans in-process.
Units: m, rad, s; every pose in the arm base {B}.
"""

from __future__ import annotations

import gc
import json
import multiprocessing
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from facewash.io.capture import Capture, ensure_empty_dir, load_capture
from facewash.io.plan_dir import write_plan_dir
from facewash.io.staging import check_target, staged_dir
from facewash.perception.config import ReconConfig
from facewash.planning.clearance import CloudClearanceChecker
from facewash.planning.config import METHODS, PlanConfig, PlanningError
from facewash.planning.region_planner import PlanContext, RegionInput, plan_region_ours
from facewash.planning.result import PlanResult, RegionPlan
from facewash.planning.waypoints import Keepouts
from facewash.regions.config import RegionConfig
from facewash.robot.kinematics import config_flags

if TYPE_CHECKING:
    from facewash.perception.types import Reconstruction
    from facewash.regions.types import FaceRegions

__all__ = [
    "region_inputs",
    "default_workers",
    "plan_reconstruction",
    "plan",
]

# (planning function, {region: RegionInput}, PlanContext) for forked workers; set only while
# a pool is running (a forked child inherits it; nothing is pickled but the region key).
_FORK_JOB: tuple[Any, dict[str, RegionInput], PlanContext] | None = None


def default_workers(n_regions: int) -> int:
    """Worker processes for ``n_regions`` regions: the CPUs this process may run on (at least
    1), at most one per region."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, n_regions))


def _note(e: BaseException, key: str, where: str) -> None:
    if hasattr(e, "add_note"):
        e.add_note(f"while planning cleaning region {key!r} ({where})")


def _single_threaded_worker() -> None:
    """Worker initializer: BLAS / OpenMP pools of one thread (the workers already fill the
    CPUs; N workers x N BLAS threads would oversubscribe them)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional at run time; pyproject installs it
        return
    threadpool_limits(1)


def _plan_forked(key: str) -> RegionPlan:
    """Worker body: plan one region with the job inherited from the parent."""
    if _FORK_JOB is None:  # only reachable if the pool was not forked from plan_reconstruction
        raise RuntimeError("region worker started without a planning job")
    fn, inputs, ctx = _FORK_JOB
    try:
        return fn(inputs[key], ctx)
    except BaseException as e:
        _note(e, key, f"worker process {os.getpid()}")
        raise


def _plan_regions(
    fn: Any, inputs: dict[str, RegionInput], ctx: PlanContext, workers: int, bar: Any
) -> dict[str, RegionPlan]:
    """Plan every region (in ``workers`` forked processes when > 1), keyed in input order."""
    global _FORK_JOB
    results: dict[str, RegionPlan] = {}
    if workers <= 1:
        for key, inp in inputs.items():
            if bar is not None:
                bar.set_postfix_str(key)
            try:
                results[key] = fn(inp, ctx)
            except BaseException as e:
                _note(e, key, "in-process")
                raise
            if bar is not None:
                bar.update(1)
        return results
    # Largest regions first, so the last one to start is a small one.
    order = sorted(inputs, key=lambda k: -len(inputs[k].points_B))
    _FORK_JOB = (fn, inputs, ctx)
    # Objects that exist now are left out of the workers' garbage collections, which would
    # otherwise touch (and so copy) every inherited page.
    gc.freeze()
    try:
        ex = ProcessPoolExecutor(
            workers,
            mp_context=multiprocessing.get_context("fork"),
            initializer=_single_threaded_worker,
        )
        try:
            futures = {ex.submit(_plan_forked, key): key for key in order}  # forks here
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    key = futures[f]
                    results[key] = f.result()  # a worker's exception is raised here
                    if bar is not None:
                        bar.set_postfix_str(key)
                        bar.update(1)
        except BaseException:
            ex.shutdown(wait=True, cancel_futures=True)
            raise
        ex.shutdown(wait=True)
    finally:
        _FORK_JOB = None
        gc.unfreeze()
    return {k: results[k] for k in inputs}


def _check_region_names(names: list[str], known: list[str]) -> None:
    """Raise :class:`PlanningError` naming the ``--regions`` entries not in ``known``."""
    unknown = [n for n in names if n not in known]
    if unknown:
        raise PlanningError(
            f"--regions: unknown cleaning region(s) {', '.join(unknown)}; known: {', '.join(known)}"
        )


def _anchor_for(view: str | None, anchors: dict) -> str:
    for v in (view or "").split("+"):
        if v in anchors:
            return v
    if "front" in anchors:
        return "front"
    if not anchors:
        raise PlanningError("reconstruction has no anchor views (left/front/right)")
    return next(iter(anchors))


def region_inputs(
    recon: Reconstruction, regions: FaceRegions, capture: Capture | None = None
) -> dict[str, RegionInput]:
    """One :class:`RegionInput` per cleaning region of ``regions`` (``FaceRegions``) on
    ``recon`` (``Reconstruction``): points, keep-out polygons, the anchor view's attitude as the
    initial attitude, its optical axis for normal orientation, the anchor pose's configuration
    (from the capture's joint readings when present), and the region's landmarks."""
    # one Keepouts for all regions: it remembers what is derived from the polygons
    keepouts = Keepouts([np.asarray(v, dtype=float) for v in regions.keepout.values()])
    cap_anchors = capture.anchors() if capture is not None else {}
    lm = np.asarray(recon.landmarks_B, dtype=float)
    out = {}
    for key, reg in regions.cleaning.items():
        view = _anchor_for(reg.view, recon.anchors)
        X_BC = np.asarray(recon.anchors[view].X_BC, dtype=float)
        hint = None
        fr = cap_anchors.get(view)
        if fr is not None and fr.q is not None:
            hint = tuple(int(v) for v in config_flags(np.asarray(fr.q, dtype=float)))
        out[key] = RegionInput(
            name=key,
            points_B=np.asarray(recon.points_B, dtype=float)[reg.point_indices],
            keepouts_B=keepouts,
            R_init=X_BC[:3, :3],
            view_dir_B=X_BC[:3, 2],
            config_hint=hint,
            landmarks_B=lm,
            R_alternatives=[
                np.asarray(a.X_BC, dtype=float)[:3, :3]
                for k, a in recon.anchors.items()
                if k != view
            ],
        )
    return out


def plan_reconstruction(
    recon: Reconstruction,
    regions: FaceRegions,
    config: PlanConfig | None = None,
    method: str = "ours",
    names: list[str] | None = None,
    capture: Capture | None = None,
    X_EC: np.ndarray | None = None,
    progress: bool = False,
    checker: Any = None,
    workers: int | None = None,
    session: bool = False,
) -> PlanResult:
    """Plan the cleaning regions ``names`` (default all) of a reconstruction (in memory).

    ``session`` (ours only): also the whole-face session through the valid regions, from the
    capture's last joint reading (:func:`facewash.planning.session.build_session`), in
    ``info["session"]`` (its build time in ``info["session_time"]``).

    ``workers``: processes planning regions in parallel (default :func:`default_workers`;
    1 = in-process). The result is the same either way (same samples and metrics, regions in
    the same order; ``planning_time`` is each region's own wall time); ``info["workers"]``
    says how many were used. An exception while planning a region is raised with a note
    naming the region."""
    cfg = config or PlanConfig()
    if method not in METHODS:
        raise PlanningError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    inputs = region_inputs(recon, regions, capture)
    if names is not None:
        _check_region_names(names, list(inputs))
        inputs = {n: inputs[n] for n in names}
    t0 = time.perf_counter()
    if checker is None:
        checker = CloudClearanceChecker(
            recon.points_B,
            cfg.tool,
            X_EC,
            voxel=cfg.collision.head_voxel,
            radius=cfg.collision.head_sphere_radius,
            representation=cfg.collision.head_model,
        )
    ctx = PlanContext(
        np.asarray(recon.points_B, dtype=float),
        np.asarray(recon.normals_B, dtype=float),
        checker,
        cfg,
    )
    t_model = time.perf_counter() - t0
    if method == "ours":
        fn = plan_region_ours
    else:
        from facewash.planning.baseline import plan_region_paper

        fn = plan_region_paper
    n = default_workers(len(inputs)) if workers is None else max(1, min(int(workers), len(inputs)))
    if n > 1 and "fork" not in multiprocessing.get_all_start_methods():
        n = 1  # the checker's Drake objects cannot be sent to spawned workers
    if n > 1 and multiprocessing.current_process().daemon:
        n = 1  # e.g. inside a multiprocessing.Pool worker, which may not have children
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(inputs), desc=f"plan ({method}, {n} proc)", unit="region")
    try:
        results = _plan_regions(fn, inputs, ctx, n, bar)
    finally:
        if bar is not None:
            bar.close()
    info = {"head_model_time": t_model, "head_geometries": int(checker.n_pieces), "workers": n}
    if session and method == "ours":
        from facewash.planning.session import build_session

        t_s = time.perf_counter()
        frames = capture.frames if capture is not None else []
        q_end = frames[-1].q if frames else None
        vias = [f.q for f in frames if f.anchor is not None and f.q is not None]
        info["session"] = build_session(results, ctx, q_end, q_via=np.array(vias) if vias else None)
        info["session_time"] = time.perf_counter() - t_s
    return PlanResult(regions=results, method=method, info=info)


def plan(
    capture_dir: str | Path | Capture,
    out_dir: str | Path,
    config: PlanConfig | None = None,
    method: str = "ours",
    regions: list[str] | None = None,
    progress: bool = True,
    overwrite: bool = False,
    workers: int | None = None,
    recon_config: ReconConfig | None = None,
    region_config: RegionConfig | None = None,
) -> PlanResult:
    """Plan a capture end to end and write the plan directory ``out_dir`` (refused if not empty
    unless ``overwrite``): ``reconstruct`` with ``recon_config``, ``segment`` with
    ``region_config``, plan with ``config`` (each default: the stage's defaults); the three are
    embedded in plan.json ``config``. ``regions``: cleaning region keys to plan (default all 9);
    ``workers``: region planning processes (see :func:`plan_reconstruction`).
    Returns the :class:`PlanResult` (``out_dir`` set); an unreachable head gives invalid
    regions with their reasons, not an exception."""
    from facewash.perception.pipeline import reconstruct
    from facewash.regions.pipeline import segment

    cfg = config or PlanConfig()
    rcfg = recon_config or ReconConfig()
    scfg = region_config or RegionConfig()
    out = Path(out_dir)
    _check_plan_request(out, method, regions, overwrite)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    cap = capture_dir if isinstance(capture_dir, Capture) else load_capture(capture_dir)
    recon = reconstruct(cap, rcfg, progress=progress)
    timings["reconstruct"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    fr = segment(recon, scfg)
    timings["regions"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    X_EC = recon.hand_eye(cap.X_EC)
    result = plan_reconstruction(
        recon,
        fr,
        cfg,
        method,
        regions,
        capture=cap,
        X_EC=X_EC,
        progress=progress,
        workers=workers,
        session=True,
    )
    timings["plan"] = time.perf_counter() - t2
    if "session_time" in result.info:
        timings["session"] = result.info["session_time"]  # (part of "plan")
    timings["total"] = time.perf_counter() - t0
    result.info["timings"] = timings
    effective = {"reconstruction": rcfg, "regions": scfg, "planning": cfg}
    doc = {k: json.loads(json.dumps(asdict(v))) for k, v in effective.items()}
    if overwrite:  # the caller asked for files to be replaced one by one
        out = ensure_empty_dir(out, "plan", overwrite)
        write_plan_dir(out, result, recon, fr, cfg, cap.json_path, timings, doc, X_EC)
    else:  # whole or not at all: a staging folder renamed into place when complete
        with staged_dir(out, "plan") as tmp:
            write_plan_dir(tmp, result, recon, fr, cfg, cap.json_path, timings, doc, X_EC)
    result.out_dir = out
    return result


def _check_plan_request(out: Path, method: str, regions: list[str] | None, overwrite: bool) -> None:
    """Refuse before any work (and create nothing): an unknown method, a non-empty output
    folder, an empty or unknown region list."""
    if method not in METHODS:
        raise PlanningError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    if not overwrite:
        check_target(out, "plan")
    if regions is not None:
        from facewash.regions.definitions import CLEANING_MEMBERS

        if not regions:
            raise PlanningError("--regions: no region named (give at least one, or omit it)")
        _check_region_names(regions, list(CLEANING_MEMBERS))
