"""One scene of ``shelfpick sweep``, run in a worker: a spawned process or a Ray task.

This module imports only the standard library (and the plain :mod:`sweep_stats`), on purpose:
a spawned worker process imports it before anything else, and the thread limits
(``OMP_NUM_THREADS``, ``NUMBA_NUM_THREADS``, ...) only take effect when they are in the
environment before numpy, numba and torch load. The scene function (``"module:function"``, the
real pick by default) is imported by name afterwards, in :func:`run_task`, so it is also how a
test injects a fast fake.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import sys
import time
import traceback
from pathlib import Path

from shelfpick.scenarios.sweep_stats import CRASHED

RESULT_FILE = "result.json"
DEFAULT_SCENE_FUNCTION = "shelfpick.scenarios.sweep:pick_scene"
# The libraries' own thread limits; the FCN's torch threads are the pick's ``fcn_threads``.
THREAD_ENV_VARS = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMBA_NUM_THREADS",
    "DRAKE_NUM_THREADS",
)
# Outcome statuses: the scene function returned and its result.json was read back, or it
# raised / wrote nothing ("crashed"); the engines add "crashed" (died) and "timed_out" (killed).
DONE = "done"


@dataclasses.dataclass(frozen=True)
class SceneTask:
    """What a worker needs to run one scene (picklable, plain values).

    Attributes:
        scene: The scene's name (the scenario file's stem).
        scenario_file: The scenario YAML file.
        scenario_sha256: The hash of the file's bytes, stored in the result (resume key).
        output_dir: The scene's output directory (``OUT/scenes/<scene>``).
        segmenter: ``fcn`` or ``oracle``.
        max_sim_time_s: The pick's simulated time limit.
        scene_function: ``"module:function"`` taking this task and writing
            ``output_dir/result.json``.
        num_threads: Threads per worker (numpy, numba, Drake, torch).
        python_path: Folders put in front of ``sys.path`` before the scene function is imported
            (for a scene function outside the installed package, e.g. a test's fake).
        look_around_mode: ``fixed`` or ``active`` in place of the scenario's; None keeps it.
    """

    scene: str
    scenario_file: str
    scenario_sha256: str
    output_dir: str
    segmenter: str = "fcn"
    max_sim_time_s: float = 120.0
    scene_function: str = DEFAULT_SCENE_FUNCTION
    num_threads: int = 1
    python_path: tuple[str, ...] = ()
    look_around_mode: str | None = None


def thread_env(num_threads: int) -> dict[str, str]:
    """The environment variables that limit a worker to ``num_threads`` threads."""
    return {name: str(num_threads) for name in THREAD_ENV_VARS}


def resolve_function(dotted: str):
    """The function named ``"package.module:function"``.

    Raises:
        ValueError: for a name not of that form, or a module without that function.
    """
    module_name, sep, function_name = dotted.partition(":")
    if not sep or not module_name or not function_name:
        raise ValueError(f"scene function {dotted!r} must be 'module:function'")
    function = getattr(importlib.import_module(module_name), function_name, None)
    if not callable(function):
        raise ValueError(f"scene function {dotted!r}: {module_name} has no {function_name}()")
    return function


def read_result(output_dir: str | Path) -> dict | None:
    """``output_dir/result.json`` as a dict, or None when it is missing or unreadable."""
    try:
        result = json.loads((Path(output_dir) / RESULT_FILE).read_text())
    except (OSError, ValueError):
        return None
    return result if isinstance(result, dict) else None


def write_result(output_dir: str | Path, result: dict) -> None:
    """Writes ``output_dir/result.json`` atomically (a sweep killed mid-write leaves no torn
    file that a resumed sweep would take for a finished scene)."""
    path = Path(output_dir) / RESULT_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{RESULT_FILE}.partial")
    partial.write_text(json.dumps(result, indent=2))
    os.replace(partial, path)


def failed_outcome(status: str, detail: str, wall_s: float) -> dict:
    """The outcome of a scene that ended without a result (crashed, timed out)."""
    return {"status": status, "result": None, "detail": detail, "wall_s": wall_s}


def run_task(task: SceneTask) -> dict:
    """Runs one scene in this worker and reads back its result.

    Never raises for the scene's own failures: an exception from the scene function, or a
    function that writes no ``result.json``, is a ``crashed`` outcome with the message.

    Returns:
        ``{"status", "result", "detail", "wall_s"}``: status ``done`` with the result (the
        scenario hash and the wall time added under ``"sweep"``, also written back), or
        ``crashed`` with the detail.
    """
    start = time.perf_counter()
    try:
        os.environ.update(thread_env(task.num_threads))
        for folder in reversed(task.python_path):
            if folder not in sys.path:
                sys.path.insert(0, folder)
        function = resolve_function(task.scene_function)
        # A stale result of another version of the file must not pass for this run's.
        (Path(task.output_dir) / RESULT_FILE).unlink(missing_ok=True)
        Path(task.output_dir).mkdir(parents=True, exist_ok=True)
        function(task)
    except Exception as error:  # the scene's failure is a row; the sweep goes on
        traceback.print_exc()
        return failed_outcome(
            CRASHED, f"{type(error).__name__}: {error}", time.perf_counter() - start
        )
    wall_s = time.perf_counter() - start
    result = read_result(task.output_dir)
    if result is None:
        return failed_outcome(
            CRASHED, f"{task.scene_function} wrote no readable {RESULT_FILE}", wall_s
        )
    result["sweep"] = {"scenario_sha256": task.scenario_sha256, "wall_s": round(wall_s, 3)}
    write_result(task.output_dir, result)
    return {"status": DONE, "result": result, "detail": "", "wall_s": wall_s}


def worker_main(task: SceneTask, connection) -> None:
    """A spawned worker process's entry: runs ``task`` and sends the outcome on ``connection``."""
    outcome = run_task(task)
    connection.send(outcome)
    connection.close()
