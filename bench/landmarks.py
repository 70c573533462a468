"""Landmark accuracy diagnostics on simulated captures: where the 3D landmark error comes from.

Three tables, each comparing the baseline (Face Mesh on the image as is) with the mirror
average (``detect_landmarks_px(flip_average=True)``, the default) in the same run:

1. Face Mesh conventions on the sim's source photo (skimage astronaut): a 1 px shift of the
   image must move the detections by 1 px (pixel convention), and the detections' drift when
   the same photo is only upscaled (Face Mesh is not equivariant to resampling; the simulated
   head's truth landmarks are Face Mesh on this photo, whose face is ~92 px wide, while the
   captures see it ~210 px wide: the source of the ~+1 px u bias of the renders).
2. 2D: detections vs the true landmarks projected with the true camera poses, over every
   ``--step``-th frame of each capture (median u / v offset, median and p95 distance, px).
3. 3D error budget of ``reconstruct`` (mm): the landmarks in {B}; the same after removing the
   rigid placement error of the whole model (fused cloud ICP-aligned to the true surface:
   hand-eye/anchoring, which no landmark method can see); and the floor of the detector:
   detections ray-cast onto the TRUE mesh from the TRUE camera poses, from the best-facing
   view only and as the median over all views facing within ``acos(0.85)``.

    .venv/bin/python bench/landmarks.py            # the 3 bench/perception.py captures
    .venv/bin/python bench/landmarks.py --quick    # 1 capture, fewer frames
    .venv/bin/python bench/landmarks.py --heldout  # + a capture with an unused seed/pose

Captures are shared with bench/perception.py (--work, default /tmp/facewash_bench_perception).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

MODES = {"direct": False, "mirror-avg": True}


def _captures(quick: bool, heldout: bool = False):
    from facewash.models.cell_config import head_pose

    caps = [
        ("default/s0", head_pose(), 0),
        ("yaw+12/s1", head_pose(yaw=np.radians(12.0)), 1),
        ("moved+pitch/s2", head_pose(x=0.50, y=0.03, z=0.38, pitch=np.radians(6.0)), 2),
    ]
    caps = caps[:1] if quick else caps
    if heldout:  # a seed and head pose bench/perception.py does not use
        caps.append(("heldout yaw-8/s11", head_pose(yaw=np.radians(-8.0)), 11))
    return caps


def _simulate(work: Path, name: str, X_BH: np.ndarray, seed: int, n: int) -> Path:
    from facewash.sim.simulate import SimConfig, simulate_capture

    out = work / f"{name.replace('/', '_').replace(' ', '_')}_{n}"
    if (out / "truth.json").is_file():
        return out
    if out.exists():
        raise SystemExit(f"{out}: incomplete cached capture; remove it or choose another --work")
    return simulate_capture(out, SimConfig(X_BH=X_BH, seed=seed, n_frames=n), progress=False)


def _inner() -> np.ndarray:
    from facewash.perception.evaluate import FACE_OVAL

    m = np.ones(468, bool)
    m[list(FACE_OVAL)] = False
    return m


def photo_table() -> None:
    import cv2
    import skimage.data

    from facewash.perception.facemesh import detect_landmarks_px

    img = skimage.data.astronaut()
    inner = _inner()
    print("\n1. Face Mesh on the sim's photo (offsets in photo px, median over inner landmarks)")
    print(f"  {'test':28s} " + " ".join(f"{m:>22s}" for m in MODES))
    ref = {m: detect_landmarks_px(img, flip_average=f) for m, f in MODES.items()}
    shifted = np.empty_like(img)
    shifted[:, 1:], shifted[:, 0] = img[:, :-1], img[:, 0]
    cells = []
    for m, f in MODES.items():
        d = detect_landmarks_px(shifted, flip_average=f) - ref[m]
        cells.append(f"du {np.median(d[inner, 0]):+.2f} dv {np.median(d[inner, 1]):+.2f}")
    print(f"  {'image shifted +1 px in u':28s} " + " ".join(f"{c:>22s}" for c in cells))
    for s in (1.5, 2.0, 2.7):
        up = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_CUBIC)
        cells = []
        for m, f in MODES.items():
            d = (detect_landmarks_px(up, flip_average=f) + 0.5) / s - 0.5 - ref[m]
            cells.append(f"du {np.median(d[inner, 0]):+.2f} dv {np.median(d[inner, 1]):+.2f}")
        print(f"  {f'photo upscaled x{s} (cubic)':28s} " + " ".join(f"{c:>22s}" for c in cells))


def _true_mesh_scene(truth):
    import open3d as o3d

    from facewash.robot.transforms import transform_points

    mesh = o3d.io.read_triangle_mesh(str(truth.mesh_path))
    V = transform_points(truth.X_BH, np.asarray(mesh.vertices))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(V.astype(np.float32)),
        o3d.core.Tensor(np.asarray(mesh.triangles).astype(np.uint32)),
    )
    return scene, mesh, V


def _cast(scene, X_BC: np.ndarray, intr, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hit points (468,3) in {B} (NaN = miss) and cos(view ray, surface normal) (468,)."""
    import open3d as o3d

    from facewash.perception.rgbd import pixel_rays

    r = pixel_rays(intr, uv[:, 0], uv[:, 1])
    d = (r / np.linalg.norm(r, axis=1, keepdims=True)) @ X_BC[:3, :3].T
    o = np.broadcast_to(X_BC[:3, 3], d.shape)
    ans = scene.cast_rays(o3d.core.Tensor(np.hstack([o, d]).astype(np.float32)))
    t = ans["t_hit"].numpy().astype(float)
    p = o + d * t[:, None]
    p[~np.isfinite(t)] = np.nan
    cos = -np.einsum("ij,ij->i", ans["primitive_normals"].numpy(), d)
    return p, np.where(np.isfinite(t), cos, -1.0)


def _mm(e: np.ndarray) -> str:
    e = e[np.isfinite(e)] * 1e3
    return f"{np.median(e):5.2f} {np.percentile(e, 95):5.2f} {e.size:4d}"


def capture_tables(cap_dir: Path, name: str, step: int) -> tuple[list[str], list[str]]:
    import warnings

    import open3d as o3d

    from facewash.io.capture import load_capture, load_truth
    from facewash.perception import facemesh
    from facewash.perception.config import LandmarkConfig, ReconConfig
    from facewash.perception.evaluate import evaluate, true_camera_poses
    from facewash.perception.pipeline import reconstruct
    from facewash.perception.rgbd import project
    from facewash.robot.transforms import invert, transform_points

    cap, truth = load_capture(cap_dir), load_truth(cap_dir)
    X_true = true_camera_poses(truth)
    if X_true is None:
        raise SystemExit(f"{cap_dir}: truth.json has no true camera poses")
    inner = _inner()
    T = truth.landmarks_B
    scene, mesh, V = _true_mesh_scene(truth)
    rows2, rows3 = [], []
    errs: dict[str, np.ndarray] = {}
    for mode, flip in MODES.items():
        # 2D residuals and the detector floor, with the true poses
        R, P, C = [], [], []
        for fr in cap.frames[::step]:
            uv = facemesh.detect_landmarks_px(cap.load_color(fr), flip_average=flip)
            if uv is None:
                continue
            X = X_true[fr.index]
            R.append(uv - project(cap.camera, transform_points(invert(X), T)))
            p, c = _cast(scene, X, cap.camera, uv)
            P.append(p)
            C.append(c)
        R, P, C = np.stack(R), np.stack(P), np.stack(C)
        Ri = R[:, inner].reshape(-1, 2)
        dist = np.linalg.norm(Ri, axis=1)
        rows2.append(
            f"  {name:16s} {mode:10s} {np.median(Ri[:, 0]):+6.2f} {np.median(Ri[:, 1]):+6.2f} "
            f"{np.median(dist):6.2f} {np.percentile(dist, 95):6.2f} {len(R):5d}"
        )
        best = np.argmax(C, axis=0)
        p_best = P[best, np.arange(468)]
        good = C >= 0.85
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # landmarks no view faces
            p_med = np.nanmedian(np.where(good[..., None], P, np.nan), axis=0)
        # the pipeline, and its error without the model's rigid placement error
        recon = reconstruct(cap, ReconConfig(landmarks=LandmarkConfig(face_flip_average=flip)))
        ev = evaluate(recon, truth)
        tgt = mesh.sample_points_uniformly(200_000)
        tgt.points = o3d.utility.Vector3dVector(
            transform_points(truth.X_BH, np.asarray(tgt.points))
        )
        tgt.estimate_normals()
        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(recon.points_B))
        icp = o3d.pipelines.registration.registration_icp(
            src,
            tgt,
            0.004,
            np.eye(4),
            o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        )
        X_fix = np.asarray(icp.transformation)
        e_fix = np.linalg.norm(transform_points(X_fix, recon.landmarks_B) - T, axis=1)
        errs[mode] = ev["landmark_errors"]
        rows3.append(
            f"  {name:16s} {mode:10s} {_mm(ev['landmark_errors'])} | {_mm(e_fix)} | "
            f"{_mm(np.linalg.norm(p_best - T, axis=1))} | {_mm(np.linalg.norm(p_med - T, axis=1))}"
            f" | {ev['cloud']['rms'] * 1e3:5.2f}"
        )
    # the same landmarks in both modes (one may locate a few more, harder ones)
    both = np.logical_and.reduce([np.isfinite(e) for e in errs.values()])
    rows3.append(
        f"  {name:16s} {'common':10s} " + "  ".join(f"{m} {_mm(e[both])}" for m, e in errs.items())
    )
    return rows2, rows3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one capture, every 4th frame")
    ap.add_argument("--frames", type=int, default=45, help="frames per capture (default 45)")
    ap.add_argument("--step", type=int, default=None, help="use every n-th frame for 2D/floor")
    ap.add_argument("--heldout", action="store_true", help="add a held-out capture (seed 11)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/facewash_bench_perception"))
    args = ap.parse_args(argv)
    step = args.step or (4 if args.quick else 2)
    args.work.mkdir(parents=True, exist_ok=True)
    photo_table()
    rows2, rows3 = [], []
    for name, X_BH, seed in _captures(args.quick, args.heldout):
        print(f"capture {name} ...", flush=True)
        cap = _simulate(args.work, name, X_BH, seed, args.frames)
        r2, r3 = capture_tables(cap, name, step)
        rows2 += r2
        rows3 += r3
    print("\n2. detections - true projections (true camera poses), inner landmarks, px")
    print(
        f"  {'capture':16s} {'mode':10s} {'du':>6s} {'dv':>6s} {'med':>6s} {'p95':>6s} "
        f"{'views':>5s}"
    )
    print("\n".join(rows2))
    print(
        "\n3. 3D landmark error (mm: median p95 n), all 468 where located\n"
        f"  {'capture':16s} {'mode':10s} {'reconstruct':>16s} | {'- placement err':>16s} | "
        f"{'floor best view':>16s} | {'floor median':>16s} | cloud RMS"
    )
    print("\n".join(rows3))
    print(
        "  reconstruct: ReconConfig() in {B}; - placement err: after the rigid fit of the fused "
        "cloud to the true surface;\n  floor: detections on the true mesh from the true poses "
        "(best-facing view / median of views with cos >= 0.85);\n  common: reconstruct errors "
        "of both modes on the landmarks both located."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
