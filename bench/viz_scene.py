"""Meshcat scene export and browser load: landmarks as one merged mesh vs one Sphere each.

Both rows draw the same scene: the cell, 468 landmarks on the default head and a recorded arm
animation of ``--seconds`` s at 10 Hz, exported with ``meshcat.StaticHtml()``. The baseline
draws each landmark as its own ``Sphere`` object (468 scene objects); ``add_landmarks`` merges
them into one low-poly triangle mesh. Columns: build + export time, HTML size, and the wall
time headless Chromium (software WebGL) needs to produce a screenshot after
``--budget`` ms of virtual time (``timeout`` when it does not finish in ``--timeout`` s).

Run: ``.venv/bin/python bench/viz_scene.py [--seconds 6] [--budget 4000] [--timeout 60]``.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from pydrake.geometry import Rgba, Sphere
from pydrake.math import RigidTransform

from facewash.models.cell_config import CellConfig
from facewash.robot.transforms import transform_points
from facewash.viz.meshcat_scene import (
    add_cell_scene,
    add_landmarks,
    animate_joint_trajectory,
    export_html,
    set_view,
    start_meshcat,
)

FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def _landmarks(cfg: CellConfig) -> np.ndarray:
    rng = np.random.default_rng(0)
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    u = u[u[:, 2] > 0.4][:468] * np.array(cfg.head_ellipsoid)
    return transform_points(cfg.X_BH, u)


def build(path: Path, merged: bool, seconds: float) -> float:
    t0 = time.perf_counter()
    cfg = CellConfig()
    meshcat = start_meshcat()
    q = np.array([0.0, 0.4, 1.3, 0.0, 1.0, 0.0])
    scene = add_cell_scene(meshcat, cfg, q=q)
    L = _landmarks(cfg)
    if merged:
        add_landmarks(meshcat, "landmarks", L)
    else:
        for i, p in enumerate(L):
            meshcat.SetObject(f"landmarks/{i:03d}", Sphere(0.0012), Rgba(0.1, 0.35, 1.0, 1.0))
            meshcat.SetTransform(f"landmarks/{i:03d}", RigidTransform(p))
    n = max(2, int(seconds * 10))
    Q = np.array([q + [0.6 * s, 0, 0, 0, 0, 0] for s in np.linspace(0, 1, n)])
    animate_joint_trajectory(scene, np.linspace(0, seconds, n), Q, frame_rate=10.0)
    set_view(meshcat, cfg.X_BH[:3, 3], cfg.X_BH[:3, 3] + np.array([-0.4, -0.3, 0.15]))
    export_html(meshcat, path)
    return time.perf_counter() - t0


def browser_time(chromium: str, html: Path, tmp: Path, budget: int, timeout: float) -> str:
    prof = Path(tempfile.mkdtemp(dir=tmp))
    cmd = [
        chromium,
        *FLAGS,
        f"--user-data-dir={prof}",
        f"--virtual-time-budget={budget}",
        f"--screenshot={tmp / (html.stem + '.png')}",
        "--window-size=800,600",
        html.as_uri(),
    ]
    t0 = time.perf_counter()
    try:
        subprocess.run(cmd, capture_output=True, timeout=timeout, check=True)
    except subprocess.TimeoutExpired:
        return f"timeout (>{timeout:.0f} s)"
    return f"{time.perf_counter() - t0:.1f} s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--budget", type=int, default=4000)
    ap.add_argument("--timeout", type=float, default=60.0)
    a = ap.parse_args()
    chromium = shutil.which("chromium")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rows = []
        for label, merged in (("baseline: 468 Sphere objects", False), ("merged mesh", True)):
            html = tmp / f"{'merged' if merged else 'spheres'}.html"
            t = build(html, merged, a.seconds)
            size = html.stat().st_size / 1e6
            b = browser_time(chromium, html, tmp, a.budget, a.timeout) if chromium else "n/a"
            rows.append((label, t, size, b))
    print(f"{'landmarks drawn as':<30}{'build+export s':>15}{'HTML MB':>10}{'chromium':>20}")
    for label, t, size, b in rows:
        print(f"{label:<30}{t:>15.2f}{size:>10.2f}{b:>20}")


if __name__ == "__main__":
    main()
