"""``StatePoller``: reads ``get_current_arm_state`` in a background thread at a fixed period, so
a real-time loop (a movej_canfd stream, a Drake event) never blocks on a reply.

The newest :class:`~facewash.hardware.protocol.ArmState` and the monotonic time (s) it was
received are available at any moment; the first failure (timeout, lost connection, malformed
reply) is kept and re-raised by :meth:`StatePoller.latest` / :meth:`raise_if_failed`.
"""

from __future__ import annotations

import threading
import time

from facewash.hardware.client import RM65Client
from facewash.hardware.protocol import ArmState, ReplyTimeout

__all__ = ["StatePoller"]


class StatePoller:
    """Poll ``client.get_current_arm_state()`` every ``period`` s (>= 0.005) until :meth:`stop`.

    ``max_age`` (s): :meth:`latest` raises ReplyTimeout if the newest state is older (the link
    stalled). Use as a context manager.
    """

    def __init__(self, client: RM65Client, period: float = 0.02, max_age: float = 0.5) -> None:
        if not (0.005 <= period <= 1.0):
            raise ValueError(f"StatePoller period {period} s: must be in [0.005, 1]")
        self.client, self.period, self.max_age = client, float(period), float(max_age)
        self._lock = threading.Lock()
        self._state: ArmState | None = None
        self._t = 0.0
        self.count = 0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, name="rm65-state-poller", daemon=True)

    @property
    def started(self) -> bool:
        """True once :meth:`start` ran."""
        return self._th.ident is not None

    def start(self) -> StatePoller:
        """Start polling (after one synchronous read, so :meth:`latest` has a value)."""
        if self.started:
            raise RuntimeError("StatePoller.start: already started")
        st = self.client.get_current_arm_state()
        with self._lock:
            self._state, self._t = st, time.monotonic()
        self._th.start()
        return self

    def stop(self) -> None:
        """Stop the thread (idempotent)."""
        self._stop.set()
        if self._th.is_alive() and threading.current_thread() is not self._th:
            self._th.join(timeout=self.client.timeout + 1.0)

    def __enter__(self) -> StatePoller:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                st = self.client.get_current_arm_state()
                with self._lock:
                    self._state, self._t = st, time.monotonic()
                    self.count += 1
                self._stop.wait(self.period)
        except BaseException as e:  # noqa: BLE001 - handed to the caller's thread
            self.error = e

    def raise_if_failed(self) -> None:
        """Re-raise the poller's failure, if any."""
        if self.error is not None:
            raise self.error

    def latest(self) -> tuple[ArmState, float]:
        """The newest state and its receive time (``time.monotonic()``, s)."""
        self.raise_if_failed()
        with self._lock:
            st, t = self._state, self._t
        if st is None:
            raise ReplyTimeout("StatePoller: not started")
        age = time.monotonic() - t
        if age > self.max_age:
            raise ReplyTimeout(f"StatePoller: newest arm state is {age:.2f} s old")
        return st, t
