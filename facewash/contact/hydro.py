"""The cross-check of the bristle model against Drake's hydroelastic contact.

A :class:`HydroRig` is a continuous ``MultibodyPlant`` (hydroelastic contact model) with the
skin anchored as a rigid-hydroelastic ``Mesh`` (an OBJ surface) and the brush as a free body
carrying a compliant-hydroelastic ``Cylinder`` (``AddCompliantHydroelasticProperties``) of
the brush radius ``R`` and length ``2 R``, its far face at the TCP. At a brush pose the plant's
contact results give Drake's force (no velocity, so no Hunt-Crossley dissipation: the elastic
force alone).

Drake's compliant cylinder has the pressure ``p = E * e`` with ``e`` the distance to the
cylinder's boundary over ``min(R, length / 2) = R``. With ``E = k R`` (``k`` the bristle
stiffness, N/m^3) a point of skin ``c`` behind the brush face, far from the rim, is pressed
with ``k c``: the bristle model's pressure. They differ by design near the rim: there the
distance to the boundary is the distance to the side wall, ``R - r``, smaller than the
compression ``c``, so Drake's pressure falls to zero at the rim where the bristles push fully.
:func:`bristle_force_drake_law` evaluates the bristle model with that law (``k min(c, R - r,
2R - c)``) to show that this, not the geometry, is where they part. Units: m, N; {B}.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Cylinder,
    Mesh,
    ProximityProperties,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    ContactModel,
    CoulombFriction,
)
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.framework import DiagramBuilder

from facewash.contact.brush import BrushContact
from facewash.robot.tool import ToolConfig

__all__ = ["HydroRig", "HydroForce", "write_obj_surface", "bristle_force_drake_law"]


def write_obj_surface(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """Write a triangle surface (vertices (V,3) m, faces (F,3) CCW from outside) as OBJ."""
    path = Path(path)
    with open(path, "w", encoding="utf-8") as f:
        for v in np.asarray(vertices, dtype=float):
            f.write(f"v {v[0]:.9g} {v[1]:.9g} {v[2]:.9g}\n")
        for t in np.asarray(faces, dtype=np.int64) + 1:
            f.write(f"f {t[0]} {t[1]} {t[2]}\n")
    return path


@dataclass(frozen=True)
class HydroForce:
    """Drake's answer at one brush pose: ``force_B`` (3,) N the force of the skin on the brush
    in {B}; ``normal`` N its component along -z_T (what pushes the brush back, >= 0 in
    contact); ``area`` m^2 of the contact surface (0: no contact)."""

    force_B: np.ndarray
    normal: float
    area: float


class HydroRig:
    """A brush against one rigid skin mesh in Drake (see the module docstring).

    ``vertices``/``faces``: the skin surface in {B} (m); ``tool``: the brush (radius,
    stiffness); ``resolution`` (m): the compliant cylinder's tetrahedral resolution hint."""

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        tool: ToolConfig | None = None,
        resolution: float = 0.001,
    ) -> None:
        self.tool = tool or ToolConfig()
        R = self.tool.brush_radius
        self._tmp = tempfile.TemporaryDirectory(prefix="facewash_hydro_")
        obj = write_obj_surface(Path(self._tmp.name) / "skin.obj", vertices, faces)
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        rigid = ProximityProperties()
        AddContactMaterial(0.0, None, CoulombFriction(0.0, 0.0), rigid)
        AddRigidHydroelasticProperties(resolution, rigid)
        plant.RegisterCollisionGeometry(
            plant.world_body(), RigidTransform(), Mesh(str(obj)), "skin", rigid
        )
        inertia = SpatialInertia(0.1, np.zeros(3), UnitInertia.SolidCylinder(R, 2 * R, [0, 0, 1]))
        self.body = plant.AddRigidBody("brush", inertia)
        soft = ProximityProperties()
        AddContactMaterial(0.0, None, CoulombFriction(0.0, 0.0), soft)
        AddCompliantHydroelasticProperties(resolution, self.tool.bristle_stiffness * R, soft)
        plant.RegisterCollisionGeometry(
            self.body, RigidTransform([0.0, 0.0, -R]), Cylinder(R, 2 * R), "brush", soft
        )
        plant.set_contact_model(ContactModel.kHydroelastic)
        plant.Finalize()
        self.plant = plant
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)

    def force(self, X_BT: np.ndarray) -> HydroForce:
        """Drake's hydroelastic force on the brush at tool pose ``X_BT`` (4x4, {B})."""
        X = np.asarray(X_BT, dtype=float)
        self.plant.SetFreeBodyPose(self.plant_context, self.body, RigidTransform(X))
        results = self.plant.get_contact_results_output_port().Eval(self.plant_context)
        F = np.zeros(3)
        area = 0.0
        brush = self.body.index()
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surf = info.contact_surface()
            f = info.F_Ac_W().translational()
            # F_Ac_W acts on the body of geometry M; flip if the brush is N's body.
            inspector = (
                self.plant.get_geometry_query_input_port().Eval(self.plant_context).inspector()
            )
            body_M = self.plant.GetBodyFromFrameId(inspector.GetFrameId(surf.id_M()))
            F += f if body_M.index() == brush else -f
            area += float(surf.total_area())
        return HydroForce(F, float(-F @ X[:3, 2]), area)


def bristle_force_drake_law(bc: BrushContact) -> np.ndarray:
    """(N,) N: the bristle model's force with Drake's compliant-cylinder pressure law,
    ``k * min(c, R - r, 2R - c)`` per bristle (``c`` its compression, ``r`` its distance from
    the axis): the same contact geometry, only the pressure law changed."""
    R = bc.grid.radius
    r = np.hypot(bc.grid.xy[:, 0], bc.grid.xy[:, 1])
    c = bc.compression
    e = np.minimum(np.minimum(c, np.clip(R - r, 0.0, None)[None, :]), np.clip(2 * R - c, 0, None))
    return e @ (bc.stiffness * bc.grid.area)
