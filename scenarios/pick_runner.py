"""``shelfpick run`` end to end: localize, look around, fuse, reach, grasp, place — and measure.

The diagram (:func:`build_pick_diagram`)::

    station (plant, head RGB-D camera, Meshcat)
      └─► perception (systems.perception_diagram.add_perception: RGB-D timing model,
          ShelfLocalizer, FcnSegmenter or, with ``--segmenter oracle``, the label image's
          probabilities, CameraVelocityFromState, gated LabelMapFusion, MapVisualizer)
            ├─ X_WShelf, status ─────────────────────────────────► PickingController
            └─ map ─► TargetSegment (completion) ─► target_points_W, centroid_W ─┘
                                                       PickingController ─► humanoid PD

Measurement happens outside the diagram, in the loop that advances the simulator
(:mod:`shelfpick.scenarios.measurement`, ground truth): at every look-around view the target
segment's box IU, volume IU and centroid error, the camera speed and whether the view was fused;
the single-view baseline from that view's frame; at the end the pick's success from the plant.

Writes ``result.json``, ``map.npz`` (the map the reach was planned on), ``views.csv``,
``iou_vs_time.png`` and ``meshcat.html`` to the output directory.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from shelfpick.scenarios.schema import Scenario

STEP_S = 0.05
MIN_SETTLE_AFTER_DONE_S = 1.0
MAX_SETTLE_AFTER_DONE_S = 5.0
REST_WINDOW_S = 0.5
SEGMENTERS = ("fcn", "oracle")
# failure_reason values the runner adds to the controller's (systems.picking_controller).
RUN_CRASHED = "crashed"
RUN_TIMED_OUT = "timed_out"


def add_pick_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``run`` subcommand's arguments (end-to-end pick)."""
    from shelfpick.scenarios.runner import add_run_arguments

    add_run_arguments(parser)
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


def pick_command(args: argparse.Namespace) -> int:
    """Handles ``shelfpick run``; returns 0 on a successful pick, 1 otherwise."""
    from shelfpick.scenarios.runner import scenario_from_args

    scenario_path, scenario, output_dir = scenario_from_args(args)
    result = run_pick(
        scenario,
        output_dir,
        use_meshcat=not args.no_meshcat,
        segmenter=args.segmenter,
        checkpoint=args.checkpoint,
        scenario_file=str(scenario_path),
        max_sim_time_s=args.max_sim_time,
        record_lcm=args.record_lcm,
    )
    final = result["final"]
    baseline = result["baseline_single_view"]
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


# ---- the diagram ---------------------------------------------------------------------------------


def target_segment_mask(label_map, target_label: int, complete: bool) -> np.ndarray:
    """The target's voxels: its occupied shell without specks (pieces, 26-connected within two
    voxels, holding less than a tenth of the largest piece's voxels), and with ``complete`` the
    shell's solid.

    The solid: the voxels of the shell's bounding box in the grid (= bin) axes, extended down to
    the bin floor (an item rests on what is under it), that no view carved free and that no other
    item's label occupies, stopping in each column at the first voxel of another item (an item the
    target lies on). Background voxels do not stop a column: inside a bin the background is only
    its floor, walls and ceiling, which nothing lies under, so a background voxel inside the
    target's box is a segmentation error on the target's surface (with the FCN, such voxels had
    cut whole columns out of the lying tee shirt: centroid error 13.9 mm, 4.7 mm without).
    Why not the shadow completion alone
    (``perception.solid_completion.complete_solid``): the views look down through the opening,
    so the shell already spans the item's top to its back edge, while the shadow evidence cannot
    tell the item from the occluded space behind it (it ran on to the back panel: 42 mm centroid
    error on the dumbbell) and the bin's front lip hides a lying item's lowest 3 cm from the
    low views (tee shirt near the front: box IU 0.47 instead of 0.94). Measured on the four
    scenarios' maps (oracle labels, 320 x 240): box IU 0.94 / 0.95 / 0.71 / 0.83, centroid error
    1.6 / 1.4 / 4.2 / 5.5 mm (default, tee shirt, dumbbell, pencil cup).
    """
    import scipy.ndimage

    from shelfpick.models.catalog import BACKGROUND_LABEL
    from shelfpick.perception.label_map import NO_LABEL

    shell = label_map.occupied_mask(target_label)
    if not shell.any():
        return shell
    # Components of the shell grown by two voxels, so that a segmenter's holes do not split one
    # item into pieces; pieces much smaller than the largest are specks (mislabelled pixels).
    cube = np.ones((3, 3, 3), dtype=bool)
    grown = scipy.ndimage.binary_dilation(shell, structure=cube, iterations=2)
    components, count = scipy.ndimage.label(grown, structure=cube)
    if count > 1:
        sizes = np.bincount(components[shell])[1:]
        keep = np.flatnonzero(sizes >= 0.1 * sizes.max()) + 1
        shell = shell & np.isin(components, keep)
    if not complete:
        return shell
    ijk = np.nonzero(shell)
    lower = [int(axis.min()) for axis in ijk]
    upper = [int(axis.max()) + 1 for axis in ijk]
    box = np.zeros_like(shell)
    box[lower[0] : upper[0], lower[1] : upper[1], : upper[2]] = True
    labels = label_map.label_flat().reshape(shell.shape)
    other = (labels != NO_LABEL) & (labels != target_label) & (labels != BACKGROUND_LABEL) & box
    carved = label_map.miss_count.reshape(shell.shape) > 0
    # Below another label's voxel (at or above in the same column) the target cannot be.
    under_other = np.flip(np.cumsum(np.flip(other, axis=2), axis=2), axis=2) > 0
    return (box & ~carved & ~under_other) | shell


def _target_segment_system(target_label: int, complete: bool):
    """A LeafSystem: the fusion's map -> the target's voxel centers and centroid (completed)."""
    from pydrake.common.value import Value
    from pydrake.systems.framework import LeafSystem, ValueProducer

    class TargetSegment(LeafSystem):
        """Input ``map`` (LabelOccupancyMap or None); outputs ``target_points_W`` ((N, 3)),
        ``centroid_W`` (NaN when empty) and ``target_mask`` (bool grid or None), from
        :func:`target_segment_mask`."""

        def __init__(self):
            super().__init__()
            self._map_port = self.DeclareAbstractInputPort("map", Value[object](None))
            segment = self.DeclareCacheEntry(
                "segment",
                ValueProducer(allocate=lambda: Value[object](None), calc=self._calc_segment),
                prerequisites_of_calc={self._map_port.ticket()},
            )
            self._segment = segment
            self.DeclareAbstractOutputPort(
                "target_points_W",
                lambda: Value[object](np.zeros((0, 3), np.float32)),
                lambda context, output: output.set_value(self._get(context)[0]),
                prerequisites_of_calc={segment.ticket()},
            )
            self.DeclareVectorOutputPort(
                "centroid_W",
                3,
                lambda context, output: output.SetFromVector(self._get(context)[1]),
                prerequisites_of_calc={segment.ticket()},
            )
            self.DeclareAbstractOutputPort(
                "target_mask",
                lambda: Value[object](None),
                lambda context, output: output.set_value(self._get(context)[2]),
                prerequisites_of_calc={segment.ticket()},
            )

        def _get(self, context):
            return self._segment.Eval(context)

        def _calc_segment(self, context, value) -> None:
            label_map = self._map_port.Eval(context)
            empty = (np.zeros((0, 3), np.float32), np.full(3, np.nan), None)
            if label_map is None:
                value.set_value(empty)
                return
            mask = target_segment_mask(label_map, target_label, complete)
            if not mask.any():
                value.set_value(empty)
                return
            points_W = label_map.grid.centers_W(np.flatnonzero(mask.reshape(-1)))
            points_W = np.asarray(points_W, dtype=np.float32)
            value.set_value((points_W, points_W.astype(np.float64).mean(axis=0), mask))

    return TargetSegment()


@dataclasses.dataclass
class PickSystems:
    """The pick diagram and handles into it."""

    diagram: object
    station: object
    controller: object
    localizer: object
    segmenter: object
    segmenter_kind: str
    velocity: object
    fusion: object
    target_segment: object
    intrinsics: object
    target_label: int
    sensor_faults: object = None


def resolve_segmenter(segmenter: str, checkpoint: Path | None) -> str:
    """Checks the requested segmenter and returns it (``"fcn"`` or ``"oracle"``).

    The oracle reads the renderer's labels, so it is only ever used when asked for by name; the
    FCN needs its checkpoint, and a missing one is an error naming the file, never a silent
    fallback to ground truth.
    """
    if segmenter not in SEGMENTERS:
        raise ValueError(f"segmenter must be one of {SEGMENTERS}, got {segmenter!r}")
    if segmenter == "fcn":
        from shelfpick.perception.segmenter import DEFAULT_CHECKPOINT

        path = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
        if not path.is_file():
            raise FileNotFoundError(
                f"FCN checkpoint {str(path)!r} does not exist (train one with `shelfpick train`, "
                "or pass --checkpoint)"
            )
    return segmenter


def controller_config_for(scenario: Scenario):
    """The PickingController's config from the scenario (the order and the robot's settings)."""
    from shelfpick.planning.look_around import LookAroundConfig
    from shelfpick.systems.picking_controller import PickingControllerConfig

    look = scenario.look_around
    return PickingControllerConfig(
        target_bin=scenario.target.bin,
        p_WToteBottom_m=list(scenario.ordered_place.p_WToteBottom_m),
        tote_size_m=list(scenario.ordered_place.size_m),
        look_around=LookAroundConfig(
            standing_heights_lowered_m=list(look.standing_heights_lowered_m),
            head_pitch_offsets_deg=list(look.head_pitch_offsets_deg),
            head_yaw_toward_bin=look.head_yaw_toward_bin,
        ),
        settle_before_view_s=look.settle_before_view_s,
    )


def perception_config_for(
    scenario: Scenario,
    segmenter_kind: str = "fcn",
    checkpoint: Path | None = None,
    camera_timing: bool = True,
    localizer_period_s: float = 0.5,
):
    """The PerceptionConfig of a scenario's pick (``shelfpick perceive`` uses the same one, so a
    replayed log fuses the same map).

    Args:
        scenario: The scenario (target, map, gating, camera rate, faults).
        segmenter_kind: ``fcn`` or ``oracle`` (resolved, see :func:`resolve_segmenter`).
        checkpoint: The FCN checkpoint (None: the shipped default).
        camera_timing: Model the sensor's RGB/depth capture offset.
        localizer_period_s: The shelf localizer's hold period.
    """
    from shelfpick.models.catalog import item_by_name
    from shelfpick.perception.label_map import LabelMapConfig
    from shelfpick.systems.camera_timing import CameraTimingConfig
    from shelfpick.systems.label_map_fusion import LabelMapFusionConfig
    from shelfpick.systems.perception_diagram import PerceptionConfig

    kind = segmenter_kind
    target_label = item_by_name(scenario.target.item).label
    spec = scenario.map
    map_config = LabelMapConfig(
        voxel_size_m=spec.voxel_size_m,
        num_labels=spec.num_labels,
        target_label=target_label if spec.target_only else None,
        p_min=spec.p_min,
        p_max=spec.p_max,
        p_miss=spec.p_miss,
        carve_free_space=spec.carve_free_space,
        track_shadows=False,  # the target segment's completion uses carving, not shadows
    )
    gating = scenario.gating
    period_s = 1.0 / scenario.camera.fps
    return PerceptionConfig(
        target_bin=scenario.target.bin,
        fusion=LabelMapFusionConfig(
            target_label=target_label,
            max_speed_m_per_s=gating.max_speed_m_per_s,
            max_angular_speed_rad_per_s=gating.max_angular_speed_rad_per_s,
            dwell_s=gating.dwell_s,
            period_s=period_s,
            map=map_config,
        ),
        timing=CameraTimingConfig(
            period_s=period_s,
            lag_frames=CameraTimingConfig.lag_frames + scenario.faults.extra_rgb_depth_lag_frames,
        )
        if camera_timing
        else None,
        segmenter="fcn" if kind == "fcn" else "ground_truth",
        checkpoint_path=None if checkpoint is None else str(checkpoint),
        localizer_period_s=localizer_period_s,
    )


def build_pick_diagram(
    scenario: Scenario,
    meshcat=None,
    segmenter: str = "fcn",
    checkpoint: Path | None = None,
    camera_timing: bool = True,
    localizer_period_s: float = 0.5,
    record_lcm=None,
) -> PickSystems:
    """Builds the station, the perception sub-diagram (``systems.perception_diagram``), the
    target segment and the controller into one diagram.

    Args:
        scenario: The scenario.
        meshcat: When given, the station and the map visualizer draw into it.
        segmenter: ``fcn`` or ``oracle`` (see :func:`resolve_segmenter`).
        checkpoint: The FCN checkpoint (None: the shipped default).
        camera_timing: Model the sensor's RGB/depth capture offset (``RgbdTimingModel``).
        record_lcm: A ``DrakeLcm`` or an ``LcmLogWriter`` (a log file) the head camera's frames
            and the humanoid's joint state are published into every camera tick
            (``systems.camera_source.add_lcm_recorder``).
        localizer_period_s: How often the shelf localizer looks for the board and holds its
            estimate (each look renders a frame and searches it).
    """
    from pydrake.systems.framework import DiagramBuilder

    from shelfpick.models.catalog import item_by_name
    from shelfpick.models.humanoid import CAMERA_FRAME
    from shelfpick.perception.camera_model import CameraIntrinsics
    from shelfpick.perception.checkerboard_localization import rendered_image_intrinsics
    from shelfpick.systems.perception_diagram import CameraSourcePorts, add_perception
    from shelfpick.systems.picking_controller import PickingController
    from shelfpick.systems.station import build_station

    kind = resolve_segmenter(segmenter, checkpoint)
    station = build_station(scenario, meshcat=meshcat)
    builder = DiagramBuilder()
    station_system = builder.AddNamedSystem("station", station.diagram)
    info = station.camera.default_color_render_camera().core().intrinsics()
    intrinsics = rendered_image_intrinsics(CameraIntrinsics.from_camera_info(info))
    target_item = item_by_name(scenario.target.item)
    target_label = target_item.label

    spec = scenario.map
    config = perception_config_for(scenario, kind, checkpoint, camera_timing, localizer_period_s)
    camera_frame = station.plant.GetFrameByName(CAMERA_FRAME, station.humanoid)
    source = CameraSourcePorts(
        color_image=station_system.GetOutputPort("color_image"),
        depth_image=station_system.GetOutputPort("depth_image"),
        X_WC=station_system.GetOutputPort("X_WC"),
        plant_state=station_system.GetOutputPort("plant_state"),
        label_image=station_system.GetOutputPort("catalog_label_image")
        if kind == "oracle"
        else None,
    )
    if scenario.camera_source.kind != "sim":
        source = _lcm_camera_images(builder, scenario, source, kind)
    if record_lcm is not None:
        from shelfpick.systems.camera_source import LcmChannels, add_lcm_recorder

        add_lcm_recorder(
            builder, record_lcm, station_system.GetOutputPort("color_image"),
            station_system.GetOutputPort("depth_image"),
            station_system.GetOutputPort("humanoid_state"), station.plant, station.humanoid,
            1.0 / scenario.camera.fps, LcmChannels.from_spec(scenario.camera_source),
        )
    sensor_faults = None
    if scenario.faults.frame_faults_active():
        source, sensor_faults = _add_sensor_faults(
            builder, source, station_system.GetOutputPort("catalog_label_image"), scenario
        )
    perception = add_perception(
        builder,
        source,
        intrinsics,
        config,
        plant=station.plant,
        camera_frame=camera_frame,
        meshcat=meshcat,
    )
    fusion = perception.fusion

    target_segment = builder.AddNamedSystem(
        "target_segment", _target_segment_system(target_label, spec.solid_completion)
    )
    builder.Connect(perception.map, target_segment.GetInputPort("map"))

    controller = builder.AddNamedSystem(
        "picking_controller", PickingController(controller_config_for(scenario))
    )
    builder.Connect(
        station_system.GetOutputPort("humanoid_state"), controller.GetInputPort("humanoid_state")
    )
    builder.Connect(perception.X_WShelf, controller.GetInputPort("X_WShelf"))
    builder.Connect(perception.localizer_status, controller.GetInputPort("shelf_status"))
    builder.Connect(
        target_segment.GetOutputPort("centroid_W"), controller.GetInputPort("centroid_W")
    )
    builder.Connect(
        target_segment.GetOutputPort("target_points_W"),
        controller.GetInputPort("target_points_W"),
    )
    builder.Connect(perception.fusion_stats, controller.GetInputPort("fusion_stats"))
    builder.Connect(
        controller.GetOutputPort("humanoid_desired_state"),
        station_system.GetInputPort("humanoid_desired_state"),
    )
    diagram = builder.Build()
    diagram.set_name("shelfpick_pick")
    return PickSystems(
        diagram=diagram,
        station=station,
        controller=controller,
        localizer=perception.localizer,
        segmenter=perception.segmenter,
        segmenter_kind=kind,
        velocity=perception.velocity,
        fusion=fusion,
        target_segment=target_segment,
        intrinsics=intrinsics,
        target_label=target_label,
        sensor_faults=sensor_faults,
    )


def _lcm_camera_images(builder, scenario: Scenario, source, segmenter_kind: str):
    """The ``lcm`` camera source in the pick: a driver's images on the scenario's LCM bus, the
    camera pose and velocity from the (simulated) robot's own kinematics, as before."""
    from pydrake.lcm import DrakeLcm

    from shelfpick.systems.camera_source import add_lcm_image_ports

    spec = scenario.camera_source
    if spec.kind != "lcm":
        raise ValueError(
            f"camera_source.kind {spec.kind!r} is for `shelfpick perceive --lcm-log`; "
            "`shelfpick run` takes 'sim' or 'lcm'"
        )
    if segmenter_kind == "oracle":
        raise ValueError("--segmenter oracle reads the simulated camera's labels: use "
                         "camera_source.kind 'sim'")
    decoder = add_lcm_image_ports(
        builder, DrakeLcm(spec.lcm_url), spec.image_channel, scenario.camera.width,
        scenario.camera.height,
    )
    return dataclasses.replace(source, color_image=decoder.GetOutputPort("color_image"),
                               depth_image=decoder.GetOutputPort("depth_image"))


def _add_sensor_faults(builder, source, catalog_label_image, scenario: Scenario):
    """Inserts a SensorFaults system between the camera source and perception; returns the
    faulty source's ports (same names) and the system."""
    from shelfpick.systems.sensor_faults import add_sensor_faults

    # The renderer's labels tell where the items without usable depth are (sensor simulation).
    return add_sensor_faults(
        builder,
        source,
        catalog_label_image,
        scenario.faults,
        1.0 / scenario.camera.fps,
        scenario.random_seed,
    )


# ---- the run -------------------------------------------------------------------------------------


def run_pick(
    scenario: Scenario,
    output_dir: Path,
    use_meshcat: bool = True,
    segmenter: str = "fcn",
    checkpoint: Path | None = None,
    scenario_file: str = "",
    max_sim_time_s: float = 120.0,
    show_progress: bool = True,
    record_lcm: Path | None = None,
) -> dict:
    """Runs the pick of ``scenario`` end to end, measures it and writes the outputs.

    With ``record_lcm`` the head camera's frames and the humanoid's joint state are also
    recorded into that LCM log file (``shelfpick perceive --lcm-log`` replays it).

    Returns:
        The ``result.json`` content.
    """
    from pydrake.geometry import Meshcat
    from pydrake.systems.analysis import Simulator

    from shelfpick.models.shelf import bin_inner_box_W
    from shelfpick.scenarios import measurement
    from shelfpick.scenarios.runner import _set_meshcat_view
    from shelfpick.systems.picking_controller import PickMode
    from shelfpick.systems.sensor_faults import frames_counts

    wall_start = time.perf_counter()
    timings: dict[str, float] = {}
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    meshcat = None
    if use_meshcat and scenario.visualization.meshcat:
        meshcat = Meshcat()
        _set_meshcat_view(meshcat, scenario)
    recorder_lcm = None
    if record_lcm is not None:
        from shelfpick.systems.camera_source import LcmLogWriter

        recorder_lcm = LcmLogWriter(record_lcm)
    systems = build_pick_diagram(scenario, meshcat, segmenter, checkpoint,
                                 record_lcm=recorder_lcm)
    station, controller, fusion = systems.station, systems.controller, systems.fusion
    timings["build_s"] = time.perf_counter() - wall_start

    simulator = Simulator(systems.diagram)
    simulator.set_target_realtime_rate(0.0)
    context = simulator.get_mutable_context()
    recording = station.meshcat_visualizer is not None and scenario.visualization.record_html
    if recording:
        station.meshcat_visualizer.StartRecording(set_transforms_while_recording=False)

    def ctx(system):
        return system.GetMyContextFromRoot(context)

    plant_context = station.plant_context(context)
    clip_box_true_bin = bin_inner_box_W(scenario.target.bin, station.X_WShelf)

    views: list[dict] = []
    samples: list[dict] = []
    final: dict | None = None
    final_map = None
    last_revision = 0.0
    revision_at_view_start = 0.0
    last_view = -1
    was_capturing = False
    first_view_images = None
    current_measure = measurement.SegmentMeasures(float("nan"), float("nan"), float("nan"))
    mode_times: dict[str, float] = {}
    tick = time.perf_counter()
    crash = ""
    progress = _progress(show_progress, max_sim_time_s)
    done_since = None
    target_positions: list[tuple[float, np.ndarray]] = []
    sim_tick = time.perf_counter()
    try:
        simulator.Initialize()
        timings["initialize_s"] = time.perf_counter() - tick
        sim_tick = time.perf_counter()
        while context.get_time() < max_sim_time_s:
            simulator.AdvanceTo(context.get_time() + STEP_S)
            t = context.get_time()
            progress(t)
            memory = controller.memory(ctx(controller))
            mode_times.setdefault(memory.mode.name, t)
            revision = float(fusion.GetOutputPort("map_revision").Eval(ctx(fusion))[0])
            fused_now = revision > last_revision
            V_WC = systems.velocity.get_output_port().Eval(ctx(systems.velocity))
            camera_speed = float(np.linalg.norm(V_WC[3:]))
            if fused_now and memory.mode == PickMode.LOOK_AROUND:
                truth = measurement.target_truth(station, plant_context)
                current_measure = _measure_map(systems, context, truth)
            samples.append(
                {
                    "t": t,
                    "camera_speed": camera_speed,
                    "fused": fused_now,
                    **current_measure.as_dict(),
                }
            )
            last_revision = revision
            view = int(controller.GetOutputPort("view_index").Eval(ctx(controller))[0])
            if view != last_view and view >= 0:
                revision_at_view_start = revision
                last_view = view
            capturing = controller.GetOutputPort("capturing").Eval(ctx(controller))[0] == 1.0
            if capturing and not was_capturing:
                if first_view_images is None:
                    first_view_images = _head_camera_images(station, context)
                truth = measurement.target_truth(station, plant_context)
                measures = _measure_map(systems, context, truth)
                baseline = _single_view_baseline(systems, context, truth, clip_box_true_bin)
                views.append(
                    {
                        "view": view,
                        "t": t,
                        "camera_speed": camera_speed,
                        "fused": revision > revision_at_view_start,
                        **measures.as_dict(),
                        "baseline": baseline.as_dict(),
                    }
                )
            was_capturing = capturing
            if final is None and memory.mode.value >= PickMode.PLAN_REACH.value:
                truth = measurement.target_truth(station, plant_context)
                final = _measure_map(systems, context, truth).as_dict()
                final_map = fusion.GetOutputPort("map").Eval(ctx(fusion))
            if memory.mode in (PickMode.DONE, PickMode.FAILED):
                done_since = t if done_since is None else done_since
                if memory.mode == PickMode.FAILED and t >= done_since + 0.5:
                    break
                # Measurement waits (ground truth) for the released item to come to rest.
                p_WTarget = measurement.target_truth(station, plant_context).p_WCenter
                target_positions.append((t, p_WTarget))
                before = [p for t_p, p in target_positions if t_p <= t - REST_WINDOW_S]
                at_rest = measurement.pick_outcome(
                    station, plant_context, before[-1] if before else None
                ).target_at_rest
                if t >= done_since + MAX_SETTLE_AFTER_DONE_S or (
                    at_rest and t >= done_since + MIN_SETTLE_AFTER_DONE_S
                ):
                    break
    except Exception as error:  # any failure inside the run is a result too
        # Whatever broke, what was computed so far (map, views, recording) is still saved below.
        crash = f"{type(error).__name__}: {error}"
    progress(None)
    if recorder_lcm is not None:
        recorder_lcm.close()
    timings["simulate_s"] = time.perf_counter() - sim_tick
    timings["sim_time_s"] = context.get_time()
    memory = controller.memory(ctx(controller))
    before = [p for t_p, p in target_positions if t_p <= context.get_time() - REST_WINDOW_S]
    outcome = measurement.pick_outcome(station, plant_context, before[-1] if before else None)

    nan_measures = measurement.SegmentMeasures(float("nan"), float("nan"), float("nan"))
    if final is None:
        final = nan_measures.as_dict()
    baseline_best = _best_baseline(views)
    if final_map is None:
        # No plan was reached (a failure or a crash): save the map as it stands.
        final_map = _try_eval(lambda: fusion.GetOutputPort("map").Eval(ctx(fusion)))
    files = []
    output_errors: dict[str, str] = {}
    tick = time.perf_counter()

    def save(name: str, write) -> None:
        # One output failing to write must not lose the others (nor result.json).
        try:
            write()
            files.append(name)
        except Exception as error:  # recorded in result.json
            output_errors[name] = f"{type(error).__name__}: {error}"

    if final_map is not None:
        save("map.npz", lambda: final_map.save(output_dir / "map.npz"))
    save("views.csv", lambda: _write_views_csv(output_dir / "views.csv", views))
    if first_view_images is not None:
        from shelfpick.scenarios.runner import save_views_png

        save(
            "views.png",
            lambda: save_views_png(
                output_dir / "views.png",
                *first_view_images,
                title=f"{scenario.name}: the head camera at the first look-around view",
            ),
        )
    save(
        "iou_vs_time.png",
        lambda: _plot_iou_vs_time(output_dir / "iou_vs_time.png", samples, views, scenario),
    )
    if recording:

        def write_meshcat() -> None:
            station.meshcat_visualizer.StopRecording()
            station.meshcat_visualizer.PublishRecording()
            (output_dir / "meshcat.html").write_text(meshcat.StaticHtml())

        save("meshcat.html", write_meshcat)
    timings["write_outputs_s"] = time.perf_counter() - tick
    timings["total_wall_s"] = time.perf_counter() - wall_start
    stats = _try_eval(lambda: fusion.GetOutputPort("fusion_stats").Eval(ctx(fusion)))
    if crash:
        failure_reason, failure_detail = RUN_CRASHED, crash
    elif memory.mode == PickMode.FAILED:
        failure_reason, failure_detail = memory.failure_reason, memory.failure_detail
    elif memory.mode != PickMode.DONE:
        failure_reason = RUN_TIMED_OUT
        failure_detail = f"still in {memory.mode.name} at the {max_sim_time_s:g} s time limit"
    elif not outcome.success:
        failure_reason, failure_detail = "not_placed", memory.failure_detail
    else:
        failure_reason, failure_detail = "", ""
    result = {
        "scenario": scenario.name,
        "scenario_file": scenario_file,
        "success": bool(outcome.success and memory.mode == PickMode.DONE and not crash),
        "failure_reason": failure_reason,
        "failure_detail": failure_detail,
        "target": scenario.target.item,
        "bin": scenario.target.bin,
        "segmenter": systems.segmenter_kind,
        "solid_completion": scenario.map.solid_completion,
        "views": [{key: v[key] for key in _VIEW_KEYS} for v in views],
        "final": final,
        "baseline_single_view": baseline_best,
        "views_detail": views,
        "outcome": dataclasses.asdict(outcome),
        "controller_log": [[round(t, 3), entry] for t, entry in memory.log],
        "X_WShelf_estimate": None
        if memory.X_WShelf is None
        else {
            "translation": memory.X_WShelf.translation().tolist(),
            "rpy_deg": np.rad2deg(memory.X_WShelf.rotation().ToRollPitchYaw().vector()).tolist(),
        },
        "mode_start_times_s": {key: round(value, 3) for key, value in mode_times.items()},
        "fusion": None
        if stats is None
        else {
            "frames_fused": stats.frames_fused,
            "frames_skipped": dict(stats.frames_skipped),
        },
        "faults": dataclasses.asdict(scenario.faults) if scenario.faults.any_active() else None,
        "sensor_frames": None
        if systems.sensor_faults is None
        else _try_eval(lambda: frames_counts(systems.sensor_faults, ctx(systems.sensor_faults))),
        "timings": {key: round(value, 3) for key, value in timings.items()},
        "lcm_log": None if record_lcm is None else str(record_lcm),
        "files": [*files, "result.json"],
    }
    if output_errors:
        result["output_errors"] = output_errors
    (output_dir / "result.json").write_text(json.dumps(_jsonable(result), indent=2))
    return result


def _try_eval(evaluate):
    """``evaluate()``, or None when it raises (reading what is left after a crash)."""
    try:
        return evaluate()
    except Exception:  # the crash itself is already recorded
        return None


def _head_camera_images(station, context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The head camera's color (RGB), catalog labels and depth now (for ``views.png`` only)."""
    station_context = station.diagram.GetMyContextFromRoot(context)

    def image(name):
        return np.array(station.diagram.GetOutputPort(name).Eval(station_context).data, copy=True)

    return (
        image("color_image")[:, :, :3],
        image("catalog_label_image")[:, :, 0],
        image("depth_image")[:, :, 0],
    )


_VIEW_KEYS = ("t", "camera_speed", "fused", "box_iou", "volume_iou", "centroid_error_m")


def _measure_map(systems: PickSystems, context, truth):
    from shelfpick.scenarios import measurement

    segment_context = systems.target_segment.GetMyContextFromRoot(context)
    mask = systems.target_segment.GetOutputPort("target_mask").Eval(segment_context)
    label_map = systems.fusion.GetOutputPort("map").Eval(
        systems.fusion.GetMyContextFromRoot(context)
    )
    if mask is None or label_map is None:
        return measurement.SegmentMeasures(float("nan"), float("nan"), float("nan"))
    centroid = systems.target_segment.GetOutputPort("centroid_W").Eval(segment_context)
    return measurement.measure_segment(label_map.grid, mask, centroid, truth)


def _single_view_baseline(systems: PickSystems, context, truth, clip_box):
    """The usual method on the current frame: the target's pixels in 3D, voxelized."""
    from shelfpick.perception.label_map import VoxelGrid
    from shelfpick.scenarios import measurement

    station_context = systems.diagram.GetSubsystemByName("station").GetMyContextFromRoot(context)
    station_diagram = systems.station.diagram
    depth = np.squeeze(station_diagram.GetOutputPort("depth_image").Eval(station_context).data)
    X_WC = station_diagram.GetOutputPort("X_WC").Eval(station_context)
    if systems.sensor_faults is not None:
        # The usual method sees the same faulty sensor as the map.
        sensor_context = systems.sensor_faults.GetMyContextFromRoot(context)
        depth = np.squeeze(
            systems.sensor_faults.GetOutputPort("depth_image").Eval(sensor_context).data
        )
        X_WC = systems.sensor_faults.GetOutputPort("X_WC").Eval(sensor_context)
    probabilities = systems.segmenter.GetOutputPort("probabilities").Eval(
        systems.segmenter.GetMyContextFromRoot(context)
    )
    label_map = systems.fusion.GetOutputPort("map").Eval(
        systems.fusion.GetMyContextFromRoot(context)
    )
    grid = (
        label_map.grid
        if label_map is not None
        else VoxelGrid(
            clip_box.X_ShelfBin.GetAsMatrix4(),
            clip_box.size_m,
            systems.station.scenario.map.voxel_size_m,
        )
    )
    points_W = measurement.single_view_points_W(
        depth, probabilities, systems.intrinsics, X_WC, systems.target_label, clip_box
    )
    return measurement.measure_single_view(grid, points_W, truth)


def _best_baseline(views: list[dict]) -> dict:
    best = None
    for view in views:
        box = view["baseline"]["box_iou"]
        if box is not None and (best is None or box > best["box_iou"]):
            best = {**view["baseline"], "view": view["view"]}
    return best or {"box_iou": None, "volume_iou": None, "centroid_error_m": None, "view": None}


def _write_views_csv(path: Path, views: list[dict]) -> None:
    columns = ["view", *_VIEW_KEYS]
    baseline_columns = ["baseline_box_iou", "baseline_volume_iou", "baseline_centroid_error_m"]
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(columns + baseline_columns)
        for view in views:
            writer.writerow(
                [view[key] for key in columns]
                + [view["baseline"][key.removeprefix("baseline_")] for key in baseline_columns]
            )


def _plot_iou_vs_time(path: Path, samples: list[dict], views: list[dict], scenario) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    t = np.array([s["t"] for s in samples])
    figure, axis = plt.subplots(figsize=(9, 4.2), constrained_layout=True)
    for key, label, color in (
        ("box_iou", "box IU", "tab:blue"),
        ("volume_iou", "volume IU", "tab:green"),
    ):
        values = np.array([np.nan if s[key] is None else s[key] for s in samples])
        axis.plot(t, values, color=color, label=f"{label} (multi-view map)")
    baseline = [v["baseline"]["box_iou"] for v in views]
    if views:
        axis.plot(
            [v["t"] for v in views],
            [np.nan if b is None else b for b in baseline],
            "o",
            color="tab:orange",
            label="box IU, single view (usual method)",
        )
    fused_t = [s["t"] for s in samples if s["fused"]]
    for t_fused in fused_t:
        axis.axvline(t_fused, color="0.85", linewidth=0.8, zorder=0)
    axis.set_xlabel("time [s]")
    axis.set_ylabel("IU")
    axis.set_ylim(0, 1)
    twin = axis.twinx()
    twin.plot(t, [s["camera_speed"] for s in samples], color="tab:red", linewidth=0.8)
    twin.set_ylabel("camera speed [m/s]", color="tab:red")
    axis.legend(loc="upper left", fontsize=8)
    axis.set_title(
        f"{scenario.name}: {scenario.target.item} in {scenario.target.bin} "
        "(grey lines: fused frames)"
    )
    figure.savefig(path, dpi=90)
    plt.close(figure)


def _progress(show: bool, total_s: float):
    if not show:
        return lambda t: None
    from tqdm import tqdm

    bar = tqdm(total=round(total_s, 1), unit="sim s", leave=False, desc="pick")

    def update(t):
        if t is None:
            bar.close()
        else:
            bar.n = round(t, 2)
            bar.refresh()

    return update


def _jsonable(value):
    if isinstance(value, dict):
        return {str(key): _jsonable(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
