"""Tests of the APC 2016 pick task: the task file's parser and its checks, the generator, the
scoring table, the output file, the order planner and ``shelfpick order``."""

import json

import numpy as np
import pytest

from shelfpick.models.catalog import item_names
from shelfpick.models.shelf import BIN_NAMES
from shelfpick.planning.order_plan import OrderPlanConfig, plan_order, row_of
from shelfpick.scenarios.apc_score import (
    IN_BIN,
    IN_TOTE,
    OUTSIDE,
    ItemEnd,
    TargetTry,
    apc_output,
    score_task,
    target_points,
)
from shelfpick.scenarios.apc_task import (
    TaskFileError,
    generate_task,
    load_task,
    parse_task,
    write_generated_tasks,
)
from shelfpick.scenarios.cli import main

BOOK, BALL, CUP = "laugh_out_loud_joke_book", "rawlings_baseball", "rolodex_jumbo_pencil_cup"


def small_task() -> dict:
    return {
        "bin_contents": {"bin_A": [BOOK], "bin_H": [BALL, CUP, BOOK], "bin_K": [CUP]},
        "work_order": [{"bin": "bin_H", "item": BALL}, {"bin": "bin_K", "item": CUP}],
    }


def test_a_valid_task_is_read_with_its_contents_and_order():
    task = parse_task(small_task())
    assert task.items_in_bin("bin_H") == 3 and task.items_in_bin("bin_B") == 0
    assert [(e.bin, e.item) for e in task.work_order] == [("bin_H", BALL), ("bin_K", CUP)]
    assert parse_task(task.as_json()) == task


@pytest.mark.parametrize("edit, message", [
    (lambda t: t["bin_contents"]["bin_H"].append("golden_retriever"),
     r"bin_contents.bin_H\[3\]: unknown item 'golden_retriever'"),
    (lambda t: t["bin_contents"].update(bin_Z=[BOOK]), r"unknown bin 'bin_Z'"),
    (lambda t: t["bin_contents"].update(bin_B=[BOOK] * 11),
     r"bin_contents.bin_B holds 11 items, over a bin's capacity of 10"),
    (lambda t: t["work_order"].append({"bin": "bin_A", "item": BALL}),
     r"work_order\[2\]: 'rawlings_baseball' is not in bin_A \(it holds laugh_out_loud_joke_book\)"),
    (lambda t: t["work_order"].append({"bin": "bin_H", "item": CUP}),
     r"work_order\[2\]: a second target in bin_H \(work_order\[0\] is the first"),
    (lambda t: t["work_order"].append({"bin": "bin_C", "item": BOOK}),
     r"work_order\[2\]: bin 'bin_C' is not in bin_contents"),
    (lambda t: t["work_order"].append({"bin": "bin_A"}), r"work_order\[2\] must be"),
    (lambda t: t.pop("work_order"), r"exactly the keys bin_contents and work_order"),
])
def test_a_bad_task_is_rejected_naming_the_entry(edit, message):
    data = small_task()
    edit(data)
    with pytest.raises(TaskFileError, match=message):
        parse_task(data, "task.json")


def test_a_file_that_is_not_json_is_rejected(tmp_path):
    path = tmp_path / "task.json"
    path.write_text("{not json")
    with pytest.raises(TaskFileError, match="not JSON"):
        load_task(path)


def test_generated_tasks_are_valid_and_drawn_like_the_challenge(tmp_path):
    paths = write_generated_tasks(tmp_path, 3, seed=7)
    assert [p.name for p in paths] == ["task_000.json", "task_001.json", "task_002.json"]
    for path in paths:
        task = load_task(path)  # the checks pass
        assert sorted(task.bin_contents) == sorted(BIN_NAMES)
        assert all(1 <= len(items) <= 8 for items in task.bin_contents.values())
        assert [e.bin for e in task.work_order] == list(BIN_NAMES)
    # A task depends only on the seed and its index.
    again = generate_task(np.random.default_rng([7, 1]))
    assert again == load_task(paths[1])
    assert generate_task(np.random.default_rng([8, 1])) != again
    with pytest.raises(ValueError, match="--generate must be >= 1, got 0"):
        write_generated_tasks(tmp_path, 0, seed=7)


@pytest.mark.parametrize("items, points", [(1, 10), (2, 10), (3, 15), (4, 15), (5, 20), (8, 20)])
def test_the_points_of_a_target_follow_its_bins_count(items, points):
    assert target_points(items) == points


def test_the_score_counts_targets_moved_and_every_penalty():
    task = parse_task(small_task())
    ends = [
        ItemEnd(BALL, "bin_H", IN_TOTE),  # the bin_H target: 15 points
        ItemEnd(BOOK, "bin_H", IN_TOTE),  # came along: -12
        ItemEnd(CUP, "bin_H", IN_BIN, sticking_out_m=0.03),  # left sticking out: -5
        ItemEnd(CUP, "bin_K", OUTSIDE),  # the bin_K target, dropped: 0 and -5
        ItemEnd(BOOK, "bin_A", IN_BIN, sticking_out_m=0.005),  # within 1 cm: no penalty
    ]
    tries = [TargetTry("bin_H", BALL, 41.0, ""), TargetTry("bin_K", CUP, 38.5, "dropped")]
    score = score_task(task, ends, tries)
    assert [t["points"] for t in score["targets"]] == [15, 0]
    assert score["targets"][1]["failure_reason"] == "dropped"
    assert sorted(p["points"] for p in score["penalties"]) == [-12, -5, -5]
    assert score["total"] == 15 - 12 - 5 - 5
    # An entry the run never reached is reported as such.
    untried = score_task(task, ends, tries[:1])
    assert untried["targets"][1]["failure_reason"] == "not_tried"


def test_the_output_file_is_what_the_robot_believes():
    task = parse_task(small_task())
    tries = [TargetTry("bin_H", BALL, 41.0, ""),
             TargetTry("bin_K", CUP, 38.5, "dropped", believed_at="outside")]
    output = apc_output(task, tries)
    assert output["tote_contents"] == [BALL]
    assert output["bin_contents"]["bin_H"] == [CUP, BOOK]
    # The robot felt the cup slip out on the way: it is in neither its bin nor the tote.
    assert output["bin_contents"]["bin_K"] == []
    # Felt slipping while lifting, it fell back into its bin.
    lifted = apc_output(task, [TargetTry("bin_K", CUP, 30.0, "dropped", believed_at="bin")])
    assert lifted["bin_contents"]["bin_K"] == [CUP] and lifted["tote_contents"] == []
    with pytest.raises(ValueError, match="believed_at.*'shelf'"):
        TargetTry("bin_K", CUP, 30.0, "dropped", believed_at="shelf")
    # A target it failed to grasp stays in its bin.
    kept = apc_output(task, [TargetTry("bin_K", CUP, 20.0, "grasp_failed")])
    assert kept["bin_contents"]["bin_K"] == [CUP] and kept["tote_contents"] == []
    # The book that lay on the ball, seen in the tote beside it: both leave bin_H.
    along = apc_output(task, [TargetTry("bin_H", BALL, 41.0, "place_failed", believed_at="tote",
                                        rode_along=BOOK)])
    assert along["tote_contents"] == [BALL, BOOK] and along["bin_contents"]["bin_H"] == [CUP]


def test_the_order_picks_the_most_expected_points_per_second_first():
    targets = [("bin_A", BOOK, 1, 10),  # the top row: the least chance, last
               ("bin_J", CUP, 1, 10),
               ("bin_K", BALL, 6, 20),
               ("bin_E", BOOK, 3, 15)]
    order = plan_order(targets)
    # bin_J: 10 points x 0.4 in 45 s; bin_K: 20 x (0.4 - 5 x 0.03) in 45 + 5 x 3 s; bin_E:
    # 15 x (0.3 - 2 x 0.03) in 51 s.
    assert [p.bin for p in order] == ["bin_J", "bin_K", "bin_E", "bin_A"]
    assert order[0].points_per_s == pytest.approx(10 * 0.4 / 45)
    assert order[1].points_per_s == pytest.approx(20 * 0.25 / 60)
    assert order[-1].success == pytest.approx(0.15)
    # A row with chance 0 is not servable: its targets keep chance 0 however few items.
    closed = plan_order(targets, OrderPlanConfig(row_success=[0.0, 0.3, 0.4, 0.4]))
    assert closed[-1].bin == "bin_A" and closed[-1].success == 0.0
    assert order[0].points_per_s > order[1].points_per_s > order[2].points_per_s
    assert row_of("bin_A") == 0 and row_of("bin_L") == 3
    with pytest.raises(ValueError, match=r"row_success must be 4 chances"):
        plan_order(targets, OrderPlanConfig(row_success=[0.5, 0.5]))


def test_the_order_command_generates_and_plans(tmp_path, capsys):
    assert main(["order", "--generate", "2", "--seed", "3", "--out", str(tmp_path)]) == 0
    out = tmp_path / "plan"
    assert main(["order", str(tmp_path / "task_000.json"), "--out", str(out), "--plan-only"]) == 0
    plan = json.loads((out / "plan.json").read_text())
    assert len(plan["order"]) == 12
    assert {t["item"] for t in plan["order"]} <= set(item_names())
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"bin_contents": {"bin_A": ["nothing_like_it"]}, "work_order": []}))
    assert main(["order", str(bad)]) == 2
    assert "unknown item 'nothing_like_it'" in capsys.readouterr().err
