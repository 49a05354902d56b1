"""SensorFaults: an RGB-D camera's faults between the camera source and perception.

A thin adapter over :mod:`shelfpick.perception.sensor_noise`. At each camera tick (a periodic
unrestricted update at the frame period, and once at initialization) it samples the source's
``color_image``, ``depth_image``, ``X_WC`` (and ``label_image``), applies the configured faults
and holds the result as the delivered frame:

* a dropped frame (probability ``dropped_frame_probability``) delivers nothing: the outputs keep
  the last delivered frame, its pose included, as a driver's latest-message buffer does (the very
  first frame is always delivered, so consumers never see an empty image);
* depth noise sigma = k z^2, and missing depth on the catalog's ``no_usable_depth`` items (and
  with ``missing_depth_on_dark_items`` its ``dark`` ones), whose pixels are known from the
  renderer's catalog label image: this is sensor simulation, the one place besides dataset
  generation and measurement allowed to read render ground truth;
* a calibration offset: ``X_WC`` reported as ``X_WC * X_offset``.

The outputs have the source's port names, so perception is wired to this system exactly as to
the camera. Randomness: every draw comes from ``frame_rng(seed, frame index, stream)``, with the
scenario's seed; the outputs depend on the state only, so repeated evaluations and reruns give
the same frames. (A consumer that samples on the same camera tick, like ``RgbdTimingModel``,
sees a frame one period later than it would without this system: a driver's latency.)

When every frame fault is off the runner leaves this system out, so a clean run is the same
diagram as before faults existed.

Ports: inputs ``color_image`` (ImageRgba8U), ``depth_image`` (ImageDepth32F, m), ``X_WC``
(RigidTransform), and with ``with_label_image`` ``label_image`` (ImageLabel16I, catalog ids);
outputs the same names, plus ``frames_delivered`` and ``frames_dropped`` (1-vectors, counts).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, LeafSystem, State
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from shelfpick.models.catalog import load_catalog
from shelfpick.perception.sensor_noise import (
    STREAM_DEPTH_NOISE,
    STREAM_MISSING_DEPTH,
    SensorFaultsConfig,
    add_depth_noise,
    drop_depth_on_labels,
    frame_index,
    frame_is_dropped,
    frame_rng,
    offset_camera_pose,
)
from shelfpick.systems.camera_timing import copy_image


def missing_depth_labels(include_dark: bool = False) -> tuple[int, ...]:
    """Catalog labels whose surfaces return no depth: ``no_usable_depth`` (transparent, mesh),
    and with ``include_dark`` the ``dark`` items."""
    return tuple(
        item.label
        for item in load_catalog()
        if item.no_usable_depth or (include_dark and item.dark)
    )


@dataclasses.dataclass(frozen=True)
class _Delivered:
    """The frame the outputs show and the counters (immutable: state copies may share it)."""

    color: ImageRgba8U | None = None
    depth: ImageDepth32F | None = None
    X_WC: RigidTransform | None = None
    label: ImageLabel16I | None = None
    last_frame_index: int = -1
    frames_delivered: int = 0
    frames_dropped: int = 0

    def __deepcopy__(self, memo):
        return self


class SensorFaults(LeafSystem):
    """Applies :class:`SensorFaultsConfig`'s frame faults to a camera stream (module docstring).

    Args:
        config: The faults (its ``extra_rgb_depth_lag_frames`` is the timing model's, ignored
            here).
        period_s: The camera's frame period.
        seed: The scenario's random seed.
        with_label_image: Declare the ``label_image`` input and output (needed for missing
            depth; passed through, aligned with color, for measurement code).
    """

    def __init__(
        self,
        config: SensorFaultsConfig,
        period_s: float,
        seed: int = 0,
        with_label_image: bool = True,
    ):
        super().__init__()
        config.validate()
        if not (np.isfinite(period_s) and period_s > 0):
            raise ValueError(f"SensorFaults period_s must be > 0, got {period_s!r}")
        if config.missing_depth_fraction > 0 and not with_label_image:
            raise ValueError(
                "SensorFaults: missing_depth_fraction "
                f"{config.missing_depth_fraction!r} needs with_label_image=True (the pixels of "
                "the items without usable depth come from the label image)"
            )
        self._config = config
        self._period_s = float(period_s)
        self._seed = int(seed)
        self._missing_labels = missing_depth_labels(config.missing_depth_on_dark_items)
        self._color_in = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U())
        )
        self._depth_in = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F())
        )
        self._X_WC_in = self.DeclareAbstractInputPort("X_WC", AbstractValue.Make(RigidTransform()))
        self._label_in = None
        if with_label_image:
            self._label_in = self.DeclareAbstractInputPort(
                "label_image", AbstractValue.Make(ImageLabel16I())
            )
        self._state_index = self.DeclareAbstractState(Value[object](_Delivered()))
        state_only = {self.abstract_state_ticket(self._state_index)}
        outputs = [
            ("color_image", ImageRgba8U, "color"),
            ("depth_image", ImageDepth32F, "depth"),
            ("X_WC", RigidTransform, "X_WC"),
        ]
        if with_label_image:
            outputs.append(("label_image", ImageLabel16I, "label"))
        for name, allocate, field in outputs:
            self.DeclareAbstractOutputPort(
                name,
                lambda allocate=allocate: AbstractValue.Make(allocate()),
                self._make_calc(field),
                prerequisites_of_calc=state_only,
            )
        for name in ("frames_delivered", "frames_dropped"):
            self.DeclareVectorOutputPort(
                name,
                1,
                lambda context, output, name=name: output.SetAtIndex(
                    0, float(getattr(self._delivered(context), name))
                ),
                prerequisites_of_calc=state_only,
            )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._sample)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period_s, 0.0, self._sample)

    @property
    def config(self) -> SensorFaultsConfig:
        return self._config

    def _delivered(self, context: Context) -> _Delivered:
        return context.get_abstract_state(self._state_index).get_value()

    def _make_calc(self, field: str):
        def calc(context: Context, output) -> None:
            value = getattr(self._delivered(context), field)
            # Before the first sample the output keeps its default (an empty image, identity).
            if value is not None:
                output.set_value(value)

        return calc

    def _sample(self, context: Context, state: State) -> None:
        previous = self._delivered(context)
        index = frame_index(context.get_time(), self._period_s)
        if index == previous.last_frame_index:
            return  # the initialization sample and the first tick are the same frame
        config = self._config
        if previous.color is not None and frame_is_dropped(
            self._seed, index, config.dropped_frame_probability
        ):
            delivered = dataclasses.replace(
                previous, last_frame_index=index, frames_dropped=previous.frames_dropped + 1
            )
        else:
            delivered = self._deliver(context, index, previous)
        state.get_mutable_abstract_state(self._state_index).set_value(delivered)

    def _deliver(self, context: Context, index: int, previous: _Delivered) -> _Delivered:
        config = self._config
        color = copy_image(self._color_in.Eval(context))
        depth_in = self._depth_in.Eval(context)
        label = None if self._label_in is None else copy_image(self._label_in.Eval(context))
        depth = copy_image(depth_in)
        if depth.size():
            values = np.asarray(depth_in.data)[:, :, 0]
            if config.depth_noise_k_per_m > 0:
                values = add_depth_noise(
                    values,
                    config.depth_noise_k_per_m,
                    frame_rng(self._seed, index, STREAM_DEPTH_NOISE),
                )
            if config.missing_depth_fraction > 0:
                values = drop_depth_on_labels(
                    values,
                    np.asarray(label.data)[:, :, 0],
                    self._missing_labels,
                    config.missing_depth_fraction,
                    frame_rng(self._seed, index, STREAM_MISSING_DEPTH),
                )
            depth.mutable_data[:, :, 0] = values
        X_WC = RigidTransform(self._X_WC_in.Eval(context))
        if config.has_calibration_offset():
            X_WC = offset_camera_pose(
                X_WC, config.calibration_translation_m, config.calibration_rpy_deg
            )
        return _Delivered(
            color=color,
            depth=depth,
            X_WC=X_WC,
            label=label,
            last_frame_index=index,
            frames_delivered=previous.frames_delivered + 1,
            frames_dropped=previous.frames_dropped,
        )


def add_sensor_faults(
    builder,
    source,
    label_image,
    config: SensorFaultsConfig,
    period_s: float,
    seed: int,
):
    """Adds a SensorFaults system fed by a camera source and returns the faulty source.

    Args:
        builder: The DiagramBuilder holding the source.
        source: A ``systems.perception_diagram.CameraSourcePorts``.
        label_image: The renderer's catalog label image port (ImageLabel16I), for missing depth.
        config: The faults.
        period_s: The camera's frame period.
        seed: The scenario's random seed.

    Returns:
        ``(faulty_source, system)``: a copy of ``source`` whose ``color_image``, ``depth_image``,
        ``X_WC`` (and ``label_image`` when the source had one) are the fault system's outputs.
    """
    faults = builder.AddNamedSystem(
        "sensor_faults", SensorFaults(config, period_s, seed, with_label_image=True)
    )
    for name in ("color_image", "depth_image", "X_WC"):
        builder.Connect(getattr(source, name), faults.GetInputPort(name))
    builder.Connect(label_image, faults.GetInputPort("label_image"))
    faulty = dataclasses.replace(
        source,
        color_image=faults.GetOutputPort("color_image"),
        depth_image=faults.GetOutputPort("depth_image"),
        X_WC=faults.GetOutputPort("X_WC"),
        label_image=None if source.label_image is None else faults.GetOutputPort("label_image"),
    )
    return faulty, faults


def frames_counts(system: SensorFaults, context: Context) -> dict[str, int]:
    """``{"frames_delivered": n, "frames_dropped": m}`` of ``system`` in its ``context``."""
    return {
        name: int(system.GetOutputPort(name).Eval(context)[0])
        for name in ("frames_delivered", "frames_dropped")
    }


__all__ = [
    "SensorFaults",
    "SensorFaultsConfig",
    "add_sensor_faults",
    "frames_counts",
    "missing_depth_labels",
]
