"""The typed scenario schema: what one shelfpick run is made of, loaded from YAML.

A scenario is a YAML file read by ``pydrake.common.yaml.yaml_load_typed`` into the ``Scenario``
dataclass below (unknown keys are errors), then checked by ``validate_scenario``. Drake's own
config types are reused where they fit: ``CameraConfig`` for the head camera,
``MultibodyPlantConfig`` for the plant, ``pydrake.common.schema.Transform`` for poses
(``translation`` + ``rotation: !Rpy {deg: [roll, pitch, yaw]}``).

(No ``from __future__ import annotations`` here: ``yaml_load_typed`` reads the dataclass field
types at run time and needs them as real types, not strings.)

Every problem is reported as ONE ``ScenarioError`` (a ``ValueError``) whose message names the file,
the field (as a dotted path, e.g. ``bin_contents.bin_H[2].name``) and the bad value.

Frames: W is the world (z up, floor at z = 0); ``X_WShelf`` places the shelf (its picking face looks
along the shelf's +x); an item's optional pose ``X_BinItem`` is given in the bin frame of
``shelfpick.models.shelf.bin_inner_box`` (the center of the bin's free inner box, x toward the
picking face, z up).
"""

import dataclasses
import difflib
import math
import types
import typing
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.schema import Transform
from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import RenderEngineVtkParams
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from shelfpick.models.catalog import NUM_CLASSES, item_by_name
from shelfpick.perception.sensor_noise import SensorFaultsConfig

# APC 2016 bins held at most 10 items; more than that cannot be dropped into one bin.
MAX_ITEMS_PER_BIN = 10
# The items of a bin must fit on its floor lying flat on their largest face, with room to spare so
# the drop sampler can place them apart.
MAX_FLOOR_FILL_FRACTION = 0.8

_DISCRETE_CONTACT_APPROXIMATIONS = ("sap", "lagged", "similar", "tamsi")


class ScenarioError(ValueError):
    """A scenario file is malformed or inconsistent; the message names the field and value."""


@dataclasses.dataclass
class RobotStance:
    """Where the humanoid stands: its planar base joints, in world.

    Attributes:
        base_x_m: World x of the base.
        base_y_m: World y of the base.
        base_yaw_deg: Heading of the base about world z; 180 faces -x (toward a shelf facing +x).
    """

    base_x_m: float = 1.15
    base_y_m: float = 0.0
    base_yaw_deg: float = 180.0


@dataclasses.dataclass
class ItemPlacement:
    """One item in a bin.

    Attributes:
        name: The catalog item name.
        X_BinItem: The item body's pose in the bin frame. When omitted the item gets a random
            collision-free drop pose drawn with the scenario's ``random_seed`` and falls to rest.
            Sampled poses avoid each other but not the given ones: in a bin that mixes both,
            keep the given items clear of where the others may land.
    """

    name: str = ""
    X_BinItem: Transform | None = None


@dataclasses.dataclass
class TargetSpec:
    """The item to pick and the bin it is in."""

    item: str = ""
    bin: str = ""


@dataclasses.dataclass
class OrderedPlace:
    """The ordered place: an open tote standing on a pedestal beside the robot (static geometry).

    Attributes:
        p_WToteBottom_m: World position of the center of the tote's bottom; the pedestal fills the
            space from the floor up to it.
        size_m: Outer size of the tote (x, y, z) in world axes.
        wall_thickness_m: Thickness of its walls and bottom.
    """

    p_WToteBottom_m: list[float] = dataclasses.field(default_factory=lambda: [1.0, -0.6, 0.7])
    size_m: list[float] = dataclasses.field(default_factory=lambda: [0.3, 0.4, 0.12])
    wall_thickness_m: float = 0.01


@dataclasses.dataclass
class MapSpec:
    """The label occupancy voxel map (consumed by the map fusion; validated here).

    Attributes:
        voxel_size_m: Edge of a voxel.
        num_labels: Number of labels fused (background + items).
        target_only: Fuse only the target's probability (one label) instead of all labels.
        p_min: Lower clamp of a voxel's probability (OctoMap default 0.12).
        p_max: Upper clamp of a voxel's probability (OctoMap default 0.97).
        p_miss: Probability of a free-space observation (a ray passing through).
        carve_free_space: Apply misses along the rays.
        solid_completion: Fill the target's occluded interior (beyond the paper).
    """

    voxel_size_m: float = 0.005
    num_labels: int = NUM_CLASSES
    target_only: bool = False
    p_min: float = 0.12
    p_max: float = 0.97
    p_miss: float = 0.4
    carve_free_space: bool = True
    solid_completion: bool = True


@dataclasses.dataclass
class LookAroundSpec:
    """The viewpoints of the look-around (the paper's 12 views).

    Attributes:
        standing_heights_lowered_m: How far the legs are lowered at each standing height.
        head_pitch_offsets_deg: Head pitch offsets about the pitch that aims at the bin's center.
        head_yaw_toward_bin: Yaw the head so the bin's center is in the middle of the image.
        settle_before_view_s: Time allowed for the posture to be reached before a view.
    """

    standing_heights_lowered_m: list[float] = dataclasses.field(
        default_factory=lambda: [0.15, 0.10, 0.05, 0.0]
    )
    head_pitch_offsets_deg: list[float] = dataclasses.field(
        default_factory=lambda: [-15.0, 0.0, 15.0]
    )
    head_yaw_toward_bin: bool = True
    settle_before_view_s: float = 1.0


@dataclasses.dataclass
class GatingSpec:
    """When a frame may update the map: only while the camera is still.

    Attributes:
        max_speed_m_per_s: Largest camera translational speed accepted.
        max_angular_speed_rad_per_s: Largest camera angular speed accepted.
        dwell_s: How long the camera must have been still.
        rgb_depth_offset_s: Time between the RGB and the depth capture of one frame.
    """

    max_speed_m_per_s: float = 0.01
    max_angular_speed_rad_per_s: float = 0.02
    dwell_s: float = 0.3
    rgb_depth_offset_s: float = 0.033


@dataclasses.dataclass
class VisualizationSpec:
    """Meshcat output.

    Attributes:
        meshcat: Draw the run in Meshcat.
        record_html: Record the run and save it as ``meshcat.html`` (needs ``meshcat``).
        publish_period_s: Period of the Meshcat illustration publisher.
    """

    meshcat: bool = True
    record_html: bool = True
    publish_period_s: float = 1.0 / 32.0


CAMERA_SOURCE_KINDS = ("sim", "lcm", "replay")


@dataclasses.dataclass
class CameraSourceSpec:
    """Where the head camera's frames come from (``docs/real_camera.md``).

    Attributes:
        kind: ``sim`` (the simulated RgbdSensor), ``lcm`` (a driver's ``lcmt_image_array`` on an
            LCM bus, with the humanoid's joint state) or ``replay`` (a recorded LCM log).
        lcm_url: The bus of ``lcm`` (e.g. ``udpm://239.255.76.67:7667?ttl=0``; ``memq://``).
        log_file: The log of ``replay`` (``shelfpick run --record-lcm`` writes one).
        image_channel: ``lcmt_image_array``: one color and one depth image.
        state_channel: ``lcmt_drake_signal``: the humanoid's joint positions by joint name.
        velocity_channel: ``lcmt_drake_signal``: its joint velocities by joint name.
        rendered_images: The images were rendered by Drake's VTK (a sim recording): their
            principal point carries the renderer's half-pixel shift. False for a real camera,
            whose calibrated intrinsics are the ``camera`` block's.
        sensor_timing_model: Apply the simulated sensor's RGB/depth timing model to the frames
            (as the ``sim`` source does; a sim recording holds the renderer's synchronized
            frames). False for a real driver, whose frames have real timing.
    """

    kind: str = "sim"
    lcm_url: str = "memq://"
    log_file: str = ""
    image_channel: str = "HEAD_CAMERA_IMAGES"
    state_channel: str = "HUMANOID_STATE"
    velocity_channel: str = "HUMANOID_VELOCITY"
    rendered_images: bool = True
    sensor_timing_model: bool = True


def _default_camera() -> CameraConfig:
    # A Kinect/Xtion-class head sensor: VGA, ~45 deg vertical field of view, 0.2-3 m depth.
    return CameraConfig(
        name="head_camera",
        width=640,
        height=480,
        focal=CameraConfig.FovDegrees(y=45.0),
        clipping_near=0.05,
        clipping_far=10.0,
        z_near=0.2,
        z_far=3.0,
        fps=30.0,
        renderer_name="vtk",
        renderer_class="RenderEngineVtk",
        rgb=True,
        depth=True,
        label=True,
    )


def _default_plant_config() -> MultibodyPlantConfig:
    return MultibodyPlantConfig(time_step=2e-3, discrete_contact_approximation="sap")


@dataclasses.dataclass
class Scenario:
    """One shelfpick run.

    Attributes:
        name: A short name, used in results.
        random_seed: The only source of randomness (item drop poses, sensor faults).
        output_dir: Where ``shelfpick run`` writes (relative to the working directory).
        X_WShelf: The shelf's pose in world.
        robot: Where the humanoid stands.
        bin_contents: Bin name -> the items in it.
        target: The item to pick and its bin.
        ordered_place: Where the picked item goes.
        plant_config: The MultibodyPlant settings (a discrete plant; the humanoid's PD needs it).
        camera: The head RGB-D camera (``renderer_class`` must be ``RenderEngineVtk``).
        map: The label occupancy map.
        look_around: The look-around viewpoints.
        gating: Frame gating by camera motion.
        visualization: Meshcat output.
        settle_time_s: Simulated time for dropped items to come to rest before anything else.
        faults: Sensor faults of the head camera (dropped frames, desynchronisation, depth
            noise, missing depth, calibration offset); all off by default.
        camera_source: Where the camera's frames come from (``sim``, ``lcm``, ``replay``).
    """

    name: str = "unnamed"
    random_seed: int = 0
    output_dir: str = "out/unnamed"
    X_WShelf: Transform = dataclasses.field(default_factory=Transform)
    robot: RobotStance = dataclasses.field(default_factory=RobotStance)
    bin_contents: dict[str, list[ItemPlacement]] = dataclasses.field(default_factory=dict)
    target: TargetSpec = dataclasses.field(default_factory=TargetSpec)
    ordered_place: OrderedPlace = dataclasses.field(default_factory=OrderedPlace)
    plant_config: MultibodyPlantConfig = dataclasses.field(default_factory=_default_plant_config)
    camera: CameraConfig = dataclasses.field(default_factory=_default_camera)
    map: MapSpec = dataclasses.field(default_factory=MapSpec)
    look_around: LookAroundSpec = dataclasses.field(default_factory=LookAroundSpec)
    gating: GatingSpec = dataclasses.field(default_factory=GatingSpec)
    visualization: VisualizationSpec = dataclasses.field(default_factory=VisualizationSpec)
    settle_time_s: float = 1.0
    faults: SensorFaultsConfig = dataclasses.field(default_factory=SensorFaultsConfig)
    camera_source: CameraSourceSpec = dataclasses.field(default_factory=CameraSourceSpec)

    def X_WShelf_rigid(self) -> RigidTransform:
        """Returns ``X_WShelf`` as a RigidTransform."""
        return self.X_WShelf.GetDeterministicValue()


def default_scenario_path() -> Path:
    """Returns the path of the default scenario shipped inside the package."""
    return Path(__file__).resolve().with_name("default.yaml")


def load_scenario(path: str | Path) -> Scenario:
    """Loads and validates a scenario file.

    Args:
        path: The YAML file.

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: naming the file, the field and the bad value.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise ScenarioError(f"cannot read scenario {str(path)!r}: {error.strerror}") from None
    return load_scenario_text(text, source=str(path))


def load_scenario_text(text: str, source: str = "<string>") -> Scenario:
    """Loads and validates a scenario from YAML text; ``source`` names it in errors."""
    try:
        raw = yaml.load(text, Loader=_TagTolerantLoader)
    except yaml.YAMLError as error:
        raise ScenarioError(f"{source}: not valid YAML: {error}") from None
    if not isinstance(raw, dict):
        raise ScenarioError(
            f"{source}: a scenario must be a YAML mapping of fields, got {type(raw).__name__}"
        )
    structure_error = _find_structure_error(raw, Scenario, "")
    if structure_error is not None:
        raise ScenarioError(f"{source}: {structure_error}")
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text, retain_map_defaults=False)
    except (
        RuntimeError,
        ValueError,
        TypeError,
        KeyError,
        AssertionError,
        yaml.YAMLError,
    ) as error:
        raise ScenarioError(f"{source}: {error}") from None
    try:
        validate_scenario(scenario)
    except ScenarioError as error:
        raise ScenarioError(f"{source}: {error}") from None
    return scenario


def validate_scenario(scenario: Scenario) -> None:
    """Checks the semantics of a loaded scenario.

    Raises:
        ScenarioError: for the first problem found, naming the field and value.
    """
    # Imported here so that loading a scenario's syntax does not need the shelf model.
    from shelfpick.models.shelf import BIN_NAMES, bin_inner_box

    _check_transform("X_WShelf", scenario.X_WShelf)
    for field in ("base_x_m", "base_y_m", "base_yaw_deg"):
        _check_finite(f"robot.{field}", getattr(scenario.robot, field))
    if scenario.settle_time_s < 0 or not math.isfinite(scenario.settle_time_s):
        raise ScenarioError(f"settle_time_s must be >= 0, got {scenario.settle_time_s!r}")

    for bin_name, placements in scenario.bin_contents.items():
        if bin_name not in BIN_NAMES:
            raise ScenarioError(
                _unknown_bin_message(f"bin_contents.{bin_name}", bin_name, BIN_NAMES)
            )
        _check_bin_contents(bin_name, placements, bin_inner_box(bin_name))

    target = scenario.target
    if not target.item:
        raise ScenarioError("target.item is missing")
    _check_item_name("target.item", target.item)
    if target.bin not in BIN_NAMES:
        raise ScenarioError(_unknown_bin_message("target.bin", target.bin, BIN_NAMES))
    names_in_bin = [placement.name for placement in scenario.bin_contents.get(target.bin, [])]
    if target.item not in names_in_bin:
        raise ScenarioError(
            f"target.item {target.item!r} is not in its bin: bin_contents.{target.bin} holds "
            f"{names_in_bin}"
        )
    if names_in_bin.count(target.item) > 1:
        raise ScenarioError(
            f"target.item {target.item!r} appears {names_in_bin.count(target.item)} times in "
            f"bin_contents.{target.bin}; the target must be unique in its bin"
        )

    _check_ordered_place(scenario.ordered_place)
    _check_plant_config(scenario.plant_config)
    _check_camera(scenario.camera)
    _check_map(scenario.map)
    _check_look_around(scenario.look_around)
    _check_gating(scenario.gating)
    _check_camera_source(scenario.camera_source)
    try:
        scenario.faults.validate("faults")
    except ValueError as error:
        raise ScenarioError(str(error)) from None
    if scenario.visualization.publish_period_s <= 0:
        raise ScenarioError(
            "visualization.publish_period_s must be > 0, got "
            f"{scenario.visualization.publish_period_s!r}"
        )


# ---- semantic checks -----------------------------------------------------------------------------


def _check_finite(field: str, value: float) -> None:
    if not math.isfinite(value):
        raise ScenarioError(f"{field} must be finite, got {value!r}")


def _check_positive(field: str, value: float) -> None:
    if not (value > 0 and math.isfinite(value)):
        raise ScenarioError(f"{field} must be > 0, got {value!r}")


def _check_probability(field: str, value: float, low: float = 0.0, high: float = 1.0) -> None:
    if not low < value < high:
        raise ScenarioError(f"{field} must be in ({low}, {high}), got {value!r}")


def _check_vector(field: str, values: list[float], size: int) -> np.ndarray:
    if len(values) != size:
        raise ScenarioError(f"{field} must have {size} numbers, got {list(values)!r}")
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)):
        raise ScenarioError(f"{field} must be finite, got {list(values)!r}")
    return array


def _check_transform(field: str, transform: Transform) -> RigidTransform:
    if transform.base_frame not in (None, "", "world"):
        raise ScenarioError(
            f"{field}.base_frame must be the world (omitted), got {transform.base_frame!r}"
        )
    if not transform.IsDeterministic():
        raise ScenarioError(
            f"{field} must be deterministic (randomness comes from random_seed only)"
        )
    X = transform.GetDeterministicValue()
    _check_vector(f"{field}.translation", list(X.translation()), 3)
    return X


def _check_item_name(field: str, name: str) -> None:
    try:
        item_by_name(name)
    except KeyError as error:
        raise ScenarioError(f"{field}: {error.args[0]}") from None


def _unknown_bin_message(field: str, bin_name: str, bin_names: tuple[str, ...]) -> str:
    by_lowercase = {name.lower(): name for name in bin_names}
    close = difflib.get_close_matches(str(bin_name).lower(), list(by_lowercase), n=1)
    hint = f"; did you mean {by_lowercase[close[0]]!r}?" if close else ""
    return f"{field}: unknown bin {bin_name!r} (bins are {', '.join(bin_names)}){hint}"


def _check_bin_contents(bin_name: str, placements: list[ItemPlacement], bin_box) -> None:
    field = f"bin_contents.{bin_name}"
    if len(placements) > MAX_ITEMS_PER_BIN:
        raise ScenarioError(
            f"{field}: too many items for a bin: {len(placements)} (at most {MAX_ITEMS_PER_BIN})"
        )
    bin_size_m = np.asarray(bin_box.size_m, dtype=float)
    floor_area_m2 = float(bin_size_m[0] * bin_size_m[1])
    footprint_m2 = 0.0
    for index, placement in enumerate(placements):
        item_field = f"{field}[{index}]"
        if not placement.name:
            raise ScenarioError(f"{item_field}.name is missing")
        _check_item_name(f"{item_field}.name", placement.name)
        dims_m = np.sort(np.asarray(item_by_name(placement.name).dims_m))[::-1]
        # An item fits when some axis-aligned orientation of its box fits the bin's box.
        if np.any(dims_m > np.sort(bin_size_m)[::-1]):
            raise ScenarioError(
                f"{item_field}.name: item {placement.name!r} of size {dims_m.tolist()} m does not "
                f"fit in {bin_name} of inner size {bin_size_m.round(3).tolist()} m"
            )
        footprint_m2 += float(dims_m[0] * dims_m[1])
        if placement.X_BinItem is not None:
            X_BinItem = _check_transform(f"{item_field}.X_BinItem", placement.X_BinItem)
            p_BinItem = X_BinItem.translation()
            if np.any(np.abs(p_BinItem) > bin_size_m / 2):
                raise ScenarioError(
                    f"{item_field}.X_BinItem.translation {p_BinItem.round(4).tolist()} lies "
                    f"outside {bin_name} (inner half size {(bin_size_m / 2).round(4).tolist()} m "
                    "about the bin center)"
                )
    if footprint_m2 > MAX_FLOOR_FILL_FRACTION * floor_area_m2:
        raise ScenarioError(
            f"{field}: too many items for a bin: their footprints cover {footprint_m2:.4f} m^2, "
            f"more than {MAX_FLOOR_FILL_FRACTION:.0%} of the floor ({floor_area_m2:.4f} m^2)"
        )


def _check_ordered_place(place: OrderedPlace) -> None:
    p = _check_vector("ordered_place.p_WToteBottom_m", place.p_WToteBottom_m, 3)
    size = _check_vector("ordered_place.size_m", place.size_m, 3)
    for axis, value in zip("xyz", size, strict=True):
        _check_positive(f"ordered_place.size_m.{axis}", float(value))
    if p[2] < 0:
        raise ScenarioError(f"ordered_place.p_WToteBottom_m.z must be >= 0, got {p[2]!r}")
    _check_positive("ordered_place.wall_thickness_m", place.wall_thickness_m)
    if 2 * place.wall_thickness_m >= min(size[0], size[1]) or place.wall_thickness_m >= size[2]:
        raise ScenarioError(
            f"ordered_place.wall_thickness_m {place.wall_thickness_m!r} leaves no room inside a "
            f"tote of size {size.tolist()}"
        )


def _check_plant_config(config: MultibodyPlantConfig) -> None:
    # The humanoid's joint PD lives in the plant, which needs a discrete plant.
    _check_positive("plant_config.time_step", config.time_step)
    if config.discrete_contact_approximation not in _DISCRETE_CONTACT_APPROXIMATIONS:
        raise ScenarioError(
            "plant_config.discrete_contact_approximation must be one of "
            f"{_DISCRETE_CONTACT_APPROXIMATIONS}, got {config.discrete_contact_approximation!r}"
        )


def _check_camera(camera: CameraConfig) -> None:
    for field in ("width", "height"):
        value = getattr(camera, field)
        if value <= 0:
            raise ScenarioError(f"camera.{field} must be > 0, got {value!r}")
    for field in ("clipping_near", "clipping_far", "z_near", "z_far", "fps"):
        _check_positive(f"camera.{field}", getattr(camera, field))
    if camera.clipping_near >= camera.clipping_far:
        raise ScenarioError(
            f"camera.clipping_near {camera.clipping_near!r} must be < camera.clipping_far "
            f"{camera.clipping_far!r}"
        )
    if camera.z_near >= camera.z_far:
        raise ScenarioError(
            f"camera.z_near {camera.z_near!r} must be < camera.z_far {camera.z_far!r}"
        )
    focal = camera.focal
    if isinstance(focal, CameraConfig.FovDegrees):
        for axis in ("x", "y"):
            value = getattr(focal, axis)
            if value is not None and not 0 < value < 180:
                raise ScenarioError(f"camera.focal.{axis} must be in (0, 180) deg, got {value!r}")
        if focal.x is None and focal.y is None:
            raise ScenarioError("camera.focal needs x or y")
    else:
        for axis in ("x", "y"):
            value = getattr(focal, axis)
            if value is not None:
                _check_positive(f"camera.focal.{axis}", value)
        if focal.x is None and focal.y is None:
            raise ScenarioError("camera.focal needs x or y")
    renderer_class = camera.renderer_class
    if not isinstance(renderer_class, RenderEngineVtkParams) and renderer_class not in (
        "",
        "RenderEngineVtk",
    ):
        raise ScenarioError(
            f"camera.renderer_class must be 'RenderEngineVtk' (headless VTK), got "
            f"{renderer_class!r}"
        )
    if camera.X_PB.base_frame not in (None, ""):
        raise ScenarioError(
            "camera.X_PB.base_frame must be omitted: the camera rides on the humanoid's head "
            f"camera frame and X_PB offsets it there, got {camera.X_PB.base_frame!r}"
        )
    if not camera.X_PB.IsDeterministic():
        raise ScenarioError("camera.X_PB must be deterministic")
    if not camera.renderer_name:
        raise ScenarioError("camera.renderer_name must not be empty")
    if not (camera.rgb and camera.depth and camera.label):
        raise ScenarioError(
            "camera.rgb, camera.depth and camera.label must all be true: the pipeline needs "
            f"color, depth and labels (got rgb={camera.rgb}, depth={camera.depth}, "
            f"label={camera.label})"
        )


def _check_map(spec: MapSpec) -> None:
    _check_positive("map.voxel_size_m", spec.voxel_size_m)
    if not 2 <= spec.num_labels <= NUM_CLASSES:
        raise ScenarioError(
            f"map.num_labels must be in [2, {NUM_CLASSES}], got {spec.num_labels!r}"
        )
    _check_probability("map.p_min", spec.p_min, 0.0, 0.5)
    _check_probability("map.p_max", spec.p_max, 0.5, 1.0)
    _check_probability("map.p_miss", spec.p_miss, 0.0, 0.5)


def _check_look_around(spec: LookAroundSpec) -> None:
    if not spec.standing_heights_lowered_m:
        raise ScenarioError("look_around.standing_heights_lowered_m must not be empty")
    for index, value in enumerate(spec.standing_heights_lowered_m):
        if not 0.0 <= value <= 0.20:
            raise ScenarioError(
                f"look_around.standing_heights_lowered_m[{index}] must be in [0, 0.2] m (the "
                f"squat range), got {value!r}"
            )
    if not spec.head_pitch_offsets_deg:
        raise ScenarioError("look_around.head_pitch_offsets_deg must not be empty")
    for index, value in enumerate(spec.head_pitch_offsets_deg):
        if not -60.0 <= value <= 60.0:
            raise ScenarioError(
                f"look_around.head_pitch_offsets_deg[{index}] must be in [-60, 60], got {value!r}"
            )
    if spec.settle_before_view_s < 0:
        raise ScenarioError(
            f"look_around.settle_before_view_s must be >= 0, got {spec.settle_before_view_s!r}"
        )


def _check_gating(spec: GatingSpec) -> None:
    _check_positive("gating.max_speed_m_per_s", spec.max_speed_m_per_s)
    _check_positive("gating.max_angular_speed_rad_per_s", spec.max_angular_speed_rad_per_s)
    for field in ("dwell_s", "rgb_depth_offset_s"):
        value = getattr(spec, field)
        if value < 0 or not math.isfinite(value):
            raise ScenarioError(f"gating.{field} must be >= 0, got {value!r}")


def _check_camera_source(spec: CameraSourceSpec) -> None:
    if spec.kind not in CAMERA_SOURCE_KINDS:
        raise ScenarioError(
            f"camera_source.kind must be one of {', '.join(CAMERA_SOURCE_KINDS)}, got "
            f"{spec.kind!r}"
        )
    scheme = spec.lcm_url.split("://")[0] if "://" in spec.lcm_url else ""
    if spec.kind == "lcm" and scheme not in ("udpm", "memq", "file", "tcpq"):
        raise ScenarioError(
            "camera_source.lcm_url must be an LCM URL (udpm://, memq://, file://, tcpq://), got "
            f"{spec.lcm_url!r}"
        )
    if spec.kind == "replay" and not spec.log_file:
        raise ScenarioError("camera_source.log_file is needed for kind 'replay'")
    channels = {
        "image_channel": spec.image_channel,
        "state_channel": spec.state_channel,
        "velocity_channel": spec.velocity_channel,
    }
    for field, channel in channels.items():
        if not channel:
            raise ScenarioError(f"camera_source.{field} must not be empty")
    if len(set(channels.values())) != len(channels):
        raise ScenarioError(f"camera_source channels must differ, got {channels}")


# ---- unknown-key detection -----------------------------------------------------------------------
# yaml_load_typed reports only "The fields ['x'] were unknown to the schema" without saying where;
# walking the raw YAML against the schema first names the full key path.


class _Tagged:
    def __init__(self, tag: str, value):
        self.tag = tag
        self.value = value


class _TagTolerantLoader(yaml.SafeLoader):
    """A SafeLoader that keeps Drake's variant tags (``!Rpy``, ``!FovDegrees``) as ``_Tagged``."""


def _construct_tagged(loader: yaml.SafeLoader, tag_suffix: str, node: yaml.Node) -> _Tagged:
    if isinstance(node, yaml.MappingNode):
        value = loader.construct_mapping(node, deep=True)
    elif isinstance(node, yaml.SequenceNode):
        value = loader.construct_sequence(node, deep=True)
    else:
        value = loader.construct_scalar(node)
    return _Tagged(tag_suffix, value)


_TagTolerantLoader.add_multi_constructor("!", _construct_tagged)


def _schema_fields(schema) -> dict[str, object] | None:
    if dataclasses.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        return {field.name: hints[field.name] for field in dataclasses.fields(schema)}
    fields = getattr(schema, "__fields__", None)
    if isinstance(fields, tuple):
        return {field.name: field.type for field in fields}
    return None


def _resolve_union(schema, value):
    """Returns (member type, untagged value) for a Union/Optional schema, or the schema itself."""
    tag = value.tag if isinstance(value, _Tagged) else None
    if isinstance(value, _Tagged):
        value = value.value
    if typing.get_origin(schema) in (typing.Union, types.UnionType):
        members = [member for member in typing.get_args(schema) if member is not type(None)]
        if tag is not None:
            for member in members:
                if getattr(member, "__name__", None) == tag:
                    return member, value
            return None, value
        return (members[0] if members else None), value
    return schema, value


def _scalar_type_error(value, schema) -> str | None:
    """Returns what a scalar field should have been when ``value`` does not fit, else None."""
    is_bool = isinstance(value, bool)
    if schema is float and (is_bool or not isinstance(value, int | float)):
        return "a number"
    if schema is int and (is_bool or not isinstance(value, int)):
        return "an integer"
    if schema is bool and not is_bool:
        return "true or false"
    if schema is str and not isinstance(value, str):
        return "a string"
    return None


def _find_structure_error(value, schema, path: str) -> str | None:
    """Returns a message for the first unknown key or misplaced scalar under ``path``, else None."""
    schema, value = _resolve_union(schema, value)
    if schema is None or value is None:
        return None
    origin = typing.get_origin(schema)
    where = repr(path) if path else "the top level"
    scalar_error = _scalar_type_error(value, schema)
    if scalar_error is not None:
        return f"{where} must be {scalar_error}, got {value!r}"
    if origin is dict:
        if not isinstance(value, dict):
            return f"{where} must be a mapping, got {value!r}"
        _, value_type = typing.get_args(schema)
        for key, child in value.items():
            found = _find_structure_error(child, value_type, f"{path}.{key}" if path else str(key))
            if found:
                return found
        return None
    if origin is list:
        if not isinstance(value, list):
            return f"{where} must be a list, got {value!r}"
        (value_type,) = typing.get_args(schema)
        for index, child in enumerate(value):
            found = _find_structure_error(child, value_type, f"{path}[{index}]")
            if found:
                return found
        return None
    fields = _schema_fields(schema)
    if fields is None:
        return None
    if not isinstance(value, dict):
        return f"{where} must be a mapping of {', '.join(fields)}; got {value!r}"
    for key, child in value.items():
        key_path = f"{path}.{key}" if path else str(key)
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f" (known: {', '.join(fields)})"
            return f"unknown key {key_path!r}{hint}"
        found = _find_structure_error(child, fields[key], key_path)
        if found:
            return found
    return None
