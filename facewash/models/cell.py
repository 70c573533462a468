"""The Drake model of the cleaning cell: RM65-6F + cleaning device + D435 + head.

This is the one scenario builder used by planning (collision queries, Drake IK), simulation
(rendering) and hardware. Frames: world {W} = base {B} (``base_link`` is welded to the world at
identity), flange {E} = ``link_6`` body frame, tool TCP {T} = frame ``tool_tcp`` at
``config.tool.X_ET()``, camera {C} = frame ``camera_optical`` at ``config.camera.X_EC`` (also the
body frame of the ``d435`` body, so an ``RgbdSensor`` can be attached to it with an identity
``X_PB``), head {H} = body frame of ``head`` welded at ``config.X_BH``.

Geometry (collision and visual share the shapes; see ``rm65_6f.urdf`` for the links):

- ``housing``: cylinder of ``ToolConfig.housing_radius`` from the flange face to the brush base;
- ``brush``: cylinder of ``brush_radius`` x ``brush_length`` whose far face is the TCP (the only
  geometry allowed to touch the person);
- ``camera``: the D435 case, a box of ``CameraMount.body_size`` whose front face contains the
  optical origin (the lens offset inside the real case is ignored: a few mm);
- ``head``: ``config.head_mesh`` (OBJ in {H}) or an ellipsoid stand-in. Drake answers distance
  queries against a Mesh with its *convex hull*. Near the face the hull lies outside the
  true surface, so link clearance to the hull is a lower bound of the true clearance
  (conservative). The brush-to-head distance against the hull is only a rough check of press
  depth, because concave spots (eye sockets, the sides of the nose) are filled in.
  Appearance: ``config.head_texture`` as the diffuse map; an OBJ that names its own ``mtllib``
  keeps its own materials (Drake gives them precedence and would ignore a texture property);
  otherwise a skin colour. The head carries render label ``int(cell.head_body.index())``.
  The OBJ must be in metres in {H} (the shipped canonical_face_model.obj is in centimetres).

The plant is finalized here. Use ``head_only_filter`` to keep only the head-vs-arm pairs that
matter for clearance queries.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    Box,
    CollisionFilterDeclaration,
    Cylinder,
    Ellipsoid,
    GeometryId,
    GeometryInstance,
    GeometrySet,
    IllustrationProperties,
    Mesh,
    PerceptionProperties,
    ProximityProperties,
    RenderLabel,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    CoulombFriction,
    MultibodyPlant,
)
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    Frame,
    ModelInstanceIndex,
    RigidBody,
    SpatialInertia,
    UnitInertia,
)
from pydrake.systems.framework import Context, Diagram, DiagramBuilder

from facewash.models.cell_config import CellConfig
from facewash.robot.rm65 import JOINT_NAMES, LINK_NAMES
from facewash.robot.transforms import is_rigid, make_pose

__all__ = [
    "CellModelError",
    "Cell",
    "CellDiagram",
    "urdf_path",
    "add_cell",
    "build_cell",
    "head_only_filter",
    "ARM_ROLES",
    "CLEARANCE_ROLES",
]

# Masses (kg) of the welded add-ons; only used by dynamics (gravity torques). The D435 case is
# 72 g (Intel datasheet); the device housing + brush + motor is an estimate.
DEVICE_MASS = 0.25
CAMERA_MASS = 0.072

# Geometry roles reported by ``Cell.roles``.
ARM_ROLES: tuple[str, ...] = LINK_NAMES
CLEARANCE_ROLES: tuple[str, ...] = LINK_NAMES + ("housing", "camera")


SKIN = Rgba(0.87, 0.72, 0.62, 1.0)  # head colour when no texture / materials are given


def _obj_has_materials(path: Path) -> bool:
    """True if the OBJ file names a material library (``mtllib``)."""
    with open(path, encoding="utf-8", errors="replace") as f:
        return any(line.lstrip().startswith("mtllib") for line in f)


class CellModelError(ValueError):
    """The cell configuration cannot be turned into a Drake model (names the field)."""


def urdf_path() -> Path:
    """Path of the packaged RM65-6F URDF (``facewash/models/rm65_6f.urdf``)."""
    return Path(str(resources.files("facewash.models").joinpath("rm65_6f.urdf")))


@dataclass
class Cell:
    """Handles into a finalized cell plant (all frames belong to ``plant``).

    ``roles`` maps every collision ``GeometryId`` to its role: ``base_link``, ``link_1`` ..
    ``link_6``, ``housing``, ``brush``, ``camera`` or ``head``; ``visual_roles`` likewise for the
    illustration/perception geometries.
    """

    plant: MultibodyPlant
    scene_graph: SceneGraph
    config: CellConfig
    arm: ModelInstanceIndex
    device: ModelInstanceIndex
    head_instance: ModelInstanceIndex
    base_frame: Frame
    flange_frame: Frame
    tool_frame: Frame
    camera_frame: Frame
    head_frame: Frame
    device_body: RigidBody
    camera_body: RigidBody
    head_body: RigidBody
    roles: dict[GeometryId, str] = field(default_factory=dict)
    visual_roles: dict[GeometryId, str] = field(default_factory=dict)

    def ids(self, *role_names: str) -> list[GeometryId]:
        """Collision geometry ids whose role is one of ``role_names``."""
        return [g for g, r in self.roles.items() if r in role_names]

    def set_q(self, plant_context: Context, q: np.ndarray) -> None:
        """Write the six arm joint angles ``q`` (rad) into ``plant_context``."""
        self.plant.SetPositions(plant_context, self.arm, np.asarray(q, dtype=float))


@dataclass
class CellDiagram:
    """A built diagram holding just the cell, with one context ready for queries."""

    diagram: Diagram
    context: Context
    plant_context: Context
    scene_graph_context: Context
    cell: Cell

    @property
    def plant(self) -> MultibodyPlant:
        return self.cell.plant

    @property
    def scene_graph(self) -> SceneGraph:
        return self.cell.scene_graph

    def query_object(self):
        """The SceneGraph ``QueryObject`` for the current context."""
        return self.scene_graph.get_query_output_port().Eval(self.scene_graph_context)


def _proximity() -> ProximityProperties:
    props = ProximityProperties()
    # Point-contact material; only matters if someone steps a discrete plant with contact.
    props.AddProperty("material", "coulomb_friction", CoulombFriction(0.5, 0.5))
    return props


def _register(
    plant: MultibodyPlant,
    body: RigidBody,
    X_BG: np.ndarray,
    shape,
    name: str,
    rgba: tuple[float, float, float, float],
) -> tuple[GeometryId, GeometryId]:
    """Register collision + visual (illustration and perception) geometry on ``body``."""
    X = RigidTransform(X_BG)
    gid = plant.RegisterCollisionGeometry(body, X, shape, name, _proximity())
    vid = plant.RegisterVisualGeometry(body, X, shape, name + "_visual", np.asarray(rgba))
    return gid, vid


def _check_config(config: CellConfig) -> None:
    if not is_rigid(np.asarray(config.X_BH)):
        raise CellModelError("CellConfig.X_BH is not a rigid 4x4 transform")
    if not is_rigid(np.asarray(config.camera.X_EC)):
        raise CellModelError("CellConfig.camera.X_EC is not a rigid 4x4 transform")
    if config.head_mesh is not None:
        p = Path(config.head_mesh)
        if not p.is_file():
            raise CellModelError(f"CellConfig.head_mesh: no such file {p}")
        if p.suffix.lower() != ".obj":
            raise CellModelError(f"CellConfig.head_mesh: {p} is not an OBJ file")
    else:
        a = np.asarray(config.head_ellipsoid, dtype=float)
        if a.shape != (3,) or not np.all(a > 0.0):
            raise CellModelError(
                f"CellConfig.head_ellipsoid={config.head_ellipsoid} must be 3 positive semi-axes"
            )
    if config.head_texture is not None and not Path(config.head_texture).is_file():
        raise CellModelError(f"CellConfig.head_texture: no such file {config.head_texture}")
    size = np.asarray(config.camera.body_size, dtype=float)
    if size.shape != (3,) or not np.all(size > 0.0):
        raise CellModelError(f"CellConfig.camera.body_size={config.camera.body_size} invalid")


@dataclass
class _Device:
    """The welded add-ons of the flange: the cleaning device and D435 bodies (model instance
    ``end_device``) and the TCP and camera frames."""

    instance: ModelInstanceIndex
    device_body: RigidBody
    camera_body: RigidBody
    tool_frame: Frame
    camera_frame: Frame


def _plant_for(
    builder: DiagramBuilder,
    plant: MultibodyPlant | None,
    scene_graph: SceneGraph | None,
    time_step: float,
) -> tuple[MultibodyPlant, SceneGraph]:
    """A new plant + scene graph in ``builder``, or the given unfinalized pair."""
    if plant is None:
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    elif scene_graph is None:
        raise CellModelError("add_cell: pass the scene_graph the given plant is registered with")
    if plant.is_finalized():
        raise CellModelError("add_cell: the given plant is already finalized")
    return plant, scene_graph


def _add_device(plant: MultibodyPlant, config: CellConfig, flange: Frame) -> _Device:
    """Weld the device body (its frame is {E}; COM at the housing middle) and the D435 body
    (its frame is {C}) to the flange; add the ``tool_tcp`` and ``camera_optical`` frames."""
    tool = config.tool
    device = plant.AddModelInstance("end_device")
    I_dev = UnitInertia.SolidCylinder(tool.housing_radius, tool.tool_length, [0.0, 0.0, 1.0])
    device_body = plant.AddRigidBody(
        "device",
        device,
        SpatialInertia(
            DEVICE_MASS,
            [0.0, 0.0, tool.tool_length / 2],
            I_dev.ShiftFromCenterOfMass([0.0, 0.0, -tool.tool_length / 2]),
        ),
    )
    plant.WeldFrames(flange, device_body.body_frame(), RigidTransform())
    X_EC = np.asarray(config.camera.X_EC, dtype=float)
    sx, sy, sz = (float(v) for v in config.camera.body_size)
    camera_body = plant.AddRigidBody(
        "d435",
        device,
        SpatialInertia.SolidBoxWithMass(CAMERA_MASS, sx, sy, sz),
    )
    plant.WeldFrames(flange, camera_body.body_frame(), RigidTransform(X_EC))
    tool_frame = plant.AddFrame(FixedOffsetFrame("tool_tcp", flange, RigidTransform(tool.X_ET())))
    camera_frame = plant.AddFrame(FixedOffsetFrame("camera_optical", flange, RigidTransform(X_EC)))
    return _Device(device, device_body, camera_body, tool_frame, camera_frame)


def _register_device_geometry(
    plant: MultibodyPlant,
    dev: _Device,
    config: CellConfig,
    roles: dict[GeometryId, str],
    visual_roles: dict[GeometryId, str],
) -> None:
    """The housing, brush and D435 case shapes (collision + visual), filed in the roles."""
    tool = config.tool
    sz = float(config.camera.body_size[2])
    hl = tool.housing_length
    shapes = [
        # Housing: flange face -> brush base (z in [0, housing_length]).
        (
            dev.device_body,
            make_pose(p=[0.0, 0.0, hl / 2]),
            Cylinder(tool.housing_radius, hl),
            "housing",
            (0.25, 0.3, 0.35, 1.0),
        ),
        # Brush: brush base -> brush face = TCP (z in [housing_length, tool_length]).
        (
            dev.device_body,
            make_pose(p=[0.0, 0.0, hl + tool.brush_length / 2]),
            Cylinder(tool.brush_radius, tool.brush_length),
            "brush",
            (0.95, 0.95, 0.85, 1.0),
        ),
        # D435 case: front face through the optical origin, case behind it along -z_C.
        (
            dev.camera_body,
            make_pose(p=[0.0, 0.0, -sz / 2]),
            Box(*(float(v) for v in config.camera.body_size)),
            "camera",
            (0.15, 0.15, 0.15, 1.0),
        ),
    ]
    for body, X_BG, shape, name, rgba in shapes:
        gid, vid = _register(plant, body, X_BG, shape, name, rgba)
        roles[gid], visual_roles[vid] = name, name


def _head_visual(config: CellConfig, head_body: RigidBody, shape) -> GeometryInstance:
    """The head's visual geometry: ``head_texture`` (diffuse map) if given; else the OBJ's own
    materials if it names an .mtl (Drake ignores, with a warning, phong properties on such
    meshes); else skin. Carries render label ``int(head_body.index())``."""
    illus = IllustrationProperties()
    percep = PerceptionProperties()
    percep.AddProperty("label", "id", RenderLabel(int(head_body.index())))
    # Only set what Drake will use, so users see no "ignored property" warnings: an OBJ with
    # its own .mtl keeps it in every role; a diffuse map is honoured only by the perception role.
    has_mtl = config.head_mesh is not None and _obj_has_materials(Path(config.head_mesh))
    if not has_mtl:
        illus.AddProperty("phong", "diffuse", SKIN)
        if config.head_texture is not None:
            tex = str(Path(config.head_texture).resolve())
            percep.AddProperty("phong", "diffuse_map", tex)
        else:
            percep.AddProperty("phong", "diffuse", SKIN)
    head_visual = GeometryInstance(RigidTransform(), shape, "head_visual")
    head_visual.set_illustration_properties(illus)
    head_visual.set_perception_properties(percep)
    return head_visual


def _register_head_geometry(
    plant: MultibodyPlant,
    head_body: RigidBody,
    config: CellConfig,
    roles: dict[GeometryId, str],
    visual_roles: dict[GeometryId, str],
) -> None:
    """The head shape (``head_mesh`` OBJ or the ellipsoid) for collision and appearance."""
    if config.head_mesh is not None:
        head_shape = Mesh(str(Path(config.head_mesh).resolve()), 1.0)
    else:
        head_shape = Ellipsoid(*(float(v) for v in config.head_ellipsoid))
    gid = plant.RegisterCollisionGeometry(
        head_body, RigidTransform(), head_shape, "head", _proximity()
    )
    roles[gid] = "head"
    vid = plant.RegisterVisualGeometry(head_body, _head_visual(config, head_body, head_shape))
    visual_roles[vid] = "head"


def _file_link_roles(
    plant: MultibodyPlant,
    arm: ModelInstanceIndex,
    roles: dict[GeometryId, str],
    visual_roles: dict[GeometryId, str],
) -> None:
    """File the URDF link geometries under their link names."""
    for name in LINK_NAMES:
        body = plant.GetBodyByName(name, arm)
        for g in plant.GetCollisionGeometriesForBody(body):
            roles[g] = name
        for g in plant.GetVisualGeometriesForBody(body):
            visual_roles[g] = name


def add_cell(
    builder: DiagramBuilder,
    config: CellConfig,
    plant: MultibodyPlant | None = None,
    scene_graph: SceneGraph | None = None,
    time_step: float = 0.0,
) -> Cell:
    """Add the cell to ``builder`` and finalize the plant.

    If ``plant`` is None a new ``MultibodyPlant(time_step)`` + ``SceneGraph`` pair is added with
    ``AddMultibodyPlantSceneGraph`` (plant geometry poses connected). Otherwise ``plant`` (not yet
    finalized, already registered with ``scene_graph``, both already in ``builder``) is used:
    that way a caller can leave ``plant.get_geometry_pose_output_port()`` unconnected and drive
    the poses with ``MultibodyPositionToGeometryPose`` instead. Returns the :class:`Cell`.
    """
    _check_config(config)
    plant, scene_graph = _plant_for(builder, plant, scene_graph, time_step)
    # The arm from the URDF, its base welded to the world at identity.
    (arm,) = Parser(plant).AddModels(str(urdf_path()))
    base = plant.GetFrameByName("base_link", arm)
    plant.WeldFrames(plant.world_frame(), base, RigidTransform())
    flange = plant.GetBodyByName("link_6", arm).body_frame()
    # The cleaning device and the camera on the flange.
    dev = _add_device(plant, config, flange)
    # The head, welded at X_BH.
    head_instance = plant.AddModelInstance("head")
    head_body = plant.AddRigidBody(
        "head", head_instance, SpatialInertia.SolidSphereWithMass(4.5, 0.09)
    )
    plant.WeldFrames(plant.world_frame(), head_body.body_frame(), RigidTransform(config.X_BH))
    # Their geometry (collision + visual), then finalize and file the arm's own.
    roles: dict[GeometryId, str] = {}
    visual_roles: dict[GeometryId, str] = {}
    _register_device_geometry(plant, dev, config, roles, visual_roles)
    _register_head_geometry(plant, head_body, config, roles, visual_roles)
    plant.Finalize()
    _file_link_roles(plant, arm, roles, visual_roles)
    return Cell(
        plant=plant,
        scene_graph=scene_graph,
        config=config,
        arm=arm,
        device=dev.instance,
        head_instance=head_instance,
        base_frame=base,
        flange_frame=flange,
        tool_frame=dev.tool_frame,
        camera_frame=dev.camera_frame,
        head_frame=head_body.body_frame(),
        device_body=dev.device_body,
        camera_body=dev.camera_body,
        head_body=head_body,
        roles=roles,
        visual_roles=visual_roles,
    )


def head_only_filter(cell: Cell, include_brush: bool = False) -> CollisionFilterDeclaration:
    """A filter declaration that leaves only head-vs-(links, housing, camera) pairs.

    With ``include_brush`` the brush-head pair stays unfiltered too. Apply it to the model with
    ``scene_graph.collision_filter_manager().Apply(decl)`` or to one context with
    ``scene_graph.collision_filter_manager(sg_context).Apply(decl)``.
    """
    keep = list(CLEARANCE_ROLES) + (["brush"] if include_brush else [])
    others = GeometrySet([g for g, r in cell.roles.items() if r != "head"])
    heads = GeometrySet(cell.ids("head"))
    dropped = GeometrySet([g for g, r in cell.roles.items() if r not in keep and r != "head"])
    return CollisionFilterDeclaration().ExcludeWithin(others).ExcludeBetween(heads, dropped)


def build_cell(
    config: CellConfig, head_only: bool = True, include_brush: bool = False
) -> CellDiagram:
    """Build a diagram holding only the cell, with a default context for queries.

    With ``head_only`` (default) the context's collision filter leaves only the head vs.
    links/housing/camera pairs (plus brush-head if ``include_brush``); otherwise the plant's
    default filters apply (adjacent bodies filtered, everything else checked).
    """
    builder = DiagramBuilder()
    cell = add_cell(builder, config)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = cell.plant.GetMyMutableContextFromRoot(context)
    sg_context = cell.scene_graph.GetMyMutableContextFromRoot(context)
    if head_only:
        cell.scene_graph.collision_filter_manager(sg_context).Apply(
            head_only_filter(cell, include_brush=include_brush)
        )
    return CellDiagram(
        diagram=diagram,
        context=context,
        plant_context=plant_context,
        scene_graph_context=sg_context,
        cell=cell,
    )


def joint_names() -> tuple[str, ...]:
    """The arm joint names in ``q`` order (``joint_1`` .. ``joint_6``)."""
    return JOINT_NAMES
