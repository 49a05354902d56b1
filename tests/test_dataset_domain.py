"""Tests for the benchmark-like scene draws and the domain randomization of a rendered dataset."""

import cv2
import numpy as np
import pytest
from pydrake.math import RigidTransform

from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.perception.dataset import read_sample
from shelfpick.perception.dataset_sampling import (
    GenerationConfig,
    benchmark_like_config,
    jitter_color,
    sample_scene_world,
)
from shelfpick.scenarios.dataset_generation import generate_dataset


def _edge_energy(image):
    return float(np.abs(cv2.Laplacian(image[..., 0].astype(np.float32), cv2.CV_32F)).mean())


def _state(rng):
    return rng.bit_generator.state["state"]["state"]


def test_the_defaults_draw_nothing_new_so_earlier_seeds_render_as_before():
    config = GenerationConfig()
    rng = np.random.default_rng(5)
    before = _state(rng)
    world = sample_scene_world(rng, config)
    assert _state(rng) == before
    assert world.X_WShelf.IsExactlyIdentity()
    assert not world.native_color and not world.pick_lighting

    image = np.random.default_rng(0).integers(0, 256, size=(24, 32, 3), dtype=np.uint8)
    plain = jitter_color(image, np.random.default_rng(9))
    with_default = jitter_color(image, np.random.default_rng(9), config)
    np.testing.assert_array_equal(plain, with_default)


def test_benchmark_like_worlds_displace_the_shelf_within_bounds_at_the_configured_rates():
    config = benchmark_like_config(10, 1)
    rng = np.random.default_rng(3)
    worlds = [sample_scene_world(rng, config) for _ in range(400)]
    offsets = np.array([w.X_WShelf.translation() for w in worlds])
    yaws = np.degrees([w.X_WShelf.rotation().ToRollPitchYaw().yaw_angle() for w in worlds])
    assert np.all(np.abs(offsets[:, :2]) <= config.shelf_offset_m)
    assert np.all(offsets[:, 2] == 0.0)
    assert np.all(np.abs(yaws) <= config.shelf_yaw_deg + 1e-9)
    # Spread over the range, not stuck at the nominal pose.
    assert np.abs(offsets[:, :2]).max() > 0.8 * config.shelf_offset_m
    assert np.abs(yaws).max() > 0.8 * config.shelf_yaw_deg
    native = np.mean([w.native_color for w in worlds])
    lit = np.mean([w.pick_lighting for w in worlds])
    assert abs(native - config.native_color_probability) < 0.08
    assert abs(lit - config.pick_lighting_probability) < 0.08
    # Rows D to L equally likely, as `shelfpick scenes --bins bin_D ... bin_L` draws them.
    assert config.robot_row_probability == pytest.approx(6 / 9)
    assert config.items_per_bin == (1, 7)


def test_hue_saturation_and_blur_jitter_change_the_image_as_a_camera_would():
    red = np.zeros((16, 16, 3), dtype=np.uint8)
    red[..., 0] = 200
    hue_only = GenerationConfig(hue_jitter_deg=30.0)
    shifted = [jitter_color(red, np.random.default_rng(seed), hue_only) for seed in range(8)]
    # A turned hue moves red's energy into green or blue; brightness jitter alone never does.
    assert max(float(img[..., 1:].mean()) for img in shifted) > 10.0
    assert float(jitter_color(red, np.random.default_rng(0))[..., 1:].mean()) < 4.0

    board = np.kron((np.indices((8, 8)).sum(axis=0) % 2) * 255, np.ones((4, 4)))
    board = np.repeat(board[..., None], 3, axis=2).astype(np.uint8)
    blurred = jitter_color(board, np.random.default_rng(1), GenerationConfig(max_blur_sigma_px=2))
    sharp = jitter_color(board, np.random.default_rng(1))
    assert _edge_energy(blurred) < 0.8 * _edge_energy(sharp)


@pytest.mark.parametrize("field, value", [
    ("shelf_offset_m", -0.01), ("shelf_yaw_deg", float("nan")), ("hue_jitter_deg", -1.0),
    ("max_blur_sigma_px", float("inf")), ("native_color_probability", 1.5),
    ("pick_lighting_probability", -0.1), ("saturation_jitter", 2.0),
])
def test_bad_domain_settings_are_rejected_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        GenerationConfig(**{field: value}).validate()


def test_a_benchmark_like_scene_keeps_its_items_in_the_displaced_shelfs_bins(tmp_path):
    config = benchmark_like_config(2, 21, views_per_scene=2, width=160, height=120,
                                   settle_time_s=0.3, native_color_probability=1.0,
                                   pick_lighting_probability=1.0)
    summary = generate_dataset(tmp_path, config, progress=False)
    assert summary["num_images"] == 2 and summary["items_outside_bins"] == 0
    for index in range(2):
        sample = read_sample(tmp_path, index)
        X_WShelf = np.asarray(sample.meta["X_WShelf"])
        assert not np.allclose(X_WShelf, np.eye(4))
        assert sample.meta["native_color"] and sample.meta["pick_lighting"]
        ids = set(np.unique(sample.label).tolist()) - {0}
        assert ids and ids <= set(sample.meta["item_labels"])
    # The camera looked into the displaced shelf's bin: its center projects into the image.
    sample = read_sample(tmp_path, 0)
    box = bin_inner_box_W(sample.meta["bin"], RigidTransform(np.asarray(sample.meta["X_WShelf"])))
    X_WC = np.asarray(sample.meta["X_WC"])
    p_C = X_WC[:3, :3].T @ (box.X_ShelfBin.translation() - X_WC[:3, 3])
    assert p_C[2] > 0
