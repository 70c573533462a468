"""Helpers shared by the notebooks in ``notebooks/``: one cached simulated capture and fresh
output folders, so each notebook runs top to bottom in seconds.

The cache folder is ``$FACEWASH_NB_CACHE`` (default ``~/.cache/facewash/notebooks``); the
capture size ``$FACEWASH_NB_FRAMES`` (default 12 frames); outputs go to new folders under
``$FACEWASH_NB_OUT`` (default the system temp dir).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from facewash.perception.types import Reconstruction
    from facewash.viz.plots import PhotoView

__all__ = ["cache_dir", "cached_capture", "fresh_dir", "anchor_views"]


def cache_dir() -> Path:
    """The notebooks' cache folder (created)."""
    env = os.environ.get("FACEWASH_NB_CACHE")
    d = Path(env) if env else Path.home() / ".cache" / "facewash" / "notebooks"
    d.mkdir(parents=True, exist_ok=True)
    return d


def cached_capture(n_frames: int | None = None, seed: int = 0) -> Path:
    """A simulated capture of the built-in head (``n_frames`` frames, default
    ``$FACEWASH_NB_FRAMES`` or 12), simulated once and reused. The capture is written to a
    temporary folder and renamed into place, so a half-written capture is never reused."""
    from facewash.sim.simulate import SimConfig, simulate_capture

    n = int(n_frames if n_frames is not None else os.environ.get("FACEWASH_NB_FRAMES", 12))
    d = cache_dir() / f"capture_{n}_seed{seed}"
    if (d / "capture.json").is_file():
        return d
    tmp = Path(tempfile.mkdtemp(prefix=d.name + ".", dir=cache_dir()))
    try:
        simulate_capture(tmp / "c", SimConfig(n_frames=n, seed=seed), progress=False)
        try:
            (tmp / "c").rename(d)
        except OSError:
            if not (d / "capture.json").is_file():  # not a concurrent winner: a real error
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return d


def fresh_dir(name: str) -> Path:
    """A new empty folder for a notebook's outputs, under ``$FACEWASH_NB_OUT`` if set, else
    under the system temp dir."""
    parent = os.environ.get("FACEWASH_NB_OUT")
    if parent:
        Path(parent).mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f"facewash_{name}_", dir=parent or None))


def anchor_views(recon: Reconstruction) -> list[PhotoView]:
    """The reconstruction's anchor views as :class:`facewash.viz.plots.PhotoView` (left,
    front, right), with the registration-corrected camera poses ``X_BC``."""
    from facewash.viz.plots import PhotoView

    out = []
    for name in ("left", "front", "right"):
        v = recon.anchors.get(name)
        if v is not None:
            out.append(PhotoView(name, v.color, v.intrinsics.K(), v.X_BC))
    return out
