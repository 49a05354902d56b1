import dataclasses
import json
import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform, RotationMatrix

from shelfpick.models.catalog import item_by_label
from shelfpick.perception.label_map import NO_LABEL, LabelMapConfig, LabelOccupancyMap, logit
from shelfpick.perception.voxel_grid import VoxelGrid, segment_oriented_box_W

LO = float(np.float32(logit(0.12)))
HI = float(np.float32(logit(0.97)))
MISS = float(np.float32(logit(0.4)))


def translation(p):
    X = np.eye(4)
    X[:3, 3] = p
    return X


def small_map(target_label=None, **config):
    """A 4 x 2 x 2 grid of 1 cm voxels spanning [0, 0.04) x [0, 0.02) x [0, 0.02) in world."""
    return LabelOccupancyMap(
        translation([0.02, 0.01, 0.01]),
        [0.04, 0.02, 0.02],
        LabelMapConfig(voxel_size_m=0.01, **config),
        target_label,
    )


def delta_rows(label_map, voxels, probabilities):
    return np.tile(
        np.asarray(logit(probabilities), dtype=np.float32), (len(voxels), 1)
    ).reshape(len(voxels), label_map.num_channels)


@pytest.mark.parametrize("voxel_size_m", [0.0, -0.005, 0.0005, 0.02, math.nan])
def test_voxel_size_out_of_range_is_named(voxel_size_m):
    with pytest.raises(ValueError, match="voxel_size_m"):
        LabelOccupancyMap(np.eye(4), [0.1, 0.1, 0.1], LabelMapConfig(voxel_size_m=voxel_size_m))


@pytest.mark.parametrize(
    "field, value",
    [
        ("p_min", 0.6),
        ("p_max", 1.0),
        ("p_max", 0.5),
        ("p_miss", 0.5),
        ("num_labels", 0),
        ("carve_margin_voxels", -1.0),
        ("min_depth_m", -0.1),
        ("max_depth_m", 0.0),
    ],
)
def test_bad_config_fields_are_named(field, value):
    with pytest.raises(ValueError, match=rf"^LabelMapConfig\.{field} must .*, got {value!r}"):
        LabelMapConfig(**{field: value}).validate()
    with pytest.raises(ValueError, match=rf"^Scenario\.map\.{field} must"):
        LabelMapConfig(**{field: value}).validate(prefix="Scenario.map")


def test_target_label_is_required_by_a_target_only_map_and_ignored_otherwise():
    config = LabelMapConfig(voxel_size_m=0.01, target_only=True)
    with pytest.raises(ValueError, match="target_label is required"):
        LabelOccupancyMap(np.eye(4), [0.04, 0.02, 0.02], config)
    with pytest.raises(ValueError, match="target_label must be an integer in \\[0, 40\\), got 40"):
        LabelOccupancyMap(np.eye(4), [0.04, 0.02, 0.02], config, target_label=40)
    full = small_map(target_label=5)
    assert not full.is_target_only and full.target_label is None
    assert full.labels == tuple(range(40)) and full.num_channels == 40


def test_bad_clip_box_is_named():
    with pytest.raises(ValueError, match="size_m"):
        LabelOccupancyMap(np.eye(4), [0.1, 0.0, 0.1])
    X = np.eye(4)
    X[1, 1] = math.inf
    with pytest.raises(ValueError, match="X_WBox must be finite"):
        LabelOccupancyMap(X, [0.1, 0.1, 0.1])


def test_a_map_too_large_is_refused_by_name():
    with pytest.raises(ValueError, match="GiB limit: use target_only"):
        LabelOccupancyMap(np.eye(4), [0.45, 0.30, 0.30], LabelMapConfig(voxel_size_m=0.001))


def test_config_loads_from_yaml():
    data = "voxel_size_m: 0.001\ntarget_only: true\ncarve_free_space: false\n"
    config = yaml_load_typed(schema=LabelMapConfig, data=data)
    assert config == LabelMapConfig(voxel_size_m=0.001, target_only=True, carve_free_space=False)
    assert config.num_channels == 1
    label_map = LabelOccupancyMap(np.eye(4), [0.01, 0.01, 0.01], config, target_label=5)
    assert label_map.channel_labels == (5,)
    with pytest.raises(RuntimeError, match="track_shadows"):
        yaml_load_typed(schema=LabelMapConfig, data="track_shadows: true\n")


def test_grid_shape_and_memory_of_the_bin():
    grid = VoxelGrid(np.eye(4), [0.30, 0.30, 0.45], 0.005)
    assert grid.shape == (60, 60, 90)
    assert VoxelGrid(np.eye(4), [0.301, 0.30, 0.45], 0.005).shape == (61, 60, 90)
    label_map = LabelOccupancyMap(np.eye(4), [0.30, 0.30, 0.45])
    assert label_map.grid.num_voxels == 324000 and label_map.num_channels == 40
    # 40 float32 log-odds, a float32 shift, 2 uint16 counters and the bool observed mask.
    assert label_map.nbytes == 324000 * (40 * 4 + 4 + 2 * 2 + 1)


def test_points_to_voxels_in_a_rotated_box():
    # Box x along world y: world (x, y) -> box (y - 0, -(x - 1)).
    X_WBox = RigidTransform(RotationMatrix.MakeZRotation(math.pi / 2), [1.0, 0.0, 0.0])
    grid = VoxelGrid(X_WBox, [0.04, 0.02, 0.02], 0.01)
    points_W = [[1.0 - 0.005, 0.015, 0.005], [1.0, 0.5, 0.0], [1.0 + 0.005, -0.015, -0.005]]
    flat, inside = grid.points_to_voxels(points_W)
    np.testing.assert_array_equal(inside, [True, False, True])
    # Box coordinates (0.015, 0.005, 0.005) -> voxel (3, 1, 1); (-0.015, -0.005, -0.005) -> 0.
    np.testing.assert_array_equal(flat, [np.ravel_multi_index((3, 1, 1), (4, 2, 2)), 0])
    np.testing.assert_allclose(
        grid.centers_W(flat), [[0.995, 0.015, 0.005], [1.005, -0.015, -0.005]], rtol=1e-6
    )


def test_hit_then_misses_then_hit_follow_the_sequential_rule():
    label_map = small_map(num_labels=3)
    voxel = np.array([5])
    label_map.add_hit_log_odds(voxel, delta_rows(label_map, voxel, [0.9, 0.2, 0.5]))
    expected = [logit(0.9), logit(0.2), 0.0]
    np.testing.assert_allclose(label_map.log_odds[5], expected, rtol=1e-6)
    for _ in range(3):
        label_map.add_miss(voxel)
        expected = [max(value + logit(0.4), LO) for value in expected]
    np.testing.assert_allclose(label_map.log_odds[5], expected, rtol=1e-5)
    for _ in range(20):
        label_map.add_miss(voxel)
    np.testing.assert_allclose(label_map.log_odds[5], [LO, LO, LO])
    # The hit starts from the clamp, not from below it.
    label_map.add_hit_log_odds(voxel, delta_rows(label_map, voxel, [0.9, 0.9, 0.9]))
    np.testing.assert_allclose(label_map.log_odds[5], LO + logit(0.9), rtol=1e-6)
    # Untouched voxels keep the prior.
    assert np.all(label_map.log_odds[np.arange(16) != 5] == 0.0)


def test_observed_tells_a_voxel_seen_at_even_odds_from_one_never_seen():
    label_map = small_map(num_labels=2, count_hits=False)
    # p = 0.5 leaves the log-odds at the prior, 0, as in a voxel never observed.
    label_map.add_hit_log_odds(np.array([2]), delta_rows(label_map, [2], [0.5, 0.5]))
    label_map.add_miss(np.array([7]))
    mask = np.zeros(16, dtype=bool)
    mask[[9, 11]] = True
    label_map.add_miss(mask)
    assert np.all(label_map.log_odds[2] == 0.0) and np.all(label_map.log_odds[0] == 0.0)
    np.testing.assert_array_equal(np.flatnonzero(label_map.observed), [2, 7, 9, 11])
    assert label_map.statistics()["voxels_observed"] == 4
    copy = label_map.copy()
    label_map.reset()
    assert not label_map.observed.any() and copy.observed.sum() == 4


def test_hit_buffers_are_reused_and_grow_on_demand():
    label_map = small_map(num_labels=3)
    voxels, counts, sums = label_map.hit_buffers(10)
    assert (voxels.dtype, counts.dtype, sums.dtype) == (np.int64, np.int32, np.float32)
    assert voxels.shape == counts.shape == (10,) and sums.shape == (10, 3)
    assert label_map.hit_buffers(4)[2] is sums
    assert label_map.hit_buffers(25)[2].shape == (25, 3)
    # Not copied: a copy gets its own.
    assert label_map.copy().hit_buffers(4)[2] is not label_map.hit_buffers(4)[2]


def test_slot_stamps_advance_and_start_over_before_they_overflow():
    label_map = small_map(num_labels=3)
    scratch, base = label_map.voxel_slots(10)
    assert base == 0 and scratch.dtype == np.int32 and not scratch.any()
    scratch[:4] = np.arange(1, 5)
    label_map.retire_slots(4)
    again, base = label_map.voxel_slots(10)
    assert again is scratch and base == 4
    # A frame that could stamp past int32 gets a fresh scratch and base 0.
    label_map.retire_slots(np.iinfo(np.int32).max - 20)
    fresh, base = label_map.voxel_slots(30)
    assert base == 0 and fresh is not scratch and not fresh.any()
    # Not copied.
    assert label_map.copy().voxel_slots(1)[0] is not fresh


def test_label_is_argmax_above_zero_else_no_label():
    label_map = small_map(num_labels=3)
    label_map.add_hit_log_odds(np.array([0, 1, 2]), np.array(
        [[0.5, 1.0, -0.2], [-0.5, -0.1, -0.3], [0.0, 2.0, 2.5]], dtype=np.float32
    ))
    labels = label_map.label_flat()
    np.testing.assert_array_equal(labels[:4], [1, NO_LABEL, 2, NO_LABEL])
    assert label_map.label_grid().shape == (4, 2, 2)
    assert label_map.label_grid()[0, 0, 0] == 1
    np.testing.assert_array_equal(label_map.occupied_flat_indices(2), [2])
    # A miss that takes the best label below zero empties the voxel.
    for _ in range(3):
        label_map.add_miss(np.array([0]))
    assert label_map.label_flat()[0] == NO_LABEL
    assert label_map.probability_grid(1)[0, 0, 1] == pytest.approx(1 / (1 + math.exp(0.1)))


def test_target_only_map_keeps_one_channel():
    label_map = small_map(target_only=True, target_label=5)
    assert label_map.labels == (5,) and label_map.is_target_only and label_map.target_label == 5
    assert label_map.log_odds.shape == (16, 1)
    label_map.add_hit_log_odds(np.array([3]), np.array([[1.0]], dtype=np.float32))
    np.testing.assert_array_equal(label_map.occupied_flat_indices(5), [3])
    assert label_map.label_flat()[3] == 5
    with pytest.raises(ValueError, match="label 4 is not kept"):
        label_map.occupied_mask(4)


def test_segment_queries_by_hand():
    label_map = small_map(num_labels=3)
    # Voxels (0..3, 0, 0) get label 1: centers x = 0.005..0.035, y = z = 0.005.
    voxels = np.array([np.ravel_multi_index((i, 0, 0), (4, 2, 2)) for i in range(4)])
    label_map.add_hit_log_odds(voxels, delta_rows(label_map, voxels, [0.1, 0.9, 0.1]))
    points = label_map.occupied_points_W(1)
    np.testing.assert_allclose(points[:, 0], [0.005, 0.015, 0.025, 0.035])
    np.testing.assert_allclose(label_map.centroid_W(1), [0.02, 0.005, 0.005])
    assert label_map.volume_m3(1) == pytest.approx(4e-6)
    lower, upper = label_map.axis_aligned_bounding_box_W(1)
    np.testing.assert_allclose(lower, [0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(upper, [0.04, 0.01, 0.01])
    X_WObb, size_m = label_map.oriented_bounding_box_W(1)
    np.testing.assert_allclose(np.abs(X_WObb[:3, 0]), [1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(X_WObb[:3, 3], [0.02, 0.005, 0.005])
    np.testing.assert_allclose(size_m, [0.04, 0.01, 0.01])
    assert label_map.centroid_W(2) is None
    assert label_map.oriented_bounding_box_W(2) is None


def test_oriented_box_follows_a_diagonal_segment():
    points = np.array([[t, t, 0.0] for t in np.linspace(0.0, 0.1, 11)])
    X_WObb, size_m = segment_oriented_box_W(points, 0.01)
    np.testing.assert_allclose(np.abs(X_WObb[:3, 0]), [math.sqrt(0.5), math.sqrt(0.5), 0.0])
    assert size_m[0] == pytest.approx(0.1 * math.sqrt(2) + 0.01)
    assert np.linalg.det(X_WObb[:3, :3]) == pytest.approx(1.0)


def test_queries_at_world_points():
    label_map = small_map(num_labels=3)
    label_map.add_hit_log_odds(np.array([0]), np.array([[0.0, 2.0, 0.0]], dtype=np.float32))
    probabilities = label_map.probabilities_at_W([[0.001, 0.001, 0.001], [1.0, 1.0, 1.0]])
    assert probabilities[0, 1] == pytest.approx(1 / (1 + math.exp(-2.0)))
    assert np.all(np.isnan(probabilities[1]))
    np.testing.assert_array_equal(
        label_map.labels_at_W([[0.001, 0.001, 0.001], [0.031, 0.001, 0.001], [1, 1, 1]]),
        [1, NO_LABEL, NO_LABEL],
    )


def test_meshcat_export_shapes_and_palette():
    label_map = small_map()
    label_map.add_hit_log_odds(np.array([0, 7]), np.zeros((2, 40), dtype=np.float32))
    rows = np.zeros((2, 40), dtype=np.float32)
    rows[0, 3] = 1.0
    rows[1, 0] = 2.0
    label_map.add_hit_log_odds(np.array([0, 7]), rows)
    positions, colors = label_map.meshcat_points()
    assert positions.shape == (3, 2) and positions.dtype == np.float32
    assert colors.shape == (3, 2) and colors.dtype == np.uint8
    expected_color = np.round(np.array(item_by_label(3).colors[0]) * 255).astype(np.uint8)
    np.testing.assert_array_equal(colors[:, 0], expected_color)
    np.testing.assert_array_equal(colors[:, 1], [128, 128, 128])
    positions, colors = label_map.meshcat_points(label=3, color_by="probability")
    assert positions.shape == (3, 1)
    # p = sigmoid(1) = 0.731 -> t = 0.46 of the blue-to-red ramp.
    assert colors[0, 0] == round(0.4621 * 255)
    with pytest.raises(ValueError, match="color_by"):
        label_map.meshcat_points(color_by="rainbow")
    cloud = label_map.to_point_cloud()
    assert cloud.size() == 2
    np.testing.assert_array_equal(cloud.rgbs()[:, 0], expected_color)


def test_save_load_round_trips_exactly(tmp_path):
    X_WBox = RigidTransform(RotationMatrix.MakeYRotation(0.3), [0.1, -0.2, 0.3])
    label_map = LabelOccupancyMap(
        X_WBox, [0.04, 0.03, 0.02], LabelMapConfig(voxel_size_m=0.01, p_miss=0.35)
    )
    rng = np.random.default_rng(0)
    voxels = np.array([1, 4, 9])
    label_map.add_hit_log_odds(voxels, rng.normal(size=(3, 40)).astype(np.float32))
    label_map.add_miss(np.array([4, 5]))
    label_map.hit_count[voxels] = 1
    label_map.frames_integrated = 6
    path = tmp_path / "map.npz"
    label_map.save(path)
    loaded = LabelOccupancyMap.load(path)
    assert loaded.config == label_map.config
    assert loaded.grid == label_map.grid
    assert loaded.frames_integrated == 6
    np.testing.assert_array_equal(loaded.log_odds, label_map.log_odds)
    for name in ("hit_count", "miss_count", "observed"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(label_map, name))
        assert getattr(loaded, name).dtype == getattr(label_map, name).dtype
    # The internal representation round-trips too: further updates agree bit for bit.
    for each in (label_map, loaded):
        each.add_hit_log_odds(np.array([4]), np.full((1, 40), 0.25, dtype=np.float32))
    np.testing.assert_array_equal(loaded.log_odds, label_map.log_odds)


def test_save_load_keeps_the_target_label(tmp_path):
    label_map = small_map(target_only=True, target_label=7)
    label_map.add_hit_log_odds(np.array([3]), np.array([[1.5]], dtype=np.float32))
    label_map.save(tmp_path / "target.npz")
    loaded = LabelOccupancyMap.load(tmp_path / "target.npz")
    assert loaded.is_target_only and loaded.target_label == 7 and loaded.labels == (7,)
    np.testing.assert_array_equal(loaded.log_odds, label_map.log_odds)
    full = small_map(num_labels=3)
    full.save(tmp_path / "full.npz")
    assert LabelOccupancyMap.load(tmp_path / "full.npz").target_label is None


def test_load_reads_the_format_before(tmp_path):
    # Format 1 kept the target label in the config, and shadow settings and arrays.
    label_map = small_map(target_only=True, target_label=7)
    label_map.add_hit_log_odds(np.array([3]), np.array([[1.5]], dtype=np.float32))
    config = dataclasses.asdict(label_map.config)
    del config["target_only"]
    config.update(target_label=7, track_shadows=True, shadow_thickness_m=0.1)
    path = tmp_path / "format1.npz"
    np.savez_compressed(
        path, format_version=np.array(1), config_json=np.array(json.dumps(config)),
        X_WBox=label_map.grid.X_WBox, size_m=label_map.grid.size_m,
        frames_integrated=np.array(2), base_log_odds=label_map.log_odds,
        miss_shift=np.zeros(16, np.float32), hit_count=label_map.hit_count,
        miss_count=label_map.miss_count, blocked_count=label_map.miss_count,
        shadow_count=np.zeros((16, 1), np.uint16),
    )
    loaded = LabelOccupancyMap.load(path)
    assert loaded.config == label_map.config and loaded.target_label == 7
    assert loaded.frames_integrated == 2
    np.testing.assert_array_equal(loaded.log_odds, label_map.log_odds)


def test_load_derives_the_observed_mask_of_a_format_2_file(tmp_path):
    label_map = small_map(num_labels=2, count_hits=False)
    label_map.add_hit_log_odds(np.array([1, 3]), delta_rows(label_map, [1, 3], [0.9, 0.3]))
    label_map.add_miss(np.array([3, 6]))
    label_map.miss_count[10] = 1
    label_map.hit_count[12] = 2
    label_map.save(tmp_path / "new.npz")
    # The same map as format 2 wrote it: no observed mask.
    with np.load(tmp_path / "new.npz") as data:
        arrays = {name: data[name] for name in data.files if name != "observed"}
    arrays["format_version"] = np.array(2)
    np.savez_compressed(tmp_path / "format2.npz", **arrays)
    loaded = LabelOccupancyMap.load(tmp_path / "format2.npz")
    np.testing.assert_array_equal(loaded.log_odds, label_map.log_odds)
    # What the values show: log-odds or a shift, or a count.
    np.testing.assert_array_equal(np.flatnonzero(loaded.observed), [1, 3, 6, 10, 12])
    assert loaded.observed.dtype == bool


def test_load_rejects_other_files(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, something=np.zeros(3))
    with pytest.raises(ValueError, match="not a label map"):
        LabelOccupancyMap.load(path)


def test_copy_and_reset():
    label_map = small_map(num_labels=2)
    label_map.add_hit_log_odds(np.array([0]), np.array([[1.0, -1.0]], dtype=np.float32))
    copy = label_map.copy()
    label_map.reset()
    assert np.all(label_map.log_odds == 0.0)
    assert copy.log_odds[0, 0] == pytest.approx(1.0)
    assert copy.statistics()["occupied_per_label"] == {0: 1}
