"""``shelfpick order``: APC 2016 pick-task files.

* ``shelfpick order --generate N --seed S --out DIR`` writes N task files drawn the way the
  challenge drew them (:func:`shelfpick.scenarios.apc_task.generate_task`).
* ``shelfpick order TASK.json [--out DIR]`` checks a task file (a bad one is rejected naming the
  entry) and writes ``plan.json``: the order in which the robot would pick its targets, with each
  target's points and the plan's expectations. Picking the order in one simulation is not built
  yet (the README's APC section says what stands).
"""

import argparse
import json
from pathlib import Path

from shelfpick.planning.order_plan import OrderPlanConfig, plan_order
from shelfpick.scenarios.apc_score import target_points
from shelfpick.scenarios.apc_task import ApcTask, load_task, write_generated_tasks


def add_order_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds ``shelfpick order``'s arguments."""
    parser.add_argument("task", nargs="?", type=Path, metavar="TASK.json",
                        help="an APC 2016 pick-task file to check and plan")
    parser.add_argument("--generate", type=int, metavar="N",
                        help="write N random task files instead (12 targets, one per bin, bins "
                        "holding 1 to 8 items)")
    parser.add_argument("--seed", type=int, default=0, help="seed of --generate (default 0)")
    parser.add_argument("--out", type=Path, default=Path("out/order"),
                        help="output directory (default out/order)")


def planned_order(task: ApcTask, config: OrderPlanConfig | None = None) -> list[dict]:
    """The task's targets in the order the robot picks them, as records."""
    targets = [
        (entry.bin, entry.item, task.items_in_bin(entry.bin),
         target_points(task.items_in_bin(entry.bin)))
        for entry in task.work_order
    ]
    return [planned.record() for planned in plan_order(targets, config)]


def order_command(args: argparse.Namespace) -> int:
    """Runs ``shelfpick order``; returns the exit code."""
    if (args.generate is None) == (args.task is None):
        raise ValueError("give either a TASK.json to plan or --generate N")
    if args.generate is not None:
        paths = write_generated_tasks(args.out, args.generate, args.seed)
        print(f"wrote {len(paths)} task file(s) to {args.out} (seed {args.seed})")
        return 0
    task = load_task(args.task)
    order = planned_order(task)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "plan.json").write_text(
        json.dumps({"task": str(args.task), "order": order}, indent=2) + "\n"
    )
    print(f"{args.task}: {len(task.work_order)} target(s), planned by expected points per s:")
    for k, target in enumerate(order, start=1):
        print(f"  {k:2d}. {target['bin']} {target['item']}: {target['points']} points, "
              f"chance {target['success']:.2f}, {target['time_s']:.0f} s")
    print(f"wrote {args.out / 'plan.json'} (running the picks is not built yet)")
    return 0


__all__ = ["add_order_arguments", "order_command", "planned_order"]
