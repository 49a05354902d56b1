"""``shelfpick perceive``: shelf localization, segmentation and map fusion from an LCM log.

The diagram (:func:`shelfpick.scenarios.pipeline.build_perceive_diagram`) is the pick's
perception behind the ``lcm`` camera source instead of the simulated sensor, and no robot to
drive::

    LcmInterfaceSystem (memq://) <- LcmLogPlayer (the log, by utime)
    lcm camera source (systems.camera_source.add_camera_source: image and joint-state
        subscribers, LcmImageArrayDecoder, CameraKinematics)
      └─► perception (systems.perception_diagram.add_perception, the same config as the pick:
          scenarios.pipeline.perception_config_for), with the pick's target segment

The log's messages are published as simulated time reaches their ``utime`` and the simulator
advances one camera tick at a time, so the perception sees at every tick exactly the messages of
that tick: a log recorded by ``shelfpick run --record-lcm`` gives the run's map voxel for voxel
(``tests/test_lcm_replay.py``).

Writes ``map.npz`` (the fused map), ``result.json`` (``centroid_W`` of the target segment the pick
would reach to, ``fusion_stats`` with the rejected messages counted as
``frames_skipped.bad_message`` and itemized in ``camera_messages``, the shelf estimate, timings)
and ``meshcat.html`` (the map) to ``--out``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from shelfpick.progress import Progress
from shelfpick.scenarios.measurement import read_port
from shelfpick.scenarios.outputs import OutputWriter
from shelfpick.scenarios.pipeline import PerceiveSystems, build_perceive_diagram, make_meshcat
from shelfpick.scenarios.schema import Scenario, default_scenario_path, load_scenario
from shelfpick.systems.lcm_log import LcmLogPlayer


def add_perceive_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``perceive`` subcommand's arguments."""
    parser.add_argument(
        "--lcm-log", type=Path, default=None, metavar="FILE",
        help="the LCM log to replay (default: the scenario's camera_source.log_file)",
    )
    parser.add_argument(
        "--scenario", type=Path, default=None, metavar="SCENARIO.yaml",
        help="the scenario the log was recorded in: target, bin, camera, map and gating "
        "(default: the packaged default scenario)",
    )
    parser.add_argument(
        "--out", type=Path, default=None, metavar="DIR",
        help="output directory (default: the scenario's output_dir + '_perceive')",
    )
    parser.add_argument(
        "--checkpoint", type=Path, default=None, help="FCN checkpoint (default: the shipped one)"
    )
    parser.add_argument(
        "--until", type=float, default=None, metavar="S",
        help="stop at this simulated time (e.g. a run's mode_start_times_s.PLAN_REACH, to get "
        "the map that run planned its reach on)",
    )
    parser.add_argument("--no-meshcat", action="store_true", help="do not write meshcat.html")


def perceive_command(args: argparse.Namespace) -> int:
    """Handles ``shelfpick perceive``; returns 0 when the target was found in the map."""
    scenario_path = args.scenario if args.scenario is not None else default_scenario_path()
    scenario = load_scenario(scenario_path)
    log_file = args.lcm_log
    if log_file is None:
        if scenario.camera_source.kind != "replay":
            raise ValueError(
                "shelfpick perceive needs --lcm-log FILE (or a scenario with camera_source.kind "
                f"'replay' and its log_file); {str(scenario_path)!r} has kind "
                f"{scenario.camera_source.kind!r}"
            )
        log_file = Path(scenario.camera_source.log_file)
    output_dir = args.out if args.out is not None else Path(scenario.output_dir + "_perceive")
    result = run_perceive(
        scenario, log_file, output_dir, use_meshcat=not args.no_meshcat,
        checkpoint=args.checkpoint, until_s=args.until,
    )
    stats = result["fusion_stats"]
    centroid = result["centroid_W"]
    where = "not found" if centroid is None else "at " + ", ".join(f"{v:.4f}" for v in centroid)
    print(
        f"shelfpick perceive: {scenario.name}: {result['target']} {where}; "
        f"{stats['frames_fused']} frames fused, {stats['frames_skipped']['bad_message']} bad "
        f"messages skipped; wall {result['timings']['total_wall_s']:.1f} s -> {output_dir}"
    )
    return 0 if centroid is not None else 1


def replay_log(systems: PerceiveSystems, log_file: Path, period_s: float,
               until_s: float | None = None, show_progress: bool = False) -> dict:
    """Replays ``log_file`` through the diagram one camera tick at a time.

    Returns:
        ``{"simulator", "context", "messages", "first_time_s", "last_time_s",
        "skipped_events"}``.

    Raises:
        FileNotFoundError, ValueError: a missing, corrupt or empty log (naming it).
    """
    player = LcmLogPlayer(log_file, systems.source.lcm, systems.camera_source)
    if player.done:
        raise ValueError(
            f"LCM log {str(log_file)!r} holds no message on the channels "
            f"{', '.join(player.counts)}"
        )
    period = period_s
    simulator = Simulator(systems.diagram)
    context = simulator.get_mutable_context()
    # Ticks are k * period as in every periodic event; start one tick before the first message
    # so the subscribers hold it when its tick's updates run.
    k = math.ceil(player.first_time_s / period - 1e-9)
    context.SetTime(k * period - period)
    progress = Progress(max(player.last_time_s, 0.0), "perceive", "sim s", enabled=show_progress)
    last_tick_s = player.last_time_s + period
    while True:
        t = k * period
        if until_s is not None and t > until_s + 1e-9:
            break
        player.publish_through(t)
        simulator.AdvanceTo(t)
        progress.set(max(t, 0.0))
        if player.done and t >= last_tick_s - 1e-9:
            break
        k += 1
    if until_s is not None and context.get_time() < until_s:
        # As a run that stops at until_s: the updates of the ticks before it are applied.
        player.publish_through(until_s)
        simulator.AdvanceTo(until_s)
    progress.close()
    return {
        "simulator": simulator,
        "context": context,
        "messages": dict(player.counts),
        "first_time_s": player.first_time_s,
        "last_time_s": player.last_time_s,
        "skipped_events": player.skipped_events,
    }


def fusion_stats_dict(systems: PerceiveSystems, context) -> dict:
    """The fusion's statistics with the rejected camera messages counted as skipped frames
    (``frames_skipped.bad_message``) and itemized (``camera_messages``)."""
    stats = read_port(systems.perception.fusion, "fusion_stats", context)
    messages = read_port(systems.source.decoder, "message_stats", context)
    skipped = dict(stats.frames_skipped)
    skipped["bad_message"] = messages.total_rejected
    result = {
        "frames_fused": stats.frames_fused,
        "frames_skipped": skipped,
        "last_decision": stats.last_decision,
        "last_error": stats.last_error,
        "camera_messages": messages.as_dict(),
    }
    receiver = systems.source.state_receiver
    if receiver is not None:
        robot = read_port(receiver, "robot_state_stats", context)
        result["robot_state"] = {
            "unknown_joints": list(robot.unknown_joints), "last_error": robot.last_error
        }
    return result


def run_perceive(
    scenario: Scenario,
    log_file: Path,
    output_dir: Path,
    use_meshcat: bool = True,
    checkpoint: Path | None = None,
    until_s: float | None = None,
    predictor=None,
    show_progress: bool = True,
) -> dict:
    """Runs perception on ``log_file`` and writes ``map.npz``, ``result.json``, ``meshcat.html``.

    Returns:
        The ``result.json`` content.
    """
    wall_start = time.perf_counter()
    log_file = Path(log_file)
    if not log_file.is_file():
        raise FileNotFoundError(f"LCM log {str(log_file)!r} does not exist")
    writer = OutputWriter(output_dir)
    meshcat = make_meshcat(scenario) if use_meshcat and scenario.visualization.meshcat else None
    # An in-process bus: the replay never leaves the process (no multicast).
    systems = build_perceive_diagram(scenario, DrakeLcm("memq://"), meshcat, checkpoint,
                                     predictor)
    timings = {"build_s": time.perf_counter() - wall_start}
    tick = time.perf_counter()
    replay = replay_log(systems, log_file, scenario.camera_period_s, until_s, show_progress)
    timings["replay_s"] = time.perf_counter() - tick
    context = replay["context"]
    perception = systems.perception
    label_map = read_port(perception.fusion, "map", context)
    segment = perception.target_segment.segment(
        perception.target_segment.GetMyContextFromRoot(context)
    )
    status = read_port(perception.localizer, "status", context)
    X_WShelf = read_port(perception.localizer, "X_WShelf", context)
    if label_map is not None:
        writer.save("map.npz", label_map.save)
    if meshcat is not None:
        # Let the visualizer draw the final map, then save the scene.
        perception.visualizer.ForcedPublish(perception.visualizer.GetMyContextFromRoot(context))
        writer.save("meshcat.html", lambda path: path.write_text(meshcat.StaticHtml()))
    timings["total_wall_s"] = time.perf_counter() - wall_start
    centroid = segment.centroid_W
    result = {
        "scenario": scenario.name,
        "log_file": str(log_file),
        "target": scenario.target.item,
        "bin": scenario.target.bin,
        "centroid_W": None if not np.all(np.isfinite(centroid)) else centroid.tolist(),
        "target_voxels": int(len(segment.points_W)),
        "fusion_stats": fusion_stats_dict(systems, context),
        "shelf": {
            "source": status.source,
            "X_WShelf_translation": X_WShelf.translation().tolist() if status.source != "none"
            else None,
        },
        "replay": {
            "messages": replay["messages"],
            "skipped_events": replay["skipped_events"],
            "first_time_s": replay["first_time_s"],
            "last_time_s": replay["last_time_s"],
            "sim_time_s": context.get_time(),
        },
        "timings": {key: round(value, 3) for key, value in timings.items()},
        "files": [*writer.files, "result.json"],
    }
    if writer.errors:
        result["output_errors"] = writer.errors
    writer.write_json("result.json", result)
    return result
