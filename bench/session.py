"""Session benchmark: the whole-face session per head pose, and the timing against today's.

For each head pose (the six of bench/planning.py, or ``--poses``, or ``--capture``) a
simulated capture is made, reconstructed, segmented and planned (ours, with the session).
Printed:

1. per pose: the session's duration, its speed-limit bound (every interval at its
   speed-limited duration: joint speed qd_scale x the RM65 limits, 50 mm/s TCP on and near the
   face, 0.25 m/s beyond; no acceleration), their ratio, the brush's share of the time on the
   skin, the transit time, the longest sample, the largest joint jerk and acceleration, the
   regions valid and in the session, the least region coverage, the checks (every sample
   again, the link-to-head clearance of every sample included: ``verify_session(...,
   check_all=True)``), and the planning and session times;
2. for the first pose, per region, the same paths (the planned joint rows) timed by the
   discrete passes of ``planning/timing.py`` (the baseline, same run) and by
   ``planning/topp.py``: duration, bound, ratio, longest sample, largest jerk, compute time.

    .venv/bin/python bench/session.py                         # 6 head poses, 36-frame captures
    .venv/bin/python bench/session.py --poses 0.52,0,0.37,0,0  # a subset
    .venv/bin/python bench/session.py --capture CAPTURE
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from planning import DEFAULT_POSES  # noqa: E402

from facewash.io.capture import load_capture  # noqa: E402
from facewash.planning.config import PlanConfig  # noqa: E402
from facewash.planning.pipeline import plan_reconstruction  # noqa: E402
from facewash.planning.region_planner import PlanContext  # noqa: E402
from facewash.planning.session import (  # noqa: E402
    NEAR_FACE,
    TCP_SPEED_FAR,
    build_session,
    verify_session,
)
from facewash.planning.timing import time_parameterize  # noqa: E402
from facewash.planning.topp import sample_jerk, speed_limited_durations, time_optimal  # noqa: E402
from facewash.robot.rm65 import QD_MAX  # noqa: E402


def _table(head: list[str], rows: list[list[str]]) -> str:
    w = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(str(h).rjust(w[i]) for i, h in enumerate(head))]
    lines += ["  ".join(str(c).rjust(w[i]) for i, c in enumerate(r)) for r in rows]
    return "\n".join(lines)


def _plan(cap_dir: Path, cfg: PlanConfig):
    from facewash.perception.pipeline import reconstruct
    from facewash.planning.clearance.checker import CloudClearanceChecker
    from facewash.regions.pipeline import segment

    cap = load_capture(cap_dir)
    recon = reconstruct(cap)
    fr = segment(recon)
    X_EC = np.asarray(recon.info.get("X_EC_estimated", cap.X_EC), dtype=float)
    c = cfg.collision
    checker = CloudClearanceChecker(
        recon.points_B,
        cfg.tool,
        X_EC,
        voxel=c.head_voxel,
        radius=c.head_sphere_radius,
        representation=c.head_model,
    )
    t0 = time.perf_counter()
    res = plan_reconstruction(
        recon, fr, cfg, "ours", None, cap, X_EC, checker=checker, session=True
    )
    wall = time.perf_counter() - t0
    ctx = PlanContext(np.asarray(recon.points_B), np.asarray(recon.normals_B), checker, cfg)
    return res, ctx, wall


def session_row(label: str, res, ctx, wall: float, far: float = TCP_SPEED_FAR) -> list[str]:
    s = res.info["session"]
    m = s.metrics
    t0 = time.perf_counter()
    checks = verify_session(
        s, {k: p.config for k, p in res.regions.items()}, ctx, far, NEAR_FACE, check_all=True
    )
    t_check = time.perf_counter() - t0
    n_valid = sum(rp.valid for rp in res.regions.values())
    cover = min(rp.metrics.get("coverage", 0.0) for rp in res.regions.values())
    return [
        label,
        f"{m['duration']:.1f}",
        f"{m['speed_limit_bound']:.1f}",
        f"{m['duration_ratio']:.2f}",
        f"{m['contact_share'] * 100:.1f}%",
        f"{m['transit_time']:.1f}",
        f"{m['longest_sample'] * 1e3:.0f}",
        f"{m['max_joint_jerk']:.0f}",
        f"{m['max_joint_acceleration']:.2f}",
        f"{n_valid}/{len(res.regions)} ({len(s.order)})",
        f"{cover * 100:.1f}%",
        "pass" if (s.valid and not checks) else "FAIL: " + "; ".join(s.failures + checks),
        f"{wall:.1f}",
        f"{res.info['session_time']:.1f}",
        f"{t_check:.1f}",
    ]


SESSION_HEAD = ["head pose", "dur s", "bound s", "ratio", "on skin", "transit s", "max dt ms"]
SESSION_HEAD += ["jerk rad/s3", "acc rad/s2", "valid (in session)", "min cover", "checks"]
SESSION_HEAD += ["plan s", "session s", "check s"]


def timing_rows(res, cfg: PlanConfig) -> list[list[str]]:
    """Per region: the planned rows timed by both methods (same run, same rows)."""
    tm = cfg.timing
    qd = QD_MAX * tm.qd_scale
    rows = []
    for k, rp in res.regions.items():
        Q, X, c = rp.Q, rp.X_BT, rp.contact
        bound = float(np.sum(speed_limited_durations(Q, X, qd, tm.tcp_speed, tm.tcp_rot_speed)))
        t0 = time.perf_counter()
        t_old = time_parameterize(Q, X, qd, tm.qdd_max, tm.tcp_speed, tm.tcp_rot_speed)
        c_old = time.perf_counter() - t0
        t0 = time.perf_counter()
        tp = time_optimal(Q, X, c, cfg.tool, qd, tm.qdd_max, tm.tcp_speed, tm.tcp_rot_speed)
        c_new = time.perf_counter() - t0
        for name, t, Qt, ct in (("discrete passes", t_old, Q, c_old), ("topp", tp.t, tp.Q, c_new)):
            rows.append(
                [
                    k,
                    name,
                    f"{t[-1]:.1f}",
                    f"{bound:.1f}",
                    f"{t[-1] / bound:.2f}",
                    f"{np.max(np.diff(t)) * 1e3:.0f}",
                    f"{int(np.sum(np.diff(t) > 0.05))}",
                    f"{np.max(np.abs(sample_jerk(t, Qt))):.0f}",
                    f"{ct:.2f}",
                ]
            )
    return rows


TIMING_HEAD = ["region", "timing", "dur s", "bound s", "ratio", "max dt ms", "> 50 ms"]
TIMING_HEAD += ["jerk rad/s3", "compute s"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--capture", type=Path, default=None, help="use this capture")
    ap.add_argument("--poses", type=str, nargs="*", default=None, help="x,y,z,yaw_deg,pitch_deg")
    ap.add_argument("--frames", type=int, default=36)
    ap.add_argument(
        "--far",
        type=float,
        nargs="*",
        default=[],
        help="also rebuild each session with these transit TCP speeds beyond the face (m/s)",
    )
    args = ap.parse_args()
    cfg = PlanConfig()
    caps: list[tuple[str, Path]] = []
    if args.capture is not None:
        caps.append((f"capture {args.capture}", args.capture))
    else:
        from facewash.models.cell_config import head_pose
        from facewash.sim.simulate import SimConfig, simulate_capture

        poses = (
            [tuple(float(v) for v in p.split(",")) for p in args.poses]
            if args.poses
            else DEFAULT_POSES
        )
        tmp = Path(tempfile.mkdtemp(prefix="facewash_bench_session_"))
        for i, (x, y, z, yaw, pitch) in enumerate(poses):
            X_BH = head_pose(x, y, z, np.radians(yaw), np.radians(pitch))
            cap = simulate_capture(
                tmp / f"cap{i}", SimConfig(seed=i, n_frames=args.frames, X_BH=X_BH), progress=False
            )
            caps.append((f"({x:.2f},{y:.2f},{z:.2f}) yaw {yaw:.0f} pitch {pitch:.0f}", cap))
    rows, first = [], None
    for label, cap in caps:
        res, ctx, wall = _plan(Path(cap), cfg)
        rows.append(session_row(label, res, ctx, wall))
        print(_table(SESSION_HEAD, rows[-1:]), flush=True)
        for far in args.far:
            frames = load_capture(Path(cap)).frames
            vias = np.array([f.q for f in frames if f.anchor is not None and f.q is not None])
            s0 = res.info["session"]
            res.info["session"] = build_session(
                res.regions, ctx, frames[-1].q, tcp_speed_far=far, q_via=vias if len(vias) else None
            )
            rows.append(session_row(f"{label}, far {far:.2f} m/s", res, ctx, wall, far))
            res.info["session"] = s0
            print(_table(SESSION_HEAD, rows[-1:]), flush=True)
        if first is None:
            first = (label, res)
        for k, rp in res.regions.items():
            if rp.failures:
                print(f"  {k}: {'; '.join(rp.failures)}")
    print("\n=== session per head pose (bound: every interval at its speed limit)")
    print(_table(SESSION_HEAD, rows))
    print(f"\n=== timing of the same paths, {first[0]} (baseline: planning/timing.py, same run)")
    print(_table(TIMING_HEAD, timing_rows(first[1], cfg)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
