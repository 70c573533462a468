"""The force-based press: the move along the tool axis that gives the target force within the
deflection limit, on skins with closed-form answers, and its tolerance to a 2 mm skin error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from facewash.contact.brush import brush_contact
from facewash.contact.press import LIMITED, NO_SKIN, OK, TOO_WEAK, apply_press, plan_press
from facewash.contact.shapes import slab_mesh, sphere_mesh
from facewash.contact.skin import skin_from_mesh
from facewash.robot.tool import ToolConfig
from facewash.robot.transforms import make_pose

TOOL = ToolConfig()


def _down(tilt: float = 0.0) -> np.ndarray:
    c, s = math.cos(tilt), math.sin(tilt)
    return np.diag([1.0, -1.0, -1.0]) @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


@pytest.fixture(scope="module")
def slab():
    return skin_from_mesh(*slab_mesh(), closed=True, source="slab")


def test_level_press_reaches_the_target_and_reports_the_tolerance(slab) -> None:
    X = make_pose(_down(), [0.0, 0.0, 0.005])[None]  # 5 mm above the skin
    pr = plan_press(X, slab, TOOL)
    assert pr.status[0] == OK
    assert pr.offset[0] == pytest.approx(0.007, abs=1e-7)  # 5 mm down + 2 mm for 1 N
    assert pr.force[0] == pytest.approx(1.0, rel=1e-6)
    assert pr.deepest[0] == pytest.approx(0.002, abs=1e-7)
    # the skin 2 mm nearer: 4 mm uniform -> 2 N; 2 mm farther: the brush just touches -> 0 N
    assert pr.force_near[0] == pytest.approx(2.0, rel=1e-5)
    assert pr.force_far[0] == pytest.approx(0.0, abs=1e-4)
    moved = apply_press(X, pr)
    assert brush_contact(moved, slab, TOOL).force[0] == pytest.approx(1.0, rel=1e-3)
    assert np.allclose(moved[0, :3, :3], X[0, :3, :3])


def test_tilted_press_is_placed_by_its_deepest_bristle(slab) -> None:
    """Tilted 35 deg the target would need the rim far beyond 4 mm: the limit binds, the
    deepest bristle is at 4 mm, and the force left is below the band (too tilted)."""
    X = make_pose(_down(math.radians(35)), [0.0, 0.0, 0.02])[None]
    pr = plan_press(X, slab, TOOL, ahead=0.04)
    assert pr.status[0] == TOO_WEAK
    assert pr.deepest[0] == pytest.approx(TOOL.bristle_max_deflection, abs=1e-7)
    moved = apply_press(X, pr)
    bc = brush_contact(moved, slab, TOOL)
    assert bc.max_compression[0] == pytest.approx(TOOL.bristle_max_deflection, abs=2e-6)
    assert bc.force[0] == pytest.approx(pr.force[0], rel=1e-3) and bc.force[0] < TOOL.force_min
    # a softer limit on a mild tilt: the band is reached at the limit (LIMITED, in band)
    tool = ToolConfig(bristle_max_deflection=0.004, force_target=2.0)
    X5 = make_pose(_down(math.radians(5)), [0.0, 0.0, 0.01])[None]
    pr5 = plan_press(X5, slab, tool)
    assert pr5.status[0] == LIMITED
    assert tool.force_min <= pr5.force[0] < tool.force_target


def test_nose_tip_bump_is_too_curved_for_one_newton() -> None:
    """A 10 mm-radius bump carries k * cap volume: at the 4 mm limit k pi 4^2 (10 - 4/3) mm^3
    = 0.17 N, below the 0.3 N band: reported, not pressed deeper."""
    skin = skin_from_mesh(*sphere_mesh(0.010), closed=True, source="bump")
    X = make_pose(_down(), [0.0, 0.0, 0.015])[None]
    pr = plan_press(X, skin, TOOL)
    assert pr.status[0] == TOO_WEAK
    want = TOOL.bristle_stiffness * math.pi * 0.004**2 * (0.010 - 0.004 / 3)
    assert pr.force[0] == pytest.approx(want, rel=0.02)
    # nothing in sight: no move, NO_SKIN
    far = plan_press(make_pose(_down(), [0.0, 0.0, 0.2])[None], skin, TOOL)
    assert far.status[0] == NO_SKIN and far.offset[0] == 0.0
