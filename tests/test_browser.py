"""A real browser (headless Chromium) opens the exported Meshcat HTML and the HTML report.

The scene test reads the screenshot with OpenCV and looks for the colours of what was drawn
(the head's skin, a region painted pure green) in the WebGL viewport, so a blank or failed
render fails. The report test injects a tiny script into a copy of the report (same folder,
so relative image paths still resolve) that writes how many <img> elements decoded
(naturalWidth > 0) into the DOM, then reads the DOM Chromium dumps. Skips only if chromium
is not installed.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from facewash.models.cell_config import CellConfig
from facewash.robot.transforms import transform_points

CHROMIUM = shutil.which("chromium") or (
    "/usr/bin/chromium" if Path("/usr/bin/chromium").is_file() else None
)
pytestmark = pytest.mark.skipif(
    CHROMIUM is None,
    reason="chromium is not installed (scripts/install_system_deps.sh installs it)",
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
    "--disable-extensions",
    "--mute-audio",
)


def _chromium(url_path: Path, tmp: Path, *extra: str, budget_ms: int = 4000) -> str:
    """Run headless Chromium on the page; a Chromium that hangs (seen once in a clean-clone CI
    run: no exit within 180 s, the same page rendering in 20 s when run again) is started
    once more with a fresh profile. What it produced is checked the same either way."""
    for attempt in range(2):
        profile = tmp / f"profile_{len(list(tmp.glob('profile_*')))}"
        cmd = [
            CHROMIUM,
            *FLAGS,
            f"--user-data-dir={profile}",
            f"--virtual-time-budget={budget_ms}",
            *extra,
            url_path.resolve().as_uri(),
        ]
        try:
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
            break
        except subprocess.TimeoutExpired:
            if attempt == 1:
                raise
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def _screenshot(html: Path, tmp: Path, size=(900, 700), budget_ms: int = 4000) -> np.ndarray:
    png = tmp / f"{html.stem}_{budget_ms}.png"
    _chromium(
        html, tmp, f"--screenshot={png}", f"--window-size={size[0]},{size[1]}", budget_ms=budget_ms
    )
    img = cv2.imread(str(png))
    assert img is not None, f"chromium wrote no screenshot {png}"
    return img


@pytest.fixture(scope="module")
def scene_html(tmp_path_factory) -> Path:
    from facewash.viz.meshcat_scene import (
        add_cell_scene,
        add_point_cloud,
        add_regions,
        animate_joint_trajectory,
        export_html,
        set_view,
        start_meshcat,
    )

    tmp = tmp_path_factory.mktemp("browser_scene")
    cfg = CellConfig()
    meshcat = start_meshcat()
    q = np.array([0.0, 0.4, 1.3, 0.0, 1.0, 0.0])
    scene = add_cell_scene(meshcat, cfg, q=q)
    rng = np.random.default_rng(0)
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    u = u[u[:, 2] > 0.5] * 1.02 * np.array(cfg.head_ellipsoid)
    p = transform_points(cfg.X_BH, u)
    add_point_cloud(meshcat, "cloud", p, rgb=(0.5, 0.5, 0.5), point_size=0.003)
    patch = p[u[:, 0] > 0.03]  # one side of the face: a contiguous patch
    add_regions(
        meshcat, "regions", {"green": patch}, colors={"green": (0.0, 1.0, 0.0)}, point_size=0.006
    )
    Q = np.array([q + [0.3 * s, 0, 0, 0, 0, 0] for s in np.linspace(0, 1, 10)])
    animate_joint_trajectory(scene, np.linspace(0.0, 3.0, 10), Q, frame_rate=10.0)
    c = cfg.X_BH[:3, 3]
    set_view(meshcat, c, c + np.array([-0.35, -0.25, 0.08]))
    return export_html(meshcat, tmp / "scene.html")


def test_meshcat_html_renders_in_chromium(scene_html, tmp_path) -> None:
    img = _screenshot(scene_html, tmp_path)
    h, w = img.shape[:2]
    view = img[40:, :]  # below the Meshcat controls bar
    assert view.std() > 12, "viewport is (nearly) uniform: nothing rendered"
    q = (view // 32).reshape(-1, 3)
    assert len(np.unique(q, axis=0)) >= 8, "too few distinct colours for a rendered scene"
    # The green region and the skin-coloured head (ellipsoid) are on screen.
    b, g, r = (view[:, :, i].astype(int) for i in range(3))
    green = (g > 120) & (g > r + 50) & (g > b + 50)
    assert green.sum() > 300, f"green region not visible ({green.sum()} px)"
    skin = (r > 150) & (r - b > 35) & (r > g) & (g > b)
    assert skin.sum() > 500, f"head not visible ({skin.sum()} px)"


def _image_status(report: Path, tmp: Path) -> tuple[int, int]:
    probe = report.with_name("_probe_" + report.name)
    script = (
        "<script>window.addEventListener('load', function () {"
        " var im = Array.prototype.slice.call(document.images);"
        " var ok = im.filter(function (i) { return i.complete && i.naturalWidth > 0; });"
        " var d = document.createElement('div'); d.id = 'img-status';"
        " d.textContent = 'IMAGES ' + ok.length + '/' + im.length;"
        " document.body.appendChild(d); });</script>"
    )
    probe.write_text(report.read_text().replace("</body>", script + "</body>"))
    try:
        dom = _chromium(probe, tmp, "--dump-dom", budget_ms=3000)
    finally:
        probe.unlink()
    m = re.search(r"IMAGES (\d+)/(\d+)", dom)
    assert m, "the status script did not run (no IMAGES n/m in the dumped DOM)"
    return int(m.group(1)), int(m.group(2))


def test_report_images_load_in_chromium(tmp_path) -> None:
    from facewash.viz.plots import plot_bars, plot_table
    from facewash.viz.report import Figure, Section, Table, write_report

    out = tmp_path / "rep"
    (out / "figures").mkdir(parents=True)
    a = plot_bars(["forehead", "nasal"], {"ours": [0.9, 0.8]}, out / "figures" / "a.png")
    b = plot_table(["x", "y"], [[1.0, 2.0]], out / "figures" / "b.png")
    sec = Section(
        "figures",
        tables=[Table(["x", "y"], [[1.0, 2.0]])],
        figures=[Figure("figures/a.png", "a"), Figure("figures/b.png", "b")],
    )
    report = write_report(out / "report.html", "browser check", [sec])
    assert _image_status(report, tmp_path) == (2, 2)
    # The check can fail: a figure that is gone does not decode.
    b.unlink()
    assert _image_status(report, tmp_path) == (1, 2)
    img = _screenshot(report, tmp_path, size=(1000, 900))
    assert img.std() > 10 and a.is_file()


def _arm_scene(path: Path, animate: bool) -> Path:
    from facewash.viz.meshcat_scene import (
        add_cell_scene,
        animate_joint_trajectory,
        export_html,
        set_view,
        start_meshcat,
    )

    meshcat = start_meshcat()
    q = np.array([0.0, 0.4, 1.3, 0.0, 1.0, 0.0])
    scene = add_cell_scene(meshcat, CellConfig(), q=q)
    if animate:
        Q = np.array([q + [1.2 * s, 0, 0, 0, 0, 0] for s in np.linspace(0, 1, 10)])
        animate_joint_trajectory(scene, np.linspace(0.0, 3.0, 10), Q, frame_rate=10.0)
    set_view(meshcat, [0.25, 0.0, 0.35], [0.25, -1.2, 0.5])
    return export_html(meshcat, path)


def test_recorded_animation_plays_in_chromium(tmp_path) -> None:
    """Frames taken at two virtual times differ where the arm moves; without the recording
    the same two frames are identical (so the comparison can fail)."""
    changed = {}
    for animate in (True, False):
        html = _arm_scene(tmp_path / f"arm_{animate}.html", animate)
        a = _screenshot(html, tmp_path, (600, 450), budget_ms=500).astype(int)
        b = _screenshot(html, tmp_path, (600, 450), budget_ms=2000).astype(int)
        changed[animate] = int((np.abs(a - b).sum(axis=2) > 40).sum())
    assert changed[True] > 1000, changed
    assert changed[False] < 50, changed


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory) -> Path:
    """The real demo run of test_viz_demo.py (run here if that module did not run first)."""
    from test_viz_demo import run_demo_once

    return run_demo_once(tmp_path_factory.getbasetemp())[0]


@pytest.mark.slow
def test_demo_outputs_open_in_chromium(demo_out, tmp_path) -> None:
    """The real `facewash demo` outputs: every report figure decodes, the scene renders the
    textured head and the arm."""
    n_ok, n_all = _image_status(demo_out / "report.html", tmp_path)
    assert n_all >= 8 and n_ok == n_all
    img = _screenshot(demo_out / "scene.html", tmp_path, size=(900, 700), budget_ms=3000)
    view = img[40:, :]
    assert view.std() > 12
    b, g, r = (view[:, :, i].astype(int) for i in range(3))
    skin = (r > 120) & (r - b > 30) & (r > g) & (g > b)
    assert skin.sum() > 300, f"head not visible ({skin.sum()} px)"
