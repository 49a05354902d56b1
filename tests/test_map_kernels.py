"""The compiled map kernels against hand-computed cases and the numpy code they replaced."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse

from shelfpick.perception import _map_kernels
from shelfpick.perception.camera_model import CameraIntrinsics, invert_pose, look_at
from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap, logit
from shelfpick.perception.map_integrator import (
    _carve_free_space,
    _voxelization_arguments,
    integrate_frame,
)

INTRINSICS = CameraIntrinsics(width=40, height=30, fx=200.0, fy=200.0, cx=19.5, cy=14.5)


def rotated_box_map(target_label=None, **config):
    """A 0.2 x 0.15 x 0.1 m box 1 m in front of a camera at the origin, turned about z."""
    X_WBox = np.eye(4)
    angle = 0.3
    X_WBox[:3, :3] = [
        [np.cos(angle), -np.sin(angle), 0.0],
        [np.sin(angle), np.cos(angle), 0.0],
        [0.0, 0.0, 1.0],
    ]
    X_WBox[:3, 3] = [1.0, 0.02, -0.01]
    return LabelOccupancyMap(
        X_WBox, [0.2, 0.15, 0.1], LabelMapConfig(voxel_size_m=0.005, num_labels=4, **config),
        target_label,
    )


def random_frame(seed):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.85, 1.15, size=(30, 40)).astype(np.float32)
    depth[rng.random((30, 40)) < 0.05] = np.nan
    depth[rng.random((30, 40)) < 0.03] = np.inf
    depth[rng.random((30, 40)) < 0.03] = 0.0
    logits = 2.0 * rng.normal(size=(30, 40, 4))
    probabilities = np.exp(logits) / np.exp(logits).sum(axis=2, keepdims=True)
    X_WC = look_at(rng.uniform(-0.01, 0.01, 3), [1.0, 0.0, 0.0])
    return depth, probabilities.astype(np.float32), X_WC


def numpy_pixels_to_voxels(label_map, depth, X_BoxC):
    """The numpy pixel-to-voxel pass that the kernel replaced, kept as its reference."""
    grid = label_map.grid
    valid = np.isfinite(depth) & (depth > 0) & (depth <= label_map.config.max_depth_m)
    depth_image = np.where(valid, depth, np.float32(np.nan))
    A = X_BoxC[:3, :3] / grid.voxel_size_m
    b = (X_BoxC[:3, 3] + 0.5 * grid.size_m) / grid.voxel_size_m
    ray_x = (np.arange(INTRINSICS.width) - INTRINSICS.cx) / INTRINSICS.fx
    ray_y = (np.arange(INTRINSICS.height) - INTRINSICS.cy) / INTRINSICS.fy
    limits = grid.size_m / grid.voxel_size_m
    scaled = np.empty((3, *depth.shape), dtype=np.float32)
    inside = np.ones(depth.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        for axis in range(3):
            scaled[axis] = (A[axis, 1] * ray_y + A[axis, 2]).astype(np.float32)[:, np.newaxis] + (
                A[axis, 0] * ray_x
            ).astype(np.float32)[np.newaxis, :]
            scaled[axis] *= depth_image
            scaled[axis] += np.float32(b[axis])
            inside &= (scaled[axis] >= 0) & (scaled[axis] < np.float32(limits[axis]))
    pixel_indices = np.flatnonzero(inside)
    keys = np.zeros(pixel_indices.size, dtype=np.int64)
    for axis, n in enumerate(grid.shape):
        keys = keys * n + scaled[axis].reshape(-1)[pixel_indices].astype(np.int64)
    return pixel_indices, keys


def frame_sums(label_map, depth, probabilities, X_WC, label=-1, scratch=None, slot_base=0):
    """The one-pass kernel's outputs for a frame: (num_points, voxels, counts, sums, scratch)."""
    arguments = _voxelization_arguments(
        label_map, INTRINSICS, invert_pose(label_map.grid.X_WBox) @ X_WC
    )
    capacity = depth.size
    voxels = np.full(capacity, -7, dtype=np.int64)
    counts = np.full(capacity, -7, dtype=np.int32)
    sums = np.full((capacity, 1 if label >= 0 else probabilities.shape[2]), -7.0, np.float32)
    if scratch is None:
        scratch = np.zeros(label_map.grid.num_voxels, dtype=np.int32)
    num_points, num_slots = _map_kernels.sum_probabilities_by_voxel(
        depth, *arguments, probabilities, label, scratch, slot_base, voxels, counts, sums
    )
    return num_points, voxels[:num_slots], counts[:num_slots], sums[:num_slots], scratch


def reference_frame_sums(label_map, depth, probabilities, X_WC):
    """The same outputs from the numpy voxelization and plain numpy sums in pixel order."""
    pixels, keys = numpy_pixels_to_voxels(
        label_map, depth, invert_pose(label_map.grid.X_WBox) @ X_WC
    )
    voxels, first = np.unique(keys, return_index=True)
    order = np.argsort(first, kind="stable")
    voxels = voxels[order]
    rows = probabilities.reshape(-1, probabilities.shape[2])[pixels]
    sums = np.zeros((voxels.size, rows.shape[1]), dtype=np.float32)
    counts = np.zeros(voxels.size, dtype=np.int32)
    slot_of = {int(voxel): slot for slot, voxel in enumerate(voxels)}
    for key, row in zip(keys, rows, strict=True):
        slot = slot_of[int(key)]
        sums[slot] += row  # float32, in pixel order
        counts[slot] += 1
    return keys.size, voxels, counts, sums


def test_one_pass_sums_match_the_numpy_voxelization_exactly():
    label_map = rotated_box_map()
    for seed in range(3):
        depth, probabilities, X_WC = random_frame(seed)
        X_BoxC = invert_pose(label_map.grid.X_WBox) @ X_WC
        expected_pixels, expected_keys = numpy_pixels_to_voxels(label_map, depth, X_BoxC)
        # The frame straddles the box: some pixels in, many out.
        assert 100 < expected_keys.size < 0.9 * depth.size
        slots, expected_voxels, expected_counts = _map_kernels.group_points_by_voxel(
            expected_keys, np.zeros(label_map.grid.num_voxels, dtype=np.int32), 0
        )
        rows = probabilities.reshape(-1, 4)
        expected_sums = _map_kernels.sum_probability_rows(
            slots, expected_pixels, rows, expected_voxels.size
        )
        num_points, voxels, counts, sums, scratch = frame_sums(
            label_map, depth, probabilities, X_WC
        )
        assert num_points == expected_keys.size
        np.testing.assert_array_equal(voxels, expected_voxels)
        np.testing.assert_array_equal(counts, expected_counts)
        np.testing.assert_array_equal(sums, expected_sums)
        # One label: that label's column, summed in the same order.
        _, _, _, label_sums, _ = frame_sums(label_map, depth, probabilities, X_WC, label=3)
        np.testing.assert_array_equal(label_sums[:, 0], expected_sums[:, 3])
        # The slots stay stamped (base + slot + 1); nothing else is written.
        np.testing.assert_array_equal(scratch[voxels], np.arange(1, voxels.size + 1))
        assert np.count_nonzero(scratch) == voxels.size


@pytest.mark.parametrize("num_labels", [1, 4, 8, 13, 40])
def test_vector_sums_match_plain_numpy_sums_to_the_bit(num_labels):
    # Label counts below, at and between multiples of the 8-lane adds.
    label_map = LabelOccupancyMap(
        rotated_box_map().grid.X_WBox, [0.2, 0.15, 0.1],
        LabelMapConfig(voxel_size_m=0.005, num_labels=num_labels),
    )
    rng = np.random.default_rng(num_labels)
    for seed in range(2):
        depth, _, X_WC = random_frame(seed)
        probabilities = rng.random((30, 40, num_labels), dtype=np.float32)
        expected = reference_frame_sums(label_map, depth, probabilities, X_WC)
        num_points, voxels, counts, sums, _ = frame_sums(label_map, depth, probabilities, X_WC)
        assert num_points == expected[0] > 100
        np.testing.assert_array_equal(voxels, expected[1])
        np.testing.assert_array_equal(counts, expected[2])
        np.testing.assert_array_equal(sums.view(np.uint32), expected[3].view(np.uint32))


def test_sums_of_an_empty_frame_an_outside_frame_and_a_crowded_voxel():
    label_map = rotated_box_map()
    _, probabilities, X_WC = random_frame(0)
    # No return at all, and every return behind the box (1 m ahead, 0.1 m deep).
    for depth in (np.full((30, 40), np.nan, np.float32), np.full((30, 40), 3.0, np.float32)):
        num_points, voxels, counts, sums, scratch = frame_sums(
            label_map, depth, probabilities, X_WC
        )
        assert num_points == 0 and voxels.size == counts.size == sums.shape[0] == 0
        assert not scratch.any()
    # The camera (at the origin, looking along +z) 4 cm from a box of one 1 cm voxel, which
    # fills the view: every pixel in that voxel.
    X_WBox = np.eye(4)
    X_WBox[2, 3] = 0.04
    one_voxel = LabelOccupancyMap(
        X_WBox, [0.01, 0.01, 0.01], LabelMapConfig(voxel_size_m=0.01, num_labels=4)
    )
    depth = np.full((30, 40), 0.04, np.float32)
    X_WC = np.eye(4)
    num_points, voxels, counts, sums, _ = frame_sums(one_voxel, depth, probabilities, X_WC)
    assert num_points == depth.size and voxels.tolist() == [0] and counts.tolist() == [1200]
    expected = np.zeros(4, dtype=np.float32)
    for row in probabilities.reshape(-1, 4):
        expected += row
    np.testing.assert_array_equal(sums[0], expected)


def test_stamps_of_an_earlier_frame_are_not_slots():
    label_map = rotated_box_map()
    depth, probabilities, X_WC = random_frame(1)
    fresh = frame_sums(label_map, depth, probabilities, X_WC)
    # The scratch as an earlier frame with 5000 slots left it (stamps up to 5000, base 5000).
    scratch = np.random.default_rng(2).integers(
        0, 5001, label_map.grid.num_voxels
    ).astype(np.int32)
    stamped = frame_sums(label_map, depth, probabilities, X_WC, scratch=scratch, slot_base=5000)
    for fresh_output, stamped_output in zip(fresh[:4], stamped[:4], strict=True):
        np.testing.assert_array_equal(fresh_output, stamped_output)
    np.testing.assert_array_equal(scratch[stamped[1]], 5000 + np.arange(1, stamped[1].size + 1))


def test_one_pass_sums_honor_the_depth_range():
    label_map = rotated_box_map(min_depth_m=0.95, max_depth_m=1.05)
    depth, probabilities, X_WC = random_frame(0)
    everything = frame_sums(rotated_box_map(), depth, probabilities, X_WC)
    num_points, voxels, counts, _, _ = frame_sums(label_map, depth, probabilities, X_WC)
    X_BoxC = invert_pose(label_map.grid.X_WBox) @ X_WC
    pixels, _ = numpy_pixels_to_voxels(label_map, depth, X_BoxC)
    kept = depth.reshape(-1)[pixels]
    in_range = (kept > 0.95) & (kept <= 1.05)
    assert 0 < num_points == np.count_nonzero(in_range) < everything[0]
    assert counts.sum() == num_points


def test_group_points_by_voxel_numbers_voxels_by_first_point():
    # Stale stamps (<= the base 3) are not slots.
    scratch = np.array([0, 3, 1, 0, 2, 3, 0, 1, 0, 0], dtype=np.int32)
    slots, voxels, counts = _map_kernels.group_points_by_voxel(
        np.array([5, 2, 5, 7, 2, 5], dtype=np.int64), scratch, 3
    )
    np.testing.assert_array_equal(slots, [0, 1, 0, 2, 1, 0])
    np.testing.assert_array_equal(voxels, [5, 2, 7])
    np.testing.assert_array_equal(counts, [3, 2, 1])
    np.testing.assert_array_equal(scratch[[5, 2, 7]], [4, 5, 6])


def test_sums_run_in_point_order_as_the_sparse_product_did():
    rng = np.random.default_rng(1)
    keys = rng.integers(0, 50, size=400).astype(np.int64)
    rows = rng.permutation(1000)[:400].astype(np.int64)
    probability_rows = rng.random((1000, 6)).astype(np.float32)
    slots, voxels, counts = _map_kernels.group_points_by_voxel(
        keys, np.zeros(50, dtype=np.int32), 0
    )
    sums = _map_kernels.sum_probability_rows(slots, rows, probability_rows, voxels.size)
    order = np.argsort(slots, kind="stable")
    selector = scipy.sparse.csr_array(
        (np.ones(400, dtype=np.float32), rows[order], np.append(0, np.cumsum(counts))),
        shape=(voxels.size, 1000),
    )
    np.testing.assert_array_equal(sums, selector @ probability_rows)
    np.testing.assert_array_equal(
        _map_kernels.sum_label_probability(slots, rows, probability_rows, 4, voxels.size)[:, 0],
        sums[:, 4],
    )
    # Hand check: voxel keys[0]'s sum is the sum of its points' rows.
    mine = keys == keys[0]
    np.testing.assert_allclose(sums[0], probability_rows[rows[mine]].sum(axis=0), rtol=1e-6)


def test_odds_match_the_numpy_passes_to_the_bit():
    rng = np.random.default_rng(3)
    counts = rng.integers(1, 30, size=200).astype(np.int32)
    sums = (rng.random((200, 5)) * counts[:, np.newaxis]).astype(np.float32)
    sums[0, 0] = 0.0  # clamped up
    sums[1, 1] = counts[1]  # clamped down
    low, high = np.float32(1e-6), np.float32(1.0 - 1e-6)
    # The numpy passes the kernel replaced.
    mean = sums / counts.astype(np.float32)[:, np.newaxis]
    np.clip(mean, low, high, out=mean)
    expected = mean / (1.0 - mean)
    odds = sums.copy()
    _map_kernels.mean_probability_odds(odds, counts, low, high)
    np.testing.assert_array_equal(odds, expected)
    assert odds.dtype == np.float32
    np.testing.assert_allclose(odds[0, 0], 1e-6, rtol=1e-3)


def test_apply_matches_add_hit_log_odds_to_the_bit():
    rng = np.random.default_rng(4)
    voxels = rng.permutation(60)[:25].astype(np.int64)
    deltas = [rng.normal(scale=2.0, size=(25, 4)).astype(np.float32) for _ in range(4)]
    by_method = LabelOccupancyMap(np.eye(4), [0.03, 0.04, 0.05], LabelMapConfig(num_labels=4))
    by_kernel = by_method.copy()
    for frame, delta in enumerate(deltas):
        if frame == 2:
            missed = rng.permutation(60)[:30]
            by_method.add_miss(missed)
            by_kernel.add_miss(missed)
        by_method.add_hit_log_odds(voxels, delta)
        base_log_odds, miss_shift, has_misses = by_kernel.hit_update_arrays()
        _map_kernels.apply_hit_log_odds(
            voxels, delta, base_log_odds, miss_shift, has_misses, by_kernel.hit_count, True,
            by_kernel.observed, by_kernel.config.log_odds_min, by_kernel.config.log_odds_max,
        )
    np.testing.assert_array_equal(by_kernel.log_odds, by_method.log_odds)
    np.testing.assert_array_equal(by_kernel.observed, by_method.observed)
    assert np.all(by_kernel.hit_count[voxels] == 4)


def test_apply_folds_the_miss_shift_and_saturates_the_hit_count():
    label_map = LabelOccupancyMap(np.eye(4), [0.01, 0.01, 0.02], LabelMapConfig(num_labels=1))
    label_map.add_miss(np.array([0, 1]))
    label_map.hit_count[1] = 65535
    base_log_odds, miss_shift, has_misses = label_map.hit_update_arrays()
    assert has_misses
    _map_kernels.apply_hit_log_odds(
        np.array([0, 1], dtype=np.int64), np.full((2, 1), 0.5, dtype=np.float32),
        base_log_odds, miss_shift, has_misses, label_map.hit_count, True, label_map.observed,
        label_map.config.log_odds_min, label_map.config.log_odds_max,
    )
    # 0 + logit(0.4) = -0.405, then + 0.5.
    np.testing.assert_allclose(label_map.log_odds[:2, 0], logit(0.4) + 0.5, rtol=1e-6)
    assert not label_map.log_odds[2:].any()
    assert not miss_shift.any()
    np.testing.assert_array_equal(label_map.hit_count[:3], [1, 65535, 0])


def numpy_free_mask(label_map, depth, X_BoxC, hit_voxels):
    """The numpy carving pass that the kernel replaced, kept as its reference."""
    config, grid = label_map.config, label_map.grid
    valid = np.isfinite(depth) & (depth > config.min_depth_m) & (depth <= config.max_depth_m)
    depth_flat = np.where(valid, depth, np.float32(np.nan)).reshape(-1)
    X_CBox = invert_pose(X_BoxC)
    R = X_CBox[:3, :3]
    corner_C = X_CBox[:3, 3] + R @ (-0.5 * grid.size_m + 0.5 * grid.voxel_size_m)
    steps = [np.arange(n, dtype=np.float64) * grid.voxel_size_m for n in grid.shape]
    x, y, z = (
        (
            (corner_C[a] + R[a, 0] * steps[0]).astype(np.float32)[:, None, None]
            + (R[a, 1] * steps[1]).astype(np.float32)[None, :, None]
            + (R[a, 2] * steps[2]).astype(np.float32)[None, None, :]
        ).reshape(-1)
        for a in range(3)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse_z = np.float32(1.0) / z
        u = x * inverse_z * np.float32(INTRINSICS.fx) + np.float32(INTRINSICS.cx + 1.5)
        v = y * inverse_z * np.float32(INTRINSICS.fy) + np.float32(INTRINSICS.cy + 1.5)
        column = u.astype(np.int32) - 1
        row = v.astype(np.int32) - 1
    in_view = column.view(np.uint32) < INTRINSICS.width
    in_view &= row.view(np.uint32) < INTRINSICS.height
    in_view &= z > np.float32(1e-6)
    measured = depth_flat.take(np.where(in_view, row * INTRINSICS.width + column, 0))
    measured[~in_view] = np.nan
    with np.errstate(invalid="ignore"):
        free = z < measured - np.float32(config.carve_margin_voxels * grid.voxel_size_m)
    free[hit_voxels] = False
    return free


@pytest.mark.parametrize(
    "config",
    [{}, {"carve_margin_voxels": 2.5}, {"min_depth_m": 0.9, "max_depth_m": 1.1}],
)
def test_carving_matches_the_numpy_pass_exactly(config):
    rng = np.random.default_rng(5)
    label_map = rotated_box_map(**config)
    grid = label_map.grid
    # Earlier misses, some down at the floor of the shift, so that the update's clamp shows.
    for _ in range(12):
        label_map.add_miss(rng.permutation(grid.num_voxels)[: grid.num_voxels // 3])
    label_map.miss_count[:50] = 65535
    for seed in range(3):
        depth, _, X_WC = random_frame(seed)
        X_BoxC = invert_pose(grid.X_WBox) @ X_WC
        hit_voxels = rng.permutation(grid.num_voxels)[:200]
        free = numpy_free_mask(label_map, depth, X_BoxC, hit_voxels)
        assert 100 < np.count_nonzero(free) < 0.9 * grid.num_voxels
        expected = label_map.copy()
        expected.add_miss(free)
        counts = expected.miss_count
        np.add(counts, 1, out=counts, where=free & (counts < 65535))
        # Stamps above the base 7 mark this frame's hit voxels; 1..7 are stale.
        scratch = rng.integers(0, 8, grid.num_voxels).astype(np.int32)
        scratch[hit_voxels] = 8
        carved = _carve_free_space(label_map, depth, INTRINSICS, X_BoxC, scratch, 7)
        assert carved == np.count_nonzero(free)
        np.testing.assert_array_equal(label_map.log_odds, expected.log_odds)
        np.testing.assert_array_equal(label_map.miss_count, expected.miss_count)
        np.testing.assert_array_equal(label_map.observed, expected.observed)
        assert np.all(label_map.miss_count[:50] == 65535)


def test_target_only_map_equals_the_target_channel_of_a_full_map():
    # Both paths sum each voxel's probabilities in pixel order: the same float32 values.
    full = rotated_box_map(carve_free_space=False)
    target = rotated_box_map(carve_free_space=False, target_only=True, target_label=2)
    for seed in range(3):
        depth, probabilities, X_WC = random_frame(seed)
        integrate_frame(full, depth, probabilities, INTRINSICS, X_WC)
        integrate_frame(target, depth, probabilities, INTRINSICS, X_WC)
    np.testing.assert_array_equal(target.log_odds[:, 0], full.log_odds[:, 2])
    np.testing.assert_array_equal(target.hit_count, full.hit_count)
    assert target.hit_count.sum() > 100


_NO_WRITABLE_CACHE = """
import warnings
import numba.core.caching as caching

def refuse(self):
    raise PermissionError(f"read-only: {self.get_cache_path()}")

# Every cache folder (the package's own, numba's user-wide one) is read-only. Patched rather
# than made read-only with chmod, which does not stop root.
caching._CacheLocator.ensure_cache_path = refuse
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    import kernels  # and the carving and support modules

    kernels.compile_kernels()
print(sum("cannot cache" in str(warning.message) for warning in caught))
"""


def test_an_unwritable_disk_cache_only_warns(tmp_path):
    shutil.copy(Path(_map_kernels.__file__), tmp_path / "kernels.py")
    environment = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    environment.pop("NUMBA_CACHE_DIR", None)
    result = subprocess.run(
        [sys.executable, "-c", _NO_WRITABLE_CACHE],
        cwd=tmp_path,
        env=environment,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    # One warning per kernel (9 of the hits, 1 shared, 2 of the carving), and the kernels ran
    # (compiled in memory).
    assert int(result.stdout.strip().splitlines()[-1]) == 12
    assert not list(tmp_path.glob("**/*.nbi"))
