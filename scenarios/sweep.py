"""``shelfpick sweep``: pick many scenes in parallel and measure the picking system over them.

A picking system is measured by its success rate over many scenes it was not tuned on, with the
failure reasons counted (``DESIGN.md``, "Measures"). :func:`run_sweep` runs one pick per scenario
file, each in its own worker limited to one thread (the ``local`` engine: spawned processes; the
``ray`` engine: one Ray task each, on this machine or a cluster), and writes into ``OUT``:

- ``scenes/<stem>/``: each pick's own outputs (``result.json`` and the rest);
- ``sweep.json`` (the command, the engine, the per-scene rows, the summary), ``sweep.csv``,
  ``sweep.md`` and the plots (:mod:`shelfpick.scenarios.sweep_report`).

A worker that raises or dies is recorded as ``crashed`` for its scene, one that runs past the
timeout is killed and recorded as ``timed_out``, and a scenario file that does not load as
``bad_scenario`` with the loader's message; the sweep goes on. A scene whose ``result.json`` is
there for the same scenario file content (its SHA-256 is stored in the result) is not run again,
so an interrupted sweep started again finishes only the missing scenes; crashed and timed-out
scenes have no result and are run again.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import hashlib
import json
import multiprocessing
import multiprocessing.connection
import shlex
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from shelfpick.planning.look_around import LOOK_AROUND_MODES
from shelfpick.progress import Progress
from shelfpick.scenarios.pick_runner import PickOptions, add_look_around_argument, run
from shelfpick.scenarios.schema import load_scenario, load_scenario_text
from shelfpick.scenarios.sweep_report import write_outputs
from shelfpick.scenarios.sweep_stats import (
    BAD_SCENARIO,
    CRASHED,
    TIMED_OUT,
    scene_row,
    summarize,
)
from shelfpick.scenarios.sweep_worker import (
    DEFAULT_SCENE_FUNCTION,
    DONE,
    SceneTask,
    failed_outcome,
    read_result,
    run_task,
    thread_env,
    worker_main,
    write_result,
)
from shelfpick.systems.perception_diagram import SEGMENTERS

ENGINES = ("local", "ray")
SWEEP_JSON = "sweep.json"
SCENES_DIR = "scenes"
# Threads per worker: each pick gets one CPU (a sweep's parallelism is its workers).
WORKER_THREADS = 1
# How often the engines look at their workers (results arrive sooner: the waits wake on them).
POLL_S = 0.5
# How long a worker that sent its outcome may take to exit before it is killed.
EXIT_GRACE_S = 30.0


@dataclasses.dataclass
class SweepOptions:
    """How a sweep is run.

    Attributes:
        out_dir: ``OUT``: the sweep's files, and each scene's under ``scenes/<stem>/``.
        jobs: Picks at once (worker processes, or Ray tasks in flight).
        engine: ``local`` (spawned processes) or ``ray``.
        ray_address: The running Ray cluster to join; None starts a local Ray
            (``num_cpus=jobs``). Only with ``engine="ray"``.
        segmenter: ``fcn`` or ``oracle`` (the renderer's labels: measurement only).
        timeout_s: A pick still running after this wall time is killed (``timed_out``); with
            Ray it counts from the task's submission (at most ``jobs`` are in flight).
        max_sim_time_s: Each pick's simulated time limit.
        scene_function: ``"module:function"`` that runs one scene (a
            :class:`~shelfpick.scenarios.sweep_worker.SceneTask`) and writes its
            ``result.json``; default: the real pick, :func:`pick_scene`.
        python_path: Folders the workers put in front of ``sys.path`` before importing
            ``scene_function`` (for one outside the installed package).
        show_progress: Show the sweep's progress (and a line per finished scene).
        command: The command line, recorded in ``sweep.json``.
        look_around_mode: ``fixed`` or ``active`` in place of each scenario's
            ``look_around.mode``; None keeps each scenario's.
    """

    out_dir: Path = Path("out/sweep")
    jobs: int = 1
    engine: str = "local"
    ray_address: str | None = None
    segmenter: str = "fcn"
    timeout_s: float = 900.0
    max_sim_time_s: float = 120.0
    scene_function: str = DEFAULT_SCENE_FUNCTION
    python_path: tuple[str, ...] = ()
    show_progress: bool = True
    command: str = ""
    look_around_mode: str | None = None

    def validate(self) -> None:
        """Raises ValueError naming the first bad option and its value."""
        if self.engine not in ENGINES:
            raise ValueError(f"unknown engine {self.engine!r}: choose one of {', '.join(ENGINES)}")
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"--jobs must be an integer >= 1, got {self.jobs!r}")
        if self.ray_address is not None and self.engine != "ray":
            raise ValueError(
                f"--ray-address {self.ray_address!r} needs --engine ray, got {self.engine!r}"
            )
        if self.segmenter not in SEGMENTERS:
            raise ValueError(
                f"unknown segmenter {self.segmenter!r}: choose one of {', '.join(SEGMENTERS)}"
            )
        if not self.timeout_s > 0:
            raise ValueError(f"--timeout-s must be > 0, got {self.timeout_s!r}")
        if not self.max_sim_time_s > 0:
            raise ValueError(f"--max-sim-time must be > 0, got {self.max_sim_time_s!r}")
        if self.look_around_mode not in (None, *LOOK_AROUND_MODES):
            raise ValueError(
                f"--look-around must be one of {', '.join(LOOK_AROUND_MODES)}, got "
                f"{self.look_around_mode!r}"
            )
        module, sep, function = self.scene_function.partition(":")
        if not (module and sep and function):
            raise ValueError(f"scene function {self.scene_function!r} must be 'module:function'")


def find_scenarios(arguments: Sequence[str | Path]) -> list[Path]:
    """The scenario files named: a file as given, a directory as every ``*.yaml`` in it, sorted.

    Raises:
        ValueError: for a path that does not exist, a directory without ``*.yaml``, no
            scenario at all, or two files of the same stem (their outputs would collide).
    """
    paths: list[Path] = []
    for argument in arguments:
        path = Path(argument)
        if path.is_dir():
            found = sorted(path.glob("*.yaml"))
            if not found:
                raise ValueError(f"no scenario found: no *.yaml in directory {str(path)!r}")
            paths.extend(found)
        elif path.exists():
            paths.append(path)
        else:
            raise ValueError(f"no scenario found: {str(path)!r} does not exist")
    if not paths:
        raise ValueError("no scenario found: name at least one scenario file or directory")
    stems: dict[str, Path] = {}
    for path in paths:
        if path.stem in stems and stems[path.stem].resolve() != path.resolve():
            raise ValueError(
                f"two scenarios named {path.stem!r}: {str(stems[path.stem])!r} and "
                f"{str(path)!r} (each scene's outputs go to scenes/<stem>/)"
            )
        stems[path.stem] = path
    return list(stems.values())


def pick_scene(task: SceneTask) -> None:
    """The real pick of one scene (the default scene function): loads the scenario file and
    runs it end to end without Meshcat, writing ``task.output_dir/result.json``."""
    options = PickOptions(
        output_dir=Path(task.output_dir),
        use_meshcat=False,
        show_progress=False,
        segmenter=task.segmenter,
        max_sim_time_s=task.max_sim_time_s,
        scenario_file=task.scenario_file,
        fcn_threads=task.num_threads,
        look_around_mode=task.look_around_mode,
    )
    run(scenario=load_scenario(task.scenario_file), options=options)


def run_sweep(scenarios: Sequence[str | Path], options: SweepOptions) -> dict:
    """Runs one pick per scenario and writes the sweep's files into ``options.out_dir``.

    Args:
        scenarios: Scenario files and directories (see :func:`find_scenarios`).
        options: How to run them.

    Returns:
        The ``sweep.json`` content: the options, ``rows`` (one per scene, in the scenarios'
        order; see :data:`shelfpick.scenarios.sweep_stats.ROW_KEYS`) and ``summary``.

    Raises:
        ValueError: for bad options or no scenario found (nothing is run).
    """
    options.validate()
    paths = find_scenarios(scenarios)
    start = time.perf_counter()
    scenes_dir = Path(options.out_dir) / SCENES_DIR
    rows: dict[str, dict] = {}
    scenes: dict[str, dict] = {}
    tasks: list[SceneTask] = []
    for path in paths:
        scene, row, task = _plan_scene(path, scenes_dir, options)
        scenes[scene["scene"]] = scene
        if row is not None:
            rows[scene["scene"]] = row
        else:
            tasks.append(task)
    progress = Progress(len(paths), "sweep", "scenes", enabled=options.show_progress)
    progress.set(len(rows))

    def report(task: SceneTask, outcome: dict) -> None:
        rows[task.scene] = _finished_row(scenes[task.scene], task, outcome)
        progress.update()
        if options.show_progress:
            _print_row(rows[task.scene])

    try:
        if tasks:
            engine = _run_local if options.engine == "local" else _run_ray
            engine(tasks, options, report)
    finally:
        progress.close()
    ordered = [rows[path.stem] for path in paths]
    wall_s = time.perf_counter() - start
    invocation = {"command": options.command, "engine": options.engine, "jobs": options.jobs,
                  "wall_s": wall_s, "picked": len(tasks), "reused": len(paths) - len(tasks)}
    sweep = {
        "command": options.command,
        "engine": options.engine,
        "jobs": options.jobs,
        "ray_address": options.ray_address,
        "segmenter": options.segmenter,
        "look_around_mode": options.look_around_mode,
        "timeout_s": options.timeout_s,
        "max_sim_time_s": options.max_sim_time_s,
        "scene_function": options.scene_function,
        "worker_threads": WORKER_THREADS,
        # A resumed sweep keeps the record of the invocations that picked its scenes.
        "invocations": [*_earlier_invocations(Path(options.out_dir)), invocation],
        "rows": ordered,
        "summary": summarize(ordered, sweep_wall_s=wall_s),
    }
    write_outputs(Path(options.out_dir), sweep)
    return sweep


def _earlier_invocations(out_dir: Path) -> list[dict]:
    """The ``invocations`` of the sweep.json an earlier run left in ``out_dir`` (none if there
    is none, or it cannot be read)."""
    try:
        earlier = json.loads((out_dir / SWEEP_JSON).read_text())
    except (OSError, ValueError):
        return []
    invocations = earlier.get("invocations") if isinstance(earlier, dict) else None
    return list(invocations) if isinstance(invocations, list) else []


def _plan_scene(path: Path, scenes_dir: Path, options: SweepOptions):
    """``(scene, row, task)``: the row when the scene needs no run (a bad scenario file, or a
    result already there for the same file content), else the task that runs it."""
    scene = {"scene": path.stem, "scenario_file": str(path), "scenario_sha256": None,
             "bin": None, "target": None}
    try:
        data = path.read_bytes()
        scene["scenario_sha256"] = hashlib.sha256(data).hexdigest()
        scenario = load_scenario_text(data.decode("utf-8"), source=str(path))
    except (OSError, ValueError) as error:  # ScenarioError and UnicodeDecodeError are both
        # The loader's message names the file, the field and the value.
        detail = str(error) if isinstance(error, ValueError) else f"{path}: {error}"
        stand_in = {"failure_reason": BAD_SCENARIO, "failure_detail": " ".join(detail.split())}
        return scene, scene_row(scene, stand_in, None, reused=False), None
    scene["bin"], scene["target"] = scenario.target.bin, scenario.target.item
    output_dir = scenes_dir / path.stem
    stored = read_result(output_dir)
    mode = options.look_around_mode or scenario.look_around.mode
    if stored is not None and (stored.get("sweep") or {}).get("scenario_sha256") == (
        scene["scenario_sha256"]
    ) and (stored.get("look_around") or {}).get("mode", "fixed") == mode:
        return scene, scene_row(scene, stored, stored["sweep"].get("wall_s"), reused=True), None
    task = SceneTask(
        scene=path.stem,
        scenario_file=str(path),
        scenario_sha256=scene["scenario_sha256"],
        output_dir=str(output_dir),
        segmenter=options.segmenter,
        max_sim_time_s=options.max_sim_time_s,
        scene_function=options.scene_function,
        num_threads=WORKER_THREADS,
        python_path=tuple(str(Path(folder).resolve()) for folder in options.python_path),
        look_around_mode=options.look_around_mode,
    )
    return scene, None, task


def _finished_row(scene: dict, task: SceneTask, outcome: dict) -> dict:
    if outcome["status"] != DONE:
        stand_in = {"failure_reason": outcome["status"], "failure_detail": outcome["detail"]}
        return scene_row(scene, stand_in, outcome["wall_s"], reused=False)
    result = outcome["result"]
    if read_result(task.output_dir) is None:
        # A worker on another host wrote its files there: keep the result here (resume).
        write_result(task.output_dir, result)
    return scene_row(scene, result, outcome["wall_s"], reused=False)


def _print_row(row: dict) -> None:
    status = "success" if row["success"] else f"FAILED ({row['failure_reason']})"
    error = row["centroid_error_m"]
    error_text = "n/a" if error is None else f"{error * 1000:.1f} mm"
    wall = "n/a" if row["wall_s"] is None else f"{row['wall_s']:.0f} s"
    print(f"sweep: {row['scene']}: {status}; centroid error {error_text}; wall {wall}", flush=True)


@dataclasses.dataclass
class _LocalJob:
    task: SceneTask
    process: multiprocessing.Process
    receiver: multiprocessing.connection.Connection
    start_s: float


def _run_local(tasks: Sequence[SceneTask], options: SweepOptions,
               report: Callable[[SceneTask, dict], None]) -> None:
    """Runs each task in its own spawned process, ``options.jobs`` at a time."""
    # spawn: a fresh interpreter per pick (no forked Drake/torch threads), which imports only
    # sweep_worker before it sets the thread limits; a process per pick can be killed alone.
    context = multiprocessing.get_context("spawn")
    pending = collections.deque(tasks)
    running: list[_LocalJob] = []
    try:
        while pending or running:
            while pending and len(running) < options.jobs:
                task = pending.popleft()
                receiver, sender = context.Pipe(duplex=False)
                process = context.Process(
                    target=worker_main, args=(task, sender), name=f"sweep-{task.scene}"
                )
                process.start()
                sender.close()  # the child holds its end: its death reads as EOF here
                running.append(_LocalJob(task, process, receiver, time.monotonic()))
            multiprocessing.connection.wait([job.receiver for job in running], timeout=POLL_S)
            for job in list(running):
                outcome = _local_outcome(job, options.timeout_s)
                if outcome is not None:
                    running.remove(job)
                    job.receiver.close()
                    report(job.task, outcome)
    finally:
        for job in running:  # interrupted: no worker outlives the sweep
            _kill(job.process)


def _local_outcome(job: _LocalJob, timeout_s: float) -> dict | None:
    """The job's outcome once it has one (sent, died, or timed out and killed), else None."""
    elapsed_s = time.monotonic() - job.start_s
    if job.receiver.poll():
        try:
            outcome = job.receiver.recv()
        except (EOFError, OSError):  # it died before sending anything
            outcome = None
        job.process.join(EXIT_GRACE_S)
        if outcome is not None:
            _kill(job.process)
            return outcome
        return failed_outcome(CRASHED, _death(job.process), elapsed_s)
    if not job.process.is_alive():
        return failed_outcome(CRASHED, _death(job.process), elapsed_s)
    if elapsed_s > timeout_s:
        _kill(job.process)
        return failed_outcome(
            TIMED_OUT, f"still running after the {timeout_s:g} s timeout: killed", elapsed_s
        )
    return None


def _death(process: multiprocessing.Process) -> str:
    process.join(EXIT_GRACE_S)
    code = process.exitcode
    if code is not None and code < 0:
        try:
            return f"worker process died: signal {signal.Signals(-code).name}"
        except ValueError:
            return f"worker process died: signal {-code}"
    return f"worker process died: exit code {code}"


def _kill(process: multiprocessing.Process) -> None:
    if process.is_alive():
        process.kill()
    process.join()


def _import_ray():
    try:
        import ray
    except ImportError as error:
        raise ValueError(
            "--engine ray needs Ray, an optional dependency: pip install -e '.[cluster]'"
        ) from error
    return ray


def _run_ray(tasks: Sequence[SceneTask], options: SweepOptions,
             report: Callable[[SceneTask, dict], None]) -> None:
    """Runs each task as one Ray task (one CPU), ``options.jobs`` in flight at a time."""
    ray = _import_ray()
    if options.ray_address is None:
        init = {"num_cpus": options.jobs}
    else:
        init = {"address": options.ray_address}
    # The worker processes get the thread limits in their environment before they start.
    ray.init(**init, runtime_env={"env_vars": thread_env(WORKER_THREADS)},
             include_dashboard=False, logging_level="WARNING")
    try:
        # No retries: a pick is deterministic, so a crash would only crash again.
        remote = ray.remote(num_cpus=1, max_retries=0)(run_task)
        pending = collections.deque(tasks)
        in_flight: dict = {}
        while pending or in_flight:
            while pending and len(in_flight) < options.jobs:
                task = pending.popleft()
                in_flight[remote.remote(task)] = (task, time.monotonic())
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=POLL_S)
            for ref in ready:
                task, start_s = in_flight.pop(ref)
                report(task, _ray_outcome(ray, ref, start_s))
            for ref, (task, start_s) in list(in_flight.items()):
                elapsed_s = time.monotonic() - start_s
                if elapsed_s > options.timeout_s:
                    ray.cancel(ref, force=True)  # kills the worker process running it
                    del in_flight[ref]
                    report(task, failed_outcome(
                        TIMED_OUT, f"still running after the {options.timeout_s:g} s timeout: "
                        "killed", elapsed_s,
                    ))
    finally:
        ray.shutdown()


def _ray_outcome(ray, ref, start_s: float) -> dict:
    try:
        return ray.get(ref)
    except ray.exceptions.RayError as error:  # the worker died (or Ray lost it)
        message = " ".join(str(error).split())[:500]
        return failed_outcome(
            CRASHED, f"{type(error).__name__}: {message}", time.monotonic() - start_s
        )


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``sweep`` subcommand's arguments."""
    parser.add_argument(
        "scenarios", nargs="+", metavar="SCENARIO",
        help="scenario files, or directories (every *.yaml in one, sorted)",
    )
    parser.add_argument("--jobs", type=int, default=1, help="picks at once (default: 1)")
    parser.add_argument(
        "--engine", default="local",
        help="local (default): worker processes on this machine; ray: one Ray task per pick",
    )
    parser.add_argument(
        "--ray-address", default=None, metavar="ADDR",
        help="join this running Ray cluster (default: start a local Ray with --jobs CPUs)",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("out/sweep"), metavar="DIR",
        help="output directory (default: out/sweep); each scene's outputs in DIR/scenes/<stem>/",
    )
    parser.add_argument(
        "--segmenter", default="fcn",
        help="fcn (default): the trained FCN; oracle: the renderer's labels (measurement only)",
    )
    add_look_around_argument(parser)
    parser.add_argument(
        "--timeout-s", type=float, default=900.0, metavar="S",
        help="kill a pick still running after S seconds of wall time (default: 900)",
    )
    parser.add_argument(
        "--max-sim-time", type=float, default=120.0, metavar="S",
        help="each pick's simulated time limit (default: 120)",
    )


def sweep_command(args: argparse.Namespace) -> int:
    """Handles ``shelfpick sweep``; returns 0 when the sweep ran (whatever the picks did)."""
    options = SweepOptions(
        out_dir=args.out,
        jobs=args.jobs,
        engine=args.engine,
        ray_address=args.ray_address,
        segmenter=args.segmenter,
        timeout_s=args.timeout_s,
        max_sim_time_s=args.max_sim_time,
        command=shlex.join(["shelfpick", *sys.argv[1:]]),
        look_around_mode=args.look_around,
    )
    sweep = run_sweep(args.scenarios, options)
    summary = sweep["summary"]
    success = summary["success"]
    low, high = success["wilson_95"]
    print(
        f"shelfpick sweep: {success['successes']}/{success['n']} picks succeeded "
        f"(95 % Wilson interval {low:.2f}-{high:.2f}); "
        f"{summary['believed_success_but_failed']['count']} believed done but failed; "
        f"{len(summary['bad_scenarios'])} bad scenario file(s) -> {options.out_dir}"
    )
    return 0
