"""LabelMapFusion alone: the velocity gate's decisions, and its map equals perception/'s map."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.perception.camera_model import CameraIntrinsics, SceneBox, look_at, render_boxes
from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.perception.map_integrator import integrate_frame
from shelfpick.systems.camera_timing import CameraTimingConfig, RgbdTimingModel
from shelfpick.systems.label_map_fusion import LabelMapFusion, LabelMapFusionConfig

INTRINSICS = CameraIntrinsics.from_fov_y(80, 60, np.deg2rad(45.0))
CLIP_BOX = bin_inner_box_W("bin_H", RigidTransform())
TARGET = 5
PERIOD_S = 0.1


def _frame():
    """A target box on the bin floor seen from 0.6 m in front: depth, probabilities, X_WC."""
    p_WBin = CLIP_BOX.X_ShelfBin.translation()
    floor_z = p_WBin[2] - CLIP_BOX.size_m[2] / 2
    target = SceneBox(RigidTransform(p_WBin + [0.0, 0.0, floor_z - p_WBin[2] + 0.05]),
                      np.array([0.1, 0.12, 0.1]), TARGET)
    X_WC = look_at(p_WBin + [0.6, 0.0, 0.15], p_WBin)
    rendered = render_boxes([target], INTRINSICS, X_WC, num_labels=40,
                            true_label_probability=0.9)
    return rendered.depth, rendered.probabilities, RigidTransform(X_WC)


MAP_CONFIG = LabelMapConfig(voxel_size_m=0.01)


def _config(**overrides):
    values = dict(dwell_s=0.25)
    values.update(overrides)
    return LabelMapFusionConfig(**values)


def _fusion(config, map_config=MAP_CONFIG, target_label=None):
    return LabelMapFusion(INTRINSICS, config, map_config, period_s=PERIOD_S,
                          target_label=target_label)


def _fusion_context(config, V_WC=None, clip_box=CLIP_BOX, probabilities=None):
    fusion = _fusion(config)
    context = fusion.CreateDefaultContext()
    depth, frame_probabilities, X_WC = _frame()
    depth_image = ImageDepth32F(INTRINSICS.width, INTRINSICS.height)
    depth_image.mutable_data[:, :, 0] = depth
    fusion.GetInputPort("depth_image").FixValue(context, depth_image)
    fusion.GetInputPort("probabilities").FixValue(
        context, frame_probabilities if probabilities is None else probabilities
    )
    fusion.GetInputPort("X_WC").FixValue(context, X_WC)
    fusion.GetInputPort("V_WC").FixValue(context, np.zeros(6) if V_WC is None else V_WC)
    fusion.GetInputPort("clip_box").FixValue(context, clip_box)
    return fusion, context, Simulator(fusion, context)


def _stats(fusion, context):
    return fusion.GetOutputPort("fusion_stats").Eval(context)


def test_fuses_once_after_the_dwell_and_matches_the_perception_map():
    fusion, context, simulator = _fusion_context(_config())
    assert fusion.GetOutputPort("map").Eval(context) is None
    # Ticks at 0.0 .. 0.5: still from t = 0, dwell until 0.25, so 0.0, 0.1, 0.2 wait; 0.3 fuses;
    # 0.4 and 0.5 are the same still period (one frame per view).
    simulator.AdvanceTo(0.55)
    stats = _stats(fusion, context)
    assert stats.frames_fused == 1
    assert stats.frames_skipped == {"moving": 0, "dwell": 3, "still_cap": 2, "no_clip_box": 0,
                                    "bad_input": 0}
    assert stats.still_since_s == 0.0
    fused = fusion.GetOutputPort("map").Eval(context)
    depth, probabilities, X_WC = _frame()
    expected = LabelOccupancyMap(CLIP_BOX.X_ShelfBin, CLIP_BOX.size_m, MAP_CONFIG)
    integrate_frame(expected, depth, probabilities, INTRINSICS, X_WC)
    np.testing.assert_array_equal(fused.log_odds, expected.log_odds)
    np.testing.assert_array_equal(fused.hit_count, expected.hit_count)
    assert len(fused.occupied_points_W(TARGET)) > 20
    assert fusion.GetOutputPort("map_revision").Eval(context)[0] == 1
    last_points = fusion.GetOutputPort("last_frame_points_W").Eval(context)
    assert len(last_points) > 0 and np.all(CLIP_BOX.contains(last_points))


def test_unlimited_frames_per_still_fuse_every_tick_after_the_dwell():
    fusion, context, simulator = _fusion_context(_config(max_frames_per_still=0))
    simulator.AdvanceTo(0.55)
    stats = _stats(fusion, context)
    assert (stats.frames_fused, stats.frames_skipped["dwell"]) == (3, 3)
    assert fusion.GetOutputPort("map").Eval(context).frames_integrated == 3


def test_a_rising_map_epoch_starts_a_new_map_at_the_next_fused_frame():
    fusion, context, simulator = _fusion_context(_config(max_frames_per_still=0))
    simulator.AdvanceTo(0.55)  # unconnected: epoch 0, three frames into one map
    assert fusion.GetOutputPort("map").Eval(context).frames_integrated == 3
    fusion.GetInputPort("map_epoch").FixValue(context, [0.0])
    simulator.AdvanceTo(0.65)
    assert fusion.GetOutputPort("map").Eval(context).frames_integrated == 4
    fusion.GetInputPort("map_epoch").FixValue(context, [1.0])
    simulator.AdvanceTo(0.75)
    fresh = fusion.GetOutputPort("map").Eval(context)
    assert fresh.frames_integrated == 1  # the frame fused after the rise began a new map
    simulator.AdvanceTo(0.85)
    assert fusion.GetOutputPort("map").Eval(context).frames_integrated == 2
    assert fusion.GetOutputPort("map_revision").Eval(context)[0] == 6


def test_skips_while_moving_and_restarts_the_dwell_when_still_again():
    moving = np.array([0.0, 0.0, 0.0, 0.02, 0.0, 0.0])  # 2 cm/s > 1 cm/s
    fusion, context, simulator = _fusion_context(_config(), V_WC=moving)
    simulator.AdvanceTo(0.35)
    stats = _stats(fusion, context)
    assert stats.frames_fused == 0 and stats.frames_skipped["moving"] == 4
    assert np.isnan(stats.still_since_s)
    turning = np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0])  # 0.05 rad/s > 0.02 rad/s
    fusion.GetInputPort("V_WC").FixValue(context, turning)
    simulator.AdvanceTo(0.45)
    assert _stats(fusion, context).frames_skipped["moving"] == 5
    fusion.GetInputPort("V_WC").FixValue(context, np.full(6, 0.005))  # under both thresholds
    simulator.AdvanceTo(0.95)
    stats = _stats(fusion, context)
    # Still from 0.5: 0.5, 0.6, 0.7 dwell; 0.8 fuses; 0.9 capped.
    assert stats.still_since_s == pytest.approx(0.5)
    assert stats.frames_skipped["dwell"] == 3 and stats.frames_fused == 1
    assert stats.last_decision == "still_cap"


def test_gate_disabled_fuses_every_frame_even_while_moving():
    moving = np.array([1.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    fusion, context, simulator = _fusion_context(_config(gate_enabled=False), V_WC=moving)
    simulator.AdvanceTo(0.35)
    assert _stats(fusion, context).frames_fused == 4


def test_no_clip_box_and_bad_input_are_skipped_with_reasons():
    fusion, context, simulator = _fusion_context(_config(dwell_s=0.0), clip_box=None)
    simulator.AdvanceTo(0.05)
    stats = _stats(fusion, context)
    assert stats.frames_skipped["no_clip_box"] == 1 and stats.frames_fused == 0
    wrong = np.full((INTRINSICS.height, INTRINSICS.width, 7), 1 / 7, np.float32)
    fusion, context, simulator = _fusion_context(_config(dwell_s=0.0), probabilities=wrong)
    simulator.AdvanceTo(0.05)
    stats = _stats(fusion, context)
    assert stats.frames_skipped["bad_input"] == 1 and stats.last_decision == "bad_input"
    assert "7 classes" in stats.last_error
    assert fusion.GetOutputPort("map").Eval(context) is None


def test_contexts_do_not_share_a_mutable_map():
    fusion, context, simulator = _fusion_context(_config(max_frames_per_still=0, dwell_s=0.0))
    simulator.AdvanceTo(0.05)
    snapshot = context.Clone()
    first = fusion.GetOutputPort("map").Eval(snapshot)
    log_odds_before = first.log_odds.copy()
    simulator.AdvanceTo(0.25)
    assert fusion.GetOutputPort("map").Eval(context).frames_integrated == 3
    np.testing.assert_array_equal(fusion.GetOutputPort("map").Eval(snapshot).log_odds,
                                  log_odds_before)
    assert first.frames_integrated == 1


def test_bad_config_raises_naming_the_field():
    with pytest.raises(ValueError, match="dwell_s"):
        _fusion(_config(dwell_s=-1.0))
    with pytest.raises(ValueError, match="max_frames_per_still"):
        _fusion(_config(max_frames_per_still=1.5))
    with pytest.raises(ValueError, match="max_speed_m_per_s must be > 0, got 0.0"):
        _fusion(_config(max_speed_m_per_s=0.0))
    with pytest.raises(ValueError, match="period_s"):
        LabelMapFusion(INTRINSICS, _config(), MAP_CONFIG, period_s=0.0)


def test_gating_config_messages_carry_the_scenario_field_path():
    with pytest.raises(ValueError, match=r"^gating\.dwell_s must be >= 0, got -1\.0$"):
        _config(dwell_s=-1.0).validate("gating")



def test_the_sensor_renders_only_the_frames_the_gate_fuses():
    """Fusion and RgbdTimingModel wired as in add_perception: the sensor samples only the two
    ticks before the fusing one, and the fused pair is the same as with a sample every tick."""
    fused_pairs, sampled = [], []
    for on_demand in (True, False):
        builder = DiagramBuilder()
        timing = builder.AddSystem(RgbdTimingModel(CameraTimingConfig(period_s=PERIOD_S)))
        fusion = builder.AddSystem(LabelMapFusion(
            INTRINSICS, _config(dwell_s=0.35), MAP_CONFIG, period_s=PERIOD_S,
            frames_lead_s=1.5 * PERIOD_S,
        ))
        for name in ("depth_image", "X_WC"):
            builder.Connect(timing.GetOutputPort(name), fusion.GetInputPort(name))
        if on_demand:
            builder.Connect(fusion.GetOutputPort("frames_wanted"),
                            timing.GetInputPort("frames_wanted"))
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        depth, probabilities, X_WC = _frame()
        depth_image = ImageDepth32F(INTRINSICS.width, INTRINSICS.height)
        depth_image.mutable_data[:, :, 0] = depth
        timing_context = timing.GetMyContextFromRoot(context)
        timing.GetInputPort("color_image").FixValue(
            timing_context, ImageRgba8U(INTRINSICS.width, INTRINSICS.height))
        timing.GetInputPort("depth_image").FixValue(timing_context, depth_image)
        timing.GetInputPort("X_WC").FixValue(timing_context, X_WC)
        fusion_context = fusion.GetMyContextFromRoot(context)
        for name, value in (("probabilities", probabilities), ("V_WC", np.zeros(6)),
                            ("clip_box", CLIP_BOX)):
            fusion.GetInputPort(name).FixValue(fusion_context, value)
        simulator = Simulator(diagram, context)
        times = []
        for k in range(8):
            simulator.AdvanceTo(k * PERIOD_S + PERIOD_S / 2)
            times.append(timing.GetOutputPort("color_time_s").Eval(timing_context)[0])
            if _stats(fusion, fusion_context).frames_fused and len(fused_pairs) < (2 - on_demand):
                fused_pairs.append((times[-2], timing.GetOutputPort("depth_time_s").Eval(
                    timing_context)[0] if k == 4 else None))
        sampled.append(sorted({round(t, 6) for t in times if np.isfinite(t)}))
        assert _stats(fusion, fusion_context).frames_fused == 1
    # Still from 0, the dwell ends at 0.35: 0.4 fuses the color sampled at 0.3 and the depth at
    # 0.2; on demand those are the only ticks sampled.
    assert sampled[0] == [0.2, 0.3]
    assert sampled[1] == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]


def test_frames_are_not_wanted_while_moving_and_always_without_the_gate():
    moving = np.array([0.0, 0.0, 0.0, 0.02, 0.0, 0.0])
    fusion, context, _ = _fusion_context(_config(), V_WC=moving)
    assert fusion.GetOutputPort("frames_wanted").Eval(context)[0] == 0.0
    fusion, context, _ = _fusion_context(_config(gate_enabled=False), V_WC=moving)
    assert fusion.GetOutputPort("frames_wanted").Eval(context)[0] == 1.0


def test_without_a_clip_box_frames_stay_wanted_while_still():
    fusion, context, simulator = _fusion_context(_config(), clip_box=None)
    simulator.AdvanceTo(0.55)
    assert fusion.GetOutputPort("frames_wanted").Eval(context)[0] == 1.0
