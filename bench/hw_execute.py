"""Execution benchmark: stream a region at 10 ms against the arm simulator whose state replies
take ``--latency`` s (a real controller answers in ~5-20 ms), two ways, in the same run:

- baseline: poll ``get_current_arm_state`` synchronously from the streaming loop every 2nd
  frame (the frame waits for the reply);
- ours: ``ArmSession.run_joint_path`` as ``execute_plan`` runs it (tracking-monitor thread).

Columns: frames, planned duration (s), streaming wall time (s), worst lateness of a frame
against its schedule (ms), schedule re-anchors (the stream fell > 1 period behind), polls,
max tracking error (deg).

Run: ``.venv/bin/python bench/hw_execute.py [--seconds 5] [--latency 0.01] [--plan PLAN_DIR]``
(``--plan``: the first region of a plan directory instead of a synthetic path).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from facewash.hardware.arm_sim import ArmSimConfig, ArmSimServer, Fault
from facewash.hardware.execute import ArmSession, ExecuteConfig, RegionReport
from facewash.hardware.plan_file import load_plan
from facewash.hardware.session_log import SessionLog

Q_A = np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])


def _path(seconds: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, seconds, int(seconds / 0.05) + 1)
    s = 0.5 - 0.5 * np.cos(2 * np.pi * t / seconds)
    return t, Q_A + 0.3 * s[:, None] * np.array([1.0, 0.5, -0.7, 0.8, -0.6, 1.0])


def _run(name: str, t, q, latency: float, sync_poll: bool) -> str:
    cfg = ExecuteConfig(completion_margin=2.0)
    faults = [Fault("latency", delay_s=latency, command="get_current_arm_state")] if latency else []
    sim_cfg = ArmSimConfig(q_initial=q[0], speed_factor=10.0)
    with ArmSimServer(config=sim_cfg, faults=faults) as server:
        sess = ArmSession(*server.address, cfg, SessionLog(None))
        rep = RegionReport(name, len(t), float(t[-1] - t[0]), 0, 0.0, 0.0)
        polls = [0]

        def hook(k: int, t_k: float, q_k: np.ndarray) -> None:
            if sync_poll and k % 2 == 0:
                sess.state()
                polls[0] += 1

        t0 = time.monotonic()
        sess.run_joint_path(name, t, q, rep, hook=hook)
        wall = time.monotonic() - t0
        st = sess.client.stream_stats
        sess.close()
    n_polls = polls[0] + len(rep.q_measured)
    return (
        f"| {name:<34} | {int(st['frames']):6d} | {rep.duration:7.2f} | {wall:7.2f} | "
        f"{st['max_late'] * 1e3:8.1f} | {int(st['reanchors']):5d} | {n_polls:5d} | "
        f"{np.rad2deg(rep.max_tracking_error):7.3f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--latency", type=float, default=0.01, help="state reply latency (s)")
    ap.add_argument("--plan", default=None)
    a = ap.parse_args()
    if a.plan:
        tr = next(iter(load_plan(a.plan).trajectories.values()))
        t, q = tr.t, tr.q
    else:
        t, q = _path(a.seconds)
    print(f"\nstreaming at 10 ms, state replies delayed {a.latency * 1e3:.0f} ms")
    print(
        "| method | frames | plan s | wall s | worst late ms | re-anchors | polls | max err deg |"
        "\n|---|---|---|---|---|---|---|---|"
    )
    print(_run("baseline: poll in the stream loop", t, q, a.latency, True))
    print(_run("ours: tracking-monitor thread", t, q, a.latency, False))


if __name__ == "__main__":
    main()
