"""Tests of the sensor fault models (perception.sensor_noise) and the SensorFaults system."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from shelfpick.models.catalog import item_by_name
from shelfpick.perception.sensor_noise import (
    KINECT_DEPTH_NOISE_K_PER_M,
    STREAM_DEPTH_NOISE,
    SensorFaultsConfig,
    add_depth_noise,
    drop_depth_on_labels,
    frame_index,
    frame_is_dropped,
    frame_rng,
    offset_camera_pose,
)
from shelfpick.systems.sensor_faults import SensorFaults, frames_counts, missing_depth_labels

PERIOD_S = 1.0 / 30.0
PENCIL_CUP = item_by_name("rolodex_jumbo_pencil_cup").label


# ---- the math ------------------------------------------------------------------------------------


def test_depth_noise_sigma_grows_with_the_square_of_depth():
    depth = np.full((200, 100), 2.0, np.float32)
    depth[:100] = 0.5
    noisy = add_depth_noise(depth, 0.01, frame_rng(1, 0, STREAM_DEPTH_NOISE))
    # sigma = 0.01 * z^2: 40 mm at 2 m, 2.5 mm at 0.5 m (10000 samples each: std within 3 %).
    assert np.std(noisy[100:] - 2.0) == pytest.approx(0.04, rel=0.03)
    assert np.std(noisy[:100] - 0.5) == pytest.approx(0.0025, rel=0.03)
    assert abs(np.mean(noisy[100:]) - 2.0) < 4 * 0.04 / 100


def test_depth_noise_leaves_no_return_pixels_alone_and_k_zero_is_identity():
    depth = np.array([[np.nan, np.inf, 0.0, -1.0, 1.0]], np.float32)
    noisy = add_depth_noise(depth, KINECT_DEPTH_NOISE_K_PER_M, frame_rng(0, 3, 1))
    assert np.isnan(noisy[0, 0]) and np.isinf(noisy[0, 1])
    assert noisy[0, 2] == 0.0 and noisy[0, 3] == -1.0
    assert noisy[0, 4] != 1.0 and abs(noisy[0, 4] - 1.0) < 6 * KINECT_DEPTH_NOISE_K_PER_M
    np.testing.assert_array_equal(add_depth_noise(depth, 0.0, frame_rng(0, 3, 1)), depth)
    with pytest.raises(ValueError, match="k_per_m"):
        add_depth_noise(depth, -0.1, frame_rng(0, 0, 1))


def test_kinect_coefficient_is_1_6_mm_at_one_meter():
    assert KINECT_DEPTH_NOISE_K_PER_M * 1.0**2 == pytest.approx(0.0016)
    assert KINECT_DEPTH_NOISE_K_PER_M * 5.0**2 == pytest.approx(0.04)  # 4 cm at the 5 m range


def test_missing_depth_only_on_the_given_labels():
    depth = np.ones((40, 50), np.float32)
    labels = np.zeros((40, 50), np.int16)
    labels[10:20, 10:30] = PENCIL_CUP  # 200 pixels
    labels[30:, :] = 5
    all_missing = drop_depth_on_labels(depth, labels, [PENCIL_CUP], 1.0, frame_rng(0, 0, 2))
    assert np.isnan(all_missing[10:20, 10:30]).all()
    assert np.isnan(all_missing).sum() == 200
    half = drop_depth_on_labels(depth, labels[:, :, None], [PENCIL_CUP], 0.5, frame_rng(0, 0, 2))
    assert 60 < np.isnan(half).sum() < 140  # binomial(200, 0.5): mean 100, sd 7
    with pytest.raises(ValueError, match=r"label image shape \(4, 4\)"):
        drop_depth_on_labels(depth, labels[:4, :4], [PENCIL_CUP], 1.0, frame_rng(0, 0, 2))
    with pytest.raises(ValueError, match="fraction"):
        drop_depth_on_labels(depth, labels, [PENCIL_CUP], 1.5, frame_rng(0, 0, 2))


def test_catalog_items_without_usable_depth():
    names = {9: "dasani_water_bottle", 28: "platinum_pets_dog_bowl", 30: "rolodex_jumbo_pencil_cup"}
    assert set(missing_depth_labels()) == set(names)
    assert set(missing_depth_labels(include_dark=True)) == {*names, 20, 38}


def test_calibration_offset_is_expressed_in_the_camera_frame():
    X_WC = RigidTransform(RollPitchYaw(0, 0, np.pi / 2), [1.0, 2.0, 3.0])
    X_reported = offset_camera_pose(X_WC, [0.01, 0.0, 0.0], [0.0, 0.0, 0.0])
    # The camera's x axis points along world +y.
    np.testing.assert_allclose(X_reported.translation(), [1.0, 2.01, 3.0], atol=1e-12)
    X_turned = offset_camera_pose(RigidTransform(), [0, 0, 0], [0.0, 0.0, 1.0])
    angle = RollPitchYaw(X_turned.rotation()).yaw_angle()
    assert np.rad2deg(angle) == pytest.approx(1.0)


def test_frame_index_is_exact_at_ticks():
    assert [frame_index(k * PERIOD_S, PERIOD_S) for k in range(0, 3001, 500)] == list(
        range(0, 3001, 500)
    )
    assert frame_index(0.5 * PERIOD_S, PERIOD_S) == 0


def test_dropped_frames_are_seeded_and_at_the_given_rate():
    drops = [frame_is_dropped(7, k, 0.3) for k in range(3000)]
    assert drops == [frame_is_dropped(7, k, 0.3) for k in range(3000)]
    assert drops != [frame_is_dropped(8, k, 0.3) for k in range(3000)]
    assert np.mean(drops) == pytest.approx(0.3, abs=0.03)  # sd 0.008
    assert not any(frame_is_dropped(7, k, 0.0) for k in range(100))


@pytest.mark.parametrize(
    "field, value",
    [
        ("dropped_frame_probability", 1.0),
        ("extra_rgb_depth_lag_frames", -1),
        ("depth_noise_k_per_m", -0.001),
        ("missing_depth_fraction", 2.0),
        ("missing_depth_on_dark_items", True),  # contradicts the default fraction 0
        ("calibration_translation_m", [0.0, 0.0]),
        ("calibration_rpy_deg", [90.0, 0.0, 0.0]),
    ],
)
def test_bad_fault_settings_name_the_field(field, value):
    config = SensorFaultsConfig(**{field: value})
    with pytest.raises(ValueError, match=f"faults.{field}"):
        config.validate("faults")


def test_default_config_is_all_off():
    config = SensorFaultsConfig()
    config.validate()
    assert not config.any_active() and not config.frame_faults_active()
    assert SensorFaultsConfig(extra_rgb_depth_lag_frames=2).any_active()
    assert not SensorFaultsConfig(extra_rgb_depth_lag_frames=2).frame_faults_active()


# ---- the system ----------------------------------------------------------------------------------


def depth_image(value: float, width=8, height=6) -> ImageDepth32F:
    image = ImageDepth32F(width, height)
    image.mutable_data[:] = value
    return image


def label_image(width=8, height=6) -> ImageLabel16I:
    image = ImageLabel16I(width, height)
    image.mutable_data[:] = 0
    image.mutable_data[2:4, 3:6, 0] = PENCIL_CUP  # 6 pixels
    return image


class Harness:
    def __init__(self, config, seed=0, with_label_image=True):
        self.system = SensorFaults(config, PERIOD_S, seed, with_label_image)
        self.simulator = Simulator(self.system)
        self.context = self.simulator.get_mutable_context()
        self.system.GetInputPort("color_image").FixValue(self.context, ImageRgba8U(8, 6))
        self.set_depth(1.0)
        self.system.GetInputPort("X_WC").FixValue(self.context, RigidTransform([0, 0, 1.0]))
        if with_label_image:
            self.system.GetInputPort("label_image").FixValue(self.context, label_image())

    def set_depth(self, value):
        self.system.GetInputPort("depth_image").FixValue(self.context, depth_image(value))

    def depth(self) -> np.ndarray:
        return np.array(
            self.system.GetOutputPort("depth_image").Eval(self.context).data[:, :, 0], copy=True
        )


def test_no_fault_passes_the_frame_through_once_initialized():
    harness = Harness(SensorFaultsConfig())
    harness.simulator.Initialize()
    np.testing.assert_array_equal(harness.depth(), np.ones((6, 8), np.float32))
    X_WC = harness.system.GetOutputPort("X_WC").Eval(harness.context)
    np.testing.assert_array_equal(X_WC.translation(), [0, 0, 1.0])
    labels = harness.system.GetOutputPort("label_image").Eval(harness.context).data
    assert (labels[:, :, 0] == PENCIL_CUP).sum() == 6


def test_a_dropped_frame_holds_the_last_delivered_frame():
    seed, probability = 3, 0.5
    harness = Harness(SensorFaultsConfig(dropped_frame_probability=probability), seed)
    harness.set_depth(0.0)
    harness.simulator.Initialize()  # frame 0 is always delivered (value 0)
    last_delivered = 0
    for k in range(1, 31):
        harness.set_depth(float(k))
        harness.simulator.AdvanceTo((k + 0.5) * PERIOD_S)
        if not frame_is_dropped(seed, k, probability):
            last_delivered = k
        assert harness.depth()[0, 0] == last_delivered, k
    counts = frames_counts(harness.system, harness.context)
    expected_drops = sum(frame_is_dropped(seed, k, probability) for k in range(1, 31))
    assert counts == {"frames_delivered": 31 - expected_drops, "frames_dropped": expected_drops}
    assert 5 < expected_drops < 25


def test_depth_noise_and_missing_depth_are_deterministic_per_seed():
    config = SensorFaultsConfig(depth_noise_k_per_m=0.01, missing_depth_fraction=1.0)
    first, second, other = Harness(config, 5), Harness(config, 5), Harness(config, 6)
    for harness in (first, second, other):
        harness.simulator.Initialize()
        harness.simulator.AdvanceTo(2.5 * PERIOD_S)
    depth = first.depth()
    np.testing.assert_array_equal(depth, second.depth())  # bit for bit, NaNs in place
    assert not np.array_equal(depth, other.depth(), equal_nan=True)
    assert np.isnan(depth).sum() == 6 and np.isnan(depth[2:4, 3:6]).all()
    valid = depth[~np.isnan(depth)]
    assert np.all(valid != 1.0) and np.all(np.abs(valid - 1.0) < 0.06)


def test_calibration_offset_moves_the_reported_pose_only():
    config = SensorFaultsConfig(calibration_translation_m=[0.0, 0.0, 0.02])
    harness = Harness(config, with_label_image=False)
    harness.simulator.Initialize()
    X_WC = harness.system.GetOutputPort("X_WC").Eval(harness.context)
    np.testing.assert_allclose(X_WC.translation(), [0, 0, 1.02], atol=1e-12)
    np.testing.assert_array_equal(harness.depth(), np.ones((6, 8), np.float32))


def test_missing_depth_needs_the_label_image_and_period_must_be_positive():
    with pytest.raises(ValueError, match="with_label_image"):
        SensorFaults(SensorFaultsConfig(missing_depth_fraction=0.5), PERIOD_S, 0, False)
    with pytest.raises(ValueError, match="period_s"):
        SensorFaults(SensorFaultsConfig(), 0.0)
    with pytest.raises(ValueError, match="dropped_frame_probability"):
        SensorFaults(SensorFaultsConfig(dropped_frame_probability=-0.1), PERIOD_S)
