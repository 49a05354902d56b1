"""The perception sub-diagram: localizer, segmenter, gated map fusion, visualizer, timing model.

``add_perception(builder, source, intrinsics, config)`` wires the perception systems to any camera
source exposing the station's port names (``color_image``, ``depth_image``, ``X_WC``) plus a way to
get the camera's velocity: a ``V_WC`` port, or the plant state (``plant_state``: the whole plant's
``[q; v]``, e.g. the station's exported port), or the plant itself (its body poses/velocities
ports, when the plant is in the same builder)::

    source (RgbdSensor | driver | replay)
      -> [RgbdTimingModel]  (optional: depth one frame older than color, as on the real sensor)
      -> ShelfLocalizer     (checkerboard -> X_WShelf, bin clip boxes; holds the last estimate)
      -> FcnSegmenter       (color -> probabilities)   [or LabelImageProbabilities: measurement]
      -> LabelMapFusion     (depth + probabilities + X_WC, gated by V_WC; clip box = target bin)
      -> MapVisualizer      (when a Meshcat is given)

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
from shelfpick.systems.camera_timing import (
    CameraTimingConfig,
    CameraVelocity,
    CameraVelocityFromState,
    RgbdTimingModel,
)
from shelfpick.systems.fcn_segmenter import FcnSegmenter, LabelImageProbabilities
from shelfpick.systems.label_map_fusion import LabelMapFusion, LabelMapFusionConfig
from shelfpick.systems.map_visualizer import MapVisualizer
from shelfpick.systems.shelf_localizer import ShelfLocalizer


@dataclasses.dataclass
class CameraSourcePorts:
    """The output ports of a camera source (simulated sensor, driver, replay).

    Attributes:
        color_image: ImageRgba8U.
        depth_image: ImageDepth32F, meters.
        X_WC: RigidTransform of the camera.
        V_WC: 6-vector ``[w; v]`` of the camera, if the source has it.
        plant_state: The whole plant's ``[q; v]`` (used for ``V_WC`` when there is no V_WC).
        label_image: ImageLabel16I of catalog ids (only for ``segmenter="ground_truth"``).
    """

    color_image: OutputPort
    depth_image: OutputPort
    X_WC: OutputPort
    V_WC: OutputPort | None = None
    plant_state: OutputPort | None = None
    label_image: OutputPort | None = None


@dataclasses.dataclass
class PerceptionConfig:
    """Settings of the perception sub-diagram.

    Attributes:
        target_bin: The bin whose inside is the map's clip box.
        fusion: The gated fusion (target label, gate thresholds, map).
        localizer: The checkerboard localization.
        timing: The sensor timing model; None when the source already has real timing.
        segmenter: ``"fcn"`` (the network) or ``"ground_truth"`` (labels made soft; measurement
            code only).
        checkpoint_path: The FCN checkpoint (None: the shipped default).
        num_threads: torch threads of the FCN.
        flip_average: Average each FCN frame with its mirror (``perception.segmenter``).
        true_label_probability: For ``"ground_truth"``.
        localizer_period_s: Period of the localizer's hold update.
        visualizer_publish_period_s: How often the visualizer checks the map.
    """

    target_bin: str = "bin_H"
    fusion: LabelMapFusionConfig = dataclasses.field(default_factory=LabelMapFusionConfig)
    localizer: CheckerboardLocalizerConfig = dataclasses.field(
        default_factory=CheckerboardLocalizerConfig
    )
    timing: CameraTimingConfig | None = dataclasses.field(default_factory=CameraTimingConfig)
    segmenter: str = "fcn"
    checkpoint_path: str | None = None
    num_threads: int = 2
    flip_average: bool = False
    true_label_probability: float = 0.9
    localizer_period_s: float = 1.0 / 30.0
    visualizer_publish_period_s: float = 0.1

    def validate(self) -> None:
        """Raises ValueError naming the first bad field and value."""
        if self.target_bin not in BIN_NAMES:
            raise ValueError(
                f"PerceptionConfig.target_bin {self.target_bin!r} is not one of "
                f"{', '.join(BIN_NAMES)}"
            )
        if self.segmenter not in ("fcn", "ground_truth"):
            raise ValueError(
                f"PerceptionConfig.segmenter must be 'fcn' or 'ground_truth', got "
                f"{self.segmenter!r}"
            )
        self.fusion.validate()
        self.localizer.validate()
        if self.timing is not None:
            self.timing.validate()


@dataclasses.dataclass
class PerceptionPorts:
    """The systems added and their useful output ports."""

    localizer: ShelfLocalizer
    segmenter: FcnSegmenter | LabelImageProbabilities
    fusion: LabelMapFusion
    timing: RgbdTimingModel | None
    velocity: CameraVelocity | CameraVelocityFromState | None
    visualizer: MapVisualizer | None
    X_WShelf: OutputPort
    bin_boxes_W: OutputPort
    localizer_status: OutputPort
    probabilities: OutputPort
    map: OutputPort
    target_points_W: OutputPort
    centroid_W: OutputPort
    fusion_stats: OutputPort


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
        meshcat: When given, a MapVisualizer draws the map.
        predictor: Injected into the FcnSegmenter instead of loading a checkpoint.

    Raises:
        ValueError: on a bad config or a source that cannot give what the config needs.
    """
    config = config if config is not None else PerceptionConfig()
    config.validate()
    intrinsics = CameraIntrinsics.coerce(intrinsics)

    color, depth, X_WC = source.color_image, source.depth_image, source.X_WC
    label = source.label_image
    timing = None
    if config.timing is not None:
        timing = builder.AddNamedSystem(
            "rgbd_timing", RgbdTimingModel(config.timing, with_label_image=label is not None)
        )
        builder.Connect(color, timing.GetInputPort("color_image"))
        builder.Connect(depth, timing.GetInputPort("depth_image"))
        builder.Connect(X_WC, timing.GetInputPort("X_WC"))
        color = timing.GetOutputPort("color_image")
        depth = timing.GetOutputPort("depth_image")
        X_WC = timing.GetOutputPort("X_WC")
        if label is not None:
            builder.Connect(label, timing.GetInputPort("label_image"))
            label = timing.GetOutputPort("label_image")

    velocity = None
    V_WC = source.V_WC
    if V_WC is None:
        if plant is None or camera_frame is None:
            raise ValueError("add_perception needs source.V_WC, or plant and camera_frame")
        if source.plant_state is not None:
            velocity = builder.AddNamedSystem(
                "camera_velocity", CameraVelocityFromState(plant, camera_frame)
            )
            builder.Connect(source.plant_state, velocity.get_input_port())
        else:
            velocity = builder.AddNamedSystem(
                "camera_velocity", CameraVelocity(plant, camera_frame)
            )
            builder.Connect(plant.get_body_poses_output_port(), velocity.GetInputPort("body_poses"))
            builder.Connect(plant.get_body_spatial_velocities_output_port(),
                            velocity.GetInputPort("body_spatial_velocities"))
        V_WC = velocity.GetOutputPort("V_WC")

    localizer = builder.AddNamedSystem(
        "shelf_localizer",
        ShelfLocalizer(intrinsics, config.localizer, config.target_bin, config.localizer_period_s),
    )
    builder.Connect(color, localizer.GetInputPort("color_image"))
    builder.Connect(depth, localizer.GetInputPort("depth_image"))
    builder.Connect(X_WC, localizer.GetInputPort("X_WC"))

    num_labels = config.fusion.map.num_labels
    if config.segmenter == "fcn":
        segmenter = builder.AddNamedSystem(
            "fcn_segmenter",
            FcnSegmenter(predictor, config.checkpoint_path, config.num_threads, num_labels,
                         flip_average=config.flip_average),
        )
        builder.Connect(color, segmenter.GetInputPort("color_image"))
    else:
        if label is None:
            raise ValueError("segmenter='ground_truth' needs source.label_image")
        segmenter = builder.AddNamedSystem(
            "ground_truth_probabilities",
            LabelImageProbabilities(num_labels, config.true_label_probability),
        )
        builder.Connect(label, segmenter.GetInputPort("label_image"))

    fusion = builder.AddNamedSystem("label_map_fusion", LabelMapFusion(intrinsics, config.fusion))
    builder.Connect(depth, fusion.GetInputPort("depth_image"))
    builder.Connect(segmenter.GetOutputPort("probabilities"), fusion.GetInputPort("probabilities"))
    builder.Connect(X_WC, fusion.GetInputPort("X_WC"))
    builder.Connect(V_WC, fusion.GetInputPort("V_WC"))
    builder.Connect(localizer.GetOutputPort("target_bin_box_W"), fusion.GetInputPort("clip_box"))

    visualizer = None
    if meshcat is not None:
        visualizer = builder.AddNamedSystem(
            "map_visualizer",
            MapVisualizer(
                meshcat, config.fusion.target_label,
                publish_period_s=config.visualizer_publish_period_s,
                voxel_point_size_m=config.fusion.map.voxel_size_m,
            ),
        )
        for name in ("map", "centroid_W", "last_frame_points_W", "map_revision"):
            builder.Connect(fusion.GetOutputPort(name), visualizer.GetInputPort(name))

    return PerceptionPorts(
        localizer=localizer,
        segmenter=segmenter,
        fusion=fusion,
        timing=timing,
        velocity=velocity,
        visualizer=visualizer,
        X_WShelf=localizer.GetOutputPort("X_WShelf"),
        bin_boxes_W=localizer.GetOutputPort("bin_boxes_W"),
        localizer_status=localizer.GetOutputPort("status"),
        probabilities=segmenter.GetOutputPort("probabilities"),
        map=fusion.GetOutputPort("map"),
        target_points_W=fusion.GetOutputPort("target_points_W"),
        centroid_W=fusion.GetOutputPort("centroid_W"),
        fusion_stats=fusion.GetOutputPort("fusion_stats"),
    )
