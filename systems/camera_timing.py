"""A sensor timing model: color and depth captured at different instants, and the camera velocity.

The simulated ``RgbdSensor`` renders color and depth of the same instant whenever its outputs are
evaluated. A Kinect/Xtion-class sensor does not: its color and depth streams run unsynchronized,
so a "frame" pairs a color image with a depth image captured up to a frame period earlier (or
later). While the head moves the two disagree, pixel labels land on the wrong 3D points, and the
map smears: the reason Wada et al. update the map only while the camera is still.

:class:`RgbdTimingModel` reproduces that. A periodic unrestricted update at the camera period
samples the live ``color_image``, ``depth_image`` and ``X_WC`` into a short history; the outputs
pair the newest color sample with the depth sample ``lag_frames`` periods older (or the reverse
with ``lagging_stream="color"``), and ``X_WC`` is the pose at the **color** capture: what a
driver reporting one time stamp per frame gives. ``depth_X_WC`` (the pose at the depth capture)
is there for measurement code only. The outputs depend only on the state, so the renderer runs
at most once per camera tick, not whenever someone evaluates a port.

Frames on demand. Rendering a frame costs more than everything else the pick does per camera
tick, and most frames are never used (the map fuses only frames of a still camera). With the
optional ``frames_wanted`` input connected (a consumer's demand, e.g. ``LabelMapFusion``'s), a tick
whose input is below 0.5 takes no sample and renders nothing; the outputs hold the last sample.
The first sample after such a gap starts a fresh history, so a lagging stream is never paired with
a frame from before the gap (until ``lag_frames`` new samples exist it repeats the oldest, as at
the start).

The camera's velocity, which gates the map updates, is
:class:`~shelfpick.systems.camera_kinematics.CameraKinematics`'s.
"""

# No ``from __future__ import annotations``: yaml_load_typed reads CameraTimingConfig's
# annotations at run time.

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, Context, EventStatus, LeafSystem, State
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from shelfpick.stage_timer import stage


@dataclasses.dataclass
class CameraTimingConfig:
    """Timing of the simulated RGB-D sensor.

    Attributes:
        period_s: The camera's frame period (30 Hz).
        lag_frames: How many frame periods the lagging stream's sample is older than the other
            (0: perfectly synchronized; 1: the default, one frame = 33 ms at 30 Hz).
        lagging_stream: ``"depth"`` (depth older than color) or ``"color"``.
    """

    period_s: float = 1.0 / 30.0
    lag_frames: int = 1
    lagging_stream: str = "depth"

    def validate(self, prefix: str = "CameraTimingConfig") -> None:
        """Raises ValueError naming the first bad field (``{prefix}.field``) and value."""
        if not (np.isfinite(self.period_s) and self.period_s > 0):
            raise ValueError(f"{prefix}.period_s must be > 0, got {self.period_s!r}")
        if int(self.lag_frames) != self.lag_frames or not 0 <= self.lag_frames <= 30:
            raise ValueError(
                f"{prefix}.lag_frames must be an integer in [0, 30], got {self.lag_frames!r}"
            )
        if self.lagging_stream not in ("depth", "color"):
            raise ValueError(
                f"{prefix}.lagging_stream must be 'depth' or 'color', got "
                f"{self.lagging_stream!r}"
            )

    @property
    def offset_s(self) -> float:
        """Time between the two captures of one output frame."""
        return self.lag_frames * self.period_s


@dataclasses.dataclass(frozen=True)
class _Sample:
    time_s: float
    color: ImageRgba8U
    depth: ImageDepth32F
    X_WC: RigidTransform
    label: ImageLabel16I | None = None

    def __deepcopy__(self, memo):
        # Samples are never modified once taken: Drake's state copies may share them.
        return self


class RgbdTimingModel(LeafSystem):
    """Sample-and-hold of color, depth and X_WC with one stream lagging by whole frames.

    Ports: inputs ``color_image``, ``depth_image``, ``X_WC`` (the live sensor's); outputs
    ``color_image``, ``depth_image``, ``X_WC`` (the color capture's pose), ``depth_X_WC`` (the
    depth capture's pose, measurement only), ``color_time_s`` and ``depth_time_s`` (1-vectors,
    the capture times; NaN before the first sample).

    With ``with_label_image`` an input and an output ``label_image`` (ImageLabel16I) follow the
    color stream (the renderer's labels are pixel-aligned with color; ground truth for
    measurement code).

    Input ``frames_wanted`` (1-vector, optional): when connected, only ticks where it is >= 0.5
    take a sample (see the module docstring).

    Before ``lag_frames`` samples exist the lagging stream repeats the oldest one.
    """

    def __init__(self, config: CameraTimingConfig | None = None, with_label_image: bool = False):
        super().__init__()
        self._config = config if config is not None else CameraTimingConfig()
        self._config.validate()
        self._color_in = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U())
        )
        self._depth_in = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F())
        )
        self._X_WC_in = self.DeclareAbstractInputPort(
            "X_WC", AbstractValue.Make(RigidTransform())
        )
        self._wanted_in = self.DeclareVectorInputPort("frames_wanted", 1)
        self._label_in = None
        if with_label_image:
            self._label_in = self.DeclareAbstractInputPort(
                "label_image", AbstractValue.Make(ImageLabel16I())
            )
        # Newest last; a tuple so the state value is immutable and cheap to copy.
        self._history_index = self.DeclareAbstractState(Value[object](()))
        state_only = {self.abstract_state_ticket(self._history_index)}
        for name, allocate, pick, field in (
            ("color_image", ImageRgba8U, self._color_sample, "color"),
            ("depth_image", ImageDepth32F, self._depth_sample, "depth"),
            ("X_WC", RigidTransform, self._color_sample, "X_WC"),
            ("depth_X_WC", RigidTransform, self._depth_sample, "X_WC"),
            *((("label_image", ImageLabel16I, self._color_sample, "label"),)
              if with_label_image else ()),
        ):
            self.DeclareAbstractOutputPort(
                name,
                lambda allocate=allocate: AbstractValue.Make(allocate()),
                self._make_calc(pick, field),
                prerequisites_of_calc=state_only,
            )
        self.DeclareVectorOutputPort(
            "color_time_s", 1, lambda context, output: self._calc_time(
                self._color_sample(context), output),
            prerequisites_of_calc=state_only,
        )
        self.DeclareVectorOutputPort(
            "depth_time_s", 1, lambda context, output: self._calc_time(
                self._depth_sample(context), output),
            prerequisites_of_calc=state_only,
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._config.period_s, 0.0, self._sample)

    @property
    def config(self) -> CameraTimingConfig:
        return self._config

    @staticmethod
    def _make_calc(pick, field: str):
        def calc(context: Context, output) -> None:
            sample = pick(context)
            # Before the first sample the output keeps its default (an empty image, identity).
            if sample is not None:
                output.set_value(getattr(sample, field))

        return calc

    def _history(self, context: Context) -> tuple[_Sample, ...]:
        return context.get_abstract_state(self._history_index).get_value()

    def _pick(self, context: Context, lagging: bool) -> _Sample | None:
        history = self._history(context)
        if not history:
            return None
        lag = self._config.lag_frames if lagging else 0
        return history[max(0, len(history) - 1 - lag)]

    def _color_sample(self, context: Context) -> _Sample | None:
        return self._pick(context, self._config.lagging_stream == "color")

    def _depth_sample(self, context: Context) -> _Sample | None:
        return self._pick(context, self._config.lagging_stream == "depth")

    @staticmethod
    def _calc_time(sample: _Sample | None, output: BasicVector) -> None:
        output.SetFromVector([sample.time_s if sample is not None else np.nan])

    def _sample(self, context: Context, state: State) -> EventStatus | None:
        if self._wanted_in.HasValue(context) and self._wanted_in.Eval(context)[0] < 0.5:
            # Nothing changed. Alone, Drake then keeps the caches computed from the held frames;
            # in a diagram whose other systems update on the same tick it recomputes them anyway
            # (the FCN therefore reuses its prediction for an identical frame itself).
            return EventStatus.DidNothing()
        now = context.get_time()
        with stage("rendering"):
            # Copies: the sensor's cached images are overwritten by the next render.
            color = copy_image(self._color_in.Eval(context))
            depth = copy_image(self._depth_in.Eval(context))
            label = None if self._label_in is None else copy_image(self._label_in.Eval(context))
        sample = _Sample(
            time_s=now, color=color, depth=depth, X_WC=RigidTransform(self._X_WC_in.Eval(context)),
            label=label,
        )
        history = self._history(context)
        if history and now - history[-1].time_s > 1.5 * self._config.period_s:
            history = ()  # a gap: the older samples are not this frame's neighbours
        history = (*history, sample)[-(self._config.lag_frames + 1):]
        state.get_mutable_abstract_state(self._history_index).set_value(history)
        return None


def copy_image(image):
    """A deep copy of a Drake image (a sensor's cached output is overwritten by its next
    render; an empty image stays empty)."""
    copy = type(image)(image.width(), image.height())
    if image.width() and image.height():
        copy.mutable_data[:] = image.data
    return copy


__all__ = ["CameraTimingConfig", "RgbdTimingModel", "copy_image"]
