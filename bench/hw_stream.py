"""Hardware-link benchmark against the arm simulator on 127.0.0.1.

1. Request round trip: ``get_current_arm_state`` latency (ms), mean / p50 / p99 / max.
2. ``movej_canfd`` stream timing, as seen by the arm (simulator receive times) for ``--frames``
   frames at ``--period`` s: ``RM65Client.stream_joints`` (absolute schedule, re-anchored when
   late) against the baseline in the same run, a naive ``send(); sleep(period)`` loop.
   Columns: mean interval (ms), interval std (ms), worst |interval - period| (ms), and the drift
   of the last frame against the ideal schedule (ms): the naive loop accumulates the send and
   wake-up overhead every frame.

Run: ``.venv/bin/python bench/hw_stream.py [--frames 300] [--period 0.01] [--n 300]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from facewash.hardware.arm_sim import ArmSimConfig, ArmSimServer
from facewash.hardware.client import RM65Client
from facewash.hardware.protocol import joints_to_wire

Q_A = np.deg2rad([0.0, -20.0, 100.0, 0.0, 70.0, 0.0])


def _intervals(server: ArmSimServer, since: int) -> np.ndarray:
    t = np.array(
        [
            tt
            for tt, m in zip(server.received_t[since:], server.received[since:], strict=True)
            if m.get("command") == "movej_canfd"
        ]
    )
    return t


def _row(name: str, t: np.ndarray, period: float) -> str:
    d = np.diff(t)
    drift = (t[-1] - t[0]) - period * (len(t) - 1)
    return (
        f"| {name:<28} | {len(t):6d} | {d.mean() * 1e3:8.3f} | {d.std() * 1e3:7.3f} | "
        f"{np.max(np.abs(d - period)) * 1e3:8.3f} | {drift * 1e3:9.2f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--period", type=float, default=0.01)
    ap.add_argument("--n", type=int, default=300, help="round trips to time")
    a = ap.parse_args()
    with ArmSimServer(config=ArmSimConfig(q_initial=Q_A)) as server:
        with RM65Client(*server.address, canfd_period=a.period, follow=a.period <= 0.01) as cl:
            lat = []
            for _ in range(a.n):
                t0 = time.perf_counter()
                cl.get_current_arm_state()
                lat.append(time.perf_counter() - t0)
            lat = np.array(lat) * 1e3
            print("\nrequest round trip, get_current_arm_state (ms)")
            print("| n | mean | p50 | p99 | max |\n|---|---|---|---|---|")
            print(
                f"| {a.n} | {lat.mean():.3f} | {np.percentile(lat, 50):.3f} | "
                f"{np.percentile(lat, 99):.3f} | {lat.max():.3f} |"
            )
            amp = np.deg2rad(20.0)
            s = np.linspace(0, 1, a.frames)
            qs = Q_A + amp * (0.5 - 0.5 * np.cos(np.pi * s))[:, None] * np.ones(6)
            # baseline: naive send + sleep(period)
            since = len(server.received)
            cl.begin_canfd(server.q)
            for q in qs:
                cl.send({"command": "movej_canfd", "joint": joints_to_wire(q), "follow": True})
                time.sleep(a.period)
            t_naive = _intervals(server, since)
            time.sleep(0.1)
            since = len(server.received)
            cl.begin_canfd(server.q)
            stats = cl.stream_joints(qs[::-1])
            time.sleep(0.05)
            t_ours = _intervals(server, since)
    print(f"\nmovej_canfd stream at {a.period * 1e3:.1f} ms, intervals seen by the arm")
    print("| stream | frames | mean ms | std ms | worst ms | drift ms |\n|---|---|---|---|---|---|")
    print(_row("baseline: send + sleep", t_naive, a.period))
    print(_row("RM65Client.stream_joints", t_ours, a.period))
    print(
        f"\nstream_joints re-anchored {stats['reanchors']} time(s), max late "
        f"{stats['max_late'] * 1e3:.2f} ms"
    )


if __name__ == "__main__":
    main()
