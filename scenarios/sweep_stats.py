"""The plain statistics of ``shelfpick sweep``: Wilson intervals, percentiles, rows, summary.

Everything here is pure Python on plain values (no numpy, no Drake), so it is unit-tested on
hand-made numbers and imported cheaply. A sweep's per-scene *row* is a flat dict of
:data:`ROW_KEYS` read from a pick's ``result.json`` (:func:`scene_row`); :func:`summarize`
turns the rows into the sweep's summary (see ``DESIGN.md``, "Measures").
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence

# The two-sided 95 % normal quantile.
Z_95 = 1.959963984540054

# failure_reason of a scene whose scenario file does not load (the loader's message in detail).
BAD_SCENARIO = "bad_scenario"
# failure_reason values of a worker that raised or died, or ran past the timeout (killed); the
# same words pick_runner uses for the same events inside a run.
CRASHED = "crashed"
TIMED_OUT = "timed_out"

MEASURE_KEYS = ("box_iou", "volume_iou", "centroid_error_m")
# result.json key -> the row's column prefix: completed and shell-only, multi-view (the map the
# reach was planned on) and the best single view (the paper's "usual method").
MEASURE_GROUPS = {
    "final": "",
    "final_shell": "shell_",
    "baseline_single_view": "single_view_",
    "baseline_single_view_shell": "single_view_shell_",
}
MEASURE_COLUMNS = tuple(
    f"{prefix}{key}" for prefix in MEASURE_GROUPS.values() for key in MEASURE_KEYS
)
ROW_KEYS = (
    "scene",
    "scenario_file",
    "scenario_sha256",
    "bin",
    "target",
    "success",
    "failure_reason",
    "failure_detail",
    "controller_believed_success",
    *MEASURE_COLUMNS,
    "single_view",
    "single_view_shell_view",
    "wall_s",
    "sim_time_s",
    "peak_rss_mb",
    "model_fit_position_error_m",
    "model_fit_orientation_error_deg",
    "others_left_shelf",
    "reused",
)


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion.

    Args:
        successes: Number of successes, 0 <= successes <= trials.
        trials: Number of trials; 0 gives ``(0.0, 1.0)`` (no data: nothing is ruled out).
        z: The normal quantile (default: 95 %, two-sided).

    Returns:
        ``(low, high)``, within [0, 1].

    Raises:
        ValueError: for negative counts or more successes than trials.
    """
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes}/{trials}")
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    z2 = z * z
    denominator = 1.0 + z2 / trials
    center = (p + z2 / (2.0 * trials)) / denominator
    margin = z * math.sqrt(p * (1.0 - p) / trials + z2 / (4.0 * trials * trials)) / denominator
    # 0/n and n/n reach exactly 0 and 1 in exact math: no rounding error there.
    low = 0.0 if successes == 0 else max(0.0, center - margin)
    high = 1.0 if successes == trials else min(1.0, center + margin)
    return low, high


def finite_values(values: Iterable) -> list[float]:
    """The values that are finite numbers (None, NaN, inf and non-numbers are left out)."""
    kept = []
    for value in values:
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if math.isfinite(value):
            kept.append(float(value))
    return kept


def percentile(values: Iterable, q: float) -> float | None:
    """The ``q``-th percentile (0..100) of the finite values, linearly interpolated between the
    closest ranks (numpy's default); None when there is none.

    Raises:
        ValueError: when ``q`` is outside [0, 100].
    """
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"percentile q must be in [0, 100], got {q!r}")
    ordered = sorted(finite_values(values))
    if not ordered:
        return None
    rank = (len(ordered) - 1) * q / 100.0
    below = math.floor(rank)
    above = min(below + 1, len(ordered) - 1)
    return ordered[below] + (ordered[above] - ordered[below]) * (rank - below)


def describe(values: Iterable) -> dict:
    """``{"n", "median", "p90"}`` of the finite values (None for the figures when n is 0)."""
    kept = finite_values(values)
    return {"n": len(kept), "median": percentile(kept, 50.0), "p90": percentile(kept, 90.0)}


def describe_peak(values: Iterable) -> dict:
    """:func:`describe` plus the ``max`` (for peak memory per pick)."""
    kept = finite_values(values)
    return {**describe(kept), "max": max(kept) if kept else None}


def describe_time(values: Iterable) -> dict:
    """:func:`describe` plus the ``total`` (for wall and sim time per pick)."""
    kept = finite_values(values)
    return {**describe(kept), "total": sum(kept)}


def scene_row(scene: dict, result: dict | None, wall_s: float | None, reused: bool) -> dict:
    """One scene's row of :data:`ROW_KEYS`.

    Args:
        scene: ``scene``, ``scenario_file``, ``scenario_sha256``, ``bin``, ``target`` (the
            sweep's view of the scene; ``bin``/``target`` None for a bad scenario file).
        result: The pick's ``result.json`` content, or a stand-in with ``failure_reason`` and
            ``failure_detail`` for a scene that has none (bad scenario, crash, timeout).
            Keys are read with ``.get`` so older results (without the shell or single-view
            figures, or ``controller_believed_success``) still load, as None.
        wall_s: The pick's wall time as the sweep measured it; None: the result's own.
        reused: The result was already there (resumed sweep), not run now.
    """
    result = result or {}
    timings = result.get("timings") or {}
    row = {
        "scene": scene["scene"],
        "scenario_file": scene.get("scenario_file"),
        "scenario_sha256": scene.get("scenario_sha256"),
        "bin": result.get("bin", scene.get("bin")),
        "target": result.get("target", scene.get("target")),
        "success": bool(result.get("success", False)),
        "failure_reason": result.get("failure_reason") or "",
        "failure_detail": result.get("failure_detail") or "",
        "controller_believed_success": result.get("controller_believed_success"),
    }
    for group, prefix in MEASURE_GROUPS.items():
        measures = result.get(group) or {}
        for key in MEASURE_KEYS:
            row[f"{prefix}{key}"] = _finite_or_none(measures.get(key))
    row["single_view"] = (result.get("baseline_single_view") or {}).get("view")
    row["single_view_shell_view"] = (result.get("baseline_single_view_shell") or {}).get("view")
    row["wall_s"] = _finite_or_none(wall_s if wall_s is not None else timings.get("total_wall_s"))
    row["sim_time_s"] = _finite_or_none(timings.get("sim_time_s"))
    row["peak_rss_mb"] = _finite_or_none(timings.get("peak_rss_mb"))
    fit = result.get("target_model_fit") or {}
    row["model_fit_position_error_m"] = _finite_or_none(fit.get("position_error_m"))
    row["model_fit_orientation_error_deg"] = _finite_or_none(fit.get("orientation_error_deg"))
    outcome = result.get("outcome") or {}
    left = outcome.get("items_left_shelf")
    # ";"-joined (a CSV cell); None where the result does not say (a crash, an old result).
    row["others_left_shelf"] = None if left is None else ";".join(left)
    row["reused"] = bool(reused)
    return row


def _finite_or_none(value) -> float | None:
    kept = finite_values([value])
    return kept[0] if kept else None


def success_rate(rows: Sequence[dict]) -> dict:
    """``{"n", "successes", "rate", "wilson_95"}`` over ``rows`` (rate None when n is 0)."""
    successes = sum(1 for row in rows if row["success"])
    low, high = wilson_interval(successes, len(rows))
    return {
        "n": len(rows),
        "successes": successes,
        "rate": successes / len(rows) if rows else None,
        "wilson_95": [low, high],
    }


def success_by(rows: Sequence[dict], key: str) -> dict[str, dict]:
    """:func:`success_rate` per value of ``rows[key]`` (sorted by that value)."""
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(str(row[key]), []).append(row)
    return {name: success_rate(groups[name]) for name in sorted(groups)}


def believed_but_failed(rows: Sequence[dict]) -> list[str]:
    """The scenes the controller believed done that the plant says failed (the worst kind:
    a real robot would report success and move on)."""
    return [
        row["scene"] for row in rows if row["controller_believed_success"] is True
        and not row["success"]
    ]


def others_left_shelf(rows: Sequence[dict]) -> dict:
    """In how many picks (of those that report it) no other item left the shelf, and the scenes
    where one did."""
    known = [row for row in rows if row.get("others_left_shelf") is not None]
    scenes = [row["scene"] for row in known if row["others_left_shelf"]]
    return {"known": len(known), "clean": len(known) - len(scenes), "scenes": scenes}


def summarize(rows: Sequence[dict], sweep_wall_s: float | None = None) -> dict:
    """The sweep's summary.

    Success is counted over the scenes whose scenario file loaded (the picks attempted; a crash
    or a timeout is a failed pick); bad scenario files are counted and listed apart. The
    measures are median and p90 over the picks that have them, with how many do.

    Args:
        rows: The per-scene rows (:func:`scene_row`).
        sweep_wall_s: The sweep's own wall time (None: not known).
    """
    picks = [row for row in rows if row["failure_reason"] != BAD_SCENARIO]
    believed = believed_but_failed(picks)
    measures = {
        group: {key: describe(row[f"{prefix}{key}"] for row in picks) for key in MEASURE_KEYS}
        for group, prefix in MEASURE_GROUPS.items()
    }
    return {
        "scenes": len(rows),
        "picks": len(picks),
        "reused": sum(1 for row in rows if row["reused"]),
        "bad_scenarios": [row["scene"] for row in rows if row["failure_reason"] == BAD_SCENARIO],
        "success": success_rate(picks),
        "failure_reasons": dict(
            sorted(Counter(row["failure_reason"] for row in picks if not row["success"]).items())
        ),
        "believed_success_but_failed": {"count": len(believed), "scenes": believed},
        "others_left_shelf": others_left_shelf(picks),
        "controller_believed_success_known": sum(
            1 for row in picks if row["controller_believed_success"] is not None
        ),
        "measures": measures,
        "model_fit": {
            "position_error_m": describe(row["model_fit_position_error_m"] for row in picks),
            "orientation_error_deg": describe(
                row["model_fit_orientation_error_deg"] for row in picks
            ),
        },
        "wall_s_per_pick": describe_time(row["wall_s"] for row in picks),
        "sim_time_s_per_pick": describe_time(row["sim_time_s"] for row in picks),
        "peak_rss_mb_per_pick": describe_peak(row["peak_rss_mb"] for row in picks),
        "success_by_bin": success_by(picks, "bin"),
        "success_by_item": success_by(picks, "target"),
        "sweep_wall_s": sweep_wall_s,
    }
