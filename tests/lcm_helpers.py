"""Messages, logs and stand-ins shared by the LCM camera tests (not a test module).

Only ``memq://`` buses and log files under ``tmp_path``: nothing leaves the process.
"""

import numpy as np
from drake import lcmt_drake_signal, lcmt_image, lcmt_image_array

from shelfpick.systems.lcm_image_codec import encode_image_array
from shelfpick.systems.lcm_log import LcmLogWriter

W, H = 8, 6


def frame(seed: int = 0):
    """A random ``(rgba (H, W, 4) uint8, depth_m (H, W) float32)`` with a NaN and an inf."""
    rng = np.random.default_rng(seed)
    rgba = rng.integers(0, 256, (H, W, 4), dtype=np.uint8)
    depth = rng.uniform(0.3, 2.0, (H, W)).astype(np.float32)
    depth[0, 0], depth[0, 1] = np.nan, np.inf
    return rgba, depth


def bad_messages():
    """(reason, message, text) triples: each is one way a driver's message goes wrong."""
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
