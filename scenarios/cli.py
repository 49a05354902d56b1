"""The ``shelfpick`` command line: one subcommand per registered entry.

Each subcommand lives in its own module as two functions, ``add_arguments(parser)`` and
``handler(args) -> int`` (the exit code). The table ``SUBCOMMANDS`` below names them; a module is
imported only when its subcommand is the one being run, so ``shelfpick --help`` stays fast and one
subcommand's heavy imports (torch, Drake) never slow down another.

Errors a user can fix (a bad scenario, a missing file) are raised as ``ScenarioError`` (or another
``ValueError``/``FileNotFoundError`` from a handler) and printed as one line,
``shelfpick: error: <message>``, with exit code 2 and no traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import sys
from collections.abc import Sequence


@dataclasses.dataclass(frozen=True)
class Subcommand:
    """One ``shelfpick`` subcommand, resolved lazily.

    Attributes:
        name: The subcommand's name on the command line.
        help: One line shown by ``shelfpick --help``.
        module: The module that implements it.
        add_arguments: The name of ``add_arguments(parser: argparse.ArgumentParser) -> None`` there.
        handler: The name of ``handler(args: argparse.Namespace) -> int`` there.
    """

    name: str
    help: str
    module: str
    add_arguments: str
    handler: str

    def resolve(self, attribute: str):
        return getattr(importlib.import_module(self.module), attribute)


SUBCOMMANDS: list[Subcommand] = [
    Subcommand(
        name="run",
        help="run a scenario end to end: localize the shelf, look around the bin, fuse the map, "
        "reach, grasp and place; saves result.json, map.npz, views.csv, views.png, "
        "iou_vs_time.png, meshcat.html",
        module="shelfpick.scenarios.pick_runner",
        add_arguments="add_pick_arguments",
        handler="pick_command",
    ),
    Subcommand(
        name="look",
        help="build a scenario's world only: settle the bin, look at it with the head camera, "
        "save meshcat.html, views.png, result.json",
        module="shelfpick.scenarios.look_runner",
        add_arguments="add_look_arguments",
        handler="run_command",
    ),
    Subcommand(
        name="dataset",
        help="render a segmentation dataset (RGB, depth, labels, X_WC) from the simulator",
        module="shelfpick.scenarios.segmentation_cli",
        add_arguments="add_dataset_arguments",
        handler="run_dataset",
    ),
    Subcommand(
        name="train",
        help="train an FCN (fcn32s or fcn8s) on a rendered dataset",
        module="shelfpick.scenarios.segmentation_cli",
        add_arguments="add_train_arguments",
        handler="run_train",
    ),
    Subcommand(
        name="eval",
        help="evaluate a checkpoint on a dataset: pixel accuracy and mean IU with bootstrap "
        "intervals over scenes, per-class IU with its pixels and scenes",
        module="shelfpick.scenarios.segmentation_cli",
        add_arguments="add_eval_arguments",
        handler="run_eval",
    ),
    Subcommand(
        name="perceive",
        help="run shelf localization, segmentation and map fusion from an LCM log (a real "
        "camera's, or one `run --record-lcm` wrote); saves map.npz, result.json, meshcat.html",
        module="shelfpick.scenarios.perceive_runner",
        add_arguments="add_perceive_arguments",
        handler="perceive_command",
    ),
    Subcommand(
        name="scenes",
        help="write N random pick scenarios (random bin, target, clutter, drops, displaced shelf)",
        module="shelfpick.scenarios.scene_generator",
        add_arguments="add_scenes_arguments",
        handler="scenes_command",
    ),
    Subcommand(
        name="sweep",
        help="pick many scenarios in parallel (local processes or Ray) and measure the system: "
        "success rate with its interval, failure reasons, IU and centroid error; saves "
        "sweep.json, sweep.csv, sweep.md and plots",
        module="shelfpick.scenarios.sweep",
        add_arguments="add_sweep_arguments",
        handler="sweep_command",
    ),
    Subcommand(
        name="order",
        help="APC 2016 pick tasks: --generate N random task files, or pick TASK.json's work "
        "order in one simulation and score it (score.json, apc_output.json)",
        module="shelfpick.scenarios.order_cli",
        add_arguments="add_order_arguments",
        handler="order_command",
    ),
    # Append one Subcommand entry per further command, pointing at the module that implements it.
]


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """Returns the argument parser; only the ``selected`` subcommand gets its arguments added."""
    parser = argparse.ArgumentParser(
        prog="shelfpick",
        description="Simulated humanoid shelf-bin picking with FCN segmentation and a label "
        "occupancy voxel map (Drake).",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for subcommand in SUBCOMMANDS:
        subparser = subparsers.add_parser(
            subcommand.name, help=subcommand.help, description=subcommand.help
        )
        if subcommand.name == selected:
            subcommand.resolve(subcommand.add_arguments)(subparser)
        subparser.set_defaults(subcommand=subcommand)
    return parser


def _selected_subcommand(argv: Sequence[str]) -> str | None:
    names = {subcommand.name for subcommand in SUBCOMMANDS}
    for token in argv:
        if token in names:
            return token
        if not token.startswith("-"):
            return None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the ``shelfpick`` command line and returns its exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_selected_subcommand(argv))
    args = parser.parse_args(argv)
    handler = args.subcommand.resolve(args.subcommand.handler)
    try:
        return int(handler(args) or 0)
    except (ValueError, FileNotFoundError) as error:
        # ScenarioError is a ValueError: the user's input is wrong, so no traceback.
        # One line even when a library's message (torch.load's) spans several.
        message = " ".join(str(error).split()) or type(error).__name__
        print(f"shelfpick: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("shelfpick: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
