"""``shelfpick run`` end to end: localize, look around, fuse, reach, grasp, place, and measure.

:func:`run` is the recipe: build the diagram
(:func:`shelfpick.scenarios.pipeline.build_pick_diagram`), simulate it while a
:class:`shelfpick.scenarios.measurement.PickMeasurer` measures every step against the plant's
truth, then write the outputs (:mod:`shelfpick.scenarios.outputs`): ``result.json``, ``map.npz``
(the map the reach was planned on), ``views.csv``, ``views.png``, ``iou_vs_time.png`` and
``meshcat.html``.
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from shelfpick.models.catalog import item_by_label
from shelfpick.planning.look_around import LOOK_AROUND_MODES
from shelfpick.progress import Progress
from shelfpick.scenarios.measurement import (
    NAN_MEASURES,
    VIEW_KEYS,
    PickMeasurer,
    read_port,
    true_target_bin_box,
)
from shelfpick.scenarios.outputs import (
    OutputWriter,
    plot_iou_vs_time,
    save_meshcat_html,
    save_views_png,
    write_views_csv,
)
from shelfpick.scenarios.pipeline import (
    PickSystems,
    build_pick_diagram,
    make_meshcat,
)
from shelfpick.scenarios.scenario_args import add_scenario_arguments, scenario_from_args
from shelfpick.scenarios.schema import Scenario
from shelfpick.stage_timer import stage
from shelfpick.systems.item_sleep import ItemSleeper
from shelfpick.systems.lcm_log import LcmLogWriter
from shelfpick.systems.perception_diagram import SEGMENTERS
from shelfpick.systems.picking_controller import PickMode
from shelfpick.systems.sensor_faults import frames_counts

STEP_S = 0.05
# failure_reason values the runner adds to the controller's (systems.picking_controller).
RUN_CRASHED = "crashed"
RUN_TIMED_OUT = "timed_out"
NOT_PLACED = "not_placed"


@dataclasses.dataclass
class PickOptions:
    """How a pick is run (what is not the scenario).

    Attributes:
        output_dir: Where the outputs go.
        use_meshcat: Start Meshcat (when the scenario's visualization also asks for it).
        segmenter: ``fcn`` or ``oracle`` (the renderer's labels: measurement only).
        checkpoint: The FCN checkpoint (None: the shipped one).
        max_sim_time_s: Stop (``timed_out``) after this much simulated time.
        show_progress: Show the progress (a bar on a terminal, sparse lines in a log).
        record_lcm: Also record the head camera and the joint state into this LCM log.
        scenario_file: Recorded in the result.
        fcn_threads: torch threads of the FCN (1 when several picks share the cores).
        look_around_mode: ``fixed`` or ``active`` in place of the scenario's
            ``look_around.mode``; None keeps the scenario's.
    """

    output_dir: Path = Path("out/pick")
    use_meshcat: bool = True
    segmenter: str = "fcn"
    checkpoint: Path | None = None
    max_sim_time_s: float = 120.0
    show_progress: bool = True
    record_lcm: Path | None = None
    scenario_file: str = ""
    fcn_threads: int = 2
    look_around_mode: str | None = None


def add_look_around_argument(parser: argparse.ArgumentParser) -> None:
    """Adds ``--look-around fixed|active`` (the scenario's ``look_around.mode`` by default)."""
    parser.add_argument(
        "--look-around", choices=LOOK_AROUND_MODES, default=None, dest="look_around",
        help="fixed: the paper's 12 views; active: next-best views until the target is known "
        "(default: the scenario's look_around.mode)",
    )


def with_look_around_mode(scenario: Scenario, mode: str | None) -> Scenario:
    """The scenario with ``look_around.mode`` set to ``mode`` (as it is when None)."""
    if mode is None:
        return scenario
    look_around = dataclasses.replace(scenario.look_around, mode=mode)
    look_around.validate("look_around")
    return dataclasses.replace(scenario, look_around=look_around)


def add_pick_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``run`` subcommand's arguments (end-to-end pick)."""
    add_scenario_arguments(parser)
    parser.add_argument(
        "--segmenter",
        choices=SEGMENTERS,
        default="fcn",
        help="fcn (default): the trained FCN; oracle: the renderer's ground-truth labels at 90%% "
        "(a measurement stand-in that peeks: never the default)",
    )
    parser.add_argument(
        "--checkpoint", type=Path, default=None, help="FCN checkpoint (default: the shipped one)"
    )
    parser.add_argument(
        "--max-sim-time", type=float, default=120.0, help="stop after this much simulated time"
    )
    parser.add_argument(
        "--record-lcm",
        type=Path,
        default=None,
        metavar="FILE",
        help="also record the head camera's color and depth (lcmt_image_array) and the "
        "humanoid's joint state (lcmt_drake_signal) into this LCM log file (see "
        "docs/real_camera.md; replay it with `shelfpick perceive --lcm-log FILE`)",
    )
    add_look_around_argument(parser)


def pick_command(args: argparse.Namespace) -> int:
    """Handles ``shelfpick run``; returns 0 on a successful pick, 1 otherwise."""
    scenario_path, scenario, output_dir = scenario_from_args(args)
    options = PickOptions(
        output_dir=output_dir,
        use_meshcat=not args.no_meshcat,
        segmenter=args.segmenter,
        checkpoint=args.checkpoint,
        max_sim_time_s=args.max_sim_time,
        record_lcm=args.record_lcm,
        scenario_file=str(scenario_path),
        look_around_mode=args.look_around,
    )
    result = run(scenario=scenario, options=options)
    final, baseline = result["final"], result["baseline_single_view"]
    status = "SUCCESS" if result["success"] else f"FAILED ({result['failure_reason']})"
    print(
        f"shelfpick run: {scenario.name}: {status}; final box IU {_fmt(final['box_iou'])}, "
        f"volume IU {_fmt(final['volume_iou'])}, centroid error "
        f"{_fmt(final['centroid_error_m'], 1000)} mm (single view: box IU "
        f"{_fmt(baseline['box_iou'])}, centroid error {_fmt(baseline['centroid_error_m'], 1000)}"
        f" mm); wall {result['timings']['total_wall_s']:.1f} s -> {output_dir}"
    )
    return 0 if result["success"] else 1


def _fmt(value, scale: float = 1.0) -> str:
    return "n/a" if value is None else f"{value * scale:.3f}"


@dataclasses.dataclass(frozen=True)
class WorldStart:
    """Where a pick's world starts when it goes on from an earlier one (a work order's next
    target): the whole plant's state, as the earlier pick left it, and the sim time.

    Attributes:
        plant_state: The plant's ``[q; v]`` (every body: the robot, the shelf's items, the tote's).
        time_s: The simulated time to go on from.
    """

    plant_state: np.ndarray
    time_s: float


@dataclasses.dataclass
class PickRun:
    """A finished pick: its ``result.json`` content and the diagram's last state.

    Attributes:
        result: The ``result.json`` content.
        systems: The pick's diagram and handles into it.
        simulator: Its simulator, stopped where the run stopped.
    """

    result: dict
    systems: PickSystems
    simulator: Simulator

    @property
    def context(self):
        """The diagram's root context where the run stopped."""
        return self.simulator.get_context()

    def label_map(self):
        """The fusion's label map where the run stopped (None when nothing was fused)."""
        fusion = self.systems.perception.fusion
        return fusion.GetOutputPort("map").Eval(fusion.GetMyContextFromRoot(self.context))

    def world_end(self) -> WorldStart:
        """The plant's state and the time where this pick stopped, for the next to go on from."""
        plant_context = self.systems.station.plant_context(self.context)
        return WorldStart(
            np.array(self.systems.station.plant.GetPositionsAndVelocities(plant_context)),
            float(self.context.get_time()),
        )


def run(*, scenario: Scenario, options: PickOptions) -> dict:
    """Runs the pick of ``scenario`` end to end, measures it and writes the outputs.

    Returns:
        The ``result.json`` content.
    """
    return run_pick(scenario=scenario, options=options).result


def run_pick(
    *, scenario: Scenario, options: PickOptions, start: WorldStart | None = None,
    ignored_items: frozenset[str] = frozenset(), initial_map=None,
) -> PickRun:
    """:func:`run`, optionally going on from an earlier pick's world, keeping the diagram.

    Args:
        scenario: The scenario (with ``start``, its bin contents must be the earlier pick's).
        options: How it runs; ``max_sim_time_s`` is the sim time it stops at.
        start: The world to go on from (None: the scenario's initial state at time 0).
        ignored_items: Item instance names the outcome does not count as having left the shelf
            (those an earlier pick already moved).
        initial_map: A label map of the target's bin to fuse into (an earlier try's), instead
            of starting from nothing.
    """
    wall_start = time.perf_counter()
    scenario = with_look_around_mode(scenario, options.look_around_mode)
    writer = OutputWriter(options.output_dir)
    meshcat = None
    if options.use_meshcat and scenario.visualization.meshcat:
        meshcat = make_meshcat(scenario)
    recorder = LcmLogWriter(options.record_lcm) if options.record_lcm is not None else None
    systems = build_pick_diagram(
        scenario, meshcat, options.segmenter, options.checkpoint, record_lcm=recorder,
        fcn_threads=options.fcn_threads,
    )
    timings = {"build_s": time.perf_counter() - wall_start}
    station = systems.station
    measurer = PickMeasurer(
        systems,
        station.item_instance_name(scenario.target.item, scenario.target.bin),
        scenario.ordered_place,
        true_target_bin_box(scenario),
        ignored_items=ignored_items,
    )
    simulator = Simulator(systems.diagram)
    simulator.set_target_realtime_rate(0.0)
    if start is not None:
        _go_on_from(simulator, station, start)
    if initial_map is not None:
        fusion = systems.perception.fusion
        fusion.set_initial_map(fusion.GetMyMutableContextFromRoot(simulator.get_mutable_context()),
                               initial_map)
    recording = station.meshcat_visualizer is not None and scenario.visualization.record_html
    if recording:
        station.meshcat_visualizer.StartRecording(set_transforms_while_recording=False)
    sleeper = ItemSleeper(station, scenario.item_sleep)
    crash = _simulate(simulator, measurer, sleeper, options, timings)
    if recorder is not None:
        recorder.close()
    context = simulator.get_context()
    if measurer.final_map is None:
        # No plan was reached (a failure or a crash): save the map as it stands.
        measurer.final_map = _try(lambda: read_port(systems.fusion, "map", context))
    tick = time.perf_counter()
    with stage("output_writing", inclusive=True):
        _write_files(writer, scenario, systems, measurer, meshcat if recording else None)
    timings["write_outputs_s"] = time.perf_counter() - tick
    timings["total_wall_s"] = time.perf_counter() - wall_start
    # The process's peak so far: the pick's own where each pick has its process (a sweep's).
    timings["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    result = _result(scenario, options, systems, measurer, context, crash, timings)
    result["item_sleep"] = sleeper.record()
    result["files"] = [*writer.files, "result.json"]
    if writer.errors:
        result["output_errors"] = writer.errors
    writer.write_json("result.json", result)
    return PickRun(result, systems, simulator)


def _go_on_from(simulator: Simulator, station, start: WorldStart) -> None:
    """Puts the earlier pick's world into the new diagram's context (before it initializes)."""
    context = simulator.get_mutable_context()
    plant = station.plant
    state = np.asarray(start.plant_state, dtype=float)
    expected = plant.num_positions() + plant.num_velocities()
    if state.shape != (expected,):
        raise ValueError(
            f"the world to go on from has {state.shape} plant states; this scenario's plant has "
            f"{expected}: its bin contents must be the earlier pick's"
        )
    context.SetTime(start.time_s)
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), state)


def _simulate(simulator: Simulator, measurer: PickMeasurer, sleeper: ItemSleeper,
              options: PickOptions, timings: dict) -> str:
    """Advances the simulation in steps, letting resting items sleep and measuring each, until
    the measurer says the run is over or the time limit; returns the crash message ("" when
    nothing raised)."""
    context = simulator.get_mutable_context()
    crash = ""
    tick = time.perf_counter()
    progress = Progress(options.max_sim_time_s, "pick", "sim s", enabled=options.show_progress)
    try:
        simulator.Initialize()
        timings["initialize_s"] = time.perf_counter() - tick
        tick = time.perf_counter()
        while context.get_time() < options.max_sim_time_s:
            simulator.AdvanceTo(context.get_time() + STEP_S)
            progress.set(context.get_time())
            with stage("item_sleep"):
                sleeper.update(context)
            with stage("measurement"):
                over = measurer.observe(context)
            if over:
                break
    except (Exception, SystemExit) as error:  # any failure inside the run is a result too
        # Whatever broke, what was computed so far (map, views, recording) is still saved.
        # pydrake raises a failed Drake condition (a non-finite plant state, say) as SystemExit.
        crash = f"{type(error).__name__}: {error}"
    progress.close()
    timings["simulate_s"] = time.perf_counter() - tick
    timings["sim_time_s"] = context.get_time()
    return crash


def _write_files(writer: OutputWriter, scenario: Scenario, systems: PickSystems,
                 measurer: PickMeasurer, meshcat) -> None:
    if measurer.final_map is not None:
        writer.save("map.npz", measurer.final_map.save)
    writer.save("views.csv", lambda path: write_views_csv(path, measurer.views))
    if measurer.first_view_images is not None:
        title = f"{scenario.name}: the head camera at the first look-around view"
        writer.save(
            "views.png", lambda path: save_views_png(path, *measurer.first_view_images, title)
        )
    title = f"{scenario.name}: {scenario.target.item} in {scenario.target.bin}"
    writer.save(
        "iou_vs_time.png",
        lambda path: plot_iou_vs_time(path, measurer.samples, measurer.views, title),
    )
    if meshcat is not None:
        writer.save(
            "meshcat.html",
            lambda path: save_meshcat_html(path, meshcat, systems.station.meshcat_visualizer),
        )


def look_around_record(mode: str, memory) -> dict:
    """The look-around's mode, views, sim time (entering LOOK_AROUND to PLAN_REACH), each
    declutter move (an occluder moved, or an item moved off the target) and, when active, why it
    stopped and each decision."""
    starts = {}
    for t, entry in memory.log:
        starts.setdefault(entry, t)
    begin, end = starts.get(PickMode.LOOK_AROUND.name), starts.get(PickMode.PLAN_REACH.name)
    record = {
        "mode": mode,
        "views": len(memory.views) if begin is not None else 0,
        "time_s": None if begin is None or end is None else round(end - begin, 3),
    }
    record["declutter_moves"] = memory.declutter_moves
    if mode == "active":
        record["stop_reason"] = memory.look_stop_reason
        record["decisions"] = memory.look_decisions
    return record


def _segmenter_labels(scenario: Scenario) -> list[str] | str:
    """The items the segmentation was restricted to (the order's list of the bin), or "all"."""
    labels = scenario.allowed_labels
    if labels is None:
        return "all"
    return [item_by_label(label).name for label in labels]


def _failure(memory, outcome, crash: str, max_sim_time_s: float) -> tuple[str, str]:
    """``(failure_reason, failure_detail)``; empty strings for a success."""
    if crash:
        return RUN_CRASHED, crash
    if memory.mode == PickMode.FAILED:
        return memory.failure_reason, memory.failure_detail
    if memory.mode != PickMode.DONE:
        return RUN_TIMED_OUT, f"still in {memory.mode.name} at the {max_sim_time_s:g} s time limit"
    if not outcome.success:
        return NOT_PLACED, memory.failure_detail
    return "", ""


def _result(scenario: Scenario, options: PickOptions, systems: PickSystems,
            measurer: PickMeasurer, context, crash: str, timings: dict) -> dict:
    memory = systems.controller.memory(systems.controller.GetMyContextFromRoot(context))
    outcome = measurer.outcome(context)
    failure_reason, failure_detail = _failure(memory, outcome, crash, options.max_sim_time_s)
    stats = _try(lambda: read_port(systems.fusion, "fusion_stats", context))
    faults = systems.sensor_faults
    return {
        "scenario": scenario.name,
        "scenario_file": options.scenario_file,
        "success": bool(outcome.success and memory.mode == PickMode.DONE and not crash),
        "failure_reason": failure_reason,
        "failure_detail": failure_detail,
        "target": scenario.target.item,
        "bin": scenario.target.bin,
        "segmenter": systems.segmenter_kind,
        "segmenter_labels": _segmenter_labels(scenario),
        "solid_completion": scenario.target_segment.solid_completion,
        "views": [{key: view[key] for key in VIEW_KEYS} for view in measurer.views],
        "look_around": look_around_record(scenario.look_around.mode, memory),
        "controller_believed_success": memory.mode == PickMode.DONE,
        "controller_believed_target_at": memory.believed_target_at(),
        "final": measurer.final if measurer.final is not None else NAN_MEASURES.as_dict(),
        "final_shell": measurer.final_shell
        if measurer.final_shell is not None
        else NAN_MEASURES.as_dict(),
        "target_model_fit": measurer.final_model_fit,
        "baseline_single_view": measurer.best_baseline(),
        "baseline_single_view_shell": measurer.best_baseline(shell=True),
        "baseline_single_view_gt_best": measurer.ground_truth_best_baseline(),
        "views_detail": measurer.views,
        "outcome": dataclasses.asdict(outcome),
        "controller_log": [[round(t, 3), entry] for t, entry in memory.log],
        "grasp_candidates": memory.grasp_candidates,
        "place_check": memory.place_check,
        "resting_on_target": memory.resting_on_target,
        "grasp_attempts": memory.grasp_attempts,
        "nudge_moves": memory.nudge_moves,
        "X_WShelf_estimate": None
        if memory.X_WShelf is None
        else {
            "translation": memory.X_WShelf.translation().tolist(),
            "rpy_deg": np.rad2deg(memory.X_WShelf.rotation().ToRollPitchYaw().vector()).tolist(),
        },
        "mode_start_times_s": {key: round(t, 3) for key, t in measurer.mode_times.items()},
        "fusion": None
        if stats is None
        else {"frames_fused": stats.frames_fused, "frames_skipped": dict(stats.frames_skipped)},
        "faults": dataclasses.asdict(scenario.faults) if scenario.faults.any_active() else None,
        "sensor_frames": None
        if faults is None
        else _try(lambda: frames_counts(faults, faults.GetMyContextFromRoot(context))),
        "timings": {key: round(value, 3) for key, value in timings.items()},
        "lcm_log": None if options.record_lcm is None else str(options.record_lcm),
    }


def _try(evaluate):
    """``evaluate()``, or None when it raises (reading what is left after a crash)."""
    try:
        return evaluate()
    except (Exception, SystemExit):  # the crash itself is already recorded
        return None
