"""The shelfpick station: the simulated world as one Drake Diagram with named ports.

``build_station(plant_config=..., camera=..., X_WShelf=..., robot=..., bin_contents=...,
ordered_place=...)`` (the configs it needs, not a whole scenario) assembles the MultibodyPlant +
SceneGraph (shelf welded at ``X_WShelf``, the items in their bins, the humanoid, a floor and the
ordered-place tote),
a VTK renderer, the humanoid's head RGB-D camera (an ``RgbdSensor`` on the head camera frame) and,
when a Meshcat is given, a ``MeshcatVisualizer``.
The world itself (plant, renderer, shelf, items, humanoid, floor, tote) is added by
:func:`shelfpick.systems.world.add_world`, which the dataset renderer shares.

Exported ports (the same names a hardware station would use):

* inputs: ``humanoid_desired_state`` (the humanoid's PD set point ``[q_d, v_d]`` per actuator, see
  :func:`humanoid_desired_state`; the plant's PD controllers are disarmed until it has a value),
  ``humanoid_actuation`` (feedforward torques per actuator; zero when not fixed);
* outputs: ``color_image`` (ImageRgba8U), ``depth_image`` (ImageDepth32F, meters),
  ``label_image`` (ImageLabel16I, raw render labels), ``catalog_label_image`` (ImageLabel16I,
  catalog ids 0..39: 0 everywhere but on items), ``X_WC`` (RigidTransform, the camera's pose),
  ``humanoid_state`` (the humanoid's ``[q, v]``), ``plant_state`` (for measurement code only), and
  ``query_object``.

The camera renders synchronously whenever an image port is evaluated; ``camera.fps``,
``capture_offset`` and ``output_delay`` of the CameraConfig are left to the consumers
that sample it (frame gating).

Initial conditions live in the plant's defaults: items' free-body poses (given or sampled with the
random seed) and the humanoid's nominal posture, so ``diagram.CreateDefaultContext()`` is the
starting state.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    MakeRenderEngineVtk,
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    RenderEngineVtkParams,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import (
    Context,
    Diagram,
    DiagramBuilder,
    LeafSystem,
)
from pydrake.systems.sensors import CameraConfig, ImageLabel16I, RgbdSensor

from shelfpick.models import humanoid as humanoid_model
from shelfpick.models.items import ITEM_BODY_NAME, item_box_corners_W
from shelfpick.models.render_labels import catalog_label_image
from shelfpick.models.scene_config import ItemPlacement, OrderedPlace, RobotStance
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.systems.world import add_world, place_items

EXPORTED_INPUTS = ("humanoid_desired_state", "humanoid_actuation")
EXPORTED_OUTPUTS = (
    "color_image",
    "depth_image",
    "label_image",
    "catalog_label_image",
    "X_WC",
    "humanoid_state",
    "plant_state",
    "query_object",
)


@dataclasses.dataclass
class Station:
    """The built station and handles into it.

    Attributes:
        diagram: The station diagram (ports named as in the module docstring).
        plant: Its MultibodyPlant (named ``plant``).
        scene_graph: Its SceneGraph (named ``scene_graph``).
        humanoid: The humanoid's model instance.
        shelf: The shelf's model instance.
        items: Item instance name -> model instance, in scenario order.
        item_names: Item instance name -> catalog item name.
        item_bins: Item instance name -> the bin it was put in.
        camera: The head camera's RgbdSensor.
        meshcat: The Meshcat the station draws into, or None.
        meshcat_visualizer: Its MeshcatVisualizer, or None.
        X_WShelf: The shelf's pose.
        robot: Where the humanoid stands.
        initial_item_poses: Item instance name -> its initial pose ``X_WItem``.
    """

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    humanoid: ModelInstanceIndex
    shelf: ModelInstanceIndex
    items: dict[str, ModelInstanceIndex]
    item_names: dict[str, str]
    item_bins: dict[str, str]
    camera: RgbdSensor
    meshcat: Meshcat | None
    meshcat_visualizer: MeshcatVisualizer | None
    X_WShelf: RigidTransform
    robot: RobotStance
    initial_item_poses: dict[str, RigidTransform]

    input_port_names: tuple[str, ...] = EXPORTED_INPUTS
    output_port_names: tuple[str, ...] = EXPORTED_OUTPUTS

    def plant_context(self, diagram_context: Context) -> Context:
        """Returns the plant's context inside ``diagram_context``."""
        return self.plant.GetMyContextFromRoot(diagram_context)

    def item_body(self, instance_name: str):
        """Returns the body of item instance ``instance_name``."""
        return self.plant.GetBodyByName(ITEM_BODY_NAME, self.items[instance_name])

    def item_instance_name(self, item: str, bin_name: str) -> str:
        """The instance name of catalog item ``item`` in ``bin_name`` (KeyError when absent)."""
        for name, item_bin in self.item_bins.items():
            if item_bin == bin_name and self.item_names[name] == item:
                return name
        raise KeyError(f"no {item!r} in {bin_name!r}: the station holds {self.item_names}")


class CatalogLabelImage(LeafSystem):
    """Converts a raw render-label image to catalog ids (0 background, 1..39 items).

    Input ``label_image`` (ImageLabel16I); output ``catalog_label_image`` (ImageLabel16I of the
    same size): robot, shelf, floor, empty and don't-care pixels become 0.
    """

    def __init__(self):
        super().__init__()
        self.DeclareAbstractInputPort("label_image", _abstract_label_image())
        self.DeclareAbstractOutputPort(
            "catalog_label_image", _abstract_label_image, self._calc_catalog_label_image
        )

    def _calc_catalog_label_image(self, context: Context, output) -> None:
        render_labels = self.get_input_port().Eval(context)
        catalog = catalog_label_image(np.squeeze(render_labels.data, axis=2))
        image = ImageLabel16I(render_labels.width(), render_labels.height())
        image.mutable_data[:, :, 0] = catalog
        output.set_value(image)


def _abstract_label_image():
    return AbstractValue.Make(ImageLabel16I())


def build_station(
    *,
    plant_config: MultibodyPlantConfig,
    camera: CameraConfig,
    X_WShelf: RigidTransform,
    robot: RobotStance,
    bin_contents: dict[str, list[ItemPlacement]],
    ordered_place: OrderedPlace,
    random_seed: int = 0,
    meshcat: Meshcat | None = None,
    meshcat_publish_period_s: float = 1.0 / 32.0,
) -> Station:
    """Builds the station diagram: plant, shelf, items, humanoid, tote, head camera.

    Args:
        plant_config: The MultibodyPlant settings (discrete: the humanoid's PD needs it).
        camera: The head RGB-D camera (on the humanoid's head camera frame, offset by ``X_PB``).
        X_WShelf: The shelf's pose in world.
        robot: Where the humanoid stands.
        bin_contents: Bin name -> its items (given poses, or dropped from a seeded draw).
        ordered_place: The tote.
        random_seed: Seeds the drop poses of the items without a given pose.
        meshcat: When given, a MeshcatVisualizer (illustration role) draws into it.
        meshcat_publish_period_s: Its publish period.

    Returns:
        The Station.
    """
    builder = DiagramBuilder()
    world = add_world(
        builder,
        plant_config=plant_config,
        renderer_name=camera.renderer_name,
        render_engine=_make_render_engine(camera),
        X_WShelf=X_WShelf,
        placed_items=place_items(bin_contents, random_seed, X_WShelf),
        robot=robot,
        ordered_place=ordered_place,
    )
    plant, scene_graph, humanoid = world.plant, world.scene_graph, world.humanoid

    sensor = _add_head_camera(builder, plant, scene_graph, humanoid, camera)
    _export_ports(builder, plant, scene_graph, humanoid, sensor)
    meshcat_visualizer = None
    if meshcat is not None:
        meshcat_visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(
                role=Role.kIllustration, publish_period=meshcat_publish_period_s, prefix="station"
            ),
        )

    diagram = builder.Build()
    diagram.set_name("shelfpick_station")
    return Station(
        diagram=diagram,
        plant=plant,
        scene_graph=scene_graph,
        humanoid=humanoid,
        shelf=world.shelf,
        items=world.items,
        item_names=world.item_names,
        item_bins=world.item_bins,
        camera=sensor,
        meshcat=meshcat,
        meshcat_visualizer=meshcat_visualizer,
        X_WShelf=X_WShelf,
        robot=robot,
        initial_item_poses=world.initial_item_poses,
    )


def _export_ports(builder, plant, scene_graph, humanoid, camera: RgbdSensor) -> None:
    catalog_labels = builder.AddNamedSystem("catalog_label_image", CatalogLabelImage())
    builder.Connect(camera.label_image_output_port(), catalog_labels.get_input_port())
    builder.ExportInput(plant.get_desired_state_input_port(humanoid), "humanoid_desired_state")
    builder.ExportInput(plant.get_actuation_input_port(humanoid), "humanoid_actuation")
    builder.ExportOutput(camera.color_image_output_port(), "color_image")
    builder.ExportOutput(camera.depth_image_32F_output_port(), "depth_image")
    builder.ExportOutput(camera.label_image_output_port(), "label_image")
    builder.ExportOutput(catalog_labels.get_output_port(), "catalog_label_image")
    builder.ExportOutput(camera.body_pose_in_world_output_port(), "X_WC")
    builder.ExportOutput(plant.get_state_output_port(humanoid), "humanoid_state")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")


# ---- the humanoid's set point --------------------------------------------------------------------


def humanoid_desired_state(
    plant: MultibodyPlant, humanoid: ModelInstanceIndex, q_humanoid: np.ndarray
) -> np.ndarray:
    """Returns the ``desired_state`` vector ``[q_d, v_d = 0]`` that holds posture ``q_humanoid``.

    Args:
        plant: The finalized plant.
        humanoid: The humanoid's instance.
        q_humanoid: The instance's positions (``plant.GetPositions(context, humanoid)`` order).

    Raises:
        ValueError: when ``q_humanoid`` has the wrong size.
    """
    q_humanoid = np.asarray(q_humanoid, dtype=float)
    if q_humanoid.shape != (plant.num_positions(humanoid),):
        raise ValueError(
            f"q_humanoid must have shape ({plant.num_positions(humanoid)},), got "
            f"{q_humanoid.shape}"
        )
    return humanoid_model.desired_state_from_positions(plant, humanoid, q_humanoid)


def fix_humanoid_posture(station: Station, diagram_context: Context, q_humanoid: np.ndarray):
    """Fixes the station's ``humanoid_desired_state`` input so the PD holds ``q_humanoid``."""
    station.diagram.GetInputPort("humanoid_desired_state").FixValue(
        diagram_context, humanoid_desired_state(station.plant, station.humanoid, q_humanoid)
    )


def head_positions_looking_at(
    station: Station,
    q_humanoid: np.ndarray,
    p_WTarget: np.ndarray,
    iterations: int = 8,
) -> np.ndarray:
    """Returns ``q_humanoid`` with the head panned/tilted so the camera's optical axis hits a point.

    A few fixed-point steps on the camera's view of the point: the pan and tilt axes sit near the
    camera, so each step nearly removes the remaining angle.

    Args:
        station: The station (its plant is used on a scratch context).
        q_humanoid: The humanoid's positions; only the head joints change.
        p_WTarget: (3,) the point to look at, in world.
        iterations: Fixed-point steps.
    """
    plant = station.plant
    context = plant.CreateDefaultContext()
    q = np.array(q_humanoid, dtype=float)
    pan_joint = plant.GetJointByName(humanoid_model.HEAD_JOINTS[0], station.humanoid)
    tilt_joint = plant.GetJointByName(humanoid_model.HEAD_JOINTS[1], station.humanoid)
    camera_frame = plant.GetFrameByName(humanoid_model.CAMERA_FRAME, station.humanoid)
    p_WTarget = np.asarray(p_WTarget, dtype=float).reshape(3)
    for _ in range(iterations):
        plant.SetPositions(context, station.humanoid, q)
        X_WC = camera_frame.CalcPoseInWorld(context)
        p_CTarget = X_WC.inverse() @ p_WTarget
        # Camera axes: +z forward, +x right, +y down; positive tilt looks down, positive pan turns
        # the gaze to the left (about +z of the head), i.e. toward image -x.
        pan = pan_joint.get_angle(context) - np.arctan2(p_CTarget[0], p_CTarget[2])
        tilt = tilt_joint.get_angle(context) + np.arctan2(p_CTarget[1], p_CTarget[2])
        pan_joint.set_angle(context, _clamp_to_limits(pan_joint, pan))
        tilt_joint.set_angle(context, _clamp_to_limits(tilt_joint, tilt))
        q = plant.GetPositions(context, station.humanoid)
    return q


def _clamp_to_limits(joint, value: float) -> float:
    return float(np.clip(value, joint.position_lower_limits()[0], joint.position_upper_limits()[0]))


def nominal_humanoid_positions(station: Station) -> np.ndarray:
    """Returns the humanoid's nominal posture at the station's standing point."""
    return humanoid_model.nominal_positions(
        station.plant, station.humanoid, base_xy_yaw=station.robot.base_xy_yaw()
    )


# ---- item bookkeeping ----------------------------------------------------------------------------


def item_inside_bin(
    station: Station, plant_context: Context, instance_name: str, tolerance_m: float = 0.01
) -> bool:
    """Returns whether the item's bounding box lies inside its bin's free box (within tolerance).

    This reads the true pose from the plant: measurement code only.
    """
    X_WItem = station.plant.EvalBodyPoseInWorld(plant_context, station.item_body(instance_name))
    corners_W = item_box_corners_W(station.item_names[instance_name], X_WItem)
    bin_box_W = bin_inner_box_W(station.item_bins[instance_name], station.X_WShelf)
    return bool(np.all(bin_box_W.contains(corners_W, margin_m=-tolerance_m)))


def item_speed_m_per_s(station: Station, plant_context: Context, instance_name: str) -> float:
    """Returns the translational speed of the item's body (measurement code only)."""
    V_WItem = station.plant.EvalBodySpatialVelocityInWorld(
        plant_context, station.item_body(instance_name)
    )
    return float(np.linalg.norm(V_WItem.translational()))


# ---- builders ------------------------------------------------------------------------------------


def _make_render_engine(camera: CameraConfig):
    renderer_class = camera.renderer_class
    if isinstance(renderer_class, RenderEngineVtkParams):
        params = renderer_class
    else:
        params = RenderEngineVtkParams()
        params.default_clear_color = camera.background.rgba[:3]
    return MakeRenderEngineVtk(params)


def _add_head_camera(
    builder: DiagramBuilder,
    plant: MultibodyPlant,
    scene_graph: SceneGraph,
    humanoid: ModelInstanceIndex,
    config: CameraConfig,
) -> RgbdSensor:
    """Adds the RgbdSensor on the head camera frame's body, configured from ``config``.

    ``ApplyCameraConfig`` is not used because it also wires LCM publishers; the sensor is built
    from the same config (``CameraConfig.MakeCameras``) instead. ``camera.X_PB`` is an extra offset
    of the sensor in the head camera frame (identity by default).
    """
    color_camera, depth_camera = config.MakeCameras()
    camera_frame = plant.GetFrameByName(humanoid_model.CAMERA_FRAME, humanoid)
    X_BodyCamera = camera_frame.GetFixedPoseInBodyFrame() @ config.X_PB.GetDeterministicValue()
    parent_id = plant.GetBodyFrameIdOrThrow(camera_frame.body().index())
    sensor = builder.AddNamedSystem(
        config.name, RgbdSensor(parent_id, X_BodyCamera, color_camera, depth_camera)
    )
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


__all__ = [
    "CatalogLabelImage",
    "EXPORTED_INPUTS",
    "EXPORTED_OUTPUTS",
    "Station",
    "build_station",
    "fix_humanoid_posture",
    "head_positions_looking_at",
    "humanoid_desired_state",
    "item_inside_bin",
    "item_speed_m_per_s",
    "nominal_humanoid_positions",
]
