"""The notebooks are committed without outputs and run top to bottom (nbclient, the venv's
python3 kernel) on the shared cached simulated capture."""

from __future__ import annotations

import os
from pathlib import Path

import nbformat
import pytest

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))


def test_the_three_notebooks_exist() -> None:
    names = {p.name for p in NOTEBOOKS}
    assert {
        "01_reconstruction_and_landmarks.ipynb",
        "02_regions_and_curvature.ipynb",
        "03_motion_planning.ipynb",
    } <= names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_without_outputs(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, path.name


@pytest.fixture(scope="module")
def nb_env(tmp_path_factory) -> dict[str, str]:
    cache = os.environ.get("FACEWASH_NB_CACHE") or os.environ.get("FACEWASH_TEST_CACHE")
    # The same folder test_viz_demo.py uses, so both share one simulated capture.
    root = Path(cache) if cache else tmp_path_factory.getbasetemp() / "viz_cache"
    return {"FACEWASH_NB_CACHE": str(root), "FACEWASH_NB_FRAMES": "12"}


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path: Path, nb_env, monkeypatch, tmp_path) -> None:
    from nbclient import NotebookClient

    for k, v in nb_env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("FACEWASH_NB_OUT", str(tmp_path))
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb, kernel_name="python3", timeout=600, resources={"metadata": {"path": str(NB_DIR)}}
    )
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert images, "the notebook shows no figure"
    # Its files went to the output folder it was given, nowhere else.
    written = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert any(p.suffix == ".png" for p in written)
