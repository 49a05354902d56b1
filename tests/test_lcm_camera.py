"""The LCM camera source: messages, decoder, joint-state kinematics, log record/replay, perceive.

Only ``memq://`` buses and log files in ``tmp_path``: nothing leaves the process.
"""

import json

import numpy as np
import pytest
from conftest import small_scenario_text
from drake import lcmt_drake_signal, lcmt_image, lcmt_image_array
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmInterfaceSystem, LcmSubscriberSystem

from shelfpick.models import humanoid as humanoid_model
from shelfpick.scenarios.schema import ScenarioError, load_scenario_text
from shelfpick.systems.camera_source import (
    BadImageMessage,
    HumanoidCameraKinematics,
    HumanoidStateToLcm,
    LcmChannels,
    LcmImageArrayDecoder,
    LcmLogPlayer,
    LcmLogWriter,
    LcmRobotStateReceiver,
    decode_image_array,
    encode_image_array,
    make_humanoid_kinematics_plant,
    message_utime,
    read_lcm_log,
)

W, H = 8, 6


def frame(seed: int = 0):
    rng = np.random.default_rng(seed)
    rgba = rng.integers(0, 256, (H, W, 4), dtype=np.uint8)
    depth = rng.uniform(0.3, 2.0, (H, W)).astype(np.float32)
    depth[0, 0], depth[0, 1] = np.nan, np.inf
    return rgba, depth


# ---- messages ----------------------------------------------------------------------------------


def test_decode_reads_drakes_own_encoder_exactly():
    from pydrake.systems.sensors import (
        ImageDepth32F,
        ImageRgba8U,
        ImageToLcmImageArrayT,
        PixelType,
    )

    rgba, depth = frame()
    encoder = ImageToLcmImageArrayT(do_compress=True)
    color_port = encoder.DeclareImageInputPort[PixelType.kRgba8U]("color")
    depth_port = encoder.DeclareImageInputPort[PixelType.kDepth32F]("depth")
    # Drake's encoder outputs a C++ message: publish it and read the bytes back in Python.
    builder = DiagramBuilder()
    builder.AddSystem(encoder)
    lcm = DrakeLcm("memq://")
    from pydrake.systems.lcm import LcmPublisherSystem

    publisher = builder.AddSystem(LcmPublisherSystem.Make(
        "IMAGES", lcmt_image_array, lcm, publish_period=0.1, use_cpp_serializer=True))
    builder.Connect(encoder.get_output_port(), publisher.get_input_port())
    builder.ExportInput(color_port, "color")
    builder.ExportInput(depth_port, "depth")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    color_image, depth_image = ImageRgba8U(W, H), ImageDepth32F(W, H)
    color_image.mutable_data[:] = rgba
    depth_image.mutable_data[:, :, 0] = depth
    diagram.GetInputPort("color").FixValue(context, color_image)
    diagram.GetInputPort("depth").FixValue(context, depth_image)
    received = []
    lcm.Subscribe("IMAGES", lambda data: received.append(data))
    diagram.ForcedPublish(context)
    lcm.HandleSubscriptions(0)
    message = lcmt_image_array.decode(received[0])
    decoded_rgba, decoded_depth = decode_image_array(message, W, H)
    np.testing.assert_array_equal(decoded_rgba, rgba)
    np.testing.assert_array_equal(decoded_depth, depth)  # NaN == NaN here


def test_16u_millimeters_and_rgb_and_padding_decode_to_meters():
    rgba, depth = frame(1)
    message = encode_image_array(rgba[:, :, :3], depth, utime=5, depth_16u_mm=True,
                                 compress=False)
    decoded_rgba, decoded_depth = decode_image_array(message, W, H)
    np.testing.assert_array_equal(decoded_rgba[:, :, :3], rgba[:, :, :3])
    assert np.all(decoded_rgba[:, :, 3] == 255)
    # 1 mm quantization; NaN -> 0 (no return); +inf -> 65535 -> +inf.
    finite = np.isfinite(depth)
    np.testing.assert_allclose(decoded_depth[finite], depth[finite], atol=0.0005)
    assert decoded_depth[0, 0] == 0.0 and decoded_depth[0, 1] == np.inf

    # Rows padded to 40 bytes (row_stride > width * 4): the padding is skipped.
    color = message.images[0]
    padded = lcmt_image_array.decode(
        encode_image_array(rgba, depth, utime=5, compress=False).encode()
    )
    color = padded.images[0]
    rows = np.frombuffer(color.data, np.uint8).reshape(H, W * 4)
    color.data = np.concatenate([rows, np.zeros((H, 8), np.uint8)], axis=1).tobytes()
    color.row_stride, color.size = W * 4 + 8, len(color.data)
    np.testing.assert_array_equal(decode_image_array(padded, W, H)[0], rgba)


def bad_messages():
    """(reason, message) pairs: each is one way a driver's message goes wrong."""
    rgba, depth = frame(2)

    def fresh():
        return lcmt_image_array.decode(encode_image_array(rgba, depth, utime=7).encode())

    wrong_size = lcmt_image_array.decode(
        encode_image_array(np.zeros((H, W + 1, 4), np.uint8), np.ones((H, W + 1)), 7).encode()
    )
    truncated = lcmt_image_array.decode(
        encode_image_array(rgba, depth, utime=7, compress=False).encode())
    truncated.images[1].data = truncated.images[1].data[:-3]
    truncated.images[1].size = len(truncated.images[1].data)
    bad_size_field = fresh()
    bad_size_field.images[0].size += 1
    jpeg = fresh()
    jpeg.images[0].compression_method = lcmt_image.COMPRESSION_METHOD_JPEG
    float_color = fresh()
    float_color.images[0].channel_type = lcmt_image.CHANNEL_TYPE_FLOAT32
    int_depth = fresh()
    int_depth.images[1].channel_type = lcmt_image.CHANNEL_TYPE_INT32
    no_depth = fresh()
    no_depth.images = no_depth.images[:1]
    no_depth.num_images = 1
    corrupt_zlib = fresh()
    corrupt_zlib.images[1].data = corrupt_zlib.images[1].data[:-3]
    corrupt_zlib.images[1].size = len(corrupt_zlib.images[1].data)
    no_color = fresh()
    no_color.images[0].pixel_format = lcmt_image.PIXEL_FORMAT_LABEL
    return [
        ("wrong_size", wrong_size, "9x6"), ("wrong_size", truncated, "bytes"),
        ("wrong_size", bad_size_field, "size field"), ("encoding", jpeg, "compression_method 2"),
        ("encoding", float_color, "UINT8"), ("encoding", int_depth, "channel_type 4"),
        ("missing_image", no_depth, "no depth"), ("missing_image", no_color, "no color"),
        ("encoding", corrupt_zlib, "bad zlib data"),
    ]


@pytest.mark.parametrize("reason, message, text", bad_messages())
def test_bad_messages_name_their_reason_and_value(reason, message, text):
    with pytest.raises(BadImageMessage, match=text) as error:
        decode_image_array(message, W, H)
    assert error.value.reason == reason


def test_decoder_skips_bad_messages_holds_the_last_good_frame_and_counts_them():
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    subscriber = builder.AddSystem(LcmSubscriberSystem.Make("IMAGES", lcmt_image_array, lcm))
    decoder = builder.AddSystem(LcmImageArrayDecoder(W, H))
    builder.Connect(subscriber.get_output_port(), decoder.GetInputPort("image_array"))
    simulator = Simulator(builder.Build())
    context = decoder.GetMyContextFromRoot(simulator.get_context())
    assert decoder.GetOutputPort("color_image").Eval(context).width() == 0  # nothing yet

    good_rgba, good_depth = frame(3)
    sequence = [(None, encode_image_array(good_rgba, good_depth, utime=100_000))]
    sequence += [(reason, message) for reason, message, _ in bad_messages()[::3]]
    for index, (_, message) in enumerate(sequence):
        message.header.utime = 100_000 * (index + 1)
        lcm.Publish("IMAGES", message.encode())
        simulator.AdvanceTo(0.1 * (index + 1))
        # Every output is the good frame: a bad one never reaches perception.
        np.testing.assert_array_equal(
            decoder.GetOutputPort("color_image").Eval(context).data, good_rgba)
        assert decoder.GetOutputPort("frame_time_s").Eval(context)[0] == pytest.approx(0.1)
    simulator.AdvanceTo(1.0)
    stats = decoder.GetOutputPort("message_stats").Eval(context)
    assert stats.messages == 4 and stats.frames_accepted == 1
    assert stats.rejected == {"missing_image": 1, "wrong_size": 1, "encoding": 1}
    assert stats.total_rejected == 3 and "no depth image" in stats.last_error


# ---- joint state and kinematics --------------------------------------------------------------


@pytest.fixture(scope="module")
def station():
    from shelfpick.systems.station import build_station

    return build_station(load_scenario_text(small_scenario_text()))


def a_posture(station):
    from shelfpick.systems.station import nominal_humanoid_positions

    q = nominal_humanoid_positions(station)
    return humanoid_model.positions_from_joint_values(
        station.plant, station.humanoid,
        {"head_pan": 0.3, "head_tilt": 0.4, "squat": -0.07, "waist_yaw": 0.1}, q,
    )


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

    kinematics = HumanoidCameraKinematics(kinematics_plant, kinematics_humanoid)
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
    receiver = LcmRobotStateReceiver(plant, humanoid)
    context = receiver.CreateDefaultContext()
    state = lcmt_drake_signal()
    state.timestamp, state.dim = 10, 2
    state.coord, state.val = ["head_pan", "antenna"], [0.2, 1.0]
    receiver.GetInputPort("robot_state").FixValue(context, state)
    receiver.GetInputPort("robot_velocity").FixValue(context, lcmt_drake_signal())
    x = receiver.GetOutputPort("humanoid_state").Eval(context)
    num_q = plant.num_positions(humanoid)
    assert np.all(np.isnan(x[num_q:]))  # no velocity yet: the gate sees "moving"
    stats = receiver.GetOutputPort("robot_state_stats").Eval(context)
    assert stats.unknown_joints == ("antenna",)
    pan = plant.GetJointByName("head_pan", humanoid)
    assert x[[i for n, i, _ in _indices(plant, humanoid) if n == "head_pan"][0]] == 0.2
    assert pan.num_positions() == 1
    kinematics = HumanoidCameraKinematics(plant, humanoid, RigidTransform(RollPitchYaw(0, 0, 0),
                                                                          [0, 0, 0.01]))
    kinematics_context = kinematics.CreateDefaultContext()
    kinematics.get_input_port().FixValue(kinematics_context, x)
    assert np.all(np.isnan(kinematics.GetOutputPort("V_WC").Eval(kinematics_context)))


def _indices(plant, humanoid):
    from shelfpick.systems.camera_source import joint_state_indices

    return joint_state_indices(plant, humanoid)


# ---- logs ---------------------------------------------------------------------------------------


def test_log_writer_and_player_deliver_each_message_at_its_tick(tmp_path):
    """The timing contract: the updates at t see the messages of utime <= t, not later ones."""
    path = tmp_path / "ticks.lcmlog"
    writer = LcmLogWriter(path)
    for k in range(4):
        message = lcmt_drake_signal()
        message.timestamp = int(k * 0.1 * 1e6)
        writer.lcm.Publish("HUMANOID_STATE", message.encode())
        writer.write_pending(k * 0.1)
    writer.lcm.Publish("OTHER", b"not replayed")
    writer.close()
    events = list(read_lcm_log(path))
    assert [e.timestamp_us for e in events] == [0, 100000, 200000, 300000, 300000]
    assert message_utime(lcmt_drake_signal, events[2].data) == 200000
    assert message_utime(lcmt_image_array, events[2].data) is None  # another type

    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    subscriber = builder.AddSystem(
        LcmSubscriberSystem.Make("HUMANOID_STATE", lcmt_drake_signal, lcm))

    class Probe(LeafSystem):
        def __init__(self):
            super().__init__()
            self.seen = []
            self.DeclareAbstractInputPort("message", AbstractValue.Make(lcmt_drake_signal()))
            self.DeclarePeriodicUnrestrictedUpdateEvent(0.1, 0.0, self._update)

        def _update(self, context, state):
            self.seen.append((round(context.get_time(), 6),
                              self.get_input_port().Eval(context).timestamp))

    probe = builder.AddSystem(Probe())
    builder.Connect(subscriber.get_output_port(), probe.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.get_mutable_context().SetTime(-0.1)
    player = LcmLogPlayer(path, lcm, LcmChannels())
    assert player.counts["HUMANOID_STATE"] == 4 and player.first_time_s == 0.0
    for k in range(5):
        player.publish_through(k * 0.1)
        simulator.AdvanceTo(k * 0.1)
    assert player.done
    assert probe.seen == [(0.0, 0), (0.1, 100000), (0.2, 200000), (0.3, 300000)]


def test_corrupt_and_missing_logs_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.lcmlog"):
        list(read_lcm_log(tmp_path / "nope.lcmlog"))
    bad = tmp_path / "bad.lcmlog"
    bad.write_bytes(b"\x00" * 40)
    with pytest.raises(ValueError, match="bad sync word 0x00000000 at byte 0"):
        list(read_lcm_log(bad))


# ---- scenario ----------------------------------------------------------------------------------


@pytest.mark.parametrize("block, message", [
    ("camera_source:\n  kind: kinect\n", "camera_source.kind must be one of sim, lcm, replay, "
     "got 'kinect'"),
    ("camera_source:\n  kind: replay\n", "camera_source.log_file is needed"),
    ("camera_source:\n  kind: lcm\n  lcm_url: 'localhost:7667'\n", "'localhost:7667'"),
    ("camera_source:\n  image_channel: A\n  state_channel: A\n", "channels must differ"),
    ("camera_source:\n  image_chanel: A\n", "did you mean 'image_channel'"),
])
def test_camera_source_errors_name_the_field_and_value(block, message):
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(")):
        load_scenario_text(small_scenario_text() + "\n" + block)


def test_lcm_scenario_loads():
    scenario = load_scenario_text(
        small_scenario_text() + "\ncamera_source:\n  kind: lcm\n  lcm_url: memq://\n"
        "  rendered_images: false\n")
    assert scenario.camera_source.kind == "lcm" and not scenario.camera_source.rendered_images
    assert LcmChannels.from_spec(scenario.camera_source) == LcmChannels()


# ---- the example publisher ---------------------------------------------------------------------


def test_example_publisher_publishes_what_the_source_decodes():
    from shelfpick.scenarios import example_lcm_publisher

    lcm = DrakeLcm("memq://")
    received = {}
    for channel in ("HEAD_CAMERA_IMAGES", "HUMANOID_STATE", "HUMANOID_VELOCITY"):
        lcm.Subscribe(channel, lambda data, channel=channel: received.setdefault(
            channel, []).append(data))
    count = example_lcm_publisher.publish(lcm, frames=2, rate_hz=30.0, width=16, height=12,
                                          sleep=False)
    lcm.HandleSubscriptions(0)
    assert count == 6 and all(len(v) == 2 for v in received.values())
    rgba, depth = decode_image_array(
        lcmt_image_array.decode(received["HEAD_CAMERA_IMAGES"][1]), 16, 12)
    assert rgba.shape == (12, 16, 4) and depth[5, 8] == pytest.approx(1.2)
    assert depth[5, 0] == 0.0  # the NaN edge went out as 0 mm: no return
    state = lcmt_drake_signal.decode(received["HUMANOID_STATE"][0])
    assert state.coord == ["head_pan", "head_tilt"]


# ---- perceive from a log -----------------------------------------------------------------------


class ConstantPredictor:
    """A stand-in FCN: every pixel is background with probability 0.9."""

    def predict(self, rgb):
        probabilities = np.full((*rgb.shape[:2], 40), 0.1 / 39, np.float32)
        probabilities[:, :, 0] = 0.9
        return probabilities


def write_driver_log(log, bad: bool = True) -> None:
    """12 frames of a gray wall 1 m away at 30 Hz (32 x 24), the 4th with an unknown depth
    encoding and the 6th of the wrong size when ``bad``; the head at rest."""
    writer = LcmLogWriter(log)
    rgba = np.full((24, 32, 4), 90, np.uint8)
    depth = np.full((24, 32), 1.0, np.float32)
    state = lcmt_drake_signal()
    state.dim, state.coord, state.val = 1, ["head_pan"], [0.0]
    period = 1.0 / 30.0
    for k in range(12):
        utime = int(k * period * 1e6)
        message = encode_image_array(rgba, depth, utime)
        if bad and k == 3:
            message.images[1].channel_type = lcmt_image.CHANNEL_TYPE_INT8  # encoding
        if bad and k == 5:
            message = encode_image_array(rgba[:, :16], depth[:, :16], utime)  # wrong size
        writer.lcm.Publish("HEAD_CAMERA_IMAGES", message.encode())
        state.timestamp = utime
        writer.lcm.Publish("HUMANOID_STATE", state.encode())
        writer.lcm.Publish("HUMANOID_VELOCITY", state.encode())  # head_pan at rest
        writer.write_pending(k * period)
    writer.close()


def test_perceive_reports_bad_messages_in_fusion_stats_and_goes_on(tmp_path):
    from shelfpick.scenarios.perceive_runner import run_perceive

    scenario = load_scenario_text(small_scenario_text(width=32, height=24))
    log = tmp_path / "driver.lcmlog"
    write_driver_log(log)
    result = run_perceive(scenario, log, tmp_path / "out", use_meshcat=False,
                          predictor=ConstantPredictor(), show_progress=False)
    stats = result["fusion_stats"]
    assert stats["frames_skipped"]["bad_message"] == 2
    assert stats["camera_messages"]["rejected"] == {"missing_image": 0, "wrong_size": 1,
                                                   "encoding": 1}
    assert stats["camera_messages"]["frames_accepted"] == 10
    assert "16x24" in stats["camera_messages"]["last_error"]
    # The run went on to the end of the log, one gate decision per tick: the 0.3 s dwell
    # (ticks 0..8), then no clip box (the wall shows no checkerboard: ticks 9..11).
    assert stats["frames_fused"] == 0
    assert stats["frames_skipped"]["dwell"] == 9 and stats["frames_skipped"]["no_clip_box"] == 3
    assert result["replay"]["messages"]["HEAD_CAMERA_IMAGES"] == 12
    assert result["centroid_W"] is None and result["shelf"]["source"] == "none"
    saved = json.loads((tmp_path / "out" / "result.json").read_text())
    assert saved["fusion_stats"] == stats


def test_perceive_command_writes_result_and_meshcat(tmp_path, capsys):
    from shelfpick.scenarios.cli import main

    scenario = tmp_path / "small.yaml"
    scenario.write_text(small_scenario_text(width=32, height=24))
    log = tmp_path / "driver.lcmlog"
    write_driver_log(log, bad=False)
    out = tmp_path / "out"
    code = main(["perceive", "--lcm-log", str(log), "--scenario", str(scenario), "--out",
                 str(out)])
    assert code == 1  # a wall without the shelf: no target, said so, nothing crashed
    assert "not found; 0 frames fused, 0 bad messages skipped" in capsys.readouterr().out
    result = json.loads((out / "result.json").read_text())
    assert result["files"] == ["meshcat.html", "result.json"]  # no map: nothing was fused
    assert (out / "meshcat.html").read_text().startswith("<")


def test_perceive_command_names_a_missing_log(tmp_path, capsys):
    from shelfpick.scenarios.cli import main

    code = main(["perceive", "--lcm-log", str(tmp_path / "missing.lcmlog"), "--no-meshcat",
                 "--out", str(tmp_path / "out")])
    assert code == 2
    assert "missing.lcmlog" in capsys.readouterr().err


# ---- the pick's wiring --------------------------------------------------------------------------


def test_pick_diagram_with_the_lcm_source_changes_the_source_block_only():
    from shelfpick.scenarios.pick_runner import build_pick_diagram

    sim = build_pick_diagram(load_scenario_text(small_scenario_text()))
    lcm = build_pick_diagram(load_scenario_text(
        small_scenario_text() + "\ncamera_source:\n  kind: lcm\n  lcm_url: memq://\n"))

    def systems(pick):
        # By qualified name: the target segment's class is made per diagram.
        return {system.get_name(): f"{type(system).__module__}.{type(system).__qualname__}"
                for system in pick.diagram.GetSystems()}

    sim_systems, lcm_systems = systems(sim), systems(lcm)
    assert set(lcm_systems) - set(sim_systems) == {
        "lcm_interface", "lcm_image_subscriber", "lcm_image_decoder"}
    assert set(sim_systems) <= set(lcm_systems)
    for name, kind in sim_systems.items():
        assert lcm_systems[name] == kind, name
    assert type(lcm.controller).__name__ == "PickingController"

    with pytest.raises(ValueError, match="'replay' is for `shelfpick perceive"):
        build_pick_diagram(load_scenario_text(
            small_scenario_text() + "\ncamera_source:\n  kind: replay\n  log_file: x.lcmlog\n"))


# ---- acceptance: a recorded sim look-around replays to the same map ----------------------------


def record_look_around(scenario, log_path, view_s: float = 1.0):
    """Simulates a short look-around (the checkerboard view, then 3 views into the target bin)
    with the sim camera source feeding the pick's perception, recording to ``log_path``.

    Returns:
        ``(end time, fused map, fusion stats, fusion centroid)``.
    """
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from shelfpick.planning.look_around import (
        LookAroundConfig,
        localization_viewpoints,
        look_around_viewpoints,
    )
    from shelfpick.scenarios.perceive_runner import camera_intrinsics_for
    from shelfpick.scenarios.pick_runner import perception_config_for
    from shelfpick.systems.camera_source import add_lcm_recorder
    from shelfpick.systems.perception_diagram import CameraSourcePorts, add_perception
    from shelfpick.systems.station import (
        build_station,
        humanoid_desired_state,
        nominal_humanoid_positions,
    )

    station = build_station(scenario)
    plant, humanoid = station.plant, station.humanoid
    q0 = nominal_humanoid_positions(station)
    # The test scripts the views from the true shelf pose; perception never sees it.
    board_view = localization_viewpoints(plant, humanoid, q0, station.X_WShelf)[4]
    bin_views = look_around_viewpoints(
        plant, humanoid, q0, station.X_WShelf, scenario.target.bin,
        LookAroundConfig(standing_heights_lowered_m=[0.05],
                         head_pitch_offsets_deg=[-15.0, 0.0, 15.0]))
    postures = [humanoid_model.positions_from_joint_values(plant, humanoid, v.joint_values(), q0)
                for v in [board_view, *bin_views]]
    breaks = [0.0, 0.6, *(0.6 + view_s * (i + 1) for i in range(3))]
    set_points = np.stack([humanoid_desired_state(plant, humanoid, q)
                           for q in [*postures, postures[-1]]], axis=1)

    builder = DiagramBuilder()
    station_system = builder.AddNamedSystem("station", station.diagram)
    schedule = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, set_points)))
    builder.Connect(schedule.get_output_port(),
                    station_system.GetInputPort("humanoid_desired_state"))
    port = station_system.GetOutputPort
    perception = add_perception(
        builder,
        CameraSourcePorts(color_image=port("color_image"), depth_image=port("depth_image"),
                          X_WC=port("X_WC"), plant_state=port("plant_state")),
        camera_intrinsics_for(scenario), perception_config_for(scenario, "fcn"),
        plant=plant, camera_frame=plant.GetFrameByName(humanoid_model.CAMERA_FRAME, humanoid),
    )
    writer = LcmLogWriter(log_path)
    add_lcm_recorder(builder, writer, port("color_image"), port("depth_image"),
                     port("humanoid_state"), plant, humanoid, 1.0 / scenario.camera.fps)
    simulator = Simulator(builder.Build())
    plant.SetPositions(plant.GetMyContextFromRoot(simulator.get_mutable_context()), humanoid,
                       postures[0])
    simulator.AdvanceTo(breaks[-1])
    writer.close()
    fusion_context = perception.fusion.GetMyContextFromRoot(simulator.get_context())
    return (
        breaks[-1],
        perception.map.Eval(fusion_context),
        perception.fusion_stats.Eval(fusion_context),
        perception.centroid_W.Eval(fusion_context),
    )


@pytest.mark.slow
def test_replaying_a_recorded_look_around_gives_the_same_map_voxel_for_voxel(tmp_path):
    from shelfpick.scenarios.perceive_runner import run_perceive
    from shelfpick.scenarios.pick_runner import target_segment_mask

    scenario = load_scenario_text(small_scenario_text(settle_time_s=0.2))
    log = tmp_path / "look_around.lcmlog"
    end_s, sim_map, sim_stats, sim_centroid = record_look_around(scenario, log)
    assert sim_stats.frames_fused == 4  # the board view and the 3 bin views, with the FCN

    result = run_perceive(scenario, log, tmp_path / "perceive", use_meshcat=False,
                          until_s=end_s, show_progress=False)
    replayed = load_map(tmp_path / "perceive" / "map.npz")
    stats = result["fusion_stats"]
    assert stats["frames_fused"] == sim_stats.frames_fused
    assert {k: v for k, v in stats["frames_skipped"].items() if k != "bad_message"} == dict(
        sim_stats.frames_skipped)
    assert stats["frames_skipped"]["bad_message"] == 0
    np.testing.assert_array_equal(replayed.grid.X_WBox, sim_map.grid.X_WBox)
    np.testing.assert_array_equal(replayed.log_odds, sim_map.log_odds)
    np.testing.assert_array_equal(replayed.hit_count, sim_map.hit_count)
    np.testing.assert_array_equal(replayed.miss_count, sim_map.miss_count)
    np.testing.assert_array_equal(result["map_centroid_W"], sim_centroid)
    # The target segment the pick reaches to: same voxels, same centroid.
    label = target_label_of(scenario)
    sim_mask = target_segment_mask(sim_map, label, scenario.map.solid_completion)
    assert sim_mask.any()
    np.testing.assert_array_equal(
        target_segment_mask(replayed, label, scenario.map.solid_completion), sim_mask)
    sim_segment_centroid = sim_map.grid.centers_W(np.flatnonzero(sim_mask.reshape(-1))).astype(
        np.float32).astype(np.float64).mean(axis=0)
    np.testing.assert_array_equal(result["centroid_W"], sim_segment_centroid)


def load_map(path):
    from shelfpick.perception.label_map import LabelOccupancyMap

    return LabelOccupancyMap.load(path)


def target_label_of(scenario) -> int:
    from shelfpick.models.catalog import item_by_name

    return item_by_name(scenario.target.item).label
