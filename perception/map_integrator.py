"""Fuses one RGB-D frame's class probabilities into a label occupancy map.

The rule is the paper's, per voxel and label: ``l_t = l_{t-1} + logit(p_t)`` from the prior 0,
clamped to ``[logit(p_min), logit(p_max)]``.

Hits. Each valid depth pixel becomes a point; points outside the clip box are dropped. A voxel
holding points is updated once per frame with the mean probability vector of its points
(one-vs-rest: for label k, "occupied by k" with probability ``p_k``; a target-only map uses the
target's probability alone). This is one update per voxel, not one per point as OctoMap's
``updateNodes`` makes. The pixel-to-voxel pass, the per-voxel sums and the update run as
compiled loops (:mod:`shelfpick.perception._map_kernels`, numba; the carving in
:mod:`shelfpick.perception._carve_kernel`): from the image to per-voxel
sums in one pass, the sums float32 in pixel order.

Misses (free-space carving). Projective rather than ray traversal: every voxel center of the clip
box is projected into the depth image; the voxel is free when its depth along its pixel's ray is
smaller than the pixel's measured depth minus ``carve_margin_voxels`` voxels, and then every label
gets ``logit(p_miss)``, except in voxels that hold a return in this frame (occupied wins, as in
OctoMap). Pixels without a return carve nothing. The pass costs O(voxels in the clip box) per frame
whatever the image size, against O(pixels x ray length) for a traversal, and runs as one
compiled loop over the voxels. A miss moves one shift per voxel, not 40 log-odds (see
:class:`~shelfpick.perception.label_map.LabelOccupancyMap`).

The log-odds arithmetic (clamped sums of ``logit(p)``, misses of ``logit(p_miss)``) is OctoMap's:
an ``octomap.OcTree`` given the same hit and miss sequences and clamps holds the same values
(``tests/test_octomap_agreement.py``).

Speed against OctoMap and Open3D on the same frames: ``bench/map_benchmark.py`` (figures in the
README). Tried for the hits and not faster: a hash table instead of the dense grouping scratch, a
branch-free grouping loop, a scratch indexed box-y fastest. Carving by sampling every ray in numpy
instead of the projective pass was two orders of magnitude slower.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from shelfpick.perception import _carve_kernel, _map_kernels
from shelfpick.perception.camera_model import (
    CameraIntrinsics,
    as_pose_matrix,
    check_depth_image,
    check_probability_image,
    invert_pose,
)
from shelfpick.perception.label_map import LabelOccupancyMap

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

    # The hit pass leaves this frame's hit voxels stamped in the scratch, for the carving.
    slot_of_voxel, slot_base = label_map.voxel_slots(depth.size)
    retired = depth.size  # every stamp a frame may write, unless it gets to know its count
    try:
        num_points, hit_voxels, sums, counts = _frame_hit_sums(
            label_map, depth, probabilities, intrinsics, X_BoxC, slot_of_voxel, slot_base
        )
        retired = hit_voxels.size
        _apply_mean_probabilities(label_map, hit_voxels, sums, counts)
        update = FrameUpdate(points_in_box=int(num_points), voxels_hit=int(hit_voxels.size))
        if config.carve_free_space:
            update.voxels_carved = _carve_free_space(
                label_map, depth, intrinsics, X_BoxC, slot_of_voxel, slot_base
            )
    finally:
        label_map.retire_slots(retired)
    label_map.frames_integrated += 1
    return update


def frame_hit_log_odds(
    label_map: LabelOccupancyMap,
    depth: np.ndarray,
    probabilities: np.ndarray,
    intrinsics: CameraIntrinsics,
    X_WC,
) -> tuple[np.ndarray, np.ndarray]:
    """The per-voxel hit updates of one frame, computed as :func:`integrate_frame` does and not
    applied: ``label_map`` is left unchanged.

    For a peer fed the same per-voxel updates (OctoMap's ``updateNode(point, log_odds)``, in the
    benchmark): ``label_map.add_hit_log_odds(voxels, delta)`` of them is the hit half of
    :func:`integrate_frame`, to the bit.

    Args:
        label_map: The map whose grid, settings and labels the frame is binned with.
        depth, probabilities, intrinsics, X_WC: As for :func:`integrate_frame`.

    Returns:
        ``(voxels (U,) int64, delta (U, C) float32)``: the voxels holding returns, in order of
        their first pixel, and ``logit`` of each one's mean probabilities.
    """
    depth = check_depth_image(depth, intrinsics)
    probabilities = check_probability_image(probabilities, intrinsics, label_map.config.num_labels)
    X_BoxC = invert_pose(label_map.grid.X_WBox) @ as_pose_matrix(X_WC, "X_WC")
    slot_of_voxel, slot_base = label_map.voxel_slots(depth.size)
    retired = depth.size
    try:
        _, hit_voxels, sums, counts = _frame_hit_sums(
            label_map, depth, probabilities, intrinsics, X_BoxC, slot_of_voxel, slot_base
        )
        retired = hit_voxels.size
    finally:
        label_map.retire_slots(retired)
    delta = sums.copy()
    _map_kernels.mean_probability_odds(delta, counts, _PROBABILITY_LOW, _PROBABILITY_HIGH)
    return hit_voxels.copy(), np.log(delta, out=delta)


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


def _frame_hit_sums(
    label_map: LabelOccupancyMap,
    depth: np.ndarray,
    probabilities: np.ndarray,
    intrinsics: CameraIntrinsics,
    X_BoxC: np.ndarray,
    slot_of_voxel: np.ndarray,
    slot_base: int,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """One frame's per-voxel probability sums, from the image in one pass.

    Returns:
        ``(returns in the box, hit voxels (U,), sums (U, C), counts (U,))``, the last three
        views of the map's hit buffers; the hit voxels are left stamped in ``slot_of_voxel``
        (above ``slot_base``).
    """
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    probabilities = np.ascontiguousarray(probabilities, dtype=np.float32)
    arguments = _voxelization_arguments(label_map, intrinsics, X_BoxC)
    label = label_map.labels[0] if label_map.is_target_only else -1
    slot_voxels, slot_counts, sums = label_map.hit_buffers(depth.size)
    num_points, num_slots = _map_kernels.sum_probabilities_by_voxel(
        depth, *arguments, probabilities, label, slot_of_voxel, slot_base, slot_voxels,
        slot_counts, sums,
    )
    return num_points, slot_voxels[:num_slots], sums[:num_slots], slot_counts[:num_slots]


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
    slot_of_voxel, slot_base = label_map.voxel_slots(voxel_keys.size)
    retired = voxel_keys.size
    try:
        point_slots, hit_voxels, counts = _map_kernels.group_points_by_voxel(
            voxel_keys, slot_of_voxel, slot_base
        )
        retired = hit_voxels.size
    finally:
        label_map.retire_slots(retired)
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
    """``l = clip(l + logit(sums / counts))`` on the hit voxels (and their hit counts and
    observed mask); ``sums`` is overwritten."""
    config = label_map.config
    _map_kernels.mean_probability_odds(sums, counts, _PROBABILITY_LOW, _PROBABILITY_HIGH)
    # The log in numpy (a SIMD log), several times faster than a scalar log per voxel.
    delta = np.log(sums, out=sums)
    base_log_odds, miss_shift, has_misses = label_map.hit_update_arrays()
    _map_kernels.apply_hit_log_odds(
        hit_voxels,
        delta,
        base_log_odds,
        miss_shift,
        has_misses,
        label_map.hit_count,
        bool(config.count_hits),
        label_map.observed,
        config.log_odds_min,
        config.log_odds_max,
    )


def _carve_free_space(
    label_map: LabelOccupancyMap,
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    X_BoxC: np.ndarray,
    slot_of_voxel: np.ndarray,
    slot_base: int,
) -> int:
    """Carves the voxels seen in front of a return (the projective pass); returns their count.

    ``slot_of_voxel`` is above ``slot_base`` at this frame's hit voxels, which are not carved.
    """
    config = label_map.config
    grid = label_map.grid
    miss_shift, log_odds_miss, shift_floor = label_map.miss_update_arrays()
    # Nearest pixel: int(u + 1.5) - 1 is floor(u + 0.5) for u >= -1.5 and < 0 below.
    camera = np.array(
        [intrinsics.fx, intrinsics.fy, intrinsics.cx + 1.5, intrinsics.cy + 1.5], dtype=np.float32
    )
    # A return as valid_depth_mask says: finite, > min_depth_m and <= max_depth_m in float32.
    depth_limits = np.array([max(config.min_depth_m, 0.0), config.max_depth_m], dtype=np.float32)
    return int(
        _carve_kernel.carve_free_voxels(
            _voxel_center_terms_C(grid, invert_pose(X_BoxC)),
            camera,
            np.array([intrinsics.width, intrinsics.height], dtype=np.int64),
            np.ascontiguousarray(depth, dtype=np.float32).reshape(-1),
            depth_limits,
            np.float32(config.carve_margin_voxels * grid.voxel_size_m),
            slot_of_voxel,
            slot_base,
            miss_shift,
            log_odds_miss,
            shift_floor,
            label_map.miss_count,
            label_map.observed,
        )
    )


def _voxel_center_terms_C(grid, X_CBox: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each grid axis' (3, n) float32 term of the voxel centers in the camera frame.

    The centers form a lattice: center ``(i, j, k)`` is ``(terms_i[:, i] + terms_j[:, j]) +
    terms_k[:, k]`` (the corner rides on the first term), three sums instead of a (3, 3) @ (3, V)
    product per frame.
    """
    R = X_CBox[:3, :3]
    corner_C = X_CBox[:3, 3] + R @ (-0.5 * grid.size_m + 0.5 * grid.voxel_size_m)
    steps = [np.arange(n, dtype=np.float64) * grid.voxel_size_m for n in grid.shape]
    terms_i = corner_C[:, np.newaxis] + R[:, 0:1] * steps[0][np.newaxis, :]
    terms_j = R[:, 1:2] * steps[1][np.newaxis, :]
    terms_k = R[:, 2:3] * steps[2][np.newaxis, :]
    return tuple(np.ascontiguousarray(t, dtype=np.float32) for t in (terms_i, terms_j, terms_k))
