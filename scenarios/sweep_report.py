"""What ``shelfpick sweep`` writes: ``sweep.json``, ``sweep.csv``, ``sweep.md`` and the plots.

:func:`write_outputs` takes the sweep's dict (options, ``rows``, ``summary``; see
:func:`shelfpick.scenarios.sweep.run_sweep`) and writes every file into the output directory.
``sweep.md`` is the summary and the tables, ready to paste into the README.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from shelfpick.scenarios.sweep_stats import MEASURE_GROUPS, ROW_KEYS

FILES = (
    "sweep.json",
    "sweep.csv",
    "sweep.md",
    "success_by_bin.png",
    "success_by_item.png",
    "centroid_error_hist.png",
)
GROUP_TITLES = {
    "final": "multi-view, completed",
    "final_shell": "multi-view, shell only",
    "baseline_single_view": "single view, completed",
    "baseline_single_view_shell": "single view, shell only",
}


def write_outputs(out_dir: Path, sweep: dict) -> list[Path]:
    """Writes :data:`FILES` into ``out_dir`` (created); returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, summary = sweep["rows"], sweep["summary"]
    # allow_nan=False: the rows and summary hold None for "not measured", never NaN.
    (out_dir / "sweep.json").write_text(json.dumps(sweep, indent=2, allow_nan=False))
    write_csv(out_dir / "sweep.csv", rows)
    (out_dir / "sweep.md").write_text(markdown(sweep))
    plot_success_by(out_dir / "success_by_bin.png", summary["success_by_bin"], "bin")
    plot_success_by(out_dir / "success_by_item.png", summary["success_by_item"], "target item")
    plot_centroid_error_hist(out_dir / "centroid_error_hist.png", rows)
    return [out_dir / name for name in FILES]


def write_csv(path: Path, rows: list[dict]) -> None:
    """One row per scene, the columns of :data:`ROW_KEYS` (None as an empty cell)."""
    with Path(path).open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(ROW_KEYS)
        for row in rows:
            writer.writerow(["" if row.get(key) is None else row[key] for key in ROW_KEYS])


def _fmt(value, scale: float = 1.0, digits: int = 2, unit: str = "") -> str:
    if value is None:
        return "n/a"
    return f"{value * scale:.{digits}f}{unit}"


def _percent(value) -> str:
    return "n/a" if value is None else f"{100 * value:.1f} %"


def _figure_pair(figures: dict, scale: float = 1.0, digits: int = 2, unit: str = "") -> str:
    """``median / p90 (n)``."""
    return (
        f"{_fmt(figures['median'], scale, digits, unit)} / "
        f"{_fmt(figures['p90'], scale, digits, unit)} (n={figures['n']})"
    )


def _others_row(others: dict | None) -> str:
    """The row of picks where no other item left the shelf (the scenes where one did)."""
    if not others or not others["known"]:
        return "| no other item left the shelf | not reported |"
    text = f"{others['clean']}/{others['known']} picks"
    if others["scenes"]:
        text += " (not in: " + ", ".join(others["scenes"]) + ")"
    return f"| no other item left the shelf | {text} |"


def _time_figures(figures: dict) -> str:
    return (
        f"median {_fmt(figures['median'], digits=0, unit=' s')}, "
        f"p90 {_fmt(figures['p90'], digits=0, unit=' s')}, "
        f"total {_fmt(figures['total'], digits=0, unit=' s')} (n={figures['n']})"
    )


def _peak_figures(figures: dict | None) -> str:
    if not figures or not figures["n"]:
        return "n/a (results without it)"
    return (
        f"median {_fmt(figures['median'], digits=0, unit=' MB')}, "
        f"max {_fmt(figures['max'], digits=0, unit=' MB')} (n={figures['n']})"
    )


def summary_markdown(sweep: dict) -> str:
    """The summary table: success with its interval, failures, the believed-but-failed picks,
    the timing."""
    summary = sweep["summary"]
    success = summary["success"]
    low, high = success["wilson_95"]
    failures = ", ".join(f"{reason} {count}" for reason, count in
                         summary["failure_reasons"].items()) or "none"
    believed = summary["believed_success_but_failed"]
    believed_text = str(believed["count"])
    if believed["scenes"]:
        believed_text += ": " + ", ".join(believed["scenes"])
    bad = summary["bad_scenarios"]
    lines = [
        "| measure | value |",
        "| --- | --- |",
        f"| scenes | {summary['scenes']} ({summary['picks']} picked, {summary['reused']} of "
        f"them from an earlier run; {len(bad)} bad scenario file(s)"
        + (f": {', '.join(bad)}" if bad else "") + ") |",
        f"| pick success | {success['successes']}/{success['n']} = "
        f"{_percent(success['rate'])} (95 % Wilson interval {_percent(low)} - "
        f"{_percent(high)}) |",
        f"| failure reasons | {failures} |",
        f"| controller believed done, plant says failed | {believed_text} (of "
        f"{summary['controller_believed_success_known']} picks that report the belief) |",
        _others_row(summary.get("others_left_shelf")),
        f"| wall time per pick | {_time_figures(summary['wall_s_per_pick'])} |",
        f"| sim time per pick | {_time_figures(summary['sim_time_s_per_pick'])} |",
        f"| peak RSS per pick | {_peak_figures(summary.get('peak_rss_mb_per_pick'))} |",
        f"| sweep wall time | {_fmt(summary['sweep_wall_s'], digits=0, unit=' s')} with "
        f"{sweep['jobs']} job(s), engine {sweep['engine']} |",
    ]
    for index, run in enumerate(sweep.get("invocations", [])[:-1]):
        lines.append(
            f"| earlier invocation {index + 1} | {_fmt(run['wall_s'], digits=0, unit=' s')} with "
            f"{run['jobs']} job(s), engine {run['engine']}: {run['picked']} picked, "
            f"{run['reused']} reused |"
        )
    return "\n".join(lines) + "\n"


def measures_markdown(summary: dict) -> str:
    """Box IU, volume IU and centroid error (median / p90, n) per segment kind."""
    lines = [
        "| target segment | box IU | volume IU | centroid error |",
        "| --- | --- | --- | --- |",
    ]
    for group in MEASURE_GROUPS:
        figures = summary["measures"][group]
        lines.append(
            f"| {GROUP_TITLES[group]} | {_figure_pair(figures['box_iou'])} | "
            f"{_figure_pair(figures['volume_iou'])} | "
            f"{_figure_pair(figures['centroid_error_m'], 1000, 1, ' mm')} |"
        )
    fit = summary.get("model_fit")
    if fit is not None and fit["position_error_m"]["n"]:
        lines.append(
            f"| the target's model fitted to the map (center; orientation "
            f"{_figure_pair(fit['orientation_error_deg'], 1, 1, ' deg')}) | - | - | "
            f"{_figure_pair(fit['position_error_m'], 1000, 1, ' mm')} |"
        )
    return "\n".join(lines) + "\n"


def success_table(groups: dict[str, dict], title: str) -> str:
    """Success per bin or per item, with the Wilson interval."""
    lines = [f"| {title} | picks | success | 95 % interval |", "| --- | --- | --- | --- |"]
    for name, success in groups.items():
        low, high = success["wilson_95"]
        lines.append(
            f"| {name} | {success['n']} | {success['successes']} ({_percent(success['rate'])}) "
            f"| {_percent(low)} - {_percent(high)} |"
        )
    return "\n".join(lines) + "\n"


def scenes_markdown(rows: list[dict]) -> str:
    """One line per scene: the pick, and the target segment's box IU and centroid error for the
    multi-view map and the single view, each completed and shell-only (like for like)."""
    lines = [
        "| scene | bin | target | pick | believed done | box IU: map, map shell, view, view shell "
        "| centroid error [mm]: map, map shell, view, view shell | wall | sim |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    prefixes = ("", "shell_", "single_view_", "single_view_shell_")
    for row in rows:
        pick = "success" if row["success"] else f"FAILED ({row['failure_reason']})"
        believed = {True: "yes", False: "no", None: "n/a"}[row["controller_believed_success"]]
        box = ", ".join(_fmt(row[f"{prefix}box_iou"]) for prefix in prefixes)
        error = ", ".join(_fmt(row[f"{prefix}centroid_error_m"], 1000, 1) for prefix in prefixes)
        lines.append(
            f"| {row['scene']} | {row['bin'] or 'n/a'} | {row['target'] or 'n/a'} | {pick} | "
            f"{believed} | {box} | {error} | {_fmt(row['wall_s'], digits=0, unit=' s')} | "
            f"{_fmt(row['sim_time_s'], digits=1, unit=' s')} |"
        )
    return "\n".join(lines) + "\n"


def failures_markdown(rows: list[dict]) -> str:
    """The failed scenes with their reason and detail (empty when none failed)."""
    failed = [row for row in rows if not row["success"]]
    if not failed:
        return ""
    lines = ["| scene | failure reason | detail |", "| --- | --- | --- |"]
    for row in failed:
        detail = " ".join(str(row["failure_detail"]).split()).replace("|", "\\|")
        lines.append(f"| {row['scene']} | {row['failure_reason']} | {detail} |")
    return "\n".join(lines) + "\n"


def markdown(sweep: dict) -> str:
    """``sweep.md``: the summary, the measures, success per bin and item, every scene."""
    summary, rows = sweep["summary"], sweep["rows"]
    parts = [
        f"### Sweep: {summary['scenes']} scenes\n",
        f"`{sweep['command']}`\n" if sweep.get("command") else "",
        f"Segmenter {sweep['segmenter']}; one thread per pick; timeout {sweep['timeout_s']:g} s "
        f"wall, {sweep['max_sim_time_s']:g} s simulated. Success from the plant's state; IU and "
        "centroid error of the target segment the reach was planned on, against ground truth "
        "(median / p90 over the picks that have them, n = how many).\n",
        summary_markdown(sweep),
        measures_markdown(summary),
        success_table(summary["success_by_bin"], "bin"),
        success_table(summary["success_by_item"], "target item"),
        scenes_markdown(rows),
        failures_markdown(rows),
        "![Pick success by bin](success_by_bin.png)\n\n"
        "![Pick success by target item](success_by_item.png)\n\n"
        "![Centroid error, multi-view vs single view](centroid_error_hist.png)\n",
    ]
    return "\n".join(part for part in parts if part)


def plot_success_by(path: Path, groups: dict[str, dict], title: str) -> None:
    """Horizontal bars of the success rate per group, with the Wilson interval as error bars and
    ``successes/n`` beside each."""
    names = list(groups)
    figure = Figure(figsize=(7.0, 1.2 + 0.35 * max(1, len(names))), layout="constrained")
    axes = figure.add_subplot()
    if not names:
        axes.text(0.5, 0.5, "no picks", ha="center", va="center", transform=axes.transAxes)
    for index, name in enumerate(names):
        success = groups[name]
        rate = success["rate"] or 0.0
        low, high = success["wilson_95"]
        axes.barh(index, rate, color="tab:green", alpha=0.7)
        axes.errorbar(rate, index, xerr=[[rate - low], [high - rate]], color="black", capsize=3)
        axes.text(1.02, index, f"{success['successes']}/{success['n']}", va="center")
    axes.set_yticks(range(len(names)), names)
    axes.invert_yaxis()
    axes.set_xlim(0.0, 1.15)
    axes.set_xlabel("pick success rate (bars: 95 % Wilson interval)")
    axes.set_title(f"Pick success by {title}")
    figure.savefig(path, dpi=100)


def plot_centroid_error_hist(path: Path, rows: list[dict]) -> None:
    """Histogram of the centroid error (mm), multi-view map vs the best single view."""
    series = {
        "multi-view (completed)": [row["centroid_error_m"] for row in rows],
        "single view (completed)": [row["single_view_centroid_error_m"] for row in rows],
    }
    series = {label: [1000 * v for v in values if v is not None]
              for label, values in series.items()}
    figure = Figure(figsize=(7.0, 4.0), layout="constrained")
    axes = figure.add_subplot()
    everything = [value for values in series.values() for value in values]
    if everything:
        top = max(everything)
        bins = [top * index / 20 for index in range(21)] if top > 0 else 20
        for (label, values), color in zip(series.items(), ("tab:blue", "tab:orange"),
                                          strict=True):
            if values:
                axes.hist(values, bins=bins, alpha=0.6, color=color,
                          label=f"{label}, n={len(values)}")
        axes.legend()
    else:
        axes.text(0.5, 0.5, "no centroid errors measured", ha="center", va="center",
                  transform=axes.transAxes)
    axes.set_xlabel("centroid error [mm]")
    axes.set_ylabel("picks")
    axes.yaxis.set_major_locator(MaxNLocator(integer=True))
    axes.set_title("Target centroid error over the sweep")
    figure.savefig(path, dpi=100)
