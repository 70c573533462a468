"""Planning results: one :class:`RegionPlan` per cleaning region and the :class:`PlanResult`.

Times in s, poses 4x4 in {B} (m), joints rad.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RegionPlan", "PlanResult"]


@dataclass
class RegionPlan:
    """The trajectory of one cleaning region.

    ``t`` (N,) s from the region's start; ``X_BT`` (N,4,4) tool poses (FK of ``Q`` with the
    plan's tool); ``Q`` (N,6) joints (rad); ``contact`` (N,) True where the brush is on the
    skin (not approach, retreat or a hop); ``config`` the (shoulder, elbow, wrist) flags the
    region was planned in; ``metrics`` the verified figures (see ``verify.region_metrics``);
    ``valid`` True only if every check passed; ``failures`` why not (human-readable);
    ``waypoints_B`` (W,3) the surface waypoints; ``knots_X_BT`` the reachable attitude-resolved
    poses the splines pass through (before interpolation).
    """

    name: str
    method: str
    t: np.ndarray
    X_BT: np.ndarray
    Q: np.ndarray
    contact: np.ndarray
    config: tuple[int, int, int] | None
    metrics: dict[str, Any] = field(default_factory=dict)
    valid: bool = False
    failures: list[str] = field(default_factory=list)
    waypoints_B: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    planning_time: float = 0.0
    knots_X_BT: np.ndarray | None = None  # (K,4,4) reachable poses before interpolation

    @property
    def samples(self) -> int:
        return int(len(self.t))


@dataclass
class PlanResult:
    """All regions of one plan; ``out_dir`` the plan folder written (None if not written)."""

    regions: dict[str, RegionPlan]
    method: str
    out_dir: Path | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def valid(self) -> bool:
        return bool(self.regions) and all(r.valid for r in self.regions.values())
