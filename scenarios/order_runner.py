"""A whole APC 2016 work order in one world: the targets picked one after another into the tote.

:func:`run_order` builds the shelf with the task's contents (every item dropped at a random pose
drawn from the order's seed), plans the order (:func:`shelfpick.planning.order_plan.plan_order`) and
picks the targets in it. Each target is one pick diagram
(:func:`shelfpick.scenarios.pick_runner.run_pick`) that goes on from the world the previous one
left: the whole plant's state (the robot where it stood after its place check, the items where
they lie, those already in the tote) and the sim time. The robot walks back to its stance
(:class:`shelfpick.systems.picking_controller.PickingController`'s ``stance``), localizes the
shelf again and looks into the next bin. A bin's map survives the picks of other bins: a
target tried again later (its first try failed before the hand went in) fuses into the map of
its first try. The order stops at the time limit, in sim time; a target of a row the robot
cannot serve (chance 0 in the planner's priors) is not tried.

The run writes, in its output folder: one folder per tried target (the pick's own outputs),
``apc_output.json`` (the challenge's output file, from what the robot believes it did),
``score.json`` (the score from the plant's truth, with each target's try and the check of the
output file against the plant) and ``order.md`` (the result table).
"""

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform

from shelfpick.models.catalog import item_by_label
from shelfpick.models.scene import sample_drop_poses
from shelfpick.models.shelf import BIN_NAMES, bin_inner_box_W
from shelfpick.planning.look_around import LOOK_AROUND_MODES
from shelfpick.planning.order_plan import OrderPlanConfig, PlannedTarget, plan_order, row_of
from shelfpick.scenarios.apc_score import (
    IN_BIN,
    TargetTry,
    apc_output,
    score_task,
    target_points,
)
from shelfpick.scenarios.apc_task import ApcTask
from shelfpick.scenarios.order_measurement import item_ends, output_mismatches, plant_output
from shelfpick.scenarios.outputs import jsonable
from shelfpick.scenarios.pick_runner import PickOptions, PickRun, WorldStart, run_pick
from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import (
    ItemPlacement,
    Scenario,
    TargetSpec,
    default_scenario_path,
    load_scenario,
    validate_scenario,
)

NOT_SERVABLE = "not_servable"
NOT_TRIED = "not_tried"
WORLD_LOST = "world_lost"
# The head camera's size in an order: the benchmark's (the FCN runs on every frame of 9 picks).
ORDER_CAMERA_SIZE = (320, 240)
# A bin's drop poses are redrawn (from the order's seed) until its items fit.
MAX_DROP_SEEDS = 100
# A target whose pick failed so, its item still in its bin, is tried again while time is left.
RETRIED_FAILURES = ("target_not_found", "grasp_failed", "reach_infeasible", "timed_out",
                    "shelf_not_found")
# A try that failed so never put the hand into the bin: its map still shows the bin as it is,
# and the retry fuses into it.
MAP_KEPT_FAILURES = ("target_not_found", "reach_infeasible")
# A whole shelf of items holds some that creep by a millimeter on their stacks; counted as
# moving, each wakes its neighbours and the shelf never sleeps. In an order, an item that stays
# within these of where it came to rest is quiet (a pick's scenario keeps ItemSleepConfig's).
ORDER_SLEEP_DRIFT_M = 0.003
ORDER_SLEEP_DRIFT_DEG = 1.5
# Sim time the items get to fall and settle in the benchmark's scenes.
ORDER_SETTLE_TIME_S = 1.5


@dataclasses.dataclass
class OrderOptions:
    """How a work order is run.

    Attributes:
        output_dir: Where the outputs go.
        seed: The order's seed: the items' drop poses come from it alone.
        time_limit_s: The order's sim time limit (the challenge's 15 minutes).
        max_target_s: The most sim time one target may take.
        min_target_s: A target is not started with less sim time than this left.
        segmenter: ``fcn`` or ``oracle`` (see :class:`PickOptions`).
        checkpoint: The FCN checkpoint (None: the shipped one).
        use_meshcat: Record each pick in Meshcat (``meshcat.html`` per target; slower).
        show_progress: Show each pick's progress.
        fcn_threads: torch threads of the FCN.
        look_around_by_row: The look-around of a target's first try, per shelf row from the
            top (A-C) down: the top row's floors are level with the camera, where the paper's
            fixed views graze the bin; the active look-around chooses views into it.
        retry_look_around: The look-around of a target's second try (``active``: views chosen
            on the first try's map, when it is kept; ``fixed``: the paper's views again).
        plan: The order planner's priors.
    """

    output_dir: Path = Path("out/order")
    seed: int = 0
    time_limit_s: float = 900.0
    max_target_s: float = 150.0
    min_target_s: float = 30.0
    segmenter: str = "fcn"
    checkpoint: Path | None = None
    use_meshcat: bool = False
    show_progress: bool = True
    fcn_threads: int = 2
    look_around_by_row: list[str] = dataclasses.field(
        default_factory=lambda: ["active", "fixed", "fixed", "fixed"])
    retry_look_around: str = "active"
    plan: OrderPlanConfig = dataclasses.field(default_factory=OrderPlanConfig)

    def validate(self) -> None:
        """Raises ValueError naming the first bad option and its value."""
        for name in ("time_limit_s", "max_target_s", "min_target_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {value!r}")
        if self.min_target_s > self.max_target_s:
            raise ValueError(f"min_target_s ({self.min_target_s}) must be <= max_target_s "
                             f"({self.max_target_s})")
        if len(self.look_around_by_row) != 4 or any(
                mode not in LOOK_AROUND_MODES for mode in self.look_around_by_row):
            raise ValueError(f"look_around_by_row must be 4 of {', '.join(LOOK_AROUND_MODES)} "
                             f"(rows A-C to J-L), got {self.look_around_by_row!r}")
        if self.retry_look_around not in LOOK_AROUND_MODES:
            raise ValueError(f"retry_look_around must be one of {', '.join(LOOK_AROUND_MODES)}, "
                             f"got {self.retry_look_around!r}")
        if self.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {self.seed!r}")
        self.plan.validate("OrderOptions.plan")


def order_scenario(task: ApcTask, bin_name: str, item: str,
                   contents: dict[str, list[ItemPlacement]], use_meshcat: bool = False,
                   seed: int = 0) -> Scenario:
    """The scenario of one target of ``task``: ``scenarios/default.yaml``'s robot, tote, map and
    look-around, the benchmark's camera size, the whole shelf's ``contents`` (from
    :func:`drop_poses`), the order's item sleep drift and the target.

    Raises:
        ScenarioError: when the task's contents make no valid scenario (naming the field).
    """
    template = load_scenario(default_scenario_path())
    camera = copy.deepcopy(template.camera)  # a Drake CameraConfig, not a dataclass
    camera.width, camera.height = ORDER_CAMERA_SIZE
    visualization = dataclasses.replace(
        template.visualization, meshcat=use_meshcat, record_html=use_meshcat
    )
    item_sleep = dataclasses.replace(template.item_sleep, max_drift_m=ORDER_SLEEP_DRIFT_M,
                                     max_drift_deg=ORDER_SLEEP_DRIFT_DEG)
    scenario = dataclasses.replace(
        template,
        name=f"order_{bin_name}_{item}",
        random_seed=int(seed),
        output_dir=f"out/order/{bin_name}",
        bin_contents=contents,
        target=TargetSpec(item=item, bin=bin_name, contents_listed=True),
        camera=camera,
        visualization=visualization,
        item_sleep=item_sleep,
        settle_time_s=ORDER_SETTLE_TIME_S,
    )
    validate_scenario(scenario)
    return scenario


def drop_poses(task: ApcTask, seed: int) -> dict[str, list[ItemPlacement]]:
    """Each bin's items at random drop poses (in the bin's frame), drawn from ``seed`` and the
    bin alone; a bin's draw is redrawn when its items do not fit side by side or stacked.

    Raises:
        ValueError: naming a bin whose items none of ``MAX_DROP_SEEDS`` draws could place.
    """
    contents = {}
    X_WShelf = RigidTransform()  # the template's shelf: the nominal layout
    for bin_name, items in sorted(task.bin_contents.items()):
        if not items:
            continue
        box_W = bin_inner_box_W(bin_name, X_WShelf)
        last = ""
        for attempt in range(MAX_DROP_SEEDS):
            rng = np.random.default_rng([seed, BIN_NAMES.index(bin_name), attempt])
            try:
                poses_W = sample_drop_poses(rng, box_W, list(items))
            except ValueError as error:
                last = str(error)
                continue
            X_BinW = box_W.X_ShelfBin.inverse()
            contents[bin_name] = [
                ItemPlacement(name=name, X_BinItem=Transform(X_BinW @ X_WItem))
                for name, X_WItem in zip(items, poses_W, strict=True)
            ]
            break
        else:
            raise ValueError(f"seed {seed}: no drop poses fit {bin_name}'s items in "
                             f"{MAX_DROP_SEEDS} draws (last: {last})")
    return contents


def planned_targets(task: ApcTask, config: OrderPlanConfig) -> list[PlannedTarget]:
    """The work order's targets, each with its bin's points, in the order the planner picks."""
    targets = [(e.bin, e.item, task.items_in_bin(e.bin), target_points(task.items_in_bin(e.bin)))
               for e in task.work_order]
    return plan_order(targets, config)


@dataclasses.dataclass
class _TargetRecord:
    """One work-order target's try, for ``score.json``."""

    order_index: int
    planned: PlannedTarget
    retry_of: int | None = None
    initial_map: bool = False
    start_s: float | None = None
    try_: TargetTry | None = None
    result: dict | None = None
    folder: str = ""

    def record(self) -> dict:
        result = self.result or {}
        return {
            "order_index": self.order_index,
            "bin": self.planned.bin,
            "item": self.planned.item,
            "planned": self.planned.record(),
            "retry_of": self.retry_of,
            "map_from_earlier_try": self.initial_map,
            "look_around_mode": result.get("look_around", {}).get("mode"),
            "start_s": None if self.start_s is None else round(self.start_s, 2),
            "time_s": None if self.start_s is None else round(self.try_.time_s, 2),
            "believed_failure_reason": None if self.try_ is None else self.try_.failure_reason,
            "believed_target_at": None if self.try_ is None else self.try_.believed_at,
            "pick_failure_reason": result.get("failure_reason"),
            "pick_failure_detail": result.get("failure_detail"),
            "controller_believed_success": result.get("controller_believed_success"),
            "plant_success": result.get("success"),
            "walked_to_stance_from": result.get("walked_to_stance_from"),
            "folder": self.folder,
        }


def _pick_options(options: OrderOptions, folder: Path, stop_s: float,
                  task_file: str) -> PickOptions:
    return PickOptions(
        output_dir=folder, use_meshcat=options.use_meshcat, segmenter=options.segmenter,
        checkpoint=options.checkpoint, max_sim_time_s=stop_s, show_progress=options.show_progress,
        scenario_file=task_file, fcn_threads=options.fcn_threads,
    )


def _believed_failure(result: dict) -> str:
    """"" when the robot believes the target is in the tote, else why not (its own reason)."""
    if result.get("controller_believed_success"):
        return ""
    return result.get("failure_reason") or "not_done"


def rode_along_item(result: dict) -> str:
    """The item the robot saw ride along into the tote with the target ("" when none), from a
    pick's ``result.json``."""
    check = result.get("place_check") or {}
    return item_by_label(check["rode_along_label"]).name if check.get("rode_along") else ""


def _off_shelf(ends: dict) -> frozenset[str]:
    """The item instances not in any bin (the next pick does not blame itself for them)."""
    return frozenset(name for name, end in ends.items() if end.where != IN_BIN)


@dataclasses.dataclass
class _OrderWorld:
    """What goes from one target's pick to the next."""

    contents: dict[str, list[ItemPlacement]]
    start: WorldStart | None = None
    ends: dict = dataclasses.field(default_factory=dict)
    # Bin -> its map from a try whose hand never went in (what the retry fuses into).
    maps: dict = dataclasses.field(default_factory=dict)

    @property
    def now_s(self) -> float:
        return 0.0 if self.start is None else self.start.time_s

    @property
    def lost(self) -> bool:
        """The last pick left a state that cannot go on (a crash made it non-finite)."""
        return self.start is not None and not bool(np.all(np.isfinite(self.start.plant_state)))


def _try_target(task: ApcTask, options: OrderOptions, record: _TargetRecord,
                world: _OrderWorld, task_file: str) -> None:
    """Picks ``record``'s target going on from ``world`` (or records why it is not tried)."""
    planned = record.planned
    if planned.success == 0.0:
        record.try_ = TargetTry(planned.bin, planned.item, 0.0, NOT_SERVABLE)
        return
    if world.lost or options.time_limit_s - world.now_s < options.min_target_s:
        record.try_ = TargetTry(planned.bin, planned.item, 0.0,
                                WORLD_LOST if world.lost else NOT_TRIED)
        return
    scenario = order_scenario(task, planned.bin, planned.item, world.contents,
                              options.use_meshcat, options.seed)
    folder = Path(options.output_dir) / f"{record.order_index:02d}_{planned.bin}_{planned.item}"
    now = world.now_s
    stop_s = min(now + options.max_target_s, options.time_limit_s)
    pick_options = _pick_options(options, folder, stop_s, task_file)
    pick_options.look_around_mode = options.look_around_by_row[row_of(planned.bin)]
    initial_map = None
    if record.retry_of is not None:
        pick_options.look_around_mode = options.retry_look_around
        initial_map = world.maps.get(planned.bin)
    run = run_pick(scenario=scenario, options=pick_options, start=world.start,
                   ignored_items=_off_shelf(world.ends), initial_map=initial_map)
    world.start = run.world_end()
    if run.result["failure_reason"] in MAP_KEPT_FAILURES:
        world.maps[planned.bin] = run.label_map()
    else:
        world.maps.pop(planned.bin, None)
    station = run.systems.station
    world.ends = item_ends(station, station.plant_context(run.context), scenario.ordered_place)
    record.start_s, record.result, record.folder = now, run.result, folder.name
    record.initial_map = initial_map is not None
    record.result["walked_to_stance_from"] = _walked_from(run)
    record.try_ = TargetTry(planned.bin, planned.item, world.now_s - now,
                            _believed_failure(run.result),
                            run.result.get("controller_believed_target_at", ""),
                            rode_along_item(run.result))


def run_order(task: ApcTask, options: OrderOptions, task_file: str = "") -> dict:
    """Picks ``task``'s work order in one world and scores it (see the module docstring).

    The targets go in the planned order; while time is left, the targets whose pick failed in a
    way that left them in their bin (``RETRIED_FAILURES``) are tried once more, in the same order,
    with ``retry_look_around``; a first try that never put its hand into the bin
    (``MAP_KEPT_FAILURES``) hands its map to the second, which fuses into it.

    Returns:
        ``score.json``'s content.
    """
    options.validate()
    if not task.work_order:
        raise ValueError("the task's work order is empty: nothing to pick")
    Path(options.output_dir).mkdir(parents=True, exist_ok=True)
    world = _OrderWorld(drop_poses(task, options.seed))
    records = [_TargetRecord(k, p) for k, p in enumerate(planned_targets(task, options.plan), 1)]
    for record in records:
        _try_target(task, options, record, world, task_file)
        _write_partial(task, options, records, world)
    for first in list(records):
        if first.try_.failure_reason not in RETRIED_FAILURES or world.lost or (
                options.time_limit_s - world.now_s < options.min_target_s):
            continue
        retry = _TargetRecord(len(records) + 1, first.planned, retry_of=first.order_index)
        records.append(retry)
        _try_target(task, options, retry, world, task_file)
        _write_partial(task, options, records, world)
    if world.start is None:
        world.ends = _initial_ends(task, world.contents)
    return _write_order_outputs(task, options, records, world.ends, world.now_s, complete=True)


def _write_partial(task: ApcTask, options: OrderOptions, records: list[_TargetRecord],
                   world: _OrderWorld) -> None:
    """The outputs so far (``complete`` false), so a stopped order keeps what it did."""
    if world.start is not None:
        _write_order_outputs(task, options, records, world.ends, world.now_s, complete=False)


def _walked_from(run: PickRun):
    controller = run.systems.controller
    return controller.memory(controller.GetMyContextFromRoot(run.context)).walked_to_stance_from


def _initial_ends(task: ApcTask, contents: dict[str, list[ItemPlacement]]) -> dict:
    """Where the items are before any pick (when no target could be tried)."""
    entry = task.work_order[0]
    scenario = order_scenario(task, entry.bin, entry.item, contents)
    station = make_station(scenario)
    context = station.diagram.CreateDefaultContext()
    return item_ends(station, station.plant_context(context), scenario.ordered_place)


def _write_order_outputs(task: ApcTask, options: OrderOptions, records: list[_TargetRecord],
                         ends: dict, end_time_s: float, complete: bool) -> dict:
    # A retried target's last try is the one that counts (score_task takes one per target).
    last_try = {}
    for record in records:
        if record.try_ is not None and (record.retry_of is None or record.result is not None):
            last_try[(record.planned.bin, record.planned.item)] = record.try_
    tries = list(last_try.values())
    score = score_task(task, list(ends.values()), tries)
    believed = apc_output(task, tries)
    truth = plant_output(task, ends)
    mismatches = output_mismatches(believed, truth)
    score.update({
        "complete": complete,
        "seed": options.seed,
        "sim_time_s": round(end_time_s, 2),
        "time_limit_s": options.time_limit_s,
        "wrong_item_penalties": sum(1 for p in score["penalties"] if p["points"] == -12),
        "output_matches_plant": not mismatches,
        "output_mismatches": mismatches,
        "plant_output": truth,
        "tries": [r.record() for r in records],
    })
    out = Path(options.output_dir)
    (out / "apc_output.json").write_text(json.dumps(believed, indent=2) + "\n")
    (out / "score.json").write_text(json.dumps(jsonable(score), indent=2) + "\n")
    (out / "order.md").write_text(order_table(score) + "\n")
    return score


def order_table(score: dict) -> str:
    """The run's result table (markdown): per try in the order made, points (on a target's last
    try), time and failure reason, then the penalties and the total."""
    targets = {(t["bin"], t["item"]): t for t in score["targets"]}
    tries_by_target = {}
    for entry in score["tries"]:
        if entry["retry_of"] is None or entry["time_s"]:
            tries_by_target[(entry["bin"], entry["item"])] = entry
    lines = ["| # | bin | item | points | time (sim s) | failure reason |",
             "| --- | --- | --- | --- | --- | --- |"]
    for entry in score["tries"]:
        target = targets[(entry["bin"], entry["item"])]
        time_s = "" if entry["start_s"] is None else f"{entry['time_s']:.1f}"
        last = entry is tries_by_target[(entry["bin"], entry["item"])]
        points = target["points"] if last else ""
        reason = target["failure_reason"] if last else entry["believed_failure_reason"]
        again = f" (again, #{entry['retry_of']})" if entry["retry_of"] else ""
        lines.append(f"| {entry['order_index']} | {entry['bin']} | {entry['item']}{again} | "
                     f"{points} | {time_s} | {reason} |")
    for penalty in score["penalties"]:
        lines.append(f"| | {penalty['start_bin']} | {penalty['item']} | {penalty['points']} | | "
                     f"penalty: {penalty['reason']} |")
    lines.append(f"| | | **total** | **{score['total']}** | {score['sim_time_s']:.1f} | |")
    return "\n".join(lines)


__all__ = [
    "NOT_SERVABLE",
    "NOT_TRIED",
    "OrderOptions",
    "MAP_KEPT_FAILURES",
    "RETRIED_FAILURES",
    "WORLD_LOST",
    "drop_poses",
    "order_scenario",
    "order_table",
    "planned_targets",
    "rode_along_item",
    "run_order",
]
