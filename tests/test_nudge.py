"""Tests of the nudge away from a side wall: where it presses, how far it drags, when it is not
tried, and that the reach IK finds a press and a drag that moves the fingertips as planned."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from test_pick_hold_handlers import with_fit_and_tote
from test_picking_controller import Alone, box_points, no_look_config

from shelfpick.models.humanoid import add_humanoid, nominal_positions
from shelfpick.models.scene_config import OrderedPlace
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.perception.model_fit import ModelFit, model_primitive
from shelfpick.planning.grasp_layout import TargetBox
from shelfpick.planning.nudge import (
    NOT_BY_A_WALL,
    NudgeConfig,
    fingertip_low_point_Tool,
    plan_nudge,
    plan_nudge_reach,
)
from shelfpick.planning.reach import build_planning_model
from shelfpick.systems.pick_memory import PickMode

BIN = "bin_I"
STANCE = (1.15, 0.0, np.pi)
SIZE = np.array([0.07, 0.07, 0.04])


def item_by_wall(gap_m: float, size_m=SIZE, side: float = -1.0, yaw_deg: float = 0.0):
    """A box on bin_I's floor ``gap_m`` from its ``side`` wall (bin y), in the middle of its
    depth."""
    box = bin_inner_box_W(BIN, RigidTransform())
    half = box.half_size_m
    y = side * (half[1] - gap_m - size_m[1] / 2)
    p_Bin = np.array([0.0, y, -half[2] + size_m[2] / 2])
    X_BinItem = RigidTransform(RotationMatrix.MakeZRotation(np.radians(yaw_deg)), p_Bin)
    return TargetBox(box.X_ShelfBin @ X_BinItem, np.asarray(size_m)), box


def test_an_item_by_the_wall_is_pressed_on_its_top_and_dragged_toward_the_middle():
    target, box = item_by_wall(0.006)
    plans = plan_nudge(target, RigidTransform(), BIN, None)
    assert isinstance(plans, list) and len(plans) == len(NudgeConfig().pitches_deg)
    config = NudgeConfig()
    for plan in plans:
        assert plan.wall_side == "-y" and plan.wall_gap_m == pytest.approx(0.006, abs=1e-6)
        # Away from the -y wall, until the gap is wall_gap_m.
        shift_Bin = box.X_ShelfBin.rotation().inverse() @ plan.shift_W
        assert shift_Bin[1] == pytest.approx(config.wall_gap_m - 0.006, abs=1e-6)
        assert shift_Bin[0] == pytest.approx(0.0) and shift_Bin[2] == pytest.approx(0.0)
        # The fingertips' lowest edge presses press_depth_m into the item's top, over its top.
        X_WTool = plan.press.X_WToolGrasp
        low_W = X_WTool @ fingertip_low_point_Tool()
        top_z = target.X_WItem.translation()[2] + SIZE[2] / 2
        assert low_W[2] == pytest.approx(top_z - config.press_depth_m, abs=1e-6)
        p_Item = target.X_WItem.inverse() @ low_W
        assert np.all(np.abs(p_Item[:2]) <= SIZE[:2] / 2)
        # The fingertips come in above the item and over the lip; the fingers are closed.
        assert plan.press.p_WToolAbove[2] > X_WTool.translation()[2]
        assert plan.press.finger_open_m == 0.0 and plan.press.finger_closed_m == 0.0
    record = plans[0].record()
    assert record["wall_side"] == "-y" and len(record["shift_W_m"]) == 3


def test_an_item_by_the_plus_wall_is_dragged_the_other_way():
    target, box = item_by_wall(0.01, side=1.0)
    (plan, *_) = plan_nudge(target, RigidTransform(), BIN, None)
    shift_Bin = box.X_ShelfBin.rotation().inverse() @ plan.shift_W
    assert plan.wall_side == "+y" and shift_Bin[1] < 0


def test_no_nudge_for_an_item_with_room_a_heavy_one_or_a_standing_book():
    in_middle, _ = item_by_wall(0.08)
    assert plan_nudge(in_middle, RigidTransform(), BIN, None) == NOT_BY_A_WALL
    by_wall, _ = item_by_wall(0.006)
    heavy = plan_nudge(by_wall, RigidTransform(), BIN, None, item_mass_kg=1.4)
    assert isinstance(heavy, str) and "1.40 kg" in heavy and "too heavy" in heavy
    # A book standing on its spine: its top is 10 mm wide, too narrow to press on.
    book, _ = item_by_wall(0.006, size_m=np.array([0.195, 0.01, 0.11]))
    refusal = plan_nudge(book, RigidTransform(), BIN, None)
    assert isinstance(refusal, str) and "cannot press" in refusal


def test_an_item_where_it_would_go_is_pushed_along_or_refuses_the_nudge():
    target, box = item_by_wall(0.006)
    # Another item's voxels right beside it, toward the bin's middle.
    p_Bin = (box.X_ShelfBin.inverse() @ target.X_WItem).translation()
    beside_Bin = np.array([[p_Bin[0] + dx, p_Bin[1] + SIZE[1] / 2 + 0.012, p_Bin[2] + dz]
                           for dx in (-0.02, 0.0, 0.02) for dz in (-0.01, 0.0, 0.01)])
    beside_W = box.X_ShelfBin.multiply(beside_Bin.T).T
    strict = NudgeConfig(push_neighbours=False)
    refusal = plan_nudge(target, RigidTransform(), BIN, beside_W, strict)
    assert isinstance(refusal, str) and "9 voxels of another item" in refusal
    (pushing, *_) = plan_nudge(target, RigidTransform(), BIN, beside_W)
    assert pushing.pushed_voxels == 9


def test_an_item_in_the_hands_way_in_refuses_the_nudge():
    target, box = item_by_wall(0.006)
    p_Bin = (box.X_ShelfBin.inverse() @ target.X_WItem).translation()
    # A tall item in front of it, between it and the opening, in the fingertips' way.
    front_Bin = np.array([[x, p_Bin[1], z] for x in np.linspace(0.08, 0.12, 5)
                          for z in np.linspace(-0.09, 0.0, 10)])
    refusal = plan_nudge(target, RigidTransform(), BIN,
                         box.X_ShelfBin.multiply(front_Bin.T).T)
    assert isinstance(refusal, str) and "in the hand's way in" in refusal


def test_the_config_names_a_bad_field():
    with pytest.raises(ValueError, match=r"nudge.pitches_deg must be .* got \[5.0\]"):
        NudgeConfig(pitches_deg=[5.0]).validate("nudge")
    with pytest.raises(ValueError, match=r"NudgeConfig.max_shift_m must be >= min_shift_m"):
        NudgeConfig(max_shift_m=0.01).validate()
    with pytest.raises(ValueError, match=r"NudgeConfig.drag_waypoints must be >= 1, got 0"):
        NudgeConfig(drag_waypoints=0).validate()


def test_the_reach_presses_and_drags_the_fingertips_as_planned():
    target, _ = item_by_wall(0.006)
    plans = plan_nudge(target, RigidTransform(), BIN, None)
    plant = MultibodyPlant(0.0)
    humanoid = add_humanoid(plant)
    plant.Finalize()
    q = nominal_positions(plant, humanoid, STANCE)
    base = [plant.GetJointByName(name, humanoid).position_start()
            for name in ("base_x", "base_y", "base_yaw")]
    model = build_planning_model(RigidTransform(), OrderedPlace())
    reach = plan_nudge_reach(model, q, plans, ["right", "left"], base)
    arm = reach.take.arm
    X_WPress = model.tool_pose(reach.take.q_grasp, arm)
    planned = reach.plan.press.X_WToolGrasp
    assert np.linalg.norm(X_WPress.translation() - planned.translation()) < 0.004
    # The drag moves the tool by the planned shift at the press's height; the base stands.
    X_WDragged = model.tool_pose(reach.q_drag[-1], arm)
    moved = X_WDragged.translation() - X_WPress.translation()
    assert np.linalg.norm(moved - reach.plan.shift_W) < 0.005
    for q_drag in reach.q_drag:
        assert np.array_equal(q_drag[base], reach.take.q_grasp[base])
    # The lift-off raises the fingertips off the item where the drag left them.
    lifted = model.tool_pose(reach.q_lift_off, arm).translation()
    assert lifted[2] > X_WDragged.translation()[2] + 0.01
    assert np.linalg.norm(lifted[:2] - X_WDragged.translation()[:2]) < 0.005


def test_the_controller_nudges_a_target_no_grasp_fits_then_looks_again_and_plans_once_more():
    # A flat box 6 mm from bin_L's -y wall, longer than the open gripper along the bin's
    # depth: no finger fits by the wall, and from above the pads would touch its 12 mm sides
    # on a strip: no grasp plans.
    size = np.array([0.26, 0.21, 0.012])
    box = bin_inner_box_W("bin_L", RigidTransform())
    half = box.half_size_m
    p_W = box.X_ShelfBin @ np.array([0.0, -(half[1] - 0.006 - size[1] / 2),
                                     -half[2] + size[2] / 2])
    fit = ModelFit(
        primitive=model_primitive("box", tuple(size)), X_WModel=RigidTransform(p_W).GetAsMatrix4(),
        score=0.95, position_std_m=np.full(3, 0.002), yaw_std_deg=1.0, num_target_voxels=400,
        explained_fraction=0.9,
    )
    alone = with_fit_and_tote(
        Alone(no_look_config(), box_points(p_W, size, num=8), p_W, target_bin="bin_L"), fit
    )
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.NUDGE, PickMode.APPROACH, PickMode.FAILED}, 5.0)
    assert memory.mode == PickMode.NUDGE, memory.failure_detail
    (move,) = memory.nudge_moves
    assert move["wall_side"] == "-y" and "no room for a finger" in move["why"]
    reach = memory.nudge_reach
    arm = reach.take.arm
    model = build_planning_model(RigidTransform(), OrderedPlace())
    # The hand arrives pressing, drags by the planned shift, lifts off, backs out.
    memory = alone.advance_until({PickMode.PLAN_REACH, PickMode.FAILED}, 60.0)
    assert memory.nudge_moves[0]["outcome"] == "moved"
    press = model.tool_pose(reach.take.q_grasp, arm).translation()
    dragged = model.tool_pose(reach.q_drag[-1], arm).translation()
    assert np.linalg.norm(dragged - press - np.asarray(move["shift_W_m"])) < 0.005
    # A new map (map_epoch rises); the map here is fixed, so the item is still by the wall and
    # the second plan fails: one nudge per pick, then reach_infeasible.
    assert alone.controller.GetOutputPort("map_epoch").Eval(alone.context)[0] == 1.0
    memory = alone.advance_until({PickMode.FAILED, PickMode.APPROACH}, 65.0)
    assert memory.mode == PickMode.FAILED and memory.failure_reason == "reach_infeasible"
    assert len(memory.nudge_moves) == 1
    # The robot's own word on the move: the (fixed) map's fit did not move.
    assert memory.nudge_moves[0]["fit_moved_W_m"] == pytest.approx([0.0, 0.0, 0.0])
    modes = [entry for _, entry in memory.log if entry in PickMode.__members__]
    assert modes[-5:] == ["PLAN_REACH", "NUDGE", "LOOK_AROUND", "PLAN_REACH", "FAILED"]
