"""The example driver publishes what the LCM camera source decodes."""

import pytest
from drake import lcmt_drake_signal, lcmt_image_array
from pydrake.lcm import DrakeLcm

from shelfpick.scenarios import example_lcm_publisher
from shelfpick.systems.camera_source import CameraSourceConfig
from shelfpick.systems.lcm_image_codec import decode_image_array


def subscribe_all(lcm, channels):
    received = {}
    for channel in channels:
        lcm.Subscribe(channel, lambda data, channel=channel: received.setdefault(
            channel, []).append(data))
    return received


def test_example_publisher_publishes_what_the_source_decodes():
    lcm = DrakeLcm("memq://")
    received = subscribe_all(lcm, ("HEAD_CAMERA_IMAGES", "HUMANOID_STATE", "HUMANOID_VELOCITY"))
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


def test_example_publisher_uses_the_configs_channels():
    lcm = DrakeLcm("memq://")
    config = CameraSourceConfig(image_channel="I", state_channel="Q", velocity_channel="V")
    received = subscribe_all(lcm, ("I", "Q", "V"))
    example_lcm_publisher.publish(lcm, frames=1, rate_hz=30.0, width=16, height=12, sleep=False,
                                  config=config)
    lcm.HandleSubscriptions(0)
    assert sorted(received) == ["I", "Q", "V"]


def test_example_publisher_command_line(capsys):
    assert example_lcm_publisher.main(["--frames", "1", "--width", "16", "--height", "12",
                                       "--rate", "1000"]) == 0
    assert "published 3 messages on memq://" in capsys.readouterr().out
