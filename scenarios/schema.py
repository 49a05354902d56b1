"""The typed scenario schema: what one shelfpick run is made of, loaded from YAML.

A scenario is a YAML file read by ``pydrake.common.yaml.yaml_load_typed`` into the ``Scenario``
dataclass below (unknown keys are errors), then checked by ``validate_scenario``. The scenario
embeds the library's own config types rather than mirroring them: Drake's ``CameraConfig`` and
``MultibodyPlantConfig``, ``pydrake.common.schema.Transform`` for poses (``translation`` +
``rotation: !Rpy {deg: [roll, pitch, yaw]}``), and shelfpick's ``LabelMapConfig`` (``map``),
``TargetSegmentConfig``, ``LookAroundConfig``, ``LabelMapFusionConfig`` (``gating``),
``SensorFaultsConfig`` (``faults``) and ``CameraSourceConfig``. Each validates itself;
``validate_scenario`` calls them with the field's path, so every problem is reported as ONE
``ScenarioError`` (a ``ValueError``) whose message names the file, the field (a dotted path, e.g.
``bin_contents.bin_H[2].name``) and the bad value.

(No ``from __future__ import annotations`` here: ``yaml_load_typed`` reads the dataclass field
types at run time and needs them as real types, not strings.)

Frames: W is the world (z up, floor at z = 0); ``X_WShelf`` places the shelf (its picking face looks
along the shelf's +x); an item's optional pose ``X_BinItem`` is given in the bin frame of
``shelfpick.models.shelf.bin_inner_box`` (the center of the bin's free inner box, x toward the
picking face, z up).
"""

import dataclasses
import difflib
import math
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
from shelfpick.models.scene_config import (
    ItemPlacement,
    OrderedPlace,
    RobotStance,
    finite_vector,
)
from shelfpick.models.shelf import BIN_NAMES, bin_inner_box
from shelfpick.perception.label_map import LabelMapConfig
from shelfpick.perception.sensor_noise import SensorFaultsConfig
from shelfpick.perception.target_segment import TargetSegmentConfig
from shelfpick.planning.look_around import LookAroundConfig
from shelfpick.scenarios.yaml_structure import find_structure_error, load_tag_tolerant
from shelfpick.systems.camera_source import CameraSourceConfig
from shelfpick.systems.item_sleep import ItemSleepConfig
from shelfpick.systems.label_map_fusion import LabelMapFusionConfig

# APC 2016 bins held at most 10 items; more than that cannot be dropped into one bin.
MAX_ITEMS_PER_BIN = 10
# The items of a bin must fit on its floor lying flat on their largest face, with room to spare so
# the drop sampler can place them apart.
MAX_FLOOR_FILL_FRACTION = 0.8

_DISCRETE_CONTACT_APPROXIMATIONS = ("sap", "lagged", "similar", "tamsi")


class ScenarioError(ValueError):
    """A scenario file is malformed or inconsistent; the message names the field and value."""


@dataclasses.dataclass
class TargetSpec:
    """The order: the item to pick and the bin it is in.

    Attributes:
        item: The target's catalog name.
        bin: Its bin.
        contents_listed: The order also lists what the bin holds (by name, as an APC task file
            does): the segmentation is restricted to those items and the background.
    """

    item: str = ""
    bin: str = ""
    contents_listed: bool = True


@dataclasses.dataclass
class MeshcatConfig:
    """Meshcat output of a run.

    Attributes:
        meshcat: Draw the run in Meshcat.
        record_html: Record the run and save it as ``meshcat.html`` (needs ``meshcat``).
        publish_period_s: Period of the Meshcat illustration publisher.
    """

    meshcat: bool = True
    record_html: bool = True
    publish_period_s: float = 1.0 / 32.0

    def validate(self, prefix: str = "MeshcatConfig") -> None:
        """Raises ValueError naming a bad publish period."""
        if not (self.publish_period_s > 0 and math.isfinite(self.publish_period_s)):
            raise ValueError(
                f"{prefix}.publish_period_s must be > 0, got {self.publish_period_s!r}"
            )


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
    # The "similar" approximation keeps resting items still at 5 ms steps ("sap" tips them).
    return MultibodyPlantConfig(time_step=5e-3, discrete_contact_approximation="similar")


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
        item_sleep: When the simulation stops integrating items at rest far from the robot.
        camera: The head RGB-D camera (``renderer_class`` must be ``RenderEngineVtk``).
        map: The label occupancy map.
        target_segment: How the target's segment is taken from the map.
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
    item_sleep: ItemSleepConfig = dataclasses.field(default_factory=ItemSleepConfig)
    camera: CameraConfig = dataclasses.field(default_factory=_default_camera)
    map: LabelMapConfig = dataclasses.field(default_factory=LabelMapConfig)
    target_segment: TargetSegmentConfig = dataclasses.field(default_factory=TargetSegmentConfig)
    look_around: LookAroundConfig = dataclasses.field(default_factory=LookAroundConfig)
    gating: LabelMapFusionConfig = dataclasses.field(default_factory=LabelMapFusionConfig)
    visualization: MeshcatConfig = dataclasses.field(default_factory=MeshcatConfig)
    settle_time_s: float = 1.0
    faults: SensorFaultsConfig = dataclasses.field(default_factory=SensorFaultsConfig)
    camera_source: CameraSourceConfig = dataclasses.field(default_factory=CameraSourceConfig)

    def X_WShelf_rigid(self) -> RigidTransform:
        """Returns ``X_WShelf`` as a RigidTransform."""
        return self.X_WShelf.GetDeterministicValue()

    @property
    def target_label(self) -> int:
        """The target item's catalog label."""
        return item_by_name(self.target.item).label

    @property
    def allowed_labels(self) -> list[int] | None:
        """The labels of the target bin's items when the order lists them, else None."""
        if not self.target.contents_listed:
            return None
        contents = self.bin_contents.get(self.target.bin, [])
        return sorted({item_by_name(placement.name).label for placement in contents})

    @property
    def camera_period_s(self) -> float:
        """The head camera's frame period."""
        return 1.0 / self.camera.fps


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
        raw = load_tag_tolerant(text)
    except yaml.YAMLError as error:
        raise ScenarioError(f"{source}: not valid YAML: {error}") from None
    if not isinstance(raw, dict):
        raise ScenarioError(
            f"{source}: a scenario must be a YAML mapping of fields, got {type(raw).__name__}"
        )
    structure_error = find_structure_error(raw, Scenario)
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
    _check_transform("X_WShelf", scenario.X_WShelf)
    if scenario.settle_time_s < 0 or not math.isfinite(scenario.settle_time_s):
        raise ScenarioError(f"settle_time_s must be >= 0, got {scenario.settle_time_s!r}")
    for bin_name, placements in scenario.bin_contents.items():
        if bin_name not in BIN_NAMES:
            raise ScenarioError(
                _unknown_bin_message(f"bin_contents.{bin_name}", bin_name, BIN_NAMES)
            )
        _check_bin_contents(bin_name, placements, bin_inner_box(bin_name))
    _check_target(scenario)
    _check_plant_config(scenario.plant_config)
    _check_camera(scenario.camera)
    if not 2 <= scenario.map.num_labels <= NUM_CLASSES:
        raise ScenarioError(
            f"map.num_labels must be in [2, {NUM_CLASSES}], got {scenario.map.num_labels!r}"
        )
    # Each embedded config checks itself; the field path makes its message point into the file.
    for field in ("robot", "ordered_place", "item_sleep", "map", "look_around", "gating",
                  "visualization", "faults", "camera_source"):
        try:
            getattr(scenario, field).validate(field)
        except ValueError as error:
            raise ScenarioError(str(error)) from None


def _check_target(scenario: Scenario) -> None:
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


# ---- semantic checks of the Drake configs and the scene ----------------------------------------


def _check_finite(field: str, value: float) -> None:
    if not math.isfinite(value):
        raise ScenarioError(f"{field} must be finite, got {value!r}")


def _check_positive(field: str, value: float) -> None:
    if not (value > 0 and math.isfinite(value)):
        raise ScenarioError(f"{field} must be > 0, got {value!r}")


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
    try:
        finite_vector(f"{field}.translation", list(X.translation()))
    except ValueError as error:
        raise ScenarioError(str(error)) from None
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


def item_footprint_m2(item_name: str) -> float:
    """The floor an item covers lying on its largest face (what a bin's floor check counts)."""
    dims_m = np.sort(np.asarray(item_by_name(item_name).dims_m))[::-1]
    return float(dims_m[0] * dims_m[1])


def bin_floor_allowance_m2(bin_name: str) -> float:
    """How much of ``bin_name``'s floor its items' footprints may cover together."""
    size_m = np.asarray(bin_inner_box(bin_name).size_m, dtype=float)
    return MAX_FLOOR_FILL_FRACTION * float(size_m[0] * size_m[1])


def check_bin_items(bin_name: str, item_names: list[str]) -> None:
    """Checks that the named items fit ``bin_name`` together (as a scenario's bin contents are
    checked: how many, each one's size, their footprints on the floor).

    Raises:
        ScenarioError: naming the bin and what does not fit.
    """
    if bin_name not in BIN_NAMES:
        raise ScenarioError(_unknown_bin_message(f"bin_contents.{bin_name}", bin_name, BIN_NAMES))
    placements = [ItemPlacement(name=name) for name in item_names]
    _check_bin_contents(bin_name, placements, bin_inner_box(bin_name))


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
        footprint_m2 += item_footprint_m2(placement.name)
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
