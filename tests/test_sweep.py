"""``shelfpick sweep``: the plain statistics, the rows and summary, the report, and the engines
(local processes, local Ray) with a fast fake scene function instead of the real pick."""

import csv
import json
import math
import textwrap
from pathlib import Path

import pytest

from shelfpick.scenarios.cli import main
from shelfpick.scenarios.sweep import SweepOptions, find_scenarios, run_sweep
from shelfpick.scenarios.sweep_report import FILES
from shelfpick.scenarios.sweep_stats import (
    BAD_SCENARIO,
    ROW_KEYS,
    describe,
    percentile,
    scene_row,
    summarize,
    wilson_interval,
)

# The fake scene function, written into a module of its own in the test's tmp_path so the
# workers (spawned processes, Ray workers) import it in a blink, without this file's imports.
# Its result follows from the scenario's seed alone (as the real pick's does), so two engines
# must agree; the scene's name asks for a crash, a dying worker or a hang.
FAKE_MODULE = textwrap.dedent('''
    import json
    import os
    import re
    import time
    from pathlib import Path

    def fake_pick(task):
        name = Path(task.scenario_file).stem
        with open(Path(task.output_dir).parents[1] / "ran.log", "a") as log:
            log.write(name + "\\n")
        if "crash" in name:
            raise RuntimeError("fake crash in " + name)
        if "die" in name:
            os._exit(3)
        if "hang" in name:
            time.sleep(600)
        seed = int(re.search(r"random_seed: (\\d+)", Path(task.scenario_file).read_text())[1])
        success = seed % 3 != 0
        figures = {"box_iou": seed / 100, "volume_iou": seed / 200,
                   "centroid_error_m": seed / 1000}
        result = {
            "success": success,
            "failure_reason": "" if success else "grasp_failed",
            "failure_detail": "" if success else "fingers closed on nothing",
            "controller_believed_success": success or seed % 2 == 0,
            "final": figures,
            "final_shell": {key: value / 2 for key, value in figures.items()},
            "baseline_single_view": {**figures, "centroid_error_m": seed / 100, "view": seed % 12},
            "baseline_single_view_shell": {"box_iou": None, "volume_iou": None,
                                           "centroid_error_m": None, "view": None},
            "timings": {"total_wall_s": 1.0, "sim_time_s": 10.0 + seed},
            "env": {key: os.environ.get(key) for key in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")},
        }
        Path(task.output_dir).mkdir(parents=True, exist_ok=True)
        (Path(task.output_dir) / "result.json").write_text(json.dumps(result))
''')
# A fake that records the threads the worker gives a pick (the real pick passes them to the FCN).
THREADS_FAKE_MODULE = textwrap.dedent('''
    import json
    import os
    from pathlib import Path

    def threads_pick(task):
        result = {"success": True, "fcn_threads": task.num_threads,
                  "env": {key: os.environ.get(key) for key in ("OMP_NUM_THREADS",
                                                                "NUMBA_NUM_THREADS")}}
        Path(task.output_dir).mkdir(parents=True, exist_ok=True)
        (Path(task.output_dir) / "result.json").write_text(json.dumps(result))
''')
ITEMS = {
    "bin_H": "cherokee_easy_tee_shirt",
    "bin_G": "i_am_a_bunny_book",
    "bin_I": "dove_beauty_bar",
}


def scenario_text(seed: int, bin_name: str = "bin_H") -> str:
    item = ITEMS[bin_name]
    return (
        f"name: scene_{seed}\nrandom_seed: {seed}\ntarget: {{item: {item}, bin: {bin_name}}}\n"
        f"bin_contents:\n  {bin_name}: [{{name: {item}}}]\n"
    )


def write_scenes(folder: Path, scenes: dict[str, str]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in scenes.items():
        (folder / f"{name}.yaml").write_text(text)
    return folder


def fake_options(tmp_path: Path, out: Path, **overrides) -> SweepOptions:
    (tmp_path / "sweep_fake_scene.py").write_text(FAKE_MODULE)
    settings = {
        "out_dir": out,
        "jobs": 2,
        "scene_function": "sweep_fake_scene:fake_pick",
        "python_path": (str(tmp_path),),
        "show_progress": False,
        "timeout_s": 60.0,
    }
    settings.update(overrides)
    return SweepOptions(**settings)


def ran(out: Path) -> list[str]:
    log = out / "ran.log"
    return sorted(log.read_text().split()) if log.exists() else []


# --- plain statistics -----------------------------------------------------------------------


def test_wilson_interval_matches_known_values():
    low, high = wilson_interval(3, 16)
    assert low == pytest.approx(0.0659, abs=5e-4)
    assert high == pytest.approx(0.4301, abs=5e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(0.2775, abs=5e-4)
    low, high = wilson_interval(10, 10)
    assert high == 1.0 and low == pytest.approx(0.7225, abs=5e-4)
    # The interval narrows as the trials grow at the same rate.
    low, high = wilson_interval(30, 160)
    assert high - low < 0.4301 - 0.0659
    with pytest.raises(ValueError, match="5/3"):
        wilson_interval(5, 3)


def test_percentile_ignores_missing_values_and_interpolates():
    values = [None, 4.0, 1.0, float("nan"), 3.0, 2.0, float("inf")]
    assert percentile(values, 50) == pytest.approx(2.5)
    assert percentile(values, 90) == pytest.approx(3.7)
    assert percentile(values, 0) == 1.0 and percentile(values, 100) == 4.0
    assert percentile([None, float("nan")], 50) is None
    assert percentile([7.0], 90) == 7.0
    assert describe([None, 1.0, 3.0]) == {"n": 2, "median": 2.0, "p90": pytest.approx(2.8)}
    assert describe([]) == {"n": 0, "median": None, "p90": None}
    with pytest.raises(ValueError, match="101"):
        percentile([1.0], 101)


def test_scene_row_reads_an_older_result_with_what_it_has():
    scene = {"scene": "old", "scenario_file": "old.yaml", "scenario_sha256": "ab",
             "bin": "bin_G", "target": "i_am_a_bunny_book"}
    older = {"success": True, "failure_reason": "", "final": {"box_iou": 0.5,
             "volume_iou": float("nan"), "centroid_error_m": 0.004},
             "baseline_single_view": {"box_iou": 0.1, "view": 3}, "timings": {"sim_time_s": 30}}
    row = scene_row(scene, older, wall_s=None, reused=True)
    assert set(row) == set(ROW_KEYS)
    assert row["box_iou"] == 0.5 and row["volume_iou"] is None  # NaN is "not measured"
    assert row["shell_box_iou"] is None and row["single_view_shell_box_iou"] is None
    assert row["single_view_box_iou"] == 0.1 and row["single_view"] == 3
    assert row["controller_believed_success"] is None
    assert row["bin"] == "bin_G" and row["sim_time_s"] == 30.0 and row["wall_s"] is None


def test_summary_counts_failures_and_the_believed_but_failed_picks():
    def row(name, success, reason="", believed=None, error=None):
        scene = {"scene": name, "bin": "bin_H", "target": "x"}
        result = {"success": success, "failure_reason": reason,
                  "controller_believed_success": believed,
                  "final": {"centroid_error_m": error}, "timings": {"sim_time_s": 10.0}}
        return scene_row(scene, result, wall_s=2.0, reused=False)

    rows = [
        row("a", True, believed=True, error=0.004),
        row("b", False, "not_placed", believed=True, error=0.02),
        row("c", False, "grasp_failed", believed=False),
        row("d", False, "not_placed", believed=True),
        scene_row({"scene": "bad"}, {"failure_reason": BAD_SCENARIO}, None, reused=False),
    ]
    summary = summarize(rows, sweep_wall_s=5.0)
    assert summary["scenes"] == 5 and summary["picks"] == 4
    assert summary["bad_scenarios"] == ["bad"]
    assert summary["success"]["successes"] == 1 and summary["success"]["rate"] == 0.25
    assert summary["success"]["wilson_95"] == list(wilson_interval(1, 4))
    assert summary["failure_reasons"] == {"grasp_failed": 1, "not_placed": 2}
    assert summary["believed_success_but_failed"] == {"count": 2, "scenes": ["b", "d"]}
    error = summary["measures"]["final"]["centroid_error_m"]
    assert error["n"] == 2 and error["median"] == pytest.approx(0.012)
    assert summary["measures"]["final_shell"]["box_iou"]["n"] == 0
    assert summary["wall_s_per_pick"]["total"] == 8.0
    assert summary["sim_time_s_per_pick"]["median"] == 10.0
    # None of these results says which items left the shelf.
    assert summary["others_left_shelf"] == {"known": 0, "clean": 0, "scenes": []}


def test_summary_counts_the_picks_where_another_item_left_the_shelf():
    def row(name, left):
        result = {"success": not left, "outcome": {"items_left_shelf": left}}
        return scene_row({"scene": name}, result, wall_s=1.0, reused=False)

    rows = [row("a", []), row("b", ["rawlings_baseball"]), row("c", []),
            scene_row({"scene": "crash"}, {"failure_reason": "crashed"}, None, reused=False)]
    assert rows[1]["others_left_shelf"] == "rawlings_baseball"
    assert rows[3]["others_left_shelf"] is None
    assert summarize(rows)["others_left_shelf"] == {"known": 3, "clean": 2, "scenes": ["b"]}


# --- arguments ------------------------------------------------------------------------------


def test_find_scenarios_expands_directories_sorted(tmp_path):
    folder = write_scenes(tmp_path / "scenes", {"b": "x", "a": "x", "c": "x"})
    (folder / "notes.txt").write_text("not a scenario")
    single = write_scenes(tmp_path / "more", {"z": "x"}) / "z.yaml"
    assert [path.name for path in find_scenarios([folder, single])] == [
        "a.yaml", "b.yaml", "c.yaml", "z.yaml"
    ]
    with pytest.raises(ValueError, match="missing.yaml"):
        find_scenarios([tmp_path / "missing.yaml"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="empty"):
        find_scenarios([tmp_path / "empty"])
    write_scenes(tmp_path / "other", {"a": "x"})
    with pytest.raises(ValueError, match="two scenarios named 'a'"):
        find_scenarios([folder, tmp_path / "other"])


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        (["nowhere.yaml"], "nowhere.yaml"),
        (["{scene}", "--jobs", "0"], "--jobs must be an integer >= 1, got 0"),
        (["{scene}", "--engine", "slurm"], "'slurm'"),
        (["{scene}", "--segmenter", "psychic"], "'psychic'"),
        (["{scene}", "--ray-address", "10.0.0.1:6379"], "needs --engine ray"),
        (["{scene}", "--timeout-s", "0"], "--timeout-s must be > 0"),
    ],
)
def test_bad_arguments_exit_2_with_one_line_naming_the_value(tmp_path, capsys, arguments, named):
    scene = write_scenes(tmp_path, {"s": scenario_text(1)}) / "s.yaml"
    argv = ["sweep", *[arg.format(scene=scene) for arg in arguments], "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error.startswith("shelfpick: error:")
    assert named in error
    assert not (tmp_path / "o").exists()  # nothing ran


# --- the local engine -----------------------------------------------------------------------


def test_local_sweep_records_crashes_hangs_and_bad_files_and_goes_on(tmp_path):
    folder = write_scenes(tmp_path / "scenes", {
        "s1": scenario_text(1), "s3": scenario_text(3, "bin_G"), "s4": scenario_text(4, "bin_I"),
        "crash": scenario_text(5), "die": scenario_text(6), "hang": scenario_text(7),
        "bad": scenario_text(8).replace("cherokee_easy_tee_shirt", "crayola_24"),
    })
    out = tmp_path / "out"
    sweep = run_sweep([folder], fake_options(tmp_path, out, timeout_s=4.0))
    rows = {row["scene"]: row for row in sweep["rows"]}
    assert list(rows) == ["bad", "crash", "die", "hang", "s1", "s3", "s4"]  # sorted by name
    assert rows["bad"]["failure_reason"] == BAD_SCENARIO
    assert "unknown item 'crayola_24'" in rows["bad"]["failure_detail"]
    assert "bad.yaml" in rows["bad"]["failure_detail"]
    assert rows["crash"]["failure_reason"] == "crashed"
    assert rows["crash"]["failure_detail"] == "RuntimeError: fake crash in crash"
    assert rows["die"]["failure_reason"] == "crashed"
    assert "exit code 3" in rows["die"]["failure_detail"]
    assert rows["hang"]["failure_reason"] == "timed_out"
    assert rows["hang"]["wall_s"] == pytest.approx(4.0, abs=2.0)
    assert rows["crash"]["bin"] == "bin_H" and rows["s3"]["target"] == "i_am_a_bunny_book"
    # The fake's figures came through: seed 3 fails (grasp), seeds 1 and 4 succeed.
    assert [rows[name]["success"] for name in ("s1", "s3", "s4")] == [True, False, True]
    assert rows["s3"]["failure_reason"] == "grasp_failed"
    assert rows["s4"]["box_iou"] == pytest.approx(0.04)
    assert rows["s4"]["shell_centroid_error_m"] == pytest.approx(0.002)
    assert rows["s4"]["single_view"] == 4 and rows["s4"]["single_view_shell_box_iou"] is None
    assert rows["s1"]["sim_time_s"] == 11.0
    assert ran(out) == ["crash", "die", "hang", "s1", "s3", "s4"]  # never the bad file
    # The worker ran with one thread.
    stored = json.loads((out / "scenes" / "s1" / "result.json").read_text())
    assert stored["env"] == {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    summary = sweep["summary"]
    assert summary["picks"] == 6 and summary["success"]["successes"] == 2
    assert summary["failure_reasons"] == {"crashed": 2, "grasp_failed": 1, "timed_out": 1}
    assert summary["success_by_bin"]["bin_H"]["n"] == 4


def test_a_resumed_sweep_runs_only_the_missing_and_the_changed_scenes(tmp_path):
    folder = write_scenes(tmp_path / "scenes", {f"s{seed}": scenario_text(seed)
                                                for seed in (1, 2, 3, 4)})
    out = tmp_path / "out"
    first = run_sweep([folder], fake_options(tmp_path, out))
    assert ran(out) == ["s1", "s2", "s3", "s4"]
    (out / "ran.log").unlink()
    (out / "scenes" / "s2" / "result.json").unlink()
    with (folder / "s4.yaml").open("a") as file:
        file.write("# edited: another file content is another scene\n")
    second = run_sweep([folder], fake_options(tmp_path, out))
    assert ran(out) == ["s2", "s4"]
    assert [row["reused"] for row in second["rows"]] == [True, False, True, False]

    def comparable(row):
        return {key: value for key, value in row.items()
                if key not in ("reused", "scenario_sha256", "wall_s")}

    assert [comparable(row) for row in second["rows"]] == [
        comparable(row) for row in first["rows"]
    ]
    assert second["rows"][3]["scenario_sha256"] != first["rows"][3]["scenario_sha256"]
    assert second["summary"]["reused"] == 2
    # Both invocations are on record, with what each picked.
    assert [(run["picked"], run["reused"]) for run in second["invocations"]] == [(4, 0), (2, 2)]
    assert "earlier invocation 1" in (out / "sweep.md").read_text()


def test_local_worker_runs_each_pick_on_one_thread(tmp_path):
    (tmp_path / "threads_fake_scene.py").write_text(THREADS_FAKE_MODULE)
    folder = write_scenes(tmp_path / "scenes", {"s1": scenario_text(1)})
    options = fake_options(
        tmp_path, tmp_path / "out", scene_function="threads_fake_scene:threads_pick"
    )
    sweep = run_sweep([folder], options)
    assert sweep["rows"][0]["success"]
    stored = json.loads((tmp_path / "out" / "scenes" / "s1" / "result.json").read_text())
    assert stored["fcn_threads"] == 1
    assert stored["env"] == {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


def test_outputs_are_written_and_agree_with_the_rows(tmp_path):
    folder = write_scenes(tmp_path / "scenes", {
        "s1": scenario_text(1), "s2": scenario_text(2, "bin_G"), "s3": scenario_text(3),
        "s6": scenario_text(6, "bin_I"),
    })
    out = tmp_path / "out"
    sweep = run_sweep([folder], fake_options(tmp_path, out, command="shelfpick sweep x"))
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    for name in FILES[3:]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert json.loads((out / "sweep.json").read_text()) == sweep
    with (out / "sweep.csv").open() as file:
        table = list(csv.DictReader(file))
    assert list(table[0]) == list(ROW_KEYS)
    assert [row["scene"] for row in table] == ["s1", "s2", "s3", "s6"]
    assert [row["success"] for row in table] == ["True", "True", "False", "False"]
    # Seeds 3 and 6 fail; seed 6 is even, so the controller believed it done: the worst kind.
    assert sweep["summary"]["believed_success_but_failed"] == {"count": 1, "scenes": ["s6"]}
    text = (out / "sweep.md").read_text()
    low, high = wilson_interval(2, 4)
    assert f"2/4 = 50.0 % (95 % Wilson interval {100 * low:.1f} % - {100 * high:.1f} %)" in text
    assert "| controller believed done, plant says failed | 1: s6 " in text
    assert "`shelfpick sweep x`" in text
    median_mm = 1000 * percentile([0.001, 0.002, 0.003, 0.006], 50)
    assert f"{median_mm:.1f} mm" in text
    assert math.isclose(sweep["summary"]["measures"]["final"]["centroid_error_m"]["median"],
                        median_mm / 1000)


def test_a_sweep_of_only_bad_files_still_writes_its_report(tmp_path):
    folder = write_scenes(tmp_path / "scenes", {"bad": "name: [unclosed\n"})
    out = tmp_path / "out"
    sweep = run_sweep([folder], fake_options(tmp_path, out))
    assert sweep["rows"][0]["failure_reason"] == BAD_SCENARIO
    assert "bad.yaml" in sweep["rows"][0]["failure_detail"]
    success = sweep["summary"]["success"]
    assert success == {"n": 0, "successes": 0, "rate": None, "wilson_95": [0.0, 1.0]}
    assert ran(out) == []
    assert all((out / name).stat().st_size > 0 for name in FILES)
    assert "0/0 = n/a" in (out / "sweep.md").read_text()


# --- the Ray engine -------------------------------------------------------------------------


@pytest.fixture
def ray_stopped():
    ray = pytest.importorskip("ray")
    yield
    if ray.is_initialized():  # run_sweep shuts it down; this only guards a failed test
        ray.shutdown()


def test_ray_engine_gives_the_local_engine_s_rows(tmp_path, ray_stopped):
    import_ray = pytest.importorskip("ray")
    folder = write_scenes(tmp_path / "scenes", {
        "s1": scenario_text(1), "s2": scenario_text(2, "bin_G"), "s3": scenario_text(3),
        "crash": scenario_text(5), "die": scenario_text(6),
    })
    local = run_sweep([folder], fake_options(tmp_path, tmp_path / "local"))
    remote = run_sweep([folder], fake_options(tmp_path, tmp_path / "ray", engine="ray"))
    assert not import_ray.is_initialized()
    assert remote["engine"] == "ray"

    def comparable(row):
        # How a dead worker is told differs (an exit code here, Ray's error there).
        ignored = ("wall_s", "failure_detail") if row["scene"] == "die" else ("wall_s",)
        return {key: value for key, value in row.items() if key not in ignored}

    assert [comparable(row) for row in remote["rows"]] == [comparable(row) for row in local["rows"]]
    rows = {row["scene"]: row for row in remote["rows"]}
    assert rows["crash"]["failure_detail"] == "RuntimeError: fake crash in crash"
    assert rows["die"]["failure_reason"] == "crashed"
    assert "WorkerCrashedError" in rows["die"]["failure_detail"]
    stored = json.loads((tmp_path / "ray" / "scenes" / "s1" / "result.json").read_text())
    assert stored["env"] == {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


@pytest.mark.slow
def test_ray_engine_kills_a_pick_past_the_timeout(tmp_path, ray_stopped):
    folder = write_scenes(tmp_path / "scenes", {"s1": scenario_text(1), "hang": scenario_text(7)})
    out = tmp_path / "out"
    sweep = run_sweep([folder], fake_options(tmp_path, out, engine="ray", timeout_s=10.0))
    rows = {row["scene"]: row for row in sweep["rows"]}
    assert rows["hang"]["failure_reason"] == "timed_out"
    assert rows["hang"]["wall_s"] == pytest.approx(10.0, abs=3.0)
    assert rows["s1"]["success"]
