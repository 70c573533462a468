"""Planning benchmark: the published method (baseline) and ours, side by side, per region.

For each head pose a simulated capture is made (or an existing capture is used), reconstructed
and segmented once; then both methods plan all 9 cleaning regions on the same reconstruction.
Printed per pose: one row per region and method (validity, samples, configuration flips, IK
failures, max translation / rotation / joint steps, min clearance, coverage, contact samples
violating a keep-out zone, normal alignment, trajectory duration, planning time), then
totals: planning time per method against the capture's acquisition time (the arm motion of the
capture: first to last frame stamp), with the worker processes used; ours is also planned
in-process (1 worker) as the same-run baseline of the parallel planner, and must give the same
plan; then the peak memory, parent and worker processes (``RUSAGE_CHILDREN``: the largest
finished child), against the 3 GB target, and what the machine itself gives N processes at
that moment (a pure-Python loop in N forked processes vs one: the ceiling of the speed-up).
The same figure is taken for 2 processes just before each pose's parallel plan ("machine x"):
on this shared 2-core machine it ranges from ~1.2 to 2, and the planning time with it.

Against the twin's truth mesh (``truth.json``; the bristle model of :mod:`facewash.contact`,
on every sample of ours, approach and lift-off included): per region the samples where any
bristle touches, the normal force mean / p95 / max (N), the deepest point of the brush face
inside the skin (p95 / max, mm; the share beyond the 4 mm deflection limit), the keep-out
distance of the touching bristles (min, mm; samples closer than the margin), and the
brushed-patch coverage beside the plan's radius coverage; then the issue-13 targets for the
pose (force <= 2.5 N, deepest <= 4 mm, no touching bristle inside the keep-out margin,
patch coverage >= 95% in every valid region) met or not. Then phase 2 of issue 13 measured
but not planned: each planned contact sample moved along its tool z to the force-based press
(``facewash.contact.press``: 1 N target, deepest bristle <= 4 mm) predicted on a mesh of the
fused cloud; per region the statuses (target reached / limit binds / too weak / no skin), the
predicted and the true share of samples in the 0.3-2.5 N band (today and pressed), the true
force max and deepest point after the press, and the tolerance to a 2 mm skin error.

Head poses (x, y, z m of the head centre, yaw and pitch deg, see
``facewash.models.cell_config.head_pose``): four inside the arm's working band (the default, a
nod, turned left and looking up, turned right and nodding) where every region should plan, and
two at its edge (turned 15 deg left 0.52 m out, 10 deg right 0.50 m out) where part of the
turned-away cheek is provably beyond the wrist's reach; their report says which and by how much.

    .venv/bin/python bench/planning.py                      # 6 head poses, 36-frame captures
    .venv/bin/python bench/planning.py --capture CAPTURE    # an existing capture
    .venv/bin/python bench/planning.py --poses 0.52,0,0.37,0,0 --frames 24 --workers 2
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from facewash.io.capture import load_capture
from facewash.planning.config import PlanConfig
from facewash.planning.pipeline import default_workers, plan_reconstruction

MEMORY_TARGET_MB = 3072.0

DEFAULT_POSES = [
    (0.52, 0.0, 0.37, 0.0, 0.0),
    (0.49, 0.0, 0.37, 0.0, 10.0),
    (0.50, 0.02, 0.35, 10.0, -5.0),
    (0.48, -0.03, 0.36, -10.0, 8.0),
    (0.52, 0.03, 0.38, 15.0, 0.0),
    (0.50, -0.03, 0.36, -10.0, 8.0),
]


def _row(name, method, rp) -> list[str]:
    m = rp.metrics
    f = lambda k, s=1.0, fmt="{:.2f}": fmt.format(m[k] * s) if k in m else "-"  # noqa: E731
    return [
        name,
        method,
        "yes" if rp.valid else "NO",
        str(rp.samples),
        str(m.get("configuration_flips", "-")),
        str(m.get("ik_failures", "-")),
        f("max_translation_step", 1e3),
        f("max_rotation_step", 180 / np.pi),
        f("max_joint_step", 180 / np.pi),
        f("min_clearance", 1e3, "{:.1f}"),
        f("coverage", 100, "{:.1f}"),
        str(m.get("keepout_violations", 0)),
        f("normal_alignment_error_mean", 180 / np.pi, "{:.1f}"),
        f("duration", 1, "{:.0f}"),
        f"{rp.planning_time:.1f}",
    ]


HEAD = [
    "region",
    "method",
    "valid",
    "samples",
    "flips",
    "IK fail",
    "dp mm",
    "dR deg",
    "dq deg",
    "clear mm",
    "cover %",
    "keep-out",
    "align deg",
    "dur s",
    "plan s",
]


def _table(rows: list[list[str]], head: list[str] = HEAD) -> str:
    w = [max(len(str(r[i])) for r in [head] + rows) for i in range(len(head))]
    lines = ["  ".join(h.rjust(w[i]) for i, h in enumerate(head))]
    lines += ["  ".join(str(c).rjust(w[i]) for i, c in enumerate(r)) for r in rows]
    return "\n".join(lines)


def _spin(n: int) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i * i
    return time.perf_counter() - t0


def _machine_parallelism(procs: int, n: int = 3_000_000) -> float:
    """Throughput of ``procs`` forked processes running a pure-Python loop at once, relative
    to one process alone (1 = no parallelism available, ``procs`` = ideal)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    one = _spin(n)
    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(procs, mp_context=ctx) as ex:
        many = max(ex.map(_spin, [n] * procs))
    return procs * one / many


class _MachineProbe:
    """:func:`_machine_parallelism` between the measurements: two worker processes forked once,
    at the start (while this process is small, so that their RSS does not enter the memory
    figures later, as a fork of the grown process would), that run the pure-Python loop on
    request: ``procs`` at once against one alone (the better of two tries each)."""

    def __init__(self, procs: int = 2) -> None:
        import multiprocessing

        self.procs = procs
        self.pool = multiprocessing.get_context("fork").Pool(procs)

    def __call__(self, n: int = 2_000_000) -> float:
        one = min(self.pool.apply(_spin, (n,)) for _ in range(2))
        many = min(max(self.pool.map(_spin, [n] * self.procs, chunksize=1)) for _ in range(2))
        return self.procs * one / many

    def close(self) -> None:
        self.pool.close()
        self.pool.join()


CONTACT_HEAD = ["region", "valid", "touching", "F mean", "F p95", "F max", "deep p95 mm"]
CONTACT_HEAD += ["deep max mm", "> 4 mm", "keep-out min mm", "inside margin (contact/other)"]
CONTACT_HEAD += ["patch cover"]
CONTACT_HEAD += ["radius cover"]


def _inside(rc, contact: np.ndarray, margin: float) -> str:
    """Touching samples closer than the margin to a keep-out: planned contact / the others."""
    bad = rc.touching & (rc.keepout_distance < margin)
    return f"{int(np.sum(bad & contact))}/{int(np.sum(bad & ~contact))}"


def _truth_contact(cap_dir: Path, recon, fr, res, cfg: PlanConfig) -> dict | None:
    """The bristle model on every sample of ``res`` (ours) against the capture's truth mesh;
    None without ``truth.json``."""
    from facewash.contact.evaluate import evaluate_region
    from facewash.contact.skin import skin_from_truth
    from facewash.planning.waypoints import cleanable_mask

    if not (cap_dir / "truth.json").is_file():
        return None
    t0 = time.perf_counter()
    skin = skin_from_truth(cap_dir)
    keepouts = [np.asarray(v, dtype=float) for v in fr.keepout.values()]
    margin = cfg.waypoints.keepout_margin
    tool = cfg.tool
    cloud = np.asarray(recon.points_B, dtype=float)
    rows, out, n = [], {}, 0
    for name, rp in res.regions.items():
        if rp.samples == 0:
            continue
        pts = cloud[fr.cleaning[name].point_indices]
        clean = cleanable_mask(pts, keepouts, cloud, tool.brush_radius, margin)
        rc = evaluate_region(name, rp.X_BT, skin, tool, pts, clean, keepouts, margin)
        out[name] = (rc, rp.valid, rp.contact)
        n += rp.samples
        m = rc.metrics
        g = lambda k, s=1.0, f="{:.2f}", m=m: f.format(m[k] * s) if k in m else "-"  # noqa: E731
        rows.append(
            [name, "yes" if rp.valid else "NO", f"{m['touching_samples']}/{m['samples']}"]
            + [g("force_mean"), g("force_p95"), g("force_max")]
            + [g("deepest_p95", 1e3, "{:.1f}"), g("deepest_max", 1e3, "{:.1f}")]
            + [g("deeper_than_limit", 100, "{:.0f}%"), g("keepout_min", 1e3, "{:.1f}")]
            + [_inside(rc, rp.contact, margin), f"{100 * rc.patch_coverage:.1f}%"]
            + [f"{100 * rp.metrics.get('coverage', float('nan')):.1f}%"]
        )
    dt = time.perf_counter() - t0
    press = _press_whatif(recon, res, skin, tool)
    return {"rows": rows, "regions": out, "time": dt, "samples": n, "tool": tool, "press": press}


PRESS_HEAD = ["region", "contact", "ok/lim/weak/none", "pred in band", "truth in band now"]
PRESS_HEAD += ["truth in band pressed", "truth F max", "truth deep max mm", "truth > 4 mm"]
PRESS_HEAD += ["skin 2 mm far: < min", "2 mm near: > max", "move p5..p95 mm"]


def _press_whatif(recon, res, truth_skin, tool) -> list[list[str]]:
    """Phase 2 measured, not planned: every planned contact sample moved along its tool z to
    the force-based press on the fused-cloud skin (facewash.contact.press), then the truth."""
    from facewash.contact.brush import brush_contact
    from facewash.contact.press import apply_press, plan_press
    from facewash.contact.skin import skin_from_cloud

    cloud_skin = skin_from_cloud(recon.points_B, recon.normals_B)
    rows = []
    band = lambda f: np.mean((f >= tool.force_min) & (f <= tool.force_max))  # noqa: E731
    for name, rp in res.regions.items():
        X = rp.X_BT[rp.contact]
        if len(X) == 0:
            continue
        pr = plan_press(X, cloud_skin, tool)
        now = brush_contact(X, truth_skin, tool)
        after = brush_contact(apply_press(X, pr), truth_skin, tool)
        c = pr.counts()
        rows.append(
            [name, str(len(X)), f"{c['ok']}/{c['limited']}/{c['too_weak']}/{c['no_skin']}"]
            + [f"{band(pr.force):.0%}", f"{band(now.force):.0%}", f"{band(after.force):.0%}"]
            + [f"{after.force.max():.2f}", f"{after.max_compression.max() * 1e3:.1f}"]
            + [f"{np.mean(after.max_compression > tool.bristle_max_deflection):.0%}"]
            + [f"{np.mean(pr.force_far < tool.force_min):.0%}"]
            + [f"{np.mean(pr.force_near > tool.force_max):.0%}"]
            + ["{:.1f}..{:.1f}".format(*np.percentile(pr.offset, [5, 95]) * 1e3)]
        )
    return rows


def _targets(tc: dict) -> str:
    """The issue-13 numbers to reach, over every touching sample of the pose."""
    tool = tc["tool"]
    rcs = [v[0] for v in tc["regions"].values()]
    planned = np.concatenate([v[2] for v in tc["regions"].values()])
    t = np.concatenate([rc.touching for rc in rcs])
    dp = np.concatenate([rc.deepest for rc in rcs])[planned]
    f = np.concatenate([rc.force for rc in rcs])[t]
    d = np.concatenate([rc.deepest for rc in rcs])[t]
    k = np.concatenate([rc.keepout_distance for rc in rcs])[t]
    viol = sum(rc.metrics.get("keepout_violations", 0) for rc in rcs)
    low = [n for n, (rc, ok, _) in tc["regions"].items() if ok and rc.patch_coverage < 0.95]
    ok = lambda b: "met" if b else "NOT met"  # noqa: E731
    return (
        f"targets: force <= {tool.force_max:.1f} N: max {f.max():.2f} N, "
        f"{int(np.sum(f > tool.force_max))} samples over ({ok(f.max() <= tool.force_max)}); "
        f"deepest <= {tool.bristle_max_deflection * 1e3:.0f} mm: max {d.max() * 1e3:.1f} mm, "
        f"{np.mean(d > tool.bristle_max_deflection):.0%} over, "
        f"{np.mean(d > 0.005):.0%} > 5 mm ({ok(d.max() <= tool.bristle_max_deflection)}; "
        f"on the planned contact samples alone: max {dp.max() * 1e3:.1f} mm, "
        f"{np.mean(dp > 0.005):.0%} > 5 mm); "
        f"keep-out: {viol} touching samples inside the margin, min {k.min() * 1e3:.1f} mm "
        f"({ok(viol == 0)}); patch coverage >= 95% in every valid region: "
        f"{ok(not low)}{' (' + ', '.join(low) + ' below)' if low else ''} "
        f"[{tc['samples']} samples in {tc['time']:.1f} s]"
    )


def _same_plan(a, b) -> bool:
    """Same regions, samples, validity and joint trajectories (to 1e-12 rad)."""
    if list(a.regions) != list(b.regions):
        return False
    for k, ra in a.regions.items():
        rb = b.regions[k]
        if ra.samples != rb.samples or ra.valid != rb.valid:
            return False
        if ra.samples and not np.allclose(ra.Q, rb.Q, rtol=0.0, atol=1e-12):
            return False
    return True


def bench_capture(
    cap_dir: Path,
    regions: list[str] | None,
    sim_time: float | None,
    workers: int | None,
    probe: _MachineProbe | None = None,
) -> dict:
    from facewash.perception.pipeline import reconstruct
    from facewash.regions.pipeline import segment

    cap = load_capture(cap_dir)
    t0 = time.perf_counter()
    recon = reconstruct(cap)
    t_recon = time.perf_counter() - t0
    t0 = time.perf_counter()
    fr = segment(recon)
    t_reg = time.perf_counter() - t0
    X_EC = recon.hand_eye(cap.X_EC)
    ts = [f.t for f in cap.frames]
    acq = float(max(ts) - min(ts))
    out = {"acquisition_s": acq, "simulate_s": sim_time, "reconstruct_s": t_recon}
    out["regions_s"] = t_reg
    rows = []
    results = {}
    for method in ("paper", "ours"):
        if method == "ours" and probe is not None:
            out["machine_x"] = probe()  # what the machine gives 2 processes just now
        t0 = time.perf_counter()
        res = plan_reconstruction(
            recon, fr, PlanConfig(), method, regions, cap, X_EC, workers=workers
        )
        results[method] = res
        out[f"plan_{method}_s"] = time.perf_counter() - t0
        out[f"valid_{method}"] = sum(rp.valid for rp in res.regions.values())
        out["workers"] = res.info["workers"]
    if out["workers"] > 1:  # same-run baseline: ours in-process
        t0 = time.perf_counter()
        serial = plan_reconstruction(recon, fr, PlanConfig(), "ours", regions, cap, X_EC, workers=1)
        out["plan_ours_1_s"] = time.perf_counter() - t0
        out["same_plan"] = _same_plan(serial, results["ours"])
    else:
        out["plan_ours_1_s"] = out["plan_ours_s"]
        out["same_plan"] = True
    for name in results["ours"].regions:
        for method in ("paper", "ours"):
            rows.append(_row(name, method, results[method].regions[name]))
    out["table"] = _table(rows)
    tc = _truth_contact(Path(cap_dir), recon, fr, results["ours"], PlanConfig())
    if tc is not None:
        out["contact_table"] = _table(tc["rows"], CONTACT_HEAD)
        out["contact_targets"] = _targets(tc)
        out["contact"] = {n: v[0].metrics for n, v in tc["regions"].items()}
        out["press_table"] = _table(tc["press"], PRESS_HEAD)
    out["n_regions"] = len(results["ours"].regions)
    out["failures"] = {
        m: {n: rp.failures for n, rp in results[m].regions.items() if rp.failures} for m in results
    }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--capture", type=Path, default=None, help="use this capture")
    ap.add_argument("--poses", type=str, nargs="*", default=None, help="x,y,z,yaw_deg,pitch_deg")
    ap.add_argument("--frames", type=int, default=36)
    ap.add_argument("--regions", type=str, default=None)
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument(
        "--workers", type=int, default=None, help="planning processes (default: one per CPU)"
    )
    args = ap.parse_args()
    n_workers = default_workers(999) if args.workers is None else args.workers
    probe = _MachineProbe(2) if n_workers > 1 else None
    regions = args.regions.split(",") if args.regions else None
    runs = []
    if args.capture is not None:
        runs.append(
            (
                "capture " + str(args.capture),
                bench_capture(args.capture, regions, None, args.workers, probe),
            )
        )
    else:
        from facewash.models.cell_config import head_pose
        from facewash.sim.simulate import SimConfig, simulate_capture

        poses = (
            [tuple(float(v) for v in p.split(",")) for p in args.poses]
            if args.poses
            else DEFAULT_POSES
        )
        tmp = Path(tempfile.mkdtemp(prefix="facewash_bench_planning_"))
        for i, (x, y, z, yaw, pitch) in enumerate(poses):
            X_BH = head_pose(x, y, z, np.radians(yaw), np.radians(pitch))
            t0 = time.perf_counter()
            cap = simulate_capture(
                tmp / f"cap{i}",
                SimConfig(seed=i, n_frames=args.frames, X_BH=X_BH),
                progress=False,
            )
            t_sim = time.perf_counter() - t0
            label = (
                f"head at ({x:.2f}, {y:.2f}, {z:.2f}) m, yaw {yaw:.0f} deg, pitch {pitch:.0f} deg"
            )
            runs.append((label, bench_capture(cap, regions, t_sim, args.workers, probe)))
    summary = []
    for label, r in runs:
        print(f"\n=== {label}")
        print(r["table"])
        for m in ("paper", "ours"):
            for n, f in r["failures"][m].items():
                print(f"  {m:5s} {n}: {'; '.join(f)}")
        print(
            f"valid regions: paper {r['valid_paper']}/{r['n_regions']}, "
            f"ours {r['valid_ours']}/{r['n_regions']}"
        )
        if "contact_table" in r:
            print("--- ours against the truth mesh (bristle model, every sample)")
            print(r["contact_table"])
            print(r["contact_targets"])
            print(
                "--- phase 2 measured, not planned: the planned contact samples moved along "
                "their tool z to the force press on the fused-cloud skin, then the truth"
            )
            print(r["press_table"])
        summary.append(
            [
                label,
                f"{r['acquisition_s']:.2f}",
                "-" if r["simulate_s"] is None else f"{r['simulate_s']:.1f}",
                f"{r['reconstruct_s']:.1f}",
                str(r["workers"]),
                f"{r['plan_paper_s']:.1f}",
                f"{r['plan_ours_1_s']:.1f}",
                f"{r['plan_ours_s']:.2f}",
                f"{r['plan_ours_s'] / r['acquisition_s']:.2f}",
                "yes" if r["same_plan"] else "NO",
                f"{r['machine_x']:.2f}" if "machine_x" in r else "-",
                f"{r['valid_paper']}/{r['n_regions']}",
                f"{r['valid_ours']}/{r['n_regions']}",
            ]
        )
    head = ["capture", "acq s", "sim s", "recon s", "workers", "plan paper s", "ours 1 proc s"]
    head += ["plan ours s", "ours/acq", "same plan", "machine x", "valid paper", "valid ours"]
    w = [max(len(str(x[i])) for x in [head] + summary) for i in range(len(head))]
    print("\n=== totals (baseline = the published method, same reconstruction)")
    print("  ".join(h.rjust(w[i]) for i, h in enumerate(head)))
    for s in summary:
        print("  ".join(str(c).rjust(w[i]) for i, c in enumerate(s)))
    print(
        "(plan s: wall time with the workers shown; ours 1 proc s: the same plan in-process, "
        "same run; ours/acq: planning time over acquisition time; machine x: the throughput 2 "
        "processes got just before the parallel plan, relative to one (2 = both cores free); "
        f"CPUs: {default_workers(999)})"
    )
    if probe is not None:
        probe.close()  # its workers are waited for here: small, forked at the start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    nw = max((r["workers"] for _, r in runs), default=1)
    total = peak + (nw * child if nw > 1 else 0.0)
    print(
        f"peak memory: this process {peak:.0f} MB, largest child {child:.0f} MB; "
        f"bound with {nw} workers at once: {total:.0f} MB (parent + {nw} x child, shared "
        f"copy-on-write pages counted each time); target < {MEMORY_TARGET_MB:.0f} MB: "
        f"{'met' if total < MEMORY_TARGET_MB else 'NOT met'}"
    )
    if nw > 1:  # after the memory figures: these children would count in RUSAGE_CHILDREN
        print(
            f"machine now: {nw} processes give {_machine_parallelism(nw):.2f}x the throughput "
            "of one (pure-Python loop; the ceiling of the parallel planner's speed-up here)"
        )
    if args.json:
        args.json.write_text(json.dumps({lbl: {k: v for k, v in r.items()} for lbl, r in runs}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
