"""Regenerate the notebooks (without outputs): ``.venv/bin/python notebooks/generate.py``.

The notebooks are the source of truth for readers; this script only keeps their JSON tidy.
Each runs top to bottom on the built-in simulated capture (cached, see facewash.viz.notebook).
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

SETUP = """\
import numpy as np
from IPython.display import HTML, Image, display

from facewash.viz.notebook import anchor_views, cached_capture, fresh_dir

CAPTURE = cached_capture()  # simulated once, then reused ($FACEWASH_NB_CACHE)
OUT = fresh_dir("{name}")
print("capture:", CAPTURE)
print("outputs:", OUT)"""


def nb01() -> nbformat.NotebookNode:
    cells = [
        new_markdown_cell(
            "# 01 Reconstruction and landmarks\n\n"
            "The acquisition layer of the method: a surround RGB-D capture from the eye-in-hand "
            "D435, the frames fused into one face cloud in the arm base frame {B} (ICP), and the "
            "468 MediaPipe Face Mesh landmarks lifted to 3D from the three anchor views "
            "(left, front, right). On the simulated capture we know the truth, so the accuracy "
            "is measured, not guessed."
        ),
        new_code_cell(SETUP.format(name="nb01")),
        new_code_cell(
            "from facewash.io.capture import load_capture, load_truth\n"
            "from facewash.perception.pipeline import reconstruct\n\n"
            "capture = load_capture(CAPTURE)\n"
            "truth = load_truth(CAPTURE)\n"
            "recon = reconstruct(capture)\n"
            "print(f'{len(capture.frames)} frames, anchors {sorted(capture.anchors())}')\n"
            "print(f'fused cloud: {len(recon.points_B)} points in {{B}}')\n"
            "print(f'landmarks located: {int(np.isfinite(recon.landmarks_B[:, 0]).sum())} of 468')"
        ),
        new_markdown_cell("## The anchor photos with the detected 2D landmarks"),
        new_code_cell(
            "import matplotlib.pyplot as plt\n\n"
            "fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))\n"
            "for ax, name in zip(axes, ('left', 'front', 'right')):\n"
            "    v = recon.anchors[name]\n"
            "    ax.imshow(v.color)\n"
            "    if v.landmarks_px is not None:\n"
            "        ax.scatter(v.landmarks_px[:, 0], v.landmarks_px[:, 1], s=1.5, c='cyan')\n"
            "    ax.set_title(f'{name} anchor')\n"
            "    ax.set_axis_off()\n"
            "plt.show()"
        ),
        new_markdown_cell("## Accuracy against the simulator's ground truth"),
        new_code_cell(
            "from facewash.perception.evaluate import evaluate, format_evaluation\n"
            "from facewash.viz.plots import plot_bars\n\n"
            "ev = evaluate(recon, truth)\n"
            "print(format_evaluation(ev))\n"
            "areas = [a for a, s in ev['landmark_areas'].items() if s['n']]\n"
            "png = plot_bars(\n"
            "    areas,\n"
            "    {'median': [1e3 * ev['landmark_areas'][a]['median'] for a in areas],\n"
            "     'p95': [1e3 * ev['landmark_areas'][a]['p95'] for a in areas]},\n"
            "    OUT / 'landmark_error_by_area.png',\n"
            "    ylabel='3D landmark error (mm)',\n"
            "    title='landmark error by face area',\n"
            ")\n"
            "display(Image(filename=str(png)))\n"
            "# The simulated capture is millimetre-accurate; a broken pipeline is not.\n"
            "assert ev['landmarks']['median'] < 0.006, ev['landmarks']\n"
            "assert ev['cloud']['p95'] < 0.005, ev['cloud']"
        ),
        new_markdown_cell(
            "## 3D scene\n\nThe cell with the true head, the fused cloud and the 3D landmarks, "
            "saved as a standalone Meshcat HTML (open it in a browser; no server needed)."
        ),
        new_code_cell(
            "from facewash.models.cell_config import CellConfig\n"
            "from facewash.viz.meshcat_scene import (\n"
            "    add_cell_scene, add_landmarks, add_point_cloud, export_html, set_view,\n"
            "    start_meshcat,\n"
            ")\n\n"
            "meshcat = start_meshcat()\n"
            "cell = CellConfig(X_BH=truth.X_BH, head_mesh=truth.mesh_path)\n"
            "add_cell_scene(meshcat, cell)\n"
            "add_point_cloud(meshcat, 'face_cloud', recon.points_B, colors=recon.colors)\n"
            "n = add_landmarks(meshcat, 'landmarks', recon.landmarks_B)\n"
            "c = truth.X_BH[:3, 3]\n"
            "set_view(meshcat, c, c + np.array([-0.4, -0.3, 0.15]))\n"
            "html = export_html(meshcat, OUT / 'reconstruction.html')\n"
            "print(f'{n} landmark spheres; scene: {html} ({html.stat().st_size / 1e6:.1f} MB)')\n"
            "print('live viewer while this kernel runs:', meshcat.web_url())"
        ),
    ]
    return new_notebook(cells=cells, metadata=_meta())


def nb02() -> nbformat.NotebookNode:
    cells = [
        new_markdown_cell(
            "# 02 Regions and curvature\n\n"
            "The regions layer: the face cut into 16 anatomical regions (MediaPipe landmark "
            "loops), each described by surface variation, mean curvature H (1/m) and Gaussian "
            "curvature K (1/m^2); complexity thresholds (mean + 1 std over the anatomical "
            "regions); and the merge into 9 cleaning regions. Tables 1-3 show our values beside "
            "the method's published ones."
        ),
        new_code_cell(SETUP.format(name="nb02")),
        new_code_cell(
            "from facewash.io.regions_io import regions_to_json\n"
            "from facewash.perception.pipeline import reconstruct\n"
            "from facewash.regions.pipeline import segment\n\n"
            "recon = reconstruct(CAPTURE)\n"
            "regions = segment(recon)\n"
            "doc = regions_to_json(regions)  # the regions.json document\n"
            "print(len(regions.anatomical), 'anatomical and', len(regions.cleaning), "
            "'cleaning regions')\n"
            "assert len(regions.anatomical) == 16 and len(regions.cleaning) == 9\n"
            "for w in regions.warnings:\n"
            "    print('note:', w)"
        ),
        new_markdown_cell(
            "## Table 1: anatomical regions\n\nMarked cells exceed our threshold; "
            "the method gives one value per region name (left and right share it)."
        ),
        new_code_cell(
            "from facewash.viz.report import table_html\n"
            "from facewash.viz.tables import anatomical_table, cleaning_table, threshold_table\n\n"
            "t1 = anatomical_table(doc)\n"
            "display(HTML(table_html(t1)))"
        ),
        new_markdown_cell("## Table 2: thresholds and complexity"),
        new_code_cell("t2 = threshold_table(doc)\ndisplay(HTML(table_html(t2)))"),
        new_markdown_cell("## Table 3: cleaning regions"),
        new_code_cell("t3 = cleaning_table(doc)\ndisplay(HTML(table_html(t3)))"),
        new_markdown_cell("## The regions over each anchor photo"),
        new_code_cell(
            "from facewash.viz.plots import plot_regions_over_photos, plot_table\n\n"
            "P = recon.points_B\n"
            "groups = {\n"
            "    'anatomical': {k: P[r.point_indices] for k, r in regions.anatomical.items()},\n"
            "    'cleaning': {k: P[r.point_indices] for k, r in regions.cleaning.items()},\n"
            "}\n"
            "png = plot_regions_over_photos(anchor_views(recon), groups, OUT / 'regions.png')\n"
            "display(Image(filename=str(png)))"
        ),
        new_markdown_cell("## Table 1 as a figure (for slides)"),
        new_code_cell(
            "png = plot_table(t1.header, t1.rows, OUT / 'table1.png', title=t1.caption, "
            "highlight=t1.marks)\n"
            "display(Image(filename=str(png)))"
        ),
    ]
    return new_notebook(cells=cells, metadata=_meta())


def nb03() -> nbformat.NotebookNode:
    cells = [
        new_markdown_cell(
            "# 03 Motion planning (the forehead figures)\n\n"
            "The motion layer on the forehead: the reachable tool poses (normal-aligned where "
            "the arm can, otherwise the bisected attitude between the anchor view and the "
            "normal), the poses after SE(3) interpolation, and the joint sequences, for our "
            'planner beside the method\'s (`method="paper"`). Poses are the tool TCP in the '
            "base frame {B}; joints in degrees."
        ),
        new_code_cell(SETUP.format(name="nb03") + "\nREGION = 'forehead'"),
        new_code_cell(
            "from facewash.planning.config import PlanConfig\n"
            "from facewash.planning.pipeline import plan\n"
            "from facewash.viz.plan_data import load_plan_dir\n\n"
            "results, plans = {}, {}\n"
            "for method in ('ours', 'paper'):\n"
            "    results[method] = plan(\n"
            "        CAPTURE, OUT / f'plan_{method}', PlanConfig(), method=method,\n"
            "        regions=[REGION], progress=False,\n"
            "    )\n"
            "    plans[method] = load_plan_dir(OUT / f'plan_{method}')\n"
            "    r = results[method].regions[REGION]\n"
            "    print(f'{method}: {r.samples} samples, {r.t[-1]:.1f} s, valid={r.valid}', "
            "r.failures)"
        ),
        new_markdown_cell("## Reachable and interpolated poses"),
        new_code_cell(
            "from facewash.viz.demo import pre_interpolation_poses\n"
            "from facewash.viz.plots import plot_pose_sequence\n\n"
            "for method, p in plans.items():\n"
            "    tr = p.trajectories[REGION]\n"
            "    X_before, label = pre_interpolation_poses(\n"
            "        p.region_meta().get(REGION, {}), tr, results[method].regions[REGION]\n"
            "    )\n"
            "    png = plot_pose_sequence(\n"
            "        tr.X_BT, OUT / f'{method}_poses.png', X_before=X_before,\n"
            "        labels=(label, 'interpolated poses'), title=f'{REGION}, method {method!r}',\n"
            "    )\n"
            "    display(Image(filename=str(png)))"
        ),
        new_markdown_cell("## Joint sequences, ours (solid) beside the method's (dashed)"),
        new_code_cell(
            "from facewash.viz.plots import plot_joint_sequence, plot_step_deltas\n\n"
            "a, b = plans['ours'].trajectories[REGION], plans['paper'].trajectories[REGION]\n"
            "png = plot_joint_sequence(\n"
            "    a.Q, OUT / 'joints.png', t=a.t, Q_other=b.Q, t_other=b.t,\n"
            "    labels=('ours', 'paper'),\n"
            "    title=f'{REGION}: joints, ours solid, paper dashed',\n"
            ")\n"
            "display(Image(filename=str(png)))\n"
            "cfg = PlanConfig()\n"
            "for method, tr in (('ours', a), ('paper', b)):\n"
            "    png = plot_step_deltas(\n"
            "        tr.X_BT, tr.Q, OUT / f'{method}_steps.png', max_step=cfg.interpolation.max_step,\n"
            "        max_rot_step=cfg.interpolation.max_rot_step, max_joint_step=cfg.timing.max_joint_step,\n"
            "        title=f'{REGION}, {method}: per-step deltas',\n"
            "    )\n"
            "    display(Image(filename=str(png)))"
        ),
        new_markdown_cell(
            "## The poses in 3D\n\nOurs in red/blue, the method's in green; the arm plays our "
            "forehead trajectory. Saved as a standalone HTML file."
        ),
        new_code_cell(
            "from facewash.io.capture import load_truth\n"
            "from facewash.models.cell_config import CellConfig\n"
            "from facewash.viz.meshcat_scene import (\n"
            "    add_cell_scene, add_point_cloud, add_tool_poses, animate_joint_trajectory,\n"
            "    export_html, set_view, start_meshcat,\n"
            ")\n\n"
            "truth = load_truth(CAPTURE)\n"
            "meshcat = start_meshcat()\n"
            "scene = add_cell_scene(\n"
            "    meshcat, CellConfig(X_BH=truth.X_BH, head_mesh=truth.mesh_path), q=a.Q[0]\n"
            ")\n"
            "add_point_cloud(meshcat, 'face_cloud', plans['ours'].cloud_B, "
            "colors=plans['ours'].colors)\n"
            "add_tool_poses(meshcat, 'ours', a.X_BT, every=8)\n"
            "add_tool_poses(meshcat, 'paper', b.X_BT, rgb=(0.1, 0.8, 0.2), "
            "arrow_rgb=(0.1, 0.5, 0.1), every=8)\n"
            "frames = animate_joint_trajectory(scene, a.t / 4.0, a.Q, frame_rate=10.0)\n"
            "c = truth.X_BH[:3, 3]\n"
            "set_view(meshcat, c + [-0.1, 0, 0.03], c + np.array([-0.35, -0.45, 0.2]))\n"
            "html = export_html(meshcat, OUT / 'forehead.html')\n"
            "print(f'{frames} animation frames (4x speed); scene: {html}')"
        ),
        new_markdown_cell("## Metrics side by side"),
        new_code_cell(
            "from facewash.viz.report import table_html\n"
            "from facewash.viz.tables import method_comparison_table\n\n"
            "t = method_comparison_table({m: p.region_meta() for m, p in plans.items()})\n"
            "display(HTML(table_html(t)))\n"
            "assert len(a.t) >= 2 and len(b.t) >= 2"
        ),
    ]
    return new_notebook(cells=cells, metadata=_meta())


def _meta() -> dict:
    return {
        "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
        "language_info": {"name": "python"},
    }


NOTEBOOKS = {
    "01_reconstruction_and_landmarks.ipynb": nb01,
    "02_regions_and_curvature.ipynb": nb02,
    "03_motion_planning.ipynb": nb03,
}


def main() -> None:
    for name, make in NOTEBOOKS.items():
        nb = make()
        nbformat.validate(nb)
        # Stable cell ids, so regenerating does not churn the diff.
        for i, c in enumerate(nb.cells):
            c["id"] = f"cell-{i:02d}"
        nbformat.write(nb, HERE / name)
        print("wrote", HERE / name)


if __name__ == "__main__":
    main()
