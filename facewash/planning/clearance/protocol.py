"""What every link-to-head clearance checker offers (:class:`ClearanceChecker`).

Two implement it: :class:`facewash.planning.clearance.CloudClearanceChecker` (the head as the
planner sees it: convex pieces of the fused cloud) and
:class:`facewash.robot.collision.CellClearanceChecker` (the head of the Drake cell model: the
twin's true mesh, or an ellipsoid stand-in). Joint vectors in rad (controller convention =
URDF); distances are signed, in m, from the moving links, the device housing and the camera
to the head; the brush is left out (it may touch).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["ClearanceChecker"]


@runtime_checkable
class ClearanceChecker(Protocol):
    """Link-to-head clearance of joint vectors (m, signed; ``inf`` beyond the cut-off)."""

    def check_path(self, Q: np.ndarray) -> np.ndarray:
        """(N,) the smallest clearance of each row of Q (N,6) rad."""
        ...

    def distances(self, q: np.ndarray) -> dict[str, float]:
        """Clearance of every checked role (link, housing, camera) for one q (6,)."""
        ...

    def min_clearance(self, q: np.ndarray) -> tuple[float, str]:
        """(smallest clearance, the role that has it) for one q (6,)."""
        ...
