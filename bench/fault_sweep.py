"""Fault sweep: the paper scenarios picked end to end under each sensor fault, vs. the clean run.

Usage:
    python bench/fault_sweep.py [--scenarios NAME_OR_YAML ...] [--faults NAME ...] [--jobs 2]
        [--out out/fault_sweep] [--segmenter fcn] [--reuse] [--meshcat] [--list]

Each (scenario, fault) runs ``shelfpick.scenarios.pick_runner.run`` (about 2-4 minutes of
wall time each on 2 cores) with the scenario's own seed and the fault's settings in its
``faults:`` (see ``shelfpick.perception.sensor_noise.SensorFaultsConfig``); the clean run of
each scenario always runs too, as the reference. Prints a table (pick success, failure reason,
final box IU, centroid error, and both against the clean run) and writes
``<out>/fault_sweep.json`` and ``<out>/fault_sweep.md``; each run's own outputs are under
``<out>/<scenario>/<fault>/``. ``--reuse`` keeps runs whose ``result.json`` already exists with
the same faults, so an interrupted sweep resumes.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import multiprocessing
import sys
import time
from pathlib import Path

from shelfpick.perception.sensor_noise import SensorFaultsConfig
from shelfpick.scenarios.pick_runner import PickOptions, run
from shelfpick.scenarios.schema import load_scenario, validate_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER_SCENARIOS = ("paper_tee_shirt", "paper_dumbbell", "paper_pencil_cup")
CLEAN = "clean"

# Fault name -> (SensorFaultsConfig overrides, what it models).
FAULTS: dict[str, tuple[dict, str]] = {
    CLEAN: ({}, "no fault"),
    "dropped_frames_30": ({"dropped_frame_probability": 0.3}, "30 % of frames dropped"),
    "desync_4_frames": (
        {"extra_rgb_depth_lag_frames": 3},
        "depth 4 frames (133 ms) older than color instead of 1",
    ),
    "depth_noise_kinect": (
        {"depth_noise_k_per_m": 0.0016},
        "sigma = 0.0016 z^2 (Kinect: 1.6 mm at 1 m)",
    ),
    "depth_noise_4x_kinect": ({"depth_noise_k_per_m": 0.0064}, "sigma = 0.0064 z^2"),
    "missing_depth_transparent_50": (
        {"missing_depth_fraction": 0.5},
        "half the pixels of transparent/mesh items return no depth",
    ),
    "missing_depth_transparent_dark_all": (
        {"missing_depth_fraction": 1.0, "missing_depth_on_dark_items": True},
        "no depth at all on transparent, mesh and dark items",
    ),
    "calibration_5mm_1deg": (
        {"calibration_translation_m": [0.005, 0.0, 0.0], "calibration_rpy_deg": [0.0, 1.0, 0.0]},
        "X_WC off by 5 mm along the camera x and 1 deg in pitch",
    ),
    "acceptance_combined": (
        {
            "dropped_frame_probability": 0.3,
            "depth_noise_k_per_m": 0.0016,
            "missing_depth_fraction": 0.5,
        },
        "the issue's three at once: 30 % dropped, Kinect noise, half the transparent depth gone",
    ),
}


def scenario_path(name: str) -> Path:
    """A scenario name of ``scenarios/`` (``paper_dumbbell``) or a YAML path."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml"):
        return path
    return ROOT / "scenarios" / f"{name}.yaml"


def run_one(scenario_file: str, fault: str, out: str, segmenter: str, meshcat: bool) -> dict:
    """Runs one pick (in a worker process) and returns its summary row."""
    scenario = load_scenario(scenario_file)
    scenario.faults = SensorFaultsConfig(**FAULTS[fault][0])
    validate_scenario(scenario)
    start = time.perf_counter()
    options = PickOptions(
        output_dir=Path(out),
        use_meshcat=meshcat,
        segmenter=segmenter,
        scenario_file=scenario_file,
        show_progress=False,
    )
    result = run(scenario=scenario, options=options)
    return summarize(scenario.name, fault, result, time.perf_counter() - start)


def summarize(scenario: str, fault: str, result: dict, wall_s: float | None = None) -> dict:
    final = result.get("final") or {}
    fusion = result.get("fusion") or {}
    frames = result.get("sensor_frames") or {}
    return {
        "scenario": scenario,
        "fault": fault,
        "success": bool(result.get("success")),
        "failure_reason": result.get("failure_reason", ""),
        "failure_detail": result.get("failure_detail", ""),
        "box_iou": final.get("box_iou"),
        "volume_iou": final.get("volume_iou"),
        "centroid_error_m": final.get("centroid_error_m"),
        "frames_fused": fusion.get("frames_fused"),
        "frames_dropped": frames.get("frames_dropped"),
        "wall_s": wall_s if wall_s is not None else result.get("timings", {}).get("total_wall_s"),
    }


def reusable(out: Path, fault: str) -> dict | None:
    """The stored result of ``out`` when it ran with ``fault``'s settings, else None."""
    path = out / "result.json"
    if not path.is_file():
        return None
    result = json.loads(path.read_text())
    config = SensorFaultsConfig(**FAULTS[fault][0])
    expected = dataclasses.asdict(config) if config.any_active() else None
    return result if result.get("faults") == expected else None


def with_clean_deltas(rows: list[dict]) -> list[dict]:
    clean = {row["scenario"]: row for row in rows if row["fault"] == CLEAN}
    for row in rows:
        reference = clean.get(row["scenario"])
        for key in ("box_iou", "centroid_error_m"):
            ours = row[key]
            theirs = None if reference is None else reference[key]
            row[f"{key}_vs_clean"] = (
                None if ours is None or theirs is None else ours - theirs
            )
    return rows


def _fmt(value, scale: float = 1.0, digits: int = 3, signed: bool = False) -> str:
    if value is None:
        return "n/a"
    return f"{value * scale:+.{digits}f}" if signed else f"{value * scale:.{digits}f}"


def markdown_table(rows: list[dict]) -> str:
    header = (
        "| scenario | fault | pick | box IU | vs clean | centroid error [mm] | vs clean [mm] "
        "| frames fused | frames dropped |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for row in rows:
        pick = "success" if row["success"] else f"FAILED ({row['failure_reason']})"
        lines.append(
            f"| {row['scenario']} | {row['fault']} | {pick} | {_fmt(row['box_iou'])} | "
            f"{_fmt(row['box_iou_vs_clean'], signed=True)} | "
            f"{_fmt(row['centroid_error_m'], 1000, 1)} | "
            f"{_fmt(row['centroid_error_m_vs_clean'], 1000, 1, signed=True)} | "
            f"{row['frames_fused'] if row['frames_fused'] is not None else 'n/a'} | "
            f"{row['frames_dropped'] if row['frames_dropped'] is not None else '-'} |"
        )
    return header + "\n".join(lines) + "\n"


def run_jobs(jobs: list[tuple], num_jobs: int) -> list[dict]:
    """Runs the picks in ``num_jobs`` worker processes; a run that cannot start is a row too."""
    rows = []
    start = time.perf_counter()
    # spawn: every run gets a fresh interpreter (no forked Drake/torch threads).
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(num_jobs, mp_context=context) as pool:
        futures = {pool.submit(run_one, *job): job for job in jobs}
        for future in concurrent.futures.as_completed(futures):
            scenario_file, fault, out, *_ = futures[future]
            try:
                row = future.result()
            except Exception as error:  # a run that could not even start: a row all the same
                row = summarize(Path(scenario_file).stem, fault, {
                    "failure_reason": "crashed",
                    "failure_detail": f"{type(error).__name__}: {error}",
                })
            rows.append(row)
            status = "success" if row["success"] else f"FAILED ({row['failure_reason']})"
            print(f"done {row['scenario']} / {fault}: {status}, box IU {_fmt(row['box_iou'])}, "
                  f"centroid error {_fmt(row['centroid_error_m'], 1000, 1)} mm "
                  f"[{time.perf_counter() - start:.0f} s]", flush=True)

    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=list(PAPER_SCENARIOS))
    parser.add_argument(
        "--faults", nargs="+", default=[name for name in FAULTS if name != CLEAN],
        help=f"fault names (the clean run is always added): {', '.join(FAULTS)}",
    )
    parser.add_argument("--jobs", type=int, default=2, help="runs in parallel (processes)")
    parser.add_argument("--out", type=Path, default=Path("out/fault_sweep"))
    parser.add_argument("--segmenter", choices=("fcn", "oracle"), default="fcn")
    parser.add_argument("--reuse", action="store_true", help="keep finished runs")
    parser.add_argument("--meshcat", action="store_true", help="record meshcat.html per run")
    parser.add_argument("--list", action="store_true", help="list the faults and exit")
    args = parser.parse_args(argv)
    if args.list:
        for name, (overrides, what) in FAULTS.items():
            print(f"{name:36s} {what}  {overrides}")
        return 0
    unknown = [name for name in args.faults if name not in FAULTS]
    if unknown:
        parser.error(f"unknown fault(s) {unknown}; known: {', '.join(FAULTS)}")
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    paths = {}
    for name in args.scenarios:
        path = scenario_path(name)
        if not path.is_file():
            parser.error(f"scenario {name!r}: no file {str(path)!r}")
        paths[path.stem] = path
    faults = [CLEAN, *[name for name in args.faults if name != CLEAN]]

    rows: list[dict] = []
    jobs = []
    for stem, path in paths.items():
        for fault in faults:
            out = args.out / stem / fault
            stored = reusable(out, fault) if args.reuse else None
            if stored is not None:
                rows.append(summarize(stored["scenario"], fault, stored))
                print(f"reused {stem} / {fault}", flush=True)
            else:
                jobs.append((str(path), fault, str(out), args.segmenter, args.meshcat))
    print(f"{len(jobs)} run(s) to do with {args.jobs} job(s)", flush=True)
    rows.extend(run_jobs(jobs, args.jobs))

    order = {fault: index for index, fault in enumerate(FAULTS)}
    scenario_order = {stem: index for index, stem in enumerate(paths)}
    rows.sort(key=lambda row: (scenario_order.get(row["scenario"], 99), order[row["fault"]]))
    rows = with_clean_deltas(rows)
    table = markdown_table(rows)
    print()
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fault_sweep.json").write_text(json.dumps({
        "command": " ".join(["python", *sys.argv]),
        "segmenter": args.segmenter,
        "faults": {name: {"settings": FAULTS[name][0], "models": FAULTS[name][1]}
                   for name in faults},
        "rows": rows,
    }, indent=2))
    (args.out / "fault_sweep.md").write_text(
        "Fault sweep (`bench/fault_sweep.py`): final box IU and centroid error of the map the "
        "reach was planned on, pick success from the plant.\n\n"
        + table
        + "\nFaults:\n\n"
        + "".join(f"- `{name}`: {FAULTS[name][1]}\n" for name in faults)
    )
    print(f"wrote {args.out / 'fault_sweep.json'} and {args.out / 'fault_sweep.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
