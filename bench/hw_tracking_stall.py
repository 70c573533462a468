"""Tracking check vs stalls of our own movej_canfd stream (review item 1), in the same run:

- baseline: the frame-count window (``tracking_lag=0``: only the last ``tracking_lag_frames``
  frames before the state request, the check before this change);
- ours: the time-based window (:func:`facewash.hardware.execute.tracking_window`, default
  ``tracking_lag``) with ``stream_stall_limit`` reporting long gaps as ``StreamStalled``.

A fast synthetic region (peak ~110 deg/s, ~1.1 deg a frame at 10 ms, like the planner's hops)
is streamed through ``ArmSession.run_joint_path`` against the arm simulator on 127.0.0.1; the
sending thread really sleeps ``stall`` ms after frame 40 (``--load N`` adds N busy processes).
Columns: window, stall (ms), outcome, max tracking error (deg), measured polls.

Run: ``.venv/bin/python bench/hw_tracking_stall.py [--stalls 0,100,238,600] [--load 0]``
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import tempfile
import time
from pathlib import Path

import numpy as np

from facewash.hardware.arm_sim import ArmSimConfig, ArmSimServer
from facewash.hardware.execute import ArmSession, ExecuteConfig, RegionReport
from facewash.hardware.session_log import SessionLog, new_log_path

Q_A = np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])


def _busy(stop_at: float) -> None:
    while time.monotonic() < stop_at:
        pass


def run_once(cfg: ExecuteConfig, stall: float, log_dir: Path) -> tuple[str, float, int]:
    t = np.arange(0.0, 1.0 + 1e-9, 0.01)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 1.0)
    q = Q_A + 1.0 * s[:, None] * np.array([1.0, 0.5, -0.7, 0.8, -0.6, 1.0])  # ~90-110 deg/s
    rep = RegionReport("bench", len(t), 1.0, 0, 0.0, 0.0)

    def hook(k: int, t_k: float, q_k: np.ndarray) -> None:
        if k == 40 and stall > 0:
            time.sleep(stall)

    with ArmSimServer("127.0.0.1", 0, ArmSimConfig(q_initial=Q_A, speed_factor=10.0)) as sim:
        log = SessionLog(new_log_path(log_dir, "bench"))
        sess = ArmSession(*sim.address, cfg, log)
        try:
            sess.run_joint_path("bench", t, q, rep, hook=hook)
            outcome = "ok"
        except Exception as e:  # noqa: BLE001 - reported in the table
            outcome = type(e).__name__
            sess.stop()
        finally:
            sess.close()
            log.close()
    return outcome, float(np.rad2deg(rep.max_tracking_error)), len(rep.t_measured)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stalls", default="0,100,238,600", help="send stalls to inject (ms)")
    ap.add_argument("--load", type=int, default=0, help="busy processes during the run")
    args = ap.parse_args()
    stalls = [float(x) / 1000.0 for x in args.stalls.split(",")]
    base = dict(completion_margin=2.0, reply_timeout=1.0)
    configs = {
        "baseline (frames)": ExecuteConfig(tracking_lag=0.0, stream_stall_limit=5.0, **base),
        "ours (time-based)": ExecuteConfig(**base),
    }
    procs = [
        mp.Process(target=_busy, args=(time.monotonic() + 600,), daemon=True)
        for _ in range(args.load)
    ]
    for p in procs:
        p.start()
    try:
        print(f"{'window':<20}{'stall ms':>9}  {'outcome':<16}{'max err deg':>12}{'polls':>7}")
        with tempfile.TemporaryDirectory() as d:
            for stall in stalls:
                for name, cfg in configs.items():
                    out, err, n = run_once(cfg, stall, Path(d))
                    print(f"{name:<20}{stall * 1000:>9.0f}  {out:<16}{err:>12.2f}{n:>7}")
    finally:
        for p in procs:
            p.terminate()
            p.join()


if __name__ == "__main__":
    main()
