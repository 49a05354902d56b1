"""The plant's time step and contact approximation: cost per simulated second, and whether items
at rest stay at rest.

For each ``STEP:APPROXIMATION`` setting, builds the scenario's station with that plant config,
holds the humanoid in its nominal posture, simulates ``--duration`` seconds and reports the CPU
seconds per simulated second and each item's displacement and rotation from its starting pose
(the scenario's given or dropped pose: an item that tips over or slides shows here). Run:

    python bench/contact_settle.py SCENARIO [--settings 0.002:sap 0.005:sap 0.005:similar ...]
        [--duration S] [--json FILE]
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import load_scenario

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


def settle(scenario_path: Path, time_step: float, approximation: str, duration_s: float) -> dict:
    """Simulates the station at rest; returns the cost and each item's motion."""
    scenario = load_scenario(scenario_path)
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
    start = {
        name: plant.EvalBodyPoseInWorld(plant_context, station.item_body(name))
        for name in station.item_names
    }
    simulator = Simulator(station.diagram, context)
    simulator.Initialize()
    tick = time.process_time()
    simulator.AdvanceTo(duration_s)
    cpu_s = time.process_time() - tick
    items = {}
    for name, X_start in start.items():
        X_end = plant.EvalBodyPoseInWorld(plant_context, station.item_body(name))
        R = (X_start.rotation().inverse() @ X_end.rotation()).matrix()
        angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
        items[station.item_names[name]] = {
            "moved_mm": 1000.0 * float(np.linalg.norm(X_end.translation() - X_start.translation())),
            "rotated_deg": float(angle),
        }
    return {
        "time_step_s": time_step,
        "approximation": approximation,
        "cpu_s_per_sim_s": cpu_s / duration_s,
        "max_rotated_deg": max((item["rotated_deg"] for item in items.values()), default=0.0),
        "max_moved_mm": max((item["moved_mm"] for item in items.values()), default=0.0),
        "items": items,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("--settings", nargs="+", type=parse_setting,
                        default=[parse_setting(text) for text in DEFAULT_SETTINGS])
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if not args.scenario.is_file():
        parser.error(f"scenario file {str(args.scenario)!r} does not exist")
    if not (np.isfinite(args.duration) and args.duration > 0):
        parser.error(f"--duration must be > 0, got {args.duration}")
    rows = [settle(args.scenario, *setting, args.duration) for setting in args.settings]
    print(f"{args.scenario}: items at rest for {args.duration:g} s, the humanoid held still")
    print("| time step | approximation | CPU s per sim s | max item rotation | max item motion |")
    print("|---:|---|---:|---:|---:|")
    for row in rows:
        print(f"| {1000 * row['time_step_s']:g} ms | {row['approximation']} | "
              f"{row['cpu_s_per_sim_s']:.2f} | {row['max_rotated_deg']:.1f} deg | "
              f"{row['max_moved_mm']:.1f} mm |")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"scenario": str(args.scenario), "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
