"""Compiled (numba) kernels of the label map's hit integration.

The numpy version of the hits sorted the frame's (voxel key, payload) pairs and reduced the runs
(``np.sort`` + ``np.add.reduceat``, or a sparse product for 40 labels) and scattered the result.
These kernels do the same in loops, with the same float32 operations in the same order (the same
map values to the bit, tested); the carving pass is in :mod:`._carve_kernel`.

* :func:`sum_probabilities_by_voxel`: one pass over the image from depth pixels to per-voxel
  probability sums and point counts, for one label or for every label (no per-point arrays in
  between): each pixel's voxel key with the numpy version's float32 arithmetic term for term,
  branch-free per pixel, then its voxel's slot (numbered in order of first appearance, through a
  dense (V,) int32 scratch owned by the map, whose lookups follow the points' own locality; a
  hash table sized to the frame was slower), then the sums in float32 in pixel order, eight
  labels per vector add (each lane the same IEEE addition as the scalar loop, which the compiler
  left scalar: it could not rule out that the sums alias the image).
* Slots are stamps: the scratch holds ``slot_base + slot + 1`` for a voxel of the current frame,
  and any value ``<= slot_base`` means "not in this frame". The map raises the base by the
  frame's slot count afterwards (``LabelOccupancyMap.retire_slots``), so no pass clears the
  scratch (at 1 mm that was one more cache miss per hit voxel, 1 ms a frame), and carving tells
  this frame's hit voxels by ``> slot_base``.
* :func:`group_points_by_voxel`, :func:`sum_label_probability` / :func:`sum_probability_rows`:
  the same grouping and sums for points already registered (``integrate_points``).
* :func:`mean_probability_odds`: each sum's mean, clamped, as the odds ``p / (1 - p)``, in place;
  the log of the odds stays in numpy (a SIMD log, several times faster than a scalar log per
  voxel, and the one the values were always computed with).
* :func:`apply_hit_log_odds`: the clamped update of each hit voxel, once, in the order of
  ``LabelOccupancyMap.add_hit_log_odds``.

Where the profile of ``bench/map_benchmark.py`` pointed (thread CPU per frame, the machine
loaded, old against new interleaved in one process): at 5 mm with 40 labels the numpy carving took
7.5 ms, the compiled one 1.5 ms; the hits 9.8 ms as three passes with per-point arrays, 6.0 ms in
one with the probability rows prefetched (:data:`PREFETCH_PIXELS_AHEAD`), 5.3 to 5.6 ms with the
vector adds, against 3.2 to 4 ms for merely streaming the 49 MB probability image through the
core, the floor of a 40-label frame. At 1 mm (target only) the scratch lookups are cache misses,
one per pixel: prefetching them along the row (:data:`PREFETCH_SLOTS_AHEAD`) and the stamps took
the frame from 13 to 10 ms. Tried and not faster: leaving out the log of the channels an update
pushes against their clamp (the test needs each hit voxel's row read once more, and the rows'
cache misses, not the log, are the update's cost: 2.1 against 1.9 ms at 5 mm), and prefetching
a new slot's log-odds line during the sums (evicted again before the update reads it).
Float16 or int8 log-odds would change the map's values and were not taken.

Against the numpy version, a target-only map differs only where a voxel held 3 or more points in a
frame: its mean was summed in another order, a float32 rounding.

Kernels are compiled on first use and cached on disk (``cache=True``: next to this file, or in
numba's user-wide cache folder when the package folder is read-only; when neither is writable
they are compiled in memory, with a warning). :func:`compile_kernels` compiles or loads them
explicitly, so that benchmarks and latency-sensitive callers keep it out of their timed loop.
"""

import numba
import numpy as np
from llvmlite import ir
from numba.extending import intrinsic

from shelfpick.perception._carve_kernel import compile_carve_kernel
from shelfpick.perception._kernel_support import jit as _jit
from shelfpick.perception._kernel_support import prefetch as _prefetch
from shelfpick.perception._kernel_support import prefetch_span as _prefetch_span

# How far ahead of the pixel being summed its probability rows are prefetched: 16 pixels (2.5 KB
# of 40 float32 labels). The hardware's stream prefetcher stops at every 4 KB page, where the
# pass otherwise waits on memory: measured, the 40-label pass took 7.3 ms without and 5.8 ms
# with it (the image is 49 MB, read once); 8 to 24 pixels ahead did about as well.
PREFETCH_PIXELS_AHEAD = 16
# How far ahead the hit update prefetches the rows it will update: its voxels come in pixel
# order, scattered over the grid's arrays (5 mm, 40 labels: 1.4 ms without, 1.1 ms with 16; 32
# did as well, and slightly better at 1 mm).
PREFETCH_VOXELS_AHEAD = 32
# How far along an image row the slot scratch entries of its voxels are prefetched (16 to 64 did
# about as well at 1 mm).
PREFETCH_SLOTS_AHEAD = 32
# Labels per vector add in the sums.
_LANES = 8


@intrinsic
def _add_lanes(typing_context, target, target_index, source, source_index):
    """``target[t : t + 8] += source[s : s + 8]`` on C-contiguous 1-D float32 arrays, as one
    8-lane vector add: per lane the IEEE float32 addition of the scalar statement."""
    signature = numba.types.void(target, target_index, source, source_index)

    def codegen(context, builder, signature, arguments):
        vector = ir.VectorType(ir.FloatType(), _LANES).as_pointer()
        pointers = []
        for array_type, array, index in zip(
            signature.args[::2], arguments[::2], arguments[1::2], strict=True
        ):
            data = context.make_array(array_type)(context, builder, array).data
            pointers.append(builder.bitcast(builder.gep(data, [index]), vector))
        total = builder.fadd(builder.load(pointers[0], align=4), builder.load(pointers[1], align=4))
        builder.store(total, pointers[0], align=4)
        return context.get_dummy_value()

    return signature, codegen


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


@_jit(inline="always")
def _add_row(sums, sums_start, image, image_start, count):
    """``sums[s : s + count] += image[i : i + count]``, in lanes of 8 then one at a time."""
    whole = count - count % _LANES
    for c in range(0, whole, _LANES):
        _add_lanes(sums, sums_start + c, image, image_start + c)
    for c in range(whole, count):
        sums[sums_start + c] += image[image_start + c]


@_jit()
def sum_probabilities_by_voxel(
    depth, row_terms, column_terms, offsets, limits, shape, min_depth_m, max_depth_m,
    probability_image, label, slot_of_voxel, slot_base, slot_voxels, slot_counts, sums,
):
    """Per-voxel probability sums and point counts of one frame, in one pass over the image.

    Pixel ``(v, u)`` with depth ``d`` has voxel coordinates
    ``q[a] = (row_terms[a, v] + column_terms[a, u]) * d + offsets[a]`` along box axis a; it is a
    return in the box when ``min_depth_m < d <= max_depth_m`` and ``0 <= q[a] < limits[a]`` on
    every axis, and its voxel is the C-order flat index of ``floor(q)`` over ``shape``. The
    voxels get slots in order of their first pixel; each slot sums its pixels' probabilities from
    0 in float32 in pixel order.

    Args:
        depth: (H, W) float32 z-depth in meters (NaN and inf are never returns).
        row_terms, column_terms: (3, H) and (3, W) float32 per-row and per-column parts of the
            scaled ray.
        offsets, limits: (3,) float32 box-corner offset and box size, in voxels.
        shape: (3,) int64 grid shape.
        min_depth_m, max_depth_m: float32 bounds of a return, ``(min, max]``.
        probability_image: (H, W, N) float32, C-contiguous.
        label: The label whose probability is summed, or -1 for all N (``sums`` (.., N)).
        slot_of_voxel: (V,) int32 stamps, all ``<= slot_base`` on entry; ``slot_base + slot +
            1`` at each hit voxel on return.
        slot_base: The stamp base (int64; see the module docstring).
        slot_voxels, slot_counts, sums: (H W,) int64, (H W,) int32 and (H W, 1 or N) float32
            C-contiguous outputs: each slot's voxel, points and sums.

    Returns:
        ``(num_points, num_slots)``: the returns in the box, and the hit voxels (the outputs'
        first rows).
    """
    height, width = depth.shape
    num_labels = probability_image.shape[2]
    flat_image = probability_image.reshape(-1)
    flat_sums = sums.reshape(-1)
    # Prefetched ahead: from a pixel's first read, the span of its reads (a float, or the row).
    first_read, read_span = (label, 1) if label >= 0 else (0, num_labels)
    row_width = 1 if label >= 0 else num_labels
    ahead = PREFETCH_PIXELS_AHEAD * num_labels
    last_prefetched = flat_image.size - ahead - num_labels
    row_keys = np.empty(width, dtype=np.int64)
    num_slots = num_points = 0
    for v in range(height):
        _voxelize_row(
            depth, row_terms, column_terms, offsets, limits, shape, min_depth_m, max_depth_m, v,
            row_keys,
        )
        previous_voxel = -1
        slot = 0
        for u in range(width):
            pixel_start = (v * width + u) * num_labels
            if pixel_start <= last_prefetched:
                _prefetch_span(flat_image, pixel_start + ahead + first_read, read_span)
            # The scratch entries of the row's coming voxels, whose keys are known: at small
            # voxels nearly every pixel is in another voxel and its lookup a cache miss.
            if u + PREFETCH_SLOTS_AHEAD < width and row_keys[u + PREFETCH_SLOTS_AHEAD] >= 0:
                _prefetch(slot_of_voxel, row_keys[u + PREFETCH_SLOTS_AHEAD])
            voxel = row_keys[u]
            if voxel < 0:
                continue
            num_points += 1
            # Neighboring pixels often share a voxel: skip the scratch lookup for repeats.
            if voxel != previous_voxel:
                slot = slot_of_voxel[voxel] - slot_base - 1
                if slot < 0:
                    slot = num_slots
                    num_slots += 1
                    slot_of_voxel[voxel] = slot_base + num_slots
                    slot_voxels[slot] = voxel
                    slot_counts[slot] = 0
                    flat_sums[slot * row_width : (slot + 1) * row_width] = 0.0
                previous_voxel = voxel
            slot_counts[slot] += 1
            if label >= 0:
                flat_sums[slot] += flat_image[pixel_start + label]
            else:
                _add_row(flat_sums, slot * num_labels, flat_image, pixel_start, num_labels)
    return num_points, num_slots


@_jit()
def group_points_by_voxel(keys, slot_of_voxel, slot_base):
    """Numbers the distinct voxels of the points in order of first appearance.

    Args:
        keys: (P,) int64 flat voxel index of each point.
        slot_of_voxel: (V,) int32 stamps as for :func:`sum_probabilities_by_voxel`, all
            ``<= slot_base`` on entry, ``slot_base + slot + 1`` at each voxel on return. Dense,
            so that the lookups follow the points' own memory locality (neighboring pixels fall
            in neighboring voxels), where a hash table would scatter them.
        slot_base: The stamp base.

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
        slot = slot_of_voxel[voxel] - slot_base - 1
        if slot < 0:
            slot = num_slots
            num_slots += 1
            slot_of_voxel[voxel] = slot_base + num_slots
            slot_voxels[slot] = voxel
            slot_counts[slot] = 0
        point_slots[i] = slot
        slot_counts[slot] += 1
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


@_jit(inline="always")
def _clamped_mean(total, count, low, high):
    """``clip(total / count, low, high)`` in float32, NaN kept (as ``np.clip``)."""
    p = total / count
    p = low if p < low else p
    return high if p > high else p


@_jit()
def mean_probability_odds(sums, counts, low, high):
    """``p / (1 - p)`` of ``p = clip(sums / counts, low, high)``, in place of ``sums``, in float32.

    The operations of the numpy version (``sums /= counts``, ``np.clip``, ``1 - p``, divide),
    one element at a time. NaN propagates, as through ``np.clip``.

    Args:
        sums: (U, C) float32 per-voxel probability sums; the odds on return.
        counts: (U,) int32 points per voxel (> 0).
        low: float32 lower clamp of the mean.
        high: float32 upper clamp.
    """
    one = np.float32(1.0)
    for slot in range(sums.shape[0]):
        count = np.float32(counts[slot])
        for c in range(sums.shape[1]):
            p = _clamped_mean(sums[slot, c], count, low, high)
            sums[slot, c] = p / (one - p)


@_jit()
def apply_hit_log_odds(
    voxels,
    delta,
    base_log_odds,
    miss_shift,
    has_misses,
    hit_count,
    count_hits,
    observed,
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
        observed: (V,) bool, set on every voxel of ``voxels``.
        log_odds_min: float32 lower clamp.
        log_odds_max: float32 upper clamp.
    """
    num_channels = delta.shape[1]
    flat_log_odds = base_log_odds.reshape(-1)
    for slot in range(voxels.size):
        if slot + PREFETCH_VOXELS_AHEAD < voxels.size:
            ahead = voxels[slot + PREFETCH_VOXELS_AHEAD]
            _prefetch_span(flat_log_odds, ahead * num_channels, num_channels)
            _prefetch(observed, ahead)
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
        if count_hits and hit_count[voxel] < np.uint16(65535):
            hit_count[voxel] += np.uint16(1)
        observed[voxel] = True


def compile_kernels() -> None:
    """Compiles (or loads from the disk cache) every kernel for the argument types in use.

    Idempotent and cheap after the first call; call it before a timed loop.
    """
    depth = np.full((2, 2), 0.5, dtype=np.float32)
    terms = np.zeros((3, 2), dtype=np.float32)
    vector = np.ones(3, dtype=np.float32)
    arguments = (terms, terms, vector, vector, np.ones(3, dtype=np.int64))
    limits_m = (np.float32(0.0), np.float32(1.0))
    scratch = np.zeros(1, dtype=np.int32)
    outputs = (np.zeros(4, dtype=np.int64), np.zeros(4, dtype=np.int32))
    low, high = np.float32(0.0), np.float32(1.0)
    log_odds_limits = (np.float32(-2.0), np.float32(3.5))
    for label, channels in ((1, 1), (-1, 2)):
        sums = np.zeros((4, channels), dtype=np.float32)
        sum_probabilities_by_voxel(
            depth, *arguments, *limits_m, np.full((2, 2, 2), 0.5, dtype=np.float32), label,
            scratch, 0, *outputs, sums,
        )
        mean_probability_odds(sums, outputs[1], low, high)
    map_arrays = (
        np.zeros((1, 2), dtype=np.float32), np.zeros(1, dtype=np.float32), True,
        np.zeros(1, dtype=np.uint16), True, np.zeros(1, dtype=bool),
    )
    keys = np.zeros(1, dtype=np.int64)
    point_slots, voxels, _ = group_points_by_voxel(keys, scratch, 0)
    probability_rows = np.full((1, 2), 0.5, dtype=np.float32)
    sum_label_probability(point_slots, keys, probability_rows, 1, 1)
    delta = sum_probability_rows(point_slots, keys, probability_rows, 1)
    apply_hit_log_odds(voxels, delta, *map_arrays, *log_odds_limits)
    compile_carve_kernel()
