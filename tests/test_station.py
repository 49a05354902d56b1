"""Tests of the station diagram built from the default scenario."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageLabel16I

from shelfpick.models.catalog import item_by_name
from shelfpick.models.humanoid import (
    CAMERA_FRAME,
    HEAD_BODY,
    HEAD_JOINTS,
    RIGHT_ARM_JOINTS,
    RIGHT_FINGER_JOINTS,
    SQUAT_JOINT,
    actuated_joint_names,
    positions_from_joint_values,
)
from shelfpick.models.render_labels import SHELF_RENDER_LABEL
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import default_scenario_path, load_scenario
from shelfpick.systems.station import (
    EXPORTED_INPUTS,
    EXPORTED_OUTPUTS,
    CatalogLabelImage,
    fix_humanoid_posture,
    head_positions_looking_at,
    humanoid_desired_state,
    item_inside_bin,
    item_speed_m_per_s,
    nominal_humanoid_positions,
)

SIMULATED_TIME_S = 2.0
POSITION_TOLERANCE_M = 0.002
ANGLE_TOLERANCE_RAD = np.deg2rad(0.5)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(default_scenario_path())


@pytest.fixture(scope="module")
def station(scenario):
    scenario.camera.width, scenario.camera.height = 320, 240
    return make_station(scenario)


@pytest.fixture(scope="module")
def settled(station, scenario):
    """Holds a posture unlike the nominal one, head on the target bin, for SIMULATED_TIME_S."""
    plant = station.plant
    q_start = nominal_humanoid_positions(station)
    q_crouched = positions_from_joint_values(
        plant,
        station.humanoid,
        {
            SQUAT_JOINT: -0.10,
            RIGHT_ARM_JOINTS[0]: -0.25,  # shoulder pitch: a little forward
            RIGHT_ARM_JOINTS[3]: -0.40,  # elbow
            RIGHT_FINGER_JOINTS[0]: 0.02,
            RIGHT_FINGER_JOINTS[1]: 0.02,
        },
        q_instance=q_start,
    )
    p_WBin = bin_inner_box_W(scenario.target.bin, station.X_WShelf).X_ShelfBin.translation()
    q_desired = head_positions_looking_at(station, q_crouched, p_WBin)
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    fix_humanoid_posture(station, context, q_desired)
    simulator.AdvanceTo(SIMULATED_TIME_S)
    return {"context": context, "q_desired": q_desired, "q_start": q_start}


def test_station_exports_the_named_ports(station):
    for name in EXPORTED_INPUTS:
        assert station.diagram.HasInputPort(name), name
    for name in EXPORTED_OUTPUTS:
        assert station.diagram.HasOutputPort(name), name
    plant = station.plant
    assert station.diagram.GetInputPort("humanoid_desired_state").size() == 2 * len(
        actuated_joint_names(plant, station.humanoid)
    )
    assert station.diagram.GetOutputPort("humanoid_state").size() == plant.num_multibody_states(
        station.humanoid
    )


def test_station_holds_the_scenario_items_in_their_bins(station, scenario):
    expected = sorted(
        (bin_name, placement.name)
        for bin_name, placements in scenario.bin_contents.items()
        for placement in placements
    )
    actual = sorted((station.item_bins[name], station.item_names[name]) for name in station.items)
    assert actual == expected
    target = station.item_instance_name("cherokee_easy_tee_shirt", "bin_H")
    assert station.item_names[target] == "cherokee_easy_tee_shirt"
    assert station.item_bins[target] == "bin_H"
    with pytest.raises(KeyError, match="bin_A"):
        station.item_instance_name("cherokee_easy_tee_shirt", "bin_A")
    # Every item starts inside its bin (sampled drop poses and the given book pose alike).
    context = station.plant.CreateDefaultContext()
    for name in station.items:
        assert item_inside_bin(station, context, name), name
    # The given pose of the book: bin frame translation (0, 0, -0.108), yawed 90 degrees.
    (book,) = [name for name in station.items if station.item_names[name] == "i_am_a_bunny_book"]
    X_WBin = bin_inner_box_W("bin_G", station.X_WShelf).X_ShelfBin
    X_BinBook = X_WBin.inverse() @ station.initial_item_poses[book]
    np.testing.assert_allclose(X_BinBook.translation(), [0.0, 0.0, -0.108], atol=1e-12)


def test_camera_rides_on_the_head(station):
    plant = station.plant
    head = plant.GetBodyByName(HEAD_BODY, station.humanoid)
    assert station.camera.default_parent_frame_id() == plant.GetBodyFrameIdOrThrow(head.index())
    context = station.diagram.CreateDefaultContext()
    X_WC = station.diagram.GetOutputPort("X_WC").Eval(context)
    camera_frame = plant.GetFrameByName(CAMERA_FRAME, station.humanoid)
    X_WC_expected = camera_frame.CalcPoseInWorld(station.plant_context(context))
    np.testing.assert_allclose(X_WC.GetAsMatrix4(), X_WC_expected.GetAsMatrix4(), atol=1e-12)


def test_commanded_joint_targets_are_reached(station, settled):
    plant = station.plant
    q_full = plant.GetPositions(station.plant_context(settled["context"]))
    q_full_desired = q_full.copy()
    plant.SetPositionsInArray(station.humanoid, settled["q_desired"], q_full_desired)
    assert np.max(np.abs(settled["q_desired"] - settled["q_start"])) > 0.05  # a new posture
    for joint_name in actuated_joint_names(plant, station.humanoid):
        joint = plant.GetJointByName(joint_name, station.humanoid)
        index = joint.position_start()
        tolerance = (
            POSITION_TOLERANCE_M if joint.type_name() == "prismatic" else ANGLE_TOLERANCE_RAD
        )
        error = abs(q_full[index] - q_full_desired[index])
        assert error < tolerance, (joint_name, q_full[index], q_full_desired[index])


def test_items_come_to_rest_inside_their_bins(station, settled):
    plant_context = station.plant_context(settled["context"])
    for name in station.items:
        assert item_inside_bin(station, plant_context, name), name
        assert item_speed_m_per_s(station, plant_context, name) < 0.01, name


def test_label_image_shows_the_target_when_the_head_looks_at_its_bin(station, scenario, settled):
    context = settled["context"]
    target_label = item_by_name(scenario.target.item).label
    labels = station.diagram.GetOutputPort("catalog_label_image").Eval(context).data[:, :, 0]
    assert labels.shape == (240, 320)
    assert np.count_nonzero(labels == target_label) > 200
    raw = station.diagram.GetOutputPort("label_image").Eval(context).data[:, :, 0]
    assert np.any(raw == int(SHELF_RENDER_LABEL))
    color = station.diagram.GetOutputPort("color_image").Eval(context).data
    depth = station.diagram.GetOutputPort("depth_image").Eval(context).data[:, :, 0]
    assert color.shape == (240, 320, 4)
    target_depths_m = depth[labels == target_label]
    assert 0.5 < np.median(target_depths_m) < 1.5  # the bin is ~0.7-1.1 m from the head

    # Looking away (head panned fully to one side and up), the target leaves the image.
    away = station.diagram.CreateDefaultContext()
    away.SetTime(context.get_time())
    away.SetTimeStateAndParametersFrom(context)
    plant = station.plant
    plant_context = station.plant_context(away)
    plant.GetJointByName(HEAD_JOINTS[0], station.humanoid).set_angle(plant_context, 1.0)
    plant.GetJointByName(HEAD_JOINTS[1], station.humanoid).set_angle(plant_context, -0.5)
    labels_away = station.diagram.GetOutputPort("catalog_label_image").Eval(away).data[:, :, 0]
    assert np.count_nonzero(labels_away == target_label) == 0


def test_catalog_label_image_system_maps_render_labels():
    system = CatalogLabelImage()
    context = system.CreateDefaultContext()
    raw = ImageLabel16I(4, 1)
    raw.mutable_data[0, :, 0] = [2, 39, 100, 101]
    system.get_input_port().FixValue(context, AbstractValue.Make(raw))
    output = system.get_output_port().Eval(context)
    np.testing.assert_array_equal(output.data[0, :, 0], [2, 39, 0, 0])


def test_desired_state_rejects_a_wrong_size(station):
    with pytest.raises(ValueError, match="q_humanoid must have shape"):
        humanoid_desired_state(station.plant, station.humanoid, np.zeros(3))


def _thrown_onto_the_floor(station, p_W, v_W, duration_s: float = 1.0):
    """Where the station's first item is ``duration_s`` after it was thrown from ``p_W`` at
    ``v_W`` (the robot holding still), and its speed then."""
    plant = station.plant
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    fix_humanoid_posture(station, context, nominal_humanoid_positions(station))
    plant_context = station.plant_context(context)
    name = next(iter(station.items))
    body = station.item_body(name)
    plant.SetFreeBodyPose(plant_context, body, RigidTransform(p_W))
    plant.SetFreeBodySpatialVelocity(
        plant_context, body, SpatialVelocity(np.zeros(3), np.asarray(v_W, dtype=float))
    )
    simulator.AdvanceTo(duration_s)
    p_end = plant.EvalBodyPoseInWorld(plant_context, body).translation()
    return name, p_end, item_speed_m_per_s(station, plant_context, name)


def test_an_item_knocked_onto_the_floor_rests_on_it(station):
    name, p_W, speed = _thrown_onto_the_floor(station, [2.0, 1.0, 0.3], [2.0, 0.0, 0.0])
    half_height_m = item_by_name(station.item_names[name]).dims_m[2] / 2
    assert p_W[2] == pytest.approx(half_height_m, abs=0.003) and speed < 0.05


def test_an_item_thrown_down_fast_stops_below_the_floor_not_forever(station):
    # At 30 m/s (15 cm per step), past where the room's floor ends, it must stop on the net 10 cm
    # below (a point contact it may sink into by centimeters), not fall on or go non-finite
    # (free fall would take it 35 m down in this second).
    _, p_W, speed = _thrown_onto_the_floor(station, [8.0, 3.0, 0.3], [2.0, 0.0, -30.0])
    assert np.all(np.isfinite(p_W))
    assert -0.3 < p_W[2] < -0.05, p_W
    assert speed < 0.5
