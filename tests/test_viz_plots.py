"""Plots from arrays: PNGs are written, show the data (not blank), refuse to overwrite, and
name bad input; region overlays respect projection and occlusion."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from facewash.robot.transforms import look_at, make_pose
from facewash.viz.plots import (
    PhotoView,
    PlotError,
    _project_visible,
    plot_bars,
    plot_joint_sequence,
    plot_pose_sequence,
    plot_regions_over_photos,
    plot_step_deltas,
    plot_table,
    pose_components,
    step_sizes,
)

K = np.array([[615.0, 0, 320.0], [0, 615.0, 240.0], [0, 0, 1]])


def _line_poses(n: int) -> np.ndarray:
    X = []
    for i, a in enumerate(np.linspace(0.0, 0.4, n)):
        c, s = np.cos(a), np.sin(a)
        X.append(make_pose(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), [0.4, 0.001 * i, 0.3]))
    return np.stack(X)


def _read(path) -> np.ndarray:
    img = cv2.imread(str(path))
    assert img is not None
    return img


def test_pose_components_and_steps() -> None:
    X = _line_poses(11)
    p, rpy = pose_components(X)
    assert np.allclose(p[:, 1], 0.001 * np.arange(11))
    assert np.allclose(rpy[:, 2], np.linspace(0.0, 0.4, 11))
    dp, dr = step_sizes(X)
    assert np.allclose(dp, 0.001) and np.allclose(dr, 0.04, atol=1e-6)


def test_pose_joint_and_delta_plots(tmp_path) -> None:
    X = _line_poses(40)
    Q = np.column_stack([np.linspace(0, 1, 40) * (j + 1) * 0.1 for j in range(6)])
    a = plot_pose_sequence(X, tmp_path / "poses.png", X_before=X[::8], title="forehead")
    b = plot_joint_sequence(Q, tmp_path / "joints.png", t=np.linspace(0, 4, 40), Q_other=Q * 0.9)
    c = plot_step_deltas(X, Q, tmp_path / "steps.png", max_step=0.0012, max_joint_step=0.02)
    for path in (a, b, c):
        img = _read(path)
        assert img.shape[0] > 300 and img.shape[1] > 500
        assert img.std() > 10  # lines and text, not a blank canvas
    assert _read(a).shape[1] > _read(c).shape[1]  # two columns: before and after
    with pytest.raises(FileExistsError):
        plot_pose_sequence(X, a)
    with pytest.raises(PlotError, match="Q"):
        plot_step_deltas(X, Q[:5], tmp_path / "bad.png")
    with pytest.raises(PlotError, match="X_after"):
        plot_pose_sequence(np.zeros((3, 3)), tmp_path / "bad2.png")


def test_regions_over_photo_projects_and_occludes(tmp_path) -> None:
    X_BC = look_at([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], up_A=(0, 0, 1))
    img = np.full((480, 640, 3), 90, np.uint8)
    view = PhotoView("front", img, K, X_BC)
    g = np.stack(np.meshgrid(np.linspace(-0.02, 0.02, 30), np.linspace(-0.02, 0.02, 30)), -1)
    near = np.column_stack([np.full(900, 0.4), g.reshape(-1, 2)])
    far = near * [1.25, 1.0, 1.0]  # the same rays, further away: hidden behind "near"
    side = near + [0.0, 0.1, 0.0]  # off to the side: visible
    allp = np.concatenate([near, far, side])
    uv, ok = _project_visible(allp, view)
    assert ok[:900].all() and not ok[900:1800].any() and ok[1800:].all()
    # x_B forward, z_B up: a point at +z_B appears above the image centre (smaller v).
    uv_up, _ = _project_visible(np.array([[0.4, 0.0, 0.05]]), view)
    assert uv_up[0, 1] < 240 and abs(uv_up[0, 0] - 320) < 1e-6

    path = plot_regions_over_photos(
        [view, view],
        {"cleaning": {"forehead": near, "nasal": side}},
        tmp_path / "regions.png",
        colors={"forehead": (1.0, 0.0, 0.0), "nasal": (0.0, 0.0, 1.0)},
    )
    out = _read(path).astype(int)  # BGR
    red = (out[:, :, 2] > 180) & (out[:, :, 1] < 110) & (out[:, :, 0] < 110)
    blue = (out[:, :, 0] > 180) & (out[:, :, 1] < 110) & (out[:, :, 2] < 110)
    assert red.sum() > 100 and blue.sum() > 100


def test_table_and_bars(tmp_path) -> None:
    p = plot_table(
        ["region", "SV ours", "SV paper"],
        [["forehead", 0.012, 0.015], ["nasal", 0.05, None]],
        tmp_path / "table.png",
        highlight=[(1, 1)],
    )
    img = _read(p)
    shade = np.all(np.abs(img.astype(int) - [179, 224, 255]) < 6, axis=2)  # BGR of #ffe0b3
    assert shade.sum() > 50
    with pytest.raises(PlotError, match="row 0"):
        plot_table(["a", "b"], [[1]], tmp_path / "t2.png")
    b = plot_bars(
        ["forehead", "nasal"], {"ours": [1.0, 2.0], "paper": [0.5, None]}, tmp_path / "b.png"
    )
    assert _read(b).std() > 5
    with pytest.raises(PlotError, match="PNG"):
        plot_bars(["a"], {"ours": [1.0]}, tmp_path / "b.jpg")
