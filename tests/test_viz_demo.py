"""The report stage of the demo on a real simulated capture, real perception and regions.

The plan directory is written here in the public format (shared/spec/formats.md) from the
real reconstruction and regions, with short per-region trajectories made by closed-form IK at
each region's centroid along its normal (FK for the pose columns), so the report can be
checked independently of the planner. ``test_run_demo_end_to_end`` runs the real pipeline.
"""

from __future__ import annotations

import csv
import html.parser
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from facewash.robot.kinematics import fk_flange_batch, ik_tool
from facewash.robot.tool import ToolConfig
from facewash.robot.transforms import make_pose, quat_wxyz

N_FRAMES = 12


def _cache_root(tmp_path_factory) -> Path:
    env = os.environ.get("FACEWASH_TEST_CACHE")
    root = Path(env) if env else tmp_path_factory.getbasetemp() / "viz_cache"
    root.mkdir(parents=True, exist_ok=True)
    return root


@pytest.fixture(scope="module")
def capture_dir(tmp_path_factory) -> Path:
    """The simulated capture shared with the notebooks (facewash.viz.notebook cache)."""
    from facewash.viz.notebook import cached_capture

    mp = pytest.MonkeyPatch()
    if not os.environ.get("FACEWASH_NB_CACHE"):
        mp.setenv("FACEWASH_NB_CACHE", str(_cache_root(tmp_path_factory)))
    try:
        return cached_capture(N_FRAMES, seed=0)
    finally:
        mp.undo()


def _region_trajectory(X_ET: np.ndarray, c: np.ndarray, n_out: np.ndarray) -> np.ndarray | None:
    n_out = np.asarray(n_out, float)
    c = np.asarray(c, float)
    z = -n_out / np.linalg.norm(n_out)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    Q = []
    for s in np.linspace(-0.01, 0.01, 21):
        X = make_pose(R, c + s * x)
        sols = ik_tool(X, X_ET)
        if not sols:
            return None
        ref = Q[-1] if Q else sols[0].q
        Q.append(min(sols, key=lambda s: float(np.abs(s.q - ref).max())).q)
    return np.array(Q)


_RECON: dict[Path, tuple] = {}


def _write_fixture_plan(capture_dir: Path, d: Path, method: str) -> Path:
    from facewash.io.recon_io import write_cloud, write_landmarks
    from facewash.io.regions_io import write_regions
    from facewash.perception.pipeline import reconstruct
    from facewash.regions.pipeline import segment

    if capture_dir not in _RECON:
        recon = reconstruct(capture_dir)
        _RECON[capture_dir] = (recon, segment(recon))
    recon, regions = _RECON[capture_dir]
    d.mkdir(parents=True)
    write_cloud(d / "face.ply", recon.points_B, recon.normals_B, recon.colors)
    write_landmarks(d / "landmarks.json", recon.landmarks_B, recon.landmark_view)
    write_regions(regions, recon, d, allow_existing_dir=True)
    X_ET = ToolConfig().X_ET()
    (d / "trajectories").mkdir()
    metas = {}
    for key, r in regions.cleaning.items():
        f = r.features
        if f is None:
            continue
        Q = _region_trajectory(X_ET, f.centroid_B, f.normal_B)
        if Q is None:
            continue
        if method == "paper":
            Q = Q + 0.01
        t = np.linspace(0.0, 2.0, len(Q))
        X = fk_flange_batch(Q) @ X_ET
        with open(d / "trajectories" / f"{key}.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow("t x y z qw qx qy qz j1 j2 j3 j4 j5 j6".split())
            for ti, Xi, qi in zip(t, X, Q, strict=True):
                w.writerow([ti, *Xi[:3, 3], *quat_wxyz(Xi[:3, :3]), *qi])
        dp = np.linalg.norm(np.diff(X[:, :3, 3], axis=0), axis=1)
        metas[key] = {
            "valid": key != "nasal",
            "metrics": {
                "samples": len(Q),
                "duration": 2.0,
                "max_translation_step": float(dp.max()),
                "max_joint_step": float(np.abs(np.diff(Q, axis=0)).max()),
                "coverage": 0.5 if method == "ours" else 0.3,
            },
        }
    meta = {"format": "facewash.plan/1", "method": method, "valid": False, "regions": metas}
    (d / "plan.json").write_text(json.dumps(meta))
    return d


@pytest.fixture(scope="module")
def plan_dirs(capture_dir, tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("viz_plans")
    ours = _write_fixture_plan(capture_dir, root / "plan", "ours")
    paper = root / "plan_paper"
    shutil.copytree(ours, paper)
    (paper / "plan.json").unlink()
    shutil.rmtree(paper / "trajectories")
    d = _write_fixture_plan(capture_dir, root / "tmp_paper", "paper")
    shutil.copytree(d / "trajectories", paper / "trajectories")
    shutil.copy(d / "plan.json", paper / "plan.json")
    return {"ours": ours, "paper": paper}


class _Refs(html.parser.HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.imgs: list[str] = []
        self.links: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a["src"])
        elif tag == "a" and not a["href"].startswith("#"):
            self.links.append(a["href"])

    def handle_data(self, data):
        self.text.append(data)


def test_build_report_from_plan_dirs(capture_dir, plan_dirs, tmp_path) -> None:
    from facewash.viz.demo import DemoConfig, build_report
    from facewash.viz.meshcat_scene import static_html_commands
    from facewash.viz.plan_data import load_plan_dir

    out = tmp_path / "report_out"
    out.mkdir()
    cfg = DemoConfig(detail_regions=("forehead",), animation_rate=5.0, animation_speed=1.0)
    report, summary = build_report(
        out, capture_dir, plan_dirs, {"simulate": 1.0}, cfg, progress=False
    )
    text = report.read_text()
    p = _Refs()
    p.feed(text)
    # Every image and link resolves inside the output folder.
    assert len(p.imgs) >= 8
    for ref in p.imgs + [link for link in p.links if "plan.json" not in link]:
        assert (out / ref).is_file(), ref
    body = " ".join(p.text)
    for needle in ("Table 1", "Table 2", "Table 3", "Perception accuracy", "fused cloud"):
        assert needle in body, needle
    # Perception accuracy vs truth is measured (millimetre scale on the simulated head).
    lm = summary["accuracy"]["3D landmarks"]
    assert 50 < lm["n"] <= 468 and 0.0 < lm["median"] < 0.02
    # The plan metrics are the ones in plan.json; the failed region is flagged.
    ours = load_plan_dir(plan_dirs["ours"])
    assert summary["methods"]["ours"]["regions"]["nasal"]["valid"] is False
    # plan.json says valid: false, so the executor's checks refuse it, and the report says so.
    assert summary["execute_ready"] == {"ours": False, "paper": False}
    assert "did not pass validation" in body
    assert set(summary["scene"]["trajectories"]) == set(ours.trajectories)
    # The scene has the recorded animation of all regions in a row.
    duration = sum(t.duration for t in ours.trajectories.values())
    frames = summary["scene"]["animation_frames"]
    assert frames >= 5.0 * duration
    cmds = static_html_commands((out / "scene.html").read_text())
    assert [k for k, _ in cmds].count("set_animation") == 1
    objs = {path for k, path in cmds if k == "set_object"}
    assert "/drake/face_cloud" in objs and "/drake/landmarks/all" in objs
    assert any(o.startswith("/drake/tool_poses/forehead") for o in objs)
    assert any(o.startswith("/drake/tool_poses_paper/forehead") for o in objs)
    assert "figures/forehead_poses_paper.png" in p.imgs
    with pytest.raises(FileExistsError):
        build_report(out, capture_dir, plan_dirs, config=cfg, progress=False)


def test_run_demo_refuses_non_empty_folder(tmp_path) -> None:
    from facewash.viz.demo import run_demo

    (tmp_path / "keep.txt").write_text("user data")
    with pytest.raises(FileExistsError, match="not empty"):
        run_demo(tmp_path)
    assert (tmp_path / "keep.txt").read_text() == "user data"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


def run_demo_once(basetemp: Path) -> tuple[Path, str]:
    """Run the real demo (ours and paper, forehead only) once per pytest session; the browser
    test reuses the same run. Returns the output folder and what it printed."""
    import contextlib
    import io

    from facewash.viz.demo import DemoConfig, run_demo

    root = basetemp / "viz_demo_run"
    out, log = root / "demo", root / "stdout.txt"
    if not log.is_file():
        if root.exists():
            shutil.rmtree(root)  # a run that did not finish in this session
        root.mkdir(parents=True)
        cfg = DemoConfig(regions=("forehead",), animation_rate=5.0)
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert run_demo(out, seed=0, n_frames=N_FRAMES, config=cfg, progress=False) == 0
        log.write_text(buf.getvalue())
    return out, log.read_text()


@pytest.mark.slow
def test_run_demo_end_to_end(tmp_path_factory) -> None:
    """simulate -> plan (ours and paper, forehead only) -> report, through run_demo."""
    out, printed = run_demo_once(tmp_path_factory.getbasetemp())
    assert f"report: {(out / 'report.html').resolve()}" in printed
    assert "forehead" in printed
    for name in ("capture/capture.json", "plan/plan.json", "plan_paper/plan.json", "scene.html"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    plan_doc = json.loads((out / "plan" / "plan.json").read_text())
    assert summary["methods"]["ours"]["valid"] == plan_doc["valid"]
    fh = summary["methods"]["ours"]["regions"]["forehead"]
    assert fh["coverage"] == plan_doc["regions"]["forehead"]["coverage"]
    assert "knots_X_BT" not in fh and summary["timings"]["total"] > 0
    p = _Refs()
    p.feed((out / "report.html").read_text())
    assert p.imgs and all((out / ref).is_file() for ref in p.imgs)
    assert any("forehead_joints" in ref for ref in p.imgs)


def test_cli_demo_refuses_non_empty_folder_in_one_line(tmp_path) -> None:
    import subprocess
    import sys

    (tmp_path / "keep.txt").write_text("user data")
    r = subprocess.run(
        [sys.executable, "-m", "facewash.cli", "demo", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"facewash demo: error: {tmp_path}: demo output folder is not empty; choose a new "
        "folder (nothing was overwritten)"
    ]
    assert (tmp_path / "keep.txt").read_text() == "user data"
