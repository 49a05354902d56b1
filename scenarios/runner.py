"""``shelfpick look``: build a scenario's world, let the bin settle, look at it, save what happened.

The run loads the scenario, builds the station, holds the humanoid in its nominal posture with the
head aimed at the target bin while the items settle (``settle_time_s`` of simulated time), renders
the head camera, and writes to the output directory:

* ``meshcat.html``: the Meshcat recording of the run (a self-contained page), when Meshcat is on;
* ``views.png``: the head camera's color | label (catalog ids, fixed palette) | depth images;
* ``result.json``: scenario name, target, bin, seed, whether every item rests inside its bin after
  settling, the target's pixel count in the label image, the camera pose, wall-clock timings.

The settle check and the pixel count read ground truth (the plant's state, the renderer's labels):
this is measurement code, not part of the pipeline.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from shelfpick.scenarios.schema import Scenario, default_scenario_path, load_scenario

SETTLE_STEP_S = 0.05
# An item is at rest when its translational speed is below this.
REST_SPEED_M_PER_S = 0.02


@dataclasses.dataclass
class RunResult:
    """What ``run_scenario`` measured (also written as ``result.json``)."""

    scenario: str
    scenario_file: str
    target_item: str
    target_bin: str
    random_seed: int
    all_items_in_bins: bool
    items: dict[str, dict]
    target_label: int
    target_pixel_count: int
    image_size: list[int]
    X_WC: dict[str, list[float]]
    head_positions_rad: dict[str, float]
    timings_s: dict[str, float]
    files: list[str]


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the arguments ``look`` and ``run`` share: SCENARIO, --out, --no-meshcat."""
    parser.add_argument(
        "scenario",
        nargs="?",
        default=None,
        metavar="SCENARIO.yaml",
        help="the scenario file (default: the packaged default scenario)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="output directory (default: the scenario's output_dir)",
    )
    parser.add_argument(
        "--no-meshcat",
        action="store_true",
        help="do not start Meshcat (no meshcat.html)",
    )


def scenario_from_args(args: argparse.Namespace) -> tuple[Path, Scenario, Path]:
    """Loads the scenario named by :func:`add_run_arguments`' arguments.

    Returns:
        ``(scenario_path, scenario, output_dir)``: the packaged default scenario when none was
        given, and ``--out`` or else the scenario's ``output_dir``.
    """
    scenario_path = Path(args.scenario) if args.scenario else default_scenario_path()
    scenario = load_scenario(scenario_path)
    output_dir = Path(args.out) if args.out is not None else Path(scenario.output_dir)
    return scenario_path, scenario, output_dir


def run_command(args: argparse.Namespace) -> int:
    """Handles ``shelfpick look``; returns the exit code."""
    scenario_path, scenario, output_dir = scenario_from_args(args)
    result = run_scenario(
        scenario,
        output_dir,
        use_meshcat=not args.no_meshcat,
        scenario_file=str(scenario_path),
    )
    status = "all items rest in their bins" if result.all_items_in_bins else "ITEMS LEFT BINS"
    print(
        f"shelfpick look: {result.scenario}: {status}; target {result.target_item} "
        f"({result.target_pixel_count} px) -> {output_dir}"
    )
    return 0


def run_scenario(
    scenario: Scenario,
    output_dir: Path,
    use_meshcat: bool = True,
    scenario_file: str = "",
    show_progress: bool = True,
) -> RunResult:
    """Runs ``scenario`` and writes ``meshcat.html``, ``views.png`` and ``result.json``.

    Args:
        scenario: A validated scenario.
        output_dir: Created if missing.
        use_meshcat: Start Meshcat (when the scenario's visualization also asks for it).
        scenario_file: Recorded in the result.
        show_progress: Show a tqdm bar for the settle simulation.

    Returns:
        The measured result.
    """
    # Drake and matplotlib load lazily so that ``shelfpick --help`` and schema errors are fast.
    from pydrake.geometry import Meshcat
    from pydrake.systems.analysis import Simulator
    from tqdm import tqdm

    from shelfpick.models.catalog import item_by_name
    from shelfpick.systems.station import (
        build_station,
        fix_humanoid_posture,
        head_positions_looking_at,
        item_inside_bin,
        item_speed_m_per_s,
        nominal_humanoid_positions,
    )

    timings_s: dict[str, float] = {}
    start = time.perf_counter()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)

    meshcat = None
    if use_meshcat and scenario.visualization.meshcat:
        meshcat = Meshcat()
        _set_meshcat_view(meshcat, scenario)
    station = build_station(scenario, meshcat=meshcat)
    timings_s["build_station"] = time.perf_counter() - start

    target_bin_W = _bin_center_W(station, scenario.target.bin)
    q_posture = head_positions_looking_at(
        station, nominal_humanoid_positions(station), target_bin_W
    )

    simulator = Simulator(station.diagram)
    diagram_context = simulator.get_mutable_context()
    station.plant.SetPositions(
        station.plant_context(diagram_context), station.humanoid, q_posture
    )
    fix_humanoid_posture(station, diagram_context, q_posture)
    simulator.set_target_realtime_rate(0.0)
    simulator.Initialize()

    recording = station.meshcat_visualizer is not None and scenario.visualization.record_html
    if recording:
        station.meshcat_visualizer.StartRecording(set_transforms_while_recording=False)

    tick = time.perf_counter()
    num_steps = max(1, int(np.ceil(scenario.settle_time_s / SETTLE_STEP_S)))
    for step in tqdm(
        range(1, num_steps + 1),
        desc="settling",
        unit="step",
        disable=not show_progress,
        leave=False,
    ):
        simulator.AdvanceTo(min(step * SETTLE_STEP_S, scenario.settle_time_s))
    timings_s["settle_simulation"] = time.perf_counter() - tick
    timings_s["settle_realtime_factor"] = scenario.settle_time_s / max(
        timings_s["settle_simulation"], 1e-9
    )

    plant_context = station.plant_context(diagram_context)
    items = {}
    for name in station.items:
        inside = item_inside_bin(station, plant_context, name)
        speed = item_speed_m_per_s(station, plant_context, name)
        X_WItem = station.plant.EvalBodyPoseInWorld(plant_context, station.item_body(name))
        items[name] = {
            "item": station.item_names[name],
            "bin": station.item_bins[name],
            "inside_bin": inside,
            "at_rest": speed < REST_SPEED_M_PER_S,
            "speed_m_per_s": speed,
            "p_WItem": X_WItem.translation().tolist(),
        }
    all_items_in_bins = all(entry["inside_bin"] and entry["at_rest"] for entry in items.values())

    tick = time.perf_counter()
    color = station.diagram.GetOutputPort("color_image").Eval(diagram_context).data
    depth = station.diagram.GetOutputPort("depth_image").Eval(diagram_context).data
    labels = station.diagram.GetOutputPort("catalog_label_image").Eval(diagram_context).data
    X_WC = station.diagram.GetOutputPort("X_WC").Eval(diagram_context)
    timings_s["render"] = time.perf_counter() - tick

    target_label = item_by_name(scenario.target.item).label
    labels_2d = np.squeeze(labels, axis=2)
    target_pixel_count = int(np.count_nonzero(labels_2d == target_label))

    files = []
    tick = time.perf_counter()
    save_views_png(
        output_dir / "views.png",
        color[:, :, :3],
        labels_2d,
        np.squeeze(depth, axis=2),
        title=f"{scenario.name}: target {scenario.target.item} in {scenario.target.bin}",
    )
    files.append("views.png")
    timings_s["views_png"] = time.perf_counter() - tick

    if recording:
        tick = time.perf_counter()
        station.meshcat_visualizer.StopRecording()
        station.meshcat_visualizer.PublishRecording()
        (output_dir / "meshcat.html").write_text(meshcat.StaticHtml())
        files.append("meshcat.html")
        timings_s["meshcat_html"] = time.perf_counter() - tick

    head_joint_names = _head_joint_names()
    head_positions = {
        joint_name: float(
            station.plant.GetJointByName(joint_name, station.humanoid).GetOnePosition(
                plant_context
            )
        )
        for joint_name in head_joint_names
    }
    timings_s["total"] = time.perf_counter() - start
    files.append("result.json")
    result = RunResult(
        scenario=scenario.name,
        scenario_file=scenario_file,
        target_item=scenario.target.item,
        target_bin=scenario.target.bin,
        random_seed=scenario.random_seed,
        all_items_in_bins=all_items_in_bins,
        items=items,
        target_label=target_label,
        target_pixel_count=target_pixel_count,
        image_size=[int(labels_2d.shape[1]), int(labels_2d.shape[0])],
        X_WC={
            "translation": X_WC.translation().tolist(),
            "rotation_rpy_deg": np.rad2deg(X_WC.rotation().ToRollPitchYaw().vector()).tolist(),
            "matrix": X_WC.GetAsMatrix4().tolist(),
        },
        head_positions_rad=head_positions,
        timings_s={key: round(value, 4) for key, value in timings_s.items()},
        files=files,
    )
    (output_dir / "result.json").write_text(json.dumps(dataclasses.asdict(result), indent=2))
    return result


def label_palette(num_labels: int = 40) -> np.ndarray:
    """Returns a fixed ``(num_labels, 3)`` uint8 palette: black background, distinct item colors.

    The colors are the PASCAL VOC bit-interleaving palette, the one FCN visualizations use.
    """
    palette = np.zeros((num_labels, 3), dtype=np.uint8)
    for label in range(num_labels):
        value, r, g, b = label, 0, 0, 0
        for bit in range(8):
            r |= ((value >> 0) & 1) << (7 - bit)
            g |= ((value >> 1) & 1) << (7 - bit)
            b |= ((value >> 2) & 1) << (7 - bit)
            value >>= 3
        palette[label] = (r, g, b)
    return palette


def save_views_png(
    path: Path,
    color_rgb: np.ndarray,
    catalog_labels: np.ndarray,
    depth_m: np.ndarray,
    title: str = "",
) -> None:
    """Saves color | label | depth side by side with titles (matplotlib, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from shelfpick.models.catalog import NUM_CLASSES, label_names

    palette = label_palette(NUM_CLASSES)
    label_rgb = palette[np.clip(catalog_labels, 0, NUM_CLASSES - 1)]
    finite_depth = np.where(np.isfinite(depth_m), depth_m, np.nan)
    present = [int(label) for label in np.unique(catalog_labels) if 0 < label < NUM_CLASSES]
    names = label_names()

    figure, axes = plt.subplots(1, 3, figsize=(15, 4.4), constrained_layout=True)
    axes[0].imshow(color_rgb)
    axes[0].set_title("color")
    axes[1].imshow(label_rgb, interpolation="nearest")
    axes[1].set_title("label (catalog ids)")
    for label in present:
        axes[1].plot([], [], "s", color=palette[label] / 255.0, label=f"{label} {names[label]}")
    if present:
        axes[1].legend(loc="lower left", fontsize=7, framealpha=0.8)
    depth_image = axes[2].imshow(finite_depth, cmap="viridis")
    axes[2].set_title("depth [m]")
    figure.colorbar(depth_image, ax=axes[2], fraction=0.046)
    for axis in axes:
        axis.set_xticks([])
        axis.set_yticks([])
    if title:
        figure.suptitle(title)
    figure.savefig(path, dpi=90)
    plt.close(figure)


def _bin_center_W(station, bin_name: str) -> np.ndarray:
    from shelfpick.models.shelf import bin_inner_box_W

    return bin_inner_box_W(bin_name, station.X_WShelf).X_ShelfBin.translation()


def _head_joint_names() -> tuple[str, ...]:
    from shelfpick.models.humanoid import HEAD_JOINTS

    return tuple(HEAD_JOINTS)


def _set_meshcat_view(meshcat, scenario: Scenario) -> None:
    """Points Meshcat's camera at the robot and the shelf's picking face, from the front-left."""
    X_WShelf = scenario.X_WShelf_rigid()
    stance = scenario.robot
    p_WRobot = np.array([stance.base_x_m, stance.base_y_m, 0.0])
    target_in_world = (X_WShelf.translation() + p_WRobot) / 2 + np.array([0.0, 0.0, 1.0])
    # Stand off along the shelf's front normal and to its side, so both the robot's profile and
    # the bins are in view.
    R_WShelf = X_WShelf.rotation().matrix()
    camera_in_world = target_in_world + R_WShelf @ np.array([2.3, 1.1, 0.0]) + [0.0, 0.0, 0.6]
    meshcat.SetCameraPose(camera_in_world, target_in_world)
