"""The plant's time step and contact approximation: cost per simulated second, and whether items
at rest stay at rest.

For each ``STEP:APPROXIMATION`` setting, builds the scenario's station with that plant config,
holds the humanoid in its nominal posture, simulates ``--duration`` seconds and reports the CPU
seconds per simulated second and each item's displacement and rotation from its starting pose
(the scenario's given or dropped pose: an item that tips over or slides shows here) and from its
pose at the scenario's ``settle_time_s`` (where a pick starts: what it creeps after that). With
``--item-sleep`` each setting also runs with the scenario's ``item_sleep`` (resting items far from
the robot sleep, ``systems/item_sleep.py``), stepped in the pick runner's 50 ms chunks. Run:

    python bench/contact_settle.py SCENARIO [--settings 0.002:sap 0.005:sap 0.005:similar ...]
        [--duration S] [--item-sleep] [--json FILE]
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from shelfpick.scenarios.pick_runner import STEP_S
from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import load_scenario
from shelfpick.systems.item_sleep import ItemSleepConfig, ItemSleeper

DEFAULT_SETTINGS = ("0.002:sap", "0.005:sap", "0.005:lagged", "0.005:similar", "0.01:similar")


def parse_setting(text: str) -> tuple[float, str]:
    """``"0.005:similar"`` -> (0.005, "similar")."""
    step, sep, approximation = text.partition(":")
    try:
        time_step = float(step)
    except ValueError:
        time_step = float("nan")
    if not sep or not np.isfinite(time_step) or time_step <= 0 or not approximation:
        raise argparse.ArgumentTypeError(
            f"setting {text!r} must be STEP:APPROXIMATION, e.g. 0.005:similar"
        )
    return time_step, approximation


def settle(scenario_path: Path, time_step: float, approximation: str, duration_s: float,
           item_sleep: bool = False) -> dict:
    """Simulates the station at rest (resting items asleep with ``item_sleep``); returns the
    cost and each item's motion."""
    scenario = load_scenario(scenario_path)
    if not item_sleep:
        scenario.item_sleep = ItemSleepConfig(enabled=False)
    scenario.plant_config.time_step = time_step
    scenario.plant_config.discrete_contact_approximation = approximation
    station = make_station(scenario)
    context = station.diagram.CreateDefaultContext()
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    q = plant.GetPositions(plant_context)
    q_actuated = [
        q[plant.get_joint_actuator(index).joint().position_start()]
        for index in plant.GetJointActuatorIndices(station.humanoid)
    ]
    station.diagram.GetInputPort("humanoid_desired_state").FixValue(
        context, np.concatenate([q_actuated, np.zeros(len(q_actuated))])
    )
    station.diagram.GetInputPort("humanoid_actuation").FixValue(context, np.zeros(len(q_actuated)))
    start = _item_poses(station, plant_context)
    simulator = Simulator(station.diagram, context)
    simulator.Initialize()
    sleeper = ItemSleeper(station, scenario.item_sleep)
    settled = None
    tick = time.process_time()
    while context.get_time() < duration_s - 1e-9:
        simulator.AdvanceTo(min(context.get_time() + STEP_S, duration_s))
        sleeper.update(context)
        if settled is None and context.get_time() >= scenario.settle_time_s - 1e-9:
            settled = _item_poses(station, plant_context)
    cpu_s = time.process_time() - tick
    end = _item_poses(station, plant_context)
    items = {}
    for name, X_start in start.items():
        moved_mm, rotated_deg = _motion(X_start, end[name])
        creep_mm, creep_deg = _motion(settled[name], end[name]) if settled else (np.nan, np.nan)
        items[station.item_names[name]] = {
            "moved_mm": moved_mm,
            "rotated_deg": rotated_deg,
            "moved_after_settle_mm": creep_mm,
            "rotated_after_settle_deg": creep_deg,
        }
    return {
        "time_step_s": time_step,
        "approximation": approximation,
        "item_sleep": sleeper.record(),
        "cpu_s_per_sim_s": cpu_s / duration_s,
        "max_rotated_deg": max((item["rotated_deg"] for item in items.values()), default=0.0),
        "max_moved_mm": max((item["moved_mm"] for item in items.values()), default=0.0),
        "max_moved_after_settle_mm": max(
            (item["moved_after_settle_mm"] for item in items.values()), default=0.0),
        "max_rotated_after_settle_deg": max(
            (item["rotated_after_settle_deg"] for item in items.values()), default=0.0),
        "items": items,
    }


def _item_poses(station, plant_context) -> dict:
    return {name: station.plant.EvalBodyPoseInWorld(plant_context, station.item_body(name))
            for name in station.item_names}


def _motion(X_from, X_to) -> tuple[float, float]:
    """(mm, degrees) between two poses."""
    R = (X_from.rotation().inverse() @ X_to.rotation()).matrix()
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    return 1000.0 * float(np.linalg.norm(X_to.translation() - X_from.translation())), float(angle)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("--settings", nargs="+", type=parse_setting,
                        default=[parse_setting(text) for text in DEFAULT_SETTINGS])
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds")
    parser.add_argument("--item-sleep", action="store_true",
                        help="also run each setting with resting items asleep")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if not args.scenario.is_file():
        parser.error(f"scenario file {str(args.scenario)!r} does not exist")
    if not (np.isfinite(args.duration) and args.duration > 0):
        parser.error(f"--duration must be > 0, got {args.duration}")
    sleeps = (False, True) if args.item_sleep else (False,)
    rows = [settle(args.scenario, *setting, args.duration, sleep)
            for setting in args.settings for sleep in sleeps]
    print(f"{args.scenario}: items at rest for {args.duration:g} s, the humanoid held still")
    print("| time step | approximation | items asleep (item-s) | CPU s per sim s "
          "| max item rotation | max item motion | after the settle time: rotation | motion |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|")
    for row in rows:
        asleep = row["item_sleep"]["asleep_item_s"] if row["item_sleep"]["enabled"] else "off"
        print(f"| {1000 * row['time_step_s']:g} ms | {row['approximation']} | {asleep} | "
              f"{row['cpu_s_per_sim_s']:.2f} | {row['max_rotated_deg']:.1f} deg | "
              f"{row['max_moved_mm']:.1f} mm | {row['max_rotated_after_settle_deg']:.1f} deg | "
              f"{row['max_moved_after_settle_mm']:.1f} mm |")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"scenario": str(args.scenario), "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
