"""The command-line arguments every scenario command shares, and the scenario they name."""

from __future__ import annotations

import argparse
from pathlib import Path

from shelfpick.scenarios.schema import Scenario, default_scenario_path, load_scenario


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds SCENARIO (optional), ``--out`` and ``--no-meshcat``."""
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
    """Loads the scenario named by :func:`add_scenario_arguments`' arguments.

    Returns:
        ``(scenario_path, scenario, output_dir)``: the packaged default scenario when none was
        given, and ``--out`` or else the scenario's ``output_dir``.
    """
    scenario_path = Path(args.scenario) if args.scenario else default_scenario_path()
    scenario = load_scenario(scenario_path)
    output_dir = Path(args.out) if args.out is not None else Path(scenario.output_dir)
    return scenario_path, scenario, output_dir
