"""PNG figures of the method from plain arrays (matplotlib, no pyplot: safe headless).

Poses are (N, 4, 4) arrays ``X_BT`` of the tool TCP in the arm base frame {B} (m); joints
(N, 6) rad; images RGB uint8. Figures show millimetres and degrees. Every function writes one
PNG and returns its path; it refuses to overwrite an existing file unless ``overwrite``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from facewash.robot.rm65 import Q_LOWER, Q_UPPER
from facewash.robot.transforms import rpy_zyx

__all__ = [
    "PlotError",
    "PhotoView",
    "pose_components",
    "step_sizes",
    "plot_pose_sequence",
    "plot_joint_sequence",
    "plot_step_deltas",
    "plot_regions_over_photos",
    "plot_table",
    "plot_bars",
]

DPI = 100


class PlotError(ValueError):
    """Bad input to a plot function (the message names the argument)."""


def _new_figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path, overwrite: bool) -> Path:
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise PlotError(f"{path}: figures are written as PNG; give a .png path")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: exists; not overwritten")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, facecolor="white")
    return path


def _poses(X: np.ndarray, what: str) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.ndim != 3 or X.shape[1:] != (4, 4) or len(X) == 0:
        raise PlotError(f"{what}: expected (N, 4, 4) poses, got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise PlotError(f"{what}: poses contain NaN/inf")
    return X


def _joints(Q: np.ndarray, what: str) -> np.ndarray:
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != 6 or len(Q) == 0:
        raise PlotError(f"{what}: expected (N, 6) joint angles (rad), got {Q.shape}")
    return Q


def pose_components(X_BT: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (N, 3) m and attitude as roll, pitch, yaw (N, 3) rad (Z-Y-X, the RM65
    controller's Euler convention), unwrapped along the sequence so plots have no 2 pi jumps."""
    X = _poses(X_BT, "pose_components: X_BT")
    p = X[:, :3, 3].copy()
    rpy = np.array([rpy_zyx(R) for R in X[:, :3, :3]])
    return p, np.unwrap(rpy, axis=0)


def step_sizes(X_BT: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-step TCP translation (N-1,) m and rotation (N-1,) rad between consecutive poses."""
    X = _poses(X_BT, "step_sizes: X_BT")
    dp = np.linalg.norm(np.diff(X[:, :3, 3], axis=0), axis=1)
    # trace(Ra^T Rb) = sum_ij Ra_ij Rb_ij; the geodesic angle follows from the trace.
    tr = np.einsum("nij,nij->n", X[:-1, :3, :3], X[1:, :3, :3])
    dr = np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))
    return dp, dr


_XYZ = ("x", "y", "z")
_RPY = ("roll", "pitch", "yaw")
_C3 = ("tab:red", "tab:green", "tab:blue")


def _pose_axes(ax_p, ax_r, X: np.ndarray, label: str, marker: str | None) -> None:
    p, rpy = pose_components(X)
    k = np.arange(len(X))
    for i in range(3):
        ax_p.plot(k, 1e3 * p[:, i], color=_C3[i], marker=marker, ms=3, lw=1.2, label=_XYZ[i])
        ax_r.plot(
            k, np.rad2deg(rpy[:, i]), color=_C3[i], marker=marker, ms=3, lw=1.2, label=_RPY[i]
        )
    ax_p.set_title(f"{label}: position ({len(X)} poses)")
    ax_r.set_title(f"{label}: attitude")
    ax_p.set_ylabel("mm in {B}")
    ax_r.set_ylabel("deg (Z-Y-X roll/pitch/yaw)")
    ax_r.set_xlabel("sample index")
    for ax in (ax_p, ax_r):
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)


def plot_pose_sequence(
    X_after: np.ndarray,
    path: str | Path,
    X_before: np.ndarray | None = None,
    title: str = "",
    labels: tuple[str, str] = ("reachable poses", "interpolated poses"),
    overwrite: bool = False,
) -> Path:
    """Tool pose sequence before and after interpolation: position components (mm) and
    attitude components (deg) vs sample index; one column per sequence (``X_before`` first,
    if given). Poses (N, 4, 4) in {B}."""
    X_after = _poses(X_after, "plot_pose_sequence: X_after")
    cols = [(X_before, labels[0])] if X_before is not None else []
    cols.append((X_after, labels[1]))
    fig = _new_figure(5.5 * len(cols), 6.5)
    axes = fig.subplots(2, len(cols), squeeze=False)
    for j, (X, label) in enumerate(cols):
        X = _poses(X, f"plot_pose_sequence: {label}")
        _pose_axes(axes[0, j], axes[1, j], X, label, "o" if len(X) <= 60 else None)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path, overwrite)


def plot_joint_sequence(
    Q: np.ndarray,
    path: str | Path,
    t: np.ndarray | None = None,
    title: str = "",
    show_limits: bool = True,
    Q_other: np.ndarray | None = None,
    t_other: np.ndarray | None = None,
    labels: tuple[str, str] = ("", ""),
    overwrite: bool = False,
) -> Path:
    """Joint sequence (deg) of the six joints vs time ``t`` (s) or sample index; ``Q_other``
    (e.g. the method's plan of the same region, times ``t_other``) is drawn dashed on the same
    axes. The tightest joint-limit margin is noted."""
    Q = _joints(Q, "plot_joint_sequence: Q")
    fig = _new_figure(8.0, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(Q)) if t is None else np.asarray(t, dtype=float)
    if x.shape != (len(Q),):
        raise PlotError(f"plot_joint_sequence: t shape {x.shape} != ({len(Q)},)")
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
    for j in range(6):
        name = f"j{j + 1}" + (f" {labels[0]}" if labels[0] else "")
        ax.plot(x, np.rad2deg(Q[:, j]), color=colors[j], lw=1.4, label=name)
    if Q_other is not None:
        Qo = _joints(Q_other, "plot_joint_sequence: Q_other")
        xo = np.arange(len(Qo)) if t_other is None else np.asarray(t_other, dtype=float)
        if xo.shape != (len(Qo),):
            raise PlotError(f"plot_joint_sequence: t_other shape {xo.shape} != ({len(Qo)},)")
        for j in range(6):
            ax.plot(
                xo,
                np.rad2deg(Qo[:, j]),
                color=colors[j],
                lw=1.0,
                ls="--",
                label=f"j{j + 1} {labels[1]}" if j == 0 else None,
            )
    if show_limits:
        margin = np.minimum(Q - Q_LOWER, Q_UPPER - Q).min()
        ax.text(
            0.01,
            0.02,
            f"closest joint limit: {np.rad2deg(margin):.1f} deg away",
            transform=ax.transAxes,
            fontsize=8,
        )
    ax.set_xlabel("sample index" if t is None else "t (s)")
    ax.set_ylabel("joint angle (deg)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    ax.set_title(title or "joint sequence")
    fig.tight_layout()
    return _save(fig, path, overwrite)


def plot_step_deltas(
    X_BT: np.ndarray,
    Q: np.ndarray,
    path: str | Path,
    max_step: float | None = None,
    max_rot_step: float | None = None,
    max_joint_step: float | None = None,
    title: str = "",
    overwrite: bool = False,
) -> Path:
    """Per-step TCP translation (mm), TCP rotation (deg) and per-joint change (deg) between
    consecutive samples, with the plan's bounds (m, rad, rad) drawn as dashed lines."""
    X = _poses(X_BT, "plot_step_deltas: X_BT")
    Q = _joints(Q, "plot_step_deltas: Q")
    if len(X) != len(Q):
        raise PlotError(f"plot_step_deltas: X_BT has {len(X)} poses but Q {len(Q)} rows")
    if len(X) < 2:
        raise PlotError("plot_step_deltas: need at least 2 samples")
    dp, dr = step_sizes(X)
    dq = np.abs(np.diff(Q, axis=0))
    k = np.arange(1, len(X))
    fig = _new_figure(8.0, 7.0)
    a1, a2, a3 = fig.subplots(3, 1, sharex=True)
    a1.plot(k, 1e3 * dp, lw=1.0, color="tab:blue")
    a1.set_ylabel("TCP step (mm)")
    a2.plot(k, np.rad2deg(dr), lw=1.0, color="tab:orange")
    a2.set_ylabel("TCP rotation (deg)")
    for j in range(6):
        a3.plot(k, np.rad2deg(dq[:, j]), lw=0.9, label=f"j{j + 1}")
    a3.set_ylabel("|joint step| (deg)")
    a3.set_xlabel("step index")
    a3.legend(fontsize=7, ncol=6, loc="upper right")
    for ax, bound, scale in (
        (a1, max_step, 1e3),
        (a2, max_rot_step, 180 / np.pi),
        (a3, max_joint_step, 180 / np.pi),
    ):
        if bound is not None:
            ax.axhline(scale * bound, color="k", ls="--", lw=0.8, label="bound")
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_ylim(bottom=0.0)
    a1.set_title(
        title
        or f"per-step deltas (max {1e3 * dp.max():.2f} mm, {np.rad2deg(dr.max()):.2f} deg, "
        f"joint {np.rad2deg(dq.max()):.2f} deg)"
    )
    fig.tight_layout()
    return _save(fig, path, overwrite)


@dataclass
class PhotoView:
    """An anchor photo: RGB ``image`` (H, W, 3) uint8, camera matrix ``K`` (3x3, pixels,
    OpenCV convention) and the camera pose ``X_BC`` (4x4, optical frame in {B})."""

    name: str
    image: np.ndarray
    K: np.ndarray
    X_BC: np.ndarray


def _project_visible(
    p_B: np.ndarray, view: PhotoView, cell_px: int = 3, tol: float = 0.006
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) of points and a mask of those in the image and not hidden
    behind other points (a coarse z-buffer with ``cell_px`` bins and ``tol`` m slack)."""
    X = np.asarray(view.X_BC, float)
    p_C = (p_B - X[:3, 3]) @ X[:3, :3]
    z = p_C[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (p_C @ np.asarray(view.K, float).T)[:, :2] / z[:, None]
    h, w = view.image.shape[:2]
    ok = (z > 0.01) & np.all(np.isfinite(uv), axis=1)
    ok &= (uv[:, 0] >= -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] < h - 0.5)
    if not ok.any():
        return uv, ok
    bins = (np.round(uv[ok]) // cell_px).astype(np.int64)
    key = bins[:, 1] * (w // cell_px + 2) + bins[:, 0]
    zmin = np.full(key.max() + 1, np.inf)
    np.minimum.at(zmin, key, z[ok])
    front = z[ok] <= zmin[key] + tol
    idx = np.flatnonzero(ok)
    ok[idx[~front]] = False
    return uv, ok


def plot_regions_over_photos(
    views: Sequence[PhotoView],
    groups: Mapping[str, Mapping[str, np.ndarray]],
    path: str | Path,
    colors: Mapping[str, Sequence[float]] | None = None,
    title: str = "",
    overwrite: bool = False,
) -> Path:
    """Regions drawn over each anchor photo: one row per group (e.g. ``{"anatomical": {...},
    "cleaning": {...}}``, each mapping region key -> points (N, 3) m in {B}), one column per
    view. Points hidden behind other region points are not drawn."""
    if not views:
        raise PlotError("plot_regions_over_photos: no views")
    if not groups:
        raise PlotError("plot_regions_over_photos: no region groups")
    from facewash.viz.meshcat_scene import region_colors

    fig = _new_figure(4.2 * len(views), 3.4 * len(groups) + 0.4)
    axes = fig.subplots(len(groups), len(views), squeeze=False)
    for i, (gname, regions) in enumerate(groups.items()):
        cols = dict(region_colors(list(regions)))
        if colors:
            cols.update({k: tuple(v[:3]) for k, v in colors.items() if k in cols})
        keys = list(regions)
        pts = [np.asarray(regions[k], float).reshape(-1, 3) for k in keys]
        allp = np.concatenate(pts) if pts else np.zeros((0, 3))
        lab = np.concatenate([np.full(len(p), n) for n, p in enumerate(pts)]) if pts else []
        for j, view in enumerate(views):
            img = np.asarray(view.image)
            if img.ndim != 3 or img.shape[2] != 3:
                raise PlotError(f"plot_regions_over_photos: view {view.name} image {img.shape}")
            ax = axes[i, j]
            ax.imshow(img)
            uv, ok = _project_visible(allp, view)
            for n, k in enumerate(keys):
                m = ok & (lab == n)
                if m.any():
                    ax.scatter(uv[m, 0], uv[m, 1], s=1.0, color=cols[k], alpha=0.55, lw=0, label=k)
            ax.set_title(f"{gname} regions, {view.name} view", fontsize=9)
            ax.set_axis_off()
            if j == len(views) - 1:
                handles = [
                    ax.scatter([], [], s=20, color=cols[k], label=k.replace("_", " ")) for k in keys
                ]
                ax.legend(
                    handles=handles,
                    fontsize=6,
                    loc="center left",
                    bbox_to_anchor=(1.0, 0.5),
                    frameon=False,
                )
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path, overwrite)


def _cell(v: object) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if not np.isfinite(v):
            return "-"
        a = abs(v)
        return f"{v:.3f}" if a < 1 else f"{v:.2f}" if a < 100 else f"{v:.1f}"
    return str(v)


def plot_table(
    header: Sequence[str],
    rows: Sequence[Sequence[object]],
    path: str | Path,
    title: str = "",
    highlight: Sequence[tuple[int, int]] = (),
    overwrite: bool = False,
) -> Path:
    """A table as a figure (e.g. the curvature table, ours beside the method's). Numbers are
    formatted to 3 significant-ish digits, None/NaN shown as '-'; ``highlight`` lists (row,
    column) cells to shade (e.g. complex regions)."""
    if not header:
        raise PlotError("plot_table: empty header")
    for r, row in enumerate(rows):
        if len(row) != len(header):
            raise PlotError(f"plot_table: row {r} has {len(row)} cells, header {len(header)}")
    text = [[_cell(v) for v in row] for row in rows]
    widths = [max(len(str(h)), *(len(r[c]) for r in text)) + 3 for c, h in enumerate(header)]
    fig = _new_figure(max(6.0, 0.075 * sum(widths) + 0.5), 0.6 + 0.28 * (len(rows) + 1))
    ax = fig.add_subplot(1, 1, 1)
    ax.set_axis_off()
    tab = ax.table(cellText=text or [["-"] * len(header)], colLabels=list(header), loc="center")
    tab.auto_set_font_size(False)
    tab.set_fontsize(8)
    tab.auto_set_column_width(list(range(len(header))))
    tab.scale(1.0, 1.25)
    for c in range(len(header)):
        tab[0, c].set_facecolor("#dde3ea")
    for r, c in highlight:
        tab[r + 1, c].set_facecolor("#ffe0b3")
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path, overwrite)


def plot_bars(
    labels: Sequence[str],
    series: Mapping[str, Sequence[float]],
    path: str | Path,
    ylabel: str = "",
    title: str = "",
    overwrite: bool = False,
) -> Path:
    """Grouped bars: one group per label, one bar per series (e.g. a metric, ours vs paper)."""
    if not labels or not series:
        raise PlotError("plot_bars: need labels and at least one series")
    for name, vals in series.items():
        if len(vals) != len(labels):
            raise PlotError(f"plot_bars: series {name!r} has {len(vals)} values, {len(labels)}")
    fig = _new_figure(max(6.0, 0.7 * len(labels)), 3.8)
    ax = fig.add_subplot(1, 1, 1)
    w = 0.8 / len(series)
    x = np.arange(len(labels))
    for i, (name, vals) in enumerate(series.items()):
        v = np.array([np.nan if a is None else float(a) for a in vals])
        ax.bar(x + (i - (len(series) - 1) / 2) * w, v, w, label=name)
    ax.set_xticks(x, [s.replace("_", "\n") for s in labels], fontsize=7)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path, overwrite)
