"""Peak memory of planning one face: the process and its forked region workers, measured.

``ru_maxrss`` overstates forked workers (a child's RSS counts the copy-on-write pages it shares
with the parent and its sibling). This samples the proportional set size (PSS: each shared page
divided among the processes that map it) of the planning process and all its descendants from
``/proc/PID/smaps_rollup`` every ``--period`` s while a capture is reconstructed, segmented and
planned, and prints the peak of their sum: the physical memory the planning actually holds.
Baseline in the same run: the same plan in-process (``workers=1``).

    .venv/bin/python bench/planning_memory.py                 # a simulated 36-frame capture
    .venv/bin/python bench/planning_memory.py --capture CAP   # an existing capture
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path

TARGET_MB = 3072.0


def _pss_kb(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            for tid in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{tid}/children") as f:
                    kids = [int(c) for c in f.read().split()]
                out += kids
                todo += kids
        except OSError:
            continue
    return out


class TreeSampler:
    """Samples the summed PSS (MB) of this process and its descendants in a thread."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.peak_mb = 0.0
        self.peak_workers = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        me = os.getpid()
        while not self._stop.is_set():
            kids = _descendants(me)
            total = (_pss_kb(me) + sum(_pss_kb(k) for k in kids)) / 1024.0
            if total > self.peak_mb:
                self.peak_mb, self.peak_workers = total, len(kids)
            time.sleep(self.period)

    def __enter__(self) -> TreeSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--capture", type=Path, default=None)
    ap.add_argument("--frames", type=int, default=36)
    ap.add_argument("--period", type=float, default=0.02, help="sampling period (s)")
    args = ap.parse_args()
    from facewash.io.capture import load_capture
    from facewash.perception.pipeline import reconstruct
    from facewash.planning.config import PlanConfig
    from facewash.planning.pipeline import default_workers, plan_reconstruction
    from facewash.regions.pipeline import segment

    cap_dir = args.capture
    if cap_dir is None:
        from facewash.sim.simulate import SimConfig, simulate_capture

        tmp = Path(tempfile.mkdtemp(prefix="facewash_bench_memory_"))
        cap_dir = simulate_capture(tmp / "cap", SimConfig(n_frames=args.frames), progress=False)
    rows = []
    for workers in (1, default_workers(9)):
        with TreeSampler(args.period) as s:
            t0 = time.perf_counter()
            cap = load_capture(cap_dir)
            recon = reconstruct(cap)
            regions = segment(recon)
            X_EC = recon.hand_eye(cap.X_EC)
            res = plan_reconstruction(
                recon, regions, PlanConfig(), "ours", None, cap, X_EC, workers=workers
            )
            wall = time.perf_counter() - t0
        valid = sum(rp.valid for rp in res.regions.values())
        rows.append((workers, wall, s.peak_mb, s.peak_workers, f"{valid}/{len(res.regions)}"))
    print(
        f"capture {cap_dir}: reconstruct + segment + plan (ours), PSS sampled every "
        f"{args.period * 1e3:.0f} ms"
    )
    print(f"{'workers':>7}  {'wall s':>6}  {'peak PSS MB':>11}  {'procs then':>10}  valid")
    for w, t, mb, k, v in rows:
        print(f"{w:>7}  {t:>6.1f}  {mb:>11.0f}  {k + 1:>10}  {v}")
    worst = max(r[2] for r in rows)
    ok = "met" if worst < TARGET_MB else "NOT met"
    print(f"target: peak < {TARGET_MB:.0f} MB: {ok} (worst {worst:.0f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
