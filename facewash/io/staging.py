"""Outputs written whole or not at all: a staging folder renamed into place when complete.

Usage::

    with staged_dir(out_dir, "plan") as tmp:
        write_everything_into(tmp)
    # here out_dir holds everything; if the block raised (or Ctrl-C), out_dir was not created

The staging folder is a hidden sibling of the target (``.NAME.partial-XXXX`` in the same
parent, so the final rename stays on one file system and is atomic). It is removed when the
block raises anything, ``KeyboardInterrupt`` included. A non-empty target is refused before
anything is written; an empty target folder is replaced by the complete one. Nothing the user
gave is ever deleted: only the staging folder this module made.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from facewash.io.capture import OutputExistsError

__all__ = ["StagingError", "OutputExistsError", "staged_dir", "check_target", "PARTIAL_TAG"]

PARTIAL_TAG = ".partial-"


class StagingError(OSError):
    """Writing or moving the output failed (disk full, permissions, ...); the message names
    the target folder and the path that failed. Nothing was left behind."""


def check_target(target: Path, what: str = "output") -> None:
    """Refuse (:class:`OutputExistsError`) a target that exists and is a file, or a non-empty
    folder: what :func:`staged_dir` checks at entry, for a caller that wants to know before
    doing the work (a recording, a plan)."""
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise OutputExistsError(f"{target}: {what} path exists and is not a folder")
    if target.is_dir() and any(target.iterdir()):
        raise OutputExistsError(
            f"{target}: {what} folder is not empty; choose a new folder (nothing was overwritten)"
        )


def _describe(e: OSError, fallback: Path) -> str:
    """``PATH: reason`` of an OS error, naming ``fallback`` when the error names no file."""
    path = e.filename if e.filename is not None else fallback
    return f"{path}: {e.strerror or e}"


def _make_staging(target: Path, what: str) -> Path:
    """Create the parent folders of ``target`` and a fresh staging folder beside it."""
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f".{target.name}{PARTIAL_TAG}", dir=parent))
    except OSError as e:
        raise StagingError(
            f"{target}: cannot create the {what} folder ({_describe(e, parent)})"
        ) from e


def _commit(tmp: Path, target: Path, what: str) -> None:
    """Rename the complete staging folder onto ``target``. POSIX ``rename`` replaces an empty
    target folder atomically and refuses a non-empty one (``ENOTEMPTY``), so nothing that
    appeared there meanwhile can be lost."""
    try:
        os.rename(tmp, target)
    except OSError as e:
        raise StagingError(
            f"{target}: cannot move the complete {what} into place ({_describe(e, target)}); "
            "nothing was written"
        ) from e


@contextmanager
def staged_dir(target: Path | str, what: str = "output") -> Iterator[Path]:
    """Yield a temporary sibling folder of ``target``; rename it to ``target`` when the block
    completes, remove it when the block raises (``KeyboardInterrupt`` included).

    Raises :class:`OutputExistsError` (a ``ValueError``) at entry for a non-empty ``target``
    or one that is a file, and :class:`StagingError` (an ``OSError`` naming the path) for a
    disk error inside the block or while moving the result into place. ``what`` names the
    output in messages ("plan", "capture", ...).
    """
    target = Path(target)
    check_target(target, what)
    tmp = _make_staging(target, what)
    try:
        yield tmp
        _commit(tmp, target, what)
    except StagingError:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OutputExistsError):
            raise
        raise StagingError(f"{target}: writing the {what} failed ({_describe(e, tmp)})") from e
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
