"""Tests of a work order in one world: where items ended, the output file's check, the order's
scenarios, and (slow) two targets picked one after the other."""

import json

import numpy as np
import pytest
from pydrake.math import RigidTransform

from shelfpick.models.items import item_half_extents_m
from shelfpick.models.scene_config import OrderedPlace
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.planning.order_plan import OrderPlanConfig
from shelfpick.scenarios.apc_score import IN_BIN, IN_TOTE, OUTSIDE, TargetTry, apc_output
from shelfpick.scenarios.apc_task import TaskFileError, generate_task, parse_task
from shelfpick.scenarios.measurement import inside_tote
from shelfpick.scenarios.order_measurement import (
    item_ends,
    output_mismatches,
    plant_output,
)
from shelfpick.scenarios.order_runner import (
    NOT_SERVABLE,
    OrderOptions,
    drop_poses,
    order_scenario,
    order_table,
    rode_along_item,
    run_order,
)
from shelfpick.scenarios.pipeline import make_station

BALL, BOOK, CUP = "rawlings_baseball", "laugh_out_loud_joke_book", "rolodex_jumbo_pencil_cup"


def small_task():
    return parse_task({
        "bin_contents": {"bin_H": [BALL, CUP], "bin_K": [BOOK], "bin_B": [CUP]},
        "work_order": [{"bin": "bin_H", "item": BALL}, {"bin": "bin_K", "item": BOOK},
                       {"bin": "bin_B", "item": CUP}],
    })


@pytest.fixture(scope="module")
def station_and_scenario():
    task = small_task()
    scenario = order_scenario(task, "bin_H", BALL, drop_poses(task, 0))
    scenario.camera.width, scenario.camera.height = 16, 12
    return make_station(scenario), scenario


def test_the_order_scenario_holds_the_whole_shelf_and_its_target(station_and_scenario):
    _, scenario = station_and_scenario
    contents = {name: [p.name for p in items] for name, items in scenario.bin_contents.items()}
    assert contents == {"bin_B": [CUP], "bin_H": [BALL, CUP], "bin_K": [BOOK]}
    assert (scenario.target.item, scenario.target.bin) == (BALL, "bin_H")
    assert scenario.target.contents_listed
    # Each bin's drop poses come from the seed and the bin alone.
    poses = drop_poses(small_task(), 0)
    assert _poses(poses) == _poses(scenario.bin_contents)
    assert _poses(drop_poses(small_task(), 1)) != _poses(poses)
    fewer = parse_task({"bin_contents": {"bin_H": [BALL, CUP]},
                        "work_order": [{"bin": "bin_H", "item": BALL}]})
    assert _poses(drop_poses(fewer, 0))["bin_H"] == _poses(poses)["bin_H"]


def _poses(contents):
    return {name: [p.X_BinItem.GetDeterministicValue().GetAsMatrix4().round(9).tolist()
                   for p in items] for name, items in contents.items()}


def test_item_ends_tell_tote_bin_sticking_out_and_floor(station_and_scenario):
    station, scenario = station_and_scenario
    context = station.diagram.CreateDefaultContext()
    plant, plant_context = station.plant, station.plant_context(context)
    ends = item_ends(station, plant_context, scenario.ordered_place)
    assert {end.where for end in ends.values()} == {IN_BIN}
    assert {(end.item, end.bin) for end in ends.values()} == {
        (BALL, "bin_H"), (CUP, "bin_H"), (BOOK, "bin_K"), (CUP, "bin_B")}
    ball = station.item_instance_name(BALL, "bin_H")
    book = station.item_instance_name(BOOK, "bin_K")
    cup = station.item_instance_name(CUP, "bin_B")
    place = scenario.ordered_place
    p_tote = np.asarray(place.p_WToteBottom_m) + [0.0, 0.0, 0.05]
    plant.SetFreeBodyPose(plant_context, station.item_body(ball), RigidTransform(p_tote))
    plant.SetFreeBodyPose(plant_context, station.item_body(cup),
                          RigidTransform([0.9, 0.3, 0.05]))  # on the floor
    # The book with its center 2 cm behind bin_K's front: its half length pokes out past it.
    box = bin_inner_box_W("bin_K", station.X_WShelf)
    p_front = box.X_ShelfBin.multiply([box.half_size_m[0] - 0.02, 0.0, -box.half_size_m[2] + 0.02])
    plant.SetFreeBodyPose(plant_context, station.item_body(book), RigidTransform(p_front))
    ends = item_ends(station, plant_context, place)
    assert ends[ball].where == IN_TOTE and ends[cup].where == OUTSIDE
    assert ends[book].where == IN_BIN and ends[book].bin == "bin_K"
    assert ends[book].sticking_out_m > 0.05
    truth = plant_output(small_task(), ends)
    assert truth["tote_contents"] == [BALL]
    assert sorted(truth["bin_contents"]["bin_H"]) == [CUP] and truth["bin_contents"]["bin_B"] == []


def test_the_tote_holds_an_item_resting_on_a_full_tote_not_one_held_above_it():
    place = OrderedPlace()
    bottom = np.asarray(place.p_WToteBottom_m)
    rim_z = bottom[2] + place.size_m[2]
    half_z = item_half_extents_m(BOOK)[2]
    assert inside_tote(BOOK, RigidTransform(bottom + [0.0, 0.0, 0.05]), place)
    # Lying flat on a pile that reaches 4 cm above the rim: its bottom is within the allowance.
    on_pile = RigidTransform(bottom + [0.0, 0.0, rim_z - bottom[2] + 0.04 + half_z])
    assert inside_tote(BOOK, on_pile, place)
    # The same height beside the tote, and held 10 cm above the rim, are not in it.
    assert not inside_tote(BOOK, RigidTransform(on_pile.translation() + [0.0, 0.3, 0.0]), place)
    held = RigidTransform(bottom + [0.0, 0.0, rim_z - bottom[2] + 0.10 + half_z])
    assert not inside_tote(BOOK, held, place)
    # Below the tote's floor (fallen through, on the pedestal side) is not in it.
    assert not inside_tote(BOOK, RigidTransform(bottom - [0.0, 0.0, 0.05]), place)


def test_the_output_file_is_checked_against_the_plant():
    task = small_task()
    believed = apc_output(task, [TargetTry("bin_H", BALL, 40.0, "")])
    truth = {"bin_contents": {"bin_H": [CUP], "bin_K": [BOOK], "bin_B": [CUP]},
             "tote_contents": [BALL]}
    assert output_mismatches(believed, truth) == []
    # The robot believes the ball is in the tote; the plant holds it still in bin_H.
    wrong = {"bin_contents": {"bin_H": [BALL, CUP], "bin_K": [BOOK], "bin_B": [CUP]},
             "tote_contents": []}
    mismatches = output_mismatches(believed, wrong)
    assert len(mismatches) == 2
    assert mismatches[0].startswith("tote_contents: the output lists ['rawlings_baseball']")
    assert "omits ['rawlings_baseball']" in mismatches[1]


def test_a_bin_whose_items_cannot_lie_side_by_side_is_rejected_and_never_drawn():
    big = ["scotch_bubble_mailer", "hanes_tube_socks", "peva_shower_curtain_liner"]
    with pytest.raises(TaskFileError, match=r"bin_contents.bin_E: too many items for a bin: "
                                            r"their footprints cover"):
        parse_task({"bin_contents": {"bin_E": big}, "work_order": []})
    for index in range(20):
        # Every generated task passes the check (parse_task runs it on each bin).
        parse_task(generate_task(np.random.default_rng([7, index])).as_json())


def test_the_order_options_name_a_bad_value():
    with pytest.raises(ValueError, match=r"--time-limit-s must be > 0, got -1"):
        OrderOptions(time_limit_s=-1).validate()
    with pytest.raises(ValueError, match=r"min_target_s \(200.0\) must be <= max_target_s"):
        OrderOptions(min_target_s=200.0).validate()


def test_the_result_table_lists_each_try_then_the_penalties_and_the_total():
    score = {
        "targets": [
            {"bin": "bin_H", "item": BALL, "points": 15, "time_s": 50.0, "failure_reason": ""},
            {"bin": "bin_B", "item": CUP, "points": 0, "time_s": None,
             "failure_reason": NOT_SERVABLE},
        ],
        "penalties": [{"item": BOOK, "start_bin": "bin_K", "points": -5,
                       "reason": "dropped outside the bins and the tote"}],
        "total": 10,
        "sim_time_s": 120.0,
        "tries": [
            {"order_index": 1, "bin": "bin_H", "item": BALL, "retry_of": None, "start_s": 0.0,
             "time_s": 60.0, "believed_failure_reason": "grasp_failed"},
            {"order_index": 2, "bin": "bin_B", "item": CUP, "retry_of": None, "start_s": None,
             "time_s": None, "believed_failure_reason": NOT_SERVABLE},
            {"order_index": 3, "bin": "bin_H", "item": BALL, "retry_of": 1, "start_s": 60.0,
             "time_s": 50.0, "believed_failure_reason": ""},
        ],
    }
    lines = order_table(score).splitlines()
    assert lines[2] == f"| 1 | bin_H | {BALL} |  | 60.0 | grasp_failed |"
    assert lines[3] == f"| 2 | bin_B | {CUP} | 0 |  | not_servable |"
    assert lines[4] == f"| 3 | bin_H | {BALL} (again, #1) | 15 | 50.0 |  |"
    assert lines[5].endswith("| -5 | | penalty: dropped outside the bins and the tote |")
    assert lines[6] == "| | | **total** | **10** | 120.0 | |"


@pytest.mark.slow
def test_two_targets_are_picked_one_after_the_other_in_one_world(tmp_path):
    task = parse_task({
        "bin_contents": {"bin_G": ["crayola_24_ct"],
                         "bin_J": ["expo_dry_erase_board_eraser", BALL],
                         "bin_B": ["dove_beauty_bar"]},
        "work_order": [{"bin": "bin_G", "item": "crayola_24_ct"},
                       {"bin": "bin_J", "item": "expo_dry_erase_board_eraser"},
                       {"bin": "bin_B", "item": "dove_beauty_bar"}],
    })
    # The top row closed (chance 0): bin_B's target is not tried, which keeps the test short.
    options = OrderOptions(output_dir=tmp_path, seed=1, show_progress=False, fcn_threads=1,
                           plan=OrderPlanConfig(row_success=[0.0, 0.3, 0.4, 0.4]))
    score = run_order(task, options)
    tries = score["tries"]
    assert [t["bin"] for t in tries] == ["bin_G", "bin_J", "bin_B"]
    # The second pick goes on from the first's world and time, walking back to its stance.
    assert tries[1]["start_s"] == pytest.approx(tries[0]["start_s"] + tries[0]["time_s"])
    assert tries[0]["walked_to_stance_from"] is None
    assert tries[1]["walked_to_stance_from"] is not None
    assert tries[2]["believed_failure_reason"] == NOT_SERVABLE and tries[2]["folder"] == ""
    assert score["sim_time_s"] <= options.time_limit_s
    # The score is the plant's, the output file the robot's; the run checks one against the
    # other, and its files hold the same.
    for target, entry in zip(score["targets"][:2], tries[:2], strict=True):
        assert (target["points"] > 0) == bool(entry["plant_success"])
    assert score["output_matches_plant"] == (score["output_mismatches"] == [])
    assert json.loads((tmp_path / "score.json").read_text())["total"] == score["total"]
    output = json.loads((tmp_path / "apc_output.json").read_text())
    assert set(output) == {"bin_contents", "tote_contents"}
    assert (tmp_path / "order.md").read_text().count("\n") == 2 + 3 + len(score["penalties"]) + 1
    assert (tmp_path / "01_bin_G_crayola_24_ct" / "result.json").is_file()


def test_the_item_that_rode_along_is_named_from_the_place_check():
    check = {"rode_along": True, "rode_along_label": 29}
    assert rode_along_item({"place_check": check}) == "rawlings_baseball"
    assert rode_along_item({"place_check": {**check, "rode_along": False}}) == ""
    assert rode_along_item({"place_check": None}) == ""
