"""Tests for models/humanoid.py and the generated models/humanoid/humanoid.sdf."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from shelfpick.models.humanoid import (
    BASE_JOINTS,
    CAMERA_FRAME,
    GRIPPER_CLOSED_M,
    GRIPPER_OPEN_M,
    HEAD_BODY,
    HEAD_JOINTS,
    LEFT_ARM_JOINTS,
    LEFT_FINGER_JOINTS,
    LEFT_TOOL_FRAME,
    RIGHT_ARM_JOINTS,
    RIGHT_FINGER_JOINTS,
    RIGHT_TOOL_FRAME,
    SQUAT_JOINT,
    WAIST_JOINTS,
    actuated_joint_names,
    add_humanoid,
    desired_state_from_positions,
    nominal_positions,
    positions_from_joint_values,
)


def _humanoid_plant(time_step=2e-3):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=time_step)
    instance = add_humanoid(plant)
    plant.Finalize()
    return builder, plant, instance


def test_structure_arms_head_camera_and_mass():
    _, plant, instance = _humanoid_plant()
    for arm in (LEFT_ARM_JOINTS, RIGHT_ARM_JOINTS):
        assert len(arm) == 7
        for name in arm:
            joint = plant.GetJointByName(name, instance)
            assert isinstance(joint, RevoluteJoint)
            assert np.all(np.isfinite(joint.position_lower_limits()))
            assert np.all(np.isfinite(joint.position_upper_limits()))
            assert joint.position_lower_limits()[0] < joint.position_upper_limits()[0]
    for name in LEFT_FINGER_JOINTS + RIGHT_FINGER_JOINTS:
        joint = plant.GetJointByName(name, instance)
        assert isinstance(joint, PrismaticJoint)
        np.testing.assert_allclose(joint.position_upper_limits(), GRIPPER_OPEN_M)
    assert isinstance(plant.GetJointByName(SQUAT_JOINT, instance), PrismaticJoint)
    for name in HEAD_JOINTS:
        assert plant.GetJointByName(name, instance).child_body().name() in ("neck", HEAD_BODY)
    assert plant.GetFrameByName(CAMERA_FRAME, instance).body().name() == HEAD_BODY
    for name in (LEFT_TOOL_FRAME, RIGHT_TOOL_FRAME):
        plant.GetFrameByName(name, instance)
    mass = sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(instance))
    assert 50.0 <= mass <= 65.0
    names = actuated_joint_names(plant, instance)
    assert len(names) == plant.num_positions(instance) == 26
    assert set(BASE_JOINTS + (SQUAT_JOINT,) + WAIST_JOINTS + HEAD_JOINTS) <= set(names)
    for index in plant.GetJointActuatorIndices(instance):
        assert plant.get_joint_actuator(index).has_controller()
    assert plant.get_desired_state_input_port(instance).size() == 2 * len(names)


def test_camera_height_standing_and_squatting():
    _, plant, instance = _humanoid_plant()
    context = plant.CreateDefaultContext()
    q = nominal_positions(plant, instance, base_xy_yaw=(0.4, -0.2, np.pi))
    plant.SetPositions(context, instance, q)
    camera = plant.GetFrameByName(CAMERA_FRAME, instance)
    X_WC = camera.CalcPoseInWorld(context)
    assert 1.3 <= X_WC.translation()[2] <= 1.5
    # Facing -x (yaw pi), the camera looks along world -x: its +z axis.
    np.testing.assert_allclose(X_WC.rotation().col(2), [-1, 0, 0], atol=1e-9)
    # Image +y points down.
    np.testing.assert_allclose(X_WC.rotation().col(1), [0, 0, -1], atol=1e-9)
    plant.SetPositions(
        context, instance, positions_from_joint_values(plant, instance, {SQUAT_JOINT: -0.15}, q)
    )
    np.testing.assert_allclose(
        camera.CalcPoseInWorld(context).translation()[2], X_WC.translation()[2] - 0.15
    )
    # Positive head tilt looks down.
    plant.SetPositions(
        context, instance, positions_from_joint_values(plant, instance, {"head_tilt": 0.3}, q)
    )
    assert camera.CalcPoseInWorld(context).rotation().col(2)[2] < -0.29


def test_nominal_hands_down_at_the_sides_and_tool_frame_axes():
    _, plant, instance = _humanoid_plant()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, instance, nominal_positions(plant, instance))
    for name, side in ((LEFT_TOOL_FRAME, 1), (RIGHT_TOOL_FRAME, -1)):
        X_WT = plant.GetFrameByName(name, instance).CalcPoseInWorld(context)
        assert X_WT.translation()[2] < 0.8  # well below the camera
        assert side * X_WT.translation()[1] > 0.2
        np.testing.assert_allclose(X_WT.rotation().col(2), [0, 0, -1], atol=0.2)  # approach down
    with pytest.raises(ValueError, match="left_elbow_pitch"):
        positions_from_joint_values(plant, instance, {"left_elbow_pitch": 1.0})
    with pytest.raises(ValueError, match="no_such_joint"):
        positions_from_joint_values(plant, instance, {"no_such_joint": 0.0})


def test_pd_tracks_commanded_posture_under_gravity():
    builder, plant, instance = _humanoid_plant(time_step=2e-3)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    q0 = nominal_positions(plant, instance)
    plant.SetPositions(plant_context, instance, q0)
    target = {
        SQUAT_JOINT: -0.10,
        "waist_yaw": 0.2,
        "waist_pitch": 0.15,
        "head_pan": -0.2,
        "head_tilt": np.radians(30),
        "left_shoulder_pitch": -1.4,
        "left_shoulder_roll": 0.1,
        "left_shoulder_yaw": 0.3,
        "left_elbow_pitch": -0.6,
        "left_wrist_pitch": 0.4,
        "left_wrist_roll": 0.2,
        "right_shoulder_pitch": -1.5,
        "right_elbow_pitch": -0.3,
        "right_wrist_yaw": -0.5,
        **{name: GRIPPER_CLOSED_M for name in LEFT_FINGER_JOINTS + RIGHT_FINGER_JOINTS},
    }
    q_desired = positions_from_joint_values(plant, instance, target, q0)
    plant.get_desired_state_input_port(instance).FixValue(
        plant_context, desired_state_from_positions(plant, instance, q_desired)
    )
    simulator.AdvanceTo(3.0)
    q = plant.GetPositions(plant_context)
    q_desired_full = plant.GetPositions(plant_context)
    plant.SetPositionsInArray(instance, q_desired, q_desired_full)
    for name in actuated_joint_names(plant, instance):
        joint = plant.GetJointByName(name, instance)
        i = joint.position_start()
        tolerance = 0.002 if isinstance(joint, PrismaticJoint) else np.radians(0.5)
        assert abs(q[i] - q_desired_full[i]) < tolerance, (name, q[i], q_desired_full[i])
    assert np.abs(plant.GetVelocities(plant_context, instance)).max() < 0.01
