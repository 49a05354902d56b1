"""The camera source contract over LCM: a real RGB-D driver's port, the recorder and log replay.

One contract (:class:`shelfpick.systems.perception_diagram.CameraSourcePorts`: ``color_image``
ImageRgba8U, ``depth_image`` ImageDepth32F in meters, ``X_WC``, ``V_WC``) has three sources,
chosen by the scenario's ``camera_source.kind``:

* ``sim``: the station's ``RgbdSensor`` (``X_WC`` from the plant, ``V_WC`` from its state);
* ``lcm``: :func:`add_lcm_camera_source`, Drake's hardware convention: an ``LcmInterfaceSystem``
  pumps a ``DrakeLcm`` bus, ``LcmSubscriberSystem``\\ s hold the latest ``lcmt_image_array`` (one
  color and one depth image) and the latest humanoid joint state (two ``lcmt_drake_signal``
  messages, joint positions and joint velocities by joint name: doubles, so a replayed pose is
  the recorded one bit for bit, which the float32 positions of ``lcmt_robot_state`` are not);
  :class:`LcmImageArrayDecoder` checks and decodes the images and
  :class:`HumanoidCameraKinematics` rebuilds ``X_WC`` and ``V_WC`` from the joint state with a
  plant of the same humanoid (:func:`make_humanoid_kinematics_plant`);
* ``replay``: the ``lcm`` source on an in-process ``memq://`` bus fed by :class:`LcmLogPlayer`,
  which publishes a log file's messages by their ``utime`` as simulated time reaches it.

The recorder (:func:`add_lcm_recorder`) is the inverse of the ``lcm`` source: Drake's
``ImageToLcmImageArrayT`` and ``LcmPublisherSystem`` publish the simulated sensor's color and depth
and :class:`HumanoidStateToLcm` the joint state, every camera tick, into any ``DrakeLcm`` (a log
file: ``file:///abs/path.lcmlog?mode=w``, a standard LCM log).

Why the replay gives the sim run's map voxel for voxel. The recorder publishes at camera tick
``t_k`` what the sim's perception reads at its updates of ``t_k`` (publish events at ``t_k`` see
the same context as the unrestricted updates of ``t_k``): the raw sensor frame (before the sensor
timing model, which the replay applies again downstream) and the robot state, stamped
``utime = t_k``. The player publishes every message of ``utime <= t_k`` before the simulator
handles the updates of ``t_k``, so the subscribers hold exactly the messages of tick ``t_k``
then (checked by ``tests/test_lcm_camera.py``).

Why our own decoder instead of Drake's ``LcmImageArrayToImages``: a driver's bad message (wrong
size, unknown encoding, a missing image) must be reported, counted and skipped while the run goes
on; Drake's converter gives no such report. :class:`LcmImageArrayDecoder` holds the last good
frame and counts each rejected message by reason in ``message_stats``
(:class:`CameraMessageStats`).
"""

from __future__ import annotations

import dataclasses
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from drake import lcmt_drake_signal, lcmt_image, lcmt_image_array
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import (
    BasicVector,
    Context,
    DiagramBuilder,
    LeafSystem,
    State,
    ValueProducer,
)
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from shelfpick.scenarios.schema import CAMERA_SOURCE_KINDS, CameraSourceSpec

_DEFAULT_SPEC = CameraSourceSpec()
DEFAULT_IMAGE_CHANNEL = _DEFAULT_SPEC.image_channel
DEFAULT_STATE_CHANNEL = _DEFAULT_SPEC.state_channel
DEFAULT_VELOCITY_CHANNEL = _DEFAULT_SPEC.velocity_channel
REJECT_REASONS = ("missing_image", "wrong_size", "encoding")
# Drake's 16-bit depth convention: millimeters, 0 = too close, 65535 = too far (no return).
DEPTH16U_TOO_FAR = 65535
_LOG_SYNC_WORD = 0xEDA1DA01


@dataclasses.dataclass
class LcmChannels:
    """The LCM channels of one RGB-D camera on a humanoid.

    Attributes:
        images: ``lcmt_image_array`` with one color and one depth image.
        state: ``lcmt_drake_signal``: the humanoid's joint positions (rad, m), ``coord`` = joint
            names, ``timestamp`` = utime (us).
        velocity: ``lcmt_drake_signal``: the joint velocities (rad/s, m/s), likewise.
    """

    images: str = DEFAULT_IMAGE_CHANNEL
    state: str = DEFAULT_STATE_CHANNEL
    velocity: str = DEFAULT_VELOCITY_CHANNEL

    @staticmethod
    def from_spec(spec: CameraSourceSpec) -> LcmChannels:
        """The channels of a scenario's ``camera_source``."""
        return LcmChannels(spec.image_channel, spec.state_channel, spec.velocity_channel)

    def validate(self) -> None:
        """Raises ValueError naming an empty or repeated channel."""
        names = {"images": self.images, "state": self.state, "velocity": self.velocity}
        for field, name in names.items():
            if not isinstance(name, str) or not name:
                raise ValueError(f"LcmChannels.{field} must be a non-empty string, got {name!r}")
        if len(set(names.values())) != len(names):
            raise ValueError(f"LcmChannels must be three different channels, got {names}")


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


@dataclasses.dataclass(frozen=True)
class _Frame:
    color: ImageRgba8U
    depth: ImageDepth32F
    utime: int

    def __deepcopy__(self, memo):
        return self  # never modified once made


@dataclasses.dataclass(frozen=True)
class _DecoderState:
    held: _Frame | None = None
    last_key: tuple | None = None
    stats: CameraMessageStats = dataclasses.field(default_factory=CameraMessageStats)

    def __deepcopy__(self, memo):
        return self


def _message_key(message: lcmt_image_array) -> tuple:
    return (message.header.utime, message.header.seq, message.num_images)


def _is_empty(message: lcmt_image_array) -> bool:
    # The subscriber's value before its first message.
    return message.num_images == 0 and message.header.utime == 0 and not message.images


class LcmImageArrayDecoder(LeafSystem):
    """Checks and decodes ``lcmt_image_array`` messages into the camera source's images.

    Ports: input ``image_array`` (an ``lcmt_image_array``, e.g. an ``LcmSubscriberSystem``'s
    output); outputs ``color_image`` (ImageRgba8U), ``depth_image`` (ImageDepth32F, m),
    ``frame_time_s`` (1-vector: the frame's ``header.utime`` in seconds, NaN before the first),
    ``message_stats`` (:class:`CameraMessageStats`).

    The outputs decode the current message when it is good (no latency: a tick sees the message
    the subscriber holds then) and otherwise repeat the last good frame, which a per-step
    unrestricted update keeps in state together with the statistics (each distinct message is
    counted once). Before the first good frame the images are empty.

    Args:
        width: The camera's image width (a message of another size is rejected).
        height: Its image height.
    """

    def __init__(self, width: int, height: int):
        super().__init__()
        if int(width) != width or int(height) != height or width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive integers, got {width}x{height}")
        self._width, self._height = int(width), int(height)
        self._input = self.DeclareAbstractInputPort(
            "image_array", AbstractValue.Make(lcmt_image_array())
        )
        self._state_index = self.DeclareAbstractState(Value[object](_DecoderState()))
        # Decoded once per message: both image outputs and the update share it.
        self._decoded = self.DeclareCacheEntry(
            "decoded",
            ValueProducer(allocate=lambda: Value[object](None), calc=self._calc_decoded),
            prerequisites_of_calc={self._input.ticket()},
        )
        frame_prerequisites = {
            self._decoded.ticket(), self.abstract_state_ticket(self._state_index)
        }
        self.DeclareAbstractOutputPort(
            "color_image", lambda: AbstractValue.Make(ImageRgba8U()),
            lambda context, output: self._output_frame(context, output, "color"),
            prerequisites_of_calc=frame_prerequisites,
        )
        self.DeclareAbstractOutputPort(
            "depth_image", lambda: AbstractValue.Make(ImageDepth32F()),
            lambda context, output: self._output_frame(context, output, "depth"),
            prerequisites_of_calc=frame_prerequisites,
        )
        self.DeclareVectorOutputPort(
            "frame_time_s", 1, self._calc_frame_time, prerequisites_of_calc=frame_prerequisites
        )
        self.DeclareAbstractOutputPort(
            "message_stats", lambda: Value[object](CameraMessageStats()),
            lambda context, output: output.set_value(self._state(context).stats),
            prerequisites_of_calc={self.abstract_state_ticket(self._state_index)},
        )
        self.DeclarePerStepUnrestrictedUpdateEvent(self._update)

    def _state(self, context: Context) -> _DecoderState:
        return context.get_abstract_state(self._state_index).get_value()

    def _calc_decoded(self, context: Context, value) -> None:
        message = self._input.Eval(context)
        if _is_empty(message):
            value.set_value(None)
            return
        try:
            rgba, depth_m = decode_image_array(message, self._width, self._height)
        except BadImageMessage as error:
            value.set_value(error)
            return
        color = ImageRgba8U(self._width, self._height)
        color.mutable_data[:] = rgba
        depth = ImageDepth32F(self._width, self._height)
        depth.mutable_data[:, :, 0] = depth_m
        value.set_value(_Frame(color, depth, int(message.header.utime)))

    def _frame(self, context: Context) -> _Frame | None:
        decoded = self._decoded.Eval(context)
        return decoded if isinstance(decoded, _Frame) else self._state(context).held

    def _output_frame(self, context: Context, output, field: str) -> None:
        frame = self._frame(context)
        if frame is not None:
            output.set_value(getattr(frame, field))

    def _calc_frame_time(self, context: Context, output: BasicVector) -> None:
        frame = self._frame(context)
        output.SetFromVector([np.nan if frame is None else frame.utime * 1e-6])

    def _update(self, context: Context, drake_state: State) -> None:
        message = self._input.Eval(context)
        state = self._state(context)
        if _is_empty(message):
            return
        key = _message_key(message)
        if key == state.last_key:
            return
        decoded = self._decoded.Eval(context)
        stats = state.stats
        held = state.held
        if isinstance(decoded, _Frame):
            held = decoded
            stats = dataclasses.replace(
                stats, messages=stats.messages + 1, frames_accepted=stats.frames_accepted + 1,
                last_utime=int(message.header.utime),
            )
        else:
            rejected = dict(stats.rejected)
            rejected[decoded.reason] += 1
            stats = dataclasses.replace(
                stats, messages=stats.messages + 1, rejected=rejected,
                last_error=f"utime {message.header.utime}: {decoded}",
                last_utime=int(message.header.utime),
            )
        drake_state.get_mutable_abstract_state(self._state_index).set_value(
            _DecoderState(held=held, last_key=key, stats=stats)
        )


# ---- the humanoid's joint state -------------------------------------------------------------


def make_humanoid_kinematics_plant(stance_base_xy_yaw: tuple[float, float, float] = (0, 0, 0)):
    """A plant holding only the humanoid, for rebuilding ``X_WC`` from joint states.

    Its default positions are the nominal posture at the stance (the joints a driver does not
    publish, e.g. the base's, keep these values).

    Returns:
        ``(plant, humanoid)``.
    """
    from shelfpick.models import humanoid as humanoid_model

    plant = MultibodyPlant(0.0)
    humanoid = humanoid_model.add_humanoid(plant)
    plant.Finalize()
    plant.SetDefaultPositions(
        humanoid, humanoid_model.nominal_positions(plant, humanoid, stance_base_xy_yaw)
    )
    return plant, humanoid


def joint_state_indices(plant: MultibodyPlant, instance: ModelInstanceIndex):
    """Returns ``[(joint name, index in the instance's q, index in its v)]`` for its 1-dof
    joints, found by probing (robust to how the plant orders positions)."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, instance, np.arange(plant.num_positions(instance), dtype=float))
    plant.SetVelocities(context, instance, np.arange(plant.num_velocities(instance), dtype=float))
    indices = []
    for joint_index in plant.GetJointIndices(instance):
        joint = plant.get_joint(joint_index)
        if joint.num_positions() != 1 or joint.num_velocities() != 1:
            continue
        q_index = int(round(joint.GetOnePosition(context)))
        v_index = int(round(joint.GetOneVelocity(context)))
        indices.append((joint.name(), q_index, v_index))
    return indices


class HumanoidStateToLcm(LeafSystem):
    """The humanoid's ``[q; v]`` as two ``lcmt_drake_signal`` messages (the recorder's side).

    Ports: input ``humanoid_state`` (the instance's ``[q; v]``, e.g. the station's
    ``humanoid_state``); outputs ``robot_state`` (joint positions, ``coord`` = joint names) and
    ``robot_velocity`` (joint velocities), both with ``timestamp`` = the context time in us.
    """

    def __init__(self, plant: MultibodyPlant, instance: ModelInstanceIndex):
        super().__init__()
        self._indices = joint_state_indices(plant, instance)
        size = plant.num_positions(instance) + plant.num_velocities(instance)
        self._num_q = plant.num_positions(instance)
        self._input = self.DeclareVectorInputPort("humanoid_state", size)
        self.DeclareAbstractOutputPort(
            "robot_state", lambda: AbstractValue.Make(lcmt_drake_signal()),
            lambda context, output: output.set_value(self._message(context, velocity=False)),
        )
        self.DeclareAbstractOutputPort(
            "robot_velocity", lambda: AbstractValue.Make(lcmt_drake_signal()),
            lambda context, output: output.set_value(self._message(context, velocity=True)),
        )

    def _message(self, context: Context, velocity: bool) -> lcmt_drake_signal:
        x = self._input.Eval(context)
        message = lcmt_drake_signal()
        # Truncation, as Drake's ImageToLcmImageArrayT stamps its images.
        message.timestamp = int(context.get_time() * 1e6)
        message.dim = len(self._indices)
        message.coord = [name for name, _, _ in self._indices]
        message.val = [
            float(x[self._num_q + v_index] if velocity else x[q_index])
            for _, q_index, v_index in self._indices
        ]
        return message


@dataclasses.dataclass(frozen=True)
class RobotStateStats:
    """What :class:`LcmRobotStateReceiver` made of its messages (last message's report)."""

    unknown_joints: tuple[str, ...] = ()
    last_error: str = ""


class LcmRobotStateReceiver(LeafSystem):
    """Two ``lcmt_drake_signal`` messages (positions, velocities) -> the humanoid's ``[q; v]``.

    Ports: inputs ``robot_state`` and ``robot_velocity``; outputs ``humanoid_state`` (the
    instance's ``[q; v]``: joints absent from the message keep the plant's default positions and
    zero velocity), ``state_time_s`` (1-vector, the position message's timestamp in s, NaN
    before the first), ``robot_state_stats`` (:class:`RobotStateStats`).

    Until the first velocity message arrives ``v`` is NaN, so the velocity gate reads the camera
    as moving and nothing is fused before the robot's state is known.
    """

    def __init__(self, plant: MultibodyPlant, instance: ModelInstanceIndex):
        super().__init__()
        self._by_name = {name: (q, v) for name, q, v in joint_state_indices(plant, instance)}
        self._q_default = plant.GetDefaultPositions(instance)
        self._num_q = plant.num_positions(instance)
        self._num_v = plant.num_velocities(instance)
        self._state_port = self.DeclareAbstractInputPort(
            "robot_state", AbstractValue.Make(lcmt_drake_signal())
        )
        self._velocity_port = self.DeclareAbstractInputPort(
            "robot_velocity", AbstractValue.Make(lcmt_drake_signal())
        )
        self._parsed = self.DeclareCacheEntry(
            "parsed",
            ValueProducer(allocate=lambda: Value[object](None), calc=self._calc_parsed),
            prerequisites_of_calc={self._state_port.ticket(), self._velocity_port.ticket()},
        )
        self.DeclareVectorOutputPort(
            "humanoid_state", self._num_q + self._num_v,
            lambda context, output: output.SetFromVector(self._parsed.Eval(context)[0]),
            prerequisites_of_calc={self._parsed.ticket()},
        )
        self.DeclareVectorOutputPort(
            "state_time_s", 1,
            lambda context, output: output.SetFromVector([self._parsed.Eval(context)[1]]),
            prerequisites_of_calc={self._parsed.ticket()},
        )
        self.DeclareAbstractOutputPort(
            "robot_state_stats", lambda: Value[object](RobotStateStats()),
            lambda context, output: output.set_value(self._parsed.Eval(context)[2]),
            prerequisites_of_calc={self._parsed.ticket()},
        )

    def _apply(self, message: lcmt_drake_signal, target: np.ndarray, use_v: bool, unknown: list):
        names, values = list(message.coord), list(message.val)
        if message.dim != len(names) or len(names) != len(values):
            return f"dim {message.dim} with {len(names)} names and {len(values)} values"
        for name, value in zip(names, values, strict=True):
            if name not in self._by_name:
                unknown.append(name)
                continue
            q_index, v_index = self._by_name[name]
            target[v_index if use_v else q_index] = value
        return ""

    def _calc_parsed(self, context: Context, value) -> None:
        state_message = self._state_port.Eval(context)
        velocity_message = self._velocity_port.Eval(context)
        q = self._q_default.copy()
        v = np.full(self._num_v, np.nan)
        unknown: list[str] = []
        errors = []
        received_state = state_message.dim > 0 or state_message.timestamp != 0
        if received_state:
            errors.append(self._apply(state_message, q, False, unknown))
        if velocity_message.dim > 0 or velocity_message.timestamp != 0:
            v[:] = 0.0
            errors.append(self._apply(velocity_message, v, True, unknown))
        time_s = state_message.timestamp * 1e-6 if received_state else np.nan
        error = "; ".join(e for e in errors if e)
        if error:
            v[:] = np.nan  # a state we cannot read must not let the gate pass
        value.set_value(
            (np.concatenate([q, v]), time_s,
             RobotStateStats(tuple(sorted(set(unknown))), error))
        )


class HumanoidCameraKinematics(LeafSystem):
    """``X_WC`` and ``V_WC`` of the head camera from the humanoid's joint state.

    Ports: input ``humanoid_state`` (the instance's ``[q; v]``); outputs ``X_WC``
    (RigidTransform: the head body's pose times the sensor's fixed pose in it, as the
    ``RgbdSensor`` reports it) and ``V_WC`` (6-vector ``[w; v]`` of the camera frame in world).

    Args:
        plant: A finalized plant holding the humanoid (e.g. :func:`make_humanoid_kinematics_plant`).
        instance: The humanoid.
        X_CameraSensor: The sensor's extra offset in the camera frame (the scenario's
            ``camera.X_PB``; identity by default).
    """

    def __init__(self, plant: MultibodyPlant, instance: ModelInstanceIndex,
                 X_CameraSensor: RigidTransform | None = None):
        super().__init__()
        from shelfpick.models.humanoid import CAMERA_FRAME

        self._plant = plant
        self._instance = instance
        self._frame = plant.GetFrameByName(CAMERA_FRAME, instance)
        offset = X_CameraSensor if X_CameraSensor is not None else RigidTransform()
        # The same product the station hands its RgbdSensor, so X_WC matches bit for bit.
        self._X_BodySensor = self._frame.GetFixedPoseInBodyFrame() @ offset
        self._plant_context = plant.CreateDefaultContext()
        self._num_q = plant.num_positions(instance)
        self._input = self.DeclareVectorInputPort(
            "humanoid_state", self._num_q + plant.num_velocities(instance)
        )
        self.DeclareAbstractOutputPort(
            "X_WC", lambda: AbstractValue.Make(RigidTransform()), self._calc_X_WC
        )
        self.DeclareVectorOutputPort("V_WC", 6, self._calc_V_WC)

    def _set(self, context: Context) -> bool:
        x = self._input.Eval(context)
        self._plant.SetPositions(self._plant_context, self._instance, x[: self._num_q])
        velocities = x[self._num_q:]
        self._plant.SetVelocities(
            self._plant_context, self._instance, np.nan_to_num(velocities, nan=0.0)
        )
        return bool(np.all(np.isfinite(velocities)))

    def _calc_X_WC(self, context: Context, output) -> None:
        self._set(context)
        X_WB = self._plant.EvalBodyPoseInWorld(self._plant_context, self._frame.body())
        output.set_value(X_WB @ self._X_BodySensor)

    def _calc_V_WC(self, context: Context, output: BasicVector) -> None:
        known = self._set(context)
        V_WC = self._frame.CalcSpatialVelocityInWorld(self._plant_context).get_coeffs()
        output.SetFromVector(V_WC if known else np.full(6, np.nan))


# ---- wiring ---------------------------------------------------------------------------------


@dataclasses.dataclass
class LcmCameraSystems:
    """The systems :func:`add_lcm_camera_source` added."""

    decoder: LcmImageArrayDecoder
    kinematics: HumanoidCameraKinematics
    state_receiver: LcmRobotStateReceiver | None
    kinematics_plant: MultibodyPlant


def add_lcm_image_ports(
    builder: DiagramBuilder, lcm, channel: str, width: int, height: int,
    add_interface: bool = True,
) -> LcmImageArrayDecoder:
    """Adds an ``LcmSubscriberSystem`` of ``lcmt_image_array`` on ``channel`` and its
    :class:`LcmImageArrayDecoder` (plus the bus's ``LcmInterfaceSystem`` with
    ``add_interface``); returns the decoder, whose ``color_image`` and ``depth_image`` are the
    source's images."""
    from pydrake.systems.lcm import LcmInterfaceSystem, LcmSubscriberSystem

    if add_interface:
        builder.AddNamedSystem("lcm_interface", LcmInterfaceSystem(lcm))
    subscriber = builder.AddNamedSystem(
        "lcm_image_subscriber", LcmSubscriberSystem.Make(channel, lcmt_image_array, lcm)
    )
    decoder = builder.AddNamedSystem("lcm_image_decoder", LcmImageArrayDecoder(width, height))
    builder.Connect(subscriber.get_output_port(), decoder.GetInputPort("image_array"))
    return decoder


def add_lcm_camera_source(
    builder: DiagramBuilder,
    lcm,
    width: int,
    height: int,
    channels: LcmChannels | None = None,
    stance_base_xy_yaw: tuple[float, float, float] = (0.0, 0.0, 0.0),
    X_CameraSensor: RigidTransform | None = None,
    humanoid_state=None,
    add_interface: bool = True,
):
    """Adds the ``lcm`` camera source and returns its ports and systems.

    Args:
        builder: The builder.
        lcm: A ``DrakeLcm`` (``memq://`` in tests, a driver's ``udpm://`` bus on hardware).
        width: The camera's image width.
        height: Its image height.
        channels: The channel names.
        stance_base_xy_yaw: The humanoid's base (default positions of joints not published).
        X_CameraSensor: The sensor's offset in the head camera frame (``camera.X_PB``).
        humanoid_state: An output port with the humanoid's ``[q; v]`` (e.g. a station's) to take
            the kinematics from instead of the robot-state channels.
        add_interface: Add the ``LcmInterfaceSystem`` that pumps ``lcm`` (once per bus).

    Returns:
        ``(CameraSourcePorts, LcmCameraSystems)``.
    """
    from pydrake.systems.lcm import LcmSubscriberSystem

    from shelfpick.systems.perception_diagram import CameraSourcePorts

    channels = channels if channels is not None else LcmChannels()
    channels.validate()
    decoder = add_lcm_image_ports(builder, lcm, channels.images, width, height, add_interface)
    plant, humanoid = make_humanoid_kinematics_plant(stance_base_xy_yaw)
    kinematics = builder.AddNamedSystem(
        "camera_kinematics", HumanoidCameraKinematics(plant, humanoid, X_CameraSensor)
    )
    receiver = None
    if humanoid_state is None:
        receiver = builder.AddNamedSystem(
            "lcm_robot_state_receiver", LcmRobotStateReceiver(plant, humanoid)
        )
        for name, channel in (("robot_state", channels.state),
                              ("robot_velocity", channels.velocity)):
            subscriber = builder.AddNamedSystem(
                f"lcm_{name}_subscriber",
                LcmSubscriberSystem.Make(channel, lcmt_drake_signal, lcm),
            )
            builder.Connect(subscriber.get_output_port(), receiver.GetInputPort(name))
        humanoid_state = receiver.GetOutputPort("humanoid_state")
    builder.Connect(humanoid_state, kinematics.GetInputPort("humanoid_state"))
    ports = CameraSourcePorts(
        color_image=decoder.GetOutputPort("color_image"),
        depth_image=decoder.GetOutputPort("depth_image"),
        X_WC=kinematics.GetOutputPort("X_WC"),
        V_WC=kinematics.GetOutputPort("V_WC"),
    )
    return ports, LcmCameraSystems(decoder, kinematics, receiver, plant)


def add_lcm_recorder(
    builder: DiagramBuilder,
    lcm,
    color_image,
    depth_image,
    humanoid_state,
    plant: MultibodyPlant,
    instance: ModelInstanceIndex,
    period_s: float,
    channels: LcmChannels | None = None,
    compress: bool = True,
) -> None:
    """Publishes the camera's frames and the humanoid's joint state every ``period_s``.

    Drake's ``ImageToLcmImageArrayT`` encodes color (RGBA, UINT8) and depth (DEPTH, FLOAT32 m),
    zlib-compressed with ``compress``; ``LcmPublisherSystem``\\ s publish it and the two
    :class:`HumanoidStateToLcm` messages at the camera's ticks (offset 0).

    Args:
        builder: The builder holding the ports.
        lcm: The ``DrakeLcm`` to publish into, or an :class:`LcmLogWriter` to record a log file.
        color_image: ImageRgba8U output port (the sensor's, before any timing model).
        depth_image: ImageDepth32F output port.
        humanoid_state: The humanoid's ``[q; v]`` output port.
        plant: The plant ``humanoid_state`` belongs to.
        instance: The humanoid's instance in it.
        period_s: The camera's frame period.
        channels: The channel names.
        compress: zlib-compress the images.
    """
    from pydrake.systems.lcm import LcmPublisherSystem
    from pydrake.systems.sensors import ImageToLcmImageArrayT, PixelType

    channels = channels if channels is not None else LcmChannels()
    channels.validate()
    if not (np.isfinite(period_s) and period_s > 0):
        raise ValueError(f"period_s must be > 0, got {period_s}")
    writer = lcm if isinstance(lcm, LcmLogWriter) else None
    if writer is not None:
        lcm = writer.lcm
    encoder = builder.AddNamedSystem("lcm_image_encoder", ImageToLcmImageArrayT(compress))
    color_port = encoder.DeclareImageInputPort[PixelType.kRgba8U]("color")
    depth_port = encoder.DeclareImageInputPort[PixelType.kDepth32F]("depth")
    builder.Connect(color_image, color_port)
    builder.Connect(depth_image, depth_port)
    image_publisher = builder.AddNamedSystem(
        "lcm_image_publisher",
        LcmPublisherSystem.Make(channels.images, lcmt_image_array, lcm, publish_period=period_s,
                                use_cpp_serializer=True),
    )
    builder.Connect(encoder.get_output_port(), image_publisher.get_input_port())
    to_lcm = builder.AddNamedSystem("humanoid_state_to_lcm", HumanoidStateToLcm(plant, instance))
    builder.Connect(humanoid_state, to_lcm.GetInputPort("humanoid_state"))
    for name, channel in (("robot_state", channels.state), ("robot_velocity", channels.velocity)):
        publisher = builder.AddNamedSystem(
            f"lcm_{name}_publisher",
            LcmPublisherSystem.Make(channel, lcmt_drake_signal, lcm, publish_period=period_s),
        )
        builder.Connect(to_lcm.GetOutputPort(name), publisher.get_input_port())
    if writer is not None:
        builder.AddNamedSystem("lcm_log_writer", LcmLogWriterSystem(writer, period_s))


# ---- log files ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class LogEvent:
    """One event of an LCM log file."""

    event_number: int
    timestamp_us: int
    channel: str
    data: bytes


def read_lcm_log(path: str | Path) -> Iterator[LogEvent]:
    """Yields the events of an LCM log file (the format ``lcm-logger`` and ``file://`` write).

    Raises:
        FileNotFoundError: naming a missing file.
        ValueError: naming the offset of a corrupt or truncated event.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"LCM log {str(path)!r} does not exist")
    header = struct.Struct(">IqqII")
    with path.open("rb") as file:
        while True:
            offset = file.tell()
            raw = file.read(header.size)
            if not raw:
                return
            if len(raw) < header.size:
                raise ValueError(f"LCM log {str(path)!r}: truncated event header at byte {offset}")
            sync, number, timestamp, channel_length, data_length = header.unpack(raw)
            if sync != _LOG_SYNC_WORD:
                raise ValueError(
                    f"LCM log {str(path)!r}: bad sync word {sync:#010x} at byte {offset} (not an "
                    "LCM log, or corrupt)"
                )
            channel = file.read(channel_length)
            data = file.read(data_length)
            if len(channel) < channel_length or len(data) < data_length:
                raise ValueError(f"LCM log {str(path)!r}: truncated event at byte {offset}")
            yield LogEvent(number, timestamp, channel.decode("utf-8", "replace"), data)


def message_utime(channel_type, data: bytes) -> int | None:
    """The time stamp in us of an encoded ``lcmt_image_array`` (its ``header.utime``, read
    without decoding the images) or ``lcmt_drake_signal`` (its ``timestamp``); None when the
    fingerprint is another type's or the message does not decode."""
    fingerprint = channel_type._get_packed_fingerprint()
    if len(data) < 20 or data[:8] != fingerprint:
        return None
    if channel_type is lcmt_image_array:
        # The fingerprint, then header {int32 seq, int64 utime, ...}.
        return struct.unpack(">q", data[12:20])[0]
    try:
        return int(channel_type.decode(data).timestamp)
    except (ValueError, struct.error):
        return None


class LcmLogWriter:
    """Writes the messages published on an in-process bus into a standard LCM log file.

    Publishers publish into :attr:`lcm` (``memq://``); :meth:`write_pending` (called by
    :class:`LcmLogWriterSystem` every camera tick) appends each message as one log event
    stamped with the simulated time in microseconds (so ``lcm-logplayer`` replays at simulated
    speed) and flushes; :meth:`close` writes what is left and closes the file. (A ``DrakeLcm``
    with ``file://...?mode=w`` writes the same format but only completes the file when the
    ``DrakeLcm`` is destroyed, which a Python-built diagram may delay past the run.)

    Args:
        path: The log file (overwritten).
    """

    def __init__(self, path: str | Path):
        from pydrake.lcm import DrakeLcm

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        self._event_number = 0
        self._time_us = 0
        self.lcm = DrakeLcm("memq://")
        self.lcm.SubscribeAllChannels(self._write_event)

    def _write_event(self, channel: str, data: bytes) -> None:
        name = channel.encode("utf-8")
        self._file.write(
            struct.pack(">IqqII", _LOG_SYNC_WORD, self._event_number, self._time_us, len(name),
                        len(data))
        )
        self._file.write(name)
        self._file.write(data)
        self._event_number += 1

    @property
    def events_written(self) -> int:
        return self._event_number

    def write_pending(self, time_s: float) -> int:
        """Writes every message published since the last call, stamped ``time_s``."""
        if self._file.closed:
            return 0
        self._time_us = int(time_s * 1e6)
        count = self.lcm.HandleSubscriptions(0)
        self._file.flush()
        return count

    def close(self) -> None:
        """Writes the pending messages and closes the file (idempotent)."""
        if not self._file.closed:
            self.lcm.HandleSubscriptions(0)
            self._file.close()


class LcmLogWriterSystem(LeafSystem):
    """Calls :meth:`LcmLogWriter.write_pending` every ``period_s`` (add it after the
    publishers: publish events of one instant run in the order the systems were added)."""

    def __init__(self, writer: LcmLogWriter, period_s: float):
        super().__init__()
        self._writer = writer
        self.DeclarePeriodicPublishEvent(period_s, 0.0, self._publish)

    def _publish(self, context: Context) -> None:
        self._writer.write_pending(context.get_time())


class LcmLogPlayer:
    """Publishes a log's messages into a ``DrakeLcm`` as simulated time reaches their ``utime``.

    Only the given channels are replayed; a message is due at its own ``utime`` (not the log's
    wall-clock event time), so replay is deterministic and independent of wall-clock speed.
    Call :meth:`publish_through` (t) before ``simulator.AdvanceTo(t)``: the updates at ``t`` then
    see every message of ``utime <= t`` (see the module docstring).

    Args:
        path: The log file.
        lcm: The ``DrakeLcm`` to publish into (``memq://``).
        channels: The channels to replay.
    """

    def __init__(self, path: str | Path, lcm, channels: LcmChannels | None = None):
        channels = channels if channels is not None else LcmChannels()
        channels.validate()
        types = {channels.images: lcmt_image_array, channels.state: lcmt_drake_signal,
                 channels.velocity: lcmt_drake_signal}
        self._lcm = lcm
        self._path = Path(path)
        events = []
        self.skipped_events = 0
        for event in read_lcm_log(path):
            if event.channel not in types:
                continue
            utime = message_utime(types[event.channel], event.data)
            if utime is None:
                self.skipped_events += 1  # not the channel's type: counted, not replayed
                continue
            events.append((utime, event.event_number, event.channel, event.data))
        events.sort(key=lambda item: (item[0], item[1]))
        self._events = events
        self._next = 0
        self.counts = {name: sum(1 for e in events if e[2] == name) for name in types}

    @property
    def first_time_s(self) -> float:
        """The first message's utime in seconds (NaN for an empty log)."""
        return self._events[0][0] * 1e-6 if self._events else float("nan")

    @property
    def last_time_s(self) -> float:
        """The last message's utime in seconds (NaN for an empty log)."""
        return self._events[-1][0] * 1e-6 if self._events else float("nan")

    @property
    def done(self) -> bool:
        return self._next >= len(self._events)

    def publish_through(self, time_s: float) -> int:
        """Publishes every not yet published message with ``utime <= time_s`` (half a
        microsecond of slack for the float tick times); returns how many."""
        limit_us = time_s * 1e6 + 0.5
        count = 0
        while self._next < len(self._events) and self._events[self._next][0] <= limit_us:
            _, _, channel, data = self._events[self._next]
            self._lcm.Publish(channel, data)
            self._next += 1
            count += 1
        return count


__all__ = [
    "CAMERA_SOURCE_KINDS",
    "BadImageMessage",
    "CameraMessageStats",
    "HumanoidCameraKinematics",
    "HumanoidStateToLcm",
    "LcmCameraSystems",
    "LcmChannels",
    "LcmImageArrayDecoder",
    "LcmLogPlayer",
    "LcmLogWriter",
    "LcmLogWriterSystem",
    "LcmRobotStateReceiver",
    "LogEvent",
    "RobotStateStats",
    "add_lcm_camera_source",
    "add_lcm_image_ports",
    "add_lcm_recorder",
    "decode_image_array",
    "encode_image_array",
    "joint_state_indices",
    "make_humanoid_kinematics_plant",
    "message_utime",
    "read_lcm_log",
]
