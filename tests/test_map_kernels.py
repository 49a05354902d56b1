"""The compiled hit kernels against hand-computed cases and the numpy code they replaced."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import scipy.sparse

from shelfpick.perception import _map_kernels
from shelfpick.perception.camera_model import CameraIntrinsics, invert_pose, look_at
from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap, logit
from shelfpick.perception.map_integrator import _voxelization_arguments, integrate_frame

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


def test_voxelize_matches_the_numpy_pass_exactly():
    label_map = rotated_box_map()
    for seed in range(3):
        depth, _, X_WC = random_frame(seed)
        X_BoxC = invert_pose(label_map.grid.X_WBox) @ X_WC
        pixels, keys = _map_kernels.voxelize_depth_image(
            depth, *_voxelization_arguments(label_map, INTRINSICS, X_BoxC)
        )
        expected_pixels, expected_keys = numpy_pixels_to_voxels(label_map, depth, X_BoxC)
        np.testing.assert_array_equal(pixels, expected_pixels)
        np.testing.assert_array_equal(keys, expected_keys)
        # The frame straddles the box: some pixels in, many out.
        assert 100 < keys.size < 0.9 * depth.size


def test_voxelize_honors_the_depth_range():
    label_map = rotated_box_map(min_depth_m=0.95, max_depth_m=1.05)
    depth, _, X_WC = random_frame(0)
    X_BoxC = invert_pose(label_map.grid.X_WBox) @ X_WC
    pixels, _ = _map_kernels.voxelize_depth_image(
        depth, *_voxelization_arguments(label_map, INTRINSICS, X_BoxC)
    )
    kept = depth.reshape(-1)[pixels]
    assert pixels.size > 0 and np.all((kept > 0.95) & (kept <= 1.05))


def test_group_points_by_voxel_numbers_voxels_by_first_point():
    scratch = np.zeros(10, dtype=np.int32)
    slots, voxels, counts = _map_kernels.group_points_by_voxel(
        np.array([5, 2, 5, 7, 2, 5], dtype=np.int64), scratch
    )
    np.testing.assert_array_equal(slots, [0, 1, 0, 2, 1, 0])
    np.testing.assert_array_equal(voxels, [5, 2, 7])
    np.testing.assert_array_equal(counts, [3, 2, 1])
    assert not scratch.any()


def test_sums_run_in_point_order_as_the_sparse_product_did():
    rng = np.random.default_rng(1)
    keys = rng.integers(0, 50, size=400).astype(np.int64)
    rows = rng.permutation(1000)[:400].astype(np.int64)
    probability_rows = rng.random((1000, 6)).astype(np.float32)
    slots, voxels, counts = _map_kernels.group_points_by_voxel(keys, np.zeros(50, dtype=np.int32))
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


def test_one_pass_target_sums_equal_the_separate_passes():
    label_map = rotated_box_map()
    depth, probabilities, X_WC = random_frame(2)
    arguments = _voxelization_arguments(
        label_map, INTRINSICS, invert_pose(label_map.grid.X_WBox) @ X_WC
    )
    scratch = np.zeros(label_map.grid.num_voxels, dtype=np.int32)
    num_points, voxels, sums, counts = _map_kernels.sum_label_probability_by_voxel(
        depth, *arguments, probabilities, 3, scratch
    )
    pixels, keys = _map_kernels.voxelize_depth_image(depth, *arguments)
    slots, expected_voxels, expected_counts = _map_kernels.group_points_by_voxel(keys, scratch)
    expected_sums = _map_kernels.sum_label_probability(
        slots, pixels, probabilities.reshape(-1, 4), 3, expected_voxels.size
    )
    assert num_points == keys.size
    np.testing.assert_array_equal(voxels, expected_voxels)
    np.testing.assert_array_equal(counts, expected_counts)
    np.testing.assert_array_equal(sums, expected_sums)
    assert not scratch.any()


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
            by_kernel.config.log_odds_min, by_kernel.config.log_odds_max,
        )
    np.testing.assert_array_equal(by_kernel.log_odds, by_method.log_odds)
    assert np.all(by_kernel.hit_count[voxels] == 4)


def test_apply_folds_the_miss_shift_and_saturates_the_hit_count():
    label_map = LabelOccupancyMap(np.eye(4), [0.01, 0.01, 0.02], LabelMapConfig(num_labels=1))
    label_map.add_miss(np.array([0, 1]))
    label_map.hit_count[1] = 65535
    base_log_odds, miss_shift, has_misses = label_map.hit_update_arrays()
    assert has_misses
    _map_kernels.apply_hit_log_odds(
        np.array([0, 1], dtype=np.int64), np.full((2, 1), 0.5, dtype=np.float32),
        base_log_odds, miss_shift, has_misses, label_map.hit_count, True,
        label_map.config.log_odds_min, label_map.config.log_odds_max,
    )
    # 0 + logit(0.4) = -0.405, then + 0.5.
    np.testing.assert_allclose(label_map.log_odds[:2, 0], logit(0.4) + 0.5, rtol=1e-6)
    assert not label_map.log_odds[2:].any()
    assert not miss_shift.any()
    np.testing.assert_array_equal(label_map.hit_count[:3], [1, 65535, 0])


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
    import kernels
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
    # One warning per kernel, and the kernels ran (compiled in memory).
    assert int(result.stdout.strip().splitlines()[-1]) == 7
    assert not list(tmp_path.glob("**/*.nbi"))
