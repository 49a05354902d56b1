"""Compiled (numba) kernels of the label map's integration: the hits and the carving.

The numpy version of the hits sorted the frame's (voxel key, payload) pairs and reduced the runs
(``np.sort`` + ``np.add.reduceat``, or a sparse product for 40 labels) and scattered the result,
and carved with a dozen whole-grid numpy passes. These kernels do the same in loops, with the
same float32 operations in the same order (the same map values to the bit, tested):

* :func:`sum_probabilities_by_voxel`: one pass over the image from depth pixels to per-voxel
  probability sums and point counts, for one label or for every label (no per-point arrays in
  between): each pixel's voxel key with the numpy version's float32 arithmetic term for term,
  branch-free per pixel, then its voxel's slot (numbered in order of first appearance, through a
  dense (V,) int32 scratch owned by the map, whose lookups follow the points' own locality; a
  hash table sized to the frame was slower), then the sums in float32 in pixel order. It leaves
  the slots in the scratch, so that carving can tell this frame's hit voxels;
  :func:`release_slots` clears them.
* :func:`group_points_by_voxel`, :func:`sum_label_probability` / :func:`sum_probability_rows`:
  the same grouping and sums for points already registered (``integrate_points``).
* :func:`mean_probability_odds`: each sum's mean, clamped, as the odds ``p / (1 - p)``, in place;
  the log of the odds stays in numpy (a SIMD log, several times faster than a scalar log per
  voxel, and the one the values were always computed with).
* :func:`apply_hit_log_odds`: the clamped update of each hit voxel, once, in the order of
  ``LabelOccupancyMap.add_hit_log_odds``.
* :func:`carve_free_voxels`: the projective free-space pass over every voxel of the clip box
  and the miss update of the free ones, one column of voxels at a time: first each voxel's pixel,
  by arithmetic alone (the compiler runs it on vectors), then the depth comparisons and updates
  (the numpy passes wrote and re-read a dozen whole-grid arrays).

Where the profile of ``bench/map_benchmark.py`` pointed (5 mm, 40 labels; thread CPU per frame,
the machine loaded): the numpy carving took 7.5 ms, this kernel 2.6 ms as one branchy loop and
1.5 ms in two; the hits 9.8 ms as three passes with per-point arrays, 9.2 ms in one, 6.0 ms with
the probability rows prefetched (:data:`PREFETCH_PIXELS_AHEAD`), against 4.6 ms for merely
streaming the 49 MB probability image through the core, the floor of a 40-label frame. Float16 or
int8 log-odds would change the map's values and were not taken.

Against the numpy version, a target-only map differs only where a voxel held 3 or more points in a
frame: its mean was summed in another order, a float32 rounding.

Kernels are compiled on first use and cached on disk (``cache=True``: next to this file, or in
numba's user-wide cache folder when the package folder is read-only; when neither is writable
they are compiled in memory, with a warning). :func:`compile_kernels` compiles or loads them
explicitly, so that benchmarks and latency-sensitive callers keep it out of their timed loop.
"""

import warnings

import numba
import numpy as np
from llvmlite import ir
from numba.extending import intrinsic

# How far ahead of the pixel being summed its probability rows are prefetched: 16 pixels (2.5 KB
# of 40 float32 labels). The hardware's stream prefetcher stops at every 4 KB page, where the
# pass otherwise waits on memory: measured, the 40-label pass took 7.3 ms without and 5.8 ms
# with it (the image is 49 MB, read once); 8 to 24 pixels ahead did about as well.
PREFETCH_PIXELS_AHEAD = 16
# How far ahead the hit update prefetches the rows it will update: its voxels come in pixel
# order, scattered over the grid's arrays (5 mm, 40 labels: 1.4 ms without, 1.1 ms with).
PREFETCH_VOXELS_AHEAD = 16


def _jit(**options):
    """``numba.njit(cache=True, nogil=True)``, in memory only when no cache folder is writable.

    numba caches next to the source file, else in its user-wide cache folder; when neither can
    be written it raises at decoration, which would make this module fail to import. Division
    follows numpy's error model (IEEE results, no zero check in the loops), as the numpy code
    the kernels replaced did.
    """
    options.setdefault("error_model", "numpy")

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


@intrinsic
def _prefetch(typing_context, array, index):
    """Hints the CPU to fetch the cache line of ``array.flat[index]`` (LLVM's ``prefetch``, for
    reading, into every cache level). A hint only: it changes no value, and an index past the
    end must not be passed (the address would be formed, not read)."""
    signature = numba.types.void(array, index)

    def codegen(context, builder, signature, arguments):
        data = context.make_array(signature.args[0])(context, builder, arguments[0]).data
        byte_pointer = ir.IntType(8).as_pointer()
        int32 = ir.IntType(32)
        function = builder.module.declare_intrinsic(
            "llvm.prefetch", fnty=ir.FunctionType(ir.VoidType(), [byte_pointer] + [int32] * 3)
        )
        address = builder.bitcast(builder.gep(data, [arguments[1]]), byte_pointer)
        # (address, read, highest locality, data cache)
        builder.call(
            function, [address, ir.Constant(int32, 0), ir.Constant(int32, 3), ir.Constant(int32, 1)]
        )
        return context.get_dummy_value()

    return signature, codegen


@_jit(inline="always")
def _prefetch_span(array, start, span):
    """Prefetches the cache lines of ``array.flat[start : start + span]`` (float32: 16 a line)."""
    for offset in range(0, span, 16):
        _prefetch(array, start + offset)
    _prefetch(array, start + span - 1)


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
def sum_probabilities_by_voxel(
    depth, row_terms, column_terms, offsets, limits, shape, min_depth_m, max_depth_m,
    probability_image, label, slot_of_voxel, slot_voxels, slot_counts, sums,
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
        probability_image: (H, W, N) float32.
        label: The label whose probability is summed, or -1 for all N (``sums`` (.., N)).
        slot_of_voxel: (V,) int32, all 0 on entry; holds slot + 1 of each hit voxel on return
            (clear it with :func:`release_slots`).
        slot_voxels, slot_counts, sums: (H W,) int64, (H W,) int32 and (H W, 1 or N) float32
            outputs: each slot's voxel, points and sums.

    Returns:
        ``(num_points, num_slots)``: the returns in the box, and the hit voxels (the outputs'
        first rows).
    """
    height, width = depth.shape
    num_labels = probability_image.shape[2]
    flat_image = probability_image.reshape(-1)
    # Prefetched ahead: from a pixel's first read, the span of its reads (a float, or the row).
    first_read, read_span = (label, 1) if label >= 0 else (0, num_labels)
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
                    slot_counts[slot] = 0
                    sums[slot, :] = 0.0
                previous_voxel = voxel
            slot_counts[slot] += 1
            if label >= 0:
                sums[slot, 0] += probability_image[v, u, label]
            else:
                for c in range(num_labels):
                    sums[slot, c] += probability_image[v, u, c]
    return num_points, num_slots


@_jit()
def release_slots(slot_of_voxel, voxels):
    """Clears the slots that :func:`sum_probabilities_by_voxel` left for ``voxels``."""
    for voxel in voxels:
        slot_of_voxel[voxel] = 0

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
            p = sums[slot, c] / count
            p = low if p < low else p
            p = high if p > high else p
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
    count_max = np.uint16(65535)
    flat_log_odds = base_log_odds.reshape(-1)
    for slot in range(voxels.size):
        if slot + PREFETCH_VOXELS_AHEAD < voxels.size:
            ahead = voxels[slot + PREFETCH_VOXELS_AHEAD] * num_channels
            _prefetch_span(flat_log_odds, ahead, num_channels)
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
        observed[voxel] = True


@_jit(inline="always")
def _column_pixels(x_ij, y_ij, z_ij, terms_k, camera, image_size, pixels):
    """The pixel of each voxel of a column (-1 out of view), for :func:`carve_free_voxels`.

    Arithmetic only, no memory reads and no branches: the compiler runs it on vectors.
    """
    one = np.float32(1.0)
    min_z = np.float32(1e-6)
    width, height = np.float32(image_size[0]), np.float32(image_size[1])
    for k in range(pixels.size):
        z = z_ij + terms_k[2, k]
        inverse_z = one / z
        u = (terms_k[0, k] + x_ij) * inverse_z
        u = u * camera[0] + camera[2]
        v = (terms_k[1, k] + y_ij) * inverse_z
        v = v * camera[1] + camera[3]
        # int(u) - 1 is in [0, width) exactly when 1 <= u < width + 1 (NaN fails).
        in_view = (z > min_z) & (u >= one) & (u < width + one) & (v >= one) & (v < height + one)
        # Out of view the conversions are discarded (they may be of NaN or inf).
        column = np.int64(u) if in_view else 1
        row = np.int64(v) if in_view else 1
        pixels[k] = (row - 1) * image_size[0] + (column - 1) if in_view else -1


@_jit()
def carve_free_voxels(
    axis_terms,
    camera,
    image_size,
    depth_flat,
    depth_limits,
    margin_m,
    slot_of_voxel,
    miss_shift,
    log_odds_miss,
    shift_floor,
    miss_count,
    observed,
):
    """The projective carving pass: misses every voxel seen in front of a return; returns their
    count.

    Voxel ``(i, j, k)``'s center in the camera frame is, per coordinate ``a``,
    ``(axis_terms[0][a, i] + axis_terms[1][a, j]) + axis_terms[2][a, k]`` in float32. It projects
    to the nearest pixel ``(int(y / z * fy + cy + 1.5) - 1, int(x / z * fx + cx + 1.5) - 1)`` (the
    truncation is the floor for every pixel in view); it is free when ``z > 1e-6``, the pixel is
    in the image and holds a return (finite, in ``(min, max]``), and ``z < depth - margin_m``. A
    free voxel that holds a return in this frame (a slot in ``slot_of_voxel``) is not carved:
    occupied wins. A carved voxel gets ``shift = max(shift + log_odds_miss, shift_floor)``, its
    saturating ``miss_count`` + 1 and ``observed``. The numpy passes this replaced did the same
    float32 operations in the same order, and chose the same voxels.

    Args:
        axis_terms: ((3, nx), (3, ny), (3, nz)) float32: each grid axis' term of the centers.
        camera: (4,) float32 ``(fx, fy, cx + 1.5, cy + 1.5)``.
        image_size: (2,) int64 ``(width, height)``.
        depth_flat: (H W,) float32 z-depth per pixel.
        depth_limits: (2,) float32 ``(min_depth_m, max_depth_m)`` of a return.
        margin_m: float32 carving margin.
        slot_of_voxel: (V,) int32, nonzero at this frame's hit voxels.
        miss_shift: (V,) float32.
        log_odds_miss: float32 ``logit(p_miss)``.
        shift_floor: float32 ``logit(p_min) - logit(p_max)``.
        miss_count: (V,) uint16.
        observed: (V,) bool.
    """
    terms_i, terms_j, terms_k = axis_terms
    min_depth_m, max_depth_m = depth_limits[0], depth_limits[1]
    infinity = np.float32(np.inf)
    count_max = np.uint16(65535)
    nj, nk = terms_j.shape[1], terms_k.shape[1]
    pixels = np.empty(nk, dtype=np.int64)
    carved = 0
    for i in range(terms_i.shape[1]):
        for j in range(nj):
            x_ij = terms_i[0, i] + terms_j[0, j]
            y_ij = terms_i[1, i] + terms_j[1, j]
            z_ij = terms_i[2, i] + terms_j[2, j]
            _column_pixels(x_ij, y_ij, z_ij, terms_k, camera, image_size, pixels)
            voxel = (i * nj + j) * nk
            for k in range(nk):
                if pixels[k] < 0:
                    continue
                measured = depth_flat[pixels[k]]
                # NaN fails every comparison.
                if not (measured > min_depth_m and measured <= max_depth_m and measured < infinity):
                    continue
                voxel_k = voxel + k
                z = z_ij + terms_k[2, k]
                if z < measured - margin_m and slot_of_voxel[voxel_k] == 0:
                    miss_shift[voxel_k] = max(miss_shift[voxel_k] + log_odds_miss, shift_floor)
                    if miss_count[voxel_k] < count_max:
                        miss_count[voxel_k] += np.uint16(1)
                    observed[voxel_k] = True
                    carved += 1
    return carved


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
    for label, channels in ((1, 1), (-1, 2)):
        sums = np.zeros((4, channels), dtype=np.float32)
        sum_probabilities_by_voxel(
            depth, *arguments, *limits_m, np.full((2, 2, 2), 0.5, dtype=np.float32), label,
            scratch, *outputs, sums,
        )
        mean_probability_odds(sums, outputs[1], np.float32(0.0), np.float32(1.0))
    release_slots(scratch, outputs[0][:1])
    keys = np.zeros(1, dtype=np.int64)
    point_slots, voxels, _ = group_points_by_voxel(keys, scratch)
    probability_rows = np.full((1, 2), 0.5, dtype=np.float32)
    sum_label_probability(point_slots, keys, probability_rows, 1, 1)
    delta = sum_probability_rows(point_slots, keys, probability_rows, 1)
    apply_hit_log_odds(
        voxels, delta, np.zeros((1, 2), dtype=np.float32), np.zeros(1, dtype=np.float32), True,
        np.zeros(1, dtype=np.uint16), True, np.zeros(1, dtype=bool), np.float32(-2.0),
        np.float32(3.5),
    )
    carve_free_voxels(
        (terms, terms, terms), np.ones(4, dtype=np.float32), np.ones(2, dtype=np.int64),
        np.zeros(1, dtype=np.float32), vector[:2].copy(), np.float32(0.0),
        np.zeros(8, dtype=np.int32), np.zeros(8, dtype=np.float32), np.float32(-0.4),
        np.float32(-5.0), np.zeros(8, dtype=np.uint16), np.zeros(8, dtype=bool),
    )
