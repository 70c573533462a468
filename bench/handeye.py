"""Hand-eye anchoring benchmark: the model placement in {B} on simulated captures.

For several seeds and head poses (incl. the held-out seed 11 / yaw -8 deg and seed 7 /
yaw -10 deg captures that the unweighted solve misplaced), one reconstruction is run with
``anchoring="front"``; its registered camera poses X_WC_i are then placed in {B} by
  - ``old``: the robot-world/hand-eye solve with frames counted as independent
    (``n_independent`` = number of frames, prior 3 mm / 1 deg: the previous default),
  - ``new``: the current default (path-correlated drift, ``n_independent=1``, prior
    2 mm / 0.5 deg: ``ReconConfig.handeye_*``),
  - ``front``: the front anchor at its reported pose,
and the fused cloud and landmarks are moved rigidly with the placement (the reconstruction
is equivariant to it). Reported per capture and on average: fused-cloud RMS distance to the
true surface, landmark error median / p95, hand-eye error vs truth.json
``T_flange_camera_true`` (translation mm, rotation deg).

    .venv/bin/python bench/handeye.py             # 10 captures x 45 frames
    .venv/bin/python bench/handeye.py --quick     # the 2 held-out captures
Captures are cached in --work (default /tmp/facewash_handeye_caps).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

CAPTURES = [  # name, seed, head yaw (deg)
    ("heldout_yaw-8_s11", 11, -8.0),
    ("yaw-10_s7", 7, -10.0),
    ("default_s0", 0, 0.0),
    ("yaw+12_s1", 1, 12.0),
    ("yaw+5_s5", 5, 5.0),
    ("yaw+10_s9", 9, 10.0),
    ("yaw-4_s13", 13, -4.0),
    ("moved+pitch_s2", 2, None),
    ("yaw+3_s21", 21, 3.0),  # added after the defaults were fixed (fresh seeds)
    ("yaw-7_s17", 17, -7.0),
]


def _capture(work: Path, name: str, seed: int, yaw: float | None, n: int) -> Path:
    from facewash.models.cell_config import head_pose
    from facewash.sim.simulate import SimConfig, simulate_capture

    out = work / f"{name}_{n}"
    if (out / "truth.json").is_file():
        return out
    if out.exists():
        raise SystemExit(f"{out}: incomplete cached capture; remove it or choose another --work")
    if yaw is None:
        X_BH = head_pose(x=0.50, y=0.03, z=0.38, pitch=np.radians(6.0))
    else:
        X_BH = head_pose(yaw=np.radians(yaw))
    return simulate_capture(out, SimConfig(X_BH=X_BH, seed=seed, n_frames=n), progress=False)


def _evaluate(cap_dir: Path) -> list[tuple]:
    from facewash.io.capture import load_capture, load_truth
    from facewash.perception.config import ReconConfig, RegistrationConfig
    from facewash.perception.evaluate import cloud_distance_to_mesh
    from facewash.perception.handeye import solve_robot_world_hand_eye
    from facewash.perception.pipeline import reconstruct
    from facewash.robot.transforms import invert, rotation_angle, transform_points

    cap, truth = load_capture(cap_dir), load_truth(cap_dir)
    rec = reconstruct(cap, ReconConfig(registration=RegistrationConfig(anchoring="front")))
    X_EC_true = np.array(truth.raw["T_flange_camera_true"], float)
    X_BW_f = np.array(rec.info["X_BW"])
    drop = set(rec.info["frames_dropped"])
    valid = [i for i in range(rec.info["frames"]) if i not in drop]
    X_WC = [invert(X_BW_f) @ np.array(rec.info["X_BC"][i]) for i in valid]
    X_BE = [cap.frames[i].X_BE for i in valid]
    d = ReconConfig()
    solves = {
        "old": dict(sigma_prior=(0.003, np.radians(1.0)), n_independent=len(valid)),
        "new": dict(
            sigma_frame=d.handeye_sigma_frame,
            sigma_prior=(d.handeye_prior_m, d.handeye_prior_rad),
            n_independent=d.handeye_independent_frames,
        ),
    }
    rows = []
    for method in ("old", "new", "front"):
        if method == "front":
            X_BW, X_EC = X_BW_f, cap.X_EC
        else:
            he = solve_robot_world_hand_eye(X_BE, X_WC, cap.X_EC, np.eye(4), **solves[method])
            X_BW, X_EC = he.X_BW, he.X_EC
        T = X_BW @ invert(X_BW_f)
        c = cloud_distance_to_mesh(transform_points(T, rec.points_B), truth.mesh_path, truth.X_BH)
        e = np.linalg.norm(transform_points(T, rec.landmarks_B) - truth.landmarks_B, axis=1)
        e = e[np.isfinite(e)]
        D = invert(X_EC_true) @ X_EC
        rows.append(
            (
                method,
                np.sqrt(np.mean(c**2)) * 1e3,
                np.median(e) * 1e3,
                np.percentile(e, 95) * 1e3,
                np.linalg.norm(D[:3, 3]) * 1e3,
                np.degrees(rotation_angle(D[:3, :3])),
            )
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/facewash_handeye_caps"))
    ap.add_argument("--frames", type=int, default=45)
    ap.add_argument("--quick", action="store_true", help="only the two held-out captures")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    caps = CAPTURES[:2] if args.quick else CAPTURES
    head = "capture                method  cloud_rms  lm_med  lm_p95  he_t_mm  he_r_deg"
    print(head)
    all_rows = []
    for name, seed, yaw in caps:
        for r in _evaluate(_capture(args.work, name, seed, yaw, args.frames)):
            all_rows.append(r)
            print(f"{name:22s} {r[0]:6s} " + "".join(f"{v:9.2f}" for v in r[1:]), flush=True)
    print("-" * len(head))
    for m in ("old", "new", "front"):
        a = np.array([r[1:] for r in all_rows if r[0] == m])
        print(
            f"{'mean':22s} {m:6s} "
            + "".join(f"{v:9.2f}" for v in a.mean(0))
            + f"   (max cloud_rms {a[:, 0].max():.2f})"
        )


if __name__ == "__main__":
    main()
