"""The ``lcmt_image_array`` wire format of the head camera: decode, a reference encoder, stats.

A driver publishes one ``lcmt_image_array`` per capture with one color and one depth image
(``docs/real_camera.md`` lists the accepted pixel formats, channel types, compressions and depth
units). :func:`decode_image_array` turns it into numpy arrays or raises :class:`BadImageMessage`
naming why it cannot be a frame (one of :data:`REJECT_REASONS`), so the driver's decoder can
count and skip it (:class:`CameraMessageStats`); :func:`encode_image_array` is the inverse, for
tests and example drivers.
"""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np
from drake import lcmt_image, lcmt_image_array

REJECT_REASONS = ("missing_image", "wrong_size", "encoding")
# Drake's 16-bit depth convention: millimeters, 0 = too close, 65535 = too far (no return).
DEPTH16U_TOO_FAR = 65535


# ---- message statistics ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CameraMessageStats:
    """What the decoder made of the image messages it saw.

    Attributes:
        messages: Distinct messages seen.
        frames_accepted: Messages decoded into a frame.
        rejected: Reason (:data:`REJECT_REASONS`) -> messages rejected for it.
        last_error: The message of the last rejection ("" when none).
        last_utime: ``header.utime`` of the last message seen (-1 before the first).
    """

    messages: int = 0
    frames_accepted: int = 0
    rejected: dict = dataclasses.field(default_factory=lambda: dict.fromkeys(REJECT_REASONS, 0))
    last_error: str = ""
    last_utime: int = -1

    @property
    def total_rejected(self) -> int:
        return int(sum(self.rejected.values()))

    def as_dict(self) -> dict:
        return {
            "messages": self.messages,
            "frames_accepted": self.frames_accepted,
            "rejected": dict(self.rejected),
            "last_error": self.last_error,
        }


class BadImageMessage(ValueError):
    """An ``lcmt_image_array`` that cannot be a frame; ``reason`` is one of REJECT_REASONS."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


# ---- decoding -------------------------------------------------------------------------------

_COLOR_FORMATS = {
    lcmt_image.PIXEL_FORMAT_RGBA: (4, False),
    lcmt_image.PIXEL_FORMAT_RGB: (3, False),
    lcmt_image.PIXEL_FORMAT_BGRA: (4, True),
    lcmt_image.PIXEL_FORMAT_BGR: (3, True),
}
_DEPTH_TYPES = {
    lcmt_image.CHANNEL_TYPE_FLOAT32: np.dtype(np.float32),
    lcmt_image.CHANNEL_TYPE_UINT16: np.dtype(np.uint16),
}


def _image_bytes(image: lcmt_image, what: str) -> bytes:
    data = bytes(image.data)
    if image.size != len(data):
        raise BadImageMessage(
            "wrong_size", f"{what} image: size field {image.size} != {len(data)} data bytes"
        )
    method = image.compression_method
    if method == lcmt_image.COMPRESSION_METHOD_NOT_COMPRESSED:
        return data
    if method == lcmt_image.COMPRESSION_METHOD_ZLIB:
        try:
            return zlib.decompress(data)
        except zlib.error as error:
            raise BadImageMessage("encoding", f"{what} image: bad zlib data ({error})") from None
    raise BadImageMessage(
        "encoding",
        f"{what} image: compression_method {method} is not supported (0 none, 1 zlib)",
    )


def _pixels(image: lcmt_image, what: str, channels: int, dtype: np.dtype,
            width: int, height: int) -> np.ndarray:
    if (image.width, image.height) != (width, height):
        raise BadImageMessage(
            "wrong_size",
            f"{what} image is {image.width}x{image.height}, the camera's intrinsics are "
            f"{width}x{height}",
        )
    data = _image_bytes(image, what)
    row_bytes = width * channels * dtype.itemsize
    if image.row_stride < row_bytes or len(data) != image.row_stride * height:
        raise BadImageMessage(
            "wrong_size",
            f"{what} image: {len(data)} bytes with row_stride {image.row_stride} do not hold "
            f"{height} rows of {row_bytes} bytes",
        )
    rows = np.frombuffer(data, np.uint8).reshape(height, image.row_stride)[:, :row_bytes]
    order = ">" if image.bigendian else "<"
    return rows.copy().view(dtype.newbyteorder(order)).reshape(height, width, channels)


def decode_image_array(message: lcmt_image_array, width: int, height: int):
    """Decodes the first color and the first depth image of an ``lcmt_image_array``.

    Color: ``PIXEL_FORMAT_RGBA|RGB|BGRA|BGR``, ``CHANNEL_TYPE_UINT8``. Depth:
    ``PIXEL_FORMAT_DEPTH`` with ``CHANNEL_TYPE_FLOAT32`` (meters; Drake's ``depth32f``, 0 too
    close, inf too far) or ``CHANNEL_TYPE_UINT16`` (millimeters; 0 and 65535 are no return).
    Compression: none or zlib. ``row_stride`` may pad rows.

    Returns:
        ``(rgba (H, W, 4) uint8, depth_m (H, W) float32)``.

    Raises:
        BadImageMessage: naming the reason and the bad value.
    """
    images = list(message.images)
    if message.num_images != len(images):
        raise BadImageMessage(
            "wrong_size", f"num_images {message.num_images} != {len(images)} images"
        )
    color = next((i for i in images if i.pixel_format in _COLOR_FORMATS), None)
    depth = next((i for i in images if i.pixel_format == lcmt_image.PIXEL_FORMAT_DEPTH), None)
    formats = [i.pixel_format for i in images]
    if color is None or depth is None:
        missing = "color" if color is None else "depth"
        raise BadImageMessage(
            "missing_image", f"no {missing} image in the message (pixel formats {formats})"
        )
    channels, bgr = _COLOR_FORMATS[color.pixel_format]
    if color.channel_type != lcmt_image.CHANNEL_TYPE_UINT8:
        raise BadImageMessage(
            "encoding", f"color image: channel_type {color.channel_type} is not UINT8"
        )
    if depth.channel_type not in _DEPTH_TYPES:
        raise BadImageMessage(
            "encoding",
            f"depth image: channel_type {depth.channel_type} is neither FLOAT32 (m) nor "
            "UINT16 (mm)",
        )
    pixels = _pixels(color, "color", channels, np.dtype(np.uint8), width, height)
    if bgr:
        pixels = pixels[:, :, [2, 1, 0, *([3] if channels == 4 else [])]]
    rgba = np.empty((height, width, 4), np.uint8)
    rgba[:, :, :3] = pixels[:, :, :3]
    rgba[:, :, 3] = pixels[:, :, 3] if channels == 4 else 255
    raw = _pixels(depth, "depth", 1, _DEPTH_TYPES[depth.channel_type], width, height)[:, :, 0]
    if raw.dtype.kind == "u":
        depth_m = raw.astype(np.float32) / np.float32(1000.0)
        depth_m[raw == DEPTH16U_TOO_FAR] = np.inf
    else:
        depth_m = raw.astype(np.float32)
    return rgba, depth_m


def encode_image_array(rgba: np.ndarray, depth_m: np.ndarray, utime: int,
                       depth_16u_mm: bool = False, compress: bool = True) -> lcmt_image_array:
    """Encodes a color and a depth image as the decoder expects (a driver's reference encoder).

    Args:
        rgba: (H, W, 4) or (H, W, 3) uint8.
        depth_m: (H, W) float depth in meters (NaN/inf/0: no return).
        utime: The capture time in microseconds (``header.utime`` of the array and both images).
        depth_16u_mm: Encode depth as UINT16 millimeters instead of FLOAT32 meters.
        compress: zlib-compress both images.
    """
    rgba = np.ascontiguousarray(rgba, dtype=np.uint8)
    depth_m = np.asarray(depth_m, dtype=np.float32)
    height, width = depth_m.shape
    if rgba.shape[:2] != (height, width) or rgba.shape[2] not in (3, 4):
        raise ValueError(
            f"rgba must be (H, W, 3|4) of the depth's (H, W) = {(height, width)}, got {rgba.shape}"
        )
    if depth_16u_mm:
        millimeters = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m * 1000.0, 0.0)
        depth_raw = np.clip(np.round(millimeters), 0, DEPTH16U_TOO_FAR - 1).astype(np.uint16)
        depth_raw[np.isinf(depth_m) & (depth_m > 0)] = DEPTH16U_TOO_FAR
        channel_type = lcmt_image.CHANNEL_TYPE_UINT16
    else:
        depth_raw = depth_m
        channel_type = lcmt_image.CHANNEL_TYPE_FLOAT32
    message = lcmt_image_array()
    message.header.utime = int(utime)
    message.header.frame_name = "head_camera"
    for name, array, pixel_format, channel in (
        ("color", rgba, lcmt_image.PIXEL_FORMAT_RGBA if rgba.shape[2] == 4
         else lcmt_image.PIXEL_FORMAT_RGB, lcmt_image.CHANNEL_TYPE_UINT8),
        ("depth", depth_raw, lcmt_image.PIXEL_FORMAT_DEPTH, channel_type),
    ):
        image = lcmt_image()
        image.header.utime = int(utime)
        image.header.frame_name = name
        image.width, image.height = width, height
        image.row_stride = int(array.nbytes // height)
        data = np.ascontiguousarray(array).astype(array.dtype.newbyteorder("<")).tobytes()
        image.compression_method = (lcmt_image.COMPRESSION_METHOD_ZLIB if compress
                                    else lcmt_image.COMPRESSION_METHOD_NOT_COMPRESSED)
        image.data = zlib.compress(data) if compress else data
        image.size = len(image.data)
        image.bigendian = False
        image.pixel_format = pixel_format
        image.channel_type = channel
        message.images.append(image)
    message.num_images = len(message.images)
    return message



__all__ = [
    "DEPTH16U_TOO_FAR",
    "REJECT_REASONS",
    "BadImageMessage",
    "CameraMessageStats",
    "decode_image_array",
    "encode_image_array",
]
