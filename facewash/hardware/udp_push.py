"""Receiver of the 3rd-gen controller's UDP state push (``realtime_arm_joint_state``).

The controller sends one datagram per cycle (a multiple of 5 ms) to the host IP:port set with
``set_realtime_push`` (:meth:`facewash.hardware.client.RM65Client.set_realtime_push`); there
is no TCP reply to ``movej_canfd`` on these controllers, so this is how a stream is watched
without polling. Units as everywhere: rad, m, s. Binds 127.0.0.1 by default; on a real cell
bind the host's address on the arm's network.
"""

from __future__ import annotations

import json
import socket
import threading
import time

from facewash.hardware.protocol import ArmState, ProtocolError, ReplyTimeout, parse_realtime_state

__all__ = ["RealtimePushReceiver"]


class RealtimePushReceiver:
    """Listen on ``host:port`` (UDP; port 0 = a free one) and keep the newest state.

    ``max_age`` (s): :meth:`latest` raises ReplyTimeout when the newest datagram is older (the
    push stopped). Malformed datagrams are counted in ``bad`` and skipped; the pose comes from
    ``waypoint.quat`` (``euler_mismatches`` counts datagrams whose ``euler`` disagreed with it
    by more than 1 mrad). Context manager.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, max_age: float = 0.1) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, int(port)))
        self._sock.settimeout(0.1)
        self.host, self.port = self._sock.getsockname()
        self.max_age = float(max_age)
        self._lock = threading.Lock()
        self._state: ArmState | None = None
        self._t = 0.0
        self.count = 0
        self.bad = 0
        self.euler_mismatches = 0  # datagrams whose euler disagreed with quat by > 1 mrad
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, name="rm65-udp-push", daemon=True)

    def start(self) -> RealtimePushReceiver:
        """Start the receiving thread."""
        self._th.start()
        return self

    def stop(self) -> None:
        """Stop and close the socket (idempotent)."""
        self._stop.set()
        if self._th.is_alive():
            self._th.join(timeout=1.0)
        self._sock.close()

    def __enter__(self) -> RealtimePushReceiver:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self._sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            try:
                st = parse_realtime_state(json.loads(data.decode("utf-8").strip()))
            except (ValueError, ProtocolError, UnicodeDecodeError):
                self.bad += 1
                continue
            with self._lock:
                self._state, self._t = st, time.monotonic()
                self.count += 1
                self.euler_mismatches += int(st.euler_mismatch > 1e-3)

    def latest(self) -> tuple[ArmState, float]:
        """The newest pushed state and its arrival time (``time.monotonic()`` s)."""
        with self._lock:
            st, t = self._state, self._t
        if st is None:
            raise ReplyTimeout(f"no realtime_arm_joint_state datagram on udp {self.port} yet")
        age = time.monotonic() - t
        if age > self.max_age:
            raise ReplyTimeout(
                f"realtime push on udp {self.port} stopped: newest state {age:.2f} s old"
            )
        return st, t
