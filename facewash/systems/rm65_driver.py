"""``RM65Driver``: the real arm (through :class:`facewash.hardware.client.RM65Client`) as a
Drake ``LeafSystem`` with the same ports as the simulated arm.

Ports:
- input ``q_commanded`` (6, rad): joint target, streamed with ``movej_canfd`` every ``period``;
- output ``q_measured`` (6, rad): joints read back from the arm (``get_current_arm_state``);
- output ``X_BE_measured`` (AbstractValue ``RigidTransform``): flange {E} in base {B}, from the
  arm's reported pose (the active tool frame, mapped back to the flange with ``X_ET``).

Wall-clock system: run its diagram with ``Simulator.set_target_realtime_rate(1.0)``. Every
frame is validated (limits, 10 deg, 180 deg/s); a refused frame, an arm error or a lost
connection stops the arm (best effort) and raises out of ``AdvanceTo``.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, EventStatus, LeafSystem

from facewash.hardware.client import RM65Client
from facewash.hardware.protocol import ArmFault, RM65Error
from facewash.hardware.state_poller import StatePoller
from facewash.robot.transforms import invert

__all__ = ["RM65Driver"]


class RM65Driver(LeafSystem):
    """Streams ``q_commanded`` to the arm and publishes what the arm measures.

    ``client``: a connected :class:`RM65Client` whose ``canfd_period`` equals ``period`` (s);
    ``X_ET``: the tool frame active on the controller (4x4, m; identity = none set), so the
    reported pose can be mapped to the flange. State: 6 joints (rad) + 16 pose entries.
    If ``q_commanded`` is not connected the driver only reads state. ``state_poll`` (s): read
    the arm's state from a background :class:`StatePoller` at that period instead of one
    blocking request per tick (use it on a real controller, whose replies take 5-20 ms).
    """

    def __init__(
        self,
        client: RM65Client,
        period: float = 0.01,
        X_ET: np.ndarray | None = None,
        state_poll: float | None = None,
    ) -> None:
        super().__init__()
        if abs(client.canfd_period - period) > 1e-9:
            raise ValueError(
                f"RM65Driver period {period} s differs from client.canfd_period "
                f"{client.canfd_period} s"
            )
        self._client = client
        self._period = float(period)
        self._X_TE = invert(np.eye(4) if X_ET is None else np.asarray(X_ET, dtype=float))
        self._started = False
        self.frames_sent = 0
        self._poller = StatePoller(client, state_poll) if state_poll is not None else None
        st = client.get_current_arm_state(check=True)
        x0 = np.concatenate([st.q, (st.X_pose @ self._X_TE).ravel()])
        self._q_in = self.DeclareVectorInputPort("q_commanded", 6)
        self._xd = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclareInitializationDiscreteUpdateEvent(self._on_init)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._on_tick)
        self.DeclareVectorOutputPort(
            "q_measured", 6, self._calc_q, prerequisites_of_calc={self.xd_ticket()}
        )
        self.DeclareAbstractOutputPort(
            "X_BE_measured",
            lambda: AbstractValue.Make(RigidTransform()),
            self._calc_X,
            prerequisites_of_calc={self.xd_ticket()},
        )

    @property
    def client(self) -> RM65Client:
        """The client this driver talks through."""
        return self._client

    def close(self) -> None:
        """Stop the background state poller, if any (the client stays open)."""
        if self._poller is not None:
            self._poller.stop()

    def _read(self, xd: DiscreteValues) -> np.ndarray:
        if self._poller is not None:
            st, _ = self._poller.latest()
        else:
            st = self._client.get_current_arm_state()
        if st.errors:
            raise ArmFault(st.errors, "in RM65Driver")
        x = np.concatenate([st.q, (st.X_pose @ self._X_TE).ravel()])
        xd.set_value(self._xd, x)
        return st.q

    def _guard(self, fn, context: Context, xd: DiscreteValues) -> EventStatus:
        try:
            fn(context, xd)
        except (RM65Error, ValueError, OSError):
            if self._poller is not None:
                self._poller.stop()
            self._client.stop_best_effort()
            raise
        return EventStatus.Succeeded()

    def _on_init(self, context: Context, xd: DiscreteValues) -> EventStatus:
        def init(context: Context, xd: DiscreteValues) -> None:
            if self._poller is not None and not self._poller.started:
                self._poller.start()
            q = self._read(xd)
            self._client.begin_canfd(q)
            self._started = True

        return self._guard(init, context, xd)

    def _on_tick(self, context: Context, xd: DiscreteValues) -> EventStatus:
        def tick(context: Context, xd: DiscreteValues) -> None:
            if self._q_in.HasValue(context):
                if not self._started:
                    self._client.begin_canfd(context.get_discrete_state(self._xd).value()[:6])
                    self._started = True
                self._client.movej_canfd(self._q_in.Eval(context))
                self.frames_sent += 1
            self._read(xd)

        return self._guard(tick, context, xd)

    def _calc_q(self, context: Context, out: BasicVector) -> None:
        out.SetFromVector(context.get_discrete_state(self._xd).value()[:6])

    def _calc_X(self, context: Context, out: AbstractValue) -> None:
        X = context.get_discrete_state(self._xd).value()[6:].reshape(4, 4)
        R = RotationMatrix.ProjectToRotationMatrix(X[:3, :3])
        out.set_value(RigidTransform(R, X[:3, 3]))
