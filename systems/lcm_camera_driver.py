"""The LCM camera driver's image side: subscriber of ``lcmt_image_array`` and its decoder.

Why our own decoder instead of Drake's ``LcmImageArrayToImages``: a driver's bad message (wrong
size, unknown encoding, a missing image) must be reported, counted and skipped while the run goes
on; Drake's converter gives no such report. :class:`LcmImageArrayDecoder` holds the last good
frame and counts each rejected message by reason in ``message_stats``
(:class:`~shelfpick.systems.lcm_image_codec.CameraMessageStats`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from drake import lcmt_image_array
from pydrake.common.value import AbstractValue, Value
from pydrake.systems.framework import (
    BasicVector,
    Context,
    DiagramBuilder,
    LeafSystem,
    State,
    ValueProducer,
)
from pydrake.systems.lcm import LcmInterfaceSystem, LcmSubscriberSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from shelfpick.systems.lcm_image_codec import (
    BadImageMessage,
    CameraMessageStats,
    decode_image_array,
)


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


def add_lcm_image_ports(
    builder: DiagramBuilder, lcm, channel: str, width: int, height: int,
    add_interface: bool = True,
) -> LcmImageArrayDecoder:
    """Adds a driver's image side: an ``LcmSubscriberSystem`` of ``lcmt_image_array`` and its
    :class:`LcmImageArrayDecoder`.

    Args:
        builder: The builder.
        lcm: The ``DrakeLcm`` bus (``memq://`` in tests and replays, ``udpm://`` on hardware).
        channel: The image channel (``CameraSourceConfig.image_channel``).
        width: The camera's image width.
        height: Its image height.
        add_interface: Also add the ``LcmInterfaceSystem`` named ``lcm_interface`` that pumps
            ``lcm`` (once per bus and diagram).

    Returns:
        The decoder (named ``lcm_image_decoder``): its ``color_image`` and ``depth_image`` are
        the source's images, ``message_stats`` its report.
    """
    if add_interface:
        builder.AddNamedSystem("lcm_interface", LcmInterfaceSystem(lcm))
    subscriber = builder.AddNamedSystem(
        "lcm_image_subscriber", LcmSubscriberSystem.Make(channel, lcmt_image_array, lcm)
    )
    decoder = builder.AddNamedSystem("lcm_image_decoder", LcmImageArrayDecoder(width, height))
    builder.Connect(subscriber.get_output_port(), decoder.GetInputPort("image_array"))
    return decoder


__all__ = ["LcmImageArrayDecoder", "add_lcm_image_ports"]
