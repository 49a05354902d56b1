"""Sensor timing model: depth one frame older than color, sample-and-hold of the frames."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from shelfpick.systems.camera_timing import CameraTimingConfig, RgbdTimingModel, copy_image

PERIOD_S = 0.1


def _run_ticks(config, ticks=4):
    """Feeds frame k (pixels = k, X_WC.x = k) during tick k; returns the model and context."""
    model = RgbdTimingModel(config)
    context = model.CreateDefaultContext()
    simulator = Simulator(model, context)
    for k in range(ticks):
        color = ImageRgba8U(4, 3)
        color.mutable_data[:] = k
        depth = ImageDepth32F(4, 3)
        depth.mutable_data[:] = float(k)
        model.GetInputPort("color_image").FixValue(context, color)
        model.GetInputPort("depth_image").FixValue(context, depth)
        model.GetInputPort("X_WC").FixValue(context, RigidTransform([float(k), 0.0, 0.0]))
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
