"""Random pick scenarios: ``shelfpick scenes --out DIR --num N --seed S``.

A picking system is measured over many scenes it was not tuned on, so this module draws them the
way a new user's scenes would be: a random target bin (rows D-L by default), a random target item,
0-6 other items in the target bin, 0-2 items in each of one or two neighbouring bins, every item
dropped (no ``X_BinItem``: the station samples a drop pose from the scenario's ``random_seed`` and
physics settles it, so targets end up rotated, standing, leaning or hidden), and the shelf
displaced from its nominal pose by up to 5 cm in x and y and 5 degrees of yaw. The robot stands at
its nominal stance: the controller's shelf prior is the nominal layout and never sees the true
``X_WShelf``. Everything else is ``scenarios/default.yaml``'s, with a 320x240 camera (the paper
scenarios' size) unless told otherwise.

Scene ``i`` is drawn from ``numpy.random.default_rng([seed, i])`` alone, so a scene depends only
on the seed, its index and the settings (``--num 5`` writes the first five files of ``--num 10``).
Each draw is validated with ``load_scenario_text`` and its drop poses sampled as the station will
(``place_items``); a rejected draw (e.g. items whose footprints overfill the bin's floor) is
redrawn, keeping the scene's target bin and item counts so the requested clutter distribution is
what is written, and ``scenes.json`` counts the rejections by reason.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
from pathlib import Path

import numpy as np

from shelfpick.models.catalog import item_names
from shelfpick.models.shelf import BIN_NAMES
from shelfpick.scenarios.schema import MAX_ITEMS_PER_BIN, Scenario, load_scenario_text
from shelfpick.systems.world import place_items

# Rows D-F, G-I and J-L: the bins the humanoid reaches from its stance (row A-C is above its head).
DEFAULT_TARGET_BINS: tuple[str, ...] = BIN_NAMES[3:]
DEFAULT_CLUTTER: tuple[int, int] = (0, 6)
DEFAULT_CAMERA_SIZE: tuple[int, int] = (320, 240)
# Items in each neighbouring bin, and how many neighbouring bins get items.
NEIGHBOR_ITEMS: tuple[int, int] = (0, 2)
NUM_NEIGHBOR_BINS: tuple[int, int] = (1, 2)
# The shelf's displacement from its nominal pose (identity), uniform in +-these.
MAX_SHELF_OFFSET_M = 0.05
MAX_SHELF_YAW_DEG = 5.0
# Dropped items (up to 7 in a bin, stacked when the floor is full, cylinders sampled standing
# that may topple) need longer to come to rest than the 1.0 s the paper scenarios give items
# placed at rest.
SETTLE_TIME_S = 1.5
# Draws per scene before giving up. A crowded bin (7 items) accepts about 1 draw in 18 (their
# footprints must fit 80% of the floor), so 1000 leaves a failure chance far below 1e-9.
MAX_DRAWS_PER_SCENE = 1000
SCENES_JSON = "scenes.json"

_CAMERA_SIZE_PATTERN = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")


@dataclasses.dataclass(frozen=True)
class SceneSetConfig:
    """What ``shelfpick scenes`` draws.

    Attributes:
        num_scenes: How many scenarios to write (>= 1).
        seed: The generator's seed (>= 0); the only randomness.
        bins: The bins a target may be drawn from.
        clutter: ``(min, max)`` other items in the target bin, inclusive.
        camera_size: ``(width, height)`` of the head camera in pixels.
    """

    num_scenes: int = 10
    seed: int = 0
    bins: tuple[str, ...] = DEFAULT_TARGET_BINS
    clutter: tuple[int, int] = DEFAULT_CLUTTER
    camera_size: tuple[int, int] = DEFAULT_CAMERA_SIZE

    def validate(self) -> None:
        """Raises ValueError naming the first bad setting and its value."""
        if not self.num_scenes >= 1:
            raise ValueError(f"--num must be >= 1, got {self.num_scenes!r}")
        if not self.seed >= 0:
            raise ValueError(f"--seed must be >= 0, got {self.seed!r}")
        if not self.bins:
            raise ValueError("--bins needs at least one bin")
        for bin_name in self.bins:
            if bin_name not in BIN_NAMES:
                raise ValueError(
                    f"--bins: unknown bin {bin_name!r} (bins are {', '.join(BIN_NAMES)})"
                )
        low, high = self.clutter
        max_clutter = MAX_ITEMS_PER_BIN - 1
        if not 0 <= low <= high <= max_clutter:
            raise ValueError(
                f"--clutter MIN MAX must satisfy 0 <= MIN <= MAX <= {max_clutter} (a bin holds "
                f"at most {MAX_ITEMS_PER_BIN} items with the target), got {low} {high}"
            )
        width, height = self.camera_size
        if not (width > 0 and height > 0):
            raise ValueError(f"--camera must be WxH with positive sizes, got {width}x{height}")

    def command(self) -> str:
        """The canonical ``shelfpick scenes`` command line of these settings (without ``--out``,
        so that the files do not depend on where they are written)."""
        width, height = self.camera_size
        return (
            f"shelfpick scenes --num {self.num_scenes} --seed {self.seed} "
            f"--bins {' '.join(self.bins)} --clutter {self.clutter[0]} {self.clutter[1]} "
            f"--camera {width}x{height}"
        )


@dataclasses.dataclass(frozen=True)
class SceneDraw:
    """One drawn scene.

    Attributes:
        index: The scene's index in the set.
        random_seed: The scenario's ``random_seed`` (the items' drop poses).
        target_item: The item to pick.
        target_bin: Its bin.
        bin_contents: Bin name -> item names, bins sorted, the target among its bin's items.
        shelf_xy_m: The shelf's displacement in world x and y.
        shelf_yaw_deg: The shelf's yaw about world z.
    """

    index: int
    random_seed: int
    target_item: str
    target_bin: str
    bin_contents: dict[str, list[str]]
    shelf_xy_m: tuple[float, float]
    shelf_yaw_deg: float

    def summary(self) -> dict:
        """The scene's entry in ``scenes.json``."""
        return {
            "file": scene_file_name(self.index),
            "random_seed": self.random_seed,
            "target": {"item": self.target_item, "bin": self.target_bin},
            "bin_contents": self.bin_contents,
            "shelf_displacement": {
                "x_m": self.shelf_xy_m[0],
                "y_m": self.shelf_xy_m[1],
                "yaw_deg": self.shelf_yaw_deg,
            },
        }


@dataclasses.dataclass(frozen=True)
class GeneratedScene:
    """One validated scene and its file text.

    Attributes:
        draw: What was drawn.
        text: The scenario YAML.
        scenario: ``text`` loaded and validated.
        rejections: The rejected draws before this one, as ``(reason, message)``.
    """

    draw: SceneDraw
    text: str
    scenario: Scenario
    rejections: tuple[tuple[str, str], ...]


def scene_file_name(index: int) -> str:
    """``scene_000.yaml`` for index 0."""
    return f"scene_{index:03d}.yaml"


def parse_camera_size(text: str) -> tuple[int, int]:
    """Parses ``WxH`` (e.g. ``640x480``) into ``(width, height)``.

    Raises:
        ValueError: naming the text unless it is two positive integers joined by ``x``.
    """
    match = _CAMERA_SIZE_PATTERN.match(str(text))
    if match is None or int(match.group(1)) <= 0 or int(match.group(2)) <= 0:
        raise ValueError(
            f"--camera must be WxH with positive integers (e.g. 640x480), got {text!r}"
        )
    return int(match.group(1)), int(match.group(2))


def neighbor_bins(bin_name: str) -> tuple[str, ...]:
    """The bins sharing a wall, floor or ceiling with ``bin_name``, in bin order.

    Raises:
        ValueError: naming an unknown bin.
    """
    if bin_name not in BIN_NAMES:
        raise ValueError(f"unknown bin {bin_name!r} (bins are {', '.join(BIN_NAMES)})")
    row, col = divmod(BIN_NAMES.index(bin_name), 3)
    num_rows = len(BIN_NAMES) // 3
    cells = [(row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1)]
    return tuple(
        sorted(
            (BIN_NAMES[r * 3 + c] for r, c in cells if 0 <= r < num_rows and 0 <= c < 3),
            key=BIN_NAMES.index,
        )
    )


@dataclasses.dataclass(frozen=True)
class _SceneLayout:
    """What stays fixed across the redraws of one scene: the bins and how many items each holds."""

    target_bin: str
    num_clutter: int
    neighbor_counts: dict[str, int]


def _draw_layout(rng: np.random.Generator, config: SceneSetConfig) -> _SceneLayout:
    target_bin = str(rng.choice(config.bins))
    num_clutter = int(rng.integers(config.clutter[0], config.clutter[1] + 1))
    neighbors = neighbor_bins(target_bin)
    num_neighbors = int(rng.integers(NUM_NEIGHBOR_BINS[0], NUM_NEIGHBOR_BINS[1] + 1))
    chosen = rng.choice(len(neighbors), size=min(num_neighbors, len(neighbors)), replace=False)
    neighbor_counts = {
        neighbors[int(i)]: int(rng.integers(NEIGHBOR_ITEMS[0], NEIGHBOR_ITEMS[1] + 1))
        for i in sorted(chosen)
    }
    return _SceneLayout(target_bin, num_clutter, neighbor_counts)


def _draw_scene(rng: np.random.Generator, index: int, layout: _SceneLayout) -> SceneDraw:
    """Draws the items, the drop seed and the shelf pose of one scene with ``layout``."""
    # Every catalog item fits every bin on its own (validation rejects crowded floors), and the
    # items of one bin are distinct, so the target is unique in its bin.
    names = item_names()
    target_bin_items = [
        names[int(i)] for i in rng.choice(len(names), size=layout.num_clutter + 1, replace=False)
    ]
    target_item = target_bin_items[0]
    # The target's place in its bin's list is random too (files list items in no telling order).
    target_bin_items = [target_bin_items[int(i)] for i in rng.permutation(len(target_bin_items))]
    contents = {layout.target_bin: target_bin_items}
    for bin_name, count in layout.neighbor_counts.items():
        if count > 0:
            contents[bin_name] = [
                names[int(i)] for i in rng.choice(len(names), size=count, replace=False)
            ]
    random_seed = int(rng.integers(0, 2**31 - 1))
    # Rounded to what the file writes, so the summary and the file agree exactly.
    shelf_x, shelf_y = (
        round(float(v), 4) for v in rng.uniform(-MAX_SHELF_OFFSET_M, MAX_SHELF_OFFSET_M, size=2)
    )
    shelf_yaw = round(float(rng.uniform(-MAX_SHELF_YAW_DEG, MAX_SHELF_YAW_DEG)), 3)
    return SceneDraw(
        index=index,
        random_seed=random_seed,
        target_item=target_item,
        target_bin=layout.target_bin,
        bin_contents={bin_name: contents[bin_name] for bin_name in sorted(contents)},
        shelf_xy_m=(shelf_x, shelf_y),
        shelf_yaw_deg=shelf_yaw,
    )


# scenarios/default.yaml's blocks the generated scenes share (tests compare the loaded
# settings with the default scenario's, so a drift shows).
_ROBOT_BLOCK = """\
robot:
  base_x_m: 1.15
  base_y_m: 0.0
  base_yaw_deg: 180.0

"""

_PIPELINE_BLOCKS = """\
ordered_place:
  p_WToteBottom_m: [1.0, -0.6, 0.7]
  size_m: [0.3, 0.4, 0.12]
  wall_thickness_m: 0.01

plant_config:
  time_step: 0.005
  discrete_contact_approximation: similar

camera:
  name: head_camera
  width: {width}
  height: {height}
  focal: !FovDegrees { y: 45.0 }
  z_near: 0.2
  z_far: 3.0
  fps: 30.0
  renderer_name: vtk
  renderer_class: RenderEngineVtk

map:
  voxel_size_m: 0.005
  num_labels: 40
  target_only: false
  p_min: 0.12
  p_max: 0.97
  p_miss: 0.4
  carve_free_space: true

target_segment:
  solid_completion: true

look_around:
  standing_heights_lowered_m: [0.15, 0.10, 0.05, 0.0]
  head_pitch_offsets_deg: [-15.0, 0.0, 15.0]
  head_yaw_toward_bin: true
  settle_before_view_s: 1.0

gating:
  max_speed_m_per_s: 0.01
  max_angular_speed_rad_per_s: 0.02
  dwell_s: 0.3

visualization:
  meshcat: true
  record_html: true

"""


def _pipeline_blocks(width: int, height: int) -> str:
    """The tote, plant, camera (``width`` x ``height``), map, look-around, gating and
    visualization blocks."""
    return _PIPELINE_BLOCKS.replace("{width}", str(width)).replace("{height}", str(height))


def scene_yaml(draw: SceneDraw, config: SceneSetConfig) -> str:
    """The scenario YAML of ``draw``: ``scenarios/default.yaml``'s blocks but for the scene's own
    name, seed, output_dir, shelf pose, bins, target, camera size and settle time."""
    width, height = config.camera_size
    bins = "".join(
        f"  {bin_name}:\n" + "".join(f"    - name: {name}\n" for name in names)
        for bin_name, names in draw.bin_contents.items()
    )
    return f"""\
# Generated by `shelfpick scenes`: scene {draw.index} of {config.num_scenes}, seed {config.seed}.
# Command: {config.command()}
# Regenerate rather than edit. Every item is dropped at a random pose drawn from random_seed and
# settles under physics; the shelf is displaced from its nominal pose, the robot is not.
# Schema: shelfpick.scenarios.schema.Scenario (unknown keys are errors).
# Units: meters, degrees, seconds.
name: scene_{draw.index:03d}_seed{config.seed}
random_seed: {draw.random_seed}
output_dir: out/scenes_seed{config.seed}/scene_{draw.index:03d}

# The true shelf pose; the controller only knows the nominal one (identity) and localizes it.
X_WShelf:
  translation: [{draw.shelf_xy_m[0]:.4f}, {draw.shelf_xy_m[1]:.4f}, 0.0]
  rotation: !Rpy {{ deg: [0.0, 0.0, {draw.shelf_yaw_deg:.3f}] }}

{_ROBOT_BLOCK}bin_contents:
{bins}
target:
  item: {draw.target_item}
  bin: {draw.target_bin}

{_pipeline_blocks(width, height)}settle_time_s: {SETTLE_TIME_S}
"""


def _rejection_reason(stage: str, message: str) -> str:
    """A short category of a rejected draw, for the counts in ``scenes.json``."""
    if stage == "drop":
        return "drop poses: items do not fit side by side or stacked"
    if "footprints cover" in message:
        return "validation: item footprints overfill the bin floor"
    if "too many items" in message:
        return "validation: too many items for a bin"
    if "does not fit" in message:
        return "validation: item does not fit its bin"
    return "validation: other"


def generate_scene(config: SceneSetConfig, index: int) -> GeneratedScene:
    """Draws scene ``index`` of the set, redrawing rejected draws.

    Raises:
        ValueError: naming the scene and the last rejection when ``MAX_DRAWS_PER_SCENE`` draws
            were all rejected (e.g. ``--clutter`` too high for the items to fit a bin).
    """
    rng = np.random.default_rng([config.seed, index])
    layout = _draw_layout(rng, config)
    rejections: list[tuple[str, str]] = []
    for _ in range(MAX_DRAWS_PER_SCENE):
        draw = _draw_scene(rng, index, layout)
        text = scene_yaml(draw, config)
        try:
            scenario = load_scenario_text(text, source=scene_file_name(index))
        except ValueError as error:
            rejections.append((_rejection_reason("validate", str(error)), str(error)))
            continue
        try:
            # The station samples the same drop poses from random_seed; check they exist.
            place_items(scenario.bin_contents, scenario.random_seed, scenario.X_WShelf_rigid())
        except ValueError as error:
            rejections.append((_rejection_reason("drop", str(error)), str(error)))
            continue
        return GeneratedScene(draw, text, scenario, tuple(rejections))
    raise ValueError(
        f"scene {index}: all {MAX_DRAWS_PER_SCENE} draws of {layout.num_clutter + 1} items in "
        f"{layout.target_bin} were rejected (last: {rejections[-1][1]}); lower --clutter"
    )


def generate_scenes(config: SceneSetConfig) -> list[GeneratedScene]:
    """Draws the whole set (validating ``config`` first).

    Raises:
        ValueError: naming a bad setting, or a scene that could not be drawn.
    """
    config.validate()
    return [generate_scene(config, index) for index in range(config.num_scenes)]


def scenes_manifest(config: SceneSetConfig, scenes: list[GeneratedScene]) -> dict:
    """The content of ``scenes.json``: the command, the settings, each scene, the rejections."""
    reasons: dict[str, int] = {}
    examples: dict[str, str] = {}
    for scene in scenes:
        for reason, message in scene.rejections:
            reasons[reason] = reasons.get(reason, 0) + 1
            examples.setdefault(reason, message)
    return {
        "command": config.command(),
        "seed": config.seed,
        "num_scenes": config.num_scenes,
        "settings": {
            "target_bins": list(config.bins),
            "clutter": list(config.clutter),
            "neighbor_bins": list(NUM_NEIGHBOR_BINS),
            "items_per_neighbor_bin": list(NEIGHBOR_ITEMS),
            "max_shelf_offset_m": MAX_SHELF_OFFSET_M,
            "max_shelf_yaw_deg": MAX_SHELF_YAW_DEG,
            "camera": f"{config.camera_size[0]}x{config.camera_size[1]}",
            "settle_time_s": SETTLE_TIME_S,
            "max_draws_per_scene": MAX_DRAWS_PER_SCENE,
        },
        "rejected_draws": sum(reasons.values()),
        "rejected_draws_by_reason": dict(sorted(reasons.items())),
        "rejection_examples": dict(sorted(examples.items())),
        "scenes": [
            {**scene.draw.summary(), "rejected_draws": len(scene.rejections)} for scene in scenes
        ],
    }


def write_scenes(out_dir: str | Path, config: SceneSetConfig) -> dict:
    """Draws the set and writes ``scene_000.yaml`` ... and ``scenes.json`` into ``out_dir``.

    Every scene is validated before anything is written, so a failure leaves no partial set.

    Returns:
        The manifest written to ``scenes.json``.

    Raises:
        ValueError: naming a bad setting, or a scene that could not be drawn.
    """
    scenes = generate_scenes(config)
    manifest = scenes_manifest(config, scenes)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for scene in scenes:
        (out_dir / scene_file_name(scene.draw.index)).write_text(scene.text)
    (out_dir / SCENES_JSON).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def add_scenes_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds ``--out``, ``--num``, ``--seed``, ``--bins``, ``--clutter`` and ``--camera``."""
    parser.add_argument("--out", required=True, help="directory to write the scenarios into")
    parser.add_argument("--num", type=int, required=True, help="number of scenarios (>= 1)")
    parser.add_argument("--seed", type=int, required=True, help="generator seed (>= 0)")
    parser.add_argument(
        "--bins",
        nargs="+",
        default=list(DEFAULT_TARGET_BINS),
        metavar="BIN",
        help="bins a target may be drawn from (default: bin_D .. bin_L)",
    )
    parser.add_argument(
        "--clutter",
        nargs=2,
        type=int,
        default=list(DEFAULT_CLUTTER),
        metavar=("MIN", "MAX"),
        help="other items in the target bin, inclusive (default: 0 6)",
    )
    parser.add_argument(
        "--camera",
        default=f"{DEFAULT_CAMERA_SIZE[0]}x{DEFAULT_CAMERA_SIZE[1]}",
        metavar="WxH",
        help="head camera size in pixels (default: 320x240)",
    )


def scenes_command(args: argparse.Namespace) -> int:
    """Handler of ``shelfpick scenes``; returns 0 (bad arguments raise ValueError)."""
    config = SceneSetConfig(
        num_scenes=args.num,
        seed=args.seed,
        bins=tuple(dict.fromkeys(args.bins)),  # a repeated bin must not weigh more
        clutter=(args.clutter[0], args.clutter[1]),
        camera_size=parse_camera_size(args.camera),
    )
    manifest = write_scenes(args.out, config)
    print(
        f"wrote {manifest['num_scenes']} scenarios and {SCENES_JSON} to {args.out} "
        f"({manifest['rejected_draws']} draws rejected)"
    )
    return 0
