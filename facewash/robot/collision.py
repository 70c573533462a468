"""Link-to-head clearance queries on the Drake cell model.

Only the brush may touch the person: :class:`CellClearanceChecker` reports the signed distance
(m) from every moving arm link, the device housing and the camera case to the head, with the
brush excluded; the brush gets its own query (:meth:`CellClearanceChecker.brush_head_distance`)
to check press depth. The scene-graph context carries a collision filter that leaves only the
head-vs-(link/housing/camera) pairs, queries use a ``max_distance`` cut-off and one context is
reused, so a query costs tens of microseconds.

``base_link`` is welded to the world like the head, so Drake never pairs them; it cannot move,
and a head that overlaps the base is a cell-setup error, not a planning one.

Self-collision (:meth:`CellClearanceChecker.self_clearance`, ``self_in_collision``) uses a
second context of the same diagram with its own filter: the device and the wrist against the
proximal links (:data:`SELF_PAIRS`). Speeds: ``bench/collision.py``.

Frames: joint vectors ``q`` (rad, controller convention = URDF), poses 4x4 in the base {B}.
With ``CellConfig.head_mesh`` the head is the mesh's convex hull for these queries (see
``facewash.models.cell``): conservative for link clearance.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

from facewash.models.cell import CLEARANCE_ROLES, build_cell
from facewash.models.cell_config import CellConfig

__all__ = ["CollisionQueryError", "CellClearanceChecker", "MOVING_ROLES", "SELF_PAIRS"]

# The roles whose head distance is reported (base_link is static, see the module docstring).
MOVING_ROLES: tuple[str, ...] = tuple(r for r in CLEARANCE_ROLES if r != "base_link")

# Self-collision pairs checked by ``self_clearance``: the device and the wrist against the
# proximal links. Neighbouring links overlap by construction (the shapes are enclosures that
# share the joint axes) and are not checked; neither is link_2 vs the base (0.5 mm apart at
# the shoulder by construction, kept apart by the joint-2 limit on the real arm).
SELF_PAIRS: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = (
    (("housing", "brush", "camera"), ("base_link", "link_1", "link_2", "link_3")),
    (("link_5", "link_6"), ("base_link", "link_1", "link_2")),
    (("link_4",), ("base_link", "link_1", "link_2")),
    (("link_3",), ("base_link", "link_1")),
)


class CollisionQueryError(ValueError):
    """A joint vector or path given to the checker is malformed (names the argument)."""


def _as_q(q: np.ndarray, name: str = "q") -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise CollisionQueryError(
            f"{name} must be 6 finite joint angles (rad), got shape {q.shape}"
        )
    return q


class CellClearanceChecker:
    """Signed distances from the arm / housing / camera to the head, for joint vectors ``q``.

    Parameters
    ----------
    config:
        The cell (tool, camera mount, head pose ``X_BH`` and head geometry).
    clearance:
        Required link-to-head clearance (m) used by :meth:`in_collision`.
    max_distance:
        Pairs farther apart than this (m) are not computed; their distance is reported as
        ``inf``. Must be larger than ``clearance``.
    """

    def __init__(
        self, config: CellConfig, clearance: float = 0.010, max_distance: float = 0.10
    ) -> None:
        if not np.isfinite(clearance) or clearance < 0.0:
            raise CollisionQueryError(f"clearance={clearance} m must be >= 0")
        if not (max_distance > clearance):
            raise CollisionQueryError(
                f"max_distance={max_distance} m must exceed clearance={clearance} m"
            )
        self.config = config
        self.clearance = float(clearance)
        self.max_distance = float(max_distance)
        self._cd = build_cell(config, head_only=True, include_brush=False)
        cell = self._cd.cell
        self.cell = cell
        self._role_of = dict(cell.roles)
        self._brush = cell.ids("brush")
        self._head = cell.ids("head")
        self._self_ctx = None  # second diagram context, built on first self_clearance() call

    # ------------------------------------------------------------------ internals
    def _set(self, q: np.ndarray) -> None:
        self.cell.set_q(self._cd.plant_context, q)

    def _pairs(self):
        qo = self._cd.query_object()
        return qo.ComputeSignedDistancePairwiseClosestPoints(self.max_distance)

    # ------------------------------------------------------------------ queries
    def distances(self, q: np.ndarray) -> dict[str, float]:
        """Signed distance (m) from each of ``link_1..link_6``, ``housing``, ``camera`` to the
        head at joint vector ``q`` (rad). Negative = penetration; ``inf`` = beyond
        ``max_distance``. The brush is excluded."""
        self._set(_as_q(q))
        out = {r: np.inf for r in MOVING_ROLES}
        for p in self._pairs():
            ra, rb = self._role_of[p.id_A], self._role_of[p.id_B]
            r = rb if ra == "head" else ra
            if r in out and p.distance < out[r]:
                out[r] = float(p.distance)
        return out

    def min_clearance(self, q: np.ndarray) -> tuple[float, str]:
        """Smallest link/housing/camera-to-head signed distance (m) at ``q`` and the role that
        has it; ``(inf, "")`` when everything is beyond ``max_distance``."""
        d = self.distances(q)
        role = min(d, key=d.get)
        if not np.isfinite(d[role]):
            return float("inf"), ""
        return d[role], role

    def check_path(self, Q: np.ndarray) -> np.ndarray:
        """Minimum clearance (m, ``inf`` beyond ``max_distance``) at each row of ``Q`` (N, 6)."""
        Q = np.asarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != 6 or not np.all(np.isfinite(Q)):
            raise CollisionQueryError(f"Q must be an (N, 6) finite joint path, got {Q.shape}")
        out = np.full(Q.shape[0], np.inf)
        for i, q in enumerate(Q):
            self._set(q)
            for p in self._pairs():
                if p.distance < out[i]:
                    out[i] = p.distance
        return out

    def in_collision(self, q: np.ndarray) -> bool:
        """True if any link/housing/camera is closer to the head than ``clearance`` at ``q``."""
        self._set(_as_q(q))
        qo = self._cd.query_object()
        # Pairs beyond the clearance cannot matter: a tighter cut-off prunes more pairs.
        pairs = qo.ComputeSignedDistancePairwiseClosestPoints(self.clearance)
        return any(p.distance < self.clearance for p in pairs)

    def brush_head_distance(self, q: np.ndarray) -> float:
        """Signed distance (m) from the brush cylinder to the head at ``q``; negative = the
        bristles are pressed that deep into the head geometry (its convex hull for a mesh)."""
        self._set(_as_q(q))
        qo = self._cd.query_object()
        return float(
            min(
                qo.ComputeSignedDistancePairClosestPoints(b, h).distance
                for b in self._brush
                for h in self._head
            )
        )

    def fk_plant(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flange, tool TCP and camera optical poses ``(X_BE, X_BT, X_BC)`` (4x4, {B}) at ``q``,
        through the Drake plant."""
        self._set(_as_q(q))
        ctx, cell = self._cd.plant_context, self.cell
        base = cell.base_frame
        return tuple(
            f.CalcPose(ctx, base).GetAsMatrix4()
            for f in (cell.flange_frame, cell.tool_frame, cell.camera_frame)
        )  # type: ignore[return-value]

    # ------------------------------------------------------------------ self collision
    def _self_contexts(self):
        if self._self_ctx is None:
            cd, cell = self._cd, self.cell
            root = cd.diagram.CreateDefaultContext()
            sg_ctx = cell.scene_graph.GetMyMutableContextFromRoot(root)
            everything = GeometrySet(list(cell.roles))
            decl = CollisionFilterDeclaration().ExcludeWithin(everything)
            cell.scene_graph.collision_filter_manager(sg_ctx).Apply(decl)
            allow = CollisionFilterDeclaration()
            for a, b in SELF_PAIRS:
                allow.AllowBetween(GeometrySet(cell.ids(*a)), GeometrySet(cell.ids(*b)))
            cell.scene_graph.collision_filter_manager(sg_ctx).Apply(allow)
            self._self_ctx = (root, cell.plant.GetMyMutableContextFromRoot(root), sg_ctx)
        return self._self_ctx

    def self_distances(self, q: np.ndarray) -> dict[str, float]:
        """Signed distance (m) of each :data:`SELF_PAIRS` role pair at ``q``, keyed
        ``"role_a/role_b"``; only pairs within ``max_distance`` appear."""
        q = _as_q(q)
        _, plant_ctx, sg_ctx = self._self_contexts()
        self.cell.set_q(plant_ctx, q)
        qo = self.cell.scene_graph.get_query_output_port().Eval(sg_ctx)
        out: dict[str, float] = {}
        for p in qo.ComputeSignedDistancePairwiseClosestPoints(self.max_distance):
            key = "/".join(sorted((self._role_of[p.id_A], self._role_of[p.id_B])))
            out[key] = min(out.get(key, np.inf), float(p.distance))
        return out

    def self_clearance(self, q: np.ndarray) -> tuple[float, str]:
        """Smallest self-collision distance (m) at ``q`` over :data:`SELF_PAIRS` and its
        ``"role_a/role_b"`` key; ``(inf, "")`` when all pairs are beyond ``max_distance``."""
        d = self.self_distances(q)
        if not d:
            return float("inf"), ""
        key = min(d, key=d.get)
        return d[key], key

    def self_in_collision(self, q: np.ndarray) -> bool:
        """True if any :data:`SELF_PAIRS` pair penetrates at ``q`` (no margin; a boolean
        broad/narrow-phase test, several times cheaper than :meth:`self_clearance`)."""
        q = _as_q(q)
        _, plant_ctx, sg_ctx = self._self_contexts()
        self.cell.set_q(plant_ctx, q)
        return bool(self.cell.scene_graph.get_query_output_port().Eval(sg_ctx).HasCollisions())
