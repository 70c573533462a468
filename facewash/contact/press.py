"""The press by force: for each contact sample, the move along the tool axis that puts the
predicted normal force on the target, within the bristles' deflection limit.

For tool poses ``X_BT`` (N,4,4) in {B} and the planner's skin (a mesh of the fused cloud, not
the truth), :func:`plan_press` casts the bristle lines once and solves, per sample and exactly
(the force is piecewise linear in the move, :meth:`BrushContact.offset_for_force`):

* ``d_F``: the move that gives ``ToolConfig.force_target``;
* ``d_C``: the move that compresses the deepest bristle by ``bristle_max_deflection`` (a
  tilted brush or a curved face is placed by its deepest bristle, not by its centre);
* the move is ``min(d_F, d_C)``. ``status``: ``OK`` when the target is reached within the
  limit; ``LIMITED`` when the limit binds first but the force is still in the band;
  ``TOO_WEAK`` when the limit binds below ``force_min`` (too tilted or too curved: the sample
  needs another attitude); ``NO_SKIN`` when no skin is seen within the look-ahead.

The tolerance to perception error: the predicted force if the true skin is ``delta`` (2 mm)
nearer (``force_near``: the brush pressed ``delta`` further along z) or farther
(``force_far``) than the cloud says. Moves are along +z_T (into the skin), m; forces N.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facewash.contact.brush import DEFAULT_PITCH, BristleGrid, bristle_grid, brush_contact
from facewash.contact.skin import SkinMesh
from facewash.robot.tool import ToolConfig

__all__ = ["OK", "LIMITED", "TOO_WEAK", "NO_SKIN", "Press", "plan_press", "apply_press"]

OK, LIMITED, TOO_WEAK, NO_SKIN = 0, 1, 2, 3


@dataclass
class Press:
    """Per sample: ``offset`` (N,) m along +z_T (0 where ``NO_SKIN``), the predicted
    ``force`` (N,) N and ``deepest`` (N,) m compression after it, ``status`` (N,) (see the
    module docstring), and ``force_near`` / ``force_far`` (N,) N with the skin ``delta`` m
    nearer / farther."""

    offset: np.ndarray
    force: np.ndarray
    deepest: np.ndarray
    status: np.ndarray
    force_near: np.ndarray
    force_far: np.ndarray
    delta: float

    def counts(self) -> dict[str, int]:
        """How many samples have each status."""
        names = ("ok", "limited", "too_weak", "no_skin")
        return {n: int(np.sum(self.status == i)) for i, n in enumerate(names)}


def plan_press(
    X_BT: np.ndarray,
    skin: SkinMesh,
    tool: ToolConfig | None = None,
    delta: float = 0.002,
    grid: BristleGrid | None = None,
    pitch: float = DEFAULT_PITCH,
    ahead: float = 0.02,
) -> Press:
    """The force-based press of poses ``X_BT`` (N,4,4) against ``skin`` (see the module)."""
    tool = tool or ToolConfig()
    grid = grid or bristle_grid(tool.brush_radius, pitch)
    bc = brush_contact(X_BT, skin, tool, grid=grid, ahead=ahead)
    d_F = bc.offset_for_force(tool.force_target)
    d_C = bc.offset_for_compression(tool.bristle_max_deflection)
    seen = np.isfinite(d_C)
    d = np.where(np.isfinite(d_F), np.fmin(d_F, d_C), d_C)
    d = np.where(seen, d, 0.0)
    force = bc.force_at_offset(d)
    deepest = np.where(seen, np.clip(d - np.min(bc.gap, axis=1), 0.0, None), 0.0)
    status = np.full(len(d), OK, dtype=np.int8)
    limited = seen & ~(np.isfinite(d_F) & (d_F <= d_C))
    status[limited] = LIMITED
    status[limited & (force < tool.force_min)] = TOO_WEAK
    status[~seen] = NO_SKIN
    near = bc.force_at_offset(d + delta)
    far = bc.force_at_offset(d - delta)
    return Press(d, force, deepest, status, near, far, float(delta))


def apply_press(X_BT: np.ndarray, press: Press) -> np.ndarray:
    """The poses moved by ``press.offset`` along their own +z_T (a copy, (N,4,4))."""
    X = np.array(X_BT, dtype=float, copy=True)
    X[:, :3, 3] += press.offset[:, None] * X[:, :3, 2]
    return X
