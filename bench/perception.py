"""Perception benchmark on simulated captures: accuracy vs ground truth, speed, memory.

For several head poses and seeds, a capture is simulated (``facewash.sim``) and reconstructed
with each registration: ``model`` (frame-to-model ICP, the default), ``chain`` (the method's
frame-to-frame ICP baseline) and ``arm`` (reported arm poses only) side by side, in the same
run. Reported: landmark 3D error vs truth.json (median / p95 / max, per face area for the
default), fused-cloud distance to the true surface (RMS), camera-pose drift at the anchors
(displacement of the face point on the camera axis, max over the three anchors), time per
frame (median of the per-frame loop: image loading, crop, registration, fusion) and the
whole run, and the peak memory (RSS) of a reconstruct run on a 90-frame capture in a
separate process.

    .venv/bin/python bench/perception.py            # 3 captures x 45 frames + 90-frame run
    .venv/bin/python bench/perception.py --quick    # 1 capture x 20 frames
Captures are cached in --work (default /tmp/facewash_bench_perception).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

GOALS = {"lm_median": 1.5, "lm_p95": 4.0, "cloud_rms": 1.0, "ms_per_frame": 33.0, "mem_gb": 2.0}


def _captures(quick: bool, frames: int):
    from facewash.models.cell_config import head_pose

    if quick:
        return [("default/s0", head_pose(), 0, frames)]
    return [
        ("default/s0", head_pose(), 0, frames),
        ("yaw+12/s1", head_pose(yaw=np.radians(12.0)), 1, frames),
        ("moved+pitch/s2", head_pose(x=0.50, y=0.03, z=0.38, pitch=np.radians(6.0)), 2, frames),
    ]


def _simulate(work: Path, name: str, X_BH: np.ndarray, seed: int, n: int) -> Path | None:
    from facewash.sim.simulate import SimConfig, simulate_capture

    out = work / f"{name.replace('/', '_')}_{n}"
    if (out / "truth.json").is_file():
        return out
    if out.exists():
        raise SystemExit(f"{out}: incomplete cached capture; remove it or choose another --work")
    try:
        return simulate_capture(out, SimConfig(X_BH=X_BH, seed=seed, n_frames=n), progress=False)
    except ValueError as e:  # e.g. head pose not reachable by the acquisition path
        print(f"  skipped {name}: {e}")
        return None


def _run(cap_dir: Path, registration: str) -> dict:
    from facewash.io.capture import load_capture, load_truth
    from facewash.perception.config import ReconConfig, RegistrationConfig
    from facewash.perception.evaluate import evaluate
    from facewash.perception.pipeline import reconstruct

    cap = load_capture(cap_dir)
    t0 = time.perf_counter()
    recon = reconstruct(cap, ReconConfig(registration=RegistrationConfig(method=registration)))
    total = time.perf_counter() - t0
    ev = evaluate(recon, load_truth(cap_dir))
    ms = np.median([r["time"] for r in recon.frame_reports]) * 1e3
    cpu = np.median([r["cpu_time"] for r in recon.frame_reports]) * 1e3
    return {
        "lm_median": ev["landmarks"]["median"] * 1e3,
        "lm_p95": ev["landmarks"]["p95"] * 1e3,
        "lm_max": ev["landmarks"]["max"] * 1e3,
        "lm_n": ev["landmarks"]["n"],
        "inner_median": ev["landmarks_inner"]["median"] * 1e3,
        "inner_p95": ev["landmarks_inner"]["p95"] * 1e3,
        "oval_median": ev["landmarks_oval"]["median"] * 1e3,
        "cloud_rms": ev["cloud"]["rms"] * 1e3,
        "drift": max(v["at_face"] for v in ev["anchor_pose_error"].values()) * 1e3,
        "rel_drift": max(ev["anchor_relative_drift"].values()) * 1e3,
        "ms_per_frame": ms,
        "cpu_ms_per_frame": cpu,
        "total_s": total,
        "frames": len(cap.frames),
        "dropped": len(recon.info["frames_dropped"]),
        "areas": {k: v["median"] * 1e3 for k, v in ev["landmark_areas"].items()},
    }


_CHILD = """
import json, resource, sys, time
from facewash.perception.pipeline import reconstruct
from facewash.perception.config import ReconConfig, RegistrationConfig
t = time.perf_counter()
r = reconstruct(sys.argv[1], ReconConfig(registration=RegistrationConfig(method=sys.argv[2])))
print(json.dumps({"rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
                  "total_s": time.perf_counter() - t, "points": len(r.points_B)}))
"""


def _peak_memory(cap_dir: Path, registration: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(cap_dir), registration],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one capture of 20 frames")
    ap.add_argument("--frames", type=int, default=None, help="frames per capture (default 45)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/facewash_bench_perception"))
    args = ap.parse_args(argv)
    frames = args.frames or (20 if args.quick else 45)
    args.work.mkdir(parents=True, exist_ok=True)

    rows = []
    for name, X_BH, seed, n in _captures(args.quick, frames):
        print(f"simulating {name} ({n} frames) ...", flush=True)
        cap = _simulate(args.work, name, X_BH, seed, n)
        if cap is None:
            continue
        for reg in ("model", "chain", "arm"):
            r = _run(cap, reg)
            rows.append((name, reg, r))
            print(f"  {reg:5s} done ({r['total_s']:.1f} s)", flush=True)

    hdr = (
        f"{'capture':16s} {'reg':5s} {'lm med':>7s} {'lm p95':>7s} {'lm max':>7s} {'n':>4s} "
        f"{'cloud':>6s} {'drift':>6s} {'rel':>5s} {'ms/fr':>6s} {'cpu':>6s} {'total':>6s} "
        f"{'drop':>4s}"
    )
    print(
        "\nLandmark error, cloud RMS to the true surface, drift: mm. ms/fr: median per-frame "
        "loop wall time; cpu: its CPU time (all threads).\ndrift: camera error at the face, max "
        "over the anchors (includes the hand-eye error the motion cannot observe); rel: side "
        "anchors relative to the front one (registration drift alone).\nThe machine is shared: "
        "compare rows of the same run."
    )
    print(hdr)
    print("-" * len(hdr))
    for name, reg, r in rows:
        print(
            f"{name:16s} {reg:5s} {r['lm_median']:7.2f} {r['lm_p95']:7.2f} {r['lm_max']:7.2f} "
            f"{r['lm_n']:4d} {r['cloud_rms']:6.2f} {r['drift']:6.2f} {r['rel_drift']:5.2f} "
            f"{r['ms_per_frame']:6.1f} "
            f"{r['cpu_ms_per_frame']:6.1f} {r['total_s']:6.1f} {r['dropped']:4d}"
        )
    print("-" * len(hdr))
    for reg in ("model", "chain", "arm"):
        rs = [r for _, g, r in rows if g == reg]
        if rs:
            m = {k: float(np.mean([r[k] for r in rs])) for k in rs[0] if k != "areas"}
            print(
                f"{'mean':16s} {reg:5s} {m['lm_median']:7.2f} {m['lm_p95']:7.2f} "
                f"{m['lm_max']:7.2f} {m['lm_n']:4.0f} {m['cloud_rms']:6.2f} {m['drift']:6.2f} "
                f"{m['rel_drift']:5.2f} "
                f"{m['ms_per_frame']:6.1f} {m['cpu_ms_per_frame']:6.1f} {m['total_s']:6.1f} "
                f"{m['dropped']:4.0f}"
            )
    g = GOALS
    print(
        f"{'goal':16s} {'':5s} {g['lm_median']:7.2f} {g['lm_p95']:7.2f} {'':7s} {'':4s} "
        f"{g['cloud_rms']:6.2f} {'':6s} {'':5s} {g['ms_per_frame']:6.1f}"
    )
    print("\nlandmarks without the 36 face-oval (silhouette) points, and the oval alone (mm):")
    for name, reg, r in rows:
        print(
            f"  {name:16s} {reg:5s} inner median {r['inner_median']:.2f} p95 "
            f"{r['inner_p95']:.2f} | oval median {r['oval_median']:.2f}"
        )
    areas = [r["areas"] for _, g_, r in rows if g_ == "model"]
    if areas:
        print("\nmodel: landmark median error per face area (mm), mean over captures")
        print("  " + "  ".join(f"{k} {np.mean([a[k] for a in areas]):.2f}" for k in areas[0]))

    if not args.quick:
        print("\npeak memory of one reconstruct run (separate process, 90 frames) ...", flush=True)
        cap90 = _simulate(args.work, "default/s3", _captures(False, 90)[0][1], 3, 90)
        if cap90 is not None:
            mem = _peak_memory(cap90, "model")
            print(
                f"  model, 90 frames: peak RSS {mem['rss_gb']:.2f} GB (goal < {g['mem_gb']} GB), "
                f"{mem['total_s']:.1f} s, {mem['points']} points"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
