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
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from shelfpick.models.humanoid import HEAD_JOINTS
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.progress import Progress
from shelfpick.scenarios.measurement import head_camera_images
from shelfpick.scenarios.outputs import OutputWriter, save_meshcat_html, save_views_png
from shelfpick.scenarios.pipeline import make_meshcat, make_station
from shelfpick.scenarios.scenario_args import add_scenario_arguments, scenario_from_args
from shelfpick.scenarios.schema import Scenario
from shelfpick.systems.station import (
    fix_humanoid_posture,
    head_positions_looking_at,
    item_inside_bin,
    item_speed_m_per_s,
    nominal_humanoid_positions,
)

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


def add_look_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``look`` subcommand's arguments: SCENARIO, ``--out``, ``--no-meshcat``."""
    add_scenario_arguments(parser)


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
        show_progress: Show the settle simulation's progress.

    Returns:
        The measured result.
    """
    timings_s: dict[str, float] = {}
    start = time.perf_counter()
    writer = OutputWriter(output_dir)
    meshcat = make_meshcat(scenario) if use_meshcat and scenario.visualization.meshcat else None
    station = make_station(scenario, meshcat)
    timings_s["build_station"] = time.perf_counter() - start

    simulator = _settle(station, scenario, show_progress, timings_s)
    context = simulator.get_context()
    plant_context = station.plant_context(context)
    items = {name: _item_state(station, plant_context, name) for name in station.items}
    all_items_in_bins = all(entry["inside_bin"] and entry["at_rest"] for entry in items.values())

    tick = time.perf_counter()
    color, labels, depth = head_camera_images(station, context)
    X_WC = station.diagram.GetOutputPort("X_WC").Eval(context)
    timings_s["render"] = time.perf_counter() - tick
    target_pixel_count = int(np.count_nonzero(labels == scenario.target_label))

    tick = time.perf_counter()
    title = f"{scenario.name}: target {scenario.target.item} in {scenario.target.bin}"
    writer.save("views.png", lambda path: save_views_png(path, color, labels, depth, title))
    timings_s["views_png"] = time.perf_counter() - tick
    if station.meshcat_visualizer is not None and scenario.visualization.record_html:
        tick = time.perf_counter()
        writer.save(
            "meshcat.html",
            lambda path: save_meshcat_html(path, meshcat, station.meshcat_visualizer),
        )
        timings_s["meshcat_html"] = time.perf_counter() - tick
    head_positions = {
        name: float(station.plant.GetJointByName(name, station.humanoid).GetOnePosition(
            plant_context))
        for name in HEAD_JOINTS
    }
    timings_s["total"] = time.perf_counter() - start
    result = RunResult(
        scenario=scenario.name,
        scenario_file=scenario_file,
        target_item=scenario.target.item,
        target_bin=scenario.target.bin,
        random_seed=scenario.random_seed,
        all_items_in_bins=all_items_in_bins,
        items=items,
        target_label=scenario.target_label,
        target_pixel_count=target_pixel_count,
        image_size=[int(labels.shape[1]), int(labels.shape[0])],
        X_WC={
            "translation": X_WC.translation().tolist(),
            "rotation_rpy_deg": np.rad2deg(X_WC.rotation().ToRollPitchYaw().vector()).tolist(),
            "matrix": X_WC.GetAsMatrix4().tolist(),
        },
        head_positions_rad=head_positions,
        timings_s={key: round(value, 4) for key, value in timings_s.items()},
        files=[*writer.files, "result.json"],
    )
    writer.write_json("result.json", dataclasses.asdict(result))
    return result


def _settle(station, scenario: Scenario, show_progress: bool, timings_s: dict) -> Simulator:
    """Holds the humanoid looking at the target bin while the items settle."""
    target_bin_W = bin_inner_box_W(scenario.target.bin, station.X_WShelf).X_ShelfBin.translation()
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
    if station.meshcat_visualizer is not None and scenario.visualization.record_html:
        station.meshcat_visualizer.StartRecording(set_transforms_while_recording=False)
    tick = time.perf_counter()
    num_steps = max(1, int(np.ceil(scenario.settle_time_s / SETTLE_STEP_S)))
    with Progress(num_steps, "settling", "step", enabled=show_progress) as progress:
        for step in range(1, num_steps + 1):
            simulator.AdvanceTo(min(step * SETTLE_STEP_S, scenario.settle_time_s))
            progress.set(step)
    timings_s["settle_simulation"] = time.perf_counter() - tick
    timings_s["settle_realtime_factor"] = scenario.settle_time_s / max(
        timings_s["settle_simulation"], 1e-9
    )
    return simulator


def _item_state(station, plant_context, name: str) -> dict:
    """Where an item is after settling and whether it rests in its bin (ground truth)."""
    speed = item_speed_m_per_s(station, plant_context, name)
    X_WItem = station.plant.EvalBodyPoseInWorld(plant_context, station.item_body(name))
    return {
        "item": station.item_names[name],
        "bin": station.item_bins[name],
        "inside_bin": item_inside_bin(station, plant_context, name),
        "at_rest": speed < REST_SPEED_M_PER_S,
        "speed_m_per_s": speed,
        "p_WItem": X_WItem.translation().tolist(),
    }
