"""Tests of the reach IK: the paper items' grasps are feasible; far targets fail with the reason."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from shelfpick.models.humanoid import (
    BASE_JOINTS,
    LEFT_ARM_JOINTS,
    SQUAT_JOINT,
    SQUAT_RANGE_M,
    nominal_positions,
    positions_from_joint_values,
)
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.planning.grasp import decide_grasp, place_tool_position_W
from shelfpick.planning.look_around import look_around_viewpoints
from shelfpick.planning.reach import (
    REACH_INFEASIBLE,
    ReachConfig,
    ReachPlanError,
    build_planning_model,
    free_joint_bounds,
    motion_cost_weights,
    solve_tool_pose,
)
from shelfpick.planning.reach_plan import plan_reach

X_WShelf = RigidTransform()
STANCE = (1.15, 0.0, np.pi)


@pytest.fixture(scope="module")
def model():
    return build_planning_model(X_WShelf)


def box_points(center, size, num=6):
    axes = [np.linspace(-s / 2, s / 2, num) for s in size]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3) + np.asarray(center)


def item_on_floor(bin_name, p_xy_Bin, size):
    box = bin_inner_box_W(bin_name, X_WShelf)
    p = box.X_ShelfBin.translation() + np.array([p_xy_Bin[0], p_xy_Bin[1], 0.0])
    p[2] += -box.half_size_m[2] + size[2] / 2
    return p


def min_shelf_distance(model, q):
    """Smallest signed distance between the robot and the shelf at q (the robot's own pairs are
    filtered, so every pair is robot-shelf)."""
    context = model.plant_context()
    model.plant.SetPositions(context, q)
    query = model.plant.get_geometry_query_input_port().Eval(context)
    pairs = query.ComputeSignedDistancePairwiseClosestPoints(0.1)
    return min((pair.distance for pair in pairs), default=np.inf)


# The three paper items as in scenarios/paper_*.yaml: (bin, (x, y) in the bin frame, box size).
PAPER_ITEMS = {
    "tee_shirt": ("bin_H", (-0.04, -0.02), (0.24, 0.17, 0.03)),
    "pencil_cup_deep": ("bin_G", (-0.14, -0.005), (0.11, 0.11, 0.14)),
    "dumbbell": ("bin_I", (-0.03, 0.0), (0.075, 0.155, 0.065)),
}


def start_posture(model, start, bin_name):
    q0 = nominal_positions(model.plant, model.humanoid, STANCE)
    if start == "nominal":
        return q0
    # Where the look-around leaves the robot: its last view (standing, head pitched at the bin).
    last_view = look_around_viewpoints(model.plant, model.humanoid, q0, X_WShelf, bin_name)[-1]
    return positions_from_joint_values(model.plant, model.humanoid, last_view.joint_values(), q0)


@pytest.mark.parametrize("start", ["nominal", "after_look_around"])
@pytest.mark.parametrize("item", sorted(PAPER_ITEMS))
def test_paper_items_are_reachable_with_the_tool_at_the_grasp(model, item, start):
    bin_name, p_xy, size = PAPER_ITEMS[item]
    centroid = item_on_floor(bin_name, p_xy, size)
    q0 = start_posture(model, start, bin_name)
    X_WBase = RigidTransform(RollPitchYaw(0, 0, STANCE[2]), [STANCE[0], STANCE[1], 0.0])
    grasp = decide_grasp(box_points(centroid, size), centroid, X_WShelf, bin_name, X_WBase)
    place = place_tool_position_W([1.0, -0.6, 0.7], [0.3, 0.4, 0.12], grasp)
    config = ReachConfig()
    plan = plan_reach(model, q0, grasp, place, config)

    X_WTool = model.tool_pose(plan.q_grasp, plan.arm)
    np.testing.assert_allclose(
        X_WTool.translation(),
        grasp.X_WToolGrasp.translation(),
        atol=config.position_tolerance_m * np.sqrt(3) + 1e-6,
    )
    # Orientation within the cone, either way round about the approach (a symmetric gripper).
    R_error = grasp.X_WToolGrasp.rotation().inverse() @ X_WTool.rotation()
    angle = min(
        R_error.ToAngleAxis().angle(),
        (R_error @ RotationMatrix.MakeZRotation(np.pi)).ToAngleAxis().angle(),
    )
    assert angle <= config.orientation_tolerance_rad + 1e-6
    for q in (plan.q_pregrasp, *plan.q_approach, plan.q_grasp, plan.q_place):
        assert min_shelf_distance(model, q) >= config.min_distance_to_shelf_m - 1e-4
    np.testing.assert_allclose(
        model.tool_pose(plan.q_place, plan.arm).translation(), place, atol=0.004
    )
    # The arm on the item's side: bin_G is at world -y, the robot's left.
    expected_arm = {"bin_G": "left", "bin_I": "right"}.get(bin_name, plan.arm)
    assert plan.arm == expected_arm


def test_a_point_far_outside_the_workspace_is_reach_infeasible(model):
    q0 = nominal_positions(model.plant, model.humanoid, STANCE)
    X_far = RigidTransform(RotationMatrix.MakeYRotation(-np.pi / 2), [-3.0, 0.0, 2.5])
    with pytest.raises(ReachPlanError) as info:
        solve_tool_pose(model, q0, "left", X_far, what="grasp posture")
    assert info.value.reason == REACH_INFEASIBLE
    assert "grasp posture" in info.value.detail
    assert "-3.0" in info.value.detail


def test_bad_arm_is_a_value_error(model):
    q0 = nominal_positions(model.plant, model.humanoid, STANCE)
    with pytest.raises(ValueError, match="'middle'"):
        solve_tool_pose(model, q0, "middle", RigidTransform())


def test_bounds_free_only_the_named_joints_and_limit_the_base_step(model):
    q0 = nominal_positions(model.plant, model.humanoid, STANCE)
    free = [LEFT_ARM_JOINTS[0], *BASE_JOINTS]
    lower, upper = free_joint_bounds(model, q0, free, max_base_step_m=0.3)
    fixed = np.ones(len(q0), dtype=bool)
    fixed[[model.joint_index(name) for name in free]] = False
    np.testing.assert_array_equal(lower[fixed], q0[fixed])
    np.testing.assert_array_equal(upper[fixed], q0[fixed])
    shoulder = model.plant.GetJointByName(LEFT_ARM_JOINTS[0], model.humanoid)
    index = model.joint_index(LEFT_ARM_JOINTS[0])
    assert (lower[index], upper[index]) == (
        shoulder.position_lower_limits()[0],
        shoulder.position_upper_limits()[0],
    )
    x, yaw = model.joint_index("base_x"), model.joint_index("base_yaw")
    assert (lower[x], upper[x]) == pytest.approx((STANCE[0] - 0.3, STANCE[0] + 0.3))
    assert (lower[yaw], upper[yaw]) == pytest.approx((STANCE[2] - np.pi / 2, STANCE[2] + np.pi / 2))


def test_cost_weights_make_base_steps_expensive(model):
    config = ReachConfig(joint_motion_weight=0.5, base_motion_weight=5.0)
    weights = motion_cost_weights(model, [LEFT_ARM_JOINTS[0], "base_x"], config)
    assert weights[model.joint_index(LEFT_ARM_JOINTS[0])] == 0.5
    assert weights[model.joint_index("base_x")] == 5.0
    assert np.count_nonzero(weights) == 2


def test_reach_config_errors_name_the_prefix_the_field_and_the_value():
    with pytest.raises(ValueError, match=r"controller.reach.max_seeds must be >= 1, got 0"):
        ReachConfig(max_seeds=0).validate("controller.reach")


@pytest.mark.parametrize(
    "bin_name, p_xy, lifts",
    [("bin_E", (-0.12, 0.0), True), ("bin_H", (0.0, 0.0), False), ("bin_K", (0.0, 0.0), False)],
)
def test_the_torso_lifts_only_above_the_shoulders_and_before_the_hand_enters(
    model, bin_name, p_xy, lifts
):
    size = (0.06, 0.13, 0.04)
    centroid = item_on_floor(bin_name, p_xy, size)
    q0 = nominal_positions(model.plant, model.humanoid, STANCE)
    X_WBase = RigidTransform(RollPitchYaw(0, 0, STANCE[2]), [STANCE[0], STANCE[1], 0.0])
    grasp = decide_grasp(box_points(centroid, size), centroid, X_WShelf, bin_name, X_WBase)
    place = place_tool_position_W([1.0, -0.6, 0.7], [0.3, 0.4, 0.12], grasp)
    plan = plan_reach(model, q0, grasp, place)
    squat = model.joint_index(SQUAT_JOINT)
    lifted_m = max(q[squat] for q in (plan.q_pregrasp, *plan.q_approach, plan.q_grasp))
    # Deep in bin_E (floor at 1.33 m) the hand needs the lift; in rows G-L standing tall (0) is
    # the highest the torso goes.
    assert (lifted_m > 0.01) == lifts, lifted_m
    assert lifted_m <= SQUAT_RANGE_M[1] + 1e-6
    if lifts:
        # Lifted before the hand enters the bin, as far as the posture above the grasp needs.
        inside_m = plan.q_approach[-1][squat]
        for q in (plan.q_pregrasp, *plan.q_approach):
            assert q[squat] == pytest.approx(inside_m, abs=0.011)
