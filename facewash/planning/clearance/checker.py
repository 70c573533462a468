"""The head as seen by planning: many small convex pieces of the fused cloud, in a Drake cell.

Why not one mesh: Drake answers distance queries against a ``Mesh``/``Convex`` with its convex
hull, and the hull of a face bridges its concavities (nose tip to cheek, the eye sockets), which
reports false housing collisions when brushing next to the nose. Two representations of the
fused cloud in {B}:

* ``"patches"`` (default): the cloud is cut into cubic cells of edge ``voxel`` (m, 12 mm by
  default); each cell's points, plus those within ``overlap`` of the cell (so neighbouring pieces
  overlap and leave no gap), thickened by +-``thickness`` / 2 along the cell's PCA normal,
  become one anchored Drake ``Convex`` (their hull). A piece bulges outward from the surface by
  at most its sag over 12 mm plus ``thickness`` / 2 (sub-millimetre on cheeks and forehead, a
  few mm at the nose tip), so link clearances are lower bounds of the true ones, conservative
  by about that much, and concavities between pieces stay open.
* ``"spheres"``: a ``Sphere`` of ``radius`` at every voxel centroid; with
  ``radius >= voxel / sqrt(2)`` the union covers the sampled surface, clearances are
  conservative by at most ``radius``. Slower to build (one geometry per 5 mm voxel).

Holes in the cloud larger than the piece overlap are not filled (the cloud must cover the face).

The arm, device and camera come from :func:`facewash.models.cell.add_cell`; the cell's own head
geometry (an ellipsoid stand-in, parked far below the base) is filtered out of every query, so
only link/housing/camera-vs-sphere pairs are computed; the brush is excluded (it may touch).

``check_path`` (the planner's hot loop) does not run Drake's all-pairs query per row: numpy
bounds (:mod:`facewash.planning.clearance.lower_bounds`: the arm's FK from the plant's joints,
support functions of the arm primitives and of each piece's bounding box) certify most pairs
farther than the cut-off, and only the remaining (geometry, piece) pairs are asked with
``ComputeSignedDistancePairClosestPoints``, nearest bound first. The values are Drake's, equal
to ``check_path_drake`` (the all-pairs reference); on the planner's rows ~5-9x faster. A
pass/fail query (``fail_below``) also rejects rows that a piece's centre proves too close
(:mod:`facewash.planning.clearance.upper_bounds`), without Drake.

The pieces are registered with Drake lazily: a piece's hull is taken and the piece registered
the first time a pair query needs it (Drake's registration of a ``Convex`` costs ~1-2 ms, and
a plan reaches a third of the head); the all-pairs queries register the rest first. Region
workers forked after the constructor register the pieces near their own regions.
Joint vectors ``q`` in rad, poses 4x4 in {B}.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import (
    Box,
    Capsule,
    CollisionFilterDeclaration,
    Convex,
    Cylinder,
    Ellipsoid,
    GeometryInstance,
    GeometrySet,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.tree import RevoluteJoint
from pydrake.systems.framework import DiagramBuilder

from facewash.models.cell import CLEARANCE_ROLES, add_cell
from facewash.models.cell_config import CellConfig
from facewash.planning.clearance.lower_bounds import (
    ArmShapes,
    HeadPieces,
    JointChain,
    candidate_pairs,
    chain_poses,
    geometry_poses,
)
from facewash.planning.clearance.pieces import (
    hull_vertices,
    patch_pieces,
    voxel_centres,
)
from facewash.planning.clearance.upper_bounds import point_signed_distance
from facewash.robot.rm65 import JOINT_NAMES, LINK_NAMES
from facewash.robot.tool import ToolConfig
from facewash.robot.transforms import invert, make_pose

__all__ = ["ClearanceQueryError", "CloudClearanceChecker"]

_PARKED_HEAD = make_pose(p=[0.0, 0.0, -20.0])  # the cell's stand-in head, out of the way


class ClearanceQueryError(ValueError):
    """A clearance query got a malformed joint vector / matrix (names the argument)."""


def _joint_chain(cell, plant_context) -> JointChain:
    """The arm's revolute chain (joint_1 .. joint_6) from the Drake plant's own joint frames
    (``plant_context``: any context of the plant; the first joint's parent is welded)."""
    plant = cell.plant
    ctx = plant_context
    joints = [plant.GetJointByName(n, cell.arm) for n in JOINT_NAMES]
    for a, b in zip(joints[:-1], joints[1:], strict=True):
        if b.parent_body().index() != a.child_body().index():
            raise RuntimeError(f"{b.name()}: the arm is not a serial chain")
    X_PJ, axis, X_JC = [], [], []
    for j in joints:
        if not isinstance(j, RevoluteJoint):
            raise RuntimeError(f"{j.name()} is not revolute")
        X_PJ.append(j.frame_on_parent().GetFixedPoseInBodyFrame().GetAsMatrix4())
        X_JC.append(invert(j.frame_on_child().GetFixedPoseInBodyFrame().GetAsMatrix4()))
        axis.append(np.asarray(j.revolute_axis(), dtype=float))
    X_WP0 = plant.EvalBodyPoseInWorld(ctx, joints[0].parent_body()).GetAsMatrix4()
    return JointChain(X_WP0, np.stack(X_PJ), np.stack(axis), np.stack(X_JC))


def _shape_dims(shape) -> tuple | None:
    """``(kind, dims...)`` of a Drake primitive for :class:`ArmShapes` (None: not supported)."""
    if isinstance(shape, Cylinder):
        return ("cylinder", shape.radius(), shape.length())
    if isinstance(shape, Capsule):
        return ("capsule", shape.radius(), shape.length())
    if isinstance(shape, Box):
        return ("box", shape.width(), shape.depth(), shape.height())
    if isinstance(shape, Sphere):
        return ("sphere", shape.radius())
    if isinstance(shape, Ellipsoid):
        return ("ellipsoid", shape.a(), shape.b(), shape.c())
    return None


class CloudClearanceChecker:
    """Clearance (m) from links 1-6, the housing and the camera to the head pieces.

    Parameters: ``points_B`` the fused face cloud (N,3) in {B}; ``tool`` the device; ``X_EC``
    the camera mount (4x4, flange frame); ``voxel``/``radius`` the head model (m, see the module
    docstring); ``max_distance`` (m): pairs farther apart are not computed (reported as
    ``inf``); ``fast`` (default True): :meth:`check_path` asks Drake only about the (arm
    geometry, head piece) pairs that ``lower_bounds.candidate_pairs``
    cannot certify farther than the cut-off (same results as :meth:`check_path_drake`, the
    all-pairs query, several times faster); ``bound_tol`` (m) the margin by which a certified
    pair must clear the cut-off.

    The head pieces are registered with Drake lazily: the constructor builds them and their
    numpy bounds only; :meth:`check_path` registers (once) the pieces its candidate pairs name,
    and the all-pairs queries (:meth:`check_path_drake`, :meth:`distances`,
    :meth:`min_clearance`) call :meth:`ensure_all_registered` first. A process forked after the
    constructor (the planner's region workers) thus registers only the pieces near its own
    regions. :attr:`n_pieces` counts the pieces without registering them.
    """

    def __init__(
        self,
        points_B: np.ndarray,
        tool: ToolConfig | None = None,
        X_EC: np.ndarray | None = None,
        voxel: float = 0.012,
        radius: float = 0.005,
        max_distance: float = 0.02,
        representation: str = "patches",
        overlap: float = 0.002,
        thickness: float = 0.001,
        fast: bool = True,
        bound_tol: float = 1e-4,
    ) -> None:
        cfg = CellConfig(X_BH=_PARKED_HEAD, head_ellipsoid=(0.01, 0.01, 0.01))
        if tool is not None:
            cfg.tool = tool
        if X_EC is not None:
            from facewash.robot.tool import CameraMount

            cfg.camera = CameraMount(X_EC=np.asarray(X_EC, dtype=float))
        if representation not in ("patches", "spheres"):
            raise ValueError(f"representation={representation!r}: 'patches' or 'spheres'")
        self.representation = representation
        self.centres_B = voxel_centres(points_B, voxel)
        if len(self.centres_B) == 0:
            raise ValueError("CloudClearanceChecker: the face cloud has no finite points")
        self.radius = float(radius)
        self.max_distance = float(max_distance)
        self.fast = bool(fast)
        self.bound_tol = float(bound_tol)
        builder = DiagramBuilder()
        cell = add_cell(builder, cfg)
        sg = cell.scene_graph
        src = sg.RegisterSource("head_spheres")
        # The pieces live in this checker's context only (registered after
        # CreateDefaultContext): the model copy of hundreds of convex pieces made the context
        # creation cost ~0.25 s; the geometry and the queries are the same. A context made
        # anew from ``self.diagram`` holds the cell only; ``sg.model_inspector()`` does not
        # know the pieces (the query object's inspector does).
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.sg_context = sg.GetMyMutableContextFromRoot(self.context)
        self._src = src
        self.cell = cell
        self.plant_context = cell.plant.GetMyMutableContextFromRoot(self.context)
        if representation == "spheres":
            self._piece_centres = list(self.centres_B)
            piece_vertices = [c[None, :] for c in self.centres_B]
            inflate = np.full(len(self.centres_B), self.radius)
        else:
            self.pieces = patch_pieces(points_B, voxel, overlap, thickness)
            self._piece_centres = [c for c, _ in self.pieces]
            piece_vertices = [pts for _, pts in self.pieces]
            inflate = np.zeros(len(self.pieces))
        if not self._piece_centres:
            raise ValueError("CloudClearanceChecker: the face cloud gave no head pieces")
        keep = [g for g, r in cell.roles.items() if r in CLEARANCE_ROLES and r != "base_link"]
        self._role_of = dict(cell.roles)
        self._not_kept = GeometrySet([g for g in cell.roles if g not in set(keep)])
        everything = GeometrySet(list(cell.roles.keys()))
        sg.collision_filter_manager(self.sg_context).Apply(
            CollisionFilterDeclaration().ExcludeWithin(everything)
        )
        self._arm_ids = keep
        # The pieces are registered lazily (see :meth:`register_pieces`): Drake's
        # RegisterGeometry of a Convex costs ~1.3 ms a piece, and a region's queries only
        # reach a fraction of the head. GeometryId per piece index (None: not yet registered).
        self._piece_ids: list = [None] * len(self._piece_centres)
        self._registered = np.zeros(len(self._piece_centres), dtype=bool)
        self._sphere_set: set = set()
        self._unfiltered: list = []  # registered, collision filter not applied yet
        self._bounds = self._make_bounds(piece_vertices, inflate)
        # A point of each piece (its points' mean, inside their hull; a sphere's centre).
        self._centre_array = np.asarray(self._piece_centres, dtype=float).reshape(-1, 3)

    # ------------------------------------------------------------------ lazy head pieces
    @property
    def n_pieces(self) -> int:
        """Number of head pieces (convex patches or spheres) in the model; does not register
        them with Drake."""
        return len(self._piece_centres)

    @property
    def n_registered(self) -> int:
        """Number of head pieces registered with Drake so far (see :meth:`register_pieces`)."""
        return int(np.count_nonzero(self._registered))

    def register_pieces(self, idx: np.ndarray) -> None:
        """Register the head pieces ``idx`` (piece indices, any order, repeats allowed) that
        are not registered yet with Drake, anchored in {B} in this checker's context, and
        exclude them from the non-clearance geometries (brush, base, the parked stand-in
        head) as the eager build did. Pieces are registered once; the GeometryIds are kept
        per piece index."""
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        new = np.unique(idx[~self._registered[idx]]) if len(idx) else idx
        for i in new.tolist():
            self._register_one(i)
        self._apply_pending_filters()

    def _register_one(self, i: int):
        """Register head piece ``i`` with Drake (its collision filter is applied later, by
        :meth:`_apply_pending_filters`); returns its GeometryId."""
        sg = self.cell.scene_graph
        c = self._piece_centres[i]
        if self.representation == "spheres":
            shape, name = Sphere(self.radius), f"head_sphere_{i}"
        else:
            name = f"head_piece_{i}"
            shape = Convex((hull_vertices(self.pieces[i][1]) - c).T.copy(), name)
        g = GeometryInstance(RigidTransform(c), shape, name)
        g.set_proximity_properties(ProximityProperties())
        gid = sg.RegisterGeometry(self.sg_context, self._src, sg.world_frame_id(), g)
        self._piece_ids[i] = gid
        self._registered[i] = True
        self._sphere_set.add(gid)
        self._unfiltered.append(gid)
        return gid

    def _apply_pending_filters(self) -> None:
        """Exclude the pieces registered since the last call from the non-clearance
        geometries (brush, base, the parked stand-in head), as the eager build did (only
        the all-pairs queries depend on it; explicit pair queries do not)."""
        if not self._unfiltered:
            return
        ids, self._unfiltered = self._unfiltered, []
        decl = CollisionFilterDeclaration().ExcludeBetween(GeometrySet(ids), self._not_kept)
        self.cell.scene_graph.collision_filter_manager(self.sg_context).Apply(decl)

    def ensure_all_registered(self) -> None:
        """Register every pending head piece (the all-pairs queries need the whole head)."""
        if not self._registered.all():
            self.register_pieces(np.flatnonzero(~self._registered))

    @property
    def _sphere_ids(self) -> list:
        """GeometryIds of all head pieces, by piece index (registers the pending ones)."""
        self.ensure_all_registered()
        return self._piece_ids

    # ------------------------------------------------------------------ fast-path set-up
    def _make_bounds(self, piece_vertices, inflate):
        """(chain, arm shapes, head pieces) for :func:`candidate_pairs`, or None if an arm
        geometry is not a supported primitive (then every query is the all-pairs one)."""
        cell = self.cell
        inspector = cell.scene_graph.model_inspector()
        dims = [_shape_dims(inspector.GetShape(g)) for g in self._arm_ids]
        if any(d is None for d in dims):
            return None
        chain = _joint_chain(cell, self.plant_context)
        links = [
            LINK_NAMES.index(r) - 1 if r.startswith("link_") else len(JOINT_NAMES) - 1
            for r in (self._role_of[g] for g in self._arm_ids)
        ]
        # Each geometry in its link's frame, read off Drake at one configuration ...
        q0 = np.array([0.3, -0.4, 0.5, -0.6, 0.7, -0.8])
        X_WG0, X_WL0 = self._drake_poses(q0)
        X_LG = [invert(X_WL0[k]) @ X for k, X in zip(links, X_WG0, strict=True)]
        shapes = ArmShapes.from_shapes(links, X_LG, dims)
        # ... and the numpy chain checked against Drake at others.
        for q in (np.zeros(6), np.array([-1.1, 0.9, -1.3, 2.0, -0.4, 2.9])):
            X_WG, _ = self._drake_poses(q)
            err = np.abs(geometry_poses(chain, shapes, q[None])[0] - np.stack(X_WG)).max()
            if err > 1e-9:
                raise RuntimeError(f"clearance bounds: numpy FK differs from Drake by {err:.2e}")
        pieces = HeadPieces.build(piece_vertices, inflate)
        return chain, shapes, pieces

    def _drake_poses(self, q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """World poses of the arm geometries and of link_1..link_6 at ``q`` (rad), from Drake."""
        self.cell.set_q(self.plant_context, q)
        qo = self.cell.scene_graph.get_query_output_port().Eval(self.sg_context)
        X_WG = [qo.GetPoseInWorld(g).GetAsMatrix4() for g in self._arm_ids]
        plant = self.cell.plant
        X_WL = [
            plant.EvalBodyPoseInWorld(
                self.plant_context, plant.GetBodyByName(n, self.cell.arm)
            ).GetAsMatrix4()
            for n in LINK_NAMES[1:]
        ]
        return X_WG, X_WL

    # ------------------------------------------------------------------ queries
    @staticmethod
    def _check_q(q: np.ndarray, name: str, ndim: int) -> np.ndarray:
        a = np.asarray(q, dtype=float)
        if a.ndim != ndim or a.shape[-1] != len(JOINT_NAMES):
            want = "(6,)" if ndim == 1 else "(N, 6)"
            raise ClearanceQueryError(f"{name}: expected joint angles {want} rad, got {a.shape}")
        return a

    def _pairs(self, q: np.ndarray, max_distance: float | None = None):
        self.ensure_all_registered()
        self.cell.set_q(self.plant_context, q)
        qo = self.cell.scene_graph.get_query_output_port().Eval(self.sg_context)
        md = self.max_distance if max_distance is None else max_distance
        return qo.ComputeSignedDistancePairwiseClosestPoints(md)

    def distances(self, q: np.ndarray) -> dict[str, float]:
        """Signed distance (m) per role (link_1..link_6, housing, camera) to the head pieces at
        ``q`` (rad); ``inf`` beyond ``max_distance`` (Drake's all-pairs query)."""
        q = self._check_q(q, "q", 1)
        out = {r: np.inf for r in CLEARANCE_ROLES if r != "base_link"}
        for p in self._pairs(q):
            g = p.id_B if p.id_A in self._sphere_set else p.id_A
            r = self._role_of.get(g)
            if r in out and p.distance < out[r]:
                out[r] = float(p.distance)
        return out

    def min_clearance(self, q: np.ndarray) -> tuple[float, str]:
        """Smallest clearance (m) at ``q`` and the role that has it (``(inf, "")`` if none)."""
        d = self.distances(q)
        role = min(d, key=d.get)
        return (float(d[role]), role) if np.isfinite(d[role]) else (float("inf"), "")

    def check_path_drake(self, Q: np.ndarray, max_distance: float | None = None) -> np.ndarray:
        """:meth:`check_path` by Drake's all-pairs query on every row (the reference; slow)."""
        Q = self._check_q(Q, "Q", 2)
        self.ensure_all_registered()
        out = np.full(len(Q), np.inf)
        for i, q in enumerate(Q):
            if not np.all(np.isfinite(q)):
                out[i] = -np.inf
                continue
            for p in self._pairs(q, max_distance):
                if p.distance < out[i]:
                    out[i] = p.distance
        return out

    def check_path(
        self,
        Q: np.ndarray,
        max_distance: float | None = None,
        fail_below: float | None = None,
    ) -> np.ndarray:
        """Minimum clearance (m) at each row of ``Q`` (N,6) rad: Drake's signed distance over
        the (link_1..link_6, housing, camera) x head-piece pairs where it is <= ``max_distance``
        (m, default the checker's), ``inf`` beyond; rows with NaN give ``-inf``. A small
        ``max_distance`` (just above the clearance bound) makes a pass/fail check cheaper.

        ``fail_below`` (m, optional) makes it a pass/fail check: a row that a head piece's
        centre proves closer than it (a rigorous upper bound of the signed distance,
        :mod:`facewash.planning.clearance.upper_bounds`) fails without a Drake query and reports
        that bound; otherwise a row stops at the first Drake pair distance below it and
        reports that distance (either way below ``fail_below``, not necessarily the row's
        minimum); rows at or above ``fail_below`` get their exact values as without it.

        Equal to :meth:`check_path_drake`: only the pairs that the bounds of
        :mod:`facewash.planning.clearance.lower_bounds` cannot place beyond ``max_distance +
        bound_tol`` are asked (``ComputeSignedDistancePairClosestPoints``), nearest bound
        first, stopping once the next bound exceeds the smallest distance found. A head piece
        is registered with Drake the first time a pair query needs it."""
        Q = self._check_q(Q, "Q", 2)
        md = self.max_distance if max_distance is None else float(max_distance)
        if not self.fast or self._bounds is None:
            return self.check_path_drake(Q, md)
        stop = -np.inf if fail_below is None else float(fail_below)
        out = np.full(len(Q), np.inf)
        finite = np.all(np.isfinite(Q), axis=1)
        out[~finite] = -np.inf
        ok = np.flatnonzero(finite)
        chain, shapes, pieces = self._bounds
        # The pass/fail bound below needs the arm's poses too: computed once, for both.
        X_WL = chain_poses(chain, Q[ok]) if fail_below is not None else None
        rows, g, p, lb = candidate_pairs(chain, shapes, pieces, Q[ok], md, self.bound_tol, X_WL)
        if len(rows) == 0:
            return out
        starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
        if fail_below is not None:
            # Rows that a piece centre proves closer than fail_below fail without Drake
            # (facewash.planning.clearance.upper_bounds); they report that upper bound.
            X_WG = geometry_poses(chain, shapes, Q[ok], X_WL)
            ub = point_signed_distance(shapes, g, X_WG[rows, g], self._centre_array[p])
            row_ub = np.minimum.reduceat(ub, starts)
            failed = row_ub < stop - 1e-9
            if np.any(failed):
                out[ok[rows[starts[failed]]]] = row_ub[failed]
                keep = np.repeat(~failed, np.diff(np.r_[starts, len(rows)]))
                rows, g, p, lb = rows[keep], g[keep], p[keep], lb[keep]
                if len(rows) == 0:
                    return out
                starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
        ends = np.r_[starts[1:], len(rows)]
        arm_ids, piece_ids = self._arm_ids, self._piece_ids
        port = self.cell.scene_graph.get_query_output_port()
        g_l, p_l, lb_l = g.tolist(), p.tolist(), (lb - self.bound_tol).tolist()
        for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
            i = ok[rows[s]]
            self.cell.set_q(self.plant_context, Q[i])
            qo = port.Eval(self.sg_context)
            best = np.inf
            for j in range(s, e):
                if lb_l[j] >= best:
                    break
                pid = piece_ids[p_l[j]]
                if pid is None:  # only the pieces actually asked about are registered
                    pid = self._register_one(p_l[j])
                    qo = port.Eval(self.sg_context)
                d = qo.ComputeSignedDistancePairClosestPoints(arm_ids[g_l[j]], pid).distance
                if d < best:
                    best = d
                    if best < stop:
                        break
            if best <= md:
                out[i] = best
        self._apply_pending_filters()
        return out


"""Alias: the checker is not sphere-only (default representation: convex patches)."""
