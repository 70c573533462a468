"""Build time of the planner's head model (``planning.clearance.CloudClearanceChecker``)
against the previous build, same cloud, same run.

Baseline (implemented here): the convex pieces by a per-cell loop (one ``query_ball_point``,
mean, covariance, ``eigh`` and ``ConvexHull`` per cell), registered in the SceneGraph *model*
(``RegisterAnchoredGeometry`` + ``AssignRole``) before ``Build``/``CreateDefaultContext``, so the
context copies them. Current: :func:`facewash.planning.clearance.pieces.patch_pieces` (batched
selection and ``eigh``) and the pieces registered in the checker's context only.

Rows: the pieces alone; the Drake part alone (pieces given); the constructor, eager (the
checker with every piece registered, ``ensure_all_registered()``, as the constructor did before
the lazy registration) vs the lazy constructor (pieces registered by the first query that
reaches them). Both set the same collision filters. ``same``: the pieces are bit-identical
(centres, hull vertex arrays, order) / Drake's all-pairs minimum clearance on 100 random rows (0.3 m
cut-off) of the baseline diagram equals the lazy checker's ``check_path`` (which registers only
the pieces those rows reach), the eager one's, and ``check_path_drake`` after all are registered.
Min (and median) over ``--rounds`` alternating rounds.

Run: ``.venv/bin/python bench/head_model_build.py [--capture DIR] [--frames 12] [--rounds 5]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    CollisionFilterDeclaration,
    Convex,
    GeometryInstance,
    GeometrySet,
    ProximityProperties,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder
from scipy.spatial import ConvexHull, QhullError, cKDTree

from facewash.models.cell import CLEARANCE_ROLES, add_cell
from facewash.models.cell_config import CellConfig
from facewash.planning.clearance import checker as head_model
from facewash.planning.clearance import pieces as head_pieces
from facewash.planning.config import PlanConfig
from facewash.robot.rm65 import Q_LOWER, Q_UPPER
from facewash.robot.tool import CameraMount


def baseline_pieces(P: np.ndarray, voxel: float, overlap: float, thickness: float) -> list:
    """The per-cell loop (the previous ``patch_pieces``)."""
    P = P[np.all(np.isfinite(P), axis=1)]
    cells, _, _ = head_pieces.unique_cells(np.floor(P / voxel).astype(np.int64))
    tree = cKDTree(P)
    out = []
    for cell in cells:
        lo, hi = cell * voxel - overlap, (cell + 1) * voxel + overlap
        Q = P[tree.query_ball_point(0.5 * (lo + hi), 0.5 * np.sqrt(3) * (voxel + 2 * overlap))]
        Q = Q[np.all((Q >= lo) & (Q <= hi), axis=1)]
        if len(Q) < 3:
            continue
        c = Q.mean(axis=0)
        n = np.linalg.eigh(np.cov((Q - c).T) if len(Q) > 3 else np.eye(3))[1][:, 0]
        pts = np.vstack([Q + 0.5 * thickness * n, Q - 0.5 * thickness * n])
        try:
            out.append((c, pts[ConvexHull(pts).vertices]))
        except QhullError:
            continue
    return out


def baseline_drake(pieces: list, cfg: CellConfig):
    """Model-side registration, then Build + CreateDefaultContext; filters as the checker's."""
    builder = DiagramBuilder()
    cell = add_cell(builder, cfg)
    sg = cell.scene_graph
    src = sg.RegisterSource("head_spheres")
    ids = []
    for i, (c, pts) in enumerate(pieces):
        shape = Convex((pts - c).T.copy(), f"head_piece_{i}")
        gid = sg.RegisterAnchoredGeometry(
            src, GeometryInstance(RigidTransform(c), shape, f"head_piece_{i}")
        )
        sg.AssignRole(src, gid, ProximityProperties())
        ids.append(gid)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    sg_context = sg.GetMyMutableContextFromRoot(context)
    keep = {g for g, r in cell.roles.items() if r in CLEARANCE_ROLES and r != "base_link"}
    decl = (
        CollisionFilterDeclaration()
        .ExcludeWithin(GeometrySet(list(cell.roles)))
        .ExcludeBetween(GeometrySet(ids), GeometrySet([g for g in cell.roles if g not in keep]))
    )
    sg.collision_filter_manager(sg_context).Apply(decl)
    return cell, context, sg_context


def current_drake(pieces: list, cfg: CellConfig):
    """The checker's Drake part on given pieces: Build + context, then context-side pieces."""
    builder = DiagramBuilder()
    cell = add_cell(builder, cfg)
    sg = cell.scene_graph
    src = sg.RegisterSource("head_spheres")
    context = builder.Build().CreateDefaultContext()
    sg_context = sg.GetMyMutableContextFromRoot(context)
    for i, (c, pts) in enumerate(pieces):
        v = head_pieces.hull_vertices(pts)  # the checker takes each piece's hull on registration
        g = GeometryInstance(
            RigidTransform(c), Convex((v - c).T.copy(), f"head_piece_{i}"), f"head_piece_{i}"
        )
        g.set_proximity_properties(ProximityProperties())
        sg.RegisterGeometry(sg_context, src, sg.world_frame_id(), g)
    return context


def _timed(fn, *a):
    t = time.perf_counter()
    out = fn(*a)
    return time.perf_counter() - t, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--capture", type=Path, default=None, help="capture dir (default: simulate)")
    ap.add_argument("--frames", type=int, default=12, help="frames of the simulated capture")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    from facewash.io.capture import load_capture
    from facewash.perception.pipeline import reconstruct

    capture = args.capture
    if capture is None:
        from facewash.sim.simulate import SimConfig, simulate_capture

        tmp = Path(tempfile.mkdtemp(prefix="facewash_bench_head_model_"))
        capture = simulate_capture(
            tmp / "cap", SimConfig(seed=0, n_frames=args.frames), progress=False
        )
    cap = load_capture(capture)
    recon = reconstruct(cap)
    P = np.asarray(recon.points_B, dtype=float)
    X_EC = recon.hand_eye(cap.X_EC)
    pcfg = PlanConfig()
    v, ov, th = pcfg.collision.head_voxel, 0.002, 0.001
    cfg = CellConfig(X_BH=head_model._PARKED_HEAD, head_ellipsoid=(0.01, 0.01, 0.01))
    cfg.tool = pcfg.tool
    cfg.camera = CameraMount(X_EC=X_EC)

    names = ("pieces", "Drake registration + context", "constructor (eager -> lazy)")
    rows = {k: ([], []) for k in names}
    for _ in range(args.rounds):
        tb, ref = _timed(baseline_pieces, P, v, ov, th)
        tc, got = _timed(head_pieces.patch_pieces, P, v, ov, th)
        rows["pieces"][0].append(tb)
        rows["pieces"][1].append(tc)
        tb, _ = _timed(baseline_drake, ref, cfg)
        tc, _ = _timed(current_drake, ref, cfg)
        rows["Drake registration + context"][0].append(tb)
        rows["Drake registration + context"][1].append(tc)
        t0 = time.perf_counter()
        eager = head_model.CloudClearanceChecker(P, pcfg.tool, X_EC, v)
        eager.ensure_all_registered()
        tb = time.perf_counter() - t0
        tc, chk = _timed(head_model.CloudClearanceChecker, P, pcfg.tool, X_EC, v)
        rows["constructor (eager -> lazy)"][0].append(tb)
        rows["constructor (eager -> lazy)"][1].append(tc)
    base = baseline_drake(ref, cfg)
    same_pieces = len(ref) == len(got) and all(
        np.array_equal(a[0], b[0]) and np.array_equal(a[1], head_pieces.hull_vertices(b[1]))
        for a, b in zip(ref, got, strict=True)
    )
    rng = np.random.default_rng(0)
    Q = rng.uniform(Q_LOWER, Q_UPPER, (100, 6))
    cell, ctx, sg_ctx = base
    md = 0.3  # m: a wide cut-off so that most rows have pairs to compare
    d_base = np.full(len(Q), np.inf)
    for i, q in enumerate(Q):
        cell.set_q(cell.plant.GetMyMutableContextFromRoot(ctx), q)
        qo = cell.scene_graph.get_query_output_port().Eval(sg_ctx)
        for p in qo.ComputeSignedDistancePairwiseClosestPoints(md):
            d_base[i] = min(d_base[i], p.distance)
    # At the default cut-off the lazy checker registers only the pieces these rows reach.
    same_d = np.array_equal(chk.check_path(Q), eager.check_path(Q))
    n_reached = chk.n_registered
    t0 = time.perf_counter()
    chk.ensure_all_registered()  # e.g. what an all-pairs query does first
    t_rest = time.perf_counter() - t0
    same_d = same_d and np.array_equal(d_base, chk.check_path(Q, md))
    same_d = same_d and np.array_equal(d_base, eager.check_path(Q, md))
    same_d = same_d and np.array_equal(d_base, chk.check_path_drake(Q, md))
    print(
        f"\nHead model build: {len(P)} points, {len(got)} pieces (voxel {v * 1e3:.0f} mm), "
        f"min (median) of {args.rounds} rounds"
    )
    hdr = f"{'stage':<32}{'baseline s':>16}{'current s':>16}{'speed-up':>10}  same"
    print(hdr)
    print("-" * len(hdr))
    for name, (b, c) in rows.items():
        same = same_pieces if name == "pieces" else same_d
        print(
            f"{name:<32}{min(b):>7.3f} ({np.median(b):.3f}){min(c):>7.3f} ({np.median(c):.3f})"
            f"{min(b) / min(c):>10.2f}  {'yes' if same else 'NO'}"
        )
    print(f"({int(np.isfinite(d_base).sum())} of {len(Q)} random rows within {md * 1e3:.0f} mm)")
    print(
        f"lazy: the random rows' check_path at {chk.max_distance * 1e3:.0f} mm registered "
        f"{n_reached} of {chk.n_pieces} pieces; ensure_all_registered() then registered the "
        f"other {chk.n_pieces - n_reached} in {t_rest:.3f} s"
    )
    return 0 if same_pieces and same_d else 1


if __name__ == "__main__":
    raise SystemExit(main())
