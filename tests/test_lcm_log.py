"""LCM log files: writer, reader, the player's timing contract, corrupt logs, the recorder."""

import numpy as np
import pytest
from drake import lcmt_drake_signal, lcmt_image_array
from lcm_helpers import H, W, frame
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmInterfaceSystem, LcmSubscriberSystem
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from shelfpick.systems.camera_source import CameraSourceConfig
from shelfpick.systems.lcm_image_codec import decode_image_array
from shelfpick.systems.lcm_log import (
    LcmLogPlayer,
    LcmLogWriter,
    add_lcm_recorder,
    message_utime,
    read_lcm_log,
)
from shelfpick.systems.lcm_robot_state import make_humanoid_kinematics_plant


class Probe(LeafSystem):
    """Records (tick time, the held message's timestamp) at every 0.1 s update."""

    def __init__(self):
        super().__init__()
        self.seen = []
        self.DeclareAbstractInputPort("message", AbstractValue.Make(lcmt_drake_signal()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(0.1, 0.0, self._update)

    def _update(self, context, state):
        self.seen.append((round(context.get_time(), 6),
                          self.get_input_port().Eval(context).timestamp))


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
    probe = builder.AddSystem(Probe())
    builder.Connect(subscriber.get_output_port(), probe.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.get_mutable_context().SetTime(-0.1)
    player = LcmLogPlayer(path, lcm, CameraSourceConfig())
    assert player.counts["HUMANOID_STATE"] == 4 and player.first_time_s == 0.0
    for k in range(5):
        player.publish_through(k * 0.1)
        simulator.AdvanceTo(k * 0.1)
    assert player.done
    assert probe.seen == [(0.0, 0), (0.1, 100000), (0.2, 200000), (0.3, 300000)]


def test_player_replays_the_configs_channels_and_counts_mistyped_events(tmp_path):
    path = tmp_path / "channels.lcmlog"
    writer = LcmLogWriter(path)
    message = lcmt_drake_signal()
    message.timestamp = 5
    writer.lcm.Publish("Q", message.encode())
    writer.lcm.Publish("IMAGES", message.encode())  # a signal on the image channel
    writer.lcm.Publish("HUMANOID_STATE", message.encode())  # not this config's channel
    writer.close()
    config = CameraSourceConfig(image_channel="IMAGES", state_channel="Q", velocity_channel="V")
    player = LcmLogPlayer(path, DrakeLcm("memq://"), config)
    assert player.counts == {"IMAGES": 0, "Q": 1, "V": 0} and player.skipped_events == 1
    assert player.first_time_s == player.last_time_s == pytest.approx(5e-6)
    with pytest.raises(ValueError, match="velocity_channel must differ from camera_source.state"):
        LcmLogPlayer(path, DrakeLcm("memq://"), CameraSourceConfig(state_channel="V",
                                                                    velocity_channel="V"))


def test_corrupt_and_missing_logs_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.lcmlog"):
        list(read_lcm_log(tmp_path / "nope.lcmlog"))
    bad = tmp_path / "bad.lcmlog"
    bad.write_bytes(b"\x00" * 40)
    with pytest.raises(ValueError, match="bad sync word 0x00000000 at byte 0"):
        list(read_lcm_log(bad))
    truncated = tmp_path / "truncated.lcmlog"
    truncated.write_bytes(b"\xed\xa1\xda\x01" + b"\x00" * 10)
    with pytest.raises(ValueError, match="truncated event header at byte 0"):
        list(read_lcm_log(truncated))


def test_recorder_writes_frames_and_joint_state_on_the_configs_channels(tmp_path):
    rgba, depth = frame(5)
    color, depth_image = ImageRgba8U(W, H), ImageDepth32F(W, H)
    color.mutable_data[:] = rgba
    depth_image.mutable_data[:, :, 0] = depth
    plant, humanoid = make_humanoid_kinematics_plant()
    x = np.concatenate([plant.GetDefaultPositions(humanoid),
                        np.zeros(plant.num_velocities(humanoid))])
    builder = DiagramBuilder()
    color_source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(color)))
    depth_source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(depth_image)))
    state_source = builder.AddSystem(ConstantVectorSource(x))
    writer = LcmLogWriter(tmp_path / "record.lcmlog")
    config = CameraSourceConfig(image_channel="IMAGES")
    add_lcm_recorder(builder, writer, color_source.get_output_port(),
                     depth_source.get_output_port(), state_source.get_output_port(), plant,
                     humanoid, 0.1, config)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.25)
    writer.close()
    events = list(read_lcm_log(tmp_path / "record.lcmlog"))
    channels = [event.channel for event in events]
    assert channels.count("IMAGES") == 3 and channels.count("HUMANOID_VELOCITY") == 3
    assert [e.timestamp_us for e in events if e.channel == "IMAGES"] == [0, 100000, 200000]
    decoded_rgba, decoded_depth = decode_image_array(
        lcmt_image_array.decode(events[-3].data), W, H)
    np.testing.assert_array_equal(decoded_rgba, rgba)
    np.testing.assert_array_equal(decoded_depth, depth)
    with pytest.raises(ValueError, match="period_s must be > 0"):
        add_lcm_recorder(DiagramBuilder(), writer, color_source.get_output_port(),
                         depth_source.get_output_port(), state_source.get_output_port(), plant,
                         humanoid, 0.0, config)
