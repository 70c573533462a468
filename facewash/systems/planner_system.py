"""The planner inside a Drake diagram: ``PlannerSystem`` and ``JointTrajectorySource``.

``PlannerSystem`` (thin wrapper of :func:`facewash.planning.pipeline.plan_reconstruction`):

- input ``reconstruction``: AbstractValue holding a ``perception.types.Reconstruction`` ({B});
- input ``regions``: AbstractValue holding a ``regions.types.FaceRegions``;
- output ``plan``: AbstractValue holding a ``planning.result.PlanResult`` (computed once per
  distinct pair of inputs and cached: planning takes seconds).

``JointTrajectorySource`` plays one region's joint trajectory (``RegionPlan``) against the
context time (s from the region start), linear between samples, holding the ends:

- output ``q_commanded`` (6, rad): joints to command (e.g. into ``SimArm`` or ``RM65Driver``);
- output ``X_BT_planned``: AbstractValue ``RigidTransform``, the planned tool pose in {B};
- output ``in_contact`` (1): 1 while the brush is planned to be on the skin, else 0.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from facewash.planning.config import PlanConfig
from facewash.planning.result import PlanResult, RegionPlan
from facewash.robot.transforms import make_pose

__all__ = ["PlannerSystem", "JointTrajectorySource"]


class PlannerSystem(LeafSystem):
    """Plans the cleaning regions of the reconstruction on its input ports (see module doc).

    ``names``: the cleaning regions to plan (default all); ``method``: "ours" or "paper";
    ``workers``: region planning processes (default 1, in-process: the plan is computed inside
    a simulation step, where forking a process that may run other threads, e.g. Meshcat's,
    is not worth the risk; pass None for one per core).
    """

    def __init__(
        self,
        config: PlanConfig | None = None,
        method: str = "ours",
        names: list[str] | None = None,
        workers: int | None = 1,
    ) -> None:
        super().__init__()
        self._workers = workers
        self._cfg = config or PlanConfig()
        self._method = method
        self._names = list(names) if names is not None else None
        self._recon_in = self.DeclareAbstractInputPort("reconstruction", AbstractValue.Make(None))
        self._regions_in = self.DeclareAbstractInputPort("regions", AbstractValue.Make(None))
        self.DeclareAbstractOutputPort(
            "plan", lambda: AbstractValue.Make(PlanResult({}, method)), self._calc_plan
        )
        self._cache_key: tuple[int, int] | None = None
        self._cache: PlanResult | None = None

    def _calc_plan(self, context: Context, out: AbstractValue) -> None:
        from facewash.planning.pipeline import plan_reconstruction

        recon = self._recon_in.Eval(context)
        regions = self._regions_in.Eval(context)
        if recon is None or regions is None:
            out.set_value(PlanResult({}, self._method))
            return
        key = (id(recon), id(regions))
        if key != self._cache_key:
            self._cache = plan_reconstruction(
                recon, regions, self._cfg, self._method, self._names, workers=self._workers
            )
            self._cache_key = key
        out.set_value(self._cache)


class JointTrajectorySource(LeafSystem):
    """Plays a region's joint trajectory: ``t`` (N,) s, ``Q`` (N,6) rad, ``X_BT`` (N,4,4),
    ``contact`` (N,) bool; linear interpolation between samples (see module doc)."""

    def __init__(self, region_plan: RegionPlan) -> None:
        super().__init__()
        rp = region_plan
        if rp.samples < 2:
            raise ValueError(f"JointTrajectorySource: region {rp.name!r} has no trajectory")
        self._t = np.asarray(rp.t, dtype=float)
        self._Q = np.asarray(rp.Q, dtype=float)
        self._X = np.asarray(rp.X_BT, dtype=float)
        self._c = np.asarray(rp.contact, dtype=float)
        if np.any(np.diff(self._t) <= 0):
            raise ValueError(f"JointTrajectorySource: region {rp.name!r} times not increasing")
        self.DeclareVectorOutputPort("q_commanded", 6, self._calc_q)
        self.DeclareAbstractOutputPort(
            "X_BT_planned", lambda: AbstractValue.Make(RigidTransform()), self._calc_X
        )
        self.DeclareVectorOutputPort("in_contact", 1, self._calc_contact)

    @property
    def duration(self) -> float:
        """Length of the trajectory (s)."""
        return float(self._t[-1] - self._t[0])

    def _where(self, t: float) -> tuple[int, float]:
        t = min(max(t, self._t[0]), self._t[-1])
        i = int(np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, len(self._t) - 2))
        a = (t - self._t[i]) / (self._t[i + 1] - self._t[i])
        return i, float(a)

    def _calc_q(self, context: Context, out: BasicVector) -> None:
        i, a = self._where(context.get_time())
        out.SetFromVector((1 - a) * self._Q[i] + a * self._Q[i + 1])

    def _calc_X(self, context: Context, out: AbstractValue) -> None:
        i, a = self._where(context.get_time())
        j = i if a < 0.5 else i + 1
        X = self._X[j]
        out.set_value(RigidTransform(make_pose(X[:3, :3], X[:3, 3])))

    def _calc_contact(self, context: Context, out: BasicVector) -> None:
        i, a = self._where(context.get_time())
        out.SetAtIndex(0, float(self._c[i] > 0 and self._c[i + 1] > 0))
