"""How much the voxel grid's phase against the items moves a pick's map figures.

The label map's grid is the target bin's inner box as the shelf localizer estimates it, cut into
``voxel_size_m`` cubes. Where its voxel layers fall against an item's faces is a matter of tenths
of a millimetre of that estimate: a face lying on a layer boundary puts its returns half in the
voxel outside the item, and for a 3 cm thick tee shirt in 5 mm voxels that layer is a sixth of
the item. This script runs each scenario's pick with the localizer's target-bin box (so the grid)
moved along the shelf frame's axis by each offset; the map's points stay where the camera puts
them, so only the grid's phase changes. It tabulates the final segment's box IU, volume IU and
centroid error, the model fit's position error and the pick's success per offset, and the spread
of each over the offsets (one voxel's worth of offsets covers every phase).

Run:

    python bench/grid_phase.py SCENARIO [SCENARIO ...] [--offsets-mm 0 1 2 3 4] [--axis z]
        [--jobs 2] [--json FILE] [--markdown FILE] [--out DIR]
"""

import argparse
import contextlib
import dataclasses
import json
import math
import multiprocessing
import sys
from pathlib import Path
from unittest import mock

import numpy as np
from pydrake.math import RigidTransform
from tqdm import tqdm

from shelfpick.scenarios.pick_runner import PickOptions, run
from shelfpick.scenarios.schema import load_scenario
from shelfpick.systems import shelf_localizer

AXES = {"x": 0, "y": 1, "z": 2}


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scenarios", type=Path, nargs="+", help="scenario YAML files")
    parser.add_argument("--offsets-mm", type=float, nargs="+", default=[0.0, 1.0, 2.0, 3.0, 4.0],
                        help="grid offsets along --axis, in mm (default: 0 1 2 3 4)")
    parser.add_argument("--axis", choices=sorted(AXES), default="z",
                        help="the shelf frame's axis the grid moves along (default: z, up)")
    parser.add_argument("--jobs", type=int, default=2, help="picks at once (default: 2)")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument("--markdown", type=Path, default=None, help="write the tables here")
    parser.add_argument("--out", type=Path, default=Path("out/grid_phase"),
                        help="the picks' output folders go under here (default: out/grid_phase)")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    for path in args.scenarios:
        if not path.is_file():
            parser.error(f"no scenario file {path}")
    for offset in args.offsets_mm:
        if not math.isfinite(offset) or abs(offset) > 50.0:
            parser.error(f"--offsets-mm must be finite and within 50 mm, got {offset}")
    return args


@contextlib.contextmanager
def grid_moved(offset_Shelf_m: np.ndarray):
    """Within it, the shelf localizer's bin boxes are moved by ``offset_Shelf_m`` (shelf frame)."""
    original = shelf_localizer.bin_inner_box_W

    def moved(bin_name, X_WShelf):
        box = original(bin_name, X_WShelf)
        X_WBin = RigidTransform(box.X_ShelfBin)
        p_WBin = X_WBin.translation() + X_WShelf.rotation().multiply(offset_Shelf_m)
        return dataclasses.replace(box, X_ShelfBin=RigidTransform(X_WBin.rotation(), p_WBin))

    with mock.patch.object(shelf_localizer, "bin_inner_box_W", moved):
        yield


def run_one(job: tuple[str, float, int, str]) -> dict:
    """One pick with the grid moved; returns its row (a failure to run is a recorded row)."""
    scenario_file, offset_mm, axis, out_root = job
    offset = np.zeros(3)
    offset[axis] = offset_mm * 1e-3
    scenario = load_scenario(Path(scenario_file))
    row = {"scenario": scenario.name, "offset_mm": offset_mm}
    options = PickOptions(
        output_dir=Path(out_root) / scenario.name / f"offset_{offset_mm:+.2f}mm",
        use_meshcat=False, show_progress=False, scenario_file=scenario_file, fcn_threads=1,
    )
    try:
        with grid_moved(offset):
            result = run(scenario=scenario, options=options)
    except Exception as error:  # noqa: BLE001 - a failed pick is a row, the others go on
        return {**row, "error": f"{type(error).__name__}: {error}"}
    final = result.get("final") or {}
    fit = result.get("target_model_fit") or {}
    return {
        **row,
        "success": bool(result["success"]),
        "failure_reason": result.get("failure_reason") or "",
        "box_iou": final.get("box_iou"),
        "volume_iou": final.get("volume_iou"),
        "centroid_error_mm": _mm(final.get("centroid_error_m")),
        "model_fit_position_error_mm": _mm(fit.get("position_error_m")),
    }


def _mm(value):
    return None if value is None or not math.isfinite(value) else 1e3 * value


def spreads(rows: list[dict]) -> dict:
    """Per scenario, min and max of each figure over the offsets."""
    out = {}
    for name in dict.fromkeys(row["scenario"] for row in rows):
        mine = [row for row in rows if row["scenario"] == name and "error" not in row]
        figures = {}
        for key in ("box_iou", "volume_iou", "centroid_error_mm", "model_fit_position_error_mm"):
            values = [row[key] for row in mine if row.get(key) is not None]
            figures[key] = [min(values), max(values)] if values else None
        figures["successes"] = sum(row["success"] for row in mine)
        figures["picks"] = len(mine)
        out[name] = figures
    return out


def markdown(rows: list[dict], spread: dict, axis: str) -> str:
    def number(value, digits):
        return "-" if value is None else f"{value:.{digits}f}"

    lines = [
        f"| scene | grid offset along shelf {axis}, mm | box IU | volume IU | centroid error mm "
        "| model fit position error mm | pick |",
        "| --- | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for row in rows:
        if "error" in row:
            lines.append(
                f"| {row['scenario']} | {row['offset_mm']:+.2f} | | | | | {row['error']} |"
            )
            continue
        pick = "success" if row["success"] else row["failure_reason"]
        lines.append(
            f"| {row['scenario']} | {row['offset_mm']:+.2f} | {number(row['box_iou'], 3)} "
            f"| {number(row['volume_iou'], 3)} | {number(row['centroid_error_mm'], 1)} "
            f"| {number(row['model_fit_position_error_mm'], 1)} | {pick} |"
        )
    lines += ["", "| scene | box IU over the offsets | centroid error mm | picked |",
              "| --- | --- | --- | --- |"]
    for name, figures in spread.items():
        box, centroid = figures["box_iou"], figures["centroid_error_mm"]
        lines.append(
            f"| {name} | {'-' if box is None else f'{box[0]:.3f} to {box[1]:.3f}'} "
            f"| {'-' if centroid is None else f'{centroid[0]:.1f} to {centroid[1]:.1f}'} "
            f"| {figures['successes']}/{figures['picks']} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    args = parse_args(argv)
    jobs = [(str(path), offset, AXES[args.axis], str(args.out))
            for path in args.scenarios for offset in args.offsets_mm]
    rows = []
    # Spawned workers: each pick in a fresh process, as a sweep runs them.
    with multiprocessing.get_context("spawn").Pool(min(args.jobs, len(jobs))) as pool:
        for row in tqdm(pool.imap(run_one, jobs), total=len(jobs), disable=not sys.stderr.isatty(),
                        desc="picks"):
            rows.append(row)
            if not sys.stderr.isatty():
                print(f"{row['scenario']} {row['offset_mm']:+.2f} mm: "
                      f"{row.get('box_iou', row.get('error'))}", file=sys.stderr, flush=True)
    spread = spreads(rows)
    text = markdown(rows, spread, args.axis)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(
            {"axis": args.axis, "offsets_mm": args.offsets_mm, "rows": rows, "spread": spread},
            indent=2))
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text)
    return 0 if all("error" not in row for row in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
