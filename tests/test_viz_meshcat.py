"""Meshcat scene of the real Drake cell: objects land at the right paths, the tool poses come
from the plant's FK, the recorded animation is exported into a standalone HTML file."""

from __future__ import annotations

import numpy as np
import pytest

from facewash.models.cell_config import CellConfig
from facewash.robot.transforms import transform_points
from facewash.viz.meshcat_scene import (
    SceneError,
    add_cell_scene,
    add_landmarks,
    add_point_cloud,
    add_regions,
    add_tool_poses,
    animate_joint_trajectory,
    chain_trajectories,
    export_html,
    region_colors,
    set_view,
    start_meshcat,
    static_html_commands,
)

Q0 = np.array([0.0, 0.5, 1.2, 0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def meshcat():
    return start_meshcat()


def _face_points(cfg: CellConfig, n: int = 800) -> np.ndarray:
    rng = np.random.default_rng(1)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    u = u[u[:, 2] > 0.3] * np.array([0.075, 0.11, 0.10])
    return transform_points(cfg.X_BH, u)


def test_meshcat_listens_on_localhost_only(meshcat) -> None:
    assert meshcat.web_url().startswith("http://localhost:")


def test_scene_objects_animation_and_html(meshcat, tmp_path) -> None:
    cfg = CellConfig()
    scene = add_cell_scene(meshcat, cfg, q=Q0)
    assert meshcat.HasPath("/drake/cell")
    p = _face_points(cfg)
    assert add_point_cloud(meshcat, "face", p, colors=np.full(p.shape, 0.7)) == len(p)
    lm = p[:20].copy()
    lm[3] = np.nan  # a landmark that could not be located is skipped
    assert add_landmarks(meshcat, "landmarks", lm, highlight={1: (1, 0, 0)}) == 19
    cols = add_regions(meshcat, "regions", {"forehead": p[:50], "nasal": p[50:90]})
    assert set(cols) == {"forehead", "nasal"} and cols["forehead"] != cols["nasal"]
    assert meshcat.HasPath("/drake/regions/nasal")

    Q = np.array([Q0 + [0, 0, 0, 0, 0, a] for a in np.linspace(0.0, 1.0, 12)])
    X = np.stack([scene.X_BT(q) for q in Q])
    # The TCP stays on the flange axis, so turning joint 6 leaves it in place and turns x/y.
    assert np.allclose(X[:, :3, 3], X[0, :3, 3], atol=1e-9)
    assert not np.allclose(X[0, :3, 0], X[-1, :3, 0])
    assert add_tool_poses(meshcat, "poses", X, every=3) == 12
    n = animate_joint_trajectory(scene, np.linspace(0.0, 2.0, 12), Q, frame_rate=10.0)
    assert n == 21
    set_view(meshcat, cfg.X_BH[:3, 3], cfg.X_BH[:3, 3] + [-0.6, -0.4, 0.3])
    out = export_html(meshcat, tmp_path / "scene.html")
    html = out.read_text()
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:500].lower()
    cmds = static_html_commands(html)
    objects = {path for kind, path in cmds if kind == "set_object"}
    for path in ("landmarks/all", "landmarks/highlight/001", "regions/forehead", "poses/z", "face"):
        assert f"/drake/{path}" in objects, path
    assert any(p.startswith("/drake/cell/") for p in objects)
    assert [kind for kind, _ in cmds].count("set_animation") == 1
    with pytest.raises(FileExistsError):
        export_html(meshcat, out)


def test_chain_trajectories_inserts_transits() -> None:
    a = (np.array([0.0, 1.0]), np.zeros((2, 6)))
    b = (np.array([5.0, 6.0, 7.0]), np.ones((3, 6)))
    t, Q, spans = chain_trajectories([a, b], transit=1.0)
    assert np.all(np.diff(t) > 0)
    assert spans == [(0.0, 1.0), (2.0, 4.0)]
    assert np.allclose(Q[-3:], 1.0) and np.allclose(Q[:2], 0.0)


def test_bad_input_is_named(meshcat) -> None:
    with pytest.raises(SceneError, match="p_B"):
        add_point_cloud(meshcat, "/bad", np.zeros((4, 2)))
    with pytest.raises(SceneError, match="X_BT"):
        add_tool_poses(meshcat, "/bad", np.zeros((3, 3, 3)))
    assert len(set(region_colors([str(i) for i in range(9)]).values())) == 9
