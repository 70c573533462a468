"""Head-clearance query speed: the filtered checker vs an all-pairs baseline, same samples.

Samples: ``n`` joint vectors that reach tool poses on the default head's face (TCP on the
ellipsoid front within +-3 cm, tool along -z_H), plus ``n`` uniform random joint vectors.

Rows:

- ``baseline all pairs``: ``build_cell(head_only=False)``; every unfiltered pair (arm self
  pairs included), no distance cut-off; the minimum over head-vs-non-brush pairs is taken
  afterwards. The last column says whether the checker's answers equal it.
- ``checker check_path``: ``CellClearanceChecker.check_path`` (head-only filter, 0.10 m cut-off).
- ``checker in_collision``: ``CellClearanceChecker.in_collision`` (cut-off at the clearance).
- ``checker self_clearance`` / ``self_in_collision``: the device/wrist-vs-proximal-links
  self check (signed distances / boolean).

Second table (``--planner``, on by default): the planner's head model
(:class:`facewash.planning.clearance.CloudClearanceChecker`, convex pieces of a fused cloud) on
real planner rows. A capture is simulated (or ``--capture`` used), reconstructed, segmented and
two regions planned while every ``check_path`` call is recorded (rung checks: unrelated rows;
trajectory checks: consecutive samples); then the calls are replayed with the fast
``check_path`` (numpy bounds + Drake pair queries) and with ``check_path_drake`` (Drake's
all-pairs query per row, the baseline), in the same run, plus the executed samples at the
verification cut-off and at 50 mm. The last column says whether every value is identical.
Third table: the candidate search alone (``lower_bounds.candidate_pairs``
vs its straightforward reference) on the recorded calls and on their rows in single large calls.

Run: ``.venv/bin/python bench/collision.py [--n 500] [--capture DIR | --no-planner]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from facewash.models.cell import build_cell
from facewash.models.cell_config import CellConfig
from facewash.robot import kinematics
from facewash.robot.collision import CellClearanceChecker
from facewash.robot.rm65 import Q_LOWER, Q_UPPER
from facewash.robot.transforms import make_pose


def _face_samples(cfg: CellConfig, n: int, rng: np.random.Generator) -> np.ndarray:
    X_BH = cfg.X_BH
    c = cfg.head_ellipsoid[2]
    R = X_BH[:3, :3] @ np.diag([-1.0, 1.0, -1.0])  # z_T = -z_H (into the face)
    out = []
    while len(out) < n:
        dx, dy = rng.uniform(-0.03, 0.03, 2)
        p = X_BH[:3, :3] @ np.array([dx, dy, c]) + X_BH[:3, 3]
        sol = kinematics.ik_tool(make_pose(R, p), cfg.tool.X_ET())
        if sol:
            out.append(sol[0].q)
    return np.array(out)


def planner_rows(capture: Path | None, regions: list[str], frames: int) -> None:
    """Fast vs all-pairs ``check_path`` of the planner's head model on recorded planner rows."""
    from facewash.io.capture import load_capture
    from facewash.perception.pipeline import reconstruct
    from facewash.planning.clearance import CloudClearanceChecker
    from facewash.planning.config import PlanConfig
    from facewash.planning.pipeline import plan_reconstruction
    from facewash.regions.pipeline import segment

    if capture is None:
        from facewash.sim.simulate import SimConfig, simulate_capture

        tmp = Path(tempfile.mkdtemp(prefix="facewash_bench_collision_"))
        capture = simulate_capture(tmp / "cap", SimConfig(seed=0, n_frames=frames), progress=False)
    cap = load_capture(capture)
    recon = reconstruct(cap)
    fr = segment(recon)
    X_EC = recon.hand_eye(cap.X_EC)
    cfg = PlanConfig()
    t0 = time.perf_counter()
    chk = CloudClearanceChecker(recon.points_B, cfg.tool, X_EC, voxel=cfg.collision.head_voxel)
    t_build = time.perf_counter() - t0
    calls: list[tuple[str, np.ndarray, float | None]] = []
    fast = chk.check_path

    def recording(Q, max_distance=None, fail_below=None):
        import traceback

        caller = traceback.extract_stack(limit=2)[0]
        calls.append((Path(caller.filename).stem, np.array(Q, dtype=float), max_distance))
        return fast(Q, max_distance, fail_below)

    chk.check_path = recording
    res = plan_reconstruction(recon, fr, cfg, "ours", regions, cap, X_EC, checker=chk, workers=1)
    del chk.check_path
    Q_exec = np.vstack([rp.Q for rp in res.regions.values() if rp.samples])
    groups: dict[str, list[tuple[np.ndarray, float | None]]] = {}
    for who, Q, md in calls:
        groups.setdefault(f"{who} ({(md or chk.max_distance) * 1e3:.0f} mm)", []).append((Q, md))
    groups[f"executed ({chk.max_distance * 1e3:.0f} mm)"] = [(Q_exec, None)]
    groups["executed (50 mm)"] = [(Q_exec, 0.05)]
    print(
        f"\nPlanner head model: {chk.n_pieces} convex pieces (built in {t_build:.1f} s), "
        f"{len(calls)} recorded check_path calls planning {', '.join(regions)}"
    )
    hdr = (
        f"{'rows (cut-off)':<34}{'calls':>6}{'rows':>7}{'near':>6}"
        f"{'all-pairs us/row':>18}{'fast us/row':>13}{'speed-up':>10}  same"
    )
    print(hdr)
    print("-" * len(hdr))
    tot_b = tot_f = 0.0
    for name, items in groups.items():
        n = sum(len(Q) for Q, _ in items)
        t0 = time.perf_counter()
        ref = [chk.check_path_drake(Q, md) for Q, md in items]
        t_b = time.perf_counter() - t0
        t0 = time.perf_counter()
        got = [chk.check_path(Q, md) for Q, md in items]
        t_f = time.perf_counter() - t0
        same = all(np.array_equal(a, b) for a, b in zip(got, ref, strict=True))
        near = sum(int(np.sum(np.isfinite(r))) for r in ref)
        if not name.startswith("executed"):
            tot_b, tot_f = tot_b + t_b, tot_f + t_f
        print(
            f"{name:<34}{len(items):>6}{n:>7}{near:>6}{1e6 * t_b / n:>18.1f}{1e6 * t_f / n:>13.1f}"
            f"{t_b / t_f:>10.1f}  {'yes' if same else 'NO'}"
        )
    print(f"all planner calls: all-pairs {tot_b:.2f} s, fast {tot_f:.2f} s ({tot_b / tot_f:.1f}x)")
    candidate_search(chk, [(Q, md) for _, Q, md in calls])


def candidate_search(chk, calls: list[tuple[np.ndarray, float | None]], rounds: int = 3) -> None:
    """``candidate_pairs`` vs ``candidate_pairs_reference`` (the straightforward version of the
    same bounds) on the recorded calls and on their rows in one call (the size of the
    planner's batched rung checks), min of ``rounds`` alternating rounds; ``subset``: every
    pair the fast search keeps is a reference candidate."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from clearance_reference import candidate_pairs_reference  # the tests' oracle

    from facewash.planning.clearance.lower_bounds import candidate_pairs

    chain, shapes, pieces = chk._bounds
    items = [(Q, chk.max_distance if md is None else md) for Q, md in calls]
    big = np.vstack([Q for Q, _ in items])
    sets = {
        "recorded calls": items,
        "first 3000 rows, one call (12 mm)": [(big[:3000], 0.012)],
        "all rows, one call (20 mm)": [(big, 0.02)],
    }
    print(f"\nCandidate search ({len(shapes.kind)} arm geometries x {len(pieces.radius)} pieces)")
    hdr = (
        f"{'set':<36}{'calls':>6}{'rows':>7}{'ref ms':>9}{'fast ms':>9}{'speed-up':>9}"
        f"{'ref pairs':>10}{'fast pairs':>11}  subset"
    )
    print(hdr)
    print("-" * len(hdr))
    for name, its in sets.items():
        best = [np.inf, np.inf]
        for _ in range(rounds):
            for j, fn in enumerate((candidate_pairs_reference, candidate_pairs)):
                t0 = time.perf_counter()
                for Q, md in its:
                    fn(chain, shapes, pieces, Q, md, chk.bound_tol)
                best[j] = min(best[j], time.perf_counter() - t0)
        n_ref = n_new = 0
        subset = True
        for Q, md in its:
            a = candidate_pairs_reference(chain, shapes, pieces, Q, md, chk.bound_tol)
            b = candidate_pairs(chain, shapes, pieces, Q, md, chk.bound_tol)
            n_ref, n_new = n_ref + len(a[0]), n_new + len(b[0])
            ka = set(zip(*(x.tolist() for x in a[:3]), strict=True))
            subset = subset and set(zip(*(x.tolist() for x in b[:3]), strict=True)) <= ka
        rows = sum(len(Q) for Q, _ in its)
        print(
            f"{name:<36}{len(its):>6}{rows:>7}{1e3 * best[0]:>9.1f}{1e3 * best[1]:>9.1f}"
            f"{best[0] / best[1]:>9.2f}{n_ref:>10}{n_new:>11}  {'yes' if subset else 'NO'}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--capture", type=Path, default=None, help="capture for the planner rows")
    ap.add_argument("--frames", type=int, default=24, help="frames of the simulated capture")
    ap.add_argument("--regions", type=str, default="forehead,left_lateral")
    ap.add_argument("--no-planner", action="store_true", help="skip the planner-rows table")
    args = ap.parse_args(argv)
    cfg = CellConfig()
    rng = np.random.default_rng(args.seed)
    sets = {
        "face": _face_samples(cfg, args.n, rng),
        "random": rng.uniform(Q_LOWER, Q_UPPER, size=(args.n, 6)),
    }

    base = build_cell(cfg, head_only=False)
    heads = set(base.cell.ids("head"))
    brush = set(base.cell.ids("brush"))

    def baseline(Q: np.ndarray) -> np.ndarray:
        out = np.full(len(Q), np.inf)
        for i, q in enumerate(Q):
            base.cell.set_q(base.plant_context, q)
            for p in base.query_object().ComputeSignedDistancePairwiseClosestPoints():
                pair = {p.id_A, p.id_B}
                if len(pair & heads) == 1 and not pair & brush:
                    out[i] = min(out[i], p.distance)
        return out

    chk = CellClearanceChecker(cfg)
    rows = []
    for name, Q in sets.items():
        t0 = time.perf_counter()
        ref = baseline(Q)
        t_base = time.perf_counter() - t0
        t0 = time.perf_counter()
        got = chk.check_path(Q)
        t_chk = time.perf_counter() - t0
        t0 = time.perf_counter()
        hits = np.array([chk.in_collision(q) for q in Q])
        t_col = time.perf_counter() - t0
        t0 = time.perf_counter()
        for q in Q:
            chk.self_clearance(q)
        t_self = time.perf_counter() - t0
        t0 = time.perf_counter()
        for q in Q:
            chk.self_in_collision(q)
        t_selfb = time.perf_counter() - t0
        near = ref < chk.max_distance
        agree = np.allclose(got[near], ref[near], atol=1e-12) and np.all(got[~near] == np.inf)
        same_hits = np.array_equal(hits, ref < chk.clearance)
        rows += [
            (name, "baseline all pairs", t_base, "-"),
            (name, "checker check_path", t_chk, "agrees" if agree else "DIFFERS"),
            (name, "checker in_collision", t_col, "agrees" if same_hits else "DIFFERS"),
            (name, "checker self_clearance", t_self, "-"),
            (name, "checker self_in_collision", t_selfb, "-"),
        ]
    print(f"Head clearance query speed, {args.n} samples per set, default cell (ellipsoid head)")
    hdr = f"{'set':<8}{'query':<28}{'us/sample':>11}{'x baseline':>12}  {'vs baseline':<12}"
    print(hdr)
    print("-" * len(hdr))
    for i, (name, q, t, note) in enumerate(rows):
        tb = rows[i - i % 5][2]
        print(f"{name:<8}{q:<28}{1e6 * t / args.n:>11.1f}{tb / t:>12.1f}  {note:<12}")
    if not args.no_planner:
        planner_rows(args.capture, args.regions.split(","), args.frames)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
