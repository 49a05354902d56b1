"""The ``lcmt_image_array`` wire format: Drake's encoder read exactly, formats, bad messages."""

import numpy as np
import pytest
from drake import lcmt_image_array
from lcm_helpers import H, W, bad_messages, frame
from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmPublisherSystem
from pydrake.systems.sensors import (
    ImageDepth32F,
    ImageRgba8U,
    ImageToLcmImageArrayT,
    PixelType,
)

from shelfpick.systems.lcm_image_codec import (
    REJECT_REASONS,
    BadImageMessage,
    CameraMessageStats,
    decode_image_array,
    encode_image_array,
)


def test_decode_reads_drakes_own_encoder_exactly():
    rgba, depth = frame()
    encoder = ImageToLcmImageArrayT(do_compress=True)
    color_port = encoder.DeclareImageInputPort[PixelType.kRgba8U]("color")
    depth_port = encoder.DeclareImageInputPort[PixelType.kDepth32F]("depth")
    # Drake's encoder outputs a C++ message: publish it and read the bytes back in Python.
    builder = DiagramBuilder()
    builder.AddSystem(encoder)
    lcm = DrakeLcm("memq://")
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
    padded = lcmt_image_array.decode(
        encode_image_array(rgba, depth, utime=5, compress=False).encode()
    )
    color = padded.images[0]
    rows = np.frombuffer(color.data, np.uint8).reshape(H, W * 4)
    color.data = np.concatenate([rows, np.zeros((H, 8), np.uint8)], axis=1).tobytes()
    color.row_stride, color.size = W * 4 + 8, len(color.data)
    np.testing.assert_array_equal(decode_image_array(padded, W, H)[0], rgba)


@pytest.mark.parametrize("reason, message, text", bad_messages())
def test_bad_messages_name_their_reason_and_value(reason, message, text):
    with pytest.raises(BadImageMessage, match=text) as error:
        decode_image_array(message, W, H)
    assert error.value.reason == reason
    assert reason in REJECT_REASONS


def test_encoder_rejects_mismatched_images_naming_the_shapes():
    with pytest.raises(ValueError, match=r"\(6, 8\), got \(6, 7, 4\)"):
        encode_image_array(np.zeros((H, W - 1, 4), np.uint8), np.ones((H, W)), utime=0)


def test_message_stats_start_empty_and_count_all_reasons():
    stats = CameraMessageStats()
    assert stats.rejected == dict.fromkeys(REJECT_REASONS, 0) and stats.total_rejected == 0
    assert stats.as_dict() == {"messages": 0, "frames_accepted": 0,
                               "rejected": dict.fromkeys(REJECT_REASONS, 0), "last_error": ""}
