"""``shelfpick order``: APC 2016 pick-task files.

* ``shelfpick order --generate N --seed S --out DIR`` writes N task files drawn the way the
  challenge drew them (:func:`shelfpick.scenarios.apc_task.generate_task`).
* ``shelfpick order TASK.json [--out DIR] [--time-limit-s 900] [--seed S]`` checks a task file
  (a bad one is rejected naming the entry), writes ``plan.json`` (the order in which the robot
  picks its targets, with each target's points and the plan's expectations), then picks the
  work order in one world (:func:`shelfpick.scenarios.order_runner.run_order`) and writes
  ``apc_output.json``, ``score.json`` and ``order.md``. ``--plan-only`` stops after the plan.
"""

import argparse
import json
from pathlib import Path

from shelfpick.planning.order_plan import OrderPlanConfig
from shelfpick.scenarios.apc_task import ApcTask, load_task, write_generated_tasks
from shelfpick.scenarios.order_runner import OrderOptions, planned_targets, run_order
from shelfpick.systems.perception_diagram import SEGMENTERS


def add_order_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds ``shelfpick order``'s arguments."""
    parser.add_argument("task", nargs="?", type=Path, metavar="TASK.json",
                        help="an APC 2016 pick-task file to check and plan")
    parser.add_argument("--generate", type=int, metavar="N",
                        help="write N random task files instead (12 targets, one per bin, bins "
                        "holding 1 to 8 items)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of --generate, or of the items' drop poses (default 0)")
    parser.add_argument("--out", type=Path, default=Path("out/order"),
                        help="output directory (default out/order)")
    parser.add_argument("--time-limit-s", type=float, default=900.0,
                        help="the order's limit in simulated time (default 900, the challenge's)")
    parser.add_argument("--max-target-s", type=float, default=OrderOptions.max_target_s,
                        help="the most simulated time one target may take (default "
                        f"{OrderOptions.max_target_s:g})")
    parser.add_argument("--plan-only", action="store_true",
                        help="check the task and write plan.json, without picking")
    parser.add_argument("--segmenter", choices=SEGMENTERS, default="fcn",
                        help="fcn (default) or oracle (the renderer's labels: measurement only)")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="FCN checkpoint (default: the shipped one)")
    parser.add_argument("--fcn-threads", type=int, default=2,
                        help="torch threads of the FCN (default 2)")
    parser.add_argument("--row-success", type=float, nargs=4, default=None,
                        metavar=("A_C", "D_F", "G_I", "J_L"),
                        help="the planner's chance of a pick per shelf row, top to bottom; 0 "
                        "marks a row not servable (default: "
                        f"{' '.join(f'{p:g}' for p in OrderPlanConfig().row_success)})")
    parser.add_argument("--meshcat", action="store_true",
                        help="record each pick in Meshcat (meshcat.html per target; slower)")


def planned_order(task: ApcTask, config: OrderPlanConfig | None = None) -> list[dict]:
    """The task's targets in the order the robot picks them, as records."""
    return [planned.record() for planned in planned_targets(task, config or OrderPlanConfig())]


def order_command(args: argparse.Namespace) -> int:
    """Runs ``shelfpick order``; returns the exit code."""
    if (args.generate is None) == (args.task is None):
        raise ValueError("give either a TASK.json to pick or --generate N")
    if args.generate is not None:
        paths = write_generated_tasks(args.out, args.generate, args.seed)
        print(f"wrote {len(paths)} task file(s) to {args.out} (seed {args.seed})")
        return 0
    task = load_task(args.task)
    options = OrderOptions(
        output_dir=args.out, seed=args.seed, time_limit_s=args.time_limit_s,
        max_target_s=args.max_target_s, segmenter=args.segmenter, checkpoint=args.checkpoint,
        use_meshcat=args.meshcat, fcn_threads=args.fcn_threads,
        plan=OrderPlanConfig() if args.row_success is None else OrderPlanConfig(
            row_success=list(args.row_success)),
    )
    options.validate()
    order = planned_order(task, options.plan)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "plan.json").write_text(
        json.dumps({"task": str(args.task), "order": order}, indent=2) + "\n"
    )
    print(f"{args.task}: {len(task.work_order)} target(s), planned by expected points per s:")
    for k, target in enumerate(order, start=1):
        print(f"  {k:2d}. {target['bin']} {target['item']}: {target['points']} points, "
              f"chance {target['success']:.2f}, {target['time_s']:.0f} s")
    if args.plan_only:
        print(f"wrote {args.out / 'plan.json'}")
        return 0
    score = run_order(task, options, task_file=str(args.task))
    print(order_summary(score))
    print(f"wrote {args.out / 'score.json'}, {args.out / 'apc_output.json'} and "
          f"{args.out / 'order.md'}")
    return 0


def order_summary(score: dict) -> str:
    """One line per target and the total, for the terminal."""
    lines = []
    for target in score["targets"]:
        time_s = "" if target["time_s"] is None else f" in {target['time_s']:.0f} s"
        outcome = f"+{target['points']}" if target["points"] else target["failure_reason"]
        lines.append(f"  {target['bin']} {target['item']}: {outcome}{time_s}")
    for penalty in score["penalties"]:
        lines.append(f"  {penalty['item']} (from {penalty['start_bin']}): {penalty['points']} "
                     f"({penalty['reason']})")
    match = "matches" if score["output_matches_plant"] else "does NOT match"
    lines.append(f"total {score['total']} points in {score['sim_time_s']:.0f} s of sim time; the "
                 f"output file {match} the plant")
    return "\n".join(lines)


__all__ = ["add_order_arguments", "order_command", "order_summary", "planned_order"]
