"""Drake ``InverseKinematics`` for the tool TCP: the fallback and cross-check of the closed form.

The problem: find joint angles ``q`` (rad) within the joint limits such that the tool frame
``tool_tcp`` {T} reaches ``X_BT_target`` (4x4 in the base {B}) to ``pos_tol`` (m, per axis) and
``rot_tol`` (rad), while every arm link / the housing / the camera stays at least
``min_clearance`` (m) from the head (``AddMinimumDistanceLowerBoundConstraint``; the brush is
filtered out, it is meant to touch). The initial guess ``q_seed`` picks the configuration branch.

Formulation (measured on this pydrake, see ``bench/ik.py``): Drake's trace-based
``AddOrientationConstraint`` is flat at the optimum, so SNOPT cannot meet ``theta_bound`` below
~1e-5 rad. The orientation is therefore pinned by position constraints on two more points of
{T} (at ``L`` along x_T and y_T), which are linear in the rotation error. Quadratic costs on the
same three points (``pose_weight``) pull the answer into the middle of the tolerance boxes; an
optional cost on ``q - q_seed`` (``seed_weight``, default 0: the arm is not redundant, the
initial guess already picks the branch) trades pose accuracy for staying near the seed.
SNOPT runs with feasibility 1e-10 / optimality 1e-12; its status is not trusted either way,
the answer is re-checked (pose, limits, clearance). Typical result: ~1e-13 rad joint agreement
with the closed form, a few ms per solve. ``orientation="theta"`` selects the textbook
formulation instead (``AddOrientationConstraint(theta_bound=rot_tol)``, no pose costs), kept
as the benchmark baseline. ``polish=True`` adds Gauss-Newton steps on the 6-D pose error with
the plant's spatial Jacobian (~1e-15 m), then re-checks limits and clearance.

Solver: SNOPT when this pydrake has it (the pip wheels do), else IPOPT.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.solvers import IpoptSolver, SnoptSolver, SolverOptions

from facewash.models.cell import CellDiagram, build_cell
from facewash.models.cell_config import CellConfig
from facewash.robot.rm65 import Q_LOWER, Q_UPPER
from facewash.robot.transforms import is_rigid

__all__ = ["DrakeIkError", "DrakeIk", "solve_ik_drake", "solver_name", "rotation_error"]


# Smallest lever arm (m) of the two points that pin the tool orientation.
_ORIENT_ARM = 0.1


class DrakeIkError(ValueError):
    """Bad input to the Drake IK (names the argument)."""


def solver_name() -> str:
    """``"SNOPT"`` if available in this pydrake, else ``"IPOPT"``."""
    return "SNOPT" if SnoptSolver().available() and SnoptSolver().enabled() else "IPOPT"


def rotation_error(R_AB: np.ndarray) -> float:
    """Geodesic angle (rad) of a rotation, accurate near 0 (atan2 of the skew and symmetric
    parts; ``arccos`` of the trace loses everything below ~2e-8 rad)."""
    w = np.array([R_AB[2, 1] - R_AB[1, 2], R_AB[0, 2] - R_AB[2, 0], R_AB[1, 0] - R_AB[0, 1]])
    return float(np.arctan2(0.5 * np.linalg.norm(w), 0.5 * (np.trace(R_AB) - 1.0)))


def _log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a 3x3 rotation."""
    th = rotation_error(R)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-8:
        return 0.5 * w
    if np.pi - th < 1e-6:
        # Near pi: axis from the symmetric part.
        A = (R + np.eye(3)) / 2.0
        axis = A[:, int(np.argmax(np.diag(A)))]
        return th * axis / np.linalg.norm(axis)
    return th / (2.0 * np.sin(th)) * w


class DrakeIk:
    """A reusable Drake IK for one cell: builds the diagram once, solves many targets.

    ``min_clearance`` (m) is the link/housing/camera-to-head lower bound; 0 or negative
    disables the distance constraint. ``pos_tol`` (m, per axis) / ``rot_tol`` (rad) are the
    pose bounds. ``pose_weight`` (1/m^2) weights the pose-point costs, ``seed_weight``
    (1/rad^2) an optional cost to the seed; ``polish`` adds Jacobian Gauss-Newton steps;
    ``restarts`` re-runs a stalled solve from where it stopped; ``orientation`` is
    ``"points"`` (default, precise) or ``"theta"`` (Drake's orientation constraint);
    ``solver`` "SNOPT" or "IPOPT" (default: SNOPT if available). ``cell_diagram``: solve in
    this already-built scene instead of ``build_cell(config)``; the minimum-distance
    constraint then applies to every pair its scene-graph context leaves unfiltered.
    """

    def __init__(
        self,
        config: CellConfig,
        min_clearance: float = 0.01,
        pos_tol: float = 1e-6,
        rot_tol: float = 1e-5,
        seed_weight: float = 0.0,
        pose_weight: float = 1e4,
        polish: bool = False,
        solver: str | None = None,
        orientation: str = "points",
        restarts: int = 2,
        cell_diagram: CellDiagram | None = None,
    ) -> None:
        if orientation not in ("points", "theta"):
            raise DrakeIkError(f"orientation={orientation!r}: use 'points' or 'theta'")
        self.orientation = orientation
        self.restarts = int(restarts)
        if not (pos_tol > 0.0 and rot_tol > 0.0):
            raise DrakeIkError(f"pos_tol={pos_tol} m and rot_tol={rot_tol} rad must be > 0")
        self.config = config
        self.min_clearance = float(min_clearance)
        self.pos_tol = float(pos_tol)
        self.rot_tol = float(rot_tol)
        self.seed_weight = float(seed_weight)
        self.pose_weight = float(pose_weight)
        self.polish = bool(polish)
        name = (solver or solver_name()).upper()
        if name not in ("SNOPT", "IPOPT"):
            raise DrakeIkError(f"solver={solver!r}: use 'SNOPT' or 'IPOPT'")
        self.solver_name = name
        self._solver = SnoptSolver() if name == "SNOPT" else IpoptSolver()
        self._options = SolverOptions()
        sid = self._solver.solver_id()
        if name == "SNOPT":
            self._options.SetOption(sid, "Major feasibility tolerance", 1e-10)
            self._options.SetOption(sid, "Major optimality tolerance", 1e-12)
            self._options.SetOption(sid, "Major iterations limit", 500)
        else:
            self._options.SetOption(sid, "tol", 1e-10)
            self._options.SetOption(sid, "constr_viol_tol", 1e-10)
            self._options.SetOption(sid, "print_level", 0)
        # A caller may pass its own scene (e.g. a head made of spheres): the clearance
        # constraint then covers every unfiltered pair of that scene-graph context.
        self._cd = cell_diagram or build_cell(config, head_only=True, include_brush=False)
        self.cell = self._cd.cell
        self.last_result = None

    def _clearance(self, q: np.ndarray) -> float:
        self.cell.set_q(self._cd.plant_context, q)
        qo = self._cd.query_object()
        pairs = qo.ComputeSignedDistancePairwiseClosestPoints(max(0.1, self.min_clearance + 0.05))
        return min((p.distance for p in pairs), default=np.inf)

    def tool_pose(self, q: np.ndarray) -> np.ndarray:
        """``X_BT`` (4x4) of the plant at ``q`` (rad)."""
        self.cell.set_q(self._cd.plant_context, q)
        return self.cell.tool_frame.CalcPose(
            self._cd.plant_context, self.cell.base_frame
        ).GetAsMatrix4()

    def pose_error(self, q: np.ndarray, X_BT_target: np.ndarray) -> tuple[float, float]:
        """Position (m) and rotation (rad) error of the plant's TCP at ``q`` vs the target."""
        X = self.tool_pose(q)
        dp = float(np.linalg.norm(X[:3, 3] - X_BT_target[:3, 3]))
        dr = rotation_error(X[:3, :3].T @ X_BT_target[:3, :3])
        return dp, dr

    def _polish(self, q: np.ndarray, X_BT_target: np.ndarray, iters: int = 8) -> np.ndarray:
        plant, ctx, cell = self.cell.plant, self._cd.plant_context, self.cell
        q = q.copy()
        for _ in range(iters):
            X = self.tool_pose(q)
            e = np.concatenate(
                [
                    _log_so3(X_BT_target[:3, :3] @ X[:3, :3].T),
                    X_BT_target[:3, 3] - X[:3, 3],
                ]
            )
            if np.linalg.norm(e) < 1e-14:
                break
            J = plant.CalcJacobianSpatialVelocity(
                ctx,
                JacobianWrtVariable.kQDot,
                cell.tool_frame,
                np.zeros(3),
                cell.base_frame,
                cell.base_frame,
            )
            q = q + np.linalg.lstsq(J, e, rcond=None)[0]
        return q

    def _add_point_orientation(self, ik: InverseKinematics, X: np.ndarray) -> None:
        """Orientation as the positions of two points L along x_T and y_T: linear in the
        rotation error, unlike the trace-based orientation constraint (flat at the optimum,
        so solvers cannot meet theta_bound below ~1e-5 rad). Pose costs on the same three
        points pull the answer to the centre of the boxes (without them the solver stops on
        the box boundary nearest the seed)."""
        cell, p = self.cell, X[:3, 3]
        # Both points share the origin's box half-width pos_tol, so the angle error is at most
        # ~2 sqrt(3) pos_tol / L: L is chosen to keep that below rot_tol.
        L = max(_ORIENT_ARM, 4.0 * self.pos_tol / self.rot_tol)
        h = self.pos_tol
        for axis in (0, 1):
            p_TQ = np.zeros(3)
            p_TQ[axis] = L
            p_BQ = X[:3, :3] @ p_TQ + p
            ik.AddPositionConstraint(
                frameB=cell.tool_frame,
                p_BQ=p_TQ,
                frameA=cell.base_frame,
                p_AQ_lower=p_BQ - h,
                p_AQ_upper=p_BQ + h,
            )
        if self.pose_weight > 0.0:
            for p_TQ in (np.zeros(3), [L, 0.0, 0.0], [0.0, L, 0.0]):
                ik.AddPositionCost(
                    frameA=cell.base_frame,
                    p_AP=X[:3, :3] @ np.asarray(p_TQ) + p,
                    frameB=cell.tool_frame,
                    p_BQ=np.asarray(p_TQ, dtype=float),
                    C=self.pose_weight * np.eye(3),
                )

    def _program(self, X: np.ndarray, q_seed: np.ndarray) -> InverseKinematics:
        """The IK program of target ``X`` (X_BT): TCP position box, orientation ("theta":
        Drake's constraint; "points": see :meth:`_add_point_orientation`), head clearance and
        the optional cost to the seed."""
        cell = self.cell
        ik = InverseKinematics(cell.plant, self._cd.plant_context, with_joint_limits=True)
        p = X[:3, 3]
        ik.AddPositionConstraint(
            frameB=cell.tool_frame,
            p_BQ=np.zeros(3),
            frameA=cell.base_frame,
            p_AQ_lower=p - self.pos_tol,
            p_AQ_upper=p + self.pos_tol,
        )
        if self.orientation == "theta":
            ik.AddOrientationConstraint(
                frameAbar=cell.base_frame,
                R_AbarA=RotationMatrix(X[:3, :3]),
                frameBbar=cell.tool_frame,
                R_BbarB=RotationMatrix(),
                theta_bound=self.rot_tol,
            )
        else:
            self._add_point_orientation(ik, X)
        if self.min_clearance > 0.0:
            ik.AddMinimumDistanceLowerBoundConstraint(
                bound=self.min_clearance, influence_distance_offset=0.05
            )
        if self.seed_weight > 0.0:
            ik.get_mutable_prog().AddQuadraticErrorCost(
                self.seed_weight * np.eye(6), q_seed, ik.q()
            )
        return ik

    def solve(self, X_BT_target: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
        """Joint angles (6,) reaching ``X_BT_target`` near ``q_seed``, or None if the solver
        fails or its answer violates the pose tolerances, joint limits or clearance."""
        X = np.asarray(X_BT_target, dtype=float)
        if not is_rigid(X):
            raise DrakeIkError("X_BT_target must be a rigid 4x4 pose in the base frame")
        q_seed = np.asarray(q_seed, dtype=float)
        if q_seed.shape != (6,) or not np.all(np.isfinite(q_seed)):
            raise DrakeIkError(f"q_seed must be 6 finite joint angles, got shape {q_seed.shape}")
        ik = self._program(X, q_seed)
        prog, qv = ik.get_mutable_prog(), ik.q()
        guess = np.clip(q_seed, Q_LOWER, Q_UPPER)
        # SNOPT often stops with "requested accuracy could not be achieved" / "current point
        # cannot be improved" at or next to a good answer: its status is not the criterion,
        # the verification is. A stalled answer is restarted from where it stopped.
        for _ in range(1 + self.restarts):
            result = self._solver.Solve(prog, guess, self._options)
            self.last_result = result
            q = result.GetSolution(qv)
            if not np.all(np.isfinite(q)):
                return None
            if self.polish:
                q = self._polish(q, X)
            if self.accept(q, X):
                return q
            guess = np.clip(q, Q_LOWER, Q_UPPER)
        return None

    def accept(self, q: np.ndarray, X_BT_target: np.ndarray) -> bool:
        """Whether ``q`` meets the pose tolerances, joint limits and clearance (with 1 % slack)."""
        if np.any(q < Q_LOWER - 1e-9) or np.any(q > Q_UPPER + 1e-9):
            return False
        dp, dr = self.pose_error(q, X_BT_target)
        if dp > 1.01 * np.sqrt(3) * self.pos_tol or dr > 1.01 * self.rot_tol:
            return False
        return self.min_clearance <= 0.0 or self._clearance(q) >= self.min_clearance - 1e-6


def solve_ik_drake(
    config: CellConfig,
    X_BT_target: np.ndarray,
    q_seed: np.ndarray,
    min_clearance: float = 0.01,
    pos_tol: float = 1e-6,
    rot_tol: float = 1e-5,
    polish: bool = False,
) -> np.ndarray | None:
    """Solve the tool IK with Drake ``InverseKinematics`` (one-shot; builds the cell each call).

    ``X_BT_target``: 4x4 TCP pose in {B} (m); ``q_seed``: (6,) rad, initial guess and the
    centre of the cost; ``min_clearance`` (m) link/housing/camera-to-head lower bound;
    ``pos_tol`` (m) per axis / ``rot_tol`` (rad) pose bounds. Returns ``q`` (6,) or None.
    For many targets construct one :class:`DrakeIk` and call :meth:`DrakeIk.solve`.
    """
    return DrakeIk(
        config, min_clearance=min_clearance, pos_tol=pos_tol, rot_tol=rot_tol, polish=polish
    ).solve(X_BT_target, q_seed)
