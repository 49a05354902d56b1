"""The humanoid's joint state over LCM: round trip bit for bit, missing velocity, unknown joints."""

import numpy as np
import pytest
from conftest import small_scenario_text
from drake import lcmt_drake_signal
from pydrake.lcm import DrakeLcm
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem

from shelfpick.models import humanoid as humanoid_model
from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import load_scenario_text
from shelfpick.systems.camera_kinematics import CameraKinematics
from shelfpick.systems.camera_source import CameraSourceConfig
from shelfpick.systems.lcm_robot_state import (
    HumanoidStateToLcm,
    LcmRobotStateReceiver,
    add_lcm_robot_state,
    joint_state_indices,
    make_humanoid_kinematics_plant,
)
from shelfpick.systems.station import nominal_humanoid_positions


@pytest.fixture(scope="module")
def station():
    return make_station(load_scenario_text(small_scenario_text()))


def a_posture(station):
    q = nominal_humanoid_positions(station)
    return humanoid_model.positions_from_joint_values(
        station.plant, station.humanoid,
        {"head_pan": 0.3, "head_tilt": 0.4, "squat": -0.07, "waist_yaw": 0.1}, q,
    )


def camera_kinematics(plant, humanoid, X_CameraSensor=None):
    frame = plant.GetFrameByName(humanoid_model.CAMERA_FRAME, humanoid)
    return CameraKinematics(plant, frame, humanoid, X_CameraSensor)


def test_joint_state_round_trip_and_kinematics_match_the_station_exactly(station):
    plant, humanoid = station.plant, station.humanoid
    q = a_posture(station)
    v = np.linspace(-0.3, 0.4, plant.num_velocities(humanoid))
    context = station.diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    plant.SetPositions(plant_context, humanoid, q)
    plant.SetVelocities(plant_context, humanoid, v)

    to_lcm = HumanoidStateToLcm(plant, humanoid)
    to_lcm_context = to_lcm.CreateDefaultContext()
    to_lcm_context.SetTime(1.25)
    to_lcm.get_input_port().FixValue(to_lcm_context, np.concatenate([q, v]))
    state = to_lcm.GetOutputPort("robot_state").Eval(to_lcm_context)
    velocity = to_lcm.GetOutputPort("robot_velocity").Eval(to_lcm_context)
    assert state.timestamp == 1_250_000 and "head_tilt" in state.coord

    kinematics_plant, kinematics_humanoid = make_humanoid_kinematics_plant((1.15, 0.0, np.pi))
    receiver = LcmRobotStateReceiver(kinematics_plant, kinematics_humanoid)
    receiver_context = receiver.CreateDefaultContext()
    # Through the wire: encode and decode both messages.
    receiver.GetInputPort("robot_state").FixValue(
        receiver_context, lcmt_drake_signal.decode(state.encode()))
    receiver.GetInputPort("robot_velocity").FixValue(
        receiver_context, lcmt_drake_signal.decode(velocity.encode()))
    x = receiver.GetOutputPort("humanoid_state").Eval(receiver_context)
    np.testing.assert_array_equal(x, np.concatenate([q, v]))
    assert receiver.GetOutputPort("state_time_s").Eval(receiver_context)[0] == 1.25

    kinematics = camera_kinematics(kinematics_plant, kinematics_humanoid)
    kinematics_context = kinematics.CreateDefaultContext()
    kinematics.get_input_port().FixValue(kinematics_context, x)
    X_WC = kinematics.GetOutputPort("X_WC").Eval(kinematics_context)
    X_WC_station = station.diagram.GetOutputPort("X_WC").Eval(context)
    # Bit for bit: the replayed map can only equal the sim's if the poses are identical.
    np.testing.assert_array_equal(X_WC.GetAsMatrix4(), X_WC_station.GetAsMatrix4())
    frame = plant.GetFrameByName(humanoid_model.CAMERA_FRAME, humanoid)
    V_WC_station = frame.CalcSpatialVelocityInWorld(plant_context).get_coeffs()
    np.testing.assert_allclose(
        kinematics.GetOutputPort("V_WC").Eval(kinematics_context), V_WC_station, atol=1e-12)


def test_missing_velocity_reads_as_moving_and_unknown_joints_are_reported():
    plant, humanoid = make_humanoid_kinematics_plant()
    dut = LcmRobotStateReceiver(plant, humanoid)
    context = dut.CreateDefaultContext()
    state = lcmt_drake_signal()
    state.timestamp, state.dim = 10, 2
    state.coord, state.val = ["head_pan", "antenna"], [0.2, 1.0]
    dut.GetInputPort("robot_state").FixValue(context, state)
    dut.GetInputPort("robot_velocity").FixValue(context, lcmt_drake_signal())
    x = dut.GetOutputPort("humanoid_state").Eval(context)
    num_q = plant.num_positions(humanoid)
    assert np.all(np.isnan(x[num_q:]))  # no velocity yet: the gate sees "moving"
    stats = dut.GetOutputPort("robot_state_stats").Eval(context)
    assert stats.unknown_joints == ("antenna",)
    pan = plant.GetJointByName("head_pan", humanoid)
    indices = joint_state_indices(plant, humanoid)
    assert x[[i for n, i, _ in indices if n == "head_pan"][0]] == 0.2
    assert pan.num_positions() == 1
    kinematics = camera_kinematics(plant, humanoid, RigidTransform(RollPitchYaw(0, 0, 0),
                                                                   [0, 0, 0.01]))
    kinematics_context = kinematics.CreateDefaultContext()
    kinematics.get_input_port().FixValue(kinematics_context, x)
    assert np.all(np.isnan(kinematics.GetOutputPort("V_WC").Eval(kinematics_context)))


def test_a_message_that_does_not_add_up_is_reported_and_stops_the_gate():
    plant, humanoid = make_humanoid_kinematics_plant()
    dut = LcmRobotStateReceiver(plant, humanoid)
    context = dut.CreateDefaultContext()
    state = lcmt_drake_signal()
    state.timestamp, state.dim, state.coord, state.val = 10, 1, ["head_pan"], [0.0]
    velocity = lcmt_drake_signal()
    velocity.timestamp, velocity.dim = 10, 2  # two claimed, one sent
    velocity.coord, velocity.val = ["head_pan"], [0.0]
    dut.GetInputPort("robot_state").FixValue(context, state)
    dut.GetInputPort("robot_velocity").FixValue(context, velocity)
    stats = dut.GetOutputPort("robot_state_stats").Eval(context)
    assert stats.last_error == "dim 2 with 1 names and 1 values"
    x = dut.GetOutputPort("humanoid_state").Eval(context)
    assert np.all(np.isnan(x[plant.num_positions(humanoid):]))


def test_add_lcm_robot_state_subscribes_to_the_configs_channels():
    plant, humanoid = make_humanoid_kinematics_plant()
    lcm = DrakeLcm("memq://")
    config = CameraSourceConfig(state_channel="Q", velocity_channel="V")
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    receiver = add_lcm_robot_state(builder, lcm, config, plant, humanoid)
    simulator = Simulator(builder.Build())
    message = lcmt_drake_signal()
    message.timestamp, message.dim, message.coord, message.val = 500_000, 1, ["head_pan"], [0.5]
    lcm.Publish("Q", message.encode())
    message.val = [0.25]
    lcm.Publish("V", message.encode())
    simulator.AdvanceTo(0.1)
    context = receiver.GetMyContextFromRoot(simulator.get_context())
    x = receiver.GetOutputPort("humanoid_state").Eval(context)
    (q_index, v_index), = [(q, v) for n, q, v in joint_state_indices(plant, humanoid)
                           if n == "head_pan"]
    assert x[q_index] == 0.5 and x[plant.num_positions(humanoid) + v_index] == 0.25
    assert receiver.GetOutputPort("state_time_s").Eval(context)[0] == 0.5
