"""Session log: every message sent to and received from the arm, as timestamped JSON lines.

One line per event: ``{"t": unix_time_s, "mono": monotonic_s, "dir": "tx"|"rx"|"note",
"msg": {...}}``. A log never overwrites an earlier one: :func:`new_log_path` picks a fresh
name and the file is opened in exclusive-create mode.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

__all__ = ["SessionLog", "new_log_path", "read_log"]


def new_log_path(folder: Path, stem: str = "session") -> Path:
    """A path ``folder/STEM_YYYYmmddTHHMMSSZ[_n].jsonl`` that does not exist yet."""
    folder = Path(folder)
    base = f"{stem}_{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}"
    p = folder / f"{base}.jsonl"
    n = 1
    while p.exists():
        p = folder / f"{base}_{n}.jsonl"
        n += 1
    return p


class SessionLog:
    """Thread-safe JSON-lines writer. ``path=None`` keeps the events in memory only
    (``events``); with a file they are kept in memory too only if ``keep_in_memory``.

    The file is created with mode ``"x"`` (refuses to overwrite) and flushed after every line,
    so a crash or Ctrl-C loses nothing already logged.
    """

    def __init__(self, path: Path | None = None, keep_in_memory: bool = False) -> None:
        self.path = Path(path) if path is not None else None
        self._lock = threading.Lock()
        self._keep = self.path is None or keep_in_memory
        self.events: list[dict] = []
        self._f = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "x", encoding="utf-8")  # noqa: SIM115

    def _write(self, direction: str, msg: dict) -> None:
        ev = {"t": time.time(), "mono": time.monotonic(), "dir": direction, "msg": msg}
        with self._lock:
            if self._keep:
                self.events.append(ev)
            if self._f is not None and not self._f.closed:
                self._f.write(json.dumps(ev, separators=(",", ":"), default=str) + "\n")
                self._f.flush()

    def sent(self, msg: dict) -> None:
        """Record a message sent to the arm."""
        self._write("tx", msg)

    def received(self, msg: dict) -> None:
        """Record a message received from the arm."""
        self._write("rx", msg)

    def note(self, event: str, **data: object) -> None:
        """Record a host-side event (validation result, stop, error, summary)."""
        self._write("note", {"event": event, **data})

    def close(self) -> None:
        """Flush and close the file (further events stay in memory only)."""
        with self._lock:
            if self._f is not None and not self._f.closed:
                self._f.close()

    def __enter__(self) -> SessionLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_log(path: Path) -> list[dict]:
    """All events of a session log file."""
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]
