"""Link-to-head clearance for planning: the head as convex pieces of the fused cloud.

* :mod:`~facewash.planning.clearance.pieces`: the fused cloud -> pieces (or sphere centres);
* :mod:`~facewash.planning.clearance.lower_bounds`: numpy lower bounds that certify most
  (arm geometry, piece) pairs beyond the cut-off, so Drake is asked only about the rest;
* :mod:`~facewash.planning.clearance.upper_bounds`: upper bounds that prove a row too close
  without Drake (pass/fail queries);
* :mod:`~facewash.planning.clearance.checker`: :class:`CloudClearanceChecker`, the planner's
  checker (Drake pair queries on lazily registered pieces);
* :mod:`~facewash.planning.clearance.protocol`: :class:`ClearanceChecker`, what it shares with
  the cell model's checker (:class:`facewash.robot.collision.CellClearanceChecker`).
"""

from facewash.planning.clearance.checker import ClearanceQueryError, CloudClearanceChecker
from facewash.planning.clearance.pieces import voxel_centres
from facewash.planning.clearance.protocol import ClearanceChecker

__all__ = ["ClearanceChecker", "CloudClearanceChecker", "ClearanceQueryError", "voxel_centres"]
