"""Items at rest sleep far from the robot, keep their pose exactly, and wake when things near."""

import dataclasses

import numpy as np
import pytest
from pydrake.geometry import Box, Capsule, Cylinder, HalfSpace, Sphere
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator

from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import (
    ScenarioError,
    default_scenario_path,
    load_scenario,
    validate_scenario,
)
from shelfpick.systems.item_sleep import ItemSleepConfig, ItemSleeper, bounding_radius_m
from shelfpick.systems.station import fix_humanoid_posture, nominal_humanoid_positions

STEP_S = 0.05


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(default_scenario_path())


@pytest.fixture(scope="module")
def station(scenario):
    return make_station(scenario)


def _simulate(station, config: ItemSleepConfig, until_s: float, on_step=None):
    """Holds the robot still and steps the station like the runner, calling the sleeper."""
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    fix_humanoid_posture(station, context, nominal_humanoid_positions(station))
    simulator.Initialize()
    dut = ItemSleeper(station, config)
    while context.get_time() < until_s - 1e-9:
        simulator.AdvanceTo(context.get_time() + STEP_S)
        dut.update(context)
        if on_step is not None:
            on_step(dut, context)
    return dut, context


def _poses(station, context):
    plant_context = station.plant_context(context)
    return {name: station.plant.EvalBodyPoseInWorld(plant_context, station.item_body(name))
            for name in station.items}


def test_bounding_radius_holds_each_shape():
    assert bounding_radius_m(Sphere(0.1)) == pytest.approx(0.1)
    assert bounding_radius_m(Box(0.2, 0.4, 0.4)) == pytest.approx(0.3)
    assert bounding_radius_m(Cylinder(0.03, 0.08)) == pytest.approx(0.05)
    assert bounding_radius_m(Capsule(0.04, 0.19)) == pytest.approx(0.135)
    with pytest.raises(ValueError, match="HalfSpace"):
        bounding_radius_m(HalfSpace())


@pytest.mark.parametrize("field, value", [("max_drift_m", 0.0), ("max_drift_deg", -1.0),
                                          ("wake_distance_m", float("nan")),
                                          ("quiet_time_s", -0.1)])
def test_bad_config_is_named(scenario, field, value):
    bad = dataclasses.replace(scenario, item_sleep=dataclasses.replace(scenario.item_sleep,
                                                                       **{field: value}))
    with pytest.raises(ScenarioError, match=f"item_sleep.{field}"):
        validate_scenario(bad)


def test_resting_items_sleep_far_from_the_robot_and_keep_their_pose(station):
    poses_at_sleep = {}

    def remember(dut, context):
        for name in dut.asleep():
            poses_at_sleep.setdefault(name, _poses(station, context)[name])

    dut, context = _simulate(station, ItemSleepConfig(), until_s=2.0, on_step=remember)
    assert sorted(dut.asleep()) == sorted(station.items)
    assert dut.record()["asleep_item_s"] > 0
    plant_context = station.plant_context(context)
    for name, X_WItem in _poses(station, context).items():
        np.testing.assert_array_equal(X_WItem.GetAsMatrix4(),
                                      poses_at_sleep[name].GetAsMatrix4())
        V = station.plant.EvalBodySpatialVelocityInWorld(plant_context, station.item_body(name))
        assert np.all(V.get_coeffs() == 0.0)


def test_nothing_sleeps_when_disabled_or_when_the_robot_is_near(station):
    dut, _ = _simulate(station, ItemSleepConfig(enabled=False), until_s=1.5)
    assert dut.asleep() == [] and dut.sleeps == 0
    # Every item is within 5 m of the robot standing before the shelf.
    dut, _ = _simulate(station, ItemSleepConfig(wake_distance_m=5.0), until_s=1.5)
    assert dut.asleep() == []


def test_a_moving_item_wakes_the_sleeping_items_it_comes_near(station):
    bins = {}
    for name, bin_name in station.item_bins.items():
        bins.setdefault(bin_name, []).append(name)
    pusher, *neighbours = next(names for names in bins.values() if len(names) >= 2)
    pushed = {}

    def push(dut, context):
        if context.get_time() > 1.5 - 1e-9 and not pushed:
            assert pusher in dut.asleep() and set(neighbours) <= set(dut.asleep())
            # Wake the pusher by hand and throw it upward: it moves near its neighbours.
            dut.wake(pusher, context)
            station.plant.SetFreeBodySpatialVelocity(
                station.plant.GetMyMutableContextFromRoot(context),
                station.item_body(pusher),
                SpatialVelocity(np.zeros(3), np.array([0.0, 0.0, 0.6])),
            )
            pushed["wakes"] = dut.wakes
        elif pushed and "after" not in pushed:
            pushed["after"] = dut.wakes

    dut, _ = _simulate(station, ItemSleepConfig(wake_distance_m=0.3), until_s=1.7, on_step=push)
    # After the pusher's own wake, the sleeper woke a neighbour it came near.
    assert neighbours and pushed["after"] > pushed["wakes"]
