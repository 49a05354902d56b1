"""Sensor timing model: depth one frame older than color, sample-and-hold of the frames."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from shelfpick.systems.camera_timing import CameraTimingConfig, RgbdTimingModel, copy_image

PERIOD_S = 0.1


def _feed_frame(model, context, k):
    """Frame k: pixels = k, depth = k, X_WC.x = k."""
    color = ImageRgba8U(4, 3)
    color.mutable_data[:] = k
    depth = ImageDepth32F(4, 3)
    depth.mutable_data[:] = float(k)
    model.GetInputPort("color_image").FixValue(context, color)
    model.GetInputPort("depth_image").FixValue(context, depth)
    model.GetInputPort("X_WC").FixValue(context, RigidTransform([float(k), 0.0, 0.0]))


def _run_ticks(config, ticks=4):
    """Feeds frame k (pixels = k, X_WC.x = k) during tick k; returns the model and context."""
    model = RgbdTimingModel(config)
    context = model.CreateDefaultContext()
    simulator = Simulator(model, context)
    for k in range(ticks):
        _feed_frame(model, context, k)
        simulator.AdvanceTo(k * PERIOD_S + PERIOD_S / 2)
    return model, context


def _outputs(model, context):
    return (
        int(model.GetOutputPort("color_image").Eval(context).data[0, 0, 0]),
        float(model.GetOutputPort("depth_image").Eval(context).data[0, 0, 0]),
        model.GetOutputPort("X_WC").Eval(context).translation()[0],
        model.GetOutputPort("depth_X_WC").Eval(context).translation()[0],
        model.GetOutputPort("color_time_s").Eval(context)[0],
        model.GetOutputPort("depth_time_s").Eval(context)[0],
    )


def test_depth_lags_color_by_one_frame_and_X_WC_is_the_color_capture():
    model, context = _run_ticks(CameraTimingConfig(period_s=PERIOD_S))
    color, depth, x_color, x_depth, t_color, t_depth = _outputs(model, context)
    assert (color, depth, x_color, x_depth) == (3, 2.0, 3.0, 2.0)
    assert t_color == pytest.approx(0.3) and t_depth == pytest.approx(0.2)
    assert model.config.offset_s == pytest.approx(PERIOD_S)


def test_color_can_lag_and_zero_lag_is_synchronized():
    model, context = _run_ticks(
        CameraTimingConfig(period_s=PERIOD_S, lag_frames=2, lagging_stream="color")
    )
    assert _outputs(model, context)[:4] == (1, 3.0, 1.0, 3.0)
    model, context = _run_ticks(CameraTimingConfig(period_s=PERIOD_S, lag_frames=0))
    assert _outputs(model, context)[:4] == (3, 3.0, 3.0, 3.0)


def test_before_enough_samples_the_lagging_stream_repeats_the_oldest():
    model, context = _run_ticks(CameraTimingConfig(period_s=PERIOD_S), ticks=1)
    assert _outputs(model, context)[:4] == (0, 0.0, 0.0, 0.0)
    empty = RgbdTimingModel(CameraTimingConfig(period_s=PERIOD_S))
    empty_context = empty.CreateDefaultContext()
    assert empty.GetOutputPort("color_image").Eval(empty_context).width() == 0
    assert np.isnan(empty.GetOutputPort("color_time_s").Eval(empty_context)[0])


def test_bad_config_names_the_field():
    for bad, field in (
        (CameraTimingConfig(period_s=0.0), "period_s"),
        (CameraTimingConfig(lag_frames=-1), "lag_frames"),
        (CameraTimingConfig(lagging_stream="both"), "lagging_stream"),
    ):
        with pytest.raises(ValueError, match=field):
            RgbdTimingModel(bad)


def test_bad_config_messages_name_the_prefix_field_and_value():
    with pytest.raises(ValueError, match=r"perception.timing.lag_frames must be an integer in "
                       r"\[0, 30\], got 31"):
        CameraTimingConfig(lag_frames=31).validate("perception.timing")
    with pytest.raises(ValueError, match="CameraTimingConfig.lagging_stream .* got 'both'"):
        CameraTimingConfig(lagging_stream="both").validate()


def test_copy_image_is_deep_and_keeps_empty_images_empty():
    image = ImageRgba8U(4, 3)
    image.mutable_data[:] = 7
    copy = copy_image(image)
    image.mutable_data[:] = 0
    assert copy.width() == 4 and np.all(copy.data == 7)
    assert copy_image(ImageDepth32F()).size() == 0


def _run_wanted(wanted_per_tick):
    """Like ``_run_ticks`` with ``frames_wanted`` fixed per tick; returns the model, context and
    the outputs after each tick."""
    model = RgbdTimingModel(CameraTimingConfig(period_s=PERIOD_S))
    context = model.CreateDefaultContext()
    simulator = Simulator(model, context)
    outputs = []
    for k, wanted in enumerate(wanted_per_tick):
        _feed_frame(model, context, k)
        model.GetInputPort("frames_wanted").FixValue(context, [wanted])
        simulator.AdvanceTo(k * PERIOD_S + PERIOD_S / 2)
        empty = model.GetOutputPort("color_image").Eval(context).width() == 0
        outputs.append(None if empty else _outputs(model, context)[:4])
    return outputs


def test_unwanted_ticks_take_no_sample_and_the_outputs_hold():
    outputs = _run_wanted([0.0, 1.0, 1.0, 0.0, 0.0])
    assert outputs[0] is None  # nothing sampled yet: the empty default image
    assert outputs[2] == (2, 1.0, 2.0, 1.0)  # depth lags color by one frame
    assert outputs[3] == outputs[4] == outputs[2]  # held, nothing rendered


def test_a_sample_after_a_gap_is_never_paired_with_one_from_before_it():
    outputs = _run_wanted([1.0, 1.0, 0.0, 0.0, 1.0, 1.0])
    # Tick 4 follows a gap: its depth is its own (as at the start), not tick 1's.
    assert outputs[4] == (4, 4.0, 4.0, 4.0)
    assert outputs[5] == (5, 4.0, 5.0, 4.0)


def test_an_unconnected_frames_wanted_samples_every_tick():
    model, context = _run_ticks(CameraTimingConfig(period_s=PERIOD_S), ticks=3)
    assert _outputs(model, context)[:2] == (2, 1.0)


def test_an_unwanted_tick_keeps_the_caches_of_the_held_frame():
    builder = DiagramBuilder()
    model = builder.AddSystem(RgbdTimingModel(CameraTimingConfig(period_s=PERIOD_S)))
    counter = builder.AddSystem(_CountingConsumer())
    builder.Connect(model.GetOutputPort("color_image"), counter.get_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    model_context = model.GetMyContextFromRoot(context)
    model.GetInputPort("color_image").FixValue(model_context, ImageRgba8U(4, 3))
    model.GetInputPort("depth_image").FixValue(model_context, ImageDepth32F(4, 3))
    model.GetInputPort("X_WC").FixValue(model_context, RigidTransform())
    wanted = model.GetInputPort("frames_wanted")
    wanted.FixValue(model_context, [1.0])
    simulator = Simulator(diagram, context)
    counter_context = counter.GetMyContextFromRoot(context)
    simulator.AdvanceTo(0.05)
    counter.get_output_port().Eval(counter_context)
    wanted.FixValue(model_context, [0.0])
    for k in range(1, 4):
        simulator.AdvanceTo(k * PERIOD_S + PERIOD_S / 2)
        counter.get_output_port().Eval(counter_context)
    assert counter.calcs == 1  # a consumer of the held frame computed once, not per tick
    wanted.FixValue(model_context, [1.0])
    simulator.AdvanceTo(0.45)
    counter.get_output_port().Eval(counter_context)
    assert counter.calcs == 2


class _CountingConsumer(LeafSystem):
    """Counts how often its output (a function of the color image) is computed."""

    def __init__(self):
        super().__init__()
        self.calcs = 0
        port = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self.DeclareVectorOutputPort("width", 1, self._calc, prerequisites_of_calc={port.ticket()})

    def _calc(self, context, output):
        self.calcs += 1
        output.SetAtIndex(0, self.get_input_port().Eval(context).width())

