"""``plan.sha256``: the digest that covers plan.json itself (plan.json's ``files`` covers the
other files of the plan folder, not plan.json).

The file is one line in ``sha256sum`` format, ``<64 hex digits>  plan.json``, so
``sha256sum -c plan.sha256`` checks it too. The planner writes it last
(:func:`write_plan_digest`), ``facewash execute`` checks it (:func:`check_plan_digest`). A
digest only shows that plan.json was not changed by accident or by a tool that did not know
about it: anyone can recompute it, which is why execute also re-verifies every trajectory from
the plan's own files.
"""

from __future__ import annotations

import re
from pathlib import Path

from facewash.io.plan_io import sha256_file

__all__ = [
    "DIGEST_NAME",
    "PlanDigestError",
    "plan_digest",
    "write_plan_digest",
    "check_plan_digest",
]

DIGEST_NAME = "plan.sha256"
_LINE = re.compile(r"^([0-9a-f]{64})  plan\.json\s*$")


class PlanDigestError(ValueError):
    """plan.sha256 is missing, malformed or does not match plan.json (names the file)."""


def plan_digest(plan_dir: Path | str) -> str:
    """SHA-256 (hex) of ``plan_dir/plan.json``."""
    return sha256_file(Path(plan_dir) / "plan.json")


def write_plan_digest(plan_dir: Path | str) -> Path:
    """Write ``plan_dir/plan.sha256`` for the plan.json there (call after plan.json is final);
    returns its path. Refuses to overwrite an existing digest (FileExistsError)."""
    path = Path(plan_dir) / DIGEST_NAME
    with open(path, "x", encoding="ascii") as f:
        f.write(f"{plan_digest(plan_dir)}  plan.json\n")
    return path


def check_plan_digest(plan_dir: Path | str, required: bool = True) -> bool:
    """Check ``plan_dir/plan.sha256`` against plan.json. Returns True when it matches, False
    when there is none and ``required`` is False; raises :class:`PlanDigestError` otherwise."""
    path = Path(plan_dir) / DIGEST_NAME
    if not path.is_file():
        if required:
            raise PlanDigestError(f"{path}: missing; plan.json is not covered by a digest")
        return False
    try:
        m = _LINE.match(path.read_text(encoding="ascii").strip("\n"))
    except (OSError, UnicodeDecodeError) as e:
        raise PlanDigestError(f"{path}: unreadable ({e})") from e
    if m is None:
        raise PlanDigestError(f"{path}: expected one line '<sha256 hex>  plan.json'")
    if m.group(1) != plan_digest(plan_dir):
        raise PlanDigestError(
            f"{path}: plan.json changed since planning (its SHA-256 differs from the digest)"
        )
    return True
