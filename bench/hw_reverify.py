"""What execute's re-verification costs before connecting, per region of a plan folder.

Baseline (same run): ``load_plan`` (plan.json, the SHA-256 of every file, the CSV checks:
limits, speeds, FK of the joints). Ours adds ``plan_verify``: the head model rebuilt from
face.ply, then the planner's checks on every sample (clearance of every link, keep-outs on the
touching samples, speeds, steps, one configuration). Prints a table (s, min of ``--repeat``).

    python bench/hw_reverify.py PLAN_DIR [--repeat 3]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from facewash.hardware.plan_file import load_plan
from facewash.hardware.plan_verify import build_context, verify_joint_trajectory


def _best(fn, repeat: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    t_load, plan = _best(lambda: load_plan(args.plan, regions=_regions(args.plan)), args.repeat)
    t_ctx, ctx = _best(lambda: build_context(plan.root, plan.meta, plan.X_ET), args.repeat)
    print(f"{'step':<34} {'samples':>8} {'time s':>8}")
    print(f"{'load_plan (baseline: hashes, CSVs)':<34} {'':>8} {t_load:8.3f}")
    print(f"{'head model from face.ply':<34} {'':>8} {t_ctx:8.3f}")
    for name, tr in plan.trajectories.items():
        t_v, (fails, _) = _best(
            lambda tr=tr, name=name: verify_joint_trajectory(ctx, name, tr.t, tr.q), args.repeat
        )
        tag = "ok" if not fails else f"{len(fails)} failure(s)"
        print(f"{'verify ' + name + ' (' + tag + ')':<34} {len(tr.t):8d} {t_v:8.3f}")


def _regions(plan_dir: Path) -> list[str]:
    return sorted(p.stem for p in (plan_dir / "trajectories").glob("*.csv"))


if __name__ == "__main__":
    main()
