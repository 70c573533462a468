"""``SimArm``: the kinematically simulated RM65-6F as a Drake ``LeafSystem``.

Same ports as the hardware driver (:class:`facewash.systems.rm65_driver.RM65Driver`), so a
diagram built around it drives the real arm by swapping this one system:

- input ``q_commanded`` (6, rad): joint target;
- output ``q_measured`` (6, rad): the joints the arm reports; the simulated arm tracks the
  command exactly (direct feedthrough), clipped to the joint limits;
- output ``X_BE_measured`` (AbstractValue ``RigidTransform``): flange {E} in base {B} by the
  closed-form forward kinematics of ``q_measured``.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from facewash.robot.kinematics import fk_flange
from facewash.robot.rm65 import Q_LOWER, Q_UPPER

__all__ = ["SimArm"]


class SimArm(LeafSystem):
    """A perfect position-controlled arm: ``q_measured = clip(q_commanded, limits)`` (rad)."""

    def __init__(self, q_lower: np.ndarray = Q_LOWER, q_upper: np.ndarray = Q_UPPER) -> None:
        super().__init__()
        self._lo = np.asarray(q_lower, dtype=float).copy()
        self._hi = np.asarray(q_upper, dtype=float).copy()
        if self._lo.shape != (6,) or self._hi.shape != (6,) or np.any(self._lo > self._hi):
            raise ValueError("SimArm: q_lower/q_upper must be (6,) with q_lower <= q_upper")
        self._q_in = self.DeclareVectorInputPort("q_commanded", 6)
        self.DeclareVectorOutputPort("q_measured", 6, self._calc_q)
        self.DeclareAbstractOutputPort(
            "X_BE_measured", lambda: AbstractValue.Make(RigidTransform()), self._calc_X
        )

    def _q(self, context: Context) -> np.ndarray:
        return np.clip(self._q_in.Eval(context), self._lo, self._hi)

    def _calc_q(self, context: Context, out: BasicVector) -> None:
        out.SetFromVector(self._q(context))

    def _calc_X(self, context: Context, out: AbstractValue) -> None:
        out.set_value(RigidTransform(fk_flange(self._q(context))))
