"""The LCM camera driver's decoder: bad messages skipped and counted, the last good frame held."""

import numpy as np
import pytest
from drake import lcmt_image_array
from lcm_helpers import H, W, bad_messages, frame
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from shelfpick.systems.lcm_camera_driver import LcmImageArrayDecoder, add_lcm_image_ports
from shelfpick.systems.lcm_image_codec import encode_image_array


def test_decoder_alone_decodes_the_message_it_holds():
    dut = LcmImageArrayDecoder(W, H)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("image_array").FixValue(context, lcmt_image_array())
    assert dut.GetOutputPort("color_image").Eval(context).width() == 0  # nothing yet
    assert np.isnan(dut.GetOutputPort("frame_time_s").Eval(context)[0])
    rgba, depth = frame(4)
    dut.GetInputPort("image_array").FixValue(context, encode_image_array(rgba, depth, 250_000))
    np.testing.assert_array_equal(dut.GetOutputPort("color_image").Eval(context).data, rgba)
    np.testing.assert_array_equal(dut.GetOutputPort("depth_image").Eval(context).data[:, :, 0],
                                  depth)
    assert dut.GetOutputPort("frame_time_s").Eval(context)[0] == 0.25


@pytest.mark.parametrize("width, height", [(0, 6), (8, -1), (8.5, 6)])
def test_decoder_rejects_a_bad_image_size(width, height):
    with pytest.raises(ValueError, match="positive integers"):
        LcmImageArrayDecoder(width, height)


def test_decoder_skips_bad_messages_holds_the_last_good_frame_and_counts_them():
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    decoder = add_lcm_image_ports(builder, lcm, "IMAGES", W, H)
    assert decoder.get_name() == "lcm_image_decoder"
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
