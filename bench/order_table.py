"""The README's table of work-order runs, from their ``score.json`` files.

Usage::

    python bench/order_table.py docs/results/apc_order/task_00*/score.json [--json OUT]

Prints one row per run (targets picked of those tried, points, penalties, sim time, the
picks' wall time from their result.json files, whether the output file matched the plant), the
mean score, and the failure reasons counted over every target's last try.
"""

import argparse
import collections
import json
import sys
from pathlib import Path


def wall_time_s(path: Path, score: dict) -> float | None:
    """The wall time of the run's picks, from their ``result.json`` beside ``score.json`` (None
    when one is missing)."""
    total = 0.0
    for entry in score["tries"]:
        if not entry["folder"]:
            continue
        result = path.parent / entry["folder"] / "result.json"
        if not result.is_file():
            return None
        total += json.loads(result.read_text())["timings"]["total_wall_s"]
    return total


def run_row(path: Path, score: dict) -> dict:
    """One run's figures."""
    targets = score["targets"]
    picked = sum(1 for t in targets if t["points"] > 0)
    tries = score["tries"]
    tried = len({(t["bin"], t["item"]) for t in tries if t["folder"]})
    return {
        "run": path.parent.name,
        "targets": len(targets),
        "tried": tried,
        "picked": picked,
        "picks_made": sum(1 for t in tries if t["folder"]),
        "retries": sum(1 for t in tries if t["retry_of"] is not None and t["folder"]),
        "target_points": sum(t["points"] for t in targets),
        "penalty_points": sum(p["points"] for p in score["penalties"]),
        "wrong_item_penalties": score["wrong_item_penalties"],
        "total": score["total"],
        "sim_time_s": score["sim_time_s"],
        "within_limit": score["sim_time_s"] <= score["time_limit_s"],
        "wall_s": wall_time_s(path, score),
        "output_matches_plant": score["output_matches_plant"],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scores", nargs="+", type=Path, help="score.json files")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    rows, reasons = [], collections.Counter()
    for path in args.scores:
        score = json.loads(path.read_text())
        rows.append(run_row(path, score))
        reasons.update(t["failure_reason"] or "picked" for t in score["targets"])
    print("| run | picked / targets (tried) | picks made (retries) | target points | penalties "
          "| total | sim time (s) | wall time (s) | output file = plant |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for row in rows:
        wall = "n/a" if row["wall_s"] is None else f"{row['wall_s']:.0f}"
        print(f"| {row['run']} | {row['picked']} / {row['targets']} ({row['tried']}) | "
              f"{row['picks_made']} ({row['retries']}) | {row['target_points']} | "
              f"{row['penalty_points']} | **{row['total']}** | {row['sim_time_s']:.0f} | {wall} | "
              f"{'yes' if row['output_matches_plant'] else 'no'} |")
    mean = sum(row["total"] for row in rows) / len(rows)
    print(f"\nmean score {mean:.1f} over {len(rows)} run(s); wrong-item penalties "
          f"{sum(row['wrong_item_penalties'] for row in rows)}; every run within its limit: "
          f"{all(row['within_limit'] for row in rows)}")
    print("targets by outcome: " + ", ".join(f"{k} {v}" for k, v in reasons.most_common()))
    if args.json is not None:
        args.json.write_text(json.dumps({"runs": rows, "mean_score": mean,
                                         "outcomes": dict(reasons)}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
