"""Fuses one RGB-D frame's class probabilities into a label occupancy map.

The rule is the paper's, per voxel and label: ``l_t = l_{t-1} + logit(p_t)`` from the prior 0,
clamped to ``[logit(p_min), logit(p_max)]``.

Hits. Each valid depth pixel becomes a point; points outside the clip box are dropped. A voxel
holding points is updated once per frame with the mean probability vector of its points
(one-vs-rest: for label k, "occupied by k" with probability ``p_k``; a target-only map uses the
target's probability alone). The pixel-to-voxel pass, the per-voxel sums and the update run
as compiled loops (:mod:`shelfpick.perception._map_kernels`, numba): a target-only map goes
from the image to per-voxel sums in one pass; the sums are float32 in pixel order.

Misses (free-space carving). Projective rather than ray traversal: every voxel center of the clip
box is projected into the depth image; the voxel is free when its depth along its pixel's ray is
smaller than the pixel's measured depth minus ``carve_margin_voxels`` voxels, and then every label
gets ``logit(p_miss)``, except in voxels that hold a return in this frame (occupied wins, as in
OctoMap). Pixels without a return carve nothing. The pass costs O(voxels in the clip box) per frame
whatever the image size, against O(pixels x ray length) for a traversal. A miss moves one shift
per voxel, not 40 log-odds (see :class:`~shelfpick.perception.label_map.LabelOccupancyMap`).

Speed against OctoMap on the same points: ``bench/map_benchmark.py`` (figures in the README).
Tried for the hits and not faster: a hash table instead of the dense grouping scratch, a
branch-free grouping loop, a scratch indexed box-y fastest. Carving by sampling every ray in numpy
instead of the projective pass was two orders of magnitude slower.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from shelfpick.perception import _map_kernels
from shelfpick.perception.camera_model import (
    CameraIntrinsics,
    as_pose_matrix,
    check_depth_image,
    check_probability_image,
    invert_pose,
    valid_depth_mask,
)
from shelfpick.perception.label_map import COUNT_MAX, LabelOccupancyMap

# Keep logit finite for one-hot probabilities; far outside any clamp range in use.
_PROBABILITY_LOW = np.float32(1e-6)
_PROBABILITY_HIGH = np.float32(1.0 - 1e-6)


@dataclasses.dataclass
class FrameUpdate:
    """What one frame changed in the map.

    Attributes:
        points_in_box: Returns that fell inside the clip box.
        voxels_hit: Voxels updated with a hit.
        voxels_carved: Voxels updated with a miss.
    """

    points_in_box: int = 0
    voxels_hit: int = 0
    voxels_carved: int = 0


def integrate_frame(
    label_map: LabelOccupancyMap,
    depth: np.ndarray,
    probabilities: np.ndarray,
    intrinsics: CameraIntrinsics,
    X_WC,
) -> FrameUpdate:
    """Fuses one frame into ``label_map`` in place (hits, then carving per config).

    Args:
        label_map: The map to update.
        depth: (H, W) float32 z-depth in meters; NaN, inf, 0 and out-of-range values
            (``config.min_depth_m``, ``config.max_depth_m``) are no return.
        probabilities: (H, W, N) float32 softmax output for the same pixels, N =
            ``config.num_labels``.
        intrinsics: The depth camera's intrinsics (H, W must match both images).
        X_WC: The camera pose in world, RigidTransform or 4x4.

    Returns:
        A :class:`FrameUpdate` with the frame's counts.

    Raises:
        ValueError: On images of the wrong shape or size, or a pose that is not a finite rigid
            transform.
    """
    config = label_map.config
    depth = check_depth_image(depth, intrinsics)
    probabilities = check_probability_image(probabilities, intrinsics, config.num_labels)
    X_WC = as_pose_matrix(X_WC, "X_WC")
    grid = label_map.grid
    X_BoxC = invert_pose(grid.X_WBox) @ X_WC

    num_points, hit_voxels = _integrate_frame_hits(
        label_map, depth, probabilities, intrinsics, X_BoxC
    )
    update = FrameUpdate(points_in_box=int(num_points), voxels_hit=int(hit_voxels.size))
    if config.carve_free_space:
        valid = valid_depth_mask(depth, config.min_depth_m, config.max_depth_m)
        depth_flat = np.where(valid, depth, np.float32(np.nan)).reshape(-1)
        update.voxels_carved = _carve_free_space(
            label_map, depth_flat, intrinsics, X_BoxC, hit_voxels
        )
    label_map.frames_integrated += 1
    return update


def integrate_points(
    label_map: LabelOccupancyMap, points_W: np.ndarray, point_probabilities: np.ndarray
) -> FrameUpdate:
    """Fuses one frame of already registered points as hits only (no carving).

    Args:
        label_map: The map to update in place.
        points_W: (P, 3) positions in world; non-finite points and points outside the clip box
            are ignored.
        point_probabilities: (P, N) probability vector of each point, N = ``config.num_labels``.

    Returns:
        A :class:`FrameUpdate`.
    """
    config = label_map.config
    points_W = np.asarray(points_W)
    point_probabilities = np.asarray(point_probabilities)
    if points_W.ndim != 2 or points_W.shape[1] != 3:
        raise ValueError(f"points_W must be (P, 3), got shape {points_W.shape}")
    if point_probabilities.shape != (points_W.shape[0], config.num_labels):
        raise ValueError(
            f"point_probabilities must be ({points_W.shape[0]}, {config.num_labels}), got shape "
            f"{point_probabilities.shape}"
        )
    voxel_keys, inside = label_map.grid.points_to_voxels(points_W)
    rows = np.asarray(point_probabilities, dtype=np.float32)
    hit_voxels = _integrate_hits(
        label_map, voxel_keys, np.flatnonzero(inside), rows
    )
    label_map.frames_integrated += 1
    return FrameUpdate(points_in_box=int(voxel_keys.size), voxels_hit=int(hit_voxels.size))


def _voxelization_arguments(
    label_map: LabelOccupancyMap, intrinsics: CameraIntrinsics, X_BoxC: np.ndarray
) -> tuple:
    """The pixel-to-voxel arguments of the kernels (see ``_map_kernels.voxelize_depth_image``)."""
    config = label_map.config
    grid = label_map.grid
    voxel_size_m = grid.voxel_size_m
    # Voxel coordinates straight from pixel rays ((u - cx) / fx, (v - cy) / fy, 1) in C:
    # q = (R_BoxC (depth ray) + p_BoxC + size / 2) / voxel, one row per box axis. The ray term
    # is a row term plus a column term (H + W values per axis), combined per pixel in float32.
    A = X_BoxC[:3, :3] / voxel_size_m
    b = (X_BoxC[:3, 3] + 0.5 * grid.size_m) / voxel_size_m
    ray_x = (np.arange(intrinsics.width) - intrinsics.cx) / intrinsics.fx
    ray_y = (np.arange(intrinsics.height) - intrinsics.cy) / intrinsics.fy
    return (
        (A[:, 1:2] * ray_y[np.newaxis, :] + A[:, 2:3]).astype(np.float32),
        (A[:, 0:1] * ray_x[np.newaxis, :]).astype(np.float32),
        b.astype(np.float32),
        (grid.size_m / voxel_size_m).astype(np.float32),
        np.asarray(grid.shape, dtype=np.int64),
        # As valid_depth_mask compares: against the limits rounded to float32.
        np.float32(max(config.min_depth_m, 0.0)),
        np.float32(config.max_depth_m),
    )


def _integrate_frame_hits(
    label_map: LabelOccupancyMap,
    depth: np.ndarray,
    probabilities: np.ndarray,
    intrinsics: CameraIntrinsics,
    X_BoxC: np.ndarray,
) -> tuple[int, np.ndarray]:
    """The hits of one frame; returns (returns in the box, hit voxel keys)."""
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    probabilities = np.ascontiguousarray(probabilities, dtype=np.float32)
    arguments = _voxelization_arguments(label_map, intrinsics, X_BoxC)
    if label_map.is_target_only:
        # One pass from pixels to per-voxel sums: no per-point arrays in between.
        num_points, hit_voxels, sums, counts = _map_kernels.sum_label_probability_by_voxel(
            depth, *arguments, probabilities, label_map.labels[0], label_map.voxel_scratch()
        )
        _apply_mean_probabilities(label_map, hit_voxels, sums, counts)
        return num_points, hit_voxels
    pixel_indices, voxel_keys = _map_kernels.voxelize_depth_image(depth, *arguments)
    probability_rows = probabilities.reshape(-1, label_map.config.num_labels)
    return voxel_keys.size, _integrate_hits(label_map, voxel_keys, pixel_indices, probability_rows)


def _integrate_hits(
    label_map: LabelOccupancyMap,
    voxel_keys: np.ndarray,
    row_indices: np.ndarray,
    probability_rows: np.ndarray,
) -> np.ndarray:
    """Adds logit(mean probability) to each voxel with points; returns the hit voxels' keys.

    ``probability_rows[row_indices[i]]`` is the (N,) probability vector of point i. The voxels
    are returned in order of their first point.
    """
    if voxel_keys.size == 0:
        return np.zeros(0, dtype=np.int64)
    voxel_keys = np.asarray(voxel_keys, dtype=np.int64)
    row_indices = np.asarray(row_indices, dtype=np.int64)
    probability_rows = np.ascontiguousarray(probability_rows, dtype=np.float32)
    point_slots, hit_voxels, counts = _map_kernels.group_points_by_voxel(
        voxel_keys, label_map.voxel_scratch()
    )
    if label_map.is_target_only:
        sums = _map_kernels.sum_label_probability(
            point_slots, row_indices, probability_rows, label_map.labels[0], hit_voxels.size
        )
    else:
        sums = _map_kernels.sum_probability_rows(
            point_slots, row_indices, probability_rows, hit_voxels.size
        )
    _apply_mean_probabilities(label_map, hit_voxels, sums, counts)
    return hit_voxels


def _apply_mean_probabilities(
    label_map: LabelOccupancyMap, hit_voxels: np.ndarray, sums: np.ndarray, counts: np.ndarray
) -> None:
    """``l = clip(l + logit(sums / counts))`` on the hit voxels (and their hit counts)."""
    config = label_map.config
    # The logit in numpy (a SIMD log), several times faster than a scalar log per voxel.
    mean = sums
    mean /= counts.astype(np.float32)[:, np.newaxis]
    np.clip(mean, _PROBABILITY_LOW, _PROBABILITY_HIGH, out=mean)
    delta = 1.0 - mean
    np.divide(mean, delta, out=delta)
    np.log(delta, out=delta)
    base_log_odds, miss_shift, has_misses = label_map.hit_update_arrays()
    _map_kernels.apply_hit_log_odds(
        hit_voxels,
        delta,
        base_log_odds,
        miss_shift,
        has_misses,
        label_map.hit_count,
        bool(config.count_hits),
        config.log_odds_min,
        config.log_odds_max,
    )


def _carve_free_space(
    label_map: LabelOccupancyMap,
    depth_flat: np.ndarray,
    intrinsics: CameraIntrinsics,
    X_BoxC: np.ndarray,
    hit_voxels: np.ndarray,
) -> int:
    """Carves the voxels seen in front of a return (the projective pass); returns their count.

    Works on whole-grid arrays and masks rather than index lists: nearly every voxel of the
    clip box is in view, and a masked pass is cheaper than a gather and a scatter.
    """
    config = label_map.config
    grid = label_map.grid
    x, y, z = _voxel_centers_C(grid, invert_pose(X_BoxC))
    width, height = intrinsics.width, intrinsics.height
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse_z = np.float32(1.0) / z
        # Nearest pixel: int(u + 1.5) - 1 is floor(u + 0.5) for u >= -1.5 and < 0 below.
        u = x * inverse_z
        u *= np.float32(intrinsics.fx)
        u += np.float32(intrinsics.cx + 1.5)
        v = y * inverse_z
        v *= np.float32(intrinsics.fy)
        v += np.float32(intrinsics.cy + 1.5)
        column = u.astype(np.int32)
        row = v.astype(np.int32)
    column -= 1
    row -= 1
    in_view = column.view(np.uint32) < width
    in_view &= row.view(np.uint32) < height
    in_view &= z > np.float32(1e-6)
    pixels = row
    pixels *= np.int32(width)
    pixels += column
    pixels[~in_view] = 0
    measured_depth = depth_flat.take(pixels)
    # NaN (no return, or out of view) compares False: not free.
    measured_depth[~in_view] = np.nan
    margin_m = np.float32(config.carve_margin_voxels * grid.voxel_size_m)
    with np.errstate(invalid="ignore"):
        free = z < measured_depth - margin_m
    # Occupied wins: a voxel holding a return in this frame is not carved.
    free[hit_voxels] = False
    label_map.add_miss(free)
    _increment_where(label_map.miss_count, free)
    return int(np.count_nonzero(free))


def _voxel_centers_C(grid, X_CBox: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(V,) float32 x, y, z of every voxel center in the camera frame.

    The centers form a lattice, so each coordinate is a sum of three per-axis terms: two
    broadcast additions instead of a (3, 3) @ (3, V) product.
    """
    R = X_CBox[:3, :3]
    corner_C = X_CBox[:3, 3] + R @ (-0.5 * grid.size_m + 0.5 * grid.voxel_size_m)
    steps = [np.arange(n, dtype=np.float64) * grid.voxel_size_m for n in grid.shape]
    coordinates = []
    for axis in range(3):
        along_x = (corner_C[axis] + R[axis, 0] * steps[0]).astype(np.float32)
        along_y = (R[axis, 1] * steps[1]).astype(np.float32)
        along_z = (R[axis, 2] * steps[2]).astype(np.float32)
        coordinate = np.empty(grid.shape, dtype=np.float32)
        np.add(
            along_x[:, np.newaxis, np.newaxis], along_y[np.newaxis, :, np.newaxis], out=coordinate
        )
        coordinate += along_z[np.newaxis, np.newaxis, :]
        coordinates.append(coordinate.reshape(-1))
    return coordinates[0], coordinates[1], coordinates[2]


def _increment_where(counts: np.ndarray, mask: np.ndarray) -> None:
    """Saturating ``counts[mask] += 1`` over a whole-grid boolean mask."""
    np.add(counts, 1, out=counts, where=mask & (counts < COUNT_MAX))
