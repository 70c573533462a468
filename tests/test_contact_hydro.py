"""The bristle model against Drake's hydroelastic contact (a real MultibodyPlant with a
compliant-hydroelastic brush cylinder and a rigid skin mesh): where the pressure laws agree
(away from the rim) the forces agree; at the rim Drake's cylinder pressure vanishes, and the
bristle model evaluated with Drake's law agrees with Drake again."""

from __future__ import annotations

import math

import numpy as np
import pytest

from facewash.contact.brush import brush_contact
from facewash.contact.hydro import HydroRig, bristle_force_drake_law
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
    V, F = slab_mesh()
    return V, F, skin_from_mesh(V, F, True, "slab"), HydroRig(V, F, TOOL)


def test_flat_uniform_press_differs_only_by_the_rim_band(slab) -> None:
    V, F, skin, rig = slab
    X = make_pose(_down(), [0.0, 0.0, -0.002])
    bc = brush_contact(X, skin, TOOL)
    h = rig.force(X)
    assert h.area == pytest.approx(math.pi * TOOL.brush_radius**2, rel=0.01)
    np.testing.assert_allclose(h.force_B[:2], 0.0, atol=1e-6)  # straight up the plane normal
    # Drake's pressure ramps down over the outer 2 mm: 1 - delta / R = 0.9 of the bristles'
    assert h.normal == pytest.approx(bc.force[0] * (1 - 0.002 / TOOL.brush_radius), rel=0.01)
    assert h.normal == pytest.approx(bristle_force_drake_law(bc)[0], rel=0.005)


@pytest.mark.parametrize("tilt_deg", [20.0, 35.0])
def test_tilted_press_agrees_under_the_same_pressure_law(slab, tilt_deg) -> None:
    V, F, skin, rig = slab
    X = make_pose(_down(math.radians(tilt_deg)), [0.0, 0.0, -0.001])
    bc = brush_contact(X, skin, TOOL)
    h = rig.force(X)
    assert h.normal < 0.8 * bc.force[0]  # the deep side is the rim: Drake's weak spot
    assert h.normal == pytest.approx(bristle_force_drake_law(bc)[0], rel=0.02)
    # Drake pushes along the plane normal; its component along the brush axis is compared
    assert h.force_B[2] * math.cos(math.radians(tilt_deg)) == pytest.approx(h.normal, rel=1e-6)


def test_bump_away_from_the_rim_agrees_with_drake() -> None:
    V, F = sphere_mesh(0.010)
    skin = skin_from_mesh(V, F, True, "bump")
    rig = HydroRig(V, F, TOOL)
    X = make_pose(_down(), [0.0, 0.0, 0.010 - 0.003])  # 3 mm into a 10 mm sphere
    f = brush_contact(X, skin, TOOL).force[0]
    assert rig.force(X).normal == pytest.approx(f, rel=0.02)
    assert f == pytest.approx(
        TOOL.bristle_stiffness * math.pi * 0.003**2 * (0.010 - 0.001), rel=0.02
    )
    # lifted off: neither sees contact
    X2 = make_pose(_down(), [0.0, 0.0, 0.0105])
    assert rig.force(X2).normal == 0.0 and brush_contact(X2, skin, TOOL).force[0] == 0.0
