"""``facewash demo``: simulate -> plan -> report, end to end, on the built-in head.

``run_demo(out_dir)`` writes into the new (or empty) folder ``out_dir``::

    capture/        the simulated surround capture (+ truth.json, the true head)
    plan/           the plan directory of our planner (shared/spec/formats.md)
    plan_paper/     the same capture planned with the method's planner (method="paper")
    figures/*.png   the figures of the report
    scene.html      Meshcat scene (cell, cloud, landmarks, regions, tool poses, arm animation);
                    standalone, opens without a server
    report.html     the report: figures, tables (ours beside the method's), metrics, links
    summary.json    the numbers of the run (validity, metrics, accuracy in m, timings in s)

``build_report`` does the last three from an existing capture and plan directories.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from facewash.io.capture import Capture, Truth, ensure_empty_dir, load_capture, load_truth
from facewash.models.cell_config import CellConfig
from facewash.viz.plan_data import PlanData, Trajectory, load_plan_dir
from facewash.viz.report import Figure, Section, Table, write_report

__all__ = [
    "DemoError",
    "OutputExistsError",
    "DemoConfig",
    "run_demo",
    "build_report",
    "build_scene",
    "accuracy",
    "pre_interpolation_poses",
]


class DemoError(ValueError):
    """The demo cannot run or its inputs are inconsistent (names the folder/stage)."""


class OutputExistsError(FileExistsError, DemoError):
    """The output folder/file already holds something; nothing was overwritten. Both a
    ``FileExistsError`` and a ``ValueError`` (so the CLI reports it as one line)."""


@dataclass(frozen=True)
class DemoConfig:
    """Settings of the demo (defaults keep it to a few minutes on 2 cores).

    ``n_frames``: frames of the simulated surround capture; ``methods``: planners to run (the
    first one is "ours" and drives the scene); ``animation_rate``: frames per second (Hz) of
    the recorded arm animation; ``detail_regions``: regions that get pose/joint/step figures
    (None: all); ``transit``: seconds of the display-only joint move between regions in the
    animation; ``pose_every``: draw every n-th tool z axis in the scene; ``regions``: the
    cleaning regions to plan (None: all nine); ``animation_speed``: playback speed-up of the
    recorded animation (the planned motion takes many minutes), raised further if the
    animation would exceed ``max_animation_frames`` frames (keeps scene.html small).
    """

    # 36 frames: measured 9/9 regions valid on the default head, 77 s in all; 24 frames left
    # labial_mental at 93% coverage (below the 95% bound).
    n_frames: int = 36
    methods: tuple[str, ...] = ("ours", "paper")
    animation_rate: float = 10.0
    detail_regions: tuple[str, ...] | None = None
    transit: float = 1.0
    pose_every: int = 8
    regions: tuple[str, ...] | None = None
    animation_speed: float = 4.0
    max_animation_frames: int = 3000


def _plan_dir_name(method: str, first: bool) -> str:
    return "plan" if first else f"plan_{method}"


# --------------------------------------------------------------------------- accuracy
def _stats(e: np.ndarray) -> dict[str, float]:
    e = np.asarray(e, float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"n": 0}
    return {
        "n": int(e.size),
        "median": float(np.median(e)),
        "mean": float(np.mean(e)),
        "p95": float(np.percentile(e, 95)),
        "max": float(e.max()),
    }


def accuracy(plan: PlanData, truth: Truth) -> dict[str, Any]:
    """Perception accuracy of a plan's inputs against ground truth (m): 3D landmark error
    (located landmarks only), per coarse face area, and the fused cloud's distance to the
    true surface."""
    from facewash.perception.evaluate import cloud_distance_to_mesh, landmark_areas

    err = np.linalg.norm(plan.landmarks_B - truth.landmarks_B, axis=1)
    d = cloud_distance_to_mesh(plan.cloud_B, truth.mesh_path, truth.X_BH)
    return {
        "table": {"3D landmarks": _stats(err), "fused cloud to true surface": _stats(d)},
        "areas": {a: _stats(err[idx]) for a, idx in landmark_areas().items()},
        "missing": int(np.sum(~np.isfinite(err))),
        "landmark_errors": err,
    }


# --------------------------------------------------------------------------- scene
def _cell_config(capture: Capture, truth: Truth | None) -> CellConfig:
    if truth is None:
        return CellConfig()
    # The OBJ names its own material and texture, which Meshcat loads; a head_texture would
    # only matter for rendering (perception role) and makes Drake warn.
    return CellConfig(X_BH=truth.X_BH, head_mesh=truth.mesh_path)


def _add_other_tool_poses(meshcat: Any, others: Mapping[str, PlanData], every: int) -> None:
    """The tool poses of the other methods' plans, green, hidden at first (under
    ``tool_poses_NAME``; toggle them in the Meshcat controls)."""
    from facewash.viz.meshcat_scene import add_tool_poses

    for m, other in others.items():
        for tr in other.trajectories.values():
            if len(tr.t):
                add_tool_poses(
                    meshcat,
                    f"tool_poses_{m}/{tr.name}",
                    tr.X_BT,
                    rgb=(0.1, 0.8, 0.2),
                    arrow_rgb=(0.1, 0.5, 0.1),
                    every=every,
                )
        meshcat.SetProperty(f"tool_poses_{m}", "visible", False)  # toggle on in the controls


def _animate_trajectories(
    scene: Any, trajs: list[Trajectory], config: DemoConfig
) -> tuple[int, list[Any], float]:
    """Record the arm playing ``trajs`` in turn (joined by display-only transit moves),
    sped up so that it fits ``max_animation_frames``. Returns (frames, each trajectory's
    span in the animation, playback speed-up)."""
    from facewash.viz.meshcat_scene import animate_joint_trajectory, chain_trajectories

    frames, spans, speed = 0, [], float(config.animation_speed)
    if trajs:
        t, Q, spans = chain_trajectories([(tr.t, tr.Q) for tr in trajs], transit=config.transit)
        total = float(t[-1] - t[0])
        speed = max(speed, total * config.animation_rate / max(config.max_animation_frames, 1))
        frames = animate_joint_trajectory(scene, t / speed, Q, frame_rate=config.animation_rate)
    return frames, spans, speed


def build_scene(
    path: str | Path,
    plan: PlanData,
    cell_config: CellConfig,
    config: DemoConfig | None = None,
    others: Mapping[str, PlanData] | None = None,
) -> tuple[Path, dict[str, Any]]:
    """Write the standalone Meshcat scene of ``plan`` (``scene.html``): the cell of
    ``cell_config``, the fused cloud, landmarks, cleaning regions, tool poses per region and
    the arm playing every region's trajectory in turn. The tool poses of ``others`` (plans of
    other methods, by name) are drawn too, in green under ``tool_poses_NAME`` (toggle them in
    the Meshcat controls). Returns the path and a summary."""
    from facewash.viz.meshcat_scene import (
        add_cell_scene,
        add_landmarks,
        add_point_cloud,
        add_regions,
        add_tool_poses,
        export_html,
        set_view,
        start_meshcat,
    )

    config = config or DemoConfig()
    meshcat = start_meshcat()
    trajs = [tr for tr in plan.trajectories.values() if len(tr.t) >= 2]
    # The cell at the first planned joints, the cloud, landmarks and regions.
    q0 = trajs[0].Q[0] if trajs else np.zeros(6)
    scene = add_cell_scene(meshcat, cell_config, q=q0)
    add_point_cloud(meshcat, "face_cloud", plan.cloud_B, colors=plan.colors)
    n_lm = add_landmarks(meshcat, "landmarks", plan.landmarks_B)
    if plan.cleaning:
        add_regions(meshcat, "cleaning_regions", plan.cleaning)
    # The tool poses of this plan, then of the others.
    for tr in trajs:
        add_tool_poses(meshcat, f"tool_poses/{tr.name}", tr.X_BT, every=config.pose_every)
    _add_other_tool_poses(meshcat, others or {}, config.pose_every)
    # The arm animation, the camera and the standalone HTML.
    frames, spans, speed = _animate_trajectories(scene, trajs, config)
    p_head = np.asarray(cell_config.X_BH)[:3, 3]
    set_view(meshcat, p_head + np.array([-0.12, 0.0, 0.0]), p_head + np.array([-0.35, -0.5, 0.2]))
    out = export_html(meshcat, path)
    info = {
        "landmarks": n_lm,
        "regions": len(plan.cleaning),
        "trajectories": [tr.name for tr in trajs],
        "animation_frames": frames,
        "animation_speed": speed,
        "animation_spans": {tr.name: s for tr, s in zip(trajs, spans, strict=True)},
        "bytes": out.stat().st_size,
    }
    del scene, meshcat  # stop the server
    return out, info


# --------------------------------------------------------------------------- figures
def pre_interpolation_poses(
    entry: Mapping[str, Any], tr: Trajectory, region_plan: Any = None
) -> tuple[np.ndarray, str]:
    """The reachable (pre-interpolation) poses of a region if ``plan.json`` (or the in-memory
    ``RegionPlan``) lists them, else the trajectory samples closest to the region's waypoints
    (if listed), else every n-th sample (~40 shown)."""
    for key in ("knots_X_BT", "reachable_X_BT", "X_knots", "knots"):
        v = entry.get(key)
        if v is None and region_plan is not None:
            v = getattr(region_plan, key, None)
        if v is not None and len(v):
            X = np.asarray(v, float)
            if X.ndim == 3 and X.shape[1:] == (4, 4):
                return X, "reachable poses"
    wp = entry.get("waypoints_B") or entry.get("waypoints")
    if wp is None and region_plan is not None:
        wp = getattr(region_plan, "waypoints_B", None)
    if wp is not None and len(wp):
        W = np.asarray(wp, float).reshape(-1, 3)
        d = np.linalg.norm(tr.X_BT[None, :, :3, 3] - W[:, None, :], axis=2)
        idx = np.unique(np.argmin(d, axis=1))
        return tr.X_BT[idx], "samples at the waypoints"
    k = max(1, len(tr.t) // 40)
    return tr.X_BT[::k], f"every {k}th sample"


def _views(capture: Capture):
    from facewash.viz.plots import PhotoView

    out = []
    for name in ("left", "front", "right"):
        fr = capture.anchors().get(name)
        if fr is not None:
            out.append(
                PhotoView(name, capture.load_color(fr), capture.camera.K(), fr.X_BE @ capture.X_EC)
            )
    return out


def _table_figure(t: Table, path: Path) -> Path:
    from facewash.viz.plots import plot_table

    return plot_table(t.header, t.rows, path, title=t.caption, highlight=t.marks)


def _rel(p: Path, root: Path) -> str:
    return p.relative_to(root).as_posix()


class _Progress:
    def __init__(self, total: int, desc: str, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="fig", file=sys.stderr, leave=True)

    def step(self, what: str) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(what, refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@dataclass
class _ReportInputs:
    """What every section of the report reads: the loaded capture, truth and plans (by
    method, ours first), their per-region entries of plan.json and the output folders."""

    out: Path
    figs: Path
    capture: Capture
    truth: Truth | None
    plans: dict[str, PlanData]
    metas: dict[str, dict[str, Any]]
    detail: list[str]
    config: DemoConfig

    @property
    def methods(self) -> list[str]:
        return list(self.plans)

    @property
    def ours(self) -> PlanData:
        return self.plans[self.methods[0]]

    def figure(self, path: Path, caption: str) -> Figure:
        """A figure written under ``out`` (linked relative to it)."""
        return Figure(_rel(path, self.out), caption)


def _load_report_inputs(
    out: Path, capture_dir: str | Path, plan_dirs: Mapping[str, str | Path], config: DemoConfig
) -> _ReportInputs:
    """Refuse an existing scene/report, load the capture, truth and plans, make ``figures/``."""
    for name in ("scene.html", "report.html"):
        if (out / name).exists():
            raise OutputExistsError(f"{out / name}: exists; choose a new output folder")
    if not plan_dirs:
        raise DemoError("build_report: no plan directories given")
    capture = load_capture(capture_dir)
    truth = load_truth(capture_dir) if (Path(capture_dir) / "truth.json").is_file() else None
    plans = {m: load_plan_dir(d) for m, d in plan_dirs.items()}
    ours = plans[next(iter(plans))]
    figs = ensure_empty_dir(out / "figures", "figures")
    metas = {m: p.region_meta() for m, p in plans.items()}
    detail = [
        n for n in ours.trajectories if config.detail_regions is None or n in config.detail_regions
    ]
    return _ReportInputs(out, figs, capture, truth, plans, metas, detail, config)


def _perception_section(inp: _ReportInputs, summary: dict[str, Any]) -> Section:
    """Landmark and cloud accuracy against truth.json (recorded in ``summary``), if any."""
    from facewash.viz.plots import plot_bars
    from facewash.viz.tables import perception_table

    sec = Section("Perception", anchor="perception")
    if inp.truth is None:
        sec.paragraphs = ["No truth.json in the capture: accuracy not measured."]
        return sec
    acc = accuracy(inp.ours, inp.truth)
    summary["accuracy"] = acc["table"]
    areas = [a for a, s in acc["areas"].items() if s.get("n")]
    f = plot_bars(
        areas,
        {
            "median": [1e3 * acc["areas"][a]["median"] for a in areas],
            "p95": [1e3 * acc["areas"][a]["p95"] for a in areas],
        },
        inp.figs / "landmark_error_by_area.png",
        ylabel="3D landmark error (mm)",
        title="landmark error against the true landmarks, by face area",
    )
    sec.tables = [perception_table(acc["table"])]
    sec.figures = [inp.figure(f, "3D landmark error by face area")]
    sec.paragraphs = [
        f"{468 - acc['missing']} of 468 landmarks located; {acc['missing']} left out "
        "(null in landmarks.json). Errors are Euclidean distances in the base frame.",
    ]
    return sec


def _regions_section(inp: _ReportInputs, bar: _Progress) -> Section:
    """Tables 1-3 (ours beside the method's) and the regions drawn over the anchor photos."""
    from facewash.viz.plots import plot_regions_over_photos
    from facewash.viz.tables import anatomical_table, cleaning_table, threshold_table

    ours, rdoc = inp.ours, inp.ours.regions_doc
    t1, t2, t3 = anatomical_table(rdoc), threshold_table(rdoc), cleaning_table(rdoc)
    figures = []
    views = _views(inp.capture)
    if views and (ours.anatomical or ours.cleaning):
        groups = {}
        if ours.anatomical:
            groups["anatomical"] = ours.anatomical
        if ours.cleaning:
            groups["cleaning"] = ours.cleaning
        f = plot_regions_over_photos(views, groups, inp.figs / "regions_over_photos.png")
        figures.append(
            inp.figure(f, "anatomical (16) and cleaning (9) regions over each anchor photo")
        )
    bar.step("regions")
    for i, t in enumerate((t1, t2, t3)):
        f = _table_figure(t, inp.figs / f"table{i + 1}.png")
        figures.append(inp.figure(f, t.caption))
    bar.step("tables")
    return Section(
        "Regions and curvature",
        paragraphs=[
            "Our features are computed on the fused cloud; the method's values are its "
            "published tables. Marked cells exceed our complexity threshold.",
            *[str(w) for w in rdoc.get("warnings", [])],
        ],
        tables=[t1, t2, t3],
        figures=figures,
        anchor="regions",
    )


def _coverage_figures(inp: _ReportInputs) -> list[Figure]:
    """The coverage of every cleaning region by method (none without trajectories)."""
    from facewash.viz.plots import plot_bars

    names = list(inp.ours.trajectories)
    if not names:
        return []
    cov = {
        m: [
            100.0
            * float(
                inp.metas[m].get(n, {}).get("metrics", inp.metas[m].get(n, {})).get("coverage")
                or np.nan
            )
            for n in names
        ]
        for m in inp.methods
    }
    f = plot_bars(
        names,
        cov,
        inp.figs / "coverage.png",
        ylabel="coverage (%)",
        title="coverage per cleaning region",
    )
    return [inp.figure(f, "coverage of the cleanable region points")]


def _region_subsection(inp: _ReportInputs, n: str, region_plan: Any, bar: _Progress) -> Section:
    """Region ``n``: our tool poses before/after interpolation, the joints (the other
    method's dashed), the step sizes and, for the first detailed region, the other method's
    poses."""
    from facewash.viz.plots import plot_joint_sequence, plot_pose_sequence, plot_step_deltas

    methods, figs = inp.methods, inp.figs
    tr = inp.ours.trajectories[n]
    Xb, lbl = pre_interpolation_poses(inp.metas[methods[0]].get(n, {}), tr, region_plan)
    sub = Section(n.replace("_", " "))
    f1 = plot_pose_sequence(
        tr.X_BT,
        figs / f"{n}_poses.png",
        X_before=Xb,
        labels=(lbl, "interpolated poses"),
        title=f"{n}: tool poses ({methods[0]})",
    )
    bar.step(f"{n} poses")
    other = next(
        (inp.plans[m].trajectories.get(n) for m in methods[1:] if n in inp.plans[m].trajectories),
        None,
    )
    f2 = plot_joint_sequence(
        tr.Q,
        figs / f"{n}_joints.png",
        t=tr.t,
        Q_other=None if other is None else other.Q,
        t_other=None if other is None else other.t,
        labels=(methods[0], methods[1] if len(methods) > 1 else ""),
        title=f"{n}: joint sequence ({methods[0]} solid"
        + (f", {methods[1]} dashed)" if other is not None else ")"),
    )
    bar.step(f"{n} joints")
    pc = inp.ours.meta.get("parameters", {})
    f3 = plot_step_deltas(
        tr.X_BT,
        tr.Q,
        figs / f"{n}_steps.png",
        max_step=pc.get("max_step"),
        max_rot_step=pc.get("max_rot_step"),
        max_joint_step=pc.get("max_joint_step"),
    )
    bar.step(f"{n} steps")
    sub.figures = [
        inp.figure(f1, f"{n}: position and attitude, before ({lbl}) and after interpolation"),
        inp.figure(f2, f"{n}: joints vs time"),
        inp.figure(f3, f"{n}: per-step translation, rotation and joint changes"),
    ]
    if n == inp.detail[0] and other is not None:  # the method's figure beside ours, once
        m1 = methods[1]
        Xo, lo = pre_interpolation_poses(inp.plans[m1].region_meta().get(n, {}), other)
        f4 = plot_pose_sequence(
            other.X_BT,
            figs / f"{n}_poses_{m1}.png",
            X_before=Xo,
            labels=(lo, "interpolated poses"),
            title=f"{n}: tool poses ({m1})",
        )
        sub.figures.insert(1, inp.figure(f4, f"{n}: the same for method '{m1}'"))
    return sub


def _plans_section(
    inp: _ReportInputs, results: Mapping[str, Any] | None, bar: _Progress
) -> Section:
    """The plan metrics tables, the coverage figure and one subsection per detailed region
    (``results``: the in-memory plans by method, for the pre-interpolation poses)."""
    from facewash.viz.tables import method_comparison_table, plan_metrics_table

    methods, plans = inp.methods, inp.plans
    plan_tables = [plan_metrics_table(inp.metas[m], m) for m in methods]
    if len(methods) > 1:
        plan_tables.insert(0, method_comparison_table(inp.metas))
    plan_figs = _coverage_figures(inp)
    bar.step("metrics")
    region_subs = []
    for n in inp.detail:
        rp = None
        if results is not None and methods[0] in results:
            rp = getattr(results[methods[0]], "regions", {}).get(n)
        region_subs.append(_region_subsection(inp, n, rp, bar))
    return Section(
        "Motion plans",
        paragraphs=[
            f"Plan '{m}': {'VALID' if plans[m].valid else 'NOT valid'}, "
            f"{len(plans[m].trajectories)} trajectories, total "
            f"{sum(t.duration for t in plans[m].trajectories.values()):.1f} s."
            for m in methods
        ],
        tables=plan_tables,
        figures=plan_figs,
        anchor="plans",
        subsections=region_subs,
    )


def _method_summaries(inp: _ReportInputs) -> dict[str, Any]:
    """Validity, per-region entries of plan.json and total duration (s) of every plan."""
    return {
        m: {
            "valid": inp.plans[m].valid,
            "regions": {n: inp.metas[m].get(n, {}) for n in inp.metas[m]},
            "duration": sum(t.duration for t in inp.plans[m].trajectories.values()),
        }
        for m in inp.methods
    }


def _scene_section(
    inp: _ReportInputs, plan_dirs: Mapping[str, str | Path], scene_info: Mapping[str, Any]
) -> Section:
    """What the 3D scene shows, with links to it and to each plan.json."""
    out, config = inp.out, inp.config
    links = [("scene.html", "3D scene with the arm animation (Meshcat, standalone)")]
    for m, d in plan_dirs.items():
        d = Path(d)
        try:
            links.append((_rel(d.resolve(), out.resolve()) + "/plan.json", f"plan.json ({m})"))
        except ValueError:
            pass
    return Section(
        "3D scene",
        paragraphs=[
            "The cell (RM65-6F, cleaning device, D435, the true head), the fused cloud, the "
            "landmarks, the cleaning regions, the tool poses (red dots, blue segments: the tool "
            "z axis ending at the TCP; green, hidden at first: the other methods' plans) and "
            "the arm playing every region in turn "
            f"({scene_info['animation_frames']} frames at {config.animation_rate:g} Hz, "
            f"played {scene_info['animation_speed']:.3g}x faster than planned). "
            f"Moves between regions are straight joint-space moves of {config.transit:g} s "
            "shown for continuity only; they are not part of the plan.",
        ],
        links=links,
        anchor="scene",
    )


def _execute_checks(plan_dirs: Mapping[str, str | Path]) -> list[list[object]]:
    """One row per plan: would ``facewash execute`` accept it (hardware.plan_file checks)?"""
    from facewash.hardware.plan_file import load_plan

    rows: list[list[object]] = []
    for m, d in plan_dirs.items():
        try:
            load_plan(Path(d))
            rows.append([m, "yes", ""])
        except ValueError as e:
            rows.append([m, "no", str(e)])
    return rows


def _timing_rows(inp: _ReportInputs, timings: Mapping[str, float] | None) -> list[list[object]]:
    """The run's stage times (s); under "plan (m)", the planner's own stage times."""
    rows: list[list[object]] = []
    for k, v in (timings or {}).items():
        rows.append([k, v])
        for m in inp.methods:  # under "plan (m)": the planner's own stage times (plan.json)
            if k == f"plan ({m})":
                for a, b in (inp.plans[m].meta.get("timings") or {}).items():
                    if isinstance(b, int | float) and a != "total":
                        rows.append([f"  of which {a}", float(b)])
    return rows


def _summary_section(
    inp: _ReportInputs,
    capture_dir: str | Path,
    exec_rows: list[list[object]],
    timings: Mapping[str, float] | None,
) -> Section:
    """The capture and plan validity, the executor's checks and the run times."""
    rows = _timing_rows(inp, timings)
    plans = inp.plans
    return Section(
        "Summary",
        paragraphs=[
            f"Capture {Path(capture_dir).name}: {len(inp.capture.frames)} frames; plans: "
            + ", ".join(f"{m} {'valid' if plans[m].valid else 'NOT valid'}" for m in inp.methods)
        ],
        tables=[
            Table(
                ["plan", "accepted by facewash execute", "reason"],
                exec_rows,
                "Plan checks of the executor (hardware.plan_file.load_plan)",
                marks=[(i, 1) for i, r in enumerate(exec_rows) if r[1] == "no"],
            )
        ]
        + ([Table(["stage", "time s"], rows, "Run time")] if rows else []),
        links=[("scene.html", "open the 3D scene")],
        anchor="summary",
    )


def build_report(
    out_dir: str | Path,
    capture_dir: str | Path,
    plan_dirs: Mapping[str, str | Path],
    timings: Mapping[str, float] | None = None,
    config: DemoConfig | None = None,
    progress: bool = True,
    results: Mapping[str, Any] | None = None,
) -> tuple[Path, dict[str, Any]]:
    """Figures (``out_dir/figures``), the Meshcat scene (``scene.html``) and ``report.html``
    from a capture and plan directories keyed by method (the first is ours). ``out_dir`` may
    already hold the capture/plan folders, but ``figures/``, ``scene.html`` and
    ``report.html`` must not exist. ``results`` (optional, by method) are the in-memory
    ``PlanResult``s, used for what the plan directory does not hold (the pre-interpolation
    poses). Returns the report path and the numbers shown."""
    config = config or DemoConfig()
    out = Path(out_dir)
    # Load the capture, truth and plans; refuse an existing report.
    inp = _load_report_inputs(out, capture_dir, plan_dirs, config)
    bar = _Progress(7 + 3 * len(inp.detail), "report", progress)
    summary: dict[str, Any] = {"methods": {}}
    # Perception accuracy against the truth (if the capture has one).
    perception_sec = _perception_section(inp, summary)
    bar.step("perception")
    # Regions over the photos and tables 1-3.
    regions_sec = _regions_section(inp, bar)
    # Plan metrics and the per-region figures.
    plans_sec = _plans_section(inp, results, bar)
    summary["methods"] = _method_summaries(inp)
    # The Meshcat scene, with the other methods' tool poses.
    others = {m: inp.plans[m] for m in inp.methods[1:]}
    _, summary["scene"] = build_scene(
        out / "scene.html", inp.ours, _cell_config(inp.capture, inp.truth), config, others
    )
    bar.step("scene")
    scene_sec = _scene_section(inp, plan_dirs, summary["scene"])
    # Would the executor accept the plans?
    exec_rows = _execute_checks(plan_dirs)
    summary["execute_ready"] = {r[0]: r[1] == "yes" for r in exec_rows}
    # The summary section and the report.
    summ = _summary_section(inp, capture_dir, exec_rows, timings)
    report = write_report(
        out / "report.html",
        "facewash: face-cleaning plan report",
        [summ, perception_sec, regions_sec, plans_sec, scene_sec],
        subtitle=f"capture {inp.capture.root}",
    )
    bar.step("report")
    bar.close()
    return report, summary


# --------------------------------------------------------------------------- demo
def _print_summary(summary: Mapping[str, Any], timings: Mapping[str, float], report: Path) -> None:
    lines = []
    methods = list(summary["methods"])
    names: list[str] = []
    for m in methods:
        names += [n for n in summary["methods"][m]["regions"] if n not in names]
    head = f"{'region':<20}" + "".join(f"{m + ' valid':>12}{m + ' cov%':>11}" for m in methods)
    lines.append(head)
    for n in names:
        row = f"{n:<20}"
        for m in methods:
            e = summary["methods"][m]["regions"].get(n, {})
            met = e.get("metrics", e)
            cov = met.get("coverage")
            row += f"{str(e.get('valid', '-')):>12}" + (
                f"{100 * cov:>11.1f}" if cov is not None else f"{'-':>11}"
            )
        lines.append(row)
    if "accuracy" in summary:
        lm = summary["accuracy"]["3D landmarks"]
        cl = summary["accuracy"]["fused cloud to true surface"]
        lines.append(
            f"landmark error median {1e3 * lm.get('median', np.nan):.2f} mm (n={lm.get('n')}), "
            f"cloud-to-surface median {1e3 * cl.get('median', np.nan):.2f} mm"
        )
    lines.append("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()))
    print("\n".join(lines))
    print(f"report: {report.resolve()}")
    print(f"scene:  {(report.parent / 'scene.html').resolve()}")


def run_demo(
    out_dir: str | Path,
    seed: int = 0,
    n_frames: int | None = None,
    config: DemoConfig | None = None,
    progress: bool = True,
) -> int:
    """Simulate a capture of the built-in head, plan it (ours and the method's planner) and
    write the HTML report into the new or empty folder ``out_dir`` (a non-empty one is
    refused, nothing is overwritten). Prints a summary table and where the report is.
    Returns 0 when the report was written (plans may still be invalid: see the report)."""
    try:
        out = ensure_empty_dir(Path(out_dir), "demo output")  # refuse before any work
    except FileExistsError as e:
        raise OutputExistsError(str(e)) from None
    from facewash.planning.config import PlanConfig
    from facewash.planning.pipeline import plan
    from facewash.sim.simulate import SimConfig, simulate_capture

    config = config or DemoConfig()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    n = int(n_frames) if n_frames is not None else config.n_frames
    print(f"[1/3] simulating a {n}-frame surround capture of the built-in head (seed {seed})")
    cap = simulate_capture(out / "capture", SimConfig(seed=seed, n_frames=n), progress=progress)
    timings["simulate"] = time.perf_counter() - t0
    plan_dirs: dict[str, Path] = {}
    results: dict[str, Any] = {}
    for i, m in enumerate(config.methods):
        t1 = time.perf_counter()
        d = out / _plan_dir_name(m, i == 0)
        print(f"[2/3] planning with method '{m}' -> {d}")
        kw = {} if config.regions is None else {"regions": list(config.regions)}
        results[m] = plan(cap, d, PlanConfig(), method=m, progress=progress, **kw)
        plan_dirs[m] = d
        timings[f"plan ({m})"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    print("[3/3] figures, 3D scene and report")
    report, summary = build_report(out, cap, plan_dirs, timings, config, progress, results)
    timings["report"] = time.perf_counter() - t2
    timings["total"] = time.perf_counter() - t0
    _write_summary_json(out / "summary.json", summary, timings)
    _print_summary(summary, timings, report)
    return 0


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def _write_summary_json(
    path: Path, summary: Mapping[str, Any], timings: Mapping[str, float]
) -> Path:
    """The numbers of the run (validity, metrics, accuracy in m, timings in s) as JSON; the
    bulky per-region pose lists stay in plan.json."""
    import json

    bulky = ("waypoints_B", "knots_X_BT")
    doc: dict[str, Any] = {"format": "facewash.demo_summary/1", "timings": dict(timings)}
    for k, v in summary.items():
        if k == "methods":
            v = {
                m: {
                    **d,
                    "regions": {
                        n: {a: b for a, b in e.items() if a not in bulky}
                        for n, e in d.get("regions", {}).items()
                    },
                }
                for m, d in v.items()
            }
        doc[k] = v
    path.write_text(json.dumps(_jsonable(doc), indent=1))
    return path
