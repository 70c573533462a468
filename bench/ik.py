"""IK benchmark: closed-form RM65-6F IK vs Drake ``InverseKinematics`` on the same targets.

Targets: ``n`` random joint vectors inside 90 % of the limits, mapped to tool poses with the
closed-form FK and the default tool. Each Drake solve starts from the true ``q`` plus Gaussian
noise (``--noise`` rad), which picks the branch; the closed form returns every branch.

Rows (one run, Drake row 1 is the baseline of the speed-up column):

- ``drake``: ``DrakeIk`` (SNOPT/IPOPT, pose-point constraints + costs, no clearance)
- ``drake+polish``: the same plus Gauss-Newton polish on the plant Jacobian
- ``drake theta-constraint``: the textbook formulation (``AddOrientationConstraint`` with
  ``theta_bound`` = 1e-5 rad, quadratic cost to the seed), for reference
- ``drake+clearance``: with the 10 mm link-to-head constraint (default head)
- ``closed-form all``: ``kinematics.ik_tool`` (all branches, all J6 turns)
- ``closed-form nearest``: ``kinematics.ik_closest`` (the branch nearest the seed)

Columns: solves/s, success share, max position (m) and rotation (rad) error of the returned
``q`` against the target (computed with the closed-form FK), and the share of Drake answers
that equal one of the closed-form solutions to 1e-6 / 1e-9 rad (max joint difference).

Run: ``.venv/bin/python bench/ik.py [--n 200] [--noise 0.05]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from facewash.models.cell_config import CellConfig
from facewash.robot import kinematics
from facewash.robot.drake_ik import DrakeIk, rotation_error, solver_name
from facewash.robot.rm65 import Q_LOWER, Q_UPPER


def _errors(q: np.ndarray, X_BT: np.ndarray, X_ET: np.ndarray) -> tuple[float, float]:
    X = kinematics.fk_flange(q) @ X_ET
    return (
        float(np.linalg.norm(X[:3, 3] - X_BT[:3, 3])),
        rotation_error(X[:3, :3].T @ X_BT[:3, :3]),
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="number of targets")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.05, help="seed noise (rad, std)")
    args = ap.parse_args(argv)

    cfg = CellConfig()
    X_ET = cfg.tool.X_ET()
    rng = np.random.default_rng(args.seed)
    Q_true = rng.uniform(0.9 * Q_LOWER, 0.9 * Q_UPPER, size=(args.n, 6))
    targets = [kinematics.fk_flange(q) @ X_ET for q in Q_true]
    seeds = Q_true + rng.normal(0.0, args.noise, Q_true.shape)
    X_TE = np.linalg.inv(X_ET)

    # Closed form, all solutions (reference set for the agreement columns). The closed-form
    # passes are short, so each is timed 3 times and the median is kept (load noise).
    def timed(fn):
        ts, out = [], None
        for _ in range(3):
            t0 = time.perf_counter()
            out = fn()
            ts.append(time.perf_counter() - t0)
        return out, float(np.median(ts))

    all_sols, t_all = timed(lambda: [kinematics.ik_tool(X, X_ET) for X in targets])
    nearest, t_near = timed(
        lambda: [kinematics.ik_closest(X @ X_TE, s) for X, s in zip(targets, seeds, strict=True)]
    )

    rows = []

    def cf_row(name: str, t: float, answers: list[list[np.ndarray]]) -> None:
        errs = [_errors(q, X, X_ET) for a, X in zip(answers, targets, strict=True) for q in a]
        ok = sum(1 for a in answers if a) / args.n
        e = np.array(errs) if errs else np.full((1, 2), np.nan)
        rows.append((name, args.n / t, ok, e[:, 0].max(), e[:, 1].max(), np.nan, np.nan))

    def drake_row(name: str, ik: DrakeIk, idx: np.ndarray) -> None:
        res = []
        t0 = time.perf_counter()
        for i in idx:
            res.append(ik.solve(targets[i], seeds[i]))
        t = time.perf_counter() - t0
        errs, match6, match9, ok = [], 0, 0, 0
        for i, q in zip(idx, res, strict=True):
            if q is None:
                continue
            ok += 1
            errs.append(_errors(q, targets[i], X_ET))
            dq = min((np.abs(s.q - q).max() for s in all_sols[i]), default=np.inf)
            match6 += dq <= 1e-6
            match9 += dq <= 1e-9
        e = np.array(errs) if errs else np.full((1, 2), np.nan)
        k = max(ok, 1)
        rows.append(
            (
                name,
                len(idx) / t,
                ok / len(idx),
                e[:, 0].max(),
                e[:, 1].max(),
                match6 / k,
                match9 / k,
            )
        )

    idx = np.arange(args.n)
    drake_row("drake", DrakeIk(cfg, min_clearance=0.0), idx)
    drake_row("drake+polish", DrakeIk(cfg, min_clearance=0.0, polish=True), idx)
    drake_row(
        "drake theta-constraint",
        DrakeIk(cfg, min_clearance=0.0, orientation="theta", seed_weight=1.0),
        idx,
    )
    drake_row("drake+clearance", DrakeIk(cfg, min_clearance=0.01), idx[: max(1, args.n // 4)])
    cf_row("closed-form all", t_all, [[s.q for s in sols] for sols in all_sols])
    cf_row("closed-form nearest", t_near, [[s.q] if s is not None else [] for s in nearest])

    base = rows[0][1]
    print(
        f"IK benchmark: {args.n} random reachable tool targets, seed noise {args.noise} rad, "
        f"Drake solver {solver_name()}, pydrake InverseKinematics, tol 1e-6 m / 1e-5 rad"
    )
    hdr = (
        f"{'method':<22}{'solves/s':>11}{'x drake':>9}{'success':>9}"
        f"{'max pos err m':>15}{'max rot err rad':>17}{'match 1e-6':>12}{'match 1e-9':>12}"
    )
    print(hdr)
    print("-" * len(hdr))
    for name, rate, ok, ep, er, m6, m9 in rows:
        m6s = "-" if np.isnan(m6) else f"{m6:.1%}"
        m9s = "-" if np.isnan(m9) else f"{m9:.1%}"
        print(
            f"{name:<22}{rate:>11.1f}{rate / base:>9.1f}{ok:>9.1%}"
            f"{ep:>15.2e}{er:>17.2e}{m6s:>12}{m9s:>12}"
        )
    print(
        "match = share of Drake answers equal (max |dq| rad) to one closed-form solution; "
        "drake+clearance runs on the first quarter of the targets (default head; "
        "targets whose every solution hits the head are expected failures)."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
