"""The PickingController from the grasp on, alone with fixed inputs: a grasp on the fitted model
that stops too wide backs out and tries the next candidate; the place check decides DONE."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from test_picking_controller import (
    TARGET_LABEL,
    Alone,
    dumbbell_points,
    map_with_an_item_on_the_dumbbell,
    no_look_config,
)

from shelfpick.models.humanoid import GRIPPER_OPEN_M
from shelfpick.perception.model_fit import ModelFit, model_primitive
from shelfpick.planning.look_around import LookAroundConfig
from shelfpick.systems.picking_controller import (
    BELIEVED_IN_TOTE,
    BELIEVED_OUTSIDE,
    DROPPED,
    GRASP_FAILED,
    PLACE_FAILED,
    PickMode,
)

DUMBBELL_DIMS = (0.155, 0.075, 0.065)


def dumbbell_fit(centroid_W) -> ModelFit:
    """The dumbbell's model where its voxels are: its long axis across the bin (world y)."""
    X_WModel = RigidTransform(RotationMatrix.MakeZRotation(np.pi / 2), centroid_W)
    return ModelFit(
        primitive=model_primitive("dumbbell", DUMBBELL_DIMS), X_WModel=X_WModel.GetAsMatrix4(),
        score=0.95, position_std_m=np.full(3, 0.002), yaw_std_deg=1.0, num_target_voxels=400,
        explained_fraction=0.9,
    )


def with_fit_and_tote(alone: Alone, fit, pixels_in_tote=None) -> Alone:
    context, controller = alone.context, alone.controller
    controller.GetInputPort("target_fit").FixValue(context, fit)
    controller.GetInputPort("obstacle_points_W").FixValue(context, np.zeros((0, 3)))
    if pixels_in_tote is not None:
        controller.GetInputPort("pixels_in_tote").FixValue(context, np.asarray(pixels_in_tote))
    return alone


def until_grasp(alone: Alone):
    """Runs the controller from the start until the fingers close on its first plan."""
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 15.0)
    assert memory.mode == PickMode.GRASP, memory.failure_detail
    return memory


@pytest.fixture(scope="module")
def dumbbell():
    points, centroid = dumbbell_points()
    return points, centroid, dumbbell_fit(centroid)


def test_a_grip_wider_than_the_fitted_item_backs_out_and_tries_the_next_candidate(dumbbell):
    points, centroid, fit = dumbbell
    alone = with_fit_and_tote(Alone(no_look_config(), points, centroid), fit)
    memory = until_grasp(alone)
    first = [c for c in memory.grasp_candidates if c["outcome"] == "planned"][0]
    width = memory.plan.grasp.item_width_m
    assert width == pytest.approx(first["item_width_m"], abs=1e-4)
    # The fingers stop 4 cm wider than the item: they hold something else.
    alone.set_fingers(memory.arm, (width + 0.04) / 2)
    memory = alone.advance_until({PickMode.PLAN_REACH, PickMode.LIFT, PickMode.FAILED}, 25.0)
    assert memory.mode == PickMode.PLAN_REACH
    assert memory.grasp_attempts[0]["candidate"] == first["name"]
    assert "hold something else" in memory.grasp_attempts[0]["result"]
    # The fingers open past where they stopped, so what they hold is let go in the bin.
    margin = alone.controller._config.release_margin_m
    assert memory.gripper.to_m == pytest.approx(min(GRIPPER_OPEN_M, (width + 0.04) / 2 + margin))
    assert memory.gripper.to_m > memory.plan.grasp.finger_open_m
    # Once the fingers are open, the hand first rises to the lift, the way it came down, then
    # backs out.
    failed_at = [t for t, line in memory.log if line.startswith("grasp failed")][-1]
    close_s = alone.controller._config.close_s
    assert memory.trajectory.start_time() == pytest.approx(failed_at + close_s)
    times = memory.trajectory.get_segment_times()
    np.testing.assert_allclose(memory.trajectory.value(times[1]).ravel(), memory.plan.q_lift)
    # It backs out, plans again without that candidate and grasps with another one.
    memory = alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 45.0)
    assert memory.mode == PickMode.GRASP, memory.failure_detail
    second = [c for c in memory.grasp_candidates if c["outcome"] == "planned"][0]
    assert second["name"] != first["name"]
    assert any(c["name"] == first["name"] and "not tried again" in c["outcome"]
               for c in memory.grasp_candidates)
    # That one closes on nothing: two attempts are the default budget, so the pick fails.
    alone.set_fingers(memory.arm, 0.001)
    memory = alone.advance_until({PickMode.FAILED, PickMode.LIFT}, 60.0)
    assert memory.failure_reason == GRASP_FAILED
    assert [a["candidate"] for a in memory.grasp_attempts] == [first["name"], second["name"]]


def test_fingers_that_touch_nothing_close_further_until_they_stop_on_the_item(dumbbell):
    points, centroid, fit = dumbbell
    alone = with_fit_and_tote(Alone(no_look_config(), points, centroid), fit)
    memory = until_grasp(alone)
    commanded_m = memory.plan.grasp.finger_closed_m
    squeeze_m = alone.controller._config.grasp.squeeze_m
    # The fingers reach their command: the item is narrower there than planned.
    alone.set_fingers(memory.arm, commanded_m)
    t_grasp = alone.context.get_time()
    while alone.context.get_time() < t_grasp + 5.0:
        alone.simulator.AdvanceTo(alone.context.get_time() + 0.05)
        memory = alone.controller.memory(alone.context)
        if memory.grasp_recloses:
            break
    assert memory.mode == PickMode.GRASP
    assert memory.grasp_recloses == 1
    assert memory.gripper.to_m == pytest.approx(max(0.0, commanded_m - squeeze_m))
    assert "they touch nothing; closing further" in memory.log[-1][1]
    # Closing further, they stop on the item short of the new command: it is held.
    alone.set_fingers(memory.arm, commanded_m - squeeze_m / 2)
    memory = alone.advance_until({PickMode.LIFT, PickMode.PLAN_REACH, PickMode.FAILED}, 30.0)
    assert memory.mode == PickMode.LIFT, memory.failure_detail
    assert memory.grasp_recloses == 1
    assert memory.grasp_attempts[-1]["result"] == "held, after closing further 1 time(s)"
    assert memory.grip_gap_m == pytest.approx(2 * commanded_m - squeeze_m)


def test_the_grip_is_judged_once_the_fingers_have_settled(dumbbell):
    points, centroid, fit = dumbbell
    alone = with_fit_and_tote(Alone(no_look_config(), points, centroid), fit)
    memory = until_grasp(alone)
    config = alone.controller._config
    held_m = memory.plan.grasp.item_width_m / 2
    # Still closing on an item that turns away: no judgement while a finger moves.
    alone.set_fingers(memory.arm, held_m, speed_mps=-0.01)
    t_judge = memory.phase_start_s + config.close_s + config.grip_check_s
    alone.simulator.AdvanceTo(t_judge + config.grip_settle_max_s / 2)
    assert alone.controller.memory(alone.context).mode == PickMode.GRASP
    # Settled where it holds: judged held.
    alone.set_fingers(memory.arm, held_m)
    memory = alone.advance_until({PickMode.LIFT, PickMode.PLAN_REACH, PickMode.FAILED}, 30.0)
    assert memory.mode == PickMode.LIFT
    assert memory.grasp_attempts[-1]["result"] == "held"


def test_fingers_that_never_settle_are_judged_after_the_longest_wait(dumbbell):
    points, centroid, fit = dumbbell
    alone = with_fit_and_tote(Alone(no_look_config(), points, centroid), fit)
    memory = until_grasp(alone)
    config = alone.controller._config
    alone.set_fingers(memory.arm, memory.plan.grasp.item_width_m / 2, speed_mps=-0.01)
    t_judge = memory.phase_start_s + config.close_s + config.grip_check_s
    memory = alone.advance_until({PickMode.LIFT, PickMode.PLAN_REACH, PickMode.FAILED}, 30.0)
    assert memory.mode == PickMode.LIFT
    assert memory.phase_start_s >= t_judge + config.grip_settle_max_s - 1e-6


def carry_to_release(alone: Alone, t_max: float):
    memory = until_grasp(alone)
    alone.set_fingers(memory.arm, memory.plan.grasp.item_width_m / 2)
    return alone.advance_until({PickMode.PLACE, PickMode.FAILED}, t_max)


@pytest.mark.parametrize(
    "pixels, vouches, mode, reason",
    [([600.0, 450.0, 5.0, 20.0], True, PickMode.DONE, ""),
     ([3.0, 0.0, -1.0, 0.0], True, PickMode.FAILED, PLACE_FAILED),
     # Most of what lies there is another item's.
     ([700.0, 0.0, 33.0, 500.0], True, PickMode.FAILED, PLACE_FAILED),
     # The target unnamed: the grip, as wide as the fitted dumbbell, vouches for it...
     ([700.0, 0.0, 33.0, 205.0], True, PickMode.DONE, ""),
     # ...unless the grip's word is not taken.
     ([700.0, 0.0, 33.0, 205.0], False, PickMode.FAILED, PLACE_FAILED)],
)
def test_the_place_check_decides_done(dumbbell, pixels, vouches, mode, reason):
    points, centroid, fit = dumbbell
    # One grasp in all: an empty tote is not tried again.
    config = no_look_config(max_grasp_attempts=1, place_check_grip_vouches=vouches)
    alone = with_fit_and_tote(Alone(config, points, centroid), fit, pixels)
    assert carry_to_release(alone, 40.0).mode == PickMode.PLACE
    memory = alone.advance_until({PickMode.DONE, PickMode.FAILED}, 70.0)
    assert memory.mode == mode and memory.failure_reason == reason
    assert memory.place_check["object_pixels"] == int(pixels[0])
    assert memory.place_check["by_grip"] == (mode == PickMode.DONE and pixels[1] == 0)
    assert any("place check: looking into the tote" in entry for _, entry in memory.log)


def test_an_item_that_lay_on_the_target_seen_in_the_tote_fails_the_place():
    points, centroid, label_map, on_top = map_with_an_item_on_the_dumbbell()
    config = no_look_config(max_grasp_attempts=1)
    alone = Alone(config, points, centroid, target_label=TARGET_LABEL)
    alone.controller.GetInputPort("map").FixValue(alone.context, label_map)
    # The tote holds the target and 300 pixels of the item that lay on it.
    alone.controller.GetInputPort("pixels_in_tote").FixValue(
        alone.context, np.array([900.0, 600.0, on_top, 300.0]))
    memory = carry_to_release(alone, 40.0)
    assert memory.mode == PickMode.PLACE and memory.resting_on_target["label"] == on_top
    memory = alone.advance_until({PickMode.DONE, PickMode.FAILED}, 70.0)
    assert memory.failure_reason == PLACE_FAILED
    assert "the item that lay on the target rode along" in memory.failure_detail
    assert memory.place_check["rode_along"]
    # The target was seen in the tote: the robot believes it is there, beside the other item.
    assert memory.believed_target_at() == BELIEVED_IN_TOTE


def test_an_empty_tote_without_a_slip_sends_the_robot_back_for_the_next_candidate(dumbbell):
    points, centroid, fit = dumbbell
    alone = with_fit_and_tote(Alone(no_look_config(), points, centroid), fit,
                              [0.0, 0.0, -1.0, 0.0])
    first = carry_to_release(alone, 40.0).grasp_attempts[0]["candidate"]
    memory = alone.advance_until({PickMode.PLAN_REACH, PickMode.DONE, PickMode.FAILED}, 70.0)
    assert memory.mode == PickMode.PLAN_REACH, memory.failure_detail
    assert "the item is not there" in memory.grasp_attempts[0]["result"]
    assert any("going back to try another grasp" in entry for _, entry in memory.log)
    # Back where the look-around ended, it plans without the candidate that delivered nothing.
    memory = alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 100.0)
    assert memory.mode == PickMode.GRASP, memory.failure_detail
    second = [c for c in memory.grasp_candidates if c["outcome"] == "planned"][0]
    assert second["name"] != first
    # That one delivers nothing too: two attempts are the budget.
    alone.set_fingers(memory.arm, memory.plan.grasp.item_width_m / 2)
    memory = alone.advance_until({PickMode.DONE, PickMode.FAILED}, 160.0)
    assert memory.failure_reason == PLACE_FAILED
    assert len(memory.grasp_attempts) == 2


def test_a_slip_on_the_way_is_judged_by_the_place_check(dumbbell):
    points, centroid, fit = dumbbell
    alone = with_fit_and_tote(Alone(no_look_config(), points, centroid), fit,
                              [0.0, 0.0, -1.0, 0.0])
    memory = carry_to_release(alone, 40.0)
    assert memory.mode == PickMode.PLACE
    alone.set_fingers(memory.arm, 0.001)  # it slipped out on the way
    memory = alone.advance_until({PickMode.DONE, PickMode.FAILED}, 70.0)
    # Nothing in the tote: dropped, with the slip and what the camera saw.
    assert memory.failure_reason == DROPPED
    assert "during PLACE" in memory.failure_detail and "head camera sees 0" in memory.failure_detail
    assert memory.believed_target_at() == BELIEVED_OUTSIDE


def test_a_hand_held_back_on_the_way_in_backs_out_instead_of_closing(dumbbell):
    # The arm never leaves where it stands (the shelf's lip holding it back, say): when the
    # approach ends the hand is far from the grasp, and the fingers must not close there.
    points, centroid, fit = dumbbell
    alone = with_fit_and_tote(Alone(no_look_config(), points, centroid, track=False), fit)
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.APPROACH, PickMode.FAILED}, 15.0)
    assert memory.mode == PickMode.APPROACH, memory.failure_detail
    end_s = memory.trajectory.end_time()
    first = [c for c in memory.grasp_candidates if c["outcome"] == "planned"][0]["name"]
    memory = alone.advance_until({PickMode.GRASP, PickMode.PLAN_REACH, PickMode.FAILED}, 60.0)
    assert memory.mode == PickMode.PLAN_REACH
    config = alone.controller._config
    assert alone.context.get_time() >= end_s + config.arrival_max_wait_s - 1e-6
    attempt = memory.grasp_attempts[0]
    assert attempt["candidate"] == first
    assert attempt["result"].startswith("approach blocked: the hand stopped")
    assert "something blocks the way in" in attempt["result"]
    # It backs out from where the hand stands, not from the grasp it was commanded to.
    np.testing.assert_allclose(memory.trajectory.value(memory.trajectory.start_time())[:, 0],
                               alone.q, atol=1e-9)


def test_a_blocked_approach_on_the_last_attempt_fails_the_grasp(dumbbell):
    points, centroid, fit = dumbbell
    config = no_look_config(max_grasp_attempts=1)
    alone = with_fit_and_tote(Alone(config, points, centroid, track=False), fit)
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 60.0)
    assert memory.mode == PickMode.FAILED and memory.failure_reason == GRASP_FAILED
    assert "short of the grasp" in memory.failure_detail



@pytest.mark.parametrize("max_relooks, look_arounds", [(1, 2), (0, 1)])
def test_a_hand_that_touched_the_bin_looks_around_again_before_the_next_plan(
    dumbbell, max_relooks, look_arounds
):
    # Held back on the way in (track=False), the hand pushed whatever held it: the map no longer
    # shows where that is, so the robot looks again (once) before it plans the next candidate.
    points, centroid, fit = dumbbell
    look = LookAroundConfig(standing_heights_lowered_m=[0.0], head_pitch_offsets_deg=[0, 15],
                            settle_before_view_s=0.1)
    config = no_look_config(capture_s=0.2, max_relooks=max_relooks)
    alone = with_fit_and_tote(
        Alone(config, points, centroid, look_around=look, track=False), fit
    )
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.FAILED}, 90.0)
    assert memory.failure_reason == GRASP_FAILED
    assert [a["result"][:16] for a in memory.grasp_attempts] == ["approach blocked"] * 2
    entries = [entry for _, entry in memory.log]
    assert entries.count("LOOK_AROUND") == look_arounds
    assert memory.relooks_used == look_arounds - 1
    # The map fusion starts a new map for the look-around again.
    epoch = alone.controller.GetOutputPort("map_epoch").Eval(alone.context)[0]
    assert epoch == look_arounds - 1
    again = [i for i, entry in enumerate(entries) if "looking around again" in entry]
    assert len(again) == look_arounds - 1
    if again:
        # After the first attempt's back-out, before the second plan.
        plans = [i for i, entry in enumerate(entries) if entry.startswith("plan: ")]
        assert plans[0] < again[0] < plans[1]
