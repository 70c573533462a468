"""Head-clearance query speed: the filtered checker vs an all-pairs baseline, same samples.

Samples: ``n`` joint vectors that reach tool poses on the default head's face (TCP on the
ellipsoid front within +-3 cm, tool along -z_H), plus ``n`` uniform random joint vectors.

Rows:

- ``baseline all pairs``: ``build_cell(head_only=False)``; every unfiltered pair (arm self
  pairs included), no distance cut-off; the minimum over head-vs-non-brush pairs is taken
  afterwards. The last column says whether the checker's answers equal it.
- ``checker check_path``: ``HeadClearanceChecker.check_path`` (head-only filter, 0.10 m cut-off).
- ``checker in_collision``: ``HeadClearanceChecker.in_collision`` (cut-off at the clearance).
- ``checker self_clearance`` / ``self_in_collision``: the device/wrist-vs-proximal-links
  self check (signed distances / boolean).

Run: ``.venv/bin/python bench/collision.py [--n 500]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from facewash.models.cell import build_cell
from facewash.models.cell_config import CellConfig
from facewash.robot import kinematics
from facewash.robot.collision import HeadClearanceChecker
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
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

    chk = HeadClearanceChecker(cfg)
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
