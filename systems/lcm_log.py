"""LCM log files of the camera source: reader, writer, player, and the recorder's wiring.

The recorder (:func:`add_lcm_recorder`) is the inverse of the ``lcm`` camera source: Drake's
``ImageToLcmImageArrayT`` and ``LcmPublisherSystem`` publish the simulated sensor's color and depth
and :class:`~shelfpick.systems.lcm_robot_state.HumanoidStateToLcm` the joint state, every camera
tick, into any ``DrakeLcm`` or, through :class:`LcmLogWriter`, a standard LCM log file.
:class:`LcmLogPlayer` publishes a log's messages into an in-process bus by their ``utime`` as
simulated time reaches it: the ``replay`` source.

Why the replay gives the sim run's map voxel for voxel. The recorder publishes at camera tick
``t_k`` what the sim's perception reads at its updates of ``t_k`` (publish events at ``t_k`` see
the same context as the unrestricted updates of ``t_k``): the raw sensor frame (before the sensor
timing model, which the replay applies again downstream) and the robot state, stamped
``utime = t_k``. The player publishes every message of ``utime <= t_k`` before the simulator
handles the updates of ``t_k``, so the subscribers hold exactly the messages of tick ``t_k``
then (checked by ``tests/test_lcm_replay.py``).
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from drake import lcmt_drake_signal, lcmt_image_array
from pydrake.lcm import DrakeLcm
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Context, DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmPublisherSystem
from pydrake.systems.sensors import ImageToLcmImageArrayT, PixelType

from shelfpick.systems.lcm_robot_state import HumanoidStateToLcm

if TYPE_CHECKING:
    from shelfpick.systems.camera_source import CameraSourceConfig

_LOG_SYNC_WORD = 0xEDA1DA01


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
        config: The camera source whose channels (``image_channel``, ``state_channel``,
            ``velocity_channel``) are replayed.

    Attributes:
        counts: Channel -> messages of it in the log (replayed ones).
        skipped_events: Events on those channels that are not of the channel's type.
    """

    def __init__(self, path: str | Path, lcm, config: CameraSourceConfig):
        config.validate()
        types = {config.image_channel: lcmt_image_array, config.state_channel: lcmt_drake_signal,
                 config.velocity_channel: lcmt_drake_signal}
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


def add_lcm_recorder(
    builder: DiagramBuilder,
    lcm,
    color_image,
    depth_image,
    humanoid_state,
    plant: MultibodyPlant,
    instance: ModelInstanceIndex,
    period_s: float,
    config: CameraSourceConfig,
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
        config: The camera source whose channels are published.
        compress: zlib-compress the images.
    """
    config.validate()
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
        LcmPublisherSystem.Make(config.image_channel, lcmt_image_array, lcm,
                                publish_period=period_s, use_cpp_serializer=True),
    )
    builder.Connect(encoder.get_output_port(), image_publisher.get_input_port())
    to_lcm = builder.AddNamedSystem("humanoid_state_to_lcm", HumanoidStateToLcm(plant, instance))
    builder.Connect(humanoid_state, to_lcm.GetInputPort("humanoid_state"))
    for name, channel in (("robot_state", config.state_channel),
                          ("robot_velocity", config.velocity_channel)):
        publisher = builder.AddNamedSystem(
            f"lcm_{name}_publisher",
            LcmPublisherSystem.Make(channel, lcmt_drake_signal, lcm, publish_period=period_s),
        )
        builder.Connect(to_lcm.GetOutputPort(name), publisher.get_input_port())
    if writer is not None:
        builder.AddNamedSystem("lcm_log_writer", LcmLogWriterSystem(writer, period_s))


__all__ = [
    "LcmLogPlayer",
    "LcmLogWriter",
    "LcmLogWriterSystem",
    "LogEvent",
    "add_lcm_recorder",
    "message_utime",
    "read_lcm_log",
]
