"""Where a pick's wall time goes: one ``shelfpick run`` with its time split by stage.

The systems mark their work with :func:`shelfpick.stage_timer.stage`; this script runs one pick
(``shelfpick.scenarios.pick_runner.run``, Meshcat off as in a sweep unless ``--meshcat``) while
recording those marks, and prints

* the wall time by stage (exclusive: a stage evaluated inside another is not counted twice):
  rendering (the head camera's frames the sensor model samples), FCN, shelf localization, map
  fusion, the target segment, IK and planning, the controller's per-step work, the map
  visualizer, measurement (ground truth and the single-view baseline, with its renders), output
  writing, building the diagram, and what no stage holds: the physics step and Drake's own event
  dispatch and C++ systems (MeshcatVisualizer's publishing too, with ``--meshcat``);
* the simulated time by controller phase (from ``result.json``'s ``mode_start_times_s``);
* sim time / wall time of the simulation, the process's CPU time and its peak RSS.

``--cpus N`` pins the process to the first N cores and gives the FCN N threads (``--cpus 1``: the
"one core" figure). Run:

    python bench/pick_profile.py SCENARIO [--json FILE] [--out DIR] [--cpus N] [--meshcat]
        [--segmenter fcn|oracle] [--max-sim-time S]
"""

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

from shelfpick import stage_timer
from shelfpick.scenarios.pick_runner import PickOptions, run
from shelfpick.scenarios.schema import load_scenario
from shelfpick.systems.perception_diagram import SEGMENTERS

# Table order; a stage recorded under another name is listed after these.
STAGES = (
    ("rendering", "rendering (sensor frames)"),
    ("fcn", "FCN"),
    ("localization", "shelf localization"),
    ("fusion", "map fusion"),
    ("target_segment", "target segment"),
    ("model_fit", "model fit"),
    ("ik_planning", "IK and planning"),
    ("controller", "controller (per step)"),
    ("visualization", "map visualizer"),
    ("measurement", "measurement (truth, baseline)"),
    ("item_sleep", "item sleep (bookkeeping)"),
)
OTHER = "physics step, Drake internals"


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scenario", type=Path, help="a scenario YAML file")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    parser.add_argument("--out", type=Path, default=None,
                        help="the pick's output folder (default: out/profile/<scenario name>)")
    parser.add_argument("--cpus", type=int, default=None,
                        help="pin to the first N cores and give the FCN N threads")
    parser.add_argument("--meshcat", action="store_true",
                        help="run with Meshcat (a sweep has none)")
    parser.add_argument("--segmenter", choices=SEGMENTERS, default="fcn")
    parser.add_argument("--max-sim-time", type=float, default=120.0)
    args = parser.parse_args(argv)
    available = sorted(os.sched_getaffinity(0))
    if args.cpus is not None and not 1 <= args.cpus <= len(available):
        parser.error(f"--cpus must be in [1, {len(available)}], got {args.cpus}")
    if not args.scenario.is_file():
        parser.error(f"scenario file {str(args.scenario)!r} does not exist")
    return args


def profile(args: argparse.Namespace) -> dict:
    """Runs the pick and returns the figures (see the module docstring)."""
    threads = 2
    if args.cpus is not None:
        os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[: args.cpus])
        threads = args.cpus
    scenario = load_scenario(args.scenario)
    out = args.out if args.out is not None else Path("out/profile") / scenario.name
    options = PickOptions(
        output_dir=out, use_meshcat=args.meshcat, segmenter=args.segmenter,
        max_sim_time_s=args.max_sim_time, show_progress=sys.stderr.isatty(),
        scenario_file=str(args.scenario), fcn_threads=threads,
    )
    cpu_start = time.process_time()
    with stage_timer.recording() as times:
        result = run(scenario=scenario, options=options)
    cpu_s = time.process_time() - cpu_start
    return summarize(result, times, cpu_s, threads, args)


def summarize(result: dict, times: stage_timer.StageTimes, cpu_s: float, threads: int,
              args: argparse.Namespace) -> dict:
    """The figures of one profiled pick."""
    timings = result["timings"]
    stages = {
        name: {"wall_s": seconds, "calls": times.calls.get(name, 0)}
        for name, seconds in times.seconds.items() if name != "output_writing"
    }
    simulate_s = timings["simulate_s"] + timings.get("initialize_s", 0.0)
    stages[OTHER] = {
        "wall_s": simulate_s - sum(stage["wall_s"] for stage in stages.values()), "calls": None
    }
    stages["building the diagram"] = {"wall_s": timings["build_s"], "calls": 1}
    stages["output writing"] = {"wall_s": timings.get("write_outputs_s", 0.0), "calls": 1}
    sim_time_s = timings["sim_time_s"]
    final = result.get("final") or {}
    return {
        "scenario": str(args.scenario),
        "cpus": args.cpus if args.cpus is not None else len(os.sched_getaffinity(0)),
        "fcn_threads": threads,
        "meshcat": args.meshcat,
        "segmenter": args.segmenter,
        "stages": stages,
        "total_wall_s": timings["total_wall_s"],
        "simulate_wall_s": simulate_s,
        "sim_time_s": sim_time_s,
        "sim_over_wall": sim_time_s / simulate_s if simulate_s > 0 else None,
        "process_cpu_s": cpu_s,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "sim_phases_s": sim_phases(result.get("mode_start_times_s", {}), sim_time_s),
        "success": result["success"],
        "failure_reason": result.get("failure_reason", ""),
        "centroid_error_m": final.get("centroid_error_m"),
        "box_iou": final.get("box_iou"),
        "frames_rendered": times.calls.get("rendering", 0),
        "fcn_calls": times.calls.get("fcn", 0),
    }


def sim_phases(mode_start_times_s: dict, end_s: float) -> dict:
    """Simulated seconds per controller mode, from when each mode began."""
    ordered = sorted(mode_start_times_s.items(), key=lambda item: item[1])
    phases = {}
    for k, (mode, start_s) in enumerate(ordered):
        stop_s = ordered[k + 1][1] if k + 1 < len(ordered) else end_s
        phases[mode] = stop_s - start_s
    return phases


def table(figures: dict) -> str:
    """The figures as the text tables the script prints."""
    total = figures["total_wall_s"]
    stages = dict(figures["stages"])
    order = [name for name, _ in STAGES if name in stages]
    order += [name for name in stages if name not in order]
    labels = dict(STAGES)
    lines = [
        f"{figures['scenario']}: {'success' if figures['success'] else figures['failure_reason']}"
        f", {figures['cpus']} cpu(s), FCN threads {figures['fcn_threads']}, meshcat "
        f"{'on' if figures['meshcat'] else 'off'}",
        "",
        f"| {'stage':34} | wall s | share | calls | ms/call |",
        f"|{'-' * 36}|-------:|------:|------:|--------:|",
    ]
    for name in order:
        stage = stages[name]
        calls = stage["calls"]
        per_call = f"{1000 * stage['wall_s'] / calls:7.1f}" if calls else "       "
        lines.append(
            f"| {labels.get(name, name):34} | {stage['wall_s']:6.1f} | "
            f"{100 * stage['wall_s'] / total:4.0f}% | {calls if calls is not None else '':>5} | "
            f"{per_call} |"
        )
    lines.append(f"| {'total':34} | {total:6.1f} |  100% |       |         |")
    lines += ["", "| controller phase | sim s |", "|---|---:|"]
    lines += [f"| {mode} | {seconds:.2f} |" for mode, seconds in figures["sim_phases_s"].items()]
    ratio = figures["sim_over_wall"]
    lines += [
        "",
        f"sim {figures['sim_time_s']:.2f} s in {figures['simulate_wall_s']:.1f} s of simulation "
        f"wall time: sim/wall {ratio:.2f}; process CPU {figures['process_cpu_s']:.1f} s; peak RSS "
        f"{figures['peak_rss_mb']:.0f} MB; frames rendered {figures['frames_rendered']}, FCN runs "
        f"{figures['fcn_calls']}",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    args = parse_args(argv)
    figures = profile(args)
    print(table(figures))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
