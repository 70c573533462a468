"""The planner's fast clearance check against Drake's all-pairs query, on real planner rows.

A synthetic reconstruction (canonical face at the default head pose) is planned for one region;
every ``check_path`` call the planner makes (lazy rung checks: unrelated rows; trajectory
checks: consecutive samples) is recorded, and the fast check (numpy bounds + Drake pair queries)
must equal :meth:`CloudClearanceChecker.check_path_drake` exactly. Rows are also probed with
cut-offs just above and below their own clearance, and far apart in joint space.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from clearance_reference import candidate_pairs_reference

from facewash.models.cell_config import head_pose
from facewash.planning.clearance.checker import ClearanceQueryError, CloudClearanceChecker
from facewash.planning.clearance.lower_bounds import candidate_pairs, geometry_poses
from facewash.planning.config import PlanConfig
from facewash.planning.pipeline import plan_reconstruction
from facewash.robot.rm65 import Q_LOWER, Q_UPPER

sys.path.insert(0, str(Path(__file__).parent))

REGION = "forehead"


@pytest.fixture(scope="module")
def recon():
    from planning_synthetic import synthetic_recon

    return synthetic_recon(head_pose(0.52, 0.0, 0.37), 8000, seed=2)


@pytest.fixture(scope="module")
def checker(recon):
    cfg = PlanConfig()
    return CloudClearanceChecker(recon.points_B, cfg.tool, voxel=cfg.collision.head_voxel)


@pytest.fixture(scope="module")
def planner_calls(recon, checker):
    """(Q, max_distance) of every check_path call while planning REGION, and the plan."""
    from facewash.regions.pipeline import segment

    calls = []
    fast = checker.check_path

    def recording(Q, max_distance=None, fail_below=None):
        calls.append((np.array(Q, dtype=float), max_distance))
        return fast(Q, max_distance, fail_below)

    checker.check_path = recording
    try:
        res = plan_reconstruction(
            recon, segment(recon), PlanConfig(), "ours", [REGION], checker=checker, workers=1
        )
    finally:
        del checker.check_path
    return calls, res.regions[REGION]


def test_planner_rows_equal_the_all_pairs_query(checker, planner_calls):
    calls, rp = planner_calls
    assert rp.samples > 100 and len(calls) > 20
    rows = finite = 0
    for Q, md in calls:
        fast = checker.check_path(Q, md)
        ref = checker.check_path_drake(Q, md)
        np.testing.assert_array_equal(fast, ref)
        rows += len(Q)
        finite += int(np.sum(np.isfinite(ref)))
    assert finite > 10, "no planner row came within the cut-off: the test would prove nothing"
    # The executed trajectory at the verification cut-off (default max_distance) too.
    np.testing.assert_array_equal(checker.check_path(rp.Q), checker.check_path_drake(rp.Q))


def test_cut_off_just_above_and_below_each_rows_clearance(checker, planner_calls):
    """A row whose clearance d is below the cut-off reports exactly d; with the cut-off a hair
    below d it must not report anything below the cut-off."""
    _, rp = planner_calls
    Q = rp.Q[:: max(1, len(rp.Q) // 150)]
    d = checker.check_path_drake(Q, 0.1)
    near = np.flatnonzero(np.isfinite(d))
    assert len(near) > 20
    for i in near:
        q = Q[i : i + 1]
        for eps in (1e-3, 1e-5):
            assert checker.check_path(q, d[i] + eps)[0] == d[i]
            assert checker.check_path(q, d[i] - eps)[0] >= d[i] - eps
        assert checker.check_path(q, d[i] - 1e-5)[0] == checker.check_path_drake(q, d[i] - 1e-5)[0]


def test_rows_far_apart_in_joint_space(checker, planner_calls):
    """Shuffled trajectory rows, rows mixed with random joint vectors (some colliding with the
    head) and a pose far from the face: all cut-offs (negative ones too) agree with the all-pairs
    query."""
    _, rp = planner_calls
    rng = np.random.default_rng(7)
    Q = rp.Q[rng.permutation(len(rp.Q))[:120]]
    R = rng.uniform(Q_LOWER, Q_UPPER, size=(60, 6))
    P = rp.Q[rng.integers(0, len(rp.Q), 60)] + rng.normal(0.0, 0.3, size=(60, 6))
    M = np.vstack([Q, R, P, np.zeros((1, 6))])
    for md in (-0.005, 0.0, 0.005, 0.012, 0.05, 0.15):
        ref = checker.check_path_drake(M, md)
        np.testing.assert_array_equal(checker.check_path(M, md), ref)
    assert np.any(ref < 0.0), "expected some colliding rows among the perturbed ones"


def test_bounds_never_exceed_a_drake_pair_distance(checker, planner_calls):
    """Every (geometry, piece) pair left out of the candidates is farther than the cut-off, and
    every candidate's bound is below its Drake distance."""
    _, rp = planner_calls
    chain, shapes, pieces = checker._bounds
    Q = rp.Q[:: max(1, len(rp.Q) // 40)]
    md = 0.03
    rows, g, p, lb = candidate_pairs(chain, shapes, pieces, Q, md, checker.bound_tol)
    cand = set(zip(rows.tolist(), g.tolist(), p.tolist(), strict=True))
    lower = dict(zip(zip(rows.tolist(), g.tolist(), p.tolist(), strict=True), lb, strict=True))
    gi = {gid: i for i, gid in enumerate(checker._arm_ids)}
    pi = {gid: i for i, gid in enumerate(checker._sphere_ids)}
    seen = 0
    for r, q in enumerate(Q):
        for pair in checker._pairs(q, md + checker.bound_tol):
            a, b = (pair.id_A, pair.id_B) if pair.id_A in gi else (pair.id_B, pair.id_A)
            key = (r, gi[a], pi[b])
            assert key in cand, f"row {r}: pair within {pair.distance:.4f} m was left out"
            assert lower[key] <= pair.distance + 1e-9
            seen += 1
    assert seen > 10


def test_candidates_are_a_subset_of_the_reference_bounds(checker, planner_calls):
    """The fast candidate search keeps no pair that the straightforward version
    (:func:`candidate_pairs_reference`, the same bounds without the shortcuts) rules out, and
    its bounds are at least the reference's (up to rounding): on every planner call and on
    random joint vectors at wide and negative cut-offs."""
    calls, _ = planner_calls
    chain, shapes, pieces = checker._bounds
    rng = np.random.default_rng(5)
    R = rng.uniform(Q_LOWER, Q_UPPER, size=(300, 6))
    items = [(Q, checker.max_distance if md is None else md) for Q, md in calls]
    items += [(R, 0.15), (R, -0.004), (np.vstack([Q for Q, _ in calls]), 0.03)]
    kept = 0
    for Q, md in items:
        new = candidate_pairs(chain, shapes, pieces, Q, md, checker.bound_tol)
        ref = candidate_pairs_reference(chain, shapes, pieces, Q, md, checker.bound_tol)
        lower = {(r, g, p): b for r, g, p, b in zip(*(a.tolist() for a in ref), strict=True)}
        for r, g, p, b in zip(*(a.tolist() for a in new), strict=True):
            assert (r, g, p) in lower, f"pair {(r, g, p)} at cut-off {md} not in the reference"
            assert b >= lower[(r, g, p)] - 1e-12
        rows = new[0]
        assert np.all(np.diff(rows) >= 0)  # sorted by row, then bound
        same_row = rows[1:] == rows[:-1]
        assert np.all(new[3][1:][same_row] >= new[3][:-1][same_row])
        kept += len(rows)
    assert kept > 100


def test_piece_boxes_and_groups_enclose_their_members(checker):
    """Each piece's oriented box holds its vertices; each cluster's and sub-cluster's box holds
    its members' box corners and its sphere their spheres; the sub-clusters partition their
    cluster's members; the head sphere holds every cluster sphere."""
    _, _, pieces = checker._bounds
    for i, (_, pts) in enumerate(checker.pieces):
        t = (pts - pieces.centres[i]) @ pieces.axes[i]
        assert np.all(np.abs(t) <= pieces.half[i] + 1e-12)
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    corners = pieces.centres[:, None] + np.einsum(
        "pij,cj->pci", pieces.axes * pieces.half[:, None], signs
    )
    levels = (
        (pieces.ptr, pieces.cluster_centres, pieces.cluster_radius, pieces.cluster_box),
        (pieces.sub_ptr, pieces.sub_centres, pieces.sub_radius, pieces.sub_box),
    )
    for ptr, cc, cr, (bc, ba, bh, _) in levels:
        for k in range(len(ptr) - 1):
            mem = pieces.members[ptr[k] : ptr[k + 1]]
            assert len(mem) > 0
            t = (corners[mem].reshape(-1, 3) - bc[k]) @ ba[k]
            assert np.all(np.abs(t) <= bh[k] + 1e-12)
            gap = np.linalg.norm(pieces.centres[mem] - cc[k], axis=1) + pieces.radius[mem]
            assert np.all(gap <= cr[k] + 1e-12)
    for k in range(len(pieces.ptr) - 1):
        subs = range(pieces.cluster_sub_ptr[k], pieces.cluster_sub_ptr[k + 1])
        assert pieces.sub_ptr[subs.start] == pieces.ptr[k]
        assert pieces.sub_ptr[subs.stop] == pieces.ptr[k + 1]
    gap = np.linalg.norm(pieces.cluster_centres - pieces.head_centre, axis=1)
    assert np.all(gap + pieces.cluster_radius <= pieces.head_radius + 1e-12)
    assert sorted(pieces.members.tolist()) == list(range(len(pieces.radius)))


def test_numpy_chain_matches_drake_geometry_poses(checker):
    rng = np.random.default_rng(3)
    chain, shapes, _ = checker._bounds
    Q = rng.uniform(Q_LOWER, Q_UPPER, size=(5, 6))
    X = geometry_poses(chain, shapes, Q)
    for q, Xq in zip(Q, X, strict=True):
        X_WG, _ = checker._drake_poses(q)
        np.testing.assert_allclose(Xq, np.stack(X_WG), atol=1e-12)


def test_nan_rows_and_bad_shapes(checker, planner_calls):
    _, rp = planner_calls
    Q = rp.Q[:5].copy()
    Q[2, 3] = np.nan
    out = checker.check_path(Q, 0.012)
    assert out[2] == -np.inf
    np.testing.assert_array_equal(out, checker.check_path_drake(Q, 0.012))
    with pytest.raises(ClearanceQueryError, match=r"Q: expected joint angles \(N, 6\)"):
        checker.check_path(np.zeros((3, 7)))
    with pytest.raises(ClearanceQueryError, match=r"q: expected joint angles \(6,\)"):
        checker.distances(np.zeros(5))
    assert len(checker.check_path(np.zeros((0, 6)))) == 0


def test_sphere_head_model_agrees_too(recon, planner_calls):
    _, rp = planner_calls
    chk = CloudClearanceChecker(recon.points_B, voxel=0.012, radius=0.009, representation="spheres")
    Q = rp.Q[:: max(1, len(rp.Q) // 100)]
    for md in (0.012, 0.03):
        np.testing.assert_array_equal(chk.check_path(Q, md), chk.check_path_drake(Q, md))
    assert np.any(np.isfinite(chk.check_path(Q, 0.03)))


# ---------------------------------------------------------------------- parallel regions
PARALLEL_REGIONS = ["forehead", "nasal", "left_infraorbital"]


def _same_plans(a, b) -> None:
    assert list(a.regions) == list(b.regions)
    for k in a.regions:
        ra, rb = a.regions[k], b.regions[k]
        assert ra.samples == rb.samples and ra.valid == rb.valid and ra.failures == rb.failures
        assert ra.config == rb.config
        np.testing.assert_array_equal(ra.contact, rb.contact)
        # The in-process planner itself is reproducible only to ~1 ulp across histories
        # (measured: same region planned twice in one process differs by 2.2e-16 rad).
        np.testing.assert_allclose(ra.Q, rb.Q, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(ra.t, rb.t, rtol=1e-12, atol=1e-12)
        for key, v in ra.metrics.items():
            if "time" in key:
                continue
            if isinstance(v, float):
                assert rb.metrics[key] == pytest.approx(v, rel=1e-9, abs=1e-12, nan_ok=True), key
            else:
                assert rb.metrics[key] == v, key


def test_parallel_regions_equal_in_process(recon, checker):
    from facewash.regions.pipeline import segment

    regions = segment(recon)
    cfg = PlanConfig()
    serial = plan_reconstruction(
        recon, regions, cfg, "ours", PARALLEL_REGIONS, checker=checker, workers=1
    )
    par = plan_reconstruction(
        recon, regions, cfg, "ours", PARALLEL_REGIONS, checker=checker, workers=2, progress=True
    )
    assert serial.info["workers"] == 1 and par.info["workers"] == 2
    _same_plans(serial, par)
    assert all(rp.samples > 10 for rp in par.regions.values())


def test_worker_exception_names_the_region(recon):
    """A checker broken after construction fails inside the worker; the error comes back to the
    caller with the region's name, in-process and from a forked worker."""
    from facewash.regions.pipeline import segment

    regions = segment(recon)
    broken = CloudClearanceChecker(recon.points_B, PlanConfig().tool, voxel=0.02)
    del broken._bounds
    for workers in (1, 2):
        with pytest.raises(AttributeError) as info:
            plan_reconstruction(
                recon,
                regions,
                PlanConfig(),
                "ours",
                ["nasal", "forehead"],
                checker=broken,
                workers=workers,
            )
        notes = " ".join(getattr(info.value, "__notes__", []))
        assert "while planning cleaning region" in notes and (
            "'nasal'" in notes or "'forehead'" in notes
        ), notes
        assert ("worker process" in notes) == (workers > 1)


def test_default_workers_follow_the_cpus_and_regions():
    import os

    from facewash.planning.pipeline import default_workers

    cpus = len(os.sched_getaffinity(0))
    assert default_workers(1) == 1
    assert default_workers(9) == min(cpus, 9)
    assert default_workers(0) == 1


def test_planner_system_plans_in_process_by_default(recon):
    """The LeafSystem wrapper plans in-process (workers=1) unless told otherwise; its output
    equals the pipeline's plan."""
    from pydrake.common.value import AbstractValue

    from facewash.regions.pipeline import segment
    from facewash.systems.planner_system import PlannerSystem

    regions = segment(recon)
    system = PlannerSystem(names=["nasal"])
    ctx = system.CreateDefaultContext()
    system.get_input_port(0).FixValue(ctx, AbstractValue.Make(recon))
    system.get_input_port(1).FixValue(ctx, AbstractValue.Make(regions))
    got = system.get_output_port(0).Eval(ctx)
    assert got.info["workers"] == 1
    ref = plan_reconstruction(recon, regions, PlanConfig(), "ours", ["nasal"], workers=1)
    _same_plans(ref, got)


def test_voxel_cells_equal_numpy_unique_rows():
    from facewash.planning.clearance.pieces import unique_cells

    rng = np.random.default_rng(4)
    for P in (rng.normal(size=(5000, 3)) * 0.1, rng.normal(size=(3, 3)), np.zeros((4, 3))):
        key = np.floor(P / 0.012).astype(np.int64)
        cells, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        c2, i2, n2 = unique_cells(key)
        np.testing.assert_array_equal(c2, cells)
        np.testing.assert_array_equal(i2, inv.reshape(-1))
        np.testing.assert_array_equal(n2, counts)


def _blas_threads() -> list[int]:
    from threadpoolctl import threadpool_info

    return [int(i["num_threads"]) for i in threadpool_info()]


def test_workers_run_single_threaded_blas():
    """The region workers' initializer leaves one BLAS/OpenMP thread per worker."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from facewash.planning.pipeline import _single_threaded_worker

    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(1, mp_context=ctx, initializer=_single_threaded_worker) as ex:
        inside = ex.submit(_blas_threads).result()
    assert inside and all(n == 1 for n in inside), inside


def _plan_in_daemon(recon) -> int:
    from facewash.regions.pipeline import segment

    res = plan_reconstruction(recon, segment(recon), PlanConfig(), "ours", ["nasal", "forehead"])
    return res.info["workers"]


def test_a_daemonic_caller_plans_in_process(recon):
    """Inside a multiprocessing.Pool worker (daemonic: may not fork children) the default
    falls back to in-process planning instead of failing."""
    import multiprocessing

    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.apply(_plan_in_daemon, (recon,)) == 1


# ---------------------------------------------------------------------- lazy head pieces
def _lazy_in_child(chk, Q, md, conn) -> None:
    """In a forked child: the lazy checker's values and how many pieces it registered."""
    fast = chk.check_path(Q, md)
    n = chk.n_registered
    conn.send((fast, n, chk.check_path_drake(Q[:20], md), chk.n_registered))
    conn.close()


def test_lazy_registration_equals_an_eagerly_registered_checker(recon, planner_calls):
    """The constructor registers no head piece with Drake; check_path registers only the pieces
    its candidates name, and gives the values of a checker with every piece registered, for
    every planner call; the all-pairs queries (distances, check_path_drake, _sphere_ids)
    register the rest first and agree too."""
    calls, rp = planner_calls
    cfg = PlanConfig()
    lazy = CloudClearanceChecker(recon.points_B, cfg.tool, voxel=cfg.collision.head_voxel)
    eager = CloudClearanceChecker(recon.points_B, cfg.tool, voxel=cfg.collision.head_voxel)
    eager.ensure_all_registered()
    assert lazy.n_registered == 0 and lazy.n_pieces == eager.n_registered > 50
    for Q, md in calls:
        np.testing.assert_array_equal(lazy.check_path(Q, md), eager.check_path(Q, md))
    assert 0 < lazy.n_registered < lazy.n_pieces, "the region should reach part of the head"
    np.testing.assert_array_equal(lazy.check_path(rp.Q), eager.check_path(rp.Q))
    part = lazy.n_registered
    q = rp.Q[len(rp.Q) // 2]
    assert lazy.distances(q) == eager.distances(q)  # an all-pairs query: the whole head
    assert lazy.n_registered == lazy.n_pieces > part
    Q = rp.Q[:: max(1, len(rp.Q) // 30)]
    np.testing.assert_array_equal(lazy.check_path_drake(Q, 0.05), eager.check_path_drake(Q, 0.05))
    assert len(lazy._sphere_ids) == lazy.n_pieces and None not in lazy._sphere_ids


def test_lazy_registration_in_a_forked_worker(recon, planner_calls):
    """A checker forked before any query registers the pieces it needs in the child only; the
    child's values equal an eager checker's, and the parent stays unregistered."""
    import multiprocessing

    _, rp = planner_calls
    cfg = PlanConfig()
    lazy = CloudClearanceChecker(recon.points_B, cfg.tool, voxel=cfg.collision.head_voxel)
    eager = CloudClearanceChecker(recon.points_B, cfg.tool, voxel=cfg.collision.head_voxel)
    md = 0.03
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_lazy_in_child, args=(lazy, rp.Q, md, send))
    child.start()
    fast, n_fast, drake, n_all = recv.recv()
    child.join(60)
    assert child.exitcode == 0
    np.testing.assert_array_equal(fast, eager.check_path(rp.Q, md))
    np.testing.assert_array_equal(drake, eager.check_path_drake(rp.Q[:20], md))
    assert np.any(np.isfinite(fast))
    assert 0 < n_fast < lazy.n_pieces and n_all == lazy.n_pieces
    assert lazy.n_registered == 0  # the child's registrations stay in the child


def test_fail_below_stops_early_and_keeps_passing_rows_exact(checker, planner_calls):
    """With ``fail_below`` a row below it reports a Drake distance below it (at least its
    minimum; at some rows not the minimum: it stopped at the first pair below), and every row
    at or above it gets exactly its all-pairs value."""
    _, rp = planner_calls
    rng = np.random.default_rng(11)
    Q = np.vstack([rp.Q, rp.Q[rng.integers(0, len(rp.Q), 200)] + rng.normal(0, 0.2, (200, 6))])
    md = 0.05
    exact = checker.check_path_drake(Q, md)
    fb = float(np.quantile(exact[np.isfinite(exact)], 0.5))
    got = checker.check_path(Q, md, fail_below=fb)
    passing = exact >= fb
    assert passing.sum() > 20 and (~passing).sum() > 20
    np.testing.assert_array_equal(got[passing], exact[passing])
    assert np.all(got[~passing] < fb) and np.all(got[~passing] >= exact[~passing])
    assert np.any(got[~passing] > exact[~passing]), "no failing row stopped before its minimum"


def test_both_checkers_implement_the_clearance_protocol(recon):
    """The planner's cloud checker and the cell model's checker share one interface."""
    from facewash.models.cell_config import CellConfig
    from facewash.planning.clearance import ClearanceChecker
    from facewash.robot.collision import CellClearanceChecker
    from facewash.robot.kinematics import ik_tool
    from facewash.robot.transforms import make_pose

    cell = CellClearanceChecker(CellConfig(X_BH=head_pose(0.52, 0.0, 0.37)))
    # the brush just in front of the forehead, looking at it: the housing within the cut-off
    R = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
    X_BT = make_pose(R, [0.40, 0.0, 0.45])
    q = ik_tool(X_BT, PlanConfig().tool.X_ET())[0].q
    cloud = CloudClearanceChecker(recon.points_B, PlanConfig().tool, max_distance=0.1)
    for chk in (cloud, cell):
        assert isinstance(chk, ClearanceChecker)
        d, role = chk.min_clearance(q)
        assert role in chk.distances(q) and d == min(chk.distances(q).values())
        assert np.isfinite(d) and chk.check_path(q[None])[0] == pytest.approx(d)
