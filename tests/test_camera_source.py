"""The camera source's config and factory: one set of port names for sim, lcm and replay.

Only ``memq://`` buses and log files in ``tmp_path``: nothing leaves the process.
"""

import copy
import dataclasses

import numpy as np
import pytest
from conftest import small_scenario_text
from lcm_helpers import write_driver_log
from pydrake.common.yaml import yaml_load_typed
from pydrake.lcm import DrakeLcm
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from shelfpick.models import humanoid as humanoid_model
from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import ScenarioError, load_scenario_text
from shelfpick.systems.camera_kinematics import CameraKinematics
from shelfpick.systems.camera_source import (
    CAMERA_SOURCE_KINDS,
    CameraSourceConfig,
    add_camera_source,
)
from shelfpick.systems.lcm_log import add_lcm_recorder
from shelfpick.systems.station import nominal_humanoid_positions

SOURCE_PORTS = ("color_image", "depth_image", "X_WC", "V_WC")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario_text(small_scenario_text(width=32, height=24))


@pytest.fixture
def station(scenario):
    # One per test: a station diagram belongs to the one builder it is added to.
    return make_station(scenario)


def station_builder(station):
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station.diagram)
    return builder


def eval_port(port, root_context):
    return port.Eval(port.get_system().GetMyContextFromRoot(root_context))


# ---- the config ------------------------------------------------------------------------------


@pytest.mark.parametrize("changes, message", [
    ({"kind": "kinect"}, "camera_source.kind must be one of sim, lcm, replay, got 'kinect'"),
    ({"kind": "replay"}, "camera_source.log_file must name the LCM log for kind 'replay', "
     "got ''"),
    ({"kind": "lcm", "lcm_url": "localhost:7667"}, "camera_source.lcm_url must be an LCM URL "
     "(udpm://, memq://, file://, tcpq://), got 'localhost:7667'"),
    ({"state_channel": ""}, "camera_source.state_channel must be a non-empty string, got ''"),
    ({"image_channel": "A", "velocity_channel": "A"}, "camera_source.velocity_channel must "
     "differ from camera_source.image_channel, got 'A' for both"),
])
def test_bad_configs_name_the_field_and_value(changes, message):
    config = dataclasses.replace(CameraSourceConfig(), **changes)
    with pytest.raises(ValueError) as error:
        config.validate()
    assert str(error.value) == message
    with pytest.raises(ValueError, match=r"^head\.camera\."):
        config.validate("head.camera")


def test_good_configs_validate_and_load_typed_from_yaml():
    for kind in CAMERA_SOURCE_KINDS:
        CameraSourceConfig(kind=kind, log_file="x.lcmlog").validate()
    config = yaml_load_typed(
        schema=CameraSourceConfig,
        data="kind: lcm\nlcm_url: 'udpm://239.255.76.67:7667?ttl=0'\nrendered_images: false\n",
    )
    assert config.kind == "lcm" and not config.rendered_images and config.sensor_timing_model
    assert config.channels() == {"image_channel": "HEAD_CAMERA_IMAGES",
                                 "state_channel": "HUMANOID_STATE",
                                 "velocity_channel": "HUMANOID_VELOCITY"}


@pytest.mark.parametrize("block, message", [
    ("camera_source:\n  kind: kinect\n", "camera_source.kind must be one of sim, lcm, replay, "
     "got 'kinect'"),
    ("camera_source:\n  kind: replay\n", "camera_source.log_file must name the LCM log"),
    ("camera_source:\n  kind: lcm\n  lcm_url: 'localhost:7667'\n", "'localhost:7667'"),
    ("camera_source:\n  image_channel: A\n  state_channel: A\n", "must differ"),
    ("camera_source:\n  image_chanel: A\n", "did you mean 'image_channel'"),
])
def test_camera_source_errors_in_a_scenario_name_the_field_and_value(block, message):
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(")):
        load_scenario_text(small_scenario_text() + "\n" + block)


def test_lcm_scenario_loads():
    scenario = load_scenario_text(
        small_scenario_text() + "\ncamera_source:\n  kind: lcm\n  lcm_url: memq://\n"
        "  rendered_images: false\n")
    assert scenario.camera_source.kind == "lcm" and not scenario.camera_source.rendered_images
    assert scenario.camera_source.channels() == CameraSourceConfig().channels()


# ---- the factory -----------------------------------------------------------------------------


def test_the_three_kinds_give_the_same_port_names(scenario, station, tmp_path):
    log = tmp_path / "driver.lcmlog"
    write_driver_log(log, bad=False)
    sim_builder = station_builder(station)
    sources = {
        "sim": add_camera_source(sim_builder, CameraSourceConfig(), scenario.camera,
                                 station=station),
        "lcm": add_camera_source(DiagramBuilder(), CameraSourceConfig(kind="lcm"),
                                 scenario.camera, lcm=DrakeLcm("memq://")),
        "replay": add_camera_source(DiagramBuilder(),
                                    CameraSourceConfig(kind="replay", log_file=str(log)),
                                    scenario.camera),
    }
    for kind, source in sources.items():
        assert source.kind == kind
        for name in SOURCE_PORTS:
            assert getattr(source.ports, name).get_name() == name, (kind, name)
        assert source.ports.label_image is None and source.ports.plant_state is None
        assert isinstance(source.kinematics, CameraKinematics)
    assert sources["sim"].decoder is None and sources["sim"].message_stats is None
    assert sources["sim"].kinematics_plant is station.plant
    for kind in ("lcm", "replay"):
        assert sources[kind].message_stats.get_name() == "message_stats"
        assert sources[kind].robot_state_stats.get_name() == "robot_state_stats"
    assert sources["replay"].player.counts["HEAD_CAMERA_IMAGES"] == 12
    assert sources["lcm"].player is None


def test_only_sim_has_the_label_image(scenario, station):
    with_labels = add_camera_source(station_builder(station), CameraSourceConfig(),
                                    scenario.camera, station=station, with_label_image=True)
    assert with_labels.ports.label_image.get_name() == "catalog_label_image"
    with pytest.raises(ValueError, match="camera_source.kind must be 'sim' for it, got 'lcm'"):
        add_camera_source(DiagramBuilder(), CameraSourceConfig(kind="lcm"), scenario.camera,
                          lcm=DrakeLcm("memq://"), with_label_image=True)


def test_lcm_in_a_pick_takes_the_images_only_and_the_pose_from_the_simulated_robot(
        scenario, station):
    builder = station_builder(station)
    source = add_camera_source(builder, CameraSourceConfig(kind="lcm"), scenario.camera,
                               station=station, lcm=DrakeLcm("memq://"))
    assert source.ports.X_WC.get_system() is station.diagram
    assert source.state_receiver is None and source.decoder is not None
    names = {system.get_name() for system in builder.GetSystems()}
    assert names == {"station", "camera_kinematics", "lcm_interface", "lcm_image_subscriber",
                     "lcm_image_decoder"}


def a_posture(station):
    q = humanoid_model.positions_from_joint_values(
        station.plant, station.humanoid,
        {"head_pan": 0.3, "head_tilt": 0.5, "squat": -0.05, "waist_yaw": 0.1},
        nominal_humanoid_positions(station))
    v = np.linspace(-0.3, 0.4, station.plant.num_velocities(station.humanoid))
    return q, v


def published_sim_frame(scenario, station, bus):
    """The sim source's ports at one posture, and what the recorder published of that instant."""
    builder = station_builder(station)
    sim = add_camera_source(builder, CameraSourceConfig(), scenario.camera, station=station)
    port = station.diagram.GetOutputPort
    add_lcm_recorder(builder, bus, port("color_image"), port("depth_image"),
                     port("humanoid_state"), station.plant, station.humanoid,
                     scenario.camera_period_s, CameraSourceConfig())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    context.SetTime(0.5)
    q, v = a_posture(station)
    plant_context = station.plant.GetMyContextFromRoot(context)
    station.plant.SetPositions(plant_context, station.humanoid, q)
    station.plant.SetVelocities(plant_context, station.humanoid, v)
    received = []
    bus.SubscribeAllChannels(lambda channel, data: received.append((channel, data)))
    diagram.ForcedPublish(context)
    bus.HandleSubscriptions(0)
    expected = {name: eval_port(getattr(sim.ports, name), context) for name in SOURCE_PORTS}
    return expected, received


def test_sim_and_an_lcm_published_copy_of_its_frames_give_the_same_images_and_poses(
        scenario, station):
    expected, received = published_sim_frame(scenario, station, DrakeLcm("memq://"))
    assert sorted(channel for channel, _ in received) == sorted(
        CameraSourceConfig().channels().values())
    assert np.linalg.norm(expected["V_WC"]) > 0.1  # the head is moving: V_WC is compared

    bus = DrakeLcm("memq://")
    builder = DiagramBuilder()
    lcm = add_camera_source(builder, CameraSourceConfig(kind="lcm"), scenario.camera,
                            lcm=bus, robot=scenario.robot)
    simulator = Simulator(builder.Build())
    for channel, data in received:
        bus.Publish(channel, data)
    simulator.AdvanceTo(0.01)
    context = simulator.get_context()
    got = {name: eval_port(getattr(lcm.ports, name), context) for name in SOURCE_PORTS}
    np.testing.assert_array_equal(got["color_image"].data, expected["color_image"].data)
    np.testing.assert_array_equal(got["depth_image"].data, expected["depth_image"].data)
    np.testing.assert_array_equal(got["X_WC"].GetAsMatrix4(), expected["X_WC"].GetAsMatrix4())
    np.testing.assert_allclose(got["V_WC"], expected["V_WC"], atol=1e-12)
    simulator.AdvanceTo(0.02)  # the statistics count a message at the step after it arrived
    stats = eval_port(lcm.message_stats, context)
    assert stats.frames_accepted == 1 and stats.total_rejected == 0


def test_replay_publishes_the_log_as_simulated_time_reaches_it(scenario, tmp_path):
    log = tmp_path / "driver.lcmlog"
    write_driver_log(log)
    builder = DiagramBuilder()
    source = add_camera_source(builder, CameraSourceConfig(kind="replay", log_file=str(log)),
                               scenario.camera, robot=scenario.robot)
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    period = scenario.camera_period_s
    context.SetTime(-period)
    for k in range(13):  # the last tick counts the message of the one before
        source.player.publish_through(k * period)
        simulator.AdvanceTo(k * period)
    assert source.player.done
    np.testing.assert_array_equal(eval_port(source.ports.color_image, context).data[0, 0],
                                  [90] * 4)
    np.testing.assert_array_equal(eval_port(source.ports.V_WC, context), np.zeros(6))
    assert np.all(np.isfinite(eval_port(source.ports.X_WC, context).GetAsMatrix4()))
    stats = eval_port(source.message_stats, context)
    assert stats.frames_accepted == 10 and stats.rejected["wrong_size"] == 1


def test_bad_factory_arguments_are_named(scenario, station, tmp_path):
    camera = scenario.camera
    with pytest.raises(ValueError, match="camera_source.kind 'sim' needs the station"):
        add_camera_source(DiagramBuilder(), CameraSourceConfig(), camera)
    with pytest.raises(ValueError, match="add station.diagram to the builder first"):
        add_camera_source(DiagramBuilder(), CameraSourceConfig(), camera, station=station)
    with pytest.raises(ValueError, match="'replay' is for `shelfpick perceive"):
        add_camera_source(station_builder(station),
                          CameraSourceConfig(kind="replay", log_file="x.lcmlog"), camera,
                          station=station)
    with pytest.raises(ValueError, match=r"^scenario\.camera_source\.kind must be one of"):
        add_camera_source(DiagramBuilder(), CameraSourceConfig(kind="kinect"), camera,
                          prefix="scenario.camera_source")
    with pytest.raises(FileNotFoundError, match="missing.lcmlog"):
        add_camera_source(DiagramBuilder(), CameraSourceConfig(
            kind="replay", log_file=str(tmp_path / "missing.lcmlog")), camera)


def test_the_sensor_offset_reaches_the_lcm_sources_pose(scenario):
    moved = copy.deepcopy(scenario.camera)
    moved.X_PB.translation = [0.0, 0.0, 0.02]
    builder = DiagramBuilder()
    plain = add_camera_source(builder, CameraSourceConfig(kind="lcm"), scenario.camera,
                              lcm=DrakeLcm("memq://"))
    offset = add_camera_source(DiagramBuilder(), CameraSourceConfig(kind="lcm"), moved,
                               lcm=DrakeLcm("memq://"))
    state = np.zeros(plain.kinematics.get_input_port().size())
    X_WC = []
    for source in (plain, offset):
        context = source.kinematics.CreateDefaultContext()
        source.kinematics.get_input_port().FixValue(context, state)
        X_WC.append(source.kinematics.GetOutputPort("X_WC").Eval(context))
    X_CameraSensor = X_WC[0].inverse() @ X_WC[1]
    np.testing.assert_allclose(X_CameraSensor.GetAsMatrix4(),
                               RigidTransform([0.0, 0.0, 0.02]).GetAsMatrix4(), atol=1e-12)
