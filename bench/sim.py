"""Simulator benchmark: where the time of ``facewash simulate`` goes.

Rows (one run; the ``baseline`` column is the noise-free capture of the same length):

- ``head fresh`` / ``head cached``: :func:`generate_head` into an empty cache, then again;
- ``plan``: :func:`plan_surround_path` (anchors, one-configuration arc, clearance);
- ``render/frame``: one Drake RGB-D render (RenderEngineVtk, 640x480);
- ``noise/frame``: :func:`apply_depth_noise` + quantisation + colour noise;
- ``capture d435`` / ``capture none``: the whole :func:`simulate_capture` with the default
  D435 noise vs. none (baseline), total seconds and ms per frame.

Run: ``.venv/bin/python bench/sim.py [--frames 30]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from facewash.io.capture import d435_color_640x480
from facewash.models.cell_config import CellConfig, default_X_BH
from facewash.sim.acquisition import plan_surround_path
from facewash.sim.cell_sim import build_trajectory_diagram, color_from_port, depth_from_port
from facewash.sim.head import generate_head
from facewash.sim.noise import DepthNoiseConfig, add_color_noise, apply_depth_noise, quantize_depth
from facewash.sim.simulate import SimConfig, simulate_capture


def _timed(fn, repeat: int = 1) -> tuple[float, object]:
    t = time.perf_counter()
    for _ in range(repeat):
        out = fn()
    return (time.perf_counter() - t) / repeat, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    args = ap.parse_args(argv)
    rows: list[tuple[str, float, float | None]] = []
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        t, head = _timed(lambda: generate_head(cache_dir=cache))
        rows.append(("head fresh [s]", t, None))
        t, _ = _timed(lambda: generate_head(cache_dir=cache), 3)
        rows.append(("head cached [s]", t, None))
        X_BH = default_X_BH()
        cfg = CellConfig(X_BH=X_BH, head_mesh=head.obj_path, head_texture=head.png_path)
        t, path = _timed(lambda: plan_surround_path(X_BH, cfg))
        rows.append(("plan [s]", t, None))
        from pydrake.trajectories import PiecewisePolynomial

        traj = PiecewisePolynomial.FirstOrderHold(path.knot_times, path.knot_Q.T)
        diagram, _ = build_trajectory_diagram(cfg, d435_color_640x480(), traj)
        ctx = diagram.CreateDefaultContext()
        cport, dport = (
            diagram.GetOutputPort("color_image"),
            diagram.GetOutputPort("depth_image_32f"),
        )
        times = iter(np.linspace(0, path.duration, 1000))

        def render():
            ctx.SetTime(next(times))
            return color_from_port(cport, ctx), depth_from_port(dport, ctx)

        render()  # warm-up (shader compilation)
        t, (rgb, depth) = _timed(render, 10)
        rows.append(("render/frame [ms]", 1e3 * t, None))
        rng = np.random.default_rng(0)
        noise = DepthNoiseConfig()

        def add_noise():
            quantize_depth(apply_depth_noise(depth, noise, rng))
            return add_color_noise(rgb, 2.0, rng)

        t, _ = _timed(add_noise, 10)
        rows.append(("noise/frame [ms]", 1e3 * t, None))
        n = args.frames
        t_none, _ = _timed(
            lambda: simulate_capture(
                Path(tmp) / "none",
                SimConfig(
                    n_frames=n,
                    depth_noise=DepthNoiseConfig.none(),
                    color_noise=0.0,
                    cache_dir=cache,
                ),
                progress=False,
            )
        )
        t_d435, _ = _timed(
            lambda: simulate_capture(
                Path(tmp) / "d435", SimConfig(n_frames=n, cache_dir=cache), progress=False
            )
        )
        rows.append((f"capture {n} frames [s]", t_d435, t_none))
        rows.append(("capture per frame [ms]", 1e3 * t_d435 / n, 1e3 * t_none / n))
    print(f"{'stage':<26}{'d435 / value':>14}{'baseline none':>16}{'ratio':>8}")
    for name, v, base in rows:
        b = "" if base is None else f"{base:16.3f}"
        r = "" if base is None else f"{v / base:8.2f}"
        print(f"{name:<26}{v:14.3f}{b:>16}{r:>8}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
