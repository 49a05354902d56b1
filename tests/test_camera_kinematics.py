"""CameraKinematics: X_WC and V_WC of a camera frame from a plant's or one instance's state."""

import numpy as np
import pytest
from conftest import small_scenario_text
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, RevoluteJoint, SpatialInertia

from shelfpick.models import humanoid as humanoid_model
from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import load_scenario_text
from shelfpick.systems.camera_kinematics import CameraKinematics
from shelfpick.systems.station import nominal_humanoid_positions


def spinning_camera():
    """A body spinning about world z; the camera 1 m out along the body's x axis."""
    plant = MultibodyPlant(0.0)
    body = plant.AddRigidBody("head", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    plant.AddJoint(RevoluteJoint("spin", plant.world_frame(), body.body_frame(),
                                 [0.0, 0.0, 1.0]))
    camera = plant.AddFrame(FixedOffsetFrame("camera", body.body_frame(),
                                             RigidTransform([1.0, 0.0, 0.0])))
    plant.Finalize()
    return plant, camera


def test_camera_velocity_is_the_body_velocity_shifted_to_the_camera():
    plant, camera = spinning_camera()
    dut = CameraKinematics(plant, camera)
    context = dut.CreateDefaultContext()
    dut.get_input_port().FixValue(context, [np.pi / 2, 2.0])  # camera at (0, 1, 0), along -x
    assert dut.get_input_port().get_name() == "state"
    V_WC = dut.GetOutputPort("V_WC").Eval(context)
    np.testing.assert_allclose(V_WC, [0.0, 0.0, 2.0, -2.0, 0.0, 0.0], atol=1e-12)
    X_WC = dut.GetOutputPort("X_WC").Eval(context)
    np.testing.assert_allclose(X_WC.translation(), [0.0, 1.0, 0.0], atol=1e-12)


def test_the_sensor_offset_moves_X_WC_only():
    plant, camera = spinning_camera()
    dut = CameraKinematics(plant, camera, X_CameraSensor=RigidTransform([0.0, 0.0, 0.5]))
    context = dut.CreateDefaultContext()
    dut.get_input_port().FixValue(context, [0.0, 2.0])
    np.testing.assert_allclose(dut.GetOutputPort("X_WC").Eval(context).translation(),
                               [1.0, 0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(dut.GetOutputPort("V_WC").Eval(context),
                               [0.0, 0.0, 2.0, 0.0, 2.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_an_unknown_velocity_is_NaN_and_the_pose_still_follows(bad):
    plant, camera = spinning_camera()
    dut = CameraKinematics(plant, camera)
    context = dut.CreateDefaultContext()
    dut.get_input_port().FixValue(context, [np.pi, bad])
    assert np.all(np.isnan(dut.GetOutputPort("V_WC").Eval(context)))
    np.testing.assert_allclose(dut.GetOutputPort("X_WC").Eval(context).translation(),
                               [-1.0, 0.0, 0.0], atol=1e-12)


def test_station_plant_state_gives_the_frames_velocity_bit_for_bit_in_both_modes():
    """The sim pick's V_WC: the station plant's full state, as CameraVelocityFromState gave."""
    station = make_station(load_scenario_text(small_scenario_text(width=32, height=24)))
    plant, humanoid = station.plant, station.humanoid
    frame = plant.GetFrameByName(humanoid_model.CAMERA_FRAME, humanoid)
    q = humanoid_model.positions_from_joint_values(
        plant, humanoid, {"head_pan": 0.2, "head_tilt": 0.5, "waist_yaw": -0.1},
        nominal_humanoid_positions(station))
    v = np.linspace(-0.5, 0.3, plant.num_velocities(humanoid))
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, humanoid, q)
    plant.SetVelocities(plant_context, humanoid, v)
    x = plant.GetPositionsAndVelocities(plant_context)
    scratch = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(scratch, x)
    expected = frame.CalcSpatialVelocityInWorld(scratch).get_coeffs()
    assert np.linalg.norm(expected) > 0.1

    dut = CameraKinematics(plant, frame)
    context = dut.CreateDefaultContext()
    dut.get_input_port().FixValue(context, x)
    np.testing.assert_array_equal(dut.GetOutputPort("V_WC").Eval(context), expected)

    instance = CameraKinematics(plant, frame, humanoid)
    instance_context = instance.CreateDefaultContext()
    instance.get_input_port().FixValue(instance_context, np.concatenate([q, v]))
    np.testing.assert_allclose(instance.GetOutputPort("V_WC").Eval(instance_context), expected,
                               atol=1e-12)
    np.testing.assert_allclose(instance.GetOutputPort("X_WC").Eval(instance_context).GetAsMatrix4(),
                               frame.CalcPoseInWorld(plant_context).GetAsMatrix4(), atol=1e-12)
