"""From a scenario to a Diagram: the station, the camera source, perception and the controller.

``build_pick_diagram`` (``shelfpick run``) and ``build_perceive_diagram`` (``shelfpick perceive``)
are two recipes over the same pieces: the camera-source factory
(:func:`shelfpick.systems.camera_source.add_camera_source`, the analogue of manipulation's
``MakeHardwareStation(..., hardware=)``: the simulated sensor, an LCM driver or a log replay
behind the same port names) and :func:`add_pipeline`, which wires perception and, where there is
a robot to command, the controller to whichever source was chosen::

    station (plant, head RGB-D camera, Meshcat)           [run only]
      └─► camera source (sim | lcm | replay) ─► [sensor faults]
            └─► perception (systems.perception_diagram.add_perception: RGB-D timing model,
                ShelfLocalizer, FcnSegmenter or OracleSegmenter, gated LabelMapFusion,
                TargetSegmentSystem, MapVisualizer)
                  ├─ X_WShelf, status, fusion_stats ───────────────► PickingController
                  └─ target_points_W, centroid_W (the target segment) ┘   └─► humanoid PD
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort

from shelfpick.models.catalog import item_by_name
from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.checkerboard_localization import rendered_image_intrinsics
from shelfpick.perception.segmenter import DEFAULT_CHECKPOINT
from shelfpick.scenarios.schema import Scenario
from shelfpick.systems.camera_source import CameraSource, CameraSourceConfig, add_camera_source
from shelfpick.systems.camera_timing import CameraTimingConfig
from shelfpick.systems.lcm_log import add_lcm_recorder
from shelfpick.systems.perception_diagram import (
    SEGMENTERS,
    CameraSourcePorts,
    PerceptionConfig,
    PerceptionPorts,
    add_perception,
)
from shelfpick.systems.picking_controller import PickingController, PickingControllerConfig
from shelfpick.systems.sensor_faults import SensorFaults, add_sensor_faults
from shelfpick.systems.station import Station, build_station
from shelfpick.systems.target_model_fit import TargetModelFitSystem
from shelfpick.systems.tote_check import ToteCheckSystem

# How often the shelf localizer looks for the boards and holds its estimate (each look renders a
# frame and searches it).
LOCALIZER_PERIOD_S = 0.5


def resolve_segmenter(segmenter: str, checkpoint: Path | None) -> str:
    """Checks the requested segmenter and returns it (``"fcn"`` or ``"oracle"``).

    The oracle reads the renderer's labels, so it is only ever used when asked for by name; the
    FCN needs its checkpoint, and a missing one is an error naming the file, never a silent
    fallback to ground truth.
    """
    if segmenter not in SEGMENTERS:
        raise ValueError(f"segmenter must be one of {SEGMENTERS}, got {segmenter!r}")
    if segmenter == "fcn":
        path = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
        if not path.is_file():
            raise FileNotFoundError(
                f"FCN checkpoint {str(path)!r} does not exist (train one with `shelfpick train`, "
                "or pass --checkpoint)"
            )
    return segmenter


def make_meshcat(scenario: Scenario) -> Meshcat:
    """A Meshcat whose camera looks at the robot and the shelf's picking face from the
    front-left."""
    meshcat = Meshcat()
    X_WShelf = scenario.X_WShelf_rigid()
    stance = scenario.robot
    p_WRobot = np.array([stance.base_x_m, stance.base_y_m, 0.0])
    target_in_world = (X_WShelf.translation() + p_WRobot) / 2 + np.array([0.0, 0.0, 1.0])
    # Stand off along the shelf's front normal and to its side, so both the robot's profile and
    # the bins are in view.
    R_WShelf = X_WShelf.rotation().matrix()
    camera_in_world = target_in_world + R_WShelf @ np.array([2.3, 1.1, 0.0]) + [0.0, 0.0, 0.6]
    meshcat.SetCameraPose(camera_in_world, target_in_world)
    return meshcat


def make_station(scenario: Scenario, meshcat: Meshcat | None = None) -> Station:
    """The scenario's station (its world blocks and the head camera)."""
    return build_station(
        plant_config=scenario.plant_config,
        camera=scenario.camera,
        X_WShelf=scenario.X_WShelf_rigid(),
        robot=scenario.robot,
        bin_contents=scenario.bin_contents,
        ordered_place=scenario.ordered_place,
        random_seed=scenario.random_seed,
        meshcat=meshcat,
        meshcat_publish_period_s=scenario.visualization.publish_period_s,
    )


def camera_intrinsics_for(scenario: Scenario) -> CameraIntrinsics:
    """The images' intrinsics from the scenario's ``camera`` block, with the renderer's
    half-pixel shift when the frames were rendered (``camera_source.rendered_images``)."""
    color_camera, _ = scenario.camera.MakeCameras()
    intrinsics = CameraIntrinsics.from_camera_info(color_camera.core().intrinsics())
    if scenario.camera_source.kind == "sim" or scenario.camera_source.rendered_images:
        intrinsics = rendered_image_intrinsics(intrinsics)
    return intrinsics


def perception_config_for(
    scenario: Scenario, segmenter: str = "fcn", checkpoint: Path | None = None,
    fcn_threads: int = 2,
) -> PerceptionConfig:
    """The PerceptionConfig of a scenario (``run`` and ``perceive`` use the same one, so a
    replayed log fuses the same map); ``fcn_threads`` are the FCN's torch threads."""
    timing = None
    if scenario.camera_source.kind == "sim" or scenario.camera_source.sensor_timing_model:
        timing = CameraTimingConfig(
            period_s=scenario.camera_period_s,
            lag_frames=CameraTimingConfig.lag_frames + scenario.faults.extra_rgb_depth_lag_frames,
        )
    return PerceptionConfig(
        target_bin=scenario.target.bin,
        target_label=scenario.target_label,
        period_s=scenario.camera_period_s,
        gating=scenario.gating,
        map=scenario.map,
        target_segment=scenario.target_segment,
        timing=timing,
        segmenter=segmenter,
        checkpoint_path=None if checkpoint is None else str(checkpoint),
        num_threads=fcn_threads,
        allowed_labels=scenario.allowed_labels,
        localizer_period_s=LOCALIZER_PERIOD_S,
    )


def make_controller(scenario: Scenario) -> PickingController:
    """The PickingController for the scenario's order (the bin, the tote, the views). Its prior
    of the shelf is the nominal layout, never the scenario's true pose."""
    return PickingController(
        PickingControllerConfig(),
        target_bin=scenario.target.bin,
        ordered_place=scenario.ordered_place,
        look_around=scenario.look_around,
        target_label=scenario.target_label,
        camera_intrinsics=camera_intrinsics_for(scenario),
        stance=scenario.robot,
    )


@dataclasses.dataclass
class Pipeline:
    """What :func:`add_pipeline` added."""

    perception: PerceptionPorts
    controller: PickingController | None


def add_pipeline(
    builder: DiagramBuilder,
    source: CameraSourcePorts,
    scenario: Scenario,
    perception_config: PerceptionConfig,
    *,
    humanoid_state: OutputPort | None = None,
    humanoid_desired_state=None,
    meshcat: Meshcat | None = None,
    predictor=None,
) -> Pipeline:
    """Wires perception to a camera source and, given the robot's ports, the controller.

    Args:
        builder: The builder holding the source.
        source: The camera source's ports (any kind).
        scenario: The scenario (the order, the look-around).
        perception_config: See :func:`perception_config_for`.
        humanoid_state: The robot's ``[q; v]``; with ``humanoid_desired_state`` (the PD set point
            input) the controller is added and closes the loop. None: perception only.
        humanoid_desired_state: The robot's set-point input port.
        meshcat: The map visualizer draws into it when given.
        predictor: Injected into the FcnSegmenter instead of loading a checkpoint (tests).
    """
    perception = add_perception(
        builder, source, camera_intrinsics_for(scenario), perception_config, meshcat=meshcat,
        predictor=predictor,
    )
    controller = None
    if humanoid_state is not None:
        controller = builder.AddNamedSystem("picking_controller", make_controller(scenario))
        builder.Connect(humanoid_state, controller.GetInputPort("humanoid_state"))
        builder.Connect(perception.X_WShelf, controller.GetInputPort("X_WShelf"))
        builder.Connect(perception.localizer_status, controller.GetInputPort("shelf_status"))
        builder.Connect(perception.centroid_W, controller.GetInputPort("centroid_W"))
        builder.Connect(perception.target_points_W, controller.GetInputPort("target_points_W"))
        builder.Connect(perception.fusion_stats, controller.GetInputPort("fusion_stats"))
        builder.Connect(perception.map, controller.GetInputPort("map"))
        builder.Connect(controller.GetOutputPort("map_epoch"),
                        perception.fusion.GetInputPort("map_epoch"))
        fit = builder.AddNamedSystem(
            "target_model_fit", TargetModelFitSystem(item_by_name(scenario.target.item))
        )
        builder.Connect(perception.map, fit.GetInputPort("map"))
        builder.Connect(
            perception.localizer.GetOutputPort("target_bin_box_W"),
            fit.GetInputPort("target_bin_box_W"),
        )
        for name in ("target_fit", "obstacle_points_W"):
            builder.Connect(fit.GetOutputPort(name), controller.GetInputPort(name))
        tote_check = builder.AddNamedSystem(
            "tote_check",
            ToteCheckSystem(camera_intrinsics_for(scenario), scenario.target_label,
                            scenario.ordered_place),
        )
        for name, port in (("depth_image", perception.depth_image), ("X_WC", perception.X_WC),
                           ("probabilities", perception.probabilities)):
            builder.Connect(port, tote_check.GetInputPort(name))
        builder.Connect(tote_check.GetOutputPort("pixels_in_tote"),
                        controller.GetInputPort("pixels_in_tote"))
        builder.Connect(
            controller.GetOutputPort("humanoid_desired_state"), humanoid_desired_state
        )
    return Pipeline(perception, controller)


@dataclasses.dataclass
class PickSystems:
    """The pick diagram and handles into it."""

    diagram: Diagram
    station: Station
    source: CameraSource
    perception: PerceptionPorts
    controller: PickingController
    segmenter_kind: str
    sensor_faults: SensorFaults | None = None

    @property
    def fusion(self):
        return self.perception.fusion

    @property
    def target_segment(self):
        return self.perception.target_segment


def build_pick_diagram(
    scenario: Scenario,
    meshcat: Meshcat | None = None,
    segmenter: str = "fcn",
    checkpoint: Path | None = None,
    record_lcm=None,
    fcn_threads: int = 2,
) -> PickSystems:
    """The whole pick as one diagram: station, camera source, perception, controller.

    Args:
        scenario: The scenario (``camera_source.kind`` ``sim`` or ``lcm``).
        meshcat: When given, the station and the map visualizer draw into it.
        segmenter: ``fcn`` or ``oracle`` (see :func:`resolve_segmenter`).
        checkpoint: The FCN checkpoint (None: the shipped default).
        record_lcm: An ``LcmLogWriter`` (or a ``DrakeLcm``) the head camera's frames and the
            humanoid's joint state are published into every camera tick.
        fcn_threads: torch threads of the FCN.
    """
    kind = resolve_segmenter(segmenter, checkpoint)
    if scenario.camera_source.kind == "replay":
        raise ValueError(
            "camera_source.kind 'replay' is for `shelfpick perceive --lcm-log`; `shelfpick run` "
            "takes 'sim' or 'lcm'"
        )
    if kind == "oracle" and scenario.camera_source.kind != "sim":
        raise ValueError(
            "--segmenter oracle reads the simulated camera's labels: use camera_source.kind 'sim'"
        )
    station = make_station(scenario, meshcat)
    builder = DiagramBuilder()
    station_system = builder.AddNamedSystem("station", station.diagram)
    source = add_camera_source(
        builder, scenario.camera_source, scenario.camera, robot=scenario.robot,
        station=station, with_label_image=kind == "oracle",
    )
    ports = source.ports
    if record_lcm is not None:
        add_lcm_recorder(
            builder, record_lcm, station_system.GetOutputPort("color_image"),
            station_system.GetOutputPort("depth_image"),
            station_system.GetOutputPort("humanoid_state"), station.plant, station.humanoid,
            scenario.camera_period_s, scenario.camera_source,
        )
    sensor_faults = None
    if scenario.faults.frame_faults_active():
        # The renderer's labels tell where the items without usable depth are (sensor model).
        ports, sensor_faults = add_sensor_faults(
            builder, ports, station_system.GetOutputPort("catalog_label_image"), scenario.faults,
            scenario.camera_period_s, scenario.random_seed,
        )
    pipeline = add_pipeline(
        builder, ports, scenario, perception_config_for(scenario, kind, checkpoint, fcn_threads),
        humanoid_state=station_system.GetOutputPort("humanoid_state"),
        humanoid_desired_state=station_system.GetInputPort("humanoid_desired_state"),
        meshcat=meshcat,
    )
    diagram = builder.Build()
    diagram.set_name("shelfpick_pick")
    return PickSystems(
        diagram=diagram, station=station, source=source, perception=pipeline.perception,
        controller=pipeline.controller, segmenter_kind=kind, sensor_faults=sensor_faults,
    )


@dataclasses.dataclass
class PerceiveSystems:
    """The perceive diagram (a log replay into perception) and handles into it."""

    diagram: Diagram
    source: CameraSource
    perception: PerceptionPorts
    camera_source: CameraSourceConfig


def build_perceive_diagram(
    scenario: Scenario,
    lcm,
    meshcat: Meshcat | None = None,
    checkpoint: Path | None = None,
    predictor=None,
) -> PerceiveSystems:
    """The LCM camera source (a replayed log or a driver on ``lcm``) and the pick's perception.

    Args:
        scenario: The scenario (camera, target, map, gating, ``camera_source`` channels).
        lcm: The ``DrakeLcm`` the source subscribes to (``memq://`` for a replay).
        meshcat: When given, the MapVisualizer draws the map into it.
        checkpoint: The FCN checkpoint (None: the shipped one).
        predictor: Injected into the FcnSegmenter instead of loading a checkpoint (tests).
    """
    if predictor is None:
        resolve_segmenter("fcn", checkpoint)
    builder = DiagramBuilder()
    # The log (or a driver) is published on ``lcm``: the source subscribes as to a live bus.
    config = dataclasses.replace(scenario.camera_source, kind="lcm")
    source = add_camera_source(builder, config, scenario.camera, robot=scenario.robot, lcm=lcm)
    pipeline = add_pipeline(
        builder, source.ports, scenario, perception_config_for(scenario, "fcn", checkpoint),
        meshcat=meshcat, predictor=predictor,
    )
    diagram = builder.Build()
    diagram.set_name("shelfpick_perceive")
    return PerceiveSystems(
        diagram=diagram, source=source, perception=pipeline.perception, camera_source=config
    )
