"""Tests of the pick plan: the target check, the base pose, each phase's waypoints, and one plan."""

import dataclasses
import types

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant

from shelfpick.models.humanoid import BASE_JOINTS, add_humanoid, nominal_positions
from shelfpick.models.scene_config import OrderedPlace
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.planning.grasp import GraspDecision, GraspDecisionError
from shelfpick.planning.grasp_candidates import TargetBox
from shelfpick.planning.path_check import path_clearance
from shelfpick.planning.pick_plan import (
    approach_waypoints,
    backout_waypoints,
    base_pose_W,
    blocked_approach_detail,
    carry_waypoints,
    check_grasp_on_fitted_item,
    lift_waypoints,
    missing_target_detail,
    plan_pick,
    raise_route,
    regrasp_waypoints,
    retract_waypoints,
    return_waypoints,
    target_points_array,
    with_base_of,
)
from shelfpick.planning.reach import (
    REACH_INFEASIBLE,
    ReachPlan,
    ReachPlanError,
    build_planning_model,
)

BASE = (0, 1, 2)


def box_points(center, size, num=6):
    axes = [np.linspace(-s / 2, s / 2, num) for s in size]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3) + np.asarray(center)


def posture(base, arm):
    """A 5-position stand-in: 3 base joints then 2 arm joints."""
    return np.array([*base, *arm], dtype=float)


@pytest.fixture
def plan():
    return ReachPlan(
        arm="right",
        grasp=None,
        q_pregrasp=posture((1, 0, 3), (0.1, 0.1)),
        q_approach=[posture((1, 0, 3), (0.2, 0.2)), posture((1, 0, 3), (0.3, 0.3))],
        q_grasp=posture((1, 0, 3), (0.4, 0.4)),
        q_lift=posture((1, 0, 3), (0.3, 0.3)),
        q_retract=posture((1, 0, 3), (0.1, 0.1)),
        q_place=posture((2, -1, 1), (0.5, 0.5)),
    )


def test_target_needs_voxels_and_a_centroid():
    assert target_points_array(None).shape == (0, 3)
    empty = target_points_array(np.zeros((0, 3)))
    assert missing_target_detail(empty, np.zeros(3)) == "the map holds 0 target voxels"
    points = np.zeros((5, 3))
    assert missing_target_detail(points, np.full(3, np.nan)) == "the map holds 5 target voxels"
    assert missing_target_detail(np.zeros(3), np.zeros(3)) == "the map holds 0 target voxels"
    assert missing_target_detail(points, np.zeros(3)) == ""


def test_base_pose_is_the_planar_joints():
    X = base_pose_W(np.array([1.15, -0.2, np.pi, 7.0]), BASE)
    assert X.IsNearlyEqualTo(RigidTransform(RollPitchYaw(0, 0, np.pi), [1.15, -0.2, 0]), 1e-12)


def test_the_arm_rises_before_the_base_steps_and_steps_back_before_it_swings(plan):
    q_now = posture((1.2, 0.1, 3.1), (0.0, 0.0))
    approach = approach_waypoints(plan, q_now, BASE)
    # Raised where it stands, then the pre-grasp, into the bin and the grasp.
    np.testing.assert_array_equal(approach[1], posture((1.2, 0.1, 3.1), (0.1, 0.1)))
    assert [list(q) for q in approach[2:]] == [
        list(q) for q in (plan.q_pregrasp, *plan.q_approach, plan.q_grasp)
    ]
    assert approach[0] is q_now
    carry = carry_waypoints(plan, plan.q_retract, BASE)
    np.testing.assert_array_equal(carry[1], posture((2, -1, 1), (0.1, 0.1)))
    assert carry[2] is plan.q_place
    np.testing.assert_array_equal(with_base_of(q_now, plan.q_place, BASE)[:3], [2, -1, 1])


def test_a_pre_grasp_standing_farther_back_steps_back_before_the_arm_rises(plan):
    # Heading yaw 3 (about -x): the pre-grasp's base at x = 1 is 0.3 m behind x = 0.7.
    q_now = posture((0.7, 0.0, 3.0), (0.0, 0.0))
    approach = approach_waypoints(plan, q_now, BASE)
    np.testing.assert_array_equal(approach[1], posture((1, 0, 3), (0.0, 0.0)))
    assert list(approach[2]) == list(plan.q_pregrasp)


def test_a_raise_first_route_moves_those_joints_first_and_returns_the_same_way(plan):
    plan = dataclasses.replace(plan, raise_first=(3,))
    q_now = posture((1.2, 0.1, 3.1), (0.0, 0.0))
    approach = approach_waypoints(plan, q_now, BASE)
    # Only position 3 moves first (to the raised arm's value), then the rest of the raise.
    np.testing.assert_array_equal(approach[1], posture((1.2, 0.1, 3.1), (0.1, 0.0)))
    np.testing.assert_array_equal(approach[2], posture((1.2, 0.1, 3.1), (0.1, 0.1)))
    assert list(approach[3]) == list(plan.q_pregrasp)
    back = return_waypoints(plan, q_now, BASE)
    assert [list(q) for q in back] == [list(q) for q in reversed(approach[:3])]
    # Stepping back, the arm swings up in front where it stands before the step.
    q_near = posture((0.7, 0.0, 3.0), (0.0, 0.0))
    approach = approach_waypoints(plan, q_near, BASE)
    np.testing.assert_array_equal(approach[1], posture((0.7, 0.0, 3.0), (0.1, 0.0)))
    np.testing.assert_array_equal(approach[2], posture((1, 0, 3), (0.1, 0.0)))
    assert list(approach[3]) == list(plan.q_pregrasp)
    assert return_waypoints(dataclasses.replace(plan, raise_first=()), q_near, BASE)[-1] is q_near


def test_lift_retract_and_regrasp_follow_the_way_in(plan):
    q_now = plan.q_grasp
    assert lift_waypoints(plan, q_now) == [q_now, plan.q_lift]
    retract = retract_waypoints(plan, plan.q_lift)
    assert retract[1:] == [plan.q_approach[0], plan.q_retract]  # back out along the way in
    # From a failed grasp the open hand first rises the way it came down, then backs out.
    backout = retract_waypoints(plan, q_now, from_grasp=True)
    assert backout == [q_now, plan.q_lift, plan.q_approach[0], plan.q_retract]
    assert regrasp_waypoints(plan, plan.q_lift, from_lift=True) == [plan.q_lift, plan.q_grasp]
    back_in = regrasp_waypoints(plan, plan.q_retract, from_lift=False)
    assert back_in[1:] == [*plan.q_approach, plan.q_grasp]


def test_a_hand_short_of_its_grasp_is_blocked_and_backs_out_the_way_in(plan):
    grasp = types.SimpleNamespace(X_WToolGrasp=RigidTransform([0.12, 0.34, 1.12]))
    plan = dataclasses.replace(plan, grasp=grasp)
    assert blocked_approach_detail(np.array([0.13, 0.34, 1.12]), plan, 0.02) == ""
    detail = blocked_approach_detail(np.array([0.42, 0.29, 1.17]), plan, 0.02)
    assert detail.startswith("the hand stopped 308 mm short of the grasp at [0.42, 0.29, 1.17]")
    q_stuck, q_start = posture((1, 0, 3), (0.25, 0.2)), posture((1.2, 0, 3), (0.0, 0.0))
    back = backout_waypoints(plan, q_stuck, q_start, BASE)
    assert back[:2] == [q_stuck, plan.q_pregrasp]
    np.testing.assert_array_equal(back[-1], q_start)
    # Stopped nearly at the grasp, deep in the bin: up and out through the approach's postures.
    q_deep = posture((1, 0, 3), (0.38, 0.39))
    back = backout_waypoints(plan, q_deep, q_start, BASE)
    assert back[:4] == [q_deep, plan.q_approach[1], plan.q_approach[0], plan.q_pregrasp]


@pytest.fixture(scope="module")
def robot():
    plant = MultibodyPlant(0.0)
    humanoid = add_humanoid(plant)
    plant.Finalize()
    q = nominal_positions(plant, humanoid, (1.15, 0.0, np.pi))
    base = tuple(plant.GetJointByName(name).position_start() for name in BASE_JOINTS)
    return q, base


def test_a_plan_for_the_dumbbell_uses_the_arm_on_its_side(robot):
    q, base = robot
    box = bin_inner_box_W("bin_I", RigidTransform())
    size = (0.075, 0.155, 0.065)
    centroid = box.X_ShelfBin.translation() + [-0.03, 0.0, -box.half_size_m[2] + size[2] / 2]
    plan = plan_pick(
        box_points(centroid, size), centroid, RigidTransform(), "bin_I", OrderedPlace(), q, base
    )
    assert plan.arm == "right"  # bin_I is on the robot's right
    assert plan.grasp.finger_closed_m < plan.grasp.finger_open_m
    np.testing.assert_array_equal(plan.q_lift, plan.q_approach[-1])


def test_an_item_wider_than_the_gripper_is_reach_infeasible(robot):
    q, base = robot
    box = bin_inner_box_W("bin_H", RigidTransform())
    centroid = box.X_ShelfBin.translation() + [0.0, 0.0, -box.half_size_m[2] + 0.025]
    points = box_points(centroid, (0.26, 0.25, 0.05))
    with pytest.raises(ReachPlanError) as info:
        plan_pick(points, centroid, RigidTransform(), "bin_H", OrderedPlace(), q, base)
    assert info.value.reason == REACH_INFEASIBLE
    assert "0.250 m wide" in info.value.detail


def test_the_body_sees_the_tote_outside_the_arm_check():
    # A squat and a step toward a low bin beside the tote drove the chest into it: the chest's
    # clearance from the tote counts in every query, the arms' only inside the arm's check.
    model = build_planning_model(RigidTransform(), OrderedPlace())
    plant, humanoid = model.plant, model.humanoid
    tote_middle = OrderedPlace().p_WToteBottom_m
    # Standing 0.25 m from the tote's middle, squatting and leaning over it.
    q_over = nominal_positions(plant, humanoid, (tote_middle[0] + 0.25, tote_middle[1], np.pi))
    q_over[model.joint_index("squat")] = -0.2
    q_over[model.joint_index("waist_pitch")] = 0.5
    clearance = path_clearance(model, [q_over, q_over])
    assert clearance.distance_m < -0.01 and "tote" in clearance.bodies
    assert "left_" not in clearance.bodies and "right_" not in clearance.bodies
    q_rest = nominal_positions(plant, humanoid, (1.15, 0.0, np.pi))
    assert path_clearance(model, [q_rest, q_rest]).distance_m == np.inf


def test_a_raise_that_would_sweep_the_hand_through_the_tote_swings_up_in_front_first():
    model = build_planning_model(RigidTransform(), OrderedPlace())
    plant, humanoid = model.plant, model.humanoid
    index = {n: plant.GetJointByName(n, humanoid).position_start() for n in (
        "base_x", "base_y", "base_yaw", "left_shoulder_pitch", "left_shoulder_roll",
        "left_elbow_pitch")}
    base = [index[n] for n in BASE_JOINTS]
    # Hanging beside the tote, the left arm is raised forward and turned out at once.
    q_rest = nominal_positions(plant, humanoid, (1.15, 0.0, np.pi))
    q_raised = q_rest.copy()
    for name, value in (("shoulder_pitch", -1.4), ("shoulder_roll", 1.0), ("elbow_pitch", -0.6)):
        q_raised[index[f"left_{name}"]] = value
    plan = ReachPlan(arm="left", grasp=None, q_pregrasp=q_raised, q_approach=[q_raised],
                     q_grasp=q_raised, q_lift=q_raised, q_retract=q_raised, q_place=q_raised)
    with model.tote_checked_for("left"):
        straight = path_clearance(model, [q_rest, q_raised])
    assert straight.distance_m < -0.01 and "tote" in straight.bodies
    # Outside the check, or for the other arm, the tote is not seen.
    assert path_clearance(model, [q_rest, q_raised]).distance_m == np.inf
    with model.tote_checked_for("right"):
        assert path_clearance(model, [q_rest, q_raised]).distance_m == np.inf
    plan.raise_first = raise_route(model, plan, q_rest, base)
    assert plan.raise_first == (index["left_shoulder_pitch"], index["left_elbow_pitch"])
    with model.tote_checked_for("left"):
        routed = path_clearance(model, approach_waypoints(plan, q_rest, base)[:4])
    assert routed.distance_m > 0
    # Without the tote in the model the straight raise is clear, and nothing changes.
    no_tote = build_planning_model(RigidTransform())
    assert raise_route(no_tote, dataclasses.replace(plan, raise_first=()), q_rest, base) == ()


def _decision_at(p_W) -> GraspDecision:
    return GraspDecision(
        arm="right", X_WToolGrasp=RigidTransform(np.asarray(p_W, dtype=float)),
        p_WToolAbove=np.zeros(3), p_WToolPregrasp=np.zeros(3), finger_open_m=0.05,
        finger_closed_m=0.0, item_width_m=0.08, item_height_m=0.03, lift_m=0.03,
        pitch_rad=0.0, tool_above_item_bottom_m=0.01,
    )


def test_the_segments_fallback_grasp_must_lie_on_the_fitted_item():
    # The glue sticks (27 mm thick) fitted lying on a tissue box's top at z = 0.964 m: the
    # segment's voxels, filled down to the floor, put the fallback's pinch at the box's middle.
    fitted = TargetBox(RigidTransform([0.294, 0.249, 0.964]), np.array([0.11, 0.077, 0.027]))
    on_box = _decision_at([0.319, 0.254, 0.892])
    with pytest.raises(GraspDecisionError, match="58 mm outside the fitted item"):
        check_grasp_on_fitted_item(on_box, fitted, 0.02)
    # A pinch at the item's own height passes, as does any grasp without a fitted model.
    on_item = _decision_at([0.319, 0.254, 0.960])
    assert check_grasp_on_fitted_item(on_item, fitted, 0.02) is on_item
    assert check_grasp_on_fitted_item(on_box, None, 0.02) is on_box
    # Within the margin of its box.
    near = _decision_at([0.294, 0.249, 0.964 + 0.0135 + 0.015])
    assert check_grasp_on_fitted_item(near, fitted, 0.02) is near


def test_a_target_lying_on_another_item_is_not_gripped_by_that_item(robot):
    # The glue sticks fitted lying on a tissue box's top in bin_H: the segment's voxels (filled
    # down to the floor under the target's shell) span the box too, so the segment box's pinches
    # and the fallback would grip the box's middle. Each is refused, naming why.
    q, base = robot
    X_WBin = bin_inner_box_W("bin_H", RigidTransform())
    floor = X_WBin.X_ShelfBin.translation() + [-0.02, 0.0, -X_WBin.half_size_m[2]]
    tissue = box_points(floor + [0.0, 0.0, 0.055], (0.12, 0.115, 0.11), num=12)
    sticks_center = floor + [0.0, 0.0, 0.11 + 0.0135]
    sticks = box_points(sticks_center, (0.11, 0.077, 0.027), num=6)
    fitted = TargetBox(RigidTransform(sticks_center), np.array([0.11, 0.077, 0.027]))
    # Neighbours stand beside the sticks where the model's front pinch puts its pads.
    beside = np.vstack([box_points(sticks_center + [0.0, side * 0.055, 0.0], (0.1, 0.01, 0.02))
                        for side in (-1, 1)])
    segment = np.vstack([sticks, tissue])
    with pytest.raises(ReachPlanError) as info:
        plan_pick(segment, segment.mean(axis=0), RigidTransform(), "bin_H", OrderedPlace(), q,
                  base, target_box=fitted, obstacle_points_W=np.vstack([tissue, beside]))
    detail = info.value.detail
    assert "outside the fitted item" in detail and "it would grip something else" in detail
    segment_box = [c for c in info.value.candidates if c.name.startswith("segment box: ")]
    assert segment_box and all(c.refused for c in segment_box)
    assert not any(c.outcome == "planned" for c in info.value.candidates)
