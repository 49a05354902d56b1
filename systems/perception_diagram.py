"""The perception sub-diagram: localizer, segmenter, gated map fusion, visualizer, timing model.

``add_perception(builder, source, intrinsics, config)`` wires the perception systems to any camera
source exposing the station's port names (``color_image``, ``depth_image``, ``X_WC``) plus a way to
get the camera's velocity: a ``V_WC`` port (every source of ``systems.camera_source`` has one),
or the plant's state (``plant_state``, or the plant's own state port when the plant is in the same
builder)::

    source (RgbdSensor | driver | replay)
      -> [RgbdTimingModel]  (optional: depth one frame older than color, as on the real sensor;
                             it renders only the frames the fusion's gate may fuse)
      -> ShelfLocalizer     (checkerboard -> X_WShelf, bin clip boxes; holds the last estimate)
      -> FcnSegmenter       (color -> probabilities)   [or OracleSegmenter: measurement]
      -> LabelMapFusion     (depth + probabilities + X_WC, gated by V_WC; clip box = target bin)
      -> TargetSegmentSystem (map -> the target's segment: what the controller reaches to)
      -> MapVisualizer      (when a Meshcat is given: the map and the target's segment)

The fusion's clip box is the localizer's estimate of the target bin, never the true shelf pose.
"""

from __future__ import annotations

import dataclasses

from pydrake.geometry import Meshcat
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder, OutputPort
from pydrake.systems.sensors import CameraInfo

from shelfpick.models.shelf import BIN_NAMES
from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.checkerboard_localization import CheckerboardLocalizerConfig
from shelfpick.perception.label_map import LabelMapConfig
from shelfpick.perception.target_segment import TargetSegmentConfig
from shelfpick.systems.camera_kinematics import CameraKinematics
from shelfpick.systems.camera_timing import CameraTimingConfig, RgbdTimingModel
from shelfpick.systems.fcn_segmenter import FcnSegmenter, OracleSegmenter
from shelfpick.systems.label_map_fusion import LabelMapFusion, LabelMapFusionConfig
from shelfpick.systems.map_visualizer import MapVisualizer
from shelfpick.systems.shelf_localizer import ShelfLocalizer
from shelfpick.systems.target_segment import TargetSegmentSystem

SEGMENTERS = ("fcn", "oracle")


@dataclasses.dataclass
class CameraSourcePorts:
    """The output ports of a camera source (simulated sensor, driver, replay).

    Attributes:
        color_image: ImageRgba8U.
        depth_image: ImageDepth32F, meters.
        X_WC: RigidTransform of the camera.
        V_WC: 6-vector ``[w; v]`` of the camera, if the source has it.
        plant_state: The whole plant's ``[q; v]`` (used for ``V_WC`` when there is no V_WC).
        label_image: ImageLabel16I of catalog ids (only for ``segmenter="oracle"``).
    """

    color_image: OutputPort
    depth_image: OutputPort
    X_WC: OutputPort
    V_WC: OutputPort | None = None
    plant_state: OutputPort | None = None
    label_image: OutputPort | None = None


@dataclasses.dataclass
class PerceptionConfig:
    """Settings of the perception sub-diagram (built by the runners from a scenario's blocks).

    Attributes:
        target_bin: The bin whose inside is the map's clip box.
        target_label: The target's label (its segment; the channel of a target-only map).
        period_s: The camera's frame period (the fusion's update period).
        gating: When frames may update the map.
        map: The label map.
        target_segment: How the target's segment is taken from the map.
        localizer: The checkerboard localization.
        timing: The sensor timing model; None when the source already has real timing.
        segmenter: ``"fcn"`` (the network) or ``"oracle"`` (the renderer's labels made soft;
            measurement code only).
        checkpoint_path: The FCN checkpoint (None: the shipped default).
        num_threads: torch threads of the FCN.
        flip_average: Average each FCN frame with its mirror (``perception.segmenter``).
        allowed_labels: The labels the FCN may give besides the background (the target bin's
            contents, when the order lists them); None: every label.
        oracle_label_probability: The oracle's probability of each pixel's true label.
        localizer_period_s: Period of the localizer's hold update.
        visualizer_publish_period_s: How often the visualizer checks the map.
    """

    target_bin: str = "bin_H"
    target_label: int = 1
    period_s: float = 1.0 / 30.0
    gating: LabelMapFusionConfig = dataclasses.field(default_factory=LabelMapFusionConfig)
    map: LabelMapConfig = dataclasses.field(default_factory=LabelMapConfig)
    target_segment: TargetSegmentConfig = dataclasses.field(default_factory=TargetSegmentConfig)
    localizer: CheckerboardLocalizerConfig = dataclasses.field(
        default_factory=CheckerboardLocalizerConfig
    )
    timing: CameraTimingConfig | None = dataclasses.field(default_factory=CameraTimingConfig)
    segmenter: str = "fcn"
    checkpoint_path: str | None = None
    num_threads: int = 2
    flip_average: bool = False
    allowed_labels: list[int] | None = None
    oracle_label_probability: float = 0.9
    localizer_period_s: float = 1.0 / 30.0
    visualizer_publish_period_s: float = 0.1

    def validate(self) -> None:
        """Raises ValueError naming the first bad field and value."""
        if self.target_bin not in BIN_NAMES:
            raise ValueError(
                f"PerceptionConfig.target_bin {self.target_bin!r} is not one of "
                f"{', '.join(BIN_NAMES)}"
            )
        if self.segmenter not in SEGMENTERS:
            raise ValueError(
                f"PerceptionConfig.segmenter must be one of {SEGMENTERS}, got {self.segmenter!r}"
            )
        if not 0 <= self.target_label < self.map.num_labels:
            raise ValueError(
                f"PerceptionConfig.target_label must be in [0, {self.map.num_labels}), got "
                f"{self.target_label!r}"
            )
        if self.allowed_labels is not None and self.target_label not in self.allowed_labels:
            raise ValueError(
                f"PerceptionConfig.allowed_labels {self.allowed_labels!r} leave out the target "
                f"label {self.target_label!r}"
            )
        self.gating.validate("PerceptionConfig.gating")
        self.map.validate()
        self.localizer.validate()
        if self.timing is not None:
            self.timing.validate()


@dataclasses.dataclass
class PerceptionPorts:
    """The systems added and their useful output ports."""

    localizer: ShelfLocalizer
    segmenter: FcnSegmenter | OracleSegmenter
    fusion: LabelMapFusion
    target_segment: TargetSegmentSystem
    timing: RgbdTimingModel | None
    velocity: CameraKinematics | None
    visualizer: MapVisualizer | None
    X_WShelf: OutputPort
    bin_boxes_W: OutputPort
    localizer_status: OutputPort
    probabilities: OutputPort
    map: OutputPort
    target_points_W: OutputPort
    centroid_W: OutputPort
    target_mask: OutputPort
    fusion_stats: OutputPort
    depth_image: OutputPort | None = None
    X_WC: OutputPort | None = None


def add_perception(
    builder: DiagramBuilder,
    source: CameraSourcePorts,
    intrinsics: CameraIntrinsics | CameraInfo,
    config: PerceptionConfig | None = None,
    plant: MultibodyPlant | None = None,
    camera_frame=None,
    meshcat: Meshcat | None = None,
    predictor=None,
) -> PerceptionPorts:
    """Adds and wires the perception systems.

    Args:
        builder: The builder holding the source.
        source: The camera source's ports.
        intrinsics: The images' intrinsics (for Drake-rendered images pass
            ``rendered_image_intrinsics(...)``).
        config: The settings.
        plant: The plant (needed when ``source.V_WC`` is None).
        camera_frame: The camera frame of ``plant`` (needed when ``source.V_WC`` is None).
        meshcat: When given, a MapVisualizer draws the map and the target's segment.
        predictor: Injected into the FcnSegmenter instead of loading a checkpoint.

    Raises:
        ValueError: on a bad config or a source that cannot give what the config needs.
    """
    config = config if config is not None else PerceptionConfig()
    config.validate()
    intrinsics = CameraIntrinsics.coerce(intrinsics)

    timing, source = _add_timing(builder, source, config.timing)
    velocity, V_WC = _camera_velocity(builder, source, plant, camera_frame)
    color, depth, X_WC = source.color_image, source.depth_image, source.X_WC

    # The sensor renders only the frames the fusion's gate may fuse (frames_wanted); the
    # localizer searches those (it needs a still camera too: no clip box is fused before it has
    # an estimate). The lead covers the frame the timing model pairs with the newest one (its lag)
    # and the one-tick delay of its samples, with half a period to spare.
    lag_frames = config.timing.lag_frames if timing is not None else 0
    frames_lead_s = (lag_frames + 1.5) * config.period_s
    localizer = builder.AddNamedSystem(
        "shelf_localizer",
        ShelfLocalizer(intrinsics, config.localizer, config.target_bin, config.localizer_period_s),
    )
    for name, port in (("color_image", color), ("depth_image", depth), ("X_WC", X_WC)):
        builder.Connect(port, localizer.GetInputPort(name))

    segmenter = _add_segmenter(builder, source, config, predictor)

    fusion = builder.AddNamedSystem(
        "label_map_fusion",
        LabelMapFusion(
            intrinsics, config.gating, config.map, period_s=config.period_s,
            target_label=config.target_label if config.map.target_only else None,
            frames_lead_s=frames_lead_s,
        ),
    )
    if timing is not None:
        builder.Connect(fusion.GetOutputPort("frames_wanted"), timing.GetInputPort("frames_wanted"))
    for name, port in (
        ("depth_image", depth), ("probabilities", segmenter.GetOutputPort("probabilities")),
        ("X_WC", X_WC), ("V_WC", V_WC), ("clip_box", localizer.GetOutputPort("target_bin_box_W")),
    ):
        builder.Connect(port, fusion.GetInputPort(name))

    target_segment = builder.AddNamedSystem(
        "target_segment", TargetSegmentSystem(config.target_label, config.target_segment)
    )
    builder.Connect(fusion.GetOutputPort("map"), target_segment.GetInputPort("map"))

    visualizer = None
    if meshcat is not None:
        visualizer = _add_visualizer(builder, meshcat, config, fusion, target_segment)

    return dataclasses.replace(
        _ports(localizer, segmenter, fusion, target_segment, timing, velocity, visualizer),
        depth_image=depth, X_WC=X_WC,
    )


def _ports(localizer, segmenter, fusion, target_segment, timing, velocity, visualizer):
    return PerceptionPorts(
        localizer=localizer,
        segmenter=segmenter,
        fusion=fusion,
        target_segment=target_segment,
        timing=timing,
        velocity=velocity,
        visualizer=visualizer,
        X_WShelf=localizer.GetOutputPort("X_WShelf"),
        bin_boxes_W=localizer.GetOutputPort("bin_boxes_W"),
        localizer_status=localizer.GetOutputPort("status"),
        probabilities=segmenter.GetOutputPort("probabilities"),
        map=fusion.GetOutputPort("map"),
        target_points_W=target_segment.GetOutputPort("target_points_W"),
        centroid_W=target_segment.GetOutputPort("centroid_W"),
        target_mask=target_segment.GetOutputPort("target_mask"),
        fusion_stats=fusion.GetOutputPort("fusion_stats"),
    )


def _add_timing(
    builder: DiagramBuilder, source: CameraSourcePorts, config: CameraTimingConfig | None
) -> tuple[RgbdTimingModel | None, CameraSourcePorts]:
    """Inserts the sensor timing model after the source (when configured); returns it and the
    ports perception reads from."""
    if config is None:
        return None, source
    label = source.label_image
    timing = builder.AddNamedSystem(
        "rgbd_timing", RgbdTimingModel(config, with_label_image=label is not None)
    )
    for name in ("color_image", "depth_image", "X_WC"):
        builder.Connect(getattr(source, name), timing.GetInputPort(name))
    if label is not None:
        builder.Connect(label, timing.GetInputPort("label_image"))
        label = timing.GetOutputPort("label_image")
    return timing, dataclasses.replace(
        source,
        color_image=timing.GetOutputPort("color_image"),
        depth_image=timing.GetOutputPort("depth_image"),
        X_WC=timing.GetOutputPort("X_WC"),
        label_image=label,
    )


def _camera_velocity(builder: DiagramBuilder, source: CameraSourcePorts, plant, camera_frame):
    """The camera's spatial velocity port: the source's own, or computed from the plant."""
    velocity = None
    V_WC = source.V_WC
    if V_WC is None:
        if plant is None or camera_frame is None:
            raise ValueError("add_perception needs source.V_WC, or plant and camera_frame")
        velocity = builder.AddNamedSystem("camera_velocity", CameraKinematics(plant, camera_frame))
        # Without an exported plant_state the plant must be in this builder: read its own state.
        plant_state = source.plant_state
        if plant_state is None:
            plant_state = plant.get_state_output_port()
        builder.Connect(plant_state, velocity.get_input_port())
        V_WC = velocity.GetOutputPort("V_WC")
    return velocity, V_WC


def _add_visualizer(
    builder: DiagramBuilder, meshcat: Meshcat, config: PerceptionConfig,
    fusion: LabelMapFusion, target_segment: TargetSegmentSystem,
) -> MapVisualizer:
    visualizer = builder.AddNamedSystem(
        "map_visualizer",
        MapVisualizer(
            meshcat, config.target_label,
            publish_period_s=config.visualizer_publish_period_s,
            voxel_point_size_m=config.map.voxel_size_m,
        ),
    )
    for name in ("map", "last_frame_points_W", "map_revision"):
        builder.Connect(fusion.GetOutputPort(name), visualizer.GetInputPort(name))
    for name in ("target_points_W", "centroid_W"):
        builder.Connect(target_segment.GetOutputPort(name), visualizer.GetInputPort(name))
    return visualizer


def _add_segmenter(
    builder: DiagramBuilder, source: CameraSourcePorts, config: PerceptionConfig, predictor
) -> FcnSegmenter | OracleSegmenter:
    num_labels = config.map.num_labels
    if config.segmenter == "fcn":
        segmenter = builder.AddNamedSystem(
            "fcn_segmenter",
            FcnSegmenter(predictor, config.checkpoint_path, config.num_threads, num_labels,
                         flip_average=config.flip_average,
                         allowed_labels=config.allowed_labels),
        )
        builder.Connect(source.color_image, segmenter.GetInputPort("color_image"))
        return segmenter
    if source.label_image is None:
        raise ValueError("segmenter='oracle' needs source.label_image")
    segmenter = builder.AddNamedSystem(
        "oracle_segmenter", OracleSegmenter(num_labels, config.oracle_label_probability)
    )
    builder.Connect(source.label_image, segmenter.GetInputPort("label_image"))
    return segmenter
