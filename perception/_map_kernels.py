"""Compiled (numba) kernels of the label map's hit integration.

The numpy version of the hits sorted the frame's (voxel key, payload) pairs and reduced the runs
(``np.sort`` + ``np.add.reduceat``, or a sparse product for 40 labels) and scattered the result:
several whole-array passes. These kernels do the same in loops:

* :func:`voxelize_depth_image`: depth pixels to flat voxel keys of the clip box, with the numpy
  version's float32 arithmetic term for term (the same keys, tested), branch-free per pixel.
* :func:`group_points_by_voxel`: numbers the distinct voxels of the points in order of first
  appearance, through a dense (V,) int32 scratch owned by the map (its lookups follow the
  points' own locality; a hash table sized to the frame was slower).
* :func:`sum_label_probability` / :func:`sum_probability_rows`: per-voxel sums of one label's
  probability or of whole probability rows, in float32 in point order (for 40 labels the order
  and precision of the sparse product they replace: the same sums to the bit).
* :func:`sum_label_probability_by_voxel`: the three above in one pass over the image, for a
  target-only map (no per-point arrays in between).
* :func:`apply_hit_log_odds`: the clamped update of each hit voxel, once, in float32, in the
  order of ``LabelOccupancyMap.add_hit_log_odds`` (the same values to the bit, tested).

The logit between the sums and the update stays in numpy (a SIMD log, faster than a scalar log
per voxel). Against the numpy version, a target-only map differs only where a voxel held 3 or
more points in a frame: its mean was summed in another order, a float32 rounding.

Kernels are compiled on first use and cached on disk (``cache=True``: next to this file, or in
numba's user-wide cache folder when the package folder is read-only; when neither is writable
they are compiled in memory, with a warning). :func:`compile_kernels` compiles or loads them
explicitly, so that benchmarks and latency-sensitive callers keep it out of their timed loop.
"""

import warnings

import numba
import numpy as np


def _jit(**options):
    """``numba.njit(cache=True, nogil=True)``, in memory only when no cache folder is writable.

    numba caches next to the source file, else in its user-wide cache folder; when neither can
    be written it raises at decoration, which would make this module fail to import.
    """

    def decorate(function):
        try:
            return numba.njit(cache=True, nogil=True, **options)(function)
        except RuntimeError as error:
            warnings.warn(
                f"numba cannot cache {function.__name__} on disk ({error}); it is compiled in "
                "memory in every process",
                RuntimeWarning,
                stacklevel=2,
            )
            return numba.njit(nogil=True, **options)(function)

    return decorate


@_jit(inline="always")
def _voxelize_row(
    depth, row_terms, column_terms, offsets, limits, shape, min_depth_m, max_depth_m, v, row_keys
):
    """Writes the voxel key of each pixel of image row v into ``row_keys``, -1 where none.

    Branch-free per pixel (the tests combine into one select), so the loop does not pay a
    mispredicted branch at every edge between returns and no returns or box and outside.
    """
    row_0, row_1, row_2 = row_terms[0, v], row_terms[1, v], row_terms[2, v]
    for u in range(depth.shape[1]):
        d = depth[v, u]
        q0 = (row_0 + column_terms[0, u]) * d + offsets[0]
        q1 = (row_1 + column_terms[1, u]) * d + offsets[1]
        q2 = (row_2 + column_terms[2, u]) * d + offsets[2]
        # NaN fails every comparison; inf fails the upper depth bound.
        valid = (
            (d > min_depth_m)
            & (d <= max_depth_m)
            & (q0 >= 0)
            & (q0 < limits[0])
            & (q1 >= 0)
            & (q1 < limits[1])
            & (q2 >= 0)
            & (q2 < limits[2])
        )
        # 0 <= q < size / voxel <= n, so the truncation is the voxel index, at most n - 1.
        # Invalid pixels select 0 before the conversion is used (a NaN never reaches it).
        i0 = np.int64(q0) if valid else 0
        i1 = np.int64(q1) if valid else 0
        i2 = np.int64(q2) if valid else 0
        row_keys[u] = (i0 * shape[1] + i1) * shape[2] + i2 if valid else -1


@_jit()
def voxelize_depth_image(
    depth, row_terms, column_terms, offsets, limits, shape, min_depth_m, max_depth_m
):
    """Flat pixel indices of the returns inside the clip box and their voxel keys.

    Pixel ``(v, u)`` with depth ``d`` has voxel coordinates
    ``q[a] = (row_terms[a, v] + column_terms[a, u]) * d + offsets[a]`` along box axis a; it is in
    the box when ``0 <= q[a] < limits[a]`` on every axis, and its key is the C-order flat index
    of ``floor(q)`` over ``shape``.

    Args:
        depth: (H, W) float32 z-depth in meters.
        row_terms: (3, H) float32 per-row part of the scaled ray.
        column_terms: (3, W) float32 per-column part.
        offsets: (3,) float32 box-corner offset in voxels.
        limits: (3,) float32 box size in voxels.
        shape: (3,) int64 grid shape.
        min_depth_m: float32; returns at or below it are ignored.
        max_depth_m: float32; returns above it are ignored.

    Returns:
        ``(pixel_indices, keys)``: (P,) int64 each, in pixel order.
    """
    height, width = depth.shape
    pixel_indices = np.empty(height * width, dtype=np.int64)
    keys = np.empty(height * width, dtype=np.int64)
    row_keys = np.empty(width, dtype=np.int64)
    count = 0
    for v in range(height):
        _voxelize_row(
            depth, row_terms, column_terms, offsets, limits, shape, min_depth_m, max_depth_m, v,
            row_keys,
        )
        for u in range(width):
            if row_keys[u] >= 0:
                keys[count] = row_keys[u]
                pixel_indices[count] = v * width + u
                count += 1
    return pixel_indices[:count].copy(), keys[:count].copy()


@_jit()
def sum_label_probability_by_voxel(
    depth,
    row_terms,
    column_terms,
    offsets,
    limits,
    shape,
    min_depth_m,
    max_depth_m,
    probability_image,
    label,
    slot_of_voxel,
):
    """:func:`voxelize_depth_image`, :func:`group_points_by_voxel` and
    :func:`sum_label_probability` in one pass over the image, for a single label.

    Args:
        depth, row_terms, column_terms, offsets, limits, shape, min_depth_m, max_depth_m: As
            for :func:`voxelize_depth_image`.
        probability_image: (H, W, N) float32.
        label: The label whose probability is summed.
        slot_of_voxel: As for :func:`group_points_by_voxel`.

    Returns:
        ``(num_points, slot_voxels, sums, slot_counts)``: the returns in the box, then (U,)
        int64 voxels, (U, 1) float32 sums in pixel order and (U,) int32 counts, the voxels in
        order of their first pixel.
    """
    height, width = depth.shape
    capacity = height * width
    slot_voxels = np.empty(capacity, dtype=np.int64)
    sums = np.empty((capacity, 1), dtype=np.float32)
    slot_counts = np.empty(capacity, dtype=np.int32)
    row_keys = np.empty(width, dtype=np.int64)
    num_slots = 0
    num_points = 0
    for v in range(height):
        _voxelize_row(
            depth, row_terms, column_terms, offsets, limits, shape, min_depth_m, max_depth_m, v,
            row_keys,
        )
        previous_voxel = -1
        slot = 0
        for u in range(width):
            voxel = row_keys[u]
            if voxel < 0:
                continue
            num_points += 1
            # Neighboring pixels often share a voxel: skip the scratch lookup for repeats.
            if voxel != previous_voxel:
                slot = slot_of_voxel[voxel] - 1
                if slot < 0:
                    slot = num_slots
                    num_slots += 1
                    slot_of_voxel[voxel] = num_slots
                    slot_voxels[slot] = voxel
                    sums[slot, 0] = 0.0
                    slot_counts[slot] = 0
                previous_voxel = voxel
            sums[slot, 0] += probability_image[v, u, label]
            slot_counts[slot] += 1
    for slot in range(num_slots):
        slot_of_voxel[slot_voxels[slot]] = 0
    return (
        num_points,
        slot_voxels[:num_slots].copy(),
        sums[:num_slots].copy(),
        slot_counts[:num_slots].copy(),
    )


@_jit()
def group_points_by_voxel(keys, slot_of_voxel):
    """Numbers the distinct voxels of the points in order of first appearance.

    Args:
        keys: (P,) int64 flat voxel index of each point.
        slot_of_voxel: (V,) int32 scratch, all 0 on entry and on return (slot + 1 of each voxel
            while the call runs). Dense, so that the lookups follow the points' own memory
            locality (neighboring pixels fall in neighboring voxels), where a hash table
            would scatter them.

    Returns:
        ``(point_slots, slot_voxels, slot_counts)``: (P,) int32 slot of each point, (U,) int64
        voxel of each slot and (U,) int32 points of each slot.
    """
    num_points = keys.size
    point_slots = np.empty(num_points, dtype=np.int32)
    slot_voxels = np.empty(num_points, dtype=np.int64)
    slot_counts = np.empty(num_points, dtype=np.int32)
    num_slots = 0
    for i in range(num_points):
        voxel = keys[i]
        slot = slot_of_voxel[voxel] - 1
        if slot < 0:
            slot = num_slots
            num_slots += 1
            slot_of_voxel[voxel] = num_slots
            slot_voxels[slot] = voxel
            slot_counts[slot] = 0
        point_slots[i] = slot
        slot_counts[slot] += 1
    for slot in range(num_slots):
        slot_of_voxel[slot_voxels[slot]] = 0
    return point_slots, slot_voxels[:num_slots].copy(), slot_counts[:num_slots].copy()


@_jit()
def sum_label_probability(point_slots, rows, probability_rows, label, num_slots):
    """(U, 1) float32 sum of ``probability_rows[rows[i], label]`` over each slot's points.

    Sums run in point order from 0, in float32.
    """
    sums = np.zeros((num_slots, 1), dtype=np.float32)
    for i in range(point_slots.size):
        sums[point_slots[i], 0] += probability_rows[rows[i], label]
    return sums


@_jit()
def sum_probability_rows(point_slots, rows, probability_rows, num_slots):
    """(U, N) float32 sum of ``probability_rows[rows[i]]`` over each slot's points.

    Sums run in point order from 0, in float32: the order and precision of the CSR product
    ``selector @ probability_rows`` this replaces, so the sums are the same to the bit.
    """
    num_labels = probability_rows.shape[1]
    sums = np.zeros((num_slots, num_labels), dtype=np.float32)
    for i in range(point_slots.size):
        slot = point_slots[i]
        row = rows[i]
        for label in range(num_labels):
            sums[slot, label] += probability_rows[row, label]
    return sums


@_jit()
def apply_hit_log_odds(
    voxels,
    delta,
    base_log_odds,
    miss_shift,
    has_misses,
    hit_count,
    count_hits,
    log_odds_min,
    log_odds_max,
):
    """``l[voxels] = clip(l[voxels] + delta)``, the hit update, in place and in float32.

    The map's storage (see ``LabelOccupancyMap``): when the map has misses, the voxel's shift is
    folded in first, ``l = max(base + shift, lo)``, and reset to 0; then
    ``base = clip(l + delta, lo, hi)``, the operations of ``LabelOccupancyMap.add_hit_log_odds``
    in the same order.

    Args:
        voxels: (U,) unique int64 flat voxel indices.
        delta: (U, C) float32 log-odds increments.
        base_log_odds: (V, C) float32.
        miss_shift: (V,) float32; only read and written when ``has_misses``.
        has_misses: Whether the map ever carved.
        hit_count: (V,) uint16 saturating counter, incremented when ``count_hits``.
        count_hits: Whether to count.
        log_odds_min: float32 lower clamp.
        log_odds_max: float32 upper clamp.
    """
    num_channels = delta.shape[1]
    count_max = np.uint16(65535)
    for slot in range(voxels.size):
        voxel = voxels[slot]
        if has_misses:
            shift = miss_shift[voxel]
            for c in range(num_channels):
                value = max(base_log_odds[voxel, c] + shift, log_odds_min) + delta[slot, c]
                base_log_odds[voxel, c] = min(max(value, log_odds_min), log_odds_max)
            if shift != 0:
                miss_shift[voxel] = np.float32(0.0)
        else:
            for c in range(num_channels):
                value = base_log_odds[voxel, c] + delta[slot, c]
                base_log_odds[voxel, c] = min(max(value, log_odds_min), log_odds_max)
        if count_hits and hit_count[voxel] < count_max:
            hit_count[voxel] += np.uint16(1)


def compile_kernels() -> None:
    """Compiles (or loads from the disk cache) every kernel for the argument types in use.

    Idempotent and cheap after the first call; call it before a timed loop.
    """
    depth = np.full((2, 2), 0.5, dtype=np.float32)
    terms = np.zeros((3, 2), dtype=np.float32)
    vector = np.ones(3, dtype=np.float32)
    arguments = (terms, terms, vector, vector, np.ones(3, dtype=np.int64))
    limits_m = (np.float32(0.0), np.float32(1.0))
    voxelize_depth_image(depth, *arguments, *limits_m)
    sum_label_probability_by_voxel(
        depth, *arguments, *limits_m, np.full((2, 2, 2), 0.5, dtype=np.float32), 1,
        np.zeros(1, dtype=np.int32),
    )
    keys = np.zeros(1, dtype=np.int64)
    point_slots, voxels, _ = group_points_by_voxel(keys, np.zeros(1, dtype=np.int32))
    probability_rows = np.full((1, 2), 0.5, dtype=np.float32)
    sum_label_probability(point_slots, keys, probability_rows, 1, 1)
    delta = sum_probability_rows(point_slots, keys, probability_rows, 1)
    apply_hit_log_odds(
        voxels,
        delta,
        np.zeros((1, 2), dtype=np.float32),
        np.zeros(1, dtype=np.float32),
        True,
        np.zeros(1, dtype=np.uint16),
        True,
        np.float32(-2.0),
        np.float32(3.5),
    )
