"""Fixed against active look-around: two sweeps of the same scenes, side by side.

Reads the ``result.json`` of every scene in two sweep folders (``shelfpick sweep ... --out DIR``,
one run with ``--look-around fixed``, one with ``--look-around active``) and prints, per mode and
per scene, the views fused, the look-around's sim time (LOOK_AROUND to PLAN_REACH, a declutter
move included), the final segment's box IU and centroid error, whether the target was found
(any target voxel when the reach was planned) and whether the pick succeeded. Only scenes in both
folders are compared. Run:

    python bench/look_around_compare.py FIXED_DIR ACTIVE_DIR [--json FILE] [--markdown FILE]
"""

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

NOT_FOUND = "target_not_found"


def scene_row(result: dict) -> dict:
    """One scene's figures from its ``result.json``."""
    look = result.get("look_around") or {}
    times = result.get("mode_start_times_s") or {}
    time_s = look.get("time_s")
    if time_s is None and "LOOK_AROUND" in times:
        # A result from before the look_around record: the fixed look-around ends at the plan.
        after = [t for mode, t in times.items() if t > times["LOOK_AROUND"]]
        time_s = min(after) - times["LOOK_AROUND"] if after else None
    final = result.get("final") or {}
    moves = look.get("declutter_moves") or []
    return {
        "mode": look.get("mode", "fixed"),
        "views": look.get("views", len(result.get("views") or [])),
        "look_around_s": time_s,
        "box_iou": final.get("box_iou"),
        "centroid_error_m": final.get("centroid_error_m"),
        "target_found": result.get("failure_reason") != NOT_FOUND,
        "success": bool(result.get("success")),
        "failure_reason": result.get("failure_reason", ""),
        "stop_reason": look.get("stop_reason"),
        "declutter_moves": sum(move.get("outcome") == "moved" for move in moves),
    }


def read_sweep(folder: Path) -> dict[str, dict]:
    """Scene name -> :func:`scene_row`, for every ``scenes/*/result.json`` under ``folder``."""
    scenes = folder / "scenes"
    if not scenes.is_dir():
        raise ValueError(f"{str(folder)!r} holds no scenes/ folder: not a sweep's --out")
    rows = {}
    for path in sorted(scenes.glob("*/result.json")):
        rows[path.parent.name] = scene_row(json.loads(path.read_text()))
    if not rows:
        raise ValueError(f"{str(scenes)!r} holds no */result.json")
    return rows


def _finite(values) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def summary(rows: dict[str, dict]) -> dict:
    """The mode's figures over its scenes (medians over the scenes that have the figure)."""
    n = len(rows)
    look_around_s = _finite(row["look_around_s"] for row in rows.values())

    def median(key):
        values = _finite(row[key] for row in rows.values())
        return statistics.median(values) if values else None

    return {
        "scenes": n,
        "success": sum(row["success"] for row in rows.values()),
        "target_found": sum(row["target_found"] for row in rows.values()),
        "median_views": median("views"),
        "median_look_around_s": median("look_around_s"),
        "mean_look_around_s": statistics.fmean(look_around_s) if look_around_s else None,
        "median_box_iou": median("box_iou"),
        "median_centroid_error_m": median("centroid_error_m"),
        "declutter_moves": sum(row["declutter_moves"] for row in rows.values()),
    }


def _fmt(value, digits=3, scale=1.0) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    return f"{value * scale:.{digits}f}"


def markdown(fixed: dict[str, dict], active: dict[str, dict]) -> str:
    """The summary table and the per-scene table, in Markdown."""
    s_fixed, s_active = summary(fixed), summary(active)
    n = s_fixed["scenes"]
    lines = [
        "| mode | success | target found | median views | median / mean look-around sim s "
        "| median box IU | median centroid error mm | declutter moves |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, s in (("fixed", s_fixed), ("active", s_active)):
        lines.append(
            f"| {name} | {s['success']}/{n} | {s['target_found']}/{n} | "
            f"{_fmt(s['median_views'], 1)} | {_fmt(s['median_look_around_s'], 1)} / "
            f"{_fmt(s['mean_look_around_s'], 1)} | {_fmt(s['median_box_iou'])} | "
            f"{_fmt(s['median_centroid_error_m'], 1, 1000)} | {s['declutter_moves']} |"
        )
    lines += [
        "",
        "| scene | views (fixed / active) | look-around s | box IU | centroid error mm | "
        "found | success | active stop |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for scene in fixed:
        f, a = fixed[scene], active[scene]
        lines.append(
            f"| {scene} | {f['views']} / {a['views']} | {_fmt(f['look_around_s'], 1)} / "
            f"{_fmt(a['look_around_s'], 1)} | {_fmt(f['box_iou'])} / {_fmt(a['box_iou'])} | "
            f"{_fmt(f['centroid_error_m'], 1, 1000)} / {_fmt(a['centroid_error_m'], 1, 1000)} | "
            f"{_fmt(f['target_found'])} / {_fmt(a['target_found'])} | "
            f"{_fmt(f['success'])} / {_fmt(a['success'])} | {a['stop_reason'] or ''}"
            f"{' + declutter' if a['declutter_moves'] else ''} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("fixed", type=Path, help="the sweep folder run with --look-around fixed")
    parser.add_argument("active", type=Path, help="the sweep folder run with --look-around active")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    parser.add_argument("--markdown", type=Path, default=None, help="also write the tables here")
    args = parser.parse_args(argv)
    try:
        fixed, active = read_sweep(args.fixed), read_sweep(args.active)
    except ValueError as error:
        print(f"look_around_compare: error: {error}", file=sys.stderr)
        return 2
    common = [scene for scene in fixed if scene in active]
    if not common:
        print("look_around_compare: error: the two sweeps share no scene", file=sys.stderr)
        return 2
    fixed = {scene: fixed[scene] for scene in common}
    active = {scene: active[scene] for scene in common}
    table = markdown(fixed, active)
    print(table, end="")
    if args.markdown is not None:
        args.markdown.write_text(table)
    if args.json is not None:
        args.json.write_text(json.dumps({
            "fixed": {"summary": summary(fixed), "scenes": fixed},
            "active": {"summary": summary(active), "scenes": active},
        }, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
