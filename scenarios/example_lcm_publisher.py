"""A minimal RGB-D driver for shelfpick's ``lcm`` camera source (see ``docs/real_camera.md``).

It publishes, ``--rate`` times a second, one ``lcmt_image_array`` (color RGBA + depth in 16-bit
millimeters, zlib) on ``HEAD_CAMERA_IMAGES`` and the humanoid's joint positions and velocities
(two ``lcmt_drake_signal``, ``coord`` = joint names) on ``HUMANOID_STATE`` and
``HUMANOID_VELOCITY``, all stamped with the capture time. The frames are synthetic (a gray wall
1.2 m away): replace :func:`make_frame` with your camera's read-out and :func:`joint_state` with
your robot's encoders.

    python -m shelfpick.scenarios.example_lcm_publisher --url memq:// --frames 3
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from drake import lcmt_drake_signal
from pydrake.lcm import DrakeLcm

from shelfpick.systems.camera_source import CameraSourceConfig
from shelfpick.systems.lcm_image_codec import encode_image_array


def make_frame(width: int, height: int, index: int) -> tuple[np.ndarray, np.ndarray]:
    """One synthetic capture: ``(rgba (H, W, 4) uint8, depth_m (H, W) float32)``."""
    rgba = np.full((height, width, 4), 128, np.uint8)
    rgba[:, :, 3] = 255
    rgba[: height // 8, :, :3] = (index * 10) % 256  # a band that changes with every frame
    depth_m = np.full((height, width), 1.2, np.float32)
    depth_m[:, : width // 16] = np.nan  # no return at the left edge, as a real sensor has
    return rgba, depth_m


def joint_state(utime: int) -> tuple[lcmt_drake_signal, lcmt_drake_signal]:
    """The robot's joint positions and velocities (here: the head turned 10 deg, still)."""
    names = ["head_pan", "head_tilt"]
    positions = [np.deg2rad(10.0), np.deg2rad(20.0)]
    messages = []
    for values in (positions, [0.0, 0.0]):
        message = lcmt_drake_signal()
        message.timestamp = utime
        message.dim = len(names)
        message.coord = list(names)
        message.val = [float(v) for v in values]
        messages.append(message)
    return messages[0], messages[1]


def publish(lcm, frames: int, rate_hz: float, width: int, height: int, sleep: bool = True,
            config: CameraSourceConfig | None = None) -> int:
    """Publishes ``frames`` captures into ``lcm``.

    Args:
        lcm: The ``DrakeLcm`` to publish into.
        frames: How many captures.
        rate_hz: Captures per second (the time stamps' spacing, and the pace with ``sleep``).
        width: The images' width.
        height: Their height.
        sleep: Wait ``1 / rate_hz`` after each capture, as a live driver does.
        config: The channels (a camera source's; the defaults when None).

    Returns:
        The number of messages published.
    """
    config = config if config is not None else CameraSourceConfig()
    published = 0
    start_us = int(time.time() * 1e6)
    for index in range(frames):
        utime = start_us + int(index * 1e6 / rate_hz)
        rgba, depth_m = make_frame(width, height, index)
        images = encode_image_array(rgba, depth_m, utime, depth_16u_mm=True)
        lcm.Publish(config.image_channel, images.encode())
        state, velocity = joint_state(utime)
        lcm.Publish(config.state_channel, state.encode())
        lcm.Publish(config.velocity_channel, velocity.encode())
        published += 3
        if sleep:
            time.sleep(1.0 / rate_hz)
    return published


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="memq://", help="the LCM URL (memq://, udpm://...)")
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--rate", type=float, default=30.0, help="frames per second")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    args = parser.parse_args(argv)
    count = publish(DrakeLcm(args.url), args.frames, args.rate, args.width, args.height)
    print(f"published {count} messages on {args.url}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
