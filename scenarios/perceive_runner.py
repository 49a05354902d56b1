"""``shelfpick perceive``: shelf localization, segmentation and map fusion from an LCM log.

The diagram (:func:`build_perceive_diagram`) is the pick's perception with the ``lcm`` camera
source instead of the simulated sensor, and no robot to drive::

    LcmInterfaceSystem (memq://) <- LcmLogPlayer (the log, by utime)
    lcm source (systems.camera_source.add_lcm_camera_source: image and joint-state subscribers,
        LcmImageArrayDecoder, HumanoidCameraKinematics)
      └─► perception (systems.perception_diagram.add_perception, the same config as the pick:
          scenarios.pick_runner.perception_config_for) ─► TargetSegment (the pick's)

The log's messages are published as simulated time reaches their ``utime`` and the simulator
advances one camera tick at a time, so the perception sees at every tick exactly the messages of
that tick: a log recorded by ``shelfpick run --record-lcm`` gives the run's map voxel for voxel
(``tests/test_lcm_camera.py``).

Writes ``map.npz`` (the fused map), ``result.json`` (``centroid_W`` of the target segment the pick
would reach to, ``map_centroid_W`` of the target's occupied voxels, ``fusion_stats`` with the
rejected messages counted as ``frames_skipped.bad_message`` and itemized in
``camera_messages``, the shelf estimate, timings) and ``meshcat.html`` (the map) to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from shelfpick.scenarios.schema import Scenario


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
    from shelfpick.scenarios.schema import default_scenario_path, load_scenario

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


@dataclasses.dataclass
class PerceiveSystems:
    """The perceive diagram and handles into it."""

    diagram: object
    lcm: object
    camera: object  # systems.camera_source.LcmCameraSystems
    perception: object  # systems.perception_diagram.PerceptionPorts
    target_segment: object
    target_label: int
    period_s: float
    channels: object  # systems.camera_source.LcmChannels


def camera_intrinsics_for(scenario: Scenario):
    """The images' intrinsics from the scenario's ``camera`` block (with the renderer's
    half-pixel shift when ``camera_source.rendered_images``), as the pick computes them."""
    from shelfpick.perception.camera_model import CameraIntrinsics
    from shelfpick.perception.checkerboard_localization import rendered_image_intrinsics

    color_camera, _ = scenario.camera.MakeCameras()
    intrinsics = CameraIntrinsics.from_camera_info(color_camera.core().intrinsics())
    if scenario.camera_source.rendered_images:
        intrinsics = rendered_image_intrinsics(intrinsics)
    return intrinsics


def build_perceive_diagram(
    scenario: Scenario,
    lcm,
    meshcat=None,
    checkpoint: Path | None = None,
    predictor=None,
) -> PerceiveSystems:
    """Builds the lcm camera source, the pick's perception and the target segment.

    Args:
        scenario: The scenario (camera, target, map, gating, ``camera_source`` channels).
        lcm: The ``DrakeLcm`` the source subscribes to (``memq://`` for a replay).
        meshcat: When given, the MapVisualizer draws the map into it.
        checkpoint: The FCN checkpoint (None: the shipped one).
        predictor: Injected into the FcnSegmenter instead of loading a checkpoint (tests).
    """
    from pydrake.systems.framework import DiagramBuilder

    from shelfpick.models.catalog import item_by_name
    from shelfpick.scenarios.pick_runner import (
        _target_segment_system,
        perception_config_for,
        resolve_segmenter,
    )
    from shelfpick.systems.camera_source import LcmChannels, add_lcm_camera_source
    from shelfpick.systems.perception_diagram import add_perception

    if predictor is None:
        resolve_segmenter("fcn", checkpoint)
    spec = scenario.camera_source
    stance = scenario.robot
    builder = DiagramBuilder()
    source, camera = add_lcm_camera_source(
        builder, lcm, scenario.camera.width, scenario.camera.height,
        channels=LcmChannels.from_spec(spec),
        stance_base_xy_yaw=(stance.base_x_m, stance.base_y_m, math.radians(stance.base_yaw_deg)),
        X_CameraSensor=scenario.camera.X_PB.GetDeterministicValue(),
    )
    config = perception_config_for(
        scenario, "fcn", checkpoint, camera_timing=spec.sensor_timing_model
    )
    perception = add_perception(
        builder, source, camera_intrinsics_for(scenario), config, meshcat=meshcat,
        predictor=predictor,
    )
    target_label = item_by_name(scenario.target.item).label
    target_segment = builder.AddNamedSystem(
        "target_segment", _target_segment_system(target_label, scenario.map.solid_completion)
    )
    builder.Connect(perception.map, target_segment.GetInputPort("map"))
    diagram = builder.Build()
    diagram.set_name("shelfpick_perceive")
    return PerceiveSystems(
        diagram=diagram, lcm=lcm, camera=camera, perception=perception,
        target_segment=target_segment, target_label=target_label,
        period_s=1.0 / scenario.camera.fps, channels=LcmChannels.from_spec(spec),
    )


def replay_log(systems: PerceiveSystems, log_file: Path, until_s: float | None = None,
               show_progress: bool = False) -> dict:
    """Replays ``log_file`` through the diagram one camera tick at a time.

    Returns:
        ``{"simulator", "context", "messages", "first_time_s", "last_time_s",
        "skipped_events"}``.

    Raises:
        FileNotFoundError, ValueError: a missing, corrupt or empty log (naming it).
    """
    from pydrake.systems.analysis import Simulator

    from shelfpick.systems.camera_source import LcmLogPlayer

    player = LcmLogPlayer(log_file, systems.lcm, systems.channels)
    if player.done:
        raise ValueError(
            f"LCM log {str(log_file)!r} holds no message on the channels "
            f"{', '.join(player.counts)}"
        )
    period = systems.period_s
    simulator = Simulator(systems.diagram)
    context = simulator.get_mutable_context()
    # Ticks are k * period as in every periodic event; start one tick before the first message
    # so the subscribers hold it when its tick's updates run.
    k = math.ceil(player.first_time_s / period - 1e-9)
    context.SetTime(k * period - period)
    progress = _progress(show_progress, player.last_time_s)
    last_tick_s = player.last_time_s + period
    while True:
        t = k * period
        if until_s is not None and t > until_s + 1e-9:
            break
        player.publish_through(t)
        simulator.AdvanceTo(t)
        progress(t)
        if player.done and t >= last_tick_s - 1e-9:
            break
        k += 1
    if until_s is not None and context.get_time() < until_s:
        # As a run that stops at until_s: the updates of the ticks before it are applied.
        player.publish_through(until_s)
        simulator.AdvanceTo(until_s)
    progress(None)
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
    fusion = systems.perception.fusion
    stats = fusion.GetOutputPort("fusion_stats").Eval(fusion.GetMyContextFromRoot(context))
    decoder = systems.camera.decoder
    messages = decoder.GetOutputPort("message_stats").Eval(decoder.GetMyContextFromRoot(context))
    skipped = dict(stats.frames_skipped)
    skipped["bad_message"] = messages.total_rejected
    result = {
        "frames_fused": stats.frames_fused,
        "frames_skipped": skipped,
        "last_decision": stats.last_decision,
        "last_error": stats.last_error,
        "camera_messages": messages.as_dict(),
    }
    receiver = systems.camera.state_receiver
    if receiver is not None:
        robot = receiver.GetOutputPort("robot_state_stats").Eval(
            receiver.GetMyContextFromRoot(context)
        )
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
    from pydrake.lcm import DrakeLcm

    wall_start = time.perf_counter()
    log_file = Path(log_file)
    if not log_file.is_file():
        raise FileNotFoundError(f"LCM log {str(log_file)!r} does not exist")
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    meshcat = None
    if use_meshcat and scenario.visualization.meshcat:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    # An in-process bus: the replay never leaves the process (no multicast).
    systems = build_perceive_diagram(scenario, DrakeLcm("memq://"), meshcat, checkpoint,
                                     predictor)
    timings = {"build_s": time.perf_counter() - wall_start}
    tick = time.perf_counter()
    replay = replay_log(systems, log_file, until_s, show_progress)
    timings["replay_s"] = time.perf_counter() - tick
    context = replay["context"]
    fusion = systems.perception.fusion
    fusion_context = fusion.GetMyContextFromRoot(context)
    label_map = fusion.GetOutputPort("map").Eval(fusion_context)
    segment_context = systems.target_segment.GetMyContextFromRoot(context)
    centroid = systems.target_segment.GetOutputPort("centroid_W").Eval(segment_context)
    points = systems.target_segment.GetOutputPort("target_points_W").Eval(segment_context)
    map_centroid = fusion.GetOutputPort("centroid_W").Eval(fusion_context)
    localizer = systems.perception.localizer
    localizer_context = localizer.GetMyContextFromRoot(context)
    status = localizer.GetOutputPort("status").Eval(localizer_context)
    X_WShelf = localizer.GetOutputPort("X_WShelf").Eval(localizer_context)

    files = []
    if label_map is not None:
        label_map.save(output_dir / "map.npz")
        files.append("map.npz")
    if meshcat is not None:
        # Let the visualizer draw the final map, then save the scene.
        systems.perception.visualizer.ForcedPublish(
            systems.perception.visualizer.GetMyContextFromRoot(context)
        )
        (output_dir / "meshcat.html").write_text(meshcat.StaticHtml())
        files.append("meshcat.html")
    timings["total_wall_s"] = time.perf_counter() - wall_start
    result = {
        "scenario": scenario.name,
        "log_file": str(log_file),
        "target": scenario.target.item,
        "bin": scenario.target.bin,
        "centroid_W": None if not np.all(np.isfinite(centroid)) else centroid.tolist(),
        "map_centroid_W": None if not np.all(np.isfinite(map_centroid))
        else map_centroid.tolist(),
        "target_voxels": int(len(points)),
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
        "files": [*files, "result.json"],
    }
    (output_dir / "result.json").write_text(json.dumps(result, indent=2))
    return result


def _progress(show: bool, total_s: float):
    if not show:
        return lambda t: None
    from tqdm import tqdm

    bar = tqdm(total=round(max(total_s, 0.0), 1), unit="sim s", leave=False, desc="perceive")

    def update(t):
        if t is None:
            bar.close()
        else:
            bar.n = round(max(t, 0.0), 2)
            bar.refresh()

    return update
